"""Exact solution of the ideal-gas Riemann problem (Toro 2009, ch. 4), sampled in x.

The solver follows E. F. Toro, *Riemann Solvers and Numerical Methods for
Fluid Dynamics*, 3rd ed., Springer 2009, chapter 4 (sections 4.2-4.6): the star region comes
from `jaxsph.analytic.star.star_state`; here the solution is sampled on rays
``S = (x - x0) / t`` for every wave pattern (shock or rarefaction on either
side, Toro section 4.5, and vacuum, section 4.6.3).

All functions work in float64 numpy and any consistent units: densities,
velocities and pressures come back in the units they went in.
``sod_periodic`` adds the two-interface periodic tube of ``cases.md``.
"""

import math

import numpy as np

from jaxsph.analytic.inputs import check_gamma, check_state, check_time
from jaxsph.analytic.star import star_state

__all__ = ["riemann", "sod_periodic"]


def _sample_left(s, state, star, gamma):
    """Sample the left half of the wave fan (left wave and left star state).

    The right half is sampled by the same function on the mirrored problem
    (``x -> -x``, ``v -> -v``), so the two halves obey the mirror symmetry
    by construction.

    Parameters
    ----------
    s : ndarray, shape (M,)
        Ray speeds ``(x - x0)/t`` of points left of the contact (or of the
        middle of the vacuum).
    state : tuple of float
        ``(rho, v, P)`` of the left state.
    star : dict
        Left-side entries, keys ``p``, ``v``, ``rho``, ``wave``, ``head``,
        ``tail`` and ``vacuum`` (as in :func:`star_state`).
    gamma : float
        Adiabatic index.

    Returns
    -------
    rho, v, p : ndarray, shape (M,)
        Density, velocity and pressure; in vacuum ``rho = p = 0`` and ``v``
        is the ray speed ``s``.
    """
    rho_k, v_k, p_k = state
    rho = np.full_like(s, rho_k)
    v = np.full_like(s, v_k)
    p = np.full_like(s, p_k)
    if star["wave"] == "shock":
        behind = s >= star["head"]
        rho[behind], v[behind], p[behind] = star["rho"], star["v"], star["p"]
        return rho, v, p

    behind = s >= star["tail"]
    if star["vacuum"]:
        # Velocity is undefined in vacuum; the ray speed s is continuous with
        # the fan at the vacuum front (v = s there).
        rho[behind], v[behind], p[behind] = 0.0, s[behind], 0.0
    else:
        rho[behind], v[behind], p[behind] = star["rho"], star["v"], star["p"]
    fan = (s > star["head"]) & ~behind
    if np.any(fan):
        a_k = math.sqrt(gamma * p_k / rho_k)
        sf = s[fan]
        # Toro eq. 4.56; c is clipped at 0 only against round-off at the
        # vacuum front.
        c = 2.0 / (gamma + 1.0) + (gamma - 1.0) / ((gamma + 1.0) * a_k) * (v_k - sf)
        c = np.maximum(c, 0.0)
        rho[fan] = rho_k * c ** (2.0 / (gamma - 1.0))
        v[fan] = 2.0 / (gamma + 1.0) * (a_k + 0.5 * (gamma - 1.0) * v_k + sf)
        p[fan] = p_k * c ** (2.0 * gamma / (gamma - 1.0))
    return rho, v, p


def _specific_energy(rho, p, gamma):
    """Return ``u = P / ((gamma - 1) rho)``, and 0 where ``rho = 0`` (vacuum).

    Parameters
    ----------
    rho, p : ndarray
        Density and pressure (same shape).
    gamma : float
        Adiabatic index.

    Returns
    -------
    ndarray
        Specific internal energy, same shape as ``rho``.
    """
    u = np.zeros_like(rho)
    np.divide(p, rho, out=u, where=rho > 0.0)
    return u / (gamma - 1.0)


def riemann(x, t, left, right, gamma, x0=0.0):
    """Evaluate the exact solution of an ideal-gas Riemann problem.

    At ``t = 0`` the fluid holds ``left`` for ``x < x0`` and ``right`` for
    ``x > x0``; the result is the self-similar solution at time ``t``
    (Toro 2009, ch. 4), including moving states, every shock/rarefaction
    pattern and vacuum generation (Toro section 4.6.3).

    Parameters
    ----------
    x : array_like, shape (...)
        Positions at which to sample the solution.
    t : float
        Time since the discontinuity was released, ``>= 0``.
    left, right : tuple of float
        Initial states ``(rho, v, P)``: density (``> 0``), velocity and
        pressure (``>= 0``), in consistent units.
    gamma : float
        Adiabatic index, ``> 1``.
    x0 : float, optional
        Position of the initial discontinuity (default 0).

    Returns
    -------
    dict of ndarray, each shaped like ``x``
        ``rho`` (density), ``v`` (velocity), ``pressure`` and ``u``
        (specific internal energy ``P / ((gamma - 1) rho)``). At ``t = 0``
        the initial states, with the right state at ``x = x0`` exactly. On
        the contact itself (``x - x0 = v* t``) the left star density. In a
        vacuum ``rho = pressure = u = 0`` and ``v`` is the ray speed
        ``(x - x0)/t`` (velocity is undefined there; this choice is
        continuous with both rarefaction fans).

    Raises
    ------
    ValueError
        If a state has ``rho <= 0`` or ``P < 0``, ``gamma <= 1`` or
        ``t < 0``.

    See Also
    --------
    star_state : the star region and wave speeds.
    sod_periodic : the periodic two-interface tube of ``cases.md``.

    Examples
    --------
    >>> sol = riemann([0.0], 0.2, (1.0, 0.0, 1.0), (0.125, 0.0, 0.1), 1.4)
    >>> round(float(sol["pressure"][0]), 10)
    0.3031301781
    """
    g = check_gamma(gamma)
    left = check_state(left, "left")
    right = check_state(right, "right")
    tf = check_time(t)
    try:
        x0f = float(x0)
    except (TypeError, ValueError):
        raise ValueError(f"x0 must be a number, got {x0!r}") from None
    x_arr = np.asarray(x, dtype=np.float64)
    shape = x_arr.shape
    xs = x_arr.reshape(-1)

    if tf == 0.0:
        is_left = xs < x0f
        rho = np.where(is_left, left[0], right[0])
        v = np.where(is_left, left[1], right[1])
        p = np.where(is_left, left[2], right[2])
    else:
        rho, v, p = _sample_fan((xs - x0f) / tf, left, right, g)

    u = _specific_energy(rho, p, g)
    return {
        "rho": rho.reshape(shape),
        "v": v.reshape(shape),
        "pressure": p.reshape(shape),
        "u": u.reshape(shape),
    }


def _sample_fan(s, left, right, g):
    """Sample the self-similar solution at ray speeds ``s = (x - x0)/t`` (``t > 0``).

    Rays left of the contact (or of the middle of a vacuum) are sampled by
    `_sample_left`; the others by `_sample_left` on the mirrored problem.

    Returns
    -------
    rho, v, p : ndarray, shaped like ``s``
    """
    star = star_state(left, right, g)
    if star["vacuum"]:
        split = 0.5 * (star["speed_left_tail"] + star["speed_right_tail"])
    else:
        split = star["v_star"]
    is_left = s <= split
    rho = np.empty_like(s)
    v = np.empty_like(s)
    p = np.empty_like(s)
    left_star = dict(
        p=star["p_star"],
        v=star["v_star"],
        rho=star["rho_star_left"],
        wave=star["wave_left"],
        head=star["speed_left_head"],
        tail=star["speed_left_tail"],
        vacuum=star["vacuum"],
    )
    # The right half is the left half of the mirrored problem.
    right_star = dict(
        p=star["p_star"],
        v=-star["v_star"],
        rho=star["rho_star_right"],
        wave=star["wave_right"],
        head=-star["speed_right_head"],
        tail=-star["speed_right_tail"],
        vacuum=star["vacuum"],
    )
    mirrored_right = (right[0], -right[1], right[2])
    rho[is_left], v[is_left], p[is_left] = _sample_left(s[is_left], left, left_star, g)
    rho_r, v_r, p_r = _sample_left(-s[~is_left], mirrored_right, right_star, g)
    rho[~is_left], v[~is_left], p[~is_left] = rho_r, -v_r, p_r
    return rho, v, p


def sod_periodic(x, t, left, right, gamma, x0=1.0, box=2.0):
    """Evaluate the periodic two-interface shock tube of ``cases.md``.

    The periodic box ``[0, box)`` holds ``left`` on ``(x0 - box/2, x0)`` and
    ``right`` on ``(x0, x0 + box/2)`` (for the defaults: ``left`` on
    ``x < 1``, ``right`` on ``x > 1``). So there are two interfaces: the
    main one at ``x0`` and its mirror image at ``x0 + box/2`` (``x = 0 = 2``
    for the defaults). At the mirror interface the state on its *left*
    (just below ``x = 2``) is ``right`` and the state on its right (just
    above ``x = 0``) is ``left``: it is the Riemann problem
    ``riemann(..., left=right, right=left)``.

    While the waves of the two problems have not met, the solution is the
    main problem's between the midpoints of the two undisturbed gaps and
    the mirror problem's elsewhere; inside a gap both give the same
    unperturbed state, so the split is exact.

    Parameters
    ----------
    x : array_like, shape (...)
        Positions; any real values, taken modulo ``box``.
    t : float
        Time, ``>= 0``.
    left, right : tuple of float
        ``(rho, v, P)`` on the low-x and high-x side of ``x0``.
    gamma : float
        Adiabatic index, ``> 1``.
    x0 : float, optional
        Main interface (default 1, ``cases.md`` Sod).
    box : float, optional
        Period, ``> 0`` (default 2).

    Returns
    -------
    dict of ndarray, each shaped like ``x``
        ``rho``, ``v``, ``pressure`` and ``u``, as :func:`riemann`.

    Raises
    ------
    ValueError
        For invalid states, ``gamma``, ``t`` or ``box``, or if ``t`` is so
        late that the waves of the two interfaces have met (the solution is
        then no longer two independent Riemann problems).
    """
    g = check_gamma(gamma)
    left = check_state(left, "left")
    right = check_state(right, "right")
    tf = check_time(t)
    try:
        boxf = float(box)
        x0f = float(x0)
    except (TypeError, ValueError):
        raise ValueError(f"x0 and box must be numbers, got {x0!r}, {box!r}") from None
    if not math.isfinite(boxf) or boxf <= 0.0:
        raise ValueError(f"box is {box!r}, must be a finite number > 0")
    main = star_state(left, right, g)
    mirror = star_state(right, left, g)
    half = 0.5 * boxf
    # Extents relative to x0 of the undisturbed gaps: the right state lies
    # between the main problem's right head and the mirror's left head.
    gap_r = (main["speed_right_head"] * tf, half + mirror["speed_left_head"] * tf)
    gap_l = (-half + mirror["speed_right_head"] * tf, main["speed_left_head"] * tf)
    if gap_r[0] > gap_r[1] or gap_l[0] > gap_l[1]:
        raise ValueError(
            f"t = {tf!r} is too late: the waves from the interfaces at x0 = {x0f!r}"
            f" and x0 + box/2 = {x0f + half!r} have met"
        )
    c_r = 0.5 * (gap_r[0] + gap_r[1])
    c_l = 0.5 * (gap_l[0] + gap_l[1])
    x_arr = np.asarray(x, dtype=np.float64)
    # Displacement from x0 wrapped into [c_l, c_l + box).
    d = np.mod(x_arr - x0f - c_l, boxf) + c_l
    near_main = d < c_r
    d_mirror = d - half
    sol_main = riemann(d, tf, left, right, g, x0=0.0)
    sol_mirror = riemann(d_mirror, tf, right, left, g, x0=0.0)
    return {k: np.where(near_main, sol_main[k], sol_mirror[k]) for k in sol_main}
