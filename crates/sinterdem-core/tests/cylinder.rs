//! Cylindrical walls: a die, a drum, a post (`Simulation::add_cylinder`).
//!
//! References: the closed-form geometry of a sphere against a circular cylinder (the overlap
//! is a_i minus the distance from the surface along the radius), static equilibrium of a
//! sphere resting in a die under gravity (k delta = m g), an elastic head-on rebound from a
//! post (speed kept, direction reversed), the energy ledger (the wall's work, booked from its
//! torque and spin, against the loss tally, which books each loss where it happens), the
//! straight-through run (restart and thread contracts) and pi R^2 H for the volume.
use sinterdem_core::boundary::{Servo, WallMotion};
use sinterdem_core::contact::sphere_cylinder;
use sinterdem_core::io::restart;
use sinterdem_core::material::{CoulombLimit, Material};
use sinterdem_core::measure;
use sinterdem_core::rng::Rng;
use sinterdem_core::{Simulation, Vec3};

mod common;

/// Frictional, rolling-resistant and damped; linear normal force (k1 = k2, no adhesion).
fn material() -> Material {
    Material {
        k2: 1.0e4,
        kc: 0.0,
        phi_f: 0.05,
        coulomb: CoulombLimit::AbsNormalForce,
        ..common::material()
    }
}

fn stored_energy(sim: &Simulation) -> f64 {
    let (t, r) = measure::kinetic_energy(sim);
    t + r + measure::elastic_energy_total(sim) + measure::gravity_energy(sim)
}

#[test]
fn a_sphere_against_a_cylinder_overlaps_by_its_radius_less_its_distance_from_the_surface() {
    // inside, radius 1: a centre 0.7 from the axis, radius 0.4: 0.1 into the wall
    let g = sphere_cylinder(Vec3::new(0.0, 0.7, 0.0), 0.4, 1.0, true).unwrap();
    assert!((g.delta - 0.1).abs() < 1e-15, "{}", g.delta);
    assert_eq!(g.n.to_array(), [0.0, -1.0, 0.0]);
    assert!((g.l_i - 0.35).abs() < 1e-15 && g.l_j == 0.0);
    assert_eq!((g.d_star, g.inv_d_star), (0.8, 1.25));
    // a post of radius 1: a centre 1.2 from the axis, radius 0.3
    let d = Vec3::new(1.2 * 0.6, 1.2 * 0.8, 0.0);
    let g = sphere_cylinder(d, 0.3, 1.0, false).unwrap();
    assert!((g.delta - 0.1).abs() < 1e-15, "{}", g.delta);
    assert!((g.n - Vec3::new(0.6, 0.8, 0.0)).norm() < 1e-15);
    // apart, and on the axis (no normal)
    assert!(sphere_cylinder(Vec3::new(0.5, 0.0, 0.0), 0.4, 1.0, true).is_none());
    assert!(sphere_cylinder(Vec3::new(1.5, 0.0, 0.0), 0.4, 1.0, false).is_none());
    assert!(sphere_cylinder(Vec3::ZERO, 2.0, 1.0, true).is_none());
}

/// A die along z (periodic), centre (2, 2), radius 1.5, in a box bounded in x and y.
fn die(dt: f64) -> Simulation {
    let mut sim = Simulation::new(
        Vec3::ZERO,
        Vec3::new(4.0, 4.0, 2.0),
        [false, false, true],
        dt,
        1,
    )
    .unwrap();
    sim.add_species(material()).unwrap();
    sim.add_cylinder(
        2,
        Vec3::new(2.0, 2.0, 0.0),
        1.5,
        true,
        WallMotion::Fixed,
        material(),
    )
    .unwrap();
    sim
}

#[test]
fn a_sphere_rests_in_a_die_where_its_overlap_carries_its_weight() {
    let mut sim = die(1e-4);
    let m = Material {
        gamma_b: 5.0,
        ..material()
    };
    sim.set_species_material(0, m).unwrap();
    let a = 0.3;
    sim.add_particles(&[Vec3::new(2.0, 1.0, 1.0)], &[a], &[0], None)
        .unwrap();
    sim.gravity = Vec3::new(0.0, -10.0, 0.0);
    sim.run(40_000).unwrap();
    let p = &sim.particles;
    let mg = p.mass[0] * 10.0;
    let delta = mg / material().k2;
    // at rest at the bottom: on the vertical through the axis, k delta = m g
    let (x, y) = (p.pos[0].x, p.pos[0].y);
    assert!((x - 2.0).abs() < 1e-9, "x {x}");
    let expected = 2.0 - (1.5 - a + delta);
    assert!((y - expected).abs() < 1e-9 * mg, "y {y} against {expected}");
    let wall = &sim.walls[0];
    assert!(
        (wall.pressing - mg).abs() < 1e-6 * mg,
        "{} against {mg}",
        wall.pressing
    );
    assert!((wall.force - Vec3::new(0.0, -mg, 0.0)).norm() < 1e-6 * mg);
    // the lateral area over the periodic length, and the stress on it
    let area = 2.0 * std::f64::consts::PI * 1.5 * 2.0;
    assert!((sim.wall_area(0) - area).abs() < 1e-12 * area);
    assert!((wall.normal_stress(area) - mg / area).abs() < 1e-6 * mg / area);
    assert!((measure::volume(&sim) - std::f64::consts::PI * 1.5 * 1.5 * 2.0).abs() < 1e-12);
}

#[test]
fn an_elastic_sphere_rebounds_head_on_from_a_post_at_its_speed() {
    let mut sim = Simulation::new(
        Vec3::ZERO,
        Vec3::new(4.0, 4.0, 2.0),
        [false, false, true],
        1e-4,
        1,
    )
    .unwrap();
    let m = Material {
        gamma_n: 0.0,
        k_s: 0.0,
        gamma_t: 0.0,
        mu_s: 0.0,
        mu_d: 0.0,
        k_r: 0.0,
        gamma_r: 0.0,
        k_o: 0.0,
        gamma_o: 0.0,
        ..material()
    };
    sim.add_species(m).unwrap();
    sim.add_cylinder(
        2,
        Vec3::new(2.0, 2.0, 0.0),
        0.5,
        false,
        WallMotion::Fixed,
        m,
    )
    .unwrap();
    // along the diagonal towards the axis
    let e = Vec3::new(1.0, 1.0, 0.0) * (0.5f64).sqrt();
    let v0 = -e * 0.5;
    sim.add_particles(
        &[Vec3::new(2.0, 2.0, 0.5) + e * 1.2],
        &[0.3],
        &[0],
        Some(&[v0]),
    )
    .unwrap();
    sim.run(20_000).unwrap();
    let v = sim.particles.vel[0];
    // (velocity Verlet keeps a spring's energy to O((omega dt)^2), omega dt = 0.03 here)
    assert!((v + v0).norm() < 2e-4 * v0.norm(), "{:?}", v.to_array());
    assert!(v.cross(e).norm() < 1e-12, "head on: {:?}", v.to_array());
    assert!(sim.particles.omega[0].norm() < 1e-12);
    assert!(sim.walls[0].pressing == 0.0, "out of contact at the end");
}

/// 60 spheres in a die that spins at 3 rad/s under gravity across its axis: a rotating drum.
fn drum(dt: f64, threads: usize) -> Simulation {
    let mut sim = die(dt);
    sim.set_threads(threads).unwrap();
    // (60 particles: parallel loops only when told to run them at any size)
    sim.parallel_min_particles = 0;
    let mut rng = Rng::new(7);
    let (mut pos, mut radius) = (Vec::new(), Vec::new());
    for i in 0..5 {
        for j in 0..4 {
            for k in 0..3 {
                let x = 1.2 + 0.4 * i as f64;
                let y = 1.2 + 0.4 * j as f64;
                let z = 0.35 + 0.65 * k as f64;
                pos.push(Vec3::new(x, y, z));
                radius.push(0.16 + 0.03 * rng.uniform());
            }
        }
    }
    let species = vec![0; pos.len()];
    sim.add_particles(&pos, &radius, &species, None).unwrap();
    sim.gravity = Vec3::new(0.0, -10.0, 0.0);
    sim.set_wall_spin(0, 3.0).unwrap();
    sim
}

#[test]
fn a_spinning_drum_books_its_work_and_the_losses_match_the_ledger() {
    let mut gaps = Vec::new();
    for dt in [1e-4, 5e-5] {
        let mut sim = drum(dt, 1);
        sim.prepare().unwrap();
        let e0 = stored_energy(&sim);
        sim.track_losses = true;
        sim.run((1.0 / dt) as u64).unwrap();
        let (t, r) = measure::kinetic_energy(&sim);
        let stored = t + r + measure::elastic_energy_total(&sim) + measure::gravity_energy(&sim);
        let work = sim.walls[0].work;
        let res = e0 + measure::external_work(&sim) - stored;
        let gap = (sim.losses.total() - res).abs() / res;
        // the drum drives the bed: its work is most of what is dissipated
        assert!(work > 0.5 * res, "drum work {work} against residual {res}");
        assert!(sim.walls[0].torque != 0.0);
        assert!(sim.losses.friction > 0.05 * res, "{:?}", sim.losses);
        gaps.push(gap);
    }
    // 3.0e-3 and 1.6e-3 when written, 1.3e-3 at dt = 2.5e-5: first order in dt, as for the
    // same bed settling in a square box of planes (8.6e-3, 4.1e-3, 2.0e-3): the tally's error
    // at impacts, not the cylinder's (without spin the drum gives 5.8e-3, 2.7e-3, 1.3e-3)
    assert!(gaps[1] < 0.6 * gaps[0], "the gap shrinks with dt: {gaps:?}");
    assert!(gaps[0] < 5e-3, "{gaps:?}");
}

fn assert_same_bits(a: &Simulation, b: &Simulation) {
    let bits = |v: &[Vec3]| {
        v.iter()
            .flat_map(|x| x.to_array().map(f64::to_bits))
            .collect::<Vec<u64>>()
    };
    let (pa, pb) = (&a.particles, &b.particles);
    assert_eq!(pa.id, pb.id);
    for (x, y) in [
        (&pa.pos, &pb.pos),
        (&pa.vel, &pb.vel),
        (&pa.omega, &pb.omega),
    ] {
        assert!(bits(x) == bits(y));
    }
    assert_eq!(a.walls, b.walls);
    assert_eq!(measure::contacts(a), measure::contacts(b));
}

#[test]
fn a_drum_gives_the_same_bits_for_two_threads_and_across_a_restart() {
    let (mut one, mut two) = (drum(1e-4, 1), drum(1e-4, 2));
    one.run(1500).unwrap();
    let bytes = restart::to_bytes(&one, b"");
    let (mut resumed, _) = restart::from_bytes(&bytes).unwrap();
    assert_eq!(resumed.walls, one.walls);
    for s in [&mut one, &mut resumed] {
        s.run(1500).unwrap();
    }
    two.run(3000).unwrap();
    assert_same_bits(&one, &two);
    assert_same_bits(&one, &resumed);
    assert!(one.walls[0].work > 0.0);

    // an unknown shape code is refused by name (the wall section ends 34 bytes before format
    // 11's prune reach (8 bytes) and the metadata's 8-byte length: code, radius, side, spin,
    // pressing force, torque)
    let mut bad = bytes.clone();
    let at = bad.len() - 8 - 8 - 34;
    assert_eq!(bad[at], 1);
    bad[at] = 7;
    let crc = crc32fast::hash(&bad[24..]);
    bad[20..24].copy_from_slice(&crc.to_le_bytes());
    let err = restart::from_bytes(&bad).unwrap_err().to_string();
    assert!(err.contains("wall 0: unknown shape code 7"), "{err}");
    // a radius that is no number
    let mut bad = bytes;
    bad[at + 1..at + 9].copy_from_slice(&f64::NAN.to_le_bytes());
    let crc = crc32fast::hash(&bad[24..]);
    bad[20..24].copy_from_slice(&crc.to_le_bytes());
    let err = restart::from_bytes(&bad).unwrap_err().to_string();
    assert!(err.contains("cylinder radius NaN"), "{err}");
    // an axis that is no point, and a die moved out of the box
    for (origin, what) in [
        (Vec3::new(f64::NAN, 2.0, 0.0), "point of its axis"),
        (Vec3::new(1.0, 2.0, 0.0), "does not fit in the box"),
    ] {
        let mut moved = drum(1e-4, 1);
        moved.walls[0].origin = origin;
        let bytes = restart::to_bytes(&moved, b"");
        let err = restart::from_bytes(&bytes).unwrap_err().to_string();
        assert!(err.contains(what), "{err}");
    }
}

#[test]
fn a_servo_on_a_cylinder_holds_a_confining_pressure() {
    // a triaxial cell: a cylinder along z between two fixed plates
    let (h, r0) = (3.0, 1.8);
    let mut sim = Simulation::new(
        Vec3::ZERO,
        Vec3::new(4.0, 4.0, h),
        [false, false, false],
        1e-4,
        1,
    )
    .unwrap();
    let m = Material {
        gamma_b: 1.0,
        ..material()
    };
    sim.add_species(m).unwrap();
    let z = Vec3::new(0.0, 0.0, 1.0);
    sim.add_wall(z, Vec3::ZERO, WallMotion::Fixed, m).unwrap();
    sim.add_wall(-z, z * h, WallMotion::Fixed, m).unwrap();
    let target = 20.0;
    let servo = WallMotion::Servo(Servo {
        target,
        start: 0.0,
        ramp_time: 0.2,
        gain: 2e-2,
        max_speed: 0.3,
    });
    let c = sim
        .add_cylinder(2, Vec3::new(2.0, 2.0, 0.0), r0, true, servo, m)
        .unwrap();
    let mut rng = Rng::new(3);
    let (mut pos, mut radius) = (Vec::new(), Vec::new());
    for i in 0..7 {
        for j in 0..7 {
            for k in 0..6 {
                let p = Vec3::new(
                    2.0 + 0.42 * (i as f64 - 3.0),
                    2.0 + 0.42 * (j as f64 - 3.0),
                    0.3 + 0.48 * k as f64,
                );
                if sim.walls[c].radial(p).norm() < r0 - 0.25 {
                    pos.push(p);
                    radius.push(0.18 + 0.02 * rng.uniform());
                }
            }
        }
    }
    let species = vec![0; pos.len()];
    sim.add_particles(&pos, &radius, &species, None).unwrap();
    sim.run(50_000).unwrap();
    let w = &sim.walls[c];
    let r = w.radius().unwrap();
    let area = 2.0 * std::f64::consts::PI * r * h;
    assert!((sim.wall_area(c) - area).abs() < 1e-12 * area);
    let sigma = w.normal_stress(area);
    assert!(
        (sigma - target).abs() < 0.05 * target,
        "sigma {sigma} against {target}"
    );
    assert!(r < r0 - 0.05, "the cylinder narrowed: {r}");
    assert!((w.offset - (r0 - r)).abs() < 1e-12);
    let v = measure::volume(&sim);
    assert!((v - std::f64::consts::PI * r * r * h).abs() < 1e-12 * v);
    // the plates across it take its cross-section for their stress (a die's punch), and are
    // drawn as it: 48 corners on its circle, counter-clockwise about each plate's normal
    let section = std::f64::consts::PI * r * r;
    assert!((sim.wall_area(0) - section).abs() < 1e-12 * section);
    for plate in [0, 1] {
        let poly = sim.wall_polygon(plate);
        assert_eq!(poly.len(), 48);
        let n = sim.walls[plate].normal;
        for (q, p) in poly.iter().enumerate() {
            assert!((sim.walls[c].radial(*p).norm() - r).abs() < 1e-12);
            assert_eq!(p.z, sim.walls[plate].point().z);
            let next = poly[(q + 1) % 48];
            let centre = Vec3::new(2.0, 2.0, p.z);
            assert!((*p - centre).cross(next - centre).dot(n) > 0.0);
        }
    }
}

#[test]
fn cylinders_that_cannot_be_are_refused_by_name() {
    let mut sim = Simulation::new(
        Vec3::ZERO,
        Vec3::new(4.0, 4.0, 2.0),
        [true, false, true],
        1e-4,
        1,
    )
    .unwrap();
    sim.add_species(material()).unwrap();
    let c = Vec3::new(2.0, 2.0, 1.0);
    let fixed = WallMotion::Fixed;
    // along z, x is periodic; along x, y and z are bounded... z is periodic
    let err = sim
        .add_cylinder(2, c, 1.0, true, fixed, material())
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("cylinder axis") && err.contains("axis x is periodic"),
        "{err}"
    );
    let err = sim
        .add_cylinder(0, c, 1.0, true, fixed, material())
        .unwrap_err()
        .to_string();
    assert!(err.contains("axis z is periodic"), "{err}");
    let mut sim = die(1e-4);
    for (r, what) in [(-1.0, "cylinder radius"), (f64::NAN, "cylinder radius")] {
        let err = sim
            .add_cylinder(2, c, r, true, fixed, material())
            .unwrap_err()
            .to_string();
        assert!(err.contains(what) && err.contains("> 0"), "{err}");
    }
    let err = sim
        .add_cylinder(2, c, 2.5, true, fixed, material())
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("cylinder radius") && err.contains("at most 2e0"),
        "{err}"
    );
    let err = sim
        .add_cylinder(3, c, 1.0, true, fixed, material())
        .unwrap_err()
        .to_string();
    assert!(err.contains("cylinder axis"), "{err}");
    // a post may stand anywhere across its axis
    let post = sim
        .add_cylinder(2, c, 0.3, false, fixed, material())
        .unwrap();
    let plane = sim
        .add_wall(Vec3::new(1.0, 0.0, 0.0), Vec3::ZERO, fixed, material())
        .unwrap();
    let err = sim.set_wall_spin(plane, 1.0).unwrap_err().to_string();
    assert!(
        err.contains("spin") && err.contains("a plane does not spin"),
        "{err}"
    );
    assert!(sim.set_wall_spin(post, f64::NAN).is_err());
    // a particle outside the die, and one inside the post
    sim.add_particles(&[Vec3::new(0.5, 0.5, 1.0)], &[0.3], &[0], None)
        .unwrap();
    let err = sim.run(1).unwrap_err().to_string();
    assert!(
        err.contains("behind wall 0") && err.contains("outside the cylinder"),
        "{err}"
    );
    let mut sim = die(1e-4);
    sim.add_cylinder(2, c, 0.3, false, fixed, material())
        .unwrap();
    sim.add_particles(&[Vec3::new(2.1, 2.0, 1.0)], &[0.25], &[0], None)
        .unwrap();
    let err = sim.run(1).unwrap_err().to_string();
    assert!(
        err.contains("behind wall 1") && err.contains("inside the post"),
        "{err}"
    );
}

#[test]
fn a_cylinder_closed_by_its_motion_stops_the_run_by_name() {
    use sinterdem_core::boundary::Displacement;
    let mut sim = die(1e-4);
    // (a box without particles only counts the time)
    sim.add_particles(&[Vec3::new(2.0, 2.0, 1.0)], &[0.3], &[0], None)
        .unwrap();
    sim.set_wall_motion(
        0,
        WallMotion::Prescribed(Displacement::Linear { velocity: 100.0 }),
    )
    .unwrap();
    let err = sim.run(1000).unwrap_err().to_string();
    assert!(
        err.contains("wall 0 (a cylinder) has moved to radius"),
        "{err}"
    );
    assert!(
        (140..=151).contains(&sim.step),
        "stopped in the step that closed it"
    );
}

#[test]
fn a_post_in_a_die_leaves_an_annulus_for_the_volume_and_the_plates() {
    let mut sim = Simulation::new(
        Vec3::ZERO,
        Vec3::new(4.0, 4.0, 3.0),
        [false, false, false],
        1e-4,
        1,
    )
    .unwrap();
    sim.add_species(material()).unwrap();
    let z = Vec3::new(0.0, 0.0, 1.0);
    let fixed = WallMotion::Fixed;
    sim.add_wall(z, Vec3::ZERO, fixed, material()).unwrap();
    sim.add_wall(-z, z * 3.0, fixed, material()).unwrap();
    let c = Vec3::new(2.0, 2.0, 0.0);
    sim.add_cylinder(2, c, 1.8, true, fixed, material())
        .unwrap();
    sim.add_cylinder(2, c, 0.5, false, fixed, material())
        .unwrap();
    let annulus = std::f64::consts::PI * (1.8 * 1.8 - 0.5 * 0.5);
    for plate in [0, 1] {
        assert!((sim.wall_area(plate) - annulus).abs() < 1e-12 * annulus);
    }
    assert!((measure::volume(&sim) - 3.0 * annulus).abs() < 1e-12 * annulus);
    // the die's lateral area between the plates, and the post's
    let die = 2.0 * std::f64::consts::PI * 1.8 * 3.0;
    assert!((sim.wall_area(2) - die).abs() < 1e-12 * die);
}
