/**
 * @file runner.h
 * @brief Runners: the per-thread workers that execute tasks, with their scratch
 * caches, and the loops each task type runs (SWIFT's runner_do* family).
 *
 * Pair loops copy the particles that can interact (those within reach of the other
 * cell's box) into a small structure-of-arrays cache, loop over the cached pairs, and
 * add the accumulated sums back to the particles at the end.
 */
#ifndef REFSPH_RUNNER_H
#define REFSPH_RUNNER_H

#include <stddef.h>

#include "cell.h"
#include "iact.h"
#include "part.h"

struct cell;
struct refsph_engine;
struct task;
struct hydro_props;

/** Particles of one cell copied for a pair loop (capacity set before threads run). */
struct cache {
  int cap;                    /*!< allocated entries */
  int n;                      /*!< entries in use */
  int *idx;                   /*!< index of each entry in space.parts */
  double *x, *y, *z;          /*!< positions */
  double *vx, *vy, *vz;       /*!< predicted velocities */
  double *m;                  /*!< masses */
  double *H2;                 /*!< squared search radii */
  double *Hinv;               /*!< 1/H */
  int *bin;                   /*!< time bins (force loop: the neighbour rule) */
  int *active;                /*!< nonzero for active particles (bins) */
  int *act;                   /*!< positions of the active entries, in cache order */
  int nact;                   /*!< number of active entries */
  struct part_density *dacc;  /*!< density accumulators */
  struct force_in *fin;       /*!< force inputs */
  struct force_acc *facc;     /*!< force accumulators */
};

/**
 * A neighbour candidate recorded by the ghost's first re-summation (a gather at trial
 * radius H_i that keeps every j within RUNNER_NGB_REACH H_i), with what the density
 * term of the pair needs: later trial radii within that reach are re-summed from these
 * (runner_density_from_ngb) instead of by another gather over the neighbour cells.
 */
struct runner_ngb {
  int pi;       /*!< the particle (index into space.parts) */
  double r2;    /*!< |x_i − x_j|² */
  double mj;    /*!< m_j */
  double dx[3]; /*!< x_i − x_j */
  double dv[3]; /*!< v_i − v_j */
};

/** Recorded reach of the ghost's first re-summation, over the trial search radius. */
#define RUNNER_NGB_REACH 1.1

/** One runner (thread of the task graph). Touched only by its own thread in a run. */
struct runner {
  struct refsph_engine *e; /*!< the engine */
  int id;              /*!< runner (queue) index */
  struct cache ci;     /*!< cache of the first cell */
  struct cache cj;     /*!< cache of the second cell */
  int *list;           /*!< ghost: particles still iterating */
  int *list_wide;      /*!< ghost: those whose search radius outgrew the cells */
  double *left;        /*!< ghost: lower bracket per particle of the cell */
  double *right;       /*!< ghost: upper bracket per particle of the cell */
  struct force_in *fin;   /*!< gather force: inputs of the cell's particles */
  struct force_acc *facc; /*!< gather force: accumulators of the cell's particles */
  double *reach;       /*!< ghost: radius of each particle's recorded candidates (0: none) */
  double *H2, *Hinv;   /*!< ghost: H², 1/H of each particle re-summed from its candidates */
  int *resum;          /*!< ghost: 1 for the particles re-summed from their candidates */
  struct runner_ngb *ngb; /*!< ghost: recorded candidates, in gather order */
  size_t nngb, ngb_cap;   /*!< entries in use, allocated */
  int ngb_failed;      /*!< 1 if the candidates did not fit in memory (gather again) */
  double *r2;          /*!< pair loops: squared distances of one particle to a cache */
  int *cand;           /*!< pair loops: the cache entries within reach of it */
  int *group;          /*!< gathers: the particles of the list, by group (runner_groups) */
  int scratch_cap;     /*!< capacity of the arrays above */
  int h_iterations;    /*!< most re-summations of an h solve in this run */
};

/**
 * A frame for a pair loop: a reference point R such that every cached particle, moved
 * to its periodic image nearest R (runner_frame_x), is within a quarter box of it on
 * every axis; then x_i − x_j of two such images *is* the minimum image, and the inner
 * loops subtract positions without wrapping each separation. A particle that needs no
 * move keeps its bits, so those separations are the ones cell_wrap would give.
 */
struct runner_frame {
  int ok;        /*!< 1: images in the frame; 0: the cells span too much of the box
                      (tiny boxes), the loops wrap every separation instead */
  double ref[3]; /*!< R (the first cell's centre) */
};

/**
 * @brief The frame of the particles of boxes @p a and @p b (may be the same), each
 * grown by its dx_max: R = a's centre, ok if both boxes' extents about R add up to
 * less than half the box on every active axis.
 */
void runner_frame_of(const struct refsph_engine *e, const struct cell *a, const struct cell *b,
                     struct runner_frame *f);

/** @brief Coordinate @p x on axis @p k as its image nearest the frame's R (x if !ok). */
static inline double runner_frame_x(const struct runner_frame *f, const struct cell_geom *g,
                                    int k, double x) {
  if (!f->ok || k >= g->dim) return x;
  const double d = x - f->ref[k];
  return d > g->half[k] ? x - g->box[k] : d < -g->half[k] ? x + g->box[k] : x;
}

/**
 * @brief A separation x_i − x_j on axis @p k: plain in a frame, else wrapped
 * (@p wrap = !frame.ok; a loop-invariant flag, so the compiler unswitches the loops).
 */
static inline double runner_sep(const struct cell_geom *g, int k, double xi, double xj,
                                int wrap) {
  const double d = xi - xj;
  return wrap ? cell_wrap(d, g->box[k], g->half[k]) : d;
}

/**
 * @brief The entries of cache @p c in [@p from, @p to) within reach of a particle at
 * (@p xi, @p yi, @p zi) with squared search radius @p H2i: r² < H_i² or r² < H_j²
 * (the symmetric loops' test). The squared distances go to @p r2 (indexed by entry,
 * a loop without branches that the compiler vectorises), the entries within reach,
 * in order, to @p cand.
 * @return the number of entries in @p cand
 */
static inline int runner_candidates(const struct cell_geom *g, const struct cache *c,
                                    int from, int to, double xi, double yi, double zi,
                                    double H2i, int wrap, double *restrict r2,
                                    int *restrict cand) {
  const double *restrict x = c->x, *restrict y = c->y, *restrict z = c->z;
  const double *restrict H2 = c->H2;
  for (int j = from; j < to; j++) {
    const double dx = runner_sep(g, 0, xi, x[j], wrap), dy = runner_sep(g, 1, yi, y[j], wrap),
                 dz = runner_sep(g, 2, zi, z[j], wrap);
    r2[j] = dx * dx + dy * dy + dz * dz;
  }
  int n = 0;
  for (int j = from; j < to; j++) {
    cand[n] = j;
    n += (r2[j] < H2i) | (r2[j] < H2[j]);
  }
  return n;
}

/** @brief Size the runner's scratch for cells of up to @p cap particles. @return 0 or ENOMEM */
int runner_reserve(struct runner *r, int cap);

/** @brief Free the runner's scratch; accepts a zeroed runner. */
void runner_clean(struct runner *r);

/** @brief Run task @p t (scheduler_task_fn; ctx is the engine). */
void runner_run_task(void *ctx, int runner, struct task *t);

/**
 * @brief A pair loop's work on leaf cells: within one leaf, and between two leaves.
 *
 * The density and force loops recurse through the cell tree the same way
 * (runner_doself_recurse, runner_dopair_recurse) and differ only in these.
 */
struct runner_leaf_loop {
  void (*self)(struct runner *r, const struct cell *c);
  void (*pair)(struct runner *r, const struct cell *ci, const struct cell *cj);
};

/**
 * @brief All pairs within cell @p c: its children's self and pair interactions,
 * recursively, a leaf by @p loop->self.
 */
void runner_doself_recurse(struct runner *r, int c, const struct runner_leaf_loop *loop);
/**
 * @brief All pairs between cells @p ci and @p cj within reach (kernel support of the
 * larger h_max plus both cells' drift): recurse into the larger split cell; two
 * leaves by @p loop->pair.
 */
void runner_dopair_recurse(struct runner *r, int ci, int cj,
                           const struct runner_leaf_loop *loop);

/**
 * @brief The box of the current positions of particles @p list (indices into
 * space.parts), as a cell for the pruning tests: loc, width, h_max of them, dx_max 0
 * (bins: a gather for a cell's few active particles needs only the neighbours around
 * them; pruning with this box never drops one, so the sums are the same).
 */
/**
 * @brief Bins: the inactive particles of one leaf of a pair that can meet an active
 * particle of the other leaf @p other are within max(own H, @p reach) of @p box (the
 * bounds of other's active positions from the marking pass, reach γ h_max of other);
 * reach < 0 if other has no active particle (then none can).
 */
void runner_active_box(const struct refsph_engine *e, const struct cell *other,
                       struct cell *box, double *reach);

void runner_box_of(const struct refsph_engine *e, const int *list, int n, struct cell *box);

/** What a pair loop over two leaves sets up before it fills its caches. */
struct runner_pair_setup {
  struct cell act_i, act_j;  /*!< bins: the active boxes of ci and cj (runner_active_box) */
  double reach_i, reach_j;   /*!< bins: their reaches */
  const struct cell *act_ci, *act_cj; /*!< &act_i, &act_j with bins, else NULL */
  struct runner_frame f;     /*!< the frame of the two leaves */
  int wrap;                  /*!< !f.ok: the loops wrap every separation */
};

/**
 * @brief The shared prologue of the density and force pair loops over leaves @p ci and
 * @p cj: with bins, each side's active box (a side keeps only the inactive particles
 * near the other's active ones), and the frame of the pair.
 */
void runner_pair_setup(const struct refsph_engine *e, const struct cell *ci,
                       const struct cell *cj, struct runner_pair_setup *ps);

/** Most groups of runner_groups (the octants of a box). */
#define RUNNER_MAX_GROUPS 8
/** Lists shorter than this stay one group. */
#define RUNNER_GROUP_MIN 32

/**
 * @brief The gathers' groups: @p list (indices into space.parts) split by the octants
 * of its particles' bounding box, each group in list order, into @p out; group g is
 * out[start[g] .. start[g+1]). A gather prunes the neighbour leaves with each group's
 * box instead of the whole task cell's, so a particle scans fewer cached candidates;
 * each particle's sums are the same terms in the same order (only entries out of its
 * reach are dropped), so the results do not depend on the grouping.
 * @return the number of groups (1 for a list shorter than RUNNER_GROUP_MIN)
 */
int runner_groups(const struct refsph_engine *e, const int *list, int n, int *out,
                  int start[RUNNER_MAX_GROUPS + 1]);

/* Density loop (runner_density.c). */
/** @brief Symmetric density sums within cell @p c (recursing into its children). */
void runner_doself_density(struct runner *r, int c);
/** @brief Symmetric density sums between cells @p ci and @p cj (recursing). */
void runner_dopair_density(struct runner *r, int ci, int cj);
/**
 * @brief Gather: fresh density sums of the particles @p list (indices into space.parts)
 * of task cell @p tc at their current h, over all neighbour cells in canonical order.
 * @param record 1 (the ghost): also record in r->ngb every j within r->reach[i] of each
 * i (indexed from tc's first particle), in the order of the sums; 0 otherwise
 */
void runner_gather_density(struct runner *r, int tc, const int *list, int n, int record);
/**
 * @brief Fresh density sums of the particles @p list (first particle of their task cell
 * @p first) at their current h from their recorded candidates: the same terms, in the
 * same order, as runner_gather_density, hence the same sums, if every γ h <= reach.
 */
void runner_density_from_ngb(struct runner *r, size_t first, const int *list, int n);
/** @brief Fresh density sums of particle @p pi over every top cell in its (wide) reach. */
void runner_density_wide(struct runner *r, int pi);

/* Ghost (runner_ghost.c). */
/**
 * @brief One Newton/bisection update (docs/conventions.md steps 2–5) of a particle
 * whose density was summed at p->h and finished by hydro_end_density.
 * @param left,right the particle's bracket (updated)
 * @param h_new receives the next h
 * @return 1 if converged (keep p->h and its sums), 0 otherwise
 */
int runner_ghost_update(const struct hydro_props *hp, const struct part *p, double *left,
                        double *right, double *h_new);
/** @brief The h solve of every particle of task cell @p tc, then prepare force. */
void runner_do_ghost(struct runner *r, int tc);

/* Force loop (runner_force.c). */
/** @brief Symmetric force sums within cell @p c. */
void runner_doself_force(struct runner *r, int c);
/** @brief Symmetric force sums between cells @p ci and @p cj. */
void runner_dopair_force(struct runner *r, int ci, int cj);
/** @brief Gather: force sums of every (active) particle of task cell @p tc over its neighbours. */
void runner_gather_force(struct runner *r, int tc);

/* Time-step limiter (runner_limiter.c). */
/**
 * @brief Wake-ups of the particles of task cell @p tc (bins): each j's wakeup becomes the
 * smallest new bin b_i of an active neighbour i (r_ij < γ_K h_i) with b_j > b_i + 2.
 */
void runner_do_limiter(struct runner *r, int tc);

#endif /* REFSPH_RUNNER_H */
