/**
 * @file test_conservation.c
 * @brief Conservation (equations.md §4): one force evaluation conserves momentum and
 * total energy to round-off (Σ m a = 0, Σ m (v·a + du/dt) = 0); over steps, momentum
 * stays at round-off and the energy drifts little, in both modes and 1D/2D/3D.
 */
#include <math.h>
#include <stdlib.h>

#include "test_util.h"

/** @brief Sums over particles: momentum, |momentum| scale, energy, energy rate. */
static void totals(struct refsph_engine *e, double P[3], double *Pscale, double *E,
                   double *dE, double *dEscale) {
  const size_t n = refsph_engine_count(e);
  double *m = malloc(n * sizeof *m), *u = malloc(n * sizeof *u), *udt = malloc(n * sizeof *udt);
  double *v = malloc(3 * n * sizeof *v), *a = malloc(3 * n * sizeof *a);
  refsph_engine_get_field(e, "m", m);
  refsph_engine_get_field(e, "u", u);
  refsph_engine_get_field(e, "u_dt", udt);
  refsph_engine_get_field(e, "v", v);
  refsph_engine_get_field(e, "a_hydro", a);
  P[0] = P[1] = P[2] = 0.0;
  *Pscale = *E = *dE = *dEscale = 0.0;
  for (size_t i = 0; i < n; i++) {
    double v2 = 0.0, va = 0.0;
    for (int k = 0; k < 3; k++) {
      P[k] += m[i] * v[3 * i + k];
      *Pscale += fabs(m[i] * v[3 * i + k]) + fabs(m[i] * a[3 * i + k]);
      v2 += v[3 * i + k] * v[3 * i + k];
      va += v[3 * i + k] * a[3 * i + k];
    }
    *E += m[i] * (0.5 * v2 + u[i]);
    *dE += m[i] * (va + udt[i]);
    *dEscale += fabs(m[i] * va) + fabs(m[i] * udt[i]);
  }
  free(m);
  free(u);
  free(udt);
  free(v);
  free(a);
}

/** @brief Σ m a per axis relative to Σ |m a|. */
static double force_balance(struct refsph_engine *e) {
  const size_t n = refsph_engine_count(e);
  double *m = malloc(n * sizeof *m), *a = malloc(3 * n * sizeof *a);
  refsph_engine_get_field(e, "m", m);
  refsph_engine_get_field(e, "a_hydro", a);
  double worst = 0.0;
  for (int k = 0; k < 3; k++) {
    double s = 0.0, scale = 0.0;
    for (size_t i = 0; i < n; i++) {
      s += m[i] * a[3 * i + k];
      scale += fabs(m[i] * a[3 * i + k]);
    }
    if (scale > 0.0) worst = fmax(worst, fabs(s) / scale);
  }
  free(m);
  free(a);
  return worst;
}

int main(void) {
  for (int dim = 1; dim <= 3; dim++)
    for (int mode = 0; mode < 2; mode++) {
      const double box[3] = {1, 1, 1};
      const int nper[3] = {dim == 1 ? 200 : dim == 2 ? 24 : 10, dim == 1 ? 1 : dim == 2 ? 24 : 10,
                           dim == 3 ? 10 : 1};
      struct test_ics ics;
      if (test_make_ics(&ics, test_kind_sod, dim, box, nper, 0.5, 9) != 0) return 1;
      struct refsph_params p;
      refsph_params_default(&p);
      p.integrator = REFSPH_INTEGRATOR_GLOBAL; /* this test is of the global step */
      p.dim = dim;
      p.mode = mode;
      p.threads = 2;
      p.max_parts_per_cell = 32;
      struct refsph_engine *e = test_engine(&p, &ics);
      test_ics_free(&ics);
      if (e == NULL) continue;
      CHECK(refsph_engine_initialise(e) == REFSPH_OK, "initialise: %s", refsph_errmsg(e));
      double P0[3], Ps, E0, dE, dEs;
      totals(e, P0, &Ps, &E0, &dE, &dEs);
      const double fb = force_balance(e);
      CHECK(fb < 1e-13, "%dD mode %d: sum m a = %.3g of sum |m a|", dim, mode, fb);
      CHECK(fabs(dE) < 1e-13 * dEs, "%dD mode %d: dE/dt = %.3g of %.3g", dim, mode, dE, dEs);
      for (int s = 0; s < 5; s++)
        CHECK(refsph_engine_step(e, 0.0) == REFSPH_OK, "step: %s", refsph_errmsg(e));
      double P1[3], Ps1, E1;
      totals(e, P1, &Ps1, &E1, &dE, &dEs);
      for (int k = 0; k < 3; k++)
        CHECK(fabs(P1[k] - P0[k]) < 1e-13 * Ps, "%dD mode %d: momentum %d changed by %.3g of %.3g",
              dim, mode, k, P1[k] - P0[k], Ps);
      CHECK(fabs(E1 - E0) < 1e-4 * E0, "%dD mode %d: energy changed by %.3g (relative) in 5 steps",
            dim, mode, (E1 - E0) / E0);
      CHECK(force_balance(e) < 1e-13, "%dD mode %d: sum m a after steps", dim, mode);
      printf("%dD %s: sum m a %.2e, momentum drift %.2e, energy drift %.2e (t = %.4g)\n", dim,
             mode ? "deterministic" : "symmetric", fb,
             fmax(fabs(P1[0] - P0[0]), fmax(fabs(P1[1] - P0[1]), fabs(P1[2] - P0[2]))) / Ps,
             (E1 - E0) / E0, refsph_engine_time(e));
      refsph_engine_destroy(e);
    }
  return test_finish("test_conservation");
}
