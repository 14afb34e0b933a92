/**
 * @file runner_density.c
 * @brief Density loop (loop 1, equations.md §2): symmetric self/pair tasks with
 * recursion into sub-cells, the deterministic gather over a cell's neighbours, and the
 * wide search for a particle whose search radius outgrew the cells.
 */
#include <math.h>
#include <stdlib.h>
#include <string.h>

#include "engine.h"
#include "runner.h"

/** @brief Zero a density accumulator. */
static void runner_density_zero(struct part_density *d) { memset(d, 0, sizeof *d); }

/** @brief Add accumulator @p a to particle @p p's raw density sums. */
static void runner_density_add(struct part *p, const struct part_density *a) {
  struct part_density *d = &p->density;
  d->rho += a->rho;
  d->rho_dh += a->rho_dh;
  d->wcount += a->wcount;
  d->wcount_dh += a->wcount_dh;
  d->div_v += a->div_v;
  for (int k = 0; k < 3; k++) d->rot_v[k] += a->rot_v[k];
  d->nngb += a->nngb;
}

/**
 * @brief Copy the particles of @p cell that may interact with box @p other into @p c:
 * those within max(own H, @p reach) + @p grow of it (all if other is NULL).
 * @param own_h 0 for a gather, which must not read the h of the cached particles
 * (their cell's ghost may be changing it): they are kept if within reach + grow, with
 * H² = 0 and no 1/H, activity or accumulators (the gathers' sums are the particle's)
 * @param act bins pair leaves: the other side's active box (runner_active_box) and
 * its reach @p act_reach, or NULL: an inactive particle meets only active ones, so
 * one beyond it is left out (it would add to no kept sum; the order is unchanged)
 * @param f the loop's frame: positions are cached as their images in it
 */
static void runner_cache_density(const struct refsph_engine *e, struct cache *c,
                                 const struct cell *cell, const struct cell *other,
                                 double reach, double grow, int own_h,
                                 const struct cell *act, double act_reach,
                                 const struct runner_frame *f) {
  const struct cell_geom *g = &e->s.geom;
  const struct part *parts = e->s.parts + cell->offset;
  const double gamma = e->kernel.gamma;
  int n = 0, nact = 0;
  for (int i = 0; i < cell->count; i++) {
    const struct part *p = &parts[i];
    const double H = own_h ? gamma * p->h : 0.0;
    if (other != NULL &&
        !cell_within(cell_point_dist2(&e->s.geom, other, p->x), refsph_fmax(H, reach) + grow))
      continue;
    const int active = engine_part_active(e, p);
    if (act != NULL && !active &&
        (act_reach < 0.0 ||
         !cell_within(cell_point_dist2(&e->s.geom, act, p->x), refsph_fmax(H, act_reach))))
      continue;
    c->idx[n] = (int)cell->offset + i;
    c->x[n] = runner_frame_x(f, g, 0, p->x[0]);
    c->y[n] = runner_frame_x(f, g, 1, p->x[1]);
    c->z[n] = runner_frame_x(f, g, 2, p->x[2]);
    c->vx[n] = p->v_pred[0];
    c->vy[n] = p->v_pred[1];
    c->vz[n] = p->v_pred[2];
    c->m[n] = p->m;
    c->H2[n] = H * H;
    if (own_h) {  /* a pair loop's: a gather has no sums in the cache */
      c->Hinv[n] = 1.0 / H;
      c->active[n] = active;
      if (active) c->act[nact++] = n;
      runner_density_zero(&c->dacc[n]);
    }
    n++;
  }
  c->n = n;
  c->nact = nact;
}

/** @brief One cached pair at squared distance @p r2 within reach: the symmetric sums. */
static inline void runner_density_pair_at(const struct kernel *k, const struct cell_geom *g,
                                          const struct cache *a, int i, struct cache *b, int j,
                                          double r2, int wrap, struct part_density *ai) {
  const double dx[3] = {runner_sep(g, 0, a->x[i], b->x[j], wrap),
                        runner_sep(g, 1, a->y[i], b->y[j], wrap),
                        runner_sep(g, 2, a->z[i], b->z[j], wrap)};
  const double dv[3] = {a->vx[i] - b->vx[j], a->vy[i] - b->vy[j], a->vz[i] - b->vz[j]};
  iact_density(k, r2, dx, dv, a->m[i], b->m[j], a->H2[i], b->H2[j], a->Hinv[i], b->Hinv[j],
               ai, &b->dacc[j]);
}

/** @brief One cached pair: the symmetric density sums if they interact. */
static inline void runner_density_pair(const struct kernel *k, const struct cell_geom *g,
                                       const struct cache *a, int i, struct cache *b, int j,
                                       int wrap, struct part_density *ai) {
  const double dx = runner_sep(g, 0, a->x[i], b->x[j], wrap),
               dy = runner_sep(g, 1, a->y[i], b->y[j], wrap),
               dz = runner_sep(g, 2, a->z[i], b->z[j], wrap);
  const double r2 = dx * dx + dy * dy + dz * dz;
  if (r2 >= a->H2[i] && r2 >= b->H2[j]) return;
  runner_density_pair_at(k, g, a, i, b, j, r2, wrap, ai);
}

/**
 * @brief Particle @p i of cache @p a against the entries [@p from, @p to) of cache @p b:
 * the entries within reach first (runner_candidates), then the pair terms, in order.
 */
static inline void runner_density_row(struct runner *r, const struct cache *a, int i,
                                      struct cache *b, int from, int to, int wrap,
                                      struct part_density *ai) {
  const struct kernel *k = &r->e->kernel;
  const struct cell_geom *g = &r->e->s.geom;
  const int n = runner_candidates(g, b, from, to, a->x[i], a->y[i], a->z[i], a->H2[i], wrap,
                                  r->r2, r->cand);
  for (int l = 0; l < n; l++) {
    const int j = r->cand[l];
    runner_density_pair_at(k, g, a, i, b, j, r->r2[j], wrap, ai);
  }
}

/** @brief Symmetric density sums of a leaf with itself (self term included). */
static void runner_doself_density_leaf(struct runner *r, const struct cell *cell) {
  const struct refsph_engine *e = r->e;
  const struct kernel *k = &e->kernel;
  const struct cell_geom *g = &e->s.geom;
  struct cache *c = &r->ci;
  struct runner_frame f;
  runner_frame_of(e, cell, cell, &f);
  const int wrap = !f.ok;
  runner_cache_density(e, c, cell, NULL, 0.0, 0.0, 1, NULL, 0.0, &f);
  /* Only pairs with an active particle count (every pair in global mode). An inactive
   * a meets only the active b > a (from c->act, q the first of them): the pairs are
   * visited in the same order as by the full double loop, so every sum that is kept
   * is rounded the same, and the work is O(active x count), not O(count^2). */
  int q = 0;
  for (int a = 0; a < c->n; a++) {
    struct part_density acc = c->dacc[a];
    iact_density_self(k, c->m[a], &acc);
    while (q < c->nact && c->act[q] <= a) q++;
    if (c->active[a]) {
      runner_density_row(r, c, a, c, a + 1, c->n, wrap, &acc);
    } else {
      for (int l = q; l < c->nact; l++)
        runner_density_pair(k, g, c, a, c, c->act[l], wrap, &acc);
    }
    c->dacc[a] = acc;
  }
  /* Only active particles take their sums (all in global mode). */
  for (int a = 0; a < c->n; a++)
    if (c->active[a]) runner_density_add(&e->s.parts[c->idx[a]], &c->dacc[a]);
}

/** @brief Symmetric density sums between two leaves. */
static void runner_dopair_density_leaf(struct runner *r, const struct cell *ci,
                                       const struct cell *cj) {
  const struct refsph_engine *e = r->e;
  const struct kernel *k = &e->kernel;
  const struct cell_geom *g = &e->s.geom;
  const double gamma = k->gamma;
  struct cache *a = &r->ci, *b = &r->cj;
  struct runner_pair_setup ps;
  runner_pair_setup(e, ci, cj, &ps);
  const int wrap = ps.wrap;
  runner_cache_density(e, a, ci, cj, gamma * cj->h_max, cj->dx_max, 1, ps.act_cj, ps.reach_j,
                       &ps.f);
  if (a->n == 0) return;
  runner_cache_density(e, b, cj, ci, gamma * ci->h_max, ci->dx_max, 1, ps.act_ci, ps.reach_i,
                       &ps.f);
  if (b->n == 0) return;
  /* Only pairs with an active particle count: an inactive i meets only b's active j
   * (b->act), in the same order as the full double loop (see the self loop). */
  if (a->nact == 0 && b->nact == 0) return;
  for (int i = 0; i < a->n; i++) {
    struct part_density acc = a->dacc[i];
    if (a->active[i]) {
      runner_density_row(r, a, i, b, 0, b->n, wrap, &acc);
    } else {
      for (int l = 0; l < b->nact; l++)
        runner_density_pair(k, g, a, i, b, b->act[l], wrap, &acc);
    }
    a->dacc[i] = acc;
  }
  for (int i = 0; i < a->n; i++)
    if (a->active[i]) runner_density_add(&e->s.parts[a->idx[i]], &a->dacc[i]);
  for (int j = 0; j < b->n; j++)
    if (b->active[j]) runner_density_add(&e->s.parts[b->idx[j]], &b->dacc[j]);
}

/** The density loop's leaf interactions, for the shared cell-tree recursion. */
static const struct runner_leaf_loop runner_density_leaves = {
    .self = runner_doself_density_leaf, .pair = runner_dopair_density_leaf};

void runner_dopair_density(struct runner *r, int ci, int cj) {
  runner_dopair_recurse(r, ci, cj, &runner_density_leaves);
}

void runner_doself_density(struct runner *r, int c) {
  runner_doself_recurse(r, c, &runner_density_leaves);
}

/** @brief Append a candidate to r->ngb (on no memory: r->ngb_failed, nothing kept). */
static void runner_ngb_push(struct runner *r, int pi, double r2, double mj, const double dx[3],
                            const double dv[3]) {
  if (r->ngb_failed) return;
  if (r->nngb == r->ngb_cap) {
    const size_t cap = r->ngb_cap ? 2 * r->ngb_cap : 4096;
    struct runner_ngb *grown = realloc(r->ngb, cap * sizeof *grown);
    if (grown == NULL) {
      r->ngb_failed = 1;
      return;
    }
    r->ngb = grown;
    r->ngb_cap = cap;
  }
  struct runner_ngb *q = &r->ngb[r->nngb++];
  q->pi = pi;
  q->r2 = r2;
  q->mj = mj;
  for (int a = 0; a < 3; a++) {
    q->dx[a] = dx[a];
    q->dv[a] = dv[a];
  }
}

/**
 * @brief Gather into @p list from one leaf (or recurse), in array order; H_max is the
 * largest search radius (recording: the largest reach) of the list, first the index of
 * tc's first particle.
 */
static void runner_gather_density_rec(struct runner *r, const struct cell *tc, int cb,
                                      const int *list, int n, double H_max, size_t first,
                                      int record) {
  const struct refsph_engine *e = r->e;
  const struct cell *b = &e->s.cells[cb];
  if (b->count == 0) return;
  if (!cell_within(cell_box_dist2(&e->s.geom, tc, b), H_max + tc->dx_max + b->dx_max)) return;
  if (b->split) {
    for (int k = 0; k < b->nprogeny; k++)
      runner_gather_density_rec(r, tc, b->progeny[k], list, n, H_max, first, record);
    return;
  }
  const struct kernel *k = &e->kernel;
  const struct cell_geom *g = &e->s.geom;
  struct cache *c = &r->cj;
  struct runner_frame f;
  runner_frame_of(e, tc, b, &f);
  const int wrap = !f.ok;
  /* Only j within H_max of tc's box (grown by its drift) can be anyone's neighbour. */
  runner_cache_density(e, c, b, tc, H_max + tc->dx_max, 0.0, 0, NULL, 0.0, &f);
  if (c->n == 0) return;
  for (int l = 0; l < n; l++) {
    struct part *pi = &e->s.parts[list[l]];
    const double H = k->gamma * pi->h, H2 = H * H, Hinv = 1.0 / H;
    const double R = record ? r->reach[(size_t)list[l] - first] : H, R2 = R * R;
    if (!cell_within(cell_point_dist2(g, b, pi->x), R + b->dx_max)) continue;
    const double xi[3] = {runner_frame_x(&f, g, 0, pi->x[0]), runner_frame_x(&f, g, 1, pi->x[1]),
                          runner_frame_x(&f, g, 2, pi->x[2])};
    struct part_density acc = pi->density;
    /* The entries within R (c->H2 is 0 here: the test is r² < R²), then the terms. */
    const int ncand = runner_candidates(g, c, 0, c->n, xi[0], xi[1], xi[2], R2, wrap, r->r2,
                                        r->cand);
    for (int q = 0; q < ncand; q++) {
      const int j = r->cand[q];
      if (c->idx[j] == list[l]) continue;
      const double dx[3] = {runner_sep(g, 0, xi[0], c->x[j], wrap),
                            runner_sep(g, 1, xi[1], c->y[j], wrap),
                            runner_sep(g, 2, xi[2], c->z[j], wrap)};
      const double r2 = r->r2[j];
      const double dv[3] = {pi->v_pred[0] - c->vx[j], pi->v_pred[1] - c->vy[j],
                            pi->v_pred[2] - c->vz[j]};
      if (record) runner_ngb_push(r, list[l], r2, c->m[j], dx, dv);
      if (r2 >= H2) continue;
      iact_nonsym_density(k, sqrt(r2), dx, dv, c->m[j], Hinv, &acc);
    }
    pi->density = acc;
  }
}

void runner_gather_density(struct runner *r, int tc, const int *list, int n, int record) {
  if (n == 0) return;
  const struct refsph_engine *e = r->e;
  const struct kernel *k = &e->kernel;
  const size_t first = e->s.cells[tc].offset;
  for (int l = 0; l < n; l++) {
    struct part *p = &e->s.parts[list[l]];
    hydro_init_part(p);
    iact_density_self(k, p->m, &p->density);
  }
  /* By group (runner_groups), each pruned with the box of its particles' current
   * positions (no drift margin: it prunes more than the cell's box and never drops a
   * neighbour; with bins, the few active particles of a cell need only the neighbours
   * around them), so the sums are the same. */
  int start[RUNNER_MAX_GROUPS + 1];
  const int ng = runner_groups(e, list, n, r->group, start);
  const int slot = e->tcell_slot[tc];
  for (int gi = 0; gi < ng; gi++) {
    const int *sub = r->group + start[gi];
    const int m = start[gi + 1] - start[gi];
    double H_max = 0.0;
    for (int l = 0; l < m; l++)
      H_max = fmax(H_max, record ? r->reach[(size_t)sub[l] - first]
                                 : k->gamma * e->s.parts[sub[l]].h);
    struct cell around;
    runner_box_of(e, sub, m, &around);
    for (int q = e->ngb_offset[slot]; q < e->ngb_offset[slot + 1]; q++)
      runner_gather_density_rec(r, &around, e->ngb[q], sub, m, H_max, first, record);
  }
}

void runner_density_from_ngb(struct runner *r, size_t first, const int *list, int n) {
  if (n == 0) return;
  const struct refsph_engine *e = r->e;
  const struct kernel *k = &e->kernel;
  for (int l = 0; l < n; l++) {
    struct part *p = &e->s.parts[list[l]];
    const size_t i = (size_t)list[l] - first;
    const double H = k->gamma * p->h;
    r->H2[i] = H * H;
    r->Hinv[i] = 1.0 / H;
    r->resum[i] = 1;
    hydro_init_part(p);
    iact_density_self(k, p->m, &p->density);
  }
  for (size_t q = 0; q < r->nngb; q++) {
    const struct runner_ngb *c = &r->ngb[q];
    const size_t i = (size_t)c->pi - first;
    if (!r->resum[i] || c->r2 >= r->H2[i]) continue;
    iact_nonsym_density(k, sqrt(c->r2), c->dx, c->dv, c->mj, r->Hinv[i],
                        &e->s.parts[c->pi].density);
  }
  for (int l = 0; l < n; l++) r->resum[(size_t)list[l] - first] = 0;
}

/** @brief Wide search: add the particles of cell @p cb's subtree in reach of @p pi. */
static void runner_density_wide_rec(struct runner *r, int cb, int pi_index,
                                    struct part_density *acc) {
  const struct refsph_engine *e = r->e;
  const struct cell *b = &e->s.cells[cb];
  const struct part *pi = &e->s.parts[pi_index];
  const struct kernel *k = &e->kernel;
  const struct cell_geom *g = &e->s.geom;
  const double H = k->gamma * pi->h;
  if (b->count == 0 || !cell_within(cell_point_dist2(g, b, pi->x), H + b->dx_max)) return;
  if (b->split) {
    for (int q = 0; q < b->nprogeny; q++) runner_density_wide_rec(r, b->progeny[q], pi_index, acc);
    return;
  }
  const double H2 = H * H, Hinv = 1.0 / H;
  for (int j = 0; j < b->count; j++) {
    const int jj = (int)b->offset + j;
    if (jj == pi_index) continue;
    const struct part *pj = &e->s.parts[jj];
    const double dx[3] = {cell_wrap(pi->x[0] - pj->x[0], g->box[0], g->half[0]),
                          cell_wrap(pi->x[1] - pj->x[1], g->box[1], g->half[1]),
                          cell_wrap(pi->x[2] - pj->x[2], g->box[2], g->half[2])};
    const double r2 = dx[0] * dx[0] + dx[1] * dx[1] + dx[2] * dx[2];
    if (r2 >= H2) continue;
    const double dv[3] = {pi->v_pred[0] - pj->v_pred[0], pi->v_pred[1] - pj->v_pred[1],
                          pi->v_pred[2] - pj->v_pred[2]};
    iact_nonsym_density(k, sqrt(r2), dx, dv, pj->m, Hinv, acc);
  }
}

void runner_density_wide(struct runner *r, int pi_index) {
  const struct refsph_engine *e = r->e;
  const struct space *s = &e->s;
  struct part *pi = &s->parts[pi_index];
  const double reach = e->kernel.gamma * pi->h + s->dx_max;
  hydro_init_part(pi);
  struct part_density acc = pi->density;
  iact_density_self(&e->kernel, pi->m, &acc);
  /* The top cells within reach along each axis (all of them if the range wraps). */
  int lo[3] = {0, 0, 0}, len[3] = {1, 1, 1};
  for (int a = 0; a < s->geom.dim; a++) {
    lo[a] = (int)floor((pi->x[a] - reach) / s->width[a]);
    const int hi = (int)floor((pi->x[a] + reach) / s->width[a]);
    len[a] = hi - lo[a] + 1;
    if (len[a] >= s->cdim[a]) {
      lo[a] = 0;
      len[a] = s->cdim[a];
    }
  }
  for (int i = 0; i < len[0]; i++)
    for (int j = 0; j < len[1]; j++)
      for (int l = 0; l < len[2]; l++) {
        const int ijk[3] = {i + lo[0], j + lo[1], l + lo[2]};
        int w[3];
        for (int a = 0; a < 3; a++) w[a] = ((ijk[a] % s->cdim[a]) + s->cdim[a]) % s->cdim[a];
        runner_density_wide_rec(r, (w[0] * s->cdim[1] + w[1]) * s->cdim[2] + w[2], pi_index,
                                &acc);
      }
  pi->density = acc;
}
