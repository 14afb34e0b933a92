/**
 * @file runner_kick_drift.h
 * @brief The particle loops between task phases (threadpool mappers): kicks, drift,
 * end force, time step (docs/conventions.md "One step").
 */
#ifndef REFSPH_RUNNER_KICK_DRIFT_H
#define REFSPH_RUNNER_KICK_DRIFT_H

#include <stddef.h>
#include <stdbool.h>
#include <stdint.h>

struct refsph_engine;

/** @brief kick1: v += a dt/2; u = max(u + du/dt dt/2, u/2). */
void runner_do_kick1(struct refsph_engine *e, double dt);

/**
 * @brief drift: x += v dt (wrapped into the box), predicted v and u, h *= exp(w),
 * ρ *= exp(−d w) with w = (dh/dt / h) dt.
 */
void runner_do_drift(struct refsph_engine *e, double dt);

/** @brief end force on every particle: dh/dt ×= h/d. */
void runner_do_end_force(struct refsph_engine *e);

/** @brief Reset every particle's force accumulators (before a force-only rerun). */
void runner_do_reset_acceleration(struct refsph_engine *e);

/** @brief kick2: the kick of kick1, then predicted = full, P, c, v_sig = max(v_sig, 2c). */
void runner_do_kick2(struct refsph_engine *e, double dt);

/** @brief Full v, u = the predicted (given) v, u: the state as given is synchronised. */
void runner_do_sync_predicted(struct refsph_engine *e);

/**
 * @brief The force-loop inputs p->fin of every particle, or (@p inactive_only) of those
 * that are not active; the ghost sets the active ones' (before a force loop).
 */
void runner_do_force_in(struct refsph_engine *e, bool inactive_only);

/**
 * @brief The time step the state asks for: min over particles of the CFL and h-change
 * steps, and dt_max (fixed-block minima merged in block order).
 * @return the step, or -1 if memory for the partial minima ran out
 */
double runner_do_timestep(struct refsph_engine *e);

/* Individual time steps (runner_timebins.c). */

/** @brief Per-cell active counts (task cells and below) for the current tick: a threadpool loop. */
void runner_do_mark_cells(struct refsph_engine *e);

/**
 * @brief Bins drift of every particle over @p dt (docs/timebins.md §4.1):
 * x += v_full dt, v += a dt, u = max(u + du/dt dt, 0), h and ρ by exp(±w), h clamped, P, c.
 */
void runner_do_drift_bins(struct refsph_engine *e, double dt);

/** @brief Bins kick2 of the active particles, then predicted = full, P, c, v_sig. */
void runner_do_kick2_bins(struct refsph_engine *e);

/** What the bins time-step loop found. */
struct runner_bins_result {
  int64_t nactive;   /*!< active particles */
  int64_t nwoken;    /*!< particles the limiter woke */
  size_t bad_index;  /*!< space.parts position of the failing particle of smallest creation index */
  double bad_dt;     /*!< its step */
  int bad_kind;      /*!< 0 none, 1 below dt_min, 2 below the time line's smallest step */
};

/**
 * @brief New bins of the active particles (§2); wakeup reset for every particle.
 * @param out receives nactive and the first failure (bad_kind 0: none)
 */
void runner_do_new_bins(struct refsph_engine *e, struct runner_bins_result *out);

/**
 * @brief After the limiter's wake-ups (§5): the woken particles' new bins and kicks, then
 * kick1 of every particle that starts a step at the current tick (§4.8).
 * @param out receives nwoken
 */
void runner_do_wake_kick1(struct refsph_engine *e, struct runner_bins_result *out);

/**
 * @brief The smallest next_end(@p n, b_i) over the particles (the next tick), and if
 * @p bin_count is not NULL the particles per bin.
 */
int64_t runner_do_next_tick(struct refsph_engine *e, int64_t n, int64_t *bin_count);

#endif /* REFSPH_RUNNER_KICK_DRIFT_H */
