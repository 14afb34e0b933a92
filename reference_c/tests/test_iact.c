/**
 * @file test_iact.c
 * @brief Kernels and pair terms: every kernel integrates to 1 (quadrature, 1e-12),
 * ∂W/∂r matches a finite difference, the symmetric and nonsym pair terms agree
 * bitwise, the force is antisymmetric (pairwise momentum conservation), and the
 * density loop gives ∇·v = d for v = x and ∇×v_z = −2 for v = (y, −x, 0) (to the few
 * per cent of the SPH estimate's discretisation error on a lattice: a check of signs and
 * normalisation).
 */
#include <math.h>
#include <stdlib.h>
#include <string.h>

#include "engine.h"
#include "iact.h"
#include "kernel.h"
#include "test_util.h"

/** @brief ∫ W dV over R^d for h = 1 by composite Simpson on [0, H] (split at H/2). */
static double kernel_integral(const struct kernel *k) {
  const double H = k->gamma;
  const int n = 20000;
  double total = 0.0;
  for (int piece = 0; piece < 2; piece++) {
    const double a = piece * 0.5 * H, b = (piece + 1) * 0.5 * H, dr = (b - a) / n;
    double s = 0.0;
    for (int i = 0; i <= n; i++) {
      const double r = a + i * dr;
      /* Evaluate just inside the piece at its ends (the cubic spline's branches). */
      const double re = i == 0 ? r + 1e-300 : i == n ? r * (1.0 - 1e-16) : r;
      const double shell = k->dim == 1 ? 2.0 : k->dim == 2 ? 2.0 * KERNEL_PI * re
                                                            : 4.0 * KERNEL_PI * re * re;
      const double w = (i == 0 || i == n) ? 1.0 : (i % 2 ? 4.0 : 2.0);
      s += w * shell * kernel_W(k, re, 1.0);
    }
    total += s * dr / 3.0;
  }
  return total;
}

/** @brief Random vector with components in [−1, 1) on the first @p dim axes. */
static void rand_vec(uint64_t *rng, int dim, double v[3]) {
  for (int a = 0; a < 3; a++) v[a] = a < dim ? 2.0 * test_rand(rng) - 1.0 : 0.0;
}

/** @brief Density on a 3D lattice with a linear velocity field; check ∇·v and ∇×v. */
static void check_div_curl(int kernel) {
  const double box[3] = {1, 1, 1};
  const int nper[3] = {12, 12, 12};
  struct test_ics ics;
  if (test_make_ics(&ics, test_kind_lattice, 3, box, nper, 0.0, 1) != 0) return;
  /* Centre particle: the one nearest (0.5, 0.5, 0.5); fields linear about it. */
  for (int field = 0; field < 2; field++) {
    for (size_t i = 0; i < ics.n; i++) {
      const double *x = &ics.x[3 * i];
      double *v = &ics.v[3 * i];
      if (field == 0) {
        for (int a = 0; a < 3; a++) v[a] = x[a] - 0.5;
      } else {
        v[0] = x[1] - 0.5;
        v[1] = -(x[0] - 0.5);
        v[2] = 0.0;
      }
    }
    struct refsph_params p;
    refsph_params_default(&p);
    p.integrator = REFSPH_INTEGRATOR_GLOBAL; /* this test is of the global step */
    p.kernel = kernel;
    struct refsph_engine *e = test_engine(&p, &ics);
    if (e == NULL) break;
    CHECK(refsph_engine_initialise(e) == REFSPH_OK, "initialise: %s", refsph_errmsg(e));
    double *div = malloc(ics.n * sizeof *div), *rot = malloc(3 * ics.n * sizeof *rot);
    refsph_engine_get_field(e, "div_v", div);
    refsph_engine_get_field(e, "rot_v", rot);
    size_t c = 0;
    double best = 1e9;
    for (size_t i = 0; i < ics.n; i++) {
      double d2 = 0.0;
      for (int a = 0; a < 3; a++) d2 += (ics.x[3 * i + a] - 0.5) * (ics.x[3 * i + a] - 0.5);
      if (d2 < best) {
        best = d2;
        c = i;
      }
    }
    if (field == 0)
      CHECK(fabs(div[c] - 3.0) < 0.1, "kernel %d: div v = %.6f for v = x, want 3", kernel,
            div[c]);
    else
      CHECK(fabs(rot[3 * c + 2] + 2.0) < 0.1 && fabs(div[c]) < 1e-10,
            "kernel %d: curl_z = %.6f (want -2), div = %.3g (want 0) for v = (y, -x, 0)",
            kernel, rot[3 * c + 2], div[c]);
    /* The solved h meets h^d n = η^d. */
    double *h = malloc(ics.n * sizeof *h), *n = malloc(ics.n * sizeof *n);
    refsph_engine_get_field(e, "h", h);
    refsph_engine_get_field(e, "wcount", n);
    const double target = pow(1.2348, 3);
    CHECK(fabs(h[c] * h[c] * h[c] * n[c] - target) < 1e-9 * target,
          "kernel %d: h^3 n = %.15g, want eta^3 = %.15g", kernel, h[c] * h[c] * h[c] * n[c],
          target);
    free(h);
    free(n);
    free(div);
    free(rot);
    refsph_engine_destroy(e);
  }
  test_ics_free(&ics);
}

int main(void) {
  for (int type = 0; type < 2; type++)
    for (int dim = 1; dim <= 3; dim++) {
      struct kernel k;
      CHECK(kernel_init(&k, type, dim) == 0, "kernel_init(%d, %d)", type, dim);
      const double I = kernel_integral(&k);
      CHECK(fabs(I - 1.0) < 1e-12, "kernel %d in %dD integrates to %.17g", type, dim, I);
      /* ∂W/∂r against a central difference; W and ∂W/∂r vanish at and beyond H. */
      for (double u = 0.05; u < k.gamma; u += 0.0937) {
        const double eps = 1e-6;
        const double fd = (kernel_W(&k, u + eps, 1.0) - kernel_W(&k, u - eps, 1.0)) / (2 * eps);
        CHECK(fabs(fd - kernel_dW_dr(&k, u, 1.0)) < 1e-7, "kernel %d %dD: dW/dr(%g) = %g, fd %g",
              type, dim, u, kernel_dW_dr(&k, u, 1.0), fd);
      }
      CHECK(kernel_W(&k, k.gamma, 1.0) == 0.0 && kernel_dW_dr(&k, 1.5 * k.gamma, 1.0) == 0.0,
            "kernel %d %dD: nonzero outside the support", type, dim);
      const double gamma_exact = type == 0 ? (dim == 1 ? sqrt(3.0) : dim == 2 ? sqrt(98.0 / 31.0)
                                                                               : sqrt(10.0 / 3.0))
                                           : (dim == 1 ? sqrt(21.0 / 8.0) : dim == 2 ? sqrt(18.0 / 5.0)
                                                                                     : sqrt(15.0 / 4.0));
      CHECK(k.gamma == gamma_exact, "kernel %d %dD: gamma_K %.17g", type, dim, k.gamma);

      /* Pair terms: symmetric = nonsym from each side, bitwise; force antisymmetric. */
      uint64_t rng = 1234 + (uint64_t)(10 * type + dim);
      for (int trial = 0; trial < 200; trial++) {
        double dx[3], dv[3], mdx[3], mdv[3];
        rand_vec(&rng, dim, dx);
        rand_vec(&rng, dim, dv);
        for (int a = 0; a < 3; a++) {
          dx[a] *= 0.6;
          mdx[a] = -dx[a];
          mdv[a] = -dv[a];
        }
        const double r2 = dx[0] * dx[0] + dx[1] * dx[1] + dx[2] * dx[2];
        const double hi = 0.3 + 0.3 * test_rand(&rng), hj = 0.3 + 0.3 * test_rand(&rng);
        const double mi = 0.5 + test_rand(&rng), mj = 0.5 + test_rand(&rng);
        const double Hi = k.gamma * hi, Hj = k.gamma * hj;
        struct part_density di, dj, ni, nj;
        memset(&di, 0, sizeof di);
        memset(&dj, 0, sizeof dj);
        memset(&ni, 0, sizeof ni);
        memset(&nj, 0, sizeof nj);
        iact_density(&k, r2, dx, dv, mi, mj, Hi * Hi, Hj * Hj, 1.0 / Hi, 1.0 / Hj, &di, &dj);
        if (r2 < Hi * Hi) iact_nonsym_density(&k, sqrt(r2), dx, dv, mj, 1.0 / Hi, &ni);
        if (r2 < Hj * Hj) iact_nonsym_density(&k, sqrt(r2), mdx, mdv, mi, 1.0 / Hj, &nj);
        CHECK(!memcmp(&di, &ni, sizeof di) && !memcmp(&dj, &nj, sizeof dj),
              "kernel %d %dD: symmetric density term differs from nonsym (trial %d)", type, dim,
              trial);
        struct part pi, pj;
        memset(&pi, 0, sizeof pi);
        memset(&pj, 0, sizeof pj);
        pi.m = mi, pj.m = mj, pi.h = hi, pj.h = hj;
        pi.density.rho = 1.0 + test_rand(&rng), pj.density.rho = 1.0 + test_rand(&rng);
        pi.force.pressure = test_rand(&rng), pj.force.pressure = test_rand(&rng);
        pi.force.soundspeed = 1.0 + test_rand(&rng), pj.force.soundspeed = 1.0 + test_rand(&rng);
        pi.force.f_gradh = 0.1 * test_rand(&rng), pj.force.f_gradh = 0.1 * test_rand(&rng);
        pi.force.balsara = 0.8 * test_rand(&rng), pj.force.balsara = 0.8 * test_rand(&rng);
        struct force_in fi, fj;
        iact_force_in(&k, &pi, &fi);
        iact_force_in(&k, &pj, &fj);
        struct force_acc ai, aj, bi, bj;
        memset(&ai, 0, sizeof ai);
        memset(&aj, 0, sizeof aj);
        memset(&bi, 0, sizeof bi);
        memset(&bj, 0, sizeof bj);
        const double Hm = fmax(Hi, Hj);
        if (r2 == 0.0 || r2 >= Hm * Hm) continue;
        iact_force(&k, r2, dx, dv, &fi, &fj, &ai, &aj);
        iact_nonsym_force(&k, r2, dx, dv, &fi, &fj, &bi);
        iact_nonsym_force(&k, r2, mdx, mdv, &fj, &fi, &bj);
        CHECK(!memcmp(&ai, &bi, sizeof ai) && !memcmp(&aj, &bj, sizeof aj),
              "kernel %d %dD: symmetric force term differs from nonsym (trial %d)", type, dim,
              trial);
        for (int a = 0; a < 3; a++)
          CHECK(mi * ai.a[a] == -(mj * aj.a[a]) || fabs(mi * ai.a[a] + mj * aj.a[a]) <=
                    1e-15 * fabs(mi * ai.a[a]),
                "kernel %d %dD: m_i a_i + m_j a_j = %g (trial %d)", type, dim,
                mi * ai.a[a] + mj * aj.a[a], trial);
        /* Energy: m_i du_i + m_j du_j + m_i v_i·a_i + m_j v_j·a_j = 0 for v_j = 0, v_i = dv. */
        const double dE = mi * ai.u_dt + mj * aj.u_dt +
                          mi * (dv[0] * ai.a[0] + dv[1] * ai.a[1] + dv[2] * ai.a[2]);
        const double scale = fabs(mi * ai.u_dt) + fabs(mj * aj.u_dt) +
                             fabs(mi * (dv[0] * ai.a[0] + dv[1] * ai.a[1] + dv[2] * ai.a[2]));
        CHECK(fabs(dE) <= 1e-13 * scale + 1e-300, "kernel %d %dD: pair energy change %g of %g",
              type, dim, dE, scale);
      }
    }
  check_div_curl(REFSPH_KERNEL_CUBIC_SPLINE);
  check_div_curl(REFSPH_KERNEL_WENDLAND_C2);
  return test_finish("test_iact");
}
