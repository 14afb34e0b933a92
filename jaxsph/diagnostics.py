"""Conserved totals of a particle set: mass, momentum, energy.

Used by the run driver, the validation gates and the conservation tests, so
that "energy" means the same sum everywhere: Σ (½ m v² + m u).
"""

from __future__ import annotations

import numpy as np


def totals(fields: dict) -> dict:
    """Total mass, momentum (3,), kinetic, internal and total energy.

    Parameters
    ----------
    fields : dict of array_like
        At least ``m`` (N,), ``v`` (N, 3), ``u`` (N,).

    Returns
    -------
    dict
        ``mass``, ``momentum`` (3,), ``momentum_abs`` (Σ m|v|), ``kinetic``,
        ``internal``, ``energy``.
    """
    m = np.asarray(fields["m"], dtype=float)
    v = np.asarray(fields["v"], dtype=float)
    u = np.asarray(fields["u"], dtype=float)
    speed2 = np.sum(v * v, axis=1)
    kinetic = float(np.sum(0.5 * m * speed2))
    internal = float(np.sum(m * u))
    return {
        "mass": float(np.sum(m)),
        "momentum": np.sum(m[:, None] * v, axis=0),
        "momentum_abs": float(np.sum(m * np.sqrt(speed2))),
        "kinetic": kinetic,
        "internal": internal,
        "energy": kinetic + internal,
    }


def drift(start: dict, end: dict) -> dict:
    """Return the changes of the conserved totals between two `totals` results.

    Parameters
    ----------
    start, end : dict
        Outputs of `totals`.

    Returns
    -------
    dict
        ``mass_change`` (relative), ``momentum_change`` (|Δp| / max(Σ m|v|)),
        ``energy_drift`` (relative change of the total energy).
    """
    p_scale = max(start["momentum_abs"], end["momentum_abs"], np.finfo(float).tiny)
    return {
        "mass_change": abs(end["mass"] - start["mass"]) / start["mass"],
        "momentum_change": float(np.linalg.norm(end["momentum"] - start["momentum"]) / p_scale),
        "energy_drift": abs(end["energy"] - start["energy"]) / abs(start["energy"]),
    }
