//! The simulation box: periodic in any subset of axes (minimum image), bounded elsewhere.
//! A sheared periodic box is a tilted (triclinic) cell, as in LAMMPS: its edge vectors are
//! a = (L_x, 0, 0), b = (xy, L_y, 0) and c = (xz, yz, L_z), with `hi - lo` = (L_x, L_y, L_z).
use crate::vec3::Vec3;

#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Domain {
    pub lo: Vec3,
    pub hi: Vec3,
    pub periodic: [bool; 3],
    /// The cell's tilt factors (xy, xz, yz), m: all zero for a rectangular box. A tilt needs
    /// both of its axes periodic (`Simulation::set_shear_rate`).
    pub tilt: [f64; 3],
}

/// The tilt factors' axes: xy tilts the y edge along x, xz and yz the z edge along x and y.
pub const TILT_AXES: [(usize, usize); 3] = [(0, 1), (0, 2), (1, 2)];
/// The tilt factors' names, as in LAMMPS.
pub const TILT_NAMES: [&str; 3] = ["xy", "xz", "yz"];

impl Domain {
    /// A rectangular box.
    pub fn new(lo: Vec3, hi: Vec3, periodic: [bool; 3]) -> Domain {
        Domain {
            lo,
            hi,
            periodic,
            tilt: [0.0; 3],
        }
    }
    /// Whether the cell is tilted (sheared).
    #[inline]
    pub fn tilted(&self) -> bool {
        self.tilt != [0.0; 3]
    }
    /// The distance between the cell's two faces across `axis` (its length along the axis
    /// for a rectangular box): the minimum image and the cell grid need it.
    pub fn width(&self, axis: usize) -> f64 {
        if !self.tilted() {
            return self.length(axis);
        }
        let l = self.lengths();
        let [xy, xz, yz] = self.tilt;
        match axis {
            0 => {
                // V / |b x c|
                let n = Vec3::new(l.y * l.z, -xy * l.z, xy * yz - l.y * xz);
                l.x * l.y * l.z / n.norm()
            }
            1 => l.y * l.z / (l.z * l.z + yz * yz).sqrt(),
            _ => l.z,
        }
    }
    /// The fractional coordinates of a point, s = h^-1 (p - lo) (each in [0, 1) inside).
    #[inline]
    pub fn fractional(&self, p: Vec3) -> Vec3 {
        let l = self.lengths();
        let d = p - self.lo;
        let [xy, xz, yz] = self.tilt;
        let sz = d.z / l.z;
        let sy = (d.y - yz * sz) / l.y;
        let sx = (d.x - xy * sy - xz * sz) / l.x;
        Vec3::new(sx, sy, sz)
    }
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
        if self.tilted() {
            return self.wrap_tilted(p);
        }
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
    /// `wrap_counting` in a tilted cell: by whole edge vectors, c first, then b, then a, so
    /// that the fractional coordinates end in [0, 1); `crossed` counts the edge vectors.
    fn wrap_tilted(&self, p: Vec3) -> (Vec3, [i32; 3]) {
        let mut crossed = [0i32; 3];
        let mut q = p;
        for k in [2, 1, 0] {
            if self.periodic[k] {
                let f = self.fractional(q).get(k).floor();
                if f != 0.0 {
                    q -= self.edge(k) * f;
                    crossed[k] = f as i32;
                }
                if self.fractional(q).get(k) >= 1.0 {
                    q -= self.edge(k); // floor rounding at the upper edge
                    crossed[k] += 1;
                }
            }
        }
        (q, crossed)
    }
    /// The cell's edge vector along axis k (a, b or c).
    #[inline]
    pub fn edge(&self, k: usize) -> Vec3 {
        let l = self.lengths();
        let [xy, xz, yz] = self.tilt;
        match k {
            0 => Vec3::new(l.x, 0.0, 0.0),
            1 => Vec3::new(xy, l.y, 0.0),
            _ => Vec3::new(xz, yz, l.z),
        }
    }
    /// Image shift s (whole edge vectors) such that d + s is the minimum image of d. In a
    /// tilted cell by the edges c, b, a in turn (as LAMMPS does): that finds every image
    /// closer than half the cell's smallest width, which is all the minimum image must find.
    #[inline]
    pub fn image_shift(&self, d: Vec3) -> [i8; 3] {
        let mut s = [0i8; 3];
        if self.tilted() {
            let mut d = d;
            for k in [2, 1, 0] {
                if self.periodic[k] {
                    let n = -(d.get(k) / self.length(k)).round();
                    s[k] = n as i8;
                    d += self.edge(k) * n;
                }
            }
            return s;
        }
        for (k, sk) in s.iter_mut().enumerate() {
            if self.periodic[k] {
                *sk = -(d.get(k) / self.length(k)).round() as i8;
            }
        }
        s
    }
    pub fn shift_vector(&self, s: [i8; 3]) -> Vec3 {
        self.lattice_vector([s[0] as i32, s[1] as i32, s[2] as i32])
    }
    /// n_x a + n_y b + n_z c: the shift of n whole edge vectors (an image's, `image`).
    #[inline]
    pub fn lattice_vector(&self, n: [i32; 3]) -> Vec3 {
        let l = self.lengths();
        let (a, b, c) = (n[0] as f64, n[1] as f64, n[2] as f64);
        let [xy, xz, yz] = self.tilt;
        if !self.tilted() {
            return Vec3::new(a * l.x, b * l.y, c * l.z);
        }
        Vec3::new(a * l.x + b * xy + c * xz, b * l.y + c * yz, c * l.z)
    }
    /// Minimum-image displacement.
    pub fn min_image(&self, d: Vec3) -> Vec3 {
        d + self.shift_vector(self.image_shift(d))
    }
}

/// A 3 x 3 matrix, by rows.
pub type Mat3 = [[f64; 3]; 3];

/// M v.
#[inline]
pub fn mat_vec(m: &Mat3, v: Vec3) -> Vec3 {
    Vec3::new(
        m[0][0] * v.x + m[0][1] * v.y + m[0][2] * v.z,
        m[1][0] * v.x + m[1][1] * v.y + m[1][2] * v.z,
        m[2][0] * v.x + m[2][1] * v.y + m[2][2] * v.z,
    )
}

fn mat_mul(a: &Mat3, b: &Mat3) -> Mat3 {
    let mut c = [[0.0; 3]; 3];
    for i in 0..3 {
        for j in 0..3 {
            c[i][j] = (0..3).map(|k| a[i][k] * b[k][j]).sum();
        }
    }
    c
}

/// The map exp(G dt) of one step of the affine flow whose velocity gradient G has the strain
/// rates e on its diagonal and the shear rates (g_xy, g_xz, g_yz) = (dv_x/dy, dv_x/dz, dv_y/dz)
/// above it. G is upper triangular, so its exponential is too: the diagonal exactly
/// exp(e_k dt), the rest by the series, whose terms past the eighth are below rounding at the
/// at most 1e-3 of strain per step allowed (`MAX_STRAIN_PER_STEP`).
pub fn flow_map(e: Vec3, shear: [f64; 3], dt: f64) -> Mat3 {
    let [gxy, gxz, gyz] = shear;
    let t = [
        [e.x * dt, gxy * dt, gxz * dt],
        [0.0, e.y * dt, gyz * dt],
        [0.0, 0.0, e.z * dt],
    ];
    let mut m = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];
    let mut term = m;
    for n in 1..=12 {
        term = mat_mul(&term, &t);
        for row in term.iter_mut() {
            for x in row.iter_mut() {
                *x /= n as f64;
            }
        }
        for i in 0..3 {
            for j in 0..3 {
                m[i][j] += term[i][j];
            }
        }
    }
    for k in 0..3 {
        m[k][k] = (t[k][k]).exp();
    }
    m
}

impl Domain {
    /// The cell matrix h, whose columns are the edges a, b, c (upper triangular).
    pub fn cell(&self) -> Mat3 {
        let l = self.lengths();
        let [xy, xz, yz] = self.tilt;
        [[l.x, xy, xz], [0.0, l.y, yz], [0.0, 0.0, l.z]]
    }

    /// The cell after the flow map `m` (h' = M h, about the lower corner).
    pub fn mapped(&self, m: &Mat3) -> Domain {
        let h = mat_mul(m, &self.cell());
        let mut d = *self;
        d.hi = self.lo + Vec3::new(h[0][0], h[1][1], h[2][2]);
        d.tilt = [h[0][1], h[0][2], h[1][2]];
        d
    }

    /// The cell with each tilt factor brought back within half its edge's length by whole
    /// edge vectors (a flip, as LAMMPS's `fix deform` flips: the same lattice of images, a
    /// less skewed cell). Returns the flips' multiples (xy, xz, yz), all zero where nothing
    /// flips: an image n_x a + n_y b + n_z c keeps its place with `flip_images`.
    pub fn flipped(&self) -> (Domain, [i32; 3]) {
        let mut d = *self;
        let [mut xy, mut xz, mut yz] = self.tilt;
        let mut flips = [0i32; 3];
        let (lx, ly) = (self.length(0), self.length(1));
        // c - m b first (it changes xz), then c - m a, then b - m a
        if yz.abs() > 0.5 * ly {
            let q = (yz / ly).round();
            yz -= q * ly;
            xz -= q * xy;
            flips[2] = q as i32;
        }
        if xz.abs() > 0.5 * lx {
            let q = (xz / lx).round();
            xz -= q * lx;
            flips[1] = q as i32;
        }
        if xy.abs() > 0.5 * lx {
            let q = (xy / lx).round();
            xy -= q * lx;
            flips[0] = q as i32;
        }
        d.tilt = [xy, xz, yz];
        (d, flips)
    }

    /// ||h h_ref^-1 - I|| (Frobenius, which bounds how much the deformation since the cell
    /// `h_ref` has stretched or shortened any vector, relative to its length).
    pub fn strain_since(&self, h_ref: &Mat3) -> f64 {
        let [[a, b, c], [_, d, e], [_, _, f]] = *h_ref;
        let inv = [
            [1.0 / a, -b / (a * d), (b * e - c * d) / (a * d * f)],
            [0.0, 1.0 / d, -e / (d * f)],
            [0.0, 0.0, 1.0 / f],
        ];
        let m = mat_mul(&self.cell(), &inv);
        let mut s = 0.0;
        for (i, row) in m.iter().enumerate() {
            for (j, x) in row.iter().enumerate() {
                let dij = x - if i == j { 1.0 } else { 0.0 };
                s += dij * dij;
            }
        }
        s.sqrt()
    }
}

/// An image's edge counts after the flips of `Domain::flipped`, so that it stays the same
/// lattice vector.
pub fn flip_images(n: &mut [i32; 3], flips: [i32; 3]) {
    let [m_xy, m_xz, m_yz] = flips;
    n[1] = n[1].wrapping_add(m_yz.wrapping_mul(n[2]));
    n[0] = n[0].wrapping_add(m_xz.wrapping_mul(n[2]));
    n[0] = n[0].wrapping_add(m_xy.wrapping_mul(n[1]));
}
