"""One step with time bins (``docs/timebins.md`` §4–§6): pure, jit-able, static shapes.

A step at tick n (the state's ``tick`` is the previous one) is five phases, the
same boundaries as the C engine's (``refsph_engine_drift_to``, ``_density``,
``_force``, ``_kick2``, ``_timestep``):

1. `drift_to` — every particle to tick n (§4.1);
2. `density_active` — tables, h solve, density loop and prepare force; the
   results are kept for the *active* particles only (bin <= max_active_bin(n)),
   the inactive keep their drifted h, rho, P, c and their stored f, B;
3. `force_active` — the force loop over all neighbours of every active particle
   (inactive ones enter with their drifted and stored values and receive
   nothing), end force, and the neighbour bin ``min_ngb``;
4. `kick2_active` — the second half kick over each active particle's own step;
5. `timestep_active` — new bins (`timeline.choose_bins`), the limiter (`limiter`)
   and kick1 of every particle that starts a step at n; then the next tick.

The oracle computes every particle and applies the results to the active set
(`jnp.where`): what matters are the numbers of the spec, not the work. The start-up
(§6) is phases 2–5 at tick 0 with every particle in bin 0 ("no step yet"): a state
prepared for it (`prepare_start_up`) takes it as its next "step" (`step_phases` checks
`start_up_pending`), so one program holds both, and a run compiles one chunk program
for its start-up and its steps.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from jaxsph.oracle import cells, ghost, hydro, kernels, timeline
from jaxsph.oracle.force import FORCE_FIELDS, force_loop
from jaxsph.oracle.integrate import (
    Loop1,
    StepDiag,
    loop_diag,
    nonfinite_error,
    particle_timestep,
    solve_density,
    wrap,
)
from jaxsph.oracle.limiter import wake_up_bins
from jaxsph.oracle.pairs import unpermute
from jaxsph.oracle.state import ErrorCode, Params, State

#: Fields the density phase sets for an active particle (density loop, prepare force).
DENSITY_FIELDS = ("rho", "rho_dh", "wcount", "wcount_dh", "div_v", "rot_v", "pressure",
                  "soundspeed", "f_gradh", "balsara")
#: Fields the force phase sets for an active particle.
FORCE_OUTPUTS = ("a_hydro", "u_dt", "h_dt", "v_sig")


class BinInfo(NamedTuple):
    """What one step with bins did (the columns of the step log).

    Attributes
    ----------
    tick, tick_prev : int64 scalar
        The step's tick and the one before it.
    updates : int32 scalar
        Active particles (those whose step ended at ``tick``).
    wakeups : int32 scalar
        Particles the limiter woke.
    min_ngb : array of int32, shape (N,)
        Smallest bin > 0 among each particle's force neighbours (active ones).
    """

    tick: jax.Array
    tick_prev: jax.Array
    updates: jax.Array
    wakeups: jax.Array
    min_ngb: jax.Array


def tau_of(state: State):
    """Time of one tick of the state's time line."""
    return timeline.time_base(state.time_begin, state.time_end)


def _where(mask, new, old):
    """Per-particle select: ``new`` where ``mask``, else ``old`` (any trailing shape)."""
    m = mask.reshape(mask.shape + (1,) * (jnp.ndim(new) - 1))
    return jnp.where(m, new, old)


def active_mask(state: State):
    """Particles whose step ends at the state's tick."""
    return timeline.is_active(state.time_bin, state.tick)


def kick(v_full, u_full, a, u_dt, delta):
    """Kick by per-particle intervals ``delta`` (``timebins.md`` §0, delta may be < 0)."""
    v = v_full + a * delta[:, None]
    u = jnp.maximum(u_full + u_dt * delta, u_full / 2.0)
    return v, u


def half_step(time_bin, tau):
    """Half of each particle's step in time: ``(bin_step(b) / 2) tau`` (0 in bin 0)."""
    return jnp.asarray(jnp.floor_divide(timeline.bin_step(time_bin), 2), jnp.float64) * tau


# ---------------------------------------------------------------------------
# The phases


def drift_to(state: State, params: Params, n) -> State:
    """Drift every particle from the state's tick to tick n (``timebins.md`` §4.1).

    Positions with the full velocity; predicted v, u with a, du/dt; h and rho
    with the exponential of ``w = (h_dt / h) delta``, h clamped to
    ``[h_min, h_max]``; P and c from the drifted rho and u. Sets ``tick``, ``t``.
    """
    n = jnp.asarray(n, jnp.int64)
    tau = tau_of(state)
    delta = jnp.asarray(n - state.tick, jnp.float64) * tau
    x = wrap(state.x + state.v_full * delta, params.box, params.dim)
    v = state.v + state.a_hydro * delta
    u = jnp.maximum(state.u + state.u_dt * delta, 0.0)
    w = (state.h_dt / state.h) * delta
    h = state.h * jnp.exp(w)
    rho = state.rho * jnp.exp(-params.dim * w)
    h = jnp.clip(h, params.h_min, params.h_max)
    p = hydro.pressure(rho, u, params.gamma)
    c = hydro.soundspeed(p, rho, params.gamma)
    return state.replace(x=x, v=v, u=u, h=h, rho=rho, pressure=p, soundspeed=c, tick=n,
                         t=timeline.tick_time(n, state.time_begin, state.time_end))


def density_active(state: State, params: Params, grid: cells.CellGrid, active):
    """Tables, h solve, density loop and prepare force, kept for the active particles.

    Returns
    -------
    state : State
        Active particles with their solved h and density/prepare-force fields.
    loop : integrate.Loop1
        The tables (reused by the force loop and the limiter).
    err : int32 scalar
        Error bits (an unconverged h counts only for an active particle).
    diag : StepDiag
        Capacity and solve diagnostics.
    """
    loop = solve_density(state, params, grid)
    o = loop.nb.order
    act = active[o]
    h = jnp.where(act, loop.h, state.h[o])
    parts = ghost.ghost(loop.pairs, loop.h, state.m[o], state.v[o], state.u[o], params)
    out = {k: _where(active, unpermute(parts[k], o), getattr(state, k)) for k in DENSITY_FIELDS}
    out["h"] = unpermute(h, o)
    unconverged = unpermute(~loop.info.converged, o) & active
    err = loop.nb.error | (loop.info.error & ErrorCode.H_EXCEEDS_SEARCH_RADIUS)
    err = err | jnp.where(jnp.any(unconverged), ErrorCode.H_UNCONVERGED, 0)
    err = jnp.asarray(err | ghost.box_fit_error(out["h"], params) |
                      nonfinite_error(out, ("rho", "h")), jnp.int32)
    return state.replace(**out), loop, err, loop_diag(loop, err, unconverged)


def force_active(state: State, params: Params, loop: Loop1, active):
    """Force loop and end force for the active particles; their neighbour bins.

    Every active particle sums over all its neighbours j (any activity, with
    their current fields); inactive particles keep their accelerations, rates
    and signal velocities.

    Returns
    -------
    state : State
    min_ngb : array of int32, shape (N,)
        Smallest bin > 0 among each particle's force neighbours
        (`timeline.NO_NEIGHBOUR_BIN` if none).
    err : int32 scalar
        NONFINITE if an active particle's force is not finite.
    """
    o = loop.nb.order
    fields = {k: getattr(state, k)[o] for k in FORCE_FIELDS}
    frc = force_loop(loop.pairs, state.v[o], fields, params.dim, params.kernel,
                     time_bin=state.time_bin[o])
    min_ngb = unpermute(frc.pop("min_ngb"), o)
    out = {k: _where(active, unpermute(frc[k], o), getattr(state, k)) for k in FORCE_OUTPUTS}
    err = jnp.asarray(nonfinite_error(out, ("a_hydro", "u_dt")), jnp.int32)
    return state.replace(**out), min_ngb, err


def kick2_active(state: State, params: Params, active) -> State:
    """Second half kick of the active particles over their own step, then P, c, v_sig.

    The predicted v, u become the full ones (``timebins.md`` §4.5).
    """
    delta = half_step(state.time_bin, tau_of(state))
    v_full, u_full = kick(state.v_full, state.u_full, state.a_hydro, state.u_dt, delta)
    p = hydro.pressure(state.rho, u_full, params.gamma)
    c = hydro.soundspeed(p, state.rho, params.gamma)
    new = dict(v_full=v_full, u_full=u_full, v=v_full, u=u_full, pressure=p, soundspeed=c,
               v_sig=jnp.maximum(state.v_sig, 2.0 * c))
    return state.replace(**{k: _where(active, a, getattr(state, k)) for k, a in new.items()})


def new_bins(state: State, params: Params, active, min_ngb):
    """Return the bins the active particles choose (``timebins.md`` §2) and the failures.

    Returns
    -------
    bins : array of int32, shape (N,)
        New bins of the active particles, the old ones of the others.
    below : array of bool, shape (N,)
        Active particles whose step is below dt_min or below the time line's
        smallest step (4 ticks).
    """
    dt = jnp.minimum(particle_timestep(state, params), jnp.asarray(params.dt_max, jnp.float64))
    b = timeline.choose_bins(dt, tau_of(state), state.time_bin, min_ngb, state.tick)
    below = active & ((dt < params.dt_min) | (b < 1))
    return jnp.where(active, b, state.time_bin).astype(jnp.int32), below


def timestep_active(state: State, params: Params, loop: Loop1, active, min_ngb):
    """Take the new bins, the limiter and kick1 (``timebins.md`` §4.6–4.8, §5); next tick.

    Returns
    -------
    state : State
        With the new bins, the kicked full velocities and energies, and ``dt``
        the time to the next tick.
    wakeups : int32 scalar
        Particles the limiter woke.
    err : int32 scalar
        DT_BELOW_MIN if an active particle's step is too small.
    below : array of bool, shape (N,)
        The particles that failed.
    """
    n = state.tick
    tau = tau_of(state)
    bins, below = new_bins(state, params, active, min_ngb)
    v_full, u_full = state.v_full, state.u_full
    starts = active
    wakeups = jnp.asarray(0, jnp.int32)
    if params.limiter:
        o = loop.nb.order
        h_reach = kernels.kernel_gamma(params.dim, params.kernel) * state.h
        woken_bin = unpermute(wake_up_bins(loop.pairs, active[o], bins[o], h_reach[o]), o)
        woken = woken_bin < bins
        wakeups = jnp.sum(woken).astype(jnp.int32)
        # An inactive woken particle: undo its kick1, kick to the last tick s' <= n of
        # the new step grid, then either kick1 on the new bin (s' < n) or start at n.
        mid = woken & ~active
        s = timeline.step_begin(n, bins)
        d_old, d_new = timeline.bin_step(bins), timeline.bin_step(woken_bin)
        s_new = s + d_new * jnp.floor_divide(n - s, jnp.maximum(d_new, 1))
        a, du = state.a_hydro, state.u_dt
        zero = jnp.zeros_like(state.u)
        undo = jnp.where(mid, -(jnp.asarray(jnp.floor_divide(d_old, 2), jnp.float64) * tau), zero)
        v_full, u_full = _kicked(mid, kick(v_full, u_full, a, du, undo), v_full, u_full)
        catch = jnp.where(mid, jnp.asarray(s_new - s, jnp.float64) * tau, zero)
        v_full, u_full = _kicked(mid, kick(v_full, u_full, a, du, catch), v_full, u_full)
        bins = jnp.where(woken, woken_bin, bins).astype(jnp.int32)
        late = mid & (s_new < n)
        v_full, u_full = _kicked(late, kick(v_full, u_full, a, du, half_step(bins, tau)),
                                 v_full, u_full)
        starts = active | (mid & (s_new == n))
    v_full, u_full = _kicked(starts, kick(v_full, u_full, state.a_hydro, state.u_dt,
                                          half_step(bins, tau)), v_full, u_full)
    n_next = timeline.next_tick(n, bins)
    dt = jnp.asarray(n_next - n, jnp.float64) * tau
    err = jnp.where(jnp.any(below), ErrorCode.DT_BELOW_MIN, 0).astype(jnp.int32)
    return state.replace(v_full=v_full, u_full=u_full, time_bin=bins, dt=dt), wakeups, err, below


def _kicked(mask, kicked, v_full, u_full):
    return _where(mask, kicked[0], v_full), _where(mask, kicked[1], u_full)


# ---------------------------------------------------------------------------
# A whole step


class BinPhases(NamedTuple):
    """The state after each phase of one step with bins (`step_phases`)."""

    start: State
    drift: State
    density: State
    force: State
    kick2: State
    timestep: State


def _after_drift(state: State, params: Params, grid: cells.CellGrid):
    """Phases 2–5 at the state's tick: (phases after drift, diag, info, below)."""
    active = active_mask(state)
    dens, loop, err1, diag = density_active(state, params, grid, active)
    frc, min_ngb, err2 = force_active(dens, params, loop, active)
    k2 = kick2_active(frc, params, active)
    ts, wakeups, err3, below = timestep_active(k2, params, loop, active, min_ngb)
    err = err1 | err2 | err3
    ts = ts.replace(error=state.error | err)
    diag = diag._replace(error=diag.error | err)
    info = BinInfo(tick=state.tick, tick_prev=state.tick, updates=jnp.sum(active).astype(jnp.int32),
                   wakeups=wakeups, min_ngb=min_ngb)
    return (dens, frc, k2, ts), diag, info, below


def prepare_start_up(state: State) -> State:
    """Return the state the start-up begins from: every particle in bin 0, at tick 0.

    ``v_full`` and ``u_full`` start as the initial v and u, h is the first guess;
    the state must carry its time line (``time_begin``, ``time_end``).
    """
    traced = isinstance(state.time_bin, jax.core.Tracer)
    xp = jnp if traced else np     # on the host: no eager program to compile
    return state.replace(time_bin=xp.zeros_like(state.time_bin), v_full=state.v,
                         u_full=state.u, tick=xp.zeros_like(state.tick),
                         t=xp.asarray(state.time_begin, xp.float64))


def start_up_pending(state: State):
    """Whether the state still needs its start-up: every particle in bin 0 (no step yet)."""
    return jnp.all(state.time_bin == 0)


def step_phases(state: State, params: Params, grid: cells.CellGrid):
    """One step at the next tick, or the start-up, with the state after each phase.

    A state whose start-up is pending (`start_up_pending`, as `prepare_start_up`
    leaves it) is not drifted: phases 2–5 run at its tick 0 (``drift`` is the
    start). Otherwise every particle drifts to the next tick first.

    Returns
    -------
    phases : BinPhases
    diag : StepDiag
    info : BinInfo
    below : array of bool, shape (N,)
        Particles whose new step failed the dt_min / smallest-step test.
    """
    pending = start_up_pending(state)
    n_next = jnp.where(pending, state.tick, timeline.next_tick(state.tick, state.time_bin))
    drifted = drift_to(state, params, n_next)
    drifted = jax.tree_util.tree_map(lambda a, b: jnp.where(pending, a, b), state, drifted)
    (dens, frc, k2, ts), diag, info, below = _after_drift(drifted, params, grid)
    info = info._replace(tick_prev=state.tick)
    return BinPhases(state, drifted, dens, frc, k2, ts), diag, info, below


def step(state: State, params: Params, grid: cells.CellGrid):
    """One step with bins at the next tick, or the start-up (jit-compatible; `step_phases`).

    Returns
    -------
    state : State
        After the step (tick = the step's tick, ``dt`` = time to the next one).
    diag : StepDiag
    info : BinInfo
    """
    phases, diag, info, _ = step_phases(state, params, grid)
    return phases.timestep, diag, info


def start_up(state: State, params: Params, grid: cells.CellGrid):
    """Run the start-up at tick 0 (``timebins.md`` §6): `step` of `prepare_start_up`'s state.

    Returns
    -------
    state : State
    diag : StepDiag
    info : BinInfo
    """
    return step(prepare_start_up(state), params, grid)


def start_up_phases(state: State, params: Params, grid: cells.CellGrid):
    """`start_up` with the state after each phase (``drift`` is the start)."""
    return step_phases(prepare_start_up(state), params, grid)


def bin_histogram(time_bin):
    """Particles per bin, an int32 array of length MAX_BIN + 1."""
    return jnp.zeros(timeline.MAX_BIN + 1, jnp.int32).at[time_bin].add(1)


def empty_info(n: int) -> BinInfo:
    """Return a `BinInfo` of no step (for scans)."""
    z = jnp.asarray(0, jnp.int32)
    t = jnp.asarray(0, jnp.int64)
    return BinInfo(t, t, z, z, jnp.zeros(n, jnp.int32))


__all__ = ["BinInfo", "BinPhases", "StepDiag", "active_mask", "bin_histogram", "density_active",
           "drift_to", "empty_info", "force_active", "kick", "kick2_active", "new_bins",
           "prepare_start_up", "start_up", "start_up_pending", "start_up_phases", "step",
           "step_phases", "tau_of", "timestep_active"]
