"""The external engine's command line (``jaxsph crosscheck --engine-cmd``).

The template is a shell command with placeholders that the suite fills in
(`PLACEHOLDERS`), each value shell-quoted. `run_engine` runs it with a time limit and
turns every failure (non-zero exit, time-out, a program that is not there) into an
`ExternalEngineError` that carries the tail of the program's stderr; `find_snapshot`
finds the snapshot the program wrote at a given time.
"""

from __future__ import annotations

import os
import shlex
import string
import subprocess
import time
from pathlib import Path

import numpy as np

from jaxsph.checks import InputError

#: The placeholders of an engine command, and what the suite puts there.
PLACEHOLDERS = {
    "ics": "the initial conditions the suite wrote (SWIFT format)",
    "out": "an empty directory for the engine's snapshots",
    "params": "a SWIFT parameter file for the run (ICs, end time, steps, output into {out})",
    "t_begin": "the start time (the ICs' time)",
    "t_end": "the end time of the run",
    "dt": "the fixed step of a one-step check (also the run's dt_min = dt_max)",
    "threads": "the --threads value",
}
#: Lines of the engine's stderr shown with an error.
STDERR_TAIL_LINES = 15
#: Default wall-clock limit of one engine run, s.
DEFAULT_TIMEOUT = 3600.0


class ExternalEngineError(InputError):
    """The external engine failed: a bad exit, a time-out, no snapshot, an unreadable one.

    Attributes
    ----------
    stderr_tail : str
        The last `STDERR_TAIL_LINES` lines of the program's stderr ("" if none).
    """

    def __init__(self, message: str, stderr_tail: str = "", field=None, particle_id=None):
        super().__init__(message, field=field, particle_id=particle_id)
        self.stderr_tail = stderr_tail


def placeholders_of(template: str) -> set[str]:
    """Return the placeholder names of ``template``, checked against `PLACEHOLDERS`."""
    try:
        names = {name for _, name, spec, conv in string.Formatter().parse(template)
                 if name is not None}
    except ValueError as err:
        raise InputError(f"--engine-cmd {template!r}: {err} (write a literal brace as {{{{ or "
                         "}})", field="engine_cmd") from None
    unknown = sorted(n for n in names if n not in PLACEHOLDERS)
    if "" in names or unknown:
        raise InputError(f"--engine-cmd: unknown placeholder(s) "
                         f"{', '.join('{' + n + '}' for n in unknown) or '{}'}; known: "
                         f"{', '.join('{' + n + '}' for n in PLACEHOLDERS)}", field="engine_cmd")
    if not names & {"ics", "params"}:
        raise InputError("--engine-cmd must contain {ics} or {params}: the engine has to read "
                         "the initial conditions the suite writes", field="engine_cmd")
    if not names & {"out", "params"}:
        raise InputError("--engine-cmd must contain {out} or {params}: the engine has to write "
                         "its snapshots where the suite reads them", field="engine_cmd")
    return names


def render(template: str, values: dict) -> str:
    """Return ``template`` with every placeholder replaced by its shell-quoted value."""
    placeholders_of(template)
    text = {k: shlex.quote(_text(v)) for k, v in values.items()}
    return template.format(**text)


def _text(value) -> str:
    if isinstance(value, float):
        return repr(value)
    return os.fspath(value) if isinstance(value, os.PathLike) else str(value)


def _tail(text: str, lines: int = STDERR_TAIL_LINES) -> str:
    return "\n".join(text.rstrip().splitlines()[-lines:])


def run_engine(command: str, workdir, timeout: float = DEFAULT_TIMEOUT) -> float:
    """Run the rendered engine command through ``/bin/sh`` in the current directory.

    Relative paths in the command are the caller's; its stdout goes to
    ``workdir/engine.log``.

    Returns
    -------
    float
        Its wall time in seconds.

    Raises
    ------
    ExternalEngineError
        On a time-out, a non-zero exit status (127: not found) or a signal, with the
        tail of its stderr.
    """
    start = time.perf_counter()
    log = Path(workdir) / "engine.log"
    try:
        with open(log, "w") as out:
            proc = subprocess.run(["/bin/sh", "-c", command], stdout=out,
                                  stderr=subprocess.PIPE, text=True, errors="replace",
                                  timeout=timeout)
    except subprocess.TimeoutExpired as err:
        tail = _tail(err.stderr.decode("utf-8", "replace") if isinstance(err.stderr, bytes)
                     else (err.stderr or ""))
        raise ExternalEngineError(f"the engine command timed out after {timeout:g} s "
                                  f"(--timeout): {command}", tail) from None
    wall = time.perf_counter() - start
    if proc.returncode != 0:
        tail = _tail(proc.stderr or "")
        if proc.returncode == 127:
            what = "exited with status 127 (command not found?)"
        elif proc.returncode < 0 or proc.returncode > 128:
            sig = -proc.returncode if proc.returncode < 0 else proc.returncode - 128
            what = f"was killed by signal {sig} (status {proc.returncode})"
        else:
            what = f"exited with status {proc.returncode}"
        raise ExternalEngineError(f"the engine command {what}: {command}", tail)
    return wall


def snapshot_times(out_dir) -> list[tuple[float, Path]]:
    """``(Time, path)`` of every readable HDF5 snapshot under ``out_dir``, sorted by time."""
    import h5py

    found = []
    for path in sorted(Path(out_dir).rglob("*.hdf5")):
        try:
            with h5py.File(path, "r") as f:
                t = float(np.asarray(f["Header"].attrs["Time"]).reshape(-1)[0])
                if "PartType0" not in f:
                    continue
        except (OSError, KeyError, ValueError, TypeError, IndexError, RuntimeError):
            continue    # not a snapshot (a restart dump, a log, a half-written file)
        found.append((t, path))
    return sorted(found, key=lambda tp: (tp[0], str(tp[1])))


def find_snapshot(out_dir, t: float, span: float, stderr_tail: str = "") -> Path:
    """Return the snapshot under ``out_dir`` at time ``t`` (within 1e-9 of ``span``).

    Raises
    ------
    ExternalEngineError
        No snapshot, or none at ``t`` (listing the times found).
    """
    found = snapshot_times(out_dir)
    if not found:
        raise ExternalEngineError(f"the engine wrote no snapshot under {out_dir} (a SWIFT-format "
                                  "HDF5 file with /Header Time and /PartType0)", stderr_tail)
    tol = 1e-9 * max(abs(span), abs(t), np.finfo(float).tiny)
    at = [p for ti, p in found if abs(ti - t) <= tol]
    if not at:
        times = ", ".join(f"{ti:.9g}" for ti, _ in found[-6:])
        raise ExternalEngineError(f"the engine wrote no snapshot at t = {t:.9g} under {out_dir}; "
                                  f"snapshot times found: {times}", stderr_tail)
    return at[-1]
