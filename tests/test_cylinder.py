"""Cylindrical walls through the API and configs (`Simulation.add_cylinder`). References: a
sphere resting in a die (k delta = m g: its centre's height and the wall's force in closed
form), the energy ledger of a spinning drum against the losses booked by mechanism
(independent code), pi R^2 H for the sample's volume, a restart against the straight run, and
the quads drawn for ParaView lying on the cylinder. The core crate's tests add the geometry
in closed form, a rebound from a post, a radius servo and the bits for 1 and 2 threads.
"""
from pathlib import Path

import numpy as np
import pytest

import sinterdem as sd
from sinterdem import ConfigError
from sinterdem.config import load_config, run_case
from sinterdem.errors import ParameterError, StateError
from sinterdem.io import read_csv

ROOT = Path(__file__).resolve().parents[1]
MAT = sd.Material(k1=1e4, k2=1e4, kc=0.0, gamma_n=2.0, k_s=2e3, mu_s=0.5, mu_d=0.5, gamma_t=0.5,
                  k_r=1e3, mu_r=0.1, gamma_r=0.1, density=1.0, coulomb="abs_normal_force")


def die(**kw):
    sim = sd.Simulation(box=((0, 0, 0), (4, 4, 2)), dt=1e-4, periodic=(False, False, True), **kw)
    sim.add_species("s", MAT)
    return sim


def test_a_sphere_rests_in_a_die_on_the_overlap_that_carries_its_weight():
    sim = die(gravity=(0, -10, 0))
    sim.set_species_material("s", sd.Material(**{**MAT.as_dict(), "gamma_b": 5.0}))
    w = sim.add_cylinder("z", (2, 2, 0), 1.5, MAT, name="die")
    assert (w.shape, w.radius, w.inside, w.spin) == ("cylinder", 1.5, True, 0.0)
    assert "cylinder along z" in repr(w)
    sim.add_particles([[2.0, 1.0, 1.0]], [0.3])
    sim.run(40_000)
    mg = sim.masses[0] * 10.0
    y = sim.positions[0, 1]
    assert y == pytest.approx(2.0 - (1.5 - 0.3 + mg / 1e4), abs=1e-9)
    assert w.normal_force == pytest.approx(mg, rel=1e-6)
    np.testing.assert_allclose(w.force, [0, -mg, 0], atol=1e-6 * mg)
    area = 2 * np.pi * 1.5 * 2.0
    assert w.area == pytest.approx(area, rel=1e-12)
    assert w.stress == pytest.approx(mg / area, rel=1e-6)
    assert sim.volume() == pytest.approx(np.pi * 1.5**2 * 2.0, rel=1e-12)
    # the ParaView quads lie on the cylinder, between the sample's bounds along z
    q = w.surface(segments=12)
    assert q.shape == (12, 4, 3)
    np.testing.assert_allclose(np.hypot(q[..., 0] - 2, q[..., 1] - 2), 1.5, rtol=1e-12)
    assert set(np.unique(q[..., 2])) == {0.0, 2.0}
    # each quad's normal (by its corners' order) points into the die
    n = np.cross(q[:, 1] - q[:, 0], q[:, 2] - q[:, 1])
    centre = q.mean(axis=1)
    assert np.all(np.einsum("ij,ij->i", n, np.array([2, 2, 0]) + [0, 0, 1] * centre - centre) > 0)


def drum(spin, dt=1e-4, threads=1):
    sim = die(gravity=(0, -10, 0), threads=threads)
    sim.dt = dt
    g = np.stack(np.meshgrid(np.arange(5), np.arange(4), np.arange(3), indexing="ij"), -1).reshape(-1, 3)
    pos = np.array([1.2, 1.2, 0.35]) + g * [0.4, 0.4, 0.65]
    rng = np.random.default_rng(7)
    sim.add_particles(pos, 0.16 + 0.03 * rng.random(len(pos)))
    sim.add_cylinder(2, (2, 2, 0), 1.5, MAT, spin=spin, name="drum")
    return sim


def test_a_spinning_drum_drives_the_bed_and_its_work_balances_the_booked_losses():
    sim = drum(3.0)
    sim.track_losses = True
    sim.run(10_000)
    e = sim.energies()
    w = sim.wall("drum")
    assert w.spin == 3.0 and w.torque != 0.0
    # the particles' torque on the drum opposes its spin: it does positive work on them
    assert w.torque < 0 and w.work > 0.5 * e["dissipated"]
    booked = sum(e[f"dissipated_{k}"] for k in ("viscous", "friction", "plastic", "background"))
    # 3.0e-3 of it at this dt, first order in dt as for a bed in a box of planes (core tests)
    assert booked == pytest.approx(e["dissipated"], rel=5e-3)
    # the bed is carried up the rising side: its centre of mass moves off the vertical axis
    # (the drum turns counter-clockwise about +z, so the bed rides up towards +x)
    assert sim.positions[:, 0].mean() > 2.05
    w.spin = 0.0
    assert w.spin == 0.0
    with pytest.raises(ParameterError, match="spin"):
        w.spin = float("nan")


def test_a_drum_restarts_bit_for_bit_with_its_shape_and_names(tmp_path):
    a = drum(3.0)
    a.run(1500)
    a.save(tmp_path / "d.restart")
    b = sd.Simulation.load(tmp_path / "d.restart", threads=2)
    assert [w.name for w in b.walls] == ["drum"]
    wb = b.wall("drum")
    assert (wb.shape, wb.radius, wb.inside, wb.spin) == ("cylinder", 1.5, True, 3.0)
    for s in (a, b):
        s.run(1500)
    assert np.array_equal(a.positions, b.positions)
    assert np.array_equal(a.velocities, b.velocities)
    assert a.wall("drum").work == wb.work and a.wall("drum").torque == wb.torque


def test_cylinders_that_cannot_be_are_refused_by_name():
    sim = die()
    with pytest.raises(ParameterError, match="cylinder axis 'w'"):
        sim.add_cylinder("w", (2, 2, 0), 1.0, MAT)
    with pytest.raises(ParameterError, match="axis z is periodic"):
        sim.add_cylinder("x", (0, 2, 1), 1.0, MAT)
    with pytest.raises(ParameterError, match="cylinder radius.*at most 2e0"):
        sim.add_cylinder("z", (2, 2, 0), 2.5, MAT)
    with pytest.raises(ParameterError, match="cylinder radius"):
        sim.add_cylinder("z", (2, 2, 0), -1.0, MAT)
    plane = sim.add_wall((1, 0, 0), (0, 0, 0), MAT, name="p")
    assert (plane.shape, plane.radius, plane.torque) == ("plane", None, 0.0)
    with pytest.raises(ParameterError, match="a plane does not spin"):
        plane.spin = 1.0
    sim.add_cylinder("z", (2, 2, 0), 0.5, MAT, inside=False, name="post")
    with pytest.raises(ParameterError, match="name 'post' is taken"):
        sim.add_cylinder("z", (2, 2, 0), 0.5, MAT, inside=False, name="post")
    # a refused spin, area or motion leaves no wall behind (the core checks before it adds)
    n = sim._core.n_walls()
    refused = ((dict(area=-1.0), "area"), (dict(motion=sd.Servo(target=1.0, gain=-1.0, max_speed=1.0)), "gain"),
               (dict(motion="up"), "wall motion"))
    for kw, what in refused + ((dict(spin=float("nan")), "spin"),):
        with pytest.raises(ParameterError, match=what):
            sim.add_cylinder("z", (2, 2, 0), 1.0, MAT, name="ghost", **kw)
    for kw, what in refused:
        with pytest.raises(ParameterError, match=what):
            sim.add_wall((0, 1, 0), (0, 0, 0), MAT, name="ghost", **kw)
    assert sim._core.n_walls() == n == len(sim.walls)
    sim.add_particles([[2.1, 2.0, 1.0]], [0.3])
    with pytest.raises(StateError, match="inside the post"):
        sim.run(1)


def test_the_outputs_draw_and_record_a_cylinder(tmp_path):
    sim = drum(3.0)
    th = sd.writers.Thermo(tmp_path / "t.csv", sim)
    vtk = sd.writers.VTKSeries(tmp_path / "vtk")
    sim.add_writer(th, sd.Periodic(500))
    sim.add_writer(vtk, sd.Periodic(3000))
    sim.run(6000)
    sim.close()
    t, _ = read_csv(tmp_path / "t.csv")
    for c in ("drum_radius", "drum_torque", "drum_force_n", "drum_stress"):
        assert c in t
    assert t["drum_radius"][-1] == 1.5 and t["drum_torque"][-1] != 0
    meshio = pytest.importorskip("meshio")
    m = meshio.read(sorted((tmp_path / "vtk").glob("walls_*.vtu"))[-1])
    assert sum(len(c.data) for c in m.cells) == 48
    assert set(np.concatenate(m.cell_data["wall"]).tolist()) == {0}


def test_a_config_compacts_powder_in_a_die(tmp_path):
    out = tmp_path / "die"
    cfg = load_config(ROOT / "examples" / "die_compaction.toml")
    run_case(cfg, out)
    t, _ = read_csv(out / "thermo.csv")
    # the punch's stress reaches its target; the die's confining pressure over it is the
    # powder's lateral stress ratio K
    punch, wall, floor = t["punch_stress"][-1], t["die_stress"][-1], t["floor_stress"][-1]
    assert punch == pytest.approx(500.0, rel=0.01)
    assert 0.1 < wall / punch < 1.0
    # (the punch and the floor take the die's cross-section for their stress)
    assert floor < punch, "the die's friction carries part of the load (Janssen)"
    assert t["die_radius"][-1] == t["die_radius"][0] == 1.5
    # the bed at rest: the walls carry its weight, the die's share by friction along z
    sim = sd.Simulation.load(out / "restart.restart")
    f = sum(w.force for w in sim.walls)
    weight = sim.masses.sum() * 10.0
    np.testing.assert_allclose(f, [0, 0, -weight], atol=1e-3 * weight)
    assert sim.wall("die").force[2] < -0.05 * weight


def test_a_config_cylinder_needs_its_keys_and_no_plane_keys(tmp_path):
    base = (ROOT / "examples" / "die_compaction.toml").read_text()
    bad = base.replace('shape = "cylinder"', 'shape = "cylinder"\nnormal = [0, 0, 1]', 1)
    (tmp_path / "a.toml").write_text(bad)
    with pytest.raises(ConfigError, match=r"wall\[0\]\.normal.*not used when shape = 'cylinder'"):
        load_config(tmp_path / "a.toml")
    bad = base.replace("radius = 1.5\n", "", 1)
    (tmp_path / "b.toml").write_text(bad)
    with pytest.raises(ConfigError, match=r"wall\[0\]\.radius.*missing required value"):
        load_config(tmp_path / "b.toml")
    bad = base.replace('name = "punch"', 'name = "punch"\nspin = 1.0', 1)
    (tmp_path / "c.toml").write_text(bad)
    with pytest.raises(ConfigError, match=r"wall\[2\]\.spin.*not used when shape = 'plane'"):
        load_config(tmp_path / "c.toml")
    bad = base.replace('walls.punch.motion = { kind = "linear"', 'walls.punch.spin = 1.0\nwalls.punch.motion = { kind = "linear"', 1)
    (tmp_path / "d.toml").write_text(bad)
    with pytest.raises(ConfigError, match=r"walls\.punch\.spin.*only a cylinder spins: 'punch' is a plane"):
        load_config(tmp_path / "d.toml")
    # a packing region that reaches into the die, and a lattice past its region, are refused
    # when built, naming what to change
    bad = base.replace("lo = [0.7, 0.7, 0.2]\nhi = [2.7, 2.7, 11.8]", "lo = [0.2, 0.2, 0.2]\nhi = [3.2, 3.2, 11.8]")
    assert bad != base
    (tmp_path / "f.toml").write_text(bad)
    with pytest.raises(ConfigError, match=r"particles reach into wall\[0\] \('die'.*packing\.lo and packing\.hi"):
        run_case(load_config(tmp_path / "f.toml"), tmp_path / "f")
    drum = (ROOT / "examples" / "drum.toml").read_text().replace("spacing = 0.4", "spacing = 0.6")
    (tmp_path / "g.toml").write_text(drum)
    with pytest.raises(ConfigError, match=r"packing\.spacing: .* reach past the region.*allowed spacing <= 0\.4 m"):
        run_case(load_config(tmp_path / "g.toml"), tmp_path / "g")
    # a die that does not fit in the box is refused when built, naming the wall
    bad = base.replace("radius = 1.5\n", "radius = 1.8\n", 1)
    (tmp_path / "e.toml").write_text(bad)
    with pytest.raises(ConfigError, match=r"wall\[0\] \('die'\).*cylinder radius"):
        run_case(load_config(tmp_path / "e.toml"), tmp_path / "e")


def test_a_stage_spins_a_cylinder(tmp_path):
    base = (ROOT / "examples" / "die_compaction.toml").read_text()
    short = (base.replace("steps = 15000\n", "steps = 100\n").replace("max_steps = 40000", "max_steps = 100")
             .replace('walls.punch.motion = { kind = "servo"', 'walls.die.spin = 2.0\nwalls.punch.motion = { kind = "servo"'))
    (tmp_path / "s.toml").write_text(short)
    run_case(load_config(tmp_path / "s.toml"), tmp_path / "s")
    sim = sd.Simulation.load(tmp_path / "s" / "restart.restart")
    assert sim.wall("die").spin == 2.0 and sim.wall("punch").spin == 0.0



def test_the_drums_torque_is_what_changes_the_beds_angular_momentum():
    """About the drum's axis the pair forces and couples cancel, so the bed's angular
    momentum L changes by the time integral of the drum's torque on it (minus `torque`)
    plus gravity's, -g sum m (x - x_axis) (gravity along -y): both sides from independent
    quantities, L from positions, velocities and spins, the torque from the contacts.
    Velocity Verlet makes it exact to rounding: each half kick adds h F/m and h T/I, and the
    drift x + dt v moves along v."""
    sim = drum(1.0)  # Froude number Omega^2 R / g = 0.15: the bed rolls, it does not centrifuge
    sim.run(8000)  # the bed falls, then is carried up the rising side
    # (the arrays are read anew each time: a rebuild reorders the particles)
    def momentum():
        p, v, m = sim.positions - [2.0, 2.0, 0.0], sim.velocities, sim.masses
        spin = 0.4 * m * sim.radii**2 * sim.angular_velocities[:, 2]
        return float(np.sum(m * (p[:, 0] * v[:, 1] - p[:, 1] * v[:, 0])) + np.sum(spin))

    def torque_on_bed():
        return -sim.wall("drum").torque - 10.0 * float(np.dot(sim.masses, sim.positions[:, 0] - 2.0))

    l0, t0, impulse, scale = momentum(), torque_on_bed(), 0.0, 0.0
    for _ in range(3000):
        sim.run(1)
        t1 = torque_on_bed()
        impulse += 0.5 * (t0 + t1) * sim.dt
        scale += abs(sim.wall("drum").torque) * sim.dt
        t0 = t1
    assert sim.wall("drum").torque < 0, "the bed resists the spin"
    assert momentum() - l0 == pytest.approx(impulse, abs=1e-9 * scale)


def test_the_drum_example_turns_its_bed(tmp_path):
    run_case(load_config(ROOT / "examples" / "drum.toml"), tmp_path / "drum")
    t, _ = read_csv(tmp_path / "drum" / "thermo.csv")
    rot = t["stage"] == 1
    # the bed resists the spin, and the drum's work is positive and paid for by the torque
    assert np.mean(t["drum_torque"][rot]) < 0
    assert t["W_ext"][-1] > 0 and t["W_ext"][0] == 0
    # (thermo samples every 500 steps: a coarse integral of -torque times the spin)
    coarse = -np.sum(t["drum_torque"][rot]) * 500 * 1e-4 * 1.0
    assert t["W_ext"][-1] == pytest.approx(coarse, rel=0.2)
