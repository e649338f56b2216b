//! The simulation box: periodic in any subset of axes (minimum image), bounded elsewhere.
use crate::vec3::Vec3;

#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Domain {
    pub lo: Vec3,
    pub hi: Vec3,
    pub periodic: [bool; 3],
}

impl Domain {
    pub fn length(&self, axis: usize) -> f64 {
        self.hi.get(axis) - self.lo.get(axis)
    }
    pub fn lengths(&self) -> Vec3 {
        self.hi - self.lo
    }
    /// Maps a position into the primary box along periodic axes.
    #[inline]
    pub fn wrap(&self, p: Vec3) -> Vec3 {
        self.wrap_counting(p).0
    }

    /// `wrap`, and how many box lengths it took off along each axis (the particle's image
    /// flags grow by these: the unwrapped position is the wrapped one plus image x length).
    #[inline]
    pub fn wrap_counting(&self, mut p: Vec3) -> (Vec3, [i32; 3]) {
        let mut crossed = [0i32; 3];
        for k in 0..3 {
            if self.periodic[k] {
                let (lo, l) = (self.lo.get(k), self.length(k));
                let mut x = p.get(k);
                let f = ((x - lo) / l).floor();
                x -= l * f;
                crossed[k] = f as i32;
                if x >= lo + l {
                    x -= l; // floor rounding at the upper edge
                    crossed[k] += 1;
                }
                p.set(k, x);
            }
        }
        (p, crossed)
    }
    /// Image shift s (multiples of the box lengths) such that d + s is the minimum image of d.
    #[inline]
    pub fn image_shift(&self, d: Vec3) -> [i8; 3] {
        let mut s = [0i8; 3];
        for (k, sk) in s.iter_mut().enumerate() {
            if self.periodic[k] {
                *sk = -(d.get(k) / self.length(k)).round() as i8;
            }
        }
        s
    }
    pub fn shift_vector(&self, s: [i8; 3]) -> Vec3 {
        let l = self.lengths();
        Vec3::new(s[0] as f64 * l.x, s[1] as f64 * l.y, s[2] as f64 * l.z)
    }
    /// Minimum-image displacement.
    pub fn min_image(&self, d: Vec3) -> Vec3 {
        d + self.shift_vector(self.image_shift(d))
    }
}
