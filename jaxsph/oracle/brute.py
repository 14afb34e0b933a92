"""O(N²) twins of the neighbour search and the loops, for the tests.

`density_loop_brute` writes the density sums straight from ``equations.md`` §2
over every pair; `force_loop_brute` runs the force loop's pair term over every
pair (`pairs.brute_pairs`), so it checks the neighbour tables, not the term.
`brute_neighbours` is the adjacency `cells.build` must reproduce, `table_rows`
reads a built table back per particle.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from jaxsph.oracle import cells, iact, kernels
from jaxsph.oracle.cells import SEARCH_SLACK, Neighbours, minimum_image
from jaxsph.oracle.force import FORCE_FIELDS, force_loop
from jaxsph.oracle.pairs import brute_pairs
from jaxsph.oracle.state import Params, State


@jax.jit
def density_loop_brute(state: State, params: Params) -> dict:
    """O(N²) twin of `density.density_loop`, straight from ``equations.md`` §2 (tests).

    Parameters
    ----------
    state : State
        Particles (own order).
    params : Params
        Run parameters.

    Returns
    -------
    dict of array
        ``rho rho_dh wcount wcount_dh div_v rot_v`` in the state's order.
    """
    dim, kernel = params.dim, params.kernel
    x, v, m, h = state.x, state.v, state.m, state.h
    dx = cells.minimum_image(x[:, None, :] - x[None, :, :], params.box, dim)
    r, inv_r = iact.safe_norm(dx)
    hi = h[:, None]
    inside = r < kernels.kernel_gamma(dim, kernel) * hi
    w = jnp.where(inside, kernels.w(r, hi, dim, kernel), 0.0)
    dwr = jnp.where(inside, kernels.dw_dr(r, hi, dim, kernel), 0.0)
    dwh = jnp.where(inside, kernels.dw_dh(r, hi, dim, kernel), 0.0)
    rho = jnp.sum(m[None, :] * w, axis=1)
    off = ~jnp.eye(x.shape[0], dtype=bool) & (r > 0)
    dv = v[:, None, :] - v[None, :, :]
    fac = jnp.where(off, m[None, :] * dwr * inv_r, 0.0)
    div_v = -jnp.sum(fac * iact.dot(dv, dx), axis=1) / rho
    rot_v = jnp.sum(fac[..., None] * iact.cross(dv, dx), axis=1) / rho[:, None]
    return dict(rho=rho, rho_dh=jnp.sum(m[None, :] * dwh, axis=1), wcount=jnp.sum(w, axis=1),
                wcount_dh=jnp.sum(dwh, axis=1), div_v=div_v, rot_v=rot_v)


@jax.jit
def force_loop_brute(state: State, params: Params) -> dict:
    """O(N²) twin of `force.force_loop` (tests): every pair, the same pair term.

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
    parts = {k: getattr(state, k) for k in FORCE_FIELDS}
    return force_loop(pairs, state.v, parts, params.dim, params.kernel)


def brute_neighbours(x, s, box, dim: int):
    """O(N²) twin of `build`: the adjacency the tables must reproduce (tests).

    Parameters
    ----------
    x : array, shape (N, 3)
        Positions.
    s : array, shape (N,)
        Search radii.
    box : array, shape (3,)
        Box sides.
    dim : int
        Number of active axes.

    Returns
    -------
    array of bool, shape (N, N)
        ``[i, j]`` is true when ``r_ij^2 < max(S_i, S_j)^2 (1 + SEARCH_SLACK)``
        (minimum image), ``i == j`` included.
    """
    dx = minimum_image(x[:, None, :] - x[None, :, :], box, dim)
    d2 = jnp.sum(dx * dx, axis=-1)
    reach = jnp.maximum(s[:, None], s[None, :])
    return d2 < reach * reach * (1.0 + SEARCH_SLACK)


def table_rows(nb: Neighbours, n: int):
    """Host helper (tests): the neighbour set of every particle, original order.

    Parameters
    ----------
    nb : Neighbours
        Built tables.
    n : int
        Number of particles.

    Returns
    -------
    list of numpy arrays
        ``out[i]`` holds the original indices of i's neighbours, in table order.
    """
    order = np.asarray(nb.order)
    out = [None] * n
    for g in nb.groups:
        rows, nbr = np.asarray(g.rows), np.asarray(g.nbr)
        for r, p in enumerate(rows):
            if p < n:
                row = nbr[r]
                out[order[p]] = order[row[row < n]]
    return out
