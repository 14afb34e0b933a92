/**
 * @file runner_ghost.c
 * @brief The ghost: the smoothing-length solve of equations.md §3, exactly as pinned
 * in docs/conventions.md "Smoothing-length solve", then prepare force.
 *
 * Unconverged particles are re-summed as a batch over the cell's neighbour cells.
 * A particle whose trial search radius no longer fits the cells (γ h beyond the
 * top cell's coverage) is re-summed by a wide search over every top cell in reach,
 * so no neighbour is ever missed; if a final radius is beyond the coverage, the
 * engine rebuilds the cells and redoes the force loop (engine.c).
 */
#include <math.h>

#include "engine.h"
#include "runner.h"
#include "timeline.h"

/** @brief x^(1/d) for d = 1, 2, 3. */
static double runner_root_dim(int d, double x) {
  return d == 1 ? x : d == 2 ? sqrt(x) : cbrt(x);
}

int runner_ghost_update(const struct hydro_props *hp, const struct part *p, double *left,
                        double *right, double *h_new) {
  const int d = hp->dim;
  const double h_old = p->h;
  const double n = p->density.wcount, n_dh = p->density.wcount_dh;
  const double hd = kernel_pow_dim(d, h_old);
  const double hd1 = d == 1 ? 1.0 : d == 2 ? h_old : h_old * h_old;
  const double F = hd * n - hp->eta_d;
  const double Fp = hd * n_dh + d * hd1 * n;
  double h;
  if (p->density.nngb == 0) {
    /* No neighbour: double h (conventions step 2). */
    h = fmin(2.0 * h_old, hp->h_max);
  } else {
    if ((h_old >= hp->h_max && F < 0.0) || (h_old <= hp->h_min && F > 0.0)) return 1;
    if (F < 0.0) *left = fmax(*left, h_old);
    if (F > 0.0) *right = fmin(*right, h_old);
    const double step = F / Fp;
    if (Fp == 0.0 || !isfinite(step))
      h = F < 0.0 ? 2.0 * h_old : 0.5 * h_old;
    else
      h = h_old - step;
    if (h < 0.5 * h_old) h = 0.5 * h_old;
    if (h > 2.0 * h_old) h = 2.0 * h_old;
    if (h < *left) h = *left;
    if (h > *right) h = *right;
  }
  if (fabs(h - h_old) <= hp->h_tolerance * h_old) return 1;
  if ((h == *left && h_old == *right) || (h_old == *left && h == *right))
    h = runner_root_dim(d, 0.5 * (kernel_pow_dim(d, *left) + kernel_pow_dim(d, *right)));
  *h_new = h;
  return 0;
}

void runner_do_ghost(struct runner *r, int tc) {
  struct refsph_engine *e = r->e;
  const struct hydro_props *hp = &e->hp;
  const struct kernel *k = &e->kernel;
  struct cell *cell = &e->s.cells[tc];
  struct part *parts = e->s.parts;
  const int first = (int)cell->offset, count = cell->count;
  const double coverage = space_coverage(&e->s, tc);
  double half_min = INFINITY;
  for (int a = 0; a < hp->dim; a++) half_min = fmin(half_min, e->s.geom.half[a]);

  /* The cell's active particles (all of them in global mode). */
  int n = 0;
  for (int i = 0; i < count; i++) {
    if (!engine_part_active(e, &parts[first + i])) continue;
    r->list[n++] = first + i;
    r->left[i] = hp->h_min;
    r->right[i] = hp->h_max;
    r->reach[i] = 0.0;
    parts[first + i].h_unconverged = 0;
  }
  int iter = 1;
  r->nngb = 0;
  r->ngb_failed = 0;
  while (n > 0) {
    int m = 0, nwide = 0;
    for (int l = 0; l < n; l++) {
      const int pi = r->list[l];
      struct part *p = &parts[pi];
      hydro_end_density(k, p);
      double h_new;
      if (runner_ghost_update(hp, p, &r->left[pi - first], &r->right[pi - first], &h_new))
        continue;
      if (iter == hp->max_h_iterations) {
        p->h_unconverged = engine_ghost_unconverged;
        atomic_store_explicit(&e->ghost_failed, 1, memory_order_relaxed);
        continue;
      }
      p->h = h_new;
      if (k->gamma * h_new > coverage)
        r->list_wide[nwide++] = pi;
      else
        r->list[m++] = pi;
    }
    if (m + nwide == 0) break;
    iter++;
    /* Re-sum at the new h: the first time a batch over the cell's neighbours that also
     * records each particle's candidates within RUNNER_NGB_REACH of its radius; then,
     * from those candidates where the radius is still within that reach (the Newton
     * steps after the first are small), else another batch; or the wide search. */
    if (iter == 2) {
      for (int l = 0; l < m; l++)
        r->reach[r->list[l] - first] = RUNNER_NGB_REACH * k->gamma * parts[r->list[l]].h;
      runner_gather_density(r, tc, r->list, m, 1);
      if (r->ngb_failed)
        for (int l = 0; l < m; l++) r->reach[r->list[l] - first] = 0.0;
    } else {
      /* Those within reach to the front of r->list, the others after the wide ones in
       * r->list_wide (nwide + m <= count), then back behind them. */
      int nfrom = 0, ngather = 0;
      int *again = r->list_wide + nwide;
      for (int l = 0; l < m; l++) {
        const int pi = r->list[l];
        if (k->gamma * parts[pi].h <= r->reach[pi - first])
          r->list[nfrom++] = pi;
        else
          again[ngather++] = pi;
      }
      runner_density_from_ngb(r, (size_t)first, r->list, nfrom);
      runner_gather_density(r, tc, again, ngather, 0);
      for (int l = 0; l < ngather; l++) r->list[nfrom + l] = again[l];
    }
    for (int w = 0; w < nwide; w++) {
      runner_density_wide(r, r->list_wide[w]);
      r->list[m + w] = r->list_wide[w];
    }
    n = m + nwide;
  }
  /* Statistics: re-summations beyond the density loop's first sum. */
  if (iter - 1 > r->h_iterations) r->h_iterations = iter - 1;

  for (int i = 0; i < count; i++) {
    struct part *p = &parts[first + i];
    if (!engine_part_active(e, p)) continue;
    /* Trial radii may exceed L/2 (each neighbour still counts once, by its nearest
     * image); the solved one may not (conventions.md "Neighbours and geometry"). */
    if (k->gamma * p->h >= half_min) {
      p->h_unconverged = engine_ghost_too_large;
      atomic_store_explicit(&e->ghost_failed, 1, memory_order_relaxed);
    }
    hydro_prepare_force(hp, p);
    iact_force_in(k, p, &p->fin);
    p->min_ngb = TIMELINE_NO_BIN;
    if (k->gamma * p->h > coverage) atomic_store_explicit(&e->ghost_outgrown, 1, memory_order_relaxed);
  }
  space_cell_h_max(&e->s, tc);
}
