"""Time bins (docs/timebins.md): tick arithmetic, the bin rule, the step, the limiter."""

import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import DIM, HOT_STATE_T_END, hot_state, lattice_state

from jaxsph import driver
from jaxsph.oracle import bins, kernels, timeline
from jaxsph.oracle.timeline import MAX_BIN, MAX_TICKS

step_jit = jax.jit(bins.step, static_argnames=("grid",))
phases_jit = jax.jit(bins.step_phases, static_argnames=("grid",))


def _i(a):
    return np.asarray(a).tolist()


# ---------------------------------------------------------------- the time line (§1)


def test_tick_arithmetic_hand_worked():
    # Bin b steps 2^(b+1) ticks; bin 0 has no step.
    assert _i(timeline.bin_step(jnp.array([0, 1, 2, 3, 56]))) == [0, 4, 8, 16, 2**57]
    # bin(m) = floor(log2 m) - 1: the largest power of two <= m, as a bin.
    assert _i(timeline.bin_of_step(jnp.array([4, 5, 7, 8, 15, 16, 2**57, 2**57 + 1]))) == \
        [1, 1, 1, 2, 2, 3, 56, 56]
    # The largest active bin at tick n: the lowest set bit of n, minus one; all at 0.
    assert _i(timeline.max_active_bin(jnp.array([0, 4, 8, 12, 24, 16, 2**57]))) == \
        [MAX_BIN, 1, 2, 1, 2, 3, 56]
    # Steps of bin 2 (8 ticks) around ticks 8, 9, 15, 16: begin uses n - 1, so at an
    # aligned tick the step that ends there is returned.
    n = jnp.array([8, 9, 15, 16])
    assert _i(timeline.step_begin(n, 2)) == [0, 8, 8, 8]
    assert _i(timeline.step_end(n, 2)) == [8, 16, 16, 16]
    assert _i(timeline.next_end(n, 2)) == [16, 16, 16, 24]
    # Who is active at tick 24 = 8 * 3: bins 1 and 2, not 3 (16 does not divide 24).
    assert _i(timeline.is_active(jnp.array([1, 2, 3]), 24)) == [True, True, False]
    # Next tick of a run at 24 with particles in bins 1, 3, 5: 28 (bin 1 ends first).
    assert int(timeline.next_tick(24, jnp.array([1, 3, 5]))) == 28
    assert int(timeline.next_tick(24, jnp.array([3, 5]))) == 32


def test_time_line_end_is_exact():
    tau = timeline.time_base(0.0, 0.2)
    assert float(timeline.tick_time(MAX_TICKS, 0.0, 0.2)) == 0.2
    assert tau == 0.2 / 2**57
    # An output time maps to the tick below it (trunc).
    assert int(timeline.output_tick(0.1, 0.0, 0.2)) == MAX_TICKS // 2


# ---------------------------------------------------------------- the bin rule (§2)


def _choose(dt, b_old, min_ngb=timeline.NO_NEIGHBOUR_BIN, n=0, tau=1.0):
    return int(timeline.choose_bins(jnp.float64(dt), tau, jnp.int64(b_old), jnp.int64(min_ngb),
                                    jnp.int64(n)))


def test_bin_rule_power_of_two_rounding():
    # dt of 4 .. 7.99 ticks: bin 1 (4 ticks); 8 .. 15.99: bin 2; rounding is down.
    assert [_choose(d, 0) for d in (4.0, 7.999, 8.0, 15.9, 16.0)] == [1, 1, 2, 2, 3]
    # Below 4 ticks: bin 0, which the caller reports as a failure.
    assert _choose(3.99, 0) == 0
    # dt_max = inf (and anything past the time line) takes the largest bin.
    assert _choose(np.inf, 0) == MAX_BIN
    assert _choose(1e30, 0) == MAX_BIN


def test_bin_rule_neighbours_doubling_and_alignment():
    # The neighbour rule: at most 2 bins above the smallest neighbour bin.
    assert _choose(1000.0, 0, min_ngb=3) == 5
    # A step can at most double: from bin 4, a dt of 1000 ticks (bin 8) gives bin 5 ...
    assert _choose(1000.0, 4, n=64) == 5
    # ... but only on a tick that the new step divides: at n = 32 (bin 5 steps 64 ticks)
    # it stays in bin 4; at n = 64 it may grow.
    assert _choose(1000.0, 4, n=32) == 4
    assert _choose(1000.0, 4, n=64) == 5
    # Shrinking is always allowed, to any bin.
    assert _choose(9.0, 6, n=32) == 2


@functools.lru_cache(maxsize=None)
def _hot_state(dim: int):
    """`conftest.hot_state` and its capacities: bins spread over >= 4 at the start-up."""
    state, params = hot_state(dim)
    grid = driver.allocate(state, params, search_margin=1.8)
    return state, params, grid


def _started(dim, limiter=1, t_end=HOT_STATE_T_END):
    state, params, grid = _hot_state(dim)
    params = params.replace(limiter=limiter)
    started, grid = driver.start_bins(state, params, t_end, grid)
    return started, params, grid


def test_dt_min_failure_names_the_particle():
    state, params, grid = _hot_state(2)
    with pytest.raises(ValueError, match=r"time step of particle \d+ is .* below dt_min = 0.01"):
        driver.start_bins(state, params.replace(dt_min=0.01), 0.05, grid)


def test_time_line_too_coarse_is_an_error():
    state, params, grid = _hot_state(1)
    # A time line of 1e20 time units: 4 ticks are longer than the hot particles' steps.
    with pytest.raises(ValueError, match="smallest step of the time line"):
        driver.start_bins(state, params, 1e20, grid)


# ---------------------------------------------------------------- the step (§4)


@pytest.mark.parametrize("dim", DIM)
def test_start_up_populates_several_bins(dim):
    s, _, _ = _started(dim)
    used = np.unique(np.asarray(s.time_bin))
    assert used.min() >= 1 and used.size >= 4, used
    np.testing.assert_array_equal(np.asarray(s.tick), 0)


def test_step_by_hand_active_and_inactive():
    """One step at the next tick, checked field by field against the formulas of §4."""
    s, params, grid = _started(2, limiter=0)
    for _ in range(3):                      # a few steps in: mixed activity
        s, _, _ = step_jit(s, params, grid)
    ph, diag, info, _ = phases_jit(s, params, grid)
    assert int(diag.error) == 0
    n0, n = int(s.tick), int(ph.drift.tick)
    tau = float(bins.tau_of(s))
    active = np.asarray(timeline.is_active(s.time_bin, n))
    assert 0 < active.sum() < s.n and int(info.updates) == active.sum()
    delta = (n - n0) * tau
    # Drift, every particle.
    x = np.asarray(s.x + s.v_full * delta) % 1.0
    np.testing.assert_allclose(np.asarray(ph.drift.x)[:, :2], x[:, :2], rtol=0, atol=1e-15)
    np.testing.assert_array_equal(np.asarray(ph.drift.v), np.asarray(s.v + s.a_hydro * delta))
    w = np.asarray(s.h_dt / s.h) * delta
    # (XLA's exp and numpy's may differ in the last bit.)
    np.testing.assert_allclose(np.asarray(ph.drift.h), np.asarray(s.h) * np.exp(w), rtol=1e-15)
    new = ph.timestep
    # Inactive particles keep what the loops would write; only their drift shows.
    keep = ~active
    for name in ("a_hydro", "u_dt", "h_dt", "v_sig", "f_gradh", "balsara", "v_full", "u_full",
                 "time_bin", "rho_dh", "div_v"):
        np.testing.assert_array_equal(np.asarray(getattr(new, name))[keep],
                                      np.asarray(getattr(s, name))[keep], err_msg=name)
    np.testing.assert_array_equal(np.asarray(new.h)[keep], np.asarray(ph.drift.h)[keep])
    # Active: kick2 over the old step, kick1 over the new one, with the new a.
    b_old = np.asarray(s.time_bin).astype(np.int64)
    b_new = np.asarray(new.time_bin).astype(np.int64)
    half_old = (2 ** (b_old + 1) // 2).astype(float) * tau
    half_new = (2 ** (b_new + 1) // 2).astype(float) * tau
    a = np.asarray(new.a_hydro)
    v_exp = np.asarray(s.v_full) + a * half_old[:, None] + a * half_new[:, None]
    np.testing.assert_allclose(np.asarray(new.v_full)[active], v_exp[active], rtol=1e-14,
                               atol=1e-14 * np.abs(v_exp).max())
    # The predicted v of an active particle is its full velocity at the end of kick2.
    v_k2 = np.asarray(s.v_full) + a * half_old[:, None]
    np.testing.assert_allclose(np.asarray(new.v)[active], v_k2[active], rtol=1e-14,
                               atol=1e-14 * np.abs(v_k2).max())
    # Next tick: the first step end after n.
    assert float(new.dt) == (int(timeline.next_tick(n, new.time_bin)) - n) * tau


def _neighbour_bin_excess(state, params, active):
    """Largest b_j - b_i over active i and j within H_i (brute force)."""
    x = np.asarray(state.x)[:, :params.dim]
    d = x[:, None, :] - x[None, :, :]
    d -= np.round(d)
    r = np.sqrt((d * d).sum(-1))
    reach = kernels.kernel_gamma(params.dim, params.kernel) * np.asarray(state.h)
    b = np.asarray(state.time_bin)
    near = (r < reach[:, None]) & active[:, None] & ~np.eye(len(b), dtype=bool)
    return int(np.max(np.where(near, b[None, :] - b[:, None], -99)))


@pytest.mark.parametrize("limiter", [1, 0])
def test_limiter_keeps_neighbours_within_two_bins(limiter):
    s, params, grid = _started(2, limiter=limiter)
    worst, woken = -99, 0
    active = np.ones(s.n, bool)
    worst = _neighbour_bin_excess(s, params, active)
    for _ in range(12):
        new, _, info = step_jit(s, params, grid)
        active = np.asarray(timeline.is_active(s.time_bin, info.tick))
        worst = max(worst, _neighbour_bin_excess(new, params, active))
        woken += int(info.wakeups)
        s = new
    if limiter:
        assert worst <= timeline.NEIGHBOUR_MAX_DELTA_BIN and woken > 0
    else:  # without the limiter the hot spot's cold neighbours lag more than two bins
        assert worst > timeline.NEIGHBOUR_MAX_DELTA_BIN and woken == 0


@pytest.mark.parametrize("dim", DIM)
def test_one_bin_is_the_global_step(dim):
    """Every particle in one bin: bins and global (fixed dt = the bin's step) coincide.

    They differ only where docs/timebins.md §8 says: the predicted v and u are drifted
    (v + a dt) rather than rebuilt from the half step (v_half + a dt/2), the last bit;
    so the fields agree to 1e-13 relative, not bitwise.
    """
    n = {1: 48, 2: 12, 3: 6}[dim]
    state, params = lattice_state(n, dim)
    x = np.asarray(state.x)
    v = np.zeros_like(x)
    v[:, 0] = 1e-3 * np.sin(2 * np.pi * x[:, 0])
    state = state.replace(v=jnp.asarray(v), v_full=jnp.asarray(v))
    grid = driver.allocate(state, params)
    b_state, grid = driver.start_bins(state, params, 1.0, grid)
    b = np.unique(np.asarray(b_state.time_bin))
    assert b.size == 1, b
    dt = float(timeline.bin_step(int(b[0]))) * float(bins.tau_of(b_state))
    g_params = params.replace(integrator="global")
    g_state = driver.initialise(state, g_params, grid)
    for _ in range(4):
        b_state, _, _ = step_jit(b_state, params, grid)
        assert np.unique(np.asarray(b_state.time_bin)).size == 1
        g_state = driver.step(g_state, g_params, dt, grid=grid)
    # a and du/dt are small sums of pair terms of size c^2/h (and c^3/h) that cancel on a
    # near-uniform lattice: their round-off is relative to the terms, not to the sum, and
    # v's (v << c here) relative to the velocity scale c.
    c2_h = float(np.max(np.asarray(g_state.soundspeed) ** 2 / np.asarray(g_state.h)))
    c = float(np.max(np.asarray(g_state.soundspeed)))
    term = {"v": c, "a_hydro": c2_h, "u_dt": c2_h * c}
    for name in ("x", "v", "u", "h", "rho", "a_hydro", "u_dt"):
        a, g = np.asarray(getattr(b_state, name)), np.asarray(getattr(g_state, name))
        scale = term.get(name, max(np.abs(g).max(), 1e-300))
        assert np.abs(a - g).max() <= 1e-13 * scale, name
    assert float(b_state.t) == pytest.approx(float(g_state.t), rel=1e-15)


def test_run_log_and_histogram():
    state, params, grid = _hot_state(1)
    out, info = driver.run(state, params, 0.002, grid=grid)
    assert len(info.log) == info.steps > 4
    assert int(out.tick) == int(timeline.output_tick(0.002, 0.0, 0.002)) == MAX_TICKS
    assert info.bin_histogram.sum() == state.n
    for row in info.log:
        assert 1 <= row.updates <= state.n and row.bin_min <= row.bin_max
    assert info.log[-1].time == 0.002 and info.log[-1].updates == state.n
    assert sum(r.dt for r in info.log) == pytest.approx(0.002, rel=1e-12)


def test_fixed_dt_needs_the_global_integrator():
    state, params, grid = _hot_state(1)
    with pytest.raises(ValueError, match="needs integrator = global"):
        driver.run(state, params, 0.01, dt=1e-4, grid=grid)


def test_run_with_an_output_in_between_continues_the_same():
    """Running to t1 (with the output drift there) and on to t_end is a resumable path."""
    state, params, grid = _hot_state(1)
    direct, _ = driver.run(state, params, 0.002, grid=grid)
    half, _ = driver.run(state, params.replace(), 0.002, max_steps=0, grid=grid)
    mid, _ = driver.run(half, params, 0.001, grid=grid)
    end, _ = driver.run(mid, params, 0.002, grid=grid)
    # The output drift at 0.001 is a real drift: the paths may differ in the last bits
    # of h and rho (exp does not compose), never by more.
    for name in ("x", "v", "u", "h", "rho"):
        np.testing.assert_allclose(np.asarray(getattr(end, name)),
                                   np.asarray(getattr(direct, name)), rtol=1e-10, atol=1e-12)
    np.testing.assert_array_equal(np.asarray(end.tick), np.asarray(direct.tick))
