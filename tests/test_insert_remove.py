"""Particles added to and removed from a running simulation: the contacts between the others
keep their history (plastic delta_max, adhesion kc, the tangential, rolling and torsion springs,
wall contacts too), ids stay, restarts stay exact, and bad ids are refused with nothing changed.

The reference is the same state edited without adding or removing anything (the velocities
changed and put back, so that the next compute evaluates the contacts afresh at the full-step
velocities, as after any edit): a contact's history and forces at a given state are a function
of that pair alone (spec "Contact history"), so every contact that the edit does not remove must
read the same numbers, bit for bit. (That holds while the cell grid stays the same, as here: a
grid changed by the edit can hand a pair to its other particle, whose force then differs in the
last bits, while its history is still carried exactly.)
"""
import numpy as np
import pytest

import sinterdem as sd

# plastic, adhesive, frictional, rolling and torsion springs: every history field is in use
MAT = dict(k1=5e3, k2=1e4, kc=2e3, phi_f=0.002, k_s=2e3, mu_s=0.5, gamma_t=0.5, k_r=1e3, mu_r=0.1,
           gamma_r=0.1, k_o=1e3, mu_o=0.1, gamma_o=0.1, gamma_n=2.0, density=1.0)


def pressed_cluster(seed=3, threads=1):
    """27 spheres on a pressed lattice (spacing 0.998 for radius 0.5) resting on a floor under
    gravity, with random velocities and spins, in a box wide enough for far-away newcomers."""
    rng = np.random.default_rng(seed)
    sim = sd.Simulation(box=((0, 0, 0), (20, 20, 20)), dt=1e-4, periodic=(True, True, False), seed=seed,
                        threads=threads, gravity=(0, 0, -1.0))
    sim.add_species("g", sd.Material(**MAT))
    g = np.arange(3) * 0.998
    x = np.array([(8 + a, 8 + b, 0.499 + c) for a in g for b in g for c in g])
    sim.add_particles(x, 0.5, velocities=rng.normal(0, 0.005, x.shape))
    sim.angular_velocities = rng.normal(0, 0.05, x.shape)
    sim.add_wall((0, 0, 1), (0, 0, 0), sd.Material(**MAT), name="floor")
    sim.run(100)  # 54 pressed pairs and 9 floor contacts, all loaded
    return sim


def by_id_pair(sim):
    """Each contact's numbers keyed by (id, id) or (id, 'wall w')."""
    c, ids = sim.contacts(), sim.ids
    out = {}
    for k in range(len(c["i"])):
        a = int(ids[c["i"][k]])
        b = f"wall {2**32 - 1 - int(c['j'][k])}" if c["is_wall"][k] else int(ids[c["j"][k]])
        key = (a, b) if c["is_wall"][k] or a < b else (b, a)
        out[key] = tuple(float(c[f][k]) for f in ("overlap", "f_n", "f_t", "f_hys", "delta_max", "kc"))
    return out


def reference(sim):
    """The contacts after an edit that ends where it began (see the module's docstring)."""
    v = sim.velocities.copy()
    sim.velocities = v + 1.0
    sim.velocities = v
    return by_id_pair(sim)


def test_the_cluster_uses_every_kind_of_history():
    before = by_id_pair(pressed_cluster())
    assert sum(isinstance(b, str) for _, b in before) >= 9  # on the floor
    values = np.array(list(before.values()))
    assert len(before) == 63 and (values[:, 4] > values[:, 0]).any()  # unloaded below delta_max
    assert (np.abs(values[:, 2]) > 0).all()  # tangential springs loaded


def test_adding_particles_keeps_every_contacts_history():
    before, sim = reference(pressed_cluster()), pressed_cluster()
    ids = sim.ids.copy()
    new = sim.add_particles([[3.0, 3.0, 10.0], [15.0, 4.0, 12.0]], 0.5)
    assert list(new) == [27, 28]
    assert by_id_pair(sim) == before  # delta_max, kc and the springs' forces, bit for bit
    sim.run(1)
    assert set(by_id_pair(sim)) == set(before)
    assert set(ids) | {27, 28} == set(sim.ids)


def test_removing_particles_keeps_the_others_contacts_and_ids():
    before, sim = reference(pressed_cluster()), pressed_cluster()
    gone = [4, 13]  # 13 is the lattice's centre: it touches everyone around it
    assert sim.remove_particles(np.array(gone, dtype=np.uint64)) == 2
    after = by_id_pair(sim)
    assert after == {k: v for k, v in before.items() if not set(k) & set(gone)}
    assert len(after) < len(before) and sorted(sim.ids) == sorted(set(range(27)) - set(gone))
    # a removed id is refused the second time, and nothing else goes
    with pytest.raises(sd.ParameterError, match=r"'ids\[1\]' = 13 .* the id of a particle"):
        sim.remove_particles([5, 13])
    assert len(sim.ids) == 25 and 5 in sim.ids
    sim.run(200)
    assert np.isfinite(sim.positions).all()
    assert sim.remove_particles([]) == 0


def test_an_edited_run_restarts_exactly(tmp_path):
    """Removing and adding between runs, then a restart written before the next step: the
    restarted run equals the uninterrupted one bit for bit."""
    a = pressed_cluster()
    a.remove_particles([0, 26])
    a.add_particles([[3.0, 3.0, 10.0]], 0.5, velocities=[[0.0, 0.0, -1.0]])
    a.save(tmp_path / "edited.restart")
    b = sd.Simulation.load(tmp_path / "edited.restart")
    a.run(300)
    b.run(300)
    for name in ("ids", "positions", "velocities", "angular_velocities", "forces", "torques"):
        assert np.array_equal(getattr(a, name), getattr(b, name)), name
    assert by_id_pair(a) == by_id_pair(b)


def adhesive_gas(threads):
    """5832 spheres, enough for the parallel force loop (it starts at 4096)."""
    rng = np.random.default_rng(11)
    g = (np.arange(18) + 0.5) * 1.0
    x = np.array([(a, b, c) for a in g for b in g for c in g]) + rng.normal(0, 0.02, (18**3, 3))
    sim = sd.Simulation(box=((0, 0, 0), (18, 18, 18)), dt=1e-4, periodic=True, seed=1, threads=threads)
    sim.add_species("g", sd.Material(**MAT))
    sim.add_particles(x, rng.uniform(0.49, 0.53, len(x)), velocities=rng.normal(0, 0.5, x.shape))
    return sim


def test_removal_and_insertion_are_the_same_for_one_and_two_threads():
    a, b = adhesive_gas(1), adhesive_gas(2)
    for s in (a, b):
        s.run(100)
        s.remove_particles(s.ids[s.positions[:, 2] < 4.0])  # a slab emptied
        s.add_particles([[9.0, 9.0, 2.0], [3.0, 12.0, 1.0]], 0.5, velocities=[[0, 0, 1.0], [0, 0, -1.0]])
        s.run(150)
    assert 4096 < len(a.ids) < 5000 and len(by_id_pair(a)) > 1000  # still the parallel loop
    for name in ("ids", "positions", "velocities", "angular_velocities"):
        assert np.array_equal(getattr(a, name), getattr(b, name)), name
    assert by_id_pair(a) == by_id_pair(b)


def test_ids_come_as_any_iterable_of_integers():
    sim = pressed_cluster()
    assert sim.remove_particles({1, 2}) == 2
    assert sim.remove_particles(i for i in (3, 4)) == 2
    assert sim.remove_particles([np.uint64(5), 6]) == 2  # numpy would make this a float array
    assert sim.remove_particles(np.int64(7)) == 1
    assert sorted(sim.ids) == [0] + list(range(8, 27))


@pytest.mark.parametrize("ids, match", [
    ([99], r"'ids\[0\]' = 99"),
    ([3, -1], r"'ids\[1\]' = -1"),
    ([1.5], r"got 1.5 \(float\) at position 0"),
    ([True], r"got True \(bool\)"),
    (np.array([[1, 2]]), r"shape \(1, 2\)"),
    ("12", r"got '1' \(str\)"),
    (None, r"got NoneType"),
])
def test_bad_ids_are_refused_by_name_and_nothing_goes(ids, match):
    sim = pressed_cluster()
    with pytest.raises(sd.ParameterError, match=match):
        sim.remove_particles(ids)
    assert len(sim.ids) == 27
