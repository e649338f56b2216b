"""Figures of the contact law and of time series, drawn with matplotlib's Agg canvas (no
display, no pyplot state): review Fig. 1 (force against overlap over a loading, unloading,
tension and reloading cycle), review eq. (1) (healing potential), and CSV columns.

Each function returns the path it wrote (or the Figure when path is None).
"""
from __future__ import annotations

import difflib
import math
import os
from pathlib import Path
from typing import Optional, Sequence, Union

import numpy as np

from .errors import ParameterError

PathLike = Union[str, os.PathLike]


def _figure(size=(6.4, 4.8)):
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=size, layout="constrained")
    FigureCanvasAgg(fig)
    return fig


#: The image formats a figure may be written in, by the file's suffix.
IMAGE_FORMATS = ("png", "pdf", "svg")


def _save(fig, path: Optional[PathLike]):
    if path is None:
        return fig
    p = Path(path)
    fmt = p.suffix[1:].lower()
    if fmt not in IMAGE_FORMATS:  # (it wrote PNG bytes into any name, fig.pdf too)
        raise ParameterError(f"figure file {str(p)!r}: the suffix {p.suffix or '(none)'!r} is invalid: allowed "
                             + ", ".join(f".{f}" for f in IMAGE_FORMATS))
    p.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(p, format=fmt, dpi=120)
    return p


def default_material():
    """The material of the contact figures when none is given: the review's Table 2 contact
    (k2 = 5e4 N/m, k1/k2 = 0.5) with adhesion kc/k2 = 0.2 and phi_f = 0.05."""
    from .material import Material

    return Material.from_ratios(k2=5e4, k1_k2=0.5, kc_k2=0.2, phi_f=0.05)


def force_overlap_figure(material, r1: float, r2: Optional[float] = None, path: Optional[PathLike] = None):
    """Review Fig. 1: the normal force against the overlap along `sinterdem.contact.cycle`
    (loading past the plastic limit with partial unloads into tension, then unloading to
    separation), computed by the compiled contact law, with the limit lines k1 delta (virgin
    loading), k2 (delta - phi_f d*) (limit branch) and -kc delta (adhesive limit). r1, r2 in m
    (r2=None: a flat wall)."""
    from .contact import cycle

    h = cycle(material, r1, r2)
    d, f = h["overlap"], h["force"]
    d_star = 2.0 * r1 if r2 is None else 2.0 * r1 * r2 / (r1 + r2)
    lim = material.plastic_limit(d_star)
    dmax = float(np.max(d))
    x = np.linspace(0.0, dmax, 200)
    fig = _figure()
    ax = fig.add_subplot()
    ax.plot(d, f, color="k", lw=1.8, label="contact law (sinterdem.contact.cycle)")
    xl = x[x <= min(lim, dmax)] if math.isfinite(lim) else x
    ax.plot(xl, material.k1 * xl, "--", color="tab:blue", label=r"$k_1\,\delta$ (virgin loading)")
    d0 = material.phi_f * d_star
    if material.k2 > material.k1:
        x2 = x[x >= d0]
        ax.plot(x2, material.k2 * (x2 - d0), "--", color="tab:red",
                label=r"$k_2\,(\delta - \phi_f d^*)$ (limit branch)")
    if material.kc > 0:
        ax.plot(x, -material.kc * x, "--", color="tab:green", label=r"$-k_c\,\delta$ (adhesive limit)")
    ax.axhline(0.0, color="0.6", lw=0.8)
    if math.isfinite(lim) and lim <= dmax:
        ax.axvline(lim, color="0.6", lw=0.8, ls=":")
        ax.annotate(r"$\delta_{lim}$", (lim, 0.0), xytext=(4, 4), textcoords="offset points", color="0.4")
    ax.set_xlabel(r"overlap $\delta$ [m]")
    ax.set_ylabel(r"normal force $f$ [N] (repulsive > 0)")
    ax.set_title(f"k1/k2 = {material.k1 / material.k2:.3g}, kc/k2 = {material.kc / material.k2:.3g}, "
                 f"phi_f = {material.phi_f:.3g}, d* = {d_star:.3g} m", fontsize=9)
    ax.legend(fontsize=8, loc="upper left")
    return _save(fig, path)


def healing_potential_figure(path: Optional[PathLike], kappa_1: float = 0.2,
                             kappa_t_values: Sequence[float] = (0, 0.1, 0.2, 0.4, 0.5, 0.6, 1, 2, 5, 20)):
    """Review eq. (1): the healing potential -c/p_max = B Phi^2/(B Phi + 1) against
    Phi = p/p_max, one curve per kappa_t = kc/k2, at kappa_1 = k1/k2."""
    from .contact import healing_potential

    phi = np.linspace(0.0, 1.0, 201)
    fig = _figure()
    ax = fig.add_subplot()
    for kt in kappa_t_values:
        ax.plot(phi, healing_potential(phi, kappa_1, kt), label=rf"$\kappa_t$ = {kt:g}")
    ax.set_xlabel(r"$\Phi = p/p_{max}$ [-]")
    ax.set_ylabel(r"healing potential $-c/p_{max}$ [-]")
    ax.set_title(rf"review eq. (1), $\kappa_1 = k_1/k_2$ = {kappa_1:g}", fontsize=10)
    ax.set_xlim(0.0, 1.0)
    ax.legend(fontsize=8, ncol=2, loc="upper left")
    return _save(fig, path)


def _column(data, units, name: str, csv_path) -> np.ndarray:
    if name not in data:
        # a column the name begins (p: pressure), else the closest spelling
        m = [c for c in data if c.startswith(name)][:1] or difflib.get_close_matches(name, list(data), n=1)
        raise ParameterError(f"column '{name}' is not in {csv_path}" + (f"; did you mean '{m[0]}'?" if m else "")
                             + f" (columns: {', '.join(data)})")
    return data[name]


def _stage_rows(data, csv_path, stage: Union[int, str, Sequence[Union[int, str]]]) -> np.ndarray:
    """The rows of one stage of a run's thermo.csv, or of several (a list, or a comma list
    "load,healed"): each by its number in the `stage` column (0 is the first) or by its name,
    from the config.json that `sinterdem run` writes beside it."""
    if isinstance(stage, str) and "," in stage:
        stage = [x.strip() for x in stage.split(",") if x.strip()]
    if isinstance(stage, (list, tuple)):
        rows = np.zeros(len(data.get("stage", [])), dtype=bool)
        for one in stage:
            rows |= _stage_rows(data, csv_path, one)
        return rows
    import json

    if "stage" not in data:
        raise ParameterError(f"{csv_path} has no 'stage' column: --stage needs a thermo.csv of `sinterdem run`")
    names = []
    cfg = Path(csv_path).with_name("config.json")
    if cfg.exists():
        try:
            names = [st["name"] for st in json.loads(cfg.read_text(encoding="utf-8"))["stage"]]
        except (OSError, ValueError, KeyError, TypeError):
            names = []
    present = sorted({int(v) for v in data["stage"]})
    if isinstance(stage, str) and not stage.lstrip("-").isdigit():
        if stage not in names:
            known = ", ".join(f"{k} {n!r}" for k, n in enumerate(names)) or "none (no config.json beside the file)"
            raise ParameterError(f"parameter 'stage' = {stage!r} is invalid: allowed a stage number "
                                 f"{present} or name (stages: {known})")
        k = names.index(stage)
    else:
        k = int(stage)
    if k not in present:
        raise ParameterError(f"parameter 'stage' = {stage!r} is invalid: allowed one of the stages in "
                             f"{csv_path}: {present}" + (f" ({', '.join(repr(n) for n in names)})" if names else ""))
    return data["stage"] == k


def plot_timeseries(csv_path: PathLike, x: str, y: Union[str, Sequence[str]], path: PathLike,
                    logx: bool = False, logy: bool = False, stage: Union[int, str, None] = None):
    """Plots columns `y` (one name or several) of a CSV time series against column `x`
    (units from the file's header in the labels) and writes it to `path` (.png, .pdf or .svg).
    `stage`: only the rows of that stage of a run (its number, 0 first, or its name), or of
    several (a list, or a comma list such as "load,healed")."""
    from .io.timeseries import read_csv

    ys = [y] if isinstance(y, str) else list(y)
    try:
        data, units = read_csv(csv_path)
    except ValueError as e:
        raise ParameterError(f"{csv_path}: not a readable CSV time series: {e}") from None
    if stage is not None:
        rows = _stage_rows(data, csv_path, stage)
        data = {n: v[rows] for n, v in data.items()}
    xv = _column(data, units, x, csv_path)
    cols = [(n, _column(data, units, n, csv_path)) for n in ys]
    fig = _figure()
    ax = fig.add_subplot()
    for n, v in cols:
        u = units.get(n, "")
        ax.plot(xv, v, label=f"{n} [{u}]" if u else n)
    ux = units.get(x, "")
    ax.set_xlabel(f"{x} [{ux}]" if ux else x)
    yu = {units.get(n, "") for n in ys}
    ax.set_ylabel(", ".join(ys) + (f" [{yu.pop()}]" if len(yu) == 1 and "" not in yu else ""))
    if logx:
        ax.set_xscale("log")
    if logy:
        ax.set_yscale("log")
    if len(ys) > 1:
        ax.legend(fontsize=8)
    ax.set_title(Path(csv_path).name + (f", stage {stage}" if stage is not None else ""), fontsize=9)
    return _save(fig, path)
