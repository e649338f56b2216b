"""VTK writer tests: files are read back with meshio as an independent reader."""

import os
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest
from conftest import load_io

meshio = pytest.importorskip("meshio")

# sinterdem/io loaded by path: the tests run whether or not the compiled package is built
vtk = load_io("vtk")

ENCODINGS = [("binary", None), ("binary", "zlib"), ("ascii", None)]


def _rng():
    return np.random.default_rng(42)


@pytest.mark.parametrize("encoding,compression", ENCODINGS)
def test_particles_roundtrip(tmp_path, encoding, compression):
    rng = _rng()
    n = 57
    pos = rng.random((n, 3)) * 1e-3
    rad = rng.uniform(1e-5, 2e-5, n)
    vel = rng.standard_normal((n, 3))
    ids = np.arange(n, dtype=np.int64) * 3
    mat = rng.integers(0, 3, n).astype(np.int32)
    flag = rng.random(n) > 0.5
    path = tmp_path / "p.vtu"
    vtk.write_particles(path, pos, rad, {"velocity": vel, "id": ids, "material": mat, "fixed": flag},
                        encoding=encoding, compression=compression)
    m = meshio.read(path)
    np.testing.assert_array_equal(m.points, pos)
    assert len(m.cells) == 1 and m.cells[0].type == "vertex"
    np.testing.assert_array_equal(m.cells[0].data.ravel(), np.arange(n))
    np.testing.assert_array_equal(m.point_data["radius"], rad)
    np.testing.assert_array_equal(m.point_data["velocity"], vel)
    np.testing.assert_array_equal(m.point_data["id"], ids)
    assert m.point_data["id"].dtype == np.int64
    np.testing.assert_array_equal(m.point_data["material"], mat)
    assert m.point_data["material"].dtype == np.int32
    assert m.point_data["fixed"].dtype == np.uint8
    np.testing.assert_array_equal(m.point_data["fixed"], flag.astype(np.uint8))


@pytest.mark.parametrize("encoding,compression", ENCODINGS)
def test_contacts_roundtrip(tmp_path, encoding, compression):
    rng = _rng()
    n, m_ = 20, 35
    # Extra image points beyond the particles, as a periodic box would add.
    pos = rng.random((n + 5, 3))
    pairs = rng.integers(0, n + 5, (m_, 2))
    fn = rng.standard_normal(m_)
    ft = rng.standard_normal((m_, 3))
    healed = rng.random(m_) > 0.3
    path = tmp_path / "c.vtu"
    vtk.write_contacts(path, pos, pairs, {"f_n": fn, "f_t": ft, "overlap": np.abs(fn) * 1e-9, "healed": healed},
                       encoding=encoding, compression=compression)
    m = meshio.read(path)
    np.testing.assert_array_equal(m.points, pos)
    assert m.cells[0].type == "line"
    np.testing.assert_array_equal(m.cells[0].data, pairs)
    np.testing.assert_array_equal(m.cell_data["f_n"][0], fn)
    np.testing.assert_array_equal(m.cell_data["f_t"][0], ft)
    np.testing.assert_array_equal(m.cell_data["overlap"][0], np.abs(fn) * 1e-9)
    np.testing.assert_array_equal(m.cell_data["healed"][0], healed.astype(np.uint8))


def test_contacts_validation(tmp_path):
    with pytest.raises(ValueError):
        vtk.write_contacts(tmp_path / "c.vtu", np.zeros((3, 3)), [[0, 3]])
    with pytest.raises(ValueError):
        vtk.write_contacts(tmp_path / "c.vtu", np.zeros((3, 3)), [[0, 1]], {"f_n": [1.0, 2.0]})
    assert not list(tmp_path.iterdir())


def test_no_contacts_is_valid_xml(tmp_path):
    path = tmp_path / "c.vtu"
    vtk.write_contacts(path, np.zeros((4, 3)), np.zeros((0, 2), int), {"f_n": np.zeros(0)})
    piece = ET.parse(path).getroot().find("UnstructuredGrid/Piece")
    assert piece.get("NumberOfPoints") == "4" and piece.get("NumberOfCells") == "0"


@pytest.mark.parametrize("encoding,compression", ENCODINGS)
def test_walls_roundtrip(tmp_path, encoding, compression):
    lo, hi = np.array([0.0, -1.0, 2.0]), np.array([1.0, 1.0, 5.0])
    quads = np.array([vtk.wall_quad([0, 0, 1], [0, 0, 2.0], lo, hi),
                      vtk.wall_quad([0, 0, -1], [0, 0, 5.0], lo, hi),
                      vtk.wall_quad([1, 1, 0], [0.5, 0, 0], lo, hi)])
    force = np.array([1.5, -2.5, 0.0])
    path = tmp_path / "w.vtu"
    vtk.write_walls(path, quads, {"force_normal": force}, encoding=encoding, compression=compression)
    m = meshio.read(path)
    assert m.cells[0].type == "quad"
    np.testing.assert_array_equal(m.points[m.cells[0].data], quads)
    np.testing.assert_array_equal(m.cell_data["force_normal"][0], force)


def _quad_normal(q):
    n = np.cross(q[1] - q[0], q[2] - q[1])
    return n / np.linalg.norm(n)


def test_wall_quad_axis_aligned():
    lo, hi = np.array([0.0, 0.0, 0.0]), np.array([1.0, 2.0, 3.0])
    q = vtk.wall_quad([0, 0, 1], [0.3, 0.4, 3.0], lo, hi)
    assert np.all(q[:, 2] == 3.0)
    assert sorted(map(tuple, q[:, :2])) == [(0, 0), (0, 2), (1, 0), (1, 2)]
    np.testing.assert_allclose(_quad_normal(q), [0, 0, 1])
    q = vtk.wall_quad([-2, 0, 0], [0.5, 9, 9], lo, hi)
    assert np.all(q[:, 0] == 0.5)
    assert sorted(map(tuple, q[:, 1:])) == [(0, 0), (0, 3), (2, 0), (2, 3)]
    np.testing.assert_allclose(_quad_normal(q), [-1, 0, 0])


def test_wall_quad_general_normal():
    lo, hi = np.zeros(3), np.array([1.0, 2.0, 1.0])
    n = np.array([1.0, 1.0, 1.0]) / np.sqrt(3)
    p = np.array([1.0, 0.0, 0.0])
    q = vtk.wall_quad(n, p, lo, hi)
    np.testing.assert_allclose((q - p) @ n, 0, atol=1e-15)  # in the plane
    np.testing.assert_allclose(_quad_normal(q), n)          # CCW about the normal
    sides = np.linalg.norm(np.diff(np.vstack([q, q[:1]]), axis=0), axis=1)
    np.testing.assert_allclose(sides, 2.0)                  # square of box size
    centre = 0.5 * (lo + hi)
    np.testing.assert_allclose(q.mean(axis=0), centre - ((centre - p) @ n) * n)


def test_pvd_series(tmp_path):
    out = tmp_path / "run"
    out.mkdir()
    pvd = vtk.PVDWriter(out / "particles.pvd")
    for i, t in enumerate([0.0, 1e-7, 2.5e-7]):
        f = out / ("particles_%04d.vtu" % i)
        vtk.write_particles(f, np.zeros((1, 3)), [1.0])
        pvd.add(t, f)
    ds = ET.parse(out / "particles.pvd").getroot().findall("Collection/DataSet")
    assert [d.get("file") for d in ds] == ["particles_%04d.vtu" % i for i in range(3)]
    assert [float(d.get("timestep")) for d in ds] == [0.0, 1e-7, 2.5e-7]
    # Resume: keep entries up to the checkpoint time, then continue.
    pvd2 = vtk.PVDWriter(out / "particles.pvd", append=True, drop_after=1e-7)
    pvd2.add(2e-7, out / "particles_0002.vtu")
    ds = ET.parse(out / "particles.pvd").getroot().findall("Collection/DataSet")
    assert [float(d.get("timestep")) for d in ds] == [0.0, 1e-7, 2e-7]
    # No temp files left behind.
    assert sorted(os.listdir(out)) == ["particles.pvd"] + ["particles_%04d.vtu" % i for i in range(3)]


def test_atomic_write_failure_keeps_old_file(tmp_path, monkeypatch):
    path = tmp_path / "p.vtu"
    vtk.write_particles(path, np.zeros((2, 3)), [1.0, 1.0])
    before = path.read_bytes()

    def boom(src, dst):
        raise KeyboardInterrupt  # simulate an interrupt right before the rename

    monkeypatch.setattr(vtk.os, "replace", boom)
    with pytest.raises(KeyboardInterrupt):
        vtk.write_particles(path, np.ones((3, 3)), [1.0, 1.0, 1.0])
    assert path.read_bytes() == before
    assert os.listdir(tmp_path) == ["p.vtu"]


def test_radius_in_point_data_rejected(tmp_path):
    with pytest.raises(ValueError):
        vtk.write_particles(tmp_path / "p.vtu", np.zeros((1, 3)), [1.0], {"radius": [2.0]})
