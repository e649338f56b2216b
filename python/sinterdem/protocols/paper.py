"""`sinterdem paper`: every experiment of the review at its scale, resumable, with figures and a
markdown report that puts each of our numbers next to the review's.

Layout of `outdir`:
  prep/            the prepared sample (default protocol) and prep_literal/ (Table 2's mu = 1
                   during compaction too), contact_law.png
  fig2/            swelling sweep points (one folder each), fig2.png, convergence (half g_r)
  fig3/            uniaxial sweep points (kc/k2 x compression/tension, + half-rate checks),
                   fig3.png
  fig4_unhealed/   the unhealed runs with restarts at the healing strains (both modes)
  fig4_compression/, fig4_tension/   healing branches, healing.png, efficiency.csv
  fig4_local/      local healing (near the tensile limit, repeated) in tension
  failure/         failure.png and ParaView files of the sample at tensile failure
  figures/         all PNGs; report.md; paper.json (all numbers)

Each point writes its done-marker atomically (done.json, and the sweep's result.json), so a
rerun skips finished work; sweeps run through sinterdem.sweep (Dask) unless
scheduler="inline".
"""
from __future__ import annotations

import os
import shutil
import time
from pathlib import Path
from typing import Any, Dict, List, Mapping, Optional, Sequence

from . import common as cm
from . import figures as fg
from . import healing as hl
from . import preparation as prep
from . import swelling as sw
from . import uniaxial as ux

#: Fig. 2 (a): mu at mu_r = mu_o = 0.1; (b): mu_r = mu_o at mu = 1 (the review's figure lists
#: no values; these span its range).
FIG2A_MU = [0.0, 0.1, 0.3, 1.0, 10.0]
FIG2B_MUR = [0.0, 0.01, 0.1, 0.3, 1.0]
FIG3_KC = [0.0, 0.05, 0.1, 0.2, 0.5, 1.0]
E_VALUES = [0.5, 1.0, 1.5]
#: The parts `paper(parts=...)` runs (the preparation always runs: the others need its sample;
#: fig4 and failure also run fig3, whose strong curves they use).
PARTS = ("prep", "fig2", "fig3", "fig4", "failure")


def _fig2_points():
    pts = [(m, 0.1) for m in FIG2A_MU] + [(1.0, r) for r in FIG2B_MUR if r != 0.1]
    return pts


def _clear_markers(outdir: Path) -> None:
    for name in ("done.json", "result.json", "stage1.json"):
        for f in outdir.rglob(name):
            f.unlink()
    for f in outdir.rglob("*.ckpt"):
        f.unlink()


def paper(outdir: os.PathLike = "paper", scale: str = "paper", resume: bool = True, progress: bool = True,
          scheduler: Any = None, workers: Optional[int] = None, threads: int = 1,
          parts: Sequence[str] = PARTS) -> Dict[str, Any]:
    """Runs the review's experiments (`scale` = "paper" or "quick") in `outdir` and writes
    figures/ and report.md. scheduler: None = a local Dask cluster (`workers` processes),
    "sync", "inline" (no Dask), or a Dask address/Client; parts: a subset of PARTS.
    Returns all numbers (paper.json)."""
    if scale not in ("paper", "quick"):
        raise ValueError(f"scale = {scale!r} is invalid: allowed 'paper' or 'quick'")
    if isinstance(parts, str):
        parts = (parts,)
    bad = [p for p in parts if p not in PARTS]
    if bad:
        from ..errors import ParameterError

        raise ParameterError(f"parameter 'parts' = {list(parts)!r} is invalid: allowed a subset of "
                             f"{', '.join(PARTS)} (unknown: {', '.join(map(str, bad))})")
    t0 = time.monotonic()
    out = Path(outdir)
    out.mkdir(parents=True, exist_ok=True)
    if not resume:
        _clear_markers(out)
    figs = out / "figures"
    figs.mkdir(exist_ok=True)
    res: Dict[str, Any] = {"scale": scale, "started": time.strftime("%Y-%m-%dT%H:%M:%S%z")}
    cm.write_json(out / "paper.json", res)
    kw = dict(scheduler=scheduler, workers=workers, progress=progress, resume=resume)
    uscale = scale
    rate0 = (ux.PAPER if scale == "paper" else ux.QUICK)["rate"]

    # ---------------------------------------------------------------- preparation
    cm.log(progress, "paper: preparation")
    pr = prep.prepare(out / "prep", scale=scale, progress=progress, resume=resume, threads=threads)
    lit = prep.prepare(out / "prep_literal", scale=scale, progress=progress, resume=resume, threads=threads,
                       vtk=False, prep_mu=None)
    res["prep"] = _prep_numbers(pr)
    res["prep_literal"] = _prep_numbers(lit)
    try:  # which contacts the relaxation loses (evidence for the report)
        res["prep"]["contact_loss"] = prep.contact_loss(out / "prep" / "stage1.restart", pr["restart"])
    except Exception as e:  # noqa: BLE001
        res["prep"]["contact_loss_error"] = repr(e)
    shutil.copy(out / "prep" / "preparation.png", figs / "preparation.png")
    res["figures"] = {"preparation": str(figs / "preparation.png"),
                      "contact_law": fg.contact_law(figs / "contact_law.png")}
    prepared = pr["restart"]

    # ---------------------------------------------------------------- Fig. 2
    if "fig2" in parts:
        cm.log(progress, "paper: Fig. 2 (swelling)")
        pts = _fig2_points()
        g0 = sw.config(scale)["g_r"]
        mus = [m for m, _ in pts] + [1.0]
        murs = [r for _, r in pts] + [0.1]
        grs = [g0] * len(pts) + [0.5 * g0]
        s2 = cm.run_points("sinterdem.protocols.swelling:run_point", {"scale": scale},
                           [("mu", mus), ("mu_r", murs), ("g_r", grs)], out / "fig2", threads=threads, **kw)
        rows = []
        for m, r, g, s in zip(mus, murs, grs, s2):
            if s:
                rows.append({"mu": m, "mu_r": r, "g_r": g, **{k: s[k] for k in ("v_at", "v_low", "v_end", "wall_s",
                                                                             "steps", "N", "csv", "ns_per_particle_step")}})
        res["fig2"] = rows
        curves_a = [(f"mu={x['mu']:g}", sw.read(x["csv"])) for x in rows if x["mu_r"] == 0.1 and x["g_r"] == g0]
        curves_b = [(f"mu_r=mu_o={x['mu_r']:g}", sw.read(x["csv"])) for x in rows if x["mu"] == 1.0 and x["g_r"] == g0]
        res["figures"]["fig2"] = fg.fig2(figs / "fig2.png", [("(a) mu_r = 0.1", curves_a), ("(b) mu = 1", curves_b)])
        ref = next((x for x in rows if x["mu"] == 1.0 and x["mu_r"] == 0.1 and x["g_r"] == g0), None)
        slow = next((x for x in rows if x["g_r"] == 0.5 * g0), None)
        if ref and slow:
            dv = {k: _sub(slow["v_at"][k], ref["v_at"][k]) for k in ref["v_at"]}
            res["fig2_convergence"] = {"g_r": g0, "g_r_slow": 0.5 * g0, "v_at": ref["v_at"],
                                       "v_at_slow": slow["v_at"], "dv": dv}
            sw.plot_swelling(figs / "fig2_convergence.png", [(f"g_r={g0:g}/s", sw.read(ref["csv"])),
                                                             (f"g_r={0.5 * g0:g}/s", sw.read(slow["csv"]), {"ls": "--"})],
                             title="growth-rate check (mu=1, mu_r=0.1)")
            res["figures"]["fig2_convergence"] = str(figs / "fig2_convergence.png")
        cm.write_json(out / "paper.json", res)

    # ---------------------------------------------------------------- Fig. 3
    if "fig3" in parts or "fig4" in parts or "failure" in parts:
        cm.log(progress, "paper: Fig. 3 (uniaxial, several kc)")
        sample_kc = pr["config"]["kc_k2"]
        modes, kcs, rates = [], [], []
        for mode in ux.MODES:
            for kc in FIG3_KC:
                modes.append(mode)
                kcs.append(-1.0 if kc == sample_kc else kc)
                rates.append(rate0)
        # the tension reference for healing (kc/k2 = 20) and the half-rate checks
        modes += ["tension", "compression", "tension"]
        kcs += [hl.HEALED["tension"], -1.0, -1.0]
        rates += [rate0, 0.5 * rate0, 0.5 * rate0]
        base = {"prepared": prepared, "prepared_id": cm.restart_identity(prepared), "scale": uscale,
                "mode": "compression", "kc_k2": -1.0, "rate": rate0,
                "eps_max": 0.0, "save_at": [], "save_grid": 0}
        s3 = cm.run_points("sinterdem.protocols.healing:run_uniaxial_point", base,
                           [("mode", modes), ("kc_k2", kcs), ("rate", rates)], out / "fig3", threads=threads, **kw)
        pts3 = []
        for m, k, r, s in zip(modes, kcs, rates, s3):
            if s:
                pts3.append(dict(s, mode=m, kc_k2=sample_kc if k < 0 else k, rate=r))
        res["fig3"] = [_curve_numbers(p) for p in pts3]
        main = [p for p in pts3 if p["rate"] == rate0 and p["kc_k2"] in FIG3_KC]
        curves = []
        for p in sorted(main, key=lambda p: (p["kc_k2"], p["mode"])):
            curves.append((f"{p['kc_k2']:g}", ux.read_curve(p["csv"]), {}))
        res["figures"]["fig3"] = fg.fig3(figs / "fig3.png", curves)
        res["fig3_ratio"] = _ratios(main)
        conv = {}
        for mode in ux.MODES:
            a = next((p for p in pts3 if p["mode"] == mode and p["kc_k2"] == sample_kc and p["rate"] == rate0), None)
            b = next((p for p in pts3 if p["mode"] == mode and p["kc_k2"] == sample_kc and p["rate"] == 0.5 * rate0), None)
            if a and b:
                conv[mode] = {"rate": rate0, "rate_slow": 0.5 * rate0, "peak": a["peak_sigma0"],
                              "peak_slow": b["peak_sigma0"],
                              "rel_change": (b["peak_sigma0"] - a["peak_sigma0"]) / a["peak_sigma0"],
                              "strain_at_peak": a["strain_at_peak"], "strain_at_peak_slow": b["strain_at_peak"]}
        res["fig3_convergence"] = conv
        cm.write_json(out / "paper.json", res)

    # ---------------------------------------------------------------- Fig. 4
    if "fig4" in parts or "failure" in parts:
        cm.log(progress, "paper: Fig. 4 (self-healing)")
        grid = 40
        base = {"prepared": prepared, "prepared_id": cm.restart_identity(prepared), "scale": uscale,
                "mode": "compression", "kc_k2": -1.0, "rate": rate0,
                "eps_max": 0.0, "save_at": [], "save_grid": grid}
        s4 = cm.run_points("sinterdem.protocols.healing:run_uniaxial_point", base,
                           [("mode", list(ux.MODES)), ("save_at", [hl.STRAINS[m] for m in ux.MODES])],
                           out / "fig4_unhealed", threads=threads, **kw)
        udirs = {m: s["point_dir"] for m, s in zip(ux.MODES, s4) if s}
        sdirs = {}
        for p in pts3:
            if p["rate"] == rate0 and p["kc_k2"] == hl.HEALED[p["mode"]]:
                sdirs[p["mode"]] = p["point_dir"]
        res["fig4"] = {}
        tables = {}
        for mode in ux.MODES:
            if mode not in udirs or mode not in sdirs:
                continue
            h = hl.self_healing(prepared, out / f"fig4_{mode}", mode=mode, strains=hl.STRAINS[mode],
                                e_values=E_VALUES, scale=uscale, rate=rate0, grid=grid,
                                unhealed_dir=udirs[mode], strong_dir=sdirs[mode], threads=threads, **kw)
            res["fig4"][mode] = {"unhealed": _curve_numbers(h["unhealed"]), "strong": _curve_numbers(h["strong"]),
                                 "branches": [{k: b[k] for k in ("eps_heal", "peak_after_sigma0",
                                                                 "strain_at_peak_after", "n_healed")} for b in h["branches"]],
                                 "efficiency": h["efficiency"]}
            tables[mode] = h["efficiency"]
            shutil.copy(h["figure"], figs / f"fig4_{mode}.png")
            res["figures"][f"fig4_{mode}"] = str(figs / f"fig4_{mode}.png")
        if tables:
            res["figures"]["s_of_e"] = fg.s_of_e(figs / "s_of_e.png", tables)
        # local healing (Herbst and Luding 2008): contacts near their tensile limit, repeatedly
        if "tension" in udirs and "tension" in sdirs:
            hl_loc = hl.self_healing(prepared, out / "fig4_local", mode="tension", strains=[], e_values=[0.5],
                                     where="near_tensile_limit", fraction=0.9, repeat_every=2000, scale=uscale,
                                     rate=rate0, grid=grid, unhealed_dir=udirs["tension"],
                                     strong_dir=sdirs["tension"], unhealed_saves=hl.STRAINS["tension"],
                                     threads=threads, **kw)
            res["fig4_local"] = {"branches": [{k: b[k] for k in ("eps_heal", "peak_after_sigma0", "n_healed")}
                                              for b in hl_loc["branches"]], "efficiency": hl_loc["efficiency"]}
            shutil.copy(hl_loc["figure"], figs / "fig4_local.png")
            res["figures"]["fig4_local"] = str(figs / "fig4_local.png")
        cm.write_json(out / "paper.json", res)

        # ------------------------------------------------------------ failure picture
        if "failure" in parts and "tension" in udirs:
            cm.log(progress, "paper: failure picture")
            un = cm.read_json(Path(udirs["tension"]) / "done.json")["result"]
            fail = fg.failure_restart(un)
            loc = res.get("fig4_local", {}).get("branches", [])
            local_final = None
            if loc:
                bdirs = sorted((out / "fig4_local" / "branches").glob("p*"))
                for d in bdirs:
                    if (d / "final.restart").exists():
                        local_final = d / "final.restart"
            res["failure"] = fg.failure_picture(prepared, fail, figs / "failure.png", out / "failure" / "vtk",
                                                healed=local_final)
            res["failure"]["restart"] = fail
            try:  # the prepared sample's weak planes (where the fewest contacts cross)
                from ..simulation import Simulation

                res["failure"]["planes"] = fg.plane_profile(Simulation.load(prepared))
            except Exception as e:  # noqa: BLE001
                res["failure"]["planes_error"] = repr(e)
            res["figures"]["failure"] = str(figs / "failure.png")

    res["wall_s"] = time.monotonic() - t0
    res["finished"] = time.strftime("%Y-%m-%dT%H:%M:%S%z")
    cm.write_json(out / "paper.json", res)
    from .report import write_report

    res["report"] = write_report(out, res)
    cm.write_json(out / "paper.json", res)
    cm.log(progress, f"paper: done in {res['wall_s']:.0f} s; report {res['report']}")
    return res


def _sub(a, b):
    return a - b if a is not None and b is not None else None


def _prep_numbers(pr: Mapping[str, Any]) -> Dict[str, Any]:
    keys = ("v", "C", "C_no_rattlers", "rattlers", "C_no_rattlers_min2", "p_sigma0", "steps", "wall_s",
            "criterion_met", "ns_per_particle_step")
    return {"N": pr["N"], "dt": pr["dt"], "sigma0": pr["sigma0"], "gain": pr["gain"], "max_speed": pr["max_speed"],
            "prep_mu": pr["config"]["prep_mu"], "width": pr["config"]["width"],
            "stage1": {k: pr["stage1"][k] for k in keys}, "stage2": {k: pr["stage2"][k] for k in keys},
            "wall_s": pr["wall_s"]}


def _curve_numbers(p: Mapping[str, Any]) -> Dict[str, Any]:
    keys = ("mode", "kc_k2", "rate", "peak_sigma0", "strain_at_peak", "peak_at_end", "no_strength",
            "stiffness_sigma0", "peak_volume_sigma0", "stiffness_volume_sigma0", "N", "steps", "wall_s",
            "ns_per_particle_step", "csv", "relax")
    out = {k: p.get(k) for k in keys}
    try:  # C_i against the fit window (the report's evidence that the window is not the cause)
        c = ux.read_curve(p["csv"])
        out["stiffness_windows"] = cm.stiffness_windows(c["strain"], c["sigma_axial_sigma0"])
    except Exception:  # noqa: BLE001  (a missing curve must not lose the numbers)
        pass
    return out


def _ratios(points: Sequence[Mapping[str, Any]]) -> List[Dict[str, Any]]:
    out = []
    for kc in sorted({p["kc_k2"] for p in points}):
        c = next((p for p in points if p["kc_k2"] == kc and p["mode"] == "compression"), None)
        t = next((p for p in points if p["kc_k2"] == kc and p["mode"] == "tension"), None)
        if c and t:
            # no tensile strength (kc = 0): the ratio is meaningless
            strong = (not t.get("no_strength") and t["peak_sigma0"] < 0
                      and abs(t["peak_sigma0"]) > 0.01 * abs(c["peak_sigma0"]))
            out.append({"kc_k2": kc, "compression_peak": c["peak_sigma0"],
                        "tension_peak": None if t.get("no_strength") else t["peak_sigma0"],
                        "ratio": abs(c["peak_sigma0"] / t["peak_sigma0"]) if strong else None})
    return out


def estimate_runtime(scale: str = "paper", ns_per_particle_step: float = 145.0, workers: int = 2,
                     ns_swelling: float = 56.0) -> Dict[str, float]:
    """Rough run time of `paper` from the particle-steps of each part and the measured cost
    per particle-step (single thread; dense samples ~145 ns, the mostly gaseous swelling test
    ~56 ns on the development machine), in seconds; sweeps divided over `workers`."""
    import math as m

    pc = prep.config(scale)
    n = pc["n"]
    r = pc["radius"]
    mat = cm.material(cm.TABLE2)
    mred = 0.5 * cm.sphere_mass(r * (1 - 3 * pc["width"]), mat.density)
    tc = m.pi / m.sqrt(mat.k2 / mred)
    dt = tc * pc["dt_frac"]
    prep_steps = 400_000 if scale == "paper" else 100_000
    uc = ux.PAPER if scale == "paper" else ux.QUICK
    rate = uc["rate"]

    def usteps(eps, rt):
        return m.pi * eps / (2 * rt) / dt

    fig3 = sum(usteps(uc["eps_max"][md], rate) for md in ux.MODES) * len(FIG3_KC)
    fig3 += usteps(uc["eps_max"]["tension"], rate) + sum(usteps(uc["eps_max"][md], rate / 2) for md in ux.MODES)
    unhealed = sum(usteps(uc["eps_max"][md], rate) for md in ux.MODES)
    branches = (4 + 3 + 3 + 3 + 1) * 0.7 * usteps(0.06, rate)
    sc = sw.config(scale)
    mat1 = cm.material(cm.TABLE1)
    tc0 = m.pi / m.sqrt(mat1.k2 / (0.5 * cm.sphere_mass(sc["a0"], mat1.density)))
    g = sc["g_r"]
    v0 = sc["n_side"] ** 3 * 4 / 3 * m.pi * sc["a0"] ** 3 / sc["box_side"] ** 3
    tg = m.log(sc["v_max"] / v0) / (3 * g)
    sw_steps = (1 - m.exp(-1.5 * g * tg)) / (1.5 * g * tc0 * sc["dt_frac"])
    nsw = sc["n_side"] ** 3
    fig2 = sw_steps * len(_fig2_points()) + 2 * sw_steps
    c = ns_per_particle_step * 1e-9
    out = {"prep_s": 2 * prep_steps * n * c, "fig2_s": fig2 * nsw * ns_swelling * 1e-9 / workers,
           "fig3_s": fig3 * n * c / workers, "fig4_s": (unhealed + branches) * n * c / workers}
    out["total_s"] = sum(out.values())
    return out
