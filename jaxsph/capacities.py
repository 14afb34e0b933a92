"""Neighbour-search capacities, measured on the host (`allocate`).

The oracle's neighbour search (`jaxsph.oracle.cells`) runs at static shapes: a
`cells.CellGrid` of nested grid levels with per-cell and per-row capacities.
This module measures them on a concrete state with head-room (`allocate`:
occupancies and neighbour counts x `CAPACITY_FACTOR`, rounded up to `bucket`
sizes so that small changes do not change the shape), chooses how many levels a
spread of h needs (`build_pairs`: the fewest whose build tests at most
`cells.CellGrid.level_pairs` candidate pairs), and, after a failed call, grows
what overflowed while keeping shapes that still hold, so a long run recompiles
a few times at most. `jaxsph.driver` calls it.
"""

from __future__ import annotations

import dataclasses
import math

import jax
import numpy as np

from jaxsph.compilation import sized_jit
from jaxsph.oracle import kernels
from jaxsph.oracle.cells import SEARCH_SLACK, build, cell_side, row_candidates, stencil_offsets
from jaxsph.oracle.grid import (
    CHUNK_PAIRS,
    GRID_MARGIN,
    LEVEL_PAIRS,
    MAX_LEVELS,
    ROW_CHUNK_PAIRS,
    SEARCH_MARGIN,
    CellGrid,
    Level,
)

#: Capacity head-room over the measured occupancies and neighbour counts.
CAPACITY_FACTOR = 1.25
#: When a reallocation must make the cells larger (h grew past them), they are sized
#: for GRID_GROWTH times the largest search radius, so that a run whose h keeps
#: growing (a blast's centre) reshapes its grid, and recompiles, a few times only.
#: Cheap: the levels below are still powers of two finer, and each particle still
#: sits on the finest level that holds its search radius. 2 rather than 1.3: the
#: CI-size ``sedov_1d`` run (one level, its cells coarsening from 405 to 13 as the
#: centre's h grows) allocates 8 grids instead of 12, and so compiles 4 chunk
#: programs fewer (``benchmarks/RESULTS.md``, issue 18).
GRID_GROWTH = 2.0
#: A reallocation keeps the previous level shapes while they still hold every search
#: radius and their finest cells are at most this factor (per axis) larger than the
#: shapes measured afresh would be.
GRID_KEEP = 1.5


def bucket(n: int) -> int:
    """Round ``n`` up to the next capacity bucket ``{4, 5, 6, 7} · 2^k`` (at least 4).

    Parameters
    ----------
    n : int
        Required capacity.

    Returns
    -------
    int
        The smallest bucket >= n; consecutive buckets differ by at most 25 %.
    """
    n = max(int(n), 4)
    e = max(n.bit_length() - 3, 0)
    m = -(-n // (1 << e))
    return m << e


_build_jit = sized_jit(build, static_argnames=("grid", "dim"))


def grid_shape(s_max: float, box, dim: int, grid_margin: float = GRID_MARGIN,
               max_cells: int | None = None) -> tuple[int, int, int]:
    """Cells per axis of a grid whose cells hold a search radius (host side).

    Parameters
    ----------
    s_max : float
        Largest search radius the grid must hold.
    box : array_like, shape (3,)
        Box sides.
    dim : int
        Number of active axes.
    grid_margin : float
        Cell side >= grid_margin · s_max, so h may grow before a reallocation.
    max_cells : int, optional
        Most cells in all: a box far larger than the search radii (sides of
        1e308, say) gets coarser cells along its longest axes instead of an
        unbounded count. A grid of ordinary cases holds fewer cells than
        particles and never reaches the bound `_level_shapes` passes (4 N + 64).

    Returns
    -------
    tuple of int
        ``max(1, floor(L_k / (grid_margin s_max)))`` on the active axes (the
        longest halved while the total exceeds ``max_cells``), 1 elsewhere.
    """
    box = np.asarray(box, dtype=float)
    side = grid_margin * float(s_max)
    out = []
    for k in range(3):
        if k < dim and side > 0:
            with np.errstate(over="ignore"):      # a huge box: inf cells, bounded below
                count = box[k] / side
            out.append(max(1, int(math.floor(min(count, max_cells or 2**62)))))
        else:
            out.append(1)
    while max_cells is not None and math.prod(out) > max_cells:
        k = out.index(max(out))
        out[k] = max(1, out[k] // 2)
    return tuple(out)


def _level_shapes(x, s, box, dim, grid_margin, s_max, max_levels, level_pairs):
    """Host: nested grid shapes (finest first) for search radii s.

    The coarsest cells hold ``grid_margin · s_max``; below them come as many
    levels as the spread of ``s`` fills (at most ``max_levels``, and no finer than
    about 4 cells per particle), less the finest ones where fewer levels already
    keep the build within ``level_pairs`` candidate pairs (`build_pairs`).
    """
    top = grid_shape(s_max, box, dim, grid_margin, max_cells=4 * s.shape[0] + 64)
    sides = [box[k] / top[k] for k in range(dim)]
    n_lev = 1
    s_min = float(np.min(s))
    if sides and s_min > 0:
        ratio = min(sides) / (grid_margin * s_min)
        n_lev = int(np.clip(math.floor(math.log2(max(ratio, 1.0))) + 1, 1, max_levels))
    n_part = s.shape[0]
    while n_lev > 1:
        finest = [top[k] << (n_lev - 1) if k < dim else 1 for k in range(3)]
        if np.prod(finest) <= 4 * n_part + 64:
            break
        n_lev -= 1
    shapes = []
    for lvl in range(n_lev):
        shapes.append(tuple(top[k] << (n_lev - 1 - lvl) if k < dim else 1 for k in range(3)))
    for fewer in range(1, n_lev):
        if build_pairs(x, s, box, dim, shapes[-fewer:]) <= level_pairs:
            return shapes[-fewer:]
    return shapes


def build_pairs(x, s, box, dim, shapes) -> int:
    """Host: candidate pairs `build` tests on these level shapes (finest first).

    Per level: cells x own-cell slots (the rows it searches for) x candidates per
    row (stencil cells x cumulative slots on its own grid, plus stencil cells x
    own slots on each coarser one), slots at the measured largest occupancies.

    Parameters
    ----------
    x : ndarray, shape (N, 3)
        Positions.
    s : ndarray, shape (N,)
        Search radii.
    box : ndarray, shape (3,)
        Box sides.
    dim : int
        Number of active axes.
    shapes : list of tuple of int
        Cells per axis of each level, finest first.

    Returns
    -------
    int
        The estimate (before the capacity head-room).
    """
    _, homes, cums = _occupancies(x, s, box, dim, shapes)
    return sum(int(np.prod(shape)) * homes[lvl] * row_candidates(shapes, cums, homes, lvl, dim)
               for lvl, shape in enumerate(shapes))


def _occupancies(x, s, box, dim, shapes):
    """Host: per-level particle counts, own-cell and cumulative-cell occupancies."""
    sides = [float(cell_side(shape, box, dim)) for shape in shapes]
    level = np.zeros(x.shape[0], int)
    for side in sides[:-1]:
        level += s > side
    counts, homes, cums = [], [], []
    for lvl, shape in enumerate(shapes):
        coords = np.zeros((x.shape[0], 3), int)
        for k in range(dim):
            if shape[k] > 1:
                coords[:, k] = np.clip(np.floor(x[:, k] * (shape[k] / box[k])), 0, shape[k] - 1)
        cid = (coords[:, 0] * shape[1] + coords[:, 1]) * shape[2] + coords[:, 2]
        counts.append(int((level == lvl).sum()))
        own = cid[level == lvl]
        homes.append(int(np.bincount(own).max()) if own.size else 0)
        cum = cid[level <= lvl]
        cums.append(int(np.bincount(cum).max()) if cum.size else 0)
    return counts, homes, cums


def allocate(x, h, box, dim: int, kernel: str, *, search_margin: float = SEARCH_MARGIN,
             grid_margin: float | None = None, capacity_factor: float = CAPACITY_FACTOR,
             chunk_pairs: int = CHUNK_PAIRS, previous: CellGrid | None = None,
             min_search_radius: float = 0.0, max_levels: int | None = None,
             level_pairs: int | None = None, refine: bool = True) -> CellGrid:
    """Measure capacities on the host and return a `CellGrid` (not jit-compatible).

    Parameters
    ----------
    x : array_like, shape (N, 3)
        Positions.
    h : array_like, shape (N,)
        Smoothing lengths the search radius is based on.
    box : array_like, shape (3,)
        Box sides.
    dim : int
        Number of active axes.
    kernel : str
        Kernel name (for gamma_K).
    search_margin : float
        Search radius in units of gamma_K h.
    grid_margin : float, optional
        Cell sides in units of the search radii they must hold (default: the
        previous grid's, else `GRID_MARGIN`).
    capacity_factor : float
        Head-room multiplying measured occupancies and neighbour counts.
    chunk_pairs : int
        Candidate pairs per build chunk.
    previous : CellGrid, optional
        A grid that overflowed. Its level shapes are kept while they hold every
        search radius and are not much coarser than needed (`GRID_KEEP`); when
        the cells must grow, they grow for `GRID_GROWTH` times the largest radius.
        Where the shapes are kept, no capacity shrinks below its old value; its
        ``row_chunk_pairs`` is kept.
    min_search_radius : float
        Size the coarsest cells for at least this search radius.
    max_levels : int, optional
        Most grid levels (default: the previous grid's, else `MAX_LEVELS`).
    level_pairs : int, optional
        Fewest levels whose build tests at most this many candidate pairs
        (default: the previous grid's, else `LEVEL_PAIRS`; 0: every level the
        spread of h allows).
    refine : bool
        With ``previous``: whether valid old shapes may give way to finer fresh
        ones (off when the failed call's h cannot be trusted, which the fresh
        shapes would then not hold).

    Returns
    -------
    CellGrid
        Grid shapes and bucketed capacities.
    """
    x, h, box = (np.asarray(jax.device_get(jax.lax.stop_gradient(a)), dtype=np.float64)
                 for a in (x, h, box))
    n = x.shape[0]
    if grid_margin is None:
        grid_margin = previous.grid_margin if previous is not None else GRID_MARGIN
    if max_levels is None:
        max_levels = previous.max_levels if previous is not None else MAX_LEVELS
    if level_pairs is None:
        level_pairs = previous.level_pairs if previous is not None else LEVEL_PAIRS
    s = search_margin * kernels.kernel_gamma(dim, kernel) * h
    s_max = max(float(s.max()), float(min_search_radius))
    shapes = _level_shapes(x, s, box, dim, grid_margin, s_max, max_levels, level_pairs)
    if previous is not None:
        shapes = _reallocated_shapes(previous, shapes, x, s, box, dim, grid_margin, s_max,
                                     max_levels, level_pairs, refine)
    counts, homes, cums = _occupancies(x, s, box, dim, shapes)
    f = capacity_factor
    single = len(shapes) == 1

    def rows_of(c):
        return n if single else min(n, bucket(math.ceil(f * c) + 4))

    levels = [Level(ncell=shape, rows=rows_of(c), home_capacity=bucket(math.ceil(f * hm)),
                    cum_capacity=bucket(math.ceil(f * cm)), max_neighbours=4)
              for shape, c, hm, cm in zip(shapes, counts, homes, cums, strict=True)]
    max_count = neighbour_counts(x, s, box, dim, [lv.ncell for lv in levels])
    levels = [dataclasses.replace(lv, max_neighbours=bucket(math.ceil(f * int(k))))
              for lv, k in zip(levels, max_count, strict=True)]
    if previous is not None and [lv.ncell for lv in previous.levels] == list(shapes):
        levels = [Level(ncell=lv.ncell, rows=min(n, max(lv.rows, old.rows)),
                        home_capacity=max(lv.home_capacity, old.home_capacity),
                        cum_capacity=max(lv.cum_capacity, old.cum_capacity),
                        max_neighbours=max(lv.max_neighbours, old.max_neighbours))
                  for lv, old in zip(levels, previous.levels, strict=True)]
    return CellGrid(levels=tuple(levels), search_margin=float(search_margin),
                    chunk_pairs=int(chunk_pairs), grid_margin=float(grid_margin),
                    max_levels=int(max_levels), level_pairs=int(level_pairs),
                    row_chunk_pairs=(previous.row_chunk_pairs if previous is not None
                                     else ROW_CHUNK_PAIRS))


#: Candidate pairs per block of `neighbour_counts` (bounds its memory).
COUNT_BLOCK_PAIRS = 1 << 21


def neighbour_counts(x, s, box, dim: int, shapes) -> np.ndarray:
    """Host: the largest row length `cells.build` finds on each level (numpy, no program).

    The same search as the build's (levels, cumulative and own cells, stencils,
    periodic shifts, per-pair minimum image on axes of fewer than 3 cells, the
    `cells.SEARCH_SLACK` on r²), in the same floating-point operations, counting
    each row's hits instead of selecting them: ``max_count`` of the build's
    `cells.Neighbours` on these shapes with room for every particle, without
    compiling a build for the probe.

    Parameters
    ----------
    x : ndarray, shape (N, 3)
        Positions in the box.
    s : ndarray, shape (N,)
        Search radii.
    box : ndarray, shape (3,)
        Box sides.
    dim : int
        Number of active axes.
    shapes : list of tuple of int
        Cells per axis of each level, finest first.

    Returns
    -------
    ndarray of int, shape (L,)
        Largest neighbour count (self included) of a row of each level (0 if empty).
    """
    x = np.asarray(x, np.float64)
    s = np.asarray(s, np.float64)
    box = np.asarray(box, np.float64)
    n_lev = len(shapes)
    sides = [float(cell_side(shape, box, dim)) for shape in shapes]
    level = np.zeros(x.shape[0], np.int64)
    for side in sides[:-1]:
        level += s > side
    coords = []
    for shape in shapes:
        c = np.zeros((x.shape[0], 3), np.int64)
        for k in range(3):
            if k < dim and shape[k] > 1:
                c[:, k] = np.clip(np.floor(x[:, k] * (shape[k] / box[k])), 0, shape[k] - 1)
        coords.append((c[:, 0] * shape[1] + c[:, 1]) * shape[2] + c[:, 2])

    def table(members, g):
        """(cells, occupancy) table of grid g's particle indices (-1: empty slot)."""
        cid = coords[g][members]
        order = np.argsort(cid, kind="stable")
        occ = np.bincount(cid, minlength=int(np.prod(shapes[g])))
        start = np.concatenate([[0], np.cumsum(occ)[:-1]])
        slot = np.arange(max(int(occ.max()), 1))
        idx = np.minimum(start[:, None] + slot, members.size - 1)
        return np.where(slot < occ[:, None], members[order][idx], -1), occ

    slack = 1.0 + SEARCH_SLACK
    out = np.zeros(n_lev, np.int64)
    for lvl in range(n_lev):
        rows = np.flatnonzero(level == lvl)
        if rows.size == 0:
            continue
        sources = [(lvl, np.flatnonzero(level <= lvl))]
        sources += [(g, np.flatnonzero(level == g)) for g in range(lvl + 1, n_lev)]
        image = [k < dim and any(shapes[g][k] < 3 for g, _ in sources) for k in range(3)]
        tables = [(g, table(m, g)[0]) for g, m in sources if m.size]
        home, occ = table(rows, lvl)
        cells = np.flatnonzero(occ)
        n_cand = sum(stencil_offsets(shapes[g], dim).shape[0] * t.shape[1] for g, t in tables)
        block = max(1, COUNT_BLOCK_PAIRS // (home.shape[1] * n_cand))
        for c0 in range(0, cells.size, block):
            cell = cells[c0:c0 + block]
            cc = np.stack(np.unravel_index(cell, shapes[lvl]), -1).astype(np.int64)
            jbs, xjs = [], []
            for g, tab in tables:
                ng = np.asarray(shapes[g], np.int64)
                pc = np.right_shift(cc, g - lvl) if g > lvl else cc
                nb = pc[:, None, :] + stencil_offsets(shapes[g], dim)[None]
                wraps = np.floor_divide(nb, ng)
                ids = ((nb - wraps * ng) @ np.array([ng[1] * ng[2], ng[2], 1]))
                jb = tab[ids]                                           # (B, S, C)
                xj = x[jb] + (wraps.astype(np.float64) * box)[:, :, None, :]
                jbs.append(jb.reshape(cell.size, -1))
                xjs.append(xj.reshape(cell.size, -1, 3))
            jb = np.concatenate(jbs, axis=1)
            xj = np.concatenate(xjs, axis=1)
            ib = home[cell]                                              # (B, H)
            d2 = np.zeros((cell.size, ib.shape[1], jb.shape[1]), np.float64)
            for k in range(dim):
                d = x[ib, k][:, :, None] - xj[:, None, :, k]
                if image[k]:
                    d = d - box[k] * np.round(d / box[k])
                d2 = d2 + d * d
            reach = np.maximum(s[ib][:, :, None], s[jb][:, None, :])
            hit = (d2 < reach * reach * slack) & (jb >= 0)[:, None, :]
            count = np.where(ib >= 0, hit.sum(axis=2), 0)
            out[lvl] = max(out[lvl], int(count.max()))
    return out


def _top_side(shapes, box, dim) -> float:
    """`cells.cell_side` of the coarsest level."""
    return float(cell_side(shapes[-1], box, dim))


def _reallocated_shapes(previous, fresh, x, s, box, dim, grid_margin, s_max, max_levels,
                        level_pairs, refine):
    """Level shapes for a reallocation: keep, grow with head-room, or take ``fresh``.

    Every change of shape is a new program to compile, so a long run must not
    follow its h step by step: the old shapes stay while they are valid (the
    coarsest cells hold ``s_max``) and their finest cells are within `GRID_KEEP`
    of the fresh ones; cells that must grow are sized for ``GRID_GROWTH · s_max``.
    """
    old = [tuple(lv.ncell) for lv in previous.levels]
    if old == list(fresh):
        return fresh
    if s_max <= _top_side(old, box, dim):
        if not refine or all(fresh[0][k] <= GRID_KEEP * old[0][k] for k in range(dim)):
            return old
        return fresh
    return _level_shapes(x, s, box, dim, grid_margin, s_max * GRID_GROWTH, max_levels,
                         level_pairs)


