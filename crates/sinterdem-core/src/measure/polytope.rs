//! The volume of a box cut by planes (tilted walls): a convex polytope, measured from its
//! faces. Each bounding plane's face is a square on that plane, larger than the box, clipped by
//! every other plane (Sutherland-Hodgman: each cut is interpolated along an edge, never solved
//! from three planes, so nearly parallel planes cost no accuracy), in coordinates about the
//! box's centre c (a box far from the origin loses nothing to cancellation). With the face of
//! n . x >= d of area A_f, the pyramid on it with apex c has height n . c - d (signed: c may lie
//! outside), and the volume is the sum of A_f (n . c - d) / 3. A few planes at most, so this
//! costs nothing next to one time step.
use crate::vec3::Vec3;

/// A half-space n . x >= d (n a unit vector pointing inside).
#[derive(Clone, Copy, Debug)]
pub struct HalfSpace {
    pub normal: Vec3,
    pub offset: f64,
}

/// Volume of the box [lo, hi] within every half-space of `cuts`, m^3 (0 when they leave
/// nothing of it).
pub fn cut_box_volume(lo: Vec3, hi: Vec3, cuts: &[HalfSpace]) -> f64 {
    let centre = (lo + hi) * 0.5;
    let half = (hi - lo) * 0.5;
    let diag = 2.0 * half.norm();
    // the planes about the centre: n . y >= d - n . c for y = x - c
    let mut planes: Vec<(Vec3, f64)> = Vec::with_capacity(6 + cuts.len());
    for k in 0..3 {
        let mut e = Vec3::ZERO;
        e.set(k, 1.0);
        planes.push((e, -half.get(k)));
        planes.push((-e, -half.get(k)));
    }
    for h in cuts {
        let plane = (h.normal, h.offset - h.normal.dot(centre));
        // a plane given twice (to rounding) bounds one face, not two half-kept ones
        let same = |q: &(Vec3, f64)| {
            (q.0 - plane.0).norm() <= 1e-12 && (q.1 - plane.1).abs() <= 1e-12 * diag
        };
        if !planes.iter().any(same) {
            planes.push(plane);
        }
    }
    let mut volume = 0.0;
    for (f, &(n, d)) in planes.iter().enumerate() {
        let mut poly = square_about(n, n * d, diag);
        for (g, &(m, e)) in planes.iter().enumerate() {
            if g != f {
                poly = clip(&poly, m, e);
                if poly.is_empty() {
                    break;
                }
            }
        }
        volume += area(&poly, n) * -d / 3.0;
    }
    volume.max(0.0)
}

/// A square of half-side `s` about the point q on a plane with unit normal n, its corners
/// counter-clockwise about n (about the point of the plane nearest a box's centre, it covers
/// all of the box that the plane cuts when s is the box's diagonal).
pub(crate) fn square_about(n: Vec3, q: Vec3, s: f64) -> Vec<Vec3> {
    let k = (0..3)
        .min_by(|&a, &b| n.get(a).abs().total_cmp(&n.get(b).abs()))
        .unwrap_or(0);
    let mut e = Vec3::ZERO;
    e.set(k, 1.0);
    let u = n.cross(e);
    let u = u / u.norm();
    let v = n.cross(u);
    [(-1.0, -1.0), (1.0, -1.0), (1.0, 1.0), (-1.0, 1.0)]
        .iter()
        .map(|&(a, b)| q + u * (a * s) + v * (b * s))
        .collect()
}

/// The part of a convex polygon where m . y >= e (a point on the line counts as inside; the
/// cut of a plane normal to an axis gets that coordinate exactly).
pub(crate) fn clip(poly: &[Vec3], m: Vec3, e: f64) -> Vec<Vec3> {
    let axis = (0..3).find(|&k| m.get(k).abs() == 1.0);
    let mut out = Vec::with_capacity(poly.len() + 1);
    for i in 0..poly.len() {
        let (a, b) = (poly[i], poly[(i + 1) % poly.len()]);
        let (da, db) = (m.dot(a) - e, m.dot(b) - e);
        if da >= 0.0 {
            out.push(a);
        }
        if (da >= 0.0) != (db >= 0.0) {
            // (an edge nearly along the plane lies nearly in it: any point of it will do)
            let t = (da / (da - db)).clamp(0.0, 1.0);
            let mut x = a + (b - a) * t;
            if let Some(k) = axis {
                x.set(k, e * m.get(k));
            }
            out.push(x);
        }
    }
    if out.len() < 3 {
        out.clear();
    }
    out
}

/// Area of a planar polygon with normal n (its corners in order, either way round), summed
/// about its first corner (a polygon far from the origin loses nothing to cancellation).
pub(crate) fn area(poly: &[Vec3], n: Vec3) -> f64 {
    let Some(&o) = poly.first() else {
        return 0.0;
    };
    let mut twice = Vec3::ZERO;
    for i in 1..poly.len().saturating_sub(1) {
        twice += (poly[i] - o).cross(poly[i + 1] - o);
    }
    0.5 * twice.dot(n).abs()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cut(n: [f64; 3], d: f64) -> HalfSpace {
        let n = Vec3::from_array(n);
        let l = n.norm();
        HalfSpace {
            normal: n / l,
            offset: d / l,
        }
    }

    #[test]
    fn cuts_of_a_box_have_their_closed_form_volumes() {
        let (lo, hi) = (Vec3::new(0.0, 0.0, 0.0), Vec3::new(2.0, 3.0, 4.0));
        let close = |a: f64, b: f64| (a - b).abs() < 1e-12 * b.abs().max(1.0);
        assert!(close(cut_box_volume(lo, hi, &[]), 24.0));
        // through the diagonal of the x-y face: half the box
        let v = cut_box_volume(lo, hi, &[cut([3.0, 2.0, 0.0], 6.0)]);
        assert!(close(v, 12.0), "{v}");
        // a corner off: x/2 + y/3 + z/4 >= 1 leaves all but the tetrahedron of 2 3 4 / 6
        let v = cut_box_volume(lo, hi, &[cut([6.0, 4.0, 3.0], 12.0)]);
        assert!(close(v, 24.0 - 4.0), "{v}");
        // a plane through a corner and an edge (degenerate vertices): z <= 4 x / 2
        let v = cut_box_volume(lo, hi, &[cut([2.0, 0.0, -1.0], 0.0)]);
        assert!(close(v, 12.0), "{v}");
        // a wedge of two tilted walls (a hopper's section, z >= 4 |x - 1|): a prism of a
        // triangle with base 2 and height 4, times 3 along y
        let v = cut_box_volume(
            lo,
            hi,
            &[cut([-4.0, 0.0, 1.0], -4.0), cut([4.0, 0.0, 1.0], 4.0)],
        );
        assert!(close(v, 0.5 * 2.0 * 4.0 * 3.0), "{v}");
        // a plane outside the box cuts nothing, one beyond it leaves nothing
        assert!(close(
            cut_box_volume(lo, hi, &[cut([1.0, 1.0, 1.0], -1.0)]),
            24.0
        ));
        assert_eq!(cut_box_volume(lo, hi, &[cut([1.0, 1.0, 1.0], 10.0)]), 0.0);
    }

    #[test]
    fn nearly_parallel_planes_and_boxes_far_from_the_origin_keep_their_volume() {
        // an incline through the centre, twice, 1e-12 to 1e-3 rad apart: the volume of either
        let (lo, hi) = (Vec3::new(0.0, 0.0, 0.0), Vec3::new(2.0, 3.0, 4.0));
        let c = (lo + hi) * 0.5;
        for angle in [0.0, 1.5e-12, 5e-12, 1e-9, 1e-6, 1e-5, 1e-4, 1e-3] {
            let a = cut([-0.5, 0.0, 0.75_f64.sqrt()], 0.0);
            let (s, co) = (f64::sin(angle), f64::cos(angle));
            let n = Vec3::new(
                a.normal.x * co - a.normal.z * s,
                0.0,
                a.normal.x * s + a.normal.z * co,
            );
            let planes = [a, cut(n.to_array(), 0.0)].map(|h| HalfSpace {
                normal: h.normal,
                offset: h.normal.dot(c),
            });
            let v = cut_box_volume(lo, hi, &planes);
            // both through the centre: at most the sliver between them off the half box
            // (the wedge between them is 2 angle here: 3.0e-12 at 1.5e-12 rad when written,
            // where the vertex enumeration this replaced gave 13.08)
            assert!(v <= 12.0 && 12.0 - v < 1e-13 + 2.01 * angle, "{angle}: {v}");
        }
        // the same cut of a box at 1e5 m and at the origin
        for shift in [0.0, 1e5, 1e6] {
            let o = Vec3::new(shift, shift, shift);
            let h = cut([1.0, 1.0, 1.0], 0.0);
            let h = HalfSpace {
                normal: h.normal,
                offset: h.normal.dot(o + Vec3::new(1.0, 1.5, 2.0)),
            };
            let v = cut_box_volume(lo + o, hi + o, &[h]);
            // (12 to every digit when written, at 1e5 m too, where it once gave 10.27)
            assert!((v - 12.0).abs() < 1e-12 * (1.0 + shift), "{shift}: {v}");
        }
    }

    /// Random sets of one to three planes through the box against a Monte Carlo count of the
    /// points they keep (200 000 points a set: within five standard errors).
    #[test]
    fn random_cuts_agree_with_a_monte_carlo_count() {
        let (lo, hi) = (Vec3::new(-1.0, 0.5, 2.0), Vec3::new(1.5, 2.0, 2.7));
        let mut state = 0x9e37_79b9_7f4a_7c15_u64;
        let mut uniform = || {
            state = state
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (state >> 11) as f64 / (1u64 << 53) as f64
        };
        let box_v = cut_box_volume(lo, hi, &[]);
        for set in 0..24 {
            let cuts: Vec<HalfSpace> = (0..1 + set % 3)
                .map(|_| {
                    let n = Vec3::new(uniform() - 0.5, uniform() - 0.5, uniform() - 0.5);
                    let at =
                        lo + (hi - lo) * 0.25 + Vec3::new(uniform(), uniform(), uniform()) * 0.5;
                    cut(n.to_array(), n.dot(at))
                })
                .collect();
            let v = cut_box_volume(lo, hi, &cuts);
            let samples = 200_000;
            let kept = (0..samples)
                .filter(|_| {
                    let x = Vec3::new(
                        lo.x + (hi.x - lo.x) * uniform(),
                        lo.y + (hi.y - lo.y) * uniform(),
                        lo.z + (hi.z - lo.z) * uniform(),
                    );
                    cuts.iter().all(|h| h.normal.dot(x) >= h.offset)
                })
                .count();
            let p = kept as f64 / samples as f64;
            let sigma = box_v * (p * (1.0 - p) / samples as f64).sqrt();
            assert!(
                (v - p * box_v).abs() < 5.0 * sigma + 1e-12,
                "set {set}: {v} against {} +- {sigma}",
                p * box_v
            );
        }
    }

    #[test]
    fn a_cut_and_its_opposite_add_up_to_the_box() {
        let (lo, hi) = (Vec3::new(-1.0, 0.5, 2.0), Vec3::new(1.5, 2.0, 2.7));
        let mut s = 0.37_f64;
        for _ in 0..50 {
            let mut r = || {
                s = (s * 997.0 + 0.123).fract();
                s - 0.5
            };
            let n = Vec3::new(r(), r(), r());
            let through = lo + (hi - lo) * 0.5 + Vec3::new(r(), r(), r()) * 0.5;
            let h = cut(n.to_array(), n.dot(through));
            let opposite = HalfSpace {
                normal: -h.normal,
                offset: -h.offset,
            };
            let total = cut_box_volume(lo, hi, &[h]) + cut_box_volume(lo, hi, &[opposite]);
            let box_v = cut_box_volume(lo, hi, &[]);
            assert!((total - box_v).abs() < 1e-12, "{total} {box_v}");
        }
    }
}
