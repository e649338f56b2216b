//! Luding's law for `LANES` sphere-sphere pairs at once, for the time step's force loop.
//!
//! The law is the scalar [`luding`](super::luding): this module evaluates its common path
//! (stick or slip, loading or un-/reloading between the plastic and adhesive limits) as straight
//! lane-wise code without branches, which the compiler turns into SIMD instructions, doing the
//! same floating-point operations in the same order, so every lane gives the scalar law's bits.
//! A lane that reaches a rare branch (the plastic limit, the adhesive limit, a spring that turned
//! through a large angle) is flagged and recomputed by the scalar law from its saved history.
//! `tests` checks bit-identity against the scalar law on random batches that visit every branch.
use super::{luding, sphere_sphere, ContactHistory, NormalState, RelativeMotion};
use crate::material::{ContactParams, CoulombLimit};
use crate::neighbor::pairs::PairEntry;
use crate::simd::{rsqrt_lanes, Isa, Lanes, Mask, Portable};
use crate::vec3::Vec3;

/// Pairs per batch (`simd::N`), evaluated 16 at a time (two AVX-512 or four AVX2 registers).
pub const LANES: usize = crate::simd::N;
type F = [f64; LANES];

/// Inputs, history (in and out) and outputs of one batch of pairs, lane by lane. Aligned so that
/// every array starts a cache line: vector stores and the loads after them match one to one.
#[derive(Clone, Copy, Debug, Default)]
#[repr(C, align(64))]
pub struct Batch {
    /// r_i - r_j (minimum image applied), radii, velocities and spins of both partners.
    pub r: [F; 3],
    pub a_i: F,
    pub a_j: F,
    /// v_i - v_j (the law uses only the difference of the velocities).
    pub dv: [F; 3],
    pub w_i: [F; 3],
    pub w_j: [F; 3],
    /// The history before the step, and after it.
    pub hist: HistLanes,
    pub hist_out: HistLanes,
    /// Force on i, torques on i and on j: defined for the lanes in `touching` only.
    pub force: [F; 3],
    pub torque_i: [F; 3],
    pub torque_j: [F; 3],
    /// Lanes in contact (bit l): the others carry no force, and their outputs are not set.
    pub touching: u32,
}

/// A batch's contact history: normal (delta_max, kc), tangential, rolling and torsion springs.
#[derive(Clone, Copy, Debug, Default)]
#[repr(C, align(64))]
pub struct HistLanes {
    /// The contact flags (`ContactHistory::active`), lane l in bit l.
    pub active: u32,
    pub delta_max: F,
    pub kc: F,
    pub xi_t: [F; 3],
    pub xi_r: [F; 3],
    pub xi_o: F,
}

impl HistLanes {
    /// Field f in the store's order (delta_max, kc, xi_t, xi_r, xi_o).
    #[inline(always)]
    pub fn field(&self, f: usize) -> &F {
        match f {
            0 => &self.delta_max,
            1 => &self.kc,
            2..=4 => &self.xi_t[f - 2],
            5..=7 => &self.xi_r[f - 5],
            _ => &self.xi_o,
        }
    }
    #[inline(always)]
    pub fn field_mut(&mut self, f: usize) -> &mut F {
        match f {
            0 => &mut self.delta_max,
            1 => &mut self.kc,
            2..=4 => &mut self.xi_t[f - 2],
            5..=7 => &mut self.xi_r[f - 5],
            _ => &mut self.xi_o,
        }
    }
}

/// Where `evaluate` reads its inputs and reads and writes the history: the batch (inputs from
/// `fill`, history in `hist` and `hist_out`), or the particle arrays and the list's store in
/// place (the nine field arrays, each pointer at the batch's first entry), which spares copying
/// either through the batch. In place, a lane flagged for the scalar law first saves its history
/// to `hist`, and `run_in_store` fills the batch's inputs, from which `fix_up` recomputes it.
#[derive(Clone, Copy)]
pub enum HistAt<'a> {
    Batch,
    Store([*mut f64; 9], &'a Gather<'a>),
}

/// Which optional parts of the law run (the scalar law's `sliding`, `rolling`, `torsion` flags).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Parts {
    pub sliding: bool,
    pub rolling: bool,
    pub torsion: bool,
    /// `ContactParams::normal_history`: without it the vector law neither reads nor writes
    /// delta_max and kc (a contact that forms goes to the scalar law, which sets them).
    pub normal: bool,
}

impl Parts {
    pub fn of(p: &ContactParams) -> Self {
        Parts {
            sliding: p.sliding,
            rolling: p.rolling,
            torsion: p.torsion,
            normal: p.normal_history,
        }
    }

    /// How many of the nine history fields (normal 2, tangential 3, rolling 3, torsion 1, in
    /// that order) a law with these parts reads and writes; the others stay untouched in the
    /// store (a law without rolling never reads its spring, and a new contact starts it at 0).
    /// Without `normal` the vector law skips the first two too; the scalar law, for the lanes
    /// it takes over, writes them all.
    pub fn history_fields(self) -> usize {
        if self.torsion {
            9
        } else if self.rolling {
            8
        } else {
            5
        }
    }
}

type V3<S> = [S; 3];

/// Byte k of entry b is bit k of b (0 or 1): flags from a batch's bits, eight at a time.
const SPREAD: [u64; 256] = {
    let mut t = [0u64; 256];
    let mut b = 0;
    while b < 256 {
        let mut k = 0;
        while k < 8 {
            t[b] |= ((b as u64 >> k) & 1) << (8 * k);
            k += 1;
        }
        b += 1;
    }
    t
};

/// The contact flags of entries 0..m (bytes, 0 or 1) as the bits of a batch.
///
/// # Safety
/// `p` must be valid for m bytes.
#[inline(always)]
pub unsafe fn read_flags(p: *const u8, m: usize) -> u32 {
    let mut bits = 0u32;
    if m == LANES {
        for c in 0..LANES / 8 {
            // the low bit of each byte, gathered into the top byte by one multiplication
            let x = std::ptr::read_unaligned(p.add(8 * c) as *const u64) & 0x0101_0101_0101_0101;
            bits |= ((x.wrapping_mul(0x0102_0408_1020_4080) >> 56) as u32) << (8 * c);
        }
    } else {
        for l in 0..m {
            bits |= ((*p.add(l) != 0) as u32) << l;
        }
    }
    bits
}

/// Writes bits 0..m of a batch as the contact flags of entries 0..m.
///
/// # Safety
/// `p` must be valid for m bytes.
#[inline(always)]
pub unsafe fn write_flags(bits: u32, p: *mut u8, m: usize) {
    if m == LANES {
        for c in 0..LANES / 8 {
            let x = SPREAD[((bits >> (8 * c)) & 0xff) as usize];
            std::ptr::write_unaligned(p.add(8 * c) as *mut u64, x);
        }
    } else {
        for l in 0..m {
            *p.add(l) = ((bits >> l) & 1) as u8;
        }
    }
}

#[inline(always)]
fn load3<S: Lanes>(a: &[F; 3], o: usize) -> V3<S> {
    [
        S::load(&a[0][o..]),
        S::load(&a[1][o..]),
        S::load(&a[2][o..]),
    ]
}
/// `Vec3::dot_fused`, lane-wise.
#[inline(always)]
fn dot<S: Lanes>(a: V3<S>, b: V3<S>) -> S {
    a[2].mul_add(b[2], a[1].mul_add(b[1], a[0] * b[0]))
}
/// `Vec3::cross_fused`, lane-wise.
#[inline(always)]
fn cross<S: Lanes>(a: V3<S>, o: V3<S>) -> V3<S> {
    [
        a[1].mul_add(o[2], -(a[2] * o[1])),
        a[2].mul_add(o[0], -(a[0] * o[2])),
        a[0].mul_add(o[1], -(a[1] * o[0])),
    ]
}
#[inline(always)]
fn scale<S: Lanes>(a: V3<S>, s: S) -> V3<S> {
    [a[0] * s, a[1] * s, a[2] * s]
}
/// A spring's force and update (`spring::spring_force`); the square root and division of slip
/// only run when a lane slips.
#[inline(always)]
fn spring<S: Lanes>(
    xi: &mut V3<S>,
    v: V3<S>,
    k: [f64; 2],
    gamma: f64,
    stat: S,
    slide: S,
    dt: f64,
) -> V3<S> {
    let (kk, g, dt) = (S::splat(-k[0]), S::splat(gamma), S::splat(dt));
    let mut t = *xi;
    for c in 0..3 {
        xi[c] = v[c].mul_add(dt, xi[c]);
        t[c] = xi[c].mul_add(kk, -(v[c] * g));
    }
    let t2 = dot(t, t);
    let stick = t2.le(stat * stat);
    if stick.all() {
        return t;
    }
    let s = slide / t2.sqrt();
    let mut f = t;
    for c in 0..3 {
        let fs = t[c] * s;
        let xs = -(v[c].mul_add(g, fs)) * S::splat(k[1]);
        f[c] = S::select(stick, t[c], fs);
        xi[c] = S::select(stick, xi[c], xs);
    }
    f
}

/// Projects a spring onto the plane normal to n and restores its length by the series the scalar
/// law uses (`spring::rotate_into_plane`: xi . n as (xi . r) / |r|, and 1/|xi|^2, both off the
/// chain through n); the mask marks lanes where the scalar law takes another branch (a large
/// turn).
#[inline(always)]
fn rotate<S: Lanes>(xi: &mut V3<S>, n: V3<S>, r: V3<S>, inv_d: S) -> S::Mask {
    let len2 = dot(*xi, *xi);
    let zero = len2.eq(S::splat(0.0));
    if zero.all() {
        return zero.not();
    }
    let inv_len2 = S::splat(1.0) / len2;
    let xn = dot(*xi, r) * inv_d;
    let e = (xn * xn) * inv_len2;
    let s = e.mul_add(S::splat(0.375).mul_add(e, S::splat(0.5)), S::splat(1.0));
    for c in 0..3 {
        xi[c] = S::select(zero, xi[c], n[c].mul_add(-xn, xi[c]) * s);
    }
    zero.or(e.lt(S::splat(1e-4))).not()
}

/// History field f of a register's lanes o.. from where `at` says (`evaluate`).
#[inline(always)]
fn hload<S: Lanes, const STORE: bool>(at: HistAt, b: &Batch, o: usize, f: usize) -> S {
    if STORE {
        // SAFETY: STORE comes with a store (`in_store`); `run_in_store`'s caller owns entries
        // 0..LANES of every used field
        S::load(unsafe { std::slice::from_raw_parts(in_store::<STORE>(at).0[f].add(o), S::W) })
    } else {
        S::load(&b.hist.field(f)[o..])
    }
}

/// The store and gather of `at` where `STORE` says it is in place (`by_parts` picks `STORE`
/// from `at`, so that the law's code has no branch on where its data are).
///
/// # Safety
/// `at` must be `HistAt::Store`: only `evaluate::<.., STORE = true>` calls it, which only
/// `by_parts_at` calls, with `STORE` true for a store alone.
#[inline(always)]
unsafe fn in_store<'a, const STORE: bool>(at: HistAt<'a>) -> ([*mut f64; 9], &'a Gather<'a>) {
    match at {
        HistAt::Store(h, g) => (h, g),
        // SAFETY: the caller's promise
        HistAt::Batch => unsafe { std::hint::unreachable_unchecked() },
    }
}

#[inline(always)]
fn hstore<S: Lanes, const STORE: bool>(at: HistAt, b: &mut Batch, o: usize, f: usize, x: S) {
    if STORE {
        // SAFETY: as for hload
        x.store(unsafe { std::slice::from_raw_parts_mut(in_store::<STORE>(at).0[f].add(o), S::W) })
    } else {
        x.store(&mut b.hist_out.field_mut(f)[o..])
    }
}

/// Saves the history before the step where a lane is flagged for the scalar law (in place, the
/// store is about to be overwritten; `fix_up` reads the batch's copy), then writes delta_max and
/// kc back (those given): a pair out of contact forgets its history. Without normal history
/// they stay as they are (in the batch, copied through).
#[inline(always)]
fn save_and_write_normal<S: Lanes, const STORE: bool>(
    at: HistAt,
    b: &mut Batch,
    o: usize,
    flagged: S::Mask,
    touching: S::Mask,
    normal: [Option<S>; 2],
    parts: Parts,
) {
    if STORE && flagged.any() {
        for f in 0..parts.history_fields() {
            let x = hload::<S, STORE>(at, b, o, f);
            x.store(&mut b.hist.field_mut(f)[o..]);
        }
    }
    // (None: the store holds the value already)
    for (f, x) in normal.into_iter().enumerate() {
        let Some(x) = x else { continue };
        if parts.normal {
            hstore::<S, STORE>(at, b, o, f, S::select(touching, x, S::splat(0.0)));
        } else if !STORE {
            let x = hload::<S, STORE>(at, b, o, f);
            hstore::<S, STORE>(at, b, o, f, x);
        }
    }
}

/// Evaluates the law for every lane. Pairs out of contact get a cleared history (without
/// normal history delta_max and kc stay: a contact that forms goes to the scalar law, which
/// sets them); their outputs are left as they are (only `touching` lanes are summed). Returns
/// a bit mask of the lanes that need the scalar law (`fix_up` does that).
///
/// `NORMAL`: 0 or 1, the law without or with normal history (`Parts::normal`) compiled for it;
/// 2, decided at run time (fewer copies of the law for the combinations the benchmarks do not
/// time, and for a slab's last batch).
///
/// Private: `STORE` must say whether `at` is a store (`by_parts_at` sees to it).
#[inline(always)]
fn evaluate<
    S: Lanes,
    const SLIDING: bool,
    const ROLLING: bool,
    const TORSION: bool,
    const NORMAL: u8,
    const STORE: bool,
>(
    b: &mut Batch,
    p: &ContactParams,
    dt: f64,
    o: usize,
    at: HistAt,
) -> u32 {
    // the history fields this law reads and writes
    let normal = match NORMAL {
        0 => false,
        1 => true,
        _ => p.normal_history,
    };
    let parts = Parts {
        sliding: SLIDING,
        rolling: ROLLING,
        torsion: TORSION,
        normal,
    };
    let fields = parts.history_fields();
    let used = |f: usize| f < fields;
    let zero = S::splat(0.0);
    let half = S::splat(0.5);
    let one = S::splat(1.0);
    let (r, a_i, a_j) = if STORE {
        // SAFETY: STORE comes with a store (`in_store`), whose gather `run_in_store`'s caller
        // built for in-range indices
        unsafe { in_store::<STORE>(at).1.geometry::<S>(o) }
    } else {
        (
            load3::<S>(&b.r, o),
            S::load(&b.a_i[o..]),
            S::load(&b.a_j[o..]),
        )
    };
    // geometry (contact::sphere_sphere)
    let sum = a_i + a_j;
    let d2 = dot(r, r);
    let in_reach = d2.ge(sum * sum).not();
    // kc from the material, not from each contact (`ContactParams::kc_per_contact`)
    let kc_of_material = STORE && normal && !p.kc_per_contact;
    if !in_reach.any() {
        let was_active = (b.hist.active >> o) & (u32::MAX >> (32 - S::W)) != 0;
        for f in 0..9 {
            if f == 1 && kc_of_material && !was_active {
                // with kc from the material, pairs that stay apart hold kc = 0 already
                continue;
            }
            if f < 2 && !normal {
                // delta_max and kc stay as they are
                if !STORE {
                    let x = hload::<S, STORE>(at, b, o, f);
                    hstore::<S, STORE>(at, b, o, f, x);
                }
            } else if used(f) || !STORE {
                hstore::<S, STORE>(at, b, o, f, zero);
            }
        }
        return 0;
    }
    let inv_d = rsqrt_lanes(d2);
    let delta = (-d2).mul_add(inv_d, sum);
    // a pair within reach whose overlap rounds to <= 0 is no contact (as in `sphere_sphere`;
    // a NaN overlap, of coincident centres, stays a contact there and here: its NaN force
    // stops the run by name)
    let touching = in_reach.and(delta.le(zero).not());
    b.touching |= touching.bits() << o;
    let prod = a_i * a_j;
    let n = scale(r, inv_d);
    // d* and 1/d* need a division; a linear spring without rolling and torsion needs neither
    // (its 1/delta_lim is 0, and 0 times 1/d* is 0 bit for bit)
    let plastic = normal && p.inv_lim_per_dstar != 0.0;
    let q = if ROLLING || TORSION || plastic {
        one / (prod * sum)
    } else {
        zero
    };
    let d_star = if ROLLING || TORSION {
        S::splat(2.0) * prod * (prod * q)
    } else {
        zero
    };
    let l_i = (-half).mul_add(delta, a_i);
    let l_j = (-half).mul_add(delta, a_j);
    // A fresh contact starts from the material's adhesion and relaxed springs. Without normal
    // history a contact that forms goes to the scalar law (which sets delta_max and kc), so
    // the springs need no select: a pair out of contact has them cleared.
    let active = S::Mask::from_bits(b.hist.active >> o);
    let fresh = |x: S| {
        if normal {
            S::select(active, x, zero)
        } else {
            x
        }
    };
    let (mut dmax, kc) = if normal {
        (
            fresh(hload::<S, STORE>(at, b, o, 0)),
            if kc_of_material {
                S::splat(p.kc)
            } else {
                S::select(active, hload::<S, STORE>(at, b, o, 1), S::splat(p.kc))
            },
        )
    } else {
        (zero, S::splat(p.kc))
    };
    let mut xi_t = [
        fresh(hload::<S, STORE>(at, b, o, 2)),
        fresh(hload::<S, STORE>(at, b, o, 3)),
        fresh(hload::<S, STORE>(at, b, o, 4)),
    ];
    // the springs a law without them neither reads nor stores (Parts::history_fields)
    let mut xi_r = if ROLLING || TORSION {
        [
            fresh(hload::<S, STORE>(at, b, o, 5)),
            fresh(hload::<S, STORE>(at, b, o, 6)),
            fresh(hload::<S, STORE>(at, b, o, 7)),
        ]
    } else {
        [zero; 3]
    };
    let mut xi_o = if TORSION {
        fresh(hload::<S, STORE>(at, b, o, 8))
    } else {
        zero
    };
    // relative velocity at the contact point
    let [dv, w_i, w_j] = if STORE {
        // SAFETY: as above
        unsafe { in_store::<STORE>(at).1.motion::<S>(o) }
    } else {
        [
            load3::<S>(&b.dv, o),
            load3::<S>(&b.w_i, o),
            load3::<S>(&b.w_j, o),
        ]
    };
    // a deforming box: the flow's part, e (x) r_ij (`ContactParams::with_flow`)
    // and a sheared box's g_xy r_y + g_xz r_z along x and g_yz r_z along y
    let dv = if p.flows {
        let mut d = [
            S::splat(p.flow[0]).mul_add(r[0], dv[0]),
            S::splat(p.flow[1]).mul_add(r[1], dv[1]),
            S::splat(p.flow[2]).mul_add(r[2], dv[2]),
        ];
        if p.shear != [0.0; 3] {
            d[0] = S::splat(p.shear[0]).mul_add(r[1], d[0]);
            d[0] = S::splat(p.shear[1]).mul_add(r[2], d[0]);
            d[1] = S::splat(p.shear[2]).mul_add(r[2], d[1]);
        }
        d
    } else {
        dv
    };
    let s = [
        w_j[0].mul_add(l_j, w_i[0] * l_i),
        w_j[1].mul_add(l_j, w_i[1] * l_i),
        w_j[2].mul_add(l_j, w_i[2] * l_i),
    ];
    let sxn = cross(s, n);
    let v_ij = [dv[0] - sxn[0], dv[1] - sxn[1], dv[2] - sxn[2]];
    // (v_i - v_j) . n: the spins' part is normal to n (as in `contact::luding`)
    let v_n = dot(dv, n);
    let v_t = [
        n[0].mul_add(-v_n, v_ij[0]),
        n[1].mul_add(-v_n, v_ij[1]),
        n[2].mul_add(-v_n, v_ij[2]),
    ];
    // normal force (normal::normal_force) between the plastic and the adhesive limits
    let inv_lim = if plastic {
        S::splat(p.inv_lim_per_dstar) * (half * sum * (sum * q))
    } else {
        zero
    };
    let (f_hys, mut rare) = if normal {
        let loading = delta.gt(dmax);
        let rare = loading.and((delta * inv_lim).lt(one).not());
        dmax = S::select(loading, delta, dmax);
        let frac = dmax * inv_lim;
        let k = S::splat(p.k2 - p.k1).mul_add(S::select(frac.lt(one), frac, one), S::splat(p.k1));
        let f_hys = k.mul_add(delta, -((k - S::splat(p.k1)) * dmax));
        (f_hys, rare.or(f_hys.lt(-kc * delta)))
    } else {
        // k1 delta: the general branch's bits where there is no plastic limit
        (S::splat(p.k1) * delta, active.not())
    };
    let f_n = S::splat(-p.gamma_n).mul_add(v_n, f_hys);
    let f_c = match p.coulomb {
        CoulombLimit::AbsNormalForce => f_n.abs(),
        CoulombLimit::FromAdhesiveLimit => kc.mul_add(delta, f_n).max0(),
    };
    // The rotations flag the last rare lanes, so the history before the step can be saved (for
    // the scalar law, `fix_up`) before anything is written back. With rolling or torsion each
    // part of the history and the force are then written as soon as they are final, freeing
    // their registers for the rest of the law (the full law: 101.9-106.1 against 105.8-107.6
    // ns per particle-step at 13 824 particles, one thread); with sliding alone the law is
    // short and the early writes were slower (71.0-72.6 against 69.2-70.7), so it writes at
    // the end. A pair out of contact forgets its history; its outputs are not selected to
    // zero, as the sums read the lanes in `touching` only.
    if SLIDING {
        rare = rare.or(rotate(&mut xi_t, n, r, inv_d));
    }
    if ROLLING {
        rare = rare.or(rotate(&mut xi_r, n, r, inv_d));
    }
    let flagged = touching.and(rare);
    // with kc from the material, kc is written where a contact forms (p.kc) or breaks (0)
    // (delta_max likewise, also where it grows, was slower: the branch is hard to predict)
    let write_kc = !kc_of_material || touching.bits() != active.bits();
    let early = ROLLING || TORSION;
    if early {
        let normal = [Some(dmax), write_kc.then_some(kc)];
        save_and_write_normal::<S, STORE>(at, b, o, flagged, touching, normal, parts);
    }
    let mut f_t = [zero; 3];
    if SLIDING {
        let (stat, slide) = (S::splat(p.mu_s) * f_c, S::splat(p.mu_d) * f_c);
        f_t = spring(
            &mut xi_t,
            v_t,
            [p.k_s, p.inv_k_s],
            p.gamma_t,
            stat,
            slide,
            dt,
        );
    }
    if early {
        for c in 0..3 {
            hstore::<S, STORE>(at, b, o, 2 + c, S::select(touching, xi_t[c], zero));
            n[c].mul_add(f_n, f_t[c]).store(&mut b.force[c][o..]);
        }
    }
    // the rolling and torsion torques, +b on i and -b on j (`contact::luding`)
    let mut b_t = [zero; 3];
    if ROLLING {
        let wd = [w_i[0] - w_j[0], w_i[1] - w_j[1], w_i[2] - w_j[2]];
        let v_r = scale(cross(n, wd), -d_star);
        let lim = S::splat(p.mu_r) * f_c;
        let f_r = spring(&mut xi_r, v_r, [p.k_r, p.inv_k_r], p.gamma_r, lim, lim, dt);
        let nxf = cross(n, f_r);
        for c in 0..3 {
            b_t[c] = nxf[c] * d_star;
        }
    }
    if ROLLING || TORSION {
        for c in 0..3 {
            hstore::<S, STORE>(at, b, o, 5 + c, S::select(touching, xi_r[c], zero));
        }
    }
    if TORSION {
        let wd = [w_i[0] - w_j[0], w_i[1] - w_j[1], w_i[2] - w_j[2]];
        let v_o = d_star * dot(wd, n);
        let lim = S::splat(p.mu_o) * f_c;
        let g = S::splat(p.gamma_o);
        xi_o = v_o.mul_add(S::splat(dt), xi_o);
        let trial = xi_o.mul_add(S::splat(-p.k_o), -(g * v_o));
        let stick = trial.abs().le(lim);
        let f = lim * trial.sign_one();
        let xs = -(v_o.mul_add(g, f)) * S::splat(p.inv_k_o);
        let f_o = S::select(stick, trial, f);
        xi_o = S::select(stick, xi_o, xs);
        hstore::<S, STORE>(at, b, o, 8, S::select(touching, xi_o, zero));
        let t = d_star * f_o;
        for c in 0..3 {
            b_t[c] = n[c].mul_add(t, b_t[c]);
        }
    }
    // the torques of the forces at the contact point (f_t is zero without sliding, as in the
    // scalar law) and of rolling and torsion
    let nxf = cross(n, f_t);
    if early {
        for c in 0..3 {
            nxf[c].mul_add(-l_i, b_t[c]).store(&mut b.torque_i[c][o..]);
            nxf[c].mul_add(-l_j, -b_t[c]).store(&mut b.torque_j[c][o..]);
        }
    } else {
        let ti: V3<S> = std::array::from_fn(|c| nxf[c].mul_add(-l_i, b_t[c]));
        let tj: V3<S> = std::array::from_fn(|c| nxf[c].mul_add(-l_j, -b_t[c]));
        let normal = [Some(dmax), write_kc.then_some(kc)];
        save_and_write_normal::<S, STORE>(at, b, o, flagged, touching, normal, parts);
        for c in 0..3 {
            hstore::<S, STORE>(at, b, o, 2 + c, S::select(touching, xi_t[c], zero));
            n[c].mul_add(f_n, f_t[c]).store(&mut b.force[c][o..]);
            ti[c].store(&mut b.torque_i[c][o..]);
            tj[c].store(&mut b.torque_j[c][o..]);
        }
    }
    flagged.bits() << o
}

/// Where a batch's inputs come from: the particle arrays and the 27 periodic image shifts.
pub struct PairSource<'a> {
    pub pos: &'a [Vec3],
    pub vel: &'a [Vec3],
    pub omega: &'a [Vec3],
    pub radius: &'a [f64],
    pub shifts: &'a [Vec3; 27],
}

/// A slab's running sum over the current row: particle i's share of its pairs is summed here
/// and added to i once, when the row ends (a row's pairs are consecutive entries); j's share
/// goes straight to j, whose pairs lie in many rows.
#[derive(Clone, Copy, Debug)]
pub struct RowSum {
    pub row: i32,
    pub force: Vec3,
    pub torque: Vec3,
}

impl Default for RowSum {
    fn default() -> Self {
        RowSum {
            row: -1,
            force: Vec3::ZERO,
            torque: Vec3::ZERO,
        }
    }
}

impl RowSum {
    /// Adds the row's sums to its particle (none before the first row).
    ///
    /// # Safety
    /// The row's particle must index `force` and `torque`, and no other thread may access it.
    #[inline(always)]
    pub unsafe fn flush(&self, force: *mut Vec3, torque: *mut Vec3) {
        if self.row >= 0 {
            *force.add(self.row as usize) += self.force;
            *torque.add(self.row as usize) += self.torque;
        }
    }
}

/// Adds the forces and torques of a batch's lanes in contact (bits of `touching`) to their
/// partners, lane by lane in order: i through `row`, j at once (Newton's third law). The same
/// sums as plain code; the AVX2 build spares the SSE2 code's register copies and reloads.
///
/// # Safety
/// The i and j of every lane in `touching` must index `force` and `torque`, and no other
/// thread may access those particles.
#[inline]
pub unsafe fn scatter(
    isa: Isa,
    b: &Batch,
    ix: &PairIndex,
    touching: u32,
    force: *mut Vec3,
    torque: *mut Vec3,
    row: &mut RowSum,
) {
    match isa {
        // (`Isa::available` offers AVX-512 only with AVX2 and FMA)
        #[cfg(target_arch = "x86_64")]
        Isa::Avx2 | Isa::Avx512 => scatter_avx2(b, ix, touching, force, torque, row),
        _ => scatter_with(b, ix, touching, force, torque, row),
    }
}

/// `scatter_with` with each Vec3 as an (x, y) pair and z: the row's sums as two additions per
/// vector where the compiler's code took four and two shuffles; j's place from `j3`.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn scatter_avx2(
    b: &Batch,
    ix: &PairIndex,
    touching: u32,
    force: *mut Vec3,
    torque: *mut Vec3,
    row: &mut RowSum,
) {
    use std::arch::x86_64::*;
    let (fp, tp) = (force as *mut f64, torque as *mut f64);
    // (x, y) and z of a Vec3 at p, and back
    macro_rules! get {
        ($p:expr) => {
            (_mm_loadu_pd($p), _mm_load_sd($p.add(2)))
        };
    }
    macro_rules! put {
        ($p:expr, $xy:expr, $z:expr) => {{
            _mm_storeu_pd($p, $xy);
            _mm_store_sd($p.add(2), $z);
        }};
    }
    // lane l of a batch output
    macro_rules! lane {
        ($a:expr, $l:expr) => {
            (
                _mm_unpacklo_pd(_mm_load_sd(&$a[0][$l]), _mm_load_sd(&$a[1][$l])),
                _mm_load_sd(&$a[2][$l]),
            )
        };
    }
    let mut r = row.row;
    let (mut f_xy, mut f_z) = get!(&row.force as *const Vec3 as *const f64);
    let (mut t_xy, mut t_z) = get!(&row.torque as *const Vec3 as *const f64);
    let mut left = touching;
    while left != 0 {
        let l = left.trailing_zeros() as usize;
        left &= left - 1;
        let (i, j3) = (ix.i[l], ix.j3[l] as usize);
        let (fxy, fz) = lane!(b.force, l);
        let (ixy, iz) = lane!(b.torque_i, l);
        let (jxy, jz) = lane!(b.torque_j, l);
        if i != r {
            if r >= 0 {
                let (p, q) = (fp.add(3 * r as usize), tp.add(3 * r as usize));
                let ((pxy, pz), (qxy, qz)) = (get!(p), get!(q));
                put!(p, _mm_add_pd(pxy, f_xy), _mm_add_sd(pz, f_z));
                put!(q, _mm_add_pd(qxy, t_xy), _mm_add_sd(qz, t_z));
            }
            (r, f_xy, f_z, t_xy, t_z) = (i, fxy, fz, ixy, iz);
        } else {
            (f_xy, f_z) = (_mm_add_pd(f_xy, fxy), _mm_add_sd(f_z, fz));
            (t_xy, t_z) = (_mm_add_pd(t_xy, ixy), _mm_add_sd(t_z, iz));
        }
        let (p, q) = (fp.add(j3), tp.add(j3));
        let ((pxy, pz), (qxy, qz)) = (get!(p), get!(q));
        put!(p, _mm_sub_pd(pxy, fxy), _mm_sub_sd(pz, fz));
        put!(q, _mm_add_pd(qxy, jxy), _mm_add_sd(qz, jz));
    }
    row.row = r;
    put!(&mut row.force as *mut Vec3 as *mut f64, f_xy, f_z);
    put!(&mut row.torque as *mut Vec3 as *mut f64, t_xy, t_z);
}

#[inline(always)]
unsafe fn scatter_with(
    b: &Batch,
    ix: &PairIndex,
    touching: u32,
    force: *mut Vec3,
    torque: *mut Vec3,
    row: &mut RowSum,
) {
    let mut acc = *row;
    let mut left = touching;
    while left != 0 {
        let l = left.trailing_zeros() as usize;
        left &= left - 1;
        let (i, j) = (ix.i[l], ix.j[l] as usize);
        let f = Vec3::new(b.force[0][l], b.force[1][l], b.force[2][l]);
        let t_i = Vec3::new(b.torque_i[0][l], b.torque_i[1][l], b.torque_i[2][l]);
        let t_j = Vec3::new(b.torque_j[0][l], b.torque_j[1][l], b.torque_j[2][l]);
        if i != acc.row {
            acc.flush(force, torque);
            acc = RowSum {
                row: i,
                force: f,
                torque: t_i,
            };
        } else {
            acc.force += f;
            acc.torque += t_i;
        }
        *force.add(j) -= f;
        *torque.add(j) += t_j;
    }
    *row = acc;
}

/// The particle count from which the force loop prefetches partners (`prefetch_partners`): 128
/// bytes per particle are read or added to, and below about 4 MB of them the caches hold them
/// and the six prefetches per pair only cost instructions (Zen 3, alternating runs of
/// `examples/dense`: 13 824 particles 82.6 ns per particle-step without, 87.5 with; 46 656:
/// 105.5 without, 95.8 with; 110 592: 113.6 without, 106 with).
pub const PREFETCH_FROM: usize = 32 * 1024;

/// Asks the caches for the lines of partner j that the force loop will read and add to, for
/// each of `entry` (a slab's first batch before it starts, then each next batch while one is
/// summed). The rows' particles i come in order and the hardware prefetcher follows them, but
/// the partners are scattered over two cell layers: once those outgrow the L2 cache each
/// partner waited on memory (110 592 particles on Zen 3, the list oriented by id: 340-370 ns
/// per particle-step without, 220-230 with; oriented forward in z: 176 without, 143 with). A prefetch never faults, and
/// `wrapping_add` keeps even a stray index free of undefined behaviour.
#[inline(always)]
pub fn prefetch_partners(
    src: &PairSource,
    force: *const Vec3,
    torque: *const Vec3,
    entry: &[PairEntry],
) {
    #[cfg(target_arch = "x86_64")]
    for e in entry {
        use std::arch::x86_64::{_mm_prefetch, _MM_HINT_T0};
        let j = e.j as usize;
        // SAFETY: prefetching is a hint, valid for any address (SSE is part of x86_64)
        unsafe {
            _mm_prefetch(src.pos.as_ptr().wrapping_add(j) as *const i8, _MM_HINT_T0);
            _mm_prefetch(src.vel.as_ptr().wrapping_add(j) as *const i8, _MM_HINT_T0);
            _mm_prefetch(src.omega.as_ptr().wrapping_add(j) as *const i8, _MM_HINT_T0);
            _mm_prefetch(
                src.radius.as_ptr().wrapping_add(j) as *const i8,
                _MM_HINT_T0,
            );
            _mm_prefetch(force.wrapping_add(j) as *const i8, _MM_HINT_T0);
            _mm_prefetch(torque.wrapping_add(j) as *const i8, _MM_HINT_T0);
        }
    }
    // other targets: no stable prefetch intrinsic; the loop runs without
    #[cfg(not(target_arch = "x86_64"))]
    let _ = (src, force, torque, entry);
}

/// The pairs of a batch: particles i and j and the image code of j, lanes 0..m (the rest are
/// unused and must hold valid indices). `i` must not decrease from lane to lane (the list's
/// rows in order; unused lanes repeat the last i), and `same_image` says that every lane has
/// the image of lane 0.
#[derive(Clone, Copy, Debug, Default)]
pub struct PairIndex {
    pub i: [i32; LANES],
    pub j: [i32; LANES],
    pub image: [i32; LANES],
    /// 3 i, 3 j, 3 image: where the Vec3 arrays' (and the shift table's) lanes start, in f64s.
    pub i3: [i32; LANES],
    pub j3: [i32; LANES],
    pub s3: [i32; LANES],
    pub m: usize,
    pub same_image: bool,
}

impl PairIndex {
    /// i3, j3 and s3 from i, j and image.
    #[inline(always)]
    fn scale(&mut self) {
        for l in 0..LANES {
            self.i3[l] = 3 * self.i[l];
            self.j3[l] = 3 * self.j[l];
            self.s3[l] = 3 * self.image[l];
        }
    }
}

/// A batch's indices (`PairIndex`) from its 1..=LANES list entries and their rows, and whether
/// its pairs share one species pair; AVX-512 reads a full batch eight entries per vector.
/// Written in place: returned by value, the 400 bytes were copied once more per batch (a
/// `memcpy` call, 2 % of the time step).
#[inline]
pub fn index(isa: Isa, entry: &[PairEntry], pair_i: &[u32], ix: &mut PairIndex) -> bool {
    assert!(entry.len() == pair_i.len() && (1..=LANES).contains(&entry.len()));
    match isa {
        // SAFETY: `Isa::Avx512` comes from run-time detection; the lengths are checked
        #[cfg(target_arch = "x86_64")]
        Isa::Avx512 if entry.len() == LANES => unsafe { index_avx512(entry, pair_i, ix) },
        // SAFETY: as above
        #[cfg(target_arch = "x86_64")]
        Isa::Avx2 if entry.len() == LANES => unsafe { index_avx2(entry, pair_i, ix) },
        _ => {
            let uniform = index_with(entry, pair_i, ix);
            ix.scale();
            uniform
        }
    }
}

/// `index` of a full batch, eight entries per step.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn index_avx2(entry: &[PairEntry], pair_i: &[u32], ix: &mut PairIndex) -> bool {
    use std::arch::x86_64::*;
    let (e, pi) = (entry[..LANES].as_ptr(), pair_i[..LANES].as_ptr());
    ix.m = LANES;
    // an entry is j in its low 32 bits, image in bits 32-39 and param in bits 48-63
    let first = _mm256_set1_epi32(*(e as *const i32).add(1));
    let evens_odds = _mm256_setr_epi32(0, 2, 4, 6, 1, 3, 5, 7);
    let (mut param_same, mut image_same) = (_mm256_set1_epi32(-1), _mm256_set1_epi32(-1));
    let (low8, high16) = (_mm256_set1_epi32(0xff), _mm256_set1_epi32(-0x1_0000));
    for q in 0..LANES / 8 {
        let a =
            _mm256_permutevar8x32_epi32(_mm256_loadu_si256(e.add(8 * q) as *const _), evens_odds);
        let b = _mm256_permutevar8x32_epi32(
            _mm256_loadu_si256(e.add(8 * q + 4) as *const _),
            evens_odds,
        );
        let j = _mm256_permute2x128_si256::<0x20>(a, b);
        let rest = _mm256_permute2x128_si256::<0x31>(a, b);
        let diff = _mm256_xor_si256(rest, first);
        param_same = _mm256_and_si256(
            param_same,
            _mm256_cmpeq_epi32(_mm256_and_si256(diff, high16), _mm256_setzero_si256()),
        );
        image_same = _mm256_and_si256(
            image_same,
            _mm256_cmpeq_epi32(_mm256_and_si256(diff, low8), _mm256_setzero_si256()),
        );
        let image = _mm256_and_si256(rest, low8);
        let i = _mm256_loadu_si256(pi.add(8 * q) as *const _);
        // (a closure here would not be inlined into this instruction set's code)
        macro_rules! three {
            ($x:expr) => {
                _mm256_add_epi32($x, _mm256_add_epi32($x, $x))
            };
        }
        for (dst, v) in [
            (&mut ix.i, i),
            (&mut ix.j, j),
            (&mut ix.image, image),
            (&mut ix.i3, three!(i)),
            (&mut ix.j3, three!(j)),
            (&mut ix.s3, three!(image)),
        ] {
            _mm256_storeu_si256(dst.as_mut_ptr().add(8 * q) as *mut _, v);
        }
    }
    ix.same_image = _mm256_movemask_epi8(image_same) == -1;
    _mm256_movemask_epi8(param_same) == -1
}

#[inline(always)]
fn index_with(entry: &[PairEntry], pair_i: &[u32], ix: &mut PairIndex) -> bool {
    let m = entry.len();
    let (param, image) = (entry[0].param, entry[0].image);
    let (mut uniform, mut same_image) = (true, true);
    ix.m = m;
    ix.j = [0; LANES];
    ix.image = [image as i32; LANES];
    for (l, (e, &i)) in entry.iter().zip(pair_i).enumerate() {
        uniform &= e.param == param;
        same_image &= e.image == image;
        ix.i[l] = i as i32;
        ix.j[l] = e.j as i32;
        ix.image[l] = e.image as i32;
    }
    ix.same_image = same_image;
    // unused lanes: i must not decrease
    for l in m..LANES {
        ix.i[l] = ix.i[m - 1];
    }
    uniform
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
unsafe fn index_avx512(entry: &[PairEntry], pair_i: &[u32], ix: &mut PairIndex) -> bool {
    use std::arch::x86_64::*;
    ix.m = LANES;
    let first = _mm512_set1_epi64(*(entry.as_ptr() as *const i64));
    let (mut param_diff, mut image_diff) = (0u8, 0u8);
    // with the offsets 3 j, 3 image and 3 i made here (in the caller's plain code they took
    // three instructions per pair)
    let three = |x| _mm256_add_epi32(x, _mm256_add_epi32(x, x));
    for q in 0..LANES / 8 {
        // eight entries: j in the low 32 bits, image in bits 32-39, param in bits 48-63
        let v = _mm512_loadu_si512(entry.as_ptr().add(8 * q) as *const _);
        let j = _mm512_cvtepi64_epi32(v);
        let image = _mm512_cvtepi64_epi32(_mm512_and_si512(
            _mm512_srli_epi64::<32>(v),
            _mm512_set1_epi64(0xff),
        ));
        let i = _mm256_loadu_si256(pair_i.as_ptr().add(8 * q) as *const _);
        for (dst, x) in [
            (&mut ix.j, j),
            (&mut ix.image, image),
            (&mut ix.i, i),
            (&mut ix.j3, three(j)),
            (&mut ix.s3, three(image)),
            (&mut ix.i3, three(i)),
        ] {
            _mm256_storeu_si256(dst.as_mut_ptr().add(8 * q) as *mut _, x);
        }
        let hi = _mm512_set1_epi64(0xffff_0000_0000_0000u64 as i64);
        let im = _mm512_set1_epi64(0x0000_00ff_0000_0000);
        param_diff |= _mm512_test_epi64_mask(_mm512_xor_si512(v, first), hi);
        image_diff |= _mm512_test_epi64_mask(_mm512_xor_si512(v, first), im);
    }
    ix.same_image = image_diff == 0;
    param_diff == 0
}

/// sum over the touching lanes whose partner is an image across the box's faces of
/// f_i (x) s, s the image's shift (a deforming box's work: the rest of sum f (x) r_ij comes
/// from the particles' forces and positions): the diagonal (f_x s_x, f_y s_y, f_z s_z), and
/// with `shear` the (xy, xz, yz) components (f_x s_y, f_x s_z, f_y s_z) too.
#[inline]
pub fn image_virial(
    b: &Batch,
    touching: u32,
    entry: &[PairEntry],
    shifts: &[Vec3; 27],
    shear: bool,
) -> [Vec3; 2] {
    let (mut v, mut w) = (Vec3::ZERO, Vec3::ZERO);
    for (l, e) in entry.iter().enumerate() {
        if (touching >> l) & 1 == 1 && e.image != CENTRAL_IMAGE {
            let s = shifts[e.image as usize];
            let f = [b.force[0][l], b.force[1][l], b.force[2][l]];
            v += Vec3::new(f[0] * s.x, f[1] * s.y, f[2] * s.z);
            if shear {
                w += Vec3::new(f[0] * s.y, f[0] * s.z, f[1] * s.z);
            }
        }
    }
    [v, w]
}

/// The image code of no shift.
pub const CENTRAL_IMAGE: u8 = 13;

/// Fills a batch's inputs (r_ij = r_i - r_j + shift, v_i - v_j, spins, radii) with vector
/// gathers; unused lanes get a pair far apart.
///
/// # Safety
/// Every index of `ix` must be in range of `src`'s arrays (i, j < n, image < 27).
#[inline]
pub unsafe fn fill(isa: Isa, src: &PairSource, ix: &PairIndex, b: &mut Batch) {
    match isa {
        Isa::Portable => fill_with::<Portable>(src, ix, b),
        #[cfg(target_arch = "x86_64")]
        Isa::Avx2 => fill_avx2(src, ix, b),
        #[cfg(target_arch = "x86_64")]
        Isa::Avx512 => fill_avx512(src, ix, b),
    }
    for l in ix.m..LANES {
        b.r[0][l] = 1e100;
        b.a_i[l] = 1.0;
        b.a_j[l] = 1.0;
    }
}

#[inline(always)]
unsafe fn fill_with<S: Lanes>(src: &PairSource, ix: &PairIndex, b: &mut Batch) {
    let g = Gather::new(src, ix);
    for o in (0..LANES).step_by(S::W) {
        let (r, a_i, a_j) = g.geometry::<S>(o);
        let [dv, w_i, w_j] = g.motion::<S>(o);
        for c in 0..3 {
            r[c].store(&mut b.r[c][o..]);
            dv[c].store(&mut b.dv[c][o..]);
            w_i[c].store(&mut b.w_i[c][o..]);
            w_j[c].store(&mut b.w_j[c][o..]);
        }
        a_i.store(&mut b.a_i[o..]);
        a_j.store(&mut b.a_j[o..]);
    }
}

/// A batch's inputs read from the particle arrays a register of lanes at a time: for `fill`,
/// and for `evaluate` in place, which takes each straight into registers where it is used
/// (without the batch's round trip of 14 stores and loads per pair the time step took 0.90 of
/// the time, Zen 3, 13 824 particles).
pub struct Gather<'a> {
    src: &'a PairSource<'a>,
    ix: &'a PairIndex,
}

impl<'a> Gather<'a> {
    #[inline(always)]
    pub fn new(src: &'a PairSource<'a>, ix: &'a PairIndex) -> Self {
        Gather { src, ix }
    }

    /// r_ij = (r_i - r_j) + shift (the scalar order) and both radii, lanes o..o + W.
    ///
    /// # Safety
    /// Every index of the batch must be in range of the source's arrays (i, j < n, image < 27).
    #[inline(always)]
    unsafe fn geometry<S: Lanes>(&self, o: usize) -> (V3<S>, S, S) {
        let (src, ix) = (self.src, self.ix);
        let n = src.radius.len();
        let pos = src.pos.as_ptr() as *const f64;
        let shifts = src.shifts.as_ptr() as *const f64;
        let (i3, j3, s3) = (&ix.i3[o..], &ix.j3[o..], &ix.s3[o..]);
        // (closures, as in `array::from_fn`, are not inlined into the callers' instruction set)
        let mut r = [S::splat(0.0); 3];
        // the i side reads a few consecutive particles: near loads, not gathers
        let (p_i, p_j) = (S::gather3_near(pos, i3, 3 * n), S::gather3(pos, j3));
        let shift = if ix.same_image {
            let s = shifts.add(s3[0] as usize);
            [S::splat(*s), S::splat(*s.add(1)), S::splat(*s.add(2))]
        } else {
            S::gather3(shifts, s3)
        };
        for c in 0..3 {
            r[c] = (p_i[c] - p_j[c]) + shift[c];
        }
        let a_i = S::gather_near(src.radius.as_ptr(), &ix.i[o..], n);
        (r, a_i, S::gather(src.radius.as_ptr(), &ix.j[o..]))
    }

    /// v_i - v_j, w_i and w_j, lanes o..o + W.
    ///
    /// # Safety
    /// As for `geometry`.
    #[inline(always)]
    unsafe fn motion<S: Lanes>(&self, o: usize) -> [V3<S>; 3] {
        let n = self.src.radius.len();
        let (vel, omega) = (
            self.src.vel.as_ptr() as *const f64,
            self.src.omega.as_ptr() as *const f64,
        );
        let (i3, j3) = (&self.ix.i3[o..], &self.ix.j3[o..]);
        let mut out = [[S::splat(0.0); 3]; 3];
        let (v_i, v_j) = (S::gather3_near(vel, i3, 3 * n), S::gather3(vel, j3));
        for c in 0..3 {
            out[0][c] = v_i[c] - v_j[c];
        }
        out[1] = S::gather3_near(omega, i3, 3 * n);
        out[2] = S::gather3(omega, j3);
        out
    }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn fill_avx2(src: &PairSource, ix: &PairIndex, b: &mut Batch) {
    fill_with::<crate::simd::Avx2>(src, ix, b)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
unsafe fn fill_avx512(src: &PairSource, ix: &PairIndex, b: &mut Batch) {
    fill_with::<crate::simd::Avx512<4>>(src, ix, b)
}

/// Evaluates a batch with the given instruction set and parts of the law, rare lanes included:
/// the history, forces and torques of every lane come out as the scalar law's.
#[inline]
pub fn run(isa: Isa, parts: Parts, b: &mut Batch, p: &ContactParams, dt: f64) {
    // SAFETY: in the batch, `evaluate` touches nothing else
    let mask = unsafe { dispatch(isa, parts, b, p, dt, HistAt::Batch) };
    if mask != 0 {
        fix_up(b, mask, p, dt);
    }
}

/// `fill` and `run` on a full batch whose inputs are read straight from the particle arrays and
/// whose history stays in the list's store: `hist` holds the nine field pointers at the batch's
/// first entry. Only the fields the law uses are read and written (`Parts::history_fields`);
/// the batch's inputs, `hist` and `hist_out` serve lanes for the scalar law, and its outputs
/// and `touching` come out as from `run`.
///
/// # Safety
/// Entries 0..LANES behind every pointer of a used field and behind `flags` (the contact flags,
/// read and written here) must be valid and owned by the caller,
/// and every index of `ix` in range of `src`'s arrays (i, j < n, image < 27).
#[allow(clippy::too_many_arguments)]
#[inline]
pub unsafe fn run_in_store(
    isa: Isa,
    parts: Parts,
    b: &mut Batch,
    p: &ContactParams,
    dt: f64,
    hist: [*mut f64; 9],
    flags: *mut u8,
    src: &PairSource,
    ix: &PairIndex,
) {
    assert_eq!(ix.m, LANES, "run_in_store takes full batches");
    let g = Gather::new(src, ix);
    b.hist.active = read_flags(flags, LANES);
    let mask = dispatch(isa, parts, b, p, dt, HistAt::Store(hist, &g));
    write_flags(b.touching, flags, LANES);
    if mask != 0 {
        // rare: the scalar law reads its inputs from the batch
        fill(isa, src, ix, b);
        fix_up(b, mask, p, dt);
        let mut m = mask;
        while m != 0 {
            let l = m.trailing_zeros() as usize;
            m &= m - 1;
            for (f, h) in hist.iter().enumerate().take(parts.history_fields()) {
                *h.add(l) = b.hist_out.field(f)[l];
            }
        }
    }
}

/// # Safety
/// As `run_in_store` where `at` is a store.
#[inline(always)]
unsafe fn dispatch(
    isa: Isa,
    parts: Parts,
    b: &mut Batch,
    p: &ContactParams,
    dt: f64,
    at: HistAt,
) -> u32 {
    match isa {
        Isa::Portable => by_parts::<Portable>(parts, b, p, dt, at),
        // SAFETY: `Isa` values other than Portable come from run-time detection (Isa::available)
        #[cfg(target_arch = "x86_64")]
        Isa::Avx2 => avx2(parts, b, p, dt, at),
        #[cfg(target_arch = "x86_64")]
        Isa::Avx512 => avx512(parts, b, p, dt, at),
    }
}

#[inline(always)]
fn by_parts<S: Lanes>(parts: Parts, b: &mut Batch, p: &ContactParams, dt: f64, at: HistAt) -> u32 {
    b.touching = 0;
    match at {
        HistAt::Batch => by_parts_at::<S, false>(parts, b, p, dt, at),
        HistAt::Store(..) => by_parts_at::<S, true>(parts, b, p, dt, at),
    }
}

/// One loop over the batch's registers for each combination of parts and of where the data
/// are: the law's code holds no branch on either.
#[inline(always)]
fn by_parts_at<S: Lanes, const STORE: bool>(
    parts: Parts,
    b: &mut Batch,
    p: &ContactParams,
    dt: f64,
    at: HistAt,
) -> u32 {
    macro_rules! each_register {
        ($sl:literal, $ro:literal, $to:literal, $no:literal) => {{
            let mut rare = 0;
            for o in (0..LANES).step_by(S::W) {
                rare |= evaluate::<S, $sl, $ro, $to, $no, STORE>(b, p, dt, o, at);
            }
            b.hist_out.active = b.touching;
            rare
        }};
    }
    // the law compiled for each kind of normal force where the benchmarks time it (in place:
    // sliding alone, and all parts); elsewhere one copy decides at run time
    macro_rules! by_normal {
        ($sl:literal, $ro:literal, $to:literal) => {
            if !STORE {
                each_register!($sl, $ro, $to, 2)
            } else if parts.normal {
                each_register!($sl, $ro, $to, 1)
            } else {
                each_register!($sl, $ro, $to, 0)
            }
        };
    }
    match (parts.sliding, parts.rolling, parts.torsion) {
        (true, false, false) => by_normal!(true, false, false),
        (true, true, true) => by_normal!(true, true, true),
        (false, false, false) => each_register!(false, false, false, 2),
        (true, true, false) => each_register!(true, true, false, 2),
        (true, false, true) => each_register!(true, false, true, 2),
        (false, true, true) => each_register!(false, true, true, 2),
        (false, true, false) => each_register!(false, true, false, 2),
        (false, false, true) => each_register!(false, false, true, 2),
    }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn avx2(parts: Parts, b: &mut Batch, p: &ContactParams, dt: f64, at: HistAt) -> u32 {
    by_parts::<crate::simd::Avx2>(parts, b, p, dt, at)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
unsafe fn avx512(parts: Parts, b: &mut Batch, p: &ContactParams, dt: f64, at: HistAt) -> u32 {
    // one register per value, 8 lanes at a time: with the gathers as loads and unpacks
    // (`Avx512::gather3`) their temporaries share the register file, and on Zen 5 one beat two
    // (13 824 particles, medians of 10 alternating runs: linear 37.0 against 39.1 ns per
    // particle-step, the full law 47.7 against 51.5; four spilled, 47-60 and 61-90)
    by_parts::<crate::simd::Avx512<1>>(parts, b, p, dt, at)
}

/// Evaluates one lane with the scalar law (batches whose pairs have different materials).
pub fn run_lane(b: &mut Batch, l: usize, p: &ContactParams, dt: f64) {
    if sphere_sphere(v3(&b.r, l), b.a_i[l], b.a_j[l]).is_some() {
        b.touching |= 1 << l;
        fix_up(b, 1 << l, p, dt);
    } else {
        b.touching &= !(1 << l);
        let h = &mut b.hist_out;
        h.active &= !(1 << l);
        h.delta_max[l] = 0.0;
        h.kc[l] = 0.0;
        h.xi_o[l] = 0.0;
        for c in 0..3 {
            h.xi_t[c][l] = 0.0;
            h.xi_r[c][l] = 0.0;
            b.force[c][l] = 0.0;
            b.torque_i[c][l] = 0.0;
            b.torque_j[c][l] = 0.0;
        }
    }
}

#[inline(always)]
fn v3(a: &[F; 3], l: usize) -> Vec3 {
    Vec3::new(a[0][l], a[1][l], a[2][l])
}

/// The history of lane l as the scalar law keeps it.
pub fn lane_history(h: &HistLanes, l: usize) -> ContactHistory {
    ContactHistory {
        active: (h.active >> l) & 1 != 0,
        normal: NormalState {
            delta_max: h.delta_max[l],
            kc: h.kc[l],
        },
        xi_t: v3(&h.xi_t, l),
        xi_r: v3(&h.xi_r, l),
        xi_o: h.xi_o[l],
    }
}

/// Recomputes the flagged lanes with the scalar law, from `hist` into `hist_out` and the forces.
#[inline(never)]
pub fn fix_up(b: &mut Batch, mut mask: u32, p: &ContactParams, dt: f64) {
    while mask != 0 {
        let l = mask.trailing_zeros() as usize;
        mask &= mask - 1;
        // flagged lanes are in contact (NaN positions count as such, as in the scalar law)
        let Some(g) = sphere_sphere(v3(&b.r, l), b.a_i[l], b.a_j[l]) else {
            continue;
        };
        let m = RelativeMotion {
            // (v_i - v_j) - 0 is v_i - v_j bit for bit; the flow's part as the lanes add it
            v_i: p.with_flow(v3(&b.dv, l), v3(&b.r, l)),
            v_j: Vec3::ZERO,
            w_i: v3(&b.w_i, l),
            w_j: v3(&b.w_j, l),
        };
        let mut h = lane_history(&b.hist, l);
        let c = luding(&g, &m, p, &mut h, dt);
        let o = &mut b.hist_out;
        o.active = (o.active & !(1 << l)) | ((h.active as u32) << l);
        o.delta_max[l] = h.normal.delta_max;
        o.kc[l] = h.normal.kc;
        o.xi_o[l] = h.xi_o;
        for k in 0..3 {
            o.xi_t[k][l] = h.xi_t.get(k);
            o.xi_r[k][l] = h.xi_r.get(k);
            b.force[k][l] = c.force.get(k);
            b.torque_i[k][l] = c.torque_i.get(k);
            b.torque_j[k][l] = c.torque_j.get(k);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::material::Material;
    use crate::rng::Rng;

    fn scalar(b: &Batch, l: usize, p: &ContactParams, dt: f64) -> (ContactHistory, [f64; 9]) {
        let v3 = |a: &[F; 3]| Vec3::new(a[0][l], a[1][l], a[2][l]);
        let mut h = lane_history(&b.hist, l);
        match sphere_sphere(v3(&b.r), b.a_i[l], b.a_j[l]) {
            None => (ContactHistory::default(), [0.0; 9]),
            Some(g) => {
                let m = RelativeMotion {
                    v_i: p.with_flow(v3(&b.dv), v3(&b.r)),
                    v_j: Vec3::ZERO,
                    w_i: v3(&b.w_i),
                    w_j: v3(&b.w_j),
                };
                let c = luding(&g, &m, p, &mut h, dt);
                let (f, ti, tj) = (c.force, c.torque_i, c.torque_j);
                (h, [f.x, f.y, f.z, ti.x, ti.y, ti.z, tj.x, tj.y, tj.z])
            }
        }
    }

    /// A deforming box's strain rates, large enough to change every relative velocity.
    /// A deforming box's strain rates, and a sheared one's strain and shear rates (the
    /// last three: g_xy, g_xz, g_yz).
    const FLOW: [f64; 6] = [-0.7, 0.3, 1.1, 0.0, 0.0, 0.0];
    const SHEAR: [f64; 6] = [0.2, 0.0, -0.4, 0.9, -0.6, 0.5];

    fn flowing(m: &Material, flow: [f64; 6]) -> ContactParams {
        let p = ContactParams {
            flow: [flow[0], flow[1], flow[2]],
            shear: [flow[3], flow[4], flow[5]],
            ..ContactParams::from(m)
        };
        ContactParams {
            flows: p.flow != [0.0; 3] || p.shear != [0.0; 3],
            ..p
        }
    }

    fn random_batch(rng: &mut Rng, p: &ContactParams) -> Batch {
        let mut b = Batch::default();
        let mut u = |lo: f64, hi: f64| lo + (hi - lo) * rng.uniform();
        for l in 0..LANES {
            b.a_i[l] = u(0.4, 0.6);
            b.a_j[l] = u(0.4, 0.6);
            let sum = b.a_i[l] + b.a_j[l];
            // overlaps from -2 % (apart) to 12 % of the sum: beyond the plastic limit too
            let d = sum * (1.0 - u(-0.02, 0.12));
            let dir = [u(-1.0, 1.0), u(-1.0, 1.0), u(-1.0, 1.0)];
            let nn = (dir[0] * dir[0] + dir[1] * dir[1] + dir[2] * dir[2]).sqrt();
            for c in 0..3 {
                b.r[c][l] = dir[c] / nn * d;
                b.dv[c][l] = u(-1.0, 1.0) - u(-1.0, 1.0);
                b.w_i[c][l] = u(-2.0, 2.0);
                b.w_j[c][l] = u(-2.0, 2.0);
                // springs sticking, slipping, and turned out of the tangent plane
                b.hist.xi_t[c][l] = u(-1.0, 1.0) * 10f64.powf(u(-6.0, -2.0));
                b.hist.xi_r[c][l] = u(-1.0, 1.0) * 10f64.powf(u(-6.0, -2.0));
            }
            let fresh = u(0.0, 1.0) < 0.2;
            b.hist.active |= (!fresh as u32) << l;
            b.hist.delta_max[l] = if fresh { 0.0 } else { sum * u(0.0, 0.1) };
            b.hist.kc[l] = p.kc * u(0.5, 3.0);
            b.hist.xi_o[l] = u(-1e-3, 1e-3);
        }
        b
    }

    /// The full law (plastic, adhesive, all springs) and the benchmark's linear contact.
    fn materials() -> (Material, Material) {
        let full = Material {
            k1: 5e3,
            k2: 1e4,
            kc: 2e3,
            phi_f: 0.05,
            k_s: 2e3,
            k_r: 2e3,
            k_o: 2e3,
            mu_s: 0.5,
            mu_d: 0.4,
            mu_r: 0.1,
            mu_o: 0.1,
            gamma_n: 5.0,
            gamma_t: 1.0,
            gamma_r: 1.0,
            gamma_o: 1.0,
            density: 1.0,
            ..Default::default()
        };
        let linear = Material {
            k1: 1e4,
            k2: 1e4,
            kc: 0.0,
            k_r: 0.0,
            k_o: 0.0,
            gamma_r: 0.0,
            gamma_o: 0.0,
            coulomb: CoulombLimit::AbsNormalForce,
            ..full
        };
        (full, linear)
    }

    #[test]
    fn vector_index_equals_the_plain_one() {
        // full batches with one or several species pairs and images, and a short one
        let mut rng = Rng::new(5);
        for case in 0..400 {
            let m = if case % 10 == 9 { 7 } else { LANES };
            let entry: Vec<PairEntry> = (0..m)
                .map(|_| PairEntry {
                    j: (rng.uniform() * 1e6) as u32,
                    image: if case % 3 == 0 {
                        (rng.uniform() * 27.0) as u8
                    } else {
                        13
                    },
                    param: if case % 4 == 0 {
                        (rng.uniform() * 3.0) as u16
                    } else {
                        1
                    },
                })
                .collect();
            let mut i0 = (rng.uniform() * 1e5) as u32;
            let pair_i: Vec<u32> = (0..m)
                .map(|_| {
                    i0 += (rng.uniform() < 0.25) as u32;
                    i0
                })
                .collect();
            let mut a = PairIndex::default();
            let ua = index_with(&entry, &pair_i, &mut a);
            for isa in Isa::available() {
                // a batch index left from another batch must not matter
                let mut b = PairIndex {
                    i: [7; LANES],
                    j: [9; LANES],
                    image: [3; LANES],
                    i3: [1; LANES],
                    j3: [2; LANES],
                    s3: [4; LANES],
                    m: 1,
                    same_image: false,
                };
                let ub = index(isa, &entry, &pair_i, &mut b);
                assert_eq!(
                    (a.i, a.j, a.image, a.m),
                    (b.i, b.j, b.image, b.m),
                    "{isa:?}"
                );
                for l in 0..m {
                    let scaled = (3 * a.i[l], 3 * a.j[l], 3 * a.image[l]);
                    assert_eq!(scaled, (b.i3[l], b.j3[l], b.s3[l]), "{isa:?} lane {l}");
                }
                assert_eq!((a.same_image, ua), (b.same_image, ub), "{isa:?}");
            }
        }
    }

    #[test]
    fn in_place_history_equals_the_batch_copy() {
        // run_in_store reads and writes the history where it lies; rare lanes included
        let (full, linear) = materials();
        let rolling_only = Material {
            k_o: 0.0,
            gamma_o: 0.0,
            mu_o: 0.0,
            ..full
        };
        let mut rng = Rng::new(3);
        // (and in a deforming box, whose flow the law adds to v_i - v_j)
        for (m, flow) in [
            (full, [0.0; 6]),
            (rolling_only, [0.0; 6]),
            (linear, [0.0; 6]),
            (full, FLOW),
            (linear, FLOW),
            (full, SHEAR),
            (linear, SHEAR),
        ] {
            let p = flowing(&m, flow);
            let parts = Parts::of(&p);
            for _ in 0..100 {
                let before = random_batch(&mut rng, &p);
                for isa in Isa::available() {
                    let mut a = before;
                    run(isa, parts, &mut a, &p, 1e-3);
                    let mut store: Vec<Vec<f64>> =
                        (0..9).map(|f| before.hist.field(f).to_vec()).collect();
                    let ptrs: [*mut f64; 9] = std::array::from_fn(|f| store[f].as_mut_ptr());
                    // the batch's inputs as particles: i = l at r, v and w_i; j = 32 + l at
                    // rest at the origin with w_j (both sides exact: x - 0 = x, x + 0 = x)
                    let parts_of = Particles::of(&before);
                    let src = parts_of.source();
                    let ix = Particles::index();
                    // stale inputs and history in the batch must not matter
                    let mut b = Batch {
                        r: [[9.0; LANES]; 3],
                        hist_out: HistLanes {
                            xi_t: [[7.0; LANES]; 3],
                            ..Default::default()
                        },
                        ..Default::default()
                    };
                    let mut flags = [0u8; LANES];
                    unsafe { write_flags(before.hist.active, flags.as_mut_ptr(), LANES) };
                    let fp = flags.as_mut_ptr();
                    unsafe { run_in_store(isa, parts, &mut b, &p, 1e-3, ptrs, fp, &src, &ix) };
                    assert_eq!(a.touching, b.touching);
                    assert_eq!(a.hist_out.active, unsafe { read_flags(fp, LANES) });
                    assert_eq!(flags.map(|x| x <= 1), [true; LANES]);
                    for c in 0..3 {
                        assert_eq!(a.force[c].map(f64::to_bits), b.force[c].map(f64::to_bits));
                        assert_eq!(
                            a.torque_i[c].map(f64::to_bits),
                            b.torque_i[c].map(f64::to_bits)
                        );
                        assert_eq!(
                            a.torque_j[c].map(f64::to_bits),
                            b.torque_j[c].map(f64::to_bits)
                        );
                    }
                    for (f, field) in store.iter().enumerate() {
                        // fields the law does not use stay as they were
                        let want = if f < parts.history_fields() {
                            a.hist_out.field(f)
                        } else {
                            before.hist.field(f)
                        };
                        assert_eq!(
                            field.iter().map(|x| x.to_bits()).collect::<Vec<_>>(),
                            want.map(f64::to_bits).to_vec(),
                            "field {f}, {isa:?}"
                        );
                    }
                }
            }
        }
    }

    /// Particle arrays that give a batch's inputs (`in_place_history_equals_the_batch_copy`).
    struct Particles {
        pos: Vec<Vec3>,
        vel: Vec<Vec3>,
        omega: Vec<Vec3>,
        radius: Vec<f64>,
        shifts: [Vec3; 27],
    }

    impl Particles {
        fn of(b: &Batch) -> Self {
            let mut p = Particles {
                pos: vec![Vec3::ZERO; 2 * LANES],
                vel: vec![Vec3::ZERO; 2 * LANES],
                omega: vec![Vec3::ZERO; 2 * LANES],
                radius: vec![0.0; 2 * LANES],
                shifts: [Vec3::ZERO; 27],
            };
            for l in 0..LANES {
                p.pos[l] = v3(&b.r, l);
                p.vel[l] = v3(&b.dv, l);
                p.omega[l] = v3(&b.w_i, l);
                p.omega[LANES + l] = v3(&b.w_j, l);
                p.radius[l] = b.a_i[l];
                p.radius[LANES + l] = b.a_j[l];
            }
            p
        }
        fn source(&self) -> PairSource<'_> {
            PairSource {
                pos: &self.pos,
                vel: &self.vel,
                omega: &self.omega,
                radius: &self.radius,
                shifts: &self.shifts,
            }
        }
        fn index() -> PairIndex {
            let mut ix = PairIndex {
                i: std::array::from_fn(|l| l as i32),
                j: std::array::from_fn(|l| (LANES + l) as i32),
                image: [13; LANES],
                m: LANES,
                same_image: true,
                ..Default::default()
            };
            ix.scale();
            ix
        }
    }

    #[test]
    fn gathered_inputs_equal_the_filled_batch() {
        // run_in_store reads its inputs from the particles: scattered partners and periodic
        // images, some pairs in contact; the same bits as fill and run
        let (full, linear) = materials();
        let mut rng = Rng::new(8);
        let mut u = |lo: f64, hi: f64| lo + (hi - lo) * rng.uniform();
        let n = 300;
        let mut shifts = [Vec3::ZERO; 27];
        for (k, s) in shifts.iter_mut().enumerate() {
            let d = [k % 3, k / 3 % 3, k / 9];
            *s = Vec3::new(d[0] as f64 - 1.0, d[1] as f64 - 1.0, d[2] as f64 - 1.0) * 7.0;
        }
        let mut touching = 0;
        for m in [full, linear] {
            let p = ContactParams::from(&m);
            let parts = Parts::of(&p);
            for case in 0..200 {
                let rnd = |u: &mut dyn FnMut(f64, f64) -> f64, a: f64| {
                    Vec3::new(u(-a, a), u(-a, a), u(-a, a))
                };
                let mut pos: Vec<Vec3> = (0..n).map(|_| rnd(&mut u, 3.0)).collect();
                let vel: Vec<Vec3> = (0..n).map(|_| rnd(&mut u, 1.0)).collect();
                let omega: Vec<Vec3> = (0..n).map(|_| rnd(&mut u, 2.0)).collect();
                let radius: Vec<f64> = (0..n).map(|_| u(0.4, 0.6)).collect();
                let mut ix = PairIndex {
                    m: LANES,
                    same_image: case % 2 == 0,
                    ..Default::default()
                };
                let mut i = (u(0.0, 100.0)) as i32;
                for l in 0..LANES {
                    i += (u(0.0, 1.0) < 0.3) as i32;
                    let j = u(150.0, n as f64) as usize;
                    let image = if ix.same_image {
                        4
                    } else {
                        u(0.0, 27.0) as usize
                    };
                    // j near i's image in half the pairs
                    if u(0.0, 1.0) < 0.5 {
                        pos[j] = pos[i as usize] + shifts[image] + rnd(&mut u, 0.6);
                    }
                    (ix.i[l], ix.j[l], ix.image[l]) = (i, j as i32, image as i32);
                }
                ix.scale();
                let src = PairSource {
                    pos: &pos,
                    vel: &vel,
                    omega: &omega,
                    radius: &radius,
                    shifts: &shifts,
                };
                let hist = random_batch(&mut rng_of(case), &p).hist;
                for isa in Isa::available() {
                    let mut a = Batch {
                        hist,
                        ..Default::default()
                    };
                    unsafe { fill(isa, &src, &ix, &mut a) };
                    run(isa, parts, &mut a, &p, 1e-3);
                    touching += a.touching.count_ones();
                    let mut store: Vec<Vec<f64>> = (0..9).map(|f| hist.field(f).to_vec()).collect();
                    let ptrs: [*mut f64; 9] = std::array::from_fn(|f| store[f].as_mut_ptr());
                    let mut b = Batch::default();
                    let mut flags = [0u8; LANES];
                    unsafe { write_flags(hist.active, flags.as_mut_ptr(), LANES) };
                    let fp = flags.as_mut_ptr();
                    unsafe { run_in_store(isa, parts, &mut b, &p, 1e-3, ptrs, fp, &src, &ix) };
                    assert_eq!(a.touching, b.touching, "{isa:?}");
                    assert_eq!(
                        a.hist_out.active,
                        unsafe { read_flags(fp, LANES) },
                        "{isa:?}"
                    );
                    for c in 0..3 {
                        for (x, y) in [
                            (a.force[c], b.force[c]),
                            (a.torque_i[c], b.torque_i[c]),
                            (a.torque_j[c], b.torque_j[c]),
                        ] {
                            assert_eq!(x.map(f64::to_bits), y.map(f64::to_bits), "{isa:?}");
                        }
                    }
                    for (f, field) in store.iter().enumerate().take(parts.history_fields()) {
                        assert_eq!(
                            field.iter().map(|x| x.to_bits()).collect::<Vec<_>>(),
                            a.hist_out.field(f).map(f64::to_bits).to_vec(),
                            "field {f}, {isa:?}"
                        );
                    }
                }
            }
        }
        assert!(touching > 1000, "{touching}");
    }

    #[test]
    fn contact_flags_round_trip_as_bytes() {
        // every pattern of eight lanes in each quarter of a full batch, and shorter batches
        for v in 0..256u32 {
            for bits in [v * 0x0101_0101, v | (!v & 0xff) << 8 | v << 24, v << 16] {
                let mut f = [7u8; LANES];
                unsafe { write_flags(bits, f.as_mut_ptr(), LANES) };
                assert!(f
                    .iter()
                    .enumerate()
                    .all(|(l, &x)| x as u32 == (bits >> l) & 1));
                assert_eq!(unsafe { read_flags(f.as_ptr(), LANES) }, bits);
                for m in [1, 7, 31] {
                    let mut g = [7u8; LANES];
                    unsafe { write_flags(bits, g.as_mut_ptr(), m) };
                    assert_eq!(g[m..], [7u8; LANES][m..], "bytes past m untouched");
                    let want = bits & (u32::MAX >> (32 - m));
                    assert_eq!(unsafe { read_flags(g.as_ptr(), m) }, want);
                }
            }
        }
    }

    fn rng_of(case: usize) -> Rng {
        Rng::new(100 + case as u64)
    }

    #[test]
    fn every_lane_has_the_scalar_laws_bits() {
        let (full, linear) = materials();
        let frictionless = Material {
            k_s: 0.0,
            gamma_t: 0.0,
            ..linear
        };
        let mut rng = Rng::new(11);
        let mut rare = 0;
        for (m, flow) in [
            (full, [0.0; 6]),
            (linear, [0.0; 6]),
            (frictionless, [0.0; 6]),
            (full, FLOW),
            (linear, FLOW),
            (full, SHEAR),
            (linear, SHEAR),
        ] {
            let p = flowing(&m, flow);
            for _ in 0..400 {
                let before = random_batch(&mut rng, &p);
                for isa in Isa::available() {
                    let mut b = before;
                    rare += match Parts::of(&p) {
                        Parts {
                            sliding: true,
                            rolling: true,
                            ..
                        } => by_parts::<Portable>(
                            Parts::of(&p),
                            &mut b.clone(),
                            &p,
                            1e-3,
                            HistAt::Batch,
                        ),
                        _ => 0,
                    }
                    .count_ones();
                    run(isa, Parts::of(&p), &mut b, &p, 1e-3);
                    for l in 0..LANES {
                        let (h, out) = scalar(&before, l, &p, 1e-3);
                        let got = [
                            b.force[0][l],
                            b.force[1][l],
                            b.force[2][l],
                            b.torque_i[0][l],
                            b.torque_i[1][l],
                            b.torque_i[2][l],
                            b.torque_j[0][l],
                            b.torque_j[1][l],
                            b.torque_j[2][l],
                        ];
                        // outputs are defined for the lanes in contact only (the sums read
                        // no others); the scalar law gives zero for the others
                        let touching = b.touching >> l & 1 == 1;
                        let in_contact =
                            sphere_sphere(v3(&before.r, l), before.a_i[l], before.a_j[l]).is_some();
                        assert_eq!(touching, in_contact, "lane {l}, {isa:?}: touching");
                        for (g, w) in got.iter().zip(out).filter(|_| touching) {
                            assert_eq!(
                                g.to_bits(),
                                w.to_bits(),
                                "lane {l}, {isa:?}: {got:?} vs {out:?}"
                            );
                        }
                        let o = lane_history(&b.hist_out, l);
                        assert_eq!(o.active, h.active, "flag, lane {l}, {isa:?}");
                        let (hb, mut hs) = (o.fields(), h.fields());
                        if !p.normal_history && !in_contact {
                            // a law without normal history leaves delta_max and kc as they were
                            (hs[0], hs[1]) = (before.hist.delta_max[l], before.hist.kc[l]);
                        }
                        let nf = Parts::of(&p).history_fields();
                        for (g, w) in hb.iter().zip(hs).take(nf) {
                            assert_eq!(g.to_bits(), w.to_bits(), "history, lane {l}, {isa:?}");
                        }
                    }
                }
            }
        }
        // the random batches visit the rare branches too
        assert!(rare > 100, "{rare}");
    }
}
