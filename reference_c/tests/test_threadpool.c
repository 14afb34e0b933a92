/**
 * @file test_threadpool.c
 * @brief threadpool_map visits every element exactly once, for N ∈ {0, 1, T−1, large},
 * several chunk sizes and T ∈ {1, 2, 3, 8}; fixed blocks are aligned and complete.
 */
#include <stdatomic.h>
#include <stdlib.h>

#include "test_util.h"
#include "threadpool.h"

/** What the mappers see. */
struct ctx {
  _Atomic int *visits; /*!< visits per element */
  int *base;           /*!< the mapped array */
  size_t block;        /*!< block size (blocks test) */
  size_t n;            /*!< elements */
  _Atomic int bad;     /*!< misaligned or wrong-sized blocks */
};

/** @brief Count a visit of every element of the chunk. */
static void visit_mapper(void *chunk, size_t count, void *extra) {
  struct ctx *c = extra;
  const int *first = chunk;
  for (size_t i = 0; i < count; i++)
    atomic_fetch_add_explicit(&c->visits[first - c->base + (long)i], 1, memory_order_relaxed);
}

/** @brief Count visits and check that the chunk is one whole fixed block. */
static void block_mapper(void *chunk, size_t count, void *extra) {
  struct ctx *c = extra;
  const size_t start = (size_t)((const int *)chunk - c->base);
  const size_t want = start + c->block > c->n ? c->n - start : c->block;
  if (start % c->block != 0 || count != want) atomic_fetch_add(&c->bad, 1);
  visit_mapper(chunk, count, extra);
}

int main(void) {
  const int threads[] = {1, 2, 3, 8};
  const size_t chunks[] = {0, 1, 7, 1000};
  for (int ti = 0; ti < 4; ti++) {
    const int T = threads[ti];
    struct threadpool tp;
    CHECK(threadpool_init(&tp, T) == 0, "threadpool_init(%d) failed", T);
    const size_t sizes[] = {0, 1, (size_t)(T - 1), 100003};
    for (int si = 0; si < 4; si++) {
      const size_t n = sizes[si];
      int *data = calloc(n + 1, sizeof *data);
      struct ctx c;
      c.visits = calloc(n + 1, sizeof *c.visits);
      c.base = data;
      c.n = n;
      atomic_init(&c.bad, 0);
      for (int ci = 0; ci < 4; ci++) {
        for (size_t i = 0; i < n; i++) atomic_store(&c.visits[i], 0);
        threadpool_map(&tp, visit_mapper, data, n, sizeof *data, chunks[ci], &c);
        size_t wrong = 0;
        for (size_t i = 0; i < n; i++) wrong += atomic_load(&c.visits[i]) != 1;
        CHECK(wrong == 0, "map T=%d N=%zu chunk=%zu: %zu elements not visited exactly once", T,
              n, chunks[ci], wrong);
        /* Fixed blocks. */
        for (size_t i = 0; i < n; i++) atomic_store(&c.visits[i], 0);
        c.block = chunks[ci] ? chunks[ci] : 4096;
        threadpool_map_blocks(&tp, block_mapper, data, n, sizeof *data, c.block, &c);
        wrong = 0;
        for (size_t i = 0; i < n; i++) wrong += atomic_load(&c.visits[i]) != 1;
        CHECK(wrong == 0 && atomic_load(&c.bad) == 0,
              "blocks T=%d N=%zu block=%zu: %zu elements wrong, %d bad blocks", T, n, c.block,
              wrong, atomic_load(&c.bad));
      }
      free(c.visits);
      free(data);
    }
    /* Many small maps back to back (the release/collect handshake). */
    int small[5] = {0};
    _Atomic int sv[5];
    struct ctx c = {sv, small, 1, 5, 0};
    for (int i = 0; i < 5; i++) atomic_init(&sv[i], 0);
    for (int rep = 0; rep < 500; rep++) threadpool_map(&tp, visit_mapper, small, 5, sizeof(int), 1, &c);
    for (int i = 0; i < 5; i++)
      CHECK(atomic_load(&sv[i]) == 500, "T=%d: element %d visited %d times in 500 maps", T, i,
            atomic_load(&sv[i]));
    threadpool_clean(&tp);
    threadpool_clean(&tp); /* twice is harmless */
  }
  struct threadpool bad;
  CHECK(threadpool_init(&bad, 0) != 0, "threadpool_init(0) accepted");
  threadpool_clean(&bad);
  return test_finish("test_threadpool");
}
