"""Per-thread task timeline of one C-engine step (``jaxsph tasks``).

Like SWIFT's task plots: one row per thread, one bar per task from its start to
its end, coloured by task type, with the step's efficiency in the title.
"""

from __future__ import annotations

import numpy as np

from jaxsph.files import new_figure, save_figure


def _records(engine) -> list[dict]:
    """Return the task dump as dicts with ``label``, ``thread``, ``tic``, ``toc``."""
    out = []
    for r in engine.task_dump():
        name, sub = str(r["type_name"]), str(r["subtype_name"])
        label = f"{name} {sub}" if sub and sub != "none" else name
        out.append({"label": label, "thread": int(r["thread"]), "tic": float(r["tic"]),
                    "toc": float(r["toc"])})
    return out


def record_step(state, params, threads=2, mode="symmetric", time_end=None):
    """Run one C-engine step with the task dump on.

    With time bins the engine starts up on the time line ``[t, time_end]`` and the
    step drawn is the first after the start-up: only the tasks of cells with active
    particles run, and only those are recorded.

    Parameters
    ----------
    state : State
        Initial conditions.
    params : Params
        Run parameters.
    threads : int
        Worker threads.
    mode : {"symmetric", "deterministic"}
        Interaction mode.
    time_end : float, optional
        With ``integrator = bins``: the end of the time line (required).

    Returns
    -------
    records : list of dict
        One per task: ``label``, ``thread``, ``tic``, ``toc`` (s since the step began).
    stats : dict
        The engine's step statistics (wall, busy per thread, tasks, ...).
    """
    from jaxsph import engine_c

    with engine_c.Engine.from_state(state, params, threads=threads, mode=mode,
                                    task_dump=True) as eng:
        if getattr(params, "integrator", "global") == "bins":
            if time_end is None:
                raise ValueError("a time-bin step needs the end of the time line (time_end)")
            eng.set_timeline(float(state.t), float(time_end), 0)
        eng.initialise()
        eng.step()
        return _records(eng), eng.stats()


def draw(state, params, path, threads=2, mode="symmetric", time_end=None) -> dict:
    """Record one step and draw its timeline as a PNG.

    Parameters
    ----------
    state : State
        Initial conditions.
    params : Params
        Run parameters.
    path : str or Path
        Output PNG.
    threads : int
        Worker threads.
    mode : {"symmetric", "deterministic"}
        Interaction mode.
    time_end : float, optional
        With time bins: the end of the time line (`record_step`).

    Returns
    -------
    dict
        ``ntasks``, ``threads``, ``wall`` (s), ``efficiency`` (busy / (threads × tasked wall)).
    """
    import matplotlib

    records, stats = record_step(state, params, threads=threads, mode=mode, time_end=time_end)
    if not records:
        raise RuntimeError("the C engine recorded no tasks")
    labels = sorted({r["label"] for r in records})
    cmap = matplotlib.colormaps["tab20"]
    colour = {lab: cmap(i % 20) for i, lab in enumerate(labels)}
    busy = np.asarray(stats.get("busy", []), dtype=float)[:threads]
    tasked = float(stats.get("tasked", 0.0)) or max(r["toc"] for r in records)
    efficiency = float(busy.sum() / (threads * tasked)) if tasked > 0 and busy.size else 0.0
    fig = new_figure(figsize=(12, 1.2 + 0.7 * threads), layout="constrained")
    ax = fig.subplots()
    for lab in labels:
        rs = [r for r in records if r["label"] == lab]
        for th in range(threads):
            spans = [(r["tic"] * 1e3, (r["toc"] - r["tic"]) * 1e3) for r in rs
                     if r["thread"] == th]
            if spans:
                ax.broken_barh(spans, (th - 0.4, 0.8), facecolors=colour[lab], lw=0)
        ax.plot([], [], "s", color=colour[lab], label=lab)
    ax.set_yticks(range(threads), [f"thread {t}" for t in range(threads)])
    ax.set_xlabel("time since the step began (ms)")
    ax.legend(loc="upper left", bbox_to_anchor=(1.0, 1.0), fontsize=8, frameon=False)
    wall = float(stats.get("wall", tasked))
    active = f", {stats['nactive']} active" if stats.get("nactive", state.n) != state.n else ""
    ax.set_title(f"one step, N = {state.n}{active}, {threads} threads, {mode}: "
                 f"{len(records)} tasks, "
                 f"step {wall * 1e3:.1f} ms, task phases {tasked * 1e3:.1f} ms, "
                 f"efficiency {efficiency:.0%}")
    save_figure(fig, path, dpi=110)
    return {"ntasks": len(records), "threads": threads, "wall": wall, "efficiency": efficiency}
