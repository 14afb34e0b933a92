"""The ghost, ``equations.md`` §3: C twin ``runner_ghost.c``.

Between the density and force loops each particle's smoothing length is solved
so that ``h^d n(h) = eta^d`` (`solve_h`), then its density fields are summed at
the converged h and the force loop's particle quantities prepared (`ghost`).

The h solve follows ``docs/conventions.md`` "Smoothing-length solve, exactly":
a safeguarded Newton iteration per particle, vectorised with masks (a converged
particle freezes and keeps the h its sums were evaluated at) inside a
`jax.lax.while_loop`. The pair distances are fixed during the solve, so an
iteration evaluates only the kernel on the cached ``(N, K)`` distances.
Derivatives come from the implicit function theorem through
`jax.lax.custom_root`: F_i depends on h_i alone, so the tangent solve is an
elementwise division by ``dF_i/dh_i`` (one jvp). Forward and reverse mode work;
particles pinned at ``h_min``/``h_max``, or not converged, get ``dh = 0``.
Arrays are in the cell-sorted order of the tables (`pairs`).
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
from jax.ad_checkpoint import checkpoint_name

from jaxsph.oracle import hydro, kernels
from jaxsph.oracle.density import density_loop, number_density
from jaxsph.oracle.pairs import Pairs, gather, rowwise
from jaxsph.oracle.state import ErrorCode, Params


class SolveInfo(NamedTuple):
    """Diagnostics of the h solve.

    Attributes
    ----------
    converged : array of bool, shape (N,)
        Per particle.
    iterations : int32 scalar
        Number of density sums evaluated (the largest over particles).
    error : int32 scalar
        H_UNCONVERGED and H_EXCEEDS_SEARCH_RADIUS bits.
    h_ratio : float scalar
        ``max_i gamma_K h_i / S_i`` over every h the solve evaluated.
    h_reached : array, shape (N,)
        Largest h the solve evaluated per particle (sizes a rebuilt table).
    """

    converged: jax.Array
    iterations: jax.Array
    error: jax.Array
    h_ratio: jax.Array
    h_reached: jax.Array


#: `jax.ad_checkpoint.checkpoint_name` of the Newton loop's results in `solve_h`
#: (converged h, root mask, diagnostics: (N,) arrays and scalars).
H_SOLVE_NAME = "h_solve"


def has_neighbour(pairs: Pairs, big_h):
    """Whether some ``j != i`` lies at ``r < H_i`` (conventions.md h solve, step 2)."""
    def one(g):
        return jnp.any(g.other & (g.r < gather(big_h, g.rows, 1.0)[:, None]), axis=1)

    return rowwise(pairs, one)



def _powd(h, dim):
    return h if dim == 1 else (h * h if dim == 2 else h * h * h)


def _rootd(x, dim):
    return x if dim == 1 else (jnp.sqrt(x) if dim == 2 else jnp.cbrt(x))


def _newton(pairs: Pairs, h0, s, params: Params):
    """Forward safeguarded Newton iteration (no derivatives), conventions.md exactly.

    Returns ``(h, converged, implicit, iterations, h_ratio)``: ``implicit`` marks
    particles whose h is a genuine root (the implicit derivative applies).
    """
    dim, kernel = params.dim, params.kernel
    gamma_k = kernels.kernel_gamma(dim, kernel)
    eta_d = _powd(jnp.asarray(params.eta, h0.dtype), dim)
    tol = jnp.asarray(params.h_tolerance, h0.dtype)
    h_min = jnp.asarray(params.h_min, h0.dtype)
    h_max = jnp.asarray(params.h_max, h0.dtype)
    max_iter = int(params.max_h_iterations)
    n = h0.shape[0]

    def body(carry):
        h, left, right, done, root, it, ratio, reached = carry
        act = ~done
        wc, wc_dh = number_density(pairs, h, dim, kernel)
        hd = _powd(h, dim)
        hd1 = _powd(h, dim - 1) if dim > 1 else jnp.ones_like(h)
        f = hd * wc - eta_d
        fp = hd * wc_dh + dim * hd1 * wc
        big_h = gamma_k * h
        has_ngb = has_neighbour(pairs, big_h)
        ratio = jnp.maximum(ratio, jnp.max(jnp.where(act, big_h / s, 0.0)))
        reached = jnp.where(act, jnp.maximum(reached, h), reached)
        # Step 3: limits and bracket (skipped without neighbours).
        pinned = ((h >= h_max) & (f < 0)) | ((h <= h_min) & (f > 0))
        left_n = jnp.where(has_ngb & (f < 0), jnp.maximum(left, h), left)
        right_n = jnp.where(has_ngb & (f > 0), jnp.minimum(right, h), right)
        # Step 4: Newton with fall-backs and clamps.
        step = f / fp
        newton = h - step
        bad = (fp == 0) | ~jnp.isfinite(newton)
        newton = jnp.where(bad, jnp.where(f < 0, 2.0 * h, 0.5 * h), newton)
        newton = jnp.minimum(jnp.maximum(newton, 0.5 * h), 2.0 * h)
        newton = jnp.minimum(jnp.maximum(newton, left_n), right_n)
        # Step 2: no neighbour j != i inside H: double h, but not past twice the
        # table's reach (2 S / gamma_K): the table cannot see further, and the
        # search-radius check (ratio > 1) has the call rebuilt or redone wider.
        reach = jnp.maximum(h, 2.0 * s / gamma_k)
        h_new = jnp.where(has_ngb, newton, jnp.minimum(jnp.minimum(2.0 * h, h_max), reach))
        # Step 5: convergence, oscillation between the bracket ends.
        conv = (has_ngb & pinned) | (jnp.abs(h_new - h) <= tol * h)
        osc = ((h_new == left_n) & (h == right_n)) | ((h == left_n) & (h_new == right_n))
        mid = _rootd((_powd(left_n, dim) + _powd(right_n, dim)) / 2.0, dim)
        h_next = jnp.where(osc, mid, h_new)
        newly = act & conv
        is_root = has_ngb & ~pinned
        return (jnp.where(act & ~conv, h_next, h),
                jnp.where(act, left_n, left), jnp.where(act, right_n, right),
                done | newly, jnp.where(newly, is_root, root), it + 1, ratio, reached)

    def cond(carry):
        done, it = carry[3], carry[5]
        return (it < max_iter) & ~jnp.all(done)

    init = (h0, jnp.broadcast_to(h_min, (n,)), jnp.broadcast_to(h_max, (n,)),
            jnp.zeros(n, bool), jnp.zeros(n, bool), jnp.asarray(0, jnp.int32),
            jnp.asarray(0.0, h0.dtype), h0)
    h, _, _, done, root, it, ratio, reached = jax.lax.while_loop(cond, body, init)
    return h, done, root, it, ratio, reached


def solve_h(pairs: Pairs, h0, s, params: Params):
    """Smoothing lengths with h^d n(h) = eta^d (``equations.md`` §3), differentiably.

    Parameters
    ----------
    pairs : Pairs
        Pair geometry of tables whose search radii are ``s``.
    h0 : array, shape (N,)
        First guess (the predicted h); no derivative flows to it.
    s : array, shape (N,)
        Search radii the table was built with.
    params : Params
        ``eta h_tolerance max_h_iterations h_min h_max`` (eta differentiable).

    Returns
    -------
    h : array, shape (N,)
        Converged smoothing lengths; derivatives by the implicit function theorem.
    info : SolveInfo
        Convergence and search-radius diagnostics.
    """
    dim, kernel = params.dim, params.kernel
    pairs_ng = jax.tree_util.tree_map(jax.lax.stop_gradient, pairs)
    params_ng = jax.tree_util.tree_map(jax.lax.stop_gradient, params)
    h_star, done, root, it, ratio, reached = _newton(pairs_ng, jax.lax.stop_gradient(h0),
                                                     jax.lax.stop_gradient(s), params_ng)
    # Named so that a checkpoint policy can keep the solve: JAX cannot save a while
    # loop's own outputs, and without these names a rematerialised step reruns the
    # whole Newton loop in its backward pass (for h, and for the rebuild decision).
    h_star, done, root, it, ratio, reached = checkpoint_name(
        (h_star, done, root, it, ratio, reached), H_SOLVE_NAME)
    eta_d = _powd(jnp.asarray(params.eta, h0.dtype), dim)

    def residual(h):
        wc, _ = number_density(pairs, h, dim, kernel)
        f = _powd(h, dim) * wc - eta_d
        return jnp.where(root, f, h - h_star)

    def tangent_solve(g, y):
        return y / g(jnp.ones_like(y))

    h = jax.lax.custom_root(residual, h_star, lambda _f, _x0: h_star, tangent_solve)
    err = jnp.where(jnp.all(done), 0, ErrorCode.H_UNCONVERGED)
    err = err | jnp.where(ratio > 1.0, ErrorCode.H_EXCEEDS_SEARCH_RADIUS, 0)
    return h, SolveInfo(converged=done, iterations=it, error=jnp.asarray(err, jnp.int32),
                        h_ratio=ratio, h_reached=reached)


def box_fit_error(h, params: Params):
    """H_EXCEEDS_SEARCH_RADIUS where some gamma_K h >= L_k / 2 on an active axis."""
    gamma_k = kernels.kernel_gamma(params.dim, params.kernel)
    box = jnp.asarray(params.box, h.dtype)
    half = jnp.min(box[: params.dim]) / 2.0
    return jnp.where(jnp.max(gamma_k * h) >= half, ErrorCode.H_EXCEEDS_SEARCH_RADIUS, 0)


def ghost(pairs: Pairs, h, m, v, u, params: Params) -> dict:
    """Finish the ghost at the solved h: density loop, end density, prepare force.

    Parameters
    ----------
    pairs : Pairs
        Pair geometry of the tables the h solve used.
    h : array, shape (N,)
        Solved smoothing lengths (`solve_h`).
    m, u : array, shape (N,)
        Masses and (predicted) specific internal energies.
    v : array, shape (N, 3)
        (Predicted) velocities.
    params : Params
        ``dim``, ``kernel``, ``gamma``, ``alpha``.

    Returns
    -------
    dict of array
        The density fields of `density.density_loop` and the prepare-force fields
        of `hydro.prepare_force`, in sorted order.
    """
    dim = params.dim
    dens = density_loop(pairs, m, v, h, dim, params.kernel)
    prep = hydro.prepare_force(h, u, dens["rho"], dens["rho_dh"], dens["wcount"],
                               dens["wcount_dh"], dens["div_v"], dens["rot_v"],
                               params.gamma, params.alpha, dim)
    return {**dens, **prep}
