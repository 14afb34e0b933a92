"""Finding, checking and loading ``librefsph.so``, the C engine's library.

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

The library's own tables are read when it loads (`load`): status names, task subtype
names, the array lengths of ``struct refsph_step_stats``; `struct_layout` returns the
offset and size of every field of a public struct, against which
``tests/test_layout.py`` checks the ctypes mirrors (`MIRRORS`).
"""

from __future__ import annotations

import ctypes
import hashlib
import os
import re
from pathlib import Path

import numpy as np

#: Success status of every refsph.h function (REFSPH_OK, fixed by the C API).
OK = 0
#: Status code names by value ("EINVAL", ...), read from the library when it loads.
STATUS: dict[int, str] = {}
#: Task subtypes of the task dump, read from the library when it loads.
SUBTYPES: list[str] = []

_ENV = "JAXSPH_REFSPH_LIB"
_ENV_ID = "JAXSPH_REFSPH_BUILD_ID"
_LIBNAME = "librefsph.so"
_ID_FILE = "refsph_build_id.txt"
#: The marker before the 64 hex digits of the id in the library file (build_id.c).
_ID_MARKER = re.compile(rb"refsph-build-id:([0-9a-f]{64})")


class Params(ctypes.Structure):
    """ctypes mirror of ``struct refsph_params``."""

    _fields_ = [("dim", ctypes.c_int), ("box", ctypes.c_double * 3), ("kernel", ctypes.c_int),
                ("eta", ctypes.c_double), ("h_tolerance", ctypes.c_double),
                ("max_h_iterations", ctypes.c_int), ("h_min", ctypes.c_double),
                ("h_max", ctypes.c_double), ("gamma", ctypes.c_double),
                ("alpha", ctypes.c_double), ("cfl", ctypes.c_double),
                ("max_volume_change", ctypes.c_double), ("dt_max", ctypes.c_double),
                ("threads", ctypes.c_int), ("mode", ctypes.c_int), ("chaos", ctypes.c_int),
                ("chaos_seed", ctypes.c_uint64), ("max_parts_per_cell", ctypes.c_int),
                ("task_dump", ctypes.c_int), ("integrator", ctypes.c_int),
                ("limiter", ctypes.c_int), ("dt_min", ctypes.c_double)]


class TaskRecord(ctypes.Structure):
    """ctypes mirror of ``struct refsph_task_record``."""

    _fields_ = [("type", ctypes.c_int), ("subtype", ctypes.c_int), ("thread", ctypes.c_int),
                ("ci", ctypes.c_int), ("cj", ctypes.c_int), ("task_id", ctypes.c_int),
                ("tic", ctypes.c_double), ("toc", ctypes.c_double)]


#: Number of time bins counted in ``refsph_step_stats.bin_count`` (REFSPH_NUM_BINS: 0 .. 56).
NUM_BINS = 57


def _stats_type(max_threads: int, max_task_types: int) -> type:
    """Make the mirror of ``struct refsph_step_stats`` for the library's array lengths."""
    fields = [("wall", ctypes.c_double), ("tasked", ctypes.c_double),
              ("untasked", ctypes.c_double), ("sched_overhead", ctypes.c_double),
              ("busy", ctypes.c_double * max_threads), ("threads", ctypes.c_int),
              ("ntasks", ctypes.c_int), ("ntasks_by_type", ctypes.c_int * max_task_types),
              ("rebuilt", ctypes.c_int), ("h_iterations", ctypes.c_int),
              ("nactive", ctypes.c_int64), ("nwoken", ctypes.c_int64),
              ("bin_min", ctypes.c_int), ("bin_max", ctypes.c_int),
              ("bin_count", ctypes.c_int64 * NUM_BINS)]
    return type("_Stats", (ctypes.Structure,), {"_fields_": fields})


#: The mirror of ``struct refsph_step_stats``, made when the library loads (`_stats_type`).
_Stats: type | None = None
#: ctypes mirror of each public struct of refsph.h (tests/test_layout.py checks them
#: against the library's offsetof/sizeof table).
MIRRORS = {"refsph_params": Params, "refsph_task_record": TaskRecord}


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
    load()
    return _LIB_PATH


def build_id() -> str:
    """Return the build id of the loaded library (``refsph_build_id()``)."""
    load()
    return _LIB_ID


def _read_tables(lib: ctypes.CDLL) -> None:
    """Read the counts and names the binding uses from the library (refsph.h tables)."""
    global _Stats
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
                                  "jaxsph/refsph_lib.py; rebuild it") from exc
        fn.argtypes, fn.restype = argtypes, restype
    STATUS.clear()
    STATUS.update({k: lib.refsph_status_name(k).decode()
                   for k in range(lib.refsph_status_count())})
    SUBTYPES[:] = [lib.refsph_task_subtype_name(k).decode()
                   for k in range(lib.refsph_task_subtype_count())]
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
    lib = load()
    key = name.encode()
    out = []
    field, offset, size = ctypes.c_char_p(), ctypes.c_size_t(), ctypes.c_size_t()
    while lib.refsph_struct_field(key, len(out), ctypes.byref(field), ctypes.byref(offset),
                                  ctypes.byref(size)) == OK:
        out.append((field.value.decode(), offset.value, size.value))
    return int(lib.refsph_struct_size(key)), out


def load() -> ctypes.CDLL:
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
                              "jaxsph/refsph_lib.py; rebuild it") from exc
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
    lib.refsph_params_default.argtypes = [ctypes.POINTER(Params)]
    lib.refsph_params_default.restype = None
    lib.refsph_engine_create.argtypes = [ctypes.POINTER(Params), c_size_t,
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
    lib.refsph_engine_set_timeline.argtypes = [vp, c_double, c_double, ctypes.c_int64]
    lib.refsph_engine_set_timeline.restype = c_int
    lib.refsph_engine_timeline.argtypes = [vp, dp, dp]
    lib.refsph_engine_timeline.restype = c_int
    for name in ("tick", "next_tick"):
        fn = getattr(lib, f"refsph_engine_{name}")
        fn.argtypes = [vp]
        fn.restype = ctypes.c_int64
    lib.refsph_engine_drift_to.argtypes = [vp, ctypes.c_int64]
    lib.refsph_engine_drift_to.restype = c_int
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
    lib.refsph_engine_task_dump.argtypes = [vp, ctypes.POINTER(TaskRecord), c_size_t]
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
        load()
    except (FileNotFoundError, OSError):
        return False
    return True


def task_type_names() -> list[str]:
    """Names of the engine's task types, by type index."""
    lib = load()
    return [lib.refsph_task_type_name(t).decode() for t in range(lib.refsph_task_type_count())]
