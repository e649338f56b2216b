"""Output writers: VTK XML (ParaView) snapshots and CSV time series.

Only numpy and the standard library are used, so these modules import without
the compiled core.  See docs/output.md for the file formats.
"""

from .files import atomic_write, naming
from .timeseries import CSVWriter, read_csv
from .vtk import PVDWriter, wall_quad, write_cell, write_contacts, write_particles, write_walls

__all__ = [
    "CSVWriter",
    "read_csv",
    "PVDWriter",
    "atomic_write",
    "naming",
    "wall_quad",
    "write_contacts",
    "write_particles",
    "write_walls",
    "write_cell",
]
