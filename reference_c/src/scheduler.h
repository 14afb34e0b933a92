/**
 * @file scheduler.h
 * @brief The task scheduler (QuickSched semantics, how-it-works.md §7): tasks with
 * atomic wait counters and unlock lists, conflicts as hierarchical cell locks taken
 * with try-lock, one weight-ordered queue per thread, work stealing, sleeping on a
 * condition variable when nothing is runnable.
 *
 * The graph is built once per rebuild (scheduler_addtask, scheduler_addunlock,
 * scheduler_finalise); each run only resets the wait counters of the tasks in the
 * phases it runs.
 */
#ifndef REFSPH_SCHEDULER_H
#define REFSPH_SCHEDULER_H

#include <pthread.h>
#include <stdatomic.h>
#include <stddef.h>
#include <stdint.h>

#include "queue.h"
#include "task.h"

struct cell;
struct threadpool;

/** Runs one task on runner @p runner. */
typedef void (*scheduler_task_fn)(void *ctx, int runner, struct task *t);

/** Whether task @p t has work in this run (scheduler_run_active; read-only, any thread). */
typedef int (*scheduler_active_fn)(void *ctx, const struct task *t);

/** Per-runner state and counters (each written only by its runner during a run). */
struct scheduler_runner {
  uint64_t rng;      /*!< random stream (stealing; chaos choices) */
  double busy;       /*!< time in tasks, s (this run) */
  double overhead;   /*!< time getting tasks and finishing them, not sleeping, s */
  int ntasks;        /*!< tasks run */
  char pad[64];      /*!< keep runners on separate cache lines */
};

/** The scheduler. */
struct scheduler {
  struct task *tasks;      /*!< the graph's tasks (set before threads run) */
  int ntasks;              /*!< number of tasks */
  int tasks_cap;           /*!< allocated tasks */
  int *edges;              /*!< (from, to) pairs while building */
  size_t nedges;           /*!< number of pairs */
  size_t edges_cap;        /*!< allocated pairs */
  int *unlocks;            /*!< successors of every task, contiguous per task (CSR) */
  int *phase;              /*!< phase bit of every task */
  int (*wait_init)[8];     /*!< predecessors of each task inside phase masks 0..7 */
  struct queue *queues;    /*!< one per runner */
  int nqueues;             /*!< runners */
  int queues_cap;          /*!< capacity of each queue */
  struct scheduler_runner *runners; /*!< per-runner state */
  int chaos;               /*!< random task choice, queues and stealing */
  uint64_t rng;            /*!< the caller's random stream (initial enqueue) */

  _Atomic int waiting;     /*!< tasks of this run not yet done (atomic) */
  _Atomic unsigned gen;    /*!< bumped whenever a task finishes (atomic) */
  _Atomic int sleepers;    /*!< runners waiting on sleep_cond (atomic) */
  pthread_mutex_t sleep_mutex; /*!< guards sleeping on sleep_cond */
  pthread_cond_t sleep_cond;   /*!< runners with nothing to do wait here */

  /* The current run (set before threads start). */
  struct cell *cells;      /*!< cells (locks, owners) */
  scheduler_task_fn fn;    /*!< task body */
  void *fn_ctx;            /*!< its context */
  double t0;               /*!< start of the run, s (monotonic clock) */
  double setup_time;       /*!< time spent marking and queueing before the runners, s */
};

/** @brief Monotonic clock in seconds. */
double scheduler_clock(void);

/**
 * @brief Initialise @p s for @p nqueues runners.
 * @param chaos nonzero: random ready-task choice, queue choice and stealing
 * @param seed seed of the random streams
 * @return 0 or REFSPH_ENOMEM
 */
int scheduler_init(struct scheduler *s, int nqueues, int chaos, uint64_t seed);

/** @brief Free everything; accepts a zeroed or half-built scheduler. */
void scheduler_clean(struct scheduler *s);

/** @brief Drop all tasks and edges (before building a new graph). */
void scheduler_reset(struct scheduler *s);

/**
 * @brief Add a task.
 * @param phase phase bit (1 or 2) the task belongs to (see scheduler_run)
 * @return the task index, or -1 if memory ran out
 */
int scheduler_addtask(struct scheduler *s, int type, int subtype, int ci, int cj, int flags,
                      double cost, int phase);

/**
 * @brief Make task @p b wait for task @p a (a < b: tasks are added in dependency order).
 * @return 0, or -1 if memory ran out
 */
int scheduler_addunlock(struct scheduler *s, int a, int b);

/**
 * @brief Build the unlock lists, wait counters and critical-path weights and size the
 * queues. Edges must go from lower to higher task index (checked).
 * @return 0, REFSPH_ENOMEM, or REFSPH_EINVAL for an edge that breaks the order
 */
int scheduler_finalise(struct scheduler *s);

/**
 * @brief Run every task whose phase bit is in @p phases, on the threadpool's threads,
 * and wait for the end. Dependencies on tasks outside the run are ignored. Marking
 * the run's tasks (skip flags, wait counters, queueing the ready ones) is itself a
 * threadpool loop.
 * @param s scheduler
 * @param tp threadpool (its threads are the runners; must match nqueues)
 * @param cells cell array for locks and owners
 * @param phases mask of phase bits
 * @param fn task body
 * @param ctx its context
 */
void scheduler_run(struct scheduler *s, struct threadpool *tp, struct cell *cells, int phases,
                   scheduler_task_fn fn, void *ctx);

/**
 * @brief scheduler_run restricted to the tasks of @p phases for which @p active says
 * yes; the others are skipped (not run, not recorded). A task then waits only for its
 * predecessors that run: the wait counters are counted afresh from the unlock lists
 * (three threadpool loops: mark, count, queue).
 * @param active predicate on a task, with its context @p active_ctx
 */
void scheduler_run_active(struct scheduler *s, struct threadpool *tp, struct cell *cells,
                          int phases, scheduler_task_fn fn, void *ctx,
                          scheduler_active_fn active, void *active_ctx);

#endif /* REFSPH_SCHEDULER_H */
