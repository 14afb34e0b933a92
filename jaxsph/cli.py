"""The ``jaxsph`` command line (``docs/conventions.md`` "Interfaces").

Exit codes: 0 success, 1 a check failed, 2 bad input or usage (one line naming
what is wrong, no traceback).
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

import numpy as np

from jaxsph.external.command import ExternalEngineError

EXIT_OK, EXIT_CHECK_FAILED, EXIT_USAGE = 0, 1, 2


class UsageError(Exception):
    """A user error: reported in one line with exit code 2."""


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # argparse's own usage errors: exit 2, one line
        self.print_usage(sys.stderr)
        raise UsageError(message)


def _parse_set(items) -> dict:
    """Parse ``--set NAME=VALUE`` items into parameter overrides."""
    out = {}
    for item in items or ():
        name, sep, value = item.partition("=")
        if not sep or not name:
            raise UsageError(f"--set expects NAME=VALUE, got {item!r}")
        for cast in (int, float):
            try:
                out[name] = cast(value)
                break
            except ValueError:
                continue
        else:
            out[name] = value
    return out


def _load_input(args):
    """Return ``(state, params, info, meta)`` from a case name or an IC file.

    ``info`` is the case's `CaseInfo` (``None`` for an IC file); ``meta`` holds at
    least ``units`` (the IC file's metadata, or the case's units).
    """
    from jaxsph import cases, io
    from jaxsph.oracle.state import Params

    overrides = _parse_set(getattr(args, "set", None))
    if getattr(args, "ics", None):
        if args.case:
            raise UsageError("give a CASE or --ics FILE, not both")
        if io.is_restart_file(args.ics):
            return _load_restart(args, overrides)
        state, meta = io.read_ics(args.ics)
        fields = {f.name for f in Params.__dataclass_fields__.values()}
        unknown = sorted(set(overrides) - fields)
        if unknown:
            raise UsageError(f"unknown parameter(s) for --set: {', '.join(unknown)}")
        params = Params(dim=int(meta["dim"]), box=tuple(float(b) for b in meta["box"]),
                        **overrides).check()
        return state, params, None, meta
    if not args.case:
        raise UsageError("give a CASE (see `jaxsph cases`) or --ics FILE")
    state, params, info = cases.build_ics(args.case, size=getattr(args, "size", "ci"),
                                          units=getattr(args, "units", None), **overrides)
    return state, params, info, {"units": getattr(info, "units", None)}


def _load_restart(args, overrides):
    """Load a restart file (``formats.md`` §2 "Restart files"): state and run parameters.

    ``--set`` may change what does not change the run's integrator.
    """
    from jaxsph import io

    state, meta = io.read_snapshot(args.ics)
    params = meta["params"]
    integrator = meta.get("integrator") or params.integrator
    if overrides.get("integrator", integrator) != integrator:
        raise UsageError(f"--set integrator={overrides['integrator']}: {args.ics} is a "
                         f"restart file of a run with integrator = {integrator}; a restart "
                         "keeps its integrator")
    fields = {f.name for f in type(params).__dataclass_fields__.values()}
    unknown = sorted(set(overrides) - fields)
    if unknown:
        raise UsageError(f"unknown parameter(s) for --set: {', '.join(unknown)}")
    params = params.replace(integrator=integrator, **overrides).check()
    if integrator == "bins" and not (np.isfinite(float(state.time_begin)) and
                                     np.isfinite(float(state.time_end))):
        raise UsageError(f"{args.ics}: a time-bin restart file without a time line "
                         "(TimeLineBegin, TimeLineEnd)")
    meta = dict(meta, restart=True)
    return state, params, None, meta


def cmd_cases(args) -> int:
    """List the built-in cases."""
    from jaxsph import cases

    rows = cases.list_cases()
    print(f"{'case':10s} {'dim':>3s} {'N (ci)':>9s} {'N (full)':>9s} {'t_end':>7s}  description")
    for r in rows:
        print(f"{r['name']:10s} {r['dim']:3d} {r['n_ci']:9d} {r['n_full']:9d} "
              f"{r['t_end']:7.3g}  {r['description']}")
    return EXIT_OK


def cmd_ics(args) -> int:
    """Write a case's initial conditions as a SWIFT-format HDF5 file."""
    from jaxsph import cases, io

    state, params, info = cases.build_ics(args.case, size=args.size, units=args.units)
    out = Path(args.output or f"{args.case}_{args.size}.hdf5")
    io.write_ics(out, state, box=params.box, dim=params.dim, units=getattr(info, "units", None))
    print(f"wrote {out} ({state.n} particles, dim {params.dim})")
    return EXIT_OK


def cmd_run(args) -> int:
    """Run a case or an IC file with one engine, writing snapshots."""
    from jaxsph import checks, simulate

    checks.check_run_options(t_end=args.t_end, steps=args.steps, dt=args.dt,
                             snapshots=args.snapshots, threads=args.threads)
    state, params, info, meta = _load_input(args)
    if meta.get("restart") and args.steps is None and args.t_end is None:
        args.t_end = float(state.time_end)      # a restart runs to its time line's end
    if args.steps is None and args.t_end is None:
        if info is None:
            raise UsageError("an IC file needs --t-end T or --steps K")
        args.t_end = info.t_end
    # --steps K of a case with time bins: the steps of the case's own time line.
    time_end = info.t_end if info is not None and args.t_end is None else None
    result = simulate.run(
        state, params, engine=args.engine, t_end=args.t_end, steps=args.steps, dt=args.dt,
        threads=args.threads, mode=args.mode, snapshots=args.snapshots,
        outdir=Path(args.output), units=meta.get("units"), progress=not args.quiet,
        overwrite=args.overwrite, command=" ".join(["jaxsph"] + list(args.argv)),
        restart=bool(meta.get("restart")), log=args.log, time_end=time_end,
        output_precision=args.output_precision,
    )
    c = result.conservation
    print(f"{result.n_steps} steps ({result.updates} particle updates) to t = {result.t:.6g} "
          f"in {result.wall:.2f} s ({args.engine} engine, {params.integrator}); "
          f"energy drift {c['energy_drift']:.2e}, "
          f"momentum change {c['momentum_change']:.2e}; snapshots in {args.output}")
    return EXIT_OK


def cmd_validate(args) -> int:
    """Run cases to their end times and check them against the exact solutions."""
    from jaxsph import validate

    if args.snapshot:
        return _validate_snapshot(args)
    if args.case_name:
        raise UsageError("--case names the case of a --snapshot; give the CASE to run as "
                         "the argument")
    if args.all:
        engines = validate.ENGINES if args.engine is None else (args.engine,)
        ok = validate.validate_all(Path(args.output), size=args.size, progress=not args.quiet,
                                   results_md=Path(args.results) if args.results else None,
                                   engines=engines)
        return EXIT_OK if ok else EXIT_CHECK_FAILED
    if not args.case:
        raise UsageError("give a CASE or --all")
    overrides = _parse_set(getattr(args, "set", None))
    report = validate.validate_case(args.case, engine=args.engine or "jax", size=args.size,
                                    outdir=Path(args.output), threads=args.threads,
                                    mode=args.mode, progress=not args.quiet, **overrides)
    print(report.summary())
    return EXIT_OK if report.passed else EXIT_CHECK_FAILED


def _validate_snapshot(args) -> int:
    """``validate --snapshot FILE``: gate another code's snapshot."""
    from jaxsph.validate.snapshot import validate_snapshot

    if args.all:
        raise UsageError("give --snapshot FILE or --all, not both")
    if args.case and args.case_name and args.case != args.case_name:
        raise UsageError(f"two cases given: {args.case} and --case {args.case_name}")
    if args.set:
        raise UsageError("--set changes a run's parameters; a --snapshot is not run")
    report = validate_snapshot(args.snapshot, case=args.case_name or args.case,
                               outdir=Path(args.output))
    print(report.summary())
    return EXIT_OK if report.passed else EXIT_CHECK_FAILED


#: crosscheck options that belong to --engine-cmd (with their argparse defaults).
_ENGINE_CMD_ONLY = {"one_step": False, "precision": None, "h_tolerance": None,
                    "timeout": None, "workdir": None, "integrator": None,
                    "reference_engine": None}


def _crosscheck_external(args) -> int:
    """``crosscheck --engine-cmd``: an external engine against the oracle."""
    from jaxsph.external import command, freerun, onestep
    from jaxsph.external.precision import PrecisionModel

    if args.one_step and args.free:
        raise UsageError("give --one-step or --free, not both")
    if args.steps is not None:
        raise UsageError("--steps: an external engine is compared after one step (--one-step) "
                         "or at the end time (--free)")
    for name in ("timeout",):
        val = getattr(args, name)
        if val is not None and not (math.isfinite(val) and val > 0):
            raise UsageError(f"--timeout is {val}, must be a number of seconds > 0")
    command.placeholders_of(args.engine_cmd)
    if args.report:
        from jaxsph import crosscheck

        crosscheck.check_report_path(args.report)
    model = PrecisionModel(args.precision or "float32",
                           1e-4 if args.h_tolerance is None else args.h_tolerance)
    state, params, info, meta = _load_input(args)
    label = (f"{info.name} {info.size}" if info is not None else str(args.ics))
    common = dict(model=model, threads=args.threads,
                  timeout=args.timeout or command.DEFAULT_TIMEOUT, workdir=args.workdir,
                  ics_file=args.ics, label=label)
    if args.workdir:
        Path(args.workdir).mkdir(parents=True, exist_ok=True)
    if args.free:
        if args.dt is not None:
            raise UsageError("--dt is the step of --one-step; a free run takes the engine's own "
                             "steps")
        report = freerun.run(state, params, info, meta.get("units"), args.engine_cmd,
                             t_end=args.t_end, integrator=args.integrator or "bins",
                             reference_engine=args.reference_engine or "jax",
                             progress=not args.quiet, **common)
    else:
        if args.t_end is not None:
            raise UsageError("--t-end: one step ends at t0 + dt (give --dt); --t-end is for "
                             "--free")
        if args.reference_engine is not None:
            raise UsageError("--reference-engine is for --free: the oracle takes the one step")
        if args.dt is not None and not (math.isfinite(args.dt) and args.dt > 0):
            raise UsageError(f"--dt is {args.dt}, must be a number > 0")
        report = onestep.run(state, params, info, meta.get("units"), args.engine_cmd,
                             dt=args.dt, integrator=args.integrator or "bins", **common)
    if args.report:
        report.write_json(args.report)
    print(report.summary())
    return EXIT_OK if report.passed else EXIT_CHECK_FAILED


def cmd_crosscheck(args) -> int:
    """Step-by-step comparison of the C engine (or ``--engine-cmd``) with the oracle."""
    from jaxsph import checks, crosscheck

    if args.engine_cmd:
        return _crosscheck_external(args)
    given = [k for k, default in _ENGINE_CMD_ONLY.items() if getattr(args, k) != default]
    if given:
        raise UsageError(f"--{given[0].replace('_', '-')} needs --engine-cmd")
    checks.check_run_options(t_end=args.t_end, steps=args.steps, dt=args.dt,
                             threads=args.threads)
    if args.rtol is not None and not (math.isfinite(args.rtol) and args.rtol > 0):
        raise UsageError(f"--rtol is {args.rtol}, must be finite and > 0")
    if args.report:
        crosscheck.check_report_path(args.report)
    state, params, info, _ = _load_input(args)
    steps = args.steps if args.steps is not None or args.t_end is not None else 5
    report = crosscheck.run(state, params, steps=steps, threads=args.threads,
                            mode=args.mode, lockstep=not args.free, rtol=args.rtol,
                            dt=args.dt, t_end=args.t_end, progress=not args.quiet,
                            time_end=getattr(info, "t_end", None))
    if args.report:
        report.write_json(args.report)
    print(report.summary())
    return EXIT_OK if report.passed else EXIT_CHECK_FAILED


def cmd_tasks(args) -> int:
    """One C-engine step with the task dump on, drawn as a per-thread timeline."""
    from jaxsph import timeline

    state, params, info, _ = _load_input(args)
    out = Path(args.output)
    time_end = getattr(info, "t_end", None)
    if params.integrator == "bins" and time_end is None:
        raise UsageError("an IC file's time-bin step needs a time line: use a case, or "
                         "--set integrator=global")
    stats = timeline.draw(state, params, out, threads=args.threads, mode=args.mode,
                          time_end=time_end)
    print(f"wrote {out}: {stats['ntasks']} tasks on {stats['threads']} threads, "
          f"step {stats['wall'] * 1e3:.1f} ms, efficiency {stats['efficiency']:.0%}")
    return EXIT_OK


def cmd_params(args) -> int:
    """Write a parameter file that runs a case in another code (``--format swift``)."""
    from jaxsph import cases, swift_params

    overrides = _parse_set(args.set)
    if args.snapshots < 2:
        raise UsageError(f"--snapshots is {args.snapshots}, must be >= 2")
    _, params, info = cases.build_ics(args.case, size=args.size, units=args.units,
                                      **overrides)
    out = Path(args.output or f"{args.case}_{args.size}.yml")
    stem = out.name[: -len(out.suffix)] if out.suffix else out.name
    ics = args.ics_file or f"{stem}.hdf5"
    path, mapping = swift_params.write_case_yaml(
        out, params, info, ics=ics, snapshot_basename=stem, snapshots=args.snapshots)
    build = swift_params.swift_build(params)
    t_end = mapping["TimeIntegration"]["time_end"]
    print(f"wrote {path} (SWIFT parameters for {args.case}, {info.n_particles} particles: "
          f"ICs {ics}, snapshots {stem}_NNNN.hdf5, t_end {t_end:g})")
    print(f"configure SWIFT with: {' '.join(build['configure'])}")
    print(f"run: swift {' '.join(build['flags'])} --threads 2 {path.name}")
    if float(params.h_tolerance) < swift_params.FLOAT32_H_TOLERANCE:
        print(f"note: h_tolerance = {params.h_tolerance:g} is below float32 resolution; SWIFT "
              "may fail to converge h (--set h_tolerance=1e-4 is SWIFT's default)",
              file=sys.stderr)
    return EXIT_OK


def build_parser() -> argparse.ArgumentParser:
    """Build the argument parser of every sub-command."""
    p = _Parser(prog="jaxsph", description=__doc__.splitlines()[0])
    sub = p.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    for add in (_add_cases, _add_ics, _add_params, _add_run, _add_crosscheck,
                _add_validate, _add_tasks):
        add(sub)
    return p


def _add_input(sp):
    """Add the input arguments: a CASE (or ``--ics FILE``), its size, units, overrides."""
    sp.add_argument("case", nargs="?", help="built-in case (see `jaxsph cases`)")
    sp.add_argument("--ics", metavar="FILE", help="SWIFT-format initial conditions")
    sp.add_argument("--size", choices=("ci", "full"), default="ci", help="case size")
    sp.add_argument("--units", choices=("ism",), default=None,
                    help="state the case in physical units (sedov_3d)")
    sp.add_argument("--set", action="append", metavar="NAME=VALUE",
                    help="override a run parameter (repeatable)")


def _add_engine_opts(sp):
    """Add the C engine's options and ``--quiet``."""
    sp.add_argument("--threads", type=int, default=1, help="C engine threads")
    sp.add_argument("--mode", choices=("symmetric", "deterministic"),
                    default="symmetric", help="C engine interaction mode")
    sp.add_argument("--quiet", action="store_true", help="no progress bar")


def _add_cases(sub):
    sp = sub.add_parser("cases", help="list built-in cases, sizes, end times")
    sp.set_defaults(func=cmd_cases)


def _add_ics(sub):
    sp = sub.add_parser("ics", help="write SWIFT-format initial conditions")
    sp.add_argument("case")
    sp.add_argument("--size", choices=("ci", "full"), default="ci")
    sp.add_argument("--units", choices=("ism",), default=None)
    sp.add_argument("-o", "--output", metavar="FILE")
    sp.set_defaults(func=cmd_ics)


def _add_run(sub):
    sp = sub.add_parser("run", help="run a case or IC file, writing snapshots")
    _add_input(sp)
    sp.add_argument("--engine", choices=("jax", "c"), default="jax")
    _add_engine_opts(sp)
    g = sp.add_mutually_exclusive_group()
    g.add_argument("--t-end", type=float, default=None, help="end time")
    g.add_argument("--steps", type=int, default=None, help="number of steps")
    sp.add_argument("--dt", type=float, default=None, help="fixed time step")
    sp.add_argument("--snapshots", type=int, default=2, help="snapshots incl. first and last")
    sp.add_argument("-o", "--output", default="out", metavar="DIR")
    sp.add_argument("--overwrite", action="store_true",
                    help="replace another run's series in DIR (removed first)")
    sp.add_argument("--log", metavar="FILE",
                    help="step log: one line per step (step, time, dt, smallest and largest "
                         "active bin, active particles, wake-ups), as SWIFT's timesteps.txt")
    sp.add_argument("--output-precision", choices=("float32", "float64"), default="float64",
                    help="snapshot storage (default float64): float32 writes every "
                         "floating-point particle dataset except Coordinates as 32-bit "
                         "floats (rounded to nearest), as SWIFT does; such a snapshot is no "
                         "restart file (--ics reads it as initial conditions)")
    sp.set_defaults(func=cmd_run)


def _add_crosscheck(sub):
    sp = sub.add_parser("crosscheck", help="C engine against the oracle, step by step")
    _add_input(sp)
    _add_engine_opts(sp)
    sp.add_argument("--steps", type=int, default=None,
                    help="steps to compare (default 5, or all steps to --t-end)")
    sp.add_argument("--t-end", type=float, default=None, help="run to this time")
    g = sp.add_mutually_exclusive_group()
    g.add_argument("--lockstep", action="store_true", default=True,
                   help="give the C engine the oracle's state before every step (default)")
    g.add_argument("--free", action="store_true", help="independent trajectories")
    sp.add_argument("--rtol", type=float, default=None,
                    help="tolerance (default 1e-10 lockstep, 1e-8 divergence report free)")
    sp.add_argument("--dt", type=float, default=None,
                    help="fixed time step (with --engine-cmd: the one step's size; default "
                         "half the ICs' smallest CFL step)")
    sp.add_argument("--report", metavar="FILE.json")
    ext = sp.add_argument_group(
        "external engine", "check another SPH code (docs/validating-your-code.md): it reads "
        "the suite's ICs and writes SWIFT-format snapshots")
    ext.add_argument("--engine-cmd", metavar="CMD",
                     help="shell command with placeholders {ics} {out} {params} {t_begin} "
                          "{t_end} {dt} {threads}; one step by default, --free for a run to "
                          "the end time")
    ext.add_argument("--one-step", action="store_true",
                     help="one step of --dt from the ICs against the oracle's (default)")
    ext.add_argument("--precision", choices=("float32", "float64"), default=None,
                     help="the engine's floating-point precision (default float32)")
    ext.add_argument("--h-tolerance", type=float, default=None, metavar="TOL",
                     help="the engine's relative h tolerance (default 1e-4, SWIFT's)")
    ext.add_argument("--integrator", choices=("bins", "global"), default=None,
                     help="how the engine steps (default bins, as SWIFT): --free runs the "
                          "oracle with it; it also sets what the snapshot's Velocities are")
    ext.add_argument("--reference-engine", choices=("jax", "c"), default=None,
                     help="--free: the suite's engine for the reference run (default jax)")
    ext.add_argument("--timeout", type=float, default=None, metavar="S",
                     help="wall-clock limit of the engine's run, s (default 3600)")
    ext.add_argument("--workdir", metavar="DIR",
                     help="keep the ICs, parameter file, snapshots and engine.log there "
                          "(default a temporary directory)")
    sp.set_defaults(func=cmd_crosscheck)


def _add_validate(sub):
    sp = sub.add_parser("validate", help="run a case and check it against the exact solution")
    sp.add_argument("case", nargs="?")
    sp.add_argument("--snapshot", metavar="FILE",
                    help="gate this SWIFT-format snapshot of any code (at the case's end "
                         "time) instead of running the case")
    sp.add_argument("--case", dest="case_name", metavar="CASE",
                    help="with --snapshot: the case (default: recognised from the file)")
    sp.add_argument("--all", action="store_true",
                    help="every case on both engines (or on --engine only)")
    sp.add_argument("--engine", choices=("jax", "c"), default=None,
                    help="engine (default jax; with --all both)")
    sp.add_argument("--size", choices=("ci", "full"), default="ci")
    _add_engine_opts(sp)
    sp.add_argument("-o", "--output", default="validation_out", metavar="DIR")
    sp.add_argument("--results", metavar="FILE.md", help="with --all: write a results table")
    sp.add_argument("--set", action="append", metavar="NAME=VALUE",
                    help="run parameter of the case (e.g. integrator=global); the gates are "
                         "those of its integrator")
    sp.set_defaults(func=cmd_validate)


def _add_tasks(sub):
    sp = sub.add_parser("tasks", help="draw one C-engine step's task timeline")
    _add_input(sp)
    _add_engine_opts(sp)
    sp.add_argument("-o", "--output", default="timeline.png", metavar="FILE.png")
    sp.set_defaults(func=cmd_tasks)


def _add_params(sub):
    sp = sub.add_parser("params", help="write another code's parameter file for a case "
                                       "(--format swift)")
    sp.add_argument("case")
    sp.add_argument("--size", choices=("ci", "full"), default="ci")
    sp.add_argument("--units", choices=("ism",), default=None)
    sp.add_argument("--format", choices=("swift",), required=True,
                    help="the code: swift (a SWIFT parameter file, YAML)")
    sp.add_argument("-o", "--output", metavar="FILE.yml",
                    help="default CASE_SIZE.yml; the snapshots are named after it")
    sp.add_argument("--ics-file", metavar="FILE.hdf5",
                    help="the IC file SWIFT reads (default: the output's name, .hdf5)")
    sp.add_argument("--snapshots", type=int, default=2,
                    help="snapshots incl. first (t = 0) and last (t_end)")
    sp.add_argument("--set", action="append", metavar="NAME=VALUE",
                    help="override a run parameter of the case (repeatable)")
    sp.set_defaults(func=cmd_params)


def main(argv=None) -> int:
    """Entry point of the ``jaxsph`` program."""
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
        args.argv = list(sys.argv[1:] if argv is None else argv)
        if not getattr(args, "command", None):
            parser.print_help()
            return EXIT_USAGE
        if getattr(args, "threads", 1) < 1:
            raise UsageError(f"--threads is {args.threads}, must be >= 1")
        return args.func(args)
    except UsageError as exc:
        print(f"jaxsph: error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except ExternalEngineError as exc:     # the message, then the engine's stderr tail
        print(f"jaxsph: error: {' '.join(str(exc).split())}", file=sys.stderr)
        if exc.stderr_tail:
            print("  the engine's stderr ends:", file=sys.stderr)
            print("\n".join("  | " + line for line in exc.stderr_tail.splitlines()),
                  file=sys.stderr)
        return EXIT_USAGE
    except (ValueError, KeyError, FileNotFoundError, OSError) as exc:
        msg = exc.args[0] if isinstance(exc, KeyError) and exc.args else exc
        print(f"jaxsph: error: {' '.join(str(msg).split())}", file=sys.stderr)
        return EXIT_USAGE
    except MemoryError as exc:  # bad input too large for this machine
        print(f"jaxsph: error: out of memory{': ' + str(exc) if str(exc) else ''}",
              file=sys.stderr)
        return EXIT_USAGE
    except RuntimeError as exc:  # a numerical failure of a run (e.g. h did not converge)
        print(f"jaxsph: failed: {' '.join(str(exc).split())}", file=sys.stderr)
        return EXIT_CHECK_FAILED
    except KeyboardInterrupt:
        print("jaxsph: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
