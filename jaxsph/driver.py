"""The oracle's host driver: capacities, overflow repair, errors, runs to a time.

The physics of `jaxsph.oracle` runs at static capacities (`cells.CellGrid`) and
records what went wrong in `ErrorCode` bits instead of raising. This module is
the host side around it:

* `check_input` rejects what the oracle cannot run (dtypes, shapes, values);
* `allocate` measures capacities on a state, or repairs those of a failed call;
* `drive` calls a jitted program, reads its error bits, reallocates and redoes
  it on an overflow, and raises on a real failure (`check_errors`, naming the
  particles);
* `initialise`, `step` and `evolve` are `drive` around the pure functions of
  `jaxsph.oracle.integrate` (differentiable with ``jax.grad``/``jax.jvp``: under
  a transformation the host still reads concrete values through
  ``stop_gradient``);
* `run` takes a state to an end time or through a number of steps in jitted
  chunks, with a callback, and returns the capacities it ended with, so that a
  caller that runs again compiles nothing new.
"""

from __future__ import annotations

import math
from typing import Callable, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from jaxsph import capacities, checks
from jaxsph.compilation import release_compiled_programs, sized_jit
from jaxsph.oracle import bins, cells, integrate, kernels
from jaxsph.oracle.integrate import (
    CAPACITY_ERRORS,
    OVERFLOW_ERRORS,
    StepDiag,
    land_on,
    step_size,
    taken_if,
)
from jaxsph.oracle.state import ErrorCode, Params, State

#: How often a driver reallocates and redoes one call before giving up.
MAX_REDO = 8
#: Most the search margin grows in one reallocation (an h solve that outran its
#: search radius by more grows it again on the next redo).
MAX_MARGIN_GROWTH = 4.0
#: Capacity head-room over the measured counts when an overflow is repaired.
REDO_CAPACITY_FACTOR = 1.6


# ---------------------------------------------------------------------------
# Input checks, capacities, errors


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

    Measured on the state as it is: the head-room of `capacities.allocate` (1.25x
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
        Passed to `capacities.allocate` (``search_margin``, ``grid_margin``, ...).

    Returns
    -------
    cells.CellGrid
        Capacities.
    """
    x, h = _host(state.x), _host(state.h)
    if x is None:
        raise TypeError("capacities cannot be measured under jax.jit: pass grid= "
                        "(from jaxsph.driver.allocate(state, params)) to the jitted call")
    margin = kwargs.pop("search_margin", cells.SEARCH_MARGIN)
    factor = kwargs.get("capacity_factor", capacities.CAPACITY_FACTOR)
    s_min_grid = 0.0
    err = int(_host(diag.error)) if diag is not None else 0
    if previous is not None:
        margin = max(margin, previous.search_margin)
        kwargs.setdefault("chunk_pairs", previous.chunk_pairs)
    # A call whose tables overflowed solved h on truncated neighbour sets: its h
    # iterates (h_ratio, s_max) may be anything, so only its capacities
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
    grid = capacities.allocate(x, h, np.asarray(params.box, float), params.dim, params.kernel,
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
        def grown(old, measured, extra=0):
            return max(old, capacities.bucket(math.ceil(factor * int(measured)) + extra))

        levels = []
        for lv, count, home, cum, k in measured:
            levels.append(cells.Level(
                ncell=lv.ncell,
                rows=lv.rows if lv.rows == n else min(n, grown(lv.rows, count, 4)),
                home_capacity=grown(lv.home_capacity, home),
                cum_capacity=grown(lv.cum_capacity, cum),
                max_neighbours=grown(lv.max_neighbours, k)))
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
    if err & ErrorCode.DT_BELOW_MIN and params is not None:
        raise_dt_below_min(state, params)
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


def raise_dt_below_min(state: State, params: Params):
    """Raise for the first particle whose new step fails ``dt_min`` or the time line.

    ``state`` is the state after the force loop and kick2 of the failed step
    (`bins.BinPhases.kick2`), on which the step rule is evaluated again.
    """
    n = _host(state.tick)
    dt = _host(jnp.minimum(integrate.particle_timestep(state, params),
                           jnp.asarray(params.dt_max, jnp.float64)))
    active = _host(bins.active_mask(state))
    tau = float(_host(bins.tau_of(state)))
    ids = _host(state.id)
    smallest = 4 * tau
    bad = active & ((dt < float(params.dt_min)) | (dt < smallest))
    if not bad.any():
        raise ValueError(f"a time step at tick {int(n)} is below dt_min = "
                         f"{checks.fmt(float(params.dt_min))} or the time line's smallest step")
    i = int(np.flatnonzero(bad)[0])
    bound = (f"dt_min = {checks.fmt(float(params.dt_min))}" if dt[i] < float(params.dt_min)
             else f"the smallest step of the time line (4 ticks = {checks.fmt(smallest)})")
    raise ValueError(f"time step of particle {int(ids[i])} is {checks.fmt(float(dt[i]))} at "
                     f"t = {checks.fmt(float(_host(state.t)))}, below {bound}")


def repairable(err: int, diag: StepDiag, grid: cells.CellGrid, params: Params) -> bool:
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
    s_max = float(_host(diag.s_max))
    return s_max > float(cells.cell_side(grid.levels[-1].ncell, np.asarray(params.box, float),
                                         params.dim))


def drive(call: Callable, start: State, params: Params, grid: cells.CellGrid | None,
          **allocate_kwargs):
    """Run ``call(grid) -> (state, diag)``; reallocate and redo on capacity errors.

    Parameters
    ----------
    call : callable
        A jitted program of the capacities.
    start : State
        The state the call starts from (capacities are measured on it).
    params : Params
        Run parameters.
    grid : cells.CellGrid or None
        Capacities to try first (None: measure).
    **allocate_kwargs
        Kept by every reallocation (`allocate`'s ``search_margin``,
        ``max_levels``, ...: settings a `cells.CellGrid` does not record).

    Returns
    -------
    state, diag
        The call's results (under ``jit``, with its error bits unread).
    grid : cells.CellGrid
        The capacities of the call that succeeded.

    Raises
    ------
    RuntimeError, ValueError
        From `check_errors`, when a reallocation cannot repair the call.
    """
    if grid is None:
        grid = allocate(start, params, **allocate_kwargs)
    for tries in range(MAX_REDO + 1):
        new, diag = call(grid)
        err_host = _host(diag.error)
        if err_host is None:           # under jit: leave the bits to the caller
            return new, diag, grid
        err = int(err_host)
        # A capacity error can cause the others (an h solve on a truncated table):
        # repair it first.
        if not repairable(err, diag, grid, params) or tries == MAX_REDO:
            check_errors(new, diag, params)
            return new, diag, grid
        grid = allocate(start, params, previous=grid, diag=diag, **allocate_kwargs)
    raise AssertionError("unreachable")  # pragma: no cover


# ---------------------------------------------------------------------------
# Compiled programs (one per distinct grid)

initialise_jit = sized_jit(integrate.initialise, static_argnames=("grid",))
step_jit = sized_jit(integrate.step, static_argnames=("grid",))
evolve_jit = sized_jit(integrate.evolve, static_argnames=("n_steps", "grid", "checkpointing"))


def _clamped_step(state: State, params: Params, t_end, dt, grid: cells.CellGrid):
    """One step of ``dt`` (or the CFL step), shortened to land on ``t_end`` (`land_on`)."""
    size, last = land_on(state.t, step_size(state, dt), t_end)
    new, diag = integrate.step(state, params, size, grid)
    return new.replace(t=jnp.where(last, t_end, new.t)), diag, size


_clamped_step_jit = sized_jit(_clamped_step, static_argnames=("grid",))


def _record_buffers(state: State, chunk_steps: int, record, extra: dict) -> dict:
    """Per-step record buffers of a chunk: the ``record`` fields and ``extra`` scalars."""
    rec = {f: jnp.zeros((chunk_steps,) + jnp.shape(getattr(state, f)),
                        jnp.result_type(getattr(state, f))) for f in record}
    rec.update({f: jnp.zeros((chunk_steps,), dtype) for f, dtype in extra.items()})
    return rec


def _taken_and_recorded(carry, new, d, row, counts=True):
    """Return a chunk's loop state after one step: recorded at row k, taken if it succeeded.

    ``counts`` (bool scalar): whether the iteration is a step (the start-up of a run
    with time bins is not: it is taken but neither counted nor kept in the rows).
    """
    st, dg, k, rec = carry
    rec = {f: buf.at[k].set(row[f]) for f, buf in rec.items()}
    ok = d.error == 0
    return taken_if(ok, new, st), dg.merge(d), k + (ok & counts).astype(jnp.int32), rec


#: Steps per jitted chunk of a run (`run`'s default; static: the start-up of a run with
#: time bins uses it too, so that it runs in the program the run's steps use).
CHUNK_STEPS = 16

#: The scalars every global chunk records per step (besides the ``record`` fields).
_CHUNK_SCALARS = {"t": jnp.float64, "step_dt": jnp.float64}


@sized_jit(static_argnames=("grid", "chunk_steps", "record"), loop=True)
def _run_chunk(state, params, t_end, dt, max_steps, grid, chunk_steps, record=()):
    """Up to ``min(chunk_steps, max_steps)`` steps, the last one clamped to t_end.

    The chunk stops at the first step whose error bits are set and returns the
    state before it (``k`` counts the good steps); the diagnostics include the
    failed step, so the driver can reallocate and go on from there: a failed
    step's values (an h solved on truncated tables) never feed later steps or
    the capacities measured from their reports.

    Every step's ``t`` and step size ``step_dt`` are recorded, with ``record``
    (state field names) also its values of those fields, stacked along a leading
    axis of length ``chunk_steps`` (rows from ``k`` on are not steps taken).
    """
    def cond(carry):
        st, dg, k, _ = carry
        return (k < chunk_steps) & (k < max_steps) & (st.t < t_end) & (dg.error == 0)

    def body(carry):
        new, d, size = _clamped_step(carry[0], params, t_end, dt, grid)
        row = {**{f: getattr(new, f) for f in record}, "t": new.t, "step_dt": size}
        return _taken_and_recorded(carry, new, d, row)

    rec = _record_buffers(state, chunk_steps, record, _CHUNK_SCALARS)
    init = (state, StepDiag.zero(state.x.shape[0], grid.n_levels), jnp.asarray(0, jnp.int32),
            rec)
    return jax.lax.while_loop(cond, body, init)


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
    return drive(lambda g: initialise_jit(state, params, g), state, params, grid)[0]


def _check_dt_set(state: State) -> None:
    val = _host(state.dt)
    if val is not None and not np.isfinite(val):
        raise ValueError("state.dt is not set: call jaxsph.initialise first, or pass dt")


def step(state: State, params: Params, dt=None, grid: cells.CellGrid | None = None) -> State:
    """One KDK step (``equations.md`` §5), differentiable with grad and jvp.

    Parameters
    ----------
    state : State
        Synchronised, initialised state.
    params : Params
        Run parameters.
    dt : float, optional
        Step size; None takes the state's CFL step (`integrate.step_size`).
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
    check_input(state, params)
    if dt is None:
        _check_dt_set(state)
    size = step_size(state, dt)
    return drive(lambda g: step_jit(state, params, size, g), state, params, grid)[0]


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
        Fixed step size; None takes each state's CFL step (`integrate.step_size`).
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
        _check_dt_set(state)
    dt_ = jnp.asarray(jnp.nan if dt is None else dt, jnp.float64)
    return drive(lambda g: evolve_jit(state, params, n_steps, dt_, g), state, params, grid)[0]


class RunInfo(NamedTuple):
    """Where `run` stands: passed to its callback after each chunk, and returned.

    Attributes
    ----------
    steps : int
        Steps taken so far.
    t : float
        Current time.
    grid : cells.CellGrid
        Capacities in use (pass them to the next `run` to compile nothing new).
    redos : int
        Reallocations so far after a failed step (each failed step is redone).
    records : dict of ndarray, optional
        With ``record``, in a callback: the chunk's steps, ``records[field][j]``
        after its j-th step (also ``t`` and the step size ``step_dt``).
    log : list of StepLogRow
        One row per step of the run so far (`STEP_LOG_COLUMNS`: the step log of
        ``jaxsph run --log``).
    bin_histogram : ndarray of int, optional
        With time bins: particles per bin (0 .. MAX_BIN) now.
    """

    steps: int
    t: float
    grid: cells.CellGrid
    redos: int
    records: dict | None = None
    log: list = []
    bin_histogram: np.ndarray | None = None


#: The columns of the step log (``docs/timebins.md``, ``--log FILE``), as SWIFT's
#: ``timesteps.txt`` lists them: step, time after it, its size, the smallest and
#: largest active bin, active particles, limiter wake-ups.
STEP_LOG_COLUMNS = ("step", "time", "dt", "bin_min", "bin_max", "updates", "wakeups")


class StepLogRow(NamedTuple):
    """One step of the step log (`STEP_LOG_COLUMNS`)."""

    step: int
    time: float
    dt: float
    bin_min: int
    bin_max: int
    updates: int
    wakeups: int

    def line(self) -> str:
        """Return the row as the log file writes it (the C engine's format)."""
        return (f"{self.step:d} {self.time!r} {self.dt!r} {self.bin_min:d} {self.bin_max:d} "
                f"{self.updates:d} {self.wakeups:d}")


def step_log_header() -> str:
    """Return the first line of a step log."""
    return "# " + " ".join(STEP_LOG_COLUMNS)


def run(state: State, params: Params, t_end: float = np.inf, *, max_steps: int | None = None,
        dt: float | None = None, callback: Callable | None = None, grid: cells.CellGrid |
        None = None, chunk_steps: int = CHUNK_STEPS, record: tuple[str, ...] = ()):
    """Run to ``t_end`` or through ``max_steps`` steps in jitted chunks (host driver).

    Each chunk is a `lax.while_loop` of up to ``chunk_steps`` steps; the step
    that would pass ``t_end`` is shortened to land on it exactly (`land_on`).
    After a chunk the error bits are read. A chunk stops before its first failed
    step; a capacity overflow then reallocates (`allocate`) and the run goes on
    from that state (the failed step is redone); unconverged h or non-finite
    values raise. Not differentiable (use `evolve`).

    Parameters
    ----------
    state : State
        State to start from; initialised first if its ``dt`` is not set.
    params : Params
        Run parameters.
    t_end : float
        End time (default none: give ``max_steps``).
    max_steps : int, optional
        Stop after this many steps even before t_end.
    dt : float, optional
        Fixed step size (cross-checks); default the CFL step.
    callback : callable, optional
        ``callback(state, info: RunInfo)`` after every chunk; returning False stops.
    grid : cells.CellGrid, optional
        Initial capacities, e.g. the ``info.grid`` of an earlier run; measured
        when omitted.
    chunk_steps : int
        Steps per jitted chunk (errors are read once per chunk).
    record : tuple of str
        State fields to record after every step and hand to the callback
        (`RunInfo.records`), e.g. for a step-by-step comparison.

    Returns
    -------
    state : State
        State at ``t_end`` (or after ``max_steps``).
    info : RunInfo
        Steps taken, time, the capacities it ended with, reallocations.
    """
    t_end = float(t_end)
    check_input(state, params, values=True)
    if params.integrator == "bins":
        if dt is not None:
            raise checks.InputError(f"a fixed dt ({checks.fmt(dt)}) needs integrator = global "
                                    "(--set integrator=global); with time bins each particle "
                                    "takes its own step", field="dt")
        return _run_bins(state, params, t_end, max_steps=max_steps, callback=callback,
                         grid=grid, chunk_steps=chunk_steps, record=record)
    if max_steps is None and not np.isfinite(t_end):
        raise ValueError("give a finite t_end or max_steps")
    if not np.isfinite(float(_host(state.dt))):
        state = initialise(state, params, grid)
    record = tuple(record)
    dt_ = jnp.asarray(jnp.nan if dt is None else dt, jnp.float64)
    steps, redos, tries, log, n = 0, 0, 0, [], state.n
    limit = np.iinfo(np.int32).max if max_steps is None else int(max_steps)
    t_end_ = jnp.asarray(t_end, jnp.float64)
    while float(_host(state.t)) < t_end and steps < limit:
        left = jnp.asarray(limit - steps, jnp.int32)
        if grid is None:
            grid = allocate(state, params)
        new, diag, k, rec = _run_chunk(state, params, t_end_, dt_, left, grid,
                                       int(chunk_steps), record)
        k = int(k)
        rec_t, rec_dt = rec["t"], rec["step_dt"]
        err = int(_host(diag.error))
        if err:      # the chunk stopped before its failed step: repair, go on from there
            tries = 1 if k else tries + 1
            if not repairable(err, diag, grid, params) or tries > MAX_REDO:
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
        if k:
            t_rec, dt_rec = np.asarray(rec_t)[:k], np.asarray(rec_dt)[:k]
            log += [StepLogRow(steps + j + 1, float(t_rec[j]), float(dt_rec[j]), 0, 0, n, 0)
                    for j in range(k)]
        steps += k
        if callback is not None and k:
            records = {f: np.asarray(a)[:int(k)] for f, a in rec.items()} if record else None
            info = RunInfo(steps=steps, t=float(_host(state.t)), grid=grid, redos=redos,
                           records=records, log=log)
            if callback(state, info) is False:
                break
    return state, RunInfo(steps=steps, t=float(_host(state.t)), grid=grid, redos=redos,
                          log=log)


# The driver of runs with time bins lives beside this one (`jaxsph.bins_driver`); its
# entry points are this module's too.
from jaxsph.bins_driver import (  # noqa: E402  (it imports the names above)
    _run_bins,
    bins_step_phases,
    has_time_line,
    start_bins,
)

__all__ = ["RunInfo", "StepLogRow", "allocate", "bins_step_phases", "check_errors",
           "check_input", "drive", "evolve", "has_time_line", "initialise", "repairable",
           "run", "start_bins", "step", "step_log_header", "_run_bins"]
