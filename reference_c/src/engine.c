/**
 * @file engine.c
 * @brief The engine's life cycle and step (docs/conventions.md "One step"), the
 * task-graph runs and their instrumentation.
 */
#include "engine.h"

#include <limits.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "runner_kick_drift.h"
#include "timeline.h"

void engine_stats_begin(struct refsph_engine *e) {
  memset(&e->stats, 0, sizeof e->stats);
  e->stats.threads = e->nthreads;
  e->step_t0 = scheduler_clock();
  e->ndump = 0;
}

void engine_stats_end(struct refsph_engine *e) {
  e->stats.wall = scheduler_clock() - e->step_t0;
  e->stats.untasked = e->stats.wall - e->stats.tasked;
}

/** @brief Append the records of the last run to the task dump. */
static int engine_dump_run(struct refsph_engine *e) {
  const struct scheduler *sc = &e->sched;
  const double shift = sc->t0 - e->step_t0;
  for (int t = 0; t < sc->ntasks; t++) {
    const struct task *tk = &sc->tasks[t];
    if (tk->skip) continue;
    if (e->ndump == e->dump_cap) {
      const size_t cap = e->dump_cap ? 2 * e->dump_cap : 4096;
      struct refsph_task_record *d = realloc(e->dump, cap * sizeof *d);
      if (d == NULL) return error_set(&e->err, REFSPH_ENOMEM, "out of memory for the task dump");
      e->dump = d;
      e->dump_cap = cap;
    }
    struct refsph_task_record *rec = &e->dump[e->ndump++];
    rec->type = tk->type;
    rec->subtype = tk->subtype;
    rec->thread = tk->thread;
    rec->ci = tk->ci;
    rec->cj = tk->cj;
    rec->task_id = t;
    rec->tic = tk->tic + shift;
    rec->toc = tk->toc + shift;
  }
  return REFSPH_OK;
}

/**
 * @brief Whether task @p t has work in this run (bins): a self, ghost or density/force
 * gather task if its cell holds active particles, a pair task if either cell does, a
 * limiter task if any neighbour cell (itself included) does.
 */
static int engine_task_active(void *ctx, const struct task *t) {
  const struct refsph_engine *e = ctx;
  const struct cell *cells = e->s.cells;
  if (t->type == task_type_pair) return cells[t->ci].nactive > 0 || cells[t->cj].nactive > 0;
  if (t->subtype == task_subtype_limiter) {
    const int slot = e->tcell_slot[t->ci];
    for (int q = e->ngb_offset[slot]; q < e->ngb_offset[slot + 1]; q++)
      if (cells[e->ngb[q]].nactive > 0) return 1;
    return 0;
  }
  return cells[t->ci].nactive > 0;
}

int engine_run_graph(struct refsph_engine *e, int phases) {
  for (int r = 0; r < e->nthreads; r++) e->runners[r].h_iterations = 0;
  atomic_store_explicit(&e->ghost_outgrown, 0, memory_order_relaxed);
  atomic_store_explicit(&e->ghost_failed, 0, memory_order_relaxed);
  const double t0 = scheduler_clock();
  double marking = 0.0;
  if (e->bins) {
    /* The cells' active counts, then only the tasks with work (both threadpool loops). */
    runner_do_mark_cells(e);
    marking = scheduler_clock() - t0;
    scheduler_run_active(&e->sched, &e->tp, e->s.cells, phases, runner_run_task, e,
                         engine_task_active, e);
  } else {
    scheduler_run(&e->sched, &e->tp, e->s.cells, phases, runner_run_task, e);
  }
  /* The marking before the runners start is a threadpool loop: not tasked. */
  e->stats.tasked += scheduler_clock() - t0 - e->sched.setup_time - marking;
  for (int r = 0; r < e->nthreads; r++) {
    const struct scheduler_runner *sr = &e->sched.runners[r];
    e->stats.busy[r] += sr->busy;
    e->stats.sched_overhead += sr->overhead;
    e->stats.ntasks += sr->ntasks;
    if (e->runners[r].h_iterations > e->stats.h_iterations)
      e->stats.h_iterations = e->runners[r].h_iterations;
  }
  for (int t = 0; t < e->sched.ntasks; t++)
    if (!e->sched.tasks[t].skip) e->stats.ntasks_by_type[e->sched.tasks[t].type]++;
  return e->params.task_dump ? engine_dump_run(e) : REFSPH_OK;
}

/** @brief Rebuild the cells and the task graph. */
static int engine_rebuild(struct refsph_engine *e) {
  int status;
  if ((status = space_rebuild(&e->s, &e->tp, &e->err)) != REFSPH_OK) return status;
  if ((status = engine_maketasks(e)) != REFSPH_OK) return status;
  e->need_rebuild = false;
  e->stats.rebuilt = 1;
  return REFSPH_OK;
}

/** @brief The ghost's verdict: an error naming the particles it flagged. */
static int engine_ghost_errors(struct refsph_engine *e) {
  if (!atomic_load_explicit(&e->ghost_failed, memory_order_relaxed)) return REFSPH_OK;
  const struct space *s = &e->s;
  /* Report in creation order, so the message does not depend on the cells. */
  const struct part *big = NULL;
  size_t nbad = 0;
  int64_t first_ids[8];
  size_t *order = malloc(s->nparts * sizeof *order);
  if (order == NULL) return error_set(&e->err, REFSPH_ENOMEM, "out of memory");
  for (size_t i = 0; i < s->nparts; i++) order[s->parts[i].index] = i;
  for (size_t q = 0; q < s->nparts; q++) {
    const struct part *p = &s->parts[order[q]];
    if (p->h_unconverged == engine_ghost_too_large && big == NULL) big = p;
    if (p->h_unconverged == engine_ghost_unconverged) {
      if (nbad < 8) first_ids[nbad] = p->id;
      nbad++;
    }
  }
  free(order);
  char a[32], b[32];
  if (big != NULL) {
    int kmin = 0;
    for (int c = 1; c < s->geom.dim; c++)
      if (s->geom.box[c] < s->geom.box[kmin]) kmin = c;
    return error_set(&e->err, REFSPH_EINVAL, "h of particle %lld grew to %s in the "
                     "smoothing-length solve: search radius gamma_K h must be < L/2 = %s on "
                     "axis %c", (long long)big->id, error_fmt(a, big->h),
                     error_fmt(b, s->geom.half[kmin]), "xyz"[kmin]);
  }
  char ids[200] = "";
  for (size_t i = 0; i < nbad && i < 8; i++) {
    char num[32];
    snprintf(num, sizeof num, "%s%lld", i ? ", " : "", (long long)first_ids[i]);
    strncat(ids, num, sizeof ids - strlen(ids) - 1);
  }
  return error_set(&e->err, REFSPH_ENOCONV, "smoothing length did not converge in %d density "
                   "sums for %zu particle%s (ids %s%s)", e->hp.max_h_iterations, nbad,
                   nbad == 1 ? "" : "s", ids, nbad > 8 ? ", ..." : "");
}

/**
 * @brief Before a density phase: update the cells, rebuild if needed, zero the sums
 * (symmetric mode; of the active particles only).
 */
static int engine_prepare_density(struct refsph_engine *e) {
  int status = REFSPH_OK;
  const bool sym = e->mode == REFSPH_MODE_SYMMETRIC;
  const bool outgrown = space_update(&e->s, &e->tp, sym, e->max_active);
  if (outgrown || e->need_rebuild || !e->graph_valid) {
    if ((status = engine_rebuild(e)) != REFSPH_OK) return status;
    if (sym) space_update(&e->s, &e->tp, true, e->max_active);
  }
  return REFSPH_OK;
}

int engine_rebuild_if_needed(struct refsph_engine *e) {
  if (!e->need_rebuild && e->graph_valid) return REFSPH_OK;
  space_update(&e->s, &e->tp, false, e->max_active);
  return engine_rebuild(e);
}

/*
 * engine_hydro: density (+ ghost + prepare force) and, if with_force, the force loop,
 * as one task graph. If a ghost left a search radius beyond its cells, the cells are
 * rebuilt and the force loop alone is run again on the new graph.
 */
int engine_hydro(struct refsph_engine *e, bool with_force) {
  int status = engine_prepare_density(e);
  if (status != REFSPH_OK) return status;
  /* Bins: the inactive particles' force inputs (the ghosts set the active ones'). */
  if (with_force && e->bins) runner_do_force_in(e, true);
  const int phases = engine_phase_density | (with_force ? engine_phase_force : 0);
  if ((status = engine_run_graph(e, phases)) != REFSPH_OK) return status;
  if ((status = engine_ghost_errors(e)) != REFSPH_OK) return status;
  if (atomic_load_explicit(&e->ghost_outgrown, memory_order_relaxed)) {
    e->need_rebuild = true;
    if (with_force) {
      if ((status = engine_rebuild(e)) != REFSPH_OK) return status;
      runner_do_reset_acceleration(e);
      if ((status = engine_run_graph(e, engine_phase_force)) != REFSPH_OK) return status;
    }
  }
  if (with_force) runner_do_end_force(e);
  return REFSPH_OK;
}

int engine_force(struct refsph_engine *e) {
  int status;
  if ((status = engine_rebuild_if_needed(e)) != REFSPH_OK) return status;
  runner_do_reset_acceleration(e);
  runner_do_force_in(e, false);  /* the state may have been set since the ghost */
  if ((status = engine_run_graph(e, engine_phase_force)) != REFSPH_OK) return status;
  runner_do_end_force(e);
  return REFSPH_OK;
}

/** @brief Recompute the time step the state asks for. */
static int engine_timestep(struct refsph_engine *e) {
  const double dt = runner_do_timestep(e);
  if (dt < 0.0) return error_set(&e->err, REFSPH_ENOMEM, "out of memory in the time step");
  e->dt_next = dt;
  return REFSPH_OK;
}

/** @brief Check a step size given to a phase. */
static int engine_check_dt(struct refsph_engine *e, double dt) {
  char a[32];
  if (!isfinite(dt) || dt < 0.0)
    return error_set(&e->err, REFSPH_EINVAL, "dt is %s, must be finite and >= 0",
                     error_fmt(a, dt));
  return REFSPH_OK;
}

void refsph_engine_destroy(struct refsph_engine *e) {
  if (e == NULL) return;
  threadpool_clean(&e->tp);
  scheduler_clean(&e->sched);
  if (e->runners != NULL)
    for (int r = 0; r < e->nthreads; r++) runner_clean(&e->runners[r]);
  free(e->runners);
  space_clean(&e->s);
  free(e->ngb_offset);
  free(e->ngb);
  free(e->tcell_slot);
  free(e->dump);
  free(e);
}

/* Long (about 105 lines) on purpose: validation, then each allocation of the engine
 * in order, all unwound by one path (fail:) into the caller's message buffer. */
int refsph_engine_create(const struct refsph_params *p, size_t n, const int64_t *id,
                         const double *x, const double *v, const double *m,
                         const double *h, const double *u, struct refsph_engine **out,
                         char *errbuf, size_t errlen) {
  struct error err;
  error_clear(&err);
  struct refsph_engine *e = NULL;
  int status;
  if (out != NULL) *out = NULL;
  if (out == NULL || p == NULL) {
    status = error_set(&err, REFSPH_EINVAL, "%s is NULL", out == NULL ? "out" : "params");
    goto fail;
  }
  if ((status = engine_check_params(p, &err)) != REFSPH_OK) goto fail;
  struct kernel k;
  kernel_init(&k, p->kernel, p->dim);
  if (n > 0 && (id == NULL || x == NULL || v == NULL || m == NULL || h == NULL || u == NULL)) {
    status = error_set(&err, REFSPH_EINVAL, "a particle array (id, x, v, m, h or u) is NULL");
    goto fail;
  }
  if ((status = engine_check_particles(p, &k, n, id, x, v, m, h, u, &err)) != REFSPH_OK)
    goto fail;

  e = calloc(1, sizeof *e);
  if (e == NULL) {
    status = error_set(&err, REFSPH_ENOMEM, "out of memory for the engine");
    goto fail;
  }
  e->params = *p;
  e->kernel = k;
  e->nthreads = p->threads;
  e->mode = p->mode;
  e->t = 0.0;
  e->dt_next = INFINITY;
  e->bins = p->integrator == REFSPH_INTEGRATOR_BINS;
  e->has_timeline = false;
  e->time_begin = e->time_end = e->tau = e->tau_inv = NAN;
  e->tick = e->tick_step = 0;
  e->max_active = e->bins ? max_active_bin(0) : INT_MAX;
  atomic_init(&e->ghost_outgrown, 0);
  atomic_init(&e->ghost_failed, 0);
  error_clear(&e->err);
  struct hydro_props *hp = &e->hp;
  hp->dim = p->dim;
  for (int a = 0; a < 3; a++) hp->box[a] = p->box[a];
  hp->gamma = p->gamma;
  hp->alpha = p->alpha;
  hp->eta = p->eta;
  hp->eta_d = kernel_pow_dim(p->dim, p->eta);
  hp->h_tolerance = p->h_tolerance;
  hp->max_h_iterations = p->max_h_iterations;
  hp->h_min = p->h_min;
  hp->h_max = p->h_max;
  hp->cfl = p->cfl;
  hp->max_volume_change = p->max_volume_change;
  hp->dt_max = p->dt_max;

  struct space *s = &e->s;
  s->geom.dim = p->dim;
  for (int a = 0; a < 3; a++) {
    s->geom.box[a] = p->box[a];
    s->geom.half[a] = 0.5 * p->box[a];
  }
  s->gamma_k = k.gamma;
  s->max_parts_per_cell = p->max_parts_per_cell;
  s->task_split = (int)(SPACE_TASK_SPLIT_FACTOR * p->max_parts_per_cell);
  s->nparts = n;
  s->parts = calloc(n, sizeof *s->parts);
  s->parts_tmp = calloc(n, sizeof *s->parts_tmp);
  e->runners = calloc((size_t)e->nthreads, sizeof *e->runners);
  if (s->parts == NULL || s->parts_tmp == NULL || e->runners == NULL) {
    status = error_set(&err, REFSPH_ENOMEM, "out of memory for %zu particles", n);
    goto fail;
  }
  for (size_t i = 0; i < n; i++) {
    struct part *pt = &s->parts[i];
    pt->id = id[i];
    pt->index = i;
    for (int a = 0; a < 3; a++) {
      pt->x[a] = x[3 * i + (size_t)a];
      pt->v[a] = pt->v_pred[a] = v[3 * i + (size_t)a];
    }
    pt->m = m[i];
    pt->h = h[i];
    pt->u = pt->u_pred = u[i];
    pt->time_bin = 0;
    pt->min_ngb = TIMELINE_NO_BIN;
    pt->wakeup = TIMELINE_NO_BIN;
  }
  for (int r = 0; r < e->nthreads; r++) {
    e->runners[r].e = e;
    e->runners[r].id = r;
  }
  if ((status = threadpool_init(&e->tp, e->nthreads)) != REFSPH_OK) {
    status = error_set(&err, status, "could not start %d threads", e->nthreads);
    goto fail;
  }
  if ((status = scheduler_init(&e->sched, e->nthreads, p->chaos, p->chaos_seed)) != REFSPH_OK) {
    status = error_set(&err, status, "out of memory for the scheduler");
    goto fail;
  }
  engine_stats_begin(e);
  if ((status = engine_rebuild(e)) != REFSPH_OK) {
    status = error_set(&err, status, "%s", e->err.msg);
    goto fail;
  }
  *out = e;
  return REFSPH_OK;

fail:
  error_copy(errbuf, errlen, err.msg);
  refsph_engine_destroy(e);
  return status;
}

const char *refsph_errmsg(const struct refsph_engine *e) { return e ? e->err.msg : ""; }

/** @brief Global-mode statistics of a step: every particle active, in bin 0. */
static void engine_global_stats(struct refsph_engine *e) {
  e->stats.nactive = (int64_t)e->s.nparts;
  e->stats.bin_count[0] = (int64_t)e->s.nparts;
}

/** @brief The error of a global-integrator phase called with bins. */
static int engine_not_bins(struct refsph_engine *e, const char *what) {
  return error_set(&e->err, REFSPH_EINVAL, "%s is a phase of integrator = global; with "
                   "integrator = bins use refsph_engine_drift_to", what);
}

int refsph_engine_initialise(struct refsph_engine *e) {
  if (e == NULL) return REFSPH_EINVAL;
  error_clear(&e->err);
  if (e->bins) return engine_bins_startup(e);
  engine_stats_begin(e);
  engine_global_stats(e);
  runner_do_sync_predicted(e);
  int status = engine_hydro(e, true);
  if (status == REFSPH_OK) status = engine_timestep(e);
  engine_stats_end(e);
  return status;
}

int refsph_engine_step(struct refsph_engine *e, double dt) {
  if (e == NULL) return REFSPH_EINVAL;
  error_clear(&e->err);
  char a[32];
  if (isnan(dt)) return error_set(&e->err, REFSPH_EINVAL, "dt is nan, must be a number");
  if (e->bins) {
    if (dt > 0.0)
      return error_set(&e->err, REFSPH_EINVAL, "dt is %s: a fixed dt needs integrator = "
                       "global (bins take the steps of the time line)", error_fmt(a, dt));
    return engine_bins_step(e);
  }
  if (dt <= 0.0) dt = e->dt_next;
  if (!isfinite(dt) || !(dt > 0.0))
    return error_set(&e->err, REFSPH_EINVAL, "no usable time step (dt is %s): call "
                     "refsph_engine_initialise first or pass dt > 0", error_fmt(a, dt));
  engine_stats_begin(e);
  engine_global_stats(e);
  runner_do_kick1(e, dt);
  runner_do_drift(e, dt);
  int status = engine_hydro(e, true);
  if (status == REFSPH_OK) {
    runner_do_kick2(e, dt);
    e->t += dt;
    status = engine_timestep(e);
  }
  engine_stats_end(e);
  return status;
}

double refsph_engine_dt(const struct refsph_engine *e) {
  if (e == NULL) return NAN;
  if (!e->bins || !e->has_timeline) return e->dt_next;
  const int64_t next = refsph_engine_next_tick(e);
  return next > e->tick ? (double)(next - e->tick) * e->tau : e->dt_next;
}
double refsph_engine_time(const struct refsph_engine *e) { return e ? e->t : NAN; }
void refsph_engine_set_time(struct refsph_engine *e, double t) {
  if (e != NULL) e->t = t;
}
void refsph_engine_set_dt(struct refsph_engine *e, double dt) {
  if (e != NULL) e->dt_next = dt;
}
size_t refsph_engine_count(const struct refsph_engine *e) { return e ? e->s.nparts : 0; }

int refsph_engine_stats(const struct refsph_engine *e, struct refsph_step_stats *out) {
  if (e == NULL || out == NULL) return REFSPH_EINVAL;
  *out = e->stats;
  return REFSPH_OK;
}

size_t refsph_engine_task_dump_count(const struct refsph_engine *e) { return e ? e->ndump : 0; }

int refsph_engine_task_dump(const struct refsph_engine *e, struct refsph_task_record *out,
                            size_t count) {
  if (e == NULL || (out == NULL && count > 0)) return REFSPH_EINVAL;
  if (count > e->ndump) count = e->ndump;
  if (count > 0) memcpy(out, e->dump, count * sizeof *out);
  return REFSPH_OK;
}

const char *refsph_task_type_name(int type) {
  return type >= 0 && type < task_type_count ? task_type_names[type] : NULL;
}

int refsph_task_type_count(void) { return task_type_count; }

int refsph_engine_task_graph(const struct refsph_engine *e, int *deps_out, size_t *ndeps) {
  if (e == NULL || ndeps == NULL) return REFSPH_EINVAL;
  const struct scheduler *sc = &e->sched;
  if (deps_out != NULL) {
    const size_t cap = *ndeps < sc->nedges ? *ndeps : sc->nedges;
    memcpy(deps_out, sc->edges, 2 * cap * sizeof *deps_out);
  }
  *ndeps = sc->nedges;
  return REFSPH_OK;
}

int refsph_engine_kick1(struct refsph_engine *e, double dt) {
  if (e == NULL) return REFSPH_EINVAL;
  error_clear(&e->err);
  if (e->bins) return engine_not_bins(e, "kick1");
  int status = engine_check_dt(e, dt);
  if (status != REFSPH_OK) return status;
  engine_stats_begin(e);
  runner_do_kick1(e, dt);
  engine_stats_end(e);
  return REFSPH_OK;
}

int refsph_engine_drift(struct refsph_engine *e, double dt) {
  if (e == NULL) return REFSPH_EINVAL;
  error_clear(&e->err);
  if (e->bins) return engine_not_bins(e, "drift");
  int status = engine_check_dt(e, dt);
  if (status != REFSPH_OK) return status;
  runner_do_drift(e, dt);
  engine_stats_end(e);
  return REFSPH_OK;
}

int refsph_engine_density(struct refsph_engine *e) {
  if (e == NULL) return REFSPH_EINVAL;
  error_clear(&e->err);
  const int status = engine_hydro(e, false);
  engine_stats_end(e);
  return status;
}

int refsph_engine_force(struct refsph_engine *e) {
  if (e == NULL) return REFSPH_EINVAL;
  error_clear(&e->err);
  const int status = engine_force(e);
  engine_stats_end(e);
  return status;
}

int refsph_engine_kick2(struct refsph_engine *e, double dt) {
  if (e == NULL) return REFSPH_EINVAL;
  error_clear(&e->err);
  if (e->bins) {
    /* The kicks of a bins step are over each particle's own half step: dt is unused. */
    engine_bins_kick2(e);
    engine_stats_end(e);
    return REFSPH_OK;
  }
  int status = engine_check_dt(e, dt);
  if (status != REFSPH_OK) return status;
  runner_do_kick2(e, dt);
  e->t += dt;
  engine_stats_end(e);
  return REFSPH_OK;
}

int refsph_engine_timestep(struct refsph_engine *e) {
  if (e == NULL) return REFSPH_EINVAL;
  error_clear(&e->err);
  const int status = e->bins ? engine_bins_timestep(e) : engine_timestep(e);
  engine_stats_end(e);
  return status;
}
