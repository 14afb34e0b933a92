"""Benchmark of the C engine: µs per particle-step, parallel efficiency,
tasks per step, scheduler overhead per task, non-tasked fraction and peak memory.

Cases (all particles active, global step): ``sod_3d`` full size (the BCC lattices of
cases.md, 147,456 particles) and ``sedov_3d`` full size (64³ simple cubic lattice,
E0 = 1 in the 32 central particles). Each (case, mode, threads) runs in its own
subprocess, so that ``ru_maxrss`` is its own peak memory: initialise, one warm-up
step, then ``--steps`` timed steps with the CFL step.

    python benchmarks/bench_engine_c.py [--steps 3] [--threads 1 2] [--cases sod_3d sedov_3d]
                                        [--modes symmetric deterministic] [--markdown]
    python benchmarks/bench_engine_c.py --interleave [--cases ...] [--modes ...]

Not a test: timings go to benchmarks/RESULTS.md by hand (``--markdown`` prints rows).
"""

from __future__ import annotations

import argparse
import json
import platform
import resource
import subprocess
import sys
import time
from pathlib import Path

# Run from a checkout without installing: the repository root holds the package.
sys.path.insert(0, str(Path(__file__).resolve().parent.parent))


def run_one(case: str, mode: str, threads: int, steps: int) -> dict:
    """Run one configuration in this process; return its measurements."""
    import jax

    jax.config.update("jax_enable_x64", True)
    import numpy as np

    from jaxsph import engine_c
    from jaxsph.cases import build_ics

    state, params, _ = build_ics(case, size="full")
    t0 = time.perf_counter()
    eng = engine_c.Engine(state, params, threads=threads, mode=mode)
    t_create = time.perf_counter() - t0
    t0 = time.perf_counter()
    eng.initialise()
    t_init = time.perf_counter() - t0
    eng.step()  # warm-up (first rebuild after the h solve, page faults)
    walls, tasked, untasked, overhead, ntasks, busy, rebuilt, hit = [], [], [], [], [], [], 0, []
    for _ in range(steps):
        eng.step()
        st = eng.stats()
        walls.append(st["wall"])
        tasked.append(st["tasked"])
        untasked.append(st["untasked"])
        overhead.append(st["sched_overhead"])
        ntasks.append(st["ntasks"])
        busy.append(sum(st["busy"]))
        rebuilt += st["rebuilt"]
        hit.append(st["h_iterations"])
    n = state.n
    eng.close()
    wall = float(np.sum(walls))
    return {
        "case": case, "mode": mode, "threads": threads, "n": n, "steps": steps,
        "create_s": t_create, "initialise_s": t_init,
        "us_per_particle_step": 1e6 * wall / (n * steps),
        "tasks_per_step": float(np.mean(ntasks)),
        "overhead_us_per_task": 1e6 * float(np.sum(overhead)) / float(np.sum(ntasks)),
        "untasked_fraction": float(np.sum(untasked)) / wall,
        "busy_fraction": float(np.sum(busy)) / (threads * float(np.sum(tasked))),
        "rebuilds": rebuilt, "h_iterations_max": int(max(hit)),
        "max_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0,
    }


def interleave(case: str, mode: str, steps: int) -> dict:
    """1- and 2-thread engines stepping alternately in one process (best step of each).

    On a machine shared with other jobs this keeps both measurements in the same
    conditions; compare with a two-thread spin loop run just before and after.
    """
    import jax

    jax.config.update("jax_enable_x64", True)
    from jaxsph import engine_c
    from jaxsph.cases import build_ics

    state, params, _ = build_ics(case, size="full")
    engines = {t: engine_c.Engine(state, params, threads=t, mode=mode) for t in (1, 2)}
    for eng in engines.values():
        eng.initialise()
        eng.step()
    walls = {1: [], 2: []}
    for _ in range(steps):
        for t, eng in engines.items():
            eng.step()
            walls[t].append(eng.stats()["wall"])
    for eng in engines.values():
        eng.close()
    best1, best2 = min(walls[1]), min(walls[2])
    return {"case": case, "mode": mode, "us_1thread": 1e6 * best1 / state.n,
            "us_2threads": 1e6 * best2 / state.n, "efficiency": best1 / (2 * best2)}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--steps", type=int, default=3)
    ap.add_argument("--threads", type=int, nargs="+", default=[1, 2])
    ap.add_argument("--cases", nargs="+", default=["sod_3d", "sedov_3d"])
    ap.add_argument("--modes", nargs="+", default=["symmetric", "deterministic"])
    ap.add_argument("--markdown", action="store_true", help="print RESULTS.md table rows")
    ap.add_argument("--interleave", action="store_true",
                    help="alternate 1- and 2-thread steps in one process (shared machines)")
    ap.add_argument("--one", help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.interleave:
        for case in args.cases:
            for mode in args.modes:
                print(json.dumps(interleave(case, mode, max(args.steps, 4))), flush=True)
        return 0
    if args.one:
        case, mode, threads = args.one.split(",")
        print(json.dumps(run_one(case, mode, int(threads), args.steps)))
        return 0
    rows = []
    for case in args.cases:
        for mode in args.modes:
            for threads in args.threads:
                out = subprocess.run([sys.executable, __file__, "--one", f"{case},{mode},{threads}",
                                      "--steps", str(args.steps)], capture_output=True, text=True,
                                     check=True)
                row = json.loads(out.stdout.strip().splitlines()[-1])
                rows.append(row)
                print(json.dumps(row), flush=True)
    base = {(r["case"], r["mode"]): r["us_per_particle_step"] for r in rows if r["threads"] == 1}
    for r in rows:
        b = base.get((r["case"], r["mode"]))
        r["efficiency"] = b / (r["threads"] * r["us_per_particle_step"]) if b else float("nan")
    if args.markdown:
        print(f"\nmachine: {platform.node()} {platform.processor() or platform.machine()}, "
              f"python {platform.python_version()}, date {time.strftime('%Y-%m-%d')}\n")
        print("| case | N | mode | threads | µs/particle-step | efficiency | tasks/step | "
              "overhead µs/task | non-tasked | busy | rebuilds | peak RSS MB |")
        print("|---|---|---|---|---|---|---|---|---|---|---|---|")
        for r in rows:
            print(f"| {r['case']} | {r['n']} | {r['mode']} | {r['threads']} | "
                  f"{r['us_per_particle_step']:.2f} | {r['efficiency']:.0%} | "
                  f"{r['tasks_per_step']:.0f} | {r['overhead_us_per_task']:.2f} | "
                  f"{r['untasked_fraction']:.1%} | {r['busy_fraction']:.0%} | {r['rebuilds']} | "
                  f"{r['max_rss_mb']:.0f} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
