"""Sod shock tube gates (``cases.md`` "Sod shock tube" and "What correct means").

Compared on the window x - x0 in [-0.5, 0.5] around the main interface x0 = 1,
which the waves of the mirror interface at x = 0 ≡ 2 do not reach by t = 0.2.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from jaxsph.analytic import riemann, star_state
from jaxsph.files import new_figure, save_figure
from jaxsph.validate.gates import Gate
from jaxsph.validate.norms import crossing, l1_norm

#: Half width of the comparison window about x0 (cases.md).
WINDOW = 0.5
#: Plateau samples stay this many smoothing lengths (of the plateau's own particles)
#: away from the waves' edges.
PLATEAU_MARGIN_H = 2.0


@dataclasses.dataclass(frozen=True)
class SodProblem:
    """The Riemann problem of one Sod run.

    Attributes
    ----------
    left, right : tuple of float
        (ρ, v, P) on either side of ``x0``.
    gamma : float
        Adiabatic index.
    x0 : float
        Interface position.
    t : float
        Time of the comparison.
    """

    left: tuple
    right: tuple
    gamma: float
    x0: float
    t: float


def window(final: dict, prob: SodProblem) -> dict:
    """Particles of ``final`` inside the window, sorted by x, with the exact solution.

    Parameters
    ----------
    final : dict of ndarray
        Particle fields (``x`` (N, 3), ``v`` (N, 3), ``rho``, ``pressure``, ``h``).
    prob : SodProblem
        The problem.

    Returns
    -------
    dict
        ``x`` (x - x0), ``rho``, ``v``, ``pressure``, ``h`` and ``exact_*`` arrays.
    """
    x = np.asarray(final["x"])[:, 0] - prob.x0
    sel = np.abs(x) <= WINDOW
    order = np.argsort(x[sel])
    out = {
        "x": x[sel][order],
        "rho": np.asarray(final["rho"])[sel][order],
        "v": np.asarray(final["v"])[:, 0][sel][order],
        "pressure": np.asarray(final["pressure"])[sel][order],
        "h": np.asarray(final["h"])[sel][order],
    }
    ex = riemann(out["x"], prob.t, prob.left, prob.right, prob.gamma, x0=0.0)
    out["exact_rho"] = ex["rho"]
    out["exact_v"] = ex["v"]
    out["exact_pressure"] = ex["pressure"]
    return out


def measure(final: dict, prob: SodProblem) -> dict:
    """Every Sod measurement: L1 norms, plateau values, wave positions.

    Parameters
    ----------
    final : dict of ndarray
        Particle fields at time ``prob.t``.
    prob : SodProblem
        The problem.

    Returns
    -------
    dict
        ``l1_rho``, ``l1_pressure``, ``l1_v``, ``plateau_pressure_error``,
        ``plateau_v_error`` (relative), ``shock_offset_h``, ``contact_offset_h``
        (|measured - exact| in smoothing lengths), and the raw positions.
    """
    w = window(final, prob)
    star = star_state(prob.left, prob.right, prob.gamma)
    t = prob.t
    x_tail = star["speed_left_tail"] * t
    x_contact = star["v_star"] * t
    x_shock = star["shock_speed_right"] * t
    h_med = float(np.median(w["h"]))

    def plateau_between(lo, hi):
        raw = (w["x"] > lo) & (w["x"] < hi)
        margin = PLATEAU_MARGIN_H * (float(np.median(w["h"][raw])) if raw.any() else h_med)
        return (w["x"] > lo + margin) & (w["x"] < hi - margin)

    left_plateau = plateau_between(x_tail, x_contact)
    right_plateau = plateau_between(x_contact, x_shock)
    plateau = left_plateau | right_plateau
    p_plateau = float(np.median(w["pressure"][plateau])) if plateau.any() else np.nan
    v_plateau = float(np.median(w["v"][plateau])) if plateau.any() else np.nan

    # Shock: where ρ falls through the mean of its two sides, beyond the contact.
    beyond = w["x"] > x_contact
    rho_shock_level = 0.5 * (star["rho_star_right"] + prob.right[0])
    x_shock_meas = crossing(w["x"][beyond], w["rho"][beyond], rho_shock_level, rising=False)
    # Contact: where ρ falls through the mean of the two star densities, between
    # the rarefaction tail and the shock.
    between = (w["x"] > x_tail) & (w["x"] < x_shock)
    rho_contact_level = 0.5 * (star["rho_star_left"] + star["rho_star_right"])
    x_contact_meas = crossing(w["x"][between], w["rho"][between], rho_contact_level,
                              rising=False)
    h_shock = float(np.median(w["h"][right_plateau])) if right_plateau.any() else h_med
    h_contact = h_shock
    return {
        "l1_rho": l1_norm(w["rho"], w["exact_rho"]),
        "l1_pressure": l1_norm(w["pressure"], w["exact_pressure"]),
        "l1_v": l1_norm(w["v"], w["exact_v"]),
        "plateau_pressure": p_plateau,
        "plateau_v": v_plateau,
        "plateau_pressure_error": abs(p_plateau - star["p_star"]) / star["p_star"],
        "plateau_v_error": abs(v_plateau - star["v_star"]) / star["v_star"],
        "shock_position": x_shock_meas,
        "shock_exact": x_shock,
        "shock_offset_h": abs(x_shock_meas - x_shock) / h_shock,
        "contact_position": x_contact_meas,
        "contact_exact": x_contact,
        "contact_offset_h": abs(x_contact_meas - x_contact) / h_contact,
        "n_window": int(w["x"].size),
    }


def gates(m: dict, thresholds: dict) -> list[Gate]:
    """Gate rows from Sod measurements.

    Parameters
    ----------
    m : dict
        Output of `measure` (plus ``order_rho`` if a convergence pair was run).
    thresholds : dict
        Gate name -> threshold (``validation/thresholds.toml``).

    Returns
    -------
    list of Gate
    """
    rows = [
        Gate("plateau_pressure_error", m["plateau_pressure_error"],
             thresholds["plateau_pressure_error"],
             description="|median plateau P - P*| / P*"),
        Gate("plateau_v_error", m["plateau_v_error"], thresholds["plateau_v_error"],
             description="|median plateau v - v*| / v*"),
        Gate("shock_offset_h", m["shock_offset_h"], thresholds["shock_offset_h"],
             unit="h", description="|shock position - exact| in smoothing lengths"),
        Gate("contact_offset_h", m["contact_offset_h"], thresholds["contact_offset_h"],
             unit="h", description="|contact position - exact| in smoothing lengths"),
        Gate("l1_rho", m["l1_rho"], thresholds["l1_rho"],
             description="L1 per particle of rho on x - 1 in [-0.5, 0.5]"),
        Gate("l1_pressure", m["l1_pressure"], thresholds["l1_pressure"],
             description="L1 per particle of P on x - 1 in [-0.5, 0.5]"),
        Gate("l1_v", m["l1_v"], thresholds["l1_v"],
             description="L1 per particle of v_x on x - 1 in [-0.5, 0.5]"),
    ]
    if "order_rho" in m and "order_rho" in thresholds:
        rows.append(Gate("order_rho", m["order_rho"], thresholds["order_rho"], op=">=",
                         description="L1(rho) convergence order between two resolutions"))
    return rows


def plot(final: dict, prob: SodProblem, path, title: str = "") -> None:
    """Density, velocity and pressure profiles against the exact solution (PNG).

    Parameters
    ----------
    final : dict of ndarray
        Particle fields.
    prob : SodProblem
        The problem.
    path : str or Path
        Output PNG, written atomically.
    title : str
        Figure title.
    """
    w = window(final, prob)
    xs = np.linspace(-WINDOW, WINDOW, 2001)
    ex = riemann(xs, prob.t, prob.left, prob.right, prob.gamma, x0=0.0)
    fig = new_figure(figsize=(13, 3.8), layout="constrained")
    axes = fig.subplots(1, 3)
    for ax, key, label in zip(axes, ("rho", "v", "pressure"), ("ρ", "v_x", "P")):
        ax.plot(w["x"], w[key], ".", ms=2, alpha=0.4, label="particles")
        ax.plot(xs, ex[key], "k-", lw=1, label="exact")
        ax.set_xlabel("x − 1")
        ax.set_ylabel(label)
    axes[0].legend(loc="upper right")
    fig.suptitle(title)
    save_figure(fig, path, dpi=110)
