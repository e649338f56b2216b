"""Instructions per particle-step of the time loop: sinterdem against LAMMPS, counted by valgrind.

    python benchmarks/instructions.py [--tile 1] [--steps 200] [--contact linear|luding]
                                      [--peer lammps-hooke-history|none] [--json FILE]

Wall times on a shared machine varied 1.5-2x between runs; instruction counts do not. Each code
runs twice under `valgrind --tool=cachegrind --cache-sim=no` (Debian: `apt-get install
valgrind`), for S and 2 S steps, and the difference of the two counts divided by S x N
particle-steps is the time loop's own cost: set-up, start-up and the interpreter cancel.

Under valgrind the CPU offers at most AVX2 (no AVX-512), so sinterdem's counts are those of its
AVX2 code. An instruction count is work, not time: a vector instruction does four pairs' work,
and how many instructions a core retires per cycle differs between the codes (compare.py
measures the time).
"""
from __future__ import annotations

import argparse
import json
import re
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
import peers  # noqa: E402

_REFS = re.compile(r"I\s+refs:\s+([\d,]+)")


def count(cmd, workdir):
    """Instructions valgrind counted for one run of cmd (the whole process)."""
    vg = ["valgrind", "--tool=cachegrind", "--cache-sim=no",
          f"--cachegrind-out-file={workdir}/cachegrind.out.%p"]
    r = subprocess.run(vg + cmd, capture_output=True, text=True, cwd=workdir, env=peers._env("lammps"))
    m = _REFS.search(r.stderr)
    if r.returncode != 0 or m is None:
        raise RuntimeError(f"{' '.join(cmd[:3])} ...: exit {r.returncode}\n{r.stderr[-2000:]}")
    return int(m.group(1).replace(",", ""))


def sinterdem_cmd(tile, steps, contact):
    return [sys.executable, str(HERE / "dense_periodic.py"), "--tile", str(tile), "--steps", str(steps),
            "--threads", "1", "--contact", contact]


def lammps_cmd(name, tile, steps, wd):
    ok, exe = peers._probe(peers.PEERS[name]["kind"])
    if not ok:
        raise RuntimeError(exe)
    pos, rad, vel, box = peers.problem_state(tile)
    files = {"data": wd / f"data_tile{tile}.lmp"}
    peers.write_lammps_data(files["data"], pos, rad, vel, box)
    return peers._command(name, exe, wd, steps, 1, peers.DEFAULT_SKIN, files), len(rad)


def per_particle_step(make, steps, n, wd):
    once, twice = count(make(steps), wd), count(make(2 * steps), wd)
    return (twice - once) / (n * steps), once, twice


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--tile", type=int, default=1)
    ap.add_argument("--steps", type=int, default=200, help="S: the runs take S and 2 S steps")
    ap.add_argument("--contact", choices=["linear", "luding"], default="linear")
    ap.add_argument("--peer", default="lammps-hooke-history",
                    help="a LAMMPS peer of peers.PEERS, or 'none'")
    ap.add_argument("--json", type=Path, default=None, help="append the result (one JSON line) here")
    a = ap.parse_args(argv)
    if shutil.which("valgrind") is None:
        sys.exit("instructions.py needs valgrind on PATH (Debian: apt-get install valgrind)")
    n = 1728 * a.tile**3
    rows = {}
    with tempfile.TemporaryDirectory(prefix="sinterdem-instr-") as tmp:
        wd = Path(tmp)
        rows[f"sinterdem {a.contact}"] = per_particle_step(
            lambda s: sinterdem_cmd(a.tile, s, a.contact), a.steps, n, wd)
        if a.peer != "none":
            name = a.peer
            rows[peers.PEERS[name]["code"] + " " + (peers.PEERS[name].get("variant") or "")] = \
                per_particle_step(lambda s: lammps_cmd(name, a.tile, s, wd)[0], a.steps, n, wd)
    print(f"| code | instructions per particle-step | ({n} particles, runs of {a.steps} and {2 * a.steps} steps) |")
    print("|---|---:|---|")
    for code, (ips, once, twice) in rows.items():
        print(f"| {code} | {ips:.0f} | {once:,} and {twice:,} in all |")
    out = {"tile": a.tile, "particles": n, "steps": a.steps, "contact": a.contact,
           "instructions_per_particle_step": {k: v[0] for k, v in rows.items()}}
    if a.json:
        with open(a.json, "a") as f:
            f.write(json.dumps(out) + "\n")
    return out


if __name__ == "__main__":
    main()
