/**
 * @file threadpool.c
 * @brief The threadpool: workers sleep on a condition variable until the caller
 * bumps the job generation, then all threads (the caller too) take chunks from an
 * atomic counter until the array is used up; the caller waits for the workers to
 * report back before returning.
 *
 * Shutdown: threadpool_clean sets `shutdown` under the mutex and wakes everyone;
 * a worker checks it whenever it wakes and leaves its loop, and the caller joins
 * every worker that was started.
 */
#include "threadpool.h"

#include <stdlib.h>
#include <string.h>

#include "refsph.h"

/** @brief Take chunks of the current job until none are left. */
static void threadpool_chomp(struct threadpool *tp) {
  const size_t n = tp->n;
  const size_t two_t = 2 * (size_t)tp->num_threads;
  while (1) {
    size_t size;
    if (tp->block > 0) {
      size = tp->block;
    } else {
      const size_t taken = atomic_load_explicit(&tp->taken, memory_order_relaxed);
      size = taken < n ? (n - taken) / two_t : 1;
      if (size > tp->chunk) size = tp->chunk;
      if (size < 1) size = 1;
    }
    const size_t start = atomic_fetch_add_explicit(&tp->taken, size, memory_order_relaxed);
    if (start >= n) break;
    if (start + size > n) size = n - start;
    tp->fn(tp->data + start * tp->stride, size, tp->extra);
  }
}

/** @brief Worker thread body: wait for a job, chomp, report, repeat until shutdown. */
static void *threadpool_runner(void *arg) {
  struct threadpool *tp = arg;
  unsigned long seen = 0;
  pthread_mutex_lock(&tp->mutex);
  while (1) {
    while (tp->generation == seen && !tp->shutdown) pthread_cond_wait(&tp->wake, &tp->mutex);
    if (tp->shutdown) break;
    seen = tp->generation;
    pthread_mutex_unlock(&tp->mutex);
    threadpool_chomp(tp);
    pthread_mutex_lock(&tp->mutex);
    if (--tp->active == 0) pthread_cond_signal(&tp->done);
  }
  pthread_mutex_unlock(&tp->mutex);
  return NULL;
}

int threadpool_init(struct threadpool *tp, int num_threads) {
  memset(tp, 0, sizeof *tp);
  if (num_threads < 1) return REFSPH_EINVAL;
  tp->num_threads = num_threads;
  pthread_mutex_init(&tp->mutex, NULL);
  pthread_cond_init(&tp->wake, NULL);
  pthread_cond_init(&tp->done, NULL);
  atomic_init(&tp->taken, 0);
  if (num_threads == 1) return REFSPH_OK;
  tp->threads = calloc((size_t)num_threads - 1, sizeof *tp->threads);
  if (tp->threads == NULL) goto fail_nomem;
  for (int i = 0; i < num_threads - 1; i++) {
    if (pthread_create(&tp->threads[i], NULL, threadpool_runner, tp) != 0) goto fail_thread;
    tp->started++;
  }
  return REFSPH_OK;

fail_thread:
  threadpool_clean(tp);
  return REFSPH_ETHREAD;
fail_nomem:
  threadpool_clean(tp);
  return REFSPH_ENOMEM;
}

void threadpool_clean(struct threadpool *tp) {
  if (tp == NULL || tp->num_threads == 0) return;
  pthread_mutex_lock(&tp->mutex);
  tp->shutdown = 1;
  pthread_cond_broadcast(&tp->wake);
  pthread_mutex_unlock(&tp->mutex);
  for (int i = 0; i < tp->started; i++) pthread_join(tp->threads[i], NULL);
  free(tp->threads);
  pthread_cond_destroy(&tp->done);
  pthread_cond_destroy(&tp->wake);
  pthread_mutex_destroy(&tp->mutex);
  memset(tp, 0, sizeof *tp);
}

/** @brief Publish a job, work on it, and wait until every worker is done with it. */
static void threadpool_run(struct threadpool *tp, threadpool_map_function fn, void *data,
                           size_t n, size_t stride, size_t chunk, size_t block,
                           void *extra) {
  pthread_mutex_lock(&tp->mutex);
  tp->fn = fn;
  tp->data = data;
  tp->n = n;
  tp->stride = stride;
  tp->chunk = chunk;
  tp->block = block;
  tp->extra = extra;
  atomic_store_explicit(&tp->taken, 0, memory_order_relaxed);
  tp->active = tp->num_threads - 1;
  tp->generation++;
  pthread_cond_broadcast(&tp->wake);
  pthread_mutex_unlock(&tp->mutex);

  threadpool_chomp(tp);

  pthread_mutex_lock(&tp->mutex);
  while (tp->active > 0) pthread_cond_wait(&tp->done, &tp->mutex);
  pthread_mutex_unlock(&tp->mutex);
}

void threadpool_map(struct threadpool *tp, threadpool_map_function fn, void *data, size_t n,
                    size_t stride, size_t chunk, void *extra) {
  if (n == 0) return;
  /* Single-thread fast path: one call on the whole array. */
  if (tp->num_threads == 1) {
    fn(data, n, extra);
    return;
  }
  if (chunk == 0) {
    chunk = n / (7 * (size_t)tp->num_threads);
    if (chunk < 1) chunk = 1;
  }
  threadpool_run(tp, fn, data, n, stride, chunk, 0, extra);
}

void threadpool_map_blocks(struct threadpool *tp, threadpool_map_function fn, void *data,
                           size_t n, size_t stride, size_t block, void *extra) {
  if (n == 0) return;
  if (block < 1) block = 1;
  if (tp->num_threads == 1) {
    for (size_t s = 0; s < n; s += block)
      fn((char *)data + s * stride, s + block > n ? n - s : block, extra);
    return;
  }
  threadpool_run(tp, fn, data, n, stride, block, block, extra);
}
