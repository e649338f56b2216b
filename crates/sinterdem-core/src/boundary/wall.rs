//! Planar walls: fixed, moving by a prescribed displacement, or stress-controlled (servo).
use crate::vec3::Vec3;

/// Prescribed displacement of a wall along its normal (positive = into the domain), from the
/// moment the motion starts.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Displacement {
    /// Constant speed, m/s.
    Linear { velocity: f64 },
    /// Cosine ramp of the uniaxial test: u(t) = A (1 - cos(pi t / T)) / 2 for t <= T, then A.
    /// Starts and ends at rest, so the sample is loaded without a shock.
    CosineRamp { amplitude: f64, period: f64 },
}

impl Displacement {
    /// Displacement and velocity at time `t` after the start.
    pub fn at(&self, t: f64) -> (f64, f64) {
        match *self {
            Displacement::Linear { velocity } => (velocity * t, velocity),
            Displacement::CosineRamp { amplitude, period } => {
                if t >= period {
                    (amplitude, 0.0)
                } else {
                    let w = std::f64::consts::PI / period;
                    (
                        0.5 * amplitude * (1.0 - (w * t).cos()),
                        0.5 * amplitude * w * (w * t).sin(),
                    )
                }
            }
        }
    }
}

/// A stress controller: the wall moves at a speed proportional to the stress error,
/// v = gain (sigma_target - sigma_wall), capped at `max_speed`. A first-order (velocity) servo
/// cannot overshoot on its own; `gain` sets its relaxation time A L / (k_eff gain).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Servo {
    /// Target normal stress on the wall, Pa (positive = compressive).
    pub target: f64,
    /// Stress at the start of the ramp, Pa; the target is reached linearly over `ramp_time`.
    pub start: f64,
    pub ramp_time: f64,
    /// m/(s Pa).
    pub gain: f64,
    /// m/s.
    pub max_speed: f64,
}

impl Servo {
    pub fn target_at(&self, t: f64) -> f64 {
        if self.ramp_time <= 0.0 || t >= self.ramp_time {
            self.target
        } else {
            self.start + (self.target - self.start) * t / self.ramp_time
        }
    }
}

#[derive(Clone, Copy, Debug, PartialEq)]
pub enum WallMotion {
    Fixed,
    Prescribed(Displacement),
    Servo(Servo),
}

#[derive(Clone, Debug, PartialEq)]
pub struct Wall {
    /// Unit normal, pointing into the domain.
    pub normal: Vec3,
    /// A point of the plane when the wall was made.
    pub origin: Vec3,
    /// Current displacement along the normal since it was made, m, and its rate, m/s.
    pub offset: f64,
    pub speed: f64,
    pub motion: WallMotion,
    /// When the current motion started, s, and the offset then.
    pub motion_t0: f64,
    pub motion_u0: f64,
    /// Index into the simulation's wall-material table, one per species.
    pub material_row: usize,
    /// Force exerted by the particles on the wall during the last step, N.
    pub force: Vec3,
    /// Work done by the wall on the particles since the start, J.
    pub work: f64,
    /// This step's move whose work with the force after it is still to book (0 between steps).
    pub unbooked_move: f64,
    /// Contact area used by a servo (None: from the box of the other walls).
    pub area: Option<f64>,
}

impl Wall {
    pub fn point(&self) -> Vec3 {
        self.origin + self.normal * self.offset
    }
    /// Axis of an axis-aligned wall.
    pub fn axis(&self) -> Option<usize> {
        (0..3).find(|&k| (self.normal.get(k).abs() - 1.0).abs() < 1e-12)
    }
    /// Normal stress the particles exert on the wall (positive = compressive), Pa.
    pub fn normal_stress(&self, area: f64) -> f64 {
        -self.force.dot(self.normal) / area
    }
}
