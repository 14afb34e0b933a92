"""Neighbour search: nested periodic cell grids and dense per-level neighbour tables.

The oracle sums every per-particle quantity in *gather* form along a neighbour axis
(``jax-anchors.md`` §0.3): a row lists the neighbours of one particle; empty slots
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
    too: `allocate` keeps the fewest levels whose build tests at most
    `CellGrid.level_pairs` candidate pairs (`build_pairs`), since every level is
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
by `allocate` (x 1.25, rounded up to buckets ``{4, 5, 6, 7} · 2^k``). Overflows
set CELL_OVERFLOW (cell or level capacity) or NEIGHBOUR_OVERFLOW (a row), a
search radius larger than a cell H_EXCEEDS_SEARCH_RADIUS; the host drivers
reallocate and redo. A neighbour is never dropped silently.
"""

from __future__ import annotations

import dataclasses
import math
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax.ad_checkpoint import checkpoint_name

from jaxsph.compilation import sized_jit
from jaxsph.oracle import kernels
from jaxsph.oracle.state import ErrorCode

#: Relative slack on the squared search radius: a pair within 1e-9 of the edge is
#: kept, so rounding in shifted positions can never drop a needed pair.
SEARCH_SLACK = 1e-9
#: Default search radius in units of gamma_K h (room for h to grow in the h solve).
SEARCH_MARGIN = 1.05
#: Default cell side in units of the search radii at allocation (room for h to
#: grow over later steps before a reallocation).
GRID_MARGIN = 1.1
#: Capacity head-room over the measured occupancies and neighbour counts.
CAPACITY_FACTOR = 1.25
#: `jax.ad_checkpoint.checkpoint_name` of the tables `build` returns (order,
#: groups, index, error): what a rematerialised step keeps of its neighbour search.
TABLES_NAME = "neighbour_tables"
#: Target number of candidate pairs per chunk of home cells in the build.
CHUNK_PAIRS = 1 << 22
#: Default `CellGrid.row_chunk_pairs`: a level of more pairs (rows x K) than this has
#: its pair terms applied in row chunks of at most this many pairs
#: (`density.rowwise`). Large enough that the forward oracle holds the whole pair
#: geometry of the sizes it is validated at (the separations are then computed
#: once per table); `gradients.plan` lowers it for reverse mode.
ROW_CHUNK_PAIRS = 1 << 23
#: Most grid levels (a factor 2^(MAX_LEVELS-1) between the finest and coarsest cell).
MAX_LEVELS = 6
#: Default `CellGrid.level_pairs`: `allocate` gives a grid the fewest levels whose
#: build tests at most this many candidate pairs (cells x home slots x candidates
#: per row, `build_pairs`); only when no level count gets there does it take all
#: the levels the spread of h allows. Each level is more code to compile and a
#: fixed cost per step: a small problem (the 1D cases) runs and compiles fastest on
#: one plain cell list, while the levels pay where they cut a large search.
LEVEL_PAIRS = 1 << 22
#: When a reallocation must make the cells larger (h grew past them), they are sized
#: for GRID_GROWTH times the largest search radius, so that a run whose h keeps
#: growing (a blast's centre) reshapes its grid, and recompiles, a few times only.
#: Cheap: the levels below are still powers of two finer, and each particle still
#: sits on the finest level that holds its search radius.
GRID_GROWTH = 1.3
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


@dataclasses.dataclass(frozen=True)
class Level:
    """Static shape of one grid level.

    Attributes
    ----------
    ncell : tuple of int
        Cells per axis (1 on the inactive axes).
    rows : int
        Rows of the level's neighbour table (>= its particle count).
    home_capacity : int
        Slots per cell for the level's own particles.
    cum_capacity : int
        Slots per cell for all particles of this level or finer.
    max_neighbours : int
        Slots per row, K (self included).
    """

    ncell: tuple[int, int, int]
    rows: int
    home_capacity: int
    cum_capacity: int
    max_neighbours: int

    @property
    def n_cells(self) -> int:
        """Total number of cells."""
        return self.ncell[0] * self.ncell[1] * self.ncell[2]


@dataclasses.dataclass(frozen=True)
class CellGrid:
    """Static shape of the neighbour search (hashable; a `jax.jit` static argument).

    Attributes
    ----------
    levels : tuple of Level
        Finest first; grid ``l`` has twice the cells per active axis of ``l + 1``.
    search_margin : float
        ``S_i = search_margin · gamma_K · h_i``.
    chunk_pairs : int
        Candidate pairs per chunk of the build (bounds its memory).
    grid_margin : float
        The ``grid_margin`` the shapes were measured with (kept by reallocations).
    max_levels : int
        The ``max_levels`` the shapes were measured with (kept by reallocations).
    row_chunk_pairs : int
        Pair terms of a level of more pairs than this are applied in row chunks of
        at most this many pairs, each computing its own geometry
        (`density.pair_geometry`, `density.rowwise`): memory bounded by one chunk's
        pair arrays, at the price of recomputing the separations in each sum.
        Kept by reallocations.
    level_pairs : int
        The ``level_pairs`` the shapes were chosen with (kept by reallocations).
    """

    levels: tuple[Level, ...]
    search_margin: float = SEARCH_MARGIN
    chunk_pairs: int = CHUNK_PAIRS
    grid_margin: float = GRID_MARGIN
    max_levels: int = MAX_LEVELS
    row_chunk_pairs: int = ROW_CHUNK_PAIRS
    level_pairs: int = LEVEL_PAIRS

    @classmethod
    def single(cls, ncell, n: int, cell_capacity: int, max_neighbours: int,
               **kwargs) -> "CellGrid":
        """One level: a plain cell list for ``n`` particles."""
        level = Level(ncell=tuple(int(c) for c in ncell), rows=int(n),
                      home_capacity=int(cell_capacity), cum_capacity=int(cell_capacity),
                      max_neighbours=int(max_neighbours))
        return cls(levels=(level,), **kwargs)

    def replace(self, **changes) -> "CellGrid":
        """Return a copy with the given fields replaced."""
        return dataclasses.replace(self, **changes)

    def with_capacities(self, cell_capacity: int | None = None,
                        max_neighbours: int | None = None) -> "CellGrid":
        """Return a copy with every level's cell and/or row capacity set (tests, redo)."""
        levels = []
        for lv in self.levels:
            if cell_capacity is not None:
                lv = dataclasses.replace(lv, home_capacity=cell_capacity,
                                         cum_capacity=cell_capacity)
            if max_neighbours is not None:
                lv = dataclasses.replace(lv, max_neighbours=max_neighbours)
            levels.append(lv)
        return self.replace(levels=tuple(levels))

    @property
    def n_levels(self) -> int:
        """Number of grid levels."""
        return len(self.levels)

    @property
    def total_rows(self) -> int:
        """Rows of all levels together."""
        return sum(lv.rows for lv in self.levels)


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


def _stencil_offsets(ncell, dim):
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


def _level_sides(box, grid: CellGrid, dim: int):
    """Cell side limiting the search radius on each level (inf where no axis has >= 3 cells)."""
    sides = []
    for lv in grid.levels:
        side = jnp.asarray(jnp.inf, box.dtype)
        for k in range(dim):
            if lv.ncell[k] >= 3:
                side = jnp.minimum(side, box[k] / lv.ncell[k])
        sides.append(side)
    return sides


def _pack_bits(mask):
    """Pack a bool array (..., 64·W) into uint64 words (..., W), bit b of word w = mask[64w+b]."""
    lead = mask.shape[:-1]
    n_words = mask.shape[-1] // 64
    m = mask.reshape(lead + (n_words, 2, 32)).astype(jnp.uint32)
    halves = jnp.sum(m << jnp.arange(32, dtype=jnp.uint32), axis=-1, dtype=jnp.uint32)
    return halves[..., 0].astype(jnp.uint64) | (halves[..., 1].astype(jnp.uint64) << 32)


def _select_bits(words, k_max: int):
    """Candidate positions of the first ``k_max`` set bits of each row.

    Parameters
    ----------
    words : array of uint64, shape (..., W)
        Packed masks.
    k_max : int
        Number of output slots.

    Returns
    -------
    pos : array of int32, shape (..., k_max)
        Bit position ``64 w + b`` of the k-th set bit (undefined where k >= count).
    count : array of int32, shape (...)
        Number of set bits per row.
    """
    pop = jax.lax.population_count(words).astype(jnp.int32)
    incl = jnp.cumsum(pop, axis=-1)
    excl = incl - pop
    count = incl[..., -1]
    kk = jnp.arange(k_max, dtype=jnp.int32)
    n_words = words.shape[-1]
    if n_words <= 64:
        word_ix = jnp.sum(excl[..., None, :] <= kk[:, None], axis=-1, dtype=jnp.int32) - 1
    else:  # binary search for the last word whose exclusive prefix is <= k
        lo = jnp.zeros(words.shape[:-1] + (k_max,), jnp.int32)
        step = 1 << (n_words - 1).bit_length()
        while step:
            t = jnp.minimum(lo + step, n_words - 1)
            ok = jnp.take_along_axis(excl, t, axis=-1) <= kk
            lo = jnp.where(ok, t, lo)
            step >>= 1
        word_ix = lo
    word_ix = jnp.clip(word_ix, 0, n_words - 1)
    word = jnp.take_along_axis(words, word_ix, axis=-1)
    rank = kk - jnp.take_along_axis(excl, word_ix, axis=-1)
    bit = jnp.zeros_like(rank)
    one = jnp.uint64(1)
    for step in (32, 16, 8, 4, 2, 1):
        t = bit + step
        below = (one << t.astype(jnp.uint64)) - one
        c = jax.lax.population_count(word & below).astype(jnp.int32)
        bit = jnp.where(c <= rank, t, bit)
    return word_ix * 64 + bit, count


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
    n_lev = len(levels)
    big = levels[0].n_cells + 1

    # Level of each particle: the finest whose limiting cell side is >= S_i.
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
    level_s = level[order]
    xs = x[order]
    ss = s[order]
    cids_s = [c[order] for c in cids]
    off = jnp.searchsorted(key_s, jnp.arange(n_lev + 1, dtype=key_s.dtype) * big).astype(jnp.int32)
    level_count = off[1:] - off[:-1]

    # Own-level blocks (home cells) and cumulative blocks per level.
    home_start, home_occ, home_blocks, cum_blocks, cum_occ = [], [], [], [], []
    for lvl, lv in enumerate(levels):
        q = lvl * big + jnp.arange(lv.n_cells + 1, dtype=key_s.dtype)
        st = jnp.searchsorted(key_s, q).astype(jnp.int32)
        occ = st[1:] - st[:-1]
        home_start.append(st[:-1])
        home_occ.append(occ)
        home_blocks.append(_blocks(st[:-1], occ, lv.home_capacity, n))
        if lvl == 0:
            cum_blocks.append(_blocks(st[:-1], occ, lv.cum_capacity, n))
            cum_occ.append(occ)
        else:
            kc = jnp.where(level_s <= lvl, cids_s[lvl], lv.n_cells)
            perm = jnp.argsort(kc, stable=True).astype(jnp.int32)
            cst = jnp.searchsorted(kc[perm], jnp.arange(lv.n_cells + 1, dtype=kc.dtype))
            cst = cst.astype(jnp.int32)
            cocc = cst[1:] - cst[:-1]
            cum_blocks.append(_blocks(cst[:-1], cocc, lv.cum_capacity, n, values=perm))
            cum_occ.append(cocc)

    xp = jnp.concatenate([xs, jnp.zeros((1, 3), x.dtype)])
    sp = jnp.concatenate([ss, jnp.zeros((1,), x.dtype)])
    slack = 1.0 + SEARCH_SLACK
    kk_cache = {}

    groups, max_count = [], []
    for lvl, lv in enumerate(levels):
        # Candidate sources: cumulative cells of this level, own cells of coarser ones.
        sources = [(lvl, cum_blocks[lvl], lv.cum_capacity)]
        sources += [(g, home_blocks[g], levels[g].home_capacity) for g in range(lvl + 1, n_lev)]
        offsets = [_stencil_offsets(levels[g].ncell, dim) for g, _, _ in sources]
        n_cand = _row_candidates([lv_.ncell for lv_ in levels],
                                 [lv_.cum_capacity for lv_ in levels],
                                 [lv_.home_capacity for lv_ in levels], lvl, dim)
        pair_image = [k < dim and any(levels[g].ncell[k] < 3 for g, _, _ in sources)
                      for k in range(3)]
        n_words = -(-n_cand // 64)
        pad_bits = n_words * 64 - n_cand
        k_max = lv.max_neighbours
        cap = lv.home_capacity
        rpu = min(cap, max(1, grid.chunk_pairs // n_cand))     # rows per unit
        n_sub = -(-cap // rpu)
        units = lv.n_cells * n_sub
        batch = max(1, min(units, grid.chunk_pairs // (rpu * n_cand)))
        n_batches = -(-units // batch)
        ncell_l = jnp.asarray(lv.ncell, jnp.int32)
        blocks_l = home_blocks[lvl]
        kk = kk_cache.setdefault(k_max, jnp.arange(k_max, dtype=jnp.int32))

        def one_batch(u0, lvl=lvl, lv=lv, sources=sources, offsets=offsets, n_cand=n_cand,
                      pair_image=pair_image, pad_bits=pad_bits, k_max=k_max, cap=cap, rpu=rpu,
                      n_sub=n_sub, units=units, batch=batch, ncell_l=ncell_l,
                      blocks_l=blocks_l, kk=kk):
            u = jnp.minimum(u0 + jnp.arange(batch, dtype=jnp.int32), units - 1)
            cell = u // n_sub
            slot = (u % n_sub)[:, None] * rpu + jnp.arange(rpu, dtype=jnp.int32)
            ib = jnp.where(slot < cap, blocks_l[cell[:, None], jnp.minimum(slot, cap - 1)], n)
            cc = jnp.stack(jnp.unravel_index(cell, lv.ncell), -1).astype(jnp.int32)
            jbs, xjs = [], []
            for (g, blocks_g, _), offs in zip(sources, offsets, strict=True):
                ng = jnp.asarray(levels[g].ncell, jnp.int32)
                pc = jnp.right_shift(cc, g - lvl) if g > lvl else cc
                nb = pc[:, None, :] + jnp.asarray(offs, jnp.int32)[None]
                wraps = jnp.floor_divide(nb, ng)
                ids = _flat(nb - wraps * ng, levels[g].ncell)          # (B, S)
                jb = blocks_g[ids]                                     # (B, S, C_g)
                xj = xp[jb] + (wraps.astype(x.dtype) * box)[:, :, None, :]
                jbs.append(jb.reshape(batch, -1))
                xjs.append(xj.reshape(batch, -1, 3))
            jb = jnp.concatenate(jbs, axis=1) if len(jbs) > 1 else jbs[0]
            xj = jnp.concatenate(xjs, axis=1) if len(xjs) > 1 else xjs[0]
            xi = xp[ib]                                                # (B, rpu, 3)
            d2 = jnp.zeros((batch, rpu, n_cand), x.dtype)
            for k in range(dim):
                d = xi[:, :, None, k] - xj[:, None, :, k]
                if pair_image[k]:
                    d = d - box[k] * jnp.round(d / box[k])
                d2 = d2 + d * d
            reach = jnp.maximum(sp[ib][:, :, None], sp[jb][:, None, :])
            hit = (d2 < reach * reach * slack) & (jb[:, None, :] < n) & (ib[:, :, None] < n)
            if pad_bits:
                hit = jnp.concatenate([hit, jnp.zeros((batch, rpu, pad_bits), bool)], axis=-1)
            pos, count = _select_bits(_pack_bits(hit), k_max)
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
        p = off[lvl] + r
        ok = r < level_count[lvl]
        pc_ = jnp.minimum(p, n - 1)
        cell_p = cids_s[lvl][pc_]
        slot_p = jnp.clip(pc_ - home_start[lvl][cell_p], 0, width - 1)
        nbr = jnp.where(ok[:, None], tables[cell_p, slot_p], n)
        cnt = jnp.where(ok, counts[cell_p, slot_p], 0)
        groups.append(Group(rows=jnp.where(ok, p, n), nbr=nbr, count=cnt))
        max_count.append(jnp.max(cnt) if lv.rows else jnp.asarray(0, jnp.int32))

    row_base = np.concatenate([[0], np.cumsum([lv.rows for lv in levels])[:-1]]).astype(np.int32)
    pidx = jnp.arange(n, dtype=jnp.int32)
    index = jnp.asarray(row_base)[level_s] + (pidx - off[level_s])
    index = jnp.clip(index, 0, grid.total_rows - 1)

    max_home = jnp.stack([jnp.max(o) for o in home_occ])
    max_cum = jnp.stack([jnp.max(o) for o in cum_occ])
    max_count = jnp.stack(max_count).astype(jnp.int32)
    caps = np.array([lv.home_capacity for lv in levels])
    cum_caps = np.array([lv.cum_capacity for lv in levels])
    rows_caps = np.array([lv.rows for lv in levels])
    k_caps = np.array([lv.max_neighbours for lv in levels])
    err = jnp.where(jnp.any(max_home > caps) | jnp.any(max_cum > cum_caps) |
                    jnp.any(level_count > rows_caps), ErrorCode.CELL_OVERFLOW, 0)
    err = err | jnp.where(jnp.any(max_count > k_caps), ErrorCode.NEIGHBOUR_OVERFLOW, 0)
    err = err | jnp.where(jnp.max(ss) > sides[-1], ErrorCode.H_EXCEEDS_SEARCH_RADIUS, 0)
    # Named for checkpoint policies (`gradients.step_policy` keeps these integers).
    order, groups, index, err = checkpoint_name(
        (order, tuple(groups), index.astype(jnp.int32), jnp.asarray(err, jnp.int32)),
        TABLES_NAME)
    return Neighbours(order=order, groups=groups, index=index,
                      error=err, level_count=level_count,
                      max_home=max_home.astype(jnp.int32), max_cum=max_cum.astype(jnp.int32),
                      max_count=max_count)


_build_jit = sized_jit(build, static_argnames=("grid", "dim"))


def grid_shape(s_max: float, box, dim: int,
               grid_margin: float = GRID_MARGIN) -> tuple[int, int, int]:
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

    Returns
    -------
    tuple of int
        ``max(1, floor(L_k / (grid_margin s_max)))`` on the active axes, 1 elsewhere.
    """
    box = np.asarray(box, dtype=float)
    side = grid_margin * float(s_max)
    out = []
    for k in range(3):
        if k < dim and side > 0:
            out.append(max(1, int(math.floor(box[k] / side))))
        else:
            out.append(1)
    return tuple(out)


def _level_shapes(x, s, box, dim, grid_margin, s_max, max_levels, level_pairs):
    """Host: nested grid shapes (finest first) for search radii s.

    The coarsest cells hold ``grid_margin · s_max``; below them come as many
    levels as the spread of ``s`` fills (at most ``max_levels``, and no finer than
    about 4 cells per particle), less the finest ones where fewer levels already
    keep the build within ``level_pairs`` candidate pairs (`build_pairs`).
    """
    top = grid_shape(s_max, box, dim, grid_margin)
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
    return sum(int(np.prod(shape)) * homes[lvl] * _row_candidates(shapes, cums, homes, lvl, dim)
               for lvl, shape in enumerate(shapes))


def _row_candidates(shapes, cum_slots, home_slots, lvl: int, dim: int) -> int:
    """Return how many candidates a row of level ``lvl`` tests (host, static).

    The stencil of its own grid's cumulative cells plus the stencil of each
    coarser grid's own cells, at the given slots per cell.
    """
    return (_stencil_offsets(shapes[lvl], dim).shape[0] * cum_slots[lvl]
            + sum(_stencil_offsets(shapes[g], dim).shape[0] * home_slots[g]
                  for g in range(lvl + 1, len(shapes))))


def _occupancies(x, s, box, dim, shapes):
    """Host: per-level particle counts, own-cell and cumulative-cell occupancies."""
    sides = []
    for shape in shapes:
        cand = [box[k] / shape[k] for k in range(dim) if shape[k] >= 3]
        sides.append(min(cand) if cand else np.inf)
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
    probe = CellGrid(levels=tuple(levels), search_margin=search_margin, chunk_pairs=chunk_pairs)
    nb = _build_jit(jnp.asarray(x), jnp.asarray(s), jnp.asarray(box), probe, dim)
    max_count = np.asarray(nb.max_count)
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


def _top_side(shapes, box, dim) -> float:
    """Side of the coarsest level's cells (inf where no axis has 3 cells or more)."""
    cand = [box[k] / shapes[-1][k] for k in range(dim) if shapes[-1][k] >= 3]
    return min(cand) if cand else np.inf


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
