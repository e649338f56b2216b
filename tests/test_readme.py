"""The README's Python example runs as printed and shows what its comment says."""
import contextlib
import io
import os
import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_readme_example_runs_and_jams(tmp_path):
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    code = re.search(r"```python\n(.*?)```", text, re.S).group(1)
    out = io.StringIO()
    cwd = os.getcwd()
    os.chdir(tmp_path)  # it writes ts.csv and state.restart where it runs
    try:
        with contextlib.redirect_stdout(out):
            exec(compile(code, "README.md", "exec"), {})
    finally:
        os.chdir(cwd)
    phi, p, coord = out.getvalue().strip().split(" ", 2)
    # the comment on the print line: a jammed packing under pressure, no longer a gas
    assert 0.6 < float(phi) < 0.64 and float(p) > 1e11
    assert 5.0 < float(re.search(r"'C': ([0-9.]+)", coord).group(1)) < 5.5
    assert (tmp_path / "ts.csv").exists() and (tmp_path / "state.restart").exists()


def test_close_completes_the_writers_once(tmp_path):
    import sinterdem as sd
    from sinterdem.io import read_csv

    path = tmp_path / "ts.csv"
    with sd.Simulation(box=((0, 0, 0), (10, 10, 10)), dt=1e-3) as sim:
        sim.add_species("g", sd.Material(k1=1e4, k2=1e4, density=1.0))
        sim.add_particles([[2.0, 2.0, 2.0], [5.0, 5.0, 5.0]], [0.5, 0.5])
        sim.add_writer(sd.writers.Thermo(path, sim), sd.Periodic(10))
        sim.run(30)
    rows = read_csv(path)[0]["step"].tolist()
    assert rows == [10, 20, 30]
    sim.run(20)  # still usable; the closed writer is gone
    sim.close()
    assert read_csv(path)[0]["step"].tolist() == rows
