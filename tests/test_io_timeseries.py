"""CSV time series: exact round trip, units, append/resume, torn last row."""

import errno
import math
import os
from pathlib import Path

import numpy as np
import pytest
from conftest import load_io
from hypothesis import given, settings
from hypothesis import strategies as st

# sinterdem/io loaded by path: the tests run whether or not the compiled package is built
ts = load_io("timeseries")

COLS = [("time", "s"), ("step", ""), ("strain", "-"), ("stress_zz", "Pa")]


def test_roundtrip_and_units(tmp_path):
    p = tmp_path / "ts.csv"
    rows = [(0.0, 0, 0.0, 0.0), (1e-7, 10, 0.1 + 0.2, -1.2345678901234567e5), (2e-7, 20, 1 / 3, math.pi)]
    with ts.CSVWriter(p, COLS) as w:
        w.write(rows[0])
        w.write(dict(zip(["time", "step", "strain", "stress_zz"], rows[1])))
        w.write(np.array(rows[2], dtype=object))
    text = p.read_text()
    assert text.splitlines()[0] == "# sinterdem time series; units: time [s], step [], strain [-], stress_zz [Pa]"
    assert text.splitlines()[1] == "time,step,strain,stress_zz"
    data, units = ts.read_csv(p)
    assert list(data) == ["time", "step", "strain", "stress_zz"]
    assert units == {"time": "s", "step": "", "strain": "-", "stress_zz": "Pa"}
    assert data["step"].dtype == np.int64
    for j, name in enumerate(data):
        assert data[name].tolist() == [r[j] for r in rows]  # exact, not approximate


@settings(max_examples=50, database=None, deadline=None)
@given(st.lists(st.floats(allow_nan=True, allow_infinity=True, width=64), min_size=1, max_size=20))
def test_float_roundtrip_exact(tmp_path_factory, values):
    p = tmp_path_factory.mktemp("h") / "ts.csv"
    with ts.CSVWriter(p, [("x", "m")]) as w:
        for v in values:
            w.write([np.float64(v)])  # numpy scalars must not be written as "np.float64(...)"
    got = ts.read_csv(p)[0]["x"]
    np.testing.assert_array_equal(got, np.array(values))  # NaN == NaN here


def test_rows_flushed_before_close(tmp_path):
    p = tmp_path / "ts.csv"
    w = ts.CSVWriter(p, COLS)
    w.write([1.0, 1, 0.5, 2.0])
    assert ts.read_csv(p)[0]["time"].tolist() == [1.0]  # visible while still open
    w.close()


def test_flush_every(tmp_path):
    p = tmp_path / "ts.csv"
    w = ts.CSVWriter(p, [("t", "s")], flush_every=1000)
    for i in range(3):
        w.write([float(i)])
    w.flush()
    assert ts.read_csv(p)[0]["t"].tolist() == [0.0, 1.0, 2.0]
    w.close()


def test_truncated_last_row_dropped(tmp_path):
    p = tmp_path / "ts.csv"
    with ts.CSVWriter(p, COLS) as w:
        w.write([1.0, 1, 0.5, 2.0])
        w.write([2.0, 2, 0.25, 3.0])
    # Simulate a run killed mid-row: cut inside the last row's last number.
    text = p.read_text()
    p.write_text(text[:-3])
    data, _ = ts.read_csv(p)
    assert data["time"].tolist() == [1.0]
    assert data["stress_zz"].tolist() == [2.0]


def test_malformed_middle_row_raises(tmp_path):
    p = tmp_path / "ts.csv"
    p.write_text("t,x\n1.0,2.0\n3.0\n4.0,5.0\n")
    with pytest.raises(ValueError):
        ts.read_csv(p)


def test_plain_csv_and_empty(tmp_path):
    p = tmp_path / "plain.csv"
    p.write_text("a,b\n1.5,2\n")
    data, units = ts.read_csv(p)
    assert data["a"].tolist() == [1.5] and data["b"].tolist() == [2] and units == {"a": "", "b": ""}
    q = tmp_path / "empty.csv"
    ts.CSVWriter(q, COLS).close()
    data, units = ts.read_csv(q)
    assert all(len(v) == 0 for v in data.values()) and units["stress_zz"] == "Pa"


def test_append_resume(tmp_path):
    p = tmp_path / "ts.csv"
    with ts.CSVWriter(p, COLS) as w:
        for i in range(4):
            w.write([i * 1e-7, i, 0.1 * i, 1.0 * i])
    # Torn row from a killed run must not be glued to the next appended row.
    with open(p, "a") as f:
        f.write("4e-07,4,0.4")
    with ts.CSVWriter(p, COLS, append=True) as w:
        w.write([4e-7, 4, 0.4, 4.0])
    assert ts.read_csv(p)[0]["step"].tolist() == [0, 1, 2, 3, 4]
    # Resume from a checkpoint at t = 2e-7: later rows are dropped.
    with ts.CSVWriter(p, COLS, append=True, drop_after=2e-7) as w:
        w.write([3e-7, 3, 0.3, 3.5])
    data, _ = ts.read_csv(p)
    assert data["step"].tolist() == [0, 1, 2, 3]
    assert data["stress_zz"].tolist() == [0.0, 1.0, 2.0, 3.5]


def test_append_header_mismatch(tmp_path):
    p = tmp_path / "ts.csv"
    ts.CSVWriter(p, COLS).close()
    with pytest.raises(ValueError):
        ts.CSVWriter(p, [("time", "s"), ("step", "")], append=True)
    with pytest.raises(ValueError):
        ts.CSVWriter(p, [("time", "ms"), ("step", ""), ("strain", "-"), ("stress_zz", "Pa")], append=True)


def test_append_to_missing_or_torn_header(tmp_path):
    p = tmp_path / "new.csv"
    with ts.CSVWriter(p, COLS, append=True) as w:
        w.write([0.0, 0, 0.0, 0.0])
    q = tmp_path / "torn.csv"
    q.write_text(p.read_text()[:20])  # killed while writing the header
    with ts.CSVWriter(q, COLS, append=True) as w:
        w.write([0.0, 0, 0.0, 0.0])
    assert q.read_text() == p.read_text()


def test_row_validation(tmp_path):
    with ts.CSVWriter(tmp_path / "ts.csv", COLS) as w:
        with pytest.raises(ValueError):
            w.write([1.0, 2])
        with pytest.raises(ValueError):
            w.write({"time": 1.0, "step": 1, "strain": 0.0, "stress_zz": 0.0, "typo": 1.0})
        with pytest.raises(KeyError):
            w.write({"time": 1.0})
    for bad in ([("a,b", "s")], [("a", "s]")], [("a", ""), ("a", "")]):
        with pytest.raises(ValueError):
            ts.CSVWriter(tmp_path / "bad.csv", bad)


@pytest.mark.skipif(not os.path.exists("/dev/full"), reason="needs Linux's /dev/full")
def test_a_full_disk_names_the_file():
    """A write that runs out of space (ENOSPC) names no file by itself; the writers' errors do."""
    with pytest.raises(OSError) as e:
        w = ts.CSVWriter("/dev/full", COLS)  # the header's flush fails
        w.close()
    assert e.value.errno == errno.ENOSPC and e.value.filename == "/dev/full"
    files = load_io("files")
    with open("/dev/full", "wb", buffering=0) as f, pytest.raises(OSError) as e:
        with files.naming("/dev/full"):
            f.write(b"x")
    assert e.value.filename == "/dev/full" and "No space left" in str(e.value)


def test_atomic_write_names_the_file_and_keeps_the_old_one(tmp_path, monkeypatch):
    files = load_io("files")
    p = tmp_path / "summary.json"
    p.write_text("old\n")

    def full(fd):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(files.os, "fsync", full)
    with pytest.raises(OSError) as e:
        files.atomic_write(p, "new\n")
    assert e.value.errno == errno.ENOSPC and e.value.filename == str(p)
    assert p.read_text() == "old\n" and [q.name for q in tmp_path.iterdir()] == ["summary.json"]
