/**
 * @file test_util.h
 * @brief Helpers of the C tests: failure reporting, particle sets (lattice, perturbed
 * lattice, clustered), engines built from them, field comparisons.
 */
#ifndef REFSPH_TEST_UTIL_H
#define REFSPH_TEST_UTIL_H

#include <stddef.h>
#include <stdint.h>
#include <stdio.h>

#include "refsph.h"

/**
 * 1 in the ThreadSanitizer build (CMake defines REFSPH_TEST_TSAN there), else 0.
 * Under TSan the engine runs about 30x slower than at -O3, and the suite's longest
 * tests take minutes; there they run fewer repetitions of the same code paths (fewer
 * steps, fewer thread-count/chaos combinations, one mode per far-h factor). TSan
 * reports a race from one execution of the two accesses with no happens-before
 * between them, so every path still runs with several workers at least once. The
 * other builds run the full tests.
 */
#ifdef REFSPH_TEST_TSAN
#define TEST_UNDER_TSAN 1
#else
#define TEST_UNDER_TSAN 0
#endif

/** Number of failed checks so far. */
extern int test_failures;

/** Record a failure with a message naming the case if @p cond is false. */
#define CHECK(cond, ...)                                            \
  do {                                                              \
    if (!(cond)) {                                                  \
      fprintf(stderr, "FAIL %s:%d: ", __FILE__, __LINE__);          \
      fprintf(stderr, __VA_ARGS__);                                 \
      fputc('\n', stderr);                                          \
      test_failures++;                                              \
    }                                                               \
  } while (0)

/** Particle arrays of a test set (free with test_ics_free). */
struct test_ics {
  size_t n;      /*!< particles */
  int64_t *id;   /*!< ids */
  double *x, *v; /*!< n × 3 */
  double *m, *h, *u; /*!< n */
};

/** Kinds of particle sets. */
enum test_kind {
  test_kind_lattice = 0,   /*!< simple cubic (square, line) lattice */
  test_kind_perturbed = 1, /*!< lattice displaced by up to 0.3 spacing */
  test_kind_clustered = 2, /*!< lattice plus a clump 10× denser (h varies 10×) */
  test_kind_sod = 3,       /*!< left half of the box 2× finer per axis (8× denser in 3D) */
};

/** Printable kind names. */
extern const char *const test_kind_names[4];

/** @brief Uniform random number in [0, 1) from an xorshift stream. */
double test_rand(uint64_t *state);

/**
 * @brief Make a particle set in box @p box of dimension @p dim with @p nper lattice
 * points per axis (active axes), h = eta × spacing, random velocities of amplitude
 * @p vamp, u in [1, 2), unit density.
 * @return 0 or -1 (no memory)
 */
int test_make_ics(struct test_ics *ics, enum test_kind kind, int dim, const double box[3],
                  const int nper[3], double vamp, uint64_t seed);

/** @brief Free a particle set. */
void test_ics_free(struct test_ics *ics);

/** @brief Create an engine from @p ics; prints and counts a failure if it fails. */
struct refsph_engine *test_engine(const struct refsph_params *p, const struct test_ics *ics);

/** @brief The particle field names of conventions.md (NULL-terminated). */
extern const char *const test_fields[];

/**
 * @brief Largest relative difference of field @p name between two engines,
 * |a − b| / max(|a|, |b|, rms of the field) (equations.md §6).
 */
double test_field_diff(struct refsph_engine *a, struct refsph_engine *b, const char *name);

/** @brief Finish a test program: print the verdict and return the exit code. */
int test_finish(const char *name);

#endif /* REFSPH_TEST_UTIL_H */
