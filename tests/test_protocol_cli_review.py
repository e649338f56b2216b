"""The protocol commands' command line (sinterdem demo/paper/swelling/prepare/uniaxial/heal):
input errors are one `sinterdem: error:` line naming the option and its range, with exit
status 2 and before anything runs; every command resumes by default and says so; every option
is documented in docs/protocols.md. Nothing here simulates (a few seconds in all)."""
from __future__ import annotations

import argparse
import inspect
import re
from pathlib import Path

import pytest

pytest.importorskip("sinterdem.protocols")

from sinterdem.cli import main  # noqa: E402
from sinterdem.errors import ParameterError  # noqa: E402
from sinterdem.protocols import cli as pcli  # noqa: E402
from sinterdem.runner import Interrupted  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
COMMANDS = ("demo", "paper", "swelling", "prepare", "uniaxial", "heal")
REQUIRED = {"uniaxial": ["--sample", "S"], "heal": ["--sample", "S"]}


def _error_line(capsys) -> str:
    err = capsys.readouterr().err
    assert "Traceback" not in err
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1, err
    assert lines[0].startswith("sinterdem: error: "), err
    return lines[0]


# (argv, the option the message must name, a piece of the allowed range)
BAD = [
    (["prepare", "--quick", "--n", "-5"], "--n", ">= 1"),
    (["prepare", "--quick", "--n", "0"], "--n", ">= 1"),
    (["prepare", "--quick", "--width", "-1"], "--width", "0 <= width < 1/3"),
    (["prepare", "--quick", "--width", "nan"], "--width", "0 <= width < 1/3"),
    (["prepare", "--quick", "--width", "0.4"], "--width", "0 <= width < 1/3"),
    (["prepare", "--quick", "--kc", "-0.1"], "--kc", ">= 0"),
    (["prepare", "--quick", "--prep-mu", "nan"], "--prep-mu", "finite"),
    (["prepare", "--quick", "--relax-mu", "inf"], "--relax-mu", "finite"),
    (["prepare", "--quick", "--seed", "-1"], "--seed", "from 0 to"),
    (["prepare", "--quick", "--seed", str(2**70)], "--seed", "from 0 to"),
    (["prepare", "--quick", "--threads", "0"], "--threads", "from 1 to 4096"),
    (["demo", "--threads", "-1"], "--threads", "from 1 to 4096"),
    (["swelling", "--quick", "--mu", "-1"], "--mu", ">= 0"),
    (["swelling", "--quick", "--mu-r", "nan"], "--mu-r", ">= 0"),
    (["swelling", "--quick", "--g-r", "0"], "--g-r", "> 0"),
    (["swelling", "--quick", "--g-r", "inf"], "--g-r", "> 0"),
    (["uniaxial", "--quick", "--sample", "S", "--rate", "-1"], "--rate", "> 0"),
    (["uniaxial", "--quick", "--sample", "S", "--rate", "0"], "--rate", "> 0"),
    (["uniaxial", "--quick", "--sample", "S", "--eps-max", "nan"], "--eps-max", "0 < |eps_max| < 1"),
    (["uniaxial", "--quick", "--sample", "S", "--eps-max", "0"], "--eps-max", "0 < |eps_max| < 1"),
    (["uniaxial", "--quick", "--sample", "S", "--eps-max", "1.5"], "--eps-max", "0 < |eps_max| < 1"),
    (["uniaxial", "--quick", "--sample", "S", "--kc", "-1"], "--kc", ">= 0"),
    (["uniaxial", "--quick", "--sample", "S", "--save-at", "0.01 abc"], "--save-at", "numbers separated"),
    (["uniaxial", "--quick", "--sample", "S", "--save-at", "0.5"], "--save-at", "eps_max = 0.08"),
    (["uniaxial", "--quick", "--sample", "S", "--save-at", "nan"], "--save-at", "finite"),
    (["uniaxial", "--quick", "--sample", "S", "--lateral-gain", "0"], "--lateral-gain", "> 0"),
    (["uniaxial", "--quick", "--sample", "S", "--lateral-gain", "nan"], "--lateral-gain", "> 0"),
    (["heal", "--quick", "--sample", "S", "--lateral-gain", "-3"], "--lateral-gain", "> 0"),
    (["heal", "--quick", "--sample", "S", "--e-values", "abc"], "--e-values", "numbers separated"),
    (["heal", "--quick", "--sample", "S", "--e-values", "0.5 -1"], "--e-values", "> 0"),
    (["heal", "--quick", "--sample", "S", "--strains", "0.1"], "--strains", "eps_max = 0.04"),
    (["heal", "--quick", "--sample", "S", "--mode", "compression", "--eps-max", "0.01"], "--eps-max", ">= 0.045"),
    (["heal", "--quick", "--sample", "S", "--kc-heal", "-1"], "--kc-heal", ">= 0"),
    (["heal", "--quick", "--sample", "S", "--fraction", "2"], "--fraction", "0 <= fraction <= 1"),
    (["heal", "--quick", "--sample", "S", "--fraction", "nan"], "--fraction", "0 <= fraction <= 1"),
    (["heal", "--quick", "--sample", "S", "--repeat-every", "-1"], "--repeat-every", ">= 0"),
    (["heal", "--quick", "--sample", "S", "--rate", "-2"], "--rate", "> 0"),
    (["heal", "--quick", "--sample", "S", "--eps-max", "inf"], "--eps-max", "0 < |eps_max| < 1"),
    (["heal", "--quick", "--sample", "S", "--workers", "0"], "--workers", ">= 1"),
    (["heal", "--quick", "--sample", "S", "--scheduler", "inlien"], "--scheduler", "'inline'"),
    (["paper", "--quick", "--parts", "bogus", "--scheduler", "inline"], "--parts",
     "prep, fig2, fig3, fig4, failure"),
    (["paper", "--quick", "--parts", "fig2,fig5"], "--parts", "unknown: fig5"),
    (["paper", "--quick", "--workers", "0"], "--workers", ">= 1"),
    (["paper", "--quick", "--scheduler", "dask"], "--scheduler", "Dask scheduler address"),
]


@pytest.mark.parametrize("argv,option,allowed", BAD, ids=[" ".join(a[0]) for a in BAD])
def test_bad_option_is_one_line_exit_2_before_running(argv, option, allowed, tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    out = tmp_path / "out"
    rc = main(argv + ["--out", str(out)])
    line = _error_line(capsys)
    assert rc == 2
    assert f"{option} = " in line or line.startswith(f"sinterdem: error: {option}"), line
    assert "allowed" in line and allowed in line, line
    assert not out.exists()  # refused before anything ran
    assert list(tmp_path.iterdir()) == []


def test_paper_parts_api_refuses_unknown(tmp_path):
    from sinterdem.protocols import paper

    with pytest.raises(ParameterError, match="parts.*prep, fig2, fig3, fig4, failure"):
        paper.paper(tmp_path / "p", scale="quick", parts=("bogus",), scheduler="inline")
    assert not (tmp_path / "p").exists()
    assert paper.PARTS == pcli.PARTS
    assert pcli.parse_parts("") == pcli.PARTS
    assert pcli.parse_parts("fig2, fig3,fig2") == ("fig2", "fig3")


def test_preparation_config_names_its_parameters():
    from sinterdem.protocols import preparation as prep

    for key, value in (("n", -5), ("n", 0), ("n", 2.5), ("seed", -1), ("width", float("nan")), ("width", 0.5)):
        with pytest.raises(ParameterError, match=f"parameter '{key}'"):
            prep.config("quick", **{key: value})
    assert prep.config("quick", n=1, seed=0, width=0.0)["n"] == 1


_TINY_CASE = """
seed = 1
dt_factor = 0.02
[box]
lo = [0.0, 0.0, 0.0]
hi = [6e-5, 6e-5, 1e-4]
periodic = [true, true, false]
[materials.grain]
ratios = { k2 = 5e4, k1_k2 = 0.5, kc_k2 = 0.2, ks_k2 = 0.2, gamma_n = 5e-6, gb_gn = 4, mu = 1.0 }
[[species]]
name = "grain"
material = "grain"
[packing]
kind = "random_loose"
count = 20
radii = { distribution = "gaussian", mean = 5e-6, std = 2.5e-7 }
[[wall]]
name = "bottom"
face = "z-"
material = { base = "grain", kc = 0.0, mu_s = 0.01 }
[[stage]]
name = "settle"
steps = 10
[output]
thermo = 10
"""


def test_run_restart_is_not_a_prepared_sample(tmp_path, monkeypatch, capsys):
    """`sinterdem run`'s restart.restart as --sample: exit 2, says what writes a sample."""
    monkeypatch.chdir(tmp_path)
    (tmp_path / "case.toml").write_text(_TINY_CASE)
    assert main(["run", "case.toml", "--out", "runs/case", "--quiet"]) == 0
    restart = tmp_path / "runs" / "case" / "restart.restart"
    assert restart.exists()
    capsys.readouterr()
    for cmd in ("uniaxial", "heal"):
        out = tmp_path / f"o_{cmd}"
        rc = main([cmd, "--quick", "--sample", str(restart), "--out", str(out)])
        line = _error_line(capsys)
        assert rc == 2
        assert "--sample" in line and "not a prepared sample" in line and "sinterdem prepare" in line, line
        assert not out.exists()
    from sinterdem.protocols import uniaxial as ux

    with pytest.raises(ParameterError, match="prepared = .*not a prepared sample"):
        ux.uniaxial(restart, tmp_path / "api", scale="quick", progress=False)
    assert not (tmp_path / "api").exists()  # the API, like the CLI, refuses before writing
    from sinterdem.protocols import healing, preparation, swelling

    with pytest.raises(ParameterError, match="restart = .*not a state along a uniaxial ramp"):
        healing.heal_branch(restart, tmp_path / "api_heal", kc_k2=1.0, progress=False)
    assert not (tmp_path / "api_heal").exists()
    for call in (lambda o: ux.uniaxial(restart, o, scale="fast", progress=False),
                 lambda o: ux.uniaxial(restart, o, mode="shear", scale="quick", progress=False),
                 lambda o: healing.self_healing(restart, o, mode="shear", progress=False),
                 lambda o: healing.self_healing(restart, o, scale="fast", progress=False),
                 lambda o: preparation.prepare(o, scale="fast", progress=False),
                 lambda o: swelling.swelling(o, scale="fast", progress=False)):
        with pytest.raises(ParameterError, match="(scale|mode) = .* is invalid: allowed"):
            call(tmp_path / "api_bad")
        assert not (tmp_path / "api_bad").exists()
    # a missing sample is a clean error too
    assert main(["uniaxial", "--quick", "--sample", str(tmp_path / "nothing.restart")]) == 2
    assert "nothing.restart" in _error_line(capsys)


def _parser():
    ap = argparse.ArgumentParser(prog="sinterdem")
    sub = ap.add_subparsers(dest="command", required=True)
    pcli.add_commands(sub)
    return ap, sub


def test_every_command_resumes_by_default_and_the_message_agrees(capsys, tmp_path):
    ap, _ = _parser()
    for cmd in COMMANDS:
        args = ap.parse_args([cmd] + REQUIRED.get(cmd, []))
        assert args.resume is True, cmd
        assert ap.parse_args([cmd, "--no-resume"] + REQUIRED.get(cmd, [])).resume is False
    from sinterdem.protocols import demo

    assert inspect.signature(demo.demo).parameters["resume"].default is True

    def boom(a):
        raise Interrupted("stage 'x' interrupted at step 5", restart=str(tmp_path / "x.ckpt"))

    def ctrl_c(a):
        raise KeyboardInterrupt

    args = ap.parse_args(["demo"])
    for fn in (boom, ctrl_c):
        assert pcli._guard(fn)(args) == 130
        err = capsys.readouterr().err
        assert "run the same command again to continue" in err.lower() and "--resume" not in err, err
    args = ap.parse_args(["demo", "--no-resume"])
    assert pcli._guard(boom)(args) == 130
    err = capsys.readouterr().err
    assert "x.ckpt" in err and "without --no-resume" in err
    doc = (ROOT / "docs" / "protocols.md").read_text()
    assert "resumes by default" in doc and "the same command again" in doc


def test_valid_values_reach_the_protocols(monkeypatch, tmp_path, capsys):
    """Edge values that are allowed pass the checks and arrive converted (nothing runs)."""
    from sinterdem.protocols import demo, healing, paper, preparation, swelling, uniaxial

    calls = {}

    def rec(name, ret):
        def f(*a, **k):
            calls[name] = (a, k)
            return ret
        return f

    monkeypatch.setattr(uniaxial, "check_sample", lambda path, name="prepared": None)
    monkeypatch.setattr(preparation, "prepare", rec("prepare", {"restart": "r", "N": 1, "stage1": {},
                                                                "stage2": {}, "wall_s": 0.0}))
    monkeypatch.setattr(uniaxial, "uniaxial", rec("uniaxial", {}))
    monkeypatch.setattr(healing, "self_healing", rec("heal", {"efficiency": [], "unhealed": {"peak_sigma0": 0},
                                                             "strong": {"peak_sigma0": 0}}))
    monkeypatch.setattr(swelling, "swelling", rec("swelling", {}))
    monkeypatch.setattr(paper, "paper", rec("paper", {"report": "r"}))
    monkeypatch.setattr(demo, "demo", rec("demo", {}))
    o = str(tmp_path / "o")
    assert main(["prepare", "--quick", "--quiet", "--out", o, "--n", "1", "--width", "0", "--kc", "0",
                 "--prep-mu", "-1", "--relax-mu", "0", "--seed", "0", "--threads", "4096",
                 "--track-losses"]) == 0
    k = calls["prepare"][1]
    assert k["track_losses"] is True
    assert k["n"] == 1 and k["width"] == 0 and k["prep_mu"] is None and k["relax_mu"] == 0 and k["seed"] == 0
    assert main(["uniaxial", "--quick", "--quiet", "--out", o, "--sample", "S", "--mode", "tension",
                 "--save-at", "0.01,-0.04", "--eps-max", "-0.04", "--rate", "1e-3"]) == 0
    assert calls["uniaxial"][1]["save_at"] == [0.01, -0.04]
    assert calls["uniaxial"][1]["lateral_gain"] == 30.0  # uniaxial.LATERAL_GAIN
    assert main(["uniaxial", "--quick", "--quiet", "--out", o, "--sample", "S", "--lateral-gain", "1"]) == 0
    assert calls["uniaxial"][1]["lateral_gain"] == 1.0
    assert main(["heal", "--quiet", "--out", o, "--sample", "S", "--strains", "", "--e-values", "0.5,1",
                 "--fraction", "1", "--where", "near_tensile_limit", "--scheduler", "tcp://127.0.0.1:8786",
                 "--workers", "1", "--kc-heal", "0", "--track-losses"]) == 0
    k = calls["heal"][1]
    assert k["track_losses"] is True and k["lateral_gain"] == uniaxial.LATERAL_GAIN
    assert k["strains"] == [] and k["e_values"] == [0.5, 1.0] and k["scheduler"] == "tcp://127.0.0.1:8786"
    assert main(["heal", "--quiet", "--out", o, "--sample", "S", "--mode", "compression", "--scheduler",
                 "local"]) == 0
    assert calls["heal"][1]["strains"] is None and calls["heal"][1]["scheduler"] is None
    assert main(["swelling", "--quick", "--quiet", "--out", o, "--mu", "0", "--mu-r", "0", "--g-r", "1"]) == 0
    assert calls["swelling"][1] == dict(progress=False, resume=True, threads=1, mu=0.0, mu_r=0.0, g_r=1.0)
    assert main(["paper", "--quick", "--quiet", "--out", o, "--parts", "fig2 fig3", "--scheduler", "sync"]) == 0
    assert calls["paper"][1]["parts"] == ("fig2", "fig3") and calls["paper"][1]["scheduler"] == "sync"
    assert main(["demo", "--quiet", "--out", o]) == 0
    assert calls["demo"][1]["resume"] is True
    assert capsys.readouterr().err == ""


def _sections(text: str):
    out = {}
    parts = re.split(r"^### ", text, flags=re.M)
    for p in parts[1:]:
        head, _, body = p.partition("\n")
        m = re.match(r"`sinterdem (\w+)`", head)
        if m:
            out[m.group(1)] = body.split("\n## ")[0]
        elif head.startswith("Options of every protocol command"):
            out["*"] = body.split("\n## ")[0]
    return out


def test_every_protocol_option_is_documented():
    """Each option of each protocol command appears in docs/protocols.md, in the command's own
    section ("### `sinterdem CMD`") or in "Options of every protocol command"."""
    doc = (ROOT / "docs" / "protocols.md").read_text()
    sec = _sections(doc)
    assert set(COMMANDS) | {"*"} <= set(sec), sorted(sec)
    _, sub = _parser()
    missing = []
    for cmd in COMMANDS:
        p = sub.choices[cmd]
        for action in p._actions:
            for opt in action.option_strings:
                if opt in ("-h", "--help"):
                    continue
                if f"`{opt}" not in sec[cmd] and f"`{opt}" not in sec["*"]:
                    missing.append(f"{cmd} {opt}")
    assert not missing, f"undocumented in docs/protocols.md: {missing}"
    # and each option a section's table documents exists (a review found `paper --track-losses`,
    # heal's row copied into paper's table)
    absent = []
    for cmd in COMMANDS:
        have = set(sub.choices[cmd]._option_string_actions)
        for opt in re.findall(r"^\| `(--[\w-]+)", sec[cmd], flags=re.M):
            if opt not in have:
                absent.append(f"{cmd} {opt}")
    assert not absent, f"documented in docs/protocols.md but not an option: {absent}"
    # the command-line summary points there
    assert "protocols.md#command-line-options" in (ROOT / "docs" / "cli.md").read_text()


@pytest.mark.parametrize("scheduler", ["local", "tcp://127.0.0.1:8786"])
def test_a_dask_scheduler_without_distributed_is_refused_before_running(scheduler, tmp_path, monkeypatch, capsys):
    """`heal --scheduler local` without Dask distributed computed the unhealed branch first and
    failed after it; now it is refused with the install hint before anything runs."""
    import sys

    monkeypatch.setitem(sys.modules, "distributed", None)  # import distributed -> ModuleNotFoundError
    monkeypatch.chdir(tmp_path)
    out = tmp_path / "out"
    rc = main(["heal", "--quick", "--sample", "S", "--scheduler", scheduler, "--out", str(out)])
    line = _error_line(capsys)
    assert rc == 2 and "needs Dask distributed" in line and "sinterdem[sweep]" in line, line
    assert not out.exists()


@pytest.mark.parametrize("command", COMMANDS)
def test_a_second_command_into_a_busy_folder_is_refused(command, monkeypatch, tmp_path, capsys):
    """Two commands into one folder (a resubmitted batch job) would write the same files at
    once: the second is refused, naming the holder, and touches nothing; a command that stops
    on its input leaves no folder it made."""
    import fcntl

    from sinterdem.config import LOCK
    from sinterdem.protocols import demo, healing, paper, preparation, swelling, uniaxial

    ran = []

    def fake(*a, **k):
        ran.append(command)
        raise ParameterError("parameter 'x' = 1 is invalid: allowed 2")

    monkeypatch.setattr(uniaxial, "check_sample", lambda path, name="prepared": None)
    for mod, name in ((preparation, "prepare"), (uniaxial, "uniaxial"), (healing, "self_healing"),
                      (swelling, "swelling"), (paper, "paper"), (demo, "demo")):
        monkeypatch.setattr(mod, name, fake)
    argv = [command, "--quiet"] + REQUIRED.get(command, [])
    fresh = tmp_path / "fresh"
    assert main(argv + ["--out", str(fresh)]) == 2 and ran == [command]
    assert "parameter 'x'" in _error_line(capsys)
    assert not fresh.exists()  # made for the command, left empty: removed
    busy = tmp_path / "busy"
    busy.mkdir()
    (busy / "done.json").write_text("{}")
    with open(busy / LOCK, "a+") as held:
        fcntl.flock(held, fcntl.LOCK_EX | fcntl.LOCK_NB)
        held.write("pid 999\n")
        held.flush()
        assert main(argv + ["--out", str(busy)]) == 2
        line = _error_line(capsys)
    assert ran == [command]  # the protocol never started
    assert f"sinterdem {command}: {busy.resolve()} is in use by another run (pid 999)" in line, line
    assert sorted(f.name for f in busy.iterdir()) == sorted([LOCK, "done.json"])
    assert (busy / "done.json").read_text() == "{}"


def test_folders_made_for_a_refused_command_go_and_a_lockless_file_system_is_named(monkeypatch, tmp_path,
                                                                                  capsys):
    import errno
    import fcntl

    from sinterdem.protocols import preparation

    def refuse(*a, **k):
        raise ParameterError("parameter 'n' = 0 is invalid: allowed >= 1")

    monkeypatch.setattr(preparation, "prepare", refuse)
    assert main(["prepare", "--quiet", "--out", str(tmp_path / "nest" / "a" / "b")]) == 2
    capsys.readouterr()
    assert list(tmp_path.iterdir()) == []  # every folder made for it, not only the leaf

    def no_flock(f, op):
        raise OSError(errno.EOPNOTSUPP, "Operation not supported")

    monkeypatch.setattr(fcntl, "flock", no_flock)
    assert main(["prepare", "--quiet", "--out", str(tmp_path / "pfs")]) == 2
    line = _error_line(capsys)
    assert "this file system does not support flock" in line and "in use" not in line, line
    assert list(tmp_path.iterdir()) == []
