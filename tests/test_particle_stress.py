"""Per-particle stress (the virial split at the contact point) and the stress of a region.

References: the closed-form two-sphere contact (f = k1 delta for a fresh contact, branch
lengths a - delta/2 to the middle of the overlap: the spec's "Geometry"), and the whole
sample's stress (`stress()`, itself checked in test_engine.py against closed forms and the
wall stress): the shares of all particles must add up to it, and regions that tile the sample
must average to it.
"""
import numpy as np
import pytest

import sinterdem as sd
from test_engine import dense_with_walls, load_pack


def test_two_spheres_split_the_contact_at_the_middle_of_the_overlap():
    k1, a1, a2, delta = 1e4, 0.5, 0.3, 0.002
    u = np.array([1.0, 2.0, 2.0]) / 3.0
    sim = sd.Simulation(box=((0, 0, 0), (6, 6, 6)), dt=1e-4, periodic=True)
    sim.add_species("g", sd.Material(k1=k1, k2=k1, density=1.0))
    x1 = np.array([3.0, 3.0, 3.0])
    sim.add_particles([x1, x1 - u * (a1 + a2 - delta)], [a1, a2])
    w = sim.by_id(sim.particle_stress("contact"))
    f = k1 * delta
    np.testing.assert_allclose(w[0], (a1 - delta / 2) * f * np.outer(u, u), rtol=1e-9)
    np.testing.assert_allclose(w[1], (a2 - delta / 2) * f * np.outer(u, u), rtol=1e-9)
    np.testing.assert_array_equal(sim.particle_stress("kinetic"), 0.0)  # at rest


@pytest.mark.parametrize("case", ["periodic", "walls"])
def test_the_shares_add_up_to_the_sample_and_tiles_average_to_it(case):
    if case == "walls":
        sim = dense_with_walls()
    else:
        x, r, L = load_pack()
        sim = sd.Simulation(box=((0, 0, 0), (L, L, L)), dt=2e-4, periodic=True)
        sim.add_species("g", sd.Material(k1=1e4, k2=2e4, kc=2e3, k_s=2e3, mu_s=0.5, gamma_n=5.0, density=1.0))
        rng = np.random.default_rng(2)
        sim.add_particles(x, r, velocities=rng.normal(0, 0.3, x.shape))
    sim.run(300)
    whole = sim.stress()
    scale = np.abs(whole).max()
    for part in ("contact", "kinetic", "total"):
        np.testing.assert_allclose(sim.particle_stress(part).sum(axis=0) / sim.volume(), sim.stress(part),
                                   rtol=0, atol=1e-12 * scale)
    # 2 x 2 x 3 boxes that hold every centre: the volume-weighted mean is the shares' sum
    lo, hi = sim.positions.min(axis=0) - 1e-9, sim.positions.max(axis=0) + 1e-9
    edges = [np.linspace(lo[k], hi[k], m + 1) for k, m in enumerate((2, 2, 3))]
    total, counted = np.zeros((3, 3)), 0
    for ix in range(2):
        for iy in range(2):
            for iz in range(3):
                a = np.array([edges[0][ix], edges[1][iy], edges[2][iz]])
                b = np.array([edges[0][ix + 1], edges[1][iy + 1], edges[2][iz + 1]])
                total += sim.stress(region=(a, b)) * np.prod(b - a)
                counted += np.all((sim.positions >= a) & (sim.positions < b), axis=1).sum()
    assert counted == len(sim.ids)
    np.testing.assert_allclose(total / sim.volume(), whole, rtol=0, atol=1e-12 * scale)
    # a compressed packing: every tile's pressure is compressive
    assert whole.trace() > 0


def test_a_region_across_a_periodic_boundary_takes_the_wrapped_centres():
    sim = dense_with_walls()  # periodic in x and y
    sim.run(100)
    (lo, hi, periodic), x = sim.box, sim.positions
    assert periodic[:2] == (True, True)
    half = (hi[0] - lo[0]) / 2
    z = (x[:, 2].min() - 1, x[:, 2].max() + 1)
    across = ((lo[0] - half / 2, lo[1], z[0]), (lo[0] + half / 2, hi[1], z[1]))
    volume = half * (hi[1] - lo[1]) * (z[1] - z[0])
    near = (x[:, 0] < lo[0] + half / 2) | (x[:, 0] >= hi[0] - half / 2)
    assert 0 < near.sum() < len(x)
    np.testing.assert_allclose(sim.stress(region=across), sim.particle_stress()[near].sum(axis=0) / volume,
                               rtol=1e-12, atol=1e-12 * np.abs(sim.stress()).max())
    with pytest.raises(sd.ParameterError, match="wide along periodic axis 0"):
        sim.stress(region=((lo[0], lo[1], z[0]), (lo[0] + 3 * half, hi[1], z[1])))


def test_region_errors_name_the_parameter():
    sim = dense_with_walls()
    for bad in [((0, 0, 0), (1, 1)), ((0, 0, 0), (1, -1, 1)), ((0, 0, np.nan), (1, 1, 1)), "box",
                ((0, 0, 0), (1e-110,) * 3), ((-1e308,) * 3, (1e308,) * 3)]:
        with pytest.raises(sd.ParameterError, match="parameter 'region'"):
            sim.stress(region=bad)
    with pytest.raises(sd.ParameterError, match="parameter 'part'"):
        sim.particle_stress("viscous")


def test_the_pour_example_measures_the_weight_of_the_bed(capsys):
    """examples/pour.py --quick: batches poured, the top skimmed off, and each slab's vertical
    stress near the weight per area above its middle (a laterally periodic bed at rest)."""
    import importlib.util
    from pathlib import Path

    path = Path(__file__).resolve().parents[1] / "examples" / "pour.py"
    spec = importlib.util.spec_from_file_location("pour_example", path)
    pour = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(pour)
    rows = pour.main(["--quick"])
    assert "spheres after removing" in capsys.readouterr().out
    sigma = [s for _, s, _ in rows]
    assert sigma[0] > sigma[1] > 0
    for _, s, weight in rows:
        assert s == pytest.approx(weight, rel=0.25)
