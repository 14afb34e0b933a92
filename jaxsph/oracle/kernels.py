"""SPH smoothing kernels: cubic spline M4 and Wendland C2 in 1, 2 and 3 dimensions.

Conventions of ``equations.md`` §1 (Dehnen & Aly 2012, MNRAS 425, 1068): ``h`` is
twice the kernel's standard deviation, the support radius is ``H = gamma_K h`` and,
with ``q = r / H``,

    W(r, h)     = C / H^d · w(q)               (w(q) = 0 for q ≥ 1)
    ∂W/∂r(r, h) = C / H^(d+1) · w'(q)
    ∂W/∂h(r, h) = −(1/h) · [d·W + r·∂W/∂r]

The constants are kept at full double precision (``gamma_K`` as the exact square
roots, not SWIFT's 7-digit floats). Every function is elementwise and broadcasts
``r`` against ``h``; all are finite, with finite derivatives, at ``r = 0`` and at
``q = 1`` (the polynomial is evaluated at ``min(q, 1)``).
"""

from __future__ import annotations

import math

import jax.numpy as jnp

from jaxsph.oracle.state import KERNELS

__all__ = ["KERNELS", "kernel_gamma", "kernel_constant", "neighbour_number", "w", "dw_dr",
           "dw_dh", "w_dw_dr", "w0", "UNIT_BALL_VOLUME"]

#: gamma_K = H / h per (kernel, dim), equations.md §1.
_GAMMA = {
    ("cubic_spline", 1): math.sqrt(3.0),
    ("cubic_spline", 2): math.sqrt(98.0 / 31.0),
    ("cubic_spline", 3): math.sqrt(10.0 / 3.0),
    ("wendland_c2", 1): math.sqrt(21.0 / 8.0),
    ("wendland_c2", 2): math.sqrt(18.0 / 5.0),
    ("wendland_c2", 3): math.sqrt(15.0 / 4.0),
}

#: Normalisation C per (kernel, dim), equations.md §1.
_CONSTANT = {
    ("cubic_spline", 1): 8.0 / 3.0,
    ("cubic_spline", 2): 80.0 / (7.0 * math.pi),
    ("cubic_spline", 3): 16.0 / math.pi,
    ("wendland_c2", 1): 5.0 / 4.0,
    ("wendland_c2", 2): 7.0 / math.pi,
    ("wendland_c2", 3): 21.0 / (2.0 * math.pi),
}

#: Volume of the unit ball V_d.
UNIT_BALL_VOLUME = {1: 2.0, 2: math.pi, 3: 4.0 * math.pi / 3.0}


def _check(dim: int, kernel: str) -> None:
    if (kernel, dim) not in _GAMMA:
        if kernel not in KERNELS:
            raise ValueError(f"kernel is {kernel!r}, must be one of {', '.join(KERNELS)}")
        raise ValueError(f"dim is {dim}, must be 1, 2 or 3")


def kernel_gamma(dim: int, kernel: str) -> float:
    """Return gamma_K = H / h (``equations.md`` §1).

    Parameters
    ----------
    dim : int
        Number of dimensions, 1, 2 or 3.
    kernel : str
        ``"cubic_spline"`` or ``"wendland_c2"``.

    Returns
    -------
    float
        The support radius in units of h, e.g. sqrt(10/3) for the 3D cubic spline.
    """
    _check(dim, kernel)
    return _GAMMA[(kernel, dim)]


def kernel_constant(dim: int, kernel: str) -> float:
    """Return the normalisation C of ``W = C / H^d w(q)`` (``equations.md`` §1).

    Parameters
    ----------
    dim : int
        Number of dimensions, 1, 2 or 3.
    kernel : str
        ``"cubic_spline"`` or ``"wendland_c2"``.

    Returns
    -------
    float
        C, e.g. 16/pi for the 3D cubic spline.
    """
    _check(dim, kernel)
    return _CONSTANT[(kernel, dim)]


def neighbour_number(eta: float, dim: int, kernel: str) -> float:
    """Return the target neighbour number N_ngb = V_d (gamma_K eta)^d (``equations.md`` §1).

    Parameters
    ----------
    eta : float
        Resolution parameter (h^d n = eta^d).
    dim : int
        Number of dimensions, 1, 2 or 3.
    kernel : str
        Kernel name.

    Returns
    -------
    float
        About 48.0 / 15.1 / 4.28 for the cubic spline in 3D / 2D / 1D at eta = 1.2348.
    """
    return UNIT_BALL_VOLUME[dim] * (kernel_gamma(dim, kernel) * eta) ** dim


def _ipow(x, n: int):
    """x**n for a small non-negative static integer n, by repeated multiplication."""
    if n == 0:
        return jnp.ones_like(x)
    out = x
    for _ in range(n - 1):
        out = out * x
    return out


def _shape(q, dim: int, kernel: str):
    """Dimensionless shape w(q) and w'(q), both 0 for q ≥ 1.

    Parameters
    ----------
    q : array
        r / H, any shape, q ≥ 0.
    dim : int
        Number of dimensions (Wendland C2 has a different 1D form).
    kernel : str
        Kernel name.

    Returns
    -------
    w, dw : array
        w(q) and dw/dq, same shape as q.
    """
    inside = q < 1.0
    qc = jnp.minimum(q, 1.0)
    s = 1.0 - qc
    if kernel == "cubic_spline":
        # q < 1/2: 3q^3 - 3q^2 + 1/2 ;  1/2 <= q < 1: (1 - q)^3
        inner = (3.0 * qc - 3.0) * qc * qc + 0.5
        inner_d = (9.0 * qc - 6.0) * qc
        outer = s * s * s
        outer_d = -3.0 * s * s
        lower = qc < 0.5
        w = jnp.where(lower, inner, outer)
        dw = jnp.where(lower, inner_d, outer_d)
    elif kernel == "wendland_c2":
        if dim == 1:
            # (1 - q)^3 (1 + 3q),  w' = -12 q (1 - q)^2
            w = s * s * s * (1.0 + 3.0 * qc)
            dw = -12.0 * qc * s * s
        else:
            # (1 - q)^4 (1 + 4q),  w' = -20 q (1 - q)^3
            s3 = s * s * s
            w = s3 * s * (1.0 + 4.0 * qc)
            dw = -20.0 * qc * s3
    else:  # pragma: no cover - _check rejects it first
        raise ValueError(kernel)
    zero = jnp.zeros_like(w)
    return jnp.where(inside, w, zero), jnp.where(inside, dw, zero)


def w_dw_dr(r, h, dim: int, kernel: str):
    """Kernel value and radial derivative together (one shape evaluation).

    Parameters
    ----------
    r : array
        Distances, r ≥ 0; broadcasts against h.
    h : array
        Smoothing lengths, h > 0.
    dim : int
        Number of dimensions.
    kernel : str
        Kernel name.

    Returns
    -------
    W, dW_dr : array
        ``W(r, h)`` and ``∂W/∂r(r, h)`` (``equations.md`` §1), 0 for r ≥ H.
    """
    _check(dim, kernel)
    big_h = kernel_gamma(dim, kernel) * h
    q = r / big_h
    shape, dshape = _shape(q, dim, kernel)
    c = kernel_constant(dim, kernel)
    hd = _ipow(big_h, dim)
    return c / hd * shape, c / (hd * big_h) * dshape


def w(r, h, dim: int, kernel: str):
    """Kernel W(r, h) = C / H^d w(r/H) (``equations.md`` §1).

    Parameters
    ----------
    r : array
        Distances, r ≥ 0; broadcasts against h.
    h : array
        Smoothing lengths, h > 0.
    dim : int
        Number of dimensions.
    kernel : str
        Kernel name.

    Returns
    -------
    array
        W, 0 for r ≥ H = gamma_K h.
    """
    return w_dw_dr(r, h, dim, kernel)[0]


def dw_dr(r, h, dim: int, kernel: str):
    """Radial derivative ∂W/∂r = C / H^(d+1) w'(r/H) (``equations.md`` §1).

    Parameters
    ----------
    r : array
        Distances, r ≥ 0; broadcasts against h.
    h : array
        Smoothing lengths, h > 0.
    dim : int
        Number of dimensions.
    kernel : str
        Kernel name.

    Returns
    -------
    array
        ∂W/∂r ≤ 0, 0 for r ≥ H and at r = 0.
    """
    return w_dw_dr(r, h, dim, kernel)[1]


def dw_dh(r, h, dim: int, kernel: str):
    """Return ∂W/∂h = −(d W + r ∂W/∂r) / h, the derivative in h (``equations.md`` §1).

    Parameters
    ----------
    r : array
        Distances, r ≥ 0; broadcasts against h.
    h : array
        Smoothing lengths, h > 0.
    dim : int
        Number of dimensions.
    kernel : str
        Kernel name.

    Returns
    -------
    array
        ∂W/∂h, 0 for r ≥ H.
    """
    wv, dwv = w_dw_dr(r, h, dim, kernel)
    return -(dim * wv + r * dwv) / h


def w0(h, dim: int, kernel: str):
    """Self value W(0, h) = C w(0) / H^d.

    Parameters
    ----------
    h : array
        Smoothing lengths, h > 0.
    dim : int
        Number of dimensions.
    kernel : str
        Kernel name.

    Returns
    -------
    array
        W(0, h), same shape as h.
    """
    return w(jnp.zeros_like(h), h, dim, kernel)
