//! The dense-periodic benchmark without Python, for profiling the time step:
//! `cargo run --release --example dense -- PACK TILE STEPS linear|luding THREADS`.
use sinterdem_core::{Simulation, Vec3};

mod common;
use std::time::Instant;

fn main() {
    let a: Vec<String> = std::env::args().collect();
    let path = a.get(1).map_or("tests/data/pack_1728.txt", |s| s.as_str());
    let tile: usize = a.get(2).map_or(1, |s| s.parse().unwrap());
    let steps: u64 = a.get(3).map_or(1000, |s| s.parse().unwrap());
    let luding = a.get(4).is_some_and(|s| s == "luding");
    let threads: usize = a.get(5).map_or(1, |s| s.parse().unwrap());
    let text = std::fs::read_to_string(path).expect("packing file");
    let mut lines = text.lines().skip(1);
    let head: Vec<f64> = lines
        .next()
        .unwrap()
        .split_whitespace()
        .map(|x| x.parse().unwrap())
        .collect();
    let box0 = head[1];
    let rows: Vec<[f64; 4]> = lines
        .filter(|l| !l.trim().is_empty())
        .map(|l| {
            let v: Vec<f64> = l.split_whitespace().map(|x| x.parse().unwrap()).collect();
            [v[0], v[1], v[2], v[3]]
        })
        .collect();
    let (mut pos, mut rad) = (Vec::new(), Vec::new());
    for i in 0..tile {
        for j in 0..tile {
            for k in 0..tile {
                for r in &rows {
                    let s = Vec3::new(i as f64, j as f64, k as f64) * box0;
                    pos.push(Vec3::new(r[0], r[1], r[2]) + s);
                    rad.push(r[3]);
                }
            }
        }
    }
    let l = box0 * tile as f64;
    let mut sim = Simulation::new(Vec3::ZERO, Vec3::new(l, l, l), [true; 3], 2e-4, 1).unwrap();
    let m = if luding {
        common::luding()
    } else {
        common::linear()
    };
    sim.add_species(m).unwrap();
    let mut rng = sinterdem_core::rng::Rng::new(7);
    let vel: Vec<Vec3> = (0..pos.len())
        .map(|_| Vec3::new(rng.normal(), rng.normal(), rng.normal()) * 0.01)
        .collect();
    let sp = vec![0u32; pos.len()];
    sim.add_particles(&pos, &rad, &sp, Some(&vel)).unwrap();
    sim.skin = 0.1;
    // SINTERDEM_PRUNE_SKIN: the force loop's list reach (Simulation::prune_skin), for probes
    if let Ok(v) = std::env::var("SINTERDEM_PRUNE_SKIN") {
        sim.prune_skin = v.parse().expect("SINTERDEM_PRUNE_SKIN: a number");
    }
    // SINTERDEM_PARALLEL_MIN: Simulation::parallel_min_particles, for probes
    if let Ok(v) = std::env::var("SINTERDEM_PARALLEL_MIN") {
        sim.parallel_min_particles = v.parse().expect("SINTERDEM_PARALLEL_MIN: an integer");
    }
    // SINTERDEM_STRAIN_RATE: an isotropic deformation of the box (1/s), for probes
    if let Ok(v) = std::env::var("SINTERDEM_STRAIN_RATE") {
        let e: f64 = v.parse().expect("SINTERDEM_STRAIN_RATE: a number");
        sim.set_strain_rate(Vec3::new(e, e, e)).unwrap();
    }
    // SINTERDEM_SHEAR_RATE: simple shear dv_x/dz of the box (1/s), for probes
    if let Ok(v) = std::env::var("SINTERDEM_SHEAR_RATE") {
        let g: f64 = v.parse().expect("SINTERDEM_SHEAR_RATE: a number");
        sim.set_shear_rate([0.0, g, 0.0]).unwrap();
    }
    sim.set_threads(threads).unwrap();
    sim.prepare().unwrap();
    let t0 = Instant::now();
    sim.run(steps).unwrap();
    let dt = t0.elapsed().as_secs_f64();
    let n = pos.len();
    let ke: f64 = (0..n)
        .map(|i| 0.5 * sim.particles.mass[i] * sim.particles.vel[i].norm2())
        .sum();
    println!(
        "N={n} pairs={} candidates={} ns/particle-step={:.1} rebuilds={} prunes={} ke={ke:.10e}",
        sim.pairs.len(),
        sim.candidates.len(),
        dt / (n as f64 * steps as f64) * 1e9,
        sim.rebuilds,
        sim.prunes
    );
}
