"""A deforming periodic box (`Simulation.strain_rate`, `box_servo`). References: the
simple cubic lattice compressed affinely (each contact's force k delta - gamma_n e d, the
stress f / d^2, the box's work the springs' energy plus the dashpots' integral), the energy
ledger against the losses booked by mechanism (independent code), and a restart mid-run
against the straight run. The core crate's tests add the contact set against a brute-force
search and the bits for 1 and 2 threads.
"""
from pathlib import Path

import numpy as np
import pytest

import sinterdem as sd
from sinterdem.errors import ParameterError

K, GAMMA = 1e4, 2.0


def lattice():
    sim = sd.Simulation(box=((0, 0, 0), (4, 4, 4)), dt=1e-4, periodic=(True, True, True), seed=1)
    sim.add_species("s", sd.Material(k1=K, k2=K, kc=0.0, gamma_n=GAMMA, density=1.0))
    g = np.stack(np.meshgrid(*[np.arange(4)] * 3, indexing="ij"), -1).reshape(-1, 3) + 0.5
    sim.add_particles(g, np.full(len(g), 0.5))
    return sim


def test_an_affinely_compressed_lattice_has_the_closed_form_stress_and_work():
    sim = lattice()
    e = -0.01
    sim.strain_rate = (e, e, e)
    assert np.array_equal(sim.strain_rate, [e, e, e])
    sim.track_losses = True
    e0 = sim.energies()
    sim.run(1000)
    d = np.exp(e * 0.1)
    lo, hi, _ = sim.box
    assert hi - lo == pytest.approx([4 * d] * 3, rel=1e-13)
    f = K * (1 - d) - GAMMA * e * d
    assert np.diag(sim.stress("contact")) == pytest.approx([f / d**2] * 3, rel=1e-9)
    stored = 192 * 0.5 * K * (1 - d) ** 2
    viscous = 192 * GAMMA * e * (d * d - 1) / 2
    assert sim.box_work == pytest.approx(stored + viscous, rel=1e-4)
    en = sim.energies()
    assert en["external_work"] - e0["external_work"] == pytest.approx(sim.box_work, rel=1e-12)
    assert en["dissipated_viscous"] == pytest.approx(viscous, rel=1e-5)


def gas(seed=2):
    rng = np.random.default_rng(seed)
    g = np.stack(np.meshgrid(*[np.arange(7)] * 3, indexing="ij"), -1).reshape(-1, 3) + 0.5
    pos = g * (9.0 / 7) + rng.uniform(-0.05, 0.05, g.shape)
    sim = sd.Simulation(box=((0, 0, 0), (9, 9, 9)), dt=1e-4, periodic=(True, True, True), seed=seed)
    sim.add_species("g", sd.Material(k1=1e4, k2=2e4, kc=1e3, phi_f=0.05, k_s=2e3, mu_s=0.5,
                                     gamma_n=5.0, gamma_t=1.0, gamma_b=2.0, density=1.0))
    sim.add_particles(pos, rng.uniform(0.45, 0.55, len(pos)))
    return sim


def test_a_servo_compresses_a_gas_to_its_target_and_a_restart_continues_it(tmp_path):
    sim = gas()
    sim.track_losses = True
    target = 400.0
    sim.box_servo(target, steps=6000, max_rate=0.5, every=50)
    half = tmp_path / "half.sdr"
    sim.save(half)
    sigma = sim.box_servo(target, steps=4000, max_rate=0.5, every=50)
    # (when written: 399.6-399.7 Pa on each axis, the box 0.75 of its side)
    assert sigma == pytest.approx([target] * 3, rel=0.02)
    lo, hi, _ = sim.box
    assert np.all(hi - lo < 9.0 * 0.8)
    en = sim.energies()
    booked = sum(en[f"dissipated_{k}"] for k in ("viscous", "friction", "plastic", "background"))
    assert sim.box_work > 0
    # (when written: the ledger's residual 3778.00 J against 3777.78 J booked)
    assert en["dissipated"] == pytest.approx(booked, rel=5e-4)
    again = sd.Simulation.load(half)
    again.box_servo(target, steps=4000, max_rate=0.5, every=50)
    assert np.array_equal(again.positions, sim.positions)
    assert again.box_work == sim.box_work
    assert np.array_equal(again.strain_rate, sim.strain_rate)


def test_a_strain_rate_or_servo_is_refused_by_name():
    walled = sd.Simulation(box=((0, 0, 0), (4, 4, 4)), dt=1e-4, periodic=(True, True, False), seed=1)
    walled.add_species("s", sd.Material(k1=K, k2=K, density=1.0))
    with pytest.raises(ParameterError, match=r"strain_rate\[2\].*bounded"):
        walled.strain_rate = (0, 0, -1)
    with pytest.raises(ParameterError, match="strain_rate"):
        walled.strain_rate = (0, 1)
    with pytest.raises(ParameterError, match=r"target\[2\]"):
        walled.box_servo((1.0, 1.0, 1.0), steps=10, max_rate=0.1)
    sim = lattice()
    with pytest.raises(ParameterError, match="max_rate"):
        sim.box_servo(1.0, steps=10, max_rate=-1)
    with pytest.raises(ParameterError, match="finite"):
        sim.strain_rate = (float("nan"), 0, 0)


def test_bad_servo_targets_and_config_rates_are_refused_by_name(tmp_path):
    sim = lattice()
    for target, match in [("400", r"target\[0\]"), ((5.0, "x", 1.0), r"target\[1\]"),
                          ((None, None, None), "at least one axis"), ((1.0, 2.0), "one number or three")]:
        with pytest.raises(ParameterError, match=match):
            sim.box_servo(target, steps=10, max_rate=0.1)
    with pytest.raises(ParameterError, match=r"strain_rate\[0\].*\|e\| dt <= 1e-3"):
        sim.strain_rate = (1e6, 0, 0)
    from sinterdem import ConfigError
    from sinterdem.config import load_config

    text = (Path(__file__).parent.parent / "examples" / "periodic_compression.toml").read_text()
    bad = tmp_path / "bad.toml"
    bad.write_text(text.replace("periodic = [true, true, true]", "periodic = [true, true, false]"))
    with pytest.raises(ConfigError, match=r"stage\[0\]\.strain_rate\[2\]: -0\.3 is invalid: allowed 0 \(axis z"):
        load_config(bad)
