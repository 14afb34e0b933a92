"""Time integration: kicks, drift, time step, drivers, conservation, gradients (§5)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import DIM, lattice_state, stirred

from jaxsph import driver
from jaxsph.oracle import integrate, kernels
from jaxsph.oracle.state import ErrorCode, Params, State

#: Momentum: pairwise conservation plus round-off of one step's sums and kicks.
RTOL_MOMENTUM = 1e-13
#: Leapfrog with a fixed dt (0.5x the CFL step) over 8 steps of a random,
#: supersonically stirred state: the measured |dE/E| is ~1e-5; gate at 1e-4.
RTOL_ENERGY_RUN = 1e-4


def _energy(s):
    return float(jnp.sum(s.m * (0.5 * jnp.sum(s.v * s.v, axis=1) + s.u)))


def _momentum(s):
    return np.asarray(jnp.sum(s.m[:, None] * s.v, axis=0))


def _stirred(dim, n_part=None, seed=0):
    return stirred(dim)


@pytest.mark.parametrize("dim", DIM)
def test_step_conserves_mass_momentum_energy(dim):
    state, params, _ = _stirred(dim, seed=dim)
    p0, e0 = _momentum(state), _energy(state)
    scale = float(jnp.sum(state.m * jnp.linalg.norm(state.v, axis=1)))
    dt = 0.5 * float(state.dt)
    s = driver.evolve(state, params, 8, dt=dt)
    assert int(s.error) == 0
    np.testing.assert_array_equal(np.asarray(s.m), np.asarray(state.m))
    np.testing.assert_array_equal(np.asarray(s.id), np.asarray(state.id))
    assert np.max(np.abs(_momentum(s) - p0)) <= RTOL_MOMENTUM * scale
    assert abs(_energy(s) - e0) <= RTOL_ENERGY_RUN * e0
    assert float(s.t) == pytest.approx(8 * dt, rel=1e-15)
    np.testing.assert_array_equal(np.asarray(s.x[:, dim:]), 0.0)
    np.testing.assert_array_equal(np.asarray(s.v[:, dim:]), 0.0)


def test_step_matches_hand_written_kdk():
    state, params, grid = _stirred(2, seed=7)
    dt = 0.3 * float(state.dt)
    new = driver.step(state, params, dt, grid=grid)
    v_half = state.v + state.a_hydro * dt / 2
    u_half = jnp.maximum(state.u + state.u_dt * dt / 2, state.u / 2)
    x = (state.x + v_half * dt) % 1.0
    np.testing.assert_allclose(new.x, x, rtol=0, atol=1e-15)
    np.testing.assert_allclose(new.v, v_half + new.a_hydro * dt / 2, rtol=1e-15, atol=1e-15)
    np.testing.assert_allclose(new.u, jnp.maximum(u_half + new.u_dt * dt / 2, u_half / 2),
                               rtol=1e-15)
    p = (params.gamma - 1) * new.rho * new.u
    np.testing.assert_allclose(new.pressure, p, rtol=1e-15)
    np.testing.assert_allclose(new.soundspeed, jnp.sqrt(params.gamma * p / new.rho), rtol=1e-15)
    assert bool(jnp.all(new.v_sig >= 2 * new.soundspeed))
    assert float(new.dt) == pytest.approx(float(integrate.timestep(new, params)), rel=0)


def test_timestep_rule():
    state, params, _ = _stirred(3, seed=3)
    gamma_k = kernels.kernel_gamma(3, params.kernel)
    h, vs, hdt = (np.asarray(a) for a in (state.h, state.v_sig, state.h_dt))
    cfl = 2 * gamma_k * params.cfl * h / vs
    dth = np.abs(np.log(params.max_volume_change) / 3 * h / hdt)
    assert float(state.dt) == pytest.approx(min(cfl.min(), dth.min()), rel=1e-15)
    capped = integrate.timestep(state, params.replace(dt_max=1e-9))
    assert float(capped) == 1e-9


def test_drift_wraps_and_predicts():
    state, params, _ = _stirred(1, seed=4)
    state = state.replace(x=state.x.at[0, 0].set(1.0 - 1e-17), v=state.v.at[0, 0].set(2.0))
    half = integrate.kick1(state, 0.01)
    pred = integrate.drift(state, half, params, 0.01)
    x = np.asarray(pred.x[:, 0])
    assert np.all((x >= 0) & (x < 1))
    w = np.asarray(state.h_dt / state.h) * 0.01
    np.testing.assert_allclose(pred.h, np.asarray(state.h) * np.exp(w), rtol=1e-15)
    np.testing.assert_allclose(pred.rho, np.asarray(state.rho) * np.exp(-w), rtol=1e-15)
    wrapped = integrate.wrap(jnp.array([[1.0, 0.5, 0.0], [-1e-300, -0.25, 0.0],
                                        [2.5, 1.75, 0.0]]), jnp.ones(3), 2)
    assert bool(jnp.all((wrapped[:, :2] >= 0) & (wrapped[:, :2] < 1)))


def test_cfl_step_is_stopped_for_gradients():
    state, params, grid = _stirred(2, n_part=120, seed=5)
    a = driver.step(state, params, grid=grid)
    b = driver.step(state, params, float(state.dt), grid=grid)
    np.testing.assert_array_equal(np.asarray(a.x), np.asarray(b.x))

    def loss(u):
        s = driver.step(state.replace(u=u), params, grid=grid)
        return jnp.sum(s.m * s.u)

    g = jax.grad(loss)(state.u)
    assert bool(jnp.all(jnp.isfinite(g)))


def test_step_requires_a_time_step():
    state, params = lattice_state(8, 2)
    with pytest.raises(ValueError, match="initialise"):
        driver.step(state, params)


@pytest.mark.slow  # tests/test_gradients.py checks evolve gradients in CI
def test_evolve_gradient_matches_finite_differences():
    """Gradients through 3 steps (h solves included) against central differences.

    The h solve stops within h_tolerance of the root, which makes the forward map
    noisy at that level; 1e-14 (instead of 1e-12) keeps that noise far below the
    finite-difference signal.
    """
    state, params, grid = _stirred(2)
    params = params.replace(h_tolerance=1e-14)
    dt = 0.5 * float(state.dt)

    def loss(v):
        s = driver.evolve(state.replace(v=v), params, 3, dt=dt, grid=grid)
        return jnp.sum(s.m * s.u) + jnp.sum(s.x[:, 0] ** 2)

    g = jax.grad(loss)(state.v)
    rng = np.random.default_rng(1)
    eps = 1e-5
    for _ in range(3):
        i, k = int(rng.integers(state.x.shape[0])), int(rng.integers(2))
        fd = (loss(state.v.at[i, k].add(eps)) - loss(state.v.at[i, k].add(-eps))) / (2 * eps)
        assert abs(float(g[i, k] - fd)) <= 1e-6 * float(jnp.max(jnp.abs(g)))


@pytest.mark.slow  # two long compiles; evolve is exercised in CI by tests/test_gradients.py
def test_evolve_matches_repeated_steps():
    state, params, grid = _stirred(1, seed=11)
    dt = 0.5 * float(state.dt)
    s = state
    for _ in range(5):
        s = driver.step(s, params, dt, grid=grid)
    e = driver.evolve(state, params, 5, dt=dt, grid=grid)
    for name in ("x", "v", "u", "h", "rho", "a_hydro"):
        np.testing.assert_allclose(getattr(e, name), getattr(s, name), rtol=1e-13, atol=1e-15)
    e_cfl = driver.evolve(state, params, 2, grid=grid)
    s1 = driver.step(driver.step(state, params, grid=grid), params, grid=grid)
    np.testing.assert_allclose(e_cfl.x, s1.x, rtol=1e-13, atol=1e-15)


def test_run_ends_on_t_end_and_reports():
    state, params, _ = _stirred(1, seed=12)
    params = params.replace(integrator="global")  # the global driver (bins: test_timebins)
    t_end = 7.5 * float(state.dt)
    seen = []
    out, info = driver.run(state, params, t_end, callback=lambda s, info: seen.append(info),
                           chunk_steps=3)
    assert float(out.t) == t_end and info.t == t_end and info.steps == seen[-1].steps
    assert seen and seen[-1].t == t_end and seen[-1].steps >= 3
    assert [i.steps for i in seen] == sorted(i.steps for i in seen)
    stopped, info = driver.run(state, params, t_end, max_steps=2)
    assert float(stopped.t) < t_end and info.steps == 2
    fixed, info = driver.run(state, params, t_end, dt=t_end / 4)
    assert info.steps == 4 and float(fixed.t) == t_end
    counted, info = driver.run(state, params, max_steps=3, dt=t_end / 4)
    assert info.steps == 3 and float(counted.t) == pytest.approx(0.75 * t_end, rel=1e-15)
    with pytest.raises(ValueError, match="t_end or max_steps"):
        driver.run(state, params)


def test_run_redoes_after_overflow():
    state, params, grid = _stirred(2, n_part=200, seed=13)
    params = params.replace(integrator="global")
    t_end = 3 * float(state.dt)
    ref, _ = driver.run(state, params, t_end, grid=grid)
    redos = []
    out, _ = driver.run(state, params, t_end, grid=grid.with_capacities(max_neighbours=8),
                        callback=lambda s, info: redos.append(info.redos))
    assert redos[-1] >= 1
    np.testing.assert_allclose(out.x, ref.x, rtol=1e-13, atol=1e-15)
    np.testing.assert_allclose(out.u, ref.u, rtol=1e-13)


def _hot_spot_1d():
    """1D lattice with a hot centre: h grows there until a search radius outgrows a cell."""
    state, params = lattice_state(200, 1, u=1e-4)
    params = params.replace(integrator="global")
    u = np.asarray(state.u).copy()
    u[98:102] = 50.0
    state = driver.initialise(state.replace(u=jnp.asarray(u)), params)
    return state, params, driver.allocate(state, params)


def test_run_goes_on_from_the_step_before_a_failure():
    state, params, grid = _hot_spot_1d()
    runs = {}
    for chunk in (64, 1):
        infos = []
        out, _ = driver.run(state, params, 1.0, max_steps=12, chunk_steps=chunk, grid=grid,
                            callback=lambda s, info, infos=infos: infos.append(info))
        runs[chunk] = out, infos
    out, infos = runs[64]
    # The first 64-step chunk stopped before a failed step, mid-chunk, and the run went
    # on from there after the reallocation.
    assert infos[0].redos == 1 and 0 < infos[0].steps < 12
    assert infos[-1].steps == 12 and infos[-1].grid != grid
    # Every step is taken once, on the same grid, whatever the chunking: the same
    # trajectory. Not bitwise: XLA compiles the 1-step and the 64-step chunk programs
    # with different fusions, whose sums round differently in the last bits (measured
    # 2026-12-18: 1.7e-18 in v after one step, 2.3e-13 in a_hydro after 12); a step
    # taken twice, or a failed step's values fed on, differ by far more.
    one, one_infos = runs[1]
    assert one_infos[-1].steps == 12 and one_infos[-1].redos == infos[-1].redos
    np.testing.assert_array_equal(np.asarray(out.t), np.asarray(one.t))
    for name in ("x", "v", "u", "h", "rho"):
        a, b = np.asarray(getattr(out, name)), np.asarray(getattr(one, name))
        np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-12 * np.abs(b).max(),
                                   err_msg=name)


def test_no_in_step_rebuild_on_overflowed_tables():
    state, params, grid = _stirred(2, seed=15)
    small = grid.with_capacities(max_neighbours=4)
    new, diag = jax.jit(integrate.step, static_argnames="grid")(
        state, params, state.dt, small)
    # The h solve on truncated tables outran its search radius (which would have
    # rebuilt the tables for that h), but an overflowed call does not rebuild: its
    # report measures the tables of the guess h, which the repair can trust.
    assert int(diag.error) & ErrorCode.NEIGHBOUR_OVERFLOW
    assert float(diag.h_ratio) > 1.0
    assert int(diag.rebuilds) == 0
    s_guess = float(jnp.max(state.h)) * kernels.kernel_gamma(2, params.kernel) * 1.8
    assert float(diag.s_max) <= 1.1 * s_guess


def test_errors_are_flagged_under_jit():
    state, params, grid = _stirred(2, n_part=120, seed=14)
    small = grid.with_capacities(max_neighbours=4)
    new, diag = jax.jit(integrate.step, static_argnames="grid")(
        state, params, state.dt, small)
    assert int(new.error) & ErrorCode.NEIGHBOUR_OVERFLOW
    assert int(np.max(diag.max_count)) > 4
    with pytest.raises(TypeError, match="grid="):
        jax.jit(lambda s: driver.step(s, params))(state)


def test_rejects_float32_and_bad_shapes():
    state, params = lattice_state(8, 2)
    with pytest.raises(ValueError, match="jax_enable_x64"):
        driver.initialise(state.replace(x=state.x.astype(jnp.float32)), params)
    with pytest.raises(ValueError, match=r"h has shape"):
        driver.initialise(state.replace(h=state.h[:-1]), params)
    with pytest.raises(ValueError, match="h of particle 3 is -1"):
        driver.initialise(state.replace(h=state.h.at[3].set(-1.0)), params)
    with pytest.raises(ValueError, match="dim"):
        driver.initialise(state, params.replace(dim=4))


def test_search_radius_beyond_half_box_is_named():
    x = np.zeros((4, 3))
    x[:, 0] = [0.1, 0.35, 0.6, 0.85]
    state = State.from_arrays(x=x, v=np.zeros((4, 3)), m=np.ones(4), h=np.full(4, 0.2),
                              u=np.ones(4))
    with pytest.raises(ValueError, match="h of particle"):
        driver.initialise(state, Params(dim=1))
