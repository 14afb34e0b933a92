"""Validation of another code's snapshot against the exact solution (``validate --snapshot``).

The snapshot's case is recognised from its dimension, particle count and box
(`jaxsph.external.match.recognise`) or named; it must be at the case's end time. It is
judged by the case's gates for external codes: the ``[case.external]`` tables of
``validation/thresholds.toml``, calibrated from the spread of correct runs (this engine
in double precision and written in float32, with time bins and one global step, with the
oracle's and SWIFT's h tolerance) with the margin stated there. The round-off gates
(mass, momentum) allow for the snapshot's own precision (`ROUNDOFF_ULPS`). The one-run
convergence order of ``sod_1d`` needs a second resolution and is not measured.
"""

from __future__ import annotations

from jaxsph import diagnostics
from jaxsph.checks import InputError
from jaxsph.external.match import align, recognise
from jaxsph.external.precision import EPS
from jaxsph.validate import CaseReport, conservation_gates
from jaxsph.validate import sedov as sedov_gates
from jaxsph.validate import sod as sod_gates
from jaxsph.validate.gates import load_thresholds
from jaxsph.validate.runs import exact_problem, measure

#: Relative tolerance between the snapshot's Time and the case's end time.
TIME_RTOL = 1e-6
#: The mass and momentum gates of a snapshot add this many units of round-off of its
#: precision: a float32 file's masses and velocities are themselves rounded (measured
#: 1e-7 for a float64 run written in float32), and float32 arithmetic over a run adds
#: more, which no calibration run here measures.
ROUNDOFF_ULPS = 64
#: What the gates read from a snapshot.
GATE_FIELDS = ("x", "v", "m", "h", "u", "rho", "pressure")


def external_thresholds(case: str, size: str) -> dict:
    """Return the gates of a case for external codes (``[case.external]``, ``[full_external]``).

    The external tables hold the spread of every integrator, so the global step's base
    table is their starting point (no ``[case.bins]`` override applies on top).
    """
    return load_thresholds(case, engine="external", size=size, integrator="global")


def snapshot_gates(fields: dict, ics, info, size: str, t: float, precision: str):
    """Gate rows of an end state (fields in the ICs' order) against the exact solution.

    Returns
    -------
    rows : list of Gate
    measurements : dict
    conservation : dict
    prob
        The exact problem.
    """
    thresholds = external_thresholds(info.name, size)
    prob = exact_problem(info, t)
    m = measure(fields, prob)
    rows = (sod_gates if info.kind == "sod" else sedov_gates).gates(m, thresholds)
    start = diagnostics.totals(ics.to_numpy())
    cons = diagnostics.drift(start, diagnostics.totals(fields))
    floor = ROUNDOFF_ULPS * EPS[precision]
    rows += conservation_gates(cons, {
        "mass_change": max(thresholds["mass_change"], floor),
        "momentum_change": max(thresholds["momentum_change"], floor),
        "energy_drift": thresholds["energy_drift"]})
    return rows, m, cons, prob


def validate_snapshot(path, case: str | None = None, outdir="validation_out",
                      write: bool = True):
    """Gate one snapshot of any code against its case's exact solution.

    Parameters
    ----------
    path : str or Path
        A SWIFT-format snapshot (float32 or float64; units from ``/Units``).
    case : str, optional
        The case; recognised from the file when omitted.
    outdir : str or Path
        Where ``<case>.ecsv`` and ``<case>.png`` go.
    write : bool
        Write them.

    Returns
    -------
    jaxsph.validate.CaseReport
    """
    from jaxsph.hdf5.external import read_external

    where = f"snapshot {path}"
    raw = read_external(path)
    size, units, ics, params, info = recognise(raw.dim, raw.n, raw.box * raw.units.length,
                                               case, where=where)
    snap = read_external(path, units=info.units, gamma=float(params.gamma),
                         eta=float(params.eta))
    missing = [f for f in GATE_FIELDS if f not in snap.fields]
    if missing:
        from jaxsph.hdf5.external import EXTERNAL_FIELDS

        names = ", ".join(f"{f} (/PartType0/{EXTERNAL_FIELDS[f][0][0]})" for f in missing)
        raise InputError(f"{where} lacks {names}: the gates need positions, velocities, "
                         "masses, densities and internal energies or pressures",
                         field=missing[0])
    if abs(snap.time - info.t_end) > TIME_RTOL * info.t_end:
        raise InputError(f"{where} is at t = {snap.time:.9g}; the gates of {info.name} are for "
                         f"its end time t = {info.t_end:.9g}", field="t")
    fields = align(ics.id, snap.fields, where=where)
    rows, m, cons, prob = snapshot_gates(fields, ics, info, size, snap.time, snap.precision)
    engine = f"external ({snap.code or 'unknown code'}, {snap.precision})"
    report = CaseReport(info.name, engine, size, snap.n, 0, 0.0, rows, m, cons, [])
    if write:
        report.write_files(outdir, fields, prob, snap.time)
    return report

