/**
 * @file runner.c
 * @brief Runner scratch and the task dispatch: what each task type runs.
 */
#include "runner.h"

#include <math.h>
#include <stdlib.h>
#include <string.h>

#include "cell.h"
#include "engine.h"
#include "refsph.h"
#include "task.h"

void runner_dopair_recurse(struct runner *r, int ci, int cj,
                           const struct runner_leaf_loop *loop) {
  const struct refsph_engine *e = r->e;
  const struct cell *a = &e->s.cells[ci], *b = &e->s.cells[cj];
  if (a->count == 0 || b->count == 0) return;
  /* Bins: only active particles receive sums; a pair without any has nothing to do. */
  if (e->bins && a->nactive == 0 && b->nactive == 0) return;
  const double reach = e->kernel.gamma * fmax(a->h_max, b->h_max) + a->dx_max + b->dx_max;
  if (!cell_within(cell_box_dist2(&e->s.geom, a, b), reach)) return;
  if (a->split && (!b->split || a->count >= b->count)) {
    for (int k = 0; k < a->nprogeny; k++) runner_dopair_recurse(r, a->progeny[k], cj, loop);
  } else if (b->split) {
    for (int k = 0; k < b->nprogeny; k++) runner_dopair_recurse(r, ci, b->progeny[k], loop);
  } else {
    loop->pair(r, a, b);
  }
}

void runner_doself_recurse(struct runner *r, int c, const struct runner_leaf_loop *loop) {
  const struct cell *cell = &r->e->s.cells[c];
  if (cell->count == 0 || (r->e->bins && cell->nactive == 0)) return;
  if (!cell->split) {
    loop->self(r, cell);
    return;
  }
  for (int k = 0; k < cell->nprogeny; k++) {
    runner_doself_recurse(r, cell->progeny[k], loop);
    for (int l = k + 1; l < cell->nprogeny; l++)
      runner_dopair_recurse(r, cell->progeny[k], cell->progeny[l], loop);
  }
}

void runner_box_of(const struct refsph_engine *e, const int *list, int n, struct cell *box) {
  memset(box, 0, sizeof *box);
  if (n == 0) return;
  double lo[3], hi[3], h_max = 0.0;
  for (int a = 0; a < 3; a++) lo[a] = hi[a] = e->s.parts[list[0]].x[a];
  for (int l = 0; l < n; l++) {
    const struct part *p = &e->s.parts[list[l]];
    for (int a = 0; a < 3; a++) {
      lo[a] = fmin(lo[a], p->x[a]);
      hi[a] = fmax(hi[a], p->x[a]);
    }
    h_max = fmax(h_max, p->h);
  }
  for (int a = 0; a < 3; a++) {
    box->loc[a] = lo[a];
    box->width[a] = hi[a] - lo[a];
  }
  box->h_max = h_max;
}

int runner_groups(const struct refsph_engine *e, const int *list, int n, int *out,
                  int start[RUNNER_MAX_GROUPS + 1]) {
  start[0] = 0;
  if (n < RUNNER_GROUP_MIN) {
    for (int l = 0; l < n; l++) out[l] = list[l];
    start[1] = n;
    return 1;
  }
  struct cell box;
  runner_box_of(e, list, n, &box);
  double mid[3];
  for (int a = 0; a < 3; a++) mid[a] = box.loc[a] + 0.5 * box.width[a];
  /* Octant o (bit a: upper half along axis a), a counting sort that keeps list order. */
  int count[RUNNER_MAX_GROUPS] = {0};
  for (int l = 0; l < n; l++) {
    const double *x = e->s.parts[list[l]].x;
    int o = 0;
    for (int a = 0; a < e->s.geom.dim; a++) o |= (x[a] >= mid[a]) << a;
    count[o]++;
  }
  int ng = 0, pos[RUNNER_MAX_GROUPS];
  for (int o = 0, at = 0; o < RUNNER_MAX_GROUPS; o++) {
    pos[o] = at;
    at += count[o];
  }
  for (int l = 0; l < n; l++) {
    const double *x = e->s.parts[list[l]].x;
    int o = 0;
    for (int a = 0; a < e->s.geom.dim; a++) o |= (x[a] >= mid[a]) << a;
    out[pos[o]++] = list[l];
  }
  for (int o = 0, at = 0; o < RUNNER_MAX_GROUPS; o++) {
    if (count[o] == 0) continue;
    at += count[o];
    start[++ng] = at;
  }
  return ng;
}

void runner_active_box(const struct refsph_engine *e, const struct cell *other,
                       struct cell *box, double *reach) {
  memset(box, 0, sizeof *box);
  *reach = -1.0;
  if (other->nactive == 0) return;
  for (int a = 0; a < 3; a++) {
    box->loc[a] = other->act_lo[a];
    box->width[a] = other->act_hi[a] - other->act_lo[a];
  }
  *reach = e->kernel.gamma * other->h_max;
}

void runner_pair_setup(const struct refsph_engine *e, const struct cell *ci,
                       const struct cell *cj, struct runner_pair_setup *ps) {
  ps->reach_i = ps->reach_j = 0.0;
  ps->act_ci = ps->act_cj = NULL;
  if (e->bins) {
    runner_active_box(e, ci, &ps->act_i, &ps->reach_i);
    runner_active_box(e, cj, &ps->act_j, &ps->reach_j);
    ps->act_ci = &ps->act_i;
    ps->act_cj = &ps->act_j;
  }
  runner_frame_of(e, ci, cj, &ps->f);
  ps->wrap = !ps->f.ok;
}

void runner_frame_of(const struct refsph_engine *e, const struct cell *a, const struct cell *b,
                     struct runner_frame *f) {
  const struct cell_geom *g = &e->s.geom;
  f->ok = 1;
  for (int k = 0; k < 3; k++) {
    f->ref[k] = a->loc[k] + 0.5 * a->width[k];
    if (k >= g->dim) continue;
    const double cb = b->loc[k] + 0.5 * b->width[k];
    const double ext_a = 0.5 * a->width[k] + a->dx_max;
    const double ext_b = fabs(cell_wrap(cb - f->ref[k], g->box[k], g->half[k])) +
                         0.5 * b->width[k] + b->dx_max;
    /* A relative margin keeps rounding on the safe side (as cell_within does). */
    if ((ext_a + ext_b) * (1.0 + 1e-10) >= g->half[k]) f->ok = 0;
  }
}

/** @brief Free a cache's arrays. */
static void runner_cache_clean(struct cache *c) {
  free(c->idx);
  free(c->x);
  free(c->y);
  free(c->z);
  free(c->vx);
  free(c->vy);
  free(c->vz);
  free(c->m);
  free(c->H2);
  free(c->Hinv);
  free(c->bin);
  free(c->active);
  free(c->act);
  free(c->dacc);
  free(c->fin);
  free(c->facc);
  memset(c, 0, sizeof *c);
}

/** @brief Allocate a cache for @p cap particles. @return 0 or REFSPH_ENOMEM */
static int runner_cache_init(struct cache *c, int cap) {
  const size_t n = (size_t)(cap > 0 ? cap : 1);
  runner_cache_clean(c);
  c->idx = malloc(n * sizeof *c->idx);
  c->x = malloc(n * sizeof *c->x);
  c->y = malloc(n * sizeof *c->y);
  c->z = malloc(n * sizeof *c->z);
  c->vx = malloc(n * sizeof *c->vx);
  c->vy = malloc(n * sizeof *c->vy);
  c->vz = malloc(n * sizeof *c->vz);
  c->m = malloc(n * sizeof *c->m);
  c->H2 = malloc(n * sizeof *c->H2);
  c->Hinv = malloc(n * sizeof *c->Hinv);
  c->bin = malloc(n * sizeof *c->bin);
  c->active = malloc(n * sizeof *c->active);
  c->act = malloc(n * sizeof *c->act);
  c->dacc = malloc(n * sizeof *c->dacc);
  c->fin = malloc(n * sizeof *c->fin);
  c->facc = malloc(n * sizeof *c->facc);
  if (!c->idx || !c->x || !c->y || !c->z || !c->vx || !c->vy || !c->vz || !c->m || !c->H2 ||
      !c->Hinv || !c->bin || !c->active || !c->act || !c->dacc || !c->fin || !c->facc) {
    runner_cache_clean(c);
    return REFSPH_ENOMEM;
  }
  c->cap = cap;
  return REFSPH_OK;
}

/** @brief Free the runner's scratch arrays (not the caches) and zero their pointers. */
static void runner_scratch_free(struct runner *r) {
  free(r->list);
  free(r->list_wide);
  free(r->left);
  free(r->right);
  free(r->fin);
  free(r->facc);
  free(r->r2);
  free(r->cand);
  free(r->group);
  free(r->reach);
  free(r->H2);
  free(r->Hinv);
  free(r->resum);
  r->r2 = r->reach = r->H2 = r->Hinv = NULL;
  r->cand = r->resum = r->group = NULL;
  r->list = r->list_wide = NULL;
  r->left = r->right = NULL;
  r->fin = NULL;
  r->facc = NULL;
  r->scratch_cap = 0;
}

int runner_reserve(struct runner *r, int cap) {
  if (cap <= r->scratch_cap) return REFSPH_OK;
  const size_t n = (size_t)cap;
  runner_scratch_free(r);
  r->reach = malloc(n * sizeof *r->reach);
  r->H2 = malloc(n * sizeof *r->H2);
  r->Hinv = malloc(n * sizeof *r->Hinv);
  r->resum = calloc(n, sizeof *r->resum);
  r->r2 = malloc(n * sizeof *r->r2);
  r->cand = malloc(n * sizeof *r->cand);
  r->group = malloc(n * sizeof *r->group);
  r->list = malloc(n * sizeof *r->list);
  r->list_wide = malloc(n * sizeof *r->list_wide);
  r->left = malloc(n * sizeof *r->left);
  r->right = malloc(n * sizeof *r->right);
  r->fin = malloc(n * sizeof *r->fin);
  r->facc = malloc(n * sizeof *r->facc);
  if (!r->list || !r->list_wide || !r->left || !r->right || !r->fin || !r->facc || !r->r2 ||
      !r->cand || !r->group || !r->reach || !r->H2 || !r->Hinv || !r->resum)
    goto fail;
  if (runner_cache_init(&r->ci, cap) != REFSPH_OK) goto fail;
  if (runner_cache_init(&r->cj, cap) != REFSPH_OK) goto fail;
  r->scratch_cap = cap;
  return REFSPH_OK;

fail:
  runner_clean(r);
  return REFSPH_ENOMEM;
}

void runner_clean(struct runner *r) {
  if (r == NULL) return;
  runner_cache_clean(&r->ci);
  runner_cache_clean(&r->cj);
  runner_scratch_free(r);
  free(r->ngb);
  r->ngb = NULL;
  r->nngb = r->ngb_cap = 0;
}

void runner_run_task(void *ctx, int runner, struct task *t) {
  struct refsph_engine *e = ctx;
  struct runner *r = &e->runners[runner];
  switch (t->type) {
    case task_type_self:
      if (t->subtype == task_subtype_density)
        runner_doself_density(r, t->ci);
      else
        runner_doself_force(r, t->ci);
      break;
    case task_type_pair:
      if (t->subtype == task_subtype_density)
        runner_dopair_density(r, t->ci, t->cj);
      else
        runner_dopair_force(r, t->ci, t->cj);
      break;
    case task_type_ghost:
      runner_do_ghost(r, t->ci);
      break;
    case task_type_gather:
      if (t->subtype == task_subtype_density) {
        /* The cell's active particles (all of them in global mode). */
        const struct cell *c = &e->s.cells[t->ci];
        int n = 0;
        for (int i = 0; i < c->count; i++)
          if (engine_part_active(e, &e->s.parts[c->offset + (size_t)i]))
            r->list[n++] = (int)c->offset + i;
        runner_gather_density(r, t->ci, r->list, n, 0);
      } else if (t->subtype == task_subtype_limiter) {
        runner_do_limiter(r, t->ci);
      } else {
        runner_gather_force(r, t->ci);
      }
      break;
    default:
      break;
  }
}
