"""Field-by-field comparison of two particle states (``equations.md`` §6).

Both engines report particles in input order, so particle k of one state is
particle k of the other. A field agrees when, for every particle,
``|a - b| <= rtol * max(|a|, |b|, scale)`` with ``scale`` the field's RMS over
the reference state; positions are compared through the minimum image.
"""

from __future__ import annotations

import dataclasses

import numpy as np

#: Fields compared after every step (equations.md §6), in report order.
COMPARED_FIELDS = ("x", "v", "u", "h", "rho", "pressure", "a_hydro", "u_dt", "h_dt", "v_sig",
                   "dt")
#: With time bins also the full values and the bins (compared exactly: any difference in
#: a bin is a different active set).
COMPARED_FIELDS_BINS = COMPARED_FIELDS + ("v_full", "u_full", "time_bin")
#: The lockstep tolerance (equations.md §6).
RTOL_LOCKSTEP = 1e-10
#: Free-run divergence that is reported as "the first step beyond" (equations.md §6).
RTOL_FREE = 1e-8


@dataclasses.dataclass(frozen=True)
class FieldDiff:
    """Worst disagreement of one field.

    Attributes
    ----------
    field : str
        Field name.
    max_rel : float
        Largest ``|a - b| / max(|a|, |b|, scale)``.
    max_abs : float
        Largest ``|a - b|``.
    index : int
        Particle index (input order) of ``max_rel`` (-1 for a scalar).
    id : int
        Its particle id.
    a, b : float
        The two values there (the worst component of a vector field).
    """

    field: str
    max_rel: float
    max_abs: float
    index: int
    id: int
    a: float
    b: float

    def as_dict(self) -> dict:
        """JSON-ready dict."""
        return dataclasses.asdict(self)


def field_diff(name, a, b, ids=None, box=None, dim=3) -> FieldDiff:
    """Compare one field of two states.

    Parameters
    ----------
    name : str
        Field name (``x`` is compared through the periodic minimum image).
    a, b : array_like
        Reference (oracle) and tested values, shape ``()``, ``(N,)`` or ``(N, 3)``.
    ids : array_like of int, shape (N,), optional
        Particle ids for the report.
    box : array_like, shape (3,), optional
        Periodic box (needed for ``x``).
    dim : int
        Active axes (for ``x``).

    Returns
    -------
    FieldDiff
    """
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    if a.shape != b.shape:
        raise ValueError(f"field {name}: shapes differ, {a.shape} vs {b.shape}")
    if a.ndim == 0:
        d = abs(float(a) - float(b))
        both_inf = np.isinf(a) and np.isinf(b) and a == b
        denom = max(abs(float(a)), abs(float(b)), np.finfo(float).tiny)
        rel = 0.0 if both_inf else d / denom
        return FieldDiff(name, rel, 0.0 if both_inf else d, -1, -1, float(a), float(b))
    diff = a - b
    if name == "x" and box is not None:
        L = np.asarray(box, dtype=float)[: a.shape[1]]
        diff = diff - L * np.round(diff / L)
    scale = float(np.sqrt(np.mean(a * a)))
    denom = np.maximum(np.maximum(np.abs(a), np.abs(b)), scale)
    with np.errstate(invalid="ignore", divide="ignore"):
        rel = np.where(denom > 0, np.abs(diff) / denom, np.abs(diff))
    rel = np.where(np.isnan(rel), np.inf, rel)
    flat = int(np.argmax(rel))
    idx = np.unravel_index(flat, rel.shape)
    k = int(idx[0])
    pid = int(ids[k]) if ids is not None else k
    return FieldDiff(name, float(rel[idx]), float(np.nanmax(np.abs(diff))), k, pid,
                     float(a[idx]), float(b[idx]))


def compare_states(ref: dict, test: dict, fields=COMPARED_FIELDS, box=None, dim=3) -> dict:
    """Compare every listed field of two numpy field dicts.

    Parameters
    ----------
    ref, test : dict of ndarray
        Field dicts (``State.to_numpy()``) of the reference and the tested engine.
    fields : sequence of str
        Fields to compare.
    box : array_like, shape (3,), optional
        Periodic box.
    dim : int
        Active axes.

    Returns
    -------
    dict
        Field name -> `FieldDiff`.
    """
    ids = ref.get("id")
    return {f: field_diff(f, ref[f], test[f], ids=ids, box=box, dim=dim) for f in fields}
