//! Initial packings and size distributions (seeded, reproducible).
use crate::error::{param, Error, Result};
use crate::rng::Rng;
use crate::vec3::Vec3;

/// A radius distribution, by number.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum SizeDistribution {
    Monodisperse {
        radius: f64,
    },
    /// Gaussian around `mean` with standard deviation `std`, redrawn outside mean +- cut std.
    Gaussian {
        mean: f64,
        std: f64,
        cut: f64,
    },
    Uniform {
        min: f64,
        max: f64,
    },
}

impl SizeDistribution {
    pub fn validate(&self) -> Result<()> {
        match *self {
            SizeDistribution::Monodisperse { radius } => pos("radius", radius),
            SizeDistribution::Gaussian { mean, std, cut } => {
                pos("mean", mean)?;
                if !(std.is_finite() && std >= 0.0) {
                    return Err(param("std", std, ">= 0 (m)"));
                }
                if !(cut.is_finite() && cut > 0.0) {
                    return Err(param("cut", cut, "> 0 (standard deviations)"));
                }
                if mean - cut * std <= 0.0 {
                    return Err(param(
                        "cut",
                        cut,
                        &format!("mean - cut*std > 0, i.e. cut < {}", mean / std),
                    ));
                }
                Ok(())
            }
            SizeDistribution::Uniform { min, max } => {
                pos("min", min)?;
                if !(max.is_finite() && max >= min) {
                    return Err(param("max", max, &format!(">= min = {min}")));
                }
                Ok(())
            }
        }
    }

    pub fn sample(&self, rng: &mut Rng, n: usize) -> Vec<f64> {
        (0..n)
            .map(|_| match *self {
                SizeDistribution::Monodisperse { radius } => radius,
                // a normal draw accepted within the cut takes 1/P(|z| <= cut) tries: 1.5 at
                // cut = 1, 10^9 at cut = 1e-9; below cut = 1, a uniform draw over the cut
                // accepted with the normal's density (exp(-z^2/2) >= 0.6) gives the same
                // truncated normal in at most 1.7 tries
                SizeDistribution::Gaussian { mean, std, cut } if cut < 1.0 => loop {
                    let z = cut * (2.0 * rng.uniform() - 1.0);
                    if rng.uniform() <= (-0.5 * z * z).exp() {
                        break mean + std * z;
                    }
                },
                SizeDistribution::Gaussian { mean, std, cut } => loop {
                    let z = rng.normal();
                    if z.abs() <= cut {
                        break mean + std * z;
                    }
                },
                SizeDistribution::Uniform { min, max } => min + (max - min) * rng.uniform(),
            })
            .collect()
    }
}

fn pos(name: &str, v: f64) -> Result<()> {
    if v.is_finite() && v > 0.0 {
        Ok(())
    } else {
        Err(param(name, v, "a finite number > 0 (m)"))
    }
}

/// Non-overlapping random placement in [lo, hi] (random sequential addition, largest first),
/// keeping `margin` from the faces of bounded axes. Fails with a clear error when the box is
/// too full for loose placement.
pub fn random_loose(
    lo: Vec3,
    hi: Vec3,
    periodic: [bool; 3],
    radii: &[f64],
    rng: &mut Rng,
    max_tries: usize,
) -> Result<Vec<Vec3>> {
    let n = radii.len();
    for k in 0..3 {
        if !(lo.get(k).is_finite() && hi.get(k).is_finite() && hi.get(k) > lo.get(k)) {
            return Err(Error::Parameter {
                name: format!("box axis {k}"),
                value: format!("[{}, {}]", lo.get(k), hi.get(k)),
                allowed: "finite bounds with hi > lo (m)".into(),
            });
        }
    }
    if let Some(i) = radii.iter().position(|a| !(a.is_finite() && *a > 0.0)) {
        return Err(param(
            &format!("radii[{i}]"),
            radii[i],
            "a finite number > 0 (m)",
        ));
    }
    let a_max = radii.iter().cloned().fold(0.0, f64::max);
    let l = hi - lo;
    // placement cells of at least a diameter, and no more than a few per particle (a dilute
    // system in a big box must not allocate a huge empty grid)
    let max_cells = (8 * n).max(64) as f64;
    let mut cell = 2.0 * a_max;
    while (0..3)
        .map(|k| (l.get(k) / cell).floor().max(1.0))
        .product::<f64>()
        > max_cells
    {
        cell *= 1.25;
    }
    let dims: Vec<usize> = (0..3)
        .map(|k| ((l.get(k) / cell).floor() as usize).max(1))
        .collect();
    let csize: Vec<f64> = (0..3).map(|k| l.get(k) / dims[k] as f64).collect();
    let mut cells: Vec<Vec<usize>> = vec![Vec::new(); dims[0] * dims[1] * dims[2]];
    let mut order: Vec<usize> = (0..n).collect();
    order.sort_by(|&a, &b| radii[b].partial_cmp(&radii[a]).unwrap());
    let mut out = vec![Vec3::ZERO; n];
    let coord = |x: Vec3, k: usize| {
        (((x.get(k) - lo.get(k)) / csize[k]).floor() as isize).clamp(0, dims[k] as isize - 1)
    };
    let vol_s: f64 = radii
        .iter()
        .map(|a| 4.0 / 3.0 * std::f64::consts::PI * a * a * a)
        .sum();
    for (placed, &i) in order.iter().enumerate() {
        let a = radii[i];
        let mut ok = false;
        for _ in 0..max_tries {
            let mut x = Vec3::ZERO;
            for k in 0..3 {
                let m = if periodic[k] { 0.0 } else { a };
                if l.get(k) <= 2.0 * m {
                    return Err(param(
                        "box length",
                        l.get(k),
                        &format!("> the particle diameter {}", 2.0 * a),
                    ));
                }
                x.set(k, lo.get(k) + m + (l.get(k) - 2.0 * m) * rng.uniform());
            }
            let c = [coord(x, 0), coord(x, 1), coord(x, 2)];
            let mut clash = false;
            'search: for dz in -1..=1isize {
                for dy in -1..=1isize {
                    for dx in -1..=1isize {
                        let mut cc = [c[0] + dx, c[1] + dy, c[2] + dz];
                        let mut skip = false;
                        for k in 0..3 {
                            let d = dims[k] as isize;
                            if cc[k] < 0 || cc[k] >= d {
                                if periodic[k] {
                                    cc[k] = cc[k].rem_euclid(d);
                                } else {
                                    skip = true;
                                }
                            }
                        }
                        if skip {
                            continue;
                        }
                        let ci =
                            (cc[2] as usize * dims[1] + cc[1] as usize) * dims[0] + cc[0] as usize;
                        for &q in &cells[ci] {
                            let mut d = x - out[q];
                            for k in 0..3 {
                                if periodic[k] {
                                    let lk = l.get(k);
                                    d.set(k, d.get(k) - lk * (d.get(k) / lk).round());
                                }
                            }
                            let s = a + radii[q];
                            if d.norm2() < s * s {
                                clash = true;
                                break 'search;
                            }
                        }
                    }
                }
            }
            if !clash {
                out[i] = x;
                let ci = (c[2] as usize * dims[1] + c[1] as usize) * dims[0] + c[0] as usize;
                cells[ci].push(i);
                ok = true;
                break;
            }
        }
        if !ok {
            return Err(Error::Parameter {
                name: "solid fraction of the random loose packing".into(),
                value: format!("{:.3}", vol_s / (l.x * l.y * l.z)),
                allowed: format!(
                    "a fraction random placement reaches (about 0.3 or less; particle {placed} of {n} \
                     found no place in {max_tries} tries): use a bigger box, fewer particles or a lattice"
                ),
            });
        }
    }
    Ok(out)
}

/// Simple-cubic lattice of nx x ny x nz sites with spacing `spacing`, starting half a spacing
/// from `lo`.
pub fn cubic_lattice(lo: Vec3, n: [usize; 3], spacing: f64) -> Result<Vec<Vec3>> {
    if !lo.is_finite() {
        return Err(Error::Parameter {
            name: "lo".into(),
            value: format!("{:?}", lo.to_array()),
            allowed: "finite (m)".into(),
        });
    }
    if !(spacing.is_finite() && spacing > 0.0) {
        return Err(param("spacing", spacing, "a finite number > 0 (m)"));
    }
    let sites = n[0]
        .checked_mul(n[1])
        .and_then(|x| x.checked_mul(n[2]))
        .filter(|&x| x <= MAX_GENERATED);
    let Some(sites) = sites else {
        return Err(Error::Parameter {
            name: "n".into(),
            value: format!("{n:?}"),
            allowed: format!("at most {MAX_GENERATED} sites in all"),
        });
    };
    let mut out = Vec::with_capacity(sites);
    for z in 0..n[2] {
        for y in 0..n[1] {
            for x in 0..n[0] {
                out.push(lo + Vec3::new(x as f64 + 0.5, y as f64 + 0.5, z as f64 + 0.5) * spacing);
            }
        }
    }
    Ok(out)
}

/// The most particles a generator makes at once (2^30: 24 GB of positions), so that a typo
/// is an error, not an allocation that aborts the process.
pub const MAX_GENERATED: usize = 1 << 30;
