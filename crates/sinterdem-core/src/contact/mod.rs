//! Contact laws as pure functions: `luding(geometry, motion, params, history, dt)` returns the
//! forces and updates nothing but the history it is handed, so it is tested without a simulation.
//!
//! Sign conventions (spec "Geometry"): n points from j to i, the force returned acts on i, the
//! pair's forces are equal and opposite, torques are returned for both partners.
pub mod geometry;
pub mod lanes;
pub mod losses;
pub mod normal;
pub mod spring;

pub use geometry::{sphere_cylinder, sphere_sphere, sphere_wall, ContactGeometry};
pub use losses::{contact_losses, ended_contact_losses, Losses};
pub use normal::{normal_force, peek_force, tensile_extremum, NormalOut, NormalState};

use crate::material::{ContactParams, CoulombLimit};
use crate::vec3::Vec3;
use spring::{rotate_into_plane, spring_force, spring_force_scalar, SpringLimit};

/// Everything a contact remembers between steps. Stored next to the neighbour list entry.
/// `active` marks a contact that was in touch at its last evaluation; the default (all zero,
/// inactive) is "no contact yet".
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct ContactHistory {
    pub active: bool,
    pub normal: NormalState,
    /// Tangential spring (displacement of i relative to j at the contact point), m.
    pub xi_t: Vec3,
    /// Rolling spring, m.
    pub xi_r: Vec3,
    /// Torsion spring along n (the spec's 3-vector along n, kept as its signed length), m.
    pub xi_o: f64,
}

impl ContactHistory {
    #[inline(always)]
    pub fn is_active(&self) -> bool {
        self.active
    }
    /// The nine numbers of the history in the contact store's field order: delta_max, kc,
    /// xi_t (3), xi_r (3), xi_o.
    #[inline(always)]
    pub fn fields(&self) -> [f64; 9] {
        [
            self.normal.delta_max,
            self.normal.kc,
            self.xi_t.x,
            self.xi_t.y,
            self.xi_t.z,
            self.xi_r.x,
            self.xi_r.y,
            self.xi_r.z,
            self.xi_o,
        ]
    }
    /// A contact that forms now, with the pair's adhesion stiffness.
    #[inline(always)]
    pub fn fresh(kc: f64) -> Self {
        ContactHistory {
            active: true,
            normal: NormalState { delta_max: 0.0, kc },
            ..Default::default()
        }
    }
}

/// Velocities of the two partners (a wall: its translation velocity and zero spin).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct RelativeMotion {
    pub v_i: Vec3,
    pub v_j: Vec3,
    pub w_i: Vec3,
    pub w_j: Vec3,
}

/// Result of one contact evaluation.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct ContactForces {
    /// Total force on i (on j: its negative), N.
    pub force: Vec3,
    /// Torques on i and on j, N m.
    pub torque_i: Vec3,
    pub torque_j: Vec3,
    /// Normal force along n including the viscous term, N (positive = repulsion).
    pub f_n: f64,
    /// The hysteretic part alone, and the un-/reloading stiffness and plastic overlap.
    pub normal: NormalOut,
    /// Tangential force, rolling and torsion "forces" (torque / d*), N.
    pub f_t: Vec3,
    pub f_r: Vec3,
    pub f_o: f64,
    /// Which springs slipped at this evaluation (`SLIP_SLIDING`, `SLIP_ROLLING`,
    /// `SLIP_TORSION`): the loss tally books a slipping spring's loss as friction.
    pub slipped: u8,
}

pub const SLIP_SLIDING: u8 = 1;
pub const SLIP_ROLLING: u8 = 2;
pub const SLIP_TORSION: u8 = 4;

/// Luding's contact: elasto-plastic adhesive normal force, tangential sliding, rolling and
/// torsion resistance. `g.delta` must be > 0 (the caller ends contacts at delta <= 0).
///
/// The law uses fused multiply-adds (as its lane-wise twin in `lanes` does): compiled for the
/// FMA instructions where the CPU has them, else through the C library's `fma`, which gives the
/// same, correctly rounded, bits.
#[inline]
pub fn luding(
    g: &ContactGeometry,
    m: &RelativeMotion,
    p: &ContactParams,
    h: &mut ContactHistory,
    dt: f64,
) -> ContactForces {
    #[cfg(target_arch = "x86_64")]
    {
        if std::is_x86_feature_detected!("fma") {
            // SAFETY: the CPU has FMA
            return unsafe { luding_fma(g, m, p, h, dt) };
        }
    }
    luding_in_line(g, m, p, h, dt)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "fma")]
unsafe fn luding_fma(
    g: &ContactGeometry,
    m: &RelativeMotion,
    p: &ContactParams,
    h: &mut ContactHistory,
    dt: f64,
) -> ContactForces {
    luding_in_line(g, m, p, h, dt)
}

#[inline(always)]
fn luding_in_line(
    g: &ContactGeometry,
    m: &RelativeMotion,
    p: &ContactParams,
    h: &mut ContactHistory,
    dt: f64,
) -> ContactForces {
    let n = g.n;
    if !h.is_active() {
        *h = ContactHistory::fresh(p.kc);
    }
    // relative velocity at the contact point, of i with respect to j
    // (fused multiply-adds where lanes.rs has them: Vec3::mul_add)
    let dv = m.v_i - m.v_j;
    let v_ij = dv - m.w_j.mul_add(g.l_j, m.w_i * g.l_i).cross_fused(n);
    // the spins' part of v_ij is normal to n, so v_n = (v_i - v_j) . n, which is ready as soon
    // as n is (off the chain through the branch lengths and the cross product)
    let v_n = dv.dot_fused(n);
    let v_t = n.mul_add(-v_n, v_ij);

    // without a plastic limit f_hys = k1 delta whatever delta_max is, and with the Coulomb
    // limit from |f_n| kc acts nowhere: such a law keeps no normal history (the lanes skip
    // its loads and stores; k1 delta is the general branch's result bit for bit)
    let nf = if p.normal_history {
        normal_force(p, g.delta, g.inv_d_star, &mut h.normal)
    } else {
        NormalOut {
            f_hys: p.k1 * g.delta,
            k: p.k1,
            delta_0: 0.0,
        }
    };
    // d(delta)/dt = -v_n
    let f_n = (-p.gamma_n).mul_add(v_n, nf.f_hys);
    let f_c = match p.coulomb {
        CoulombLimit::FromAdhesiveLimit => positive_part(h.normal.kc.mul_add(g.delta, f_n)),
        CoulombLimit::AbsNormalForce => f_n.abs(),
    };

    let mut out = ContactForces {
        f_n,
        normal: nf,
        ..Default::default()
    };
    // the rolling and torsion torques: +b_t on i, -b_t on j (the sliding torque is added at the
    // end, from n x f_t, so that only f_t and b_t are carried through the law)
    let mut b_t = Vec3::ZERO;

    if p.sliding {
        h.xi_t = rotate_into_plane(h.xi_t, n, g.r, g.inv_d);
        let s = SpringLimit {
            k: p.k_s,
            inv_k: p.inv_k_s,
            gamma: p.gamma_t,
            static_limit: p.mu_s * f_c,
            sliding_force: p.mu_d * f_c,
        };
        let (f_t, slip) = spring_force(&mut h.xi_t, v_t, s, dt);
        out.f_t = f_t;
        out.slipped |= SLIP_SLIDING * slip as u8;
    }
    if p.rolling {
        h.xi_r = rotate_into_plane(h.xi_r, n, g.r, g.inv_d);
        let v_r = n.cross_fused(m.w_i - m.w_j) * -g.d_star;
        let lim = p.mu_r * f_c;
        let s = SpringLimit {
            k: p.k_r,
            inv_k: p.inv_k_r,
            gamma: p.gamma_r,
            static_limit: lim,
            sliding_force: lim,
        };
        let (f_r, slip) = spring_force(&mut h.xi_r, v_r, s, dt);
        out.slipped |= SLIP_ROLLING * slip as u8;
        b_t = n.cross_fused(f_r) * g.d_star;
        out.f_r = f_r;
    }
    if p.torsion {
        // the spring along n turns with n: its signed length is the rotated spring
        let v_o = g.d_star * (m.w_i - m.w_j).dot_fused(n);
        let lim = p.mu_o * f_c;
        let s = SpringLimit {
            k: p.k_o,
            inv_k: p.inv_k_o,
            gamma: p.gamma_o,
            static_limit: lim,
            sliding_force: lim,
        };
        let (f_o, slip) = spring_force_scalar(&mut h.xi_o, v_o, s, dt);
        out.slipped |= SLIP_TORSION * slip as u8;
        let t = g.d_star * f_o;
        b_t = n.mul_add(t, b_t);
        out.f_o = f_o;
    }
    out.force = n.mul_add(f_n, out.f_t);
    // torques of the forces at the contact point (branch lengths l) and of rolling and torsion
    let nxf = n.cross_fused(out.f_t);
    out.torque_i = nxf.mul_add(-g.l_i, b_t);
    out.torque_j = nxf.mul_add(-g.l_j, -b_t);
    out
}

/// x if x > 0, else +0 (what vector max instructions do, so the lane kernel matches).
#[inline(always)]
pub(crate) fn positive_part(x: f64) -> f64 {
    if x > 0.0 {
        x
    } else {
        0.0
    }
}

/// Elastic energy stored in a contact: the un-/reloading line (f_hys^2 / 2k*, relative to the
/// plastic overlap) plus the three springs.
pub fn elastic_energy(p: &ContactParams, h: &ContactHistory, nf: &NormalOut) -> f64 {
    let mut e = 0.5 * nf.f_hys * nf.f_hys / nf.k;
    e += 0.5 * p.k_s * h.xi_t.norm2();
    e += 0.5 * p.k_r * h.xi_r.norm2();
    e += 0.5 * p.k_o * h.xi_o * h.xi_o;
    e
}

#[cfg(test)]
mod tests;
