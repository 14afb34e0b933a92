"""Sedov–Taylor blast gates (``cases.md`` "Sedov–Taylor blast" and "What correct means").

The density is binned in radius about the blast centre (bins of `BIN_WIDTH`,
as for SWIFT's reference figure); the radius of the peak bin is compared with
the similarity solution's shock radius R(t).
"""

from __future__ import annotations

import dataclasses

import numpy as np

from jaxsph.analytic import sedov
from jaxsph.files import new_figure, save_figure
from jaxsph.validate.gates import Gate
from jaxsph.validate.norms import binned_mean

#: Radial bin width for the density profile (cases.md: "radial density bins 0.005 wide").
#: Where the lattice spacing is finer (sedov_1d: 1/1001) the bins are one spacing wide,
#: so that a bin is not wider than a few smoothing lengths.
BIN_WIDTH = 0.005


@dataclasses.dataclass(frozen=True)
class SedovProblem:
    """The blast of one Sedov run.

    Attributes
    ----------
    E0, rho0, gamma : float
        Blast energy, ambient density, adiabatic index.
    dim : int
        Dimension.
    centre : tuple of float
        Blast centre (3 components).
    t : float
        Time of the comparison.
    spacing : float
        Ambient lattice spacing (sets the bin width, `bin_width`).
    """

    E0: float
    rho0: float
    gamma: float
    dim: int
    centre: tuple
    t: float
    spacing: float = BIN_WIDTH

    @property
    def bin_width(self) -> float:
        """Radial bin width: `BIN_WIDTH`, or the lattice spacing where that is finer."""
        return min(BIN_WIDTH, self.spacing)


def radii(final: dict, prob: SedovProblem) -> np.ndarray:
    """Distance of each particle from the centre, on the active axes."""
    dx = np.asarray(final["x"])[:, : prob.dim] - np.asarray(prob.centre)[: prob.dim]
    return np.sqrt(np.sum(dx * dx, axis=1))


def measure(final: dict, prob: SedovProblem, bin_width: float | None = None) -> dict:
    """Every Sedov measurement: shock radius from the peak of binned ρ, peak ρ, L1.

    Parameters
    ----------
    final : dict of ndarray
        Particle fields at ``prob.t``.
    prob : SedovProblem
        The problem.
    bin_width : float, optional
        Radial bin width (default ``prob.bin_width``).

    Returns
    -------
    dict
        ``r_peak``, ``R_exact``, ``peak_offset_h`` (|r_peak - R| / h of the ambient
        gas the shock runs into),
        ``peak_offset_rel`` (|r_peak - R| / R), ``peak_rho`` and ``l1_rho``
        (binned ρ against the exact profile for r < 1.25 R).
    """
    bin_width = prob.bin_width if bin_width is None else bin_width
    r = radii(final, prob)
    rho = np.asarray(final["rho"])
    h = np.asarray(final["h"])
    ex_R = sedov(np.array([0.0]), prob.t, prob.E0, prob.rho0, prob.gamma, prob.dim)["R_shock"]
    R = float(ex_R)
    r_max = min(1.5 * R, 0.5)
    edges = np.arange(0.0, r_max + bin_width, bin_width)
    centres, means = binned_mean(r, rho, edges)
    k = int(np.nanargmax(means))
    r_peak = float(centres[k])
    if 0 < k < means.size - 1 and np.all(np.isfinite(means[k - 1:k + 2])):
        # Vertex of the parabola through the peak bin and its neighbours.
        y0, y1, y2 = means[k - 1], means[k], means[k + 1]
        curv = y0 - 2.0 * y1 + y2
        if curv < 0:
            r_peak += 0.5 * bin_width * (y0 - y2) / curv
    # The smoothing length the shock runs into: that of the ambient gas just outside R
    # (inside, h shrinks with the compression, 1D: by 4x at the jump).
    outside = (r > R + 2.0 * bin_width) & (r < R + 2.0 * bin_width + 5.0 * prob.spacing)
    h_peak = float(np.median(h[outside])) if outside.any() else float(np.median(h))
    inside = centres < 1.25 * R
    exact = sedov(centres[inside], prob.t, prob.E0, prob.rho0, prob.gamma, prob.dim)["rho"]
    ok = np.isfinite(means[inside])
    l1 = float(np.mean(np.abs(means[inside][ok] - exact[ok])))
    return {
        "r_peak": r_peak,
        "R_exact": R,
        "h_peak": h_peak,
        "peak_offset_h": abs(r_peak - R) / h_peak,
        "peak_offset_rel": abs(r_peak - R) / R,
        "peak_rho": float(means[k]),
        "bin_width": bin_width,
        "l1_rho": l1,
    }


def gates(m: dict, thresholds: dict) -> list[Gate]:
    """Gate rows from Sedov measurements.

    Parameters
    ----------
    m : dict
        Output of `measure`.
    thresholds : dict
        Gate name -> threshold (``validation/thresholds.toml``).

    Returns
    -------
    list of Gate
    """
    return [
        Gate("peak_offset_h", m["peak_offset_h"], thresholds["peak_offset_h"], unit="h",
             description="|radius of peak binned rho - R(t)| in ambient smoothing lengths"),
        Gate("peak_offset_rel", m["peak_offset_rel"], thresholds["peak_offset_rel"],
             description="|radius of peak binned rho - R(t)| / R(t)"),
        Gate("peak_rho_min", m["peak_rho"], thresholds["peak_rho_min"], op=">=",
             description="peak binned density, lower edge of the smoothing band"),
        Gate("peak_rho_max", m["peak_rho"], thresholds["peak_rho_max"],
             description="peak binned density, at most the jump (γ+1)/(γ−1) ρ0"),
        Gate("l1_rho", m["l1_rho"], thresholds["l1_rho"],
             description="L1 of binned rho against the similarity solution, r < 1.25 R"),
    ]


def plot(final: dict, prob: SedovProblem, path, title: str = "") -> None:
    """Radial density, velocity and pressure against the similarity solution (PNG).

    Parameters
    ----------
    final : dict of ndarray
        Particle fields.
    prob : SedovProblem
        The problem.
    path : str or Path
        Output PNG, written atomically.
    title : str
        Figure title.
    """
    r = radii(final, prob)
    dx = np.asarray(final["x"])[:, : prob.dim] - np.asarray(prob.centre)[: prob.dim]
    with np.errstate(invalid="ignore", divide="ignore"):
        v_r = np.where(r > 0, np.sum(np.asarray(final["v"])[:, : prob.dim] * dx, axis=1) / r, 0.0)
    R = float(sedov(np.array([0.0]), prob.t, prob.E0, prob.rho0, prob.gamma, prob.dim)["R_shock"])
    rs = np.linspace(0.0, min(1.6 * R, 0.5), 800)
    ex = sedov(rs, prob.t, prob.E0, prob.rho0, prob.gamma, prob.dim)
    edges = np.arange(0.0, rs[-1] + prob.bin_width, prob.bin_width)
    centres, means = binned_mean(r, final["rho"], edges)
    sel = r < rs[-1]
    fig = new_figure(figsize=(13, 3.8), layout="constrained")
    axes = fig.subplots(1, 3)
    axes[0].plot(r[sel], np.asarray(final["rho"])[sel], ".", ms=1.5, alpha=0.25, label="particles")
    axes[0].plot(centres, means, "C1-", lw=1.2, label=f"binned ({prob.bin_width:.3g})")
    axes[1].plot(r[sel], v_r[sel], ".", ms=1.5, alpha=0.25)
    axes[2].plot(r[sel], np.asarray(final["pressure"])[sel], ".", ms=1.5, alpha=0.25)
    for ax, key, label in zip(axes, ("rho", "v", "pressure"), ("ρ", "v_r", "P")):
        ax.plot(rs, ex[key], "k-", lw=1, label="exact")
        ax.set_xlabel("r")
        ax.set_ylabel(label)
    axes[0].legend(loc="upper left")
    fig.suptitle(title)
    save_figure(fig, path, dpi=110)
