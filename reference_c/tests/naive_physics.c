/**
 * @file naive_physics.c
 * @brief An independent reference for the engine's physics: density (equations.md §2),
 * the h solve and prepare force (§3) and the force loop (§4), transcribed from the
 * equations in the plainest form: O(N²) loops over all pairs, the kernels written out
 * as W(r, h) and ∂W/∂r(r, h) from the table of §1, no cells, no tasks.
 *
 * It includes neither src/iact.h nor src/kernel.h nor src/hydro.h, and no other engine
 * header: only the public API (refsph.h) through test_util.h, so that a mistake in
 * the engine's pair terms, kernels or particle hooks shows here on its own. (The
 * shared-header brute force src/naive.c checks the loops, cells and tasks.)
 *
 * The engine runs `refsph_engine_initialise` (density, h solve, prepare force, force,
 * end force) on small particle sets; the reference then
 *   1. solves h from the same initial h by the §3 iteration and compares h and ρ
 *      (tolerance RTOL_SOLVE: the stopping test can pick a neighbouring iterate);
 *   2. at the engine's h, recomputes every density sum, prepare-force quantity and
 *      force term and compares each field (tolerance RTOL_SAME_H, the sums' order).
 */
#include <math.h>
#include <stdlib.h>
#include <string.h>

#include "test_util.h"

#define RTOL_SAME_H 1e-12
#define RTOL_SOLVE 1e-11
#define PI 3.14159265358979323846

/** The reference's own copy of the kernel table (equations.md §1). */
struct ref_kernel {
  int type, dim;
  double gamma; /* γ_K = H/h */
  double C;     /* normalisation */
};

static struct ref_kernel ref_kernel(int type, int dim) {
  struct ref_kernel k = {type, dim, 0.0, 0.0};
  if (type == REFSPH_KERNEL_CUBIC_SPLINE) {
    const double g2[3] = {3.0, 98.0 / 31.0, 10.0 / 3.0};
    const double C[3] = {8.0 / 3.0, 80.0 / (7.0 * PI), 16.0 / PI};
    k.gamma = sqrt(g2[dim - 1]);
    k.C = C[dim - 1];
  } else {
    const double g2[3] = {21.0 / 8.0, 18.0 / 5.0, 15.0 / 4.0};
    const double C[3] = {5.0 / 4.0, 7.0 / PI, 21.0 / (2.0 * PI)};
    k.gamma = sqrt(g2[dim - 1]);
    k.C = C[dim - 1];
  }
  return k;
}

/** w(q), 0 for q >= 1. */
static double w_of_q(const struct ref_kernel *k, double q) {
  if (q >= 1.0) return 0.0;
  if (k->type == REFSPH_KERNEL_CUBIC_SPLINE)
    return q < 0.5 ? 3.0 * q * q * q - 3.0 * q * q + 0.5 : pow(1.0 - q, 3);
  if (k->dim == 1) return pow(1.0 - q, 3) * (1.0 + 3.0 * q);
  return pow(1.0 - q, 4) * (1.0 + 4.0 * q);
}

/** w'(q), 0 for q >= 1. */
static double dw_of_q(const struct ref_kernel *k, double q) {
  if (q >= 1.0) return 0.0;
  if (k->type == REFSPH_KERNEL_CUBIC_SPLINE)
    return q < 0.5 ? 9.0 * q * q - 6.0 * q : -3.0 * pow(1.0 - q, 2);
  if (k->dim == 1) return -12.0 * q * pow(1.0 - q, 2);
  return -20.0 * q * pow(1.0 - q, 3);
}

/** W(r, h) = C / H^d w(r/H). */
static double W(const struct ref_kernel *k, double r, double h) {
  const double H = k->gamma * h;
  return k->C / pow(H, k->dim) * w_of_q(k, r / H);
}

/** ∂W/∂r = C / H^(d+1) w'(r/H). */
static double dWdr(const struct ref_kernel *k, double r, double h) {
  const double H = k->gamma * h;
  return k->C / pow(H, k->dim + 1) * dw_of_q(k, r / H);
}

/** ∂W/∂h = −(1/h) (d W + r ∂W/∂r). */
static double dWdh(const struct ref_kernel *k, double r, double h) {
  return -(k->dim * W(k, r, h) + r * dWdr(k, r, h)) / h;
}

/** One particle set and everything the reference computes for it. */
struct ref {
  size_t n;
  int dim;
  struct ref_kernel k;
  double box[3];
  const double *x, *v, *m, *u;
  double *h, *rho, *rho_dh, *wcount, *wcount_dh, *div_v, *rot_v;
  double *P, *c, *f, *B, *a, *u_dt, *h_dt, *v_sig;
};

/** x_i − x_j with the minimum image on the active axes. */
static void sep(const struct ref *s, size_t i, size_t j, double dx[3]) {
  for (int a = 0; a < 3; a++) {
    double d = s->x[3 * i + a] - s->x[3 * j + a];
    if (a < s->dim) {
      const double L = s->box[a];
      if (d > 0.5 * L) d -= L;
      if (d < -0.5 * L) d += L;
    }
    dx[a] = d;
  }
}

/** §2 for particle i at smoothing length h; returns the neighbours j != i within H. */
static int density_at(struct ref *s, size_t i, double h) {
  const double H = s->k.gamma * h;
  double rho = 0, rho_dh = 0, n = 0, n_dh = 0, div = 0, rot[3] = {0, 0, 0};
  int ngb = 0;
  for (size_t j = 0; j < s->n; j++) {
    double dx[3];
    sep(s, i, j, dx);
    const double r = sqrt(dx[0] * dx[0] + dx[1] * dx[1] + dx[2] * dx[2]);
    if (!(r < H)) continue;
    rho += s->m[j] * W(&s->k, r, h);
    n += W(&s->k, r, h);
    rho_dh += s->m[j] * dWdh(&s->k, r, h);
    n_dh += dWdh(&s->k, r, h);
    if (j == i) continue;
    ngb++;
    if (r == 0.0) continue;
    double dv[3];
    for (int a = 0; a < 3; a++) dv[a] = s->v[3 * i + a] - s->v[3 * j + a];
    const double g = s->m[j] * dWdr(&s->k, r, h) / r;
    div += g * (dv[0] * dx[0] + dv[1] * dx[1] + dv[2] * dx[2]);
    rot[0] += g * (dv[1] * dx[2] - dv[2] * dx[1]);
    rot[1] += g * (dv[2] * dx[0] - dv[0] * dx[2]);
    rot[2] += g * (dv[0] * dx[1] - dv[1] * dx[0]);
  }
  s->rho[i] = rho;
  s->rho_dh[i] = rho_dh;
  s->wcount[i] = n;
  s->wcount_dh[i] = n_dh;
  s->div_v[i] = -div / rho;
  for (int a = 0; a < 3; a++) s->rot_v[3 * i + a] = rot[a] / rho;
  return ngb;
}

/** §3: the safeguarded Newton iteration for h_i, from h0; returns 0 when converged. */
static int solve_h(struct ref *s, size_t i, double h0, const struct refsph_params *p) {
  const int d = s->dim;
  const double target = pow(p->eta, d);
  double left = p->h_min, right = p->h_max, h_old = h0;
  for (int iter = 1; iter <= p->max_h_iterations; iter++) {
    const int ngb = density_at(s, i, h_old);
    double h_new;
    const double F = pow(h_old, d) * s->wcount[i] - target;
    const double dF = pow(h_old, d) * s->wcount_dh[i] + d * pow(h_old, d - 1) * s->wcount[i];
    if (ngb == 0) {
      h_new = fmin(2.0 * h_old, p->h_max);
    } else {
      if ((h_old >= p->h_max && F < 0) || (h_old <= p->h_min && F > 0)) {
        s->h[i] = h_old;
        return 0;
      }
      if (F < 0) left = fmax(left, h_old);
      if (F > 0) right = fmin(right, h_old);
      h_new = h_old - F / dF;
      if (dF == 0.0 || !isfinite(h_new)) h_new = F < 0 ? 2.0 * h_old : 0.5 * h_old;
      h_new = fmin(fmax(h_new, 0.5 * h_old), 2.0 * h_old);
      h_new = fmin(fmax(h_new, left), right);
    }
    if (fabs(h_new - h_old) <= p->h_tolerance * h_old) {
      s->h[i] = h_old;
      return 0;
    }
    if ((h_new == left && h_old == right) || (h_new == right && h_old == left))
      h_new = pow((pow(left, d) + pow(right, d)) / 2.0, 1.0 / d);
    h_old = h_new;
  }
  return 1;
}

/** §3 prepare force for every particle (density sums at s->h). */
static void prepare_force(struct ref *s, const struct refsph_params *p) {
  for (size_t i = 0; i < s->n; i++) {
    s->P[i] = (p->gamma - 1.0) * s->rho[i] * s->u[i];
    s->c[i] = sqrt(p->gamma * s->P[i] / s->rho[i]);
    const double phi = s->h[i] / (s->dim * s->wcount[i]);
    const double G = phi * s->wcount_dh[i];
    s->f[i] = G < -0.9999 ? 0.0 : phi * s->rho_dh[i] / (1.0 + G);
    const double div = fabs(s->div_v[i]);
    const double *w = &s->rot_v[3 * i];
    const double curl = sqrt(w[0] * w[0] + w[1] * w[1] + w[2] * w[2]);
    const double den = div + curl + 1e-4 * s->c[i] / s->h[i];
    s->B[i] = den == 0.0 ? 0.0 : p->alpha * div / den;
  }
}

/** §4: the force on every particle, each pair seen from i, then end force. */
static void force(struct ref *s) {
  const double beta = 3.0;
  for (size_t i = 0; i < s->n; i++) {
    double a[3] = {0, 0, 0}, udt = 0, hdt = 0, vsig_i = 2.0 * s->c[i];
    for (size_t j = 0; j < s->n; j++) {
      if (j == i) continue;
      double dx[3], dv[3];
      sep(s, i, j, dx);
      const double r = sqrt(dx[0] * dx[0] + dx[1] * dx[1] + dx[2] * dx[2]);
      const double Hi = s->k.gamma * s->h[i], Hj = s->k.gamma * s->h[j];
      if (r == 0.0 || !(r < fmax(Hi, Hj))) continue;
      for (int c = 0; c < 3; c++) dv[c] = s->v[3 * i + c] - s->v[3 * j + c];
      const double Wi = r < Hi ? dWdr(&s->k, r, s->h[i]) : 0.0;
      const double Wj = r < Hj ? dWdr(&s->k, r, s->h[j]) : 0.0;
      const double fij = 1.0 - s->f[i] / s->m[j];
      const double fji = 1.0 - s->f[j] / s->m[i];
      const double wij = dv[0] * dx[0] + dv[1] * dx[1] + dv[2] * dx[2];
      const double mu = fmin(wij, 0.0) / r;
      const double vsig = s->c[i] + s->c[j] - beta * mu;
      const double Pi = -0.25 * vsig * (s->B[i] + s->B[j]) * mu / ((s->rho[i] + s->rho[j]) / 2.0);
      const double visc = 0.5 * Pi * (fij * Wi + fji * Wj) / r;
      const double Pi_r2 = s->P[i] / (s->rho[i] * s->rho[i]);
      const double Pj_r2 = s->P[j] / (s->rho[j] * s->rho[j]);
      const double sph = (fij * Pi_r2 * Wi + fji * Pj_r2 * Wj) / r;
      for (int c = 0; c < 3; c++) a[c] -= s->m[j] * (sph + visc) * dx[c];
      udt += s->m[j] * (fij * Pi_r2 * wij * Wi / r + 0.5 * visc * wij);
      hdt -= s->m[j] * (wij / r) / s->rho[j] * fij * Wi;
      vsig_i = fmax(vsig_i, vsig);
    }
    for (int c = 0; c < 3; c++) s->a[3 * i + c] = a[c];
    s->u_dt[i] = udt;
    s->h_dt[i] = hdt * s->h[i] / s->dim;
    s->v_sig[i] = vsig_i;
  }
}

/** Worst |a − b| / max(|a|, |b|, rms of the field) over the particles (equations.md §6). */
static double diff(const double *a, const double *b, size_t len) {
  double ss = 0.0, worst = 0.0;
  for (size_t q = 0; q < len; q++) ss += b[q] * b[q];
  const double rms = sqrt(ss / (double)(len > 0 ? len : 1));
  for (size_t q = 0; q < len; q++) {
    const double scale = fmax(fmax(fabs(a[q]), fabs(b[q])), rms);
    if (scale > 0.0) worst = fmax(worst, fabs(a[q] - b[q]) / scale);
  }
  return worst;
}

/** One configuration. */
struct cfg {
  const char *name;
  int dim, kernel, kind, nper;
};

static const struct cfg cfgs[] = {
    {"1d perturbed cubic", 1, 0, test_kind_perturbed, 48},
    {"1d sod wendland", 1, 1, test_kind_sod, 48},
    {"2d perturbed cubic", 2, 0, test_kind_perturbed, 12},
    {"2d clustered wendland", 2, 1, test_kind_clustered, 12},
    {"3d perturbed cubic", 3, 0, test_kind_perturbed, 6},
    {"3d clustered cubic", 3, 0, test_kind_clustered, 6},
    {"3d perturbed wendland", 3, 1, test_kind_perturbed, 6},
};

/** Compare field @p name of the engine with the reference array @p ref. */
static void check_field(struct refsph_engine *e, const char *cfg, const char *name,
                        const double *ref, size_t comps, size_t n, double tol, double *worst) {
  double *got = malloc(comps * n * sizeof *got);
  if (got == NULL) return;
  CHECK(refsph_engine_get_field(e, name, got) == REFSPH_OK, "%s: get %s", cfg, name);
  const double d = diff(got, ref, comps * n);
  CHECK(d <= tol, "%s: %s differs from the reference by %.3g (tolerance %.0e)", cfg, name, d,
        tol);
  if (d > *worst) *worst = d;
  free(got);
}

static void run(const struct cfg *c) {
  const double box[3] = {1, 1, 1};
  const int nper[3] = {c->nper, c->dim > 1 ? c->nper : 1, c->dim > 2 ? c->nper : 1};
  struct test_ics ics;
  if (test_make_ics(&ics, (enum test_kind)c->kind, c->dim, box, nper, 0.3, 17) != 0) {
    CHECK(0, "%s: no memory", c->name);
    return;
  }
  struct refsph_params p;
  refsph_params_default(&p);
  p.integrator = REFSPH_INTEGRATOR_GLOBAL; /* this test is of the global step */
  p.dim = c->dim;
  p.kernel = c->kernel;
  p.threads = 2;
  p.max_parts_per_cell = 16;
  struct refsph_engine *e = test_engine(&p, &ics);
  if (e == NULL) {
    test_ics_free(&ics);
    return;
  }
  CHECK(refsph_engine_initialise(e) == REFSPH_OK, "%s: initialise: %s", c->name,
        refsph_errmsg(e));
  const size_t n = ics.n;
  struct ref s = {.n = n, .dim = c->dim, .k = ref_kernel(c->kernel, c->dim),
                  .box = {box[0], box[1], box[2]}, .x = ics.x, .v = ics.v, .m = ics.m,
                  .u = ics.u};
  double *buf = calloc(24 * n, sizeof *buf);
  if (buf == NULL) {
    CHECK(0, "%s: no memory", c->name);
    refsph_engine_destroy(e);
    test_ics_free(&ics);
    return;
  }
  double **one[] = {&s.h, &s.rho, &s.rho_dh, &s.wcount, &s.wcount_dh, &s.div_v, &s.P, &s.c,
                    &s.f, &s.B, &s.u_dt, &s.h_dt, &s.v_sig};
  double *next = buf;
  for (size_t q = 0; q < sizeof one / sizeof one[0]; q++, next += n) *one[q] = next;
  s.rot_v = next;
  s.a = next + 3 * n;

  /* 1. The h solve, from the same initial h. */
  size_t failed = 0;
  for (size_t i = 0; i < n; i++) failed += (size_t)solve_h(&s, i, ics.h[i], &p);
  CHECK(failed == 0, "%s: the reference h solve failed for %zu particles", c->name, failed);
  double worst_solve = 0.0;
  check_field(e, c->name, "h", s.h, 1, n, RTOL_SOLVE, &worst_solve);
  check_field(e, c->name, "rho", s.rho, 1, n, RTOL_SOLVE, &worst_solve);

  /* 2. Everything else at the engine's h. */
  CHECK(refsph_engine_get_field(e, "h", s.h) == REFSPH_OK, "%s: get h", c->name);
  for (size_t i = 0; i < n; i++) density_at(&s, i, s.h[i]);
  prepare_force(&s, &p);
  force(&s);
  double worst = 0.0;
  const struct {
    const char *name;
    const double *ref;
    size_t comps;
  } fields[] = {{"rho", s.rho, 1},        {"rho_dh", s.rho_dh, 1},   {"wcount", s.wcount, 1},
                {"wcount_dh", s.wcount_dh, 1}, {"div_v", s.div_v, 1}, {"rot_v", s.rot_v, 3},
                {"pressure", s.P, 1},     {"soundspeed", s.c, 1},   {"f_gradh", s.f, 1},
                {"balsara", s.B, 1},      {"a_hydro", s.a, 3},      {"u_dt", s.u_dt, 1},
                {"h_dt", s.h_dt, 1},      {"v_sig", s.v_sig, 1}};
  for (size_t q = 0; q < sizeof fields / sizeof fields[0]; q++) {
    /* In 1D the curl is 0 on both sides; rms 0 makes the relative test exact. */
    check_field(e, c->name, fields[q].name, fields[q].ref, fields[q].comps, n, RTOL_SAME_H,
                &worst);
  }
  printf("%-24s N = %4zu: h solve within %.2e, density and force within %.2e\n", c->name, n,
         worst_solve, worst);
  free(buf);
  refsph_engine_destroy(e);
  test_ics_free(&ics);
}

int main(void) {
  for (size_t q = 0; q < sizeof cfgs / sizeof cfgs[0]; q++) run(&cfgs[q]);
  return test_finish("naive_physics");
}
