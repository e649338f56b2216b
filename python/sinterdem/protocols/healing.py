"""Self-healing under uniaxial loading (review 3.4, Fig. 4; Herbst and Luding 2008).

The weak sample (kc/k2 = 1/5) is loaded; at each healing strain eps_SH a restart is saved
along this unhealed run, and every healing branch starts from its restart: heal, continue
the same ramp to its end. Healing is instantaneous (the loading is stopped for no time; in
the quasi-static limit this is the same as stopping, healing and resuming).

- global healing (where="all"): kc at every existing particle contact is set to the healed
  value (compression kc/k2 = 1, tension 20); by default the healed value also becomes the
  material's, so contacts that form later are healed too (new_contacts=True; this is what
  makes the branches converge to the strong envelope; False heals existing contacts only);
- local healing (where="near_tensile_limit"): only contacts with f_hys <= fraction * f_min
  (in tension, near their tensile limit) heal, once at eps_SH, or repeatedly every
  `repeat_every` steps from eps_SH on (new_contacts=False).

References: the unhealed weak sample and the strong sample healed at zero strain.
"""
from __future__ import annotations

import hashlib
import os
from pathlib import Path
from typing import Any, Dict, List, Mapping, Optional, Sequence

import numpy as np

from ..errors import ParameterError
from ..simulation import Simulation
from ..writers import VTKSeries
from . import common as cm
from . import efficiency as eff
from . import uniaxial as ux

HEALED = {"compression": 1.0, "tension": 20.0}
#: The review's healing strains.
STRAINS = {"compression": [0.019, 0.022, 0.026, 0.045], "tension": [-0.003, -0.005, -0.007]}


def heal_branch(restart: os.PathLike, outdir: os.PathLike, kc_k2: float, where: str = "all",
                fraction: float = 0.0, repeat_every: int = 0, new_contacts: Optional[bool] = None,
                walls: bool = False, name: str = "healed", progress: bool = True,
                resume: bool = True, threads: int = 1, vtk: bool = False,
                track_losses: bool = False) -> Dict[str, Any]:
    """One healing branch: loads `restart` (a state along a uniaxial ramp), heals, continues
    the ramp to its end. Writes <name>.csv, done.json; returns the analysis of the part after
    healing (peak_after_sigma0, strain_at_peak_after) and of the whole curve.

    track_losses: book the dissipation by mechanism from the healing on (a restart of a
    tracked loading tracks already): <name>.csv gets the E_diss_* columns (all booked along
    the ramp), the result `losses` (those of the branch, from the healing on, J)."""
    outdir = Path(outdir)
    if new_contacts is None:
        new_contacts = where == "all"
    # (the restart's identity too: a loading recomputed with other options saves its states at
    # the same paths)
    cfg = {"restart": str(Path(restart).resolve()), "restart_id": cm.restart_identity(restart),
           "kc_k2": kc_k2, "where": where, "fraction": fraction,
           "repeat_every": int(repeat_every), "new_contacts": bool(new_contacts), "walls": walls, "name": name}
    if track_losses:  # (left out otherwise: the done-markers of runs without it stay valid)
        cfg["track_losses"] = True
    done = cm.cached_result(outdir, cfg, resume)
    if done is not None:
        return done
    clock = cm.timer()
    ck = outdir / f"{name}.ckpt"
    append = bool(resume and ck.exists())
    sim = Simulation.load(ck if append else restart, threads=threads)
    if not append and not {"protocol", "loading"} <= set(sim.meta):
        raise ParameterError(f"restart = '{restart}' is not a state along a uniaxial ramp (its "
                             "metadata has no 'loading'): allowed a restart that `uniaxial` saved "
                             "(restarts/eps_*.restart, --save-at)")
    k2 = sim.meta["protocol"]["k2"]
    kc = kc_k2 * k2
    ld = sim.meta["loading"]
    if not append:
        eps_h = ux.strain(sim)
        if track_losses or sim.track_losses:  # (healing itself dissipates nothing)
            cm.track_losses_from_here(sim, "heal_losses_start")
        sim.meta["heal"] = {"eps": eps_h, "step": sim.step, "kc_k2": kc_k2, "where": where,
                            "n_healed": sim.heal(kc, where=where, fraction=fraction, walls=walls,
                                                 new_contacts=new_contacts)}
    eps_h = sim.meta["heal"]["eps"]
    step0 = sim.step
    updaters = []
    if repeat_every and where != "all":
        def reheal(s):
            s.meta["heal"]["n_healed"] += s.heal(kc, where=where, fraction=fraction, walls=walls)
        updaters.append((reheal, int(repeat_every)))
    outdir.mkdir(parents=True, exist_ok=True)  # only once the restart and options are accepted
    cm.log(progress, f"heal {name}: at eps={eps_h:+.5f}, kc/k2 -> {kc_k2} ({where}), "
                     f"{sim.meta['heal']['n_healed']} contacts healed")
    ux.run_loading(sim, outdir, name, progress=progress, append=append, updaters=updaters)
    if vtk:
        VTKSeries(outdir / "vtk", prefix=f"{name}_end_").write(sim)
    sim.save(outdir / "final.restart")
    curve = ux.read_curve(outdir / f"{name}.csv")
    after = ux.analyse(curve, ld["sign"], start_strain=eps_h)
    wall = clock()
    res = {"eps_heal": eps_h, "kc_k2": kc_k2, "where": where, "fraction": fraction,
           "repeat_every": repeat_every, "n_healed": sim.meta["heal"]["n_healed"],
           "peak_after_sigma0": after["peak_sigma0"], "strain_at_peak_after": after["strain_at_peak"],
           "peak_after_at_end": after["peak_at_end"],
           "final_sigma0": after["final_sigma0"], "mode": ld["mode"],
           "csv": str(outdir / f"{name}.csv"), "final_restart": str(outdir / "final.restart"),
           "wall_s": wall, "ns_per_particle_step": cm.ns_per_particle_step(wall, sim.step - step0, sim.n)}
    if sim.track_losses:
        res["losses"] = cm.losses_since(sim, "heal_losses_start")
    cm.store_result(outdir, cfg, res)
    cm.log(progress, f"heal {name}: peak after healing {res['peak_after_sigma0']:.4g} sigma0 "
                     f"at eps {res['strain_at_peak_after']:.4g} ({wall:.1f} s)")
    return res


def _loading_key(outdir: Path) -> Optional[str]:
    """A short digest of the done-marker key of the uniaxial run in `outdir`."""
    rec = cm.read_json(outdir / "done.json")
    key = rec.get("config_key") if isinstance(rec, dict) else None
    return hashlib.sha1(key.encode()).hexdigest()[:16] if isinstance(key, str) else None


def run_branch(config: Dict[str, Any], outdir: str) -> Dict[str, Any]:
    """Sweep runner: one healing branch. Config: unhealed_dir, eps_heal, kc_k2, where,
    fraction, repeat_every, new_contacts (optional), track_losses (optional), threads, resume."""
    restart = Path(config["unhealed_dir"]) / "restarts" / ux.restart_name(float(config["eps_heal"]))
    nc = config.get("new_contacts", "auto")
    return heal_branch(restart, outdir, float(config["kc_k2"]), where=config.get("where", "all"),
                       fraction=float(config.get("fraction", 0.0)), repeat_every=int(config.get("repeat_every", 0)),
                       new_contacts=None if nc == "auto" else bool(nc), progress=False,
                       resume=bool(config.get("resume", True)), threads=int(config.get("threads", 1)),
                       track_losses=bool(config.get("track_losses", False)))


def run_uniaxial_point(config: Dict[str, Any], outdir: str) -> Dict[str, Any]:
    """Sweep runner: one uniaxial curve. Config: prepared, mode, kc_k2 (< 0: keep the
    sample's), eps_max (<= 0: the default), rate, scale, save_at, save_grid, lateral_gain
    (optional), threads, resume."""
    kc = float(config.get("kc_k2", -1.0))
    em = float(config.get("eps_max", 0.0))
    res = ux.uniaxial(config["prepared"], outdir, mode=config["mode"], kc_k2=None if kc < 0 else kc,
                      eps_max=em if em > 0 else None, rate=float(config["rate"]) if config.get("rate") else None,
                      scale=config.get("scale", "paper"), save_at=list(config.get("save_at", [])),
                      save_grid=int(config.get("save_grid", 0)), progress=False,
                      resume=bool(config.get("resume", True)), threads=int(config.get("threads", 1)),
                      lateral_gain=float(config.get("lateral_gain", ux.LATERAL_GAIN)))
    res.pop("restarts", None)
    return res


def self_healing(prepared: os.PathLike, outdir: os.PathLike, mode: str = "tension",
                 healed_kc_k2: Optional[float] = None, strains: Optional[Sequence[float]] = None,
                 e_values: Sequence[float] = (), where: str = "all", fraction: float = 0.0,
                 repeat_every: int = 0, new_contacts: Optional[bool] = None, scale: str = "paper",
                 eps_max: Optional[float] = None, rate: Optional[float] = None, grid: int = 40,
                 scheduler: Any = "inline", workers: Optional[int] = None, progress: bool = True,
                 resume: bool = True, threads: int = 1, unhealed_dir: Optional[os.PathLike] = None,
                 strong_dir: Optional[os.PathLike] = None,
                 unhealed_saves: Sequence[float] = (), track_losses: bool = False,
                 lateral_gain: float = ux.LATERAL_GAIN) -> Dict[str, Any]:
    """Self-healing at a list of strains, each branch from the same unhealed run.

    strains: absolute healing strains (default: the review's for `mode`); e_values: healing
    strains as fractions e = eps_SH/eps_max of the unhealed curve's peak strain (taken at the
    nearest of `grid` saved states). Runs (or reuses) the unhealed curve (unhealed/) and the
    strong reference healed at zero strain (strong/), then the branches (heal_<eps>/, through
    the sweep machinery unless scheduler="inline"), and writes healing.png, efficiency.csv and
    healing.json with each curve's peak stress, strain at peak, initial stiffness and s, e.
    unhealed_saves: further strains saved along the unhealed run without a branch (to share
    one unhealed run, e.g. in unhealed_dir, between calls with different healing strains).
    track_losses: every curve books the dissipation by mechanism (`uniaxial`, `heal_branch`;
    about 2.5x the time per step); each branch's `losses` are also in efficiency.csv."""
    outdir = Path(outdir)
    sgn = ux._sign(mode)
    cm.scale_table(scale, {"paper": ux.PAPER, "quick": ux.QUICK})
    outdir.mkdir(parents=True, exist_ok=True)
    kc_h = float(healed_kc_k2 if healed_kc_k2 is not None else HEALED[mode])
    strains = [float(s) for s in (strains if strains is not None else STRAINS[mode])]
    strains = [sgn * abs(s) for s in strains]
    ud = Path(unhealed_dir) if unhealed_dir else outdir / "unhealed"
    sd_ = Path(strong_dir) if strong_dir else outdir / "strong"
    common = dict(scale=scale, eps_max=eps_max, rate=rate, progress=progress, resume=resume, threads=threads,
                  track_losses=track_losses, lateral_gain=lateral_gain)
    saves = strains + [sgn * abs(float(s)) for s in unhealed_saves]
    unhealed = ux.uniaxial(prepared, ud, mode, kc_k2=None, save_at=saves, save_grid=grid, **common)
    strong = ux.uniaxial(prepared, sd_, mode, kc_k2=kc_h, **common)
    saved = sorted(float(k) for k in unhealed["restarts"])
    targets: List[float] = list(strains)
    e_actual = {}
    for e in e_values:
        want = e * unhealed["strain_at_peak"]
        best = min(saved, key=lambda s: abs(s - want))
        e_actual[best] = e
        targets.append(best)
    targets = sorted(set(round(t, 6) for t in targets), key=abs)
    # the unhealed loading's own key (sample, rate, eps_max, saves): a branch of another
    # loading is another point, for the sweep's result.json too
    base = {"unhealed_dir": str(ud.resolve()), "unhealed": _loading_key(ud), "kc_k2": kc_h, "where": where,
            "fraction": fraction,
            "repeat_every": int(repeat_every), "eps_heal": 0.0,
            "new_contacts": "auto" if new_contacts is None else bool(new_contacts)}
    if track_losses:  # (left out otherwise: the points of earlier sweeps keep their keys)
        base["track_losses"] = True
    branches = cm.run_points("sinterdem.protocols.healing:run_branch", base, [("eps_heal", targets)],
                             outdir / "branches", scheduler=scheduler, workers=workers, progress=progress,
                             resume=resume, threads=threads)
    ok = [b for b in branches if b]
    rows = eff.efficiency(unhealed, strong, ok)
    result = {"mode": mode, "healed_kc_k2": kc_h, "where": where, "fraction": fraction,
              "repeat_every": repeat_every, "unhealed": _strip(unhealed), "strong": _strip(strong),
              "branches": ok, "efficiency": rows, "failed": len(branches) - len(ok)}
    _write_efficiency_csv(outdir / "efficiency.csv", rows)
    try:
        result["figure"] = plot_healing(outdir / "healing.png", result)
    except Exception as e:  # noqa: BLE001
        result["figure_error"] = repr(e)
    cm.write_json(outdir / "healing.json", result)
    return result


def _strip(r: Mapping[str, Any]) -> Dict[str, Any]:
    return {k: v for k, v in r.items() if k != "restarts"}


def _write_efficiency_csv(path: Path, rows: Sequence[Mapping[str, Any]]) -> None:
    if not rows:
        cm.atomic_write_text(path, "")
        return
    keys = list(rows[0])
    lines = [",".join(keys)] + [",".join(repr(float(r[k])) if r[k] is not None else "" for k in keys) for r in rows]
    cm.atomic_write_text(path, "\n".join(lines) + "\n")


def plot_healing(path: os.PathLike, result: Mapping[str, Any]) -> str:
    """Stress-strain curves: unhealed, strong envelope, healed branches (dashed), healing
    points (magenta)."""
    fig, ax = cm.new_figure(6.4, 4.4)
    a = ax[0, 0]
    un = ux.read_curve(result["unhealed"]["csv"])
    st = ux.read_curve(result["strong"]["csv"])
    a.plot(st["strain"], st["sigma_axial_sigma0"], "-", color="tab:green", lw=1.6,
           label=f"strong, kc/k2={result['healed_kc_k2']:g} (healed at 0)")
    a.plot(un["strain"], un["sigma_axial_sigma0"], "-", color="k", lw=1.6,
           label=f"unhealed, kc/k2={result['unhealed']['kc_k2']:g}")
    for b in result["branches"]:
        c = ux.read_curve(b["csv"])
        a.plot(c["strain"], c["sigma_axial_sigma0"], "--", lw=1.0, label=f"SH at {b['eps_heal']:+.4f}")
        j = int(np.argmin(np.abs(un["strain"] - b["eps_heal"])))
        a.plot([b["eps_heal"]], [un["sigma_axial_sigma0"][j]], "o", color="m", ms=5)
    a.axhline(0, color="k", lw=0.4)
    a.set(xlabel="axial strain (L0 - L)/L0", ylabel="axial stress / sigma_0",
          title=f"self-healing, {result['mode']} ({result['where']})")
    a.grid(alpha=0.3)
    a.legend(fontsize=6)
    return cm.save_figure(fig, path)
