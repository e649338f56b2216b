"""Shared test helpers."""
import importlib
import importlib.util
import sys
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


@pytest.fixture(scope="module")
def compare():
    return load_benchmark("compare")


@pytest.fixture(scope="module")
def ab():
    return load_benchmark("ab")
