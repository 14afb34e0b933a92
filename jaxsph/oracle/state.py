"""Particle state, run parameters and error codes of the JAX oracle.

`State` and `Params` are frozen dataclasses registered as JAX pytrees: every
array and every float parameter is a leaf (so `jax.grad` reaches it without a
recompile), while what fixes shapes or control flow (`dim`, `kernel`,
`max_h_iterations`) is static metadata.

Particle fields are spelled once here and used unchanged by the C engine
(`struct part`), the HDF5 tables, reports and tests (see ``docs/conventions.md``).
Between steps the state is *synchronised*: ``v`` and ``u`` are both the full and
the predicted values (``equations.md`` §5 after kick2).
"""

from __future__ import annotations

import dataclasses
import enum
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

KERNELS = ("cubic_spline", "wendland_c2")

#: Per-particle fields, in the order reports and comparisons list them.
#: name -> (shape suffix, meaning)
PARTICLE_FIELDS: dict[str, tuple[tuple[int, ...], str]] = {
    "id": ((), "unique particle id (int64)"),
    "x": ((3,), "position, wrapped into [0, L) on the active axes"),
    "v": ((3,), "velocity (full = predicted between steps)"),
    "m": ((), "mass"),
    "h": ((), "smoothing length (twice the kernel's standard deviation)"),
    "u": ((), "specific internal energy"),
    "rho": ((), "density, equations.md §2"),
    "rho_dh": ((), "d rho / d h"),
    "wcount": ((), "kernel number density n_i"),
    "wcount_dh": ((), "d n_i / d h"),
    "div_v": ((), "velocity divergence"),
    "rot_v": ((3,), "velocity curl"),
    "pressure": ((), "P = (gamma - 1) rho u"),
    "soundspeed": ((), "c = sqrt(gamma P / rho)"),
    "f_gradh": ((), "grad-h term f_i, equations.md §3"),
    "balsara": ((), "Balsara-weighted viscosity alpha B_i"),
    "a_hydro": ((3,), "hydrodynamic acceleration"),
    "u_dt": ((), "du/dt"),
    "h_dt": ((), "dh/dt"),
    "v_sig": ((), "maximal signal velocity"),
    "v_full": ((3,), "full velocity (v-hat of docs/timebins.md; = v between global steps)"),
    "u_full": ((), "full specific internal energy (u-hat; = u between global steps)"),
    "time_bin": ((), "time bin (int32; 0 before the start-up, docs/timebins.md)"),
}

#: Particle fields that are not float64: name -> numpy dtype.
FIELD_DTYPES: dict[str, Any] = {"id": np.int64, "time_bin": np.int32}

#: Per-state scalars besides the particle fields (`State.to_numpy` returns them too).
SCALAR_FIELDS = ("t", "dt", "tick", "time_begin", "time_end")

#: Fields a user supplies in initial conditions; the rest are derived.
IC_FIELDS = ("id", "x", "v", "m", "h", "u")
#: Derived fields, computed by the density and force loops.
DERIVED_FIELDS = tuple(k for k in PARTICLE_FIELDS if k not in IC_FIELDS)


def field_dtype(name: str):
    """Return the dtype of particle field ``name`` (`FIELD_DTYPES`, else float64)."""
    return FIELD_DTYPES.get(name, np.float64)


class ErrorCode(enum.IntFlag):
    """Bit mask of conditions a jitted call records instead of losing data."""

    NONE = 0
    CELL_OVERFLOW = 1
    NEIGHBOUR_OVERFLOW = 2
    H_EXCEEDS_SEARCH_RADIUS = 4
    H_UNCONVERGED = 8
    NONFINITE = 16
    DT_BELOW_MIN = 32


def _register(cls, meta: tuple[str, ...]):
    data = [f.name for f in dataclasses.fields(cls) if f.name not in meta]
    jax.tree_util.register_dataclass(cls, data_fields=data, meta_fields=list(meta))
    return cls


@dataclasses.dataclass(frozen=True)
class State:
    """All particles at one time.

    Arrays have shape ``(N,)`` or ``(N, 3)`` (see `PARTICLE_FIELDS`); ``t`` and
    ``dt`` are scalars: the time, and the CFL/h-change step the state asks for
    next (``equations.md`` §5.6, before clamping to ``t_end``; with time bins the
    time to the next tick). ``error`` is an `ErrorCode` bit mask (int32 scalar).
    ``tick`` (int64 scalar) is the integer time of ``docs/timebins.md`` on the time
    line ``[time_begin, time_end]`` (NaN until a run with time bins sets it).
    """

    id: Any
    x: Any
    v: Any
    m: Any
    h: Any
    u: Any
    rho: Any
    rho_dh: Any
    wcount: Any
    wcount_dh: Any
    div_v: Any
    rot_v: Any
    pressure: Any
    soundspeed: Any
    f_gradh: Any
    balsara: Any
    a_hydro: Any
    u_dt: Any
    h_dt: Any
    v_sig: Any
    v_full: Any
    u_full: Any
    time_bin: Any
    t: Any
    dt: Any
    error: Any
    tick: Any
    time_begin: Any
    time_end: Any

    @property
    def n(self) -> int:
        """Number of particles."""
        return int(self.x.shape[0])

    def replace(self, **changes) -> "State":
        """Return a copy with the given fields replaced."""
        return dataclasses.replace(self, **changes)

    def to_numpy(self) -> dict[str, np.ndarray]:
        """Return every particle field and the scalars as numpy arrays.

        The scalars: ``t``, ``dt``, ``tick``, ``time_begin``, ``time_end``.
        """
        out = {k: np.asarray(getattr(self, k)) for k in PARTICLE_FIELDS}
        for k in SCALAR_FIELDS:
            out[k] = np.asarray(getattr(self, k))
        return out

    @classmethod
    def from_arrays(cls, x, v, m, h, u, id=None, t=0.0, **derived) -> "State":  # noqa: A002
        """Build a state from initial-condition arrays; derived fields start at 0.

        Parameters
        ----------
        x, v : array_like, shape (N, 3)
            Positions and velocities.
        m, h, u : array_like, shape (N,)
            Masses, smoothing lengths and specific internal energies.
        id : array_like of int, shape (N,), optional
            Particle ids; ``0 .. N-1`` when omitted.
        t : float
            Time of the state.
        **derived : array_like
            Optional values for derived fields (e.g. ``a_hydro`` for a restart);
            ``v_full`` and ``u_full`` default to ``v`` and ``u``, ``time_bin`` to 0.
        """
        x = _array(x, np.float64)
        n = x.shape[0]
        fields = dict(
            id=_array(np.arange(n) if id is None else id, np.int64),
            x=x,
            v=_array(v, np.float64),
            m=_array(m, np.float64),
            h=_array(h, np.float64),
            u=_array(u, np.float64),
        )
        defaults = {"v_full": fields["v"], "u_full": fields["u"]}
        for name in DERIVED_FIELDS:
            shape = PARTICLE_FIELDS[name][0]
            default = defaults.get(name, np.zeros((n,) + shape, field_dtype(name)))
            fields[name] = _array(derived.pop(name, default), field_dtype(name))
        if derived:
            raise TypeError(f"unknown field(s): {', '.join(sorted(derived))}")
        return cls(
            **fields,
            t=_array(t, np.float64),
            dt=_array(np.inf, np.float64),
            error=_array(0, np.int32),
            tick=_array(0, np.int64),
            time_begin=_array(np.nan, np.float64),
            time_end=_array(np.nan, np.float64),
        )


def _array(value, dtype):
    """``jnp.asarray(value, dtype)``; host values (numpy, Python numbers) by ``device_put``.

    The same array, without the small program ``jnp.asarray`` compiles for each
    new shape and dtype of a host value (and its cast).
    """
    if isinstance(value, (np.ndarray, np.generic, int, float)):
        return jax.device_put(np.asarray(value, dtype=dtype))
    return jnp.asarray(value, dtype=dtype)


_register(State, meta=())


@dataclasses.dataclass(frozen=True)
class Params:
    """Run parameters (``equations.md`` §0 defaults).

    Float parameters are pytree leaves (differentiable); ``dim``, ``kernel``,
    ``max_h_iterations``, ``integrator`` and ``limiter`` are static (changing them
    recompiles). ``integrator`` (``"bins"`` or ``"global"``), ``limiter`` (1 or 0)
    and ``dt_min`` are the time-bin parameters of ``docs/timebins.md``.
    """

    dim: int = 3
    box: Any = (1.0, 1.0, 1.0)
    kernel: str = "cubic_spline"
    eta: Any = 1.2348
    h_tolerance: Any = 1e-12
    max_h_iterations: int = 50
    h_min: Any = 0.0
    h_max: Any = float("inf")
    gamma: Any = 5.0 / 3.0
    alpha: Any = 0.8
    cfl: Any = 0.1
    max_volume_change: Any = 1.4
    dt_max: Any = float("inf")
    dt_min: Any = 0.0
    integrator: str = "bins"
    limiter: int = 1

    def replace(self, **changes) -> "Params":
        """Return a copy with the given parameters replaced."""
        return dataclasses.replace(self, **changes)

    def check(self) -> "Params":
        """Validate the parameters as a whole, raising `InputError` naming the offending one.

        One table of rules, `jaxsph.checks.PARAM_RULES` (types, finiteness, ranges:
        gamma > 1, eta > 0, integers are integers, ...), shared in words with the C
        engine's ``engine_check_params``.
        """
        from jaxsph import checks

        checks.check_params({f.name: getattr(self, f.name) for f in dataclasses.fields(self)})
        return self

    @property
    def float_names(self) -> tuple[str, ...]:
        """Names of the differentiable float parameters."""
        return ("eta", "h_tolerance", "h_min", "h_max", "gamma", "alpha", "cfl",
                "max_volume_change", "dt_max", "dt_min")


#: The integrators (``docs/timebins.md``): SWIFT's time bins, or one global step.
INTEGRATORS = ("bins", "global")

_register(Params, meta=("dim", "kernel", "max_h_iterations", "integrator", "limiter"))

#: Default of every `Params` field, by name, read from the dataclass: the Python side's
#: one table of run-parameter defaults (jaxsph.cases' GAMMA, ETA, CFL, ALPHA come from
#: it; tests/test_defaults.py checks the C engine's refsph_params_default() against it).
PARAM_DEFAULTS: dict[str, Any] = {f.name: f.default for f in dataclasses.fields(Params)}
