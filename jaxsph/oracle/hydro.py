"""Per-particle hooks of Minimal SPH (``equations.md`` §3, ``docs/conventions.md``).

`end_density` finishes the density sums, `prepare_force` computes what the force
loop needs (equation of state, grad-h term, Balsara switch), `end_force` converts
the h-rate sum. The loops never see these equations; the C engine has the same
hooks (``hydro_end_density``, ``hydro_prepare_force``, ``hydro_end_force``).
Guards use the double ``where`` so that gradients stay finite.
"""

from __future__ import annotations

import jax.numpy as jnp


def safe_sqrt(x):
    """Return ``sqrt(x)`` for ``x >= 0``, with a finite gradient at 0 (0 there)."""
    pos = x > 0.0
    return jnp.where(pos, jnp.sqrt(jnp.where(pos, x, 1.0)), 0.0)


def safe_div(a, b):
    """Return ``a / b``, 0 where ``b == 0``, with finite gradients."""
    nz = b != 0.0
    return jnp.where(nz, a / jnp.where(nz, b, 1.0), 0.0)


def end_density(rho, div_v_sum, rot_v_sum):
    """Divide the velocity-derivative sums by the density (``equations.md`` §2).

    Parameters
    ----------
    rho : array, shape (N,)
        Density.
    div_v_sum : array, shape (N,)
        ``Σ_{j≠i} m_j (v_ij·x_ij) (1/r) ∂W/∂r``.
    rot_v_sum : array, shape (N, 3)
        ``Σ_{j≠i} m_j (v_ij × x_ij) (1/r) ∂W/∂r``.

    Returns
    -------
    div_v : array, shape (N,)
        ``-div_v_sum / rho``.
    rot_v : array, shape (N, 3)
        ``rot_v_sum / rho``.
    """
    return -div_v_sum / rho, rot_v_sum / rho[:, None]


def pressure(rho, u, gamma):
    """Ideal-gas pressure ``P = (gamma - 1) rho u``.

    Parameters
    ----------
    rho, u : array, shape (N,)
        Density and specific internal energy.
    gamma : float
        Adiabatic index.

    Returns
    -------
    array, shape (N,)
        P.
    """
    return (gamma - 1.0) * rho * u


def soundspeed(p, rho, gamma):
    """Sound speed ``c = sqrt(gamma P / rho)`` (0 where P = 0, finite gradient).

    Parameters
    ----------
    p, rho : array, shape (N,)
        Pressure and density.
    gamma : float
        Adiabatic index.

    Returns
    -------
    array, shape (N,)
        c.
    """
    return safe_sqrt(gamma * p / rho)


def prepare_force(h, u, rho, rho_dh, wcount, wcount_dh, div_v, rot_v, gamma, alpha, dim: int):
    """Equation of state, grad-h term and Balsara switch (conventions.md "Prepare force").

    Parameters
    ----------
    h, u : array, shape (N,)
        Converged smoothing length and predicted specific internal energy.
    rho, rho_dh, wcount, wcount_dh, div_v : array, shape (N,)
        Density-loop results at h.
    rot_v : array, shape (N, 3)
        Velocity curl.
    gamma, alpha : float
        Adiabatic index and viscosity alpha.
    dim : int
        Number of dimensions.

    Returns
    -------
    dict of array, shape (N,)
        ``pressure``, ``soundspeed``, ``f_gradh`` (0 if G < -0.9999) and
        ``balsara`` (0 if its denominator is 0).
    """
    p = pressure(rho, u, gamma)
    c = soundspeed(p, rho, gamma)
    phi = h / (dim * wcount)
    g = phi * wcount_dh
    ok = g >= -0.9999
    f_gradh = jnp.where(ok, phi * rho_dh / jnp.where(ok, 1.0 + g, 1.0), 0.0)
    abs_div = jnp.abs(div_v)
    r2 = rot_v[:, 0] * rot_v[:, 0] + rot_v[:, 1] * rot_v[:, 1] + rot_v[:, 2] * rot_v[:, 2]
    abs_rot = safe_sqrt(r2)
    denom = abs_div + abs_rot + 1e-4 * c / h
    balsara = safe_div(alpha * abs_div, denom)
    return dict(pressure=p, soundspeed=c, f_gradh=f_gradh, balsara=balsara)


def end_force(h_dt_sum, h, dim: int):
    """Finish the h rate: ``h_dt = h_dt_sum · h / d`` (``equations.md`` §4).

    Parameters
    ----------
    h_dt_sum : array, shape (N,)
        ``-Σ_j m_j (w_ij / r) / rho_j f_ij W'_i``.
    h : array, shape (N,)
        Smoothing length.
    dim : int
        Number of dimensions.

    Returns
    -------
    array, shape (N,)
        dh/dt.
    """
    return h_dt_sum * h / dim
