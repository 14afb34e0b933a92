"""Run a state to an end time (or for a number of steps) on either engine.

The one driver behind ``jaxsph run`` and ``jaxsph validate``: it initialises the
state, steps it with the oracle (`jaxsph.driver.run`) or the C engine
(`jaxsph.engine_c`), writes snapshots at evenly spaced times (the first at the
start, the last at the end, ``docs/conventions.md`` "Interfaces"), shows a progress bar,
and reports the conserved totals' drift (`jaxsph.diagnostics`).
"""

from __future__ import annotations

import contextlib
import dataclasses
import datetime
import glob
import json
import math
import os
import socket
import sys
import time
from pathlib import Path

import numpy as np

from jaxsph import checks, diagnostics
from jaxsph.checks import InputError

#: The manifest a run writes beside its snapshots (``docs/conventions.md`` "Output
#: directories"), and the lock file it holds while it writes; the C engine
#: (``refsph --out``) uses the same names and the same rules.
MANIFEST = "manifest.hdf5"
LOCK = ".jaxsph.lock"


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
    log: list = dataclasses.field(default_factory=list)
    bin_histogram: object = None

    @property
    def updates(self) -> int:
        """Particle updates of the run (the sum of the step log's active counts)."""
        return int(sum(r.updates for r in self.log))




def _jsonable(value):
    """Parameters for JSON: tuples as lists, inf and nan as strings."""
    if isinstance(value, dict):
        return {k: _jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_jsonable(v) for v in value]
    if isinstance(value, (bool, str, type(None))):
        return value
    if isinstance(value, (int, np.integer)):
        return int(value)
    try:
        val = float(value)
    except (TypeError, ValueError):
        return str(value)
    return val if math.isfinite(val) else str(val)


def _text(value) -> str:
    return value.decode("utf-8", "replace") if isinstance(value, bytes) else str(value)


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


class OutputDir:
    """A snapshot directory owned by one run: lock, series check, manifest.

    `acquire` creates the directory, takes the lock file (`LOCK`: ``pid host``
    made with O_EXCL; a lock whose process is gone on this host is stale and
    taken over), refuses a directory that holds another run's series (snapshot
    files or a `MANIFEST`) unless ``overwrite``, which removes them first, and
    removes stale temporary files of interrupted atomic writes. `release`
    removes the lock. Refusals raise `InputError` (exit 2 in the CLI).
    """

    def __init__(self, outdir, overwrite: bool = False):
        self.dir = Path(outdir)
        self.overwrite = overwrite
        self.lock = self.dir / LOCK
        self.manifest = self.dir / MANIFEST
        self.held = False

    def acquire(self) -> "OutputDir":
        """Create the directory, take the lock, check and clean it; return self."""
        if self.dir.exists() and not self.dir.is_dir():
            raise InputError(f"{self.dir}: output directory is a file, not a directory",
                             field="outdir")
        try:
            self.dir.mkdir(parents=True, exist_ok=True)
        except OSError as err:
            raise InputError(f"{self.dir}: cannot create the output directory: "
                             f"{err.strerror or err}", field="outdir") from None
        self._lock()
        try:
            self._check_series()
        except BaseException:
            self.release()
            raise
        return self

    def _lock(self) -> None:
        me = f"{os.getpid()} {socket.gethostname()}\n"
        for _ in range(2):
            try:
                fd = os.open(self.lock, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o644)
            except FileExistsError:
                try:
                    text = self.lock.read_text(encoding="utf-8", errors="replace").split()
                except OSError:
                    text = []
                pid = int(text[0]) if text and text[0].isdigit() else None
                host = text[1] if len(text) > 1 else None
                if pid is not None and host == socket.gethostname() and not _pid_alive(pid):
                    with contextlib.suppress(OSError):  # stale: its process is gone
                        self.lock.unlink()
                    continue
                who = f"pid {pid} on {host}" if pid is not None else "unknown process"
                raise InputError(f"{self.dir}: another run ({who}) is writing into this "
                                 f"directory (lock file {self.lock}); wait for it, or remove "
                                 "the lock file if that run is gone", field="outdir") from None
            except OSError as err:
                raise InputError(f"{self.dir}: cannot create the lock file {self.lock}: "
                                 f"{err.strerror or err}", field="outdir") from None
            with os.fdopen(fd, "w", encoding="utf-8") as fh:
                fh.write(me)
            self.held = True
            return
        raise InputError(f"{self.dir}: cannot take the lock file {self.lock}", field="outdir")

    def series(self) -> list[Path]:
        """Return the files of a run's series in the directory: snapshots, manifest."""
        snaps = sorted(Path(p) for p in glob.glob(os.path.join(glob.escape(str(self.dir)),
                                                               "snapshot_[0-9]*.hdf5")))
        return snaps + ([self.manifest] if self.manifest.exists() else [])

    def _stale(self) -> list[Path]:
        pat = os.path.join(glob.escape(str(self.dir)), "")
        return [Path(p) for q in (".snapshot_*.tmp", "snapshot_*.hdf5.tmp", f".{MANIFEST}.*.tmp",
                                  f"{MANIFEST}.tmp")
                for p in glob.glob(pat + q)]

    def _check_series(self) -> None:
        old = self.series()
        if old and not self.overwrite:
            what = f"{len([p for p in old if p != self.manifest])} snapshot(s)"
            if self.manifest in old:
                try:
                    import h5py

                    with h5py.File(self.manifest, "r") as f:
                        eng, cmd = (_text(f.attrs.get(k, "?")) for k in ("Engine", "Command"))
                    what += f" of a {eng} run: {cmd}"
                except Exception:  # noqa: BLE001 - an unreadable manifest is still a series
                    what += " and a manifest"
            raise InputError(f"{self.dir}: holds another run's series ({what}); give "
                             "--overwrite to replace it, or another directory",
                             field="outdir")
        for p in old + self._stale():  # --overwrite: the old series; always: stale temporaries
            with contextlib.suppress(FileNotFoundError):
                p.unlink()

    def write_manifest(self, info: dict) -> None:
        """Write `MANIFEST` (atomically) from ``info``: root attributes, ``/Parameters``.

        An HDF5 file, as the snapshots (``h5dump -A manifest.hdf5`` shows it): the
        root's attributes ``Command Engine Version Status TimeStart TimeEnd Steps
        Snapshots Started`` (``TimeFinal NumSteps Finished`` once complete),
        ``Files`` and ``FileTimes`` (the snapshots written so far), ``Info`` (all
        of it as JSON), and the run parameters as attributes of ``/Parameters``.
        """
        import h5py

        from jaxsph.files import atomic_path

        keys = dict(command="Command", engine="Engine", version="Version", status="Status",
                    t_start="TimeStart", t_end="TimeEnd", steps="Steps", dt="FixedTimeStep",
                    snapshots="Snapshots", started="Started", t_final="TimeFinal",
                    n_steps="NumSteps", finished="Finished", threads="Threads", mode="Mode")
        with atomic_path(self.manifest) as tmp, h5py.File(tmp, "w") as f:
            for key, name in keys.items():
                val = info.get(key)
                if val is not None:
                    f.attrs[name] = val
            f.attrs["Files"] = [e["name"] for e in info.get("files", [])] or [""]
            f.attrs["FileTimes"] = np.array([e["t"] for e in info.get("files", [])], float)
            f.attrs["NumFiles"] = len(info.get("files", []))
            f.attrs["Info"] = json.dumps(_jsonable(info))
            g = f.create_group("Parameters")
            for k, v in info.get("parameters", {}).items():
                g.attrs[k] = np.asarray(v) if not isinstance(v, str) else v

    def release(self) -> None:
        """Remove the lock file if this object holds it."""
        if self.held:
            with contextlib.suppress(OSError):
                self.lock.unlink()
            self.held = False


def _restart_marks(stepper, t_end, snapshots):
    """Return the rest of the first run's output series, for a run restarted from a file.

    The first run's outputs were at ``snapshots`` evenly spaced times over its time
    line ``[time_begin, time_end]`` (``formats.md`` "Restart files"); the restart
    writes those not yet passed (the first of them is the restart state itself),
    numbered as the first run numbered them. Returns (marks, index of the first).
    """
    s = stepper.fields()
    tb, te = float(s["time_begin"]), float(s["time_end"])
    if not (np.isfinite(tb) and np.isfinite(te)) or t_end != te:
        return _output_marks(stepper.t, t_end, None, snapshots), 0
    series = _output_marks(tb, te, None, snapshots)
    keep = [j for j, m in enumerate(series) if not stepper.passed(m)]
    return [series[j] for j in keep], (keep[0] if keep else len(series))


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

    def update(self, value, n_steps, activity=""):
        if self.bar is not None:
            self.bar.update(value - self.done)
            self.bar.set_postfix_str(f"step {n_steps}{activity}")
        self.done = value

    def close(self):
        if self.bar is not None:
            self.bar.close()


def _activity(stepper) -> str:
    """Return the progress bar's note on the last step: active particles, bins in use."""
    if not stepper.log:
        return ""
    row = stepper.log[-1]
    text = f", {row.updates} active"
    hist = stepper.histogram
    if hist is not None and np.any(hist):
        used = np.flatnonzero(hist)
        text += f", bins {used[0]}-{used[-1]}"
    return text


def _passed(stepper, t_out) -> bool:
    """Return whether an output at ``t_out`` lies strictly before the stepper's state."""
    if not stepper.params.integrator == "bins":
        return t_out < stepper.t
    from jaxsph.oracle import timeline

    s = stepper.fields()
    n_out = int(timeline.output_tick(t_out, float(s["time_begin"]), float(s["time_end"])))
    return n_out < int(s["tick"])


class _JaxStepper:
    """The oracle behind the common stepping interface.

    ``restart``: the state is a whole restart state (``io.is_restart_file``): it
    continues as it is, with no initialisation or start-up. With time bins a new run
    lays its time line ``[t0, t_end]`` and runs the start-up (`driver.start_bins`).
    """

    def __init__(self, state, params, t_end=None, restart=False):
        from jaxsph import driver

        self.driver = driver
        self.params = params
        self.grid = None
        self.log = []
        self.histogram = None
        if restart:
            self.state = state
        elif params.integrator == "bins":
            self.state, self.grid = driver.start_bins(state, params, t_end)
        else:
            self.state = driver.initialise(state, params)
            if t_end is not None:   # recorded in the snapshots: a restart's output series
                import jax.numpy as jnp

                self.state = self.state.replace(time_begin=self.state.t,
                                                time_end=jnp.asarray(t_end, jnp.float64))

    @property
    def t(self):
        return float(self.state.t)

    def reached(self, t_stop):
        """Whether the run stands at ``t_stop`` (with bins: at its output tick)."""
        if self.params.integrator != "bins":
            return self.t >= t_stop
        from jaxsph.oracle import timeline

        s = self.state
        return int(s.tick) >= int(timeline.output_tick(t_stop, s.time_begin, s.time_end))

    def passed(self, t_out):
        """Whether an output at ``t_out`` lies strictly before the current state."""
        return _passed(self, t_out)

    def advance(self, t_stop, max_steps, dt):
        """Step until t_stop (or max_steps); return the number of steps taken."""
        # Keep the capacities between calls, so that the progress updates compile nothing
        # new.
        self.state, info = self.driver.run(self.state, self.params, t_stop,
                                           max_steps=max_steps, dt=dt, grid=self.grid)
        self.grid = info.grid
        first = len(self.log)
        self.log += [row._replace(step=first + j + 1) for j, row in enumerate(info.log)]
        self.histogram = info.bin_histogram
        return int(info.steps)

    def fields(self):
        return self.state.to_numpy()

    def final_state(self):
        return self.state

    def after_output(self):
        """Measure the capacities afresh from the state just written.

        As a run restarted from that snapshot does: the same cells, so sums in the
        same order (bit for bit).
        """
        self.grid = None

    def close(self):
        pass


class _CStepper:
    """The C engine behind the common stepping interface (same rules as `_JaxStepper`)."""

    def __init__(self, state, params, threads, mode, t_end=None, restart=False):
        from jaxsph import engine_c

        self.params = params
        self.bins = params.integrator == "bins"
        self.engine = engine_c.Engine.from_state(state, params, threads=threads, mode=mode)
        self.log = []
        self.histogram = None
        self.prev_step_tick = None
        if restart:
            if self.bins:
                from jaxsph.oracle import timeline

                self.prev_step_tick = int(timeline.last_step_tick(
                    self.engine.tick, self.engine.get("time_bin")))
            return
        if self.bins and t_end is None:
            raise InputError("time bins need an end time (--t-end; it fixes the time "
                             "line), or --set integrator=global", field="t_end")
        if t_end is not None:   # with global steps only recorded (a restart's output series)
            self.engine.set_timeline(float(state.t), float(t_end), 0)
        self.engine.initialise()

    @property
    def t(self):
        return float(self.engine.time)

    def _n_out(self, t_stop):
        from jaxsph.oracle import timeline

        tb, te = self.engine.timeline
        return int(timeline.output_tick(min(t_stop, te), tb, te))

    def reached(self, t_stop):
        if not self.bins:
            return self.t >= t_stop
        return self.engine.tick >= self._n_out(t_stop)

    def passed(self, t_out):
        """Whether an output at ``t_out`` lies strictly before the current state."""
        return _passed(self, t_out)

    def _log_step(self, size=None):
        """Log the step just taken (``size``: a global step's size)."""
        from jaxsph.driver import StepLogRow
        from jaxsph.oracle import timeline

        st = self.engine.stats()
        if self.bins:
            tick = self.engine.tick
            prev = self.prev_step_tick if self.prev_step_tick is not None else 0
            tb, te = self.engine.timeline
            dt = float(tick - prev) * float(timeline.time_base(tb, te))
            self.prev_step_tick = tick
            # The engine's bins of the step: from this step's tick and the last step's
            # (an output drift in between does not count; after a restart the engine
            # finds the last step's tick from the bins, as timeline.last_step_tick).
            row = StepLogRow(len(self.log) + 1, self.t, dt, int(st["bin_min"]),
                             int(st["bin_max"]), int(st["nactive"]), int(st["nwoken"]))
        else:
            row = StepLogRow(len(self.log) + 1, self.t, float(size), 0, 0, self.engine.n, 0)
        self.log.append(row)

    def advance(self, t_stop, max_steps, dt):
        from jaxsph.oracle.integrate import land_on

        n = 0
        if self.bins:
            n_out = self._n_out(t_stop)
            while n < max_steps and self.engine.next_tick <= n_out:
                self.engine.step()
                self._log_step()
                n += 1
            if n < max_steps and self.engine.tick < n_out:
                self.engine.drift_to(n_out)
            self.histogram = np.bincount(self.engine.get("time_bin").astype(int),
                                         minlength=57)
            return n
        while n < max_steps and self.t < t_stop:
            size, last = land_on(self.t, dt if dt is not None else self.engine.dt, t_stop)
            self.engine.step(size)
            if last:
                self.engine.set_time(t_stop)
            self._log_step(size)
            n += 1
        return n

    def fields(self):
        return self.engine.state().to_numpy()

    def final_state(self):
        return self.engine.state()

    def after_output(self):
        """Rebuild the cells at the next step.

        As a run restarted from the snapshot just written does (setting positions
        marks the cells out of date).
        """
        self.engine.set("x", self.engine.get("x"))

    def close(self):
        self.engine.close()


class StepLog:
    """The step log of ``--log FILE`` (``docs/timebins.md``): a header, one line per step.

    Lines are appended and flushed as the steps are taken, so a killed run keeps
    what it logged; the file is created (truncated) when the run starts.
    """

    def __init__(self, path):
        from jaxsph.driver import step_log_header

        self.path = Path(path)
        try:
            self.fh = open(self.path, "w", encoding="utf-8")  # noqa: SIM115
        except OSError as err:
            raise InputError(f"--log {path}: cannot write: {err.strerror or err}",
                             field="log") from None
        self.fh.write(step_log_header() + "\n")
        self.fh.flush()
        self.written = 0

    def update(self, rows):
        """Append the rows not written yet (``rows`` is the whole log so far)."""
        for row in rows[self.written:]:
            self.fh.write(row.line() + "\n")
        self.written = len(rows)
        self.fh.flush()

    def close(self):
        """Close the file."""
        self.fh.close()


def run(state, params, *, engine="jax", t_end=None, steps=None, dt=None, threads=1,
        mode="symmetric", snapshots=2, outdir=None, units=None, progress=True,
        desc="run", overwrite=False, command=None, restart=False, log=None,
        time_end=None, output_precision="float64") -> RunResult:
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
    overwrite : bool
        Replace another run's series in ``outdir`` (removing it first) instead of
        refusing (`OutputDir`).
    command : str, optional
        The command line recorded in the manifest (default: ``sys.argv``).
    restart : bool
        ``state`` is a whole restart state (read from a restart snapshot,
        ``io.is_restart_file``): continue it without initialisation or start-up.
    log : path, optional
        Write the step log there (`StepLog`).
    time_end : float, optional
        With time bins and ``steps``: the end of the time line (default ``t_end``).
    output_precision : {"float64", "float32"}
        Storage of the snapshots' floating-point particle datasets
        (`jaxsph.io.write_snapshot` ``precision``; float32 snapshots are no
        restart files).

    Returns
    -------
    RunResult
    """
    if (t_end is None) == (steps is None):
        raise ValueError("give exactly one of t_end and steps")
    if engine not in ("jax", "c"):
        raise ValueError(f"engine is {engine!r}, must be 'jax' or 'c'")
    # Everything the run is given, checked as a whole before anything is computed.
    t_start = float(np.asarray(state.t)) if checks.is_concrete(state.t) else None
    checks.check_run_options(t0=t_start, t_end=t_end, steps=steps, dt=dt, snapshots=snapshots,
                             threads=threads)
    if snapshots > 0 and outdir is None:
        raise ValueError("snapshots need an output directory")
    if output_precision not in ("float64", "float32"):
        raise InputError(f"output precision is {output_precision!r}, must be 'float32' or "
                         "'float64'", field="precision")
    params = params.check()
    if params.integrator == "bins":
        if dt is not None:
            raise InputError(f"a fixed dt ({checks.fmt(dt)}) needs integrator = global "
                             "(--set integrator=global); with time bins each particle takes "
                             "its own step", field="dt")
        if t_end is None and time_end is None and not restart:
            raise InputError("time bins need an end time (--t-end; it fixes the time line), "
                             "or --set integrator=global for --steps", field="t_end")
    out = OutputDir(outdir, overwrite).acquire() if outdir is not None and snapshots > 0 else None
    try:
        return _run(state, params, out, engine=engine, t_end=t_end, steps=steps, dt=dt,
                    threads=threads, mode=mode, snapshots=snapshots, units=units,
                    progress=progress, desc=desc, command=command, restart=restart, log=log,
                    time_end=time_end, output_precision=output_precision)
    finally:
        if out is not None:
            out.release()


def _run(state, params, out, *, engine, t_end, steps, dt, threads, mode, snapshots, units,
         progress, desc, command, restart=False, log=None, time_end=None,
         output_precision="float64") -> RunResult:
    from jaxsph import __version__, io

    wall0 = time.perf_counter()
    line_end = t_end if t_end is not None else time_end
    stepper = _JaxStepper(state, params, line_end, restart) if engine == "jax" else _CStepper(
        state, params, threads, mode, line_end, restart)
    step_log = StepLog(log) if log is not None else None
    code = "jaxsph" if engine == "jax" else "refsph"
    t0 = stepper.t
    first_index = 0
    if t_end is not None and not t_end >= t0:
        stepper.close()
        raise InputError(f"t_end is {checks.fmt(t_end)}, before the start time "
                         f"{checks.fmt(t0)}", field="t_end")
    start = diagnostics.totals(stepper.fields())
    marks = _output_marks(t0, t_end, steps, snapshots)
    if restart and steps is None:
        marks, first_index = _restart_marks(stepper, t_end, snapshots)
    written = []
    manifest = dict(
        command=command if command is not None else " ".join([os.path.basename(sys.argv[0])]
                                                               + sys.argv[1:]),
        engine=code, version=__version__, parameters=dataclasses.asdict(params),
        threads=threads if engine == "c" else None, mode=mode if engine == "c" else None,
        t_start=t0, t_end=t_end, steps=steps, dt=dt, snapshots=snapshots,
        started=datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
        status="running", files=[])
    if out is not None:
        out.write_manifest(manifest)

    def write(index):
        index += first_index
        path = io.snapshot_path(out.dir, index)
        io.write_snapshot(path, stepper.final_state(), params, units=units, code=code,
                          precision=output_precision)
        stepper.after_output()
        written.append(path)
        manifest["files"].append(dict(name=os.path.basename(path), t=stepper.t))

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
                    if stepper.reached(mark):
                        break
                    # Advance in chunks so the bar moves; each chunk is one jitted loop.
                    n_steps += stepper.advance(mark, 64, dt)
                    bar.update(stepper.t - t0, n_steps, _activity(stepper))
                else:
                    if n_steps >= mark:
                        break
                    n_steps += stepper.advance(float("inf"), min(64, mark - n_steps), dt)
                    bar.update(n_steps, n_steps, _activity(stepper))
                if step_log is not None:
                    step_log.update(stepper.log)
            if mark in marks:
                write(len(written))
        end = diagnostics.totals(stepper.fields())
        final = stepper.final_state()
        t = stepper.t
        if out is not None:
            manifest.update(status="complete", t_final=t, n_steps=n_steps,
                            finished=datetime.datetime.now(datetime.timezone.utc)
                            .isoformat(timespec="seconds"))
            out.write_manifest(manifest)
    except BaseException:
        if out is not None:
            manifest.update(status="failed")
            with contextlib.suppress(Exception):
                out.write_manifest(manifest)
        raise
    finally:
        bar.close()
        if step_log is not None:
            step_log.close()
        log_rows, histogram = stepper.log, stepper.histogram
        stepper.close()
    return RunResult(final, t, n_steps, time.perf_counter() - wall0,
                     diagnostics.drift(start, end), start, end, written, log_rows, histogram)
