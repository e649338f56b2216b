"""Uniaxial compression and tension of a prepared sample (review 3.3, Fig. 3).

The top z wall ("zhi") follows a cosine ramp u(t) = A (1 - cos(pi t/T))/2 along its normal
(A = eps_max L0; A > 0 moves it into the sample: compression; A < 0: tension), the bottom z
wall is fixed, the four lateral walls keep the small confining stress of preparation stage 2
by servo control. The ramp period follows from the largest strain rate:
max d(eps)/dt = pi |eps_max| / (2 T) = `rate`.

Measured: strain eps = (L0 - L)/L0 (positive = compression), the axial stress as the mean
normal stress on the two z walls (force / lateral area from the lateral walls' box), and the
volume-average sigma_zz, both / sigma_0 (compression positive). From each curve: peak
stress, strain at the peak and the initial stiffness C_i (slope of the initial linear part,
see common.curve_analysis).
"""
from __future__ import annotations

import math
import os
from pathlib import Path
from typing import Any, Callable, Dict, List, Mapping, Optional, Sequence, Tuple

import numpy as np

from ..errors import ParameterError
from ..runner import energy_ratio, run_stage
from ..simulation import CosineRamp, Fixed, Periodic, Simulation
from ..writers import Thermo, VTKSeries
from . import common as cm
from .preparation import _run as _run_stage_with_thermo
from .preparation import _walls_at, servo

LATERAL = ("xlo", "xhi", "ylo", "yhi")

#: Defaults at the review's scale: ramp amplitudes and the maximal strain rate (1/s).
#: relax_*: the relaxation at p_s after kc is lowered (the preparation's stage-2 criterion).
PAPER = dict(eps_max={"compression": 0.08, "tension": 0.04}, rate=500.0, rows=400,
             relax_ratio=1e-7, relax_tol=0.2, relax_max_steps=3_000_000, relax_check_every=2000)
#: Coarser: fewer rows, faster ramp, looser relaxation (demo and tests).
QUICK = dict(eps_max={"compression": 0.08, "tension": 0.04}, rate=2000.0, rows=200,
             relax_ratio=1e-6, relax_tol=0.3, relax_max_steps=400_000, relax_check_every=1000)

MODES = ("compression", "tension")

#: The lateral walls' servo gain during the loading, as a multiple of the preparation's (which
#: relaxes a stress error in 10 sound-crossing times). At 1 the walls lag the sample's lateral
#: expansion by several p_s (quick compression at 2000/s: median 11.5 p_s, the peak 0.0074
#: against 0.0049 at 30); at 30 the median is 1.4 p_s, some 13 times below the servo's
#: discrete stability limit (about 390 for Table 2's stiffnesses and time step; 100 ran
#: stable). docs/protocols.md, "Servo gains".
LATERAL_GAIN = 30.0


def _lateral_gain(v: Any) -> float:
    try:
        g = float(v)
    except (TypeError, ValueError):
        g = math.nan
    if isinstance(v, bool) or not (math.isfinite(g) and g > 0):
        raise ParameterError(f"lateral_gain = {v!r} is invalid: allowed a finite number > 0 (the lateral "
                             f"walls' servo gain over the preparation's; default {LATERAL_GAIN:g})")
    return g


def _sign(mode: str) -> float:
    if mode not in MODES:
        raise ParameterError(f"mode = {mode!r} is invalid: allowed 'compression' or 'tension'")
    return 1.0 if mode == "compression" else -1.0


def axial_stress(sim: Simulation) -> float:
    """Mean normal stress on the two z walls, Pa (compressive positive)."""
    return 0.5 * (sim.wall("zlo").stress + sim.wall("zhi").stress)


def strain(sim: Simulation) -> float:
    return (sim.meta["loading"]["L0"] - sim.extent(2)) / sim.meta["loading"]["L0"]


def columns(sim: Simulation) -> List[Tuple[str, str, Callable]]:
    s0 = sim.meta["protocol"]["sigma0"]
    return [
        ("strain", "-", strain),
        ("sigma_axial", "Pa", axial_stress),
        ("sigma_axial_sigma0", "-", lambda s: axial_stress(s) / s0),
        ("sigma_top_sigma0", "-", lambda s: s.wall("zhi").stress / s0),
        ("sigma_bottom_sigma0", "-", lambda s: s.wall("zlo").stress / s0),
        ("sigma_zz_sigma0", "-", lambda s: float(s.stress()[2, 2]) / s0),
        ("lateral_stress_sigma0", "-", lambda s: float(np.mean([s.wall(n).stress for n in LATERAL])) / s0),
        ("kc_mean_k2", "-", lambda s: _kc_mean(s)),
    ]


def _kc_mean(sim: Simulation) -> float:
    c = sim.contacts()
    pp = ~c["is_wall"]
    k2 = sim.meta["protocol"]["k2"]
    return float(np.mean(c["kc"][pp]) / k2) if np.any(pp) else 0.0


#: What a prepared sample's restart carries (preparation.build and prepare write them).
SAMPLE_KEYS = ("sigma0", "k2", "p2", "gain", "max_speed")
SAMPLE_WALLS = LATERAL + ("zlo", "zhi")


def sample_problem(sim: Simulation) -> Optional[str]:
    """Why `sim` cannot be loaded as a prepared sample (None: it can)."""
    p = sim.meta.get("protocol")
    if not isinstance(p, dict):
        return "it has no preparation record (restart metadata 'protocol')"
    missing = [k for k in SAMPLE_KEYS if k not in p]
    if missing:
        return f"its preparation record lacks {', '.join(missing)}"
    names = {w.name for w in sim.walls}
    walls = [w for w in SAMPLE_WALLS if w not in names]
    if walls:
        return f"it lacks the walls {', '.join(walls)}"
    return None


def _refuse_sample(path: os.PathLike, why: str, name: str) -> None:
    raise ParameterError(
        f"{name} = '{path}' is not a prepared sample: {why}; allowed: the prepared.restart that "
        f"`sinterdem prepare` (preparation.prepare) writes, not a `sinterdem run` restart")


def check_sample(path: os.PathLike, name: str = "prepared") -> None:
    """Refuses (ParameterError naming `name`) a restart that is not a prepared sample; a
    missing or corrupt file raises RestartError."""
    why = sample_problem(Simulation.load(path))
    if why:
        _refuse_sample(path, why, name)


def relax_needed(sim: Simulation, kc_k2: Optional[float]) -> bool:
    """Whether setting kc/k2 = `kc_k2` on the prepared sample `sim` lowers its kc: then the
    contacts held in tension by the old kc lose part of their pull at once and the sample
    swells out of equilibrium (kc/k2 = 0.05: the axial stress jumps by a quarter of the later
    peak), so it is relaxed at p_s before the loading. A raised kc changes no force."""
    if kc_k2 is None:
        return False
    return kc_k2 * sim.meta["protocol"]["k2"] < sim.pair_material().kc * (1.0 - 1e-12)


def relax_at_ps(sim: Simulation, outdir: Path, name: str, base: Mapping[str, Any], progress: bool,
                append: bool) -> Dict[str, Any]:
    """All six walls under stress control at p_s until E_kin/E_el < relax_ratio with every wall
    within relax_tol of p_s (as at the end of the preparation); writes <name>_relax.csv."""
    p = sim.meta["protocol"]
    target = p["p2"]
    if not append:
        servo(sim, target)
        sim.meta["relax"] = {"step0": sim.step}

    def criterion(s):
        r = energy_ratio(s)
        return r / base["relax_ratio"] if _walls_at(s, target, base["relax_tol"]) else math.inf

    clock = cm.timer()
    r = _run_stage_with_thermo(sim, outdir, f"{name}_relax", {"check_every": base["relax_check_every"]},
                               criterion, int(base["relax_max_steps"]), 0, progress, append)
    rec = sim.meta["relax"]
    rec.update(steps=sim.step - rec["step0"], met=bool(r.met), energy_ratio=energy_ratio(sim),
               wall_s=clock(), v=sim.volume_fraction(), C=sim.coordination()["C"])
    return rec


def start_loading(sim: Simulation, mode: str, eps_max: float, rate: float, rows: int = 400,
                  lateral_gain: float = LATERAL_GAIN) -> Dict[str, Any]:
    """Sets the walls' motions of the uniaxial test and records the loading in sim.meta;
    `lateral_gain`: the lateral servo's gain over the preparation's (`LATERAL_GAIN`)."""
    sgn = _sign(mode)
    p = sim.meta["protocol"]
    l0 = sim.extent(2)
    amp = sgn * abs(eps_max) * l0
    period = math.pi * abs(eps_max) / (2.0 * rate)
    sim.wall("zlo").set_motion(Fixed())
    sim.wall("zhi").set_motion(CosineRamp(amplitude=amp, period=period))
    servo(sim, p["p2"], walls=LATERAL, gain=lateral_gain * p["gain"])
    nsteps = int(math.ceil(period / sim.dt))
    load = {
        "mode": mode, "sign": sgn, "eps_max": sgn * abs(eps_max), "rate": rate, "L0": l0,
        "amplitude": amp, "period": period, "t0": sim.time, "step0": sim.step,
        "step_end": sim.step + nsteps, "every": max(1, nsteps // max(1, int(rows))),
        "lateral_gain": lateral_gain,
    }
    sim.meta["loading"] = load
    return load


def step_at_strain(sim: Simulation, eps: float) -> int:
    """The step at which the ramp reaches strain `eps` (same sign as the loading)."""
    ld = sim.meta["loading"]
    x = eps / ld["eps_max"]
    if not 0.0 <= x <= 1.0:
        raise ValueError(f"strain {eps} is outside the ramp [0, {ld['eps_max']}]")
    t = ld["period"] / math.pi * math.acos(1.0 - 2.0 * x)
    return ld["step0"] + int(round(t / sim.dt))


Event = Tuple[int, Callable[[Simulation], None]]


def run_loading(sim: Simulation, outdir: Path, name: str, events: Sequence[Event] = (),
                progress: bool = True, append: bool = False, until_step: Optional[int] = None,
                updaters: Sequence[Tuple[Callable, int]] = ()) -> Dict[str, Any]:
    """Advances the loading to its end (or `until_step`), writing <name>.csv every
    `every` steps, running each event callback exactly at its step (events at or before the
    current step are skipped: already done), and `updaters` (callable, period) meanwhile."""
    ld = sim.meta["loading"]
    end = int(until_step if until_step is not None else ld["step_end"])
    th = Thermo(outdir / f"{name}.csv", sim, extra=columns(sim), append=append)
    sim.add_writer(th, Periodic(int(ld["every"])))
    ups = []
    for fn, period in updaters:
        sim.add_updater(fn, Periodic(int(period)))
        ups.append(fn)
    if not append:
        sim.prepare()
        th.write(sim)
    ck = outdir / f"{name}.ckpt"
    # the step of the last event done, in the restart's metadata: a run interrupted at an
    # event's step, before the event, runs it on resume (it was once skipped, losing its restart)
    done_key = f"event_done:{name}"
    try:
        if not append:
            first = sim.step  # events at the start run now
        else:
            # (a restart is written within a stretch between events, never at a done event's
            # step, so an event at the restart's step is still to do)
            first = sim.step + 1 if ld.get(done_key) == sim.step else sim.step
        todo = sorted(((s, f) for s, f in events if first <= s <= end), key=lambda x: x[0])
        stops = [s for s, _ in todo] + [end]
        for k, stop in enumerate(stops):
            n = stop - sim.step
            if n > 0:
                run_stage(sim, name, max_steps=n, check_every=max(int(ld["every"]), 1000),
                          progress=progress, checkpoint=ck, checkpoint_every_s=300.0)
            if k < len(todo):
                todo[k][1](sim)
                th.write(sim)
                ld[done_key] = sim.step
    finally:
        th.flush()
        sim.remove(th)
        th.close()
        for fn in ups:
            sim.remove(fn)
    if ck.exists():
        ck.unlink()
    return ld


def read_curve(path: os.PathLike) -> Dict[str, np.ndarray]:
    from ..io.timeseries import read_csv

    d, _ = read_csv(path)
    return d


def analyse(curve: Mapping[str, np.ndarray], sign: float, start_strain: Optional[float] = None) -> Dict[str, Any]:
    """Peak, strain at peak and initial stiffness of the wall-stress and volume-average curves
    (only after `start_strain` if given: the part after healing)."""
    e = np.asarray(curve["strain"], dtype=float)
    k = 0
    if start_strain is not None:
        after = np.nonzero(sign * e >= sign * start_strain - 1e-12)[0]
        k = int(after[0]) if len(after) else len(e)
    out = {}
    for key, col in (("wall", "sigma_axial_sigma0"), ("volume", "sigma_zz_sigma0")):
        out[key] = cm.curve_analysis(e, curve[col], sign, start_index=k)
    a = out["wall"]
    return {"peak_sigma0": a["peak"], "strain_at_peak": a["strain_at_peak"],
            "peak_at_end": a["peak_at_end"], "no_strength": a["no_strength"],
            "stiffness_sigma0": a["stiffness"], "peak_volume_sigma0": out["volume"]["peak"],
            "strain_at_peak_volume": out["volume"]["strain_at_peak"],
            "stiffness_volume_sigma0": out["volume"]["stiffness"],
            "final_sigma0": float(curve["sigma_axial_sigma0"][-1]) if len(e) else math.nan,
            "final_strain": float(e[-1]) if len(e) else math.nan}


def restart_name(eps: float) -> str:
    return f"eps_{float(eps) + 0.0:+.5f}.restart"  # + 0.0: no "-0.00000"


def uniaxial(prepared: os.PathLike, outdir: os.PathLike, mode: str = "compression",
             kc_k2: Optional[float] = None, eps_max: Optional[float] = None,
             rate: Optional[float] = None, scale: str = "paper", save_at: Sequence[float] = (),
             save_grid: int = 0, rows: Optional[int] = None, progress: bool = True,
             resume: bool = True, threads: int = 1, vtk: bool = False,
             name: str = "uniaxial", relax: Optional[bool] = None,
             track_losses: bool = False, lateral_gain: float = LATERAL_GAIN) -> Dict[str, Any]:
    """Uniaxial compression or tension of the prepared sample (restart `prepared`) in `outdir`.

    kc_k2: set kc/k2 at all particle contacts (and for new ones) before loading (None: keep
    the sample's, 1/5); eps_max: ramp amplitude (default per mode); rate: maximal strain rate
    1/s; save_at: strains at which to save restarts (restarts/eps_+0.01000.restart);
    save_grid: additionally save that many equally spaced strains over the ramp.
    relax: relax the sample at p_s (all six walls under stress control, the preparation's
    stage-2 criterion) after setting kc and before loading; None (default): exactly when
    kc_k2 lowers the sample's kc (see `relax_needed`); writes <name>_relax.csv.
    track_losses: book the dissipation by mechanism from the relaxation (or the loading) on
    (`Simulation.track_losses`; about 2.5x the time per step): <name>.csv gets the
    E_diss_viscous, _friction, _plastic and _background columns, the result `losses` (those
    of this run, J).
    lateral_gain: the lateral walls' servo gain during the loading over the preparation's
    (`LATERAL_GAIN`, 30; 1 was the default until 2026-12-21, when the walls lagged by several
    p_s); > 0.
    Writes <name>.csv (time series with strain/stress columns), <name>.png, done.json (done-marker with the results)."""
    outdir = Path(outdir)
    base = cm.scale_table(scale, {"paper": PAPER, "quick": QUICK})
    sgn = _sign(mode)
    eps_max = float(eps_max if eps_max is not None else base["eps_max"][mode])
    rate = float(rate if rate is not None else base["rate"])
    rows = int(rows if rows is not None else base["rows"])
    lateral_gain = _lateral_gain(lateral_gain)
    grid = [sgn * abs(eps_max) * (i + 1) / (save_grid + 1) for i in range(save_grid)] if save_grid else []
    saves = sorted({round(sgn * abs(float(e)), 6) for e in list(save_at) + grid}, key=abs)
    sample = Simulation.load(prepared, threads=threads)
    why = sample_problem(sample)
    if why:
        _refuse_sample(prepared, why, "prepared")
    relax = relax_needed(sample, kc_k2) if relax is None else bool(relax)
    # (the sample's identity too: a new sample prepared at the same path is another run)
    cfg = {"prepared": str(Path(prepared).resolve()), "prepared_id": cm.restart_identity(prepared),
           "mode": mode, "kc_k2": kc_k2, "eps_max": eps_max, "rate": rate, "rows": rows, "saves": saves,
           "name": name, "lateral_gain": lateral_gain}
    if relax:  # (left out otherwise: the done-markers of runs without it stay valid)
        cfg["relax"] = {k: base[k] for k in ("relax_ratio", "relax_tol", "relax_max_steps", "relax_check_every")}
    if track_losses:  # (likewise)
        cfg["track_losses"] = True
    done = cm.cached_result(outdir, cfg, resume)
    if done is not None:
        cm.log(progress, f"uniaxial {name}: done already")
        return done
    clock = cm.timer()
    ck = outdir / f"{name}.ckpt"
    rck = outdir / f"{name}_relax.ckpt"
    append = bool(resume and ck.exists())
    outdir.mkdir(parents=True, exist_ok=True)  # only once the sample and options are accepted
    if append:
        sim = Simulation.load(ck, threads=threads)
    else:
        relax_append = bool(relax and resume and rck.exists())
        if relax_append:
            sim = Simulation.load(rck, threads=threads)
        else:
            sim = sample
            if kc_k2 is not None:
                sim.heal(kc_k2 * sim.meta["protocol"]["k2"], new_contacts=True)
            sim.meta["kc_k2"] = kc_k2 if kc_k2 is not None else sim.pair_material().kc / sim.meta["protocol"]["k2"]
            if track_losses:
                cm.track_losses_from_here(sim, "losses_start")
        if relax:
            rec = relax_at_ps(sim, outdir, name, base, progress, relax_append)
            cm.log(progress, f"uniaxial {name}: relaxed at p_s after kc/k2 -> {sim.meta['kc_k2']}: "
                             f"{rec['steps']} steps, E_kin/E_el={rec['energy_ratio']:.3g}, v={rec['v']:.4f}, "
                             f"C={rec['C']:.3f}" + ("" if rec["met"] else " (criterion not met)"))
        start_loading(sim, mode, eps_max, rate, rows, lateral_gain)
        if rck.exists():
            rck.unlink()
    del sample
    rdir = outdir / "restarts"
    saved: Dict[str, str] = {}

    def saver(eps):
        def f(s):
            rdir.mkdir(exist_ok=True)
            path = rdir / restart_name(eps)
            s.save(path)
        return f

    events = [(step_at_strain(sim, e), saver(e)) for e in saves]
    for e in saves:
        saved[f"{e:+.6f}"] = str(rdir / restart_name(e))
    step0 = sim.step
    cm.log(progress, f"uniaxial {name}: {mode}, kc/k2={sim.meta['kc_k2']}, eps_max={eps_max}, "
                     f"rate={rate}/s, {sim.meta['loading']['step_end'] - sim.step} steps, N={sim.n}")
    run_loading(sim, outdir, name, events, progress=progress, append=append)
    if vtk:
        VTKSeries(outdir / "vtk", prefix=f"{name}_end_").write(sim)
    sim.save(outdir / "final.restart")
    curve = read_curve(outdir / f"{name}.csv")
    res = analyse(curve, sgn)
    wall = clock()
    res.update(mode=mode, kc_k2=sim.meta["kc_k2"], eps_max=sgn * eps_max, rate=rate, N=sim.n,
               L0=sim.meta["loading"]["L0"], period=sim.meta["loading"]["period"],
               steps=sim.meta["loading"]["step_end"] - sim.meta["loading"]["step0"],
               csv=str(outdir / f"{name}.csv"), restarts=saved, final_restart=str(outdir / "final.restart"),
               wall_s=wall, ns_per_particle_step=cm.ns_per_particle_step(wall, sim.step - step0, sim.n),
               v_end=sim.volume_fraction(), C_end=sim.coordination()["C"])
    if "relax" in sim.meta:
        res["relax"] = {k: sim.meta["relax"][k] for k in ("steps", "met", "energy_ratio", "wall_s", "v", "C")}
    if sim.track_losses:
        res["losses"] = cm.losses_since(sim, "losses_start")
    try:
        plot_curves(outdir / f"{name}.png", [(f"kc/k2={res['kc_k2']:g}", curve, {})])
    except Exception as e:  # noqa: BLE001
        res["figure_error"] = repr(e)
    cm.store_result(outdir, cfg, res)
    cm.log(progress, f"uniaxial {name}: peak {res['peak_sigma0']:.4g} sigma0 at eps {res['strain_at_peak']:.4g}, "
                     f"C_i {res['stiffness_sigma0']:.3g} sigma0 ({wall:.1f} s)")
    return res


def plot_curves(path: os.PathLike, curves, title: str = "", volume: bool = False,
                marks: Sequence[Tuple[float, float]] = ()) -> str:
    """Stress-strain plot: curves = [(label, curve dict, matplotlib kwargs)]."""
    fig, ax = cm.new_figure()
    a = ax[0, 0]
    for label, c, kw in curves:
        a.plot(c["strain"], c["sigma_axial_sigma0"], label=label, **kw)
        if volume:
            a.plot(c["strain"], c["sigma_zz_sigma0"], ":", color=a.lines[-1].get_color(), lw=0.8)
    for e, s in marks:
        a.plot([e], [s], "o", color="m", ms=5)
    a.axhline(0, color="k", lw=0.5)
    a.set(xlabel="axial strain  (L0 - L)/L0", ylabel="axial stress / sigma_0", title=title)
    a.grid(alpha=0.3)
    a.legend(fontsize=7)
    return cm.save_figure(fig, path)


def convergence(prepared: os.PathLike, outdir: os.PathLike, mode: str = "compression",
                rate: Optional[float] = None, factor: float = 0.5, scale: str = "paper",
                kc_k2: Optional[float] = None, progress: bool = True, resume: bool = True,
                threads: int = 1, eps_max: Optional[float] = None, save_at: Sequence[float] = (),
                vtk: bool = False, relax: Optional[bool] = None, track_losses: bool = False,
                lateral_gain: float = LATERAL_GAIN) -> Dict[str, Any]:
    """The quasi-static check: the same test at `rate` and factor*rate (each with `eps_max`,
    `save_at`, `vtk` as in `uniaxial`); returns both peaks, strains at peak and initial
    stiffnesses and their relative changes (convergence.json, convergence.png)."""
    outdir = Path(outdir)
    base = cm.scale_table(scale, {"paper": PAPER, "quick": QUICK})
    rate = float(rate if rate is not None else base["rate"])
    kw = dict(mode=mode, kc_k2=kc_k2, scale=scale, progress=progress, resume=resume, threads=threads,
              eps_max=eps_max, save_at=save_at, vtk=vtk, relax=relax, track_losses=track_losses,
              lateral_gain=lateral_gain)
    a = uniaxial(prepared, outdir / "rate_1", rate=rate, **kw)
    b = uniaxial(prepared, outdir / "rate_half", rate=rate * factor, **kw)

    def rel(k):
        return (b[k] - a[k]) / a[k] if a[k] else math.nan

    res = {"mode": mode, "rate": rate, "rate_slow": rate * factor,
           "peak": a["peak_sigma0"], "peak_slow": b["peak_sigma0"], "rel_change_peak": rel("peak_sigma0"),
           "strain_at_peak": a["strain_at_peak"], "strain_at_peak_slow": b["strain_at_peak"],
           "rel_change_strain_at_peak": rel("strain_at_peak"),
           "stiffness": a["stiffness_sigma0"], "stiffness_slow": b["stiffness_sigma0"],
           "rel_change_stiffness": rel("stiffness_sigma0")}
    try:
        plot_curves(outdir / "convergence.png", [(f"rate {rate:g}/s", read_curve(a["csv"]), {}),
                                                 (f"rate {rate * factor:g}/s", read_curve(b["csv"]), {"ls": "--"})],
                    title=f"rate check, {mode}")
    except Exception as e:  # noqa: BLE001
        res["figure_error"] = repr(e)
    cm.write_json(outdir / "convergence.json", res)
    return res
