"""Progress line: silent when quiet/non-TTY, rate-limited single line on a TTY."""

import importlib.util
import io
from pathlib import Path

_SRC = Path(__file__).resolve().parents[1] / "python" / "sinterdem" / "progress.py"
# Loaded by path so the tests run whether or not the compiled package is built.
_spec = importlib.util.spec_from_file_location("_sinterdem_progress", _SRC)
progress = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(progress)
Progress = progress.Progress


class FakeTTY(io.StringIO):
    def isatty(self):
        return True


class Clock:
    def __init__(self):
        self.t = 100.0

    def __call__(self):
        return self.t


def _run(p, clock, n=10, dt=0.2, steps_per_update=1000):
    for i in range(n):
        clock.t += dt
        p.update(i * steps_per_update, i * 1e-6, criterion_value=10.0 ** -i)


def test_silent_when_not_tty():
    s = io.StringIO()
    clock = Clock()
    with Progress("relax", criterion_name="E_kin/E_el", target=1e-6, stream=s, clock=clock) as p:
        _run(p, clock)
    assert s.getvalue() == ""


def test_silent_when_quiet_on_tty():
    s = FakeTTY()
    clock = Clock()
    with Progress("relax", quiet=True, stream=s, clock=clock) as p:
        _run(p, clock)
    assert s.getvalue() == ""


def test_tty_line():
    s = FakeTTY()
    clock = Clock()
    with Progress("relax", criterion_name="E_kin/E_el", target=1e-6, stream=s, clock=clock) as p:
        _run(p, clock)  # 10 updates 0.2 s apart -> redraws only every >= 0.5 s
    out = s.getvalue()
    assert out.endswith("\n") and out.count("\n") == 1  # one line, redrawn in place
    frames = out.rstrip("\n").split("\r")[1:]
    assert len(frames) == 5  # rate-limited: first update, 3 timed redraws (>= 0.5 s apart), final
    last = frames[-1]
    assert "[relax]" in last and "step 9000" in last
    assert "steps/s" in last and "t=9e-06 s" in last
    assert "E_kin/E_el=1e-09 / 1e-06" in last
    assert "ETA" not in out  # criterion-based stage: no ETA
    assert "- steps/s" in frames[0]  # no rate yet at the first update
    assert "5e+03 steps/s" in frames[1]  # 1000 steps per 0.2 s


def test_tty_step_count_eta():
    s = FakeTTY()
    clock = Clock()
    with Progress("compress", total_steps=20000, stream=s, clock=clock) as p:
        _run(p, clock, n=6)
    frames = s.getvalue().rstrip("\n").split("\r")[1:]
    assert "step 0/20000 (0.0%)" in frames[0]
    assert "step 3000/20000 (15.0%)" in frames[1]
    assert "ETA 0:00:03" in frames[1]  # 17000 steps at 5000 steps/s
    assert "elapsed" in frames[-1]


def test_padding_erases_longer_previous_line():
    s = FakeTTY()
    clock = Clock()
    p = Progress("x", criterion_name="a_very_long_criterion_name", stream=s, clock=clock)
    clock.t += 1
    p.update(1, 0.0, 1.0)
    p.criterion_name = "c"
    clock.t += 1
    p.update(2, 0.0, 1.0)
    frames = s.getvalue().split("\r")[1:]
    assert len(frames[1]) == len(frames[0])
    p.close()


def test_log_every_when_not_tty():
    s = io.StringIO()
    clock = Clock()
    with Progress("relax", criterion_name="E_kin/E_el", target=1e-6, stream=s, clock=clock, log_every=1.0) as p:
        _run(p, clock)  # 2 s of updates -> about two log lines + final
    lines = s.getvalue().splitlines()
    assert "\r" not in s.getvalue()
    assert 2 <= len(lines) <= 4
    assert all(line.startswith("[relax]") for line in lines)


def test_close_without_updates_and_idempotent():
    s = FakeTTY()
    p = Progress("x", stream=s)
    p.close()
    p.close()
    assert s.getvalue() == ""
