/**
 * @file runner_kick_drift.c
 * @brief Kick, drift, end force and time step as threadpool mappers over particles.
 */
#include "runner_kick_drift.h"

#include <math.h>
#include <stdlib.h>

#include "engine.h"
#include "timeline.h"

/** Particles per block of the time-step reduction. */
#define RUNNER_BLOCK 4096

/** Context of the particle mappers. */
struct runner_map_ctx {
  struct refsph_engine *e; /*!< the engine */
  double dt;               /*!< step */
  double *partial;         /*!< per-block minima (time step) */
};

/** @brief The half kick of kick1 and kick2 (conventions.md steps 1 and 5). */
static inline void runner_kick(struct part *p, double dt) {
  const double half = 0.5 * dt;
  for (int k = 0; k < 3; k++) p->v[k] += p->force.a_hydro[k] * half;
  p->u = fmax(p->u + p->force.u_dt * half, 0.5 * p->u);
}

/** @brief Mapper: kick1. */
static void runner_kick1_mapper(void *chunk, size_t count, void *extra) {
  const struct runner_map_ctx *ctx = extra;
  struct part *p = chunk;
  for (size_t i = 0; i < count; i++) runner_kick(&p[i], ctx->dt);
}

/** @brief Mapper: drift and predict. */
static void runner_drift_mapper(void *chunk, size_t count, void *extra) {
  const struct runner_map_ctx *ctx = extra;
  const struct cell_geom *g = &ctx->e->s.geom;
  const double dt = ctx->dt, half = 0.5 * dt;
  struct part *p = chunk;
  for (size_t i = 0; i < count; i++) {
    for (int k = 0; k < 3; k++) {
      const double dx = p[i].v[k] * dt;
      p[i].x_diff[k] += dx;
      p[i].x[k] += dx;
      p[i].v_pred[k] = p[i].v[k] + p[i].force.a_hydro[k] * half;
    }
    for (int k = 0; k < g->dim; k++) {
      const double L = g->box[k];
      p[i].x[k] = p[i].x[k] - L * floor(p[i].x[k] / L);
      if (p[i].x[k] >= L) p[i].x[k] -= L;
    }
    p[i].u_pred = p[i].u + p[i].force.u_dt * half;
    const double w = p[i].force.h_dt / p[i].h * dt;
    p[i].h *= exp(w);
    p[i].density.rho *= exp(-g->dim * w);
  }
}

/** @brief Mapper: end force (of the active particles: all in global mode). */
static void runner_end_force_mapper(void *chunk, size_t count, void *extra) {
  const struct runner_map_ctx *ctx = extra;
  struct part *p = chunk;
  for (size_t i = 0; i < count; i++)
    if (engine_part_active(ctx->e, &p[i])) hydro_end_force(&ctx->e->hp, &p[i]);
}

/** @brief Mapper: reset the force accumulators (of the active particles). */
static void runner_reset_mapper(void *chunk, size_t count, void *extra) {
  const struct runner_map_ctx *ctx = extra;
  struct part *p = chunk;
  for (size_t i = 0; i < count; i++)
    if (engine_part_active(ctx->e, &p[i])) {
      hydro_reset_acceleration(&p[i]);
      p[i].min_ngb = TIMELINE_NO_BIN;
    }
}

/** @brief Mapper: kick2 and the end-of-step P, c, v_sig. */
static void runner_kick2_mapper(void *chunk, size_t count, void *extra) {
  const struct runner_map_ctx *ctx = extra;
  struct part *p = chunk;
  for (size_t i = 0; i < count; i++) {
    runner_kick(&p[i], ctx->dt);
    for (int k = 0; k < 3; k++) p[i].v_pred[k] = p[i].v[k];
    p[i].u_pred = p[i].u;
    hydro_end_kick(&ctx->e->hp, &p[i]);
  }
}

/**
 * @brief Mapper: full = predicted values. At initialisation and start-up the state's
 * v and u (fields "v", "u": the predicted values, the initial conditions) are the ones
 * that count (docs/timebins.md §6: v_full = v, u_full = u).
 */
static void runner_sync_mapper(void *chunk, size_t count, void *extra) {
  (void)extra;
  struct part *p = chunk;
  for (size_t i = 0; i < count; i++) {
    for (int k = 0; k < 3; k++) p[i].v[k] = p[i].v_pred[k];
    p[i].u = p[i].u_pred;
  }
}

/** @brief Mapper over fixed blocks: the smallest time step of each block. */
static void runner_timestep_mapper(void *chunk, size_t count, void *extra) {
  const struct runner_map_ctx *ctx = extra;
  const struct part *p = chunk;
  double dt = INFINITY;
  for (size_t i = 0; i < count; i++) dt = fmin(dt, hydro_timestep(&ctx->e->hp, &ctx->e->kernel, &p[i]));
  ctx->partial[(size_t)(p - ctx->e->s.parts) / RUNNER_BLOCK] = dt;
}

/**
 * @brief Mapper: the force-loop inputs (struct force_in) of the particles that are not
 * active (dt = 0: all of them). Their h, ρ, P, c, f and α do not change in the step's
 * graph, so these are the values a force task would read.
 */
static void runner_force_in_mapper(void *chunk, size_t count, void *extra) {
  const struct runner_map_ctx *ctx = extra;
  const bool inactive_only = ctx->dt != 0.0;
  struct part *p = chunk;
  for (size_t i = 0; i < count; i++)
    if (!inactive_only || !engine_part_active(ctx->e, &p[i]))
      iact_force_in(&ctx->e->kernel, &p[i], &p[i].fin);
}

/** @brief Run a mapper over all particles. */
static void runner_map(struct refsph_engine *e, threadpool_map_function fn, double dt) {
  struct runner_map_ctx ctx = {e, dt, NULL};
  threadpool_map(&e->tp, fn, e->s.parts, e->s.nparts, sizeof(struct part), 0, &ctx);
}

void runner_do_kick1(struct refsph_engine *e, double dt) { runner_map(e, runner_kick1_mapper, dt); }
void runner_do_drift(struct refsph_engine *e, double dt) { runner_map(e, runner_drift_mapper, dt); }
void runner_do_end_force(struct refsph_engine *e) { runner_map(e, runner_end_force_mapper, 0.0); }
void runner_do_reset_acceleration(struct refsph_engine *e) {
  runner_map(e, runner_reset_mapper, 0.0);
}
void runner_do_kick2(struct refsph_engine *e, double dt) { runner_map(e, runner_kick2_mapper, dt); }
void runner_do_sync_predicted(struct refsph_engine *e) { runner_map(e, runner_sync_mapper, 0.0); }
void runner_do_force_in(struct refsph_engine *e, bool inactive_only) {
  runner_map(e, runner_force_in_mapper, inactive_only ? 1.0 : 0.0);
}

double runner_do_timestep(struct refsph_engine *e) {
  const size_t nb = (e->s.nparts + RUNNER_BLOCK - 1) / RUNNER_BLOCK;
  struct runner_map_ctx ctx = {e, 0.0, malloc(nb * sizeof(double))};
  if (ctx.partial == NULL) return -1.0;
  threadpool_map_blocks(&e->tp, runner_timestep_mapper, e->s.parts, e->s.nparts,
                        sizeof(struct part), RUNNER_BLOCK, &ctx);
  double dt = e->hp.dt_max;
  for (size_t b = 0; b < nb; b++) dt = fmin(dt, ctx.partial[b]);
  free(ctx.partial);
  return dt;
}
