"""Validation of a built-in case against its exact solution (``jaxsph validate``).

`validate_case` runs one case to its end time on one engine, measures it
(`sod`, `sedov`), evaluates every gate of ``validation/thresholds.toml`` plus the
conservation gates, and writes ``<dir>/<case>.ecsv`` (the gate table) and
``<dir>/<case>.png`` (profiles against the exact solution).
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

from jaxsph.cases import CASES
from jaxsph.compilation import release_compiled_programs
from jaxsph.oracle.state import PARAM_DEFAULTS
from jaxsph.validate import sedov as sedov_gates
from jaxsph.validate import sod as sod_gates
from jaxsph.validate.gates import Gate, load_thresholds
from jaxsph.validate.norms import convergence_order
from jaxsph.validate.results import provenance, write_ecsv, write_results_md
from jaxsph.validate.runs import exact_problem, measure, run_case

ALL_CASES = tuple(CASES)  # the case table of jaxsph.cases, in its order
ENGINES = ("jax", "c")


@dataclasses.dataclass
class CaseReport:
    """Everything `validate_case` measured for one case and engine."""

    case: str
    engine: str
    size: str
    n_particles: int
    n_steps: int
    wall: float
    gates: list
    measurements: dict
    conservation: dict
    files: list

    @property
    def passed(self) -> bool:
        """True when every gate passes."""
        return all(g.passed for g in self.gates)

    def write_files(self, outdir, final: dict, prob, t: float) -> None:
        """Write ``<case>.ecsv`` (the gates) and ``<case>.png`` into ``outdir``.

        The PNG draws the profiles of the state ``final`` at time ``t`` against the exact
        solution ``prob``.
        """
        out = Path(outdir)
        out.mkdir(parents=True, exist_ok=True)
        self.files.append(write_ecsv(self, out / f"{self.case}.ecsv"))
        png = out / f"{self.case}.png"
        title = (f"{self.case} at t = {t:.3g}, {self.engine} engine, N = {self.n_particles}: "
                 + ("all gates pass" if self.passed else "gates FAILED"))
        gates = sod_gates if isinstance(prob, sod_gates.SodProblem) else sedov_gates
        gates.plot(final, prob, png, title)
        self.files.append(png)

    def summary(self) -> str:
        """Return a human-readable table of the gates."""
        lines = [f"{self.case} ({self.engine} engine, {self.size}, N = {self.n_particles}, "
                 f"{self.n_steps} steps, {self.wall:.1f} s)"]
        for g in self.gates:
            mark = "pass" if g.passed else "FAIL"
            lines.append(f"  {mark}  {g.name:24s} {g.measured:11.4e} {g.op} {g.threshold:.4e}"
                         f"  {g.unit}")
        lines.append("PASSED" if self.passed else "FAILED: " + ", ".join(
            g.name for g in self.gates if not g.passed))
        return "\n".join(lines)


def conservation_gates(cons: dict, thresholds: dict) -> list[Gate]:
    """Return the mass, momentum and energy gates of `diagnostics.drift`'s changes."""
    return [
        Gate("mass_change", cons["mass_change"], thresholds["mass_change"],
             description="relative change of the total mass (exact)"),
        Gate("momentum_change", cons["momentum_change"], thresholds["momentum_change"],
             description="|change of total momentum| / sum m|v| (round-off)"),
        Gate("energy_drift", cons["energy_drift"], thresholds["energy_drift"],
             description="relative drift of sum (m v^2/2 + m u) over the run"),
    ]


def validate_case(case: str, engine: str = "jax", size: str = "ci", outdir="validation_out",
                  threads: int = 1, mode: str = "symmetric", progress: bool = True,
                  write: bool = True, **overrides) -> CaseReport:
    """Run one case to its end time and evaluate its gates.

    Parameters
    ----------
    case : str
        One of `ALL_CASES`.
    engine : {"jax", "c"}
        Which engine runs it.
    size : {"ci", "full"}
        Case size.
    outdir : str or Path
        Where ``<case>.ecsv`` and ``<case>.png`` go.
    threads : int
        C engine threads.
    mode : {"symmetric", "deterministic"}
        C engine interaction mode.
    progress : bool
        Show a progress bar.
    write : bool
        Write the ECSV and PNG files.
    **overrides
        Run parameters of the case (``integrator``, ``limiter``, ``cfl``, ...,
        ``jaxsph validate --set``); the gates are those of the run's integrator.

    Returns
    -------
    CaseReport
    """
    if case not in ALL_CASES:
        raise ValueError(f"unknown case {case!r}; choose one of {', '.join(ALL_CASES)}")
    if engine not in ENGINES:
        raise ValueError(f"engine is {engine!r}, must be 'jax' or 'c'")
    integrator = overrides.get("integrator", PARAM_DEFAULTS["integrator"])
    thresholds = load_thresholds(case, engine=engine, size=size, integrator=integrator)
    result, info = run_case(case, engine, size, threads, mode, progress, **overrides)
    final = result.state.to_numpy()
    prob = exact_problem(info, result.t)
    m = measure(final, prob)
    if info.kind == "sod":
        if info.dim == 1:
            # Convergence: the same case at half the resolution (cases.md: order >= 0.5).
            half, _ = run_case(case, engine, size, threads, mode, progress, n=info.n // 2,
                               **overrides)
            m_half = measure(half.state.to_numpy(), prob)
            m["l1_rho_half"] = m_half["l1_rho"]
            m["order_rho"] = convergence_order([info.n // 2, info.n],
                                               [m_half["l1_rho"], m["l1_rho"]])
        rows = sod_gates.gates(m, thresholds)
    else:
        rows = sedov_gates.gates(m, thresholds)
    rows += conservation_gates(result.conservation, thresholds)
    report = CaseReport(case, engine, size, int(final["m"].size), result.n_steps, result.wall,
                        rows, m, result.conservation, [])
    if write:
        report.write_files(outdir, final, prob, result.t)
    return report


def validate_all(outdir, size: str = "ci", progress: bool = True, results_md=None,
                 cases=ALL_CASES, engines=ENGINES, convergence: bool = True) -> bool:
    """Every case on every engine; optionally write the results table (Markdown).

    Parameters
    ----------
    outdir : str or Path
        Where per-case files go (``<outdir>/<engine>/<case>.{ecsv,png}``).
    size : {"ci", "full"}
        Case size.
    progress : bool
        Progress bars.
    results_md : str or Path, optional
        Write a Markdown results table there (``validation/RESULTS.md``).
    cases, engines : sequence of str
        Subsets to run.
    convergence : bool
        With ``results_md``: also run the convergence study
        (`jaxsph.validate.convergence`) of the cases among ``cases``.

    Returns
    -------
    bool
        True when every gate of every run passed.
    """
    reports = []
    for case in cases:
        for engine in engines:
            reports.append(validate_case(case, engine=engine, size=size,
                                         outdir=Path(outdir) / engine, progress=progress))
            print(reports[-1].summary(), flush=True)
            release_compiled_programs(force=True)   # no two cases share a program
    studies = []
    if results_md is not None and convergence:
        from jaxsph.validate import convergence as conv

        for case in (c for c in conv.STUDY if c in cases):
            studies.append(conv.run_study(case, progress=progress))
            s = studies[-1]
            print(f"convergence {case}: " + ", ".join(
                f"{k} order {p:.2f}" for k, p in s.orders.items()))
    if results_md is not None:
        write_results_md(reports, Path(results_md), Path(outdir), provenance(), studies)
    return all(r.passed for r in reports)
