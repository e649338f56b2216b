"""Contact probes: the compiled contact law along prescribed paths, without a simulation.

They run the same function as the time step (`sinterdem-core`'s `normal_force` and `luding`),
quasi-statically (no viscous terms).
"""
from __future__ import annotations

from typing import Dict, Optional, Sequence

import numpy as np

from . import _core
from .errors import ParameterError
from .material import Material


def _arr(x, name: str) -> np.ndarray:
    a = np.ascontiguousarray(x, dtype=np.float64)
    if a.ndim != 1:
        raise ParameterError(f"'{name}' must be a 1-d sequence of overlaps (m)")
    return a


def normal_history(material: Material, overlaps: Sequence[float], r1: float, r2: Optional[float] = None) -> Dict[str, np.ndarray]:
    """The normal force and the history after each prescribed overlap.

    Returns arrays: overlap, force [N] (positive = repulsive), delta_max, delta_0 (plastic
    overlap) [m], k_star (un-/reloading stiffness) [N/m]. r2=None is a flat wall (d* = 2 r1).
    An overlap <= 0 ends the contact and erases its history, as in a simulation; there the
    force, delta_max and delta_0 are 0 and k_star is NaN (no contact, no stiffness: a gap in a
    plot rather than a value)."""
    d = _arr(overlaps, "overlaps")
    f, dm, d0, k = _core.normal_path(material.as_dict(), d.tobytes(), float(r1), None if r2 is None else float(r2))
    conv = lambda b: np.frombuffer(b, dtype=np.float64).copy()  # noqa: E731
    return {"overlap": d, "force": conv(f), "delta_max": conv(dm), "delta_0": conv(d0), "k_star": conv(k)}


def normal_path(material: Material, overlaps: Sequence[float], r1: float, r2: Optional[float] = None) -> np.ndarray:
    """Normal force [N] (positive = repulsive) after each prescribed overlap [m]."""
    return normal_history(material, overlaps, r1, r2)["force"]


def tangential_path(material: Material, overlap: float, displacements, r1: float, r2: Optional[float] = None) -> np.ndarray:
    """Tangential force vectors (M, 3) [N] for prescribed tangential displacements (M, 3) [m]
    of particle 1 relative to 2 at a fixed overlap; the contact normal is +z (z components are
    ignored). The overlap is reached on the virgin branch."""
    x = np.ascontiguousarray(displacements, dtype=np.float64)
    if x.ndim != 2 or x.shape[1] != 3:
        raise ParameterError(f"'displacements' must be an (M, 3) array, got shape {x.shape}")
    b = _core.tangential_path(material.as_dict(), float(overlap), x.tobytes(), float(r1), None if r2 is None else float(r2))
    return np.frombuffer(b, dtype=np.float64).reshape(-1, 3).copy()


def cycle(material: Material, r1: float, r2: Optional[float] = None, delta_max_frac: float = 1.3, n: int = 400) -> Dict[str, np.ndarray]:
    """A loading/unloading/tension/reloading path like review Fig. 1: load beyond the plastic
    limit in steps with partial unloads into tension, then unload to separation."""
    d_star = 2.0 * r1 if r2 is None else 2.0 * r1 * r2 / (r1 + r2)
    lim = material.plastic_limit(d_star)
    if not np.isfinite(lim):
        lim = material.phi_f * d_star
    legs = [(0.0, 0.35), (0.35, 0.05), (0.05, 0.7), (0.7, 0.1), (0.1, delta_max_frac), (delta_max_frac, 0.0)]
    path = np.concatenate([np.linspace(a, b, n)[1:] for a, b in legs]) * lim
    return normal_history(material, path, r1, r2)


def healing_prefactor(kappa_1, kappa_t):
    """B = (1/kappa_1 - 1)/(kappa_1/kappa_t + 1) of review eq. (1); kappa_1 = k1/k2,
    kappa_t = kc/k2. B = 0 for kappa_t = 0."""
    k1 = np.asarray(kappa_1, dtype=float)
    kt = np.asarray(kappa_t, dtype=float)
    # written so that NaN fails too
    if not np.all((k1 > 0) & (k1 <= 1)):
        raise ParameterError(f"parameter 'kappa_1' = {kappa_1} is invalid: allowed 0 < kappa_1 <= 1")
    if not np.all((kt >= 0) & np.isfinite(kt)):
        raise ParameterError(f"parameter 'kappa_t' = {kappa_t} is invalid: allowed a finite kappa_t >= 0")
    with np.errstate(divide="ignore", invalid="ignore"):
        b = np.where(kt > 0, (1.0 / k1 - 1.0) / (k1 / np.where(kt > 0, kt, 1.0) + 1.0), 0.0)
    return float(b) if b.ndim == 0 else b


def _phi(phi) -> np.ndarray:
    phi = np.asarray(phi, dtype=float)
    if not np.all((phi >= 0) & (phi <= 1)):
        raise ParameterError(f"parameter 'phi' = {phi} is invalid: allowed 0 <= phi <= 1 (p/p_max)")
    return phi


def healing_potential(phi, kappa_1, kappa_t):
    """-c/p_max = B Phi^2 / (B Phi + 1) (review eq. 1, its last line, and the spec), Phi =
    p/p_max in [0, 1].

    This B-form is the review's; it equals what the contact law gives only where kappa_t =
    kappa_1: the review's first line of eq. 1 (`healing_potential_of_the_law`) has
    kappa_t (1 - kappa_1) Phi where this form's denominator, times kappa_1 (kappa_1 +
    kappa_t), has kappa_1 (1 - kappa_1) Phi (a review of 2026-12-21: 0.1333 against the law's
    0.1714 at kappa_1 = 0.2, kappa_t = 0.4, Phi = 0.3). Kept because the spec and the review's
    B table use it."""
    phi = _phi(phi)
    b = healing_prefactor(kappa_1, kappa_t)
    return b * phi**2 / (b * phi + 1.0)


def healing_potential_of_the_law(phi, kappa_1, kappa_t):
    """The largest attraction -f_min/(k1 delta_lim) after loading to delta_max = Phi
    delta_lim, as Luding's law gives it (review eq. 1, first line): (kappa_t/kappa_1)
    (1 - kappa_1) Phi^2 / (kappa_1 + kappa_t + (1 - kappa_1) Phi). The unloading stiffness
    is k* = k1 + (k2 - k1) Phi, the plastic overlap delta_0 = (1 - k1/k*) delta_max, and the
    unloading line k* (delta - delta_0) meets the adhesive line -kc delta at f_min = -kc k*
    delta_0/(k* + kc). Equal to `healing_potential` where kappa_t = kappa_1."""
    phi = _phi(phi)
    healing_prefactor(kappa_1, kappa_t)  # (the same checks of kappa_1 and kappa_t)
    k1 = np.asarray(kappa_1, dtype=float)
    kt = np.asarray(kappa_t, dtype=float)
    out = kt / k1 * (1.0 - k1) * phi**2 / (k1 + kt + (1.0 - k1) * phi)
    return float(out) if np.ndim(out) == 0 else out
