"""Exact solution of the ideal-gas Riemann problem (Toro 2009, ch. 4).

The solver follows E. F. Toro, *Riemann Solvers and Numerical Methods for
Fluid Dynamics*, 3rd ed., Springer 2009, chapter 4 (sections 4.2-4.6), as
summarised in ``research/validation.md`` section 1.1:

* the star pressure is the root of the pressure function
  ``f(p) = f_L(p) + f_R(p) + (v_R - v_L)`` (Toro eqs. 4.5-4.7), found by a
  bracketed Newton iteration to the nearest double;
* the solution is sampled on rays ``S = (x - x0) / t`` for every wave pattern
  (shock or rarefaction on either side, Toro section 4.5);
* states whose velocity jump violates the pressure positivity condition
  ``(2 / (gamma - 1)) (a_L + a_R) <= v_R - v_L`` (Toro eq. 4.40) generate a
  vacuum, which is sampled exactly (Toro section 4.6.3).

All functions work in float64 numpy and any consistent units: densities,
velocities and pressures come back in the units they went in.
``sod_periodic`` adds the two-interface periodic tube of ``cases.md``.
"""

import math

import numpy as np

__all__ = ["riemann", "sod_periodic", "star_state"]

# The Newton iteration runs in q = ln p until a step is below _LOG_STEP_TOL
# (relative), then in p until a step is at most _NEWTON_STEP_ULPS ulps, and
# picks the double with the smallest |f| among p and its neighbours.
_LOG_STEP_TOL = 1e-12
_NEWTON_STEP_ULPS = 4.0
_NEWTON_MAX_ITER = 200
# Smallest normal float64; below it the star state is handled in ln p only.
_TINY = 2.2250738585072014e-308
# ln p below which the pressure function is f(0) to working precision.
_LOG_P_FLOOR = -1e6


def _check_gamma(gamma):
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


def _check_state(state, name):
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


def _check_time(t):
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
    try:
        tf = float(t)
    except (TypeError, ValueError):
        raise ValueError(f"t must be a number >= 0, got {t!r}") from None
    if not math.isfinite(tf) or tf < 0.0:
        raise ValueError(f"t is {t!r}, must be a finite number >= 0")
    return tf


def _log_ratio(p, log_p, pk):
    """Return ``ln(p / p_K)`` accurately, also where ``p`` underflows.

    Parameters
    ----------
    p : float
        Pressure (``exp(log_p)``, possibly 0 after underflow).
    log_p : float
        ``ln p``.
    pk : float
        Reference pressure, ``> 0``.

    Returns
    -------
    float
        ``ln(p / p_K)``.
    """
    ratio = p / pk
    if _TINY < ratio < math.inf:
        return math.log(ratio)
    return log_p - math.log(pk)


def _side_function(p, log_p, rho, pk, a, gamma):
    """Evaluate one side's part of the pressure function and its slope.

    Parameters
    ----------
    p : float
        Trial star pressure (0 only when ``exp(log_p)`` underflows).
    log_p : float
        ``ln p``; the iteration runs in it, so roots below the float64
        range (near-vacuum states with gamma near 1) stay resolved.
    rho, pk, a : float
        Density, pressure and sound speed of the side's initial state.
    gamma : float
        Adiabatic index.

    Returns
    -------
    f : float
        ``f_K(p)``: Toro eq. 4.6 (shock, ``p > p_K``) or 4.7 (rarefaction).
    df_dlogp : float
        ``p f_K'(p)`` (Toro eq. 4.37 times ``p``), always finite.
    """
    if pk == 0.0:
        # Shock into a cold gas: f = sqrt(A p), p f' = f/2.
        f = math.sqrt(2.0 / ((gamma + 1.0) * rho)) * math.exp(0.5 * log_p)
        return f, 0.5 * f
    if p > pk:
        big_a = 2.0 / ((gamma + 1.0) * rho)
        big_b = (gamma - 1.0) / (gamma + 1.0) * pk
        root = math.sqrt(big_a) / math.sqrt(p + big_b)
        f = (p - pk) * root
        return f, p * root * (1.0 - 0.5 * (p - pk) / (p + big_b))
    # Rarefaction; expm1 keeps the weak limit p -> p_K accurate, and
    # p f' = (p_K/(rho a)) (p/p_K)^z = (a/gamma) (p/p_K)^z.
    z = (gamma - 1.0) / (2.0 * gamma)
    zl = z * _log_ratio(p, log_p, pk)
    return 2.0 * a / (gamma - 1.0) * math.expm1(zl), a / gamma * math.exp(zl)


def _initial_guess(left, right, a_l, a_r, gamma):
    """Return Toro's adaptive initial guess for the star pressure.

    Parameters
    ----------
    left, right : tuple of float
        ``(rho, v, P)`` of each side.
    a_l, a_r : float
        Sound speeds of each side.
    gamma : float
        Adiabatic index.

    Returns
    -------
    float
        Starting pressure, ``> 0`` (Toro section 9.5.1 via
        ``validation.md`` section 1.1: PVRS, two-rarefaction or two-shock).
    """
    rho_l, v_l, p_l = left
    rho_r, v_r, p_r = right
    du = v_r - v_l
    p_pv = 0.5 * (p_l + p_r) - 0.125 * du * (rho_l + rho_r) * (a_l + a_r)
    p_pv = max(p_pv, _TINY)
    p_min, p_max = min(p_l, p_r), max(p_l, p_r)
    if p_min <= 0.0:
        # A cold side: the two-rarefaction guess divides by p_K^z.
        return p_pv
    if p_max <= 2.0 * p_min and p_min <= p_pv <= p_max:
        return p_pv
    if p_pv < p_min:
        # num > 0 without vacuum; in logs, as 1/z is large for gamma -> 1.
        z = (gamma - 1.0) / (2.0 * gamma)
        num = a_l + a_r - 0.5 * (gamma - 1.0) * du
        den = a_l / p_l**z + a_r / p_r**z
        return math.exp(min(max(math.log(num / den) / z, -700.0), 700.0))
    b = (gamma - 1.0) / (gamma + 1.0)
    g_l = math.sqrt(2.0 / ((gamma + 1.0) * rho_l) / (p_pv + b * p_l))
    g_r = math.sqrt(2.0 / ((gamma + 1.0) * rho_r) / (p_pv + b * p_r))
    return max((g_l * p_l + g_r * p_r - du) / (g_l + g_r), _TINY)


def _solve_star_pressure(left, right, a_l, a_r, gamma):
    """Find the root of the pressure function to the nearest double.

    Newton's method (Toro section 4.3.2) in ``q = ln p`` inside a bracket
    kept from the signs of ``f`` (a step leaving the bracket is replaced by
    bisection), then, where ``p*`` is a normal double, Newton in ``p``
    inside the same bracket; the result is the double with the smallest
    ``|f|`` among the last iterate and its two neighbours.

    Parameters
    ----------
    left, right : tuple of float
        ``(rho, v, P)`` of each side; no vacuum is generated.
    a_l, a_r : float
        Sound speeds of each side.
    gamma : float
        Adiabatic index.

    Returns
    -------
    p_star : float
        Star pressure (0 only if it lies below the float64 range).
    log_p_star : float
        ``ln p*``, finite.

    Raises
    ------
    RuntimeError
        If the iteration fails to converge (not expected for valid input).
    """
    rho_l, v_l, p_l = left
    rho_r, v_r, p_r = right
    du = v_r - v_l

    def pressure_function(p, log_p):
        f_l, df_l = _side_function(p, log_p, rho_l, p_l, a_l, gamma)
        f_r, df_r = _side_function(p, log_p, rho_r, p_r, a_r, gamma)
        return f_l + f_r + du, df_l + df_r

    def in_log(q):
        return pressure_function(math.exp(q), q)

    # f increases from f(0) = du - 2 (a_L + a_R)/(gamma - 1) < 0 (no
    # vacuum) without bound: bracket the root in q by doubling steps.
    q = math.log(_initial_guess(left, right, a_l, a_r, gamma))
    lo = hi = q
    step = 1.0
    if in_log(q)[0] < 0.0:
        while in_log(hi)[0] < 0.0:
            lo, hi, step = hi, hi + step, 2.0 * step
            if hi > 710.0:
                raise RuntimeError("star pressure above the float64 range")
    else:
        while in_log(lo)[0] >= 0.0:
            if lo < _LOG_P_FLOOR:
                # f(0) rounds to >= 0: p* = 0 to working precision.
                return 0.0, lo
            hi, lo, step = lo, lo - step, 2.0 * step
    q = 0.5 * (lo + hi)

    for _ in range(_NEWTON_MAX_ITER):
        f, df = in_log(q)
        if f == 0.0:
            break
        if f < 0.0:
            lo = q
        else:
            hi = q
        q_new = q - f / df if df > 0.0 else math.nan
        if not lo < q_new < hi:
            q_new = 0.5 * (lo + hi)
            if not lo < q_new < hi:
                break
        converged = abs(q_new - q) <= _LOG_STEP_TOL * max(1.0, abs(q))
        q = q_new
        if converged:
            break
    else:
        raise RuntimeError("star pressure iteration did not converge")

    p = math.exp(q)
    if p < _TINY:
        return p, q
    p_lo, p_hi = math.exp(lo), math.exp(hi)
    for _ in range(_NEWTON_MAX_ITER):
        f, df = pressure_function(p, math.log(p))
        if f == 0.0:
            return p, math.log(p)
        if f < 0.0:
            p_lo = max(p_lo, p)
        else:
            p_hi = min(p_hi, p)
        p_new = p - f * p / df
        if not p_lo < p_new < p_hi:
            p_new = 0.5 * (p_lo + p_hi)
            if not p_lo < p_new < p_hi:
                break
        step = abs(p_new - p)
        p = p_new
        if step <= _NEWTON_STEP_ULPS * math.ulp(p):
            break
    else:
        raise RuntimeError("star pressure iteration did not converge")

    candidates = [math.nextafter(p, 0.0), p, math.nextafter(p, math.inf)]
    residuals = [
        abs(pressure_function(c, math.log(c))[0]) if c >= _TINY else math.inf for c in candidates
    ]
    p = candidates[residuals.index(min(residuals))]
    return p, math.log(p)


def star_state(left, right, gamma):
    """Return the exact star region and wave speeds of a Riemann problem.

    Parameters
    ----------
    left, right : tuple of float
        Initial states ``(rho, v, P)`` on each side of the discontinuity:
        density (``> 0``), velocity and pressure (``>= 0``), in any
        consistent units.
    gamma : float
        Adiabatic index, ``> 1``.

    Returns
    -------
    dict
        ``p_star``, ``v_star``: star pressure and velocity (Toro eqs.
        4.5, 4.9). ``rho_star_left``, ``rho_star_right``: densities either
        side of the contact (eqs. 4.50, 4.53, 4.57, 4.60).
        ``a_star_left``, ``a_star_right``: star sound speeds.
        ``wave_left``, ``wave_right``: ``"shock"`` or ``"rarefaction"``.
        ``speed_left_head``, ``speed_left_tail``, ``speed_right_head``,
        ``speed_right_tail``: wave speeds (the head faces the unperturbed
        state; for a shock head and tail both equal the shock speed).
        ``shock_speed_left``, ``shock_speed_right``: the shock speed, or
        NaN where that side is a rarefaction. ``vacuum``: ``True`` when the
        pressure positivity condition fails (Toro eq. 4.40); then the star
        pressure and densities are 0, ``v_star`` is NaN, both waves are
        rarefactions whose tails are the vacuum fronts
        ``v_L + 2 a_L/(gamma - 1)`` and ``v_R - 2 a_R/(gamma - 1)``.
        Near vacuum with gamma close to 1, ``p*`` can lie below the float64
        range: the solve runs in ``ln p``, ``p_star`` (and the star
        densities) underflow to 0, and the speeds stay exact.

    Raises
    ------
    ValueError
        If a state has ``rho <= 0`` or ``P < 0``, or ``gamma <= 1``.

    Examples
    --------
    Sod's problem with gamma = 5/3 (``cases.md``):

    >>> s = star_state((1.0, 0.0, 1.0), (0.125, 0.0, 0.1), 5.0 / 3.0)
    >>> round(s["p_star"], 12), s["wave_right"]
    (0.293945187666, 'shock')
    """
    g = _check_gamma(gamma)
    left = _check_state(left, "left")
    right = _check_state(right, "right")
    rho_l, v_l, p_l = left
    rho_r, v_r, p_r = right
    a_l = math.sqrt(g * p_l / rho_l)
    a_r = math.sqrt(g * p_r / rho_r)
    du = v_r - v_l
    out = {}

    if 2.0 * (a_l + a_r) / (g - 1.0) <= du:
        # Vacuum generation (Toro section 4.6.3): two rarefactions into vacuum.
        front_l = v_l + 2.0 * a_l / (g - 1.0)
        front_r = v_r - 2.0 * a_r / (g - 1.0)
        out.update(
            p_star=0.0,
            v_star=math.nan,
            rho_star_left=0.0,
            rho_star_right=0.0,
            a_star_left=0.0,
            a_star_right=0.0,
            wave_left="rarefaction",
            wave_right="rarefaction",
            speed_left_head=v_l - a_l,
            speed_left_tail=front_l,
            speed_right_head=v_r + a_r,
            speed_right_tail=front_r,
            shock_speed_left=math.nan,
            shock_speed_right=math.nan,
            vacuum=True,
        )
        return out

    p_star, log_p_star = _solve_star_pressure(left, right, a_l, a_r, g)
    f_l, _ = _side_function(p_star, log_p_star, rho_l, p_l, a_l, g)
    f_r, _ = _side_function(p_star, log_p_star, rho_r, p_r, a_r, g)
    v_star = 0.5 * (v_l + v_r) + 0.5 * (f_r - f_l)
    out.update(p_star=p_star, v_star=v_star, vacuum=False)

    gm = (g - 1.0) / (g + 1.0)
    for side, (rho, v, p, a), sign in (
        ("left", (rho_l, v_l, p_l, a_l), -1.0),
        ("right", (rho_r, v_r, p_r, a_r), 1.0),
    ):
        if p == 0.0 or p_star > p:
            # Shock: Rankine-Hugoniot density (eq. 4.50) and the mass flux
            # Q_K = sqrt((p* + B_K)/A_K), S_K = v_K -+ Q_K/rho_K (eq. 4.51),
            # a form that stays finite for a cold (p_K = 0) side.
            ratio = p_star / p if p > 0.0 else math.inf
            rho_star = rho / gm if ratio == math.inf else rho * (ratio + gm) / (gm * ratio + 1.0)
            mass_flux = math.sqrt(0.5 * (g + 1.0) * rho * (p_star + gm * p))
            speed = v + sign * mass_flux / rho
            head = tail = speed
            wave = "shock"
            a_star = math.sqrt(g * p_star / rho_star)
        else:
            # Isentropic (eq. 4.53); in logs, as p*/p_K may underflow.
            log_ratio = _log_ratio(p_star, log_p_star, p)
            rho_star = rho * math.exp(log_ratio / g)
            a_star = a * math.exp((g - 1.0) / (2.0 * g) * log_ratio)
            head = v + sign * a
            tail = v_star + sign * a_star
            speed = math.nan
            wave = "rarefaction"
        out[f"rho_star_{side}"] = rho_star
        out[f"a_star_{side}"] = a_star
        out[f"wave_{side}"] = wave
        out[f"speed_{side}_head"] = head
        out[f"speed_{side}_tail"] = tail
        out[f"shock_speed_{side}"] = speed
    return out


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
    g = _check_gamma(gamma)
    left = _check_state(left, "left")
    right = _check_state(right, "right")
    tf = _check_time(t)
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
        star = star_state(left, right, g)
        s = (xs - x0f) / tf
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

    u = _specific_energy(rho, p, g)
    return {
        "rho": rho.reshape(shape),
        "v": v.reshape(shape),
        "pressure": p.reshape(shape),
        "u": u.reshape(shape),
    }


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
    g = _check_gamma(gamma)
    left = _check_state(left, "left")
    right = _check_state(right, "right")
    tf = _check_time(t)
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
