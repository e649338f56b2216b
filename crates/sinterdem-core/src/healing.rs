//! Self-healing (re-sintering): a change of the adhesion stiffness of existing contacts.
//! The history (delta_max, springs) is kept; only kc changes.
use crate::contact::{peek_force, sphere_sphere, tensile_extremum};
use crate::error::{param, Result};
use crate::neighbor::pairs::shift_table;
use crate::sim::Simulation;

/// Which contacts heal.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum HealSelector {
    /// Every active contact (global healing, review section 3.4).
    All,
    /// Contacts in tension whose hysteretic force has reached at least the fraction `q` of their
    /// current tensile limit f_min, i.e. f_hys <= q f_min < 0 (local healing after Herbst and
    /// Luding 2008; q = 0 heals every tensile contact, q = 1 only those at the limit).
    NearTensileLimit(f64),
}

/// The relative slack of `NearTensileLimit`'s comparison. A contact on the adhesive branch
/// f = -kc delta has its limit moved to its own overlap (the law re-solves delta_max so that
/// delta_min = delta), so in exact arithmetic it sits at f_min; rounding in that solution puts
/// delta_min a few ulps above delta, and without slack fraction = 1 missed almost every one
/// (1 of 17 in a review's case).
const AT_LIMIT_SLACK: f64 = 1e-9;

/// Whether a hysteretic force `f` has reached the fraction `q` of its tensile limit `f_min`.
#[inline]
fn near_tensile_limit(f: f64, f_min: f64, q: f64) -> bool {
    f < 0.0 && f <= q * f_min * (1.0 - AT_LIMIT_SLACK)
}

/// Sets kc = `kc_heal` at the selected contacts; returns how many healed. Wall contacts heal
/// too when `walls` is true.
pub fn heal(sim: &mut Simulation, kc_heal: f64, sel: HealSelector, walls: bool) -> Result<usize> {
    if !(kc_heal.is_finite() && kc_heal >= 0.0) {
        return Err(param("kc", kc_heal, "a finite number >= 0 (N/m)"));
    }
    if let HealSelector::NearTensileLimit(q) = sel {
        if !(0.0..=1.0).contains(&q) {
            return Err(param("fraction", q, "0 <= fraction <= 1"));
        }
    }
    // healing builds on that evaluation, as a step does (`prepare` keeps it)
    sim.prepare()?;
    let shifts = shift_table(&sim.domain);
    let mut healed = 0;
    let p = &sim.particles;
    let pl = &mut sim.pairs;
    for i in 0..p.len() {
        for k in pl.row_start[i] as usize..pl.row_start[i + 1] as usize {
            if !pl.hist.is_active(k) {
                continue;
            }
            let e = pl.entry[k];
            let j = e.j as usize;
            let selected = match sel {
                HealSelector::All => true,
                HealSelector::NearTensileLimit(q) => {
                    let r = p.pos[i] - p.pos[j] + shifts[e.image as usize];
                    match sphere_sphere(r, p.radius[i], p.radius[j]) {
                        Some(g) => {
                            let prm = &sim.pair_params[e.param as usize];
                            let h = pl.hist.get(k).normal;
                            let f = peek_force(prm, g.delta, g.d_star, &h).f_hys;
                            let f_min = tensile_extremum(prm, g.d_star, &h).1;
                            near_tensile_limit(f, f_min, q)
                        }
                        None => false,
                    }
                }
            };
            if selected {
                pl.hist.kc[k] = kc_heal;
                healed += 1;
            }
        }
    }
    if walls {
        for (w, wall) in sim.walls.iter().enumerate() {
            let list = &mut sim.wall_lists[w];
            for c in 0..list.particle.len() {
                if !list.hist[c].is_active() {
                    continue;
                }
                let i = list.particle[c] as usize;
                let selected = match sel {
                    HealSelector::All => true,
                    HealSelector::NearTensileLimit(q) => {
                        match wall.contact(p.pos[i], p.radius[i]) {
                            Some(g) => {
                                let prm =
                                    &sim.wall_params[wall.material_row][p.species[i] as usize];
                                let h = &list.hist[c].normal;
                                let f = peek_force(prm, g.delta, g.d_star, h).f_hys;
                                near_tensile_limit(f, tensile_extremum(prm, g.d_star, h).1, q)
                            }
                            None => false,
                        }
                    }
                };
                if selected {
                    list.hist[c].normal.kc = kc_heal;
                    healed += 1;
                }
            }
        }
    }
    // healed contacts hold their own kc: the vector law must read it
    sim.refresh_kc_source();
    Ok(healed)
}
