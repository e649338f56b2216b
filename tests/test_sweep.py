"""Tests for sinterdem.sweep (parameter sweeps on Dask distributed).

The modules are loaded by file path so that these tests run whether or not the
compiled package is built; the Dask workers never import them by name (the task
function and callable runners are shipped by value, string runners are given
as "file.py:function").
"""

from __future__ import annotations

import copy
import csv
import importlib.util
import json
import math
import os
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PKG = ROOT / "python" / "sinterdem"
TESTING_PY = PKG / "_sweep_testing.py"
ANALYTIC = f"{TESTING_PY}:analytic"
FAIL_IF = f"{TESTING_PY}:fail_if"


def _load(name: str, path: Path):
    if name in sys.modules:
        return sys.modules[name]
    spec = importlib.util.spec_from_file_location(name, path)
    mod = importlib.util.module_from_spec(spec)
    sys.modules[name] = mod
    spec.loader.exec_module(mod)
    return mod


sw = _load("sinterdem_sweep_under_test", PKG / "sweep.py")
st = _load("sinterdem_sweep_testing_under_test", TESTING_PY)

try:
    import tomllib
except ModuleNotFoundError:  # pragma: no cover
    import tomli as tomllib  # type: ignore[no-redef]


BASE = {"phi": 0.5, "fail": False, "material": {"k1_k2": 0.5, "kc_k2": 0.1}, "output": {}}


def H(k1, kc, phi):
    b = (1 / k1 - 1) / (k1 / kc + 1)
    return b * phi**2 / (b * phi + 1)


def spec(axes, mode="cross", runner=ANALYTIC, base=None, **extra):
    return {"base": copy.deepcopy(BASE if base is None else base),
            "sweep": {"runner": runner, "mode": mode, "seed": 7, "axis": axes, **extra}}


def read_csv(path):
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


# ----------------------------------------------------------------- expansion


def test_expand_cross():
    s = spec([{"key": "material.kc_k2", "values": [0.1, 0.2, 0.5]}, {"key": "phi", "values": [0.5, 0.9]}])
    before = copy.deepcopy(s)
    pts = sw.expand(s)
    assert [p.index for p in pts] == list(range(6))
    assert [tuple(p.params.values()) for p in pts] == [
        (0.1, 0.5), (0.1, 0.9), (0.2, 0.5), (0.2, 0.9), (0.5, 0.5), (0.5, 0.9)]
    assert pts[3].name == "p0003-kc_k2=0.2_phi=0.9"
    assert pts[3].config["material"] == {"k1_k2": 0.5, "kc_k2": 0.2}
    assert pts[3].config["phi"] == 0.9
    assert s == before  # base not mutated
    seeds = [p.config["seed"] for p in pts]
    assert len(set(seeds)) == 6 and seeds == [p.seed for p in pts]
    assert seeds == [p.config["seed"] for p in sw.expand(s)]  # deterministic
    s2 = copy.deepcopy(s)
    s2["sweep"]["seed"] = 8
    assert seeds != [p.config["seed"] for p in sw.expand(s2)]
    assert len({p.config_hash for p in pts}) == 6
    assert len({p.name for p in pts}) == 6


def test_expand_zip_and_length_mismatch():
    pts = sw.expand(spec([{"key": "material.kc_k2", "values": [0.1, 0.2, 0.3]},
                          {"key": "phi", "values": [0.4, 0.5, 0.6]}], mode="zip"))
    assert [tuple(p.params.values()) for p in pts] == [(0.1, 0.4), (0.2, 0.5), (0.3, 0.6)]
    with pytest.raises(sw.SweepSpecError, match=r"same number of values.*material.kc_k2 has 3.*phi has 2"):
        sw.expand(spec([{"key": "material.kc_k2", "values": [0.1, 0.2, 0.3]},
                        {"key": "phi", "values": [0.4, 0.5]}], mode="zip"))


def test_expand_groups():
    axes = [{"key": "material.k1_k2", "values": [0.2, 0.5, 0.8], "group": "mat"},
            {"key": "phi", "values": [0.5, 0.9]},
            {"key": "material.kc_k2", "values": [0.1, 0.2, 0.3], "group": "mat"}]
    pts = sw.expand(spec(axes))
    assert len(pts) == 6
    got = [(p.params["material.k1_k2"], p.params["material.kc_k2"], p.params["phi"]) for p in pts]
    assert got == [(0.2, 0.1, 0.5), (0.2, 0.1, 0.9), (0.5, 0.2, 0.5),
                   (0.5, 0.2, 0.9), (0.8, 0.3, 0.5), (0.8, 0.3, 0.9)]
    bad = copy.deepcopy(axes)
    bad[2]["values"] = [0.1, 0.2]
    with pytest.raises(sw.SweepSpecError, match="group 'mat'"):
        sw.expand(spec(bad))
    with pytest.raises(sw.SweepSpecError, match="group"):
        sw.expand(spec(axes, mode="zip"))


def test_range_linear_and_log():
    pts = sw.expand(spec([{"key": "material.kc_k2",
                           "range": {"start": 1e-3, "stop": 1.0, "num": 4, "spacing": "log"}},
                          {"key": "phi", "range": {"start": 0.5, "stop": 0.9, "num": 3}}]))
    kc = sorted({p.params["material.kc_k2"] for p in pts})
    assert kc[0] == 1e-3 and kc[-1] == 1.0
    assert kc == pytest.approx([1e-3, 1e-2, 1e-1, 1.0], rel=1e-12)
    assert sorted({p.params["phi"] for p in pts}) == pytest.approx([0.5, 0.7, 0.9])
    assert all(type(p.params["phi"]) is float for p in pts)
    assert len(pts) == 12
    for rng, msg in [({"start": 0.0, "stop": 1.0, "num": 3, "spacing": "log"}, "start > 0"),
                     ({"start": 0.1, "stop": 1.0, "num": 0}, "num"),
                     ({"start": 0.1, "stop": 1.0, "num": 3, "spacing": "cubic"}, "spacing"),
                     ({"start": 0.1, "num": 3}, "missing"),
                     ({"start": 0.1, "stop": 1.0, "num": 3, "step": 1}, "unknown key")]:
        with pytest.raises(sw.SweepSpecError, match=msg):
            sw.expand(spec([{"key": "phi", "range": rng}]))


@pytest.mark.parametrize("axis, msg", [
    ({"key": "contact.kc_k2", "values": [1]}, "table 'contact' does not exist"),
    ({"key": "phi.x", "values": [1]}, "'phi' is a value"),
    ({"key": "phi", "values": []}, "non-empty"),
    ({"key": "phi"}, "exactly one of 'values' or 'range'"),
    ({"key": "phi", "values": [1], "range": {"start": 0, "stop": 1, "num": 2}}, "exactly one"),
    ({"key": "phi", "vals": [1]}, "unknown key"),
    ({"key": "", "values": [1]}, "dotted path"),
])
def test_axis_errors(axis, msg):
    with pytest.raises(sw.SweepSpecError, match=msg):
        sw.expand(spec([axis]))


def test_spec_errors_and_new_leaf_key():
    with pytest.raises(sw.SweepSpecError, match="twice"):
        sw.expand(spec([{"key": "phi", "values": [1]}, {"key": "phi", "values": [2]}]))
    with pytest.raises(sw.SweepSpecError, match="mode"):
        sw.expand(spec([{"key": "phi", "values": [1]}], mode="diagonal"))
    with pytest.raises(sw.SweepSpecError, match="unknown key"):
        sw.expand(spec([{"key": "phi", "values": [1]}], worker=3))
    with pytest.raises(sw.SweepSpecError, match="runner"):
        sw.expand(spec([], runner="no_colon"))
    # a new key is fine when its parent table exists
    (p,) = sw.expand(spec([{"key": "output.every", "values": [10]}]))
    assert p.config["output"] == {"every": 10}
    assert p.name == "p0000-every=10"
    # no axes: a single point
    assert len(sw.expand(spec([]))) == 1


def test_seed_handling_and_safe_names():
    pts = sw.expand(spec([{"key": "seed", "values": [11, 12]}]))
    assert [p.config["seed"] for p in pts] == [11, 12]
    pts = sw.expand(spec([{"key": "phi", "values": [0.5]}], seed_key=""))
    assert "seed" not in pts[0].config and pts[0].seed is None
    base = dict(BASE, label="x")
    pts = sw.expand(spec([{"key": "label", "values": ["a b/c:d", "é*?"], "name": "lab"},
                          {"key": "material.kc_k2", "values": [1e-7]}], base=base))
    for p in pts:
        assert p.name.startswith(f"p{p.index:04d}-lab=")
        assert all(c.isalnum() or c in "._=+-" for c in p.name), p.name
    assert pts[0].name == "p0000-lab=a_b_c_d_kc_k2=1e-07"


def test_toml_writer_roundtrip():
    data = {"a": 1, "b": -2.5e-300, "c": True, "s": 'quote " back\\slash\nnew\ttab \x01',
            "l": [1, 2.0, "x", [True, False]], "inf": math.inf, "empty": {},
            "nested": {"deep": {"k": "v"}, "x.y": 3}, "weird key": 1,
            "walls": [{"x": 0.0, "sub": {"n": 1}}, {"x": 1.0}], "inline": [{"a": 1}, 2],
            "seed": 2**32 - 1}
    text = sw.dumps_toml(data)
    back = tomllib.loads(text)
    assert back == data
    with pytest.raises(TypeError):
        sw.dumps_toml({"x": None})


def test_load_spec_from_toml_file(tmp_path):
    (tmp_path / "case.toml").write_text('phi = 0.3\n[material]\nk1_k2 = 0.5\nkc_k2 = 0.1\n')
    (tmp_path / "runners.py").write_text("def run(config, outdir):\n    return {'phi': config['phi']}\n")
    (tmp_path / "sweep.toml").write_text(
        '[base]\nphi = 0.6\n\n[sweep]\nbase_file = "case.toml"\nrunner = "runners.py:run"\n'
        'mode = "cross"\n\n[[sweep.axis]]\nkey = "material.kc_k2"\nvalues = [0.1, 0.2]\n')
    s = sw.load_spec(tmp_path / "sweep.toml")
    assert s.runner == f"{tmp_path / 'runners.py'}:run"
    assert s.base == {"phi": 0.6, "material": {"k1_k2": 0.5, "kc_k2": 0.1}}
    res = sw.run_sweep(tmp_path / "sweep.toml", tmp_path / "out", scheduler="sync", progress=False)
    assert res.computed == 2 and not res.failed
    assert [r["phi"] for r in res.table] == [0.6, 0.6]


# ----------------------------------------------------------------- running (in process)


def test_sync_run_resume_hash_plot(tmp_path):
    axes = [{"key": "material.kc_k2", "values": [0.1, 0.2, 0.5]}, {"key": "phi", "values": [0.5, 0.9]}]
    out = tmp_path / "out"
    env_before = os.environ.get("RAYON_NUM_THREADS")
    res = sw.run_sweep(spec(axes), out, scheduler="sync", threads_per_run=2, progress=False)
    assert os.environ.get("RAYON_NUM_THREADS") == env_before  # restored after the run
    assert (res.computed, res.skipped, res.failed) == (6, 0, [])
    row = res.table[3]
    assert row["healing_potential"] == pytest.approx(H(0.5, 0.2, 0.9))
    assert row["threads"] == 2 and row["threads_env"] == "2"  # threads passed in config and env
    cfg = tomllib.loads((out / res.points[3].name / "config.toml").read_text())
    assert cfg["threads"] == 2 and cfg["material"]["kc_k2"] == 0.2 and cfg["seed"] == res.points[3].seed
    assert (out / res.points[3].name / "healing.csv").exists()
    # same spec, different threads: config hash ignores 'threads' -> all skipped
    res = sw.run_sweep(spec(axes), out, scheduler="sync", progress=False)
    assert (res.computed, res.skipped) == (0, 6)
    # changing the base changes every config hash -> stale results are recomputed
    s = spec(axes)
    s["base"]["material"]["k1_k2"] = 0.4
    res = sw.run_sweep(s, out, scheduler="sync", progress=False)
    assert (res.computed, res.skipped) == (6, 0)
    assert res.table[0]["healing_potential"] == pytest.approx(H(0.4, 0.1, 0.5))
    res = sw.run_sweep(s, out, scheduler="sync", resume=False, progress=False)
    assert (res.computed, res.skipped) == (6, 0)
    # plotting: metric vs one axis, one line per value of the other axis
    png = sw.plot_sweep(res, x="kc_k2", y="healing_potential", path=tmp_path / "h.png")
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    png2 = sw.plot_sweep(out, x="phi", y="healing_potential")  # from the directory
    assert png2.exists() and png2.parent == out.resolve()
    with pytest.raises(KeyError):
        sw.plot_sweep(res, x="nope", y="healing_potential")
    assert len(sw.load_result(out).table) == 6


def test_bad_runner_results_are_errors(tmp_path):
    (tmp_path / "r.py").write_text(
        "def not_a_dict(config, outdir):\n    return 3\n"
        "def not_json(config, outdir):\n    return {'x': object()}\n")
    for fn, msg in [("not_a_dict", "must return a dict"), ("not_json", "not JSON serialisable"),
                    ("missing", "has no attribute")]:
        res = sw.run_sweep(spec([{"key": "phi", "values": [0.5]}], runner=f"{tmp_path / 'r.py'}:{fn}"),
                           tmp_path / fn, scheduler="sync", progress=False)
        assert len(res.failed) == 1 and msg in res.failed[0][1]
        err = json.loads((tmp_path / fn / res.points[0].name / "error.json").read_text())
        assert "Traceback" in err["traceback"]


def test_cli_main_and_example(tmp_path, capsys):
    spec_file = tmp_path / "s.toml"
    spec_file.write_text(sw.dumps_toml(spec(
        [{"key": "phi", "values": [0.5, 0.9]}, {"key": "fail", "values": [False, True]}],
        mode="zip", runner=FAIL_IF)))
    assert sw.main([str(spec_file), "--dry-run"]) == 0
    assert "p0001-phi=0.9_fail=true" in capsys.readouterr().out
    assert sw.main([str(spec_file), "--out", str(tmp_path / "o"), "--scheduler", "sync", "-q"]) == 1
    assert len(read_csv(tmp_path / "o" / "results.csv")) == 2
    (tmp_path / "bad.toml").write_text('[sweep]\nmode = "x"\n')
    assert sw.main([str(tmp_path / "bad.toml"), "--out", str(tmp_path / "b")]) == 2
    # the shipped example expands and runs (runner swapped for the by-path one)
    example = ROOT / "examples" / "sweep_demo.toml"
    pts = sw.expand(example)
    assert len(pts) >= 6
    res = sw.run_sweep(example, tmp_path / "ex", scheduler="sync", runner=ANALYTIC, progress=False)
    assert not res.failed and res.computed == len(pts)


# ----------------------------------------------------------------- running on Dask


@pytest.fixture(scope="module")
def cluster():
    from distributed import Client, LocalCluster

    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                      dashboard_address="127.0.0.1:0", scheduler_kwargs={"dashboard": False}) as c:
        with Client(c) as client:
            yield c, client


SIX = [{"key": "material.kc_k2", "values": [0.05, 0.1, 0.2, 0.3, 0.5, 0.8]},
       {"key": "phi", "values": [0.5, 0.6, 0.7, 0.8, 0.9, 1.0]},
       {"key": "fail", "values": [False, False, True, False, False, False]}]


def test_local_cluster_sweep_failure_and_resume(tmp_path, cluster):
    out = tmp_path / "sweep"
    # 1) scheduler=None: run_sweep starts (and closes) its own LocalCluster of 2 processes
    res = sw.run_sweep(spec(SIX, mode="zip", runner=FAIL_IF), out, workers=2, progress=False)
    assert (res.computed, res.skipped, res.ok) == (6, 0, 5)
    bad = res.points[2].name
    assert res.failed == [(bad, "ValueError: failing on purpose (fail = true, phi = 0.7)")]
    err = json.loads((out / bad / "error.json").read_text())
    assert err["error_type"] == "ValueError" and "fail_if" in err["traceback"]
    assert not (out / bad / "result.json").exists()
    rows = read_csv(out / "results.csv")
    assert [r["status"] for r in rows] == ["ok", "ok", "failed", "ok", "ok", "ok"]
    for p, row in zip(res.points, res.table):
        if p.name != bad:
            assert row["healing_potential"] == pytest.approx(
                H(0.5, p.params["material.kc_k2"], p.params["phi"]))
            assert row["pid"] != os.getpid()  # ran in a worker process
            assert row["threads_env"] == "1" and row["threads"] == 1
    # 2) damage: one result lost, with a half-written leftover; another one corrupt
    p0, p1 = res.points[0].name, res.points[1].name
    (out / p0 / "result.json").unlink()
    (out / p0 / "result.json.tmp").write_text('{"config_hash": "' + res.points[0].config_hash)
    (out / p1 / "result.json").write_text('{"config_hash": "trunc')
    # re-run on an existing cluster by address; the failing point now passes (runner override)
    c, _ = cluster
    res2 = sw.run_sweep(spec(SIX, mode="zip", runner=FAIL_IF), out, scheduler=c.scheduler_address,
                        runner=ANALYTIC, progress=False)
    assert (res2.computed, res2.skipped, res2.failed) == (3, 3, [])
    assert not (out / bad / "error.json").exists()
    rows = read_csv(out / "results.csv")
    assert len(rows) == 6 and all(r["status"] == "ok" for r in rows)
    assert float(rows[2]["healing_potential"]) == pytest.approx(H(0.5, 0.2, 0.7))
    # 3) nothing left to do: the (unreachable) scheduler is not even contacted
    res3 = sw.run_sweep(spec(SIX, mode="zip"), out, scheduler="tcp://127.0.0.1:9", progress=False)
    assert (res3.computed, res3.skipped, len(res3.table)) == (0, 6, 6)


def test_callable_runner_shipped_by_value(tmp_path, cluster):
    # st.analytic lives in a module the workers cannot import by name
    _, client = cluster
    axes = [{"key": "material.kc_k2", "values": [0.1, 0.5]}, {"key": "phi", "values": [0.5, 0.9]}]
    res = sw.run_sweep(spec(axes, runner="nonexistent.module:fn"), tmp_path / "o",
                       scheduler=client, runner=st.analytic, progress=False)
    assert (res.computed, res.failed) == (4, [])
    assert res.table[3]["healing_potential"] == pytest.approx(H(0.5, 0.5, 0.9))
    assert client.status == "running"  # a Client passed in is left open


def test_unshippable_runner_is_a_point_error_not_a_hang(tmp_path, cluster):
    # a partial is pickled by reference: its target lives in a module the
    # workers cannot import -> every point fails cleanly with the import error
    import functools

    _, client = cluster
    res = sw.run_sweep(spec([{"key": "phi", "values": [0.5, 0.9]}]), tmp_path / "o",
                       scheduler=client, runner=functools.partial(st.analytic), progress=False)
    assert res.computed == 2 and len(res.failed) == 2
    assert all("ModuleNotFoundError" in msg for _, msg in res.failed)


def test_adhesion_example_expands_to_valid_run_configs():
    """examples/sweep_adhesion.toml: one point per kc/k2, each a config the run schema accepts
    (the real runner, sinterdem.config:run_case, validates the same way before running)."""
    config = pytest.importorskip("sinterdem.config")
    spec = sw.load_spec(ROOT / "examples" / "sweep_adhesion.toml")
    points = sw.expand(spec)
    assert [p.params["stage.1.heal.kc_k2"] for p in points] == [0.0, 0.2, 1.0]
    for p in points:
        cfg = config.validate(copy.deepcopy(p.config), source=p.name, base_dir=ROOT / "examples")
        assert cfg["stage"][1]["heal"]["kc_k2"] == p.params["stage.1.heal.kc_k2"]
