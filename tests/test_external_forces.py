"""External forces and torques (`Simulation.set_external_force`). References: static
equilibrium (a floor carries the bed's weight plus the loads set on its particles, once the bed
is at rest), the energy ledger against the losses booked by mechanism (independent code), and,
in the core crate's tests, a lone sphere under a constant force and torque in closed form
(x0 + F t^2 / 2m, T t / I) and the bits for 1 and 2 threads, restarts and removals.
"""
import numpy as np
import pytest

import sinterdem as sd

MAT = sd.Material(k1=1e4, k2=2e4, kc=0.0, phi_f=0.01, k_s=2e3, mu_s=0.5, gamma_n=5.0, gamma_t=1.0,
                  gamma_b=5.0, density=1.0)


def bed():
    """Three square layers of spheres in each other's hollows on a floor, periodic in x and y,
    under gravity."""
    rng = np.random.default_rng(3)
    g = np.stack(np.meshgrid(np.arange(6), np.arange(6), indexing="ij"), -1).reshape(-1, 2) + 0.5
    layers = [np.column_stack([g + 0.5 * (k % 2), np.full(len(g), 0.5 + 0.69 * k)]) for k in range(3)]
    pos = np.concatenate(layers) + rng.uniform(-0.002, 0.002, (3 * len(g), 3))
    sim = sd.Simulation(box=((0, 0, 0), (6, 6, 8)), dt=2e-4, periodic=(True, True, False), seed=1,
                        gravity=(0, 0, -10.0))
    sim.add_species("g", MAT)
    sim.add_particles(pos, np.full(len(pos), 0.49))
    sim.add_wall((0, 0, 1), (0, 0, 0), MAT, name="floor")
    return sim


def test_the_floor_carries_the_weight_and_the_loads_and_the_ledger_counts_their_work(tmp_path):
    sim = bed()
    top = sim.ids[sim.positions[:, 2] > 1.5]
    assert len(top) == 36
    load = np.array([0.0, 0.0, -2.0])
    assert sim.set_external_force(top, force=load) == 36
    sim.track_losses = True
    e0 = sim.energies()
    sim.run(12000)
    assert sim.kinetic_energy() < 1e-5
    weight = float(np.sum(sim.masses)) * 10.0
    carried = -sim.walls[0].force[2]  # (the force on the wall, downwards)
    # (when written: 604.2263 N against 532.2315 + 72 = 604.2315 N)
    assert carried == pytest.approx(weight + 72.0, rel=5e-5)
    e = sim.energies()
    assert e["external_work"] - e0["external_work"] == pytest.approx(
        sim.external_force_work + sim.walls[0].work, rel=1e-12)
    assert sim.external_force_work > 0, "the loads pushed the bed down"
    booked = sum(e[f"dissipated_{k}"] for k in ("viscous", "friction", "plastic", "background"))
    # (when written: 1.2e-3 with the loads, 1.5e-3 without them, halving with dt either way:
    # the scheme's error of the bed's fall, not the loads')
    assert booked == pytest.approx(e["dissipated"] - e0["dissipated"], rel=2e-3)
    at = np.isin(sim.ids, top)
    assert np.all(sim.external_forces[at] == load) and np.all(sim.external_forces[~at] == 0)
    assert np.all(sim.external_torques == 0)
    sim.save(tmp_path / "r.sdr")
    back = sd.Simulation.load(tmp_path / "r.sdr")
    assert np.array_equal(back.external_forces, sim.external_forces)
    assert back.external_force_work == sim.external_force_work
    back.run(100)
    sim.run(100)
    assert np.array_equal(back.positions, sim.positions)


def test_external_forces_are_set_per_id_and_bad_values_are_refused_by_name():
    sim = bed()
    ids = sim.ids[:3]
    rows = np.arange(9.0).reshape(3, 3)
    assert sim.set_external_force(ids, force=rows, torque=[0, 0, 1.0]) == 3
    order = [int(np.flatnonzero(sim.ids == i)[0]) for i in ids]
    assert np.array_equal(sim.external_forces[order], rows)
    assert np.all(sim.external_torques[order] == [0, 0, 1.0])
    with pytest.raises(sd.ParameterError, match=r"'force'.*\(3, 3\)"):
        sim.set_external_force(ids, force=np.ones((2, 3)))
    with pytest.raises(sd.ParameterError, match=r"torque\[2\].*finite"):
        sim.set_external_force(ids, torque=[[0, 0, 0], [0, 0, 0], [0, np.inf, 0]])
    with pytest.raises(sd.ParameterError, match=r"ids\[0\]"):
        sim.set_external_force([10**9], force=[1, 0, 0])
    assert np.array_equal(sim.external_forces[order], rows), "nothing changed"
    # replaced, not added; None (zero) removes them
    assert sim.set_external_force(ids[:1], force=[1.0, 0, 0]) == 3
    assert sim.set_external_force(ids, force=None) == 0
    assert not sim.external_forces.any() and not sim.external_torques.any()
    sim.run(10)
    assert sim.external_force_work == 0.0


def test_loads_set_after_a_compute_leave_no_trace_and_restart_exactly(tmp_path):
    """A compute on an edited state evaluates its forces provisionally; loads set after it are
    an edit that puts that evaluation back (a review found the restart then differed from the
    continued run in the last bits, and the compute left a trace)."""
    def state(compute):
        sim = bed()
        top = sim.ids[sim.positions[:, 2] > 1.5]
        sim.set_external_force(top, force=[12.345678, -7.1, -31.7], torque=[0.01, 0.02, 0.03])
        sim.run(300)
        sim.velocities = np.zeros_like(sim.velocities)
        if compute:
            sim.stress()
        sim.set_external_force(top, force=[-3.3333, 29.1, 5.55], torque=[0.3, 0.1, 0.2])
        return sim

    a, b = state(True), state(False)
    a.save(tmp_path / "a.sdr")
    back = sd.Simulation.load(tmp_path / "a.sdr")
    for s in (a, b, back):
        s.run(1)
    # (at rest, a last-bit difference in the forces shows in the velocities after one step)
    assert np.array_equal(a.velocities, b.velocities), "the compute left a trace"
    assert np.array_equal(a.velocities, back.velocities), "the restart is not the run"
