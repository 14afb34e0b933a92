/**
 * @file runner_force.c
 * @brief Force loop (loop 2, equations.md §4): symmetric self/pair tasks with
 * recursion into sub-cells, and the deterministic gather over a cell's neighbours.
 * Pairs interact when 0 < r < max(H_i, H_j).
 */
#include <math.h>
#include <string.h>

#include "engine.h"
#include "runner.h"
#include "timeline.h"

/** @brief Add accumulator @p a to particle @p p's force sums. */
static void runner_force_add(struct part *p, const struct force_acc *a) {
  struct part_force *f = &p->force;
  for (int k = 0; k < 3; k++) f->a_hydro[k] += a->a[k];
  f->u_dt += a->u_dt;
  f->h_dt += a->h_dt;
  f->v_sig = refsph_fmax(f->v_sig, a->v_sig);
  if (a->min_ngb < p->min_ngb) p->min_ngb = a->min_ngb;
}

/** @brief A zeroed force accumulator (no neighbour bin yet). */
static inline void runner_force_acc_zero(struct force_acc *a) {
  memset(a, 0, sizeof *a);
  a->min_ngb = TIMELINE_NO_BIN;
}

/** @brief The neighbour rule: note a force neighbour's bin @p b (bins > 0 only). */
static inline void runner_force_ngb_bin(struct force_acc *a, int b) {
  if (b > 0 && b < a->min_ngb) a->min_ngb = b;
}

/**
 * @brief Copy the particles of @p cell that may interact with box @p other (within
 * max(own H, @p reach) + @p grow of it; all if other is NULL) into @p c.
 * @param act bins pair leaves: the other side's active box (runner_active_box) and
 * its reach @p act_reach, or NULL: an inactive particle meets only active ones, so
 * one beyond it is left out. It would interact with nothing, so the other sums and
 * their order are unchanged.
 * @param f the loop's frame: positions are cached as their images in it
 * @param sums 1 for a pair loop (zeroed accumulators, activity); 0 for a gather
 */
static void runner_cache_force(const struct refsph_engine *e, struct cache *c,
                               const struct cell *cell, const struct cell *other, double reach,
                               double grow, const struct cell *act, double act_reach,
                               const struct runner_frame *f, int sums) {
  const struct cell_geom *g = &e->s.geom;
  const struct part *parts = e->s.parts + cell->offset;
  int n = 0, nact = 0;
  for (int i = 0; i < cell->count; i++) {
    const struct part *p = &parts[i];
    const double H = p->fin.H;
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
    c->H2[n] = H * H;
    c->bin[n] = p->time_bin;
    c->fin[n] = p->fin;
    if (sums) {  /* a pair loop's: a gather has no sums in the cache */
      c->active[n] = active;
      if (active) c->act[nact++] = n;
      runner_force_acc_zero(&c->facc[n]);
    }
    n++;
  }
  c->n = n;
  c->nact = nact;
}

/** @brief One cached pair at squared distance @p r2 within reach: the symmetric force. */
static inline void runner_force_pair_at(const struct kernel *k, const struct cell_geom *g,
                                        struct cache *a, int i, struct cache *b, int j,
                                        double r2, int wrap, struct force_acc *ai) {
  if (r2 == 0.0) return;
  const double dx[3] = {runner_sep(g, 0, a->x[i], b->x[j], wrap),
                        runner_sep(g, 1, a->y[i], b->y[j], wrap),
                        runner_sep(g, 2, a->z[i], b->z[j], wrap)};
  const double dv[3] = {a->vx[i] - b->vx[j], a->vy[i] - b->vy[j], a->vz[i] - b->vz[j]};
  iact_force(k, r2, dx, dv, &a->fin[i], &b->fin[j], ai, &b->facc[j]);
  runner_force_ngb_bin(ai, b->bin[j]);
  runner_force_ngb_bin(&b->facc[j], a->bin[i]);
}

/** @brief One cached pair of particles: the symmetric force if they interact. */
static inline void runner_force_pair(const struct kernel *k, const struct cell_geom *g,
                                     struct cache *a, int i, struct cache *b, int j, int wrap,
                                     struct force_acc *ai) {
  const double dx = runner_sep(g, 0, a->x[i], b->x[j], wrap),
               dy = runner_sep(g, 1, a->y[i], b->y[j], wrap),
               dz = runner_sep(g, 2, a->z[i], b->z[j], wrap);
  const double r2 = dx * dx + dy * dy + dz * dz;
  if (r2 >= a->H2[i] && r2 >= b->H2[j]) return;
  runner_force_pair_at(k, g, a, i, b, j, r2, wrap, ai);
}

/**
 * @brief Particle @p i of cache @p a against the entries [@p from, @p to) of cache @p b:
 * the entries within reach first (runner_candidates), then the pair terms, in order.
 */
static inline void runner_force_row(struct runner *r, struct cache *a, int i, struct cache *b,
                                    int from, int to, int wrap, struct force_acc *ai) {
  const struct kernel *k = &r->e->kernel;
  const struct cell_geom *g = &r->e->s.geom;
  const int n = runner_candidates(g, b, from, to, a->x[i], a->y[i], a->z[i], a->H2[i], wrap,
                                  r->r2, r->cand);
  for (int l = 0; l < n; l++) {
    const int j = r->cand[l];
    runner_force_pair_at(k, g, a, i, b, j, r->r2[j], wrap, ai);
  }
}

/** @brief Symmetric force sums of a leaf with itself. */
static void runner_doself_force_leaf(struct runner *r, const struct cell *cell) {
  const struct refsph_engine *e = r->e;
  struct cache *c = &r->ci;
  struct runner_frame f;
  runner_frame_of(e, cell, cell, &f);
  const int wrap = !f.ok;
  runner_cache_force(e, c, cell, NULL, 0.0, 0.0, NULL, 0.0, &f, 1);
  /* Only pairs with an active particle count (every pair in global mode): an inactive
   * i meets only the active j > i (c->act from q), in the order of the full double
   * loop, so the kept sums round the same; O(active x count) work. */
  int q = 0;
  for (int i = 0; i < c->n; i++) {
    struct force_acc acc = c->facc[i];
    while (q < c->nact && c->act[q] <= i) q++;
    if (c->active[i]) {
      runner_force_row(r, c, i, c, i + 1, c->n, wrap, &acc);
    } else {
      for (int l = q; l < c->nact; l++)
        runner_force_pair(&e->kernel, &e->s.geom, c, i, c, c->act[l], wrap, &acc);
    }
    c->facc[i] = acc;
  }
  /* Only active particles take their sums (all in global mode): no reaction on others. */
  for (int i = 0; i < c->n; i++)
    if (c->active[i]) runner_force_add(&e->s.parts[c->idx[i]], &c->facc[i]);
}

/** @brief Symmetric force sums between two leaves. */
static void runner_dopair_force_leaf(struct runner *r, const struct cell *ci,
                                     const struct cell *cj) {
  const struct refsph_engine *e = r->e;
  const double gamma = e->kernel.gamma;
  struct cache *a = &r->ci, *b = &r->cj;
  struct runner_pair_setup ps;
  runner_pair_setup(e, ci, cj, &ps);
  const int wrap = ps.wrap;
  runner_cache_force(e, a, ci, cj, gamma * cj->h_max, cj->dx_max, ps.act_cj, ps.reach_j, &ps.f,
                     1);
  if (a->n == 0) return;
  runner_cache_force(e, b, cj, ci, gamma * ci->h_max, ci->dx_max, ps.act_ci, ps.reach_i, &ps.f,
                     1);
  if (b->n == 0) return;
  /* An inactive i meets only b's active j (b->act), in the full loop's order. */
  if (a->nact == 0 && b->nact == 0) return;
  for (int i = 0; i < a->n; i++) {
    struct force_acc acc = a->facc[i];
    if (a->active[i]) {
      runner_force_row(r, a, i, b, 0, b->n, wrap, &acc);
    } else {
      for (int l = 0; l < b->nact; l++)
        runner_force_pair(&e->kernel, &e->s.geom, a, i, b, b->act[l], wrap, &acc);
    }
    a->facc[i] = acc;
  }
  for (int i = 0; i < a->n; i++)
    if (a->active[i]) runner_force_add(&e->s.parts[a->idx[i]], &a->facc[i]);
  for (int j = 0; j < b->n; j++)
    if (b->active[j]) runner_force_add(&e->s.parts[b->idx[j]], &b->facc[j]);
}

/** The force loop's leaf interactions, for the shared cell-tree recursion. */
static const struct runner_leaf_loop runner_force_leaves = {
    .self = runner_doself_force_leaf, .pair = runner_dopair_force_leaf};

void runner_dopair_force(struct runner *r, int ci, int cj) {
  runner_dopair_recurse(r, ci, cj, &runner_force_leaves);
}

void runner_doself_force(struct runner *r, int c) {
  runner_doself_recurse(r, c, &runner_force_leaves);
}

/**
 * @brief Gather the force on the particles @p list (@p n of them, active, of task cell
 * @p tc) from one leaf (or recurse); @p box bounds them for the pruning.
 */
static void runner_gather_force_rec(struct runner *r, const struct cell *tc,
                                    const struct cell *box, int cb, const int *list, int n) {
  const struct refsph_engine *e = r->e;
  const struct cell *b = &e->s.cells[cb];
  const struct kernel *k = &e->kernel;
  const struct cell_geom *g = &e->s.geom;
  if (b->count == 0) return;
  const double reach = k->gamma * fmax(box->h_max, b->h_max) + box->dx_max + b->dx_max;
  if (!cell_within(cell_box_dist2(g, box, b), reach)) return;
  if (b->split) {
    for (int q = 0; q < b->nprogeny; q++)
      runner_gather_force_rec(r, tc, box, b->progeny[q], list, n);
    return;
  }
  struct cache *c = &r->cj;
  struct runner_frame f;
  runner_frame_of(e, box, b, &f);
  const int wrap = !f.ok;
  runner_cache_force(e, c, b, box, k->gamma * box->h_max, box->dx_max, NULL, 0.0, &f, 0);
  if (c->n == 0) return;
  const double H_b = k->gamma * b->h_max;
  for (int q = 0; q < n; q++) {
    const int pi_index = list[q];
    const int l = pi_index - (int)tc->offset;
    const struct part *pi = &e->s.parts[pi_index];
    const struct force_in *fi = &r->fin[l];
    if (!cell_within(cell_point_dist2(g, b, pi->x), refsph_fmax(fi->H, H_b) + b->dx_max)) continue;
    const double H2i = fi->H * fi->H;
    const double xi[3] = {runner_frame_x(&f, g, 0, pi->x[0]), runner_frame_x(&f, g, 1, pi->x[1]),
                          runner_frame_x(&f, g, 2, pi->x[2])};
    struct force_acc acc = r->facc[l];
    const int ncand = runner_candidates(g, c, 0, c->n, xi[0], xi[1], xi[2], H2i, wrap, r->r2,
                                        r->cand);
    for (int s = 0; s < ncand; s++) {
      const int j = r->cand[s];
      const double r2 = r->r2[j];
      if (c->idx[j] == pi_index || r2 == 0.0) continue;
      const double dx[3] = {runner_sep(g, 0, xi[0], c->x[j], wrap),
                            runner_sep(g, 1, xi[1], c->y[j], wrap),
                            runner_sep(g, 2, xi[2], c->z[j], wrap)};
      const double dv[3] = {pi->v_pred[0] - c->vx[j], pi->v_pred[1] - c->vy[j],
                            pi->v_pred[2] - c->vz[j]};
      iact_nonsym_force(k, r2, dx, dv, fi, &c->fin[j], &acc);
      runner_force_ngb_bin(&acc, c->bin[j]);
    }
    r->facc[l] = acc;
  }
}

void runner_gather_force(struct runner *r, int tc) {
  const struct refsph_engine *e = r->e;
  const struct cell *tcell = &e->s.cells[tc];
  int n = 0;
  for (int l = 0; l < tcell->count; l++) {
    const struct part *p = &e->s.parts[tcell->offset + (size_t)l];
    r->fin[l] = p->fin;
    runner_force_acc_zero(&r->facc[l]);
    if (engine_part_active(e, p)) r->list[n++] = (int)tcell->offset + l;
  }
  /* By group (runner_groups), each pruned with the box of its particles' current
   * positions (never drops a neighbour; bins: only the cell's active particles), so the
   * same pairs, in the same order, are summed for each particle. */
  int start[RUNNER_MAX_GROUPS + 1];
  const int ng = runner_groups(e, r->list, n, r->group, start);
  const int slot = e->tcell_slot[tc];
  for (int gi = 0; gi < ng; gi++) {
    const int *sub = r->group + start[gi];
    const int m = start[gi + 1] - start[gi];
    struct cell box;
    runner_box_of(e, sub, m, &box);
    for (int q = e->ngb_offset[slot]; q < e->ngb_offset[slot + 1]; q++)
      runner_gather_force_rec(r, tcell, &box, e->ngb[q], sub, m);
  }
  for (int q = 0; q < n; q++) {
    struct part *p = &e->s.parts[r->list[q]];
    runner_force_add(p, &r->facc[r->list[q] - (int)tcell->offset]);
  }
}
