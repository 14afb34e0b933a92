/**
 * @file runner_kick_drift.h
 * @brief The particle loops between task phases (threadpool mappers): kicks, drift,
 * end force, time step (docs/conventions.md "One step").
 */
#ifndef REFSPH_RUNNER_KICK_DRIFT_H
#define REFSPH_RUNNER_KICK_DRIFT_H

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

/** @brief Predicted v, u = v, u (the state as given is synchronised). */
void runner_do_sync_predicted(struct refsph_engine *e);

/**
 * @brief The time step the state asks for: min over particles of the CFL and h-change
 * steps, and dt_max (fixed-block minima merged in block order).
 * @return the step, or -1 if memory for the partial minima ran out
 */
double runner_do_timestep(struct refsph_engine *e);

#endif /* REFSPH_RUNNER_KICK_DRIFT_H */
