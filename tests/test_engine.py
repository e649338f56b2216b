"""The engine against independent truth: brute-force neighbour search, thread determinism,
closed-form collisions, the energy ledger, objectivity, stress, coordination and the time step.

References: the normative spec /work/shared/spec/contact-model.md (quoted as "spec"); the
damped linear oscillator (any mechanics text: e = exp(-pi zeta/sqrt(1 - zeta^2)), contact time
pi/omega_d); Luding, Granular Matter 10 (2008) 235 for the plastic restitution
e = sqrt(k1/k*); the virial theorem for the wall stress; velocity Verlet's O((omega dt)^2)
energy error (Hairer, Lubich, Wanner, Geometric Numerical Integration, ch. I.1 and IX).
Dimensionless units (density 1) as in /work/shared/bench/README.md.
"""
import math
import re
import subprocess
import sys
import textwrap

from pathlib import Path

import numpy as np
import pytest

import sinterdem as sd

PACK = str(Path(__file__).resolve().parent / "data" / "pack_1728.txt")  # copy of shared/bench


def load_pack():
    with open(PACK) as f:
        f.readline()
        n, L = f.readline().split()
    d = np.loadtxt(PACK, skiprows=2)
    assert len(d) == int(n)
    return d[:, :3], d[:, 3], float(L)


def sphere_mass(a, rho=1.0):
    return rho * 4.0 / 3.0 * math.pi * a**3


def in_current_order(sim, by_id_array):
    """Rows given in id order (ids are 0..N-1 in insertion order) -> the engine's order."""
    return np.asarray(by_id_array)[sim.ids.astype(np.int64)]


# ============================================================================ neighbour search


def brute_force_contacts(sim):
    """All overlapping pairs by an O(N^2) minimum-image check, and all sphere-plane overlaps
    (spec "Geometry": delta = a_i + a_j - |r_ij| > 0; wall: a_i - distance > 0), keyed by id."""
    lo, hi, per = sim.box
    L = hi - lo
    x, a, ids = sim.positions, sim.radii, sim.ids
    d = x[:, None, :] - x[None, :, :]
    for k in range(3):
        if per[k]:
            d[..., k] -= L[k] * np.round(d[..., k] / L[k])
    s = a[:, None] + a[None, :]
    ii, jj = np.nonzero(np.triu((d**2).sum(-1) < s * s, 1))
    pairs = {(int(min(ids[i], ids[j])), int(max(ids[i], ids[j]))) for i, j in zip(ii, jj)}
    walls = set()
    for w, wall in enumerate(sim.walls):
        dist = (x - wall.point) @ wall.normal
        walls |= {(int(ids[i]), w) for i in np.nonzero(a - dist > 0)[0]}
    return pairs, walls


def engine_contacts(sim):
    c, ids = sim.contacts(), sim.ids
    pairs, walls = set(), set()
    for i, j, w in zip(c["i"], c["j"], c["is_wall"]):
        if w:
            walls.add((int(ids[i]), int(2**32 - 1 - int(j))))
        else:
            pairs.add((int(min(ids[i], ids[j])), int(max(ids[i], ids[j]))))
    return pairs, walls


def jittered_lattice(L, per, spacing, n_max, rng):
    axes = []
    for k in range(3):
        span = L[k] if per[k] else L[k] - spacing
        n = int(span // spacing)
        off = 0.0 if per[k] else 0.5 * spacing
        axes.append(off + (np.arange(n) + 0.5) * span / n)
    g = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3)
    sel = rng.choice(len(g), min(n_max, int(0.9 * len(g))), replace=False)
    return g[sel] + rng.uniform(-0.02, 0.02, (len(sel), 3))


NEIGHBOUR_CASES = {
    # periodic in all axes; the 2.73 axis has only two cells (the stencil wraps onto itself)
    "periodic_xyz": ((True, True, True), (7.3, 2.73, 7.3)),
    "periodic_xy_walls_z": ((True, True, False), (6.4, 4.6, 6.0)),
    "periodic_x_walls_yz": ((True, False, False), (6.4, 5.5, 5.5)),
    "bounded_walls_xyz": ((False, False, False), (5.5, 5.5, 5.5)),
}


NEIGHBOUR_LAWS = {
    "plastic": dict(k1=1e4, k2=3e4, kc=2e3, phi_f=0.05, gamma_n=0.5, density=1.0),
    # k1 = k2 with the |f_n| Coulomb limit: no normal history, the contact flag alone marks a
    # contact (docs/contact-law.md)
    "linear": dict(k1=1e4, k2=1e4, k_s=2e3, mu_s=0.5, mu_d=0.5, gamma_n=0.5, density=1.0,
                   coulomb="abs_normal_force"),
}


@pytest.mark.parametrize("law", sorted(NEIGHBOUR_LAWS))
@pytest.mark.parametrize("case", sorted(NEIGHBOUR_CASES))
def test_contacts_equal_brute_force_over_many_rebuilds(case, law):
    per, L = NEIGHBOUR_CASES[case]
    L = np.array(L)
    rng = np.random.default_rng(sorted(NEIGHBOUR_CASES).index(case) + 1)
    steps, grow = 3000, 0.3
    mat = sd.Material(**NEIGHBOUR_LAWS[law])
    sim = sd.Simulation(box=((0, 0, 0), tuple(L)), dt=1e-4, periodic=per, seed=1)
    sim.add_species("g", mat)
    x = jittered_lattice(L, per, 0.91, 400, rng)
    r = rng.uniform(0.25, 0.45, len(x))  # polydisperse
    sim.add_particles(x, r, velocities=rng.normal(0, 3.0, x.shape))
    for k in range(3):
        if not per[k]:
            nrm = np.zeros(3)
            nrm[k] = 1.0
            sim.add_wall(nrm, np.zeros(3), mat)
            sim.add_wall(-nrm, nrm * L[k], mat, motion=sd.Linear(0.3))  # moving in
    sim.growth_rate = math.log(1 + grow) / (steps * sim.dt)  # radii grow by 30 %
    n_pairs = n_walls = 0
    for _ in range(steps // 37):
        sim.run(37)
        bp, bw = brute_force_contacts(sim)
        ep, ew = engine_contacts(sim)
        assert ep == bp, f"step {sim.step}: missing {sorted(bp - ep)[:5]}, extra {sorted(ep - bp)[:5]}"
        assert ew == bw, f"step {sim.step}: missing {sorted(bw - ew)[:5]}, extra {sorted(ew - bw)[:5]}"
        assert sim._core.n_contacts() == len(ep)  # the benchmark's contacts_end
        n_pairs += len(bp)
        n_walls += len(bw)
    assert sim._core.rebuilds > 40
    assert n_pairs > 1000
    if not all(per):
        assert n_walls > 200
    assert sim.radii.max() > 0.45 * 1.2


# ============================================================================ determinism

DENSE = dict(k1=1e4, k2=2e4, kc=2e3, phi_f=0.002, k_s=2e3, mu_s=0.5, gamma_t=1.0, k_r=1e3,
             mu_r=0.1, gamma_r=0.2, k_o=1e3, mu_o=0.1, gamma_o=0.2, gamma_n=5.0, density=1.0)


def dense_with_walls(threads=1, seed=7, skin=0.03):
    """The shared packing, periodic in x and y, between a bottom wall on a cosine ramp and a
    servo-controlled top wall; friction, rolling, torsion, adhesion, plasticity."""
    x, r, L = load_pack()
    mat = sd.Material(**DENSE)
    zlo, zhi = (x[:, 2] - r).min(), (x[:, 2] + r).max()
    sim = sd.Simulation(box=((0, 0, zlo - 1), (L, L, zhi + 1)), dt=2e-4, periodic=(True, True, False),
                        seed=seed, threads=threads, skin=skin)
    sim.add_species("g", mat)
    rng = np.random.default_rng(seed)
    sim.add_particles(x, r, velocities=rng.normal(0, 0.3, x.shape))
    sim.angular_velocities = rng.normal(0, 0.3, x.shape)
    sim.add_wall((0, 0, 1), (0, 0, zlo + 0.01), mat, motion=sd.CosineRamp(amplitude=0.2, period=1.0), name="bottom")
    sim.add_wall((0, 0, -1), (0, 0, zhi - 0.01), mat,
                 motion=sd.Servo(target=60.0, gain=2e-3, max_speed=0.1, ramp_time=0.2), name="top")
    return sim


STATE = ("positions", "velocities", "angular_velocities", "forces", "torques", "ids", "radii", "masses")


def assert_bit_identical(a, b, rebuilds=True):
    """The same state and contacts, bit for bit (and the same number of list rebuilds, unless
    `rebuilds` is False)."""
    for name in STATE:
        assert np.array_equal(getattr(a, name), getattr(b, name)), name
    ca, cb = a.contacts(), b.contacts()
    assert ca.keys() == cb.keys()
    for k in ca:
        assert np.array_equal(ca[k], cb[k]), f"contacts[{k!r}]"
    assert len(a.walls) == len(b.walls)
    for wa, wb in zip(a.walls, b.walls):
        assert np.array_equal(wa.point, wb.point) and np.array_equal(wa.force, wb.force)
        assert wa.speed == wb.speed and wa.work == wb.work
    assert a.step == b.step and a.time == b.time
    assert not rebuilds or a._core.rebuilds == b._core.rebuilds


def test_thread_count_does_not_change_a_bit():
    runs = []
    for threads in (1, 2):
        sim = dense_with_walls(threads=threads)
        sim.run(3000)
        runs.append(sim)
    assert_bit_identical(*runs)
    a = runs[0]
    assert a._core.rebuilds > 10  # the list was rebuilt (and reordered) many times
    c = a.contacts()
    assert (c["f_hys"] < 0).sum() > 10 and c["is_wall"].sum() > 10
    assert a.walls[1].speed != 0.0  # the servo was working


def test_changing_threads_mid_run_is_bit_identical():
    a = dense_with_walls(threads=1)
    a.run(1000)
    b = dense_with_walls(threads=2)
    b.run(500)
    b.threads = 1
    b.run(300)
    b.threads = 2
    b.run(200)
    assert_bit_identical(a, b)


def test_pruning_the_list_does_not_change_a_bit():
    # the force loop skips listed pairs more than prune_skin apart; they cannot touch before the
    # next prune, so any reach gives the same trajectory (here off, automatic, and tiny: a prune
    # almost every step)
    runs = {}
    for prune_skin in (0.03, 0.0, 1e-5):
        sim = dense_with_walls()
        sim.prune_skin = prune_skin
        sim.run(600)
        runs[prune_skin] = sim
    off, auto, tiny = runs[0.03], runs[0.0], runs[1e-5]
    assert_bit_identical(off, auto)
    assert_bit_identical(off, tiny)
    lists = [s.neighbor_list for s in (off, auto, tiny)]
    assert lists[0]["listed"] == lists[0]["candidates"] and lists[0]["prunes"] == lists[0]["rebuilds"]
    assert lists[1]["prunes"] > lists[1]["rebuilds"]
    assert lists[2]["prunes"] > 300 and lists[2]["listed"] < lists[1]["listed"]
    with pytest.raises(sd.ParameterError, match="prune_skin"):
        off.prune_skin = -1.0


# ============================================================================ collisions


def collide(mat, a1=0.5, a2=0.35, v=1.0, nsub=400, wall=False):
    """A head-on collision at relative speed v; returns (restitution, contact time, m_red)."""
    sim = sd.Simulation(box=((0, 0, 0), (20, 20, 20)), dt=1.0, periodic=False)
    sim.add_species("g", mat)
    if wall:
        sim.add_wall((1, 0, 0), (5, 0, 0), mat)
        sim.add_particles([[5 + a1 + 1e-3, 10, 10]], [a1], velocities=[[-v, 0, 0]])
        m_red = sphere_mass(a1)  # spec: wall m_red = m_i
    else:
        sim.add_particles([[10 - a1 - 5e-4, 10, 10], [10 + a2 + 5e-4, 10, 10]], [a1, a2],
                          velocities=[[v / 2, 0, 0], [-v / 2, 0, 0]])
        m1, m2 = sphere_mass(a1), sphere_mass(a2)
        m_red = m1 * m2 / (m1 + m2)
    sim.dt = sim.contact_duration() / nsub
    n_in, seen = 0, False
    for _ in range(20 * nsub):
        sim.run(1)
        if len(sim.contacts()["i"]):
            n_in, seen = n_in + 1, True
        elif seen:
            break
    assert seen
    vel = sim.by_id(sim.velocities)
    e = vel[0, 0] / v if wall else (vel[1, 0] - vel[0, 0]) / v
    return e, n_in * sim.dt, m_red, sim.dt


@pytest.mark.parametrize("wall", [False, True], ids=["sphere-sphere", "sphere-wall"])
@pytest.mark.parametrize("zeta", [0.0, 0.1, 0.3, 0.6])
def test_restitution_matches_damped_oscillator(zeta, wall):
    k = 1e4
    a1, a2 = 0.5, 0.35
    m_red = sphere_mass(a1) if wall else sphere_mass(a1) * sphere_mass(a2) / (sphere_mass(a1) + sphere_mass(a2))
    gamma = 2 * zeta * math.sqrt(m_red * k)  # zeta = gamma_n/(2 sqrt(m_red k))
    mat = sd.Material(k1=k, k2=k, gamma_n=gamma, density=1.0)  # k1 = k2: a linear spring
    e, t_contact, _, dt = collide(mat, a1, a2, wall=wall)
    e_ref = math.exp(-math.pi * zeta / math.sqrt(1 - zeta**2))
    t_ref = math.pi / math.sqrt(k / m_red - (gamma / (2 * m_red)) ** 2)
    # dt <= t_c/400: the discretisation error of e is O(dt/t_c) ~ 1e-3 at most
    assert e == pytest.approx(e_ref, abs=3e-3, rel=2e-3)
    # the contact time is counted in whole steps
    assert abs(t_contact - t_ref) <= 2 * dt


@pytest.mark.parametrize("wall", [False, True], ids=["sphere-sphere", "sphere-wall"])
def test_plastic_restitution_is_sqrt_k1_over_k_star(wall):
    """Luding 2008: an undamped, non-adhesive plastic contact loads on k1 to delta_max (energy:
    1/2 m_red v^2 = 1/2 k1 delta_max^2) and unloads on k*, so e = sqrt(k1/k*)."""
    k1, k2, a1, a2, v = 1e4, 4e4, 0.5, 0.35, 1.0
    m1, m2 = sphere_mass(a1), sphere_mass(a2)
    m_red = m1 if wall else m1 * m2 / (m1 + m2)
    ds = 2 * a1 if wall else 2 * a1 * a2 / (a1 + a2)
    dmax = v * math.sqrt(m_red / k1)
    for frac in (0.5, 1.0):  # delta_max = frac * delta_lim (1.0: unloading on k2)
        phi = dmax / frac * (k2 - k1) / (k2 * ds)
        mat = sd.Material(k1=k1, k2=k2, phi_f=phi, density=1.0)
        e, *_ = collide(mat, a1, a2, v=v, wall=wall)
        ks = k1 + (k2 - k1) * frac
        assert e == pytest.approx(math.sqrt(k1 / ks), rel=2e-4)


# ============================================================================ energy ledger


def elastic_pack(dt, v=0.3):
    x, r, L = load_pack()
    sim = sd.Simulation(box=((0, 0, 0), (L, L, L)), dt=dt, periodic=True, seed=1)
    sim.add_species("g", sd.Material(k1=1e4, k2=1e4, density=1.0))  # elastic, frictionless
    sim.add_particles(x, r, velocities=np.random.default_rng(1).normal(0, v, x.shape))
    sim.prepare()
    return sim


def test_elastic_run_conserves_energy_to_second_order_in_dt():
    """With k1 = k2, no damping and no friction nothing dissipates: the ledger's 'dissipated'
    is then the integrator's energy error. For velocity Verlet on a harmonic contact of
    frequency omega = pi/t_c that error oscillates with relative amplitude (omega dt)^2/4 of the
    vibrational energy (~ 2 E_kin(0) by equipartition) and does not drift; halving dt divides
    it by 4."""
    worst = {}
    for dt in (4e-4, 2e-4):
        sim = elastic_pack(dt)
        e0 = sim.energies()
        omega = math.pi / sim.contact_duration()
        bound = (omega * dt) ** 2 / 4 * 2 * e0["kinetic"]
        total = e0["kinetic"] + e0["elastic"]
        d = []
        for _ in range(25):
            sim.run(int(0.5 / dt) // 25)
            e = sim.energies()
            d.append(e["dissipated"])
            assert e["external_work"] == 0 and e["gravity"] == 0
        d = np.abs(d)
        assert d.max() < bound, (dt, d.max(), bound)
        assert d.max() < 2e-4 * total
        worst[dt] = d.max()
    assert 3.0 < worst[4e-4] / worst[2e-4] < 5.0


@pytest.mark.parametrize("motion", [sd.CosineRamp(amplitude=0.2, period=0.5),
                                    sd.Servo(target=80.0, gain=2e-3, max_speed=0.2)], ids=["cosine", "servo"])
def test_elastic_packing_compressed_by_a_wall_balances_the_ledger(motion):
    """Elastic, undamped: the walls' work goes into kinetic and elastic energy. The wall work is
    summed with the force of the previous step (first order), so the books balance to
    O(dt/T_ramp) ~ 1e-3 of the work, plus the integrator's (omega dt)^2 share."""
    x, r, L = load_pack()
    mat = sd.Material(k1=1e4, k2=1e4, density=1.0)
    zlo, zhi = (x[:, 2] - r).min(), (x[:, 2] + r).max()
    sim = sd.Simulation(box=((0, 0, zlo - 1), (L, L, zhi + 1)), dt=2e-4, periodic=(True, True, False), seed=1)
    sim.add_species("g", mat)
    sim.add_particles(x, r)
    sim.add_wall((0, 0, 1), (0, 0, zlo + 0.01), mat)
    sim.add_wall((0, 0, -1), (0, 0, zhi - 0.01), mat, motion=motion)
    sim.prepare()
    sim.energies()
    for _ in range(8):
        sim.run(300)
        e = sim.energies()
        assert abs(e["dissipated"]) < 1e-3 * max(e["external_work"], 100.0), e
    assert e["external_work"] > 100.0


@pytest.mark.parametrize("walls", [False, True], ids=["periodic", "walls+servo"])
def test_dissipated_energy_never_decreases_with_damping(walls):
    if walls:
        sim = dense_with_walls()
    else:
        x, r, L = load_pack()
        sim = sd.Simulation(box=((0, 0, 0), (L, L, L)), dt=2e-4, periodic=True, seed=1)
        sim.add_species("g", sd.Material(**DENSE))
        sim.add_particles(x, r, velocities=np.random.default_rng(1).normal(0, 0.3, x.shape))
    sim.prepare()
    e0 = sim.energies()
    omega = math.pi / sim.contact_duration()
    tol = (omega * sim.dt) ** 2 / 2 * e0["kinetic"]  # the integrator's share, as above
    d = [e0["dissipated"]]
    for _ in range(60):
        sim.run(25)
        d.append(sim.energies()["dissipated"])
    assert d[0] == 0.0
    assert np.all(np.diff(d) >= -tol), np.diff(d).min()
    assert d[-1] > 0.1 * e0["kinetic"]


# ============================================================================ objectivity, torques


def two_spheres(mat, x1, x2, a1=0.5, a2=0.5, box=20.0):
    sim = sd.Simulation(box=((0, 0, 0), (box,) * 3), dt=1e-4, periodic=False)
    sim.add_species("g", mat)
    sim.add_particles([x1, x2], [a1, a2])
    return sim


@pytest.mark.parametrize("spin", [True, False], ids=["spin=orbit", "no-spin control"])
def test_rigidly_rotating_bonded_pair_has_no_tangential_force(spin):
    """A bonded pair in rigid rotation (orbit rate Omega = spin) has v_t = 0 at the contact
    (spec "Geometry": v_ij = (v_i - v_j) - (l_i w_i + l_j w_j) x n with l_i + l_j = |r_ij|), so
    sliding, rolling and torsion stay unloaded over a whole turn. The centripetal force comes
    from an adhesive contact placed on its unloading line at f_hys = -m Omega^2 d/2. Without
    the spin (control) the same orbit shears the contact."""
    k1, k2, kc, phi = 1e4, 2e4, 5e3, 0.05
    mat = sd.Material(k1=k1, k2=k2, kc=kc, phi_f=phi, k_s=2e3, mu_s=0.5, k_r=1e3, mu_r=0.5, k_o=1e3,
                      mu_o=0.5, density=1.0)
    a, c = 0.5, np.array([10.0, 10.0, 10.0])
    dm = 0.01  # first pressed to delta_max = dm on the virgin branch
    sim = two_spheres(mat, c - [a - dm / 2, 0, 0], c + [a - dm / 2, 0, 0])
    sim.prepare()
    dl = k2 / (k2 - k1) * phi * a  # d* = a for equal spheres
    ks = k1 + (k2 - k1) * dm / dl
    d0 = (1 - k1 / ks) * dm
    F = 2.0
    delta = d0 - F / ks  # f_hys = k*(delta - d0) = -F, inside the tensile limit
    assert delta > (ks - k1) / (ks + kc) * dm
    d = 2 * a - delta
    m = sphere_mass(a)
    Om = math.sqrt(2 * F / (m * d))  # F = m Omega^2 (d/2)
    pos = np.array([c - [d / 2, 0, 0], c + [d / 2, 0, 0]])
    vel = np.array([[0, -Om * d / 2, 0], [0, Om * d / 2, 0]])
    sim.positions = in_current_order(sim, pos)
    sim.velocities = in_current_order(sim, vel)
    if spin:
        sim.angular_velocities = np.tile([0, 0, Om], (2, 1))
    sim.prepare()
    c0 = sim.contacts()
    assert c0["f_hys"][0] == pytest.approx(-F, rel=1e-9)
    sim.dt = sim.contact_duration() / 60
    n_turn = int(2 * math.pi / Om / sim.dt)
    ft = []
    for _ in range(20):
        sim.run(n_turn // 20)
        cc = sim.contacts()
        assert len(cc["i"]) == 1, "the bond broke"
        ft.append(cc["f_t"][0])
    ft = np.array(ft)
    if spin:
        assert ft.max() < 1e-6 * F, ft.max()  # discretisation noise only; the control gives > 1e-2 F
        np.testing.assert_allclose(sim.angular_velocities[:, 2], Om, rtol=1e-9)
        # and the pair turned rigidly: its separation is unchanged
        sep = np.diff(sim.positions, axis=0)[0]
        assert np.linalg.norm(sep) == pytest.approx(d, rel=1e-5)
    else:
        assert ft.max() > 1e-2 * F


@pytest.mark.parametrize("kind", ["rolling", "torsion"])
def test_rolling_and_torsion_torques_oppose_relative_rotation(kind):
    """Spec "Tangential, rolling and torsion": with the viscous part alone the torque on i is
    rolling: d* n x f_r with f_r = -gamma_r v_r, v_r = -d* n x (w_i - w_j), i.e.
    -gamma_r d*^2 (dw - n (n . dw)); torsion: -gamma_o d*^2 (dw . n) n. On j: the negative."""
    a1, a2, delta, g = 0.5, 0.3, 0.004, 3.0
    ds = 2 * a1 * a2 / (a1 + a2)
    extra = dict(gamma_r=g, mu_r=1e6) if kind == "rolling" else dict(gamma_o=g, mu_o=1e6)
    mat = sd.Material(k1=1e4, k2=1e4, density=1.0, **extra)
    nvec = np.array([1.0, 2.0, 2.0]) / 3.0
    x1 = np.array([10.0, 10.0, 10.0])
    x2 = x1 - nvec * (a1 + a2 - delta)  # n from 2 to 1
    sim = two_spheres(mat, x1, x2, a1, a2)
    w1 = np.array([0.3, -1.1, 0.7])
    w2 = np.array([-0.2, 0.4, 0.5])
    sim.angular_velocities = in_current_order(sim, [w1, w2])
    sim.prepare()
    assert np.array_equal(sim.by_id(sim.angular_velocities), np.array([w1, w2]))
    T = sim.by_id(sim.torques)
    dw = w1 - w2
    if kind == "rolling":
        T_ref = -g * ds**2 * (dw - nvec * (nvec @ dw))
    else:
        T_ref = -g * ds**2 * (dw @ nvec) * nvec
    np.testing.assert_allclose(T[0], T_ref, rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(T[1], -T_ref, rtol=1e-12, atol=1e-14)
    assert T[0] @ dw < 0  # opposes the relative rotation


@pytest.mark.parametrize("kind", ["rolling", "torsion"])
def test_rolling_and_torsion_coulomb_limits(kind):
    """The largest rolling (torsion) torque is mu f_C d* (spec), f_C = f_n + kc delta."""
    a1, a2, delta, k1, kc, mu = 0.5, 0.3, 0.004, 1e4, 2e3, 0.05
    ds = 2 * a1 * a2 / (a1 + a2)
    extra = dict(gamma_r=1e9, mu_r=mu) if kind == "rolling" else dict(gamma_o=1e9, mu_o=mu)
    mat = sd.Material(k1=k1, k2=2 * k1, kc=kc, phi_f=0.5, density=1.0, **extra)
    nvec = np.array([0.0, 0.6, 0.8])
    sim = two_spheres(mat, [10, 10, 10], np.array([10, 10, 10]) - nvec * (a1 + a2 - delta), a1, a2)
    w = np.array([0.0, 0.8, -0.6]) if kind == "rolling" else nvec
    sim.angular_velocities = in_current_order(sim, [w, -w])
    sim.prepare()
    f_c = (k1 + kc) * delta  # fresh contact on the virgin branch
    T = sim.torques
    np.testing.assert_allclose(np.linalg.norm(T, axis=1), mu * f_c * ds, rtol=1e-12)
    assert np.all(np.einsum("ij,ij->i", T, sim.angular_velocities) < 0)


def test_rolling_spring_decelerates_relative_spin():
    mat = sd.Material(k1=1e4, k2=1e4, k_r=2e3, mu_r=10.0, k_o=2e3, mu_o=10.0, density=1.0)
    sim = two_spheres(mat, [10, 10, 10], [10 + 0.996, 10, 10])
    sim.angular_velocities = in_current_order(sim, [[0.0, 0.5, 0.5], [0.0, 0.0, 0.0]])
    sim.prepare()
    w = sim.by_id(sim.angular_velocities)
    dw0 = w[0] - w[1]
    sim.run(20)
    T = sim.by_id(sim.torques)
    w = sim.by_id(sim.angular_velocities)
    dw = w[0] - w[1]
    assert np.linalg.norm(dw) < np.linalg.norm(dw0)
    assert T[0] @ dw < 0 and T[1] @ dw > 0
    np.testing.assert_allclose(T[0], -T[1], rtol=1e-12)


# ============================================================================ identity edits


def test_writing_back_the_same_velocities_changes_nothing():
    """Setting the velocities to their current values is a no-op: the run must continue as if
    uninterrupted (to roundoff: the edit reorders the particles at a rebuild)."""
    x, r, L = load_pack()

    def make():
        sim = sd.Simulation(box=((0, 0, 0), (L, L, L)), dt=2e-4, periodic=True, seed=1)
        sim.add_species("g", sd.Material(k1=1e4, k2=1e4, k_s=2e3, mu_s=0.5, density=1.0))
        sim.add_particles(x, r, velocities=np.random.default_rng(1).normal(0, 0.1, x.shape))
        return sim

    a = make()
    a.run(400)
    b = make()
    b.run(200)
    b.velocities = b.velocities
    b.run(200)
    np.testing.assert_allclose(b.by_id(b.velocities), a.by_id(a.velocities), rtol=0, atol=1e-12)


# ============================================================================ stress


def test_wall_stress_equals_volume_average_in_static_packing():
    """Virial theorem: in static equilibrium (1/V) sum_c l (x) f summed over pair and wall
    contacts equals the boundary traction, so sigma_zz = F_wall/A for both walls."""
    x, r, L = load_pack()
    mat = sd.Material(k1=1e4, k2=1e4, k_s=2e3, mu_s=0.3, gamma_n=5.0, gamma_t=1.0, gamma_b=5.0,
                      gamma_br=1.0, density=1.0)
    zlo, zhi = (x[:, 2] - r).min(), (x[:, 2] + r).max()
    sim = sd.Simulation(box=((0, 0, zlo - 1), (L, L, zhi + 1)), dt=2e-4, periodic=(True, True, False), seed=1)
    sim.add_species("g", mat)
    sim.add_particles(x, r)
    bot = sim.add_wall((0, 0, 1), (0, 0, zlo + 0.01), mat, name="bottom")
    top = sim.add_wall((0, 0, -1), (0, 0, zhi - 0.01), mat, name="top",
                       motion=sd.CosineRamp(amplitude=0.25, period=0.4))
    sim.run(5000)
    e = sim.energies()
    assert e["kinetic"] < 2e-3 * e["elastic"]  # quasi-static
    assert top.speed == 0.0
    assert bot.area == pytest.approx(L * L) and top.area == pytest.approx(L * L)
    assert sim.volume() == pytest.approx(L * L * (top.point[2] - bot.point[2]), rel=1e-12)
    s = sim.stress()
    szz = s[2, 2]
    assert szz > 10.0  # compressed
    for w in (bot, top):
        assert w.stress == pytest.approx(szz, rel=0.03)
    assert 0.5 * (bot.stress + top.stress) == pytest.approx(szz, rel=0.01)
    assert sim.pressure() > 0
    np.testing.assert_allclose(s, s.T, atol=1e-3 * szz)  # static (torque balance): symmetric


def test_kinetic_stress_of_a_gas():
    """sigma_kin = (1/V) sum_p m_p v'_p (x) v'_p with v' relative to the mass-weighted mean."""
    rng = np.random.default_rng(5)
    L = 20.0
    sim = sd.Simulation(box=((0, 0, 0), (L, L, L)), dt=1e-4, periodic=True)
    sim.add_species("g", sd.Material(k1=1e4, k2=1e4, density=1.0))
    n = 200
    g = np.stack(np.meshgrid(*[np.arange(6) * (L / 6)] * 3, indexing="ij"), -1).reshape(-1, 3)[:n]
    r = rng.uniform(0.1, 0.4, n)
    v = rng.normal(0, 1.0, (n, 3)) + [0.5, -0.2, 0.1]  # with a mean flow
    sim.add_particles(g + 0.5, r, velocities=v)
    sim.prepare()
    assert len(sim.contacts()["i"]) == 0
    m = sphere_mass(r)
    vbar = (m[:, None] * v).sum(0) / m.sum()
    dv = v - vbar
    ref = np.einsum("p,pi,pj->ij", m, dv, dv) / L**3
    np.testing.assert_allclose(sim.by_id(sim.masses), m, rtol=1e-14)
    np.testing.assert_allclose(sim.stress("kinetic"), ref, rtol=1e-12)
    np.testing.assert_array_equal(sim.stress("contact"), np.zeros((3, 3)))
    np.testing.assert_allclose(sim.stress(), ref, rtol=1e-12)
    assert sim.pressure() == pytest.approx(np.trace(ref) / 3, rel=1e-12)


@pytest.mark.parametrize("across_boundary", [False, True])
def test_two_sphere_contact_stress_closed_form(across_boundary):
    """sigma = (1/V) l (x) f with l = r_i - r_j (minimum image), f = k1 delta l/|l| (fresh
    contact): k1 delta |l| u (x) u / V, positive (compressive) for repulsion."""
    L, k1, a1, a2, delta = 6.0, 1e4, 0.5, 0.3, 0.002
    u = np.array([1.0, 2.0, 2.0]) / 3.0
    sim = sd.Simulation(box=((0, 0, 0), (L, L, L)), dt=1e-4, periodic=True)
    sim.add_species("g", sd.Material(k1=k1, k2=k1, density=1.0))
    x1 = np.array([0.1, 0.2, 0.3]) if across_boundary else np.array([3.0, 3.0, 3.0])
    lvec = u * (a1 + a2 - delta)
    sim.add_particles([x1, (x1 - lvec) % L], [a1, a2])
    sim.prepare()
    ref = k1 * delta * np.linalg.norm(lvec) * np.outer(u, u) / L**3
    np.testing.assert_allclose(sim.stress(), ref, rtol=1e-9)
    assert sim.pressure() > 0


def test_pressure_sign_compression_and_tension():
    x, r, L = load_pack()
    sim = sd.Simulation(box=((0, 0, 0), (L, L, L)), dt=2e-4, periodic=True)
    sim.add_species("g", sd.Material(k1=1e4, k2=1e4, density=1.0))
    sim.add_particles(x, r)
    sim.prepare()
    assert sim.pressure() > 0  # the packing is overlapped: compressed
    # an adhesive pair in tension: f_hys < 0, so p = -|f| |l| / (3V) < 0
    k1, k2, kc = 1e4, 2e4, 5e3
    mat = sd.Material(k1=k1, k2=k2, kc=kc, phi_f=0.05, density=1.0)
    sim = sd.Simulation(box=((0, 0, 0), (6, 6, 6)), dt=1e-4, periodic=True)
    sim.add_species("g", mat)
    sim.add_particles([[3, 3, 3], [3 + 1 - 0.01, 3, 3]], [0.5, 0.5])
    sim.prepare()
    p = sim.positions
    p[np.argmax(p[:, 0]), 0] = 3 + 1 - 0.0015  # unload into tension
    sim.positions = p
    sim.prepare()
    c = sim.contacts()
    assert c["f_hys"][0] < 0
    assert sim.pressure() == pytest.approx(c["f_n"][0] * (1 - 0.0015) / (3 * 6**3), rel=1e-9)
    assert sim.pressure() < 0


# ============================================================================ coordination


def test_coordination_of_simple_cubic_lattice():
    n, a, eps = 5, 0.5, 0.002
    s = 2 * a * (1 - eps)
    L = n * s
    g = (np.stack(np.meshgrid(*[np.arange(n)] * 3, indexing="ij"), -1).reshape(-1, 3) + 0.5) * s
    sim = sd.Simulation(box=((0, 0, 0), (L, L, L)), dt=1e-4, periodic=True)
    sim.add_species("g", sd.Material(k1=1e4, k2=1e4, density=1.0))
    sim.add_particles(g, a)
    sim.prepare()
    N = n**3
    assert len(sim.contacts()["i"]) == 3 * N  # each of the 3N bonds once
    assert np.all(sim.contacts_per_particle() == 6)
    c = sim.coordination()
    assert c == {"C": 6.0, "C_no_rattlers": 6.0, "rattlers": 0}
    c = sim.coordination(min_contacts=7)  # everyone is a rattler by that standard
    assert c["C"] == 6.0 and c["C_no_rattlers"] == 0.0 and c["rattlers"] == N
    assert sim.volume_fraction() == pytest.approx(N * 4 / 3 * math.pi * a**3 / L**3, rel=1e-12)


# ============================================================================ time step


def two_species_sim(dt, allow_large_dt=False):
    sim = sd.Simulation(box=((0, 0, 0), (10, 10, 10)), dt=dt, periodic=False, allow_large_dt=allow_large_dt)
    ma = sd.Material(k1=1e4, k2=2e4, gamma_n=3.0, density=1.0)
    mb = sd.Material(k1=1e4, k2=3e4, gamma_n=1.0, density=2.0)
    sim.add_species("a", ma)
    sim.add_species("b", mb)
    sim.set_pair_material("a", "b", sd.Material(k1=1e4, k2=5e4, gamma_n=2.0, density=1.0))
    sim.add_particles([[2, 2, 2], [4, 2, 2]], 0.5, species="a")
    sim.add_particles([[2, 6, 2], [4, 6, 2]], 0.3, species="b")
    return sim


def t_c(k2, gamma, m_red):
    """Spec "Time step": t_c = pi / sqrt(k2/m_red - (gamma_n/(2 m_red))^2)."""
    return math.pi / math.sqrt(k2 / m_red - (gamma / (2 * m_red)) ** 2)


def test_contact_duration_is_the_shortest_pair():
    ma, mb = sphere_mass(0.5, 1.0), sphere_mass(0.3, 2.0)
    ref = min(t_c(2e4, 3.0, ma / 2), t_c(3e4, 1.0, mb / 2), t_c(5e4, 2.0, ma * mb / (ma + mb)))
    sim = two_species_sim(1e-5)
    assert sim.contact_duration() == pytest.approx(ref, rel=1e-13)
    # a stiffer wall against the light species is shorter still (wall: m_red = m_i)
    sim.add_wall((0, 0, 1), (0, 0, 0), sd.Material(k1=1e5, k2=1e6, gamma_n=0.5, density=1.0))
    assert sim.contact_duration() == pytest.approx(t_c(1e6, 0.5, mb), rel=1e-13)


def test_time_step_check_refuses_dt_above_t_c_over_10():
    tc = two_species_sim(1e-5).contact_duration()
    two_species_sim(tc / 10 * (1 - 1e-9)).run(3)  # just inside: runs
    sim = two_species_sim(tc / 10 * (1 + 1e-6))
    with pytest.raises(sd.TimeStepError) as ei:
        sim.run(3)
    msg = str(ei.value)
    assert "dt" in msg and "t_c" in msg
    numbers = [float(t) for t in re.findall(r"[-+]?\d+\.?\d*(?:[eE][-+]?\d+)?", msg)]
    assert any(x == pytest.approx(sim.dt, rel=1e-12) for x in numbers), msg
    assert any(x == pytest.approx(tc, rel=1e-12) for x in numbers), msg
    assert sim.step == 0
    sim = two_species_sim(tc, allow_large_dt=True)
    sim.run(3)
    assert sim.step == 3


# ============================================================================ memory of the cell grid


def _run_limited(code, limit_gib=1.0):
    prog = textwrap.dedent(f"""
        import resource
        resource.setrlimit(resource.RLIMIT_AS, ({int(limit_gib * 2**30)}, {int(limit_gib * 2**30)}))
        import numpy as np, sinterdem as sd
        m = sd.Material(k1=1e4, k2=1e4, density=1.0)
    """) + textwrap.dedent(code)
    return subprocess.run([sys.executable, "-c", prog], capture_output=True, text=True, timeout=120)


def test_sanity_of_the_memory_limited_runner():
    p = _run_limited("""
        sim = sd.Simulation(box=((0, 0, 0), (12, 12, 12)), dt=1e-4, periodic=False, threads=2)
        sim.add_species("g", m)
        sim.add_particles(np.random.default_rng(0).uniform(1, 11, (10, 3)), 0.5)
        sim.run(10)
        print("ok")
    """)
    assert p.returncode == 0 and "ok" in p.stdout, p.stderr[-2000:]


def test_prepare_on_an_empty_simulation_needs_no_memory():
    p = _run_limited("""
        sim = sd.Simulation(box=((0, 0, 0), (10, 10, 10)), dt=1e-4, periodic=True)
        sim.add_species("g", m)
        sim.prepare()
        print("ok")
    """)
    assert p.returncode == 0 and "ok" in p.stdout, p.stderr[-500:]


def test_dilute_system_in_a_large_box_needs_little_memory():
    p = _run_limited("""
        sim = sd.Simulation(box=((0, 0, 0), (1200, 1200, 1200)), dt=1e-4, periodic=False)
        sim.add_species("g", m)
        sim.add_particles(np.random.default_rng(0).uniform(10, 1190, (10, 3)), 0.5)
        sim.run(10)
        print("ok")
    """)
    assert p.returncode == 0 and "ok" in p.stdout, p.stderr[-500:]


def test_heal_with_walls_and_new_contacts_heals_the_walls_materials_too():
    """heal(walls=True, new_contacts=True): a wall contact formed after the heal gets the
    healed kc, as a particle pair does (the walls' materials carry it); without walls=True
    the walls keep theirs."""
    mat = sd.Material.from_ratios(k2=5e4, k1_k2=0.5, kc_k2=0.2)
    for walls in (False, True):
        sim = sd.Simulation(box=((0, 0, 0), (1e-4, 1e-4, 1e-4)), dt=1e-10, periodic=(True, True, False))
        sim.add_species("a", mat)
        sim.add_species("b", mat)
        sim.add_particles(np.array([[5e-5, 5e-5, 2e-5], [5e-5, 5e-5, 3.1e-5]]), 5e-6, species=[0, 1])
        sim.add_wall((0, 0, 1), (0, 0, 0), mat, name="bottom")
        sim.heal(3e4, walls=walls, new_contacts=True)
        assert sim.pair_material(0, 1).kc == 3e4 and sim.pair_material(1, 1).kc == 3e4
        for s in (0, 1):
            assert sim.wall("bottom").material(s).kc == (3e4 if walls else mat.kc)


def test_a_servo_walls_work_is_the_trapezoidal_sum_and_dissipation_stays_positive():
    """A servo wall compressing particles that start at rest is the only source of energy:
    its work is the trapezoidal sum of its force over its moves (a left-point sum, booked
    before, was -4.0e-9 J here against +1.27e-9, as the servo retreats when pressed hardest),
    and the dissipation the ledger infers from it is positive and below that work."""
    m = sd.Material(k1=1e3, k2=1e3, gamma_n=2e-4, density=2500)
    L = 5e-4
    sim = sd.Simulation(box=((0, 0, 0), (L, L, L)), periodic=(True, True, False), dt=1e-8, seed=3)
    sim.add_species("A", m)
    r = sd.packing.radii(150, "uniform", min=3e-5, max=4e-5, seed=2)
    sim.add_particles(sd.packing.random_loose(((0, 0, 0), (L, L, L)), r, periodic=(True, True, False), seed=1), r)
    sim.add_wall((0, 0, 1), (0, 0, 0), m, name="bot")
    top = sim.add_wall((0, 0, -1), (0, 0, L), m, name="top", motion=sd.Servo(target=200.0, gain=2e-3, max_speed=0.5))
    sim.dt = sim.contact_duration() / 50
    sim.prepare()
    seen = {"W": 0.0, "f": float(np.dot(top.force, top.normal)), "x": top.offset}

    def trapezoid(s):
        f = float(np.dot(top.force, top.normal))
        seen["W"] += -0.5 * (seen["f"] + f) * (top.offset - seen["x"])
        seen["f"], seen["x"] = f, top.offset

    sim.add_updater(trapezoid, sd.Periodic(1))
    sim.run(20000)
    e = sim.energies()
    assert top.work == pytest.approx(seen["W"], rel=1e-9, abs=1e-20)
    assert sim.walls[0].work == 0.0
    assert e["external_work"] > e["kinetic"] > 0
    assert 0 < e["dissipated"] < e["external_work"]


def test_the_energy_ledger_counts_from_the_first_run():
    """Without an energies() call before it, the ledger starts where the first run started
    (it once started at the first call, and a damped run showed no dissipation)."""
    def damped():
        m = sd.Material(k1=1e3, k2=1e3, gamma_n=2e-4, density=2500)
        sim = sd.Simulation(box=((0, 0, 0), (1e-3, 1e-3, 1e-3)), periodic=True, dt=1e-8)
        sim.add_species("A", m)
        sim.add_particles([[4e-4, 5e-4, 5e-4], [5.9e-4, 5e-4, 5e-4]], 1e-4,
                          velocities=[[0.01, 0, 0], [-0.01, 0, 0]])
        sim.dt = sim.contact_duration() / 50
        return sim
    a, b = damped(), damped()
    e0 = a.energies()
    a.run(20000)
    b.run(20000)
    ea, eb = a.energies(), b.energies()
    assert ea["dissipated"] > 0.1 * e0["kinetic"]
    assert eb["dissipated"] == ea["dissipated"]


def test_a_compute_moves_no_particle_in_the_arrays_the_user_holds(tmp_path):
    """A compute on a state the run has not listed (after add_particles, or an edit that
    stales the list) lists the pairs where the particles are stored: an array read before it
    still belongs to the same particles after it (a review found 60 of 64 velocities set back
    onto other particles, and VTK rows whose points were not their ids'). The run after it
    is the run without it, bit for bit."""
    def make():
        s = sd.Simulation(box=((0, 0, 0), (1e-3, 1e-3, 1e-3)), dt=1e-9, periodic=True)
        s.add_species("g", sd.Material(k1=1e4, k2=5e4))
        rng = np.random.default_rng(0)
        s.add_particles(rng.uniform(0, 1e-3, (64, 3)), 2e-5, velocities=rng.normal(0, 1e-2, (64, 3)))
        return s

    computes = (lambda s: s.pressure(), lambda s: s.contacts(), lambda s: s.coordination(),
                lambda s: s.energies(), lambda s: s.particle_stress(), lambda s: s.contacts_per_particle(),
                lambda s: sd.writers.VTKSeries(tmp_path / "vtk").write(s))
    for compute in computes:
        s = make()
        ids, x, v = s.ids.copy(), s.positions, s.velocities
        compute(s)
        assert np.array_equal(s.ids, ids) and np.array_equal(s.positions, x)
        v[:, 2] = 0.0
        s.velocities = v  # the documented edit pattern, across the compute
        assert np.array_equal(s.by_id(s.velocities), s.by_id(v))
    s = make()
    sd.writers.VTKSeries(tmp_path / "rows").write(s)
    meshio = pytest.importorskip("meshio")
    m = meshio.read(next((tmp_path / "rows").glob("particles_*.vtu")))
    order = np.argsort(m.point_data["id"])
    assert np.array_equal(m.points[order], s.by_id(s.positions))
    # and the run after a compute is the run without it
    a, b = make(), make()
    a.pressure()
    a.run(200)
    b.run(200)
    assert_bit_identical(a, b)


def test_a_compute_between_two_edits_changes_nothing_that_follows(tmp_path):
    """A compute on an edited state evaluates the law there (dt = 0) to have forces to measure.
    That evaluation is provisional: a further edit puts the history back, so the compute leaves
    no trace (it once left the intermediate state's delta_max: an adhesive force of -20 where
    +99.9 was right); a run or a heal keeps it, being the evaluation they would make."""
    mat = sd.Material(k1=1e4, k2=2e4, kc=2e3, phi_f=0.05, k_s=2e3, mu_s=0.5, density=1.0)

    def make():
        sim = sd.Simulation(box=((0, 0, 0), (6, 6, 6)), dt=1e-4, periodic=True)
        sim.add_species("g", mat)
        sim.add_particles([[3, 3, 3], [3.99, 3, 3]], [0.5, 0.5])  # overlap 0.01
        sim.run(1)
        return sim

    def edit_then(sim, between):
        p0 = sim.positions
        p = p0.copy()
        p[np.argmax(p[:, 0]), 0] -= 0.02  # overlap 0.03: delta_max would grow there
        sim.positions = p
        between(sim)
        sim.positions = p0
        sim.run(5)
        return sim

    plain = edit_then(make(), lambda s: None)
    c = plain.contacts()
    assert c["delta_max"][0] == pytest.approx(0.01, rel=1e-3) and c["f_n"][0] > 0
    for between in (lambda s: s.pressure(), lambda s: s.contacts(), lambda s: s.energies(),
                    lambda s: s.coordination()):
        assert_bit_identical(edit_then(make(), between), plain)
    # a restart written after the compute holds the state before it, and evolves the same
    sim = make()
    p0 = sim.positions
    p = p0.copy()
    p[np.argmax(p[:, 0]), 0] -= 0.02
    sim.positions = p
    sim.pressure()
    sim.save(tmp_path / "mid.restart")
    loaded = sd.Simulation.load(tmp_path / "mid.restart")
    for s in (sim, loaded):
        s.positions = p0
        s.run(5)
        assert_bit_identical(s, plain)
    # a run keeps the evaluation: compute then run equals run
    a, b = make(), make()
    for s in (a, b):
        q = s.positions
        q[0, 1] += 1e-3
        s.positions = q
    a.stress()
    a.run(5)
    b.run(5)
    assert_bit_identical(a, b)


def test_computes_after_a_dt_change_measure_the_last_evaluation():
    """The forces of a step are evaluated at half-step velocities, which computes take back
    with the dt of that step, not with a dt set since (that moved f_n by 0.05 of 245)."""
    sim = dense_with_walls()
    sim.run(100)
    before = (sim.stress(), sim.contacts()["f_n"])
    sim.dt = 0.5 * sim.dt
    after = (sim.stress(), sim.contacts()["f_n"])
    assert np.array_equal(before[0], after[0]) and np.array_equal(before[1], after[1])


def test_gravity_through_a_periodic_boundary_keeps_the_ledger(tmp_path):
    """Gravity's energy uses the unwrapped positions (image flags), so a sphere falling through
    a periodic boundary keeps converting potential into kinetic energy; before, each wrap
    booked -m g L as dissipation."""
    m = sd.Material(k1=1e4, k2=1e4, density=1.0)
    sim = sd.Simulation(box=((0, 0, 0), (10, 10, 10)), periodic=True, dt=1e-3, gravity=(-1.0, 0, 0))
    sim.add_species("g", m)
    sim.add_particles([[5.0, 5, 5]], 0.5)
    sim.run(6000)  # t = 6: x falls 18, through the boundary twice
    e = sim.energies()
    assert sim.images[0, 0] == -2 and sim.images[0, 1] == 0
    assert sim.unwrapped_positions[0, 0] == pytest.approx(5.0 - 18.0, rel=1e-9)
    assert abs(e["dissipated"]) < 1e-9 * e["kinetic"]
    # E_kin = E_grav(0) - E_grav(t), E_grav(0) = -m g . x0 = 5 m
    assert e["kinetic"] == pytest.approx(5.0 * sim.masses[0] - e["gravity"], rel=1e-9)
    sim.save(tmp_path / "g.restart")
    back = sd.Simulation.load(tmp_path / "g.restart")
    assert np.array_equal(back.images, sim.images) and back.energies()["gravity"] == e["gravity"]


def test_tilted_walls_bound_the_volume_as_their_planes_cut_the_box():
    """The sample's volume is the box (narrowed by opposite axis-aligned walls) cut by each
    tilted wall; closed forms: y + z <= 9 in a 10^3 box leaves 10 * 9^2 / 2, and a hopper's
    two walls, z >= 2 |x - 2| + 0.5 between walls at z = 0.5 and 3.5 in a 4^3 box, a prism of
    a triangle 3 high and 3 wide, 4 deep."""
    m = sd.Material(k1=1e4, k2=1e4, density=1.0)
    sim = sd.Simulation(box=((0, 0, 0), (10, 10, 10)), dt=1e-4, periodic=(True, False, False))
    sim.add_species("g", m)
    sim.add_particles([[5.0, 4.0, 1.0]], [0.5])
    sim.add_wall((0, 0, 1), (0, 0, 0), m, name="floor")
    assert sim.volume() == 1000.0
    sim.add_wall((0, -1, -1), (0, 0, 9.0), m, name="tilted")
    assert sim.volume() == pytest.approx(405.0, rel=1e-12)
    a3 = 4.0 / 3.0 * math.pi * 0.5**3
    assert sim.volume_fraction() == pytest.approx(a3 / 405.0, rel=1e-12)
    hop = sd.Simulation(box=((0, 0, 0), (4, 4, 4)), dt=1e-4, periodic=(False, True, False))
    hop.add_species("g", m)
    hop.add_particles([[2.0, 1.0, 2.5], [2.0, 3.0, 2.5]], [0.3, 0.3], velocities=[[0, 0, 0.2], [0, 0, -0.2]])
    hop.add_wall((0, 0, 1), (0, 0, 0.5), m)
    hop.add_wall((0, 0, -1), (0, 0, 3.5), m)
    assert hop.volume() == pytest.approx(4 * 4 * 3.0, rel=1e-12)
    hop.add_wall((-2, 0, 1), (2, 0, 0.5), m)
    hop.add_wall((2, 0, 1), (2, 0, 0.5), m)
    assert hop.volume() == pytest.approx(0.5 * 3.0 * 3.0 * 4.0, rel=1e-12)
    # the stress divides by that volume: the kinetic part of two spheres at +-v, 2 m v^2 / V
    mass = 4.0 / 3.0 * math.pi * 0.3**3
    assert hop.stress("kinetic")[2, 2] == pytest.approx(2 * mass * 0.2**2 / 18.0, rel=1e-12)


def test_spheres_touching_only_to_rounding_are_no_contact_and_the_restart_loads(tmp_path):
    """A review's pair: d^2 < (a_i + a_j)^2, yet the overlap the law computes (sum - d2/sqrt
    d2) rounds to -7e-20. It became a contact whose tensile branch stored delta_max = -1e-19,
    and the restart the engine wrote was refused at load. The spec's contact exists while
    delta > 0: now neither the vector law (the run) nor the scalar one (the compute) takes
    it, and the file loads."""
    mat = sd.Material(k1=1e3, k2=5e3, kc=1e3, density=2000.0)
    sim = sd.Simulation(((-1e-2,) * 3, (1e-2,) * 3), dt=1e-8, periodic=False)
    sim.add_species("a", mat)
    r = [0.0014056384754262791, 0.0018565412605498037, 0.0024753883473997386]
    a = [1.5500000000000002e-3, 1.8485456369107323e-3]
    assert math.fsum(x * x for x in r) < (a[0] + a[1]) ** 2  # within reach: the edge case
    sim.add_particles([r, [0.0, 0.0, 0.0]], a)
    sim.run(3)
    assert len(sim.contacts()["overlap"]) == 0
    assert np.all(sim.forces == 0.0)
    sim.save(tmp_path / "x.restart")
    sd.Simulation.load(tmp_path / "x.restart").run(3)


def test_local_healing_at_fraction_one_takes_the_contacts_on_the_adhesive_branch():
    """On the adhesive branch f = -kc delta the law moves the contact's limit to its overlap,
    so each such contact is at its tensile limit; rounding put f_min a few ulps beyond f and
    fraction = 1 healed 1 of 17 (a review). Pairs pulled apart from different compressions."""
    k1, k2, kc = 1e3, 5e3, 1e3
    mat = sd.Material(k1=k1, k2=k2, kc=kc, phi_f=0.05, density=2000.0)
    on_branch = healed = 0
    for t in range(20):
        sim = sd.Simulation(((0, 0, 0), (1e-2, 1e-2, 1e-2)), dt=1e-7, periodic=False)
        sim.add_species("a", mat)
        ids = sim.add_particles([[4e-3, 5e-3, 5e-3], [6e-3 - 2e-5, 5e-3, 5e-3]], [1e-3, 1e-3])
        sim.freeze(ids, velocity=np.array([[0, 0, 0], [-0.5, 0, 0]]))
        sim.run(100 + 7 * t)
        sim.freeze(ids, velocity=np.array([[0, 0, 0], [0.5, 0, 0]]))
        sim.run(300 + 3 * t)
        c = sim.contacts()
        if len(c["overlap"]) == 0 or c["f_hys"][0] != -kc * c["overlap"][0]:
            continue
        on_branch += 1
        healed += sim.heal(2 * kc, where="near_tensile_limit", fraction=1.0)
    assert on_branch >= 10 and healed == on_branch
