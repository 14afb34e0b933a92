"""The time-step limiter's neighbour loop (``docs/timebins.md`` §5): C twin ``runner_limiter.c``.

After the active particles have chosen their new bins, a particle j (of any
activity) whose bin is more than `timeline.NEIGHBOUR_MAX_DELTA_BIN` above that of
an active neighbour i that reaches it (``r_ij < gamma_K h_i``, i's kernel only)
is woken into bin ``b_i + 2`` with the smallest such b_i. This module finds those
bins (a gather along each row of the neighbour tables, which list every pair with
``r < max(S_i, S_j)``); the kicks that follow a wake-up are `bins.timestep_active`'s.
"""

from __future__ import annotations

import jax.numpy as jnp

from jaxsph.oracle.pairs import Pairs, pad_row, rowwise
from jaxsph.oracle.timeline import NEIGHBOUR_MAX_DELTA_BIN, NO_NEIGHBOUR_BIN


def wake_up_bins(pairs: Pairs, active, time_bin, h_reach):
    """Return the bin each particle is woken into, or a bin above every bin if none.

    Parameters
    ----------
    pairs : Pairs
        Pair geometry (sorted order, drifted positions).
    active : array of bool, shape (N,)
        Active particles of this step.
    time_bin : array of int, shape (N,)
        Bins after the active particles' choice (inactive: their current bin).
    h_reach : array, shape (N,)
        Kernel support radii ``gamma_K h``.

    Returns
    -------
    array of int32, shape (N,)
        ``min_i b_i + 2`` over the active neighbours i with ``r_ij < H_i``
        (`NO_NEIGHBOUR_BIN` + 2 if none); j is woken when this is below its bin.
    """
    b = pad_row(jnp.asarray(time_bin, jnp.int32), NO_NEIGHBOUR_BIN)
    act = pad_row(jnp.asarray(active), False)
    reach = pad_row(h_reach, 0.0)

    def one(g):
        near = g.other & act[g.nbr] & (g.r < reach[g.nbr])
        return jnp.min(jnp.where(near, b[g.nbr], NO_NEIGHBOUR_BIN), axis=1)

    return rowwise(pairs, one) + NEIGHBOUR_MAX_DELTA_BIN
