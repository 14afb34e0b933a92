"""Writers of SWIFT-format initial conditions and snapshots (``formats.md``).

Initial conditions use SWIFT's singular dataset names (``SmoothingLength``,
``InternalEnergy``) so that SWIFT itself can start from them; snapshots use the
plural names SWIFT writes and ``swiftsimio.load`` reads. Every attribute is
written as SWIFT writes it (shape-(1,) arrays, fixed-length byte strings), and
every file atomically (`jaxsph.files.atomic_path`), so a reader never sees half
a file.
"""

from __future__ import annotations

import contextlib
import dataclasses
from typing import Any

import numpy as np

from jaxsph import checks
from jaxsph.checks import InputError
from jaxsph.files import atomic_path
from jaxsph.hdf5.layout import (
    CONVERSION_ATTR,
    EXPONENT_ATTRS,
    GAS_GROUP,
    HDF5_FIELDS,
    IC_ROWS,
    N_PART_TYPES,
    PHYSICAL_CONVERSION_ATTR,
    STATE_ROWS,
    HDF5Field,
)
from jaxsph.oracle import timeline
from jaxsph.oracle.kernels import kernel_gamma
from jaxsph.oracle.state import PARAM_DEFAULTS
from jaxsph.units import CGS, UnitSystem

_KERNEL_NAMES = {"cubic_spline": "Cubic spline (M4)", "wendland_c2": "Wendland C2"}
#: Snapshot output precisions (``/Header OutputPrecision``; ``refsph --output-precision``).
OUTPUT_PRECISIONS = ("float64", "float32")
_SCHEME = "Minimal version of SPH (e.g. Price 2010)"  # SWIFT's words, also the C engine's


@contextlib.contextmanager
def _h5_file(path):
    """Open a new HDF5 file that replaces ``path`` when the block completes."""
    import h5py

    with atomic_path(path) as tmp, h5py.File(tmp, "w") as f:
        yield f


def _arr1(value, dtype=np.float64) -> np.ndarray:
    """Return ``value`` as a 1-d array, the shape SWIFT gives scalar attributes."""
    return np.atleast_1d(np.asarray(value, dtype=dtype))


#: The particle fields with 3 components.
_VECTORS = ("x", "v", "a_hydro", "rot_v", "v_full")


def _state_arrays(state) -> dict[str, np.ndarray]:
    """Return the particle fields and the scalars of ``state`` as numpy arrays."""
    out = {}
    for row in STATE_ROWS:
        out[row.field] = np.asarray(getattr(state, row.field))
    for name in ("t", "dt", "error", "tick", "time_begin", "time_end"):
        out[name] = np.asarray(getattr(state, name))
    n = out["x"].shape[0] if out["x"].ndim == 2 else -1
    for row in STATE_ROWS:
        want = (n, 3) if row.field in _VECTORS else (n,)
        if out[row.field].shape != want:
            raise InputError(f"state.{row.field} has shape {out[row.field].shape}, must be {want}",
                             field=row.field)
    return out


def _write_header(f, n: int, box, dim: int, time: float) -> Any:
    """Write the ``/Header`` attributes common to initial conditions and snapshots."""
    hdr = f.create_group("Header")
    counts = np.zeros(N_PART_TYPES, dtype=np.int64)
    counts[0] = n
    hdr.attrs["BoxSize"] = _arr1(box)
    hdr.attrs["Time"] = _arr1(time)
    hdr.attrs["Dimension"] = _arr1(dim, np.int32)
    hdr.attrs["NumPart_ThisFile"] = counts
    hdr.attrs["NumPart_Total"] = (counts & 0xFFFFFFFF).astype(np.uint32)
    hdr.attrs["NumPart_Total_HighWord"] = (counts >> 32).astype(np.uint32)
    hdr.attrs["MassTable"] = np.zeros(N_PART_TYPES, dtype=np.float64)
    hdr.attrs["Flag_Entropy_ICs"] = np.zeros(N_PART_TYPES, dtype=np.uint32)
    hdr.attrs["NumFilesPerSnapshot"] = _arr1(1, np.int32)
    hdr.attrs["NumPartTypes"] = _arr1(N_PART_TYPES, np.int32)
    hdr.attrs["ThisFile"] = _arr1(0, np.int32)
    return hdr


def _write_units(f, units: UnitSystem, groups=("Units", "InternalCodeUnits")) -> None:
    """Write the five cgs units to each of ``groups``."""
    for group in groups:
        g = f.create_group(group)
        for k, v in units.hdf5_attrs().items():
            g.attrs[k] = v


def write_dataset(group, row: HDF5Field, name: str, data: np.ndarray, units: UnitSystem,
                  gamma: float) -> None:
    """Write one ``/PartType0`` dataset with its unit and description attributes."""
    exps = row.unit_exponents(gamma)
    ds = group.create_dataset(name, data=data)
    for key, e in zip(EXPONENT_ATTRS, exps, strict=True):
        ds.attrs[key] = _arr1(e)
    ds.attrs["a-scale exponent"] = _arr1(0.0)
    ds.attrs["h-scale exponent"] = _arr1(0.0)
    ds.attrs["Description"] = _text(row.description)
    factor = units.factor(exps)
    ds.attrs[CONVERSION_ATTR] = _arr1(factor)
    ds.attrs[PHYSICAL_CONVERSION_ATTR] = _arr1(factor)
    ds.attrs["Expression for physical CGS units"] = _text(_cgs_expression(factor, exps))
    # As SWIFT writes them; with a = 1 (no cosmology) comoving and physical agree.
    ds.attrs["Value stored as physical"] = _arr1(0, np.int32)
    ds.attrs["Property can be converted to comoving"] = _arr1(1, np.int32)
    ds.attrs["Lossy compression filter"] = _text("None")


def _cgs_expression(factor: float, exps) -> str:
    """Return SWIFT's ``Expression for physical CGS units``, e.g. ``1.00000e+00 [ g cm^-3 ]``."""
    parts = [f"{b}^{e:g}" if e != 1 else b for b, e in zip(("g", "cm", "s", "A", "K"), exps,
                                                               strict=True) if e != 0]
    return f"{factor:.5e} [ {' '.join(parts)} ]" if parts else f"{factor:.5e} [ - ]"


def write_ics(path, state, box, dim: int, units: UnitSystem | None = None,
              kernel: str = "cubic_spline") -> None:
    """Write SWIFT initial conditions (``formats.md`` "Initial conditions").

    Parameters
    ----------
    path : str or os.PathLike
        Output file; written atomically (temporary name, then rename).
    state : State
        Its ``x v m h u id`` and ``t`` are written (derived fields are not).
    box : array_like, shape (3,)
        Periodic box sides.
    dim : int
        Number of active axes.
    units : UnitSystem, optional
        Code units recorded in ``/Units`` (default cgs, all 1).
    kernel : str
        Kernel the run will use, for the search-radius check.
    """
    units = CGS if units is None else units
    arrs = _state_arrays(state)
    box = checks.check_box(box)
    checks.check_particles(arrs["x"], arrs["v"], arrs["m"], arrs["h"], arrs["u"], arrs["id"],
                           box, dim, kernel)
    with _h5_file(path) as f:
        _write_header(f, arrs["x"].shape[0], box, dim, float(arrs["t"]))
        _write_units(f, units, groups=("Units",))
        _write_gas(f, arrs, units, PARAM_DEFAULTS["gamma"], snapshot=False)


def write_snapshot(path, state, params, *, time: float | None = None,
                   units: UnitSystem | None = None, code: str = "jaxsph",
                   parameters: dict | None = None, precision: str = "float64") -> None:
    """Write a snapshot that SWIFT's tools and ``swiftsimio.load`` read (``formats.md``).

    Every particle field of ``state`` is written (the table `HDF5_FIELDS`),
    plus ``Entropies`` = (gamma - 1) u rho^(1 - gamma) (0 where rho = 0, i.e. in
    an uninitialised state) and ``Velocities`` = `snapshot_velocities` (the
    predicted v with one global step, the output velocity of
    ``docs/timebins.md`` §7 with bins). ``state.dt``, ``state.error``,
    ``state.tick`` and the time line go to the header attributes ``TimeStep``,
    ``ErrorCode``, ``IntegerTime``, ``TimeLineBegin`` and ``TimeLineEnd``, with
    ``Integrator`` = ``params.integrator``: the file is a restart file
    (`jaxsph.hdf5.readers.is_restart_file`) and `read_snapshot` gives the state
    back exactly. The values are written as they are (no check), so that the
    last snapshot of a failed run can still be inspected.

    With ``precision="float32"`` (SWIFT's convention) every floating-point
    particle dataset except ``Coordinates`` is stored as 32-bit floats, each
    float64 value rounded to nearest (``astype(np.float32)``, as the C engine's
    ``io_write.c`` rounds); integer datasets and all attributes are unchanged and
    ``/Header OutputPrecision`` says ``"float32"``. Such a file is not a restart
    file: a run given it starts from it as from initial conditions.

    Parameters
    ----------
    path : str or os.PathLike
        Output file (see `snapshot_path`); written atomically.
    state : State
        The synchronised state at the snapshot time.
    params : Params
        Run parameters: box, dim and the ``/HydroScheme`` entries; all of them
        are also written to ``/Parameters``.
    time : float, optional
        Snapshot time (default ``state.t``).
    units : UnitSystem, optional
        Code units, written to ``/Units`` and ``/InternalCodeUnits`` (default cgs).
    code : str
        The ``Code`` header attribute (``"jaxsph"``, or the C engine's name).
    parameters : dict, optional
        Further run parameters (case, t_end, engine, ...) for ``/Parameters``;
        values are numbers, strings or arrays and override same-named entries.
    precision : {"float64", "float32"}
        Storage of the floating-point particle datasets (``Coordinates`` stay
        float64), recorded as ``/Header OutputPrecision``.
    """
    if precision not in OUTPUT_PRECISIONS:
        raise InputError(f"output precision is {precision!r}, must be 'float32' or 'float64'",
                         field="precision")
    units = CGS if units is None else units
    arrs = _state_arrays(state)
    box = checks.check_box(params.box)
    dim = checks.check_dim(params.dim)
    gamma = float(params.gamma)
    time = float(arrs["t"]) if time is None else float(time)
    arrs["entropy"] = _entropies(arrs["rho"], arrs["u"], gamma)
    integrator = str(getattr(params, "integrator", "global"))
    arrs["v_snapshot"] = snapshot_velocities(arrs, integrator)
    with _h5_file(path) as f:
        hdr = _write_header(f, arrs["x"].shape[0], box, dim, time)
        _write_snapshot_header(hdr, code, arrs, integrator)
        hdr.attrs["OutputPrecision"] = _text(precision)
        _write_units(f, units)
        f.create_group("Cosmology").attrs["Cosmological run"] = _arr1(0, np.int32)
        _write_hydro_scheme(f.create_group("HydroScheme"), params)
        _write_parameters(f.create_group("Parameters"), params, parameters)
        _write_gas(f, arrs, units, gamma, snapshot=True, precision=precision)


def snapshot_velocities(arrs: dict, integrator: str) -> np.ndarray:
    """Return what ``Velocities`` holds (``formats.md`` §2 "Velocities").

    With one global step (``integrator = "global"``) the state is synchronised and
    this is ``v``. With time bins it is SWIFT's output velocity of
    ``docs/timebins.md`` §7 at the state's tick n_o,
    ``v_full + a (n_o - c) tau`` with c the middle tick of each particle's step
    (`jaxsph.oracle.timeline.output_velocity`; the C engine's ``main.c``
    ``output_velocities`` computes the same in the same order); a particle
    without a step yet (bin 0, or no time line) keeps ``v``.

    Parameters
    ----------
    arrs : dict
        The state's arrays (`_state_arrays`): ``v``, ``v_full``, ``a_hydro``,
        ``time_bin``, ``tick``, ``time_begin``, ``time_end``.
    integrator : str
        ``"bins"`` or ``"global"``.

    Returns
    -------
    numpy.ndarray, shape (N, 3)
    """
    v = np.asarray(arrs["v"], dtype=np.float64)
    begin, end = float(arrs["time_begin"]), float(arrs["time_end"])
    if integrator != "bins" or not (np.isfinite(begin) and np.isfinite(end)):
        return v
    bins = np.asarray(arrs["time_bin"])
    tau = float(timeline.time_base(begin, end))
    out = np.asarray(timeline.output_velocity(arrs["v_full"], arrs["a_hydro"],
                                              np.maximum(bins, 1), arrs["tick"], tau))
    return np.where((bins > 0)[:, None], out, v)


def _entropies(rho: np.ndarray, u: np.ndarray, gamma: float) -> np.ndarray:
    """Return A = (gamma - 1) u rho^(1 - gamma), and 0 where rho = 0."""
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(rho > 0, (gamma - 1.0) * u * np.power(np.where(rho > 0, rho, 1.0),
                                                              1.0 - gamma), 0.0)


def _write_snapshot_header(hdr, code: str, arrs: dict, integrator: str) -> None:
    """Add the ``/Header`` attributes a snapshot has beyond those of initial conditions."""
    hdr.attrs["Redshift"] = _arr1(0.0)
    hdr.attrs["Scale-factor"] = _arr1(1.0)
    hdr.attrs["Code"] = _text(code)
    hdr.attrs["RunName"] = _text(code)
    hdr.attrs["Shift"] = np.zeros(3)
    hdr.attrs["TotalNumberOfParticles"] = np.asarray(hdr.attrs["NumPart_ThisFile"])
    hdr.attrs["InitialMassTable"] = np.zeros(N_PART_TYPES)
    hdr.attrs["Virtual"] = _arr1(0, np.int32)
    hdr.attrs["CanHaveTypes"] = (np.arange(N_PART_TYPES) == 0).astype(np.int32)
    hdr.attrs["OutputType"] = _text("FullVolume")
    hdr.attrs["TimeStep"] = _arr1(arrs["dt"])
    hdr.attrs["ErrorCode"] = _arr1(arrs["error"], np.int32)
    # The restart attributes (formats.md §2 "Restart files").
    hdr.attrs["Integrator"] = _text(integrator)
    hdr.attrs["IntegerTime"] = _arr1(arrs["tick"], np.int64)
    hdr.attrs["TimeLineBegin"] = _arr1(arrs["time_begin"])
    hdr.attrs["TimeLineEnd"] = _arr1(arrs["time_end"])


def _write_gas(f, arrs: dict, units: UnitSystem, gamma: float, snapshot: bool,
               precision: str = "float64") -> None:
    """Write ``/PartType0``: every row of the table (snapshot) or the IC rows by IC name.

    A snapshot also gets SWIFT's alias ``/GasParticles``, a soft link to the group.
    ``precision="float32"``: the float rows except ``Coordinates`` as float32.
    """
    import h5py

    gas = f.create_group(GAS_GROUP)
    for row in HDF5_FIELDS if snapshot else IC_ROWS:
        data = arrs[row.field].astype(np.dtype(row.dtype))
        if precision == "float32" and data.dtype == np.float64 and row.field != "x":
            data = data.astype(np.float32)  # round to nearest, as io_write.c's (float) casts
        write_dataset(gas, row, row.dataset if snapshot else row.ic_dataset, data, units, gamma)
    if snapshot:
        f["GasParticles"] = h5py.SoftLink(f"/{GAS_GROUP}")


def _write_hydro_scheme(g, params) -> None:
    """Write the ``/HydroScheme`` attributes SWIFT writes (scheme, kernel, viscosity)."""
    dim, kernel = int(params.dim), str(params.kernel)
    gamma_k = kernel_gamma(dim, kernel)
    eta = float(params.eta)
    volume = (2.0, np.pi, 4.0 * np.pi / 3.0)[dim - 1]
    g.attrs["Scheme"] = _text(_SCHEME)
    g.attrs["Kernel function"] = _text(_KERNEL_NAMES.get(kernel, kernel))
    g.attrs["Equation of state"] = _text("Ideal gas")
    g.attrs["Adiabatic index"] = _arr1(params.gamma)
    g.attrs["Dimension"] = _arr1(dim, np.int32)
    g.attrs["Kernel eta"] = _arr1(eta)
    g.attrs["Kernel gamma"] = _arr1(gamma_k)
    g.attrs["Kernel target N_ngb"] = _arr1(volume * (gamma_k * eta) ** dim)
    g.attrs["Smoothing length tolerance"] = _arr1(params.h_tolerance)
    g.attrs["Maximal smoothing length [internal units]"] = _arr1(params.h_max)
    g.attrs["Minimal smoothing length [internal units]"] = _arr1(params.h_min)
    g.attrs["Max ghost iterations"] = _arr1(params.max_h_iterations, np.int32)
    g.attrs["CFL parameter"] = _arr1(params.cfl)
    g.attrs["Volume max change time-step"] = _arr1(params.max_volume_change)
    g.attrs["Volume log(max(delta h))"] = _arr1(np.log(float(params.max_volume_change)))
    g.attrs["Alpha viscosity"] = _arr1(params.alpha)
    g.attrs["Beta viscosity"] = _arr1(3.0)
    g.attrs["Viscosity Model"] = _text("Minimal treatment as in Monaghan (1992), Balsara switch")


def _text(value) -> np.bytes_:
    """Return a string attribute as SWIFT writes it: fixed-length bytes (swiftsimio)."""
    return np.bytes_(str(value).encode("utf-8"))


def _param_value(value):
    """Return a ``/Parameters`` value as an HDF5 attribute (strings as bytes, bools as int)."""
    if isinstance(value, str):
        return _text(value)
    arr = np.asarray(value)
    if arr.dtype.kind in "US":
        return _text(value)
    if arr.dtype == bool:
        return arr.astype(np.int32)
    return arr


def _write_parameters(g, params, extra: dict | None) -> None:
    """Write every field of ``params``, then the ``extra`` entries, to ``/Parameters``."""
    for fld in dataclasses.fields(params):
        g.attrs[fld.name] = _param_value(getattr(params, fld.name))
    for key, value in (extra or {}).items():
        try:
            g.attrs[str(key)] = _param_value(value)
        except TypeError:
            g.attrs[str(key)] = _text(value)
