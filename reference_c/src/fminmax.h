/**
 * @file fminmax.h
 * @brief fmax and fmin inline, with the results of the C library's (glibc on x86-64:
 * maxsd/minsd after a NaN test), for the pair loops.
 *
 * Without -ffinite-math-only gcc calls the library for fmax and fmin; in the force pair
 * that was three calls a pair. These give the same value for every input: the larger
 * (smaller) of two numbers, the second one if they compare equal (so fmax(-0, +0) is
 * +0 and fmax(+0, -0) is -0, as maxsd gives), and the other argument if one is a NaN.
 */
#ifndef REFSPH_FMINMAX_H
#define REFSPH_FMINMAX_H

/** @brief fmax(a, b), bit for bit. */
static inline double refsph_fmax(double a, double b) { return a > b || b != b ? a : b; }

/** @brief fmin(a, b), bit for bit. */
static inline double refsph_fmin(double a, double b) { return a < b || b != b ? a : b; }

#endif /* REFSPH_FMINMAX_H */
