"""Pair interaction terms of the density and force loops (``equations.md`` §2 and §4).

Elementwise functions of broadcastable arrays: the loops call them on ``(N, K)``
neighbour blocks and reduce along the neighbour axis (``density.py``,
``force.py``). They never see the neighbour structure and apply no masks beyond
the kernel supports; the caller masks empty slots and ``j = i``.

Naming: subscript ``i`` is the receiving particle (the row), ``j`` the neighbour;
``dx = x_i - x_j`` (minimum image), ``dv = v_i - v_j`` (predicted velocities).

Vectors: the loops pass only the ``dim`` active components of ``dx`` and ``dv``
(the others are 0 by the input checks, ``equations.md``: "unused ones are 0"), so
a 1D run does a third of the vector arithmetic of a 3D one. Sums over
components run x, y, z in that order; the inactive components would add exact
zeros, so the results are those of the 3-component formulas. `cross` returns
only the components that can be non-zero and `vector3` puts them back.
"""

from __future__ import annotations

from typing import NamedTuple

import jax.numpy as jnp

from jaxsph.oracle import kernels


class DensityTerms(NamedTuple):
    """One pair's contributions to particle i's density sums (``equations.md`` §2).

    Attributes
    ----------
    rho, rho_dh, wcount, wcount_dh : array
        ``m_j W``, ``m_j ∂W/∂h``, ``W``, ``∂W/∂h`` at ``(r, h_i)``.
    div_v : array
        ``m_j (v_ij·x_ij) (1/r) ∂W/∂r`` (0 at r = 0); the loop divides by ``-rho_i``.
    rot_v : array, shape (..., c)
        ``m_j (v_ij × x_ij) (1/r) ∂W/∂r`` (0 at r = 0); the loop divides by ``rho_i``;
        the components `cross` returns.
    """

    rho: object
    rho_dh: object
    wcount: object
    wcount_dh: object
    div_v: object
    rot_v: object


def safe_norm(dx):
    """``|dx|`` along the last axis with a finite gradient at 0 (double ``where``).

    Parameters
    ----------
    dx : array, shape (..., c)
        Vectors (c = 1, 2 or 3 components, summed in order).

    Returns
    -------
    r : array, shape (...)
        Lengths.
    inv_r : array, shape (...)
        ``1/r``, 0 where r = 0.
    """
    r2 = dot(dx, dx)
    pos = r2 > 0.0
    r2_safe = jnp.where(pos, r2, 1.0)
    r_safe = jnp.sqrt(r2_safe)
    return jnp.where(pos, r_safe, 0.0), jnp.where(pos, 1.0 / r_safe, 0.0)


def cross(a, b):
    """Return ``a × b`` along the last axis, component order x, y, z, as SWIFT's.

    With c = 3 components the full product. With the active components of a 2D
    (c = 2) or 1D (c = 1) run, whose other components are 0, only the ones that
    can be non-zero: z, shape (..., 1), in 2D; none, shape (..., 0), in 1D.
    """
    c = a.shape[-1]
    if c == 3:
        return jnp.stack([a[..., 1] * b[..., 2] - a[..., 2] * b[..., 1],
                          a[..., 2] * b[..., 0] - a[..., 0] * b[..., 2],
                          a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]], axis=-1)
    if c == 2:
        return (a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0])[..., None]
    return jnp.zeros(a.shape[:-1] + (0,), a.dtype)


def vector3(a, first: int = 0):
    """Embed the (..., c) components ``a`` as components ``first ... first + c - 1`` of 3.

    ``vector3(a_active)`` for the active axes (x ... ), ``vector3(rot, 3 - c)``
    for the result of `cross` (the last components); the others are 0.
    """
    c = a.shape[-1]
    if c == 3:
        return a
    lead = jnp.zeros(a.shape[:-1] + (first,), a.dtype)
    tail = jnp.zeros(a.shape[:-1] + (3 - first - c,), a.dtype)
    return jnp.concatenate([lead, a, tail], axis=-1)


def dot(a, b):
    """Dot product along the last axis, summed x, y, z in that order (any c components)."""
    out = a[..., 0] * b[..., 0]
    for k in range(1, a.shape[-1]):
        out = out + a[..., k] * b[..., k]
    return out


def number_density(r, h_i, dim: int, kernel: str):
    """Return the terms the h solve needs: ``W(r, h_i)`` and ``∂W/∂h(r, h_i)``.

    Parameters
    ----------
    r : array, shape (N, K)
        Pair distances.
    h_i : array, shape (N, 1)
        Smoothing length of the row particle.
    dim : int
        Number of dimensions.
    kernel : str
        Kernel name.

    Returns
    -------
    w, dw_dh : array, shape (N, K)
        Kernel value and its h-derivative (0 outside the support).
    """
    w, dw_dr = kernels.w_dw_dr(r, h_i, dim, kernel)
    return w, -(dim * w + r * dw_dr) / h_i


def density(r, inv_r, dx, dv, m_j, h_i, dim: int, kernel: str) -> DensityTerms:
    """Pair terms of the density loop, ``equations.md`` §2.

    Parameters
    ----------
    r, inv_r : array, shape (N, K)
        Distance and its inverse (0 at r = 0).
    dx, dv : array, shape (N, K, c)
        ``x_i - x_j`` and ``v_i - v_j`` (active components, or all 3).
    m_j : array, shape (N, K)
        Neighbour masses.
    h_i : array, shape (N, 1)
        Smoothing length of the row particle.
    dim : int
        Number of dimensions.
    kernel : str
        Kernel name.

    Returns
    -------
    DensityTerms
        Unmasked pair contributions.
    """
    w, dw_dr = kernels.w_dw_dr(r, h_i, dim, kernel)
    dw_dh = -(dim * w + r * dw_dr) / h_i
    fac = m_j * dw_dr * inv_r
    return DensityTerms(rho=m_j * w, rho_dh=m_j * dw_dh, wcount=w, wcount_dh=dw_dh,
                        div_v=fac * dot(dv, dx), rot_v=fac[..., None] * cross(dv, dx))


class ForceTerms(NamedTuple):
    """One pair's contributions to particle i's force sums (``equations.md`` §4).

    Attributes
    ----------
    acc : array
        ``sph + visc``; ``dv_i/dt -= m_j acc x_ij``.
    u_dt : array
        ``m_j (f_ij P_i/rho_i^2 w_ij W'_i / r + visc w_ij / 2)``.
    h_dt : array
        ``-m_j (w_ij / r) / rho_j f_ij W'_i`` (times ``h_i/d`` in end force).
    v_sig : array
        ``c_i + c_j - 3 mu_ij``.
    """

    acc: object
    u_dt: object
    h_dt: object
    v_sig: object


def force(r, inv_r, dx, dv, pi: dict, pj: dict, dim: int, kernel: str) -> ForceTerms:
    """Pair terms of the force loop, in the operation order of ``equations.md`` §4.

    Parameters
    ----------
    r, inv_r : array, shape (N, K)
        Distance and its inverse (0 at r = 0; the caller masks r = 0 pairs).
    dx, dv : array, shape (N, K, c)
        ``x_ij`` and ``v_ij`` (predicted velocities; active components, or all 3).
    pi, pj : dict of array
        Row and neighbour particle quantities ``h m rho pressure soundspeed f_gradh
        balsara``, shapes (N, 1) and (N, K).
    dim : int
        Number of dimensions.
    kernel : str
        Kernel name.

    Returns
    -------
    ForceTerms
        Unmasked pair contributions.
    """
    dwi = kernels.dw_dr(r, pi["h"], dim, kernel)
    dwj = kernels.dw_dr(r, pj["h"], dim, kernel)
    f_ij = 1.0 - pi["f_gradh"] / pj["m"]
    f_ji = 1.0 - pj["f_gradh"] / pi["m"]
    w_ij = dot(dv, dx)
    mu_ij = jnp.minimum(w_ij, 0.0) * inv_r
    v_sig = pi["soundspeed"] + pj["soundspeed"] - 3.0 * mu_ij
    rho_bar = (pi["rho"] + pj["rho"]) / 2.0
    visc_pi = -0.25 * v_sig * (pi["balsara"] + pj["balsara"]) * mu_ij / rho_bar
    visc = 0.5 * visc_pi * (f_ij * dwi + f_ji * dwj) * inv_r
    p_rho2_i = pi["pressure"] / (pi["rho"] * pi["rho"])
    p_rho2_j = pj["pressure"] / (pj["rho"] * pj["rho"])
    sph = (f_ij * p_rho2_i * dwi + f_ji * p_rho2_j * dwj) * inv_r
    acc = sph + visc
    u_dt = pj["m"] * (f_ij * p_rho2_i * w_ij * dwi * inv_r + 0.5 * visc * w_ij)
    h_dt = -pj["m"] * (w_ij * inv_r) / pj["rho"] * f_ij * dwi
    return ForceTerms(acc=acc, u_dt=u_dt, h_dt=h_dt, v_sig=v_sig)
