"""The dissipation booked by mechanism (`track_losses`) against the energy ledger's residual.

The two are independent: the tally books each loss where it happens, from the contact's own
quantities (contact::losses), the ledger infers the sum from the energy that went missing
(kinetic + elastic + gravity against the walls' work). Their difference is the time scheme's
error, which must be small and shrink with dt. The closed forms of each branch (a dashpot's
gamma v^2 dt, Coulomb sliding's mu f_n |v| dt, the plastic loop's growth, a head-on plastic
collision's 1 - k1/k*) are checked in the core crate's tests.
"""
import numpy as np
import pytest

import sinterdem as sd
from test_engine import dense_with_walls, assert_bit_identical

MECHANISMS = ("viscous", "friction", "plastic", "background")


def damped(threads=1, dt=2e-4, track=True):
    """The walled dense packing with background damping and gravity as well: every mechanism
    acts."""
    sim = dense_with_walls(threads=threads)
    sim.set_species_material("g", sim.species_material("g").replace(gamma_b=2.0, gamma_br=0.5))
    sim.gravity = (0.0, 0.0, -2.0)
    sim.dt = dt
    sim.track_losses = track
    return sim


def test_the_losses_by_mechanism_add_up_to_the_ledgers_residual_and_converge_with_dt():
    gaps = []
    for dt in (2e-4, 5e-5):
        sim = damped(dt=dt)
        sim.run(int(round(0.06 / dt)))
        e, l = sim.energies(), sim.losses()
        for k in MECHANISMS:
            assert e[f"dissipated_{k}"] == l[k]
            assert l[k] > 0.01 * e["dissipated"], (k, l)
        assert l["total"] == pytest.approx(sum(l[k] for k in MECHANISMS), rel=1e-15)
        gap = abs(l["total"] - e["dissipated"]) / e["dissipated"]
        assert gap < 1e-3, (dt, l, e["dissipated"])  # 2.7e-4 and 9.1e-5 when written
        gaps.append(gap)
    assert gaps[1] < 0.6 * gaps[0], gaps


def test_tracking_is_off_by_default_and_changes_no_bit_of_the_run():
    plain, tracked = damped(track=False), damped(track=True)
    assert not plain.track_losses and plain.energies()["dissipated_viscous"] == 0.0
    plain.run(100)
    tracked.run(100)
    assert_bit_identical(plain, tracked)
    assert plain.losses()["total"] == 0.0 and tracked.losses()["total"] > 0.0
    assert plain.energies()["dissipated"] == tracked.energies()["dissipated"]


def test_losses_are_the_same_for_two_threads_and_survive_a_restart(tmp_path):
    one, two = damped(threads=1), damped(threads=2)
    one.run(60)
    path = tmp_path / "r.sdr"
    one.save(path)
    resumed = sd.Simulation.load(path)
    assert resumed.track_losses and resumed.losses() == one.losses()
    for s in (one, two, resumed):
        s.run(60 if s is not two else 120)
    assert one.losses() == two.losses() == resumed.losses()
    # switching off keeps what was booked
    one.track_losses = False
    before = one.losses()
    one.run(10)
    assert one.losses() == before
    assert one.energies()["dissipated_friction"] == before["friction"]


def test_the_writers_and_the_config_know_the_losses(tmp_path):
    sim = damped()
    sim.add_writer(sd.writers.Thermo(tmp_path / "t.csv", sim), sd.Periodic(20))
    sim.run(60)
    sim.close()
    head = (tmp_path / "t.csv").read_text().splitlines()
    cols = next(line for line in head if not line.startswith("#")).split(",")
    assert all(f"E_diss_{k}" in cols for k in MECHANISMS), cols
    from sinterdem.config import SCHEMA
    assert SCHEMA[""]["track_losses"].default is False


def test_a_writer_keeps_its_columns_when_tracking_is_switched_off(tmp_path):
    sim = damped()
    sim.add_writer(sd.writers.Thermo(tmp_path / "t.csv", sim), sd.Periodic(10))
    sim.run(10)
    sim.track_losses = False
    sim.run(10)  # once raised KeyError: energies() dropped the keys
    sim.close()
