"""Density loop and smoothing-length solve (the ghost), ``equations.md`` §2–3.

Arrays here are in the cell-sorted order of a `cells.Neighbours` table unless a
function says otherwise; the public `density_loop` and `ghost` take and return a
`State` in its own order. Sums are gathers along the neighbour axis.

The h solve follows ``docs/conventions.md`` "Smoothing-length solve, exactly":
a safeguarded Newton iteration per particle, vectorised with masks (a converged
particle freezes and keeps the h its sums were evaluated at) inside a
`jax.lax.while_loop`. The pair distances are fixed during the solve, so an
iteration evaluates only the kernel on the cached ``(N, K)`` distances.
Derivatives come from the implicit function theorem through
`jax.lax.custom_root`: F_i depends on h_i alone, so the tangent solve is an
elementwise division by ``∂F_i/∂h_i`` (one jvp). Forward and reverse mode work;
particles pinned at ``h_min``/``h_max``, or not converged, get ``dh = 0``.
"""

from __future__ import annotations

import dataclasses
import functools
from typing import NamedTuple

import jax
import jax.numpy as jnp
from jax.ad_checkpoint import checkpoint_name

from jaxsph.oracle import cells, hydro, iact, kernels
from jaxsph.oracle.state import ErrorCode, Params, State


class PairGeometry(NamedTuple):
    """Cached pair geometry of one level's neighbour table (sorted order).

    Attributes
    ----------
    rows : array of int32, shape (R,)
        Sorted index of each row's particle (N on padding rows).
    row_ok : array of bool, shape (R,)
        ``rows < N``.
    nbr : array of int32, shape (R, K)
        Neighbour indices, sentinel N.
    valid : array of bool, shape (R, K)
        ``nbr < N``.
    other : array of bool, shape (R, K)
        ``valid`` and ``j != i``.
    dx : array, shape (R, K, dim)
        ``x_i - x_j`` (minimum image) on the active axes (`iact`: the
        others are 0); arbitrary in empty slots.
    r, inv_r : array, shape (R, K)
        Distance and inverse distance (0 at r = 0).
    """

    rows: jax.Array
    row_ok: jax.Array
    nbr: jax.Array
    valid: jax.Array
    other: jax.Array
    dx: jax.Array
    r: jax.Array
    inv_r: jax.Array


@functools.partial(jax.tree_util.register_dataclass, data_fields=("rows", "nbr"),
                   meta_fields=("chunks",))
@dataclasses.dataclass(frozen=True)
class PairRows:
    """A level whose pair geometry is not held (`row_chunks` > 1): its table only.

    `rowwise` computes the geometry (`PairGeometry`) chunk by chunk of rows.

    Attributes
    ----------
    rows : array of int32, shape (R,)
        As `PairGeometry.rows`.
    nbr : array of int32, shape (R, K)
        As `PairGeometry.nbr`.
    chunks : int
        Number of row chunks (static: a pytree aux field).
    """

    rows: jax.Array
    nbr: jax.Array
    chunks: int


class Pairs(NamedTuple):
    """Pair geometry of every level plus the map back to particles.

    Attributes
    ----------
    groups : tuple of PairGeometry or PairRows
        One per grid level: the geometry, or for a level of more than
        ``row_chunk_pairs`` pairs only its table (`rowwise` then works in chunks).
    index : array of int32, shape (N,)
        Row of sorted particle p in the concatenated groups (`cells.assemble`).
    x : array, shape (N, dim)
        Positions (sorted order, active axes), for the geometry of `PairRows`.
    box : array, shape (3,)
        Box sides.
    """

    groups: tuple
    index: jax.Array
    x: jax.Array
    box: jax.Array


def pad_row(a, value=0.0):
    """Append one padding row (the sentinel target) to a per-particle array."""
    pad = jnp.full((1,) + a.shape[1:], value, dtype=a.dtype)
    return jnp.concatenate([a, pad], axis=0)


def gather(a, idx, value=0.0):
    """``a[idx]`` with the sentinel index N reading an inert padding row of ``value``."""
    return pad_row(a, value)[idx]


def geometry(x, rows, nbr, box) -> PairGeometry:
    """Separations and distances of the table entries ``nbr`` of ``rows``.

    Parameters
    ----------
    x : array, shape (N, dim)
        Positions (sorted order) on the active axes (`iact`).
    rows : array of int32, shape (R,)
        Row particles (sentinel N on padding rows).
    nbr : array of int32, shape (R, K)
        Neighbour indices (sentinel N).
    box : array, shape (3,)
        Box sides.

    Returns
    -------
    PairGeometry
        Differentiable in ``x``.
    """
    n = x.shape[0]
    valid = nbr < n
    other = valid & (nbr != rows[:, None])
    dx = cells.minimum_image(gather(x, rows)[:, None, :] - gather(x, nbr), box, x.shape[1])
    r, inv_r = iact.safe_norm(dx)
    return PairGeometry(rows=rows, row_ok=rows < n, nbr=nbr, valid=valid, other=other, dx=dx,
                        r=r, inv_r=inv_r)


def pair_geometry(x, nb: cells.Neighbours, box, dim: int, row_chunk_pairs: int) -> Pairs:
    """Separations and distances of every table entry (of small levels; see `Pairs`).

    Parameters
    ----------
    x : array, shape (N, 3)
        Positions (sorted order).
    nb : cells.Neighbours
        Neighbour tables.
    box : array, shape (3,)
        Box sides.
    dim : int
        Number of active axes.
    row_chunk_pairs : int
        A level of more pairs than this keeps only its table (`PairRows`) and is
        applied in row chunks (`row_chunks`); pass `cells.CellGrid.row_chunk_pairs`.

    Returns
    -------
    Pairs
        Differentiable in ``x``.
    """
    x = x[:, :dim]
    box = jnp.asarray(box, x.dtype)
    groups = []
    for g in nb.groups:
        chunks = row_chunks(*g.nbr.shape, row_chunk_pairs)
        groups.append(geometry(x, g.rows, g.nbr, box) if chunks == 1
                      else PairRows(rows=g.rows, nbr=g.nbr, chunks=chunks))
    return Pairs(groups=tuple(groups), index=nb.index, x=x, box=box)


def brute_pairs(x, box, dim: int) -> Pairs:
    """Every pair (i, j), one group: the O(N²) twin of `pair_geometry` (tests)."""
    n = x.shape[0]
    nbr = jnp.broadcast_to(jnp.arange(n, dtype=jnp.int32), (n, n))
    rows = jnp.arange(n, dtype=jnp.int32)
    x = x[:, :dim]
    box = jnp.asarray(box, x.dtype)
    return Pairs(groups=(geometry(x, rows, nbr, box),), index=rows, x=x, box=box)


def row_chunks(n_rows: int, k: int, row_chunk_pairs: int) -> int:
    """Return how many row chunks `rowwise` splits an (n_rows, k) table into (static).

    The fewest chunks of at most ``row_chunk_pairs`` pairs each; 1 for a table
    of at most that size.
    """
    return max(1, -(-n_rows * k // int(row_chunk_pairs)))


def _apply_rows(g, fn, pairs: Pairs):
    """``fn(g)`` for a `PairGeometry`; for `PairRows`, in row chunks under ``jax.checkpoint``.

    Rows are independent (each sums over its own neighbours), so the chunks
    give the same values as one call. Each chunk computes its own geometry, so
    no (R, K) float array of the level is ever held whole; in reverse mode each
    chunk is rematerialised, and the backward pass holds one chunk's pair terms
    (about 210 (rows, K) float arrays in a step), at the price of one more
    evaluation of the pair terms. Without derivatives the checkpoint is inert.
    The last chunk is filled with inert padding rows (sentinel N), whose
    results are dropped.
    """
    if isinstance(g, PairGeometry):
        return fn(g)
    n_rows, k = g.nbr.shape
    chunks = g.chunks
    size = -(-n_rows // chunks)
    n = pairs.x.shape[0]
    rows = jnp.pad(g.rows, (0, chunks * size - n_rows), constant_values=n)
    nbr = jnp.pad(g.nbr, [(0, chunks * size - n_rows), (0, 0)], constant_values=n)

    def chunk(c):
        return fn(geometry(pairs.x, c[0], c[1], pairs.box))

    out = jax.lax.map(jax.checkpoint(chunk, prevent_cse=False),
                      (rows.reshape(chunks, size), nbr.reshape(chunks, size, k)))
    return jax.tree_util.tree_map(lambda a: a.reshape((chunks * size,) + a.shape[2:])[:n_rows],
                                  out)


def rowwise(pairs: Pairs, fn):
    """Apply ``fn(group) -> pytree of (R, ...) arrays`` per level; assemble per particle.

    ``fn`` must treat rows independently: a large level is applied in row
    chunks (`PairRows`, `row_chunks`).
    """
    outs = [_apply_rows(g, fn, pairs) for g in pairs.groups]
    return jax.tree_util.tree_map(lambda *parts: cells.assemble(parts, pairs.index), *outs)


def number_density(pairs: Pairs, h, dim: int, kernel: str):
    """``n_i = Σ_j W(r_ij, h_i)`` and ``∂n_i/∂h`` over the tables (self included).

    Parameters
    ----------
    pairs : Pairs
        Pair geometry.
    h : array, shape (N,)
        Smoothing lengths (sorted order).
    dim : int
        Number of dimensions.
    kernel : str
        Kernel name.

    Returns
    -------
    n, n_dh : array, shape (N,)
        Kernel number density and its h-derivative.
    """
    def one(g):
        w, dw_dh = iact.number_density(g.r, gather(h, g.rows, 1.0)[:, None], dim, kernel)
        return (jnp.sum(jnp.where(g.valid, w, 0.0), axis=1),
                jnp.sum(jnp.where(g.valid, dw_dh, 0.0), axis=1))

    return rowwise(pairs, one)


def has_neighbour(pairs: Pairs, big_h):
    """Whether some ``j != i`` lies at ``r < H_i`` (conventions.md h solve, step 2)."""
    def one(g):
        return jnp.any(g.other & (g.r < gather(big_h, g.rows, 1.0)[:, None]), axis=1)

    return rowwise(pairs, one)


def density_sums(pairs: Pairs, m, v, h, dim: int, kernel: str) -> dict:
    """All density-loop fields at given h (``equations.md`` §2 with end density).

    Parameters
    ----------
    pairs : Pairs
        Pair geometry.
    m : array, shape (N,)
        Masses.
    v : array, shape (N, 3)
        (Predicted) velocities.
    h : array, shape (N,)
        Smoothing lengths.
    dim : int
        Number of dimensions.
    kernel : str
        Kernel name.

    Returns
    -------
    dict of array
        ``rho rho_dh wcount wcount_dh div_v`` (N,) and ``rot_v`` (N, 3).
    """
    v = v[:, :dim]                                           # active axes (iact)
    mv = jnp.concatenate([m[:, None], v], axis=1)            # one gather per pair

    def one(g):
        mvj = gather(mv, g.nbr)
        dv = gather(v, g.rows)[:, None, :] - mvj[..., 1:]
        t = iact.density(g.r, g.inv_r, g.dx, dv, mvj[..., 0], gather(h, g.rows, 1.0)[:, None],
                         dim, kernel)

        def total(a, mask):
            return jnp.sum(jnp.where(mask, a, 0.0), axis=1)

        rho = jnp.where(g.row_ok, total(t.rho, g.valid), 1.0)   # padding rows: inert
        rot_v_sum = jnp.sum(jnp.where(g.other[..., None], t.rot_v, 0.0), axis=1)
        div_v, rot_v = hydro.end_density(rho, total(t.div_v, g.other), rot_v_sum)
        rot_v = iact.vector3(rot_v, 3 - rot_v.shape[-1])
        return dict(rho=rho, rho_dh=total(t.rho_dh, g.valid), wcount=total(t.wcount, g.valid),
                    wcount_dh=total(t.wcount_dh, g.valid), div_v=div_v, rot_v=rot_v)

    return rowwise(pairs, one)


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


def _check_box_fit(h, params: Params):
    """H_EXCEEDS_SEARCH_RADIUS where some gamma_K h >= L_k / 2 on an active axis."""
    gamma_k = kernels.kernel_gamma(params.dim, params.kernel)
    box = jnp.asarray(params.box, h.dtype)
    half = jnp.min(box[: params.dim]) / 2.0
    return jnp.where(jnp.max(gamma_k * h) >= half, ErrorCode.H_EXCEEDS_SEARCH_RADIUS, 0)


# ---------------------------------------------------------------------------
# Public functions on a State (own order): used by tests and diagnostics.


def _unpermute(a, order):
    """Back from sorted to original order: ``out[order[p]] = a[p]``."""
    inv = jnp.zeros_like(order).at[order].set(jnp.arange(order.shape[0], dtype=order.dtype))
    return a[inv]


def _grid_for(state: State, params: Params, grid):
    if grid is None:
        grid = cells.allocate(state.x, state.h, params.box, params.dim, params.kernel)
    return grid


@functools.partial(jax.jit, static_argnames=("grid", "solve"))
def _density_impl(state: State, params: Params, grid, solve: bool):
    box = jnp.asarray(params.box, jnp.float64)
    s = cells.search_radius(state.h, params.dim, params.kernel, grid.search_margin)
    nb = cells.build(state.x, s, box, grid, params.dim)
    o = nb.order
    pairs = pair_geometry(state.x[o], nb, box, params.dim, grid.row_chunk_pairs)
    err = state.error | nb.error
    if solve:
        h, info = solve_h(pairs, state.h[o], s[o], params)
        err = err | info.error
    else:
        h = state.h[o]
        info = None
    out = density_sums(pairs, state.m[o], state.v[o], h, params.dim, params.kernel)
    out["h"] = h
    out = {k: _unpermute(val, o) for k, val in out.items()}
    if solve:
        err = err | _check_box_fit(out["h"], params)
        info = info._replace(converged=_unpermute(info.converged, o),
                             h_reached=_unpermute(info.h_reached, o))
    return state.replace(**out, error=jnp.asarray(err, jnp.int32)), info


def density_loop(state: State, params: Params, grid=None) -> State:
    """Density sums at the state's h (no h solve), ``equations.md`` §2.

    Parameters
    ----------
    state : State
        Positions, velocities, masses, smoothing lengths.
    params : Params
        Run parameters (``dim``, ``kernel``, ``box``).
    grid : cells.CellGrid, optional
        Capacities; measured on the host when omitted.

    Returns
    -------
    State
        With ``rho rho_dh wcount wcount_dh div_v rot_v`` set and overflow bits in
        ``error`` (no redo: see `integrate` for the drivers that repair them).
    """
    return _density_impl(state, params, _grid_for(state, params, grid), False)[0]


def ghost(state: State, params: Params, grid=None):
    """Density loop with the h solve, ``equations.md`` §2–3.

    Parameters
    ----------
    state : State
        Particles; ``h`` is the first guess.
    params : Params
        Run parameters.
    grid : cells.CellGrid, optional
        Capacities; measured on the host when omitted.

    Returns
    -------
    state : State
        With the solved ``h`` and the density fields at it; error bits set (no
        redo: `integrate.initialise` repairs overflows).
    info : SolveInfo
        Solve diagnostics, ``converged`` in the state's order.
    """
    return _density_impl(state, params, _grid_for(state, params, grid), True)


@jax.jit
def density_loop_brute(state: State, params: Params) -> dict:
    """O(N²) twin of `density_loop`, straight from ``equations.md`` §2 (tests).

    Parameters
    ----------
    state : State
        Particles (own order).
    params : Params
        Run parameters.

    Returns
    -------
    dict of array
        ``rho rho_dh wcount wcount_dh div_v rot_v`` in the state's order.
    """
    dim, kernel = params.dim, params.kernel
    x, v, m, h = state.x, state.v, state.m, state.h
    dx = cells.minimum_image(x[:, None, :] - x[None, :, :], params.box, dim)
    r, inv_r = iact.safe_norm(dx)
    hi = h[:, None]
    inside = r < kernels.kernel_gamma(dim, kernel) * hi
    w = jnp.where(inside, kernels.w(r, hi, dim, kernel), 0.0)
    dwr = jnp.where(inside, kernels.dw_dr(r, hi, dim, kernel), 0.0)
    dwh = jnp.where(inside, kernels.dw_dh(r, hi, dim, kernel), 0.0)
    rho = jnp.sum(m[None, :] * w, axis=1)
    off = ~jnp.eye(x.shape[0], dtype=bool) & (r > 0)
    dv = v[:, None, :] - v[None, :, :]
    fac = jnp.where(off, m[None, :] * dwr * inv_r, 0.0)
    div_v = -jnp.sum(fac * iact.dot(dv, dx), axis=1) / rho
    rot_v = jnp.sum(fac[..., None] * iact.cross(dv, dx), axis=1) / rho[:, None]
    return dict(rho=rho, rho_dh=jnp.sum(m[None, :] * dwh, axis=1), wcount=jnp.sum(w, axis=1),
                wcount_dh=jnp.sum(dwh, axis=1), div_v=div_v, rot_v=rot_v)
