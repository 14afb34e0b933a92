"""Time bins against the global step in the C engine: steps, particle updates, wall time.

Issue 15's benchmark. For each case (default the full-size ``sedov_3d`` and ``sod_3d``,
the states ``jaxsph ics CASE --size full`` writes, built in this process by
`jaxsph.cases.build_ics` with the case's run parameters, which are the defaults an IC
file gets) and each thread count, two engines (`jaxsph.engine_c.Engine`) are created
from the same state, one with ``integrator = bins`` and one with ``integrator =
global``, and run to the case's end time *interleaved*: the engine that has spent
less stepping time so far takes the next step. So on a machine shared with other jobs
both integrators see the same conditions while both are running (the faster one then
finishes first and the other runs on alone). Each engine is driven as
`jaxsph.simulate.run` drives the C engine (time line ``[0, t_end]``, ``initialise``;
bins: steps while the next tick is within the time line; global: the CFL step, the last
one shortened to land on ``t_end``).

Per run it reports the steps, the particle updates (bins: the sum of each step's active
count, ``Engine.stats()["nactive"]``; global: steps × N), the wall time of the stepping
alone (``time.perf_counter`` around each ``Engine.step``; building the state, creating the
engine and ``initialise`` are excluded, the same for both), the time per particle
update, and for the bins run the ratios bins / global of the time to solution and of the
time per update (issue 15's targets: time per update ≤ 1.1, ``sedov_3d`` time to solution
≤ 1/8 at 1 and 2 threads).

A full-size global ``sedov_3d`` run takes about 7 minutes at 1 thread on the project's
2-core VM. ``--global-steps K`` runs the global integrator for only K steps and
extrapolates its time to solution as (mean time per step) × (steps of a whole global
run); the step count of a whole run is given with ``--global-total-steps`` (``CASE=S``,
or one number for every case), else measured once per case by a whole global run at
the largest thread count before the timed runs (its own wall time is printed under the
table, not used in it). Extrapolated figures are marked ``≈`` in the table.

``--histogram FILE.png`` draws the first bins run's particles per time bin after each
step (``Engine.stats()["bin_count"]``, bins 0 .. 56; a particle in bin b takes steps of
2^(b+1) of the run's 2^57 ticks, ``docs/timebins.md`` §1) over the run: x time (or step,
``--histogram-x step``), y bin, colour the number of particles (log scale); the column
from one step to the next shows the bins after the first, and the red line the largest
bin the next step activates (all bins up to it are active); one panel per case.

Usage::

    python benchmarks/bench_timebins.py [--cases sedov_3d sod_3d] [--size full|ci]
        [--threads 1 2] [--repeat 1] [--mode symmetric|deterministic]
        [--global-steps K [--global-total-steps sedov_3d=286 sod_3d=S]]
        [--histogram FILE.png [--histogram-x time|step]] [--json FILE]

    # smoke run (seconds), and the figure of docs/timebins.md (about a minute):
    python benchmarks/bench_timebins.py --size ci --cases sedov_2d --threads 1
    python benchmarks/bench_timebins.py --size ci --cases sedov_3d --threads 1 \\
        --global-steps 20 --histogram docs/figures/timebins_sedov.png

The Markdown (command, machine, date, the table) goes to stdout, progress to stderr.
Not a test: the figures go to benchmarks/RESULTS.md by hand.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import platform
import subprocess
import sys
import time
from pathlib import Path

# Run from a checkout without installing: the repository root holds the package.
ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

#: SWIFT's counts on the same full-size ICs (issue 15): steps, particle updates.
SWIFT_FULL = {"sedov_3d": (433, 6_888_977), "sod_3d": (149, 17_820_672)}


def _log(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


class EngineRun:
    """One engine run to ``t_end`` (or for ``max_steps`` steps), stepped one step at a time."""

    def __init__(self, state, params, integrator, threads, mode, t_end, max_steps=None,
                 record_bins=False):
        from jaxsph import engine_c
        from jaxsph.oracle import timeline

        self.integrator, self.threads, self.t_end = integrator, threads, float(t_end)
        self.max_steps = max_steps
        params = dataclasses.replace(params, integrator=integrator)
        self.engine = engine_c.Engine.from_state(state, params, threads=threads, mode=mode)
        self.n = self.engine.n
        t0 = float(self.engine.time)
        self.t0 = t0
        self.engine.set_timeline(t0, self.t_end, 0)
        self.n_out = int(timeline.output_tick(self.t_end, t0, self.t_end))
        w0 = time.perf_counter()
        self.engine.initialise()
        self.initialise_s = time.perf_counter() - w0
        self.wall = 0.0            # stepping only
        self.step_walls = []
        self.steps = 0
        self.updates = 0
        self.woken = 0
        self.rebuilds = 0
        self.record_bins = record_bins
        st = self.engine.stats()
        # The bins after the start-up, then after each step (the histogram's columns).
        self.times = [t0]
        self.bin_counts = [st["bin_count"]] if record_bins else []
        self.bin_max = []
        self.finished = False

    @property
    def done(self) -> bool:
        return self.finished or (self.max_steps is not None and self.steps >= self.max_steps)

    def step(self) -> None:
        from jaxsph.oracle.integrate import land_on

        eng = self.engine
        if self.integrator == "bins":
            w0 = time.perf_counter()
            eng.step()
            self.step_walls.append(time.perf_counter() - w0)
            self.wall += self.step_walls[-1]
            st = eng.stats()
            self.updates += int(st["nactive"])
            self.woken += int(st["nwoken"])
            self.finished = eng.next_tick > self.n_out
        else:
            size, last = land_on(float(eng.time), float(eng.dt), self.t_end)
            w0 = time.perf_counter()
            eng.step(float(size))
            self.step_walls.append(time.perf_counter() - w0)
            self.wall += self.step_walls[-1]
            if last:
                eng.set_time(self.t_end)
            st = eng.stats()
            self.updates += self.n
            self.finished = bool(last)
        self.steps += 1
        self.rebuilds += int(st["rebuilt"])
        self.times.append(float(eng.time))
        if self.record_bins:
            self.bin_counts.append(st["bin_count"])
            self.bin_max.append(int(st["bin_max"]))

    def close(self) -> None:
        self.engine.close()


def interleave(runs, label) -> None:
    """Step the run with the least stepping time so far until every run is done."""
    last = time.perf_counter()
    while True:
        todo = [r for r in runs if not r.done]
        if not todo:
            return
        min(todo, key=lambda r: r.wall).step()
        if time.perf_counter() - last > 15:
            last = time.perf_counter()
            _log(f"  {label}: " + ", ".join(
                f"{r.integrator} step {r.steps} t={r.times[-1]:.4g} ({r.wall:.0f} s)"
                for r in runs))


def global_step_count(state, params, t_end, threads, mode) -> dict:
    """A whole global run, for its step count (not interleaved, not in the table)."""
    run = EngineRun(state, params, "global", threads, mode, t_end)
    try:
        interleave([run], f"global step count, {threads} thread(s)")
        return {"steps": run.steps, "wall_s": run.wall, "threads": threads}
    finally:
        run.close()


def bench_case(case, args, totals) -> tuple[list, dict | None, dict | None]:
    """Every (repeat, threads) pair of a case; the rows, the histogram data, the count run."""
    import jax

    jax.config.update("jax_enable_x64", True)
    from jaxsph.cases import build_ics

    state, params, info = build_ics(case, size=args.size)
    t_end = float(info.t_end)
    n = state.n
    count_run = None
    total = totals.get(case)
    if args.global_steps is not None and total is None:
        _log(f"{case}: a whole global run at {max(args.threads)} thread(s) for the step count")
        count_run = global_step_count(state, params, t_end, max(args.threads), args.mode)
        total = count_run["steps"]
        _log(f"  {total} steps, {count_run['wall_s']:.1f} s")
    rows, hist = [], None
    for rep in range(args.repeat):
        for threads in args.threads:
            _log(f"{case} (N = {n}, t_end = {t_end:g}): repeat {rep + 1}, {threads} thread(s)")
            b = EngineRun(state, params, "bins", threads, args.mode, t_end,
                          record_bins=hist is None)
            g = EngineRun(state, params, "global", threads, args.mode, t_end,
                          max_steps=args.global_steps)
            try:
                interleave([b, g], f"{case} {threads} thr")
            finally:
                b.close()
                g.close()
            if hist is None:
                hist = {"case": case, "size": args.size, "n": n, "t0": b.t0, "t_end": t_end,
                        "times": b.times, "bin_counts": b.bin_counts, "bin_max": b.bin_max,
                        "threads": threads}
            g_extrap = not g.finished
            if g_extrap and total is None:
                raise RuntimeError("unreachable: no global step count")
            g_steps = total if g_extrap else g.steps
            if g_extrap and total < g.steps:
                raise SystemExit(f"--global-total-steps for {case} is {total}, but the global "
                                 f"run took {g.steps} steps without reaching t_end")
            g_wall = g.wall / g.steps * g_steps if g_extrap else g.wall
            g_updates = g_steps * n
            g_per = g.wall / (g.steps * n)
            b_per = b.wall / b.updates
            common = {"case": case, "size": args.size, "n": n, "t_end": t_end,
                      "threads": threads, "repeat": rep + 1, "mode": args.mode}
            rows.append({**common, "integrator": "bins", "steps": b.steps,
                         "updates": b.updates, "wall_s": b.wall, "s_per_update": b_per,
                         "woken": b.woken, "rebuilds": b.rebuilds,
                         "initialise_s": b.initialise_s,
                         "ratio_time_to_solution": b.wall / g_wall,
                         "ratio_per_update": b_per / g_per, "extrapolated": False,
                         "ratio_extrapolated": g_extrap, "step_walls_s": b.step_walls})
            rows.append({**common, "integrator": "global", "steps": g_steps,
                         "steps_timed": g.steps, "updates": g_updates, "wall_s": g_wall,
                         "wall_timed_s": g.wall, "s_per_update": g_per,
                         "rebuilds": g.rebuilds, "initialise_s": g.initialise_s,
                         "extrapolated": g_extrap, "step_walls_s": g.step_walls,
                         "total_steps_from": (None if not g_extrap else
                                              "given" if count_run is None else "count run")})
            for r in rows[-2:]:
                _log("  " + json.dumps({k: r[k] for k in ("integrator", "steps", "updates",
                                                          "wall_s", "s_per_update")}))
    return rows, hist, count_run


# -- output -------------------------------------------------------------------------------
def machine() -> dict:
    model, mem = "", ""
    try:
        with open("/proc/cpuinfo") as f:
            model = next((ln.split(":", 1)[1].strip() for ln in f if ln.startswith("model name")),
                         "")
        with open("/proc/meminfo") as f:
            mem = f.readline().split(":", 1)[1].strip()
    except (OSError, StopIteration):
        pass
    try:
        commit = subprocess.run(["git", "-C", str(ROOT), "rev-parse", "--short", "HEAD"],
                                capture_output=True, text=True, check=True).stdout.strip()
        dirty = subprocess.run(["git", "-C", str(ROOT), "status", "--porcelain",
                                "--untracked-files=no"], capture_output=True, text=True,
                               check=True).stdout.strip()
        commit += " (with uncommitted changes)" if dirty else ""
    except (OSError, subprocess.CalledProcessError):
        commit = "?"
    return {"node": platform.node(), "cpu": model or platform.machine(),
            "nproc": os.cpu_count(), "memory": mem, "python": platform.python_version(),
            "commit": commit}


def _seconds(t: float) -> str:
    """Three significant figures, without an exponent for 1000 s or more."""
    return f"{t:.3g}" if t < 1000 else f"{t:.0f}"


def _num(x: int) -> str:
    return f"{x:,}"


def markdown(rows, counts, meta) -> str:
    out = [f"Command: `{meta['command']}`", "",
           f"Machine: {meta['machine']['node']}, {meta['machine']['cpu']}, "
           f"{meta['machine']['nproc']} CPUs, {meta['machine']['memory']}, Python "
           f"{meta['machine']['python']}; commit {meta['machine']['commit']}; date "
           f"{meta['started']} – {meta['finished']} UTC; load average "
           f"{meta['load_before']} before, {meta['load_after']} after.", "",
           f"C engine, {meta['mode']} mode, size `{meta['size']}`; wall time = stepping only "
           "(engine creation and `initialise` excluded); bins and global interleaved "
           "(the engine with less stepping time so far steps next).", "",
           "| case | N | threads | run | integrator | steps | particle updates | wall s | "
           "µs / update | bins/global time to solution | bins/global µs / update |",
           "|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        ex = r["extrapolated"]
        steps = (f"≈ {r['steps']} ({r['steps_timed']} timed)" if ex else str(r["steps"]))
        upd = f"≈ {_num(r['updates'])}" if ex else _num(r["updates"])
        wall = f"≈ {_seconds(r['wall_s'])}" if ex else _seconds(r["wall_s"])
        if r["integrator"] == "bins":
            pre = "≈ " if r["ratio_extrapolated"] else ""
            rt = f"{pre}{r['ratio_time_to_solution']:.3f} " \
                 f"({pre}{1 / r['ratio_time_to_solution']:.1f}× faster)"
            ru = f"{r['ratio_per_update']:.3f}"
        else:
            rt = ru = ""
        out.append(f"| {r['case']} | {_num(r['n'])} | {r['threads']} | {r['repeat']} | "
                   f"{r['integrator']} | {steps} | {upd} | {wall} | "
                   f"{1e6 * r['s_per_update']:.3f} | {rt} | {ru} |")
    notes = []
    if any(r["extrapolated"] for r in rows):
        k = next(r["steps_timed"] for r in rows if r["extrapolated"])
        notes.append(f"≈: extrapolated. The global run took only {k} steps (`--global-steps`); "
                     "its time to solution is its mean time per step × the steps of a whole "
                     "global run, its particle updates those steps × N. Its µs / update (and "
                     "so the bins/global µs / update ratio) is measured over the timed steps. "
                     "The mean is that of the *first* K steps: where a global step costs more "
                     "later in the run (in a Sedov blast it does: about 2× by the end at CI "
                     "size), the extrapolated time is too low and the bins/global time ratio "
                     "too high, i.e. the extrapolation is against bins.")
    for case, c in counts.items():
        if c is not None:
            notes.append(f"{case}: the global step count ({c['steps']}) was measured by a "
                         f"whole global run at {c['threads']} thread(s), not interleaved: "
                         f"{c['wall_s']:.1f} s of stepping.")
    for case, (s_steps, s_upd) in SWIFT_FULL.items():
        got = [r for r in rows if r["case"] == case and r["integrator"] == "bins"
               and r["size"] == "full"]
        if got:
            r = got[0]
            notes.append(f"{case} against SWIFT on the same ICs ({s_steps} steps, "
                         f"{_num(s_upd)} updates): bins {r['steps']} steps, "
                         f"{_num(r['updates'])} updates ({r['updates'] / s_upd - 1:+.1%}).")
    if notes:
        out += [""] + [f"- {n}" for n in notes]
    return "\n".join(out)


def draw_histogram(hists, path, xaxis="time") -> Path:
    """Particles per time bin over each bins run (one panel per case)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np
    from matplotlib.colors import LogNorm

    from jaxsph.files import save_figure

    fig, axes = plt.subplots(len(hists), 1, figsize=(7.5, 3.6 * len(hists)), squeeze=False,
                             constrained_layout=True)
    for ax, h in zip(axes[:, 0], hists):
        counts = np.asarray(h["bin_counts"], dtype=float).T      # (57, steps + 1)
        nsteps = counts.shape[1] - 1
        # Column k: the bins after step k (k = 0: the start-up), held until step k + 1.
        counts = counts[:, :nsteps]
        edges_x = (np.asarray(h["times"]) if xaxis == "time"
                   else np.arange(nsteps + 1, dtype=float))
        used = np.nonzero(counts.sum(axis=1))[0]
        lo, hi = max(int(used.min()) - 1, 0), min(int(used.max()) + 1, counts.shape[0] - 1)
        edges_y = np.arange(lo, hi + 2) - 0.5
        data = np.ma.masked_equal(counts[lo:hi + 1], 0)
        mesh = ax.pcolormesh(edges_x, edges_y, data, cmap="viridis", shading="flat",
                             norm=LogNorm(vmin=1, vmax=max(h["n"], 10)))
        # The largest active bin of step k + 1 is a bin of column k that ends there.
        xm = edges_x[1:]
        ax.step(xm, h["bin_max"], where="pre", color="tab:red", lw=0.5, alpha=0.8,
                label="largest bin the next step activates")
        ax.set_ylim(lo - 0.5, hi + 0.5)
        ax.set_xlim(edges_x[0], edges_x[-1])
        ax.set_xlabel("time" if xaxis == "time" else "step")
        ax.set_ylabel("time bin b (steps of 2^(b+1) ticks)")
        span = h["t_end"] - h["t0"]     # Δt(b) = 2^(b+1) τ, τ = span / 2^57 (timebins.md §1)
        sec = ax.secondary_yaxis("right", functions=(
            lambda b, s=span: b - 56 + np.log2(s), lambda y, s=span: y + 56 - np.log2(s)))
        sec.set_ylabel("log₂ Δt(b)")
        ax.set_title(f"{h['case']} ({h['size']}, N = {h['n']:,}): {nsteps} steps",
                     fontsize=10, loc="left")
        ax.legend(loc="lower right", bbox_to_anchor=(1.0, 1.0), fontsize=8, frameon=False,
                  borderaxespad=0.1)
        fig.colorbar(mesh, ax=ax, label="particles in the bin", pad=0.02)
    path = save_figure(fig, path, dpi=110)
    plt.close(fig)
    return path


def _totals(items, cases) -> dict:
    out = {}
    for it in items or []:
        if "=" in it:
            case, s = it.split("=", 1)
            out[case] = int(s)
        else:
            out.update({c: int(it) for c in cases})
    return out


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--cases", nargs="+", default=["sedov_3d", "sod_3d"],
                    help="cases of `jaxsph cases` (default: sedov_3d sod_3d)")
    ap.add_argument("--size", choices=("ci", "full"), default="full",
                    help="case size (default full; ci for a smoke run)")
    ap.add_argument("--threads", type=int, nargs="+", default=[1, 2],
                    help="thread counts (default: 1 2)")
    ap.add_argument("--repeat", type=int, default=1, help="runs of each (case, threads) pair")
    ap.add_argument("--mode", choices=("symmetric", "deterministic"), default="symmetric",
                    help="C engine interaction mode (default symmetric)")
    ap.add_argument("--global-steps", type=int, metavar="K",
                    help="run global for K steps only and extrapolate its time to solution")
    ap.add_argument("--global-total-steps", nargs="+", metavar="CASE=S",
                    help="steps of a whole global run (else measured once, with "
                         "--global-steps)")
    ap.add_argument("--histogram", metavar="FILE.png", help="draw the bins over the run")
    ap.add_argument("--histogram-x", choices=("time", "step"), default="time",
                    help="x axis of the histogram (default time)")
    ap.add_argument("--json", metavar="FILE", help="write every measurement as JSON")
    args = ap.parse_args(argv)
    if args.global_steps is not None and args.global_steps < 1:
        ap.error("--global-steps must be at least 1")
    if args.repeat < 1 or min(args.threads) < 1:
        ap.error("--repeat and --threads must be at least 1")
    totals = _totals(args.global_total_steps, args.cases)
    meta = {"command": " ".join(["python", "benchmarks/bench_timebins.py", *argv]),
            "machine": machine(), "mode": args.mode, "size": args.size,
            "started": time.strftime("%Y-%m-%d %H:%M", time.gmtime()),
            "load_before": " ".join(f"{x:.2f}" for x in os.getloadavg())}
    rows, hists, counts = [], [], {}
    for case in args.cases:
        r, h, c = bench_case(case, args, totals)
        rows += r
        hists.append(h)
        counts[case] = c
    meta["finished"] = time.strftime("%Y-%m-%d %H:%M", time.gmtime())
    meta["load_after"] = " ".join(f"{x:.2f}" for x in os.getloadavg())
    print(markdown(rows, counts, meta), flush=True)
    if args.histogram:
        path = draw_histogram(hists, args.histogram, args.histogram_x)
        print(f"\nwrote {path}")
    if args.json:
        Path(args.json).write_text(json.dumps({"meta": meta, "rows": rows,
                                               "count_runs": counts}, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
