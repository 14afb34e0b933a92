/**
 * @file part.h
 * @brief The particle: one struct per gas particle, fields named as in
 * docs/conventions.md (and jaxsph/state.py), grouped by the phase that writes them.
 *
 * Guard notes: fields are written by exactly one task at a time. The density
 * sub-struct is written by the density tasks of the particle's cell (symmetric
 * mode: also by pair tasks of neighbour cells, under the cell locks) and by the
 * ghost; the force sub-struct by the force tasks (same rule); the rest by the
 * threadpool loops between task phases (drift, kicks), never inside the graph,
 * except h (ghost of the particle's cell), min_ngb (force tasks, like the force
 * sub-struct) and wakeup (the limiter task of the particle's cell).
 *
 * With individual time steps (integrator = bins) only the active particles (time_bin
 * <= max_active_bin of the current tick) are written by the density, ghost and force
 * tasks; the others serve as neighbours with their drifted values.
 */
#ifndef REFSPH_PART_H
#define REFSPH_PART_H

#include <stddef.h>
#include <stdint.h>

/** Density-loop accumulators and results (equations.md §2). */
struct part_density {
  double rho;       /*!< raw sum Σ m_j w(q) until the ghost, then ρ */
  double rho_dh;    /*!< raw sum Σ m_j (d w + q w') until the ghost, then ∂ρ/∂h */
  double wcount;    /*!< raw sum Σ w(q) until the ghost, then n */
  double wcount_dh; /*!< raw sum Σ (d w + q w') until the ghost, then ∂n/∂h */
  double div_v;     /*!< raw sum Σ m_j w'/r (v_ij·x_ij) until the ghost, then ∇·v */
  double rot_v[3];  /*!< raw sum Σ m_j w'/r (v_ij×x_ij) until the ghost, then ∇×v */
  int nngb;         /*!< neighbours j != i with r < H_i (the ghost's "no neighbour" test) */
};

/** Force-loop inputs (prepare force) and accumulators (equations.md §3–4). */
struct part_force {
  double pressure;     /*!< P = (γ−1) ρ u_pred */
  double soundspeed;   /*!< c = sqrt(γ P/ρ) */
  double f_gradh;      /*!< grad-h term f_i */
  double balsara;      /*!< Balsara-weighted α B_i */
  double a_hydro[3];   /*!< acceleration (accumulated by force tasks) */
  double u_dt;         /*!< du/dt (accumulated) */
  double h_dt;         /*!< dh/dt (accumulated; × h/d in end force) */
  double v_sig;        /*!< maximal signal velocity (starts at 2c) */
};

/**
 * What the force loop reads of one particle, derived from it once per step (the
 * ghost for an active particle, after prepare force; engine.c before the force loop
 * for the others) instead of in every pair task that caches it. The reciprocals 1/m
 * and 1/ρ are taken here, so that a pair divides only twice (1/r and the mean
 * density of the viscosity).
 */
struct force_in {
  double m;           /*!< mass */
  double minv;        /*!< 1/m */
  double H;           /*!< search radius γ_K h */
  double Hinv;        /*!< 1/H */
  double dwscale;     /*!< C/H^(d+1), so ∂W/∂r = dwscale · w'(q) */
  double rho;         /*!< density */
  double rhoinv;      /*!< 1/ρ */
  double P_over_rho2; /*!< P/ρ² */
  double c;           /*!< sound speed */
  double f;           /*!< grad-h term f */
  double B;           /*!< Balsara-weighted α */
};

/**
 * One particle. The fields every pair loop reads when it caches a cell (x, v_pred,
 * h, m: 64 bytes) come first, then the time bin, so that caching touches as few
 * cache lines of the particle as it can.
 */
struct part {
  double x[3];         /*!< position, wrapped into [0, L) on active axes */
  double v_pred[3];    /*!< predicted velocity, used by the loops: field "v" */
  double h;            /*!< smoothing length (predicted, then solved by the ghost) */
  double m;            /*!< mass */
  int time_bin;        /*!< time bin (bins; 0 = no step yet, always 0 in global mode) */
  int min_ngb;         /*!< smallest bin > 0 among the force neighbours (57 if none) */
  int wakeup;          /*!< smallest new bin of an active neighbour that woke it (57: none) */
  int h_unconverged;   /*!< set by the ghost if the h solve failed */
  struct force_in fin; /*!< force-loop inputs (see struct force_in; valid in the force loop) */
  struct part_density density; /*!< see struct part_density */
  struct part_force force;     /*!< see struct part_force */
  double v[3];         /*!< full velocity (v_half between kick1 and kick2): field "v_full" */
  double u;            /*!< full specific internal energy (u_half inside a step): "u_full" */
  double u_pred;       /*!< predicted u, used by prepare force: field "u" */
  double x_diff[3];    /*!< displacement since the last rebuild (drift only) */
  int64_t id;          /*!< unique id (input) */
  size_t index;        /*!< creation index: position in the input arrays */
};

#endif /* REFSPH_PART_H */
