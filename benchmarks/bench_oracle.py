"""Time the JAX oracle: one step on Sedov-like lattices beside the C engine, cold starts.

**Steps** (default mode). Each size runs in its own subprocess (so ``ru_maxrss`` is
that size's peak memory): unit box, rho0 = 1, h = eta/n, u small (P0 = 1e-6), at
rest unless ``--stir`` gives every particle a random velocity (then the h solve
needs several Newton iterations and the Balsara switch is live). A step is
kick1 + drift + neighbour build + density + h solve + prepare force + force +
kick2 + time step, at fixed capacities, timed after a warm-up call (median of
``--repeat`` calls). With ``--c-threads T ...`` the same initialised state is then
handed to the C engine (global step, symmetric mode) at each thread count, which
takes one warm-up step and ``--repeat`` timed steps (median), in the same
subprocess. Prints a table and the least-squares exponent of time against N.

**Cold starts** (``--cold CASE ...``): ``jaxsph validate CASE`` in fresh processes,
wall time from process start to exit: the oracle with an empty persistent
compilation cache, the oracle again (the cache the first run filled), and the C
engine; each oracle process counts its XLA compilations (``jax.monitoring``: all,
those of programs that took 0.5 s or more, and persistent-cache hits). With
``--baseline-src DIR`` (a checkout of the code before, e.g. ``git worktree add``)
the oracle runs once more from that tree, in the same session.

Usage::

    PYTHONPATH=. python benchmarks/bench_oracle.py [--sizes 16 32 48 64] [--repeat 5] \
        [--stir 0.1] [--c-threads 1 2]
    PYTHONPATH=. python benchmarks/bench_oracle.py --cold sod_1d [--baseline-src DIR]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import resource
import subprocess
import sys
import time


def _c_steps(state, params, threads: int, repeat: int) -> dict:
    """C engine steps (global step, symmetric mode) from ``state``: median of ``repeat``."""
    import numpy as np

    from jaxsph import engine_c

    eng = engine_c.Engine.from_state(state, params.replace(integrator="global"),
                                     threads=threads)
    try:
        eng.step()                          # warm-up (cells, first rebuild)
        walls = []
        for _ in range(repeat):
            t0 = time.perf_counter()
            eng.step()
            walls.append(time.perf_counter() - t0)
    finally:
        eng.close()
    return dict(threads=threads, s_per_step=float(np.median(walls)), t_min=float(min(walls)))


def _one(n: int, repeat: int, stir: float, c_threads=()) -> dict:
    import jax
    import numpy as np

    import jaxsph  # noqa: F401  (enables x64)
    from jaxsph import driver
    from jaxsph.oracle.state import Params, State

    g = (np.arange(n) + 0.5) / n
    x = np.stack(np.meshgrid(g, g, g, indexing="ij"), -1).reshape(-1, 3)
    n_part = x.shape[0]
    rng = np.random.default_rng(0)
    v = rng.normal(scale=stir, size=x.shape) if stir > 0 else np.zeros_like(x)
    u = np.full(n_part, 1e-6 / (2.0 / 3.0))
    state = State.from_arrays(x=x, v=v, m=np.full(n_part, 1.0 / n_part),
                              h=np.full(n_part, 1.2348 / n), u=u)
    params = Params(dim=3)
    t0 = time.perf_counter()
    state = driver.initialise(state, params)
    t_init = time.perf_counter() - t0
    grid = driver.allocate(state, params)
    dt = state.dt
    t0 = time.perf_counter()
    new, diag = driver.step_jit(state, params, dt, grid)
    jax.block_until_ready(new)
    t_first = time.perf_counter() - t0
    assert int(diag.error) == 0, int(diag.error)
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        new, diag = driver.step_jit(state, params, dt, grid)
        jax.block_until_ready(new)
        times.append(time.perf_counter() - t0)
    maxrss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    c_rows = [_c_steps(state, params, t, repeat) for t in c_threads]
    return dict(n=n, N=n_part, s_per_step=float(np.median(times)), t_min=float(min(times)),
                c=c_rows,
                t_first=t_first, t_init=t_init, iterations=int(diag.iterations),
                K=max(lv.max_neighbours for lv in grid.levels),
                C=max(lv.home_capacity for lv in grid.levels),
                ncell=[list(lv.ncell) for lv in grid.levels],
                max_count=int(np.max(np.asarray(diag.max_count))), maxrss_mib=maxrss)


_COUNTING = """
import collections, sys, time
t0 = time.time()
from jax._src import monitoring
stats = collections.Counter()
def _dur(name, secs, fun_name=None, **kw):
    if name == "/jax/core/compile/backend_compile_duration":
        stats["compiles"] += 1
        stats["compile_s"] += secs
        if secs >= 0.5:
            stats["large"] += 1
monitoring.register_event_duration_secs_listener(_dur)
monitoring.register_event_listener(lambda name, **kw: stats.update(
    ["hits"] if name == "/jax/compilation_cache/cache_hits" else []))
src = sys.argv[1]
if src:
    sys.path.insert(0, src)
    sys.meta_path[:] = [f for f in sys.meta_path if "edirect" not in type(f).__name__]
from jaxsph import cli
rc = cli.main(sys.argv[2:])
print("COUNTS", dict(stats), flush=True)
sys.exit(rc)
"""


def _validate(case: str, engine: str, out: str, env: dict, src: str = "") -> dict:
    """``jaxsph validate CASE --engine ENGINE`` in a fresh process: wall time, counts."""
    args = ["validate", case, "--engine", engine, "--quiet", "-o", out]
    if engine == "c":
        cmd = [sys.executable, "-m", "jaxsph.cli", *args]
    else:
        cmd = [sys.executable, "-c", _COUNTING, src, *args]
    t0 = time.perf_counter()
    res = subprocess.run(cmd, capture_output=True, text=True, env=env)
    wall = time.perf_counter() - t0
    row = dict(case=case, engine=engine, wall_s=wall, rc=res.returncode,
               src=src or "this tree")
    for line in res.stdout.splitlines():
        if line.startswith("COUNTS "):
            row.update(eval(line[len("COUNTS "):]))  # noqa: S307 - our own dict literal
        if line.startswith(case + " ("):
            row["summary"] = line
    if res.returncode != 0:
        row["stderr"] = res.stderr[-2000:]
    return row


def cold(cases, baseline_src: str | None = None) -> list[dict]:
    """Cold-start rows of every case (see the module docstring)."""
    import tempfile

    rows = []
    for case in cases:
        with tempfile.TemporaryDirectory() as tmp:
            env = dict(os.environ, JAXSPH_JIT_CACHE=os.path.join(tmp, "jit"))
            env.pop("JAX_COMPILATION_CACHE_DIR", None)
            out = os.path.join(tmp, "out")
            plan = [("empty cache", "jax", ""), ("cache of run 1", "jax", ""),
                    ("C engine", "c", "")]
            if baseline_src:
                plan.append(("before (baseline)", "jax", baseline_src))
            for label, engine, src in plan:
                row = _validate(case, engine, out, env, src)
                row["run"] = label
                rows.append(row)
                if engine == "jax":
                    # A program loaded from the persistent cache is reported as a compile too.
                    row["compiled"] = row.get("compiles", 0) - row.get("hits", 0)
                print(f"{case:9s} {label:18s} {row['wall_s']:7.1f} s  rc={row['rc']}  "
                      f"XLA programs={row.get('compiles', '-')} (>=0.5 s: "
                      f"{row.get('large', '-')}; {row.get('compile_s', 0):.1f} s)  "
                      f"from cache={row.get('hits', '-')}  compiled={row.get('compiled', '-')}",
                      flush=True)
    return rows


def main(argv=None) -> int:
    """Run the sizes in subprocesses and print the table."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=[16, 32, 48, 64])
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--stir", type=float, default=0.0,
                    help="rms of random particle velocities (0: lattice at rest)")
    ap.add_argument("--c-threads", type=int, nargs="*", default=[],
                    help="also time the C engine from the same state at these thread counts")
    ap.add_argument("--cold", nargs="+", metavar="CASE",
                    help="cold-start validate runs of these cases instead of steps")
    ap.add_argument("--baseline-src", help="with --cold: also run the oracle from this tree")
    ap.add_argument("--json", help="also write the rows to this file")
    ap.add_argument("--child", type=int, help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.child:
        print(json.dumps(_one(args.child, args.repeat, args.stir, args.c_threads)))
        return 0
    if args.cold:
        rows = cold(args.cold, args.baseline_src)
        if args.json:
            with open(args.json, "w") as fh:
                json.dump(rows, fh, indent=1)
        return 0
    rows = []
    for n in args.sizes:
        cmd = [sys.executable, __file__, "--child", str(n), "--repeat", str(args.repeat),
               "--stir", str(args.stir), "--c-threads", *map(str, args.c_threads)]
        out = subprocess.run(cmd, capture_output=True, text=True, env=os.environ.copy())
        if out.returncode != 0:
            print(out.stderr, file=sys.stderr)
            return 1
        rows.append(json.loads(out.stdout.strip().splitlines()[-1]))
        r = rows[-1]
        print(f"n={n:3d} N={r['N']:7d}  {r['s_per_step']:.3f} s/step  "
              f"{1e6 * r['s_per_step'] / r['N']:.2f} us/particle-step  "
              f"peak {r['maxrss_mib']:.0f} MiB  (K={r['K']}, C={r['C']}, "
              f"h iterations {r['iterations']})", flush=True)
        for c in r["c"]:
            print(f"        C engine {c['threads']} thread(s): {c['s_per_step']:.3f} s/step  "
                  f"(oracle / C = {r['s_per_step'] / c['s_per_step']:.2f})", flush=True)
    import numpy as np

    exponent = float("nan")
    if len(rows) >= 2:
        logn = np.log([r["N"] for r in rows])
        logt = np.log([r["s_per_step"] for r in rows])
        exponent = float(np.polyfit(logn, logt, 1)[0])
    print()
    print("| n | N | s/step | µs per particle-step | peak RSS (MiB) | K | h iterations |")
    print("|---|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['n']} | {r['N']} | {r['s_per_step']:.3f} | "
              f"{1e6 * r['s_per_step'] / r['N']:.2f} | {r['maxrss_mib']:.0f} | {r['K']} | "
              f"{r['iterations']} |")
    if args.c_threads:
        print("\n| n | N | oracle s/step | " + " | ".join(
            f"C {t} thr s/step | oracle/C {t} thr" for t in args.c_threads) + " |")
        print("|---|---|---|" + "---|---|" * len(args.c_threads))
        for r in rows:
            cells = " | ".join(f"{c['s_per_step']:.3f} | {r['s_per_step'] / c['s_per_step']:.2f}"
                               for c in r["c"])
            print(f"| {r['n']} | {r['N']} | {r['s_per_step']:.3f} | {cells} |")
    print(f"\nfitted exponent of time vs N: {exponent:.3f}  "
          f"(python {platform.python_version()}, {os.cpu_count()} cpus)")
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(dict(rows=rows, exponent=exponent, stir=args.stir), fh, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
