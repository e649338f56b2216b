"""Parameter sweeps that scale from a laptop to a cluster.

A sweep is a base run configuration plus a list of axes (dotted keys into the
configuration and the values they take).  :func:`expand` turns a sweep spec
into a list of :class:`Point` objects; :func:`run_sweep` runs every point on a
Dask distributed cluster (a local one by default, or any scheduler address, so
Slurm/PBS via ``dask-jobqueue`` or Kubernetes work unchanged), one directory
per point, resumably, and gathers a ``results.csv`` table.

Spec (TOML file or dict)::

    [base]                  # the config the runner gets, opaque except for the swept keys
    phi = 0.6
    [base.material]
    k1_k2 = 0.5
    kc_k2 = 0.1

    [sweep]
    runner = "sinterdem._sweep_testing:analytic"  # "module:function" or "file.py:function"
    seed = 0
    mode = "cross"                          # or "zip"

    [[sweep.axis]]
    key = "material.kc_k2"
    values = [0.05, 0.1, 0.2]

    [[sweep.axis]]
    key = "phi"
    range = { start = 0.5, stop = 0.9, num = 5, spacing = "linear" }

Runner contract: ``runner(config: dict, outdir: str) -> dict`` of JSON
serialisable summary numbers; it may write further files into ``outdir``.
``[base]`` is whatever config the runner takes: the analytic stand-in above
reads ``phi`` and ``material.*``; the default runner, ``sinterdem.config:run_case``,
takes a complete run config (docs/config.md), e.g. ``base_file = "case.toml"``.

This module needs nothing of :mod:`sinterdem` at import time but its error base
class (the runner is imported lazily on the worker; loaded by path without the
compiled package, a stand-in base is used), and imports Dask only inside
:func:`run_sweep`.
"""

from __future__ import annotations

import argparse
import contextlib
import copy
import csv
import hashlib
import importlib
import importlib.util
import itertools
import json
import math
import os
import re
import sys
import time
import traceback
import uuid
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Dict, List, Mapping, Optional, Sequence, Tuple, Union

__all__ = [
    "Axis",
    "Point",
    "SweepSpec",
    "SweepResult",
    "SweepSpecError",
    "MissingDependencyError",
    "DEFAULT_RUNNER",
    "is_sweep_spec",
    "load_spec",
    "expand",
    "run_sweep",
    "load_result",
    "plot_sweep",
    "dumps_toml",
    "config_hash",
    "main",
]

DEFAULT_RUNNER = "sinterdem.config:run_case"
THREAD_ENV_VARS = ("OMP_NUM_THREADS", "RAYON_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS")
RESULT_FILE = "result.json"
ERROR_FILE = "error.json"
CONFIG_FILE = "config.toml"
TABLE_FILE = "results.csv"
MANIFEST_FILE = "sweep.json"
LOCK_FILE = ".sweep.lock"  # a point's lock, held while it runs (pid and host in it)
POINT_FILE = ".sweep-point.json"  # the config hash of the run the point's directory holds

_SWEEP_KEYS = {"runner", "seed", "mode", "axis", "sys_path", "seed_key", "base_file"}
_AXIS_KEYS = {"key", "values", "range", "group", "name"}
_RANGE_KEYS = {"start", "stop", "num", "spacing"}


def _sinterdem_error_base() -> type:
    """``sinterdem.errors.SinterdemError``; a stand-in when this file is loaded by path
    and the package cannot be imported (e.g. the compiled core is not built)."""
    try:
        if __package__:
            from .errors import SinterdemError
        else:
            from sinterdem.errors import SinterdemError  # type: ignore[no-redef]
        return SinterdemError
    except ImportError:
        return type("SinterdemError", (Exception,), {"__module__": __name__,
                                                       "__doc__": "stand-in for sinterdem.errors.SinterdemError"})


_SinterdemError = _sinterdem_error_base()


class SweepSpecError(_SinterdemError, ValueError):  # type: ignore[misc, valid-type]
    """The sweep spec is invalid (bad axis, unknown key, mismatched zip lengths, not TOML...).

    A ValueError, and a SinterdemError (the ``sinterdem`` command prints it on one line)."""


class MissingDependencyError(_SinterdemError, ModuleNotFoundError):  # type: ignore[misc, valid-type]
    """An optional dependency is not installed; the message names the extra to install.

    A :class:`sinterdem.errors.SinterdemError` (so the ``sinterdem`` command prints it
    on one line and exits with status 2) and a :class:`ModuleNotFoundError` (so
    ``except ImportError`` still catches it); ``name`` is the missing module."""


def _require_distributed() -> None:
    try:
        import distributed  # noqa: F401
    except ModuleNotFoundError as exc:
        raise MissingDependencyError(
            f"running a sweep on Dask needs Dask distributed (module {exc.name or 'distributed'!r} "
            "is not installed): pip install 'sinterdem[sweep]'; or run the points one after "
            "another in this process with --scheduler sync (Python: scheduler='sync')",
            name=exc.name or "distributed",
        ) from exc


def is_sweep_spec(data: Union[Mapping[str, Any], str, os.PathLike]) -> bool:
    """Whether ``data`` (a dict as read from TOML, or a TOML file's path) is a sweep spec
    rather than a run config: it has a ``[sweep]`` table, or nothing but a ``[base]``
    table (a one-point sweep). No run config has a top-level ``sweep`` or ``base`` key.

    Meant for telling the two apart, e.g. ``sinterdem validate`` on a sweep file. Says
    nothing about the spec's validity (:func:`load_spec` checks that). A path that
    cannot be read or parsed raises as :func:`load_spec` would."""
    if isinstance(data, (str, os.PathLike)):
        data = _load_toml(data)
    if not isinstance(data, Mapping):
        return False
    if isinstance(data.get("sweep"), Mapping):
        return True
    return set(data) == {"base"} and isinstance(data["base"], Mapping)


# --------------------------------------------------------------------------- spec


@dataclass
class Axis:
    key: str
    values: List[Any]
    group: Optional[str] = None
    label: str = ""


@dataclass
class SweepSpec:
    base: Dict[str, Any]
    axes: List[Axis]
    runner: str = DEFAULT_RUNNER
    seed: int = 0
    mode: str = "cross"
    seed_key: str = "seed"
    sys_path: List[str] = field(default_factory=list)
    source: Optional[str] = None  # path of the TOML file, if any


@dataclass
class Point:
    index: int
    name: str
    params: Dict[str, Any]
    config: Dict[str, Any]
    seed: Optional[int]
    stored_hash: Optional[str] = field(default=None, repr=False, compare=False)

    @property
    def config_hash(self) -> str:
        """Hash of ``config`` (top-level 'threads' ignored) that result.json must match."""
        return self.stored_hash if self.stored_hash is not None else config_hash(self.config)


def _load_toml(path: Union[str, Path]) -> Dict[str, Any]:
    try:
        import tomllib  # type: ignore[import-not-found]
    except ModuleNotFoundError:  # Python < 3.11
        try:
            import tomli as tomllib  # type: ignore[no-redef]
        except ModuleNotFoundError as exc:  # pragma: no cover - depends on env
            raise ModuleNotFoundError(
                "reading TOML needs Python >= 3.11 or the 'tomli' package"
            ) from exc
    with open(path, "rb") as fh:
        data = fh.read()
    if data.startswith(b"\xef\xbb\xbf"):  # a UTF-8 byte-order mark (Windows editors): as utf-8-sig reads it
        data = data[3:]
    try:
        return tomllib.loads(data.decode("utf-8"))
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise SweepSpecError(f"{path}: not valid TOML: {exc}") from None


def _check_keys(table: Mapping[str, Any], allowed: set, where: str) -> None:
    unknown = sorted(set(table) - allowed)
    if unknown:
        raise SweepSpecError(
            f"unknown key(s) {unknown} in {where}; allowed: {sorted(allowed)}"
        )


def _range_values(rng: Any, where: str) -> List[float]:
    if not isinstance(rng, Mapping):
        raise SweepSpecError(f"{where}: 'range' must be a table {{start, stop, num, spacing}}")
    _check_keys(rng, _RANGE_KEYS, f"{where}.range")
    missing = [k for k in ("start", "stop", "num") if k not in rng]
    if missing:
        raise SweepSpecError(f"{where}.range is missing {missing}")
    start, stop, num = rng["start"], rng["stop"], rng["num"]
    spacing = rng.get("spacing", "linear")
    for k, v in (("start", start), ("stop", stop)):
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            raise SweepSpecError(f"{where}.range.{k} must be a finite number, got {v!r}")
    if isinstance(num, bool) or not isinstance(num, int) or num < 1:
        raise SweepSpecError(f"{where}.range.num must be an integer >= 1, got {num!r}")
    import numpy as np

    if spacing == "linear":
        vals = np.linspace(start, stop, num)
    elif spacing == "log":
        if start <= 0 or stop <= 0:
            raise SweepSpecError(
                f"{where}.range: log spacing needs start > 0 and stop > 0, got {start}, {stop}"
            )
        vals = np.geomspace(start, stop, num)
    else:
        raise SweepSpecError(f"{where}.range.spacing must be 'linear' or 'log', got {spacing!r}")
    out = [float(v) for v in vals]
    out[0] = float(start)  # exact end points (geomspace/linspace may round)
    if num > 1:
        out[-1] = float(stop)
    return out


def _resolve_path(p: str, root: Path) -> str:
    q = Path(p).expanduser()
    return str(q if q.is_absolute() else (root / q).resolve())


def _resolve_runner(runner: str, root: Path) -> str:
    if not isinstance(runner, str) or ":" not in runner:
        raise SweepSpecError(f"runner must be 'module:function' or 'file.py:function', got {runner!r}")
    mod, _, func = runner.rpartition(":")
    if not mod or not func:
        raise SweepSpecError(f"runner must be 'module:function' or 'file.py:function', got {runner!r}")
    if mod.endswith(".py") or "/" in mod or os.sep in mod:
        mod = _resolve_path(mod, root)
    return f"{mod}:{func}"


#: The run config's path keys (`config.SCHEMA`'s "path" type) that the default runner would
#: otherwise resolve against the worker's directory.
_RUN_CONFIG_PATHS = ("packing.file", "output.directory")


def _absolute_run_paths(cfg: Mapping[str, Any], root: Path) -> Dict[str, Any]:
    """A copy of run config `cfg` with its relative path keys made absolute against `root`
    (the folder of the file they were written in, as `sinterdem run` reads them)."""
    out = copy.deepcopy(dict(cfg))
    for key in _RUN_CONFIG_PATHS:
        table, _, leaf = key.partition(".")
        node = out.get(table)
        if isinstance(node, dict) and isinstance(node.get(leaf), str):
            node[leaf] = _resolve_path(node[leaf], root)
    return out


def _deep_merge(dst: Dict[str, Any], src: Mapping[str, Any]) -> Dict[str, Any]:
    for k, v in src.items():
        if isinstance(v, Mapping) and isinstance(dst.get(k), dict):
            _deep_merge(dst[k], v)
        else:
            dst[k] = copy.deepcopy(v)
    return dst


def load_spec(spec: Union["SweepSpec", Mapping[str, Any], str, os.PathLike]) -> SweepSpec:
    """Parse and validate a sweep spec given as a TOML path, a dict or a SweepSpec."""
    if isinstance(spec, SweepSpec):
        return spec
    source = None
    if isinstance(spec, (str, os.PathLike)):
        source = str(Path(spec).resolve())
        raw = _load_toml(spec)
        root = Path(source).parent
    elif isinstance(spec, Mapping):
        raw = spec
        root = Path.cwd()
    else:
        raise TypeError(f"spec must be a path, a dict or a SweepSpec, not {type(spec).__name__}")
    where = source or "spec"
    _check_keys(raw, {"base", "sweep"}, where)
    sw = raw.get("sweep", {})
    if not isinstance(sw, Mapping):
        raise SweepSpecError("[sweep] must be a table")
    _check_keys(sw, _SWEEP_KEYS, "[sweep]")

    runner = _resolve_runner(sw.get("runner", DEFAULT_RUNNER), root)
    # the default runner's configs: relative paths are the file's, as for `sinterdem run`
    run_paths = runner == DEFAULT_RUNNER
    base: Dict[str, Any] = {}
    if "base_file" in sw:
        base_file = _resolve_path(sw["base_file"], root)
        base = _load_toml(base_file)
        if run_paths:
            base = _absolute_run_paths(base, Path(base_file).parent)
    inline = raw.get("base", {})
    if not isinstance(inline, Mapping):
        raise SweepSpecError("[base] must be a table")
    base = _deep_merge(base, _absolute_run_paths(inline, root) if run_paths else inline)

    mode = sw.get("mode", "cross")
    if mode not in ("cross", "zip"):
        raise SweepSpecError(f"[sweep].mode must be 'cross' or 'zip', got {mode!r}")
    seed = sw.get("seed", 0)
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise SweepSpecError(f"[sweep].seed must be a non-negative integer, got {seed!r}")
    seed_key = sw.get("seed_key", "seed")
    if not isinstance(seed_key, str):
        raise SweepSpecError("[sweep].seed_key must be a string ('' disables per-point seeds)")
    sys_path = sw.get("sys_path", [])
    if isinstance(sys_path, str):
        sys_path = [sys_path]
    sys_path = [_resolve_path(p, root) for p in sys_path]

    raw_axes = sw.get("axis", [])
    if isinstance(raw_axes, Mapping):
        raw_axes = [raw_axes]
    axes: List[Axis] = []
    seen = set()
    for i, ax in enumerate(raw_axes):
        w = f"[[sweep.axis]] #{i + 1}"
        if not isinstance(ax, Mapping):
            raise SweepSpecError(f"{w} must be a table")
        _check_keys(ax, _AXIS_KEYS, w)
        key = ax.get("key")
        if not isinstance(key, str) or not key or any(not part for part in key.split(".")):
            raise SweepSpecError(f"{w}: 'key' must be a dotted path like 'material.kc_k2', got {key!r}")
        w = f"axis {key!r}"
        if key in seen:
            raise SweepSpecError(f"{w} appears twice")
        seen.add(key)
        if ("values" in ax) == ("range" in ax):
            raise SweepSpecError(f"{w}: give exactly one of 'values' or 'range'")
        if "values" in ax:
            values = ax["values"]
            if not isinstance(values, (list, tuple)) or len(values) == 0:
                raise SweepSpecError(f"{w}: 'values' must be a non-empty list")
            values = list(values)
        else:
            values = _range_values(ax["range"], w)
        if run_paths and key in _RUN_CONFIG_PATHS:
            values = [_resolve_path(v, root) if isinstance(v, str) else v for v in values]
        group = ax.get("group")
        if group is not None and not isinstance(group, str):
            raise SweepSpecError(f"{w}: 'group' must be a string")
        if group is not None and mode == "zip":
            raise SweepSpecError(
                f"{w}: 'group' only applies with mode = 'cross' (in zip mode all axes are zipped)"
            )
        label = ax.get("name") or key.rsplit(".", 1)[-1]
        axes.append(Axis(key=key, values=values, group=group, label=str(label)))
    # disambiguate equal labels (e.g. 'a.x' and 'b.x') by using the full key
    labels = [a.label for a in axes]
    for a in axes:
        if labels.count(a.label) > 1:
            a.label = a.key

    spec_obj = SweepSpec(
        base=base, axes=axes, runner=runner, seed=seed, mode=mode,
        seed_key=seed_key, sys_path=sys_path, source=source,
    )
    _validate_keys(spec_obj)
    return spec_obj


# --------------------------------------------------------------------------- expand


def _set_dotted(config: Dict[str, Any], key: str, value: Any) -> None:
    parts = key.split(".")
    node: Any = config
    for depth, part in enumerate(parts[:-1]):
        path = ".".join(parts[: depth + 1])
        if isinstance(node, list):
            if not part.isdigit() or int(part) >= len(node):
                raise SweepSpecError(f"axis key {key!r}: no element {part!r} in array '{path}'")
            node = node[int(part)]
        elif isinstance(node, dict):
            if part not in node:
                raise SweepSpecError(
                    f"axis key {key!r}: table '{path}' does not exist in [base] "
                    "(only the last component of a key may be new)"
                )
            node = node[part]
        else:
            break
        if not isinstance(node, (dict, list)):
            raise SweepSpecError(f"axis key {key!r}: '{path}' is a value, not a table")
    last = parts[-1]
    if isinstance(node, list):
        if not last.isdigit() or int(last) >= len(node):
            raise SweepSpecError(f"axis key {key!r}: no element {last!r} in array")
        node[int(last)] = copy.deepcopy(value)
    else:
        node[last] = copy.deepcopy(value)


def _validate_keys(spec: SweepSpec) -> None:
    probe = copy.deepcopy(spec.base)
    for a in spec.axes:
        _set_dotted(probe, a.key, a.values[0])
    if spec.seed_key and spec.seed_key not in {a.key for a in spec.axes}:
        _set_dotted(probe, spec.seed_key, 0)


def _combinations(spec: SweepSpec) -> List[Dict[str, Any]]:
    if not spec.axes:
        return [{}]
    if spec.mode == "zip":
        groups = [("zip", spec.axes)]
    else:
        order: List[str] = []
        members: Dict[str, List[Axis]] = {}
        for a in spec.axes:
            g = a.group if a.group is not None else f"\0{a.key}"
            if g not in members:
                order.append(g)
                members[g] = []
            members[g].append(a)
        groups = [(g, members[g]) for g in order]
    blocks: List[List[Dict[str, Any]]] = []
    for g, axes in groups:
        lengths = {a.key: len(a.values) for a in axes}
        if len(set(lengths.values())) > 1:
            what = "zipped axes" if g == "zip" else f"axes of group {g!r}"
            detail = ", ".join(f"{k} has {n}" for k, n in lengths.items())
            raise SweepSpecError(f"{what} must have the same number of values: {detail}")
        n = len(axes[0].values)
        blocks.append([{a.key: a.values[i] for a in axes} for i in range(n)])
    combos = []
    for parts in itertools.product(*blocks):
        d: Dict[str, Any] = {}
        for p in parts:
            d.update(p)
        # keep the axis declaration order for the parameters
        combos.append({a.key: d[a.key] for a in spec.axes})
    return combos


def _fmt_value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        return f"{v:.6g}"
    if isinstance(v, str):
        return v
    return json.dumps(v, separators=(",", ":"), default=str)


_UNSAFE = re.compile(r"[^A-Za-z0-9._=+-]+")


def _point_name(index: int, width: int, params: Mapping[str, Any], labels: Mapping[str, str]) -> str:
    head = f"p{index:0{width}d}"
    body = "_".join(f"{labels[k]}={_fmt_value(v)}" for k, v in params.items())
    body = _UNSAFE.sub("_", body).strip("._")[:100]
    return f"{head}-{body}" if body else head


def point_seed(sweep_seed: int, index: int) -> int:
    """Deterministic, independent per-point seed (numpy SeedSequence spawn key)."""
    import numpy as np

    return int(np.random.SeedSequence(entropy=sweep_seed, spawn_key=(index,)).generate_state(1)[0])


def expand(spec: Union[SweepSpec, Mapping[str, Any], str, os.PathLike]) -> List[Point]:
    """Expand a sweep spec into its points (index, name, params, config, seed)."""
    spec = load_spec(spec)
    combos = _combinations(spec)
    width = max(4, len(str(len(combos) - 1)))
    labels = {a.key: a.label for a in spec.axes}
    points = []
    for i, params in enumerate(combos):
        cfg = copy.deepcopy(spec.base)
        for k, v in params.items():
            _set_dotted(cfg, k, v)
        seed = None
        if spec.seed_key:
            if spec.seed_key in params:
                seed = params[spec.seed_key]
            else:
                seed = point_seed(spec.seed, i)
                _set_dotted(cfg, spec.seed_key, seed)
        points.append(Point(index=i, name=_point_name(i, width, params, labels),
                            params=dict(params), config=cfg, seed=seed))
    return points


# --------------------------------------------------------------------------- files


def _json_default(o: Any) -> Any:
    if hasattr(o, "tolist"):  # numpy scalars and arrays
        return o.tolist()
    if isinstance(o, (set, tuple)):
        return list(o)
    if isinstance(o, os.PathLike):
        return os.fspath(o)
    raise TypeError(f"object of type {type(o).__name__} is not JSON serialisable")


def config_hash(config: Mapping[str, Any]) -> str:
    """SHA-256 of the canonical JSON of a config, ignoring the top-level 'threads'."""
    cfg = {k: v for k, v in config.items() if k != "threads"}
    blob = json.dumps(cfg, sort_keys=True, separators=(",", ":"), default=_json_default)
    return hashlib.sha256(blob.encode()).hexdigest()


def _atomic_write(path: Union[str, Path], text: str) -> None:
    """Write `text` to `path` via a temp file in the same folder + ``os.replace``.

    sinterdem.io.files.atomic_write's job, repeated (this module loads without the package):
    the temp file is created with mode 0o666 & ~umask, as ``open()`` would, not mkstemp's
    0600, so colleagues on a shared file system can read the sweep's files."""
    path = Path(path)
    tmp = path.parent / f"{path.name}.{os.getpid()}.{uuid.uuid4().hex[:8]}.tmp"
    try:
        fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL | getattr(os, "O_BINARY", 0), 0o666)
        try:
            with os.fdopen(fd, "w", encoding="utf-8", newline="") as fh:
                fh.write(text)
                fh.flush()
                os.fsync(fh.fileno())
            os.replace(tmp, path)
        except BaseException:
            with contextlib.suppress(OSError):
                os.unlink(tmp)
            raise
    except OSError as e:
        if e.errno is not None and (e.filename is None or str(e.filename) == str(tmp)):
            raise OSError(e.errno, e.strerror or str(e), str(path)) from e  # name the file meant
        raise


def _write_json(path: Union[str, Path], obj: Any) -> None:
    _atomic_write(path, json.dumps(obj, indent=2, sort_keys=False, default=_json_default) + "\n")


_BARE_KEY = re.compile(r"^[A-Za-z0-9_-]+$")


def _toml_key(k: Any) -> str:
    k = str(k)
    return k if _BARE_KEY.match(k) else _toml_str(k)


def _toml_str(s: str) -> str:
    out = ['"']
    for ch in s:
        if ch == '"':
            out.append('\\"')
        elif ch == "\\":
            out.append("\\\\")
        elif ch == "\n":
            out.append("\\n")
        elif ch == "\t":
            out.append("\\t")
        elif ch == "\r":
            out.append("\\r")
        elif ord(ch) < 0x20 or ord(ch) == 0x7F:
            out.append(f"\\u{ord(ch):04x}")
        else:
            out.append(ch)
    out.append('"')
    return "".join(out)


def _toml_value(v: Any) -> str:
    if hasattr(v, "item") and not isinstance(v, (list, dict)) and getattr(v, "ndim", 0) == 0:
        v = v.item()  # numpy scalar
    elif hasattr(v, "tolist") and not isinstance(v, (list, dict)):
        v = v.tolist()
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return repr(v)
    if isinstance(v, str):
        return _toml_str(v)
    if isinstance(v, os.PathLike):
        return _toml_str(os.fspath(v))
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    if isinstance(v, Mapping):
        return "{" + ", ".join(f"{_toml_key(k)} = {_toml_value(x)}" for k, x in v.items()) + "}"
    if v is None:
        raise TypeError("TOML has no null value; remove None entries from the config")
    raise TypeError(f"cannot write a {type(v).__name__} to TOML")


def _is_table_array(v: Any) -> bool:
    return isinstance(v, (list, tuple)) and len(v) > 0 and all(isinstance(x, Mapping) for x in v)


def dumps_toml(data: Mapping[str, Any]) -> str:
    """Serialise a nested dict of str/int/float/bool/lists/tables to TOML."""
    lines: List[str] = []

    def emit(table: Mapping[str, Any], prefix: List[str], header: Optional[str]) -> None:
        scalars = [(k, v) for k, v in table.items()
                   if not isinstance(v, Mapping) and not _is_table_array(v)]
        subs = [(k, v) for k, v in table.items() if isinstance(v, Mapping)]
        arrays = [(k, v) for k, v in table.items() if _is_table_array(v)]
        if header is not None and (scalars or not (subs or arrays)):
            if lines:
                lines.append("")
            lines.append(header)
        for k, v in scalars:
            lines.append(f"{_toml_key(k)} = {_toml_value(v)}")
        for k, v in subs:
            path = prefix + [_toml_key(k)]
            emit(v, path, "[" + ".".join(path) + "]")
        for k, arr in arrays:
            path = prefix + [_toml_key(k)]
            for item in arr:
                if lines:
                    lines.append("")
                lines.append("[[" + ".".join(path) + "]]")
                emit_inline_body(item, path)

    def emit_inline_body(item: Mapping[str, Any], path: List[str]) -> None:
        # body of an array-of-tables element: scalars, then sub-tables
        scalars = [(k, v) for k, v in item.items()
                   if not isinstance(v, Mapping) and not _is_table_array(v)]
        for k, v in scalars:
            lines.append(f"{_toml_key(k)} = {_toml_value(v)}")
        for k, v in item.items():
            if isinstance(v, Mapping):
                sub = path + [_toml_key(k)]
                emit(v, sub, "[" + ".".join(sub) + "]")
            elif _is_table_array(v):
                sub = path + [_toml_key(k)]
                for it in v:
                    lines.append("")
                    lines.append("[[" + ".".join(sub) + "]]")
                    emit_inline_body(it, sub)

    emit(data, [], None)
    return "\n".join(lines) + "\n"


# --------------------------------------------------------------------------- worker side


def _import_runner(runner: str, sys_path: Sequence[str] = ()) -> Callable:
    # NB: no module-level cache here. This code is shipped to the workers by
    # value, and a mutable global would be pickled along with whatever it holds
    # on the client. Modules are cached in sys.modules anyway.
    for p in reversed(list(sys_path)):
        if p not in sys.path:
            sys.path.insert(0, p)
    mod_name, _, func_name = runner.rpartition(":")
    if mod_name.endswith(".py") or os.sep in mod_name or "/" in mod_name:
        unique = "_sinterdem_sweep_runner_" + hashlib.sha1(mod_name.encode()).hexdigest()[:12]
        module = sys.modules.get(unique)
        if module is None:
            spec = importlib.util.spec_from_file_location(unique, mod_name)
            if spec is None or spec.loader is None:
                raise ImportError(f"cannot load runner file {mod_name!r}")
            module = importlib.util.module_from_spec(spec)
            sys.modules[unique] = module
            try:
                spec.loader.exec_module(module)
            except BaseException:
                del sys.modules[unique]
                raise
    else:
        module = importlib.import_module(mod_name)
    fn = module
    for part in func_name.split("."):
        fn = getattr(fn, part)
    if not callable(fn):
        raise TypeError(f"runner {runner!r} is not callable")
    return fn


@contextlib.contextmanager
def _thread_env(threads: int):
    old = {k: os.environ.get(k) for k in THREAD_ENV_VARS}
    try:
        for k in THREAD_ENV_VARS:
            os.environ[k] = str(threads)
        yield
    finally:
        for k, v in old.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


def _error_record(task: Mapping[str, Any], exc: BaseException, tb: str, elapsed: float) -> Dict[str, Any]:
    return {
        "name": task["name"], "index": task["index"], "params": task["params"],
        "config_hash": task["config_hash"], "runner": task["runner_name"],
        "error_type": type(exc).__name__, "message": str(exc), "traceback": tb,
        "elapsed_s": elapsed, "host": _hostname(), "pid": os.getpid(),
        "finished": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
    }


def _hostname() -> str:
    import socket

    return socket.gethostname()


def _lock_holder(f) -> str:
    f.seek(0)
    return f.read().strip() or "another process"


def lock_is_held(e: OSError) -> bool:
    """Whether a failed non-blocking ``flock`` means another process holds the lock; any other
    errno (ENOLCK, EOPNOTSUPP, ENOSYS: a file system mounted without locks, e.g. Lustre's
    ``noflock``) means the lock cannot be taken at all."""
    import errno

    return e.errno in (errno.EWOULDBLOCK, errno.EAGAIN, errno.EACCES)


def no_flock_error(path: Path, e: OSError) -> OSError:
    return OSError(e.errno, f"cannot lock it ({e.strerror or e}): this file system does not support "
                            "flock (mount it with locks, e.g. Lustre's 'flock' option, or use a local or "
                            "NFS folder)", str(path))


def _try_lock_point(pdir: Path):
    """The point's exclusive lock (``fcntl.flock``, non-blocking, on ``pdir/.sweep.lock``),
    held while the point runs, so that two sweeps on one directory (a resubmitted batch
    job, array jobs) never run the same point at once. Returns ``(file, None)`` with the
    lock taken (pid and host written in the file), or ``(None, holder)`` when another
    process holds it (``holder`` as "pid P on host H")."""
    import fcntl

    fd = os.open(pdir / LOCK_FILE, os.O_RDWR | os.O_CREAT, 0o666)
    f = os.fdopen(fd, "r+", encoding="utf-8")
    for attempt in range(20):  # a table being gathered holds a shared lock for an instant
        try:
            fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
            break
        except OSError as e:
            if not lock_is_held(e):
                f.close()
                raise no_flock_error(pdir / LOCK_FILE, e) from None
            if attempt == 19:
                holder = _lock_holder(f)
                f.close()
                return None, holder
            time.sleep(0.05)
    f.seek(0)
    f.truncate()
    f.write(f"pid {os.getpid()} on host {_hostname()}\n")
    f.flush()
    return f, None


def _point_lock_holder(pdir: Path) -> Optional[str]:
    """Who holds the point's lock now ("pid P on host H"), or None if nobody does."""
    import fcntl

    try:
        f = open(pdir / LOCK_FILE, "r", encoding="utf-8")
    except OSError:
        return None
    with f:
        try:
            fcntl.flock(f, fcntl.LOCK_SH | fcntl.LOCK_NB)
        except OSError as e:
            # without flock on this file system nobody can hold it (running the point says so)
            return _lock_holder(f) if lock_is_held(e) else None
        fcntl.flock(f, fcntl.LOCK_UN)
        return None


def _read_point_hash(pdir: Path) -> Optional[str]:
    """The config hash of the run `pdir` holds: its .sweep-point.json's, else (a directory of
    a sweep before that file) its config.toml's, less 'threads' and the point's default
    name; None if neither is there."""
    try:
        with open(pdir / POINT_FILE, encoding="utf-8") as fh:
            rec = json.load(fh)
        return rec.get("config_hash") if isinstance(rec, dict) else None
    except FileNotFoundError:
        pass
    except (OSError, ValueError):
        return None
    try:  # (not _load_toml: this runs on the workers, and its error class is not to be shipped)
        try:
            import tomllib  # type: ignore[import-not-found]
        except ModuleNotFoundError:  # Python < 3.11
            import tomli as tomllib  # type: ignore[no-redef]
        with open(pdir / CONFIG_FILE, "rb") as fh:
            cfg = tomllib.load(fh)
    except Exception:  # noqa: BLE001 - missing or damaged: nothing of it is continued
        return None
    if cfg.get("name") == pdir.name:
        del cfg["name"]  # the default runner's name for the point, not in its hash
    return config_hash(cfg)


def _run_point(payload: str, runner: Union[Callable, bytes, None] = None) -> Dict[str, Any]:
    """Run one point (executed on a Dask worker). Never raises for runner errors; an
    interrupt (KeyboardInterrupt, ``sinterdem.runner.Interrupted``) propagates.

    ``runner`` is None (import ``task["runner"]``), a callable, or a pickled
    callable, unpickled here so that a failure to do so is a point error.

    Returns ``{"status": "ok" | "failed" | "running", "record": ...}``: "running" when
    another process holds the point's lock (nothing here is touched); "ok" with
    ``"reused": True`` when, the lock taken, a valid result of the point is there
    (another sweep finished it meanwhile).
    """
    task = json.loads(payload)
    pdir = Path(task["dir"])
    t0 = time.perf_counter()
    lock = None
    try:
        pdir.mkdir(parents=True, exist_ok=True)
        lock, holder = _try_lock_point(pdir)
        if lock is None:
            return {"status": "running", "record": {
                "name": task["name"], "index": task["index"], "config_hash": task["config_hash"],
                "message": f"running elsewhere ({holder})"}}
        if task.get("resume", True):
            rec = _read_valid_result(pdir, task["config_hash"])
            if rec is not None:  # done by another sweep since this one looked
                return {"status": "ok", "record": rec, "reused": True}
        for stale in (RESULT_FILE, ERROR_FILE):
            with contextlib.suppress(FileNotFoundError):
                (pdir / stale).unlink()
        # what the directory holds is a run of this point's config (a restart to continue),
        # or of another (edited [base], swept value, seed): that one is started over
        same_config = _read_point_hash(pdir) == task["config_hash"]
        _write_json(pdir / POINT_FILE, {"name": task["name"], "config_hash": task["config_hash"]})
        config = task["config"]
        config["threads"] = task["threads"]
        default = task["runner"] == DEFAULT_RUNNER
        if default and "name" not in config:
            # the summary's name: the point's (as `sinterdem run p0003/config.toml` would give);
            # the point's config hash is the client's, of the config without it
            config["name"] = pdir.name
        _atomic_write(pdir / CONFIG_FILE, dumps_toml(config))
        if isinstance(runner, bytes):
            import pickle

            fn = pickle.loads(runner)
        elif runner is not None:
            fn = runner
        else:
            fn = _import_runner(task["runner"], task["sys_path"])
        # the default runner's errors cite the point's config.toml, which holds what it checks;
        # it continues a restart in the directory only when asked to and of this config
        named = ({"source": str(pdir / CONFIG_FILE), "resume": bool(task.get("resume", True)) and same_config}
                 if default else {})
        with _thread_env(task["threads"]):
            summary = fn(copy.deepcopy(config), str(pdir), **named)
        if not isinstance(summary, Mapping):
            raise TypeError(f"runner must return a dict of summary numbers, got {type(summary).__name__}")
        summary = json.loads(json.dumps(dict(summary), default=_json_default))
        record = {
            "name": task["name"], "index": task["index"], "params": task["params"],
            "seed": task["seed"], "config_hash": task["config_hash"],
            "runner": task["runner_name"], "summary": summary,
            "elapsed_s": time.perf_counter() - t0, "host": _hostname(), "pid": os.getpid(),
            "finished": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
        }
        _write_json(pdir / RESULT_FILE, record)
        return {"status": "ok", "record": record}
    except KeyboardInterrupt:
        raise  # Ctrl-C, SIGTERM, sinterdem.runner.Interrupted: the sweep stops (the point is not run)
    except Exception as exc:  # noqa: BLE001 - a failed point must not stop the sweep
        record = _error_record(task, exc, traceback.format_exc(), time.perf_counter() - t0)
        with contextlib.suppress(Exception):
            pdir.mkdir(parents=True, exist_ok=True)
            _write_json(pdir / ERROR_FILE, record)
        return {"status": "failed", "record": record}
    finally:
        if lock is not None:
            lock.close()  # releases the lock


def _dumps_by_value(fn: Callable) -> bytes:
    """cloudpickle ``fn``; a plain function is pickled *by value* together with
    the rest of its module's code, so workers need not import that module."""
    import inspect

    try:
        import cloudpickle
    except ModuleNotFoundError as exc:
        raise MissingDependencyError(
            "shipping a Python callable runner to Dask workers needs cloudpickle (part of "
            "Dask): pip install 'sinterdem[sweep]'; or use scheduler='sync'",
            name=exc.name or "cloudpickle",
        ) from exc

    mod = sys.modules.get(getattr(fn, "__module__", None) or "") if inspect.isfunction(fn) else None
    register = (mod is not None and mod.__name__ != "__main__"
                and mod.__name__ not in cloudpickle.list_registry_pickle_by_value())
    if register:
        cloudpickle.register_pickle_by_value(mod)
    try:
        return cloudpickle.dumps(fn)
    finally:
        if register:
            cloudpickle.unregister_pickle_by_value(mod)


class _ByValue:
    """Callable wrapper whose pickle is ``pickle.loads(<fn pickled by value>)``.

    The task function is shipped to workers this way so that they never need
    to import this module by name: it works when ``sinterdem`` is installed and
    when this file was loaded by path (tests).
    """

    def __init__(self, fn: Callable):
        self.fn = fn
        self.__name__ = getattr(fn, "__name__", "task")
        self._blob: Optional[bytes] = None

    def __call__(self, *args, **kwargs):
        return self.fn(*args, **kwargs)

    def __reduce__(self):
        import pickle

        if self._blob is None:
            self._blob = _dumps_by_value(self.fn)
        return (pickle.loads, (self._blob,))


# --------------------------------------------------------------------------- client side


NOT_RUN = "not run"


@dataclass
class SweepResult:
    """The state of a sweep directory, and what the call that made this object did.

    ``table``, ``failed``, ``ok`` and ``not_run`` describe the points **as they are on
    disk** (each point's ``result.json``/``error.json``), read after the call: they
    include points computed by earlier calls. ``failed`` lists ``(name, message)`` for
    every point without a valid result, the ``not_run`` ones (message ``"not run"``)
    included, but not the points another process is running now (a second sweep on the
    same directory holds their lock): those are in ``running``, ``(name, "running
    elsewhere (pid P on host H)")``, with status ``running`` in the table.

    ``computed`` and ``skipped`` count what **this** :func:`run_sweep` call did (points
    run now; points skipped because a valid result was already there). They are
    ``None`` for a result from :func:`load_result`, which runs nothing.
    """

    outdir: Path
    points: List[Point]
    table: List[Dict[str, Any]]
    failed: List[Tuple[str, str]]
    computed: Optional[int] = None
    skipped: Optional[int] = None
    running: List[Tuple[str, str]] = field(default_factory=list)

    @property
    def ok(self) -> int:
        """Points with a valid result on disk."""
        return len(self.points) - len(self.failed) - len(self.running)

    @property
    def not_run(self) -> int:
        """Points with neither a valid result nor an error record of their config (e.g. an
        interrupted sweep's remaining points); they are counted in ``failed`` too."""
        return sum(1 for _, msg in self.failed if msg == NOT_RUN)

    @property
    def csv_path(self) -> Path:
        return self.outdir / TABLE_FILE

    def __repr__(self) -> str:
        nr = self.not_run
        text = (f"SweepResult({len(self.points)} points: {self.ok} ok, {len(self.failed)} failed"
                + (f" ({nr} not run)" if nr else "")
                + (f", {len(self.running)} running elsewhere" if self.running else ""))
        if self.computed is not None or self.skipped is not None:
            text += f"; this call: {self.computed or 0} computed, {self.skipped or 0} skipped"
        return text + f"; outdir={str(self.outdir)!r})"


def _read_valid_result(pdir: Path, chash: str) -> Optional[Dict[str, Any]]:
    try:
        with open(pdir / RESULT_FILE, encoding="utf-8") as fh:
            rec = json.load(fh)
    except (OSError, ValueError):
        return None
    if not isinstance(rec, dict) or rec.get("config_hash") != chash or not isinstance(rec.get("summary"), dict):
        return None
    return rec


def _read_error(pdir: Path) -> Optional[Dict[str, Any]]:
    try:
        with open(pdir / ERROR_FILE, encoding="utf-8") as fh:
            rec = json.load(fh)
        return rec if isinstance(rec, dict) else None
    except (OSError, ValueError):
        return None


def _flatten(d: Mapping[str, Any], prefix: str = "") -> Dict[str, Any]:
    out: Dict[str, Any] = {}
    for k, v in d.items():
        key = f"{prefix}{k}"
        if isinstance(v, Mapping):
            out.update(_flatten(v, key + "."))
        elif v is None or isinstance(v, (bool, int, float, str)):
            out[key] = v
        # lists / arrays are not summary scalars: left out of the table
    return out


def _gather(points: Sequence[Point], outdir: Path
            ) -> Tuple[List[Dict[str, Any]], List[Tuple[str, str]], List[Tuple[str, str]]]:
    """The table, the failed points and the points running elsewhere (their lock held)."""
    table, failed, running = [], [], []
    for p in points:
        pdir = outdir / p.name
        row: Dict[str, Any] = {"index": p.index, "name": p.name}
        row.update(p.params)
        if p.seed is not None:
            row.setdefault("seed", p.seed)
        rec = _read_valid_result(pdir, p.config_hash)
        if rec is not None:
            row["status"] = "ok"
            row["elapsed_s"] = rec.get("elapsed_s")
            for k, v in _flatten(rec["summary"]).items():
                row[f"result.{k}" if k in row else k] = v
        elif (holder := _point_lock_holder(pdir)) is not None:
            msg = f"running elsewhere ({holder})"
            row["status"] = "running"
            row["error"] = msg
            running.append((p.name, msg))
        else:
            err = _read_error(pdir)
            if err is not None and err.get("config_hash") == p.config_hash:
                msg = f"{err.get('error_type', 'Error')}: {err.get('message', '')}"
            else:
                msg = NOT_RUN
            row["status"] = "failed"
            row["error"] = msg
            failed.append((p.name, msg))
        table.append(row)
    return table, failed, running


def _write_csv(path: Path, table: Sequence[Mapping[str, Any]]) -> None:
    cols: List[str] = []
    for row in table:
        for k in row:
            if k not in cols:
                cols.append(k)
    import io

    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=cols, lineterminator="\n")
    w.writeheader()
    for row in table:
        w.writerow({k: ("" if row.get(k) is None else row.get(k)) for k in cols})
    _atomic_write(path, buf.getvalue())


def _manifest(spec: SweepSpec, points: Sequence[Point]) -> Dict[str, Any]:
    return {
        "source": spec.source, "runner": spec.runner, "seed": spec.seed, "mode": spec.mode,
        "axes": [{"key": a.key, "label": a.label, "group": a.group, "values": a.values} for a in spec.axes],
        "points": [{"index": p.index, "name": p.name, "params": p.params, "seed": p.seed,
                    "config_hash": p.config_hash} for p in points],
    }


def _write_manifest(outdir: Path, spec: SweepSpec, points: Sequence[Point]) -> None:
    _write_json(outdir / MANIFEST_FILE, _manifest(spec, points))


def _same_manifest(outdir: Path, spec: SweepSpec, points: Sequence[Point]) -> bool:
    try:
        with open(outdir / MANIFEST_FILE, encoding="utf-8") as fh:
            return json.load(fh) == json.loads(json.dumps(_manifest(spec, points), default=_json_default))
    except (OSError, ValueError):
        return False


def _log(progress: bool, msg: str) -> None:
    if progress:
        print(msg, file=sys.stderr, flush=True)


@contextlib.contextmanager
def _dask_client(scheduler: Any, workers: Optional[int], threads_per_run: int, dashboard: bool):
    _require_distributed()
    from distributed import Client, LocalCluster
    if scheduler is None:
        n = workers or max(1, (os.cpu_count() or 1) // max(1, threads_per_run))
        if dashboard:
            extra: Dict[str, Any] = {"dashboard_address": ":8787"}
        else:  # still an HTTP server (health routes): bind a free port, no "port in use" warning
            extra = {"dashboard_address": "127.0.0.1:0", "scheduler_kwargs": {"dashboard": False}}
        cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True, **extra)
        try:
            client = Client(cluster)
            try:
                yield client
            finally:
                client.close()
        finally:
            cluster.close()
    elif isinstance(scheduler, Client):
        yield scheduler  # caller owns it
    else:
        # an address string ("tcp://host:8786") or a cluster object (SLURMCluster, ...)
        client = Client(scheduler)
        try:
            yield client
        finally:
            client.close()


def run_sweep(
    spec_or_path: Union[SweepSpec, Mapping[str, Any], str, os.PathLike],
    outdir: Union[str, os.PathLike],
    scheduler: Any = None,
    workers: Optional[int] = None,
    threads_per_run: int = 1,
    resume: bool = True,
    progress: bool = True,
    *,
    runner: Union[str, Callable, None] = None,
    dashboard: bool = False,
    only: Optional[Sequence[Union[int, str]]] = None,
) -> SweepResult:
    """Run every point of a sweep, one directory per point, and gather the results.

    ``scheduler``: ``None`` starts a ``LocalCluster`` of ``workers`` single-threaded
    worker processes (default ``os.cpu_count() // threads_per_run``); a string
    ``"tcp://host:port"`` or a cluster object (e.g. ``dask_jobqueue.SLURMCluster``)
    connects a ``Client`` to it; an existing ``distributed.Client`` is used as is;
    ``"sync"`` runs the points one after the other in this process (debugging).
    ``runner`` overrides the spec's runner (a ``"module:function"`` string or a
    callable, shipped to the workers by value). ``only`` runs just these points (indices
    or names, e.g. one task of a batch system's array job: ``only=[task_id]``); the others
    are left as they are on disk, and the table still lists every point. ``only=[]`` runs
    nothing and writes the table of what is on disk (after an array job, `--collect`).

    The returned :class:`SweepResult` counts the points ok/failed on disk and, in
    ``computed``/``skipped``, what this call ran. Dask is needed only when points are
    left to run and ``scheduler`` is not ``"sync"``; without it this raises
    :class:`MissingDependencyError`. In a script, call this under
    ``if __name__ == "__main__":``: the local cluster's worker processes are spawned,
    and each re-imports the script's main module (docs/sweeps.md).
    """
    spec = load_spec(spec_or_path)
    if isinstance(threads_per_run, bool) or not isinstance(threads_per_run, int) or threads_per_run < 1:
        raise ValueError(f"threads_per_run must be an integer >= 1, got {threads_per_run!r}")
    if workers is not None and (isinstance(workers, bool) or not isinstance(workers, int) or workers < 1):
        raise ValueError(f"workers must be None or an integer >= 1, got {workers!r}")
    runner_fn: Optional[Callable] = None
    runner_name = spec.runner
    if callable(runner):
        runner_fn = runner
        runner_name = f"{getattr(runner, '__module__', '?')}:{getattr(runner, '__qualname__', repr(runner))}"
    elif runner is not None:
        runner_name = _resolve_runner(runner, Path.cwd())
    points = expand(spec)
    chosen = None if only is None else {p.index for p in select_points(points, only)}
    out = Path(outdir).resolve()
    todo, skipped = [], 0
    for p in points:
        if chosen is not None and p.index not in chosen:
            continue
        if resume and _read_valid_result(out / p.name, p.config_hash) is not None:
            skipped += 1
        else:
            todo.append(p)
    if only is not None and not only and not (out / MANIFEST_FILE).is_file():
        raise SweepSpecError(f"{out} holds no sweep ({MANIFEST_FILE} is missing): nothing to collect; "
                             "check --out")
    if runner_fn is None and runner_name == DEFAULT_RUNNER:
        # as the worker will run it; the files it names are looked for only where the points
        # run here (a remote cluster's workers may see files that this machine does not)
        here = scheduler in (None, "sync", "local")
        check_run_configs(todo, threads_per_run, files=here)  # fails here, not on every worker
    if todo and scheduler != "sync":
        _require_distributed()  # before anything is written, pickled or submitted
    out.mkdir(parents=True, exist_ok=True)
    if chosen is None or not only or not _same_manifest(out, spec, points):
        _write_manifest(out, spec, points)  # an array job's task rewrites it only if it differs
    _log(progress, f"sweep: {len(points)} points, {skipped} already done, {len(todo)} to run -> {out}")

    def payload(p: Point) -> str:
        return json.dumps({
            "name": p.name, "index": p.index, "params": p.params, "seed": p.seed,
            "config": p.config, "config_hash": p.config_hash, "dir": str(out / p.name),
            "runner": runner_name, "runner_name": runner_name, "sys_path": spec.sys_path,
            "threads": threads_per_run, "resume": bool(resume),
        }, default=_json_default)

    done = 0
    computed = 0

    def report(p: Point, res: Mapping[str, Any]) -> None:
        nonlocal done
        done += 1
        rec = res.get("record", {})
        if res.get("status") == "running":
            _log(progress, f"[{done}/{len(todo)}] {p.name} {rec.get('message')}: not run here")
        elif res.get("reused"):
            _log(progress, f"[{done}/{len(todo)}] {p.name} ok (finished elsewhere meanwhile)")
        elif res.get("status") == "ok":
            _log(progress, f"[{done}/{len(todo)}] {p.name} ok ({rec.get('elapsed_s', 0):.2f} s)")
        else:
            _log(progress, f"[{done}/{len(todo)}] {p.name} FAILED: "
                           f"{rec.get('error_type')}: {rec.get('message')}")

    def store(p: Point, res: Mapping[str, Any]) -> None:
        # the client's copy is authoritative (works without a shared file system;
        # identical content when the worker already wrote it there)
        nonlocal computed, skipped
        if res.get("status") == "running" or res.get("reused"):
            skipped += bool(res.get("reused"))
            return  # another process's point: its files are its own
        computed += 1
        pdir = out / p.name
        pdir.mkdir(parents=True, exist_ok=True)
        if res.get("status") == "ok":
            _write_json(pdir / RESULT_FILE, res["record"])
            with contextlib.suppress(FileNotFoundError):
                (pdir / ERROR_FILE).unlink()
        else:
            _write_json(pdir / ERROR_FILE, res["record"])

    def finish(interrupted: Optional[BaseException] = None) -> SweepResult:
        if chosen is not None and only:
            # an array job's task: its own points only, and no table (ten thousand tasks each
            # reading every point's files would flood a cluster's file system; --collect writes it)
            mine = [p for p in points if p.index in chosen]
            table, failed, running = _gather(mine, out)
            return SweepResult(outdir=out, points=mine, table=table, failed=failed,
                               computed=computed, skipped=skipped, running=running)
        table, failed, running = _gather(points, out)
        _write_csv(out / TABLE_FILE, table)
        result = SweepResult(outdir=out, points=points, table=table, failed=failed,
                             computed=computed, skipped=skipped, running=running)
        what = f"sweep: {result.ok}/{len(points)} ok, {len(failed)} failed"
        what += f", {len(running)} running elsewhere" if running else ""
        if interrupted is not None:
            what = f"sweep interrupted ({str(interrupted) or type(interrupted).__name__}): " + what[7:]
        _log(progress, f"{what}; table: {out / TABLE_FILE}")
        return result

    try:
        with _signals_as_interrupt():
            if todo and scheduler == "sync":
                for p in todo:
                    res = _run_point(payload(p), runner_fn)
                    store(p, res)
                    report(p, res)
            elif todo:
                _run_on_dask(todo, payload, runner_fn, scheduler, workers, threads_per_run, dashboard,
                             store, report, lambda: _write_manifest(out, spec, points))
    except KeyboardInterrupt as exc:  # Ctrl-C, SIGTERM, sinterdem.runner.Interrupted
        # what is done stays done: the table (and the manifest) on the way out, then stop
        with _signals_deferred():
            exc.sweep_result = finish(exc)  # type: ignore[attr-defined]
        raise
    return finish()


def check_run_configs(points: Sequence[Point], threads: int = 1, files: bool = True, shown: int = 5) -> None:
    """Each point's config checked as `sinterdem validate` checks a file (keys, types, ranges,
    files named; nothing is built), so that a swept value out of range stops the sweep before
    any point runs, naming the points and what is wrong, not on each worker once the batch
    queue starts it. Each config is checked as the worker runs it (`threads`, the point's
    `name`); `files=False` leaves out the check that the files it names exist (a remote
    cluster's workers may see files this machine does not). Skipped where the sinterdem
    package is not importable (this module runs on the submitting side without it)."""
    try:
        from sinterdem.config import validate
        from sinterdem.errors import ConfigError
    except ImportError:
        return
    bad = []
    for p in points:
        cfg = copy.deepcopy(p.config)
        cfg["threads"] = threads
        cfg.setdefault("name", p.name)
        try:
            validate(cfg, source=f"point {p.name}", files=files)
        except ConfigError as exc:
            bad.append(str(exc))
    if bad:
        more = f"\n(and {len(bad) - shown} more points)" if len(bad) > shown else ""
        raise SweepSpecError(f"{len(bad)} of {len(points)} points are invalid run configs, nothing was run:\n"
                             + "\n".join(bad[:shown]) + more)


def select_points(points: Sequence[Point], only: Sequence[Union[int, str]]) -> List[Point]:
    """The points named by `only`, in sweep order: indices (0 to len - 1, as an array job's
    task id; ints or digit strings), ranges "A-B" (inclusive; one that starts at a point and
    runs past the last is cut there, for an array job's last chunk) or point names. Anything
    else raises SweepSpecError naming the allowed range, before anything runs."""
    if isinstance(only, (str, int)):
        only = [only]
    by_name = {p.name: p.index for p in points}
    n = len(points)
    allowed = (f"point indices 0 to {n - 1}, ranges such as 0-{n - 1}, or point names "
               f"(`sinterdem sweep SPEC --dry-run` lists them)")
    picked = set()
    for item in only:
        if isinstance(item, bool):
            raise SweepSpecError(f"point {item!r} is invalid: allowed {allowed}")
        text = str(item).strip()
        if text in by_name:
            picked.add(by_name[text])
            continue
        m = re.fullmatch(r"(\d+)(?:-(\d+))?", text)
        lo, hi = (int(m.group(1)), int(m.group(2) or m.group(1))) if m else (-1, -1)
        if not m or lo > hi or lo >= n or (m.group(2) is None and hi >= n):
            raise SweepSpecError(f"point {item!r} is invalid: allowed {allowed}")
        picked.update(range(lo, min(hi, n - 1) + 1))  # a range past the end: the last chunk
    return [p for p in points if p.index in picked]


def _run_on_dask(todo, payload, runner_fn, scheduler, workers, threads_per_run, dashboard,
                 store, report, write_manifest) -> None:
    task_fn = _ByValue(_run_point)
    shipped_runner = _dumps_by_value(runner_fn) if runner_fn is not None else None
    run_id = uuid.uuid4().hex[:8]
    with _dask_client(scheduler, workers, threads_per_run, dashboard) as client:
        from distributed import as_completed

        futures = {}
        try:
            for p in todo:
                fut = client.submit(task_fn, payload(p), shipped_runner,
                                    key=f"sweep-{run_id}-{p.name}", pure=False)
                futures[fut] = p
            for fut in as_completed(list(futures)):
                p = futures[fut]
                try:
                    res = fut.result()
                except Exception as exc:  # worker died, (de)serialisation error...
                    try:
                        tb = "".join(traceback.format_tb(fut.traceback()))
                    except Exception:  # noqa: BLE001
                        tb = ""
                    task = json.loads(payload(p))
                    res = {"status": "failed", "record": _error_record(task, exc, tb, 0.0)}
                store(p, res)
                report(p, res)
        except KeyboardInterrupt:
            # stop the outstanding points: a run_case point on a worker loses what it computed
            # since its last periodic restart (output.restart_every_s); a rerun continues it
            with _signals_deferred():
                pending = [f for f in futures if not f.done()]
                with contextlib.suppress(Exception):
                    client.cancel(pending, force=True)
                for fut in futures:  # what finished meanwhile is kept
                    if fut.done() and fut.status == "finished":
                        with contextlib.suppress(Exception):
                            store(futures[fut], fut.result(timeout=5))
                with contextlib.suppress(Exception):
                    write_manifest()
            raise
        finally:
            for fut in futures:
                with contextlib.suppress(Exception):
                    fut.release()


@contextlib.contextmanager
def _signals_as_interrupt():
    """SIGTERM raises KeyboardInterrupt("SIGTERM") while inside (the main thread only; SIGINT
    does already), so a batch system's stop ends a sweep as Ctrl-C does.

    sinterdem.runner.sigterm_as_interrupt's job, repeated: this module loads without the
    package (a submitting machine may have Dask and not sinterdem), as `_atomic_write`."""
    import signal
    import threading

    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def handler(signum, frame):
        raise KeyboardInterrupt("SIGTERM")

    old = signal.signal(signal.SIGTERM, handler)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, old)


@contextlib.contextmanager
def _signals_deferred():
    """SIGINT and SIGTERM ignored while inside (the main thread only): the way out of an
    interrupted sweep (cancel, table, manifest) is not cut short by a second signal."""
    import signal
    import threading

    if threading.current_thread() is not threading.main_thread():
        yield
        return
    old = {s: signal.signal(s, signal.SIG_IGN) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield
    finally:
        for s, h in old.items():
            signal.signal(s, h)


def load_result(outdir: Union[str, os.PathLike]) -> SweepResult:
    """Re-read a finished (or partial) sweep directory into a SweepResult.

    Its table and ok/failed/not-run counts are what is on disk; ``computed`` and
    ``skipped`` are ``None`` (nothing is run), and the points' ``config`` is ``{}``
    (the manifest stores only their hashes; each point's ``config.toml`` has it)."""
    out = Path(outdir).resolve()
    with open(out / MANIFEST_FILE, encoding="utf-8") as fh:
        man = json.load(fh)
    points = [Point(index=m["index"], name=m["name"], params=m["params"], config={},
                    seed=m.get("seed"), stored_hash=m["config_hash"]) for m in man["points"]]
    table, failed, running = _gather(points, out)
    return SweepResult(outdir=out, points=points, table=table, failed=failed, running=running)


# --------------------------------------------------------------------------- plotting


def _num(v: Any) -> Optional[float]:
    if isinstance(v, bool):
        return float(v)
    if isinstance(v, (int, float)):
        return float(v)
    try:
        return float(v)
    except (TypeError, ValueError):
        return None


def plot_sweep(
    result: Union[SweepResult, str, os.PathLike],
    x: str,
    y: str,
    path: Union[str, os.PathLike, None] = None,
    *,
    hue: Optional[str] = None,
    logx: Optional[bool] = None,
    logy: bool = False,
    title: Optional[str] = None,
) -> Path:
    """Plot metric ``y`` against axis ``x``; one line per value of the other axes.

    ``x``/``hue`` may be a dotted axis key or its short label. ``result`` may be a
    SweepResult or a sweep output directory. Writes a PNG (default
    ``<outdir>/<y>_vs_<x>.png``) and returns its path.
    """
    if not isinstance(result, SweepResult):
        result = load_result(result)
    keys = list(result.points[0].params) if result.points else []

    def resolve(name: str) -> str:
        if name in keys or any(name in row for row in result.table):
            return name
        for k in keys:
            if k.rsplit(".", 1)[-1] == name:
                return k
        raise KeyError(f"{name!r} is neither an axis nor a column of the sweep table")

    xk, yk = resolve(x), resolve(y)
    if hue is not None:
        group_keys = [resolve(hue)]
    else:
        group_keys = [k for k in keys if k != xk
                      and len({json.dumps(r.get(k), default=str) for r in result.table}) > 1]
    lines: Dict[Tuple, List[Tuple[float, float]]] = {}
    for row in result.table:
        if row.get("status") != "ok":
            continue
        xv, yv = _num(row.get(xk)), _num(row.get(yk))
        if xv is None or yv is None:
            continue
        gk = tuple(row.get(k) for k in group_keys)
        lines.setdefault(gk, []).append((xv, yv))
    if not lines:
        raise ValueError(f"no successful points with numeric {xk!r} and {yk!r} to plot")

    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(6.0, 4.2), dpi=120)
    FigureCanvasAgg(fig)
    ax = fig.add_subplot(1, 1, 1)
    for gk, pts in lines.items():
        pts.sort()
        label = ", ".join(f"{k.rsplit('.', 1)[-1]}={_fmt_value(v)}" for k, v in zip(group_keys, gk))
        ax.plot([p[0] for p in pts], [p[1] for p in pts], "o-", label=label or None)
    xs = [p[0] for pts in lines.values() for p in pts]
    if logx is None:
        logx = min(xs) > 0 and max(xs) / min(xs) >= 100
    if logx:
        ax.set_xscale("log")
    if logy:
        ax.set_yscale("log")
    ax.set_xlabel(xk)
    ax.set_ylabel(yk)
    if title:
        ax.set_title(title)
    if len(lines) > 1 or group_keys:
        ax.legend(fontsize="small")
    ax.grid(True, alpha=0.3)
    fig.tight_layout()
    if path is None:
        safe = lambda s: _UNSAFE.sub("_", s)  # noqa: E731
        path = result.outdir / f"{safe(yk)}_vs_{safe(xk)}.png"
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, format="png")
    return path


# --------------------------------------------------------------------------- CLI


def build_parser(prog: str = "sinterdem sweep") -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog=prog, description="Run a parameter sweep (see docs/sweeps.md).")
    ap.add_argument("spec", help="sweep TOML file ([base] + [sweep] with [[sweep.axis]])")
    ap.add_argument("--out", "-o", help="output directory (one sub-directory per point); required unless --dry-run")
    ap.add_argument("--scheduler", default=None,
                    help="Dask scheduler address, e.g. tcp://host:8786 (default, or 'local': a local "
                         "cluster); 'sync' runs serially in this process")
    ap.add_argument("--workers", "-n", type=int, default=None,
                    help="local worker processes (default: CPU count / threads-per-run)")
    ap.add_argument("--threads-per-run", type=int, default=1, help="threads each run may use (default 1)")
    ap.add_argument("--no-resume", action="store_true", help="recompute points that already have a result")
    ap.add_argument("--quiet", "-q", action="store_true", help="no progress output")
    ap.add_argument("--dry-run", action="store_true", help="list the points and exit")
    pick = ap.add_mutually_exclusive_group()
    pick.add_argument("--point", metavar="LIST",
                      help="run only these points: comma list of indices, ranges A-B or names, e.g. "
                           "$SLURM_ARRAY_TASK_ID in an array job (runs in this process unless "
                           "--scheduler is given); the others are left as they are")
    pick.add_argument("--collect", action="store_true",
                      help="run nothing: write the table of the points on disk (after an array job); "
                           "status 1 if any point has no result yet (failed, not run or running)")
    return ap


_SCHEDULER_ADDRESS = re.compile(
    r"^(?:(?:tcp|tls|ucx|ws|wss)://)?(?:\[[0-9A-Fa-f:.]+\]|[A-Za-z0-9](?:[A-Za-z0-9._-]*[A-Za-z0-9])?)"
    r":(\d{1,5})$")


def _option_error(flag: str, value: Any, allowed: str) -> int:
    """An option's value outside its range, named as the user wrote it (as `sinterdem run`)."""
    print(f"sinterdem: error: {flag} = {value!r} is invalid: allowed {allowed}", file=sys.stderr)
    return 2


def _check_options(args: argparse.Namespace) -> Optional[int]:
    """The options' values, before anything is written or started: None, or the exit status 2."""
    if args.workers is not None and args.workers < 1:
        return _option_error("--workers", args.workers, "an integer >= 1 (local worker processes)")
    if args.threads_per_run < 1:
        return _option_error("--threads-per-run", args.threads_per_run, "an integer >= 1")
    sched = args.scheduler
    if sched is not None and sched not in ("sync", "local"):
        m = _SCHEDULER_ADDRESS.match(sched)
        if m is None or not 1 <= int(m.group(1)) <= 65535:
            return _option_error("--scheduler", sched, "'sync', 'local' (the default: a local cluster) "
                                                       "or a scheduler address HOST:PORT or tcp://HOST:PORT")
    return None


def main(argv: Optional[Sequence[str]] = None) -> int:
    """``sinterdem sweep`` entry point; returns the exit status (1 if a point failed, 2 for a
    usage or input error, 130 when interrupted)."""
    parser = build_parser()
    args = parser.parse_args(argv)
    if not args.dry_run and not args.out:
        parser.error("the following arguments are required: --out/-o")
    rc = _check_options(args)
    if rc is not None:
        return rc
    scheduler = None if args.scheduler == "local" else args.scheduler
    only: Optional[List[str]] = None
    if args.collect:
        only = []
    elif args.point is not None:
        only = [x for x in args.point.split(",") if x.strip()]
        if not only:  # e.g. an unset $SLURM_ARRAY_TASK_ID
            return _option_error("--point", args.point, "a comma list of point indices, ranges A-B or names")
        if args.scheduler is None:
            scheduler = "sync"  # one task of an array job: this process is the worker
    try:
        if args.dry_run:
            for p in expand(args.spec) if not only else select_points(expand(args.spec), only):
                print(f"{p.name}\t{json.dumps(p.params, default=_json_default)}")
            return 0
        res = run_sweep(args.spec, args.out, scheduler=scheduler, workers=args.workers,
                        threads_per_run=args.threads_per_run, resume=not args.no_resume,
                        progress=not args.quiet, only=only)
    except (SweepSpecError, FileNotFoundError, MissingDependencyError) as exc:
        print(f"sinterdem sweep: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt as exc:  # Ctrl-C, SIGTERM, a run's Interrupted
        part = getattr(exc, "sweep_result", None)
        where = (f": {part.ok}/{len(part.points)} points done, table {part.csv_path}" if part is not None else "")
        print(f"sinterdem sweep: interrupted ({str(exc) or 'SIGINT'}){where}; the same command continues it",
              file=sys.stderr)
        return 130
    # an array job's task (--point): the result holds its own points only; --collect: all of them
    failed, running = res.failed, res.running
    if not args.quiet:
        what = f"{len(res.points)} points" if not only else f"{len(res.points)} chosen points"
        print(f"{what}: {res.ok} ok, {len(res.failed)} failed"
              + (f" ({res.not_run} not run)" if res.not_run else "")
              + (f", {len(res.running)} running elsewhere" if res.running else "")
              + f"; this run: {res.computed} computed, {res.skipped} skipped"
              + (f"; table: {res.csv_path}" if not only else "; the table: --collect"))
        for name, msg in failed:
            print(f"  failed: {name}: {msg}")
        for name, msg in running:
            print(f"  {msg}: {name}")
    if args.collect and running:
        return 1  # not all results are in yet
    return 1 if failed else 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
