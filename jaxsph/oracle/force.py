"""The force loop (loop 2), ``equations.md`` §4: C twin ``runner_force.c``.

For every pair with ``0 < r < max(H_i, H_j)`` the symmetric Minimal-SPH pair term
(`iact.force`) adds to ``a_hydro``, ``u_dt`` and the h rate of the row particle;
``v_sig`` starts at ``2 c_i`` and takes the maximum over the same pairs; end force
turns the h-rate sum into ``h_dt``. Sums are gathers along the neighbour axis of
the tables (`pairs`, cell-sorted order).
"""

from __future__ import annotations

import jax.numpy as jnp

from jaxsph.oracle import hydro, iact, kernels
from jaxsph.oracle.pairs import Pairs, pad_row, rowwise
from jaxsph.oracle.timeline import NO_NEIGHBOUR_BIN

#: Particle quantities the pair term reads from the neighbour, in gather order.
FORCE_FIELDS = ("h", "m", "rho", "pressure", "soundspeed", "f_gradh", "balsara")


def force_loop(pairs: Pairs, v, parts: dict, dim: int, kernel: str, time_bin=None) -> dict:
    """Run the force loop with end force over the neighbour tables (``equations.md`` §4).

    Parameters
    ----------
    pairs : pairs.Pairs
        Pair geometry.
    v : array, shape (N, 3)
        Predicted velocities (sorted order).
    parts : dict of array, shape (N,)
        The `FORCE_FIELDS` of every particle.
    dim : int
        Number of dimensions.
    kernel : str
        Kernel name.
    time_bin : array of int, shape (N,), optional
        Time bins (sorted order): then also ``min_ngb``, the smallest bin > 0
        among each particle's force neighbours (``docs/timebins.md`` §2, the
        neighbour rule; `timeline.NO_NEIGHBOUR_BIN` if none).

    Returns
    -------
    dict of array
        ``a_hydro`` (N, 3), ``u_dt``, ``h_dt`` and ``v_sig`` (N,) [, ``min_ngb``].
    """
    # Neighbour fields and the active velocity components (`iact`), one gather per pair.
    table = jnp.stack([parts[k] for k in FORCE_FIELDS] + [v[:, k] for k in range(dim)], axis=1)
    table = jnp.concatenate([table, jnp.ones((1, table.shape[1]), table.dtype)], axis=0)
    gamma_k = kernels.kernel_gamma(dim, kernel)
    nf = len(FORCE_FIELDS)

    bins = None if time_bin is None else pad_row(jnp.asarray(time_bin, jnp.int32), 0)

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
        out = dict(a_hydro=iact.vector3(-jnp.sum(acc[..., None] * g.dx, axis=1)),
                   u_dt=jnp.sum(jnp.where(active, t.u_dt, 0.0), axis=1),
                   h_dt_sum=jnp.sum(jnp.where(active, t.h_dt, 0.0), axis=1),
                   v_sig_pairs=jnp.max(jnp.where(active, t.v_sig, -jnp.inf), axis=1))
        if bins is not None:
            bj = bins[g.nbr]
            out["min_ngb"] = jnp.min(jnp.where(active & (bj > 0), bj, NO_NEIGHBOUR_BIN), axis=1)
        return out

    out = rowwise(pairs, one)
    out["v_sig"] = jnp.maximum(2.0 * parts["soundspeed"], out.pop("v_sig_pairs"))
    out["h_dt"] = hydro.end_force(out.pop("h_dt_sum"), parts["h"], dim)
    return out
