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

/** One particle. */
struct part {
  int64_t id;          /*!< unique id (input) */
  size_t index;        /*!< creation index: position in the input arrays */
  double x[3];         /*!< position, wrapped into [0, L) on active axes */
  double v[3];         /*!< full velocity (v_half between kick1 and kick2): field "v_full" */
  double v_pred[3];    /*!< predicted velocity, used by the loops: field "v" */
  double m;            /*!< mass */
  double h;            /*!< smoothing length (predicted, then solved by the ghost) */
  double u;            /*!< full specific internal energy (u_half inside a step): "u_full" */
  double u_pred;       /*!< predicted u, used by prepare force: field "u" */
  double x_diff[3];    /*!< displacement since the last rebuild (drift only) */
  struct part_density density; /*!< see struct part_density */
  struct part_force force;     /*!< see struct part_force */
  int h_unconverged;   /*!< set by the ghost if the h solve failed */
  int time_bin;        /*!< time bin (bins; 0 = no step yet, always 0 in global mode) */
  int min_ngb;         /*!< smallest bin > 0 among the force neighbours (57 if none) */
  int wakeup;          /*!< smallest new bin of an active neighbour that woke it (57: none) */
};

#endif /* REFSPH_PART_H */
