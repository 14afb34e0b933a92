"""One run of an external engine: write its inputs, run the command, read its snapshot."""

from __future__ import annotations

import dataclasses
from pathlib import Path

from jaxsph.external import command as cmd
from jaxsph.external.match import align


@dataclasses.dataclass
class EngineRun:
    """What one external run gave back.

    Attributes
    ----------
    command : str
        The command as run.
    wall : float
        Its wall time, s.
    snapshot : jaxsph.hdf5.external.ExternalSnapshot
        Its snapshot at the end time, in the ICs' units.
    fields : dict of ndarray
        The snapshot's fields in the order of the ICs' particles (matched by id).
    """

    command: str
    wall: float
    snapshot: object
    fields: dict


def launch(template: str, state, params, info, units, *, t_end: float, dt: float | None,
           workdir, threads: int = 1, timeout: float = cmd.DEFAULT_TIMEOUT,
           dt_min: float | None = None, dt_max: float | None = None,
           ics_file=None, h_tolerance: float | None = None) -> EngineRun:
    """Write the ICs (and a SWIFT parameter file), run the engine, read its end snapshot.

    Parameters
    ----------
    template : str
        The ``--engine-cmd`` template (`command.PLACEHOLDERS`).
    state, params, info
        The initial conditions, their run parameters and the case (None for an IC file).
    units : UnitSystem or None
        The ICs' units; the snapshot is converted to them.
    t_end : float
        The end time; the engine's snapshot at this time is read.
    dt : float or None
        The one-step check's step ({dt}).
    workdir : path
        Where ``ics.hdf5``, ``params.yml``, ``out/`` and ``engine.log`` go.
    threads, timeout
        ``{threads}`` and the run's wall-clock limit.
    dt_min, dt_max : float, optional
        The time-step limits of the SWIFT parameter file (default the parameters').
    ics_file : path, optional
        Use this IC file instead of writing one (``--ics FILE``).
    h_tolerance : float, optional
        The engine's h tolerance (``--h-tolerance``), written to the SWIFT parameter
        file (default the parameters'); the oracle keeps its own.
    """
    from jaxsph import io
    from jaxsph.hdf5.external import read_external

    names = cmd.placeholders_of(template)
    work = Path(workdir)
    out = work / "out"
    out.mkdir(parents=True, exist_ok=True)
    t0 = float(state.t)
    ics = Path(ics_file) if ics_file is not None else work / "ics.hdf5"
    if ics_file is None:
        io.write_ics(ics, state, box=params.box, dim=params.dim, units=units,
                     kernel=params.kernel)
    values = dict(ics=ics.resolve(), out=out.resolve(), t_begin=t0, t_end=float(t_end),
                  dt=float(dt) if dt is not None else float(t_end) - t0, threads=int(threads),
                  params=(work / "params.yml").resolve())
    if "params" in names:
        from jaxsph import swift_params

        if dt is not None:      # SWIFT must take exactly this one step
            swift_params.check_fixed_step(t0, float(t_end), float(dt))

        engine_params = params if h_tolerance is None else params.replace(
            h_tolerance=float(h_tolerance))
        swift_params.write_case_yaml(values["params"], engine_params, info, t_begin=t0,
                                     t_end=float(t_end), ics=str(values["ics"]),
                                     output_dir=str(values["out"]), units=units,
                                     dt_min=dt_min, dt_max=dt_max, snapshots=2)
    line = cmd.render(template, values)
    wall = cmd.run_engine(line, work, timeout=timeout)
    path = cmd.find_snapshot(out, float(t_end), float(t_end) - t0)
    gamma, eta = float(params.gamma), float(params.eta)
    snap = read_external(path, units=units, gamma=gamma, eta=eta)
    where = f"the engine's snapshot {path}"
    if snap.dim != params.dim:
        raise cmd.ExternalEngineError(f"{where} is {snap.dim}D (/Header Dimension), the initial "
                                      f"conditions {params.dim}D", field="dim")
    box = [float(b) for b in params.box]
    for k in range(params.dim):
        if abs(snap.box[k] - box[k]) > 1e-6 * box[k]:
            raise cmd.ExternalEngineError(f"{where} has BoxSize {snap.box.tolist()}, the initial "
                                          f"conditions {box} (in the ICs' units)", field="box")
    fields = align(state.id, snap.fields, where=where)
    return EngineRun(line, wall, snap, fields)
