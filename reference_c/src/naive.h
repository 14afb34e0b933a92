/**
 * @file naive.h
 * @brief Brute-force twins of the density and force loops: every pair of particles,
 * no cells, no tasks, one thread. Tests compare the engine against them particle by
 * particle. They share the pair terms (iact.h), the particle hooks (hydro.h) and the
 * h update rule with the engine, so they check the loops, cells, tasks and the ghost's
 * neighbour handling, not the equations.
 */
#ifndef REFSPH_NAIVE_H
#define REFSPH_NAIVE_H

#include <stddef.h>

#include "cell.h"
#include "hydro.h"
#include "kernel.h"
#include "part.h"

/** @brief Raw density sums of particle @p i at its h over all particles. */
void runner_dosum_density_naive(const struct kernel *k, const struct cell_geom *g,
                                struct part *parts, size_t n, size_t i);

/**
 * @brief Density loop + h solve + prepare force for all particles, O(N²) per sum.
 * @return 0, or the number of particles that did not converge
 */
size_t runner_density_naive(const struct hydro_props *hp, const struct kernel *k,
                            const struct cell_geom *g, struct part *parts, size_t n);

/** @brief Force loop + end force for all particles, O(N²). */
void runner_force_naive(const struct hydro_props *hp, const struct kernel *k,
                        const struct cell_geom *g, struct part *parts, size_t n);

#endif /* REFSPH_NAIVE_H */
