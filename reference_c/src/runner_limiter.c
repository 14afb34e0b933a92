/**
 * @file runner_limiter.c
 * @brief The time-step limiter (docs/timebins.md §5) as a gather task per task
 * cell: each particle j of the cell looks at the active particles i of its neighbour
 * cells and keeps the smallest new bin b_i with r_ij < γ_K h_i and b_j > b_i + 2.
 *
 * The task writes only its own cell's wakeup fields and reads bins and positions that
 * no task changes in this phase, and a minimum over bins does not depend on the order:
 * the wake-ups are the same in both modes and for any schedule. Their kicks follow in a
 * threadpool loop once all of them are known (runner_do_wake_kick1).
 */
#include <math.h>

#include "engine.h"
#include "runner.h"
#include "timeline.h"

/** Largest bin difference between neighbours the limiter allows. */
#define RUNNER_LIMITER_MAX_DELTA_BIN 2

/** @brief The wake-ups of task cell @p tc's particles by the active ones of leaf @p cb (recursing). */
static void runner_limiter_rec(struct runner *r, const struct cell *tc, int cb) {
  const struct refsph_engine *e = r->e;
  const struct cell *b = &e->s.cells[cb];
  const struct cell_geom *g = &e->s.geom;
  const double gamma = e->kernel.gamma;
  if (b->count == 0 || b->nactive == 0) return;
  if (!cell_within(cell_box_dist2(g, tc, b), gamma * b->h_max + tc->dx_max + b->dx_max)) return;
  if (b->split) {
    for (int q = 0; q < b->nprogeny; q++) runner_limiter_rec(r, tc, b->progeny[q]);
    return;
  }
  /* The leaf's active particles: positions, H², new bins. */
  struct cache *c = &r->cj;
  int n = 0, bin_min = TIMELINE_NO_BIN;
  double H_max = 0.0;
  for (int i = 0; i < b->count; i++) {
    const struct part *p = &e->s.parts[b->offset + (size_t)i];
    if (!engine_part_active(e, p)) continue;
    const double H = gamma * p->h;
    if (H > H_max) H_max = H;
    if (p->time_bin < bin_min) bin_min = p->time_bin;
    c->idx[n] = (int)b->offset + i;
    c->x[n] = p->x[0];
    c->y[n] = p->x[1];
    c->z[n] = p->x[2];
    c->H2[n] = H * H;
    c->bin[n] = p->time_bin;
    n++;
  }
  /* Prune with the box of the leaf's active particles (their current positions, so
   * without b's drift margin) instead of the whole leaf: a few active particles wake
   * only what is around them. Wake-ups are minima, so pruning never changes them. */
  if (n == 0) return;
  struct cell around;
  runner_box_of(e, c->idx, n, &around);
  if (!cell_within(cell_box_dist2(g, tc, &around), H_max + tc->dx_max)) return;
  for (int l = 0; l < tc->count; l++) {
    const int pj_index = (int)tc->offset + l;
    struct part *pj = &e->s.parts[pj_index];
    /* Only a j more than 2 bins above some active i of the leaf, and within its reach. */
    if (pj->time_bin <= bin_min + RUNNER_LIMITER_MAX_DELTA_BIN ||
        !cell_within(cell_point_dist2(g, &around, pj->x), H_max))
      continue;
    int wake = pj->wakeup;
    for (int i = 0; i < n; i++) {
      if (pj->time_bin <= c->bin[i] + RUNNER_LIMITER_MAX_DELTA_BIN || c->bin[i] >= wake ||
          c->idx[i] == pj_index)
        continue;
      const double dx[3] = {cell_wrap(pj->x[0] - c->x[i], g->box[0], g->half[0]),
                            cell_wrap(pj->x[1] - c->y[i], g->box[1], g->half[1]),
                            cell_wrap(pj->x[2] - c->z[i], g->box[2], g->half[2])};
      const double r2 = dx[0] * dx[0] + dx[1] * dx[1] + dx[2] * dx[2];
      if (r2 < c->H2[i]) wake = c->bin[i];
    }
    pj->wakeup = wake;
  }
}

void runner_do_limiter(struct runner *r, int tc) {
  const struct refsph_engine *e = r->e;
  const struct cell *tcell = &e->s.cells[tc];
  const int slot = e->tcell_slot[tc];
  for (int q = e->ngb_offset[slot]; q < e->ngb_offset[slot + 1]; q++)
    runner_limiter_rec(r, tcell, e->ngb[q]);
}
