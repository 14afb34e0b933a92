"""Time and peak memory of one reverse-mode gradient through K steps against the forward run.

Issue 5's benchmark: ``jax.grad`` of a scalar of the final state (``sum m u +
sum rho``) with respect to the initial arrays ``x v u m``, through
`jaxsph.gradients.simulate` (initialisation + K fixed-dt KDK steps, two-level
``jax.checkpoint``), against the forward run of the same function, at 10 and
100 steps, in 1D and 3D, for about 1e3, 1e4 and 1e5 particles.

The state is a stirred lattice in the unit box (1D: N points; 3D: n^3 with
n = 10, 22, 46): rho = 1, u = 1 (c = 1.05), random velocities of rms 0.1 on the
active axes, h = eta / n; the h solve takes about three Newton iterations per
step. dt = 0.5 x the initial CFL step, fixed. Capacities come from
`gradients.plan` (its defaults: search margin 1.3, so that the h solve never
needs the in-step table rebuild, capacity head-room 1.5; it runs the K steps
forward once, outside the timings, and reallocates until no step overflows), and
the timed runs' error bits are checked. The forward run uses the plan's grid with
the forward oracle's ``row_chunk_pairs`` (`cells.ROW_CHUNK_PAIRS`: the pair
geometry held whole up to 2^23 pairs a level); the gradient uses the plan's grid
as it is (row chunks of at most `gradients.GRADIENT_ROW_CHUNK_PAIRS` pairs).

Each configuration runs in its own subprocess, so ``ru_maxrss`` is its own peak:
first the forward program (compiled, then timed: best of 3 when a call takes
under 10 s, else one call), then the gradient program; the peak RSS is read
after each, so the gradient's figure is the process peak (>= the forward one).
XLA's own buffer requirement of each compiled program (arguments + outputs +
temporaries, `Compiled.memory_analysis`) is reported beside it.

A configuration whose estimated cost (forward time extrapolated from the
smaller run, times 6 for forward + gradient) exceeds ``--budget`` seconds is
skipped and listed as such.

Usage::

    python benchmarks/bench_gradients.py [--budget 240] [--json out.json] [--markdown]
"""

from __future__ import annotations

import argparse
import functools
import json
import os
import platform
import resource
import subprocess
import sys
import time

#: (dim, lattice points per axis) -> about 1e3, 1e4, 1e5 particles.
SIZES = {1: (1000, 10000, 100000), 3: (10, 22, 46)}
STEPS = (10, 100)


def _rss_mib() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def _state(dim: int, n: int):
    import numpy as np

    from jaxsph.oracle.state import Params, State

    g = (np.arange(n) + 0.5) / n
    if dim == 3:
        x = np.stack(np.meshgrid(g, g, g, indexing="ij"), -1).reshape(-1, 3)
    else:
        x = np.zeros((n, 3))
        x[:, 0] = g
    n_part = x.shape[0]
    rng = np.random.default_rng(0)
    v = np.zeros_like(x)
    v[:, :dim] = rng.normal(scale=0.1, size=(n_part, dim))
    state = State.from_arrays(x=x, v=v, m=np.full(n_part, 1.0 / n_part),
                              h=np.full(n_part, 1.2348 / n), u=np.ones(n_part))
    return state, Params(dim=dim)


#: A call faster than this is repeated (best of 3): runs of a few seconds vary by
#: 10-20 % on the shared 2-core VM.
REPEAT_BELOW_S = 10.0


def _timed(fn, args):
    import jax

    times = []
    for _ in range(3):
        t0 = time.perf_counter()
        out = fn(*args)
        jax.block_until_ready(out)
        times.append(time.perf_counter() - t0)
        if times[-1] > REPEAT_BELOW_S:
            break
    return out, min(times)


#: A gradient whose XLA buffers exceed this fraction of the machine's memory is not run.
MEMORY_FRACTION = 0.8


def _memory_bytes() -> int | None:
    try:
        with open("/proc/meminfo") as f:
            return int(f.readline().split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        return None


def _xla_bytes(compiled) -> int | None:
    try:
        m = compiled.memory_analysis()
        return int(m.argument_size_in_bytes + m.output_size_in_bytes + m.temp_size_in_bytes
                   - m.alias_size_in_bytes)
    except Exception:   # noqa: BLE001 - not every backend reports it
        return None


def _one(dim: int, n: int, steps: int, factor: float) -> dict:
    import jax
    import jax.numpy as jnp

    import jaxsph  # noqa: F401  (64-bit)
    from jaxsph import gradients
    from jaxsph.oracle import cells

    state, params = _state(dim, n)
    t0 = time.perf_counter()
    plan = gradients.plan(state, params, steps, safety=0.5, capacity_factor=factor)
    dt, grid = plan.dt, plan.grid
    t_setup = time.perf_counter() - t0
    rss_setup = _rss_mib()

    def run(x, v, u, m, grid):
        final, diag = gradients.simulate(state.replace(x=x, v=v, u=u, m=m), params, steps, dt,
                                         grid)
        return jnp.sum(final.m * final.u) + jnp.sum(final.rho), (diag.error, diag.rebuilds,
                                                                  diag.iterations)

    args = (state.x, state.v, state.u, state.m)
    # The forward run holds its pair geometry as the forward oracle does; the
    # gradient takes the plan's grid (row chunks above GRADIENT_ROW_CHUNK_PAIRS).
    fwd_grid = grid.replace(row_chunk_pairs=cells.ROW_CHUNK_PAIRS)
    t0 = time.perf_counter()
    fwd = jax.jit(functools.partial(run, grid=fwd_grid)).lower(*args).compile()
    t_compile_fwd = time.perf_counter() - t0
    (value, (err, rebuilds, iterations)), t_fwd = _timed(fwd, args)
    rss_fwd = _rss_mib()
    if int(err):
        return dict(error=int(err))
    grad_fn = jax.jit(jax.grad(functools.partial(run, grid=grid), argnums=(0, 1, 2, 3),
                               has_aux=True))
    t0 = time.perf_counter()
    grad = grad_fn.lower(*args).compile()
    t_compile_grad = time.perf_counter() - t0
    need, have = _xla_bytes(grad), _memory_bytes()
    if need and have and need > MEMORY_FRACTION * have:
        # Measured forward; the gradient's own buffers cannot fit: report, do not run.
        return dict(dim=dim, n=n, N=int(state.n), steps=steps, t_fwd=t_fwd,
                    rss_fwd_mib=rss_fwd, xla_fwd_mib=(_xla_bytes(fwd) or 0) / 2**20,
                    xla_grad_mib=need / 2**20, t_compile_fwd=t_compile_fwd,
                    t_compile_grad=t_compile_grad,
                    skipped=f"gradient needs {need / 2**30:.1f} GiB of XLA buffers, "
                            f"machine has {have / 2**30:.1f} GiB")
    (g, (err_g, _, _)), t_grad = _timed(grad, args)
    rss_grad = _rss_mib()
    finite = all(bool(jnp.all(jnp.isfinite(a))) for a in g)
    return dict(dim=dim, n=n, N=int(state.n), steps=steps, dt=dt, error=int(err) | int(err_g),
                finite=finite, K=[lv.max_neighbours for lv in grid.levels],
                rebuilds=int(rebuilds), h_iterations=int(iterations),
                t_setup=t_setup, t_compile_fwd=t_compile_fwd, t_compile_grad=t_compile_grad,
                t_fwd=t_fwd, t_grad=t_grad, ratio=t_grad / t_fwd,
                rss_setup_mib=rss_setup, rss_fwd_mib=rss_fwd, rss_grad_mib=rss_grad,
                xla_fwd_mib=(_xla_bytes(fwd) or 0) / 2**20,
                xla_grad_mib=(_xla_bytes(grad) or 0) / 2**20, value=float(value))


def _child(dim, n, steps) -> dict:
    cmd = [sys.executable, __file__, "--child", str(dim), str(n), str(steps)]
    out = subprocess.run(cmd, capture_output=True, text=True, check=False)
    if out.returncode != 0:
        return dict(dim=dim, n=n, steps=steps, failed=out.stderr[-2000:])
    return json.loads(out.stdout.strip().splitlines()[-1])


def _machine() -> dict:
    model = ""
    try:
        with open("/proc/cpuinfo") as f:
            model = next((ln.split(":", 1)[1].strip() for ln in f if ln.startswith("model name")),
                         "")
    except OSError:
        pass
    import jax

    mem = ""
    try:
        with open("/proc/meminfo") as f:
            mem = f.readline().split(":", 1)[1].strip()
    except OSError:
        pass
    return dict(cpu=model, nproc=os.cpu_count(), memory=mem, python=platform.python_version(),
                jax=jax.__version__, date=time.strftime("%Y-%m-%d"))


def _seconds(t: float) -> str:
    """Three significant figures, without an exponent for runs of 1000 s or more."""
    return f"{t:.3g}" if t < 1000 else f"{t:.0f}"


def markdown(rows) -> str:
    """The RESULTS.md table."""
    head = ("| dim | N | steps | forward s | gradient s | gradient / forward | "
            "peak RSS forward MiB | peak RSS gradient MiB | XLA buffers forward / gradient MiB "
            "| compile fwd / grad s |\n|---|---|---|---|---|---|---|---|---|---|\n")
    lines = []
    for r in rows:
        if "skipped" in r and "t_fwd" in r:
            lines.append(f"| {r['dim']}D | {r['N']} | {r['steps']} | {_seconds(r['t_fwd'])} | "
                         f"not run: {r['skipped']} | | {r['rss_fwd_mib']:.0f} | | "
                         f"{r['xla_fwd_mib']:.0f} / {r['xla_grad_mib']:.0f} | "
                         f"{r['t_compile_fwd']:.0f} / {r['t_compile_grad']:.0f} |")
            continue
        if "skipped" in r:
            lines.append(f"| {r['dim']}D | {r['N']} | {r['steps']} | skipped: {r['skipped']} "
                         "| | | | | | |")
            continue
        if "failed" in r or r.get("error"):
            lines.append(f"| {r['dim']}D | {r.get('N', r['n'])} | {r['steps']} | failed | "
                         "| | | | | |")
            continue
        lines.append(
            f"| {r['dim']}D | {r['N']} | {r['steps']} | {_seconds(r['t_fwd'])} | "
            f"{_seconds(r['t_grad'])} | "
            f"{r['ratio']:.2f} | {r['rss_fwd_mib']:.0f} | {r['rss_grad_mib']:.0f} | "
            f"{r['xla_fwd_mib']:.0f} / {r['xla_grad_mib']:.0f} | "
            f"{r['t_compile_fwd']:.0f} / {r['t_compile_grad']:.0f} |")
    return head + "\n".join(lines) + "\n"


def main(argv=None) -> int:
    """Run every configuration in its own subprocess and print the table."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--dims", type=int, nargs="+", default=[1, 3])
    ap.add_argument("--steps", type=int, nargs="+", default=list(STEPS))
    ap.add_argument("--budget", type=float, default=240.0,
                    help="skip a configuration estimated to take longer (s)")
    ap.add_argument("--sizes", type=int, nargs="+",
                    help="lattice points per axis to run (default: all of SIZES for the dim)")
    ap.add_argument("--json", help="write the rows to this file")
    ap.add_argument("--markdown", action="store_true", help="print the RESULTS.md table")
    ap.add_argument("--child", type=int, nargs=3, help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.child:
        dim, n, steps = args.child
        row = _one(dim, n, steps, 1.5)
        if row.get("error"):
            row = _one(dim, n, steps, 2.0)
        print(json.dumps(row))
        return 0
    rows, t_start = [], time.perf_counter()
    for dim in args.dims:
        per_step = {}                  # N -> forward seconds per step, measured
        for n in [m for m in SIZES[dim] if not args.sizes or m in args.sizes]:
            n_part = n ** dim
            for steps in sorted(args.steps):
                known = [(big_n, t) for big_n, t in per_step.items()]
                est = None
                if known:
                    big_n, t = max(known)
                    est = 6.0 * t * steps * n_part / big_n
                if est is not None and est > args.budget:
                    rows.append(dict(dim=dim, n=n, N=n_part, steps=steps,
                                     skipped=f"estimated {est:.0f} s > budget {args.budget:.0f} s"))
                    print(f"{dim}D N={n_part} steps={steps}: skipped (estimated {est:.0f} s)",
                          flush=True)
                    continue
                t0 = time.perf_counter()
                row = _child(dim, n, steps)
                rows.append(row)
                if "t_fwd" in row:
                    per_step[n_part] = max(per_step.get(n_part, 0.0), row["t_fwd"] / steps)
                if "t_grad" in row:
                    print(f"{dim}D N={row['N']} steps={steps}: forward {row['t_fwd']:.3g} s, "
                          f"gradient {row['t_grad']:.3g} s (x{row['ratio']:.2f}), peak RSS "
                          f"{row['rss_fwd_mib']:.0f} / {row['rss_grad_mib']:.0f} MiB "
                          f"[{time.perf_counter() - t0:.0f} s]", flush=True)
                else:
                    print(f"{dim}D n={n} steps={steps}: {row}", flush=True)
    total = time.perf_counter() - t_start
    machine = _machine()
    if args.json:
        with open(args.json, "w") as f:
            json.dump(dict(machine=machine, total_s=total, rows=rows), f, indent=2)
    print(f"machine: {machine}; total {total:.0f} s")
    if args.markdown:
        print(markdown(rows))
    return 0


if __name__ == "__main__":
    sys.exit(main())
