/**
 * @file hydro.h
 * @brief Per-particle hooks of SWIFT's Minimal SPH (Price 2012, JCP 231, 759,
 * eqs. 43–45, 101–104), as pinned by equations.md §2–5 and docs/conventions.md.
 *
 * Loops never see equations: they call these hooks and the pair terms of iact.h.
 */
#ifndef REFSPH_HYDRO_H
#define REFSPH_HYDRO_H

#include <math.h>

#include "kernel.h"
#include "part.h"

/** Hydro parameters, copied from refsph_params (read-only after creation). */
struct hydro_props {
  int dim;                  /*!< 1, 2 or 3 */
  double box[3];            /*!< periodic box sides */
  double gamma;             /*!< adiabatic index */
  double alpha;             /*!< viscosity α */
  double eta;               /*!< resolution η */
  double eta_d;             /*!< η^d, the target of h^d n */
  double h_tolerance;       /*!< relative Newton stop */
  int max_h_iterations;     /*!< density sums per particle before failing */
  double h_min, h_max;      /*!< clamps */
  double cfl;               /*!< CFL number */
  double max_volume_change; /*!< h-change time-step limit */
  double dt_max;            /*!< largest step */
};

/** @brief Zero the density accumulators of @p p (before a density sum). */
static inline void hydro_init_part(struct part *p) {
  p->density.rho = 0.0;
  p->density.rho_dh = 0.0;
  p->density.wcount = 0.0;
  p->density.wcount_dh = 0.0;
  p->density.div_v = 0.0;
  p->density.rot_v[0] = p->density.rot_v[1] = p->density.rot_v[2] = 0.0;
  p->density.nngb = 0;
}

/**
 * @brief Turn the raw density sums (taken at p->h) into ρ, ∂ρ/∂h, n, ∂n/∂h, ∇·v, ∇×v
 * (equations.md §2): W = C/H^d w, ∂W/∂h = −(1/h) C/H^d (d w + q w'),
 * ∂W/∂r = C/H^(d+1) w'.
 */
static inline void hydro_end_density(const struct kernel *k, struct part *p) {
  struct part_density *d = &p->density;
  const double H = k->gamma * p->h;
  const double wscale = k->norm / kernel_pow_dim(k->dim, H);
  const double dwscale = wscale / H;
  d->rho = wscale * d->rho;
  d->rho_dh = -(wscale * d->rho_dh) / p->h;
  d->wcount = wscale * d->wcount;
  d->wcount_dh = -(wscale * d->wcount_dh) / p->h;
  d->div_v = -(dwscale * d->div_v) / d->rho;
  for (int a = 0; a < 3; a++) d->rot_v[a] = (dwscale * d->rot_v[a]) / d->rho;
}

/** @brief Reset the force accumulators: a = 0, du/dt = 0, dh/dt = 0, v_sig = 2c. */
static inline void hydro_reset_acceleration(struct part *p) {
  struct part_force *f = &p->force;
  f->a_hydro[0] = f->a_hydro[1] = f->a_hydro[2] = 0.0;
  f->u_dt = 0.0;
  f->h_dt = 0.0;
  f->v_sig = 2.0 * f->soundspeed;
}

/**
 * @brief Prepare force (conventions.md "Prepare force"): P, c from u_pred, the
 * grad-h term f_i and the Balsara-weighted α; then reset the accumulators.
 */
static inline void hydro_prepare_force(const struct hydro_props *hp, struct part *p) {
  const struct part_density *d = &p->density;
  struct part_force *f = &p->force;
  const int dim = hp->dim;
  f->pressure = (hp->gamma - 1.0) * d->rho * p->u_pred;
  f->soundspeed = sqrt(hp->gamma * f->pressure / d->rho);
  const double phi = p->h / (dim * d->wcount);
  const double G = phi * d->wcount_dh;
  f->f_gradh = G < -0.9999 ? 0.0 : phi * d->rho_dh / (1.0 + G);
  const double div = fabs(d->div_v);
  const double curl = sqrt(d->rot_v[0] * d->rot_v[0] + d->rot_v[1] * d->rot_v[1] +
                           d->rot_v[2] * d->rot_v[2]);
  const double denom = div + curl + 1e-4 * f->soundspeed / p->h;
  f->balsara = denom == 0.0 ? 0.0 : hp->alpha * div / denom;
  hydro_reset_acceleration(p);
}

/** @brief End force: dh/dt ×= h/d (equations.md §4). */
static inline void hydro_end_force(const struct hydro_props *hp, struct part *p) {
  p->force.h_dt *= p->h / hp->dim;
}

/** @brief P and c from the current u and ρ, v_sig = max(v_sig, 2c) (kick2). */
static inline void hydro_end_kick(const struct hydro_props *hp, struct part *p) {
  struct part_force *f = &p->force;
  f->pressure = (hp->gamma - 1.0) * p->density.rho * p->u;
  f->soundspeed = sqrt(hp->gamma * f->pressure / p->density.rho);
  f->v_sig = fmax(f->v_sig, 2.0 * f->soundspeed);
}

/**
 * @brief Time step this particle asks for (conventions.md "Time step"):
 * min(2 γ_K cfl h / v_sig, |log(max_volume_change)/d · h / h_dt|).
 */
static inline double hydro_timestep(const struct hydro_props *hp, const struct kernel *k,
                                    const struct part *p) {
  const double dt_cfl = 2.0 * k->gamma * hp->cfl * p->h / p->force.v_sig;
  double dt = dt_cfl;
  if (p->force.h_dt != 0.0) {
    const double dt_h = fabs(log(hp->max_volume_change) / hp->dim * p->h / p->force.h_dt);
    if (dt_h < dt) dt = dt_h;
  }
  return dt;
}

#endif /* REFSPH_HYDRO_H */
