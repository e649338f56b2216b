//! How fast this core runs scalar code right after 256-bit and 512-bit fused multiply-adds,
//! and how many scattered stores it retires: `cargo run --release -p sinterdem-core --example
//! clock`.
//!
//! Some Intel CPUs (Skylake-SP among them) lower a core's clock while it runs 512-bit
//! floating-point work and for a while after, so the AVX-512 contact law (and possibly the code
//! around it) runs at a lower clock than a scalar peer such as LAMMPS. A chain of dependent scalar additions runs at one addition per
//! add latency, so its rate measures the clock; the ratios between the three states need no
//! knowledge of that latency. Not a test: a diagnostic for reading benchmark ratios.

use std::time::Instant;

/// Dependent scalar additions per nanosecond.
fn chain(n: u64) -> f64 {
    let (mut x, y) = (1.0f64, std::hint::black_box(1e-16));
    let t = Instant::now();
    for _ in 0..n {
        // without fast-math the compiler keeps every addition, in order
        x += y;
    }
    std::hint::black_box(x);
    n as f64 / t.elapsed().as_secs_f64() / 1e9
}

#[cfg(target_arch = "x86_64")]
mod wide {
    use std::arch::x86_64::*;

    /// Eight independent chains of 512-bit fused multiply-adds, n steps each.
    #[target_feature(enable = "avx512f")]
    pub unsafe fn zmm(n: u64) -> f64 {
        let (a, b) = (_mm512_set1_pd(1.0), _mm512_set1_pd(1e-9));
        let mut c = [a; 8];
        for _ in 0..n {
            for v in c.iter_mut() {
                *v = _mm512_fmadd_pd(*v, a, b);
            }
        }
        // (a loop, not a closure: closures are not compiled for this function's features)
        let mut s = 0.0;
        for v in c {
            s += _mm512_reduce_add_pd(v);
        }
        s
    }

    /// The same with 256-bit registers.
    #[target_feature(enable = "avx2,fma")]
    pub unsafe fn ymm(n: u64) -> f64 {
        let (a, b) = (_mm256_set1_pd(1.0), _mm256_set1_pd(1e-9));
        let mut c = [a; 8];
        for _ in 0..n {
            for v in c.iter_mut() {
                *v = _mm256_fmadd_pd(*v, a, b);
            }
        }
        let mut w = [0.0; 4];
        let mut s = 0.0;
        for v in c {
            _mm256_storeu_pd(w.as_mut_ptr(), v);
            s += w.iter().sum::<f64>();
        }
        s
    }
}

/// Scalar additions per ns in short stretches right after bursts of `burst` (about 0.1 ms
/// each), and the burst's fused multiply-add instructions per ns.
fn after(burst: impl Fn(u64) -> f64) -> (f64, f64) {
    let (rounds, chain_n, burst_n) = (200, 100_000, 20_000);
    let (mut t_chain, mut t_burst) = (0.0, 0.0);
    for _ in 0..rounds {
        let t = Instant::now();
        std::hint::black_box(burst(burst_n));
        t_burst += t.elapsed().as_secs_f64();
        t_chain += chain_n as f64 / chain(chain_n) / 1e9;
    }
    let adds = (rounds * chain_n) as f64;
    let fmas = (rounds * burst_n * 8) as f64;
    (adds / t_chain / 1e9, fmas / t_burst / 1e9)
}

/// Stores per ns at scattered places of an L1-resident array, as plain stores and as
/// three-double read-modify-writes (the pattern of the sums into contact partners, whose
/// cost on the Skylake-SP guest of 2026-12-20 was a third of the step). A core that retires
/// one store a cycle gives about its clock in GHz for the first.
fn scattered_stores(rounds: usize) -> (f64, f64) {
    let places: Vec<usize> = (0..4096).map(|k| (k * 389 + (k >> 3) * 97) % 512).collect();
    let mut a = vec![0.0f64; 3 * 512]; // 12 KB
    let t = Instant::now();
    for r in 0..rounds {
        let x = r as f64;
        for &i in &places {
            a[3 * i] = x;
        }
        std::hint::black_box(&mut a);
    }
    let plain = (rounds * places.len()) as f64 / t.elapsed().as_secs_f64() / 1e9;
    let t = Instant::now();
    for _ in 0..rounds {
        for &i in &places {
            let p = &mut a[3 * i..3 * i + 3];
            p[0] += 1.0;
            p[1] -= 0.5;
            p[2] += 0.25;
        }
        std::hint::black_box(&mut a);
    }
    let rmw = (rounds * places.len() * 3) as f64 / t.elapsed().as_secs_f64() / 1e9;
    (plain, rmw)
}

fn main() {
    for _ in 0..3 {
        let (plain, rmw) = scattered_stores(5_000);
        let adds = chain(20_000_000);
        println!(
            "scattered stores per ns: plain {plain:.2}, in three-double read-modify-writes \
             {rmw:.2} ({:.2} and {:.2} per dependent scalar addition, {adds:.3} per ns)",
            plain / adds,
            rmw / adds
        );
    }
    #[cfg(target_arch = "x86_64")]
    {
        let (avx2, avx512) = (
            is_x86_feature_detected!("avx2") && is_x86_feature_detected!("fma"),
            is_x86_feature_detected!("avx512f"),
        );
        for _ in 0..3 {
            let alone = chain(20_000_000);
            print!("scalar additions per ns: alone {alone:.3}");
            if avx2 {
                // SAFETY: the CPU has AVX2 and FMA (checked above)
                let (c, f) = after(|n| unsafe { wide::ymm(n) });
                print!(
                    "; after 256-bit FMAs {c:.3} ({:.2} of alone; {f:.2} FMAs per ns)",
                    c / alone
                );
            }
            if avx512 {
                // SAFETY: the CPU has AVX-512F (checked above)
                let (c, f) = after(|n| unsafe { wide::zmm(n) });
                print!(
                    "; after 512-bit FMAs {c:.3} ({:.2} of alone; {f:.2} FMAs per ns)",
                    c / alone
                );
            }
            println!();
        }
    }
    #[cfg(not(target_arch = "x86_64"))]
    println!(
        "scalar additions per ns: {:.3} (no wider units probed here)",
        chain(20_000_000)
    );
}
