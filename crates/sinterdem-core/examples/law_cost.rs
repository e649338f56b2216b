//! Cost of one evaluation of the contact law (no simulation): `cargo run --release --example law_cost`.
#![allow(clippy::needless_range_loop)]
use sinterdem_core::contact::{luding, sphere_sphere, ContactHistory, RelativeMotion};
use sinterdem_core::material::ContactParams;
use sinterdem_core::Vec3;
use std::time::Instant;

mod common;

fn main() {
    for (name, m) in [("linear", common::linear()), ("luding", common::luding())] {
        let p = ContactParams::from(&m);
        let n = 4096;
        let mut hist = vec![ContactHistory::default(); n];
        let rs: Vec<Vec3> = (0..n)
            .map(|k| {
                let t = k as f64 * 0.37;
                Vec3::new(t.cos(), t.sin(), 0.1 * (t * 1.3).cos())
                    * (0.996 / (1.0 + 0.01f64).sqrt())
            })
            .collect();
        let mut acc = Vec3::ZERO;
        let t0 = Instant::now();
        let reps = 2000;
        for rep in 0..reps {
            for k in 0..n {
                let r = rs[k] * (1.0 + 1e-6 * (rep % 7) as f64);
                if let Some(g) = sphere_sphere(r, 0.5, 0.5) {
                    let mo = RelativeMotion {
                        v_i: Vec3::new(1e-3, 2e-3, 0.0),
                        v_j: Vec3::ZERO,
                        w_i: Vec3::new(0.0, 1e-3, 0.0),
                        w_j: Vec3::ZERO,
                    };
                    let c = luding(&g, &mo, &p, &mut hist[k], 2e-4);
                    acc += c.force + c.torque_i + c.torque_j;
                }
            }
        }
        let dt = t0.elapsed().as_secs_f64();
        println!(
            "{name}: {:.2} ns per pair evaluation ({acc:?})",
            dt / (reps * n) as f64 * 1e9
        );
        lanes_bench::bench(name, &p);
    }
}

mod lanes_bench {
    use sinterdem_core::contact::lanes::{run, Batch, Parts, LANES};
    use sinterdem_core::material::ContactParams;
    use sinterdem_core::simd::Isa;

    pub fn bench(name: &str, p: &ContactParams) {
        let n = 4096 / LANES;
        let mut bs = vec![Batch::default(); n];
        for (q, b) in bs.iter_mut().enumerate() {
            for l in 0..LANES {
                let t = (q * LANES + l) as f64 * 0.37;
                let r = [t.cos(), t.sin(), 0.1 * (t * 1.3).cos()];
                let s = 0.996 / (1.0f64 + 0.01).sqrt();
                for c in 0..3 {
                    b.r[c][l] = r[c] * s;
                }
                b.a_i[l] = 0.5;
                b.a_j[l] = 0.5;
                b.dv[0][l] = 1e-3;
                b.dv[1][l] = 2e-3;
                b.w_i[1][l] = 1e-3;
            }
        }
        let parts = Parts::of(p);
        for isa in Isa::available() {
            let t0 = std::time::Instant::now();
            let reps = 2000;
            for _ in 0..reps {
                for b in bs.iter_mut() {
                    run(isa, parts, b, p, 2e-4);
                    // the history carries to the next step, as in a run: without it every lane
                    // was a contact that forms, which the law without normal history leaves to
                    // the scalar law (the linear batches timed the scalar path)
                    b.hist = b.hist_out;
                }
            }
            let dt = t0.elapsed().as_secs_f64();
            println!(
                "{name} batch of {LANES}, {}: {:.2} ns per pair",
                isa.name(),
                dt / (reps * n * LANES) as f64 * 1e9
            );
        }
    }
}
