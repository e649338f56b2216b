//! Batches of f64 lanes: AVX-512, AVX2 or plain arrays, chosen at run time.
//!
//! The contact kernel (`contact::lanes`) is written once against [`Lanes`] and compiled for each
//! instruction set inside a `#[target_feature]` function. Every operation here is the IEEE
//! operation the scalar code does (fused multiply-adds where the scalar law has `mul_add`, no
//! hardware reciprocal estimates; the 1/sqrt below is plain multiplications), so all three give
//! the same bits as each other and as the scalar law.
//!
//! Why our own few hundred lines rather than a SIMD crate: the kernel needs a fixed 32-lane batch on
//! every instruction set (the batch layout is the contact store's), stable Rust, and exactly the
//! scalar semantics of max, sign and comparisons with NaN; `std::simd` is not stable and the
//! crates we looked at vary their lane count with the instruction set.
use std::ops::{Add, Div, Mul, Neg, Sub};

/// Pairs per batch. An instruction set evaluates a batch `Lanes::W` lanes at a time: the law
/// on AVX-512 8 in one register and on AVX2 4 in one, plain code 16 (twice). The law is a
/// chain of dependent operations (1/sqrt, a division, a square root when a spring slips), so it
/// runs faster with several independent registers in flight, up to what the register file holds
/// without spilling.
pub const N: usize = 32;

/// First guess of 1/sqrt(x) for x > 0 from its bits (within 3.5 %); `rsqrt` refines it.
#[inline(always)]
pub fn rsqrt_seed(x: f64) -> f64 {
    f64::from_bits(RSQRT_MAGIC.wrapping_sub(x.to_bits() >> 1))
}
const RSQRT_MAGIC: u64 = 0x5FE6_EB50_C7B5_37A9;

/// 1/sqrt(x) for finite x > 0 to about one ulp: the seed and two fourth-order steps, plain
/// multiplications and fused multiply-adds, so every instruction set gives the same bits
/// (unlike hardware approximations) and no divider is needed (the divider limits the vector
/// law). Each step multiplies y by the series of (1 - r)^(-1/2) to r^3, r = 1 - x y^2: the
/// seed's 3.5 % (|r| < 0.07) becomes 7e-6, then about 1e-20, in five dependent operations per
/// step where Newton's method needs four steps of four.
/// 1/sqrt(0) is infinite, as it must be (coincident spheres have no normal: NaN follows).
#[inline(always)]
pub fn rsqrt(x: f64) -> f64 {
    let mut y = rsqrt_seed(x);
    for _ in 0..2 {
        let r = (-(x * y)).mul_add(y, 1.0);
        let p = r.mul_add(r.mul_add(5.0 / 16.0, 0.375), 0.5);
        y = (y * r).mul_add(p, y);
    }
    if x == 0.0 {
        f64::INFINITY
    } else {
        y
    }
}

/// `rsqrt` lane-wise, the same operations.
#[inline(always)]
pub fn rsqrt_lanes<S: Lanes>(x: S) -> S {
    let mut y = x.rsqrt_seed();
    for _ in 0..2 {
        let r = (-(x * y)).mul_add(y, S::splat(1.0));
        let p = r.mul_add(
            r.mul_add(S::splat(5.0 / 16.0), S::splat(0.375)),
            S::splat(0.5),
        );
        y = (y * r).mul_add(p, y);
    }
    S::select(x.eq(S::splat(0.0)), S::splat(f64::INFINITY), y)
}

/// A vector of N f64 with the operations the contact law needs.
pub trait Lanes:
    Copy
    + Add<Output = Self>
    + Sub<Output = Self>
    + Mul<Output = Self>
    + Div<Output = Self>
    + Neg<Output = Self>
{
    type Mask: Mask;
    /// Lanes in a value (a divisor of N).
    const W: usize;
    fn splat(x: f64) -> Self;
    /// a[0..W].
    fn load(a: &[f64]) -> Self;
    fn store(self, a: &mut [f64]);
    fn abs(self) -> Self;
    /// self * b + c with one rounding (`f64::mul_add`, lane-wise).
    fn mul_add(self, b: Self, c: Self) -> Self;
    /// x if x > 0, else +0 (also for NaN).
    fn max0(self) -> Self;
    /// +-1 with the sign bit of x (`1f64.copysign(x)`).
    fn sign_one(self) -> Self;
    /// The bit-level first guess of 1/sqrt(x) (`rsqrt_seed` below, lane-wise).
    fn rsqrt_seed(self) -> Self;
    /// The correctly rounded square root (IEEE 754: the same bits on every instruction set).
    fn sqrt(self) -> Self;
    fn lt(self, b: Self) -> Self::Mask;
    fn le(self, b: Self) -> Self::Mask;
    fn gt(self, b: Self) -> Self::Mask;
    fn ge(self, b: Self) -> Self::Mask;
    fn eq(self, b: Self) -> Self::Mask;
    /// a where m, else b.
    fn select(m: Self::Mask, a: Self, b: Self) -> Self;
    /// base[idx[l]] in lane l.
    ///
    /// # Safety
    /// Every base + idx[l] must be a readable f64.
    unsafe fn gather(base: *const f64, idx: &[i32]) -> Self;
    /// `gather` for indices that lie close together and rise within each register (the i
    /// side of a batch: a few consecutive rows): a register whose indices span fewer than 16
    /// elements is two plain loads and a permute, where the instruction set has one.
    ///
    /// # Safety
    /// As `gather`, and base + k must be readable for every k < `len`.
    #[inline(always)]
    unsafe fn gather_near(base: *const f64, idx: &[i32], len: usize) -> Self {
        let _ = len;
        Self::gather(base, idx)
    }
    /// The three components of the vectors stored at base + idx[l] (x, y, z consecutive):
    /// `gather` of each, where the instruction set has nothing shorter.
    ///
    /// # Safety
    /// Every base + idx[l] + c, c < 3, must be a readable f64.
    #[inline(always)]
    unsafe fn gather3(base: *const f64, idx: &[i32]) -> [Self; 3] {
        [
            Self::gather(base, idx),
            Self::gather(base.add(1), idx),
            Self::gather(base.add(2), idx),
        ]
    }
    /// `gather3` for the i side (`gather_near`'s indices).
    ///
    /// # Safety
    /// As `gather3`, and base + k must be readable for every k < `len`.
    #[inline(always)]
    unsafe fn gather3_near(base: *const f64, idx: &[i32], len: usize) -> [Self; 3] {
        [
            Self::gather_near(base, idx, len),
            Self::gather_near(base.add(1), idx, len - 1),
            Self::gather_near(base.add(2), idx, len - 2),
        ]
    }
}

pub trait Mask: Copy {
    const W: usize;
    fn and(self, b: Self) -> Self;
    fn or(self, b: Self) -> Self;
    fn not(self) -> Self;
    /// Lane l sets bit l.
    fn bits(self) -> u32;
    /// Lane l set where bit l is (bits from W on are ignored).
    fn from_bits(bits: u32) -> Self;
    #[inline(always)]
    fn all(self) -> bool {
        self.bits() == u32::MAX >> (32 - Self::W)
    }
    #[inline(always)]
    fn any(self) -> bool {
        self.bits() != 0
    }
}

// ---------------------------------------------------------------------------- portable

/// Lanes of the plain code.
const PW: usize = 16;

/// Plain arrays (any CPU); the compiler vectorises what it can.
#[derive(Clone, Copy, Debug)]
pub struct Portable([f64; PW]);
#[derive(Clone, Copy, Debug)]
pub struct PortableMask([bool; PW]);

macro_rules! lanewise {
    ($t:ident; $($v:ident),*; $e:expr) => {{
        let mut out = [Default::default(); PW];
        for i in 0..PW {
            $(let $v = $v.0[i];)*
            out[i] = $e;
        }
        $t(out)
    }};
}

macro_rules! portable_binop {
    ($tr:ident, $f:ident, $op:tt) => {
        impl $tr for Portable {
            type Output = Portable;
            #[inline(always)]
            fn $f(self, b: Portable) -> Portable {
                let a = self;
                lanewise!(Portable; a, b; a $op b)
            }
        }
    };
}
portable_binop!(Add, add, +);
portable_binop!(Sub, sub, -);
portable_binop!(Mul, mul, *);
portable_binop!(Div, div, /);
impl Neg for Portable {
    type Output = Portable;
    #[inline(always)]
    fn neg(self) -> Portable {
        let a = self;
        lanewise!(Portable; a; -a)
    }
}

impl Lanes for Portable {
    type Mask = PortableMask;
    const W: usize = PW;
    #[inline(always)]
    fn splat(x: f64) -> Self {
        Portable([x; PW])
    }
    #[inline(always)]
    fn load(a: &[f64]) -> Self {
        Portable(a[..PW].try_into().unwrap())
    }
    #[inline(always)]
    fn store(self, a: &mut [f64]) {
        a[..PW].copy_from_slice(&self.0);
    }
    #[inline(always)]
    fn abs(self) -> Self {
        let a = self;
        lanewise!(Portable; a; a.abs())
    }
    #[inline(always)]
    fn mul_add(self, b: Self, c: Self) -> Self {
        let a = self;
        lanewise!(Portable; a, b, c; a.mul_add(b, c))
    }
    #[inline(always)]
    fn max0(self) -> Self {
        let a = self;
        lanewise!(Portable; a; if a > 0.0 { a } else { 0.0 })
    }
    #[inline(always)]
    fn sign_one(self) -> Self {
        let a = self;
        lanewise!(Portable; a; 1f64.copysign(a))
    }
    #[inline(always)]
    fn rsqrt_seed(self) -> Self {
        let a = self;
        lanewise!(Portable; a; rsqrt_seed(a))
    }
    #[inline(always)]
    fn sqrt(self) -> Self {
        let a = self;
        lanewise!(Portable; a; a.sqrt())
    }
    #[inline(always)]
    fn lt(self, b: Self) -> PortableMask {
        let a = self;
        lanewise!(PortableMask; a, b; a < b)
    }
    #[inline(always)]
    fn le(self, b: Self) -> PortableMask {
        let a = self;
        lanewise!(PortableMask; a, b; a <= b)
    }
    #[inline(always)]
    fn gt(self, b: Self) -> PortableMask {
        let a = self;
        lanewise!(PortableMask; a, b; a > b)
    }
    #[inline(always)]
    fn ge(self, b: Self) -> PortableMask {
        let a = self;
        lanewise!(PortableMask; a, b; a >= b)
    }
    #[inline(always)]
    fn eq(self, b: Self) -> PortableMask {
        let a = self;
        lanewise!(PortableMask; a, b; a == b)
    }
    #[inline(always)]
    fn select(m: PortableMask, a: Self, b: Self) -> Self {
        lanewise!(Portable; m, a, b; if m { a } else { b })
    }
    #[inline(always)]
    unsafe fn gather(base: *const f64, idx: &[i32]) -> Self {
        Portable(std::array::from_fn(|l| *base.add(idx[l] as usize)))
    }
}

impl Mask for PortableMask {
    const W: usize = PW;
    #[inline(always)]
    fn and(self, b: Self) -> Self {
        let a = self;
        lanewise!(PortableMask; a, b; a & b)
    }
    #[inline(always)]
    fn or(self, b: Self) -> Self {
        let a = self;
        lanewise!(PortableMask; a, b; a | b)
    }
    #[inline(always)]
    fn not(self) -> Self {
        let a = self;
        lanewise!(PortableMask; a; !a)
    }
    #[inline(always)]
    fn from_bits(bits: u32) -> Self {
        PortableMask(std::array::from_fn(|i| (bits >> i) & 1 != 0))
    }
    #[inline(always)]
    fn bits(self) -> u32 {
        let mut m = 0;
        for i in 0..PW {
            m |= (self.0[i] as u32) << i;
        }
        m
    }
}

// ---------------------------------------------------------------------------- x86-64

#[cfg(target_arch = "x86_64")]
pub use x86::{Avx2, Avx512};

#[cfg(target_arch = "x86_64")]
mod x86 {
    //! SAFETY (whole module): these types are only used inside functions compiled with
    //! `#[target_feature(enable = ...)]` for their instruction set, which are only called after
    //! run-time detection found it (`Isa::detect`), so every intrinsic here runs on a CPU that
    //! has it. A batch spans several registers: their operations are independent, which keeps
    //! the core busy while one register's chain (1/sqrt's steps) waits.
    use super::{Lanes, Mask, RSQRT_MAGIC};
    use std::arch::x86_64::*;
    use std::ops::{Add, Div, Mul, Neg, Sub};

    /// Registers per value of AVX2: one, 4 lanes (a batch's 32 lanes in eight passes). AVX2
    /// has 16 registers; with 4 per value (16 lanes at once) the law's vectors lived on the
    /// stack and a time step took about twice as long (AMD Zen 3, 13 824 particles: 334-405
    /// against 153-176 ns per particle-step linear, 497-544 against 277-331 the full law; two
    /// per value 199-235 and 409-511). AVX-512 has twice the registers, and its register count
    /// per value is a parameter: `Avx512<R>` has 8 R lanes.
    const R256: usize = 1;

    /// Applies an intrinsic to each register (or pair of registers). Plain loops, not
    /// closures: a closure is not inlined into the `#[target_feature]` caller, and an
    /// intrinsic called out of line costs more than it computes.
    macro_rules! each {
        ($ty:ident, $n:expr; $a:expr; |$x:ident| $e:expr) => {{
            let a = $a;
            // SAFETY: all-zero bits are a valid value of every register and mask type
            let mut out = unsafe { std::mem::zeroed::<[_; $n]>() };
            for r in 0..$n {
                let $x = a[r];
                out[r] = $e;
            }
            $ty(out)
        }};
        ($ty:ident, $n:expr; $a:expr, $b:expr; |$x:ident, $y:ident| $e:expr) => {{
            let (a, b) = ($a, $b);
            let mut out = unsafe { std::mem::zeroed::<[_; $n]>() };
            for r in 0..$n {
                let ($x, $y) = (a[r], b[r]);
                out[r] = $e;
            }
            $ty(out)
        }};
    }

    #[derive(Clone, Copy, Debug)]
    pub struct Avx512<const R: usize>([__m512d; R]);
    #[derive(Clone, Copy, Debug)]
    pub struct Mask512<const R: usize>([__mmask8; R]);

    macro_rules! avx512_binop {
        ($tr:ident, $f:ident, $intr:ident) => {
            impl<const R: usize> $tr for Avx512<R> {
                type Output = Self;
                #[inline(always)]
                fn $f(self, b: Self) -> Self {
                    each!(Avx512, R; self.0, b.0; |x, y| unsafe { $intr(x, y) })
                }
            }
        };
    }
    avx512_binop!(Add, add, _mm512_add_pd);
    avx512_binop!(Sub, sub, _mm512_sub_pd);
    avx512_binop!(Mul, mul, _mm512_mul_pd);
    avx512_binop!(Div, div, _mm512_div_pd);
    impl<const R: usize> Neg for Avx512<R> {
        type Output = Self;
        #[inline(always)]
        fn neg(self) -> Self {
            each!(Avx512, R; self.0; |x| unsafe {
                let sign = _mm512_set1_epi64(i64::MIN);
                _mm512_castsi512_pd(_mm512_xor_epi64(_mm512_castpd_si512(x), sign))
            })
        }
    }

    impl<const R: usize> Mask for Mask512<R> {
        const W: usize = 8 * R;
        #[inline(always)]
        fn and(self, b: Self) -> Self {
            each!(Mask512, R; self.0, b.0; |x, y| x & y)
        }
        #[inline(always)]
        fn or(self, b: Self) -> Self {
            each!(Mask512, R; self.0, b.0; |x, y| x | y)
        }
        #[inline(always)]
        fn not(self) -> Self {
            each!(Mask512, R; self.0; |x| !x)
        }
        #[inline(always)]
        fn bits(self) -> u32 {
            let mut m = 0;
            for r in 0..R {
                m |= (self.0[r] as u32) << (8 * r);
            }
            m
        }
        #[inline(always)]
        fn from_bits(bits: u32) -> Self {
            Mask512(std::array::from_fn(|r| (bits >> (8 * r)) as __mmask8))
        }
    }

    macro_rules! avx512_cmp {
        ($f:ident, $imm:ident) => {
            #[inline(always)]
            fn $f(self, b: Self) -> Mask512<R> {
                each!(Mask512, R; self.0, b.0; |x, y| unsafe {
                    _mm512_cmp_pd_mask::<$imm>(x, y)
                })
            }
        };
    }

    impl<const R: usize> Lanes for Avx512<R> {
        type Mask = Mask512<R>;
        const W: usize = 8 * R;
        #[inline(always)]
        fn splat(x: f64) -> Self {
            Avx512([unsafe { _mm512_set1_pd(x) }; R])
        }
        #[inline(always)]
        fn load(a: &[f64]) -> Self {
            let a = &a[..8 * R];
            let mut out = unsafe { std::mem::zeroed::<[__m512d; R]>() };
            for r in 0..R {
                out[r] = unsafe { _mm512_loadu_pd(a.as_ptr().add(8 * r)) };
            }
            Avx512(out)
        }
        #[inline(always)]
        fn store(self, a: &mut [f64]) {
            let a = &mut a[..8 * R];
            for r in 0..R {
                unsafe { _mm512_storeu_pd(a.as_mut_ptr().add(8 * r), self.0[r]) }
            }
        }
        #[inline(always)]
        fn abs(self) -> Self {
            each!(Avx512, R; self.0; |x| unsafe { _mm512_abs_pd(x) })
        }
        #[inline(always)]
        fn mul_add(self, b: Self, c: Self) -> Self {
            let mut out = unsafe { std::mem::zeroed::<[__m512d; R]>() };
            for r in 0..R {
                out[r] = unsafe { _mm512_fmadd_pd(self.0[r], b.0[r], c.0[r]) };
            }
            Avx512(out)
        }
        #[inline(always)]
        fn max0(self) -> Self {
            // vmaxpd returns the second operand unless the first is greater: x > 0 ? x : 0
            each!(Avx512, R; self.0; |x| unsafe { _mm512_max_pd(x, _mm512_setzero_pd()) })
        }
        #[inline(always)]
        fn sign_one(self) -> Self {
            each!(Avx512, R; self.0; |x| unsafe {
                let sign = _mm512_set1_epi64(i64::MIN);
                let one = _mm512_castpd_si512(_mm512_set1_pd(1.0));
                let s = _mm512_and_epi64(_mm512_castpd_si512(x), sign);
                _mm512_castsi512_pd(_mm512_or_epi64(s, one))
            })
        }
        #[inline(always)]
        fn sqrt(self) -> Self {
            each!(Avx512, R; self.0; |x| unsafe { _mm512_sqrt_pd(x) })
        }
        #[inline(always)]
        fn rsqrt_seed(self) -> Self {
            each!(Avx512, R; self.0; |x| unsafe {
                let half = _mm512_srli_epi64::<1>(_mm512_castpd_si512(x));
                let magic = _mm512_set1_epi64(RSQRT_MAGIC as i64);
                _mm512_castsi512_pd(_mm512_sub_epi64(magic, half))
            })
        }
        avx512_cmp!(lt, _CMP_LT_OQ);
        avx512_cmp!(le, _CMP_LE_OQ);
        avx512_cmp!(gt, _CMP_GT_OQ);
        avx512_cmp!(ge, _CMP_GE_OQ);
        avx512_cmp!(eq, _CMP_EQ_OQ);
        #[inline(always)]
        fn select(m: Mask512<R>, a: Self, b: Self) -> Self {
            // blend takes the second operand where the mask bit is set
            let mut out = unsafe { std::mem::zeroed::<[__m512d; R]>() };
            for r in 0..R {
                out[r] = unsafe { _mm512_mask_blend_pd(m.0[r], b.0[r], a.0[r]) };
            }
            Avx512(out)
        }
        #[inline(always)]
        unsafe fn gather(base: *const f64, idx: &[i32]) -> Self {
            let idx = &idx[..8 * R];
            let mut out = std::mem::zeroed::<[__m512d; R]>();
            for r in 0..R {
                let vi = _mm256_loadu_si256(idx.as_ptr().add(8 * r) as *const __m256i);
                out[r] = _mm512_i32gather_pd::<8>(vi, base);
            }
            Avx512(out)
        }
        #[inline(always)]
        unsafe fn gather3(base: *const f64, idx: &[i32]) -> [Self; 3] {
            let idx = &idx[..8 * R];
            let mut out = std::mem::zeroed::<[[__m512d; R]; 3]>();
            for r in 0..R {
                let k = &idx[8 * r..8 * r + 8];
                macro_rules! q {
                    ($l:expr) => {
                        _mm_loadu_pd(base.add(k[$l] as usize))
                    };
                }
                // x and y of lanes 0 2 4 6 and of 1 3 5 7 as 16-byte loads, then unpacked, as
                // on AVX2: the hardware gather is microcoded on Zen 4/5 (13 824 linear, Zen 5:
                // 35-43 ns against 37-69 with three gathers). insertf64x4 is AVX512F;
                // insertf64x2 would need DQ, and macros, not closures, keep it all inline.
                macro_rules! two {
                    ($a:expr, $b:expr) => {
                        _mm256_insertf128_pd::<1>(_mm256_castpd128_pd256(q!($a)), q!($b))
                    };
                }
                let a = _mm512_insertf64x4::<1>(_mm512_castpd256_pd512(two!(0, 2)), two!(4, 6));
                let b = _mm512_insertf64x4::<1>(_mm512_castpd256_pd512(two!(1, 3)), two!(5, 7));
                out[0][r] = _mm512_unpacklo_pd(a, b);
                out[1][r] = _mm512_unpackhi_pd(a, b);
            }
            [
                Avx512(out[0]),
                Avx512(out[1]),
                Self::gather_scalar(base.add(2), idx),
            ]
        }
        #[inline(always)]
        unsafe fn gather_near(base: *const f64, idx: &[i32], len: usize) -> Self {
            let mut out = std::mem::zeroed::<[__m512d; R]>();
            for r in 0..R {
                let vi = _mm256_loadu_si256(idx.as_ptr().add(8 * r) as *const __m256i);
                let (lo, hi) = (idx[8 * r], idx[8 * r + 7]);
                out[r] = if hi - lo < 16 && lo as usize + 16 <= len {
                    // the 16 elements from lo; lane l takes element idx[l] - lo of the two
                    let (a, b) = (base.add(lo as usize), base.add(lo as usize + 8));
                    let off =
                        _mm512_sub_epi64(_mm512_cvtepi32_epi64(vi), _mm512_set1_epi64(lo as i64));
                    _mm512_permutex2var_pd(_mm512_loadu_pd(a), off, _mm512_loadu_pd(b))
                } else {
                    _mm512_i32gather_pd::<8>(vi, base)
                };
            }
            Avx512(out)
        }
    }

    impl<const R: usize> Avx512<R> {
        /// `gather` by eight scalar loads: z in `gather3`, faster there than the instruction.
        #[inline(always)]
        unsafe fn gather_scalar(base: *const f64, idx: &[i32]) -> Self {
            let idx = &idx[..8 * R];
            let mut out = std::mem::zeroed::<[__m512d; R]>();
            for r in 0..R {
                let (lo, hi) = (load4(base, &idx[8 * r..]), load4(base, &idx[8 * r + 4..]));
                out[r] = _mm512_insertf64x4::<1>(_mm512_castpd256_pd512(lo), hi);
            }
            Avx512(out)
        }
    }

    /// base[k[0]], .., base[k[3]] by four scalar loads, not `vgatherdpd`, which AMD's Zen cores
    /// run as microcode (Zen 3, 13 824 particles: 0.76 of the wall time, alternating runs).
    /// Called only from code compiled for AVX, into which it is inlined.
    #[inline(always)]
    unsafe fn load4(base: *const f64, k: &[i32]) -> __m256d {
        let k = &k[..4];
        let lo = _mm_loadh_pd(
            _mm_load_sd(base.add(k[0] as usize)),
            base.add(k[1] as usize),
        );
        let hi = _mm_loadh_pd(
            _mm_load_sd(base.add(k[2] as usize)),
            base.add(k[3] as usize),
        );
        _mm256_insertf128_pd::<1>(_mm256_castpd128_pd256(lo), hi)
    }

    /// AVX2 registers of 4 lanes.
    #[derive(Clone, Copy, Debug)]
    pub struct Avx2([__m256d; R256]);
    /// All-ones or all-zero lanes, as AVX2 compares give them.
    #[derive(Clone, Copy, Debug)]
    pub struct Mask256([__m256d; R256]);

    macro_rules! avx2_binop {
        ($tr:ident, $f:ident, $intr:ident) => {
            impl $tr for Avx2 {
                type Output = Avx2;
                #[inline(always)]
                fn $f(self, b: Avx2) -> Avx2 {
                    each!(Avx2, R256; self.0, b.0; |x, y| unsafe { $intr(x, y) })
                }
            }
        };
    }
    avx2_binop!(Add, add, _mm256_add_pd);
    avx2_binop!(Sub, sub, _mm256_sub_pd);
    avx2_binop!(Mul, mul, _mm256_mul_pd);
    avx2_binop!(Div, div, _mm256_div_pd);
    impl Neg for Avx2 {
        type Output = Avx2;
        #[inline(always)]
        fn neg(self) -> Avx2 {
            each!(Avx2, R256; self.0; |x| unsafe { _mm256_xor_pd(x, _mm256_set1_pd(-0.0)) })
        }
    }

    impl Mask for Mask256 {
        const W: usize = 4 * R256;
        #[inline(always)]
        fn and(self, b: Self) -> Self {
            each!(Mask256, R256; self.0, b.0; |x, y| unsafe { _mm256_and_pd(x, y) })
        }
        #[inline(always)]
        fn or(self, b: Self) -> Self {
            each!(Mask256, R256; self.0, b.0; |x, y| unsafe { _mm256_or_pd(x, y) })
        }
        #[inline(always)]
        fn not(self) -> Self {
            each!(Mask256, R256; self.0; |x| unsafe {
                _mm256_xor_pd(x, _mm256_castsi256_pd(_mm256_set1_epi64x(-1)))
            })
        }
        #[inline(always)]
        fn bits(self) -> u32 {
            let mut m = 0;
            for r in 0..R256 {
                m |= (unsafe { _mm256_movemask_pd(self.0[r]) } as u32) << (4 * r);
            }
            m
        }
        #[inline(always)]
        fn from_bits(bits: u32) -> Self {
            // lane l: all ones where bit l is set, as a compare gives it
            Mask256(std::array::from_fn(|r| unsafe {
                let lane = _mm256_setr_epi64x(1, 2, 4, 8);
                let b = _mm256_set1_epi64x(((bits >> (4 * r)) & 0xf) as i64);
                _mm256_castsi256_pd(_mm256_cmpeq_epi64(_mm256_and_si256(b, lane), lane))
            }))
        }
    }

    macro_rules! avx2_cmp {
        ($f:ident, $imm:ident) => {
            #[inline(always)]
            fn $f(self, b: Self) -> Mask256 {
                each!(Mask256, R256; self.0, b.0; |x, y| unsafe { _mm256_cmp_pd::<$imm>(x, y) })
            }
        };
    }

    impl Lanes for Avx2 {
        type Mask = Mask256;
        const W: usize = 4 * R256;
        #[inline(always)]
        fn splat(x: f64) -> Self {
            Avx2([unsafe { _mm256_set1_pd(x) }; R256])
        }
        #[inline(always)]
        fn load(a: &[f64]) -> Self {
            let a = &a[..4 * R256];
            let mut out = unsafe { std::mem::zeroed::<[__m256d; R256]>() };
            for r in 0..R256 {
                out[r] = unsafe { _mm256_loadu_pd(a.as_ptr().add(4 * r)) };
            }
            Avx2(out)
        }
        #[inline(always)]
        fn store(self, a: &mut [f64]) {
            let a = &mut a[..4 * R256];
            for r in 0..R256 {
                unsafe { _mm256_storeu_pd(a.as_mut_ptr().add(4 * r), self.0[r]) }
            }
        }
        #[inline(always)]
        fn abs(self) -> Self {
            each!(Avx2, R256; self.0; |x| unsafe { _mm256_andnot_pd(_mm256_set1_pd(-0.0), x) })
        }
        #[inline(always)]
        fn mul_add(self, b: Self, c: Self) -> Self {
            let mut out = unsafe { std::mem::zeroed::<[__m256d; R256]>() };
            for r in 0..R256 {
                out[r] = unsafe { _mm256_fmadd_pd(self.0[r], b.0[r], c.0[r]) };
            }
            Avx2(out)
        }
        #[inline(always)]
        fn max0(self) -> Self {
            each!(Avx2, R256; self.0; |x| unsafe { _mm256_max_pd(x, _mm256_setzero_pd()) })
        }
        #[inline(always)]
        fn sign_one(self) -> Self {
            each!(Avx2, R256; self.0; |x| unsafe {
                _mm256_or_pd(_mm256_and_pd(x, _mm256_set1_pd(-0.0)), _mm256_set1_pd(1.0))
            })
        }
        #[inline(always)]
        fn sqrt(self) -> Self {
            each!(Avx2, R256; self.0; |x| unsafe { _mm256_sqrt_pd(x) })
        }
        #[inline(always)]
        fn rsqrt_seed(self) -> Self {
            each!(Avx2, R256; self.0; |x| unsafe {
                let half = _mm256_srli_epi64::<1>(_mm256_castpd_si256(x));
                _mm256_castsi256_pd(_mm256_sub_epi64(
                    _mm256_set1_epi64x(RSQRT_MAGIC as i64),
                    half,
                ))
            })
        }
        avx2_cmp!(lt, _CMP_LT_OQ);
        avx2_cmp!(le, _CMP_LE_OQ);
        avx2_cmp!(gt, _CMP_GT_OQ);
        avx2_cmp!(ge, _CMP_GE_OQ);
        avx2_cmp!(eq, _CMP_EQ_OQ);
        #[inline(always)]
        fn select(m: Mask256, a: Self, b: Self) -> Self {
            // blendv takes the second operand where the mask's sign bit is set
            let mut out = unsafe { std::mem::zeroed::<[__m256d; R256]>() };
            for r in 0..R256 {
                out[r] = unsafe { _mm256_blendv_pd(b.0[r], a.0[r], m.0[r]) };
            }
            Avx2(out)
        }
        #[inline(always)]
        unsafe fn gather(base: *const f64, idx: &[i32]) -> Self {
            let idx = &idx[..4 * R256];
            let mut out = std::mem::zeroed::<[__m256d; R256]>();
            for r in 0..R256 {
                out[r] = load4(base, &idx[4 * r..]);
            }
            Avx2(out)
        }
        #[inline(always)]
        unsafe fn gather3(base: *const f64, idx: &[i32]) -> [Self; 3] {
            let idx = &idx[..4 * R256];
            let mut out = std::mem::zeroed::<[[__m256d; R256]; 3]>();
            // x and y of lanes 0 and 2, and of 1 and 3, as two 16-byte loads each, then
            // unpacked: 8 instructions for what two gathers did in 10
            for r in 0..R256 {
                let k = &idx[4 * r..4 * r + 4];
                let (p0, p1) = (base.add(k[0] as usize), base.add(k[1] as usize));
                let (p2, p3) = (base.add(k[2] as usize), base.add(k[3] as usize));
                let a = _mm256_insertf128_pd::<1>(
                    _mm256_castpd128_pd256(_mm_loadu_pd(p0)),
                    _mm_loadu_pd(p2),
                );
                let b = _mm256_insertf128_pd::<1>(
                    _mm256_castpd128_pd256(_mm_loadu_pd(p1)),
                    _mm_loadu_pd(p3),
                );
                out[0][r] = _mm256_unpacklo_pd(a, b);
                out[1][r] = _mm256_unpackhi_pd(a, b);
            }
            let z = Self::gather(base.add(2), idx);
            [Avx2(out[0]), Avx2(out[1]), z]
        }
        #[inline(always)]
        unsafe fn gather3_near(base: *const f64, idx: &[i32], len: usize) -> [Self; 3] {
            let _ = len;
            Self::gather3(base, idx)
        }
    }
}

/// The instruction set the kernels run with.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Isa {
    Portable,
    #[cfg(target_arch = "x86_64")]
    Avx2,
    #[cfg(target_arch = "x86_64")]
    Avx512,
}

impl Isa {
    /// The best this CPU has; `SINTERDEM_SIMD=portable|avx2|avx512` picks a lesser one (tests
    /// and benchmarks compare them). A name this CPU cannot run, or no name at all, gives the
    /// best, with a warning on stderr (once), so a typo in a benchmark does not pass unseen.
    pub fn detect() -> Isa {
        let want = std::env::var("SINTERDEM_SIMD").unwrap_or_default();
        let want = want.trim().to_ascii_lowercase();
        let avail = Self::available();
        let best = *avail.last().expect("portable is always available");
        if want.is_empty() {
            return best;
        }
        if let Some(&i) = avail.iter().find(|i| i.name() == want) {
            return i;
        }
        static WARNED: std::sync::Once = std::sync::Once::new();
        WARNED.call_once(|| {
            let names: Vec<&str> = avail.iter().map(|i| i.name()).collect();
            eprintln!(
                "sinterdem: SINTERDEM_SIMD = {want:?} is not an instruction set this CPU runs \
                 (allowed: {}); using {}",
                names.join(", "),
                best.name()
            );
        });
        best
    }

    /// Every instruction set this CPU can run, from the plainest.
    pub fn available() -> Vec<Isa> {
        #[allow(unused_mut)]
        let mut v = vec![Isa::Portable];
        #[cfg(target_arch = "x86_64")]
        {
            if std::is_x86_feature_detected!("avx2") && std::is_x86_feature_detected!("fma") {
                v.push(Isa::Avx2);
            }
            // (every AVX-512 CPU has AVX2 and FMA; code for AVX-512 may call the AVX2 code)
            if std::is_x86_feature_detected!("avx512f")
                && std::is_x86_feature_detected!("avx2")
                && std::is_x86_feature_detected!("fma")
            {
                v.push(Isa::Avx512);
            }
        }
        v
    }

    pub fn name(self) -> &'static str {
        match self {
            Isa::Portable => "portable",
            #[cfg(target_arch = "x86_64")]
            Isa::Avx2 => "avx2",
            #[cfg(target_arch = "x86_64")]
            Isa::Avx512 => "avx512",
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rsqrt_is_within_one_and_a_half_ulp_over_the_whole_range() {
        let mut worst = 0.0f64;
        let mut x = 1e-300f64;
        while x < 1e300 {
            for f in [1.0f64, 1.37, 2.0, 2.9, 3.999] {
                let v = x * f;
                let exact = 1.0 / v.sqrt();
                let err = ((rsqrt(v) - exact) / exact).abs() / f64::EPSILON;
                worst = worst.max(err);
            }
            x *= 7.3;
        }
        // densely over two octaves (the seed's error repeats with period 4 in x)
        for k in 0..200_000 {
            let v = 1.0 + 3.0 * (k as f64 + 0.5) / 200_000.0;
            let exact = 1.0 / v.sqrt();
            worst = worst.max(((rsqrt(v) - exact) / exact).abs() / f64::EPSILON);
        }
        // 1.17 measured: the last step's rounding, as for a correctly rounded division
        assert!(worst <= 1.5, "{worst} ulp");
    }

    #[test]
    fn lanes_give_the_scalar_bits() {
        let xs: [f64; N] = std::array::from_fn(|l| if l == 3 { 0.0 } else { 0.3 + 1.7 * l as f64 });
        for isa in Isa::available() {
            let mut out = [0.0; N];
            match isa {
                Isa::Portable => {
                    for o in (0..N).step_by(Portable::W) {
                        rsqrt_lanes(Portable::load(&xs[o..])).store(&mut out[o..])
                    }
                }
                #[cfg(target_arch = "x86_64")]
                Isa::Avx2 => unsafe { avx2_rsqrt(&xs, &mut out) },
                #[cfg(target_arch = "x86_64")]
                Isa::Avx512 => unsafe { avx512_rsqrt(&xs, &mut out) },
            }
            for l in 0..N {
                assert_eq!(out[l].to_bits(), rsqrt(xs[l]).to_bits(), "{isa:?} lane {l}");
            }
        }
    }

    #[test]
    fn near_gathers_equal_gathers() {
        // rising indices whose registers span less than, exactly, and more than the 16-element
        // window, close to the end of the array (where the window would read past it)
        let data: Vec<f64> = (0..100).map(|k| 1.0 + k as f64 * 0.25).collect();
        let mut rng = crate::rng::Rng::new(3);
        for case in 0..2000 {
            let span = [4, 15, 16, 40][case % 4];
            let lo = (rng.uniform() * (100 - span) as f64) as i32;
            let mut idx: [i32; N] =
                std::array::from_fn(|_| lo + (rng.uniform() * span as f64) as i32);
            idx.sort();
            let len = data.len();
            for isa in Isa::available() {
                let mut out = [0.0; N];
                match isa {
                    Isa::Portable => unsafe {
                        for o in (0..N).step_by(Portable::W) {
                            Portable::gather_near(data.as_ptr(), &idx[o..], len)
                                .store(&mut out[o..])
                        }
                    },
                    #[cfg(target_arch = "x86_64")]
                    Isa::Avx2 => unsafe { avx2_near(&data, &idx, &mut out) },
                    #[cfg(target_arch = "x86_64")]
                    Isa::Avx512 => unsafe { avx512_near(&data, &idx, &mut out) },
                }
                for l in 0..N {
                    assert_eq!(out[l], data[idx[l] as usize], "{isa:?} lane {l} {idx:?}");
                }
            }
        }
    }

    #[test]
    fn gather3_gives_the_three_components() {
        // vectors of three stored as x y z, indices in any order, the last vector included
        let data: Vec<f64> = (0..3 * 50).map(|k| 1.0 + k as f64 * 0.25).collect();
        let mut rng = crate::rng::Rng::new(5);
        for case in 0..500 {
            let idx: [i32; N] = std::array::from_fn(|l| {
                if l == case % N {
                    3 * 49
                } else {
                    3 * (rng.uniform() * 50.0) as i32
                }
            });
            for isa in Isa::available() {
                let mut out = [[0.0; N]; 3];
                match isa {
                    Isa::Portable => unsafe { gather3_lanes::<Portable>(&data, &idx, &mut out) },
                    #[cfg(target_arch = "x86_64")]
                    Isa::Avx2 => unsafe { avx2_gather3(&data, &idx, &mut out) },
                    #[cfg(target_arch = "x86_64")]
                    Isa::Avx512 => unsafe { avx512_gather3(&data, &idx, &mut out) },
                }
                for c in 0..3 {
                    for l in 0..N {
                        let want = data[idx[l] as usize + c];
                        assert_eq!(out[c][l], want, "{isa:?} component {c} lane {l}");
                    }
                }
            }
        }
    }

    #[inline(always)]
    unsafe fn gather3_lanes<V: Lanes>(d: &[f64], idx: &[i32; N], out: &mut [[f64; N]; 3]) {
        for o in (0..N).step_by(V::W) {
            let v = V::gather3(d.as_ptr(), &idx[o..]);
            for c in 0..3 {
                v[c].store(&mut out[c][o..]);
            }
        }
    }
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2,fma")]
    unsafe fn avx2_gather3(d: &[f64], idx: &[i32; N], out: &mut [[f64; N]; 3]) {
        gather3_lanes::<Avx2>(d, idx, out)
    }
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx512f")]
    unsafe fn avx512_gather3(d: &[f64], idx: &[i32; N], out: &mut [[f64; N]; 3]) {
        gather3_lanes::<Avx512<4>>(d, idx, out)
    }

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2,fma")]
    unsafe fn avx2_near(d: &[f64], idx: &[i32; N], out: &mut [f64; N]) {
        for o in (0..N).step_by(Avx2::W) {
            Avx2::gather_near(d.as_ptr(), &idx[o..], d.len()).store(&mut out[o..])
        }
    }
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx512f")]
    unsafe fn avx512_near(d: &[f64], idx: &[i32; N], out: &mut [f64; N]) {
        for o in (0..N).step_by(Avx512::<4>::W) {
            Avx512::<4>::gather_near(d.as_ptr(), &idx[o..], d.len()).store(&mut out[o..])
        }
    }

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2,fma")]
    unsafe fn avx2_rsqrt(x: &[f64; N], out: &mut [f64; N]) {
        for o in (0..N).step_by(Avx2::W) {
            rsqrt_lanes(Avx2::load(&x[o..])).store(&mut out[o..])
        }
    }
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx512f")]
    unsafe fn avx512_rsqrt(x: &[f64; N], out: &mut [f64; N]) {
        for o in (0..N).step_by(Avx512::<4>::W) {
            rsqrt_lanes(Avx512::<4>::load(&x[o..])).store(&mut out[o..])
        }
    }
}
