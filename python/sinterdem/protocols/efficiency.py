"""Healing efficiency (Luding and Suiker 2008): healing strength s = sigma_SH / sigma_max and
healing strain e = eps_SH / eps_max.

eps_SH is the strain at which healing starts, sigma_SH the peak stress reached after that
healing, sigma_max and eps_max the peak stress and the strain at the peak of a reference
curve. The review does not say which reference; we report three, named:

- "strong_unhealed": sigma_max of the strong (envelope) sample, eps_max of the unhealed one
  (the combination under which the review's s ~ 1 at small e fits);
- "unhealed": both from the unhealed (weak) curve;
- "strong": both from the strong curve.
"""
from __future__ import annotations

import math
from typing import Any, Dict, List, Mapping, Sequence

REFERENCES = ("strong_unhealed", "unhealed", "strong")


def _ratio(a: float, b: float) -> float:
    try:
        return float(a) / float(b) if b not in (0, None) and math.isfinite(float(b)) else math.nan
    except (TypeError, ValueError):
        return math.nan


def efficiency(unhealed: Mapping[str, Any], strong: Mapping[str, Any],
               branches: Sequence[Mapping[str, Any]]) -> List[Dict[str, Any]]:
    """One row per healing branch: eps_SH, sigma_SH and (s, e) against each reference.
    `unhealed`/`strong`: analyses with peak_sigma0 and strain_at_peak; each branch: eps_heal
    and peak_after_sigma0 (and strain_at_peak_after; with `losses`, those after the healing,
    the row gets E_diss_after_heal_viscous, _friction, _plastic, _background and _total, J)."""
    refs = {
        "strong_unhealed": (strong["peak_sigma0"], unhealed["strain_at_peak"]),
        "unhealed": (unhealed["peak_sigma0"], unhealed["strain_at_peak"]),
        "strong": (strong["peak_sigma0"], strong["strain_at_peak"]),
    }
    rows = []
    for b in sorted(branches, key=lambda b: abs(b["eps_heal"])):
        row: Dict[str, Any] = {"eps_SH": b["eps_heal"], "sigma_SH_sigma0": b["peak_after_sigma0"],
                               "strain_at_peak_after": b.get("strain_at_peak_after"),
                               # the maximum at the ramp's end: s is a lower bound
                               "peak_at_end": bool(b.get("peak_after_at_end", False))}
        for name, (smax, emax) in refs.items():
            row[f"s_{name}"] = _ratio(b["peak_after_sigma0"], smax)
            row[f"e_{name}"] = _ratio(b["eps_heal"], emax)
        for k, v in (b.get("losses") or {}).items():
            row[f"E_diss_after_heal_{k}"] = float(v)
        rows.append(row)
    return rows


def markdown_table(rows: Sequence[Mapping[str, Any]], mode: str = "") -> str:
    head = ("| eps_SH | sigma_SH/sigma_0 | e (eps_max unhealed) | s (sigma_max strong) | "
            "s (sigma_max unhealed) | e, s (both strong) |\n|---|---|---|---|---|---|\n")
    lines = []
    for r in rows:
        end = " (ramp end)" if r.get("peak_at_end") else ""
        lines.append(f"| {r['eps_SH']:+.4f} | {r['sigma_SH_sigma0']:+.4g}{end} | {r['e_strong_unhealed']:.3f} | "
                     f"{r['s_strong_unhealed']:.3f} | {r['s_unhealed']:.3f} | "
                     f"{r['e_strong']:.3f}, {r['s_strong']:.3f} |")
    return (f"{mode}\n\n" if mode else "") + head + "\n".join(lines) + "\n"
