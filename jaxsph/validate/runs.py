"""One validation run: a built-in case to its end time, and the exact problem it is judged by.

Shared by `jaxsph.validate.validate_case` and the convergence study, so that
both run and measure a case the same way.
"""

from __future__ import annotations

from jaxsph.validate import sedov as sedov_gates
from jaxsph.validate import sod as sod_gates


def run_case(case: str, engine: str, size: str, threads: int, mode: str, progress: bool,
             **overrides):
    """Run a built-in case to its end time, writing no snapshots.

    Parameters
    ----------
    case : str
        Built-in case name.
    engine : {"jax", "c"}
        Which engine runs it.
    size : {"ci", "full"}
        Case size.
    threads : int
        C engine threads.
    mode : {"symmetric", "deterministic"}
        C engine interaction mode.
    progress : bool
        Show a progress bar.
    **overrides
        Case parameters (``n``, ...) passed to ``cases.build_ics``.

    Returns
    -------
    result : simulate.RunResult
        The run (final state, time, steps, wall time, conservation).
    info : CaseInfo
        The case's description, with its reference solution's parameters.
    """
    from jaxsph import cases, simulate

    state, params, info = cases.build_ics(case, size=size, **overrides)
    result = simulate.run(state, params, engine=engine, t_end=info.t_end, threads=threads,
                          mode=mode, snapshots=0, progress=progress,
                          desc=f"{case} [{engine}]")
    return result, info


def exact_problem(info, t: float):
    """Return the exact problem of a case at time ``t``: a `SodProblem` or a `SedovProblem`."""
    ref = info.reference
    if info.kind == "sod":
        return sod_gates.SodProblem(tuple(ref["left"]), tuple(ref["right"]),
                                    float(ref["gamma"]), float(ref["x0"]), float(t))
    spacing = float(info.box[0]) / info.n
    return sedov_gates.SedovProblem(float(ref["E0"]), float(ref["rho0"]), float(ref["gamma"]),
                                    int(info.dim), tuple(ref["centre"]), float(t), spacing)


def measure(final: dict, prob) -> dict:
    """Measure a final state against its exact problem (`sod.measure` or `sedov.measure`)."""
    gates = sod_gates if isinstance(prob, sod_gates.SodProblem) else sedov_gates
    return gates.measure(final, prob)
