/**
 * @file task.h
 * @brief Tasks: a unit of work on one or two cells, with a wait counter, the list of
 * tasks it unlocks, and the cells it locks (how-it-works.md §6).
 */
#ifndef REFSPH_TASK_H
#define REFSPH_TASK_H

#include <stdatomic.h>

struct cell;

/** Task types (names: task_type_names). */
enum task_type {
  task_type_none = 0, /*!< unused slot */
  task_type_self,     /*!< one cell with itself (symmetric mode) */
  task_type_pair,     /*!< two neighbouring cells (symmetric mode) */
  task_type_ghost,    /*!< the h solve and prepare force of one cell */
  task_type_gather,   /*!< one cell's sums over all its neighbours (deterministic mode; the limiter in both) */
  task_type_count     /*!< number of types */
};

/** Task subtypes: the loop a self/pair/gather task belongs to. */
enum task_subtype {
  task_subtype_none = 0, /*!< ghost */
  task_subtype_density,  /*!< loop 1 */
  task_subtype_force,    /*!< loop 2 */
  task_subtype_limiter,  /*!< time-step limiter (bins): wake-ups of a cell's particles */
  task_subtype_count     /*!< number of subtypes */
};

/** Task flags: which of its cells a task locks. */
enum task_flags {
  task_flag_lock_ci = 1, /*!< lock ci while running */
  task_flag_lock_cj = 2, /*!< lock cj while running */
};

/** One task. Set when the graph is built unless noted. */
struct task {
  int type;            /*!< enum task_type */
  int subtype;         /*!< enum task_subtype */
  int ci, cj;          /*!< cells (cj = -1 for one-cell tasks) */
  int flags;           /*!< enum task_flags */
  int unlock_offset;   /*!< first successor in scheduler.unlocks */
  int nr_unlocks;      /*!< number of successors */
  int wait_full;       /*!< number of predecessors */
  _Atomic int wait;    /*!< unresolved predecessors in this run (atomic) */
  int skip;            /*!< not part of this run (set by scheduler_start before threads run) */
  double cost;         /*!< estimated cost */
  double weight;       /*!< cost plus the heaviest successor's weight (critical path) */
  double tic, toc;     /*!< start and end of its last run, s since the run began (its runner) */
  int thread;          /*!< runner that ran it last (its runner) */
};

/** Printable task type names, one designated initialiser per type. */
extern const char *const task_type_names[task_type_count];
/** Printable subtype names. */
extern const char *const task_subtype_names[task_subtype_count];

/**
 * @brief Try to lock the cells of @p t (in index order; rolls back on failure).
 * @return 0 on success, 1 if a cell is busy
 */
int task_lock(struct cell *cells, const struct task *t);

/** @brief Release the cells locked by task_lock. */
void task_unlock(struct cell *cells, const struct task *t);

#endif /* REFSPH_TASK_H */
