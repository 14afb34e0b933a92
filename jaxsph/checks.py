"""Input checks shared by the HDF5 reader, the built-in cases, the CLI and the engines.

Every check raises `InputError` (a ``ValueError``) with a one-line message that
names the field, the particle id and the value, in the words of
``docs/conventions.md`` "Bad input" (``h of particle 17 is -0.1, must be > 0``);
the C engine prints the same words. Vector components are named ``x[0]`` ...
``v[2]``, as the C reader names them.
"""

from __future__ import annotations

import jax
import numpy as np

from jaxsph.oracle.kernels import KERNELS, kernel_gamma
from jaxsph.oracle.state import INTEGRATORS

_AXES = ("x", "y", "z")
_FIX_DTYPE = ("convert with np.asarray(..., dtype=np.float64) and enable 64-bit JAX "
              "with jax.config.update('jax_enable_x64', True)")


class InputError(ValueError):
    """Bad input: a ``ValueError`` that also records what it is about.

    Attributes
    ----------
    field : str or None
        The particle field (``x v m h u id``) or parameter concerned.
    particle_id : int or None
        The id of the offending particle, where there is one.
    """

    def __init__(self, message: str, field: str | None = None, particle_id: int | None = None):
        super().__init__(message)
        self.field = field
        self.particle_id = particle_id


def fmt(value) -> str:
    """Format a number for a message: shortest round-trip repr, ``2`` for ``2.0``."""
    val = float(value)
    if val.is_integer() and abs(val) < 1e16:
        return str(int(val))
    return repr(val)


def check_dim(dim) -> int:
    """Return ``dim`` as an int, raising `InputError` unless it is 1, 2 or 3."""
    if isinstance(dim, bool) or not isinstance(dim, (int, np.integer)) or dim not in (1, 2, 3):
        raise InputError(f"dim is {dim!r}, must be 1, 2 or 3", field="dim")
    return int(dim)


def check_kernel(kernel) -> str:
    """Return ``kernel``, raising `InputError` unless it is one of `KERNELS`."""
    if kernel not in KERNELS:
        raise InputError(f"kernel is {kernel!r}, must be one of {', '.join(KERNELS)}",
                         field="kernel")
    return kernel


def check_box(box) -> np.ndarray:
    """Return the box as a float64 array of 3 sides, raising `InputError` if it is not.

    Parameters
    ----------
    box : array_like, shape (3,)
        Side lengths; all must be finite and > 0 (the unused sides of a 1D or 2D
        box too).

    Returns
    -------
    numpy.ndarray, shape (3,)
        The sides.
    """
    try:
        arr = np.asarray(box, dtype=np.float64)
    except (TypeError, ValueError):
        raise InputError(f"box is {box!r}, must be 3 finite positive sides", field="box") from None
    if arr.shape != (3,) or not np.all(np.isfinite(arr)) or np.any(arr <= 0):
        raise InputError(f"box is {arr.tolist()}, must be 3 finite positive sides", field="box")
    return arr


def is_concrete(*arrays) -> bool:
    """Whether all arrays hold values (not JAX tracers), so that values can be checked."""
    return not any(isinstance(a, jax.core.Tracer) for a in arrays)


def _first(bad: np.ndarray) -> int:
    return int(np.flatnonzero(bad)[0])


def _shape_dtype(name: str, arr: np.ndarray, shape: tuple[int, ...], float_field: bool) -> None:
    want = "(N, 3)" if len(shape) == 2 else "(N,)"
    if arr.shape != shape:
        raise InputError(f"{name} has shape {arr.shape}, must be {want} = {shape}", field=name)
    if float_field:
        if arr.dtype != np.float64:
            raise InputError(f"{name} has dtype {arr.dtype}, must be float64: {_FIX_DTYPE}",
                             field=name)
    elif not np.issubdtype(arr.dtype, np.integer):
        raise InputError(f"{name} has dtype {arr.dtype}, must be an integer type (int64)",
                         field=name)


def check_particles(x, v, m, h, u, ids, box, dim, kernel: str = "cubic_spline") -> None:
    """Check initial-condition arrays; raise `InputError` naming the first problem.

    In order: shapes and dtypes (float64 only, integer ids), N > 0, finite x, v,
    m, h, u, then ``m > 0``, ``h > 0``, ``u >= 0``, m and h normal numbers
    (``>= 2.2250738585072014e-308``, not subnormal), ids ``>= 0``, zero
    components at and beyond ``dim``, positions in ``[0, L)`` on the active
    axes, search radius ``gamma_K h < L/2`` on the active axes
    (``docs/conventions.md`` "Neighbours"), unique ids. The first offending
    particle in array order is named by its id.

    Parameters
    ----------
    x, v : array_like, shape (N, 3)
        Positions and velocities (float64).
    m, h, u : array_like, shape (N,)
        Masses, smoothing lengths, specific internal energies (float64).
    ids : array_like of int, shape (N,)
        Particle ids.
    box : array_like, shape (3,)
        Periodic box sides.
    dim : int
        Number of active axes, 1, 2 or 3.
    kernel : str
        Kernel name, for gamma_K.
    """
    dim = check_dim(dim)
    check_kernel(kernel)
    box = check_box(box)
    arrays = _checked_arrays(x=x, v=v, m=m, h=h, u=u, id=ids)
    ids = arrays["id"]
    _check_finite(arrays, ids)
    _check_signs(arrays, ids)
    _check_inactive_axes(arrays, ids, dim)
    _check_in_box(arrays["x"], ids, box, dim)
    _check_search_radius(arrays["h"], ids, box, dim, kernel)
    _check_unique(ids)


def _checked_arrays(**fields) -> dict[str, np.ndarray]:
    """Return the fields as numpy arrays after checking their shapes, dtypes and N > 0."""
    arrays = {k: np.asarray(a) for k, a in fields.items()}
    xa = arrays["x"]
    if xa.ndim != 2 or xa.shape[1:] != (3,):
        raise InputError(f"x has shape {xa.shape}, must be (N, 3)", field="x")
    n = xa.shape[0]
    for name, arr in arrays.items():
        shape = (n, 3) if name in ("x", "v") else (n,)
        _shape_dtype(name, arr, shape, float_field=(name != "id"))
    if n == 0:
        raise InputError("no particles (N = 0), need at least one", field="x")
    return arrays


def _check_finite(arrays: dict, ids: np.ndarray) -> None:
    for name in ("x", "v", "m", "h", "u"):
        arr = arrays[name]
        bad = ~np.isfinite(arr)
        if bad.any():
            if arr.ndim == 2:
                i, k = np.argwhere(bad)[0]
                comp = f"{name}[{k}]"
                raise InputError(f"{comp} of particle {ids[i]} is {fmt(arr[i, k])}, must be finite",
                                 field=name, particle_id=int(ids[i]))
            i = _first(bad)
            raise InputError(f"{name} of particle {ids[i]} is {fmt(arr[i])}, must be finite",
                             field=name, particle_id=int(ids[i]))


def _check_signs(arrays: dict, ids: np.ndarray) -> None:
    for name, bad, rule in (("m", arrays["m"] <= 0, "> 0"), ("h", arrays["h"] <= 0, "> 0"),
                            ("u", arrays["u"] < 0, ">= 0")):
        if bad.any():
            i = _first(bad)
            raise InputError(f"{name} of particle {ids[i]} is {fmt(arrays[name][i])}, "
                             f"must be {rule}", field=name, particle_id=int(ids[i]))
    tiny = float(np.finfo(np.float64).tiny)
    for name in ("m", "h"):  # subnormal: m / h^dim and the forces overflow or lose all digits
        bad = arrays[name] < tiny
        if bad.any():
            i = _first(bad)
            raise InputError(f"{name} of particle {ids[i]} is {fmt(arrays[name][i])}, must be "
                             f">= {tiny!r} (the smallest normal float64)", field=name,
                             particle_id=int(ids[i]))
    if (ids < 0).any():
        i = _first(ids < 0)
        raise InputError(f"id of particle {ids[i]} is {ids[i]}, must be >= 0", field="id",
                         particle_id=int(ids[i]))


def _check_inactive_axes(arrays: dict, ids: np.ndarray, dim: int) -> None:
    for name in ("x", "v"):
        arr = arrays[name]
        bad = arr[:, dim:] != 0
        if bad.any():
            i, k = np.argwhere(bad)[0]
            k += dim
            comp = f"{name}[{k}]"
            raise InputError(f"Dimension is {dim} but particle {ids[i]} has {comp} = "
                             f"{fmt(arr[i, k])}, must be 0", field=name, particle_id=int(ids[i]))


def _check_in_box(xa: np.ndarray, ids: np.ndarray, box: np.ndarray, dim: int) -> None:
    for k in range(dim):
        bad = (xa[:, k] < 0) | (xa[:, k] >= box[k])
        if bad.any():
            i = _first(bad)
            raise InputError(f"x[{k}] of particle {ids[i]} is {fmt(xa[i, k])}, must be in "
                             f"[0, {fmt(box[k])})", field="x", particle_id=int(ids[i]))


def _check_search_radius(h: np.ndarray, ids: np.ndarray, box: np.ndarray, dim: int,
                         kernel: str) -> None:
    gamma_k = kernel_gamma(dim, kernel)
    half = float(np.min(box[:dim])) / 2.0
    k_min = int(np.argmin(box[:dim]))
    bad = gamma_k * h >= half
    if bad.any():
        i = _first(bad)
        raise InputError(f"h of particle {ids[i]} is {fmt(h[i])}, must be < "
                         f"{half / gamma_k:.6g} (search radius gamma_K h = "
                         f"{gamma_k * h[i]:.6g} must be < L/2 = {fmt(half)} on axis "
                         f"{_AXES[k_min]})", field="h", particle_id=int(ids[i]))


def _check_unique(ids: np.ndarray) -> None:
    uniq, counts = np.unique(ids, return_counts=True)
    if (counts > 1).any():
        dup = uniq[_first(counts > 1)]
        where = np.flatnonzero(ids == dup)
        shown = ", ".join(str(j) for j in where[:4]) + (", ..." if where.size > 4 else "")
        raise InputError(f"id {dup} is used by {where.size} particles (at indices {shown}), "
                         "ids must be unique", field="id", particle_id=int(dup))


# ------------------------------------------------------------------ run parameters

#: The one table of run-parameter rules (``docs/conventions.md`` "Bad input"):
#: name -> (kind, low, low_inclusive, infinite allowed). ``kind`` is ``"int"``
#: (an integer, not a bool, not a float with a fraction) or ``"float"`` (a real
#: number: not a bool, a string or a complex). ``Params.check`` applies it to the
#: float and integer parameters; the C engine's ``engine_check_params``
#: (``reference_c/src/engine_fields.c``) holds the same rules in the same order.
PARAM_RULES: dict[str, tuple[str, float, bool, bool]] = {
    "eta": ("float", 0.0, False, False),
    "h_tolerance": ("float", 0.0, False, False),
    "max_h_iterations": ("int", 1, True, False),
    "h_min": ("float", 0.0, True, False),
    "h_max": ("float", 0.0, False, True),
    "gamma": ("float", 1.0, False, False),
    "alpha": ("float", 0.0, True, False),
    "cfl": ("float", 0.0, False, False),
    "max_volume_change": ("float", 1.0, False, False),
    "dt_max": ("float", 0.0, False, True),
    "dt_min": ("float", 0.0, True, False),
    "limiter": ("int", 0, True, False),
}


def _real(name: str, value, kind: str):
    """Return ``value`` as a Python float or int, or raise `InputError` naming ``name``."""
    arr = np.asarray(value) if not isinstance(value, (str, bytes)) else None
    if (arr is None or isinstance(value, (bool, np.bool_)) or arr.dtype.kind not in "iuf"
            or arr.size != 1):
        raise InputError(f"{name} is {value!r}, must be "
                         f"{'an integer' if kind == 'int' else 'a real number'}", field=name)
    val = arr.reshape(-1)[0]
    if kind == "int":
        if arr.dtype.kind == "f" and not (np.isfinite(val) and float(val).is_integer()):
            raise InputError(f"{name} is {fmt(val)}, must be an integer", field=name)
        return int(val)
    return float(val)


def check_param(name: str, value):
    """Check one run parameter against `PARAM_RULES`; return it as a float or int."""
    kind, low, inclusive, inf_ok = PARAM_RULES[name]
    val = _real(name, value, kind)
    # Floats as repr() shows them ("1.0"), integers as integers: the C engine's words.
    shown, bound = (repr(float(val)), repr(float(low))) if kind == "float" else (val, low)
    if kind == "float" and not (np.isfinite(val) or (inf_ok and val == np.inf)):
        raise InputError(f"{name} is {shown}, must be finite"
                         + (" (or inf)" if inf_ok else ""), field=name)
    if not (val >= low if inclusive else val > low):
        raise InputError(f"{name} is {shown}, must be {'>=' if inclusive else '>'} {bound}",
                         field=name)
    return val


def check_params(values: dict) -> dict:
    """Check a mapping of run parameters as a whole; return the checked values.

    Every key must be ``dim``, ``box``, ``kernel`` or a key of `PARAM_RULES`;
    each value is checked by its rule, then ``h_min < h_max``. Raises
    `InputError` naming the first offending parameter.
    """
    out = {}
    for name, value in values.items():
        if name == "dim":
            out[name] = check_dim(value)
        elif name == "box":
            out[name] = tuple(float(b) for b in check_box(value))
        elif name == "kernel":
            out[name] = check_kernel(value)
        elif name == "integrator":
            if value not in INTEGRATORS:
                raise InputError(f"integrator is {value!r}, must be one of "
                                 f"{', '.join(INTEGRATORS)}", field=name)
            out[name] = value
        elif name in PARAM_RULES:
            out[name] = check_param(name, value)
        else:
            raise InputError(f"unknown parameter {name!r}; known: dim, box, kernel, "
                             f"integrator, {', '.join(PARAM_RULES)}", field=name)
    if out.get("limiter", 0) > 1:
        raise InputError(f"limiter is {out['limiter']}, must be 0 or 1", field="limiter")
    if "dt_min" in out and "dt_max" in out and not out["dt_min"] <= out["dt_max"]:
        raise InputError(f"dt_min, dt_max are {out['dt_min']!r}, {out['dt_max']!r}: "
                         "need dt_min <= dt_max", field="dt_min")
    if "h_min" in out and "h_max" in out and not out["h_min"] < out["h_max"]:
        raise InputError(f"h_min, h_max are {out['h_min']!r}, {out['h_max']!r}: "
                         "need 0 <= h_min < h_max", field="h_min")
    return out


def check_run_options(t0: float | None = None, t_end=None, steps=None, dt=None,
                      snapshots=None, threads=None) -> None:
    """Check a run's options before anything is computed (``--t-end``, ``--steps``, ...).

    ``t_end`` finite and after the start ``t0`` (where known); ``steps`` an
    integer >= 0; ``dt`` finite and > 0; ``snapshots`` an integer >= 0;
    ``threads`` an integer >= 1. Raises `InputError` naming the option.
    """
    if t_end is not None:
        t = _real("t_end", t_end, "float")
        if not np.isfinite(t):
            raise InputError(f"t_end is {fmt(t)}, must be finite", field="t_end")
        if t0 is not None and not t >= t0:
            raise InputError(f"t_end is {fmt(t)}, before the start time {fmt(t0)}",
                             field="t_end")
    if dt is not None:
        d = _real("dt", dt, "float")
        if not (np.isfinite(d) and d > 0):
            raise InputError(f"dt is {fmt(d)}, must be finite and > 0", field="dt")
    for name, value, low in (("steps", steps, 0), ("snapshots", snapshots, 0),
                             ("threads", threads, 1)):
        if value is not None:
            v = _real(name, value, "int")
            if v < low:
                raise InputError(f"{name} is {v}, must be >= {low}", field=name)
