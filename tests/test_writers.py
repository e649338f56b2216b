"""Thermo rows: each compute once per row, the values of the computes themselves; a wall the
file cannot record is warned of."""
import numpy as np
import pytest

import sinterdem as sd


def _walled_sim():
    m = sd.Material(k1=1e4, k2=1e4, k_s=2e3, mu_s=0.5, gamma_n=5.0, density=1.0)
    sim = sd.Simulation(box=((0, 0, 0), (6.0, 6.0, 6.0)), periodic=(True, True, False), dt=2e-4)
    sim.add_species("g", m)
    pos = sd.packing.cubic_lattice((0.5, 0.5, 0.5), (5, 5, 5), 1.0)
    rng = np.random.default_rng(2)
    sim.add_particles(pos + rng.normal(0, 0.02, pos.shape), 0.52, velocities=rng.normal(0, 0.1, pos.shape))
    sim.add_wall((0, 0, 1), (0, 0, 0), m, name="bottom")
    return sim, m


def test_a_thermo_row_evaluates_each_compute_once_and_gives_their_values(tmp_path):
    sim, _ = _walled_sim()
    sim.run(200)
    th = sd.writers.Thermo(tmp_path / "t.csv", sim,
                           extra=[("szz_again", "Pa", lambda s: float(s.stress()[2, 2])),
                                  ("C2", "-", lambda s: s.coordination(2)["C_no_rattlers"])])
    calls = {}

    class CountingCore:  # the engine's computes, counted
        def __init__(self, core):
            self._c = core

        def __getattr__(self, name):
            f = getattr(self._c, name)
            if name not in ("stress", "kinetic_energy", "coordination"):
                return f

            def counted(*a):
                calls[name] = calls.get(name, 0) + 1
                return f(*a)
            return counted

    core, sim._core = sim._core, CountingCore(sim._core)
    row = th.row(sim)
    # one stress (pressure's too) and one energies per row; coordination once per argument list
    assert calls == {"stress": 1, "kinetic_energy": 1, "coordination": 2}
    sim._core = core
    st, en, co = sim.stress(), sim.energies(), sim.coordination()
    assert row["sigma_zz"] == row["szz_again"] == st[2, 2] and row["sigma_xy"] == st[0, 1]
    assert row["pressure"] == np.trace(st) / 3 and row["E_diss"] == en["dissipated"]
    assert row["C_no_rattlers"] == co["C_no_rattlers"] and row["C2"] == sim.coordination(2)["C_no_rattlers"]
    assert row["bottom_stress"] == sim.wall("bottom").stress
    th.close()


def test_a_wall_added_after_a_thermo_is_warned_of(tmp_path):
    sim, m = _walled_sim()
    sim.add_writer(sd.writers.Thermo(tmp_path / "t.csv", sim), sd.Periodic(10))
    with pytest.warns(UserWarning, match="wall 'top' is added after a Thermo writer was created"):
        sim.add_wall((0, 0, -1), (0, 0, 6.0), m, name="top")
    sim.close()
