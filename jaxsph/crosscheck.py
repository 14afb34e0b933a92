"""Step-by-step cross-check of the C engine against the JAX oracle (``jaxsph crosscheck``).

Lockstep (default): before every step the C engine is given the oracle's state;
both take one step of the same size; every field of ``equations.md`` §6 is
compared with ``|a - b| <= rtol * max(|a|, |b|, RMS)``. On the first failing
step the disagreement is localised: the step is re-run phase by phase (drift,
density + h solve, force, kick, time step), each C phase starting from the
oracle's input to that phase, and the first phase whose output differs is named
with the particle, its neighbours and the two values.

Free run (``--free``): two independent trajectories from the same start, each
engine with its own time step; per step the divergence of every field, and the
first step, particle and field beyond ``RTOL_FREE``.
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np

from jaxsph.compare import (
    COMPARED_FIELDS,
    COMPARED_FIELDS_BINS,
    RTOL_FREE,
    RTOL_LOCKSTEP,
    compare_states,
)
from jaxsph.files import write_text

#: What each phase of a step with time bins produces (``docs/timebins.md`` §4), in order.
BIN_PHASE_FIELDS = {
    "drift": ("x", "v", "u", "h", "rho", "pressure", "soundspeed"),
    "density": ("h", "rho", "rho_dh", "wcount", "wcount_dh", "div_v", "rot_v", "pressure",
                "soundspeed", "f_gradh", "balsara"),
    "force": ("a_hydro", "u_dt", "h_dt", "v_sig"),
    "kick2": ("v", "u", "v_full", "u_full", "pressure", "soundspeed", "v_sig"),
    "timestep": ("time_bin", "v_full", "u_full", "dt"),
}

#: What each phase produces, for the phase-by-phase localisation.
PHASE_FIELDS = {
    "drift": ("x", "v", "u", "v_full", "u_full", "h", "rho"),
    "density": ("h", "rho", "rho_dh", "wcount", "wcount_dh", "div_v", "rot_v", "pressure",
                "soundspeed", "f_gradh", "balsara"),
    "force": ("a_hydro", "u_dt", "h_dt", "v_sig"),
    "kick2": ("v", "u", "pressure", "soundspeed", "v_sig"),
    "timestep": ("dt",),
}


@dataclasses.dataclass
class StepRecord:
    """Comparison of one step: field -> FieldDiff, and whether it passed."""

    step: int
    t: float
    dt: float
    diffs: dict
    passed: bool

    def as_dict(self) -> dict:
        """JSON-ready dict."""
        return {"step": self.step, "t": self.t, "dt": self.dt, "passed": self.passed,
                "fields": {k: d.as_dict() for k, d in self.diffs.items()}}


@dataclasses.dataclass
class CrosscheckReport:
    """The whole cross-check: per-step records and, on failure, the localisation."""

    mode: str
    rtol: float
    n_particles: int
    steps: list
    failure: dict | None = None
    first_divergence: dict | None = None
    final_l1_rho: float | None = None

    @property
    def passed(self) -> bool:
        """True when every compared step is within tolerance (lockstep) / ran (free)."""
        return self.failure is None

    def summary(self) -> str:
        """Per-step table of the worst relative difference per field, then the verdict."""
        short = ("x", "v", "u", "h", "rho", "pressure", "a_hydro", "u_dt", "h_dt", "v_sig", "dt")
        head = f"{'step':>4s} {'t':>10s} " + " ".join(f"{f:>8s}" for f in short)
        lines = [f"crosscheck ({self.mode}, N = {self.n_particles}, rtol {self.rtol:g}): "
                 "largest relative difference per field", head]
        for r in self.steps:
            lines.append(f"{r.step:4d} {r.t:10.4g} " +
                         " ".join(f"{r.diffs[f].max_rel:8.1e}" for f in short))
        if self.first_divergence:
            d = self.first_divergence
            lines.append(f"first divergence beyond {RTOL_FREE:g}: step {d['step']}, field "
                         f"{d['field']}, particle {d['id']} ({d['a']:.17g} vs {d['b']:.17g})")
        if self.final_l1_rho is not None:
            lines.append(f"free run: final relative L1 distance of rho between the engines "
                         f"{self.final_l1_rho:.3e} (limit {FREE_RUN_L1:g})")
        if self.failure is None:
            what = ("agree to " + f"{self.rtol:g}") if self.mode == "lockstep" else "ran"
            n = len(self.steps)
            if self.steps and self.steps[0].step == 0:   # time bins: the start-up first
                lines.append(f"PASSED: the start-up and {n - 1} steps {what}")
            else:
                lines.append(f"PASSED: {n} steps {what}")
        elif "reason" in self.failure:
            lines.append(f"FAILED at step {self.failure['step']}: {self.failure['reason']}")
        else:
            f = self.failure
            lines.append(f"FAILED at step {f['step']}: field {f['field']} of particle "
                         f"{f['id']} differs by {f['max_rel']:.3e} (oracle {f['a']:.17g}, "
                         f"C {f['b']:.17g})")
            if f.get("phase"):
                lines.append(f"  first differing phase: {f['phase']} (field {f['phase_field']},"
                             f" particle {f['phase_id']}: oracle {f['phase_a']:.17g}, C "
                             f"{f['phase_b']:.17g}, rel {f['phase_rel']:.3e})")
                lines.append(f"  neighbours of particle {f['phase_id']}: "
                             f"{f.get('neighbours', [])}")
        return "\n".join(lines)

    def as_dict(self) -> dict:
        """JSON-ready dict."""
        return {"mode": self.mode, "rtol": self.rtol, "n_particles": self.n_particles,
                "passed": self.passed, "failure": self.failure,
                "final_l1_rho": self.final_l1_rho,
                "first_divergence": self.first_divergence,
                "steps": [r.as_dict() for r in self.steps]}

    def write_json(self, path) -> Path:
        """Write the report as JSON, atomically."""
        return write_text(path, json.dumps(self.as_dict(), indent=1, default=float))


def _worst(diffs: dict, rtol: float):
    bad = [d for d in diffs.values() if not d.max_rel <= rtol]
    return max(bad, key=lambda d: d.max_rel) if bad else None


def neighbours_of(fields: dict, params, index: int, limit: int = 64) -> list[int]:
    """Ids of the particles within max(H_i, H_j) of particle ``index`` (brute force)."""
    from jaxsph.oracle import kernels

    x = np.asarray(fields["x"])
    h = np.asarray(fields["h"])
    box = np.asarray(params.box, dtype=float)
    dx = x - x[index]
    dx[:, : params.dim] -= box[: params.dim] * np.round(dx[:, : params.dim] / box[: params.dim])
    r = np.sqrt(np.sum(dx * dx, axis=1))
    gk = float(kernels.kernel_gamma(params.dim, params.kernel))
    near = np.nonzero((r < gk * np.maximum(h, h[index])) & (np.arange(r.size) != index))[0]
    near = near[np.argsort(r[near])][:limit]
    return [int(i) for i in np.asarray(fields["id"])[near]]


def _oracle_phases(state, params, dt):
    """Return the oracle's state after each phase of one step (`integrate.step_phases`).

    Between kick1 and kick2 the C engine's v and u are the half-kicked full values
    (``Phases.drift``); the density phase starts from the predicted ones
    (``Phases.predicted``; ``set_state`` sets both). The oracle runs both loops in
    one call, so its density and force phases end on the same state.
    """
    from jaxsph import driver
    from jaxsph.oracle import integrate

    ph, _ = integrate.step_phases(state, params, dt, driver.allocate(state, params))
    return {"start": ph.start, "drift": ph.drift, "predicted": ph.predicted,
            "density": ph.force, "force": ph.force, "kick2": ph.kick2,
            "timestep": ph.kick2}


def localise(state, params, dt, engine, rtol: float) -> dict | None:
    """Re-run one step phase by phase and name the first phase whose output differs.

    Each C phase starts from the oracle's input to that phase (set through
    ``Engine.set_state``), so a phase is judged on its own work only.

    Parameters
    ----------
    state : State
        The oracle's state at the start of the failing step.
    params : Params
        Run parameters.
    dt : float
        The step size.
    engine : jaxsph.engine_c.Engine
        The C engine (its state is overwritten).
    rtol : float
        Tolerance.

    Returns
    -------
    dict or None
        ``phase``, ``phase_field``, ``phase_id``, ``phase_a``, ``phase_b``,
        ``phase_rel``, ``neighbours``; None when every phase agrees.
    """
    ref = _oracle_phases(state, params, dt)
    box = np.asarray(params.box, dtype=float)
    order = [("drift", "start"), ("density", "predicted"), ("force", "density"),
             ("kick2", None), ("timestep", "kick2")]
    for phase, start in order:
        if phase == "kick2":
            # kick2 needs this step's half-kicked values: replay kick1 + drift from the start
            # state, then hand the C engine the oracle's force output before kicking.
            engine.set_state(ref["start"])
            engine.kick1(dt)
            engine.drift(dt)
            engine.set_state(_without(ref["force"], ("v", "u", "t", "dt")))
            engine.kick2(dt)
        else:
            engine.set_state(ref[start])
            if phase == "drift":
                engine.kick1(dt)
                engine.drift(dt)
            else:
                getattr(engine, phase)()
        got = engine.fields()
        want = ref[phase].to_numpy()
        diffs = compare_states(want, got, fields=PHASE_FIELDS[phase], box=box, dim=params.dim)
        bad = _worst(diffs, rtol)
        if bad is not None:
            return {"phase": phase, "phase_field": bad.field, "phase_id": bad.id,
                    "phase_a": bad.a, "phase_b": bad.b, "phase_rel": bad.max_rel,
                    "neighbours": neighbours_of(want, params, bad.index)
                    if bad.index >= 0 else []}
    return None


def _without(state, names):
    """Return the state's fields minus ``names`` (for a partial set_state)."""
    from jaxsph.oracle.state import PARTICLE_FIELDS

    out = {k: np.asarray(getattr(state, k)) for k in PARTICLE_FIELDS if k not in names}
    if "t" not in names:
        out["t"] = np.asarray(state.t)
    return out


#: Free runs pass when the two final density fields differ by at most this in relative L1
#: (cases.md: "free-run L1 norms within 1 % of each other"; this is the stricter form:
#: the two fields' distance, not the difference of their distances to the exact solution).
FREE_RUN_L1 = 1e-2


def check_report_path(path) -> Path:
    """Check, before a comparison starts, that a report can be written to ``path``.

    The directory must exist and take a new file (one is made and removed, as
    the atomic writer will); ``path`` must not be a directory. Raises
    `jaxsph.checks.InputError` naming the path.
    """
    import os
    import tempfile

    from jaxsph.checks import InputError

    path = Path(path)
    directory = path.resolve().parent if path.name else path
    if path.is_dir():
        raise InputError(f"--report {path}: is a directory, need a file name", field="report")
    if not directory.is_dir():
        raise InputError(f"--report {path}: directory {directory} does not exist",
                         field="report")
    try:
        fd, tmp = tempfile.mkstemp(dir=directory, prefix=f".{path.name}.", suffix=".tmp")
        os.close(fd)
        os.remove(tmp)
    except OSError as err:
        raise InputError(f"--report {path}: cannot write in {directory}: "
                         f"{err.strerror or err}", field="report") from None
    return path


def run(state, params, steps: int | None = 5, threads: int = 1, mode: str = "symmetric",
        lockstep: bool = True, rtol: float | None = None, dt: float | None = None,
        t_end: float | None = None, progress: bool = True,
        time_end: float | None = None) -> CrosscheckReport:
    """Cross-check the C engine against the oracle.

    Parameters
    ----------
    state : State
        Initial conditions (initialised by each engine first).
    params : Params
        Run parameters.
    steps : int, optional
        Steps to compare (None with ``t_end``: run to the end time).
    threads : int
        C engine threads.
    mode : {"symmetric", "deterministic"}
        C engine interaction mode.
    lockstep : bool
        Lockstep (True) or free run (False).
    rtol : float, optional
        Tolerance; default `RTOL_LOCKSTEP` (lockstep) or `RTOL_FREE` (the divergence
        a free run reports).
    dt : float, optional
        Fixed step size; default each engine's CFL step (lockstep: the oracle's).
    t_end : float, optional
        Stop at this time (the last step lands on it).
    progress : bool
        Progress bar.
    time_end : float, optional
        With time bins: the end of the time line (default ``t_end``; a case's end
        time, so that the steps compared are the ones of a run of the case).

    Returns
    -------
    CrosscheckReport
    """
    from jaxsph import driver, engine_c

    if steps is None and t_end is None:
        raise ValueError("give steps or t_end")
    if steps is not None and steps < 1:
        raise ValueError(f"steps is {steps}, must be >= 1")
    if rtol is None:
        rtol = RTOL_LOCKSTEP if lockstep else RTOL_FREE
    params = params.check()
    box = np.asarray(params.box, dtype=float)
    if params.integrator == "bins":
        return _run_bins(state, params, steps, threads, mode, lockstep, rtol, dt, t_end,
                         progress, time_end)
    oracle = driver.initialise(state, params)
    report = CrosscheckReport("lockstep" if lockstep else "free", rtol, oracle.n, [])
    bar = None
    if progress:
        from tqdm.auto import tqdm

        bar = tqdm(total=steps, unit="step", desc="crosscheck", leave=False)
    max_steps = steps if steps is not None else 10**9
    with engine_c.Engine.from_state(state, params, threads=threads, mode=mode) as eng:
        eng.initialise()
        if lockstep:
            _lockstep(report, oracle, eng, params, box, dt, t_end, max_steps, rtol, bar)
        else:
            _free_run(report, oracle, eng, params, box, dt, t_end, max_steps, rtol, bar)
    if bar is not None:
        bar.close()
    return report


def _lockstep(report, oracle, eng, params, box, dt, t_end, max_steps, rtol, bar):
    """Before every step the C engine takes the oracle's state; stop at the first failure."""
    from jaxsph import driver

    end = np.inf if t_end is None else float(t_end)
    k, grid = 0, None
    while k < max_steps and float(oracle.t) < end:
        k += 1
        eng.set_state(oracle)
        start = oracle
        oracle, info = driver.run(oracle, params, end, max_steps=1, dt=dt, grid=grid)
        grid = info.grid
        o_dt = _c_step(eng, float(dt) if dt is not None else float(start.dt), end)
        diffs = compare_states(oracle.to_numpy(), eng.fields(), fields=COMPARED_FIELDS,
                               box=box, dim=params.dim)
        bad = _worst(diffs, rtol)
        report.steps.append(StepRecord(k, float(oracle.t), o_dt, diffs, bad is None))
        if bar is not None:
            bar.update(1)
        if bad is not None:
            report.failure = {"step": k, **bad.as_dict()}
            loc = localise(start, params, o_dt, eng, rtol)
            if loc:
                report.failure.update(loc)
            return


def _c_step(eng, want: float, t_end: float) -> float:
    """One C-engine step of size ``want``, shortened to land on ``t_end``; its size."""
    from jaxsph.oracle.integrate import land_on

    size, last = land_on(eng.time, want, t_end)
    eng.step(size)
    if last:
        eng.set_time(t_end)
    return size


#: Particle-field values a free run's oracle chunk may hold (its steps' records).
FREE_RUN_RECORD_VALUES = 4_000_000


def _free_run(report, oracle, eng, params, box, dt, t_end, max_steps, rtol, bar):
    """Two trajectories, each engine with its own step; compare after every step."""
    end = np.inf if t_end is None else float(t_end)

    def c_step():
        if eng.time < end:
            _c_step(eng, float(dt) if dt is not None else eng.dt, end)

    _compare_trajectories(report, oracle, eng, params, box, rtol, bar, COMPARED_FIELDS,
                          _worst, c_step, end=end, dt=dt, max_steps=max_steps)


def _compare_trajectories(report, oracle, eng, params, box, rtol, bar, compared, worst,
                          c_step, end, finish=None, **run_kwargs):
    """Run a free comparison: the oracle in jitted chunks, the C engine step by step.

    The oracle runs with `driver.run` and ``record``, which hands back every step's
    fields; after each the C engine takes its own step (``c_step()``) and the two
    are compared (``compared`` fields, ``worst`` picks the failing one). At the end
    (after ``finish()``) the final densities must lie within `FREE_RUN_L1`.
    """
    from jaxsph import driver

    ids = np.asarray(oracle.id)
    fields = tuple(f for f in compared if f != "dt") + ("dt",)
    per_step = sum(int(np.prod(np.shape(getattr(oracle, f)))) for f in fields)
    chunk = int(np.clip(FREE_RUN_RECORD_VALUES // max(per_step, 1), 1, 64))
    k = 0

    def compare_chunk(_state, info):
        nonlocal k
        rec = info.records
        for j in range(rec["t"].shape[0]):
            k += 1
            c_step()
            ref = {f: rec[f][j] for f in fields}
            ref["id"] = ids
            diffs = compare_states(ref, eng.fields(), fields=compared, box=box,
                                   dim=params.dim)
            bad = worst(diffs, rtol)
            report.steps.append(StepRecord(k, float(rec["t"][j]), float(rec["step_dt"][j]),
                                           diffs, bad is None))
            if bar is not None:
                bar.update(1)
            if bad is not None and report.first_divergence is None:
                report.first_divergence = {"step": k, **bad.as_dict()}

    oracle, _ = driver.run(oracle, params, end, callback=compare_chunk, chunk_steps=chunk,
                           record=fields, **run_kwargs)
    if finish is not None:
        finish(k)
    report.final_l1_rho = _relative_l1(oracle.to_numpy()["rho"], eng.get("rho"))
    finite = all(np.all(np.isfinite(eng.get(f))) for f in ("x", "v", "u", "rho"))
    if not finite or not report.final_l1_rho <= FREE_RUN_L1:
        report.failure = {"step": k, "field": "rho", "id": -1, "max_rel":
                          report.final_l1_rho, "a": np.nan, "b": np.nan,
                          "reason": f"final relative L1 distance of rho "
                                    f"{report.final_l1_rho:.3e} > {FREE_RUN_L1:g}"
                          if finite else "non-finite fields in the C engine"}


def _relative_l1(a, b) -> float:
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    return float(np.sum(np.abs(a - b)) / np.sum(np.abs(a)))


# ---------------------------------------------------------------------------
# With time bins (docs/timebins.md)


def _run_bins(state, params, steps, threads, mode, lockstep, rtol, dt, t_end, progress,
              time_end):
    """`run` with time bins: both engines start up on the same time line, then step.

    The start-up is compared first (step 0: the first bins must be the same); then,
    in lockstep, before every step the C engine takes the oracle's state (bins,
    tick, full and predicted values); both step to the next tick and every field of
    `COMPARED_FIELDS_BINS` is compared, the bins exactly. A free run compares two
    independent trajectories step by step.
    """
    from jaxsph import driver, engine_c
    from jaxsph.checks import InputError

    if dt is not None:
        raise InputError(f"a fixed dt ({dt!r}) needs integrator = global; with time bins "
                         "each particle takes its own step", field="dt")
    line_end = time_end if time_end is not None else t_end
    if line_end is None:
        raise InputError("time bins need the end of the time line: give t_end (or the "
                         "case's end time)", field="t_end")
    box = np.asarray(params.box, dtype=float)
    t0 = float(np.asarray(state.t))
    oracle, grid = driver.start_bins(state, params, float(line_end))
    report = CrosscheckReport("lockstep" if lockstep else "free", rtol, oracle.n, [])
    bar = None
    if progress:
        from tqdm.auto import tqdm

        bar = tqdm(total=steps, unit="step", desc="crosscheck", leave=False)
    end = float(line_end) if t_end is None else float(t_end)
    max_steps = steps if steps is not None else 10**9
    with engine_c.Engine.from_state(state, params, threads=threads, mode=mode) as eng:
        eng.set_timeline(t0, float(line_end), 0)
        eng.initialise()
        diffs = compare_states(oracle.to_numpy(), eng.fields(), fields=COMPARED_FIELDS_BINS,
                               box=box, dim=params.dim)
        bad = _worst_bins(diffs, rtol)
        report.steps.append(StepRecord(0, float(oracle.t), float(oracle.dt), diffs, bad is None))
        if bad is not None:
            report.failure = {"step": 0, **bad.as_dict(), "phase": None}
        elif lockstep:
            _lockstep_bins(report, oracle, eng, params, box, grid, end, max_steps, rtol, bar)
        else:
            _free_run_bins(report, oracle, eng, params, box, grid, end, max_steps, rtol, bar)
    if bar is not None:
        bar.close()
    return report


def _worst_bins(diffs: dict, rtol: float):
    """`_worst`, with the bins compared exactly."""
    bins_diff = diffs.get("time_bin")
    if bins_diff is not None and bins_diff.max_rel > 0:
        return bins_diff
    return _worst({k: d for k, d in diffs.items() if k != "time_bin"}, rtol)


def _n_out(state, t_end):
    from jaxsph.oracle import timeline

    return int(timeline.output_tick(t_end, float(state.time_begin), float(state.time_end)))


def _lockstep_bins(report, oracle, eng, params, box, grid, end, max_steps, rtol, bar):
    """Lockstep with bins: the C engine takes the oracle's state before every step."""
    from jaxsph import driver
    from jaxsph.oracle import timeline

    n_out = _n_out(oracle, end)
    k = 0
    while k < max_steps and int(timeline.next_tick(oracle.tick, oracle.time_bin)) <= n_out:
        k += 1
        eng.set_state(oracle)
        start = oracle
        phases, info, grid = driver.bins_step_phases(oracle, params, grid)
        oracle = phases.timestep
        eng.step()
        diffs = compare_states(oracle.to_numpy(), eng.fields(), fields=COMPARED_FIELDS_BINS,
                               box=box, dim=params.dim)
        bad = _worst_bins(diffs, rtol)
        c_active = eng.stats()["nactive"]
        if bad is None and c_active != int(info.updates):
            report.failure = {"step": k, "reason": f"active particles: oracle "
                              f"{int(info.updates)}, C {c_active}"}
        report.steps.append(StepRecord(k, float(oracle.t), float(oracle.t - start.t), diffs,
                                       bad is None and report.failure is None))
        if bar is not None:
            bar.update(1)
        if bad is not None:
            report.failure = {"step": k, **bad.as_dict()}
            loc = localise_bins(phases, params, eng, rtol)
            if loc:
                report.failure.update(loc)
        if report.failure is not None:
            return


def localise_bins(phases, params, engine, rtol: float) -> dict | None:
    """Run one step with bins phase by phase in the C engine; name the first that differs.

    Each C phase starts from the oracle's input to it (``Engine.set_state``):
    drift from the start, density from the drifted state, force from the density
    phase's, kick2 from the force phase's, the time step (new bins, limiter, kick1)
    from kick2's. The C engine keeps ``min_ngb`` from its own force phase, which ran
    on the oracle's input just before.
    """
    box = np.asarray(params.box, dtype=float)
    order = [("drift", "start"), ("density", "drift"), ("force", "density"),
             ("kick2", "force"), ("timestep", "kick2")]
    n = int(phases.drift.tick)
    for phase, start in order:
        engine.set_state(getattr(phases, start))
        if phase == "drift":
            engine.drift_to(n)
        elif phase == "kick2":
            engine.kick2(0.0)
        else:
            getattr(engine, phase)()
        got = engine.fields()
        want = getattr(phases, phase).to_numpy()
        diffs = compare_states(want, got, fields=BIN_PHASE_FIELDS[phase], box=box,
                               dim=params.dim)
        bad = _worst_bins(diffs, rtol)
        if bad is not None:
            return {"phase": phase, "phase_field": bad.field, "phase_id": bad.id,
                    "phase_a": bad.a, "phase_b": bad.b, "phase_rel": bad.max_rel,
                    "neighbours": neighbours_of(want, params, bad.index)
                    if bad.index >= 0 else []}
    return None


def _free_run_bins(report, oracle, eng, params, box, grid, end, max_steps, rtol, bar):
    """Two trajectories with bins; compare after every step (`_compare_trajectories`)."""
    n_out = _n_out(oracle, end)

    def c_step():
        if eng.next_tick <= n_out:
            eng.step()

    def finish(k):      # the output drift of the end time, as the oracle's run does
        if eng.tick < n_out and k < max_steps:
            eng.drift_to(n_out)

    _compare_trajectories(report, oracle, eng, params, box, rtol, bar, COMPARED_FIELDS_BINS,
                          _worst_bins, c_step, end=end, finish=finish, max_steps=max_steps,
                          grid=grid)
