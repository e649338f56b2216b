"""Pour a bed in batches, skim it flat, and measure its stress profile (the Python API).

    python examples/pour.py            # 4 batches of 150 spheres, 4 slabs: about 20 s on 2 cores
    python examples/pour.py --quick    # 3 batches of 100, 2 slabs (the test suite runs this)

Dimensionless units (density 1, g = 10, radius about 0.5). The box is periodic in x and y
with a floor at z = 0. Each batch is placed loosely above the bed (`add_particles`) and falls
under gravity; the contacts already in the bed keep their history as particles join. Once all
have settled, the spheres whose centres lie above the skim height are removed
(`remove_particles`), the bed relaxes, and the vertical stress of horizontal slabs
(`stress(region=...)`) is set beside the weight per area above each slab's middle. Laterally
periodic and at rest, the two agree up to the slab's discreteness (a particle counts wholly in
the slab of its centre), and the deepest slab carries the most.
"""
import argparse

import numpy as np

import sinterdem as sd

G = 10.0  # gravity, along -z


def pour(batches: int, per_batch: int, seed: int = 1, threads: int = 2):
    L = 8.0
    mat = sd.Material(k1=1e4, k2=1e4, k_s=2e3, mu_s=0.5, gamma_n=20.0, gamma_t=4.0, gamma_b=0.5,
                      density=1.0, coulomb="abs_normal_force")
    sim = sd.Simulation(box=((0, 0, 0), (L, L, 60.0)), dt=2e-4, periodic=(True, True, False),
                        gravity=(0, 0, -G), seed=seed, threads=threads)
    sim.add_species("grain", mat)
    sim.add_wall((0, 0, 1), (0, 0, 0), mat, name="floor")
    rng = np.random.default_rng(seed)
    for b in range(batches):
        top = sim.positions[:, 2].max() + 1.0 if len(sim.ids) else 0.6
        r = rng.uniform(0.45, 0.55, per_batch)
        x = sd.packing.random_loose(((0, 0, top), (L, L, top + 10.0)), r, periodic=(True, True, False),
                                    seed=seed + b)
        sim.add_particles(x, r)
        sim.run(25_000)  # a fall of about 20 radii (1.4 s) and the bounces after it
    return sim


def profile(sim, slabs: int, skim: float):
    """(z_mid, sigma_zz of the slab, weight per area above z_mid) for `slabs` slabs of [0, skim]."""
    lo, hi, _ = sim.box
    area = (hi[0] - lo[0]) * (hi[1] - lo[1])
    z, m = sim.positions[:, 2], sim.masses
    rows = []
    for k in range(slabs):
        a, b = k * skim / slabs, (k + 1) * skim / slabs
        sigma = sim.stress(region=((lo[0], lo[1], a), (hi[0], hi[1], b)))[2, 2]
        mid = 0.5 * (a + b)
        rows.append((mid, sigma, m[z > mid].sum() * G / area))
    return rows


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="3 batches of 100 spheres, 2 slabs")
    args = ap.parse_args(argv)
    batches, per_batch, slabs = (3, 100, 2) if args.quick else (4, 150, 4)
    sim = pour(batches, per_batch)
    height = np.sort(sim.positions[:, 2])[-per_batch // 4]
    skim = 0.8 * height
    gone = sim.remove_particles(sim.ids[sim.positions[:, 2] > skim])
    sim.run(20_000)
    rows = profile(sim, slabs, skim)
    lo, hi, _ = sim.box
    solid = (4.0 / 3.0 * np.pi * sim.radii**3).sum() / ((hi[0] - lo[0]) * (hi[1] - lo[1]) * skim)
    print(f"{len(sim.ids)} spheres after removing {gone} above z = {skim:.2f}; "
          f"v = {solid:.3f} below it, C = {sim.coordination()['C']:.2f}")
    print("   z    sigma_zz   weight/area above")
    for mid, sigma, weight in rows:
        print(f"{mid:5.2f}  {sigma:9.4f}  {weight:9.4f}")
    return rows


if __name__ == "__main__":
    main()
