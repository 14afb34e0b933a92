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
    python benchmarks/bench_engine_c.py --baseline REV [--steps 10] [--threads 1 2]
                                        [--cases ...] [--modes ...] [--whole sod_3d]

``--baseline REV`` (issue 17) compares this checkout's engine with the one of commit
REV side by side: REV's ``reference_c/`` and ``jaxsph/`` are extracted with ``git
archive`` into ``build/baseline-REV/`` and its library built there with the flags of
the default ``pip install .`` build (CMake Release, ``-O3 -ffp-contract=off``). Each
engine runs in its own worker subprocess that imports *its own commit's* ``jaxsph``
(the ctypes API differs between commits) and reports a hash of the initial state it
built, which must agree. For every (case, mode, threads) both workers initialise, take
one warm-up step, then ``--steps`` all-active (global) steps *interleaved*: baseline,
new, baseline, new, ...; the table gives the median wall time per step of each and
the ratio new / baseline, and the 2-thread efficiency t1 / (2 t2) of each engine; also
the median process CPU time per step (all threads: on a shared machine a 1-thread
ratio of CPU times is less disturbed by other jobs than one of wall times).
``--whole CASE`` also runs CASE to its end time with both engines, interleaved (the
engine with less stepping time so far takes the next step): the baseline with the
global step (it has no other), the new engine with the global step and with the
case's own integrator (time bins), at 1 thread (``--whole-threads``).

Not a test: timings go to benchmarks/RESULTS.md by hand (``--markdown`` prints rows).
"""

from __future__ import annotations

import argparse
import json
import platform
import re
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


# -- issue 17: this checkout against a baseline commit, in worker subprocesses --------

REPO = Path(__file__).resolve().parent.parent


def build_baseline(rev: str) -> tuple[Path, Path]:
    """Extract commit ``rev`` into build/baseline-REV and build its library there.

    Returns the extracted tree (its ``jaxsph`` package) and the library path.
    """
    sha = subprocess.run(["git", "-C", str(REPO), "rev-parse", "--short", rev], check=True,
                         capture_output=True, text=True).stdout.strip()
    root = REPO / "build" / f"baseline-{sha}"
    lib = root / "build" / "librefsph.so"
    if not lib.is_file():
        root.mkdir(parents=True, exist_ok=True)
        archive = subprocess.run(["git", "-C", str(REPO), "archive", sha, "reference_c",
                                  "jaxsph"], check=True, capture_output=True).stdout
        subprocess.run(["tar", "-x", "-C", str(root)], input=archive, check=True)
        subprocess.run(["cmake", "-S", str(root / "reference_c"), "-B", str(root / "build"),
                        "-DCMAKE_BUILD_TYPE=Release", "-DREFSPH_BUILD_TESTS=OFF"], check=True,
                       capture_output=True)
        subprocess.run(["cmake", "--build", str(root / "build"), "-j2", "--target",
                        "refsph_lib"], check=True, capture_output=True)
    return root, lib


def this_library() -> Path:
    """The library this checkout's binding loads (checked against its sources)."""
    from jaxsph import refsph_lib

    return Path(refsph_lib.find_library())


class Worker:
    """One engine in a subprocess that imports the jaxsph package under ``root``."""

    def __init__(self, label, root, lib, case, threads, mode, integrator="global"):
        import os

        env = dict(os.environ, JAXSPH_REFSPH_LIB=str(lib))
        self.label = label
        self.proc = subprocess.Popen(
            [sys.executable, __file__, "--worker", str(root), case, str(threads), mode,
             integrator, SIZE], stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True, env=env)
        self._hello = None

    @property
    def hello(self) -> dict:
        """The worker's first line (after its engine's initialise); workers start together."""
        if self._hello is None:
            self._hello = self._reply()
        return self._hello

    def _reply(self) -> dict:
        line = self.proc.stdout.readline()
        if not line:
            raise RuntimeError(f"worker {self.label} exited ({self.proc.wait()})")
        return json.loads(line)

    def ask(self, command: str) -> dict:
        self.proc.stdin.write(command + "\n")
        self.proc.stdin.flush()
        return self._reply()

    def close(self) -> None:
        try:
            self.ask("quit")
        except (RuntimeError, BrokenPipeError):
            pass
        self.proc.wait()


#: Case size of the --baseline runs (``full``; ``--size ci`` for a quick smoke run).
SIZE = "full"


def worker_main(root: str, case: str, threads: int, mode: str, integrator: str,
                size: str = "full") -> int:
    """The worker loop (``--worker``): commands on stdin, one JSON line per reply.

    Commands: ``step`` (one step: CFL step, or the next tick with bins; the last one
    lands on the end time), ``quit``. The first line is the hello: the state's hash.
    """
    import dataclasses
    import hashlib

    # The package of the commit under test, not an editable install of another checkout.
    sys.meta_path[:] = [f for f in sys.meta_path if "_editable" not in type(f).__module__]
    sys.path.insert(0, root)
    import os

    from jaxsph import engine_c as ec  # noqa: E402  (after the path is set)

    lib_id = re.search(rb"refsph-build-id:([0-9a-f]{64})",
                       Path(os.environ["JAXSPH_REFSPH_LIB"]).read_bytes())
    if lib_id:  # the worker loads exactly the library it was given
        os.environ["JAXSPH_REFSPH_BUILD_ID"] = lib_id.group(1).decode()
    import jax
    import numpy as np

    jax.config.update("jax_enable_x64", True)
    from jaxsph.cases import build_ics

    state, params, info = build_ics(case, size=size)
    if hasattr(params, "integrator"):
        params = dataclasses.replace(params, integrator=integrator)
    elif integrator != "global":
        raise SystemExit(f"this commit has no integrator {integrator!r}")
    digest = hashlib.sha256()
    for name in ("x", "v", "m", "h", "u"):
        digest.update(np.ascontiguousarray(np.asarray(getattr(state, name))).tobytes())
    eng = ec.Engine(state, params, threads=threads, mode=mode)
    t_end = float(info.t_end)
    bins = integrator == "bins"
    if bins:
        from jaxsph.oracle import timeline

        eng.set_timeline(0.0, t_end, 0)
        n_out = int(timeline.output_tick(t_end, 0.0, t_end))
    eng.initialise()
    print(json.dumps({"hash": digest.hexdigest()[:16], "n": int(state.n), "t_end": t_end,
                      "library": os.environ["JAXSPH_REFSPH_LIB"]}), flush=True)
    done = False
    for line in sys.stdin:
        if line.strip() == "quit":
            break
        cpu0 = time.process_time()
        if bins:
            eng.step()
            done = eng.next_tick > n_out
        else:
            t, dt = float(eng.time), float(eng.dt)
            last = t + dt >= t_end * (1 - 1e-12)
            eng.step(t_end - t if last else None)
            done = last
        cpu = time.process_time() - cpu0
        st = eng.stats()
        print(json.dumps({"wall": st["wall"], "cpu": cpu, "done": done,
                          "h_iterations": st["h_iterations"], "rebuilt": bool(st["rebuilt"]),
                          "updates": int(st.get("nactive", state.n)), "ntasks": st["ntasks"]}),
              flush=True)
    eng.close()
    return 0


def compare_steps(base, new, case, mode, threads, steps) -> dict:
    """Baseline and new engine on one configuration, steps interleaved."""
    wb = Worker("baseline", base[0], base[1], case, threads, mode)
    wn = Worker("new", REPO, new, case, threads, mode)
    # The initial states must be the same (and both engines initialised) before stepping.
    if wb.hello["hash"] != wn.hello["hash"]:
        raise RuntimeError(f"{case}: the two commits built different initial states")
    walls = {"baseline": [], "new": []}
    cpus = {"baseline": [], "new": []}
    hit = {"baseline": [], "new": []}
    for k in range(steps + 1):  # the first step is a warm-up
        for w in (wb, wn):
            r = w.ask("step")
            if k > 0:
                walls[w.label].append(r["wall"])
                cpus[w.label].append(r["cpu"])
                hit[w.label].append(r["h_iterations"])
    wb.close()
    wn.close()
    import statistics

    med = {k: statistics.median(v) for k, v in walls.items()}
    cpu = {k: statistics.median(v) for k, v in cpus.items()}
    return {"baseline_cpu_s": cpu["baseline"], "new_cpu_s": cpu["new"],
            "cpu_ratio": cpu["new"] / cpu["baseline"], "case": case, "mode": mode,
            "threads": threads, "n": wn.hello["n"],
            "steps": steps, "baseline_s": med["baseline"], "new_s": med["new"],
            "ratio": med["new"] / med["baseline"], "walls": walls, "h_iterations": hit}


def whole_run(base, new, case, threads) -> list[dict]:
    """Whole runs to the end time, interleaved (less stepping time so far steps next)."""
    runs = [Worker("baseline global", base[0], base[1], case, threads, "symmetric"),
            Worker("new global", REPO, new, case, threads, "symmetric"),
            Worker("new bins", REPO, new, case, threads, "symmetric", "bins")]
    if len({w.hello["hash"] for w in runs}) != 1:
        raise RuntimeError(f"{case}: the two commits built different initial states")
    acc = {w.label: {"wall": 0.0, "steps": 0, "updates": 0, "walls": []} for w in runs}
    todo = list(runs)
    while todo:
        w = min(todo, key=lambda w: acc[w.label]["wall"])
        r = w.ask("step")
        a = acc[w.label]
        a["wall"] += r["wall"]
        a["steps"] += 1
        a["updates"] += r["updates"]
        a["walls"].append(r["wall"])
        if r["done"]:
            todo.remove(w)
            w.close()
    out = []
    for w in runs:
        a = acc[w.label]
        out.append({"case": case, "threads": threads, "run": w.label, "steps": a["steps"],
                    "updates": a["updates"], "wall_s": a["wall"],
                    "us_per_update": 1e6 * a["wall"] / a["updates"], "walls": a["walls"]})
    return out


def baseline_main(args) -> int:
    # This checkout's package, not an editable install of another one.
    sys.meta_path[:] = [f for f in sys.meta_path if "_editable" not in type(f).__module__]
    base = build_baseline(args.baseline)
    new = this_library()
    head = subprocess.run(["git", "-C", str(REPO), "rev-parse", "--short", "HEAD"],
                          capture_output=True, text=True).stdout.strip()
    dirty = subprocess.run(["git", "-C", str(REPO), "status", "--porcelain", "reference_c"],
                           capture_output=True, text=True).stdout.strip()
    cpu = next((ln.split(":", 1)[1].strip() for ln in Path("/proc/cpuinfo").read_text()
                .splitlines() if ln.startswith("model name")), platform.processor())
    t0 = time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime())
    load0 = Path("/proc/loadavg").read_text().split()[:3]
    rows = []
    for case in args.cases:
        for mode in args.modes:
            for threads in args.threads:
                r = compare_steps(base, new, case, mode, threads, args.steps)
                rows.append(r)
                print(json.dumps({k: v for k, v in r.items() if k != "walls"}),
                      file=sys.stderr, flush=True)
    wholes = []
    for case in args.whole or []:
        for r in whole_run(base, new, case, args.whole_threads):
            wholes.append(r)
            print(json.dumps({k: v for k, v in r.items() if k != "walls"}), file=sys.stderr,
                  flush=True)
    t1 = time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime())
    load1 = Path("/proc/loadavg").read_text().split()[:3]
    print(f"Command: `python benchmarks/bench_engine_c.py {' '.join(sys.argv[1:])}`\n")
    print(f"Machine: {platform.node()}, {cpu}, {os_cpus()} CPUs, Python "
          f"{platform.python_version()}; new = {head}{' + uncommitted' if dirty else ''} "
          f"({new}), baseline = {args.baseline} ({base[1]}); {t0} – {t1}; load average "
          f"{' '.join(load0)} before, {' '.join(load1)} after.\n")
    print("| case | mode | threads | baseline ms/step | new ms/step | new / baseline | "
          "CPU ms/step baseline | new | new / baseline |")
    print("|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['case']} | {r['mode']} | {r['threads']} | {1e3 * r['baseline_s']:.0f} | "
              f"{1e3 * r['new_s']:.0f} | {r['ratio']:.3f} | {1e3 * r['baseline_cpu_s']:.0f} | "
              f"{1e3 * r['new_cpu_s']:.0f} | {r['cpu_ratio']:.3f} |")
    by = {(r["case"], r["mode"], r["threads"]): r for r in rows}
    print("\n| case | mode | 2-thread efficiency baseline | new |")
    print("|---|---|---|---|")
    for (case, mode, threads), r in by.items():
        one = by.get((case, mode, 1))
        if threads == 2 and one:
            print(f"| {case} | {mode} | {one['baseline_s'] / (2 * r['baseline_s']):.0%} | "
                  f"{one['new_s'] / (2 * r['new_s']):.0%} |")
    print("\n| case | mode | threads | deterministic / symmetric baseline | new |")
    print("|---|---|---|---|---|")
    for (case, mode, threads), r in by.items():
        sym = by.get((case, "symmetric", threads))
        if mode == "deterministic" and sym:
            print(f"| {case} | | {threads} | {r['baseline_s'] / sym['baseline_s']:.2f} | "
                  f"{r['new_s'] / sym['new_s']:.2f} |")
    if wholes:
        print("\n| case | threads | run | steps | particle updates | wall s | µs / update | "
              "wall / baseline's | ms/step, steps 2–6 | ms/step, all |")
        print("|---|---|---|---|---|---|---|---|---|---|")
        b = {r["case"]: r["wall_s"] for r in wholes if r["run"] == "baseline global"}
        for r in wholes:
            first = r["walls"][1:6]
            print(f"| {r['case']} | {r['threads']} | {r['run']} | {r['steps']} | "
                  f"{r['updates']:,} | {r['wall_s']:.1f} | {r['us_per_update']:.3f} | "
                  f"{r['wall_s'] / b[r['case']]:.3f} | {1e3 * sum(first) / len(first):.0f} | "
                  f"{1e3 * r['wall_s'] / r['steps']:.0f} |")
    if args.json:
        Path(args.json).write_text(json.dumps({"steps": rows, "whole": wholes}, indent=1))
    return 0


def os_cpus() -> int:
    import os

    return os.cpu_count() or 0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--steps", type=int, default=3)
    ap.add_argument("--threads", type=int, nargs="+", default=[1, 2])
    ap.add_argument("--cases", nargs="+", default=["sod_3d", "sedov_3d"])
    ap.add_argument("--modes", nargs="+", default=["symmetric", "deterministic"])
    ap.add_argument("--markdown", action="store_true", help="print RESULTS.md table rows")
    ap.add_argument("--interleave", action="store_true",
                    help="alternate 1- and 2-thread steps in one process (shared machines)")
    ap.add_argument("--baseline", metavar="REV",
                    help="compare with the engine of commit REV, interleaved (issue 17)")
    ap.add_argument("--whole", nargs="*", metavar="CASE",
                    help="with --baseline: also whole runs of CASE to its end time")
    ap.add_argument("--whole-threads", type=int, default=1)
    ap.add_argument("--json", help="with --baseline: write every measurement to this file")
    ap.add_argument("--one", help=argparse.SUPPRESS)
    ap.add_argument("--size", default="full", help="with --baseline: case size (full, ci)")
    ap.add_argument("--worker", nargs=6, help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.worker:
        root, case, threads, mode, integrator, size = args.worker
        return worker_main(root, case, int(threads), mode, integrator, size)
    if args.baseline:
        global SIZE
        SIZE = args.size
        return baseline_main(args)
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
