"""Reader of snapshots written by any SPH code in SWIFT's layout (`read_external`).

`read_snapshot` reads a file back into a whole `State` and needs the initial-condition
fields. A snapshot of another code (SWIFT, Gadget, Phantom, a student's code) holds a
subset of the datasets, often in float32, in its own units: `read_external` takes
whatever of `EXTERNAL_FIELDS` is there, converts it to float64 in the unit system asked
for (from the file's ``/Units``), and checks it (finite values, ids unique, positions
inside the box), naming the file, dataset and particle id of the first problem. It
derives the missing thermodynamic field from the other two (P = (gamma - 1) rho u) and
h from the density where the file has no smoothing lengths (h = eta (m / rho)^(1/d),
SWIFT's definition of h).
"""

from __future__ import annotations

import dataclasses
import os

import numpy as np

from jaxsph.hdf5.layout import GAS_GROUP, HDF5_FIELDS
from jaxsph.hdf5.readers import (
    _attr,
    _dataset,
    _fail,
    _group,
    _guard,
    _open,
    _read_header,
)
from jaxsph.units import UnitSystem

_EXPONENTS = {row.dataset: row.exponents for row in HDF5_FIELDS}

#: The datasets read from another code's snapshot: suite field -> (dataset names, columns,
#: unit exponents (U_M, U_L, U_t, U_I, U_T)). ``v`` is ``Velocities``: the velocity at the
#: snapshot time as the code writes it (SWIFT extrapolates its kick velocity to the output
#: time; docs/validating-your-code.md "SWIFT's conventions").
EXTERNAL_FIELDS: dict[str, tuple[tuple[str, ...], int | None, tuple[float, ...]]] = {
    "x": (("Coordinates",), 3, _EXPONENTS["Coordinates"]),
    "v": (("Velocities",), 3, _EXPONENTS["Velocities"]),
    "m": (("Masses",), None, _EXPONENTS["Masses"]),
    "h": (("SmoothingLengths", "SmoothingLength"), None, _EXPONENTS["SmoothingLengths"]),
    "u": (("InternalEnergies", "InternalEnergy"), None, _EXPONENTS["InternalEnergies"]),
    "rho": (("Densities", "Density"), None, _EXPONENTS["Densities"]),
    "pressure": (("Pressures", "Pressure"), None, _EXPONENTS["Pressures"]),
    "a_hydro": (("Accelerations",), 3, _EXPONENTS["Accelerations"]),
    "u_dt": (("InternalEnergyRates",), None, _EXPONENTS["InternalEnergyRates"]),
    "time_bin": (("TimeBins",), None, (0.0,) * 5),
}
#: What every external snapshot must hold.
REQUIRED_FIELDS = ("x", "id")
#: Fields derived when absent, and from what (``derived`` in `ExternalSnapshot`).
DERIVABLE = {"pressure": ("rho", "u"), "u": ("rho", "pressure"), "h": ("m", "rho")}


@dataclasses.dataclass
class ExternalSnapshot:
    """Another code's snapshot, in float64 and in the unit system it was read into.

    Attributes
    ----------
    path : str
        The file.
    time : float
        ``/Header Time`` (converted to the target units).
    box : ndarray, shape (3,)
        ``/Header BoxSize`` (target units).
    dim : int
        ``/Header Dimension`` (3 if absent).
    fields : dict of ndarray
        Suite field name -> values (``x`` (N, 3) ... ``id`` int64), in the file's order.
    present : tuple of str
        The fields the file holds; the others in ``fields`` are ``derived``.
    derived : tuple of str
        Fields computed from others (`DERIVABLE`).
    precision : str
        ``"float32"`` if any floating-point particle dataset other than the coordinates is
        stored in 32 bits, else ``"float64"``.
    code : str
        ``/Header Code`` ("" if absent).
    units : UnitSystem
        The file's own ``/Units``.
    """

    path: str
    time: float
    box: np.ndarray
    dim: int
    fields: dict
    present: tuple
    derived: tuple
    precision: str
    code: str
    units: UnitSystem

    @property
    def n(self) -> int:
        """Number of particles."""
        return int(self.fields["id"].shape[0])


def _convert(values, exponents, source: UnitSystem, target: UnitSystem):
    """Values in ``source`` units expressed in ``target`` units."""
    if source == target:
        return values
    return values * (source.factor(exponents) / target.factor(exponents))


def _float_kind(gas, names) -> str | None:
    """Return the dtype of the first present dataset of ``names`` (None if absent)."""
    for name in names:
        if name in gas:
            return str(gas[name].dtype)
    return None


def read_external(path, *, units: UnitSystem | None = None, gamma: float = 5.0 / 3.0,
                  eta: float = 1.2348) -> ExternalSnapshot:
    """Read another code's SWIFT-format snapshot.

    Parameters
    ----------
    path : str or os.PathLike
        The snapshot.
    units : UnitSystem, optional
        Convert every field to these units (default: keep the file's ``/Units``).
    gamma : float
        Adiabatic index for the derived P or u (the file's ``/HydroScheme`` ``Adiabatic
        index`` takes precedence where present).
    eta : float
        Resolution parameter for h = eta (m / rho)^(1/d) when the file has no
        smoothing lengths (the file's ``/HydroScheme`` ``Kernel eta`` takes precedence).

    Returns
    -------
    ExternalSnapshot

    Raises
    ------
    jaxsph.hdf5.readers.ICError
        A missing required dataset, a wrong shape, a non-finite value (naming the field
        and particle id), duplicate ids, a position outside the box.
    """
    spath = os.fspath(path)
    with _open(spath) as f:
        hdr = _read_header(spath, f)
        n = hdr["n"]
        gas = _group(spath, f, GAS_GROUP)
        hydro = _group(spath, f, "HydroScheme", required=False)
        if hydro is not None:
            gamma = float(np.asarray(_attr(spath, hydro, "Adiabatic index", required=False,
                                           default=gamma)).reshape(-1)[0])
            eta = float(np.asarray(_attr(spath, hydro, "Kernel eta", required=False,
                                         default=eta)).reshape(-1)[0])
        ids, _ = _dataset(spath, gas, ("ParticleIDs",), n, None, "i")
        fields, present, wide = {"id": ids}, ["id"], []
        for name, (datasets, cols, _) in EXTERNAL_FIELDS.items():
            kind = "i" if name == "time_bin" else "f"
            data, where = _dataset(spath, gas, datasets, n, cols, kind,
                                   required=name in REQUIRED_FIELDS)
            if data is None:
                continue
            with _guard(spath, where):
                dtype = _float_kind(gas, datasets)
            if kind == "f" and name != "x":
                wide.append(dtype)
            fields[name] = data
            present.append(name)
    source = hdr["units"]
    target = source if units is None else units
    for name, (_, _, exps) in EXTERNAL_FIELDS.items():
        if name in fields and name != "time_bin":
            fields[name] = _convert(fields[name], exps, source, target)
    box = _convert(hdr["box"], _EXPONENTS["Coordinates"], source, target)
    time = _convert(hdr["time"], (0, 0, 1, 0, 0), source, target)
    _check_values(spath, fields, box, hdr["dim"])
    derived = _derive(fields, gamma, eta, hdr["dim"])
    precision = "float32" if any(d == "float32" for d in wide) else "float64"
    return ExternalSnapshot(spath, float(time), np.asarray(box, float), hdr["dim"], fields,
                            tuple(present), tuple(derived), precision, hdr["code"], source)


def _check_values(path, fields: dict, box, dim: int) -> None:
    """Finite values, unique ids, positions inside the box (naming the first offender)."""
    ids = fields["id"]
    order = np.argsort(ids, kind="stable")
    dup = np.flatnonzero(np.diff(ids[order]) == 0)
    if dup.size:
        raise _fail(path, f"/PartType0/ParticleIDs: id {ids[order][dup[0]]} appears more than "
                          "once (ids must be unique)", field="id",
                    particle_id=int(ids[order][dup[0]]))
    for name, arr in fields.items():
        if name == "id" or arr.dtype.kind != "f":
            continue
        bad = ~np.isfinite(arr) if arr.ndim == 1 else ~np.all(np.isfinite(arr), axis=1)
        if bad.any():
            i = int(np.flatnonzero(bad)[0])
            datasets = EXTERNAL_FIELDS[name][0]
            raise _fail(path, f"/PartType0/{datasets[0]}: {name} of particle {ids[i]} is "
                              f"{arr[i].tolist()}, must be finite", field=name,
                        particle_id=int(ids[i]))
    for name in ("m", "rho", "h"):
        if name in fields and np.any(fields[name] <= 0):
            i = int(np.flatnonzero(fields[name] <= 0)[0])
            raise _fail(path, f"{name} of particle {ids[i]} is {fields[name][i]!r}, must be > 0",
                        field=name, particle_id=int(ids[i]))
    x = fields["x"][:, :dim]
    outside = np.any((x < 0) | (x >= np.asarray(box)[:dim]), axis=1)
    if outside.any():
        i = int(np.flatnonzero(outside)[0])
        raise _fail(path, f"/PartType0/Coordinates: x of particle {ids[i]} is "
                          f"{fields['x'][i].tolist()}, outside the box [0, "
                          f"{np.asarray(box).tolist()})", field="x", particle_id=int(ids[i]))


def _derive(fields: dict, gamma: float, eta: float, dim: int) -> list[str]:
    """Add the `DERIVABLE` fields that are absent and can be computed; return their names."""
    derived = []
    if "pressure" not in fields and {"rho", "u"} <= fields.keys():
        fields["pressure"] = (gamma - 1.0) * fields["rho"] * fields["u"]
        derived.append("pressure")
    if "u" not in fields and {"rho", "pressure"} <= fields.keys():
        fields["u"] = fields["pressure"] / ((gamma - 1.0) * fields["rho"])
        derived.append("u")
    if "h" not in fields and {"m", "rho"} <= fields.keys():
        fields["h"] = eta * (fields["m"] / fields["rho"]) ** (1.0 / dim)
        derived.append("h")
    return derived
