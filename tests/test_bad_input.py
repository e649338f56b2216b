"""Bad input is refused with sinterdem's own errors, each naming the parameter at fault
(sinterdem/errors.py: "Every message names the parameter ... and the allowed range"); a run
that goes bad stops with UnstableError naming the particle and the step, after flushing the
writers; nothing ever surfaces as a panic (InternalError or pyo3's PanicException)."""
import math
import time
import re

import numpy as np
import pytest

import sinterdem as sd
from sinterdem import contact

BASE = dict(k1=1e4, k2=2e4)
NAN, INF = float("nan"), float("inf")


def sim_(periodic=False, box=10.0, dt=1e-4, **kw):
    sim = sd.Simulation(box=((0, 0, 0), (box, box, box)), dt=dt, periodic=periodic, **kw)
    sim.add_species("g", sd.Material(k1=1e4, k2=1e4, density=1.0))
    return sim


def names(excinfo, name):
    msg = str(excinfo.value)
    assert f"'{name}'" in msg, msg
    return msg


# ----------------------------------------------------------------------------- materials


@pytest.mark.parametrize("kw,name", [
    (dict(k1=-1.0), "k1"), (dict(k1=0.0), "k1"), (dict(k1=NAN), "k1"), (dict(k1=INF, k2=INF), "k1"),
    (dict(k2=5e3), "k2"),  # k1 > k2
    (dict(k2=NAN), "k2"),
    (dict(kc=-1.0), "kc"), (dict(kc=NAN), "kc"),
    (dict(phi_f=0.0), "phi_f"), (dict(phi_f=-0.1), "phi_f"), (dict(phi_f=1.0 + 1e-12), "phi_f"), (dict(phi_f=NAN), "phi_f"),
    (dict(k_s=-1.0), "k_s"), (dict(k_r=-1.0), "k_r"), (dict(k_o=-1.0), "k_o"),
    (dict(mu_s=-0.1), "mu_s"), (dict(mu_s=0.1, mu_d=0.2), "mu_d"), (dict(mu_r=NAN), "mu_r"), (dict(mu_o=-1.0), "mu_o"),
    (dict(gamma_n=-1.0), "gamma_n"), (dict(gamma_t=NAN), "gamma_t"), (dict(gamma_r=-1.0), "gamma_r"),
    (dict(gamma_o=INF), "gamma_o"), (dict(gamma_b=-1.0), "gamma_b"), (dict(gamma_br=NAN), "gamma_br"),
    (dict(density=0.0), "density"), (dict(density=NAN), "density"),
    (dict(coulomb="sometimes"), "coulomb"), (dict(kc="0.5"), "kc"), (dict(k_s=True), "k_s"),
])
def test_material_parameter_errors_name_the_parameter(kw, name):
    with pytest.raises(sd.ParameterError) as ei:
        sd.Material(**{**BASE, **kw})
    names(ei, name)


def test_material_limits_are_allowed():
    sd.Material(k1=1.0, k2=1.0, phi_f=1.0)  # k1 = k2 (linear spring), phi_f = 1
    sd.Material(k1=1.0, k2=2.0, phi_f=1e-9, kc=0.0, mu_s=0.3, mu_d=0.3)


def test_replace_with_unknown_keyword():
    with pytest.raises(sd.ParameterError) as ei:
        sd.Material(**BASE).replace(mu=0.3)
    assert "mu" in str(ei.value)


def test_unknown_material_keyword_is_a_parameter_error():
    with pytest.raises(sd.ParameterError) as ei:
        sd.Material(k1=1e4, k2=2e4, mu=0.3)
    names(ei, "mu")


def test_material_errors_at_every_entry_point():
    sim = sim_()
    sim.add_particles([[5, 5, 5]], 0.5)
    bad = {**BASE, "k1": 3e4}
    with pytest.raises(sd.ParameterError) as ei:
        sim._core.add_species(bad)
    names(ei, "k2")
    with pytest.raises(sd.ParameterError) as ei:
        sim._core.set_pair_material(0, 0, {**BASE, "phi_f": 2.0})
    names(ei, "phi_f")
    with pytest.raises(sd.ParameterError) as ei:
        sd._core.validate_material({**BASE, "friction": 0.5})
    names(ei, "friction")


# ----------------------------------------------------------------------------- particles


@pytest.mark.parametrize("r", [0.0, -0.5, NAN, INF])
def test_bad_radius(r):
    sim = sim_()
    with pytest.raises(sd.ParameterError) as ei:
        sim.add_particles([[2, 2, 2], [5, 5, 5]], [0.5, r])
    names(ei, "radius[1]")
    assert sim.n == 0  # nothing was added
    sim.add_particles([[2, 2, 2], [5, 5, 5]], [0.5, 0.5])
    with pytest.raises(sd.ParameterError) as ei:
        sim.radii = [0.5, r]
    names(ei, "radius[1]")
    assert np.array_equal(sim.radii, [0.5, 0.5])


@pytest.mark.parametrize("bad", [NAN, INF])
def test_non_finite_positions_and_velocities(bad):
    sim = sim_()
    with pytest.raises(sd.ParameterError) as ei:
        sim.add_particles([[2, 2, 2], [5, bad, 5]], 0.5)
    names(ei, "position[1]")
    with pytest.raises(sd.ParameterError) as ei:
        sim.add_particles([[2, 2, 2], [5, 5, 5]], 0.5, velocities=[[0, 0, 0], [bad, 0, 0]])
    names(ei, "velocity[1]")
    sim.add_particles([[2, 2, 2], [5, 5, 5]], 0.5)
    for attr, key in (("positions", "positions[1]"), ("velocities", "velocities[1]"),
                      ("angular_velocities", "angular velocities[1]")):
        with pytest.raises(sd.ParameterError) as ei:
            setattr(sim, attr, [[1, 1, 1], [1, bad, 1]])
        names(ei, key)


@pytest.mark.parametrize("axis", [0, 1, 2])
@pytest.mark.parametrize("x", [-0.01, 10.01])
def test_position_outside_a_bounded_box(axis, x):
    sim = sim_(periodic=False)
    p = np.array([[5.0, 5.0, 5.0], [5.0, 5.0, 5.0]])
    p[1, axis] = x
    with pytest.raises(sd.ParameterError) as ei:
        sim.add_particles(p, 0.5)
    msg = names(ei, "position[1]")
    assert f"axis {axis}" in msg


def test_position_outside_a_periodic_axis_is_wrapped():
    sim = sim_(periodic=(True, False, False))
    sim.add_particles([[-2.5, 5, 5]], 0.5)
    assert sim.positions[0, 0] == pytest.approx(7.5)


def test_positions_setter_outside_a_bounded_box():
    sim = sim_(periodic=False)
    sim.add_particles([[5, 5, 5], [6, 5, 5]], 0.4)
    with pytest.raises(sd.ParameterError) as ei:
        sim.positions = [[5, 5, 5], [10.5, 5, 5]]
    names(ei, "positions[1]")


def test_shape_and_size_errors():
    sim = sim_()
    with pytest.raises(sd.ParameterError, match="positions"):
        sim.add_particles([[1, 2]], 0.5)
    sim.add_particles([[2, 2, 2], [5, 5, 5]], 0.5)
    with pytest.raises(sd.ParameterError, match="positions"):
        sim.positions = np.zeros((2, 2))
    with pytest.raises(sd.StateError, match="3 rows for 2 particles"):
        sim.positions = np.ones((3, 3))
    with pytest.raises(sd.ParameterError) as ei:
        sim.add_particles([[1, 1, 1]], 0.5, species=[3])
    names(ei, "species[0]")
    with pytest.raises(sd.ParameterError, match="unknown species 'sand'"):
        sim.add_particles([[1, 1, 1]], 0.5, species="sand")


def test_radii_of_the_wrong_length():
    sim = sim_()
    with pytest.raises(sd.ParameterError, match="radii"):
        sim.add_particles([[1, 1, 1]], [0.5, 0.4])


# ----------------------------------------------------------------------------- simulation set-up


@pytest.mark.parametrize("kw,name", [
    (dict(box=((0, 0, 0), (0, 1, 1))), "box length along axis 0"),
    (dict(box=((0, 0, 0), (1, NAN, 1))), "box length along axis 1"),
    (dict(box=((0, 0, 2), (1, 1, 1))), "box length along axis 2"),
    (dict(dt=0.0), "dt"), (dict(dt=-1e-3), "dt"), (dict(dt=NAN), "dt"),
    (dict(threads=0), "threads"), (dict(skin=-1.0), "skin"), (dict(skin=NAN), "skin"),
    (dict(gravity=(0, 0, NAN)), "gravity"),
])
def test_simulation_parameter_errors(kw, name):
    args = dict(box=((0, 0, 0), (1, 1, 1)), dt=1e-3)
    args.update(kw)
    with pytest.raises(sd.ParameterError) as ei:
        sd.Simulation(**args)
    names(ei, name)


def test_setter_and_operation_errors():
    sim = sim_()
    sim.add_particles([[2, 2, 2], [5, 5, 5]], 0.5)
    for attr, v in (("dt", 0.0), ("dt", NAN), ("threads", 0), ("growth_rate", NAN), ("gravity", (NAN, 0, 0))):
        with pytest.raises(sd.ParameterError) as ei:
            setattr(sim, attr, v)
        names(ei, attr)
    with pytest.raises(sd.ParameterError) as ei:
        sim.run(-1)
    names(ei, "steps")
    with pytest.raises(sd.ParameterError) as ei:
        sd.Periodic(0)
    names(ei, "period")
    with pytest.raises(sd.ParameterError) as ei:
        sim.heal(-1.0)
    names(ei, "kc")
    with pytest.raises(sd.ParameterError) as ei:
        sim.heal(1.0, where="everywhere")
    names(ei, "where")  # the argument's name (it said 'mode', a review found)
    with pytest.raises(sd.ParameterError) as ei:
        sim.heal(1.0, where="near_tensile_limit", fraction=1.5)
    names(ei, "fraction")


def test_wall_errors():
    m = sd.Material(**BASE)
    empty = sd.Simulation(box=((0, 0, 0), (1, 1, 1)), dt=1e-3)
    with pytest.raises(sd.StateError, match="species"):
        empty.add_wall((0, 0, 1), (0, 0, 0), m)
    sim = sim_()
    for normal, point, what in (((0, 0, 0), (0, 0, 0), "wall normal"), ((0, 0, NAN), (0, 0, 0), "wall normal"),
                                ((0, 0, 1), (INF, 0, 0), "wall point")):
        with pytest.raises(sd.ParameterError) as ei:
            sim.add_wall(normal, point, m)
        assert "Vec3" not in names(ei, what)  # the values as the user gave them
    for motion, name in ((sd.Servo(target=1.0, gain=0.0, max_speed=1.0), "gain"),
                         (sd.Servo(target=1.0, gain=1.0, max_speed=-1.0), "max_speed"),
                         (sd.Servo(target=NAN, gain=1.0, max_speed=1.0), "target"),
                         (sd.Servo(target=1.0, gain=1.0, max_speed=1.0, ramp_time=-1.0), "ramp_time"),
                         (sd.CosineRamp(amplitude=1.0, period=0.0), "period"),
                         (sd.CosineRamp(amplitude=INF, period=1.0), "amplitude"),
                         (sd.Linear(NAN), "velocity")):
        with pytest.raises(sd.ParameterError) as ei:
            sim.add_wall((0, 0, 1), (0, 0, 0), m, motion=motion)
        names(ei, name)
    with pytest.raises(sd.ParameterError, match="wall motion"):
        sim.add_wall((0, 0, 1), (0, 0, 0), m, motion="up")
    with pytest.raises(sd.ParameterError) as ei:
        sim.add_wall((0, 0, 1), (0, 0, 0), m, area=-1.0)
    names(ei, "area")
    with pytest.raises(sd.ParameterError, match="unknown wall 'lid'"):
        sim.wall("lid")
    # a plane tilted towards a periodic axis is refused: a particle wrapping across that axis
    # would land behind it
    per = sim_(periodic=(True, True, False))
    per.add_wall((0, 0, 1), (0, 0, 0), m)
    with pytest.raises(sd.ParameterError, match=r"'wall normal'.*perpendicular to every periodic axis.*x component"):
        per.add_wall((1, 0, 1), (0, 0, 2), m)


def test_a_particle_behind_a_wall_is_refused_at_the_run_start():
    """A particle whose centre is on a wall's back side would get an overlap of its radius
    plus its depth (a packing placed without regard to the walls): refused, naming it."""
    sim = sim_()
    m = sd.Material(k1=1e4, k2=1e4, density=1.0)
    sim.add_wall((0, 0, 1), (0, 0, 2.0), m, name="floor")
    sim.add_particles([[5, 5, 5], [5, 5, 1.5]], 0.4)
    with pytest.raises(sd.StateError, match=r"particle id 1 lies behind wall 0: its centre is 5e-1 m"):
        sim.run(1)
    assert sim.step == 0


def test_box_too_small_for_the_particles():
    sim = sim_(periodic=True, box=2.0)
    sim.add_particles([[1, 1, 1]], 0.5)
    with pytest.raises(sd.ParameterError) as ei:
        sim.run(1)
    names(ei, "box length along periodic axis 0")


def test_probe_errors():
    m = sd.Material(**BASE)
    with pytest.raises(sd.ParameterError) as ei:
        contact.normal_path(m, [1e-3, NAN], 1.0)
    names(ei, "overlaps[1]")
    with pytest.raises(sd.ParameterError) as ei:
        contact.normal_path(m, [1e-3], 0.0)
    names(ei, "r1")
    with pytest.raises(sd.ParameterError) as ei:
        contact.normal_path(m, [1e-3], 1.0, -1.0)
    names(ei, "r2")
    with pytest.raises(sd.ParameterError) as ei:
        contact.tangential_path(m, 0.0, [[0, 0, 0]], 1.0)
    names(ei, "overlap")
    with pytest.raises(sd.ParameterError, match="displacements"):
        contact.tangential_path(m, 1e-3, [[0, 0]], 1.0)
    for k1, kt, name in ((0.0, 1.0, "kappa_1"), (1.5, 1.0, "kappa_1"), (0.2, -1.0, "kappa_t")):
        with pytest.raises(sd.ParameterError) as ei:
            contact.healing_prefactor(k1, kt)
        names(ei, name)


# ----------------------------------------------------------------------------- runs that go bad


class Recorder:
    def __init__(self):
        self.rows, self.flushes = [], 0

    def write(self, sim):
        self.rows.append(sim.step)

    def flush(self):
        self.flushes += 1


def shot_out():
    """Particle id 1 moves at 1000 m/s along x from x = 5.05 in a bounded [0, 10] box, no walls:
    after step k it is at 5.05 + 0.1 k, so it leaves the box during step 50."""
    sim = sim_(periodic=False, dt=1e-4)
    sim.add_particles([[2, 2, 2], [5.05, 5, 5], [7, 7, 7]], 0.1,
                      velocities=[[0, 0, 0], [1000.0, 0, 0], [0, 0, 0]])
    rec = Recorder()
    sim.add_writer(rec, sd.Periodic(10))
    with pytest.raises(sd.UnstableError) as ei:
        sim.run(200)
    return sim, rec, str(ei.value)


def test_particle_leaving_a_bounded_box_names_particle_and_step_and_flushes_writers():
    sim, rec, msg = shot_out()
    assert "particle id 1" in msg, msg
    assert "left the domain along axis 0" in msg, msg
    m = re.search(r"step (\d+)", msg)
    assert m and int(m.group(1)) in (49, 50), msg
    # what was computed is kept: the writer ran at 10..40 and was flushed on the error
    assert rec.rows == [10, 20, 30, 40]
    assert rec.flushes == 1


def test_leaving_the_box_reports_the_step_it_happened_in():
    sim, _, msg = shot_out()
    assert "run stopped at step 50:" in msg, msg
    assert sim.time == pytest.approx(sim.step * sim.dt, rel=1e-12)


def test_nan_produced_mid_run_is_unstable():
    """Huge velocities (finite when set) overflow the displacement check: UnstableError."""
    x = np.array([[1.0, 1.0, 1.0], [3.0, 3.0, 3.0]])
    sim = sim_(periodic=True, box=10.0, allow_large_dt=True)
    sim.add_particles(x, 0.5)
    sim.run(10)
    sim.velocities = np.full((2, 3), 1e300)
    with pytest.raises(sd.UnstableError) as ei:
        sim.run(100)
    msg = str(ei.value)
    assert "step 11" in msg and ("NaN" in msg or "infinite" in msg), msg


def test_coincident_particles_are_unstable_not_a_panic():
    """Two spheres at the same centre have no contact normal: the force is NaN and the first
    step stops with UnstableError naming one of them."""
    sim = sim_()
    sim.add_particles([[5, 5, 5], [5, 5, 5], [2, 2, 2]], 0.5)
    with pytest.raises(sd.UnstableError) as ei:
        sim.run(3)
    msg = str(ei.value)
    assert "step 1" in msg and re.search(r"particle id [01]\b", msg), msg


def test_large_dt_without_permission_is_refused_before_anything_moves():
    sim = sim_()
    sim.add_particles([[2, 2, 2], [2.9, 2, 2]], 0.5)
    sim.dt = sim.contact_duration()
    before = sim.positions
    with pytest.raises(sd.TimeStepError):
        sim.run(5)
    assert sim.step == 0 and np.array_equal(sim.positions, before)


def _damped_pair(zeta: float, walls: bool = False):
    """Two equal spheres (r = 0.5 mm) approaching head-on, normal damping ratio `zeta`;
    dt = t_c/10 of the damped formula (t_c = pi/sqrt(w0^2 - eta^2), or pi/w0 if zeta >= 1)."""
    r, rho, k2 = 5e-4, 2000.0, 1e3
    m = rho * 4.0 / 3.0 * np.pi * r**3
    m_red = m / 2
    gamma = zeta * 2.0 * np.sqrt(k2 * m_red)
    mat = sd.Material(k1=k2, k2=k2, gamma_n=gamma, density=rho)
    sim = sd.Simulation(box=((0, 0, 0), (1e-2, 1e-2, 1e-2)), dt=1.0, periodic=not walls)
    sim.add_species("a", mat)
    sim.add_particles([[4e-3, 5e-3, 5e-3], [5.05e-3, 5e-3, 5e-3]], r, velocities=[[0.01, 0, 0], [-0.01, 0, 0]])
    sim.dt = sim.contact_duration() / 10.0
    return sim, k2, m_red, gamma


def test_dt_near_critical_damping_is_refused_and_what_is_accepted_is_stable():
    """t_c grows without bound as the damping ratio nears 1, so dt = t_c/10 alone let
    unstable steps through (zeta = 0.99: the energy grows tenfold or the run stops as
    unstable); overdamped pairs use the undamped t_c, whose t_c/10 is above gamma_n dt/m_red
    = 2 at zeta = 4. Both are refused,
    naming the pair and the allowed dt; a dt that passes keeps the energy from growing."""
    for zeta in (0.9, 0.99, 0.999999, 4.0):
        sim, k2, m_red, gamma = _damped_pair(zeta)
        with pytest.raises(sd.TimeStepError, match="species 0 with species 0.*allowed dt <= "):  # noqa: E501
            sim.run(1)
        assert sim.step == 0
        sim.allow_large_dt = True  # the override still works, and shows why it is refused:
        e0 = sim.energies()["kinetic"]
        try:
            sim.run(2000)
            grew = sim.energies()["kinetic"] > 10 * e0
        except sd.UnstableError:
            grew = True
        if zeta == 0.99:  # sqrt(k2/m_red) dt = 2.23, beyond the integrator's limit: it blows up
            assert grew, zeta
    for zeta in (0.0, 0.5, 0.84):
        sim, k2, m_red, gamma = _damped_pair(zeta)
        assert max(np.sqrt(k2 / m_red), gamma / m_red) * sim.dt <= 1.0
        e0 = sim.energies()["kinetic"]
        sim.run(2000)  # through the contact and apart
        # (an undamped linear contact in velocity Verlet returns its energy to within the
        # step's truncation error, here 0.2 %; the refused steps above grow it many times)
        assert sim.energies()["kinetic"] <= e0 * (1.01 if zeta == 0 else 1.0), zeta


def _lattice(mode_kw, a=5.05e-6, rho=2000.0):
    """27 slightly overlapping spheres on a periodic simple-cubic lattice (6 contacts each),
    moving and spinning at random; a soft normal spring and the given stiff or damped mode."""
    mat = sd.Material(k1=1e4, k2=1e4, mu_s=1e6, mu_d=1e6, mu_r=1e6, mu_o=1e6, density=rho, **mode_kw)
    L = 3e-5
    sim = sd.Simulation(box=((0, 0, 0), (L, L, L)), periodic=True, dt=1e-12, seed=3)
    sim.add_species("g", mat)
    g = (np.arange(3) + 0.5) * L / 3
    rng = np.random.default_rng(0)
    sim.add_particles([[x, y, z] for x in g for y in g for z in g], np.full(27, a),
                      velocities=rng.normal(0, 0.01, (27, 3)))
    sim.angular_velocities = rng.normal(0, 1e3, (27, 3))
    m = rho * 4 / 3 * np.pi * a**3
    inertia = 0.4 * m * a * a
    # the modes' inverse masses of two equal solid spheres (d* = a): tangential 1/m_t =
    # 2/m + 2 a^2/I = 7/m (m_t = 2/7 m_red), rolling and torsion d*^2 2/I = 5/m
    inv_m = {"k_s": 2 / m + 2 * a * a / inertia, "k_r": 2 * a * a / inertia, "k_o": 2 * a * a / inertia,
             "gamma_t": 2 / m + 2 * a * a / inertia, "gamma_r": 2 * a * a / inertia}
    return sim, inv_m


def _energy_growth(sim, steps=4000):
    e = lambda: sim.kinetic_energy() + sim.energies()["elastic"]  # noqa: E731
    e0 = e()
    try:
        sim.run(steps)
    except sd.UnstableError:
        return np.inf
    return e() / e0


@pytest.mark.parametrize("mode", ["k_s", "k_r", "k_o"])
def test_a_stiff_tangential_rolling_or_torsion_spring_bounds_dt(mode):
    """The time-step check looked at k2 and gamma_n only, so a stiff tangential (rolling,
    torsion) spring at dt = t_c/10 gained energy by 1e9-1e13 without an error. Each mode is
    an oscillator of its own mass (1/m_t = 7/m for equal solid spheres, I/d*^2 for rolling and
    torsion): dt above 1/omega of that mode is refused, naming the parameter, and dt at that
    bound is stable in this 6-contact lattice, while 1.5 times it is not (so the bound is the
    mode's, not an arbitrary margin)."""
    k = 1e6
    sim, inv_m = _lattice({mode: k})
    limit = 1 / np.sqrt(k * inv_m[mode])
    assert limit < sim.contact_duration() / 10  # the normal spring's t_c/10 does not bound it
    sim.dt = 1.05 * limit
    with pytest.raises(sd.TimeStepError, match=rf"species 0 with species 0 \(sqrt\({mode}/"):
        sim.run(1)
    assert sim.step == 0
    sim.dt = 0.999 * limit
    assert _energy_growth(sim) < 1.001
    sim, _ = _lattice({mode: k})
    sim.allow_large_dt = True
    sim.dt = 1.5 * limit
    assert _energy_growth(sim) > 1e3


def test_a_tangential_dashpot_as_strong_as_the_normal_one_bounds_dt():
    """gamma_t = gamma_n at a normal damping ratio of 0.8 (inside the normal check's range)
    went unstable at dt = t_c/10 (NaN at step 122): the tangential mode's mass is 2/7 of
    m_red, so its rate gamma_t/m_t is 3.5 times the normal one. Refused, naming gamma_t."""
    sim, inv_m = _lattice({})
    m_red = 1 / (inv_m["k_s"] / 3.5)
    gamma = 0.8 * 2 * np.sqrt(1e4 * m_red)
    sim, inv_m = _lattice({"gamma_n": gamma, "gamma_t": gamma})
    sim.dt = sim.contact_duration() / 10
    with pytest.raises(sd.TimeStepError, match=r"\(gamma_t/m_t = .* allowed dt <= "):
        sim.run(1)
    sim.dt = 0.999 / (gamma * inv_m["gamma_t"])
    assert _energy_growth(sim) < 1.0001


# ----------------------------------------------------------------------------- never a panic


COMPUTES = ["stress", "pressure", "contacts", "coordination", "contacts_per_particle", "energies",
            "kinetic_energy", "volume", "volume_fraction", "contact_duration"]


@pytest.mark.parametrize("compute", COMPUTES)
def test_computes_on_a_prepared_simulation(compute):
    sim = sim_()
    sim.add_particles([[5, 5, 5], [5.9, 5, 5]], 0.5)
    sim.prepare()
    getattr(sim, compute)()


def _call_without_panic(sim, compute):
    try:
        getattr(sim, compute)()
    except sd.StateError:
        pass  # a clear "prepare() first" would be acceptable
    except BaseException as e:  # PanicException derives from BaseException
        pytest.fail(f"{compute}() raised {type(e).__module__}.{type(e).__name__}: {e}")


@pytest.mark.parametrize("compute", ["stress", "pressure", "contacts", "coordination", "contacts_per_particle",
                                     "energies"])
def test_computes_before_the_first_step_never_panic(compute):
    sim = sim_()
    sim.add_particles([[5, 5, 5], [5.9, 5, 5]], 0.5)
    _call_without_panic(sim, compute)


@pytest.mark.parametrize("compute", ["stress", "contacts", "energies"])
def test_computes_after_adding_particles_never_panic(compute):
    sim = sim_()
    sim.add_particles([[5, 5, 5], [5.9, 5, 5]], 0.5)
    sim.prepare()
    sim.add_particles([[2, 2, 2]], 0.5)
    _call_without_panic(sim, compute)


def test_empty_simulation_computes():
    sim = sim_()
    assert sim.contacts()["i"].size == 0
    assert np.array_equal(sim.stress(), np.zeros((3, 3)))
    assert sim.coordination() == {"C": 0.0, "C_no_rattlers": 0.0, "rattlers": 0}
    assert math.isinf(sim.contact_duration())
    sim.run(5)  # nothing to move: time advances
    assert sim.step == 5


# ----------------------------------------------------------------------------- the API's other arguments


def test_api_arguments_name_themselves_and_their_range(tmp_path):
    """Arguments that once raised OverflowError/KeyError, or were cut or passed silently."""
    with pytest.raises(sd.ParameterError) as ei:
        sd.packing.radii(-3, "monodisperse", radius=1.0)
    assert "allowed an integer >= 0" in names(ei, "n")
    sim = sim_()
    with pytest.raises(sd.ParameterError) as ei:
        sim.stress(part="bogus")
    assert "'contact', 'kinetic' or 'total'" in names(ei, "part")
    with pytest.raises(sd.ParameterError) as ei:
        sim.coordination(min_contacts=-1)
    names(ei, "min_contacts")
    step = sim.step
    for bad in (10.5, -1, NAN, "ten", True):
        with pytest.raises(sd.ParameterError) as ei:
            sim.run(bad)
        assert "whole number >= 0" in names(ei, "steps")
    assert sim.step == step
    sim.run(2.0)  # an integral float is a count
    sim.run(np.int64(1))
    assert sim.step == step + 3
    for k1, kt, name in ((NAN, 0.1, "kappa_1"), (0.5, NAN, "kappa_t"), (0.5, INF, "kappa_t"), (0.0, 0.1, "kappa_1")):
        with pytest.raises(sd.ParameterError) as ei:
            contact.healing_prefactor(k1, kt)
        names(ei, name)
    with pytest.raises(sd.ParameterError) as ei:
        contact.healing_potential([0.5, 1.5], 0.5, 0.1)
    names(ei, "phi")


def test_save_into_a_missing_directory_names_the_file(tmp_path):
    sim = sim_()
    target = tmp_path / "no" / "such" / "dir" / "x.restart"
    with pytest.raises(sd.RestartError) as ei:
        sim.save(target)
    msg = str(ei.value)
    assert str(target) in msg and ".tmp" not in msg, msg
    assert isinstance(ei.value, OSError)  # still an OSError for callers that catch those


def test_a_narrow_gaussian_cut_samples_the_truncated_normal_quickly():
    """cut < 1 standard deviation draws uniformly over the cut with the normal's density as
    acceptance (a normal draw needed 1/P(|z| <= cut) tries: 10^9 at cut = 1e-9, a hang); the
    result is the truncated normal: its standard deviation is sqrt(1 - 2 c phi(c)/(2 Phi(c) - 1))
    std, 0.28388 std at c = 0.5."""
    t = time.monotonic()
    tight = sd.packing.radii(100000, "gaussian", mean=1e-5, std=1e-6, cut=1e-9, seed=3)
    assert time.monotonic() - t < 5.0
    assert np.all(np.abs(tight - 1e-5) <= 1e-6 * 1e-9 * (1 + 1e-9))
    z = (sd.packing.radii(200000, "gaussian", mean=1e-5, std=1e-6, cut=0.5, seed=4) - 1e-5) / 1e-6
    assert np.all(np.abs(z) <= 0.5 + 1e-9)
    c = 0.5
    phi = math.exp(-c * c / 2) / math.sqrt(2 * math.pi)
    sd_trunc = math.sqrt(1 - 2 * c * phi / math.erf(c / math.sqrt(2)))
    assert np.std(z) == pytest.approx(sd_trunc, rel=0.01)
    assert abs(np.mean(z)) < 0.005
    with pytest.raises(sd.ParameterError, match="'gaussian' needs mean and std"):
        sd.packing.radii(10, "gaussian", mean=1e-5)


def test_api_inputs_as_numpy_users_give_them():
    """numpy scalars are numbers; species by index or name, checked with the real range; a
    wall name is a wall's own; periodic is one bool or three."""
    m = sd.Material(k1=np.int64(1000), k2=np.float32(1000.0), density=np.float64(2000))
    assert m.k1 == 1000.0 and m.k2 == 1000.0
    sim = sd.Simulation(box=((0, 0, 0), (1, 1, 1)), dt=1e-4)
    with pytest.raises(sd.StateError, match="add a species"):
        sim.add_particles([[0.5, 0.5, 0.5]], 0.1)
    sim.add_species("A", m)
    with pytest.raises(sd.ParameterError, match=r"species index 1 is invalid: allowed 0 \(the one species\)"):
        sim.add_particles([[0.5, 0.5, 0.5]], 0.1, species=[1])
    sim.add_species("B", m)
    ids = sim.add_particles([[0.2, 0.5, 0.5], [0.6, 0.5, 0.5]], 0.1, species=["B", np.int64(0)])
    assert sim.by_id(sim.species).tolist() == [1, 0] and len(ids) == 2
    with pytest.raises(sd.ParameterError, match="'species' must be one species or 1 of them"):
        sim.add_particles([[0.5, 0.5, 0.8]], 0.1, species=[0, 1])
    with pytest.raises(sd.ParameterError, match="unknown species 'C'"):
        sim.add_particles([[0.5, 0.5, 0.8]], 0.1, species=["C"])
    box = sd.Simulation(box=((0, 0, 0), (1, 1, 1)), dt=1e-4, periodic=False)
    box.add_species("A", m)
    box.add_wall((0, 0, 1), (0, 0, 0), m, name="w")
    with pytest.raises(sd.ParameterError, match="wall name 'w' is taken"):
        box.add_wall((0, 0, -1), (0, 0, 1), m, name="w")
    with pytest.raises(sd.ParameterError, match="'periodic'.*one bool or three"):
        sd.Simulation(box=((0, 0, 0), (1, 1, 1)), dt=1e-4, periodic=(True, False))


def test_background_damping_above_the_integrators_limit_is_refused():
    """f = -gamma_b v is explicit: v is multiplied by (1 - gamma_b dt/m) per step, so at
    gamma_b dt/m = 4 a free particle's speed went 1, -3, 9, -27 and the check let it run."""
    sim = sd.Simulation(box=((0, 0, 0), (10, 10, 10)), dt=1e-3, periodic=True)
    m = sd.Material(k1=1e4, k2=1e4, density=1.0)
    mass = 4 / 3 * math.pi * 0.5**3
    sim.add_species("g", m.replace(gamma_b=4 * mass / 1e-3))
    sim.add_particles([[5, 5, 5]], 0.5, velocities=[[1.0, 0, 0]])
    with pytest.raises(sd.TimeStepError, match=r"background damping of species 0's lightest particle "
                                               r"\(id 0, gamma_b/m = 4\.0\d*e3 1/s\): allowed dt <= 2\.49\d*e-4"):
        sim.run(1)
    sim.set_species_material("g", m.replace(gamma_br=0.4 * mass / 1e-3 * 4))  # rotation: 4 I/(a^2 dt)
    with pytest.raises(sd.TimeStepError, match="gamma_br a\\^2/I"):
        sim.run(1)
    sim.set_species_material("g", m.replace(gamma_b=0.9 * mass / 1e-3))  # within the limit: decays
    sim.run(5)
    v = sim.velocities[0, 0]
    assert 0 < v < 1
    sim.allow_large_dt = True
    sim.set_species_material("g", m.replace(gamma_b=4 * mass / 1e-3))
    sim.run(1)  # the override skips it


@pytest.mark.parametrize("r", [5e-324, 1e-200])
def test_a_radius_whose_mass_is_not_a_normal_number_is_refused(r):
    """A subnormal radius hung the cell search (size x 1.25 rounded back to itself), one of
    1e-200 gave mass 0."""
    sim = sim_(periodic=True)
    with pytest.raises(sd.ParameterError, match=r"'radius\[0\]'.*normal, finite mass"):
        sim.add_particles([[5, 5, 5]], r)
    sim.add_particles([[5, 5, 5]], 0.5)
    with pytest.raises(sd.ParameterError, match=r"'radius\[0\]'"):
        sim.radii = [r]


def test_packing_generators_refuse_what_would_abort_the_process():
    with pytest.raises(sd.ParameterError, match=r"'radii\[0\]'"):
        sd.packing.random_loose(((0, 0, 0), (1, 1, 1)), [float("nan")])
    with pytest.raises(sd.ParameterError, match=r"'radii\[1\]'"):
        sd.packing.random_loose(((0, 0, 0), (1, 1, 1)), [0.1, -0.1])
    with pytest.raises(sd.ParameterError, match="'box axis 0'"):
        sd.packing.random_loose(((float("nan"), 0, 0), (1, 1, 1)), [0.1])
    with pytest.raises(sd.ParameterError, match="at most 1073741824 sites"):
        sd.packing.cubic_lattice((0, 0, 0), (10**7,) * 3, 1.0)
    with pytest.raises(sd.ParameterError, match="'spacing'"):
        sd.packing.cubic_lattice((0, 0, 0), (2, 2, 2), float("nan"))
    with pytest.raises(sd.ParameterError, match="at most 1073741824 radii"):
        sd.packing.radii(10**18, "monodisperse", radius=1.0)
    # 40 spheres of 5 um in a 10 cm box: the placement grid was 1.6e13 cells (an abort)
    t = time.perf_counter()
    pos = sd.packing.random_loose(((0, 0, 0), (0.1, 0.1, 0.1)), np.full(40, 5e-6), seed=1)
    assert pos.shape == (40, 3) and time.perf_counter() - t < 5


def test_a_velocity_that_overflows_the_displacement_names_the_particle():
    sim = sim_(periodic=True)
    sim.add_particles([[2, 5, 5], [8, 5, 5]], 0.5, velocities=[[0, 0, 0], [1e308, 0, 0]])
    sim.allow_large_dt = True
    with pytest.raises(sd.UnstableError, match="particle id 1"):
        sim.run(3)


def test_whole_numbers_and_vectors_of_the_api_name_themselves():
    """These were OverflowError ("can't convert negative int to unsigned"), 'int too big',
    a silent 2.7 -> 2 threads, extent(5) as the z extent, or periodic="yes" as all True."""
    box = ((0, 0, 0), (10, 10, 10))
    for kw, name in [({"threads": -1}, "threads"), ({"threads": 2.7}, "threads"), ({"seed": -1}, "seed"),
                     ({"threads": float("nan")}, "threads"), ({"gravity": (0, 9.81)}, "gravity"),
                     ({"periodic": "yes"}, "periodic")]:
        with pytest.raises(sd.ParameterError, match=f"'{name}'"):
            sd.Simulation(box=box, dt=1e-4, **kw)
    sim = sim_(periodic=True)
    for bad in (-1, 2.7, 5000):
        with pytest.raises(sd.ParameterError, match=r"'threads' = .* allowed a whole number 1\.\.4096"):
            sim.threads = bad
    for bad in (-1, 3, 100):
        with pytest.raises(sd.ParameterError, match=r"'axis' .* allowed a whole number 0\.\.2"):
            sim.extent(bad)
    with pytest.raises(sd.ParameterError, match="'steps'"):
        sim.run(2**70)
    with pytest.raises(sd.ParameterError, match="'signal_check'"):
        sim.run(10, signal_check=-1)
    with pytest.raises(sd.ParameterError, match="'gravity'"):
        sim.gravity = (0, 9.81)


# ----------------------------------------------------------------------------- a review's finds (2026-12-21)

def test_growth_that_would_make_masses_subnormal_stops_and_saves_what_loads(tmp_path):
    """A shrinking run once took radii to 1e-91 m and masses to 1e-269 kg without an error;
    its restart was then refused. Now the step stops by name, the radii as they were, and
    what it saves loads."""
    sim = sd.Simulation(box=((0, 0, 0), (1e-3,) * 3), dt=1e-8, periodic=True, allow_large_dt=True)
    sim.add_species("g", sd.Material(k1=1e4, k2=5e4))
    sim.add_particles(np.random.default_rng(0).uniform(0, 1e-3, (20, 3)), 2e-5)
    sim.growth_rate = -2e8
    with pytest.raises(sd.UnstableError, match=r"radius growth.*not a normal number"):
        sim.run(100)
    assert np.all(sim.radii > 0) and np.all(np.isfinite(sim.radii))
    sim.save(tmp_path / "x.restart")
    sd.Simulation.load(tmp_path / "x.restart")


def test_a_density_that_makes_masses_subnormal_is_refused():
    sim = sim_()
    sim.add_particles([[5, 5, 5]], [0.5])
    with pytest.raises(sd.ParameterError, match=r"density of species 0.*normal mass"):
        sim.set_species_material(0, sd.Material(k1=1e4, k2=1e4, density=1e-320))
    assert sim.masses[0] == pytest.approx(np.pi / 6)  # unchanged


def test_a_growth_rate_above_the_per_step_limit_is_refused():
    sim = sim_()
    sim.add_particles([[5, 5, 5]], [0.5])
    sim.growth_rate = 1e30
    with pytest.raises(sd.ParameterError, match=r"'growth_rate'.*\|g_r\| dt <= 1e-3"):
        sim.run(1)
    assert sim.radii[0] == 0.5
    sim.growth_rate = 5.0  # 5e-4 per step
    sim.run(1)


def test_computes_refuse_walls_that_enclose_nothing():
    """A floor above its lid: the volume was negative, the stress NaN and the volume
    fraction negative or infinite, with no error, though a run refuses the state."""
    sim = sim_()
    m = sd.Material(k1=1e4, k2=1e4, density=1.0)
    sim.add_particles([[5, 5, 5]], [0.5])
    sim.add_wall((0, 0, 1), (0, 0, 6), m)
    sim.add_wall((0, 0, -1), (0, 0, 4), m)
    for compute in (sim.volume, sim.volume_fraction, sim.stress, sim.pressure):
        with pytest.raises(sd.StateError, match=r"the walls enclose no volume"):
            compute()


def test_positions_count_their_wraps_when_added_and_refuse_past_the_image_flags():
    sim = sim_(periodic=True, box=8.0)
    sim.add_particles([[1000.0, 5, 5]], [0.5])
    assert sim.unwrapped_positions[0] == pytest.approx([1000.0, 5, 5])
    with pytest.raises(sd.ParameterError, match=r"within 1e9 box lengths"):
        sim.positions = [[1e12, 5, 5]]
    assert sim.unwrapped_positions[0] == pytest.approx([1000.0, 5, 5])


def test_api_misuses_get_errors_that_name_the_parameter():
    """Plain TypeErrors, OverflowErrors and silent coercions a review found, each now a
    ParameterError naming what is wrong."""
    sim = sim_(periodic=True)
    sim.add_particles([[5, 5, 5], [2, 2, 2]], [0.5, 0.5])
    m = sd.Material(k1=1e4, k2=1e4, density=1.0)
    cases = [
        (lambda: setattr(sim, "velocities", [["a", 0, 0], [0, 0, 0]]), r"'velocities' must be an array of numbers"),
        (lambda: setattr(sim, "velocities", np.zeros((2, 3), complex)), r"'velocities' must hold real numbers"),
        (lambda: sim.coordination(2**40), r"'min_contacts'"),
        (lambda: sim.by_id(np.zeros(3)), r"by_id: the array has 3 rows for 2 particles"),
        (lambda: sim.heal("1"), r"'kc' = '1'"),
        (lambda: sim.heal(1.0, walls="no"), r"'walls' = 'no'.*True or False"),
        (lambda: sim.add_species(5, m), r"species name 5"),
        (lambda: sim.add_species("h", {"k1": 1}), r"must be a sinterdem.Material.*dict"),
        (lambda: sd.simulation.Periodic(float("nan")), r"'period'"),
        (lambda: sd.simulation.After(float("nan")), r"'n'"),
        (lambda: sd.simulation.When(lambda s: True, every=float("nan")), r"'every'"),
        (lambda: sd.simulation.When("x"), r"'condition'"),
        (lambda: sd.Material.from_ratios(k2=1e4, k1_k2=0.5, kc_k3=0.1), r"'kc_k3' \(did you mean 'kc_k2'\?\)"),
        (lambda: sd.Material(k1=1, k2=1, coulomb=None), r"'coulomb' = None"),
    ]
    for call, pattern in cases:
        with pytest.raises(sd.ParameterError, match=pattern):
            call()
    for call, pattern in [
        (lambda: sd.Simulation(box=((0, 0, 0), (1, 1, 1)), dt=None), r"'dt' = None"),
        (lambda: sd.Simulation(box=((0, 0, 0), (1, 1, 1)), dt=1e-3, periodic=1), r"'periodic' = 1"),
        (lambda: sim.set_pair_material(0, 0, {"k1": 1}), r"must be a sinterdem.Material, got dict"),
        (lambda: sim_().add_wall((0, 1), (0, 0, 0), m), r"'normal' = \(0, 1\)"),
    ]:
        with pytest.raises(sd.ParameterError, match=pattern):
            call()
    box = sim_()
    with pytest.raises(sd.ParameterError, match=r"'inside' = 'no'"):
        box.add_cylinder("z", (5, 5, 5), 3.0, m, inside="no")
    assert len(box.walls) == 0


def test_writers_updaters_and_triggers_that_cannot_work_are_refused_when_added(tmp_path):
    """A review: add_writer(object(), ...) was accepted and failed mid-run with an
    AttributeError; a Thermo appended to another writer's file raised a bare ValueError."""
    from sinterdem.writers import Thermo

    m = sd.Material(**BASE)
    sim = sd.Simulation(box=((0, 0, 0), (1, 1, 1)), dt=1e-3)
    sim.add_species("a", m)
    with pytest.raises(sd.ParameterError, match="write"):
        sim.add_writer(object(), sd.Periodic(1))
    thermo = Thermo(tmp_path / "t.csv", sim)
    with pytest.raises(sd.ParameterError, match="trigger"):
        sim.add_writer(thermo, 5)
    thermo.close()
    with pytest.raises(sd.ParameterError, match="updater"):
        sim.add_updater("grow", sd.Periodic(1))
    other = tmp_path / "other.csv"
    other.write_text("a,b\n1,2\n")
    with pytest.raises(sd.ConfigError, match="append"):
        Thermo(other, sim, append=True)


def test_messages_name_the_parameter_as_the_user_wrote_it(tmp_path):
    """Review of 2026-12-22: heal(kc=-1) named 'kc_heal'; from_ratios(k1_k2=2) named k2;
    dt = NaN in the constructor gave no range; a periodic box too short named no config key."""
    sim = sd.Simulation(box=((0, 0, 0), (1e-4, 1e-4, 1e-4)), dt=1e-9, periodic=True)
    sim.add_species("a", sd.Material(k1=1e4, k2=1e4))
    sim.add_particles([[5e-5, 5e-5, 5e-5]], 5e-6)
    with pytest.raises(sd.ParameterError, match=r"parameter 'kc' = -1 is invalid: allowed a finite number >= 0"):
        sim.heal(-1.0)
    with pytest.raises(sd.ParameterError, match=r"parameter 'k1_k2' = 2 is invalid: allowed 0 < k1_k2 <= 1"):
        sd.Material.from_ratios(k2=1e4, k1_k2=2)
    with pytest.raises(sd.ParameterError, match=r"parameter 'ks_k2' = -0.1 is invalid: allowed a finite number >= 0"):
        sd.Material.from_ratios(k2=1e4, k1_k2=0.5, ks_k2=-0.1)
    with pytest.raises(sd.ParameterError, match=r"parameter 'dt' = nan is invalid: allowed a finite number > 0 \(s\)"):
        sd.Simulation(box=((0, 0, 0), (1, 1, 1)), dt=float("nan"))
    from sinterdem.config import check_setup

    case = tmp_path / "c.toml"
    case.write_text('dt = 1e-9\n[box]\nlo = [0.0, 0.0, 0.0]\nhi = [3e-5, 3e-5, 3e-5]\nperiodic = true\n'
                    '[[species]]\nname = "s"\nmaterial = { k1 = 1e4, k2 = 1e4 }\n'
                    '[packing]\nkind = "cubic_lattice"\nlattice = [1, 1, 1]\nradii = { distribution = "monodisperse", radius = 1e-5 }\n'
                    '[[stage]]\nname = "go"\nsteps = 1\n')
    with pytest.raises(sd.ConfigError, match=r"c.toml: box.hi - box.lo: parameter 'box length along periodic axis"):
        check_setup(case)


def test_a_frozen_partner_bounds_rolling_with_its_own_size_not_a_walls():
    """Against a frozen sphere of radius a, d* = a (1/m_rot = a^2/I = 2.5/m), not a wall's 2a
    (10/m): a rolling spring that a free pair and a frozen one of equal size carry at this dt
    was refused as if the frozen particles were walls (a review of 2026-12-22)."""
    a, rho, k_r = 0.5, 1.0, 3e5
    mat = sd.Material(k1=1e4, k2=2e4, k_s=2e3, mu_s=0.5, mu_d=0.5, k_r=k_r, mu_r=0.1, gamma_n=5.0, density=rho)
    L = 3.8571
    sim = sd.Simulation(box=((0, 0, 0), (L, L, L)), periodic=True, dt=5e-4)
    sim.add_species("g", mat)
    g = (np.arange(3) + 0.5) * 1.2857
    sim.add_particles([[x, y, z] for x in g for y in g for z in g], np.full(27, a))
    sim.freeze(sim.ids[sim.positions[:, 2] < 1.0])
    m = rho * 4 / 3 * np.pi * a**3
    bound = {"free pair": 1 / np.sqrt(k_r * 5 / m), "frozen": 1 / np.sqrt(k_r * 2.5 / m),
             "as a wall": 1 / np.sqrt(k_r * 10 / m)}
    assert bound["as a wall"] < sim.dt < bound["free pair"] < bound["frozen"] < sim.contact_duration() / 10
    sim.check_time_step()  # accepted: the frozen partner's d* = a
    sim.dt = 1.01 * bound["free pair"]
    with pytest.raises(sd.TimeStepError, match=r"species 0 with species 0 \(sqrt\(k_r/I/d\*\^2\)"):
        sim.check_time_step()
