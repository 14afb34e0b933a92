"""The static shape of the oracle's neighbour search: `CellGrid` and its `Level` s.

A `CellGrid` is hashable and a ``jax.jit`` static argument: the number of grid
levels, the cells per axis of each, and the capacities of cells, rows and
neighbour slots. Changing one recompiles. `jaxsph.capacities` measures them on
the host; `cells.build` builds the tables at them.
"""

from __future__ import annotations

import dataclasses

#: Default search radius in units of gamma_K h (room for h to grow in the h solve).
SEARCH_MARGIN = 1.05
#: Default cell side in units of the search radii at allocation (room for h to
#: grow over later steps before a reallocation).
GRID_MARGIN = 1.1
#: Target number of candidate pairs per chunk of home cells in the build.
CHUNK_PAIRS = 1 << 22
#: Default `CellGrid.row_chunk_pairs`: a level of more pairs (rows x K) than this has
#: its pair terms applied in row chunks of at most this many pairs
#: (`pairs.rowwise`). Large enough that the forward oracle holds the whole pair
#: geometry of the sizes it is validated at (the separations are then computed
#: once per table); `gradients.plan` lowers it for reverse mode.
ROW_CHUNK_PAIRS = 1 << 23
#: Most grid levels (a factor 2^(MAX_LEVELS-1) between the finest and coarsest cell).
MAX_LEVELS = 6
#: Default `CellGrid.level_pairs`: the host allocation gives a grid the fewest levels whose
#: build tests at most this many candidate pairs (cells x home slots x candidates
#: per row, `build_pairs`); only when no level count gets there does it take all
#: the levels the spread of h allows. Each level is more code to compile and a
#: fixed cost per step: a small problem (the 1D cases) runs and compiles fastest on
#: one plain cell list, while the levels pay where they cut a large search.
LEVEL_PAIRS = 1 << 22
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
        (`pairs.pair_geometry`, `pairs.rowwise`): memory bounded by one chunk's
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
