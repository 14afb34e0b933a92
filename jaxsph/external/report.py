"""The report of an external engine's cross-check (one step or a free run)."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

from jaxsph.files import write_text


@dataclasses.dataclass(frozen=True)
class FieldCheck:
    """One field of one check: the worst particle, and whether it is within tolerance.

    Attributes
    ----------
    check : str
        ``one_step`` (against the oracle's identical step), ``density loop``, ``h solve``,
        ``force loop`` (the oracle at the engine's own state) or ``free`` (relative L1).
    field : str
        Suite field name.
    phase : str
        Where in the step the field is produced (``drift``, ``density``, ``force``,
        ``kick``), or the check's loop.
    value : float
        Largest relative difference (``free``: relative L1 distance).
    tolerance : float
        The precision model's tolerance.
    particle_id : int
        The particle of ``value`` (-1 for an L1 norm).
    engine, oracle : float
        The two values there (NaN for an L1 norm).
    """

    check: str
    field: str
    phase: str
    value: float
    tolerance: float
    particle_id: int = -1
    engine: float = float("nan")
    oracle: float = float("nan")

    @property
    def passed(self) -> bool:
        """Within tolerance (a NaN fails)."""
        return bool(self.value <= self.tolerance)

    def as_dict(self) -> dict:
        """JSON-ready dict."""
        return {**dataclasses.asdict(self), "passed": self.passed}


@dataclasses.dataclass
class ExternalReport:
    """What `onestep.run` or `freerun.run` found.

    Attributes
    ----------
    kind : {"one_step", "free"}
        The depth of the check.
    label : str
        The case (or IC file) and size.
    command : str
        The engine command as run.
    model : str
        The precision model's description.
    n_particles : int
        Particles compared.
    t_end : float
        The time compared at.
    dt : float or None
        The one step's size.
    engine_wall : float
        The engine's wall time, s.
    rows : list of FieldCheck
        Every comparison, in step order.
    skipped : list of str
        What could not be compared and why (a field the snapshot lacks).
    gates : list of jaxsph.validate.gates.Gate
        The free run's gates against the exact solution.
    snapshot : str
        The engine's snapshot that was compared.
    """

    kind: str
    label: str
    command: str
    model: str
    n_particles: int
    t_end: float
    dt: float | None
    engine_wall: float
    rows: list = dataclasses.field(default_factory=list)
    skipped: list = dataclasses.field(default_factory=list)
    gates: list = dataclasses.field(default_factory=list)
    snapshot: str = ""

    @property
    def first_failure(self) -> FieldCheck | None:
        """The first failing row of the comparison with the oracle, in step order."""
        return next((r for r in self.rows if r.check in ("one_step", "free") and not r.passed),
                    None)

    @property
    def loop_failures(self) -> list:
        """The localisation rows that fail (the loops at the engine's own state)."""
        return [r for r in self.rows if r.check not in ("one_step", "free") and not r.passed]

    @property
    def passed(self) -> bool:
        """Every row and every gate passes."""
        return all(r.passed for r in self.rows) and all(g.passed for g in self.gates)

    def summary(self) -> str:
        """Return the report as text: a table of every row, the verdict, the localisation."""
        head = (f"crosscheck --engine-cmd ({'one step' if self.kind == 'one_step' else 'free run'}"
                f", {self.label}, N = {self.n_particles}, t = {self.t_end:.6g}"
                + (f", dt = {self.dt:.6g}" if self.dt is not None else "") + f"; engine "
                f"{self.engine_wall:.1f} s)")
        lines = [head, f"  {self.model}", f"  snapshot {self.snapshot}",
                 f"  {'check':13s} {'phase':8s} {'field':9s} {'worst':>10s} {'tolerance':>10s}"
                 f"  particle  engine / oracle"]
        for r in self.rows:
            mark = "pass" if r.passed else "FAIL"
            where = ("" if r.particle_id < 0 else
                     f"{r.particle_id:8d}  {r.engine:.9g} / {r.oracle:.9g}")
            lines.append(f"  {r.check:13s} {r.phase:8s} {r.field:9s} {r.value:10.3e} "
                         f"{r.tolerance:10.3e}  {mark} {where}")
        for g in self.gates:
            mark = "pass" if g.passed else "FAIL"
            lines.append(f"  gate {g.name:24s} {g.measured:11.4e} {g.op} {g.threshold:.4e}  {mark}")
        for s in self.skipped:
            lines.append(f"  not compared: {s}")
        lines.append(self.verdict())
        return "\n".join(lines)

    def verdict(self) -> str:
        """One line (two with a localisation): PASSED, or what differs first and where."""
        if self.passed:
            return "PASSED: the engine agrees with the oracle within the precision model" + (
                " and passes every gate" if self.gates else "")
        first = self.first_failure
        out = []
        if first is not None and self.kind == "free":
            out.append(f"FAILED: the end state differs from the oracle's run; field "
                       f"{first.field} first: relative L1 distance {first.value:.3e} > "
                       f"{first.tolerance:.3e}")
        elif first is not None:
            out.append(f"FAILED: field {first.field} ({first.phase}) differs first, particle "
                       f"{first.particle_id}: engine {first.engine:.9g}, oracle "
                       f"{first.oracle:.9g}, relative difference {first.value:.3e} > "
                       f"{first.tolerance:.3e}")
        loops = self.loop_failures
        if loops:
            r = loops[0]
            out.append(f"  localised to the {r.check}: {r.field} of particle {r.particle_id} "
                       f"recomputed by the oracle at the engine's own state is {r.oracle:.9g}, "
                       f"the engine has {r.engine:.9g} (relative {r.value:.3e} > "
                       f"{r.tolerance:.3e})")
        elif first is not None and any(r.check not in ("one_step", "free") for r in self.rows):
            out.append("  the density and force loops agree at the engine's own state: look at "
                       "the h solve, the drift, the kicks or the time step")
        bad = [g.name for g in self.gates if not g.passed]
        if bad:
            out.append(("FAILED: " if not out else "  ") + "gates " + ", ".join(bad))
        return "\n".join(out)

    def as_dict(self) -> dict:
        """JSON-ready dict."""
        return {"kind": self.kind, "label": self.label, "command": self.command,
                "model": self.model, "n_particles": self.n_particles, "t_end": self.t_end,
                "dt": self.dt, "engine_wall_s": self.engine_wall, "snapshot": self.snapshot,
                "passed": self.passed, "verdict": self.verdict(),
                "rows": [r.as_dict() for r in self.rows], "skipped": list(self.skipped),
                "gates": [{**dataclasses.asdict(g), "passed": g.passed} for g in self.gates]}

    def write_json(self, path) -> Path:
        """Write the report as JSON, atomically."""
        return write_text(path, json.dumps(self.as_dict(), indent=1, default=float))
