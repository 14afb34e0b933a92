/**
 * @file test_queue.c
 * @brief The queue's heap order, skipping of locked tasks, and the hierarchical cell
 * locks (lock + hold): a locked cell excludes its ancestors and descendants but not
 * its siblings; a stress test that no two related cells are ever held at once.
 */
#include <pthread.h>
#include <stdlib.h>
#include <string.h>

#include "cell.h"
#include "queue.h"
#include "task.h"
#include "test_util.h"

/** A small tree: 0 → {1, 2}, 1 → {3, 4}, 2 → {5, 6}; 7 a separate root. */
#define NCELLS 8
static struct cell cells[NCELLS];

/** @brief Build the tree. */
static void make_tree(void) {
  memset(cells, 0, sizeof cells);
  const int parent[NCELLS] = {-1, 0, 0, 1, 1, 2, 2, -1};
  for (int c = 0; c < NCELLS; c++) {
    cells[c].parent = parent[c];
    atomic_init(&cells[c].lock, 0);
    atomic_init(&cells[c].hold, 0);
    atomic_init(&cells[c].owner, 0);
  }
}

/** Stress-test state: which cells are held now. */
static _Atomic int held[NCELLS];
static _Atomic int violations;

/** @brief Lock random cells, check nothing related is held, unlock. */
static void *stress(void *arg) {
  uint64_t rng = (uint64_t)(size_t)arg * 7919 + 1;
  for (int it = 0; it < 20000; it++) {
    const int c = (int)(test_rand(&rng) * NCELLS);
    if (cell_locktree(cells, c) != 0) continue;
    for (int d = 0; d < NCELLS; d++)
      if (atomic_load(&held[d]) && cell_related(cells, c, d)) atomic_fetch_add(&violations, 1);
    atomic_store(&held[c], 1);
    for (volatile int spin = 0; spin < 20; spin++) {
    }
    atomic_store(&held[c], 0);
    cell_unlocktree(cells, c);
  }
  return NULL;
}

int main(void) {
  /* Heap order: tasks come out heaviest first. */
  enum { N = 200 };
  struct task tasks[N];
  memset(tasks, 0, sizeof tasks);
  struct queue q;
  CHECK(queue_init(&q, N) == 0, "queue_init");
  uint64_t rng = 42;
  for (int t = 0; t < N; t++) {
    tasks[t].weight = test_rand(&rng);
    tasks[t].ci = -1;
    queue_insert(&q, t, tasks[t].weight);
  }
  make_tree();
  double last = 2.0;
  for (int t = 0; t < N; t++) {
    const int tid = queue_gettask(&q, tasks, cells, 1, NULL);
    CHECK(tid >= 0 && tasks[tid].weight <= last, "heap order broken at %d", t);
    if (tid >= 0) last = tasks[tid].weight;
  }
  CHECK(queue_gettask(&q, tasks, cells, 1, NULL) == -1, "empty queue returned a task");

  /* Hierarchical locks. */
  CHECK(cell_locktree(cells, 3) == 0, "lock leaf 3");
  CHECK(cell_locktree(cells, 1) != 0, "parent 1 of a locked cell was locked");
  CHECK(cell_locktree(cells, 0) != 0, "root 0 of a locked cell was locked");
  CHECK(cell_locktree(cells, 3) != 0, "a locked cell was locked twice");
  CHECK(cell_locktree(cells, 4) == 0, "sibling 4 of a locked cell could not be locked");
  CHECK(cell_locktree(cells, 2) == 0, "cousin subtree 2 could not be locked");
  CHECK(cell_locktree(cells, 5) != 0, "child 5 of locked 2 was locked");
  cell_unlocktree(cells, 2);
  cell_unlocktree(cells, 3);
  cell_unlocktree(cells, 4);
  for (int c = 0; c < NCELLS; c++)
    CHECK(atomic_load(&cells[c].hold) == 0 && atomic_load(&cells[c].lock) == 0,
          "cell %d not released", c);
  CHECK(cell_locktree(cells, 0) == 0, "root after release");
  CHECK(cell_locktree(cells, 6) != 0, "descendant 6 of locked root was locked");
  CHECK(cell_locktree(cells, 7) == 0, "separate root 7 could not be locked");
  cell_unlocktree(cells, 0);
  cell_unlocktree(cells, 7);

  /* Task locks roll back; the queue skips a task it cannot lock. */
  struct task pair = {0};
  pair.ci = 4;
  pair.cj = 1;
  pair.flags = task_flag_lock_ci | task_flag_lock_cj;
  CHECK(cell_locktree(cells, 3) == 0, "lock 3");
  CHECK(task_lock(cells, &pair) != 0, "pair (4, 1) locked although 1's child 3 is locked");
  CHECK(atomic_load(&cells[4].lock) == 0, "failed pair lock left cell 4 locked");
  struct task two[2];
  memset(two, 0, sizeof two);
  two[0].ci = 1;
  two[0].cj = -1;
  two[0].flags = task_flag_lock_ci;
  two[0].weight = 10;
  two[1].ci = 5;
  two[1].cj = -1;
  two[1].flags = task_flag_lock_ci;
  two[1].weight = 1;
  queue_insert(&q, 0, 10);
  queue_insert(&q, 1, 1);
  CHECK(queue_gettask(&q, two, cells, 1, NULL) == 1, "queue did not skip the blocked task");
  cell_unlocktree(cells, 5);
  cell_unlocktree(cells, 3);
  CHECK(queue_gettask(&q, two, cells, 1, NULL) == 0, "unblocked task not returned");
  cell_unlocktree(cells, 1);
  queue_clean(&q);

  /* Stress: 4 threads locking random cells of the tree. */
  for (int c = 0; c < NCELLS; c++) atomic_init(&held[c], 0);
  atomic_init(&violations, 0);
  pthread_t th[4];
  for (int i = 0; i < 4; i++) pthread_create(&th[i], NULL, stress, (void *)(size_t)(i + 1));
  for (int i = 0; i < 4; i++) pthread_join(th[i], NULL);
  CHECK(atomic_load(&violations) == 0, "%d times two related cells were held at once",
        atomic_load(&violations));
  for (int c = 0; c < NCELLS; c++)
    CHECK(atomic_load(&cells[c].hold) == 0 && atomic_load(&cells[c].lock) == 0,
          "cell %d not released after stress", c);
  return test_finish("test_queue");
}
