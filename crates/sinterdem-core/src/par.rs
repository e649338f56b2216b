//! Parallel helpers whose results do not depend on the number of threads: work is split into
//! disjoint index ranges, and reductions sum fixed-size chunks in a fixed order.
use rayon::prelude::*;

/// A raw pointer that may be shared across threads, for writes to disjoint indices.
#[derive(Clone, Copy)]
pub struct SyncPtr<T>(pub *mut T);
unsafe impl<T> Send for SyncPtr<T> {}
unsafe impl<T> Sync for SyncPtr<T> {}
impl<T> SyncPtr<T> {
    #[inline(always)]
    pub fn get(self) -> *mut T {
        self.0
    }
}

/// Calls `f(i)` for i in 0..n, in parallel blocks of at least `min_len` when `parallel`.
#[inline]
pub fn for_each_index<F: Fn(usize) + Sync + Send>(n: usize, parallel: bool, min_len: usize, f: F) {
    if parallel {
        (0..n).into_par_iter().with_min_len(min_len).for_each(f);
    } else {
        (0..n).for_each(f);
    }
}

/// Size of the chunks that reductions sum serially before adding the chunk sums in order.
pub const REDUCE_CHUNK: usize = 1024;

/// Deterministic sum of `f(i)` over 0..n (same bits for any thread count).
pub fn sum<T, F>(n: usize, parallel: bool, zero: T, f: F) -> T
where
    T: Copy + Send + Sync + std::ops::Add<Output = T>,
    F: Fn(usize) -> T + Sync + Send,
{
    let nchunk = n.div_ceil(REDUCE_CHUNK);
    let chunk = |c: usize| {
        let mut s = zero;
        for i in c * REDUCE_CHUNK..((c + 1) * REDUCE_CHUNK).min(n) {
            s = s + f(i);
        }
        s
    };
    if parallel && nchunk > 1 {
        let parts: Vec<T> = (0..nchunk).into_par_iter().map(chunk).collect();
        parts.into_iter().fold(zero, |a, b| a + b)
    } else {
        (0..nchunk).map(chunk).fold(zero, |a, b| a + b)
    }
}

/// Maximum of `f(i)` over 0..n (exact, so independent of the order).
pub fn max<F: Fn(usize) -> f64 + Sync + Send>(n: usize, parallel: bool, f: F) -> f64 {
    if parallel {
        (0..n)
            .into_par_iter()
            .with_min_len(REDUCE_CHUNK)
            .map(f)
            .reduce(|| 0.0, f64::max)
    } else {
        (0..n).map(f).fold(0.0, f64::max)
    }
}

/// Element-wise maxima of `f(range)` over the chunks of 0..n (each call gets a disjoint range of
/// at most `REDUCE_CHUNK` indices, so its loop runs without a call per index).
pub fn max_by_chunks<const K: usize, F: Fn(std::ops::Range<usize>) -> [f64; K] + Sync + Send>(
    n: usize,
    parallel: bool,
    f: F,
) -> [f64; K] {
    let chunk = |c: usize| f(c * REDUCE_CHUNK..((c + 1) * REDUCE_CHUNK).min(n));
    let max = |a: [f64; K], b: [f64; K]| std::array::from_fn(|k| a[k].max(b[k]));
    let nchunk = n.div_ceil(REDUCE_CHUNK);
    if parallel && nchunk > 1 {
        (0..nchunk)
            .into_par_iter()
            .map(chunk)
            .reduce(|| [0.0; K], max)
    } else {
        (0..nchunk).map(chunk).fold([0.0; K], max)
    }
}
