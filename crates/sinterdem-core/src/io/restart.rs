//! Exact restarts. Layout: magic "SINTDEM\0", format version (u32), payload length (u64),
//! CRC-32 of the payload (u32), payload. Everything little-endian; floats as their bits, so a
//! restarted run continues bit for bit. A file that is not ours, truncated or corrupt is refused
//! before any state is built.
use crate::boundary::{Displacement, Domain, Servo, Wall, WallMotion, WallShape};
use crate::contact::{ContactHistory, Losses, NormalState};
use crate::error::{Error, Result};
use crate::material::{CoulombLimit, Material};
use crate::neighbor::pairs::PairEntry;
use crate::neighbor::{PairList, WallList};
use crate::rng::Rng;
use crate::sim::Simulation;
use crate::state::Particles;
use crate::vec3::Vec3;

pub const MAGIC: &[u8; 8] = b"SINTDEM\0";
/// 2: pair forces are no longer stored (computes recompute them); a flag says whether the last
/// forces were computed at the half-step velocities.
/// 3: the pair list is oriented forward in z (`neighbor`); a version-2 file still loads, its
/// list (oriented by id) marked stale, so the next step rebuilds it and carries the history over.
/// 4: each contact's history starts with its flag (`ContactHistory::active`); in versions 2 and 3
/// the flag was delta_max > 0, and is read so.
/// 5: the time step of the last force evaluation follows its half-step flag (computes take
/// the half-step velocities back with it), and the particles' periodic image flags follow
/// their inertia; older files give the file's dt and zero flags.
/// 6: whether losses are tracked and the four losses so far (`contact::Losses`) follow the
/// time step of the last force evaluation, and a frozen flag per particle follows the image
/// flags; older files load untracked, with zero losses and no particle frozen.
/// 7: the drive's work on moving frozen particles (`Simulation::drive_work`) and the work of
/// external forces follow the losses, the external forces and torques (none, or one of each per
/// particle) follow the frozen flags, and a frozen particle may move (version 6 refused one
/// that did); older files give zero work and no external force.
/// 8: the box's strain rate (`Simulation::set_strain_rate`), its work, its contacts' last
/// f (x) r and the box lengths at the list's build follow the external forces' work; older
/// files give a box that does not deform.
/// 9: the shear rates (`Simulation::set_shear_rate`), the cell's tilt factors, the contacts'
/// last (xy, xz, yz) components of f (x) r, the tilt at the list's build and the shear strain
/// so far follow; older files
/// give a rectangular box that does not shear.
/// 10: each wall's shape (plane, or cylinder with its radius, side and spin) and a cylinder's
/// last pressing force and torque follow the shear strain; older files give planes.
/// 11: the prune reach the user set (`Simulation::prune_skin`) follows the walls' shapes;
/// older files give the automatic reach (the results are the same bits either way: pruning
/// drops only pairs that cannot touch before the next prune). The automatic reach's state and
/// the prune count are not kept: a loaded run prunes at its first step, so they differ from
/// the uninterrupted run's, and a file written later must not (its bytes equal that run's).
pub const VERSION: u32 = 11;

struct W(Vec<u8>, u32);
impl W {
    fn u8(&mut self, v: u8) {
        self.0.push(v);
    }
    fn u32(&mut self, v: u32) {
        self.0.extend_from_slice(&v.to_le_bytes());
    }
    fn u64(&mut self, v: u64) {
        self.0.extend_from_slice(&v.to_le_bytes());
    }
    fn f64(&mut self, v: f64) {
        self.u64(v.to_bits());
    }
    fn v3(&mut self, v: Vec3) {
        self.f64(v.x);
        self.f64(v.y);
        self.f64(v.z);
    }
    fn len(&mut self, n: usize) {
        self.u64(n as u64);
    }
    fn f64s(&mut self, v: &[f64]) {
        self.len(v.len());
        v.iter().for_each(|&x| self.f64(x));
    }
    fn v3s(&mut self, v: &[Vec3]) {
        self.len(v.len());
        v.iter().for_each(|&x| self.v3(x));
    }
    fn u32s(&mut self, v: &[u32]) {
        self.len(v.len());
        v.iter().for_each(|&x| self.u32(x));
    }
    fn bytes(&mut self, b: &[u8]) {
        self.len(b.len());
        self.0.extend_from_slice(b);
    }
    fn material(&mut self, m: &Material) {
        for x in [
            m.k1, m.k2, m.kc, m.phi_f, m.k_s, m.k_r, m.k_o, m.mu_s, m.mu_d, m.mu_r, m.mu_o,
            m.gamma_n, m.gamma_t, m.gamma_r, m.gamma_o, m.gamma_b, m.gamma_br, m.density,
        ] {
            self.f64(x);
        }
        self.u8(match m.coulomb {
            CoulombLimit::FromAdhesiveLimit => 0,
            CoulombLimit::AbsNormalForce => 1,
        });
    }
    fn hist(&mut self, h: &ContactHistory) {
        if self.1 >= 4 {
            self.u8(h.active as u8);
        }
        self.f64(h.normal.delta_max);
        self.f64(h.normal.kc);
        self.v3(h.xi_t);
        self.v3(h.xi_r);
        self.f64(h.xi_o);
    }
    fn hists(&mut self, v: &[ContactHistory]) {
        self.len(v.len());
        v.iter().for_each(|h| self.hist(h));
    }
}

struct R<'a> {
    b: &'a [u8],
    at: usize,
    version: u32,
}
impl<'a> R<'a> {
    fn take(&mut self, n: usize) -> Result<&'a [u8]> {
        if self.at + n > self.b.len() {
            return Err(Error::Restart(format!(
                "truncated payload at byte {}",
                self.at
            )));
        }
        let s = &self.b[self.at..self.at + n];
        self.at += n;
        Ok(s)
    }
    fn u8(&mut self) -> Result<u8> {
        Ok(self.take(1)?[0])
    }
    fn u32(&mut self) -> Result<u32> {
        Ok(u32::from_le_bytes(self.take(4)?.try_into().unwrap()))
    }
    fn u64(&mut self) -> Result<u64> {
        Ok(u64::from_le_bytes(self.take(8)?.try_into().unwrap()))
    }
    fn f64(&mut self) -> Result<f64> {
        Ok(f64::from_bits(self.u64()?))
    }
    fn v3(&mut self) -> Result<Vec3> {
        Ok(Vec3::new(self.f64()?, self.f64()?, self.f64()?))
    }
    fn len(&mut self, elem: usize) -> Result<usize> {
        let n = self.u64()? as usize;
        if n.saturating_mul(elem) > self.b.len() - self.at {
            return Err(Error::Restart(format!(
                "corrupt length {n} at byte {}",
                self.at
            )));
        }
        Ok(n)
    }
    fn f64s(&mut self) -> Result<Vec<f64>> {
        let n = self.len(8)?;
        (0..n).map(|_| self.f64()).collect()
    }
    fn v3s(&mut self) -> Result<Vec<Vec3>> {
        let n = self.len(24)?;
        (0..n).map(|_| self.v3()).collect()
    }
    fn u32s(&mut self) -> Result<Vec<u32>> {
        let n = self.len(4)?;
        (0..n).map(|_| self.u32()).collect()
    }
    fn bytes(&mut self) -> Result<Vec<u8>> {
        let n = self.len(1)?;
        Ok(self.take(n)?.to_vec())
    }
    fn material(&mut self) -> Result<Material> {
        let mut v = [0.0; 18];
        for x in v.iter_mut() {
            *x = self.f64()?;
        }
        let coulomb = match self.u8()? {
            0 => CoulombLimit::FromAdhesiveLimit,
            1 => CoulombLimit::AbsNormalForce,
            c => return Err(Error::Restart(format!("unknown Coulomb-limit code {c}"))),
        };
        let m = Material {
            k1: v[0],
            k2: v[1],
            kc: v[2],
            phi_f: v[3],
            k_s: v[4],
            k_r: v[5],
            k_o: v[6],
            mu_s: v[7],
            mu_d: v[8],
            mu_r: v[9],
            mu_o: v[10],
            gamma_n: v[11],
            gamma_t: v[12],
            gamma_r: v[13],
            gamma_o: v[14],
            gamma_b: v[15],
            gamma_br: v[16],
            density: v[17],
            coulomb,
        };
        m.validate()
            .map_err(|e| Error::Restart(format!("invalid material: {e}")))?;
        Ok(m)
    }
    fn hist(&mut self) -> Result<ContactHistory> {
        let flag = if self.version >= 4 {
            match self.u8()? {
                0 => Some(false),
                1 => Some(true),
                x => {
                    return Err(Error::Restart(format!(
                        "contact flag {x} at byte {} (0 or 1)",
                        self.at - 1
                    )))
                }
            }
        } else {
            None
        };
        let normal = NormalState {
            delta_max: self.f64()?,
            kc: self.f64()?,
        };
        Ok(ContactHistory {
            active: flag.unwrap_or(normal.delta_max > 0.0),
            normal,
            xi_t: self.v3()?,
            xi_r: self.v3()?,
            xi_o: self.f64()?,
        })
    }
    fn hists(&mut self) -> Result<Vec<ContactHistory>> {
        let n = self.len(if self.version >= 4 { 73 } else { 72 })?;
        (0..n).map(|_| self.hist()).collect()
    }
}

fn write_motion(w: &mut W, m: &WallMotion) {
    match *m {
        WallMotion::Fixed => w.u8(0),
        WallMotion::Prescribed(Displacement::Linear { velocity }) => {
            w.u8(1);
            w.f64(velocity);
        }
        WallMotion::Prescribed(Displacement::CosineRamp { amplitude, period }) => {
            w.u8(2);
            w.f64(amplitude);
            w.f64(period);
        }
        WallMotion::Servo(s) => {
            w.u8(3);
            for x in [s.target, s.start, s.ramp_time, s.gain, s.max_speed] {
                w.f64(x);
            }
        }
    }
}

fn read_motion(r: &mut R) -> Result<WallMotion> {
    Ok(match r.u8()? {
        0 => WallMotion::Fixed,
        1 => WallMotion::Prescribed(Displacement::Linear { velocity: r.f64()? }),
        2 => WallMotion::Prescribed(Displacement::CosineRamp {
            amplitude: r.f64()?,
            period: r.f64()?,
        }),
        3 => WallMotion::Servo(Servo {
            target: r.f64()?,
            start: r.f64()?,
            ramp_time: r.f64()?,
            gain: r.f64()?,
            max_speed: r.f64()?,
        }),
        c => return Err(Error::Restart(format!("unknown wall-motion code {c}"))),
    })
}

/// What is out of range in a contact's history (delta_max and kc finite and >= 0, the springs
/// finite), or None: a run makes no other, and `from_bytes` refuses a file that holds one.
fn bad_history(h: &ContactHistory) -> Option<String> {
    for (name, x) in [("delta_max", h.normal.delta_max), ("kc", h.normal.kc)] {
        if !(x.is_finite() && x >= 0.0) {
            return Some(format!("history {name} {x:e}: a finite number >= 0"));
        }
    }
    for (name, v) in [("xi_t", h.xi_t), ("xi_r", h.xi_r)] {
        if !v.is_finite() {
            return Some(format!("spring {name} {:?}: finite (m)", v.to_array()));
        }
    }
    if !h.xi_o.is_finite() {
        return Some(format!("spring xi_o {:e}: finite (m)", h.xi_o));
    }
    None
}

/// Mutable access to the state a restart holds that is not in public fields, so that tests can
/// write files with values no run makes (`to_bytes` writes what it is given).
#[doc(hidden)]
pub struct Internals<'a> {
    pub next_id: &'a mut u64,
    pub pos_ref: &'a mut Vec<Vec3>,
    pub radius_ref: &'a mut Vec<f64>,
    pub wall_ref: &'a mut Vec<f64>,
    pub force_dt: &'a mut f64,
}

#[doc(hidden)]
pub fn internals(sim: &mut Simulation) -> Internals<'_> {
    Internals {
        next_id: &mut sim.next_id,
        pos_ref: &mut sim.pos_ref,
        radius_ref: &mut sim.radius_ref,
        wall_ref: &mut sim.wall_ref,
        force_dt: &mut sim.force_dt,
    }
}

/// Serialises the whole state; `meta` is stored verbatim (the Python layer keeps the protocol
/// stage and its own RNG state there).
pub fn to_bytes(sim: &Simulation, meta: &[u8]) -> Vec<u8> {
    to_bytes_in(sim, meta, VERSION)
}

/// `to_bytes` with the history laid out as in format `version` (3: without the contact flags),
/// so that tests can read files as older builds wrote them. Only the layout changes, not what
/// older versions meant otherwise (version 2's list orientation is the caller's to make).
#[doc(hidden)]
pub fn to_bytes_in(sim: &Simulation, meta: &[u8], version: u32) -> Vec<u8> {
    assert!((2..=VERSION).contains(&version), "format version {version}");
    assert!(
        version >= 10 || sim.walls.iter().all(|w| w.is_plane()),
        "format {version} has no cylinders"
    );
    let mut w = W(Vec::new(), version);
    // a compute's provisional evaluation is not part of the state: the file holds the history
    // before it, with the forces stale, so that reading it and editing it evolves as the
    // simulation itself would
    let saved = sim.saved_list();
    let (pair_hist, wall_lists, forces_valid) =
        (saved.pair_hist, saved.wall_lists, saved.forces_valid);
    let d = &sim.domain;
    w.v3(d.lo);
    w.v3(d.hi);
    for k in 0..3 {
        w.u8(d.periodic[k] as u8);
    }
    for x in [
        sim.dt,
        sim.time,
        saved.skin,
        sim.growth_rate,
        sim.gravity_work,
    ] {
        w.f64(x);
    }
    w.u64(sim.step);
    w.v3(sim.gravity);
    w.u8(sim.allow_large_dt as u8);
    w.u64(sim.rng.state);
    // (a compute's list, in the storage order, is written stale: reading rebuilds it)
    let (rebuilds, list_valid) = (saved.rebuilds, saved.list_valid);
    w.u64(rebuilds);
    w.u64(sim.next_id);
    w.len(sim.species.len());
    sim.species.iter().for_each(|m| w.material(m));
    w.len(sim.pair_material.len());
    sim.pair_material.iter().for_each(|m| w.material(m));
    w.len(sim.walls.len());
    for (k, wall) in sim.walls.iter().enumerate() {
        w.v3(wall.normal);
        w.v3(wall.origin);
        for x in [
            wall.offset,
            wall.speed,
            wall.motion_t0,
            wall.motion_u0,
            wall.work,
        ] {
            w.f64(x);
        }
        w.v3(wall.force);
        write_motion(&mut w, &wall.motion);
        w.u8(wall.area.is_some() as u8);
        w.f64(wall.area.unwrap_or(0.0));
        let mats = &sim.wall_material[wall.material_row];
        w.len(mats.len());
        mats.iter().for_each(|m| w.material(m));
        let l = &wall_lists[k];
        w.u32s(&l.particle);
        w.hists(&l.hist);
        w.v3s(&l.force);
        w.v3s(&l.branch);
    }
    let p = &sim.particles;
    w.len(p.len());
    p.id.iter().for_each(|&x| w.u64(x));
    w.u32s(&p.species);
    for v in [&p.pos, &p.vel, &p.omega, &p.force, &p.torque] {
        w.v3s(v);
    }
    for v in [&p.radius, &p.mass, &p.inertia] {
        w.f64s(v);
    }
    if version >= 5 {
        let flat: Vec<u32> = p.image.iter().flatten().map(|&c| c as u32).collect();
        w.u32s(&flat);
    }
    if version >= 6 {
        let flags: Vec<u8> = p.frozen.iter().map(|&f| f as u8).collect();
        w.bytes(&flags);
    }
    if version >= 7 {
        w.v3s(&p.ext_force);
        w.v3s(&p.ext_torque);
    }
    // the Verlet list with the history of its listed pairs (pruning is redone on reading)
    let (pl, cand) = (saved.pairs, saved.candidates);
    w.u32s(&cand.row_start);
    w.len(cand.entry.len());
    for e in &cand.entry {
        w.u32(e.j);
        w.u8(e.image);
        w.u32(e.param as u32);
    }
    w.hists(&pl.history_of_on(pair_hist, cand));
    w.u32s(&pl.slab_start);
    w.v3s(saved.pos_ref);
    w.f64s(saved.radius_ref);
    w.f64s(saved.wall_ref);
    w.u8(list_valid as u8);
    w.u8(forces_valid as u8);
    w.u8(sim.forces_at_half_step as u8);
    if version >= 5 {
        w.f64(sim.force_dt);
    }
    if version >= 6 {
        w.u8(sim.track_losses as u8);
        sim.losses.fields().iter().for_each(|&x| w.f64(x));
    }
    if version >= 7 {
        w.f64(sim.drive_work);
        w.f64(sim.external_force_work);
    }
    if version >= 8 {
        w.v3(sim.strain_rate);
        w.f64(sim.box_work);
        w.v3(sim.box_virial);
        w.v3(saved.len_ref);
    }
    if version >= 9 {
        sim.shear_rate.iter().for_each(|&x| w.f64(x));
        sim.domain.tilt.iter().for_each(|&x| w.f64(x));
        w.v3(sim.box_virial_shear);
        saved.tilt_ref.iter().for_each(|&x| w.f64(x));
        sim.shear_strain.iter().for_each(|&x| w.f64(x));
    }
    if version >= 10 {
        for wall in &sim.walls {
            match wall.shape {
                WallShape::Plane => w.u8(0),
                WallShape::Cylinder {
                    radius,
                    inside,
                    spin,
                } => {
                    w.u8(1);
                    w.f64(radius);
                    w.u8(inside as u8);
                    w.f64(spin);
                    w.f64(wall.pressing);
                    w.f64(wall.torque);
                }
            }
        }
    }
    if version >= 11 {
        w.f64(sim.prune_skin);
    }
    w.bytes(meta);

    let payload = w.0;
    let mut out = Vec::with_capacity(payload.len() + 24);
    out.extend_from_slice(MAGIC);
    out.extend_from_slice(&version.to_le_bytes());
    out.extend_from_slice(&(payload.len() as u64).to_le_bytes());
    out.extend_from_slice(&crc32fast::hash(&payload).to_le_bytes());
    out.extend_from_slice(&payload);
    out
}

/// Rebuilds a simulation from restart bytes; returns it with the stored metadata.
pub fn from_bytes(bytes: &[u8]) -> Result<(Simulation, Vec<u8>)> {
    if bytes.len() < 8 || &bytes[..8] != MAGIC {
        return Err(Error::Restart(
            "not a sinterdem restart file (bad magic header)".into(),
        ));
    }
    if bytes.len() < 24 {
        return Err(Error::Restart(format!(
            "truncated: {} bytes, shorter than the 24-byte header",
            bytes.len()
        )));
    }
    let version = u32::from_le_bytes(bytes[8..12].try_into().unwrap());
    if !(2..=VERSION).contains(&version) {
        return Err(Error::Restart(format!(
            "format version {version}; this build reads versions 2 to {VERSION}"
        )));
    }
    let len = u64::from_le_bytes(bytes[12..20].try_into().unwrap()) as usize;
    let crc = u32::from_le_bytes(bytes[20..24].try_into().unwrap());
    let payload = &bytes[24..];
    if payload.len() != len {
        return Err(Error::Restart(format!(
            "truncated or padded: header says {len} payload bytes, file has {}",
            payload.len()
        )));
    }
    if crc32fast::hash(payload) != crc {
        return Err(Error::Restart(
            "checksum mismatch: the file is corrupt".into(),
        ));
    }
    let mut r = R {
        b: payload,
        at: 0,
        version,
    };
    let lo = r.v3()?;
    let hi = r.v3()?;
    let periodic = [r.u8()? != 0, r.u8()? != 0, r.u8()? != 0];
    let (dt, time, skin, growth_rate, gravity_work) =
        (r.f64()?, r.f64()?, r.f64()?, r.f64()?, r.f64()?);
    let step = r.u64()?;
    let gravity = r.v3()?;
    let allow_large_dt = r.u8()? != 0;
    let rng = Rng { state: r.u64()? };
    let rebuilds = r.u64()?;
    let next_id = r.u64()?;
    let mut sim = Simulation::new(lo, hi, periodic, dt, 0)
        .map_err(|e| Error::Restart(format!("invalid box or time step: {e}")))?;
    sim.domain = Domain::new(lo, hi, periodic);
    let ns = r.len(145)?;
    for _ in 0..ns {
        let m = r.material()?;
        sim.species.push(m);
    }
    let npm = r.len(145)?;
    if npm != ns * ns {
        return Err(Error::Restart(format!(
            "{npm} pair materials for {ns} species"
        )));
    }
    sim.pair_material = (0..npm).map(|_| r.material()).collect::<Result<_>>()?;
    let nw = r.len(1)?;
    for k in 0..nw {
        let normal = r.v3()?;
        let origin = r.v3()?;
        let (offset, speed, motion_t0, motion_u0, work) =
            (r.f64()?, r.f64()?, r.f64()?, r.f64()?, r.f64()?);
        let force = r.v3()?;
        let motion = read_motion(&mut r)?;
        let has_area = r.u8()? != 0;
        let area = r.f64()?;
        let nm = r.len(145)?;
        if nm != ns {
            return Err(Error::Restart(format!(
                "wall {k}: {nm} materials for {ns} species"
            )));
        }
        let mats = (0..nm).map(|_| r.material()).collect::<Result<Vec<_>>>()?;
        let particle = r.u32s()?;
        let hist = r.hists()?;
        let lforce = r.v3s()?;
        let branch = r.v3s()?;
        if hist.len() != particle.len()
            || lforce.len() != particle.len()
            || branch.len() != particle.len()
        {
            return Err(Error::Restart(format!(
                "wall {k}: inconsistent contact list"
            )));
        }
        // what `add_wall` and `add_cylinder` refuse, and what no run makes of what they accept
        let wall_err = |what: String| Err(Error::Restart(format!("wall {k}: {what}")));
        if !(normal.is_finite() && (normal.norm() - 1.0).abs() <= 1e-12) {
            return wall_err(format!(
                "normal {:?}: a finite unit vector",
                normal.to_array()
            ));
        }
        for (name, x) in [
            ("offset", offset),
            ("speed", speed),
            ("motion start time", motion_t0),
            ("motion start offset", motion_u0),
            ("work", work),
        ] {
            if !x.is_finite() {
                return wall_err(format!("{name} {x:e}: a finite number"));
            }
        }
        if !force.is_finite() {
            return wall_err(format!("force {:?}: finite (N)", force.to_array()));
        }
        if let Err(e) = motion.validate() {
            return wall_err(format!("motion: {e}"));
        }
        if has_area && !(area.is_finite() && area > 0.0) {
            return wall_err(format!("area {area:e}: a finite number > 0 (m^2)"));
        }
        for c in 0..particle.len() {
            if let Some(what) = bad_history(&hist[c]) {
                return wall_err(format!("contact {c}: {what}"));
            }
            if !(lforce[c].is_finite() && branch[c].is_finite()) {
                return wall_err(format!(
                    "contact {c}: force {:?} and branch vector {:?}: finite",
                    lforce[c].to_array(),
                    branch[c].to_array()
                ));
            }
        }
        sim.walls.push(Wall {
            shape: WallShape::Plane,
            normal,
            origin,
            offset,
            speed,
            motion,
            motion_t0,
            motion_u0,
            material_row: k,
            force,
            work,
            // (restarts are written between steps, when every move is booked)
            unbooked_move: 0.0,
            area: if has_area { Some(area) } else { None },
            pressing: 0.0,
            torque: 0.0,
            unbooked_turn: 0.0,
        });
        sim.wall_material.push(mats);
        sim.wall_lists.push(WallList {
            particle,
            hist,
            force: lforce,
            branch,
        });
    }
    let n = r.len(8)?;
    let mut p = Particles {
        id: (0..n).map(|_| r.u64()).collect::<Result<_>>()?,
        ..Default::default()
    };
    p.species = r.u32s()?;
    p.pos = r.v3s()?;
    p.vel = r.v3s()?;
    p.omega = r.v3s()?;
    p.force = r.v3s()?;
    p.torque = r.v3s()?;
    p.radius = r.f64s()?;
    p.mass = r.f64s()?;
    p.inertia = r.f64s()?;
    p.image = if version >= 5 {
        let flat = r.u32s()?;
        if flat.len() != 3 * n {
            return Err(Error::Restart("image flags of the wrong length".into()));
        }
        flat.chunks_exact(3)
            .map(|c| [c[0] as i32, c[1] as i32, c[2] as i32])
            .collect()
    } else {
        vec![[0; 3]; n]
    };
    p.frozen = if version >= 6 {
        let flags = r.bytes()?;
        if flags.len() != n || flags.iter().any(|&f| f > 1) {
            return Err(Error::Restart(
                "frozen flags: one 0 or 1 per particle".into(),
            ));
        }
        flags.into_iter().map(|f| f == 1).collect()
    } else {
        vec![false; n]
    };
    if version >= 7 {
        p.ext_force = r.v3s()?;
        p.ext_torque = r.v3s()?;
        let (lf, lt) = (p.ext_force.len(), p.ext_torque.len());
        if lf != lt || !(lf == 0 || lf == n) {
            return Err(Error::Restart(format!(
                "{lf} external forces and {lt} torques for {n} particles: none, or one of \
                 each per particle"
            )));
        }
        if let Some(i) =
            (0..lf).find(|&i| !(p.ext_force[i].is_finite() && p.ext_torque[i].is_finite()))
        {
            return Err(Error::Restart(format!(
                "particle {i} (id {}): external force or torque not finite",
                p.id.get(i).copied().unwrap_or(0)
            )));
        }
    }
    p.refresh_inverse();
    let lens = [
        p.species.len(),
        p.pos.len(),
        p.vel.len(),
        p.omega.len(),
        p.force.len(),
        p.torque.len(),
    ];
    if lens.iter().any(|&l| l != n)
        || p.radius.len() != n
        || p.mass.len() != n
        || p.inertia.len() != n
    {
        return Err(Error::Restart(
            "particle arrays of different lengths".into(),
        ));
    }
    if p.species.iter().any(|&s| s as usize >= ns) {
        return Err(Error::Restart("particle species out of range".into()));
    }
    // a file whose checksum holds can still carry values no run makes (edited, or written by a
    // broken build): refused by name rather than run
    let bad = |what: &str, i: usize| {
        Err(Error::Restart(format!(
            "particle {i} (id {}): {what}",
            p.id.get(i).copied().unwrap_or(0)
        )))
    };
    for i in 0..n {
        if !(p.radius[i].is_finite() && p.radius[i] > 0.0) {
            return bad("radius not a finite number > 0", i);
        }
        if !(p.mass[i].is_normal()
            && p.mass[i] > 0.0
            && p.inertia[i].is_normal()
            && p.inertia[i] > 0.0)
        {
            return bad("mass or moment of inertia not a normal number > 0", i);
        }
        // every path that sets a radius or a density sets the mass and inertia of the sphere
        let rho = sim.species[p.species[i] as usize].density;
        let (m0, i0) = Particles::sphere_mass(p.radius[i], rho);
        if (p.mass[i] - m0).abs() > 1e-12 * m0 || (p.inertia[i] - i0).abs() > 1e-12 * i0 {
            return bad(
                &format!(
                    "mass {:e} kg and moment of inertia {:e} kg m^2: those of its sphere at its \
                     species' density, 4/3 pi a^3 rho = {m0:e} kg and 2/5 m a^2 = {i0:e} kg m^2 \
                     (relative tolerance 1e-12)",
                    p.mass[i], p.inertia[i]
                ),
                i,
            );
        }
        if !(p.pos[i].is_finite() && p.vel[i].is_finite() && p.omega[i].is_finite()) {
            return bad("position, velocity or angular velocity not finite", i);
        }
        if !(p.force[i].is_finite() && p.torque[i].is_finite()) {
            return bad("force or torque not finite", i);
        }
        if version < 7 && p.frozen[i] && (p.vel[i] != Vec3::ZERO || p.omega[i] != Vec3::ZERO) {
            return bad("frozen but moving (format 6 has no drive work)", i);
        }
    }
    // ids are unique, and the next particle added gets a new one
    let mut order: Vec<usize> = (0..n).collect();
    order.sort_unstable_by_key(|&i| p.id[i]);
    if let Some(w) = order.windows(2).find(|w| p.id[w[0]] == p.id[w[1]]) {
        return Err(Error::Restart(format!(
            "particle id {} held by particles {} and {}: each id once",
            p.id[w[0]],
            w[0].min(w[1]),
            w[0].max(w[1])
        )));
    }
    if let Some(&last) = order.last() {
        if next_id <= p.id[last] {
            return Err(Error::Restart(format!(
                "next id {next_id}: greater than every particle id (the largest is {}, particle \
                 {last})",
                p.id[last]
            )));
        }
    }
    let scalars = [
        ("time", time.is_finite() && time >= 0.0),
        ("skin", skin.is_finite() && skin >= 0.0),
        ("growth rate", growth_rate.is_finite()),
        ("gravity", gravity.is_finite()),
        ("gravity work", gravity_work.is_finite()),
    ];
    if let Some((name, _)) = scalars.iter().find(|(_, ok)| !ok) {
        return Err(Error::Restart(format!(
            "{name} not a finite number (of its range)"
        )));
    }
    let row_start = r.u32s()?;
    let ne = r.len(9)?;
    let mut entry = Vec::with_capacity(ne);
    for _ in 0..ne {
        let j = r.u32()?;
        let image = r.u8()?;
        let param = r.u32()?;
        if j as usize >= n || image >= 27 || param as usize >= ns * ns {
            return Err(Error::Restart("pair list entry out of range".into()));
        }
        entry.push(PairEntry {
            j,
            image,
            param: param as u16,
        });
    }
    let hist = r.hists()?;
    if let Some((c, what)) = hist
        .iter()
        .enumerate()
        .find_map(|(c, h)| bad_history(h).map(|w| (c, w)))
    {
        return Err(Error::Restart(format!("pair list entry {c}: {what}")));
    }
    let slab_start = r.u32s()?;
    if !row_start.is_empty() {
        let ok = row_start.len() == n + 1
            && row_start[0] == 0
            && row_start.windows(2).all(|w| w[0] <= w[1])
            && *row_start.last().unwrap() as usize == ne;
        let slabs_ok = slab_start.len() >= 2
            && slab_start[0] == 0
            && slab_start.windows(2).all(|w| w[0] <= w[1])
            && *slab_start.last().unwrap() as usize == n;
        if !ok || hist.len() != ne || !slabs_ok {
            return Err(Error::Restart("inconsistent pair list".into()));
        }
        let list = PairList::from_parts(row_start, entry, hist, slab_start);
        // the parallel force loop relies on the orientation (a slab touches itself and the
        // next one only), so a list that breaks it is refused
        if version > 2 && !list.oriented_forward(periodic[2]) {
            return Err(Error::Restart(
                "pair list not oriented forward in z (a pair outside its slab and the next)".into(),
            ));
        }
        sim.pairs = list;
        sim.candidates.copy_from(&sim.pairs);
    }
    for l in &sim.wall_lists {
        if l.particle.iter().any(|&i| i as usize >= n) {
            return Err(Error::Restart(
                "wall contact with a particle out of range".into(),
            ));
        }
    }
    sim.pos_ref = r.v3s()?;
    sim.radius_ref = r.f64s()?;
    sim.wall_ref = r.f64s()?;
    // a version-2 list is oriented by id: rebuilt at the next step
    sim.list_valid = r.u8()? != 0 && version > 2;
    sim.forces_valid = r.u8()? != 0;
    sim.forces_at_half_step = r.u8()? != 0;
    sim.force_dt = if version >= 5 { r.f64()? } else { dt };
    if let Some(i) = sim.pos_ref.iter().position(|x| !x.is_finite()) {
        return Err(Error::Restart(format!(
            "rebuild reference position {i} {:?}: finite (m)",
            sim.pos_ref[i].to_array()
        )));
    }
    if let Some(i) = sim
        .radius_ref
        .iter()
        .position(|&a| !(a.is_finite() && a >= 0.0))
    {
        return Err(Error::Restart(format!(
            "rebuild reference radius {i} {:e}: a finite number >= 0 (m)",
            sim.radius_ref[i]
        )));
    }
    if let Some(k) = sim.wall_ref.iter().position(|x| !x.is_finite()) {
        return Err(Error::Restart(format!(
            "rebuild reference offset of wall {k} {:e}: a finite number (m)",
            sim.wall_ref[k]
        )));
    }
    if !(sim.force_dt.is_finite() && sim.force_dt >= 0.0) {
        return Err(Error::Restart(format!(
            "time step of the last force evaluation (force_dt) {:e}: a finite number >= 0 (s)",
            sim.force_dt
        )));
    }
    if version >= 6 {
        sim.track_losses = match r.u8()? {
            0 => false,
            1 => true,
            b => {
                return Err(Error::Restart(format!(
                    "loss tracking flag {b}: allowed 0 or 1"
                )))
            }
        };
        let f = [r.f64()?, r.f64()?, r.f64()?, r.f64()?];
        // viscous and background losses only grow; friction and plastic steps may be negative
        if !(f.iter().all(|x| x.is_finite()) && f[0] >= 0.0 && f[3] >= 0.0) {
            return Err(Error::Restart(format!(
                "losses (viscous, friction, plastic, background) {f:?}: each finite, viscous \
                 and background >= 0"
            )));
        }
        sim.losses = Losses::from_fields(f);
    }
    if version >= 7 {
        sim.drive_work = r.f64()?;
        sim.external_force_work = r.f64()?;
        for (name, x) in [
            ("drive work", sim.drive_work),
            ("external force work", sim.external_force_work),
        ] {
            if !x.is_finite() {
                return Err(Error::Restart(format!("{name} {x}: a finite number")));
            }
        }
    }
    let (mut strain_rate, mut len_ref) = (Vec3::ZERO, sim.domain.lengths());
    if version >= 8 {
        strain_rate = r.v3()?;
        sim.box_work = r.f64()?;
        sim.box_virial = r.v3()?;
        len_ref = r.v3()?;
        if !(strain_rate.is_finite() && sim.box_work.is_finite() && sim.box_virial.is_finite()) {
            return Err(Error::Restart(format!(
                "strain rate {:?}, box work {} and virial {:?}: finite numbers",
                strain_rate.to_array(),
                sim.box_work,
                sim.box_virial.to_array()
            )));
        }
        // (a list never built has none)
        if sim.list_valid && !(0..3).all(|k| len_ref.get(k).is_finite() && len_ref.get(k) > 0.0) {
            return Err(Error::Restart(format!(
                "box lengths at the list's build {:?}: each finite and > 0",
                len_ref.to_array()
            )));
        }
        if let Some(k) = (0..3).find(|&k| strain_rate.get(k) != 0.0 && !periodic[k]) {
            return Err(Error::Restart(format!(
                "strain rate {} along bounded axis {k}: only periodic axes deform",
                strain_rate.get(k)
            )));
        }
    }
    let (mut shear_rate, mut tilt, mut tilt_ref) = ([0.0; 3], [0.0; 3], [0.0; 3]);
    if version >= 9 {
        for x in shear_rate.iter_mut().chain(&mut tilt) {
            *x = r.f64()?;
        }
        sim.box_virial_shear = r.v3()?;
        for x in tilt_ref.iter_mut().chain(&mut sim.shear_strain) {
            *x = r.f64()?;
        }
        let finite = |a: &[f64; 3]| a.iter().all(|x| x.is_finite());
        if !(finite(&shear_rate)
            && finite(&tilt)
            && finite(&tilt_ref)
            && finite(&sim.shear_strain)
            && sim.box_virial_shear.is_finite())
        {
            return Err(Error::Restart(format!(
                "shear rate {shear_rate:?}, tilt {tilt:?} (at the build {tilt_ref:?}) and \
                 virial {:?}: finite numbers",
                sim.box_virial_shear.to_array()
            )));
        }
        use crate::boundary::domain::{TILT_AXES, TILT_NAMES};
        for (k, &(a, b)) in TILT_AXES.iter().enumerate() {
            if (shear_rate[k] != 0.0 || tilt[k] != 0.0) && !(periodic[a] && periodic[b]) {
                return Err(Error::Restart(format!(
                    "shear rate {} and tilt {} ({}) with a bounded axis: a tilt needs both of \
                     its axes periodic",
                    shear_rate[k], tilt[k], TILT_NAMES[k]
                )));
            }
            // (flips keep each tilt within half its edge)
            let edge = sim.domain.length(a);
            if tilt[k].abs() > 0.5 * edge * (1.0 + 1e-9) + 1e-300 {
                return Err(Error::Restart(format!(
                    "tilt {} = {:e} m: at most half the box length along axis {a}, {:e} m",
                    TILT_NAMES[k],
                    tilt[k],
                    0.5 * edge
                )));
            }
        }
    }
    if version >= 10 {
        for k in 0..nw {
            match r.u8()? {
                0 => {}
                1 => {
                    let (radius, inside, spin) = (r.f64()?, r.u8()?, r.f64()?);
                    let (pressing, torque) = (r.f64()?, r.f64()?);
                    let wall = &mut sim.walls[k];
                    let axis = (0..3).find(|&a| wall.normal.get(a) == 1.0);
                    let across = |a: usize| (0..3).filter(move |&b| b != a);
                    if !(radius.is_finite()
                        && radius > 0.0
                        && inside <= 1
                        && spin.is_finite()
                        && pressing.is_finite()
                        && torque.is_finite())
                    {
                        return Err(Error::Restart(format!(
                            "wall {k}: cylinder radius {radius:e} (finite, > 0), side code \
                             {inside} (0 or 1), spin {spin:e}, pressing force {pressing:e} and \
                             torque {torque:e} (finite)"
                        )));
                    }
                    match axis {
                        Some(a)
                            if wall.normal.norm2() == 1.0 && across(a).all(|b| !periodic[b]) => {}
                        _ => {
                            return Err(Error::Restart(format!(
                                "wall {k}: a cylinder's axis {:?} must be a unit vector of the \
                                 box with both cross axes bounded",
                                wall.normal.to_array()
                            )))
                        }
                    }
                    if !wall.origin.is_finite() {
                        return Err(Error::Restart(format!(
                            "wall {k}: a cylinder's point of its axis {:?}: finite numbers (m)",
                            wall.origin.to_array()
                        )));
                    }
                    wall.shape = WallShape::Cylinder {
                        radius,
                        inside: inside == 1,
                        spin,
                    };
                    wall.pressing = pressing;
                    wall.torque = torque;
                    // an inside one fits in the box across its axis (as `add_cylinder` asks)
                    let (r_now, a) = (wall.radius().unwrap_or(0.0), axis.unwrap_or(0));
                    if inside == 1
                        && across(a).any(|b| {
                            let c = wall.origin.get(b);
                            c - r_now < sim.domain.lo.get(b) || c + r_now > sim.domain.hi.get(b)
                        })
                    {
                        return Err(Error::Restart(format!(
                            "wall {k}: an inside cylinder of radius {r_now:e} m about {:?} does \
                             not fit in the box across its axis",
                            wall.origin.to_array()
                        )));
                    }
                    if wall.radius().is_none_or(|r| r.is_nan() || r <= 0.0) {
                        return Err(Error::Restart(format!(
                            "wall {k}: a cylinder of radius {radius:e} m moved by {:e} m: its \
                             radius now must be > 0",
                            wall.offset
                        )));
                    }
                }
                c => return Err(Error::Restart(format!("wall {k}: unknown shape code {c}"))),
            }
        }
    }
    if version >= 11 {
        let prune_skin = r.f64()?;
        if !(prune_skin.is_finite() && prune_skin >= 0.0) {
            return Err(Error::Restart(format!(
                "prune_skin {prune_skin:e} m: a finite length >= 0 (0: automatic)"
            )));
        }
        sim.prune_skin = prune_skin;
    }
    let meta = r.bytes()?;
    if r.at != payload.len() {
        return Err(Error::Restart("trailing bytes after the payload".into()));
    }
    if sim.list_valid
        && (sim.pos_ref.len() != n || sim.radius_ref.len() != n || sim.wall_ref.len() != nw)
    {
        return Err(Error::Restart("inconsistent rebuild reference".into()));
    }
    sim.particles = p;
    sim.time = time;
    sim.step = step;
    sim.skin = skin;
    sim.growth_rate = growth_rate;
    sim.gravity_work = gravity_work;
    sim.gravity = gravity;
    sim.allow_large_dt = allow_large_dt;
    sim.rng = rng;
    sim.rebuilds = rebuilds;
    sim.next_id = next_id;
    sim.strain_rate = strain_rate;
    sim.shear_rate = shear_rate;
    sim.domain.tilt = tilt;
    sim.tilt_ref = tilt_ref;
    sim.len_ref = len_ref;
    sim.a_max_ref = sim.radius_ref.iter().cloned().fold(0.0, f64::max);
    // a plane's point, and its normal, which `add_wall` keeps off the periodic axes (a plane
    // tilted towards one is not periodic itself); a cylinder's are checked with its shape (its
    // axis may be periodic: its cross axes are bounded)
    for (k, wall) in sim.walls.iter().enumerate().filter(|(_, w)| w.is_plane()) {
        if !wall.origin.is_finite() {
            return Err(Error::Restart(format!(
                "wall {k}: point {:?}: finite coordinates (m)",
                wall.origin.to_array()
            )));
        }
        if let Some(a) = (0..3).find(|&a| periodic[a] && wall.normal.get(a).abs() > 1e-12) {
            return Err(Error::Restart(format!(
                "wall {k}: normal {:?}: perpendicular to every periodic axis (its {} component \
                 must be 0: axis {a} is periodic)",
                wall.normal.to_array(),
                ["x", "y", "z"][a]
            )));
        }
    }
    // the minimum image's 2 (2 a_max + skin) along each periodic axis, as a rebuild asks: with
    // the radii the list was built with while it is valid (a rebuild checked it, and a box that
    // shrinks or shears is checked before each step), else with the radii now (the next step
    // rebuilds with them, and would refuse it)
    if n > 0 {
        let a_max = if sim.list_valid {
            sim.a_max_ref
        } else {
            sim.particles.radius.iter().cloned().fold(0.0, f64::max)
        };
        let s = if skin > 0.0 { skin } else { 0.2 * a_max };
        let need = 2.0 * (2.0 * a_max + s);
        let d = &sim.domain;
        if let Some(k) = (0..3).find(|&k| d.periodic[k] && d.width(k) < need * (1.0 - 1e-9)) {
            let what = match d.tilted() {
                true => format!("width across its faces, tilt {:?},", d.tilt),
                false => "length".to_string(),
            };
            return Err(Error::Restart(format!(
                "skin {s:e} m{}: at most L/2 - 2 a_max = {:e} m, since the periodic box along \
                 axis {k} ({what} L = {:e} m) must hold 2 (2 a_max + skin) = {need:e} m (a_max \
                 = {a_max:e} m)",
                if skin > 0.0 {
                    ""
                } else {
                    " (the default, 0.2 a_max)"
                },
                0.5 * d.width(k) - 2.0 * a_max,
                d.width(k)
            )));
        }
    }
    sim.refresh_params_pub();
    Ok((sim, meta))
}
