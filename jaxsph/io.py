"""SWIFT-format HDF5 initial conditions and snapshots (``formats.md``).

Initial conditions use SWIFT's singular names (``SmoothingLength``,
``InternalEnergy``) so that SWIFT itself can start from them; snapshots use the
plural names SWIFT writes and ``swiftsimio.load`` reads. The reader takes
either, so any snapshot can restart a run. `HDF5_FIELDS` is the one table of
dataset names, unit exponents and descriptions; the C engine's writer keeps an
equal table (``refsph --list-fields``), compared by ``tests/test_io.py``.

Every problem with a file raises `ICError` (a ``ValueError``) with one line that
names the file, the group, dataset or attribute, and the particle id where there
is one. Files are written to a temporary name in the target directory and
renamed when complete, so a reader never sees half a file.
"""

from __future__ import annotations

import contextlib
import os
import tempfile
from typing import Any, NamedTuple

import numpy as np

from jaxsph import checks
from jaxsph.checks import InputError
from jaxsph.units import CGS, HDF5_UNIT_NAMES, UnitSystem

#: Number of SWIFT particle types (Gas, DM, DMBackground, Sink, Stars, BH, Neutrino).
N_PART_TYPES = 7
_EXP_NAMES = ("U_M exponent", "U_L exponent", "U_t exponent", "U_I exponent", "U_T exponent")
_CONV = "Conversion factor to CGS (not including cosmological corrections)"
_CONV_PHYS = "Conversion factor to physical CGS (including cosmological corrections)"
_GAS = "PartType0"


class ICError(InputError):
    """A file that cannot be read as initial conditions or a snapshot."""


class HDF5Field(NamedTuple):
    """One row of the HDF5 table.

    Attributes
    ----------
    field : str
        The particle field (``state.PARTICLE_FIELDS``), or ``entropy`` (written
        only, from ``u`` and ``rho``).
    dataset : str
        The ``/PartType0`` dataset name in snapshots.
    ic_dataset : str or None
        The name in initial conditions (SWIFT's singular spelling), ``None`` for
        fields an IC file does not hold.
    exponents : tuple of 5 floats
        Unit exponents (U_M, U_L, U_t, U_I, U_T), as SWIFT writes them in every
        dimension (a 1D density is still labelled mass/length^3).
    gamma_exponents : tuple of 5 floats
        Multiples of the adiabatic index added to `exponents` (only entropies,
        A = P / rho^gamma, have them).
    description : str
        The dataset's ``Description`` attribute.
    """

    field: str
    dataset: str
    ic_dataset: str | None
    exponents: tuple[float, float, float, float, float]
    gamma_exponents: tuple[float, float, float, float, float]
    description: str

    def unit_exponents(self, gamma: float = 5.0 / 3.0) -> tuple[float, ...]:
        """Return the unit exponents for adiabatic index ``gamma``."""
        return tuple(float(e + gamma * g) for e, g in zip(self.exponents, self.gamma_exponents,
                                                               strict=True))


_Z = (0, 0, 0, 0, 0)


def _row(field, dataset, ic, exps, desc, gexps=_Z) -> HDF5Field:
    return HDF5Field(field, dataset, ic, tuple(float(e) for e in exps),
                     tuple(float(e) for e in gexps), desc)


#: The one table of ``/PartType0`` datasets: field, snapshot name, IC name, unit
#: exponents (U_M, U_L, U_t, U_I, U_T), description. Snapshots hold every row,
#: initial conditions the rows with an IC name.
HDF5_FIELDS: tuple[HDF5Field, ...] = (
    _row("x", "Coordinates", "Coordinates", (0, 1, 0, 0, 0),
         "Co-moving positions of the particles"),
    _row("v", "Velocities", "Velocities", (0, 1, -1, 0, 0),
         "Peculiar velocities of the particles at the snapshot time"),
    _row("m", "Masses", "Masses", (1, 0, 0, 0, 0), "Masses of the particles"),
    _row("h", "SmoothingLengths", "SmoothingLength", (0, 1, 0, 0, 0),
         "Smoothing lengths h = 2 sigma of the kernel (Dehnen & Aly 2012); "
         "support radius gamma_K h"),
    _row("u", "InternalEnergies", "InternalEnergy", (0, 2, -2, 0, 0),
         "Specific internal energies of the particles"),
    _row("id", "ParticleIDs", "ParticleIDs", _Z, "Unique IDs of the particles"),
    _row("rho", "Densities", None, (1, -3, 0, 0, 0), "Densities of the particles"),
    _row("pressure", "Pressures", None, (1, -1, -2, 0, 0),
         "Pressures P = (gamma - 1) rho u of the particles"),
    _row("entropy", "Entropies", None, (1, -1, -2, 0, 0),
         "Entropic functions A = P / rho^gamma = (gamma - 1) u rho^(1 - gamma) of the particles",
         gexps=(-1, 3, 0, 0, 0)),
    _row("a_hydro", "Accelerations", None, (0, 1, -2, 0, 0),
         "Hydrodynamic accelerations of the particles"),
    _row("u_dt", "InternalEnergyRates", None, (0, 2, -3, 0, 0),
         "Time derivatives du/dt of the specific internal energies"),
    _row("h_dt", "SmoothingLengthRates", None, (0, 1, -1, 0, 0),
         "Time derivatives dh/dt of the smoothing lengths"),
    _row("v_sig", "SignalVelocities", None, (0, 1, -1, 0, 0),
         "Maximal signal velocities of the particles"),
    _row("soundspeed", "SoundSpeeds", None, (0, 1, -1, 0, 0),
         "Sound speeds c = sqrt(gamma P / rho) of the particles"),
    _row("rho_dh", "DensitySmoothingLengthDerivatives", None, (1, -4, 0, 0, 0),
         "Derivatives d rho / d h of the densities with respect to h"),
    _row("wcount", "WeightedNeighbourNumbers", None, (0, -3, 0, 0, 0),
         "Kernel number densities n = sum_j W(r_ij, h_i)"),
    _row("wcount_dh", "WeightedNeighbourNumberDerivatives", None, (0, -4, 0, 0, 0),
         "Derivatives d n / d h of the kernel number densities"),
    _row("div_v", "VelocityDivergences", None, (0, 0, -1, 0, 0),
         "SPH velocity divergences of the particles"),
    _row("rot_v", "VelocityCurls", None, (0, 0, -1, 0, 0),
         "SPH velocity curls of the particles"),
    _row("f_gradh", "GradhTerms", None, (1, 0, 0, 0, 0),
         "Grad-h terms f_i = phi_i (d rho_i / d h) / (1 + G_i), equations.md section 3"),
    _row("balsara", "BalsaraViscosities", None, _Z,
         "Balsara-weighted viscosity parameters alpha B_i"),
)

_BY_FIELD = {f.field: f for f in HDF5_FIELDS}
_IC_ROWS = tuple(f for f in HDF5_FIELDS if f.ic_dataset is not None)
#: Fields read back from a snapshot into the State (every particle field).
_STATE_ROWS = tuple(f for f in HDF5_FIELDS if f.field != "entropy")

_KERNEL_NAMES = {"cubic_spline": "Cubic spline (M4)", "wendland_c2": "Wendland C2"}
_SCHEME = "Minimal version of SPH (e.g. Price 2010)"  # SWIFT's words, also the C engine's


def snapshot_path(directory, index: int, base: str = "snapshot") -> str:
    """Return ``<directory>/<base>_NNNN.hdf5`` (``formats.md`` "Snapshots").

    Parameters
    ----------
    directory : str or os.PathLike
        Output directory.
    index : int
        Snapshot number, >= 0.
    base : str
        File name stem.

    Returns
    -------
    str
        The path, with the index zero-padded to 4 digits.
    """
    if isinstance(index, bool) or not isinstance(index, (int, np.integer)) or index < 0:
        raise ValueError(f"snapshot index is {index!r}, must be an integer >= 0")
    return os.path.join(os.fspath(directory), f"{base}_{int(index):04d}.hdf5")


# --------------------------------------------------------------------------- writing


@contextlib.contextmanager
def _atomic_h5(path):
    """Open a temporary HDF5 file beside ``path``; rename it to ``path`` on success."""
    import h5py

    path = os.fspath(path)
    directory = os.path.dirname(os.path.abspath(path))
    if not os.path.isdir(directory):
        raise FileNotFoundError(f"cannot write {path}: directory {directory} does not exist")
    fd, tmp = tempfile.mkstemp(dir=directory, prefix=f".{os.path.basename(path)}.", suffix=".tmp")
    os.close(fd)
    try:
        with h5py.File(tmp, "w") as f:
            yield f
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            os.remove(tmp)
        raise


def _arr1(value, dtype=np.float64) -> np.ndarray:
    return np.atleast_1d(np.asarray(value, dtype=dtype))


def _state_arrays(state) -> dict[str, np.ndarray]:
    out = {}
    for row in _STATE_ROWS:
        out[row.field] = np.asarray(getattr(state, row.field))
    out["t"] = np.asarray(state.t)
    out["dt"] = np.asarray(state.dt)
    out["error"] = np.asarray(state.error)
    n = out["x"].shape[0] if out["x"].ndim == 2 else -1
    for row in _STATE_ROWS:
        want = (n, 3) if row.field in ("x", "v", "a_hydro", "rot_v") else (n,)
        if out[row.field].shape != want:
            raise InputError(f"state.{row.field} has shape {out[row.field].shape}, must be {want}",
                             field=row.field)
    return out


def _write_header(f, n: int, box, dim: int, time: float) -> "Any":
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


def _write_units(f, units: UnitSystem) -> None:
    for group in ("Units", "InternalCodeUnits"):
        g = f.create_group(group)
        for k, v in units.hdf5_attrs().items():
            g.attrs[k] = v


def _write_dataset(group, row: HDF5Field, name: str, data: np.ndarray, units: UnitSystem,
                   gamma: float) -> None:
    """Write one ``/PartType0`` dataset with its unit and description attributes."""
    exps = row.unit_exponents(gamma)
    ds = group.create_dataset(name, data=data)
    for key, e in zip(_EXP_NAMES, exps, strict=True):
        ds.attrs[key] = _arr1(e)
    ds.attrs["a-scale exponent"] = _arr1(0.0)
    ds.attrs["h-scale exponent"] = _arr1(0.0)
    ds.attrs["Description"] = _text(row.description)
    factor = units.factor(exps)
    ds.attrs[_CONV] = _arr1(factor)
    ds.attrs[_CONV_PHYS] = _arr1(factor)
    ds.attrs["Expression for physical CGS units"] = _text(_cgs_expression(factor, exps))
    # As SWIFT writes them; with a = 1 (no cosmology) comoving and physical agree.
    ds.attrs["Value stored as physical"] = _arr1(0, np.int32)
    ds.attrs["Property can be converted to comoving"] = _arr1(1, np.int32)
    ds.attrs["Lossy compression filter"] = _text("None")


def _cgs_expression(factor: float, exps) -> str:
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
    with _atomic_h5(path) as f:
        _write_header(f, arrs["x"].shape[0], box, dim, float(arrs["t"]))
        g = f.create_group("Units")
        for k, v in units.hdf5_attrs().items():
            g.attrs[k] = v
        gas = f.create_group(_GAS)
        for row in _IC_ROWS:
            data = arrs[row.field].astype(np.uint64 if row.field == "id" else np.float64)
            _write_dataset(gas, row, row.ic_dataset, data, units, gamma=5.0 / 3.0)


def write_snapshot(path, state, params, *, time: float | None = None,
                   units: UnitSystem | None = None, code: str = "jaxsph",
                   parameters: dict | None = None) -> None:
    """Write a snapshot that SWIFT's tools and ``swiftsimio.load`` read (``formats.md``).

    Every particle field of ``state`` is written (the table `HDF5_FIELDS`),
    plus ``Entropies`` = (gamma - 1) u rho^(1 - gamma) (0 where rho = 0, i.e. in
    an uninitialised state). ``state.dt`` and ``state.error`` go to the header
    attributes ``TimeStep`` and ``ErrorCode``, so `read_snapshot` gives the state
    back exactly. The values are written as they are (no check), so that the
    last snapshot of a failed run can still be inspected.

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
    """
    import h5py

    units = CGS if units is None else units
    arrs = _state_arrays(state)
    box = checks.check_box(params.box)
    dim = checks.check_dim(params.dim)
    gamma = float(params.gamma)
    time = float(arrs["t"]) if time is None else float(time)
    rho, u = arrs["rho"], arrs["u"]
    with np.errstate(divide="ignore", invalid="ignore"):
        entropy = np.where(rho > 0, (gamma - 1.0) * u * np.power(np.where(rho > 0, rho, 1.0),
                                                                 1.0 - gamma), 0.0)
    arrs["entropy"] = entropy
    with _atomic_h5(path) as f:
        hdr = _write_header(f, arrs["x"].shape[0], box, dim, time)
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
        _write_units(f, units)
        f.create_group("Cosmology").attrs["Cosmological run"] = _arr1(0, np.int32)
        _write_hydro_scheme(f.create_group("HydroScheme"), params)
        _write_parameters(f.create_group("Parameters"), params, parameters)
        gas = f.create_group(_GAS)
        for row in HDF5_FIELDS:
            data = arrs[row.field].astype(np.uint64 if row.field == "id" else np.float64)
            _write_dataset(gas, row, row.dataset, data, units, gamma)
        f["GasParticles"] = h5py.SoftLink(f"/{_GAS}")


def _write_hydro_scheme(g, params) -> None:
    dim, kernel = int(params.dim), str(params.kernel)
    gamma_k = checks.kernel_gamma(dim, kernel)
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
    if isinstance(value, str):
        return _text(value)
    arr = np.asarray(value)
    if arr.dtype.kind in "US":
        return _text(value)
    if arr.dtype == bool:
        return arr.astype(np.int32)
    return arr


def _write_parameters(g, params, extra: dict | None) -> None:
    import dataclasses

    for fld in dataclasses.fields(params):
        g.attrs[fld.name] = _param_value(getattr(params, fld.name))
    for key, value in (extra or {}).items():
        try:
            g.attrs[str(key)] = _param_value(value)
        except TypeError:
            g.attrs[str(key)] = _text(value)


# --------------------------------------------------------------------------- reading


def _fail(path, msg: str, field: str | None = None, particle_id: int | None = None):
    return ICError(f"{os.fspath(path)}: {msg}", field=field, particle_id=particle_id)


@contextlib.contextmanager
def _open(path):
    """Open ``path`` for reading, turning every h5py failure into `ICError`."""
    import h5py

    spath = os.fspath(path)
    if not os.path.exists(spath):
        raise _fail(path, "no such file")
    if os.path.isdir(spath):
        raise _fail(path, "is a directory, not an HDF5 file")
    try:
        f = h5py.File(spath, "r")
    except OSError as err:
        raise _fail(path, f"not a readable HDF5 file (truncated or another format): "
                          f"{_oneline(err)}") from None
    try:
        yield f
    finally:
        with contextlib.suppress(Exception):
            f.close()


def _oneline(err) -> str:
    return " ".join(str(err).split())


def _attr(path, group, name: str, required: bool = True, default=None):
    where = f"/{group.name.strip('/')}"
    try:
        if name not in group.attrs:
            if required:
                raise _fail(path, f"{where} attribute {name} is missing")
            return default
        return group.attrs[name]
    except OSError as err:
        raise _fail(path, f"cannot read {where} attribute {name}: {_oneline(err)}") from None


def _group(path, f, name: str, required: bool = True):
    try:
        if name not in f:
            if required:
                raise _fail(path, f"group /{name} is missing")
            return None
        return f[name]
    except (OSError, KeyError) as err:
        raise _fail(path, f"cannot read group /{name}: {_oneline(err)}") from None


def _ints(path, where: str, value) -> np.ndarray:
    arr = np.atleast_1d(np.asarray(value))
    if arr.ndim != 1 or not np.issubdtype(arr.dtype, np.number):
        raise _fail(path, f"{where} is {arr.tolist()!r}, must be a list of integers")
    if not np.all(np.isfinite(arr)) or not np.all(arr == np.round(arr)):
        raise _fail(path, f"{where} is {arr.tolist()!r}, must be integers")
    return arr.astype(np.int64)


def _read_header(path, f) -> dict:
    hdr = _group(path, f, "Header")
    box = np.atleast_1d(np.asarray(_attr(path, hdr, "BoxSize")))
    if box.shape not in ((1,), (3,)) or not np.issubdtype(box.dtype, np.number):
        raise _fail(path, f"/Header attribute BoxSize is {box.tolist()!r}, must be 1 or 3 numbers")
    box = np.broadcast_to(box.astype(np.float64), (3,)).copy()
    if not np.all(np.isfinite(box)) or np.any(box <= 0):
        raise _fail(path, f"/Header attribute BoxSize is {box.tolist()}, must be finite and > 0",
                    field="box")

    total = _ints(path, "/Header attribute NumPart_Total", _attr(path, hdr, "NumPart_Total"))
    if total.size not in (6, 7):
        raise _fail(path, f"/Header attribute NumPart_Total has {total.size} entries, "
                          "must be 6 or 7")
    high = _attr(path, hdr, "NumPart_Total_HighWord", required=False)
    high = (np.zeros_like(total) if high is None else
            _ints(path, "/Header attribute NumPart_Total_HighWord", high))
    if high.size != total.size:
        raise _fail(path, f"/Header attribute NumPart_Total_HighWord has {high.size} entries, "
                          f"NumPart_Total has {total.size}")
    counts = total + (high << 32)
    if np.any(counts < 0):
        raise _fail(path, f"/Header attribute NumPart_Total is {counts.tolist()}, must be >= 0")
    other = np.flatnonzero(counts[1:])
    if other.size:
        k = int(other[0]) + 1
        raise _fail(path, f"/Header attribute NumPart_Total[{k}] is {counts[k]}: the file has "
                          f"PartType{k} particles, jaxsph reads gas (PartType0) only")

    flag = _attr(path, hdr, "Flag_Entropy_ICs", required=False, default=0)
    flag = _ints(path, "/Header attribute Flag_Entropy_ICs", flag)
    if flag.size == 0 or flag[0] != 0:
        raise _fail(path, f"/Header attribute Flag_Entropy_ICs is {flag.tolist()}, must be 0 "
                          "(InternalEnergy holds specific internal energies, not entropies)")
    nfiles = _attr(path, hdr, "NumFilesPerSnapshot", required=False)
    if nfiles is not None:
        nf = _ints(path, "/Header attribute NumFilesPerSnapshot", nfiles)
        if nf.size != 1 or nf[0] != 1:
            raise _fail(path, f"/Header attribute NumFilesPerSnapshot is {nf.tolist()}, must be 1 "
                              "(multi-file snapshots are not supported)")
    dim = _attr(path, hdr, "Dimension", required=False)
    if dim is None:
        dim = 3
    else:
        d = _ints(path, "/Header attribute Dimension", dim)
        if d.size != 1 or int(d[0]) not in (1, 2, 3):
            raise _fail(path, f"/Header attribute Dimension is {d.tolist()}, must be 1, 2 or 3",
                        field="dim")
        dim = int(d[0])
    time = _attr(path, hdr, "Time", required=False, default=0.0)
    time = np.atleast_1d(np.asarray(time, dtype=np.float64))
    if time.size != 1 or not np.isfinite(time[0]):
        raise _fail(path, f"/Header attribute Time is {time.tolist()}, must be one finite number")
    code = _attr(path, hdr, "Code", required=False, default="")
    if isinstance(code, bytes):
        code = code.decode("utf-8", "replace")
    units_group = _group(path, f, "Units", required=False)
    if units_group is None:
        units = CGS
    else:
        try:
            units = UnitSystem.from_hdf5_attrs(units_group.attrs)
        except ValueError as err:
            raise _fail(path, str(err)) from None
    return dict(box=box, dim=dim, n=int(counts[0]), time=float(time[0]), code=str(code),
                units=units, header=hdr)


def _dataset(path, gas, names: tuple[str, ...], n: int, cols: int | None, kind: str,
             required: bool = True):
    """Read the first present of ``names`` from ``/PartType0`` as a checked array."""
    name = next((nm for nm in names if nm in gas), None)
    if name is None:
        if required:
            alts = " or ".join(f"/PartType0/{nm}" for nm in names)
            raise _fail(path, f"dataset {alts} is missing", field=None)
        return None, None
    where = f"/PartType0/{name}"
    try:
        ds = gas[name]
        shape, dtype = ds.shape, ds.dtype
    except (OSError, KeyError, TypeError) as err:
        raise _fail(path, f"cannot read {where}: {_oneline(err)}") from None
    want = (n,) if cols is None else (n, cols)
    if shape != want:
        wtxt = "(N,)" if cols is None else f"(N, {cols})"
        raise _fail(path, f"{where} has shape {shape}, must be {wtxt} = {want} "
                          f"(N = {n} from /Header NumPart_Total[0])")
    if kind == "f" and dtype.kind != "f":
        raise _fail(path, f"{where} has dtype {dtype}, must be floating point")
    if kind == "i" and dtype.kind not in "iu":
        raise _fail(path, f"{where} has dtype {dtype}, must be an integer type")
    try:
        data = ds[()]
    except (OSError, ValueError, TypeError) as err:
        raise _fail(path, f"cannot read {where} (truncated file?): {_oneline(err)}") from None
    if kind == "f":
        data = np.asarray(data, dtype=np.float64)
    else:
        if data.dtype.kind == "u" and data.size and data.max() > np.iinfo(np.int64).max:
            i = int(np.argmax(data))
            raise _fail(path, f"{where}: id {data[i]} is larger than 2^63 - 1", field="id")
        data = np.asarray(data).astype(np.int64)
    return data, where


def _read_ic_arrays(path, f, hdr, kernel: str):
    gas = _group(path, f, _GAS)
    n = hdr["n"]
    if n == 0:
        raise _fail(path, "no particles (/Header NumPart_Total[0] = 0), need at least one",
                    field="x")
    arrays, where = {}, {}
    for row in _IC_ROWS:
        names = (row.ic_dataset, row.dataset) if row.ic_dataset != row.dataset else (row.dataset,)
        cols = 3 if row.field in ("x", "v") else None
        arrays[row.field], where[row.field] = _dataset(path, gas, names, n, cols,
                                                       "i" if row.field == "id" else "f")
    try:
        checks.check_particles(arrays["x"], arrays["v"], arrays["m"], arrays["h"], arrays["u"],
                               arrays["id"], hdr["box"], hdr["dim"], kernel)
    except InputError as err:
        loc = where.get(err.field, "/PartType0")
        if err.field in ("x", "v") and str(err).startswith("Dimension"):
            loc = f"{loc} (/Header attribute Dimension)"
        raise _fail(path, f"{loc}: {err}", field=err.field, particle_id=err.particle_id) from None
    return gas, arrays


def _meta(hdr) -> dict:
    return dict(box=hdr["box"], dim=hdr["dim"], units=hdr["units"], time=hdr["time"],
                code=hdr["code"])


def read_ics(path, kernel: str = "cubic_spline"):
    """Read SWIFT-format initial conditions (or any snapshot) into a fresh State.

    Accepts SWIFT's IC names (``SmoothingLength``, ``InternalEnergy``) and the
    snapshot names (``SmoothingLengths``, ``InternalEnergies``); ``BoxSize`` a
    scalar or 3 values; ``NumPart_Total`` with 6 or 7 entries (plus the
    optional ``NumPart_Total_HighWord``); float32 or float64 datasets; any
    integer ``ParticleIDs``; an optional ``Dimension`` (default 3, and the data
    must agree with it: components beyond it are 0). ``Flag_Entropy_ICs`` must be
    0. ``/Units`` is optional (cgs). Values are returned in the file's units.

    Parameters
    ----------
    path : str or os.PathLike
        The HDF5 file.
    kernel : str
        The kernel the run will use, for the search-radius check
        (``gamma_K h < L/2``).

    Returns
    -------
    state : State
        ``x v m h u id`` from the file, derived fields 0, ``t`` = ``/Header Time``
        (0 if absent).
    meta : dict
        ``box`` (numpy (3,)), ``dim`` (int), ``units`` (`UnitSystem`, the five
        cgs units), ``time`` (float), ``code`` (``/Header Code``, "" if absent).
    """
    from jaxsph.oracle.state import State

    with _open(path) as f:
        hdr = _read_header(path, f)
        _, a = _read_ic_arrays(path, f, hdr, kernel)
    state = State.from_arrays(a["x"], a["v"], a["m"], a["h"], a["u"], id=a["id"], t=hdr["time"])
    return state, _meta(hdr)


def _attrs_dict(group) -> dict:
    out = {}
    if group is None:
        return out
    for k, v in group.attrs.items():
        if isinstance(v, np.generic) or (isinstance(v, np.ndarray) and v.ndim == 0):
            v = v.item()
        if isinstance(v, bytes):
            v = v.decode("utf-8", "replace")
        out[k] = v
    return out


def _params_from(parameters: dict):
    """Rebuild `Params` from a ``/Parameters`` group written by `write_snapshot`."""
    import dataclasses

    from jaxsph.oracle.state import Params

    kwargs = {}
    for fld in dataclasses.fields(Params):
        if fld.name not in parameters:
            return None
        val = parameters[fld.name]
        try:
            if fld.name == "box":
                if isinstance(val, str):
                    val = val.replace(",", " ").strip("[]() ").split()
                val = tuple(float(b) for b in np.asarray(val).reshape(-1))
            elif isinstance(fld.default, str):
                val = str(val)
            elif isinstance(fld.default, int):
                val = int(np.asarray(val).reshape(-1)[0])
            else:
                val = float(np.asarray(val).reshape(-1)[0])
        except (TypeError, ValueError):
            return None
        kwargs[fld.name] = val
    try:
        return Params(**kwargs)
    except (TypeError, ValueError):
        return None


def read_snapshot(path):
    """Read a snapshot written by `write_snapshot` (or by SWIFT) back into a State.

    The IC fields are required and checked as in `read_ics`; every other particle
    field of `HDF5_FIELDS` is read when present and 0 otherwise (SWIFT snapshots
    lack most of them). ``dt`` and ``error`` come from the header attributes
    ``TimeStep`` (default inf) and ``ErrorCode`` (default 0). A file written by
    `write_snapshot` gives the state back exactly.

    Parameters
    ----------
    path : str or os.PathLike
        The snapshot.

    Returns
    -------
    state : State
        Every particle field, ``t``, ``dt`` and ``error``.
    meta : dict
        As `read_ics`, plus ``params`` (`Params` rebuilt from ``/Parameters``,
        ``None`` if the file was not written by jaxsph), ``parameters`` and
        ``hydro_scheme`` (the groups' attributes as dicts), ``gamma`` (the
        adiabatic index used for ``Entropies``, 5/3 if absent) and ``absent``
        (the fields not in the file, set to 0).
    """
    import jax.numpy as jnp

    from jaxsph.oracle.state import State

    with _open(path) as f:
        hdr = _read_header(path, f)
        parameters = _attrs_dict(_group(path, f, "Parameters", required=False))
        hydro = _attrs_dict(_group(path, f, "HydroScheme", required=False))
        kernel = parameters.get("kernel", "cubic_spline")
        gas, a = _read_ic_arrays(path, f, hdr, kernel if kernel in checks.KERNELS
                                 else "cubic_spline")
        derived, absent = {}, []
        for row in _STATE_ROWS:
            if row.field in a:
                continue
            cols = 3 if row.field in ("a_hydro", "rot_v") else None
            data, _ = _dataset(path, gas, (row.dataset,), hdr["n"], cols, "f", required=False)
            if data is None:
                absent.append(row.field)
            else:
                derived[row.field] = data
        dt = np.atleast_1d(np.asarray(_attr(path, hdr["header"], "TimeStep", required=False,
                                            default=np.inf), dtype=np.float64))[0]
        err = np.atleast_1d(np.asarray(_attr(path, hdr["header"], "ErrorCode", required=False,
                                             default=0)))[0]
    state = State.from_arrays(a["x"], a["v"], a["m"], a["h"], a["u"], id=a["id"], t=hdr["time"],
                              **derived)
    state = state.replace(dt=jnp.asarray(dt, dtype=jnp.float64),
                          error=jnp.asarray(int(err), dtype=jnp.int32))
    meta = _meta(hdr)
    gamma = hydro.get("Adiabatic index", 5.0 / 3.0)
    meta.update(params=_params_from(parameters), parameters=parameters, hydro_scheme=hydro,
                gamma=float(np.asarray(gamma).reshape(-1)[0]), absent=tuple(absent))
    return state, meta


def list_fields() -> list[str]:
    """Return the HDF5 table as lines ``field dataset U_M U_L U_t U_I U_T`` (gamma = 5/3).

    The same format as ``refsph --list-fields``, for comparing the two engines.
    """
    return [" ".join([row.field, row.dataset] + [f"{e:.17g}" for e in row.unit_exponents()])
            for row in HDF5_FIELDS]


__all__ = ["HDF5_FIELDS", "HDF5Field", "HDF5_UNIT_NAMES", "ICError", "list_fields", "read_ics",
           "read_snapshot", "snapshot_path", "write_ics", "write_snapshot"]
