/**
 * @file queue.c
 * @brief Heap operations of the task queue.
 */
#include "queue.h"

#include <stdlib.h>
#include <string.h>

#include "refsph.h"
#include "task.h"

int queue_init(struct queue *q, int cap) {
  memset(q, 0, sizeof *q);
  q->heap = malloc((size_t)(cap > 0 ? cap : 1) * sizeof *q->heap);
  if (q->heap == NULL) return REFSPH_ENOMEM;
  q->cap = cap;
  pthread_mutex_init(&q->lock, NULL);
  atomic_init(&q->size, 0);
  return REFSPH_OK;
}

void queue_clean(struct queue *q) {
  if (q == NULL || q->heap == NULL) return;
  free(q->heap);
  pthread_mutex_destroy(&q->lock);
  memset(q, 0, sizeof *q);
}

/** @brief Move entry @p k up while it outweighs its parent. */
static void queue_sift_up(struct queue *q, int k) {
  struct queue_entry e = q->heap[k];
  while (k > 0) {
    const int parent = (k - 1) / 2;
    if (q->heap[parent].weight >= e.weight) break;
    q->heap[k] = q->heap[parent];
    k = parent;
  }
  q->heap[k] = e;
}

/** @brief Move entry @p k down while a child outweighs it. */
static void queue_sift_down(struct queue *q, int k) {
  struct queue_entry e = q->heap[k];
  while (1) {
    int child = 2 * k + 1;
    if (child >= q->count) break;
    if (child + 1 < q->count && q->heap[child + 1].weight > q->heap[child].weight) child++;
    if (q->heap[child].weight <= e.weight) break;
    q->heap[k] = q->heap[child];
    k = child;
  }
  q->heap[k] = e;
}

void queue_insert(struct queue *q, int tid, double weight) {
  pthread_mutex_lock(&q->lock);
  const int k = q->count++;
  q->heap[k].tid = tid;
  q->heap[k].weight = weight;
  queue_sift_up(q, k);
  atomic_store_explicit(&q->size, q->count, memory_order_relaxed);
  pthread_mutex_unlock(&q->lock);
}

int queue_gettask(struct queue *q, struct task *tasks, struct cell *cells, int blocking,
                  uint64_t *rng) {
  if (atomic_load_explicit(&q->size, memory_order_relaxed) == 0) return -1;
  if (blocking) {
    pthread_mutex_lock(&q->lock);
  } else if (pthread_mutex_trylock(&q->lock) != 0) {
    return -2;
  }
  int found = -1;
  const int n = q->count;
  const int first = (rng != NULL && n > 0) ? (int)(queue_rand(rng) % (uint64_t)n) : 0;
  for (int s = 0; s < n; s++) {
    const int k = (first + s) % n;
    if (task_lock(cells, &tasks[q->heap[k].tid]) == 0) {
      found = k;
      break;
    }
  }
  int tid = -1;
  if (found >= 0) {
    tid = q->heap[found].tid;
    /* Fill the hole with the last entry and restore the heap around it. */
    q->count--;
    if (found < q->count) {
      q->heap[found] = q->heap[q->count];
      if (found > 0 && q->heap[(found - 1) / 2].weight < q->heap[found].weight)
        queue_sift_up(q, found);
      else
        queue_sift_down(q, found);
    }
    atomic_store_explicit(&q->size, q->count, memory_order_relaxed);
  }
  pthread_mutex_unlock(&q->lock);
  return tid;
}
