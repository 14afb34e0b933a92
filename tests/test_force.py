"""Force loop: symmetry, conservation, lattice at rest, brute-force twin (equations.md §4)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import DIM, DIM_KERNEL_LOOPS, lattice_state, stirred
from loops import force_on_state

from jaxsph import driver
from jaxsph.oracle import brute, cells, force, integrate

#: equations.md §4: momentum pairwise; round-off of the row sums only.
RTOL_MOMENTUM = 1e-13
#: Energy: pairwise too; the per-particle v·a and du/dt sums add round-off.
RTOL_ENERGY = 1e-12
#: Cells-based sums against the O(N^2) twin (summation order only).
RTOL_TWIN = 1e-12
#: A lattice at rest: forces cancel by symmetry up to round-off of P/(rho h).
ATOL_LATTICE = 1e-11


def _initialised_random(dim, kernel="cubic_spline"):
    state, params, _ = stirred(dim, kernel)
    return state, params


@pytest.mark.parametrize("dim,kernel", DIM_KERNEL_LOOPS)
def test_conservation_one_evaluation(dim, kernel):
    state, params = _initialised_random(dim, kernel)
    m, v, a, du = state.m, state.v, state.a_hydro, state.u_dt
    assert float(jnp.max(jnp.abs(a))) > 0
    mom = jnp.sum(m[:, None] * a, axis=0)
    scale = float(jnp.sum(m * jnp.linalg.norm(a, axis=1)))
    assert float(jnp.max(jnp.abs(mom))) <= RTOL_MOMENTUM * scale
    vdota = jnp.sum(v * a, axis=1)
    power = float(jnp.sum(m * (vdota + du)))
    assert abs(power) <= RTOL_ENERGY * float(jnp.sum(m * jnp.abs(vdota)))
    assert bool(jnp.all(state.v_sig >= 2 * state.soundspeed))
    assert bool(jnp.any(state.balsara > 0))


@pytest.mark.parametrize("levels", ["default", "nested"])
@pytest.mark.parametrize("dim,kernel", DIM_KERNEL_LOOPS)
def test_matches_brute_force_twin(dim, kernel, levels):
    """Default: one grid level for these few particles; nested: every level h allows."""
    state, params = _initialised_random(dim, kernel)
    ref = brute.force_loop_brute(state, params)
    grid = driver.allocate(state, params, level_pairs=0 if levels == "nested" else None)
    assert (grid.n_levels >= 2) == (levels == "nested")
    out = force_on_state(state, params, grid)
    assert int(out.error) == 0
    for name, val in ref.items():
        scale = float(jnp.max(jnp.abs(val)))
        np.testing.assert_allclose(getattr(out, name), val, rtol=RTOL_TWIN,
                                   atol=RTOL_TWIN * scale, err_msg=name)
        # initialise computed the same fields in its own pass
        np.testing.assert_allclose(getattr(state, name), val, rtol=RTOL_TWIN,
                                   atol=RTOL_TWIN * scale, err_msg=name)


@pytest.mark.parametrize("dim,kernel", DIM_KERNEL_LOOPS)
def test_lattice_at_rest_has_no_acceleration(dim, kernel):
    n = {1: 40, 2: 16, 3: 12}[dim]
    state, params = lattice_state(n, dim, kernel)
    out = driver.initialise(state, params)
    scale = float(out.pressure[0] / (out.rho[0] * out.h[0]))
    assert float(jnp.max(jnp.abs(out.a_hydro))) <= ATOL_LATTICE * scale
    assert float(jnp.max(jnp.abs(out.u_dt))) <= ATOL_LATTICE * scale * float(out.h[0])
    assert float(jnp.max(jnp.abs(out.h_dt))) == 0.0
    np.testing.assert_allclose(out.v_sig, 2 * out.soundspeed, rtol=1e-15)
    np.testing.assert_allclose(out.balsara, 0.0, atol=0)


@pytest.mark.parametrize("dim", DIM)
def test_pair_term_is_antisymmetric(dim):
    """acc_ij = acc_ji: the pair term reads i and j symmetrically.

    Bitwise in IEEE arithmetic; XLA's CPU backend contracts a*b + c into FMAs
    (its LLVM target allows FP-op fusion), which breaks the tie at 1 ulp, so the
    check allows 1e-14 of the largest term.
    """
    state, params = _initialised_random(dim)
    x = state.x
    n = x.shape[0]
    dx = cells.minimum_image(x[:, None, :] - x[None, :, :], params.box, dim)
    from jaxsph.oracle import iact

    r, inv_r = iact.safe_norm(dx)
    dv = state.v[:, None, :] - state.v[None, :, :]
    pi = {k: getattr(state, k)[:, None] for k in force.FORCE_FIELDS}
    pj = {k: jnp.broadcast_to(getattr(state, k)[None, :], (n, n)) for k in force.FORCE_FIELDS}
    t = iact.force(r, inv_r, dx, dv, pi, pj, dim, params.kernel)
    acc, vsig = np.asarray(t.acc), np.asarray(t.v_sig)
    np.testing.assert_allclose(acc, acc.T, rtol=0, atol=1e-14 * np.abs(acc).max())
    np.testing.assert_allclose(vsig, vsig.T, rtol=0, atol=1e-14 * np.abs(vsig).max())


def test_gradient_of_force_evaluation():
    """d(Σ m |a|²)/dx through density, h solve and force, against central differences."""
    base, params, grid = stirred(2)

    def loss(x):
        out, _ = integrate.initialise(base.replace(x=x), params, grid)
        return jnp.sum(out.m * jnp.sum(out.a_hydro ** 2, axis=1))

    f = jax.jit(loss)
    g = jax.jit(jax.grad(loss))(base.x)
    rng = np.random.default_rng(0)
    eps = 1e-6
    for _ in range(4):
        i, k = int(rng.integers(base.x.shape[0])), int(rng.integers(2))
        fd = (f(base.x.at[i, k].add(eps)) - f(base.x.at[i, k].add(-eps))) / (2 * eps)
        assert abs(float(g[i, k] - fd)) <= 1e-6 * float(jnp.max(jnp.abs(g)))
