"""The A/B timing script's bookkeeping (benchmarks/ab.py): synthetic timings, and two tiny
commands run for real (nothing of sinterdem is timed here)."""
import shlex
import sys

import pytest


def test_paired_ratio_is_the_median_of_each_rounds_own_ratio(ab):
    # the host slows round 2 by 3x: the ratio of the medians would blur, the rounds' own don't
    cpu = {"base": [1.0, 3.0, 1.0, 1.0], "probe": [0.9, 2.7, 0.8, 1.1]}
    ns = {"base": [], "probe": []}
    ke = {"base": ["1.0e0"] * 4, "probe": ["1.0e0"] * 4}
    lines = ab.summarise(["base", "probe"], cpu, ns, ke)
    paired = next(l for l in lines if "paired" in l)
    # ratios 0.9, 0.9, 0.8, 1.1: median 0.9, quartiles (sorted[1], sorted[3]) 0.9 and 1.1
    assert "median 0.900" in paired and "quartiles 0.900-1.100" in paired
    assert "faster in 3 of 4 rounds" in paired
    assert lines[-1].startswith("kinetic energies: the same")


def test_different_kinetic_energies_are_reported(ab):
    cpu = {"a": [1.0], "b": [1.0]}
    lines = ab.summarise(["a", "b"], cpu, {"a": [], "b": []}, {"a": ["1"], "b": ["2"]})
    assert "DIFFERENT" in lines[-1]


def test_runs_alternate_and_parse_the_dense_examples_output(ab, capsys):
    def cmd(ns, ke):
        code = f"print('N=8 ns/particle-step={ns} ke={ke}')"
        return shlex.join([sys.executable, "-c", code])

    ab.main(["--rounds", "2", f"a={cmd(10.0, '4.2e-2')}", f"b={cmd(20.0, '4.2e-2')}"])
    out = capsys.readouterr().out
    assert "ns/particle-step min 10.0" in out and "ns/particle-step min 20.0" in out
    assert "faster in" in out and "kinetic energies: the same" in out


def test_bad_arguments_are_refused(ab):
    with pytest.raises(SystemExit):
        ab.main(["--rounds", "2", "no-command-here"])
    with pytest.raises(SystemExit):
        ab.main(["--rounds", "0", "a=true"])
    with pytest.raises(SystemExit, match="cannot run"):
        ab.main(["--rounds", "1", "a=/nonexistent/dense 1 2"])
    with pytest.raises(SystemExit, match="failed"):
        ab.main(["--rounds", "1", f"a={shlex.join([sys.executable, '-c', 'raise SystemExit(3)'])}"])
