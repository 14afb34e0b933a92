"""Calibration of the precision model and of the external gates (docs/validating-your-code.md).

Runs `refsph` as an external engine (through `jaxsph.external.launch`, the very path of
``crosscheck --engine-cmd``) in correct variants that differ in what a correct code may
differ in, and prints what each check measures:

- one step (the oracle's `onestep.reference` once per case): float64 output with the
  oracle's h tolerance; float32 output (``a`` coefficients: worst / eps32); h tolerance
  1e-4 and 1e-6 in float64 (``b`` coefficients: worst / h_tol);
- free runs to the end time, per integrator (bins, global): the reference is refsph in
  float64 with h tolerance 1e-12 (the C engine, which agrees with the oracle to 1e-8 over
  a run: tests/test_crosscheck.py); variants float32 output, h tolerance 1e-4, both;
- the gates of every free run (reference and variants), for `[case.external]`.

    python validation/calibrate_external.py [--cases sod_1d ...] [--size ci] [--free-only]
                                            [--refsph PATH] [--json out.json]

Not a test: the numbers go into validation/precision_model.toml and
validation/thresholds.toml by hand, with the date and this command.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

#: One-step variants: name -> (output precision, h tolerance).
ONE_STEP_VARIANTS = {"f64": ("float64", 1e-12), "f32": ("float32", 1e-12),
                     "f64_h1e-4": ("float64", 1e-4), "f64_h1e-6": ("float64", 1e-6)}
#: Free-run variants (the first is the reference).
FREE_VARIANTS = {"f64": ("float64", 1e-12), "f32": ("float32", 1e-12),
                 "f64_h1e-4": ("float64", 1e-4), "f32_h1e-4": ("float32", 1e-4)}


def find_refsph() -> str:
    import jaxsph

    root = Path(jaxsph.__file__).resolve().parent
    for cand in [root / "bin" / "refsph", *sorted(root.parent.glob("build/*/reference_c/refsph"))]:
        if cand.is_file():
            return str(cand)
    raise SystemExit("refsph not found: give --refsph PATH")


def refsph_cmd(exe: str, precision: str, h_tol: float, extra: str = "") -> str:
    return (f"{exe} --ics {{ics}} --t-end {{t_end}} --out {{out}} --quiet --threads {{threads}} "
            f"--output-precision {precision} --set h_tolerance={h_tol!r} {extra}")


def one_step(case, size, exe, threads):
    from jaxsph import cases
    from jaxsph.external import onestep
    from jaxsph.external.launch import launch
    from jaxsph.external.precision import PrecisionModel

    state, params, info = cases.build_ics(case, size=size)
    dt = onestep.default_dt(state, params)
    pred, ref = onestep.reference(state, params, dt)
    out = {}
    for name, (prec, htol) in ONE_STEP_VARIANTS.items():
        with tempfile.TemporaryDirectory() as tmp:
            run = launch(refsph_cmd(exe, prec, htol, "--set dt_max={dt}"), state, params, info,
                         info.units, t_end=float(state.t) + dt, dt=dt, workdir=tmp,
                         threads=threads, dt_min=dt, dt_max=dt)
            rep = onestep.judge(pred, ref, run, params, PrecisionModel(prec, htol), dt, case)
        out[name] = {f"{r.check}:{r.field}": r.value for r in rep.rows}
        print(case, size, "one-step", name, json.dumps(out[name]), flush=True)
    return out


def free_runs(case, size, exe, threads, variants=None):
    from jaxsph import cases
    from jaxsph.external.freerun import COMPARED, relative_l1
    from jaxsph.external.launch import launch
    from jaxsph.validate.snapshot import snapshot_gates

    state, params, info = cases.build_ics(case, size=size)
    out = {}
    for integ in ("bins", "global"):
        p = params.replace(integrator=integ)
        ref = None
        for name, (prec, htol) in FREE_VARIANTS.items():
            if variants and name not in variants and name != "f64":
                continue
            t0 = time.perf_counter()
            with tempfile.TemporaryDirectory() as tmp:
                run = launch(refsph_cmd(exe, prec, htol, f"--set integrator={integ}"), state, p,
                             info, info.units, t_end=info.t_end, dt=None, workdir=tmp,
                             threads=threads)
            got = run.fields
            if ref is None:
                ref = got
            rows, m, cons, _ = snapshot_gates(got, state, info, size, info.t_end,
                                              run.snapshot.precision)
            rec = {"gates": {g.name: g.measured for g in rows},
                   "l1": {f: relative_l1(ref[f], got[f], params.box if f == "x" else None)
                          for f in COMPARED},
                   "wall": time.perf_counter() - t0}
            out[f"{integ}:{name}"] = rec
            print(case, size, "free", integ, name, json.dumps(rec), flush=True)
    return out


#: Margin of the external gates over the worst correct run (as the built-in gates' 1.25).
GATE_MARGIN = 1.25
#: The gates that cases.md fixes (not calibrated): the spread must pass them as they are.
SPEC_GATES = ("plateau_pressure_error", "plateau_v_error", "shock_offset_h", "contact_offset_h",
              "peak_offset_h", "peak_offset_rel", "peak_rho_max")
#: Gates whose threshold is a lower bound.
LOWER_BOUND = ("peak_rho_min",)


def _round_up(x: float, digits: int = 2) -> float:
    import math

    if x <= 0:
        return 0.0
    e = math.floor(math.log10(x)) - (digits - 1)
    return math.ceil(x / 10 ** e - 1e-9) * 10 ** e


def _round_down(x: float, digits: int = 2) -> float:
    import math

    e = math.floor(math.log10(x)) - (digits - 1)
    return math.floor(x / 10 ** e + 1e-9) * 10 ** e


def emit(results: dict, size: str) -> str:
    """TOML snippets: the precision model's coefficients and the external gates."""
    from jaxsph.external.precision import EPS

    lines = []
    coef = {"one_step": {"eps": {}, "h_tolerance": {}}, "loops": {"eps": {}, "h_tolerance": {}},
            "free": {"eps": {}, "h_tolerance": {}}}
    for case, res in results.items():
        for name, vals in res.get("one_step", {}).items():
            prec, htol = ONE_STEP_VARIANTS[name]
            if name == "f64":
                continue
            for key, v in vals.items():
                check, field = key.split(":")
                check = "one_step" if check == "one_step" else "loops"
                kind, scale = (("eps", EPS["float32"]) if prec == "float32" else
                               ("h_tolerance", htol))
                d = coef[check][kind]
                d[field] = max(d.get(field, 0.0), v / scale)
        for name, rec in res.get("free", {}).items():
            integ, var = name.split(":")
            prec, htol = FREE_VARIANTS[var]
            if var == "f64":
                continue
            for field, v in rec["l1"].items():
                kind, scale = (("eps", EPS["float32"]) if var == "f32" else
                               ("h_tolerance", htol) if var == "f64_h1e-4" else (None, None))
                if kind:
                    d = coef["free"][kind]
                    d[field] = max(d.get(field, 0.0), v / scale)
        gates = {}
        for rec in res.get("free", {}).values():
            for g, v in rec["gates"].items():
                lo, hi = gates.get(g, (v, v))
                gates[g] = (min(lo, v), max(hi, v))
        if gates:
            from jaxsph.validate.gates import load_thresholds

            base = load_thresholds(case, engine="jax", size=size, integrator="global")
            suffix = "" if size == "ci" else "full_"
            lines.append(f"[{case}.{suffix}external]")
            for g, (lo, hi) in gates.items():
                if g in SPEC_GATES or g == "mass_change":
                    continue
                if g in LOWER_BOUND:
                    val = min(base[g], _round_down(lo / GATE_MARGIN))
                    lines.append(f"{g} = {val:.3g}  # worst {lo:.4g}, global {base[g]:.3g}")
                else:
                    val = max(base[g], _round_up(hi * GATE_MARGIN))
                    lines.append(f"{g} = {val:.3g}  # worst {hi:.4g}, global {base[g]:.3g}")
            lines.append(f"[{case}.measured_{suffix}external]")
            for g, (lo, hi) in gates.items():
                lines.append(f"{g} = {lo if g in LOWER_BOUND else hi:.4e}")
    lines.append("# precision model: worst measured coefficient per field (before the margin)")
    for check, kinds in coef.items():
        for kind, d in kinds.items():
            lines.append(f"[{check}.{kind}]")
            lines += [f"{f} = {_round_up(v):.3g}  # worst {v:.4g}" for f, v in sorted(d.items())]
    return "\n".join(lines)


def main() -> int:
    import jax

    jax.config.update("jax_enable_x64", True)
    from jaxsph.cases import CASES

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cases", nargs="+", default=list(CASES))
    ap.add_argument("--size", default="ci", choices=("ci", "full"))
    ap.add_argument("--refsph", default=None)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--free-only", action="store_true")
    ap.add_argument("--one-step-only", action="store_true")
    ap.add_argument("--json", default=None)
    ap.add_argument("--variants", nargs="+", default=None, choices=list(FREE_VARIANTS),
                    help="free-run variants besides the f64 reference (default all)")
    ap.add_argument("--emit", metavar="RESULTS.json", nargs="+", default=None,
                    help="print the TOML tables from earlier --json results")
    args = ap.parse_args()
    if args.emit:
        merged = {}
        for path in args.emit:
            merged.update(json.loads(Path(path).read_text()))
        print(emit(merged, args.size))
        return 0
    exe = args.refsph or find_refsph()
    result = {}
    for case in args.cases:
        result[case] = {}
        if not args.free_only:
            result[case]["one_step"] = one_step(case, args.size, exe, args.threads)
        if not args.one_step_only:
            result[case]["free"] = free_runs(case, args.size, exe, args.threads, args.variants)
    if args.json:
        Path(args.json).write_text(json.dumps(result, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
