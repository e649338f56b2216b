//! A linked-cell grid (counting sort of particles by cell).
use crate::boundary::Domain;
use crate::vec3::Vec3;

#[derive(Clone, Debug, Default)]
pub struct CellGrid {
    pub dims: [usize; 3],
    pub size: Vec3,
    pub lo: Vec3,
    /// cell_start[c]..cell_start[c+1] indexes `order`.
    pub cell_start: Vec<u32>,
    /// Particle indices sorted by cell.
    pub order: Vec<u32>,
    pub cell_of: Vec<u32>,
    /// A tilted (sheared) cell's domain: the cells are then bins of the fractional
    /// coordinates, as wide as the cell's widths across its faces allow.
    pub tilted: Option<Domain>,
}

impl CellGrid {
    /// Sorts positions into cells of edge >= `min_size`. Positions must lie inside the domain
    /// (wrapped along periodic axes); a bounded axis clamps points on its faces into the edge cell.
    pub fn build(&mut self, domain: &Domain, pos: &[Vec3], min_size: f64) {
        // a tilted cell: its widths across the faces, which bound how far apart two points
        // in neighbouring bins can be
        let l = if domain.tilted() {
            Vec3::new(domain.width(0), domain.width(1), domain.width(2))
        } else {
            domain.lengths()
        };
        self.tilted = domain.tilted().then_some(*domain);
        // at most a few cells per particle (a dilute system in a big box, or no particles,
        // must not allocate a huge empty grid)
        let max_cells = (4 * pos.len()).max(64) as f64;
        let mut size = if min_size.is_finite() && min_size > 0.0 {
            min_size
        } else {
            l.x.max(l.y).max(l.z)
        };
        while (0..3)
            .map(|k| (l.get(k) / size).floor().max(1.0))
            .product::<f64>()
            > max_cells
        {
            // (a subnormal size times 1.25 rounds back to itself: then one cell)
            let next = size * 1.25;
            size = if next > size {
                next
            } else {
                l.x.max(l.y).max(l.z)
            };
        }
        for k in 0..3 {
            let mut n = ((l.get(k) / size).floor() as usize).clamp(1, 1 << 20);
            if k == 2 && domain.periodic[2] && n >= 4 {
                // the force loop's slabs are z-layers coloured mod 2 (PairList::set_slabs): an
                // even number of layers gives slabs of one layer each, so the colours carry
                // equal work (cells only grow, so they still cover the search range)
                n -= n % 2;
            }
            self.dims[k] = n;
            self.size.set(k, l.get(k) / n as f64);
        }
        self.lo = domain.lo;
        let ncell = self.dims[0] * self.dims[1] * self.dims[2];
        self.cell_start.clear();
        self.cell_start.resize(ncell + 1, 0);
        self.cell_of.clear();
        for p in pos {
            let c = self.cell_index(*p);
            self.cell_of.push(c as u32);
            self.cell_start[c + 1] += 1;
        }
        for c in 0..ncell {
            self.cell_start[c + 1] += self.cell_start[c];
        }
        self.order.clear();
        self.order.resize(pos.len(), 0);
        let mut fill: Vec<u32> = self.cell_start[..ncell].to_vec();
        for (i, &c) in self.cell_of.iter().enumerate() {
            self.order[fill[c as usize] as usize] = i as u32;
            fill[c as usize] += 1;
        }
    }

    #[inline]
    pub fn coords(&self, p: Vec3) -> [usize; 3] {
        if let Some(d) = &self.tilted {
            let s = d.fractional(p);
            let mut c = [0usize; 3];
            for (k, ck) in c.iter_mut().enumerate() {
                let x = (s.get(k) * self.dims[k] as f64).floor();
                *ck = (x.max(0.0) as usize).min(self.dims[k] - 1);
            }
            return c;
        }
        let mut c = [0usize; 3];
        for (k, ck) in c.iter_mut().enumerate() {
            let x = ((p.get(k) - self.lo.get(k)) / self.size.get(k)).floor();
            *ck = (x.max(0.0) as usize).min(self.dims[k] - 1);
        }
        c
    }

    #[inline]
    pub fn cell_index(&self, p: Vec3) -> usize {
        let c = self.coords(p);
        (c[2] * self.dims[1] + c[1]) * self.dims[0] + c[0]
    }

    /// The distinct neighbouring cells (itself included) of cell coordinates `c`; returns how
    /// many of `out` were filled.
    pub fn stencil(&self, c: [usize; 3], periodic: [bool; 3], out: &mut [usize; 27]) -> usize {
        let mut axis: [[usize; 3]; 3] = [[0; 3]; 3];
        let mut count = [0usize; 3];
        for k in 0..3 {
            let n = self.dims[k] as i64;
            for o in -1i64..=1 {
                let mut x = c[k] as i64 + o;
                if x < 0 || x >= n {
                    if !periodic[k] {
                        continue;
                    }
                    x = x.rem_euclid(n);
                }
                let x = x as usize;
                if !axis[k][..count[k]].contains(&x) {
                    axis[k][count[k]] = x;
                    count[k] += 1;
                }
            }
        }
        let mut m = 0;
        for &z in &axis[2][..count[2]] {
            for &y in &axis[1][..count[1]] {
                for &x in &axis[0][..count[0]] {
                    out[m] = (z * self.dims[1] + y) * self.dims[0] + x;
                    m += 1;
                }
            }
        }
        m
    }
}
