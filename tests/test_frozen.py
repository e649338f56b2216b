"""Frozen particles (`Simulation.freeze`): immovable spheres that push on the others with their
full contact law, like a rough wall. References: a bed resting on a frozen base under gravity
(the base carries the bed's weight, m g summed, once the bed is at rest) and, in the core
crate's tests, the head-on rebound from a frozen sphere (an infinite mass: -v0 after
pi sqrt(m/k)) and the bits for 1 and 2 threads.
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
