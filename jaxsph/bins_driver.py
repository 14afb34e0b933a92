"""The oracle's host driver for runs with time bins (``docs/timebins.md``).

`jaxsph.driver.run` hands a run with ``integrator = bins`` to `_run_bins`: lay the
time line and run the start-up (`start_bins`), take jitted chunks of steps up to
the tick of the end time (`_run_bins_chunk`), repair capacity overflows as the
global driver does, and drift every particle to that tick (the output drift). The
start-up is the first iteration of the chunk program (`bins.step` of a state whose
start-up is pending), so a run compiles one program for both.
`bins_step_phases` is one step with the state after each phase, for the
cross-check. The capacities, redo logic and error naming are `jaxsph.driver`'s.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from jaxsph import checks
from jaxsph.compilation import release_compiled_programs, sized_jit
from jaxsph.driver import (
    _CHUNK_SCALARS,
    CHUNK_STEPS,
    MAX_REDO,
    RunInfo,
    StepLogRow,
    _host,
    _record_buffers,
    _taken_and_recorded,
    allocate,
    check_errors,
    check_input,
    drive,
    repairable,
)
from jaxsph.oracle import bins, cells, timeline
from jaxsph.oracle.integrate import StepDiag
from jaxsph.oracle.state import Params, State

bins_step_jit = sized_jit(bins.step, static_argnames=("grid",))
drift_to_jit = sized_jit(bins.drift_to)


def _bins_step_phases(state, params, grid):
    return bins.step_phases(state, params, grid)[0].kick2


_bins_failed_jit = sized_jit(_bins_step_phases, static_argnames=("grid",))
_bins_phases_jit = sized_jit(bins.step_phases, static_argnames=("grid",))


def bins_step_phases(state: State, params: Params, grid: cells.CellGrid | None = None):
    """One step with bins at the next tick, with the state after each phase (host driver).

    Returns
    -------
    phases : bins.BinPhases
    info : bins.BinInfo
    grid : cells.CellGrid
        The capacities that worked (reallocated on an overflow).
    """
    box = {}

    def call(g):
        ph, diag, info, _ = _bins_phases_jit(state, params, g)
        box.update(ph=ph, info=info)
        return ph.timestep.replace(error=ph.timestep.error | diag.error), diag

    _, _, grid = drive(call, state, params, grid)
    return box["ph"], box["info"], grid


def has_time_line(state: State) -> bool:
    """Whether the state carries a time line and its bins (a run with bins has begun)."""
    tb, te = float(_host(state.time_begin)), float(_host(state.time_end))
    return bool(np.isfinite(tb) and np.isfinite(te) and np.all(_host(state.time_bin) > 0))


def start_bins(state: State, params: Params, t_end: float,
               grid: cells.CellGrid | None = None) -> tuple[State, cells.CellGrid]:
    """Lay the time line ``[state.t, t_end]`` and run the start-up (``timebins.md`` §6).

    Returns
    -------
    state : State
        At tick 0 with every particle in its first bin, kick1 applied.
    grid : cells.CellGrid
        The capacities used.
    """
    t0 = float(_host(state.t))
    if not (np.isfinite(t_end) and t_end > t0):
        raise checks.InputError(f"t_end is {checks.fmt(t_end)}: time bins need a finite end "
                                f"time after the start {checks.fmt(t0)} (it fixes the time "
                                "line)", field="t_end")
    check_input(state, params, values=True)
    state = bins.prepare_start_up(state.replace(error=np.int32(0), time_begin=np.float64(t0),
                                                time_end=np.float64(t_end)))
    new, info = _chunks(state, params, _output_tick(t_end, state), limit=0, callback=None,
                        grid=grid, chunk_steps=CHUNK_STEPS, record=())
    return new, info.grid


@sized_jit(static_argnames=("grid", "chunk_steps", "record"), loop=True)
def _run_bins_chunk(state, params, n_out, max_steps, grid, chunk_steps, record=()):
    """Run the start-up if pending, then up to ``min(chunk_steps, max_steps)`` steps.

    Steps with bins, while the next tick <= n_out. As `_run_chunk`: stops before the
    first step whose error bits are set. Records per step ``t``, ``step_dt``, the
    ticks and the active and woken counts (the step log), and the ``record`` fields.
    The start-up (`bins.start_up_pending`) is not a step: it counts in no ``k`` and
    records no row.

    The output drift stays a program of its own (`drift_to_jit`): it runs once per
    run at most, where a run ends between two steps' ticks, and inside this program
    it would be compiled into every run's chunk.
    """
    def cond(carry):
        st, dg, k, _ = carry
        steps = ((k < chunk_steps) & (k < max_steps) &
                 (timeline.next_tick(st.tick, st.time_bin) <= n_out))
        return (dg.error == 0) & (bins.start_up_pending(st) | steps)

    def body(carry):
        st = carry[0]
        new, d, info = bins.step(st, params, grid)
        row = {**{f: getattr(new, f) for f in record}, "t": new.t,
               "step_dt": new.t - st.t, "tick": info.tick,
               "updates": info.updates, "wakeups": info.wakeups}
        return _taken_and_recorded(carry, new, d, row, counts=~bins.start_up_pending(st))

    rec = _record_buffers(state, chunk_steps, record,
                          {**_CHUNK_SCALARS, "tick": jnp.int64, "updates": jnp.int32,
                           "wakeups": jnp.int32})
    init = (state, StepDiag.zero(state.x.shape[0], grid.n_levels), jnp.asarray(0, jnp.int32),
            rec)
    return jax.lax.while_loop(cond, body, init)


def _start_up_pending(state: State) -> bool:
    """Host `bins.start_up_pending`."""
    return bool(np.all(np.asarray(_host(state.time_bin)) == 0))


def _next_tick(state: State) -> int:
    """Host `timeline.next_tick` of the state (numpy: no program to compile)."""
    b = np.asarray(_host(state.time_bin), np.int64)
    n = int(_host(state.tick))
    d = np.maximum(np.where(b > 0, np.left_shift(np.int64(1), np.maximum(b, 0) + 1), 0), 1)
    return int(np.min(d * (n // d) + d))


def _last_step_tick(state: State) -> int:
    """Host `timeline.last_step_tick`."""
    b = np.asarray(_host(state.time_bin), np.int64)
    n = int(_host(state.tick))
    d = np.maximum(np.where(b > 0, np.left_shift(np.int64(1), np.maximum(b, 0) + 1), 0), 1)
    return int(np.max(d * (n // d)))


def _max_active_bin(n: int) -> int:
    """Host `timeline.max_active_bin` of one tick."""
    n = int(n)
    return timeline.MAX_BIN if n == 0 else (n & -n).bit_length() - 2


def _tau(state: State) -> float:
    """Host `bins.tau_of`."""
    tb, te = float(_host(state.time_begin)), float(_host(state.time_end))
    return (te - tb) / float(timeline.MAX_TICKS)


def _output_tick(t_out: float, state: State) -> int:
    """Host `timeline.output_tick`: ``trunc((t_out - time_begin) / tau)``."""
    tb = np.float64(_host(state.time_begin))
    return int(np.trunc((np.float64(t_out) - tb) / np.float64(_tau(state))))


def _histogram(state: State) -> np.ndarray:
    """Host `bins.bin_histogram`."""
    b = np.asarray(_host(state.time_bin))
    return np.bincount(b, minlength=timeline.MAX_BIN + 1).astype(np.int32)


def _log_rows(rec: dict, k: int, first: int, prev_step_tick: int, tau: float) -> list:
    """Step-log rows of a chunk's first ``k`` recorded steps, numbered from ``first``.

    ``dt`` and ``bin_min`` are measured from the previous *step's* tick (an output
    drift in between does not count), as SWIFT's ``timesteps.txt``.
    """
    r = {f: np.asarray(rec[f])[:k] for f in ("t", "tick", "updates", "wakeups")}
    prev = np.concatenate([[prev_step_tick], r["tick"][:-1]]).astype(np.int64)
    lo = [_max_active_bin(d) for d in r["tick"] - prev]
    hi = [_max_active_bin(n) for n in r["tick"]]
    dts = (r["tick"] - prev).astype(np.float64) * tau
    return [StepLogRow(first + j, float(r["t"][j]), float(dts[j]), int(lo[j]), int(hi[j]),
                       int(r["updates"][j]), int(r["wakeups"][j])) for j in range(k)]


def _run_bins(state: State, params: Params, t_end: float, *, max_steps, callback, grid,
              chunk_steps, record):
    """`run` with time bins: start-up if needed, steps up to the tick of t_end, output drift.

    A state without a time line gets ``[state.t, t_end]`` and the start-up; one
    with a time line continues on it (t_end, inf: its end). The run stops after
    the last step whose tick is <= the tick of t_end (``timebins.md`` §7) and
    drifts every particle to that tick, unless ``max_steps`` stopped it first.
    """
    record = tuple(record)
    if not has_time_line(state):
        state, grid = start_bins(state, params, t_end, grid)
    te = float(_host(state.time_end))
    if not np.isfinite(t_end):
        t_end = te
    if t_end > te:
        raise checks.InputError(f"t_end is {checks.fmt(t_end)}, beyond the end of the state's "
                                f"time line ({checks.fmt(te)})", field="t_end")
    n_out = _output_tick(t_end, state)
    if n_out < int(_host(state.tick)):
        raise checks.InputError(f"t_end is {checks.fmt(t_end)}, before the state's time "
                                f"{checks.fmt(float(_host(state.t)))}", field="t_end")
    limit = np.iinfo(np.int32).max if max_steps is None else int(max_steps)
    return _chunks(state, params, n_out, limit=limit, callback=callback, grid=grid,
                   chunk_steps=chunk_steps, record=record)


def _chunks(state: State, params: Params, n_out: int, *, limit: int, callback, grid,
            chunk_steps, record):
    """Run chunks of steps up to tick ``n_out``, then the output drift (`_run_bins`).

    At most ``limit`` steps, the start-up first if pending, overflows repaired.
    """
    steps, redos, tries, log = 0, 0, 0, []
    stopped = False
    prev_step_tick = _last_step_tick(state)
    tau = _tau(state)
    while _start_up_pending(state) or (steps < limit and _next_tick(state) <= n_out):
        if grid is None:
            grid = allocate(state, params)
        new, diag, k, rec = _run_bins_chunk(state, params, np.int64(n_out),
                                            np.int32(limit - steps), grid,
                                            int(chunk_steps), record)
        k = int(k)
        err = int(_host(diag.error))
        if err:
            tries = 1 if k else tries + 1
            if not repairable(err, diag, grid, params) or tries > MAX_REDO:
                failed = _bins_failed_jit(new, params, grid)
                check_errors(failed.replace(error=failed.error | diag.error), diag, params)
            redos += 1
            grid = allocate(new, params, previous=grid, diag=diag)
            release_compiled_programs()
        else:
            tries = 0
        state = new
        log += _log_rows(rec, k, steps + 1, prev_step_tick, tau)
        if k:
            prev_step_tick = int(np.asarray(rec["tick"])[k - 1])
        steps += k
        if callback is not None and k:
            records = {f: np.asarray(a)[:k] for f, a in rec.items()} if record else None
            info = RunInfo(steps=steps, t=float(_host(state.t)), grid=grid, redos=redos,
                           records=records, log=log, bin_histogram=_histogram(state))
            if callback(state, info) is False:
                stopped = True
                break
    if not stopped and steps < limit and int(_host(state.tick)) < n_out:
        state = drift_to_jit(state, params, np.int64(n_out))
    return state, RunInfo(steps=steps, t=float(_host(state.t)), grid=grid, redos=redos,
                          log=log, bin_histogram=_histogram(state))
