"""Side-by-side throughput: sinterdem and its peers on the dense-periodic problem, in one run.

    python benchmarks/compare.py --tiles 1 2 4 --steps 10000 --threads 1 2 [--peers all|none|a,b]

Runs each case as its own process, one at a time, and prints a markdown table (and the raw JSON
lines to --json). sinterdem's figure is its run loop alone; the peers' is their own loop timer
(set-up excluded on both sides). Quote medians of repeats on a busy machine (--repeat).

Repeats run in rounds: every case of a size and thread count once, then every case again, so
that a busy spell of the host slows all codes alike rather than the repeats of one. Besides the
ratio of the medians, the table gives the median of the rounds' own ratios against LAMMPS
gran/hooke/history ("paired"): each of those compares two runs minutes apart, not a quiet
minute with a busy one.
"""
from __future__ import annotations

import argparse
import datetime
import json
import os
import platform
import statistics
import subprocess
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
import peers  # noqa: E402


def ours(tile, steps, threads, contact):
    cmd = [sys.executable, str(HERE / "dense_periodic.py"), "--tile", str(tile), "--steps", str(steps),
           "--threads", str(threads), "--contact", contact]
    out = subprocess.run(cmd, capture_output=True, text=True, check=True).stdout.strip().splitlines()[-1]
    d = json.loads(out)
    return {"code": f"sinterdem {contact}", "particles": d["particles"], "ranks": threads,
            "ns": d["ns_per_particle_step"], "ns_cpu": d["ns_per_particle_step_cpu"],
            "contacts_end": d["contacts_end"], "peak_rss_mb": d["peak_rss_mb"], "raw": d}


def peer(name, tile, steps, ranks):
    r = peers.run_peer(name, tile, steps, ranks=ranks)
    if not r.get("ok"):
        return {"code": name, "particles": r.get("particles"), "ranks": ranks, "ns": None, "error": r.get("error"), "raw": r}
    ns = r.get("ns_per_particle_step_loop") or r.get("ns_per_particle_step_net") or r["ns_per_particle_step"]
    return {"code": name, "particles": r["particles"], "ranks": ranks, "ns": ns,
            "ns_cpu": r.get("ns_per_particle_step_cpu_net"), "contacts_end": r.get("contacts_end"), "raw": r}


REFERENCE = "lammps-hooke-history"


def run_rounds(cases, repeat):
    """Runs every case once per round, `repeat` rounds, and returns one row per case: the last
    run's fields, `ns` the median over the runs that gave a time, `rounds` every run's time (None
    where it failed), and `ratio_paired` the median over the rounds of the reference's time over
    this case's in the same round (where both gave one)."""
    runs = [[] for _ in cases]
    for _ in range(repeat):
        for k, case in enumerate(cases):
            runs[k].append(case())
    ref = next((k for k, reps in enumerate(runs) if reps and reps[-1].get("code") == REFERENCE), None)
    rows = []
    for reps in runs:
        r = dict(reps[-1])
        times = [x.get("ns") or None for x in reps]
        good = [x for x in times if x]
        if good:
            r["ns"] = statistics.median(good)
        r["rounds"] = times
        if ref is not None:
            pairs = [(a.get("ns"), b) for a, b in zip(runs[ref], times)]
            ratios = [a / b for a, b in pairs if a and b]
            if ratios:
                r["ratio_paired"] = statistics.median(ratios)
        rows.append(r)
    return rows


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--tiles", type=int, nargs="+", default=[1, 2, 4])
    ap.add_argument("--steps", type=int, default=10000)
    ap.add_argument("--max-particle-steps", type=float, default=None,
                    help="cap steps so that particles x steps stays below this (large tiles)")
    ap.add_argument("--threads", type=int, nargs="+", default=[1, 2])
    ap.add_argument("--peers", default="lammps-hooke-history,lammps-granular,liggghts",
                    help="comma list, 'all' (yade too) or 'none'")
    ap.add_argument("--repeat", type=int, default=1, help="repeats per case; the median is reported")
    ap.add_argument("--json", type=Path, default=None, help="append raw results (JSON lines) here")
    a = ap.parse_args(argv)
    names = [] if a.peers == "none" else (list(peers.PEERS) if a.peers == "all" else a.peers.split(","))
    rows = []
    for tile in a.tiles:
        steps = a.steps
        if a.max_particle_steps:
            steps = max(100, min(steps, int(a.max_particle_steps / (1728 * tile**3))))
        for t in a.threads:
            cases = [lambda c=c: ours(tile, steps, t, c) for c in ("linear", "luding")]
            cases += [lambda n=n: peer(n, tile, steps, t) for n in names if not (n == "yade" and t > 1)]
            for r in run_rounds(cases, a.repeat):
                r["tile"] = tile
                r["steps"] = steps
                rows.append(r)
                print(json.dumps({k: v for k, v in r.items() if k not in ("raw", "rounds")}),
                      file=sys.stderr, flush=True)
                if a.json:
                    with open(a.json, "a") as f:
                        f.write(json.dumps(r) + "\n")
    host = f"{platform.node()} ({os.cpu_count()} cores, {platform.processor() or platform.machine()})"
    print(f"\n{datetime.date.today()} on {host}; command: python benchmarks/compare.py "
          + " ".join(argv if argv is not None else sys.argv[1:]))
    print("\n| particles | steps | threads/ranks | code | ns per particle-step (wall) | CPU ns per particle-step | LAMMPS hooke/history wall / this | paired | contacts at end |")
    print("|---:|---:|---:|---|---:|---:|---:|---:|---:|")
    for tile in a.tiles:
        for t in a.threads:
            grp = [r for r in rows if r["tile"] == tile and r["ranks"] == t]
            ref = next((r["ns"] for r in grp if r["code"] == REFERENCE and r.get("ns")), None)
            for r in grp:
                ns = f"{r['ns']:.1f}" if r.get("ns") else f"failed: {r.get('error')}"
                ratio = f"{ref / r['ns']:.2f}x" if (ref and r.get("ns")) else ""
                cpu = f"{r['ns_cpu']:.1f}" if r.get("ns_cpu") else ""
                paired = f"{r['ratio_paired']:.2f}x" if r.get("ratio_paired") else ""
                print(f"| {r['particles']} | {r['steps']} | {t} | {r['code']} | {ns} | {cpu} | {ratio} | {paired} "
                      f"| {r.get('contacts_end', '')} |")


if __name__ == "__main__":
    main()
