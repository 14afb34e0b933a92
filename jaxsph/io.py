"""SWIFT-format HDF5 initial conditions and snapshots (``formats.md``): the public API.

Initial conditions use SWIFT's singular names (``SmoothingLength``,
``InternalEnergy``) so that SWIFT itself can start from them; snapshots use the
plural names SWIFT writes and ``swiftsimio.load`` reads. The readers take
either, so any snapshot can restart a run. The parts live in `jaxsph.hdf5`:

* `jaxsph.hdf5.layout`: the one table of ``/PartType0`` datasets
  (`HDF5_FIELDS`), the group and attribute names, snapshot file names;
* `jaxsph.hdf5.writers`: `write_ics`, `write_snapshot` (both atomic) and
  `snapshot_velocities` (what ``Velocities`` holds in either integrator);
* `jaxsph.hdf5.readers`: `read_ics`, `read_snapshot`, `is_restart_file` (a
  snapshot that holds the whole state, from which a run continues bit for bit),
  and `ICError`, raised with one line naming the file and what is wrong with it.
"""

from jaxsph.hdf5.layout import HDF5_FIELDS, N_PART_TYPES, HDF5Field, list_fields, snapshot_path
from jaxsph.hdf5.readers import ICError, is_restart_file, read_ics, read_snapshot
from jaxsph.hdf5.writers import snapshot_velocities, write_ics, write_snapshot
from jaxsph.units import HDF5_UNIT_NAMES

__all__ = ["HDF5_FIELDS", "HDF5Field", "HDF5_UNIT_NAMES", "ICError", "N_PART_TYPES",
           "is_restart_file", "list_fields", "read_ics", "read_snapshot", "snapshot_path",
           "snapshot_velocities", "write_ics", "write_snapshot"]
