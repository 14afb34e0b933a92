/**
 * @file test_util.c
 * @brief Helpers of the C tests.
 */
#include "test_util.h"

#include <math.h>
#include <stdlib.h>
#include <string.h>

int test_failures = 0;

const char *const test_kind_names[4] = {"lattice", "perturbed", "clustered", "sod"};

const char *const test_fields[] = {"x",       "v",          "m",       "h",       "u",
                                   "rho",     "rho_dh",     "wcount",  "wcount_dh",
                                   "div_v",   "rot_v",      "pressure", "soundspeed",
                                   "f_gradh", "balsara",    "a_hydro", "u_dt",
                                   "h_dt",    "v_sig",      "v_full",  "u_full",
                                   "time_bin", NULL};

double test_rand(uint64_t *state) {
  uint64_t x = *state;
  x ^= x >> 12;
  x ^= x << 25;
  x ^= x >> 27;
  *state = x;
  return (double)((x * 0x2545F4914F6CDD1DULL) >> 11) * (1.0 / 9007199254740992.0);
}

void test_ics_free(struct test_ics *ics) {
  free(ics->id);
  free(ics->x);
  free(ics->v);
  free(ics->m);
  free(ics->h);
  free(ics->u);
  memset(ics, 0, sizeof *ics);
}

/** @brief Allocate arrays for @p n particles. */
static int test_ics_alloc_(struct test_ics *ics, size_t n) {
  memset(ics, 0, sizeof *ics);
  ics->n = n;
  ics->id = calloc(n, sizeof *ics->id);
  ics->x = calloc(3 * n, sizeof *ics->x);
  ics->v = calloc(3 * n, sizeof *ics->v);
  ics->m = calloc(n, sizeof *ics->m);
  ics->h = calloc(n, sizeof *ics->h);
  ics->u = calloc(n, sizeof *ics->u);
  if (!ics->id || !ics->x || !ics->v || !ics->m || !ics->h || !ics->u) {
    test_ics_free(ics);
    return -1;
  }
  return 0;
}

/** @brief Wrap a coordinate into [0, L). */
static double test_wrap(double x, double L) {
  x -= L * floor(x / L);
  return x >= L ? x - L : x;
}

static int test_ics_alloc_(struct test_ics *ics, size_t n);
static double test_wrap(double x, double L);
#define test_ics_alloc test_ics_alloc_

/** @brief Two lattices: spacing s/2 for x < L/2, s for x >= L/2 (equal masses). */
static int test_make_sod(struct test_ics *ics, int dim, const double box[3], const int nper[3],
                         double vamp, uint64_t seed) {
  uint64_t rng = seed * 0x9E3779B97F4A7C15ULL + 777;
  size_t nl = 1, nr = 1;
  int pl[3], pr[3];
  for (int k = 0; k < dim; k++) {
    pr[k] = k == 0 ? nper[k] / 2 : nper[k];
    pl[k] = 2 * pr[k];
    nl *= (size_t)pl[k];
    nr *= (size_t)pr[k];
  }
  if (test_ics_alloc(ics, nl + nr) != 0) return -1;
  double vol = 1.0;
  for (int k = 0; k < dim; k++) vol *= box[k];
  const double mass = vol / (double)(nl + nr);
  for (size_t q = 0; q < nl + nr; q++) {
    const int left = q < nl;
    const int *per = left ? pl : pr;
    size_t rest = left ? q : q - nl;
    double sp_prod = 1.0;
    for (int k = dim - 1; k >= 0; k--) {
      const size_t c = rest % (size_t)per[k];
      rest /= (size_t)per[k];
      const double side = k == 0 ? box[k] / 2.0 : box[k];
      const double sp = side / per[k];
      double xk = (k == 0 && !left ? box[0] / 2.0 : 0.0) + (c + 0.5) * sp;
      xk += 0.1 * sp * (2.0 * test_rand(&rng) - 1.0);
      ics->x[3 * q + (size_t)k] = test_wrap(xk, box[k]);
      sp_prod *= sp;
    }
    ics->h[q] = 1.2348 * pow(sp_prod, 1.0 / dim);
    ics->id[q] = (int64_t)q;
    ics->m[q] = mass;
    ics->u[q] = left ? 1.5 : 1.2;
    for (int k = 0; k < dim; k++) ics->v[3 * q + (size_t)k] = vamp * (2.0 * test_rand(&rng) - 1.0);
  }
  return 0;
}

int test_make_ics(struct test_ics *ics, enum test_kind kind, int dim, const double box[3],
                  const int nper[3], double vamp, uint64_t seed) {
  if (kind == test_kind_sod) return test_make_sod(ics, dim, box, nper, vamp, seed);
  const double eta = 1.2348;
  uint64_t rng = seed * 0x9E3779B97F4A7C15ULL + 12345;
  size_t nlat = 1;
  double spacing[3] = {1, 1, 1}, vol = 1.0;
  for (int k = 0; k < dim; k++) {
    nlat *= (size_t)nper[k];
    spacing[k] = box[k] / nper[k];
    vol *= box[k];
  }
  /* The clump: a small block at 10× the lattice density per axis (h varies ~10×). */
  size_t nclump = 0;
  int cper[3] = {1, 1, 1};
  if (kind == test_kind_clustered) {
    nclump = 1;
    for (int k = 0; k < dim; k++) {
      cper[k] = dim == 1 ? 20 : dim == 2 ? 8 : 5;
      nclump *= (size_t)cper[k];
    }
  }
  if (test_ics_alloc(ics, nlat + nclump) != 0) return -1;
  double hmean = 1.0;
  for (int k = 0; k < dim; k++) hmean *= spacing[k];
  hmean = eta * pow(hmean, 1.0 / dim);
  const double mass = vol / (double)nlat;
  size_t i = 0;
  for (size_t q = 0; q < nlat; q++, i++) {
    size_t rest = q;
    for (int k = dim - 1; k >= 0; k--) {
      const size_t c = rest % (size_t)nper[k];
      rest /= (size_t)nper[k];
      double xk = (c + 0.5) * spacing[k];
      if (kind != test_kind_lattice) xk += 0.3 * spacing[k] * (2.0 * test_rand(&rng) - 1.0);
      ics->x[3 * i + (size_t)k] = test_wrap(xk, box[k]);
    }
    ics->h[i] = hmean;
  }
  for (size_t q = 0; q < nclump; q++, i++) {
    size_t rest = q;
    double csp = 1.0;
    for (int k = dim - 1; k >= 0; k--) {
      const size_t c = rest % (size_t)cper[k];
      rest /= (size_t)cper[k];
      const double sp = 0.1 * spacing[k];
      double xk = 0.3 * box[k] + (c + 0.5) * sp + 0.2 * sp * (2.0 * test_rand(&rng) - 1.0);
      ics->x[3 * i + (size_t)k] = test_wrap(xk, box[k]);
      csp *= sp;
    }
    ics->h[i] = eta * pow(csp, 1.0 / dim);
  }
  for (size_t q = 0; q < ics->n; q++) {
    ics->id[q] = (int64_t)(q * 7 + 3);
    ics->m[q] = mass;
    ics->u[q] = 1.0 + test_rand(&rng);
    for (int k = 0; k < dim; k++) ics->v[3 * q + (size_t)k] = vamp * (2.0 * test_rand(&rng) - 1.0);
  }
  return 0;
}

struct refsph_engine *test_engine(const struct refsph_params *p, const struct test_ics *ics) {
  struct refsph_engine *e = NULL;
  char msg[512];
  const int st = refsph_engine_create(p, ics->n, ics->id, ics->x, ics->v, ics->m, ics->h,
                                      ics->u, &e, msg, sizeof msg);
  CHECK(st == REFSPH_OK, "engine_create failed (%d): %s", st, msg);
  return e;
}

double test_field_diff(struct refsph_engine *a, struct refsph_engine *b, const char *name) {
  const size_t n = refsph_engine_count(a) * (size_t)refsph_field_components(name);
  double *fa = malloc(n * sizeof *fa), *fb = malloc(n * sizeof *fb);
  double worst = INFINITY;
  if (fa != NULL && fb != NULL && refsph_engine_get_field(a, name, fa) == 0 &&
      refsph_engine_get_field(b, name, fb) == 0) {
    double rms = 0.0;
    for (size_t i = 0; i < n; i++) rms += fa[i] * fa[i];
    rms = sqrt(rms / (double)n);
    worst = 0.0;
    for (size_t i = 0; i < n; i++) {
      const double scale = fmax(fmax(fabs(fa[i]), fabs(fb[i])), rms);
      const double d = scale > 0.0 ? fabs(fa[i] - fb[i]) / scale : 0.0;
      if (!(d <= worst)) worst = d;
    }
  }
  free(fa);
  free(fb);
  return worst;
}

int test_finish(const char *name) {
  if (test_failures) {
    fprintf(stderr, "%s: %d check(s) failed\n", name, test_failures);
    return 1;
  }
  printf("%s: all checks passed\n", name);
  return 0;
}
