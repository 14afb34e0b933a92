/**
 * @file test_cell.c
 * @brief Cells and loops against brute force: the cell trees' invariants, and the
 * engine's density and force (both modes, tasks, sub-cell recursion, small boxes with
 * 1–2 top cells per axis, h varying 10×) against the O(N²) twins, particle by particle.
 */
#include <math.h>
#include <stdlib.h>
#include <string.h>

#include "engine.h"
#include "naive.h"
#include "test_util.h"

/** Relative tolerance of loops against brute force at the same h. */
#define RTOL_SAME_H 1e-12
/** Relative tolerance with the h solve on both sides (its stopping test can pick
 * neighbouring iterates when sums differ in the last bits). */
#define RTOL_SOLVE 1e-10

/** One configuration. */
struct cfg {
  const char *name;  /*!< what it exercises */
  int dim, kernel;   /*!< dimension, kernel */
  double box[3];     /*!< box */
  int nper[3];       /*!< lattice points per axis */
  int kind;          /*!< enum test_kind */
  int max_parts;     /*!< leaf size */
};

static const struct cfg cfgs[] = {
    {"1d lattice", 1, 0, {1, 1, 1}, {64, 1, 1}, test_kind_lattice, 400},
    {"1d perturbed small leaves", 1, 0, {1, 1, 1}, {64, 1, 1}, test_kind_perturbed, 4},
    {"1d clustered", 1, 1, {1, 1, 1}, {64, 1, 1}, test_kind_clustered, 8},
    {"1d two top cells", 1, 0, {1, 1, 1}, {6, 1, 1}, test_kind_perturbed, 400},
    {"2d lattice", 2, 0, {1, 1, 1}, {16, 16, 1}, test_kind_lattice, 400},
    {"2d perturbed anisotropic", 2, 0, {1, 0.5, 1}, {16, 8, 1}, test_kind_perturbed, 16},
    {"2d clustered", 2, 0, {1, 1, 1}, {14, 14, 1}, test_kind_clustered, 16},
    {"2d one top cell", 2, 1, {1, 1, 1}, {5, 5, 1}, test_kind_lattice, 400},
    {"2d one top cell split", 2, 1, {1, 1, 1}, {5, 5, 1}, test_kind_lattice, 4},
    {"3d lattice", 3, 0, {1, 1, 1}, {8, 8, 8}, test_kind_lattice, 400},
    {"3d perturbed small leaves", 3, 0, {1, 1, 1}, {8, 8, 8}, test_kind_perturbed, 16},
    {"3d clustered", 3, 0, {1, 1, 1}, {7, 7, 7}, test_kind_clustered, 16},
    {"3d two top cells", 3, 0, {1, 1, 1}, {6, 6, 6}, test_kind_perturbed, 400},
    {"3d one top cell split", 3, 1, {1, 1, 1}, {5, 5, 5}, test_kind_lattice, 8},
    {"3d wendland anisotropic", 3, 1, {1, 0.8, 1}, {9, 7, 9}, test_kind_perturbed, 32},
};

/** Fields compared at the same h (all derived fields of the density and force loops). */
static const char *const cmp_fields[] = {"rho",        "rho_dh",  "wcount", "wcount_dh",
                                         "div_v",      "rot_v",   "pressure",
                                         "soundspeed", "f_gradh", "balsara", "a_hydro",
                                         "u_dt",       "h_dt",    "v_sig",  "h",     NULL};

/** @brief Pointer to field @p name of particle @p p (same table as the engine). */
static const double *field_ptr(const struct part *p, const char *name, int *comps) {
  *comps = 1;
  if (!strcmp(name, "h")) return &p->h;
  if (!strcmp(name, "rho")) return &p->density.rho;
  if (!strcmp(name, "rho_dh")) return &p->density.rho_dh;
  if (!strcmp(name, "wcount")) return &p->density.wcount;
  if (!strcmp(name, "wcount_dh")) return &p->density.wcount_dh;
  if (!strcmp(name, "div_v")) return &p->density.div_v;
  if (!strcmp(name, "pressure")) return &p->force.pressure;
  if (!strcmp(name, "soundspeed")) return &p->force.soundspeed;
  if (!strcmp(name, "f_gradh")) return &p->force.f_gradh;
  if (!strcmp(name, "balsara")) return &p->force.balsara;
  if (!strcmp(name, "u_dt")) return &p->force.u_dt;
  if (!strcmp(name, "h_dt")) return &p->force.h_dt;
  if (!strcmp(name, "v_sig")) return &p->force.v_sig;
  *comps = 3;
  if (!strcmp(name, "rot_v")) return p->density.rot_v;
  return p->force.a_hydro;
}

/**
 * @brief Compare the engine's particles with brute-force ones (same creation order)
 * field by field; return the worst relative difference (equations.md §6 scale).
 */
static double compare(const struct refsph_engine *e, const struct part *ref, const char *what,
                      double rtol) {
  const size_t n = e->s.nparts;
  double worst_all = 0.0;
  for (int f = 0; cmp_fields[f] != NULL; f++) {
    int comps = 1;
    double rms = 0.0;
    for (size_t i = 0; i < n; i++) {
      const double *b = field_ptr(&ref[i], cmp_fields[f], &comps);
      for (int c = 0; c < comps; c++) rms += b[c] * b[c];
    }
    rms = sqrt(rms / (double)(n * (size_t)comps));
    double worst = 0.0;
    size_t wi = 0;
    for (size_t i = 0; i < n; i++) {
      const struct part *p = &e->s.parts[i];
      const double *a = field_ptr(p, cmp_fields[f], &comps);
      const double *b = field_ptr(&ref[p->index], cmp_fields[f], &comps);
      for (int c = 0; c < comps; c++) {
        const double scale = fmax(fmax(fabs(a[c]), fabs(b[c])), rms);
        const double d = scale > 0.0 ? fabs(a[c] - b[c]) / scale : 0.0;
        if (!(d <= worst)) {
          worst = d;
          wi = i;
        }
      }
    }
    CHECK(worst <= rtol, "%s: field %s differs from brute force by %.3g (particle id %lld)",
          what, cmp_fields[f], worst, (long long)e->s.parts[wi].id);
    if (worst > worst_all) worst_all = worst;
  }
  return worst_all;
}

/** @brief Copy the engine's particles into creation order. */
static struct part *copy_parts(const struct refsph_engine *e) {
  struct part *ref = malloc(e->s.nparts * sizeof *ref);
  if (ref == NULL) return NULL;
  for (size_t i = 0; i < e->s.nparts; i++) ref[e->s.parts[i].index] = e->s.parts[i];
  return ref;
}

/** @brief The cell trees' invariants. */
static void check_cells(const struct refsph_engine *e, const char *what) {
  const struct space *s = &e->s;
  int *in_leaf = calloc(s->nparts, sizeof *in_leaf), *in_task = calloc(s->nparts, sizeof *in_task);
  for (int c = 0; c < s->ncells; c++) {
    const struct cell *cell = &s->cells[c];
    for (int i = 0; i < cell->count; i++) {
      const struct part *p = &s->parts[cell->offset + (size_t)i];
      for (int k = 0; k < s->geom.dim; k++) {
        const double lo = cell->loc[k] - 1e-12, hi = cell->loc[k] + cell->width[k] + 1e-12;
        CHECK(p->x[k] >= lo && p->x[k] <= hi, "%s: particle %lld outside cell %d on axis %d",
              what, (long long)p->id, c, k);
      }
      if (!cell->split) {
        in_leaf[cell->offset + (size_t)i]++;
        if (i > 0)
          CHECK(s->parts[cell->offset + (size_t)i - 1].index < p->index,
                "%s: leaf %d not in creation order (sort not stable)", what, c);
      }
      if (cell->is_tcell) in_task[cell->offset + (size_t)i]++;
    }
    if (cell->split) {
      size_t off = cell->offset;
      for (int b = 0; b < cell->nprogeny; b++) {
        const struct cell *ch = &s->cells[cell->progeny[b]];
        CHECK(ch->offset == off && ch->parent == c, "%s: children of %d do not tile it", what, c);
        off += (size_t)ch->count;
      }
      CHECK(off == cell->offset + (size_t)cell->count, "%s: children of %d miss particles", what,
            c);
    } else if (cell->count > s->max_parts_per_cell) {
      int can = cell->depth < SPACE_MAX_DEPTH;
      for (int k = 0; k < s->geom.dim; k++)
        can &= 0.5 * cell->width[k] >= s->gamma_k * cell->h_max;
      CHECK(!can, "%s: leaf %d has %d particles but could split", what, c, cell->count);
    }
  }
  for (size_t i = 0; i < s->nparts; i++) {
    CHECK(in_leaf[i] == 1, "%s: particle %zu in %d leaves", what, i, in_leaf[i]);
    CHECK(in_task[i] == 1, "%s: particle %zu in %d task cells", what, i, in_task[i]);
  }
  free(in_leaf);
  free(in_task);
}

/** @brief Run one configuration in one mode. */
static void run_cfg(const struct cfg *c, int mode, int threads) {
  char what[160];
  snprintf(what, sizeof what, "%s, %s, %d threads", c->name, mode ? "deterministic" : "symmetric",
           threads);
  struct test_ics ics;
  if (test_make_ics(&ics, c->kind, c->dim, c->box, c->nper, 0.3, 7) != 0) {
    CHECK(0, "%s: no memory", what);
    return;
  }
  struct refsph_params p;
  refsph_params_default(&p);
  p.integrator = REFSPH_INTEGRATOR_GLOBAL; /* this test is of the global step */
  p.dim = c->dim;
  p.kernel = c->kernel;
  memcpy(p.box, c->box, sizeof p.box);
  p.mode = mode;
  p.threads = threads;
  p.max_parts_per_cell = c->max_parts;

  /* A. Same h: one density sum per particle (a huge tolerance accepts the first h). */
  p.h_tolerance = 1e10;
  struct refsph_engine *e = test_engine(&p, &ics);
  if (e != NULL) {
    check_cells(e, what);
    struct part *ref = copy_parts(e);
    CHECK(refsph_engine_initialise(e) == REFSPH_OK, "%s: initialise: %s", what, refsph_errmsg(e));
    runner_density_naive(&e->hp, &e->kernel, &e->s.geom, ref, e->s.nparts);
    runner_force_naive(&e->hp, &e->kernel, &e->s.geom, ref, e->s.nparts);
    char w2[200];
    snprintf(w2, sizeof w2, "%s [same h, cdim %d %d %d]", what, e->s.cdim[0], e->s.cdim[1],
             e->s.cdim[2]);
    printf("%-70s worst %.2e\n", w2, compare(e, ref, w2, RTOL_SAME_H));
    free(ref);
    refsph_engine_destroy(e);
  }

  /* B. The h solve on both sides, then force; then C: after two steps, one more
   * kick1 + drift with the cells of the last rebuild, density + force again. */
  p.h_tolerance = 1e-12;
  e = test_engine(&p, &ics);
  if (e != NULL) {
    struct part *ref = copy_parts(e);
    CHECK(refsph_engine_initialise(e) == REFSPH_OK, "%s: initialise: %s", what, refsph_errmsg(e));
    CHECK(runner_density_naive(&e->hp, &e->kernel, &e->s.geom, ref, e->s.nparts) == 0,
          "%s: brute-force h solve did not converge", what);
    runner_force_naive(&e->hp, &e->kernel, &e->s.geom, ref, e->s.nparts);
    char w2[200];
    snprintf(w2, sizeof w2, "%s [h solve]", what);
    printf("%-70s worst %.2e\n", w2, compare(e, ref, w2, RTOL_SOLVE));
    free(ref);
    const double dt = 0.5 * refsph_engine_dt(e);
    for (int s = 0; s < 2; s++)
      CHECK(refsph_engine_step(e, dt) == REFSPH_OK, "%s: step: %s", what, refsph_errmsg(e));
    CHECK(refsph_engine_kick1(e, dt) == 0 && refsph_engine_drift(e, dt) == 0, "%s: kick/drift",
          what);
    ref = copy_parts(e);
    CHECK(refsph_engine_density(e) == REFSPH_OK && refsph_engine_force(e) == REFSPH_OK,
          "%s: density/force after steps: %s", what, refsph_errmsg(e));
    CHECK(runner_density_naive(&e->hp, &e->kernel, &e->s.geom, ref, e->s.nparts) == 0,
          "%s: brute-force h solve did not converge", what);
    runner_force_naive(&e->hp, &e->kernel, &e->s.geom, ref, e->s.nparts);
    snprintf(w2, sizeof w2, "%s [after 2 steps + drift]", what);
    printf("%-70s worst %.2e\n", w2, compare(e, ref, w2, RTOL_SOLVE));
    free(ref);
    refsph_engine_destroy(e);
  }
  test_ics_free(&ics);
}

/** @brief Smoothing lengths far off the solution: the ghost's wide search and rebuild. */
static void run_h_outgrows(int mode, double factor) {
  char what[120];
  snprintf(what, sizeof what, "h ×%g off, %s", factor, mode ? "deterministic" : "symmetric");
  const double box[3] = {1, 1, 1};
  const int nper[3] = {16, 16, 16};
  struct test_ics ics;
  if (test_make_ics(&ics, test_kind_perturbed, 3, box, nper, 0.2, 3) != 0) return;
  for (size_t i = 0; i < ics.n; i++) ics.h[i] *= factor;
  struct refsph_params p;
  refsph_params_default(&p);
  p.integrator = REFSPH_INTEGRATOR_GLOBAL; /* this test is of the global step */
  p.mode = mode;
  p.threads = 2;
  p.max_parts_per_cell = 16;
  struct refsph_engine *e = test_engine(&p, &ics);
  if (e != NULL) {
    const int cdim0 = e->s.cdim[0];
    struct part *ref = copy_parts(e);
    CHECK(refsph_engine_initialise(e) == REFSPH_OK, "%s: initialise: %s", what, refsph_errmsg(e));
    CHECK(runner_density_naive(&e->hp, &e->kernel, &e->s.geom, ref, e->s.nparts) == 0,
          "%s: brute-force h solve did not converge", what);
    runner_force_naive(&e->hp, &e->kernel, &e->s.geom, ref, e->s.nparts);
    char w2[200];
    snprintf(w2, sizeof w2, "%s [cdim %d -> %d]", what, cdim0, e->s.cdim[0]);
    printf("%-70s worst %.2e\n", w2, compare(e, ref, w2, RTOL_SOLVE));
    free(ref);
    refsph_engine_destroy(e);
  }
  test_ics_free(&ics);
}

int main(void) {
  for (size_t c = 0; c < sizeof cfgs / sizeof cfgs[0]; c++)
    for (int mode = 0; mode < 2; mode++) run_cfg(&cfgs[c], mode, 1 + (int)(c % 3));
  /* Under TSan (test_util.h) each far-h factor runs in one mode only: these runs are
   * the bulk of the test's time there. */
  for (int mode = 0; mode < 2; mode++) {
    if (!TEST_UNDER_TSAN || mode == 1) run_h_outgrows(mode, 0.3);
    if (!TEST_UNDER_TSAN || mode == 0) run_h_outgrows(mode, 2.5);
  }
  return test_finish("test_cell");
}
