"""Writers: objects with `write(sim)` that serialise what computes measure. They only read.

- `Thermo`: the engine's computes as one CSV row per call (units in the header);
- `VTKSeries`: ParaView files (particles, contacts as lines, walls as quads) plus a `.pvd`.
"""
from __future__ import annotations

import os
import re
from pathlib import Path
from typing import Any, Callable, Dict, List, Optional, Sequence, Tuple

import numpy as np

from .io.timeseries import CSVWriter
from .errors import ParameterError
from .io.vtk import PVDWriter, write_cell, write_contacts, write_particles, write_walls

# name, unit, function of the simulation
ThermoColumn = Tuple[str, str, Callable]


def _stress(sim, a: int, b: int) -> float:
    return float(sim.stress()[a, b])


def standard_columns(sim) -> List[ThermoColumn]:
    """time, step, the full stress tensor, pressure, volume fraction, coordination (with and
    without rattlers), energies (with `track_losses`, the dissipation by mechanism too), and
    each wall's position, force and stress."""
    cols: List[ThermoColumn] = [
        ("time", "s", lambda s: s.time),
        ("step", "-", lambda s: s.step),
    ]
    names = "xyz"
    for a in range(3):
        for b in range(a, 3):
            cols.append((f"sigma_{names[a]}{names[b]}", "Pa", lambda s, a=a, b=b: _stress(s, a, b)))
    cols += [
        ("pressure", "Pa", lambda s: s.pressure()),
        ("volume", "m^3", lambda s: s.volume()),
        ("volume_fraction", "-", lambda s: s.volume_fraction()),
        ("C", "-", lambda s: s.coordination()["C"]),
        ("C_no_rattlers", "-", lambda s: s.coordination()["C_no_rattlers"]),
        ("E_kin", "J", lambda s: s.energies()["kinetic"]),
        ("E_el", "J", lambda s: s.energies()["elastic"]),
        ("E_diss", "J", lambda s: s.energies()["dissipated"]),
        ("W_ext", "J", lambda s: s.energies()["external_work"]),
    ]
    if sim.track_losses:
        cols += [(f"E_diss_{k}", "J", lambda s, k=k: s.energies()[f"dissipated_{k}"])
                 for k in ("viscous", "friction", "plastic", "background")]
    for w in sim.walls:
        cols += [
            (f"{w.name}_offset", "m", lambda s, w=w: w.offset),
            (f"{w.name}_force_n", "N", lambda s, w=w: w.normal_force),
            (f"{w.name}_stress", "Pa", lambda s, w=w: w.stress),
        ]
        if w.shape == "cylinder":
            cols += [
                (f"{w.name}_radius", "m", lambda s, w=w: w.radius),
                (f"{w.name}_torque", "N m", lambda s, w=w: w.torque),
            ]
    return cols


# Computes whose result a row's columns share: each is evaluated once per row. The stress
# re-evaluates every contact's law (0.13 s at 110 592 particles), and the standard columns
# read it seven times, the energies four.
_SHARED_COMPUTES = frozenset({"stress", "pressure", "coordination", "energies", "volume", "volume_fraction"})


class _RowView:
    """The simulation as one row's columns see it: computes are evaluated once per row and
    argument list; everything else is the simulation's own."""

    def __init__(self, sim):
        self._sim = sim
        self._memo: Dict[Any, Any] = {}

    def __getattr__(self, name):
        value = getattr(self._sim, name)
        if name not in _SHARED_COMPUTES:
            return value
        if name not in vars(self._sim):
            # the method run on this view, so that the computes it calls (pressure calls stress)
            # are shared too
            method = getattr(type(self._sim), name)
            value = lambda *a, **k: method(self, *a, **k)  # noqa: E731

        def once(*args, **kwargs):
            key = (name, args, tuple(sorted(kwargs.items())))
            if key not in self._memo:
                self._memo[key] = value(*args, **kwargs)
            out = self._memo[key]
            # a column may edit what it was given; the next one gets the compute's value
            return out.copy() if isinstance(out, (np.ndarray, dict)) else out

        return once


class Thermo:
    """A CSV time series of computes. `extra` adds (name, unit, function) columns.
    The columns are fixed when it is created: create it after the walls it should record.
    Within a row, each compute (stress, energies, coordination, ...) is evaluated once."""

    def __init__(self, path, sim, extra: Sequence[ThermoColumn] = (), append: bool = False,
                 columns: Optional[Sequence[ThermoColumn]] = None):
        self.columns = list(columns if columns is not None else standard_columns(sim)) + list(extra)
        self.records_walls = columns is None  # Simulation.add_wall warns of a wall it will miss
        self._csv = CSVWriter(path, [(n, u) for n, u, _ in self.columns], append=append,
                              drop_after=sim.time if append else None)

    def row(self, sim) -> Dict[str, float]:
        view = _RowView(sim)
        return {n: f(view) for n, _, f in self.columns}

    def write(self, sim) -> None:
        self._csv.write(self.row(sim))

    def flush(self) -> None:
        self._csv.flush()

    def close(self) -> None:
        self._csv.close()


ENCODINGS = ("binary", "zlib", "ascii")


#: The files of a `VTKSeries`, each with its .pvd.
KINDS = ("particles", "contacts", "walls", "cell")


class VTKSeries:
    """ParaView output in `directory`: particles_NNNNNNNNN.vtu (the step, nine digits) (position, radius, velocity,
    angular velocity, force, species, coordination, id), contacts_NNNNNN.vtu (a line per
    particle-particle contact with normal and tangential force, overlap, delta_max, plastic
    overlap delta_0, adhesive stiffness kc, healed flag and the two particles' ids i and j) and
    walls_NNNNNNNNN.vtu (each wall's plane within the sample, `Wall.polygon`, with its force and
    stress; a cylinder's lateral surface as 48 quads, `Wall.surface`, and then a cell field
    `wall`, the wall's index, on every cell) and cell_NNNNNN.vtu (the simulation cell as one
    hexahedron, tilted where the box is sheared, with the sample's stress tensor, pressure,
    volume and volume fraction), each listed in a .pvd time series; `prefix` goes before each
    file name (letters, digits, . _ -). `encoding`: 'binary' (base64), 'zlib' (the
    same, compressed) or 'ascii'. A second write at the same step adds nothing."""

    def __init__(self, directory, prefix: str = "", encoding: str = "binary", contacts: bool = True,
                 append: bool = False, time: float = 0.0):
        if encoding not in ENCODINGS:
            raise ParameterError(f"parameter 'encoding' = {encoding!r} is invalid: allowed 'binary', 'zlib' or 'ascii'")
        if not isinstance(prefix, str) or not re.fullmatch(r"[A-Za-z0-9._-]*", prefix):
            # (VTKSeries(dir, sim), as Thermo(path, sim) is called, named the files after repr(sim))
            what = "a Simulation: it is passed to write(), not here" if hasattr(prefix, "step") else repr(prefix)
            raise ParameterError(f"parameter 'prefix' = {what} is invalid: allowed a string of letters, digits, "
                                 ". _ - (put before each file name)")
        # absolute, so a later change of the working directory does not move the output
        self.dir = Path(directory).resolve()
        self.dir.mkdir(parents=True, exist_ok=True)
        self.prefix, self.encoding, self.contacts = prefix, encoding, contacts
        self._enc = dict(encoding="ascii" if encoding == "ascii" else "binary",
                         compression="zlib" if encoding == "zlib" else None)
        kw = dict(append=append, drop_after=time if append else None)
        self.pvd = {k: PVDWriter(self.dir / f"{prefix}{k}.pvd", **kw) for k in KINDS}
        self.count = 0
        self._last_step: Optional[int] = None

    def write(self, sim) -> None:
        if sim.step == self._last_step:
            return
        self._last_step = sim.step
        tag = f"{sim.step:09d}"
        pos = sim.positions
        coord = sim.contacts_per_particle()
        pdata = {
            "id": sim.ids.astype(np.int64),
            "velocity": sim.velocities,
            "angular_velocity": sim.angular_velocities,
            "force": sim.forces,
            "species": sim.species.astype(np.int32),
            "coordination": coord.astype(np.int32),
        }
        f = f"{self.prefix}particles_{tag}.vtu"
        write_particles(self.dir / f, pos, sim.radii, pdata, **self._enc)
        self.pvd["particles"].add(sim.time, self.dir / f)
        if self.contacts:
            c = sim.contacts()
            pp = ~c["is_wall"]
            i, j = c["i"][pp].astype(np.int64), c["j"][pp].astype(np.int64)
            # a line from each centre to its partner as seen in the contact (periodic images
            # become extra points so no line spans the box)
            pi = pos[i]
            pj = pi - c["normal"][pp] * (sim.radii[i] + sim.radii[j] - c["overlap"][pp])[:, None]
            pts = np.concatenate([pi, pj]) if len(i) else np.zeros((0, 3))
            m = len(i)
            pairs = np.stack([np.arange(m), np.arange(m, 2 * m)], axis=1) if m else np.zeros((0, 2), dtype=np.int64)
            cdata = {
                "f_n": c["f_n"][pp],
                "f_t": c["f_t"][pp],
                "overlap": c["overlap"][pp],
                "delta_max": c["delta_max"][pp],
                "delta_0": c["delta_0"][pp],
                "kc": c["kc"][pp],
                "healed": c["healed"][pp].astype(np.uint8),
                "i": sim.ids[i].astype(np.int64),
                "j": sim.ids[j].astype(np.int64),
            }
            f = f"{self.prefix}contacts_{tag}.vtu"
            write_contacts(self.dir / f, pts, pairs, cdata, **self._enc)
            self.pvd["contacts"].add(sim.time, self.dir / f)
        if sim.walls:
            # a plane that misses the box is drawn as a point (a cell needs corners); a
            # cylinder as the quads of its lateral surface, each with its wall's values
            polys, owner = [], []
            for k, w in enumerate(sim.walls):
                if w.shape == "cylinder":
                    quads = list(w.surface())
                else:
                    p = w.polygon
                    quads = [p if len(p) >= 3 else np.repeat(np.asarray(w.point, float)[None, :], 3, axis=0)]
                polys += quads
                owner += [k] * len(quads)
            owner = np.array(owner, dtype=np.int64)
            wf = np.array([w.force for w in sim.walls])[owner]
            f = f"{self.prefix}walls_{tag}.vtu"
            # (0 where the plane misses the sample: no area, no particles)
            stress = np.array([w.stress if w.area > 0 else 0.0 for w in sim.walls])[owner]
            cells = {"force": wf, "stress": stress}
            if len(owner) > len(sim.walls):
                cells["wall"] = owner.astype(np.int32)
            write_walls(self.dir / f, polys, cells, **self._enc)
            self.pvd["walls"].add(sim.time, self.dir / f)
        lo, hi, periodic = sim.box
        xy, xz, yz = sim.tilt
        ext = hi - lo
        edges = [[ext[0], 0.0, 0.0], [xy, ext[1], 0.0], [xz, yz, ext[2]]]
        sigma = sim.stress()
        cells = {"stress": sigma.reshape(1, 9), "pressure": np.array([np.trace(sigma) / 3.0]),
                 "volume": np.array([sim.volume()]), "volume_fraction": np.array([sim.volume_fraction()]),
                 "periodic": np.array([periodic], dtype=np.uint8)}
        f = f"{self.prefix}cell_{tag}.vtu"
        write_cell(self.dir / f, lo, edges, cells, **self._enc)
        self.pvd["cell"].add(sim.time, self.dir / f)
        self.count += 1

    def flush(self) -> None:
        pass
