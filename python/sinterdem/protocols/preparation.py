"""Pressure sintering: sample preparation (review 3.2).

A loose cloud of spheres with Gaussian radii in a cuboid of six planar walls is loaded
hydrostatically by stress-controlled (servo) walls to p_s/sigma_0 = 0.04 (stage 1), then the
adhesion at every contact is set to kc/k2 = 1/5 and the wall stress is reduced to
p_s/sigma_0 = 4e-5 (stage 2). The prepared sample is saved as a restart that every uniaxial
and healing test starts from.

Choices where the spec is silent (see docs/protocols.md):
- radii: Gaussian, standard deviation 5 % of the mean, cut at 3 standard deviations;
- initial state: random non-overlapping placement in a cube of side 0.115 mm (the review's
  L, read as the initial cuboid), i.e. v0 = 0.34 for N = 1000;
- particle adhesion during stage 1: kc = 0 (the review: it hardly matters in compression);
- friction during stage 2: Table 2's mu = 1 (`relax_mu` sets another value for the
  relaxation only; the prepared sample gets Table 2's mu back before it is saved). The
  relaxation loses the weak contacts; with mu = 0 during it far fewer (see docs/protocols.md,
  "Differences to the review");
- servo walls: v = g (target - sigma_wall), g = L/(E_eff tau) with E_eff = sigma_0 and
  tau = 10 sound-crossing times (c = 2R sqrt(k1/m)); max_speed = 1e-3 L per crossing time
  (a maximal strain rate of 1e-3 per crossing time); target ramped over 40 crossing times;
- wall friction mu_wall = 0.01 acts on |f_n| (coulomb="abs_normal_force" for the walls): with
  Luding's adhesive-limit Coulomb, f_C = f_n + kc delta, the kc_pull = 20 k2 walls would have
  an effective friction of several hundred times f_n, i.e. act as glued, rough platens that
  shear the sample; `wall_coulomb="adhesive_limit"` restores the literal law;
- end of a stage: E_kin/E_el below a threshold (1e-7) after the ramp, and every wall within a
  tolerance of its target stress (1 % in stage 1, 20 % of the tiny stage-2 target).
"""
from __future__ import annotations

import math
import os
from pathlib import Path
from typing import Any, Dict, Mapping, Optional

import numpy as np

from .. import _core
from ..runner import energy_ratio, run_stage
from ..simulation import Servo, Simulation
from ..writers import Thermo, VTKSeries
from . import common as cm

AXES = "xyz"
WALL_NAMES = ("xlo", "xhi", "ylo", "yhi", "zlo", "zhi")

#: Defaults at the review's scale.
PAPER = dict(
    n=1000, radius=5e-6, width=0.05, box_side=1.15e-4, v0=None, kc1_k2=0.0, kc_k2=0.2,
    kc_pull_k2=20.0, mu_wall=0.01, wall_coulomb="abs_normal_force", prep_mu=0.0, relax_mu=None,
    p1=0.04, p2=4e-5, dt_frac=1.0 / 50, tau_crossings=10.0, strain_per_crossing=1e-3,
    ramp_crossings=40.0, release_crossings=0.0, ratio1=1e-7, ratio2=1e-7, tol1=0.01, tol2=0.2,
    max_steps1=3_000_000, max_steps2=3_000_000, check_every=2000, seed=1, material={},
)

#: A few hundred particles, coarser time step and looser criteria (tests, demo).
QUICK = dict(PAPER, n=300, box_side=None, v0=0.3, dt_frac=1.0 / 25, ratio1=1e-6, ratio2=1e-6,
             tol2=0.3, check_every=1000, max_steps1=400_000, max_steps2=400_000)


def config(scale: str = "paper", **overrides: Any) -> Dict[str, Any]:
    """The preparation parameters at `scale` ('paper' or 'quick') with overrides."""
    base = cm.scale_table(scale, {"paper": PAPER, "quick": QUICK})
    unknown = set(overrides) - set(base)
    if unknown:
        raise TypeError(f"unknown preparation parameter(s) {sorted(unknown)}")
    c = dict(base)
    c.update(overrides)
    _check_config(c)
    return c


def _check_config(c: Mapping[str, Any]) -> None:
    """The parameters the core would refuse with its own names (or an OverflowError)."""
    from ..errors import ParameterError

    def whole(v: Any) -> bool:
        return isinstance(v, (int, np.integer)) and not isinstance(v, bool)

    checks = (
        ("n", lambda v: whole(v) and v >= 1, "an integer >= 1 (number of particles)"),
        ("seed", lambda v: whole(v) and 0 <= v < 2**63, "an integer from 0 to 2**63 - 1"),
        ("width", lambda v: isinstance(v, (int, float)) and 0 <= v < 1 / 3,
         "a number with 0 <= width < 1/3 (radius std / mean; radii are cut at 3 std)"),
    )
    for key, ok, allowed in checks:
        if not ok(c[key]):
            raise ParameterError(f"parameter '{key}' = {c[key]!r} is invalid: allowed {allowed}")


STAGE2_KEYS = ("kc_k2", "p2", "ratio2", "tol2", "max_steps2", "release_crossings", "relax_mu")


def stage1_config(cfg: Mapping[str, Any]) -> Dict[str, Any]:
    """The parameters stage 1 depends on (its done-marker ignores the stage-2 ones)."""
    return {k: v for k, v in cfg.items() if k not in STAGE2_KEYS}


def _state(sim: Simulation, s0: float) -> Dict[str, Any]:
    c4 = sim.coordination(4)
    c2 = sim.coordination(2)
    e = sim.energies()
    return {
        "v": sim.volume_fraction(),
        "C": c4["C"],
        "C_no_rattlers": c4["C_no_rattlers"],
        "rattlers": c4["rattlers"],
        "C_no_rattlers_min2": c2["C_no_rattlers"],
        "rattlers_min2": c2["rattlers"],
        "p_sigma0": sim.pressure() / s0,
        "sigma_sigma0": (np.diag(sim.stress()) / s0).tolist(),
        "wall_stress_sigma0": {w.name: w.stress / s0 for w in sim.walls},
        "extent": [sim.extent(k) for k in range(3)],
        "energy_ratio": e["kinetic"] / e["elastic"] if e["elastic"] > 0 else math.inf,
        "time": sim.time,
        "step": sim.step,
    }


def _columns(s0: float):
    return [
        ("p_sigma0", "-", lambda s: s.pressure() / s0),
        ("wall_stress_sigma0", "-", lambda s: float(np.mean([w.stress for w in s.walls])) / s0),
        ("energy_ratio", "-", energy_ratio),
    ]


def build(cfg: Mapping[str, Any], threads: int = 1) -> Simulation:
    """The loose initial state with its six walls (servo motions set by `prepare`)."""
    mat = cm.material(cm.TABLE2, **dict(cfg.get("material", {})))
    r = float(cfg["radius"])
    n = int(cfg["n"])
    radii = np.frombuffer(_core.sample_radii("gaussian", n, r, cfg["width"] * r, 3.0, int(cfg["seed"])),
                          dtype=np.float64).copy()
    vs = float(np.sum(4.0 / 3.0 * math.pi * radii**3))
    side = cfg["box_side"] if cfg["box_side"] else (vs / cfg["v0"]) ** (1.0 / 3.0)
    lo, hi = (0.0, 0.0, 0.0), (side, side, side)
    pos = np.frombuffer(_core.random_loose(lo, hi, [False] * 3, radii.tobytes(), int(cfg["seed"])),
                        dtype=np.float64).reshape(-1, 3)
    sim = Simulation(box=(lo, hi), dt=1.0, periodic=False, seed=int(cfg["seed"]), threads=threads,
                     allow_large_dt=False)
    mu1 = mat.mu_s if cfg["prep_mu"] is None else float(cfg["prep_mu"])
    sim.add_species("grain", mat.replace(kc=cfg["kc1_k2"] * mat.k2, mu_s=mu1, mu_d=mu1))
    sim.add_particles(pos, radii)
    sim.dt = sim.contact_duration() * cfg["dt_frac"]
    wall_lat = mat.replace(kc=0.0, mu_s=cfg["mu_wall"], mu_d=cfg["mu_wall"], k_r=0.0, k_o=0.0,
                           mu_r=0.0, mu_o=0.0, coulomb=cfg["wall_coulomb"])
    wall_ax = wall_lat.replace(kc=cfg["kc_pull_k2"] * mat.k2)
    for ax in range(3):
        for sgn, tag in ((1.0, "lo"), (-1.0, "hi")):
            normal = [0.0, 0.0, 0.0]
            normal[ax] = sgn
            point = [0.0, 0.0, 0.0] if sgn > 0 else [side, side, side]
            sim.add_wall(normal, point, wall_ax if ax == 2 else wall_lat, name=f"{AXES[ax]}{tag}")
    s0 = cm.sigma0(mat, float(np.mean(radii)))  # (the spec's R_mean: the sample's, not the nominal R)
    tc = cm.crossing_time(1.0, r, mat.k1, mat.density)  # per metre of sample
    sim.meta["protocol"] = {
        "sigma0": s0, "R_mean": float(np.mean(radii)), "R_nominal": r, "k1": mat.k1, "k2": mat.k2,
        "crossing_time_per_m": tc, "material": mat.as_dict(), "kc_pull": wall_ax.kc,
        "gain": 1.0 / (s0 * cfg["tau_crossings"] * tc),
        "max_speed": cfg["strain_per_crossing"] / tc,
        "p1": cfg["p1"] * s0, "p2": cfg["p2"] * s0, "N": n,
    }
    return sim


def servo(sim: Simulation, target: float, start: float = 0.0, ramp_time: float = 0.0,
          walls=WALL_NAMES, gain: Optional[float] = None, max_speed: Optional[float] = None) -> None:
    """Puts the named walls under stress control with the sample's gain and speed limit."""
    p = sim.meta["protocol"]
    for name in walls:
        sim.wall(name).set_motion(Servo(target=target, gain=gain or p["gain"],
                                        max_speed=max_speed or p["max_speed"],
                                        ramp_time=ramp_time, start=start))


def _walls_at(sim: Simulation, target: float, tol: float) -> bool:
    return all(abs(w.stress - target) <= tol * abs(target) for w in sim.walls)


def _run(sim, outdir: Path, name: str, cfg, criterion, max_steps, min_steps, progress, append):
    s0 = sim.meta["protocol"]["sigma0"]
    th = Thermo(outdir / f"{name}.csv", sim, extra=_columns(s0), append=append)
    from ..simulation import Periodic

    trig = Periodic(int(cfg["check_every"]))
    sim.add_writer(th, trig)
    if not append:
        sim.prepare()  # computes on a fresh state need the neighbour list (engine: stress() panics)
        th.write(sim)
    try:
        res = run_stage(sim, name, max_steps=max_steps, criterion=criterion, target=1.0,
                        check_every=int(cfg["check_every"]), min_steps=min_steps,
                        progress=progress, checkpoint=outdir / f"{name}.ckpt",
                        criterion_name="criterion")
    finally:
        th.flush()
        sim.remove(th)
        th.close()
    return res


def prepare(outdir: os.PathLike, scale: str = "paper", progress: bool = True, resume: bool = True,
            threads: int = 1, vtk: bool = True, track_losses: bool = False,
            **overrides: Any) -> Dict[str, Any]:
    """Runs both stages of the pressure-sintering preparation in `outdir`.

    Writes stage1.csv, stage2.csv (time series), stage1.restart, prepared.restart,
    preparation.png, done.json (the done-marker with v, C, C without rattlers, stresses and
    timings of each stage) and, with vtk, ParaView files of both final states in vtk/.
    Finished stages are not recomputed when `resume` (and the configuration is the same);
    an interrupted stage continues from its checkpoint (<stage>.ckpt).
    track_losses: each stage books its dissipation by mechanism (about 2.5x the time per
    step): stage<k>.csv gets the E_diss_* columns, each stage's result `losses` (J, that
    stage's). The saved restarts do not track (a test from them turns it on when asked)."""
    outdir = Path(outdir)
    cfg = config(scale, **overrides)  # refuses bad parameters before the folder exists
    outdir.mkdir(parents=True, exist_ok=True)
    # the done-marker's key leaves out relax_mu when unset (markers made before it existed),
    # and track_losses when off (likewise)
    key = {k: v for k, v in cfg.items() if not (k == "relax_mu" and v is None)}
    if track_losses:
        key["track_losses"] = True
    done = cm.cached_result(outdir, key, resume)
    if done is not None and (outdir / "prepared.restart").exists():
        cm.log(progress, f"prepare: done already ({outdir / 'prepared.restart'})")
        return done
    clock = cm.timer()
    result: Dict[str, Any] = {"config": cfg, "restart": str(outdir / "prepared.restart")}

    # ---------------------------------------------------------------- stage 1
    cfg1 = stage1_config(cfg)
    if track_losses:
        cfg1["track_losses"] = True
    st1 = cm.cached_result(outdir, cfg1, resume, name="stage1.json")
    if st1 is not None and (outdir / "stage1.restart").exists():
        sim = Simulation.load(outdir / "stage1.restart", threads=threads)
        result["stage1"] = st1
    else:
        ck = outdir / "stage1.ckpt"
        append = bool(resume and ck.exists())
        if append:
            sim = Simulation.load(ck, threads=threads)
        else:
            sim = build(cfg, threads=threads)
            p = sim.meta["protocol"]
            ramp = cfg["ramp_crossings"] * p["crossing_time_per_m"] * sim.extent(0)
            p["ramp_time1"] = ramp
            servo(sim, p["p1"], 0.0, ramp)
            if track_losses:
                cm.track_losses_from_here(sim, "stage_losses_start")
        p = sim.meta["protocol"]
        target1 = p["p1"]
        ramp_steps = int(p["ramp_time1"] / sim.dt)

        def crit1(s):
            r = energy_ratio(s)
            return r / cfg["ratio1"] if _walls_at(s, target1, cfg["tol1"]) else math.inf

        cm.log(progress, f"prepare: stage 1, N={sim.n}, dt={sim.dt:.3g} s, "
                         f"p_s/sigma0={cfg['p1']}, gain={p['gain']:.3g} m/(s Pa), "
                         f"max_speed={p['max_speed']:.3g} m/s")
        t1 = cm.timer()
        s_start = sim.step
        r1 = _run(sim, outdir, "stage1", cfg, crit1, cfg["max_steps1"], max(0, ramp_steps - sim.step),
                  progress, append)
        st1 = _state(sim, p["sigma0"])
        st1.update(criterion_met=r1.met, steps=sim.step, wall_s=t1(),
                   ns_per_particle_step=cm.ns_per_particle_step(t1(), sim.step - s_start, sim.n))
        _end_tracking(sim, st1)
        sim.save(outdir / "stage1.restart")
        if vtk:
            VTKSeries(outdir / "vtk", prefix="stage1_").write(sim)
        cm.store_result(outdir, cfg1, st1, name="stage1.json")
        if ck.exists():
            ck.unlink()
        result["stage1"] = st1
    cm.log(progress, "prepare: stage 1: v={v:.4f} C={C:.3f} C*={C_no_rattlers:.3f} "
                     "p/sigma0={p_sigma0:.4g}".format(**result["stage1"]))

    # ---------------------------------------------------------------- stage 2
    p = sim.meta["protocol"]
    ck = outdir / "stage2.ckpt"
    append = bool(resume and ck.exists())
    if append:
        sim = Simulation.load(ck, threads=threads)
        p = sim.meta["protocol"]
    else:
        mat = sd_material(p)
        # back to the table's friction if stage 1 used another (or relax_mu during the
        # relaxation), then sinter: kc at all contacts
        mu2 = mat.mu_s if cfg.get("relax_mu") is None else float(cfg["relax_mu"])
        sim.set_pair_material(0, 0, sim.pair_material(0, 0).replace(mu_s=mu2, mu_d=mu2))
        p["healed_stage2"] = sim.heal(cfg["kc_k2"] * mat.k2, new_contacts=True)
        rel = cfg["release_crossings"] * p["crossing_time_per_m"] * sim.extent(0)
        servo(sim, p["p2"], p["p1"] if rel > 0 else 0.0, rel)
        p["stage2_start_step"] = sim.step
        p["release_time"] = rel
        if track_losses:
            cm.track_losses_from_here(sim, "stage_losses_start")
    target2 = p["p2"]
    rel_steps = int(p["release_time"] / sim.dt)

    def crit2(s):
        r = energy_ratio(s)
        return r / cfg["ratio2"] if _walls_at(s, target2, cfg["tol2"]) else math.inf

    t2 = cm.timer()
    s_start = sim.step
    cm.log(progress, f"prepare: stage 2, kc/k2={cfg['kc_k2']}, p_s/sigma0={cfg['p2']}")
    r2 = _run(sim, outdir, "stage2", cfg, crit2, cfg["max_steps2"],
              max(0, p["stage2_start_step"] + rel_steps - sim.step), progress, append)
    if cfg.get("relax_mu") is not None:  # the prepared sample has Table 2's friction
        mat = sd_material(p)
        sim.set_pair_material(0, 0, sim.pair_material(0, 0).replace(mu_s=mat.mu_s, mu_d=mat.mu_d))
    st2 = _state(sim, p["sigma0"])
    st2.update(criterion_met=r2.met, steps=sim.step - p["stage2_start_step"], wall_s=t2(),
               ns_per_particle_step=cm.ns_per_particle_step(t2(), sim.step - s_start, sim.n))
    _end_tracking(sim, st2)
    sim.meta["protocol"]["prepared"] = {"v": st2["v"], "C": st2["C"], "step": sim.step}
    sim.save(outdir / "prepared.restart")
    if vtk:
        VTKSeries(outdir / "vtk", prefix="prepared_").write(sim)
    if ck.exists():
        ck.unlink()
    result["stage2"] = st2
    result["N"] = sim.n
    result["dt"] = sim.dt
    result["sigma0"] = p["sigma0"]
    result["gain"] = p["gain"]
    result["max_speed"] = p["max_speed"]
    result["wall_s"] = clock()
    cm.log(progress, "prepare: stage 2: v={v:.4f} C={C:.3f} C*={C_no_rattlers:.3f} "
                     "C*(min 2)={C_no_rattlers_min2:.3f} p/sigma0={p_sigma0:.4g}".format(**st2))
    try:
        plot_preparation(outdir)
        result["figure"] = str(outdir / "preparation.png")
    except Exception as e:  # a figure must not lose a finished stage
        result["figure_error"] = repr(e)
    cm.store_result(outdir, key, result)
    return result


def _end_tracking(sim: Simulation, state: Dict[str, Any]) -> None:
    """A stage that tracked its losses: books them into its result and stops the tally, so
    that the saved sample runs at full speed."""
    if sim.track_losses:
        state["losses"] = cm.losses_since(sim, "stage_losses_start")
        sim.track_losses = False
        sim.meta.pop("stage_losses_start", None)


def contact_loss(stage1_restart: os.PathLike, prepared_restart: os.PathLike) -> Dict[str, Any]:
    """Which particle contacts of the compacted sample (end of stage 1) the relaxation (stage 2)
    loses, by their stage-1 normal force f relative to the mean <f>: the number of contacts at
    both ends, how many were kept, lost and made new, and the lost fraction in force classes
    f/<f> in [0, 0.25), [0.25, 0.5), [0.5, 1), [1, 2), [2, inf)."""
    def table(sim):
        sim.prepare()
        c = sim.contacts()
        pp = ~c["is_wall"]
        ids = sim.ids
        a, b = ids[c["i"][pp]].astype(np.int64), ids[c["j"][pp]].astype(np.int64)
        key = np.minimum(a, b) * (1 << 32) + np.maximum(a, b)
        return key, c["f_n"][pp], c["delta_max"][pp], int(np.sum(~pp))

    s1 = Simulation.load(stage1_restart)
    r_mean = float(np.mean(s1.radii))
    k1, f1, dm1, w1 = table(s1)
    k2, _, _, w2 = table(Simulation.load(prepared_restart))
    kept = np.isin(k1, k2)
    fm = float(np.mean(f1)) if len(f1) else math.nan
    edges = [0.0, 0.25, 0.5, 1.0, 2.0, math.inf]
    classes = []
    for lo, hi in zip(edges[:-1], edges[1:]):
        m = (f1 >= lo * fm) & (f1 < hi * fm)
        classes.append({"f_lo": lo, "f_hi": hi, "n": int(m.sum()),
                        "lost_fraction": float(np.mean(~kept[m])) if m.any() else math.nan})
    return {"n_stage1": int(len(k1)), "n_stage2": int(len(k2)), "kept": int(kept.sum()),
            "lost": int((~kept).sum()), "new": int(np.sum(~np.isin(k2, k1))),
            "wall_contacts_stage1": w1, "wall_contacts_stage2": w2,
            "f_lost_over_mean": float(np.mean(f1[~kept]) / fm) if (~kept).any() else math.nan,
            "f_kept_over_mean": float(np.mean(f1[kept]) / fm) if kept.any() else math.nan,
            "delta_max_lost_R": float(np.mean(dm1[~kept])) / r_mean if (~kept).any() else math.nan,
            "delta_max_kept_R": float(np.mean(dm1[kept])) / r_mean if kept.any() else math.nan,
            "classes": classes}


def sd_material(p: Mapping[str, Any]):
    from ..material import Material

    return Material(**p["material"])


def plot_preparation(outdir: os.PathLike) -> str:
    """preparation.png: volume fraction, pressure and energy ratio against time, both stages."""
    from ..io.timeseries import read_csv

    outdir = Path(outdir)
    fig, ax = cm.new_figure(9, 3.2, ncols=3)
    for name, style in (("stage1", "-"), ("stage2", "-")):
        f = outdir / f"{name}.csv"
        if not f.exists():
            continue
        d, _ = read_csv(f)
        t = np.asarray(d["time"]) * 1e6
        ax[0, 0].plot(t, d["volume_fraction"], style, label=name)
        ax[0, 1].semilogy(t, np.maximum(np.abs(d["p_sigma0"]), 1e-7), style, label=f"{name} p")
        ax[0, 1].semilogy(t, np.maximum(np.abs(d["wall_stress_sigma0"]), 1e-7), ":", label=f"{name} walls")
        r = np.asarray(d["energy_ratio"], dtype=float)
        ax[0, 2].semilogy(t, np.where(np.isfinite(r) & (r > 0), r, np.nan), style, label=name)
    ax[0, 0].set(xlabel="t [us]", ylabel="v")
    ax[0, 1].set(xlabel="t [us]", ylabel="stress / sigma_0")
    ax[0, 2].set(xlabel="t [us]", ylabel="E_kin / E_el")
    for a in ax[0]:
        a.legend(fontsize=7)
    return cm.save_figure(fig, outdir / "preparation.png")
