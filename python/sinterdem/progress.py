"""Progress display for long simulation stages.

Why not tqdm: most sinterdem stages stop on a physical criterion (e.g. the
kinetic/elastic energy ratio dropping below 1e-6, or a target strain), not
after a known number of iterations, so there is no fixed-length iterable and
no honest percentage or ETA.  We show the criterion as ``value / target``
instead, give an ETA only when the stop criterion is a step count, and avoid
a runtime dependency.

Behaviour:

* on a TTY: one line, redrawn in place with ``\\r`` at most every
  ``interval`` seconds;
* not a TTY (log files, batch jobs) or ``quiet=True``: silent, unless
  ``log_every`` is set, in which case one full line is written every
  ``log_every`` seconds (plus a final line on ``close``).
"""

import sys
import time

__all__ = ["Progress"]


def _fmt_duration(s):
    s = int(round(s))
    h, rem = divmod(s, 3600)
    m, s = divmod(rem, 60)
    return "%d:%02d:%02d" % (h, m, s)


class Progress:
    """Rate-limited progress line: stage, step, steps/s, simulated time, criterion.

    ``total_steps``: stop step count, if the stage stops on a step count
    (``step`` passed to :meth:`update` must count from the same origin);
    enables a percentage and an ETA.  ``criterion_name``/``target``: the
    stage's stop criterion, shown as ``name=value / target``.
    ``quiet=None`` means quiet unless ``stream`` is a TTY.  ``clock`` is
    injectable for tests.
    """

    def __init__(self, stage="", total_steps=None, criterion_name=None, target=None, quiet=None,
                 stream=None, interval=0.5, log_every=None, clock=time.monotonic):
        self.stage = stage
        self.total_steps = total_steps
        self.criterion_name = criterion_name
        self.target = target
        # Default looked up here, not in the signature, so a sys.stderr
        # replaced after import (redirection, pytest capture) is honoured.
        self.stream = sys.stderr if stream is None else stream
        isatty = getattr(self.stream, "isatty", None)
        self._tty = bool(isatty and isatty())
        self.quiet = (not self._tty) if quiet is None else bool(quiet)
        self.interval = interval
        self.log_every = log_every
        self._clock = clock
        self._t0 = None          # time and step of the first update
        self._step0 = 0
        self._last_draw = None   # time and step of the last redraw (for rate)
        self._last_draw_step = 0
        self._last_log = None
        self._rate = None
        self._state = None       # (step, sim_time, criterion_value) of the latest update
        self._line_len = 0
        self._closed = False

    # -- public API -------------------------------------------------------
    def update(self, step, sim_time, criterion_value=None):
        """Record the current state; redraws/logs only when due, so it is cheap to call often."""
        now = self._clock()
        self._state = (step, sim_time, criterion_value)
        if self._t0 is None:
            self._t0, self._step0 = now, step
            self._last_draw, self._last_draw_step = now, step
            self._last_log = now
            first = True  # draw at once so the user sees the stage has started
        else:
            first = False
        if not self.quiet:
            if first or now - self._last_draw >= self.interval:
                self._draw(now)
        elif self.log_every is not None and now - self._last_log >= self.log_every:
            self._last_log = now
            self._write(self.format_line(now) + "\n")

    def close(self):
        """Draw the final state and end the line (idempotent)."""
        if self._closed:
            return
        self._closed = True
        if self._state is None:
            return
        now = self._clock()
        if not self.quiet:
            self._draw(now, final=True)
            self._write("\n")
        elif self.log_every is not None:
            self._write(self.format_line(now, final=True) + "\n")

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    # -- formatting -------------------------------------------------------
    def format_line(self, now=None, final=False):
        """The status text for the latest update (no ``\\r``/newline)."""
        if self._state is None:
            return "[%s]" % self.stage
        now = self._clock() if now is None else now
        step, sim_time, value = self._state
        elapsed = now - self._t0
        if final or self._rate is None:
            rate = (step - self._step0) / elapsed if elapsed > 0 else None
        else:
            rate = self._rate
        parts = ["[%s]" % self.stage if self.stage else ""]
        if self.total_steps:
            frac = step / self.total_steps
            parts.append("step %d/%d (%.1f%%)" % (step, self.total_steps, 100.0 * frac))
        else:
            parts.append("step %d" % step)
        parts.append("%.3g steps/s" % rate if rate is not None else "- steps/s")
        parts.append("t=%.4g s" % sim_time)
        if value is not None or self.target is not None:
            name = self.criterion_name or "criterion"
            val = "-" if value is None else "%.3g" % value
            parts.append("%s=%s" % (name, val) + (" / %.3g" % self.target if self.target is not None else ""))
        if final:
            parts.append("elapsed %s" % _fmt_duration(elapsed))
        elif self.total_steps and rate:
            parts.append("ETA %s" % _fmt_duration(max(self.total_steps - step, 0) / rate))
        return "  ".join(p for p in parts if p)

    # -- internals --------------------------------------------------------
    def _draw(self, now, final=False):
        dt = now - self._last_draw
        if dt > 0:
            # Rate over the last redraw interval: tracks slow-downs (e.g. as
            # the contact count grows) better than the whole-run average.
            self._rate = (self._state[0] - self._last_draw_step) / dt
        self._last_draw, self._last_draw_step = now, self._state[0]
        line = self.format_line(now, final=final)
        # Pad with spaces to erase the tail of a longer previous line.
        pad = max(self._line_len - len(line), 0)
        self._line_len = len(line)
        self._write("\r" + line + " " * pad)

    def _write(self, text):
        try:
            self.stream.write(text)
            self.stream.flush()
        except (OSError, ValueError):
            pass  # a closed/broken stream must never kill a simulation
