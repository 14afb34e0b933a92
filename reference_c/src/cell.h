/**
 * @file cell.h
 * @brief Cells of the space: a top-level grid, each top cell the root of a binary
 * tree / quadtree / octree (1D/2D/3D) whose cells own contiguous particle ranges.
 * Each cell is also a resource in the QuickSched sense (lock + hold counter), so that
 * locking a cell forbids its ancestors and descendants.
 */
#ifndef REFSPH_CELL_H
#define REFSPH_CELL_H

#include <math.h>
#include <stdatomic.h>
#include <stdbool.h>
#include <stddef.h>

/** Geometry of the periodic box, shared by all cells (read-only during a step). */
struct cell_geom {
  int dim;          /*!< active axes */
  double box[3];    /*!< box sides */
  double half[3];   /*!< box sides / 2 */
};

/** One cell. Fields are set by the rebuild (before threads run) unless noted. */
struct cell {
  double loc[3];     /*!< lower corner */
  double width[3];   /*!< side lengths (box side on inactive axes) */
  double h_max;      /*!< largest h of its particles (drift: space update; ghost of its task cell) */
  double dx_max;     /*!< largest |displacement since rebuild| of its particles (space update) */
  double reach;      /*!< task cells: pair tasks reach every cell whose box is closer (rebuild) */
  size_t offset;     /*!< first particle in space.parts */
  int count;         /*!< number of particles */
  int parent;        /*!< parent cell, -1 for a top cell */
  int progeny[8];    /*!< children (valid if split) */
  int nprogeny;      /*!< number of children: 2^dim if split, else 0 */
  int split;         /*!< nonzero if the cell has children */
  int depth;         /*!< 0 for top cells */
  int top;           /*!< index of its top-level cell */
  int tcell;         /*!< its task cell (ancestor-or-self), -1 above the task level */
  int is_tcell;      /*!< nonzero if tasks act on this cell */
  _Atomic int lock;  /*!< 1 while a task holds the cell (atomic) */
  _Atomic int hold;  /*!< number of locked descendants (atomic) */
  _Atomic int owner; /*!< queue that last ran a task on it (atomic, relaxed: a hint) */
  int nactive;       /*!< bins: active particles, task cells and below (set before each graph run) */
  double act_lo[3];  /*!< bins, leaves: lower bounds of the active particles' positions (with nactive) */
  double act_hi[3];  /*!< bins, leaves: upper bounds */
};

/** @brief Minimum image of a coordinate difference (one shift by L into [−L/2, L/2]). */
static inline double cell_wrap(double d, double L, double half) {
  if (d > half) return d - L;
  if (d < -half) return d + L;
  return d;
}

/**
 * @brief Squared periodic distance between the boxes of @p a and @p b (0 if they
 * touch or overlap), on the active axes.
 */
static inline double cell_box_dist2(const struct cell_geom *g, const struct cell *a,
                                    const struct cell *b) {
  double d2 = 0.0;
  for (int k = 0; k < g->dim; k++) {
    const double dc = cell_wrap((a->loc[k] + 0.5 * a->width[k]) - (b->loc[k] + 0.5 * b->width[k]),
                                g->box[k], g->half[k]);
    const double gap = fabs(dc) - 0.5 * (a->width[k] + b->width[k]);
    if (gap > 0.0) d2 += gap * gap;
  }
  return d2;
}

/** @brief Squared periodic distance from point @p x to the box of @p c (active axes). */
static inline double cell_point_dist2(const struct cell_geom *g, const struct cell *c,
                                      const double x[3]) {
  double d2 = 0.0;
  for (int k = 0; k < g->dim; k++) {
    const double dc = cell_wrap(x[k] - (c->loc[k] + 0.5 * c->width[k]), g->box[k], g->half[k]);
    const double gap = fabs(dc) - 0.5 * c->width[k];
    if (gap > 0.0) d2 += gap * gap;
  }
  return d2;
}

/**
 * @brief The conservative pruning test: whether a squared distance @p dist2 is
 * below @p reach (a relative margin of 1e-10 keeps rounding on the safe side).
 */
static inline bool cell_within(double dist2, double reach) {
  const double r = reach * (1.0 + 1e-10);
  return dist2 < r * r;
}

/**
 * @brief Lock @p c and hold its ancestors (QuickSched's lock + hold): fails if c or
 * an ancestor is locked or c holds locked descendants. Try-lock only, never waits.
 * @param cells the cell array (for the parent links)
 * @param c index of the cell
 * @return 0 on success, 1 if the cell is busy (nothing is changed then)
 */
int cell_locktree(struct cell *cells, int c);

/** @brief Release a lock taken by cell_locktree (unlock c, drop the ancestors' holds). */
void cell_unlocktree(struct cell *cells, int c);

/** @brief Whether @p a is @p b or one of its ancestors/descendants. */
bool cell_related(const struct cell *cells, int a, int b);

#endif /* REFSPH_CELL_H */
