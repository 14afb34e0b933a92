"""The density loop (loop 1), ``equations.md`` §2: C twin ``runner_density.c``.

For every pair with ``r < H_i`` (self included) the pair term `iact.density`
adds to the row particle's density, its h-derivative, the kernel number density
and the velocity divergence and curl; `density_loop` sums them over the
neighbour tables and applies end density. `number_density` is the part of the
loop the h solve (`ghost.solve_h`) iterates on. Arrays are in the cell-sorted
order of the tables (`pairs`).
"""

from __future__ import annotations

import jax.numpy as jnp

from jaxsph.oracle import hydro, iact
from jaxsph.oracle.pairs import Pairs, gather, rowwise


def number_density(pairs: Pairs, h, dim: int, kernel: str):
    """``n_i = Σ_j W(r_ij, h_i)`` and ``∂n_i/∂h`` over the tables (self included).

    Parameters
    ----------
    pairs : Pairs
        Pair geometry.
    h : array, shape (N,)
        Smoothing lengths (sorted order).
    dim : int
        Number of dimensions.
    kernel : str
        Kernel name.

    Returns
    -------
    n, n_dh : array, shape (N,)
        Kernel number density and its h-derivative.
    """
    def one(g):
        w, dw_dh = iact.number_density(g.r, gather(h, g.rows, 1.0)[:, None], dim, kernel)
        return (jnp.sum(jnp.where(g.valid, w, 0.0), axis=1),
                jnp.sum(jnp.where(g.valid, dw_dh, 0.0), axis=1))

    return rowwise(pairs, one)


def density_loop(pairs: Pairs, m, v, h, dim: int, kernel: str) -> dict:
    """Run the density loop at given h, with end density (``equations.md`` §2).

    Parameters
    ----------
    pairs : Pairs
        Pair geometry.
    m : array, shape (N,)
        Masses.
    v : array, shape (N, 3)
        (Predicted) velocities.
    h : array, shape (N,)
        Smoothing lengths.
    dim : int
        Number of dimensions.
    kernel : str
        Kernel name.

    Returns
    -------
    dict of array
        ``rho rho_dh wcount wcount_dh div_v`` (N,) and ``rot_v`` (N, 3).
    """
    v = v[:, :dim]                                           # active axes (iact)
    mv = jnp.concatenate([m[:, None], v], axis=1)            # one gather per pair

    def one(g):
        mvj = gather(mv, g.nbr)
        dv = gather(v, g.rows)[:, None, :] - mvj[..., 1:]
        t = iact.density(g.r, g.inv_r, g.dx, dv, mvj[..., 0], gather(h, g.rows, 1.0)[:, None],
                         dim, kernel)

        def total(a, mask):
            return jnp.sum(jnp.where(mask, a, 0.0), axis=1)

        rho = jnp.where(g.row_ok, total(t.rho, g.valid), 1.0)   # padding rows: inert
        rot_v_sum = jnp.sum(jnp.where(g.other[..., None], t.rot_v, 0.0), axis=1)
        div_v, rot_v = hydro.end_density(rho, total(t.div_v, g.other), rot_v_sum)
        rot_v = iact.vector3(rot_v, 3 - rot_v.shape[-1])
        return dict(rho=rho, rho_dh=total(t.rho_dh, g.valid), wcount=total(t.wcount, g.valid),
                    wcount_dh=total(t.wcount_dh, g.valid), div_v=div_v, rot_v=rot_v)

    return rowwise(pairs, one)
