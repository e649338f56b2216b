"""The simulation object: a state, one integrator (velocity Verlet in the core), boundaries,
computes, and writers/updaters scheduled by triggers. SI units throughout.

    sim = Simulation(box=((0, 0, 0), (L, L, L)), periodic=True, dt=1e-9, seed=1)
    sim.add_species("grain", material)
    sim.add_particles(positions, radii)
    sim.add_writer(CSVLogger("ts.csv"), Periodic(1000))
    sim.run(100_000)
"""
from __future__ import annotations

import itertools
import json
import math
import numbers
import os
import warnings
from dataclasses import dataclass
from typing import Any, Callable, Dict, List, Optional, Sequence, Tuple, Union

import numpy as np

from . import _core
from .errors import ParameterError, RestartError, StateError
from .io.files import atomic_write
from .material import Material
from .runner import defer_signals

# ----------------------------------------------------------------------------- triggers


class Trigger:
    """Decides at which steps an operation runs."""

    def next_step(self, step: int) -> Optional[int]:
        """The first step > `step` at which this trigger may fire (None: only by condition)."""
        raise NotImplementedError

    def __call__(self, sim: "Simulation") -> bool:
        raise NotImplementedError


class Periodic(Trigger):
    """Every `period` steps (at steps that are multiples of the period, plus `phase`)."""

    def __init__(self, period: int, phase: int = 0):
        self.period = _whole_in("period", period, 1, 2**63 - 1)
        self.phase = _whole_in("phase", phase, 0, 2**63 - 1)

    def next_step(self, step: int) -> int:
        k = (step - self.phase) // self.period + 1
        return self.phase + k * self.period

    def __call__(self, sim: "Simulation") -> bool:
        return (sim.step - self.phase) % self.period == 0


class After(Trigger):
    """Every step after step `n`."""

    def __init__(self, n: int):
        self.n = _whole_in("n", n, 0, 2**63 - 1)

    def next_step(self, step: int) -> int:
        return max(step + 1, self.n + 1)

    def __call__(self, sim: "Simulation") -> bool:
        return sim.step > self.n


class When(Trigger):
    """When `condition(sim)` is true, checked every `every` steps."""

    def __init__(self, condition: Callable[["Simulation"], bool], every: int = 100):
        if not callable(condition):
            raise ParameterError(f"parameter 'condition' = {condition!r} is invalid: allowed a function "
                                 "of the simulation that returns True or False")
        self.condition, self.every = condition, _whole_in("every", every, 1, 2**63 - 1)

    def next_step(self, step: int) -> int:
        return (step // self.every + 1) * self.every

    def __call__(self, sim: "Simulation") -> bool:
        return sim.step % self.every == 0 and bool(self.condition(sim))


# ----------------------------------------------------------------------------- walls


@dataclass(frozen=True)
class Fixed:
    """A wall that does not move."""


@dataclass(frozen=True)
class Linear:
    """Constant speed along the wall normal (positive = into the domain), m/s."""

    velocity: float


@dataclass(frozen=True)
class CosineRamp:
    """u(t) = amplitude (1 - cos(pi t/period))/2 along the normal (positive = into the domain),
    from the moment it is set; starts and ends at rest (the uniaxial test's ramp)."""

    amplitude: float
    period: float


@dataclass(frozen=True)
class Servo:
    """Stress control: v = gain (target(t) - sigma_wall), |v| <= max_speed; the target rises
    linearly from `start` over `ramp_time`. Stress in Pa (compressive positive), gain in
    m/(s Pa), speed in m/s."""

    target: float
    gain: float
    max_speed: float
    ramp_time: float = 0.0
    start: float = 0.0


Motion = Union[Fixed, Linear, CosineRamp, Servo]


def _motion_args(motion: Motion) -> tuple:
    """The core's (kind, a, b, c, d, e) of a wall motion (`CoreSimulation.set_wall_motion`)."""
    if isinstance(motion, Fixed):
        return ("fixed",)
    if isinstance(motion, Linear):
        return ("linear", motion.velocity)
    if isinstance(motion, CosineRamp):
        return ("cosine", motion.amplitude, motion.period)
    if isinstance(motion, Servo):
        return ("servo", motion.target, motion.start, motion.ramp_time, motion.gain, motion.max_speed)
    raise ParameterError(f"wall motion {motion!r} is invalid: allowed Fixed, Linear, CosineRamp or Servo")


def _motion_pair(motion: Motion) -> tuple:
    """(kind, its five numbers), as the core's add_wall and add_cylinder take a motion."""
    kind, *p = _motion_args(motion)
    return kind, tuple(map(float, p)) + (0.0,) * (5 - len(p))


class Wall:
    """A handle to one wall of a simulation: a plane, or a cylinder about an axis of the box
    (`Simulation.add_cylinder`; its `normal` is its axis, its `point` a point of the axis)."""

    def __init__(self, sim: "Simulation", index: int, name: str):
        self._sim, self.index, self.name = sim, index, name

    def _state(self):
        return self._sim._core.wall_state(self.index)

    @property
    def normal(self) -> np.ndarray:
        """Unit normal into the domain (a cylinder: its axis)."""
        return np.array(self._state()[0])

    def _shape(self):
        return self._sim._core.wall_shape(self.index)

    @property
    def shape(self) -> str:
        """'plane' or 'cylinder'."""
        return self._shape()[0]

    @property
    def radius(self) -> Optional[float]:
        """A cylinder's radius now (its motion narrows an inside one, widens a post), m; None
        for a plane."""
        sh = self._shape()
        return sh[1] if sh[0] == "cylinder" else None

    @property
    def inside(self) -> Optional[bool]:
        """A cylinder: whether the particles are inside it (a die, a drum) or outside (a post)."""
        sh = self._shape()
        return sh[2] if sh[0] == "cylinder" else None

    @property
    def spin(self) -> float:
        """A cylinder's angular velocity about its axis (right-handed about `normal`), rad/s."""
        return self._shape()[3]

    @spin.setter
    def spin(self, value: float) -> None:
        self._sim._core.set_wall_spin(self.index, _finite("spin", value))

    @property
    def normal_force(self) -> float:
        """The particles' force on the wall along its outward normal in the last step
        (compressive positive), N: a plane's -force . normal; a cylinder's summed over its
        contacts, each along its own normal (its total `force` is about zero by symmetry)."""
        return self._shape()[4]

    @property
    def torque(self) -> float:
        """The particles' torque on a cylinder about its axis in the last step, N m (what
        drives a drum); 0 for a plane."""
        return self._shape()[5]

    @property
    def point(self) -> np.ndarray:
        """A point of the plane now, m."""
        return np.array(self._state()[1])

    @property
    def offset(self) -> float:
        """Displacement along the normal into the domain since the wall was made, m (a
        cylinder: of its surface along its radius, R = R0 - offset inside, R0 + offset for a
        post)."""
        return self._state()[2]

    @property
    def speed(self) -> float:
        return self._state()[3]

    @property
    def force(self) -> np.ndarray:
        """Force exerted by the particles on the wall in the last step, N."""
        return np.array(self._state()[4])

    @property
    def work(self) -> float:
        """Work done by this wall on the particles since the start, J."""
        return self._state()[5]

    @property
    def area(self) -> float:
        """Area used for its stress: given, or that of its `polygon` (for an axis-aligned wall
        the box spanned by the other walls; a cylinder: its lateral surface 2 pi R times the
        sample's extent along its axis), m^2."""
        return self._state()[6]

    @property
    def polygon(self) -> np.ndarray:
        """Corners (k, 3) of the wall's plane within the sample (the box, narrowed by the walls
        normal to the other axes), counter-clockwise about its normal, m; k = 3 to 6 (none
        where the plane misses the box or touches it without area). Its area is the wall's
        default `area`. A cylinder has none: see `surface`."""
        return np.array(self._sim._core.wall_polygon(self.index), dtype=np.float64).reshape(-1, 3)

    @area.setter
    def area(self, value: Optional[float]) -> None:
        self._sim._core.set_wall_area(self.index, value)

    def surface(self, segments: int = 48) -> np.ndarray:
        """A cylinder's lateral surface between the sample's bounds along its axis, as
        `segments` quads (segments, 4, 3), each counter-clockwise seen from the domain's side,
        m (for drawing). A plane's is its `polygon`, as one (1, k, 3)."""
        if self.shape != "cylinder":
            return self.polygon[None, :, :]
        if segments < 3:
            raise ParameterError(f"segments {segments} is invalid: allowed >= 3")
        ax = int(np.argmax(self.normal))
        lo, hi = self._sim._core.sample_bounds(ax)
        b, c = (ax + 1) % 3, (ax + 2) % 3
        t = np.linspace(0.0, 2.0 * np.pi, segments + 1)
        ring = np.zeros((segments + 1, 3))
        ring[:, b] = self.point[b] + self.radius * np.cos(t)
        ring[:, c] = self.point[c] + self.radius * np.sin(t)
        q = np.empty((segments, 4, 3))
        for k, (i, z) in enumerate(((0, lo), (1, lo), (1, hi), (0, hi))):
            q[:, k] = ring[i: i + segments] if i == 0 else ring[1:]
            q[:, k, ax] = z
        # counter-clockwise seen from inside an inside cylinder (the normal points there)
        return q[:, ::-1].copy() if self.inside else q

    @property
    def stress(self) -> float:
        """Normal stress the particles exert on the wall, Pa (compressive positive): its
        `normal_force` over its `area` (a cylinder: the confining pressure)."""
        st = self._state()
        if self.shape == "cylinder":
            return self.normal_force / st[6]
        return -float(np.dot(st[4], st[0])) / st[6]

    def set_motion(self, motion: Motion) -> None:
        self._sim._core.set_wall_motion(self.index, *_motion_args(motion))

    @property
    def motion(self) -> Motion:
        kind, p = self._sim._core.wall_motion(self.index)
        if kind == "fixed":
            return Fixed()
        if kind == "linear":
            return Linear(*p)
        if kind == "cosine":
            return CosineRamp(*p)
        return Servo(target=p[0], start=p[1], ramp_time=p[2], gain=p[3], max_speed=p[4])

    def set_material(self, material: Material, species: Union[int, str, None] = None) -> None:
        """The contact material of this wall with one species (None: all)."""
        sims = self._sim
        targets = range(sims._core.n_species()) if species is None else [sims._species_index(species)]
        for s in targets:
            sims._core.set_wall_material(self.index, s, _material(material).as_dict())

    def material(self, species: Union[int, str] = 0) -> Material:
        return Material(**self._sim._core.wall_material(self.index, self._sim._species_index(species)))

    def __repr__(self) -> str:
        if self.shape == "cylinder":
            return (f"Wall({self.name!r}, cylinder along {'xyz'[int(np.argmax(self.normal))]}, "
                    f"point={self.point.tolist()}, radius={self.radius}, inside={self.inside})")
        return f"Wall({self.name!r}, normal={self.normal.tolist()}, point={self.point.tolist()})"


# ----------------------------------------------------------------------------- simulation


def _finite(name: str, x, allowed: str = "a finite number") -> float:
    """A finite float, or a ParameterError naming `name` (and the range `allowed`, where the
    caller checks more than finiteness)."""
    try:
        v = float(x)
    except (TypeError, ValueError):
        v = float("nan")
    if not np.isfinite(v) or isinstance(x, (bool, str, bytes)):
        raise ParameterError(f"parameter '{name}' = {x!r} is invalid: allowed {allowed}")
    return v


def _count(name: str, n) -> int:
    """A whole number >= 0 (an integral float such as 1e5 too; 10.5 is refused, not cut)."""
    try:
        ok = not isinstance(n, (bool, str, bytes)) and float(n) == int(n) and int(n) >= 0
    except (TypeError, ValueError, OverflowError):
        ok = False
    if not ok:
        raise ParameterError(f"parameter '{name}' = {n!r} is invalid: allowed a whole number >= 0")
    return int(n)


def _check_trigger(trigger: Any) -> None:
    if not callable(trigger):
        raise ParameterError(f"trigger = {trigger!r} is invalid: allowed a Trigger (Periodic(n), After(t), "
                             "When(f), ...) or a callable f(sim) -> bool")


def _whole_in(name: str, n, lo: int, hi: int) -> int:
    """A whole number in [lo, hi], named in the error (Python's own OverflowError or a silent
    truncation of 2.7 to 2 named nothing)."""
    try:
        ok = not isinstance(n, (bool, str, bytes)) and float(n) == int(n) and lo <= int(n) <= hi
    except (TypeError, ValueError, OverflowError):
        ok = False
    if not ok:
        raise ParameterError(f"parameter '{name}' = {n!r} is invalid: allowed a whole number {lo}..{hi}")
    return int(n)


def _material(m) -> Material:
    """A sinterdem.Material, or a ParameterError saying how to make one."""
    if not isinstance(m, Material):
        raise ParameterError(f"the material must be a sinterdem.Material, got {type(m).__name__} "
                             "(Material(**d) makes one from a dict)")
    return m


def _flag(name: str, v) -> bool:
    """True or False (numpy's too), named in the error: bool("no") is True."""
    if not isinstance(v, (bool, np.bool_)):
        raise ParameterError(f"parameter '{name}' = {v!r} is invalid: allowed True or False")
    return bool(v)


def _restart_names(meta, n_species: int, n_walls: int, path) -> Tuple[List[str], List[str], int]:
    """The species names, wall names and seed that `Simulation.save` writes into a restart's
    metadata, checked against the core's state read from the same file (a hand-edited file
    whose checksum holds can carry anything JSON can); the keys are taken out of `meta`. A
    missing list is an empty one (a file of no species and no walls needs none)."""
    if not isinstance(meta, dict):
        kind = {list: "an array", str: "a string", bool: "a boolean", type(None): "null"}.get(type(meta), "a number")
        raise RestartError(f"'{path}': metadata is {kind}, not a JSON object (keys 'species_names', "
                           "'walls', 'seed', ...)")
    out = []
    for key, count, what in (("species_names", n_species, "species"), ("walls", n_walls, "walls")):
        names = meta.pop(key, [])
        if not isinstance(names, list):
            raise RestartError(f"'{path}': metadata '{key}' = {names!r}: allowed a list of names, one per "
                               f"{'species' if what == 'species' else 'wall'}")
        if len(names) != count:
            raise RestartError(f"'{path}': metadata '{key}' holds {len(names)} names for the file's {count} "
                               f"{what}: allowed one name each")
        # (`add_species` refuses a name twice; two walls may share one, an unnamed wall's default)
        dup = [x for i, x in enumerate(names) if x in names[:i]]
        if key == "species_names" and dup:
            raise RestartError(f"'{path}': metadata '{key}' repeats {dup[0]!r}: each species name once")
        out.append(names)
    seed = meta.pop("seed", 0)
    if isinstance(seed, bool) or not isinstance(seed, int) or not 0 <= seed <= 2**64 - 1:
        raise RestartError(f"'{path}': metadata 'seed' = {seed!r}: allowed a whole number 0..{2**64 - 1}")
    return out[0], out[1], seed


def _vec3(name: str, v) -> Tuple[float, float, float]:
    try:
        out = tuple(float(x) for x in v)
    except (TypeError, ValueError):
        out = ()
    if len(out) != 3:
        raise ParameterError(f"parameter '{name}' = {v!r} is invalid: allowed three numbers (x, y, z)")
    return out  # type: ignore[return-value]


MAX_THREADS = 4096


def _f64(a, shape_last: Optional[int], name: str) -> np.ndarray:
    if np.iscomplexobj(a):
        raise ParameterError(f"'{name}' must hold real numbers, got complex ones")
    try:
        arr = np.ascontiguousarray(a, dtype=np.float64)
    except (TypeError, ValueError) as e:
        raise ParameterError(f"'{name}' must be an array of numbers: {e}") from None
    if shape_last is not None and (arr.ndim != 2 or arr.shape[1] != shape_last):
        raise ParameterError(f"'{name}' must be an (N, {shape_last}) array, got shape {arr.shape}")
    if shape_last is None and arr.ndim != 1:
        raise ParameterError(f"'{name}' must be a 1-d array, got shape {arr.shape}")
    return arr


def _view(b: bytes, dtype, cols: Optional[int] = None) -> np.ndarray:
    a = np.frombuffer(b, dtype=dtype).copy()
    return a.reshape(-1, cols) if cols else a


def _per_id(x, n: int, name: str) -> np.ndarray:
    """A vector per id: zeros for None, one (3,) vector repeated, or an (n, 3) array."""
    if x is None:
        return np.zeros((n, 3))
    arr = np.asarray(x, dtype=np.float64)
    if arr.shape == (3,):
        return np.ascontiguousarray(np.broadcast_to(arr, (n, 3)))
    if arr.shape != (n, 3):
        raise ParameterError(f"'{name}' must be one (3,) vector or one row per id ({n}, 3), got "
                             f"shape {arr.shape}")
    return np.ascontiguousarray(arr)


def _particle_ids(ids) -> List[int]:
    """Particle ids as a list of ints: one id or an iterable of them (a list, a set, a
    generator, a 1-D integer array; numpy integers mixed with ints)."""
    def bad(what: str) -> ParameterError:
        return ParameterError(f"'ids' must be particle ids (integers, as in Simulation.ids), one or "
                              f"an iterable of them; got {what}")

    if isinstance(ids, np.ndarray):
        if ids.ndim > 1 or (ids.size and ids.dtype.kind not in "iu"):
            raise bad(f"an array of {ids.dtype} with shape {ids.shape}")
        items = ids.reshape(-1).tolist()
    elif isinstance(ids, numbers.Integral):
        items = [ids]
    else:
        try:
            items = list(ids)
        except TypeError:
            raise bad(type(ids).__name__) from None
    for k, i in enumerate(items):
        if not isinstance(i, numbers.Integral) or isinstance(i, (bool, np.bool_)):
            raise bad(f"{i!r} ({type(i).__name__}) at position {k}")
        if not 0 <= i < 2**64:
            raise ParameterError(f"parameter 'ids[{k}]' = {int(i)} is invalid: allowed the id of a "
                                 "particle in the simulation (its `ids`, all >= 0 and < 2^64)")
    return [int(i) for i in items]


class Simulation:
    """A DEM simulation of spheres with Luding's contact law.

    box: ((xlo, ylo, zlo), (xhi, yhi, zhi)) in m; periodic: one bool or three; dt: time step in
    s (checked against the shortest contact duration when a run starts: dt > t_c/10 is refused
    unless allow_large_dt); seed: for everything random; threads: worker threads (results are
    bit-identical for any count); skin: Verlet skin in m (None: 10 % of the largest diameter);
    prune_skin: the force loop's list reach in m (0: automatic; see the property);
    track_losses: book the dissipation by mechanism at every step (see the property).
    """

    def __init__(
        self,
        box: Sequence[Sequence[float]],
        dt: float,
        periodic: Union[bool, Sequence[bool]] = True,
        seed: int = 0,
        threads: int = 1,
        skin: Optional[float] = None,
        allow_large_dt: bool = False,
        gravity: Sequence[float] = (0.0, 0.0, 0.0),
        prune_skin: float = 0.0,
        track_losses: bool = False,
        _core_sim: Any = None,
    ):
        if isinstance(periodic, (bool, np.bool_)):
            periodic = (bool(periodic),) * 3
        if isinstance(periodic, (str, bytes)) or not isinstance(periodic, (Sequence, np.ndarray)) or \
                len(tuple(periodic)) != 3 or not all(isinstance(p, (bool, np.bool_)) for p in periodic):
            raise ParameterError(f"parameter 'periodic' = {periodic!r} is invalid: allowed one bool or "
                                 "three (x, y, z)")
        seed = _whole_in("seed", seed, 0, 2**64 - 1)
        threads = _whole_in("threads", threads, 1, MAX_THREADS)
        gravity = _vec3("gravity", gravity)
        if _core_sim is None:
            try:
                lo, hi = (tuple(float(x) for x in v) for v in box)
            except (TypeError, ValueError):
                lo = hi = ()
            if len(lo) != 3 or len(hi) != 3:
                raise ParameterError("parameter 'box' must be ((xlo, ylo, zlo), (xhi, yhi, zhi)) in m")
            _core_sim = _core.CoreSimulation(lo, hi, tuple(bool(p) for p in periodic), _finite("dt", dt, "a finite number > 0 (s)"),
                                             int(seed))
            _core_sim.threads = int(threads)
            _core_sim.allow_large_dt = bool(allow_large_dt)
            _core_sim.gravity = tuple(float(g) for g in gravity)
            if skin is not None:
                _core_sim.skin = float(skin)
            if prune_skin:
                _core_sim.prune_skin = float(prune_skin)
            _core_sim.track_losses = bool(track_losses)
        self._core = _core_sim
        self.seed = int(seed)
        self.species_names: List[str] = []
        self.walls: List[Wall] = []
        self._ops: List[Tuple[str, Trigger, Any]] = []
        self.meta: Dict[str, Any] = {}

    # ---------------------------------------------------------------- set-up
    def add_species(self, name: str, material: Material) -> int:
        """A species with its material (also its contact material with itself, and with the
        species before it until set_pair_material says otherwise)."""
        if not isinstance(name, str) or not name:
            raise ParameterError(f"species name {name!r} is invalid: allowed a non-empty string")
        if name in self.species_names:
            raise ParameterError(f"species '{name}' exists already")
        if not isinstance(material, Material):
            raise ParameterError(f"the material of species '{name}' must be a sinterdem.Material, got "
                                 f"{type(material).__name__} (Material(**d) makes one from a dict)")
        idx = self._core.add_species(material.as_dict())
        self.species_names.append(name)
        return idx

    def _species_index(self, s: Union[int, str]) -> int:
        if isinstance(s, str):
            if s not in self.species_names:
                raise ParameterError(f"unknown species '{s}': known {self.species_names}")
            return self.species_names.index(s)
        n = len(self.species_names)
        if not n:
            raise StateError("no species yet: add one with add_species")
        if isinstance(s, bool) or not isinstance(s, numbers.Integral) or not 0 <= int(s) < n:
            allowed = "0 (the one species)" if n == 1 else f"0..{n - 1}"
            raise ParameterError(f"species index {s!r} is invalid: allowed {allowed} or a name of "
                                 f"{self.species_names}")
        return int(s)

    def set_pair_material(self, a: Union[int, str], b: Union[int, str], material: Material) -> None:
        """The contact material of species pair (a, b); contacts made from now on use it."""
        self._core.set_pair_material(self._species_index(a), self._species_index(b), _material(material).as_dict())

    def set_species_material(self, s: Union[int, str], material: Material) -> None:
        """A species' own material (density, background damping); masses follow the density.
        Its contact materials are set with set_pair_material."""
        self._core.set_species_material(self._species_index(s), _material(material).as_dict())

    def species_material(self, s: Union[int, str] = 0) -> Material:
        return Material(**self._core.species_material(self._species_index(s)))

    def check_time_step(self) -> None:
        """Raises TimeStepError if dt > t_c/10, or if dt is above half the explicit
        integrator's stability limit of a stiff or strongly damped pair (sqrt(k2/m_red) dt < 2,
        gamma_n dt/m_red < 2, and the same of the tangential, rolling and torsion springs and
        dashpots with their modes' masses, docs/engine.md), unless allow_large_dt. Runs check
        it when they start."""
        self._core.check_time_step()

    @property
    def allow_large_dt(self) -> bool:
        """Whether runs skip the time-step check (`check_time_step`)."""
        return bool(self._core.allow_large_dt)

    @allow_large_dt.setter
    def allow_large_dt(self, value: bool) -> None:
        self._core.allow_large_dt = bool(value)

    @property
    def track_losses(self) -> bool:
        """Whether each time step books its dissipation by mechanism (`losses()`, and the
        `dissipated_*` entries of `energies()`). Off by default: it evaluates every contact's
        law a second time. Switching it off keeps what was booked; a restart keeps both."""
        return bool(self._core.track_losses)

    @track_losses.setter
    def track_losses(self, value: bool) -> None:
        self._core.track_losses = bool(value)

    def losses(self) -> Dict[str, float]:
        """Energy dissipated while `track_losses` was on, J, booked where it happens: viscous
        (the dashpots of contacts, and of springs that stick), friction (springs that slip,
        and the springs' energy when a contact ends), plastic (the normal force's hysteresis
        loop, adhesive branch included) and background (background damping).
        Independent of the ledger's residual `energies()['dissipated']`: with tracking on
        from the first run, the two differ by the time integration's error, which shrinks
        with dt, plus what only the residual sees: edits of the state, and radius growth (the
        energy growth stores without work shows there as negative dissipation). A step that
        changes a contact's branch is booked to O(dt^2), with either sign, so friction and
        plastic may have negative steps; see docs/contact-law.md ("Energy")."""
        v, f, p, b = self._core.losses()
        return {"viscous": v, "friction": f, "plastic": p, "background": b, "total": v + f + p + b}

    def pair_material(self, a: Union[int, str] = 0, b: Union[int, str] = 0) -> Material:
        return Material(**self._core.pair_material(self._species_index(a), self._species_index(b)))

    def add_particles(self, positions, radii, species: Union[int, str, Sequence[int]] = 0, velocities=None) -> np.ndarray:
        """Adds spheres (positions (N,3) m, radii (N,) m); returns their ids."""
        pos = _f64(positions, 3, "positions")
        rad = np.asarray(radii, dtype=np.float64)
        if rad.ndim == 0:
            rad = np.full(len(pos), float(rad))
        if rad.shape != (len(pos),):
            raise ParameterError(f"'radii' must be one number or {len(pos)} radii (m), one per position; got shape {rad.shape}")
        rad = np.ascontiguousarray(rad)
        if not self.species_names:
            raise StateError("add a species (add_species) before adding particles")
        if isinstance(species, (str, numbers.Integral)):
            sp = np.full(len(pos), self._species_index(species), dtype=np.uint32)
        elif isinstance(species, np.ndarray) and species.dtype.kind in "iu" and species.ndim == 1:
            # an index array (a mixture's packing): checked at once, not one call per particle
            if len(species) != len(pos):
                raise ParameterError(f"'species' must be one species or {len(pos)} of them, one per "
                                     f"position; got {len(species)}")
            bad = np.flatnonzero((species < 0) | (species >= len(self.species_names)))
            if len(bad):
                try:
                    self._species_index(int(species[bad[0]]))
                except ParameterError as e:
                    raise ParameterError(f"parameter 'species[{bad[0]}]': {e}") from None
            sp = species.astype(np.uint32)
        else:
            given = list(species)
            if len(given) != len(pos):
                raise ParameterError(f"'species' must be one species or {len(pos)} of them, one per "
                                     f"position; got {len(given)}")
            sp = np.empty(len(given), dtype=np.uint32)
            for k, s in enumerate(given):
                try:
                    sp[k] = self._species_index(s)
                except ParameterError as e:
                    raise ParameterError(f"parameter 'species[{k}]': {e}") from None
        vel = None if velocities is None else _f64(velocities, 3, "velocities").tobytes()
        ids = self._core.add_particles(pos.tobytes(), rad.tobytes(), sp.tobytes(), vel)
        return np.asarray(ids, dtype=np.uint64)

    def remove_particles(self, ids) -> int:
        """Removes the particles with these ids (see `ids`; select them with numpy, e.g.
        ``sim.ids[sim.positions[:, 2] > h]``) and returns how many went. The contacts between
        the others keep their history and every other particle keeps its id; the removed
        particles' kinetic, elastic and gravitational energy leave the ledger as an edit (it
        shows in the dissipation, a residual). An id not in the simulation is refused, and
        nothing is removed."""
        return self._core.remove_particles(_particle_ids(ids))

    def freeze(self, ids, velocity=None, spin=None) -> int:
        """Freezes the particles with these ids (as `remove_particles` takes them) and returns
        how many were not frozen before. A frozen particle is not integrated: forces, torques
        and gravity no longer change its motion, while its contacts push on the others with
        their full law (a rough wall or a fixed base made of particles; it counts in the
        stress's contact part and coordination like any other; the kinetic stress and the
        kinetic energy are those of the free particles). By default it is stopped and stays
        where it is. With `velocity` (m/s) and `spin` (rad/s), one (3,) vector for all or one
        row per id (an id given twice takes its last row; one of the two left out is zero,
        also for a particle frozen moving before), it moves at them instead (a plate that shears or an indenter made of
        particles; MercuryDPM's fixed particles with a velocity, LAMMPS's fix move linear): it
        goes through periodic boundaries and may leave a closed box (an error, as for any
        particle), and the work its drive does against the force and torque on it enters
        `energies()['external_work']` (also `drive_work`). Setting a frozen particle's
        velocity or spin through `velocities` or `angular_velocities` to anything but the
        value it was frozen with is refused; freeze it again to change it. Freezing a moving
        particle is an edit: the kinetic energy it had leaves the ledger (it shows in
        `energies()['dissipated']`, not in `losses()`); so is changing a frozen particle's
        motion (the forces are evaluated anew at it) and unfreezing a moving one (its kinetic
        energy enters the ledger). The time-step check counts a frozen
        particle as an infinite mass against a free one, and no pair of frozen ones. A
        restart keeps the flags and the motions."""
        ids = _particle_ids(ids)
        if velocity is None and spin is None:
            return self._core.set_frozen(ids, True)
        rows = [_per_id(x, len(ids), name) for x, name in ((velocity, "velocity"), (spin, "spin"))]
        return self._core.set_frozen_motion(ids, rows[0].tobytes(), rows[1].tobytes())

    def unfreeze(self, ids) -> int:
        """Frees frozen particles; returns how many changed. They move on from the velocity
        and spin they had: from rest, or from the motion they were frozen with (its kinetic
        energy then enters the ledger, an edit)."""
        return self._core.set_frozen(_particle_ids(ids), False)

    def set_external_force(self, ids, force=None, torque=None) -> int:
        """Sets a constant external force (N) and torque (N m) on the particles with these ids
        (as `remove_particles` takes them), one (3,) vector for all or one row per id; they
        replace what was set before (the last forces change by the difference: no contact is
        evaluated anew, so setting the same loads changes nothing), and None or zero removes
        it. For a point load, a body
        force of one's own (magnetic, electrostatic, buoyancy), or forces from a fluid solver
        set between runs (LAMMPS's fix addforce, YADE's permanent forces). They act from the
        next step on, with the contact forces, gravity and damping; their work (at the
        half-step velocities the drift uses, exact for a constant force) enters
        `energies()['external_work']` (also `external_force_work`). Returns how many particles
        carry an external force or torque afterwards. Restarts keep them."""
        ids = _particle_ids(ids)
        rows = [_per_id(x, len(ids), name) for x, name in ((force, "force"), (torque, "torque"))]
        return self._core.set_external_force(ids, rows[0].tobytes(), rows[1].tobytes())

    @property
    def external_forces(self) -> np.ndarray:
        """(N, 3) external forces, N, in the storage order (`set_external_force`; zeros where
        none is set)."""
        return _view(self._core.external_forces()[0], np.float64, 3)

    @property
    def external_torques(self) -> np.ndarray:
        """(N, 3) external torques, N m, in the storage order (`set_external_force`)."""
        return _view(self._core.external_forces()[1], np.float64, 3)

    @property
    def external_force_work(self) -> float:
        """Work done by the external forces and torques since the start, J (part of
        `energies()['external_work']`)."""
        return self._core.external_force_work()

    @property
    def strain_rate(self) -> np.ndarray:
        """(3,) true strain rate of the box per axis, 1/s: while it is nonzero the periodic box
        deforms, each length L' = e L (L = L_0 exp(e t); negative compresses), and every
        position with it, affinely about the box's lower corner (as LAMMPS's `fix deform ...
        remap x` or MercuryDPM's deforming periodic box; YADE's Peri cell). Velocities stay the
        particles' own, relative to that flow: each contact's dashpots and springs see the
        flow's part of its relative velocity too, and the kinetic energy and stress are those
        of the motion relative to the flow. The flow's own inertia (forces of order m e v) is
        left out, as in quasi-static periodic compression: keep e t_c small (a rate that
        strains the box by more than 1e-3 in one step is refused unless allow_large_dt, and a
        step that would shrink it below the minimum image's 2 (2 a_max + skin) is refused
        before it moves anything, naming the rate; gravity along a deforming axis lifts the
        particles at the box's expense, booked in `box_work`). Only periodic
        axes deform; walls (whose planes contain the periodic axes) stretch with the box,
        their surface moving with the flow and their area following the box, so a servo wall
        keeps its stress while the sample is squeezed sideways. Setting a new rate makes the next step
        evaluate the forces anew (their dashpots change). Its work is `box_work`; restarts
        keep rate and work. Set it between runs to control the stress (`box_servo`)."""
        return np.array(self._core.strain_rate())

    @strain_rate.setter
    def strain_rate(self, rate) -> None:
        self._core.set_strain_rate(_vec3("strain_rate", rate))

    @property
    def shear_rate(self) -> np.ndarray:
        """(3,) shear rates of the periodic box, (dv_x/dy, dv_x/dz, dv_y/dz), 1/s: the
        velocity gradient's part above its diagonal (`strain_rate` is the diagonal). While one
        is nonzero the flow u = G (x - lo) tilts the cell (`tilt`, LAMMPS's xy, xz, yz) and maps
        every position with it, as `strain_rate` does: a steady rate is simple shear with
        Lees-Edwards images, the cell flipping to the same lattice of images tilted the other
        way each time a tilt passes half its edge. Velocities are the particles' own,
        relative to the flow (SLLOD without its inertia term: keep g t_c small; more than 1e-3
        of strain per step is refused unless allow_large_dt), each contact sees the flow's
        part of its relative velocity, and the work is booked in `box_work`. The cell's widths
        across its faces must hold the minimum image's 2 (2 a_max + skin) at the largest tilt
        before a flip (a cube: 0.89 of its side), or the rate is refused. A tilt needs
        both of its axes periodic (xy: x and y); walls normal to the third axis stay (the
        bulk of a shear cell between a floor and a lid). The shear stress is `stress()[0, 1]`
        (xy) and so on."""
        return np.array(self._core.shear_rate())

    @shear_rate.setter
    def shear_rate(self, rate) -> None:
        self._core.set_shear_rate(_vec3("shear_rate", rate))

    @property
    def shear_strain(self) -> np.ndarray:
        """(3,) the shear rates' time integrals since the start, (xy, xz, yz): the shear
        strain, which the cell's `tilt` / edge length shows only up to its flips."""
        return np.array(self._core.shear_strain())

    @property
    def tilt(self) -> np.ndarray:
        """(3,) the periodic cell's tilt factors (xy, xz, yz), m: its edges are (L_x, 0, 0),
        (xy, L_y, 0) and (xz, yz, L_z), with (L_x, L_y, L_z) = hi - lo; zeros for a
        rectangular box. Only `shear_rate` changes them."""
        return np.array(self._core.tilt())

    @property
    def box_work(self) -> float:
        """Work done on the particles by the box's deformation since the start, J: minus the
        sum over contacts of f . (e (x) r) dt, by the trapezoidal rule (part of
        `energies()['external_work']`): -V sigma : e dt for the contact stress (positive in
        compression, so compressing, e < 0, puts work in)."""
        return self._core.box_work()

    @property
    def drive_work(self) -> float:
        """Work done by the drives of moving frozen particles since the start, J: minus the
        force and torque on them along their motion (their contacts', and gravity,
        background damping and external forces on them), by the trapezoidal rule over each step (part of
        `energies()['external_work']`)."""
        return self._core.drive_work()

    @property
    def frozen(self) -> np.ndarray:
        """(N,) bool, in the storage order: which particles are frozen (`freeze`)."""
        return _view(self._core.frozen(), np.uint8).astype(bool)

    def add_wall(
        self, normal, point, material: Material, motion: Motion = Fixed(), name: Optional[str] = None,
        area: Optional[float] = None,
    ) -> Wall:
        """A planar wall through `point` with `normal` pointing into the domain."""
        if name is not None and any(w.name == name for w in self.walls):
            raise ParameterError(f"wall name {name!r} is taken: each wall needs its own name "
                                 f"(taken: {[w.name for w in self.walls]})")
        # (the core checks everything before it makes the wall: a refusal leaves none behind)
        idx = self._core.add_wall(_vec3("normal", normal), _vec3("point", point), _material(material).as_dict(),
                                  _motion_pair(motion), area=None if area is None else _finite("area", area))
        w = Wall(self, idx, name or f"wall{idx}")
        self._warn_late_wall(w)
        self.walls.append(w)
        return w

    def add_cylinder(
        self, axis: Union[int, str], point, radius: float, material: Material, inside: bool = True,
        motion: Motion = Fixed(), spin: float = 0.0, name: Optional[str] = None, area: Optional[float] = None,
    ) -> Wall:
        """A circular cylinder of `radius` about the line through `point` along box axis `axis`
        (0/1/2 or 'x'/'y'/'z'): the particles `inside` it (a die, a drum, a triaxial cell) or
        outside it (a post). Its `motion` moves its surface along the normal into the domain (a
        servo on it holds a confining pressure); `spin` turns it about its axis, rad/s
        (right-handed), a rotating drum. The two axes across it must be bounded, and an inside
        cylinder must fit in the box across them. Contacts take it as locally flat (d* = 2a, as
        for a plane): for radii well above the particles'."""
        ax = {"x": 0, "y": 1, "z": 2}.get(axis, axis) if isinstance(axis, str) else axis
        if not isinstance(ax, (int, np.integer)) or isinstance(ax, bool) or not 0 <= ax <= 2:
            raise ParameterError(f"cylinder axis {axis!r} is invalid: allowed 0, 1, 2 or 'x', 'y', 'z'")
        if name is not None and any(w.name == name for w in self.walls):
            raise ParameterError(f"wall name {name!r} is taken: each wall needs its own name "
                                 f"(taken: {[w.name for w in self.walls]})")
        idx = self._core.add_cylinder(int(ax), _vec3("point", point), _finite("radius", radius),
                                      _flag("inside", inside),
                                      _material(material).as_dict(), _motion_pair(motion), spin=_finite("spin", spin),
                                      area=None if area is None else _finite("area", area))
        w = Wall(self, idx, name or f"wall{idx}")
        self._warn_late_wall(w)
        self.walls.append(w)
        return w

    def _warn_late_wall(self, w: Wall) -> None:
        for kind, _, op in self._ops:
            if kind == "writer" and getattr(op, "records_walls", False):
                warnings.warn(f"wall {w.name!r} is added after a Thermo writer was created: that file has "
                              "no columns for it (a CSV's columns are fixed); create the Thermo after the walls",
                              stacklevel=3)

    def wall(self, name: str) -> Wall:
        for w in self.walls:
            if w.name == name:
                return w
        raise ParameterError(f"unknown wall '{name}': known {[w.name for w in self.walls]}")

    # ---------------------------------------------------------------- operations
    def add_writer(self, writer: Any, trigger: Trigger) -> None:
        """A writer (an object with write(sim), optional flush()/close()) run when triggered.
        Writers only read the state."""
        if not callable(getattr(writer, "write", None)):
            raise ParameterError(f"writer = {writer!r} is invalid: allowed an object with a write(sim) method "
                                 "(Thermo, VTKSeries, ...)")
        _check_trigger(trigger)
        self._ops.append(("writer", trigger, writer))

    def add_updater(self, updater: Callable[["Simulation"], None], trigger: Trigger) -> None:
        """An updater (a callable that may change the state) run when triggered."""
        if not callable(updater):
            raise ParameterError(f"updater = {updater!r} is invalid: allowed a callable f(sim)")
        _check_trigger(trigger)
        self._ops.append(("updater", trigger, updater))

    def remove(self, op: Any) -> None:
        self._ops = [o for o in self._ops if o[2] is not op]

    def _run_ops(self) -> None:
        for kind, trig, op in self._ops:
            if trig(self):
                if kind == "writer":
                    op.write(self)
                else:
                    op(self)

    def _flush(self) -> None:
        for kind, _, op in self._ops:
            f = getattr(op, "flush", None)
            if kind == "writer" and callable(f):
                f()

    def close(self) -> None:
        """Closes the writers added with `add_writer` (their files complete) and removes them.
        The state stays usable; `with Simulation(...) as sim:` calls this at the end."""
        writers = [op for kind, _, op in self._ops if kind == "writer"]
        self._ops = [o for o in self._ops if o[0] != "writer"]
        for w in writers:
            f = getattr(w, "close", None)
            if callable(f):
                f()

    def __enter__(self) -> "Simulation":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def box_servo(self, target, steps: int, max_rate: float, every: int = 50, gain=None) -> np.ndarray:
        """Drives the periodic box towards a normal stress (Pa, compressive positive; one
        number for all three axes, or one per axis, None for an axis whose length stays):
        `steps` steps in runs of `every`, after each of which every servoed axis gets the
        strain rate gain (sigma_kk - target_k), clipped to +-`max_rate` (1/s), so a sample
        below its target is compressed and one above it expands. The default gain,
        max_rate / |target|, gives the full rate at an error of the whole target; the rate
        is left at its last value (set `strain_rate = 0` to hold the box). Its work is
        `box_work`. Keep max_rate t_c small (quasi-static) and `every` short against the
        sample's response. Returns the stress's diagonal at the end."""
        steps, every = _count("steps", steps), _count("every", every)
        if every < 1:
            raise ParameterError(f"parameter 'every' = {every} is invalid: allowed a whole number >= 1")
        servo = self._box_servo_setup(target, max_rate, gain)
        done = 0
        while done < steps:
            self._box_servo_step(servo)
            chunk = min(every, steps - done)
            self.run(chunk)
            done += chunk
        return np.diag(self.stress())

    def _box_servo_setup(self, target, max_rate, gain=None):
        """(targets per axis or None, gain, max_rate), checked (`box_servo`)."""
        rate_max = _finite("max_rate", max_rate)
        if not rate_max > 0.0:
            raise ParameterError(f"parameter 'max_rate' = {max_rate!r} is invalid: allowed a finite number > 0 (1/s)")
        goals = list(target) if np.ndim(target) else [target] * 3
        if len(goals) != 3:
            raise ParameterError(f"parameter 'target' = {target!r} is invalid: allowed one number or three (None: not servoed)")
        per = self.box[2]
        for k, g in enumerate(goals):
            if g is None:
                continue
            goals[k] = _finite(f"target[{k}]", g)
            if not per[k]:
                raise ParameterError(f"parameter 'target[{k}]' = {g!r} is invalid: allowed None (axis {k} is bounded: use a servo wall)")
        if all(g is None for g in goals):
            raise ParameterError(f"parameter 'target' = {target!r} is invalid: allowed at least one axis with a number")
        if gain is None:
            scale = max(abs(g) for g in goals if g is not None)
            if scale == 0.0:
                raise ParameterError("parameter 'gain' = None is invalid: allowed a number > 0 (1/(Pa s)) when every target is 0")
            gain = rate_max / scale
        g = _finite("gain", gain)
        if not g > 0.0:
            raise ParameterError(f"parameter 'gain' = {gain!r} is invalid: allowed a finite number > 0 (1/(Pa s))")
        return goals, g, rate_max

    def _box_servo_step(self, servo) -> None:
        """Sets each servoed axis's strain rate from the stress now (`box_servo`)."""
        goals, gain, rate_max = servo
        sigma = np.diag(self.stress())
        self.strain_rate = [0.0 if g is None else float(np.clip(gain * (sigma[k] - g), -rate_max, rate_max))
                            for k, g in enumerate(goals)]

    def run(self, steps: int, signal_check: int = 1000) -> None:
        """Advances `steps` steps (GIL released in the core), running triggered operations.
        On an error the writers are flushed first, so nothing already computed is lost."""
        steps, signal_check = _count("steps", steps), _count("signal_check", signal_check)
        if steps >= 2**63 or signal_check >= 2**63:
            name, v = ("steps", steps) if steps >= 2**63 else ("signal_check", signal_check)
            raise ParameterError(f"parameter '{name}' = {v} is invalid: allowed a whole number >= 0 and < 2^63")
        end = self.step + steps
        if steps and self.meta.get("energy_zero") is None:
            self.energies()  # the ledger counts from the state the first run starts from
        try:
            while self.step < end:
                nxt = end
                for _, trig, _ in self._ops:
                    s = trig.next_step(self.step)
                    if s is not None:
                        nxt = min(nxt, s)
                done = False
                try:
                    self._core.run(nxt - self.step, signal_check)
                    # (an interrupt must not fall between two of a step's operations)
                    if self._ops:
                        with defer_signals():
                            self._run_ops()
                            done = True  # (inside: a deferred signal is raised on leaving)
                    done = True
                except KeyboardInterrupt:
                    # the core stops after whole steps; when that is the step something is
                    # due at, it runs first, as without the interrupt, so a restart written
                    # now continues the same series (it once lost that step's row); so does
                    # an interrupt that came between the core's return and the operations
                    if self.step == nxt and not done:
                        with defer_signals():
                            self._run_ops()
                    raise
        except BaseException:
            self._flush()
            raise

    def run_until(self, condition: Callable[["Simulation"], bool], max_steps: int, check_every: int = 100) -> bool:
        """Runs until `condition(sim)` is true (checked every `check_every` steps) or
        `max_steps` have passed; returns whether the condition was met."""
        end = self.step + _count("max_steps", max_steps)
        every = _count("check_every", check_every)
        if every < 1:
            raise ParameterError(f"parameter 'check_every' = {check_every!r} is invalid: allowed a whole number >= 1")
        while self.step < end:
            self.run(min(every, end - self.step))
            if condition(self):
                return True
        return False

    # ---------------------------------------------------------------- state
    @property
    def n(self) -> int:
        return self._core.n()

    @property
    def time(self) -> float:
        return self._core.time

    @property
    def step(self) -> int:
        return self._core.step

    @property
    def dt(self) -> float:
        return self._core.dt

    @dt.setter
    def dt(self, v: float) -> None:
        self._core.dt = float(v)

    @property
    def threads(self) -> int:
        return self._core.threads

    @threads.setter
    def threads(self, t: int) -> None:
        self._core.threads = _whole_in("threads", t, 1, MAX_THREADS)

    @property
    def skin(self) -> float:
        """Verlet skin, m: the neighbour list holds the pairs within a_i + a_j + skin and is
        rebuilt when a particle has moved half of it (setting it rebuilds the list)."""
        return self._core.skin

    @skin.setter
    def skin(self, v: float) -> None:
        self._core.skin = float(v)

    @property
    def prune_skin(self) -> float:
        """Gap below which a listed pair stays in the force loop's list, m (dynamic pruning,
        re-pruned when a particle has moved half of it). 0, the default, chooses it: an eighth
        of the skin, widened up to a half (then no pruning until the next rebuild) when prunes
        come within 16 steps of each other. At least the skin: no pruning. Results are
        bit-identical for any value; only the cost changes."""
        return self._core.prune_skin

    @prune_skin.setter
    def prune_skin(self, v: float) -> None:
        self._core.prune_skin = float(v)

    @property
    def neighbor_list(self) -> Dict[str, int]:
        """Counts of the neighbour search: rebuilds and prunes so far, the Verlet list's
        pairs (candidates) and the force loop's list (listed)."""
        c = self._core
        return {"rebuilds": c.rebuilds, "prunes": c.prunes, "candidates": c.n_candidates(),
                "listed": c.n_pairs_listed()}

    @property
    def isa(self) -> str:
        """The force loop's instruction set ("avx512", "avx2" or "portable"): the best this CPU
        has, or the one named by the environment variable SINTERDEM_SIMD. All give the same
        bits."""
        return self._core.isa

    @property
    def growth_rate(self) -> float:
        """g_r in da/dt = g_r a (all radii grow, masses follow), 1/s."""
        return self._core.growth_rate

    @growth_rate.setter
    def growth_rate(self, g: float) -> None:
        self._core.growth_rate = float(g)

    @property
    def gravity(self) -> np.ndarray:
        return np.array(self._core.gravity)

    @gravity.setter
    def gravity(self, g) -> None:
        self._core.gravity = _vec3("gravity", g)

    @property
    def box(self) -> Tuple[np.ndarray, np.ndarray, Tuple[bool, bool, bool]]:
        lo, hi, per = self._core.box_bounds
        return np.array(lo), np.array(hi), tuple(per)

    @property
    def positions(self) -> np.ndarray:
        """(N, 3) m, wrapped into the box along periodic axes: a copy in the storage order, which
        a run's list rebuild changes (runs, `prepare`, `heal`, adding or removing particles;
        never a compute or an edit): read again after a run; `by_id` gives id order."""
        return _view(self._core.positions(), np.float64, 3)

    @positions.setter
    def positions(self, v) -> None:
        self._core.set_positions(_f64(v, 3, "positions").tobytes())

    @property
    def images(self) -> np.ndarray:
        """(N, 3) int32 periodic image flags, in the storage order: how many box lengths each
        particle has been wrapped by along each axis (as LAMMPS's image flags; in a tilted
        cell, how many of its edge vectors). A position set or added outside the box counts its
        wraps too (up to 1e9 box lengths)."""
        return _view(self._core.images(), np.uint32, 3).view(np.int32)

    @property
    def unwrapped_positions(self) -> np.ndarray:
        """(N, 3) m: positions + images x box lengths, continuous across periodic boundaries
        (displacements, diffusion, gravity's energy); in a tilted cell (`tilt`), + the images'
        whole edge vectors."""
        lo, hi, _ = self.box
        l = hi - lo
        n = self.images.astype(np.float64)
        xy, xz, yz = self.tilt
        u = self.positions + n * l
        if xy or xz or yz:
            u[:, 0] += n[:, 1] * xy + n[:, 2] * xz
            u[:, 1] += n[:, 2] * yz
        return u

    @property
    def velocities(self) -> np.ndarray:
        return _view(self._core.velocities(), np.float64, 3)

    @velocities.setter
    def velocities(self, v) -> None:
        self._core.set_velocities(_f64(v, 3, "velocities").tobytes())

    @property
    def angular_velocities(self) -> np.ndarray:
        return _view(self._core.angular_velocities(), np.float64, 3)

    @angular_velocities.setter
    def angular_velocities(self, v) -> None:
        self._core.set_angular_velocities(_f64(v, 3, "angular_velocities").tobytes())

    @property
    def forces(self) -> np.ndarray:
        return _view(self._core.forces(), np.float64, 3)

    @property
    def torques(self) -> np.ndarray:
        return _view(self._core.torques(), np.float64, 3)

    @property
    def radii(self) -> np.ndarray:
        return _view(self._core.radii(), np.float64)

    @radii.setter
    def radii(self, v) -> None:
        self._core.set_radii(_f64(v, None, "radii").tobytes())

    @property
    def masses(self) -> np.ndarray:
        return _view(self._core.masses(), np.float64)

    @property
    def ids(self) -> np.ndarray:
        """Stable particle ids (the arrays are in cell order, which changes at rebuilds)."""
        return _view(self._core.ids(), np.uint64)

    @property
    def species(self) -> np.ndarray:
        return _view(self._core.species(), np.uint32)

    def by_id(self, array: np.ndarray) -> np.ndarray:
        """Reorders a per-particle array into id order."""
        a = np.asarray(array)
        if a.ndim == 0 or len(a) != self.n:
            raise ParameterError(f"by_id: the array has {len(a) if a.ndim else 'no'} rows for {self.n} "
                                 "particles (a per-particle array in the storage order)")
        return a[np.argsort(self.ids, kind="stable")]

    # ---------------------------------------------------------------- computes
    def prepare(self) -> None:
        """Builds the neighbour list and forces of the current state and keeps that evaluation
        as a zero-length step would (a contact pressed here keeps its delta_max when the state
        is edited again). Computes do this by themselves, provisionally: a run, a heal or this
        keeps their evaluation, a further edit puts the contact history back as it was, so a
        compute between two edits leaves no trace in what follows. Like a run, this may
        reorder the particles in the storage (computes never do)."""
        self._core.prepare()

    def contact_duration(self) -> float:
        """Shortest contact duration t_c of any pair that can form, s; inf where none can (a
        single particle and no wall): then give dt yourself."""
        return self._core.contact_duration()

    def kinetic_energy(self) -> float:
        t, r = self._core.kinetic_energy()
        return t + r

    def energies(self) -> Dict[str, float]:
        """The energy ledger, J: kinetic (translation, rotation), elastic (contacts), gravity
        (at the unwrapped positions, so falling through a periodic boundary is no loss),
        work done by the walls, by the drives of moving frozen particles (`freeze`; the
        kinetic energy is the free particles') and by external forces (`set_external_force`),
        and dissipated = work - change of the others: a residual,
        which balances the books by definition. It counts plastic, frictional and viscous
        losses together, and whatever else changes the energy outside the equations of
        motion: an edit of velocities, positions or radii, and radius growth (the elastic
        energy it creates and the kinetic energy of the mass it adds at unchanged velocity
        appear as negative dissipation while radii grow). The ledger starts from the state
        the first `run` starts from (or the first call of this, if earlier), so an edit
        before that is outside it. A wall's work is the trapezoidal sum of its force over its
        moves. What checks it: the test suite's conservative cases, where the residual must
        vanish at second order in dt, and damped ones, where it must never decrease, and with
        `track_losses` the losses booked by mechanism: dissipated_viscous, _friction,
        _plastic and _background (`losses()`; zero while tracking has never been on)."""
        t, r = self._core.kinetic_energy()
        el = self._core.elastic_energy()
        grav = self._core.gravity_energy()
        work = self._core.external_work()
        e0 = self.meta.setdefault("energy_zero", None)
        losses = self.losses()
        total = t + r + el + grav
        if e0 is None:
            self.meta["energy_zero"] = e0 = total - work
        return {
            "kinetic_translation": t,
            "kinetic_rotation": r,
            "kinetic": t + r,
            "elastic": el,
            "gravity": grav,
            "external_work": work,
            "dissipated": e0 + work - total,
            **{f"dissipated_{k}": x for k, x in losses.items() if k != "total"},
        }

    def stress(self, part: str = "total", region=None) -> np.ndarray:
        """Stress tensor (3, 3), Pa, positive in compression: 'contact', 'kinetic' or 'total'.
        With `region` = (lo, hi), two corners of an axis-aligned box (m): the stress of the
        particles whose centres lie in lo <= x < hi over the box's volume (each particle's
        share as in `particle_stress`; regions that tile the sample sum, volume-weighted, to
        the whole sample's stress). Along a periodic axis the box may cross the boundary."""
        if part not in ("contact", "kinetic", "total"):
            raise ParameterError(f"parameter 'part' = {part!r} is invalid: allowed 'contact', 'kinetic' or 'total'")
        if region is not None:
            inside, volume = self._in_region(region)
            return self.particle_stress(part)[inside].sum(axis=0) / volume
        c, k = self._core.stress()
        c, k = np.array(c).reshape(3, 3), np.array(k).reshape(3, 3)
        return {"contact": c, "kinetic": k, "total": c + k}[part]

    def particle_stress(self, part: str = "total") -> np.ndarray:
        """Each particle's share of the stress times the volume, (N, 3, 3), N m, in storage
        order (LAMMPS's stress/atom, compressive positive): a contact's l (x) f split at the
        contact point (the middle of the overlap), wall contacts to their particle, and
        m v' (x) v' with v' relative to the mean velocity. Its sum over all particles divided
        by `volume()` is `stress()`. Divide by a particle's Voronoi volume for a local field.
        A particle's tensor is not symmetrised: with friction its antisymmetric part is minus
        its contact torque; rolling and torsion couples are not in it."""
        if part not in ("contact", "kinetic", "total"):
            raise ParameterError(f"parameter 'part' = {part!r} is invalid: allowed 'contact', 'kinetic' or 'total'")
        c, k = self._core.particle_stress()
        c, k = np.array(c).reshape(-1, 3, 3), np.array(k).reshape(-1, 3, 3)
        return {"contact": c, "kinetic": k, "total": c + k}[part]

    def _in_region(self, region) -> Tuple[np.ndarray, float]:
        """Which particles' centres lie in the box (lo, hi), and its volume. Along a periodic
        axis the box may cross the boundary (it is taken modulo the box length, at most one
        length wide), as the centres are wrapped into the box."""
        try:
            lo, hi = (np.asarray(c, dtype=np.float64).reshape(3) for c in region)
        except (TypeError, ValueError):
            raise ParameterError(f"parameter 'region' = {region!r} is invalid: allowed (lo, hi), two "
                                 "corners of a box, 3 numbers each (m)") from None
        with np.errstate(over="ignore", under="ignore", invalid="ignore"):  # refused below
            width = hi - lo
            volume = float(np.prod(width))
        if not (np.isfinite(lo).all() and np.isfinite(hi).all() and (width > 0).all()
                and 0.0 < volume < math.inf):
            raise ParameterError(f"parameter 'region' = ({lo.tolist()}, {hi.tolist()}) is invalid: allowed "
                                 "finite corners with hi > lo along every axis and a finite, nonzero volume (m)")
        box_lo, box_hi, periodic = self.box
        x = self.positions
        if np.any(self.tilt):
            return self._in_region_tilted(lo, hi, width, box_lo, box_hi, periodic, x), volume
        inside = np.ones(len(x), dtype=bool)
        for k in range(3):
            if periodic[k]:
                length = box_hi[k] - box_lo[k]
                if width[k] > length:
                    raise ParameterError(f"parameter 'region' is {width[k]} m wide along periodic axis {k}: "
                                         f"allowed at most the box length {length} m")
                inside &= np.mod(x[:, k] - lo[k], length) < width[k]
            else:
                inside &= (x[:, k] >= lo[k]) & (x[:, k] < hi[k])
        return inside, volume

    def _in_region_tilted(self, lo, hi, width, box_lo, box_hi, periodic, x) -> np.ndarray:
        """`_in_region` in a tilted cell: a centre is in the box when one of its images (whole
        edge vectors, `tilt`) is; the centres are first wrapped into the cell."""
        length = box_hi - box_lo
        for k in range(3):
            if periodic[k] and width[k] > length[k]:
                raise ParameterError(f"parameter 'region' is {width[k]} m wide along periodic axis {k}: "
                                     f"allowed at most the box length {length[k]} m")
        xy, xz, yz = self.tilt
        h = np.array([[length[0], xy, xz], [0.0, length[1], yz], [0.0, 0.0, length[2]]])
        s = np.linalg.solve(h, (x - box_lo).T).T
        for k in range(3):
            if periodic[k]:
                s[:, k] -= np.floor(s[:, k])
        x0 = box_lo + s @ h.T
        inside = np.zeros(len(x), dtype=bool)
        span = [(-1, 0, 1) if periodic[k] else (0,) for k in range(3)]
        for n in itertools.product(*span):
            xi = x0 + h @ np.array(n, dtype=np.float64)
            inside |= np.all((xi >= lo) & (xi < hi), axis=1)
        return inside

    def pressure(self) -> float:
        return float(np.trace(self.stress())) / 3.0

    def volume(self) -> float:
        """Sample volume, m^3: per axis between opposite axis-aligned walls, else the box
        (one such wall alone does not bound it, as over a gravity bed), cut by every tilted
        wall's plane (a hopper's sides, an incline), on the side its normal points to."""
        return self._core.volume()

    def volume_fraction(self) -> float:
        """Solid fraction sum (4/3) pi a^3 / volume(): overlaps are counted twice and caps
        beyond a wall are counted (both small at the overlaps of a DEM packing)."""
        return self._core.volume_fraction()

    def coordination(self, min_contacts: int = 4) -> Dict[str, float]:
        """C = 2 N_c / N (particle contacts), and C* without rattlers (fewer than
        `min_contacts` contacts, walls counted, removed iteratively)."""
        c, cs, nr = self._core.coordination(_whole_in("min_contacts", min_contacts, 0, 2**32 - 1))
        return {"C": c, "C_no_rattlers": cs, "rattlers": nr}

    def extent(self, axis: int) -> float:
        """The sample's extent along `axis` (0, 1, 2), m: between opposite walls, else the box."""
        return self._core.extent(_whole_in("axis", axis, 0, 2))

    def contacts(self) -> Dict[str, np.ndarray]:
        """Active contacts: i, j (particle indices; walls have is_wall = 1 and j = 2^32-1-w),
        overlap [m], f_n [N] (normal force on i, positive = repulsion), f_t [N], f_hys, f_min
        (tensile limit of the current line), delta_max, delta_0 [m], kc [N/m], healed, and
        vectors (M, 3): force (on i, N) and normal (unit, from j to i; a wall's normal,
        towards i). A law without normal history (k1 = k2 with
        coulomb="abs_normal_force") keeps delta_max at 0 and kc at its value when the contact
        formed (docs/contact-law.md)."""
        d = self._core.contacts()
        out: Dict[str, np.ndarray] = {}
        for k, v in d.items():
            if k in ("i", "j", "is_wall", "healed"):
                a = _view(v, np.uint32)
                out[k] = a.astype(bool) if k in ("is_wall", "healed") else a
            elif k in ("force", "normal"):
                out[k] = _view(v, np.float64, 3)
            else:
                out[k] = _view(v, np.float64)
        return out

    def contacts_per_particle(self) -> np.ndarray:
        return _view(self._core.contacts_per_particle(), np.uint32)

    # ---------------------------------------------------------------- healing
    def heal(self, kc: float, where: str = "all", fraction: float = 0.0, walls: bool = False,
             new_contacts: bool = False) -> int:
        """Self-healing: sets the adhesion stiffness kc [N/m] at existing contacts (history
        kept). where='all' (global healing) or 'near_tensile_limit' (contacts in tension with
        f_hys <= fraction * f_min). walls=True heals the particle-wall contacts as well (the
        default heals particle pairs only: wall adhesion is a property of the boundary).
        new_contacts=True makes kc the material value too (of the particle pairs, and with
        walls=True of every wall with every species), so contacts formed later are healed as
        well. Returns how many contacts healed."""
        kc, fraction = _finite("kc", kc), _finite("fraction", fraction)
        walls, new_contacts = _flag("walls", walls), _flag("new_contacts", new_contacts)
        n = self._core.heal(kc, where, fraction, walls)
        if new_contacts:
            for a in range(len(self.species_names)):
                for b in range(a, len(self.species_names)):
                    self.set_pair_material(a, b, self.pair_material(a, b).replace(kc=float(kc)))
            if walls:
                for w in self.walls:
                    for s in range(len(self.species_names)):
                        w.set_material(w.material(s).replace(kc=float(kc)), s)
        return n

    # ---------------------------------------------------------------- restarts
    def _meta_bytes(self) -> bytes:
        meta = dict(self.meta)
        meta["species_names"] = self.species_names
        meta["walls"] = [w.name for w in self.walls]
        meta["seed"] = self.seed
        return json.dumps(meta).encode()

    def save(self, path: Union[str, os.PathLike]) -> None:
        """Writes an exact restart (atomically: a temporary file, then a rename)."""
        data = self._core.to_restart(self._meta_bytes())
        try:
            atomic_write(path, data)
        except OSError as e:
            raise RestartError(f"cannot write restart file '{os.fspath(path)}': {e.strerror or e}") from e

    @classmethod
    def load(cls, path: Union[str, os.PathLike], threads: int = 1) -> "Simulation":
        """Reads a restart; continuing from it is bit-identical to running straight through."""
        try:
            with open(path, "rb") as f:
                data = f.read()
        except OSError as e:
            raise RestartError(f"restart file '{path}': {e.strerror}") from e
        try:
            core, meta_b = _core.CoreSimulation.from_restart(data, _whole_in("threads", threads, 1, MAX_THREADS))
        except RestartError as e:
            raise RestartError(f"'{path}': {e}") from None
        try:
            meta = json.loads(bytes(meta_b).decode() or "{}")
        except ValueError:
            raise RestartError(f"'{path}': metadata is not valid JSON") from None
        species, walls, seed = _restart_names(meta, core.n_species(), core.n_walls(), path)
        sim = cls(box=None, dt=core.dt, _core_sim=core, seed=seed)
        sim.species_names = species
        sim.walls = [Wall(sim, i, nm) for i, nm in enumerate(walls)]
        sim.meta = meta
        return sim

    def __repr__(self) -> str:
        return f"Simulation(n={self.n}, step={self.step}, time={self.time:.6g} s, dt={self.dt:.3g} s)"
