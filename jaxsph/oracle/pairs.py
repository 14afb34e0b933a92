"""Pair geometry over the neighbour tables, shared by the density and force loops.

The oracle sums every per-particle quantity in *gather* form along a neighbour
axis: a row of a `cells.Neighbours` table lists the neighbours of one particle,
and empty slots hold the sentinel ``N``, which reads an inert padding row
appended to every per-particle array (`gather`). `neighbour_pairs` builds the
tables for a set of search radii and the separations of every entry once
(`Pairs`); `rowwise` applies a per-row function to every level and assembles
the per-particle result. Arrays here are in the cell-sorted order of the table
(`unpermute` maps them back to the state's order).
"""

from __future__ import annotations

import dataclasses
import functools
from typing import NamedTuple

import jax
import jax.numpy as jnp

from jaxsph.oracle import cells, iact
from jaxsph.oracle.state import Params


class PairGeometry(NamedTuple):
    """Cached pair geometry of one level's neighbour table (sorted order).

    Attributes
    ----------
    rows : array of int32, shape (R,)
        Sorted index of each row's particle (N on padding rows).
    row_ok : array of bool, shape (R,)
        ``rows < N``.
    nbr : array of int32, shape (R, K)
        Neighbour indices, sentinel N.
    valid : array of bool, shape (R, K)
        ``nbr < N``.
    other : array of bool, shape (R, K)
        ``valid`` and ``j != i``.
    dx : array, shape (R, K, dim)
        ``x_i - x_j`` (minimum image) on the active axes (`iact`: the
        others are 0); arbitrary in empty slots.
    r, inv_r : array, shape (R, K)
        Distance and inverse distance (0 at r = 0).
    """

    rows: jax.Array
    row_ok: jax.Array
    nbr: jax.Array
    valid: jax.Array
    other: jax.Array
    dx: jax.Array
    r: jax.Array
    inv_r: jax.Array


@functools.partial(jax.tree_util.register_dataclass, data_fields=("rows", "nbr"),
                   meta_fields=("chunks",))
@dataclasses.dataclass(frozen=True)
class PairRows:
    """A level whose pair geometry is not held (`row_chunks` > 1): its table only.

    `rowwise` computes the geometry (`PairGeometry`) chunk by chunk of rows.

    Attributes
    ----------
    rows : array of int32, shape (R,)
        As `PairGeometry.rows`.
    nbr : array of int32, shape (R, K)
        As `PairGeometry.nbr`.
    chunks : int
        Number of row chunks (static: a pytree aux field).
    """

    rows: jax.Array
    nbr: jax.Array
    chunks: int


class Pairs(NamedTuple):
    """Pair geometry of every level plus the map back to particles.

    Attributes
    ----------
    groups : tuple of PairGeometry or PairRows
        One per grid level: the geometry, or for a level of more than
        ``row_chunk_pairs`` pairs only its table (`rowwise` then works in chunks).
    index : array of int32, shape (N,)
        Row of sorted particle p in the concatenated groups (`cells.assemble`).
    x : array, shape (N, dim)
        Positions (sorted order, active axes), for the geometry of `PairRows`.
    box : array, shape (3,)
        Box sides.
    """

    groups: tuple
    index: jax.Array
    x: jax.Array
    box: jax.Array


def pad_row(a, value=0.0):
    """Append one padding row (the sentinel target) to a per-particle array."""
    pad = jnp.full((1,) + a.shape[1:], value, dtype=a.dtype)
    return jnp.concatenate([a, pad], axis=0)


def gather(a, idx, value=0.0):
    """``a[idx]`` with the sentinel index N reading an inert padding row of ``value``."""
    return pad_row(a, value)[idx]


def geometry(x, rows, nbr, box) -> PairGeometry:
    """Separations and distances of the table entries ``nbr`` of ``rows``.

    Parameters
    ----------
    x : array, shape (N, dim)
        Positions (sorted order) on the active axes (`iact`).
    rows : array of int32, shape (R,)
        Row particles (sentinel N on padding rows).
    nbr : array of int32, shape (R, K)
        Neighbour indices (sentinel N).
    box : array, shape (3,)
        Box sides.

    Returns
    -------
    PairGeometry
        Differentiable in ``x``.
    """
    n = x.shape[0]
    valid = nbr < n
    other = valid & (nbr != rows[:, None])
    dx = cells.minimum_image(gather(x, rows)[:, None, :] - gather(x, nbr), box, x.shape[1])
    r, inv_r = iact.safe_norm(dx)
    return PairGeometry(rows=rows, row_ok=rows < n, nbr=nbr, valid=valid, other=other, dx=dx,
                        r=r, inv_r=inv_r)


def pair_geometry(x, nb: cells.Neighbours, box, dim: int, row_chunk_pairs: int) -> Pairs:
    """Separations and distances of every table entry (of small levels; see `Pairs`).

    Parameters
    ----------
    x : array, shape (N, 3)
        Positions (sorted order).
    nb : cells.Neighbours
        Neighbour tables.
    box : array, shape (3,)
        Box sides.
    dim : int
        Number of active axes.
    row_chunk_pairs : int
        A level of more pairs than this keeps only its table (`PairRows`) and is
        applied in row chunks (`row_chunks`); pass `cells.CellGrid.row_chunk_pairs`.

    Returns
    -------
    Pairs
        Differentiable in ``x``.
    """
    x = x[:, :dim]
    box = jnp.asarray(box, x.dtype)
    groups = []
    for g in nb.groups:
        chunks = row_chunks(*g.nbr.shape, row_chunk_pairs)
        groups.append(geometry(x, g.rows, g.nbr, box) if chunks == 1
                      else PairRows(rows=g.rows, nbr=g.nbr, chunks=chunks))
    return Pairs(groups=tuple(groups), index=nb.index, x=x, box=box)


def brute_pairs(x, box, dim: int) -> Pairs:
    """Every pair (i, j), one group: the O(N²) twin of `pair_geometry` (tests)."""
    n = x.shape[0]
    nbr = jnp.broadcast_to(jnp.arange(n, dtype=jnp.int32), (n, n))
    rows = jnp.arange(n, dtype=jnp.int32)
    x = x[:, :dim]
    box = jnp.asarray(box, x.dtype)
    return Pairs(groups=(geometry(x, rows, nbr, box),), index=rows, x=x, box=box)


def row_chunks(n_rows: int, k: int, row_chunk_pairs: int) -> int:
    """Return how many row chunks `rowwise` splits an (n_rows, k) table into (static).

    The fewest chunks of at most ``row_chunk_pairs`` pairs each; 1 for a table
    of at most that size.
    """
    return max(1, -(-n_rows * k // int(row_chunk_pairs)))


def _apply_rows(g, fn, pairs: Pairs):
    """``fn(g)`` for a `PairGeometry`; for `PairRows`, in row chunks under ``jax.checkpoint``.

    Rows are independent (each sums over its own neighbours), so the chunks
    give the same values as one call. Each chunk computes its own geometry, so
    no (R, K) float array of the level is ever held whole; in reverse mode each
    chunk is rematerialised, and the backward pass holds one chunk's pair terms
    (about 210 (rows, K) float arrays in a step), at the price of one more
    evaluation of the pair terms. Without derivatives the checkpoint is inert.
    The last chunk is filled with inert padding rows (sentinel N), whose
    results are dropped.
    """
    if isinstance(g, PairGeometry):
        return fn(g)
    n_rows, k = g.nbr.shape
    chunks = g.chunks
    size = -(-n_rows // chunks)
    n = pairs.x.shape[0]
    rows = jnp.pad(g.rows, (0, chunks * size - n_rows), constant_values=n)
    nbr = jnp.pad(g.nbr, [(0, chunks * size - n_rows), (0, 0)], constant_values=n)

    def chunk(c):
        return fn(geometry(pairs.x, c[0], c[1], pairs.box))

    out = jax.lax.map(jax.checkpoint(chunk, prevent_cse=False),
                      (rows.reshape(chunks, size), nbr.reshape(chunks, size, k)))
    return jax.tree_util.tree_map(lambda a: a.reshape((chunks * size,) + a.shape[2:])[:n_rows],
                                  out)


def rowwise(pairs: Pairs, fn):
    """Apply ``fn(group) -> pytree of (R, ...) arrays`` per level; assemble per particle.

    ``fn`` must treat rows independently: a large level is applied in row
    chunks (`PairRows`, `row_chunks`).
    """
    outs = [_apply_rows(g, fn, pairs) for g in pairs.groups]
    return jax.tree_util.tree_map(lambda *parts: cells.assemble(parts, pairs.index), *outs)


def neighbour_pairs(x, h_search, params: Params, grid: cells.CellGrid):
    """Neighbour tables for search radii from ``h_search``, and their pair geometry.

    Parameters
    ----------
    x : array, shape (N, 3)
        Positions (the state's order).
    h_search : array, shape (N,)
        Smoothing lengths the search radii are based on (`cells.search_radius`);
        no derivative flows through them.
    params : Params
        ``dim``, ``kernel``, ``box``.
    grid : cells.CellGrid
        Static capacities.

    Returns
    -------
    nb : cells.Neighbours
        The tables (cell-sorted order ``nb.order``).
    pairs : Pairs
        Their pair geometry, differentiable in ``x``.
    s : array, shape (N,)
        The search radii (the state's order).
    """
    dim = params.dim
    box = jnp.asarray(params.box, jnp.float64)
    s = cells.search_radius(jax.lax.stop_gradient(h_search), dim, params.kernel,
                            grid.search_margin)
    nb = cells.build(x, s, box, grid, dim)
    pairs = pair_geometry(x[nb.order], nb, box, dim, grid.row_chunk_pairs)
    return nb, pairs, s


def unpermute(a, order):
    """Back from sorted to the state's order: ``out[order[p]] = a[p]``."""
    inv = jnp.zeros_like(order).at[order].set(jnp.arange(order.shape[0], dtype=order.dtype))
    return a[inv]
