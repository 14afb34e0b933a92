"""Shared fixtures and particle set-ups for the oracle tests.

64-bit JAX is enabled here once for the whole session (the flag is sticky).
Compilation dominates the suite's time: see the XLA flags below.
"""

import functools
import os

# Compilation dominates the oracle tests (small arrays, large programs): XLA's
# backend optimisation level 0 without the fusion emitters compiles a step about
# 2x faster (sod_1d: 2.1 s against 5.2 s); results stay within every test's
# tolerance (the same equations, less fused). Programs of 10^4 particles or more
# still compile fully optimised (jaxsph.compilation.sized_jit).
os.environ.setdefault("XLA_FLAGS", "--xla_backend_optimization_level=0 "
                      "--xla_llvm_disable_expensive_passes=true "
                      "--xla_cpu_use_fusion_emitters=false")

# No persistent compilation cache in a test session (``import jaxsph`` turns one on
# by default, `jaxsph.compilation.enable_persistent_cache`), in this process and the
# `jaxsph` processes tests start: a session compiles what it tests, whatever earlier
# runs left on disk. On some CPUs jax 0.10 rejects every cached CPU executable on
# reload anyway (jax-ml/jax#38445). Opt in with $JAXSPH_TEST_JIT_CACHE=DIR.
os.environ["JAXSPH_JIT_CACHE"] = "0"

import jax  # noqa: E402

jax.config.update("jax_enable_x64", True)
_CACHE = os.environ.get("JAXSPH_TEST_JIT_CACHE", "")
if _CACHE:
    jax.config.update("jax_compilation_cache_dir", _CACHE)
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.2)

import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402

from jaxsph.compilation import release_compiled_programs  # noqa: E402
from jaxsph.oracle.state import (  # noqa: E402
    DERIVED_FIELDS,
    KERNELS,
    PARAM_DEFAULTS,
    PARTICLE_FIELDS,
    Params,
    State,
)


@pytest.fixture(autouse=True)
def _bounded_mappings():
    """Free compiled programs once a worker holds many mappings (see compilation.MAX_MAPPINGS).

    A session compiles hundreds of step-sized programs; without this a worker dies
    with "LLVM compilation error: Cannot allocate memory" and a segfault.
    """
    yield
    release_compiled_programs()


DIMS = (1, 2, 3)
DIM_KERNEL = [pytest.param(d, k, id=f"dim={d}-kernel={k}") for d in DIMS for k in KERNELS]
#: The same for the loop tests, each of which compiles a step-sized program: CI runs
#: them with the cubic spline (Wendland C2 is also cross-checked against the C engine
#: in tests/test_lockstep.py), `-m slow` adds Wendland C2.
DIM_KERNEL_LOOPS = [pytest.param(d, k, id=f"dim={d}-kernel={k}",
                                 marks=() if k == "cubic_spline" else pytest.mark.slow)
                    for d in DIMS for k in KERNELS]
DIM = [pytest.param(d, id=f"dim={d}") for d in DIMS]
ETA = PARAM_DEFAULTS["eta"]


def lattice(n: int, dim: int, box=(1.0, 1.0, 1.0)) -> np.ndarray:
    """Cell-centred simple cubic lattice of n points per unit length, shape (n^dim·..., 3)."""
    axes = []
    for k in range(dim):
        m = int(round(n * box[k]))
        axes.append((np.arange(m) + 0.5) / n)
    grids = np.meshgrid(*axes, indexing="ij")
    x = np.zeros((grids[0].size, 3))
    for k in range(dim):
        x[:, k] = grids[k].reshape(-1)
    return x


def lattice_state(n: int, dim: int, kernel: str = "cubic_spline", box=(1.0, 1.0, 1.0), u=1.0):
    """Uniform lattice at rest, rho0 = 1, h = eta / n; returns (state, params)."""
    x = lattice(n, dim, box)
    vol = float(np.prod(box[:dim]))
    n_part = x.shape[0]
    state = State.from_arrays(x=x, v=np.zeros_like(x), m=np.full(n_part, vol / n_part),
                              h=np.full(n_part, ETA / n), u=np.full(n_part, u))
    return state, Params(dim=dim, kernel=kernel, box=tuple(float(b) for b in box))


def random_state(dim: int, n_part: int, kernel: str = "cubic_spline", seed: int = 0,
                 h_spread: float = 1.0, box=(1.0, 1.0, 1.0), v_scale: float = 0.3):
    """Random, non-uniform particles with random velocities, masses and energies.

    Positions are uniform in the box, h = eta (V/N)^(1/d) times a log-uniform
    factor in [1/h_spread, 1]; returns (state, params).
    """
    rng = np.random.default_rng(seed)
    x = np.zeros((n_part, 3))
    x[:, :dim] = rng.random((n_part, dim)) * np.asarray(box[:dim])
    v = np.zeros((n_part, 3))
    v[:, :dim] = rng.normal(scale=v_scale, size=(n_part, dim))
    vol = float(np.prod(box[:dim]))
    h0 = ETA * (vol / n_part) ** (1.0 / dim)
    h = h0 * np.exp(-rng.uniform(0.0, np.log(h_spread), n_part)) if h_spread > 1 else \
        np.full(n_part, h0)
    state = State.from_arrays(x=x, v=v, m=rng.uniform(0.5, 1.5, n_part) * vol / n_part, h=h,
                              u=rng.uniform(0.5, 1.5, n_part))
    return state, Params(dim=dim, kernel=kernel, box=tuple(float(b) for b in box))


def hot_state(dim: int, seed: int = 3):
    """A random state with a hot spot (8 particles 400x hotter), not initialised.

    With time bins its start-up populates 4 or more bins in every dimension, and the
    limiter wakes the hot spot's cold neighbours (tests/test_timebins.py,
    tests/test_crosscheck.py). Returns (state, params).
    """
    state, params = random_state(dim, {1: 120, 2: 256, 3: 512}[dim], seed=seed, h_spread=2.0,
                                 v_scale=0.05)
    u = np.asarray(state.u).copy()
    u[:8] *= 400.0
    return state.replace(u=jnp.asarray(u), u_full=jnp.asarray(u)), params


#: The time line of the `hot_state` runs.
HOT_STATE_T_END = 0.05


#: Particles per canonical random state, by dimension (shared to share compiles).
N_STIRRED = {1: 100, 2: 256, 3: 512}


@functools.lru_cache(maxsize=None)
def stirred(dim: int, kernel: str = "cubic_spline", seed: int = 0):
    """Initialised random, non-uniform state with random velocities, cached per session.

    Returns (state, params, grid); the grid has a generous search margin so the
    h solve never outruns it. Tests share these to share jit compilations. These
    few particles get one grid level (`jaxsph.oracle.cells.LEVEL_PAIRS`): nested levels
    would compile 4x longer; the brute-force twins of the loops run nested
    levels too (``level_pairs=0``).
    """
    from jaxsph import driver

    state, params = random_state(dim, N_STIRRED[dim], kernel, seed=seed, h_spread=3.0,
                                 v_scale=0.5)
    grid = driver.allocate(state, params, search_margin=1.8)
    return driver.initialise(state, params, grid), params, grid


@pytest.fixture
def rng():
    """A seeded numpy generator."""
    return np.random.default_rng(12345)


# ------------------------------------------------------------------ the C library under test
#: The session's own build of reference_c (tests/test_engine_c.py builds the same directory).
REPO = __import__("pathlib").Path(__file__).resolve().parent.parent
C_BUILD = REPO / "build" / "pytest-c"
#: Skip reasons that mean "the C library, the refsph program or HDF5 is missing": under
#: CI=true such a skip is a failure (pytest_runtest_makereport below).
_NEEDS_C = ("C engine", "librefsph", "refsph", "HDF5", "hdf5", "build id")


def _build_c_library() -> None:
    """Build reference_c into `C_BUILD` (under a file lock) and point the binding at it.

    Runs once per session in the controlling process (xdist workers inherit the
    environment): ``JAXSPH_REFSPH_LIB`` is set to the exact file, ``JAXSPH_REFSPH_BIN``
    to the ``refsph`` program beside it (when HDF5 was found), and
    ``JAXSPH_REFSPH_BUILD_ID`` to the hash of this checkout's sources, so that a
    library built from anything else is refused. An installed wheel
    (``jaxsph/lib/librefsph.so``, ``pip install .``) is used as it is, checked
    against this checkout's sources. Variables already set are left alone.
    """
    import fcntl
    import shutil
    import subprocess

    import jaxsph
    from jaxsph import engine_c

    os.environ.setdefault("JAXSPH_REFSPH_BUILD_ID", engine_c.source_build_id(REPO / "reference_c"))
    if os.environ.get("JAXSPH_REFSPH_LIB"):
        return
    package = __import__("pathlib").Path(jaxsph.__file__).resolve().parent
    wheel = package / "lib" / "librefsph.so"
    if wheel.is_file():
        os.environ["JAXSPH_REFSPH_LIB"] = str(wheel)
        exe = package / "bin" / "refsph"
        if exe.is_file():
            os.environ.setdefault("JAXSPH_REFSPH_BIN", str(exe))
        return
    cmake = shutil.which("cmake")
    if cmake is None:
        return  # the tests that need the library skip (fail under CI=true)
    C_BUILD.parent.mkdir(parents=True, exist_ok=True)
    with open(C_BUILD.parent / "pytest-c.lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        for cmd in ([cmake, "-S", str(REPO / "reference_c"), "-B", str(C_BUILD),
                     "-DCMAKE_BUILD_TYPE=Release"], [cmake, "--build", str(C_BUILD), "-j2"]):
            if (cmd[1] == "-S" and (C_BUILD / "CMakeCache.txt").is_file()):
                continue
            res = subprocess.run(cmd, capture_output=True, text=True, timeout=900)
            if res.returncode != 0:
                print(f"conftest: {' '.join(cmd)} failed:\n{res.stdout[-2000:]}"
                      f"\n{res.stderr[-2000:]}")
                return
    lib = C_BUILD / "librefsph.so"
    if lib.is_file():
        os.environ["JAXSPH_REFSPH_LIB"] = str(lib)
    exe = C_BUILD / "refsph"
    if exe.is_file():
        os.environ.setdefault("JAXSPH_REFSPH_BIN", str(exe))


def find_refsph():
    """Return the refsph program this session tests, or None if it was not built.

    ``JAXSPH_REFSPH_BIN``, which the session sets to the program of the library it
    tests (`_build_c_library`: the installed wheel's ``jaxsph/bin/refsph`` or its own
    build); else the program installed beside the package. Never a build found by
    searching: a leftover build could stand in for the current sources.
    """
    env = os.environ.get("JAXSPH_REFSPH_BIN")
    if env:
        return env
    import jaxsph

    exe = __import__("pathlib").Path(jaxsph.__file__).resolve().parent / "bin" / "refsph"
    return str(exe) if exe.is_file() and os.access(exe, os.X_OK) else None


def pytest_configure(config):
    """Build the C library once per session, in the controller (not in xdist workers)."""
    if not hasattr(config, "workerinput"):
        _build_c_library()


def pytest_report_header(config):
    """Say which C library the session tests."""
    return (f"refsph: JAXSPH_REFSPH_LIB={os.environ.get('JAXSPH_REFSPH_LIB', '(unset)')}, "
            f"build id {os.environ.get('JAXSPH_REFSPH_BUILD_ID', '?')[:16]}")


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_makereport(item, call):
    """Under CI=true, a test skipped for want of the C library, refsph or HDF5 fails."""
    outcome = yield
    rep = outcome.get_result()
    if os.environ.get("CI", "").lower() != "true" or not rep.skipped:
        return
    reason = rep.longrepr[2] if isinstance(rep.longrepr, tuple) else str(rep.longrepr)
    if any(word in reason for word in _NEEDS_C) and not hasattr(rep, "wasxfail"):
        rep.outcome = "failed"
        rep.longrepr = f"CI=true: a test that needs the C engine was skipped: {reason}"


def distinct_state(n=30, dim=3, seed=0, derived=True):
    """A valid state with every field set to distinct values (the I/O tests' state)."""
    rng = np.random.default_rng(seed)
    box = np.array([1.0, 0.5, 2.0])
    x = rng.random((n, 3)) * box
    v = rng.normal(size=(n, 3))
    x[:, dim:] = 0.0
    v[:, dim:] = 0.0
    fields = {}
    if derived:
        for name in DERIVED_FIELDS:
            shape = (n,) + PARTICLE_FIELDS[name][0]
            fields[name] = rng.random(shape) + 0.1
    ids = rng.permutation(10 * n)[:n].astype(np.int64) + 1
    state = State.from_arrays(x, v, rng.random(n) + 0.5, rng.random(n) * 0.05 + 0.01,
                              rng.random(n) * 3, id=ids, t=0.125, **fields)
    state = state.replace(dt=jnp.asarray(3.5e-4), error=jnp.asarray(4, dtype=jnp.int32))
    return state, Params(dim=dim, box=tuple(box), alpha=0.5, h_max=0.2)
