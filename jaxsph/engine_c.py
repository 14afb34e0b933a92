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

Where the library is looked for, in order: the environment variable
``JAXSPH_REFSPH_LIB`` (a path to ``librefsph.so``, used as given), ``jaxsph/lib/librefsph.so``
next to this module (an installed wheel), then the development builds
``<repo>/build/*/librefsph.so`` in name order (``cmake -S reference_c -B build/c &&
cmake --build build/c``), the first whose build id matches.

Build id: the library exports ``refsph_build_id()``, the SHA-256 of the sources it was
built from (``reference_c/cmake/refsph_id.cmake``). The binding expects
`expected_build_id`: ``$JAXSPH_REFSPH_BUILD_ID`` if set, else the same hash over the
``reference_c/`` beside the package (a checkout), else the id recorded at build time in
``jaxsph/lib/refsph_build_id.txt`` (a wheel); a library with another id is refused
(`LibraryMismatch`), so a stale build is never the one run. `library_path` and
`build_id` say which file was loaded.

Errors of the C library come back as `ValueError` (bad input, ``REFSPH_EINVAL``) or
`RuntimeError` (no convergence, no memory, no threads) carrying the C message, e.g.
``h of particle 17 is -0.1, must be > 0``.
"""

from __future__ import annotations

import ctypes
import hashlib
import os
import re
from pathlib import Path
from typing import Any, Mapping

import numpy as np

#: Success status of every refsph.h function (REFSPH_OK, fixed by the C API).
OK = 0
#: Status code names by value ("EINVAL", ...), read from the library when it loads.
STATUS: dict[int, str] = {}
#: Interaction modes by name (refsph.h enum refsph_mode).
MODES = {"symmetric": 0, "deterministic": 1}
#: Kernels by name (refsph.h enum refsph_kernel; jaxsph.oracle.state.KERNELS spelling).
KERNELS = {"cubic_spline": 0, "wendland_c2": 1}
#: Particle fields the engine stores (conventions.md spelling) and their components.
FIELDS = ("id", "x", "v", "m", "h", "u", "rho", "rho_dh", "wcount", "wcount_dh", "div_v",
          "rot_v", "pressure", "soundspeed", "f_gradh", "balsara", "a_hydro", "u_dt", "h_dt",
          "v_sig")
#: Task subtypes of the task dump, read from the library when it loads.
SUBTYPES: tuple[str, ...] = ()

_ENV = "JAXSPH_REFSPH_LIB"
_ENV_ID = "JAXSPH_REFSPH_BUILD_ID"
_LIBNAME = "librefsph.so"
_ID_FILE = "refsph_build_id.txt"
#: The marker before the 64 hex digits of the id in the library file (build_id.c).
_ID_MARKER = re.compile(rb"refsph-build-id:([0-9a-f]{64})")


class _Params(ctypes.Structure):
    _fields_ = [("dim", ctypes.c_int), ("box", ctypes.c_double * 3), ("kernel", ctypes.c_int),
                ("eta", ctypes.c_double), ("h_tolerance", ctypes.c_double),
                ("max_h_iterations", ctypes.c_int), ("h_min", ctypes.c_double),
                ("h_max", ctypes.c_double), ("gamma", ctypes.c_double),
                ("alpha", ctypes.c_double), ("cfl", ctypes.c_double),
                ("max_volume_change", ctypes.c_double), ("dt_max", ctypes.c_double),
                ("threads", ctypes.c_int), ("mode", ctypes.c_int), ("chaos", ctypes.c_int),
                ("chaos_seed", ctypes.c_uint64), ("max_parts_per_cell", ctypes.c_int),
                ("task_dump", ctypes.c_int)]


class _TaskRecord(ctypes.Structure):
    _fields_ = [("type", ctypes.c_int), ("subtype", ctypes.c_int), ("thread", ctypes.c_int),
                ("ci", ctypes.c_int), ("cj", ctypes.c_int), ("task_id", ctypes.c_int),
                ("tic", ctypes.c_double), ("toc", ctypes.c_double)]


def _stats_type(max_threads: int, max_task_types: int) -> type:
    """Make the mirror of ``struct refsph_step_stats`` for the library's array lengths."""
    fields = [("wall", ctypes.c_double), ("tasked", ctypes.c_double),
              ("untasked", ctypes.c_double), ("sched_overhead", ctypes.c_double),
              ("busy", ctypes.c_double * max_threads), ("threads", ctypes.c_int),
              ("ntasks", ctypes.c_int), ("ntasks_by_type", ctypes.c_int * max_task_types),
              ("rebuilt", ctypes.c_int), ("h_iterations", ctypes.c_int)]
    return type("_Stats", (ctypes.Structure,), {"_fields_": fields})


#: The mirror of ``struct refsph_step_stats``, made when the library loads (`_stats_type`).
_Stats: type | None = None
#: ctypes mirror of each public struct of refsph.h (tests/test_layout.py checks them
#: against the library's offsetof/sizeof table).
MIRRORS = {"refsph_params": _Params, "refsph_task_record": _TaskRecord}


#: numpy dtype of `Engine.task_dump` records.
TASK_DTYPE = np.dtype([("type", "i4"), ("type_name", "U16"), ("subtype", "i4"),
                       ("subtype_name", "U16"), ("thread", "i4"), ("ci", "i4"), ("cj", "i4"),
                       ("task_id", "i4"), ("tic", "f8"), ("toc", "f8")])


def source_build_id(root) -> str:
    """Return the build id of the engine sources under ``root`` (a ``reference_c`` dir).

    The SHA-256 of the manifest of ``src/*.c``, ``src/*.h`` and ``include/*.h``: one line
    (``<relative path> <sha256 of the file>`` and a newline) per file, sorted by path, as
    ``reference_c/cmake/refsph_id.cmake`` computes it at build time.
    """
    root = Path(root)
    files = sorted(p.relative_to(root).as_posix() for pattern in ("src/*.c", "src/*.h",
                                                                  "include/*.h")
                   for p in root.glob(pattern) if p.is_file())
    manifest = "".join(f"{f} {hashlib.sha256((root / f).read_bytes()).hexdigest()}\n"
                       for f in files)
    return hashlib.sha256(manifest.encode()).hexdigest()


def expected_build_id() -> str | None:
    """Return the build id this package expects of the library (module docstring).

    Returns ``None`` where nothing records one (neither sources nor a recorded id).
    """
    env = os.environ.get(_ENV_ID)
    if env:
        return env.strip()
    here = Path(__file__).resolve().parent
    src = here.parent / "reference_c"
    if (src / "src").is_dir() and (src / "include").is_dir():
        return source_build_id(src)
    recorded = here / "lib" / _ID_FILE
    if recorded.is_file():
        return recorded.read_text().strip()
    return None


def library_build_id(path) -> str | None:
    """Return the build id embedded in the library file ``path``, without loading it."""
    try:
        found = _ID_MARKER.search(Path(path).read_bytes())
    except OSError:
        return None
    return found.group(1).decode() if found else None


def _candidates() -> list[Path]:
    """Library paths to try, best first."""
    out = []
    env = os.environ.get(_ENV)
    if env:
        out.append(Path(env))
    here = Path(__file__).resolve().parent
    out.append(here / "lib" / _LIBNAME)
    build = here.parent / "build"
    if build.is_dir():
        # Development builds in name order (never "the newest"); sanitizer builds cannot
        # be dlopen'ed alone.
        found = [p for p in build.glob(f"*/{_LIBNAME}") if "sanitize" not in p.parent.name]
        found += [p for p in build.glob(f"*/reference_c/{_LIBNAME}")]
        out.extend(sorted(found))
    return out


def find_library() -> Path:
    """Return the path of ``librefsph.so``.

    Returns
    -------
    pathlib.Path
        The first existing candidate (see the module docstring for the order).

    Raises
    ------
    FileNotFoundError
        If no library is found; the message says how to build one.
    """
    env = os.environ.get(_ENV)
    if env:
        if not Path(env).is_file():
            raise FileNotFoundError(f"{_ENV} is {env!r}, which is not a file")
        return Path(env)
    want = expected_build_id()
    stale = []
    for path in _candidates():
        if path.is_file():
            got = library_build_id(path)
            if want is None or got == want:
                return path
            stale.append(f"{path} (build id {got})")
    if stale:
        raise LibraryMismatch(
            f"no librefsph.so built from this package's sources (build id {want}); found "
            f"only {', '.join(stale)}: rebuild (`cmake --build build/c`) or set {_ENV}")
    raise FileNotFoundError(
        "the C engine library librefsph.so was not found: install the package with "
        "`pip install .`, or build it with `cmake -S reference_c -B build/c && cmake --build "
        f"build/c`, or point {_ENV} at it")


_LIB: ctypes.CDLL | None = None
#: The file `_LIB` was loaded from, and its build id.
_LIB_PATH: Path | None = None
_LIB_ID: str | None = None


class LibraryMismatch(OSError):
    """The library is not the one this package expects: another build id, or older."""


def library_path() -> Path:
    """Return the file the binding loaded (loading it if need be)."""
    _lib()
    return _LIB_PATH


def build_id() -> str:
    """Return the build id of the loaded library (``refsph_build_id()``)."""
    _lib()
    return _LIB_ID


def _read_tables(lib: ctypes.CDLL) -> None:
    """Read the counts and names the binding uses from the library (refsph.h tables)."""
    global _Stats, SUBTYPES
    c_int, c_char_p, c_size_t = ctypes.c_int, ctypes.c_char_p, ctypes.c_size_t
    for name, argtypes, restype in (
            ("refsph_status_name", [c_int], c_char_p), ("refsph_status_count", [], c_int),
            ("refsph_max_threads", [], c_int), ("refsph_max_task_types", [], c_int),
            ("refsph_task_subtype_name", [c_int], c_char_p),
            ("refsph_task_subtype_count", [], c_int),
            ("refsph_kernel_gamma", [c_int, c_int], ctypes.c_double),
            ("refsph_struct_size", [c_char_p], c_size_t),
            ("refsph_struct_field", [c_char_p, c_size_t, ctypes.POINTER(c_char_p),
                                     ctypes.POINTER(c_size_t), ctypes.POINTER(c_size_t)], c_int)):
        try:
            fn = getattr(lib, name)
        except AttributeError as exc:
            raise LibraryMismatch(f"{lib._name} has no {name}: it is older than "
                                  "jaxsph/engine_c.py; rebuild it") from exc
        fn.argtypes, fn.restype = argtypes, restype
    STATUS.clear()
    STATUS.update({k: lib.refsph_status_name(k).decode()
                   for k in range(lib.refsph_status_count())})
    SUBTYPES = tuple(lib.refsph_task_subtype_name(k).decode()
                     for k in range(lib.refsph_task_subtype_count()))
    _Stats = _stats_type(lib.refsph_max_threads(), lib.refsph_max_task_types())
    MIRRORS["refsph_step_stats"] = _Stats


def struct_layout(name: str) -> tuple[int, list[tuple[str, int, int]]]:
    """Return the library's layout of public struct ``name``.

    Returns
    -------
    size : int
        ``sizeof(struct name)`` (0 for an unknown name).
    fields : list of (field, offset, size)
        Every field, in declaration order (arrays whole).
    """
    lib = _lib()
    key = name.encode()
    out = []
    field, offset, size = ctypes.c_char_p(), ctypes.c_size_t(), ctypes.c_size_t()
    while lib.refsph_struct_field(key, len(out), ctypes.byref(field), ctypes.byref(offset),
                                  ctypes.byref(size)) == OK:
        out.append((field.value.decode(), offset.value, size.value))
    return int(lib.refsph_struct_size(key)), out


def _lib() -> ctypes.CDLL:
    """Load the library once, read its tables and declare the prototypes."""
    global _LIB, _LIB_PATH, _LIB_ID
    if _LIB is not None:
        return _LIB
    path = find_library().resolve()
    lib = ctypes.CDLL(str(path))
    try:
        lib.refsph_build_id.restype = ctypes.c_char_p
        lib.refsph_build_id.argtypes = []
    except AttributeError as exc:
        raise LibraryMismatch(f"{path} has no refsph_build_id: it is older than "
                              "jaxsph/engine_c.py; rebuild it") from exc
    got = lib.refsph_build_id().decode()
    want = expected_build_id()
    if want is not None and got != want:
        raise LibraryMismatch(
            f"{path} was built from other sources (build id {got}) than this package's "
            f"({want}): rebuild it (`cmake --build build/c`), or set {_ENV_ID} to accept it")
    _read_tables(lib)
    c_int, c_double, c_size_t, c_char_p = ctypes.c_int, ctypes.c_double, ctypes.c_size_t, \
        ctypes.c_char_p
    vp, dp = ctypes.c_void_p, ctypes.POINTER(ctypes.c_double)
    lib.refsph_params_default.argtypes = [ctypes.POINTER(_Params)]
    lib.refsph_params_default.restype = None
    lib.refsph_engine_create.argtypes = [ctypes.POINTER(_Params), c_size_t,
                                         ctypes.POINTER(ctypes.c_int64), dp, dp, dp, dp, dp,
                                         ctypes.POINTER(vp), c_char_p, c_size_t]
    lib.refsph_engine_create.restype = c_int
    lib.refsph_engine_destroy.argtypes = [vp]
    lib.refsph_engine_destroy.restype = None
    lib.refsph_errmsg.argtypes = [vp]
    lib.refsph_errmsg.restype = c_char_p
    for name in ("initialise", "density", "force", "timestep"):
        fn = getattr(lib, f"refsph_engine_{name}")
        fn.argtypes = [vp]
        fn.restype = c_int
    for name in ("step", "kick1", "drift", "kick2"):
        fn = getattr(lib, f"refsph_engine_{name}")
        fn.argtypes = [vp, c_double]
        fn.restype = c_int
    for name in ("dt", "time"):
        fn = getattr(lib, f"refsph_engine_{name}")
        fn.argtypes = [vp]
        fn.restype = c_double
    for name in ("set_time", "set_dt"):
        fn = getattr(lib, f"refsph_engine_{name}")
        fn.argtypes = [vp, c_double]
        fn.restype = None
    lib.refsph_engine_count.argtypes = [vp]
    lib.refsph_engine_count.restype = c_size_t
    lib.refsph_engine_get_field.argtypes = [vp, c_char_p, dp]
    lib.refsph_engine_get_field.restype = c_int
    lib.refsph_engine_set_field.argtypes = [vp, c_char_p, dp]
    lib.refsph_engine_set_field.restype = c_int
    lib.refsph_field_components.argtypes = [c_char_p]
    lib.refsph_field_components.restype = c_int
    lib.refsph_engine_stats.argtypes = [vp, ctypes.POINTER(_Stats)]
    lib.refsph_engine_stats.restype = c_int
    lib.refsph_engine_task_dump_count.argtypes = [vp]
    lib.refsph_engine_task_dump_count.restype = c_size_t
    lib.refsph_engine_task_dump.argtypes = [vp, ctypes.POINTER(_TaskRecord), c_size_t]
    lib.refsph_engine_task_dump.restype = c_int
    lib.refsph_task_type_name.argtypes = [c_int]
    lib.refsph_task_type_name.restype = c_char_p
    lib.refsph_task_type_count.argtypes = []
    lib.refsph_task_type_count.restype = c_int
    lib.refsph_engine_task_graph.argtypes = [vp, ctypes.POINTER(c_int),
                                             ctypes.POINTER(c_size_t)]
    lib.refsph_engine_task_graph.restype = c_int
    _LIB, _LIB_PATH, _LIB_ID = lib, path, got
    return lib


def available() -> bool:
    """Whether the C engine library can be found and loaded."""
    try:
        _lib()
    except (FileNotFoundError, OSError):
        return False
    return True


def task_type_names() -> list[str]:
    """Names of the engine's task types, by type index."""
    lib = _lib()
    return [lib.refsph_task_type_name(t).decode() for t in range(lib.refsph_task_type_count())]


def _raise(code: int, message: str) -> None:
    """Raise the Python exception of a C status code."""
    name = STATUS.get(code)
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
        lib = _lib()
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
        p = _Params()
        lib.refsph_params_default(ctypes.byref(p))
        p.dim = int(_get(params, "dim", 3))
        box = np.asarray(_get(params, "box", (1.0, 1.0, 1.0)), dtype=np.float64).reshape(-1)
        if box.shape != (3,):
            raise ValueError(f"box is {box.tolist()}, must be 3 finite positive sides")
        for k in range(3):
            p.box[k] = float(box[k])
        p.kernel = KERNELS[kernel]
        for name in ("eta", "h_tolerance", "h_min", "h_max", "gamma", "alpha", "cfl",
                     "max_volume_change", "dt_max"):
            setattr(p, name, float(_get(params, name, getattr(p, name))))
        p.max_h_iterations = int(_get(params, "max_h_iterations", p.max_h_iterations))
        p.threads = int(threads)
        p.mode = MODES[mode]
        p.chaos = int(bool(chaos))
        p.chaos_seed = int(seed)
        p.max_parts_per_cell = int(max_parts_per_cell)
        p.task_dump = int(bool(task_dump))
        self.threads, self.mode, self.n = int(threads), mode, n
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
        """One KDK step of ``dt`` (None: the CFL step the state asks for)."""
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
        return out.astype(np.int64) if name == "id" else out

    def set(self, name: str, values) -> None:
        """Overwrite particle field ``name`` (validated as at creation)."""
        comps = self._lib.refsph_field_components(name.encode())
        if comps == 0:
            raise ValueError(f"unknown field {name!r}, must be one of {', '.join(FIELDS)}")
        arr = _as_double(values, (self.n, 3) if comps == 3 else (self.n,))
        self._check(self._lib.refsph_engine_set_field(self._handle(), name.encode(), _ptr(arr)))

    def fields(self) -> dict[str, np.ndarray]:
        """Every particle field plus ``t`` and ``dt``, as numpy arrays."""
        out = {name: self.get(name) for name in FIELDS}
        out["t"] = np.asarray(self.time)
        out["dt"] = np.asarray(self.dt)
        return out

    def state(self):
        """Return the engine's state as a `jaxsph.oracle.state.State` (every field, t and dt)."""
        from jaxsph.oracle.state import DERIVED_FIELDS, State

        f = self.fields()
        derived = {k: f[k] for k in DERIVED_FIELDS}
        st = State.from_arrays(f["x"], f["v"], f["m"], f["h"], f["u"], id=f["id"], t=f["t"],
                               **derived)
        import jax.numpy as jnp

        return st.replace(dt=jnp.asarray(f["dt"], dtype=jnp.float64))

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
            ``rebuilt``, ``h_iterations``.
        """
        s = _Stats()  # made by _lib(), which the engine's creation ran
        self._check(self._lib.refsph_engine_stats(self._handle(), ctypes.byref(s)))
        names = task_type_names()
        return {
            "wall": s.wall, "tasked": s.tasked, "untasked": s.untasked,
            "sched_overhead": s.sched_overhead, "busy": list(s.busy[:s.threads]),
            "threads": s.threads, "ntasks": s.ntasks,
            "ntasks_by_type": {names[t]: s.ntasks_by_type[t] for t in range(len(names))},
            "rebuilt": bool(s.rebuilt), "h_iterations": s.h_iterations,
        }

    def task_dump(self) -> np.ndarray:
        """Task records of the last step (needs ``task_dump=True``), `TASK_DTYPE`."""
        count = self._lib.refsph_engine_task_dump_count(self._handle())
        recs = (_TaskRecord * max(count, 1))()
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

