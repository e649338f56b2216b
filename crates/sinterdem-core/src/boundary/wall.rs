//! Walls: planes and circular cylinders about an axis of the box, each fixed, moving by a
//! prescribed displacement, or stress-controlled (servo); a cylinder may also spin about its axis.
use crate::contact::{sphere_cylinder, sphere_wall, ContactGeometry};
use crate::error::{param, Result};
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

impl WallMotion {
    /// Refuses values no motion can have, naming them (a NaN speed, a period <= 0, ...).
    pub fn validate(&self) -> Result<()> {
        match *self {
            WallMotion::Fixed => Ok(()),
            WallMotion::Prescribed(Displacement::Linear { velocity }) => {
                if velocity.is_finite() {
                    Ok(())
                } else {
                    Err(param("velocity", velocity, "finite (m/s)"))
                }
            }
            WallMotion::Prescribed(Displacement::CosineRamp { amplitude, period }) => {
                if !amplitude.is_finite() {
                    return Err(param("amplitude", amplitude, "finite (m)"));
                }
                if !(period.is_finite() && period > 0.0) {
                    return Err(param("period", period, "a finite number > 0 (s)"));
                }
                Ok(())
            }
            WallMotion::Servo(s) => {
                for (name, v) in [("target", s.target), ("start", s.start)] {
                    if !v.is_finite() {
                        return Err(param(name, v, "finite (Pa)"));
                    }
                }
                if !(s.ramp_time.is_finite() && s.ramp_time >= 0.0) {
                    return Err(param("ramp_time", s.ramp_time, ">= 0 (s)"));
                }
                if !(s.gain.is_finite() && s.gain > 0.0) {
                    return Err(param("gain", s.gain, "> 0 (m/(s Pa))"));
                }
                if !(s.max_speed.is_finite() && s.max_speed > 0.0) {
                    return Err(param("max_speed", s.max_speed, "> 0 (m/s)"));
                }
                Ok(())
            }
        }
    }
}

/// What a wall is. A cylinder's `Wall::normal` is its axis (a unit vector of the box) and
/// `Wall::origin` a point on that axis; its motion moves its surface along the local normal
/// into the domain (an `inside` cylinder narrows, a post widens), so a servo on it holds a
/// confining pressure.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum WallShape {
    Plane,
    Cylinder {
        /// Radius when the wall was made, m (now: `Wall::radius`).
        radius: f64,
        /// The particles are inside it (a die, a drum, a triaxial cell), else outside (a post).
        inside: bool,
        /// Angular velocity about its axis (right-handed about `normal`), rad/s: a drum.
        spin: f64,
    },
}

#[derive(Clone, Debug, PartialEq)]
pub struct Wall {
    pub shape: WallShape,
    /// Unit normal, pointing into the domain (a cylinder: its axis).
    pub normal: Vec3,
    /// A point of the plane (a cylinder: of its axis) when the wall was made.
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
    /// A cylinder: the sum of its contacts' normal forces on it, pressing it outward from the
    /// domain, in the last step, N (a plane's is `-force . normal`: `pressing_force`).
    pub pressing: f64,
    /// Torque of the particles on the wall about its axis in the last step (a cylinder), N m.
    pub torque: f64,
    /// This step's turn (spin times dt) whose work with the torque after it is still to book.
    pub unbooked_turn: f64,
}

impl Wall {
    /// A point of the plane now (a cylinder: of its axis, which its motion does not move).
    pub fn point(&self) -> Vec3 {
        match self.shape {
            WallShape::Plane => self.origin + self.normal * self.offset,
            WallShape::Cylinder { .. } => self.origin,
        }
    }
    /// Axis of an axis-aligned plane (None for a tilted plane and for a cylinder).
    pub fn axis(&self) -> Option<usize> {
        if !self.is_plane() {
            return None;
        }
        (0..3).find(|&k| (self.normal.get(k).abs() - 1.0).abs() < 1e-12)
    }
    pub fn is_plane(&self) -> bool {
        matches!(self.shape, WallShape::Plane)
    }
    /// A cylinder's axis (the box axis it lies along).
    pub fn cylinder_axis(&self) -> Option<usize> {
        match self.shape {
            WallShape::Plane => None,
            WallShape::Cylinder { .. } => (0..3).find(|&k| self.normal.get(k) == 1.0),
        }
    }
    /// A cylinder's radius now, m (its motion narrows an inside one and widens a post).
    pub fn radius(&self) -> Option<f64> {
        match self.shape {
            WallShape::Plane => None,
            WallShape::Cylinder { radius, inside, .. } => Some(if inside {
                radius - self.offset
            } else {
                radius + self.offset
            }),
        }
    }
    /// A cylinder's angular velocity about its axis, rad/s (0 for a plane).
    pub fn spin(&self) -> f64 {
        match self.shape {
            WallShape::Plane => 0.0,
            WallShape::Cylinder { spin, .. } => spin,
        }
    }
    /// From the axis to `x`, perpendicular to it (a cylinder's axis lies along a box axis, so
    /// this is `x - origin` with that component zeroed: exact).
    pub fn radial(&self, x: Vec3) -> Vec3 {
        let mut d = x - self.origin;
        if let Some(k) = self.cylinder_axis() {
            d.set(k, 0.0);
        }
        d
    }
    /// Distance of `x` from the wall's surface, positive on the domain's side, m.
    pub fn gap(&self, x: Vec3) -> f64 {
        match self.shape {
            WallShape::Plane => (x - self.point()).dot(self.normal),
            WallShape::Cylinder { inside, .. } => {
                let (rho, r) = (self.radial(x).norm(), self.radius().unwrap_or(0.0));
                if inside {
                    r - rho
                } else {
                    rho - r
                }
            }
        }
    }
    /// The contact of a sphere (centre `x`, radius `a`) with the wall, if they overlap.
    pub fn contact(&self, x: Vec3, a: f64) -> Option<ContactGeometry> {
        match self.shape {
            WallShape::Plane => sphere_wall(x, a, self.point(), self.normal),
            WallShape::Cylinder { inside, .. } => {
                sphere_cylinder(self.radial(x), a, self.radius().unwrap_or(0.0), inside)
            }
        }
    }
    /// Velocity of the wall's material at the contact point of `g` with the sphere at `x`:
    /// its motion along the normal, and for a spinning cylinder spin e x p, p the contact
    /// point (at the branch l_i from the centre, where the law puts the contact) from the axis.
    pub fn velocity_at(&self, g: &ContactGeometry, x: Vec3) -> Vec3 {
        match self.shape {
            WallShape::Plane => self.normal * self.speed,
            WallShape::Cylinder { spin, .. } => {
                let v = g.n * self.speed;
                if spin == 0.0 {
                    return v;
                }
                let p = self.radial(x) - g.n * g.l_i;
                v + (self.normal * spin).cross(p)
            }
        }
    }
    /// The wall's own angular velocity (a spinning cylinder's), for the rolling and torsion
    /// springs' relative rotation, rad/s.
    pub fn angular_velocity(&self) -> Vec3 {
        self.normal * self.spin()
    }
    /// The particles' force on the wall along its outward normal in the last step
    /// (compressive positive), N: a plane's from its total force, a cylinder's summed over
    /// its contacts (its total force is about zero by symmetry).
    pub fn pressing_force(&self) -> f64 {
        match self.shape {
            WallShape::Plane => -self.force.dot(self.normal),
            WallShape::Cylinder { .. } => self.pressing,
        }
    }
    /// Normal stress the particles exert on the wall (positive = compressive), Pa.
    pub fn normal_stress(&self, area: f64) -> f64 {
        self.pressing_force() / area
    }
}
