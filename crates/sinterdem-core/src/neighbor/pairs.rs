//! The Verlet pair list with contact history and force buffers stored next to its entries.
use super::cells::CellGrid;
use crate::boundary::Domain;
use crate::contact::ContactHistory;
use crate::par::{self, SyncPtr};
use crate::vec3::Vec3;

/// One list entry: the partner j, the periodic image it is seen in, the species-pair row.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct PairEntry {
    pub j: u32,
    /// (s_x+1) + 3 (s_y+1) + 9 (s_z+1) for the image shift s of j.
    pub image: u8,
    pub param: u16,
}

#[derive(Clone, Debug, Default)]
pub struct PairList {
    pub row_start: Vec<u32>,
    pub entry: Vec<PairEntry>,
    pub hist: Vec<ContactHistory>,
    /// Force on i from j and torque on j, from the last force computation.
    pub force: Vec<Vec3>,
    pub torque_j: Vec<Vec3>,
    /// The transposed index: in_pair[in_start[j]..in_start[j+1]] are the pairs whose partner is
    /// j, in increasing pair order (a fixed summation order for any thread count).
    pub in_start: Vec<u32>,
    pub in_pair: Vec<u32>,
    // previous list, kept to carry the history over a rebuild
    old_row_start: Vec<u32>,
    old_entry: Vec<PairEntry>,
    old_hist: Vec<ContactHistory>,
    old_force: Vec<Vec3>,
    old_torque_j: Vec<Vec3>,
    count: Vec<u32>,
}

/// Image code of a shift.
#[inline]
pub fn image_code(s: [i8; 3]) -> u8 {
    ((s[0] + 1) + 3 * (s[1] + 1) + 9 * (s[2] + 1)) as u8
}

/// The 27 shift vectors of a domain, by image code.
pub fn shift_table(domain: &Domain) -> [Vec3; 27] {
    let mut t = [Vec3::ZERO; 27];
    for (c, v) in t.iter_mut().enumerate() {
        let s = [
            (c % 3) as i8 - 1,
            ((c / 3) % 3) as i8 - 1,
            (c / 9) as i8 - 1,
        ];
        *v = domain.shift_vector(s);
    }
    t
}

pub struct RebuildInput<'a> {
    pub grid: &'a CellGrid,
    pub domain: &'a Domain,
    pub pos: &'a [Vec3],
    pub radius: &'a [f64],
    pub id: &'a [u64],
    pub species: &'a [u32],
    pub n_species: usize,
    pub skin: f64,
    /// new index -> index in the previous list (None: unchanged order)
    pub perm: Option<&'a [u32]>,
    pub parallel: bool,
}

impl PairList {
    pub fn len(&self) -> usize {
        self.entry.len()
    }
    pub fn is_empty(&self) -> bool {
        self.entry.is_empty()
    }
    pub fn row(&self, i: usize) -> std::ops::Range<usize> {
        self.row_start[i] as usize..self.row_start[i + 1] as usize
    }

    /// Finds the pairs within a_i + a_j + skin and carries over the history of those already
    /// listed.
    pub fn rebuild(&mut self, inp: &RebuildInput) {
        let n = inp.pos.len();
        std::mem::swap(&mut self.row_start, &mut self.old_row_start);
        std::mem::swap(&mut self.entry, &mut self.old_entry);
        std::mem::swap(&mut self.hist, &mut self.old_hist);
        std::mem::swap(&mut self.force, &mut self.old_force);
        std::mem::swap(&mut self.torque_j, &mut self.old_torque_j);
        let had_old = self.old_row_start.len() == n + 1;

        // pass 1: count each row
        self.count.clear();
        self.count.resize(n, 0);
        let cnt = SyncPtr(self.count.as_mut_ptr());
        par::for_each_index(n, inp.parallel, 64, |i| {
            let c = visit_row(inp, i, |_, _| {});
            // SAFETY: each i writes only its own slot
            unsafe { *cnt.get().add(i) = c };
        });
        self.row_start.clear();
        self.row_start.push(0);
        let mut acc = 0u32;
        for &c in &self.count {
            acc += c;
            self.row_start.push(acc);
        }
        let total = acc as usize;
        self.entry.clear();
        self.entry.resize(total, PairEntry::default());
        self.hist.clear();
        self.hist.resize(total, ContactHistory::default());
        // the last forces travel with their pairs, so computes stay valid across a rebuild
        self.force.clear();
        self.force.resize(total, Vec3::ZERO);
        self.torque_j.clear();
        self.torque_j.resize(total, Vec3::ZERO);

        // pass 2: fill, sort each row by partner, carry history
        let ent = SyncPtr(self.entry.as_mut_ptr());
        let his = SyncPtr(self.hist.as_mut_ptr());
        let frc = SyncPtr(self.force.as_mut_ptr());
        let trq = SyncPtr(self.torque_j.as_mut_ptr());
        let (old_f, old_t) = (&self.old_force, &self.old_torque_j);
        let row_start = &self.row_start;
        let (old_rs, old_e, old_h) = (&self.old_row_start, &self.old_entry, &self.old_hist);
        par::for_each_index(n, inp.parallel, 64, |i| {
            let (a, b) = (row_start[i] as usize, row_start[i + 1] as usize);
            // SAFETY: rows are disjoint ranges of the entry and history arrays
            let row = unsafe { std::slice::from_raw_parts_mut(ent.get().add(a), b - a) };
            let hrow = unsafe { std::slice::from_raw_parts_mut(his.get().add(a), b - a) };
            let frow = unsafe { std::slice::from_raw_parts_mut(frc.get().add(a), b - a) };
            let trow = unsafe { std::slice::from_raw_parts_mut(trq.get().add(a), b - a) };
            let mut m = 0;
            visit_row(inp, i, |j, image| {
                let param =
                    (inp.species[i] as usize * inp.n_species + inp.species[j] as usize) as u16;
                row[m] = PairEntry {
                    j: j as u32,
                    image,
                    param,
                };
                m += 1;
            });
            row.sort_unstable_by_key(|e| e.j);
            if had_old {
                let map = |x: usize| inp.perm.map_or(x as u32, |p| p[x]);
                let oi = map(i) as usize;
                let orow = &old_e[old_rs[oi] as usize..old_rs[oi + 1] as usize];
                let ohist = &old_h[old_rs[oi] as usize..old_rs[oi + 1] as usize];
                let o0 = old_rs[oi] as usize;
                for (m, e) in row.iter().enumerate() {
                    let oj = map(e.j as usize);
                    if let Ok(k) = orow.binary_search_by_key(&oj, |o| o.j) {
                        hrow[m] = ohist[k];
                        if old_f.len() == old_e.len() {
                            frow[m] = old_f[o0 + k];
                            trow[m] = old_t[o0 + k];
                        }
                    }
                }
            }
        });

        self.build_transpose(n);
    }

    fn build_transpose(&mut self, n: usize) {
        self.in_start.clear();
        self.in_start.resize(n + 1, 0);
        for e in &self.entry {
            self.in_start[e.j as usize + 1] += 1;
        }
        for j in 0..n {
            self.in_start[j + 1] += self.in_start[j];
        }
        self.in_pair.clear();
        self.in_pair.resize(self.entry.len(), 0);
        self.count.clear();
        self.count.extend_from_slice(&self.in_start[..n]);
        for (k, e) in self.entry.iter().enumerate() {
            let slot = &mut self.count[e.j as usize];
            self.in_pair[*slot as usize] = k as u32;
            *slot += 1;
        }
    }

    /// Restores a list from its parts (restart files) and rebuilds the derived index.
    pub fn from_parts(
        row_start: Vec<u32>,
        entry: Vec<PairEntry>,
        hist: Vec<ContactHistory>,
    ) -> Self {
        let n = row_start.len() - 1;
        let total = entry.len();
        let mut l = PairList {
            row_start,
            entry,
            hist,
            force: vec![Vec3::ZERO; total],
            torque_j: vec![Vec3::ZERO; total],
            ..Default::default()
        };
        l.build_transpose(n);
        l
    }
}

/// Calls `f(j, image)` for each partner of i within range; returns their count.
#[inline]
fn visit_row(inp: &RebuildInput, i: usize, mut f: impl FnMut(usize, u8)) -> u32 {
    let g = inp.grid;
    let mut cells = [0usize; 27];
    let nc = g.stencil(g.coords(inp.pos[i]), inp.domain.periodic, &mut cells);
    let (pi, ai, idi) = (inp.pos[i], inp.radius[i], inp.id[i]);
    let mut count = 0;
    for &c in &cells[..nc] {
        for &j in &g.order[g.cell_start[c] as usize..g.cell_start[c + 1] as usize] {
            let j = j as usize;
            if inp.id[j] <= idi {
                continue;
            }
            let d = pi - inp.pos[j];
            let s = inp.domain.image_shift(d);
            let dm = d + inp.domain.shift_vector(s);
            let range = ai + inp.radius[j] + inp.skin;
            if dm.norm2() < range * range {
                f(j, image_code(s));
                count += 1;
            }
        }
    }
    count
}

/// One wall's list of nearby particles with their contact history.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct WallList {
    pub particle: Vec<u32>,
    pub hist: Vec<ContactHistory>,
    /// Force on the particle from the last step.
    pub force: Vec<Vec3>,
    /// Branch vector from the particle centre to the contact point (stress), m.
    pub branch: Vec<Vec3>,
}

impl WallList {
    /// Lists the particles within a_i + skin of the plane; carries history by index map.
    pub fn rebuild(
        &mut self,
        pos: &[Vec3],
        radius: &[f64],
        point: Vec3,
        normal: Vec3,
        skin: f64,
        perm: Option<&[u32]>,
    ) {
        let old_p = std::mem::take(&mut self.particle);
        let old_h = std::mem::take(&mut self.hist);
        let old_f = std::mem::take(&mut self.force);
        let old_b = std::mem::take(&mut self.branch);
        self.force.clear();
        self.branch.clear();
        // the old list is sorted by its (old) particle index
        for (i, (&p, &a)) in pos.iter().zip(radius).enumerate() {
            if (p - point).dot(normal) < a + skin {
                self.particle.push(i as u32);
                let oi = perm.map_or(i as u32, |m| m[i]);
                match old_p.binary_search(&oi) {
                    Ok(k) => {
                        self.hist.push(old_h[k]);
                        self.force.push(old_f[k]);
                        self.branch.push(old_b[k]);
                    }
                    Err(_) => {
                        self.hist.push(ContactHistory::default());
                        self.force.push(Vec3::ZERO);
                        self.branch.push(Vec3::ZERO);
                    }
                }
            }
        }
    }
}
