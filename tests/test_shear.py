"""A sheared periodic box (`Simulation.shear_rate`, the tilted cell). References: a squeezed
simple cubic lattice under affine simple shear (each tilted bond's force k (1 - d0 sqrt(1 +
s^2)) - gamma_n v_n in closed form, the shear stress its share r_a r_b / |r| over the volume,
the tilt s L), the energy ledger against the losses booked by mechanism (independent code),
lattice vectors for the unwrapped positions across flips, and a restart or a killed and
rerun config against the straight run. The core crate's tests add the contact set against
a brute-force search over the tilted cell's images and the bits for 1 and 2 threads.
"""
from pathlib import Path

import numpy as np
import pytest

import sinterdem as sd
from sinterdem import ConfigError
from sinterdem.config import load_config, run_case
from sinterdem.errors import ParameterError
from sinterdem.io import read_csv

from conftest import kill_and_rerun

ROOT = Path(__file__).resolve().parents[1]
K, GAMMA, D0 = 1e4, 2.0, 0.98


def squeezed_lattice():
    L = 4 * D0
    sim = sd.Simulation(box=((0, 0, 0), (L, L, L)), dt=1e-4, periodic=(True, True, True), seed=1)
    sim.add_species("s", sd.Material(k1=K, k2=K, kc=0.0, gamma_n=GAMMA, density=1.0))
    g = np.stack(np.meshgrid(*[np.arange(4)] * 3, indexing="ij"), -1).reshape(-1, 3) + 0.5
    sim.add_particles(g * D0, np.full(len(g), 0.5))
    return sim


def test_a_sheared_lattice_has_the_closed_form_shear_stress_tilt_and_work():
    sim = squeezed_lattice()
    g = 1.0
    sim.shear_rate = (0, g, 0)  # dv_x/dz: the cell's c edge tilts along x
    assert np.array_equal(sim.shear_rate, [0, g, 0])
    sim.track_losses = True
    e0 = sim.energies()
    sim.run(2000)
    s = g * 0.2
    L = 4 * D0
    assert sim.tilt == pytest.approx([0, s * L, 0], abs=1e-12)
    assert sim.shear_strain == pytest.approx([0, s, 0], rel=1e-12)
    q = np.sqrt(1 + s * s)
    f = K * (1 - D0 * q) - GAMMA * g * s * D0 / q
    sigma = sim.stress("contact")
    tau = 64 * f * s * D0 / q / L**3
    # (stresses positive in compression: the squeezed bonds, tilted along +x, give sigma_xz > 0,
    # an effect of their prestress; a packing's force chains along the shear's compressive
    # direction give sigma_xz < 0, as in the example below)
    assert sigma[0, 2] == pytest.approx(tau, rel=1e-9)
    assert sigma[2, 0] == pytest.approx(tau, rel=1e-9)
    assert sigma[0, 1] == pytest.approx(0, abs=1e-9 * K)
    stored = 64 * 0.5 * K * ((1 - D0 * q) ** 2 - (1 - D0) ** 2)
    viscous = 64 * GAMMA * g * D0**2 * (s - np.arctan(s))
    assert sim.box_work == pytest.approx(stored + viscous, rel=1e-4)
    en = sim.energies()
    assert en["external_work"] - e0["external_work"] == pytest.approx(sim.box_work, rel=1e-12)
    assert en["dissipated_viscous"] == pytest.approx(viscous, rel=2e-3)


def gas(seed=2):
    rng = np.random.default_rng(seed)
    g = np.stack(np.meshgrid(*[np.arange(6)] * 3, indexing="ij"), -1).reshape(-1, 3) + 0.5
    pos = g * (7.0 / 6) + rng.uniform(-0.05, 0.05, g.shape)
    sim = sd.Simulation(box=((0, 0, 0), (7, 7, 7)), dt=1e-4, periodic=(True, True, True), seed=seed)
    sim.add_species("g", sd.Material(k1=1e4, k2=2e4, kc=1e3, phi_f=0.05, k_s=2e3, mu_s=0.5,
                                     gamma_n=5.0, gamma_t=1.0, gamma_b=2.0, density=1.0))
    sim.add_particles(pos, rng.uniform(0.45, 0.55, len(pos)))
    sim.velocities = rng.normal(0, 1.0, (len(pos), 3))
    return sim


def test_a_steady_shear_flips_the_cell_keeps_unwrapped_positions_and_restarts_exactly(tmp_path):
    sim = gas()
    sim.track_losses = True
    sim.shear_rate = (6.0, 0, 0)
    sim.run(500)
    half = tmp_path / "half.sdr"
    sim.save(half)
    u0 = sim.by_id(sim.unwrapped_positions)
    tilts = []
    for _ in range(10):
        sim.run(100)
        tilts.append(sim.tilt[0])
    # 0.9 of strain after 1500 steps: the tilt passed half of L_x and flipped
    assert sim.shear_strain[0] == pytest.approx(0.9, rel=1e-12)
    assert min(tilts) < 0 < max(tilts) and np.all(np.abs(tilts) <= 3.5 + 1e-12)
    u1 = sim.by_id(sim.unwrapped_positions)
    # the unwrapped positions move continuously: by the particles' own motion and the flow
    assert np.max(np.abs(u1 - u0)) < 7.0
    lo, hi, _ = sim.box
    # unwrapped minus stored: whole edge vectors
    n = sim.images.astype(float)
    d = sim.unwrapped_positions - sim.positions
    xy = sim.tilt[0]
    assert d[:, 1] == pytest.approx(n[:, 1] * 7.0, abs=1e-9)
    assert d[:, 0] == pytest.approx(n[:, 0] * 7.0 + n[:, 1] * xy, abs=1e-9)
    en = sim.energies()
    booked = sum(en[f"dissipated_{k}"] for k in ("viscous", "friction", "plastic", "background"))
    assert en["dissipated"] == pytest.approx(booked, rel=1e-3)
    again = sd.Simulation.load(half)
    again.run(1000)
    assert np.array_equal(again.positions, sim.positions)
    assert np.array_equal(again.tilt, sim.tilt) and again.box_work == sim.box_work
    assert np.array_equal(again.shear_strain, sim.shear_strain)


def test_the_tilted_cell_is_drawn_for_paraview(tmp_path):
    """VTKSeries's cell file is the tilted cell the particles are wrapped into: every
    centre's fractional coordinates in its corners' frame lie in [0, 1), and its stress is
    the sample's."""
    meshio = pytest.importorskip("meshio")
    sim = squeezed_lattice()
    sim.shear_rate = (0.5, 1.0, 0.0)
    sim.run(2000)
    assert np.all(np.abs(sim.tilt[:2]) > 0.1)
    sd.writers.VTKSeries(tmp_path / "vtk").write(sim)
    cell = meshio.read(next((tmp_path / "vtk").glob("cell_*.vtu")))
    p = cell.points
    lo, hi, _ = sim.box
    a, b, c = p[1] - p[0], p[3] - p[0], p[4] - p[0]
    xy, xz, yz = sim.tilt
    assert np.allclose([a, b, c], [[hi[0] - lo[0], 0, 0], [xy, hi[1] - lo[1], 0], [xz, yz, hi[2] - lo[2]]],
                       rtol=0, atol=1e-12)
    assert np.allclose(p[6], p[0] + a + b + c, rtol=0, atol=1e-12)
    frac = np.linalg.solve(np.array([a, b, c]).T, (sim.positions - p[0]).T).T
    assert np.all(frac >= -1e-12) and np.all(frac < 1 + 1e-12)
    assert cell.cell_data["stress"][0].reshape(3, 3) == pytest.approx(sim.stress(), rel=1e-12)
    assert cell.cell_data["volume"][0][0] == pytest.approx(np.prod(hi - lo), rel=1e-12)


def test_a_shear_rate_is_refused_by_name():
    walled = sd.Simulation(box=((0, 0, 0), (4, 4, 4)), dt=1e-4, periodic=(True, True, False), seed=1)
    walled.add_species("s", sd.Material(k1=K, k2=K, density=1.0))
    with pytest.raises(ParameterError, match=r"shear_rate\[1\] \(xz\).*axes x and z periodic"):
        walled.shear_rate = (0, 1, 0)
    with pytest.raises(ParameterError, match=r"shear_rate\[0\].*finite"):
        walled.shear_rate = (float("nan"), 0, 0)
    with pytest.raises(ParameterError, match=r"\|g\| dt <= 1e-3"):
        walled.shear_rate = (1e6, 0, 0)
    with pytest.raises(ParameterError, match="shear_rate"):
        walled.shear_rate = (1, 0)
    walled.shear_rate = (1, 0, 0)  # xy between walls in z
    assert np.array_equal(walled.shear_rate, [1, 0, 0])


SHEAR = (ROOT / "examples" / "simple_shear.toml").read_text()


def shortened(tmp_path):
    text = SHEAR.replace("steps = 4000", "steps = 1000")
    text = text.replace("steps = 24000", "steps = 6000").replace("vtk = 4000", "vtk = 0\nrestart_every_s = 0.02")
    text = text.replace("thermo = 500", "thermo = 100")
    p = tmp_path / "shear.toml"
    p.write_text(text)
    return p


def test_a_shear_stage_records_its_strain_and_a_killed_run_resumes_it_unchanged(tmp_path):
    """The shortened example: the thermo's gamma_xz is the rate times the stage's time, the
    shear stress resists the shear; killed inside the shear stage and rerun, the run gives the
    uninterrupted run's rows and state bit for bit."""
    case = shortened(tmp_path)
    ref = tmp_path / "ref"
    run_case(load_config(case), ref, progress=False)
    thermo, _ = read_csv(ref / "thermo.csv")
    shear = thermo["stage"] == 2
    t0 = thermo["time"][shear][0] - 100 * 1e-4
    assert thermo["gamma_xz"][shear] == pytest.approx(0.5 * (thermo["time"][shear] - t0), rel=1e-9)
    assert not thermo["gamma_xy"].any() and not thermo["gamma_yz"].any()
    # (compression-positive stresses: the contacts resist dv_x/dz > 0 with sigma_xz < 0)
    assert np.all(thermo["sigma_xz"][shear][-20:] < 0)
    end = sd.Simulation.load(ref / "restart.restart")
    assert end.tilt[1] != 0 and end.shear_rate[1] == 0.5
    run = tmp_path / "run"
    kill_and_rerun(case, run, len(thermo["step"]), 0.85, "shear")
    assert (run / "thermo.csv").read_text() == (ref / "thermo.csv").read_text()
    a, b = sd.Simulation.load(ref / "restart.restart"), sd.Simulation.load(run / "restart.restart")
    assert a.step == b.step and a.box_work == b.box_work and np.array_equal(a.tilt, b.tilt)
    for k in ("positions", "velocities", "angular_velocities"):
        assert np.array_equal(a.by_id(getattr(a, k)), b.by_id(getattr(b, k))), k


def test_a_config_shear_across_a_bounded_axis_is_refused_when_read(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text(SHEAR.replace("periodic = [true, true, true]", "periodic = [true, true, false]")
                   .replace('strain_rate = [-0.3, -0.3, -0.3]', 'strain_rate = [-0.3, -0.3, 0.0]')
                   .replace('box_servo = { target = 400.0, max_rate = 0.3, every = 50 }',
                            'box_servo = { target = 400.0, max_rate = 0.3, axes = "xy", every = 50 }')
                   .replace('axes = "z"', 'axes = "x"'))
    with pytest.raises(ConfigError, match=r"stage\[2\]\.shear_rate\[1\]: 0\.5 is invalid: allowed 0 \(the xz "
                                          r"shear needs axes x and z periodic\)"):
        load_config(bad)


def test_regions_that_tile_a_tilted_box_sum_to_its_stress():
    """The rectangle lo..hi is a fundamental domain of the tilted cell's images too (shift by
    c into z, by b into y, by a into x), so eight boxes that tile it hold every particle once:
    their stresses times their volumes sum to the whole box's."""
    sim = gas(seed=3)
    sim.shear_rate = (2.0, -1.5, 1.0)
    sim.run(1500)
    assert np.all(np.abs(sim.tilt) > 0.1)
    lo, hi, _ = sim.box
    mid = 0.5 * (lo + hi)
    total = np.zeros((3, 3))
    for corner in np.ndindex(2, 2, 2):
        a = np.where(corner, mid, lo)
        b = np.where(corner, hi, mid)
        total += sim.stress(region=(a, b)) * np.prod(b - a)
    assert total == pytest.approx(sim.stress() * sim.volume(), rel=1e-9, abs=1e-9 * np.abs(sim.stress()).max())
    # a region across the faces holds the particles one of whose images (any whole edge
    # vectors, searched here up to two of each) lies in it: taking each coordinate modulo its
    # length alone, as for a rectangular box, gets the wrong ones near the tilted faces
    L = hi - lo
    a, b = lo + np.array([0.7, 0.8, 0.1]) * L, lo + np.array([1.2, 1.3, 0.6]) * L
    xy, xz, yz = sim.tilt
    h = np.array([[L[0], xy, xz], [0.0, L[1], yz], [0.0, 0.0, L[2]]])
    x = sim.positions
    inside = np.zeros(len(x), dtype=bool)
    for n in np.ndindex(5, 5, 5):
        xi = x + h @ (np.array(n) - 2.0)
        inside |= np.all((xi >= a) & (xi < b), axis=1)
    assert 20 < inside.sum() < len(x) - 20
    expect = sim.particle_stress()[inside].sum(axis=0) / np.prod(b - a)
    assert sim.stress(region=(a, b)) == pytest.approx(expect, rel=1e-12, abs=1e-12)
