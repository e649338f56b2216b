//! Thin PyO3 bindings of sinterdem-core. Arrays cross the boundary as native-endian bytes that
//! the Python layer views with numpy (this keeps the extension abi3 and free of a numpy ABI
//! dependency). Core errors map onto the exception hierarchy defined in `sinterdem.errors`;
//! long calls release the GIL; no panic crosses into Python (each entry point catches unwinds).
use pyo3::exceptions::PyRuntimeError;
use pyo3::prelude::*;
use pyo3::types::{PyBytes, PyDict};
use sinterdem_core::boundary::{Displacement, Servo, WallMotion, WallShape};
use sinterdem_core::contact::{
    luding, normal_force, sphere_sphere, ContactGeometry, ContactHistory, NormalState,
    RelativeMotion,
};
use sinterdem_core::healing::{heal, HealSelector};
use sinterdem_core::io::restart;
use sinterdem_core::material::{ContactParams, CoulombLimit, Material};
use sinterdem_core::packing::{self, SizeDistribution};
use sinterdem_core::rng::Rng;
use sinterdem_core::{measure, Error, Simulation, Vec3};
use std::panic::{catch_unwind, AssertUnwindSafe};

// ---------------------------------------------------------------- errors

fn raise(py: Python<'_>, class: &str, msg: String) -> PyErr {
    match py.import("sinterdem.errors").and_then(|m| m.getattr(class)) {
        Ok(cls) => PyErr::from_type(cls.cast_into().expect("exception class"), msg),
        Err(_) => PyRuntimeError::new_err(msg),
    }
}

fn to_py(py: Python<'_>, e: Error) -> PyErr {
    let class = match &e {
        Error::Parameter { .. } => "ParameterError",
        Error::TimeStep { .. }
        | Error::TimeStepDamping { .. }
        | Error::TimeStepBackground { .. } => "TimeStepError",
        Error::Unstable { .. } => "UnstableError",
        Error::Restart(_) => "RestartError",
        Error::State(_) => "StateError",
    };
    raise(py, class, e.to_string())
}

/// Runs `f`, turning a core error into the named Python exception and a panic into
/// `sinterdem.errors.InternalError` instead of aborting the interpreter.
fn guard<T>(py: Python<'_>, f: impl FnOnce() -> Result<T, Error>) -> PyResult<T> {
    match catch_unwind(AssertUnwindSafe(f)) {
        Ok(Ok(v)) => Ok(v),
        Ok(Err(e)) => Err(to_py(py, e)),
        Err(p) => {
            let msg = p
                .downcast_ref::<String>()
                .cloned()
                .or_else(|| p.downcast_ref::<&str>().map(|s| s.to_string()))
                .unwrap_or_else(|| "unknown panic".into());
            Err(raise(
                py,
                "InternalError",
                format!("internal error in the core (please report): {msg}"),
            ))
        }
    }
}

/// A wall's motion from its kind and up to five numbers (`set_wall_motion`), checked.
fn wall_motion_of(kind: &str, p: [f64; 5]) -> Result<WallMotion, Error> {
    let [a, b, c, d, e] = p;
    let m = match kind {
        "fixed" => WallMotion::Fixed,
        "linear" => WallMotion::Prescribed(Displacement::Linear { velocity: a }),
        "cosine" => WallMotion::Prescribed(Displacement::CosineRamp {
            amplitude: a,
            period: b,
        }),
        "servo" => WallMotion::Servo(Servo {
            target: a,
            start: b,
            ramp_time: c,
            gain: d,
            max_speed: e,
        }),
        _ => {
            return Err(Error::Parameter {
                name: "motion".into(),
                value: kind.into(),
                allowed: "'fixed', 'linear', 'cosine' or 'servo'".into(),
            })
        }
    };
    m.validate()?;
    Ok(m)
}

fn check_area(area: Option<f64>) -> Result<(), Error> {
    match area {
        Some(a) if !(a.is_finite() && a > 0.0) => Err(Error::Parameter {
            name: "area".into(),
            value: format!("{a}"),
            allowed: "> 0 (m^2) or None".into(),
        }),
        _ => Ok(()),
    }
}

fn state_err(msg: String) -> Error {
    Error::State(msg)
}

// ---------------------------------------------------------------- arrays as bytes

fn f64s(b: &[u8], what: &str) -> Result<Vec<f64>, Error> {
    if !b.len().is_multiple_of(8) {
        return Err(state_err(format!(
            "{what}: byte length {} is not a multiple of 8",
            b.len()
        )));
    }
    Ok(b.chunks_exact(8)
        .map(|c| f64::from_ne_bytes(c.try_into().unwrap()))
        .collect())
}

fn vec3s(b: &[u8], what: &str) -> Result<Vec<Vec3>, Error> {
    let v = f64s(b, what)?;
    if !v.len().is_multiple_of(3) {
        return Err(state_err(format!("{what}: expected an (N, 3) array")));
    }
    Ok(v.chunks_exact(3)
        .map(|c| Vec3::new(c[0], c[1], c[2]))
        .collect())
}

fn u32s(b: &[u8], what: &str) -> Result<Vec<u32>, Error> {
    if !b.len().is_multiple_of(4) {
        return Err(state_err(format!(
            "{what}: byte length is not a multiple of 4"
        )));
    }
    Ok(b.chunks_exact(4)
        .map(|c| u32::from_ne_bytes(c.try_into().unwrap()))
        .collect())
}

fn bytes_f64<'py>(py: Python<'py>, v: &[f64]) -> Bound<'py, PyBytes> {
    let mut out = Vec::with_capacity(v.len() * 8);
    v.iter()
        .for_each(|x| out.extend_from_slice(&x.to_ne_bytes()));
    PyBytes::new(py, &out)
}

fn bytes_vec3<'py>(py: Python<'py>, v: &[Vec3]) -> Bound<'py, PyBytes> {
    let mut out = Vec::with_capacity(v.len() * 24);
    for x in v {
        for c in [x.x, x.y, x.z] {
            out.extend_from_slice(&c.to_ne_bytes());
        }
    }
    PyBytes::new(py, &out)
}

fn bytes_u64<'py>(py: Python<'py>, v: &[u64]) -> Bound<'py, PyBytes> {
    let mut out = Vec::with_capacity(v.len() * 8);
    v.iter()
        .for_each(|x| out.extend_from_slice(&x.to_ne_bytes()));
    PyBytes::new(py, &out)
}

fn bytes_u32<'py>(py: Python<'py>, v: &[u32]) -> Bound<'py, PyBytes> {
    let mut out = Vec::with_capacity(v.len() * 4);
    v.iter()
        .for_each(|x| out.extend_from_slice(&x.to_ne_bytes()));
    PyBytes::new(py, &out)
}

// ---------------------------------------------------------------- materials

const MATERIAL_KEYS: [&str; 18] = [
    "k1", "k2", "kc", "phi_f", "k_s", "k_r", "k_o", "mu_s", "mu_d", "mu_r", "mu_o", "gamma_n",
    "gamma_t", "gamma_r", "gamma_o", "gamma_b", "gamma_br", "density",
];

fn material(d: &Bound<'_, PyDict>) -> PyResult<Result<Material, Error>> {
    let mut m = Material::default();
    for (k, v) in d.iter() {
        let key: String = k.extract()?;
        if key == "coulomb" {
            let s: String = v.extract()?;
            m.coulomb = match s.as_str() {
                "adhesive_limit" => CoulombLimit::FromAdhesiveLimit,
                "abs_normal_force" => CoulombLimit::AbsNormalForce,
                _ => {
                    return Ok(Err(Error::Parameter {
                        name: "coulomb".into(),
                        value: s,
                        allowed: "'adhesive_limit' or 'abs_normal_force'".into(),
                    }))
                }
            };
            continue;
        }
        let x: f64 = v.extract()?;
        let slot = match key.as_str() {
            "k1" => &mut m.k1,
            "k2" => &mut m.k2,
            "kc" => &mut m.kc,
            "phi_f" => &mut m.phi_f,
            "k_s" => &mut m.k_s,
            "k_r" => &mut m.k_r,
            "k_o" => &mut m.k_o,
            "mu_s" => &mut m.mu_s,
            "mu_d" => &mut m.mu_d,
            "mu_r" => &mut m.mu_r,
            "mu_o" => &mut m.mu_o,
            "gamma_n" => &mut m.gamma_n,
            "gamma_t" => &mut m.gamma_t,
            "gamma_r" => &mut m.gamma_r,
            "gamma_o" => &mut m.gamma_o,
            "gamma_b" => &mut m.gamma_b,
            "gamma_br" => &mut m.gamma_br,
            "density" => &mut m.density,
            _ => {
                return Ok(Err(Error::Parameter {
                    name: key,
                    value: format!("{x}"),
                    allowed: format!(
                        "a known material key: {}, coulomb",
                        MATERIAL_KEYS.join(", ")
                    ),
                }))
            }
        };
        *slot = x;
    }
    Ok(m.validate().map(|_| m))
}

fn material_dict<'py>(py: Python<'py>, m: &Material) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    let vals = [
        m.k1, m.k2, m.kc, m.phi_f, m.k_s, m.k_r, m.k_o, m.mu_s, m.mu_d, m.mu_r, m.mu_o, m.gamma_n,
        m.gamma_t, m.gamma_r, m.gamma_o, m.gamma_b, m.gamma_br, m.density,
    ];
    for (k, v) in MATERIAL_KEYS.iter().zip(vals) {
        d.set_item(k, v)?;
    }
    d.set_item(
        "coulomb",
        match m.coulomb {
            CoulombLimit::FromAdhesiveLimit => "adhesive_limit",
            CoulombLimit::AbsNormalForce => "abs_normal_force",
        },
    )?;
    Ok(d)
}

/// Validates a material given as a dict; raises ParameterError naming the bad key.
#[pyfunction]
fn validate_material(py: Python<'_>, d: &Bound<'_, PyDict>) -> PyResult<()> {
    let r = material(d)?;
    guard(py, || r.map(|_| ()))
}

/// Contact duration t_c of a pair of masses (m2 = None: a wall), s.
#[pyfunction]
#[pyo3(signature = (k2, gamma_n, m1, m2=None))]
fn contact_duration(k2: f64, gamma_n: f64, m1: f64, m2: Option<f64>) -> f64 {
    sinterdem_core::sim::contact_duration_of(k2, gamma_n, m2.map_or(m1, |m2| m1 * m2 / (m1 + m2)))
}

// ---------------------------------------------------------------- contact probes

fn d_star(r1: f64, r2: Option<f64>) -> Result<f64, Error> {
    if !(r1.is_finite() && r1 > 0.0) {
        return Err(Error::Parameter {
            name: "r1".into(),
            value: format!("{r1}"),
            allowed: "> 0 (m)".into(),
        });
    }
    match r2 {
        None => Ok(2.0 * r1),
        Some(r2) if r2.is_finite() && r2 > 0.0 => Ok(2.0 * r1 * r2 / (r1 + r2)),
        Some(r2) => Err(Error::Parameter {
            name: "r2".into(),
            value: format!("{r2}"),
            allowed: "> 0 (m) or None (a wall)".into(),
        }),
    }
}

type Bytes4<'py> = (
    Bound<'py, PyBytes>,
    Bound<'py, PyBytes>,
    Bound<'py, PyBytes>,
    Bound<'py, PyBytes>,
);

/// Quasi-static normal force along prescribed overlaps: returns bytes of (force, delta_max,
/// delta_0, k*), each of length len(overlaps). Overlap <= 0 ends the contact and its history.
#[pyfunction]
#[pyo3(signature = (material_dict, overlaps, r1, r2=None))]
fn normal_path<'py>(
    py: Python<'py>,
    material_dict: &Bound<'py, PyDict>,
    overlaps: &[u8],
    r1: f64,
    r2: Option<f64>,
) -> PyResult<Bytes4<'py>> {
    let m = material(material_dict)?;
    let (f, dm, d0, k) = guard(py, || {
        let m = m?;
        let ds = f64s(overlaps, "overlaps")?;
        let ds_ = d_star(r1, r2)?;
        let p = ContactParams::from(&m);
        let mut h = NormalState {
            delta_max: 0.0,
            kc: p.kc,
        };
        let mut out = (vec![], vec![], vec![], vec![]);
        for (i, &d) in ds.iter().enumerate() {
            if !d.is_finite() {
                return Err(Error::Parameter {
                    name: format!("overlaps[{i}]"),
                    value: format!("{d}"),
                    allowed: "finite (m)".into(),
                });
            }
            if d <= 0.0 {
                h = NormalState {
                    delta_max: 0.0,
                    kc: p.kc,
                };
                out.0.push(0.0);
                out.1.push(0.0);
                out.2.push(0.0);
                out.3.push(f64::NAN);
                continue;
            }
            let o = normal_force(&p, d, 1.0 / ds_, &mut h);
            out.0.push(o.f_hys);
            out.1.push(h.delta_max);
            out.2.push(o.delta_0);
            out.3.push(o.k);
        }
        Ok(out)
    })?;
    Ok((
        bytes_f64(py, &f),
        bytes_f64(py, &dm),
        bytes_f64(py, &d0),
        bytes_f64(py, &k),
    ))
}

/// Tangential force vectors for prescribed tangential displacements (N, 3) at a fixed overlap
/// (normal along +z), quasi-static (viscous terms off). The overlap is loaded on the virgin
/// branch first.
#[pyfunction]
#[pyo3(signature = (material_dict, overlap, displacements, r1, r2=None))]
fn tangential_path<'py>(
    py: Python<'py>,
    material_dict: &Bound<'py, PyDict>,
    overlap: f64,
    displacements: &[u8],
    r1: f64,
    r2: Option<f64>,
) -> PyResult<Bound<'py, PyBytes>> {
    let m = material(material_dict)?;
    let out = guard(py, || {
        let mut m = m?;
        if !(overlap.is_finite() && overlap > 0.0) {
            return Err(Error::Parameter {
                name: "overlap".into(),
                value: format!("{overlap}"),
                allowed: "> 0 (m)".into(),
            });
        }
        let ds_ = d_star(r1, r2)?;
        m.gamma_n = 0.0;
        m.gamma_t = 0.0;
        m.gamma_r = 0.0;
        m.gamma_o = 0.0;
        let p = ContactParams::from(&m);
        let xs = vec3s(displacements, "displacements")?;
        let n = Vec3::new(0.0, 0.0, 1.0);
        let (l_i, l_j) = match r2 {
            None => (r1 - overlap / 2.0, 0.0),
            Some(r2) => (r1 - overlap / 2.0, r2 - overlap / 2.0),
        };
        let g = ContactGeometry::new(n, overlap, ds_, l_i, l_j);
        let mut h = ContactHistory::fresh(p.kc);
        let mut prev = Vec3::ZERO;
        let mut out = Vec::with_capacity(xs.len());
        for x in xs {
            // a unit time step: the velocity is the displacement increment
            let dx = x - prev;
            let v_t = dx - n * dx.dot(n);
            prev = x;
            // a unit time step: the spring advances by the increment, then gives the force
            let mo = RelativeMotion {
                v_i: v_t,
                ..Default::default()
            };
            out.push(luding(&g, &mo, &p, &mut h, 1.0).f_t);
        }
        Ok(out)
    })?;
    Ok(bytes_vec3(py, &out))
}

// ---------------------------------------------------------------- packings

fn distribution(kind: &str, a: f64, b: f64, c: f64) -> Result<SizeDistribution, Error> {
    let d = match kind {
        "monodisperse" => SizeDistribution::Monodisperse { radius: a },
        "gaussian" => SizeDistribution::Gaussian {
            mean: a,
            std: b,
            cut: c,
        },
        "uniform" => SizeDistribution::Uniform { min: a, max: b },
        _ => {
            return Err(Error::Parameter {
                name: "distribution".into(),
                value: kind.into(),
                allowed: "'monodisperse', 'gaussian' or 'uniform'".into(),
            })
        }
    };
    d.validate()?;
    Ok(d)
}

/// Radii drawn by number from a distribution (seeded).
#[pyfunction]
#[pyo3(signature = (kind, n, a, b=0.0, c=3.0, seed=0))]
fn sample_radii<'py>(
    py: Python<'py>,
    kind: &str,
    n: usize,
    a: f64,
    b: f64,
    c: f64,
    seed: u64,
) -> PyResult<Bound<'py, PyBytes>> {
    let v = guard(py, || {
        let d = distribution(kind, a, b, c)?;
        if n > packing::MAX_GENERATED {
            return Err(Error::Parameter {
                name: "n".into(),
                value: n.to_string(),
                allowed: format!("at most {} radii", packing::MAX_GENERATED),
            });
        }
        Ok(d.sample(&mut Rng::new(seed), n))
    })?;
    Ok(bytes_f64(py, &v))
}

/// Random loose (non-overlapping) placement of the given radii in a box.
#[pyfunction]
#[pyo3(signature = (lo, hi, periodic, radii, seed=0, max_tries=10000))]
fn random_loose<'py>(
    py: Python<'py>,
    lo: [f64; 3],
    hi: [f64; 3],
    periodic: [bool; 3],
    radii: &[u8],
    seed: u64,
    max_tries: usize,
) -> PyResult<Bound<'py, PyBytes>> {
    let radii = guard(py, || f64s(radii, "radii"))?;
    let out = py.detach(|| {
        catch_unwind(AssertUnwindSafe(|| {
            packing::random_loose(
                Vec3::from_array(lo),
                Vec3::from_array(hi),
                periodic,
                &radii,
                &mut Rng::new(seed),
                max_tries,
            )
        }))
    });
    let out = match out {
        Ok(r) => guard(py, || r)?,
        Err(_) => {
            return Err(raise(
                py,
                "InternalError",
                "internal error in random_loose".into(),
            ))
        }
    };
    Ok(bytes_vec3(py, &out))
}

#[pyfunction]
fn cubic_lattice<'py>(
    py: Python<'py>,
    lo: [f64; 3],
    n: [usize; 3],
    spacing: f64,
) -> PyResult<Bound<'py, PyBytes>> {
    let v = guard(py, || {
        packing::cubic_lattice(Vec3::from_array(lo), n, spacing)
    })?;
    Ok(bytes_vec3(py, &v))
}

// ---------------------------------------------------------------- the simulation

#[pyclass(name = "CoreSimulation", module = "sinterdem._core")]
struct PySim {
    sim: Simulation,
}

#[pymethods]
impl PySim {
    #[new]
    #[pyo3(signature = (lo, hi, periodic, dt, seed=0))]
    fn new(
        py: Python<'_>,
        lo: [f64; 3],
        hi: [f64; 3],
        periodic: [bool; 3],
        dt: f64,
        seed: u64,
    ) -> PyResult<Self> {
        let sim = guard(py, || {
            Simulation::new(
                Vec3::from_array(lo),
                Vec3::from_array(hi),
                periodic,
                dt,
                seed,
            )
        })?;
        Ok(PySim { sim })
    }

    fn add_species(&mut self, py: Python<'_>, m: &Bound<'_, PyDict>) -> PyResult<usize> {
        let m = material(m)?;
        guard(py, || self.sim.add_species(m?))
    }

    fn set_species_material(
        &mut self,
        py: Python<'_>,
        s: usize,
        m: &Bound<'_, PyDict>,
    ) -> PyResult<()> {
        let m = material(m)?;
        guard(py, || self.sim.set_species_material(s, m?))
    }

    fn set_pair_material(
        &mut self,
        py: Python<'_>,
        a: usize,
        b: usize,
        m: &Bound<'_, PyDict>,
    ) -> PyResult<()> {
        let m = material(m)?;
        guard(py, || self.sim.set_pair_material(a, b, m?))
    }

    fn pair_material<'py>(
        &self,
        py: Python<'py>,
        a: usize,
        b: usize,
    ) -> PyResult<Bound<'py, PyDict>> {
        let s = self.sim.species.len();
        let m = guard(py, || {
            if a >= s || b >= s {
                return Err(state_err(format!("species pair ({a}, {b}) out of range")));
            }
            Ok(self.sim.pair_material[a * s + b])
        })?;
        material_dict(py, &m)
    }

    fn species_material<'py>(&self, py: Python<'py>, s: usize) -> PyResult<Bound<'py, PyDict>> {
        let m = guard(py, || {
            self.sim
                .species
                .get(s)
                .copied()
                .ok_or_else(|| state_err(format!("species {s} out of range")))
        })?;
        material_dict(py, &m)
    }

    fn n_species(&self) -> usize {
        self.sim.species.len()
    }

    /// A plane; its motion as in `set_wall_motion`. Everything is checked before the wall is
    /// made, so a refusal leaves no wall behind.
    /// `motion`: a kind and its numbers, as `set_wall_motion` takes them.
    #[pyo3(signature = (normal, point, m, motion=("fixed".to_string(), [0.0; 5]), area=None))]
    fn add_wall(
        &mut self,
        py: Python<'_>,
        normal: [f64; 3],
        point: [f64; 3],
        m: &Bound<'_, PyDict>,
        motion: (String, [f64; 5]),
        area: Option<f64>,
    ) -> PyResult<usize> {
        let m = material(m)?;
        guard(py, || {
            let motion = wall_motion_of(&motion.0, motion.1)?;
            check_area(area)?;
            let w = self.sim.add_wall(
                Vec3::from_array(normal),
                Vec3::from_array(point),
                motion,
                m?,
            )?;
            self.sim.walls[w].area = area;
            Ok(w)
        })
    }

    /// A cylinder (`Simulation::add_cylinder`), with its motion, spin and area, all checked
    /// before it is made.
    #[pyo3(signature = (axis, point, radius, inside, m, motion=("fixed".to_string(), [0.0; 5]), spin=0.0, area=None))]
    #[allow(clippy::too_many_arguments)]
    fn add_cylinder(
        &mut self,
        py: Python<'_>,
        axis: usize,
        point: [f64; 3],
        radius: f64,
        inside: bool,
        m: &Bound<'_, PyDict>,
        motion: (String, [f64; 5]),
        spin: f64,
        area: Option<f64>,
    ) -> PyResult<usize> {
        let m = material(m)?;
        guard(py, || {
            let motion = wall_motion_of(&motion.0, motion.1)?;
            check_area(area)?;
            if !spin.is_finite() {
                return Err(Error::Parameter {
                    name: "spin".into(),
                    value: format!("{spin}"),
                    allowed: "finite (rad/s)".into(),
                });
            }
            let w =
                self.sim
                    .add_cylinder(axis, Vec3::from_array(point), radius, inside, motion, m?)?;
            self.sim.set_wall_spin(w, spin)?;
            self.sim.walls[w].area = area;
            Ok(w)
        })
    }

    /// The sample's bounds along an axis: the two planes normal to it, else the box.
    fn sample_bounds(&self, py: Python<'_>, axis: usize) -> PyResult<(f64, f64)> {
        guard(py, || {
            if axis > 2 {
                return Err(state_err(format!("axis {axis} out of range")));
            }
            Ok(self.sim.sample_bounds(axis))
        })
    }

    fn set_wall_spin(&mut self, py: Python<'_>, w: usize, spin: f64) -> PyResult<()> {
        guard(py, || self.sim.set_wall_spin(w, spin))
    }

    /// (shape "plane" or "cylinder", radius now (0 for a plane), inside, spin, the particles'
    /// force on it along its outward normal, their torque on it about its axis) of wall w.
    fn wall_shape(&self, py: Python<'_>, w: usize) -> PyResult<(String, f64, bool, f64, f64, f64)> {
        guard(py, || {
            let wall = self
                .sim
                .walls
                .get(w)
                .ok_or_else(|| state_err(format!("wall {w} out of range")))?;
            Ok(match wall.shape {
                WallShape::Plane => ("plane".into(), 0.0, false, 0.0, wall.pressing_force(), 0.0),
                WallShape::Cylinder { inside, spin, .. } => (
                    "cylinder".into(),
                    wall.radius().unwrap_or(0.0),
                    inside,
                    spin,
                    wall.pressing_force(),
                    wall.torque,
                ),
            })
        })
    }

    fn set_wall_material(
        &mut self,
        py: Python<'_>,
        w: usize,
        s: usize,
        m: &Bound<'_, PyDict>,
    ) -> PyResult<()> {
        let m = material(m)?;
        guard(py, || self.sim.set_wall_material(w, s, m?))
    }

    fn wall_material<'py>(
        &self,
        py: Python<'py>,
        w: usize,
        s: usize,
    ) -> PyResult<Bound<'py, PyDict>> {
        let m = guard(py, || {
            let wall = self
                .sim
                .walls
                .get(w)
                .ok_or_else(|| state_err(format!("wall {w} out of range")))?;
            self.sim.wall_material[wall.material_row]
                .get(s)
                .copied()
                .ok_or_else(|| state_err(format!("species {s} out of range")))
        })?;
        material_dict(py, &m)
    }

    /// kind: "fixed", "linear" (a = velocity), "cosine" (a = amplitude, b = period),
    /// "servo" (a = target, b = start, c = ramp_time, d = gain, e = max_speed).
    #[pyo3(signature = (w, kind, a=0.0, b=0.0, c=0.0, d=0.0, e=0.0))]
    #[allow(clippy::too_many_arguments)]
    fn set_wall_motion(
        &mut self,
        py: Python<'_>,
        w: usize,
        kind: &str,
        a: f64,
        b: f64,
        c: f64,
        d: f64,
        e: f64,
    ) -> PyResult<()> {
        guard(py, || {
            let m = wall_motion_of(kind, [a, b, c, d, e])?;
            self.sim.set_wall_motion(w, m)
        })
    }

    fn wall_motion(&self, py: Python<'_>, w: usize) -> PyResult<(String, Vec<f64>)> {
        let wall = guard(py, || {
            self.sim
                .walls
                .get(w)
                .cloned()
                .ok_or_else(|| state_err(format!("wall {w} out of range")))
        })?;
        Ok(match wall.motion {
            WallMotion::Fixed => ("fixed".into(), vec![]),
            WallMotion::Prescribed(Displacement::Linear { velocity }) => {
                ("linear".into(), vec![velocity])
            }
            WallMotion::Prescribed(Displacement::CosineRamp { amplitude, period }) => {
                ("cosine".into(), vec![amplitude, period])
            }
            WallMotion::Servo(s) => (
                "servo".into(),
                vec![s.target, s.start, s.ramp_time, s.gain, s.max_speed],
            ),
        })
    }

    #[pyo3(signature = (w, area=None))]
    fn set_wall_area(&mut self, py: Python<'_>, w: usize, area: Option<f64>) -> PyResult<()> {
        guard(py, || {
            check_area(area)?;
            let wall = self
                .sim
                .walls
                .get_mut(w)
                .ok_or_else(|| state_err(format!("wall {w} out of range")))?;
            wall.area = area;
            Ok(())
        })
    }

    fn n_walls(&self) -> usize {
        self.sim.walls.len()
    }

    /// (normal, point, offset, speed, force on the wall, work, area) of wall w.
    #[allow(clippy::type_complexity)]
    fn wall_state(
        &self,
        py: Python<'_>,
        w: usize,
    ) -> PyResult<([f64; 3], [f64; 3], f64, f64, [f64; 3], f64, f64)> {
        guard(py, || {
            let wall = self
                .sim
                .walls
                .get(w)
                .ok_or_else(|| state_err(format!("wall {w} out of range")))?;
            Ok((
                wall.normal.to_array(),
                wall.point().to_array(),
                wall.offset,
                wall.speed,
                wall.force.to_array(),
                wall.work,
                self.sim.wall_area(w),
            ))
        })
    }

    /// Corners of wall w's plane within the sample, counter-clockwise about its normal.
    fn wall_polygon(&self, py: Python<'_>, w: usize) -> PyResult<Vec<[f64; 3]>> {
        guard(py, || {
            if w >= self.sim.walls.len() {
                return Err(state_err(format!("wall {w} out of range")));
            }
            Ok(self
                .sim
                .wall_polygon(w)
                .into_iter()
                .map(|p| p.to_array())
                .collect())
        })
    }

    #[pyo3(signature = (pos, radius, species, vel=None))]
    fn add_particles(
        &mut self,
        py: Python<'_>,
        pos: &[u8],
        radius: &[u8],
        species: &[u8],
        vel: Option<&[u8]>,
    ) -> PyResult<Vec<u64>> {
        guard(py, || {
            let pos = vec3s(pos, "positions")?;
            let radius = f64s(radius, "radii")?;
            let species = u32s(species, "species")?;
            let vel = vel.map(|v| vec3s(v, "velocities")).transpose()?;
            self.sim
                .add_particles(&pos, &radius, &species, vel.as_deref())
        })
    }

    fn remove_particles(&mut self, py: Python<'_>, ids: Vec<u64>) -> PyResult<usize> {
        guard(py, || self.sim.remove_particles(&ids))
    }
    fn set_frozen(&mut self, py: Python<'_>, ids: Vec<u64>, frozen: bool) -> PyResult<usize> {
        guard(py, || self.sim.set_frozen(&ids, frozen))
    }
    /// Freezes these particles at the given velocities and spins (one per id, flat float64).
    fn set_frozen_motion(
        &mut self,
        py: Python<'_>,
        ids: Vec<u64>,
        vel: &[u8],
        omega: &[u8],
    ) -> PyResult<usize> {
        guard(py, || {
            let (v, w) = (vec3s(vel, "velocity")?, vec3s(omega, "spin")?);
            self.sim.set_frozen_motion(&ids, &v, &w)
        })
    }
    /// Work done on the rest by the drives of moving frozen particles, J.
    fn drive_work(&self) -> f64 {
        self.sim.drive_work
    }
    /// Sets these particles' external forces and torques (one per id, flat float64).
    fn set_external_force(
        &mut self,
        py: Python<'_>,
        ids: Vec<u64>,
        force: &[u8],
        torque: &[u8],
    ) -> PyResult<usize> {
        guard(py, || {
            let (f, t) = (vec3s(force, "force")?, vec3s(torque, "torque")?);
            self.sim.set_external_force(&ids, &f, &t)
        })
    }
    /// (external forces, external torques) in the storage order, flat float64 (zeros where
    /// none is set).
    fn external_forces<'py>(&self, py: Python<'py>) -> (Bound<'py, PyBytes>, Bound<'py, PyBytes>) {
        let p = &self.sim.particles;
        if p.has_external_forces() {
            (bytes_vec3(py, &p.ext_force), bytes_vec3(py, &p.ext_torque))
        } else {
            let zero = vec![Vec3::ZERO; p.len()];
            (bytes_vec3(py, &zero), bytes_vec3(py, &zero))
        }
    }
    /// Work done by the external forces and torques, J.
    fn external_force_work(&self) -> f64 {
        self.sim.external_force_work
    }
    /// Deforms the periodic box at these true strain rates (1/s), from the next step on.
    fn set_strain_rate(&mut self, py: Python<'_>, rate: [f64; 3]) -> PyResult<()> {
        guard(py, || self.sim.set_strain_rate(Vec3::from_array(rate)))
    }
    /// The box's true strain rate per axis, 1/s.
    fn strain_rate(&self) -> [f64; 3] {
        self.sim.strain_rate().to_array()
    }
    /// Shears the periodic box at these rates (dv_x/dy, dv_x/dz, dv_y/dz), 1/s, from the next
    /// step on.
    fn set_shear_rate(&mut self, py: Python<'_>, rate: [f64; 3]) -> PyResult<()> {
        guard(py, || self.sim.set_shear_rate(rate))
    }
    /// The box's shear rates (dv_x/dy, dv_x/dz, dv_y/dz), 1/s.
    fn shear_rate(&self) -> [f64; 3] {
        self.sim.shear_rate()
    }
    /// The cell's tilt factors (xy, xz, yz), m.
    fn tilt(&self) -> [f64; 3] {
        self.sim.domain.tilt
    }
    /// The shear rates' time integrals since the start, (xy, xz, yz).
    fn shear_strain(&self) -> [f64; 3] {
        self.sim.shear_strain
    }
    /// Work done on the particles by the box's deformation, J.
    fn box_work(&self) -> f64 {
        self.sim.box_work
    }
    /// One byte per particle, 1 where it is frozen.
    fn frozen<'py>(&self, py: Python<'py>) -> Bound<'py, PyBytes> {
        let flags: Vec<u8> = self.sim.particles.frozen.iter().map(|&f| f as u8).collect();
        PyBytes::new(py, &flags)
    }

    fn n(&self) -> usize {
        self.sim.particles.len()
    }

    /// Advances `steps` steps with the GIL released. `check_every` > 0 returns early (between
    /// steps) when Python signals are pending, so Ctrl-C finishes the current step cleanly.
    #[pyo3(signature = (steps, check_every=0))]
    fn run(&mut self, py: Python<'_>, steps: u64, check_every: u64) -> PyResult<u64> {
        let sim = &mut self.sim;
        let mut done = 0u64;
        let mut remaining = steps;
        let chunk = if check_every == 0 {
            steps.max(1)
        } else {
            check_every
        };
        while remaining > 0 {
            let now = remaining.min(chunk);
            let r = py.detach(|| catch_unwind(AssertUnwindSafe(|| sim.run(now))));
            match r {
                Ok(Ok(())) => {}
                Ok(Err(e)) => return Err(to_py(py, e)),
                Err(_) => {
                    return Err(raise(
                        py,
                        "InternalError",
                        "internal error in the core during run (please report)".into(),
                    ))
                }
            }
            done += now;
            remaining -= now;
            if check_every > 0 {
                // a pending signal (Ctrl-C) raises here, after whole steps only, so the state
                // stays consistent for the restart the caller writes
                py.check_signals()?;
            }
        }
        Ok(done)
    }

    /// Brings the neighbour list and forces up to date without advancing time.
    fn prepare(&mut self, py: Python<'_>) -> PyResult<()> {
        guard(py, || self.sim.prepare())
    }

    fn check_time_step(&self, py: Python<'_>) -> PyResult<()> {
        guard(py, || self.sim.check_time_step())
    }

    fn contact_duration(&self) -> f64 {
        self.sim.contact_duration()
    }

    // ----- state arrays
    fn positions<'py>(&self, py: Python<'py>) -> Bound<'py, PyBytes> {
        let d = &self.sim.domain;
        let wrapped: Vec<Vec3> = self.sim.particles.pos.iter().map(|&p| d.wrap(p)).collect();
        bytes_vec3(py, &wrapped)
    }
    fn velocities<'py>(&self, py: Python<'py>) -> Bound<'py, PyBytes> {
        bytes_vec3(py, &self.sim.particles.vel)
    }
    fn angular_velocities<'py>(&self, py: Python<'py>) -> Bound<'py, PyBytes> {
        bytes_vec3(py, &self.sim.particles.omega)
    }
    fn forces<'py>(&self, py: Python<'py>) -> Bound<'py, PyBytes> {
        bytes_vec3(py, &self.sim.particles.force)
    }
    fn torques<'py>(&self, py: Python<'py>) -> Bound<'py, PyBytes> {
        bytes_vec3(py, &self.sim.particles.torque)
    }
    fn radii<'py>(&self, py: Python<'py>) -> Bound<'py, PyBytes> {
        bytes_f64(py, &self.sim.particles.radius)
    }
    fn masses<'py>(&self, py: Python<'py>) -> Bound<'py, PyBytes> {
        bytes_f64(py, &self.sim.particles.mass)
    }
    fn ids<'py>(&self, py: Python<'py>) -> Bound<'py, PyBytes> {
        bytes_u64(py, &self.sim.particles.id)
    }
    fn species<'py>(&self, py: Python<'py>) -> Bound<'py, PyBytes> {
        bytes_u32(py, &self.sim.particles.species)
    }
    /// Periodic image flags (3 x i32 per particle, as u32 bits).
    fn images<'py>(&self, py: Python<'py>) -> Bound<'py, PyBytes> {
        let flat: Vec<u32> = self
            .sim
            .particles
            .image
            .iter()
            .flatten()
            .map(|&c| c as u32)
            .collect();
        bytes_u32(py, &flat)
    }

    fn set_velocities(&mut self, py: Python<'_>, v: &[u8]) -> PyResult<()> {
        guard(py, || {
            let v = vec3s(v, "velocities")?;
            frozen_kept(&self.sim, &v, &self.sim.particles.vel, "velocities")?;
            if set_checked(&mut self.sim.particles.vel, v, "velocities")? {
                self.sim.invalidate_forces();
            }
            Ok(())
        })
    }
    fn set_angular_velocities(&mut self, py: Python<'_>, v: &[u8]) -> PyResult<()> {
        guard(py, || {
            let v = vec3s(v, "angular velocities")?;
            frozen_kept(
                &self.sim,
                &v,
                &self.sim.particles.omega,
                "angular velocities",
            )?;
            if set_checked(&mut self.sim.particles.omega, v, "angular velocities")? {
                self.sim.invalidate_forces();
            }
            Ok(())
        })
    }
    fn set_positions(&mut self, py: Python<'_>, v: &[u8]) -> PyResult<()> {
        guard(py, || {
            let v = vec3s(v, "positions")?;
            self.sim.set_positions(&v)
        })
    }
    fn set_radii(&mut self, py: Python<'_>, v: &[u8]) -> PyResult<()> {
        guard(py, || self.sim.set_radii(&f64s(v, "radii")?))
    }

    // ----- scalars
    #[getter]
    fn time(&self) -> f64 {
        self.sim.time
    }
    #[getter]
    fn step(&self) -> u64 {
        self.sim.step
    }
    #[getter]
    fn dt(&self) -> f64 {
        self.sim.dt
    }
    #[setter]
    fn set_dt(&mut self, py: Python<'_>, dt: f64) -> PyResult<()> {
        guard(py, || {
            if !(dt.is_finite() && dt > 0.0) {
                return Err(Error::Parameter {
                    name: "dt".into(),
                    value: format!("{dt}"),
                    allowed: "a finite number > 0 (s)".into(),
                });
            }
            self.sim.dt = dt;
            Ok(())
        })
    }
    #[getter]
    fn skin(&self) -> f64 {
        self.sim.skin
    }
    #[setter]
    fn set_skin(&mut self, py: Python<'_>, skin: f64) -> PyResult<()> {
        guard(py, || {
            if !(skin.is_finite() && skin >= 0.0) {
                return Err(Error::Parameter {
                    name: "skin".into(),
                    value: format!("{skin}"),
                    allowed: ">= 0 (m; 0 = automatic, 10 % of the largest diameter)".into(),
                });
            }
            self.sim.skin = skin;
            self.sim.invalidate();
            Ok(())
        })
    }
    /// Gap below which a listed pair stays in the force loop's list, m (0: automatic).
    #[getter]
    fn prune_skin(&self) -> f64 {
        self.sim.prune_skin
    }
    #[setter]
    fn set_prune_skin(&mut self, py: Python<'_>, prune_skin: f64) -> PyResult<()> {
        guard(py, || {
            if !(prune_skin.is_finite() && prune_skin >= 0.0) {
                return Err(Error::Parameter {
                    name: "prune_skin".into(),
                    value: format!("{prune_skin}"),
                    allowed: ">= 0 (m; 0 = automatic, an eighth to a half of the skin; at least \
                              the skin = no pruning)"
                        .into(),
                });
            }
            self.sim.prune_skin = prune_skin;
            self.sim.invalidate();
            Ok(())
        })
    }
    #[getter]
    fn prunes(&self) -> u64 {
        self.sim.prunes
    }
    fn n_candidates(&self) -> usize {
        self.sim.candidates.len()
    }
    #[getter]
    fn gravity(&self) -> [f64; 3] {
        self.sim.gravity.to_array()
    }
    #[setter]
    fn set_gravity(&mut self, py: Python<'_>, g: [f64; 3]) -> PyResult<()> {
        guard(py, || {
            let g = Vec3::from_array(g);
            if !g.is_finite() {
                return Err(Error::Parameter {
                    name: "gravity".into(),
                    value: format!("{:?}", g.to_array()),
                    allowed: "finite (m/s^2)".into(),
                });
            }
            self.sim.gravity = g;
            self.sim.invalidate_forces();
            Ok(())
        })
    }
    #[getter]
    fn growth_rate(&self) -> f64 {
        self.sim.growth_rate
    }
    #[setter]
    fn set_growth_rate(&mut self, py: Python<'_>, g: f64) -> PyResult<()> {
        guard(py, || {
            if !g.is_finite() {
                return Err(Error::Parameter {
                    name: "growth_rate".into(),
                    value: format!("{g}"),
                    allowed: "finite (1/s)".into(),
                });
            }
            self.sim.growth_rate = g;
            Ok(())
        })
    }
    #[getter]
    fn allow_large_dt(&self) -> bool {
        self.sim.allow_large_dt
    }
    #[setter]
    fn set_allow_large_dt(&mut self, v: bool) {
        self.sim.allow_large_dt = v;
    }
    #[getter]
    fn track_losses(&self) -> bool {
        self.sim.track_losses
    }
    #[setter]
    fn set_track_losses(&mut self, v: bool) {
        self.sim.track_losses = v;
    }
    /// Dissipated energy booked by mechanism since tracking began, J: (viscous, friction,
    /// plastic, background).
    fn losses(&self) -> (f64, f64, f64, f64) {
        let [a, b, c, d] = self.sim.losses.fields();
        (a, b, c, d)
    }
    #[getter]
    fn threads(&self) -> usize {
        self.sim.threads()
    }
    #[setter]
    fn set_threads(&mut self, py: Python<'_>, t: usize) -> PyResult<()> {
        guard(py, || self.sim.set_threads(t))
    }
    /// The instruction set of the force loop: "avx512", "avx2" or "portable" (the best the CPU
    /// has, or SINTERDEM_SIMD's choice); results are bit-identical for all of them.
    #[getter]
    fn isa(&self) -> &'static str {
        self.sim.isa().name()
    }
    #[getter]
    fn rebuilds(&self) -> u64 {
        self.sim.rebuilds
    }
    #[getter]
    fn rng_state(&self) -> u64 {
        self.sim.rng.state
    }
    #[getter]
    fn box_bounds(&self) -> ([f64; 3], [f64; 3], [bool; 3]) {
        (
            self.sim.domain.lo.to_array(),
            self.sim.domain.hi.to_array(),
            self.sim.domain.periodic,
        )
    }
    fn n_pairs_listed(&self) -> usize {
        self.sim.pairs.len()
    }
    /// Active particle-particle contacts.
    fn n_contacts(&mut self, py: Python<'_>) -> PyResult<usize> {
        self.ready(py)?;
        Ok(self.sim.pairs.hist.contacts())
    }

    // ----- computes (never change the state; they first build the neighbour list and forces
    // of the current state if no run has, which moves nothing)
    fn ready(&mut self, py: Python<'_>) -> PyResult<()> {
        if self.sim.is_prepared() {
            return Ok(());
        }
        // provisional: an edit after the compute puts the contact history back
        guard(py, || self.sim.prepare_for_compute())
    }
    fn kinetic_energy(&self) -> (f64, f64) {
        measure::kinetic_energy(&self.sim)
    }
    fn elastic_energy(&mut self, py: Python<'_>) -> PyResult<f64> {
        self.ready(py)?;
        Ok(measure::elastic_energy_total(&self.sim))
    }
    fn gravity_energy(&self) -> f64 {
        measure::gravity_energy(&self.sim)
    }
    /// Work done on the free particles by the walls and by moving frozen particles, J (gravity
    /// enters as potential energy).
    fn external_work(&self) -> f64 {
        measure::external_work(&self.sim)
    }
    /// The sample's volume, refused where the walls enclose none (a floor above its lid: a
    /// negative volume, NaN stresses and an infinite volume fraction, which the run refuses).
    fn enclosed_volume(&self, py: Python<'_>) -> PyResult<f64> {
        let v = measure::volume(&self.sim);
        guard(py, || {
            if v.is_finite() && v > 0.0 {
                Ok(v)
            } else {
                Err(state_err(format!(
                    "the walls enclose no volume ({v:e} m^3): opposite walls have met or \
                     crossed, or the tilted walls' sides leave no room; the stress, volume \
                     and volume fraction need a sample between them"
                )))
            }
        })
    }
    /// (contact part, kinetic part) of the stress tensor, row-major, Pa.
    fn stress(&mut self, py: Python<'_>) -> PyResult<(Vec<f64>, Vec<f64>)> {
        self.enclosed_volume(py)?;
        self.ready(py)?;
        let (c, k) = measure::stress(&self.sim);
        Ok((
            c.iter().flatten().copied().collect(),
            k.iter().flatten().copied().collect(),
        ))
    }
    fn particle_stress(&mut self, py: Python<'_>) -> PyResult<(Vec<f64>, Vec<f64>)> {
        self.ready(py)?;
        let (c, k) = measure::particle_stress(&self.sim);
        let flat = |t: Vec<measure::Tensor>| t.iter().flatten().flatten().copied().collect();
        Ok((flat(c), flat(k)))
    }
    fn volume(&self, py: Python<'_>) -> PyResult<f64> {
        self.enclosed_volume(py)
    }
    fn volume_fraction(&self, py: Python<'_>) -> PyResult<f64> {
        self.enclosed_volume(py)?;
        Ok(measure::volume_fraction(&self.sim))
    }
    #[pyo3(signature = (min_contacts=4))]
    fn coordination(&mut self, py: Python<'_>, min_contacts: u32) -> PyResult<(f64, f64, usize)> {
        self.ready(py)?;
        Ok(measure::coordination(&self.sim, min_contacts))
    }
    fn extent(&self, axis: usize) -> f64 {
        self.sim.extent(axis.min(2))
    }
    fn contacts_per_particle<'py>(&mut self, py: Python<'py>) -> PyResult<Bound<'py, PyBytes>> {
        self.ready(py)?;
        Ok(bytes_u32(
            py,
            &measure::contacts_per_particle(&self.sim, true),
        ))
    }
    /// Active contacts as a dict of byte arrays (see sinterdem.Simulation.contacts).
    fn contacts<'py>(&mut self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        self.ready(py)?;
        let rows = measure::contacts(&self.sim);
        let d = PyDict::new(py);
        let col =
            |f: &dyn Fn(&measure::ContactRow) -> f64| rows.iter().map(f).collect::<Vec<f64>>();
        d.set_item(
            "i",
            bytes_u32(py, &rows.iter().map(|r| r.i).collect::<Vec<_>>()),
        )?;
        d.set_item(
            "j",
            bytes_u32(py, &rows.iter().map(|r| r.j).collect::<Vec<_>>()),
        )?;
        d.set_item(
            "is_wall",
            bytes_u32(
                py,
                &rows.iter().map(|r| r.is_wall as u32).collect::<Vec<_>>(),
            ),
        )?;
        d.set_item(
            "healed",
            bytes_u32(
                py,
                &rows.iter().map(|r| r.healed as u32).collect::<Vec<_>>(),
            ),
        )?;
        d.set_item("overlap", bytes_f64(py, &col(&|r| r.overlap)))?;
        d.set_item("f_n", bytes_f64(py, &col(&|r| r.f_n)))?;
        d.set_item("f_t", bytes_f64(py, &col(&|r| r.f_t)))?;
        d.set_item("f_hys", bytes_f64(py, &col(&|r| r.f_hys)))?;
        d.set_item("f_min", bytes_f64(py, &col(&|r| r.f_min)))?;
        d.set_item("delta_max", bytes_f64(py, &col(&|r| r.delta_max)))?;
        d.set_item("delta_0", bytes_f64(py, &col(&|r| r.delta_0)))?;
        d.set_item("kc", bytes_f64(py, &col(&|r| r.kc)))?;
        d.set_item(
            "force",
            bytes_vec3(py, &rows.iter().map(|r| r.force).collect::<Vec<_>>()),
        )?;
        d.set_item(
            "normal",
            bytes_vec3(py, &rows.iter().map(|r| r.normal).collect::<Vec<_>>()),
        )?;
        Ok(d)
    }

    /// Heals contacts: kc -> kc_heal. mode "all" or "near_tensile_limit" (with `fraction`).
    #[pyo3(signature = (kc_heal, mode="all", fraction=0.0, walls=false))]
    fn heal(
        &mut self,
        py: Python<'_>,
        kc_heal: f64,
        mode: &str,
        fraction: f64,
        walls: bool,
    ) -> PyResult<usize> {
        guard(py, || {
            let sel = match mode {
                "all" => HealSelector::All,
                "near_tensile_limit" => HealSelector::NearTensileLimit(fraction),
                _ => {
                    return Err(Error::Parameter {
                        name: "where".into(),
                        value: mode.into(),
                        allowed: "'all' or 'near_tensile_limit'".into(),
                    })
                }
            };
            heal(&mut self.sim, kc_heal, sel, walls)
        })
    }

    // ----- restarts
    /// The whole state as restart bytes, with `meta` stored verbatim.
    fn to_restart<'py>(&self, py: Python<'py>, meta: &[u8]) -> Bound<'py, PyBytes> {
        PyBytes::new(py, &restart::to_bytes(&self.sim, meta))
    }

    #[staticmethod]
    #[pyo3(signature = (data, threads=1))]
    fn from_restart<'py>(
        py: Python<'py>,
        data: &[u8],
        threads: usize,
    ) -> PyResult<(PySim, Bound<'py, PyBytes>)> {
        let (mut sim, meta) = guard(py, || restart::from_bytes(data))?;
        guard(py, || sim.set_threads(threads))?;
        Ok((PySim { sim }, PyBytes::new(py, &meta)))
    }
}

/// A frozen particle keeps the velocity and spin it was frozen with (`set_frozen_motion`):
/// changing them through the arrays of all particles is refused, naming it (before anything is
/// written), so that an edit of the free particles' velocities cannot set a base moving.
fn frozen_kept(sim: &Simulation, v: &[Vec3], now: &[Vec3], what: &str) -> Result<(), Error> {
    if v.len() != now.len() {
        return Ok(()); // (`set_checked` names the wrong length)
    }
    match sim.particles.frozen_changed(v, now) {
        Some(i) => Err(Error::Parameter {
            name: format!("{what}[{i}]"),
            value: format!(
                "{:?} (particle id {}, frozen)",
                v[i].to_array(),
                sim.particles.id[i]
            ),
            allowed: format!(
                "{:?}, the value it was frozen with (to change it, freeze it again with both \
                 its velocity and its spin: one left out is zero; or unfreeze it)",
                now[i].to_array()
            ),
        }),
        None => Ok(()),
    }
}

/// Replaces a per-particle array after checking it; returns whether anything changed.
fn set_checked(dst: &mut Vec<Vec3>, v: Vec<Vec3>, what: &str) -> Result<bool, Error> {
    if v.len() != dst.len() {
        return Err(state_err(format!(
            "{what}: {} rows for {} particles",
            v.len(),
            dst.len()
        )));
    }
    if let Some(i) = v.iter().position(|x| !x.is_finite()) {
        return Err(Error::Parameter {
            name: format!("{what}[{i}]"),
            value: format!("{:?}", v[i].to_array()),
            allowed: "finite values".into(),
        });
    }
    if *dst == v {
        return Ok(false);
    }
    *dst = v;
    Ok(true)
}

/// sphere-sphere geometry, exposed for tests of the binding.
#[pyfunction]
fn overlap(r_ij: [f64; 3], a_i: f64, a_j: f64) -> f64 {
    sphere_sphere(Vec3::from_array(r_ij), a_i, a_j).map_or(0.0, |g| g.delta)
}

#[pymodule]
fn _core(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    m.add_class::<PySim>()?;
    m.add_function(wrap_pyfunction!(validate_material, m)?)?;
    m.add_function(wrap_pyfunction!(contact_duration, m)?)?;
    m.add_function(wrap_pyfunction!(normal_path, m)?)?;
    m.add_function(wrap_pyfunction!(tangential_path, m)?)?;
    m.add_function(wrap_pyfunction!(sample_radii, m)?)?;
    m.add_function(wrap_pyfunction!(random_loose, m)?)?;
    m.add_function(wrap_pyfunction!(cubic_lattice, m)?)?;
    m.add_function(wrap_pyfunction!(overlap, m)?)?;
    Ok(())
}
