"""Kernels: normalisation, derivatives, support, constants (equations.md §1)."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import DIM, DIM_KERNEL, ETA, lattice_state
from loops import density_on_state

from jaxsph.oracle import kernels

#: Quadrature of a piecewise polynomial with Gauss-Legendre: exact up to round-off.
RTOL_NORM = 1e-12  # equations.md §1
#: Central differences with step 1e-5 H: truncation ~1e-10, round-off ~1e-11.
RTOL_FD = 1e-7
#: Lattice sums of the kernel differ from the continuum integral (the lattice
#: tolerance of test_density); the weighted neighbour number inherits it.
RTOL_NGB_LATTICE = {"cubic_spline": 6e-3, "wendland_c2": 4e-2}


def _radial_integral(f, big_h, dim):
    """∫ f(|r|) d^d r over the ball of radius H, Gauss-Legendre on [0, H/2] and [H/2, H]."""
    nodes, weights = np.polynomial.legendre.leggauss(24)
    total = 0.0
    for a, b in ((0.0, 0.5 * big_h), (0.5 * big_h, big_h)):
        r = 0.5 * (b - a) * nodes + 0.5 * (a + b)
        wts = 0.5 * (b - a) * weights
        shell = {1: 2.0, 2: 2.0 * math.pi * r, 3: 4.0 * math.pi * r * r}[dim]
        total += float(np.sum(wts * shell * np.asarray(f(jnp.asarray(r)))))
    return total


@pytest.mark.parametrize("dim,kernel", DIM_KERNEL)
@pytest.mark.parametrize("h", [0.37, 1.0, 2.9])
def test_normalisation(dim, kernel, h):
    big_h = kernels.kernel_gamma(dim, kernel) * h
    total = _radial_integral(lambda r: kernels.w(r, h, dim, kernel), big_h, dim)
    assert abs(total - 1.0) <= RTOL_NORM


@pytest.mark.parametrize("dim,kernel", DIM_KERNEL)
def test_second_moment_fixes_gamma(dim, kernel):
    """h is twice the standard deviation: (1/d) ∫ r² W d^d r = (h/2)²."""
    h = 1.3
    big_h = kernels.kernel_gamma(dim, kernel) * h
    var = _radial_integral(lambda r: r * r * kernels.w(r, h, dim, kernel), big_h, dim) / dim
    assert var == pytest.approx((h / 2) ** 2, rel=1e-12)


@pytest.mark.parametrize("dim,kernel", DIM_KERNEL)
def test_derivatives_match_finite_differences(dim, kernel):
    h = 0.8
    big_h = kernels.kernel_gamma(dim, kernel) * h
    r = jnp.linspace(0.013, 0.987, 37) * big_h
    eps = 1e-5 * big_h
    fd_r = (kernels.w(r + eps, h, dim, kernel) - kernels.w(r - eps, h, dim, kernel)) / (2 * eps)
    scale = float(jnp.max(jnp.abs(fd_r)))
    np.testing.assert_allclose(kernels.dw_dr(r, h, dim, kernel), fd_r, rtol=RTOL_FD,
                               atol=RTOL_FD * scale)
    eh = 1e-5 * h
    fd_h = (kernels.w(r, h + eh, dim, kernel) - kernels.w(r, h - eh, dim, kernel)) / (2 * eh)
    scale = float(jnp.max(jnp.abs(fd_h)))
    np.testing.assert_allclose(kernels.dw_dh(r, h, dim, kernel), fd_h, rtol=RTOL_FD,
                               atol=RTOL_FD * scale)


@pytest.mark.parametrize("dim,kernel", DIM_KERNEL)
def test_autodiff_agrees_and_is_finite_at_zero_and_edge(dim, kernel):
    h = 1.1
    big_h = kernels.kernel_gamma(dim, kernel) * h
    r = jnp.array([0.0, 0.2 * big_h, 0.5 * big_h, 0.77 * big_h, big_h, 1.5 * big_h])
    grad_r = jax.vmap(jax.grad(lambda rr: kernels.w(rr, h, dim, kernel)))(r)
    np.testing.assert_allclose(grad_r, kernels.dw_dr(r, h, dim, kernel), rtol=1e-13, atol=1e-15)
    grad_h = jax.vmap(jax.grad(lambda hh, rr: kernels.w(rr, hh, dim, kernel)),
                      in_axes=(None, 0))(h, r)
    np.testing.assert_allclose(grad_h, kernels.dw_dh(r, h, dim, kernel), rtol=1e-13, atol=1e-15)
    second = jax.vmap(jax.grad(jax.grad(lambda rr: kernels.w(rr, h, dim, kernel))))(r)
    assert bool(jnp.all(jnp.isfinite(second)))


@pytest.mark.parametrize("dim,kernel", DIM_KERNEL)
def test_zero_beyond_support(dim, kernel):
    h = 0.6
    big_h = kernels.kernel_gamma(dim, kernel) * h
    r = big_h * jnp.array([1.0, 1.0 + 1e-15, 1.3, 10.0])
    for fn in (kernels.w, kernels.dw_dr, kernels.dw_dh):
        assert bool(jnp.all(fn(r, h, dim, kernel) == 0.0))
    assert float(kernels.w(0.999999 * big_h, h, dim, kernel)) > 0.0
    assert float(kernels.dw_dr(0.5 * big_h, h, dim, kernel)) < 0.0


@pytest.mark.parametrize("dim,kernel", DIM_KERNEL)
def test_self_value(dim, kernel):
    h = 0.7
    c = kernels.kernel_constant(dim, kernel)
    w_of_0 = 0.5 if kernel == "cubic_spline" else 1.0
    expect = c * w_of_0 / (kernels.kernel_gamma(dim, kernel) * h) ** dim
    assert float(kernels.w0(jnp.asarray(h), dim, kernel)) == pytest.approx(expect, rel=1e-15)
    assert float(kernels.dw_dr(0.0, h, dim, kernel)) == 0.0


def test_constants_are_full_precision():
    assert kernels.kernel_gamma(3, "cubic_spline") == 1.8257418583505538
    assert kernels.kernel_gamma(2, "cubic_spline") == math.sqrt(98 / 31)
    assert kernels.kernel_gamma(1, "wendland_c2") == math.sqrt(21 / 8)
    assert kernels.kernel_constant(3, "wendland_c2") == 21 / (2 * math.pi)
    with pytest.raises(ValueError, match="kernel"):
        kernels.kernel_gamma(3, "gaussian")
    with pytest.raises(ValueError, match="dim"):
        kernels.kernel_gamma(4, "cubic_spline")


@pytest.mark.parametrize("dim,expect", [(3, 48.0), (2, 15.1), (1, 4.28)],
                         ids=["dim=3", "dim=2", "dim=1"])
def test_neighbour_number_formula(dim, expect):
    ngb = kernels.neighbour_number(ETA, dim, "cubic_spline")
    assert round(ngb, {3: 1, 2: 1, 1: 2}[dim]) == expect


@pytest.mark.parametrize("dim,kernel", DIM_KERNEL)
def test_neighbour_number_on_lattice(dim, kernel):
    """V_d (gamma_K h)^d n_i at h = eta·spacing is N_ngb up to the lattice tolerance."""
    n = {1: 40, 2: 16, 3: 10}[dim]
    state, params = lattice_state(n, dim, kernel)
    out = density_on_state(state, params)
    gamma_k = kernels.kernel_gamma(dim, kernel)
    ngb = kernels.UNIT_BALL_VOLUME[dim] * (gamma_k * state.h) ** dim * out.wcount
    target = kernels.neighbour_number(ETA, dim, kernel)
    np.testing.assert_allclose(ngb, target, rtol=RTOL_NGB_LATTICE[kernel])


@pytest.mark.parametrize("dim", DIM)
def test_broadcasting(dim):
    r = jnp.linspace(0, 2, 12).reshape(3, 4)
    h = jnp.array([[0.5], [1.0], [1.5]])
    out = kernels.w(r, h, dim, "cubic_spline")
    assert out.shape == (3, 4)
    assert out.dtype == jnp.float64
