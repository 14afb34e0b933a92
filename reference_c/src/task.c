/**
 * @file task.c
 * @brief Task type names and task locks.
 */
#include "task.h"

#include "cell.h"

const char *const task_type_names[task_type_count] = {
    [task_type_none] = "none",   [task_type_self] = "self",     [task_type_pair] = "pair",
    [task_type_ghost] = "ghost", [task_type_gather] = "gather",
};

const char *const task_subtype_names[task_subtype_count] = {
    [task_subtype_none] = "none",
    [task_subtype_density] = "density",
    [task_subtype_force] = "force",
    [task_subtype_limiter] = "limiter",
};

int task_lock(struct cell *cells, const struct task *t) {
  int a = (t->flags & task_flag_lock_ci) ? t->ci : -1;
  int b = (t->flags & task_flag_lock_cj) ? t->cj : -1;
  /* A global order (cell index) avoids two tasks each holding what the other wants. */
  if (a >= 0 && b >= 0 && b < a) {
    const int tmp = a;
    a = b;
    b = tmp;
  }
  if (a < 0) {
    a = b;
    b = -1;
  }
  if (a < 0) return 0;
  if (cell_locktree(cells, a) != 0) return 1;
  if (b >= 0 && cell_locktree(cells, b) != 0) {
    cell_unlocktree(cells, a);
    return 1;
  }
  return 0;
}

void task_unlock(struct cell *cells, const struct task *t) {
  if (t->flags & task_flag_lock_ci) cell_unlocktree(cells, t->ci);
  if (t->flags & task_flag_lock_cj) cell_unlocktree(cells, t->cj);
}
