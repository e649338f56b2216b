"""`sinterdem demo`: the whole story in a few minutes on a laptop.

A reduced version of the review's experiments (a few hundred particles, coarser time step and
faster loading than the paper scale): prepare a pressure-sintered sample, pull it apart
(uniaxial tension) unhealed and with the strong adhesion from the start (the envelope), heal
the weak sample at two strains (e = eps_SH/eps_max = 0.5 and 1 of the unhealed peak strain)
and continue pulling. Writes demo.png (stress-strain: unhealed, healed, strong envelope),
summary.json (every printed number) and the runs' own files in subfolders.
"""
from __future__ import annotations

import os
import time
from pathlib import Path
from typing import Any, Dict, Mapping

import numpy as np

from . import common as cm
from . import healing as hl
from . import preparation as prep
from . import uniaxial as ux

DEMO = dict(n=500, eps_max=0.06, rate=2000.0, e_values=(0.5, 1.0), grid=30)


def _post_heal_checks(unhealed: Mapping, strong: Mapping, branch: Mapping, sign: float) -> Dict[str, Any]:
    """Healed above unhealed after healing (mean and end), and closer to the envelope at the end."""
    u = ux.read_curve(unhealed["csv"])
    s = ux.read_curve(strong["csv"])
    h = ux.read_curve(branch["csv"])
    e = np.asarray(h["strain"])
    m = sign * e > sign * branch["eps_heal"] + 0.1 * abs(branch["eps_heal"]) + 1e-4
    if not np.any(m):
        return {"healed_above_unhealed": False, "closer_to_envelope_at_end": False}
    su = np.interp(sign * e[m], sign * np.asarray(u["strain"]), u["sigma_axial_sigma0"])
    ss = np.interp(sign * e[m], sign * np.asarray(s["strain"]), s["sigma_axial_sigma0"])
    sh = np.asarray(h["sigma_axial_sigma0"])[m]
    gain = sign * (sh - su)
    return {
        "mean_gain_over_unhealed_sigma0": float(np.mean(gain)),
        "healed_above_unhealed": bool(np.mean(gain) > 0 and np.mean(gain > 0) > 0.8),
        "gap_to_envelope_end_sigma0": float(abs(sh[-1] - ss[-1])),
        "gap_unhealed_to_envelope_end_sigma0": float(abs(su[-1] - ss[-1])),
        "closer_to_envelope_at_end": bool(abs(sh[-1] - ss[-1]) < abs(su[-1] - ss[-1])),
    }


def demo(outdir: os.PathLike = "demo", progress: bool = True, threads: int = 1, resume: bool = True,
         n: int = DEMO["n"]) -> Dict[str, Any]:
    """Runs the demo in `outdir`; returns (and writes to summary.json) the summary. With
    `resume` (the default, as every protocol) finished stages in `outdir` are reused and an
    interrupted one continues from its checkpoint; resume=False recomputes everything."""
    t0 = time.monotonic()
    outdir = Path(outdir)
    outdir.mkdir(parents=True, exist_ok=True)
    pr = prep.prepare(outdir / "prepared", scale="quick", progress=progress, resume=resume, threads=threads,
                      vtk=False, n=n)
    cm.log(progress, f"demo: prepared N={pr['N']} in {pr['wall_s']:.1f} s")
    h = hl.self_healing(pr["restart"], outdir / "tension", mode="tension", strains=[],
                        e_values=DEMO["e_values"], scale="quick", eps_max=DEMO["eps_max"],
                        rate=DEMO["rate"], grid=DEMO["grid"], scheduler="inline", progress=progress,
                        resume=resume, threads=threads)
    un, st = h["unhealed"], h["strong"]
    # the figure
    fig, ax = cm.new_figure(6.4, 4.4)
    a = ax[0, 0]
    cu, cs = ux.read_curve(un["csv"]), ux.read_curve(st["csv"])
    a.plot(-np.asarray(cs["strain"]), -np.asarray(cs["sigma_axial_sigma0"]), color="tab:green", lw=1.8,
           label=f"strong envelope (kc/k2 = {h['healed_kc_k2']:g} from the start)")
    a.plot(-np.asarray(cu["strain"]), -np.asarray(cu["sigma_axial_sigma0"]), color="k", lw=1.8,
           label=f"unhealed (kc/k2 = {un['kc_k2']:g})")
    branches = []
    sign = -1.0
    for b in h["branches"]:
        c = ux.read_curve(b["csv"])
        row = next(r for r in h["efficiency"] if abs(r["eps_SH"] - b["eps_heal"]) < 1e-12)
        chk = _post_heal_checks(un, st, b, sign)
        lab = f"healed at eps = {b['eps_heal']:+.4f} (e = {row['e_strong_unhealed']:.2f})"
        a.plot(-np.asarray(c["strain"]), -np.asarray(c["sigma_axial_sigma0"]), "--", lw=1.3, label=lab)
        j = int(np.argmin(np.abs(np.asarray(cu["strain"]) - b["eps_heal"])))
        a.plot([-b["eps_heal"]], [-cu["sigma_axial_sigma0"][j]], "o", color="m", ms=6)
        branches.append({
            "eps_heal": b["eps_heal"], "n_healed": b["n_healed"],
            "peak_after_sigma0": b["peak_after_sigma0"], "strain_at_peak_after": b["strain_at_peak_after"],
            "e": row["e_strong_unhealed"], "s_strong_unhealed": row["s_strong_unhealed"],
            "s_unhealed": row["s_unhealed"], **chk})
    a.set(xlabel="tensile strain  -(L0 - L)/L0", ylabel="tensile stress / sigma_0",
          title=f"sinterdem demo: self-healing in tension (N = {pr['N']})")
    a.grid(alpha=0.3)
    a.legend(fontsize=7, loc="upper left")
    figure = cm.save_figure(fig, outdir / "demo.png")
    wall = time.monotonic() - t0
    summary = {
        "N": pr["N"], "wall_time_s": wall, "sigma0_Pa": pr["sigma0"], "dt_s": pr["dt"],
        "prepared": {"v_stage1": pr["stage1"]["v"], "C_stage1": pr["stage1"]["C"],
                     "v": pr["stage2"]["v"], "C": pr["stage2"]["C"],
                     "C_no_rattlers_min2": pr["stage2"]["C_no_rattlers_min2"],
                     "p_sigma0": pr["stage2"]["p_sigma0"]},
        "unhealed": {"kc_k2": un["kc_k2"], "peak_sigma0": un["peak_sigma0"],
                     "strain_at_peak": un["strain_at_peak"], "stiffness_sigma0": un["stiffness_sigma0"]},
        "strong": {"kc_k2": st["kc_k2"], "peak_sigma0": st["peak_sigma0"],
                   "strain_at_peak": st["strain_at_peak"], "stiffness_sigma0": st["stiffness_sigma0"]},
        "healed": branches,
        "healed_above_unhealed": all(b["healed_above_unhealed"] for b in branches) and bool(branches),
        "figure": figure,
        "outdir": str(outdir),
    }
    cm.write_json(outdir / "summary.json", summary)
    if progress:
        print(format_summary(summary), flush=True)
    return summary


def format_summary(s: Mapping[str, Any]) -> str:
    lines = [
        f"sinterdem demo: N = {s['N']} particles, wall time {s['wall_time_s']:.1f} s",
        f"  prepared: v = {s['prepared']['v']:.3f}, C = {s['prepared']['C']:.2f} "
        f"(after stage 1: v = {s['prepared']['v_stage1']:.3f}, C = {s['prepared']['C_stage1']:.2f})",
        f"  unhealed (kc/k2 = {s['unhealed']['kc_k2']:g}): tensile peak {s['unhealed']['peak_sigma0']:+.4g} sigma_0 "
        f"at strain {s['unhealed']['strain_at_peak']:+.4f}",
        f"  strong   (kc/k2 = {s['strong']['kc_k2']:g}): tensile peak {s['strong']['peak_sigma0']:+.4g} sigma_0 "
        f"at strain {s['strong']['strain_at_peak']:+.4f}",
    ]
    for b in s["healed"]:
        lines.append(
            f"  healed at strain {b['eps_heal']:+.4f} (e = {b['e']:.2f}): peak after healing "
            f"{b['peak_after_sigma0']:+.4g} sigma_0 at {b['strain_at_peak_after']:+.4f}, s = {b['s_strong_unhealed']:.2f} "
            f"(vs strong), healed above unhealed: {b['healed_above_unhealed']}")
    lines.append(f"  figure: {s['figure']}")
    return "\n".join(lines)
