"""The oracle's loops applied to a State in its own order (test helpers).

The step runs the loops on cell-sorted tables inside `integrate.derivatives`;
these wrappers build the tables for one state and call the same functions
(`density.density_loop`, `ghost.solve_h`, `force.force_loop`), so the tests can
compare one loop at a time with its O(N²) twin in `jaxsph.oracle.brute`.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp

from jaxsph import capacities
from jaxsph.oracle import force, ghost
from jaxsph.oracle.density import density_loop
from jaxsph.oracle.pairs import neighbour_pairs, unpermute


def _grid_for(state, params, grid):
    if grid is None:
        grid = capacities.allocate(state.x, state.h, params.box, params.dim, params.kernel)
    return grid


@functools.partial(jax.jit, static_argnames=("grid", "solve"))
def _density(state, params, grid, solve: bool):
    nb, pairs, s = neighbour_pairs(state.x, state.h, params, grid)
    o = nb.order
    err = state.error | nb.error
    info = None
    h = state.h[o]
    if solve:
        h, info = ghost.solve_h(pairs, h, s[o], params)
        err = err | info.error
    out = density_loop(pairs, state.m[o], state.v[o], h, params.dim, params.kernel)
    out["h"] = h
    out = {k: unpermute(val, o) for k, val in out.items()}
    if solve:
        err = err | ghost.box_fit_error(out["h"], params)
        info = info._replace(converged=unpermute(info.converged, o),
                             h_reached=unpermute(info.h_reached, o))
    return state.replace(**out, error=jnp.asarray(err, jnp.int32)), info


def density_on_state(state, params, grid=None):
    """Density loop at the state's h (no h solve); error bits in ``error``."""
    return _density(state, params, _grid_for(state, params, grid), False)[0]


def ghost_on_state(state, params, grid=None):
    """Density loop with the h solve: ``(state at the solved h, ghost.SolveInfo)``."""
    return _density(state, params, _grid_for(state, params, grid), True)


@functools.partial(jax.jit, static_argnames=("grid",))
def _force(state, params, grid):
    nb, pairs, _ = neighbour_pairs(state.x, state.h, params, grid)
    o = nb.order
    parts = {k: getattr(state, k)[o] for k in force.FORCE_FIELDS}
    out = force.force_loop(pairs, state.v[o], parts, params.dim, params.kernel)
    out = {k: unpermute(a, o) for k, a in out.items()}
    return state.replace(**out, error=state.error | nb.error)


def force_on_state(state, params, grid=None):
    """Force loop plus end force on a state holding the prepare-force fields."""
    return _force(state, params, _grid_for(state, params, grid))
