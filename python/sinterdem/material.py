"""Materials: Luding's contact parameters, validated before they reach the core. SI units."""
from __future__ import annotations

import dataclasses
import math
import numbers
from dataclasses import dataclass, field
from typing import Any, Dict, Sequence

import numpy as np

from . import _core
from .errors import ParameterError

_UNITS = {
    "k1": "N/m", "k2": "N/m", "kc": "N/m", "phi_f": "-", "k_s": "N/m", "k_r": "N/m", "k_o": "N/m",
    "mu_s": "-", "mu_d": "-", "mu_r": "-", "mu_o": "-", "gamma_n": "kg/s", "gamma_t": "kg/s",
    "gamma_r": "kg/s", "gamma_o": "kg/s", "gamma_b": "kg/s", "gamma_br": "kg/s", "density": "kg/m^3",
}


def _named_arguments(kind: str, who: str, names: Sequence[str], args: Sequence[Any], kwargs: Dict[str, Any],
                     required: Sequence[str], required_text: str) -> Dict[str, Any]:
    """Positional and keyword arguments as one dict of `names`, refusing unknown names (with a
    "did you mean"), names given twice and missing required ones, each by name."""
    unknown = [k for k in kwargs if k not in names]
    if unknown:
        import difflib

        hints = [f" (did you mean '{m[0]}'?)" if (m := difflib.get_close_matches(k, names, 1)) else "" for k in unknown]
        raise ParameterError(f"unknown {kind} parameter(s) " + ", ".join(f"'{k}'{h}" for k, h in zip(unknown, hints))
                             + f"; allowed: {', '.join(names)}")
    if len(args) > len(names):
        raise ParameterError(f"{who} takes at most {len(names)} positional parameters")
    kwargs = dict(kwargs)
    for name, v in zip(names, args):
        if name in kwargs:
            raise ParameterError(f"{kind} parameter '{name}' given twice")
        kwargs[name] = v
    missing = [n for n in required if n not in kwargs]
    if missing:
        raise ParameterError(f"{kind} parameter(s) {missing} missing: {required_text} are required")
    return kwargs


@dataclass(frozen=True, init=False)
class Material:
    """Contact and particle parameters (SI units).

    k1: plastic (virgin) loading stiffness [N/m]; k2: maximal unloading stiffness [N/m],
    k2 >= k1 > 0; kc: adhesion stiffness [N/m] ("k_t" in the review); phi_f: plasticity depth
    (0 < phi_f <= 1); k_s, k_r, k_o: sliding, rolling, torsion spring stiffness [N/m];
    mu_s, mu_d, mu_r, mu_o: static/dynamic sliding, rolling and torsion friction [-];
    gamma_n, gamma_t, gamma_r, gamma_o: viscous damping [kg/s]; gamma_b, gamma_br: background
    damping of translation and rotation [kg/s]; density [kg/m^3].
    coulomb: "adhesive_limit" (f_C = max(0, f_n + kc delta), Luding 2008, default) or
    "abs_normal_force" (f_C = |f_n|, as YADE and MercuryDPM).
    Friction and damping default to zero.
    """

    k1: float
    k2: float
    kc: float = 0.0
    phi_f: float = 0.05
    k_s: float = 0.0
    k_r: float = 0.0
    k_o: float = 0.0
    mu_s: float = 0.0
    mu_d: float = None  # type: ignore[assignment]  # defaults to mu_s
    mu_r: float = 0.0
    mu_o: float = 0.0
    gamma_n: float = 0.0
    gamma_t: float = 0.0
    gamma_r: float = 0.0
    gamma_o: float = 0.0
    gamma_b: float = 0.0
    gamma_br: float = 0.0
    density: float = 2000.0
    coulomb: str = "adhesive_limit"

    def __init__(self, *args: Any, **kwargs: Any) -> None:  # noqa: D107 (documented above)
        names = [f.name for f in dataclasses.fields(self)]
        kwargs = _named_arguments("material", "Material", names, args, kwargs, ("k1", "k2"), "k1 and k2 (N/m)")
        for f in dataclasses.fields(self):
            default = None if f.name == "mu_d" else f.default
            object.__setattr__(self, f.name, kwargs.get(f.name, default))
        self.__post_init__()

    def __post_init__(self) -> None:
        if self.mu_d is None:
            object.__setattr__(self, "mu_d", self.mu_s)
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            if f.name == "coulomb":
                if v not in ("adhesive_limit", "abs_normal_force"):
                    raise ParameterError(f"parameter 'coulomb' = {v!r} is invalid: allowed 'adhesive_limit' "
                                         "(mu (f_n + kc delta)) or 'abs_normal_force' (mu |f_n|)")
                continue
            # (numbers.Real: numpy scalars too, as np.arange sweeps give them)
            if isinstance(v, (bool, np.bool_)) or not isinstance(v, numbers.Real):
                raise ParameterError(
                    f"parameter '{f.name}' = {v!r} is invalid: allowed a number ({_UNITS[f.name]})"
                )
            object.__setattr__(self, f.name, float(v))
        _core.validate_material(self.as_dict())

    def as_dict(self) -> Dict[str, Any]:
        return {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}

    def replace(self, **changes: Any) -> "Material":
        """A copy with some parameters changed (validated again)."""
        d = self.as_dict()
        unknown = set(changes) - set(d)
        if unknown:
            raise ParameterError(f"unknown material parameter(s) {sorted(unknown)}; known: {sorted(d)}")
        if "mu_s" in changes and "mu_d" not in changes and d["mu_d"] == d["mu_s"]:
            changes["mu_d"] = changes["mu_s"]
        d.update(changes)
        return Material(**d)

    @classmethod
    def from_ratios(cls, *args: Any, **kwargs: Any) -> "Material":
        """The review's way of writing parameters: stiffnesses relative to k2 (k1_k2 = k1/k2,
        kc_k2 = kc/k2, ks_k2 = k_s/k2, ...), viscosities relative to gamma_n (gt_gn =
        gamma_t/gamma_n, gb_gn = gamma_b/gamma_n, ...), and one sliding friction mu = mu_s = mu_d.
        Parameters: k2, k1_k2 (required), kc_k2, ks_k2, kr_k2, ko_k2, gamma_n, gt_gn, gr_gn,
        go_gn, gb_gn, gbr_gn, phi_f (0.05), mu, mu_r, mu_o, density (2000), coulomb."""
        import inspect

        names = list(inspect.signature(cls._from_ratios).parameters)
        kwargs = _named_arguments("ratio", "Material.from_ratios", names, args, kwargs, ("k2", "k1_k2"),
                                  "k2 (N/m) and k1_k2")
        return cls._from_ratios(**kwargs)

    @classmethod
    def _from_ratios(
        cls,
        k2: float,
        k1_k2: float,
        kc_k2: float = 0.0,
        ks_k2: float = 0.0,
        kr_k2: float = 0.0,
        ko_k2: float = 0.0,
        gamma_n: float = 0.0,
        gt_gn: float = 0.0,
        gr_gn: float = 0.0,
        go_gn: float = 0.0,
        gb_gn: float = 0.0,
        gbr_gn: float = 0.0,
        phi_f: float = 0.05,
        mu: float = 0.0,
        mu_r: float = 0.0,
        mu_o: float = 0.0,
        density: float = 2000.0,
        coulomb: str = "adhesive_limit",
    ) -> "Material":
        for name, v in (("k2", k2), ("k1_k2", k1_k2)):
            if not (isinstance(v, numbers.Real) and not isinstance(v, (bool, np.bool_))
                    and math.isfinite(v) and v > 0):
                raise ParameterError(f"parameter '{name}' = {v!r} is invalid: allowed a finite number > 0")
        if k1_k2 > 1:  # (k1 = k1_k2 k2 > k2 was refused as "k2 >= k1", naming the wrong one)
            raise ParameterError(f"parameter 'k1_k2' = {k1_k2!r} is invalid: allowed 0 < k1_k2 <= 1 (k1 <= k2)")
        for name, v in (("kc_k2", kc_k2), ("ks_k2", ks_k2), ("kr_k2", kr_k2), ("ko_k2", ko_k2), ("gt_gn", gt_gn),
                        ("gr_gn", gr_gn), ("go_gn", go_gn), ("gb_gn", gb_gn), ("gbr_gn", gbr_gn)):
            if not (isinstance(v, numbers.Real) and not isinstance(v, (bool, np.bool_))
                    and math.isfinite(v) and v >= 0):
                raise ParameterError(f"parameter '{name}' = {v!r} is invalid: allowed a finite number >= 0")
        return cls(
            k1=k1_k2 * k2, k2=k2, kc=kc_k2 * k2, phi_f=phi_f, k_s=ks_k2 * k2, k_r=kr_k2 * k2,
            k_o=ko_k2 * k2, mu_s=mu, mu_d=mu, mu_r=mu_r, mu_o=mu_o, gamma_n=gamma_n,
            gamma_t=gt_gn * gamma_n, gamma_r=gr_gn * gamma_n, gamma_o=go_gn * gamma_n,
            gamma_b=gb_gn * gamma_n, gamma_br=gbr_gn * gamma_n, density=density, coulomb=coulomb,
        )

    def plastic_limit(self, d_star: float) -> float:
        """delta_lim = k2/(k2-k1) phi_f d* [m] (infinite for k1 = k2)."""
        if self.k2 == self.k1:
            return math.inf
        return self.k2 / (self.k2 - self.k1) * self.phi_f * d_star
