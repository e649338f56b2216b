"""Initial packings and size distributions (seeded; the generators run in the core)."""
from __future__ import annotations

from pathlib import Path
from typing import Optional, Sequence, Tuple, Union

import numpy as np

from . import _core
from .errors import ParameterError


def radii(n: int, distribution: str = "monodisperse", *, radius: float = None, mean: float = None,
          std: float = None, cut: float = 3.0, min: float = None, max: float = None, seed: int = 0) -> np.ndarray:
    """n radii [m] by number: 'monodisperse' (radius), 'gaussian' (mean, std, redrawn beyond
    cut standard deviations; std is required, 0 gives monodisperse radii) or 'uniform'
    (min, max)."""
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 0:
        raise ParameterError(f"parameter 'n' = {n!r} is invalid: allowed an integer >= 0 (the number of radii)")
    if distribution == "monodisperse":
        a, b, c = radius, 0.0, 3.0
    elif distribution == "gaussian":
        a, b, c = mean, std, cut
    elif distribution == "uniform":
        a, b, c = min, max, 0.0
    else:
        raise ParameterError(f"parameter 'distribution' = {distribution!r} is invalid: allowed "
                             "'monodisperse', 'gaussian' or 'uniform'")
    if a is None or b is None:
        need = {"monodisperse": "radius", "gaussian": "mean and std", "uniform": "min and max"}[distribution]
        raise ParameterError(f"distribution {distribution!r} needs {need} (m)")
    return np.frombuffer(_core.sample_radii(distribution, int(n), float(a), float(b), float(c), int(seed)),
                         dtype=np.float64).copy()


def random_loose(box: Sequence[Sequence[float]], radii: np.ndarray, periodic=(True, True, True), seed: int = 0,
                 max_tries: int = 10000) -> np.ndarray:
    """Non-overlapping random positions (N, 3) [m] for `radii` in box ((lo), (hi)), keeping
    particles inside along bounded axes."""
    lo, hi = (tuple(map(float, v)) for v in box)
    if isinstance(periodic, bool):
        periodic = (periodic,) * 3
    r = np.ascontiguousarray(radii, dtype=np.float64)
    b = _core.random_loose(lo, hi, tuple(map(bool, periodic)), r.tobytes(), int(seed), int(max_tries))
    return np.frombuffer(b, dtype=np.float64).reshape(-1, 3).copy()


def cubic_lattice(lo: Sequence[float], n: Tuple[int, int, int], spacing: float) -> np.ndarray:
    """Simple-cubic lattice sites (N, 3) [m], half a spacing in from `lo`."""
    b = _core.cubic_lattice(tuple(map(float, lo)), tuple(int(x) for x in n), float(spacing))
    return np.frombuffer(b, dtype=np.float64).reshape(-1, 3).copy()


def read_xyzr(path: Union[str, Path], *, with_species: bool = False):
    """Reads an `x y z r` file (line 1 comment, line 2 `N L`, then N rows): positions,
    radii and the box edge L. Rows may carry a fifth column, the species index (from 0);
    `with_species=True` returns it as a fourth item (None where the file has no such column)."""
    with open(path) as f:
        f.readline()
        head = f.readline().split()
    try:
        if len(head) != 2:
            raise ValueError
        n, box = int(head[0]), float(head[1])
    except ValueError:
        raise ParameterError(f"'{path}': line 2 must be 'N L' (particle count, box edge), found "
                             f"{' '.join(head)!r}; line 1 is a comment (is it missing?)") from None
    try:
        data = np.loadtxt(path, skiprows=2, ndmin=2)
    except ValueError as e:
        raise ParameterError(f"'{path}': rows must be 'x y z r' or 'x y z r species' numbers: {e}") from None
    if data.shape not in ((n, 4), (n, 5)):
        raise ParameterError(f"'{path}': expected {n} rows of 'x y z r' (or 'x y z r species'), "
                             f"found shape {data.shape}")
    species = None
    if data.shape[1] == 5:
        species = data[:, 4].astype(np.int64)
        if np.any(species != data[:, 4]) or np.any(species < 0):
            raise ParameterError(f"'{path}': column 5 (species) must hold indices >= 0")
    if with_species:
        return data[:, :3].copy(), data[:, 3].copy(), box, species
    return data[:, :3].copy(), data[:, 3].copy(), box


def write_xyzr(path: Union[str, Path], positions: np.ndarray, radii: np.ndarray, box: float,
               comment: str = "sinterdem packing", species: Optional[np.ndarray] = None) -> None:
    """Writes an `x y z r` file readable by read_xyzr (full double precision); with `species`
    (an index per particle, e.g. `Simulation.species`), a fifth column."""
    pos = np.asarray(positions, dtype=float)
    rad = np.asarray(radii, dtype=float)
    sp = None if species is None else np.asarray(species).astype(np.int64)
    if sp is not None and sp.shape != (len(pos),):
        raise ParameterError(f"'species' must hold {len(pos)} indices, one per position; got shape {sp.shape}")
    with open(path, "w") as f:
        f.write(f"# {comment}; columns: x y z radius{' species' if sp is not None else ''}\n{len(pos)} {float(box)!r}\n")
        # repr of a Python float: the shortest text that reads back to the same double
        # (numpy 2's repr of its scalars is "np.float64(...)")
        for k, ((x, y, z), r) in enumerate(zip(pos.tolist(), rad.tolist())):
            f.write(f"{x!r} {y!r} {z!r} {r!r}" + (f" {sp[k]}\n" if sp is not None else "\n"))


def tile(positions: np.ndarray, radii: np.ndarray, box: float, k: int):
    """Tiles a periodic cubic packing k x k x k (the result is again periodic)."""
    shifts = np.array([(i, j, l) for i in range(k) for j in range(k) for l in range(k)], dtype=float) * box
    pos = (np.asarray(positions)[None] + shifts[:, None]).reshape(-1, 3)
    return pos, np.tile(radii, k**3), box * k
