"""Frozen particles (`Simulation.freeze`): spheres that are not integrated (at rest, or driven at
a set velocity and spin) and push on the others with their full contact law, like a rough wall.
References: a bed resting on a frozen base under gravity (the base carries the bed's weight,
m g summed, once the bed is at rest); a driven base whose work closes the energy ledger
against the losses booked by mechanism (independent code); and, in the core crate's tests,
the head-on rebound from a frozen sphere (an infinite mass: -v0 after pi sqrt(m/k)), the free
sphere's 2 v0 after a driven one hits it, and the bits for 1 and 2 threads and restarts.
"""
import numpy as np
import pytest

import sinterdem as sd

MAT = sd.Material(k1=1e4, k2=2e4, kc=0.0, phi_f=0.01, k_s=2e3, mu_s=0.5, gamma_n=5.0, gamma_t=1.0,
                  gamma_b=5.0, density=1.0)


def bed(threads=1):
    """A square layer of spheres (frozen by the tests) and two free layers stacked in its
    hollows, periodic in x and y, under gravity, a floor below (out of reach)."""
    rng = np.random.default_rng(3)
    g = np.stack(np.meshgrid(np.arange(6), np.arange(6), indexing="ij"), -1).reshape(-1, 2) + 0.5
    layers = [np.column_stack([g + 0.5 * (k % 2), np.full(len(g), 0.5 + 0.69 * k)]) for k in range(3)]
    pos = np.concatenate(layers) + rng.uniform(-0.002, 0.002, (3 * len(g), 3))
    sim = sd.Simulation(box=((0, 0, 0), (6, 6, 8)), dt=2e-4, periodic=(True, True, False), seed=1,
                        threads=threads, gravity=(0, 0, -10.0))
    sim.add_species("g", MAT)
    sim.add_particles(pos, np.full(len(pos), 0.49))
    sim.add_wall((0, 0, 1), (0, 0, 0), MAT, name="floor")
    base = sim.ids[sim.positions[:, 2] < 1.0]
    assert len(base) == 36
    return sim, base


def by_id(sim, arr):
    order = np.argsort(sim.ids)
    return np.asarray(arr)[order]


def test_a_frozen_base_carries_the_bed_and_does_not_move():
    sim, base = bed()
    assert sim.freeze(base) == 36 and sim.freeze(base[:3]) == 0
    frozen0 = by_id(sim, sim.positions)[np.sort(base)]
    sim.run(8000)
    assert np.array_equal(by_id(sim, sim.positions)[np.sort(base)], frozen0)
    assert np.array_equal(np.sort(sim.ids[sim.frozen]), np.sort(base))
    assert np.all(sim.velocities[sim.frozen] == 0) and np.all(sim.angular_velocities[sim.frozen] == 0)
    # the free layers have come to rest on the base, none on the floor (when written: kinetic
    # energy 3.1e-6 J; 354.805 N carried against a weight of 354.821 N)
    assert sim.kinetic_energy() < 1e-4
    free_weight = float(np.sum(sim.masses[~sim.frozen])) * 10.0
    # the force the free particles' contacts put on the base, upwards on them
    c, frozen = sim.contacts(), sim.frozen
    pair = ~c["is_wall"]
    i, j = c["i"][pair].astype(np.int64), c["j"][pair].astype(np.int64)
    fz = c["force"][pair][:, 2]
    up = fz[frozen[j] & ~frozen[i]].sum() - fz[frozen[i] & ~frozen[j]].sum()
    assert up == pytest.approx(free_weight, rel=1e-3)


def test_setting_a_frozen_particle_moving_is_refused_by_name_and_unfreeze_frees_it(tmp_path):
    sim, base = bed()
    sim.freeze(base)
    v = np.zeros_like(sim.positions)
    v[np.flatnonzero(sim.frozen)[0], 2] = 1.0
    before = sim.velocities
    with pytest.raises(sd.ParameterError, match=r"velocities\[\d+\].*frozen.*unfreeze"):
        sim.velocities = v
    assert np.array_equal(sim.velocities, before), "nothing written"
    with pytest.raises(sd.ParameterError, match=r"ids\[1\]"):
        sim.freeze([int(base[0]), 10**9])
    with pytest.raises(sd.ParameterError):
        sim.freeze([1.5])
    sim.run(100)
    sim.save(tmp_path / "r.sdr")
    back = sd.Simulation.load(tmp_path / "r.sdr")
    assert np.array_equal(back.frozen, sim.frozen)
    back.run(50)
    sim.run(50)
    assert np.array_equal(back.positions, sim.positions)
    assert sim.unfreeze(base) == 36 and not sim.frozen.any()
    sim.run(200)
    assert np.all(np.linalg.norm(sim.velocities[np.isin(sim.ids, base)], axis=1) > 0), "freed, it moves"


def test_frozen_particles_neither_limit_the_time_step_nor_count_in_the_kinetic_stress():
    mat = sd.Material(k1=1e4, k2=1e4, gamma_n=1.0, gamma_b=50.0, density=1.0)
    sim = sd.Simulation(box=((0, 0, 0), (6, 6, 6)), dt=1e-4)
    sim.add_species("big", mat)
    sim.add_species("tiny", mat)
    sim.add_particles([[1, 1, 1], [2.5, 1, 1]], 0.5, species="big", velocities=[[1, 0, 0], [1, 0, 0]])
    t_big = sim.contact_duration()
    tiny = sim.add_particles([[4, 4, 4], [5, 5, 5]], 0.05, species="tiny")
    assert sim.contact_duration() < 0.05 * t_big, "free, the tiny pair sets t_c"
    sim.freeze(tiny)
    # frozen, they are an infinite mass against a big one: m_red = m, longer than two bigs'
    assert sim.contact_duration() == t_big
    sim.dt = t_big / 50
    sim.run(10)  # once refused: t_c of the two frozen tiny ones, and their background damping
    # the free particles move together: no velocity fluctuation, no kinetic stress
    assert np.abs(sim.stress("kinetic")).max() < 1e-12
    with pytest.raises(sd.ParameterError, match=r"ids\[0\].*2\^64"):
        sim.freeze([2**64])


def test_a_driven_base_shears_the_bed_and_the_ledger_counts_its_work(tmp_path):
    """The base moves at a set velocity and spin: it keeps them to the bit while the bed is
    dragged along, and the drive's work balances the books (the residual against the losses
    booked by mechanism, which share no code with it)."""
    sim, base = bed()
    sim.run(3000)  # the bed settles on the base first
    v, w = np.array([1.0, 0.0, 0.0]), np.array([0.0, 1.0, 0.0])
    assert sim.freeze(base, velocity=v, spin=w) == 36
    sim.track_losses = True
    e = sim.energies()
    x0 = by_id(sim, sim.positions)[np.sort(base)]
    sim.run(4000)
    at = np.isin(sim.ids, base)
    assert np.all(sim.velocities[at] == v) and np.all(sim.angular_velocities[at] == w)
    moved = by_id(sim, sim.positions)[np.sort(base)] - x0
    # (the base wraps through the periodic x boundary: compare modulo the box)
    assert np.count_nonzero(sim.images[at, 0]) >= 6, "some of the base has wrapped"
    dx = (moved[:, 0] - v[0] * 4000 * sim.dt + 3.0) % 6.0 - 3.0
    assert np.abs(dx).max() < 1e-9 and np.abs(moved[:, 1:]).max() == 0
    free = ~sim.frozen
    assert sim.velocities[free, 0].mean() > 0.3, "the bed is dragged along"
    e1 = sim.energies()
    assert e1["external_work"] - e["external_work"] == pytest.approx(sim.drive_work, rel=1e-12)
    assert sim.drive_work > 100.0
    booked = sum(e1[f"dissipated_{k}"] for k in ("viscous", "friction", "plastic", "background"))
    # (when written: drive 481.95 J, residual 423.113 J, booked 423.106 J; the bed's mean
    # velocity 0.62 m/s, 6 of the base wrapped)
    assert booked == pytest.approx(e1["dissipated"] - e["dissipated"], rel=1e-4)
    # the kinetic energy is the free particles'
    m, vel = sim.masses[free], sim.velocities[free]
    assert e1["kinetic_translation"] == pytest.approx(0.5 * np.sum(m * np.sum(vel**2, axis=1)), rel=1e-12)
    sim.save(tmp_path / "r.sdr")
    back = sd.Simulation.load(tmp_path / "r.sdr")
    assert back.drive_work == sim.drive_work
    back.run(100)
    sim.run(100)
    assert np.array_equal(back.positions, sim.positions) and back.drive_work == sim.drive_work


def test_a_frozen_particles_motion_is_set_by_freeze_and_kept_by_the_arrays():
    sim, base = bed()
    rows = np.zeros((3, 3))
    rows[:, 0] = [0.1, 0.2, 0.3]
    assert sim.freeze(base[:3], velocity=rows) == 3
    at = [int(np.flatnonzero(sim.ids == i)[0]) for i in base[:3]]
    assert np.array_equal(sim.velocities[at], rows)
    assert np.all(sim.angular_velocities[at] == 0)
    # the arrays of all particles may be written back as they are, the free ones changed
    v = sim.velocities
    v[~sim.frozen] += 0.01
    sim.velocities = v
    v[at[1], 0] = 0.0
    with pytest.raises(sd.ParameterError, match=r"velocities\[\d+\].*frozen.*0\.2.*freeze it again"):
        sim.velocities = v
    for bad, match in (([1.0, 2.0], r"'velocity'.*\(3, 3\)"), (np.ones((2, 3)), r"'velocity'")):
        with pytest.raises(sd.ParameterError, match=match):
            sim.freeze(base[:3], velocity=bad)
    with pytest.raises(sd.ParameterError, match=r"spin\[1\].*finite"):
        sim.freeze(base[:3], spin=[[0, 0, 0], [np.nan, 0, 0], [0, 0, 0]])
    assert np.array_equal(sim.velocities[at], rows), "nothing changed"
    # a wrong length is named as such, whatever is frozen
    with pytest.raises(sd.StateError, match=r"velocities: \d+ rows for \d+ particles"):
        sim.velocities = v[1:]
    # a spin alone: the velocity left out is zero (the docstring's promise)
    sim.freeze(base[2:3], velocity=rows[2], spin=[0, 0, 1.0])
    sim.freeze(base[2:3], spin=[0, 0, 2.0])
    assert np.all(sim.velocities[at[2]] == 0) and np.all(sim.angular_velocities[at[2]] == [0, 0, 2.0])
    sim.freeze(base[2:3], velocity=rows[2])
    # freezing again without a motion stops them; unfreezing keeps what they had
    assert sim.freeze(base[:1]) == 0 and np.all(sim.velocities[at[0]] == 0)
    assert sim.unfreeze(base[1:3]) == 2
    assert np.array_equal(sim.velocities[at[1:]], rows[1:])
