//! The simulation: state, materials, boundaries, the neighbour list and one integrator
//! (velocity Verlet for translation and rotation). `step` touches only what it is handed here;
//! there is no global state.
use crate::boundary::domain::{flip_images, flow_map, mat_vec, Mat3};
use crate::boundary::{Domain, Wall, WallMotion, WallShape};
use crate::contact::lanes::{self, Batch, PairSource, Parts, CENTRAL_IMAGE, LANES};
use crate::contact::{
    contact_losses, ended_contact_losses, luding, sphere_sphere, ContactHistory, Losses,
    RelativeMotion,
};
use crate::error::{param, Error, Result};
use crate::integrate;
use crate::material::{ContactParams, Material};
use crate::measure::polytope;
use crate::neighbor::history::{HistoryPtr, HistoryStore};
use crate::neighbor::pairs::{shift_table, Candidates, PruneInput, RebuildInput};
use crate::neighbor::{CellGrid, PairList, WallList};
use crate::par::{self, SyncPtr};
use crate::rng::Rng;
use crate::simd::Isa;
use crate::state::Particles;
use crate::vec3::Vec3;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};

/// The cell matrix of box lengths and tilt factors (`Domain::cell`).
fn cell_of(l: Vec3, tilt: [f64; 3]) -> Mat3 {
    let [xy, xz, yz] = tilt;
    [[l.x, xy, xz], [0.0, l.y, yz], [0.0, 0.0, l.z]]
}

fn add_images(image: &mut [i32; 3], crossed: [i32; 3]) {
    for k in 0..3 {
        image[k] = image[k].wrapping_add(crossed[k]);
    }
}

/// The contact history before a provisional evaluation (`Simulation::provisional`).
#[derive(Debug)]
struct Provisional {
    pairs: HistoryStore,
    walls: Vec<WallList>,
}

/// The neighbour list as it was before a compute listed the pairs of an edited state
/// (`Simulation::compute_list`), with what a rebuild sets beside it.
#[derive(Debug)]
struct ListBefore {
    pairs: PairList,
    candidates: Candidates,
    wall_lists: Vec<WallList>,
    pos_ref: Vec<Vec3>,
    radius_ref: Vec<f64>,
    wall_ref: Vec<f64>,
    len_ref: Vec3,
    tilt_ref: [f64; 3],
    flip_due: bool,
    a_max_ref: f64,
    pos_prune: Vec<Vec3>,
    radius_prune: Vec<f64>,
    len_prune: Vec3,
    tilt_prune: [f64; 3],
    pruned_reach: f64,
    last_prune_step: u64,
    prune_fraction: f64,
    skin: f64,
    rebuilds: u64,
    prunes: u64,
    forces_valid: bool,
    /// The skin the compute's rebuild set where it was automatic (0): put back as 0 unless
    /// changed since.
    auto_skin: Option<f64>,
    /// A compute's provisional evaluation of this list, pending when the next compute listed
    /// anew: an edit puts its history back, a run keeps it (`Simulation::provisional`).
    provisional: Option<Provisional>,
}

/// The neighbour list, history and flags as a restart file keeps them (`Simulation::saved_list`).
pub(crate) struct SavedList<'a> {
    pub pairs: &'a PairList,
    pub candidates: &'a Candidates,
    pub pair_hist: &'a HistoryStore,
    pub wall_lists: &'a [WallList],
    pub pos_ref: &'a [Vec3],
    pub radius_ref: &'a [f64],
    pub wall_ref: &'a [f64],
    pub len_ref: Vec3,
    pub tilt_ref: [f64; 3],
    pub skin: f64,
    pub rebuilds: u64,
    pub list_valid: bool,
    pub forces_valid: bool,
}

#[derive(Debug)]
pub struct Simulation {
    pub domain: Domain,
    pub particles: Particles,
    /// Per-species material (density and background damping are read from here).
    pub species: Vec<Material>,
    /// Contact material of each species pair, row-major S x S, symmetric.
    pub pair_material: Vec<Material>,
    pub(crate) pair_params: Vec<ContactParams>,
    pub walls: Vec<Wall>,
    /// Per wall, the contact material against each species.
    pub wall_material: Vec<Vec<Material>>,
    pub(crate) wall_params: Vec<Vec<ContactParams>>,
    pub wall_lists: Vec<WallList>,
    /// The force loop's list: the Verlet list's pairs that can touch before the next prune.
    pub pairs: PairList,
    /// The Verlet list (pairs within a_i + a_j + skin when it was built), pruned into `pairs`.
    pub candidates: Candidates,
    pub(crate) grid: CellGrid,
    pub dt: f64,
    pub time: f64,
    pub step: u64,
    /// Verlet skin, m: the list holds pairs within a_i + a_j + skin.
    pub skin: f64,
    /// Gap below which a listed pair stays in the force loop's list, m (dynamic pruning: the
    /// list is pruned anew when a particle has moved half of it); 0: automatic, from an eighth
    /// to a half of the skin (`adapt_prune_fraction`); at least the skin: no pruning. Pruning
    /// never changes a result, only what it costs.
    pub prune_skin: f64,
    /// Prunes of the list (each rebuild prunes once).
    pub prunes: u64,
    pub gravity: Vec3,
    /// Radius growth rate g_r of da/dt = g_r a, 1/s (swelling test); 0 = off.
    pub growth_rate: f64,
    pub allow_large_dt: bool,
    pub rng: Rng,
    pub rebuilds: u64,
    pub(crate) next_id: u64,
    // rebuild bookkeeping: positions, radii and wall offsets when the list was built
    pub(crate) pos_ref: Vec<Vec3>,
    pub(crate) radius_ref: Vec<f64>,
    pub(crate) wall_ref: Vec<f64>,
    // prune bookkeeping: positions and radii at the last prune, and the gap it kept
    pos_prune: Vec<Vec3>,
    radius_prune: Vec<f64>,
    pruned_reach: f64,
    last_prune_step: u64,
    /// The automatic prune reach as a fraction of the skin (`adapt_prune_fraction`).
    prune_fraction: f64,
    pub(crate) list_valid: bool,
    pub(crate) forces_valid: bool,
    /// Whether the last forces were evaluated at half-step velocities (in a time step) rather
    /// than at the current ones (`prepare`).
    pub(crate) forces_at_half_step: bool,
    /// The time step of that evaluation (computes take the half-step velocities back with it,
    /// whatever `dt` has been set to since).
    pub(crate) force_dt: f64,
    /// The contact history as it was before `prepare_for_compute` evaluated the forces of an
    /// edited state for a compute. That evaluation is provisional: a step, a heal or `prepare`
    /// keeps it (it is the evaluation they would have made), a further edit puts this history
    /// back, so a compute between two edits changes nothing that follows.
    provisional: Option<Provisional>,
    /// Set while the list is a compute's (`list_for_compute`): the pairs of an edited state
    /// listed in the storage order, since the cell order a rebuild sorts the particles into
    /// would move them in the arrays the user holds. Here is the list before it, which a step,
    /// `prepare`, a heal, a restart file or an edit of positions or of the particle set goes
    /// back to, so a compute leaves no trace in what follows.
    compute_list: Option<Box<ListBefore>>,
    /// Energy put in by walls and gravity, for the ledger, J.
    pub gravity_work: f64,
    /// Work done on the rest by frozen particles that move (at the velocity and spin they were
    /// given, `set_frozen_motion`), J: what keeps them moving against the force and torque on
    /// them, by the trapezoidal rule (a share at each half kick), as a wall's work is booked.
    pub drive_work: f64,
    /// Work done by the particles' external forces and torques (`set_external_force`), J:
    /// F . v dt + T . omega dt at the half-step velocities, the drift's own, so a constant
    /// force's work is its force times the displacement.
    pub external_force_work: f64,
    /// True strain rate of each periodic axis, 1/s (`set_strain_rate`): the box deforms
    /// affinely, L' = e L, and the velocities are the particles' own, relative to that flow.
    pub(crate) strain_rate: Vec3,
    /// Shear rates of a periodic box (`set_shear_rate`): (dv_x/dy, dv_x/dz, dv_y/dz), 1/s, the
    /// velocity gradient's part above its diagonal; the cell tilts (`Domain::tilt`).
    pub(crate) shear_rate: [f64; 3],
    /// The shear rates' time integrals since the start, (xy, xz, yz): the shear strain that
    /// the cell's tilt shows only up to its flips.
    pub shear_strain: [f64; 3],
    /// Work done on the particles by the box's deformation, J: -sum over contacts of
    /// f . (e (x) r) dt, by the trapezoidal rule (the deformation strains every contact).
    pub box_work: f64,
    /// sum over contacts of f (x) r, component by component, at the last force evaluation
    /// while the box deforms (its work's trapezoidal rule needs the one before).
    pub(crate) box_virial: Vec3,
    /// The same sum's (xy, xz, yz) components, f_x r_y, f_x r_z, f_y r_z, while the box shears.
    pub(crate) box_virial_shear: Vec3,
    /// The box lengths when the list was built and pruned (the deformation since then moves
    /// every pair apart or together), and the largest radius at the build.
    pub(crate) len_ref: Vec3,
    len_prune: Vec3,
    /// The cell's tilt at the build and the prune (a sheared box).
    pub(crate) tilt_ref: [f64; 3],
    tilt_prune: [f64; 3],
    /// A tilt passed half its edge this step (`Domain::flipped`): the flip comes with the rebuild.
    flip_due: bool,
    pub(crate) a_max_ref: f64,
    /// Per slab, f (x) s of its contacts across the box's faces (s: the image's shift) while
    /// the box deforms: `box_virial`'s share beyond the particles' F_i (x) x_i.
    slab_virial: Vec<[Vec3; 2]>,
    /// Whether each time step books its dissipation by mechanism into `losses` (off by
    /// default: it evaluates the law a second time for every contact).
    pub track_losses: bool,
    /// Energy dissipated since tracking began, by mechanism (`contact::losses`), J.
    pub losses: Losses,
    threads: usize,
    /// Below this many particles the loops run serially even with several threads (each
    /// parallel loop costs a hand-over of some microseconds; see `parallel`).
    pub parallel_min_particles: usize,
    team: Option<par::Team>,
    /// Per slab, the force evaluation (`slab_epoch`) in which its pairs were last summed: the
    /// threads' hand-over in the force loop (`compute_forces`).
    slab_done: Vec<AtomicU64>,
    /// Tests: the vector law reads every contact's kc (`refresh_kc_source`).
    #[doc(hidden)]
    pub kc_per_contact_always: bool,
    slab_epoch: u64,
    /// The thread whose run of slabs holds each slab (`par::balanced_runs`).
    slab_owner: Vec<u32>,
    /// The instruction set of the force loop (the best this CPU has; all give the same bits).
    isa: Isa,
}

impl Simulation {
    /// A simulation box [lo, hi] with the given periodic axes and time step dt (s).
    pub fn new(lo: Vec3, hi: Vec3, periodic: [bool; 3], dt: f64, seed: u64) -> Result<Self> {
        for k in 0..3 {
            let l = hi.get(k) - lo.get(k);
            if !(l.is_finite() && l > 0.0) {
                return Err(param(
                    &format!("box length along axis {k}"),
                    l,
                    "a finite number > 0",
                ));
            }
        }
        if !(dt.is_finite() && dt > 0.0) {
            return Err(param("dt", dt, "a finite number > 0"));
        }
        Ok(Simulation {
            domain: Domain::new(lo, hi, periodic),
            particles: Particles::default(),
            species: Vec::new(),
            pair_material: Vec::new(),
            pair_params: Vec::new(),
            walls: Vec::new(),
            wall_material: Vec::new(),
            wall_params: Vec::new(),
            wall_lists: Vec::new(),
            pairs: PairList::default(),
            candidates: Candidates::default(),
            grid: CellGrid::default(),
            dt,
            time: 0.0,
            step: 0,
            skin: 0.0,
            prune_skin: 0.0,
            prunes: 0,
            gravity: Vec3::ZERO,
            growth_rate: 0.0,
            allow_large_dt: false,
            rng: Rng::new(seed),
            rebuilds: 0,
            next_id: 0,
            pos_ref: Vec::new(),
            radius_ref: Vec::new(),
            wall_ref: Vec::new(),
            pos_prune: Vec::new(),
            radius_prune: Vec::new(),
            pruned_reach: 0.0,
            last_prune_step: 0,
            prune_fraction: 0.125,
            list_valid: false,
            forces_valid: false,
            forces_at_half_step: false,
            force_dt: 0.0,
            provisional: None,
            compute_list: None,
            gravity_work: 0.0,
            drive_work: 0.0,
            external_force_work: 0.0,
            strain_rate: Vec3::ZERO,
            shear_rate: [0.0; 3],
            shear_strain: [0.0; 3],
            box_work: 0.0,
            box_virial: Vec3::ZERO,
            box_virial_shear: Vec3::ZERO,
            len_ref: Vec3::ZERO,
            len_prune: Vec3::ZERO,
            tilt_ref: [0.0; 3],
            tilt_prune: [0.0; 3],
            flip_due: false,
            a_max_ref: 0.0,
            slab_virial: Vec::new(),
            track_losses: false,
            losses: Losses::default(),
            threads: 1,
            parallel_min_particles: 4096,
            team: None,
            slab_done: Vec::new(),
            kc_per_contact_always: false,
            slab_epoch: 0,
            slab_owner: Vec::new(),
            isa: Isa::detect(),
        })
    }

    // ------------------------------------------------------------------ set-up

    /// Adds a species; its material is also its contact material with itself and, until set
    /// otherwise, with the species added before it. Returns the species index.
    pub fn add_species(&mut self, m: Material) -> Result<usize> {
        m.validate()?;
        let s_old = self.species.len();
        let s = s_old + 1;
        let mut pm = Vec::with_capacity(s * s);
        for a in 0..s {
            for b in 0..s {
                pm.push(if a < s_old && b < s_old {
                    self.pair_material[a * s_old + b]
                } else {
                    m
                });
            }
        }
        self.species.push(m);
        self.pair_material = pm;
        for w in &mut self.wall_material {
            let first = w[0];
            w.push(first);
        }
        self.refresh_params();
        // each listed pair's material code is species_i * species + species_j: list anew
        self.invalidate();
        self.invalidate_forces();
        Ok(s_old)
    }

    /// Replaces a species' own material (density and background damping; not its contact
    /// materials): masses and inertia of its particles follow a density change.
    pub fn set_species_material(&mut self, s: usize, m: Material) -> Result<()> {
        m.validate()?;
        if s >= self.species.len() {
            return Err(Error::State(format!(
                "species {s} out of range: {} species",
                self.species.len()
            )));
        }
        // every sphere's mass and inertia at the new density must be normal numbers, as
        // `add_particles` asks (a density of 1e-300 made them subnormal, and the restart
        // written after it was refused)
        let old = std::mem::replace(&mut self.species[s], m);
        let checked = (0..self.particles.len())
            .filter(|&i| self.particles.species[i] as usize == s)
            .try_for_each(|i| self.check_radius(i, self.particles.radius[i], s as u32));
        if let Err(e) = checked {
            self.species[s] = old;
            return Err(Error::Parameter {
                name: format!("density of species {s}"),
                value: format!("{}", m.density),
                allowed: format!(
                    "a density at which every sphere of the species has a normal mass: {e}"
                ),
            });
        }
        let p = &mut self.particles;
        for i in 0..p.len() {
            if p.species[i] as usize == s {
                let (mass, inertia) = Particles::sphere_mass(p.radius[i], m.density);
                p.mass[i] = mass;
                p.inertia[i] = inertia;
            }
        }
        p.refresh_inverse();
        self.invalidate_forces();
        Ok(())
    }

    /// Sets the contact material of the species pair (a, b) (and (b, a)).
    pub fn set_pair_material(&mut self, a: usize, b: usize, m: Material) -> Result<()> {
        m.validate()?;
        let s = self.species.len();
        if a >= s || b >= s {
            return Err(Error::State(format!(
                "species pair ({a}, {b}) out of range: {s} species"
            )));
        }
        self.discard_provisional();
        self.pair_material[a * s + b] = m;
        self.pair_material[b * s + a] = m;
        self.refresh_params();
        Ok(())
    }

    /// Recomputes the derived pair constants (after materials were replaced from outside).
    pub fn refresh_params_pub(&mut self) {
        let (lv, fv) = (self.list_valid, self.forces_valid);
        self.refresh_params();
        self.list_valid = lv;
        self.forces_valid = fv;
    }

    fn refresh_params(&mut self) {
        self.pair_params = self.pair_material.iter().map(ContactParams::from).collect();
        self.set_flow_of_pairs();
        self.refresh_kc_source();
        self.wall_params = self
            .wall_material
            .iter()
            .map(|row| row.iter().map(ContactParams::from).collect())
            .collect();
        self.forces_valid = false;
    }

    /// Adds a planar wall (normal into the domain) with one contact material for every species.
    pub fn add_wall(
        &mut self,
        normal: Vec3,
        point: Vec3,
        motion: WallMotion,
        m: Material,
    ) -> Result<usize> {
        m.validate()?;
        let nn = normal.norm();
        if !(nn.is_finite() && nn > 0.0) {
            return Err(Error::Parameter {
                name: "wall normal".into(),
                value: format!("{:?}", normal.to_array()),
                allowed: "a finite, non-zero vector".into(),
            });
        }
        if !point.is_finite() {
            return Err(Error::Parameter {
                name: "wall point".into(),
                value: format!("{:?}", point.to_array()),
                allowed: "a finite point (m)".into(),
            });
        }
        motion.validate()?;
        if self.species.is_empty() {
            return Err(Error::State("add a species before adding walls".into()));
        }

        // a plane tilted towards a periodic axis is not periodic itself: a particle wrapping
        // across that axis would land deep behind it and be fired out
        let unit = normal / nn;
        if let Some(k) = (0..3).find(|&k| self.domain.periodic[k] && unit.get(k).abs() > 1e-12) {
            return Err(Error::Parameter {
                name: "wall normal".into(),
                value: format!("{:?}", normal.to_array()),
                allowed: format!(
                    "a normal perpendicular to every periodic axis (its {} component must be 0: \
                     axis {k} is periodic)",
                    ["x", "y", "z"][k]
                ),
            });
        }
        Ok(self.push_wall(WallShape::Plane, normal / nn, point, motion, m))
    }

    fn push_wall(
        &mut self,
        shape: WallShape,
        normal: Vec3,
        origin: Vec3,
        motion: WallMotion,
        m: Material,
    ) -> usize {
        self.restore_list();
        // (its contacts change the forces; a pending provisional evaluation's walls were one
        // fewer)
        self.invalidate_forces();
        self.walls.push(Wall {
            shape,
            normal,
            origin,
            offset: 0.0,
            speed: 0.0,
            motion,
            motion_t0: self.time,
            motion_u0: 0.0,
            material_row: self.wall_material.len(),
            force: Vec3::ZERO,
            work: 0.0,
            unbooked_move: 0.0,
            area: None,
            pressing: 0.0,
            torque: 0.0,
            unbooked_turn: 0.0,
        });
        self.wall_material.push(vec![m; self.species.len()]);
        self.wall_lists.push(WallList::default());
        self.refresh_params();
        self.list_valid = false;
        self.walls.len() - 1
    }

    /// Adds a circular cylinder of radius `radius` about the line through `point` along box
    /// axis `axis`, the particles `inside` it (a die, a drum) or outside (a post), with one
    /// contact material for every species. Its motion moves its surface along the normal into
    /// the domain (narrows an inside cylinder, widens a post); `set_wall_spin` turns it. The
    /// two axes across it must be bounded (no images of it), and an inside cylinder must fit
    /// in the box across them.
    pub fn add_cylinder(
        &mut self,
        axis: usize,
        point: Vec3,
        radius: f64,
        inside: bool,
        motion: WallMotion,
        m: Material,
    ) -> Result<usize> {
        m.validate()?;
        if axis > 2 {
            return Err(param("cylinder axis", axis as f64, "0, 1 or 2 (x, y or z)"));
        }
        if !point.is_finite() {
            return Err(Error::Parameter {
                name: "cylinder point".into(),
                value: format!("{:?}", point.to_array()),
                allowed: "a finite point of its axis (m)".into(),
            });
        }
        if !(radius.is_finite() && radius > 0.0) {
            return Err(param("cylinder radius", radius, "a finite number > 0 (m)"));
        }
        motion.validate()?;
        if self.species.is_empty() {
            return Err(Error::State("add a species before adding walls".into()));
        }
        let names = ["x", "y", "z"];
        for k in (0..3).filter(|&k| k != axis) {
            if self.domain.periodic[k] {
                return Err(Error::Parameter {
                    name: "cylinder axis".into(),
                    value: names[axis].into(),
                    allowed: format!(
                        "an axis whose two cross axes are bounded (axis {} is periodic: a \
                         cylinder has no periodic images)",
                        names[k]
                    ),
                });
            }
            let (c, lo, hi) = (point.get(k), self.domain.lo.get(k), self.domain.hi.get(k));
            if inside && (c - radius < lo || c + radius > hi) {
                return Err(Error::Parameter {
                    name: "cylinder radius".into(),
                    value: format!("{radius:e}"),
                    allowed: format!(
                        "at most {:e} m: an inside cylinder must fit in the box across its \
                         axis ({} from {lo:e} to {hi:e}, its axis at {c:e})",
                        (c - lo).min(hi - c).max(0.0),
                        names[k]
                    ),
                });
            }
        }
        let mut e = Vec3::ZERO;
        e.set(axis, 1.0);
        let shape = WallShape::Cylinder {
            radius,
            inside,
            spin: 0.0,
        };
        Ok(self.push_wall(shape, e, point, motion, m))
    }

    /// Sets a cylinder's angular velocity about its axis (right-handed), rad/s, from now on:
    /// its surface moves past the particles (a rotating drum); its work enters the ledger.
    pub fn set_wall_spin(&mut self, wall: usize, spin: f64) -> Result<()> {
        self.wall_checked(wall)?;
        if !spin.is_finite() {
            return Err(param("spin", spin, "finite (rad/s)"));
        }
        match &mut self.walls[wall].shape {
            WallShape::Cylinder { spin: s, .. } => *s = spin,
            WallShape::Plane => {
                return Err(Error::Parameter {
                    name: "spin".into(),
                    value: format!("{spin:e} for wall {wall}"),
                    allowed: "a cylinder (a plane does not spin)".into(),
                })
            }
        }
        self.discard_provisional();
        Ok(())
    }

    pub fn set_wall_material(&mut self, wall: usize, species: usize, m: Material) -> Result<()> {
        m.validate()?;
        let row = self.wall_checked(wall)?.material_row;
        if species >= self.species.len() {
            return Err(Error::State(format!("species {species} out of range")));
        }
        self.discard_provisional();
        self.wall_material[row][species] = m;
        self.refresh_params();
        Ok(())
    }

    /// Changes a wall's motion from now on (a prescribed displacement starts at the current time
    /// and position).
    pub fn set_wall_motion(&mut self, wall: usize, motion: WallMotion) -> Result<()> {
        motion.validate()?;
        self.wall_checked(wall)?;
        let (t, w) = (self.time, &mut self.walls[wall]);
        w.motion = motion;
        w.motion_t0 = t;
        w.motion_u0 = w.offset;
        if matches!(motion, WallMotion::Fixed) {
            w.speed = 0.0;
        }
        Ok(())
    }

    fn wall_checked(&self, wall: usize) -> Result<&Wall> {
        self.walls.get(wall).ok_or_else(|| {
            Error::State(format!(
                "wall {wall} out of range: {} walls",
                self.walls.len()
            ))
        })
    }

    /// Adds particles; returns their ids. Velocities and spins default to zero.
    pub fn add_particles(
        &mut self,
        pos: &[Vec3],
        radius: &[f64],
        species: &[u32],
        vel: Option<&[Vec3]>,
    ) -> Result<Vec<u64>> {
        let n = pos.len();
        if radius.len() != n || species.len() != n || vel.is_some_and(|v| v.len() != n) {
            return Err(Error::State(format!(
                "add_particles: {n} positions but {} radii, {} species{}",
                radius.len(),
                species.len(),
                vel.map_or(String::new(), |v| format!(", {} velocities", v.len()))
            )));
        }
        for i in 0..n {
            if species[i] as usize >= self.species.len() {
                return Err(Error::Parameter {
                    name: format!("species[{i}]"),
                    value: species[i].to_string(),
                    allowed: format!("0..{} (the species added so far)", self.species.len()),
                });
            }
            self.check_radius(i, radius[i], species[i])?;
            self.check_position(i, pos[i], "position")?;
            if let Some(v) = vel {
                if !v[i].is_finite() {
                    return Err(Error::Parameter {
                        name: format!("velocity[{i}]"),
                        value: format!("{:?}", v[i].to_array()),
                        allowed: "finite (m/s)".into(),
                    });
                }
            }
        }
        let p = &mut self.particles;
        let mut ids = Vec::with_capacity(n);
        for i in 0..n {
            let rho = self.species[species[i] as usize].density;
            let (m, inertia) = Particles::sphere_mass(radius[i], rho);
            p.id.push(self.next_id);
            ids.push(self.next_id);
            self.next_id += 1;
            p.species.push(species[i]);
            // a position given outside the box along a periodic axis counts its wraps, as the
            // positions' setter does
            let (x, crossed) = self.domain.wrap_counting(pos[i]);
            p.pos.push(x);
            p.image.push(crossed);
            p.frozen.push(false);
            if p.has_external_forces() {
                p.ext_force.push(Vec3::ZERO);
                p.ext_torque.push(Vec3::ZERO);
            }
            p.vel.push(vel.map_or(Vec3::ZERO, |v| v[i]));
            p.omega.push(Vec3::ZERO);
            p.force.push(Vec3::ZERO);
            p.torque.push(Vec3::ZERO);
            p.radius.push(radius[i]);
            p.mass.push(m);
            p.inertia.push(inertia);
        }
        p.refresh_inverse();
        self.invalidate();
        self.pairs.add_particles(self.particles.len());
        self.candidates.add_particles(self.particles.len());
        self.invalidate_forces();
        Ok(ids)
    }

    /// Replaces all positions (m), checked like `add_particles`.
    pub fn set_positions(&mut self, pos: &[Vec3]) -> Result<()> {
        let n = self.particles.len();
        if pos.len() != n {
            return Err(Error::State(format!(
                "positions: {} rows for {n} particles",
                pos.len()
            )));
        }
        for (i, p) in pos.iter().enumerate() {
            self.check_position(i, *p, "positions")?;
        }
        if pos.iter().zip(&self.particles.pos).all(|(a, b)| a == b) {
            return Ok(()); // written back unchanged: nothing to redo
        }
        for (i, p) in pos.iter().enumerate() {
            let (x, crossed) = self.domain.wrap_counting(*p);
            self.particles.pos[i] = x;
            add_images(&mut self.particles.image[i], crossed);
        }
        self.invalidate();
        self.invalidate_forces();
        Ok(())
    }

    /// A radius must be a finite number > 0 whose sphere's mass and moment of inertia are normal
    /// floating-point numbers (a subnormal radius hung the cell search; a zero mass divides).
    fn check_radius(&self, i: usize, a: f64, species: u32) -> Result<()> {
        let (m, inertia) = Particles::sphere_mass(a, self.species[species as usize].density);
        if !(a.is_finite() && a > 0.0 && m.is_normal() && inertia.is_normal() && m.is_finite()) {
            return Err(param(
                &format!("radius[{i}]"),
                a,
                "a finite number > 0 (m) whose sphere has a normal, finite mass and moment of \
                 inertia at its species' density",
            ));
        }
        Ok(())
    }

    fn check_position(&self, i: usize, p: Vec3, what: &str) -> Result<()> {
        if !p.is_finite() {
            return Err(Error::Parameter {
                name: format!("{what}[{i}]"),
                value: format!("{:?}", p.to_array()),
                allowed: "finite coordinates (m)".into(),
            });
        }
        for k in 0..3 {
            let x = p.get(k);
            // (the image count of a periodic axis is an i32: beyond it the unwrapped position
            // would be lost)
            let images = ((x - self.domain.lo.get(k)) / self.domain.length(k)).abs();
            if self.domain.periodic[k] && images >= MAX_IMAGES {
                return Err(Error::Parameter {
                    name: format!("{what}[{i}]"),
                    value: format!("{:?}", p.to_array()),
                    allowed: format!(
                        "within {MAX_IMAGES:e} box lengths of the box along periodic axis {k} \
                         (the wraps a position counts must fit the image flags)"
                    ),
                });
            }
            if !self.domain.periodic[k] && (x < self.domain.lo.get(k) || x > self.domain.hi.get(k))
            {
                return Err(Error::Parameter {
                    name: format!("{what}[{i}]"),
                    value: format!("{:?}", p.to_array()),
                    allowed: format!(
                        "inside the box along bounded axis {k}: [{}, {}]",
                        self.domain.lo.get(k),
                        self.domain.hi.get(k)
                    ),
                });
            }
        }
        Ok(())
    }

    /// Sets all radii (m); masses and inertia follow the species density.
    pub fn set_radii(&mut self, radius: &[f64]) -> Result<()> {
        if radius.len() != self.particles.len() {
            return Err(Error::State(format!(
                "set_radii: {} radii for {} particles",
                radius.len(),
                self.particles.len()
            )));
        }
        for (i, &a) in radius.iter().enumerate() {
            self.check_radius(i, a, self.particles.species[i])?;
        }
        let p = &mut self.particles;
        for (i, &a) in radius.iter().enumerate() {
            let (m, inertia) =
                Particles::sphere_mass(a, self.species[p.species[i] as usize].density);
            p.radius[i] = a;
            p.mass[i] = m;
            p.inertia[i] = inertia;
        }
        p.refresh_inverse();
        self.invalidate();
        self.invalidate_forces();
        Ok(())
    }

    pub fn set_threads(&mut self, threads: usize) -> Result<()> {
        if threads == 0 {
            return Err(param("threads", 0.0, "an integer >= 1"));
        }
        self.threads = threads;
        self.team = None;
        self.team = if threads > 1 {
            Some(
                par::Team::new(threads)
                    .map_err(|e| Error::State(format!("could not start {threads} threads: {e}")))?,
            )
        } else {
            None
        };
        Ok(())
    }

    pub fn threads(&self) -> usize {
        self.threads
    }

    /// The instruction set the force loop uses.
    pub fn isa(&self) -> Isa {
        self.isa
    }

    /// Chooses the force loop's instruction set (one of `Isa::available()`); results do not
    /// depend on it, bit for bit.
    pub fn set_isa(&mut self, isa: Isa) -> Result<()> {
        if !Isa::available().contains(&isa) {
            return Err(Error::State(format!("this CPU cannot run {}", isa.name())));
        }
        self.isa = isa;
        Ok(())
    }

    /// Marks the neighbour list as stale (positions or radii edited from outside); the history
    /// and the last forces are carried over the rebuild.
    pub fn invalidate(&mut self) {
        self.restore_list();
        self.discard_provisional();
        self.list_valid = false;
    }

    /// Marks the forces as stale (velocities or force parameters edited from outside): the next
    /// step first recomputes them, without advancing any spring.
    pub fn invalidate_forces(&mut self) {
        if let Some(b) = &mut self.compute_list {
            b.forces_valid = false; // (the list before the compute's holds them stale too)
        }
        self.discard_provisional();
        self.forces_valid = false;
    }

    /// An edit after a compute's evaluation: the history goes back to what it was before it
    /// (the forces are then stale).
    fn discard_provisional(&mut self) {
        if let Some(p) = self.provisional.take() {
            self.pairs.hist = p.pairs;
            self.wall_lists = p.walls;
            self.forces_valid = false;
        }
        // and that of the list before a compute's, if one was pending when it was made
        if let Some(b) = &mut self.compute_list {
            if let Some(p) = b.provisional.take() {
                b.pairs.hist = p.pairs;
                b.wall_lists = p.walls;
                b.forces_valid = false;
            }
        }
    }

    /// The list, history and flags as a restart file keeps them: the history from before a
    /// provisional evaluation, if one is pending, and the list from before a compute's (which
    /// is in the storage order), marked stale, so that reading the file and going on evolves
    /// as the simulation itself would.
    pub(crate) fn saved_list(&self) -> SavedList<'_> {
        let Some(b) = &self.compute_list else {
            let (pair_hist, wall_lists, forces_valid) = match &self.provisional {
                Some(p) => (&p.pairs, &p.walls[..], false),
                None => (&self.pairs.hist, &self.wall_lists[..], self.forces_valid),
            };
            return SavedList {
                pairs: &self.pairs,
                candidates: &self.candidates,
                pair_hist,
                wall_lists,
                pos_ref: &self.pos_ref,
                radius_ref: &self.radius_ref,
                wall_ref: &self.wall_ref,
                len_ref: self.len_ref,
                tilt_ref: self.tilt_ref,
                skin: self.skin,
                rebuilds: self.rebuilds,
                list_valid: self.list_valid,
                forces_valid,
            };
        };
        let (pair_hist, wall_lists, forces_valid) = match &b.provisional {
            Some(p) => (&p.pairs, &p.walls[..], false),
            None => (
                &b.pairs.hist,
                &b.wall_lists[..],
                b.forces_valid && self.forces_valid,
            ),
        };
        SavedList {
            pairs: &b.pairs,
            candidates: &b.candidates,
            pair_hist,
            wall_lists,
            pos_ref: &b.pos_ref,
            radius_ref: &b.radius_ref,
            wall_ref: &b.wall_ref,
            len_ref: b.len_ref,
            tilt_ref: b.tilt_ref,
            skin: self.restored_skin(b),
            rebuilds: b.rebuilds,
            list_valid: false,
            forces_valid,
        }
    }

    /// The skin with a compute's list put back: its automatic value unset again, unless the
    /// skin was set since.
    fn restored_skin(&self, b: &ListBefore) -> f64 {
        match b.auto_skin {
            Some(a) if self.skin == a => b.skin,
            _ => self.skin,
        }
    }

    /// Makes the last evaluation part of the run (a step or a heal builds on it).
    pub(crate) fn commit_provisional(&mut self) {
        self.provisional = None;
    }

    /// Removes the particles with these ids (a region emptied, particles leaving an outlet);
    /// returns how many went. Every contact between the remaining particles keeps its
    /// history; the ids of the rest do not change. What the removed particles carried
    /// (kinetic, elastic and gravitational energy) leaves the ledger as an edit does (`measure::energies`).
    pub fn remove_particles(&mut self, ids: &[u64]) -> Result<usize> {
        let n = self.particles.len();
        let removed = self.selected(ids)?;
        // the history as the run left it, not as a compute's evaluation left it
        self.restore_list();
        self.discard_provisional();
        let keep: Vec<u32> = (0..n as u32).filter(|&i| !removed[i as usize]).collect();
        let mut new_index = vec![u32::MAX; n];
        for (k, &o) in keep.iter().enumerate() {
            new_index[o as usize] = k as u32;
        }
        self.particles.permute(&keep);
        self.particles.drop_unused_external_forces();
        self.pairs.remove_particles(&new_index);
        self.candidates.remove_particles(&new_index);
        for list in &mut self.wall_lists {
            list.remove_particles(&new_index);
        }
        // per-particle bookkeeping of the list: the rebuild that follows sets it anew
        self.pos_ref.clear();
        self.radius_ref.clear();
        self.pos_prune.clear();
        self.radius_prune.clear();
        self.invalidate();
        self.invalidate_forces();
        Ok(n - keep.len())
    }

    /// The particles with these ids, as a flag per storage index; an id not in the
    /// simulation is refused by name.
    fn selected(&self, ids: &[u64]) -> Result<Vec<bool>> {
        let mut chosen = vec![false; self.particles.len()];
        for i in self.indices(ids)? {
            chosen[i] = true;
        }
        Ok(chosen)
    }

    /// The storage index of each of these ids, in their order; an id not in the simulation is
    /// refused by name.
    fn indices(&self, ids: &[u64]) -> Result<Vec<usize>> {
        let index: std::collections::HashMap<u64, usize> = self
            .particles
            .id
            .iter()
            .enumerate()
            .map(|(i, &id)| (id, i))
            .collect();
        ids.iter()
            .enumerate()
            .map(|(k, id)| {
                index.get(id).copied().ok_or_else(|| Error::Parameter {
                    name: format!("ids[{k}]"),
                    value: id.to_string(),
                    allowed: "the id of a particle in the simulation (its `ids`)".into(),
                })
            })
            .collect()
    }

    /// Freezes (or frees) the particles with these ids; returns how many changed. A frozen
    /// particle is stopped (velocity and spin set to zero) and stays where it is: forces,
    /// torques and gravity no longer move it, while its contacts push on the others (a rough
    /// wall of particles). Freed, it moves on from the velocity and spin it had (from rest,
    /// unless `set_frozen_motion` gave it some).
    pub fn set_frozen(&mut self, ids: &[u64], frozen: bool) -> Result<usize> {
        if frozen {
            let zero = vec![Vec3::ZERO; ids.len()];
            return self.set_frozen_motion(ids, &zero, &zero);
        }
        let chosen = self.selected(ids)?;
        let p = &mut self.particles;
        let mut changed = 0;
        for (i, _) in chosen.iter().enumerate().filter(|(_, &c)| c) {
            changed += p.frozen[i] as usize;
            p.frozen[i] = false;
        }
        p.refresh_inverse();
        if changed > 0 {
            self.invalidate_forces();
        }
        Ok(changed)
    }

    /// Freezes the particles with these ids and gives each the velocity (m/s) and spin (rad/s)
    /// at the same place in `vel` and `omega`: they move at it from now on, whatever acts on
    /// them (a rough wall that shears, an indenter, a plate of particles), and the work that
    /// takes is booked in `drive_work`. Returns how many were not frozen before. Lengths other
    /// than that of `ids`, values that are not finite and unknown ids are refused by name
    /// before anything changes.
    pub fn set_frozen_motion(
        &mut self,
        ids: &[u64],
        vel: &[Vec3],
        omega: &[Vec3],
    ) -> Result<usize> {
        check_per_id(ids, &[("velocity", vel), ("spin", omega)])?;
        let at = self.indices(ids)?;
        let p = &mut self.particles;
        let (mut frozen_now, mut edited) = (vec![false; p.len()], false);
        for (k, &i) in at.iter().enumerate() {
            frozen_now[i] |= !p.frozen[i];
            edited |= !p.frozen[i] || p.vel[i] != vel[k] || p.omega[i] != omega[k];
            p.frozen[i] = true;
            p.vel[i] = vel[k];
            p.omega[i] = omega[k];
        }
        p.refresh_inverse();
        // (what changes nothing keeps the last forces: the same bits as no call)
        if edited {
            self.invalidate_forces();
        }
        Ok(frozen_now.iter().filter(|&&c| c).count())
    }

    /// Sets a constant external force (N) and torque (N m) on the particles with these ids,
    /// one of each per id (they replace what was set before; zero removes it): a point load,
    /// a body force of one's own, a coupling to a fluid solver between runs. Their work is
    /// booked in `external_force_work`. The forces of the last evaluation change by the loads'
    /// change (no contact is evaluated anew, so setting the same loads changes nothing).
    /// Returns how many particles carry an external force or torque afterwards. Lengths other
    /// than that of `ids`, values that are not finite and unknown ids are refused by name
    /// before anything changes.
    pub fn set_external_force(
        &mut self,
        ids: &[u64],
        force: &[Vec3],
        torque: &[Vec3],
    ) -> Result<usize> {
        check_per_id(ids, &[("force", force), ("torque", torque)])?;
        let at = self.indices(ids)?;
        let p = &self.particles;
        let now = |i: usize| match p.has_external_forces() {
            true => (p.ext_force[i], p.ext_torque[i]),
            false => (Vec3::ZERO, Vec3::ZERO),
        };
        let changed = at
            .iter()
            .enumerate()
            .any(|(k, &i)| now(i) != (force[k], torque[k]));
        // the last forces take the loads' change as it is, unless they are a compute's
        // provisional evaluation, which an edit puts back (then they are evaluated anew)
        let valid = self.forces_valid && self.provisional.is_none();
        if changed && !valid {
            self.invalidate_forces();
        }
        let valid = valid && changed;
        let p = &mut self.particles;
        if !p.has_external_forces() {
            p.ext_force = vec![Vec3::ZERO; p.len()];
            p.ext_torque = vec![Vec3::ZERO; p.len()];
        }
        for (k, &i) in at.iter().enumerate() {
            if valid {
                // the contacts' forces stand: the last evaluation changes by the loads' change
                // alone (re-evaluating every contact for it would advance no spring, but cost a
                // pass and move the bits of a coupling that sets the same loads every step)
                p.force[i] += force[k] - p.ext_force[i];
                p.torque[i] += torque[k] - p.ext_torque[i];
            }
            p.ext_force[i] = force[k];
            p.ext_torque[i] = torque[k];
        }
        p.drop_unused_external_forces();
        Ok((0..p.ext_force.len())
            .filter(|&i| p.ext_force[i] != Vec3::ZERO || p.ext_torque[i] != Vec3::ZERO)
            .count())
    }

    /// Deforms the periodic box from the next step on: each periodic axis's length changes at
    /// the true strain rate e_k (L' = e_k L, so L = L_0 exp(e_k t); negative compresses), and
    /// every position with it, affinely about the box's lower corner. Velocities stay the
    /// particles' own, relative to the affine flow: each contact sees the flow's part of its
    /// relative velocity, e (x) r_ij, in its dashpots and springs, and the kinetic energy and
    /// stress are those of the motion relative to the flow. The flow's inertia (forces of
    /// order m e v) is left out, as it is in quasi-static periodic compression. Its work is
    /// `box_work`. A rate changes the contacts' dashpot forces, so the next step first
    /// evaluates them anew. Bounded axes have walls instead, and a rate along one is refused.
    /// Walls (whose planes contain every periodic axis) stretch with the box: their surface
    /// moves with the flow, so a wall contact sees the particle's own velocity, and a wall's
    /// area follows the box.
    pub fn set_strain_rate(&mut self, rate: Vec3) -> Result<()> {
        if !rate.is_finite() {
            return Err(Error::Parameter {
                name: "strain_rate".into(),
                value: format!("{:?}", rate.to_array()),
                allowed: "finite numbers (1/s)".into(),
            });
        }
        self.check_strain_per_step(rate, self.dt)?;
        if let Some(k) = (0..3).find(|&k| rate.get(k) != 0.0 && !self.domain.periodic[k]) {
            return Err(Error::Parameter {
                name: format!("strain_rate[{k}]"),
                value: format!("{}", rate.get(k)),
                allowed: format!(
                    "0: axis {k} is bounded (move a wall instead); only periodic axes deform"
                ),
            });
        }
        if rate != self.strain_rate {
            self.invalidate_forces();
            self.strain_rate = rate;
            self.set_flow_of_pairs();
        }
        Ok(())
    }

    /// Shears the periodic box from the next step on: the velocity gradient gets the shear
    /// rates `rate` = (dv_x/dy, dv_x/dz, dv_y/dz), 1/s, above its diagonal (whose strain rates
    /// `set_strain_rate` sets), so the flow u = G (x - lo) tilts the cell (`Domain::tilt`,
    /// LAMMPS's xy, xz and yz) and maps every position with it, as `set_strain_rate` does. A
    /// steady shear rate is Lees-Edwards' sliding images: each time a tilt passes half its
    /// edge's length the cell flips to the same lattice of images tilted the other way, and
    /// the list is rebuilt. Velocities are the particles' own, relative to the flow (as in
    /// SLLOD, without its inertia term), and each contact sees the flow's part of its relative
    /// velocity; the work enters `box_work`. A tilt needs both of its axes periodic.
    pub fn set_shear_rate(&mut self, rate: [f64; 3]) -> Result<()> {
        use crate::boundary::domain::{TILT_AXES, TILT_NAMES};
        if let Some(k) = (0..3).find(|&k| !rate[k].is_finite()) {
            return Err(Error::Parameter {
                name: format!("shear_rate[{k}] ({})", TILT_NAMES[k]),
                value: format!("{}", rate[k]),
                allowed: "finite numbers (1/s)".into(),
            });
        }
        self.check_shear_per_step(rate, self.dt)?;
        for (k, (a, b)) in TILT_AXES.iter().enumerate() {
            if rate[k] != 0.0 && !(self.domain.periodic[*a] && self.domain.periodic[*b]) {
                return Err(Error::Parameter {
                    name: format!("shear_rate[{k}] ({})", TILT_NAMES[k]),
                    value: format!("{}", rate[k]),
                    allowed: format!(
                        "0: the {} shear needs axes {} and {} periodic (shear a bounded \
                         sample with moving walls or driven frozen particles instead)",
                        TILT_NAMES[k],
                        "xyz".as_bytes()[*a] as char,
                        "xyz".as_bytes()[*b] as char
                    ),
                });
            }
        }
        self.check_shear_fits(rate)?;
        if rate != self.shear_rate {
            self.invalidate_forces();
            self.shear_rate = rate;
            self.set_flow_of_pairs();
        }
        Ok(())
    }

    /// A steady shear skews the cell up to half an edge of tilt before each flip: there its
    /// widths across the faces must still hold the minimum image's 2 (2 a_max + skin), or the
    /// run would stop many steps in. Checked with the particles there now (none: nothing).
    fn check_shear_fits(&self, rate: [f64; 3]) -> Result<()> {
        use crate::boundary::domain::TILT_AXES;
        let p = &self.particles;
        if p.is_empty() || rate == [0.0; 3] {
            return Ok(());
        }
        let a_max = p.radius.iter().cloned().fold(0.0, f64::max);
        let skin = if self.skin > 0.0 {
            self.skin
        } else {
            0.2 * a_max
        };
        let need = 2.0 * (2.0 * a_max + skin);
        // the tilts that reach half an edge: the sheared ones, and xz through yz's flips
        let mut varies = rate.map(|g| g != 0.0);
        varies[1] |= varies[2] && (rate[0] != 0.0 || self.domain.tilt[0] != 0.0);
        for signs in 0..8u32 {
            let mut d = self.domain;
            for (k, &(a, _)) in TILT_AXES.iter().enumerate() {
                if varies[k] {
                    let sign = if (signs >> k) & 1 == 1 { 1.0 } else { -1.0 };
                    d.tilt[k] = sign * 0.5 * d.length(a);
                }
            }
            if let Some(k) = (0..3).find(|&k| d.periodic[k] && d.width(k) < need) {
                return Err(Error::Parameter {
                    name: "shear_rate".into(),
                    value: format!("{rate:?}"),
                    allowed: format!(
                        "a box that holds it: at the largest tilt before a flip, {:?}, the cell is \
                         {:e} m wide across axis {k}, below 2 (2 a_max + skin) = {need:e} m, \
                         where the minimum image misses contacts; lengthen the box (a cube \
                         needs 1.12 times that length per side)",
                        d.tilt,
                        d.width(k)
                    ),
                });
            }
        }
        Ok(())
    }

    /// The box's shear rates (dv_x/dy, dv_x/dz, dv_y/dz), 1/s (`set_shear_rate`).
    pub fn shear_rate(&self) -> [f64; 3] {
        self.shear_rate
    }

    fn check_shear_per_step(&self, rate: [f64; 3], dt: f64) -> Result<()> {
        use crate::boundary::domain::TILT_NAMES;
        if self.allow_large_dt {
            return Ok(());
        }
        if let Some(k) = (0..3).find(|&k| rate[k].abs() * dt > MAX_STRAIN_PER_STEP) {
            return Err(Error::Parameter {
                name: format!("shear_rate[{k}] ({})", TILT_NAMES[k]),
                value: format!("{}", rate[k]),
                allowed: format!(
                    "|g| dt <= {MAX_STRAIN_PER_STEP:e}, i.e. |g| <= {:e} 1/s at dt = {dt:e} s \
                     (quasi-static needs g t_c << 1), or set allow_large_dt",
                    MAX_STRAIN_PER_STEP / dt
                ),
            });
        }
        Ok(())
    }

    /// The pairs' laws take the box's flow (walls' do not: they stretch with the box).
    fn set_flow_of_pairs(&mut self) {
        for p in &mut self.pair_params {
            p.flow = self.strain_rate.to_array();
            p.shear = self.shear_rate;
            p.flows = p.flow != [0.0; 3] || p.shear != [0.0; 3];
        }
    }

    /// A rate that strains the box by more than `MAX_STRAIN_PER_STEP` in one step is refused
    /// (unless `allow_large_dt`): far from quasi-static, and a typo's 1e6 1/s took the box to
    /// 1e130 m in three steps.
    fn check_strain_per_step(&self, rate: Vec3, dt: f64) -> Result<()> {
        if self.allow_large_dt {
            return Ok(());
        }
        if let Some(k) = (0..3).find(|&k| rate.get(k).abs() * dt > MAX_STRAIN_PER_STEP) {
            return Err(Error::Parameter {
                name: format!("strain_rate[{k}]"),
                value: format!("{}", rate.get(k)),
                allowed: format!(
                    "|e| dt <= {MAX_STRAIN_PER_STEP:e}, i.e. |e| <= {:e} 1/s at dt = {dt:e} s \
                     (quasi-static needs e t_c << 1), or set allow_large_dt",
                    MAX_STRAIN_PER_STEP / dt
                ),
            });
        }
        Ok(())
    }

    /// Before a step of a box that shrinks: its next lengths must still hold the minimum
    /// image's 2 (2 a_max + skin), or the step is refused before it moves anything.
    fn check_box_shrink(&self) -> Result<()> {
        let e = self.strain_rate;
        let l = self.domain.lengths();
        let tilted = self.shear_rate != [0.0; 3] || self.domain.tilted();
        let next_cell = tilted.then(|| {
            self.domain
                .mapped(&flow_map(e, self.shear_rate, self.dt))
                .flipped()
                .0
        });
        // (a tilted cell: its width across the faces, which the shear narrows until it flips)
        let next = |k: usize| match &next_cell {
            Some(d) => d.width(k),
            None => l.get(k) * (e.get(k) * self.dt).exp(),
        };
        let a_max = if self.growth_rate > 0.0 {
            par::max(self.particles.len(), self.parallel(), |i| {
                self.particles.radius[i]
            })
        } else {
            self.a_max_ref.max(0.0)
        };
        let need = 2.0 * (2.0 * a_max + self.skin);
        let narrows = |k: usize| self.domain.periodic[k] && (e.get(k) < 0.0 || tilted);
        match (0..3).find(|&k| narrows(k) && next(k) < need) {
            None => Ok(()),
            Some(k) if e.get(k) >= 0.0 => Err(Error::Parameter {
                name: "shear_rate".into(),
                value: format!("{:?}", self.shear_rate),
                allowed: format!(
                    "a smaller tilt from step {}: the tilted cell's width across axis {k} would \
                     narrow to {:e} m, below 2 (2 a_max + skin) = {need:e} m, where the minimum \
                     image misses contacts; use a box longer along the tilted edges",
                    self.step,
                    next(k)
                ),
            }),
            Some(k) => Err(Error::Parameter {
                name: format!("strain_rate[{k}]"),
                value: format!("{}", e.get(k)),
                allowed: format!(
                    ">= 0 from step {}: the periodic box along axis {k} (now {:e} m) would shrink \
                     to {:e} m, below 2 (2 a_max + skin) = {need:e} m, where the minimum image \
                     misses contacts; stop the compression here, or use a smaller skin",
                    self.step,
                    l.get(k),
                    next(k)
                ),
            }),
        }
    }

    /// The box's true strain rate per axis, 1/s (`set_strain_rate`).
    pub fn strain_rate(&self) -> Vec3 {
        self.strain_rate
    }

    /// Whether the box deforms (`set_strain_rate`, `set_shear_rate`).
    pub fn box_deforms(&self) -> bool {
        self.strain_rate != Vec3::ZERO || self.shear_rate != [0.0; 3]
    }

    /// v plus the flow's part of the relative velocity of two points r apart while the box
    /// deforms (v itself, bit for bit, while it does not).
    #[inline]
    pub(crate) fn plus_flow(&self, v: Vec3, r: Vec3) -> Vec3 {
        let e = self.strain_rate;
        let [gxy, gxz, gyz] = self.shear_rate;
        if self.shear_rate != [0.0; 3] {
            return v + Vec3::new(
                e.x * r.x + gxy * r.y + gxz * r.z,
                e.y * r.y + gyz * r.z,
                e.z * r.z,
            );
        }
        if e == Vec3::ZERO {
            return v;
        }
        v + Vec3::new(e.x * r.x, e.y * r.y, e.z * r.z)
    }

    /// Whether any frozen particle moves (its drive then does work, `drive_work`).
    pub fn any_frozen_moving(&self) -> bool {
        let p = &self.particles;
        (0..p.len()).any(|i| p.frozen[i] && (p.vel[i] != Vec3::ZERO || p.omega[i] != Vec3::ZERO))
    }

    /// The power the frozen particles' forces and torques deliver along their motion,
    /// sum of F . v + T . omega over them, W (the drive's is its negative).
    fn frozen_power(&self) -> f64 {
        let p = &self.particles;
        (0..p.len())
            .filter(|&i| p.frozen[i])
            .map(|i| p.force[i].dot(p.vel[i]) + p.torque[i].dot(p.omega[i]))
            .sum()
    }

    // ------------------------------------------------------------------ time step

    /// Calls `f(material, inertia, what)` for the lightest pair of every kind that can form:
    /// two free particles of each pair of species (of one species only where it has two), a
    /// free particle of each species with a frozen one of each species and with each wall (an
    /// infinite partner).
    fn for_each_lightest_pair(
        &self,
        mut f: impl FnMut(&Material, &PairInertia, &dyn Fn() -> String),
    ) {
        // frozen particles are not integrated: they bound no pair of their own, and against a
        // free one they are an infinite mass (m_red = the free one's mass)
        let s = self.species.len();
        let p = &self.particles;
        // per species: the lightest and the largest free particle (rolling and torsion are
        // stiffest against a large partner: d* grows with it), and the largest frozen radius
        let (mut lightest, mut largest): (Vec<Option<usize>>, Vec<Option<usize>>) =
            (vec![None; s], vec![None; s]);
        let mut frozen_a_max: Vec<Option<f64>> = vec![None; s];
        let mut count = vec![0usize; s];
        for i in 0..p.len() {
            let sp = p.species[i] as usize;
            if p.frozen[i] {
                frozen_a_max[sp] =
                    Some(frozen_a_max[sp].map_or(p.radius[i], |a| a.max(p.radius[i])));
                continue;
            }
            if lightest[sp].is_none_or(|k| p.mass[i] < p.mass[k]) {
                lightest[sp] = Some(i);
            }
            if largest[sp].is_none_or(|k| p.radius[i] > p.radius[k]) {
                largest[sp] = Some(i);
            }
            count[sp] += 1;
        }
        let one = |i: usize| (p.mass[i], p.radius[i], p.inertia[i]);
        for a in 0..s {
            let (Some(i), Some(i_big)) = (lightest[a], largest[a]) else {
                continue;
            };
            for b in 0..s {
                if let Some(a_f) = frozen_a_max[b] {
                    // an infinite mass and inertia, its size in d*
                    f(
                        &self.pair_material[a * s + b],
                        &PairInertia::with_rigid(one(i), Some(a_f)),
                        &|| format!("species {a} with a frozen particle of species {b}"),
                    );
                }
                if b < a || count[b] == 0 || (a == b && count[a] < 2) {
                    continue;
                }
                let (j, j_big) = (lightest[b].unwrap_or(i), largest[b].unwrap_or(i_big));
                let mut pair = PairInertia::of_pair(one(i), one(j));
                for (x, y) in [(i, j_big), (i_big, j)] {
                    let rot = PairInertia::of_pair(one(x), one(y)).inv_m_rot;
                    pair.inv_m_rot = pair.inv_m_rot.max(rot);
                }
                f(&self.pair_material[a * s + b], &pair, &|| {
                    format!("species {a} with species {b}")
                });
            }
            let against_wall = PairInertia::with_rigid(one(i), None);
            for (w, row) in self.wall_material.iter().enumerate() {
                f(&row[a], &against_wall, &|| {
                    format!("species {a} with wall {w}")
                });
            }
        }
    }

    /// The shortest contact duration of any pair that can form, s (spec "Time step").
    pub fn contact_duration(&self) -> f64 {
        let mut best = f64::INFINITY;
        self.for_each_lightest_pair(|mat, inertia, _| {
            best = best.min(contact_duration_of(mat.k2, mat.gamma_n, inertia.m_red));
        });
        best
    }

    /// Refuses dt > t_c/10 unless `allow_large_dt`; and, since t_c grows without bound as a
    /// pair nears critical damping (and an overdamped pair's t_c is its undamped one), also a
    /// dt above half the explicit integrator's stability limits of any pair: sqrt(k2/m_red) dt
    /// < 2 and gamma_n dt/m_red < 2 (at damping ratios above about 0.85, dt = t_c/10 exceeds
    /// them; near 1 it is unstable), and the same of the tangential, rolling and torsion
    /// springs and dashpots with their modes' masses (a stiff k_s or a gamma_t = gamma_n at a
    /// high damping ratio blew up, or gained energy, at dt = t_c/10).
    pub fn check_time_step(&self) -> Result<()> {
        if self.allow_large_dt {
            return Ok(());
        }
        self.check_strain_per_step(self.strain_rate, self.dt)?;
        self.check_shear_per_step(self.shear_rate, self.dt)?;
        if self.growth_rate.abs() * self.dt > MAX_STRAIN_PER_STEP {
            // (as a box's strain: a typo's 1e30 1/s left infinite radii after one step)
            return Err(Error::Parameter {
                name: "growth_rate".into(),
                value: format!("{}", self.growth_rate),
                allowed: format!(
                    "|g_r| dt <= {MAX_STRAIN_PER_STEP:e}, i.e. |g_r| <= {:e} 1/s at dt = {:e} s \
                     (quasi-static growth needs g_r t_c << 1), or set allow_large_dt",
                    MAX_STRAIN_PER_STEP / self.dt,
                    self.dt
                ),
            });
        }
        let t_c = self.contact_duration();
        // (a few ulps of slack: dt = 0.1 t_c, as a config's dt_factor gives it, can round one
        // ulp above t_c/10)
        let slack = 1.0 + 4.0 * f64::EPSILON;
        if t_c.is_finite() && self.dt > t_c / 10.0 * slack {
            return Err(Error::TimeStep {
                dt: self.dt,
                t_c,
                limit: format!("t_c/10 = {:e} s", t_c / 10.0),
            });
        }
        let mut worst: Option<(f64, String)> = None;
        self.for_each_lightest_pair(|mat, inertia, what| {
            // each spring and dashpot is an explicit oscillator of its own mode's mass: the
            // normal one m_red, the tangential one m_t (2/7 m_red for equal solid spheres: the
            // contact point moves by rolling too), rolling and torsion I/d*^2 (spec
            // "Tangential, rolling and torsion resistance")
            let inv_m = inertia.m_red.recip();
            let modes = [
                ("k2", mat.k2, "gamma_n", mat.gamma_n, "m_red", inv_m),
                (
                    "k_s",
                    mat.k_s,
                    "gamma_t",
                    mat.gamma_t,
                    "m_t",
                    inertia.inv_m_t,
                ),
                (
                    "k_r",
                    mat.k_r,
                    "gamma_r",
                    mat.gamma_r,
                    "I/d*^2",
                    inertia.inv_m_rot,
                ),
                (
                    "k_o",
                    mat.k_o,
                    "gamma_o",
                    mat.gamma_o,
                    "I/d*^2",
                    inertia.inv_m_rot,
                ),
            ];
            for (k_name, k, g_name, g, m_name, inv_m) in modes {
                let (omega, rate) = ((k * inv_m).sqrt(), g * inv_m);
                let (limit, why) = if rate > omega {
                    (1.0 / rate, format!("{g_name}/{m_name} = {rate:e} 1/s"))
                } else {
                    (
                        1.0 / omega,
                        format!("sqrt({k_name}/{m_name}) = {omega:e} 1/s"),
                    )
                };
                if limit.is_finite() && worst.as_ref().is_none_or(|(l, _)| limit < *l) {
                    worst = Some((limit, format!("{} ({why})", what())));
                }
            }
        });
        if let Some((limit, what)) = worst {
            if self.dt > limit * slack {
                return Err(Error::TimeStepDamping {
                    dt: self.dt,
                    limit,
                    what,
                });
            }
        }
        // background damping, f = -gamma_b v and t = -gamma_br a^2 w, is explicit too: its
        // velocity is multiplied by (1 - gamma_b dt/m) per step, which flips sign above 1
        // and grows above 2; the lightest particle of each species bounds it
        if self
            .species
            .iter()
            .all(|m| m.gamma_b == 0.0 && m.gamma_br == 0.0)
        {
            return Ok(()); // undamped: no pass over the particles at each run's start
        }
        let p = &self.particles;
        let mut lightest: Vec<Option<usize>> = vec![None; self.species.len()];
        // (a frozen particle's damping moves nothing)
        for i in (0..p.len()).filter(|&i| !p.frozen[i]) {
            let s = p.species[i] as usize;
            if lightest[s].is_none_or(|k| p.mass[i] < p.mass[k]) {
                lightest[s] = Some(i);
            }
        }
        for (s, k) in lightest.iter().enumerate() {
            let (Some(i), m) = (*k, &self.species[s]) else {
                continue;
            };
            let (rate_t, rate_r) = (
                m.gamma_b / p.mass[i],
                m.gamma_br * p.radius[i] * p.radius[i] / p.inertia[i],
            );
            let (rate, which) = if rate_t >= rate_r {
                (rate_t, "gamma_b/m")
            } else {
                (rate_r, "gamma_br a^2/I")
            };
            if rate > 0.0 && self.dt > slack / rate {
                return Err(Error::TimeStepBackground {
                    dt: self.dt,
                    limit: 1.0 / rate,
                    what: format!(
                        "species {s}'s lightest particle (id {}, {which} = {rate:e} 1/s)",
                        p.id[i]
                    ),
                });
            }
        }
        Ok(())
    }

    /// Refuses a particle whose centre lies behind a wall (on the side its normal points
    /// away from): its overlap would be its radius plus that depth, a force that fires it
    /// into the sample (a packing placed without regard to the walls, or a particle that has
    /// tunnelled through one).
    pub fn check_sides_of_walls(&self) -> Result<()> {
        for (w, wall) in self.walls.iter().enumerate() {
            let p = &self.particles;
            if let Some(i) = (0..p.len()).find(|&i| wall.gap(p.pos[i]) < 0.0) {
                let side = match wall.shape {
                    WallShape::Plane => {
                        "on the wall's back side (the side its normal points \
                                         away from); place particles where the normals point"
                    }
                    WallShape::Cylinder { inside: true, .. } => {
                        "outside the cylinder; place particles inside it"
                    }
                    WallShape::Cylinder { inside: false, .. } => {
                        "inside the post; place particles outside it"
                    }
                };
                return Err(Error::State(format!(
                    "particle id {} lies behind wall {w}: its centre is {:e} m {side}",
                    p.id[i],
                    -wall.gap(p.pos[i])
                )));
            }
        }
        Ok(())
    }

    /// Runs `steps` time steps.
    pub fn run(&mut self, steps: u64) -> Result<()> {
        self.run_steps(steps, |_| true, true)
    }

    /// Runs at most `steps` steps, stopping early (after a step) when `keep_going` is false.
    pub fn run_while(
        &mut self,
        steps: u64,
        keep_going: impl FnMut(&Simulation) -> bool + Send,
    ) -> Result<()> {
        self.run_steps(steps, keep_going, false)
    }

    /// `fuse_kicks`: nothing looks at the state between steps, so a step's closing half kick
    /// may wait for the next step's opening one (see `step`).
    fn run_steps(
        &mut self,
        steps: u64,
        mut keep_going: impl FnMut(&Simulation) -> bool + Send,
        fuse_kicks: bool,
    ) -> Result<()> {
        // the step counter (u64) must hold the last step: refused before anything moves
        if self.step.checked_add(steps).is_none() {
            return Err(Error::Parameter {
                name: "steps".into(),
                value: steps.to_string(),
                allowed: format!(
                    "at most {} more: the step counter stands at {} of its maximum 2^64 - 1",
                    u64::MAX - self.step,
                    self.step
                ),
            });
        }
        self.check_time_step()?;
        self.check_sides_of_walls()?;
        if self.particles.is_empty() {
            self.time += self.dt * steps as f64;
            self.step += steps;
            // (the box still deforms: L = L_0 exp(e t) holds when particles come)
            if self.shear_rate != [0.0; 3] || self.domain.tilted() {
                let m = flow_map(self.strain_rate, self.shear_rate, self.dt);
                for _ in 0..steps {
                    self.domain = self.domain.mapped(&m).flipped().0;
                    for (s, g) in self.shear_strain.iter_mut().zip(self.shear_rate) {
                        *s += g * self.dt;
                    }
                }
                return Ok(());
            }
            for k in 0..3 {
                let e = self.strain_rate.get(k);
                if e != 0.0 {
                    let (lo, l) = (self.domain.lo.get(k), self.domain.length(k));
                    self.domain
                        .hi
                        .set(k, lo + l * (e * self.dt * steps as f64).exp());
                }
            }
            return Ok(());
        }
        self.with_team(|s| s.run_inner(steps, &mut keep_going, fuse_kicks))
    }

    /// Runs `f` with the parallel helpers on this simulation's team (a nested call keeps the
    /// team already entered).
    fn with_team<R>(&mut self, f: impl FnOnce(&mut Self) -> R) -> R {
        let team = self.team.take();
        let entered = team.as_ref().map(par::Team::enter);
        let r = f(self);
        drop(entered);
        self.team = team;
        r
    }

    /// Puts the parallel helpers on this simulation's team until the guard drops (for computes,
    /// which take `&Simulation`).
    pub fn enter_team(&self) -> Option<par::Entered<'_>> {
        self.team.as_ref().map(par::Team::enter)
    }

    fn run_inner(
        &mut self,
        steps: u64,
        keep_going: &mut (impl FnMut(&Simulation) -> bool + Send),
        fuse_kicks: bool,
    ) -> Result<()> {
        // gravity's and the drive's work are booked at each half kick, so with either every
        // kick stays apart (a frozen particle's velocity and spin stay as they are in a run)
        let driven = self.any_frozen_moving();
        let fuse = fuse_kicks && self.gravity == Vec3::ZERO && !driven;
        let mut pending = false;
        for s in 0..steps {
            let defer = fuse && s + 1 < steps;
            self.step(pending, defer, driven)?;
            pending = defer;
            if !keep_going(self) {
                break;
            }
        }
        Ok(())
    }

    /// Whether the step's loops run on the thread pool: with more than one thread and enough
    /// particles to pay for the hand-overs (results are the same bits either way).
    fn parallel(&self) -> bool {
        self.threads > 1 && self.particles.len() >= self.parallel_min_particles
    }

    /// Brings list and forces up to date without advancing time (before a first step, after
    /// edits), keeping the evaluation as a zero-length step would.
    pub fn prepare(&mut self) -> Result<()> {
        self.with_team(|s| s.prepare_here(false))?;
        self.commit_provisional();
        Ok(())
    }

    /// `prepare` for a compute: the evaluation is provisional (`provisional`): a step, a heal
    /// or `prepare` keeps it, an edit puts the history before it back.
    pub fn prepare_for_compute(&mut self) -> Result<()> {
        self.with_team(|s| s.prepare_here(true))
    }

    /// `provisional`: for a compute (an edit after it puts the history back); a step's own
    /// evaluation is not.
    fn prepare_here(&mut self, provisional: bool) -> Result<()> {
        if !provisional {
            // (a compute's list is in the storage order; the force loop's slabs need cells)
            self.restore_list();
        }
        if !self.list_valid {
            if provisional {
                self.list_for_compute()?;
            } else {
                self.rebuild()?;
            }
        }
        if self.pos_prune.len() != self.particles.len() {
            // a list restored from a restart file is pruned here
            self.prune();
        }
        if !self.forces_valid {
            if provisional && self.provisional.is_none() {
                self.provisional = Some(Provisional {
                    pairs: self.pairs.hist.clone(),
                    walls: self.wall_lists.clone(),
                });
            }
            // no time passes: the springs must not advance (dt = 0 in the law)
            self.compute_forces(0.0, false);
            self.forces_valid = true;
        }
        Ok(())
    }

    /// Whether the neighbour list and forces describe the current state (computes need it).
    pub fn is_prepared(&self) -> bool {
        self.list_valid
            && self.forces_valid
            && self.pairs.row_start.len() == self.particles.len() + 1
    }

    /// One velocity-Verlet step: half kick, drift, boundaries, (rebuild), forces, half kick.
    pub fn step_once(&mut self) -> Result<()> {
        let driven = self.any_frozen_moving();
        self.step(false, false, driven)
    }

    /// A step whose closing half kick waits (`defer`) for the next step, which then gives both
    /// half kicks in its first pass (`pending`): v + h a + h a, the same operations in the same
    /// order as two passes, one pass over the particles less. Only `run` uses it, which no
    /// one observes between its steps; any error leaves the state as `step_once` would.
    /// `driven`: some frozen particle moves (`any_frozen_moving`), so each half kick books the
    /// drive's work.
    fn step(&mut self, pending: bool, defer: bool, driven: bool) -> Result<()> {
        if !pending {
            self.with_team(|s| s.prepare_here(false))?;
        }
        if self.box_deforms() {
            self.check_box_shrink()?;
        }
        self.commit_provisional();
        let dt = self.dt;
        if driven {
            // the opening half kick's share, from the forces it uses up (and clears)
            self.drive_work -= 0.5 * dt * self.frozen_power();
        }
        let parallel = self.parallel();
        let n = self.particles.len();
        // half kick, drift, and the largest displacements since the list was built and since
        // it was pruned, in one pass
        let [dmax2, dprune2] = {
            let h = 0.5 * dt;
            let p = &mut self.particles;
            let (pos, vel) = (SyncPtr(p.pos.as_mut_ptr()), SyncPtr(p.vel.as_mut_ptr()));
            let omega = SyncPtr(p.omega.as_mut_ptr());
            let (f, t) = (
                SyncPtr(p.force.as_mut_ptr()),
                SyncPtr(p.torque.as_mut_ptr()),
            );
            let (inv_m, inv_i) = (&p.inv_mass, &p.inv_inertia);
            let (pos_ref, pos_prune) = (&self.pos_ref, &self.pos_prune);
            // the forces are used up by this half kick and summed anew below, so this pass also
            // clears them (one pass less); until then they are not valid
            self.forces_valid = false;
            let isa = self.isa;
            par::max_by_chunks(n, parallel, |r| {
                // SAFETY: the chunks are disjoint ranges of 0..n
                let mut c = unsafe {
                    let len = r.len();
                    integrate::Chunk {
                        vel: std::slice::from_raw_parts_mut(vel.get().add(r.start), len),
                        omega: std::slice::from_raw_parts_mut(omega.get().add(r.start), len),
                        pos: std::slice::from_raw_parts_mut(pos.get().add(r.start), len),
                        force: std::slice::from_raw_parts_mut(f.get().add(r.start), len),
                        torque: std::slice::from_raw_parts_mut(t.get().add(r.start), len),
                        inv_mass: &inv_m[r.clone()],
                        inv_inertia: &inv_i[r.clone()],
                        pos_built: &pos_ref[r.clone()],
                        pos_pruned: &pos_prune[r.clone()],
                    }
                };
                integrate::open_step(isa, &mut c, h, dt, pending)
            })
        };
        self.gravity_half_kick_work(0.5 * dt);
        if self.particles.has_external_forces() {
            // at the half-step velocities, which the drift used (also after fused kicks)
            let p = &self.particles;
            let power: f64 = (0..p.len())
                .map(|i| p.ext_force[i].dot(p.vel[i]) + p.ext_torque[i].dot(p.omega[i]))
                .sum();
            self.external_force_work += dt * power;
        }
        if !dmax2.is_finite() {
            let (p, r) = (&self.particles, &self.pos_ref);
            // (a displacement so large that its square overflows counts too)
            let i = (0..n).find(|&i| {
                !p.pos[i].is_finite()
                    || !p.vel[i].is_finite()
                    || r.get(i)
                        .is_some_and(|&x| !(p.pos[i] - x).norm2().is_finite())
            });
            self.time += dt;
            self.step += 1;
            return Err(Error::Unstable {
                step: self.step,
                particle: i.map(|i| self.particles.id[i]),
                what: "position or velocity became NaN or infinite (is dt too large, or an input \
                       NaN?)"
                    .into(),
            });
        }
        self.time += dt;
        let deforms = self.box_deforms();
        if deforms {
            self.deform_box(dt);
        }
        self.move_walls();
        if let Err(e) = self.check_cylinders() {
            self.step += 1;
            return Err(e);
        }
        if self.growth_rate != 0.0 {
            if let Err(e) = self.grow(dt) {
                self.step += 1;
                return Err(e);
            }
        }
        if self.track_losses {
            self.losses += self.ended_losses(dt);
        }
        let dr_max = if self.growth_rate != 0.0 {
            par::max(n, parallel, |i| {
                self.particles.radius[i] - self.radius_ref[i]
            })
        } else {
            0.0
        };
        let dw_max = self
            .walls
            .iter()
            .zip(&self.wall_ref)
            .map(|(w, r)| (w.offset - r).abs())
            .fold(0.0, f64::max);
        // a deforming box moves every pair by its strain since the build: a pair beyond the
        // reach comes closer by at most (1 - the smallest stretch) times its distance
        let closer = |since: Vec3| {
            let l = self.domain.lengths();
            (0..3)
                .map(|k| 1.0 - l.get(k) / since.get(k))
                .fold(0.0, f64::max)
        };
        // (a tilted cell: the deformation's norm since then bounds how much closer)
        let tilted = self.domain.tilted() || self.tilt_ref != [0.0; 3];
        let (strain_built, strain_pruned) = match (deforms, tilted) {
            (true, false) => (closer(self.len_ref), closer(self.len_prune)),
            (true, true) => (
                self.domain
                    .strain_since(&cell_of(self.len_ref, self.tilt_ref)),
                self.domain
                    .strain_since(&cell_of(self.len_prune, self.tilt_prune)),
            ),
            (false, _) => (0.0, 0.0),
        };
        let a_max = self.a_max_ref + dr_max;
        // (a flip of the tilted cell changes the images: the list is rebuilt)
        if self.flip_due
            || 2.0 * (dmax2.sqrt() + dr_max) + dw_max + strain_built * (2.0 * a_max + self.skin)
                >= self.skin
        {
            if self.flip_due {
                self.flip_cell();
            }
            if let Err(e) = self.rebuild_at(self.step + 1) {
                // the state is in the middle of this step: count it, so time = step dt holds
                self.step += 1;
                return Err(e);
            }
        } else if self.pruned_reach < self.skin {
            let dr_prune = if self.growth_rate != 0.0 {
                par::max(n, parallel, |i| {
                    self.particles.radius[i] - self.radius_prune[i]
                })
            } else {
                0.0
            };
            let reach = self.pruned_reach;
            if 2.0 * (dprune2.sqrt() + dr_prune) + strain_pruned * (2.0 * a_max + reach) >= reach {
                self.adapt_prune_fraction();
                self.prune();
            }
        }
        let (virial_before, shear_before) = (self.box_virial, self.box_virial_shear);
        self.compute_forces(dt, true);
        self.forces_valid = true;
        if deforms {
            // the contacts' f (x) r before and after the step's stretch, by the trapezoidal rule
            let e = self.strain_rate;
            self.box_work -= 0.5 * dt * e.dot(virial_before + self.box_virial);
            if self.shear_rate != [0.0; 3] {
                let g = Vec3::from_array(self.shear_rate);
                self.box_work -= 0.5 * dt * g.dot(shear_before + self.box_virial_shear);
            }
        }
        self.book_wall_moves();
        if !defer {
            self.kick(0.5 * dt);
            if driven {
                self.drive_work -= 0.5 * dt * self.frozen_power();
            }
        }
        self.step += 1;
        Ok(())
    }

    /// One step's stretch of a deforming box: the lengths by exp(e dt), and every position (and
    /// the list's reference positions, so that their difference stays the particles' own
    /// displacement) affinely about the lower corner.
    fn deform_box(&mut self, dt: f64) {
        if self.shear_rate != [0.0; 3] || self.domain.tilted() {
            return self.deform_cell(dt);
        }
        // (an axis that does not deform keeps its bits: lo + (x - lo) need not be x)
        let mut axes = [None; 3];
        for (k, a) in axes.iter_mut().enumerate() {
            let e = self.strain_rate.get(k);
            if e != 0.0 {
                *a = Some((self.domain.lo.get(k), (e * dt).exp()));
            }
        }
        let g = self.gravity;
        if (0..3).any(|k| g.get(k) != 0.0 && axes[k].is_some()) {
            self.book_flow_lift(|x| {
                let mut dx = Vec3::ZERO;
                for (k, a) in axes.iter().enumerate() {
                    if let Some((lo, stretch)) = *a {
                        dx.set(k, (x.get(k) - lo) * (stretch - 1.0));
                    }
                }
                dx
            });
        }
        for v in [
            &mut self.particles.pos,
            &mut self.pos_ref,
            &mut self.pos_prune,
        ] {
            // (a pass of a few flops per particle: serial, and simple enough to vectorise)
            for x in v.iter_mut() {
                let mut c = x.to_array();
                for (ck, a) in c.iter_mut().zip(&axes) {
                    if let Some((lo, stretch)) = *a {
                        *ck = lo + (*ck - lo) * stretch;
                    }
                }
                *x = Vec3::from_array(c);
            }
        }
        for (k, a) in axes.iter().enumerate() {
            if let Some((lo, stretch)) = *a {
                let l = self.domain.length(k);
                self.domain.hi.set(k, lo + l * stretch);
            }
        }
    }

    /// The flow lifts or lowers every particle along gravity: the box does that work, booked
    /// from `dx`, the step's map's displacement of an unwrapped position (the map is affine in
    /// the unwrapped positions, which gravity's energy takes).
    fn book_flow_lift(&mut self, dx: impl Fn(Vec3) -> Vec3) {
        let (p, g) = (&self.particles, self.gravity);
        let lift: f64 = (0..p.len())
            .map(|i| -p.mass[i] * g.dot(dx(p.unwrapped(i, &self.domain))))
            .sum();
        self.box_work += lift;
    }

    /// `deform_box` for a sheared (tilted) cell: every position (and the list's reference
    /// positions) by the flow map M = exp(G dt) about the lower corner, the cell by h' = M h,
    /// and whether a tilt has passed half its edge: the flip that brings it back
    /// (`Domain::flipped`, `flip_cell`: the particles' image counts follow) comes with the
    /// step's rebuild, so that until then the list's images keep their meaning.
    fn deform_cell(&mut self, dt: f64) {
        let m = flow_map(self.strain_rate, self.shear_rate, dt);
        let lo = self.domain.lo;
        let map = |x: Vec3| lo + mat_vec(&m, x - lo);
        // the rows the map changes (a simple shear changes one coordinate): the others keep
        // their bits, and the pass over the particles does only what moves
        let moves: [bool; 3] =
            std::array::from_fn(|i| (0..3).any(|j| m[i][j] != if i == j { 1.0 } else { 0.0 }));
        if self.gravity != Vec3::ZERO {
            self.book_flow_lift(|x| map(x) - x);
        }
        for v in [
            &mut self.particles.pos,
            &mut self.pos_ref,
            &mut self.pos_prune,
        ] {
            // row by row, in order: M is upper triangular, so row i reads only coordinates
            // j >= i, which the rows before it left as they were
            if moves[0] {
                let (m0, m1, m2) = (m[0][0], m[0][1], m[0][2]);
                for x in v.iter_mut() {
                    x.x = lo.x + (m0 * (x.x - lo.x) + m1 * (x.y - lo.y) + m2 * (x.z - lo.z));
                }
            }
            if moves[1] {
                let (m1, m2) = (m[1][1], m[1][2]);
                for x in v.iter_mut() {
                    x.y = lo.y + (m1 * (x.y - lo.y) + m2 * (x.z - lo.z));
                }
            }
            if moves[2] {
                let m2 = m[2][2];
                for x in v.iter_mut() {
                    x.z = lo.z + m2 * (x.z - lo.z);
                }
            }
        }
        self.domain = self.domain.mapped(&m);
        // a flip waits for the step's rebuild: until then the list's image codes (and the
        // loss tally, which reads them) refer to this cell's edges
        self.flip_due = self.domain.flipped().1 != [0; 3];
        for (s, g) in self.shear_strain.iter_mut().zip(self.shear_rate) {
            *s += g * dt;
        }
    }

    /// The flip `deform_cell` found due: the cell's tilts back within half their edges, the
    /// particles' image counts with them (the list is rebuilt next).
    fn flip_cell(&mut self) {
        let (domain, flips) = self.domain.flipped();
        self.domain = domain;
        for n in &mut self.particles.image {
            flip_images(n, flips);
        }
    }

    fn kick(&mut self, h: f64) {
        let parallel = self.parallel();
        let p = &mut self.particles;
        let n = p.len();
        let (vel, omega) = (SyncPtr(p.vel.as_mut_ptr()), SyncPtr(p.omega.as_mut_ptr()));
        let (f, t, inv_m, inv_i) = (&p.force, &p.torque, &p.inv_mass, &p.inv_inertia);
        par::for_each_index(n, parallel, 4096, |i| unsafe {
            // SAFETY: one index per call
            *vel.get().add(i) += f[i] * (h * inv_m[i]);
            *omega.get().add(i) += t[i] * (h * inv_i[i]);
        });
        self.gravity_half_kick_work(h);
    }

    /// Work of gravity over a half step (after its kick), for the energy ledger.
    fn gravity_half_kick_work(&mut self, h: f64) {
        if self.gravity != Vec3::ZERO {
            let (g, p) = (self.gravity, &self.particles);
            let n = p.len();
            let w = par::sum(n, self.parallel(), 0.0, |i| p.mass[i] * g.dot(p.vel[i]));
            self.gravity_work += h * w;
        }
    }

    /// Radius growth over one step, masses following; a sphere whose mass or moment of inertia
    /// would leave the normal numbers (a shrinking run's 1e-91 m radii gave 1e-269 kg masses,
    /// whose restart was refused) stops the run, with the radii as they were.
    fn grow(&mut self, dt: f64) -> Result<()> {
        let factor = (self.growth_rate * dt).exp();
        let p = &self.particles;
        for i in 0..p.len() {
            let a = p.radius[i] * factor;
            let (m, inertia) =
                Particles::sphere_mass(a, self.species[p.species[i] as usize].density);
            if !(a.is_finite() && a > 0.0 && m.is_normal() && inertia.is_normal()) {
                return Err(Error::Unstable {
                    step: self.step + 1,
                    particle: Some(p.id[i]),
                    what: format!(
                        "radius growth (growth_rate {:e} 1/s) took its radius to {a:e} m, \
                         where its mass {m:e} kg is not a normal number: stop the growth earlier",
                        self.growth_rate
                    ),
                });
            }
        }
        let p = &mut self.particles;
        for i in 0..p.len() {
            let a = p.radius[i] * factor;
            let (m, inertia) =
                Particles::sphere_mass(a, self.species[p.species[i] as usize].density);
            p.radius[i] = a;
            p.mass[i] = m;
            p.inertia[i] = inertia;
        }
        p.refresh_inverse();
        Ok(())
    }

    /// Wall areas for the wall stress and servo control: a given area, or the area of the wall's
    /// plane within the sample (`wall_polygon`): for an axis-aligned wall the box spanned by the
    /// other walls (or the periodic lengths), for a tilted one its cut through that box. A
    /// cylinder's is its lateral surface between the planes across its axis (or the box), and
    /// a plane across an inside cylinder's axis gets the cylinder's cross-section pi R^2 (the
    /// innermost one's).
    pub fn wall_area(&self, w: usize) -> f64 {
        let wall = &self.walls[w];
        if let Some(a) = wall.area {
            return a;
        }
        if let (Some(axis), Some(r)) = (wall.cylinder_axis(), wall.radius()) {
            // its lateral surface between the walls across its axis (or the box)
            return 2.0 * std::f64::consts::PI * r * self.extent(axis);
        }
        if let Some(axis) = wall.axis() {
            // a plane across an inside cylinder (a die's punch or floor): its cross-section,
            // less the posts along the same axis (taken to stand inside it)
            if let Some(die) = self.die_across(axis) {
                let r = die.radius().unwrap_or(0.0);
                let posts: f64 = self
                    .walls
                    .iter()
                    .filter(|c| {
                        c.cylinder_axis() == Some(axis)
                            && matches!(c.shape, WallShape::Cylinder { inside: false, .. })
                    })
                    .filter_map(|c| c.radius())
                    .map(|q| q * q)
                    .sum();
                return std::f64::consts::PI * (r * r - posts);
            }
            // the product, not the polygon's shoelace sum: the same bits as before the polygon
            let mut area = 1.0;
            for k in (0..3).filter(|&k| k != axis) {
                area *= self.extent(k);
            }
            return area;
        }
        polytope::area(&self.wall_polygon(w), wall.normal)
    }

    /// The innermost inside cylinder along `axis`, if any: what a plane across that axis (a
    /// punch, a floor) bears on.
    fn die_across(&self, axis: usize) -> Option<&Wall> {
        self.walls
            .iter()
            .filter(|c| {
                c.cylinder_axis() == Some(axis)
                    && matches!(c.shape, WallShape::Cylinder { inside: true, .. })
            })
            .min_by(|a, b| {
                a.radius()
                    .unwrap_or(0.0)
                    .total_cmp(&b.radius().unwrap_or(0.0))
            })
    }

    /// The sample's bounds along an axis: the two walls normal to it, else the box.
    pub fn sample_bounds(&self, axis: usize) -> (f64, f64) {
        let mut lo = f64::NEG_INFINITY;
        let mut hi = f64::INFINITY;
        for w in &self.walls {
            if w.axis() == Some(axis) {
                let x = w.point().get(axis);
                if w.normal.get(axis) > 0.0 {
                    lo = lo.max(x);
                } else {
                    hi = hi.min(x);
                }
            }
        }
        if lo.is_finite() && hi.is_finite() {
            (lo, hi)
        } else {
            (self.domain.lo.get(axis), self.domain.hi.get(axis))
        }
    }

    /// Extent of the sample along an axis: between the two walls normal to it, else the box.
    pub fn extent(&self, axis: usize) -> f64 {
        let (lo, hi) = self.sample_bounds(axis);
        hi - lo
    }

    /// Wall w's plane within the sample (the box of `sample_bounds`, other walls not normal to
    /// an axis aside; an axis-aligned wall is not cut along its own axis): its corners
    /// counter-clockwise about the normal, each once, none where the plane misses the box or
    /// touches it without area. For drawing, and the area of a tilted wall. A plane across a
    /// die: the die's cross-section as a 48-gon (its area `wall_area`'s pi R^2, a post's
    /// taken out, not this polygon's); in a sheared cell: the cell's face, a parallelogram. A
    /// cylinder has none.
    pub fn wall_polygon(&self, w: usize) -> Vec<Vec3> {
        let wall = &self.walls[w];
        if !wall.is_plane() {
            return Vec::new();
        }
        if let Some(die) = wall.axis().and_then(|k| self.die_across(k)) {
            // a plane across a die: the die's cross-section, as 48 corners
            let k = die.cylinder_axis().unwrap_or(0);
            let (i, j) = ((k + 1) % 3, (k + 2) % 3);
            let r = die.radius().unwrap_or(0.0);
            let mut centre = die.origin;
            centre.set(k, wall.point().get(k));
            let mut corners: Vec<Vec3> = (0..48)
                .map(|q| {
                    let t = 2.0 * std::f64::consts::PI * q as f64 / 48.0;
                    let mut p = centre;
                    p.set(i, centre.get(i) + r * t.cos());
                    p.set(j, centre.get(j) + r * t.sin());
                    p
                })
                .collect();
            // (e_i x e_j = e_k: counter-clockwise about +e_k)
            if wall.normal.get(k) < 0.0 {
                corners.reverse();
            }
            return corners;
        }
        if let (true, Some(k)) = (self.domain.tilted(), wall.axis()) {
            // a sheared cell's walls lie across its bounded axis (a tilt needs both of its
            // axes periodic): the face spanned by the other two edges, a parallelogram
            let (i, j) = ((k + 1) % 3, (k + 2) % 3);
            let (i, j) = (i.min(j), i.max(j));
            let mut p0 = self.domain.lo;
            p0.set(k, wall.point().get(k));
            let (e1, e2) = (self.domain.edge(i), self.domain.edge(j));
            let mut corners = vec![p0, p0 + e1, p0 + e1 + e2, p0 + e2];
            if e1.cross(e2).dot(wall.normal) < 0.0 {
                corners.reverse();
            }
            return corners;
        }
        let n = wall.normal;
        let bounds: [(f64, f64); 3] = std::array::from_fn(|k| self.sample_bounds(k));
        let (lo, hi) = (
            Vec3::from_array(std::array::from_fn(|k| bounds[k].0)),
            Vec3::from_array(std::array::from_fn(|k| bounds[k].1)),
        );
        // a square on the plane larger than the box, then cut by the box's six faces (an
        // axis-aligned wall is cut along the other two axes only: its own is its plane)
        let centre = (lo + hi) * 0.5;
        let centre = centre - n * (centre - wall.point()).dot(n);
        let mut poly = polytope::square_about(n, centre, 2.0 * (hi - lo).norm());
        for axis in (0..3).filter(|&k| wall.axis() != Some(k)) {
            let mut e = Vec3::ZERO;
            e.set(axis, 1.0);
            poly = polytope::clip(&poly, e, lo.get(axis));
            poly = polytope::clip(&poly, -e, -hi.get(axis));
        }
        // a plane through a corner or along an edge of the box leaves repeated corners, or
        // a cut of no area: keep each corner once, and none for no area
        // (a corner interpolated far from the origin is rounded to some ulps of its coordinates)
        let far = lo
            .to_array()
            .iter()
            .chain(&hi.to_array())
            .fold(0.0f64, |m, x| m.max(x.abs()));
        let tol = 1e-12 * (hi - lo).norm() + 1.5e-14 * far;
        let mut corners: Vec<Vec3> = Vec::with_capacity(poly.len());
        for p in poly {
            if corners.last().is_none_or(|q| (p - *q).norm() > tol) {
                corners.push(p);
            }
        }
        while corners.len() > 1 && (corners[0] - corners[corners.len() - 1]).norm() <= tol {
            corners.pop();
        }
        if corners.len() < 3 || 2.0 * polytope::area(&corners, n) <= tol * tol {
            corners.clear();
        }
        corners
    }

    fn move_walls(&mut self) {
        let dt = self.dt;
        for w in 0..self.walls.len() {
            // the area only where a servo needs it (a tilted wall's is a polygon)
            let area = match self.walls[w].motion {
                WallMotion::Servo(_) => self.wall_area(w),
                _ => f64::NAN,
            };
            let t = self.time;
            let wall = &mut self.walls[w];
            let old = wall.offset;
            match wall.motion {
                WallMotion::Fixed => wall.speed = 0.0,
                WallMotion::Prescribed(d) => {
                    let (u, v) = d.at(t - wall.motion_t0);
                    wall.offset = wall.motion_u0 + u;
                    wall.speed = v;
                }
                WallMotion::Servo(s) => {
                    let sigma = wall.normal_stress(area);
                    let target = s.target_at(t - wall.motion_t0);
                    let v = (s.gain * (target - sigma)).clamp(-s.max_speed, s.max_speed);
                    wall.speed = v;
                    wall.offset += v * dt;
                }
            }
            // work done on the particles, by the trapezoidal rule over the move: half of it
            // with the force before the move now, half with the force after it once this
            // step's forces are known (`book_wall_moves`). A left-point sum alone is biased
            // where the motion follows the force: a servo retreats when pressed hardest, and
            // its booked work came out with the wrong sign (negative dissipation).
            let moved = wall.offset - old;
            wall.work += 0.5 * wall.pressing_force() * moved;
            wall.unbooked_move = moved;
            // a spinning cylinder's, likewise over its turn, with the particles' torque on it
            let turn = wall.spin() * dt;
            wall.work -= 0.5 * wall.torque * turn;
            wall.unbooked_turn = turn;
        }
    }

    /// The second half of each wall's work over this step's move, with the force after it.
    fn book_wall_moves(&mut self) {
        for wall in &mut self.walls {
            wall.work += 0.5 * wall.pressing_force() * wall.unbooked_move;
            wall.unbooked_move = 0.0;
            wall.work -= 0.5 * wall.torque * wall.unbooked_turn;
            wall.unbooked_turn = 0.0;
        }
    }

    /// Refuses a cylinder whose motion has closed it (an inside one narrowed to no radius).
    fn check_cylinders(&self) -> Result<()> {
        for (w, wall) in self.walls.iter().enumerate() {
            if let Some(r) = wall.radius() {
                if r.is_nan() || r <= 0.0 {
                    return Err(Error::State(format!(
                        "wall {w} (a cylinder) has moved to radius {r:e} m at t = {:e} s: its \
                         motion must keep the radius > 0",
                        self.time
                    )));
                }
            }
        }
        Ok(())
    }

    // ------------------------------------------------------------------ neighbour list

    fn rebuild(&mut self) -> Result<()> {
        self.rebuild_at(self.step)
    }

    /// Rebuilds the list; `step` is the step number reported if a particle left the box.
    fn rebuild_at(&mut self, step: u64) -> Result<()> {
        self.rebuild_sorted(step, true)
    }

    /// The list of an edited state for a compute, without sorting the particles by cell (which
    /// would move them in the arrays the user holds): one slab, each pair held by the lower
    /// index, summed by one thread. The list before it is kept (`compute_list`) for whatever
    /// comes next that is not a compute.
    fn list_for_compute(&mut self) -> Result<()> {
        let before = ListBefore {
            pairs: self.pairs.clone(),
            candidates: self.candidates.clone(),
            wall_lists: self.wall_lists.clone(),
            pos_ref: self.pos_ref.clone(),
            radius_ref: self.radius_ref.clone(),
            wall_ref: self.wall_ref.clone(),
            len_ref: self.len_ref,
            tilt_ref: self.tilt_ref,
            flip_due: self.flip_due,
            a_max_ref: self.a_max_ref,
            pos_prune: self.pos_prune.clone(),
            radius_prune: self.radius_prune.clone(),
            len_prune: self.len_prune,
            tilt_prune: self.tilt_prune,
            pruned_reach: self.pruned_reach,
            last_prune_step: self.last_prune_step,
            prune_fraction: self.prune_fraction,
            skin: self.skin,
            rebuilds: self.rebuilds,
            prunes: self.prunes,
            forces_valid: self.forces_valid,
            auto_skin: None,
            provisional: self.provisional.take(),
        };
        self.compute_list = Some(Box::new(before));
        let built = self.rebuild_sorted(self.step, false);
        if built.is_err() {
            self.restore_list();
            return built;
        }
        let skin = self.skin;
        if let Some(b) = &mut self.compute_list {
            if b.skin != skin {
                b.auto_skin = Some(skin);
            }
        }
        built
    }

    /// Puts back the list from before a compute's (`compute_list`), marked stale; the forces
    /// are stale where the compute evaluated them, and its evaluation's history goes with its
    /// list. A rebuild from it gives what it would have given had no compute been made.
    fn restore_list(&mut self) {
        let Some(b) = self.compute_list.take() else {
            return;
        };
        let skin = self.restored_skin(&b);
        let b = *b;
        self.pairs = b.pairs;
        self.candidates = b.candidates;
        self.wall_lists = b.wall_lists;
        self.pos_ref = b.pos_ref;
        self.radius_ref = b.radius_ref;
        self.wall_ref = b.wall_ref;
        self.len_ref = b.len_ref;
        self.tilt_ref = b.tilt_ref;
        self.flip_due = b.flip_due;
        self.a_max_ref = b.a_max_ref;
        self.pos_prune = b.pos_prune;
        self.radius_prune = b.radius_prune;
        self.len_prune = b.len_prune;
        self.tilt_prune = b.tilt_prune;
        self.pruned_reach = b.pruned_reach;
        self.last_prune_step = b.last_prune_step;
        self.prune_fraction = b.prune_fraction;
        self.skin = skin;
        self.rebuilds = b.rebuilds;
        self.prunes = b.prunes;
        // (the compute's own provisional evaluation goes with its list; one of the list before
        // comes back pending, and forces edited stale since stay stale)
        self.provisional = b.provisional;
        self.forces_valid = b.forces_valid && self.forces_valid;
        self.list_valid = false;
        self.refresh_kc_source();
    }

    /// Whether the list is a compute's, in the storage order (`compute_list`).
    pub fn list_is_a_computes(&self) -> bool {
        self.compute_list.is_some()
    }

    /// `rebuild_at`; `sort`: reorder the particles by cell and make the force loop's slabs
    /// (a run's list), else list them where they are stored (a compute's).
    fn rebuild_sorted(&mut self, step: u64, sort: bool) -> Result<()> {
        let n = self.particles.len();
        // particles must stay inside the box along bounded axes; periodic ones wrap
        for i in 0..n {
            let x = self.particles.pos[i];
            for k in 0..3 {
                // written so that NaN counts as outside
                let inside = x.get(k) >= self.domain.lo.get(k) && x.get(k) <= self.domain.hi.get(k);
                if !self.domain.periodic[k] && !inside {
                    return Err(Error::Unstable {
                        step,
                        particle: Some(self.particles.id[i]),
                        what: format!(
                            "left the domain along axis {k}: x = {:?}, box [{:?}, {:?}]",
                            x.to_array(),
                            self.domain.lo.to_array(),
                            self.domain.hi.to_array()
                        ),
                    });
                }
            }
            let (x, crossed) = self.domain.wrap_counting(x);
            self.particles.pos[i] = x;
            add_images(&mut self.particles.image[i], crossed);
        }
        let a_max = self.particles.radius.iter().cloned().fold(0.0, f64::max);
        if self.skin <= 0.0 {
            // default skin: 10 % of the largest diameter
            self.skin = 0.2 * a_max;
        }
        // a list left unpruned (prunes came too often) tries again at half the skin
        if self.prune_fraction >= 1.0 {
            self.prune_fraction = 0.5;
        }
        let cutoff = 2.0 * a_max + self.skin;
        for k in 0..3 {
            // (a tilted cell: its width across the faces, which is what the minimum image needs)
            if self.domain.periodic[k] && self.domain.width(k) < 2.0 * cutoff {
                let what = match self.domain.tilted() {
                    true => format!("width across its faces, tilt {:?},", self.domain.tilt),
                    false => "length".to_string(),
                };
                if self.growth_rate != 0.0 && step > self.step {
                    // inside a step (rebuilt at step + 1): the radii grew past what the box
                    // holds, which is the run's doing, not the box's as the user gave it
                    let big = (0..n)
                        .max_by(|&a, &b| {
                            self.particles.radius[a].total_cmp(&self.particles.radius[b])
                        })
                        .map(|i| self.particles.id[i]);
                    return Err(Error::Unstable {
                        step,
                        particle: big,
                        what: format!(
                            "the growing radii reached a_max = {a_max:e} m, so the periodic box \
                             along axis {k} ({what} {:e} m) is shorter than 2 (2 a_max + skin) = \
                             {:e} m, below which the minimum image misses contacts: stop the \
                             growth earlier (growth rate {:e} 1/s) or use a larger box",
                            self.domain.width(k),
                            2.0 * cutoff,
                            self.growth_rate
                        ),
                    });
                }
                return Err(Error::Parameter {
                    name: format!("box {what} along periodic axis {k}"),
                    value: format!("{}", self.domain.width(k)),
                    allowed: format!(">= 2 (2 a_max + skin) = {} m", 2.0 * cutoff),
                });
            }
        }
        self.grid.build(&self.domain, &self.particles.pos, cutoff);
        // reorder by cell for memory locality; `perm` maps new -> old index
        let perm: Vec<u32> = if sort {
            let perm = self.grid.order.clone();
            self.particles.permute(&perm);
            self.grid.build(&self.domain, &self.particles.pos, cutoff);
            perm
        } else {
            (0..n as u32).collect()
        };
        {
            let p = &self.particles;
            let inp = RebuildInput {
                grid: &self.grid,
                domain: &self.domain,
                pos: &p.pos,
                radius: &p.radius,
                species: &p.species,
                n_species: self.species.len(),
                skin: self.skin,
                reach: self.listed_reach(),
                // the list's rows follow the storage order before `perm`, those of particles
                // added since excepted: every listed pair keeps its history
                perm: &perm,
                parallel: self.parallel(),
            };
            // the slabs first: the rebuild orients the pairs by them
            if sort {
                self.pairs.set_slabs(&self.grid, self.domain.periodic[2]);
            } else {
                self.pairs.set_one_slab(&self.grid, n);
            }
            self.pairs.rebuild(&inp, &mut self.candidates);
            for (w, list) in self.walls.iter().zip(self.wall_lists.iter_mut()) {
                list.rebuild(&p.pos, &p.radius, |x| w.gap(x), self.skin, Some(&perm));
            }
        }
        self.pos_ref.clear();
        self.pos_ref.extend_from_slice(&self.particles.pos);
        self.radius_ref.clear();
        self.radius_ref.extend_from_slice(&self.particles.radius);
        self.wall_ref = self.walls.iter().map(|w| w.offset).collect();
        self.len_ref = self.domain.lengths();
        self.tilt_ref = self.domain.tilt;
        self.flip_due = false;
        self.a_max_ref = a_max;
        self.rebuilds += 1;
        self.list_valid = true;
        // the rebuild pruned the list
        self.pruned_at(self.prune_reach());
        Ok(())
    }

    /// The gap below which a listed pair stays in the force loop's list (`prune_skin`).
    pub fn prune_reach(&self) -> f64 {
        if self.prune_skin > 0.0 {
            self.prune_skin.min(self.skin)
        } else {
            self.prune_fraction * self.skin
        }
    }

    /// The automatic reach follows how often the list is pruned: a prune costs about a step,
    /// so a list pruned every few steps is kept wider (half the skin, then not pruned until
    /// the next rebuild), and one that lasts long is kept narrower (down to an eighth).
    fn adapt_prune_fraction(&mut self) {
        let interval = self.step.saturating_sub(self.last_prune_step);
        let f = self.prune_fraction;
        self.prune_fraction = if interval < 16 {
            if f >= 0.5 {
                1.0
            } else {
                2.0 * f
            }
        } else if interval > 256 {
            (0.5 * f).max(0.125)
        } else {
            f
        };
    }

    /// Keeps in the force loop's list the Verlet list's pairs whose gap is below the prune
    /// reach now (`PairList::prune`); without pruning the list is the whole Verlet list.
    pub(crate) fn prune(&mut self) {
        let pruned = self.pairs.len() != self.candidates.len();
        let reach = self.prune_reach();
        if reach < self.skin || pruned {
            let shifts = shift_table(&self.domain);
            let inp = PruneInput {
                pos: &self.particles.pos,
                radius: &self.particles.radius,
                shifts: &shifts,
                // pruning switched off on a pruned list: back to every candidate
                reach: self.listed_reach(),
                parallel: self.parallel(),
            };
            self.pairs.prune(&self.candidates, &inp);
        }
        self.pruned_at(reach);
    }

    /// The gap a prune lists pairs within: the prune reach, or every candidate without pruning.
    fn listed_reach(&self) -> f64 {
        let reach = self.prune_reach();
        if reach < self.skin {
            reach
        } else {
            f64::INFINITY
        }
    }

    /// Whether the vector law may take kc from the material (`ContactParams::kc_per_contact`):
    /// every contact of the list holds its material's kc and every pair out of contact 0 (as a
    /// law with normal history leaves them). Checked where that can change other than by the
    /// time step: a rebuild or prune (new pairs, a restart's history), a material change, a
    /// heal; a time step keeps it (contacts form with the material's kc, break to 0).
    pub(crate) fn refresh_kc_source(&mut self) {
        let (pl, params) = (&self.pairs, &self.pair_params);
        let holds = |k: usize| match params.get(pl.entry[k].param as usize) {
            Some(p) if pl.hist.is_active(k) => pl.hist.kc[k] == p.kc,
            Some(p) => !p.normal_history || pl.hist.kc[k] == 0.0,
            None => false,
        };
        let per_contact =
            self.kc_per_contact_always || pl.hist.len() != pl.len() || !(0..pl.len()).all(holds);
        for p in &mut self.pair_params {
            p.kc_per_contact = per_contact;
        }
    }

    /// Whether the vector law reads each contact's kc (`refresh_kc_source`); otherwise it takes
    /// the material's.
    pub fn kc_per_contact(&self) -> bool {
        self.pair_params.first().is_some_and(|p| p.kc_per_contact)
    }

    /// Books a prune with this reach at the current state.
    fn pruned_at(&mut self, reach: f64) {
        self.refresh_kc_source();
        self.pruned_reach = reach;
        self.last_prune_step = self.step;
        self.pos_prune.clone_from(&self.particles.pos);
        self.radius_prune.clone_from(&self.particles.radius);
        self.len_prune = self.domain.lengths();
        self.tilt_prune = self.domain.tilt;
        self.prunes += 1;
    }

    // ------------------------------------------------------------------ forces

    /// The forces at the current positions; `cleared`: force and torque are zero already (the
    /// step's first pass clears them).
    fn compute_forces(&mut self, dt: f64, cleared: bool) {
        let parallel = self.parallel();
        let n = self.particles.len();
        let shifts = shift_table(&self.domain);
        // a time step evaluates the forces at the half-step velocities, `prepare` at the current
        // ones (computes that recompute pair forces need to know which)
        self.forces_at_half_step = dt > 0.0;
        if dt > 0.0 {
            self.force_dt = dt;
            if self.track_losses {
                // from the history before this evaluation changes it
                self.losses += self.pair_and_background_losses(dt);
            }
        }
        let p = &mut self.particles;
        let params = &self.pair_params;
        let pl = &mut self.pairs;
        let (pos, vel, omega, radius) = (&p.pos, &p.vel, &p.omega, &p.radius);
        let force = SyncPtr(p.force.as_mut_ptr());
        let torque = SyncPtr(p.torque.as_mut_ptr());
        if !cleared {
            par::for_each_index(n, parallel, 4096, |i| unsafe {
                // SAFETY: one index per call
                *force.get().add(i) = Vec3::ZERO;
                *torque.get().add(i) = Vec3::ZERO;
            });
        }
        let hist = HistoryPtr::new(&mut pl.hist);
        let (row_start, entry, pair_i) = (&pl.row_start, &pl.entry, &pl.pair_i);
        let isa = self.isa;
        let src = PairSource {
            pos,
            vel,
            omega,
            radius,
            shifts: &shifts,
        };
        // the pairs of a slab in batches of LANES consecutive entries (the law runs
        // lane-parallel); each pair adds its force to i and j at once (Newton's third law).
        // Slabs of one colour touch disjoint particles and run in parallel; the colours run in
        // a fixed order, so every particle sums its pairs in the same order for any thread count.
        let prefetch = n >= lanes::PREFETCH_FROM;
        // a deforming box: the law takes the flow's part of the relative velocity
        // (`ContactParams::flow`), and each slab sums f (x) s of its contacts across the faces
        // (for the box's work)
        let deforms = self.strain_rate != Vec3::ZERO || self.shear_rate != [0.0; 3];
        let shears = self.shear_rate != [0.0; 3];
        let n_slabs = pl.slab_start.len().saturating_sub(1);
        if deforms {
            self.slab_virial.clear();
            self.slab_virial.resize(n_slabs, [Vec3::ZERO; 2]);
        }
        let slab_virial = SyncPtr(self.slab_virial.as_mut_ptr());
        // `b` and `ix`: one per thread, reused from slab to slab (each batch overwrites what it
        // reads; zeroing the 11 KB for every slab cost 6 % of the instructions at 1728
        // particles)
        let slab = |s: usize, b: &mut Batch, ix: &mut lanes::PairIndex| {
            let (r0, r1) = (pl.slab_start[s] as usize, pl.slab_start[s + 1] as usize);
            let (k0, k1) = (row_start[r0] as usize, row_start[r1] as usize);
            if prefetch {
                lanes::prefetch_partners(
                    &src,
                    force.get(),
                    torque.get(),
                    &entry[k0..k1.min(k0 + LANES)],
                );
            }
            // i's share is summed over its row and added once, j's goes straight to j
            let mut row = lanes::RowSum::default();
            let mut virial = [Vec3::ZERO; 2];
            let mut kb = k0;
            while kb < k1 {
                let m = LANES.min(k1 - kb);
                let param = entry[kb].param;
                // the next batch's partners, while this one is summed
                let ahead = (kb + LANES).min(k1)..(kb + 2 * LANES).min(k1);
                if prefetch {
                    lanes::prefetch_partners(&src, force.get(), torque.get(), &entry[ahead]);
                }
                let uniform = lanes::index(isa, &entry[kb..kb + m], &pair_i[kb..kb + m], ix);
                let p = &params[param as usize];
                let parts = Parts::of(p);
                if uniform && m == LANES {
                    // SAFETY: the entries of rows r0..r1 belong to this slab alone; the list was
                    // built for these arrays: i, j < n, image < 27
                    unsafe {
                        lanes::run_in_store(
                            isa,
                            parts,
                            b,
                            p,
                            dt,
                            hist.at(kb),
                            hist.flags(kb),
                            &src,
                            ix,
                        )
                    };
                } else {
                    // a slab's last batch and mixed materials go through the batch's copy
                    let fields = if uniform { parts.history_fields() } else { 9 };
                    // SAFETY: as above
                    unsafe {
                        lanes::fill(isa, &src, ix, b);
                        hist.load(kb, m, fields, b);
                    }
                    if uniform {
                        lanes::run(isa, parts, b, p, dt);
                    } else {
                        for l in 0..m {
                            let q = &params[entry[kb + l].param as usize];
                            lanes::run_lane(b, l, q, dt);
                        }
                    }
                    unsafe { hist.store(kb, m, fields, b) };
                }
                // pairs out of contact add nothing
                let touching = b.touching & (u32::MAX >> (32 - m));
                if deforms && !(ix.same_image && entry[kb].image == CENTRAL_IMAGE) {
                    // the pairs across the box's faces (the rest of the sum comes from the
                    // particles, below)
                    let [v, w] =
                        lanes::image_virial(b, touching, &entry[kb..kb + m], &shifts, shears);
                    virial[0] += v;
                    virial[1] += w;
                }
                // SAFETY: i lies in this slab, j in this slab or its neighbours, which no other
                // slab running now touches
                unsafe {
                    lanes::scatter(isa, b, ix, touching, force.get(), torque.get(), &mut row)
                };
                kb += m;
            }
            // SAFETY: as above
            unsafe { row.flush(force.get(), torque.get()) };
            if deforms {
                // SAFETY: one slab, one element; s < n_slabs
                unsafe { *slab_virial.get().add(s) = virial };
            }
        };
        let pairs = &pl.slab_pairs;
        let ns = pairs.len();
        let team = par::team_threads().filter(|&t| parallel && ns >= 4 && ns >= 2 * t);
        if let Some(threads) = team {
            // Each thread takes a run of neighbouring slabs with about its share of all pairs
            // (a run may wrap around the axis) and sums them along z (`par::run_wavefront`).
            // Adjacent slabs share particles (slab s touches its own and slab s + 1's), so
            // before a slab of colour 1 a thread waits until its two neighbours (colour 0, which
            // never wait) are done: in practice only at the edges of its run. Every particle
            // thus gets its pairs in colour order, as with one thread, without a barrier
            // between colours (barriers had idle threads whenever one colour's split was
            // uneven).
            self.slab_epoch += 1;
            let epoch = self.slab_epoch;
            if self.slab_done.len() != ns {
                self.slab_done = (0..ns).map(|_| AtomicU64::new(0)).collect();
            }
            // every slab has an owner, one without pairs too (the others may wait for it)
            par::balanced_runs(pairs, threads, &mut self.slab_owner);
            let (done, owner) = (&self.slab_done, &self.slab_owner);
            let failed = AtomicBool::new(false);
            par::for_each_thread(&|t| {
                // a panic here must not leave the other threads waiting
                struct Flag<'a>(&'a AtomicBool);
                impl Drop for Flag<'_> {
                    fn drop(&mut self) {
                        if std::thread::panicking() {
                            self.0.store(true, Ordering::Release);
                        }
                    }
                }
                let _flag = Flag(&failed);
                let (mut b, mut ix) = (Batch::default(), lanes::PairIndex::default());
                par::run_wavefront(owner, t as u32, |s| {
                    if s % 2 == 1 {
                        for q in [(s + ns - 1) % ns, (s + 1) % ns] {
                            par::spin_until(|| {
                                done[q].load(Ordering::Acquire) == epoch
                                    || failed.load(Ordering::Acquire)
                            });
                        }
                    }
                    if failed.load(Ordering::Acquire) {
                        return;
                    }
                    slab(s, &mut b, &mut ix);
                    done[s].store(epoch, Ordering::Release);
                });
            });
        } else if !parallel {
            // one thread: the colour passes' order for every particle, in one sweep along z
            let (mut b, mut ix) = (Batch::default(), lanes::PairIndex::default());
            for s in pl.wavefront() {
                slab(s, &mut b, &mut ix);
            }
        } else {
            // the colours one after another, each colour's slabs in parallel: each thread takes
            // a run of neighbouring slabs with about its share of the colour's pairs (results
            // do not depend on the split: a colour's slabs touch disjoint particles)
            for c in 0..2 {
                let parts = if parallel {
                    self.threads.min(pl.colour(c).len())
                } else {
                    1
                } as u64;
                let total = 2 * pl.colour(c).map(|s| pairs[s] as u64).sum::<u64>();
                par::for_each_index(parts as usize, parts > 1, 1, |t| {
                    let (mut b, mut ix) = (Batch::default(), lanes::PairIndex::default());
                    let mut before = 0u64;
                    for s in pl.colour(c) {
                        let own = pairs[s] as u64;
                        // the part in which the slab's middle pair falls
                        if (2 * before + own) * parts / total.max(1) == t as u64 {
                            slab(s, &mut b, &mut ix);
                        }
                        before += own;
                    }
                });
            }
        }
        if deforms {
            // sum over pairs of f (x) (x_i - x_j + s) = sum over particles of F_i (x) x_i (the
            // pairs' forces alone are in `force` now) + the pairs' f (x) s, summed by slabs in
            // slab order and by fixed chunks: the same bits for any thread count
            let (pos, force) = (&p.pos, &p.force);
            let own = par::sum(n, parallel, Vec3::ZERO, |i| {
                let (x, f) = (pos[i], force[i]);
                Vec3::new(f.x * x.x, f.y * x.y, f.z * x.z)
            });
            self.box_virial = self.slab_virial.iter().fold(own, |a, v| a + v[0]);
            if shears {
                // (xy, xz, yz): f_x x_y, f_x x_z, f_y x_z
                let own = par::sum(n, parallel, Vec3::ZERO, |i| {
                    let (x, f) = (pos[i], force[i]);
                    Vec3::new(f.x * x.y, f.x * x.z, f.y * x.z)
                });
                self.box_virial_shear = self.slab_virial.iter().fold(own, |a, v| a + v[1]);
            }
        }
        // background damping, gravity and external forces (a pass only when there is any)
        let (species, mass, mats, g) = (&p.species, &p.mass, &self.species, self.gravity);
        let damped = mats.iter().any(|m| m.gamma_b > 0.0 || m.gamma_br > 0.0);
        let (ext_f, ext_t) = (&p.ext_force, &p.ext_torque);
        let external = !ext_f.is_empty();
        if !damped && g == Vec3::ZERO && !external {
            return self.wall_forces(dt);
        }
        par::for_each_index(n, parallel, 4096, |j| {
            let m = &mats[species[j] as usize];
            // SAFETY: one particle per call
            let (fp, tp) = unsafe { (&mut *force.get().add(j), &mut *torque.get().add(j)) };
            if m.gamma_b > 0.0 {
                *fp -= vel[j] * m.gamma_b;
            }
            if m.gamma_br > 0.0 {
                *tp -= omega[j] * (m.gamma_br * radius[j] * radius[j]);
            }
            *fp += g * mass[j];
            if external {
                *fp += ext_f[j];
                *tp += ext_t[j];
            }
        });
        self.wall_forces(dt);
    }

    /// How much this step's radius growth (`grow`, at its start) added to each radius, per
    /// unit of the grown radius: a - a_before = a (1 - exp(-g_r dt)).
    fn grown_per_radius(&self, dt: f64) -> f64 {
        1.0 - (-self.growth_rate * dt).exp()
    }

    /// What the contacts that end in this step lose (`ended_contact_losses`), pairs and walls,
    /// booked after the drift and before a rebuild or prune can drop them from the lists
    /// (so the sums do not depend on the prune reach).
    fn ended_losses(&self, dt: f64) -> Losses {
        let p = &self.particles;
        let (pl, n) = (&self.pairs, p.len());
        let grown_per_radius = self.grown_per_radius(dt);
        let mut out = Losses::default();
        if pl.row_start.len() == n + 1 {
            let shifts = shift_table(&self.domain);
            out += par::sum(n, self.parallel(), Losses::default(), |i| {
                let mut l = Losses::default();
                for k in pl.row(i).filter(|&k| pl.hist.is_active(k)) {
                    let en = pl.entry[k];
                    let j = en.j as usize;
                    let r = p.pos[i] - p.pos[j] + shifts[en.image as usize];
                    let (a_i, a_j) = (p.radius[i], p.radius[j]);
                    if sphere_sphere(r, a_i, a_j).is_some() {
                        continue;
                    }
                    let d = r.norm();
                    let v_n = self.plus_flow(p.vel[i] - p.vel[j], r).dot(r) / d;
                    l += ended_contact_losses(
                        &self.pair_params[en.param as usize],
                        &pl.hist.get(k),
                        a_i + a_j - d,
                        v_n,
                        2.0 * a_i * a_j / (a_i + a_j),
                        dt,
                        (a_i + a_j) * grown_per_radius,
                    );
                }
                l
            });
        }
        for (w, wall) in self.walls.iter().enumerate() {
            let list = &self.wall_lists[w];
            for c in 0..list.particle.len() {
                let (i, h) = (list.particle[c] as usize, &list.hist[c]);
                if !h.is_active() || i >= n {
                    continue;
                }
                let a = p.radius[i];
                let delta = a - wall.gap(p.pos[i]);
                if delta > 0.0 {
                    continue;
                }
                // (the normal's motion only: a spin moves a cylinder's surface along itself)
                let normal = match wall.shape {
                    WallShape::Plane => wall.normal,
                    WallShape::Cylinder { inside, .. } => {
                        let d = wall.radial(p.pos[i]);
                        if d.norm() == 0.0 {
                            continue; // (on the axis: no normal, no contact that ends)
                        }
                        d * (if inside { -1.0 } else { 1.0 } / d.norm())
                    }
                };
                let v_n = (p.vel[i] - normal * wall.speed).dot(normal);
                let prm = &self.wall_params[wall.material_row][p.species[i] as usize];
                out += ended_contact_losses(prm, h, delta, v_n, 2.0 * a, dt, a * grown_per_radius);
            }
        }
        out
    }

    /// What the pair contacts in touch and the background damping dissipate in the time step
    /// `dt` about to be evaluated (the state at its half-step velocities, the history before it):
    /// the same for any thread count (rows summed in chunks, added in order).
    fn pair_and_background_losses(&self, dt: f64) -> Losses {
        let p = &self.particles;
        let pl = &self.pairs;
        let shifts = shift_table(&self.domain);
        let parallel = self.parallel();
        let grown_per_radius = self.grown_per_radius(dt);
        let pairs = par::sum(p.len(), parallel, Losses::default(), |i| {
            let mut l = Losses::default();
            for k in pl.row(i) {
                let en = pl.entry[k];
                let j = en.j as usize;
                let r = p.pos[i] - p.pos[j] + shifts[en.image as usize];
                let prm = &self.pair_params[en.param as usize];
                let before = pl.hist.get(k);
                let grown = (p.radius[i] + p.radius[j]) * grown_per_radius;
                // (contacts that end in this step were booked before the list changed)
                if let Some(g) = sphere_sphere(r, p.radius[i], p.radius[j]) {
                    let m = RelativeMotion {
                        v_i: self.plus_flow(p.vel[i], r),
                        v_j: p.vel[j],
                        w_i: p.omega[i],
                        w_j: p.omega[j],
                    };
                    l += contact_losses(&g, &m, prm, &before, dt, grown);
                }
            }
            l
        });
        let mats = &self.species;
        if !mats.iter().any(|m| m.gamma_b > 0.0 || m.gamma_br > 0.0) {
            return pairs;
        }
        let background = par::sum(p.len(), parallel, 0.0, |j| {
            let m = &mats[p.species[j] as usize];
            let a = p.radius[j];
            (m.gamma_b * p.vel[j].norm2() + m.gamma_br * a * a * p.omega[j].norm2()) * dt
        });
        Losses {
            background,
            ..Default::default()
        } + pairs
    }

    /// Wall contacts: few, summed serially in a fixed order after the pairs.
    fn wall_forces(&mut self, dt: f64) {
        let grown_per_radius = self.grown_per_radius(dt);
        let p = &mut self.particles;
        let tally = self.track_losses && dt > 0.0;
        for (w, wall) in self.walls.iter_mut().enumerate() {
            let list = &mut self.wall_lists[w];
            let prm = &self.wall_params[wall.material_row];
            let w_wall = wall.angular_velocity();
            let cylinder = !wall.is_plane();
            let (mut f_wall, mut pressing, mut torque) = (Vec3::ZERO, 0.0, 0.0);
            for c in 0..list.particle.len() {
                let i = list.particle[c] as usize;
                let h = &mut list.hist[c];
                match wall.contact(p.pos[i], p.radius[i]) {
                    None => {
                        // (its loss was booked before the lists could change: `ended_losses`)
                        if h.is_active() {
                            *h = ContactHistory::default();
                        }
                        list.force[c] = Vec3::ZERO;
                    }
                    Some(gm) => {
                        let m = RelativeMotion {
                            v_i: p.vel[i],
                            v_j: wall.velocity_at(&gm, p.pos[i]),
                            w_i: p.omega[i],
                            w_j: w_wall,
                        };
                        let prm = &prm[p.species[i] as usize];
                        if tally {
                            let grown = p.radius[i] * grown_per_radius;
                            self.losses += contact_losses(&gm, &m, prm, h, dt, grown);
                        }
                        let cf = luding(&gm, &m, prm, h, dt);
                        p.force[i] += cf.force;
                        p.torque[i] += cf.torque_i;
                        f_wall -= cf.force;
                        if cylinder {
                            pressing += cf.force.dot(gm.n);
                            // about the axis: the force at the centre plus the contact's torque
                            let m_axis = wall.radial(p.pos[i]).cross(cf.force) + cf.torque_i;
                            torque -= m_axis.dot(wall.normal);
                        }
                        list.force[c] = cf.force;
                        // to the wall's surface, a - delta, where the volume that the walls
                        // bound ends: so sum l (x) f / V is the walls' traction in a static state
                        list.branch[c] = -gm.n * (gm.l_i - 0.5 * gm.delta);
                    }
                }
            }
            wall.force = f_wall;
            wall.pressing = pressing;
            wall.torque = torque;
        }
    }
}

/// How many box lengths from the box a position may lie along a periodic axis (its wraps are
/// counted in an i32).
pub const MAX_IMAGES: f64 = 1.0e9;

/// The largest strain of a deforming box in one step (`Simulation::set_strain_rate`).
pub const MAX_STRAIN_PER_STEP: f64 = 1e-3;

/// The masses of a pair's modes of motion, for the time-step limits of its springs: the
/// normal one m_red; the tangential one through 1/m_t = 1/m_i + 1/m_j + l_i^2/I_i + l_j^2/I_j
/// (the contact point moves with the spins too; l <= a bounds it); rolling and torsion through
/// d*^2 (1/I_i + 1/I_j), with d* = 2 a_i a_j/(a_i + a_j) (2 a_i against a rigid partner).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PairInertia {
    pub m_red: f64,
    pub inv_m_t: f64,
    pub inv_m_rot: f64,
}

impl PairInertia {
    /// Two free particles, each (mass, radius, moment of inertia).
    pub fn of_pair((m_i, a_i, i_i): (f64, f64, f64), (m_j, a_j, i_j): (f64, f64, f64)) -> Self {
        let d_star = 2.0 * a_i * a_j / (a_i + a_j);
        PairInertia {
            m_red: m_i * m_j / (m_i + m_j),
            inv_m_t: 1.0 / m_i + 1.0 / m_j + a_i * a_i / i_i + a_j * a_j / i_j,
            inv_m_rot: d_star * d_star * (1.0 / i_i + 1.0 / i_j),
        }
    }

    /// A free particle against an infinite mass and inertia: a wall (`partner_radius` None,
    /// d* = 2 a_i) or a frozen particle of that radius.
    pub fn with_rigid((m_i, a_i, i_i): (f64, f64, f64), partner_radius: Option<f64>) -> Self {
        let d_star = partner_radius.map_or(2.0 * a_i, |a_f| 2.0 * a_i * a_f / (a_i + a_f));
        PairInertia {
            m_red: m_i,
            inv_m_t: 1.0 / m_i + a_i * a_i / i_i,
            inv_m_rot: d_star * d_star / i_i,
        }
    }
}

/// Contact duration t_c = pi / sqrt(k2/m_red - (gamma_n/(2 m_red))^2) of one pair, s; an
/// overdamped pair is bounded by its undamped oscillation.
pub fn contact_duration_of(k2: f64, gamma_n: f64, m_red: f64) -> f64 {
    let w2 = k2 / m_red - (gamma_n / (2.0 * m_red)).powi(2);
    std::f64::consts::PI
        / if w2 > 0.0 {
            w2.sqrt()
        } else {
            (k2 / m_red).sqrt()
        }
}

/// Vectors given one per id: each list as long as `ids`, every value finite.
fn check_per_id(ids: &[u64], lists: &[(&str, &[Vec3])]) -> Result<()> {
    for &(name, v) in lists {
        if v.len() != ids.len() {
            return Err(Error::Parameter {
                name: name.into(),
                value: format!("{} values", v.len()),
                allowed: format!("one per id: {}", ids.len()),
            });
        }
        if let Some(k) = v.iter().position(|x| !x.is_finite()) {
            return Err(Error::Parameter {
                name: format!("{name}[{k}]"),
                value: format!("{:?}", v[k].to_array()),
                allowed: "finite numbers".into(),
            });
        }
    }
    Ok(())
}
