"""One step of an external engine against the oracle's identical step (``--one-step``).

The engine runs from the ICs the suite writes to ``t_end = t0 + dt`` with
``dt_min = dt_max = dt`` (``{dt}``, ``{t_end}``, ``{params}``): with time bins every
particle then sits in the one bin that spans the whole time line, so the run is one
step, the global step of ``docs/timebins.md`` §8. The oracle takes the same step. The
snapshot is compared with the oracle field by field in step order (`STEP_ORDER`); the
first field beyond the precision model's tolerance is named with its particle.

Then the step is localised where the snapshot allows: the oracle evaluates the
density loop at the engine's own positions and smoothing lengths (``Densities`` must
agree to round-off: no h solve is involved), solves h at the engine's positions (the
engine's h must be within its h tolerance of the root), and runs the force loop at the
engine's own state (``Accelerations``, ``InternalEnergyRates`` where written).
"""

from __future__ import annotations

import functools
import math
import tempfile

import numpy as np

from jaxsph.checks import InputError
from jaxsph.compare import field_diff
from jaxsph.external.command import DEFAULT_TIMEOUT
from jaxsph.external.launch import launch
from jaxsph.external.precision import PrecisionModel
from jaxsph.external.report import ExternalReport, FieldCheck

#: The fields of one step in the order the step produces them (phase, fields).
STEP_ORDER = (("drift", ("x",)), ("density", ("h", "rho")), ("force", ("a_hydro", "u_dt")),
              ("kick", ("v", "u", "pressure")))
#: Fraction of the smallest CFL step of the ICs that a default one step takes.
DEFAULT_DT_FRACTION = 0.5
#: The h tolerance of "no h solve": the first guess is taken as it is.
_NO_H_SOLVE = 1e3


def default_dt(state, params) -> float:
    """Return the default step: a power of two at most half the ICs' smallest CFL step.

    A power of two is a step that SWIFT takes exactly with ``dt_min = dt_max = dt``
    (its step is a float32; `jaxsph.swift_params.swift_fixed_step`).
    """
    from jaxsph import driver, swift_params
    from jaxsph.oracle import integrate

    init, _, _ = driver.drive(lambda g: driver.initialise_jit(state, params, g), state,
                              params, None)
    dt = DEFAULT_DT_FRACTION * float(np.min(np.asarray(integrate.particle_timestep(init,
                                                                                   params))))
    if not (math.isfinite(dt) and dt > 0):
        raise InputError(f"the ICs' CFL step is {dt!r}: give --dt", field="dt")
    return swift_params.swift_fixed_step(dt, float(state.t))


def oracle_step(state, params, dt: float):
    """Take the oracle's one step of ``dt`` with bins: return ``(start, phases, grid)``.

    ``phases`` (`jaxsph.oracle.bins.BinPhases`) holds the state after each phase: the
    drifted state the end's loops read, the one after kick2 (synchronised at the end
    time) and the one after the time step (the next step's half kick applied).

    Raises
    ------
    InputError
        ``dt`` is larger than some particle's CFL step (it would not be one step).
    """
    from jaxsph import driver
    from jaxsph.oracle import timeline

    t0 = float(state.t)
    p = params.replace(integrator="bins", dt_max=float(dt))
    start, grid = driver.start_bins(state, p, t0 + float(dt))
    bins = np.asarray(start.time_bin)
    if bins.min() != bins.max():
        k = int(np.argmin(bins))
        raise InputError(f"dt = {dt!r} is larger than the CFL step of particle "
                         f"{int(np.asarray(start.id)[k])}: not every particle is in one bin; "
                         "give a smaller --dt", field="dt")
    if bins.max() != timeline.MAX_BIN:
        # dt_max = t_end - t_begin in ticks, trunc(dt / tau), can fall a few ticks short
        # of the whole time line and so into the bin below: two steps (timebins.md §2).
        raise InputError(f"dt = {dt!r} from t = {t0!r} is not one step on the time line: "
                         f"the rounding of dt to ticks puts every particle in bin "
                         f"{int(bins.max())}, half the line; give a power of two for --dt "
                         "(from t = 0 it is exact)", field="dt")
    phases, _, grid = driver.bins_step_phases(start, p, grid)
    return start, phases, grid


def _at_engine_state(pred, fields: dict, params, h_tolerance: float):
    """Run the oracle's loops at the engine's positions and h (h_tolerance 1e3: h as given)."""
    import jax.numpy as jnp

    from jaxsph import driver

    st = pred.replace(x=jnp.asarray(fields["x"]), h=jnp.asarray(fields["h"]))
    p = params.replace(h_tolerance=h_tolerance)
    jit = _derivatives_jit()
    new, _, _ = driver.drive(lambda g: jit(st, p, g), st, p, None)
    return new.to_numpy()


@functools.cache
def _derivatives_jit():
    from jaxsph.compilation import sized_jit
    from jaxsph.oracle import integrate

    return sized_jit(integrate.derivatives, static_argnames=("grid",))


def reference(state, params, dt: float, integrator: str = "bins"):
    """Return the oracle's side of a one-step check: ``(predicted, end fields)``.

    ``end`` holds the state after the step. Its ``v`` is what the engine's snapshot
    holds as ``Velocities`` at the end time: for an engine with time bins (SWIFT) the
    output velocity of ``docs/timebins.md`` §7, extrapolated from the velocity after the
    next step's half kick (the oracle's snapshot writer computes the same); for an
    engine with one global step the synchronised velocity after the kick.
    """
    from jaxsph import io

    _, phases, _ = oracle_step(state, params, dt)
    ref = phases.timestep.to_numpy()
    ref["v"] = (io.snapshot_velocities(ref, "bins") if integrator == "bins"
                else np.asarray(phases.kick2.v))
    return phases.drift, ref


def run(state, params, info, units, template: str, *, dt: float | None = None,
        integrator: str = "bins", model: PrecisionModel = PrecisionModel(), threads: int = 1,
        timeout: float = DEFAULT_TIMEOUT, workdir=None, ics_file=None,
        label: str = "") -> ExternalReport:
    """Run the engine one step and compare it with the oracle's identical step.

    Parameters
    ----------
    state, params, info, units
        The ICs, their parameters, the case (None for an IC file) and the ICs' units.
    template : str
        The engine command (`jaxsph.external.command.PLACEHOLDERS`).
    dt : float, optional
        The step (default `default_dt`).
    integrator : {"bins", "global"}
        How the engine steps: it sets what its snapshot's ``Velocities`` are (`reference`).
    model : PrecisionModel
        Sets the tolerances.
    threads, timeout, workdir, ics_file
        As `jaxsph.external.launch.launch` (a temporary directory by default).
    label : str
        The case name for the report.

    Returns
    -------
    ExternalReport
    """
    if dt is None:
        dt = default_dt(state, params)
    pred, ref = reference(state, params, dt, integrator)
    with tempfile.TemporaryDirectory(prefix="jaxsph-engine-") as tmp:
        engine = launch(template, state, params, info, units, t_end=float(state.t) + dt,
                        dt=dt, workdir=workdir or tmp, threads=threads, timeout=timeout,
                        dt_min=dt, dt_max=dt, ics_file=ics_file, h_tolerance=model.h_tolerance)
    return judge(pred, ref, engine, params, model, dt, label)


def judge(pred, ref: dict, engine, params, model: PrecisionModel, dt: float,
          label: str = "") -> ExternalReport:
    """Compare an engine's one step (`launch`'s `EngineRun`) with the oracle's (`reference`)."""
    report = ExternalReport("one_step", label, engine.command, model.describe(),
                            int(ref["id"].shape[0]), float(ref["t"]), float(dt), engine.wall,
                            snapshot=str(engine.snapshot.path))
    got = engine.fields
    box = np.asarray(params.box, dtype=float)
    for phase, names in STEP_ORDER:
        for name in names:
            if name not in got:
                report.skipped.append(f"{name} ({phase}): the snapshot has no such dataset")
                continue
            d = field_diff(name, ref[name], got[name], ids=ref["id"], box=box, dim=params.dim)
            report.rows.append(FieldCheck("one_step", name, phase, d.max_rel,
                                          model.tolerance("one_step", name), d.id, d.b, d.a))
    _localise(report, pred, got, params, model, box, set(engine.snapshot.derived))
    return report


def _localise(report, pred, got: dict, params, model, box, derived: set) -> None:
    """Add the loop rows: density loop and h solve at the engine's x, force loop at its state."""
    if "h" in derived:
        report.skipped.append("density and force loops: the snapshot has no SmoothingLengths")
        return
    at = _at_engine_state(pred, got, params, _NO_H_SOLVE)
    if "rho" in got:
        d = field_diff("rho", at["rho"], got["rho"], ids=at["id"], box=box, dim=params.dim)
        report.rows.append(FieldCheck("density loop", "rho", "density", d.max_rel,
                                      model.tolerance("loops", "rho"), d.id, d.b, d.a))
    solved = _at_engine_state(pred, got, params, float(params.h_tolerance))
    d = field_diff("h", solved["h"], got["h"], ids=at["id"], box=box, dim=params.dim)
    report.rows.append(FieldCheck("h solve", "h", "density", d.max_rel,
                                  model.tolerance("loops", "h"), d.id, d.b, d.a))
    for name in ("a_hydro", "u_dt"):
        if name in got:
            d = field_diff(name, at[name], got[name], ids=at["id"], box=box, dim=params.dim)
            report.rows.append(FieldCheck("force loop", name, "force", d.max_rel,
                                          model.tolerance("loops", name), d.id, d.b, d.a))
        else:
            report.skipped.append(f"force loop {name}: the snapshot has no such dataset")
