/**
 * @file test_timebins.c
 * @brief Individual time steps (docs/timebins.md): the time-line arithmetic against
 * hand-worked cases; the bin rule (power-of-two rounding, at most doubling, growing
 * only on aligned ticks, dt_min and the time line's smallest step, with the messages
 * naming the particle); every particle in one bin against the global step; and a
 * 3D lattice with a hot spot (a Sedov blast, at least 4 bins, limiter wake-ups) whose
 * deterministic-mode run is bitwise identical at 1, 2, 3 and 8 threads with and
 * without chaos, with only the active tasks in the task dump.
 */
#include <math.h>
#include <stdlib.h>
#include <string.h>

#include "test_util.h"
#include "timeline.h"

/** @brief The tick arithmetic of timeline.h on hand-worked cases. */
static void test_arithmetic(void) {
  CHECK(bin_step(0) == 0 && bin_step(1) == 4 && bin_step(2) == 8 &&
            bin_step(56) == TIMELINE_MAX_TICKS,
        "bin_step");
  CHECK(TIMELINE_MAX_TICKS == (int64_t)144115188075855872LL, "N_T = 2^57");
  /* bin(m) = floor(log2 m) - 1. */
  const int64_t m[] = {4, 5, 7, 8, 15, 16, 40, ((int64_t)1 << 62) - 1, (int64_t)1 << 62};
  const int bm[] = {1, 1, 1, 2, 2, 3, 4, 60, 61};
  for (size_t k = 0; k < sizeof m / sizeof m[0]; k++)
    CHECK(bin_of_step(m[k]) == bm[k], "bin_of_step(%lld) = %d, want %d", (long long)m[k],
          bin_of_step(m[k]), bm[k]);
  /* maxbin: 56 at 0, ctz(n) - 1 otherwise. */
  const int64_t n[] = {0, 1, 2, 4, 8, 12, 16, 24, 40, TIMELINE_MAX_TICKS};
  const int bn[] = {56, -1, 0, 1, 2, 1, 3, 2, 2, 56};
  for (size_t k = 0; k < sizeof n / sizeof n[0]; k++)
    CHECK(max_active_bin(n[k]) == bn[k], "max_active_bin(%lld) = %d, want %d",
          (long long)n[k], max_active_bin(n[k]), bn[k]);
  /* A particle of bin 2 (step 8): active at 8, 16; not at 4, 12. */
  CHECK(timeline_active(2, 8) && timeline_active(2, 16) && !timeline_active(2, 4) &&
            !timeline_active(2, 12) && timeline_active(1, 12),
        "active");
  /* beg/end of bin 2 (step 8) around 8 and 12; at 0 the floor gives -8. */
  CHECK(step_begin(8, 2) == 0 && step_end(8, 2) == 8, "beg/end(8, 2)");
  CHECK(step_begin(12, 2) == 8 && step_end(12, 2) == 16, "beg/end(12, 2)");
  CHECK(step_begin(16, 2) == 8 && step_end(16, 2) == 16, "beg/end(16, 2)");
  CHECK(step_begin(0, 2) == -8 && step_end(0, 2) == 0, "beg/end(0, 2)");
  CHECK(next_end(8, 2) == 16 && next_end(12, 2) == 16 && next_end(12, 1) == 16 &&
            next_end(13, 1) == 16 && next_end(16, 3) == 32 && next_end(5, 0) == 5,
        "next_end");
  CHECK(next_end(0, 56) == TIMELINE_MAX_TICKS, "next_end(0, 56) = N_T");
}

/** Particles of the bin-rule cases: one per case, far apart, each alone. */
#define RULE_N 8

/** @brief A bins engine of RULE_N isolated particles in a 3D box, time line [0, 1]. */
static struct refsph_engine *rule_engine(double dt_min, int64_t tick) {
  struct refsph_params p;
  refsph_params_default(&p);
  p.limiter = 0;
  p.dt_min = dt_min;
  int64_t id[RULE_N];
  double x[3 * RULE_N], v[3 * RULE_N] = {0}, m[RULE_N], h[RULE_N], u[RULE_N];
  for (int i = 0; i < RULE_N; i++) {
    id[i] = 10 + i;
    x[3 * i] = (i + 0.5) / RULE_N;
    x[3 * i + 1] = x[3 * i + 2] = 0.5;
    m[i] = 1.0;
    h[i] = 0.01;
    u[i] = 1.0;
  }
  struct refsph_engine *e = NULL;
  char err[256];
  CHECK(refsph_engine_create(&p, RULE_N, id, x, v, m, h, u, &e, err, sizeof err) == REFSPH_OK,
        "create: %s", err);
  if (e == NULL) return NULL;
  CHECK(refsph_engine_set_timeline(e, 0.0, 1.0, tick) == REFSPH_OK, "set_timeline: %s",
        refsph_errmsg(e));
  return e;
}

/**
 * @brief Give each particle the step @p dt[i] (through v_sig: dt = 2 γ_K cfl h / v_sig,
 * dh/dt = 0) and the bin @p bin[i], run the time-step phase, and return the new bins.
 */
static int rule_bins(struct refsph_engine *e, const double *dt, const int *bin, int *out) {
  const double gamma = refsph_kernel_gamma(REFSPH_KERNEL_CUBIC_SPLINE, 3);
  double vsig[RULE_N], zero[RULE_N] = {0}, b[RULE_N], h[RULE_N];
  refsph_engine_get_field(e, "h", h);
  for (int i = 0; i < RULE_N; i++) {
    vsig[i] = 2.0 * gamma * 0.1 * h[i] / dt[i];
    b[i] = bin[i];
  }
  refsph_engine_set_field(e, "v_sig", vsig);
  refsph_engine_set_field(e, "h_dt", zero);
  refsph_engine_set_field(e, "time_bin", b);
  const int status = refsph_engine_timestep(e);
  refsph_engine_get_field(e, "time_bin", b);
  for (int i = 0; i < RULE_N; i++) out[i] = (int)b[i];
  return status;
}

/** @brief The bin rule (docs/timebins.md §2) on hand-worked cases. */
static void test_bin_rule(void) {
  const double k10 = 1.0 / 1024.0; /* 2^-10 = 2^47 ticks of the time line [0, 1] */
  /* At tick 0 (start-up, b_old = 0): power-of-two rounding down. */
  struct refsph_engine *e = rule_engine(0.0, 0);
  if (e == NULL) return;
  {
    /* (Off the exact edges: dt goes through v_sig and back, to within an ulp.) */
    const double dt[RULE_N] = {1.01 * k10, 0.99 * k10, 1.5 * k10, 1.999 * k10,
                               INFINITY, 4.5 / TIMELINE_MAX_TICKS, 0.75, 1.5};
    const int want[RULE_N] = {46, 45, 46, 46, 56, 1, 55, 56};
    const int old[RULE_N] = {0, 0, 0, 0, 0, 0, 0, 0};
    int got[RULE_N];
    CHECK(rule_bins(e, dt, old, got) == REFSPH_OK, "bins at tick 0: %s", refsph_errmsg(e));
    for (int i = 0; i < RULE_N; i++)
      CHECK(got[i] == want[i], "tick 0, dt %.17g: bin %d, want %d", dt[i], got[i], want[i]);
  }
  refsph_engine_destroy(e);

  /* At n = 3 * 2^46 (maxbin 45): bin 45 may not grow (46 does not divide n); at most
   * doubling; shrinking is always allowed; a particle in bin 46 is inactive. */
  e = rule_engine(0.0, (int64_t)3 << 46);
  if (e == NULL) return;
  {
    const double dt[RULE_N] = {4 * k10, 4 * k10, 0.3 * k10, 1.01 * k10, 4 * k10, 4 * k10,
                               1.01 * k10, 1.01 * k10};
    const int old[RULE_N] = {45, 44, 45, 45, 46, 40, 45, 30};
    const int want[RULE_N] = {45, 45, 44, 45, 46, 41, 45, 31};
    int got[RULE_N];
    CHECK(rule_bins(e, dt, old, got) == REFSPH_OK, "bins at 3*2^46: %s", refsph_errmsg(e));
    for (int i = 0; i < RULE_N; i++)
      CHECK(got[i] == want[i], "tick 3*2^46, bin %d, dt %.17g: bin %d, want %d", old[i], dt[i],
            got[i], want[i]);
  }
  refsph_engine_destroy(e);

  /* At n = 2^47 (maxbin 46): bin 45 grows to 46. */
  e = rule_engine(0.0, (int64_t)1 << 47);
  if (e == NULL) return;
  {
    const double dt[RULE_N] = {4 * k10, 1.01 * k10, 1.01 * k10, 1.01 * k10, 1.01 * k10,
                               1.01 * k10, 1.01 * k10, 1.01 * k10};
    const int old[RULE_N] = {45, 45, 46, 46, 45, 45, 45, 45};
    const int want[RULE_N] = {46, 46, 46, 46, 46, 46, 46, 46};
    int got[RULE_N];
    CHECK(rule_bins(e, dt, old, got) == REFSPH_OK, "bins at 2^47: %s", refsph_errmsg(e));
    for (int i = 0; i < RULE_N; i++)
      CHECK(got[i] == want[i], "tick 2^47, bin %d: bin %d, want %d", old[i], got[i], want[i]);
  }
  refsph_engine_destroy(e);

  /* dt_min: the first particle below it (creation order) is named. */
  e = rule_engine(1e-3, 0);
  if (e == NULL) return;
  {
    const double dt[RULE_N] = {1.5 * k10, 1.5 * k10, 5e-4, 1e-4, 1.5 * k10, 1.5 * k10,
                               1.5 * k10, 1.5 * k10};
    const int old[RULE_N] = {0};
    int got[RULE_N];
    CHECK(rule_bins(e, dt, old, got) == REFSPH_EINVAL, "dt_min not enforced");
    char want[128];
    snprintf(want, sizeof want, "time step of particle 12 is ");
    CHECK(strncmp(refsph_errmsg(e), want, strlen(want)) == 0 &&
              strstr(refsph_errmsg(e), ", below dt_min = 0.001") != NULL &&
              strchr(refsph_errmsg(e), '\n') == NULL,
          "dt_min message: %s", refsph_errmsg(e));
  }
  refsph_engine_destroy(e);

  /* Below the smallest step of the time line: 4 ticks. */
  e = rule_engine(0.0, 0);
  if (e == NULL) return;
  {
    const double dt[RULE_N] = {1.5 * k10, 1.5 * k10, 1.5 * k10, 1.5 * k10, 1.5 * k10,
                               1.5 * k10, 1.5 * k10, 3.0 / TIMELINE_MAX_TICKS};
    const int old[RULE_N] = {0};
    int got[RULE_N];
    CHECK(rule_bins(e, dt, old, got) == REFSPH_EINVAL, "a step under 4 ticks passed");
    CHECK(strstr(refsph_errmsg(e), "time step of particle 17 is ") == refsph_errmsg(e) &&
              strstr(refsph_errmsg(e), "below the smallest step of the time line (4 ticks = "
                                       "2.7755575615628914e-17)") != NULL,
          "smallest-step message: %s", refsph_errmsg(e));
    /* A fixed dt needs the global integrator. */
    CHECK(refsph_engine_step(e, 0.01) == REFSPH_EINVAL &&
              strstr(refsph_errmsg(e), "a fixed dt needs integrator = global") != NULL,
          "fixed dt with bins: %s", refsph_errmsg(e));
  }
  refsph_engine_destroy(e);
}

/** @brief Largest relative difference of field @p name between two engines (§6 scale). */
static double rel_diff(struct refsph_engine *a, struct refsph_engine *b, const char *name) {
  return test_field_diff(a, b, name);
}

/**
 * @brief Every particle held in one bin by dt_max: bins agree with the global step of
 * the same dt (docs/timebins.md §8) to round-off after each of 6 steps.
 */
static void test_one_bin(void) {
  const double box[3] = {1.0, 1.0, 1.0};
  const int nper[3] = {8, 8, 8};
  struct test_ics ics;
  if (test_make_ics(&ics, test_kind_perturbed, 3, box, nper, 0.05, 7) != 0) return;
  struct refsph_params p;
  refsph_params_default(&p);
  p.threads = 2;
  p.mode = REFSPH_MODE_DETERMINISTIC;
  const double t_end = 1.0;
  const int bin = 49; /* Δt = 2^50 / 2^57 = 1/128, below every particle's CFL step */
  p.dt_max = 1.5 * ldexp(1.0, bin + 1 - 57);
  struct refsph_engine *eb = test_engine(&p, &ics);
  p.integrator = REFSPH_INTEGRATOR_GLOBAL;
  struct refsph_engine *eg = test_engine(&p, &ics);
  if (eb == NULL || eg == NULL) goto done;
  CHECK(refsph_engine_set_timeline(eb, 0.0, t_end, 0) == REFSPH_OK, "timeline");
  CHECK(refsph_engine_initialise(eb) == REFSPH_OK, "bins start-up: %s", refsph_errmsg(eb));
  CHECK(refsph_engine_initialise(eg) == REFSPH_OK, "global initialise: %s", refsph_errmsg(eg));
  const double dt = ldexp(1.0, bin + 1 - 57);
  for (int step = 0; step < 6; step++) {
    struct refsph_step_stats st;
    refsph_engine_stats(eb, &st);
    CHECK(st.bin_count[bin] == (int64_t)ics.n, "step %d: %lld of %zu particles in bin %d",
          step, (long long)st.bin_count[bin], ics.n, bin);
    CHECK(refsph_engine_dt(eb) == dt, "step %d: bins dt %.17g, want %.17g", step,
          refsph_engine_dt(eb), dt);
    CHECK(refsph_engine_step(eb, 0.0) == REFSPH_OK, "bins step: %s", refsph_errmsg(eb));
    CHECK(refsph_engine_step(eg, dt) == REFSPH_OK, "global step: %s", refsph_errmsg(eg));
    refsph_engine_stats(eb, &st);
    CHECK(st.nactive == (int64_t)ics.n && st.nwoken == 0 && st.bin_min == bin &&
              st.bin_max == max_active_bin(refsph_engine_tick(eb)),
          "step %d stats: nactive %lld nwoken %lld bins %d %d", step, (long long)st.nactive,
          (long long)st.nwoken, st.bin_min, st.bin_max);
    CHECK(refsph_engine_time(eb) == refsph_engine_time(eg), "step %d: t %.17g vs %.17g",
          step, refsph_engine_time(eb), refsph_engine_time(eg));
    /* The predicted v, u (after kick2 = the full values at t) and every derived field. */
    const char *fields[] = {"x", "v", "u", "h", "rho", "pressure", "a_hydro", "u_dt", "h_dt",
                            "f_gradh", "balsara"};
    for (size_t f = 0; f < sizeof fields / sizeof fields[0]; f++) {
      const double d = rel_diff(eb, eg, fields[f]);
      CHECK(d <= 1e-12, "step %d: %s differs by %.3g between bins and global", step, fields[f],
            d);
    }
  }
done:
  refsph_engine_destroy(eb);
  refsph_engine_destroy(eg);
  test_ics_free(&ics);
}

/** Steps of the Sedov runs (fewer under TSan). */
#define SEDOV_STEPS (TEST_UNDER_TSAN ? 4 : 12)

/** @brief A 3D lattice with the energy of a blast in its central particles (bins). */
static struct refsph_engine *sedov_engine(const struct test_ics *ics, int threads, int chaos,
                                          int mode, int task_dump) {
  struct refsph_params p;
  refsph_params_default(&p);
  p.threads = threads;
  p.chaos = chaos;
  p.chaos_seed = 11;
  p.mode = mode;
  p.task_dump = task_dump;
  p.max_parts_per_cell = 32;
  struct refsph_engine *e = test_engine(&p, ics);
  if (e == NULL) return NULL;
  CHECK(refsph_engine_set_timeline(e, 0.0, 0.05, 0) == REFSPH_OK, "timeline");
  return e;
}

/** @brief The Sedov set: a 12^3 lattice, u raised 10^4-fold within 0.1 of the centre. */
static int sedov_ics(struct test_ics *ics) {
  const double box[3] = {1.0, 1.0, 1.0};
  const int nper[3] = {12, 12, 12};
  if (test_make_ics(ics, test_kind_lattice, 3, box, nper, 0.0, 3) != 0) return 1;
  for (size_t i = 0; i < ics->n; i++) {
    double r2 = 0.0;
    for (int k = 0; k < 3; k++) r2 += (ics->x[3 * i + k] - 0.5) * (ics->x[3 * i + k] - 0.5);
    ics->u[i] = r2 < 0.01 ? 1e4 : 1.0;
  }
  return 0;
}

/** @brief Every field of @p e (creation order), concatenated, with the tick. */
static double *snapshot(struct refsph_engine *e, size_t *len) {
  const size_t n = refsph_engine_count(e);
  size_t total = 1;
  for (int f = 0; test_fields[f] != NULL; f++) total += n * (size_t)refsph_field_components(test_fields[f]);
  double *out = malloc(total * sizeof *out);
  if (out == NULL) return NULL;
  double *w = out;
  for (int f = 0; test_fields[f] != NULL; f++) {
    refsph_engine_get_field(e, test_fields[f], w);
    w += n * (size_t)refsph_field_components(test_fields[f]);
  }
  *w = (double)refsph_engine_tick(e);
  *len = total;
  return out;
}

/**
 * @brief The Sedov blast with bins in deterministic mode: at least 4 bins, wake-ups,
 * and every field bitwise the same at 1, 2, 3 and 8 threads, with and without chaos;
 * symmetric mode agrees with it; the task dump holds only the tasks that ran.
 */
static void test_sedov_determinism(void) {
  struct test_ics ics;
  if (sedov_ics(&ics) != 0) return;
  const int configs[][2] = {{1, 0}, {2, 0}, {3, 1}, {8, 1}, {2, 1}, {8, 0}};
  const int nconf = TEST_UNDER_TSAN ? 2 : (int)(sizeof configs / sizeof configs[0]);
  double *ref[SEDOV_STEPS + 1] = {NULL};
  size_t len = 0;
  int maxbins = 0;
  int64_t woken = 0;
  for (int c = 0; c < nconf; c++) {
    const int threads = TEST_UNDER_TSAN ? (c == 0 ? 2 : 8) : configs[c][0];
    const int chaos = TEST_UNDER_TSAN ? c : configs[c][1];
    struct refsph_engine *e = sedov_engine(&ics, threads, chaos, REFSPH_MODE_DETERMINISTIC,
                                           c == 0);
    if (e == NULL) break;
    CHECK(refsph_engine_initialise(e) == REFSPH_OK, "start-up: %s", refsph_errmsg(e));
    size_t dump0 = refsph_engine_task_dump_count(e);
    for (int s = 0; s <= SEDOV_STEPS; s++) {
      if (s > 0) {
        CHECK(refsph_engine_step(e, 0.0) == REFSPH_OK, "%d threads chaos %d step %d: %s",
              threads, chaos, s, refsph_errmsg(e));
      }
      struct refsph_step_stats st;
      refsph_engine_stats(e, &st);
      int populated = 0;
      for (int b = 0; b < REFSPH_NUM_BINS; b++) populated += st.bin_count[b] > 0;
      if (populated > maxbins) maxbins = populated;
      woken += st.nwoken;
      if (c == 0 && s > 0) {
        /* Only the tasks that ran are recorded: as many as counted, fewer than at the
         * start-up when some particles are inactive. */
        const size_t nd = refsph_engine_task_dump_count(e);
        CHECK(nd == (size_t)st.ntasks, "step %d: task dump %zu records, %d tasks ran", s, nd,
              st.ntasks);
        if (st.nactive < (int64_t)ics.n)
          CHECK(nd < dump0, "step %d: %lld of %zu active but %zu tasks (start-up %zu)", s,
                (long long)st.nactive, ics.n, nd, dump0);
      }
      size_t l;
      double *snap = snapshot(e, &l);
      if (snap == NULL) break;
      if (c == 0) {
        ref[s] = snap;
        len = l;
        continue;
      }
      size_t where = 0;
      int same = l == len && ref[s] != NULL;
      for (size_t i = 0; same && i < l; i++)
        if (memcmp(&snap[i], &ref[s][i], sizeof snap[i]) != 0) {
          same = 0;
          where = i;
        }
      CHECK(same, "%d threads, chaos %d: state after step %d differs from 1 thread (value %zu)",
            threads, chaos, s, where);
      free(snap);
    }
    refsph_engine_destroy(e);
  }
  printf("Sedov with bins: up to %d bins populated, %lld wake-ups in %d steps\n", maxbins,
         (long long)woken, SEDOV_STEPS);
  CHECK(maxbins >= 4, "the Sedov run populates %d bins, need >= 4", maxbins);
  CHECK(woken > 0, "the limiter woke no particle in the Sedov run");

  /* Symmetric mode, 2 threads, the same run: the same bins and ticks, fields to 1e-9. */
  struct refsph_engine *e = sedov_engine(&ics, 2, 0, REFSPH_MODE_SYMMETRIC, 0);
  if (e != NULL && ref[SEDOV_STEPS] != NULL) {
    CHECK(refsph_engine_initialise(e) == REFSPH_OK, "symmetric start-up: %s", refsph_errmsg(e));
    for (int s = 1; s <= 4; s++)
      CHECK(refsph_engine_step(e, 0.0) == REFSPH_OK, "symmetric step %d: %s", s,
            refsph_errmsg(e));
    size_t l;
    double *snap = snapshot(e, &l);
    if (snap != NULL && l == len) {
      CHECK(snap[l - 1] == ref[4][l - 1], "symmetric tick %.17g vs deterministic %.17g",
            snap[l - 1], ref[4][l - 1]);
      double worst = 0.0;
      for (size_t i = 0; i + 1 < l; i++) {
        const double scale = fmax(fmax(fabs(snap[i]), fabs(ref[4][i])), 1.0);
        worst = fmax(worst, fabs(snap[i] - ref[4][i]) / scale);
      }
      CHECK(worst <= 1e-9, "symmetric vs deterministic after 4 bins steps: %.3g", worst);
    }
    free(snap);
  }
  refsph_engine_destroy(e);
  for (int s = 0; s <= SEDOV_STEPS; s++) free(ref[s]);
  test_ics_free(&ics);
}

int main(void) {
  test_arithmetic();
  test_bin_rule();
  test_one_bin();
  test_sedov_determinism();
  return test_finish("test_timebins");
}
