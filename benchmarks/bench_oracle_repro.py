"""How far the oracle's results move when only its compilation changes (issue 18).

The oracle's numbers depend, in their last bits, on how XLA compiles its programs
(which reductions it vectorises, and how wide). This measures that floor, so that a
change to the programs (compile options, one program instead of two, capacities) can
be judged against it, and it compares the tree with a baseline tree.

Variants, each in a fresh subprocess (XLA reads its flags once per process):

- ``new``: this tree;
- ``new, SSE4.2``: this tree with ``XLA_FLAGS=--xla_cpu_max_isa=SSE4_2``: the same
  programs compiled for a host without AVX (2-wide vectors instead of 4-wide), as an
  older machine would run them;
- with ``--baseline-src DIR`` (e.g. ``git archive REV | tar -x -C DIR``): ``baseline``
  and ``baseline, SSE4.2``, the same from that tree.

Each variant runs `jaxsph.validate.runs.run_case` (the run ``jaxsph validate`` makes,
CI size) and, from the same initial conditions, the start-up and the first step alone.
The table gives, per pair of variants, the largest difference over particles and
fields, ``|a - b| / max(|a|, |b|, rms(a))`` per field (rms: of the field over the
particles, so that a field passing through zero is not divided by nothing), after the
first step and at the end of the run, with the field where it is largest, and at the
end over the fields the run carries from step to step (`STATE_FIELDS`).

Usage::

    PYTHONPATH=. python benchmarks/bench_oracle_repro.py sod_1d sod_2d \
        [--baseline-src DIR] [--json FILE]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile

import numpy as np

_CHILD = """
import sys
src, case, out = sys.argv[1:4]
if src:
    sys.path.insert(0, src)
    sys.meta_path[:] = [f for f in sys.meta_path if "edirect" not in type(f).__name__]
import numpy as np
from jaxsph import cases, driver
from jaxsph.validate.runs import run_case

def fields(state):
    return {k: np.asarray(v) for k, v in state.to_numpy().items()
            if np.asarray(v).dtype.kind == "f" and np.asarray(v).ndim >= 1}

state, params, info = cases.build_ics(case, size="ci")
started, grid = driver.start_bins(state, params, info.t_end)
first, _ = driver.run(started, params, info.t_end, max_steps=1, grid=grid)
res, _ = run_case(case, "jax", "ci", 1, "symmetric", False)
np.savez(out, **{"step1/" + k: v for k, v in fields(first).items()},
         **{"end/" + k: v for k, v in fields(res.state).items()})
print("STEPS", res.n_steps)
"""

#: XLA flag of the variants compiled for a host without AVX.
SSE_FLAGS = "--xla_cpu_max_isa=SSE4_2"


def _variant(case: str, src: str, xla_flags: str, out: str) -> int:
    env = dict(os.environ, JAXSPH_JIT_CACHE="0")
    env.pop("XLA_FLAGS", None)
    if xla_flags:
        env["XLA_FLAGS"] = xla_flags
    res = subprocess.run([sys.executable, "-c", _CHILD, src, case, out], env=env,
                         capture_output=True, text=True)
    if res.returncode != 0:
        raise RuntimeError(f"{case} ({src or 'this tree'}, {xla_flags or 'default'}):\n"
                           + res.stderr[-3000:])
    return int(res.stdout.split("STEPS")[-1].split()[0])


#: The fields a run carries from step to step (the others are derived from them).
STATE_FIELDS = ("x", "v", "u", "h", "v_full", "u_full")


def difference(a: dict, b: dict, prefix: str, only=None) -> tuple[float, str]:
    """Largest ``|a - b| / max(|a|, |b|, rms(a))`` over the fields under ``prefix``.

    ``only``: field names to compare (default all).
    """
    worst, where = 0.0, "-"
    for key in a:
        if not key.startswith(prefix) or (only and key[len(prefix):] not in only):
            continue
        x, y = np.asarray(a[key], float), np.asarray(b[key], float)
        rms = float(np.sqrt(np.mean(x * x))) if x.size else 0.0
        scale = np.maximum(np.maximum(np.abs(x), np.abs(y)), rms)
        with np.errstate(invalid="ignore", divide="ignore"):
            d = np.where(scale > 0, np.abs(x - y) / scale, 0.0)
        value = float(np.max(d)) if d.size else 0.0
        if value > worst:
            worst, where = value, key[len(prefix):]
    return worst, where


def main(argv=None) -> int:
    """Run the variants of every case and print the table."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("cases", nargs="+")
    ap.add_argument("--baseline-src", help="also run the oracle from this tree")
    ap.add_argument("--json", help="also write the rows to this file")
    args = ap.parse_args(argv)
    plan = [("new", "", ""), ("new, SSE4.2", "", SSE_FLAGS)]
    if args.baseline_src:
        plan += [("baseline", args.baseline_src, ""),
                 ("baseline, SSE4.2", args.baseline_src, SSE_FLAGS)]
    pairs = [("new", "new, SSE4.2")]
    if args.baseline_src:
        pairs = [("baseline", "baseline, SSE4.2"), ("new", "new, SSE4.2"), ("new", "baseline"),
                 ("new, SSE4.2", "baseline, SSE4.2")]
    rows = []
    print("| case | a | b | steps a, b | after the first step | at the end | at the end, "
          "state fields (x, v, u, h) |")
    print("|---|---|---|---|---|---|---|")
    with tempfile.TemporaryDirectory() as tmp:
        for case in args.cases:
            data, steps = {}, {}
            for label, src, flags in plan:
                path = os.path.join(tmp, f"{case}-{len(data)}.npz")
                steps[label] = _variant(case, src, flags, path)
                data[label] = dict(np.load(path))
            for a, b in pairs:
                one, one_at = difference(data[a], data[b], "step1/")
                end, end_at = difference(data[a], data[b], "end/")
                st, st_at = difference(data[a], data[b], "end/", STATE_FIELDS)
                rows.append(dict(case=case, a=a, b=b, steps=[steps[a], steps[b]],
                                 step1=one, step1_field=one_at, end=end, end_field=end_at,
                                 end_state=st, end_state_field=st_at))
                print(f"| {case} | {a} | {b} | {steps[a]}, {steps[b]} | {one:.1e} ({one_at}) | "
                      f"{end:.1e} ({end_at}) | {st:.1e} ({st_at}) |", flush=True)
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(rows, fh, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
