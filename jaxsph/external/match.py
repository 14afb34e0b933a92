"""Which built-in case a snapshot is (`recognise`), and particles matched by id (`align`).

A snapshot of another code carries no case name: SWIFT copies nothing of the ICs'
header. The case is the one whose ICs have the snapshot's dimension, particle count and
box (compared in cgs, so any unit system of the file matches), at either size and, for
``sedov_3d``, in either unit system.
"""

from __future__ import annotations

import numpy as np

from jaxsph.checks import InputError

#: Relative tolerance of the box comparison (a code may write its box in float32).
BOX_RTOL = 1e-6
#: Unit systems a case can be written in (``jaxsph ics --units``).
CASE_UNITS = {"sedov_3d": (None, "ism")}


def _case_builds(name: str, dim: int, n: int):
    """``(size, units, state, params, info)`` of every variant of ``name`` with N = ``n``."""
    from jaxsph.cases import CASES, build_ics

    case = CASES[name]
    if case.dim != dim:
        return
    done = set()
    for size, res in case.sizes.items():
        if case.n_particles(res) != n or res in done:   # sizes with one n appear once
            continue
        done.add(res)
        for units in CASE_UNITS.get(name, (None,)):
            state, params, info = build_ics(name, size=size, units=units)
            yield size, units, state, params, info


def recognise(dim: int, n: int, box_cgs, case: str | None = None, where: str = "the snapshot"):
    """Identify the built-in case of a file from its dimension, count and box.

    Parameters
    ----------
    dim, n : int
        ``/Header Dimension`` and the gas particle count.
    box_cgs : array_like, shape (3,)
        The box in cm.
    case : str, optional
        The case named on the command line (checked against the file).
    where : str
        The file, for messages.

    Returns
    -------
    size, units, state, params, info
        The matching variant, as `jaxsph.cases.build_ics` gives it.

    Raises
    ------
    InputError
        No case matches (or the named one does not), naming what differs; more than one
        matches without ``case``.
    """
    from jaxsph.cases import CASES

    box_cgs = np.asarray(box_cgs, dtype=float)
    names = [case] if case is not None else list(CASES)
    if case is not None and case not in CASES:
        raise InputError(f"unknown case {case!r}; choose one of {', '.join(CASES)}", field="case")
    found, seen = [], []
    for name in names:
        for size, units, state, params, info in _case_builds(name, dim, n):
            cbox = np.asarray(info.box, dtype=float) * info.units.length
            seen.append(f"{name} {size}{' ' + units if units else ''} box {cbox.tolist()} cm")
            if np.allclose(box_cgs[:dim], cbox[:dim], rtol=BOX_RTOL, atol=0.0):
                found.append((size, units, state, params, info))
    if len(found) == 1:
        return found[0]
    if not found:
        if case is not None:
            c = CASES[case]
            sizes = {s: c.n_particles(r) for s, r in c.sizes.items()}
            if c.dim != dim:
                why = f"it is {dim}D, {case} is {c.dim}D"
            elif n not in sizes.values():
                why = (f"it has {n} particles, {case} has "
                       + " or ".join(f"{k} ({s})" for s, k in sizes.items()))
            else:
                why = f"its box is {box_cgs.tolist()} cm, expected {'; '.join(seen)}"
            raise InputError(f"{where} is not the case {case}: {why}", field="case")
        raise InputError(f"{where} ({dim}D, {n} particles, box {box_cgs.tolist()} cm) matches "
                         "no built-in case at either size (`jaxsph cases`); name it with --case",
                         field="case")
    raise InputError(f"{where} matches more than one case variant ({'; '.join(seen)}): name it "
                     "with --case", field="case")


def align(ref_ids, fields: dict, where: str = "the snapshot") -> dict:
    """Reorder ``fields`` (with ``id``) so that particle k has id ``ref_ids[k]``.

    Raises
    ------
    InputError
        Different counts, or an id of one side that the other lacks (naming it).
    """
    ref_ids = np.asarray(ref_ids, dtype=np.int64)
    ids = np.asarray(fields["id"], dtype=np.int64)
    if ids.size != ref_ids.size:
        raise InputError(f"{where} has {ids.size} particles, the initial conditions "
                         f"{ref_ids.size}", field="id")
    order = np.argsort(ids, kind="stable")
    pos = np.searchsorted(ids[order], ref_ids)
    pos = np.minimum(pos, ids.size - 1)
    idx = order[pos]
    missing = ids[idx] != ref_ids
    if missing.any():
        lost = int(ref_ids[np.flatnonzero(missing)[0]])
        extra = np.setdiff1d(ids, ref_ids)
        raise InputError(f"{where}: particle {lost} of the initial conditions is missing"
                         + (f" (and id {int(extra[0])} is not in the ICs)" if extra.size else "")
                         + "; particles are matched by ParticleIDs", field="id",
                         particle_id=lost)
    return {k: np.asarray(v)[idx] for k, v in fields.items()}
