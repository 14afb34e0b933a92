"""Force loop (loop 2), ``equations.md`` §4.

For every pair with ``0 < r < max(H_i, H_j)`` the symmetric Minimal-SPH pair term
(`iact.force`) adds to ``a_hydro``, ``u_dt`` and the h rate of the row particle;
``v_sig`` starts at ``2 c_i`` and takes the maximum over the same pairs. Sums are
gathers along the neighbour axis of a `cells.Neighbours` table (sorted order);
`force_loop` wraps that for a `State` in its own order, `force_loop_brute` is the
O(N²) twin for tests.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp

from jaxsph.oracle import cells, hydro, iact, kernels
from jaxsph.oracle.density import Pairs, _unpermute, brute_pairs, pair_geometry, rowwise
from jaxsph.oracle.state import Params, State

#: Particle quantities the pair term reads from the neighbour, in gather order.
FORCE_FIELDS = ("h", "m", "rho", "pressure", "soundspeed", "f_gradh", "balsara")


def force_sums(pairs: Pairs, v, parts: dict, dim: int, kernel: str) -> dict:
    """Force-loop sums over the neighbour tables (``equations.md`` §4, before end force).

    Parameters
    ----------
    pairs : density.Pairs
        Pair geometry.
    v : array, shape (N, 3)
        Predicted velocities (sorted order).
    parts : dict of array, shape (N,)
        The `FORCE_FIELDS` of every particle.
    dim : int
        Number of dimensions.
    kernel : str
        Kernel name.

    Returns
    -------
    dict of array
        ``a_hydro`` (N, 3), ``u_dt``, ``h_dt_sum`` (multiply by h/d in end force)
        and ``v_sig`` (N,).
    """
    # Neighbour fields and the active velocity components (`iact`), one gather per pair.
    table = jnp.stack([parts[k] for k in FORCE_FIELDS] + [v[:, k] for k in range(dim)], axis=1)
    table = jnp.concatenate([table, jnp.ones((1, table.shape[1]), table.dtype)], axis=0)
    gamma_k = kernels.kernel_gamma(dim, kernel)
    nf = len(FORCE_FIELDS)

    def one(g):
        ti = table[g.rows]                                   # (R, F): padding row is inert
        tj = table[g.nbr]                                    # (R, K, F)
        pi = {k: ti[:, c, None] for c, k in enumerate(FORCE_FIELDS)}
        pj = {k: tj[..., c] for c, k in enumerate(FORCE_FIELDS)}
        dv = ti[:, None, nf:] - tj[..., nf:]
        reach = gamma_k * jnp.maximum(pi["h"], pj["h"])
        active = g.other & (g.r > 0.0) & (g.r < reach)
        t = iact.force(g.r, g.inv_r, g.dx, dv, pi, pj, dim, kernel)
        acc = jnp.where(active, pj["m"] * t.acc, 0.0)
        return dict(a_hydro=iact.vector3(-jnp.sum(acc[..., None] * g.dx, axis=1)),
                    u_dt=jnp.sum(jnp.where(active, t.u_dt, 0.0), axis=1),
                    h_dt_sum=jnp.sum(jnp.where(active, t.h_dt, 0.0), axis=1),
                    v_sig_pairs=jnp.max(jnp.where(active, t.v_sig, -jnp.inf), axis=1))

    out = rowwise(pairs, one)
    out["v_sig"] = jnp.maximum(2.0 * parts["soundspeed"], out.pop("v_sig_pairs"))
    return out


def _parts(state: State) -> dict:
    return {k: getattr(state, k) for k in FORCE_FIELDS}


@functools.partial(jax.jit, static_argnames=("grid",))
def _force_impl(state: State, params: Params, grid):
    box = jnp.asarray(params.box, jnp.float64)
    s = cells.search_radius(state.h, params.dim, params.kernel, grid.search_margin)
    nb = cells.build(state.x, s, box, grid, params.dim)
    o = nb.order
    pairs = pair_geometry(state.x[o], nb, box, params.dim, grid.row_chunk_pairs)
    parts = {k: a[o] for k, a in _parts(state).items()}
    out = force_sums(pairs, state.v[o], parts, params.dim, params.kernel)
    out["h_dt"] = hydro.end_force(out.pop("h_dt_sum"), parts["h"], params.dim)
    out = {k: _unpermute(a, o) for k, a in out.items()}
    return state.replace(**out, error=state.error | nb.error)


def force_loop(state: State, params: Params, grid=None) -> State:
    """Force loop plus end force on a State (own order), ``equations.md`` §4.

    The state must hold the density and prepare-force fields (``rho pressure
    soundspeed f_gradh balsara``) at its h, e.g. from `integrate.initialise`.

    Parameters
    ----------
    state : State
        Particles.
    params : Params
        Run parameters.
    grid : cells.CellGrid, optional
        Capacities; measured on the host when omitted.

    Returns
    -------
    State
        With ``a_hydro u_dt h_dt v_sig`` set and overflow bits in ``error``.
    """
    if grid is None:
        grid = cells.allocate(state.x, state.h, params.box, params.dim, params.kernel)
    return _force_impl(state, params, grid)


@jax.jit
def force_loop_brute(state: State, params: Params) -> dict:
    """O(N²) twin of `force_loop` (tests): every pair, the same pair term.

    Parameters
    ----------
    state : State
        Particles with the prepare-force fields set.
    params : Params
        Run parameters.

    Returns
    -------
    dict of array
        ``a_hydro u_dt h_dt v_sig`` in the state's order.
    """
    pairs = brute_pairs(state.x, params.box, params.dim)
    out = force_sums(pairs, state.v, _parts(state), params.dim, params.kernel)
    out["h_dt"] = hydro.end_force(out.pop("h_dt_sum"), state.h, params.dim)
    return out
