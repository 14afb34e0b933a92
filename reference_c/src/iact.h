/**
 * @file iact.h
 * @brief Pair terms of the density loop (equations.md §2) and the force loop (§4).
 *
 * Conventions: dx = x_i − x_j (minimum image), dv = v_i − v_j (predicted
 * velocities), r = |dx|. The symmetric functions update i and j; the nonsym ones
 * only i. Both evaluate the same expressions in the same order, so a symmetric
 * update of j is bitwise equal to the nonsym update of j seen from j (IEEE
 * addition and multiplication commute, and x_j − x_i = −(x_i − x_j) exactly).
 */
#ifndef REFSPH_IACT_H
#define REFSPH_IACT_H

#include <math.h>

#include "fminmax.h"
#include "kernel.h"
#include "part.h"

/**
 * @brief Add j's contribution to the raw density sums of i (r < H_i assumed), given
 * the reciprocal distance @p rinv = 1/r (0 where r = 0), which both sides of a pair share.
 * @param k kernel
 * @param r distance (r = 0 for coincident particles: no ∇·v, ∇×v term)
 * @param rinv 1/r, or 0 if r = 0
 * @param dx x_i − x_j
 * @param dv v_i − v_j
 * @param mj mass of j
 * @param Hinv_i 1/H_i
 * @param di accumulators of i
 */
static inline void iact_density_term(const struct kernel *k, double r, double rinv,
                                     const double dx[3], const double dv[3], double mj,
                                     double Hinv_i, struct part_density *di) {
  const double q = r * Hinv_i;
  double w, dw;
  kernel_deval(k, q, &w, &dw);
  const double wdh = k->dim * w + q * dw;
  di->rho += mj * w;
  di->rho_dh += mj * wdh;
  di->wcount += w;
  di->wcount_dh += wdh;
  di->nngb += 1;
  if (r > 0.0) {
    const double fac = mj * dw * rinv;  /* m_j w'(q) / r */
    const double dvdx = dv[0] * dx[0] + dv[1] * dx[1] + dv[2] * dx[2];
    di->div_v += fac * dvdx;
    di->rot_v[0] += fac * (dv[1] * dx[2] - dv[2] * dx[1]);
    di->rot_v[1] += fac * (dv[2] * dx[0] - dv[0] * dx[2]);
    di->rot_v[2] += fac * (dv[0] * dx[1] - dv[1] * dx[0]);
  }
}

/** @brief The reciprocal distance of the pair terms: 1/r, or 0 for r = 0. */
static inline double iact_rinv(double r) { return r > 0.0 ? 1.0 / r : 0.0; }

/** @brief iact_density_term for one side alone (the gathers): j's contribution to i. */
static inline void iact_nonsym_density(const struct kernel *k, double r, const double dx[3],
                                       const double dv[3], double mj, double Hinv_i,
                                       struct part_density *di) {
  iact_density_term(k, r, iact_rinv(r), dx, dv, mj, Hinv_i, di);
}

/**
 * @brief Symmetric density pair term: i gains j's contribution if r² < H_i², j gains
 * i's if r² < H_j² (dx, dv flip sign together, so j uses the same products).
 */
static inline void iact_density(const struct kernel *k, double r2, const double dx[3],
                                const double dv[3], double mi, double mj, double H2i,
                                double H2j, double Hinv_i, double Hinv_j,
                                struct part_density *di, struct part_density *dj) {
  const double r = sqrt(r2), rinv = iact_rinv(r);
  if (r2 < H2i) iact_density_term(k, r, rinv, dx, dv, mj, Hinv_i, di);
  if (r2 < H2j) {
    const double mdx[3] = {-dx[0], -dx[1], -dx[2]};
    const double mdv[3] = {-dv[0], -dv[1], -dv[2]};
    iact_density_term(k, r, rinv, mdx, mdv, mi, Hinv_j, dj);
  }
}

/** @brief The self term j = i of the density sums: w(0), d·w(0); no ∇·v, ∇×v. */
static inline void iact_density_self(const struct kernel *k, double mi,
                                     struct part_density *di) {
  const double w0 = k->w0;
  di->rho += mi * w0;
  di->rho_dh += mi * (k->dim * w0);
  di->wcount += w0;
  di->wcount_dh += k->dim * w0;
}

/** Force accumulators of one particle. */
struct force_acc {
  double a[3]; /*!< acceleration */
  double u_dt; /*!< du/dt */
  double h_dt; /*!< dh/dt before × h/d */
  double v_sig; /*!< signal velocity */
  int min_ngb;  /*!< smallest bin > 0 of the neighbours (set by the loops, not the pair term) */
};

/** @brief Fill @p fi from a particle after prepare force (struct force_in, part.h). */
static inline void iact_force_in(const struct kernel *k, const struct part *p,
                                 struct force_in *fi) {
  fi->m = p->m;
  fi->minv = 1.0 / p->m;
  fi->H = k->gamma * p->h;
  fi->Hinv = 1.0 / fi->H;
  fi->dwscale = k->norm / (kernel_pow_dim(k->dim, fi->H) * fi->H);
  fi->rho = p->density.rho;
  fi->rhoinv = 1.0 / p->density.rho;
  fi->P_over_rho2 = p->force.pressure / (p->density.rho * p->density.rho);
  fi->c = p->force.soundspeed;
  fi->f = p->force.f_gradh;
  fi->B = p->force.balsara;
}

/** The quantities of one force pair that both sides use (equations.md §4). */
struct force_pair {
  double r;      /*!< distance */
  double rinv;   /*!< 1/r */
  double wij;    /*!< v_ij · x_ij */
  double acc;    /*!< sph + visc */
  double visc;   /*!< viscous term */
  double vsig;   /*!< pair signal velocity */
  double Wi, Wj; /*!< ∂W/∂r at h_i and h_j */
  double fij, fji; /*!< 1 − f_i/m_j and 1 − f_j/m_i */
};

/**
 * @brief Evaluate the pair quantities of equations.md §4 in the order written there.
 * Called with (i, j) or (j, i) it gives bitwise equal acc, visc and vsig.
 */
static inline void iact_force_pair(const struct kernel *k, double r2, const double dx[3],
                                   const double dv[3], const struct force_in *pi,
                                   const struct force_in *pj, struct force_pair *fp) {
  const double r = sqrt(r2), rinv = 1.0 / r;
  double w, dwi = 0.0, dwj = 0.0;
  if (r < pi->H) kernel_deval(k, r * pi->Hinv, &w, &dwi);
  if (r < pj->H) kernel_deval(k, r * pj->Hinv, &w, &dwj);
  const double Wi = pi->dwscale * dwi;
  const double Wj = pj->dwscale * dwj;
  const double fij = 1.0 - pi->f * pj->minv;  /* 1 − f_i/m_j */
  const double fji = 1.0 - pj->f * pi->minv;  /* 1 − f_j/m_i */
  const double wij = dv[0] * dx[0] + dv[1] * dx[1] + dv[2] * dx[2];
  const double mu = refsph_fmin(wij, 0.0) * rinv;
  const double vsig = pi->c + pj->c - 3.0 * mu;
  const double Pi = -0.25 * vsig * (pi->B + pj->B) * mu / ((pi->rho + pj->rho) / 2.0);
  const double visc = 0.5 * Pi * (fij * Wi + fji * Wj) * rinv;
  const double sph = (fij * pi->P_over_rho2 * Wi + fji * pj->P_over_rho2 * Wj) * rinv;
  fp->r = r;
  fp->rinv = rinv;
  fp->wij = wij;
  fp->acc = sph + visc;
  fp->visc = visc;
  fp->vsig = vsig;
  fp->Wi = Wi;
  fp->Wj = Wj;
  fp->fij = fij;
  fp->fji = fji;
}

/** @brief Add the pair's force terms to i's accumulators (0 < r < max(H_i, H_j)). */
static inline void iact_force_apply_i(const struct force_pair *fp, const double dx[3],
                                      const struct force_in *pi, const struct force_in *pj,
                                      struct force_acc *ai) {
  const double mja = pj->m * fp->acc;
  ai->a[0] -= mja * dx[0];
  ai->a[1] -= mja * dx[1];
  ai->a[2] -= mja * dx[2];
  ai->u_dt += pj->m * (fp->fij * pi->P_over_rho2 * fp->wij * fp->Wi * fp->rinv +
                       0.5 * fp->visc * fp->wij);
  ai->h_dt -= pj->m * (fp->wij * fp->rinv) * pj->rhoinv * fp->fij * fp->Wi;
  ai->v_sig = refsph_fmax(ai->v_sig, fp->vsig);
}

/** @brief Nonsym force: i's terms only (deterministic gather). */
static inline void iact_nonsym_force(const struct kernel *k, double r2, const double dx[3],
                                     const double dv[3], const struct force_in *pi,
                                     const struct force_in *pj, struct force_acc *ai) {
  struct force_pair fp;
  iact_force_pair(k, r2, dx, dv, pi, pj, &fp);
  iact_force_apply_i(&fp, dx, pi, pj, ai);
}

/**
 * @brief Symmetric force: both sides from one evaluation; j's update is the one j
 * would compute for itself (dx → −dx, and the roles of i and j swapped).
 */
static inline void iact_force(const struct kernel *k, double r2, const double dx[3],
                              const double dv[3], const struct force_in *pi,
                              const struct force_in *pj, struct force_acc *ai,
                              struct force_acc *aj) {
  struct force_pair fp;
  iact_force_pair(k, r2, dx, dv, pi, pj, &fp);
  iact_force_apply_i(&fp, dx, pi, pj, ai);
  /* Seen from j: x_ji = −x_ij, W'_j and f_ji take the roles of W'_i and f_ij. */
  struct force_pair fq = fp;
  fq.Wi = fp.Wj;
  fq.Wj = fp.Wi;
  fq.fij = fp.fji;
  fq.fji = fp.fij;
  const double mdx[3] = {-dx[0], -dx[1], -dx[2]};
  iact_force_apply_i(&fq, mdx, pj, pi, aj);
}

#endif /* REFSPH_IACT_H */
