"""CSV time series with units, safe against killed runs and resumable.

File layout::

    # sinterdem time series; units: time [s], strain [-], stress [Pa]
    time,strain,stress
    0.0,0.0,0.0
    1e-06,0.001,12345.678901234567

Floats are written with ``repr`` (shortest string that round-trips exactly),
integers as integers.  Each row is one ``write`` call on the file followed by
a flush (every ``flush_every`` rows), so a killed run loses at most the rows
not yet flushed; a torn last line (no trailing newline) is dropped by
:func:`read_csv` and cut off when the file is reopened with ``append=True``.
"""

import os
import re

import numpy as np

from .files import naming

__all__ = ["CSVWriter", "read_csv"]

_PREFIX = "# sinterdem time series; units: "
_UNIT_RE = re.compile(r"\s*(.*?)\s*\[(.*?)\]\s*$")


def _normalise_columns(columns):
    cols = []
    for c in columns:
        name, unit = (c, "") if isinstance(c, str) else c
        name, unit = str(name), str(unit)
        # These characters would break the header or the unit line.
        if not name or any(ch in name for ch in ",[]\r\n") or name.startswith("#") or name != name.strip():
            raise ValueError("invalid column name %r" % name)
        if any(ch in unit for ch in ",[]\r\n"):
            raise ValueError("invalid unit %r for column %r" % (unit, name))
        cols.append((name, unit))
    if len({n for n, _ in cols}) != len(cols):
        raise ValueError("duplicate column names")
    return cols


def _format(v):
    if isinstance(v, (bool, np.bool_)):
        return "1" if v else "0"
    if isinstance(v, (int, np.integer)):
        return str(int(v))
    return repr(float(v))  # float() first: repr(np.float64) is "np.float64(...)" in numpy 2


class CSVWriter:
    """Append rows of a fixed set of columns to a CSV file with a units header.

    ``columns`` is a list of ``(name, unit)`` (or plain names, unit "").  With
    ``append=True`` an existing file is kept and its header must match
    exactly (otherwise ``ValueError``); ``drop_after=t`` additionally drops
    existing rows whose first column is > t, for resuming from a checkpoint
    at time t without duplicate rows.  A missing or empty file is created.
    """

    def __init__(self, path, columns, append=False, flush_every=1, drop_after=None):
        self.path = os.fspath(path)
        self.columns = _normalise_columns(columns)
        self.names = [n for n, _ in self.columns]
        self.flush_every = max(1, int(flush_every))
        self._pending = 0
        header = _PREFIX + ", ".join("%s [%s]" % c for c in self.columns) + "\n" + ",".join(self.names) + "\n"
        self._f = None
        try:
            with naming(self.path):
                if append and os.path.exists(self.path) and os.path.getsize(self.path) > 0:
                    self._f = open(self.path, "r+", newline="", encoding="utf-8")
                    self._truncate_for_append(header, drop_after)
                else:
                    self._f = open(self.path, "w", newline="", encoding="utf-8")
                    self._f.write(header)
                    self._f.flush()
        except BaseException:
            self._discard()
            raise

    def _discard(self):
        """Closes the file after a failed write without flushing what failed again."""
        if self._f is not None and not self._f.closed:
            try:
                self._f.close()
            except OSError:
                pass  # the failed write's bytes, still buffered: the error already raised

    def _truncate_for_append(self, header, drop_after):
        text = self._f.read()
        if header.startswith(text):
            text = ""  # killed while writing the header: start the file afresh
        elif not text.startswith(header):
            try:  # (a ValueError too; this module also loads on its own, without the package)
                from ..errors import ConfigError as Mismatch
            except ImportError:
                Mismatch = ValueError
            self._f.close()
            err = Mismatch("append = True to %s, whose header is another writer's: allowed a file this "
                           "writer made, with its columns:\n%s(write to a new file, or drop append)"
                           % (self.path, header))
            err.output_mismatch = True  # (a run continuing its output says where and how to start over)
            raise err
        # Keep complete lines only (a killed writer may have left a torn row),
        # and optionally only rows up to the resume time.
        lines = text[len(header) :].splitlines(keepends=True) if text else []
        keep = [header]
        for line in lines:
            if not line.endswith("\n"):
                break
            if drop_after is not None and not line.startswith("#"):
                if float(line.split(",", 1)[0]) > drop_after:
                    break
            keep.append(line)
        kept = "".join(keep)
        if kept != text:
            self._f.seek(0)
            self._f.write(kept)
            self._f.truncate()
        self._f.seek(0, os.SEEK_END)
        self._f.flush()

    def write(self, row):
        """Append one row: a dict with exactly the column names, or a sequence in column order."""
        if isinstance(row, dict):
            extra = set(row) - set(self.names)
            if extra:
                raise ValueError("unknown columns %s" % sorted(extra))
            values = [row[n] for n in self.names]  # KeyError names a missing column
        else:
            values = list(row)
            if len(values) != len(self.names):
                raise ValueError("row has %d values, expected %d" % (len(values), len(self.names)))
        with naming(self.path):
            self._f.write(",".join(map(_format, values)) + "\n")
        self._pending += 1
        if self._pending >= self.flush_every:
            self.flush()

    def flush(self):
        with naming(self.path):
            self._f.flush()
        self._pending = 0

    def close(self):
        if not self._f.closed:
            try:
                with naming(self.path):
                    self._f.close()
            finally:
                self._discard()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def _column(tokens):
    # Integer columns (e.g. step) stay int64; repr() of a float always contains
    # '.', 'e', 'nan' or 'inf', so this test cannot misclassify a float column.
    if tokens and all(re.fullmatch(r"[+-]?\d+", t) for t in tokens):
        return np.array([int(t) for t in tokens], dtype=np.int64)
    return np.array([float(t) if t else np.nan for t in tokens], dtype=np.float64)


def read_csv(path):
    """Read a time series; returns ``(data, units)``, both dicts keyed by column name.

    ``data[name]`` is a float64 (or int64 for integer columns) array.  A last
    line without a trailing newline (run killed mid-write) is dropped; other
    malformed rows raise ``ValueError``.  Plain CSV files without the units
    line are accepted (units "").
    """
    with open(path, newline="", encoding="utf-8") as f:
        text = f.read()
    lines = text.splitlines(keepends=True)
    if lines and not lines[-1].endswith("\n"):
        lines.pop()  # torn last row
    units_by_name = {}
    names = None
    rows = []
    for lineno, line in enumerate(lines, 1):
        line = line.rstrip("\r\n")
        if line.startswith("#"):
            if names is None and line.startswith(_PREFIX):
                for item in line[len(_PREFIX) :].split(","):
                    m = _UNIT_RE.match(item)
                    if m:
                        units_by_name[m.group(1)] = m.group(2)
            continue
        if not line.strip():
            continue
        fields = line.split(",")
        if names is None:
            names = [s.strip() for s in fields]
            continue
        if len(fields) != len(names):
            raise ValueError("%s:%d: %d fields, expected %d" % (path, lineno, len(fields), len(names)))
        rows.append([s.strip() for s in fields])
    if names is None:
        raise ValueError("%s: no header row" % (path,))
    cols = list(zip(*rows)) if rows else [()] * len(names)
    data = {n: _column(list(c)) for n, c in zip(names, cols)}
    return data, {n: units_by_name.get(n, "") for n in names}
