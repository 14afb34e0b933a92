"""Time integration of the JAX oracle: KDK leapfrog with one global step.

``equations.md`` §5 and ``docs/conventions.md`` "One step with step size dt":
kick1, drift (wrap, predicted v, u, h, rho), density + h solve + prepare force
at the new positions, force + end force, kick2 (then P, c, v_sig), time step.

Layers
    * Pure pieces: `kick1`, `drift`, `kick2`, `timestep`, `derivatives` (loops 1
      and 2 at fixed capacity), `step_fixed` (one step at fixed capacity). They
      run under ``jit``, ``grad``, ``jvp`` and ``vmap``-free ``scan``.
    * Host drivers: `initialise`, `step`, `evolve`, `run`. They measure the
      neighbour-search capacities (`allocate`), call jitted code, read the
      `ErrorCode` bits, reallocate and redo on overflow, and raise on real
      errors (`check_errors`, naming particle ids). Under ``jax.grad`` /
      ``jax.jvp`` (not under ``jit``) they still see concrete values through
      ``stop_gradient`` and behave the same; under ``jit`` pass ``grid=``.

A step size from the CFL rule (``dt=None``) enters the step through
``lax.stop_gradient``: it is piecewise smooth in the state but treated as a
constant for differentiation, as a fixed dt is.
"""

from __future__ import annotations

import math
from typing import Callable, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from jaxsph import checks
from jaxsph.compilation import release_compiled_programs, sized_jit
from jaxsph.oracle import cells, density, force, hydro, kernels
from jaxsph.oracle.state import ErrorCode, Params, State

#: How often a driver reallocates and redoes one call before giving up.
MAX_REDO = 8
#: Most the search margin grows in one reallocation (an h solve that outran its
#: search radius by more grows it again on the next redo).
MAX_MARGIN_GROWTH = 4.0
#: Capacity head-room over the measured counts when an overflow is repaired.
REDO_CAPACITY_FACTOR = 1.6
#: Errors after which a call's tables were truncated (its h solve cannot be trusted).
OVERFLOW_ERRORS = ErrorCode.CELL_OVERFLOW | ErrorCode.NEIGHBOUR_OVERFLOW
#: Errors a reallocation can fix.
CAPACITY_ERRORS = OVERFLOW_ERRORS | ErrorCode.H_EXCEEDS_SEARCH_RADIUS


class Half(NamedTuple):
    """Full (not predicted) velocity and energy at the half step.

    Attributes
    ----------
    v : array, shape (N, 3)
        ``v + a_hydro dt/2``.
    u : array, shape (N,)
        ``max(u + u_dt dt/2, u/2)``.
    """

    v: jax.Array
    u: jax.Array


class StepDiag(NamedTuple):
    """What a jitted call reports besides the state (all maxima over its steps).

    Attributes
    ----------
    error : int32 scalar
        `ErrorCode` bits.
    level_count, max_home, max_cum, max_count : array of int32, shape (L,)
        Per grid level: particles, largest own-cell and cumulative-cell
        occupancy, largest neighbour count (`cells.Neighbours`).
    h_ratio : float scalar
        Largest ``gamma_K h / S`` the h solve evaluated on the tables it used
        (> 1: the search radius was too small even after the in-step rebuild).
    iterations : int32 scalar
        Most h-solve iterations in one step.
    rebuilds : int32 scalar
        In-step table rebuilds (an h solve outran its search radius).
    s_max : float scalar
        Largest search radius seen (sizes the grid of a reallocation).
    unconverged : array of bool, shape (N,)
        Particles (state order) whose h did not converge in some step.
    """

    error: jax.Array
    level_count: jax.Array
    max_home: jax.Array
    max_cum: jax.Array
    max_count: jax.Array
    h_ratio: jax.Array
    iterations: jax.Array
    rebuilds: jax.Array
    s_max: jax.Array
    unconverged: jax.Array

    @staticmethod
    def zero(n: int, n_levels: int) -> "StepDiag":
        """Neutral element of `merge`."""
        z = jnp.zeros(n_levels, jnp.int32)
        i0 = jnp.asarray(0, jnp.int32)
        f0 = jnp.asarray(0.0, jnp.float64)
        return StepDiag(i0, z, z, z, z, f0, i0, i0, f0, jnp.zeros(n, bool))

    def merge(self, other: "StepDiag") -> "StepDiag":
        """Combine the reports of two calls (OR of bits, maxima, sums, OR of masks)."""
        mx = jnp.maximum
        return StepDiag(self.error | other.error, mx(self.level_count, other.level_count),
                        mx(self.max_home, other.max_home), mx(self.max_cum, other.max_cum),
                        mx(self.max_count, other.max_count), mx(self.h_ratio, other.h_ratio),
                        mx(self.iterations, other.iterations), self.rebuilds + other.rebuilds,
                        mx(self.s_max, other.s_max), self.unconverged | other.unconverged)


# ---------------------------------------------------------------------------
# Pure pieces


def kick1(state: State, dt) -> Half:
    """First half kick (conventions.md step 1).

    Parameters
    ----------
    state : State
        Synchronised state with ``a_hydro`` and ``u_dt``.
    dt : float
        Step size.

    Returns
    -------
    Half
        ``v + a dt/2`` and ``max(u + u_dt dt/2, u/2)``.
    """
    v = state.v + state.a_hydro * dt / 2.0
    u = jnp.maximum(state.u + state.u_dt * dt / 2.0, state.u / 2.0)
    return Half(v=v, u=u)


def wrap(x, box, dim: int):
    """Wrap positions into ``[0, L)`` on the active axes (conventions.md step 2).

    Parameters
    ----------
    x : array, shape (N, 3)
        Positions.
    box : array, shape (3,)
        Box sides.
    dim : int
        Number of active axes.

    Returns
    -------
    array, shape (N, 3)
        ``x - L floor(x/L)``, then ``- L`` where that is still ``>= L``.
    """
    box = jnp.asarray(box, x.dtype)
    cols = []
    for k in range(3):
        c = x[:, k]
        if k < dim:
            c = c - box[k] * jnp.floor(c / box[k])
            c = jnp.where(c >= box[k], c - box[k], c)
        cols.append(c)
    return jnp.stack(cols, axis=1)


def drift(state: State, half: Half, params: Params, dt) -> State:
    """Drift by dt and predict (conventions.md step 2).

    Parameters
    ----------
    state : State
        State at the start of the step.
    half : Half
        Result of `kick1`.
    params : Params
        Run parameters (``box``, ``dim``).
    dt : float
        Step size.

    Returns
    -------
    State
        ``x`` drifted and wrapped, ``v`` and ``u`` the predicted values, ``h``
        and ``rho`` predicted with ``w = (h_dt/h) dt``.
    """
    x = wrap(state.x + half.v * dt, params.box, params.dim)
    v_pred = half.v + state.a_hydro * dt / 2.0
    u_pred = half.u + state.u_dt * dt / 2.0
    w = (state.h_dt / state.h) * dt
    return state.replace(x=x, v=v_pred, u=u_pred, h=state.h * jnp.exp(w),
                         rho=state.rho * jnp.exp(-params.dim * w))


def kick2(state: State, half: Half, params: Params, dt) -> State:
    """Second half kick, then P, c, v_sig and t (conventions.md step 5).

    Parameters
    ----------
    state : State
        State after the force loop (predicted v, u; new ``a_hydro``, ``u_dt``).
    half : Half
        Result of `kick1` of this step.
    params : Params
        Run parameters (``gamma``).
    dt : float
        Step size.

    Returns
    -------
    State
        Synchronised state at ``t + dt``.
    """
    v = half.v + state.a_hydro * dt / 2.0
    u = jnp.maximum(half.u + state.u_dt * dt / 2.0, half.u / 2.0)
    p = hydro.pressure(state.rho, u, params.gamma)
    c = hydro.soundspeed(p, state.rho, params.gamma)
    return state.replace(v=v, u=u, pressure=p, soundspeed=c,
                         v_sig=jnp.maximum(state.v_sig, 2.0 * c), t=state.t + dt)


def timestep(state: State, params: Params):
    """Global time step the state asks for next (conventions.md "Time step").

    Parameters
    ----------
    state : State
        State with ``h``, ``v_sig`` and ``h_dt``.
    params : Params
        ``cfl``, ``max_volume_change``, ``dt_max``.

    Returns
    -------
    float scalar
        ``min(min_i 2 gamma_K cfl h_i / v_sig_i, min_i |log(mvc)/d h_i/h_dt_i|, dt_max)``.
    """
    gamma_k = kernels.kernel_gamma(params.dim, params.kernel)
    inf = jnp.inf
    dt_cfl = jnp.where(state.v_sig > 0,
                       2.0 * gamma_k * params.cfl * state.h /
                       jnp.where(state.v_sig > 0, state.v_sig, 1.0), inf)
    nz = state.h_dt != 0
    dt_h = jnp.where(nz, jnp.abs(jnp.log(params.max_volume_change) / params.dim * state.h /
                                 jnp.where(nz, state.h_dt, 1.0)), inf)
    return jnp.minimum(jnp.minimum(jnp.min(dt_cfl), jnp.min(dt_h)),
                       jnp.asarray(params.dt_max, jnp.float64))


def _tables_and_h(state: State, params: Params, grid: cells.CellGrid, h_search):
    """Build the tables for search radii from ``h_search`` and solve h from ``state.h``."""
    dim, kernel = params.dim, params.kernel
    box = jnp.asarray(params.box, jnp.float64)
    s = cells.search_radius(jax.lax.stop_gradient(h_search), dim, kernel, grid.search_margin)
    nb = cells.build(state.x, s, box, grid, dim)
    o = nb.order
    pairs = density.pair_geometry(state.x[o], nb, box, dim, grid.row_chunk_pairs)
    h, info = density.solve_h(pairs, state.h[o], s[o], params)
    return nb, pairs, h, info, s


def derivatives(state: State, params: Params, grid: cells.CellGrid):
    """Loops 1 and 2 at fixed capacity: density, h solve, prepare force, force, end force.

    If the h solve outran its search radius (``gamma_K h > S`` at some iterate),
    the tables are rebuilt once inside the call with search radii from the
    largest h it reached and the solve is redone from the same first guess, so
    the iteration is the one a complete neighbour set gives. Not after a
    capacity overflow: that h solve saw truncated neighbour sets.

    Parameters
    ----------
    state : State
        Positions, (predicted) velocities and energies, masses; ``h`` is the
        first guess of the h solve.
    params : Params
        Run parameters.
    grid : cells.CellGrid
        Static capacities.

    Returns
    -------
    state : State
        With ``h`` solved and every density, prepare-force and force field set;
        ``error`` ORed with this call's bits.
    diag : StepDiag
        Capacity and solve diagnostics.
    """
    dim, kernel = params.dim, params.kernel
    first = _tables_and_h(state, params, grid, state.h)

    def rebuild(_):
        reached = density._unpermute(first[3].h_reached, first[0].order)
        return _tables_and_h(state, params, grid, jnp.maximum(state.h, reached))

    # An h solve on overflowed (truncated) tables may reach any h, up to 1e59 (seen on
    # sedov_3d): a rebuild for it would measure garbage capacities. The driver
    # repairs the overflow first and redoes the call.
    complete = (first[0].error & OVERFLOW_ERRORS) == 0
    again = (first[3].h_ratio > 1.0) & complete
    nb, pairs, h, info, s = jax.lax.cond(again, rebuild, lambda _: first, None)
    o = nb.order
    v, m, u = state.v[o], state.m[o], state.u[o]
    dens = density.density_sums(pairs, m, v, h, dim, kernel)
    prep = hydro.prepare_force(h, u, dens["rho"], dens["rho_dh"], dens["wcount"],
                               dens["wcount_dh"], dens["div_v"], dens["rot_v"],
                               params.gamma, params.alpha, dim)
    parts = dict(h=h, m=m, rho=dens["rho"], **prep)
    frc = force.force_sums(pairs, v, parts, dim, kernel)
    frc["h_dt"] = hydro.end_force(frc.pop("h_dt_sum"), h, dim)
    out = dict(h=h, **dens, **prep, **frc)
    out = {k: density._unpermute(a, o) for k, a in out.items()}
    err = nb.error | info.error | density._check_box_fit(h, params)
    finite = jnp.all(jnp.isfinite(out["rho"])) & jnp.all(jnp.isfinite(out["a_hydro"])) & \
        jnp.all(jnp.isfinite(out["u_dt"])) & jnp.all(jnp.isfinite(out["h"]))
    err = err | jnp.where(finite, 0, ErrorCode.NONFINITE)
    err = jnp.asarray(err, jnp.int32)
    diag = StepDiag(error=err, level_count=nb.level_count, max_home=nb.max_home,
                    max_cum=nb.max_cum, max_count=nb.max_count, h_ratio=info.h_ratio,
                    iterations=info.iterations, rebuilds=again.astype(jnp.int32),
                    s_max=jnp.max(s), unconverged=density._unpermute(~info.converged, o))
    return state.replace(**out, error=state.error | err), diag


def initialise_fixed(state: State, params: Params, grid: cells.CellGrid):
    """Run `derivatives`, then the time step at the current t, no kick (conventions.md).

    Parameters
    ----------
    state : State
        Initial conditions (``h`` the first guess).
    params : Params
        Run parameters.
    grid : cells.CellGrid
        Static capacities.

    Returns
    -------
    state : State
        Initialised state with ``dt`` set.
    diag : StepDiag
        Diagnostics.
    """
    new, diag = derivatives(state, params, grid)
    return new.replace(dt=timestep(new, params)), diag


def step_fixed(state: State, params: Params, dt, grid: cells.CellGrid):
    """One KDK step of size dt at fixed capacity (jit-compatible, differentiable).

    Parameters
    ----------
    state : State
        Synchronised, initialised state.
    params : Params
        Run parameters.
    dt : float scalar
        Step size (the caller stops its gradient if it comes from the CFL rule).
    grid : cells.CellGrid
        Static capacities.

    Returns
    -------
    state : State
        State at ``t + dt`` with its next ``dt``.
    diag : StepDiag
        Diagnostics of this step.
    """
    dt = jnp.asarray(dt, jnp.float64)
    half = kick1(state, dt)
    pred = drift(state, half, params, dt)
    new, diag = derivatives(pred, params, grid)
    new = kick2(new, half, params, dt)
    return new.replace(dt=timestep(new, params)), diag


def predict(state: State, params: Params, dt) -> State:
    """Kick1 + drift only: the positions and h a step's neighbour search will see."""
    return drift(state, kick1(state, dt), params, dt)


# ---------------------------------------------------------------------------
# Host side: input checks, capacities, errors


def _host(a):
    """Concrete numpy value of ``a`` (through stop_gradient), or None under jit."""
    a = jax.lax.stop_gradient(a)
    if isinstance(a, jax.core.Tracer):
        return None
    return np.asarray(a)


_FLOAT_FIELDS = ("x", "v", "m", "h", "u")


def check_input(state: State, params: Params, values: bool = False) -> None:
    """Reject what the oracle cannot run: wrong dtypes or shapes, bad parameters.

    Parameters
    ----------
    state : State
        State to check.
    params : Params
        Parameters to check (`Params.check`).
    values : bool
        Also check the values (finite, m > 0, h > 0, u >= 0, positions in the
        box, ``gamma_K h < L/2``, unique ids) with `checks.check_particles` when
        they are concrete.

    Raises
    ------
    ValueError
        Naming the field (and particle) and the fix; float32 arrays are rejected
        with the advice to enable 64-bit JAX.
    """
    params.check()
    n = None
    for name in _FLOAT_FIELDS + ("rho", "a_hydro", "u_dt", "h_dt"):
        arr = getattr(state, name)
        dtype = jnp.result_type(arr)
        if dtype != jnp.float64:
            raise checks.InputError(
                f"{name} has dtype {dtype}, must be float64: enable 64-bit JAX with "
                "jax.config.update('jax_enable_x64', True) (import jaxsph does) before "
                "creating arrays, and build them with dtype=float64", field=name)
        shape = jnp.shape(arr)
        if n is None:
            if len(shape) != 2 or shape[1] != 3:
                raise checks.InputError(f"x has shape {shape}, must be (N, 3)", field="x")
            n = shape[0]
        want = (n, 3) if name in ("x", "v", "a_hydro") else (n,)
        if shape != want:
            raise checks.InputError(f"{name} has shape {shape}, must be {want}", field=name)
    if n == 0:
        raise checks.InputError("no particles (N = 0), need at least one", field="x")
    if values:
        arrays = [_host(getattr(state, k)) for k in ("x", "v", "m", "h", "u", "id")]
        if all(a is not None for a in arrays):
            checks.check_particles(*arrays, np.asarray(params.box, float), params.dim,
                                   params.kernel)


def allocate(state: State, params: Params, *, previous: cells.CellGrid | None = None,
             diag: StepDiag | None = None, **kwargs) -> cells.CellGrid:
    """Measure neighbour-search capacities for the next calls (host).

    Measured on the state as it is: the head-room of `cells.allocate` (1.25x
    capacities, cells 1.1x the largest search radius) covers the drift of a
    step or more; an overflow later is repaired by the drivers.

    Parameters
    ----------
    state : State
        State the next call starts from (concrete values).
    params : Params
        Run parameters.
    previous : cells.CellGrid, optional
        Grid of a failed call: capacities never shrink below it, and the
        search margin grows if the h solve outran it.
    diag : StepDiag, optional
        Report of the failed call (measured occupancy, counts, h ratio).
    **kwargs
        Passed to `cells.allocate` (``search_margin``, ``grid_margin``, ...).

    Returns
    -------
    cells.CellGrid
        Capacities.
    """
    x, h = _host(state.x), _host(state.h)
    if x is None:
        raise TypeError("capacities cannot be measured under jax.jit: pass grid= "
                        "(from jaxsph.oracle.integrate.allocate(state, params)) to the jitted call")
    margin = kwargs.pop("search_margin", cells.SEARCH_MARGIN)
    factor = kwargs.get("capacity_factor", cells.CAPACITY_FACTOR)
    s_min_grid = 0.0
    err = int(_host(diag.error)) if diag is not None else 0
    if previous is not None:
        margin = max(margin, previous.search_margin)
        kwargs.setdefault("chunk_pairs", previous.chunk_pairs)
    # A call whose tables overflowed solved h on truncated neighbour sets: its h
    # iterates (h_ratio, s_max) may be anything (1e59 was seen), so only its capacities
    # are repaired now; the redo measures h on complete tables. An h iterate can also
    # overshoot on complete tables (a far first guess): no search radius beyond half
    # the box, and a bounded margin growth per redo.
    overflow = bool(err & OVERFLOW_ERRORS)
    half_box = 0.5 * float(np.min(np.asarray(params.box, float)[:params.dim]))
    if diag is not None and not overflow:
        # The failed call's largest search radius: whatever shapes the new grid
        # takes, its coarsest cells must hold it (else the redo fails the same way).
        s_min_grid = min(float(_host(diag.s_max)), half_box)
    if err & ErrorCode.H_EXCEEDS_SEARCH_RADIUS and not overflow:
        ratio = min(float(_host(diag.h_ratio)), MAX_MARGIN_GROWTH)
        if ratio > 1.0:    # the h solve outran its search radius even after a rebuild
            margin = max(margin * 1.25, margin * ratio * 1.05)
        else:              # the cells became smaller than a search radius
            s_min_grid = min(float(_host(diag.s_max)) * 1.05, half_box)
    grid = cells.allocate(x, h, np.asarray(params.box, float), params.dim, params.kernel,
                          search_margin=margin, previous=previous,
                          min_search_radius=s_min_grid, refine=not overflow, **kwargs)
    # After an overflow the counts are growing: leave more head-room than at the
    # first allocation, so that a long run recompiles a few times, not every chunk.
    factor = max(factor, REDO_CAPACITY_FACTOR)
    if diag is not None and previous is not None and \
            [lv.ncell for lv in grid.levels] == [lv.ncell for lv in previous.levels]:
        n = x.shape[0]
        measured = zip(grid.levels, *(np.asarray(_host(a)) for a in
                                      (diag.level_count, diag.max_home, diag.max_cum,
                                       diag.max_count)), strict=True)
        levels = []
        for lv, count, home, cum, k in measured:
            levels.append(cells.Level(
                ncell=lv.ncell,
                rows=lv.rows if lv.rows == n else min(n, max(lv.rows, cells.bucket(
                    math.ceil(factor * int(count)) + 4))),
                home_capacity=max(lv.home_capacity, cells.bucket(math.ceil(factor * int(home)))),
                cum_capacity=max(lv.cum_capacity, cells.bucket(math.ceil(factor * int(cum)))),
                max_neighbours=max(lv.max_neighbours, cells.bucket(math.ceil(factor * int(k))))))
        grid = grid.replace(levels=tuple(levels))
    return grid


def _ids_of(state: State, mask) -> list[int]:
    ids = _host(state.id)
    return [int(i) for i in ids[np.asarray(mask, bool)]]


def check_errors(state: State, diag: StepDiag | None = None, params: Params | None = None):
    """Raise if ``state.error`` (or ``diag.error``) records a failure.

    Parameters
    ----------
    state : State
        State returned by a jitted call.
    diag : StepDiag, optional
        Its report; with it the unconverged particles are named.
    params : Params, optional
        Parameters, to name the particle whose search radius reaches L/2.

    Raises
    ------
    RuntimeError
        ``H_UNCONVERGED`` (naming the particle ids), ``NONFINITE`` (naming the
        first particle and field), or an unrepaired capacity overflow.
    ValueError
        A search radius ``gamma_K h >= L/2`` (naming the particle).
    """
    err = int(_host(state.error))
    if diag is not None:
        err |= int(_host(diag.error))
    if not err:
        return
    if err & ErrorCode.H_UNCONVERGED:
        if diag is not None:
            ids = _ids_of(state, _host(diag.unconverged))
            shown = ", ".join(str(i) for i in ids[:20]) + (", ..." if len(ids) > 20 else "")
            raise RuntimeError(f"smoothing length did not converge for {len(ids)} particle(s) "
                               f"(ids {shown}); raise max_h_iterations or check the input")
        raise RuntimeError("smoothing length did not converge (ErrorCode.H_UNCONVERGED)")
    if err & ErrorCode.NONFINITE:
        ids = _host(state.id)
        for name in ("x", "v", "u", "h", "rho", "a_hydro", "u_dt"):
            arr = _host(getattr(state, name))
            bad = ~np.isfinite(arr.reshape(arr.shape[0], -1)).all(axis=1)
            if bad.any():
                i = int(np.flatnonzero(bad)[0])
                raise RuntimeError(f"{name} of particle {ids[i]} is not finite "
                                   f"({arr[i].tolist()}) at t = {float(_host(state.t))}")
        raise RuntimeError("non-finite values (ErrorCode.NONFINITE)")
    if err & ErrorCode.H_EXCEEDS_SEARCH_RADIUS and params is not None:
        h = _host(state.h)
        gamma_k = kernels.kernel_gamma(params.dim, params.kernel)
        box = np.asarray(params.box, float)[: params.dim]
        bad = gamma_k * h >= box.min() / 2
        if bad.any():
            i = int(np.flatnonzero(bad)[0])
            raise ValueError(f"h of particle {int(_host(state.id)[i])} is {h[i]!r}, must be < "
                             f"{box.min() / 2 / gamma_k:.6g} (search radius gamma_K h must be "
                             f"< L/2 = {box.min() / 2!r})")
    names = [e.name for e in ErrorCode if e and err & e]
    raise RuntimeError(f"neighbour search failed ({', '.join(names)}); the driver could not "
                       "repair it by reallocating")


def _repairable(err: int, diag: StepDiag, grid: cells.CellGrid, params: Params) -> bool:
    """Whether a reallocation can fix the error bits of a call.

    H_EXCEEDS_SEARCH_RADIUS has three causes: a search radius larger than a cell,
    an h solve that outran its search radius (both repairable), and a converged
    ``gamma_K h >= L/2`` (not repairable). Only the last remains when the table
    was complete: no overflow, ``h_ratio <= 1`` and every search radius within a cell.
    """
    if not err & CAPACITY_ERRORS:
        return False
    if err & OVERFLOW_ERRORS:
        return True
    if float(_host(diag.h_ratio)) > 1.0:
        return True
    box = np.asarray(params.box, float)
    s_max = float(_host(diag.s_max))
    top = grid.levels[-1].ncell
    return any(top[k] >= 3 and s_max > box[k] / top[k] for k in range(params.dim))


def _drive(call: Callable, start: State, params: Params, grid):
    """Run ``call(grid) -> (state, diag)``; reallocate and redo on capacity errors."""
    if grid is None:
        grid = allocate(start, params)
    for tries in range(MAX_REDO + 1):
        new, diag = call(grid)
        err_host = _host(diag.error)
        if err_host is None:           # under jit: leave the bits to the caller
            return new, diag, grid
        err = int(err_host)
        # A capacity error can cause the others (an h solve on a truncated table):
        # repair it first.
        if not _repairable(err, diag, grid, params) or tries == MAX_REDO:
            check_errors(new, diag, params)
            return new, diag, grid
        grid = allocate(start, params, previous=grid, diag=diag)
    raise AssertionError("unreachable")  # pragma: no cover


@sized_jit(static_argnames=("grid",))
def _initialise_jit(state, params, grid):
    return initialise_fixed(state, params, grid)


@sized_jit(static_argnames=("grid",))
def _step_jit(state, params, dt, grid):
    return step_fixed(state, params, dt, grid)


# ---------------------------------------------------------------------------
# Public drivers


def initialise(state: State, params: Params, grid: cells.CellGrid | None = None) -> State:
    """Density + h solve + prepare force + force + end force + time step, no kick.

    Parameters
    ----------
    state : State
        Initial conditions (x, v, m, h as first guess, u, id).
    params : Params
        Run parameters.
    grid : cells.CellGrid, optional
        Capacities; measured (and repaired on overflow) when omitted.

    Returns
    -------
    State
        Initialised state at the same t with its ``dt``.

    Raises
    ------
    ValueError
        Bad input (dtype, shape, values; see `check_input`).
    RuntimeError
        The h solve did not converge (naming the ids), or non-finite results.
    """
    check_input(state, params, values=True)
    state = state.replace(error=jnp.zeros_like(state.error))
    new, _, _ = _drive(lambda g: _initialise_jit(state, params, g), state, params, grid)
    return new


def _step_dt(state: State, dt):
    if dt is None:
        val = _host(state.dt)
        if val is not None and not np.isfinite(val):
            raise ValueError("state.dt is not set: call jaxsph.oracle.integrate.initialise first, "
                             "or pass dt")
        return jax.lax.stop_gradient(state.dt)
    return jnp.asarray(dt, jnp.float64)


def step(state: State, params: Params, dt=None, grid: cells.CellGrid | None = None) -> State:
    """One KDK step (``equations.md`` §5), differentiable with grad and jvp.

    Parameters
    ----------
    state : State
        Synchronised, initialised state.
    params : Params
        Run parameters.
    dt : float, optional
        Step size; None takes ``state.dt`` (the CFL/h-change step of `timestep`)
        through ``lax.stop_gradient``.
    grid : cells.CellGrid, optional
        Capacities; measured on the host when omitted (required under jit).

    Returns
    -------
    State
        State at ``t + dt`` with its next ``dt``.

    Raises
    ------
    RuntimeError
        Unconverged h (ids named) or non-finite values, when values are concrete.
    """
    return step_keeping_grid(state, params, _step_dt(state, dt), grid)[0]


def step_keeping_grid(state: State, params: Params, dt, grid: cells.CellGrid | None):
    """`step`, also returning the capacities it used (for a host loop of single steps).

    A loop that calls `step` without a grid measures new capacities every step, and
    capacities that move between buckets recompile the step; this one keeps them
    until an overflow makes the driver reallocate.

    Parameters
    ----------
    state, params, dt
        As for `step` (dt required).
    grid : cells.CellGrid or None
        Capacities from the previous call (None: measure).

    Returns
    -------
    state : State
        State at ``t + dt``.
    grid : cells.CellGrid
        Capacities to pass to the next call.
    """
    check_input(state, params)
    dt_ = jnp.asarray(dt, jnp.float64)
    new, _, grid = _drive(lambda g: _step_jit(state, params, dt_, g), state, params, grid)
    return new, grid


def _sqrt_split(n: int) -> tuple[int, int, int]:
    """(blocks, block length, remainder) for two-level checkpointing of n steps."""
    if n <= 4:
        return 0, 0, n
    b = max(1, int(math.isqrt(n)))
    return n // b, b, n % b


def evolve_fixed(state: State, params: Params, n_steps: int, dt, grid: cells.CellGrid):
    """``n_steps`` steps as a `lax.scan` with checkpointed step bodies (jit-compatible).

    Two-level checkpointing: blocks of about sqrt(n) steps, each block and each
    step rematerialised in the backward pass, so the memory reverse mode keeps
    grows like sqrt(n) states rather than n step internals. A step with a
    capacity error is not taken (the state stays, the report records it).

    Parameters
    ----------
    state : State
        Initialised state.
    params : Params
        Run parameters.
    n_steps : int
        Number of steps (static).
    dt : float scalar or None
        Fixed step size, or None (or NaN, which keeps one compiled program for
        both) for the CFL step of each state (stop_gradient).
    grid : cells.CellGrid
        Static capacities used by every step.

    Returns
    -------
    state : State
        State after n_steps.
    diag : StepDiag
        Merged diagnostics.
    """
    def one(carry, _):
        st, dg = carry
        h = _choose_dt(st, dt)
        new, d = step_fixed(st, params, h, grid)
        # A step whose tables failed is not taken: the run stays at the last good state
        # and reports the failed step, not garbage stepped from it (the driver redoes
        # the run with new capacities). Other errors step on, to be named at the end.
        good = (d.error & CAPACITY_ERRORS) == 0
        new = _taken_if(good, new, st)
        return (new, dg.merge(d)), None

    one = jax.checkpoint(one)

    def steps(carry, length):
        if length == 0:
            return carry
        return jax.lax.scan(one, carry, None, length=length)[0]

    n_blocks, block, rem = _sqrt_split(int(n_steps))
    carry = (state, StepDiag.zero(state.x.shape[0], grid.n_levels))
    if n_blocks:
        block_fn = jax.checkpoint(lambda c, _: (steps(c, block), None))
        carry = jax.lax.scan(block_fn, carry, None, length=n_blocks)[0]
    carry = steps(carry, rem)
    return carry


def _choose_dt(state: State, dt):
    """Return the fixed dt, or the state's CFL step (stop_gradient) if dt is None or NaN."""
    cfl = jax.lax.stop_gradient(state.dt)
    if dt is None:
        return cfl
    return jnp.where(jnp.isnan(dt), cfl, dt)


def _taken_if(ok, new: State, old: State) -> State:
    """Return ``new`` where the step succeeded (``ok``), else ``old`` (not taken)."""
    return jax.tree_util.tree_map(lambda a, b: jnp.where(ok, a, b), new, old)


def _clamped_step(state: State, params: Params, t_end, dt, grid: cells.CellGrid):
    """One step of ``dt`` (or the CFL step), shortened to end on ``t_end`` exactly.

    Returns the new state, its `StepDiag` and the step size taken.
    """
    want = _choose_dt(state, dt)
    left = t_end - state.t
    last = left <= want
    step = jnp.where(last, left, want)
    new, diag = step_fixed(state, params, step, grid)
    return new.replace(t=jnp.where(last, t_end, new.t)), diag, step


_clamped_step_jit = sized_jit(_clamped_step, static_argnames=("grid",))


@sized_jit(static_argnames=("n_steps", "grid"))
def _evolve_jit(state, params, n_steps, dt, grid):
    return evolve_fixed(state, params, n_steps, dt, grid)


def evolve(state: State, params: Params, n_steps: int, dt=None,
           grid: cells.CellGrid | None = None) -> State:
    """``n_steps`` KDK steps in one `lax.scan`, differentiable (grad, jvp).

    Parameters
    ----------
    state : State
        Initialised state.
    params : Params
        Run parameters.
    n_steps : int
        Number of steps.
    dt : float, optional
        Fixed step size; None takes each state's CFL step (stop_gradient).
    grid : cells.CellGrid, optional
        Capacities for all steps; measured with head-room when omitted. On an
        overflow in any step the whole scan is redone with larger capacities.

    Returns
    -------
    State
        State after n_steps.
    """
    check_input(state, params)
    n_steps = int(n_steps)
    if n_steps < 0:
        raise ValueError(f"n_steps is {n_steps}, must be >= 0")
    if n_steps == 0:
        return state
    if dt is None:
        _step_dt(state, None)
    dt_ = jnp.asarray(jnp.nan if dt is None else dt, jnp.float64)
    new, _, _ = _drive(lambda g: _evolve_jit(state, params, n_steps, dt_, g),
                       state, params, grid)
    return new


@sized_jit(static_argnames=("grid", "chunk_steps", "record"))
def _run_chunk(state, params, t_end, dt, max_steps, grid, chunk_steps, record=()):
    """Up to ``min(chunk_steps, max_steps)`` steps, the last one clamped to t_end.

    The chunk stops at the first step whose error bits are set and returns the
    state before it (``k`` counts the good steps); the diagnostics include the
    failed step, so the driver can reallocate and go on from there. Stepping on
    would feed a failed step's values (an h solved on truncated tables, up to
    1e59) to the next steps and to the capacities measured from their reports.

    With ``record`` (state field names), also every step's values of those fields,
    its ``t`` and its step size ``step_dt``, stacked along a leading axis of length
    ``chunk_steps`` (rows from ``k`` on are not steps taken).
    """
    def cond(carry):
        st, dg, k, _ = carry
        return (k < chunk_steps) & (k < max_steps) & (st.t < t_end) & (dg.error == 0)

    def body(carry):
        st, dg, k, rec = carry
        new, d, step = _clamped_step(st, params, t_end, dt, grid)
        row = {**{f: getattr(new, f) for f in record}, "t": new.t, "step_dt": step}
        rec = {f: buf.at[k].set(row[f]) for f, buf in rec.items()}
        ok = d.error == 0
        new = _taken_if(ok, new, st)
        return new, dg.merge(d), k + ok.astype(jnp.int32), rec

    rec = {}
    if record:
        rec = {f: jnp.zeros((chunk_steps,) + jnp.shape(getattr(state, f)),
                            jnp.result_type(getattr(state, f))) for f in record}
        rec["t"] = rec["step_dt"] = jnp.zeros((chunk_steps,), jnp.float64)
    init = (state, StepDiag.zero(state.x.shape[0], grid.n_levels), jnp.asarray(0, jnp.int32),
            rec)
    return jax.lax.while_loop(cond, body, init)


class RunInfo(NamedTuple):
    """What `run` passes to its callback after each chunk.

    Attributes
    ----------
    steps : int
        Steps taken so far.
    t : float
        Current time.
    grid : cells.CellGrid
        Capacities in use.
    redos : int
        Reallocations so far after a failed step (each failed step is redone).
    records : dict of ndarray, optional
        With ``record``: the chunk's steps, ``records[field][j]`` after its j-th
        step (also ``t`` and the step size ``step_dt``).
    """

    steps: int
    t: float
    grid: cells.CellGrid
    redos: int
    records: dict | None = None


def run(state: State, params: Params, t_end: float, callback: Callable | None = None, *,
        dt: float | None = None, max_steps: int | None = None, chunk_steps: int = 16,
        grid: cells.CellGrid | None = None, record: tuple[str, ...] = ()) -> State:
    """Run to ``t_end`` in jitted chunks of steps, repairing overflows (host driver).

    Each chunk is a `lax.while_loop` of up to ``chunk_steps`` steps; the step
    that would pass ``t_end`` is clamped to end on it exactly. After a chunk the
    error bits are read. A chunk stops before its first failed step; a capacity
    overflow then reallocates (`allocate`) and the run goes on from that state
    (the failed step is redone); unconverged h or non-finite values raise.
    Not differentiable (use `evolve`).

    Parameters
    ----------
    state : State
        State to start from; initialised first if its ``dt`` is not set.
    params : Params
        Run parameters.
    t_end : float
        End time.
    callback : callable, optional
        ``callback(state, info: RunInfo)`` after every chunk; returning False stops.
    dt : float, optional
        Fixed step size (cross-checks); default the CFL step.
    max_steps : int, optional
        Stop after this many steps even before t_end.
    chunk_steps : int
        Steps per jitted chunk (errors are read once per chunk).
    grid : cells.CellGrid, optional
        Initial capacities; measured when omitted.
    record : tuple of str
        State fields to record after every step and hand to the callback
        (`RunInfo.records`), e.g. for a step-by-step comparison.

    Returns
    -------
    State
        State at ``t_end`` (or after ``max_steps``).
    """
    return _run(state, params, t_end, callback, dt, max_steps, chunk_steps, grid,
                tuple(record))[0]


def advance(state: State, params: Params, t_stop: float, max_steps: int | None = None,
            dt: float | None = None, **kwargs) -> tuple[State, int]:
    """Run to ``t_stop`` (or ``max_steps``) and also return the number of steps taken.

    Parameters
    ----------
    state : State
        State to start from.
    params : Params
        Run parameters.
    t_stop : float
        End time.
    max_steps : int, optional
        Step limit.
    dt : float, optional
        Fixed step size.
    **kwargs
        ``callback``, ``chunk_steps``, ``grid`` as for `run`.

    Returns
    -------
    state : State
        Final state.
    n_steps : int
        Steps taken.
    """
    return _run(state, params, t_stop, kwargs.pop("callback", None), dt, max_steps,
                kwargs.pop("chunk_steps", 16), kwargs.pop("grid", None), **kwargs)[:2]


def advance_keeping_grid(state: State, params: Params, t_stop: float,
                         max_steps: int | None = None, dt: float | None = None,
                         grid: cells.CellGrid | None = None, chunk_steps: int = 16):
    """`advance`, also returning the capacities it ended with (for a host loop of advances).

    A loop of `advance` calls without a grid measures new capacities at every call,
    and every new set compiles new programs; this one keeps them. Returns
    ``(state, n_steps, grid)``: `advance`'s pair and the capacities for the next call.
    """
    return _run(state, params, t_stop, None, dt, max_steps, chunk_steps, grid)


def _run(state, params, t_end, callback, dt, max_steps, chunk_steps, grid, record=()):
    check_input(state, params, values=True)
    if not np.isfinite(float(_host(state.dt))):
        state = initialise(state, params, grid)
    t_end = float(t_end)
    dt_ = jnp.asarray(jnp.nan if dt is None else dt, jnp.float64)
    steps, redos, tries = 0, 0, 0
    limit = np.iinfo(np.int32).max if max_steps is None else int(max_steps)
    t_end_ = jnp.asarray(t_end, jnp.float64)
    while float(_host(state.t)) < t_end and steps < limit:
        left = jnp.asarray(limit - steps, jnp.int32)
        if grid is None:
            grid = allocate(state, params)
        new, diag, k, rec = _run_chunk(state, params, t_end_, dt_, left, grid,
                                       int(chunk_steps), record)
        k = int(k)
        err = int(_host(diag.error))
        if err:      # the chunk stopped before its failed step: repair, go on from there
            tries = 1 if k else tries + 1
            if not _repairable(err, diag, grid, params) or tries > MAX_REDO:
                failed = _clamped_step_jit(new, params, t_end_, dt_, grid)[0]
                check_errors(failed, diag, params)
            redos += 1
            grid = allocate(new, params, previous=grid, diag=diag)
            # Each new capacity compiles a new chunk program: a long run that repairs
            # often would otherwise exhaust the process's memory mappings.
            release_compiled_programs()
        else:
            tries = 0
        state = new
        steps += k
        if callback is not None and k:
            records = {f: np.asarray(a)[:int(k)] for f, a in rec.items()} if record else None
            info = RunInfo(steps=steps, t=float(_host(state.t)), grid=grid, redos=redos,
                           records=records)
            if callback(state, info) is False:
                break
    return state, steps, grid
