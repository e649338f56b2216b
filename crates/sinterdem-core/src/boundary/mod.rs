//! Boundaries: the periodic/bounded domain and walls (planes, cylinders). Boundaries are values owned by the
//! simulation and handed to the force computation; no law knows about periodicity.
pub mod domain;
pub mod wall;

pub use domain::Domain;
pub use wall::{Displacement, Servo, Wall, WallMotion, WallShape};
