"""The standard throughput problem ("dense-periodic", ../shared/bench/README.md) for sinterdem.

    python benchmarks/dense_periodic.py --tile K --threads T --contact linear|luding --steps S

The last line printed is one JSON object with ns_per_particle_step, particles, steps, threads,
contacts_end and peak_rss_mb. The timed part is `Simulation.run` alone (set-up excluded).
"""
from __future__ import annotations

import argparse
import json
import os

# numpy's BLAS threads would spin on the cores the engine uses; the benchmark needs no BLAS
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
import resource
import sys
import time
from pathlib import Path

import numpy as np

import sinterdem as sd

HERE = Path(__file__).resolve().parent
# the shared benchmark input beside the checkout; the tests' copy of it otherwise
DEFAULT_PACK = HERE.parent.parent / "shared" / "bench" / "pack_1728.txt"
if not DEFAULT_PACK.exists():
    DEFAULT_PACK = HERE.parent / "tests" / "data" / "pack_1728.txt"


def load_pack(path: Path, tile: int):
    with open(path) as f:
        f.readline()
        n, box = f.readline().split()
    data = np.loadtxt(path, skiprows=2)
    assert len(data) == int(n)
    box = float(box)
    pos, rad = data[:, :3], data[:, 3]
    shifts = np.array([(i, j, k) for i in range(tile) for j in range(tile) for k in range(tile)], dtype=float) * box
    pos = (pos[None, :, :] + shifts[:, None, :]).reshape(-1, 3)
    rad = np.tile(rad, tile**3)
    return pos, rad, box * tile


def materials(contact: str) -> sd.Material:
    if contact == "linear":
        # README: normal k_n = 1e4, gamma_n = 5; tangential k_t = 0.2 k_n, mu = 0.5, 0.2 gamma_n;
        # Coulomb limit on |f_n| as in the peers
        return sd.Material(k1=1e4, k2=1e4, kc=0.0, k_s=2e3, mu_s=0.5, gamma_n=5.0, gamma_t=1.0,
                           density=1.0, coulomb="abs_normal_force")
    # the full law: elasto-plastic adhesive normal force with rolling and torsion on; the same
    # unloading stiffness k2 = k_n, so the same time step applies
    return sd.Material(k1=5e3, k2=1e4, kc=2e3, phi_f=0.05, k_s=2e3, k_r=2e3, k_o=2e3, mu_s=0.5,
                       mu_r=0.1, mu_o=0.1, gamma_n=5.0, gamma_t=1.0, gamma_r=1.0, gamma_o=1.0,
                       density=1.0)


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--tile", type=int, default=1, help="k: k^3 copies of the 1728-particle packing")
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--contact", choices=["linear", "luding"], default="linear")
    ap.add_argument("--steps", type=int, default=10000)
    ap.add_argument("--seed", type=int, default=20240611)
    ap.add_argument("--skin", type=float, default=0.1, help="Verlet skin (the peers use 0.1)")
    ap.add_argument("--pack", type=Path, default=DEFAULT_PACK)
    ap.add_argument("--strain-rate", type=float, default=0.0,
                    help="isotropic true strain rate of the box, 1/s (not the shared problem: what a "
                         "deforming box costs; 0, the default, keeps the box)")
    a = ap.parse_args(argv)

    t0 = time.perf_counter()
    pos, rad, box = load_pack(a.pack, a.tile)
    sim = sd.Simulation(box=((0, 0, 0), (box, box, box)), dt=2e-4, periodic=True, seed=a.seed,
                        threads=a.threads, skin=a.skin)
    sim.add_species("grain", materials(a.contact))
    rng = np.random.default_rng(a.seed)
    sim.add_particles(pos, rad, velocities=rng.normal(0.0, 0.01, size=pos.shape))
    if a.strain_rate:
        sim.strain_rate = (a.strain_rate,) * 3
    sim.prepare()
    contacts_start = sim._core.n_contacts()
    setup = time.perf_counter() - t0

    cpu0 = time.process_time()
    t1 = time.perf_counter()
    sim.run(a.steps)
    wall = time.perf_counter() - t1
    cpu = time.process_time() - cpu0
    n = sim.n
    out = {
        "code": "sinterdem",
        "contact": a.contact,
        "particles": n,
        "steps": a.steps,
        "threads": a.threads,
        "strain_rate": a.strain_rate,
        "ns_per_particle_step": wall / (n * a.steps) * 1e9,
        "ns_per_particle_step_cpu": cpu / (n * a.steps) * 1e9,
        "wall_s": wall,
        "setup_s": setup,
        "contacts_start": contacts_start,
        "contacts_end": sim._core.n_contacts(),
        "rebuilds": sim._core.rebuilds,
        # the Verlet list and the force loop's pruned list (Simulation.neighbor_list)
        "prunes": sim.neighbor_list["prunes"],
        "pairs_candidates": sim.neighbor_list["candidates"],
        "pairs_listed": sim.neighbor_list["listed"],
        "isa": sim.isa,
        "kinetic_energy_end": sim.kinetic_energy(),
        "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0,
    }
    print(json.dumps(out))
    return out


if __name__ == "__main__":
    main()
