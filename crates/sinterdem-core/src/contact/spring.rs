//! Linear springs with a Coulomb limit (Cundall-Strack): sliding, rolling, torsion.
use crate::vec3::Vec3;

/// Spring stiffness, viscosity and the static/dynamic limits (already times f_C).
#[derive(Clone, Copy, Debug)]
pub struct SpringLimit {
    pub k: f64,
    /// 1/k, or 0 for k = 0 (the spring then resets to zero length).
    pub inv_k: f64,
    pub gamma: f64,
    pub static_limit: f64,
    pub sliding_force: f64,
}

/// Force of a spring `xi` driven at relative velocity `v`; updates the spring.
///
/// The spring first advances by v dt, the velocity that moved the particles to the positions
/// the force is evaluated at, so it stays in step with the normal overlap (as in LAMMPS,
/// LIGGGHTS and YADE). Advancing it after the force instead lags it by one step, which acts as a
/// negative damping -k dt and makes an undamped spring gain energy.
/// Stick: the trial force -k xi - gamma v. Slip (|trial| > static limit): the force is capped at
/// the sliding force and the spring reset to the length that gives it. Returns the force and
/// whether the spring slipped (for the loss tally, `contact::losses`).
#[inline(always)]
pub fn spring_force(xi: &mut Vec3, v: Vec3, s: SpringLimit, dt: f64) -> (Vec3, bool) {
    *xi = v.mul_add(dt, *xi);
    let trial = xi.mul_add(-s.k, -(v * s.gamma));
    let t2 = trial.dot_fused(trial);
    if t2 <= s.static_limit * s.static_limit {
        (trial, false)
    } else {
        // the hardware square root and a division (correctly rounded: the same bits on every
        // instruction set), not `simd::rsqrt`: only slipping springs come here, so the divider
        // does not limit the loop, and it is 2 operations where the series takes 16 (the full
        // law, where 45 % of the rolling springs' registers slip in the benchmark: 0.96 of the
        // time on Zen 3)
        let f = trial * (s.sliding_force / t2.sqrt());
        *xi = -v.mul_add(s.gamma, f) * s.inv_k;
        (f, true)
    }
}

/// The same routine for a spring along a fixed axis (torsion), as a signed scalar.
#[inline(always)]
pub fn spring_force_scalar(xi: &mut f64, v: f64, s: SpringLimit, dt: f64) -> (f64, bool) {
    *xi = v.mul_add(dt, *xi);
    let trial = xi.mul_add(-s.k, -(s.gamma * v));
    if trial.abs() <= s.static_limit {
        (trial, false)
    } else {
        let f = s.sliding_force * 1f64.copysign(trial);
        *xi = -v.mul_add(s.gamma, f) * s.inv_k;
        (f, true)
    }
}

/// Rotates a tangential spring with the contact: projects it onto the plane normal to `n` and
/// restores its length, so a rigid co-rotation of the pair produces no force (objectivity).
/// `r` and `inv_d` give n = r inv_d (`ContactGeometry`): xi . n is taken as (xi . r) inv_d.
#[inline(always)]
pub fn rotate_into_plane(xi: Vec3, n: Vec3, r: Vec3, inv_d: f64) -> Vec3 {
    let len2 = xi.dot_fused(xi);
    if len2 == 0.0 {
        return xi;
    }
    // both from inputs the law has before n and 1/|xi|^2 (the spring's own length), so that
    // neither the dot product after n nor a division wait on the chain through 1/|r|
    let inv_len2 = 1.0 / len2;
    let xn = xi.dot_fused(r) * inv_d;
    let proj = n.mul_add(-xn, xi);
    // rescale by (1 - e)^(-1/2), e = (xi.n)^2/|xi|^2: the normal turns little in one step, so
    // e is tiny and the series 1 + e/2 + 3e^2/8 is exact to round-off there (no square root;
    // one correctly rounded division, the same on every instruction set)
    let e = (xn * xn) * inv_len2;
    if e < 1e-4 {
        proj * e.mul_add(0.375f64.mul_add(e, 0.5), 1.0)
    } else if e < 1.0 {
        proj * (1.0 / (1.0 - e).sqrt())
    } else {
        Vec3::ZERO
    }
}
