"""Neighbour search: nested periodic cell grids and dense per-level neighbour tables.

The oracle sums every per-particle quantity in *gather* form along a neighbour axis
(as JAX-MD's dense ``neighbor_list``): a row lists the neighbours of one particle; empty slots
hold the sentinel ``N``, which points to an inert padding row appended to every
per-particle array. No scatter-adds.

What a row holds
    Each particle has a *search radius* ``S_i = search_margin · gamma_K · h_i``
    computed from the h the step starts its h solve with (the predicted h). The
    row of ``i`` lists every ``j`` (``i`` itself included) with
    ``r_ij < max(S_i, S_j)`` (minimum image; a relative 1e-9 of slack on r²).
    While every smoothing length the h solve tries has ``gamma_K h_i <= S_i``
    the rows hold all pairs the density loop (``r < H_i``) and the force loop
    (``r < max(H_i, H_j)``) need; otherwise the h solve records
    ``ErrorCode.H_EXCEEDS_SEARCH_RADIUS`` and the table is rebuilt. Entries beyond
    the physical supports are harmless: the loops mask pairs by the exact supports.

Levels (variable h)
    Smoothing lengths may differ by 10x and more (Sedov). One grid sized by the
    largest S would put thousands of particles in a cell, so the search uses
    ``L`` nested grids: grid ``l`` has ``n_top · 2^(L-1-l)`` cells per active
    axis, cell sides doubling from level to level, and particle ``i`` lives on
    the finest level whose cell side is ``>= S_i``. Particles of level ``l``
    find their neighbours of levels ``<= l`` in the 3^d stencil of grid ``l``
    (holding every particle of level ``<= l``: "cumulative" cells), and those of
    each coarser level ``l' > l`` in the stencil of grid ``l'`` around the cell
    containing theirs (holding only level-``l'`` particles: "own" cells). Every
    pair with ``r < max(S_i, S_j)`` is found exactly once. With uniform h there
    is one level and this is the plain cell list. Small problems get one level
    too: the host keeps the fewest levels whose build tests at most
    `CellGrid.level_pairs` candidate pairs (`jaxsph.capacities.build_pairs`), since every level is
    more program to compile and a fixed cost per step.

Layout (inside ``jit``, static shapes)
    Particles are sorted by (level, cell), so each level's particles are
    contiguous; the step works in this sorted order and permutes back at the end.
    Level ``l`` has its own table of ``rows`` rows by ``max_neighbours`` columns
    (`Group`); rows past the level's particle count are padding. Per level, home
    cells (in row blocks of bounded size) are processed in chunks (`lax.map`):
    the candidate mask of each row is packed into 64-bit words, and a prefix sum
    of population counts plus a bit-select picks the first K hits in candidate
    order. Stencils are deduplicated on axes with fewer than 3 cells (such an
    axis is searched whole); periodic images come from per-cell shifts, plus a
    per-pair minimum image on those axes.

Capacities (`CellGrid`, static: changing one recompiles) are measured on the host
by `jaxsph.capacities.allocate` (x 1.25, rounded up to buckets ``{4, 5, 6, 7} · 2^k``). Overflows
set CELL_OVERFLOW (cell or level capacity) or NEIGHBOUR_OVERFLOW (a row), a
search radius larger than a cell H_EXCEEDS_SEARCH_RADIUS; the host drivers
reallocate and redo. A neighbour is never dropped silently.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax.ad_checkpoint import checkpoint_name

from jaxsph.oracle import kernels
from jaxsph.oracle.bitselect import pack_bits, select_bits
from jaxsph.oracle.grid import (  # noqa: F401  (the grid's shape types, used as cells.*)
    CHUNK_PAIRS,
    GRID_MARGIN,
    LEVEL_PAIRS,
    MAX_LEVELS,
    ROW_CHUNK_PAIRS,
    SEARCH_MARGIN,
    CellGrid,
    Level,
)
from jaxsph.oracle.state import ErrorCode

#: Relative slack on the squared search radius: a pair within 1e-9 of the edge is
#: kept, so rounding in shifted positions can never drop a needed pair.
SEARCH_SLACK = 1e-9
#: `jax.ad_checkpoint.checkpoint_name` of the tables `build` returns (order,
#: groups, index, error): what a rematerialised step keeps of its neighbour search.
TABLES_NAME = "neighbour_tables"
class Group(NamedTuple):
    """The neighbour table of one level (cell-sorted particle indices).

    Attributes
    ----------
    rows : array of int32, shape (R,)
        Sorted index of each row's particle; N on padding rows.
    nbr : array of int32, shape (R, K)
        Sorted-space neighbour indices (self included), N in empty slots.
    count : array of int32, shape (R,)
        True neighbour count per row (more than K: the row overflowed).
    """

    rows: jax.Array
    nbr: jax.Array
    count: jax.Array


class Neighbours(NamedTuple):
    """Neighbour tables of all levels, in cell-sorted order.

    Attributes
    ----------
    order : array of int32, shape (N,)
        Sorted position p holds original particle ``order[p]``.
    groups : tuple of Group
        One table per level.
    index : array of int32, shape (N,)
        Where sorted particle p's row sits in the concatenation of the groups' rows.
    error : int32 scalar
        `ErrorCode` bits (CELL_OVERFLOW, NEIGHBOUR_OVERFLOW, H_EXCEEDS_SEARCH_RADIUS).
    level_count : array of int32, shape (L,)
        Particles per level.
    max_home : array of int32, shape (L,)
        Largest own-level occupancy of a cell, per level.
    max_cum : array of int32, shape (L,)
        Largest cumulative occupancy of a cell, per level.
    max_count : array of int32, shape (L,)
        Largest neighbour count of a row, per level.
    """

    order: jax.Array
    groups: tuple
    index: jax.Array
    error: jax.Array
    level_count: jax.Array
    max_home: jax.Array
    max_cum: jax.Array
    max_count: jax.Array


def assemble(parts, index):
    """Per-particle array (sorted order) from per-group row arrays.

    Parameters
    ----------
    parts : sequence of array, shapes (R_l, ...)
        One array per level, rows as in `Group.rows`.
    index : array of int32, shape (N,)
        `Neighbours.index`.

    Returns
    -------
    array, shape (N, ...)
        ``concatenate(parts)[index]``.
    """
    if len(parts) == 1 and parts[0].shape[0] == index.shape[0]:
        return parts[0]
    return jnp.concatenate(parts, axis=0)[index]


def minimum_image(dx, box, dim: int):
    """Shift separations into ``[-L_k/2, L_k/2]`` on the active axes (conventions.md).

    Parameters
    ----------
    dx : array, shape (..., c)
        Separations ``x_i - x_j`` of positions in ``[0, L)``: all 3 components
        or the first c >= dim.
    box : array, shape (3,)
        Box sides.
    dim : int
        Number of active axes; the others are left unchanged (they are 0).

    Returns
    -------
    array, shape (..., c)
        ``dx - L round(dx / L)`` per active axis.
    """
    box = jnp.asarray(box, dtype=dx.dtype)
    comps = []
    for k in range(dx.shape[-1]):
        d = dx[..., k]
        if k < dim:
            d = d - box[k] * jnp.round(d / box[k])
        comps.append(d)
    return jnp.stack(comps, axis=-1)


def search_radius(h, dim: int, kernel: str, margin: float):
    """Search radius ``S = margin · gamma_K · h``.

    Parameters
    ----------
    h : array, shape (N,)
        Smoothing lengths the h solve starts from.
    dim : int
        Number of dimensions.
    kernel : str
        Kernel name.
    margin : float
        `CellGrid.search_margin`.

    Returns
    -------
    array, shape (N,)
        S_i.
    """
    return margin * kernels.kernel_gamma(dim, kernel) * h


def _cell_coords(x, box, ncell, dim):
    """Integer cell coordinates, shape (N, 3) int32 (0 on inactive axes)."""
    x = jax.lax.stop_gradient(x)
    box = jax.lax.stop_gradient(jnp.asarray(box, dtype=x.dtype))
    cols = []
    for k in range(3):
        n = ncell[k]
        if k < dim and n > 1:
            c = jnp.floor(x[:, k] * (n / box[k])).astype(jnp.int32)
            cols.append(jnp.clip(c, 0, n - 1))
        else:
            cols.append(jnp.zeros(x.shape[0], jnp.int32))
    return jnp.stack(cols, axis=-1)


def _flat(coords, ncell):
    return (coords[..., 0] * ncell[1] + coords[..., 1]) * ncell[2] + coords[..., 2]


def stencil_offsets(ncell, dim):
    """Deduplicated stencil offsets, numpy (S, 3) int."""
    per_axis = []
    for k in range(3):
        n = ncell[k]
        if k >= dim or n == 1:
            per_axis.append([0])
        elif n == 2:
            per_axis.append([0, 1])
        else:
            per_axis.append([-1, 0, 1])
    grid = np.meshgrid(*per_axis, indexing="ij")
    return np.stack([g.reshape(-1) for g in grid], axis=-1)


def cell_side(ncell, box, dim: int):
    """Return the cell side that bounds a search radius on a grid of ``ncell`` cells.

    The one rule of the neighbour search: a search radius fits a grid when it is
    at most the smallest cell side over the active axes with 3 cells or more; an
    axis of fewer cells is searched whole, so it sets no bound (inf where no axis
    has 3 cells). Used by the build (traced), the host's capacities and the
    driver's repair decision.

    Parameters
    ----------
    ncell : tuple of int
        Cells per axis.
    box : array_like, shape (3,)
        Box sides.
    dim : int
        Number of active axes.

    Returns
    -------
    float scalar array
        The bounding side.
    """
    if not isinstance(box, jax.core.Tracer):     # on the host: numpy, nothing to compile
        box = np.asarray(box, np.float64)
        side = np.float64(np.inf)
        for k in range(dim):
            if ncell[k] >= 3:
                side = np.minimum(side, box[k] / ncell[k])
        return side
    box = jnp.asarray(box)
    side = jnp.asarray(jnp.inf, box.dtype)
    for k in range(dim):
        if ncell[k] >= 3:
            side = jnp.minimum(side, box[k] / ncell[k])
    return side


def _level_sides(box, grid: CellGrid, dim: int):
    """`cell_side` of every level."""
    return [cell_side(lv.ncell, box, dim) for lv in grid.levels]


def _blocks(starts, occupancy, cap, fill, values=None):
    """(n_cells, cap) table of ``values[start + slot]`` (or ``start + slot``), ``fill`` if empty."""
    slot = jnp.arange(cap, dtype=jnp.int32)
    idx = starts[:, None] + slot
    ok = slot < occupancy[:, None]
    if values is not None:
        idx = values[jnp.minimum(idx, values.shape[0] - 1)]
    return jnp.where(ok, idx, fill)


def build(x, s, box, grid: CellGrid, dim: int) -> Neighbours:
    """Build the per-level neighbour tables at fixed capacity (jit-compatible).

    In four steps: sort the particles by (level, cell) (`_sort_by_cell`), cut
    the sorted list into each level's own-cell and cumulative-cell blocks
    (`_cell_blocks`), search each level's stencils for its rows' neighbours
    (`_level_table`), then map sorted particles to their rows and set the
    overflow bits (`_overflow_error`).

    Parameters
    ----------
    x : array, shape (N, 3)
        Positions in ``[0, L)`` on the active axes.
    s : array, shape (N,)
        Search radii S_i (`search_radius`); gradients are stopped.
    box : array, shape (3,)
        Box sides.
    grid : CellGrid
        Static capacities.
    dim : int
        Number of active axes.

    Returns
    -------
    Neighbours
        Tables in cell-sorted order; see the module docstring.
    """
    x = jax.lax.stop_gradient(x)
    s = jax.lax.stop_gradient(s)
    box = jax.lax.stop_gradient(jnp.asarray(box, dtype=x.dtype))
    n = x.shape[0]
    levels = grid.levels
    srt = _sort_by_cell(x, s, box, grid, dim)
    blocks = _cell_blocks(srt, levels, n)
    xp = jnp.concatenate([srt.x, jnp.zeros((1, 3), x.dtype)])
    sp = jnp.concatenate([srt.s, jnp.zeros((1,), x.dtype)])
    groups, max_count = [], []
    for lvl in range(len(levels)):
        group = _level_table(lvl, grid, dim, srt, blocks, xp, sp, box, n)
        groups.append(group)
        max_count.append(jnp.max(group.count) if levels[lvl].rows
                         else jnp.asarray(0, jnp.int32))

    row_base = np.concatenate([[0], np.cumsum([lv.rows for lv in levels])[:-1]]).astype(np.int32)
    pidx = jnp.arange(n, dtype=jnp.int32)
    index = jnp.asarray(row_base)[srt.level] + (pidx - srt.off[srt.level])
    index = jnp.clip(index, 0, grid.total_rows - 1)

    max_home = jnp.stack([jnp.max(o) for o in blocks.home_occ])
    max_cum = jnp.stack([jnp.max(o) for o in blocks.cum_occ])
    max_count = jnp.stack(max_count).astype(jnp.int32)
    err = _overflow_error(levels, srt, max_home, max_cum, max_count)
    # Named for checkpoint policies (`gradients.step_policy` keeps these integers).
    order, groups, index, err = checkpoint_name(
        (srt.order, tuple(groups), index.astype(jnp.int32), jnp.asarray(err, jnp.int32)),
        TABLES_NAME)
    return Neighbours(order=order, groups=groups, index=index,
                      error=err, level_count=srt.level_count,
                      max_home=max_home.astype(jnp.int32), max_cum=max_cum.astype(jnp.int32),
                      max_count=max_count)


class _Sorted(NamedTuple):
    """Particles sorted by (level, cell), as `_sort_by_cell` returns them."""

    order: jax.Array        # (N,) original index of sorted particle p
    key: jax.Array          # (N,) sorted keys, level * big + own cell
    level: jax.Array        # (N,) level of each sorted particle
    x: jax.Array            # (N, 3) sorted positions
    s: jax.Array            # (N,) sorted search radii
    cids: list              # per level: (N,) cell of each sorted particle on that grid
    off: jax.Array          # (L + 1,) first sorted index of each level
    level_count: jax.Array  # (L,) particles per level
    sides: list             # per level: the cell side limiting its search radius
    big: int                # key stride between levels (more than any level's cells)


def _sort_by_cell(x, s, box, grid: CellGrid, dim: int) -> _Sorted:
    """Level of each particle (the finest whose cell side is >= S_i); sort by (level, cell)."""
    n = x.shape[0]
    levels = grid.levels
    n_lev = len(levels)
    big = levels[0].n_cells + 1
    sides = _level_sides(box, grid, dim)
    level = jnp.zeros(n, jnp.int32)
    for side in sides[:-1]:
        level = level + (s > side).astype(jnp.int32)
    coords = [_cell_coords(x, box, lv.ncell, dim) for lv in levels]
    cids = [_flat(c, lv.ncell) for c, lv in zip(coords, levels, strict=True)]
    own = cids[0]
    for lvl in range(1, n_lev):
        own = jnp.where(level == lvl, cids[lvl], own)
    key = level * big + own
    order = jnp.argsort(key, stable=True).astype(jnp.int32)
    key_s = key[order]
    off = jnp.searchsorted(key_s, jnp.arange(n_lev + 1, dtype=key_s.dtype) * big).astype(jnp.int32)
    return _Sorted(order=order, key=key_s, level=level[order], x=x[order], s=s[order],
                   cids=[c[order] for c in cids], off=off, level_count=off[1:] - off[:-1],
                   sides=sides, big=big)


class _Blocks(NamedTuple):
    """Per level: own-cell (home) blocks and cumulative blocks of sorted indices."""

    home_start: list   # (n_cells,) first sorted index of each home cell
    home_occ: list     # (n_cells,) particles of the level in each cell
    home: list         # (n_cells, home_capacity) sorted indices, N in empty slots
    cum: list          # (n_cells, cum_capacity) sorted indices of levels <= l
    cum_occ: list      # (n_cells,) particles of levels <= l in each cell


def _cell_blocks(srt: _Sorted, levels, n: int) -> _Blocks:
    """Cut the sorted particles into each level's home and cumulative cell blocks."""
    out = _Blocks([], [], [], [], [])
    for lvl, lv in enumerate(levels):
        q = lvl * srt.big + jnp.arange(lv.n_cells + 1, dtype=srt.key.dtype)
        st = jnp.searchsorted(srt.key, q).astype(jnp.int32)
        occ = st[1:] - st[:-1]
        out.home_start.append(st[:-1])
        out.home_occ.append(occ)
        out.home.append(_blocks(st[:-1], occ, lv.home_capacity, n))
        if lvl == 0:
            out.cum.append(_blocks(st[:-1], occ, lv.cum_capacity, n))
            out.cum_occ.append(occ)
        else:
            kc = jnp.where(srt.level <= lvl, srt.cids[lvl], lv.n_cells)
            perm = jnp.argsort(kc, stable=True).astype(jnp.int32)
            cst = jnp.searchsorted(kc[perm], jnp.arange(lv.n_cells + 1, dtype=kc.dtype))
            cst = cst.astype(jnp.int32)
            cocc = cst[1:] - cst[:-1]
            out.cum.append(_blocks(cst[:-1], cocc, lv.cum_capacity, n, values=perm))
            out.cum_occ.append(cocc)
    return out


def _level_table(lvl: int, grid: CellGrid, dim: int, srt: _Sorted, blocks: _Blocks, xp, sp,
                 box, n: int) -> Group:
    """Build the neighbour table of level ``lvl``: its rows' hits among the candidates.

    Candidates are the cumulative cells of the level's own grid and the own
    cells of each coarser grid, in their 3^d stencils (deduplicated on axes of
    fewer than 3 cells, which then take a per-pair minimum image). Home cells
    are split into units of ``rpu`` rows and processed in batches (`lax.map`)
    of at most ``grid.chunk_pairs`` candidate pairs; in each, the hit mask of a
    row is packed into 64-bit words and the first K hits selected in candidate
    order (`bitselect.select_bits`).

    About 80 lines: the batch function (`one_batch`, `candidates`) closes over the
    level's static shapes and candidate sources; cut apart, each piece would take
    a dozen of them as arguments.
    """
    levels = grid.levels
    lv = levels[lvl]
    sources = [(lvl, blocks.cum[lvl])]
    sources += [(g, blocks.home[g]) for g in range(lvl + 1, len(levels))]
    offsets = [stencil_offsets(levels[g].ncell, dim) for g, _ in sources]
    n_cand = row_candidates([lv_.ncell for lv_ in levels],
                            [lv_.cum_capacity for lv_ in levels],
                            [lv_.home_capacity for lv_ in levels], lvl, dim)
    pair_image = [k < dim and any(levels[g].ncell[k] < 3 for g, _ in sources)
                  for k in range(3)]
    pad_bits = -(-n_cand // 64) * 64 - n_cand
    k_max = lv.max_neighbours
    cap = lv.home_capacity
    rpu = min(cap, max(1, grid.chunk_pairs // n_cand))     # rows per unit
    n_sub = -(-cap // rpu)
    units = lv.n_cells * n_sub
    batch = max(1, min(units, grid.chunk_pairs // (rpu * n_cand)))
    n_batches = -(-units // batch)
    blocks_l = blocks.home[lvl]
    kk = jnp.arange(k_max, dtype=jnp.int32)
    slack = 1.0 + SEARCH_SLACK

    def candidates(cc):
        """Sorted indices and shifted positions of every candidate of the cells ``cc``."""
        jbs, xjs = [], []
        for (g, blocks_g), offs in zip(sources, offsets, strict=True):
            ng = jnp.asarray(levels[g].ncell, jnp.int32)
            pc = jnp.right_shift(cc, g - lvl) if g > lvl else cc
            nb = pc[:, None, :] + jnp.asarray(offs, jnp.int32)[None]
            wraps = jnp.floor_divide(nb, ng)
            ids = _flat(nb - wraps * ng, levels[g].ncell)          # (B, S)
            jb = blocks_g[ids]                                     # (B, S, C_g)
            xj = xp[jb] + (wraps.astype(xp.dtype) * box)[:, :, None, :]
            jbs.append(jb.reshape(batch, -1))
            xjs.append(xj.reshape(batch, -1, 3))
        jb = jnp.concatenate(jbs, axis=1) if len(jbs) > 1 else jbs[0]
        xj = jnp.concatenate(xjs, axis=1) if len(xjs) > 1 else xjs[0]
        return jb, xj

    def one_batch(u0):
        u = jnp.minimum(u0 + jnp.arange(batch, dtype=jnp.int32), units - 1)
        cell = u // n_sub
        slot = (u % n_sub)[:, None] * rpu + jnp.arange(rpu, dtype=jnp.int32)
        ib = jnp.where(slot < cap, blocks_l[cell[:, None], jnp.minimum(slot, cap - 1)], n)
        cc = jnp.stack(jnp.unravel_index(cell, lv.ncell), -1).astype(jnp.int32)
        jb, xj = candidates(cc)
        xi = xp[ib]                                                # (B, rpu, 3)
        d2 = jnp.zeros((batch, rpu, n_cand), xp.dtype)
        for k in range(dim):
            d = xi[:, :, None, k] - xj[:, None, :, k]
            if pair_image[k]:
                d = d - box[k] * jnp.round(d / box[k])
            d2 = d2 + d * d
        reach = jnp.maximum(sp[ib][:, :, None], sp[jb][:, None, :])
        hit = (d2 < reach * reach * slack) & (jb[:, None, :] < n) & (ib[:, :, None] < n)
        if pad_bits:
            hit = jnp.concatenate([hit, jnp.zeros((batch, rpu, pad_bits), bool)], axis=-1)
        pos, count = select_bits(pack_bits(hit), k_max)
        pos = jnp.minimum(pos, n_cand - 1)
        ids = jnp.take_along_axis(jnp.broadcast_to(jb[:, None, :], (batch, rpu, n_cand)),
                                  pos, axis=-1)
        table = jnp.where(kk < count[..., None], ids, n).astype(jnp.int32)
        return table, count

    starts = jnp.arange(n_batches, dtype=jnp.int32) * batch
    tables, counts = jax.lax.map(one_batch, starts)
    width = n_sub * rpu
    tables = tables.reshape(n_batches * batch, rpu, k_max)[:units].reshape(
        lv.n_cells, width, k_max)
    counts = counts.reshape(n_batches * batch, rpu)[:units].reshape(lv.n_cells, width)

    r = jnp.arange(lv.rows, dtype=jnp.int32)
    p = srt.off[lvl] + r
    ok = r < srt.level_count[lvl]
    pc_ = jnp.minimum(p, n - 1)
    cell_p = srt.cids[lvl][pc_]
    slot_p = jnp.clip(pc_ - blocks.home_start[lvl][cell_p], 0, width - 1)
    nbr = jnp.where(ok[:, None], tables[cell_p, slot_p], n)
    cnt = jnp.where(ok, counts[cell_p, slot_p], 0)
    return Group(rows=jnp.where(ok, p, n), nbr=nbr, count=cnt)


def _overflow_error(levels, srt: _Sorted, max_home, max_cum, max_count):
    """CELL_OVERFLOW, NEIGHBOUR_OVERFLOW and H_EXCEEDS_SEARCH_RADIUS bits of a build."""
    caps = np.array([lv.home_capacity for lv in levels])
    cum_caps = np.array([lv.cum_capacity for lv in levels])
    rows_caps = np.array([lv.rows for lv in levels])
    k_caps = np.array([lv.max_neighbours for lv in levels])
    err = jnp.where(jnp.any(max_home > caps) | jnp.any(max_cum > cum_caps) |
                    jnp.any(srt.level_count > rows_caps), ErrorCode.CELL_OVERFLOW, 0)
    err = err | jnp.where(jnp.any(max_count > k_caps), ErrorCode.NEIGHBOUR_OVERFLOW, 0)
    return err | jnp.where(jnp.max(srt.s) > srt.sides[-1], ErrorCode.H_EXCEEDS_SEARCH_RADIUS, 0)


def row_candidates(shapes, cum_slots, home_slots, lvl: int, dim: int) -> int:
    """Return how many candidates a row of level ``lvl`` tests (host, static).

    The stencil of its own grid's cumulative cells plus the stencil of each
    coarser grid's own cells, at the given slots per cell.
    """
    return (stencil_offsets(shapes[lvl], dim).shape[0] * cum_slots[lvl]
            + sum(stencil_offsets(shapes[g], dim).shape[0] * home_slots[g]
                  for g in range(lvl + 1, len(shapes))))
