//! Errors of the core. Each names the parameter or object at fault and, where one exists, the
//! allowed range, so the Python layer can pass the message on unchanged.
use std::fmt;

#[derive(Debug, Clone, PartialEq)]
pub enum Error {
    /// A parameter outside its allowed range: (name, value, allowed range in words).
    Parameter {
        name: String,
        value: String,
        allowed: String,
    },
    /// dt above the stability limit.
    TimeStep { dt: f64, t_c: f64, limit: String },
    /// dt above half the explicit integrator's stability limit of a stiff or strongly damped
    /// pair (`what` names it and its rate).
    TimeStepDamping { dt: f64, limit: f64, what: String },
    /// dt above half the integrator's limit of a particle's background damping.
    TimeStepBackground { dt: f64, limit: f64, what: String },
    /// The state went bad during a run (NaN, a particle leaving the domain).
    Unstable {
        step: u64,
        particle: Option<u64>,
        what: String,
    },
    /// A restart file that is not one of ours, truncated or corrupt.
    Restart(String),
    /// A request that does not fit the current state (index out of range, ...).
    State(String),
}

impl fmt::Display for Error {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Error::Parameter {
                name,
                value,
                allowed,
            } => {
                write!(
                    f,
                    "parameter '{name}' = {value} is invalid: allowed {allowed}"
                )
            }
            Error::TimeStep { dt, t_c, limit } => write!(
                f,
                "time step dt = {dt:e} s is above the stability limit: the shortest contact \
                 duration is t_c = {t_c:e} s, dt/t_c = {:.4}; allowed dt <= {limit} \
                 (recommended dt <= t_c/50; pass allow_large_dt=True to override)",
                dt / t_c
            ),
            Error::TimeStepDamping { dt, limit, what } => write!(
                f,
                "time step dt = {dt:e} s is above the stability limit of the contact of {what}: \
                 allowed dt <= {limit:e} s, half the explicit integrator's limits \
                 omega dt < 2 and rate dt < 2 of each spring and dashpot with its mode's mass \
                 (normal: sqrt(k2/m_red), gamma_n/m_red; tangential, rolling, torsion likewise; a \
                 damping ratio near or above 1, or a tangential, rolling or torsion spring or \
                 dashpot stiffer than the normal one, makes t_c/10 too long a step; lower it, or \
                 pass allow_large_dt=True to override)"
            ),
            Error::TimeStepBackground { dt, limit, what } => write!(
                f,
                "time step dt = {dt:e} s is above the stability limit of the background damping \
                 of {what}: allowed dt <= {limit:e} s, half the explicit integrator's limits \
                 gamma_b dt/m < 2 and gamma_br a^2 dt/I < 2 (lower gamma_b / gamma_br or dt; \
                 pass allow_large_dt=True to override)"
            ),
            Error::Unstable {
                step,
                particle,
                what,
            } => match particle {
                Some(p) => write!(f, "run stopped at step {step}: particle id {p}: {what}"),
                None => write!(f, "run stopped at step {step}: {what}"),
            },
            Error::Restart(m) => write!(f, "restart file: {m}"),
            Error::State(m) => write!(f, "{m}"),
        }
    }
}

impl std::error::Error for Error {}

pub type Result<T> = std::result::Result<T, Error>;

/// Shorthand for a parameter error.
pub fn param(name: &str, value: f64, allowed: &str) -> Error {
    Error::Parameter {
        name: name.to_string(),
        value: format!("{value}"),
        allowed: allowed.to_string(),
    }
}
