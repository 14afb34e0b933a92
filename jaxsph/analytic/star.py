"""The star region of the ideal-gas Riemann problem (Toro 2009, ch. 4, sections 4.2-4.3).

The star pressure is the root of the pressure function
``f(p) = f_L(p) + f_R(p) + (v_R - v_L)`` (Toro eqs. 4.5-4.7), found by a
bracketed Newton iteration to the nearest double; the star densities, sound
speeds and wave speeds follow from it (eqs. 4.9, 4.50-4.60). States whose
velocity jump violates the pressure positivity condition
``(2 / (gamma - 1)) (a_L + a_R) <= v_R - v_L`` (Toro eq. 4.40) generate a
vacuum instead (section 4.6.3).
"""

import math

from jaxsph.analytic.inputs import check_gamma, check_state

__all__ = ["star_state"]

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
        Starting pressure, ``> 0`` (Toro (2009), section 9.5.1:
        PVRS, two-rarefaction or two-shock).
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

    q_guess = math.log(_initial_guess(left, right, a_l, a_r, gamma))
    lo, hi, below_floor = _bracket_in_log(in_log, q_guess)
    if below_floor:
        # f(0) rounds to >= 0: p* = 0 to working precision.
        return 0.0, lo
    q, lo, hi = _newton_in_log(in_log, lo, hi)
    p = math.exp(q)
    if p < _TINY:
        return p, q
    p, exact = _newton_in_p(pressure_function, p, math.exp(lo), math.exp(hi))
    if exact:
        return p, math.log(p)
    candidates = [math.nextafter(p, 0.0), p, math.nextafter(p, math.inf)]
    residuals = [
        abs(pressure_function(c, math.log(c))[0]) if c >= _TINY else math.inf for c in candidates
    ]
    p = candidates[residuals.index(min(residuals))]
    return p, math.log(p)


def _bracket_in_log(in_log, q):
    """Bracket the root of ``f(exp(q))`` by doubling steps from the guess ``q``.

    ``f`` increases from f(0) = du - 2 (a_L + a_R)/(gamma - 1) < 0 (no vacuum)
    without bound, so stepping up from a negative value, or down from a
    non-negative one, finds a sign change.

    Returns
    -------
    lo, hi : float
        ``f(exp(lo)) < 0 <= f(exp(hi))``, except when ``below_floor``.
    below_floor : bool
        True when ``f`` is still >= 0 below ``ln p = _LOG_P_FLOOR``: then
        ``p* = 0`` to working precision and ``lo`` is that last ``ln p``.
    """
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
                return lo, hi, True
            hi, lo, step = lo, lo - step, 2.0 * step
    return lo, hi, False


def _newton_in_log(in_log, lo, hi):
    """Newton in ``q = ln p`` from the bracket's middle, bisecting steps that leave it.

    Returns the last iterate and the narrowed bracket ``(q, lo, hi)``; stops
    when a step is below `_LOG_STEP_TOL` relative to ``max(1, |q|)``.
    """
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
    return q, lo, hi


def _newton_in_p(pressure_function, p, p_lo, p_hi):
    """Newton in ``p`` inside ``(p_lo, p_hi)`` until a step is at most `_NEWTON_STEP_ULPS` ulps.

    Returns ``(p, exact)``, ``exact`` being True when ``f(p)`` is exactly 0.
    """
    for _ in range(_NEWTON_MAX_ITER):
        f, df = pressure_function(p, math.log(p))
        if f == 0.0:
            return p, True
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
    return p, False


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
    g = check_gamma(gamma)
    left = check_state(left, "left")
    right = check_state(right, "right")
    rho_l, v_l, p_l = left
    rho_r, v_r, p_r = right
    a_l = math.sqrt(g * p_l / rho_l)
    a_r = math.sqrt(g * p_r / rho_r)
    if 2.0 * (a_l + a_r) / (g - 1.0) <= v_r - v_l:
        return _vacuum(v_l, a_l, v_r, a_r, g)

    p_star, log_p_star = _solve_star_pressure(left, right, a_l, a_r, g)
    f_l, _ = _side_function(p_star, log_p_star, rho_l, p_l, a_l, g)
    f_r, _ = _side_function(p_star, log_p_star, rho_r, p_r, a_r, g)
    v_star = 0.5 * (v_l + v_r) + 0.5 * (f_r - f_l)
    out = {"p_star": p_star, "v_star": v_star, "vacuum": False}
    for side, (rho, v, p, a), sign in (
        ("left", (rho_l, v_l, p_l, a_l), -1.0),
        ("right", (rho_r, v_r, p_r, a_r), 1.0),
    ):
        wave = _side_wave(rho, v, p, a, sign, p_star, log_p_star, v_star, g)
        out.update({key.format(side): value for key, value in wave.items()})
    return out


def _vacuum(v_l, a_l, v_r, a_r, g):
    """Return `star_state`'s dict for vacuum generation (Toro section 4.6.3).

    Two rarefactions run into the vacuum; their tails are the vacuum fronts.
    """
    front_l = v_l + 2.0 * a_l / (g - 1.0)
    front_r = v_r - 2.0 * a_r / (g - 1.0)
    return dict(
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


def _side_wave(rho, v, p, a, sign, p_star, log_p_star, v_star, g):
    """Return one side's star density, sound speed and wave (``sign`` -1 left, +1 right).

    The keys are `star_state`'s with ``{}`` in place of the side's name.
    """
    gm = (g - 1.0) / (g + 1.0)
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
    return {"rho_star_{}": rho_star, "a_star_{}": a_star, "wave_{}": wave,
            "speed_{}_head": head, "speed_{}_tail": tail, "shock_speed_{}": speed}
