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

import jax  # noqa: E402

jax.config.update("jax_enable_x64", True)
# No persistent compilation cache: on CPU, jax 0.10 rejects every cached executable on
# reload (jax-ml/jax#38445), and deserialising one is a known crash site; opt in with
# $JAXSPH_TEST_JIT_CACHE=DIR.
_CACHE = os.environ.get("JAXSPH_TEST_JIT_CACHE", "")
if _CACHE:
    jax.config.update("jax_compilation_cache_dir", _CACHE)
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.2)

import numpy as np  # noqa: E402
import pytest  # noqa: E402

from jaxsph.compilation import release_compiled_programs  # noqa: E402
from jaxsph.oracle.state import KERNELS, PARAM_DEFAULTS, Params, State  # noqa: E402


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
