//! The energy a contact dissipates in one time step, by mechanism (`Simulation::losses`).
//!
//! The ledger's "dissipated" is a residual (work in minus what is stored), which balances by
//! definition. This tally books each loss where it happens, from the contact's own quantities,
//! so the two can be checked against each other:
//! - viscous: the dashpots' power, gamma_n v_n^2 dt for the normal one and gamma |v|^2 dt for
//!   a spring that sticks (its elastic part stores what it is given, by the midpoint rule);
//! - friction: a slipping spring's whole loss, its work over the step (the trapezoidal rule,
//!   the force a step ago taken as -k xi - gamma v of the spring before) less the change of
//!   its energy (the dashpot inside the Coulomb cap included), and the springs' energy when a
//!   contact ends;
//! - plastic: the normal force's work along the un-/reloading line, by the trapezoidal rule
//!   from the overlap a step ago (delta + v_n dt, less what growth added), less the change
//!   of the energy the line stores: zero on a fixed line, the hysteresis loop's area where
//!   delta_max grows (the plastic limit and the adhesive branch alike);
//! - background: the background damping's power, gamma_b |v|^2 + gamma_br a^2 |w|^2, times dt.
//!
//! Each is exact to rounding where its branch holds for the whole step; a step that changes
//! branch (stick to slip, loading to unloading, contact to none) is booked to O(dt^2), with
//! either sign: friction and plastic may have a negative step. So may the law itself give
//! friction a negative step: a contact whose dashpot alone exceeds its Coulomb cap is reset to
//! a spring that stores (gamma |v| - mu f_C)^2 / 2k, which no work supplied.
use super::spring::rotate_into_plane;
use super::{
    luding, peek_force, ContactGeometry, ContactHistory, NormalOut, RelativeMotion, SLIP_ROLLING,
    SLIP_SLIDING, SLIP_TORSION,
};
use crate::material::ContactParams;
use crate::vec3::Vec3;

/// Dissipated energy by mechanism, J.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Losses {
    pub viscous: f64,
    pub friction: f64,
    pub plastic: f64,
    pub background: f64,
}

impl Losses {
    pub fn total(&self) -> f64 {
        self.viscous + self.friction + self.plastic + self.background
    }
    pub fn fields(&self) -> [f64; 4] {
        [self.viscous, self.friction, self.plastic, self.background]
    }
    pub fn from_fields(f: [f64; 4]) -> Self {
        Losses {
            viscous: f[0],
            friction: f[1],
            plastic: f[2],
            background: f[3],
        }
    }
}

impl std::ops::Add for Losses {
    type Output = Losses;
    fn add(self, o: Losses) -> Losses {
        Losses {
            viscous: self.viscous + o.viscous,
            friction: self.friction + o.friction,
            plastic: self.plastic + o.plastic,
            background: self.background + o.background,
        }
    }
}

impl std::ops::AddAssign for Losses {
    fn add_assign(&mut self, o: Losses) {
        *self = *self + o;
    }
}

/// The normal force's hysteretic part at overlap `delta` on the line of history `h`.
fn normal_at(p: &ContactParams, delta: f64, d_star: f64, h: &ContactHistory) -> NormalOut {
    if p.normal_history {
        peek_force(p, delta, d_star, &h.normal)
    } else {
        NormalOut {
            f_hys: p.k1 * delta,
            k: p.k1,
            delta_0: 0.0,
        }
    }
}

fn line_energy(nf: &NormalOut) -> f64 {
    0.5 * nf.f_hys * nf.f_hys / nf.k
}

/// One of a contact's springs in the step: sticking, it books its dashpot (viscous); slipping,
/// its whole loss (friction), the work of its force over the step by the trapezoidal rule (as
/// the time scheme does it) less the change of its energy. The force a step ago is
/// -k xi - gamma v of the spring before (what the law left it at, stick or slip) at this
/// step's speed; zero before the contact formed, and the force now where the spring holds
/// nothing (k = 0).
struct Spring {
    k: f64,
    gamma: f64,
    fresh: bool,
    slip: bool,
}

impl Spring {
    fn new(k: f64, gamma: f64, fresh: bool, slip: bool) -> Self {
        Spring {
            k,
            gamma,
            fresh,
            slip,
        }
    }

    /// (viscous, friction) from the work rates of the force now and a step ago, gamma |v|^2
    /// and the spring's energy before and after.
    fn loss(&self, work: [f64; 2], gamma_v2: f64, e: [f64; 2], dt: f64) -> (f64, f64) {
        if !self.slip {
            return (gamma_v2 * dt, 0.0);
        }
        let [now, ago] = work;
        let ago = if self.fresh {
            0.0
        } else if self.k == 0.0 {
            now
        } else {
            ago
        };
        (0.0, 0.5 * (now + ago) * dt - (e[1] - e[0]))
    }

    /// A spring in the tangent plane (sliding, rolling): the one before is turned with the
    /// contact first, as the law turns it.
    fn vector(
        &self,
        before: Vec3,
        after: Vec3,
        v: Vec3,
        f: Vec3,
        g: &ContactGeometry,
        dt: f64,
    ) -> (f64, f64) {
        let xi0 = if self.fresh {
            Vec3::ZERO
        } else {
            rotate_into_plane(before, g.n, g.r, g.inv_d)
        };
        let f_ago = -(xi0 * self.k + v * self.gamma);
        self.loss(
            [-f.dot(v), -f_ago.dot(v)],
            self.gamma * v.norm2(),
            [0.5 * self.k * xi0.norm2(), 0.5 * self.k * after.norm2()],
            dt,
        )
    }
}

/// What a contact in touch dissipates in the evaluation of time step `dt` that starts from
/// history `before` (the law is run on a copy: `before` and the state are left as they are).
/// `grown`: the overlap that this step's radius growth added (0 without growth).
pub fn contact_losses(
    g: &ContactGeometry,
    m: &RelativeMotion,
    p: &ContactParams,
    before: &ContactHistory,
    dt: f64,
    grown: f64,
) -> Losses {
    let mut h = *before;
    let c = luding(g, m, p, &mut h, dt);
    let n = g.n;
    let dw = m.w_i - m.w_j;
    let dv = m.v_i - m.v_j;
    let v_n = dv.dot(n);
    let v_ij = dv - (m.w_i * g.l_i + m.w_j * g.l_j).cross(n);
    let v_t = v_ij - n * v_n;
    let mut l = Losses {
        viscous: p.gamma_n * v_n * v_n * dt,
        ..Default::default()
    };

    // the line's work from the overlap a step ago (d(delta)/dt = -v_n, and growth) to now,
    // less what it stored meanwhile; a contact that forms starts from zero overlap and force
    let (d_old, f_old, e_old) = match v_n.mul_add(dt, g.delta) - grown {
        d if before.is_active() && d > 0.0 => {
            let nf = normal_at(p, d, g.d_star, before);
            (d, nf.f_hys, line_energy(&nf))
        }
        _ => (0.0, 0.0, 0.0),
    };
    l.plastic =
        0.5 * (f_old + c.normal.f_hys) * (g.delta - d_old) - (line_energy(&c.normal) - e_old);

    let fresh = !before.is_active();
    let mut book = |(viscous, friction): (f64, f64)| {
        l.viscous += viscous;
        l.friction += friction;
    };
    let slipped = |bit: u8| c.slipped & bit != 0;
    if p.sliding {
        let s = Spring::new(p.k_s, p.gamma_t, fresh, slipped(SLIP_SLIDING));
        book(s.vector(before.xi_t, h.xi_t, v_t, c.f_t, g, dt));
    }
    if p.rolling {
        let v_r = n.cross(dw) * -g.d_star;
        let s = Spring::new(p.k_r, p.gamma_r, fresh, slipped(SLIP_ROLLING));
        book(s.vector(before.xi_r, h.xi_r, v_r, c.f_r, g, dt));
    }
    if p.torsion {
        // the spring along n turns with n: its signed length needs no rotation
        let v_o = g.d_star * dw.dot(n);
        let s = Spring::new(p.k_o, p.gamma_o, fresh, slipped(SLIP_TORSION));
        let xi0 = if fresh { 0.0 } else { before.xi_o };
        let f_ago = -(xi0 * p.k_o + v_o * p.gamma_o);
        book(s.loss(
            [-c.f_o * v_o, -f_ago * v_o],
            p.gamma_o * v_o * v_o,
            [0.5 * p.k_o * xi0 * xi0, 0.5 * p.k_o * h.xi_o * h.xi_o],
            dt,
        ));
    }
    l
}

/// What a contact that ends in this step (its overlap `delta` <= 0 now, relative normal speed
/// `v_n` = (v_i - v_j) . n; `grown` as in `contact_losses`) loses: its springs' energy (friction) and what its normal line
/// stored at the overlap a step ago, less the work of the normal force from there to zero
/// overlap (plastic; the adhesive branch ends at zero force there).
pub fn ended_contact_losses(
    p: &ContactParams,
    before: &ContactHistory,
    delta: f64,
    v_n: f64,
    d_star: f64,
    dt: f64,
    grown: f64,
) -> Losses {
    if !before.is_active() {
        return Losses::default();
    }
    let mut l = Losses::default();
    if p.sliding {
        l.friction += 0.5 * p.k_s * before.xi_t.norm2();
    }
    if p.rolling {
        l.friction += 0.5 * p.k_r * before.xi_r.norm2();
    }
    if p.torsion {
        l.friction += 0.5 * p.k_o * before.xi_o * before.xi_o;
    }
    let d_old = v_n.mul_add(dt, delta) - grown;
    if d_old > 0.0 {
        let nf = normal_at(p, d_old, d_star, before);
        l.plastic = line_energy(&nf) - 0.5 * nf.f_hys * d_old;
    }
    l
}

#[cfg(test)]
mod tests {
    //! Each mechanism against its closed form, one evaluation at a time.
    use super::*;
    use crate::contact::{ContactGeometry, NormalState};
    use crate::material::Material;

    fn geometry(delta: f64) -> ContactGeometry {
        let a = 1.0e-3;
        ContactGeometry::new(
            Vec3::new(0.0, 0.0, 1.0),
            delta,
            a,
            a - delta / 2.0,
            a - delta / 2.0,
        )
    }

    /// An active contact without adhesion at delta_max, its spring xi_t along x.
    fn in_contact(delta_max: f64, xi_t: f64) -> ContactHistory {
        ContactHistory {
            active: true,
            normal: NormalState { delta_max, kc: 0.0 },
            xi_t: Vec3::new(xi_t, 0.0, 0.0),
            ..Default::default()
        }
    }

    fn material() -> Material {
        Material {
            k1: 1.0e3,
            k2: 5.0e3,
            kc: 0.0,
            phi_f: 0.05,
            k_s: 1.0e3,
            mu_s: 0.4,
            mu_d: 0.4,
            gamma_n: 0.3,
            gamma_t: 0.2,
            density: 1.0,
            ..Default::default()
        }
    }

    /// On an unloading line the normal force gives back what it stored: nothing is plastic,
    /// and the dashpots of a sticking contact lose gamma |v|^2 dt each.
    #[test]
    fn a_sticking_contact_on_its_unloading_line_loses_its_dashpots_power() {
        let p = ContactParams::from(&material());
        let before = in_contact(4.0e-5, 1.0e-7);
        let (v_n, v_t, dt) = (1.0e-3, Vec3::new(0.0, 2.0e-3, 0.0), 1.0e-4);
        let m = RelativeMotion {
            v_i: v_t + Vec3::new(0.0, 0.0, v_n),
            ..Default::default()
        };
        let l = contact_losses(&geometry(3.0e-5), &m, &p, &before, dt, 0.0);
        let stored = 0.5 * 1.0e3 * (3.0e-5f64).powi(2);
        assert!(l.plastic.abs() < 1e-12 * stored, "{l:?}");
        let viscous = (0.3 * v_n * v_n + 0.2 * v_t.norm2()) * dt;
        assert!(
            (l.viscous - viscous).abs() < 1e-12 * viscous,
            "{l:?} {viscous}"
        );
        assert_eq!((l.friction, l.background), (0.0, 0.0));
    }

    /// A spring that slides at its Coulomb limit, its length already at the cap, loses
    /// mu f_n |v| dt, all of it friction.
    #[test]
    fn steady_sliding_loses_the_coulomb_force_times_the_slip() {
        let p = ContactParams::from(&Material {
            gamma_t: 0.0,
            ..material()
        });
        let (delta, dt) = (3.0e-5, 1.0e-4);
        let v = Vec3::new(1.0, 0.0, 0.0); // k_s v dt = 10 mu f_n
        let m = RelativeMotion {
            v_i: v,
            ..Default::default()
        };
        // one slipping evaluation puts the spring at the cap
        let mut h = in_contact(delta, 0.0);
        luding(&geometry(delta), &m, &p, &mut h, dt);
        let l = contact_losses(&geometry(delta), &m, &p, &h, dt, 0.0);
        let f_n = 1.0e3 * delta;
        let expected = 0.4 * f_n * v.norm() * dt;
        assert!(
            (l.friction - expected).abs() < 1e-12 * expected,
            "{l:?} {expected}"
        );
        assert_eq!(l.viscous, 0.0);
    }

    /// Loading on k1 past delta_max loses the growth of the hysteresis loop,
    /// Phi(d) = k1 d^2 / 2 (1 - k1 / k*(d)): what loading stored minus what unloading returns.
    #[test]
    fn loading_past_delta_max_loses_the_growth_of_the_loop() {
        let mat = Material {
            gamma_n: 0.0,
            gamma_t: 0.0,
            ..material()
        };
        let p = ContactParams::from(&mat);
        let (d0, v_n, dt) = (2.0e-5, -0.1, 1.0e-4); // approaching: delta grows by 1e-5
        let d1 = d0 - v_n * dt;
        let before = in_contact(d0, 0.0);
        let m = RelativeMotion {
            v_i: Vec3::new(0.0, 0.0, v_n),
            ..Default::default()
        };
        let l = contact_losses(&geometry(d1), &m, &p, &before, dt, 0.0);
        let d_lim = 5.0 / 4.0 * 0.05 * 1.0e-3;
        let phi = |d: f64| {
            let k = 1.0e3 + 4.0e3 * d / d_lim;
            0.5 * 1.0e3 * d * d * (1.0 - 1.0e3 / k)
        };
        let expected = phi(d1) - phi(d0);
        assert!(
            (l.plastic - expected).abs() < 1e-9 * expected,
            "{l:?} {expected}"
        );
    }

    /// A contact that ends loses what its springs hold; a linear normal spring gives back all
    /// it stored on the way out.
    #[test]
    fn an_ending_contact_loses_its_springs_energy() {
        let p = ContactParams::from(&Material {
            k2: 1.0e3,
            ..material()
        });
        let before = in_contact(1.0e-6, 2.0e-7);
        let l = ended_contact_losses(&p, &before, -1.0e-7, 5.0e-3, 1.0e-3, 1.0e-4, 0.0);
        let springs = 0.5 * 1.0e3 * 4.0e-14;
        assert!((l.friction - springs).abs() < 1e-12 * springs, "{l:?}");
        assert!(l.plastic.abs() < 1e-12 * 0.5 * 1.0e3 * 1.6e-13, "{l:?}");
    }
}
