/**
 * @file kernel.h
 * @brief SPH kernels (equations.md §1): cubic spline M4 and Wendland C2 in 1D/2D/3D.
 *
 * With H = γ_K h and q = r/H, W(r, h) = C/H^d · w(q) and ∂W/∂r = C/H^(d+1) · w'(q);
 * w(q) = 0 for q >= 1. h is twice the kernel's standard deviation (Dehnen & Aly
 * 2012, MNRAS 425, 1068), which fixes γ_K. Constants are full doubles (computed
 * from their exact forms), not SWIFT's 7-digit floats.
 */
#ifndef REFSPH_KERNEL_H
#define REFSPH_KERNEL_H

#include <math.h>

#include "refsph.h"

/** π to double precision (M_PI is not in strict C11). */
#define KERNEL_PI 3.14159265358979323846

/** Kernel constants for one kernel and dimension (set once, read-only after). */
struct kernel {
  int type;      /*!< enum refsph_kernel */
  int dim;       /*!< 1, 2 or 3 */
  double gamma;  /*!< γ_K = H/h */
  double norm;   /*!< C, the normalisation of w (W = C/H^d w) */
  double w0;     /*!< w(0) */
};

/**
 * @brief The support ratio γ_K = H/h of kernel @p type in @p dim dimensions
 * (equations.md §1): the engine's one table of γ_K, used by kernel_init, the
 * snapshot writer (`Kernel gamma`) and refsph_kernel_gamma().
 * @return γ_K, or 0 for an unknown kernel or dimension
 */
static inline double kernel_support(int type, int dim) {
  /* γ_K², by enum refsph_kernel and dimension - 1. */
  static const double gamma2[2][3] = {
      [REFSPH_KERNEL_CUBIC_SPLINE] = {3.0, 98.0 / 31.0, 10.0 / 3.0},
      [REFSPH_KERNEL_WENDLAND_C2] = {21.0 / 8.0, 18.0 / 5.0, 15.0 / 4.0},
  };
  if (type < 0 || type > 1 || dim < 1 || dim > 3) return 0.0;
  return sqrt(gamma2[type][dim - 1]);
}

/**
 * @brief Fill @p k for kernel @p type in @p dim dimensions.
 * @return 0 on success, -1 for an unknown kernel or dimension
 */
static inline int kernel_init(struct kernel *k, int type, int dim) {
  static const double norm_cubic[3] = {8.0 / 3.0, 80.0 / (7.0 * KERNEL_PI), 16.0 / KERNEL_PI};
  static const double norm_wendland[3] = {5.0 / 4.0, 7.0 / KERNEL_PI, 21.0 / (2.0 * KERNEL_PI)};
  if (dim < 1 || dim > 3) return -1;
  k->type = type;
  k->dim = dim;
  if (type == REFSPH_KERNEL_CUBIC_SPLINE) {
    k->norm = norm_cubic[dim - 1];
    k->w0 = 0.5;
  } else if (type == REFSPH_KERNEL_WENDLAND_C2) {
    k->norm = norm_wendland[dim - 1];
    k->w0 = 1.0;
  } else {
    return -1;
  }
  k->gamma = kernel_support(type, dim);
  return 0;
}

/**
 * @brief Evaluate the dimensionless kernel w(q) and its derivative w'(q).
 * @param k kernel constants
 * @param q r/H, >= 0
 * @param w receives w(q) (0 for q >= 1)
 * @param dw receives w'(q) (0 for q >= 1)
 */
static inline void kernel_deval(const struct kernel *k, double q, double *w, double *dw) {
  if (q >= 1.0) {
    *w = 0.0;
    *dw = 0.0;
    return;
  }
  const double t = 1.0 - q;
  if (k->type == REFSPH_KERNEL_CUBIC_SPLINE) {
    if (q < 0.5) {
      /* 3q³ − 3q² + ½ and its derivative 9q² − 6q. */
      *w = (3.0 * q - 3.0) * q * q + 0.5;
      *dw = (9.0 * q - 6.0) * q;
    } else {
      *w = t * t * t;
      *dw = -3.0 * t * t;
    }
  } else if (k->dim == 1) {
    /* Wendland C2 in 1D: (1−q)³(1+3q). */
    *w = t * t * t * (1.0 + 3.0 * q);
    *dw = -12.0 * q * t * t;
  } else {
    /* Wendland C2 in 2D/3D: (1−q)⁴(1+4q). */
    const double t2 = t * t;
    *w = t2 * t2 * (1.0 + 4.0 * q);
    *dw = -20.0 * q * t2 * t;
  }
}

/** @brief x^d for d = 1, 2, 3 (repeated multiplication, as x**d in numpy). */
static inline double kernel_pow_dim(int d, double x) {
  return d == 1 ? x : d == 2 ? x * x : x * x * x;
}

/** @brief W(r, h) (for tests and the brute-force twins). */
static inline double kernel_W(const struct kernel *k, double r, double h) {
  const double H = k->gamma * h;
  double w, dw;
  kernel_deval(k, r / H, &w, &dw);
  return k->norm / kernel_pow_dim(k->dim, H) * w;
}

/** @brief ∂W/∂r (r, h), 0 outside the support. */
static inline double kernel_dW_dr(const struct kernel *k, double r, double h) {
  const double H = k->gamma * h;
  double w, dw;
  kernel_deval(k, r / H, &w, &dw);
  return k->norm / (kernel_pow_dim(k->dim, H) * H) * dw;
}

#endif /* REFSPH_KERNEL_H */
