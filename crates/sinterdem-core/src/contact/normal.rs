//! Luding's hysteretic, elasto-plastic, adhesive normal force (spec "Normal force").
use crate::material::ContactParams;

/// The normal part of a contact's history: the largest overlap reached (after the tensile
/// adjustment).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct NormalState {
    pub delta_max: f64,
    /// Adhesion stiffness of this contact: the material's kc when it formed, or a healed value.
    pub kc: f64,
}

/// What the normal law reports besides the force.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct NormalOut {
    /// Elastic-plastic-adhesive force (no viscous part), positive = repulsion.
    pub f_hys: f64,
    /// Un-/reloading stiffness k* of the current history.
    pub k: f64,
    /// Plastic overlap delta_0 of the current history.
    pub delta_0: f64,
}

/// k* for a given delta_max, capped at k2 (the limit branch); `inv_lim` = 1/delta_lim.
#[inline(always)]
fn unloading_stiffness(p: &ContactParams, delta_max: f64, inv_lim: f64) -> f64 {
    let frac = delta_max * inv_lim; // 0 for a linear spring (delta_lim infinite)
    (p.k2 - p.k1).mul_add(if frac < 1.0 { frac } else { 1.0 }, p.k1)
}

/// Hysteretic force at overlap `delta > 0` for a contact with 1/d* = `inv_d_star`; updates the
/// history in place. Pure apart from the history it is handed.
///
/// f = k* (delta - delta_0) is evaluated as k* delta - (k* - k1) delta_max, which needs no
/// division; delta_0 is reported for output only.
#[inline(always)]
pub fn normal_force(
    p: &ContactParams,
    delta: f64,
    inv_d_star: f64,
    h: &mut NormalState,
) -> NormalOut {
    let inv_lim = p.inv_lim_per_dstar * inv_d_star;
    // 1. loading, capped at the plastic limit
    if delta > h.delta_max {
        h.delta_max = if delta * inv_lim < 1.0 {
            delta
        } else {
            1.0 / inv_lim
        };
    }
    // 2.-4. the un-/reloading line through (delta_0, 0) with slope k*
    let dm = h.delta_max;
    let mut k = unloading_stiffness(p, dm, inv_lim);
    let mut f_hys = k.mul_add(delta, -((k - p.k1) * dm));
    let mut dm_out = dm;
    // 5. tensile limit -kc delta, with the exact history that puts the current point on the line
    let kc = h.kc;
    if f_hys < -kc * delta {
        f_hys = -kc * delta;
        let dmt = tensile_history(p, delta, 1.0 / inv_lim, kc);
        h.delta_max = dmt;
        k = unloading_stiffness(p, dmt, inv_lim);
        dm_out = dmt;
    }
    NormalOut {
        f_hys,
        k,
        delta_0: (k - p.k1) / k * dm_out,
    }
}

/// The delta_max whose un-/reloading line passes through (delta, -kc delta), solved exactly
/// (not by a fixed-point step per time step, so reloading from tension does not depend on dt).
#[inline]
pub fn tensile_history(p: &ContactParams, delta: f64, delta_lim: f64, kc: f64) -> f64 {
    // k(dm) (delta - delta_0(dm)) = -kc delta with k linear in dm:
    // dm^2 - delta dm - (k1 + kc) delta delta_lim / (k2 - k1) = 0
    let c = (p.k1 + kc) * delta * delta_lim / (p.k2 - p.k1);
    let dm = 0.5 * (delta + (delta * delta + 4.0 * c).sqrt());
    if dm < delta_lim {
        dm
    } else {
        // on the limit branch k = k2: delta_0 = (1 + kc/k2) delta = (1 - k1/k2) dm
        (1.0 + kc / p.k2) * delta / (1.0 - p.k1 / p.k2)
    }
}

/// Hysteretic force of a history at overlap delta without changing it (for measurement and
/// healing criteria): the force the next evaluation would give at the same overlap.
pub fn peek_force(p: &ContactParams, delta: f64, d_star: f64, h: &NormalState) -> NormalOut {
    let mut tmp = *h;
    normal_force(p, delta, 1.0 / d_star, &mut tmp)
}

/// Largest attraction on the current unloading line: (delta_min, f_min).
pub fn tensile_extremum(p: &ContactParams, d_star: f64, h: &NormalState) -> (f64, f64) {
    let k = unloading_stiffness(p, h.delta_max, p.inv_lim_per_dstar / d_star);
    let delta_min = (k - p.k1) / (k + h.kc) * h.delta_max;
    (delta_min, -h.kc * delta_min)
}
