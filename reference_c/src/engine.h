/**
 * @file engine.h
 * @brief The engine: space, threadpool, scheduler and runners, and the step
 * (docs/conventions.md "One step"): kick1, drift, [rebuild], density + ghost + force
 * (one task graph), end force, kick2, time step.
 */
#ifndef REFSPH_ENGINE_H
#define REFSPH_ENGINE_H

#include <stdatomic.h>
#include <stdbool.h>
#include <stdint.h>

#include "error.h"
#include "hydro.h"
#include "kernel.h"
#include "refsph.h"
#include "runner.h"
#include "scheduler.h"
#include "space.h"
#include "threadpool.h"

/** Phase bits of the task graph. */
enum engine_phase {
  engine_phase_density = 1, /*!< density tasks and ghosts */
  engine_phase_force = 2,   /*!< force tasks */
  engine_phase_limiter = 4, /*!< limiter tasks (bins) */
};

/** Ghost outcome flags of a particle (part.h_unconverged). */
enum engine_ghost_flag {
  engine_ghost_unconverged = 1, /*!< no convergence within max_h_iterations */
  engine_ghost_too_large = 2,   /*!< search radius reached L/2 */
};

/** The engine behind struct refsph_engine. */
struct refsph_engine {
  struct refsph_params params; /*!< as given (validated) */
  struct hydro_props hp;       /*!< hydro parameters */
  struct kernel kernel;        /*!< kernel constants */
  struct space s;              /*!< particles and cells */
  struct threadpool tp;        /*!< threads (the caller is one of them) */
  struct scheduler sched;      /*!< task graph */
  struct runner *runners;      /*!< one per thread */
  struct error err;            /*!< last error */
  int nthreads;                /*!< threads */
  int mode;                    /*!< enum refsph_mode */
  double t;                    /*!< time */
  double dt_next;              /*!< step the state asks for (inf until a time step) */
  bool need_rebuild;           /*!< x or h were set from outside */
  bool graph_valid;            /*!< the task graph matches the cells */

  /* Individual time steps (integrator = bins; engine_timebins.c). */
  bool bins;                   /*!< integrator is REFSPH_INTEGRATOR_BINS */
  bool has_timeline;           /*!< refsph_engine_set_timeline was called */
  double time_begin, time_end; /*!< the time line (NaN until set) */
  double tau, tau_inv;         /*!< time of one tick, and 1/tau */
  int64_t tick;                /*!< current tick */
  int64_t tick_step;           /*!< tick of the last step or start-up (statistics: bin_min) */
  int max_active;              /*!< particles with time_bin <= this are active (global: INT_MAX) */

  int *ngb_offset;             /*!< task cell k's neighbour task cells: ngb[ngb_offset[k] ..] */
  int *ngb;                    /*!< neighbour task cells (cell indices), sorted */
  int *tcell_slot;             /*!< cell index → position in space.tcells (-1 if none) */

  _Atomic int ghost_outgrown;  /*!< a ghost left a search radius beyond its cells (atomic) */
  _Atomic int ghost_failed;    /*!< a ghost flagged a particle (atomic) */

  struct refsph_step_stats stats;  /*!< current/last step */
  double step_t0;                  /*!< clock at the start of the step */
  struct refsph_task_record *dump; /*!< task records of the step */
  size_t ndump, dump_cap;          /*!< records used, allocated */
};

/** @brief Whether particle @p p is active in the current phase (always, in global mode). */
static inline bool engine_part_active(const struct refsph_engine *e, const struct part *p) {
  return p->time_bin <= e->max_active;
}

/* Shared by engine.c and engine_timebins.c. */
/** @brief Start a new statistics period (a step, or initialise). */
void engine_stats_begin(struct refsph_engine *e);
/** @brief Close the statistics period (wall and untasked time so far). */
void engine_stats_end(struct refsph_engine *e);
/** @brief Run the tasks of @p phases (bins: of the active cells) and add their timings. */
int engine_run_graph(struct refsph_engine *e, int phases);
/** @brief Rebuild the cells and graph if x or h were set or the graph is stale. */
int engine_rebuild_if_needed(struct refsph_engine *e);
/** @brief Density + ghost + prepare force (and the force loop + end force if @p with_force). */
int engine_hydro(struct refsph_engine *e, bool with_force);
/** @brief The force loop and end force alone (the density phase has run). */
int engine_force(struct refsph_engine *e);

/* Individual time steps (engine_timebins.c). */
/** @brief Bins start-up at tick 0 (docs/timebins.md §6). */
int engine_bins_startup(struct refsph_engine *e);
/** @brief One bins step at the next tick (phases drift .. timestep). */
int engine_bins_step(struct refsph_engine *e);
/** @brief Bins phase 5: new bins, limiter, kick1. */
int engine_bins_timestep(struct refsph_engine *e);
/** @brief Bins phase 4: kick2 of the active particles. */
void engine_bins_kick2(struct refsph_engine *e);
/** @brief Set max_active (and the cells' active counts) for the current tick. */
void engine_bins_activate(struct refsph_engine *e);

/** @brief Build the task graph for the current cells (engine_maketasks.c). */
int engine_maketasks(struct refsph_engine *e);

/**
 * @brief Validate parameters (messages as jaxsph/checks.py).
 * @return REFSPH_OK or REFSPH_EINVAL with the message in @p err
 */
int engine_check_params(const struct refsph_params *p, struct error *err);

/**
 * @brief Validate particle arrays (first offending particle in array order).
 * Null arrays are skipped (set_field checks one field at a time).
 */
int engine_check_particles(const struct refsph_params *p, const struct kernel *k, size_t n,
                           const int64_t *id, const double *x, const double *v,
                           const double *m, const double *h, const double *u,
                           struct error *err);

#endif /* REFSPH_ENGINE_H */
