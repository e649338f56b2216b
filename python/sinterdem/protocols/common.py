"""Shared pieces of the protocols: the review's parameter tables, reference scales, servo
gains, time steps, result caching (done-markers), CSV columns and small utilities.

SI units throughout. Results are reported dimensionless: stress / sigma_0 with
sigma_0 = k1/(2 R_mean), pressure p d/k1 (swelling test).
"""
from __future__ import annotations

import json
import math
import os
import time
from pathlib import Path
from typing import Any, Callable, Dict, List, Mapping, Optional, Sequence, Tuple

import numpy as np

from ..errors import ParameterError
from ..io.files import atomic_write, json_safe
from ..material import Material

# ----------------------------------------------------------------------------- tables

#: Review Table 1 (swelling test, Luding 2008 parameter set), SI, as ratios to k2/gamma_n.
TABLE1: Dict[str, float] = dict(
    k2=1e8, k1_k2=0.2, kc_k2=1.0, ks_k2=0.2, kr_k2=0.2, ko_k2=0.2, phi_f=0.05,
    mu=1.0, mu_r=0.1, mu_o=0.1, gamma_n=2e-4, gt_gn=0.25, gr_gn=0.25, go_gn=0.25,
    gb_gn=0.1, gbr_gn=0.05, density=2000.0,
)

#: Review Table 2 (pressure sintering, uniaxial tests, healing), SI. gamma_n = 5e-6 kg/s
#: (the table's "5e3 units" is a misprint for 5e-3 units, see the spec's Units section).
#: kc_k2 is the weak sample's adhesion (1/5).
TABLE2: Dict[str, float] = dict(
    k2=5e4, k1_k2=0.5, kc_k2=0.2, ks_k2=0.2, kr_k2=0.0, ko_k2=0.0, phi_f=0.05,
    mu=1.0, mu_r=0.0, mu_o=0.0, gamma_n=5e-6, gt_gn=0.2, gr_gn=0.1, go_gn=0.1,
    gb_gn=4.0, gbr_gn=1.0, density=2000.0,
)

#: Numbers of the review (and of Luding 2008 where the spec gives them), for the report only.
REVIEW = {
    "stage1": {"v": 0.676, "C": 7.17, "luding2008": {"v": 0.6754, "C": 7.16}},
    "stage2": {"v": 0.63, "C": 6.09, "luding2008": {"v": 0.630, "C": "6.19-6.23"}},
    "Ci_sigma0": 1.04,
    "compression_over_tension": 5.0,
    "compression_over_tension_luding2008": "6-7",
    "healing_strains": {"compression": [0.019, 0.022, 0.026, 0.045],
                        "tension": [-0.003, -0.005, -0.007]},
    "healed_kc_k2": {"compression": 1.0, "tension": 20.0},
    "fig3_kc_k2": [0.0, 0.05, 0.1, 0.2, 0.5, 1.0],
    "s_small_e": 1.0,
    "s_large_e": 0.4,
    "v_low_pressure_range": (0.44, 0.64),
}


def scale_table(scale: str, tables: Mapping[str, Mapping[str, Any]]) -> Mapping[str, Any]:
    """The parameter table of `scale` ('paper' or 'quick'); a clear error for any other name."""
    if scale not in tables:
        raise ParameterError(f"scale = {scale!r} is invalid: allowed "
                             + " or ".join(repr(k) for k in tables))
    return tables[scale]


def material(params: Mapping[str, float], **overrides: Any) -> Material:
    """A Material from a ratio table (TABLE1/TABLE2 style), with overrides."""
    p = dict(params)
    p.update(overrides)
    return Material.from_ratios(**p)


def sigma0(mat: Material, r_mean: float) -> float:
    """Reference stress sigma_0 = k1/(2 R_mean), Pa."""
    return mat.k1 / (2.0 * r_mean)


def sphere_mass(r: float, density: float) -> float:
    return density * 4.0 / 3.0 * math.pi * r**3


def crossing_time(length: float, r_mean: float, k: float, density: float) -> float:
    """Time a sound wave needs to cross `length`: L / c with c = d sqrt(k/m) (a chain of
    springs k and masses m of spacing d = 2 R), s."""
    m = sphere_mass(r_mean, density)
    return length / (2.0 * r_mean * math.sqrt(k / m))


def servo_gain(length: float, e_eff: float, tau: float) -> float:
    """Gain of a first-order servo wall v = g (target - sigma): the stress error of a sample of
    length L and stiffness E relaxes as exp(-t/tau) with tau = L/(E g), so g = L/(E tau),
    m/(s Pa)."""
    return length / (e_eff * tau)


# ----------------------------------------------------------------------------- files


def atomic_write_text(path: os.PathLike, text: str) -> None:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    atomic_write(path, text)


def _json_default(o: Any) -> Any:
    if isinstance(o, (np.integer,)):
        return int(o)
    if isinstance(o, (np.floating,)):
        return float(o)
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, Path):
        return str(o)
    raise TypeError(f"not JSON serialisable: {type(o).__name__}")


_clean = json_safe  # (the name the protocols use)


def write_json(path: os.PathLike, obj: Any) -> None:
    atomic_write_text(path, json.dumps(_clean(obj), indent=2, default=_json_default) + "\n")


def read_json(path: os.PathLike) -> Optional[Any]:
    try:
        with open(path, encoding="utf-8") as f:
            return json.load(f)
    except (OSError, ValueError):
        return None


def config_key(config: Mapping[str, Any]) -> str:
    """A canonical string of a configuration (for done-markers)."""
    return json.dumps(_clean(dict(config)), sort_keys=True, default=_json_default)


def restart_identity(path: os.PathLike) -> Optional[str]:
    """What a restart file holds, for done-markers: its format, payload length and CRC-32 from
    the 24-byte header the core writes (a new sample or ramp saved at the same path gives
    another one, without reading the whole file). None for a file that is not one (loading it
    then says why)."""
    try:
        with open(path, "rb") as f:
            head = f.read(24)
    except OSError:
        return None
    if len(head) < 24 or head[:8] != b"SINTDEM\x00":
        return None
    version = int.from_bytes(head[8:12], "little")
    length = int.from_bytes(head[12:20], "little")
    crc = int.from_bytes(head[20:24], "little")
    return f"v{version}-{length}-{crc:08x}"


def cached_result(outdir: os.PathLike, config: Mapping[str, Any], resume: bool,
                  name: str = "done.json") -> Optional[Dict[str, Any]]:
    """The stored result of a finished stage in `outdir` if it was made with `config`."""
    if not resume:
        return None
    rec = read_json(Path(outdir) / name)
    if not isinstance(rec, dict) or rec.get("config_key") != config_key(config):
        return None
    return rec.get("result")


def store_result(outdir: os.PathLike, config: Mapping[str, Any], result: Mapping[str, Any],
                 name: str = "done.json") -> None:
    """The done-marker: the result and the configuration it belongs to, written atomically."""
    write_json(Path(outdir) / name, {"config_key": config_key(config), "config": dict(config),
                                     "result": dict(result),
                                     "finished": time.strftime("%Y-%m-%dT%H:%M:%S%z")})


def log(progress: bool, msg: str) -> None:
    if progress:
        print(msg, flush=True)


# ----------------------------------------------------------------------------- figures


def new_figure(w: float = 6.0, h: float = 4.2, ncols: int = 1, nrows: int = 1):
    """A matplotlib Figure on the Agg canvas (no pyplot, no global backend change)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(w, h))
    FigureCanvasAgg(fig)
    axes = fig.subplots(nrows, ncols, squeeze=False)
    return fig, axes


def save_figure(fig, path: os.PathLike, dpi: int = 120) -> str:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.stem + f".tmp{os.getpid()}" + path.suffix)
    import warnings

    with warnings.catch_warnings():  # layout hints are not worth failing a finished run
        warnings.simplefilter("ignore", UserWarning)
        fig.tight_layout()
        fig.savefig(tmp, dpi=dpi)
    os.replace(tmp, path)
    return str(path)


# ----------------------------------------------------------------------------- analysis


def curve_analysis(strain: Sequence[float], stress: Sequence[float], sign: float = 1.0,
                   fit_fraction: float = 0.25, fit_max: float = 5e-4, start_index: int = 0,
                   min_points: int = 5) -> Dict[str, float]:
    """Peak stress, strain at the peak and initial stiffness of one stress-strain curve.

    `sign` = +1 for compression (stress and strain positive), -1 for tension; the peak is
    the extremum of sign*stress. The initial stiffness C_i is the least-squares slope
    d(stress)/d(strain) over the initial part of the loading branch: strains within
    min(fit_fraction |eps_peak - eps_0|, fit_max) of the first point (at least `min_points`
    points). fit_max = 5e-4 since 2026-12-21 (0.005 before, a slope over a quarter of the
    way to a tensile peak, where the curve already bends: 0.22 against 0.38 at 5e-4 in the
    paper run's tension, docs/differences-to-the-review.md section 2). All values keep their sign (tension: negative stress and strain, positive
    stiffness). `peak_at_end`: the extremum is in the curve's last rows (the last one or
    1 %), so the curve may not have peaked (the value is then a lower bound of the
    strength); `no_strength`: sign*peak <= 0 (e.g. no tensile stress at all without
    adhesion), so there is no peak in this direction."""
    e = np.asarray(strain, dtype=float)[start_index:]
    s = np.asarray(stress, dtype=float)[start_index:]
    out = {"peak": math.nan, "strain_at_peak": math.nan, "stiffness": math.nan, "index_at_peak": -1,
           "peak_at_end": False, "no_strength": False}
    if len(e) < 3:
        return out
    i = int(np.argmax(sign * s))
    out["peak_at_end"] = bool(i >= len(e) - 1 - max(1, len(e) // 100))
    out["no_strength"] = bool(sign * s[i] <= 0.0)
    out["peak"] = float(s[i])
    out["strain_at_peak"] = float(e[i])
    out["index_at_peak"] = i + start_index
    w = min(fit_fraction * abs(e[i] - e[0]), fit_max)
    m = np.nonzero(np.abs(e[: i + 1] - e[0]) <= w)[0]
    j = max(int(m[-1]) if len(m) else 0, min(min_points - 1, len(e) - 1))
    if j >= 2 and np.ptp(e[: j + 1]) > 0:
        out["stiffness"] = float(np.polyfit(e[: j + 1], s[: j + 1], 1)[0])
    return out


def stiffness_windows(strain: Sequence[float], stress: Sequence[float],
                      windows: Sequence[float] = (2.5e-4, 1e-3, 5e-3)) -> Dict[str, float]:
    """Least-squares slope d(stress)/d(strain) over the strains within each window of the
    first point (at least 3 points), keyed by the window ('0.00025': slope): how much the
    initial stiffness depends on the fit window."""
    e = np.asarray(strain, dtype=float)
    s = np.asarray(stress, dtype=float)
    out: Dict[str, float] = {}
    for w in windows:
        m = np.nonzero(np.abs(e - e[0]) <= w)[0] if len(e) else np.zeros(0, dtype=int)
        out[f"{w:g}"] = float(np.polyfit(e[m], s[m], 1)[0]) if len(m) >= 3 and np.ptp(e[m]) > 0 else math.nan
    return out


def timer() -> Callable[[], float]:
    t0 = time.monotonic()
    return lambda: time.monotonic() - t0


def track_losses_from_here(sim, key: str) -> None:
    """Turns the loss tally on (`Simulation.track_losses`) and keeps what it has booked so
    far in sim.meta[key], so that `losses_since(sim, key)` gives this part of a run alone
    (a checkpoint carries both on)."""
    sim.track_losses = True
    sim.meta[key] = sim.losses()


def losses_since(sim, key: str) -> Dict[str, float]:
    """The losses by mechanism booked since `track_losses_from_here(sim, key)`, J (all that
    were booked, where it was not called)."""
    now = sim.losses()
    start = sim.meta.get(key) or {}
    return {k: v - float(start.get(k, 0.0)) for k, v in now.items()}


def ns_per_particle_step(wall_s: float, steps: int, n: int) -> float:
    return 1e9 * wall_s / max(1, steps * n)


# ----------------------------------------------------------------------------- sweeps


def run_points(runner: str, base: Mapping[str, Any], axes: Sequence[Tuple[str, Sequence[Any]]],
               outdir: os.PathLike, scheduler: Any = "inline", workers: Optional[int] = None,
               mode: str = "zip", progress: bool = True, resume: bool = True,
               threads: int = 1) -> List[Dict[str, Any]]:
    """Runs independent points `runner(config, outdir) -> dict` (a "module:function" name) and
    returns their summaries in point order (None for a failed point), each with "point_dir".

    scheduler="inline": in this process, one after the other, without Dask (each point in
    outdir/<name>, the runner's own done-marker makes it resumable); anything else is handed
    to sinterdem.sweep.run_sweep (None: a local Dask cluster of `workers` processes; "sync";
    a scheduler address or a Client), which skips points whose result.json matches."""
    from .. import sweep as sw

    spec = {"base": dict(base), "sweep": {"runner": runner, "mode": mode, "seed_key": "",
                                          "axis": [{"key": k, "values": list(v)} for k, v in axes]}}
    points = sw.expand(spec)
    outdir = Path(outdir)
    outdir.mkdir(parents=True, exist_ok=True)
    if scheduler == "inline":
        fn = sw._import_runner(runner)
        out = []
        for p in points:
            cfg = dict(p.config)
            # in this process the command's thread count and --no-resume reach the runner (they
            # are not part of a point's config, whose results do not depend on them)
            cfg.setdefault("threads", int(threads))
            cfg.setdefault("resume", bool(resume))
            pdir = outdir / p.name
            pdir.mkdir(parents=True, exist_ok=True)
            r = dict(fn(cfg, str(pdir)))
            r["point_dir"] = str(pdir)
            out.append(r)
        return out
    if not resume:
        # the points' runners keep done-markers of their own: --no-resume must reach them too
        # (it changes the points' configs, so run_sweep computes them all again anyway)
        spec["base"]["resume"] = False
    # each point gets the command's thread count there too (a local cluster then starts
    # cpu_count // threads workers unless `workers` says otherwise)
    res = sw.run_sweep(spec, outdir, scheduler=scheduler, workers=workers, resume=resume, progress=progress,
                       threads_per_run=int(threads))
    out = []
    for p in points:
        rec = read_json(outdir / p.name / "result.json")
        summ = rec.get("summary") if isinstance(rec, dict) else None
        if isinstance(summ, dict):
            summ = dict(summ, point_dir=str(outdir / p.name))
        out.append(summ)
    if res.failed:
        log(progress, f"sweep {outdir}: {len(res.failed)} point(s) failed: {res.failed}")
    return out
