"""The markdown report of `sinterdem paper`: each number of ours next to the review's (and
Luding 2008's where the spec gives them), with the difference."""
from __future__ import annotations

import math
import os
from pathlib import Path
from typing import Any, List, Mapping, Optional

from . import common as cm
from .efficiency import markdown_table

R = cm.REVIEW


def _f(x, fmt=".4g") -> str:
    if x is None:
        return "-"
    if isinstance(x, str):
        return x
    try:
        if not math.isfinite(float(x)):
            return "-"
    except (TypeError, ValueError):
        return str(x)
    return format(float(x), fmt)


def _diff(ours, ref) -> str:
    try:
        o, r = float(ours), float(ref)
    except (TypeError, ValueError):
        return "-"
    if not (math.isfinite(o) and math.isfinite(r)) or r == 0:
        return "-"
    return f"{o - r:+.4g} ({100 * (o - r) / abs(r):+.1f} %)"


def _img(path: Optional[str], base: Path, alt: str) -> str:
    if not path:
        return ""
    try:
        rel = os.path.relpath(path, base)
    except ValueError:
        rel = path
    return f"![{alt}]({rel})\n"


def write_report(outdir: os.PathLike, res: Mapping[str, Any]) -> str:
    out = Path(outdir)
    figs = res.get("figures", {})
    L: List[str] = []
    L.append(f"# sinterdem: the review's experiments ({res.get('scale')} scale)\n")
    L.append(f"Run {res.get('started', '')} - {res.get('finished', '')}, wall time of this invocation {_f(res.get('wall_s'), '.0f')} s (finished parts are reused). "
             "Stresses are / sigma_0 = k1/(2 R_mean), compression positive; strain (L0 - L)/L0. "
             "Numbers of the review are targets to compare with, not inputs.\n")

    # ---------------------------------------------------------------- preparation
    if "prep" in res:
        p = res["prep"]
        L.append("## Sample preparation (review 3.2)\n")
        L.append(f"N = {p['N']}, Gaussian radii (std {100 * p['width']:.0f} % of R = 5 um), dt = {_f(p['dt'], '.3g')} s, "
                 f"servo gain {_f(p['gain'], '.3g')} m/(s Pa), max wall speed {_f(p['max_speed'], '.3g')} m/s; "
                 f"friction during the hydrostatic compaction mu = {p['prep_mu'] if p['prep_mu'] is not None else 'Table 2 (1)'}, "
                 "mu = 1 from stage 2 on. C: all particle contacts, 2 N_c / N; C*: rattlers (fewer than 4 contacts, "
                 "walls counted, iteratively) removed; C*(2): fewer than 2.\n")
        L.append("| stage | quantity | ours | review | Luding 2008 | ours - review |\n|---|---|---|---|---|---|")
        for st, key in (("1 (p_s/sigma_0 = 0.04)", "stage1"), ("2 (kc/k2 = 1/5, p_s/sigma_0 = 4e-5)", "stage2")):
            o = p[key]
            ref = R[key]
            L.append(f"| {st} | v | {_f(o['v'])} | {ref['v']} | {ref['luding2008']['v']} | {_diff(o['v'], ref['v'])} |")
            L.append(f"| {st} | C | {_f(o['C'])} | {ref['C']} | {ref['luding2008']['C']} | {_diff(o['C'], ref['C'])} |")
            L.append(f"| {st} | C* | {_f(o['C_no_rattlers'])} | - | - | - |")
            L.append(f"| {st} | C*(2) | {_f(o['C_no_rattlers_min2'])} | - | - | - |")
            L.append(f"| {st} | p/sigma_0 (volume average) | {_f(o['p_sigma0'])} | - | - | - |")
        if "prep_literal" in res:
            q = res["prep_literal"]
            L.append("")
            L.append(f"With Table 2's mu = 1 also during the compaction (prep_literal/): stage 1 v = {_f(q['stage1']['v'])}, "
                     f"C = {_f(q['stage1']['C'])}; stage 2 v = {_f(q['stage2']['v'])}, C = {_f(q['stage2']['C'])} "
                     f"(differences to the review: {_diff(q['stage1']['v'], R['stage1']['v'])}, "
                     f"{_diff(q['stage1']['C'], R['stage1']['C'])}; {_diff(q['stage2']['v'], R['stage2']['v'])}, "
                     f"{_diff(q['stage2']['C'], R['stage2']['C'])}).")
        L.append("")
        L.append(_img(figs.get("preparation"), out, "preparation"))

    # ---------------------------------------------------------------- Fig. 2
    if "fig2" in res:
        L.append("## Swelling test (review 3.1, Fig. 2)\n")
        L.append("Periodic cube, equal spheres, radii grow as da/dt = g_r a at constant volume, Table 1 parameters. "
                 "v at given p d/k1 (contact pressure, first reached):\n")
        L.append("| mu | mu_r = mu_o | g_r [1/s] | v(1e-4) | v(1e-3) | v(1e-2) | v(0.04) | v(0.1) | wall [s] |\n"
                 "|---|---|---|---|---|---|---|---|---|")
        for x in res["fig2"]:
            va = x["v_at"]
            L.append(f"| {x['mu']:g} | {x['mu_r']:g} | {x['g_r']:g} | {_f(x['v_low'])} | {_f(va.get('0.001'))} | "
                     f"{_f(va.get('0.01'))} | {_f(va.get('0.04'))} | {_f(va.get('0.1'))} | {_f(x['wall_s'], '.0f')} |")
        lows = [x["v_low"] for x in res["fig2"] if x["v_low"] is not None]
        if lows:
            lo, hi = R["v_low_pressure_range"]
            L.append("")
            L.append(f"Low-pressure densities (p d/k1 = 1e-4) span {_f(min(lows))} - {_f(max(lows))}; review: "
                     f"about {lo} - {hi} ({_diff(min(lows), lo)}, {_diff(max(lows), hi)}).")
        rm = [x for x in res["fig2"] if x["mu"] == 1.0 and x["mu_r"] == 0.0]
        if rm:
            L.append(f"At p d/k1 = 0.04 with mu = 1 and the lowest rolling resistance: v = {_f(rm[0]['v_at'].get('0.04'))}; "
                     f"the review says the prepared sample's v = 0.676 is consistent with it "
                     f"({_diff(rm[0]['v_at'].get('0.04'), 0.676)}).")
        c = res.get("fig2_convergence")
        if c:
            L.append("")
            L.append(f"Growth-rate check (mu = 1, mu_r = 0.1): g_r = {c['g_r']:g}/s against {c['g_r_slow']:g}/s, "
                     "change of v at p d/k1 = " + ", ".join(f"{k}: {_f(v, '+.4f')}" for k, v in c["dv"].items()) + ".")
        L.append("")
        L.append(_img(figs.get("fig2"), out, "Fig. 2"))
        L.append(_img(figs.get("fig2_convergence"), out, "growth-rate check"))

    # ---------------------------------------------------------------- Fig. 3
    if "fig3" in res:
        L.append("## Uniaxial compression and tension (review 3.3, Fig. 3)\n")
        L.append("| kc/k2 | mode | rate [1/s] | peak | strain at peak | C_i (wall) | C_i review | C_i - review | peak (volume avg) |\n"
                 "|---|---|---|---|---|---|---|---|---|")
        for x in sorted(res["fig3"], key=lambda x: (x["mode"], x["kc_k2"], -x["rate"])):
            L.append(f"| {x['kc_k2']:g} | {x['mode']} | {x['rate']:g} | {_f(x['peak_sigma0'])} | {_f(x['strain_at_peak'])} | "
                     f"{_f(x['stiffness_sigma0'], '.3g')} | {R['Ci_sigma0']} | {_diff(x['stiffness_sigma0'], R['Ci_sigma0'])} | "
                     f"{_f(x['peak_volume_sigma0'])} |")
        if res.get("fig3_ratio"):
            L.append("")
            L.append("| kc/k2 | compressive peak | tensile peak | ratio | review | Luding 2008 | ratio - review |\n|---|---|---|---|---|---|---|")
            for r in res["fig3_ratio"]:
                L.append(f"| {r['kc_k2']:g} | {_f(r['compression_peak'])} | {_f(r['tension_peak'])} | {_f(r['ratio'], '.3g') if r['ratio'] is not None else 'n/a (no tensile strength)'} | "
                         f"~{R['compression_over_tension']:g} | {R['compression_over_tension_luding2008']} | "
                         f"{_diff(r['ratio'], R['compression_over_tension'])} |")
        conv = res.get("fig3_convergence", {})
        if conv:
            L.append("")
            L.append("Rate check (kc/k2 = 1/5): " + "; ".join(
                f"{m}: peak {_f(c['peak'])} at {c['rate']:g}/s, {_f(c['peak_slow'])} at {c['rate_slow']:g}/s "
                f"({100 * c['rel_change']:+.1f} %)" for m, c in conv.items()) + ".")
        L.append("")
        L.append(_img(figs.get("fig3"), out, "Fig. 3"))

    # ---------------------------------------------------------------- Fig. 4
    if res.get("fig4"):
        L.append("## Self-healing (review 3.4, Fig. 4) and healing efficiency\n")
        L.append("Global healing of all contacts (compression kc/k2 = 1/5 -> 1, tension -> 20) at the review's strains "
                 "and at e = 0.5, 1, 1.5 of our unhealed peak strain; each branch continues the same ramp from a "
                 f"restart of the unhealed run. Review: s ~ {R['s_small_e']} for e < 0.5, ~ {R['s_large_e']} for 0.5 < e < 1.5.\n")
        for mode, h in res["fig4"].items():
            u, s = h["unhealed"], h["strong"]
            L.append(f"### {mode}\n")
            L.append(f"Unhealed (kc/k2 = {u['kc_k2']:g}): peak {_f(u['peak_sigma0'])} at {_f(u['strain_at_peak'])}, "
                     f"C_i = {_f(u['stiffness_sigma0'], '.3g')}; strong (kc/k2 = {s['kc_k2']:g}, healed at zero strain): "
                     f"peak {_f(s['peak_sigma0'])} at {_f(s['strain_at_peak'])}, C_i = {_f(s['stiffness_sigma0'], '.3g')}.\n")
            L.append(markdown_table(h["efficiency"]))
            L.append(_img(figs.get(f"fig4_{mode}"), out, f"Fig. 4 {mode}"))
            rows = h["efficiency"]
            small = [r["s_strong_unhealed"] for r in rows if r["e_strong_unhealed"] is not None and abs(r["e_strong_unhealed"]) < 0.5]
            mid = [r["s_strong_unhealed"] for r in rows if r["e_strong_unhealed"] is not None and 0.5 <= abs(r["e_strong_unhealed"]) <= 1.5]
            if small or mid:
                L.append(f"Mean s (sigma_max strong, eps_max unhealed): e < 0.5: {_f(sum(small) / len(small) if small else None, '.3f')} "
                         f"(review ~1, {_diff(sum(small) / len(small) if small else None, 1.0)}); 0.5 <= e <= 1.5: "
                         f"{_f(sum(mid) / len(mid) if mid else None, '.3f')} (review ~0.4, "
                         f"{_diff(sum(mid) / len(mid) if mid else None, 0.4)}).\n")
        L.append(_img(figs.get("s_of_e"), out, "s(e)"))
    if res.get("fig4_local"):
        L.append("### Local healing (tension)\n")
        L.append("Contacts with f_hys <= 0.9 f_min (near their tensile limit) heal to kc/k2 = 20, every 2000 steps "
                 "from the healing strain on; new contacts keep kc/k2 = 1/5.\n")
        for b in res["fig4_local"]["branches"]:
            L.append(f"- healed from eps = {_f(b['eps_heal'], '+.4f')}: {b['n_healed']} contact healings, "
                     f"peak after healing {_f(b['peak_after_sigma0'])}")
        L.append(markdown_table(res["fig4_local"]["efficiency"]))
        L.append(_img(figs.get("fig4_local"), out, "local healing"))
    if res.get("failure"):
        f = res["failure"]
        L.append("## The sample at tensile failure\n")
        L.append(f"{f['n_broken']} of {f['n_start']} particle contacts broken; the broken fraction peaks at "
                 f"z/L = {_f(f['z_max_broken'], '.2f')} (review: tensile failure at the sample centre, z/L ~ 0.5). "
                 f"ParaView files of the same moment: {f['vtk_dir']} (failure_*.pvd: particles, contacts, walls; "
                 "failure_damage_particles.vtu: broken/healed contact counts per particle; "
                 "failure_broken_contacts.vtu: the broken contacts as lines; healed_*: the locally healed run).\n")
        if "healed_n_healed" in f:
            L.append(f"Locally healed run: {f['healed_n_healed']} healed contacts at the end, {f['healed_n_broken']} broken, "
                     f"broken fraction peaks at z/L = {_f(f['healed_z_max_broken'], '.2f')}.\n")
        L.append(_img(figs.get("failure"), out, "failure"))
    L.append(_img(figs.get("contact_law"), out, "contact law"))
    text = "\n".join(L) + "\n"
    path = out / "report.md"
    cm.atomic_write_text(path, text)
    return str(path)
