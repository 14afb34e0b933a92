"""How the oracle's programs are compiled and released.

Two policies, both about XLA:CPU compilation, which dominates short runs and
the test suite:

- `sized_jit`: the compile options follow the particle count. Programs for
  10^4 particles or more always compile with XLA's full backend optimisation,
  whatever ``XLA_FLAGS`` say: there a step's run time outweighs its compile
  time (3D Sod, 18,432 particles: 7.2 s a step at level 0, 1.35 s at level 3,
  for 2 s more compile). On CPU, programs for fewer than 2,000 particles (the
  1D cases) compile fast (`FAST_COMPILE`: level 0, no fusion emitters), about
  twice as fast as with the defaults, and their steps take milliseconds either
  way. Between the two, ``XLA_FLAGS`` decide (the test suite sets the fast
  options for all of its programs).
- `release_compiled_programs`: every compiled program keeps its machine code in
  several memory mappings, and Linux refuses new ones past ``vm.max_map_count``
  (65,530 by default; XLA then fails with "LLVM compilation error: Cannot
  allocate memory"). A process that compiles hundreds of step-sized programs
  (``jaxsph validate --all``, a test session, a long run that reallocates)
  frees JAX's caches before it gets there.
"""

from __future__ import annotations

import functools
import gc

import jax

#: Programs for at least this many particles compile with `FULL_OPTIMISATION`.
FULL_OPTIMISATION_PARTICLES = 10_000
#: XLA debug options of a fully optimised CPU program (XLA's defaults).
FULL_OPTIMISATION = {"xla_backend_optimization_level": 3,
                     "xla_llvm_disable_expensive_passes": False}

#: On CPU, programs for fewer particles than this compile with `FAST_COMPILE`.
FAST_COMPILE_PARTICLES = 2_000
#: XLA debug options that halve the compile time of a small CPU program.
FAST_COMPILE = {"xla_backend_optimization_level": 0,
                "xla_llvm_disable_expensive_passes": True,
                "xla_cpu_use_fusion_emitters": False}

#: Memory mappings a process may hold before `release_compiled_programs` frees the
#: compiled programs.
MAX_MAPPINGS = 20000


def sized_jit(fun=None, *, static_argnames=(), n_of=None):
    """`jax.jit` whose compile options follow the particle count of the call.

    ``FULL_OPTIMISATION`` from `FULL_OPTIMISATION_PARTICLES` on; on CPU,
    `FAST_COMPILE` below `FAST_COMPILE_PARTICLES`; ``XLA_FLAGS`` between.

    Parameters
    ----------
    fun : callable
        Function to compile (the decorator form works without it).
    static_argnames : tuple of str
        As for `jax.jit`.
    n_of : callable, optional
        ``n_of(*args) -> int``, the particle count of a call; default the
        leading dimension of the first argument's ``x`` (a `State`) or of the
        first argument itself (an array).

    Returns
    -------
    callable
        Dispatches each call to one of three jitted versions of ``fun``.
    """
    if fun is None:
        return functools.partial(sized_jit, static_argnames=static_argnames, n_of=n_of)
    tiny = jax.jit(fun, static_argnames=static_argnames, compiler_options=FAST_COMPILE)
    small = jax.jit(fun, static_argnames=static_argnames)
    large = jax.jit(fun, static_argnames=static_argnames, compiler_options=FULL_OPTIMISATION)

    def count(*args):
        if n_of is not None:
            return n_of(*args)
        first = args[0]
        return int(getattr(first, "x", first).shape[0])

    @functools.wraps(fun)
    def call(*args, **kwargs):
        if any(isinstance(a, jax.core.Tracer) for a in jax.tree_util.tree_leaves(args)):
            return small(*args, **kwargs)    # inside a trace: the outer jit compiles
        n = count(*args)
        if n >= FULL_OPTIMISATION_PARTICLES:
            return large(*args, **kwargs)
        if n < FAST_COMPILE_PARTICLES and jax.default_backend() == "cpu":
            return tiny(*args, **kwargs)
        return small(*args, **kwargs)

    return call


def mapping_count() -> int:
    """Return the number of memory mappings of this process (0 where /proc is absent)."""
    try:
        with open("/proc/self/maps", "rb") as f:
            return sum(1 for _ in f)
    except OSError:
        return 0


def release_compiled_programs(force: bool = False) -> bool:
    """Drop JAX's compiled programs when this process holds many memory mappings.

    Parameters
    ----------
    force : bool
        Release whatever the count.

    Returns
    -------
    bool
        True when the caches were cleared.
    """
    if not force and mapping_count() < MAX_MAPPINGS:
        return False
    jax.clear_caches()
    gc.collect()
    return True
