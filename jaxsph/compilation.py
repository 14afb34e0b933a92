"""How the oracle's programs are compiled and released.

Two policies, both about XLA:CPU compilation, which dominates short runs and
the test suite:

- `sized_jit`: the compile options follow the particle count and what the
  program is for. Programs for 10^4 particles or more always compile with XLA's
  full backend optimisation, whatever ``XLA_FLAGS`` say: there a step's run time
  outweighs its compile time (3D Sod, 18,432 particles: 7.2 s a step at level 0,
  1.35 s at level 3, for 2 s more compile). On CPU, programs for fewer than 2,000
  particles (the 1D cases) compile fast (`FAST_COMPILE`: level 0, no fusion
  emitters, about twice as fast as with the defaults) when they run once or a
  few times (a start-up, one step, a cross-check's phases). A *loop* program
  (``loop=True``: a chunk of steps, which a run calls for all of its hundreds of
  steps) skips that tier: at the fast options its steps are about 4x slower
  (``sod_1d``, N = 450: 9.4 ms against 2.4 ms a step inside the chunk program),
  which costs a 1D validation more than the compile saves
  (``benchmarks/RESULTS.md``, issue 18). Otherwise ``XLA_FLAGS`` decide (the test
  suite sets the fast options for all of its programs).
- `release_compiled_programs`: every compiled program keeps its machine code in
  several memory mappings, and Linux refuses new ones past ``vm.max_map_count``
  (65,530 by default; XLA then fails with "LLVM compilation error: Cannot
  allocate memory"). A process that compiles hundreds of step-sized programs
  (``jaxsph validate --all``, a test session, a long run that reallocates)
  frees JAX's caches before it gets there.
- `enable_persistent_cache`: JAX's persistent compilation cache, on by default
  (``import jaxsph`` turns it on) in ``$XDG_CACHE_HOME/jaxsph/jit`` (else
  ``~/.cache/jaxsph/jit``), so a second process that runs the same programs
  loads them from disk instead of compiling them. ``JAXSPH_JIT_CACHE=0`` turns it
  off, ``JAXSPH_JIT_CACHE=DIR`` moves it; a cache directory set through JAX
  itself (``JAX_COMPILATION_CACHE_DIR``, ``jax.config``) is left as it is. On
  CPU with jax 0.10.2 it works where the host accepts its own executables: on
  the 2-core AMD EPYC of ``benchmarks/RESULTS.md`` every entry is reloaded; on
  some AVX-512 Intel hosts jax rejects every CPU entry on reload
  (jax-ml/jax#38445) and simply compiles again, as without the cache.
"""

from __future__ import annotations

import functools
import gc
import os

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


#: Environment variable: ``0`` (or ``off``, ``no``, ``false``) turns the persistent
#: compilation cache off, a path moves it.
CACHE_ENV = "JAXSPH_JIT_CACHE"
#: Programs that compile in less than this are not written to the persistent cache
#: (JAX's default is 1 s; a 1D step program at the fast options compiles in ~2 s).
CACHE_MIN_COMPILE_SECS = 0.3


def cache_dir() -> str | None:
    """Return the directory of jaxsph's persistent compilation cache (None: off).

    ``$JAXSPH_JIT_CACHE`` if it names a path, else ``$XDG_CACHE_HOME/jaxsph/jit``
    (``~/.cache/jaxsph/jit`` without XDG_CACHE_HOME).
    """
    setting = os.environ.get(CACHE_ENV, "").strip()
    if setting.lower() in ("0", "off", "no", "false"):
        return None
    if setting and setting.lower() not in ("1", "on", "yes", "true"):
        return os.path.expanduser(setting)
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return os.path.join(base, "jaxsph", "jit")


def enable_persistent_cache() -> str | None:
    """Turn on JAX's persistent compilation cache in `cache_dir` (``import jaxsph`` does).

    Leaves a cache directory already configured in JAX alone (and returns it).
    Returns None where the cache is off or its directory cannot be created.
    """
    current = jax.config.jax_compilation_cache_dir
    if current:
        return current
    path = cache_dir()
    if path is None:
        return None
    try:
        os.makedirs(path, exist_ok=True)
    except OSError:
        return None
    jax.config.update("jax_compilation_cache_dir", path)
    if "JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS" not in os.environ:
        jax.config.update("jax_persistent_cache_min_compile_time_secs", CACHE_MIN_COMPILE_SECS)
    return path


def sized_jit(fun=None, *, static_argnames=(), n_of=None, loop=False):
    """`jax.jit` whose compile options follow the particle count of the call.

    ``FULL_OPTIMISATION`` from `FULL_OPTIMISATION_PARTICLES` on; on CPU,
    `FAST_COMPILE` below `FAST_COMPILE_PARTICLES` unless ``loop``; ``XLA_FLAGS``
    otherwise.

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
    loop : bool
        The program steps a run many times (a chunk of steps): never the
        fast-compile tier.

    Returns
    -------
    callable
        Dispatches each call to one of three jitted versions of ``fun``.
    """
    if fun is None:
        return functools.partial(sized_jit, static_argnames=static_argnames, n_of=n_of,
                                 loop=loop)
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
        if not loop and n < FAST_COMPILE_PARTICLES and jax.default_backend() == "cpu":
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
