/**
 * @file queue.h
 * @brief A task queue: a binary max-heap on task weight under a mutex (QuickSched).
 * queue_gettask scans the heap in array order and takes the first task whose cells it
 * can lock, so the heaviest runnable task comes out first.
 */
#ifndef REFSPH_QUEUE_H
#define REFSPH_QUEUE_H

#include <pthread.h>
#include <stdatomic.h>
#include <stdint.h>

struct task;
struct cell;

/** One heap entry (weight copied from the task). */
struct queue_entry {
  int tid;       /*!< task index */
  double weight; /*!< its weight */
};

/** A queue. */
struct queue {
  pthread_mutex_t lock;       /*!< protects heap and count */
  struct queue_entry *heap;   /*!< max-heap on weight (under lock) */
  int count;                  /*!< entries (under lock) */
  int cap;                    /*!< allocated entries (set before threads run) */
  _Atomic int size;           /*!< copy of count for lock-free peeking (atomic, a hint) */
};

/** @brief Initialise @p q for up to @p cap entries. @return 0 or REFSPH_ENOMEM. */
int queue_init(struct queue *q, int cap);

/** @brief Free a queue; accepts a zeroed one. */
void queue_clean(struct queue *q);

/** @brief Insert task @p tid with weight @p weight (takes the lock). */
void queue_insert(struct queue *q, int tid, double weight);

/**
 * @brief Take the first task in heap order whose cells can be locked (they are then
 * locked for the caller).
 * @param q the queue
 * @param tasks the task array
 * @param cells the cell array (for locking)
 * @param blocking 0: give up if the queue lock is busy (stealing)
 * @param rng if non-NULL, start the scan at a random entry (chaos mode)
 * @return task index, -1 if none is runnable, -2 if the queue lock was busy (non-blocking)
 */
int queue_gettask(struct queue *q, struct task *tasks, struct cell *cells, int blocking,
                  uint64_t *rng);

/** @brief xorshift64* step: next pseudo-random number of the stream @p state. */
static inline uint64_t queue_rand(uint64_t *state) {
  uint64_t x = *state;
  x ^= x >> 12;
  x ^= x << 25;
  x ^= x >> 27;
  *state = x;
  return x * 0x2545F4914F6CDD1DULL;
}

#endif /* REFSPH_QUEUE_H */
