"""VTKSeries on a running simulation: walls as their cut through the sample (tilted ones too),
every encoding, contacts that name their particles; read back with meshio."""
import os
import xml.etree.ElementTree as ET

import numpy as np
import pytest

import sinterdem as sd

meshio = pytest.importorskip("meshio")

L = 10.0


def walled_sim():
    """A box, periodic in x, a floor and a tilted wall (tilted in y and z: a wall must be
    perpendicular to the periodic axes): particles in contact with each other and across
    the periodic boundary."""
    sim = sd.Simulation(box=((0, 0, 0), (L, L, L)), dt=1e-4, periodic=(True, False, False))
    m = sd.Material(k1=1e4, k2=1e4, density=1.0)
    sim.add_species("g", m)
    pos = [[0.2, 5.0, 0.6], [9.3, 5.0, 0.6], [4.0, 4.0, 0.6], [4.9, 4.0, 0.6]]
    sim.add_particles(pos, [0.5] * 4)
    sim.add_wall((0, 0, 1), (0, 0, 0), m, name="floor")
    sim.add_wall((0, -1, -1), (0, 0, 9.0), m, name="tilted")  # y + z = 9, the particles below
    sim.run(1)
    return sim


@pytest.mark.parametrize("encoding", ["binary", "zlib", "ascii"])
def test_walls_contacts_and_encodings(tmp_path, encoding):
    sim = walled_sim()
    tilted = sim.wall("tilted")
    # the cut of y + z = 9 through the 10^3 box: a rectangle sqrt(2)*9 by 10 (y from 0 to 9)
    assert tilted.polygon.shape == (4, 3) and tilted.area == pytest.approx(9 * 2**0.5 * L, rel=1e-12)
    assert np.isfinite(tilted.stress)
    w = sd.writers.VTKSeries(tmp_path / "vtk", encoding=encoding)
    w.write(sim)
    w.write(sim)  # the same step again adds nothing
    walls = meshio.read(next((tmp_path / "vtk").glob("walls_*.vtu")))
    corners = np.concatenate([c.data for c in walls.cells])
    assert len(corners) == 2 and np.all(walls.points >= -1e-12) and np.all(walls.points <= L + 1e-12)
    assert np.isfinite(walls.cell_data["stress"][0]).all()
    cont = meshio.read(next((tmp_path / "vtk").glob("contacts_*.vtu")))
    c = sim.contacts()
    pp = ~c["is_wall"]
    ids = sorted(zip(sim.ids[c["i"][pp]].tolist(), sim.ids[c["j"][pp]].tolist()))
    got = sorted(zip(cont.cell_data["i"][0].tolist(), cont.cell_data["j"][0].tolist()))
    assert got == ids and len(ids) == 2
    # the contact across x = 0 is drawn short
    seg = cont.points[cont.cells[0].data]
    assert np.all(np.linalg.norm(seg[:, 0] - seg[:, 1], axis=1) < 1.0)
    pvd = ET.parse(tmp_path / "vtk" / "particles.pvd").getroot()
    assert len(pvd.findall(".//DataSet")) == 1
    # the cell: the box as one hexahedron with the sample's stress, volume and flags
    cell = meshio.read(next((tmp_path / "vtk").glob("cell_*.vtu")))
    assert cell.cells[0].type == "hexahedron" and len(cell.points) == 8
    assert np.array_equal(np.unique(cell.points), [0.0, L])
    assert cell.cell_data["stress"][0].reshape(3, 3) == pytest.approx(sim.stress(), rel=1e-12)
    assert cell.cell_data["volume"][0][0] == pytest.approx(sim.volume(), rel=1e-12)
    assert cell.cell_data["periodic"][0].ravel().tolist() == [1, 0, 0]
    assert len(ET.parse(tmp_path / "vtk" / "cell.pvd").getroot().findall(".//DataSet")) == 1


def test_output_folder_fixed_at_creation(tmp_path):
    sim = walled_sim()
    cwd = os.getcwd()
    os.chdir(tmp_path)
    try:
        w = sd.writers.VTKSeries("out")
        os.chdir(cwd)
        w.write(sim)
    finally:
        os.chdir(cwd)
    assert any((tmp_path / "out").glob("particles_*.vtu"))


def test_ascii_refuses_nan_and_bad_encoding(tmp_path):
    with pytest.raises(ValueError, match="'radius' holds NaN or inf.*encoding='binary'"):
        sd.io.write_particles(tmp_path / "p.vtu", np.zeros((2, 3)), [1.0, float("nan")], encoding="ascii")
    sd.io.write_particles(tmp_path / "p.vtu", np.zeros((2, 3)), [1.0, float("nan")])  # binary carries NaN
    with pytest.raises(sd.ParameterError, match="'encoding'.*'binary', 'zlib' or 'ascii'"):
        sd.writers.VTKSeries(tmp_path / "v", encoding="gzip")


def test_a_prefix_that_is_not_a_file_name_part_is_refused(tmp_path):
    """VTKSeries(dir, sim), written as Thermo(path, sim) is, named every file after repr(sim)."""
    sim = sd.Simulation(box=((0, 0, 0), (1, 1, 1)), dt=1e-3)
    with pytest.raises(sd.ParameterError, match="'prefix' = a Simulation: it is passed to write"):
        sd.writers.VTKSeries(tmp_path / "v", sim)
    with pytest.raises(sd.ParameterError, match="'prefix' = 'a/b' is invalid: allowed a string of letters"):
        sd.writers.VTKSeries(tmp_path / "v", "a/b")
    assert sd.writers.VTKSeries(tmp_path / "v", "run-1.a_").prefix == "run-1.a_"
