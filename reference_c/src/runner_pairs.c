/**
 * @file runner_pairs.c
 * @brief The vectorised passes of the pair loops: the per-pair quantities of one
 * particle's candidates (runner_candidates), computed in a loop without branches over
 * the candidates and stored by candidate, before the loops add them up in order.
 *
 * Each term is the one the scalar pair functions of iact.h give, bit for bit: these
 * loops call them, and vector instructions round every operation as the scalar ones
 * do (no FMA: -ffp-contract=off, and the clones target AVX2, which has none). Only the
 * independent terms are computed side by side; every sum stays a scalar loop in the
 * candidates' order. With GCC on x86-64 each pass is built twice (target_clones): for
 * AVX2 and for the baseline (SSE2), picked at load time from the CPU, so the default
 * `pip install .` build stays portable.
 *
 * Two things the vectoriser needs: every array is a restrict parameter of the function
 * with the loop (restrict locals do not survive inlining), and the kernel is a constant
 * there (runner_for_kernel: the loop is instantiated per kernel, so kernel_deval's choice
 * of kernel folds away). CMakeLists.txt builds this file with -fno-trapping-math and
 * -fno-math-errno, without which gcc keeps the selects and sqrt as branches.
 */
#include <math.h>

#include "runner.h"

#if defined(__x86_64__) && defined(__has_attribute) && !defined(REFSPH_NO_CLONES)
#if __has_attribute(target_clones)
#define RUNNER_CLONES __attribute__((target_clones("avx2", "default")))
#endif
#endif
#ifndef RUNNER_CLONES
#define RUNNER_CLONES
#endif

/** @brief @p k with its type and dimension as the constants @p type, @p dim. */
static inline struct kernel runner_kernel_as(const struct kernel *k, int type, int dim) {
  struct kernel kk = *k;
  kk.type = type;
  kk.dim = dim;
  return kk;
}

/**
 * @brief Call @p pass (a static inline loop whose first arguments are the kernel's
 * type and dimension) with the constants of kernel @p k, then the arguments that follow.
 */
#define runner_for_kernel(k, pass, ...)                                              \
  do {                                                                               \
    if ((k)->type == REFSPH_KERNEL_CUBIC_SPLINE)                                     \
      pass(REFSPH_KERNEL_CUBIC_SPLINE, 3, __VA_ARGS__);                              \
    else if ((k)->dim == 1)                                                          \
      pass(REFSPH_KERNEL_WENDLAND_C2, 1, __VA_ARGS__);                               \
    else                                                                             \
      pass(REFSPH_KERNEL_WENDLAND_C2, 3, __VA_ARGS__);                               \
  } while (0)

/** @brief runner_density_pass for one kernel: r, 1/r, and w, w' at q = r/H_i and r/H_j. */
static inline __attribute__((always_inline)) void runner_density_pass_loop(
    int type, int dim, const struct kernel *k, int n, const int *restrict cand,
    const double *restrict r2, double Hinv_i, const double *restrict Hinv, double *restrict r,
    double *restrict rinv, double *restrict qi, double *restrict wi, double *restrict dwi,
    double *restrict qj, double *restrict wj, double *restrict dwj) {
  const struct kernel kk = runner_kernel_as(k, type, dim);
  for (int l = 0; l < n; l++) {
    const int j = cand[l];
    const double rl = sqrt(r2[j]);
    double w, dw;
    r[l] = rl;
    rinv[l] = iact_rinv(rl);
    qi[l] = rl * Hinv_i;
    kernel_deval(&kk, qi[l], &w, &dw);
    wi[l] = w;
    dwi[l] = dw;
    qj[l] = rl * Hinv[j];
    kernel_deval(&kk, qj[l], &w, &dw);
    wj[l] = w;
    dwj[l] = dw;
  }
}

RUNNER_CLONES
void runner_density_pass(const struct kernel *k, int n, const int *restrict cand,
                         const double *restrict r2, double Hinv_i, const double *restrict Hinv,
                         struct runner_terms *t) {
  runner_for_kernel(k, runner_density_pass_loop, k, n, cand, r2, Hinv_i, Hinv, t->r, t->rinv,
                    t->qi, t->wi, t->dwi, t->qj, t->wj, t->dwj);
}

/** @brief runner_force_pass for one kernel: iact_force_pair of each candidate. */
static inline __attribute__((always_inline)) void runner_force_pass_loop(
    int type, int dim, int wrap, const struct kernel *k, const struct cell_geom *g, int n,
    const int *restrict cand, const double *restrict r2, const double *restrict x,
    const double *restrict y, const double *restrict z, const double *restrict vx,
    const double *restrict vy, const double *restrict vz, const struct force_in *restrict fin,
    const double xi[3], const double vi[3], const struct force_in *fi, double *restrict r,
    double *restrict rinv, double *restrict wij, double *restrict acc, double *restrict visc,
    double *restrict vsig, double *restrict Wi, double *restrict Wj, double *restrict fij,
    double *restrict fji) {
  const struct kernel kk = runner_kernel_as(k, type, dim);
  const struct force_in pi = *fi;
  const double x0 = xi[0], x1 = xi[1], x2 = xi[2], v0 = vi[0], v1 = vi[1], v2 = vi[2];
  for (int l = 0; l < n; l++) {
    const int j = cand[l];
    const double dx[3] = {runner_sep(g, 0, x0, x[j], wrap), runner_sep(g, 1, x1, y[j], wrap),
                          runner_sep(g, 2, x2, z[j], wrap)};
    const double dv[3] = {v0 - vx[j], v1 - vy[j], v2 - vz[j]};
    const struct force_in pj = fin[j];
    struct force_pair fp;
    iact_force_pair(&kk, r2[j], dx, dv, &pi, &pj, &fp);
    r[l] = fp.r;
    rinv[l] = fp.rinv;
    wij[l] = fp.wij;
    acc[l] = fp.acc;
    visc[l] = fp.visc;
    vsig[l] = fp.vsig;
    Wi[l] = fp.Wi;
    Wj[l] = fp.Wj;
    fij[l] = fp.fij;
    fji[l] = fp.fji;
  }
}

RUNNER_CLONES
void runner_force_pass(const struct kernel *k, const struct cell_geom *g, int wrap, int n,
                       const int *restrict cand, const double *restrict r2,
                       const struct cache *c, const double xi[3], const double vi[3],
                       const struct force_in *fi, struct runner_terms *t) {
  /* wrap as a constant too: the loop in a frame (wrap = 0) has no branches. */
#define RUNNER_FORCE_ARGS                                                                 \
  k, g, n, cand, r2, c->x, c->y, c->z, c->vx, c->vy, c->vz, c->fin, xi, vi, fi, t->r,     \
      t->rinv, t->wij, t->acc, t->visc, t->vsig, t->Wi, t->Wj, t->fij, t->fji
  if (wrap)
    runner_for_kernel(k, runner_force_pass_loop, 1, RUNNER_FORCE_ARGS);
  else
    runner_for_kernel(k, runner_force_pass_loop, 0, RUNNER_FORCE_ARGS);
#undef RUNNER_FORCE_ARGS
}
