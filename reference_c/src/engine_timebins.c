/**
 * @file engine_timebins.c
 * @brief Individual time steps (integrator = bins; docs/timebins.md): the
 * integer time line, the start-up, one step at the next tick and its phases (drift,
 * density, force, kick2, timestep), and the time-line API of refsph.h.
 *
 * A step at tick n (previous tick n_p) drifts every particle from n_p to n, runs the
 * density/ghost/force tasks of the cells that hold active particles (the graph is the
 * rebuild's; the others are skipped), kicks the active ones over their half step,
 * gives them new bins, runs the limiter's gather tasks and applies its wake-ups, and
 * kick1s every particle that starts a step at n. The next tick is the smallest end of
 * the particles' steps.
 */
#include <math.h>
#include <stdio.h>

#include "engine.h"
#include "runner_kick_drift.h"
#include "timeline.h"

/** @brief Error unless the time line has been set (bins). */
static int engine_need_timeline(struct refsph_engine *e, const char *what) {
  if (e->has_timeline) return REFSPH_OK;
  return error_set(&e->err, REFSPH_EINVAL, "%s needs a time line with integrator = bins: "
                   "call refsph_engine_set_timeline first", what);
}

/** @brief Drift every particle from the current tick to @p tick (checked by the caller). */
static void engine_bins_drift(struct refsph_engine *e, int64_t tick) {
  runner_do_drift_bins(e, (double)(tick - e->tick) * e->tau);
  e->tick = tick;
  e->t = e->time_begin + (double)tick * e->tau;
  e->max_active = max_active_bin(tick);
}

void engine_bins_kick2(struct refsph_engine *e) { runner_do_kick2_bins(e); }

void engine_bins_activate(struct refsph_engine *e) { e->max_active = max_active_bin(e->tick); }

int engine_bins_timestep(struct refsph_engine *e) {
  int status;
  engine_bins_activate(e);
  /* The limiter's gather needs cells that hold every current neighbour. */
  if ((status = engine_rebuild_if_needed(e)) != REFSPH_OK) return status;
  struct runner_bins_result res;
  runner_do_new_bins(e, &res);
  if (res.bad_kind != 0) {
    const struct part *p = &e->s.parts[res.bad_index];
    char a[32], b[32];
    if (res.bad_kind == 1)
      return error_set(&e->err, REFSPH_EINVAL, "time step of particle %lld is %s, below "
                       "dt_min = %s", (long long)p->id, error_fmt(a, res.bad_dt),
                       error_fmt(b, e->params.dt_min));
    return error_set(&e->err, REFSPH_EINVAL, "time step of particle %lld is %s, below the "
                     "smallest step of the time line (4 ticks = %s)", (long long)p->id,
                     error_fmt(a, res.bad_dt), error_fmt(b, 4.0 * e->tau));
  }
  if (e->params.limiter)
    if ((status = engine_run_graph(e, engine_phase_limiter)) != REFSPH_OK) return status;
  runner_do_wake_kick1(e, &res);
  e->tick_step = e->tick;
  e->stats.nactive = res.nactive;
  e->stats.nwoken = res.nwoken;
  const int64_t next = runner_do_next_tick(e, e->tick, e->stats.bin_count);
  e->dt_next = (double)(next - e->tick) * e->tau;
  return REFSPH_OK;
}

int engine_bins_startup(struct refsph_engine *e) {
  int status = engine_need_timeline(e, "the start-up (initialise)");
  if (status != REFSPH_OK) return status;
  if (e->tick != 0)
    return error_set(&e->err, REFSPH_EINVAL, "the start-up (initialise) is at tick 0, the "
                     "engine is at tick %lld: a state in mid-run continues with "
                     "refsph_engine_step", (long long)e->tick);
  engine_stats_begin(e);
  for (size_t i = 0; i < e->s.nparts; i++) e->s.parts[i].time_bin = 0;
  runner_do_sync_predicted(e);
  engine_bins_activate(e);
  status = engine_hydro(e, true);
  if (status == REFSPH_OK) {
    runner_do_kick2_bins(e);
    status = engine_bins_timestep(e);
  }
  e->stats.bin_min = e->stats.bin_max = max_active_bin(0);
  engine_stats_end(e);
  return status;
}

int engine_bins_step(struct refsph_engine *e) {
  int status = engine_need_timeline(e, "a step");
  if (status != REFSPH_OK) return status;
  const int64_t n = refsph_engine_next_tick(e);
  char a[32];
  if (n <= e->tick)
    return error_set(&e->err, REFSPH_EINVAL, "no step to take at tick %lld: particles in "
                     "bin 0 have no step yet (call refsph_engine_initialise first)",
                     (long long)e->tick);
  if (n > TIMELINE_MAX_TICKS)
    return error_set(&e->err, REFSPH_EINVAL, "the run has reached the end of its time line "
                     "(t = %s)", error_fmt(a, e->time_end));
  const int64_t n_prev = e->tick_step;
  engine_stats_begin(e);
  engine_bins_drift(e, n);
  status = engine_hydro(e, true);
  if (status == REFSPH_OK) {
    runner_do_kick2_bins(e);
    status = engine_bins_timestep(e);
  }
  e->stats.bin_min = max_active_bin(n - n_prev);
  e->stats.bin_max = max_active_bin(n);
  engine_stats_end(e);
  return status;
}

int refsph_engine_set_timeline(struct refsph_engine *e, double time_begin, double time_end,
                               int64_t tick) {
  if (e == NULL) return REFSPH_EINVAL;
  error_clear(&e->err);
  char a[32], b[32];
  if (!isfinite(time_begin) || !isfinite(time_end) || !(time_end > time_begin))
    return error_set(&e->err, REFSPH_EINVAL, "time line [%s, %s]: need finite time_begin < "
                     "time_end", error_fmt(a, time_begin), error_fmt(b, time_end));
  const double tau = (time_end - time_begin) / (double)TIMELINE_MAX_TICKS;
  if (!(tau > 0.0) || !isfinite(1.0 / tau))
    return error_set(&e->err, REFSPH_EINVAL, "time line [%s, %s] is too short for 2^57 "
                     "ticks", error_fmt(a, time_begin), error_fmt(b, time_end));
  if (tick < 0 || tick > TIMELINE_MAX_TICKS)
    return error_set(&e->err, REFSPH_EINVAL, "tick is %lld, must be in [0, 2^57]",
                     (long long)tick);
  e->has_timeline = true;
  e->time_begin = time_begin;
  e->time_end = time_end;
  e->tau = tau;
  e->tau_inv = 1.0 / tau;
  e->tick = e->tick_step = tick;
  if (e->bins) {
    /* The global integrator keeps its own time (refsph_engine_set_time). */
    e->t = time_begin + (double)tick * tau;
    e->max_active = max_active_bin(tick);
    /* The last step's tick (the statistics' bin_min): the latest start of a particle's
     * current step, D floor(tick / D); an output drift since then does not count. Bin 0
     * (no step yet) leaves it at tick. Serial: set_timeline is called once per run. */
    int64_t last = -1;
    for (size_t i = 0; i < e->s.nparts; i++) {
      const int b = e->s.parts[i].time_bin;
      if (b <= 0) continue;
      const int64_t d = bin_step(b), start = d * (tick / d);
      if (start > last) last = start;
    }
    if (last >= 0) e->tick_step = last;
  }
  return REFSPH_OK;
}

int refsph_engine_timeline(const struct refsph_engine *e, double *time_begin,
                           double *time_end) {
  if (e == NULL) return REFSPH_EINVAL;
  if (time_begin != NULL) *time_begin = e->time_begin;
  if (time_end != NULL) *time_end = e->time_end;
  return REFSPH_OK;
}

int64_t refsph_engine_tick(const struct refsph_engine *e) { return e ? e->tick : -1; }

int64_t refsph_engine_next_tick(const struct refsph_engine *e) {
  if (e == NULL) return -1;
  if (!e->bins) return e->tick;
  /* The threadpool is the engine's own: the census changes nothing else. */
  return runner_do_next_tick((struct refsph_engine *)e, e->tick, NULL);
}

int refsph_engine_drift_to(struct refsph_engine *e, int64_t tick) {
  if (e == NULL) return REFSPH_EINVAL;
  error_clear(&e->err);
  if (!e->bins)
    return error_set(&e->err, REFSPH_EINVAL, "drift_to needs integrator = bins; with "
                     "integrator = global use refsph_engine_drift");
  int status = engine_need_timeline(e, "drift_to");
  if (status != REFSPH_OK) return status;
  if (tick < e->tick || tick > TIMELINE_MAX_TICKS)
    return error_set(&e->err, REFSPH_EINVAL, "drift_to tick %lld: must be in [%lld, 2^57] "
                     "(the current tick .. the end of the time line)", (long long)tick,
                     (long long)e->tick);
  engine_stats_begin(e);
  engine_bins_drift(e, tick);
  engine_stats_end(e);
  return REFSPH_OK;
}
