"""Density loop and h solve (equations.md §2–3, conventions.md)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import DIM, DIM_KERNEL_LOOPS, ETA, lattice_state, random_state
from loops import density_on_state, ghost_on_state

from jaxsph import driver
from jaxsph.oracle import brute, kernels

#: A lattice sum of the kernel is not its integral: on a simple cubic lattice at
#: eta = 1.2348 the measured |rho - 1| is 1.5e-4 / 1.9e-3 / 4.0e-3 (cubic spline,
#: 1D/2D/3D) and 1.6e-2 / 2.1e-2 / 1.8e-2 (Wendland C2, whose few-neighbour bias is
#: known, Dehnen & Aly 2012 §2.5). Tolerances: 1.5x the measured value.
RTOL_RHO_LATTICE = {("cubic_spline", 1): 2.3e-4, ("cubic_spline", 2): 2.8e-3,
                    ("cubic_spline", 3): 6e-3, ("wendland_c2", 1): 2.4e-2,
                    ("wendland_c2", 2): 3.1e-2, ("wendland_c2", 3): 2.7e-2}
#: SPH's velocity-derivative estimates are exact only in the continuum; on the
#: lattice the measured error of div v (v = x) is 0.6 / 0.9 / 3.1 % (cubic) and
#: 7.7 / 11 / 9.4 % (Wendland C2); curl_z of (y, -x, 0) 0.9 / 2.1 % (cubic 2D/3D)
#: and 11 / 6.3 % (Wendland). Tolerances: 1.5x.
RTOL_DIV_LATTICE = {("cubic_spline", 1): 9e-3, ("cubic_spline", 2): 1.4e-2,
                    ("cubic_spline", 3): 4.7e-2, ("wendland_c2", 1): 0.12,
                    ("wendland_c2", 2): 0.16, ("wendland_c2", 3): 0.14}
#: Every lattice particle sees the same neighbourhood: fields agree to round-off.
RTOL_UNIFORM = 1e-12
#: Converged h: |h^d n - eta^d| <= tol h F' ~ d tol eta^d; 1e-11 covers d <= 3.
RTOL_H_SOLVE = 1e-11
#: Cells-based sums against the O(N^2) twin (summation order only).
RTOL_TWIN = 1e-12
#: Implicit-derivative gradient against central differences (step 1e-6).
RTOL_GRAD = 1e-6

LATTICE_N = {1: 40, 2: 16, 3: 12}


def _interior(state, params):
    """Particles farther than H from the periodic wrap on every active axis."""
    x = np.asarray(state.x)
    big_h = kernels.kernel_gamma(params.dim, params.kernel) * np.asarray(state.h)[:, None]
    d = params.dim
    return np.all((x[:, :d] > big_h) & (x[:, :d] < 1.0 - big_h), axis=1)


@pytest.mark.parametrize("dim,kernel", DIM_KERNEL_LOOPS)
def test_lattice_density(dim, kernel):
    state, params = lattice_state(LATTICE_N[dim], dim, kernel)
    out = density_on_state(state, params)
    assert int(out.error) == 0
    rho = np.asarray(out.rho)
    np.testing.assert_allclose(rho, 1.0, rtol=RTOL_RHO_LATTICE[(kernel, dim)])
    np.testing.assert_allclose(rho, rho[0], rtol=RTOL_UNIFORM)
    np.testing.assert_allclose(out.div_v, 0.0, atol=1e-14)
    np.testing.assert_allclose(out.rot_v, 0.0, atol=1e-14)


@pytest.mark.parametrize("dim,kernel", DIM_KERNEL_LOOPS)
def test_lattice_divergence_of_linear_field(dim, kernel):
    state, params = lattice_state(LATTICE_N[dim], dim, kernel)
    v = np.zeros_like(np.asarray(state.x))
    v[:, :dim] = np.asarray(state.x)[:, :dim]
    out = density_on_state(state.replace(v=jnp.asarray(v)), params)
    inner = _interior(state, params)
    assert inner.sum() >= 8
    div = np.asarray(out.div_v)[inner]
    np.testing.assert_allclose(div, dim, rtol=RTOL_DIV_LATTICE[(kernel, dim)])
    np.testing.assert_allclose(div, div[0], rtol=RTOL_UNIFORM)
    np.testing.assert_allclose(np.asarray(out.rot_v)[inner], 0.0, atol=1e-12)


@pytest.mark.parametrize("dim,kernel", [p for p in DIM_KERNEL_LOOPS if p.values[0] > 1])
def test_lattice_curl_of_rotation(dim, kernel):
    state, params = lattice_state(LATTICE_N[dim], dim, kernel)
    x = np.asarray(state.x)
    v = np.zeros_like(x)
    v[:, 0], v[:, 1] = x[:, 1], -x[:, 0]
    out = density_on_state(state.replace(v=jnp.asarray(v)), params)
    inner = _interior(state, params)
    rot = np.asarray(out.rot_v)[inner]
    np.testing.assert_allclose(rot[:, 2], -2.0, rtol=RTOL_DIV_LATTICE[(kernel, dim)])
    np.testing.assert_allclose(rot[:, :2], 0.0, atol=1e-12)
    np.testing.assert_allclose(np.asarray(out.div_v)[inner], 0.0, atol=1e-12)


@pytest.mark.parametrize("levels", ["default", "nested"])
@pytest.mark.parametrize("dim,kernel", DIM_KERNEL_LOOPS)
def test_matches_brute_force_twin(dim, kernel, levels):
    """Default: one grid level for these few particles; nested: every level h allows."""
    state, params = random_state(dim, {1: 120, 2: 300, 3: 500}[dim], kernel, seed=dim,
                                 h_spread=10.0)
    grid = driver.allocate(state, params, level_pairs=0 if levels == "nested" else None)
    assert (grid.n_levels >= 2) == (levels == "nested")
    out = density_on_state(state, params, grid)
    assert int(out.error) == 0
    ref = brute.density_loop_brute(state, params)
    for name, val in ref.items():
        scale = float(jnp.max(jnp.abs(val)))
        np.testing.assert_allclose(getattr(out, name), val, rtol=RTOL_TWIN,
                                   atol=RTOL_TWIN * scale, err_msg=name)


@pytest.mark.parametrize("dim,kernel", DIM_KERNEL_LOOPS)
def test_h_solve_converges_to_root(dim, kernel):
    state, params = random_state(dim, {1: 100, 2: 300, 3: 500}[dim], kernel, seed=10 + dim)
    # random positions: h differs a lot from the first guess; the driver redoes
    # the solve with a larger search radius until the table was complete
    out = driver.initialise(state, params)
    assert int(out.error) == 0, int(out.error)
    ref = brute.density_loop_brute(out, params)
    resid = np.asarray(out.h) ** dim * np.asarray(ref["wcount"]) - ETA ** dim
    assert np.max(np.abs(resid)) <= RTOL_H_SOLVE * ETA ** dim
    np.testing.assert_allclose(out.rho, ref["rho"], rtol=RTOL_TWIN)


@pytest.mark.parametrize("dim", DIM)
def test_h_solve_from_far_guesses(dim):
    """Guesses 3x too small or too large: brackets, clamps and oscillation guard."""
    state, params = lattice_state(LATTICE_N[dim], dim)
    rng = np.random.default_rng(dim)
    x = np.asarray(state.x).copy()
    x[:, :dim] = (x[:, :dim] + rng.normal(scale=0.05 / LATTICE_N[dim], size=x[:, :dim].shape)) % 1
    for factor in (1 / 3, 2.0):
        guess = state.replace(x=jnp.asarray(x), h=state.h * factor)
        out = driver.initialise(guess, params)
        assert int(out.error) == 0
        ref = brute.density_loop_brute(out, params)
        resid = np.asarray(out.h) ** dim * np.asarray(ref["wcount"]) - ETA ** dim
        assert np.max(np.abs(resid)) <= RTOL_H_SOLVE * ETA ** dim


def test_h_limits_pin_particles():
    state, params = lattice_state(LATTICE_N[2], 2)
    h_eq = float(state.h[0])
    params = params.replace(h_max=0.9 * h_eq)
    out, info = ghost_on_state(state, params)
    assert bool(jnp.all(info.converged))
    np.testing.assert_allclose(out.h, 0.9 * h_eq, rtol=1e-15)
    params = params.replace(h_max=float("inf"), h_min=1.1 * h_eq)
    out, info = ghost_on_state(state.replace(h=state.h * 1.1), params)
    np.testing.assert_allclose(out.h, 1.1 * h_eq, rtol=1e-15)


def test_unconverged_raises_naming_ids():
    state, params = lattice_state(LATTICE_N[2], 2)
    rng = np.random.default_rng(0)
    x = np.asarray(state.x).copy()
    x[:, :2] = (x[:, :2] + rng.normal(scale=0.1 / LATTICE_N[2], size=x[:, :2].shape)) % 1
    state = state.replace(x=jnp.asarray(x), id=state.id + 1000)
    with pytest.raises(RuntimeError, match=r"did not converge for \d+ particle\(s\) \(ids 10"):
        driver.initialise(state, params.replace(max_h_iterations=1))


@pytest.mark.parametrize("dim", DIM)
def test_gradient_through_h_solve(dim):
    state, params = random_state(dim, {1: 30, 2: 60, 3: 100}[dim], seed=20 + dim)
    grid = driver.allocate(state, params, search_margin=1.6)

    def loss(x):
        out, _ = ghost_on_state(state.replace(x=x), params, grid)
        return jnp.sum(out.rho ** 2)

    x0 = state.x
    g = jax.grad(loss)(x0)
    assert bool(jnp.all(jnp.isfinite(g)))
    rng = np.random.default_rng(dim)
    eps = 1e-6
    for _ in range(4):
        i, k = int(rng.integers(x0.shape[0])), int(rng.integers(dim))
        fd = (loss(x0.at[i, k].add(eps)) - loss(x0.at[i, k].add(-eps))) / (2 * eps)
        assert abs(float(g[i, k]) - float(fd)) <= RTOL_GRAD * float(jnp.max(jnp.abs(g)))
    # forward mode agrees with reverse mode
    t = jnp.zeros_like(x0).at[:, :dim].set(jnp.asarray(rng.normal(size=(x0.shape[0], dim))))
    _, tang = jax.jvp(loss, (x0,), (t,))
    assert float(tang) == pytest.approx(float(jnp.sum(g * t)), rel=1e-10)


def test_gradient_wrt_eta():
    state, params = random_state(2, 60, seed=5)
    grid = driver.allocate(state, params, search_margin=1.6)

    def loss(eta):
        out, _ = ghost_on_state(state, params.replace(eta=eta), grid)
        return jnp.sum(out.h)

    g = jax.grad(loss)(1.2348)
    fd = (loss(1.2348 + 1e-6) - loss(1.2348 - 1e-6)) / 2e-6
    assert float(g) == pytest.approx(float(fd), rel=1e-7)


@pytest.mark.parametrize("dim,kernel", DIM_KERNEL_LOOPS)
def test_no_nan_gradient_on_lattice(dim, kernel):
    """Self pairs at r = 0 and a vanishing curl must not poison gradients."""
    state, params = lattice_state(LATTICE_N[dim], dim, kernel)

    def loss(x, v):
        out, _ = ghost_on_state(state.replace(x=x, v=v), params)
        return jnp.sum(out.rho ** 2) + jnp.sum(out.div_v ** 2) + jnp.sum(out.rot_v ** 2)

    gx, gv = jax.grad(loss, argnums=(0, 1))(state.x, state.v)
    assert bool(jnp.all(jnp.isfinite(gx))) and bool(jnp.all(jnp.isfinite(gv)))
