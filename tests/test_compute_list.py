"""A compute on a state whose neighbour list is stale lists the pairs where the particles are
stored and keeps the list before it (`Simulation::list_for_compute` in the core): whatever
follows, an edit, a wall, a material, a save and load, a run, is what follows without the
compute, bit for bit. Each sequence here once broke that (a review of 2026-12-21): it runs
twice, with and without the computes, and the states are compared by id."""
import numpy as np
import pytest

import sinterdem as sd

M = sd.Material(k1=1e4, k2=2e4, kc=2e3, phi_f=0.002, k_s=2e3, mu_s=0.5, gamma_t=1.0, gamma_n=5.0, density=1.0)


def make(periodic=(True, True, False)):
    rng = np.random.default_rng(1)
    s = sd.Simulation(box=((0, 0, 0), (8, 8, 8)), dt=3e-4, periodic=periodic, seed=1)
    s.add_species("g", M)
    g = (np.arange(6) + 0.5) * 8 / 6
    x = np.array(np.meshgrid(g, g, g, indexing="ij")).reshape(3, -1).T[:200] + rng.uniform(-0.05, 0.05, (200, 3))
    s.add_particles(x, rng.uniform(0.9, 1.05, 200) * 8 / 12, velocities=rng.normal(0, 0.3, (200, 3)))
    return s


def state(s):
    return ([s.by_id(a) for a in (s.positions, s.velocities, s.angular_velocities, s.forces)]
            + [s._core.rebuilds, s.skin])


def squeezed(s, f):
    return (s.positions - 4) * f + 4


def skin_set_after(s, compute, tmp):
    s.run(50)
    s.positions = squeezed(s, 0.99)
    compute()
    s.skin = 0.05  # (the list put back once kept the compute's automatic skin instead)
    assert s.skin == 0.05
    s.run(100)
    return s


def forces_staled_after(s, compute, tmp):
    s.run(50)
    s.prune_skin = 0.02  # the list stale, the forces not
    compute()
    s.velocities = s.velocities * 0.5  # now the forces are
    compute()
    s.run(50)
    return s


def saved_after(s, compute, tmp):
    s.add_wall((0, 0, 1), (0, 0, 0.3), M)
    s.add_wall((0, 0, -1), (0, 0, 7.7), M)
    s.run(100)
    p0 = s.by_id(s.positions)
    order = np.argsort(np.argsort(s.ids))
    s.positions = (p0[order] - 4) * 0.97 + 4  # by more than the skin
    compute()
    s.save(tmp / "mid.restart")  # (once wrote the compute's list)
    s = sd.Simulation.load(tmp / "mid.restart")
    s.positions = p0[np.argsort(np.argsort(s.ids))]
    s.run(50)
    return s


def saved_with_its_automatic_skin(s, compute, tmp):
    compute()
    s.save(tmp / "fresh.restart")
    s = sd.Simulation.load(tmp / "fresh.restart")
    assert s.skin == 0.0  # automatic, as without the compute
    s.radii = s.radii * 1.3
    s.run(80)
    return s


def a_wall_after_a_provisional_evaluation(s, compute, tmp):
    s.run(30)
    s.velocities = s.velocities * 0.9
    compute()  # evaluates on the run's list, provisionally
    s.add_wall((0, 0, 1), (0, 0, 0.1), M)  # (then an edit panicked: one wall list too few)
    compute()
    s.save(tmp / "w.restart")
    s.positions = squeezed(s, 0.99)
    s.run(50)
    return s


@pytest.mark.parametrize("sequence", [skin_set_after, forces_staled_after, saved_after,
                                      saved_with_its_automatic_skin, a_wall_after_a_provisional_evaluation])
def test_a_compute_leaves_no_trace_in_what_follows(sequence, tmp_path):
    periodic = (True, True, False) if sequence in (saved_after, a_wall_after_a_provisional_evaluation) else True
    runs = []
    for with_computes in (False, True):
        s = make(periodic)
        ids = s.ids.copy()

        def compute(s=s):
            if with_computes:
                before = s.ids.copy()
                s.pressure()
                s.contacts()
                assert np.array_equal(s.ids, before)  # and no particle moved in the storage

        (tmp_path / str(with_computes)).mkdir()
        end = sequence(s, compute, tmp_path / str(with_computes))
        assert np.array_equal(np.sort(end.ids), np.sort(ids))
        runs.append(state(end))
    for a, b in zip(*runs):
        assert np.array_equal(a, b)


def test_a_species_added_to_a_listed_state_lists_its_pairs_anew():
    """Each listed pair carries the code of its species pair's material, which counts the
    species: a species added after the list was built once left them pointing at other
    materials (the largest force 960 became 86 751 until the next rebuild)."""
    def two_species():
        rng = np.random.default_rng(2)
        x = sd.Simulation(box=((0, 0, 0), (8, 8, 8)), dt=3e-4, periodic=True, seed=1)
        x.add_species("a", M)
        x.add_species("b", M.replace(k1=5e3, k2=1e4))
        g = (np.arange(6) + 0.5) * 8 / 6
        pos = np.array(np.meshgrid(g, g, g, indexing="ij")).reshape(3, -1).T[:200]
        x.add_particles(pos, rng.uniform(0.9, 1.05, 200) * 8 / 12, species=np.arange(200) % 2,
                        velocities=rng.normal(0, 0.3, (200, 3)))
        x.run(30)
        return x

    ref, s = two_species(), two_species()
    ref.set_pair_material(0, 0, M)  # (the same: forces evaluated anew at the current velocities, as below)
    ref.prepare()
    s.add_species("stiff", sd.Material(k1=1e6, k2=2e6, density=1.0))
    s.prepare()
    assert np.allclose(s.by_id(s.forces), ref.by_id(ref.forces), rtol=1e-12, atol=1e-12 * np.abs(ref.forces).max())
    assert s.energies()["elastic"] == pytest.approx(ref.energies()["elastic"], rel=1e-12)
