"""Run a state to an end time (or for a number of steps) on either engine.

The one driver behind ``jaxsph run`` and ``jaxsph validate``: it initialises the
state, steps it with the oracle (`jaxsph.driver.run`) or the C engine
(`jaxsph.engine_c`), writes snapshots at evenly spaced times (the first at the
start, the last at the end, ``docs/conventions.md`` "Interfaces"), shows a progress bar,
and reports the conserved totals' drift (`jaxsph.diagnostics`).
"""

from __future__ import annotations

import dataclasses
import time
from pathlib import Path

import numpy as np

from jaxsph import diagnostics


@dataclasses.dataclass
class RunResult:
    """What a run produced."""

    state: object
    t: float
    n_steps: int
    wall: float
    conservation: dict
    totals_start: dict
    totals_end: dict
    snapshots: list




def _output_marks(t0, t_end, steps, snapshots):
    """Return the snapshot times (or step numbers): evenly spaced, first and last included."""
    if snapshots <= 0:
        return []
    if snapshots == 1:
        return [t_end if steps is None else steps]
    if steps is None:
        return list(np.linspace(t0, t_end, snapshots))
    return sorted({int(round(k)) for k in np.linspace(0, steps, snapshots)})


class _Progress:
    def __init__(self, enabled, total, unit, desc):
        self.bar = None
        if enabled:
            from tqdm.auto import tqdm

            self.bar = tqdm(total=total, unit=unit, desc=desc, leave=False,
                            bar_format="{desc}: {percentage:3.0f}%|{bar}| {n:.4g}/{total:.4g} "
                                       "[{elapsed}<{remaining}, {postfix}]")
        self.done = 0.0

    def update(self, value, n_steps):
        if self.bar is not None:
            self.bar.update(value - self.done)
            self.bar.set_postfix_str(f"step {n_steps}")
        self.done = value

    def close(self):
        if self.bar is not None:
            self.bar.close()


class _JaxStepper:
    """The oracle behind the common stepping interface."""

    def __init__(self, state, params):
        from jaxsph import driver

        self.driver = driver
        self.params = params
        self.state = driver.initialise(state, params)
        self.grid = None

    @property
    def t(self):
        return float(self.state.t)

    def advance(self, t_stop, max_steps, dt):
        """Step until t_stop (or max_steps); return the number of steps taken."""
        # Keep the capacities between calls, so that the progress updates compile nothing
        # new.
        self.state, info = self.driver.run(self.state, self.params, t_stop,
                                           max_steps=max_steps, dt=dt, grid=self.grid)
        self.grid = info.grid
        return int(info.steps)

    def fields(self):
        return self.state.to_numpy()

    def final_state(self):
        return self.state

    def close(self):
        pass


class _CStepper:
    """The C engine behind the common stepping interface."""

    def __init__(self, state, params, threads, mode):
        from jaxsph import engine_c

        self.engine = engine_c.Engine.from_state(state, params, threads=threads, mode=mode)
        self.engine.initialise()

    @property
    def t(self):
        return float(self.engine.time)

    def advance(self, t_stop, max_steps, dt):
        from jaxsph.oracle.integrate import land_on

        n = 0
        while n < max_steps and self.t < t_stop:
            size, last = land_on(self.t, dt if dt is not None else self.engine.dt, t_stop)
            self.engine.step(size)
            if last:
                self.engine.set_time(t_stop)
            n += 1
        return n

    def fields(self):
        return self.engine.state().to_numpy()

    def final_state(self):
        return self.engine.state()

    def close(self):
        self.engine.close()


def run(state, params, *, engine="jax", t_end=None, steps=None, dt=None, threads=1,
        mode="symmetric", snapshots=2, outdir=None, units=None, progress=True,
        desc="run") -> RunResult:
    """Initialise and run a state to ``t_end`` or for ``steps`` steps.

    Parameters
    ----------
    state : State
        Initial conditions (derived fields need not be set).
    params : Params
        Run parameters.
    engine : {"jax", "c"}
        The oracle or the C engine.
    t_end : float, optional
        End time (the last step is shortened to land on it).
    steps : int, optional
        Number of steps instead of an end time.
    dt : float, optional
        Fixed time step instead of the CFL rule.
    threads : int
        C engine threads.
    mode : {"symmetric", "deterministic"}
        C engine interaction mode.
    snapshots : int
        Snapshots to write, first and last included (0: none).
    outdir : Path, optional
        Snapshot directory (required when ``snapshots > 0``).
    units : UnitSystem, optional
        Recorded in the snapshots.
    progress : bool
        Show a progress bar.
    desc : str
        Progress bar label.

    Returns
    -------
    RunResult
    """
    from jaxsph import io

    if (t_end is None) == (steps is None):
        raise ValueError("give exactly one of t_end and steps")
    if dt is not None and not dt > 0:
        raise ValueError(f"dt is {dt}, must be > 0")
    if steps is not None and steps < 0:
        raise ValueError(f"steps is {steps}, must be >= 0")
    if snapshots > 0 and outdir is None:
        raise ValueError("snapshots need an output directory")
    params = params.check()
    wall0 = time.perf_counter()
    if engine == "jax":
        stepper = _JaxStepper(state, params)
    elif engine == "c":
        stepper = _CStepper(state, params, threads, mode)
    else:
        raise ValueError(f"engine is {engine!r}, must be 'jax' or 'c'")
    code = "jaxsph" if engine == "jax" else "refsph"
    t0 = stepper.t
    if t_end is not None and not t_end >= t0:
        raise ValueError(f"t_end is {t_end}, before the start time {t0}")
    start = diagnostics.totals(stepper.fields())
    marks = _output_marks(t0, t_end, steps, snapshots)
    written = []
    if outdir is not None and marks:
        Path(outdir).mkdir(parents=True, exist_ok=True)

    def write(index):
        path = io.snapshot_path(outdir, index)
        io.write_snapshot(path, stepper.final_state(), params, units=units, code=code)
        written.append(path)

    bar = _Progress(progress, (t_end - t0) if t_end is not None else steps,
                    "t" if t_end is not None else "step", desc)
    n_steps = 0
    try:
        if marks and marks[0] == (t0 if steps is None else 0):
            write(0)
            marks = marks[1:]
        goal_marks = marks if marks else [t_end if steps is None else steps]
        for mark in goal_marks:
            while True:
                if steps is None:
                    if stepper.t >= mark:
                        break
                    # Advance in chunks so the bar moves; each chunk is one jitted loop.
                    n_steps += stepper.advance(mark, 64, dt)
                    bar.update(stepper.t - t0, n_steps)
                else:
                    if n_steps >= mark:
                        break
                    n_steps += stepper.advance(float("inf"), min(64, mark - n_steps), dt)
                    bar.update(n_steps, n_steps)
            if mark in marks:
                write(len(written))
        end = diagnostics.totals(stepper.fields())
        final = stepper.final_state()
        t = stepper.t
    finally:
        bar.close()
        stepper.close()
    return RunResult(final, t, n_steps, time.perf_counter() - wall0,
                     diagnostics.drift(start, end), start, end, written)
