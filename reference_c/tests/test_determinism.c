/**
 * @file test_determinism.c
 * @brief Deterministic mode is bitwise reproducible: every field (memcmp), t and dt
 * after each of 10 steps are identical at 1, 2, 3 and 8 threads, with and without the
 * chaos scheduler (under TSan: 6 steps, at 2 threads without chaos and 8 with it).
 * Symmetric mode, started each step from the deterministic state, agrees with it to
 * 1e-12 (equations.md §6 scale).
 */
#include <math.h>
#include <stdlib.h>
#include <string.h>

#include "test_util.h"

/** Steps of each run (fewer under TSan, test_util.h); the first rebuild is step 6. */
#define NSTEPS (TEST_UNDER_TSAN ? 6 : 10)
/** Symmetric vs deterministic, one step from the same state. */
#define RTOL_MODES 1e-12

/** @brief Number of doubles of all fields of @p n particles. */
static size_t state_size(size_t n) {
  size_t s = 0;
  for (int f = 0; test_fields[f] != NULL; f++) s += n * (size_t)refsph_field_components(test_fields[f]);
  return s + 2;
}

/** @brief Copy every field, t and dt of @p e into @p out. */
static void get_state(struct refsph_engine *e, double *out) {
  const size_t n = refsph_engine_count(e);
  for (int f = 0; test_fields[f] != NULL; f++) {
    refsph_engine_get_field(e, test_fields[f], out);
    out += n * (size_t)refsph_field_components(test_fields[f]);
  }
  out[0] = refsph_engine_time(e);
  out[1] = refsph_engine_dt(e);
}

/** @brief Give @p e the state @p in (as get_state wrote it). */
static void set_state(struct refsph_engine *e, const double *in) {
  const size_t n = refsph_engine_count(e);
  for (int f = 0; test_fields[f] != NULL; f++) {
    CHECK(refsph_engine_set_field(e, test_fields[f], in) == REFSPH_OK, "set %s: %s",
          test_fields[f], refsph_errmsg(e));
    in += n * (size_t)refsph_field_components(test_fields[f]);
  }
  refsph_engine_set_time(e, in[0]);
  refsph_engine_set_dt(e, in[1]);
}

/** @brief Name the first field where two states differ. */
static const char *first_diff(const double *a, const double *b, size_t n, size_t *where) {
  for (int f = 0; test_fields[f] != NULL; f++) {
    const size_t len = n * (size_t)refsph_field_components(test_fields[f]);
    for (size_t i = 0; i < len; i++)
      if (memcmp(&a[i], &b[i], sizeof a[i]) != 0) {
        *where = i;
        return test_fields[f];
      }
    a += len;
    b += len;
  }
  *where = 0;
  return "t/dt";
}

/** @brief Worst relative difference over all fields (RMS scale per field). */
static double worst_diff(const double *a, const double *b, size_t n, const char **field) {
  double worst = 0.0;
  for (int f = 0; test_fields[f] != NULL; f++) {
    const size_t len = n * (size_t)refsph_field_components(test_fields[f]);
    double rms = 0.0;
    for (size_t i = 0; i < len; i++) rms += a[i] * a[i];
    rms = sqrt(rms / (double)len);
    for (size_t i = 0; i < len; i++) {
      const double scale = fmax(fmax(fabs(a[i]), fabs(b[i])), rms);
      const double d = scale > 0.0 ? fabs(a[i] - b[i]) / scale : 0.0;
      if (!(d <= worst)) {
        worst = d;
        *field = test_fields[f];
      }
    }
    a += len;
    b += len;
  }
  return worst;
}

int main(void) {
  const double box[3] = {1, 1, 1};
  const int nper[3] = {12, 6, 6};
  struct test_ics ics;
  if (test_make_ics(&ics, test_kind_sod, 3, box, nper, 0.3, 5) != 0) return 1;
  const size_t n = ics.n, ns = state_size(n);
  double *ref = malloc((NSTEPS + 1) * ns * sizeof *ref), *cur = malloc(ns * sizeof *cur);
  struct refsph_params p;
  refsph_params_default(&p);
  p.integrator = REFSPH_INTEGRATOR_GLOBAL; /* this test is of the global step */
  p.mode = REFSPH_MODE_DETERMINISTIC;
  p.max_parts_per_cell = 32;

  /* Reference: 1 thread, no chaos. */
  struct refsph_engine *e = test_engine(&p, &ics);
  if (e == NULL) return 1;
  CHECK(refsph_engine_initialise(e) == REFSPH_OK, "initialise: %s", refsph_errmsg(e));
  get_state(e, ref);
  int rebuilds = 0;
  for (int s = 1; s <= NSTEPS; s++) {
    CHECK(refsph_engine_step(e, 0.0) == REFSPH_OK, "step %d: %s", s, refsph_errmsg(e));
    struct refsph_step_stats st;
    refsph_engine_stats(e, &st);
    rebuilds += st.rebuilt;
    get_state(e, ref + (size_t)s * ns);
  }
  printf("reference: %zu particles, %d rebuilds in %d steps, t = %g\n", n, rebuilds, NSTEPS,
         refsph_engine_time(e));
  CHECK(rebuilds > 0, "no rebuild in %d steps: the rebuilt cells are not compared", NSTEPS);
  refsph_engine_destroy(e);

  /* (threads, chaos) of the runs compared with the reference. */
  static const int runs_full[][2] = {{1, 1}, {2, 0}, {2, 1}, {3, 0}, {3, 1}, {8, 0}, {8, 1}};
  static const int runs_tsan[][2] = {{2, 0}, {8, 1}};
  const int(*runs)[2] = TEST_UNDER_TSAN ? runs_tsan : runs_full;
  const int nruns = TEST_UNDER_TSAN ? (int)(sizeof runs_tsan / sizeof runs_tsan[0])
                                    : (int)(sizeof runs_full / sizeof runs_full[0]);
  for (int r = 0; r < nruns; r++) {
    const int threads = runs[r][0], chaos = runs[r][1];
    p.threads = threads;
    p.chaos = chaos;
    p.chaos_seed = (uint64_t)(17 * threads + chaos);
    e = test_engine(&p, &ics);
    if (e == NULL) continue;
    CHECK(refsph_engine_initialise(e) == REFSPH_OK, "initialise: %s", refsph_errmsg(e));
    for (int s = 0; s <= NSTEPS; s++) {
      if (s > 0) CHECK(refsph_engine_step(e, 0.0) == REFSPH_OK, "step: %s", refsph_errmsg(e));
      get_state(e, cur);
      if (memcmp(cur, ref + (size_t)s * ns, ns * sizeof *cur) != 0) {
        size_t where;
        const char *f = first_diff(cur, ref + (size_t)s * ns, n, &where);
        CHECK(0, "deterministic, %d threads, chaos %d: step %d differs from 1 thread "
              "(first in field %s, element %zu)", threads, chaos, s, f, where);
        break;
      }
    }
    refsph_engine_destroy(e);
  }

  /* Symmetric mode, each step from the deterministic state. */
  p.mode = REFSPH_MODE_SYMMETRIC;
  p.threads = 3;
  p.chaos = 1;
  e = test_engine(&p, &ics);
  if (e != NULL) {
    double worst_all = 0.0;
    for (int s = 0; s < NSTEPS; s++) {
      set_state(e, ref + (size_t)s * ns);
      CHECK(refsph_engine_step(e, 0.0) == REFSPH_OK, "symmetric step %d: %s", s + 1,
            refsph_errmsg(e));
      get_state(e, cur);
      const char *field = "";
      const double w = worst_diff(cur, ref + (size_t)(s + 1) * ns, n, &field);
      CHECK(w <= RTOL_MODES, "symmetric vs deterministic, step %d: %s differs by %.3g", s + 1,
            field, w);
      if (w > worst_all) worst_all = w;
    }
    printf("symmetric vs deterministic, one step from the same state: worst %.3g\n", worst_all);
    refsph_engine_destroy(e);
  }
  free(ref);
  free(cur);
  test_ics_free(&ics);
  return test_finish("test_determinism");
}
