"""Cheap sweep runners for tests, docs and examples (no simulation involved).

They follow the sweep runner contract ``runner(config, outdir) -> dict`` and
import nothing from :mod:`sinterdem`, so this file also works when loaded by
path (``runner = "/path/to/_sweep_testing.py:analytic"``).

``analytic`` evaluates the healing potential of the self-healing contact model,

    B = (1/k1_k2 - 1) / (k1_k2/kc_k2 + 1),     H = B*phi**2 / (B*phi + 1),

from the config keys ``material.k1_k2``, ``material.kc_k2`` and ``phi``.
"""

from __future__ import annotations

import os
import time
from typing import Any, Dict, Mapping


def _material(config: Mapping[str, Any]) -> Mapping[str, Any]:
    mat = config.get("material", {})
    if not isinstance(mat, Mapping):
        raise TypeError("config['material'] must be a table")
    return mat


def healing_potential(k1_k2: float, kc_k2: float, phi: float) -> Dict[str, float]:
    if not 0.0 < k1_k2 <= 1.0:
        raise ValueError(f"material.k1_k2 must be in (0, 1], got {k1_k2}")
    if kc_k2 <= 0.0:
        raise ValueError(f"material.kc_k2 must be > 0, got {kc_k2}")
    b = (1.0 / k1_k2 - 1.0) / (k1_k2 / kc_k2 + 1.0)
    return {"B": b, "healing_potential": b * phi * phi / (b * phi + 1.0)}


def analytic(config: Mapping[str, Any], outdir: str) -> Dict[str, Any]:
    """Healing potential for the config; writes ``healing.csv`` (H against phi' in [0, phi])."""
    mat = _material(config)
    k1_k2 = float(mat.get("k1_k2", 0.5))
    kc_k2 = float(mat["kc_k2"])
    phi = float(config["phi"])
    if config.get("sleep_s"):
        time.sleep(float(config["sleep_s"]))
    res = healing_potential(k1_k2, kc_k2, phi)
    with open(os.path.join(outdir, "healing.csv"), "w", encoding="utf-8") as fh:
        fh.write("phi,healing_potential\n")
        n = 10
        for i in range(n + 1):
            p = phi * i / n
            h = res["B"] * p * p / (res["B"] * p + 1.0)
            fh.write(f"{p!r},{h!r}\n")
    return {
        "B": res["B"],
        "healing_potential": res["healing_potential"],
        "pid": os.getpid(),
        "threads_env": os.environ.get("RAYON_NUM_THREADS"),
        "threads": config.get("threads"),
    }


def fail_if(config: Mapping[str, Any], outdir: str) -> Dict[str, Any]:
    """Like :func:`analytic`, but raises ``ValueError`` when ``config['fail']`` is true."""
    if config.get("fail", False):
        raise ValueError(f"failing on purpose (fail = true, phi = {config.get('phi')})")
    return analytic(config, outdir)
