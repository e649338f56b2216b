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


def _peak(x: Mapping[str, Any]) -> str:
    """A curve's peak for the tables: flagged where the curve has none in its loading direction
    (no tensile stress without adhesion) or its maximum is at the ramp's end (a lower bound)."""
    if x.get("no_strength"):
        return f"none (max {_f(x['peak_sigma0'])})"
    return _f(x["peak_sigma0"]) + (" (ramp end)" if x.get("peak_at_end") else "")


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


# ----------------------------------------------------------------------------- causes
# Where our numbers differ from the review's, the report says why we think so. The evidence
# quoted here comes from targeted runs at N = 1000 from the states of the paper-scale run
# (docs/differences-to-the-review.md lists the scripts and all numbers); the report adds this run's own
# numbers where it has them (contacts lost in stage 2, C_i against the fit window, the
# sample's weak planes).

CAUSE_STAGE2 = (
    "**Why C (and v) after stage 2 are lower.** The relaxation loses the weak contacts of the "
    "compacted packing: a contact that carried little force in stage 1 has a small delta_max, so "
    "k* ~ k1, a small plastic overlap delta_0 = (1 - k1/k*) delta_max and almost no tensile "
    "strength (f_min = -kc (k* - k1)/(k* + kc) delta_max), while the elastic recovery of the whole "
    "sample pulls its particles apart. It is not the dynamics of the release (measured, N = 1000, "
    "from the paper run's stage-1 state): releasing the target over 100 or 1000 crossing times, "
    "a 10x lower wall-speed cap, 10x background damping, or zeroing all velocities every 50 steps "
    "give C = 4.64-4.69, v = 0.615-0.616 (instant release: 4.64, 0.616); adhesion kc/k2 = 1/5 "
    "already in stage 1 gives 4.66. The friction active during the relaxation is the lever: "
    "mu = 0, 0.1, 0.3, 1 during stage 2 give C = 5.71, 5.18, 4.81, 4.64, and mu = 0 with "
    "kc/k2 = 1 gives 6.00 (kc/k2 = 1 or 20 with mu = 1: 5.13, 5.51); a second sample (seed 2) "
    "gives 4.69 by default and 5.78 with mu = 0. Part of it is friction at contacts near zero or "
    "tensile normal force, which Luding's Coulomb limit mu (f_n + kc delta) allows: with mu |f_n| "
    "instead C = 4.93 (mu = 1). Our default switches "
    "Table 2's mu = 1 on at the start of stage 2 (after a frictionless compaction, the only way "
    "we reach the review's stage-1 v = 0.676); how the review's sample kept C = 6.09 with "
    "mu = 1 is not established (the option `relax_mu` of `prepare` runs the relaxation with "
    "another friction). v is 0.615-0.620 in every variant (review 0.63) and reaches 0.63 only "
    "if the sample is released to p_s/sigma_0 = 4e-3 instead of 4e-5: not explained."
)

CAUSE_CI = (
    "**Why C_i is about half the review's.** C_i is the slope d(sigma/sigma_0)/d(epsilon) at the "
    "start of loading, the review's 'initial (elastic) axial stiffness' C_i/sigma_0 = 1.04 (stress "
    "per unit strain, in units of sigma_0); ours measures the same thing, over the first 5e-4 of "
    "strain. The measurement is not the cause: wall stress against volume average (equal within "
    "0.001) and the rate (250/s: 0.43-0.45, 500/s: 0.44-0.46) change it little, and the cosine "
    "ramp starts from rest, so the start is quasi-static. The fit window matters in tension, "
    "whose curve bends from the start (paper run, kc/k2 = 1/5: 0.41 at 2.5e-4 to 0.22 at 5e-3, "
    "compression 0.46 to 0.40; this run's windows below), but even the smallest leaves C_i "
    "under half the review's. It follows the sample's coordination: the same compression (500/s, mu = 1, "
    "kc/k2 = 1/5) of samples relaxed with mu = 0 (C = 5.67) and mu = 0, kc/k2 = 1 (C = 5.98) "
    "gives C_i = 0.83 and 0.91 (tension of the first: 0.83-0.92), against 0.44 at C = 4.68. "
    "Established cause: the contacts lost in stage 2 (above); at the review's C = 6.09 we expect "
    "C_i ~ 0.95. For kc/k2 <= 0.1 it is lower still, also after the relaxation at p_s that now "
    "follows a lowered kc (tested 2026-12-21 on a sample prepared as this one: C_i 0.04, 0.23, "
    "0.31 in compression and 0.006, 0.19, 0.21 in tension at kc/k2 = 0, 0.05, 0.1; the "
    "relaxation costs the sample contacts, C 4.63 -> 4.34-4.55, docs/differences-to-the-review.md "
    "section 5)."
)

CAUSE_HEALING = (
    "**Why s stays high for 0.5 < e < 1.5.** The protocol follows the spec (kc of all existing "
    "particle contacts raised at eps_SH, history kept, new contacts healed too; e against the "
    "unhealed peak strain, s against the strong peak). Tested on branches of the paper run "
    "(N = 1000): healing only the existing contacts (new_contacts=False) gives s = 0.97, 0.93 "
    "(tension, e = 0.53, 0.98; default 0.97, 0.87) and 0.93 (compression, e = 0.97; default "
    "0.90); a weaker healing (tension 1/5 -> 1, against the kc/k2 = 1 envelope) gives s = 0.92, "
    "0.87, 0.60 at e = 0.53, 0.98, 1.51 (to 20: 0.97, 0.87, 0.50), compression 1/5 -> 0.5 at "
    "e = 0.97: s = 0.94; the other references raise s "
    "(unhealed peak: s > 1) or halve e (strong peak strain); stopping the loading for 100000 "
    "steps before healing and resuming from rest gives s = 0.86 and 0.48 at e = 0.98 and 1.51 "
    "(without stop 0.87, 0.50). Our samples soften gradually: the "
    "unhealed tensile curve still carries 0.68 of its peak at e = 1.5 (compression 0.86), and "
    "only ~10 % of the contacts are broken at e ~ 1 (206 of 2316 at eps = -0.0098, 238 at "
    "-0.0117), spread over the sample; we think that is why healing them restores most of the "
    "envelope. "
    "Nor is it our low C: the sample relaxed with mu = 0 (C = 5.71) gives s = 0.99 at e = 0.90 "
    "and 0.90 at e = 1.58 in tension. The cause of the review's s ~ 0.4 is not established."
)

CAUSE_FAILURE = (
    "**Why the tensile damage peaks next to a z wall.** Not inertia and not the moving wall: "
    "at half the rate (250/s) the peak stays at z/L = 0.85, the ramp period (1.3e-4 s) is about "
    "2000 sound-crossing times of the sample, and with kc/k2 = 0.1, 0.5, 1 the damage peaks at "
    "z/L = 0.15, next to the fixed wall. The prepared sample's weakest planes are next to the z "
    "walls: each flat wall carries a layer of wall particles (glued to it by kc_pull), and "
    "the planes between it and the second layer are crossed by 96-104 contacts against 135 on average in "
    "the bulk (z/L 0.25-0.75, weakest bulk plane 121), their summed tensile strength is "
    "0.094-0.100 N against 0.105-0.121 N. The two wall interfaces are about equally weak (fewest "
    "contacts at the top, 96 against 99; least strength at the bottom, 0.094 against 0.098 N), "
    "so which of them fails changes with kc. The force is the same through every plane of a quasi-static bar, so it breaks "
    "there. Before the peak the damage is uniform (broken fraction 0.03-0.08 in every slab at "
    "eps = -0.0059); it concentrates in the upper 30 % after the peak. A second sample (seed 2) "
    "fails at z/L = 0.85 too, with 94-95 contacts across its wall planes against 136 in the bulk. "
    "Established cause: the "
    "wall layering of our sample; why the review's sample broke at its centre is not known."
)


def _stage2_evidence(p: Mapping[str, Any]) -> str:
    cl = p.get("contact_loss")
    if not cl:
        return ""
    cls = "; ".join(f"f/<f> in [{c['f_lo']:g}, {'inf' if c['f_hi'] is None else format(c['f_hi'], 'g')}): "
                    f"{_f(100 * c['lost_fraction'] if c['lost_fraction'] is not None else None, '.0f')} %"
                    for c in cl["classes"])
    return (f"This run: of the {cl['n_stage1']} particle contacts at the end of stage 1, stage 2 lost {cl['lost']} "
            f"({_f(100 * cl['lost'] / max(1, cl['n_stage1']), '.0f')} %) and made {cl['new']} new ones; the lost ones "
            f"carried {_f(cl['f_lost_over_mean'], '.2f')} <f> in stage 1 (the kept ones {_f(cl['f_kept_over_mean'], '.2f')} <f>), "
            f"delta_max/R {_f(cl['delta_max_lost_R'], '.3f')} against {_f(cl['delta_max_kept_R'], '.3f')}. "
            f"Lost fraction by stage-1 force: {cls}. Wall contacts: {cl['wall_contacts_stage1']} -> "
            f"{cl['wall_contacts_stage2']}.")


def _ci_evidence(points) -> str:
    parts = []
    for x in sorted(points, key=lambda x: (x["mode"], x["kc_k2"], -x["rate"])):
        w = x.get("stiffness_windows")
        if w and x["kc_k2"] == 0.2:
            parts.append(f"{x['mode']} {x['rate']:g}/s: " + ", ".join(f"{_f(v, '.3f')} ({k})" for k, v in w.items()))
    return ("This run, kc/k2 = 1/5, C_i over strain windows: " + "; ".join(parts) + ".") if parts else ""


def _failure_evidence(f: Mapping[str, Any]) -> str:
    pl = f.get("planes")
    if not pl:
        return ""
    out = [f"This run's prepared sample: {_f(pl.get('bulk_count'), '.0f')} contacts cross a plane in the bulk "
           "(z/L 0.25-0.75) on average"]
    for name, what in (("weakest_low", "near the fixed wall"), ("weakest_high", "near the moving wall"),
                       ("weakest_bulk", "in the bulk")):
        if name in pl:
            out.append(f"weakest plane {what}: z/L = {_f(pl[name]['z'], '.2f')}, {pl[name]['count']} contacts")
    return "; ".join(out) + "."


def write_report(outdir: os.PathLike, res: Mapping[str, Any]) -> str:
    out = Path(outdir)
    figs = res.get("figures", {})
    L: List[str] = []
    L.append(f"# sinterdem: the review's experiments ({res.get('scale')} scale)\n")
    L.append(f"Run {res.get('started', '')} - {res.get('finished', '')}, wall time of this invocation {_f(res.get('wall_s'), '.0f')} s (finished parts are reused). "
             "Stresses are / sigma_0 = k1/(2 R_mean), compression positive; strain (L0 - L)/L0. "
             "Numbers of the review are targets to compare with, not inputs. "
             "The paragraphs 'Why ...' give the causes of the differences, with the evidence of targeted runs "
             "at N = 1000 from the paper-scale run's states (docs/differences-to-the-review.md); the lines 'This run ...' "
             "are this run's own diagnostics.\n")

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
        L.append(CAUSE_STAGE2 + "\n")
        ev = _stage2_evidence(p)
        if ev:
            L.append(ev + "\n")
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
            L.append(f"| {x['kc_k2']:g} | {x['mode']} | {x['rate']:g} | {_peak(x)} | {_f(x['strain_at_peak'])} | "
                     f"{_f(x['stiffness_sigma0'], '.3g')} | {R['Ci_sigma0']} | {_diff(x['stiffness_sigma0'], R['Ci_sigma0'])} | "
                     f"{_f(x['peak_volume_sigma0'])} |")
        if res.get("fig3_ratio"):
            L.append("")
            L.append("| kc/k2 | compressive peak | tensile peak | ratio | review | Luding 2008 | ratio - review |\n|---|---|---|---|---|---|---|")
            for r in res["fig3_ratio"]:
                L.append(f"| {r['kc_k2']:g} | {_f(r['compression_peak'])} | {_f(r['tension_peak'])} | {_f(r['ratio'], '.3g') if r['ratio'] is not None else 'n/a (no tensile strength)'} | "
                         f"~{R['compression_over_tension']:g} | {R['compression_over_tension_luding2008']} | "
                         f"{_diff(r['ratio'], R['compression_over_tension'])} |")
        L.append("")
        L.append(CAUSE_CI + "\n")
        ev = _ci_evidence(res["fig3"])
        if ev:
            L.append(ev + "\n")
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
        L.append(CAUSE_HEALING + "\n")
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
        L.append(CAUSE_FAILURE + "\n")
        ev = _failure_evidence(f)
        if ev:
            L.append(ev + "\n")
        L.append(_img(figs.get("failure"), out, "failure"))
    L.append(_img(figs.get("contact_law"), out, "contact law"))
    text = "\n".join(L) + "\n"
    path = out / "report.md"
    cm.atomic_write_text(path, text)
    return str(path)
