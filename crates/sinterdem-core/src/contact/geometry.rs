//! Contact geometry of sphere-sphere, sphere-plane and sphere-cylinder pairs (spec "Geometry").
use crate::simd::rsqrt;
use crate::vec3::Vec3;

#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct ContactGeometry {
    /// Unit normal from j to i (wall: the wall normal, towards i).
    pub n: Vec3,
    /// r_ij and 1/|r_ij|, n = r_ij / |r_ij| (wall: n and 1): the law takes a spring's component
    /// along n as (xi . r_ij) / |r_ij|, which is ready when 1/|r_ij| is, before n.
    pub r: Vec3,
    pub inv_d: f64,
    /// Overlap, m (> 0 in contact).
    pub delta: f64,
    /// d* = 2 a_i a_j / (a_i + a_j) (wall: 2 a_i), and its inverse (the normal law needs only
    /// 1/d*, which saves a division per contact).
    pub d_star: f64,
    pub inv_d_star: f64,
    /// Branch lengths a - delta/2 (wall: l_j = 0).
    pub l_i: f64,
    pub l_j: f64,
}

/// Two spheres; `r_ij` = r_i - r_j (minimum image already applied). None if they do not overlap.
#[inline(always)]
pub fn sphere_sphere(r_ij: Vec3, a_i: f64, a_j: f64) -> Option<ContactGeometry> {
    let sum = a_i + a_j;
    let d2 = r_ij.dot_fused(r_ij);
    if d2 >= sum * sum {
        return None;
    }
    // 1/d by a seed and two fourth-order steps (no divider: see simd::rsqrt), and one division for d* and 1/d*
    let inv_d = rsqrt(d2);
    // delta = sum - d, d = d2 / sqrt(d2) (fused multiply-adds: see Vec3::mul_add)
    let delta = (-d2).mul_add(inv_d, sum);
    if delta <= 0.0 {
        // touching to rounding: d2 < sum^2, yet the overlap rounds to <= 0 (the spec's contact
        // exists while delta > 0; the law's tensile branch would store a negative delta_max)
        return None;
    }
    let prod = a_i * a_j;
    let q = 1.0 / (prod * sum);
    Some(ContactGeometry {
        n: r_ij * inv_d,
        r: r_ij,
        inv_d,
        delta,
        d_star: 2.0 * prod * (prod * q),
        inv_d_star: 0.5 * sum * (sum * q),
        l_i: (-0.5f64).mul_add(delta, a_i),
        l_j: (-0.5f64).mul_add(delta, a_j),
    })
}

/// A sphere against a plane through `point` with unit normal `normal` pointing into the domain.
#[inline(always)]
pub fn sphere_wall(r_i: Vec3, a_i: f64, point: Vec3, normal: Vec3) -> Option<ContactGeometry> {
    let dist = (r_i - point).dot(normal);
    let delta = a_i - dist;
    if delta <= 0.0 {
        return None;
    }
    Some(flat_wall(normal, delta, a_i))
}

/// A wall contact with normal `n` and overlap `delta` (a plane, or a cylinder taken as
/// locally flat): d* = 2 a_i, the branch l_i = a_i - delta/2 and none on the wall's side.
#[inline]
fn flat_wall(n: Vec3, delta: f64, a_i: f64) -> ContactGeometry {
    ContactGeometry {
        n,
        r: n,
        inv_d: 1.0,
        delta,
        d_star: 2.0 * a_i,
        inv_d_star: 0.5 / a_i,
        l_i: a_i - 0.5 * delta,
        l_j: 0.0,
    }
}

/// A sphere against a circular cylinder of radius `radius`: `d` runs from the axis to the
/// sphere's centre, perpendicular to it; `inside`: the sphere is inside the cylinder (else
/// outside a post). The wall is taken as locally flat, d* = 2 a_i as for a plane (its
/// curvature enters through the normal alone), so R >> a_i is assumed. None without overlap,
/// and for a centre on the axis (no normal).
pub fn sphere_cylinder(d: Vec3, a_i: f64, radius: f64, inside: bool) -> Option<ContactGeometry> {
    let rho = d.norm();
    let (dist, n) = if inside {
        (radius - rho, d * (-1.0 / rho))
    } else {
        (rho - radius, d * (1.0 / rho))
    };
    let delta = a_i - dist;
    if delta <= 0.0 || rho == 0.0 || rho.is_nan() {
        return None;
    }
    Some(flat_wall(n, delta, a_i))
}

impl ContactGeometry {
    /// Geometry from its parts (probes and tests).
    pub fn new(n: Vec3, delta: f64, d_star: f64, l_i: f64, l_j: f64) -> Self {
        ContactGeometry {
            n,
            r: n,
            inv_d: 1.0,
            delta,
            d_star,
            inv_d_star: 1.0 / d_star,
            l_i,
            l_j,
        }
    }
}
