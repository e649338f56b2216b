//! Integration tests of the core's public API: the contact set against a brute-force search,
//! bit-identical results for any thread count, exact restarts, contact history carried over
//! when the pair list changes which particle holds a pair, and the Coulomb limit in tension.
//!
//! References: an O(N^2) minimum-image overlap check written here (spec "Geometry": a contact
//! exists while a_i + a_j - |r_ij| > 0; a wall: a_i - distance > 0), the straight-through run
//! (restart and thread contracts), Galilean invariance (a translated pair against one at rest),
//! and the spec's f_C = max(0, f_n + kc delta) (Luding 2008).
use sinterdem_core::boundary::{Displacement, Servo, WallMotion};
use sinterdem_core::contact::{
    luding, ContactGeometry, ContactHistory, NormalState, RelativeMotion,
};
use sinterdem_core::healing::{heal, HealSelector};
use sinterdem_core::io::restart;
use sinterdem_core::material::{ContactParams, CoulombLimit, Material};
use sinterdem_core::measure;
use sinterdem_core::neighbor::pairs::PairEntry;
use sinterdem_core::neighbor::PairList;
use sinterdem_core::rng::Rng;
use sinterdem_core::simd::Isa;
use sinterdem_core::{Simulation, Vec3};
use std::collections::BTreeSet;

mod common;
use common::material;

/// `material` without plastic limit and with the |f_n| Coulomb limit: a normal force without
/// history (kc acts nowhere; contacts get it when they form); with rolling and torsion, or
/// with sliding alone (the shared benchmark's linear contact).
fn elastic(sliding_only: bool) -> Material {
    let m = Material {
        k2: 1.0e4,
        coulomb: CoulombLimit::AbsNormalForce,
        ..material()
    };
    if sliding_only {
        Material {
            k_r: 0.0,
            gamma_r: 0.0,
            k_o: 0.0,
            gamma_o: 0.0,
            ..m
        }
    } else {
        m
    }
}

/// A jittered lattice of polydisperse spheres with random velocities and spins; walls (the
/// upper one moving in, or a servo) on the bounded axes.
fn gas(
    periodic: [bool; 3],
    l: [f64; 3],
    spacing: f64,
    r: (f64, f64),
    v: f64,
    seed: u64,
    servo: bool,
) -> Simulation {
    let mut rng = Rng::new(seed);
    let mut sim = Simulation::new(Vec3::ZERO, Vec3::from_array(l), periodic, 1.0e-4, seed).unwrap();
    sim.add_species(material()).unwrap();
    let mut pos = Vec::new();
    let n: Vec<usize> = (0..3)
        .map(|k| {
            let span = if periodic[k] { l[k] } else { l[k] - spacing };
            (span / spacing).floor() as usize
        })
        .collect();
    for ix in 0..n[0] {
        for iy in 0..n[1] {
            for iz in 0..n[2] {
                let mut p = [0.0; 3];
                for (k, &i) in [ix, iy, iz].iter().enumerate() {
                    let span = if periodic[k] { l[k] } else { l[k] - spacing };
                    let off = if periodic[k] { 0.0 } else { 0.5 * spacing };
                    p[k] =
                        off + (i as f64 + 0.5) * span / n[k] as f64 + 0.02 * (rng.uniform() - 0.5);
                }
                pos.push(Vec3::from_array(p));
            }
        }
    }
    let radius: Vec<f64> = pos
        .iter()
        .map(|_| r.0 + (r.1 - r.0) * rng.uniform())
        .collect();
    let vel: Vec<Vec3> = pos
        .iter()
        .map(|_| Vec3::new(rng.normal(), rng.normal(), rng.normal()) * v)
        .collect();
    let species = vec![0u32; pos.len()];
    sim.add_particles(&pos, &radius, &species, Some(&vel))
        .unwrap();
    for w in sim.particles.omega.iter_mut() {
        *w = Vec3::new(rng.normal(), rng.normal(), rng.normal()) * v;
    }
    for k in 0..3 {
        if !periodic[k] {
            let mut e = [0.0; 3];
            e[k] = 1.0;
            let e = Vec3::from_array(e);
            sim.add_wall(e, Vec3::ZERO, WallMotion::Fixed, material())
                .unwrap();
            let motion = if servo {
                WallMotion::Servo(Servo {
                    target: 20.0,
                    start: 0.0,
                    ramp_time: 0.05,
                    gain: 1.0e-3,
                    max_speed: 0.5,
                })
            } else {
                WallMotion::Prescribed(Displacement::Linear { velocity: 0.3 })
            };
            sim.add_wall(-e, e * l[k], motion, material()).unwrap();
        }
    }
    sim
}

/// Particle pairs (id, id) and wall contacts (id, wall index).
type ContactSet = (BTreeSet<(u64, u64)>, BTreeSet<(u64, usize)>);

fn brute_force(sim: &Simulation) -> ContactSet {
    let p = &sim.particles;
    let d = &sim.domain;
    let mut pairs = BTreeSet::new();
    for i in 0..p.len() {
        for j in i + 1..p.len() {
            let mut r = [0.0; 3];
            for (k, rk) in r.iter_mut().enumerate() {
                let l = d.hi.get(k) - d.lo.get(k);
                let x = p.pos[i].get(k) - p.pos[j].get(k);
                *rk = if d.periodic[k] {
                    x - l * (x / l).round()
                } else {
                    x
                };
            }
            let s = p.radius[i] + p.radius[j];
            if r[0] * r[0] + r[1] * r[1] + r[2] * r[2] < s * s {
                let (a, b) = (p.id[i], p.id[j]);
                pairs.insert((a.min(b), a.max(b)));
            }
        }
    }
    let mut walls = BTreeSet::new();
    for (w, wall) in sim.walls.iter().enumerate() {
        for i in 0..p.len() {
            if p.radius[i] - (p.pos[i] - wall.point()).dot(wall.normal) > 0.0 {
                walls.insert((p.id[i], w));
            }
        }
    }
    (pairs, walls)
}

fn engine_set(sim: &Simulation) -> ContactSet {
    let id = &sim.particles.id;
    let mut pairs = BTreeSet::new();
    let mut walls = BTreeSet::new();
    for c in measure::contacts(sim) {
        let a = id[c.i as usize];
        if c.is_wall {
            walls.insert((a, (u32::MAX - c.j) as usize));
        } else {
            let b = id[c.j as usize];
            pairs.insert((a.min(b), a.max(b)));
        }
    }
    (pairs, walls)
}

#[test]
fn contact_set_equals_brute_force_over_many_rebuilds() {
    for (periodic, l) in [
        ([true, true, true], [7.3, 2.73, 7.3]),
        ([true, true, false], [6.4, 4.6, 6.0]),
        ([false, true, false], [5.5, 6.4, 5.5]),
        ([false, false, false], [5.5, 5.5, 5.5]),
    ] {
        let mut sim = gas(periodic, l, 0.91, (0.25, 0.45), 3.0, 5, false);
        let steps = 3000u64;
        sim.growth_rate = (1.3f64).ln() / (steps as f64 * sim.dt);
        let (mut np, mut nw) = (0usize, 0usize);
        for _ in 0..steps / 37 {
            sim.run(37).unwrap();
            let (bp, bw) = brute_force(&sim);
            let (ep, ew) = engine_set(&sim);
            assert_eq!(ep, bp, "{periodic:?} step {}", sim.step);
            assert_eq!(ew, bw, "{periodic:?} step {}", sim.step);
            np += bp.len();
            nw += bw.len();
        }
        assert!(sim.rebuilds > 40, "{}", sim.rebuilds);
        assert!(np > 1000, "{np}");
        assert!(periodic.iter().all(|&p| p) || nw > 100, "{nw}");
    }
}

fn assert_bits_equal(a: &Simulation, b: &Simulation) {
    let (pa, pb) = (&a.particles, &b.particles);
    assert_eq!(pa.id, pb.id);
    let bits = |v: &[Vec3]| {
        v.iter()
            .flat_map(|x| x.to_array().map(f64::to_bits))
            .collect::<Vec<u64>>()
    };
    for (name, x, y) in [
        ("pos", &pa.pos, &pb.pos),
        ("vel", &pa.vel, &pb.vel),
        ("omega", &pa.omega, &pb.omega),
        ("force", &pa.force, &pb.force),
        ("torque", &pa.torque, &pb.torque),
    ] {
        assert!(bits(x) == bits(y), "{name} differs");
    }
    assert_eq!(measure::contacts(a), measure::contacts(b));
    assert_eq!(a.walls, b.walls);
    assert_eq!(
        (a.step, a.time.to_bits(), a.rebuilds),
        (b.step, b.time.to_bits(), b.rebuilds)
    );
}

/// A dense polydisperse lattice (overlaps of a few per cent), periodic in x and y, between
/// walls in z (one a servo), in a box of l x l x (l + 0.5).
fn walled_lattice(l: f64, seed: u64) -> Simulation {
    let mut sim = gas(
        [true, true, false],
        [l, l, l + 0.5],
        0.98,
        (0.48, 0.52),
        0.3,
        seed,
        true,
    );
    sim.skin = 0.03;
    sim
}

#[test]
fn thread_count_does_not_change_a_bit() {
    // a dense polydisperse lattice (overlaps of a few per cent) between walls, one a servo
    let run = |threads: usize| {
        let mut sim = walled_lattice(12.0, 9);
        sim.set_threads(threads).unwrap();
        // the parallel loops themselves, not the serial path of small systems
        sim.parallel_min_particles = 0;
        sim.run(1500).unwrap();
        sim
    };
    let a = run(1);
    assert!(a.particles.len() > 1500);
    assert!(a.rebuilds > 5);
    assert!(a.walls[1].speed != 0.0);
    for threads in [2, 3] {
        assert_bits_equal(&a, &run(threads));
    }
}

#[test]
fn pruning_the_list_does_not_change_a_bit() {
    // the force loop's list keeps the Verlet list's pairs within prune_skin of touching; what it
    // drops is out of contact until the next prune, so the trajectory must be the unpruned
    // one's whatever the reach: off (the skin), automatic, and so small that it prunes almost
    // every step, with growing radii, walls (one moving in) and two threads
    let run = |prune_skin: f64, threads: usize| {
        let mut sim = gas(
            [true, true, false],
            [6.4, 4.6, 6.0],
            0.91,
            (0.3, 0.45),
            1.0,
            8,
            false,
        );
        sim.growth_rate = (1.2f64).ln() / (1200.0 * sim.dt);
        sim.skin = 0.05;
        sim.prune_skin = prune_skin;
        sim.set_threads(threads).unwrap();
        sim.parallel_min_particles = 0;
        sim.run(1200).unwrap();
        sim
    };
    let off = run(0.05, 1);
    assert_eq!(off.prunes, off.rebuilds);
    assert!(off.rebuilds > 5, "{}", off.rebuilds);
    let auto = run(0.0, 1);
    assert!(
        auto.prunes > auto.rebuilds,
        "{} {}",
        auto.prunes,
        auto.rebuilds
    );
    assert_bits_equal(&off, &auto);
    for threads in [1, 2] {
        let tiny = run(1e-4, threads);
        assert!(tiny.prunes > 600, "{}", tiny.prunes);
        assert!(tiny.pairs.len() < off.pairs.len());
        assert_bits_equal(&off, &tiny);
    }
}

#[test]
fn run_equals_single_steps_bit_for_bit() {
    // `run` fuses each step's closing half kick with the next step's opening one; a servo wall
    // and rebuilds in between, and a last step that must end with its half kick
    let make = || walled_lattice(9.0, 5);
    let mut a = make();
    a.run(400).unwrap();
    let mut b = make();
    for _ in 0..400 {
        b.step_once().unwrap();
    }
    assert!(a.rebuilds > 2);
    assert_bits_equal(&a, &b);
}

/// A fully periodic gas of pair material `m` (ten slabs along z) on an instruction set and
/// threads.
fn periodic_box(m: Material, isa: Isa, threads: usize) -> Simulation {
    let mut sim = gas(
        [true; 3],
        [11.0, 10.0, 13.0],
        0.97,
        (0.47, 0.53),
        0.4,
        21,
        false,
    );
    sim.set_pair_material(0, 0, m).unwrap();
    sim.skin = 0.03;
    sim.set_isa(isa).unwrap();
    sim.set_threads(threads).unwrap();
    // the parallel loops themselves, not the serial path of small systems
    sim.parallel_min_particles = 0;
    sim
}

#[test]
fn instruction_set_and_threads_do_not_change_a_bit_in_a_periodic_box() {
    // fully periodic: the slab colouring wraps around (an even number of slabs); every
    // instruction set the CPU has (SINTERDEM_SIMD aside) must give the portable code's bits
    let run = |isa: Isa, threads: usize| {
        let mut sim = periodic_box(material(), isa, threads);
        sim.run(800).unwrap();
        sim
    };
    let a = run(Isa::Portable, 1);
    assert!(a.rebuilds > 3);
    assert!(
        a.pairs.slab_start.len() > 9,
        "slabs {:?}",
        a.pairs.slab_start
    );
    for isa in Isa::available() {
        for threads in [1, 2] {
            assert_bits_equal(&a, &run(isa, threads));
        }
    }
    // three threads on ten slabs, runs of three or four: the colour-1 slabs at the ends of a
    // run wait for slabs of a neighbouring thread (the wrap-around included)
    let slabs = a.pairs.slab_start.len() - 1;
    assert_eq!(slabs, 10);
    assert_bits_equal(&a, &run(Isa::detect(), 3));
}

#[test]
fn kc_from_the_material_gives_the_bits_of_each_contacts_kc() {
    // Without healing every contact holds its material's kc and the vector law takes it from
    // the material (fewer loads and stores); reading each contact's kc, as after a heal, must
    // give the same bits, with contacts forming and breaking, before and after a heal (which
    // switches the law to each contact's kc), for every instruction set
    let run = |isa: Isa, always: bool| {
        let mut sim = periodic_box(material(), isa, 1);
        sim.kc_per_contact_always = always;
        sim.run(400).unwrap();
        let before = sim.kc_per_contact();
        let healed = heal(&mut sim, 3.0e3, HealSelector::NearTensileLimit(0.0), false).unwrap();
        assert!(healed > 0);
        assert!(sim.kc_per_contact());
        sim.run(400).unwrap();
        (sim, before)
    };
    for isa in Isa::available() {
        let (a, a_before) = run(isa, true);
        let (b, b_before) = run(isa, false);
        assert!(a_before && !b_before, "{isa:?}");
        assert!(a.rebuilds > 3);
        assert_bits_equal(&a, &b);
        let (ha, hb) = (&a.pairs.hist, &b.pairs.hist);
        assert!(ha == hb, "{isa:?}: the contact history differs");
    }
}

#[test]
fn pair_forces_of_the_computes_are_the_time_steps() {
    // computes recompute a pair's force from the state after the step (the step stores none);
    // the sum over a particle's pairs and walls must give the force the integrator used
    let mut sim = gas(
        [true, true, false],
        [9.0, 9.0, 9.5],
        0.98,
        (0.48, 0.52),
        0.3,
        5,
        true,
    );
    sim.skin = 0.03;
    sim.run(300).unwrap();
    assert_pair_forces_are_the_steps(&sim);
}

/// The computes' pair forces (and the walls') summed per particle give the force the
/// integrator used, to rounding.
fn assert_pair_forces_are_the_steps(sim: &Simulation) {
    let n = sim.particles.len();
    let mut sum = vec![Vec3::ZERO; n];
    for i in 0..n {
        for k in sim.pairs.row(i) {
            if let Some((_, f)) = measure::pair_force(sim, i, k) {
                sum[i] += f;
                sum[sim.pairs.entry[k].j as usize] -= f;
            }
        }
    }
    for l in &sim.wall_lists {
        for (c, &i) in l.particle.iter().enumerate() {
            sum[i as usize] += l.force[c];
        }
    }
    let scale = sim
        .particles
        .force
        .iter()
        .map(|f| f.norm())
        .fold(0.0, f64::max);
    for (i, (s, f)) in sum.iter().zip(&sim.particles.force).enumerate() {
        let d = (*s - *f).norm();
        assert!(d <= 1e-9 * scale, "particle {i}: {d} vs {scale}");
    }
}

/// A walled gas with a servo, 600 steps in: springs loaded, pairs across every slab boundary
/// (the restart tests' state).
fn settled_servo_gas() -> Simulation {
    let mut a = gas(
        [true, true, false],
        [12.0, 12.0, 12.5],
        0.98,
        (0.48, 0.52),
        0.3,
        4,
        true,
    );
    a.skin = 0.03;
    a.run(600).unwrap();
    a
}

#[test]
fn restart_bytes_round_trip_and_continue_bit_identically() {
    let mut a = settled_servo_gas();
    let bytes = restart::to_bytes(&a, b"stage 2");
    let (mut b, meta) = restart::from_bytes(&bytes).unwrap();
    assert_eq!(meta, b"stage 2");
    assert_eq!(
        restart::to_bytes(&b, &meta),
        bytes,
        "a loaded state re-serialises identically"
    );
    b.set_threads(2).unwrap();
    b.parallel_min_particles = 0;
    a.run(700).unwrap();
    b.run(700).unwrap();
    assert_bits_equal(&a, &b);
    assert_eq!(restart::to_bytes(&a, b""), restart::to_bytes(&b, b""));
    // damaged bytes are refused
    assert!(restart::from_bytes(&bytes[..bytes.len() - 1]).is_err());
    let mut bad = bytes.clone();
    let k = bad.len() / 2;
    bad[k] ^= 1;
    let err = restart::from_bytes(&bad).unwrap_err().to_string();
    assert!(err.contains("checksum"), "{err}");
    assert!(restart::from_bytes(b"").is_err());
}

/// The tangential Coulomb limit of a contact in tension (f_n < 0 but f_n + kc delta > 0).
#[test]
fn sliding_limit_in_tension_uses_the_adhesive_limit() {
    let (k1, k2, kc, mu) = (1.0e3, 5.0e3, 2.0e3, 0.4);
    for coulomb in [
        CoulombLimit::FromAdhesiveLimit,
        CoulombLimit::AbsNormalForce,
    ] {
        let m = Material {
            k1,
            k2,
            kc,
            phi_f: 0.05,
            k_s: 1.0e3,
            mu_s: mu,
            mu_d: mu,
            coulomb,
            ..Default::default()
        };
        let p = ContactParams::from(&m);
        let (a, dm) = (1.0e-3, 4.0e-5); // equal spheres: d* = a, delta_lim = 6.25e-5
        let lim = k2 / (k2 - k1) * 0.05 * a;
        let ks = k1 + (k2 - k1) * dm / lim;
        let d0 = (1.0 - k1 / ks) * dm;
        let delta = 0.8 * d0; // on the unloading line, in tension
        let f_n = ks * (delta - d0);
        assert!(f_n < 0.0 && f_n > -kc * delta);
        let g = ContactGeometry::new(
            Vec3::new(0.0, 0.0, 1.0),
            delta,
            a,
            a - delta / 2.0,
            a - delta / 2.0,
        );
        let mut h = ContactHistory {
            active: true,
            normal: NormalState { delta_max: dm, kc },
            ..Default::default()
        };
        // a large tangential slip in one step
        let mo = RelativeMotion {
            v_i: Vec3::new(1.0e-2, 0.0, 0.0),
            ..Default::default()
        };
        let c = luding(&g, &mo, &p, &mut h, 1.0);
        assert!(
            (c.f_n - f_n).abs() <= 1e-12 * f_n.abs(),
            "{} {}",
            c.f_n,
            f_n
        );
        let f_c = match coulomb {
            CoulombLimit::FromAdhesiveLimit => f_n + kc * delta,
            CoulombLimit::AbsNormalForce => f_n.abs(),
        };
        let ft = c.f_t.norm();
        assert!(
            (ft - mu * f_c).abs() <= 1e-12 * mu * f_c,
            "{coulomb:?}: {ft} vs {}",
            mu * f_c
        );
        assert!(c.f_t.x < 0.0, "opposes the slip");
    }
}

/// Writing the state back unchanged (an `invalidate`, as every setter does) must not change the
/// run. It does today: the extra force evaluation in `prepare` advances the springs by v dt.
#[test]
fn invalidate_is_a_no_op_for_the_trajectory() {
    let mut a = gas(
        [true, true, true],
        [9.5, 9.5, 9.5],
        0.95,
        (0.48, 0.52),
        0.3,
        2,
        false,
    );
    a.run(100).unwrap();
    let (mut b, _) = restart::from_bytes(&restart::to_bytes(&a, b"")).unwrap();
    b.invalidate();
    a.run(100).unwrap();
    b.run(100).unwrap();
    let max_dv = a
        .particles
        .id
        .iter()
        .enumerate()
        .map(|(i, id)| {
            let j = b.particles.id.iter().position(|x| x == id).unwrap();
            (a.particles.vel[i] - b.particles.vel[j]).norm()
        })
        .fold(0.0, f64::max);
    assert!(measure::contacts(&a).len() > 1000);
    // (the rebuild reorders the particles: summation order, hence round-off, may change)
    assert!(max_dv < 1e-10, "{max_dv}");
}

#[test]
fn a_spring_keeps_its_force_when_the_other_particle_takes_the_pair_over() {
    // Galilean invariance: an adhesive pair with a loaded tangential spring, at rest and
    // translated along z. The pair's normal leans in x-z, so on its way through the z-layers
    // the list's holder changes (the particle behind in z across a slab boundary, the lower
    // cell index within a slab), and each change reverses the spring's sign in the list.
    // Reference: the resting pair, whose holder never changes; a spring carried over with the
    // wrong sign would reverse the friction force.
    let run = |vz: f64| {
        let l = Vec3::new(6.0, 6.0, 12.0);
        let mut sim = Simulation::new(Vec3::ZERO, l, [true; 3], 1.0e-4, 1).unwrap();
        // damped enough (about half the critical) that the pair settles instead of leaving
        let m = Material {
            gamma_n: 100.0,
            ..material()
        };
        sim.add_species(m).unwrap();
        // two particles make a grid of 3 x 3 x 6 cells (edge 2): in one layer the partner at
        // lower x comes first and holds the pair
        let a = Vec3::new(4.1, 3.0, 3.0);
        let n = Vec3::new(-0.8, 0.0, 0.6);
        let pos = [a, a + n * 0.98];
        let vel = [Vec3::new(0.0, 0.1, vz), Vec3::new(0.0, -0.1, vz)];
        sim.add_particles(&pos, &[0.5, 0.5], &[0, 0], Some(&vel))
            .unwrap();
        sim.skin = 0.03;
        let (mut holders, mut rel, mut f_t) = (Vec::new(), Vec::new(), 0.0f64);
        for _ in 0..400 {
            sim.run(50).unwrap();
            let c = measure::contacts(&sim);
            assert_eq!(c.len(), 1, "the pair stays in contact");
            holders.push(sim.particles.id[c[0].i as usize]);
            f_t = f_t.max(c[0].f_t);
            let p = &sim.particles;
            let (ia, ib) = if p.id[0] == 0 { (0, 1) } else { (1, 0) };
            let d = p.pos[ib] - p.pos[ia];
            let r = Vec3::new(
                d.x - l.x * (d.x / l.x).round(),
                d.y - l.y * (d.y / l.y).round(),
                d.z - l.z * (d.z / l.z).round(),
            );
            rel.push(r);
        }
        holders.dedup();
        (holders.len() - 1, rel, f_t, sim.rebuilds)
    };
    let (still_changes, rest, f_t, _) = run(0.0);
    let (changes, moving, _, rebuilds) = run(6.0);
    assert_eq!(still_changes, 0);
    assert!(changes >= 6, "holder changes {changes}");
    assert!(rebuilds > 100, "{rebuilds}");
    // the spring is loaded (the pair spins up as a dumbbell)
    assert!(f_t > 1.0, "largest tangential force {f_t}");
    for (k, (a, b)) in rest.iter().zip(&moving).enumerate() {
        assert!((*a - *b).norm() < 1.0e-9, "sample {k}: {a:?} against {b:?}");
    }
}

/// The list of `sim` oriented by id as format version 2 had it (row i holds the partners with a
/// larger id): a pair moved to the other row gets the inverse image and its tangential spring
/// reversed.
fn oriented_by_id(sim: &Simulation) -> PairList {
    let (pl, id) = (&sim.pairs, &sim.particles.id);
    let n = sim.particles.len();
    let mut rows: Vec<Vec<(PairEntry, ContactHistory)>> = vec![Vec::new(); n];
    for i in 0..n {
        for k in pl.row(i) {
            let (e, mut h) = (pl.entry[k], pl.hist.get(k));
            let j = e.j as usize;
            if id[i] < id[j] {
                rows[i].push((e, h));
            } else {
                h.xi_t = -h.xi_t;
                let back = PairEntry {
                    j: i as u32,
                    image: 26 - e.image,
                    param: e.param,
                };
                rows[j].push((back, h));
            }
        }
    }
    let (mut row_start, mut entry, mut hist) = (vec![0u32], Vec::new(), Vec::new());
    for mut r in rows {
        r.sort_by_key(|x| x.0.j);
        for (e, h) in r {
            entry.push(e);
            hist.push(h);
        }
        row_start.push(entry.len() as u32);
    }
    PairList::from_parts(row_start, entry, hist, pl.slab_start.clone())
}

#[test]
fn a_version_2_restart_rebuilds_its_list_and_keeps_the_history() {
    // version 2 oriented the list by id; such a file loads with its list stale, and the rebuild
    // at the next step must carry every spring over (reversed where the holder changes). One
    // step from it must match one step from the same state, list oriented forward, up to
    // rounding: a lost spring would change a velocity by dt k_s xi / m, some 1e-5 here.
    let mut a = settled_servo_gas();
    let mut c = restart::from_bytes(&restart::to_bytes(&a, b"")).unwrap().0;
    c.pairs = oriented_by_id(&c);
    c.candidates.copy_from(&c.pairs);
    // (the history as versions 2 and 3 wrote it: the contact flag is delta_max > 0)
    let mut old = restart::to_bytes_in(&c, b"", 3);
    // as version 3 it is refused: the parallel force loop relies on the orientation
    let err = restart::from_bytes(&old).err();
    let err = err.map(|e| e.to_string()).unwrap_or_default();
    assert!(err.contains("oriented"), "{err}");
    old[8..12].copy_from_slice(&2u32.to_le_bytes());
    let (mut b, _) = restart::from_bytes(&old).unwrap();
    let rebuilds = b.rebuilds;
    a.run(1).unwrap();
    b.run(1).unwrap();
    assert_eq!(b.rebuilds, rebuilds + 1, "the stale list is rebuilt");
    let by_id = |s: &Simulation| {
        let mut v: Vec<(u64, Vec3, Vec3)> = (0..s.particles.len())
            .map(|i| (s.particles.id[i], s.particles.vel[i], s.particles.omega[i]))
            .collect();
        v.sort_by_key(|x| x.0);
        v
    };
    let springs = measure::contacts(&a).iter().filter(|c| c.f_t > 0.0).count();
    assert!(springs > 100, "{springs}");
    for (x, y) in by_id(&a).iter().zip(by_id(&b)) {
        assert_eq!(x.0, y.0);
        // velocities, then spins
        for (u, v, tol) in [(x.1, y.1, 1e-12), (x.2, y.2, 1e-10)] {
            assert!((u - v).norm() < tol, "particle {}: {u:?} {v:?}", x.0);
        }
    }
}

#[test]
fn a_normal_force_without_history_keeps_every_invariant() {
    // k1 = k2 with the |f_n| Coulomb limit: the force loop moves the springs and the contact
    // flag only. Instruction sets, threads and pruning still change no bit, and a restart
    // continues bit for bit.
    for sliding_only in [false, true] {
        let make = |isa: Isa, threads: usize, prune_skin: f64| {
            let mut sim = periodic_box(elastic(sliding_only), isa, threads);
            sim.prune_skin = prune_skin;
            sim
        };
        let mut a = make(Isa::Portable, 1, 0.03);
        a.run(800).unwrap();
        assert!(a.rebuilds > 3);
        assert!(!measure::contacts(&a).is_empty());
        for isa in Isa::available() {
            for threads in [1, 2] {
                for prune_skin in [0.03, 1e-4] {
                    let mut b = make(isa, threads, prune_skin);
                    b.run(800).unwrap();
                    assert_bits_equal(&a, &b);
                }
            }
        }
        let mut c = restart::from_bytes(&restart::to_bytes(&a, b"")).unwrap().0;
        a.run(200).unwrap();
        c.run(200).unwrap();
        assert_bits_equal(&a, &c);
    }
}

#[test]
fn a_normal_force_without_history_keeps_the_adhesion_its_contacts_formed_with() {
    // such a law neither reads nor writes delta_max and kc: a contact gets delta_max = 0 and
    // the material's kc when it forms and keeps them while it lasts (a healed kc too); a
    // plastic law that takes over later starts each contact's delta_max from there
    let mut sim = walled_lattice(9.0, 5);
    sim.set_pair_material(0, 0, elastic(true)).unwrap();
    sim.run(300).unwrap();
    let rows = measure::contacts(&sim);
    let pairs: Vec<_> = rows.iter().filter(|c| !c.is_wall).collect();
    assert!(pairs.len() > 200, "{}", pairs.len());
    for c in &pairs {
        assert!(c.overlap > 0.0);
        assert_eq!((c.delta_max, c.kc, c.healed), (0.0, 2.0e3, false), "{c:?}");
    }
    let healed = heal(&mut sim, 5.0e3, HealSelector::All, false).unwrap();
    assert_eq!(healed, pairs.len());
    sim.run(100).unwrap();
    let kept = |sim: &Simulation, kc: f64| {
        measure::contacts(sim)
            .iter()
            .filter(|c| !c.is_wall && c.kc == kc)
            .count()
    };
    assert!(kept(&sim, 5.0e3) > pairs.len() / 2);
    assert_eq!(
        kept(&sim, 5.0e3) + kept(&sim, 2.0e3),
        measure::contacts(&sim)
            .iter()
            .filter(|c| !c.is_wall)
            .count()
    );
    sim.set_pair_material(0, 0, material()).unwrap();
    sim.run(1).unwrap();
    // (delta_max is the overlap, or the plastic limit where the overlap lies beyond it)
    let rows = measure::contacts(&sim);
    assert!(rows
        .iter()
        .filter(|c| !c.is_wall)
        .all(|c| c.delta_max > 0.0));
    assert!(rows.iter().any(|c| !c.is_wall && c.delta_max == c.overlap));
}

/// A wall's plane within the sample: the polygon's corners lie in the box and on the plane,
/// counter-clockwise about the normal, and its area is the cut's closed-form area (a tilted
/// wall's stress used to be NaN for want of one).
#[test]
fn wall_polygon_and_area_of_tilted_and_axis_aligned_walls() {
    let s3 = 3f64.sqrt();
    let cases: [([f64; 3], [f64; 3], usize, f64); 7] = [
        // axis-aligned in a 2 x 3 x 1 box: the box's cross-section
        ([0.0, 0.0, 1.0], [0.0, 0.0, 0.3], 4, 6.0),
        // x + z = 1 in the unit cube: a rectangle of sqrt(2) x 1
        ([1.0, 0.0, 1.0], [0.5, 0.0, 0.5], 4, 2f64.sqrt()),
        // near a corner: a triangle with legs 0.5
        ([1.0, 1.0, 1.0], [0.5, 0.0, 0.0], 3, s3 / 8.0),
        // through the centre: the regular hexagon of side sqrt(2)/2
        ([1.0, 1.0, 1.0], [0.5, 0.5, 0.5], 6, 3.0 * s3 / 4.0),
        // through three corners: each once
        ([1.0, 1.0, 1.0], [1.0, 0.0, 0.0], 3, s3 / 2.0),
        // touching a corner, and along an edge: no area, no corners
        ([1.0, 1.0, 1.0], [0.0, 0.0, 0.0], 0, 0.0),
        ([1.0, 0.0, 1.0], [0.0, 0.0, 0.0], 0, 0.0),
    ];
    for (case, (normal, point, corners, area)) in cases.into_iter().enumerate() {
        let l = if case == 0 { [2.0, 3.0, 1.0] } else { [1.0; 3] };
        let mut sim =
            Simulation::new(Vec3::ZERO, Vec3::from_array(l), [false; 3], 1.0e-4, 1).unwrap();
        sim.add_species(material()).unwrap();
        let w = sim
            .add_wall(
                Vec3::from_array(normal),
                Vec3::from_array(point),
                WallMotion::Fixed,
                material(),
            )
            .unwrap();
        let poly = sim.wall_polygon(w);
        assert_eq!(poly.len(), corners, "case {case}: {poly:?}");
        let n = Vec3::from_array(normal) / Vec3::from_array(normal).norm();
        for p in &poly {
            assert!(
                (*p - Vec3::from_array(point)).dot(n).abs() < 1e-12,
                "case {case}: off the plane"
            );
            for (k, &lk) in l.iter().enumerate() {
                assert!(
                    p.get(k) >= -1e-12 && p.get(k) <= lk + 1e-12,
                    "case {case}: outside the box"
                );
            }
        }
        for k in 0..corners {
            let (a, b, c) = (poly[k], poly[(k + 1) % corners], poly[(k + 2) % corners]);
            assert!(
                (b - a).cross(c - b).dot(n) > 0.0,
                "case {case}: not counter-clockwise"
            );
        }
        let got = sim.wall_area(w);
        assert!(
            (got - area).abs() < 1e-12 * area.max(1.0),
            "case {case}: area {got} against {area}"
        );
    }
    // an axis-aligned wall between walls normal to x (one outside the box): its polygon spans
    // the sample, and its area is the polygon's
    let mut sim = Simulation::new(
        Vec3::ZERO,
        Vec3::from_array([1.0; 3]),
        [false; 3],
        1.0e-4,
        1,
    )
    .unwrap();
    sim.add_species(material()).unwrap();
    for (n, x) in [(1.0, -1.0), (-1.0, 2.0)] {
        sim.add_wall(
            Vec3::new(n, 0.0, 0.0),
            Vec3::new(x, 0.0, 0.0),
            WallMotion::Fixed,
            material(),
        )
        .unwrap();
    }
    let w = sim
        .add_wall(
            Vec3::new(0.0, 0.0, 1.0),
            Vec3::new(0.0, 0.0, 0.5),
            WallMotion::Fixed,
            material(),
        )
        .unwrap();
    let poly = sim.wall_polygon(w);
    assert_eq!(poly.len(), 4);
    assert!(
        poly.iter().all(|p| p.get(0) == -1.0 || p.get(0) == 2.0),
        "{poly:?}"
    );
    assert_eq!(sim.wall_area(w), 3.0);
}

/// A tilted wall's polygon and area far from the origin are those at the origin: each corner
/// once, the area to rounding (a review found the area off by 1e-5 at 1e6 m and 0.12 at 1e8 m,
/// summed about the origin, and a corner twice at 1e6 m).
#[test]
fn a_tilted_walls_cut_is_the_same_far_from_the_origin() {
    let cut = |shift: f64, normal: Vec3, through: Vec3| {
        let o = Vec3::new(shift, shift, shift);
        let (lo, hi) = (Vec3::new(-1.0, 0.5, 2.0) + o, Vec3::new(1.5, 2.0, 2.7) + o);
        let mut sim = Simulation::new(lo, hi, [false; 3], 1.0e-4, 1).unwrap();
        sim.add_species(material()).unwrap();
        let w = sim
            .add_wall(normal, lo + through, WallMotion::Fixed, material())
            .unwrap();
        (sim.wall_polygon(w).len(), sim.wall_area(w))
    };
    let centre = Vec3::new(1.25, 0.75, 0.35);
    for (normal, through) in [
        (Vec3::new(0.3, 0.2, 1.0), centre),
        (Vec3::new(1.0, 1.0, 1.0), Vec3::new(2.5, 0.0, 0.0)),
        (Vec3::new(1.0, 1.0, 1.0), Vec3::new(1.0, 0.0, 0.0)),
    ] {
        let (corners, area) = cut(0.0, normal, through);
        assert!(area > 0.0 && corners >= 3);
        for shift in [1e5, 1e6, 1e8] {
            let (c, a) = cut(shift, normal, through);
            assert_eq!(c, corners, "{shift} {normal:?}");
            // (at most 2.5e-12, 1.5e-10 and 4.4e-8 at 1e5, 1e6 and 1e8 m when written: the
            // corners' own rounding, some ulps of the coordinates)
            assert!(
                (a - area).abs() < (1e-15 * shift + 1e-12) * area,
                "{shift}: {a} against {area}"
            );
        }
    }
}

/// A periodic lattice of spacing 0.95 with radii 0.48-0.52 (neighbours overlap), after `steps` steps.
fn dense_gas_after(seed: u64, steps: u64) -> Simulation {
    let mut s = gas(
        [true, true, true],
        [9.5, 9.5, 9.5],
        0.95,
        (0.48, 0.52),
        0.3,
        seed,
        false,
    );
    s.run(steps).unwrap();
    s
}

#[test]
fn a_compute_between_two_edits_leaves_no_trace() {
    // an edit, a compute's evaluation there (`prepare_for_compute`), an edit back: the run
    // that follows is the run without the compute, bit for bit (the compute lists the pairs
    // where the particles are stored and keeps the list before it, which the edit back and
    // the run go back to), and the compute moves no particle in the storage
    let make = || dense_gas_after(4, 50);
    let (mut a, mut b, mut c) = (make(), make(), make());
    let p0: std::collections::HashMap<u64, Vec3> = a
        .particles
        .id
        .iter()
        .copied()
        .zip(a.particles.pos.iter().copied())
        .collect();
    // squeezed about the centre by more than the skin, so that the edited state's list misses
    // pairs (with history) of the list before it
    let centre = Vec3::new(4.75, 4.75, 4.75);
    let in_order = |s: &Simulation, f: f64| -> Vec<Vec3> {
        s.particles
            .id
            .iter()
            .map(|id| centre + (p0[id] - centre) * f)
            .collect()
    };
    for (s, compute) in [(&mut a, true), (&mut b, false), (&mut c, true)] {
        let squeezed = in_order(s, 0.97);
        s.set_positions(&squeezed).unwrap();
        if compute {
            let ids = s.particles.id.clone();
            s.prepare_for_compute().unwrap();
            assert!(s.list_is_a_computes());
            assert!(measure::stress(s).0[0][0].is_finite());
            assert_eq!(
                s.particles.id, ids,
                "a compute moved particles in the storage"
            );
            assert_eq!(s.particles.pos, squeezed);
        }
        let back = in_order(s, 1.0);
        s.set_positions(&back).unwrap();
        if compute {
            // and once more at the restored state, then through a restart file
            s.prepare_for_compute().unwrap();
            let _ = measure::contacts(s);
        }
    }
    let bytes = restart::to_bytes(&c, b"");
    let (mut c, _) = restart::from_bytes(&bytes).unwrap();
    for s in [&mut a, &mut b, &mut c] {
        s.run(30).unwrap();
    }
    let bits = |s: &Simulation| {
        let p = &s.particles;
        let mut v: Vec<(u64, [u64; 3], [u64; 3])> = (0..p.len())
            .map(|i| {
                (
                    p.id[i],
                    p.pos[i].to_array().map(f64::to_bits),
                    p.vel[i].to_array().map(f64::to_bits),
                )
            })
            .collect();
        v.sort();
        v
    };
    assert!(bits(&a) == bits(&b), "a compute changed the run after it");
    assert!(
        bits(&c) == bits(&b),
        "a compute changed the run after a restart"
    );
    // every contact's history, by the ids of its particles
    let history = |s: &Simulation| {
        let id = &s.particles.id;
        let mut v: Vec<(u64, u64, u64, u64)> = measure::contacts(s)
            .iter()
            .filter(|c| !c.is_wall)
            .map(|c| {
                let (x, y) = (id[c.i as usize], id[c.j as usize]);
                (x.min(y), x.max(y), c.delta_max.to_bits(), c.f_n.to_bits())
            })
            .collect();
        v.sort();
        v
    };
    let hb = history(&b);
    assert!(hb.len() > 1000 && history(&a) == hb && history(&c) == hb);
    assert_eq!((a.rebuilds, c.rebuilds), (b.rebuilds, b.rebuilds));
}

#[test]
fn image_flags_count_the_wraps_and_survive_a_restart() {
    let mut sim =
        Simulation::new(Vec3::ZERO, Vec3::new(10.0, 10.0, 10.0), [true; 3], 1e-3, 1).unwrap();
    sim.add_species(material()).unwrap();
    sim.add_particles(
        &[Vec3::new(5.0, 5.0, 5.0)],
        &[0.5],
        &[0],
        Some(&[Vec3::new(-4.0, 0.0, 3.0)]),
    )
    .unwrap();
    sim.run(6000).unwrap(); // x: 5 - 24 = -19 (two wraps down); z: 5 + 18 = 23 (two up)
    let u = sim.particles.unwrapped(0, &sim.domain);
    assert!(
        (u.x - -19.0).abs() < 1e-9 && (u.z - 23.0).abs() < 1e-9,
        "{u:?}"
    );
    assert_eq!(sim.particles.image[0], [-2, 0, 2]);
    let (back, _) = restart::from_bytes(&restart::to_bytes(&sim, b"")).unwrap();
    assert_eq!(back.particles.image, sim.particles.image);
}

#[test]
fn a_restart_with_impossible_values_is_refused_by_name() {
    // a valid checksum over values no run makes: each refused, naming what is wrong
    let base = || dense_gas_after(5, 5);
    type Spoil = fn(&mut Simulation);
    let cases: [(Spoil, &str); 8] = [
        (
            |s| s.particles.radius[3] = -0.5,
            "radius not a finite number > 0",
        ),
        (|s| s.particles.mass[2] = 0.0, "mass or moment of inertia"),
        (|s| s.particles.vel[1].x = f64::NAN, "velocity"),
        (|s| s.time = f64::NAN, "time not a finite number"),
        (|s| s.losses.viscous = -5.0, "viscous and background >= 0"),
        (|s| s.losses.plastic = f64::INFINITY, "losses (viscous"),
        (
            |s| s.drive_work = f64::NAN,
            "drive work NaN: a finite number",
        ),
        (|s| s.box_work = f64::INFINITY, "box work inf and virial"),
    ];
    for (spoil, msg) in cases {
        let mut s = base();
        spoil(&mut s);
        let err = restart::from_bytes(&restart::to_bytes(&s, b"")).unwrap_err();
        assert!(err.to_string().contains(msg), "{err}");
    }
    assert!(restart::from_bytes(&restart::to_bytes(&base(), b"")).is_ok());
    // format 6 has no drive work: a frozen particle in it is at rest, or the file is refused
    let mut s = base();
    let id = [s.particles.id[4]];
    s.set_frozen(&id, true).unwrap();
    s.drive_work = 3.0;
    let (back, _) = restart::from_bytes(&restart::to_bytes_in(&s, b"", 6)).unwrap();
    assert!(back.particles.frozen[4] && back.drive_work == 0.0);
    s.set_frozen_motion(&id, &[Vec3::new(0.0, 1.0, 0.0)], &[Vec3::ZERO])
        .unwrap();
    let err = restart::from_bytes(&restart::to_bytes_in(&s, b"", 6)).unwrap_err();
    assert!(err.to_string().contains("frozen but moving"), "{err}");
    // format 7 has no deforming box: it loads with a box that keeps its shape
    let mut s = base();
    s.set_strain_rate(Vec3::new(-0.5, 0.0, 0.0)).unwrap();
    let (back, _) = restart::from_bytes(&restart::to_bytes_in(&s, b"", 7)).unwrap();
    assert!(!back.box_deforms() && back.box_work == 0.0);
    let (back, _) = restart::from_bytes(&restart::to_bytes(&s, b"")).unwrap();
    assert_eq!(back.strain_rate(), Vec3::new(-0.5, 0.0, 0.0));
    // format 8 has no shear: it loads rectangular, not shearing; format 9 refuses a tilt past
    // half its edge, a NaN one and one against a bounded axis, by name
    let mut s = base();
    s.set_shear_rate([0.3, 0.0, 0.0]).unwrap();
    let (back, _) = restart::from_bytes(&restart::to_bytes_in(&s, b"", 8)).unwrap();
    assert!(!back.box_deforms() && !back.domain.tilted());
    s.run(20).unwrap();
    let (back, _) = restart::from_bytes(&restart::to_bytes(&s, b"")).unwrap();
    assert_eq!((back.shear_rate(), back.domain), (s.shear_rate(), s.domain));
    for (tilt, msg) in [
        ([6.0, 0.0, 0.0], "tilt xy = 6e0 m: at most half"),
        ([0.0, f64::NAN, 0.0], "tilt [0.0, NaN, 0.0]"),
    ] {
        let mut t = base();
        t.domain.tilt = tilt;
        let err = restart::from_bytes(&restart::to_bytes(&t, b"")).unwrap_err();
        assert!(err.to_string().contains(msg), "{err}");
    }
    let mut walled = walled_lattice(6.0, 3);
    walled.domain.tilt = [0.0, 0.5, 0.0];
    let err = restart::from_bytes(&restart::to_bytes(&walled, b"")).unwrap_err();
    assert!(
        err.to_string().contains("(xz) with a bounded axis"),
        "{err}"
    );
}

#[test]
fn a_run_past_the_step_counters_end_is_refused_before_it_moves_anything() {
    let mut s = dense_gas_after(6, 2);
    s.step = u64::MAX - 3;
    let before = s.particles.pos.clone();
    let err = s.run(5).unwrap_err().to_string();
    assert!(
        err.contains("'steps' = 5") && err.contains("at most 3 more"),
        "{err}"
    );
    assert_eq!(s.step, u64::MAX - 3);
    assert_eq!(s.particles.pos, before);
    s.run(3).unwrap();
    assert_eq!(s.step, u64::MAX);
}

#[test]
fn radii_growing_past_the_periodic_box_stop_the_run_naming_the_step_and_the_growth() {
    // one sphere, nothing to touch: growth alone brings 2 (2 a + skin) up to the box length
    let mut s = Simulation::new(
        Vec3::ZERO,
        Vec3::new(10.0, 10.0, 10.0),
        [true; 3],
        1.0e-4,
        1,
    )
    .unwrap();
    s.add_species(material()).unwrap();
    s.add_particles(&[Vec3::new(5.0, 5.0, 5.0)], &[1.0], &[0], None)
        .unwrap();
    s.skin = 0.2;
    s.growth_rate = 1000.0; // a = e^(0.1 n): 2 (2 a + 0.2) = 10 at a = 2.4, after ~9 steps
    s.allow_large_dt = true; // (0.1 per step, past the run's limit of 1e-3, to get there fast)
    let err = s.run(50).unwrap_err();
    let msg = err.to_string();
    assert!(
        matches!(err, sinterdem_core::Error::Unstable { .. }),
        "{msg}"
    );
    assert!(
        msg.contains("run stopped at step")
            && msg.contains("growing radii")
            && msg.contains("axis 0")
            && msg.contains("growth rate"),
        "{msg}"
    );
    assert!(
        s.step < 50 && s.particles.radius[0] > 2.2,
        "{} {}",
        s.step,
        s.particles.radius[0]
    );
}

/// A gas between a fixed floor and a wall moving in, periodic in x and y (as in
/// `contact_set_equals_brute_force_over_many_rebuilds`): pairs and wall contacts with history.
fn walled_gas(seed: u64) -> Simulation {
    gas(
        [true, true, false],
        [6.4, 4.6, 6.0],
        0.91,
        (0.25, 0.45),
        3.0,
        seed,
        false,
    )
}

#[test]
fn removing_and_adding_particles_keeps_the_contact_set_and_the_history_of_the_rest() {
    // a walled gas: pairs and wall contacts with history; particles go and come between runs
    let mut sim = walled_gas(8);
    sim.run(300).unwrap();
    let mut rng = Rng::new(4);
    for round in 0..6 {
        let ids: Vec<u64> = sim
            .particles
            .id
            .iter()
            .copied()
            .filter(|_| rng.uniform() < 0.1)
            .collect();
        let before = engine_set(&sim);
        let gone = sim.remove_particles(&ids).unwrap();
        assert_eq!(gone, ids.len());
        // the list is stale, but what it holds is the old set less the removed particles'
        let (ep, ew) = engine_set(&sim);
        let kept = |a: &u64| !ids.contains(a);
        let want_p: BTreeSet<_> = before
            .0
            .iter()
            .filter(|(a, b)| kept(a) && kept(b))
            .copied()
            .collect();
        let want_w: BTreeSet<_> = before.1.iter().filter(|(a, _)| kept(a)).copied().collect();
        assert_eq!((ep, ew), (want_p, want_w), "round {round}");
        if round % 2 == 1 {
            let x = Vec3::new(3.2, 2.3, 3.0 + 0.1 * round as f64);
            sim.add_particles(&[x], &[0.3], &[0], None).unwrap();
        }
        sim.run(111).unwrap();
        assert_eq!(engine_set(&sim), brute_force(&sim), "round {round}");
    }
    assert!(sim.particles.len() < 400);
    let err = sim.remove_particles(&[u64::MAX]).unwrap_err().to_string();
    assert!(
        err.contains("'ids[0]'") && err.contains("the id of a particle"),
        "{err}"
    );
}

#[test]
fn the_particles_shares_of_the_stress_add_up_to_the_samples() {
    // a walled gas with wall contacts: sum_i W_i / V = stress, contact and kinetic parts
    let mut sim = walled_gas(9);
    sim.run(2000).unwrap();
    let (c, k) = measure::stress(&sim);
    let (wc, wk) = measure::particle_stress(&sim);
    let v = measure::volume(&sim);
    for (whole, shares) in [(c, wc), (k, wk)] {
        let scale = whole.iter().flatten().fold(0.0f64, |m, x| m.max(x.abs()));
        assert!(scale > 0.0);
        for r in 0..3 {
            for s in 0..3 {
                let sum: f64 = shares.iter().map(|t| t[r][s]).sum();
                assert!((sum / v - whole[r][s]).abs() <= 1e-12 * scale, "{r}{s}");
            }
        }
    }
    assert!(!sim
        .wall_lists
        .iter()
        .all(|l| l.hist.iter().all(|h| !h.is_active())));
}

/// The ledger's residual dissipation (the walls' work less the change of what is stored, e0 at
/// the start; gravity is stored as potential energy), J.
fn residual_dissipation(sim: &Simulation, e0: f64) -> f64 {
    let (t, r) = measure::kinetic_energy(sim);
    let stored = t + r + measure::elastic_energy_total(sim) + measure::gravity_energy(sim);
    e0 + measure::external_work(sim) - stored
}

fn stored_energy(sim: &Simulation) -> f64 {
    let (t, r) = measure::kinetic_energy(sim);
    t + r + measure::elastic_energy_total(sim) + measure::gravity_energy(sim)
}

/// The walled lattice with background damping and gravity as well: every mechanism of the
/// loss tally acts.
fn damped_lattice(seed: u64) -> Simulation {
    let mut sim = walled_lattice(6.0, seed);
    let m = Material {
        gamma_b: 0.5,
        gamma_br: 0.2,
        ..sim.species[0]
    };
    sim.set_species_material(0, m).unwrap();
    sim.gravity = Vec3::new(0.0, 0.0, -5.0);
    sim
}

/// The tally books each loss where it happens; the ledger infers the sum from the energy that
/// went missing. They are independent: their difference is the scheme's error, which must be
/// small and shrink with dt.
#[test]
fn the_losses_by_mechanism_add_up_to_the_ledgers_residual() {
    let mut err = Vec::new();
    for dt in [5e-5, 1.25e-5] {
        let mut sim = damped_lattice(3);
        sim.dt = dt;
        sim.prepare().unwrap();
        let e0 = stored_energy(&sim);
        sim.track_losses = true;
        sim.run((0.03 / dt) as u64).unwrap();
        let res = residual_dissipation(&sim, e0);
        let l = sim.losses;
        for (name, x) in [
            ("viscous", l.viscous),
            ("friction", l.friction),
            ("plastic", l.plastic),
            ("background", l.background),
        ] {
            assert!(
                x > 0.02 * res,
                "{name} {x} of {res}: every mechanism acts here"
            );
        }
        let rel = (l.total() - res).abs() / res;
        // 6.1e-4 and 2.4e-4 when written
        assert!(
            rel < 1.5e-3,
            "dt {dt}: tally {l:?} = {} against {res}",
            l.total()
        );
        err.push(rel);
    }
    assert!(
        err[1] < 0.6 * err[0],
        "the difference shrinks with dt: {err:?}"
    );
}

/// k1 < k2 with a plastic limit, nothing else: no damping, friction or adhesion.
fn plastic_without_adhesion() -> Material {
    Material {
        k1: 1.0e4,
        k2: 5.0e4,
        phi_f: 0.05,
        density: 1.0,
        ..Default::default()
    }
}

/// Two spheres of radius 0.5 on the line y = z = 2 of a periodic 6 x 4 x 4 box, at x[k] with
/// velocity v[k] along x.
fn two_spheres(m: Material, dt: f64, x: [f64; 2], v: [f64; 2]) -> (Simulation, Vec<u64>) {
    let mut sim = Simulation::new(Vec3::ZERO, Vec3::new(6.0, 4.0, 4.0), [true; 3], dt, 1).unwrap();
    sim.add_species(m).unwrap();
    let pos = x.map(|x| Vec3::new(x, 2.0, 2.0));
    let vel = v.map(|v| Vec3::new(v, 0.0, 0.0));
    let ids = sim
        .add_particles(&pos, &[0.5, 0.5], &[0, 0], Some(&vel))
        .unwrap();
    (sim, ids)
}

/// Two spheres meet head on without damping, friction or adhesion: they load on k1 to
/// delta_max = v0 sqrt(m_red / k1) and unload on k*, so they part with e^2 = k1 / k* of their
/// kinetic energy (Luding 2008), and the rest is the plastic loss.
#[test]
fn a_plastic_collision_loses_the_closed_form_energy_and_nothing_else() {
    let m = plastic_without_adhesion();
    let (a, v0) = (0.5, 0.2);
    let (mut sim, _) = two_spheres(m, 2e-5, [1.95, 3.05], [v0 / 2.0, -v0 / 2.0]);
    sim.track_losses = true;
    let ke0 = measure::kinetic_energy(&sim).0;
    sim.run(50_000).unwrap();
    let v = sim.particles.vel[0].x;
    assert!(
        v < 0.0 && measure::contacts(&sim).is_empty(),
        "they have met and parted: {v}"
    );
    let mass = 4.0 / 3.0 * std::f64::consts::PI * a * a * a;
    let m_red = mass / 2.0;
    let d_max = v0 * (m_red / m.k1).sqrt();
    let d_lim = m.k2 / (m.k2 - m.k1) * m.phi_f * a; // d* = a for equal spheres
    assert!(d_max < d_lim, "{d_max} {d_lim}");
    let k_star = m.k1 + (m.k2 - m.k1) * d_max / d_lim;
    let expected = ke0 * (1.0 - m.k1 / k_star);
    let l = sim.losses;
    assert_eq!((l.viscous, l.friction, l.background), (0.0, 0.0, 0.0));
    // (the discrete delta_max differs from the continuous one by O(dt): 2e-5 of it here)
    assert!(
        (l.plastic - expected).abs() < 1e-4 * expected,
        "{} {expected}",
        l.plastic
    );
    let ke1 = measure::kinetic_energy(&sim).0;
    assert!(
        (ke0 - ke1 - l.plastic).abs() < 1e-6 * expected,
        "{} {}",
        ke0 - ke1,
        l.plastic
    );
}

/// Tracking is an observer: it changes no bit of the run. Its sums are the same for any thread
/// count and prune reach, and a restart carries them (and the flag), so the run continues bit
/// for bit.
#[test]
fn tracking_losses_changes_nothing_and_restarts_and_threads_keep_its_bits() {
    let mut plain = damped_lattice(4);
    plain.run(300).unwrap();
    let mut runs: Vec<Simulation> = (1..=2)
        .map(|threads| {
            let mut s = damped_lattice(4);
            s.parallel_min_particles = 0;
            s.set_threads(threads).unwrap();
            s.track_losses = true;
            s.run(150).unwrap();
            s
        })
        .collect();
    let bytes = restart::to_bytes(&runs[0], b"");
    let (mut resumed, _) = restart::from_bytes(&bytes).unwrap();
    assert!(resumed.track_losses);
    assert_eq!(resumed.losses, runs[0].losses);
    resumed.run(150).unwrap();
    for s in runs.iter_mut() {
        s.run(150).unwrap();
    }
    assert_bits_equal(&plain, &runs[0]);
    assert_bits_equal(&runs[0], &runs[1]);
    assert_bits_equal(&runs[0], &resumed);
    let bits = |s: &Simulation| s.losses.fields().map(f64::to_bits);
    assert_eq!(bits(&runs[0]), bits(&runs[1]));
    assert_eq!(bits(&runs[0]), bits(&resumed));
    // nor does the prune reach matter: a contact that ends is booked before a prune can drop
    // it (it once was not, when the prune came first)
    let mut pruned = damped_lattice(4);
    pruned.prune_skin = 1e-6;
    pruned.track_losses = true;
    pruned.run(300).unwrap();
    assert!(pruned.prunes > 100, "{}", pruned.prunes);
    assert_eq!(bits(&runs[0]), bits(&pruned));
    assert!(runs[0].losses.total() > 0.0);
}

/// A sphere at rest between two walls that swells: each wall contact loads on k1 by the growth
/// alone (no relative motion), so what is lost is plastic, the growth of the loop
/// Phi(d, a) = k1 d^2/2 (1 - k1/k*(d, a)) per wall, k* = k1 + (k2 - k1) d / d_lim(a). As d_lim
/// grows with the radius, d = a - a0, the loss is the integral of dPhi/dd at fixed a
/// (quadrature below; Phi at the final radius alone is 2e-3 lower).
#[test]
fn swelling_against_walls_books_the_plastic_loop_of_the_growth() {
    let m = plastic_without_adhesion();
    let mut sim = Simulation::new(
        Vec3::ZERO,
        Vec3::new(1.0, 3.0, 3.0),
        [false, true, true],
        2e-4,
        1,
    )
    .unwrap();
    sim.add_species(m).unwrap();
    sim.add_particles(&[Vec3::new(0.5, 1.5, 1.5)], &[0.5], &[0], None)
        .unwrap();
    let x = Vec3::new(1.0, 0.0, 0.0);
    sim.add_wall(x, Vec3::ZERO, WallMotion::Fixed, m).unwrap();
    sim.add_wall(-x, x, WallMotion::Fixed, m).unwrap();
    sim.track_losses = true;
    let steps = 1000;
    sim.growth_rate = 1.01f64.ln() / (steps as f64 * sim.dt);
    sim.run(steps).unwrap();
    let d_end = sim.particles.radius[0] - 0.5;
    let dphi = |d: f64| {
        let d_lim = m.k2 / (m.k2 - m.k1) * m.phi_f * 2.0 * (0.5 + d); // d* = 2a at a wall
        let k = m.k1 + (m.k2 - m.k1) * d / d_lim;
        m.k1 * d * (1.0 - m.k1 / k) + 0.5 * m.k1 * d * d * m.k1 / (k * k) * (m.k2 - m.k1) / d_lim
    };
    let q = 10_000;
    let h = d_end / q as f64;
    let expected = 2.0 * (0..q).map(|k| dphi((k as f64 + 0.5) * h) * h).sum::<f64>();
    let l = sim.losses;
    assert!(sim.particles.vel[0].norm() < 1e-12, "it stays at rest");
    assert_eq!((l.viscous, l.friction, l.background), (0.0, 0.0, 0.0));
    assert!(
        (l.plastic - expected).abs() < 1e-4 * expected,
        "{} {expected}",
        l.plastic
    );
}

/// A sphere meets a frozen one head on (linear spring, no damping): the frozen one acts as an
/// infinite mass, so the sphere rebounds with -v0 after a contact of pi sqrt(m/k) (the
/// harmonic half period with the sphere's whole mass, not the reduced one), and the frozen
/// sphere does not move by a bit.
#[test]
fn a_sphere_rebounds_from_a_frozen_one_as_from_an_infinite_mass() {
    let v0 = 0.2;
    let c = collide_with_frozen(0.0, -v0, 20_000);
    let p = &c.sim.particles;
    assert!(p.frozen[c.frozen] && !p.frozen[c.free]);
    assert_eq!(
        p.pos[c.frozen].to_array().map(f64::to_bits),
        Vec3::new(2.0, 2.0, 2.0).to_array().map(f64::to_bits)
    );
    assert_eq!(
        (p.vel[c.frozen], p.omega[c.frozen]),
        (Vec3::ZERO, Vec3::ZERO)
    );
    let v = p.vel[c.free];
    assert!((v.x - v0).abs() < 1e-6 * v0, "{v:?}");
}

/// Two spheres of radius 0.5 at x = 2 and 3.02 (linear spring k = 1e4, no damping), the
/// first frozen at `v_frozen` along x, the second free at `v_free`, after `steps` steps of
/// 1e-5 s: the time they were in contact is checked against the half period of the free
/// sphere's whole mass, pi sqrt(m/k) (the frozen one is an infinite mass).
struct FrozenCollision {
    sim: Simulation,
    frozen: usize,
    free: usize,
    mass: f64,
    e0: f64,
}

fn collide_with_frozen(v_frozen: f64, v_free: f64, steps: u64) -> FrozenCollision {
    let m = Material {
        k1: 1.0e4,
        k2: 1.0e4,
        density: 1.0,
        ..Default::default()
    };
    let (mut sim, ids) = two_spheres(m, 1e-5, [2.0, 3.02], [0.0, v_free]);
    let v = [Vec3::new(v_frozen, 0.0, 0.0)];
    assert_eq!(
        sim.set_frozen_motion(&ids[..1], &v, &[Vec3::ZERO]).unwrap(),
        1
    );
    sim.prepare().unwrap();
    let e0 = stored_energy(&sim);
    let mut steps_in_contact = 0;
    for _ in 0..steps {
        sim.step_once().unwrap();
        steps_in_contact += measure::contacts(&sim).len();
    }
    assert!(measure::contacts(&sim).is_empty(), "they have parted");
    let mass = 4.0 / 3.0 * std::f64::consts::PI * 0.5f64.powi(3);
    let t_c = std::f64::consts::PI * (mass / m.k1).sqrt();
    let measured = steps_in_contact as f64 * sim.dt;
    assert!((measured - t_c).abs() < 2.0 * sim.dt, "{measured} {t_c}");
    let frozen = sim
        .particles
        .id
        .iter()
        .position(|&id| id == ids[0])
        .unwrap();
    FrozenCollision {
        sim,
        frozen,
        free: 1 - frozen,
        mass,
        e0,
    }
}

/// A frozen base under a walled gas with gravity: the base stays put, threads and restarts
/// keep every bit, and the flags follow the ids when particles are removed and added.
#[test]
fn frozen_particles_stay_put_for_any_thread_count_restart_and_edit() {
    let make = |threads: usize| {
        let mut s = walled_gas(8);
        s.gravity = Vec3::new(0.0, 0.0, -20.0);
        s.parallel_min_particles = 0;
        s.set_threads(threads).unwrap();
        let base: Vec<u64> = (0..s.particles.len())
            .filter(|&i| s.particles.pos[i].z < 1.5)
            .map(|i| s.particles.id[i])
            .collect();
        assert!(base.len() > 20);
        s.set_frozen(&base, true).unwrap();
        (s, base)
    };
    let (mut one, base) = make(1);
    let (mut two, _) = make(2);
    let at = |s: &Simulation, id: u64| s.particles.id.iter().position(|&x| x == id).unwrap();
    let start: Vec<Vec3> = base
        .iter()
        .map(|&id| one.particles.pos[at(&one, id)])
        .collect();
    one.run(200).unwrap();
    let (mut resumed, _) = restart::from_bytes(&restart::to_bytes(&one, b"")).unwrap();
    one.run(200).unwrap();
    resumed.run(200).unwrap();
    two.run(400).unwrap();
    assert_bits_equal(&one, &two);
    assert_bits_equal(&one, &resumed);
    for (k, &id) in base.iter().enumerate() {
        let i = at(&one, id);
        assert!(one.particles.frozen[i]);
        assert_eq!(one.particles.pos[i], start[k], "frozen particle {id} moved");
    }
    let f: f64 = base
        .iter()
        .map(|&id| one.particles.force[at(&one, id)].norm())
        .sum();
    assert!(f > 0.0, "the gas rests on the base");
    // edits: the flags stay with their particles
    let gone: Vec<u64> = vec![base[0], one.particles.id[at(&one, base[1]) ^ 1]];
    one.remove_particles(&gone).unwrap();
    let added = one
        .add_particles(&[Vec3::new(3.2, 2.3, 5.5)], &[0.3], &[0], None)
        .unwrap();
    one.run(20).unwrap();
    for i in 0..one.particles.len() {
        let id = one.particles.id[i];
        let expect = base[1..].contains(&id) && !gone.contains(&id);
        assert_eq!(one.particles.frozen[i], expect, "particle {id}");
    }
    assert!(!one.particles.frozen[at(&one, added[0])]);
}

/// A frozen sphere driven at v0 meets a free one at rest head on (linear spring, no damping):
/// an infinite mass at v0, so the free sphere leaves at 2 v0 after a contact of pi sqrt(m/k),
/// the driven one keeps v0 to the bit, and the drive has done the work the free sphere
/// carries away, 2 m v0^2, which the ledger counts as external work (no residual).
#[test]
fn a_driven_frozen_sphere_pushes_as_an_infinite_mass_moving_at_its_velocity() {
    let v0 = 0.2;
    let c = collide_with_frozen(v0, 0.0, 15_000);
    assert_eq!(
        c.e0, 0.0,
        "a frozen particle's kinetic energy is its drive's"
    );
    let (sim, p) = (&c.sim, &c.sim.particles);
    assert_eq!(
        (p.vel[c.frozen], p.omega[c.frozen]),
        (Vec3::new(v0, 0.0, 0.0), Vec3::ZERO)
    );
    assert!((p.pos[c.frozen].x - (2.0 + v0 * sim.time)).abs() < 1e-10);
    let v = p.vel[c.free];
    assert!((v.x - 2.0 * v0).abs() < 1e-6 * v0, "{v:?}");
    let w = 2.0 * c.mass * v0 * v0;
    assert!(
        (sim.drive_work - w).abs() < 1e-6 * w,
        "{} {w}",
        sim.drive_work
    );
    // -3.8e-9 of 4.2e-2 when written: the scheme's error over the collision
    let res = residual_dissipation(sim, c.e0);
    assert!(res.abs() < 1e-6 * w, "residual {res} of {w}");
}

/// The damped walled lattice under gravity with its top layer frozen and driven (sliding,
/// sinking and spinning: a rough plate that shears the bed): the ledger with the drive's work
/// still equals the losses booked by mechanism, closer at a smaller dt, and threads and a
/// restart keep every bit, the drive's work included.
#[test]
fn a_driven_plate_of_frozen_particles_keeps_the_ledger_and_the_bits() {
    let make = |dt: f64, threads: usize| {
        let mut sim = damped_lattice(3);
        sim.dt = dt;
        sim.parallel_min_particles = 0;
        sim.set_threads(threads).unwrap();
        let p = &sim.particles;
        let top = (0..p.len()).map(|i| p.pos[i].z).fold(f64::MIN, f64::max);
        let plate: Vec<u64> = (0..p.len())
            .filter(|&i| p.pos[i].z > top - 0.5)
            .map(|i| p.id[i])
            .collect();
        assert!(plate.len() > 20, "{}", plate.len());
        let v = vec![Vec3::new(1.0, 0.0, -0.1); plate.len()];
        let w = vec![Vec3::new(0.0, 2.0, 0.0); plate.len()];
        sim.set_frozen_motion(&plate, &v, &w).unwrap();
        sim.prepare().unwrap();
        sim
    };
    let mut err = Vec::new();
    for dt in [5e-5, 1.25e-5] {
        let mut sim = make(dt, 1);
        let (res, rel) = tally_against_residual(&mut sim, (0.03 / dt) as u64);
        assert!(
            sim.drive_work > 0.05 * res,
            "the plate works: {} of {res}",
            sim.drive_work
        );
        // 1.5e-4 and 5.2e-5 when written (the drive's work 60.5 of a residual of 178)
        assert!(rel < 1.5e-3, "dt {dt}: {:?} against {res}", sim.losses);
        err.push(rel);
    }
    assert!(err[1] < 0.6 * err[0], "{err:?}");
    let (one, others) = one_two_and_resumed(|threads| make(5e-5, threads));
    for other in &others {
        assert_eq!(one.drive_work.to_bits(), other.drive_work.to_bits());
    }
    assert!(one.drive_work != 0.0);
}

/// Runs `steps` with the loss tally on from a prepared state; returns the ledger's residual
/// and the tally's relative gap to it.
fn tally_against_residual(sim: &mut Simulation, steps: u64) -> (f64, f64) {
    let e0 = stored_energy(sim);
    sim.track_losses = true;
    sim.run(steps).unwrap();
    let res = residual_dissipation(sim, e0);
    (res, (sim.losses.total() - res).abs() / res)
}

/// 300 steps with one thread, with two, and with one resumed from a restart after 150: all
/// the same bits. Returns the first and the other two.
fn one_two_and_resumed(make: impl Fn(usize) -> Simulation) -> (Simulation, [Simulation; 2]) {
    let (mut one, mut two) = (make(1), make(2));
    one.run(150).unwrap();
    let (mut resumed, _) = restart::from_bytes(&restart::to_bytes(&one, b"")).unwrap();
    for s in [&mut one, &mut resumed] {
        s.run(150).unwrap();
    }
    two.run(300).unwrap();
    for other in [&two, &resumed] {
        assert_bits_equal(&one, other);
    }
    (one, [two, resumed])
}

/// A constant external force and torque on a lone sphere: velocity Verlet integrates a
/// constant acceleration exactly, so x = x0 + F t^2 / 2m, v = F t / m and omega = T t / I (to
/// rounding), and the force's booked work is F . (x - x0) + the torque's 1/2 I omega^2: the
/// ledger's residual vanishes.
#[test]
fn an_external_force_accelerates_a_sphere_as_in_closed_form_and_books_its_work() {
    let m = Material {
        density: 2.0,
        ..Default::default()
    };
    let (mut sim, ids) = two_spheres(m, 1e-3, [1.0, 4.0], [0.0, 0.0]);
    let (f, t) = (Vec3::new(0.3, -0.2, 0.1), Vec3::new(0.0, 0.05, 0.0));
    assert_eq!(sim.set_external_force(&ids[..1], &[f], &[t]).unwrap(), 1);
    sim.prepare().unwrap();
    let e0 = stored_energy(&sim);
    let x0 = Vec3::new(1.0, 2.0, 2.0);
    sim.run(500).unwrap();
    let p = &sim.particles;
    let (k, other) = if p.id[0] == ids[0] { (0, 1) } else { (1, 0) };
    let time = sim.time;
    let x = x0 + f * (0.5 * time * time / p.mass[k]);
    assert!((p.pos[k] - x).norm() < 1e-12, "{:?} {x:?}", p.pos[k]);
    assert!((p.vel[k] - f * (time / p.mass[k])).norm() < 1e-12);
    assert!((p.omega[k] - t * (time / p.inertia[k])).norm() < 1e-12);
    assert_eq!((p.vel[other], p.pos[other].x), (Vec3::ZERO, 4.0));
    let w = f.dot(x - x0) + 0.5 * p.inertia[k] * p.omega[k].norm2();
    assert!((sim.external_force_work - w).abs() < 1e-12 * w);
    assert!(residual_dissipation(&sim, e0).abs() < 1e-12 * w);
    // zero everywhere removes the arrays
    assert_eq!(
        sim.set_external_force(&ids[..1], &[Vec3::ZERO], &[Vec3::ZERO])
            .unwrap(),
        0
    );
    assert!(!sim.particles.has_external_forces());
    let err = sim
        .set_external_force(&ids, &[f, Vec3::new(f64::NAN, 0.0, 0.0)], &[t, t])
        .unwrap_err();
    assert!(err.to_string().contains("force[1]"), "{err}");
}

/// External forces press part of the damped walled lattice down and sideways: the residual
/// equals the losses booked by mechanism, and threads, a restart and a removal keep every bit
/// and each force with its particle.
#[test]
fn external_forces_keep_the_ledger_the_bits_and_their_particles() {
    let make = |threads: usize| {
        let mut sim = damped_lattice(5);
        sim.dt = 2.5e-5;
        sim.parallel_min_particles = 0;
        sim.set_threads(threads).unwrap();
        let ids: Vec<u64> = sim
            .particles
            .id
            .iter()
            .copied()
            .filter(|i| i % 3 == 0)
            .collect();
        let f: Vec<Vec3> = ids
            .iter()
            .map(|&i| Vec3::new(40.0 + 10.0 * (i % 5) as f64, 0.0, -60.0))
            .collect();
        let t = vec![Vec3::new(0.0, 0.0, 8.0); ids.len()];
        assert_eq!(sim.set_external_force(&ids, &f, &t).unwrap(), ids.len());
        sim.prepare().unwrap();
        (sim, ids, f)
    };
    let (mut sim, ids, f) = make(1);
    let (res, rel) = tally_against_residual(&mut sim, 1200);
    assert!(
        sim.external_force_work > 0.5 * res,
        "{} {res}",
        sim.external_force_work
    );
    // 8.8e-5 when written (the forces' work 349.7 J, the residual 244.7 J)
    assert!(rel < 1e-3, "{:?} against {res}", sim.losses);
    let (mut one, others) = one_two_and_resumed(|threads| make(threads).0);
    for other in &others {
        assert_eq!(
            one.external_force_work.to_bits(),
            other.external_force_work.to_bits()
        );
    }
    // setting the same loads again between runs changes no bit (no contact is evaluated anew)
    let (mut again, _, _) = make(1);
    again.run(150).unwrap();
    let t = vec![Vec3::new(0.0, 0.0, 8.0); ids.len()];
    again.set_external_force(&ids, &f, &t).unwrap();
    again.run(150).unwrap();
    assert_bits_equal(&one, &again);
    one.remove_particles(&[ids[0], 1]).unwrap();
    one.run(10).unwrap();
    let p = &one.particles;
    for i in 0..p.len() {
        let want = match ids.iter().position(|&x| x == p.id[i]) {
            Some(k) => f[k],
            None => Vec3::ZERO,
        };
        assert_eq!(p.ext_force[i], want, "particle {}", p.id[i]);
    }
    // with every loaded particle removed, the arrays go
    one.remove_particles(&ids[1..]).unwrap();
    assert!(!one.particles.has_external_forces());
}

// ------------------------------------------------------------------ a deforming periodic box

/// A simple cubic lattice of touching spheres (radius 1/2, spacing 1), 4 x 4 x 4 in a periodic
/// box, frictionless elastic contacts with a normal dashpot.
fn cubic_lattice(k: f64, gamma_n: f64) -> Simulation {
    let mut sim =
        Simulation::new(Vec3::ZERO, Vec3::new(4.0, 4.0, 4.0), [true; 3], 1e-4, 1).unwrap();
    sim.add_species(Material {
        k1: k,
        k2: k,
        kc: 0.0,
        gamma_n,
        coulomb: CoulombLimit::AbsNormalForce,
        ..Default::default()
    })
    .unwrap();
    let mut pos = Vec::new();
    for x in 0..4 {
        for y in 0..4 {
            for z in 0..4 {
                pos.push(Vec3::new(x as f64 + 0.5, y as f64 + 0.5, z as f64 + 0.5));
            }
        }
    }
    let n = pos.len();
    sim.add_particles(&pos, &vec![0.5; n], &vec![0; n], None)
        .unwrap();
    sim
}

/// Compressed affinely, the lattice stays a lattice (each sphere's contacts balance), so each
/// of its 3N contacts carries f = k delta - gamma_n v_n with delta = 1 - d, d = exp(e t) and
/// v_n = e d (the flow's relative velocity along the contact), and the stress is f / d^2 on
/// each axis; the box's work is what the springs store plus what the dashpots took.
#[test]
fn a_cubic_lattice_compressed_affinely_has_the_closed_form_force_stress_and_work() {
    let (k, gamma, e) = (1.0e4, 2.0, -0.01);
    let mut sim = cubic_lattice(k, gamma);
    sim.set_strain_rate(Vec3::new(e, e, e)).unwrap();
    sim.prepare().unwrap();
    let e0 = stored_energy(&sim);
    sim.track_losses = true;
    let steps = 1000;
    sim.run(steps).unwrap();
    let t = steps as f64 * sim.dt;
    let d = (e * t).exp();
    for kx in 0..3 {
        let l = sim.domain.length(kx);
        assert!((l - 4.0 * d).abs() < 1e-13, "axis {kx}: {l} vs {}", 4.0 * d);
    }
    let f = k * (1.0 - d) - gamma * e * d;
    let contacts = measure::contacts(&sim);
    assert_eq!(contacts.len(), 3 * 64);
    for c in &contacts {
        assert!((c.f_n - f).abs() < 1e-9 * f, "{} vs {f}", c.f_n);
    }
    let (sc, sk) = measure::stress(&sim);
    for a in 0..3 {
        assert!((sc[a][a] - f / (d * d)).abs() < 1e-9 * f, "{:?}", sc);
        assert!(sk[a][a].abs() < 1e-12 * f);
    }
    // the lattice's own velocities stay at rounding level
    let vmax = sim
        .particles
        .vel
        .iter()
        .map(|v| v.norm())
        .fold(0.0, f64::max);
    assert!(vmax < 1e-12, "{vmax}");
    // work: elastic energy 3N k delta^2/2 plus the dashpots' integral of gamma (e d)^2
    let stored = 192.0 * 0.5 * k * (1.0 - d) * (1.0 - d);
    let viscous = 192.0 * gamma * e * e * (d * d - 1.0) / (2.0 * e);
    let w = sim.box_work;
    assert!(
        (w - (stored + viscous)).abs() < 1e-4 * (stored + viscous),
        "box work {w} against {stored} + {viscous}"
    );
    // (7e-6 and 5e-4 when written: the residual and the tally by the scheme's error)
    let res = residual_dissipation(&sim, e0);
    assert!(
        (res - sim.losses.viscous).abs() < 1e-3 * viscous,
        "{res} vs {:?}",
        sim.losses
    );
    assert!((sim.losses.viscous - viscous).abs() < 1e-5 * viscous);
}

/// Compressed along x and z and stretched along y, fast (every rebuild and prune sees the
/// strain since the last one): the contacts are those of an O(N^2) minimum-image search.
#[test]
fn a_deforming_box_keeps_the_contact_set_of_a_brute_force_search() {
    let mut sim = gas(
        [true; 3],
        [7.3, 7.3, 7.3],
        0.91,
        (0.25, 0.45),
        1.0,
        5,
        false,
    );
    sim.set_strain_rate(Vec3::new(-1.5, 0.4, -1.0)).unwrap();
    let mut n = 0;
    for _ in 0..3000 / 37 {
        sim.run(37).unwrap();
        let (bp, _) = brute_force(&sim);
        let (ep, _) = engine_set(&sim);
        assert_eq!(ep, bp, "step {}", sim.step);
        n += bp.len();
    }
    assert!(sim.domain.length(0) < 5.0, "{:?}", sim.domain);
    assert!(
        sim.rebuilds > 20 && n > 2000,
        "{} rebuilds, {n}",
        sim.rebuilds
    );
}

/// A dense frictional, plastic, adhesive box under a deformation: threads, a restart midway and
/// the computes' pair forces against the step's; the losses booked against the ledger's
/// residual, of which the box's work is the input.
#[test]
fn a_deforming_box_keeps_every_bit_and_balances_its_books() {
    let rate = Vec3::new(-0.6, 0.2, -0.3);
    let make = |t: usize| {
        let mut s = periodic_box(material(), Isa::detect(), t);
        s.set_strain_rate(rate).unwrap();
        s
    };
    let (one, [_, resumed]) = one_two_and_resumed(make);
    assert_eq!(one.box_work.to_bits(), resumed.box_work.to_bits());
    assert_eq!(one.domain, resumed.domain);
    // the computes' forces sum to the step's
    assert_pair_forces_are_the_steps(&one);
    let mut err = Vec::new();
    for dt in [1e-4, 5e-5] {
        let mut sim = make(1);
        sim.dt = dt;
        sim.prepare().unwrap();
        let (res, rel) = tally_against_residual(&mut sim, (0.06 / dt) as u64);
        assert!(sim.box_work > 0.5 * res, "{} of {res}", sim.box_work);
        // 1.7e-4 and 1.1e-4 when written
        assert!(rel < 1e-3, "dt {dt}: {rel} of {res}");
        err.push(rel);
    }
    assert!(err[1] < 0.7 * err[0], "{err:?}");
}

/// The walled lattice (periodic in x and y, a floor and a servo lid in z) squeezed along x and
/// stretched along y: the walls stretch with the box (their area follows it), and threads, a
/// restart and the ledger hold as without walls.
#[test]
fn a_deforming_box_between_walls_keeps_every_bit_and_balances_its_books() {
    let rate = Vec3::new(-0.8, 0.3, 0.0);
    let make = |t: usize| {
        let mut s = walled_lattice(6.0, 9);
        s.set_strain_rate(rate).unwrap();
        s.set_threads(t).unwrap();
        s.parallel_min_particles = 0;
        s
    };
    let (one, _) = one_two_and_resumed(make);
    let area = one.wall_area(1);
    let l = one.domain.lengths();
    assert_eq!(area, l.x * l.y);
    assert!((l.x - 6.0 * (-0.8f64 * 300.0 * one.dt).exp()).abs() < 1e-12);
    let mut err = Vec::new();
    for dt in [1e-4, 5e-5] {
        let mut sim = make(1);
        sim.dt = dt;
        sim.prepare().unwrap();
        let (res, rel) = tally_against_residual(&mut sim, (0.05 / dt) as u64);
        // (box work 3441 J, residual 308.5 J, 2.6e-4 and 1.7e-4 of it when written)
        assert!(sim.box_work > res, "{} of {res}", sim.box_work);
        assert!(rel < 1e-3, "dt {dt}: {rel} of {res}");
        err.push(rel);
    }
    assert!(err[1] < 0.7 * err[0], "{err:?}");
}

/// Gravity along a deforming axis: the flow lifts the particles (in their unwrapped positions,
/// where gravity's energy is taken), and the box's work pays for it: the ledger still balances.
#[test]
fn a_deforming_box_under_gravity_books_the_lift_as_the_boxs_work() {
    let mut sim = periodic_box(material(), Isa::detect(), 1);
    sim.gravity = Vec3::new(0.0, 2.0, -5.0);
    sim.set_strain_rate(Vec3::new(-0.3, 0.2, -0.5)).unwrap();
    sim.prepare().unwrap();
    let g0 = measure::gravity_energy(&sim);
    let (res, rel) = tally_against_residual(&mut sim, 600);
    let lifted = measure::gravity_energy(&sim) - g0;
    // (when written: gravity's energy -851 J, residual 11 422 J, 1.5e-4 of it off: without the
    // lift booked, 7.5e-2)
    assert!(lifted.abs() > 0.05 * res, "{lifted} of {res}");
    assert!(rel < 1e-3, "{rel} of {res}");
}

#[test]
fn a_strain_rate_is_refused_along_bounded_axes_and_as_nan() {
    let mut walled = gas(
        [true, true, false],
        [6.0, 6.0, 6.0],
        0.98,
        (0.45, 0.5),
        0.1,
        1,
        false,
    );
    let msg = |r: sinterdem_core::Result<()>| r.unwrap_err().to_string();
    let m = msg(walled.set_strain_rate(Vec3::new(0.0, 0.0, -1.0)));
    assert!(m.contains("strain_rate[2]") && m.contains("bounded"), "{m}");
    let m = msg(walled.set_strain_rate(Vec3::new(f64::NAN, 0.0, 0.0)));
    assert!(m.contains("strain_rate") && m.contains("finite"), "{m}");
    walled.set_strain_rate(Vec3::new(-1.0, 0.0, 0.0)).unwrap();
    assert_eq!(walled.strain_rate(), Vec3::new(-1.0, 0.0, 0.0));
    // more than 1e-3 of strain in a step (1e6 1/s took the box to 1e130 m in three steps)
    let m = msg(walled.set_strain_rate(Vec3::new(1e6, 0.0, 0.0)));
    assert!(
        m.contains("strain_rate[0]") && m.contains("|e| dt <= 1e-3"),
        "{m}"
    );
    walled.dt = 1.0;
    let m = walled.run(1).unwrap_err().to_string();
    assert!(
        m.contains("strain_rate[0]"),
        "a larger dt is checked at the run: {m}"
    );
}

/// A box compressed down to the minimum image's 2 (2 a_max + skin) is refused before the step
/// that would take it below: nothing moves, the message names the rate, and the run goes on
/// once it stops compressing. A box without particles deforms too.
#[test]
fn a_box_shrinking_below_the_minimum_image_is_refused_before_the_step() {
    let mut sim = gas([true; 3], [4.0, 4.0, 4.0], 0.9, (0.3, 0.35), 0.1, 2, false);
    sim.skin = 0.1;
    sim.set_strain_rate(Vec3::new(-5.0, 0.0, 0.0)).unwrap();
    let err = sim.run(100_000).unwrap_err().to_string();
    assert!(
        err.contains("strain_rate[0]") && err.contains("would shrink"),
        "{err}"
    );
    let a_max = sim.particles.radius.iter().cloned().fold(0.0, f64::max);
    let need = 2.0 * (2.0 * a_max + 0.1);
    let l = sim.domain.length(0);
    assert!(
        l >= need - 1e-9 && l * (-5.0 * sim.dt).exp() < need,
        "{l} against {need}"
    );
    let before = restart::to_bytes(&sim, b"");
    assert!(sim.run(1).is_err());
    assert_eq!(
        restart::to_bytes(&sim, b""),
        before,
        "a refused step changes nothing"
    );
    sim.set_strain_rate(Vec3::ZERO).unwrap();
    sim.run(10).unwrap();
    let mut empty =
        Simulation::new(Vec3::ZERO, Vec3::new(5.0, 5.0, 5.0), [true; 3], 1e-3, 1).unwrap();
    empty.set_strain_rate(Vec3::new(-0.1, 0.0, 0.2)).unwrap();
    empty.run(10).unwrap();
    let l = empty.domain.lengths();
    assert!(
        (l.x - 5.0 * (-0.001f64).exp()).abs() < 1e-12 && (l.z - 5.0 * 0.002f64.exp()).abs() < 1e-12
    );
    assert_eq!(l.y, 5.0);
}

// ------------------------------------------------------------------ a sheared periodic box

/// The `cubic_lattice` squeezed to a spacing d0 < 1 (overlaps 1 - d0).
fn squeezed_cubic_lattice(k: f64, gamma_n: f64, d0: f64) -> Simulation {
    let l = 4.0 * d0;
    let mut sim = Simulation::new(Vec3::ZERO, Vec3::new(l, l, l), [true; 3], 1e-4, 1).unwrap();
    sim.add_species(Material {
        k1: k,
        k2: k,
        kc: 0.0,
        gamma_n,
        coulomb: CoulombLimit::AbsNormalForce,
        ..Default::default()
    })
    .unwrap();
    let mut pos = Vec::new();
    for x in 0..4 {
        for y in 0..4 {
            for z in 0..4 {
                pos.push(Vec3::new(x as f64 + 0.5, y as f64 + 0.5, z as f64 + 0.5) * d0);
            }
        }
    }
    let n = pos.len();
    sim.add_particles(&pos, &vec![0.5; n], &vec![0; n], None)
        .unwrap();
    sim
}

/// Simple shear of a squeezed cubic lattice, along each of the three tilts: the flow u_a =
/// g x_b stays affine (each sphere's contacts balance), so the bonds along b tilt to
/// r = d0 (e_b + s e_a), s = g t, and carry f = k (1 - d0 sqrt(1 + s^2)) - gamma_n v_n with
/// v_n = g s d0 / sqrt(1 + s^2); the others keep k (1 - d0). The shear stress is that force's
/// share r_a r_b / |r| over the volume, the cell's tilt is s L, and the box's work is the
/// springs' change plus the dashpots' integral, 64 gamma_n g d0^2 (s - atan s).
#[test]
fn a_sheared_cubic_lattice_has_the_closed_form_force_stress_tilt_and_work() {
    use sinterdem_core::boundary::domain::TILT_AXES;
    let (k, gamma, g, d0) = (1.0e4, 2.0, 1.0, 0.98);
    for (c, &(a, b)) in TILT_AXES.iter().enumerate() {
        let mut sim = squeezed_cubic_lattice(k, gamma, d0);
        let mut rate = [0.0; 3];
        rate[c] = g;
        sim.set_shear_rate(rate).unwrap();
        sim.prepare().unwrap();
        let e0 = stored_energy(&sim);
        sim.track_losses = true;
        let steps = 2000;
        sim.run(steps).unwrap();
        let s = g * steps as f64 * sim.dt;
        let l = 4.0 * d0;
        assert!(
            (sim.domain.tilt[c] - s * l).abs() < 1e-12,
            "{:?}",
            sim.domain
        );
        assert_eq!(sim.domain.lengths(), Vec3::new(l, l, l));
        let q = (1.0 + s * s).sqrt();
        let v_n = g * s * d0 / q;
        let f_tilted = k * (1.0 - d0 * q) - gamma * v_n;
        let f_rest = k * (1.0 - d0);
        let contacts = measure::contacts(&sim);
        assert_eq!(contacts.len(), 3 * 64);
        let mut tilted = 0;
        for ct in &contacts {
            let f = if (ct.f_n - f_tilted).abs() < 1e-9 * f_rest {
                tilted += 1;
                f_tilted
            } else {
                f_rest
            };
            assert!((ct.f_n - f).abs() < 1e-9 * f_rest, "{} vs {f}", ct.f_n);
        }
        assert_eq!(tilted, 64, "tilt {c}");
        let (sc, _) = measure::stress(&sim);
        let v = l * l * l;
        let tau = 64.0 * f_tilted * (s * d0) * d0 / (d0 * q) / v;
        assert!((sc[a][b] - tau).abs() < 1e-9 * f_rest, "{sc:?} vs {tau}");
        assert!((sc[b][a] - tau).abs() < 1e-9 * f_rest, "{sc:?} vs {tau}");
        let vmax = sim
            .particles
            .vel
            .iter()
            .map(|v| v.norm())
            .fold(0.0, f64::max);
        assert!(vmax < 1e-12, "{vmax}");
        let stored = 64.0 * 0.5 * k * ((1.0 - d0 * q).powi(2) - (1.0 - d0).powi(2));
        let viscous = 64.0 * gamma * g * d0 * d0 * (s - s.atan());
        let w = sim.box_work;
        assert!(
            (w - (stored + viscous)).abs() < 1e-4 * viscous.abs().max(stored.abs()),
            "tilt {c}: box work {w} against {stored} + {viscous}"
        );
        // (the tally 7.4e-4 above the integral when written: about half of the last step's
        // loss, which grows as t^2; the box work 2.3e-7 of it off)
        assert!(
            (sim.losses.viscous - viscous).abs() < 2e-3 * viscous,
            "{} vs {viscous}, box work {w} vs {}",
            sim.losses.viscous,
            stored + viscous
        );
        let res = residual_dissipation(&sim, e0);
        assert!((res - viscous).abs() < 1e-3 * viscous, "{res} vs {viscous}");
    }
}

/// The shortest of r's images within one edge vector along each axis: the minimum image of a
/// tilted cell without the engine's rounding order (a pair in contact has its fractional
/// offsets below 1/2, so its minimum image is one of these).
fn shortest_image(d: &sinterdem_core::boundary::Domain, r: Vec3) -> Vec3 {
    let mut best = r;
    let span = |k: usize| if d.periodic[k] { -1..=1 } else { 0..=0 };
    for nx in span(0) {
        for ny in span(1) {
            for nz in span(2) {
                let c = r + d.edge(0) * nx as f64 + d.edge(1) * ny as f64 + d.edge(2) * nz as f64;
                if c.norm2() < best.norm2() {
                    best = c;
                }
            }
        }
    }
    best
}

fn brute_force_tilted(sim: &Simulation) -> BTreeSet<(u64, u64)> {
    let p = &sim.particles;
    let mut pairs = BTreeSet::new();
    for i in 0..p.len() {
        for j in i + 1..p.len() {
            let r = shortest_image(&sim.domain, p.pos[i] - p.pos[j]);
            let s = p.radius[i] + p.radius[j];
            if r.norm2() < s * s {
                let (a, b) = (p.id[i], p.id[j]);
                pairs.insert((a.min(b), a.max(b)));
            }
        }
    }
    pairs
}

/// Steady shear along each tilt, with a compression and a stretch, fast enough that the cell
/// flips several times: the contacts are those of an O(N^2) search over the tilted cell's
/// images, at every check, across the flips; positions stay in the cell.
#[test]
fn a_sheared_box_keeps_the_contact_set_of_a_brute_force_search_across_flips() {
    for (rate, strain) in [
        ([8.0, 0.0, 0.0], Vec3::ZERO),
        ([0.0, -6.0, 0.0], Vec3::new(0.3, 0.0, -0.2)),
        ([2.8, 3.6, -5.2], Vec3::ZERO),
    ] {
        let mut sim = gas(
            [true; 3],
            [7.3, 6.4, 7.3],
            0.91,
            (0.25, 0.45),
            1.0,
            5,
            false,
        );
        sim.set_shear_rate(rate).unwrap();
        sim.set_strain_rate(strain).unwrap();
        let (mut n, mut flips, mut last) = (0, 0, sim.domain.tilt);
        for _ in 0..3000 / 37 {
            sim.run(37).unwrap();
            let bp = brute_force_tilted(&sim);
            let (ep, _) = engine_set(&sim);
            assert_eq!(ep, bp, "{rate:?} step {}", sim.step);
            n += bp.len();
            let t = sim.domain.tilt;
            for k in 0..3 {
                if (t[k] - last[k]).abs() > 0.5 * sim.domain.length([0, 0, 1][k]) {
                    flips += 1;
                }
                let half = 0.5 * sim.domain.length([0, 0, 1][k]);
                assert!(t[k].abs() <= half * (1.0 + 1e-12), "{t:?}");
            }
            last = t;
        }
        assert!(flips >= 2, "{rate:?}: {flips} flips");
        assert!(n > 1000, "{n}");
        // the unwrapped positions are the stored ones (wrapped at each rebuild) plus whole
        // edge vectors
        for i in 0..sim.particles.len() {
            let u = sim.particles.unwrapped(i, &sim.domain);
            let x = sim.particles.pos[i];
            let (a, b) = (sim.domain.wrap(u), sim.domain.wrap(x));
            assert!((a - b).norm() < 1e-9, "{i}: {a:?} {b:?}");
        }
    }
}

/// A dense frictional, plastic, adhesive box sheared (and compressed): threads, a restart
/// midway and the computes' pair forces against the step's; the losses booked against the
/// ledger's residual, of which the box's work is the input.
#[test]
fn a_sheared_box_keeps_every_bit_and_balances_its_books() {
    let make = |t: usize| {
        let mut s = periodic_box(material(), Isa::detect(), t);
        s.set_shear_rate([0.8, -0.5, 0.3]).unwrap();
        s.set_strain_rate(Vec3::new(0.0, 0.0, -0.2)).unwrap();
        s
    };
    let (one, [_, resumed]) = one_two_and_resumed(make);
    assert_eq!(one.box_work.to_bits(), resumed.box_work.to_bits());
    assert_eq!(one.domain, resumed.domain);
    assert!(one.domain.tilted());
    assert_pair_forces_are_the_steps(&one);
    let mut err = Vec::new();
    for dt in [1e-4, 5e-5] {
        let mut sim = make(1);
        sim.dt = dt;
        sim.prepare().unwrap();
        let (res, rel) = tally_against_residual(&mut sim, (0.06 / dt) as u64);
        assert!(sim.box_work > 0.2 * res, "{} of {res}", sim.box_work);
        assert!(rel < 1e-3, "dt {dt}: {rel} of {res}");
        err.push(rel);
    }
    // (1.6e-5 and 4.5e-5 when written: already at the level where the scheme's error no
    // longer dominates, so no halving is asked for)
    assert!(err.iter().all(|&e| e < 2e-4), "{err:?}");
}

/// A steady shear through several flips: the loss tally, which reads the list's images
/// between the step's map and its rebuild, matches the ledger's residual across each flip
/// (with the flip done before the tally, each one booked a false friction loss: a review
/// found a gap of 4e-3 of the residual that did not shrink with dt).
#[test]
fn a_sheared_box_balances_its_books_across_flips() {
    let mut err = Vec::new();
    for dt in [1e-4, 5e-5] {
        let mut sim = periodic_box(material(), Isa::detect(), 1);
        sim.set_shear_rate([8.0, 0.0, -6.0]).unwrap();
        sim.dt = dt;
        sim.prepare().unwrap();
        let (res, rel) = tally_against_residual(&mut sim, (0.2 / dt) as u64);
        // xy passes half of L_x at 0.55 of strain, yz half of L_y at 0.65
        assert!(sim.shear_strain[0] > 1.5 && sim.shear_strain[2] < -1.15);
        // (1.4e-5 and 1.1e-5 of 68 548 J when written; 6.8e-4 with the flip before the tally)
        assert!(rel < 1e-4, "dt {dt}: {rel} of {res}");
        err.push(rel);
    }
    assert!(err.iter().all(|&e| e < 5e-5), "{err:?}");
}

/// Gravity along the flow of a shear: the flow lifts the particles along it, and the box's
/// work pays for it, as for a deforming box.
#[test]
fn a_sheared_box_under_gravity_books_the_lift_as_the_boxs_work() {
    let mut sim = periodic_box(material(), Isa::detect(), 1);
    sim.gravity = Vec3::new(-4.0, 1.0, 0.0);
    sim.set_shear_rate([0.0, 0.9, 0.6]).unwrap();
    sim.prepare().unwrap();
    let g0 = measure::gravity_energy(&sim);
    let (res, rel) = tally_against_residual(&mut sim, 600);
    let lifted = measure::gravity_energy(&sim) - g0;
    assert!(lifted.abs() > 0.02 * res, "{lifted} of {res}");
    assert!(rel < 1e-3, "{rel} of {res}");
}

/// A shear across a bounded axis, a NaN, more than 1e-3 of strain in a step and a tilt that
/// narrows the cell below the minimum image are refused by name; a box without particles
/// shears (and flips) too.
#[test]
fn a_shear_rate_is_refused_across_bounded_axes_and_as_nan() {
    let mut walled = gas(
        [true, true, false],
        [6.0, 6.0, 6.0],
        0.98,
        (0.45, 0.5),
        0.1,
        1,
        false,
    );
    let msg = |r: sinterdem_core::Result<()>| r.unwrap_err().to_string();
    let m = msg(walled.set_shear_rate([0.0, 1.0, 0.0]));
    assert!(
        m.contains("shear_rate[1] (xz)") && m.contains("periodic"),
        "{m}"
    );
    let m = msg(walled.set_shear_rate([0.0, 0.0, -1.0]));
    assert!(m.contains("shear_rate[2] (yz)"), "{m}");
    let m = msg(walled.set_shear_rate([f64::NAN, 0.0, 0.0]));
    assert!(m.contains("shear_rate[0]") && m.contains("finite"), "{m}");
    let m = msg(walled.set_shear_rate([1e6, 0.0, 0.0]));
    assert!(m.contains("|g| dt <= 1e-3"), "{m}");
    // xy between walls in z: a shear cell's bulk
    walled.set_shear_rate([1.0, 0.0, 0.0]).unwrap();
    walled.run(200).unwrap();
    assert!((walled.domain.tilt[0] - 200.0 * walled.dt * 6.0).abs() < 1e-12);
    let l = walled.domain.lengths();
    assert_eq!(walled.wall_area(1), l.x * l.y);
    // the walls are drawn as the cell's face: the parallelogram of edges a and b, counter-
    // clockwise about each wall's normal, of the area used for their stress
    let t = walled.domain.tilt[0];
    for w in [0, 1] {
        // (the upper wall moves in)
        let z = walled.walls[w].point().z;
        let p = walled.wall_polygon(w);
        let mut want = vec![
            Vec3::new(0.0, 0.0, z),
            Vec3::new(l.x, 0.0, z),
            Vec3::new(l.x + t, l.y, z),
            Vec3::new(t, l.y, z),
        ];
        if walled.walls[w].normal.z < 0.0 {
            want.reverse();
        }
        assert!(
            p.iter().zip(&want).all(|(a, b)| (*a - *b).norm() < 1e-12),
            "wall {w}: {p:?}"
        );
        let n = walled.walls[w].normal;
        let area = 0.5 * (p[1] - p[0]).cross(p[2] - p[0]).dot(n)
            + 0.5 * (p[2] - p[0]).cross(p[3] - p[0]).dot(n);
        assert!((area - l.x * l.y).abs() < 1e-12 * area, "{area}");
    }
    // a cube barely above the minimum image: the tilt would narrow its width across x below
    // 2 (2 a_max + skin) = 1.6 before a flip widens it again, so the shear is refused
    let mut small =
        Simulation::new(Vec3::ZERO, Vec3::new(1.68, 1.68, 1.68), [true; 3], 1e-4, 1).unwrap();
    small.add_species(material()).unwrap();
    small
        .add_particles(&[Vec3::new(0.8, 0.8, 0.8)], &[0.35], &[0], None)
        .unwrap();
    small.skin = 0.1;
    let m = msg(small.set_shear_rate([5.0, 0.0, 0.0]));
    assert!(
        m.contains("shear_rate")
            && m.contains("wide across axis 0")
            && m.contains("2 a_max + skin"),
        "{m}"
    );
    // a compression on top of a shear that fits narrows it past the limit: refused at the
    // step that would, before anything moves
    let mut squeezed =
        Simulation::new(Vec3::ZERO, Vec3::new(1.9, 1.9, 1.9), [true; 3], 1e-4, 1).unwrap();
    squeezed.add_species(material()).unwrap();
    squeezed
        .add_particles(&[Vec3::new(0.8, 0.8, 0.8)], &[0.35], &[0], None)
        .unwrap();
    squeezed.skin = 0.1;
    squeezed.set_shear_rate([5.0, 0.0, 0.0]).unwrap();
    squeezed.set_strain_rate(Vec3::new(-1.0, 0.0, 0.0)).unwrap();
    let m = squeezed.run(5000).unwrap_err().to_string();
    assert!(
        m.contains("strain_rate[0]") || m.contains("shear_rate"),
        "{m}"
    );
    assert!(squeezed.domain.width(0) >= 1.6);
    // a larger dt is checked at the run, as for a strain rate
    let mut fast = periodic_box(material(), Isa::detect(), 1);
    fast.set_shear_rate([9.0, 0.0, 0.0]).unwrap();
    fast.dt = 9e-4;
    let m = fast.run(1).unwrap_err().to_string();
    assert!(m.contains("shear_rate[0] (xy)"), "{m}");
    let mut empty =
        Simulation::new(Vec3::ZERO, Vec3::new(5.0, 4.0, 5.0), [true; 3], 1e-3, 1).unwrap();
    empty.set_shear_rate([0.5, 0.0, 0.0]).unwrap();
    empty.run(1500).unwrap();
    // 0.75 of strain: 3 m of tilt along x over 4 m, flipped by the 5 m of x to -2
    assert!(
        (empty.domain.tilt[0] + 2.0).abs() < 1e-9,
        "{:?}",
        empty.domain
    );
}

/// A sphere squeezed between two planes, at rest: the volume average over the slab the planes
/// bound, (1/V) sum l (x) f with the wall contacts' branch to the planes (a - delta), is the
/// planes' traction f/A exactly (the divergence theorem), with or without adhesion. (The
/// branch to the middle of the overlap, a - delta/2, gave (a - delta/2)/(a - delta) times it.)
#[test]
fn a_squeezed_sphere_has_the_walls_traction_as_its_volume_average() {
    for kc in [0.0, 2.0e4] {
        let (a, delta) = (0.5, 0.01);
        let l = 4.0;
        let mut sim = Simulation::new(
            Vec3::ZERO,
            Vec3::new(l, l, 2.0 * a),
            [true, true, false],
            1e-4,
            1,
        )
        .unwrap();
        let m = Material {
            k1: 1.0e4,
            k2: 1.0e4,
            kc,
            density: 1.0,
            ..Default::default()
        };
        sim.add_species(m).unwrap();
        sim.add_particles(&[Vec3::new(2.0, 2.0, a)], &[a], &[0], None)
            .unwrap();
        let e = Vec3::new(0.0, 0.0, 1.0);
        sim.add_wall(e, e * delta, WallMotion::Fixed, m).unwrap();
        sim.add_wall(-e, e * (2.0 * a - delta), WallMotion::Fixed, m)
            .unwrap();
        sim.prepare().unwrap();
        let f = sim.walls[0].force.z.abs();
        assert!((f - 1.0e4 * delta).abs() < 1e-9, "{f}");
        let v = measure::volume(&sim);
        assert!((v - l * l * (2.0 * a - 2.0 * delta)).abs() < 1e-12 * v);
        let (c, _) = measure::stress(&sim);
        let traction = f / (l * l);
        assert!(
            (c[2][2] - traction).abs() < 1e-12 * traction,
            "{} {traction}",
            c[2][2]
        );
        let shares = measure::particle_stress(&sim).0;
        assert!((shares[0][2][2] / v - traction).abs() < 1e-12 * traction);
    }
}

/// After an edit that stales the list, a compute and then a run (or a heal and a run) give the
/// run without the compute bit for bit, for one thread and two.
#[test]
fn a_run_after_a_compute_on_an_edited_state_is_the_run_without_it() {
    for threads in [1, 2] {
        let mut runs = Vec::new();
        for (compute, heal_too) in [(false, false), (true, false), (false, true), (true, true)] {
            let mut s = dense_gas_after(5, 40);
            s.set_threads(threads).unwrap();
            s.parallel_min_particles = 0;
            let moved: Vec<Vec3> = s
                .particles
                .pos
                .iter()
                .map(|&x| x * 0.98 + Vec3::new(0.1, 0.0, 0.0))
                .collect();
            s.set_positions(&moved).unwrap();
            if compute {
                s.prepare_for_compute().unwrap();
                let _ = measure::stress(&s);
            }
            if heal_too {
                heal(&mut s, 50.0, HealSelector::All, false).unwrap();
            }
            s.run(40).unwrap();
            let mut v: Vec<(u64, [u64; 3])> = (0..s.particles.len())
                .map(|i| {
                    (
                        s.particles.id[i],
                        s.particles.vel[i].to_array().map(f64::to_bits),
                    )
                })
                .collect();
            v.sort();
            runs.push((heal_too, v));
        }
        assert!(
            runs[0].1 == runs[1].1,
            "{threads} threads: the compute left a trace"
        );
        assert!(
            runs[2].1 == runs[3].1,
            "{threads} threads: the compute left a trace before a heal"
        );
        assert!(runs[0].1 != runs[2].1, "the heal changed nothing");
    }
}

#[test]
fn the_modes_masses_of_two_equal_solid_spheres() {
    // closed form for equal solid spheres (I = 2/5 m a^2, d* = a): the contact point of the
    // tangential mode moves with both spins, 1/m_t = 2/m + 2 a^2/I = 7/m, so m_t = 2/7 m_red;
    // rolling and torsion, 1/m_rot = a^2 2/I = 5/m; against a wall (d* = 2a): 3.5/m and 10/m
    use sinterdem_core::sim::PairInertia;
    let (m, a) = (3.0e-12, 5.0e-6);
    let one = (m, a, 0.4 * m * a * a);
    let pair = PairInertia::of_pair(one, one);
    let rel = |x: f64, y: f64| ((x - y) / y).abs();
    assert!(rel(pair.m_red, m / 2.0) < 1e-15);
    assert!(rel(1.0 / pair.inv_m_t, 2.0 / 7.0 * pair.m_red) < 1e-15);
    assert!(rel(pair.inv_m_rot, 5.0 / m) < 1e-15);
    let wall = PairInertia::with_rigid(one, None);
    assert!(rel(wall.m_red, m) < 1e-15);
    assert!(rel(wall.inv_m_t, 3.5 / m) < 1e-15);
    assert!(rel(wall.inv_m_rot, 10.0 / m) < 1e-15);
    // a frozen sphere of the same size: d* = a, 1/m_rot = a^2/I = 2.5/m (not the wall's 10/m)
    let frozen = PairInertia::with_rigid(one, Some(a));
    assert!(rel(frozen.inv_m_rot, 2.5 / m) < 1e-15);
    assert!(rel(frozen.inv_m_t, 3.5 / m) < 1e-15);
    // rolling is stiffest against a large partner: d*^2 (1/I_i + 1/I_j) grows with a_j
    let big = (27.0 * m, 3.0 * a, 0.4 * 27.0 * m * 9.0 * a * a);
    assert!(PairInertia::of_pair(one, big).inv_m_rot > pair.inv_m_rot);
}
