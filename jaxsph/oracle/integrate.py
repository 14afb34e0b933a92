"""Time integration of the oracle: pure, jit-able steps (``equations.md`` §5).

One step of size dt, in the order of ``docs/conventions.md`` "One step with step
size dt" and of the C engine's ``refsph_engine_step``: `kick1`, `drift` (wrap,
predicted v, u, h, rho), `derivatives` at the new positions (neighbour tables,
the ghost's h solve, density loop, prepare force, force loop, end force),
`kick2` (then P, c, v_sig) and the next `timestep`. `step` is that order, written
once: `step_phases` hands back the state after each phase, for the cross-check's
localisation. `evolve` is a fixed count of steps in one `lax.scan`, checkpointed
for reverse mode (`Checkpointing`; `jaxsph.gradients` passes its own policy).

Every function here takes static capacities (`cells.CellGrid`) and runs under
``jit``, ``grad``, ``jvp`` and ``vmap``. The host side (measuring capacities,
repairing overflows, naming errors, running to a time) is `jaxsph.driver`.

A step size from the CFL rule enters a step through ``lax.stop_gradient``
(`step_size`): it is piecewise smooth in the state but treated as a constant for
differentiation, as a fixed dt is.
"""

from __future__ import annotations

import functools
import math
from typing import Callable, NamedTuple

import jax
import jax.numpy as jnp

from jaxsph.oracle import cells, ghost, hydro, kernels
from jaxsph.oracle.force import FORCE_FIELDS, force_loop
from jaxsph.oracle.pairs import neighbour_pairs, unpermute
from jaxsph.oracle.state import ErrorCode, Params, State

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
# The phases of a step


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
        ``x`` drifted and wrapped, ``v`` and ``u`` the predicted values,
        ``v_full`` and ``u_full`` the half-kicked ones, ``h`` and ``rho``
        predicted with ``w = (h_dt/h) dt``.
    """
    x = wrap(state.x + half.v * dt, params.box, params.dim)
    v_pred = half.v + state.a_hydro * dt / 2.0
    u_pred = half.u + state.u_dt * dt / 2.0
    w = (state.h_dt / state.h) * dt
    return state.replace(x=x, v=v_pred, u=u_pred, v_full=half.v, u_full=half.u,
                         h=state.h * jnp.exp(w), rho=state.rho * jnp.exp(-params.dim * w))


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
    return state.replace(v=v, u=u, v_full=v, u_full=u, pressure=p, soundspeed=c,
                         v_sig=jnp.maximum(state.v_sig, 2.0 * c), t=state.t + dt)


def particle_timestep(state: State, params: Params):
    """Time step each particle asks for, before ``dt_max`` (conventions.md "Time step").

    Parameters
    ----------
    state : State
        State with ``h``, ``v_sig`` and ``h_dt``.
    params : Params
        ``cfl``, ``max_volume_change``.

    Returns
    -------
    array, shape (N,)
        ``min(2 gamma_K cfl h_i / v_sig_i, |log(mvc)/d h_i/h_dt_i|)`` (a term is
        inf where its denominator is 0).
    """
    gamma_k = kernels.kernel_gamma(params.dim, params.kernel)
    inf = jnp.inf
    dt_cfl = jnp.where(state.v_sig > 0,
                       2.0 * gamma_k * params.cfl * state.h /
                       jnp.where(state.v_sig > 0, state.v_sig, 1.0), inf)
    nz = state.h_dt != 0
    dt_h = jnp.where(nz, jnp.abs(jnp.log(params.max_volume_change) / params.dim * state.h /
                                 jnp.where(nz, state.h_dt, 1.0)), inf)
    return jnp.minimum(dt_cfl, dt_h)


def timestep(state: State, params: Params):
    """Global time step the state asks for next (conventions.md "Time step").

    Returns
    -------
    float scalar
        ``min(min_i particle_timestep_i, dt_max)``.
    """
    return jnp.minimum(jnp.min(particle_timestep(state, params)),
                       jnp.asarray(params.dt_max, jnp.float64))


def _tables_and_h(state: State, params: Params, grid: cells.CellGrid, h_search):
    """Tables for search radii from ``h_search``; h solved from ``state.h`` on them."""
    nb, pairs, s = neighbour_pairs(state.x, h_search, params, grid)
    o = nb.order
    h, info = ghost.solve_h(pairs, state.h[o], s[o], params)
    return nb, pairs, h, info, s


class Loop1(NamedTuple):
    """The neighbour tables and h solve of a step (`solve_density`), for the loops after it.

    Attributes
    ----------
    nb : cells.Neighbours
        Tables (cell-sorted order ``nb.order``).
    pairs : Pairs
        Their pair geometry.
    h : array, shape (N,)
        Solved smoothing lengths (sorted order).
    info : ghost.SolveInfo
        The h solve's diagnostics.
    s : array, shape (N,)
        Search radii (the state's order).
    again : bool scalar
        Whether the tables were rebuilt inside the call.
    """

    nb: cells.Neighbours
    pairs: object
    h: jax.Array
    info: ghost.SolveInfo
    s: jax.Array
    again: jax.Array


def solve_density(state: State, params: Params, grid: cells.CellGrid) -> Loop1:
    """Neighbour tables and the ghost's h solve, from the first guess ``state.h``.

    If the h solve outran its search radius (``gamma_K h > S`` at some iterate),
    the tables are rebuilt once inside the call with search radii from the
    largest h it reached and the solve is redone from the same first guess, so
    the iteration is the one a complete neighbour set gives. Not after a
    capacity overflow: an h solve on truncated tables may reach any h, and a
    table sized for it would be meaningless; the driver repairs the overflow and
    redoes the call.
    """
    first = _tables_and_h(state, params, grid, state.h)

    def rebuild(_):
        reached = unpermute(first[3].h_reached, first[0].order)
        return _tables_and_h(state, params, grid, jnp.maximum(state.h, reached))

    complete = (first[0].error & OVERFLOW_ERRORS) == 0
    again = (first[3].h_ratio > 1.0) & complete
    nb, pairs, h, info, s = jax.lax.cond(again, rebuild, lambda _: first, None)
    return Loop1(nb, pairs, h, info, s, again)


def nonfinite_error(out: dict, names=("rho", "a_hydro", "u_dt", "h")):
    """``ErrorCode.NONFINITE`` where one of the fields ``names`` of ``out`` is not finite."""
    finite = functools.reduce(jnp.logical_and, [jnp.all(jnp.isfinite(out[k])) for k in names])
    return jnp.where(finite, 0, ErrorCode.NONFINITE)


def loop_diag(loop: Loop1, err, unconverged) -> StepDiag:
    """Return the `StepDiag` of one call's tables and h solve, with error bits ``err``."""
    nb, info = loop.nb, loop.info
    return StepDiag(error=jnp.asarray(err, jnp.int32), level_count=nb.level_count,
                    max_home=nb.max_home, max_cum=nb.max_cum, max_count=nb.max_count,
                    h_ratio=info.h_ratio, iterations=info.iterations,
                    rebuilds=loop.again.astype(jnp.int32), s_max=jnp.max(loop.s),
                    unconverged=unconverged)


def derivatives(state: State, params: Params, grid: cells.CellGrid):
    """Loops 1 and 2 at fixed capacity: h solve, density, prepare force, force, end force.

    The tables and h solve are `solve_density`'s.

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
    loop = solve_density(state, params, grid)
    nb, pairs, h, info = loop.nb, loop.pairs, loop.h, loop.info
    o = nb.order
    v, m, u = state.v[o], state.m[o], state.u[o]
    parts = ghost.ghost(pairs, h, m, v, u, params)
    frc = force_loop(pairs, v, {"h": h, "m": m, **{k: parts[k] for k in FORCE_FIELDS[2:]}},
                     params.dim, params.kernel)
    out = {k: unpermute(a, o) for k, a in dict(h=h, **parts, **frc).items()}
    err = nb.error | info.error | ghost.box_fit_error(h, params) | nonfinite_error(out)
    err = jnp.asarray(err, jnp.int32)
    diag = loop_diag(loop, err, unpermute(~info.converged, o))
    return state.replace(**out, error=state.error | err), diag


def initialise(state: State, params: Params, grid: cells.CellGrid):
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


def step_size(state: State, dt):
    """Return the next step size: ``dt``, or the state's CFL step if dt is None or NaN.

    The CFL step (``state.dt``, set by `timestep`) enters through
    ``lax.stop_gradient``. NaN stands for "the CFL step" where one compiled
    program serves both a fixed and a CFL step.
    """
    cfl = jax.lax.stop_gradient(state.dt)
    if dt is None:
        return cfl
    dt = jnp.asarray(dt, jnp.float64)
    return jnp.where(jnp.isnan(dt), cfl, dt)


def land_on(t, want, t_end):
    """Step size that ends on ``t_end`` when ``want`` would reach or pass it.

    The one rule every driver uses to stop exactly at an end time: the step is
    ``t_end - t`` when that is ``<= want``, else ``want``.

    Parameters
    ----------
    t, want, t_end : float or scalar array
        Current time, the step size asked for, the end time.

    Returns
    -------
    step : float or scalar array
        The step to take.
    last : bool or bool array
        Whether it lands on ``t_end`` (the caller then sets t to t_end exactly,
        since ``t + (t_end - t)`` may round).
    """
    left = t_end - t
    last = left <= want
    if any(isinstance(a, jax.Array) for a in (t, want, t_end)):
        return jnp.where(last, left, want), last
    return (left if last else want), bool(last)


class Phases(NamedTuple):
    """The state after each phase of one step (`step_phases`).

    ``drift`` (= ``predicted``) holds the drifted positions, the predicted v, u,
    h, rho the density loop starts from and the half-kicked full values in
    ``v_full``, ``u_full`` (what the C engine holds between kick1 and kick2);
    ``force`` the state after both loops; ``kick2`` the state at t + dt with its
    next ``dt``.
    """

    start: State
    drift: State
    predicted: State
    force: State
    kick2: State


def step_phases(state: State, params: Params, dt, grid: cells.CellGrid):
    """One KDK step of size dt, with the state after each phase (see `step`).

    Returns
    -------
    phases : Phases
        The intermediate states.
    diag : StepDiag
        Diagnostics of this step.
    """
    dt = jnp.asarray(dt, jnp.float64)
    half = kick1(state, dt)
    pred = drift(state, half, params, dt)
    full, diag = derivatives(pred, params, grid)
    new = kick2(full, half, params, dt)
    new = new.replace(dt=timestep(new, params))
    return Phases(start=state, drift=pred, predicted=pred, force=full, kick2=new), diag


def step(state: State, params: Params, dt, grid: cells.CellGrid):
    """One KDK step of size dt at fixed capacity (jit-compatible, differentiable).

    Parameters
    ----------
    state : State
        Synchronised, initialised state.
    params : Params
        Run parameters.
    dt : float scalar
        Step size (`step_size` gives the CFL step with its gradient stopped).
    grid : cells.CellGrid
        Static capacities.

    Returns
    -------
    state : State
        State at ``t + dt`` with its next ``dt``.
    diag : StepDiag
        Diagnostics of this step.
    """
    phases, diag = step_phases(state, params, dt, grid)
    return phases.kick2, diag


def taken_if(ok, new: State, old: State) -> State:
    """Return ``new`` where the step succeeded (``ok``), else ``old`` (not taken)."""
    return jax.tree_util.tree_map(lambda a, b: jnp.where(ok, a, b), new, old)


class Checkpointing(NamedTuple):
    """How `evolve` checkpoints its steps for reverse mode.

    Attributes
    ----------
    policy : callable or None
        ``jax.checkpoint`` policy of one step (None: save nothing but the carry).
    single_level_max_steps : int
        Up to this many steps each step alone is checkpointed (O(n) saved
        states); beyond, blocks of about sqrt(n) steps too (O(sqrt n)).
    prevent_cse : bool
        ``jax.checkpoint``'s ``prevent_cse``.
    """

    policy: Callable | None = None
    single_level_max_steps: int = 4
    prevent_cse: bool = True


def _sqrt_split(n: int) -> tuple[int, int, int]:
    """(blocks, block length, remainder) for two-level checkpointing of n steps."""
    b = max(1, int(math.isqrt(n)))
    return n // b, b, n % b


def evolve(state: State, params: Params, n_steps: int, dt, grid: cells.CellGrid,
           checkpointing: Checkpointing = Checkpointing()):
    """``n_steps`` steps as a `lax.scan` of checkpointed steps (jit-compatible, pure).

    Each step is a ``jax.checkpoint`` (with ``checkpointing.policy``); above
    ``single_level_max_steps`` steps, blocks of about sqrt(n) steps are
    checkpointed too, so the memory reverse mode keeps grows like sqrt(n) states
    rather than n steps' internals, at the price of one more forward evaluation.
    A step with a capacity error is not taken (the state stays, the report
    records it), so a failed step's values never feed the next.

    Parameters
    ----------
    state : State
        Initialised state.
    params : Params
        Run parameters.
    n_steps : int
        Number of steps (static).
    dt : float scalar or None
        Fixed step size, or None or NaN for each state's CFL step (`step_size`).
    grid : cells.CellGrid
        Static capacities used by every step.
    checkpointing : Checkpointing
        Rematerialisation settings.

    Returns
    -------
    state : State
        State after n_steps.
    diag : StepDiag
        Merged diagnostics.
    """
    def one(carry, _):
        st, dg = carry
        new, d = step(st, params, step_size(st, dt), grid)
        new = taken_if((d.error & CAPACITY_ERRORS) == 0, new, st)
        return (new, dg.merge(d)), None

    one = jax.checkpoint(one, policy=checkpointing.policy,
                         prevent_cse=checkpointing.prevent_cse)

    def steps(carry, length):
        if length == 0:
            return carry
        return jax.lax.scan(one, carry, None, length=length)[0]

    n_steps = int(n_steps)
    carry = (state, StepDiag.zero(state.x.shape[0], grid.n_levels))
    if n_steps <= checkpointing.single_level_max_steps:
        return steps(carry, n_steps)
    n_blocks, block, rem = _sqrt_split(n_steps)
    block_fn = jax.checkpoint(lambda c, _: (steps(c, block), None),
                              prevent_cse=checkpointing.prevent_cse)
    carry = jax.lax.scan(block_fn, carry, None, length=n_blocks)[0]
    return steps(carry, rem)
