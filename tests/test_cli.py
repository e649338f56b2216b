"""The `sinterdem` command line: exit codes and messages."""
import json
import subprocess
import sys
import types
from pathlib import Path

import pytest

import sinterdem
from sinterdem import cli
from sinterdem.config import schema_markdown
from sinterdem.runner import Interrupted

ROOT = Path(__file__).resolve().parents[1]

CASE = """
seed = 2
dt_factor = 0.02

[box]
lo = [0.0, 0.0, 0.0]
hi = [5e-5, 5e-5, 5e-5]

[[species]]
name = "grain"
material = { ratios = { k2 = 5e4, k1_k2 = 0.5, gamma_n = 5e-6, gb_gn = 4.0 } }

[packing]
kind = "random_loose"
count = 40
radii = { distribution = "monodisperse", radius = 5e-6 }
velocity_std = 0.1

[[stage]]
name = "one"
steps = 500

[[stage]]
name = "two"
max_steps = 400
stop = { quantity = "kinetic_energy", below = 0.0, check_every = 100 }

[output]
thermo = 100
"""


@pytest.fixture
def case(tmp_path):
    p = tmp_path / "case.toml"
    p.write_text(CASE)
    return p


def run(capsys, *argv):
    rc = cli.main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return rc, out, err


def test_version_and_help(capsys):
    rc, out, _ = run(capsys, "--version")
    assert rc == 0 and out.strip() == f"sinterdem {sinterdem.__version__}"
    rc, out, _ = run(capsys, "--help")
    assert rc == 0 and "validate" in out and "contact-figures" in out and "sweep" in out
    rc, _, err = run(capsys)
    assert rc == 2 and "usage" in err
    rc, _, err = run(capsys, "frobnicate")
    assert rc == 2 and "invalid choice" in err


def test_validate(capsys, case, tmp_path):
    rc, out, _ = run(capsys, "validate", case)
    assert rc == 0 and "OK" in out and "2 stage(s)" in out
    bad = tmp_path / "bad.toml"
    bad.write_text(CASE.replace("count = 40", "cout = 40"))
    rc, out, err = run(capsys, "validate", bad)
    assert rc == 2 and out == ""
    assert err.startswith(f"sinterdem: error: {bad}: ") and "packing.cout: unknown key; did you mean 'count'?" in err
    assert "Traceback" not in err
    rc, _, err = run(capsys, "validate", tmp_path / "missing.toml")
    assert rc == 2 and "cannot read" in err
    rc, _, err = run(capsys, "validate", ROOT / "examples" / "sweep_demo.toml")
    assert rc == 2 and "sinterdem sweep" in err


def test_run_resume_and_no_resume(capsys, case, tmp_path):
    out_dir = tmp_path / "out"
    rc, out, err = run(capsys, "run", case, "--out", out_dir, "--threads", "2")
    assert rc == 0, err
    assert "case: 2 stage(s), 900 steps" in out and "volume fraction" in out
    assert "warning: stage 'two' used its whole step budget" in err  # E_kin never reaches 0
    s = json.loads((out_dir / "summary.json").read_text())
    assert s["steps"] == 900 and s["stages"][1]["met"] is False
    rc, out, err = run(capsys, "run", case, "--out", out_dir, "--quiet")
    assert rc == 0 and out == ""
    rc, out, err = run(capsys, "run", case, "--out", out_dir, "--quiet", "--no-resume")
    assert rc == 0 and json.loads((out_dir / "summary.json").read_text())["steps"] == 900
    case.write_text(CASE.replace("steps = 500", "steps = 600"))
    rc, _, err = run(capsys, "run", case, "--out", out_dir, "-q")
    assert rc == 2 and "different configuration (changed: stage[0].steps)" in err and "--no-resume" in err


def test_no_resume_clears_the_stage_restarts_of_the_run_before(capsys, case, tmp_path):
    """A review: --no-resume removed <k>_<stage>.restart by the new config's stage names, so a
    renamed stage left the earlier run's restart behind, easy to take for the new run's."""
    out_dir = tmp_path / "out"
    assert run(capsys, "run", case, "--out", out_dir, "-q")[0] == 0
    before = sorted(p.name for p in out_dir.glob("[0-9]*_*.restart"))
    assert before, list(out_dir.iterdir())
    case.write_text(CASE.replace('name = "one"', 'name = "uno"'))
    assert run(capsys, "run", case, "--out", out_dir, "-q", "--no-resume")[0] == 0
    after = sorted(p.name for p in out_dir.glob("[0-9]*_*.restart"))
    assert "1_one.restart" in before and "1_one.restart" not in after and "1_uno.restart" in after, after


def test_run_time_step_error(capsys, case, tmp_path):
    case.write_text(CASE.replace("dt_factor = 0.02", "dt = 1e-7"))
    rc, _, err = run(capsys, "run", case, "--out", tmp_path / "o", "-q")
    assert rc == 2 and "sinterdem: error:" in err and "dt = 1e-7" in err and "t_c" in err and "Traceback" not in err


def test_interrupted_exit_130(capsys, case, monkeypatch):
    def interrupted(*a, **k):
        raise Interrupted("stage 'one' interrupted at step 10 (SIGTERM); restart written to r.restart",
                          restart="r.restart")

    monkeypatch.setattr("sinterdem.config.run_case", interrupted)
    rc, _, err = run(capsys, "run", case)
    assert rc == 130 and "interrupted at step 10" in err and "resumes from r.restart" in err

    def ctrl_c(*a, **k):
        raise KeyboardInterrupt

    monkeypatch.setattr("sinterdem.config.run_case", ctrl_c)
    rc, _, err = run(capsys, "run", case)
    assert rc == 130 and "interrupted" in err


def test_schema(capsys):
    rc, out, _ = run(capsys, "schema")
    assert rc == 0 and out == schema_markdown()


def test_contact_figures_and_plot(capsys, case, tmp_path):
    rc, out, err = run(capsys, "contact-figures", "--out", tmp_path / "figs")
    assert rc == 0, err
    for f in ("force_overlap.png", "healing_potential.png"):
        assert (tmp_path / "figs" / f).stat().st_size > 1000
    rc, _, err = run(capsys, "contact-figures", "--out", tmp_path / "f2", "--config", case, "--species", "grain")
    assert rc == 0, err
    rc, _, err = run(capsys, "contact-figures", "--out", tmp_path / "f3", "--config", case, "--species", "sand")
    assert rc == 2 and "not a species" in err
    assert run(capsys, "run", case, "--out", tmp_path / "o", "-q")[0] == 0
    csv = tmp_path / "o" / "thermo.csv"
    rc, out, err = run(capsys, "plot", csv, "--x", "time", "--y", "sigma_zz", "pressure", "--out", tmp_path / "p.png")
    assert rc == 0 and (tmp_path / "p.png").stat().st_size > 1000, err
    rc, _, err = run(capsys, "plot", csv, "--x", "tme", "--y", "pressure", "--out", tmp_path / "q.png")
    assert rc == 2 and "column 'tme'" in err and "did you mean 'time'" in err
    rc, _, err = run(capsys, "plot", tmp_path / "none.csv", "--x", "t", "--y", "p", "--out", tmp_path / "q.png")
    assert rc == 2 and err.startswith("sinterdem: error:")
    rc, _, err = run(capsys, "plot", csv, "--x", "time", "--out", tmp_path / "q.png")
    assert rc == 2 and "--y" in err


def test_sweep_delegates_with_run_case_as_runner(capsys, tmp_path):
    import tomllib

    base = tomllib.loads(CASE)
    spec = {"base": base, "sweep": {"seed": 5, "axis": [{"key": "packing.count", "values": [20, 30]}]}}
    from sinterdem.sweep import dumps_toml

    p = tmp_path / "sweep.toml"
    p.write_text(dumps_toml(spec))
    rc, out, err = run(capsys, "sweep", p, "--out", tmp_path / "sw", "--scheduler", "sync", "--quiet")
    assert rc == 0, err
    table = (tmp_path / "sw" / "results.csv").read_text()
    assert "volume_fraction" in table and table.count("\n") == 3
    rc, out, _ = run(capsys, "sweep", "--help")
    assert rc == 0 and "sinterdem sweep" in out


def test_protocol_commands_are_optional(capsys, monkeypatch):
    def add_commands(sub):
        p = sub.add_parser("demo", help="a fake protocol")
        p.add_argument("--n", type=int, default=1)
        p.set_defaults(func=lambda args: 7 if args.n == 3 else 0)

    fake = types.ModuleType("sinterdem.protocols.cli")
    fake.add_commands = add_commands
    monkeypatch.setitem(sys.modules, "sinterdem.protocols.cli", fake)
    try:  # the real package, if there, may have imported its own cli already
        import sinterdem.protocols as protocols

        monkeypatch.setattr(protocols, "cli", fake, raising=False)
    except Exception:  # noqa: BLE001 - not there or broken: the fake module alone is used
        pass
    rc, _, _ = run(capsys, "demo", "--n", "3")
    assert rc == 7

    def broken(sub):
        raise RuntimeError("boom")

    fake.add_commands = broken
    rc, _, err = run(capsys, "demo")
    assert rc == 2 and "'demo' command is unavailable" in err and "boom" in err
    rc, out, _ = run(capsys, "schema")  # other commands still work
    assert rc == 0


def test_console_script_subprocess(case, tmp_path):
    p = subprocess.run([sys.executable, "-m", "sinterdem.cli", "validate", str(case)], capture_output=True, text=True)
    assert p.returncode == 0 and "OK" in p.stdout
    p = subprocess.run([sys.executable, "-m", "sinterdem.cli", "validate", str(tmp_path / "x.toml")],
                       capture_output=True, text=True)
    assert p.returncode == 2 and p.stderr.startswith("sinterdem: error:") and "Traceback" not in p.stderr


def test_ctrl_c_while_the_package_loads_is_one_line_and_status_130(case):
    """`import sinterdem.cli` loads neither numpy nor the core (the package imports them on
    first use), so a Ctrl-C while a command imports them reaches main's handler: no traceback."""
    code = (
        "import builtins, sys\n"
        "real = builtins.__import__\n"
        "def imp(name, *a, **k):\n"
        "    if name == 'numpy':\n"
        "        raise KeyboardInterrupt\n"
        "    return real(name, *a, **k)\n"
        "from sinterdem.cli import main\n"
        "assert 'numpy' not in sys.modules and 'sinterdem._core' not in sys.modules\n"
        "builtins.__import__ = imp\n"
        f"sys.exit(main(['validate', {str(case)!r}]))\n"
    )
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert p.returncode == 130, p.stderr
    assert p.stderr.strip() == "sinterdem: interrupted" and "Traceback" not in p.stderr


def test_the_lazy_package_still_has_every_submodule_and_name():
    code = ("import sinterdem as sd\n"
            "assert callable(sd.io.write_particles) and sd._core.__version__ == sd.__version__\n"
            "assert sd.simulation.Simulation is sd.Simulation and sd.protocols and sd.contact\n"
            "ns = {}\n"
            "exec('from sinterdem import *', ns)\n"
            "assert set(sd.__all__) <= set(ns) and 'remove_particles' in dir(sd.Simulation)\n"
            "try:\n"
            "    sd.no_such_thing\n"
            "except AttributeError as e:\n"
            "    assert 'no_such_thing' in str(e)\n"
            "else:\n"
            "    raise SystemExit('no AttributeError')\n")
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert p.returncode == 0, p.stderr


def test_option_and_stage_errors_name_what_the_user_wrote(capsys, case, tmp_path):
    """A review found 'parameter threads', 'parameter r1' and a stage's 'strain_rate[0]'
    with no file or stage: each now names the option or the config's stage."""
    rc, _, err = run(capsys, "run", case, "--out", tmp_path / "o", "--threads", "0")
    assert rc == 2 and "--threads = 0 is invalid: allowed an integer 1-" in err
    assert not (tmp_path / "o").exists()
    rc, _, err = run(capsys, "contact-figures", "--out", tmp_path / "f", "--radius", "-1")
    assert rc == 2 and "--radius = -1.0 is invalid" in err
    bad = tmp_path / "rate.toml"
    bad.write_text(CASE.replace("[box]", "[box]\nperiodic = true").replace(
        'name = "two"', 'name = "two"\nstrain_rate = [-1e12, 0.0, 0.0]'))
    rc, _, err = run(capsys, "run", bad, "--out", tmp_path / "r")
    assert rc == 2 and f"{bad}: stage[1] ('two'): parameter 'strain_rate[0]'" in err, err
