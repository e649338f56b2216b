"""Shared test helpers."""
import importlib
import importlib.util
import os
import subprocess
import sys
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def load_benchmark(name):
    """benchmarks/<name>.py as a module (the benchmark scripts are not a package)."""
    spec = importlib.util.spec_from_file_location(name, ROOT / "benchmarks" / f"{name}.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def load_io(name):
    """sinterdem.io.<name>, with sinterdem/io loaded by path as a package of its own, so the
    writers' tests run whether or not the compiled package is built (io needs only numpy)."""
    pkg = "_sinterdem_io"
    if pkg not in sys.modules:
        io_dir = ROOT / "python" / "sinterdem" / "io"
        spec = importlib.util.spec_from_file_location(pkg, io_dir / "__init__.py",
                                                      submodule_search_locations=[str(io_dir)])
        mod = importlib.util.module_from_spec(spec)
        sys.modules[pkg] = mod
        spec.loader.exec_module(mod)
    return importlib.import_module(f"{pkg}.{name}")


def kill_and_rerun(case, run, rows, fraction, stage):
    """Runs `sinterdem run case --out run`, SIGKILLs it once its thermo has `fraction` of the
    straight run's `rows` rows (inside `stage`, the caller's choice of fraction ensures), then
    reruns the same command, which resumes from the last restart; asserts both happened."""
    cmd = [sys.executable, "-m", "sinterdem.cli", "run", str(case), "--out", str(run), "--quiet"]
    p = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                         env=dict(os.environ, PYTHONUNBUFFERED="1"))
    t0 = time.monotonic()
    thermo = Path(run) / "thermo.csv"
    while p.poll() is None and time.monotonic() - t0 < 60:
        if thermo.exists() and thermo.read_text().count("\n") - 2 >= fraction * rows:
            break
        time.sleep(0.002)
    killed = p.poll() is None
    if killed:
        p.kill()
    p.communicate(timeout=60)
    assert killed, f"the run ended before it could be killed in its {stage} stage"
    p = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
    assert p.returncode == 0, p.stderr


@pytest.fixture(scope="module")
def compare():
    return load_benchmark("compare")


@pytest.fixture(scope="module")
def ab():
    return load_benchmark("ab")
