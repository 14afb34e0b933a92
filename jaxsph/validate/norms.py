"""Error norms and convergence orders used by every validation gate.

One module, so that each gate computes its error the same way (Athena++'s
``l1_norm``/``l1_diff``), and so that the norms themselves are unit-tested.
"""

from __future__ import annotations

import numpy as np


def l1_norm(measured, exact) -> float:
    """Mean absolute difference per particle.

    Parameters
    ----------
    measured, exact : array_like, shape (N,)
        Particle values and the exact solution at the particles.

    Returns
    -------
    float
        ``mean(|measured - exact|)``; NaN input raises.
    """
    a = np.asarray(measured, dtype=float)
    b = np.asarray(exact, dtype=float)
    if a.shape != b.shape:
        raise ValueError(f"shapes differ: {a.shape} vs {b.shape}")
    if a.size == 0:
        raise ValueError("no particles in the comparison window")
    d = np.abs(a - b)
    if not np.all(np.isfinite(d)):
        raise ValueError("non-finite values in an L1 comparison")
    return float(np.mean(d))


def convergence_order(resolutions, errors) -> float:
    """Least-squares order p of ``error ∝ resolution^-p``.

    Parameters
    ----------
    resolutions : array_like, shape (K,)
        Particles per unit length (or any linear resolution), K >= 2.
    errors : array_like, shape (K,)
        The error norm at each resolution.

    Returns
    -------
    float
        The fitted order (positive when the error falls with resolution).
    """
    n = np.log(np.asarray(resolutions, dtype=float))
    e = np.log(np.asarray(errors, dtype=float))
    if n.size < 2:
        raise ValueError("need at least two resolutions for an order")
    slope = np.polyfit(n, e, 1)[0]
    return float(-slope)


def crossing(x, y, level, *, rising: bool | None = None) -> float:
    """Position where a sampled profile crosses ``level`` (linear interpolation).

    Parameters
    ----------
    x, y : array_like, shape (N,)
        Profile samples, sorted by ``x``.
    level : float
        The value whose crossing is sought.
    rising : bool, optional
        Only crossings where y increases (True) or decreases (False) with x.

    Returns
    -------
    float
        The crossing with the largest |dy| among those found; NaN if none.
    """
    x = np.asarray(x, dtype=float)
    y = np.asarray(y, dtype=float) - level
    s = np.sign(y)
    idx = np.nonzero(s[:-1] * s[1:] < 0)[0]
    if rising is not None:
        idx = idx[(y[idx + 1] > y[idx]) == rising]
    if idx.size == 0:
        return float("nan")
    k = idx[np.argmax(np.abs(y[idx + 1] - y[idx]))]
    t = y[k] / (y[k] - y[k + 1])
    return float(x[k] + t * (x[k + 1] - x[k]))


def binned_mean(x, y, edges):
    """Mean of ``y`` in bins of ``x``.

    Parameters
    ----------
    x, y : array_like, shape (N,)
        Samples.
    edges : array_like, shape (B + 1,)
        Bin edges.

    Returns
    -------
    centres, means : ndarray, shape (B,)
        Bin centres and means (NaN for empty bins).
    """
    x = np.asarray(x, dtype=float)
    y = np.asarray(y, dtype=float)
    edges = np.asarray(edges, dtype=float)
    idx = np.digitize(x, edges) - 1
    nb = edges.size - 1
    ok = (idx >= 0) & (idx < nb)
    sums = np.bincount(idx[ok], weights=y[ok], minlength=nb)
    counts = np.bincount(idx[ok], minlength=nb)
    with np.errstate(invalid="ignore", divide="ignore"):
        means = np.where(counts > 0, sums / np.maximum(counts, 1), np.nan)
    return 0.5 * (edges[1:] + edges[:-1]), means
