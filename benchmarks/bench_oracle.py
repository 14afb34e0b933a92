"""Time one jitted step of the JAX oracle on Sedov-like simple cubic lattices.

Each size runs in its own subprocess (so ``ru_maxrss`` is that size's peak
memory): unit box, rho0 = 1, h = eta/n, u small (P0 = 1e-6), at rest unless
``--stir`` gives every particle a random velocity (then the h solve needs
several Newton iterations and the Balsara switch is live). A step is
kick1 + drift + neighbour build + density + h solve + prepare force + force +
kick2 + time step, at fixed capacities, timed after a warm-up call (median of
``--repeat`` calls). Prints a table and the least-squares exponent of time
against N.

Usage::

    PYTHONPATH=. python benchmarks/bench_oracle.py [--sizes 16 32 48 64] [--repeat 5]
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


def _one(n: int, repeat: int, stir: float) -> dict:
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
    return dict(n=n, N=n_part, s_per_step=float(np.median(times)), t_min=float(min(times)),
                t_first=t_first, t_init=t_init, iterations=int(diag.iterations),
                K=max(lv.max_neighbours for lv in grid.levels),
                C=max(lv.home_capacity for lv in grid.levels),
                ncell=[list(lv.ncell) for lv in grid.levels],
                max_count=int(np.max(np.asarray(diag.max_count))),
                maxrss_mib=resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024)


def main(argv=None) -> int:
    """Run the sizes in subprocesses and print the table."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=[16, 32, 48, 64])
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--stir", type=float, default=0.0,
                    help="rms of random particle velocities (0: lattice at rest)")
    ap.add_argument("--json", help="also write the rows to this file")
    ap.add_argument("--child", type=int, help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.child:
        print(json.dumps(_one(args.child, args.repeat, args.stir)))
        return 0
    rows = []
    for n in args.sizes:
        cmd = [sys.executable, __file__, "--child", str(n), "--repeat", str(args.repeat),
               "--stir", str(args.stir)]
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
    print(f"\nfitted exponent of time vs N: {exponent:.3f}  "
          f"(python {platform.python_version()}, {os.cpu_count()} cpus)")
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(dict(rows=rows, exponent=exponent, stir=args.stir), fh, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
