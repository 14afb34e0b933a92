/**
 * @file space.h
 * @brief The space: particles sorted by cell, the top-level grid and the cell trees
 * (how-it-works.md §6).
 *
 * The top-level grid has cells of side >= the largest search radius H_max = γ_K h_max
 * times a stretch margin, so that a particle's neighbours lie in its own or an
 * adjacent top cell until some h or displacement outgrows the margin (then the space
 * is rebuilt). Each top cell splits recursively while it holds more than
 * max_parts_per_cell particles and its children would still be at least its
 * particles' search radius wide. Every cell owns a contiguous particle range; the
 * sort into top cells is a parallel stable counting sort, and each cell's split a
 * stable partition, so the particle order is the same for any thread count.
 */
#ifndef REFSPH_SPACE_H
#define REFSPH_SPACE_H

#include <stdbool.h>
#include <stddef.h>

#include "cell.h"
#include "part.h"

struct threadpool;
struct error;

/** Margin of the top-level cell size over the largest search radius: twice what the
 * search needs, so that pair tasks are not ~1 µs (17 particles a cell at 1.1 in a 3D
 * lattice) and each particle is cached by fewer of them. */
#define SPACE_STRETCH 2.2
/** A split cell with more than this many times max_parts_per_cell particles passes its
 * tasks to its children (400 → task cells of at most 1000 particles). */
#define SPACE_TASK_SPLIT_FACTOR 2.5
/** Margin of a task cell's reach (the distance its pair tasks cover) over its
 * largest search radius at the rebuild. */
#define SPACE_TASK_STRETCH 1.5
/** Deepest cell tree level. */
#define SPACE_MAX_DEPTH 30
/** Largest number of top cells along one axis. */
#define SPACE_MAX_CDIM 1024

/** The space. Rebuilt by space_rebuild (serial caller, threadpool inside). */
struct space {
  struct cell_geom geom;   /*!< box and dimension */
  double gamma_k;          /*!< γ_K of the kernel (search radius H = γ_K h) */
  int max_parts_per_cell;  /*!< leaf size */
  int task_split;          /*!< largest split cell that is still a task cell */

  struct part *parts;      /*!< particles, contiguous per cell */
  struct part *parts_tmp;  /*!< scratch of the same size (sorting) */
  size_t nparts;           /*!< number of particles */

  struct cell *cells;      /*!< top cells first (grid order), then their descendants */
  int ncells;              /*!< cells in use */
  int cdim[3];             /*!< top cells per axis (1 on inactive axes) */
  double width[3];         /*!< top cell sides */
  double width_min;        /*!< smallest top side over the active axes */
  int ntop;                /*!< number of top cells */
  int *tcells;             /*!< task cells, in cell index order */
  int ntcells;             /*!< number of task cells */
  int max_tcell_count;     /*!< most particles in a task cell */
  double dx_max;           /*!< largest displacement since the rebuild (space_update) */
  int nrebuilds;           /*!< rebuilds so far */
};

/**
 * @brief (Re)build the grid, sort the particles into cells and split the cells.
 * Resets the displacements. Requires every γ_K h < L/2 (checked by the caller).
 * @return REFSPH_OK or REFSPH_ENOMEM (message in @p err)
 */
int space_rebuild(struct space *s, struct threadpool *tp, struct error *err);

/**
 * @brief Recompute every cell's h_max and dx_max from its particles (after a drift or
 * a change of x or h), optionally zeroing the density accumulators (symmetric mode)
 * of the particles with time_bin <= @p max_bin (the active ones; INT_MAX: all).
 * @return true if some task cell's particles may now have neighbours outside the
 * cells it is paired with (γ h_max beyond space_coverage): rebuild.
 */
bool space_update(struct space *s, struct threadpool *tp, bool init_density, int max_bin);

/**
 * @brief Largest search radius a particle of task cell @p tc may have, given the
 * displacements, for all its neighbours to lie in cells paired with tc: if every
 * task cell's γ h_max + dx_max + dx_max(global) stays below its reach, a pair of
 * particles in range always lies in a pair of task cells whose boxes are closer than
 * the larger of their reaches.
 */
static inline double space_coverage(const struct space *s, int tc) {
  return s->cells[tc].reach - s->cells[tc].dx_max - s->dx_max;
}

/** @brief Recompute h_max of cell @p c and its descendants from their particles. */
void space_cell_h_max(struct space *s, int c);

/** @brief Free the space's memory; accepts a zeroed or half-built space. */
void space_clean(struct space *s);

#endif /* REFSPH_SPACE_H */
