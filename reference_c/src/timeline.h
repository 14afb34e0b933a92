/**
 * @file timeline.h
 * @brief The integer time line of individual time steps (docs/timebins.md §1;
 * SWIFT's timeline.h): ticks are exact 64-bit integers, a run covers
 * TIMELINE_MAX_TICKS of them, and a particle in bin b >= 1 takes steps of
 * bin_step(b) = 2^(b+1) ticks, aligned on multiples of its step. Bin 0 means "no
 * step yet" (start-up only).
 *
 * The names are those of the oracle's jaxsph/oracle/timeline.py (same arithmetic).
 */
#ifndef REFSPH_TIMELINE_H
#define REFSPH_TIMELINE_H

#include <stdint.h>

/** Largest time bin (SWIFT's num_time_bins). */
#define TIMELINE_MAX_BIN 56
/** Ticks of the whole run, N_T = 2^(TIMELINE_MAX_BIN + 1); t_end is tick N_T. */
#define TIMELINE_MAX_TICKS ((int64_t)1 << (TIMELINE_MAX_BIN + 1))
/** "No bin": larger than every bin (min_ngb with no neighbour, no wake-up). */
#define TIMELINE_NO_BIN (TIMELINE_MAX_BIN + 1)

/** @brief Step of bin @p b in ticks: 2^(b+1) for b >= 1, 0 for bin 0. */
static inline int64_t bin_step(int b) { return b >= 1 ? (int64_t)1 << (b + 1) : 0; }

/** @brief The bin whose step is the largest power of two <= @p m (m >= 1): floor(log2 m) - 1. */
static inline int bin_of_step(int64_t m) { return 63 - __builtin_clzll((unsigned long long)m) - 1; }

/**
 * @brief Largest bin active at tick @p n: TIMELINE_MAX_BIN at n = 0, otherwise the index
 * of the lowest set bit of n minus 1, so that bin_step(b) divides n iff b <= it.
 */
static inline int max_active_bin(int64_t n) {
  return n == 0 ? TIMELINE_MAX_BIN : __builtin_ctzll((unsigned long long)n) - 1;
}

/** @brief Start of the step of bin @p b (>= 1) that contains tick @p n, or ends at it. */
static inline int64_t step_begin(int64_t n, int b) {
  const int64_t d = bin_step(b);
  return d * ((n - 1) / d - ((n - 1) % d < 0));
}

/** @brief End of the step of bin @p b (>= 1) that contains tick @p n: n itself if aligned. */
static inline int64_t step_end(int64_t n, int b) {
  const int64_t d = bin_step(b);
  return n % d == 0 ? n : d * (n / d) + d;
}

/**
 * @brief The first tick after @p n that ends a step of bin @p b (the particle's next
 * end after a step at n); n itself for bin 0 (no step).
 */
static inline int64_t next_end(int64_t n, int b) {
  const int64_t d = bin_step(b);
  return d == 0 ? n : d * (n / d) + d;
}

/** @brief Whether a particle in bin @p b is active at tick @p n. */
static inline int timeline_active(int b, int64_t n) { return b <= max_active_bin(n); }

#endif /* REFSPH_TIMELINE_H */
