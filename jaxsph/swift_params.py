"""SWIFT parameter files for the built-in cases (``docs/validating-your-code.md``).

`swift_parameters` maps a run's `Params` (and its `CaseInfo`) to the sections of a
SWIFT parameter file, with SWIFT's own parameter names; `swift_build` says what SWIFT
fixes when it is configured (scheme, kernel, dimension, adiabatic index) and which
run-time flags match the run; `swift_comments` explains every value in the words of
the YAML file; `write_swift_yaml` writes the file atomically with a tiny emitter for
nested dicts of scalars (no YAML library needed). `write_case_yaml` does all of it.

SWIFT sources the names come from (SWIFTSIM/SWIFT): ``examples/parameter_example.yml``
(every section), ``src/hydro_properties.c`` (``SPH:resolution_eta``, ``CFL_condition``,
``h_tolerance`` default 1e-4, ``h_max``, ``max_volume_change``,
``max_ghost_iterations`` > 10), ``src/hydro/Minimal/hydro_parameters.h``
(``SPH:viscosity_alpha``; beta = 3 is the compile-time ``const_viscosity_beta``),
``src/engine.c`` / ``src/engine_config.c`` (dt_min >= the time line's tick, dt_min <=
dt_max <= time_end - time_begin), ``src/timestep.h`` (the step is a float32 before it
is put on the time line) and ``swift.c`` (a snapshot of the start-up state, and a
final snapshot at time_end).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np

from jaxsph import checks
from jaxsph import units as units_mod
from jaxsph.files import write_text

#: Sections of a SWIFT parameter file, in the order they are written.
SECTIONS = ("MetaData", "InternalUnitSystem", "TimeIntegration", "Snapshots",
            "Statistics", "SPH", "InitialConditions")

#: SWIFT's defaults where jaxsph's differ (``src/hydro_properties.c``).
SWIFT_H_TOLERANCE = 1e-4
#: Ticks on SWIFT's integer time line (``src/timeline.h``: 2^(num_time_bins + 1)).
SWIFT_TIMELINE_TICKS = 2 ** 57
#: dt_min written for jaxsph's dt_min = 0 (no floor), as a fraction of the run:
#: SWIFT needs dt_min >= one tick, (time_end - time_begin) / 2^57 (2^56 in older
#: versions); 2^-50 of the run is above that in every version.
DT_MIN_FRACTION = 2.0 ** -50
#: Below this h_tolerance the Newton iteration cannot converge in float32.
FLOAT32_H_TOLERANCE = 1e-6
#: SWIFT's parameter parser reads lines of at most this many characters.
MAX_LINE = 255

#: ``--with-kernel`` of SWIFT's configure, per jaxsph kernel.
SWIFT_KERNELS = {"cubic_spline": "cubic-spline", "wendland_c2": "wendland-C2"}
#: ``--with-adiabatic-index`` choices of SWIFT's configure.
SWIFT_GAMMAS = {"5/3": 5.0 / 3.0, "7/5": 7.0 / 5.0, "4/3": 4.0 / 3.0, "2": 2.0}


def _fin(name: str, value) -> float:
    val = float(value)
    if not math.isfinite(val):
        raise checks.InputError(f"{name} is {val!r}, must be finite", field=name)
    return val


def swift_gamma(gamma) -> str:
    """Return SWIFT's ``--with-adiabatic-index`` for ``gamma``, or raise `InputError`."""
    g = float(gamma)
    for text, val in SWIFT_GAMMAS.items():
        if abs(g - val) <= 1e-12 * val:
            return text
    raise checks.InputError(
        f"gamma is {checks.fmt(g)}: SWIFT's adiabatic index is a configure-time choice "
        f"(--with-adiabatic-index= {', '.join(SWIFT_GAMMAS)}), not {checks.fmt(g)}",
        field="gamma")


def swift_build(params) -> dict:
    """Say what SWIFT must be configured and run with to run ``params``.

    Parameters
    ----------
    params : Params
        The run parameters.

    Returns
    -------
    dict
        ``configure``: the ``./configure`` options (list of str); ``flags``: the
        ``swift`` run-time flags (list of str): ``--hydro``, ``--limiter`` when the
        run uses the time-step limiter, ``--drift-all`` (jaxsph drifts every particle
        at every step, ``timebins.md`` §9).

    Raises
    ------
    InputError
        For a kernel or adiabatic index SWIFT cannot be configured with.
    """
    kernel = str(params.kernel)
    if kernel not in SWIFT_KERNELS:
        raise checks.InputError(f"kernel is {kernel!r}: SWIFT's kernels here are "
                                f"{', '.join(SWIFT_KERNELS)}", field="kernel")
    configure = ["--with-hydro=minimal", f"--with-kernel={SWIFT_KERNELS[kernel]}",
                 f"--with-hydro-dimension={int(params.dim)}",
                 "--with-equation-of-state=ideal-gas",
                 f"--with-adiabatic-index={swift_gamma(params.gamma)}"]
    flags = ["--hydro"]
    if int(params.limiter):
        flags.append("--limiter")
    flags.append("--drift-all")
    return {"configure": configure, "flags": flags}


def swift_fixed_step(dt, t_begin: float = 0.0) -> float:
    """Return the largest step <= ``dt`` that SWIFT takes exactly from ``t_begin``.

    A power of two (2^-k): with ``time_end = t_begin + step``, ``dt_min = dt_max =
    step``, SWIFT's float32 step and its tick arithmetic are then exact (for
    ``t_begin = 0``), so one step of every particle in one bin ends at ``time_end``.

    Parameters
    ----------
    dt : float
        The step wanted (> 0, finite).
    t_begin : float
        The start time; the step is also checked with `check_fixed_step`.

    Returns
    -------
    float
        ``2 ** floor(log2(dt))``, halved until `check_fixed_step` accepts it.
    """
    dt = _fin("dt", dt)
    if dt <= 0:
        raise checks.InputError(f"dt is {checks.fmt(dt)}, must be > 0", field="dt")
    step = 2.0 ** math.floor(math.log2(dt))
    for _ in range(64):
        try:
            check_fixed_step(t_begin, t_begin + step, step)
            return step
        except checks.InputError:
            step /= 2.0
    raise checks.InputError(f"dt is {checks.fmt(dt)}: no power-of-two step from t = "
                            f"{checks.fmt(t_begin)} is exact on SWIFT's time line", field="dt")


def check_fixed_step(t_begin: float, t_end: float, dt: float) -> int:
    """Check that SWIFT with ``dt_min = dt_max = dt`` takes steps of exactly ``dt``.

    Follows SWIFT's arithmetic (``src/timestep.h``: ``get_part_timestep``,
    ``make_integer_timestep``): the step is a float32, compared with dt_min in double,
    converted to ticks by truncation and rounded down to a power of two of ticks.

    Returns
    -------
    int
        The number of steps from ``t_begin`` to ``t_end`` (a power of two).

    Raises
    ------
    InputError
        If (t_end - t_begin) / dt is not a power of two, if float32(dt) < dt (SWIFT
        would stop: "wants a time-step below dt_min"), or if the truncation to ticks
        puts the step in the bin below.
    """
    span = float(t_end) - float(t_begin)
    dt = float(dt)
    if not (span > 0 and dt > 0 and dt <= span):
        raise checks.InputError(f"dt is {checks.fmt(dt)}, must be > 0 and <= time_end - "
                                f"time_begin = {checks.fmt(span)}", field="dt")
    ratio = span / dt
    k = round(math.log2(ratio))
    if abs(ratio - 2.0 ** k) > 1e-9 * 2.0 ** k:
        good = span / 2.0 ** math.ceil(math.log2(ratio))
        raise checks.InputError(
            f"dt is {checks.fmt(dt)}: SWIFT's steps are (time_end - time_begin)/2^k, so a "
            f"fixed step of {checks.fmt(span)} / {checks.fmt(ratio)} is rounded down; use "
            f"dt = {checks.fmt(good)}", field="dt")
    dt32 = float(np.float32(dt))
    if dt32 < dt:
        raise checks.InputError(
            f"dt is {checks.fmt(dt)}: SWIFT takes the step as a float32, {dt32!r}, below "
            f"dt_min = {checks.fmt(dt)} (SWIFT stops: 'wants a time-step below dt_min'); "
            f"use a power of two, e.g. {checks.fmt(2.0 ** math.floor(math.log2(dt)))}",
            field="dt")
    base = span / SWIFT_TIMELINE_TICKS
    ticks = int(dt32 * (1.0 / base))
    want = SWIFT_TIMELINE_TICKS >> k
    if ticks < want:
        raise checks.InputError(
            f"dt is {checks.fmt(dt)}: on SWIFT's time line it is {ticks} ticks, short of "
            f"the {want} of one step (SWIFT would take the bin below); use a power of two "
            "for dt and time_end - time_begin", field="dt")
    return 2 ** k


def _check_name(key: str, value: str) -> str:
    text = str(value)
    if (not text or text != text.strip() or any(c in text for c in "#:\n\r\t")
            or " " in text):
        raise checks.InputError(
            f"{key} is {text!r}: SWIFT's parameter parser takes a value without spaces, "
            "'#' or ':'", field=key)
    return text


def swift_parameters(params, info=None, *, t_begin: float = 0.0, t_end: float | None = None,
                     ics="ics.hdf5", snapshot_basename: str = "snapshot", output_dir=".",
                     units=None, dt_min: float | None = None, dt_max: float | None = None,
                     snapshots: int = 2, delta_time: float | None = None,
                     statistics_delta_time: float | None = None,
                     run_name: str | None = None) -> dict:
    """Map a run to the sections of a SWIFT parameter file.

    Parameters
    ----------
    params : Params
        The run parameters (eta, cfl, h_tolerance, alpha, dt_min, dt_max, ...).
    info : CaseInfo, optional
        The case: its end time and units are the defaults of ``t_end`` and ``units``.
    t_begin, t_end : float
        ``TimeIntegration:time_begin``/``time_end`` (``t_end`` defaults to the case's).
    ics : str or path
        ``InitialConditions:file_name`` (relative to where SWIFT runs, or absolute).
    snapshot_basename : str
        ``Snapshots:basename``: SWIFT writes ``<basename>_NNNN.hdf5``.
    output_dir : str or path
        ``Snapshots:subdir`` (left out for ``"."``); SWIFT creates it.
    units : None, str or UnitSystem
        Code units (default: the case's, else cgs): ``InternalUnitSystem``.
    dt_min, dt_max : float, optional
        ``TimeIntegration:dt_min``/``dt_max``; default from ``params``. Equal values
        are a fixed step (every particle in one bin, e.g. a one-step check with
        ``t_end = t_begin + dt``), checked with `check_fixed_step`.
    snapshots : int
        Number of snapshots including the first and the last (>= 2): SWIFT writes
        ``_0000`` at ``t_begin`` (the start-up state) and ``_{snapshots-1}`` at
        ``t_end`` (its final snapshot); ``Snapshots:delta_time`` is set so that the
        others fall evenly between them and none is scheduled at ``t_end`` itself.
    delta_time : float, optional
        ``Snapshots:delta_time`` given directly (``snapshots`` is then ignored).
    statistics_delta_time : float, optional
        ``Statistics:delta_time`` (default (t_end - t_begin) / 100).
    run_name : str, optional
        ``MetaData:run_name``.

    Returns
    -------
    dict
        ``{section: {name: value}}`` in the order of `SECTIONS`; values are int,
        float or str.

    Raises
    ------
    InputError
        For what SWIFT cannot run: one global step (``integrator = global``) unless
        the step is fixed, an absolute ``h_min`` > 0, ``max_h_iterations`` <= 10,
        a kernel or gamma SWIFT is not configured with, an inexact fixed step, or
        times out of order.
    """
    params.check()
    swift_build(params)                     # kernel and gamma are SWIFT choices
    if t_end is None:
        if info is None:
            raise checks.InputError("t_end is required when no case is given", field="t_end")
        t_end = info.t_end
    t_begin, t_end = _fin("t_begin", t_begin), _fin("t_end", t_end)
    span = t_end - t_begin
    if not span > 0:
        raise checks.InputError(f"t_end is {checks.fmt(t_end)}, must be > t_begin = "
                                f"{checks.fmt(t_begin)}", field="t_end")
    system = units_mod.unit_system(units if units is not None else getattr(info, "units", None))

    lo = float(params.dt_min) if dt_min is None else _fin("dt_min", dt_min)
    hi = float(params.dt_max) if dt_max is None else float(dt_max)
    hi = min(hi, span)                      # SWIFT: dt_max <= time_end - time_begin
    if lo <= 0:
        lo = span * DT_MIN_FRACTION
    if lo > hi:
        raise checks.InputError(f"dt_min is {checks.fmt(lo)}, must be <= dt_max = "
                                f"{checks.fmt(hi)}", field="dt_min")
    fixed = lo == hi
    if fixed:
        check_fixed_step(t_begin, t_end, hi)
    elif params.integrator == "global":
        raise checks.InputError(
            "integrator is 'global': SWIFT has no global time step (its particles are "
            "always on time bins); use integrator = bins, or a fixed step (dt_min = "
            "dt_max, every particle in one bin)", field="integrator")
    if float(params.h_min) > 0:
        raise checks.InputError(
            f"h_min is {checks.fmt(params.h_min)}: SWIFT has no absolute minimal smoothing "
            "length (SPH:h_min_ratio is relative to the gravitational softening); use "
            "h_min = 0", field="h_min")
    if int(params.max_h_iterations) <= 10:
        raise checks.InputError(
            f"max_h_iterations is {params.max_h_iterations}: SWIFT needs "
            "SPH:max_ghost_iterations > 10", field="max_h_iterations")

    if delta_time is None:
        if isinstance(snapshots, bool) or not isinstance(snapshots, (int, np.integer)) \
                or snapshots < 2:
            raise checks.InputError(f"snapshots is {snapshots!r}, must be an integer >= 2",
                                    field="snapshots")
        # Two snapshots: SWIFT's start-up and final ones; the next scheduled output
        # (t_begin + 2 span) never comes. More: evenly spaced, the last scheduled one
        # just after t_end, so that t_end is written once (by the final snapshot).
        delta_time = 2.0 * span if snapshots == 2 else span / (snapshots - 1) * (1 + 1e-9)
    delta_time = _fin("delta_time", delta_time)
    if delta_time <= 0:
        raise checks.InputError(f"delta_time is {checks.fmt(delta_time)}, must be > 0",
                                field="delta_time")
    stats = span / 100.0 if statistics_delta_time is None else _fin(
        "statistics_delta_time", statistics_delta_time)

    name = run_name or (f"jaxsph {info.name} ({info.size}, {info.n_particles} particles)"
                        if info is not None else "jaxsph run")
    snaps = {"basename": _check_name("Snapshots:basename", snapshot_basename)}
    subdir = str(output_dir)
    if subdir not in ("", "."):
        snaps["subdir"] = _check_name("Snapshots:subdir", subdir)
    snaps.update(time_first=t_begin, delta_time=delta_time)
    sph = {"resolution_eta": float(params.eta), "CFL_condition": float(params.cfl),
           "h_tolerance": float(params.h_tolerance),
           "max_volume_change": float(params.max_volume_change),
           "max_ghost_iterations": int(params.max_h_iterations),
           "viscosity_alpha": float(params.alpha)}
    if math.isfinite(float(params.h_max)):
        sph["h_max"] = float(params.h_max)
    return {
        "MetaData": {"run_name": name.replace(":", " ").replace("#", " ")},
        "InternalUnitSystem": {
            "UnitMass_in_cgs": system.mass, "UnitLength_in_cgs": system.length,
            "UnitVelocity_in_cgs": system.length / system.time,
            "UnitCurrent_in_cgs": system.current, "UnitTemp_in_cgs": system.temperature},
        "TimeIntegration": {"time_begin": t_begin, "time_end": t_end,
                            "dt_min": lo, "dt_max": hi},
        "Snapshots": snaps,
        "Statistics": {"time_first": t_begin, "delta_time": stats},
        "SPH": sph,
        "InitialConditions": {"file_name": _check_name("InitialConditions:file_name", ics),
                              "periodic": 1},
    }


def swift_comments(params, mapping: Mapping,
                   file_name: str = "THIS_FILE.yml") -> dict[str, list[str]]:
    """Return comments for the values of ``mapping``, by ``"Section:name"`` (``""``: header).

    Says where a value comes from and where it differs from SWIFT's default or from
    jaxsph's own parameter (``dt_max = inf``, ``dt_min = 0``, ``h_tolerance``).
    """
    ti, sph = mapping["TimeIntegration"], mapping["SPH"]
    span = ti["time_end"] - ti["time_begin"]
    out: dict[str, list[str]] = {}
    build = swift_build(params)
    snaps = mapping["Snapshots"]
    out[""] = [
        "SWIFT fixes these when it is configured (they are not parameters of this file):",
        "  ./configure " + " ".join(build["configure"][:3]),
        "              " + " ".join(build["configure"][3:]),
        "  (Minimal SPH: viscosity beta = 3 is the compile-time const_viscosity_beta;",
        "  the kernel, the dimension and the adiabatic index are compile-time too.)",
        "Run it with:  swift " + " ".join(build["flags"]) + f" --threads 2 {file_name}",
        "  --limiter: the run uses the time-step limiter (jaxsph limiter = "
        f"{int(params.limiter)});",
        "  --drift-all: jaxsph drifts every particle at every step (timebins.md section 9).",
        f"SWIFT writes {snaps['basename']}_0000.hdf5 (start-up state, t = time_begin) and its"
        " last snapshot at time_end.",
    ]
    out["InternalUnitSystem:UnitVelocity_in_cgs"] = [
        "SWIFT's unit of time is UnitLength / UnitVelocity (the ICs' /Units group is",
        "read and converted to these units)."]
    note = []
    if float(params.dt_max) >= span:
        note.append(f"jaxsph dt_max = {checks.fmt(params.dt_max)}; SWIFT needs dt_max <= "
                    "time_end - time_begin,")
        note.append("and a step of the whole run is the longest bin either way.")
    if ti["dt_min"] == ti["dt_max"]:
        note.append("dt_min = dt_max: a fixed step, every particle in one bin (SWIFT has no")
        note.append("global step; this is its nearest). SWIFT stops if a particle wants less.")
    else:
        note.append("SWIFT rounds dt_max down to (time_end - time_begin)/2^k, as jaxsph does.")
    out["TimeIntegration:dt_max"] = note
    if float(params.dt_min) <= 0 and ti["dt_min"] != ti["dt_max"]:
        out["TimeIntegration:dt_min"] = [
            "jaxsph dt_min = 0 (no floor); SWIFT needs dt_min >= one tick of its time line,",
            "(time_end - time_begin)/2^57: 2^-50 of the run. SWIFT stops if a particle",
            "wants a shorter step."]
    out["Snapshots:delta_time"] = [
        "The start-up snapshot is _0000; the final one (at time_end) is written by SWIFT at",
        "the end of the run, so no scheduled output falls on time_end itself."]
    tol = sph["h_tolerance"]
    htext = [f"jaxsph h_tolerance = {checks.fmt(tol)} (the case's); SWIFT's default is "
             f"{checks.fmt(SWIFT_H_TOLERANCE)}."]
    if tol < FLOAT32_H_TOLERANCE:
        htext += ["SWIFT solves for h in float32: a tolerance below ~1e-6 may not converge",
                  "('Smoothing length failed to converge'). jaxsph params --set "
                  "h_tolerance=1e-4",
                  "gives SWIFT's default, what the gates for external codes are set for."]
    out["SPH:h_tolerance"] = htext
    out["SPH:viscosity_alpha"] = ["Minimal SPH reads alpha at run time (beta = 3 is fixed)."]
    out["SPH:max_ghost_iterations"] = ["jaxsph max_h_iterations (SWIFT's default 30)."]
    if "h_max" not in sph:
        out["SPH:max_volume_change"] = ["(h_max is left out: jaxsph h_max = inf, SWIFT's "
                                        "default FLT_MAX.)"]
    out["InitialConditions:periodic"] = ["Every jaxsph case is a periodic box."]
    return out


def _scalar(key: str, value) -> str:
    if isinstance(value, (bool, np.bool_)):
        return "1" if value else "0"
    if isinstance(value, (int, np.integer)):
        return str(int(value))
    if isinstance(value, (float, np.floating)):
        val = float(value)
        if not math.isfinite(val):
            raise checks.InputError(f"{key} is {val!r}: SWIFT needs a finite number",
                                    field=key)
        text = repr(val)
        mant, e, exp = text.partition("e")
        if e and "." not in mant:       # YAML reads 1.0e-12 as a float, not 1e-12
            text = f"{mant}.0e{exp}"
        return text
    if isinstance(value, str):
        return _check_name(key, value) if key != "MetaData:run_name" else value
    raise checks.InputError(f"{key} is {value!r}: a SWIFT parameter is a number or a "
                            "string", field=key)


def swift_yaml_text(mapping: Mapping, comments: Mapping | None = None,
                    header: Sequence[str] = ()) -> str:
    """Return the YAML text of ``mapping`` (``{section: {name: scalar}}``).

    Comments are written on lines of their own (``# ...``) above the value they
    explain; ``comments[""]`` and ``header`` go at the top. Every line is at most
    `MAX_LINE` characters (SWIFT's parser reads lines of 256).
    """
    comments = dict(comments or {})
    lines = [f"# {h}" if h else "#" for h in header]
    lines += [f"# {c}" for c in comments.get("", ())]
    for section, values in mapping.items():
        if not isinstance(values, Mapping):
            raise checks.InputError(f"section {section} is {values!r}, must be a mapping",
                                    field=section)
        lines.append("")
        lines.append(f"{section}:")
        width = max((len(k) for k in values), default=0)
        for key, value in values.items():
            full = f"{section}:{key}"
            for c in comments.get(full, ()):
                lines.append(f"  # {c}")
            lines.append(f"  {key}:{' ' * (width - len(key) + 1)}{_scalar(full, value)}")
    for line in lines:
        if len(line) > MAX_LINE:
            raise checks.InputError(f"line {line[:40]!r}... is {len(line)} characters, SWIFT "
                                    f"reads at most {MAX_LINE}", field="yaml")
    return "\n".join(lines) + "\n"


def write_swift_yaml(path, mapping: Mapping, comments: Mapping | None = None,
                     header: Sequence[str] = ()) -> Path:
    """Write ``mapping`` as a SWIFT parameter file, atomically (temporary file + rename).

    Returns
    -------
    Path
        ``path``.
    """
    return write_text(path, swift_yaml_text(mapping, comments, header))


def write_case_yaml(path, params, info=None, **kwargs) -> tuple[Path, dict]:
    """Write a run's SWIFT parameter file: `swift_parameters`, `swift_comments`, `write_swift_yaml`.

    Parameters
    ----------
    path : str or path
        The ``.yml`` file.
    params, info, **kwargs
        As `swift_parameters`.

    Returns
    -------
    (Path, dict)
        The file and the mapping written.
    """
    mapping = swift_parameters(params, info, **kwargs)
    what = (f"case {info.name}, size {info.size}, {info.n_particles} particles, dim "
            f"{info.dim}, units {info.units.name}" if info is not None else "a jaxsph run")
    header = [f"SWIFT parameter file for {what}.",
              "Written by jaxsph (jaxsph params CASE --format swift; "
              "docs/validating-your-code.md)."]
    comments = swift_comments(params, mapping, Path(path).name)
    return write_swift_yaml(path, mapping, comments, header), mapping
