"""Readers of SWIFT-format initial conditions and snapshots (``formats.md``).

The readers take SWIFT's IC names and the snapshot names alike, so any
snapshot can restart a run. Every problem with a file raises `ICError` (a
``ValueError``) with one line that names the file, the group, dataset or
attribute, and the particle id where there is one.
"""

from __future__ import annotations

import contextlib
import dataclasses
import os

import numpy as np

from jaxsph import checks
from jaxsph.checks import InputError
from jaxsph.hdf5.layout import GAS_GROUP, HDF5_FIELDS, IC_ROWS, RESTART_ATTRS, STATE_ROWS
from jaxsph.oracle.state import PARAM_DEFAULTS
from jaxsph.oracle.timeline import MAX_TICKS
from jaxsph.units import CGS, UnitSystem


class ICError(InputError):
    """A file that cannot be read as initial conditions or a snapshot."""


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
    except _LIBRARY_ERRORS as err:
        raise _fail(path, f"not a readable HDF5 file (truncated or another format): "
                          f"{_describe(err)}") from None
    try:
        yield f
    except InputError:
        raise
    except _LIBRARY_ERRORS as err:  # a backstop: every access below is guarded by name
        raise _fail(path, f"cannot read the file: {_describe(err)}") from None
    finally:
        with contextlib.suppress(Exception):
            f.close()


#: What h5py and numpy raise on damaged or unexpected files: h5py 3.16 raises
#: ``RuntimeError`` on corrupted metadata and link loops, ``ValueError`` on types it
#: cannot map, ``TypeError``/``AttributeError`` on objects of the wrong kind.
_LIBRARY_ERRORS = (OSError, RuntimeError, KeyError, ValueError, TypeError, AttributeError,
                   IndexError, OverflowError, MemoryError, SystemError)


def _oneline(err) -> str:
    return " ".join(str(err).split())


def _describe(err) -> str:
    text = _oneline(err)
    if isinstance(err, MemoryError):
        return f"out of memory{': ' + text if text else ''}"
    return text or type(err).__name__


@contextlib.contextmanager
def _guard(path, where: str, what: str = "cannot read"):
    """Turn every library failure inside the block into `ICError` naming ``where``."""
    try:
        yield
    except InputError:
        raise
    except _LIBRARY_ERRORS as err:
        raise _fail(path, f"{what} {where}: {_describe(err)}") from None


def _real_scalar(path, where: str, value, field: str | None = None) -> float:
    """Return one real number (an int or float attribute, not a bool, string or complex)."""
    arr = np.asarray(value)
    if arr.dtype.kind not in "iuf" or arr.size != 1:
        raise _fail(path, f"{where} is {_show(arr)}, must be one real number", field=field)
    val = float(arr.reshape(-1)[0])
    if not np.isfinite(val):
        raise _fail(path, f"{where} is {val}, must be one finite number", field=field)
    return val


def _show(arr) -> str:
    """Return a short repr of an attribute value for a message."""
    try:
        text = repr(arr.tolist()) if arr.dtype.kind != "V" else f"a compound of {arr.dtype}"
    except Exception:  # noqa: BLE001 - a value that cannot even be shown
        text = f"a value of type {arr.dtype}"
    if arr.dtype.kind == "O" and arr.size == 0:
        text = "empty"
    return text if len(text) <= 80 else text[:77] + "..."


def _attr(path, group, name: str, required: bool = True, default=None):
    where = f"/{group.name.strip('/')}"
    with _guard(path, f"{where} attribute {name}"):
        if name not in group.attrs:
            if required:
                raise _fail(path, f"{where} attribute {name} is missing")
            return default
        value = group.attrs[name]
    import h5py

    if isinstance(value, h5py.Empty):
        raise _fail(path, f"{where} attribute {name} is empty (no value)")
    return value


def _group(path, f, name: str, required: bool = True):
    import h5py

    with _guard(path, f"group /{name}"):
        if name not in f:
            if required:
                raise _fail(path, f"group /{name} is missing")
            return None
        obj = f[name]
    if not isinstance(obj, h5py.Group):
        kind = "a dataset" if isinstance(obj, h5py.Dataset) else "not a group (a named datatype?)"
        raise _fail(path, f"/{name} is {kind}, must be a group")
    return obj


def _ints(path, where: str, value) -> np.ndarray:
    arr = np.atleast_1d(np.asarray(value))
    if arr.ndim != 1 or arr.dtype.kind not in "iuf":
        raise _fail(path, f"{where} is {_show(arr)}, must be a list of integers")
    if (not np.all(np.isfinite(arr)) or not np.all(arr == np.round(arr))
            or not np.all(np.abs(arr) < 2.0**63)):
        raise _fail(path, f"{where} is {_show(arr)}, must be integers")
    return arr.astype(np.int64)


def _read_header(path, f) -> dict:
    """Read and check ``/Header`` and ``/Units``: box, dim, N, time, code, units."""
    hdr = _group(path, f, "Header")
    box = _header_box(path, hdr)
    n = _header_gas_count(path, hdr)
    _check_header_flags(path, hdr)
    dim = _attr(path, hdr, "Dimension", required=False)
    if dim is None:
        dim = 3
    else:
        d = _ints(path, "/Header attribute Dimension", dim)
        if d.size != 1 or int(d[0]) not in (1, 2, 3):
            raise _fail(path, f"/Header attribute Dimension is {d.tolist()}, must be 1, 2 or 3",
                        field="dim")
        dim = int(d[0])
    time = _real_scalar(path, "/Header attribute Time",
                        _attr(path, hdr, "Time", required=False, default=0.0), field="t")
    code = _attr(path, hdr, "Code", required=False, default="")
    if isinstance(code, bytes):
        code = code.decode("utf-8", "replace")
    elif isinstance(code, np.ndarray):
        code = " ".join(str(c) for c in code.reshape(-1)[:4])
    return dict(box=box, dim=dim, n=n, time=time, code=str(code),
                units=_read_units(path, f), header=hdr)


def _header_box(path, hdr) -> np.ndarray:
    """Return ``BoxSize`` as 3 sides (a scalar is a cube), checked finite and > 0."""
    box = np.atleast_1d(np.asarray(_attr(path, hdr, "BoxSize")))
    if box.shape not in ((1,), (3,)) or box.dtype.kind not in "iuf":
        raise _fail(path, f"/Header attribute BoxSize is {_show(box)}, must be 1 or 3 numbers",
                    field="box")
    box = np.broadcast_to(box.astype(np.float64), (3,)).copy()
    if not np.all(np.isfinite(box)) or np.any(box <= 0):
        raise _fail(path, f"/Header attribute BoxSize is {box.tolist()}, must be finite and > 0",
                    field="box")
    return box


def _header_gas_count(path, hdr) -> int:
    """Return the number of gas particles, refusing files with other particle types."""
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
    if np.any(total < 0) or np.any(total >= 2**63):
        raise _fail(path, f"/Header attribute NumPart_Total is {total.tolist()}, "
                          "must be >= 0")
    if np.any(high < 0) or np.any(high >= 2**31) or np.any(high * (total >= 2**32)):
        raise _fail(path, f"/Header attribute NumPart_Total_HighWord is {high.tolist()}, must be "
                          "in [0, 2^31) (the high 32 bits of a count; NumPart_Total then holds "
                          "the low 32 bits)")
    # Python ints: (high << 32) + total cannot wrap.
    counts = np.array([(int(hw) << 32) + int(lw) for lw, hw in zip(total, high, strict=True)],
                      dtype=np.int64)
    other = np.flatnonzero(counts[1:])
    if other.size:
        k = int(other[0]) + 1
        raise _fail(path, f"/Header attribute NumPart_Total[{k}] is {counts[k]}: the file has "
                          f"PartType{k} particles, jaxsph reads gas (PartType0) only")
    return int(counts[0])


def _check_header_flags(path, hdr) -> None:
    """Refuse entropy initial conditions and multi-file snapshots."""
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


def _read_units(path, f) -> UnitSystem:
    """Return the code units of ``/Units`` (cgs where the group is absent)."""
    units_group = _group(path, f, "Units", required=False)
    if units_group is None:
        return CGS
    try:
        return UnitSystem.from_hdf5_attrs(units_group.attrs)
    except ValueError as err:
        raise _fail(path, str(err)) from None
    except _LIBRARY_ERRORS as err:
        raise _fail(path, f"cannot read /Units: {_describe(err)}") from None


def _dataset(path, gas, names: tuple[str, ...], n: int, cols: int | None, kind: str,
             required: bool = True):
    """Read the first present of ``names`` from ``/PartType0`` as a checked array."""
    import h5py

    with _guard(path, " or ".join(f"/PartType0/{nm}" for nm in names)):
        name = next((nm for nm in names if nm in gas), None)
    if name is None:
        if required:
            alts = " or ".join(f"/PartType0/{nm}" for nm in names)
            raise _fail(path, f"dataset {alts} is missing", field=None)
        return None, None
    where = f"/PartType0/{name}"
    with _guard(path, where):
        ds = gas[name]
        if not isinstance(ds, h5py.Dataset):
            kind = "a group" if isinstance(ds, h5py.Group) else "a named datatype"
            raise _fail(path, f"{where} is {kind}, must be a dataset")
        shape, dtype = ds.shape, ds.dtype
    want = (n,) if cols is None else (n, cols)
    if shape != want:
        wtxt = "(N,)" if cols is None else f"(N, {cols})"
        raise _fail(path, f"{where} has shape {shape}, must be {wtxt} = {want} "
                          f"(N = {n} from /Header NumPart_Total[0])")
    if kind == "f" and dtype.kind != "f":
        raise _fail(path, f"{where} has dtype {dtype}, must be floating point")
    if kind == "i" and dtype.kind not in "iu":
        raise _fail(path, f"{where} has dtype {dtype}, must be an integer type")
    _check_storage(path, where, ds, n, cols, dtype)
    with _guard(path, f"{where} (truncated file?)"):
        data = ds[()]
    if kind == "f":
        data = np.asarray(data, dtype=np.float64)
    else:
        if data.dtype.kind == "u" and data.size and data.max() > np.iinfo(np.int64).max:
            i = int(np.argmax(data))
            raise _fail(path, f"{where}: id {data[i]} is larger than 2^63 - 1", field="id")
        data = np.asarray(data).astype(np.int64)
    return data, where


def _available_memory() -> int:
    """Bytes of memory this process may still use (MemAvailable; physical memory else)."""
    try:
        with open("/proc/meminfo", encoding="ascii") as fh:
            for line in fh:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    try:
        return os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")
    except (OSError, ValueError, AttributeError):
        return 2**63 - 1


#: float64 values per particle that reading initial conditions holds (x, v: 3 each;
#: m, h, u, id), twice (the file's values and their float64 copies).
_IC_BYTES_PER_PARTICLE = 2 * 8 * 10


def _check_claimed_n(path, n: int) -> None:
    """Refuse a claimed N whose arrays cannot fit in the memory available, before reading."""
    need, have = n * _IC_BYTES_PER_PARTICLE, _available_memory()
    if need > have:
        raise _fail(path, f"/Header attribute NumPart_Total[0] claims N = {n} particles, which "
                          f"need {need / 2**30:.3g} GiB to read; only {have / 2**30:.3g} GiB "
                          "of memory is available", field="x")


def _check_storage(path, where: str, ds, n: int, cols, dtype) -> None:
    """Refuse a dataset whose claimed size the file does not store (never-written chunks)."""
    need = n * (cols or 1) * dtype.itemsize
    with _guard(path, where):
        filtered = bool(ds.compression) or bool(ds.id.get_create_plist().get_nfilters())
        stored = ds.id.get_storage_size()
    if not filtered and stored < need:
        raise _fail(path, f"{where} claims {n} particles ({need} bytes) but the file stores only "
                          f"{stored} bytes of it (never written or truncated)")


def _read_ic_arrays(path, f, hdr, kernel: str):
    gas = _group(path, f, GAS_GROUP)
    n = hdr["n"]
    if n == 0:
        raise _fail(path, "no particles (/Header NumPart_Total[0] = 0), need at least one",
                    field="x")
    _check_claimed_n(path, n)
    arrays, where = {}, {}
    for row in IC_ROWS:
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


#: The time-line attributes of ``/Header`` (restart files) and their defaults.
_TIMELINE_ATTRS = (("TimeLineBegin", "time_begin"), ("TimeLineEnd", "time_end"))


def is_restart_file(path) -> bool:
    """Return whether ``path`` is a restart file (``formats.md`` §2 "Restart files").

    A restart file is a snapshot that holds the whole state: every dataset of
    `HDF5_FIELDS` in ``/PartType0`` (``PredictedVelocities``, ``FullVelocities``,
    ``FullInternalEnergies``, ``TimeBins`` among them) and the ``/Header``
    attributes ``Integrator``, ``IntegerTime``, ``TimeLineBegin``, ``TimeLineEnd``
    and ``TimeStep``; both engines write one at every output, and a run given one
    as initial conditions continues from it without initialising (the C twin is
    ``io_is_restart`` of ``reference_c/src/io.h``). Only the names and the storage
    types are looked at: `read_snapshot` checks the values. The floating-point
    datasets must be stored in 64 bits: a snapshot written with
    ``precision="float32"`` (``/Header OutputPrecision``) has lost bits and is
    read as initial conditions instead. A file that cannot be opened is not one.
    """
    import h5py

    try:
        with h5py.File(os.fspath(path), "r") as f:
            hdr, gas = f.get("Header"), f.get(GAS_GROUP)
            if not isinstance(hdr, h5py.Group) or not isinstance(gas, h5py.Group):
                return False
            return _restart_layout(hdr, gas)
    except _LIBRARY_ERRORS:
        return False


def _restart_layout(hdr, gas) -> bool:
    """Whether ``/Header`` and ``/PartType0`` have the restart layout (`is_restart_file`)."""
    import h5py

    if not all(name in hdr.attrs for name in RESTART_ATTRS):
        return False
    for row in HDF5_FIELDS:
        if row.dataset not in gas:
            return False
        ds = gas[row.dataset]
        if (row.dtype == "f8" and isinstance(ds, h5py.Dataset) and ds.dtype.kind == "f"
                and ds.dtype.itemsize < 8):
            return False  # a float32 snapshot (OutputPrecision): not the exact state
    return True


def _read_restart_header(path, hdr) -> dict:
    """Read ``Integrator``, ``IntegerTime`` and the time line of ``/Header`` (when present)."""
    out = {"integrator": None, "tick": 0, "time_begin": np.nan, "time_end": np.nan}
    integ = _attr(path, hdr, "Integrator", required=False)
    if integ is not None:
        if isinstance(integ, np.ndarray) and integ.size == 1:
            integ = integ.reshape(-1)[0]
        if isinstance(integ, bytes):
            integ = integ.decode("utf-8", "replace")
        if integ not in ("bins", "global"):
            raise _fail(path, f"/Header attribute Integrator is {integ!r}, must be 'bins' or "
                              "'global'", field="integrator")
        out["integrator"] = integ
    tick = _attr(path, hdr, "IntegerTime", required=False)
    if tick is not None:
        t = _ints(path, "/Header attribute IntegerTime", tick)
        if t.size != 1 or not 0 <= t[0] <= MAX_TICKS:
            raise _fail(path, f"/Header attribute IntegerTime is {t.tolist()}, must be one "
                              f"integer from 0 to 2^57", field="tick")
        out["tick"] = int(t[0])
    for name, key in _TIMELINE_ATTRS:
        val = _attr(path, hdr, name, required=False)
        if val is None:
            continue
        arr = np.atleast_1d(np.asarray(val))
        if arr.size != 1 or arr.dtype.kind not in "iuf":
            raise _fail(path, f"/Header attribute {name} is {_show(arr)}, must be one number "
                              "(NaN: no time line)", field=key)
        out[key] = float(arr[0])
    begin, end = out["time_begin"], out["time_end"]
    if not (np.isnan(begin) and np.isnan(end)) and not (
            np.isfinite(begin) and np.isfinite(end) and end > begin):
        raise _fail(path, f"/Header attributes TimeLineBegin, TimeLineEnd are {begin}, {end}: "
                          "must be finite with TimeLineEnd > TimeLineBegin (or both NaN: no "
                          "time line)", field="time_begin")
    return out


def _read_state_rows(path, gas, n: int, a: dict, box, dim: int, kernel: str):
    """Read every state row of the table that the IC arrays ``a`` lack (0 / defaults if absent).

    ``PredictedVelocities`` replaces ``a["v"]`` (checked like the IC velocities);
    the other fields are taken as they are, so that the last snapshot of a failed
    run can still be read.
    """
    derived, absent = {}, []
    for row in STATE_ROWS:
        if row.field in a and row.field != "v":
            continue
        cols = 3 if row.field in ("v", "a_hydro", "rot_v", "v_full") else None
        kind = "i" if row.dtype.startswith("i") else "f"
        data, where = _dataset(path, gas, (row.dataset,), n, cols, kind, required=False)
        if data is None:
            if row.field != "v":
                absent.append(row.field)
            continue
        if row.field == "v":  # checked as the IC velocities are; the rest as they are
            try:
                checks.check_particles(a["x"], data, a["m"], a["h"], a["u"], a["id"],
                                       box, dim, kernel)
            except InputError as err:
                raise _fail(path, f"{where}: {err}", field=err.field,
                            particle_id=err.particle_id) from None
        if row.field == "v":
            a["v"] = data  # the predicted velocity, not the snapshot's Velocities
        else:
            derived[row.field] = data
    return derived, absent


def read_snapshot(path):
    """Read a snapshot written by `write_snapshot` (or by SWIFT) back into a State.

    The IC fields are required and checked as in `read_ics`; every other particle
    field of `HDF5_FIELDS` is read when present and 0 otherwise (SWIFT snapshots
    lack most of them; ``v_full`` and ``u_full`` default to ``v`` and ``u``).
    ``v`` is ``PredictedVelocities`` when the file has it (``Velocities`` holds
    the velocity at the snapshot time, ``formats.md`` §2), else ``Velocities``.
    ``dt``, ``error``, ``tick`` and the time line come from the header attributes
    ``TimeStep`` (default inf), ``ErrorCode`` (default 0), ``IntegerTime``
    (default 0), ``TimeLineBegin`` and ``TimeLineEnd`` (default NaN). A file
    written by `write_snapshot` gives the state back exactly; it is a restart file
    (`is_restart_file`). A ``precision="float32"`` snapshot reads too (its values
    converted to float64), and is no restart file.

    Parameters
    ----------
    path : str or os.PathLike
        The snapshot.

    Returns
    -------
    state : State
        Every particle field and every scalar of the state.
    meta : dict
        As `read_ics`, plus ``params`` (`Params` rebuilt from ``/Parameters``,
        ``None`` if the file was not written by jaxsph), ``parameters`` and
        ``hydro_scheme`` (the groups' attributes as dicts), ``gamma`` (the
        adiabatic index used for ``Entropies``, 5/3 if absent), ``absent``
        (the fields not in the file, set to 0 or their defaults), ``integrator``
        (``/Header Integrator``, ``None`` if absent) and ``restart`` (whether the
        file is a restart file).
    """
    import jax.numpy as jnp

    from jaxsph.oracle.state import State

    with _open(path) as f:
        hdr = _read_header(path, f)
        with _guard(path, "group /Parameters"):
            parameters = _attrs_dict(_group(path, f, "Parameters", required=False))
        with _guard(path, "group /HydroScheme"):
            hydro = _attrs_dict(_group(path, f, "HydroScheme", required=False))
        kernel = parameters.get("kernel", "cubic_spline")
        gas, a = _read_ic_arrays(path, f, hdr, kernel if kernel in checks.KERNELS
                                 else "cubic_spline")
        derived, absent = _read_state_rows(path, gas, hdr["n"], a, hdr["box"], hdr["dim"],
                                           kernel if kernel in checks.KERNELS
                                           else "cubic_spline")
        dt = np.atleast_1d(np.asarray(_attr(path, hdr["header"], "TimeStep", required=False,
                                            default=np.inf)))
        if dt.size != 1 or dt.dtype.kind not in "iuf" or np.isnan(dt[0]) or not dt[0] > 0:
            raise _fail(path, f"/Header attribute TimeStep is {_show(dt)}, must be one number "
                              "> 0 (inf for none)", field="dt")
        dt = float(dt[0])
        err = _ints(path, "/Header attribute ErrorCode",
                    _attr(path, hdr["header"], "ErrorCode", required=False, default=0))
        if err.size != 1 or not 0 <= err[0] < 2**31:
            raise _fail(path, f"/Header attribute ErrorCode is {err.tolist()}, must be one "
                              "integer in [0, 2^31)", field="error")
        err = err[0]
        line = _read_restart_header(path, hdr["header"])
        with _guard(path, "/Header"):
            restart = _restart_layout(hdr["header"], gas)
    state = State.from_arrays(a["x"], a["v"], a["m"], a["h"], a["u"], id=a["id"], t=hdr["time"],
                              **derived)
    state = state.replace(dt=jnp.asarray(dt, dtype=jnp.float64),
                          error=jnp.asarray(int(err), dtype=jnp.int32),
                          tick=jnp.asarray(line["tick"], dtype=jnp.int64),
                          time_begin=jnp.asarray(line["time_begin"], dtype=jnp.float64),
                          time_end=jnp.asarray(line["time_end"], dtype=jnp.float64))
    meta = _meta(hdr)
    gamma = _real_scalar(path, "/HydroScheme attribute Adiabatic index",
                         hydro.get("Adiabatic index", PARAM_DEFAULTS["gamma"]), field="gamma")
    meta.update(params=_params_from(parameters), parameters=parameters, hydro_scheme=hydro,
                gamma=gamma, absent=tuple(absent), integrator=line["integrator"],
                restart=bool(restart))
    return state, meta
