//! The volume of a box cut by planes (tilted walls): a convex polytope, measured from its
//! vertices. Every vertex is where three of the bounding planes meet and no plane excludes it;
//! each face's vertices, in order about its normal, give its area A_f, and the volume is
//! sum over the faces of A_f h_f / 3 (pyramids on the faces with a common apex c, h_f the
//! signed height of c above face f). A few planes at most, so the cubic enumeration costs
//! nothing next to one time step.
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
    let mut planes: Vec<HalfSpace> = Vec::with_capacity(6 + cuts.len());
    for k in 0..3 {
        let mut e = Vec3::ZERO;
        e.set(k, 1.0);
        planes.push(HalfSpace {
            normal: e,
            offset: lo.get(k),
        });
        planes.push(HalfSpace {
            normal: -e,
            offset: -hi.get(k),
        });
    }
    planes.extend_from_slice(cuts);
    let scale = (hi - lo).norm();
    let tol = 1e-12 * scale.max(f64::MIN_POSITIVE);
    let inside = |x: Vec3| planes.iter().all(|h| h.normal.dot(x) >= h.offset - tol);
    // the vertices, each with the planes it lies on
    let mut vertices: Vec<Vec3> = Vec::new();
    let m = planes.len();
    for a in 0..m {
        for b in a + 1..m {
            for c in b + 1..m {
                if let Some(x) = meet(&planes[a], &planes[b], &planes[c]) {
                    if inside(x) && vertices.iter().all(|v| (*v - x).norm() > tol) {
                        vertices.push(x);
                    }
                }
            }
        }
    }
    if vertices.len() < 4 {
        return 0.0;
    }
    let apex = vertices.iter().fold(Vec3::ZERO, |s, &v| s + v) / vertices.len() as f64;
    let mut volume = 0.0;
    for (f, h) in planes.iter().enumerate() {
        let on: Vec<Vec3> = vertices
            .iter()
            .copied()
            .filter(|&x| (h.normal.dot(x) - h.offset).abs() <= tol)
            .collect();
        // a plane that coincides with an earlier one bounds the same face once
        let repeated = planes[..f]
            .iter()
            .any(|g| (g.normal - h.normal).norm() <= 1e-12 && (g.offset - h.offset).abs() <= tol);
        if on.len() < 3 || repeated {
            continue;
        }
        let area = face_area(&on, h.normal);
        let height = h.normal.dot(apex) - h.offset;
        volume += area * height / 3.0;
    }
    volume.max(0.0)
}

/// The point where three planes meet (Cramer's rule), if they meet in one.
fn meet(a: &HalfSpace, b: &HalfSpace, c: &HalfSpace) -> Option<Vec3> {
    let bc = b.normal.cross(c.normal);
    let det = a.normal.dot(bc);
    if det.abs() < 1e-12 {
        return None;
    }
    let x =
        (bc * a.offset + c.normal.cross(a.normal) * b.offset + a.normal.cross(b.normal) * c.offset)
            / det;
    x.is_finite().then_some(x)
}

/// Area of the convex polygon with these corners (in any order) on a plane with normal n.
fn face_area(corners: &[Vec3], n: Vec3) -> f64 {
    let centre = corners.iter().fold(Vec3::ZERO, |s, &v| s + v) / corners.len() as f64;
    let k = (0..3)
        .min_by(|&a, &b| n.get(a).abs().total_cmp(&n.get(b).abs()))
        .unwrap_or(0);
    let mut e = Vec3::ZERO;
    e.set(k, 1.0);
    let u = n.cross(e);
    let u = u / u.norm();
    let v = n.cross(u);
    let mut ring: Vec<(f64, Vec3)> = corners
        .iter()
        .map(|&x| ((x - centre).dot(v).atan2((x - centre).dot(u)), x))
        .collect();
    ring.sort_by(|a, b| a.0.total_cmp(&b.0));
    let mut twice = Vec3::ZERO;
    for i in 0..ring.len() {
        twice += ring[i].1.cross(ring[(i + 1) % ring.len()].1);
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
