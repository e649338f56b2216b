"""Running a stage: progress towards its stop criterion, checkpoints, clean interrupts.

`run_stage(sim, ...)` advances a simulation until a stop criterion holds or a step budget is
spent, shows progress (quiet off a terminal), writes a restart every `checkpoint_every_s`
seconds, and on Ctrl-C (SIGINT) or SIGTERM finishes the current step, writes a restart and
raises `Interrupted`, so a killed or interrupted run resumes from its last restart with
nothing lost.
"""
from __future__ import annotations

import contextlib
import math
import _signal
import signal
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Iterator, Optional, Union

from .errors import SinterdemError
from .progress import Progress


class Interrupted(SinterdemError, KeyboardInterrupt):
    """The run was interrupted (SIGINT/SIGTERM) after a whole step; `restart` names the restart
    file written, if any."""

    def __init__(self, message: str, restart: Optional[str] = None):
        super().__init__(message)
        self.restart = restart


@contextlib.contextmanager
def sigterm_as_interrupt() -> Iterator[None]:
    """Turns SIGTERM into KeyboardInterrupt while inside (the main thread only), so batch
    schedulers that send SIGTERM get the same clean stop as Ctrl-C."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def handler(signum, frame):
        raise KeyboardInterrupt("SIGTERM")

    old = signal.signal(signal.SIGTERM, handler)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, old)


@contextlib.contextmanager
def defer_signals() -> Iterator[None]:
    """Defers SIGINT/SIGTERM over a few statements that must not be split by an interrupt
    (the main thread only): their handlers only take note, and the previous handlers run at
    the end.

    Only signals with a Python handler are deferred (SIGINT's KeyboardInterrupt, the runner's
    SIGTERM): nothing is lost at the hand-back, since `signal.signal` runs the signals already
    pending before it swaps the handler, and one that arrives during the swap runs the
    previous handler later. A signal left at the system's default (SIGTERM outside the
    runner) ends the process at once, as that default says; deferring it could lose it in
    that swap, when Python drops a signal whose handler became the default."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    got: list = []
    old = {}
    for s in _DEFERRED:
        if callable(_signal.getsignal(s)):
            old[s] = _signal.signal(s, lambda signum, frame: got.append(signum))
    try:
        yield
    finally:
        for s, h in old.items():
            _signal.signal(s, h)
        for s in got:
            old[s](s, None)


# `signal.signal` turns every number into an enum member and back (80 us for the four calls
# here, which Simulation.run makes each time an operation is due); the C functions under it
# do the same work in a few microseconds. Plain ints, as `_signal` takes them.
_DEFERRED = (int(signal.SIGINT), int(signal.SIGTERM))


@dataclass
class StageResult:
    name: str
    steps: int
    met: bool
    value: Optional[float]
    wall_s: float


def energy_ratio(sim) -> float:
    """E_kin / E_el: the usual quasi-static criterion (inf when nothing is stored)."""
    e = sim.energies()
    return e["kinetic"] / e["elastic"] if e["elastic"] > 0 else math.inf


def run_stage(
    sim,
    name: str,
    max_steps: int,
    criterion: Optional[Callable] = None,
    target: Optional[float] = None,
    done: Optional[Callable[[float], bool]] = None,
    check_every: int = 1000,
    min_steps: int = 0,
    progress: Union[bool, None] = None,
    checkpoint: Optional[Union[str, Path]] = None,
    checkpoint_every_s: float = 600.0,
    criterion_name: Optional[str] = None,
    on_check: Optional[Callable] = None,
    on_checkpoint: Optional[Callable] = None,
) -> StageResult:
    """Runs stage `name`: every `check_every` steps evaluates `criterion(sim)` and stops when
    `done(value)` (default: value <= target) after at least `min_steps`; at most `max_steps`.
    `progress`: None or True = on a terminal only, False = quiet. `on_check(sim)` runs at each check
    (updaters such as repeated local healing); `on_checkpoint(sim)` just before each restart is
    written (what the restart should carry, e.g. the wall time so far)."""
    if done is None and criterion is not None:
        if target is None:
            raise ValueError("run_stage: a criterion needs a target or a done() test")
        done = lambda v: v <= target  # noqa: E731
    start = sim.step
    t0 = time.monotonic()
    last_ckpt = t0
    sim.meta["stage"] = name
    value: Optional[float] = None
    met = False
    # the progress line shows on a terminal only (progress=False: never); logs and batch jobs
    # get the stage summaries alone
    quiet = True if progress is False else None
    bar = Progress(stage=name, total_steps=None if criterion else max_steps,
                   criterion_name=criterion_name or (getattr(criterion, "__name__", None) if criterion else None),
                   target=target, quiet=quiet)
    try:
        with sigterm_as_interrupt():
            while sim.step - start < max_steps:
                n = min(check_every, max_steps - (sim.step - start))
                sim.run(n)
                if on_check is not None:
                    on_check(sim)
                if criterion is not None:
                    value = float(criterion(sim))
                    if sim.step - start >= min_steps and done(value):
                        met = True
                bar.update(sim.step - start if criterion is None else sim.step, sim.time, value)
                if checkpoint is not None and time.monotonic() - last_ckpt > checkpoint_every_s:
                    if on_checkpoint is not None:
                        on_checkpoint(sim)
                    sim.save(checkpoint)
                    last_ckpt = time.monotonic()
                if met:
                    break
    except KeyboardInterrupt as e:
        bar.close()
        path = None
        if checkpoint is not None:
            if on_checkpoint is not None:
                on_checkpoint(sim)
            sim.save(checkpoint)
            path = str(checkpoint)
        raise Interrupted(
            f"stage '{name}' interrupted at step {sim.step} ({str(e) or 'SIGINT'})"
            + (f"; restart written to {path}" if path else ""),
            restart=path,
        ) from None
    bar.close()
    if criterion is None:
        met = True
    return StageResult(name, sim.step - start, met, value, time.monotonic() - t0)
