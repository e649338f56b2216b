"""Minimal VTK XML (``.vtu`` / ``.pvd``) writer for particles, contacts, walls and the cell.

Why our own writer instead of meshio/pyevtk: the format we need is small
(UnstructuredGrid of vertices, lines, quads, polygons or one hexahedron plus data arrays) and writing it
directly keeps the runtime dependencies to numpy.  The tests read the files
back with meshio as an independent reader where it can (meshio 5.3 fails on
files with no cells, which VTK itself reads).

Format notes (VTK XML file format, "inline binary"):

* ``format="binary"`` DataArrays hold base64 text of ``header + raw bytes``,
  where the header is one ``UInt64`` byte count (``header_type="UInt64"`` so
  arrays over 4 GiB work).  All data are little endian.
* With ``compression="zlib"`` the data are split into 32 KiB blocks, each
  zlib-compressed; the header ``[nblocks, block_size, last_block_size,
  compressed sizes...]`` is base64-encoded separately from the data, as VTK
  does.
* ``format="ascii"`` writes floats with ``repr`` so they round-trip exactly.

Every file is written to a temporary file in the same directory and moved
into place with ``os.replace`` (atomic on POSIX and Windows), so a run killed
mid-write never leaves a truncated ``.vtu``/``.pvd`` behind.
"""

import base64
import os
import xml.etree.ElementTree as ET
import zlib
from xml.sax.saxutils import quoteattr

import numpy as np

from .files import atomic_write

__all__ = [
    "write_particles",
    "write_contacts",
    "write_walls",
    "write_cell",
    "wall_quad",
    "PVDWriter",
    "atomic_write",  # re-exported from .files, where it lives
]

VTK_VERTEX, VTK_LINE, VTK_POLYGON, VTK_QUAD, VTK_HEXAHEDRON = 1, 3, 7, 9, 12

# numpy dtype -> VTK type name.  float16 and other exotic types are upcast.
_VTK_TYPES = {
    np.dtype(np.int8): "Int8",
    np.dtype(np.uint8): "UInt8",
    np.dtype(np.int16): "Int16",
    np.dtype(np.uint16): "UInt16",
    np.dtype(np.int32): "Int32",
    np.dtype(np.uint32): "UInt32",
    np.dtype(np.int64): "Int64",
    np.dtype(np.uint64): "UInt64",
    np.dtype(np.float32): "Float32",
    np.dtype(np.float64): "Float64",
}
_BLOCK = 1 << 15  # VTK's default compression block size


def _as_vtk_array(a):
    """Return (little-endian C-contiguous array, VTK type name)."""
    a = np.asarray(a)
    if a.dtype == np.bool_:
        a = a.astype(np.uint8)  # VTK has no bool type; flags become UInt8 0/1
    dt = a.dtype.newbyteorder("=")
    if dt not in _VTK_TYPES:
        if a.dtype.kind == "f":
            dt = np.dtype(np.float64)
        elif a.dtype.kind in "iu":
            dt = np.dtype(np.int64)
        else:
            raise TypeError("cannot write array of dtype %s to VTK" % a.dtype)
    a = np.ascontiguousarray(a, dtype=dt.newbyteorder("<"))
    return a, _VTK_TYPES[dt]


def _encode(a, encoding, compression):
    """Text content of one DataArray."""
    if encoding == "ascii":
        # repr of Python floats/ints is the shortest exact round-trip form.
        return " ".join(map(repr, a.ravel().tolist()))
    raw = a.tobytes()
    if compression is None:
        return base64.b64encode(np.array([len(raw)], "<u8").tobytes() + raw).decode("ascii")
    blocks = [zlib.compress(raw[i : i + _BLOCK]) for i in range(0, len(raw), _BLOCK)]
    header = np.array([len(blocks), _BLOCK, len(raw) % _BLOCK] + [len(b) for b in blocks], "<u8")
    return (base64.b64encode(header.tobytes()) + base64.b64encode(b"".join(blocks))).decode("ascii")


def _data_array(name, a, encoding, compression, ncomp=None):
    a, vtype = _as_vtk_array(a)
    if encoding == "ascii" and a.dtype.kind == "f" and not np.all(np.isfinite(a)):
        # VTK's ascii parser reads no NaN or inf: it would drop the whole piece, silently
        raise ValueError("array %r holds NaN or inf, which ascii VTK files cannot carry (VTK reads such a "
                         "file as empty); write it with encoding='binary'" % (name,))
    if ncomp is None:
        ncomp = 1 if a.ndim == 1 else int(np.prod(a.shape[1:]))
    fmt = "ascii" if encoding == "ascii" else "binary"
    # Scalars omit NumberOfComponents (VTK's default is 1); readers such as
    # meshio would otherwise return them as (N, 1) columns.
    comps = ' NumberOfComponents="%d"' % ncomp if ncomp != 1 else ""
    attrs = 'type="%s" Name=%s%s format="%s"' % (vtype, quoteattr(name), comps, fmt)
    return "<DataArray %s>%s</DataArray>\n" % (attrs, _encode(a, encoding, compression))


def _data_section(tag, data, n, encoding, compression):
    if not data:
        return ""
    parts = ["<%s>\n" % tag]
    for name, arr in data.items():
        arr = np.asarray(arr)
        if arr.ndim == 0 or arr.shape[0] != n:
            raise ValueError("%s %r has shape %s, expected first dimension %d" % (tag, name, arr.shape, n))
        parts.append(_data_array(str(name), arr, encoding, compression))
    parts.append("</%s>\n" % tag)
    return "".join(parts)


def _write_vtu(path, points, connectivity, offsets, cell_type, point_data, cell_data, encoding, compression):
    if encoding not in ("binary", "ascii"):
        raise ValueError("encoding must be 'binary' or 'ascii', got %r" % (encoding,))
    if compression not in (None, "zlib"):
        raise ValueError("compression must be None or 'zlib', got %r" % (compression,))
    if encoding == "ascii":
        compression = None
    points = np.asarray(points, dtype=np.float64)
    if points.ndim != 2 or points.shape[1] != 3:
        raise ValueError("points must have shape (N, 3), got %s" % (points.shape,))
    n_pts, n_cells = len(points), len(offsets)
    enc = (encoding, compression)
    comp_attr = ' compressor="vtkZLibDataCompressor"' if compression else ""
    body = [
        '<?xml version="1.0"?>\n',
        '<VTKFile type="UnstructuredGrid" version="1.0" byte_order="LittleEndian" '
        'header_type="UInt64"%s>\n' % comp_attr,
        "<UnstructuredGrid>\n",
        '<Piece NumberOfPoints="%d" NumberOfCells="%d">\n' % (n_pts, n_cells),
        _data_section("PointData", point_data, n_pts, *enc),
        _data_section("CellData", cell_data, n_cells, *enc),
        "<Points>\n",
        _data_array("Points", points, *enc, ncomp=3),
        "</Points>\n<Cells>\n",
        _data_array("connectivity", np.asarray(connectivity, np.int64), *enc),
        _data_array("offsets", np.asarray(offsets, np.int64), *enc),
        _data_array("types", np.full(n_cells, cell_type, np.uint8), *enc),
        "</Cells>\n</Piece>\n</UnstructuredGrid>\n</VTKFile>\n",
    ]
    atomic_write(path, "".join(body))


def write_particles(path, positions, radius, point_data=None, encoding="binary", compression=None):
    """Particles as N points with one VTK_VERTEX cell each.

    ``radius`` is stored as point data ``"radius"`` (for ParaView's Glyph
    filter, scale by radius with factor 2 for a unit-diameter sphere source);
    ``point_data`` maps names to arrays of shape (N,) or (N, k), e.g.
    velocity (N, 3).
    """
    positions = np.asarray(positions, dtype=np.float64)
    n = len(positions)
    pd = {"radius": np.asarray(radius, dtype=np.float64)}
    for name, arr in (point_data or {}).items():
        if name == "radius":
            raise ValueError("'radius' is written from the radius argument; do not pass it in point_data")
        pd[name] = arr
    _write_vtu(path, positions, np.arange(n), np.arange(1, n + 1), VTK_VERTEX, pd, None, encoding, compression)


def write_contacts(path, positions, pairs, cell_data=None, encoding="binary", compression=None):
    """Contacts as M VTK_LINE cells between points ``pairs[:, 0]`` and ``pairs[:, 1]``.

    ``positions`` may be any point set (N, 3): for periodic boxes the caller
    can append shifted image points so lines do not span the whole box.
    ``cell_data`` holds per-contact arrays (M,) or (M, k), e.g. normal force,
    overlap, delta_max, healed flag (bools are written as UInt8).
    """
    positions = np.asarray(positions, dtype=np.float64)
    pairs = np.asarray(pairs, dtype=np.int64).reshape(-1, 2)
    if pairs.size and (pairs.min() < 0 or pairs.max() >= len(positions)):
        raise ValueError("contact pair index out of range [0, %d)" % len(positions))
    m = len(pairs)
    _write_vtu(path, positions, pairs.ravel(), 2 * np.arange(1, m + 1), VTK_LINE, None, cell_data, encoding, compression)


def write_walls(path, quads, cell_data=None, encoding="binary", compression=None):
    """Walls as W cells: ``quads`` is (W, 4, 3) corner points in order (VTK_QUAD cells), or a
    list of W (k, 3) polygons with k >= 3 corners each (VTK_POLYGON cells, e.g.
    ``Wall.polygon``: a tilted wall's cut through the box has 3 to 6)."""
    if isinstance(quads, (list, tuple)) and any(np.shape(q) != (4, 3) for q in quads):
        polys = [np.asarray(q, dtype=np.float64).reshape(-1, 3) for q in quads]
        sizes = np.array([len(q) for q in polys], dtype=np.int64)
        pts = np.concatenate(polys) if polys else np.zeros((0, 3))
        _write_vtu(path, pts, np.arange(len(pts)), np.cumsum(sizes), VTK_POLYGON, None, cell_data, encoding,
                   compression)
        return
    quads = np.asarray(quads, dtype=np.float64).reshape(-1, 4, 3)
    w = len(quads)
    _write_vtu(path, quads.reshape(-1, 3), np.arange(4 * w), 4 * np.arange(1, w + 1), VTK_QUAD, None, cell_data, encoding, compression)


def cell_corners(lo, edges):
    """The 8 corners (8, 3) of the parallelepiped lo + s a + t b + u c (s, t, u in {0, 1}),
    ``edges`` = (a, b, c) as rows, in VTK_HEXAHEDRON order: the face u = 0 counter-clockwise
    about c, then u = 1 the same way."""
    lo = np.asarray(lo, dtype=np.float64).reshape(3)
    a, b, c = np.asarray(edges, dtype=np.float64).reshape(3, 3)
    base = [lo, lo + a, lo + a + b, lo + b]
    return np.array(base + [p + c for p in base])


def write_cell(path, lo, edges, cell_data=None, encoding="binary", compression=None):
    """The simulation cell as one VTK_HEXAHEDRON: the parallelepiped spanned by ``edges``
    (rows a, b, c) from corner ``lo`` (a box: the diagonal of its extents; a sheared cell:
    a = (L_x, 0, 0), b = (xy, L_y, 0), c = (xz, yz, L_z)). ``cell_data`` holds arrays of
    one row each, e.g. the stress tensor (1, 9)."""
    pts = cell_corners(lo, edges)
    _write_vtu(path, pts, np.arange(8), np.array([8]), VTK_HEXAHEDRON, None, cell_data, encoding, compression)


def wall_quad(normal, point, lo, hi):
    """Corners (4, 3) of a plane wall for visualisation, counter-clockwise about ``normal``.

    Axis-aligned normals give the plane clipped exactly to the box [lo, hi].
    For a general normal we return a square with side ``max(hi - lo)``
    centred at the projection of the box centre onto the plane (the plane
    point itself may lie far from the box).
    """
    n = np.asarray(normal, dtype=np.float64)
    p, lo, hi = (np.asarray(v, dtype=np.float64) for v in (point, lo, hi))
    n = n / np.linalg.norm(n)
    a = int(np.argmax(np.abs(n)))
    if np.all(np.delete(np.abs(n), a) < 1e-12):
        b, c = (a + 1) % 3, (a + 2) % 3  # e_b x e_c = e_a, so this order is CCW about +e_a
        q = np.empty((4, 3))
        q[:, a] = p[a]
        q[:, b] = [lo[b], hi[b], hi[b], lo[b]]
        q[:, c] = [lo[c], lo[c], hi[c], hi[c]]
        return q if n[a] > 0 else q[::-1].copy()
    centre = 0.5 * (lo + hi)
    centre = centre - np.dot(centre - p, n) * n
    u = np.cross(n, np.eye(3)[int(np.argmin(np.abs(n)))])
    u /= np.linalg.norm(u)
    v = np.cross(n, u)  # u x v = n
    h = 0.5 * float(np.max(hi - lo))
    return np.array([centre + h * (su * u + sv * v) for su, sv in ((-1, -1), (1, -1), (1, 1), (-1, 1))])


class PVDWriter:
    """ParaView collection (``.pvd``) of time steps, rewritten atomically on each ``add``.

    Rewriting the whole (small) file every time keeps the series readable at
    any moment of a run.  File names are stored relative to the ``.pvd``
    directory, so an output folder can be moved as a whole.  Use one
    ``PVDWriter`` per kind of output (particles.pvd, contacts.pvd, walls.pvd).

    With ``append=True`` existing entries of ``path`` are kept (resumed
    runs); ``drop_after=t`` then discards entries with time > t, i.e.
    frames written after the checkpoint the run resumes from.
    """

    def __init__(self, path, append=False, drop_after=None):
        self.path = os.fspath(path)
        self.entries = []  # (time, part, relative file name)
        if append and os.path.exists(self.path):
            for ds in ET.parse(self.path).getroot().iter("DataSet"):
                t = float(ds.get("timestep", "0"))
                if drop_after is None or t <= drop_after:
                    self.entries.append((t, int(ds.get("part", "0")), ds.get("file")))

    def add(self, time, filename, part=0):
        """Register ``filename`` (a path as given to ``write_*``) at ``time`` and rewrite the .pvd."""
        root = os.path.dirname(os.path.abspath(self.path))
        rel = os.path.relpath(os.path.abspath(os.fspath(filename)), root).replace(os.sep, "/")
        self.entries.append((float(time), int(part), rel))
        self.write()

    def write(self):
        lines = ['<?xml version="1.0"?>\n<VTKFile type="Collection" version="1.0" byte_order="LittleEndian">\n<Collection>\n']
        for t, part, f in self.entries:
            lines.append('<DataSet timestep="%r" group="" part="%d" file=%s/>\n' % (t, part, quoteattr(f)))
        lines.append("</Collection>\n</VTKFile>\n")
        atomic_write(self.path, "".join(lines))
