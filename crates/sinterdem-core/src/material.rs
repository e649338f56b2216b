//! Material parameters (SI units) and their validation.
//!
//! A `Material` describes one contact pair kind (two species, or a species and a wall) plus the
//! per-particle properties of a species (density, background damping). The engine keeps one
//! material per species pair and one per (wall, species).
use crate::error::{param, Result};
use crate::vec3::Vec3;

/// How the Coulomb limits of sliding, rolling and torsion are measured.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum CoulombLimit {
    /// f_C = max(0, f_n + kc delta): from the adhesive limit (Luding 2008; the spec's default).
    #[default]
    FromAdhesiveLimit,
    /// f_C = |f_n| (YADE and MercuryDPM).
    AbsNormalForce,
}

#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Material {
    /// Plastic (virgin) loading stiffness, N/m.
    pub k1: f64,
    /// Maximal unloading stiffness, N/m (k2 >= k1).
    pub k2: f64,
    /// Adhesion ("tensile") stiffness, N/m ("k_t" in the review).
    pub kc: f64,
    /// Plasticity depth, dimensionless, in (0, 1].
    pub phi_f: f64,
    /// Tangential, rolling and torsion spring stiffnesses, N/m.
    pub k_s: f64,
    pub k_r: f64,
    pub k_o: f64,
    /// Static and dynamic sliding friction, rolling and torsion friction coefficients.
    pub mu_s: f64,
    pub mu_d: f64,
    pub mu_r: f64,
    pub mu_o: f64,
    /// Viscous damping of normal, tangential, rolling and torsion motion, kg/s.
    pub gamma_n: f64,
    pub gamma_t: f64,
    pub gamma_r: f64,
    pub gamma_o: f64,
    /// Background damping of translation (kg/s) and rotation (kg/s, times a^2 gives kg m^2/s).
    pub gamma_b: f64,
    pub gamma_br: f64,
    /// Particle density, kg/m^3.
    pub density: f64,
    pub coulomb: CoulombLimit,
}

impl Default for Material {
    fn default() -> Self {
        Material {
            k1: 1.0,
            k2: 1.0,
            kc: 0.0,
            phi_f: 0.05,
            k_s: 0.0,
            k_r: 0.0,
            k_o: 0.0,
            mu_s: 0.0,
            mu_d: 0.0,
            mu_r: 0.0,
            mu_o: 0.0,
            gamma_n: 0.0,
            gamma_t: 0.0,
            gamma_r: 0.0,
            gamma_o: 0.0,
            gamma_b: 0.0,
            gamma_br: 0.0,
            density: 2000.0,
            coulomb: CoulombLimit::FromAdhesiveLimit,
        }
    }
}

impl Material {
    /// Checks every parameter; the error names the first one out of range.
    pub fn validate(&self) -> Result<()> {
        let nonneg = [
            ("kc", self.kc),
            ("k_s", self.k_s),
            ("k_r", self.k_r),
            ("k_o", self.k_o),
            ("mu_s", self.mu_s),
            ("mu_d", self.mu_d),
            ("mu_r", self.mu_r),
            ("mu_o", self.mu_o),
            ("gamma_n", self.gamma_n),
            ("gamma_t", self.gamma_t),
            ("gamma_r", self.gamma_r),
            ("gamma_o", self.gamma_o),
            ("gamma_b", self.gamma_b),
            ("gamma_br", self.gamma_br),
        ];
        for (name, v) in [("k1", self.k1), ("k2", self.k2), ("density", self.density)] {
            if !(v.is_finite() && v > 0.0) {
                return Err(param(name, v, "a finite number > 0"));
            }
        }
        if self.k2 < self.k1 {
            return Err(param("k2", self.k2, &format!("k2 >= k1 = {}", self.k1)));
        }
        if !(self.phi_f.is_finite() && self.phi_f > 0.0 && self.phi_f <= 1.0) {
            return Err(param("phi_f", self.phi_f, "0 < phi_f <= 1"));
        }
        for (name, v) in nonneg {
            if !(v.is_finite() && v >= 0.0) {
                return Err(param(name, v, "a finite number >= 0"));
            }
        }
        if self.mu_d > self.mu_s {
            return Err(param(
                "mu_d",
                self.mu_d,
                &format!("mu_d <= mu_s = {}", self.mu_s),
            ));
        }
        Ok(())
    }
}

/// The pair parameters the contact law reads in the time step, with the derived constants
/// precomputed once (the law is evaluated ~10^8 times per run).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ContactParams {
    pub k1: f64,
    pub k2: f64,
    pub kc: f64,
    /// delta_lim / d* = k2/(k2-k1) phi_f (infinite for k1 = k2: a linear spring), and its
    /// inverse (0 for a linear spring).
    pub lim_per_dstar: f64,
    pub inv_lim_per_dstar: f64,
    pub k_s: f64,
    pub k_r: f64,
    pub k_o: f64,
    /// 1/k of the three springs (0 for a spring of zero stiffness): the slip reset multiplies.
    pub inv_k_s: f64,
    pub inv_k_r: f64,
    pub inv_k_o: f64,
    pub mu_s: f64,
    pub mu_d: f64,
    pub mu_r: f64,
    pub mu_o: f64,
    pub gamma_n: f64,
    pub gamma_t: f64,
    pub gamma_r: f64,
    pub gamma_o: f64,
    pub coulomb: CoulombLimit,
    /// Whether rolling / torsion resistance does anything (skips their work when off).
    pub rolling: bool,
    pub torsion: bool,
    pub sliding: bool,
    /// Whether the normal force has a history: false with no plastic limit (k2 <= k1, so
    /// f = k1 delta bit for bit whatever delta_max is) and the Coulomb limit from |f_n| (so kc
    /// acts nowhere). Such a law neither reads nor updates delta_max and kc: a contact gets
    /// delta_max = 0 and the material's kc when it forms, and keeps them.
    pub normal_history: bool,
    /// Whether a contact may hold a kc other than this material's (a healed contact, one that
    /// formed under another material, a restart's): the vector law then reads each contact's
    /// kc. Otherwise every contact holds the material's kc and every pair out of contact
    /// kc = 0 (`Simulation` checks the list at every rebuild and prune, material change and
    /// heal), so the law in place takes kc from here and writes it only
    /// where a contact forms or breaks: one load and one store fewer per register, the same
    /// bits. True from a material; the simulation clears it where the list allows.
    pub kc_per_contact: bool,
    /// The box's true strain rate per axis while it deforms (`Simulation::set_strain_rate`;
    /// zero otherwise, and for walls): the vector law adds the flow's relative velocity,
    /// flow (x) r_ij, to v_i - v_j as one fused multiply-add per component.
    pub flow: [f64; 3],
    /// The box's shear rates (dv_x/dy, dv_x/dz, dv_y/dz) while it shears
    /// (`Simulation::set_shear_rate`): the flow's part of the relative velocity gets
    /// g_xy r_y + g_xz r_z along x and g_yz r_z along y, one fused multiply-add each.
    pub shear: [f64; 3],
    /// Whether `flow` or `shear` is nonzero (one test per register in the vector law).
    pub flows: bool,
}

impl ContactParams {
    /// v_i - v_j with the flow's part, as the vector law forms it (the same bits).
    #[inline]
    pub fn with_flow(&self, dv: Vec3, r: Vec3) -> Vec3 {
        if !self.flows {
            return dv;
        }
        let e = self.flow;
        let mut v = Vec3::new(
            e[0].mul_add(r.x, dv.x),
            e[1].mul_add(r.y, dv.y),
            e[2].mul_add(r.z, dv.z),
        );
        let [gxy, gxz, gyz] = self.shear;
        if self.shear != [0.0; 3] {
            v.x = gxz.mul_add(r.z, gxy.mul_add(r.y, v.x));
            v.y = gyz.mul_add(r.z, v.y);
        }
        v
    }
}

impl From<&Material> for ContactParams {
    fn from(m: &Material) -> Self {
        let lim = if m.k2 > m.k1 {
            m.k2 / (m.k2 - m.k1) * m.phi_f
        } else {
            f64::INFINITY
        };
        ContactParams {
            k1: m.k1,
            k2: m.k2,
            kc: m.kc,
            lim_per_dstar: lim,
            inv_lim_per_dstar: 1.0 / lim,
            k_s: m.k_s,
            k_r: m.k_r,
            k_o: m.k_o,
            inv_k_s: inverse_or_zero(m.k_s),
            inv_k_r: inverse_or_zero(m.k_r),
            inv_k_o: inverse_or_zero(m.k_o),
            mu_s: m.mu_s,
            mu_d: m.mu_d,
            mu_r: m.mu_r,
            mu_o: m.mu_o,
            gamma_n: m.gamma_n,
            gamma_t: m.gamma_t,
            gamma_r: m.gamma_r,
            gamma_o: m.gamma_o,
            coulomb: m.coulomb,
            rolling: m.k_r > 0.0 || m.gamma_r > 0.0,
            torsion: m.k_o > 0.0 || m.gamma_o > 0.0,
            sliding: m.k_s > 0.0 || m.gamma_t > 0.0,
            normal_history: lim.is_finite() || m.coulomb != CoulombLimit::AbsNormalForce,
            kc_per_contact: true,
            flow: [0.0; 3],
            shear: [0.0; 3],
            flows: false,
        }
    }
}

fn inverse_or_zero(k: f64) -> f64 {
    if k > 0.0 {
        1.0 / k
    } else {
        0.0
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    #[test]
    fn invalid_values_name_the_parameter() {
        let m = Material {
            k1: 2.0,
            k2: 1.0,
            ..Default::default()
        };
        assert!(m.validate().unwrap_err().to_string().contains("'k2'"));
        let m = Material {
            phi_f: 1.5,
            ..Default::default()
        };
        assert!(m.validate().unwrap_err().to_string().contains("'phi_f'"));
        let m = Material {
            k_s: -1.0,
            ..Default::default()
        };
        assert!(m.validate().unwrap_err().to_string().contains("'k_s'"));
        let m = Material {
            gamma_n: f64::NAN,
            ..Default::default()
        };
        assert!(m.validate().unwrap_err().to_string().contains("'gamma_n'"));
        assert!(Material::default().validate().is_ok());
    }
}
