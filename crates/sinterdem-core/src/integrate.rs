//! Velocity Verlet's particle updates. The time step opens with one pass over the particles:
//! the half kick (two, where the last step's closing one waited), the drift, clearing force and
//! torque for the force loop, and the largest displacements since the neighbour list was built
//! and since it was pruned.
//!
//! The pass streams thirteen arrays and does little arithmetic on each element, so it runs
//! over the arrays of `Vec3` read as flat f64 arrays, three registers per array: eight
//! particles at a time on AVX-512, four on AVX2. Every element gets the scalar code's operations in
//! the scalar code's order (v + f (h / m), x + v dt, (dx^2 + dy^2) + dz^2), so both give the
//! same bits (tested); only the maxima's order differs, and a maximum is exact.
use crate::simd::Isa;
use crate::vec3::Vec3;

/// The arrays of one chunk of particles (all the same length).
pub struct Chunk<'a> {
    pub vel: &'a mut [Vec3],
    pub omega: &'a mut [Vec3],
    pub pos: &'a mut [Vec3],
    pub force: &'a mut [Vec3],
    pub torque: &'a mut [Vec3],
    pub inv_mass: &'a [f64],
    pub inv_inertia: &'a [f64],
    /// Positions when the list was built and when it was last pruned.
    pub pos_built: &'a [Vec3],
    pub pos_pruned: &'a [Vec3],
}

/// The opening pass over a chunk with half step h and step dt; `pending`: the last step's
/// closing half kick is still to give. Returns the largest squared displacements since the
/// list was built and since it was pruned, or infinity if a position became NaN.
pub fn open_step(isa: Isa, c: &mut Chunk, h: f64, dt: f64, pending: bool) -> [f64; 2] {
    let n = c.vel.len();
    assert!(
        [
            c.omega.len(),
            c.pos.len(),
            c.force.len(),
            c.torque.len(),
            c.inv_mass.len(),
            c.inv_inertia.len(),
            c.pos_built.len(),
            c.pos_pruned.len()
        ]
        .iter()
        .all(|&m| m == n),
        "open_step: arrays of different lengths"
    );
    let (done, mut m) = match isa {
        // SAFETY: `Isa::Avx512` comes from run-time detection; the lengths are checked
        #[cfg(target_arch = "x86_64")]
        Isa::Avx512 => unsafe { open_avx512(c, h, dt, pending) },
        // SAFETY: as above
        #[cfg(target_arch = "x86_64")]
        Isa::Avx2 => unsafe { open_avx2(c, h, dt, pending) },
        _ => (0, [0.0, 0.0, 0.0]),
    };
    for k in done..n {
        let v = &mut c.vel[k];
        let w = &mut c.omega[k];
        let (f, t) = (c.force[k], c.torque[k]);
        if pending {
            *v += f * (h * c.inv_mass[k]);
            *w += t * (h * c.inv_inertia[k]);
        }
        *v += f * (h * c.inv_mass[k]);
        *w += t * (h * c.inv_inertia[k]);
        c.force[k] = Vec3::ZERO;
        c.torque[k] = Vec3::ZERO;
        c.pos[k] += *v * dt;
        let d2 = (c.pos[k] - c.pos_built[k]).norm2();
        // m[2] flags NaN (f64::max would pass over it)
        m[2] = if d2.is_nan() { 1.0 } else { m[2] };
        m[0] = m[0].max(d2);
        m[1] = m[1].max((c.pos[k] - c.pos_pruned[k]).norm2());
    }
    if m[2] != 0.0 {
        [f64::INFINITY; 2]
    } else {
        [m[0], m[1]]
    }
}

/// A chunk's `Vec3` arrays as flat f64 arrays, for the vector passes.
#[cfg(target_arch = "x86_64")]
struct Flat {
    v: *mut f64,
    w: *mut f64,
    x: *mut f64,
    f: *mut f64,
    t: *mut f64,
    x_b: *const f64,
    x_p: *const f64,
}

#[cfg(target_arch = "x86_64")]
impl Flat {
    fn of(c: &mut Chunk) -> Self {
        let flat = |a: &mut [Vec3]| a.as_mut_ptr() as *mut f64;
        Flat {
            v: flat(c.vel),
            w: flat(c.omega),
            x: flat(c.pos),
            f: flat(c.force),
            t: flat(c.torque),
            x_b: c.pos_built.as_ptr() as *const f64,
            x_p: c.pos_pruned.as_ptr() as *const f64,
        }
    }
}

/// The operations the vector passes do on one register (AVX2 and AVX-512 alike).
#[cfg(target_arch = "x86_64")]
trait Reg: Copy {
    unsafe fn load(p: *const f64) -> Self;
    unsafe fn store(self, p: *mut f64);
    unsafe fn zero() -> Self;
    unsafe fn add(self, b: Self) -> Self;
    unsafe fn sub(self, b: Self) -> Self;
    unsafe fn mul(self, b: Self) -> Self;
}

#[cfg(target_arch = "x86_64")]
macro_rules! reg {
    ($t:ty, $load:ident, $store:ident, $zero:ident, $add:ident, $sub:ident, $mul:ident) => {
        impl Reg for $t {
            #[inline(always)]
            unsafe fn load(p: *const f64) -> Self {
                std::arch::x86_64::$load(p)
            }
            #[inline(always)]
            unsafe fn store(self, p: *mut f64) {
                std::arch::x86_64::$store(p, self)
            }
            #[inline(always)]
            unsafe fn zero() -> Self {
                std::arch::x86_64::$zero()
            }
            #[inline(always)]
            unsafe fn add(self, b: Self) -> Self {
                std::arch::x86_64::$add(self, b)
            }
            #[inline(always)]
            unsafe fn sub(self, b: Self) -> Self {
                std::arch::x86_64::$sub(self, b)
            }
            #[inline(always)]
            unsafe fn mul(self, b: Self) -> Self {
                std::arch::x86_64::$mul(self, b)
            }
        }
    };
}
#[cfg(target_arch = "x86_64")]
reg!(
    std::arch::x86_64::__m256d,
    _mm256_loadu_pd,
    _mm256_storeu_pd,
    _mm256_setzero_pd,
    _mm256_add_pd,
    _mm256_sub_pd,
    _mm256_mul_pd
);
#[cfg(target_arch = "x86_64")]
reg!(
    std::arch::x86_64::__m512d,
    _mm512_loadu_pd,
    _mm512_storeu_pd,
    _mm512_setzero_pd,
    _mm512_add_pd,
    _mm512_sub_pd,
    _mm512_mul_pd
);

/// One register of elements o.. of every array: the half kick (two if `pending`) with the
/// factors h / m (`sm`) and h / I (`si`) spread over the elements, the drift, the forces
/// cleared. Returns the squared components of the displacements since the list was built and
/// since it was pruned.
///
/// # Safety
/// Elements o..o + the register's width must lie in every array; the caller's instruction set
/// must have the register's.
#[cfg(target_arch = "x86_64")]
#[inline(always)]
unsafe fn kick_drift<R: Reg>(a: &Flat, o: usize, sm: R, si: R, dt: R, pending: bool) -> [R; 2] {
    let kick_v = R::load(a.f.add(o)).mul(sm);
    let kick_w = R::load(a.t.add(o)).mul(si);
    let (mut v, mut w) = (R::load(a.v.add(o)), R::load(a.w.add(o)));
    if pending {
        v = v.add(kick_v);
        w = w.add(kick_w);
    }
    v = v.add(kick_v);
    w = w.add(kick_w);
    v.store(a.v.add(o));
    w.store(a.w.add(o));
    R::zero().store(a.f.add(o));
    R::zero().store(a.t.add(o));
    let x = R::load(a.x.add(o)).add(v.mul(dt));
    x.store(a.x.add(o));
    let (d_b, d_p) = (x.sub(R::load(a.x_b.add(o))), x.sub(R::load(a.x_p.add(o))));
    [d_b.mul(d_b), d_p.mul(d_p)]
}

/// Particles 0..8 floor(n / 8) of the chunk; returns how many it did and the maxima so far
/// (built, pruned, and 1.0 if a NaN was seen).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
unsafe fn open_avx512(c: &mut Chunk, h: f64, dt: f64, pending: bool) -> (usize, [f64; 3]) {
    use std::arch::x86_64::*;
    let n8 = c.vel.len() / 8 * 8;
    let a = Flat::of(c);
    // lane l of register q holds element 8 q + l of the flat array, component (8 q + l) mod 3
    // of particle (8 q + l) / 3: these spread eight per-particle values over the three registers
    let spread = [
        _mm512_set_epi64(2, 2, 1, 1, 1, 0, 0, 0),
        _mm512_set_epi64(5, 4, 4, 4, 3, 3, 3, 2),
        _mm512_set_epi64(7, 7, 7, 6, 6, 6, 5, 5),
    ];
    // and these gather component c of the eight particles back: element 3 p + c, first from
    // registers 0 and 1 (indices 0..16), then the rest from register 2 (indices 8..16 there)
    let pick = |c: i64| {
        let mut a = [0i64; 8];
        let mut b = [0i64; 8];
        for p in 0..8 {
            let e = 3 * p + c;
            if e < 16 {
                a[p as usize] = e;
                b[p as usize] = p;
            } else {
                b[p as usize] = 8 + e - 16;
            }
        }
        (
            _mm512_loadu_si512(a.as_ptr() as *const _),
            _mm512_loadu_si512(b.as_ptr() as *const _),
        )
    };
    let picks = [pick(0), pick(1), pick(2)];
    let component = |s: [__m512d; 3], c: usize| {
        let (a, b) = picks[c];
        _mm512_permutex2var_pd(_mm512_permutex2var_pd(s[0], a, s[1]), b, s[2])
    };
    let norm2 = |s: [__m512d; 3]| {
        _mm512_add_pd(
            _mm512_add_pd(component(s, 0), component(s, 1)),
            component(s, 2),
        )
    };
    let (hv, dtv, zero) = (_mm512_set1_pd(h), _mm512_set1_pd(dt), _mm512_setzero_pd());
    let (mut m_b, mut m_p) = (zero, zero);
    let mut nan: __mmask8 = 0;
    for k in (0..n8).step_by(8) {
        let sm = _mm512_mul_pd(hv, _mm512_loadu_pd(c.inv_mass.as_ptr().add(k)));
        let si = _mm512_mul_pd(hv, _mm512_loadu_pd(c.inv_inertia.as_ptr().add(k)));
        let mut sq_b = [zero; 3];
        let mut sq_p = [zero; 3];
        for q in 0..3 {
            let (sm, si) = (
                _mm512_permutexvar_pd(spread[q], sm),
                _mm512_permutexvar_pd(spread[q], si),
            );
            [sq_b[q], sq_p[q]] = kick_drift(&a, 3 * k + 8 * q, sm, si, dtv, pending);
        }
        let d2_b = norm2(sq_b);
        nan |= _mm512_cmp_pd_mask::<_CMP_UNORD_Q>(d2_b, d2_b);
        m_b = _mm512_max_pd(m_b, d2_b);
        m_p = _mm512_max_pd(m_p, norm2(sq_p));
    }
    (
        n8,
        [
            _mm512_reduce_max_pd(m_b),
            _mm512_reduce_max_pd(m_p),
            if nan != 0 { 1.0 } else { 0.0 },
        ],
    )
}

/// `open_avx512` four particles at a time (twelve elements, three AVX2 registers per array):
/// the scalar pass took about a tenth of the time step on Zen 3.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn open_avx2(c: &mut Chunk, h: f64, dt: f64, pending: bool) -> (usize, [f64; 3]) {
    use std::arch::x86_64::*;
    let n4 = c.vel.len() / 4 * 4;
    let a = Flat::of(c);
    // lane l of register q holds element 4 q + l, of particle (4 q + l) / 3: four per-particle
    // values spread over the three registers as particles 0001, 1122, 2333
    let spread = |s: __m256d| {
        [
            _mm256_permute4x64_pd::<0b01_00_00_00>(s),
            _mm256_permute4x64_pd::<0b10_10_01_01>(s),
            _mm256_permute4x64_pd::<0b11_11_11_10>(s),
        ]
    };
    // and back: the squares' x, y and z of particles 0, 3, 2, 1 (the order does not matter for
    // a maximum, only that it is the same for the three components)
    let norm2 = |s: [__m256d; 3]| {
        // x: elements 0, 9, 6, 3; y: 1, 10, 7, 4; z: 2, 11, 8, 5
        let cx = _mm256_blend_pd::<0b0010>(_mm256_blend_pd::<0b0100>(s[0], s[1]), s[2]);
        let cy = _mm256_blend_pd::<0b1100>(
            _mm256_blend_pd::<0b0010>(
                _mm256_permute4x64_pd::<0b00_00_00_01>(s[0]),
                _mm256_permute4x64_pd::<0b00_00_10_00>(s[2]),
            ),
            _mm256_permute4x64_pd::<0b00_11_00_00>(s[1]),
        );
        let cz = _mm256_blend_pd::<0b1000>(
            _mm256_blend_pd::<0b0110>(
                _mm256_permute4x64_pd::<0b00_00_00_10>(s[0]),
                _mm256_permute4x64_pd::<0b00_00_11_00>(s[2]),
            ),
            _mm256_permute4x64_pd::<0b01_00_00_00>(s[1]),
        );
        _mm256_add_pd(_mm256_add_pd(cx, cy), cz)
    };
    let (hv, dtv, zero) = (_mm256_set1_pd(h), _mm256_set1_pd(dt), _mm256_setzero_pd());
    let (mut m_b, mut m_p, mut nan) = (zero, zero, zero);
    for k in (0..n4).step_by(4) {
        let sm = spread(_mm256_mul_pd(
            hv,
            _mm256_loadu_pd(c.inv_mass.as_ptr().add(k)),
        ));
        let si = spread(_mm256_mul_pd(
            hv,
            _mm256_loadu_pd(c.inv_inertia.as_ptr().add(k)),
        ));
        let mut sq_b = [zero; 3];
        let mut sq_p = [zero; 3];
        for q in 0..3 {
            [sq_b[q], sq_p[q]] = kick_drift(&a, 3 * k + 4 * q, sm[q], si[q], dtv, pending);
        }
        let d2_b = norm2(sq_b);
        nan = _mm256_or_pd(nan, _mm256_cmp_pd::<_CMP_UNORD_Q>(d2_b, d2_b));
        m_b = _mm256_max_pd(m_b, d2_b);
        m_p = _mm256_max_pd(m_p, norm2(sq_p));
    }
    let max4 = |m: __m256d| {
        let mut a = [0.0; 4];
        _mm256_storeu_pd(a.as_mut_ptr(), m);
        a.into_iter().fold(0.0, f64::max)
    };
    let nan = _mm256_movemask_pd(nan) != 0;
    (n4, [max4(m_b), max4(m_p), if nan { 1.0 } else { 0.0 }])
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::Rng;

    /// A chunk over velocities, spins, positions, forces, torques and the two references.
    fn chunk<'a>(a: &'a mut [Vec<Vec3>; 7], inv_m: &'a [f64], inv_i: &'a [f64]) -> Chunk<'a> {
        let [vel, omega, pos, force, torque, built, pruned] = a;
        Chunk {
            vel,
            omega,
            pos,
            force,
            torque,
            inv_mass: inv_m,
            inv_inertia: inv_i,
            pos_built: built,
            pos_pruned: pruned,
        }
    }

    #[test]
    fn every_instruction_set_gives_the_scalar_bits() {
        let mut rng = Rng::new(3);
        for n in [0usize, 1, 7, 8, 9, 40, 1023] {
            let mut r = |s: f64| (0..n).map(|_| s * rng.normal()).collect::<Vec<f64>>();
            let v3 = |a: Vec<f64>, b: Vec<f64>, c: Vec<f64>| -> Vec<Vec3> {
                (0..a.len()).map(|k| Vec3::new(a[k], b[k], c[k])).collect()
            };
            let arrays = [
                v3(r(1.0), r(1.0), r(1.0)),
                v3(r(1.0), r(1.0), r(1.0)),
                v3(r(10.0), r(10.0), r(10.0)),
                v3(r(1e3), r(1e3), r(1e3)),
                v3(r(1e3), r(1e3), r(1e3)),
                v3(r(10.0), r(10.0), r(10.0)),
                v3(r(10.0), r(10.0), r(10.0)),
            ];
            let inv: Vec<Vec<f64>> = (0..2)
                .map(|_| r(1.0).iter().map(|x| 1.0 + x.abs()).collect())
                .collect();
            for pending in [false, true] {
                let run = |isa: Isa| {
                    let mut a = arrays.clone();
                    let m = open_step(
                        isa,
                        &mut chunk(&mut a, &inv[0], &inv[1]),
                        1e-3,
                        2e-3,
                        pending,
                    );
                    let bits: Vec<u64> = a[..5]
                        .iter()
                        .flatten()
                        .flat_map(|x| x.to_array().map(f64::to_bits))
                        .collect();
                    (m.map(f64::to_bits), bits)
                };
                let want = run(Isa::Portable);
                if n > 0 {
                    assert!(want.0[0] != 0 && want.0[1] != 0);
                }
                for isa in Isa::available() {
                    assert_eq!(run(isa), want, "{isa:?} n {n} pending {pending}");
                }
            }
        }
    }

    #[test]
    fn a_nan_position_gives_infinity() {
        for at in [0usize, 5, 12] {
            let n = 16;
            let mut a: [Vec<Vec3>; 7] = std::array::from_fn(|_| vec![Vec3::ZERO; n]);
            a[0][at].y = f64::NAN;
            let ones = vec![1.0; n];
            for isa in Isa::available() {
                let mut b = a.clone();
                let mut c = chunk(&mut b, &ones, &ones);
                assert_eq!(open_step(isa, &mut c, 0.5, 1.0, false), [f64::INFINITY; 2]);
            }
        }
    }
}
