/**
 * @file threadpool.h
 * @brief A pool of threads for the loops between task phases (how-it-works.md
 * §9), after SWIFT's threadpool: threads wait until released, then
 * take chunks of an array from an atomic counter and call a mapper on each; the
 * calling thread works too.
 */
#ifndef REFSPH_THREADPOOL_H
#define REFSPH_THREADPOOL_H

#include <pthread.h>
#include <stdatomic.h>
#include <stddef.h>

/** Mapper: called on @p count elements starting at @p chunk_start. */
typedef void (*threadpool_map_function)(void *chunk_start, size_t count, void *extra);

/** The pool. */
struct threadpool {
  int num_threads;        /*!< threads including the caller (set before threads start) */
  pthread_t *threads;     /*!< the num_threads − 1 workers */
  int started;            /*!< workers actually created (for a partial shutdown) */
  pthread_mutex_t mutex;  /*!< protects generation, active, shutdown and the job */
  pthread_cond_t wake;    /*!< workers wait here for a new generation or shutdown */
  pthread_cond_t done;    /*!< the caller waits here for active to drop to 0 */
  unsigned long generation; /*!< job counter (under mutex) */
  int active;             /*!< workers still inside the current job (under mutex) */
  int shutdown;           /*!< set once by threadpool_clean (under mutex) */

  /* The current job: written under mutex before generation is bumped. */
  threadpool_map_function fn; /*!< mapper */
  char *data;             /*!< first element */
  size_t n;               /*!< number of elements */
  size_t stride;          /*!< element size in bytes */
  size_t chunk;           /*!< largest chunk (≥ 1) */
  size_t block;           /*!< fixed block size (0: dynamic chunks) */
  void *extra;            /*!< mapper's extra argument */
  _Atomic size_t taken;   /*!< elements handed out so far (atomic) */
};

/**
 * @brief Start a pool of @p num_threads threads (the caller is one of them).
 * @return 0, or an enum refsph_status code (REFSPH_ETHREAD, REFSPH_ENOMEM); on
 * failure the pool is cleaned and may be passed to threadpool_clean again.
 */
int threadpool_init(struct threadpool *tp, int num_threads);

/** @brief Stop and join the workers, free the pool's memory; accepts a zeroed pool. */
void threadpool_clean(struct threadpool *tp);

/**
 * @brief Call @p fn on chunks of @p n elements of @p data (each @p stride bytes).
 *
 * Chunks come from an atomic counter: each grab takes (n − taken)/(2·threads)
 * elements, at least 1 and at most @p chunk (0: n/(7·threads), at least 1). With
 * one thread, or n small, fn is called once on everything. Returns when all
 * chunks are done.
 */
void threadpool_map(struct threadpool *tp, threadpool_map_function fn, void *data, size_t n,
                    size_t stride, size_t chunk, void *extra);

/**
 * @brief Like threadpool_map, but every call gets exactly one fixed block of
 * @p block elements (the last may be shorter): block b covers [b·block, (b+1)·block).
 * The partition does not depend on the thread count, so per-block partial results
 * merged in block order are thread-count independent.
 */
void threadpool_map_blocks(struct threadpool *tp, threadpool_map_function fn, void *data,
                           size_t n, size_t stride, size_t block, void *extra);

#endif /* REFSPH_THREADPOOL_H */
