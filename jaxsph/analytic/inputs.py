"""Checks of the arguments of the exact solutions (Riemann problem and Sedov blast).

Each returns the argument as floats or raises a ``ValueError`` naming it.
"""

import math

__all__ = ["check_bounded", "check_gamma", "check_state", "check_time"]


def check_bounded(value, name, bound, *, strict):
    """Return ``value`` as a float after checking it is finite and above ``bound``.

    Parameters
    ----------
    value : float
        Value to check.
    name : str
        Argument name used in the error message.
    bound : float
        Lower bound.
    strict : bool
        ``value > bound`` (True) or ``value >= bound`` (False).

    Returns
    -------
    float
        The value.

    Raises
    ------
    ValueError
        If the value is not a number, not finite, or below the bound.
    """
    rule = f"{'>' if strict else '>='} {bound:g}"
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a number {rule}, got {value!r}") from None
    if not math.isfinite(v) or (v <= bound if strict else v < bound):
        raise ValueError(f"{name} is {value!r}, must be a finite number {rule}")
    return v


def check_gamma(gamma):
    """Return ``gamma`` as a float after checking ``gamma > 1``.

    Parameters
    ----------
    gamma : float
        Adiabatic index.

    Returns
    -------
    float
        The adiabatic index.

    Raises
    ------
    ValueError
        If ``gamma`` is not a finite number greater than 1.
    """
    try:
        g = float(gamma)
    except (TypeError, ValueError):
        raise ValueError(f"gamma must be a number > 1, got {gamma!r}") from None
    if not math.isfinite(g) or g <= 1.0:
        raise ValueError(f"gamma must be a finite number > 1, got {gamma!r}")
    return g


def check_state(state, name):
    """Return ``(rho, v, P)`` as floats after checking them.

    Parameters
    ----------
    state : sequence of 3 floats
        Primitive state ``(rho, v, P)``.
    name : str
        Argument name used in error messages (``"left"`` or ``"right"``).

    Returns
    -------
    tuple of float
        ``(rho, v, P)``.

    Raises
    ------
    ValueError
        If the state is not three finite numbers with ``rho > 0`` and
        ``P >= 0``.
    """
    try:
        values = [float(q) for q in state]
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a (rho, v, P) tuple of numbers, got {state!r}") from None
    if len(values) != 3:
        raise ValueError(f"{name} must be a (rho, v, P) tuple of 3 numbers, got {len(values)}")
    rho, v, p = values
    if not all(math.isfinite(q) for q in values):
        raise ValueError(f"{name} must hold finite numbers, got {state!r}")
    if rho <= 0.0:
        raise ValueError(f"{name} density is {rho!r}, must be > 0")
    if p < 0.0:
        raise ValueError(f"{name} pressure is {p!r}, must be >= 0")
    return rho, v, p


def check_time(t):
    """Return ``t`` as a float after checking ``t >= 0``.

    Parameters
    ----------
    t : float
        Time since the initial discontinuity.

    Returns
    -------
    float
        The time.

    Raises
    ------
    ValueError
        If ``t`` is not a finite number ``>= 0``.
    """
    return check_bounded(t, "t", 0.0, strict=False)
