/**
 * @file runner_timebins.c
 * @brief The particle loops of individual time steps (docs/timebins.md), as
 * threadpool mappers: the cells' active counts, the drift of every particle, kick2 of
 * the active ones, their new bins, the limiter's wake-ups with kick1, and the next tick.
 *
 * Every reduction here is of integers (counts, minima of ticks and indices), merged with
 * integer atomics per chunk: the results do not depend on the chunking or the threads.
 */
#include <math.h>
#include <stdint.h>

#include "engine.h"
#include "runner_kick_drift.h"
#include "timeline.h"

/** Largest tick count a step may be converted to (dt / tau beyond it is taken as this). */
#define RUNNER_BINS_MAX_STEPS ((int64_t)1 << 62)

/** Context of the bins mappers. */
struct runner_bins_ctx {
  struct refsph_engine *e;  /*!< the engine */
  double dt;                /*!< drift interval */
  int64_t n;                /*!< tick (next-tick census) */
  _Atomic int64_t nactive;  /*!< active particles (atomic) */
  _Atomic int64_t nwoken;   /*!< woken particles (atomic) */
  _Atomic size_t bad;       /*!< smallest creation index of a failing particle (atomic) */
  _Atomic int64_t next;     /*!< smallest next end (atomic) */
  _Atomic int64_t *bins;    /*!< particles per bin, or NULL (atomic) */
};

/** @brief Atomic minimum of an int64 (compare-exchange loop). */
static void runner_atomic_min64(_Atomic int64_t *a, int64_t v) {
  int64_t cur = atomic_load_explicit(a, memory_order_relaxed);
  while (v < cur &&
         !atomic_compare_exchange_weak_explicit(a, &cur, v, memory_order_relaxed,
                                                memory_order_relaxed)) {
  }
}

/** @brief Atomic minimum of a size_t (compare-exchange loop). */
static void runner_atomic_minz(_Atomic size_t *a, size_t v) {
  size_t cur = atomic_load_explicit(a, memory_order_relaxed);
  while (v < cur &&
         !atomic_compare_exchange_weak_explicit(a, &cur, v, memory_order_relaxed,
                                                memory_order_relaxed)) {
  }
}

/** @brief kick(i, δ) of the spec: v_full += a δ; u_full = max(u_full + du/dt δ, u_full/2). */
static inline void runner_kick_bins(struct part *p, double delta) {
  for (int k = 0; k < 3; k++) p->v[k] += p->force.a_hydro[k] * delta;
  p->u = fmax(p->u + p->force.u_dt * delta, 0.5 * p->u);
}

/** @brief Active particles of cell @p c's subtree, stored in each cell on the way. */
static int runner_mark_rec(struct refsph_engine *e, int c) {
  struct cell *cell = &e->s.cells[c];
  int n = 0;
  if (cell->split) {
    for (int k = 0; k < cell->nprogeny; k++) n += runner_mark_rec(e, cell->progeny[k]);
  } else {
    /* Also the bounds of the active positions, which prune the pair leaves' caches. */
    const struct part *p = e->s.parts + cell->offset;
    for (int i = 0; i < cell->count; i++) {
      if (!engine_part_active(e, &p[i])) continue;
      for (int a = 0; a < 3; a++) {
        cell->act_lo[a] = n ? fmin(cell->act_lo[a], p[i].x[a]) : p[i].x[a];
        cell->act_hi[a] = n ? fmax(cell->act_hi[a], p[i].x[a]) : p[i].x[a];
      }
      n++;
    }
  }
  cell->nactive = n;
  return n;
}

/** @brief Mapper over the task-cell list: active counts of each task cell's subtree. */
static void runner_mark_mapper(void *chunk, size_t count, void *extra) {
  struct refsph_engine *e = extra;
  const int *tc = chunk;
  for (size_t k = 0; k < count; k++) runner_mark_rec(e, tc[k]);
}

void runner_do_mark_cells(struct refsph_engine *e) {
  threadpool_map(&e->tp, runner_mark_mapper, e->s.tcells, (size_t)e->s.ntcells,
                 sizeof *e->s.tcells, 0, e);
}

/** @brief Mapper: the bins drift of every particle (§4.1). */
static void runner_drift_bins_mapper(void *chunk, size_t count, void *extra) {
  const struct runner_bins_ctx *ctx = extra;
  const struct hydro_props *hp = &ctx->e->hp;
  const struct cell_geom *g = &ctx->e->s.geom;
  const double dt = ctx->dt;
  struct part *p = chunk;
  for (size_t i = 0; i < count; i++) {
    for (int k = 0; k < 3; k++) {
      const double dx = p[i].v[k] * dt;
      p[i].x_diff[k] += dx;
      p[i].x[k] += dx;
      p[i].v_pred[k] += p[i].force.a_hydro[k] * dt;
    }
    for (int k = 0; k < g->dim; k++) {
      const double L = g->box[k];
      p[i].x[k] = p[i].x[k] - L * floor(p[i].x[k] / L);
      if (p[i].x[k] >= L) p[i].x[k] -= L;
    }
    p[i].u_pred = fmax(p[i].u_pred + p[i].force.u_dt * dt, 0.0);
    const double w = p[i].force.h_dt / p[i].h * dt;
    p[i].h *= exp(w);
    p[i].density.rho *= exp(-g->dim * w);
    p[i].h = fmin(fmax(p[i].h, hp->h_min), hp->h_max);
    p[i].force.pressure = (hp->gamma - 1.0) * p[i].density.rho * p[i].u_pred;
    p[i].force.soundspeed = sqrt(hp->gamma * p[i].force.pressure / p[i].density.rho);
  }
}

void runner_do_drift_bins(struct refsph_engine *e, double dt) {
  struct runner_bins_ctx ctx = {.e = e, .dt = dt};
  threadpool_map(&e->tp, runner_drift_bins_mapper, e->s.parts, e->s.nparts,
                 sizeof(struct part), 0, &ctx);
}

/** @brief Mapper: kick2 of the active particles (§4.5). */
static void runner_kick2_bins_mapper(void *chunk, size_t count, void *extra) {
  const struct runner_bins_ctx *ctx = extra;
  const struct refsph_engine *e = ctx->e;
  struct part *p = chunk;
  for (size_t i = 0; i < count; i++) {
    if (!engine_part_active(e, &p[i])) continue;
    runner_kick_bins(&p[i], (double)(bin_step(p[i].time_bin) / 2) * e->tau);
    for (int k = 0; k < 3; k++) p[i].v_pred[k] = p[i].v[k];
    p[i].u_pred = p[i].u;
    hydro_end_kick(&e->hp, &p[i]);
  }
}

void runner_do_kick2_bins(struct refsph_engine *e) {
  struct runner_bins_ctx ctx = {.e = e};
  threadpool_map(&e->tp, runner_kick2_bins_mapper, e->s.parts, e->s.nparts,
                 sizeof(struct part), 0, &ctx);
}

/**
 * @brief The step particle @p p asks for, and whether it is too small.
 * @param m receives the step in ticks (capped at 2^62)
 * @return 0 if fine, 1 if below dt_min, 2 if below the time line's smallest step (4 ticks)
 */
static int runner_bins_step(const struct refsph_engine *e, const struct part *p, double *dt,
                            int64_t *m) {
  *dt = fmin(hydro_timestep(&e->hp, &e->kernel, p), e->hp.dt_max);
  if (*dt < e->params.dt_min) return 1;
  const double ticks = *dt * e->tau_inv;
  if (!(ticks >= 0.0)) return 2; /* nan */
  *m = ticks >= (double)RUNNER_BINS_MAX_STEPS ? RUNNER_BINS_MAX_STEPS : (int64_t)ticks;
  return *m < 4 ? 2 : 0;
}

/** @brief Mapper: new bins of the active particles (§2), wakeup reset for all. */
static void runner_new_bins_mapper(void *chunk, size_t count, void *extra) {
  struct runner_bins_ctx *ctx = extra;
  const struct refsph_engine *e = ctx->e;
  const int max_active = max_active_bin(e->tick);
  struct part *p = chunk;
  int64_t nactive = 0;
  for (size_t i = 0; i < count; i++) {
    p[i].wakeup = TIMELINE_NO_BIN;
    if (!engine_part_active(e, &p[i])) continue;
    nactive++;
    double dt;
    int64_t m = 0;
    if (runner_bins_step(e, &p[i], &dt, &m) != 0) {
      runner_atomic_minz(&ctx->bad, p[i].index);
      continue;
    }
    const int b_old = p[i].time_bin;
    int b = bin_of_step(m);
    if (p[i].min_ngb + 2 < b) b = p[i].min_ngb + 2;
    if (b_old > 0 && b > b_old + 1) b = b_old + 1;
    if (b > TIMELINE_MAX_BIN) b = TIMELINE_MAX_BIN;
    /* A step may only grow on a tick that is a multiple of the new step. */
    if (b > b_old && b > max_active) b = b_old;
    p[i].time_bin = b;
  }
  atomic_fetch_add_explicit(&ctx->nactive, nactive, memory_order_relaxed);
}

void runner_do_new_bins(struct refsph_engine *e, struct runner_bins_result *out) {
  struct runner_bins_ctx ctx = {.e = e};
  atomic_init(&ctx.nactive, 0);
  atomic_init(&ctx.bad, SIZE_MAX);
  threadpool_map(&e->tp, runner_new_bins_mapper, e->s.parts, e->s.nparts, sizeof(struct part),
                 0, &ctx);
  out->nactive = atomic_load_explicit(&ctx.nactive, memory_order_relaxed);
  out->nwoken = 0;
  out->bad_index = atomic_load_explicit(&ctx.bad, memory_order_relaxed);
  out->bad_kind = 0;
  out->bad_dt = NAN;
  if (out->bad_index == SIZE_MAX) return;
  for (size_t i = 0; i < e->s.nparts; i++) {
    if (e->s.parts[i].index != out->bad_index) continue;
    int64_t m;
    out->bad_kind = runner_bins_step(e, &e->s.parts[i], &out->bad_dt, &m);
    out->bad_index = i; /* now the position in space.parts */
    break;
  }
}

/** @brief Mapper: wake-ups (§5.2–5.3), then kick1 of the particles starting a step (§4.8). */
static void runner_wake_kick1_mapper(void *chunk, size_t count, void *extra) {
  struct runner_bins_ctx *ctx = extra;
  const struct refsph_engine *e = ctx->e;
  const int64_t n = e->tick;
  const int max_active = max_active_bin(n);
  const double tau = e->tau;
  struct part *p = chunk;
  int64_t nwoken = 0;
  for (size_t i = 0; i < count; i++) {
    if (p[i].wakeup < TIMELINE_NO_BIN) {
      nwoken++;
      const int b_new = p[i].wakeup + 2;
      if (p[i].time_bin <= max_active) {
        p[i].time_bin = b_new; /* active: its kick1 below takes the new bin */
      } else {
        /* In mid-step [s, s + D]: undo kick1, kick to s' (the last tick <= n on the new
         * grid), and start the new step there. */
        const int b = p[i].time_bin;
        const int64_t D = bin_step(b), s = step_begin(n, b), Dn = bin_step(b_new);
        const int64_t s_new = s + Dn * ((n - s) / Dn);
        runner_kick_bins(&p[i], -(double)(D / 2) * tau);
        runner_kick_bins(&p[i], (double)(s_new - s) * tau);
        p[i].time_bin = b_new;
        if (s_new < n) runner_kick_bins(&p[i], (double)(Dn / 2) * tau);
        /* s_new == n: the bin is active now and takes kick1 below. */
      }
    }
    if (p[i].time_bin <= max_active)
      runner_kick_bins(&p[i], (double)(bin_step(p[i].time_bin) / 2) * tau);
  }
  atomic_fetch_add_explicit(&ctx->nwoken, nwoken, memory_order_relaxed);
}

void runner_do_wake_kick1(struct refsph_engine *e, struct runner_bins_result *out) {
  struct runner_bins_ctx ctx = {.e = e};
  atomic_init(&ctx.nwoken, 0);
  threadpool_map(&e->tp, runner_wake_kick1_mapper, e->s.parts, e->s.nparts,
                 sizeof(struct part), 0, &ctx);
  out->nwoken = atomic_load_explicit(&ctx.nwoken, memory_order_relaxed);
}

/** @brief Mapper: smallest next end and per-bin counts of a chunk. */
static void runner_next_tick_mapper(void *chunk, size_t count, void *extra) {
  struct runner_bins_ctx *ctx = extra;
  const struct part *p = chunk;
  int bin_min = TIMELINE_NO_BIN;
  int64_t local[REFSPH_NUM_BINS] = {0};
  for (size_t i = 0; i < count; i++) {
    if (p[i].time_bin < bin_min) bin_min = p[i].time_bin;
    local[p[i].time_bin]++;
  }
  /* next_end(n, b) does not decrease with b (bin 0 gives n itself): the smallest end
   * is that of the smallest bin, one division per chunk instead of one per particle. */
  if (count > 0) runner_atomic_min64(&ctx->next, next_end(ctx->n, bin_min));
  if (ctx->bins != NULL)
    for (int b = 0; b < REFSPH_NUM_BINS; b++)
      if (local[b]) atomic_fetch_add_explicit(&ctx->bins[b], local[b], memory_order_relaxed);
}

int64_t runner_do_next_tick(struct refsph_engine *e, int64_t n, int64_t *bin_count) {
  struct runner_bins_ctx ctx = {.e = e, .n = n};
  _Atomic int64_t bins[REFSPH_NUM_BINS];
  for (int b = 0; b < REFSPH_NUM_BINS; b++) atomic_init(&bins[b], 0);
  atomic_init(&ctx.next, INT64_MAX);
  ctx.bins = bin_count != NULL ? bins : NULL;
  threadpool_map(&e->tp, runner_next_tick_mapper, e->s.parts, e->s.nparts, sizeof(struct part),
                 0, &ctx);
  if (bin_count != NULL)
    for (int b = 0; b < REFSPH_NUM_BINS; b++)
      bin_count[b] = atomic_load_explicit(&bins[b], memory_order_relaxed);
  return atomic_load_explicit(&ctx.next, memory_order_relaxed);
}
