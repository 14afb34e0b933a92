"""A free run of an external engine to the end time, against the oracle's run (``--free``).

Both run from the same ICs to the same end time, each with its own steps: the engine
with its own integrator, the oracle with the integrator named (time bins by default, as
SWIFT; ``global`` for a code with one step for all). At the end time every particle is
synchronised, so the velocities compare without any extrapolation. The end states are
compared in relative L1 distance per field (`COMPARED`) with the precision model's
``free`` tolerances, and the engine's state is gated against the exact solution like
``validate --snapshot``.
"""

from __future__ import annotations

import tempfile

import numpy as np

from jaxsph.checks import InputError
from jaxsph.external.command import DEFAULT_TIMEOUT
from jaxsph.external.launch import launch
from jaxsph.external.precision import PrecisionModel
from jaxsph.external.report import ExternalReport, FieldCheck

#: The fields of the end states compared in relative L1 distance.
COMPARED = ("rho", "pressure", "u", "v", "h", "x")


def relative_l1(ref, test, box=None) -> float:
    """Return ``sum |test - ref| / sum |ref|``.

    Vectors count by their Euclidean norm; x goes through the minimum image and is
    relative to the box.
    """
    ref = np.asarray(ref, dtype=float)
    diff = np.asarray(test, dtype=float) - ref
    if box is not None:
        L = np.asarray(box, dtype=float)[: ref.shape[1]]
        diff = diff - L * np.round(diff / L)
        return float(np.sum(np.linalg.norm(diff, axis=1)) / (ref.shape[0] * np.max(L)))
    if ref.ndim == 2:
        return float(np.sum(np.linalg.norm(diff, axis=1)) /
                     max(np.sum(np.linalg.norm(ref, axis=1)), np.finfo(float).tiny))
    return float(np.sum(np.abs(diff)) / max(np.sum(np.abs(ref)), np.finfo(float).tiny))


def run(state, params, info, units, template: str, *, t_end: float | None = None,
        integrator: str = "bins", model: PrecisionModel = PrecisionModel(), threads: int = 1,
        timeout: float = DEFAULT_TIMEOUT, workdir=None, ics_file=None, label: str = "",
        reference_engine: str = "jax", progress: bool = False) -> ExternalReport:
    """Run the engine and the oracle to the end time and compare the end states.

    Parameters
    ----------
    state, params, info, units, template
        As `jaxsph.external.onestep.run`.
    t_end : float, optional
        End time (default the case's).
    integrator : {"bins", "global"}
        The oracle's integrator: the engine's kind of time stepping.
    reference_engine : {"jax", "c"}
        Which of the suite's engines gives the reference run (the oracle by default; the
        C engine agrees with it to 1e-8 over a run and is faster on large cases).

    Returns
    -------
    ExternalReport
    """
    from jaxsph import io, simulate

    if t_end is None:
        if info is None:
            raise InputError("a free run of an IC file needs --t-end", field="t_end")
        t_end = info.t_end
    p = params.replace(integrator=integrator).check()
    with tempfile.TemporaryDirectory(prefix="jaxsph-engine-") as tmp:
        run_ = launch(template, state, p, info, units, t_end=float(t_end), dt=None,
                      workdir=workdir or tmp, threads=threads, timeout=timeout,
                      ics_file=ics_file, h_tolerance=model.h_tolerance)
    ref = simulate.run(state, p, engine=reference_engine, t_end=float(t_end), threads=threads,
                       snapshots=0, progress=progress, time_end=float(t_end),
                       desc=f"{label} [{reference_engine}]").state.to_numpy()
    ref["v"] = io.snapshot_velocities(ref, integrator)   # the velocity at t_end, as written
    report = ExternalReport("free", label, run_.command, model.describe(), state.n,
                            float(t_end), None, run_.wall, snapshot=str(run_.snapshot.path))
    got = run_.fields
    for name in COMPARED:
        if name not in got or name in run_.snapshot.derived and name == "h":
            report.skipped.append(f"{name}: the snapshot has no such dataset")
            continue
        box = params.box if name == "x" else None
        report.rows.append(FieldCheck("free", name, "end", relative_l1(ref[name], got[name], box),
                                      model.tolerance("free", name)))
    if info is not None:
        from jaxsph.validate.snapshot import GATE_FIELDS, snapshot_gates

        missing = [f for f in GATE_FIELDS if f not in got]
        if missing:
            report.skipped.append(f"gates: the snapshot lacks {', '.join(missing)}")
        else:
            rows, _, _, _ = snapshot_gates(got, state, info, info.size, float(t_end),
                                           run_.snapshot.precision)
            report.gates = rows
    return report
