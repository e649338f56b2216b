//! Parallel helpers whose results do not depend on the number of threads: work is split into
//! disjoint index ranges, and reductions sum fixed-size chunks in a fixed order.
//!
//! Inside `Simulation::run` the helpers run on the simulation's [`Team`] (see there); elsewhere
//! (computes between runs) on rayon's pool.
use rayon::prelude::*;
use std::cell::{Cell, UnsafeCell};
use std::sync::atomic::{AtomicBool, AtomicU64, AtomicUsize, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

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
    if parallel && Team::with_current(|t| t.for_each_range(n, min_len, &f)) {
        return;
    }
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
    if parallel && nchunk > 1 && Team::current_is_set() {
        // every chunk's sum kept apart, then added in order: the serial fold's bits
        let mut parts = vec![zero; nchunk];
        let out = SyncPtr(parts.as_mut_ptr());
        // SAFETY: one chunk index per call
        for_each_index(nchunk, true, 1, |c| unsafe { *out.get().add(c) = chunk(c) });
        parts.into_iter().fold(zero, |a, b| a + b)
    } else if parallel && nchunk > 1 {
        let parts: Vec<T> = (0..nchunk).into_par_iter().map(chunk).collect();
        parts.into_iter().fold(zero, |a, b| a + b)
    } else {
        (0..nchunk).map(chunk).fold(zero, |a, b| a + b)
    }
}

/// Maximum of `f(i)` over 0..n (exact, so independent of the order).
pub fn max<F: Fn(usize) -> f64 + Sync + Send>(n: usize, parallel: bool, f: F) -> f64 {
    if parallel && Team::current_is_set() {
        return max_by_chunks(n, true, |r| [r.map(&f).fold(0.0, f64::max)])[0];
    }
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
    if parallel && nchunk > 1 && Team::current_is_set() {
        // each block of chunks keeps its maxima in its own slot (the maximum is exact, so any
        // grouping gives the same bits)
        let blocks = nchunk.min(MAX_BLOCKS);
        let mut slot = [[0.0; K]; MAX_BLOCKS];
        let out = SyncPtr(slot.as_mut_ptr());
        for_each_index(blocks, true, 1, |b| {
            let cs = b * nchunk / blocks..(b + 1) * nchunk / blocks;
            // SAFETY: one block index per call
            unsafe { *out.get().add(b) = cs.map(chunk).fold([0.0; K], max) };
        });
        return slot[..blocks].iter().copied().fold([0.0; K], max);
    }
    if parallel && nchunk > 1 {
        (0..nchunk)
            .into_par_iter()
            .map(chunk)
            .reduce(|| [0.0; K], max)
    } else {
        (0..nchunk).map(chunk).fold([0.0; K], max)
    }
}

/// The number of threads of the team the helpers use here, if there is one (and this is not
/// inside one of its loops).
pub fn team_threads() -> Option<usize> {
    let mut t = None;
    Team::with_current(|team| t = Some(team.threads()));
    t
}

/// Runs `f(k)` for k in 0..`team_threads()` on the current team, one call per thread, all at
/// once: a call may wait for another's progress (a call is run by the thread it belongs to or,
/// when that one has not claimed it, by a thread that has finished its own, so a call never
/// waits for one that nobody will start). False, and nothing run, without a team.
pub fn for_each_thread(f: &(dyn Fn(usize) + Sync)) -> bool {
    Team::with_current(|team| team.run(team.threads(), f))
}

/// Spins (then yields) until `ready()`; for waits of a few microseconds between threads.
pub fn spin_until(ready: impl FnMut() -> bool) {
    wait_until(ready, |_| std::thread::yield_now());
}

/// Cuts a ring of weighted items (the slabs of a periodic axis, or a row of them) into
/// `parts` runs of neighbours with about equal weight: `owner[i]` is the run of item i. Each
/// item goes to the run in which its middle falls, counted from the start that gives the
/// lightest heaviest run (a run may wrap past the last item). Depends on the weights only.
pub fn balanced_runs(weight: &[u32], parts: usize, owner: &mut Vec<u32>) {
    let n = weight.len();
    let parts = parts.max(1);
    let total = 2 * weight.iter().map(|&w| w as u64).sum::<u64>();
    let part_of = |before: u64, w: u32| {
        (((2 * before + w as u64) * parts as u64 / total.max(1)) as usize).min(parts - 1)
    };
    let mut best = (u64::MAX, 0);
    for start in 0..n {
        let mut load = [0u64; MAX_BLOCKS];
        let mut before = 0u64;
        for k in 0..n {
            let w = weight[(start + k) % n];
            load[part_of(before, w).min(MAX_BLOCKS - 1)] += w as u64;
            before += w as u64;
        }
        let heaviest = load.iter().copied().max().unwrap_or(0);
        if heaviest < best.0 {
            best = (heaviest, start);
        }
    }
    owner.clear();
    owner.resize(n, 0);
    let mut before = 0u64;
    for k in 0..n {
        let i = (best.1 + k) % n;
        owner[i] = part_of(before, weight[i]) as u32;
        before += weight[i] as u64;
    }
}

/// Calls `f` for the items of run `t` of a ring cut by `balanced_runs` (slabs coloured by
/// parity) in the order the force loop sums them: along the run, each colour-1 item after the
/// colour-0 item above it, so that about three layers are in use at a time. A colour-1 item
/// waits for both neighbours, so where the next run starts with one, this run's last item
/// (colour 0, which never waits) comes first: the next run's first item then waits for a
/// moment at its start, not for the end of this run (done late, the second thread of a team
/// of two spun 34 of the 283 ms of its force loops, 13 824 particles, 1000 steps; now 5-10;
/// the wall time was within this host's noise).
pub fn run_wavefront(owner: &[u32], t: u32, mut f: impl FnMut(usize)) {
    let n = owner.len();
    let first = (0..n).find(|&s| owner[s] == t && owner[(s + n - 1) % n] != t);
    let Some(start) = first.or_else(|| (n > 0 && owner.iter().all(|&o| o == t)).then_some(0))
    else {
        return;
    };
    let len = (0..n).take_while(|&k| owner[(start + k) % n] == t).count();
    let at = |k: usize| (start + k) % n;
    let odd = |k: usize| at(k) % 2 == 1;
    let last_first = len < n && !odd(len - 1) && odd(len);
    if last_first {
        f(at(len - 1));
    }
    for k in 0..len {
        if !odd(k) {
            if !(last_first && k == len - 1) {
                f(at(k));
            }
            if k >= 1 && odd(k - 1) {
                f(at(k - 1));
            }
        }
    }
    if odd(len - 1) {
        f(at(len - 1));
    }
}

/// The most blocks one parallel loop is cut into on a [`Team`].
const MAX_BLOCKS: usize = 64;

/// A fixed set of threads for the time step: `threads - 1` workers plus the calling thread.
///
/// A time step has two or more parallel loops of some 100 microseconds each (the opening pass,
/// the force loop, the list's prunes and rebuilds). Rayon's idle workers go to sleep on a futex and waking
/// them costs tens of microseconds on a virtual machine (the kernel's scheduler took 12 % of a
/// two-thread profile), so between the loops of a run the team's workers spin (and then yield)
/// on a counter instead, as OpenMP runtimes do, and sleep only after `SLEEP_AFTER` without work.
/// A loop's index range is cut into at most `MAX_BLOCKS` contiguous blocks, and the blocks
/// into one contiguous share per thread; thread t starts on its own share (the same z-range of the packing every step, so its
/// particles stay in its cache) and then takes what is left of the others', so a thread the
/// host has descheduled delays nobody for long. Which thread runs an index never changes the
/// result: the helpers above write disjoint indices or keep per-chunk results.
pub struct Team {
    shared: Arc<Shared>,
    workers: Vec<std::thread::JoinHandle<()>>,
}

impl std::fmt::Debug for Team {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "Team({} threads)", self.threads())
    }
}

/// Spin this long for the next loop (the serial parts of a step between two loops take a few
/// microseconds), then yield the core until `SLEEP_AFTER`, then sleep until woken. Short, for
/// when threads outnumber cores: two two-thread runs on two cores took 86 ns per
/// particle-step with 200 microseconds of spinning and 63-78 with 10 (alone, the same).
const SPIN_FOR: Duration = Duration::from_micros(10);
const SLEEP_AFTER: Duration = Duration::from_millis(20);

#[repr(align(128))]
struct Padded<T>(T);

static NOTHING: fn(usize) = |_| {};

/// A posted loop: `blocks` indices, each a call of `run`.
#[derive(Clone, Copy)]
struct Job {
    run: *const (dyn Fn(usize) + Sync),
    blocks: usize,
}

struct Shared {
    threads: usize,
    /// Bumped (Release) after `job` and the cursors are written: a worker that sees a new value
    /// (Acquire) reads them.
    epoch: Padded<AtomicU64>,
    done: Padded<AtomicUsize>,
    quit: AtomicBool,
    panicked: AtomicBool,
    job: UnsafeCell<Job>,
    /// Next unclaimed block of each thread's share.
    cursor: Vec<Padded<AtomicUsize>>,
    sleeping: Vec<Padded<AtomicBool>>,
}

// SAFETY: `job` is written only by the posting thread while no worker reads it (all workers
// have reported the previous job done), and published by the Release store of `epoch`.
unsafe impl Sync for Shared {}
unsafe impl Send for Shared {}

thread_local! {
    /// The team the helpers on this thread use (set by `Team::enter`), null when none.
    static CURRENT: Cell<*const Team> = const { Cell::new(std::ptr::null()) };
    /// Inside a team's loop: nested helper calls run serially on the thread that makes them.
    static IN_LOOP: Cell<bool> = const { Cell::new(false) };
}

/// Resets the current team when dropped (also on an early return or a panic); borrows the team,
/// so the team outlives it.
pub struct Entered<'a>(*const Team, std::marker::PhantomData<&'a Team>);

impl Drop for Entered<'_> {
    fn drop(&mut self) {
        CURRENT.with(|c| c.set(self.0));
    }
}

fn wait_until(mut ready: impl FnMut() -> bool, mut sleep: impl FnMut(&mut dyn FnMut() -> bool)) {
    let start = Instant::now();
    let mut spins = 0u32;
    while !ready() {
        spins = spins.wrapping_add(1);
        if !spins.is_multiple_of(64) {
            std::hint::spin_loop();
            continue;
        }
        let waited = start.elapsed();
        if waited < SPIN_FOR {
            std::hint::spin_loop();
        } else if waited < SLEEP_AFTER {
            std::thread::yield_now();
        } else {
            sleep(&mut ready);
        }
    }
}

impl Team {
    /// A team of `threads` (>= 2) threads: `threads - 1` are started here.
    pub fn new(threads: usize) -> std::io::Result<Team> {
        let threads = threads.max(1);
        let shared = Arc::new(Shared {
            threads,
            epoch: Padded(AtomicU64::new(0)),
            done: Padded(AtomicUsize::new(0)),
            quit: AtomicBool::new(false),
            panicked: AtomicBool::new(false),
            job: UnsafeCell::new(Job {
                run: &NOTHING as &(dyn Fn(usize) + Sync) as *const _,
                blocks: 0,
            }),
            cursor: (0..threads).map(|_| Padded(AtomicUsize::new(0))).collect(),
            sleeping: (0..threads)
                .map(|_| Padded(AtomicBool::new(false)))
                .collect(),
        });
        let mut workers = Vec::with_capacity(threads - 1);
        for w in 1..threads {
            let sh = Arc::clone(&shared);
            let h = std::thread::Builder::new()
                .name(format!("sinterdem-{w}"))
                .spawn(move || worker(&sh, w));
            match h {
                Ok(h) => workers.push(h),
                Err(e) => {
                    // stop the ones already started
                    drop(Team { shared, workers });
                    return Err(e);
                }
            }
        }
        Ok(Team { shared, workers })
    }

    pub fn threads(&self) -> usize {
        self.shared.threads
    }

    /// Makes this team the one the helpers use on the calling thread until the guard drops.
    pub fn enter(&self) -> Entered<'_> {
        Entered(
            CURRENT.with(|c| c.replace(self as *const Team)),
            std::marker::PhantomData,
        )
    }

    fn current_is_set() -> bool {
        !CURRENT.with(|c| c.get()).is_null() && !IN_LOOP.with(|l| l.get())
    }

    /// Runs `f` on the current team, if there is one and this is not already inside its loop.
    fn with_current(f: impl FnOnce(&Team)) -> bool {
        if !Self::current_is_set() {
            return false;
        }
        // SAFETY: `enter`'s guard clears the pointer before the team can be dropped
        let t = unsafe { &*CURRENT.with(|c| c.get()) };
        f(t);
        true
    }

    /// Calls `f(i)` for i in 0..n, cut into contiguous blocks of at least `min_len`.
    fn for_each_range(&self, n: usize, min_len: usize, f: &(dyn Fn(usize) + Sync)) {
        let blocks = n.div_ceil(min_len.max(1)).min(MAX_BLOCKS);
        let block = |b: usize| {
            for i in b * n / blocks..(b + 1) * n / blocks {
                f(i);
            }
        };
        self.run(blocks, &block);
    }

    /// Runs `run(b)` for every b in 0..blocks across the team and waits for all of them.
    fn run(&self, blocks: usize, run: &(dyn Fn(usize) + Sync)) {
        let sh = &*self.shared;
        let t = sh.threads;
        if t == 1 || blocks <= 1 {
            (0..blocks).for_each(run);
            return;
        }
        for (u, c) in sh.cursor.iter().enumerate() {
            c.0.store(u * blocks / t, Ordering::Relaxed);
        }
        // SAFETY: every worker has finished the previous job (see `done` below), so none reads
        // `job` now; the lifetime is erased because this call waits until the job is done.
        unsafe {
            *sh.job.get() = Job {
                run: std::mem::transmute::<
                    *const (dyn Fn(usize) + Sync + '_),
                    *const (dyn Fn(usize) + Sync + 'static),
                >(run as *const _),
                blocks,
            };
        }
        sh.done.0.store(0, Ordering::Relaxed);
        sh.epoch.0.fetch_add(1, Ordering::SeqCst);
        for w in 1..t {
            if sh.sleeping[w].0.load(Ordering::SeqCst) {
                self.workers[w - 1].thread().unpark();
            }
        }
        let own = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
            take_blocks(sh, 0, run, blocks)
        }));
        IN_LOOP.with(|l| l.set(false));
        wait_until(
            || sh.done.0.load(Ordering::Acquire) == t - 1,
            |_| std::thread::yield_now(),
        );
        if let Err(p) = own {
            std::panic::resume_unwind(p);
        }
        if sh.panicked.swap(false, Ordering::Relaxed) {
            panic!("a worker thread panicked in a parallel loop");
        }
    }
}

/// Thread `me` runs the blocks of its own share, then those left in the others'.
fn take_blocks(sh: &Shared, me: usize, run: &(dyn Fn(usize) + Sync), blocks: usize) {
    let t = sh.threads;
    IN_LOOP.with(|l| l.set(true));
    for k in 0..t {
        let u = (me + k) % t;
        let end = (u + 1) * blocks / t;
        loop {
            let b = sh.cursor[u].0.fetch_add(1, Ordering::Relaxed);
            if b >= end {
                break;
            }
            run(b);
        }
    }
    IN_LOOP.with(|l| l.set(false));
}

fn worker(sh: &Shared, me: usize) {
    let mut seen = 0u64;
    loop {
        wait_until(
            || sh.epoch.0.load(Ordering::Acquire) != seen || sh.quit.load(Ordering::Acquire),
            |ready| {
                sh.sleeping[me].0.store(true, Ordering::SeqCst);
                // with the poster's SeqCst epoch bump before it reads `sleeping`: either it sees
                // this worker asleep and unparks it, or this check sees the new job
                std::sync::atomic::fence(Ordering::SeqCst);
                if !ready() {
                    std::thread::park();
                }
                sh.sleeping[me].0.store(false, Ordering::SeqCst);
            },
        );
        if sh.quit.load(Ordering::Acquire) {
            return;
        }
        seen = sh.epoch.0.load(Ordering::Acquire);
        // SAFETY: published by the epoch's Release store; the poster waits for `done`
        let job = unsafe { *sh.job.get() };
        let r = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
            take_blocks(sh, me, unsafe { &*job.run }, job.blocks)
        }));
        if r.is_err() {
            IN_LOOP.with(|l| l.set(false));
            sh.panicked.store(true, Ordering::Relaxed);
        }
        sh.done.0.fetch_add(1, Ordering::Release);
    }
}

impl Drop for Team {
    fn drop(&mut self) {
        self.shared.quit.store(true, Ordering::SeqCst);
        for h in &self.workers {
            h.thread().unpark();
        }
        for h in self.workers.drain(..) {
            let _ = h.join();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_team_runs_every_index_once_and_reduces_like_one_thread() {
        let team = Team::new(3).unwrap();
        let n = 10_000;
        let serial_sum = sum(n, false, 0.0, |i| (i as f64).sqrt());
        let serial_max = max_by_chunks(n, false, |r| {
            [r.map(|i| (i % 977) as f64).fold(0.0, f64::max)]
        });
        let _in = team.enter();
        for _ in 0..50 {
            let hits: Vec<AtomicUsize> = (0..n).map(|_| AtomicUsize::new(0)).collect();
            for_each_index(n, true, 7, |i| {
                hits[i].fetch_add(1, Ordering::Relaxed);
            });
            assert!(hits.iter().all(|h| h.load(Ordering::Relaxed) == 1));
            assert_eq!(
                sum(n, true, 0.0, |i| (i as f64).sqrt()).to_bits(),
                serial_sum.to_bits()
            );
            let m = max_by_chunks(n, true, |r| {
                [r.map(|i| (i % 977) as f64).fold(0.0, f64::max)]
            });
            assert_eq!(m, serial_max);
        }
        // workers that went to sleep (no work for longer than SLEEP_AFTER) wake for the next
        for _ in 0..3 {
            std::thread::sleep(SLEEP_AFTER * 2);
            let c = AtomicUsize::new(0);
            for_each_index(300, true, 1, |_| {
                c.fetch_add(1, Ordering::Relaxed);
            });
            assert_eq!(c.load(Ordering::Relaxed), 300);
        }
        // nested helpers inside a loop run serially on their thread
        let total = AtomicUsize::new(0);
        for_each_index(8, true, 1, |_| {
            for_each_index(100, true, 1, |_| {
                total.fetch_add(1, Ordering::Relaxed);
            })
        });
        assert_eq!(total.load(Ordering::Relaxed), 800);
    }

    #[test]
    fn run_wavefront_visits_each_slab_of_a_run_once_colour_0_below_colour_1() {
        for (ns, parts) in [
            (10, 2),
            (10, 3),
            (11, 2),
            (7, 3),
            (4, 2),
            (1, 1),
            (6, 1),
            (3, 5),
        ] {
            let w: Vec<u32> = (0..ns).map(|s| 100 + (s * 37 % 11) as u32).collect();
            let mut owner = Vec::new();
            balanced_runs(&w, parts, &mut owner);
            let mut seen = vec![0; ns];
            for t in 0..parts as u32 {
                let mut order = Vec::new();
                run_wavefront(&owner, t, |s| order.push(s));
                for (k, &s) in order.iter().enumerate() {
                    assert_eq!(owner[s], t);
                    seen[s] += 1;
                    // a colour-1 slab comes after its run's colour-0 neighbours
                    if s % 2 == 1 {
                        for q in [(s + ns - 1) % ns, (s + 1) % ns] {
                            if owner[q] == t && q % 2 == 0 {
                                assert!(order[..k].contains(&q), "{ns} {parts}: {order:?}");
                            }
                        }
                    }
                }
            }
            assert!(seen.iter().all(|&c| c == 1), "{ns} {parts}: {seen:?}");
        }
    }

    #[test]
    fn balanced_runs_may_wrap_around() {
        // the 18 slabs of the 13 824-particle benchmark: cut at slab 9 the halves hold 26 520
        // and 24 440 pairs; slabs 1..10 hold exactly half
        let w = [
            3342, 2806, 2742, 2880, 3014, 2870, 2548, 3052, 3266, 2302, 2806, 2742, 2880, 3014,
            2870, 2548, 3052, 2226,
        ];
        let mut owner = Vec::new();
        balanced_runs(&w, 2, &mut owner);
        let load = |p: u32| {
            (0..18)
                .filter(|&i| owner[i] == p)
                .map(|i| w[i])
                .sum::<u32>()
        };
        assert_eq!((load(0), load(1)), (25480, 25480));
        // each part is one run of neighbours on the ring
        let changes = (0..18).filter(|&i| owner[i] != owner[(i + 1) % 18]).count();
        assert_eq!(changes, 2);
        // no weight: every item still has a part
        balanced_runs(&[0, 0, 0], 2, &mut owner);
        assert!(owner.iter().all(|&o| o < 2));
    }

    #[test]
    fn a_panic_in_a_loop_reaches_the_caller_and_the_team_goes_on() {
        let team = Team::new(2).unwrap();
        let _in = team.enter();
        let r = std::panic::catch_unwind(|| {
            for_each_index(64, true, 1, |i| assert!(i != 40, "index 40"));
        });
        assert!(r.is_err());
        let c = AtomicUsize::new(0);
        for_each_index(64, true, 1, |_| {
            c.fetch_add(1, Ordering::Relaxed);
        });
        assert_eq!(c.load(Ordering::Relaxed), 64);
    }
}
