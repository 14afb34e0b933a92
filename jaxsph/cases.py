"""The built-in Sod and Sedov cases of ``cases.md``, as pure lattice builders.

`build_ics` returns an *uninitialised* `State` (derived fields 0; ``make_case``
initialises it), the case's `Params` and a `CaseInfo` with the end time, the
units and the analytic reference parameters. Lattice geometry is numpy; the
values that come from the physical parameters (masses, velocities, internal
energies, smoothing lengths through eta) use arithmetic that also runs on JAX
tracers, so gradients can flow from a state to the Sod states, E0, gamma or eta.

All cases: gamma = 5/3, cubic spline, eta = 1.2348, cfl = 0.1, alpha = 0.8,
periodic box, code units cgs (1), equal masses within each lattice, ids
``0 .. N-1`` in lattice order (x slowest), h = eta x the lattice's mean spacing
(V/N)^(1/d), u = P / ((gamma - 1) rho). Box sides on unused axes are 1.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import numpy as np

from jaxsph import checks
from jaxsph import units as units_mod
from jaxsph.oracle.state import PARAM_DEFAULTS
from jaxsph.units import CGS, UnitSystem

GAMMA = PARAM_DEFAULTS["gamma"]
ETA = PARAM_DEFAULTS["eta"]
CFL = PARAM_DEFAULTS["cfl"]
ALPHA = PARAM_DEFAULTS["alpha"]

#: Sedov xi0 with R(t) = xi0 (E t^2 / rho0)^(1/(d+2)) for gamma = 5/3 (1D: E is the
#: total over both sides), ``docs/cases.md`` §2 (tables computed with mpmath).
SEDOV_XI0 = {1: 1.1837039890326, 2: 1.1537870875108, 3: 1.1516664179315}

#: Parameters of `Params` a case may override (dim and box are fixed by the lattice).
PARAM_OVERRIDES = ("kernel", "eta", "h_tolerance", "max_h_iterations", "h_min", "h_max",
                   "gamma", "alpha", "cfl", "max_volume_change", "dt_max", "dt_min",
                   "integrator", "limiter")


@dataclasses.dataclass(frozen=True)
class Case:
    """A registered case: what `list_cases` shows and `build_ics` builds.

    Attributes
    ----------
    name : str
        ``sod_1d`` ... ``sedov_3d``.
    kind : str
        ``"sod"`` or ``"sedov"``.
    dim : int
        Number of active axes.
    sizes : dict
        Resolution parameter ``n`` per size (``"ci"``, ``"full"``).
    t_end : float
        End time in code units (cgs).
    description : str
        One line for ``jaxsph cases``.
    extra : tuple of str
        Case-specific overrides besides ``n`` and the `Params` fields.
    """

    name: str
    kind: str
    dim: int
    sizes: dict
    t_end: float
    description: str
    extra: tuple[str, ...]

    def n_particles(self, n: int) -> int:
        """Return the particle count at resolution ``n`` (without building the lattice)."""
        _check_n(self, n)
        d = self.dim
        if self.kind == "sedov":
            return n ** d
        if d == 1:
            return n + n // 8
        if d == 2:
            return 2 * (n * (n // 2) + (3 * n // 8) * (3 * n // 16))
        return 2 * (n // 2) ** 3 * 2 + 2 * (n // 4) ** 3 * 2


@dataclasses.dataclass(frozen=True)
class CaseInfo:
    """What a built case is: sizes, end time, units and analytic reference.

    Attributes
    ----------
    name, kind, size : str
        Case name, ``"sod"``/``"sedov"``, and ``"ci"``/``"full"``/``"custom"``.
    dim : int
        Number of active axes.
    n : int
        Resolution parameter (particles per unit length of the dense lattice).
    n_particles : int
        Number of particles.
    t_end : float
        End time in code units.
    box : tuple of 3 floats
        Periodic box sides in code units.
    units : UnitSystem
        Code units, for the HDF5 ``/Units`` group.
    description : str
        One line.
    reference : dict
        Analytic reference parameters. Sod: ``left``, ``right`` (rho, v, P),
        ``x0`` (1.0; mirror interface at 0 = 2), ``gamma``. Sedov: ``E0``,
        ``rho0``, ``P0``, ``gamma``, ``centre`` (3,), ``n_hot``, ``xi0``,
        ``R_end`` (shock radius at ``t_end``; both None if gamma != 5/3) and, for
        physical units, the physical inputs (``E_erg``, ``n_H_cm3``, ``T0_K``,
        ``t_end_yr``).
    """

    name: str
    kind: str
    size: str
    dim: int
    n: int
    n_particles: int
    t_end: float
    box: tuple[float, float, float]
    units: UnitSystem
    description: str
    reference: dict


CASES: dict[str, Case] = {
    c.name: c
    for c in (
        Case("sod_1d", "sod", 1, {"ci": 400, "full": 800}, 0.2,
             "Sod shock tube on 1D lattices, n and n/8 per unit length, box 2",
             ("left", "right")),
        Case("sod_2d", "sod", 2, {"ci": 64, "full": 128}, 0.2,
             "Sod shock tube on square lattices, n and 3n/8 per unit length, box 2 x 0.5",
             ("left", "right")),
        Case("sod_3d", "sod", 3, {"ci": 32, "full": 64}, 0.2,
             "Sod shock tube on BCC lattices (SWIFT SodShock_BCC_3D), n and n/2, box 2 x 0.5 x 0.5",
             ("left", "right")),
        Case("sedov_1d", "sedov", 1, {"ci": 1001, "full": 1001}, 0.05,
             "Sedov-Taylor blast, E0 = 1 in the 3 central of n cell-centred particles, unit box",
             ("E0", "rho0", "P0", "n_hot")),
        Case("sedov_2d", "sedov", 2, {"ci": 64, "full": 128}, 0.05,
             "Sedov-Taylor blast, E0 = 1 in the 12 central of n^2 lattice particles, unit box",
             ("E0", "rho0", "P0", "n_hot")),
        Case("sedov_3d", "sedov", 3, {"ci": 32, "full": 64}, 0.05,
             "Sedov-Taylor blast, E0 = 1 in the 32 central of n^3 lattice particles, unit box "
             "(--units ism: 1e51 erg into n_H = 1 cm^-3, 1e4 yr)",
             ("E0", "rho0", "P0", "n_hot")),
    )
}

_SOD_LEFT = (1.0, 0.0, 1.0)
_SOD_RIGHT = {1: (0.125, 0.0, 0.1), 2: (0.140625, 0.0, 0.1), 3: (0.125, 0.0, 0.1)}
_SOD_BOX = {1: (2.0, 1.0, 1.0), 2: (2.0, 0.5, 1.0), 3: (2.0, 0.5, 0.5)}
_SEDOV_HOT = {1: 3, 2: 12, 3: 32}

# sedov_3d --units ism (cases.md "Physical units").
ISM_E_ERG = 1e51
ISM_N_H_CM3 = 1.0
ISM_T0_K = 100.0
ISM_T_END_YR = 1e4


def list_cases() -> list[dict[str, Any]]:
    """Return one row per case for ``jaxsph cases``.

    Returns
    -------
    list of dict
        Keys ``name``, ``dim``, ``n_ci``, ``n_full`` (particle counts), ``t_end``,
        ``description``.
    """
    return [dict(name=c.name, dim=c.dim, n_ci=c.n_particles(c.sizes["ci"]),
                 n_full=c.n_particles(c.sizes["full"]), t_end=c.t_end,
                 description=c.description) for c in CASES.values()]


def get_case(name: str) -> Case:
    """Return the registered `Case`, raising ``ValueError`` listing the names if unknown."""
    if name not in CASES:
        raise ValueError(f"case is {name!r}, must be one of {', '.join(CASES)}")
    return CASES[name]


def _check_n(case: Case, n) -> int:
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
        raise ValueError(f"n is {n!r}, must be a positive integer")
    n = int(n)
    need = {("sod", 1): (8, "the right lattice has n/8 particles per unit length"),
            ("sod", 2): (16, "the right lattice has 3n/8 per unit length, 3n/16 rows"),
            ("sod", 3): (4, "each side's BCC block holds (n/2)^3 and (n/4)^3 points")}
    rule = need.get((case.kind, case.dim))
    if rule and n % rule[0]:
        raise ValueError(f"n is {n}, must be a multiple of {rule[0]} for {case.name} ({rule[1]})")
    if case.kind == "sedov" and n < 3:
        raise ValueError(f"n is {n}, must be >= 3 for {case.name}")
    return n


def _is_tracer(*vals) -> bool:
    return not checks.is_concrete(*vals)


def _xp(*vals):
    if _is_tracer(*vals):
        import jax.numpy as jnp

        return jnp
    return np


def _state3(name: str, value) -> tuple:
    try:
        vals = tuple(value)
    except TypeError:
        vals = ()
    if len(vals) != 3:
        raise ValueError(f"{name} is {value!r}, must be a state (rho, v, P)")
    if not _is_tracer(*vals):
        rho, v, p = (float(x) for x in vals)
        if not (math.isfinite(rho) and rho > 0):
            raise ValueError(f"{name} density is {rho!r}, must be > 0")
        if not (math.isfinite(p) and p > 0):
            raise ValueError(f"{name} pressure is {p!r}, must be > 0")
        if not math.isfinite(v):
            raise ValueError(f"{name} velocity is {v!r}, must be finite")
    return vals


# ------------------------------------------------------------------ lattices


def _grid(counts, offsets, spacing) -> np.ndarray:
    """Lattice points ``(i_k + offset_k) * spacing`` of a counts[0] x counts[1] x ... grid."""
    axes = [(np.arange(c) + o) * spacing for c, o in zip(counts, offsets, strict=True)]
    mesh = np.meshgrid(*axes, indexing="ij")
    pts = np.stack([m.reshape(-1) for m in mesh], axis=1)
    out = np.zeros((pts.shape[0], 3))
    out[:, : pts.shape[1]] = pts
    return out


def _sod_side(dim: int, k: int, x_lo: float) -> tuple[np.ndarray, float]:
    """One half of a Sod tube, x in [x_lo, x_lo + 1): points and volume per point."""
    if dim == 1:
        pts = _grid((k,), (0.5,), 1.0 / k)
        vol = 1.0 / k
    elif dim == 2:
        # Centred square lattice, the 2D analogue of the BCC blocks below: a square
        # lattice at spacing 1/k plus the same lattice shifted by 1/(2k) along both
        # axes. A plain square lattice aligned with the shock gives rho ~ 0.55 and P
        # 7 % high on the plateau (measured, n = 64); this one is within 0.4 %
        # (docs/cases.md, "Deviations from SWIFT's set-ups").
        pts = np.concatenate([_grid((k, k // 2), (0.25, 0.25), 1.0 / k),
                              _grid((k, k // 2), (0.75, 0.75), 1.0 / k)])
        pts = pts[np.lexsort((pts[:, 1], pts[:, 0]))]
        vol = 1.0 / (2.0 * k**2)
    else:
        # SodShock_BCC_3D: a block of side 0.5 holding a simple cubic lattice of
        # (k/2)^3 points at spacing 1/k plus the same lattice shifted by 1/(2k) along
        # every axis; offsets 1/4 and 3/4 of a spacing make the block mirror-symmetric.
        m = k // 2
        block = np.concatenate([_grid((m, m, m), (0.25,) * 3, 1.0 / k),
                                _grid((m, m, m), (0.75,) * 3, 1.0 / k)])
        block = block[np.lexsort((block[:, 2], block[:, 1], block[:, 0]))]
        second = block.copy()
        second[:, 0] += 0.5
        pts = np.concatenate([block, second])
        vol = 1.0 / (2.0 * k**3)
    pts[:, 0] += x_lo
    return pts, vol


def _build_sod(case: Case, n: int, params: dict, over: dict):
    dim = case.dim
    left = _state3("left", over.pop("left", _SOD_LEFT))
    right = _state3("right", over.pop("right", _SOD_RIGHT[dim]))
    k_right = {1: n // 8, 2: 3 * n // 8, 3: n // 2}[dim]
    x_l, vol_l = _sod_side(dim, n, 0.0)
    x_r, vol_r = _sod_side(dim, k_right, 1.0)
    x = np.concatenate([x_l, x_r])
    is_left = np.concatenate([np.ones(len(x_l), bool), np.zeros(len(x_r), bool)])
    spacing = np.where(is_left, vol_l ** (1.0 / dim), vol_r ** (1.0 / dim))
    gamma, eta = params["gamma"], params["eta"]
    xp = _xp(*left, *right, gamma, eta)
    (rl, vl, pl), (rr, vr, pr) = left, right
    # Masses are rho x volume per particle: equal for the default states because
    # rho_R / rho_L is the lattices' density ratio; other states keep each lattice
    # and change its mass (so that gradients reach rho through m).
    if dim == 1:
        m_l, m_r = rl / n, rr / k_right
    elif dim == 2:
        m_l, m_r = rl / (2 * n**2), rr / (2 * k_right**2)
    else:
        m_l, m_r = rl / (2 * n**3), rr / (2 * k_right**3)
    m = xp.where(is_left, m_l, m_r)
    u = xp.where(is_left, pl / ((gamma - 1.0) * rl), pr / ((gamma - 1.0) * rr))
    vx = xp.where(is_left, vl, vr)
    v = xp.zeros((len(x), 3)) + xp.where(np.arange(3) == 0, 1.0, 0.0) * vx[:, None]
    h = eta * spacing
    reference = dict(left=left, right=right, x0=1.0, gamma=gamma)
    return x, v, m, h, u, reference, CGS, _SOD_BOX[dim]


def _shells(dim: int, n: int) -> np.ndarray:
    """Squared distances to the box centre in units of (spacing/2)^2, exact integers."""
    k = 2 * np.arange(n) + 1 - n  # 2 n (x_i - 1/2) for x_i = (i + 1/2)/n
    mesh = np.meshgrid(*([k] * dim), indexing="ij")
    return sum(m.reshape(-1).astype(np.int64) ** 2 for m in mesh)


def _hot_particles(case: Case, n: int, n_hot) -> np.ndarray:
    if isinstance(n_hot, bool) or not isinstance(n_hot, (int, np.integer)) or n_hot < 1:
        raise ValueError(f"n_hot is {n_hot!r}, must be a positive integer")
    d2 = _shells(case.dim, n)
    order = np.argsort(d2, kind="stable")
    if n_hot > d2.size:
        raise ValueError(f"n_hot is {n_hot}, but {case.name} at n = {n} has {d2.size} particles")
    if n_hot < d2.size and d2[order[n_hot - 1]] == d2[order[n_hot]]:
        sizes = np.unique(d2, return_counts=True)[1]
        complete = np.cumsum(sizes)
        ok = ", ".join(str(c) for c in complete[:5])
        raise ValueError(f"n_hot is {n_hot}, which cuts a lattice shell around the centre of "
                         f"{case.name} at n = {n}; complete shells hold {ok}, ... particles")
    return np.sort(order[:n_hot])


def _build_sedov(case: Case, n: int, params: dict, over: dict, system: UnitSystem, ism: bool):
    dim = case.dim
    if ism:
        import astropy.constants as const
        import astropy.units as u

        rho_phys = (ISM_N_H_CM3 * u.cm**-3) * (const.m_p + const.m_e)
        p_phys = (ISM_N_H_CM3 * u.cm**-3) * const.k_B * (ISM_T0_K * u.K)
        defaults = dict(E0=units_mod.to_code(ISM_E_ERG * u.erg, system),
                        rho0=units_mod.to_code(rho_phys, system),
                        P0=units_mod.to_code(p_phys, system))
        t_end = units_mod.to_code(ISM_T_END_YR * u.yr, system)
        r_end = SEDOV_XI0[3] * (defaults["E0"] * t_end**2 / defaults["rho0"]) ** 0.2
        side = float(math.ceil(3.0 * r_end))
        box = (side, side, side)
    else:
        defaults = dict(E0=1.0, rho0=1.0, P0=1e-6)
        t_end = case.t_end
        side = 1.0
        box = (1.0, 1.0, 1.0)
    vals = {k: units_mod.to_code(over.pop(k, dv), system) for k, dv in defaults.items()}
    n_hot = over.pop("n_hot", _SEDOV_HOT[dim])
    if not _is_tracer(*vals.values()):
        for k, low in (("E0", "> 0"), ("rho0", "> 0"), ("P0", ">= 0")):
            val = float(vals[k])
            if not math.isfinite(val) or not (val > 0 or (low == ">= 0" and val == 0)):
                raise ValueError(f"{k} is {val!r}, must be {low}")
    hot = _hot_particles(case, n, n_hot)
    spacing = side / n
    x = _grid((n,) * dim, (0.5,) * dim, spacing)
    gamma, eta = params["gamma"], params["eta"]
    e0, rho0, p0 = vals["E0"], vals["rho0"], vals["P0"]
    xp = _xp(e0, rho0, p0, gamma, eta)
    is_hot = np.zeros(len(x), bool)
    is_hot[hot] = True
    m_val = rho0 * side**dim / n**dim
    m = xp.zeros(len(x)) + m_val
    # SWIFT's set-up: the hot particles' u is E0 / (n_hot m), replacing the background.
    u = xp.where(is_hot, e0 / (n_hot * m_val), p0 / ((gamma - 1.0) * rho0))
    v = np.zeros((len(x), 3))
    h = eta * np.full(len(x), spacing)
    xi0 = SEDOV_XI0[dim] if (not _is_tracer(gamma) and abs(float(gamma) - GAMMA) < 1e-15) else None
    r_end = None
    if xi0 is not None and not _is_tracer(e0, rho0):
        r_end = xi0 * (float(e0) * t_end**2 / float(rho0)) ** (1.0 / (dim + 2))
    centre = tuple(side / 2 if k < dim else 0.0 for k in range(3))
    reference = dict(E0=e0, rho0=rho0, P0=p0, gamma=gamma, centre=centre, n_hot=int(n_hot),
                     hot_index=hot, xi0=xi0, R_end=r_end)
    if ism:
        reference.update(E_erg=ISM_E_ERG, n_H_cm3=ISM_N_H_CM3, T0_K=ISM_T0_K,
                         t_end_yr=ISM_T_END_YR, mean_particle_mass="m_p + m_e (neutral H)")
    return x, v, m, h, u, reference, system, box, t_end


def build_ics(name: str, size: str = "ci", units=None, **overrides):
    """Build a case's initial conditions (``cases.md``).

    Parameters
    ----------
    name : str
        A key of `CASES`.
    size : str
        ``"ci"`` or ``"full"``; ignored where ``n`` is given.
    units : None, str or UnitSystem
        ``None``/``"cgs"`` for code units 1; ``"ism"`` (``sedov_3d`` only):
        E = 1e51 erg into n_H = 1 cm^-3 hydrogen (rho0 = (m_p + m_e) n_H,
        T0 = 100 K, so P0 = n_H k_B T0), ending at 1e4 yr, in `units.ism` code
        units (pc, M_sun, kyr), box side ceil(3 R(t_end)) = 41 pc.
    **overrides
        ``n`` (resolution: particles per unit length of the dense lattice; Sedov
        particles per axis); any field of `PARAM_OVERRIDES`; Sod ``left`` and
        ``right`` states ``(rho, v, P)``; Sedov ``E0``, ``rho0``, ``P0`` (floats in
        code units or astropy quantities) and ``n_hot`` (must fill complete
        lattice shells around the centre). Float values may be JAX tracers.

    Returns
    -------
    state : State
        Uninitialised: ``x v m h u id`` set, derived fields 0, ``t`` = 0.
    params : Params
        The case's run parameters (dim, box, gamma, eta, cfl, alpha, kernel).
    info : CaseInfo
        End time, sizes, units and the analytic reference parameters.
    """
    from jaxsph.oracle.state import Params, State

    case = get_case(name)
    over = dict(overrides)
    if "n" in over:
        n, size = _check_n(case, over.pop("n")), "custom"
    else:
        if size not in case.sizes:
            raise ValueError(f"size is {size!r}, must be one of {', '.join(case.sizes)}")
        n = case.sizes[size]
    for fixed in ("dim", "box"):
        if fixed in over:
            raise ValueError(f"{fixed} cannot be overridden: it is fixed by the {name} lattice")
    pvals = dict(kernel="cubic_spline", eta=ETA, gamma=GAMMA, alpha=ALPHA, cfl=CFL)
    for key in PARAM_OVERRIDES:
        if key in over:
            pvals[key] = over.pop(key)
    # The parameters as a whole, before anything is computed with them (gamma = 1 would
    # divide by zero in the set-up); traced values are checked by the caller.
    checks.check_params({k: v for k, v in pvals.items() if checks.is_concrete(v)})
    ism = False
    if units is not None and not (isinstance(units, str) and units.lower() in ("cgs", "code")):
        if isinstance(units, str) and units.lower() == "ism" and name == "sedov_3d":
            ism = True
        elif isinstance(units, UnitSystem) and units == CGS:
            pass
        else:
            raise ValueError(f"units is {units!r}: {name} is defined in code units only "
                             "(units='ism' is available for sedov_3d)")
    system = units_mod.ism() if ism else CGS
    t_end = case.t_end
    if case.kind == "sod":
        x, v, m, h, u, ref, system, box = _build_sod(case, n, pvals, over)
    else:
        x, v, m, h, u, ref, system, box, t_end = _build_sedov(case, n, pvals, over, system, ism)
    if over:
        allowed = ("n",) + PARAM_OVERRIDES + case.extra
        raise ValueError(f"unknown override(s) for {name}: {', '.join(sorted(over))}; "
                         f"allowed: {', '.join(allowed)}")
    params = Params(dim=case.dim, box=tuple(float(b) for b in box), **pvals)
    ids = np.arange(len(x), dtype=np.int64)
    state = State.from_arrays(x, v, m, h, u, id=ids)
    if checks.is_concrete(*(getattr(params, k) for k in params.float_names)):
        params.check()
    if checks.is_concrete(state.x, state.v, state.m, state.h, state.u):
        checks.check_particles(state.x, state.v, state.m, state.h, state.u, state.id, params.box,
                               case.dim, params.kernel)
    info = CaseInfo(name=name, kind=case.kind, size=size, dim=case.dim, n=n,
                    n_particles=len(x), t_end=float(t_end), box=params.box, units=system,
                    description=case.description, reference=ref)
    return state, params, info


def make_case(name: str, size: str = "ci", units=None, **overrides):
    """Build a case and initialise it (``docs/conventions.md`` "Interfaces": ``jaxsph.make_case``).

    `build_ics` followed by ``jaxsph.driver.initialise`` (density, ghost,
    force and time step at t = 0, ``docs/conventions.md``).

    Parameters
    ----------
    name : str
        A key of `CASES`.
    size : str
        ``"ci"`` or ``"full"``.
    units : None, str or UnitSystem
        As in `build_ics`.
    **overrides
        As in `build_ics`.

    Returns
    -------
    state : State
        The initialised state.
    params : Params
        The case's run parameters.
    """
    from jaxsph.driver import initialise

    state, params, _ = build_ics(name, size=size, units=units, **overrides)
    return initialise(state, params), params
