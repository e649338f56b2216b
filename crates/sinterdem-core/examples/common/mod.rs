//! The materials of the dense-periodic benchmark (`benchmarks/dense_periodic.py` has the same):
//! the shared README's linear spring with friction, and the full Luding law with the same k2.
use sinterdem_core::material::{CoulombLimit, Material};

pub fn linear() -> Material {
    Material {
        k1: 1e4,
        k2: 1e4,
        k_s: 2e3,
        mu_s: 0.5,
        mu_d: 0.5,
        gamma_n: 5.0,
        gamma_t: 1.0,
        density: 1.0,
        coulomb: CoulombLimit::AbsNormalForce,
        ..Default::default()
    }
}

pub fn luding() -> Material {
    Material {
        k1: 5e3,
        k2: 1e4,
        kc: 2e3,
        k_s: 2e3,
        k_r: 2e3,
        k_o: 2e3,
        mu_s: 0.5,
        mu_d: 0.5,
        mu_r: 0.1,
        mu_o: 0.1,
        gamma_n: 5.0,
        gamma_t: 1.0,
        gamma_r: 1.0,
        gamma_o: 1.0,
        density: 1.0,
        ..Default::default()
    }
}
