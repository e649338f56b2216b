#!/usr/bin/env python3
"""Peer-code side of the sinterdem throughput benchmark ("dense-periodic" problem).

Runs the standard problem of ``shared/bench/README.md`` in established DEM codes
(LAMMPS, LIGGGHTS, YADE) so their cost per particle-step can be set beside
sinterdem's.  Module and script; only the standard library and numpy are used.

Problem: the periodic packing ``pack_1728.txt`` tiled k x k x k (k=1: 1728,
k=2: 13824, k=4: 110592 spheres), density 1, linear spring-dashpot contacts
(k_n = 1e4, gamma_n = 5, k_t = 0.2 k_n, mu = 0.5, gamma_t = 0.2 gamma_n; dashpots
in force/velocity units), no gravity, no rolling resistance, dt = 2e-4, initial
velocities Gaussian with std 0.01 per component (numpy ``default_rng(seed)``),
zero initial spin.

Peers (input files in ``benchmarks/peers/``):

``lammps-hooke-history``  LAMMPS ``pair gran/hooke/history``; its dashpots are
                          multiplied by the pair's effective mass, so
                          gamma_n = 5/0.263 = 19.0 (0.263 = mean effective mass
                          over the packing's contacts), gamma_t = 0.2 of that.
``lammps-granular``       LAMMPS ``pair granular hooke ... linear_history ...
                          damping velocity`` (maps the problem exactly).
``liggghts``              LIGGGHTS ``model hooke/stiffness absolute_damping on``,
                          ``newton off`` (maps exactly).
``yade``                  YADE ``ViscElMat`` (series combination, so twice the
                          contact values per material), integrator damping 0.
                          ``ranks`` means OpenMP threads (``yade -j``) here.

Timing: each run is one child process; wall time from ``time.perf_counter`` and
CPU time (user+sys of all waited-for descendants, MPI ranks included) from
``resource.getrusage(RUSAGE_CHILDREN)``.  Both include process start-up, input
reading and setup.  Unless ``warmup_steps=0`` a second, short run of
``warmup_steps`` steps is made and the difference is reported as
``*_net`` (start-up removed).  The codes' own loop timers are reported as
``loop_s`` / ``ns_per_particle_step_loop``.

Command line::

    python benchmarks/peers.py --tile 1 --steps 10000 --ranks 1 --code all

prints one JSON object per run, one per line.
"""
from __future__ import annotations

import argparse
import json
import math
import os
import re
import resource
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
PEER_DIR = HERE / "peers"


def _default_pack() -> Path:
    env = os.environ.get("SINTERDEM_BENCH_PACK")
    if env:
        return Path(env)
    for cand in (HERE.parent / "shared" / "bench" / "pack_1728.txt",
                 HERE.parent.parent / "shared" / "bench" / "pack_1728.txt",
                 HERE.parent / "tests" / "data" / "pack_1728.txt"):
        if cand.exists():
            return cand
    return HERE.parent / "shared" / "bench" / "pack_1728.txt"


# --- the standard problem --------------------------------------------------
PROBLEM = {
    "name": "dense-periodic",
    "density": 1.0,
    "k_n": 1.0e4,
    "gamma_n": 5.0,
    "k_t": 2.0e3,
    "gamma_t": 1.0,
    "mu": 0.5,
    "dt": 2.0e-4,
    "v_std": 0.01,
}
MEAN_EFFECTIVE_MASS = 0.263          # README value for pack_1728 contacts
DEFAULT_SEED = 20240611
DEFAULT_SKIN = 0.1                   # neighbour skin (LAMMPS/LIGGGHTS); YADE verletDist = skin/2
DEFAULT_WARMUP = 10

PEERS = {
    "lammps-hooke-history": {
        "code": "lammps", "variant": "pair gran/hooke/history (meff-scaled damping, gn=19.0 gt=3.8)",
        "template": "lammps_hooke_history.in", "kind": "lammps"},
    "lammps-granular": {
        "code": "lammps", "variant": "pair granular hooke + linear_history, damping velocity",
        "template": "lammps_granular.in", "kind": "lammps"},
    "liggghts": {
        "code": "liggghts", "variant": "model hooke/stiffness, tangential history, absolute_damping on, newton off",
        "template": "liggghts_hooke_stiffness.in", "kind": "liggghts"},
    "yade": {
        "code": "yade", "variant": "ViscElMat + Law2_ScGeom_ViscElPhys_Basic, NewtonIntegrator damping 0",
        "template": "yade_viscel.py", "kind": "yade"},
}


# --- packing ---------------------------------------------------------------
def load_pack(path=None):
    """Return (positions (N,3), radii (N,), box edge L) of the base packing."""
    path = Path(path) if path else _default_pack()
    with open(path) as f:
        f.readline()
        n, L = f.readline().split()
        n, L = int(n), float(L)
        data = np.loadtxt(f, dtype=float, max_rows=n)
    if data.shape != (n, 4):
        raise ValueError(f"{path}: expected {n} rows of 4 columns, got {data.shape}")
    return data[:, :3].copy(), data[:, 3].copy(), L


def tile_pack(pos, rad, L, k):
    """Tile a periodic cube packing k x k x k; returns (pos, rad, k*L)."""
    pos = np.mod(pos, L)
    shifts = np.array([(i, j, l) for i in range(k) for j in range(k) for l in range(k)],
                      dtype=float) * L
    p = (pos[None, :, :] + shifts[:, None, :]).reshape(-1, 3)
    r = np.tile(rad, k ** 3)
    return p, r, k * L


def initial_velocities(n, seed=DEFAULT_SEED, std=PROBLEM["v_std"]):
    return np.random.default_rng(seed).normal(0.0, std, size=(n, 3))


def problem_state(tile, seed=DEFAULT_SEED, pack=None):
    pos, rad, L = load_pack(pack)
    pos, rad, L = tile_pack(pos, rad, L, tile)
    vel = initial_velocities(len(rad), seed)
    return pos, rad, vel, L


def write_lammps_data(path, pos, rad, vel, L, density=PROBLEM["density"]):
    """LAMMPS/LIGGGHTS data file, atom_style sphere/granular:
    ``id type diameter density x y z`` plus a Velocities section."""
    n = len(rad)
    ids = np.arange(1, n + 1)
    with open(path, "w") as f:
        f.write("sinterdem dense-periodic peer input\n\n")
        f.write(f"{n} atoms\n1 atom types\n\n")
        for ax in "xyz":
            f.write(f"0.0 {L:.12g} {ax}lo {ax}hi\n")
        f.write("\nAtoms # sphere\n\n")
        atoms = np.column_stack([ids, np.ones(n), 2.0 * rad, np.full(n, density), pos])
        np.savetxt(f, atoms, fmt=["%d", "%d", "%.12g", "%.12g", "%.12g", "%.12g", "%.12g"])
        f.write("\nVelocities\n\n")
        v = np.column_stack([ids, vel, np.zeros((n, 3))])
        np.savetxt(f, v, fmt=["%d"] + ["%.12g"] * 6)


def write_yade_input(path, pos, rad, vel, L):
    n = len(rad)
    with open(path, "w") as f:
        f.write(f"{n} {L:.12g} {L:.12g} {L:.12g}\n")
        np.savetxt(f, np.column_stack([pos, rad, vel]), fmt="%.12g")


def mean_effective_mass(pos, rad, L, density=PROBLEM["density"]):
    """Mean m_i m_j/(m_i+m_j) over overlapping pairs (periodic, O(N^2) by rows)."""
    m = density * 4.0 / 3.0 * math.pi * rad ** 3
    tot, cnt = 0.0, 0
    for i in range(len(rad) - 1):
        d = pos[i + 1:] - pos[i]
        d -= L * np.round(d / L)
        hit = np.einsum("ij,ij->i", d, d) < (rad[i] + rad[i + 1:]) ** 2
        mj = m[i + 1:][hit]
        tot += float(np.sum(m[i] * mj / (m[i] + mj)))
        cnt += int(hit.sum())
    return tot / max(cnt, 1), cnt


# --- executables -----------------------------------------------------------
def _which(env, names):
    v = os.environ.get(env)
    if v:
        return shutil.which(v) or (v if os.access(v, os.X_OK) else None)
    for nm in names:
        p = shutil.which(nm)
        if p:
            return p
    return None


def find_binary(kind):
    if kind == "lammps":
        return _which("SINTERDEM_LMP", ["lmp", "lmp_serial", "lmp_mpi", "lmp_stable"])
    if kind == "liggghts":
        return _which("SINTERDEM_LIGGGHTS", ["liggghts", "lmp_auto"])
    if kind == "yade":
        return _which("SINTERDEM_YADE", ["yade"])
    raise KeyError(kind)


def find_mpirun():
    return _which("SINTERDEM_MPIRUN", ["mpirun", "mpiexec"])


def _mpirun_prefix(ranks):
    mpirun = find_mpirun()
    if mpirun is None:
        raise RuntimeError("ranks > 1 needs mpirun/mpiexec, none found")
    try:
        ver = subprocess.run([mpirun, "--version"], capture_output=True, text=True,
                             timeout=30).stdout
    except (OSError, subprocess.SubprocessError):
        ver = ""
    if "Open MPI" in ver or "OpenRTE" in ver:
        return [mpirun, "--allow-run-as-root", "--oversubscribe", "-np", str(ranks)]
    return [mpirun, "-np", str(ranks)]


_PROBE = {}


def _probe(kind):
    """Cheap check that the binary starts and has what the problem needs."""
    if kind in _PROBE:
        return _PROBE[kind]
    exe = find_binary(kind)
    if exe is None:
        _PROBE[kind] = (False, f"{kind} executable not found on PATH")
        return _PROBE[kind]
    if kind == "lammps":
        try:
            out = subprocess.run([exe, "-h"], capture_output=True, text=True,
                                 timeout=60, env=_env(kind)).stdout
        except (OSError, subprocess.SubprocessError) as e:
            _PROBE[kind] = (False, f"{exe} -h failed: {e}")
            return _PROBE[kind]
        if not re.search(r"\bgran/hooke/history\b", out):
            _PROBE[kind] = (False, f"{exe} lacks the GRANULAR package")
            return _PROBE[kind]
    _PROBE[kind] = (True, exe)
    return _PROBE[kind]


def available_peers():
    """Names of the peers whose executable is present (and usable) here."""
    return [name for name, p in PEERS.items() if _probe(p["kind"])[0]]


def _env(kind):
    env = dict(os.environ)
    env.setdefault("OMP_NUM_THREADS", "1")
    # Open MPI in containers: allow root, skip the CMA single-copy path.
    env.setdefault("OMPI_ALLOW_RUN_AS_ROOT", "1")
    env.setdefault("OMPI_ALLOW_RUN_AS_ROOT_CONFIRM", "1")
    env.setdefault("OMPI_MCA_btl_vader_single_copy_mechanism", "none")
    if kind == "yade":
        # yade runs under the system python; keep a virtualenv/pyenv out of it
        for k in ("PYTHONHOME", "PYTHONPATH", "VIRTUAL_ENV"):
            env.pop(k, None)
        env.pop("OMP_NUM_THREADS", None)
    return env


# --- running ---------------------------------------------------------------
def _command(name, exe, wd, steps, ranks, skin, files):
    p = PEERS[name]
    tmpl = str(PEER_DIR / p["template"])
    if p["kind"] in ("lammps", "liggghts"):
        cmd = [exe, "-in", tmpl, "-log", str(wd / f"log.{steps}"),
               "-var", "data", str(files["data"]), "-var", "steps", str(steps),
               "-var", "skin", repr(skin), "-var", "thermo", str(max(steps, 1))]
        if name == "lammps-hooke-history":
            gn = PROBLEM["gamma_n"] / MEAN_EFFECTIVE_MASS
            cmd += ["-var", "gn", f"{gn:.4g}", "-var", "gt", f"{0.2 * float(f'{gn:.4g}'):.4g}"]
        if ranks > 1:
            cmd = _mpirun_prefix(ranks) + cmd
        return cmd
    if p["kind"] == "yade":
        return [exe, "-j", str(ranks), "-n", "-x", tmpl, str(files["yade"]), str(steps),
                str(wd / f"result.{steps}.json"), repr(skin / 2.0)]
    raise KeyError(name)


_LOOP_RE = re.compile(r"Loop time of\s+([0-9.eE+-]+)\s+on\s+(\d+)\s+procs\s+for\s+(\d+)\s+steps\s+with\s+(\d+)\s+atoms")
_END_RE = re.compile(r"PEER_END contacts=([0-9.eE+-]+) atoms=(\d+)")


def _parse_thermo(text):
    """Rows of the (last) thermo table 'Step Atoms KinEng v_contacts'."""
    rows, hdr = [], None
    for line in text.splitlines():
        s = line.split()
        if s[:2] == ["Step", "Atoms"]:
            hdr, rows = s, []
            continue
        if hdr and len(s) == len(hdr):
            try:
                rows.append([float(x) for x in s])
            except ValueError:
                hdr = None
        elif hdr and s[:2] == ["Loop", "time"]:
            hdr = None
    return rows


def _run_once(name, exe, wd, steps, ranks, skin, files, timeout):
    cmd = _command(name, exe, wd, steps, ranks, skin, files)
    out_path = wd / f"stdout.{steps}.txt"
    r0 = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    with open(out_path, "w") as out:
        try:
            proc = subprocess.run(cmd, stdout=out, stderr=subprocess.STDOUT, cwd=wd,
                                  env=_env(PEERS[name]["kind"]), timeout=timeout)
            rc = proc.returncode
        except subprocess.TimeoutExpired:
            rc = "timeout"
    wall = time.perf_counter() - t0
    r1 = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (r1.ru_utime - r0.ru_utime) + (r1.ru_stime - r0.ru_stime)
    text = out_path.read_text(errors="replace")
    log = wd / f"log.{steps}"
    if log.exists():
        text_log = log.read_text(errors="replace")
    else:
        text_log = text
    info = {"cmd": cmd, "rc": rc, "wall_s": wall, "cpu_s": cpu, "text": text}
    kind = PEERS[name]["kind"]
    if kind in ("lammps", "liggghts"):
        m = _LOOP_RE.findall(text_log) or _LOOP_RE.findall(text)
        if m:
            info["loop_s"] = float(m[-1][0])
            info["steps_done"] = int(m[-1][2])
            info["atoms"] = int(m[-1][3])
        rows = _parse_thermo(text_log)
        if rows:
            info["ke_start"], info["ke_end"] = rows[0][2], rows[-1][2]
            info["contacts_start"], info["contacts_end"] = rows[0][3], rows[-1][3]
            info["atoms"] = int(rows[-1][1])
        e = _END_RE.findall(text)
        if e:
            info["contacts_end"] = float(e[-1][0])
            info["atoms"] = int(e[-1][1])
    else:
        res = wd / f"result.{steps}.json"
        if res.exists():
            info.update(json.loads(res.read_text()))
    return info


def _tail(text, n=12):
    lines = [l for l in text.splitlines() if l.strip()]
    return " | ".join(lines[-n:])


def run_peer(name, tile, steps, ranks=1, workdir=None, *, seed=DEFAULT_SEED, skin=DEFAULT_SKIN,
             warmup_steps=DEFAULT_WARMUP, timeout=None, pack=None, keep=False):
    """Run one peer on the dense-periodic problem; returns a result dict (never raises
    for a failed/missing peer: ``ok`` is False and ``error`` says why)."""
    res = {"code": PEERS.get(name, {}).get("code", name), "variant": PEERS.get(name, {}).get("variant"),
           "peer": name, "problem": PROBLEM["name"], "tile": tile, "particles": None,
           "steps": steps, "ranks": ranks, "wall_s": None, "cpu_s": None,
           "ns_per_particle_step": None, "ns_per_particle_step_cpu": None,
           "contacts_end": None, "ok": False, "error": None, "seed": seed, "skin": skin,
           "startup_included": True}
    if name not in PEERS:
        res["error"] = f"unknown peer {name!r}; known: {', '.join(PEERS)}"
        return res
    ok, exe = _probe(PEERS[name]["kind"])
    if not ok:
        res["error"] = exe
        return res
    res["executable"] = exe
    tmp = None
    try:
        pos, rad, vel, L = problem_state(tile, seed, pack)
        n = len(rad)
        res["particles"] = n
        if workdir is None:
            tmp = tempfile.mkdtemp(prefix=f"sinterdem-peer-{name}-")
            wd = Path(tmp)
        else:
            wd = Path(workdir)
            wd.mkdir(parents=True, exist_ok=True)
        res["workdir"] = str(wd)
        files = {}
        if PEERS[name]["kind"] == "yade":
            files["yade"] = wd / f"yade_tile{tile}.txt"
            write_yade_input(files["yade"], pos, rad, vel, L)
        else:
            files["data"] = wd / f"data_tile{tile}.lmp"
            write_lammps_data(files["data"], pos, rad, vel, L)

        main = _run_once(name, exe, wd, steps, ranks, skin, files, timeout)
        res["command"] = " ".join(main["cmd"])
        res["wall_s"], res["cpu_s"] = main["wall_s"], main["cpu_s"]
        ps = n * steps
        res["ns_per_particle_step"] = main["wall_s"] * 1e9 / ps
        res["ns_per_particle_step_cpu"] = main["cpu_s"] * 1e9 / ps
        for k in ("loop_s", "steps_done", "atoms", "contacts_start", "contacts_end",
                  "ke_start", "ke_end", "threads"):
            if k in main:
                res[k] = main[k]
        for k in ("contacts_start", "contacts_end"):
            if res.get(k) is not None:
                res[k] = int(round(res[k]))
        if "loop_s" in main:
            res["ns_per_particle_step_loop"] = main["loop_s"] * 1e9 / ps
        errs = []
        if main["rc"] != 0:
            errs.append(f"exit status {main['rc']}: {_tail(main['text'])}")
        if main.get("steps_done") is not None and main["steps_done"] != steps:
            errs.append(f"ran {main['steps_done']} of {steps} steps")
        if main.get("atoms") is not None and main["atoms"] != n:
            errs.append(f"atom count {main['atoms']} != {n} (lost atoms)")
        if "loop_s" not in main:
            errs.append("no loop timing found in output: " + _tail(main["text"], 6))
        if errs:
            res["error"] = "; ".join(errs)
            return res
        res["ok"] = True

        if warmup_steps and 0 < warmup_steps < steps:
            warm = _run_once(name, exe, wd, warmup_steps, ranks, skin, files, timeout)
            if warm["rc"] == 0:
                dps = n * (steps - warmup_steps)
                res["warmup_steps"] = warmup_steps
                res["warmup_wall_s"], res["warmup_cpu_s"] = warm["wall_s"], warm["cpu_s"]
                res["ns_per_particle_step_net"] = (main["wall_s"] - warm["wall_s"]) * 1e9 / dps
                res["ns_per_particle_step_cpu_net"] = (main["cpu_s"] - warm["cpu_s"]) * 1e9 / dps
            else:
                res["warmup_error"] = f"exit status {warm['rc']}: {_tail(warm['text'], 4)}"
    except Exception as e:  # report, never crash the benchmark
        res["ok"] = False
        res["error"] = f"{type(e).__name__}: {e}"
    finally:
        if tmp and not keep:
            shutil.rmtree(tmp, ignore_errors=True)
            res.pop("workdir", None)
    return res


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--tile", type=int, default=1, help="tile the 1728 packing k x k x k")
    ap.add_argument("--steps", type=int, default=10000)
    ap.add_argument("--ranks", type=int, default=1,
                    help="MPI ranks (LAMMPS, LIGGGHTS) / OpenMP threads (YADE)")
    ap.add_argument("--code", default="all", help="|".join(list(PEERS) + ["all"]) + " (comma list ok)")
    ap.add_argument("--seed", type=int, default=DEFAULT_SEED)
    ap.add_argument("--skin", type=float, default=DEFAULT_SKIN)
    ap.add_argument("--warmup-steps", type=int, default=DEFAULT_WARMUP,
                    help="steps of the extra start-up run (0: skip)")
    ap.add_argument("--timeout", type=float, default=None, help="seconds per process")
    ap.add_argument("--workdir", default=None, help="keep inputs/logs here (default: temp, removed)")
    ap.add_argument("--pack", default=None, help="path of pack_1728.txt")
    ap.add_argument("--list", action="store_true", help="print available peers and exit")
    a = ap.parse_args(argv)
    if a.list:
        print(json.dumps({"available": available_peers(), "known": list(PEERS)}))
        return 0
    names = list(PEERS) if a.code == "all" else [c.strip() for c in a.code.split(",") if c.strip()]
    for nm in names:
        wd = None if a.workdir is None else os.path.join(a.workdir, f"{nm}-t{a.tile}-s{a.steps}-r{a.ranks}")
        r = run_peer(nm, a.tile, a.steps, a.ranks, wd, seed=a.seed, skin=a.skin,
                     warmup_steps=a.warmup_steps, timeout=a.timeout, pack=a.pack)
        print(json.dumps(r), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
