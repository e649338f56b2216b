//! Particle state in structure-of-arrays form: one array per quantity, indexed by the current
//! (cell-ordered) particle index. `id` is the particle's stable name across reordering.
use crate::vec3::Vec3;

#[derive(Clone, Debug, Default, PartialEq)]
pub struct Particles {
    pub id: Vec<u64>,
    pub species: Vec<u32>,
    pub pos: Vec<Vec3>,
    pub vel: Vec<Vec3>,
    pub omega: Vec<Vec3>,
    pub force: Vec<Vec3>,
    pub torque: Vec<Vec3>,
    pub radius: Vec<f64>,
    /// Mass and moment of inertia (solid sphere, 2/5 m a^2), kept consistent with the radius.
    pub mass: Vec<f64>,
    pub inertia: Vec<f64>,
    /// 1/mass and 1/inertia, for the integrator (kept by `refresh_inverse`).
    pub inv_mass: Vec<f64>,
    pub inv_inertia: Vec<f64>,
    /// Periodic image flags: how many box lengths each particle has been wrapped by along
    /// each axis (`pos + image L` is its unwrapped position; gravity's energy and displacements
    /// across periodic boundaries use it).
    pub image: Vec<[i32; 3]>,
    /// Frozen particles are not integrated: their 1/mass and 1/inertia are 0, so no force,
    /// torque or gravity changes their velocity and spin (zero, or what they were frozen with),
    /// while they push on the others like a rough wall, still or moving.
    pub frozen: Vec<bool>,
    /// A constant external force and torque on each particle, N and N m
    /// (`Simulation::set_external_force`): empty while none is set, so that a run without
    /// them carries no array and no pass over one.
    pub ext_force: Vec<Vec3>,
    pub ext_torque: Vec<Vec3>,
}

impl Particles {
    pub fn len(&self) -> usize {
        self.pos.len()
    }
    pub fn is_empty(&self) -> bool {
        self.pos.is_empty()
    }

    /// Mass and inertia of a sphere of radius `a` and density `rho`.
    pub fn sphere_mass(a: f64, rho: f64) -> (f64, f64) {
        let m = rho * 4.0 / 3.0 * std::f64::consts::PI * a * a * a;
        (m, 0.4 * m * a * a)
    }

    /// Recomputes 1/mass and 1/inertia after masses changed.
    pub fn refresh_inverse(&mut self) {
        let (frozen, n) = (&self.frozen, self.mass.len());
        let free = |i: usize| !frozen.get(i).copied().unwrap_or(false);
        self.inv_mass.clear();
        self.inv_mass
            .extend((0..n).map(|i| if free(i) { 1.0 / self.mass[i] } else { 0.0 }));
        self.inv_inertia.clear();
        self.inv_inertia
            .extend((0..n).map(|i| if free(i) { 1.0 / self.inertia[i] } else { 0.0 }));
    }

    /// The first frozen particle whose velocity (or spin) `now` would change to `new`, if
    /// any: a frozen particle keeps the motion it was frozen with.
    pub fn frozen_changed(&self, new: &[Vec3], now: &[Vec3]) -> Option<usize> {
        let n = self.len().min(new.len()).min(now.len());
        (0..n).find(|&i| self.frozen[i] && new[i] != now[i])
    }

    /// Reorders every array by `perm` (new index -> old index), reusing `scratch` buffers.
    pub fn permute(&mut self, perm: &[u32]) {
        fn apply<T: Copy>(v: &mut Vec<T>, perm: &[u32]) {
            let old = std::mem::take(v);
            v.extend(perm.iter().map(|&o| old[o as usize]));
        }
        apply(&mut self.id, perm);
        apply(&mut self.species, perm);
        apply(&mut self.pos, perm);
        apply(&mut self.vel, perm);
        apply(&mut self.omega, perm);
        apply(&mut self.force, perm);
        apply(&mut self.torque, perm);
        apply(&mut self.radius, perm);
        apply(&mut self.mass, perm);
        apply(&mut self.inertia, perm);
        apply(&mut self.inv_mass, perm);
        apply(&mut self.inv_inertia, perm);
        apply(&mut self.image, perm);
        apply(&mut self.frozen, perm);
        if !self.ext_force.is_empty() {
            apply(&mut self.ext_force, perm);
            apply(&mut self.ext_torque, perm);
        }
    }

    /// Drops the external force arrays when every entry is zero (no pass over them then).
    pub fn drop_unused_external_forces(&mut self) {
        let zero = |v: &[Vec3]| v.iter().all(|x| *x == Vec3::ZERO);
        if zero(&self.ext_force) && zero(&self.ext_torque) {
            self.ext_force = Vec::new();
            self.ext_torque = Vec::new();
        }
    }

    /// Whether any particle has an external force or torque (`ext_force`).
    pub fn has_external_forces(&self) -> bool {
        !self.ext_force.is_empty()
    }

    /// Unwrapped position of particle i (`image`).
    pub fn unwrapped(&self, i: usize, domain: &crate::boundary::Domain) -> Vec3 {
        self.pos[i] + domain.lattice_vector(self.image[i])
    }
}
