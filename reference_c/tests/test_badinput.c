/**
 * @file test_badinput.c
 * @brief Every class of bad input (docs/conventions.md "Bad input") returns the right
 * code and a message naming the field, the particle id and the value — in the words
 * of jaxsph/checks.py — and leaks nothing (run under AddressSanitizer).
 */
#include <math.h>
#include <stdlib.h>
#include <string.h>

#include "test_util.h"

/** A small valid set (3D, 6³ lattice). */
static struct test_ics base;

/** @brief Create with a modified copy of the base set; check code and message. */
static void expect(const char *what, const struct refsph_params *p, const struct test_ics *ics,
                   int code, const char *msg) {
  struct refsph_engine *e = (struct refsph_engine *)&base; /* must be reset to NULL */
  char buf[512] = "untouched";
  const int st = refsph_engine_create(p, ics->n, ics->id, ics->x, ics->v, ics->m, ics->h, ics->u,
                                      &e, buf, sizeof buf);
  CHECK(st == code, "%s: code %d, want %d (%s)", what, st, code, buf);
  CHECK(e == NULL, "%s: engine not NULL after a failure", what);
  CHECK(strcmp(buf, msg) == 0, "%s: message\n  '%s'\nwant\n  '%s'", what, buf, msg);
  if (st == REFSPH_OK) refsph_engine_destroy(e);
}

/** @brief A copy of the base set. */
static struct test_ics copy(void) {
  struct test_ics c = base;
  c.id = malloc(base.n * sizeof *c.id);
  c.x = malloc(3 * base.n * sizeof *c.x);
  c.v = malloc(3 * base.n * sizeof *c.v);
  c.m = malloc(base.n * sizeof *c.m);
  c.h = malloc(base.n * sizeof *c.h);
  c.u = malloc(base.n * sizeof *c.u);
  memcpy(c.id, base.id, base.n * sizeof *c.id);
  memcpy(c.x, base.x, 3 * base.n * sizeof *c.x);
  memcpy(c.v, base.v, 3 * base.n * sizeof *c.v);
  memcpy(c.m, base.m, base.n * sizeof *c.m);
  memcpy(c.h, base.h, base.n * sizeof *c.h);
  memcpy(c.u, base.u, base.n * sizeof *c.u);
  return c;
}

int main(void) {
  const double box[3] = {1, 1, 1};
  const int nper[3] = {6, 6, 6};
  if (test_make_ics(&base, test_kind_lattice, 3, box, nper, 0.0, 1) != 0) return 1;
  struct refsph_params p;
  refsph_params_default(&p);
  p.integrator = REFSPH_INTEGRATOR_GLOBAL; /* this test is of the global step */
  const double nan = NAN;

  struct test_ics c = copy();
  c.x[3 * 5 + 1] = nan;
  expect("nan position", &p, &c, REFSPH_EINVAL, "y of particle 38 is nan, must be finite");
  test_ics_free(&c);
  c = copy();
  c.v[3 * 2 + 0] = INFINITY;
  expect("inf velocity", &p, &c, REFSPH_EINVAL, "v_x of particle 17 is inf, must be finite");
  test_ics_free(&c);
  c = copy();
  c.m[4] = 0.0;
  expect("zero mass", &p, &c, REFSPH_EINVAL, "m of particle 31 is 0, must be > 0");
  test_ics_free(&c);
  c = copy();
  c.h[17] = -0.1;
  expect("negative h", &p, &c, REFSPH_EINVAL, "h of particle 122 is -0.1, must be > 0");
  test_ics_free(&c);
  c = copy();
  c.u[3] = -1e-5;
  expect("negative u", &p, &c, REFSPH_EINVAL, "u of particle 24 is -1e-05, must be >= 0");
  test_ics_free(&c);
  c = copy();
  c.x[3 * 9 + 2] = 1.5;
  expect("outside the box", &p, &c, REFSPH_EINVAL, "z of particle 66 is 1.5, must be in [0, 1)");
  test_ics_free(&c);
  c = copy();
  c.x[3 * 9 + 0] = -0.25;
  expect("negative position", &p, &c, REFSPH_EINVAL,
         "x of particle 66 is -0.25, must be in [0, 1)");
  test_ics_free(&c);
  c = copy();
  c.id[8] = c.id[3];
  expect("duplicate id", &p, &c, REFSPH_EINVAL,
         "id 24 is used by 2 particles (at indices 3, 8), ids must be unique");
  test_ics_free(&c);
  c = copy();
  c.id[2] = -4;
  expect("negative id", &p, &c, REFSPH_EINVAL, "id of particle -4 is -4, must be >= 0");
  test_ics_free(&c);
  c = copy();
  c.h[0] = 0.3;
  expect("search radius >= L/2", &p, &c, REFSPH_EINVAL,
         "h of particle 3 is 0.3, must be < 0.273861 (search radius gamma_K h = 0.547723 must "
         "be < L/2 = 0.5 on axis x)");
  test_ics_free(&c);
  c = copy();
  c.n = 0;
  expect("no particles", &p, &c, REFSPH_EINVAL, "no particles (N = 0), need at least one");
  test_ics_free(&c);

  /* Beyond dim: a 2D run with a z coordinate / v_z. */
  struct refsph_params p2 = p;
  p2.dim = 2;
  c = copy();
  for (size_t i = 0; i < c.n; i++) c.x[3 * i + 2] = 0.0;
  c.v[3 * 7 + 2] = 0.5;
  expect("v_z in 2D", &p2, &c, REFSPH_EINVAL,
         "Dimension is 2 but particle 52 has v_z = 0.5, must be 0");
  c.v[3 * 7 + 2] = 0.0;
  c.x[3 * 1 + 2] = 0.25;
  expect("z in 2D", &p2, &c, REFSPH_EINVAL,
         "Dimension is 2 but particle 10 has z = 0.25, must be 0");
  test_ics_free(&c);

  /* Parameters. */
  struct refsph_params q = p;
  q.kernel = 7;
  expect("unknown kernel", &q, &base, REFSPH_EINVAL,
         "kernel is 7, must be one of cubic_spline (0), wendland_c2 (1)");
  q = p;
  q.mode = 3;
  expect("unknown mode", &q, &base, REFSPH_EINVAL,
         "mode is 3, must be one of symmetric (0), deterministic (1)");
  q = p;
  q.threads = 0;
  expect("zero threads", &q, &base, REFSPH_EINVAL, "threads is 0, must be >= 1");
  q = p;
  q.dim = 4;
  expect("dim 4", &q, &base, REFSPH_EINVAL, "dim is 4, must be 1, 2 or 3");
  q = p;
  q.box[1] = 0.0;
  expect("zero box side", &q, &base, REFSPH_EINVAL,
         "box is [1.0, 0.0, 1.0], must be 3 finite positive sides");
  q = p;
  q.eta = -1.0;
  expect("negative eta", &q, &base, REFSPH_EINVAL, "eta is -1.0, must be > 0.0");
  q = p;
  q.gamma = 1.0;
  expect("gamma 1", &q, &base, REFSPH_EINVAL, "gamma is 1.0, must be > 1.0");
  q = p;
  q.h_min = 2.0;
  q.h_max = 1.0;
  expect("h_min > h_max", &q, &base, REFSPH_EINVAL,
         "h_min, h_max are 2.0, 1.0: need 0 <= h_min < h_max");
  q = p;
  q.max_h_iterations = 0;
  expect("no h iterations", &q, &base, REFSPH_EINVAL, "max_h_iterations is 0, must be >= 1");
  expect("NULL params", NULL, &base, REFSPH_EINVAL, "params is NULL");
  CHECK(refsph_engine_create(&p, base.n, base.id, base.x, base.v, base.m, base.h, base.u, NULL,
                             NULL, 0) == REFSPH_EINVAL, "NULL out accepted");
  c = base;
  c.m = NULL;
  expect("NULL array", &p, &c, REFSPH_EINVAL, "a particle array (id, x, v, m, h or u) is NULL");

  /* On a live engine: set_field, step, get_field. */
  struct refsph_engine *e = test_engine(&p, &base);
  if (e != NULL) {
    double *buf = malloc(3 * base.n * sizeof *buf);
    refsph_engine_get_field(e, "h", buf);
    buf[11] = nan;
    CHECK(refsph_engine_set_field(e, "h", buf) == REFSPH_EINVAL &&
              !strcmp(refsph_errmsg(e), "h of particle 80 is nan, must be finite"),
          "set_field nan h: %s", refsph_errmsg(e));
    refsph_engine_get_field(e, "x", buf);
    buf[3 * 4 + 0] = 1.0;
    CHECK(refsph_engine_set_field(e, "x", buf) == REFSPH_EINVAL &&
              !strcmp(refsph_errmsg(e), "x of particle 31 is 1, must be in [0, 1)"),
          "set_field x = L: %s", refsph_errmsg(e));
    refsph_engine_get_field(e, "rho", buf);
    buf[2] = INFINITY;
    CHECK(refsph_engine_set_field(e, "rho", buf) == REFSPH_EINVAL &&
              !strcmp(refsph_errmsg(e), "rho of particle 17 is inf, must be finite"),
          "set_field inf rho: %s", refsph_errmsg(e));
    CHECK(refsph_engine_set_field(e, "nosuch", buf) == REFSPH_EINVAL &&
              !strcmp(refsph_errmsg(e), "unknown field 'nosuch'"),
          "unknown field: %s", refsph_errmsg(e));
    CHECK(refsph_engine_get_field(e, "nosuch", buf) == REFSPH_EINVAL, "get unknown field");
    CHECK(refsph_field_components("nosuch") == 0 && refsph_field_components("a_hydro") == 3 &&
              refsph_field_components("id") == 1, "field components");
    CHECK(refsph_engine_step(e, 0.0) == REFSPH_EINVAL, "step before initialise accepted");
    CHECK(refsph_engine_step(e, nan) == REFSPH_EINVAL &&
              !strcmp(refsph_errmsg(e), "dt is nan, must be a number"),
          "step nan: %s", refsph_errmsg(e));
    CHECK(refsph_engine_kick1(e, -1.0) == REFSPH_EINVAL, "negative kick accepted");
    CHECK(refsph_engine_initialise(e) == REFSPH_OK, "initialise after errors: %s",
          refsph_errmsg(e));
    CHECK(refsph_engine_step(e, 0.0) == REFSPH_OK, "step after errors: %s", refsph_errmsg(e));
    free(buf);
    refsph_engine_destroy(e);
  }

  /* The h solve: no convergence in 1 sum; a radius that must outgrow the box. */
  q = p;
  q.max_h_iterations = 1;
  c = copy();
  for (size_t i = 0; i < c.n; i++) c.h[i] *= 0.7;
  e = test_engine(&q, &c);
  if (e != NULL) {
    CHECK(refsph_engine_initialise(e) == REFSPH_ENOCONV &&
              strstr(refsph_errmsg(e), "smoothing length did not converge in 1 density sums "
                                       "for 216 particles (ids 3, 10, 17, 24,") != NULL,
          "no convergence: %s", refsph_errmsg(e));
    refsph_engine_destroy(e);
  }
  test_ics_free(&c);
  const int nper2[3] = {3, 3, 3};
  struct test_ics few;
  test_make_ics(&few, test_kind_lattice, 3, box, nper2, 0.0, 1);
  for (size_t i = 0; i < few.n; i++) few.h[i] = 0.1;
  e = test_engine(&p, &few);
  if (e != NULL) {
    CHECK(refsph_engine_initialise(e) == REFSPH_EINVAL &&
              strstr(refsph_errmsg(e), "in the smoothing-length solve: search radius gamma_K h "
                                       "must be < L/2 = 0.5 on axis x") != NULL,
          "h outgrowing the box: %s", refsph_errmsg(e));
    refsph_engine_destroy(e);
  }
  test_ics_free(&few);
  refsph_engine_destroy(NULL);
  CHECK(refsph_errmsg(NULL)[0] == '\0', "errmsg(NULL)");
  test_ics_free(&base);
  return test_finish("test_badinput");
}
