"""The swelling test (review 3.1, Fig. 2): isotropic compression by radius growth in a
periodic box of constant volume.

N equal spheres (a0 = 5 um) on a simple cubic lattice in a periodic cube (L = 0.25 mm for
N = 1728, v0 = 0.058) get random velocities and evolve to a disordered state; then all radii
grow as da/dt = g_r a (masses follow) until v = v_max = 0.75. Output: volume fraction v
against the dimensionless pressure p d/k1 (d = 2a), Table 1 parameters.

Choices where the spec is silent:
- disordering: Gaussian random velocities of rms speed `u_rms` (default: such that a particle
  travels about two lattice spacings during the disordering time), evolved for
  `disorder_time` with the background damping switched off (it would stop the gas within
  ~5e-8 s), then restored before the growth starts;
- the time step follows the growing mass: dt = t_c(current masses) * dt_frac, updated at
  every output row (t_c grows as a^1.5, which saves ~45 % of the steps at fixed dt);
- pressure p = tr(sigma)/3 of the total (contact + kinetic) stress; the curve is written
  every `rows`-th of the growth.
"""
from __future__ import annotations

import math
import os
from pathlib import Path
from typing import Any, Dict, Mapping

import numpy as np

from .. import _core
from ..runner import energy_ratio, run_stage
from ..simulation import Simulation
from ..writers import Thermo
from . import common as cm

PAPER = dict(n_side=12, a0=5e-6, box_side=2.5e-4, g_r=2e4, v_max=0.75, dt_frac=1.0 / 50,
             u_rms=None, disorder_time=2e-7, rows=600, seed=1, mu=1.0, mu_r=0.1, material={})
QUICK = dict(PAPER, n_side=6, box_side=1.25e-4, g_r=1e5, dt_frac=1.0 / 20, rows=300,
             disorder_time=1e-7)


def config(scale: str = "paper", **overrides: Any) -> Dict[str, Any]:
    base = cm.scale_table(scale, {"paper": PAPER, "quick": QUICK})
    unknown = set(overrides) - set(base)
    if unknown:
        raise TypeError(f"unknown swelling parameter(s) {sorted(unknown)}")
    c = dict(base)
    c.update(overrides)
    return c


def build(cfg: Mapping[str, Any], threads: int = 1) -> Simulation:
    mat = cm.material(cm.TABLE1, mu=cfg["mu"], mu_r=cfg["mu_r"], mu_o=cfg["mu_r"], **dict(cfg["material"]))
    n = int(cfg["n_side"])
    side = float(cfg["box_side"])
    spacing = side / n
    pos = np.frombuffer(_core.cubic_lattice((0.5 * spacing,) * 3, [n, n, n], spacing),
                        dtype=np.float64).reshape(-1, 3)
    rng = np.random.default_rng(int(cfg["seed"]))
    u = cfg["u_rms"] if cfg["u_rms"] else 2.0 * spacing / cfg["disorder_time"] / math.sqrt(3.0)
    vel = rng.normal(0.0, u, size=pos.shape)
    vel -= vel.mean(axis=0)
    sim = Simulation(box=((0.0, 0.0, 0.0), (side, side, side)), dt=1.0, periodic=True,
                     seed=int(cfg["seed"]), threads=threads)
    sim.add_species("grain", mat.replace(gamma_b=0.0, gamma_br=0.0))
    sim.add_particles(pos, cfg["a0"], velocities=vel)
    sim.dt = sim.contact_duration() * cfg["dt_frac"]
    sim.meta["protocol"] = {"k1": mat.k1, "k2": mat.k2, "material": mat.as_dict(), "u_rms": u,
                            "v0": sim.volume_fraction()}
    return sim


def _pd_k1(sim: Simulation) -> float:
    return sim.pressure() * 2.0 * float(np.mean(sim.radii)) / sim.meta["protocol"]["k1"]


def _columns():
    return [
        ("p_d_k1", "-", _pd_k1),
        ("p_contact_d_k1", "-", lambda s: float(np.trace(s.stress("contact"))) / 3.0 * 2.0
         * float(np.mean(s.radii)) / s.meta["protocol"]["k1"]),
        ("radius", "m", lambda s: float(np.mean(s.radii))),
        ("energy_ratio", "-", energy_ratio),
    ]


def swelling(outdir: os.PathLike, scale: str = "paper", progress: bool = True, resume: bool = True,
             threads: int = 1, **overrides: Any) -> Dict[str, Any]:
    """Runs one swelling test in `outdir`: swelling.csv (time series with v, p d/k1, C, ...),
    swelling.png (v against p d/k1), done.json (v at a few pressures, timings)."""
    outdir = Path(outdir)
    cfg = config(scale, **overrides)  # refuses bad parameters before the folder exists
    outdir.mkdir(parents=True, exist_ok=True)
    done = cm.cached_result(outdir, cfg, resume)
    if done is not None:
        return done
    clock = cm.timer()
    ck = outdir / "swelling.ckpt"
    append = bool(resume and ck.exists())
    if append:
        sim = Simulation.load(ck, threads=threads)
    else:
        sim = build(cfg, threads=threads)
        sim.prepare()
        # disordering: free (undamped) gas
        nd = int(cfg["disorder_time"] / sim.dt)
        run_stage(sim, "disorder", max_steps=nd, check_every=max(1000, nd // 10), progress=progress)
        mat = cm.material(cm.TABLE1, mu=cfg["mu"], mu_r=cfg["mu_r"], mu_o=cfg["mu_r"], **dict(cfg["material"]))
        sim.set_pair_material(0, 0, mat)
        _core_set_species_damping(sim, mat)
        sim.growth_rate = cfg["g_r"]
        v0 = sim.volume_fraction()
        t_grow = math.log(cfg["v_max"] / v0) / (3.0 * cfg["g_r"])
        sim.meta["growth"] = {"t0": sim.time, "v0": v0, "t_grow": t_grow, "step0": sim.step}
    g = sim.meta["growth"]
    every_t = g["t_grow"] / cfg["rows"]
    th = Thermo(outdir / "swelling.csv", sim, extra=_columns(), append=append)
    if not append:
        th.write(sim)
    step_start = sim.step
    rows = 0
    try:
        while True:
            # A row's end step and dt are fixed when it starts and kept in the restart's
            # metadata, so an interrupted row continues as it began (dt follows the radii, which
            # grow meanwhile); a row whose end was reached but not written is written first.
            if g.get("row_end") == sim.step and g.get("last_row") != sim.step:
                pass
            elif g.get("row_end") is None or sim.step >= g["row_end"]:
                if not sim.volume_fraction() < cfg["v_max"]:
                    break
                sim.dt = sim.contact_duration() * cfg["dt_frac"]
                n = max(1, int(every_t / sim.dt))
                g["row_end"] = sim.step + n
            n = g["row_end"] - sim.step
            # one row per call; the progress line is our own (every 10 % of the rows)
            if n > 0:
                run_stage(sim, "swelling", max_steps=n, check_every=max(1000, n), progress=False,
                          checkpoint=ck, checkpoint_every_s=300.0)
            th.write(sim)
            g["last_row"] = sim.step
            rows += 1
            if progress and rows % max(1, cfg["rows"] // 10) == 0:
                cm.log(progress, f"swelling: step {sim.step}, v = {sim.volume_fraction():.4f}, "
                                 f"p d/k1 = {_pd_k1(sim):.3g}, dt = {sim.dt:.3g} s")
    finally:
        th.flush()
        th.close()
    sim.growth_rate = 0.0
    sim.save(outdir / "final.restart")
    if ck.exists():
        ck.unlink()
    d = read(outdir / "swelling.csv")
    wall = clock()
    res = {"config": cfg, "N": sim.n, "v0": g["v0"], "v_end": sim.volume_fraction(),
           "a_end": float(np.mean(sim.radii)), "C_end": sim.coordination()["C"],
           "v_at": {f"{p:g}": v_at_pressure(d, p) for p in (1e-3, 1e-2, 0.04, 0.1)},
           "v_low": v_at_pressure(d, 1e-4), "steps": sim.step - g["step0"], "wall_s": wall,
           "ns_per_particle_step": cm.ns_per_particle_step(wall, sim.step - step_start, sim.n),
           "csv": str(outdir / "swelling.csv")}
    try:
        plot_swelling(outdir / "swelling.png", [(f"mu={cfg['mu']:g}, mu_r={cfg['mu_r']:g}", d)])
    except Exception as e:  # noqa: BLE001
        res["figure_error"] = repr(e)
    cm.store_result(outdir, cfg, res)
    cm.log(progress, f"swelling mu={cfg['mu']} mu_r={cfg['mu_r']}: v(p d/k1=0.04) = {res['v_at']['0.04']:.4f} "
                     f"({wall:.1f} s, {res['steps']} steps)")
    return res


def _core_set_species_damping(sim: Simulation, mat) -> None:
    """Restores the background damping (a species property) after the free-gas phase."""
    sim.set_species_material(0, mat)


def read(path: os.PathLike) -> Dict[str, np.ndarray]:
    from ..io.timeseries import read_csv

    return read_csv(path)[0]


def v_at_pressure(d: Mapping[str, np.ndarray], p: float) -> float:
    """Volume fraction where the (monotone envelope of the) pressure first reaches p d/k1 = p."""
    v = np.asarray(d["volume_fraction"], dtype=float)
    pp = np.maximum.accumulate(np.nan_to_num(np.asarray(d["p_contact_d_k1"], dtype=float), nan=0.0))
    idx = np.nonzero(pp >= p)[0]
    if not len(idx):
        return math.nan
    i = int(idx[0])
    if i == 0:
        return float(v[0])
    lp0, lp1 = math.log(max(pp[i - 1], 1e-300)), math.log(pp[i])
    w = (math.log(p) - lp0) / (lp1 - lp0) if lp1 > lp0 else 1.0
    return float(v[i - 1] + w * (v[i] - v[i - 1]))


def plot_swelling(path: os.PathLike, curves, title: str = "", ax=None) -> str:
    """v against p d/k1 (semi-log; contact pressure, so the gas phase is not shown)."""
    fig, axs = cm.new_figure()
    a = axs[0, 0]
    _draw(a, curves)
    a.set_title(title)
    return cm.save_figure(fig, path)


def _draw(a, curves) -> None:
    for label, d, *kw in curves:
        p = np.asarray(d["p_contact_d_k1"], dtype=float)
        v = np.asarray(d["volume_fraction"], dtype=float)
        m = p > 1e-6
        a.semilogx(p[m], v[m], label=label, **(kw[0] if kw else {}))
    a.set(xlabel="p d / k1", ylabel="volume fraction v")
    a.grid(alpha=0.3, which="both")
    a.legend(fontsize=7)


def run_point(config: Dict[str, Any], outdir: str) -> Dict[str, Any]:
    """Sweep runner: one swelling curve; config: scale, mu, mu_r, g_r (optional), threads, resume."""
    over = {k: config[k] for k in ("mu", "mu_r", "g_r", "n_side", "box_side", "dt_frac", "rows") if k in config}
    return swelling(outdir, scale=config.get("scale", "paper"), progress=False,
                    resume=bool(config.get("resume", True)), threads=int(config.get("threads", 1)), **over)


def convergence(outdir: os.PathLike, scale: str = "paper", factor: float = 0.5, progress: bool = True,
                resume: bool = True, threads: int = 1, **overrides: Any) -> Dict[str, Any]:
    """The growth rate check: the same test at g_r and factor*g_r; v(p) compared at a few
    pressures (returns both and the largest |dv|)."""
    outdir = Path(outdir)
    cfg = config(scale, **overrides)
    a = swelling(outdir / "rate_1", scale, progress, resume, threads, **overrides)
    b = swelling(outdir / "rate_half", scale, progress, resume, threads, **dict(overrides, g_r=cfg["g_r"] * factor))
    dv = {k: (b["v_at"][k] - a["v_at"][k]) if a["v_at"][k] is not None and b["v_at"][k] is not None else None
          for k in a["v_at"]}
    finite = [abs(x) for x in dv.values() if x is not None and math.isfinite(x)]
    res = {"g_r": cfg["g_r"], "g_r_slow": cfg["g_r"] * factor, "v_at": a["v_at"], "v_at_slow": b["v_at"],
           "dv": dv, "max_abs_dv": max(finite) if finite else math.nan}
    try:
        plot_swelling(outdir / "convergence.png", [(f"g_r={cfg['g_r']:g}/s", read(a["csv"])),
                                                   (f"g_r={cfg['g_r'] * factor:g}/s", read(b["csv"]), {"ls": "--"})],
                      title="growth-rate check")
    except Exception as e:  # noqa: BLE001
        res["figure_error"] = repr(e)
    cm.write_json(outdir / "convergence.json", res)
    return res
