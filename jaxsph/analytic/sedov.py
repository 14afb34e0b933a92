"""Sedov-Taylor point blast in a uniform cold gas (standard case, omega = 0).

The closed-form similarity solution (Sedov 1959; Kamm 2000, LA-UR-00-6055;
Kamm & Timmes 2007, LA-UR-07-2849), evaluated as follows:

* the solution is explicit in the similarity parameter ``V`` (``V = v t/r``),
  which runs from ``V0 = 2/((j+2) gamma)`` at the centre to
  ``V2 = 4/((j+2)(gamma+1))`` at the shock; it is carried as
  ``y = ln(V - V0)``, so the cancellation in ``x2 = b (c V - 1)`` never
  happens and radii down to ``r/R ~ 1e-300`` are resolved;
* the density and pressure exponents ``alpha4 = alpha1 (j+2)/(2-gamma)`` and
  ``alpha5 = -2/(2-gamma)`` diverge at ``gamma = 2`` although the solution
  does not: they are recombined as
  ``alpha4 ln x3 + alpha5 ln x4 = kappa ln x3 + 2 ln(x3/x4)/(2-gamma)`` with
  ``kappa`` and ``(x3 - x4)/(2-gamma)`` in closed form, finite at ``gamma = 2``;
* the energy integral that fixes ``alpha`` (and ``xi0 = alpha^(-1/(j+2))``) is
  done by tanh-sinh quadrature in ``tau = (V - V0)^beta`` (``beta = -alpha2``,
  ``tau ~ r/R`` at the centre), accurate to about 1e-15.

Geometry ``dim = j`` = 1 (planar), 2 (cylindrical), 3 (spherical). In 1D the
blast energy ``E`` is the total over both sides of the plane (SWIFT's and
``cases.md``'s convention, ``sigma_1 = 2``). The standard solution needs
``V2 < V* = 2/((gamma-1) j + 2)``, i.e. ``gamma < 7`` in 3D; larger gammas
(singular and vacuum-core solutions) are refused.
"""

import functools
import math

import numpy as np

from jaxsph.analytic.inputs import check_bounded

__all__ = ["sedov", "sedov_alpha", "sedov_xi0"]

# Surface factors sigma_j of the energy integral (Kamm & Timmes (2007));
# sigma_1 = 2 counts both sides of the plane.
_SIGMA = {1: 2.0, 2: 2.0 * math.pi, 3: 4.0 * math.pi}

# Tanh-sinh quadrature: half-width of the t interval (the weights there are
# below 1e-36 of the peak) and the finest step tried. Its error falls double
# exponentially, roughly squaring when the step halves, so once two steps
# agree to 1e-12 the finer result is good to round-off (about 1e-15 here;
# reference tables computed with mpmath reproduced to 13 digits).
_TANH_SINH_T_MAX = 4.0
_TANH_SINH_MIN_STEP = 2.0**-9
_QUADRATURE_RTOL = 1e-12

_ROOT_MAX_ITER = 200


def _check_gamma_dim(gamma, dim):
    """Check the adiabatic index and the geometry.

    Parameters
    ----------
    gamma : float
        Adiabatic index.
    dim : int
        Number of dimensions, 1, 2 or 3.

    Returns
    -------
    gamma : float
        The adiabatic index.
    dim : int
        The number of dimensions.

    Raises
    ------
    ValueError
        If ``gamma <= 1``, ``dim`` is not 1, 2 or 3, or ``gamma >= 7`` in 3D
        (no standard solution).
    """
    if isinstance(dim, bool) or not isinstance(dim, (int, np.integer)) or dim not in (1, 2, 3):
        raise ValueError(f"dim is {dim!r}, must be the integer 1, 2 or 3")
    g = check_bounded(gamma, "gamma", 1.0, strict=True)
    if int(dim) == 3 and g >= 7.0:
        raise ValueError(
            f"gamma is {gamma!r}: in 3D the standard Sedov solution needs gamma < 7"
            " (V2 < V*); the singular and vacuum-core cases are not implemented"
        )
    return g, int(dim)


class _Similarity:
    """Constants of the closed-form similarity solution for one (gamma, j).

    Parameters
    ----------
    gamma : float
        Adiabatic index, ``> 1`` (``< 7`` for ``j = 3``).
    j : int
        Geometry, 1, 2 or 3.

    Notes
    -----
    Names follow Kamm & Timmes (2007): ``a``
    to ``e``, ``alpha0`` to ``alpha3``, ``x1 = a V``, ``x2 = b (c V - 1)``,
    ``x3 = d (1 - e V)``, ``x4 = b (1 - c V/gamma)``; ``f = v/v2``,
    ``g = rho/rho2``, ``h = P/P2`` and ``lam = r/R``.
    """

    def __init__(self, gamma, j):
        g = gamma
        self.gamma, self.j = g, j
        self.a = (j + 2) * (g + 1.0) / 4.0
        self.b = (g + 1.0) / (g - 1.0)
        self.c = (j + 2) * g / 2.0
        denom = j * (3.0 - g) + 2.0 * (g - 1.0)
        self.d = (j + 2) * (g + 1.0) / denom
        self.e = (2.0 + j * (g - 1.0)) / 2.0
        self.v0 = 2.0 / ((j + 2) * g)
        self.v2 = 4.0 / ((j + 2) * (g + 1.0))
        # V2 - V0 without cancellation: 2 (gamma - 1)/((j+2) gamma (gamma+1)).
        self.delta_max = 2.0 * (g - 1.0) / ((j + 2) * g * (g + 1.0))
        self.ln_delta_max = math.log(self.delta_max)
        e_ = 2.0 + j * (g - 1.0)
        f_ = 2.0 * (g - 1.0) + j
        self.alpha0 = 2.0 / (j + 2)
        self.alpha2 = -(g - 1.0) / f_
        self.alpha1 = (j + 2) * g / e_ * (2.0 * j * (2.0 - g) / (g * (j + 2) ** 2) - self.alpha2)
        self.alpha3 = j / f_
        self.beta = -self.alpha2
        # kappa = (alpha1 (j+2) - 2)/(2 - gamma), reduced by hand so that it
        # is finite at gamma = 2.
        self.kappa = 2.0 * j / e_ - ((j * j + 4.0) * (g - 1.0) + 4.0 * j) / (e_ * f_)
        # x3 - x4 = (2 - gamma) k_red (V - V2).
        self.k_red = j * (j + 2) * (g + 1.0) ** 2 / (2.0 * (g - 1.0) * denom)
        self.ln_bc = math.log(self.b * self.c)

    def logs(self, y):
        """Return the logarithms of the profiles at ``y = ln(V - V0)``.

        Parameters
        ----------
        y : ndarray, shape (M,)
            ``ln(V - V0)``, in ``(-inf, ln(V2 - V0)]``.

        Returns
        -------
        ln_lam, ln_f, ln_g, ln_h : ndarray, shape (M,)
            Logarithms of ``r/R``, ``v/v2``, ``rho/rho2`` and ``P/P2``.
        dln_lam_dy : ndarray, shape (M,)
            ``d ln(lam)/dy = (V - V0) d ln(lam)/dV`` (positive).
        """
        delta = np.exp(y)
        v = self.v0 + delta
        ln_x1 = np.log(self.a * v)
        ln_x2 = self.ln_bc + y
        x3 = self.d * (1.0 - self.e * v)
        ln_x3 = np.log(x3)
        x4 = self.b * (1.0 - self.c * v / self.gamma)
        ln_x4 = np.log(x4)
        ln_lam = -self.alpha0 * ln_x1 - self.alpha2 * ln_x2 - self.alpha1 * ln_x3
        ln_f = ln_x1 + ln_lam
        # ln(x3/x4)/(2 - gamma) = w log1p(z)/z, z = (2 - gamma) w.
        w = self.k_red * (delta - self.delta_max) / x4
        z = (2.0 - self.gamma) * w
        ratio = np.ones_like(z)
        big = np.abs(z) > 1e-8
        ratio[big] = np.log1p(z[big]) / z[big]
        small = ~big
        ratio[small] = 1.0 - 0.5 * z[small] + z[small] ** 2 / 3.0
        phi = self.kappa * ln_x3 + 2.0 * w * ratio
        ln_g = self.alpha3 * ln_x2 + phi
        ln_h = self.j * self.alpha0 * ln_x1 - 2.0 * self.alpha1 * ln_x3 + ln_x4 + phi
        dln_lam_dy = (
            -self.alpha0 * self.a * delta / (self.a * v)
            - self.alpha2
            + self.alpha1 * self.d * self.e * delta / x3
        )
        return ln_lam, ln_f, ln_g, ln_h, dln_lam_dy

    def solve_y(self, ln_lam_target):
        """Invert ``ln lam(y)`` for ``y`` by bracketed Newton iteration.

        Parameters
        ----------
        ln_lam_target : ndarray, shape (M,)
            ``ln(r/R)``, finite and ``<= 0``.

        Returns
        -------
        ndarray, shape (M,)
            ``y = ln(V - V0)`` with ``lam(y) = r/R`` to round-off.

        Raises
        ------
        RuntimeError
            If the iteration does not converge (not expected).
        """
        target = np.asarray(ln_lam_target, dtype=np.float64)
        hi = np.full_like(target, self.ln_delta_max)
        # Near the centre ln lam = c0 + beta y; start there.
        c0 = (
            -self.alpha0 * math.log(self.a * self.v0)
            - self.alpha2 * self.ln_bc
            - self.alpha1 * math.log(self.d * (1.0 - self.e * self.v0))
        )
        y = np.minimum((target - c0) / self.beta, self.ln_delta_max)
        lo = y - 1.0
        step = np.ones_like(target)
        for _ in range(_ROOT_MAX_ITER):
            above = self.logs(lo)[0] >= target
            if not np.any(above):
                break
            step[above] *= 2.0
            lo[above] -= step[above]
        else:
            raise RuntimeError("could not bracket r/R in the Sedov solution")
        y = np.clip(y, lo, hi)
        for _ in range(_ROOT_MAX_ITER):
            ln_lam, _, _, _, slope = self.logs(y)
            resid = ln_lam - target
            lo = np.where(resid < 0.0, y, lo)
            hi = np.where(resid > 0.0, y, hi)
            y_new = y - resid / slope
            outside = ~((y_new > lo) & (y_new < hi))
            y_new = np.where(outside & (resid != 0.0), 0.5 * (lo + hi), y_new)
            y_new = np.where(resid == 0.0, y, y_new)
            done = np.abs(y_new - y) <= 4.0 * np.spacing(np.maximum(np.abs(y), 1.0))
            y = y_new
            if np.all(done):
                return y
        raise RuntimeError("Sedov r/R inversion did not converge")

    def centre_ln_h(self):
        """Return ``ln(P(0)/P2)``, the central pressure ratio.

        Returns
        -------
        float
            Logarithm of the pressure at ``r = 0`` over the post-shock
            pressure (Kamm & Timmes (2007)).
        """
        # At V = V0 (delta = 0): the same formula as logs() without x2.
        v = self.v0
        ln_x1 = math.log(self.a * v)
        x3 = self.d * (1.0 - self.e * v)
        x4 = self.b * (1.0 - self.c * v / self.gamma)
        w = -self.k_red * self.delta_max / x4
        z = (2.0 - self.gamma) * w
        ratio = math.log1p(z) / z if abs(z) > 1e-8 else 1.0 - 0.5 * z + z * z / 3.0
        phi = self.kappa * math.log(x3) + 2.0 * w * ratio
        return self.j * self.alpha0 * ln_x1 - 2.0 * self.alpha1 * math.log(x3) + math.log(x4) + phi

    def integrate(self, integrand):
        """Integrate a profile functional over ``0 <= lam <= 1``.

        Tanh-sinh quadrature in ``tau = (V - V0)^beta`` on ``[0, tau_max]``
        (``tau`` grows like ``lam`` at the centre), with the step halved
        until two successive results agree to ``_QUADRATURE_RTOL``.

        Parameters
        ----------
        integrand : callable
            ``integrand(ln_lam, ln_f, ln_g, ln_h)`` returning the value to
            integrate with respect to ``lam`` (array of the same shape).

        Returns
        -------
        float
            The integral over ``lam`` from 0 to 1.

        Raises
        ------
        RuntimeError
            If the quadrature does not converge.
        """
        ln_tau_max = self.beta * self.ln_delta_max
        previous = None
        step = 0.25
        while step >= _TANH_SINH_MIN_STEP:
            t = np.arange(-_TANH_SINH_T_MAX, _TANH_SINH_T_MAX + 0.5 * step, step)
            zeta = math.pi * np.sinh(t)
            # ln sigma(zeta) and sigma(zeta) sigma(-zeta), sigma the logistic.
            ln_sig = -np.logaddexp(0.0, -zeta)
            ln_sig_c = -np.logaddexp(0.0, zeta)
            ln_tau = ln_tau_max + ln_sig
            # d tau/dt = tau_max sigma (1 - sigma) pi cosh t; with
            # d lam = lam (d ln lam/dy) dy and dy = d tau/(beta tau):
            # d lam/dt = lam (d ln lam/dy) (1 - sigma) pi cosh t / beta.
            y = ln_tau / self.beta
            ln_lam, ln_f, ln_g, ln_h, slope = self.logs(y)
            weight = np.exp(ln_lam + ln_sig_c) * slope * math.pi * np.cosh(t) / self.beta
            total = step * float(np.sum(integrand(ln_lam, ln_f, ln_g, ln_h) * weight))
            if previous is not None and abs(total - previous) <= _QUADRATURE_RTOL * abs(total):
                return total
            previous = total
            step *= 0.5
        raise RuntimeError("Sedov energy quadrature did not converge")


@functools.lru_cache(maxsize=64)
def _similarity(gamma, dim):
    """Return the cached :class:`_Similarity` and its ``alpha``.

    Parameters
    ----------
    gamma : float
        Adiabatic index (checked).
    dim : int
        Geometry (checked).

    Returns
    -------
    sim : _Similarity
        The solution's constants.
    alpha : float
        ``E = alpha rho0 R^(j+2)/t^2``.
    """
    sim = _Similarity(gamma, dim)
    j = dim

    def energy(ln_lam, ln_f, ln_g, ln_h):
        # (g f^2 + h) lam^(j-1)
        return (np.exp(ln_g + 2.0 * ln_f) + np.exp(ln_h)) * np.exp((j - 1) * ln_lam)

    integral = sim.integrate(energy)
    alpha = 8.0 * _SIGMA[j] * integral / ((j + 2) ** 2 * (gamma * gamma - 1.0))
    return sim, alpha


def sedov_alpha(gamma, dim):
    """Return the Sedov energy constant ``alpha``.

    Parameters
    ----------
    gamma : float
        Adiabatic index, ``> 1`` (``< 7`` in 3D).
    dim : int
        Geometry: 1 (planar), 2 (cylindrical) or 3 (spherical).

    Returns
    -------
    float
        ``alpha`` in ``E = alpha rho0 R^(dim+2)/t^2`` (Kamm & Timmes
        (2007)), ``E`` the total blast energy (both sides in 1D).

    Raises
    ------
    ValueError
        If ``gamma`` or ``dim`` is invalid.
    """
    g, j = _check_gamma_dim(gamma, dim)
    return _similarity(g, j)[1]


def sedov_xi0(gamma, dim):
    """Return the dimensionless shock-radius constant ``xi0``.

    Parameters
    ----------
    gamma : float
        Adiabatic index, ``> 1`` (``< 7`` in 3D).
    dim : int
        Geometry: 1 (planar), 2 (cylindrical) or 3 (spherical).

    Returns
    -------
    float
        ``xi0 = alpha^(-1/(dim+2))``, so that the shock radius is
        ``R = xi0 (E t^2/rho0)^(1/(dim+2))``. For gamma = 5/3: 1.18370399
        (1D, ``E`` over both sides), 1.15378709 (2D), 1.15166642 (3D)
        (``docs/cases.md`` §2; tables computed with mpmath).

    Raises
    ------
    ValueError
        If ``gamma`` or ``dim`` is invalid.

    Examples
    --------
    >>> round(sedov_xi0(5.0 / 3.0, 3), 10)
    1.1516664179
    """
    g, j = _check_gamma_dim(gamma, dim)
    return _similarity(g, j)[1] ** (-1.0 / (j + 2))


def sedov(r, t, E, rho0, gamma, dim, *, p_ambient=0.0):
    """Evaluate the Sedov-Taylor blast wave at radii ``r`` and time ``t``.

    Parameters
    ----------
    r : array_like, shape (...)
        Distances from the blast centre (``>= 0``); in 1D ``|x - x_c|``.
    t : float
        Time since the energy release, ``>= 0``.
    E : float
        Blast energy, ``> 0`` (1D: total over both sides of the plane).
    rho0 : float
        Uniform ambient density, ``> 0``.
    gamma : float
        Adiabatic index, ``> 1`` (``< 7`` in 3D).
    dim : int
        Geometry: 1 (planar), 2 (cylindrical) or 3 (spherical).
    p_ambient : float, optional
        Pressure returned outside the shock (default 0). The solution
        inside is the strong-shock one, which assumes a cold ambient gas.

    Returns
    -------
    dict
        ``rho``, ``v`` (radial velocity), ``pressure``, ``u`` (specific
        internal energy ``P/((gamma-1) rho)``): ndarrays shaped like ``r``,
        in the units of ``E``, ``rho0``, ``r`` and ``t``. For ``r <= R`` the
        similarity solution, with the post-shock state
        ``rho = rho0 (gamma+1)/(gamma-1)``, ``v = 2 U/(gamma+1)``,
        ``P = 2 rho0 U^2/(gamma+1)`` (``U = 2R/((dim+2) t)``) at ``r = R``;
        at ``r = 0``, ``rho = v = 0`` and ``u = inf``. For ``r > R`` (and
        everywhere at ``t = 0``) the ambient state ``rho0``, ``v = 0``,
        ``p_ambient``. ``R_shock``: the shock radius
        ``xi0 (E t^2/rho0)^(1/(dim+2))`` (float).

    Raises
    ------
    ValueError
        If ``r`` has negative or NaN entries, or ``t``, ``E``, ``rho0``,
        ``gamma``, ``dim`` or ``p_ambient`` is invalid.

    Examples
    --------
    >>> sol = sedov([0.0, 0.1], 0.05, 1.0, 1.0, 5.0 / 3.0, 3)
    >>> round(sol["R_shock"], 5)
    0.34747
    """
    g, j = _check_gamma_dim(gamma, dim)
    e_blast = check_bounded(E, "E", 0.0, strict=True)
    rho_amb = check_bounded(rho0, "rho0", 0.0, strict=True)
    tf, p_amb, r_arr = _check_time_pressure_radii(t, p_ambient, r)
    sim, alpha = _similarity(g, j)
    shape = r_arr.shape
    rs = r_arr.reshape(-1)
    rho = np.full_like(rs, rho_amb)
    vel = np.zeros_like(rs)
    pres = np.full_like(rs, p_amb)
    u = np.full_like(rs, p_amb / ((g - 1.0) * rho_amb))
    if tf == 0.0:
        radius = 0.0
    else:
        radius = (e_blast * tf * tf / (alpha * rho_amb)) ** (1.0 / (j + 2))
        _fill_blast(sim, rs, radius, tf, rho_amb, g, j, (rho, vel, pres, u))
    return {
        "rho": rho.reshape(shape),
        "v": vel.reshape(shape),
        "pressure": pres.reshape(shape),
        "u": u.reshape(shape),
        "R_shock": float(radius),
    }


def _check_time_pressure_radii(t, p_ambient, r):
    """Return ``t``, ``p_ambient`` as floats and ``r`` as a float64 array, checked."""
    try:
        tf = float(t)
        p_amb = float(p_ambient)
    except (TypeError, ValueError):
        raise ValueError(f"t and p_ambient must be numbers, got {t!r}, {p_ambient!r}") from None
    if not math.isfinite(tf) or tf < 0.0:
        raise ValueError(f"t is {t!r}, must be a finite number >= 0")
    if not math.isfinite(p_amb) or p_amb < 0.0:
        raise ValueError(f"p_ambient is {p_ambient!r}, must be a finite number >= 0")
    r_arr = np.asarray(r, dtype=np.float64)
    if np.any(np.isnan(r_arr)):
        raise ValueError("r contains NaN")
    if np.any(r_arr < 0.0):
        raise ValueError(
            f"r has negative entries (min {r_arr.min()!r}); pass distances |x - centre|"
        )
    return tf, p_amb, r_arr


def _fill_blast(sim, rs, radius, tf, rho_amb, g, j, out):
    """Write the similarity solution into ``out = (rho, v, P, u)`` where ``0 <= rs <= radius``.

    The solution is scaled by the post-shock state (``rho2``, ``v2``, ``p2``)
    of a shock at ``radius`` moving at ``U = 2 radius / ((j + 2) t)``.
    """
    rho, vel, pres, u = out
    u_shock = 2.0 * radius / ((j + 2) * tf)
    rho2 = rho_amb * sim.b
    v2 = 2.0 * u_shock / (g + 1.0)
    p2 = 2.0 * rho_amb * u_shock**2 / (g + 1.0)
    inside = (rs > 0.0) & (rs <= radius)
    centre = rs == 0.0
    if np.any(inside):
        ln_lam = np.minimum(np.log(rs[inside] / radius), 0.0)
        y = sim.solve_y(ln_lam)
        _, _, ln_g, ln_h, _ = sim.logs(y)
        rho[inside] = rho2 * np.exp(ln_g)
        vel[inside] = v2 * sim.a * (sim.v0 + np.exp(y)) * np.exp(ln_lam)
        pres[inside] = p2 * np.exp(ln_h)
        with np.errstate(over="ignore"):
            u[inside] = p2 / ((g - 1.0) * rho2) * np.exp(ln_h - ln_g)
    if np.any(centre):
        rho[centre] = 0.0
        vel[centre] = 0.0
        pres[centre] = p2 * math.exp(sim.centre_ln_h())
        u[centre] = np.inf
