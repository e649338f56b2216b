//! sinterdem-core: a Discrete Element Method engine for cohesive, sintering and self-healing
//! particulate solids, after Luding's elasto-plastic adhesive contact law.
//!
//! Modules by domain:
//! - [`contact`]: contact laws as pure functions (normal, springs, geometry);
//! - [`material`]: validated parameters;
//! - [`state`]: particles in structure-of-arrays form;
//! - [`neighbor`]: linked cells and Verlet lists with contact history;
//! - [`boundary`]: periodic domain and walls;
//! - [`integrate`]: velocity Verlet's particle updates;
//! - [`sim`]: the simulation (the time step, force computation);
//! - [`measure`]: computes that never change the state;
//! - [`io`]: restart files and packings.
// Index loops over several parallel arrays read better than zipped iterators in this code.
#![allow(clippy::needless_range_loop)]

pub mod boundary;
pub mod contact;
pub mod error;
pub mod healing;
pub mod integrate;
pub mod io;
pub mod material;
pub mod measure;
pub mod neighbor;
pub mod packing;
pub mod par;
pub mod rng;
pub mod sim;
pub mod simd;
pub mod state;
pub mod vec3;

pub use error::{Error, Result};
pub use material::{CoulombLimit, Material};
pub use sim::Simulation;
pub use vec3::Vec3;
