//! Contact history of the pair list in structure-of-arrays form: one array per field, indexed
//! like the list entries, so the force loop loads and stores eight consecutive pairs' history as
//! whole vectors (`contact::lanes::Batch`).
use crate::contact::lanes::{Batch, LANES};
use crate::contact::{ContactHistory, NormalState};
use crate::vec3::Vec3;

#[derive(Clone, Debug, Default, PartialEq)]
pub struct HistoryStore {
    /// 1 where the pair was in contact at its last evaluation (`ContactHistory::active`): a
    /// byte, so that a law without normal history moves one byte per pair for it.
    pub active: Vec<u8>,
    pub delta_max: Vec<f64>,
    pub kc: Vec<f64>,
    pub xi_t: [Vec<f64>; 3],
    pub xi_r: [Vec<f64>; 3],
    pub xi_o: Vec<f64>,
}

impl HistoryStore {
    pub fn len(&self) -> usize {
        self.delta_max.len()
    }
    pub fn is_empty(&self) -> bool {
        self.delta_max.is_empty()
    }

    fn fields_mut(&mut self) -> [&mut Vec<f64>; 9] {
        let [t0, t1, t2] = &mut self.xi_t;
        let [r0, r1, r2] = &mut self.xi_r;
        [
            &mut self.delta_max,
            &mut self.kc,
            t0,
            t1,
            t2,
            r0,
            r1,
            r2,
            &mut self.xi_o,
        ]
    }

    /// `n` entries of "no contact yet" (reusing the allocation).
    pub fn reset(&mut self, n: usize) {
        for f in self.fields_mut() {
            f.clear();
            f.resize(n, 0.0);
        }
        self.active.clear();
        self.active.resize(n, 0);
    }

    /// How many entries are active contacts.
    pub fn contacts(&self) -> usize {
        self.active.iter().filter(|&&a| a != 0).count()
    }

    #[inline]
    pub fn is_active(&self, k: usize) -> bool {
        self.active[k] != 0
    }

    #[inline]
    pub fn get(&self, k: usize) -> ContactHistory {
        ContactHistory {
            active: self.active[k] != 0,
            normal: NormalState {
                delta_max: self.delta_max[k],
                kc: self.kc[k],
            },
            xi_t: Vec3::new(self.xi_t[0][k], self.xi_t[1][k], self.xi_t[2][k]),
            xi_r: Vec3::new(self.xi_r[0][k], self.xi_r[1][k], self.xi_r[2][k]),
            xi_o: self.xi_o[k],
        }
    }

    #[inline]
    pub fn set(&mut self, k: usize, h: &ContactHistory) {
        for (f, x) in self.fields_mut().into_iter().zip(h.fields()) {
            f[k] = x;
        }
        self.active[k] = h.active as u8;
    }

    pub fn from_slice(h: &[ContactHistory]) -> Self {
        let mut s = HistoryStore::default();
        s.reset(h.len());
        for (k, x) in h.iter().enumerate() {
            s.set(k, x);
        }
        s
    }

    pub fn to_vec(&self) -> Vec<ContactHistory> {
        (0..self.len()).map(|k| self.get(k)).collect()
    }
}

/// Raw access to a store for the parallel force loop, where each work item owns a disjoint
/// range of entries.
#[derive(Clone, Copy)]
pub struct HistoryPtr {
    f: [*mut f64; 9],
    active: *mut u8,
}
unsafe impl Send for HistoryPtr {}
unsafe impl Sync for HistoryPtr {}

impl HistoryPtr {
    pub fn new(h: &mut HistoryStore) -> Self {
        let f = h.fields_mut().map(|v| v.as_mut_ptr());
        HistoryPtr {
            f,
            active: h.active.as_mut_ptr(),
        }
    }

    /// The contact flags from entry k (for `lanes::run_in_store`).
    ///
    /// # Safety
    /// k must not exceed the store's length.
    #[inline(always)]
    pub unsafe fn flags(self, k: usize) -> *mut u8 {
        self.active.add(k)
    }

    /// The nine field pointers at entry k (for `lanes::run_in_store`).
    ///
    /// # Safety
    /// k must not exceed the store's length.
    #[inline(always)]
    pub unsafe fn at(self, k: usize) -> [*mut f64; 9] {
        self.f.map(|p| p.add(k))
    }

    /// Writes the first `fields` fields of the batch's lanes 0..m to entries k0..k0+m.
    ///
    /// # Safety
    /// k0 + m must not exceed the store's length, and no other thread may access those entries.
    #[inline(always)]
    pub unsafe fn store(self, k0: usize, m: usize, fields: usize, b: &Batch) {
        crate::contact::lanes::write_flags(b.hist_out.active, self.active.add(k0), m);
        for (f, dst) in self.f.iter().enumerate().take(fields) {
            let s = b.hist_out.field(f);
            // a full batch copies a fixed size: whole vectors, no call
            if m == LANES {
                *(dst.add(k0) as *mut [f64; LANES]) = *s;
            } else {
                std::ptr::copy_nonoverlapping(s.as_ptr(), dst.add(k0), m);
            }
        }
    }

    /// Writes one entry.
    ///
    /// # Safety
    /// As for `store`: k within the store, the entry owned by the caller.
    #[inline(always)]
    pub unsafe fn set(self, k: usize, h: &ContactHistory) {
        for (dst, x) in self.f.iter().zip(h.fields()) {
            *dst.add(k) = x;
        }
        *self.active.add(k) = h.active as u8;
    }

    /// # Safety
    /// As for `store`: k0 + m within the store, the entries owned by the caller.
    #[inline(always)]
    pub unsafe fn load(self, k0: usize, m: usize, fields: usize, b: &mut Batch) {
        b.hist.active = crate::contact::lanes::read_flags(self.active.add(k0), m);
        for (f, src) in self.f.iter().enumerate().take(fields) {
            let d = b.hist.field_mut(f);
            if m == LANES {
                *d = *(src.add(k0) as *const [f64; LANES]);
            } else {
                std::ptr::copy_nonoverlapping(src.add(k0), d.as_mut_ptr(), m);
            }
        }
    }
}
