"""The compiled contact law (sinterdem.contact probes) against closed forms.

Every reference value below is computed here, in numpy, from the formulas of the normative
spec /work/shared/spec/contact-model.md ("Normal force", "Tangential, rolling and torsion
resistance", "Healing potential"), which follows Luding, Granular Matter 10 (2008) 235, and the
review's eq. (1) and its B table. The engine's own helpers are never used to make a reference.
"""

from pathlib import Path

import numpy as np
import pytest

import sinterdem as sd
from sinterdem import contact

K1, K2, KC, PHI = 1.0e3, 5.0e3, 1.0e3, 0.05
A1, A2 = 1.0e-3, 1.5e-3  # unequal radii, m


def mat(**kw):
    base = dict(k1=K1, k2=K2, kc=KC, phi_f=PHI)
    base.update(kw)
    return sd.Material(**base)


def d_star(a1, a2=None):
    """Spec "Geometry": d* = 2 a1 a2/(a1 + a2); a wall: 2 a1."""
    return 2.0 * a1 if a2 is None else 2.0 * a1 * a2 / (a1 + a2)


def lim(k1=K1, k2=K2, phi=PHI, ds=None):
    """Spec: delta_lim = k2/(k2 - k1) phi_f d*."""
    ds = d_star(A1, A2) if ds is None else ds
    return k2 / (k2 - k1) * phi * ds


def k_star(dm, k1=K1, k2=K2, dl=None):
    """Spec step 2: k* = k1 + (k2 - k1) min(delta_max/delta_lim, 1)."""
    dl = lim() if dl is None else dl
    return k1 + (k2 - k1) * min(dm / dl, 1.0)


def delta0(dm, k1=K1, dl=None):
    """Spec step 3: delta_0 = (1 - k1/k*) delta_max."""
    return (1.0 - k1 / k_star(dm, dl=dl)) * dm


def probe(m, path, a1=A1, a2=A2):
    return contact.normal_history(m, np.asarray(path, dtype=float), a1, a2)


# ----------------------------------------------------------------------------- normal force


def test_virgin_loading_slope_is_k1():
    dl = lim()
    path = np.linspace(0.01, 0.99, 60) * dl
    h = probe(mat(), path)
    np.testing.assert_allclose(h["force"], K1 * path, rtol=1e-13)
    np.testing.assert_array_equal(h["delta_max"], path)
    # the slope between successive points is k1 (independent of the step)
    np.testing.assert_allclose(np.diff(h["force"]) / np.diff(path), K1, rtol=1e-9)


def test_partial_unload_gives_k_star_and_delta_0():
    dl = lim()
    dm = 0.4 * dl
    ks, d0 = k_star(dm), delta0(dm)
    down = np.linspace(dm, d0 + 1e-3 * dm, 25)[1:]
    h = probe(mat(), np.concatenate([[0.5 * dm, dm], down]))
    f = h["force"][2:]
    np.testing.assert_allclose(f, ks * (down - d0), rtol=1e-12, atol=1e-12 * K1 * dl)
    np.testing.assert_allclose(h["k_star"][2:], ks, rtol=1e-14)
    np.testing.assert_allclose(h["delta_0"][2:], d0, rtol=1e-13)
    np.testing.assert_array_equal(h["delta_max"][2:], dm)  # no new plastic growth
    # the unloading slope is k*, and reloading retraces the same line up to delta_max,
    # then continues on the virgin branch k1 delta
    np.testing.assert_allclose(np.diff(f) / np.diff(down), ks, rtol=1e-9)
    up = np.concatenate([np.linspace(d0 + 1e-3 * dm, dm, 10), [1.2 * dm, 1.5 * dm]])
    h2 = probe(mat(), np.concatenate([[dm], down, up]))
    np.testing.assert_allclose(h2["force"][-12:-2], ks * (up[:10] - d0), rtol=1e-12, atol=1e-12 * K1 * dl)
    np.testing.assert_allclose(h2["force"][-2:], K1 * up[-2:], rtol=1e-13)


def test_largest_attraction_f_min_at_delta_min():
    dl = lim()
    dm = 0.6 * dl
    ks = k_star(dm)
    dmin = (ks - K1) / (ks + KC) * dm  # spec: delta_min = (k* - k1)/(k* + kc) delta_max
    fmin = -KC * dmin
    path = np.concatenate([[dm], np.linspace(dm, 1e-6 * dm, 20001)[1:]])
    f = probe(mat(), path)["force"]
    k = int(np.argmin(f))
    step = dm / 20000
    assert abs(path[k] - dmin) <= step
    assert f[k] == pytest.approx(fmin, rel=2 * step / dmin)
    # below delta_min the force follows the adhesive limit -kc delta exactly
    below = path < dmin * (1 - 1e-9)
    np.testing.assert_allclose(f[below], -KC * path[below], rtol=1e-12)
    # above it, the unloading line of the original history
    above = path > dmin * (1 + 1e-9)
    np.testing.assert_allclose(f[above], ks * (path[above] - delta0(dm)), rtol=1e-9, atol=1e-12 * K1 * dl)


def test_limit_branch_is_k2_delta_minus_phi_dstar_and_reversible():
    ds = d_star(A1, A2)
    dl = lim()
    # continuity of the law at the plastic limit: k1 delta_lim = k2 (delta_lim - phi d*)
    assert K1 * dl == pytest.approx(K2 * (dl - PHI * ds), rel=1e-13)
    load = np.linspace(0.05, 1.6, 80) * dl
    h = probe(mat(), load)
    beyond = load > dl
    np.testing.assert_allclose(h["force"][beyond], K2 * (load[beyond] - PHI * ds), rtol=1e-12)
    np.testing.assert_allclose(h["delta_max"][beyond], dl, rtol=1e-15)  # capped
    np.testing.assert_allclose(h["k_star"][beyond], K2, rtol=1e-15)
    # reversible: unload to 1.1 lim, load to 1.9 lim, back to 1.3 lim - always the same line
    cyc = np.concatenate([load, np.linspace(1.6, 1.1, 11) * dl, np.linspace(1.1, 1.9, 17) * dl,
                          np.linspace(1.9, 1.3, 13) * dl])
    h = probe(mat(), cyc)
    tail = cyc[len(load):]
    np.testing.assert_allclose(h["force"][len(load):], K2 * (tail - PHI * ds), rtol=1e-12)


def _dm_on_tension_line(delta, kc=KC, dl=None, k1=K1, k2=K2):
    """The history whose un-/reloading line passes through (delta, -kc delta) (spec step 5),
    found by bisection of g(dm) = k*(dm) (delta - delta_0(dm)) + kc delta = 0 (g decreases for
    dm > delta; k* is capped at k2 beyond delta_lim, which covers the spec's second case)."""
    dl = lim() if dl is None else dl

    def g(dm):
        k = k1 + (k2 - k1) * min(dm / dl, 1.0)
        return k * (delta - (1.0 - k1 / k) * dm) + kc * delta

    lo, hi = delta, (k2 + kc) * delta / (k2 - k1) + dl
    assert g(lo) > 0 > g(hi)
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if g(mid) > 0 else (lo, mid)
    return 0.5 * (lo + hi)


def ref_normal(path, k1=K1, k2=K2, kc=KC, ds=None):
    """An independent transcription of the spec's steps 1-5 (quasi-static, no viscosity)."""
    ds = d_star(A1, A2) if ds is None else ds
    dl = k2 / (k2 - k1) * PHI * ds
    dm, out = 0.0, []
    for d in path:
        if d <= 0:
            dm = 0.0
            out.append(0.0)
            continue
        if d > dm:
            dm = min(d, dl)
        k = k1 + (k2 - k1) * min(dm / dl, 1.0)
        f = k * (d - (1.0 - k1 / k) * dm)
        if f < -kc * d:
            f = -kc * d
            dm = _dm_on_tension_line(d, kc, dl, k1, k2)
        out.append(f)
    return np.array(out)


def test_random_paths_follow_the_spec_transcription():
    rng = np.random.default_rng(11)
    dl = lim()
    for trial in range(20):
        # a random walk through loading, unloading, tension, the limit branch and separation
        path = np.cumsum(rng.normal(0, 0.15, 300)) * dl
        path = np.abs(path) * np.where(rng.random(300) < 0.01, -1, 1)
        f = probe(mat(), path)["force"]
        np.testing.assert_allclose(f, ref_normal(path), rtol=1e-9, atol=1e-12 * K1 * dl)


@pytest.mark.parametrize("n_fine", [1, 7, 4000])
def test_reload_from_tensile_branch_is_exact_and_step_independent(n_fine):
    dl = lim()
    dm = 0.5 * dl
    ks = k_star(dm)
    dmin = (ks - K1) / (ks + KC) * dm
    d_r = 0.4 * dmin  # deep on the adhesive branch -kc delta
    dm_new = _dm_on_tension_line(d_r)
    assert d_r < dm_new < dm  # the history moved down
    d_up = 0.5 * (delta0(dm_new) + dm_new)  # reload target, on the new line, in compression
    # unload from dm to d_r and reload to d_up, either in single jumps or n_fine steps each
    down = np.linspace(dm, d_r, n_fine + 1)[1:]
    up = np.linspace(d_r, d_up, n_fine + 1)[1:]
    h = probe(mat(), np.concatenate([[dm], down, up, [1.3 * dm_new]]))
    i_r = n_fine  # index of d_r in the path
    assert h["force"][i_r] == pytest.approx(-KC * d_r, rel=1e-12)
    assert h["delta_max"][i_r] == pytest.approx(dm_new, rel=1e-10)
    # reloading follows the line of the new history (no lag of a fixed-point iteration)
    f_up = k_star(dm_new) * (d_up - delta0(dm_new))
    assert f_up > 0
    assert h["force"][-2] == pytest.approx(f_up, rel=1e-10)
    assert h["delta_max"][-2] == pytest.approx(dm_new, rel=1e-10)
    # past the new delta_max the contact is back on the virgin branch
    assert h["force"][-1] == pytest.approx(K1 * 1.3 * dm_new, rel=1e-13)


def test_reload_from_tension_at_limit_history():
    """A contact loaded beyond delta_lim and pulled into tension: the new history on k2."""
    ds = d_star(A1, A2)
    dl = lim()
    d_r = 0.2 * dl
    h = probe(mat(), [1.5 * dl, d_r, 0.9 * dl])
    # on the limit line, un-/reloading is k2 (delta - phi d*); tension is reached where
    # k2 (delta - phi d*) = -kc delta, i.e. delta_min = k2 phi d*/(k2 + kc)
    dmin = K2 * PHI * ds / (K2 + KC)
    assert d_r < dmin
    assert h["force"][1] == pytest.approx(-KC * d_r, rel=1e-12)
    dm_new = _dm_on_tension_line(d_r)
    assert h["delta_max"][1] == pytest.approx(dm_new, rel=1e-10)
    d_up = 0.5 * (delta0(dm_new) + dm_new)
    h = probe(mat(), [1.5 * dl, d_r, d_up, 1.2 * dm_new])
    assert h["force"][2] == pytest.approx(k_star(dm_new) * (d_up - delta0(dm_new)), rel=1e-10)
    assert h["force"][3] == pytest.approx(K1 * 1.2 * dm_new, rel=1e-13)


def test_wall_uses_dstar_two_a():
    a = A1
    ds = 2 * a
    dl = K2 / (K2 - K1) * PHI * ds
    path = np.array([0.3, 0.8, 1.2, 1.5, 0.9, 0.2, 0.05, 1.7]) * dl
    hw = contact.normal_history(mat(), path, a, None)
    # a sphere pair with d* = 2a (equal radii 2a) must give the same law
    hs = contact.normal_history(mat(), path, 2 * a, 2 * a)
    for k in ("force", "delta_max", "delta_0", "k_star"):
        np.testing.assert_array_equal(hw[k], hs[k])
    np.testing.assert_allclose(hw["delta_max"][2], dl, rtol=1e-15)  # capped at 2a-based limit
    assert hw["force"][3] == pytest.approx(K2 * (1.5 * dl - PHI * ds), rel=1e-12)


@pytest.mark.parametrize("end", [0.0, -1e-7])
def test_leaving_contact_erases_history(end):
    dl = lim()
    d = 0.05 * dl
    h = probe(mat(), [0.7 * dl, 0.3 * dl, end, d])
    assert h["force"][2] == 0.0 and h["delta_max"][2] == 0.0
    # a new contact starts on the virgin branch
    assert h["force"][3] == pytest.approx(K1 * d, rel=1e-13)
    assert h["delta_max"][3] == d
    # without the separation the same overlap would be deep in tension
    h2 = probe(mat(), [0.7 * dl, 0.3 * dl, d])
    assert h2["force"][2] < 0


def test_linear_spring_when_k1_equals_k2():
    m = sd.Material(k1=K2, k2=K2, kc=0.0)
    path = np.array([0.001, 0.5, 0.2, 3.0, 1.0]) * lim()
    np.testing.assert_allclose(probe(m, path)["force"], K2 * path, rtol=1e-14)


# ----------------------------------------------------------------------------- healing potential

# the review's table (spec "Healing potential"): kappa_1 = 1/5
B_TABLE = [(0, 0), (1 / 10, 4 / 3), (1 / 5, 2), (2 / 5, 8 / 3), (1 / 2, 20 / 7), (3 / 5, 3),
           (1, 20 / 6), (2, 40 / 11), (5, 50 / 13), (20, 400 / 101)]


@pytest.mark.parametrize("kt,b", B_TABLE)
def test_healing_prefactor_matches_review_table(kt, b):
    assert contact.healing_prefactor(0.2, kt) == pytest.approx(b, rel=1e-14, abs=1e-15)


def test_healing_prefactor_vectorised_and_potential():
    kts = np.array([t for t, _ in B_TABLE])
    bs = np.array([b for _, b in B_TABLE])
    np.testing.assert_allclose(contact.healing_prefactor(0.2, kts), bs, rtol=1e-14)
    phi = np.linspace(0, 1, 11)
    for kt, b in B_TABLE:
        c = contact.healing_potential(phi, 0.2, kt)
        np.testing.assert_allclose(c, b * phi**2 / (b * phi + 1), rtol=1e-14, atol=0)
    # Phi = 1 gives B/(B+1) < 1; kappa_t -> infinity gives B -> 1/kappa_1 - 1 = 4
    assert contact.healing_potential(1.0, 0.2, 20) == pytest.approx((400 / 101) / (501 / 101))
    assert contact.healing_prefactor(0.2, 1e12) == pytest.approx(4.0, rel=1e-10)


@pytest.mark.parametrize("kt", [0.1, 0.2, 0.4, 1.0, 5.0])
def test_the_laws_healing_potential_is_the_compiled_laws_largest_attraction(kt):
    """`healing_potential_of_the_law` against the compiled law: load to Phi delta_lim, unload
    finely into tension; the most negative force over k1 delta_lim. The review's B-form agrees
    only at kappa_t = kappa_1 (a review found 0.1333 against 0.1714 at kappa_t = 0.4)."""
    k2, k1 = 5.0e3, 1.0e3  # kappa_1 = 0.2
    m = mat(k1=k1, k2=k2, kc=kt * k2)
    dl = lim(k1=k1, k2=k2)
    for phi in (0.3, 0.7, 1.0):
        # the unloading passes through the extremum (spec: delta_min = k* delta_0/(k* + kc))
        ks = k1 + (k2 - k1) * phi
        d_min = ks * (1.0 - k1 / ks) * phi * dl / (ks + kt * k2)
        down = np.sort(np.append(np.linspace(phi * dl, 1e-9 * dl, 2001), d_min))[::-1]
        f = contact.normal_path(m, np.concatenate([np.linspace(0, phi * dl, 200)[1:], down]), A1, A2)
        law = contact.healing_potential_of_the_law(phi, 0.2, kt)
        assert -f.min() / (k1 * dl) == pytest.approx(law, rel=1e-9)
        review = contact.healing_potential(phi, 0.2, kt)
        assert (review == pytest.approx(law, rel=1e-12)) == (kt == 0.2)


# ----------------------------------------------------------------------------- tangential


KS = 800.0
DELTA = 0.3 * lim()


def tpath(m, xs, a2=A2):
    xs = np.asarray(xs, dtype=float)
    return contact.tangential_path(m, DELTA, xs, A1, a2)


def ref_spring(xs, ks, static, sliding):
    """Spec "Tangential": xi += dx; trial = -k_s xi; stick if |trial| <= mu_s f_C, otherwise
    f = mu_d f_C trial/|trial| and xi = -f/k_s (quasi-static: no viscosity)."""
    xi, prev, out = np.zeros(3), np.zeros(3), []
    for x in xs:
        dx = np.array([x[0] - prev[0], x[1] - prev[1], 0.0])
        prev = x
        xi = xi + dx
        t = -ks * xi
        if np.linalg.norm(t) > static:
            t = sliding * t / np.linalg.norm(t)
            xi = -t / ks
        out.append(t)
    return np.array(out)


@pytest.mark.parametrize("coulomb", ["adhesive_limit", "abs_normal_force"])
def test_sliding_onset_at_mu_f_c(coulomb):
    mu = 0.5
    m = mat(k_s=KS, mu_s=mu, coulomb=coulomb)
    f_n = K1 * DELTA  # virgin branch at this overlap
    # spec: f_C = max(0, f_n + kc delta) (Luding 2008); the option: f_C = |f_n| (YADE, MercuryDPM)
    f_c = f_n + KC * DELTA if coulomb == "adhesive_limit" else abs(f_n)
    x_onset = mu * f_c / KS
    # a displacement in the (x, y) plane, direction (3, 4)/5; the z component is ignored
    u = np.array([0.6, 0.8, 0.0])
    s = np.linspace(0, 2.0, 201)[1:] * x_onset
    xs = s[:, None] * u[None, :] + np.array([0, 0, 7.0])
    f = tpath(m, xs)
    mag = np.linalg.norm(f, axis=1)
    stick = s <= x_onset * (1 - 1e-9)
    np.testing.assert_allclose(f[stick], -KS * s[stick, None] * u, rtol=1e-12, atol=1e-15 * KS * x_onset)
    slide = s > x_onset * (1 + 1e-9)
    np.testing.assert_allclose(mag[slide], mu * f_c, rtol=1e-12)
    np.testing.assert_allclose(f[slide] / mag[slide, None], -u[None, :] * np.ones((slide.sum(), 1)), atol=1e-12)
    assert np.all(f[:, 2] == 0.0)
    # reversal after sliding: the spring was reset to the sliding force, so the force
    # decreases by k_s per unit back-displacement from mu f_C
    back = s[-1] - np.linspace(0, 0.5, 11)[1:] * x_onset
    xs2 = np.concatenate([xs, back[:, None] * u[None, :]])
    f2 = tpath(m, xs2)[len(xs):]
    expect = mu * f_c - KS * (s[-1] - back)
    np.testing.assert_allclose(f2 @ -u, expect, rtol=1e-10)


def test_static_and_dynamic_friction_stick_slip():
    """mu_d < mu_s: onset at mu_s f_C, then the force drops to mu_d f_C and the contact sticks
    again: a quasi-static sawtooth between mu_d f_C and mu_s f_C."""
    mu_s, mu_d = 0.5, 0.3
    m = mat(k_s=KS, mu_s=mu_s, mu_d=mu_d)
    f_c = (K1 + KC) * DELTA
    s = np.linspace(0, 6.07, 600)[1:] * mu_s * f_c / KS  # no point exactly at an onset
    xs = s[:, None] * np.array([[1.0, 0.0, 0.0]])
    f = tpath(m, xs)
    np.testing.assert_allclose(f, ref_spring(xs, KS, mu_s * f_c, mu_d * f_c), rtol=1e-12, atol=1e-15 * f_c)
    mag = np.linalg.norm(f, axis=1)
    assert mag.max() <= mu_s * f_c * (1 + 1e-12)
    assert np.isclose(mag, mu_d * f_c, rtol=1e-12).sum() >= 3  # several slips
    assert mag[s > mu_s * f_c / KS * 1.001].min() >= mu_d * f_c * (1 - 1e-12)


def test_tangential_path_2d_circle_follows_spec_transcription():
    m = mat(k_s=KS, mu_s=0.4, mu_d=0.35)
    f_c = (K1 + KC) * DELTA
    R = 1.5 * 0.4 * f_c / KS
    t = np.linspace(0, 4 * np.pi, 400)
    xs = np.stack([R * np.cos(t) - R, R * np.sin(t), np.zeros_like(t)], 1)
    f = tpath(m, xs)
    np.testing.assert_allclose(f, ref_spring(xs, KS, 0.4 * f_c, 0.35 * f_c), rtol=1e-9, atol=1e-12 * f_c)


def test_no_adhesion_variants_agree():
    """With kc = 0, f_n + kc delta = |f_n| on the virgin branch: both Coulomb options agree."""
    xs = np.linspace(0, 3e-3 * DELTA, 40)[:, None] * np.array([[1.0, 0.0, 0.0]])
    a = tpath(mat(kc=0.0, k_s=KS, mu_s=0.4), xs)
    b = tpath(mat(kc=0.0, k_s=KS, mu_s=0.4, coulomb="abs_normal_force"), xs)
    np.testing.assert_array_equal(a, b)


def test_wall_tangential_limit():
    m = mat(k_s=KS, mu_s=0.5)
    f_c = (K1 + KC) * DELTA
    xs = np.array([[10 * 0.5 * f_c / KS, 0, 0]])
    f = contact.tangential_path(m, DELTA, xs, A1, None)
    assert np.linalg.norm(f[0]) == pytest.approx(0.5 * f_c, rel=1e-12)


# ----------------------------------------------------------------------------- in the engine


PACK = str(Path(__file__).resolve().parent / "data" / "pack_1728.txt")  # copy of shared/bench


def _pack():
    with open(PACK) as f:
        f.readline()
        L = float(f.readline().split()[1])
    d = np.loadtxt(PACK, skiprows=2)
    return d[:, :3], d[:, 3], L


@pytest.mark.parametrize("coulomb", ["adhesive_limit", "abs_normal_force"])
def test_engine_coulomb_limit_including_tension(coulomb):
    """In a shaken adhesive packing every contact satisfies |f_t| <= mu_s f_C, the sliding ones
    carry exactly mu_d f_C, and some of those are in tension (f_n < 0): the tension case of
    f_C = f_n + kc delta (spec "Tangential"), or |f_n| for the option."""
    x, r, L = _pack()
    k1, k2, kc, mu_s, mu_d = 1e4, 2e4, 5e3, 0.5, 0.4
    m = sd.Material(k1=k1, k2=k2, kc=kc, phi_f=0.002, k_s=2e3, mu_s=mu_s, mu_d=mu_d, gamma_t=0.5,
                    gamma_n=2.0, density=1.0, coulomb=coulomb)
    sim = sd.Simulation(box=((0, 0, 0), (L, L, L)), dt=2e-4, periodic=True, seed=3)
    sim.add_species("g", m)
    rng = np.random.default_rng(3)
    sim.add_particles(x, r, velocities=rng.normal(0, 0.5, x.shape))
    sim.run(400)
    c = sim.contacts()
    fn, ft, d = c["f_n"], c["f_t"], c["overlap"]
    fc = np.maximum(0.0, fn + kc * d) if coulomb == "adhesive_limit" else np.abs(fn)
    scale = np.abs(fn).max()
    assert np.all(ft <= mu_s * fc * (1 + 1e-9) + 1e-12 * scale)
    sliding = np.isclose(ft, mu_d * fc, rtol=1e-9, atol=0) & (fc > 0)
    assert sliding.sum() > 20
    assert (sliding & (fn < 0)).sum() > 3, "no sliding contact in tension was seen"
    if coulomb == "adhesive_limit":
        # in tension, the limit is above mu |f_n| - the option would differ there
        t = sliding & (fn < 0)
        assert np.all(ft[t] > 0)
