"""Draw the figures of ``docs/how-it-works.md`` and the README into ``docs/figures/``.

Run from the repository root with the package installed (``pip install .`` or the
dev virtualenv)::

    python docs/make_figures.py                  # every figure
    python docs/make_figures.py kernels cells    # some of them
    python docs/make_figures.py --out /tmp/figs  # elsewhere

Every picture comes from the tools themselves, nothing is drawn by hand:

``timeline``
    ``jaxsph tasks sedov_3d --threads 2`` (`jaxsph.timeline.draw` through the CLI):
    one step of the C engine, one bar per task.
``cells``
    The oracle's neighbour search (`jaxsph.capacities.allocate`,
    `jaxsph.oracle.cells.build`) on the initial conditions of ``sedov_2d`` (one
    grid level) and ``sod_2d`` (two nested levels): particles coloured by cell,
    one particle's search radius, its stencil of cells and the neighbours its
    table row holds.
``taskgraph``
    `jaxsph.engine_c.Engine.task_graph` and `Engine.task_dump` of one step: every
    task and dependency of a five-cell 1D toy in both modes, and the task and edge
    counts per type of ``sedov_3d``.
``validation``
    ``jaxsph validate sod_1d --engine c`` and ``jaxsph validate sedov_2d --engine c``
    (their PNGs are copied; the ECSV tables stay in a temporary directory).
``kernels``
    `jaxsph.oracle.kernels.w` and `jaxsph.oracle.kernels.dw_dr` of the cubic spline and the
    Wendland C2 kernel in 3D.

Everything runs on the C engine or small JAX calls: about half a minute in all.
"""

from __future__ import annotations

import argparse
import shutil
import sys
import tempfile
from collections import Counter
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.patches as mpatches  # noqa: E402
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

FIGURES = Path(__file__).resolve().parent / "figures"
DPI = 110

#: Task labels ("type subtype") in the colours `jaxsph.timeline.draw` gives the
#: symmetric-mode labels (tab20, labels sorted), plus the deterministic ones.
TASK_COLOURS = {lab: plt.get_cmap("tab20")(i) for i, lab in enumerate(
    ["ghost", "pair density", "pair force", "self density", "self force",
     "gather density", "gather force"])}


def _cli(*argv: str) -> None:
    """Run a ``jaxsph`` command; raise if it does not exit 0.

    Parameters
    ----------
    *argv : str
        The command line after ``jaxsph``.
    """
    from jaxsph import cli

    code = cli.main(list(argv))
    if code != 0:
        raise RuntimeError(f"`jaxsph {' '.join(argv)}` exited with {code}")


# ---------------------------------------------------------------------------
# (a) task timeline


def fig_timeline(out: Path) -> list[Path]:
    """One step of ``sedov_3d`` (CI size) at 2 threads: ``jaxsph tasks``.

    Parameters
    ----------
    out : Path
        Output directory.

    Returns
    -------
    list of Path
        The PNG written.
    """
    path = out / "timeline_sedov_3d.png"
    _cli("tasks", "sedov_3d", "--threads", "2", "-o", str(path))
    return [path]


# ---------------------------------------------------------------------------
# (b) neighbour cells


def _cell_colour(ix: int, iy: int):
    """Return a colour per cell; the 8 cells around any cell all differ from it."""
    palette = plt.get_cmap("tab10").colors
    return palette[(ix % 3) + 3 * (iy % 3)] + (0.8,)


def _cells_of(x, ncell, box):
    """Integer cell coordinates (N, 2) of positions on a grid of ``ncell`` cells."""
    n = np.asarray(ncell[:2])
    c = np.floor(x[:, :2] * n / np.asarray(box[:2])).astype(int)
    return np.clip(c, 0, n - 1)


def _neighbour_rows(state, params, grid):
    """Search radii and the table row (original indices) of every particle."""
    import jax.numpy as jnp

    from jaxsph.oracle import brute, cells

    s = cells.search_radius(state.h, params.dim, params.kernel, grid.search_margin)
    nb = cells.build(state.x, s, jnp.asarray(params.box), grid, params.dim)
    if int(nb.error):
        raise RuntimeError(f"neighbour search reported error bits {int(nb.error)}")
    return np.asarray(s), brute.table_rows(nb, state.n)


def _draw_grid(ax, ncell, box, lw, colour, zorder):
    """Grid lines of a level."""
    for k in range(ncell[0] + 1):
        ax.axvline(k * box[0] / ncell[0], color=colour, lw=lw, zorder=zorder)
    for k in range(ncell[1] + 1):
        ax.axhline(k * box[1] / ncell[1], color=colour, lw=lw, zorder=zorder)


def _stencil_patch(ax, cell, ncell, box, **kw):
    """Outline the 3x3 block of cells around ``cell`` (no periodic wrap drawn)."""
    wx, wy = box[0] / ncell[0], box[1] / ncell[1]
    rect = mpatches.Rectangle(((cell[0] - 1) * wx, (cell[1] - 1) * wy), 3 * wx, 3 * wy,
                              fill=False, **kw)
    ax.add_patch(rect)


def _panel_one_level(ax):
    """sedov_2d: one level, the plain cell list."""
    from jaxsph import capacities, cases
    from jaxsph.oracle import kernels

    state, params, _ = cases.build_ics("sedov_2d")
    grid = capacities.allocate(state.x, state.h, params.box, params.dim, params.kernel)
    (level,) = grid.levels
    s, rows = _neighbour_rows(state, params, grid)
    x = np.asarray(state.x)
    box = params.box
    cid = _cells_of(x, level.ncell, box)
    # A particle near the centre of the box, off the blast's symmetry axes.
    i = int(np.argmin(np.sum((x[:, :2] - [0.37, 0.58]) ** 2, axis=1)))
    ci = cid[i]
    wx = box[0] / level.ncell[0]
    lo, hi = (ci - 2.3) * wx, (ci + 3.3) * wx
    view = np.all((x[:, :2] >= lo) & (x[:, :2] <= hi), axis=1)
    in_stencil = np.all(np.abs(cid - ci) <= 1, axis=1)
    cols = [_cell_colour(*c) for c in cid[view]]
    ax.scatter(x[view, 0], x[view, 1], s=36, c=cols, edgecolors="0.3", linewidths=0.4,
               zorder=3)
    _draw_grid(ax, level.ncell, box, 0.6, "0.6", 1)
    _stencil_patch(ax, ci, level.ncell, box, lw=2.2, ec="tab:blue", zorder=5)
    big_h = kernels.kernel_gamma(params.dim, params.kernel) * float(state.h[i])
    ax.add_patch(mpatches.Circle(x[i, :2], s[i], fill=False, ls="--", lw=1.4, ec="tab:red",
                                 zorder=6))
    ax.add_patch(mpatches.Circle(x[i, :2], big_h, fill=False, lw=1.4, ec="k", zorder=6))
    row = rows[i]
    ax.scatter(x[row, 0], x[row, 1], s=110, facecolors="none", edgecolors="tab:red", lw=1.3,
               zorder=7)
    ax.plot(*x[i, :2], "k*", ms=12, zorder=8)
    ax.set_xlim(lo[0], hi[0])
    ax.set_ylim(lo[1], hi[1])
    ax.set_aspect("equal")
    n_cand = int(np.sum(in_stencil))
    ax.set_title(f"sedov_2d (N = {state.n}): one level, {level.ncell[0]}×{level.ncell[1]} "
                 f"cells of side {wx:.3f}\nrow of ★: {len(row)} neighbours (itself "
                 f"included) out of {n_cand} candidates in its 3×3 stencil", fontsize=10)
    handles = [
        mpatches.Patch(fill=False, ec="tab:blue", lw=2.2, label="3×3 stencil of ★'s cell"),
        plt.Line2D([], [], color="k", lw=1.4, label=f"kernel support H = γ_K h = {big_h:.4f}"),
        plt.Line2D([], [], color="tab:red", lw=1.4, ls="--",
                   label=f"search radius S = {grid.search_margin:g} H"),
        plt.Line2D([], [], marker="o", ls="", mfc="none", mec="tab:red", ms=8,
                   label="in ★'s table row"),
    ]
    ax.legend(handles=handles, loc="upper center", bbox_to_anchor=(0.5, -0.06), ncol=2,
              fontsize=8, frameon=False)


def _panel_two_levels(ax):
    """sod_2d: two nested levels at the contact x = 1."""
    from jaxsph import capacities, cases

    state, params, _ = cases.build_ics("sod_2d")
    grid = capacities.allocate(state.x, state.h, params.box, params.dim, params.kernel)
    fine, coarse = grid.levels
    s, rows = _neighbour_rows(state, params, grid)
    x = np.asarray(state.x)
    box = params.box
    side_fine = min(box[k] / fine.ncell[k] for k in range(2))
    level = (s > side_fine).astype(int)      # the rule of cells.build for two levels
    cf, cc = _cells_of(x, fine.ncell, box), _cells_of(x, coarse.ncell, box)
    lo, hi = np.array([0.82, 0.13]), np.array([1.13, 0.45])
    view = np.all((x[:, :2] >= lo) & (x[:, :2] <= hi), axis=1)
    for lvl, cid, size, marker in ((0, cf, 20, "o"), (1, cc, 70, "s")):
        sel = view & (level == lvl)
        ax.scatter(x[sel, 0], x[sel, 1], s=size, marker=marker,
                   c=[_cell_colour(*c) for c in cid[sel]], edgecolors="0.35", linewidths=0.4,
                   zorder=3 + lvl)
    _draw_grid(ax, fine.ncell, box, 0.5, "0.7", 1)
    _draw_grid(ax, coarse.ncell, box, 1.2, "0.25", 2)
    # A fine particle just left of the contact, at mid-height.
    fine_ids = np.flatnonzero(level == 0)
    i = int(fine_ids[np.argmin(np.sum((x[fine_ids, :2] - [0.985, 0.27]) ** 2, axis=1))])
    _stencil_patch(ax, cf[i], fine.ncell, box, lw=2.2, ec="tab:blue", zorder=6)
    _stencil_patch(ax, cc[i], coarse.ncell, box, lw=2.2, ec="tab:green", ls="--", zorder=6)
    ax.add_patch(mpatches.Circle(x[i, :2], s[i], fill=False, ls="--", lw=1.4, ec="tab:red",
                                 zorder=7))
    s_coarse = float(np.max(s[level == 1]))
    ax.add_patch(mpatches.Circle(x[i, :2], s_coarse, fill=False, ls=":", lw=1.4,
                                 ec="tab:purple", zorder=7))
    row = rows[i]
    ax.scatter(x[row, 0], x[row, 1], s=[130 if lv else 60 for lv in level[row]],
               facecolors="none", edgecolors="tab:red", lw=1.3, zorder=8)
    ax.plot(*x[i, :2], "k*", ms=12, zorder=9)
    ax.set_xlim(lo[0], hi[0])
    ax.set_ylim(lo[1], hi[1])
    ax.set_aspect("equal")
    d = x[row, :2] - x[i, :2]
    r = np.sqrt(np.sum(d * d, axis=1))
    n_coarse = int(np.sum(level[row] == 1))
    n_beyond = int(np.sum((level[row] == 1) & (r >= s[i])))
    ax.set_title(f"sod_2d (N = {state.n}) at the contact x = 1: two levels, "
                 f"{fine.ncell[0]}×{fine.ncell[1]} and {coarse.ncell[0]}×{coarse.ncell[1]}"
                 f"\nrow of ★: {len(row)} neighbours, {n_coarse} of them coarse, {n_beyond} "
                 f"beyond S_i (in the row because r < S_j)", fontsize=10)
    handles = [
        plt.Line2D([], [], marker="o", ls="", color="0.6", ms=4,
                   label="level 0 (dense side, small h)"),
        plt.Line2D([], [], marker="s", ls="", color="0.6", ms=7,
                   label="level 1 (sparse side, large h)"),
        mpatches.Patch(fill=False, ec="tab:blue", lw=2.2,
                       label="★'s 3×3 stencil on level 0 (cumulative cells)"),
        mpatches.Patch(fill=False, ec="tab:green", lw=2.2, ls="--",
                       label="3×3 level-1 stencil around its coarse cell (own cells)"),
        plt.Line2D([], [], color="tab:red", lw=1.4, ls="--", label="★'s search radius S_i"),
        plt.Line2D([], [], color="tab:purple", lw=1.4, ls=":",
                   label="S_j of the coarse particles"),
    ]
    ax.legend(handles=handles, loc="upper center", bbox_to_anchor=(0.5, -0.06), ncol=2,
              fontsize=8, frameon=False)


def fig_cells(out: Path) -> list[Path]:
    """Draw the oracle's neighbour cells on two 2D cases (`jaxsph.oracle.cells`).

    Parameters
    ----------
    out : Path
        Output directory.

    Returns
    -------
    list of Path
        The PNG written.
    """
    fig, axes = plt.subplots(1, 2, figsize=(13, 8.0), constrained_layout=True)
    _panel_one_level(axes[0])
    _panel_two_levels(axes[1])
    path = out / "neighbour_cells.png"
    fig.savefig(path, dpi=DPI)
    plt.close(fig)
    return [path]


# ---------------------------------------------------------------------------
# (c) task graph


def _label(rec) -> str:
    """'type subtype' of a task-dump record, as `jaxsph.timeline` labels it."""
    name, sub = str(rec["type_name"]), str(rec["subtype_name"])
    return f"{name} {sub}" if sub and sub != "none" else name


def _step_graph(state_or_arrays, params, mode: str, threads: int = 2):
    """Initialise, take one step; return the step's task labels and the graph's edges.

    Parameters
    ----------
    state_or_arrays : State or mapping
        Initial conditions.
    params : Params
        Run parameters.
    mode : str
        C engine mode.
    threads : int
        Threads.

    Returns
    -------
    tasks : dict
        task id -> (label, ci, cj).
    edges : ndarray, shape (E, 2)
        (before, after) task ids.
    stats : dict
        `Engine.stats` of the step.
    """
    from jaxsph import engine_c

    with engine_c.Engine(state_or_arrays, params, threads=threads, mode=mode,
                         task_dump=True) as eng:
        eng.initialise()
        eng.step()
        dump, edges, stats = eng.task_dump(), eng.task_graph(), eng.stats()
    if stats["rebuilt"]:
        raise RuntimeError("the step rebuilt its cells: task ids of the dump and the graph "
                           "may belong to different graphs")
    tasks = {int(r["task_id"]): (_label(r), int(r["ci"]), int(r["cj"])) for r in dump}
    return tasks, edges, stats


def _toy_1d():
    """Twelve particles in a periodic unit interval: five top cells, one per task cell."""
    from jaxsph.oracle.state import Params

    n = 12
    x = np.zeros((n, 3))
    x[:, 0] = (np.arange(n) + 0.5) / n
    arrays = dict(x=x, v=np.zeros((n, 3)), m=np.full(n, 1.0 / n), h=np.full(n, 1.2348 / n),
                  u=np.ones(n))
    return arrays, Params(dim=1, box=(1.0, 1.0, 1.0))


def _draw_toy(ax, tasks, edges, mode: str):
    """Every task of the toy step as a box, every dependency as an arrow."""
    column = {"self density": 0, "pair density": 0, "gather density": 0, "ghost": 1,
              "self force": 2, "pair force": 2, "gather force": 2}
    ncells = 1 + max(ci for _, ci, _ in tasks.values())
    pos = {}
    for tid, (lab, ci, cj) in tasks.items():
        if cj < 0:
            y = 2.0 * ci
        elif abs(ci - cj) == 1:
            y = 2.0 * min(ci, cj) + 1.0
        else:                                   # the periodic pair (0, n-1)
            y = 2.0 * ncells - 1.0
        pos[tid] = (3.2 * column[lab], -y)
    for a, b in edges:
        if a in pos and b in pos:
            (xa, ya), (xb, yb) = pos[a], pos[b]
            ax.annotate("", xy=(xb - 0.78, yb), xytext=(xa + 0.78, ya),
                        arrowprops=dict(arrowstyle="-|>", lw=0.7, color="0.35",
                                        shrinkA=0, shrinkB=0), zorder=1)
    for tid, (lab, ci, cj) in tasks.items():
        xp, yp = pos[tid]
        kind = lab.split()[0]
        text = f"{kind} {ci}" if cj < 0 else f"{kind} {ci},{cj}"
        ax.text(xp, yp, text, ha="center", va="center", fontsize=7.5, zorder=3,
                bbox=dict(boxstyle="round,pad=0.3", fc=TASK_COLOURS[lab], ec="0.3", lw=0.6))
    for col, head in enumerate(("density loop", "ghost (h solve)", "force loop")):
        ax.text(3.2 * col, 1.2, head, ha="center", va="bottom", fontsize=9, weight="bold")
    ax.set_xlim(-1.1, 7.5)
    ax.set_ylim(-2.0 * ncells + 0.3, 2.0)
    ax.axis("off")
    n_edges = sum(1 for a, b in edges if a in pos and b in pos)
    ax.set_title(f"{mode}: {len(tasks)} tasks, {n_edges} dependencies", fontsize=10)


def _type_counts(tasks, edges) -> tuple[Counter, Counter]:
    """Tasks per label and dependency edges per (label, label)."""
    n_type = Counter(lab for lab, _, _ in tasks.values())
    n_edge = Counter((tasks[int(a)][0], tasks[int(b)][0]) for a, b in edges
                     if int(a) in tasks and int(b) in tasks)
    return n_type, n_edge


def _draw_type_graph(ax, n_type, n_edge, title):
    """Task types as boxes with counts, dependencies between types as labelled arrows."""
    labels = sorted(n_type, key=lambda lab: ("force" in lab, lab != "ghost" and "density" not in
                                             lab, lab.split()[0] == "pair", lab))
    stage = {lab: (0 if "density" in lab else 1 if lab == "ghost" else 2) for lab in labels}
    rows = {0: [], 1: [], 2: []}
    for lab in labels:
        rows[stage[lab]].append(lab)
    pos = {}
    for st, labs in rows.items():
        for k, lab in enumerate(labs):
            pos[lab] = (3.3 * st, 0.9 * (len(labs) - 1) / 2 - 0.9 * k)
    for (a, b), cnt in n_edge.items():
        (xa, ya), (xb, yb) = pos[a], pos[b]
        ax.annotate("", xy=(xb - 1.0, yb), xytext=(xa + 1.0, ya),
                    arrowprops=dict(arrowstyle="-|>", lw=1.0, color="0.3"))
        ax.text((xa + xb) / 2, (ya + yb) / 2 + 0.08, f"{cnt:,}", ha="center", va="bottom",
                fontsize=8, color="0.15")
    for lab in labels:
        xp, yp = pos[lab]
        ax.text(xp, yp, f"{lab}\n{n_type[lab]:,}", ha="center", va="center", fontsize=8.5,
                bbox=dict(boxstyle="round,pad=0.35", fc=TASK_COLOURS[lab], ec="0.3", lw=0.6))
    ax.set_xlim(-1.4, 8.0)
    ax.set_ylim(-1.2, 1.1)
    ax.axis("off")
    ax.set_title(title, fontsize=10)


def _draw_step_strip(ax):
    """Draw the whole step: threadpool loops around one task-graph run."""
    parts = [("kick1", "pool"), ("drift", "pool"), ("space_update\n[rebuild?]", "pool"),
             ("density → ghost → force\n(one scheduler_run)", "tasks"), ("end force", "pool"),
             ("kick2", "pool"), ("timestep", "pool")]
    widths = [1.0, 1.0, 1.5, 3.0, 1.2, 1.0, 1.2]
    x0 = 0.0
    for (text, kind), w in zip(parts, widths):
        fc = "#dde7f3" if kind == "pool" else "#fde3c8"
        ax.add_patch(mpatches.FancyBboxPatch((x0, 0), w - 0.15, 1, boxstyle="round,pad=0.02",
                                             fc=fc, ec="0.3", lw=0.8))
        ax.text(x0 + (w - 0.15) / 2, 0.5, text, ha="center", va="center", fontsize=8.5)
        if x0 > 0:
            ax.annotate("", xy=(x0, 0.5), xytext=(x0 - 0.15, 0.5),
                        arrowprops=dict(arrowstyle="-|>", lw=0.8))
        x0 += w
    ax.set_xlim(-0.1, x0)
    ax.set_ylim(-0.55, 1.15)
    ax.axis("off")
    ax.legend(handles=[mpatches.Patch(fc="#dde7f3", ec="0.3", label="threadpool_map loop"),
                       mpatches.Patch(fc="#fde3c8", ec="0.3", label="task graph (scheduler)")],
              loc="lower center", ncol=2, fontsize=8, frameon=False,
              bbox_to_anchor=(0.5, -0.12))
    ax.set_title("one refsph_engine_step (engine.c)", fontsize=10)


def fig_taskgraph(out: Path) -> list[Path]:
    """Task graphs of one step from `Engine.task_graph` and `Engine.task_dump`.

    Parameters
    ----------
    out : Path
        Output directory.

    Returns
    -------
    list of Path
        The PNG written.
    """
    from jaxsph import cases

    arrays, params = _toy_1d()
    toy = {mode: _step_graph(arrays, params, mode)[:2] for mode in ("symmetric", "deterministic")}
    state, p3, _ = cases.build_ics("sedov_3d")
    big = {}
    for mode in ("symmetric", "deterministic"):
        tasks, edges, _ = _step_graph(state, p3, mode)
        big[mode] = _type_counts(tasks, edges)

    fig = plt.figure(figsize=(13, 11.5), constrained_layout=True)
    gs = fig.add_gridspec(3, 2, height_ratios=[4.2, 2.0, 0.9])
    for col, mode in enumerate(("symmetric", "deterministic")):
        _draw_toy(fig.add_subplot(gs[0, col]), *toy[mode], mode)
        n_cells = sum(1 for lab in big[mode][0].elements() if lab == "ghost")
        _draw_type_graph(fig.add_subplot(gs[1, col]), *big[mode],
                         f"sedov_3d (CI, N = {state.n}), {mode}:\n"
                         f"{sum(big[mode][0].values()):,} tasks on {n_cells:,} task cells, "
                         f"{sum(big[mode][1].values()):,} dependencies")
    _draw_step_strip(fig.add_subplot(gs[2, :]))
    fig.suptitle("Task graph of one step. Top: a 1D toy (12 particles, 5 periodic cells), "
                 "every task and dependency;\nmiddle: the same graph for sedov_3d, tasks "
                 "and dependency edges counted per type; bottom: what runs around it",
                 fontsize=11)
    path = out / "task_graph.png"
    fig.savefig(path, dpi=DPI)
    plt.close(fig)
    return [path]


# ---------------------------------------------------------------------------
# (d) validation profiles


def fig_validation(out: Path) -> list[Path]:
    """Sod and Sedov profiles: ``jaxsph validate CASE --engine c``.

    Parameters
    ----------
    out : Path
        Output directory.

    Returns
    -------
    list of Path
        The PNGs copied.
    """
    paths = []
    with tempfile.TemporaryDirectory() as tmp:
        for case in ("sod_1d", "sedov_2d"):
            _cli("validate", case, "--engine", "c", "-o", tmp, "--quiet")
            path = out / f"validate_{case}.png"
            shutil.copyfile(Path(tmp) / f"{case}.png", path)
            paths.append(path)
    return paths


# ---------------------------------------------------------------------------
# (e) kernels


def fig_kernels(out: Path) -> list[Path]:
    """W(r, h) and dW/dr of the two kernels in 3D against r/h (`jaxsph.oracle.kernels`).

    Parameters
    ----------
    out : Path
        Output directory.

    Returns
    -------
    list of Path
        The PNG written.
    """
    import jax.numpy as jnp

    from jaxsph.oracle import kernels

    dim, h = 3, 1.0
    q = np.linspace(0.0, 2.1, 600)
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.2), constrained_layout=True)
    for kernel, colour in (("cubic_spline", "tab:blue"), ("wendland_c2", "tab:orange")):
        r = jnp.asarray(q * h)
        w = np.asarray(kernels.w(r, h, dim, kernel))
        dw = np.asarray(kernels.dw_dr(r, h, dim, kernel))
        gk = kernels.kernel_gamma(dim, kernel)
        name = f"{kernel} (γ_K = {gk:.4f})"
        axes[0].plot(q, w * h ** dim, color=colour, label=name)
        axes[1].plot(q, dw * h ** (dim + 1), color=colour, label=name)
        for ax in axes:
            ax.axvline(gk, color=colour, ls=":", lw=1)
    # A Gaussian of the same standard deviation sigma = h/2, for comparison.
    sigma = h / 2
    gauss = np.exp(-q ** 2 / (2 * sigma ** 2)) / (2 * np.pi * sigma ** 2) ** 1.5
    axes[0].plot(q, gauss, color="0.5", ls="--", lw=1, label="Gaussian with σ = h/2")
    axes[1].plot(q, -q / sigma ** 2 * gauss, color="0.5", ls="--", lw=1)
    axes[0].set_ylabel("W(r, h) · h³")
    axes[1].set_ylabel("∂W/∂r · h⁴")
    for ax in axes:
        ax.set_xlabel("r / h")
        ax.axhline(0, color="k", lw=0.5)
        ax.set_xlim(0, q[-1])
    axes[0].plot([], [], color="0.3", ls=":", lw=1, label="support radius H = γ_K h")
    axes[0].legend(fontsize=9, frameon=False)
    fig.suptitle("3D kernels with h = 2σ (Dehnen & Aly 2012): same width, different "
                 "support radius H", fontsize=11)
    path = out / "kernels.png"
    fig.savefig(path, dpi=DPI)
    plt.close(fig)
    return [path]


FIGS = {"timeline": fig_timeline, "cells": fig_cells, "taskgraph": fig_taskgraph,
        "validation": fig_validation, "kernels": fig_kernels}


def main(argv=None) -> int:
    """Draw the figures named on the command line (all by default).

    Parameters
    ----------
    argv : list of str, optional
        Command line (default ``sys.argv[1:]``).

    Returns
    -------
    int
        Exit code.
    """
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("figures", nargs="*", metavar="FIGURE",
                        help=f"some of {', '.join(FIGS)} (default: all)")
    parser.add_argument("--out", type=Path, default=FIGURES, help="output directory")
    args = parser.parse_args(argv)
    unknown = [name for name in args.figures if name not in FIGS]
    if unknown:
        parser.error(f"unknown figure(s) {', '.join(unknown)}; choose from {', '.join(FIGS)}")
    args.out.mkdir(parents=True, exist_ok=True)
    for name in args.figures or FIGS:
        for path in FIGS[name](args.out):
            print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
