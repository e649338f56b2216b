"""Review fixes of sinterdem.sweep: docs/sweeps.md runs as written, SweepResult counts,
a missing Dask is a SinterdemError, sweep specs are told apart from run configs.

The sweep module is test_sweep.py's, loaded by file path; the tests that need the compiled package
(sinterdem.config, sinterdem.cli) skip without it. Everything runs in process
(scheduler="sync") or never reaches Dask: a few seconds in all.
"""

from __future__ import annotations

import ast
import copy
import json
import os
import re
import shutil
import sys

import pytest

# the same module objects and paths as test_sweep.py (tests/ is on the import path)
from test_sweep import ANALYTIC, FAIL_IF, PKG, ROOT, TESTING_PY, st, sw, tomllib  # noqa: F401

DOC = ROOT / "docs" / "sweeps.md"
EXAMPLES = ROOT / "examples"


def doc_blocks(lang: str):
    return re.findall(rf"^```{lang}\n(.*?)^```", DOC.read_text(encoding="utf-8"), re.S | re.M)


def doc_block(lang: str, *needles: str) -> str:
    hits = [b for b in doc_blocks(lang) if all(n in b for n in needles)]
    assert len(hits) == 1, f"expected one ```{lang} block in {DOC.name} with {needles}, found {len(hits)}"
    return hits[0]


def main_example() -> str:
    """The main sweep file of docs/sweeps.md ("Writing a sweep file")."""
    return doc_block("toml", "[base]", "[sweep]", "runner =")


def simulation_example() -> str:
    """The sweep of real runs of docs/sweeps.md ("Sweeping simulations")."""
    return doc_block("toml", "[sweep]", "base_file =")


# ----------------------------------------------------------------- 1: the docs' TOML runs


def test_every_toml_block_of_the_docs_parses():
    blocks = doc_blocks("toml")
    assert len(blocks) >= 3
    for b in blocks:
        tomllib.loads(b)


def test_doc_main_example_dry_run_and_every_point_runs(tmp_path, capsys):
    path = tmp_path / "sweep.toml"
    path.write_text(main_example(), encoding="utf-8")
    spec = sw.load_spec(path)
    # a stand-in runner that exists, with the keys [base] has
    assert spec.runner == "sinterdem._sweep_testing:analytic"
    assert callable(st.analytic)
    assert sw.main([str(path), "--dry-run"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert len(lines) == 20  # "This gives 4 x 5 = 20 points"
    assert lines[0].startswith("p0000-kc_k2=0.05_phi=0.5\t")  # the name in "Output layout"
    assert lines[1].startswith("p0001-kc_k2=0.05_phi=0.6\t")
    # every point's config is one the runner accepts: run them all (microseconds each),
    # with the runner loaded by path so this does not need the compiled package
    res = sw.run_sweep(path, tmp_path / "out", scheduler="sync", runner=ANALYTIC, progress=False)
    assert (res.computed, res.ok, res.failed) == (20, 20, [])
    # the Python snippet's plot: metric and axis names of this example
    png = sw.plot_sweep(res, x="kc_k2", y="healing_potential", path=tmp_path / "h.png")
    assert png.read_bytes()[:4] == b"\x89PNG"


def test_doc_main_example_as_written_through_the_cli(tmp_path, capsys):
    """What the reviewer ran: `sinterdem sweep sweep.toml --out ... --scheduler sync`."""
    cli = pytest.importorskip("sinterdem.cli")
    path = tmp_path / "sweep.toml"
    path.write_text(main_example(), encoding="utf-8")
    rc = cli.main(["sweep", str(path), "--out", str(tmp_path / "runs"), "--scheduler", "sync", "-q"])
    assert rc == 0, capsys.readouterr().err
    assert (tmp_path / "runs" / "results.csv").read_text().count("\n") == 21


def test_doc_group_fragment_gives_six_points():
    frag = tomllib.loads(doc_block("toml", 'group = "mat"'))
    full = tomllib.loads(main_example())
    full["sweep"]["axis"] = frag["sweep"]["axis"]
    pts = sw.expand(full)
    assert len(pts) == 6  # "... each one crossed with 2 values of phi: 6 points"
    assert [(p.params["material.k1_k2"], p.params["material.kc_k2"]) for p in pts[::2]] == [
        (0.2, 0.1), (0.5, 0.2), (0.8, 0.3)]


def test_doc_simulation_example_points_are_valid_run_configs(tmp_path):
    """The default-runner example: each point's config passes the validation run_case
    applies to it (sinterdem.config.validate, with 'threads' set as the sweep sets it)."""
    config = pytest.importorskip("sinterdem.config")
    path = tmp_path / "sweep.toml"
    path.write_text(simulation_example(), encoding="utf-8")
    shutil.copy(EXAMPLES / "compression.toml", tmp_path / "compression.toml")
    spec = sw.load_spec(path)
    assert spec.runner == sw.DEFAULT_RUNNER == "sinterdem.config:run_case"
    points = sw.expand(spec)
    # the doc shows examples/sweep_adhesion.toml: same points, same configs
    shipped = sw.expand(EXAMPLES / "sweep_adhesion.toml")
    assert [(p.name, p.config_hash) for p in points] == [(p.name, p.config_hash) for p in shipped]
    assert [p.params["stage.1.heal.kc_k2"] for p in points] == [0.0, 0.2, 1.0]
    for p in points:
        cfg = dict(copy.deepcopy(p.config), threads=1)
        checked = config.validate(cfg, source=p.name, base_dir=tmp_path)
        assert checked["stage"][1]["name"] == "relax"
        assert checked["stage"][1]["heal"]["kc_k2"] == p.params["stage.1.heal.kc_k2"]
        assert p.seed is None and checked["seed"] == 1  # seed_key = "": compression.toml's, one packing


# ----------------------------------------------------------------- 2: the Python snippet


def test_doc_python_snippet_guards_run_sweep_under_main():
    code = doc_block("python", "run_sweep(")
    tree = ast.parse(code)
    compile(tree, "snippet", "exec")

    def is_main_guard(node):
        return (isinstance(node, ast.If) and isinstance(node.test, ast.Compare)
                and isinstance(node.test.left, ast.Name) and node.test.left.id == "__name__"
                and any(isinstance(c, ast.Constant) and c.value == "__main__" for c in node.test.comparators))

    guards = [n for n in tree.body if is_main_guard(n)]
    assert guards, "the snippet must call run_sweep under `if __name__ == '__main__':`"
    for node in tree.body:  # nothing at module level may start a cluster
        if isinstance(node, (ast.FunctionDef, ast.Import, ast.ImportFrom)) or node in guards:
            continue
        calls = [c for c in ast.walk(node) if isinstance(c, ast.Call)]
        assert not any(getattr(c.func, "id", None) == "run_sweep" for c in calls), ast.dump(node)
    text = DOC.read_text(encoding="utf-8")
    assert "spawn" in text and "Nanny failed to start" in text  # and it says why


# ----------------------------------------------------------------- 3: SweepResult counts


AXES = [{"key": "material.kc_k2", "values": [0.1, 0.2, 0.5]}, {"key": "phi", "values": [0.5, 0.9]}]


def spec_dict(runner=ANALYTIC, axes=AXES, base=None):
    base = base or {"phi": 0.5, "fail": False, "material": {"k1_k2": 0.5, "kc_k2": 0.1}}
    return {"base": copy.deepcopy(base), "sweep": {"runner": runner, "seed": 3, "axis": copy.deepcopy(axes)}}


def test_result_counts_on_disk_versus_this_call(tmp_path):
    out = tmp_path / "out"
    res = sw.run_sweep(spec_dict(), out, scheduler="sync", progress=False)
    assert (res.computed, res.skipped, res.ok, res.not_run) == (6, 0, 6, 0)
    assert repr(res) == (f"SweepResult(6 points: 6 ok, 0 failed; this call: 6 computed, 0 skipped; "
                         f"outdir={str(out.resolve())!r})")
    # a finished sweep re-read: counts from disk; nothing was computed or skipped by this call
    back = sw.load_result(out)
    assert (back.computed, back.skipped) == (None, None)
    assert (back.ok, len(back.failed), back.not_run) == (6, 0, 0)
    assert repr(back) == f"SweepResult(6 points: 6 ok, 0 failed; outdir={str(out.resolve())!r})"
    assert "computed" not in repr(back) and "skipped" not in repr(back)
    assert back.table == res.table
    # rerun: all on disk are ok, this call ran none
    again = sw.run_sweep(spec_dict(), out, scheduler="sync", progress=False)
    assert (again.computed, again.skipped, again.ok) == (0, 6, 6)
    assert "6 ok, 0 failed; this call: 0 computed, 6 skipped" in repr(again)


def test_result_counts_of_a_partial_sweep(tmp_path):
    out = tmp_path / "out"
    axes = AXES + [{"key": "fail", "values": [False, True]}]
    res = sw.run_sweep(spec_dict(FAIL_IF, axes), out, scheduler="sync", progress=False)
    assert (res.ok, len(res.failed), res.not_run) == (6, 6, 0)
    # an interrupted sweep: two points never got a result
    shutil.rmtree(out / res.points[0].name)
    (out / res.points[2].name / "result.json").unlink()
    back = sw.load_result(out)
    assert (back.ok, len(back.failed), back.not_run) == (4, 8, 2)
    assert "12 points: 4 ok, 8 failed (2 not run); outdir=" in repr(back)
    status = {r["name"]: (r["status"], r.get("error")) for r in back.table}
    assert status[res.points[0].name] == ("failed", "not run")
    assert status[res.points[1].name][1].startswith("ValueError: failing on purpose")


# ----------------------------------------------------------------- 4: missing Dask


@pytest.fixture
def no_dask(monkeypatch):
    """`import distributed` (and cloudpickle) fail as if not installed."""
    monkeypatch.setitem(sys.modules, "distributed", None)
    monkeypatch.setitem(sys.modules, "cloudpickle", None)


def test_missing_dask_is_a_sinterdem_error_naming_the_extra(tmp_path, no_dask):
    out = tmp_path / "out"
    with pytest.raises(sw.MissingDependencyError) as info:
        sw.run_sweep(spec_dict(), out, workers=2, progress=False)
    exc = info.value
    assert isinstance(exc, ModuleNotFoundError) and isinstance(exc, ImportError)
    assert exc.name == "distributed"
    assert "pip install 'sinterdem[sweep]'" in str(exc) and "--scheduler sync" in str(exc)
    assert not out.exists()  # refused before anything was written
    errors = pytest.importorskip("sinterdem.errors")
    assert issubclass(sw.MissingDependencyError, errors.SinterdemError)
    # existing `except ImportError` callers still work
    try:
        sw.run_sweep(spec_dict(), out, scheduler="tcp://127.0.0.1:9", progress=False)
    except ImportError as e:
        assert isinstance(e, errors.SinterdemError)
    else:  # pragma: no cover
        pytest.fail("no error without Dask")


def test_missing_dask_is_fine_when_dask_is_not_needed(tmp_path, no_dask):
    out = tmp_path / "out"
    res = sw.run_sweep(spec_dict(), out, scheduler="sync", runner=st.analytic, progress=False)
    assert (res.computed, res.ok) == (6, 6)
    res = sw.run_sweep(spec_dict(), out, workers=2, progress=False)  # nothing left to run
    assert (res.computed, res.skipped) == (0, 6)


def test_missing_cloudpickle_for_a_callable_runner(no_dask):
    with pytest.raises(sw.MissingDependencyError, match=r"sinterdem\[sweep\]") as info:
        sw._dumps_by_value(st.analytic)
    assert info.value.name == "cloudpickle"


def test_missing_dask_through_the_cli_is_one_line_and_status_2(tmp_path, capsys, no_dask):
    cli = pytest.importorskip("sinterdem.cli")
    import sinterdem.errors
    import sinterdem.sweep

    assert issubclass(sinterdem.sweep.MissingDependencyError, sinterdem.errors.SinterdemError)
    rc = cli.main(["sweep", str(EXAMPLES / "sweep_demo.toml"), "--out", str(tmp_path / "sd2"),
                   "--workers", "2"])
    out, err = capsys.readouterr()
    assert rc == 2
    assert "Traceback" not in err and len(err.strip().splitlines()) == 1, err
    assert "error:" in err and "pip install 'sinterdem[sweep]'" in err


def test_sweep_errors_without_the_compiled_package():
    """Loaded by path where `import sinterdem` fails, the errors keep their Python bases."""
    import subprocess

    code = (
        "import importlib.util, sys\n"
        "sys.modules['sinterdem'] = None\n"
        f"spec = importlib.util.spec_from_file_location('standalone_sweep', {str(PKG / 'sweep.py')!r})\n"
        "m = importlib.util.module_from_spec(spec); sys.modules['standalone_sweep'] = m\n"
        "spec.loader.exec_module(m)\n"
        "assert issubclass(m.MissingDependencyError, ModuleNotFoundError)\n"
        "assert issubclass(m.SweepSpecError, ValueError)\n"
        "assert m.MissingDependencyError.__mro__[1].__name__ == 'SinterdemError'\n"
        "print('ok')\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0 and out.stdout.strip() == "ok", out.stderr


def test_bad_toml_is_a_spec_error(tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text("[sweep\nmode = 1\n")
    with pytest.raises(sw.SweepSpecError, match="not valid TOML"):
        sw.load_spec(bad)
    assert sw.main([str(bad), "--dry-run"]) == 2
    assert "not valid TOML" in capsys.readouterr().err
    errors = pytest.importorskip("sinterdem.errors")
    assert issubclass(sw.SweepSpecError, errors.SinterdemError) and issubclass(sw.SweepSpecError, ValueError)


# ----------------------------------------------------------------- 5: sweep spec or run config


def test_is_sweep_spec():
    for p in sorted(EXAMPLES.glob("sweep*.toml")):
        assert sw.is_sweep_spec(p), p
        assert sw.is_sweep_spec(tomllib.loads(p.read_text(encoding="utf-8"))), p
    for p in sorted(EXAMPLES.glob("*.toml")):
        if not p.name.startswith("sweep"):
            assert not sw.is_sweep_spec(p), p
    assert sw.is_sweep_spec(tomllib.loads(main_example()))
    assert sw.is_sweep_spec(tomllib.loads(simulation_example()))  # [sweep] only, no [base]
    assert sw.is_sweep_spec({"base": {"phi": 0.5}})  # a one-point sweep
    assert not sw.is_sweep_spec({"base": {"phi": 0.5}, "seed": 1})
    assert not sw.is_sweep_spec({"sweep": 3})
    assert not sw.is_sweep_spec({})


def test_validate_says_a_base_file_sweep_is_a_sweep_spec(capsys):
    cli = pytest.importorskip("sinterdem.cli")
    rc = cli.main(["validate", str(EXAMPLES / "sweep_adhesion.toml")])
    err = capsys.readouterr().err
    assert rc == 2 and "sweep spec" in err and "problems" not in err


#: A 5-step run of 8 spheres read from `pack.txt` (milliseconds), and that packing's lines.
TINY_RUN = """
dt_factor = 0.02
seed = 1
[box]
lo = [0.0, 0.0, 0.0]
hi = [4e-5, 4e-5, 4e-5]
periodic = [true, true, true]
[materials.grain]
ratios = { k2 = 5e4, k1_k2 = 0.5, kc_k2 = 0.2, ks_k2 = 0.2, gamma_n = 5e-6, mu = 1.0 }
[[species]]
name = "grain"
material = "grain"
[packing]
kind = "file"
file = "pack.txt"
[[stage]]
name = "run"
steps = 5
"""
PACK_8 = ["# 8 spheres on a lattice", "8 4e-5"] + [
    f"{x} {y} {z} 5e-6" for x in (1e-5, 3e-5) for y in (1e-5, 3e-5) for z in (1e-5, 3e-5)]


def test_relative_paths_of_a_swept_run_config_are_its_files(tmp_path, monkeypatch):
    """The default runner's relative `packing.file` means the file next to the config that
    names it (base_file's folder, or the sweep file's for [base] and axis values), as for
    `sinterdem run`, whatever the worker's directory."""
    pytest.importorskip("sinterdem.config")
    cases = tmp_path / "cases"
    (cases / "packs").mkdir(parents=True)
    lines = list(PACK_8)
    (cases / "packs" / "a.txt").write_text("\n".join(lines) + "\n")
    (cases / "packs" / "b.txt").write_text("\n".join(lines[:2] + [ln.replace(" 5e-6", " 4e-6") for ln in lines[2:]]) + "\n")
    (cases / "base.toml").write_text(TINY_RUN.replace('file = "pack.txt"', 'file = "packs/a.txt"'))
    spec = tmp_path / "sweep.toml"
    spec.write_text("""
[sweep]
base_file = "cases/base.toml"
[[sweep.axis]]
key = "packing.file"
values = ["cases/packs/a.txt", "cases/packs/b.txt"]
""")
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    monkeypatch.chdir(elsewhere)
    points = sw.expand(spec)
    assert [p.config["packing"]["file"] for p in points] == [str(cases / "packs" / n) for n in ("a.txt", "b.txt")]
    # no axis: the base file's own relative path, against the base file's folder
    spec.write_text('[sweep]\nbase_file = "cases/base.toml"\n[[sweep.axis]]\nkey = "seed"\nvalues = [1]\n')
    (only,) = sw.expand(spec)
    assert only.config["packing"]["file"] == str(cases / "packs" / "a.txt")
    res = sw.run_sweep(spec, tmp_path / "out", scheduler="sync", progress=False)
    assert not res.failed, res.failed


def test_a_bad_point_of_the_default_runner_names_its_config_file(tmp_path):
    """run_case's error for a swept point cites the point's config.toml (which the sweep wrote
    and which holds exactly what was validated), not an anonymous '<dict>'. (A dt above the
    stability limit passes the config's check, which reads no packing, and is refused once
    the set-up is built and t_c is known.)"""
    pytest.importorskip("sinterdem.config")
    (tmp_path / "pack.txt").write_text("\n".join(PACK_8) + "\n")
    (tmp_path / "base.toml").write_text(TINY_RUN.replace("dt_factor = 0.02", "dt = 1e-12"))
    spec = tmp_path / "sweep.toml"
    spec.write_text('[sweep]\nbase_file = "base.toml"\n[[sweep.axis]]\nkey = "dt"\nvalues = [1e-3]\n')
    out = tmp_path / "out"
    res = sw.run_sweep(spec, out, scheduler="sync", progress=False)
    ((name, message),) = res.failed
    config_toml = out / name / "config.toml"
    assert config_toml.is_file()
    assert str(config_toml) in message and "dt" in message, message
    assert "<dict>" not in message


def test_a_packing_file_row_out_of_range_is_named(tmp_path):
    """A packing file's bad row is named with its number, text and the allowed range."""
    config = pytest.importorskip("sinterdem.config")
    bad = tmp_path / "bad.txt"
    bad.write_text("\n".join(PACK_8[:-1] + ["3e-5 3e-5 3e-5 -5e-6"]) + "\n")
    with pytest.raises(config.ConfigError, match=r"bad.txt'?: line 10 \('3e-5 3e-5 3e-5 -5e-6'\): radius -5e-6 "
                                                 r"is invalid: allowed a finite number > 0"):
        config._read_packing_file(str(bad), 1.0)
    bad.write_text("\n".join(PACK_8[:2] + ["nan 1e-5 1e-5 5e-6"] + PACK_8[3:]) + "\n")
    with pytest.raises(config.ConfigError, match=r"line 3 \('nan 1e-5 1e-5 5e-6'\): the position is invalid"):
        config._read_packing_file(str(bad), 1.0)
    bad.write_text("\n".join(["# c", "8 -4e-5"] + PACK_8[2:]) + "\n")
    with pytest.raises(config.ConfigError, match=r"line 2: L = -4e-5 is invalid: allowed a finite number > 0"):
        config._read_packing_file(str(bad), 1.0)


def test_swept_values_outside_the_config_schema_stop_the_sweep_before_any_point_runs(tmp_path, capsys):
    """With the default runner every point's config is checked on the submitting side (as
    `sinterdem validate` checks a file), so a bad value is one error naming the points, exit
    status 2, and nothing written, not a failure of each point once the queue starts it."""
    pytest.importorskip("sinterdem.config")
    shutil.copy(EXAMPLES / "compression.toml", tmp_path / "compression.toml")
    spec = tmp_path / "sweep.toml"
    spec.write_text('[sweep]\nbase_file = "compression.toml"\n'
                    '[[sweep.axis]]\nkey = "dt_factor"\nvalues = [0.05, -0.1, 2.0]\n'
                    '[[sweep.axis]]\nkey = "stage.0.typo_key"\nvalues = [1]\n')
    out = tmp_path / "out"
    with pytest.raises(sw.SweepSpecError) as err:
        sw.run_sweep(spec, out, scheduler="sync", progress=False)
    text = str(err.value)
    assert text.startswith("3 of 3 points are invalid run configs, nothing was run:")
    assert "point p0001-dt_factor=-0.1_typo_key=1: " in text and "allowed a finite number > 0 and <= 1" in text
    assert "typo_key" in text and "point p0002-dt_factor=2_typo_key=1" in text
    assert not out.exists()
    assert sw.main([str(spec), "--out", str(out), "--quiet"]) == 2
    assert "sinterdem sweep: error: 3 of 3 points are invalid run configs" in capsys.readouterr().err
    assert not out.exists()


def test_the_points_are_checked_as_the_workers_run_them(tmp_path):
    """The worker sets `threads` (--threads-per-run) and the point's `name`: a base whose own
    threads value is replaced is not refused for it; and the files a config names are looked
    for only where the points run on this machine (a remote cluster's workers may see files
    this machine does not)."""
    pytest.importorskip("sinterdem.config")
    (tmp_path / "pack.txt").write_text("\n".join(PACK_8) + "\n")
    (tmp_path / "base.toml").write_text("threads = 0\n" + TINY_RUN)
    spec = tmp_path / "sweep.toml"
    spec.write_text('[sweep]\nbase_file = "base.toml"\nseed_key = ""\n'
                    '[[sweep.axis]]\nkey = "stage.0.steps"\nvalues = [5]\n')
    res = sw.run_sweep(spec, tmp_path / "out", scheduler="sync", progress=False)
    assert res.ok == 1, res.failed
    pts = sw.expand(spec)
    for p in pts:
        p.config["packing"]["file"] = "/nowhere/pack.txt"
    with pytest.raises(sw.SweepSpecError, match="no such file"):
        sw.check_run_configs(pts)
    sw.check_run_configs(pts, files=False)


# ----------------------------------------------------------------- 6: second review




def tiny_run_sweep(tmp_path, dt_factor=0.02):
    """A sweep of the default runner over a 5-step run of 8 spheres (milliseconds a point)."""
    lines = list(PACK_8)
    (tmp_path / "pack.txt").write_text("\n".join(lines) + "\n")
    (tmp_path / "base.toml").write_text(TINY_RUN.replace("dt_factor = 0.02", f"dt_factor = {dt_factor}"))
    spec = tmp_path / "sweep.toml"
    spec.write_text('[sweep]\nbase_file = "base.toml"\nseed_key = ""\n'
                    '[[sweep.axis]]\nkey = "stage.0.steps"\nvalues = [5, 6]\n')
    return spec


@pytest.fixture
def recorded_run_case(monkeypatch):
    """sinterdem.config.run_case replaced by a recorder of what the sweep passes it."""
    config = pytest.importorskip("sinterdem.config")
    calls = []

    def fake(cfg, outdir, progress=None, resume=True, threads=None, source=None):
        calls.append({"name": cfg.get("name"), "resume": resume, "source": source, "outdir": outdir})
        return {"name": cfg.get("name", "case"), "x": 1.0}

    monkeypatch.setattr(config, "run_case", fake)
    monkeypatch.setattr(config, "validate", lambda cfg, source=None, base_dir=None, files=True: cfg)  # any config is fine
    return calls


def default_runner_spec(base=None):
    return {"base": base or {"a": 1.0}, "sweep": {"seed_key": "", "axis": [{"key": "a", "values": [1.0, 2.0]}]}}


def test_default_runner_gets_resume_only_for_a_run_of_the_same_point_config(tmp_path, recorded_run_case):
    calls, out = recorded_run_case, tmp_path / "out"
    res = sw.run_sweep(default_runner_spec(), out, scheduler="sync", progress=False)
    assert res.ok == 2
    assert [c["resume"] for c in calls] == [False, False]  # nothing of these configs there yet
    # a point interrupted mid-run (no result.json yet), same config: its restart is continued
    (out / res.points[0].name / "result.json").unlink()
    calls.clear()
    sw.run_sweep(default_runner_spec(), out, scheduler="sync", progress=False)
    assert [c["resume"] for c in calls] == [True]
    # the same, in a directory of a sweep from before .sweep-point.json: its config.toml tells
    (out / res.points[0].name / "result.json").unlink()
    (out / res.points[0].name / ".sweep-point.json").unlink()
    calls.clear()
    sw.run_sweep(default_runner_spec(), out, scheduler="sync", progress=False)
    assert [c["resume"] for c in calls] == [True]
    # --no-resume: every point from scratch, a finished run's summary not handed back
    calls.clear()
    sw.run_sweep(default_runner_spec(), out, scheduler="sync", resume=False, progress=False)
    assert [c["resume"] for c in calls] == [False, False]
    # [base] edited: the directories hold runs of other configs, which are started over
    calls.clear()
    res = sw.run_sweep(default_runner_spec({"a": 1.0, "b": 2}), out, scheduler="sync", progress=False)
    assert [c["resume"] for c in calls] == [False, False] and res.ok == 2


def test_default_runner_point_is_named_after_its_directory(tmp_path, recorded_run_case):
    out = tmp_path / "out"
    points = sw.expand(default_runner_spec())
    hashes = [p.config_hash for p in points]
    res = sw.run_sweep(default_runner_spec(), out, scheduler="sync", progress=False)
    assert [c["name"] for c in recorded_run_case] == [p.name for p in points] == ["p0000-a=1", "p0001-a=2"]
    assert [p.config_hash for p in res.points] == hashes  # the name is not part of the point's hash
    assert [r["result.name"] for r in res.table] == ["p0000-a=1", "p0001-a=2"]
    assert tomllib.loads((out / "p0000-a=1" / "config.toml").read_text())["name"] == "p0000-a=1"
    again = sw.run_sweep(default_runner_spec(), out, scheduler="sync", progress=False)
    assert (again.computed, again.skipped) == (0, 2)
    # a config's own name is kept
    recorded_run_case.clear()
    sw.run_sweep(default_runner_spec({"a": 1.0, "name": "mine"}), out, scheduler="sync", progress=False)
    assert [c["name"] for c in recorded_run_case] == ["mine", "mine"]


def test_no_resume_and_edited_base_with_the_real_run_case(tmp_path):
    config = pytest.importorskip("sinterdem.config")
    assert config.run_case  # the compiled package is there
    spec, out = tiny_run_sweep(tmp_path), tmp_path / "out"
    res = sw.run_sweep(spec, out, scheduler="sync", progress=False)
    assert res.ok == 2, res.failed
    p0 = out / res.points[0].name
    summary = json.loads((p0 / "summary.json").read_text())
    summary["marker"] = "old run"  # tells the old summary from a new one
    (p0 / "summary.json").write_text(json.dumps(summary))
    (p0 / "result.json").unlink()
    res = sw.run_sweep(spec, out, scheduler="sync", progress=False)  # same config: the finished run's
    assert res.table[0]["marker"] == "old run" and res.table[0]["result.name"] == res.points[0].name
    res = sw.run_sweep(spec, out, scheduler="sync", resume=False, progress=False)
    assert res.ok == 2 and "marker" not in res.table[0]  # recomputed
    # an edited [base]: recomputed, not "holds a run of a different configuration"
    tiny_run_sweep(tmp_path, dt_factor=0.03)
    res = sw.run_sweep(spec, out, scheduler="sync", progress=False)
    assert (res.computed, res.ok, res.failed) == (2, 2, [])


INTERRUPTING = '''
import os

def runner(config, outdir):
    if config["phi"] == 0.9:
        raise KeyboardInterrupt("SIGTERM")
    return {"phi": config["phi"], "pid": os.getpid()}

def interrupted(config, outdir):
    from sinterdem.runner import Interrupted
    if config["phi"] == 0.9:
        raise Interrupted("run interrupted (SIGINT); last restart: x", restart="x")
    return {"phi": config["phi"]}
'''


def interrupt_spec(tmp_path, fn="runner"):
    (tmp_path / "interrupting.py").write_text(INTERRUPTING)
    return {"base": {"phi": 0.5}, "sweep": {"runner": f"{tmp_path / 'interrupting.py'}:{fn}",
                                            "axis": [{"key": "phi", "values": [0.5, 0.9, 0.7]}]}}


def test_an_interrupt_stops_a_sync_sweep_and_keeps_the_table(tmp_path):
    out = tmp_path / "out"
    with pytest.raises(KeyboardInterrupt) as info:
        sw.run_sweep(interrupt_spec(tmp_path), out, scheduler="sync", progress=False)
    part = info.value.sweep_result
    assert (part.ok, part.not_run, part.computed) == (1, 2, 1)
    rows = read_csv(out / "results.csv")
    assert [(r["status"], r["error"]) for r in rows] == [("ok", ""), ("failed", "not run"), ("failed", "not run")]
    assert not (out / part.points[1].name / "error.json").exists()  # not recorded as a failure
    assert not (out / part.points[2].name).exists()  # the sweep stopped there


def read_csv(path):
    import csv

    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


def test_an_interrupted_run_stops_the_sweep_cli_status_130(tmp_path, capsys):
    cli = pytest.importorskip("sinterdem.cli")
    spec = tmp_path / "s.toml"
    spec.write_text(sw.dumps_toml(interrupt_spec(tmp_path, "interrupted")))
    rc = cli.main(["sweep", str(spec), "--out", str(tmp_path / "out"), "--scheduler", "sync", "-q"])
    err = capsys.readouterr().err
    assert rc == 130
    assert "Traceback" not in err and len(err.strip().splitlines()) == 1, err
    assert "interrupted" in err and "1/3 points done" in err
    assert [r["status"] for r in read_csv(tmp_path / "out" / "results.csv")] == ["ok", "failed", "failed"]


SIGNALLED = """
import importlib.util, sys
spec = importlib.util.spec_from_file_location("sweep_under_signal", sys.argv[1])
m = importlib.util.module_from_spec(spec); sys.modules["sweep_under_signal"] = m
spec.loader.exec_module(m)
sys.exit(m.main(sys.argv[2:]))
"""


def run_until_sigterm(tmp_path, *options):
    """A sweep in a child process whose second point sleeps 60 s; SIGTERM once it started."""
    import signal
    import subprocess
    import time

    spec = tmp_path / "s.toml"
    spec.write_text(sw.dumps_toml({
        "base": {"phi": 0.5, "sleep_s": 0.0, "material": {"kc_k2": 0.1}},
        "sweep": {"runner": ANALYTIC, "axis": [{"key": "sleep_s", "values": [0.0, 60.0, 0.0]}]}}))
    out = tmp_path / "out"
    proc = subprocess.Popen([sys.executable, "-c", SIGNALLED, str(PKG / "sweep.py"), str(spec), "--out", str(out),
                             "-q", *options], stderr=subprocess.PIPE, text=True)
    started = out / "p0001-sleep_s=60" / "config.toml"
    t0 = time.monotonic()
    while not started.exists() and proc.poll() is None and time.monotonic() - t0 < 120:
        time.sleep(0.05)
    time.sleep(0.5)
    proc.send_signal(signal.SIGTERM)
    try:
        _, err = proc.communicate(timeout=90)
    except subprocess.TimeoutExpired:  # pragma: no cover - the bug
        proc.kill()
        raise
    return proc.returncode, err, out


def test_sigterm_stops_a_sync_sweep(tmp_path):
    rc, err, out = run_until_sigterm(tmp_path, "--scheduler", "sync")
    assert rc == 130, err
    assert err.strip().splitlines()[-1].startswith("sinterdem sweep: interrupted (SIGTERM)"), err
    rows = read_csv(out / "results.csv")
    assert [r["status"] for r in rows] == ["ok", "failed", "failed"]
    assert rows[1]["error"] == "not run"


def test_sigterm_stops_a_dask_sweep_with_the_table(tmp_path):
    pytest.importorskip("distributed")
    rc, err, out = run_until_sigterm(tmp_path, "--workers", "1")
    assert rc == 130, err
    assert "interrupted (SIGTERM)" in err and "Traceback" not in err, err
    rows = read_csv(out / "results.csv")
    assert [r["status"] for r in rows] == ["ok", "failed", "failed"]
    assert (out / "sweep.json").is_file()


def hold_lock(pdir, text="pid 4242 on host elsewhere"):
    import fcntl

    pdir.mkdir(parents=True, exist_ok=True)
    f = open(pdir / ".sweep.lock", "a+", encoding="utf-8")
    fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
    f.seek(0)
    f.truncate()
    f.write(text + "\n")
    f.flush()
    return f


def test_a_point_running_elsewhere_is_not_run_nor_failed(tmp_path, capsys):
    out = tmp_path / "out"
    spec = tmp_path / "s.toml"
    spec.write_text(sw.dumps_toml(spec_dict()))
    name = sw.expand(spec_dict())[1].name
    lock = hold_lock(out / name)
    try:
        rc = sw.main([str(spec), "--out", str(out), "--scheduler", "sync"])
        res = sw.load_result(out)
    finally:
        lock.close()
    text = capsys.readouterr()
    assert rc == 0, text
    assert "running elsewhere (pid 4242 on host elsewhere)" in text.out + text.err
    rows = {r["name"]: r for r in read_csv(out / "results.csv")}
    assert rows[name]["status"] == "running"
    assert rows[name]["error"] == "running elsewhere (pid 4242 on host elsewhere)"
    assert sum(r["status"] == "ok" for r in rows.values()) == 5
    assert (res.ok, res.failed, res.running) == (5, [], [(name, "running elsewhere (pid 4242 on host elsewhere)")])
    assert not (out / name / "config.toml").exists()  # not touched
    # released: the next run does it
    again = sw.run_sweep(spec, out, scheduler="sync", progress=False)
    assert (again.computed, again.skipped, again.ok, again.running) == (1, 5, 6, [])


def test_two_sweeps_on_one_directory_run_each_point_once(tmp_path):
    import threading
    import time

    def slow(config, outdir):
        with open(f"{outdir}/runs.txt", "a") as fh:
            fh.write(f"{threading.get_ident()}\n")
        time.sleep(0.15)
        return {"phi": config["phi"]}

    out = tmp_path / "out"
    results, errors = [], []

    def one():
        try:
            results.append(sw.run_sweep(spec_dict(), out, scheduler="sync", runner=slow, progress=False))
        except BaseException as e:  # pragma: no cover
            errors.append(e)

    threads = [threading.Thread(target=one) for _ in range(2)]
    for t in threads:
        t.start()
        time.sleep(0.05)
    for t in threads:
        t.join(60)
    assert not errors and len(results) == 2
    names = [p.name for p in results[0].points]
    assert [len((out / n / "runs.txt").read_text().splitlines()) for n in names] == [1] * 6
    assert sum(r.computed for r in results) == 6
    assert all(not r.failed for r in results)  # the other's points: running, or done, never failed
    assert sw.load_result(out).ok == 6


def test_sweep_files_are_readable_by_the_group_and_others(tmp_path):
    import stat

    out = tmp_path / "out"
    axes = [{"key": "fail", "values": [False, True]}]
    old = os.umask(0o022)
    try:
        sw.run_sweep(spec_dict(FAIL_IF, axes), out, scheduler="sync", progress=False)
    finally:
        os.umask(old)
    files = [out / "results.csv", out / "sweep.json"]
    for p in ("p0000-fail=false", "p0001-fail=true"):
        files += [out / p / "config.toml", out / p / ".sweep.lock", out / p / ".sweep-point.json"]
    files += [out / "p0000-fail=false" / "result.json", out / "p0001-fail=true" / "error.json"]
    assert {f.name: oct(stat.S_IMODE(f.stat().st_mode)) for f in files} == {f.name: "0o644" for f in files}


@pytest.mark.parametrize("option, value, allowed", [
    ("--threads-per-run", "0", "an integer >= 1"),
    ("--workers", "-1", "an integer >= 1"),
    ("--workers", "0", "an integer >= 1"),
    ("--scheduler", "foo", "'sync', 'local'"),
    ("--scheduler", "tcp://host", "'sync', 'local'"),
    ("--scheduler", "host:0", "'sync', 'local'"),
])
def test_bad_sweep_options_are_one_line_and_status_2(tmp_path, capsys, option, value, allowed):
    spec = tmp_path / "s.toml"
    spec.write_text(sw.dumps_toml(spec_dict()))
    out = tmp_path / "out"
    assert sw.main([str(spec), "--out", str(out), option, value]) == 2
    err = capsys.readouterr().err
    shown = value if option != "--scheduler" else repr(value)  # as `sinterdem run --threads 0` says it
    assert err.startswith(f"sinterdem: error: {option} = {shown} is invalid: allowed {allowed}"), err
    assert len(err.strip().splitlines()) == 1
    assert not out.exists()  # refused before anything was written
    cli = pytest.importorskip("sinterdem.cli")
    assert cli.main(["sweep", str(spec), "--out", str(out), option, value]) == 2
    assert capsys.readouterr().err == err and not out.exists()


def test_good_scheduler_options_pass_the_check():
    parser = sw.build_parser()
    for sched in ("sync", "local", "tcp://10.1.2.3:8786", "node12:8786", "tls://h.example.org:8786",
                  "[::1]:8786"):
        assert sw._check_options(parser.parse_args(["s.toml", "--scheduler", sched])) is None, sched
    with pytest.raises(ValueError, match="workers"):
        sw.run_sweep(spec_dict(), "never", workers=-1, progress=False)
    assert not os.path.exists("never")


def test_adhesion_example_compares_kc_on_one_packing():
    points = sw.expand(EXAMPLES / "sweep_adhesion.toml")
    assert sw.load_spec(EXAMPLES / "sweep_adhesion.toml").seed_key == ""
    assert [p.seed for p in points] == [None] * 3
    base_seed = tomllib.loads((EXAMPLES / "compression.toml").read_text(encoding="utf-8"))["seed"]
    assert [p.config["seed"] for p in points] == [base_seed] * 3  # one packing for every kc/k2
    assert "seed_key" in DOC.read_text(encoding="utf-8").split("### `[sweep]` keys")[0]


def test_a_utf8_bom_is_accepted(tmp_path):
    text = sw.dumps_toml(spec_dict())
    plain, bom = tmp_path / "plain.toml", tmp_path / "bom.toml"
    plain.write_text(text, encoding="utf-8")
    bom.write_bytes(b"\xef\xbb\xbf" + text.encode("utf-8"))
    assert [p.config_hash for p in sw.expand(bom)] == [p.config_hash for p in sw.expand(plain)]
    # and a base_file saved with one
    (tmp_path / "base.toml").write_bytes(b"\xef\xbb\xbfphi = 0.5\n[material]\nkc_k2 = 0.1\n")
    spec = tmp_path / "s.toml"
    spec.write_text(f'[sweep]\nbase_file = "base.toml"\nrunner = "{ANALYTIC}"\n'
                    '[[sweep.axis]]\nkey = "phi"\nvalues = [0.5]\n')
    (p,) = sw.expand(spec)
    assert p.config["material"] == {"kc_k2": 0.1}
    # a BOM anywhere else is still an error
    (tmp_path / "base.toml").write_bytes(b"phi = 0.5\n\xef\xbb\xbf[material]\n")
    with pytest.raises(sw.SweepSpecError, match="not valid TOML"):
        sw.expand(spec)


# ----------------------------------------------------------------- array jobs: --point, --collect


def _spec_file(tmp_path, axes=None, runner=FAIL_IF):
    spec = spec_dict(runner, axes or (AXES + [{"key": "fail", "values": [False, True]}]))
    path = tmp_path / "sweep.toml"
    path.write_text(sw.dumps_toml(spec), encoding="utf-8")
    return path


def test_select_points_by_index_range_and_name():
    pts = sw.expand(spec_dict())
    assert [p.index for p in sw.select_points(pts, ["4", 1, "0-1"])] == [0, 1, 4]
    assert [p.index for p in sw.select_points(pts, [pts[3].name])] == [3]
    for bad in ("6", "-1", "2-1", "x", True, "1.0"):
        with pytest.raises(sw.SweepSpecError, match=r"point .* is invalid: allowed point indices 0 to 5"):
            sw.select_points(pts, [bad])


def test_array_job_tasks_run_their_points_and_collect_writes_the_table(tmp_path, capsys):
    """Each task of an array job runs its own point in its own process (no Dask: sync), its
    exit status is its points', and --collect afterwards gives the table of the whole sweep,
    identical to one sweep run at once."""
    path = _spec_file(tmp_path)
    out = tmp_path / "array"
    pts = sw.expand(str(path))
    assert len(pts) == 12
    for task in range(len(pts)):
        rc = sw.main([str(path), "--out", str(out), "--point", str(task), "--quiet"])
        assert rc == (1 if pts[task].params["fail"] else 0), task
        # the task ran its point only: the later points have no directory yet
        assert not any((out / p.name).exists() for p in pts[task + 1:])
    capsys.readouterr()
    assert sw.main([str(path), "--out", str(out), "--collect"]) == 1  # the failing points
    text = capsys.readouterr().out
    assert "12 points: 6 ok, 6 failed; this run: 0 computed, 0 skipped" in text
    assert text.count("  failed: ") == 6
    whole = sw.run_sweep(str(path), tmp_path / "whole", scheduler="sync", progress=False)
    arr = sw.load_result(out)
    strip = lambda t: [{k: v for k, v in r.items() if k not in ("elapsed_s", "pid")} for r in t]  # noqa: E731
    assert strip(arr.table) == strip(whole.table)
    assert (out / "results.csv").read_text().splitlines()[0] == (tmp_path / "whole" / "results.csv").read_text().splitlines()[0]


def test_a_task_reports_its_own_points_and_ignores_its_siblings(tmp_path, capsys):
    path = _spec_file(tmp_path)
    out = tmp_path / "o"
    pts = sw.expand(str(path))
    ok = [p for p in pts if not p.params["fail"]]
    assert sw.main([str(path), "--out", str(out), "--point", f"{ok[0].index},{ok[1].name}"]) == 0
    text = capsys.readouterr().out
    assert "2 chosen points: 2 ok, 0 failed; this run: 2 computed, 0 skipped; the table: --collect" in text
    assert "  failed: " not in text
    assert not (out / "results.csv").exists()  # a task writes no table (--collect does)
    manifest = (out / "sweep.json").stat().st_mtime_ns
    # a failing task lists its own point, not its siblings
    assert sw.main([str(path), "--out", str(out), "--point", "1"]) == 1
    text = capsys.readouterr().out
    assert text.startswith("1 chosen points: 0 ok, 1 failed; this run: 1 computed") and text.count("  failed: ") == 1
    assert (out / "sweep.json").stat().st_mtime_ns == manifest  # the same manifest is not rewritten
    # the same task again resumes: nothing to compute
    assert sw.main([str(path), "--out", str(out), "--point", str(ok[0].index), "--quiet"]) == 0
    assert ok[1].index == 2 and not (out / pts[3].name).exists()  # a sibling no task chose never ran


def test_bad_point_lists_are_usage_errors_before_anything_is_written(tmp_path, capsys):
    path = _spec_file(tmp_path)
    out = tmp_path / "o"
    assert sw.main([str(path), "--out", str(out), "--point", ""]) == 2  # $SLURM_ARRAY_TASK_ID unset
    assert "--point = '' is invalid: allowed a comma list of point indices" in capsys.readouterr().err
    assert sw.main([str(path), "--out", str(out), "--point", "12"]) == 2
    assert "point '12' is invalid: allowed point indices 0 to 11" in capsys.readouterr().err
    assert not out.exists()
    with pytest.raises(SystemExit):
        sw.main([str(path), "--out", str(out), "--point", "1", "--collect"])
    capsys.readouterr()
    assert sw.main([str(path), "--point", "3-4", "--dry-run"]) == 0
    assert [ln.split("\t")[0] for ln in capsys.readouterr().out.splitlines()] == [p.name for p in sw.expand(str(path))[3:5]]


def test_only_through_the_python_api(tmp_path):
    spec = spec_dict()
    with pytest.raises(sw.SweepSpecError, match="holds no sweep .*nothing to collect; check --out"):
        sw.run_sweep(spec, tmp_path / "o", scheduler="sync", progress=False, only=[])
    assert not (tmp_path / "o").exists()
    res = sw.run_sweep(spec, tmp_path / "o", scheduler="sync", progress=False, only=[5])
    assert (res.computed, res.ok, len(res.points), res.not_run) == (1, 1, 1, 0)
    res = sw.run_sweep(spec, tmp_path / "o", scheduler="sync", progress=False, only=[])
    assert (res.computed, res.skipped, res.ok, res.not_run) == (0, 0, 1, 5)


def test_a_chunk_past_the_last_point_is_cut_there():
    """Array jobs are limited in size (Slurm's MaxArraySize), so tasks take chunks; the last
    chunk's range runs past the sweep's end."""
    pts = sw.expand(spec_dict())
    assert [p.index for p in sw.select_points(pts, ["4-9"])] == [4, 5]
    for bad in ("6-9", "6"):
        with pytest.raises(sw.SweepSpecError, match="allowed point indices 0 to 5"):
            sw.select_points(pts, [bad])


def test_collect_while_a_point_runs_elsewhere_is_not_all_done(tmp_path, capsys):
    import fcntl

    path = _spec_file(tmp_path, axes=AXES)
    out = tmp_path / "o"
    assert sw.main([str(path), "--out", str(out), "--scheduler", "sync", "--quiet"]) == 0
    busy = sw.expand(str(path))[4]
    (out / busy.name / "result.json").unlink()
    with open(out / busy.name / ".sweep.lock", "a+") as held:
        fcntl.flock(held, fcntl.LOCK_EX | fcntl.LOCK_NB)
        held.seek(0)
        held.truncate()
        held.write("pid 999 on host nodeX\n")
        held.flush()
        assert sw.main([str(path), "--out", str(out), "--collect"]) == 1
        assert f"running elsewhere (pid 999 on host nodeX): {busy.name}" in capsys.readouterr().out
        # the task of that point, resubmitted meanwhile: its owner runs it, this one is no failure
        assert sw.main([str(path), "--out", str(out), "--point", str(busy.index)]) == 0
    assert sw.main([str(path), "--out", str(out), "--point", str(busy.index), "--quiet"]) == 0
    assert sw.main([str(path), "--out", str(out), "--collect", "--quiet"]) == 0


def test_a_file_system_without_flock_is_an_error_not_a_busy_point(tmp_path, monkeypatch, capsys):
    """A file system mounted without locks (Lustre's noflock: ENOSYS, EOPNOTSUPP, ENOLCK) must
    not read as 'held by another process', which would let every task exit 0 having run
    nothing."""
    import errno
    import fcntl

    def no_flock(f, op):
        raise OSError(errno.ENOLCK, "No locks available")

    path = _spec_file(tmp_path, axes=AXES)
    out = tmp_path / "o"
    monkeypatch.setattr(fcntl, "flock", no_flock)
    res = sw.run_sweep(str(path), out, scheduler="sync", progress=False, only=[0])
    ((name, msg),) = res.failed
    assert "this file system does not support flock" in msg and ".sweep.lock" in msg, msg
    assert not res.running
