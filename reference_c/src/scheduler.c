/**
 * @file scheduler.c
 * @brief Building the task graph and running it: gettask (own queue, then steal, then
 * sleep), done (unlock cells, release successors, wake sleepers).
 */
#include "scheduler.h"

#include <stdlib.h>
#include <string.h>
#include <time.h>

#include "cell.h"
#include "refsph.h"
#include "threadpool.h"

double scheduler_clock(void) {
  struct timespec ts;
  clock_gettime(CLOCK_MONOTONIC, &ts);
  return (double)ts.tv_sec + 1e-9 * (double)ts.tv_nsec;
}

int scheduler_init(struct scheduler *s, int nqueues, int chaos, uint64_t seed) {
  memset(s, 0, sizeof *s);
  s->nqueues = nqueues;
  s->chaos = chaos;
  s->rng = seed * 0x9E3779B97F4A7C15ULL + 0x2545F4914F6CDD1DULL;
  if (s->rng == 0) s->rng = 1;
  atomic_init(&s->waiting, 0);
  atomic_init(&s->gen, 0);
  atomic_init(&s->sleepers, 0);
  pthread_mutex_init(&s->sleep_mutex, NULL);
  pthread_cond_init(&s->sleep_cond, NULL);
  s->runners = calloc((size_t)nqueues, sizeof *s->runners);
  s->queues = calloc((size_t)nqueues, sizeof *s->queues);
  if (s->runners == NULL || s->queues == NULL) {
    scheduler_clean(s);
    return REFSPH_ENOMEM;
  }
  for (int q = 0; q < nqueues; q++) {
    uint64_t r = (seed + 1) * 0xD1B54A32D192ED03ULL ^ ((uint64_t)(q + 1) * 0x9E3779B97F4A7C15ULL);
    s->runners[q].rng = r ? r : 1;
  }
  return REFSPH_OK;
}

void scheduler_clean(struct scheduler *s) {
  if (s == NULL || s->nqueues == 0) return;
  if (s->queues != NULL)
    for (int q = 0; q < s->nqueues; q++) queue_clean(&s->queues[q]);
  free(s->queues);
  free(s->runners);
  free(s->tasks);
  free(s->edges);
  free(s->unlocks);
  free(s->phase);
  free(s->wait_init);
  pthread_cond_destroy(&s->sleep_cond);
  pthread_mutex_destroy(&s->sleep_mutex);
  memset(s, 0, sizeof *s);
}

void scheduler_reset(struct scheduler *s) {
  s->ntasks = 0;
  s->nedges = 0;
}

int scheduler_addtask(struct scheduler *s, int type, int subtype, int ci, int cj, int flags,
                      double cost, int phase) {
  if (s->ntasks == s->tasks_cap) {
    const int cap = s->tasks_cap ? 2 * s->tasks_cap : 1024;
    struct task *tasks = realloc(s->tasks, (size_t)cap * sizeof *tasks);
    int *ph = realloc(s->phase, (size_t)cap * sizeof *ph);
    if (tasks != NULL) s->tasks = tasks;
    if (ph != NULL) s->phase = ph;
    if (tasks == NULL || ph == NULL) return -1;
    s->tasks_cap = cap;
  }
  const int tid = s->ntasks++;
  struct task *t = &s->tasks[tid];
  memset(t, 0, sizeof *t);
  t->type = type;
  t->subtype = subtype;
  t->ci = ci;
  t->cj = cj;
  t->flags = flags;
  t->cost = cost;
  atomic_init(&t->wait, 0);
  s->phase[tid] = phase;
  return tid;
}

int scheduler_addunlock(struct scheduler *s, int a, int b) {
  if (s->nedges == s->edges_cap) {
    const size_t cap = s->edges_cap ? 2 * s->edges_cap : 4096;
    int *edges = realloc(s->edges, 2 * cap * sizeof *edges);
    if (edges == NULL) return -1;
    s->edges = edges;
    s->edges_cap = cap;
  }
  s->edges[2 * s->nedges] = a;
  s->edges[2 * s->nedges + 1] = b;
  s->nedges++;
  return 0;
}

int scheduler_finalise(struct scheduler *s) {
  const int n = s->ntasks;
  free(s->unlocks);
  free(s->wait_init);
  s->unlocks = malloc((s->nedges > 0 ? s->nedges : 1) * sizeof *s->unlocks);
  s->wait_init = calloc((size_t)(n > 0 ? n : 1), sizeof *s->wait_init);
  if (s->unlocks == NULL || s->wait_init == NULL) return REFSPH_ENOMEM;

  /* CSR by counting sort on the source; edges keep their insertion order. */
  for (int t = 0; t < n; t++) s->tasks[t].nr_unlocks = 0;
  for (size_t e = 0; e < s->nedges; e++) {
    const int a = s->edges[2 * e], b = s->edges[2 * e + 1];
    if (a < 0 || b >= n || a >= b) return REFSPH_EINVAL;
    s->tasks[a].nr_unlocks++;
  }
  int off = 0;
  for (int t = 0; t < n; t++) {
    s->tasks[t].unlock_offset = off;
    off += s->tasks[t].nr_unlocks;
    s->tasks[t].nr_unlocks = 0;
  }
  for (size_t e = 0; e < s->nedges; e++) {
    struct task *ta = &s->tasks[s->edges[2 * e]];
    const int b = s->edges[2 * e + 1];
    s->unlocks[ta->unlock_offset + ta->nr_unlocks++] = b;
    s->tasks[b].wait_full++;
    for (int m = 0; m < 8; m++)
      if (s->phase[s->edges[2 * e]] & m) s->wait_init[b][m]++;
  }

  /* Critical path: weight = cost + heaviest successor (successors have larger ids). */
  for (int t = n - 1; t >= 0; t--) {
    struct task *tk = &s->tasks[t];
    double w = 0.0;
    for (int k = 0; k < tk->nr_unlocks; k++) {
      const double ws = s->tasks[s->unlocks[tk->unlock_offset + k]].weight;
      if (ws > w) w = ws;
    }
    tk->weight = tk->cost + w;
  }

  /* Every queue can hold every task: no allocation while running. */
  if (n > s->queues_cap) {
    for (int q = 0; q < s->nqueues; q++) {
      queue_clean(&s->queues[q]);
      if (queue_init(&s->queues[q], n) != REFSPH_OK) return REFSPH_ENOMEM;
    }
    s->queues_cap = n;
  }
  return REFSPH_OK;
}

/** @brief Put a ready task in a queue: its cell's last queue, or a random one (chaos). */
static void scheduler_enqueue(struct scheduler *s, uint64_t *rng, int tid) {
  const struct task *t = &s->tasks[tid];
  int q;
  if (s->chaos) {
    q = (int)(queue_rand(rng) % (uint64_t)s->nqueues);
  } else {
    q = atomic_load_explicit(&s->cells[t->ci].owner, memory_order_relaxed) % s->nqueues;
  }
  queue_insert(&s->queues[q], tid, t->weight);
}

/**
 * @brief Get a runnable task for runner @p qid (its cells are then locked), or -1 when
 * every task of the run is done. Sleeps while nothing is runnable.
 */
static int scheduler_gettask(struct scheduler *s, int qid) {
  struct scheduler_runner *r = &s->runners[qid];
  uint64_t *chaos_rng = s->chaos ? &r->rng : NULL;
  while (atomic_load_explicit(&s->waiting, memory_order_acquire) > 0) {
    /* Remember the generation first, so a task finishing while we look wakes us. */
    const unsigned gen = atomic_load_explicit(&s->gen, memory_order_seq_cst);
    int tid = queue_gettask(&s->queues[qid], s->tasks, s->cells, 1, chaos_rng);
    int busy = 0;
    /* Steal: random victims first, then every other queue once. */
    for (int k = 0; tid < 0 && k < s->nqueues - 1; k++) {
      const int victim =
          (qid + 1 + (int)(queue_rand(&r->rng) % (uint64_t)(s->nqueues - 1))) % s->nqueues;
      tid = queue_gettask(&s->queues[victim], s->tasks, s->cells, 0, chaos_rng);
      busy |= tid == -2;
    }
    for (int k = 1; tid < 0 && k < s->nqueues; k++) {
      tid = queue_gettask(&s->queues[(qid + k) % s->nqueues], s->tasks, s->cells, 0, chaos_rng);
      busy |= tid == -2;
    }
    if (tid >= 0) return tid;
    /* A queue we could not look into may hold work: look again rather than sleep. */
    if (busy) continue;

    /* Nothing runnable: sleep until some task finishes (gen changes) or all are done.
     * seq_cst on sleepers and gen (here and in scheduler_done) orders the two
     * threads' store-then-load, so either we see the new gen or the finisher sees
     * us sleeping and broadcasts. */
    const double t_sleep = scheduler_clock();
    pthread_mutex_lock(&s->sleep_mutex);
    atomic_fetch_add_explicit(&s->sleepers, 1, memory_order_seq_cst);
    while (atomic_load_explicit(&s->gen, memory_order_seq_cst) == gen &&
           atomic_load_explicit(&s->waiting, memory_order_acquire) > 0)
      pthread_cond_wait(&s->sleep_cond, &s->sleep_mutex);
    atomic_fetch_sub_explicit(&s->sleepers, 1, memory_order_relaxed);
    pthread_mutex_unlock(&s->sleep_mutex);
    r->overhead -= scheduler_clock() - t_sleep;
  }
  return -1;
}

/** @brief Finish task @p tid: unlock its cells, release its successors, wake sleepers. */
static void scheduler_done(struct scheduler *s, int qid, int tid) {
  struct task *t = &s->tasks[tid];
  task_unlock(s->cells, t);
  for (int k = 0; k < t->nr_unlocks; k++) {
    const int u = s->unlocks[t->unlock_offset + k];
    struct task *tu = &s->tasks[u];
    if (tu->skip) continue;
    if (atomic_fetch_sub_explicit(&tu->wait, 1, memory_order_acq_rel) == 1)
      scheduler_enqueue(s, &s->runners[qid].rng, u);
  }
  atomic_fetch_sub_explicit(&s->waiting, 1, memory_order_acq_rel);
  atomic_fetch_add_explicit(&s->gen, 1, memory_order_seq_cst);
  if (atomic_load_explicit(&s->sleepers, memory_order_seq_cst) > 0) {
    pthread_mutex_lock(&s->sleep_mutex);
    pthread_cond_broadcast(&s->sleep_cond);
    pthread_mutex_unlock(&s->sleep_mutex);
  }
}

/** @brief Runner loop (a threadpool mapper over the runner array, one each). */
static void scheduler_runner_mapper(void *chunk, size_t count, void *extra) {
  struct scheduler *s = extra;
  for (size_t c = 0; c < count; c++) {
    const int qid = (int)((struct scheduler_runner *)chunk + c - s->runners);
    struct scheduler_runner *r = &s->runners[qid];
    double t = scheduler_clock();
    while (1) {
      const int tid = scheduler_gettask(s, qid);
      const double tic = scheduler_clock();
      r->overhead += tic - t;
      if (tid < 0) break;
      struct task *tk = &s->tasks[tid];
      s->fn(s->fn_ctx, qid, tk);
      const double toc = scheduler_clock();
      tk->tic = tic - s->t0;
      tk->toc = toc - s->t0;
      tk->thread = qid;
      r->busy += toc - tic;
      r->ntasks++;
      atomic_store_explicit(&s->cells[tk->ci].owner, qid, memory_order_relaxed);
      if (tk->cj >= 0) atomic_store_explicit(&s->cells[tk->cj].owner, qid, memory_order_relaxed);
      scheduler_done(s, qid, tid);
      t = scheduler_clock();
      r->overhead += t - toc;
    }
  }
}

/** Context of the marking mapper. */
struct scheduler_mark_ctx {
  struct scheduler *s; /*!< the scheduler */
  int phases;          /*!< phase mask of the run */
};

/** @brief Mapper over tasks: mark the run's tasks, reset their counters, queue the ready. */
static void scheduler_mark_mapper(void *chunk, size_t count, void *extra) {
  const struct scheduler_mark_ctx *ctx = extra;
  struct scheduler *s = ctx->s;
  struct task *first = chunk;
  int active = 0;
  for (size_t k = 0; k < count; k++) {
    struct task *tk = &first[k];
    const int t = (int)(tk - s->tasks);
    tk->skip = !(s->phase[t] & ctx->phases);
    tk->tic = tk->toc = 0.0;
    tk->thread = -1;
    if (tk->skip) continue;
    const int wait = s->wait_init[t][ctx->phases & 7];
    atomic_store_explicit(&tk->wait, wait, memory_order_relaxed);
    active++;
    if (wait == 0) {
      /* A per-task stream, so the chaos choice does not depend on who marks it. */
      uint64_t rng = s->rng ^ ((uint64_t)(t + 1) * 0x9E3779B97F4A7C15ULL);
      scheduler_enqueue(s, &rng, t);
    }
  }
  atomic_fetch_add_explicit(&s->waiting, active, memory_order_relaxed);
}

/** Context of the marking mappers of scheduler_run_active. */
struct scheduler_active_ctx {
  struct scheduler *s;        /*!< the scheduler */
  int phases;                 /*!< phase mask of the run */
  scheduler_active_fn active; /*!< which tasks have work */
  void *active_ctx;           /*!< its context */
};

/** @brief Mapper over tasks: skip flags of an active run, zero wait counters, count. */
static void scheduler_active_mark_mapper(void *chunk, size_t count, void *extra) {
  const struct scheduler_active_ctx *ctx = extra;
  struct scheduler *s = ctx->s;
  struct task *first = chunk;
  int active = 0;
  for (size_t k = 0; k < count; k++) {
    struct task *tk = &first[k];
    const int t = (int)(tk - s->tasks);
    tk->skip = !(s->phase[t] & ctx->phases) || !ctx->active(ctx->active_ctx, tk);
    tk->tic = tk->toc = 0.0;
    tk->thread = -1;
    atomic_store_explicit(&tk->wait, 0, memory_order_relaxed);
    active += !tk->skip;
  }
  atomic_fetch_add_explicit(&s->waiting, active, memory_order_relaxed);
}

/** @brief Mapper over tasks: each task that runs adds one to its running successors' waits. */
static void scheduler_active_count_mapper(void *chunk, size_t count, void *extra) {
  const struct scheduler_active_ctx *ctx = extra;
  struct scheduler *s = ctx->s;
  const struct task *first = chunk;
  for (size_t k = 0; k < count; k++) {
    const struct task *tk = &first[k];
    if (tk->skip) continue;
    for (int q = 0; q < tk->nr_unlocks; q++) {
      struct task *tu = &s->tasks[s->unlocks[tk->unlock_offset + q]];
      if (!tu->skip) atomic_fetch_add_explicit(&tu->wait, 1, memory_order_relaxed);
    }
  }
}

/** @brief Mapper over tasks: queue the running tasks that wait for nothing. */
static void scheduler_active_queue_mapper(void *chunk, size_t count, void *extra) {
  const struct scheduler_active_ctx *ctx = extra;
  struct scheduler *s = ctx->s;
  struct task *first = chunk;
  for (size_t k = 0; k < count; k++) {
    struct task *tk = &first[k];
    const int t = (int)(tk - s->tasks);
    if (tk->skip || atomic_load_explicit(&tk->wait, memory_order_relaxed) != 0) continue;
    uint64_t rng = s->rng ^ ((uint64_t)(t + 1) * 0x9E3779B97F4A7C15ULL);
    scheduler_enqueue(s, &rng, t);
  }
}

/** @brief Reset the per-run counters and set the run's cells and task body. */
static void scheduler_run_begin(struct scheduler *s, struct cell *cells, scheduler_task_fn fn,
                                void *ctx) {
  s->cells = cells;
  s->fn = fn;
  s->fn_ctx = ctx;
  for (int q = 0; q < s->nqueues; q++) {
    s->runners[q].busy = 0.0;
    s->runners[q].overhead = 0.0;
    s->runners[q].ntasks = 0;
  }
  s->t0 = scheduler_clock();
  atomic_store_explicit(&s->waiting, 0, memory_order_relaxed);
}

void scheduler_run_active(struct scheduler *s, struct threadpool *tp, struct cell *cells,
                          int phases, scheduler_task_fn fn, void *ctx,
                          scheduler_active_fn active, void *active_ctx) {
  scheduler_run_begin(s, cells, fn, ctx);
  struct scheduler_active_ctx mark = {s, phases, active, active_ctx};
  const size_t n = (size_t)s->ntasks;
  /* Each loop ends before the next starts: the skip flags are final when counted, the
   * counts final when read. */
  threadpool_map(tp, scheduler_active_mark_mapper, s->tasks, n, sizeof *s->tasks, 0, &mark);
  threadpool_map(tp, scheduler_active_count_mapper, s->tasks, n, sizeof *s->tasks, 0, &mark);
  threadpool_map(tp, scheduler_active_queue_mapper, s->tasks, n, sizeof *s->tasks, 0, &mark);
  s->setup_time = scheduler_clock() - s->t0;
  if (atomic_load_explicit(&s->waiting, memory_order_relaxed) == 0) return;
  threadpool_map(tp, scheduler_runner_mapper, s->runners, (size_t)s->nqueues,
                 sizeof *s->runners, 1, s);
}

void scheduler_run(struct scheduler *s, struct threadpool *tp, struct cell *cells, int phases,
                   scheduler_task_fn fn, void *ctx) {
  scheduler_run_begin(s, cells, fn, ctx);
  struct scheduler_mark_ctx mark = {s, phases};
  threadpool_map(tp, scheduler_mark_mapper, s->tasks, (size_t)s->ntasks, sizeof *s->tasks, 0,
                 &mark);
  s->setup_time = scheduler_clock() - s->t0;
  if (atomic_load_explicit(&s->waiting, memory_order_relaxed) == 0) return;
  threadpool_map(tp, scheduler_runner_mapper, s->runners, (size_t)s->nqueues,
                 sizeof *s->runners, 1, s);
}
