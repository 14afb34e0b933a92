"""What a run compiles (issue 18): one chunk program per grid and the output drift, no probes.

`jax.monitoring` reports every XLA compilation by the name of its function; a run
with time bins from initial conditions to an end time must compile the chunk
program (`_run_bins_chunk`, which also runs the start-up) and the output drift
(`drift_to_jit`) and nothing else: no start-up program of its own, no probe build
for the capacities (`capacities.neighbour_counts` counts on the host) and no eager
programs on the host path. Also: the host count is the build's ``max_count``, and the persistent
compilation cache is on by default and reused by a second process.
"""

import collections
import os
import subprocess
import sys

import jax.numpy as jnp
import numpy as np
import pytest
from jax._src import monitoring

from jaxsph import capacities, cases, driver
from jaxsph.bins_driver import _last_step_tick
from jaxsph.compilation import release_compiled_programs
from jaxsph.oracle import kernels
from jaxsph.oracle.grid import CellGrid, Level

_COMPILE_EVENT = "/jax/core/compile/backend_compile_duration"
_compiled = None


def _listener(name, duration, fun_name=None, **kwargs):
    if name == _COMPILE_EVENT and _compiled is not None:
        _compiled[str(fun_name)] += 1


monitoring.register_event_duration_secs_listener(_listener)


def _count(fn):
    """Run ``fn()`` after dropping every compiled program; return its compilations by name."""
    global _compiled
    release_compiled_programs(force=True)
    _compiled = collections.Counter()
    try:
        fn()
        return dict(_compiled)
    finally:
        _compiled = None


def test_bins_run_compiles_one_chunk_program_and_the_drift():
    # n = 56 is used by no other test: nothing of this shape is cached in the process.
    state, params, info = cases.build_ics("sod_1d", n=56)

    drifted = []

    def run():
        # A time line to t_end, a run to a time between two steps' ticks: the run ends
        # with the output drift.
        started, grid = driver.start_bins(state, params, info.t_end)
        out, run_info = driver.run(started, params, 0.4321 * info.t_end, grid=grid)
        assert run_info.steps > 16        # several chunks, all on one program
        drifted.append(int(out.tick) != _last_step_tick(out))

    counts = _count(run)
    assert drifted == [True]
    assert counts == {"jit(_run_bins_chunk)": 1, "jit(drift_to)": 1}


@pytest.mark.parametrize("dim,spread", [(1, 1.0), (2, 6.0), (3, 1.5), (3, 12.0)])
def test_host_neighbour_counts_are_the_build_counts(dim, spread, rng):
    n = {1: 300, 2: 900, 3: 1500}[dim]
    box = np.array([1.0, 0.8, 0.6])
    x = np.zeros((n, 3))
    x[:, :dim] = rng.random((n, dim)) * box[:dim]
    h = 1.2348 * (np.prod(box[:dim]) / n) ** (1 / dim) * np.exp(rng.uniform(0, np.log(spread), n))
    grid = capacities.allocate(x, h, box, dim, "cubic_spline", level_pairs=0)
    s = grid.search_margin * kernels.kernel_gamma(dim, "cubic_spline") * h
    shapes = [lv.ncell for lv in grid.levels]
    host = capacities.neighbour_counts(x, s, box, dim, shapes)
    probe = CellGrid(levels=tuple(Level(lv.ncell, lv.rows, lv.home_capacity, lv.cum_capacity, 4)
                                  for lv in grid.levels))
    nb = capacities._build_jit(jnp.asarray(x), jnp.asarray(s), jnp.asarray(box), probe, dim)
    assert host.tolist() == np.asarray(nb.max_count).tolist()
    assert max(host) > 4


_CACHE_SCRIPT = """
import collections, sys
from jax._src import monitoring
seen = collections.Counter()
monitoring.register_event_listener(lambda name, **kw: seen.update([name]))
import jax, jax.numpy as jnp
import jaxsph
from jaxsph.compilation import sized_jit
assert jax.config.jax_compilation_cache_dir == sys.argv[1], jax.config.jax_compilation_cache_dir
f = sized_jit(lambda x: jnp.cumsum(jnp.sin(x) @ x.T, axis=0))
f(jnp.ones((64, 64))).block_until_ready()
print(seen["/jax/compilation_cache/cache_hits"], seen["/jax/compilation_cache/cache_misses"])
"""


def test_persistent_cache_is_on_by_default_and_reused(tmp_path):
    env = dict(os.environ, JAXSPH_JIT_CACHE=str(tmp_path / "jit"),
               JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS="0")
    env.pop("JAX_COMPILATION_CACHE_DIR", None)

    def once():
        out = subprocess.run([sys.executable, "-c", _CACHE_SCRIPT, str(tmp_path / "jit")],
                             env=env, capture_output=True, text=True, timeout=300)
        assert out.returncode == 0, out.stderr
        hits, misses = (int(v) for v in out.stdout.split()[-2:])
        return hits, misses, out.stderr

    hits, misses, _ = once()
    assert hits == 0 and misses >= 1
    assert any((tmp_path / "jit").iterdir())
    hits, misses, err = once()
    if hits == 0 and "is not supported on the host machine" in err:
        pytest.skip("this host rejects its own cached CPU executables (jax-ml/jax#38445)")
    assert hits >= 1 and misses == 0


def test_persistent_cache_off(tmp_path):
    env = dict(os.environ, JAXSPH_JIT_CACHE="0")
    env.pop("JAX_COMPILATION_CACHE_DIR", None)
    code = "import jax, jaxsph; print(jax.config.jax_compilation_cache_dir)"
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True,
                         timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "None"
