//! Computes: functions of the state that never change it (they take `&Simulation`).
//! They read the forces of the last step; call `Simulation::prepare` after editing the state.
use crate::contact::{
    elastic_energy, luding, peek_force, sphere_sphere, tensile_extremum, ContactGeometry,
    ContactHistory, RelativeMotion,
};
use crate::material::ContactParams;
use crate::neighbor::pairs::shift_table;
use crate::par;
use crate::sim::Simulation;
use crate::vec3::Vec3;

pub mod polytope;

pub type Tensor = [[f64; 3]; 3];

/// Velocity and spin of particle i when the last forces were evaluated: after a time step the
/// half-step values v - (dt/2) F/m (the closing half kick undone, to rounding), else the
/// current ones.
fn motion_at_force_time(sim: &Simulation, i: usize) -> (Vec3, Vec3) {
    let p = &sim.particles;
    if sim.forces_at_half_step {
        let h = 0.5 * sim.force_dt;
        (
            p.vel[i] - p.force[i] * (h * p.inv_mass[i]),
            p.omega[i] - p.torque[i] * (h * p.inv_inertia[i]),
        )
    } else {
        (p.vel[i], p.omega[i])
    }
}

/// Force on i from j of pair entry k (row i) as the last force evaluation gave it, to rounding:
/// the law re-evaluated on a copy of the history with no time passing. The time step itself
/// stores no per-pair forces (that would double its memory traffic).
pub fn pair_force(sim: &Simulation, i: usize, k: usize) -> Option<(ContactGeometry, Vec3)> {
    let p = &sim.particles;
    let pl = &sim.pairs;
    let mut h = pl.hist.get(k);
    if !h.is_active() {
        return None;
    }
    let en = pl.entry[k];
    let j = en.j as usize;
    let shift = sim.domain.shift_vector(image_shift_of(en.image));
    let r = p.pos[i] - p.pos[j] + shift;
    let g = sphere_sphere(r, p.radius[i], p.radius[j])?;
    let (v_i, w_i) = motion_at_force_time(sim, i);
    // a deforming box: the flow's part of the relative velocity, as the step took it
    let v_i = sim.plus_flow(v_i, r);
    let (v_j, w_j) = motion_at_force_time(sim, j);
    let m = RelativeMotion { v_i, v_j, w_i, w_j };
    let c = luding(&g, &m, &sim.pair_params[en.param as usize], &mut h, 0.0);
    Some((g, c.force))
}

fn image_shift_of(code: u8) -> [i8; 3] {
    [
        (code % 3) as i8 - 1,
        ((code / 3) % 3) as i8 - 1,
        (code / 9) as i8 - 1,
    ]
}

fn add(a: Tensor, b: Tensor) -> Tensor {
    let mut c = a;
    for r in 0..3 {
        for s in 0..3 {
            c[r][s] += b[r][s];
        }
    }
    c
}

#[derive(Clone, Copy, Debug, Default, PartialEq)]
struct T9(Tensor);
impl std::ops::Add for T9 {
    type Output = T9;
    fn add(self, o: T9) -> T9 {
        T9(add(self.0, o.0))
    }
}

/// Volume of the sample: the box spanned per axis by the two walls normal to it, else by the
/// box, cut by every tilted wall (the side its normal points to). With cylinders: an inside
/// one's cross-section times the sample's extent along its axis (the innermost, if several:
/// the planes across its axis cap it, other planes are taken not to cut it); a post's volume
/// over that extent is taken out (it is taken to lie within the sample and to cross no other
/// post).
pub fn volume(sim: &Simulation) -> f64 {
    let cylinders: Vec<_> = sim.walls.iter().filter(|w| !w.is_plane()).collect();
    if !cylinders.is_empty() {
        use crate::boundary::WallShape;
        let section = |w: &crate::boundary::Wall| {
            let r = w.radius().unwrap_or(0.0);
            std::f64::consts::PI * r * r * sim.extent(w.cylinder_axis().unwrap_or(0))
        };
        let inside = cylinders
            .iter()
            .filter(|w| matches!(w.shape, WallShape::Cylinder { inside: true, .. }))
            .map(|w| section(w))
            .fold(f64::INFINITY, f64::min);
        let planes = if inside.is_finite() {
            inside
        } else {
            planar_volume(sim)
        };
        let posts: f64 = cylinders
            .iter()
            .filter(|w| matches!(w.shape, WallShape::Cylinder { inside: false, .. }))
            .map(|w| section(w))
            .sum();
        return planes - posts;
    }
    planar_volume(sim)
}

fn planar_volume(sim: &Simulation) -> f64 {
    let cuts: Vec<polytope::HalfSpace> = sim
        .walls
        .iter()
        .filter(|w| w.is_plane() && w.axis().is_none())
        .map(|w| polytope::HalfSpace {
            normal: w.normal,
            offset: w.normal.dot(w.point()),
        })
        .collect();
    if cuts.is_empty() {
        // the product, as before tilted walls cut it: the same bits
        return (0..3).map(|k| sim.extent(k)).product();
    }
    let bounds: [(f64, f64); 3] = std::array::from_fn(|k| sim.sample_bounds(k));
    let lo = Vec3::from_array(bounds.map(|b| b.0));
    let hi = Vec3::from_array(bounds.map(|b| b.1));
    polytope::cut_box_volume(lo, hi, &cuts)
}

/// Translational and rotational kinetic energy of the free particles, J (a frozen particle's
/// is the drive's: constant while it moves, zero at rest; the ledger counts its drive's work).
pub fn kinetic_energy(sim: &Simulation) -> (f64, f64) {
    let _team = sim.enter_team();
    let p = &sim.particles;
    let t = par::sum(p.len(), sim.threads() > 1, 0.0, |i| {
        0.5 * moving_mass(p, i) * p.vel[i].norm2()
    });
    let r = par::sum(p.len(), sim.threads() > 1, 0.0, |i| {
        let inertia = if p.frozen[i] { 0.0 } else { p.inertia[i] };
        0.5 * inertia * p.omega[i].norm2()
    });
    (t, r)
}

/// Elastic energy stored in all contacts (normal un-/reloading line and springs), J.
pub fn elastic_energy_total(sim: &Simulation) -> f64 {
    let _team = sim.enter_team();
    let p = &sim.particles;
    let pl = &sim.pairs;
    let shifts = shift_table(&sim.domain);
    let n = p.len();
    let mut e = par::sum(n, sim.threads() > 1, 0.0, |i| {
        let mut s = 0.0;
        for k in pl.row(i) {
            let h = &pl.hist.get(k);
            if !h.is_active() {
                continue;
            }
            let en = pl.entry[k];
            let j = en.j as usize;
            let r = p.pos[i] - p.pos[j] + shifts[en.image as usize];
            if let Some(g) = sphere_sphere(r, p.radius[i], p.radius[j]) {
                let prm = &sim.pair_params[en.param as usize];
                s += elastic_energy(prm, h, &peek_force(prm, g.delta, g.d_star, &h.normal));
            }
        }
        s
    });
    for (w, wall) in sim.walls.iter().enumerate() {
        let list = &sim.wall_lists[w];
        for c in 0..list.particle.len() {
            let i = list.particle[c] as usize;
            let h = &list.hist[c];
            if !h.is_active() {
                continue;
            }
            if let Some(g) = wall.contact(p.pos[i], p.radius[i]) {
                let prm = &sim.wall_params[wall.material_row][p.species[i] as usize];
                e += elastic_energy(prm, h, &peek_force(prm, g.delta, g.d_star, &h.normal));
            }
        }
    }
    e
}

/// Potential energy in the gravity field, J (relative to the origin), at the unwrapped
/// positions: a particle falling through a periodic boundary keeps losing potential energy.
pub fn gravity_energy(sim: &Simulation) -> f64 {
    let _team = sim.enter_team();
    let p = &sim.particles;
    let g = sim.gravity;
    par::sum(p.len(), sim.threads() > 1, 0.0, |i| {
        -p.mass[i] * g.dot(p.unwrapped(i, &sim.domain))
    })
}

/// Work done on the particles by the walls since the start, J.
pub fn wall_work(sim: &Simulation) -> f64 {
    sim.walls.iter().map(|w| w.work).sum()
}

/// Work done from outside since the start, J: by the walls, by the drives of moving frozen
/// particles (`Simulation::drive_work`, which pay for gravity, background damping and
/// external forces on them too) and by external forces
/// (`Simulation::external_force_work`) and by a deforming box (`Simulation::box_work`);
/// gravity enters the ledger as potential energy instead.
pub fn external_work(sim: &Simulation) -> f64 {
    wall_work(sim) + sim.drive_work + sim.external_force_work + sim.box_work
}

/// A particle's mass in the kinetic stress and energy: frozen particles are part of the
/// boundary, not of the moving sample (counted at rest against the sample's mean velocity, a frozen base once
/// gave most of a flowing bed's kinetic stress).
fn moving_mass(p: &crate::state::Particles, i: usize) -> f64 {
    if p.frozen[i] {
        0.0
    } else {
        p.mass[i]
    }
}

/// The mass-weighted mean velocity of the free particles.
fn mean_velocity(sim: &Simulation) -> Vec3 {
    let (p, par_) = (&sim.particles, sim.threads() > 1);
    let mtot = par::sum(p.len(), par_, 0.0, |i| moving_mass(p, i));
    let mom = par::sum(p.len(), par_, Vec3::ZERO, |i| p.vel[i] * moving_mass(p, i));
    if mtot > 0.0 {
        mom / mtot
    } else {
        Vec3::ZERO
    }
}

/// Stress tensor parts (contact, kinetic), Pa, positive in compression:
/// sigma = (1/V) [sum_p m v' (x) v' + sum_c l_c (x) f_c], l = r_i - r_j for pairs and for
/// wall contacts the branch from the centre to the wall's surface (a - delta along the normal,
/// where the volume the walls bound ends), so that in a static state the walls' traction is
/// the volume average (the divergence theorem).
pub fn stress(sim: &Simulation) -> (Tensor, Tensor) {
    let _team = sim.enter_team();
    let p = &sim.particles;
    let pl = &sim.pairs;
    let shifts = shift_table(&sim.domain);
    let n = p.len();
    let par_ = sim.threads() > 1;
    let v = volume(sim);
    let mut contact = par::sum(n, par_, T9::default(), |i| {
        let mut s = T9::default();
        for k in pl.row(i) {
            if let Some((_, f)) = pair_force(sim, i, k) {
                let en = pl.entry[k];
                let l = p.pos[i] - p.pos[en.j as usize] + shifts[en.image as usize];
                s = s + T9(l.outer(f));
            }
        }
        s
    })
    .0;
    for list in &sim.wall_lists {
        for c in 0..list.particle.len() {
            if list.hist[c].is_active() {
                contact = add(contact, (-list.branch[c]).outer(list.force[c]));
            }
        }
    }
    let vmean = mean_velocity(sim);
    let kinetic = par::sum(n, par_, T9::default(), |i| {
        let dv = p.vel[i] - vmean;
        T9(dv.outer(dv * moving_mass(p, i)))
    })
    .0;
    let scale = |t: Tensor| {
        let mut o = t;
        for row in o.iter_mut() {
            for x in row.iter_mut() {
                *x /= v;
            }
        }
        o
    };
    (scale(contact), scale(kinetic))
}

/// Each particle's share of `stress` times the volume, N m (its virial: LAMMPS's stress/atom,
/// compressive positive), as (contact, kinetic) per particle. A pair contact's l (x) f splits at
/// the contact point, the middle of the overlap: i takes l_i n (x) f and j takes l_j n (x) f,
/// with l_i + l_j = |r_ij|; a wall contact goes to its particle. The kinetic part is
/// m v' (x) v', v' relative to the free particles' mean velocity (frozen ones have none). So
/// the sum over any set of particles divided by the volume they fill is that region's stress,
/// and the sums over all particles, divided by `volume`, are `stress` (to rounding). A particle's tensor is not
/// symmetrised: with friction its antisymmetric part is minus its contact torque (it is
/// symmetric in rotational equilibrium); rolling and torsion couples are not in it.
pub fn particle_stress(sim: &Simulation) -> (Vec<Tensor>, Vec<Tensor>) {
    let p = &sim.particles;
    let pl = &sim.pairs;
    let n = p.len();
    let mut contact = vec![[[0.0; 3]; 3]; n];
    // serial, in list order: the sums into both partners are then the same for any thread count
    for i in 0..n {
        for k in pl.row(i) {
            if let Some((g, f)) = pair_force(sim, i, k) {
                let j = pl.entry[k].j as usize;
                contact[i] = add(contact[i], (g.n * g.l_i).outer(f));
                contact[j] = add(contact[j], (g.n * g.l_j).outer(f));
            }
        }
    }
    for list in &sim.wall_lists {
        for c in 0..list.particle.len() {
            if list.hist[c].is_active() {
                let i = list.particle[c] as usize;
                contact[i] = add(contact[i], (-list.branch[c]).outer(list.force[c]));
            }
        }
    }
    let vmean = mean_velocity(sim);
    let kinetic = (0..n)
        .map(|i| {
            let dv = p.vel[i] - vmean;
            dv.outer(dv * moving_mass(p, i))
        })
        .collect();
    (contact, kinetic)
}

/// Number of active contacts per particle (pairs and walls).
pub fn contacts_per_particle(sim: &Simulation, include_walls: bool) -> Vec<u32> {
    let p = &sim.particles;
    let pl = &sim.pairs;
    let mut c = vec![0u32; p.len()];
    for i in 0..p.len() {
        for k in pl.row(i) {
            if pl.hist.is_active(k) {
                c[i] += 1;
                c[pl.entry[k].j as usize] += 1;
            }
        }
    }
    if include_walls {
        for list in &sim.wall_lists {
            for (q, &i) in list.particle.iter().enumerate() {
                if list.hist[q].is_active() {
                    c[i as usize] += 1;
                }
            }
        }
    }
    c
}

/// Coordination numbers: C = 2 N_c / N over particle-particle contacts, and C* without
/// rattlers (particles with fewer than `min_contacts` contacts, removed iteratively; wall
/// contacts count towards keeping a particle). Returns (C, C*, number of rattlers).
pub fn coordination(sim: &Simulation, min_contacts: u32) -> (f64, f64, usize) {
    let p = &sim.particles;
    let n = p.len();
    if n == 0 {
        return (0.0, 0.0, 0);
    }
    let pl = &sim.pairs;
    let mut pairs: Vec<(u32, u32)> = Vec::new();
    for i in 0..n {
        for k in pl.row(i) {
            if pl.hist.is_active(k) {
                pairs.push((i as u32, pl.entry[k].j));
            }
        }
    }
    let c_all = 2.0 * pairs.len() as f64 / n as f64;
    let mut count = contacts_per_particle(sim, true);
    let mut alive = vec![true; n];
    loop {
        let mut changed = false;
        for i in 0..n {
            if alive[i] && count[i] < min_contacts {
                alive[i] = false;
                changed = true;
            }
        }
        if !changed {
            break;
        }
        // recount among the remaining particles
        for (i, c) in count.iter_mut().enumerate() {
            *c = 0;
            let _ = i;
        }
        for &(a, b) in &pairs {
            if alive[a as usize] && alive[b as usize] {
                count[a as usize] += 1;
                count[b as usize] += 1;
            }
        }
        for list in &sim.wall_lists {
            for (q, &i) in list.particle.iter().enumerate() {
                if list.hist[q].is_active() && alive[i as usize] {
                    count[i as usize] += 1;
                }
            }
        }
    }
    let n_alive = alive.iter().filter(|&&a| a).count();
    let nc_alive = pairs
        .iter()
        .filter(|&&(a, b)| alive[a as usize] && alive[b as usize])
        .count();
    let c_star = if n_alive > 0 {
        2.0 * nc_alive as f64 / n_alive as f64
    } else {
        0.0
    };
    (c_all, c_star, n - n_alive)
}

/// Solid volume fraction: sum of sphere volumes over the sample volume.
pub fn volume_fraction(sim: &Simulation) -> f64 {
    let p = &sim.particles;
    let vs: f64 = p
        .radius
        .iter()
        .map(|a| 4.0 / 3.0 * std::f64::consts::PI * a * a * a)
        .sum();
    vs / volume(sim)
}

/// One row per active contact, for output and analysis.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct ContactRow {
    /// Particle indices (j = u32::MAX - w for wall w).
    pub i: u32,
    pub j: u32,
    pub is_wall: bool,
    pub overlap: f64,
    pub f_n: f64,
    pub f_t: f64,
    pub delta_max: f64,
    pub delta_0: f64,
    pub kc: f64,
    pub healed: bool,
    /// Force on i, N.
    pub force: Vec3,
    /// Unit normal from j to i, (r_i - r_j)/|r_i - r_j| (wall: the wall's normal, towards i).
    pub normal: Vec3,
    /// Largest attraction of the current unloading line (negative), N, and f_hys, N.
    pub f_min: f64,
    pub f_hys: f64,
}

/// One output row from a contact's geometry, parameters, history and last force.
fn contact_row(
    i: usize,
    j: u32,
    is_wall: bool,
    g: &ContactGeometry,
    prm: &ContactParams,
    h: &ContactHistory,
    f: Vec3,
) -> ContactRow {
    let nf = peek_force(prm, g.delta, g.d_star, &h.normal);
    let fnn = f.dot(g.n);
    ContactRow {
        i: i as u32,
        j,
        is_wall,
        overlap: g.delta,
        f_n: fnn,
        f_t: (f - g.n * fnn).norm(),
        delta_max: h.normal.delta_max,
        delta_0: nf.delta_0,
        kc: h.normal.kc,
        healed: h.normal.kc != prm.kc,
        force: f,
        normal: g.n,
        f_min: tensile_extremum(prm, g.d_star, &h.normal).1,
        f_hys: nf.f_hys,
    }
}

pub fn contacts(sim: &Simulation) -> Vec<ContactRow> {
    let p = &sim.particles;
    let pl = &sim.pairs;
    let mut out = Vec::new();
    for i in 0..p.len() {
        for k in pl.row(i) {
            let h = &pl.hist.get(k);
            if !h.is_active() {
                continue;
            }
            let en = pl.entry[k];
            let Some((g, f)) = pair_force(sim, i, k) else {
                continue;
            };
            let prm = &sim.pair_params[en.param as usize];
            out.push(contact_row(i, en.j, false, &g, prm, h, f));
        }
    }
    for (w, wall) in sim.walls.iter().enumerate() {
        let list = &sim.wall_lists[w];
        for c in 0..list.particle.len() {
            let h = &list.hist[c];
            if !h.is_active() {
                continue;
            }
            let i = list.particle[c] as usize;
            let Some(g) = wall.contact(p.pos[i], p.radius[i]) else {
                continue;
            };
            let prm = &sim.wall_params[wall.material_row][p.species[i] as usize];
            out.push(contact_row(
                i,
                u32::MAX - w as u32,
                true,
                &g,
                prm,
                h,
                list.force[c],
            ));
        }
    }
    out
}
