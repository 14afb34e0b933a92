"""ctypes binding of the C task engine (``reference_c/``, ``librefsph.so``).

The engine implements the same equations as the JAX oracle (``docs/conventions.md``)
on a cell grid with tasks, dependencies and conflicts (``docs/how-it-works.md`` §6). This module
finds the library, converts a `jaxsph.oracle.state.State` and `jaxsph.oracle.state.Params` to the C
API of ``reference_c/include/refsph.h``, and reads every field back as numpy arrays
in the state's particle order::

    from jaxsph import engine_c
    with engine_c.Engine.from_state(state, params, threads=2) as eng:
        eng.initialise()
        eng.step()                  # the CFL step the state asks for
        new = eng.state()           # a State again

Finding, checking and loading the library is `jaxsph.refsph_lib`.

Errors of the C library come back as `ValueError` (bad input, ``REFSPH_EINVAL``) or
`RuntimeError` (no convergence, no memory, no threads) carrying the C message, e.g.
``h of particle 17 is -0.1, must be > 0``.
"""

from __future__ import annotations

import ctypes
from typing import Any, Mapping

import numpy as np

from jaxsph import refsph_lib
from jaxsph.refsph_lib import (  # noqa: F401  (the binding's public names, as before)
    MIRRORS,
    OK,
    STATUS,
    SUBTYPES,
    TASK_DTYPE,
    LibraryMismatch,
    available,
    build_id,
    expected_build_id,
    find_library,
    library_build_id,
    library_path,
    source_build_id,
    struct_layout,
    task_type_names,
)

#: Interaction modes by name (refsph.h enum refsph_mode).
MODES = {"symmetric": 0, "deterministic": 1}
#: Kernels by name (refsph.h enum refsph_kernel; jaxsph.oracle.state.KERNELS spelling).
KERNELS = {"cubic_spline": 0, "wendland_c2": 1}
#: Integrators by name (refsph.h enum refsph_integrator; jaxsph.oracle.state.INTEGRATORS).
INTEGRATORS = {"global": 0, "bins": 1}
#: Particle fields the engine stores (conventions.md spelling). ``v`` and ``u`` are the
#: predicted values, ``v_full`` and ``u_full`` the full-step ones (docs/timebins.md);
#: ``time_bin`` comes back as int32.
FIELDS = ("id", "x", "v", "m", "h", "u", "rho", "rho_dh", "wcount", "wcount_dh", "div_v",
          "rot_v", "pressure", "soundspeed", "f_gradh", "balsara", "a_hydro", "u_dt", "h_dt",
          "v_sig", "v_full", "u_full", "time_bin")

def _raise(code: int, message: str) -> None:
    """Raise the Python exception of a C status code."""
    name = refsph_lib.STATUS.get(code)
    if name == "EINVAL":
        raise ValueError(message)
    if name == "ENOMEM":
        raise MemoryError(message)
    raise RuntimeError(message)


def _get(params: Any, name: str, default: Any) -> Any:
    if isinstance(params, Mapping):
        return params.get(name, default)
    return getattr(params, name, default)


def _as_double(a, shape) -> np.ndarray:
    arr = np.ascontiguousarray(np.asarray(a, dtype=np.float64))
    if arr.shape != shape:
        raise ValueError(f"array has shape {arr.shape}, must be {shape}")
    return arr


def _ptr(a: np.ndarray):
    return a.ctypes.data_as(ctypes.POINTER(ctypes.c_double))


class Engine:
    """One C engine: particles, cells, task graph and threads.

    Parameters
    ----------
    state_or_arrays : State or mapping
        A `jaxsph.oracle.state.State`, or a mapping with ``x`` (N, 3), ``v`` (N, 3), ``m``,
        ``h``, ``u`` (N,) and optionally ``id`` (N,) (``0 .. N-1`` when missing) and
        ``t``. Only these are used to create the engine; derived fields start at 0
        (call `initialise`, or `set_state` to give the engine a full state).
    params : Params or mapping
        Run parameters (`jaxsph.oracle.state.Params` names; ``kernel`` by name).
    threads : int
        Threads, the calling one included.
    mode : {"symmetric", "deterministic"}
        Interaction mode (``how-it-works.md`` §8).
    chaos : bool
        Randomised scheduler (random ready-task choice, queues and stealing).
    seed : int
        Seed of the chaos random streams.
    task_dump : bool
        Record every task's start, end and thread (see `task_dump`).
    max_parts_per_cell : int
        Leaf size of the cell trees.
    """

    def __init__(self, state_or_arrays, params, threads: int = 1, mode: str = "symmetric",
                 chaos: bool = False, seed: int = 0, task_dump: bool = False,
                 max_parts_per_cell: int = 400):
        lib = refsph_lib.load()
        self._lib = lib
        self._ptr = ctypes.c_void_p()
        src = state_or_arrays
        if _get(src, "x", None) is None:
            raise ValueError("no positions: give a State or a mapping with x, v, m, h, u")
        x = np.ascontiguousarray(np.asarray(_get(src, "x", None), dtype=np.float64))
        if x.ndim != 2 or x.shape[1] != 3:
            raise ValueError(f"x has shape {x.shape}, must be (N, 3)")
        n = x.shape[0]
        v = _as_double(_get(src, "v", None), (n, 3))
        m = _as_double(_get(src, "m", None), (n,))
        h = _as_double(_get(src, "h", None), (n,))
        u = _as_double(_get(src, "u", None), (n,))
        ids = _get(src, "id", None)
        ids = np.arange(n, dtype=np.int64) if ids is None else np.ascontiguousarray(
            np.asarray(ids, dtype=np.int64))
        if ids.shape != (n,):
            raise ValueError(f"id has shape {ids.shape}, must be ({n},)")
        if mode not in MODES:
            raise ValueError(f"mode is {mode!r}, must be one of {', '.join(MODES)}")
        kernel = _get(params, "kernel", "cubic_spline")
        if kernel not in KERNELS:
            raise ValueError(f"kernel is {kernel!r}, must be one of {', '.join(KERNELS)}")
        # A parameter set without an integrator (a mapping of older runs) is global.
        integrator = _get(params, "integrator", "global")
        if integrator not in INTEGRATORS:
            raise ValueError(f"integrator is {integrator!r}, must be one of "
                             f"{', '.join(INTEGRATORS)}")
        p = refsph_lib.Params()
        lib.refsph_params_default(ctypes.byref(p))
        p.dim = int(_get(params, "dim", 3))
        box = np.asarray(_get(params, "box", (1.0, 1.0, 1.0)), dtype=np.float64).reshape(-1)
        if box.shape != (3,):
            raise ValueError(f"box is {box.tolist()}, must be 3 finite positive sides")
        for k in range(3):
            p.box[k] = float(box[k])
        p.kernel = KERNELS[kernel]
        for name in ("eta", "h_tolerance", "h_min", "h_max", "gamma", "alpha", "cfl",
                     "max_volume_change", "dt_max", "dt_min"):
            setattr(p, name, float(_get(params, name, getattr(p, name))))
        p.max_h_iterations = int(_get(params, "max_h_iterations", p.max_h_iterations))
        p.integrator = INTEGRATORS[integrator]
        p.limiter = int(_get(params, "limiter", p.limiter))
        p.threads = int(threads)
        p.mode = MODES[mode]
        p.chaos = int(bool(chaos))
        p.chaos_seed = int(seed)
        p.max_parts_per_cell = int(max_parts_per_cell)
        p.task_dump = int(bool(task_dump))
        self.threads, self.mode, self.n = int(threads), mode, n
        self.integrator = integrator
        self._params_obj = params
        err = ctypes.create_string_buffer(512)
        code = lib.refsph_engine_create(
            ctypes.byref(p), n, ids.ctypes.data_as(ctypes.POINTER(ctypes.c_int64)), _ptr(x),
            _ptr(v), _ptr(m), _ptr(h), _ptr(u), ctypes.byref(self._ptr), err, len(err))
        if code != OK:
            self._ptr = ctypes.c_void_p()
            _raise(code, err.value.decode())
        t = _get(src, "t", None)
        if t is not None:
            self.set_time(float(np.asarray(t)))

    @classmethod
    def from_state(cls, state, params, **kwargs) -> "Engine":
        """Create an engine holding every field of ``state`` (t and dt included).

        Parameters
        ----------
        state : State
            The oracle's state; its derived fields are copied too, so a state that
            was initialised can be stepped at once.
        params : Params
            Run parameters.
        **kwargs
            `Engine` options (threads, mode, chaos, seed, task_dump, ...).

        Returns
        -------
        Engine
        """
        eng = cls(state, params, **kwargs)
        try:
            eng.set_state(state)
        except BaseException:
            eng.close()
            raise
        return eng

    # -- life cycle -------------------------------------------------------------------
    def _handle(self):
        if not self._ptr:
            raise RuntimeError("the engine is closed")
        return self._ptr

    def _check(self, code: int) -> None:
        if code != OK:
            _raise(code, self._lib.refsph_errmsg(self._ptr).decode())

    def close(self) -> None:
        """Free the engine (idempotent)."""
        if getattr(self, "_ptr", None):
            self._lib.refsph_engine_destroy(self._ptr)
            self._ptr = ctypes.c_void_p()

    def __enter__(self) -> "Engine":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def __del__(self):
        try:
            self.close()
        except Exception:  # noqa: BLE001 - never raise from a finaliser
            pass

    # -- stepping ---------------------------------------------------------------------
    def initialise(self) -> None:
        """Density + ghost + force + time step at the current time (no kick)."""
        self._check(self._lib.refsph_engine_initialise(self._handle()))

    def step(self, dt: float | None = None) -> None:
        """One KDK step of ``dt`` (None: the CFL step the state asks for).

        With ``integrator = bins``: one step at `next_tick` (``dt`` must be None).
        """
        self._check(self._lib.refsph_engine_step(self._handle(), 0.0 if dt is None else float(dt)))

    def kick1(self, dt: float) -> None:
        """First half kick (dt/2 applied)."""
        self._check(self._lib.refsph_engine_kick1(self._handle(), float(dt)))

    def drift(self, dt: float) -> None:
        """Drift positions and predict v, u, h, rho."""
        self._check(self._lib.refsph_engine_drift(self._handle(), float(dt)))

    def density(self) -> None:
        """Density loop, smoothing-length solve and prepare force."""
        self._check(self._lib.refsph_engine_density(self._handle()))

    def force(self) -> None:
        """Force loop and end force."""
        self._check(self._lib.refsph_engine_force(self._handle()))

    def kick2(self, dt: float) -> None:
        """Second half kick, P, c and v_sig; advances the time by dt."""
        self._check(self._lib.refsph_engine_kick2(self._handle(), float(dt)))

    def timestep(self) -> None:
        """Recompute the time step the state asks for."""
        self._check(self._lib.refsph_engine_timestep(self._handle()))

    def drift_to(self, tick: int) -> None:
        """Bins: drift every particle to ``tick`` (a step's phase 1, or an output drift)."""
        self._check(self._lib.refsph_engine_drift_to(self._handle(), int(tick)))

    # -- the integer time line (bins) --------------------------------------------------
    def set_timeline(self, time_begin: float, time_end: float, tick: int = 0) -> None:
        """Set the time line ``[time_begin, time_end]`` of 2^57 ticks and the current tick."""
        self._check(self._lib.refsph_engine_set_timeline(self._handle(), float(time_begin),
                                                         float(time_end), int(tick)))

    @property
    def tick(self) -> int:
        """Current tick of the time line."""
        return int(self._lib.refsph_engine_tick(self._handle()))

    @property
    def next_tick(self) -> int:
        """Tick of the next step: the smallest end of the particles' steps."""
        return int(self._lib.refsph_engine_next_tick(self._handle()))

    @property
    def timeline(self) -> tuple[float, float]:
        """``(time_begin, time_end)`` of the time line (NaN, NaN before `set_timeline`)."""
        tb, te = ctypes.c_double(), ctypes.c_double()
        self._check(self._lib.refsph_engine_timeline(self._handle(), ctypes.byref(tb),
                                                     ctypes.byref(te)))
        return float(tb.value), float(te.value)

    @property
    def time(self) -> float:
        """Current time."""
        return float(self._lib.refsph_engine_time(self._handle()))

    t = time

    def set_time(self, t: float) -> None:
        """Set the current time."""
        self._lib.refsph_engine_set_time(self._handle(), float(t))

    @property
    def dt(self) -> float:
        """The time step the current state asks for (inf before `initialise`)."""
        return float(self._lib.refsph_engine_dt(self._handle()))

    def set_dt(self, dt: float) -> None:
        """Set the time step the state asks for."""
        self._lib.refsph_engine_set_dt(self._handle(), float(dt))

    # -- fields -----------------------------------------------------------------------
    def get(self, name: str) -> np.ndarray:
        """Return particle field ``name`` in the state's order, shape (N,) or (N, 3)."""
        comps = self._lib.refsph_field_components(name.encode())
        if comps == 0:
            raise ValueError(f"unknown field {name!r}, must be one of {', '.join(FIELDS)}")
        out = np.empty((self.n, 3) if comps == 3 else (self.n,), dtype=np.float64)
        self._check(self._lib.refsph_engine_get_field(self._handle(), name.encode(), _ptr(out)))
        if name == "id":
            return out.astype(np.int64)
        return out.astype(np.int32) if name == "time_bin" else out

    def set(self, name: str, values) -> None:
        """Overwrite particle field ``name`` (validated as at creation)."""
        comps = self._lib.refsph_field_components(name.encode())
        if comps == 0:
            raise ValueError(f"unknown field {name!r}, must be one of {', '.join(FIELDS)}")
        arr = _as_double(values, (self.n, 3) if comps == 3 else (self.n,))
        self._check(self._lib.refsph_engine_set_field(self._handle(), name.encode(), _ptr(arr)))

    def fields(self) -> dict[str, np.ndarray]:
        """Every particle field plus ``t``, ``dt``, ``tick``, ``time_begin`` and ``time_end``."""
        out = {name: self.get(name) for name in FIELDS}
        out["t"] = np.asarray(self.time)
        out["dt"] = np.asarray(self.dt)
        out["tick"] = np.asarray(self.tick, dtype=np.int64)
        tb, te = self.timeline
        out["time_begin"] = np.asarray(tb)
        out["time_end"] = np.asarray(te)
        return out

    def state(self):
        """Return the engine's state as a `jaxsph.oracle.state.State` (every field, t and dt)."""
        from jaxsph.oracle.state import DERIVED_FIELDS, State

        f = self.fields()
        derived = {k: f[k] for k in DERIVED_FIELDS if k in f}
        st = State.from_arrays(f["x"], f["v"], f["m"], f["h"], f["u"], id=f["id"], t=f["t"],
                               **derived)
        import jax.numpy as jnp

        extra = {k: jnp.asarray(f[k]) for k in ("tick", "time_begin", "time_end")
                 if hasattr(st, k)}
        return st.replace(dt=jnp.asarray(f["dt"], dtype=jnp.float64), **extra)

    def set_state(self, state) -> None:
        """Give the engine every field of ``state`` (and t, dt), e.g. for lockstep checks.

        Parameters
        ----------
        state : State or mapping
            Fields by name (a `jaxsph.oracle.state.State`, or the dict of `fields`); ``id`` is
            set first, then the others; derived fields that are missing keep their values.
        """
        for name in FIELDS:
            val = _get(state, name, None)
            if val is not None:
                self.set(name, np.asarray(val))
        # A synchronised state without the full-step values: they are the predicted ones.
        for full, pred in (("v_full", "v"), ("u_full", "u")):
            if _get(state, full, None) is None and _get(state, pred, None) is not None:
                self.set(full, np.asarray(_get(state, pred, None)))
        tb, te = _get(state, "time_begin", None), _get(state, "time_end", None)
        if tb is not None and te is not None and np.isfinite(np.asarray(tb)) and \
                np.isfinite(np.asarray(te)):
            self.set_timeline(float(np.asarray(tb)), float(np.asarray(te)),
                              int(np.asarray(_get(state, "tick", 0))))
        t = _get(state, "t", None)
        if t is not None:
            self.set_time(float(np.asarray(t)))
        dt = _get(state, "dt", None)
        if dt is not None:
            self.set_dt(float(np.asarray(dt)))

    # -- instrumentation --------------------------------------------------------------
    def stats(self) -> dict[str, Any]:
        """Return the timings and counters of the last step (``how-it-works.md`` §10).

        After `initialise` or `step`.

        Returns
        -------
        dict
            ``wall``, ``tasked``, ``untasked``, ``sched_overhead`` (s), ``busy`` (s per
            thread), ``threads``, ``ntasks``, ``ntasks_by_type`` (name → count),
            ``rebuilt``, ``h_iterations``; ``nactive`` (particles updated), ``nwoken``
            (limiter wake-ups), ``bin_min``, ``bin_max`` (smallest and largest active
            bin; 0 in global mode) and ``bin_count`` (particles per bin 0 .. 56).
        """
        s = refsph_lib.MIRRORS["refsph_step_stats"]()  # made when the library loaded
        self._check(self._lib.refsph_engine_stats(self._handle(), ctypes.byref(s)))
        names = task_type_names()
        return {
            "wall": s.wall, "tasked": s.tasked, "untasked": s.untasked,
            "sched_overhead": s.sched_overhead, "busy": list(s.busy[:s.threads]),
            "threads": s.threads, "ntasks": s.ntasks,
            "ntasks_by_type": {names[t]: s.ntasks_by_type[t] for t in range(len(names))},
            "rebuilt": bool(s.rebuilt), "h_iterations": s.h_iterations,
            "nactive": int(s.nactive), "nwoken": int(s.nwoken), "bin_min": s.bin_min,
            "bin_max": s.bin_max, "bin_count": [int(c) for c in s.bin_count],
        }

    def task_dump(self) -> np.ndarray:
        """Task records of the last step (needs ``task_dump=True``), `TASK_DTYPE`."""
        count = self._lib.refsph_engine_task_dump_count(self._handle())
        recs = (refsph_lib.TaskRecord * max(count, 1))()
        self._check(self._lib.refsph_engine_task_dump(self._handle(), recs, count))
        names = task_type_names()
        out = np.zeros(count, dtype=TASK_DTYPE)
        for i in range(count):
            r = recs[i]
            out[i] = (r.type, names[r.type], r.subtype, SUBTYPES[r.subtype], r.thread, r.ci,
                      r.cj, r.task_id, r.tic, r.toc)
        return out

    def task_graph(self) -> np.ndarray:
        """Dependencies of the current task graph: (n, 2) int array of (before, after)."""
        n = ctypes.c_size_t(0)
        self._check(self._lib.refsph_engine_task_graph(self._handle(), None, ctypes.byref(n)))
        buf = (ctypes.c_int * max(2 * n.value, 1))()
        self._check(self._lib.refsph_engine_task_graph(self._handle(), buf, ctypes.byref(n)))
        return np.frombuffer(buf, dtype=np.int32, count=2 * n.value).reshape(-1, 2).copy()

