/**
 * @file engine_maketasks.c
 * @brief Building the task graph once per rebuild (how-it-works.md §6,
 * §8).
 *
 * Tasks act on task cells (space.h). Two task cells get pair tasks if their boxes
 * are closer than the larger of their reaches (then, until space_update asks for a
 * rebuild, any particle pair within range lies in such a pair; see space_coverage). Symmetric mode: self(c) and pair(a, b) tasks lock the
 * cells they write; density → ghost of each cell → force. Deterministic mode: one
 * gather task per cell and loop, writing only that cell; density(c) → ghost(c) →
 * force of every cell that has c as a neighbour. Tasks are added in dependency order
 * (density, ghosts, force), so every edge goes from a lower to a higher index. With
 * individual time steps and the limiter on, a limiter gather task per task cell follows
 * (a phase of its own, no edges).
 */
#include <math.h>
#include <stdlib.h>
#include <string.h>

#include "engine.h"

/** A growing list of task-cell pairs. */
struct engine_pairs {
  int *ab;       /*!< (a, b) with a < b */
  size_t n, cap; /*!< pairs, allocated pairs */
  int failed;    /*!< allocation failed */
};

/** @brief Append a pair. */
static void engine_pairs_push(struct engine_pairs *p, int a, int b) {
  if (p->n == p->cap) {
    const size_t cap = p->cap ? 2 * p->cap : 1024;
    int *ab = realloc(p->ab, 2 * cap * sizeof *ab);
    if (ab == NULL) {
      p->failed = 1;
      return;
    }
    p->ab = ab;
    p->cap = cap;
  }
  p->ab[2 * p->n] = a < b ? a : b;
  p->ab[2 * p->n + 1] = a < b ? b : a;
  p->n++;
}

/** @brief Collect the interacting task-cell pairs below cells @p a and @p b. */
static void engine_make_pairs(const struct space *s, int a, int b, struct engine_pairs *out) {
  const struct cell *ca = &s->cells[a], *cb = &s->cells[b];
  if (a == b) {
    if (ca->is_tcell) return;
    for (int k = 0; k < ca->nprogeny; k++) {
      engine_make_pairs(s, ca->progeny[k], ca->progeny[k], out);
      for (int l = k + 1; l < ca->nprogeny; l++)
        engine_make_pairs(s, ca->progeny[k], ca->progeny[l], out);
    }
    return;
  }
  const double dist2 = cell_box_dist2(&s->geom, ca, cb);
  if (!cell_within(dist2, s->width_min)) return;
  if (ca->is_tcell && cb->is_tcell) {
    if (cell_within(dist2, fmax(ca->reach, cb->reach))) engine_pairs_push(out, a, b);
  } else if (!ca->is_tcell) {
    for (int k = 0; k < ca->nprogeny; k++) engine_make_pairs(s, ca->progeny[k], b, out);
  } else {
    for (int k = 0; k < cb->nprogeny; k++) engine_make_pairs(s, a, cb->progeny[k], out);
  }
}

/** @brief All task-cell pairs: below each top cell and each adjacent pair of top cells. */
static void engine_all_pairs(const struct space *s, struct engine_pairs *out) {
  const int *cd = s->cdim;
  for (int i = 0; i < cd[0]; i++)
    for (int j = 0; j < cd[1]; j++)
      for (int k = 0; k < cd[2]; k++) {
        const int c = (i * cd[1] + j) * cd[2] + k;
        int ngb[27], nn = 0;
        for (int di = -1; di <= 1; di++)
          for (int dj = -1; dj <= 1; dj++)
            for (int dk = -1; dk <= 1; dk++) {
              const int ii = (i + di + cd[0]) % cd[0], jj = (j + dj + cd[1]) % cd[1],
                        kk = (k + dk + cd[2]) % cd[2];
              const int n = (ii * cd[1] + jj) * cd[2] + kk;
              if (n < c) continue;
              int dup = 0;
              for (int q = 0; q < nn; q++) dup |= ngb[q] == n;
              if (!dup) ngb[nn++] = n;
            }
        /* Canonical order: neighbours by cell index. */
        for (int q = 1; q < nn; q++)
          for (int r = q; r > 0 && ngb[r - 1] > ngb[r]; r--) {
            const int t = ngb[r];
            ngb[r] = ngb[r - 1];
            ngb[r - 1] = t;
          }
        for (int q = 0; q < nn; q++) engine_make_pairs(s, c, ngb[q], out);
      }
}

/** @brief Compare two ints (qsort). */
static int engine_cmp_int(const void *a, const void *b) {
  const int x = *(const int *)a, y = *(const int *)b;
  return (x > y) - (x < y);
}

/** @brief Neighbour lists of the task cells (self included, sorted) from the pairs. */
static int engine_make_ngb(struct refsph_engine *e, const struct engine_pairs *pairs) {
  const struct space *s = &e->s;
  const int nt = s->ntcells;
  free(e->ngb_offset);
  free(e->ngb);
  free(e->tcell_slot);
  e->ngb = NULL;
  e->ngb_offset = calloc((size_t)nt + 1, sizeof *e->ngb_offset);
  e->tcell_slot = malloc((size_t)(s->ncells > 0 ? s->ncells : 1) * sizeof *e->tcell_slot);
  if (e->ngb_offset == NULL || e->tcell_slot == NULL) return REFSPH_ENOMEM;
  for (int c = 0; c < s->ncells; c++) e->tcell_slot[c] = -1;
  for (int k = 0; k < nt; k++) e->tcell_slot[s->tcells[k]] = k;
  int *fill = calloc((size_t)nt + 1, sizeof *fill);
  e->ngb = malloc((2 * pairs->n + (size_t)nt + 1) * sizeof *e->ngb);
  if (fill == NULL || e->ngb == NULL) {
    free(fill);
    return REFSPH_ENOMEM;
  }
  for (int k = 0; k < nt; k++) e->ngb_offset[k + 1] = 1;
  for (size_t p = 0; p < pairs->n; p++) {
    e->ngb_offset[e->tcell_slot[pairs->ab[2 * p]] + 1]++;
    e->ngb_offset[e->tcell_slot[pairs->ab[2 * p + 1]] + 1]++;
  }
  for (int k = 0; k < nt; k++) e->ngb_offset[k + 1] += e->ngb_offset[k];
  for (int k = 0; k < nt; k++) e->ngb[e->ngb_offset[k] + fill[k]++] = s->tcells[k];
  for (size_t p = 0; p < pairs->n; p++) {
    const int a = pairs->ab[2 * p], b = pairs->ab[2 * p + 1];
    const int sa = e->tcell_slot[a], sb = e->tcell_slot[b];
    e->ngb[e->ngb_offset[sa] + fill[sa]++] = b;
    e->ngb[e->ngb_offset[sb] + fill[sb]++] = a;
  }
  for (int k = 0; k < nt; k++)
    qsort(e->ngb + e->ngb_offset[k], (size_t)(e->ngb_offset[k + 1] - e->ngb_offset[k]),
          sizeof *e->ngb, engine_cmp_int);
  free(fill);
  return REFSPH_OK;
}

/* Long (about 110 lines) on purpose: the graph of each mode (loop 1, ghost, loop 2;
 * or gather density, ghost, gather force) is written out in order, next to the
 * other mode's, with one unwinding path (fail:). */
int engine_maketasks(struct refsph_engine *e) {
  struct space *s = &e->s;
  struct scheduler *sc = &e->sched;
  struct engine_pairs pairs = {NULL, 0, 0, 0};
  int *ghost = NULL;
  int status = REFSPH_ENOMEM;
  e->graph_valid = false;
  scheduler_reset(sc);

  engine_all_pairs(s, &pairs);
  if (pairs.failed) goto fail;
  if (engine_make_ngb(e, &pairs) != REFSPH_OK) goto fail;
  const int nt = s->ntcells;
  ghost = malloc((size_t)(nt > 0 ? nt : 1) * sizeof *ghost);
  if (ghost == NULL) goto fail;
  const struct cell *cells = s->cells;
  const int lock1 = task_flag_lock_ci, lock2 = task_flag_lock_ci | task_flag_lock_cj;
  const int dens = engine_phase_density, force = engine_phase_force;
  int ok = 1;

  if (e->mode == REFSPH_MODE_SYMMETRIC) {
    /* Loop 1: self and pair tasks, then a ghost per task cell. */
    const int self_d = sc->ntasks;
    for (int k = 0; k < nt; k++) {
      const double n = cells[s->tcells[k]].count;
      ok &= scheduler_addtask(sc, task_type_self, task_subtype_density, s->tcells[k], -1, lock1,
                              0.5 * n * n, dens) >= 0;
    }
    const int pair_d = sc->ntasks;
    for (size_t p = 0; p < pairs.n; p++) {
      const int a = pairs.ab[2 * p], b = pairs.ab[2 * p + 1];
      ok &= scheduler_addtask(sc, task_type_pair, task_subtype_density, a, b, lock2,
                              0.3 * cells[a].count * cells[b].count, dens) >= 0;
    }
    for (int k = 0; k < nt; k++) {
      const double n = cells[s->tcells[k]].count;
      ghost[k] = scheduler_addtask(sc, task_type_ghost, task_subtype_none, s->tcells[k], -1, 0,
                                   10.0 * n, dens);
      ok &= ghost[k] >= 0;
    }
    /* Loop 2: the same self and pair tasks again. */
    const int self_f = sc->ntasks;
    for (int k = 0; k < nt; k++) {
      const double n = cells[s->tcells[k]].count;
      ok &= scheduler_addtask(sc, task_type_self, task_subtype_force, s->tcells[k], -1, lock1,
                              n * n, force) >= 0;
    }
    const int pair_f = sc->ntasks;
    for (size_t p = 0; p < pairs.n; p++) {
      const int a = pairs.ab[2 * p], b = pairs.ab[2 * p + 1];
      ok &= scheduler_addtask(sc, task_type_pair, task_subtype_force, a, b, lock2,
                              0.6 * cells[a].count * cells[b].count, force) >= 0;
    }
    if (!ok) goto fail;
    for (int k = 0; k < nt; k++) {
      ok &= scheduler_addunlock(sc, self_d + k, ghost[k]) == 0;
      ok &= scheduler_addunlock(sc, ghost[k], self_f + k) == 0;
    }
    for (size_t p = 0; p < pairs.n; p++) {
      const int ga = ghost[e->tcell_slot[pairs.ab[2 * p]]];
      const int gb = ghost[e->tcell_slot[pairs.ab[2 * p + 1]]];
      ok &= scheduler_addunlock(sc, pair_d + (int)p, ga) == 0;
      ok &= scheduler_addunlock(sc, pair_d + (int)p, gb) == 0;
      ok &= scheduler_addunlock(sc, ga, pair_f + (int)p) == 0;
      ok &= scheduler_addunlock(sc, gb, pair_f + (int)p) == 0;
    }
  } else {
    /* Deterministic: gather density → ghost → gather force of every neighbour. */
    const int gather_d = sc->ntasks;
    for (int k = 0; k < nt; k++) {
      double w = 0.0;
      for (int q = e->ngb_offset[k]; q < e->ngb_offset[k + 1]; q++) w += cells[e->ngb[q]].count;
      ok &= scheduler_addtask(sc, task_type_gather, task_subtype_density, s->tcells[k], -1, 0,
                              0.3 * w * cells[s->tcells[k]].count, dens) >= 0;
    }
    for (int k = 0; k < nt; k++) {
      ghost[k] = scheduler_addtask(sc, task_type_ghost, task_subtype_none, s->tcells[k], -1, 0,
                                   10.0 * cells[s->tcells[k]].count, dens);
      ok &= ghost[k] >= 0;
    }
    const int gather_f = sc->ntasks;
    for (int k = 0; k < nt; k++) {
      double w = 0.0;
      for (int q = e->ngb_offset[k]; q < e->ngb_offset[k + 1]; q++) w += cells[e->ngb[q]].count;
      ok &= scheduler_addtask(sc, task_type_gather, task_subtype_force, s->tcells[k], -1, 0,
                              0.6 * w * cells[s->tcells[k]].count, force) >= 0;
    }
    if (!ok) goto fail;
    for (int k = 0; k < nt; k++) {
      ok &= scheduler_addunlock(sc, gather_d + k, ghost[k]) == 0;
      for (int q = e->ngb_offset[k]; q < e->ngb_offset[k + 1]; q++)
        ok &= scheduler_addunlock(sc, ghost[e->tcell_slot[e->ngb[q]]], gather_f + k) == 0;
    }
  }
  if (ok && e->bins && e->params.limiter) {
    /* The limiter (bins): one gather task per task cell over its neighbours, in both
     * modes; it writes only its cell's wake-ups, so it needs no locks and no edges. */
    for (int k = 0; k < nt; k++) {
      double w = 0.0;
      for (int q = e->ngb_offset[k]; q < e->ngb_offset[k + 1]; q++) w += cells[e->ngb[q]].count;
      ok &= scheduler_addtask(sc, task_type_gather, task_subtype_limiter, s->tcells[k], -1, 0,
                              0.1 * w * cells[s->tcells[k]].count, engine_phase_limiter) >= 0;
    }
  }
  if (!ok) goto fail;
  status = scheduler_finalise(sc);
  if (status != REFSPH_OK) goto fail;
  for (int r = 0; r < e->nthreads; r++)
    if ((status = runner_reserve(&e->runners[r], s->max_tcell_count)) != REFSPH_OK) goto fail;
  free(pairs.ab);
  free(ghost);
  e->graph_valid = true;
  return REFSPH_OK;

fail:
  free(pairs.ab);
  free(ghost);
  scheduler_reset(sc);
  if (status == REFSPH_OK) status = REFSPH_ENOMEM;
  return error_set(&e->err, status, "could not build the task graph (%d task cells): %s",
                   s->ntcells, status == REFSPH_ENOMEM ? "out of memory" : "bad dependency");
}
