//! The law against closed-form values, branch by branch (spec "Normal force" and "Tangential").
use super::*;
use crate::material::{ContactParams, Material};

fn mat() -> Material {
    Material {
        k1: 1.0e3,
        k2: 5.0e3,
        kc: 1.0e3,
        phi_f: 0.05,
        ..Default::default()
    }
}

fn close(a: f64, b: f64, tol: f64) -> bool {
    (a - b).abs() <= tol * (1.0 + a.abs().max(b.abs()))
}

/// Quasi-static normal force along prescribed overlaps (no viscous term), as the probes do.
fn path(p: &ContactParams, d_star: f64, h: &mut NormalState, deltas: &[f64]) -> Vec<f64> {
    deltas
        .iter()
        .map(|&d| normal_force(p, d, 1.0 / d_star, h).f_hys)
        .collect()
}

const A: f64 = 1.0e-3; // radius of equal spheres: d* = a

#[test]
fn virgin_loading_slope_is_k1() {
    let p = ContactParams::from(&mat());
    let mut h = NormalState {
        delta_max: 0.0,
        kc: p.kc,
    };
    let ds: Vec<f64> = (1..50).map(|i| i as f64 * 1e-6).collect();
    for (d, f) in ds.iter().zip(path(&p, A, &mut h, &ds)) {
        assert!(close(f, p.k1 * d, 1e-14), "{f} vs {}", p.k1 * d);
    }
}

#[test]
fn partial_unload_gives_interpolated_stiffness_and_plastic_overlap() {
    let p = ContactParams::from(&mat());
    let delta_lim = p.k2 / (p.k2 - p.k1) * 0.05 * A;
    let dmax = 0.4 * delta_lim;
    let mut h = NormalState {
        delta_max: 0.0,
        kc: p.kc,
    };
    path(&p, A, &mut h, &[0.5 * dmax, dmax]);
    let k_star = p.k1 + (p.k2 - p.k1) * dmax / delta_lim;
    let delta_0 = (1.0 - p.k1 / k_star) * dmax;
    for d in [0.9 * dmax, 0.7 * dmax, delta_0 + 1e-9] {
        let o = normal_force(&p, d, 1.0 / A, &mut h);
        assert!(close(o.k, k_star, 1e-14));
        assert!(close(o.delta_0, delta_0, 1e-14));
        assert!(close(o.f_hys, k_star * (d - delta_0), 1e-12));
    }
    // reloading retraces the same line up to delta_max, then follows k1 again
    let o = normal_force(&p, 0.95 * dmax, 1.0 / A, &mut h);
    assert!(close(o.f_hys, k_star * (0.95 * dmax - delta_0), 1e-12));
    let o = normal_force(&p, 1.1 * dmax, 1.0 / A, &mut h);
    assert!(close(o.f_hys, p.k1 * 1.1 * dmax, 1e-12));
}

#[test]
fn tensile_extremum_and_adhesive_branch() {
    let p = ContactParams::from(&mat());
    let delta_lim = p.k2 / (p.k2 - p.k1) * 0.05 * A;
    let dmax = 0.6 * delta_lim;
    let mut h = NormalState {
        delta_max: 0.0,
        kc: p.kc,
    };
    path(&p, A, &mut h, &[dmax]);
    let k_star = p.k1 + (p.k2 - p.k1) * dmax / delta_lim;
    let delta_min = (k_star - p.k1) / (k_star + p.kc) * dmax;
    let f_min = -p.kc * delta_min;
    let (dm, fm) = tensile_extremum(&p, A, &h);
    assert!(close(dm, delta_min, 1e-14) && close(fm, f_min, 1e-14));
    // the unloading line reaches f_min exactly at delta_min
    let o = normal_force(&p, delta_min, 1.0 / A, &mut h);
    assert!(close(o.f_hys, f_min, 1e-12));
    // below delta_min the force follows -kc delta
    for d in [0.8 * delta_min, 0.5 * delta_min, 0.1 * delta_min] {
        let o = normal_force(&p, d, 1.0 / A, &mut h);
        assert!(
            close(o.f_hys, -p.kc * d, 1e-12),
            "{} vs {}",
            o.f_hys,
            -p.kc * d
        );
    }
}

#[test]
fn limit_branch_is_k2_times_delta_minus_phi_f_dstar_and_reversible() {
    let p = ContactParams::from(&mat());
    let delta_lim = p.k2 / (p.k2 - p.k1) * 0.05 * A;
    let mut h = NormalState {
        delta_max: 0.0,
        kc: p.kc,
    };
    path(&p, A, &mut h, &[0.5 * delta_lim, delta_lim]);
    for d in [
        1.2 * delta_lim,
        1.5 * delta_lim,
        1.1 * delta_lim,
        1.4 * delta_lim,
    ] {
        let o = normal_force(&p, d, 1.0 / A, &mut h);
        assert!(close(o.f_hys, p.k2 * (d - 0.05 * A), 1e-12));
        assert_eq!(h.delta_max, delta_lim);
    }
}

#[test]
fn reload_from_tension_does_not_depend_on_the_step() {
    let p = ContactParams::from(&mat());
    let delta_lim = p.k2 / (p.k2 - p.k1) * 0.05 * A;
    let dmax = 0.5 * delta_lim;
    let run = |nsteps: usize| {
        let mut h = NormalState {
            delta_max: 0.0,
            kc: p.kc,
        };
        path(&p, A, &mut h, &[dmax]);
        // unload deep into the tensile branch, in nsteps
        let (d_a, d_b) = (0.05 * dmax, 0.2 * dmax);
        for s in 1..=nsteps {
            normal_force(
                &p,
                dmax + (d_a - dmax) * s as f64 / nsteps as f64,
                1.0 / A,
                &mut h,
            );
        }
        for s in 1..=nsteps {
            normal_force(
                &p,
                d_a + (d_b - d_a) * s as f64 / nsteps as f64,
                1.0 / A,
                &mut h,
            );
        }
        (normal_force(&p, d_b, 1.0 / A, &mut h).f_hys, h.delta_max)
    };
    let (f1, m1) = run(1);
    let (f2, m2) = run(1000);
    assert!(close(f1, f2, 1e-12) && close(m1, m2, 1e-12), "{f1} {f2}");
    // and equals the closed form: the history through (d_a, -kc d_a)
    let d_a = 0.05 * dmax;
    let c = (p.k1 + p.kc) * d_a * delta_lim / (p.k2 - p.k1);
    let dm = 0.5 * (d_a + (d_a * d_a + 4.0 * c).sqrt());
    let k = p.k1 + (p.k2 - p.k1) * dm / delta_lim;
    let d0 = (1.0 - p.k1 / k) * dm;
    assert!(close(m1, dm, 1e-12));
    assert!(dm > 0.2 * dmax, "the reload stays on the new line");
    assert!(close(f1, k * (0.2 * dmax - d0), 1e-12));
    // the line through the tensile point is continuous there
    assert!(close(k * (d_a - d0), -p.kc * d_a, 1e-10));
}

#[test]
fn linear_spring_when_k1_equals_k2() {
    let p = ContactParams::from(&Material {
        k1: 2e3,
        k2: 2e3,
        kc: 0.0,
        ..Default::default()
    });
    let mut h = NormalState {
        delta_max: 0.0,
        kc: 0.0,
    };
    let ds = [1e-6, 3e-6, 2e-6, 5e-7, 4e-6];
    for (d, f) in ds.iter().zip(path(&p, A, &mut h, &ds)) {
        assert_eq!(f, 2e3 * d);
    }
}

#[test]
fn wall_contact_uses_dstar_two_a() {
    let g = sphere_wall(
        Vec3::new(0.0, 0.0, 0.9e-3),
        A,
        Vec3::ZERO,
        Vec3::new(0.0, 0.0, 1.0),
    )
    .unwrap();
    assert!(close(g.delta, 0.1e-3, 1e-12) && g.d_star == 2.0 * A && g.l_j == 0.0);
    let p = ContactParams::from(&mat());
    let delta_lim = p.k2 / (p.k2 - p.k1) * 0.05 * 2.0 * A;
    let mut h = NormalState {
        delta_max: 0.0,
        kc: p.kc,
    };
    normal_force(&p, 2.0 * delta_lim, g.inv_d_star, &mut h);
    assert!(close(h.delta_max, delta_lim, 1e-14));
    let o = normal_force(&p, 1.5 * delta_lim, g.inv_d_star, &mut h);
    assert!(close(
        o.f_hys,
        p.k2 * (1.5 * delta_lim - 0.05 * 2.0 * A),
        1e-12
    ));
    assert!(sphere_wall(
        Vec3::new(0.0, 0.0, 1.1e-3),
        A,
        Vec3::ZERO,
        Vec3::new(0.0, 0.0, 1.0)
    )
    .is_none());
}

#[test]
fn plastic_cycle_dissipates_the_triangle_and_elastic_cycle_nothing() {
    // trapezoidal work along a prescribed path; exact for piecewise-linear force laws when the
    // path's nodes include the kinks
    let work = |p: &ContactParams, dmax: f64| {
        let mut h = NormalState {
            delta_max: 0.0,
            kc: 0.0,
        };
        let n = 2000;
        let mut ds: Vec<f64> = (0..=n).map(|i| dmax * i as f64 / n as f64).collect();
        ds.extend((0..n).rev().map(|i| dmax * i as f64 / n as f64));
        let fs = path(p, A, &mut h, &ds);
        let mut w = 0.0;
        for k in 1..ds.len() {
            w += 0.5 * (fs[k] + fs[k - 1]) * (ds[k] - ds[k - 1]);
        }
        w
    };
    let el = ContactParams::from(&Material {
        k1: 1e3,
        k2: 1e3,
        ..Default::default()
    });
    let dmax = 1e-5;
    assert!(work(&el, dmax).abs() < 1e-15 * 0.5 * 1e3 * dmax * dmax * 1e3);
    let pl = ContactParams::from(&Material { kc: 0.0, ..mat() });
    let delta_lim = pl.k2 / (pl.k2 - pl.k1) * 0.05 * A;
    let dmax = 0.5 * delta_lim;
    let k = pl.k1 + (pl.k2 - pl.k1) * dmax / delta_lim;
    let d0 = (1.0 - pl.k1 / k) * dmax;
    let w = work(&pl, dmax);
    let triangle = 0.5 * pl.k1 * dmax * d0;
    // the unloading path crosses zero force at d0, which the grid does not hit exactly
    assert!(close(w, triangle, 1e-5), "{w} vs {triangle}");
}

fn contact_at_rest(
    p: &ContactParams,
    h: &mut ContactHistory,
    delta: f64,
    v_t: Vec3,
    dt: f64,
) -> ContactForces {
    let g = ContactGeometry::new(
        Vec3::new(0.0, 0.0, 1.0),
        delta,
        A,
        A - delta / 2.0,
        A - delta / 2.0,
    );
    let m = RelativeMotion {
        v_i: v_t,
        ..Default::default()
    };
    luding(&g, &m, p, h, dt)
}

#[test]
fn sliding_starts_at_the_coulomb_limit_and_resets_the_spring() {
    for tension in [false, true] {
        let m = Material {
            k_s: 1e3,
            mu_s: 0.5,
            mu_d: 0.5,
            ..mat()
        };
        let p = ContactParams::from(&m);
        let delta_lim = p.k2 / (p.k2 - p.k1) * 0.05 * A;
        let dmax = 0.5 * delta_lim;
        let mut h = ContactHistory::fresh(p.kc);
        let dt = 1e-3;
        contact_at_rest(&p, &mut h, dmax, Vec3::ZERO, dt);
        // tension: unload onto the attractive part of the line (f_hys < 0, above -kc delta)
        let k = p.k1 + (p.k2 - p.k1) * dmax / delta_lim;
        let d0 = (1.0 - p.k1 / k) * dmax;
        let delta = if tension { 0.95 * d0 } else { dmax };
        let f_n = k * (delta - d0);
        assert_eq!(f_n < 0.0, tension);
        let f_c = f_n + p.kc * delta;
        assert!(f_c > 0.0);
        let v = Vec3::new(1e-6, 0.0, 0.0);
        let mut onset = None;
        for s in 0..100_000 {
            let c = contact_at_rest(&p, &mut h, delta, v, dt);
            let ft = c.f_t.norm();
            if ft < 0.5 * f_c * (1.0 - 1e-12) {
                // sticking: f = -k_s xi with xi the accumulated displacement
                assert!(close(ft, p.k_s * 1e-9 * (s + 1) as f64, 1e-9));
            } else {
                onset.get_or_insert(s);
                assert!(close(ft, 0.5 * f_c, 1e-12));
                // spring reset to the length that gives the sliding force
                assert!(close(h.xi_t.norm(), 0.5 * f_c / p.k_s, 1e-12));
                assert!(c.f_t.x < 0.0, "friction opposes the motion");
            }
        }
        let s = onset.expect("sliding must start") as f64;
        // onset when k_s * xi first exceeds mu f_C
        assert!(
            (s + 1.0 - (0.5 * f_c / p.k_s / 1e-9)).abs() <= 1.0,
            "tension={tension} s={s}"
        );
    }
}

#[test]
fn coulomb_limit_variant_uses_abs_normal_force() {
    let m = Material {
        k_s: 1e3,
        mu_s: 0.5,
        mu_d: 0.5,
        coulomb: CoulombLimit::AbsNormalForce,
        ..mat()
    };
    let p = ContactParams::from(&m);
    let mut h = ContactHistory::fresh(p.kc);
    let delta = 1e-6;
    for _ in 0..10 {
        contact_at_rest(&p, &mut h, delta, Vec3::new(1.0, 0.0, 0.0), 1.0);
    }
    let c = contact_at_rest(&p, &mut h, delta, Vec3::new(1.0, 0.0, 0.0), 1.0);
    assert!(close(c.f_t.norm(), 0.5 * p.k1 * delta, 1e-12));
}

#[test]
fn rolling_and_torsion_torques_oppose_relative_rotation() {
    let m = Material {
        k_r: 1e3,
        k_o: 1e3,
        mu_r: 0.1,
        mu_o: 0.1,
        gamma_r: 1e-3,
        gamma_o: 1e-3,
        ..mat()
    };
    let p = ContactParams::from(&m);
    let n = Vec3::new(0.0, 0.0, 1.0);
    let g = ContactGeometry::new(n, 1e-6, A, A, A);
    for w in [
        Vec3::new(1.0, 0.0, 0.0),
        Vec3::new(0.0, -2.0, 0.0),
        Vec3::new(0.0, 0.0, 3.0),
    ] {
        let mut h = ContactHistory::fresh(p.kc);
        let mo = RelativeMotion {
            w_i: w,
            w_j: -w,
            ..Default::default()
        };
        let mut c = ContactForces::default();
        for _ in 0..5 {
            c = luding(&g, &mo, &p, &mut h, 1e-9);
        }
        assert!(c.torque_i.dot(w) < 0.0, "torque on i opposes its spin");
        assert!(c.torque_j.dot(-w) < 0.0, "torque on j opposes its spin");
        assert!(
            c.force.cross(n).norm() < 1e-12 * c.force.norm(),
            "pure spins: no tangential force"
        );
    }
}

#[test]
fn rigid_corotation_carries_the_spring_without_changing_the_force() {
    // A stretched tangential spring, then the pair turns rigidly about an axis normal to it:
    // the force keeps its magnitude and turns with the pair.
    let m = Material {
        k_s: 1e3,
        mu_s: 10.0,
        mu_d: 10.0,
        ..mat()
    };
    let p = ContactParams::from(&m);
    let mut h = ContactHistory::fresh(p.kc);
    let d = 2.0 * A - 1e-6;
    let geo = |theta: f64| {
        let n = Vec3::new(theta.cos(), theta.sin(), 0.0);
        sphere_sphere(n * d, A, A).unwrap()
    };
    let dt = 1e-4;
    let g0 = geo(0.0);
    // stretch along +z (tangent to the pair for every angle about z)
    for _ in 0..10 {
        luding(
            &g0,
            &RelativeMotion {
                v_i: Vec3::new(0.0, 0.0, 1e-4),
                ..Default::default()
            },
            &p,
            &mut h,
            dt,
        );
    }
    let f0 = luding(&g0, &RelativeMotion::default(), &p, &mut h, dt).f_t;
    // now rotate in the xy plane: spring along y becomes rotated
    let mut h2 = ContactHistory::fresh(p.kc);
    for _ in 0..10 {
        luding(
            &g0,
            &RelativeMotion {
                v_i: Vec3::new(0.0, 1e-4, 0.0),
                ..Default::default()
            },
            &p,
            &mut h2,
            dt,
        );
    }
    let omega = 10.0; // rad/s about z
    let mut theta: f64 = 0.0;
    for _ in 0..2000 {
        theta += omega * dt;
        let g = geo(theta);
        let n = g.n;
        // rigid rotation: v = Omega x r, both spin Omega
        let w = Vec3::new(0.0, 0.0, omega);
        let mo = RelativeMotion {
            v_i: w.cross(n * (d / 2.0)),
            v_j: w.cross(-n * (d / 2.0)),
            w_i: w,
            w_j: w,
        };
        let c = luding(&g, &mo, &p, &mut h2, dt);
        let ft = c.f_t;
        assert!(
            ft.dot(n).abs() < 1e-12 * ft.norm(),
            "tangential force stays tangential"
        );
        assert!(
            close(ft.norm(), f0.norm(), 1e-9),
            "{} vs {}",
            ft.norm(),
            f0.norm()
        );
        let t = Vec3::new(-theta.sin(), theta.cos(), 0.0);
        assert!(
            close(ft.dot(t), -f0.norm(), 1e-9),
            "force turns with the pair"
        );
    }
}

/// A pair within reach (d^2 < (a_i + a_j)^2) whose overlap rounds to <= 0 is no contact (a
/// review's pair: delta = -7e-20 became a contact with a negative delta_max); the vector law
/// agrees, lane by lane (`lanes`' tests run both on random batches; this one is pinned).
#[test]
fn spheres_touching_only_to_rounding_are_no_contact() {
    let r = Vec3::new(
        0.0014056384754262791,
        0.0018565412605498037,
        0.0024753883473997386,
    );
    let (a_i, a_j) = (1.5500000000000002e-3, 1.8485456369107323e-3);
    assert!(r.dot_fused(r) < (a_i + a_j) * (a_i + a_j));
    assert!(sphere_sphere(r, a_i, a_j).is_none());
    let g = sphere_sphere(r * 0.999, a_i, a_j).unwrap();
    assert!(g.delta > 0.0);
}
