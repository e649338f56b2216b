//! A restart file with a valid checksum whose values the API would refuse (edited by hand, or
//! written by a broken build) is refused at load with `Error::Restart`, naming the field and
//! its range; the same file unedited loads.
//!
//! Reference: the API's own refusals (`add_wall`, `WallMotion::validate`, `add_particles`'
//! ids and masses, `Particles::sphere_mass`, a rebuild's 2 (2 a_max + skin) along each periodic
//! axis with `Domain::width` for a tilted cell). Each file is made by editing the in-memory
//! simulation before `restart::to_bytes`, which writes what it is given.
use sinterdem_core::boundary::{Displacement, Servo, WallMotion};
use sinterdem_core::io::restart;
use sinterdem_core::material::Material;
use sinterdem_core::rng::Rng;
use sinterdem_core::{Error, Simulation, Vec3};

mod common;
use common::material;

/// A jittered lattice of overlapping spheres (spacing 0.95, radii 0.48 to 0.52) with random
/// velocities, periodic along `periodic`, between a fixed floor and a wall moving in along
/// each bounded axis, both touching the outer layers: pairs and wall contacts with history
/// once it has run.
fn gas(periodic: [bool; 3], l: [f64; 3], seed: u64) -> Simulation {
    let spacing = 0.95;
    let mut rng = Rng::new(seed);
    let mut sim = Simulation::new(Vec3::ZERO, Vec3::from_array(l), periodic, 1.0e-4, seed).unwrap();
    sim.add_species(material()).unwrap();
    let span = |k: usize| if periodic[k] { l[k] } else { l[k] - spacing };
    let count: Vec<usize> = (0..3)
        .map(|k| (span(k) / spacing).floor() as usize)
        .collect();
    let mut pos = Vec::new();
    for ix in 0..count[0] {
        for iy in 0..count[1] {
            for iz in 0..count[2] {
                let mut p = [0.0; 3];
                for (k, &i) in [ix, iy, iz].iter().enumerate() {
                    let off = if periodic[k] { 0.0 } else { 0.5 * spacing };
                    p[k] = off
                        + (i as f64 + 0.5) * span(k) / count[k] as f64
                        + 0.02 * (rng.uniform() - 0.5);
                }
                pos.push(Vec3::from_array(p));
            }
        }
    }
    let radius: Vec<f64> = pos.iter().map(|_| 0.48 + 0.04 * rng.uniform()).collect();
    let vel: Vec<Vec3> = pos
        .iter()
        .map(|_| Vec3::new(rng.normal(), rng.normal(), rng.normal()) * 0.3)
        .collect();
    sim.add_particles(&pos, &radius, &vec![0; pos.len()], Some(&vel))
        .unwrap();
    for k in (0..3).filter(|&k| !periodic[k]) {
        let mut e = Vec3::ZERO;
        e.set(k, 1.0);
        // (0.55 in from the box: the outer layers already touch them)
        sim.add_wall(e, e * 0.55, WallMotion::Fixed, material())
            .unwrap();
        let motion = WallMotion::Prescribed(Displacement::Linear { velocity: 0.3 });
        sim.add_wall(-e, e * (l[k] - 0.55), motion, material())
            .unwrap();
    }
    sim
}

/// Periodic in x and y, walls across z; run 20 steps.
fn walled() -> Simulation {
    let mut s = gas([true, true, false], [6.4, 4.6, 6.0], 3);
    s.run(20).unwrap();
    s
}

fn load(s: &Simulation) -> sinterdem_core::Result<Simulation> {
    restart::from_bytes(&restart::to_bytes(s, b"")).map(|(sim, _)| sim)
}

/// The file of `s` is refused as a restart error whose message holds each of `words`.
#[track_caller]
fn refused(s: &Simulation, words: &[&str]) -> String {
    let err = match load(s) {
        Ok(_) => panic!("loaded; expected a refusal naming {words:?}"),
        Err(e) => e,
    };
    assert!(matches!(err, Error::Restart(_)), "{err:?}");
    let msg = err.to_string();
    for w in words {
        assert!(msg.contains(w), "{w:?} not in: {msg}");
    }
    msg
}

/// Edits a copy of `base` with `spoil` and checks that its file is refused by name.
#[track_caller]
fn check(base: &Simulation, spoil: impl Fn(&mut Simulation), words: &[&str]) {
    let mut s = clone(base);
    spoil(&mut s);
    refused(&s, words);
}

/// A copy of a simulation through its own restart (the state is not `Clone`).
fn clone(s: &Simulation) -> Simulation {
    load(s).unwrap()
}

#[test]
fn the_unedited_files_load_and_continue() {
    let s = walled();
    assert!(s.pairs.hist.contacts() > 10, "{}", s.pairs.hist.contacts());
    assert!(s.wall_lists.iter().map(|l| l.hist.len()).sum::<usize>() > 5);
    let mut back = load(&s).unwrap();
    back.run(5).unwrap();
    // a state that grew and one whose density changed: masses follow the radius and density
    let mut g = walled();
    g.growth_rate = 1.05f64.ln() / (100.0 * g.dt);
    g.run(30).unwrap();
    load(&g).unwrap().run(3).unwrap();
    let mut d = walled();
    let m = Material {
        density: 2.7,
        ..material()
    };
    d.set_species_material(0, m).unwrap();
    load(&d).unwrap().run(3).unwrap();
    // never run (no list yet), and an empty one
    load(&gas([true, true, false], [6.4, 4.6, 6.0], 4)).unwrap();
    let mut e = Simulation::new(Vec3::ZERO, Vec3::new(1.0, 1.0, 1.0), [true; 3], 1e-4, 1).unwrap();
    e.add_species(material()).unwrap();
    e.skin = 3.0; // no particles: nothing to hold yet
    load(&e).unwrap();
}

#[test]
fn a_skin_the_periodic_box_cannot_hold_is_refused() {
    // y is 4.6 long: 2 (2 a_max + skin) <= 4.6 needs skin <= 2.3 - 2 a_max ~ 1.26
    let s = walled();
    let mut big = clone(&s);
    big.skin = 1.5;
    refused(&big, &["skin 1.5e0 m", "axis 1", "2 (2 a_max + skin)"]);
    let mut ok = clone(&s);
    ok.skin = 1.0;
    load(&ok).unwrap();
    // a list never built: the next step's rebuild would refuse it with the radii now
    let mut fresh = gas([true, true, false], [6.4, 4.6, 6.0], 4);
    fresh.skin = 1.5;
    refused(&fresh, &["skin 1.5e0 m", "axis 1"]);
    // a tilted cell: its width across the faces, not its length, must hold it
    let mut cube = gas([true; 3], [9.5; 3], 5);
    cube.run(5).unwrap();
    let a_max = cube.particles.radius.iter().cloned().fold(0.0, f64::max);
    cube.domain.tilt = [4.0, 0.0, 0.0];
    let w = cube.domain.width(0);
    assert!(w < 9.0, "{w}");
    cube.skin = 0.25 * (w + 9.5) - 2.0 * a_max; // fits the length 9.5, not the width
    let skin = cube.skin;
    refused(&cube, &["skin", "axis 0", "width across its faces"]);
    cube.domain.tilt = [0.0; 3];
    assert_eq!(load(&cube).unwrap().skin, skin);
}

#[test]
fn non_finite_forces_histories_and_rebuild_references_are_refused() {
    let s = walled();
    let wall = (0..s.walls.len())
        .find(|&k| !s.wall_lists[k].hist.is_empty())
        .unwrap();
    let nan = f64::NAN;
    check(
        &s,
        |s: &mut Simulation| s.particles.force[0] = Vec3::new(nan, 0.0, 0.0),
        &["particle 0", "force or torque not finite"],
    );
    check(
        &s,
        |s: &mut Simulation| s.particles.torque[3].z = f64::INFINITY,
        &["particle 3", "force or torque not finite"],
    );
    check(
        &s,
        |s: &mut Simulation| s.pairs.hist.delta_max.iter_mut().for_each(|x| *x = nan),
        &["pair list entry", "delta_max NaN: a finite number >= 0"],
    );
    check(
        &s,
        |s: &mut Simulation| s.pairs.hist.kc.iter_mut().for_each(|x| *x = -1.0),
        &["pair list entry", "kc -1e0: a finite number >= 0"],
    );
    check(
        &s,
        |s: &mut Simulation| s.pairs.hist.xi_t[1].iter_mut().for_each(|x| *x = nan),
        &["pair list entry", "spring xi_t", "finite"],
    );
    check(
        &s,
        |s: &mut Simulation| s.pairs.hist.xi_o.iter_mut().for_each(|x| *x = nan),
        &["pair list entry", "spring xi_o"],
    );
    check(
        &s,
        move |s: &mut Simulation| s.wall_lists[wall].hist[0].normal.delta_max = -1e-3,
        &["contact 0", "delta_max -1e-3"],
    );
    check(
        &s,
        move |s: &mut Simulation| s.wall_lists[wall].hist[0].normal.kc = nan,
        &["contact 0", "kc NaN"],
    );
    check(
        &s,
        move |s: &mut Simulation| s.wall_lists[wall].hist[0].xi_r.y = f64::INFINITY,
        &["contact 0", "spring xi_r"],
    );
    check(
        &s,
        move |s: &mut Simulation| s.wall_lists[wall].force[0].x = nan,
        &["contact 0", "force", "branch vector"],
    );
    check(
        &s,
        |s: &mut Simulation| restart::internals(s).pos_ref[2].y = nan,
        &["rebuild reference position 2", "finite"],
    );
    check(
        &s,
        |s: &mut Simulation| restart::internals(s).radius_ref[1] = -0.5,
        &["rebuild reference radius 1", "a finite number >= 0"],
    );
    check(
        &s,
        |s: &mut Simulation| restart::internals(s).radius_ref[1] = nan,
        &["rebuild reference radius 1"],
    );
    check(
        &s,
        |s: &mut Simulation| restart::internals(s).wall_ref[0] = f64::INFINITY,
        &["rebuild reference offset of wall 0", "a finite number"],
    );
    check(
        &s,
        |s: &mut Simulation| *restart::internals(s).force_dt = nan,
        &["force_dt", "a finite number >= 0"],
    );
    check(
        &s,
        |s: &mut Simulation| *restart::internals(s).force_dt = -1e-4,
        &["force_dt", "-1e-4"],
    );
}

#[test]
fn walls_the_api_would_refuse_are_refused() {
    let s = walled();
    let nan = f64::NAN;
    let servo = |gain: f64, max_speed: f64| {
        WallMotion::Servo(Servo {
            target: 20.0,
            start: 0.0,
            ramp_time: 0.05,
            gain,
            max_speed,
        })
    };
    check(
        &s,
        |s: &mut Simulation| s.walls[0].normal = Vec3::ZERO,
        &["wall 0", "normal [0.0, 0.0, 0.0]", "a finite unit vector"],
    );
    check(
        &s,
        |s: &mut Simulation| s.walls[1].normal = Vec3::new(0.0, 0.0, -2.0),
        &["wall 1", "normal", "unit vector"],
    );
    check(
        &s,
        |s: &mut Simulation| s.walls[0].normal = Vec3::new(0.0, 0.0, nan),
        &["wall 0", "normal"],
    );
    // a unit normal tilted towards periodic x
    check(
        &s,
        |s: &mut Simulation| s.walls[0].normal = Vec3::new(0.6, 0.0, 0.8),
        &["wall 0", "perpendicular to every periodic axis", "axis 0"],
    );
    check(
        &s,
        |s: &mut Simulation| s.walls[1].origin.x = nan,
        &["wall 1", "point", "finite"],
    );
    check(
        &s,
        |s: &mut Simulation| s.walls[1].speed = nan,
        &["wall 1", "speed NaN: a finite number"],
    );
    check(
        &s,
        |s: &mut Simulation| s.walls[1].work = f64::INFINITY,
        &["wall 1", "work inf"],
    );
    check(
        &s,
        |s: &mut Simulation| s.walls[1].offset = nan,
        &["wall 1", "offset NaN"],
    );
    check(
        &s,
        |s: &mut Simulation| s.walls[0].force.z = nan,
        &["wall 0", "force"],
    );
    check(
        &s,
        |s: &mut Simulation| s.walls[0].area = Some(0.0),
        &["wall 0", "area 0e0: a finite number > 0"],
    );
    check(
        &s,
        |s: &mut Simulation| s.walls[0].area = Some(nan),
        &["wall 0", "area NaN"],
    );
    check(
        &s,
        move |s: &mut Simulation| s.walls[1].motion = servo(nan, 0.5),
        &["wall 1", "motion", "gain"],
    );
    check(
        &s,
        move |s: &mut Simulation| s.walls[1].motion = servo(-1.0, 0.5),
        &["wall 1", "motion", "gain"],
    );
    check(
        &s,
        move |s: &mut Simulation| s.walls[1].motion = servo(1e-3, 0.0),
        &["wall 1", "motion", "max_speed"],
    );
    check(
        &s,
        |s: &mut Simulation| {
            s.walls[1].motion = WallMotion::Prescribed(Displacement::CosineRamp {
                amplitude: 0.1,
                period: 0.0,
            })
        },
        &["wall 1", "motion", "period"],
    );
    check(
        &s,
        |s: &mut Simulation| {
            s.walls[1].motion = WallMotion::Prescribed(Displacement::Linear { velocity: nan })
        },
        &["wall 1", "motion", "velocity"],
    );
    // a given area and a valid servo load
    let mut ok = clone(&s);
    ok.walls[0].area = Some(20.0);
    ok.walls[1].motion = servo(1e-3, 0.5);
    load(&ok).unwrap().run(2).unwrap();
}

#[test]
fn repeated_ids_and_a_next_id_that_reuses_one_are_refused() {
    let s = walled();
    check(
        &s,
        |s: &mut Simulation| s.particles.id[1] = s.particles.id[0],
        &["particle id", "each id once"],
    );
    check(
        &s,
        |s: &mut Simulation| {
            let last = s.particles.len() - 1;
            s.particles.id[last] = s.particles.id[3];
        },
        &["held by particles 3 and", "each id once"],
    );
    check(
        &s,
        |s: &mut Simulation| {
            let top = *s.particles.id.iter().max().unwrap();
            *restart::internals(s).next_id = top;
        },
        &["next id", "greater than every particle id"],
    );
    // the next id past the largest, and a larger one, load; ids added after it are new
    let mut ok = clone(&s);
    *restart::internals(&mut ok).next_id += 10;
    let mut back = load(&ok).unwrap();
    let ids = back
        .add_particles(&[Vec3::new(1.0, 1.0, 3.0)], &[0.1], &[0], None)
        .unwrap();
    assert!(!s.particles.id.contains(&ids[0]));
}

#[test]
fn masses_that_are_not_their_spheres_are_refused() {
    let s = walled();
    check(
        &s,
        |s: &mut Simulation| s.particles.mass[0] *= 1.0 + 1e-9,
        &[
            "particle 0",
            "mass",
            "4/3 pi a^3 rho",
            "relative tolerance 1e-12",
        ],
    );
    check(
        &s,
        |s: &mut Simulation| s.particles.inertia[2] *= 2.0,
        &["particle 2", "moment of inertia", "2/5 m a^2"],
    );
    // a radius changed without its mass
    check(
        &s,
        |s: &mut Simulation| s.particles.radius[4] *= 1.01,
        &["particle 4", "those of its sphere"],
    );
    // a mass an ulp off (another build's rounding of the same formula) loads
    let mut ok = clone(&s);
    ok.particles.mass[0] = f64::from_bits(ok.particles.mass[0].to_bits() + 1);
    load(&ok).unwrap();
}

/// The prune reach the user set travels with the file (format 11; before, a loaded run pruned
/// at the automatic reach whatever was set), and the run goes on with the same bits; a reach
/// that is no length >= 0 is refused. (The automatic reach's state and the prune count are
/// not kept: a loaded run prunes at its first step, and a file written later must have the
/// uninterrupted run's bytes, which a count one higher would break.)
#[test]
fn the_prune_reach_survives_a_restart() {
    let mut a = gas([true, true, false], [6.4, 4.6, 6.0], 5);
    a.prune_skin = 0.02;
    a.run(40).unwrap();
    let mut b = load(&a).unwrap();
    assert_eq!(b.prune_skin, 0.02);
    a.run(60).unwrap();
    b.run(60).unwrap();
    assert_eq!(b.prune_reach(), a.prune_reach());
    assert_eq!(restart::to_bytes(&a, b""), restart::to_bytes(&b, b""));
    for bad in [f64::NAN, -1.0, f64::INFINITY] {
        check(&a, |s| s.prune_skin = bad, &["prune_skin", ">= 0"]);
    }
}
