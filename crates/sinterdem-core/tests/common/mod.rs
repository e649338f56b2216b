//! Shared by the integration tests (each test file is a crate of its own: `mod common;`).
use sinterdem_core::material::Material;

/// Every part of the law at work: k1 < k2 with adhesion (kc) and a plastic limit, sliding,
/// rolling and torsion springs with their Coulomb limits, and dashpots.
pub fn material() -> Material {
    Material {
        k1: 1.0e4,
        k2: 3.0e4,
        kc: 2.0e3,
        phi_f: 0.01,
        k_s: 2.0e3,
        mu_s: 0.5,
        mu_d: 0.5,
        gamma_t: 0.5,
        k_r: 1.0e3,
        mu_r: 0.1,
        gamma_r: 0.1,
        k_o: 1.0e3,
        mu_o: 0.1,
        gamma_o: 0.1,
        gamma_n: 2.0,
        density: 1.0,
        ..Default::default()
    }
}
