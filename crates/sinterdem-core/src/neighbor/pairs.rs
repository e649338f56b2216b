//! The Verlet pair list with contact history and force buffers stored next to its entries.
use super::cells::CellGrid;
use super::history::{HistoryPtr, HistoryStore};
use crate::boundary::Domain;
use crate::contact::ContactHistory;
use crate::par::{self, SyncPtr};
use crate::vec3::Vec3;

/// One list entry: the partner j, the periodic image it is seen in, the species-pair row.
/// `repr(C)`, 8 bytes: j in bytes 0-3, image in byte 4, param in bytes 6-7 (the force loop
/// reads eight entries as one vector, `lanes::index`).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
#[repr(C)]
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
    /// The row (particle i) of each entry, for the force loop's batches that span rows.
    pub pair_i: Vec<u32>,
    pub hist: HistoryStore,
    /// Rows grouped into slabs of whole z-layers of cells: slab s is rows
    /// slab_start[s]..slab_start[s+1]. A pair joins particles of the same or adjacent slabs and
    /// is held by the row of the one behind in z (`SlabMap::holds`), so slab s touches only
    /// slabs s and s + 1, and slabs two apart never the same particle: the force loop runs the
    /// slabs of one colour (s mod 2) in parallel and the colours one after another.
    pub slab_start: Vec<u32>,
    /// The pair count of each slab, by which the force loop shares a colour out among threads.
    pub slab_pairs: Vec<u32>,
    /// The slab of each z-layer of the grid, set with `slab_start` (a rebuild orients by it).
    slabs: SlabMap,
    // previous list, kept to carry the history over a rebuild or a prune
    old_row_start: Vec<u32>,
    old_entry: Vec<PairEntry>,
    old_hist: HistoryStore,
    count: Vec<u32>,
    keep: Vec<bool>,
}

/// The Verlet list's entries (pairs within a_i + a_j + skin when it was built), rows as in
/// `PairList`, without history: what a prune selects the force loop's list from.
#[derive(Clone, Debug, Default)]
pub struct Candidates {
    pub row_start: Vec<u32>,
    pub entry: Vec<PairEntry>,
}

impl Candidates {
    pub fn len(&self) -> usize {
        self.entry.len()
    }
    pub fn is_empty(&self) -> bool {
        self.entry.is_empty()
    }
    /// The entries of a list (after a rebuild, before its first prune).
    pub fn copy_from(&mut self, list: &PairList) {
        self.row_start.clone_from(&list.row_start);
        self.entry.clone_from(&list.entry);
    }

    /// As `PairList::remove_particles`.
    pub fn remove_particles(&mut self, new_index: &[u32]) {
        (self.row_start, self.entry) =
            compact_rows(&self.row_start, &self.entry, new_index, |_| {});
    }

    /// As `PairList::add_particles`.
    pub fn add_particles(&mut self, n: usize) {
        add_empty_rows(&mut self.row_start, n);
    }
}

/// Rows of the particles that remain (`new_index[i] != u32::MAX`) with their partners that
/// remain, renumbered; `kept(k)` is told each old entry kept, in the new order.
fn compact_rows(
    row_start: &[u32],
    entry: &[PairEntry],
    new_index: &[u32],
    mut kept: impl FnMut(usize),
) -> (Vec<u32>, Vec<PairEntry>) {
    if row_start.is_empty() {
        return (Vec::new(), Vec::new());
    }
    let rows = (row_start.len() - 1).min(new_index.len());
    let mut out_rs = vec![0u32];
    let mut out_e = Vec::new();
    for i in (0..rows).filter(|&i| new_index[i] != u32::MAX) {
        for k in row_start[i] as usize..row_start[i + 1] as usize {
            let e = entry[k];
            if let Some(&j) = new_index.get(e.j as usize).filter(|&&j| j != u32::MAX) {
                kept(k);
                out_e.push(PairEntry { j, ..e });
            }
        }
        out_rs.push(out_e.len() as u32);
    }
    // particles added since the list was built have no row yet: empty ones
    let n_new = new_index.iter().filter(|&&k| k != u32::MAX).count();
    add_empty_rows(&mut out_rs, n_new);
    (out_rs, out_e)
}

/// Extends a list's rows to `n` particles with empty ones (a list not built yet stays empty).
fn add_empty_rows(row_start: &mut Vec<u32>, n: usize) {
    if let Some(&last) = row_start.last() {
        if row_start.len() < n + 1 {
            row_start.resize(n + 1, last);
        }
    }
}

/// What a prune measures gaps with: the particles now and the reach a pair's gap must be
/// below to stay listed.
pub struct PruneInput<'a> {
    pub pos: &'a [Vec3],
    pub radius: &'a [f64],
    pub shifts: &'a [Vec3; 27],
    pub reach: f64,
    pub parallel: bool,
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
    pub species: &'a [u32],
    pub n_species: usize,
    pub skin: f64,
    /// The gap below which a candidate is listed (`PairList::prune`; infinite: every one).
    pub reach: f64,
    /// new index -> index in the previous list; an index at or past the previous list's rows
    /// is a particle added since, with no history
    pub perm: &'a [u32],
    pub parallel: bool,
}

impl PairList {
    pub fn len(&self) -> usize {
        self.entry.len()
    }
    pub fn is_empty(&self) -> bool {
        self.entry.is_empty()
    }
    /// Slab boundaries from the cell grid the particles are sorted by (z-major cells), set
    /// before a rebuild, which orients the pairs by them.
    pub fn set_slabs(&mut self, grid: &CellGrid, periodic_z: bool) {
        let [nx, ny, nz] = grid.dims;
        // a periodic axis wraps: the slab count must be even for the colours to alternate
        // across the boundary, and at least 4 for slab ns - 1 (touching ns - 1 and 0) to share
        // no particle with slab 1; with fewer layers everything is one slab
        let ns = if periodic_z {
            if nz >= 4 {
                2 * (nz / 2)
            } else {
                1
            }
        } else {
            nz.max(1)
        };
        self.slab_start.clear();
        self.slabs.layer_slab.clear();
        for s in 0..=ns {
            let layer = s * nz / ns;
            self.slab_start.push(grid.cell_start[layer * nx * ny]);
            if s < ns {
                let next = (s + 1) * nz / ns;
                self.slabs
                    .layer_slab
                    .extend(std::iter::repeat_n(s as u32, next - layer));
            }
        }
        self.slabs.cells_per_layer = nx * ny;
        self.slabs.wraps = periodic_z && ns > 1;
    }

    /// One slab of every row, for a list in the particles' storage order, not sorted by cell
    /// (a compute's, `Simulation::list_for_compute`): each pair held by the lower index.
    pub fn set_one_slab(&mut self, grid: &CellGrid, n: usize) {
        let [nx, ny, nz] = grid.dims;
        self.slab_start.clear();
        self.slab_start.extend([0, n as u32]);
        self.slabs.layer_slab.clear();
        self.slabs.layer_slab.resize(nz.max(1), 0);
        self.slabs.cells_per_layer = nx * ny;
        self.slabs.wraps = false;
    }

    /// The slabs of colour c (0, 1): c, c + 2, c + 4, ... when there are at least two slabs;
    /// with one, colour 0 holds it and colour 1 none.
    pub fn colour(&self, c: usize) -> std::iter::StepBy<std::ops::Range<usize>> {
        let ns = self.slab_start.len().saturating_sub(1);
        let (colours, from) = if ns >= 2 {
            (2, c)
        } else {
            (1, if c == 0 { 0 } else { ns })
        };
        (from..ns).step_by(colours)
    }

    /// The slabs in an order that sums every particle's pairs in colour order, as `colour`
    /// 0 and 1 one after another do, but along z: 0, then 2k (colour 0) and 2k - 1 (colour 1)
    /// for k = 1, 2, ... A colour-1 slab s touches slabs s and s + 1, which slabs s - 1 and
    /// s + 1 (colour 0) touch as well, and both are done by then; the wrap of a periodic axis
    /// (an even number of slabs) ends with colour 1, after slab 0. Two colour passes read every
    /// particle twice a step; this sweep keeps about three layers in use.
    pub fn wavefront(&self) -> impl Iterator<Item = usize> {
        let ns = self.slab_start.len().saturating_sub(1);
        (0..ns.min(1)).chain(
            (1..ns / 2 + 1)
                .flat_map(move |k| [2 * k, 2 * k - 1].into_iter().filter(move |&s| s < ns)),
        )
    }

    /// `slab_pairs` from the slabs and rows.
    pub fn count_slab_pairs(&mut self) {
        let ns = self.slab_start.len().saturating_sub(1);
        self.slab_pairs.clear();
        for s in 0..ns {
            let (r0, r1) = (self.slab_start[s] as usize, self.slab_start[s + 1] as usize);
            let pairs = self
                .row_start
                .get(r1)
                .map_or(0, |&e| e - self.row_start[r0]);
            self.slab_pairs.push(pairs);
        }
    }

    /// Whether every entry lies in its row's slab (with j > i) or the next one (across the wrap
    /// of a periodic z axis with more than one slab), as a rebuild orients them.
    pub fn oriented_forward(&self, periodic_z: bool) -> bool {
        let ns = self.slab_start.len().saturating_sub(1);
        let slab_of = |p: u32| self.slab_start[1..].partition_point(|&e| e <= p);
        let mut s = 0;
        for i in 0..self.row_start.len().saturating_sub(1) {
            while s + 1 < ns && self.slab_start[s + 1] as usize <= i {
                s += 1;
            }
            for e in &self.entry[self.row(i)] {
                let sj = slab_of(e.j);
                let next = is_next(s as u32, sj as u32, ns as u32, periodic_z && ns > 1);
                if !(next || (sj == s && e.j as usize > i)) {
                    return false;
                }
            }
        }
        true
    }

    pub fn row(&self, i: usize) -> std::ops::Range<usize> {
        self.row_start[i] as usize..self.row_start[i + 1] as usize
    }

    /// Finds the pairs within a_i + a_j + skin (the candidates) and lists those within
    /// a_i + a_j + `reach` (a prune at once, `prune`), carrying over the history of those
    /// already listed.
    pub fn rebuild(&mut self, inp: &RebuildInput, cand: &mut Candidates) {
        let n = inp.pos.len();
        std::mem::swap(&mut self.row_start, &mut self.old_row_start);
        std::mem::swap(&mut self.entry, &mut self.old_entry);
        std::mem::swap(&mut self.hist, &mut self.old_hist);
        // the old list's rows are numbered as the particles were stored before `perm`; particles
        // added since (stored at n_old and beyond) have no old row
        let n_old = self.old_row_start.len().saturating_sub(1);
        let shifts = shift_table(inp.domain);
        let slabs = &self.slabs;
        debug_assert!(
            n == 0 || slabs.cells_per_layer > 0,
            "set_slabs before a rebuild"
        );

        // pass 1: count each row's candidates and listed pairs
        self.count.clear();
        self.count.resize(2 * n, 0);
        let cnt = SyncPtr(self.count.as_mut_ptr());
        par::for_each_index(n, inp.parallel, 64, |i| {
            let (pi, ai) = (inp.pos[i], inp.radius[i]);
            let mut listed = 0;
            let c = visit_row(inp, slabs, i, |j, image| {
                let r = pi - inp.pos[j] + shifts[image as usize];
                listed += within(r, ai + inp.radius[j] + inp.reach) as u32;
            });
            // SAFETY: each i writes only its own slots
            unsafe {
                *cnt.get().add(2 * i) = c;
                *cnt.get().add(2 * i + 1) = listed;
            }
        });
        cand.row_start.clear();
        cand.row_start.push(0);
        self.row_start.clear();
        self.row_start.push(0);
        let (mut acc, mut acc_listed) = (0u32, 0u32);
        for c in self.count.chunks_exact(2) {
            acc += c[0];
            acc_listed += c[1];
            cand.row_start.push(acc);
            self.row_start.push(acc_listed);
        }
        cand.entry.clear();
        cand.entry.resize(acc as usize, PairEntry::default());
        let total = acc_listed as usize;
        self.entry.clear();
        self.entry.resize(total, PairEntry::default());
        self.hist.reset(total);
        self.pair_i.clear();
        for i in 0..n {
            let c = self.count[2 * i + 1] as usize;
            self.pair_i.extend(std::iter::repeat_n(i as u32, c));
        }

        // pass 2: fill the candidates, sort each row by partner, list the near ones and carry
        // their history
        let cent = SyncPtr(cand.entry.as_mut_ptr());
        let ent = SyncPtr(self.entry.as_mut_ptr());
        let his = HistoryPtr::new(&mut self.hist);
        let (row_start, cand_rs) = (&self.row_start, &cand.row_start);
        let (old_rs, old_e, old_h) = (&self.old_row_start, &self.old_entry, &self.old_hist);
        par::for_each_index(n, inp.parallel, 64, |i| {
            let (a, b) = (cand_rs[i] as usize, cand_rs[i + 1] as usize);
            // SAFETY: rows are disjoint ranges of the entry and history arrays
            let row = unsafe { std::slice::from_raw_parts_mut(cent.get().add(a), b - a) };
            let mut m = 0;
            visit_row(inp, slabs, i, |j, image| {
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
            let (pi, ai) = (inp.pos[i], inp.radius[i]);
            let map = |x: usize| inp.perm[x];
            let oi = map(i) as usize;
            let (orow, o0) = if oi < n_old {
                let o0 = old_rs[oi] as usize;
                (&old_e[o0..old_rs[oi + 1] as usize], o0)
            } else {
                (&old_e[..0], 0)
            };
            let mut k = row_start[i] as usize;
            for e in row.iter() {
                let r = pi - inp.pos[e.j as usize] + shifts[e.image as usize];
                if !within(r, ai + inp.radius[e.j as usize] + inp.reach) {
                    continue;
                }
                // SAFETY: entries row_start[i].. belong to this row alone
                unsafe {
                    *ent.get().add(k) = *e;
                    let oj = map(e.j as usize);
                    if let Ok(q) = orow.binary_search_by_key(&oj, |o| o.j) {
                        his.set(k, &old_h.get(o0 + q));
                    } else if (oj as usize) < n_old {
                        // held by the other particle's row before (the pair crossed a slab
                        // boundary, or the order changed): seen from i the tangential spring
                        // points the other way; the rolling and torsion springs do not change
                        // (n x (w_i - w_j) and (w_i - w_j) . n keep their sign)
                        let (p0, p1) = (
                            old_rs[oj as usize] as usize,
                            old_rs[oj as usize + 1] as usize,
                        );
                        let back = &old_e[p0..p1];
                        if let Ok(q) = back.binary_search_by_key(&(oi as u32), |o| o.j) {
                            let mut h = old_h.get(p0 + q);
                            if h.is_active() {
                                h.xi_t = -h.xi_t;
                                his.set(k, &h);
                            }
                        }
                    }
                }
                k += 1;
            }
        });
        self.count_slab_pairs();
    }

    /// Drops the rows and entries of removed particles and renumbers the rest by `new_index`
    /// (old index -> new, `u32::MAX` for a removed particle; increasing, so rows and partners
    /// stay sorted), keeping every other pair's history for the next rebuild to carry over.
    pub fn remove_particles(&mut self, new_index: &[u32]) {
        let mut kept = Vec::new();
        let (row_start, entry) =
            compact_rows(&self.row_start, &self.entry, new_index, |k| kept.push(k));
        let mut hist = HistoryStore::default();
        hist.reset(kept.len());
        for (m, &k) in kept.iter().enumerate() {
            hist.set(m, &self.hist.get(k));
        }
        // a slab keeps the rows it had that remain (a restart written before the next rebuild
        // holds a list of the right shape)
        let rows = self.row_start.len().saturating_sub(1).min(new_index.len());
        let mut kept_before = Vec::with_capacity(new_index.len() + 1);
        kept_before.push(0u32);
        for &k in new_index {
            kept_before.push(kept_before.last().unwrap() + (k != u32::MAX) as u32);
        }
        for b in &mut self.slab_start {
            *b = kept_before[(*b as usize).min(rows)];
        }
        if let Some(b) = self.slab_start.last_mut() {
            *b = *kept_before.last().unwrap(); // the last slab ends at the last particle
        }
        self.row_start = row_start;
        self.entry = entry;
        self.hist = hist;
        self.pair_i.clear();
    }

    /// Rows for particles appended to the storage (`Simulation::add_particles`): empty, in the
    /// last slab, so the list keeps its shape until the next rebuild lists their pairs.
    pub fn add_particles(&mut self, n: usize) {
        add_empty_rows(&mut self.row_start, n);
        if !self.row_start.is_empty() {
            if let Some(b) = self.slab_start.last_mut() {
                *b = n as u32;
            }
        }
    }

    /// Keeps the candidates whose gap |r_ij| - a_i - a_j is below `reach` now, carrying their
    /// history over from this list (whose rows must be sub-rows of the candidates', as after a
    /// rebuild or an earlier prune). A dropped pair is out of contact, so it has no history the
    /// force loop would not clear, and it cannot touch before some particle has moved reach / 2
    /// (or grown by it): the force loop then skips the listed pairs that cannot carry force.
    pub fn prune(&mut self, cand: &Candidates, inp: &PruneInput) {
        let n = cand.row_start.len().saturating_sub(1);
        std::mem::swap(&mut self.row_start, &mut self.old_row_start);
        std::mem::swap(&mut self.entry, &mut self.old_entry);
        std::mem::swap(&mut self.hist, &mut self.old_hist);
        // pass 1: which candidates stay, and each row's count
        self.keep.clear();
        self.keep.resize(cand.entry.len(), false);
        self.count.clear();
        self.count.resize(n, 0);
        let (keep, cnt) = (
            SyncPtr(self.keep.as_mut_ptr()),
            SyncPtr(self.count.as_mut_ptr()),
        );
        par::for_each_index(n, inp.parallel, 256, |i| {
            let (pi, ai) = (inp.pos[i], inp.radius[i]);
            let mut c = 0;
            for k in cand.row_start[i] as usize..cand.row_start[i + 1] as usize {
                let e = cand.entry[k];
                let j = e.j as usize;
                let r = pi - inp.pos[j] + inp.shifts[e.image as usize];
                let kept = within(r, ai + inp.radius[j] + inp.reach);
                // SAFETY: row i's entries and count belong to this call alone
                unsafe { *keep.get().add(k) = kept };
                c += kept as u32;
            }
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
        self.pair_i.clear();
        self.pair_i.resize(total, 0);
        self.hist.reset(total);
        // pass 2: copy the kept entries, merging in the history of the old rows (both sorted by j)
        let (ent, pi) = (
            SyncPtr(self.entry.as_mut_ptr()),
            SyncPtr(self.pair_i.as_mut_ptr()),
        );
        let his = HistoryPtr::new(&mut self.hist);
        let (row_start, keep) = (&self.row_start, &self.keep);
        let (old_rs, old_e, old_h) = (&self.old_row_start, &self.old_entry, &self.old_hist);
        let had_old = old_rs.len() == n + 1;
        par::for_each_index(n, inp.parallel, 256, |i| {
            let mut m = row_start[i] as usize;
            let (mut o, o1) = if had_old {
                (old_rs[i] as usize, old_rs[i + 1] as usize)
            } else {
                (0, 0)
            };
            for k in cand.row_start[i] as usize..cand.row_start[i + 1] as usize {
                if !keep[k] {
                    continue;
                }
                let e = cand.entry[k];
                // SAFETY: entries row_start[i].. belong to row i alone
                unsafe {
                    *ent.get().add(m) = e;
                    *pi.get().add(m) = i as u32;
                    if let Some(q) = seek(old_e, &mut o, o1, e.j) {
                        his.set(m, &old_h.get(q));
                    }
                }
                m += 1;
            }
        });
        self.count_slab_pairs();
    }

    /// This list's history on the candidates' entries (none where a candidate is not listed),
    /// as restart files keep it.
    pub fn history_on(&self, cand: &Candidates) -> Vec<ContactHistory> {
        self.history_of_on(&self.hist, cand)
    }

    /// `history_on` for another history laid out like this list's (`hist`).
    pub fn history_of_on(&self, hist: &HistoryStore, cand: &Candidates) -> Vec<ContactHistory> {
        let mut out = vec![ContactHistory::default(); cand.entry.len()];
        if self.row_start.len() != cand.row_start.len() {
            return out;
        }
        for i in 0..cand.row_start.len().saturating_sub(1) {
            let mut o = self.row_start[i] as usize;
            let o1 = self.row_start[i + 1] as usize;
            for k in cand.row_start[i] as usize..cand.row_start[i + 1] as usize {
                if let Some(q) = seek(&self.entry, &mut o, o1, cand.entry[k].j) {
                    out[k] = hist.get(q);
                }
            }
        }
        out
    }

    /// Restores a list from its parts (restart files) and rebuilds the derived index.
    pub fn from_parts(
        row_start: Vec<u32>,
        entry: Vec<PairEntry>,
        hist: Vec<ContactHistory>,
        slab_start: Vec<u32>,
    ) -> Self {
        let n = row_start.len() - 1;
        let total = entry.len();
        let mut pair_i = Vec::with_capacity(total);
        for i in 0..n {
            let c = (row_start[i + 1] - row_start[i]) as usize;
            pair_i.extend(std::iter::repeat_n(i as u32, c));
        }
        let mut list = PairList {
            row_start,
            entry,
            pair_i,
            hist: HistoryStore::from_slice(&hist),
            slab_start,
            ..Default::default()
        };
        list.count_slab_pairs();
        list
    }
}

/// The entry for partner j in entries o..o1 of a row sorted by partner, walking `o` forward:
/// called with rising j, it merges a row with one of its sub-rows in one pass.
#[inline(always)]
fn seek(entry: &[PairEntry], o: &mut usize, o1: usize, j: u32) -> Option<usize> {
    while *o < o1 && entry[*o].j < j {
        *o += 1;
    }
    (*o < o1 && entry[*o].j == j).then_some(*o)
}

/// Whether a pair at r_ij is nearer than `range` (centre to centre): the one test by which a
/// rebuild and a prune list a pair, so both count and fill alike.
#[inline(always)]
fn within(r: Vec3, range: f64) -> bool {
    r.norm2() < range * range
}

/// Which slab each z-layer of cells belongs to, and so which particle of a pair holds it.
#[derive(Clone, Debug, Default)]
struct SlabMap {
    layer_slab: Vec<u32>,
    cells_per_layer: usize,
    /// Slab ns - 1 neighbours slab 0 (a periodic z axis with more than one slab).
    wraps: bool,
}

impl SlabMap {
    #[inline(always)]
    fn of(&self, cell: u32) -> u32 {
        self.layer_slab[cell as usize / self.cells_per_layer]
    }

    /// Whether the row of i (in slab si) holds the pair with j (in slab sj): the particle behind
    /// in z holds it, the lower index within a slab. Particles in range lie in the same or
    /// adjacent slabs (cells are at least the range); the lower index holds any other pair, so
    /// that every pair has one holder whatever happens.
    #[inline(always)]
    fn holds(&self, si: u32, i: usize, sj: u32, j: usize) -> bool {
        let ns = self.layer_slab.last().map_or(0, |&s| s + 1);
        if is_next(si, sj, ns, self.wraps) {
            true
        } else if is_next(sj, si, ns, self.wraps) {
            false
        } else {
            debug_assert!(si == sj, "a pair across slabs {si} and {sj}");
            j > i
        }
    }
}

/// Whether slab b follows slab a along z (of ns slabs; slab 0 follows slab ns - 1 where the
/// axis wraps).
#[inline(always)]
fn is_next(a: u32, b: u32, ns: u32, wraps: bool) -> bool {
    b == a + 1 || (wraps && a + 1 == ns && b == 0)
}

/// Calls `f(j, image)` for each partner of i within range that row i holds; returns their
/// count.
#[inline]
fn visit_row(inp: &RebuildInput, slabs: &SlabMap, i: usize, mut f: impl FnMut(usize, u8)) -> u32 {
    let g = inp.grid;
    let mut cells = [0usize; 27];
    let nc = g.stencil(g.coords(inp.pos[i]), inp.domain.periodic, &mut cells);
    let (pi, ai) = (inp.pos[i], inp.radius[i]);
    let si = slabs.of(g.cell_of[i]);
    let mut count = 0;
    for &c in &cells[..nc] {
        // every particle of a cell is in one slab
        let sj = slabs.of(c as u32);
        for &j in &g.order[g.cell_start[c] as usize..g.cell_start[c + 1] as usize] {
            let j = j as usize;
            if !slabs.holds(si, i, sj, j) {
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
    /// Drops removed particles' contacts and renumbers the rest (`PairList::remove_particles`).
    pub fn remove_particles(&mut self, new_index: &[u32]) {
        let mut k = 0;
        for q in 0..self.particle.len() {
            let i = new_index
                .get(self.particle[q] as usize)
                .copied()
                .unwrap_or(u32::MAX);
            if i != u32::MAX {
                self.particle[k] = i;
                self.hist[k] = self.hist[q];
                self.force[k] = self.force[q];
                self.branch[k] = self.branch[q];
                k += 1;
            }
        }
        self.particle.truncate(k);
        self.hist.truncate(k);
        self.force.truncate(k);
        self.branch.truncate(k);
    }

    /// Lists the particles within a_i + skin of the wall (`gap`: a centre's distance from its
    /// surface); carries history by index map.
    pub fn rebuild(
        &mut self,
        pos: &[Vec3],
        radius: &[f64],
        gap: impl Fn(Vec3) -> f64,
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
            if gap(p) < a + skin {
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

#[cfg(test)]
mod tests {
    use super::*;

    /// The wavefront visits every slab once and gives every layer its two slabs (itself and
    /// the one behind, across the wrap of a periodic axis) in colour order, the order two
    /// colour passes give: the sums then agree bit for bit.
    #[test]
    fn wavefront_sums_every_layer_in_colour_order() {
        let cases = (1..=40)
            .map(|ns| (ns, false))
            .chain((4..=42).step_by(2).map(|ns| (ns, true)));
        for (ns, periodic) in cases {
            let list = PairList {
                slab_start: (0..=ns as u32).collect(),
                ..Default::default()
            };
            let order: Vec<usize> = list.wavefront().collect();
            let mut sorted = order.clone();
            sorted.sort_unstable();
            assert_eq!(sorted, (0..ns).collect::<Vec<_>>(), "ns {ns}: {order:?}");
            let at = |s: usize| order.iter().position(|&q| q == s).unwrap();
            let colour = |s: usize| if ns >= 2 { s % 2 } else { 0 };
            for layer in 0..ns {
                let mut touching = vec![layer];
                if layer > 0 || periodic {
                    touching.push((layer + ns - 1) % ns);
                }
                touching.sort_unstable();
                touching.dedup();
                let mut by_visit = touching.clone();
                by_visit.sort_by_key(|&s| at(s));
                let mut by_colour = touching;
                by_colour.sort_by_key(|&s| (colour(s), s));
                assert_eq!(
                    by_visit, by_colour,
                    "ns {ns} periodic {periodic} layer {layer}"
                );
            }
        }
    }
}
