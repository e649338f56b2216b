"""Alternating A/B timing of two or more commands on a noisy machine.

    python benchmarks/ab.py --rounds 10 \\
        base="target/release/examples/dense tests/data/pack_1728.txt 2 1000 linear 1" \\
        avx2="env SINTERDEM_SIMD=avx2 target/release/examples/dense tests/data/pack_1728.txt 2 1000 linear 1"

Each round runs every command once, in the order given, so a busy spell of a shared host
slows the commands of one round alike. For each command it prints the CPU time of the
process (user + system: on a busy host wall time varies more) as min / lower quartile /
median, and, for every command after the first, the paired ratio: the median over rounds of
that round's CPU-time ratio to the first command, with its quartiles and in how many rounds it
was faster. If a command prints `ns/particle-step=` (as `examples/dense` does) that figure is
summarised too, and if it prints `ke=`, the script says whether every run of every command
printed the same value (probes that must not change the physics).

The method of the probes in BENCHMARKS.md; it needs nothing beyond the standard library.
"""

import argparse
import re
import resource
import shlex
import statistics
import subprocess
import sys


def quartiles(xs):
    """(lower quartile, median, upper quartile) of xs, by the same rule as the tables."""
    s = sorted(xs)
    n = len(s)
    return s[n // 4], statistics.median(s), s[(3 * n) // 4]


def run_once(argv):
    """CPU seconds of one run of argv, and its standard output."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    try:
        out = subprocess.run(argv, capture_output=True, text=True)
    except OSError as e:
        sys.exit(f"ab.py: cannot run {shlex.join(argv)}: {e}")
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    if out.returncode != 0:
        sys.exit(f"ab.py: {shlex.join(argv)} failed (exit {out.returncode}):\n{out.stderr}")
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return cpu, out.stdout


def parse_variant(text):
    label, sep, command = text.partition("=")
    if not sep or not label or not command.strip():
        raise argparse.ArgumentTypeError(f"expected LABEL=COMMAND, got {text!r}")
    return label, shlex.split(command)


def summarise(labels, cpu, ns, ke):
    """The report's lines (a list of str) from per-label lists of CPU seconds, ns and ke."""
    lines = []
    for lab in labels:
        lo, med, _ = quartiles(cpu[lab])
        line = f"{lab:>10}  cpu ms min {min(cpu[lab]) * 1e3:.0f} q1 {lo * 1e3:.0f} med {med * 1e3:.0f}"
        if ns[lab]:
            nlo, nmed, _ = quartiles(ns[lab])
            line += f"  | ns/particle-step min {min(ns[lab]):.1f} q1 {nlo:.1f} med {nmed:.1f}"
        lines.append(line)
    ref = labels[0]
    for lab in labels[1:]:
        ratios = [a / b for a, b in zip(cpu[lab], cpu[ref])]
        lo, med, hi = quartiles(ratios)
        faster = sum(r < 1.0 for r in ratios)
        lines.append(
            f"{lab:>10}  paired CPU-time ratio to {ref}: median {med:.3f} "
            f"(quartiles {lo:.3f}-{hi:.3f}), faster in {faster} of {len(ratios)} rounds"
        )
    values = {v for lab in labels for v in ke[lab]}
    if values:
        same = "the same" if len(values) == 1 else "DIFFERENT"
        lines.append(f"kinetic energies: {same} in every run ({', '.join(sorted(values))})")
    return lines


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--rounds", type=int, default=10, help="rounds of runs (default 10)")
    ap.add_argument("variants", nargs="+", type=parse_variant, metavar="LABEL=COMMAND")
    a = ap.parse_args(argv)
    if a.rounds < 1:
        ap.error("--rounds must be at least 1")
    labels = [lab for lab, _ in a.variants]
    if len(set(labels)) != len(labels):
        ap.error("labels must differ")
    cpu = {lab: [] for lab in labels}
    ns = {lab: [] for lab in labels}
    ke = {lab: [] for lab in labels}
    for r in range(a.rounds):
        for lab, cmd in a.variants:
            t, out = run_once(cmd)
            cpu[lab].append(t)
            m = re.search(r"ns/particle-step=([0-9.eE+-]+)", out)
            if m:
                ns[lab].append(float(m.group(1)))
            m = re.search(r"\bke=(\S+)", out)
            if m:
                ke[lab].append(m.group(1))
        print(f"round {r + 1} of {a.rounds} done", file=sys.stderr)
    print("\n".join(summarise(labels, cpu, ns, ke)))


if __name__ == "__main__":
    main()
