/**
 * @file naive.c
 * @brief Brute-force O(N²) density, h solve and force (test references).
 */
#include "naive.h"

#include <math.h>
#include <stdlib.h>

#include "iact.h"
#include "runner.h"

/** @brief Minimum-image difference x_i − x_j. */
static void naive_dx(const struct cell_geom *g, const struct part *pi, const struct part *pj,
                     double dx[3]) {
  for (int a = 0; a < 3; a++) dx[a] = cell_wrap(pi->x[a] - pj->x[a], g->box[a], g->half[a]);
}

void runner_dosum_density_naive(const struct kernel *k, const struct cell_geom *g,
                                struct part *parts, size_t n, size_t i) {
  struct part *pi = &parts[i];
  hydro_init_part(pi);
  iact_density_self(k, pi->m, &pi->density);
  const double H = k->gamma * pi->h, Hinv = 1.0 / H;
  for (size_t j = 0; j < n; j++) {
    if (j == i) continue;
    double dx[3], dv[3];
    naive_dx(g, pi, &parts[j], dx);
    const double r2 = dx[0] * dx[0] + dx[1] * dx[1] + dx[2] * dx[2];
    if (r2 >= H * H) continue;
    for (int a = 0; a < 3; a++) dv[a] = pi->v_pred[a] - parts[j].v_pred[a];
    iact_nonsym_density(k, sqrt(r2), dx, dv, parts[j].m, Hinv, &pi->density);
  }
}

size_t runner_density_naive(const struct hydro_props *hp, const struct kernel *k,
                            const struct cell_geom *g, struct part *parts, size_t n) {
  size_t failed = 0;
  for (size_t i = 0; i < n; i++) {
    struct part *p = &parts[i];
    double left = hp->h_min, right = hp->h_max, h_new;
    int converged = 0;
    for (int iter = 1; iter <= hp->max_h_iterations && !converged; iter++) {
      runner_dosum_density_naive(k, g, parts, n, i);
      hydro_end_density(k, p);
      converged = runner_ghost_update(hp, p, &left, &right, &h_new);
      if (!converged && iter < hp->max_h_iterations) p->h = h_new;
    }
    if (!converged) failed++;
  }
  for (size_t i = 0; i < n; i++) hydro_prepare_force(hp, &parts[i]);
  return failed;
}

void runner_force_naive(const struct hydro_props *hp, const struct kernel *k,
                        const struct cell_geom *g, struct part *parts, size_t n) {
  struct force_in *fin = malloc((n > 0 ? n : 1) * sizeof *fin);
  if (fin == NULL) return;
  for (size_t i = 0; i < n; i++) iact_force_in(k, &parts[i], &fin[i]);
  for (size_t i = 0; i < n; i++) {
    struct part *pi = &parts[i];
    struct force_acc acc = {{0.0, 0.0, 0.0}, 0.0, 0.0, 0.0, 0};
    for (size_t j = 0; j < n; j++) {
      if (j == i) continue;
      double dx[3], dv[3];
      naive_dx(g, pi, &parts[j], dx);
      const double r2 = dx[0] * dx[0] + dx[1] * dx[1] + dx[2] * dx[2];
      const double Hm = fmax(fin[i].H, fin[j].H);
      if (r2 == 0.0 || r2 >= Hm * Hm) continue;
      for (int a = 0; a < 3; a++) dv[a] = pi->v_pred[a] - parts[j].v_pred[a];
      iact_nonsym_force(k, r2, dx, dv, &fin[i], &fin[j], &acc);
    }
    for (int a = 0; a < 3; a++) pi->force.a_hydro[a] += acc.a[a];
    pi->force.u_dt += acc.u_dt;
    pi->force.h_dt += acc.h_dt;
    pi->force.v_sig = fmax(pi->force.v_sig, acc.v_sig);
    hydro_end_force(hp, pi);
  }
  free(fin);
}
