"""Mutation run: plant one-line bugs, one at a time, in a scratch copy; are they caught?

    python benchmarks/mutants.py [--scratch /tmp/jaxsph-mutants] [--only NAME ...] [--list]

The repository (less .git, build/, virtualenvs) is copied to the scratch directory; the
C engine is built there (``build/c``, tests included). Each mutant of `MUTANTS` replaces
one unique line of one file, rebuilds the C library where a C file changed, and runs
that mutant's tests: the C tests through ``ctest -R``, the Python tests with pytest
(``-n 0``) in the scratch copy, importing the scratch copy's jaxsph (its conftest
checks the library's build id against the scratch sources, so the mutated library
is the one tested). A mutant is *killed* when a test command fails. Every test
command is first run on the unmutated copy, which must pass. The table (Markdown)
goes to stdout; see benchmarks/RESULTS.md for a recorded run.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import platform
import shutil
import subprocess
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
IGNORE = shutil.ignore_patterns(".git", "build", ".venv*", "__pycache__", "out", "*.tmp",
                                ".ruff_cache", ".pytest_cache", "validation_out")


@dataclasses.dataclass(frozen=True)
class Mutant:
    """One planted bug: replace ``old`` (unique in ``path``) by ``new``."""

    name: str
    path: str
    old: str
    new: str
    tests: tuple  # ("ctest", regex) or ("pytest", "file[::sel]", ["-k", expr] ...)
    why: str


_LOCKSTEP_1D = ("pytest",
                "tests/test_lockstep.py::test_lockstep_one_step[kernel=cubic_spline-dim=1]")
_GATES = ("pytest", "tests/test_gates.py")
_LOCKSTEP_BINS = ("pytest", "tests/test_crosscheck.py::test_lockstep_mixed_bins"
                  "[2-deterministic]")

#: The documented list. C physics mutants are meant to be caught by the independent
#: C reference (ctest naive_physics) on their own; the kick mutants, which the C
#: tests do not see (naive_physics checks one evaluation, not a step), by the
#: Python lockstep at its round-off floor.
MUTANTS = [
    Mutant("kernel_norm_1e-6", "reference_c/src/kernel.h",
           "norm_cubic[3] = {8.0 / 3.0,", "norm_cubic[3] = {8.0 / 3.0 * (1.0 + 1e-6),",
           (("ctest", "naive_physics"),), "cubic spline 1D normalisation off by 1e-6"),
    Mutant("viscosity_beta_2.9", "reference_c/src/iact.h",
           "const double vsig = pi->c + pj->c - 3.0 * mu;",
           "const double vsig = pi->c + pj->c - 2.9 * mu;",
           (("ctest", "naive_physics"),), "viscosity beta 3 -> 2.9"),
    Mutant("gradh_dropped", "reference_c/src/iact.h",
           "const double fij = 1.0 - pi->f * pj->minv;", "const double fij = 1.0;",
           (("ctest", "naive_physics"),), "grad-h factor f_ij dropped"),
    Mutant("viscosity_sign", "reference_c/src/iact.h",
           "const double visc = 0.5 * Pi * (fij * Wi + fji * Wj) * rinv;",
           "const double visc = -0.5 * Pi * (fij * Wi + fji * Wj) * rinv;",
           (("ctest", "naive_physics"),), "viscous term with the wrong sign"),
    Mutant("h_solve_stops_early", "reference_c/src/runner_ghost.c",
           "if (fabs(h - h_old) <= hp->h_tolerance * h_old) return 1;",
           "if (fabs(h - h_old) <= 1e4 * hp->h_tolerance * h_old) return 1;",
           (("ctest", "naive_physics"),), "h solve stops at 1e4 x its tolerance"),
    Mutant("balsara_constant", "reference_c/src/hydro.h",
           "const double denom = div + curl + 1e-4 * f->soundspeed / p->h;",
           "const double denom = div + curl + 1e-3 * f->soundspeed / p->h;",
           (("ctest", "naive_physics"),), "Balsara switch's 1e-4 c/h -> 1e-3 c/h"),
    Mutant("periodic_wrap_lost", "reference_c/src/cell.h",
           "  if (d > half) return d - L;\n", "  if (d > half) return d;\n",
           (("ctest", "naive_physics"),), "minimum image lost on one side"),
    Mutant("kick_1e-9", "reference_c/src/runner_kick_drift.c",
           "  const double half = 0.5 * dt;\n", "  const double half = 0.5 * dt * (1.0 + 1e-9);\n",
           (_LOCKSTEP_1D,), "kick factor off by 1e-9"),
    Mutant("kick_1e-10", "reference_c/src/runner_kick_drift.c",
           "  const double half = 0.5 * dt;\n", "  const double half = 0.5 * dt * (1.0 + 1e-10);\n",
           (_LOCKSTEP_1D,), "kick factor off by 1e-10 (v off by 1.1e-10)"),
    Mutant("kick_1e-11", "reference_c/src/runner_kick_drift.c",
           "  const double half = 0.5 * dt;\n", "  const double half = 0.5 * dt * (1.0 + 1e-11);\n",
           (_LOCKSTEP_1D,), "kick factor off by 1e-11: below the 1e-10 lockstep tolerance, "
           "above the 1e-12 round-off floor"),
    Mutant("bins_inactive_not_drifted", "reference_c/src/runner_timebins.c",
           "    p[i].h *= exp(w);\n",
           "    if (timeline_active(p[i].time_bin, ctx->e->tick)) p[i].h *= exp(w);\n",
           (_LOCKSTEP_BINS,), "time bins: the h of an inactive particle not drifted "
           "(tests/test_crosscheck.py names the phase: drift, field h)"),
    Mutant("bins_kick2_full_step", "reference_c/src/runner_timebins.c",
           "(double)(bin_step(p[i].time_bin) / 2) * e->tau);",
           "(double)(bin_step(p[i].time_bin)) * e->tau);",
           (_LOCKSTEP_BINS,), "time bins: kick2 over the whole step instead of its half"),
    Mutant("gate_le_loosened", "jaxsph/validate/gates.py",
           "            return self.measured <= self.threshold\n",
           "            return self.measured <= self.threshold * 10\n",
           (_GATES,), "every <= gate passes at 10x its threshold"),
    Mutant("gate_ge_inverted", "jaxsph/validate/sedov.py",
           'thresholds["peak_rho_min"], op=">=",', 'thresholds["peak_rho_min"], op="<=",',
           (_GATES,), "Sedov peak-density floor compared the wrong way"),
    Mutant("threshold_l1_loosened", "validation/thresholds.toml",
           "l1_rho = 9.5e-3 ", "l1_rho = 9.5e-2 ",
           (_GATES,), "sod_2d L1(rho) threshold 10x looser"),
    Mutant("threshold_order_loosened", "validation/thresholds.toml",
           "order_rho = 0.5\n", "order_rho = 0.05\n",
           (_GATES,), "sod_1d convergence-order gate 10x looser"),
    Mutant("threshold_peak_rho_loosened", "validation/thresholds.toml",
           "peak_rho_min = 2.0 ", "peak_rho_min = 0.2 ",
           (_GATES,), "sedov_3d peak-density floor 10x looser"),
    Mutant("oracle_kernel_norm", "jaxsph/oracle/kernels.py",
           '("cubic_spline", 1): 8.0 / 3.0,', '("cubic_spline", 1): 8.0 / 3.01,',
           (("pytest", "tests/test_kernels.py", "-k", "normalisation"),),
           "oracle cubic spline 1D normalisation off"),
]


def run(cmd, cwd, env=None, timeout=900) -> tuple[int, str]:
    """Run ``cmd``; return (exit status, last lines of its output)."""
    try:
        res = subprocess.run(cmd, cwd=cwd, env=env, capture_output=True, text=True,
                             timeout=timeout)
    except subprocess.TimeoutExpired:
        return 124, "timeout"
    return res.returncode, (res.stdout + res.stderr)[-1500:]


def build_c(scratch: Path) -> None:
    """Configure (once) and build the scratch copy's C engine and tests."""
    build = scratch / "build" / "c"
    if not (build / "CMakeCache.txt").is_file():
        rc, out = run(["cmake", "-S", "reference_c", "-B", str(build),
                       "-DCMAKE_BUILD_TYPE=Release"], scratch)
        if rc:
            raise RuntimeError(f"cmake configure failed:\n{out}")
    rc, out = run(["cmake", "--build", str(build), "-j2"], scratch)
    if rc:
        raise RuntimeError(f"build failed:\n{out}")


def test_command(test, scratch: Path):
    """The command line and environment of one test entry."""
    env = dict(os.environ, JAXSPH_REFSPH_LIB=str(scratch / "build" / "c" / "librefsph.so"))
    env.pop("JAXSPH_REFSPH_BUILD_ID", None)  # the scratch conftest computes it
    if test[0] == "ctest":
        return ["ctest", "--test-dir", str(scratch / "build" / "c"), "-R", test[1],
                "--output-on-failure"], env
    # An editable install's import hook would load the repository's jaxsph, not the
    # scratch copy's: drop it, and put the scratch copy first on the path.
    launcher = ("import sys; sys.meta_path[:] = [f for f in sys.meta_path if 'editable' not "
                "in type(f).__module__]; sys.path.insert(0, sys.argv.pop(1)); import pytest; "
                "sys.exit(pytest.main(sys.argv[1:]))")
    return [sys.executable, "-c", launcher, str(scratch), "-n", "0", "-p", "no:cacheprovider",
            "-q", "-x", *test[1:]], env


def run_tests(tests, scratch: Path) -> tuple[bool, str]:
    """Run each test entry; return (all passed, output of the first failure)."""
    for test in tests:
        cmd, env = test_command(test, scratch)
        rc, out = run(cmd, scratch, env)
        if rc != 0:
            return False, out
    return True, ""


def evidence(out: str) -> str:
    """The first line of a failing run's output that says what failed."""
    for line in out.splitlines():
        if line.startswith(("FAIL ", "FAILED ", "E   ")) or "AssertionError" in line:
            return line.strip().replace("|", "/")[:150]
    return "exit status != 0"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scratch", default="/tmp/jaxsph-mutants")
    ap.add_argument("--only", nargs="*", help="mutant names to run")
    ap.add_argument("--list", action="store_true", help="list the mutants and exit")
    args = ap.parse_args(argv)
    mutants = [m for m in MUTANTS if not args.only or m.name in args.only]
    if args.list:
        for m in mutants:
            print(f"{m.name:28s} {m.path:36s} {m.why}")
        return 0
    t_start = time.perf_counter()
    scratch = Path(args.scratch)
    if scratch.exists():
        shutil.rmtree(scratch)
    shutil.copytree(REPO, scratch, ignore=IGNORE)
    build_c(scratch)
    # Baseline: every test command passes on the unmutated copy.
    distinct = list(dict.fromkeys(t for m in mutants for t in m.tests))
    for test in distinct:
        ok, out = run_tests((test,), scratch)
        if not ok:
            print(f"baseline failed for {test}:\n{out}", file=sys.stderr)
            return 2
    rows = []
    for m in mutants:
        t0 = time.perf_counter()
        target = scratch / m.path
        text = target.read_text()
        if text.count(m.old) != 1:
            rows.append((m, "not applied (text not unique)", 0.0))
            continue
        target.write_text(text.replace(m.old, m.new))
        try:
            if m.path.startswith("reference_c/"):
                build_c(scratch)
            ok, out = run_tests(m.tests, scratch)
            verdict = "survived" if ok else "killed: " + evidence(out)
        except RuntimeError as exc:
            verdict, out = "killed (does not build)", str(exc)
        finally:
            target.write_text(text)
        if m.path.startswith("reference_c/"):
            build_c(scratch)
        rows.append((m, verdict, time.perf_counter() - t0))
        print(f"{m.name}: {verdict} ({rows[-1][2]:.0f} s)", file=sys.stderr, flush=True)
        if verdict.startswith("killed"):
            print(out[-800:], file=sys.stderr)
    killed = sum(v.startswith("killed") for _, v, _ in rows)
    wall = time.perf_counter() - t_start
    print(f"- command: `python benchmarks/mutants.py`; machine: {platform.node()} "
          f"{platform.machine()}, {os.cpu_count()} CPUs; date: "
          f"{time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}; wall {wall:.0f} s")
    print(f"- kill rate: {killed}/{len(rows)}\n")
    print("| mutant | file | change | tests | result | s |")
    print("|---|---|---|---|---|---|")
    for m, verdict, secs in rows:
        tests = "; ".join(" ".join(t) for t in m.tests)
        print(f"| {m.name} | {m.path} | {m.why} | `{tests}` | {verdict} | {secs:.0f} |")
    return 0 if killed == len(rows) else 1


if __name__ == "__main__":
    sys.exit(main())
