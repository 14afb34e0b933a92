"""`jaxsph crosscheck`: the C engine against the oracle, and that it catches real bugs.

The deliberate-bug tests copy `reference_c/`, change one term of the physics,
build that library, and assert that the cross-check fails and names the phase
and field where the bug lives.
"""

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from conftest import HOT_STATE_T_END, hot_state

from jaxsph import cases, crosscheck, engine_c, io
from jaxsph.compare import RTOL_LOCKSTEP
from jaxsph.oracle.state import State

REPO = Path(__file__).resolve().parent.parent
LOCKSTEP_STEPS = 5  # lockstep cross-checks of at least 5 steps on all six cases
#: Noise floor of the lockstep cross-checks: every field agrees to round-off today, so
#: a 1e-10 bug stands >= 100x above the noise. Worst over 5 steps, measured 2026-12-18
#: (printed with `-s`): sod_1d 3.8e-14, sod_2d 1.8e-14, sedov_1d 3.0e-14, sedov_2d
#: 5.4e-15, sod_3d 1.7e-14, sedov_3d 1.2e-14 (all a_hydro).
ROUNDOFF = 1e-12

pytestmark = pytest.mark.skipif(not engine_c.available(), reason="C engine library not built")


@pytest.mark.parametrize("case", ["sod_1d", "sod_2d", "sedov_1d", "sedov_2d",
                                  pytest.param("sod_3d", marks=pytest.mark.slow),
                                  pytest.param("sedov_3d", marks=pytest.mark.slow)])
def test_lockstep_case(case):
    state, params, _ = cases.build_ics(case)
    params = params.replace(integrator="global")  # the global step's cross-check
    rep = crosscheck.run(state, params, steps=LOCKSTEP_STEPS, progress=False)
    assert rep.passed, rep.summary()
    assert len(rep.steps) == LOCKSTEP_STEPS
    worst = max(d.max_rel for r in rep.steps for d in r.diffs.values())
    assert worst <= RTOL_LOCKSTEP
    field = max(((d.max_rel, name) for r in rep.steps for name, d in r.diffs.items()))[1]
    print(f"{case}: worst difference over {LOCKSTEP_STEPS} steps {worst:.2e} ({field})")
    # Round-off today (see ROUNDOFF): a 1e-10 bug stands >= 100x above the noise.
    assert worst <= ROUNDOFF, f"{case}: {field} differs by {worst:.3g}, above {ROUNDOFF:.0e}"


def test_lockstep_3d_ci_cases_short():
    """The 3D cases at CI size, lockstep; 5 steps of each (the heavy part of CI)."""
    for case in ("sod_3d", "sedov_3d"):
        state, params, _ = cases.build_ics(case)
        params = params.replace(integrator="global")  # the global step's cross-check
        rep = crosscheck.run(state, params, steps=LOCKSTEP_STEPS, threads=2, progress=False)
        assert rep.passed, rep.summary()
        worst, field = max((d.max_rel, name) for r in rep.steps for name, d in r.diffs.items())
        print(f"{case}: worst difference over {LOCKSTEP_STEPS} steps {worst:.2e} ({field})")
        assert worst <= ROUNDOFF, f"{case}: {field} differs by {worst:.3g}, above {ROUNDOFF:.0e}"


# --------------------------------------------------------------------------- time bins
#: Lockstep steps of the mixed-bin states (the hot spot's bins 4+ apart, limiter waking).
BINS_STEPS = 8


@pytest.mark.parametrize("mode", ["symmetric", "deterministic"])
@pytest.mark.parametrize("dim", [1, 2, 3])
def test_lockstep_mixed_bins(dim, mode):
    """Lockstep with >= 4 bins populated: bins equal, every field within 1e-10 (round-off)."""
    state, params = hot_state(dim)
    rep = crosscheck.run(state, params, steps=BINS_STEPS, mode=mode, threads=2,
                         time_end=HOT_STATE_T_END, progress=False)
    assert rep.passed, rep.summary()
    assert len(rep.steps) == BINS_STEPS + 1            # the start-up, then the steps
    for r in rep.steps:
        assert r.diffs["time_bin"].max_rel == 0.0
    worst, field = max((d.max_rel, name) for r in rep.steps for name, d in r.diffs.items())
    print(f"dim {dim} {mode}: worst {worst:.2e} ({field})")
    assert worst <= ROUNDOFF, f"{field} differs by {worst:.3g}"


def test_mixed_bins_states_are_mixed():
    """The states of the lockstep above populate >= 4 bins and have inactive particles."""
    from jaxsph import driver
    from jaxsph.oracle import timeline

    for dim in (1, 2, 3):
        state, params = hot_state(dim)
        started, grid = driver.start_bins(state, params, HOT_STATE_T_END)
        assert np.unique(np.asarray(started.time_bin)).size >= 4
        nxt = timeline.next_tick(started.tick, started.time_bin)
        assert not np.all(np.asarray(timeline.is_active(started.time_bin, nxt)))


@pytest.mark.parametrize("case", ["sod_1d", "sod_2d", "sedov_1d", "sedov_2d",
                                  pytest.param("sod_3d", marks=pytest.mark.slow),
                                  pytest.param("sedov_3d", marks=pytest.mark.slow)])
def test_lockstep_case_bins(case):
    state, params, info = cases.build_ics(case)
    assert params.integrator == "bins"
    rep = crosscheck.run(state, params, steps=LOCKSTEP_STEPS, time_end=info.t_end,
                         progress=False)
    assert rep.passed, rep.summary()
    worst, field = max((d.max_rel, name) for r in rep.steps for name, d in r.diffs.items())
    assert worst <= ROUNDOFF, f"{case}: {field} differs by {worst:.3g}"


#: Free runs with bins: the two final density fields within this relative L1 distance.
FREE_RUN_BINS_L1 = 1e-8


@pytest.mark.parametrize("case", ["sod_1d", "sod_2d",
                                  # 5224 oracle steps (about 5 minutes here): -m slow
                                  pytest.param("sedov_1d", marks=pytest.mark.slow),
                                  pytest.param("sedov_2d", marks=pytest.mark.slow)])
def test_free_run_to_end_bins(case):
    """Two independent runs with bins to the case's end, the same steps, rho within 1e-8.

    The runs take the same steps (bins compared exactly at every step: a bin that
    flips shows as a step whose time differs) and end with densities 1e-8 apart in
    relative L1 (measured 2026-12-18: sedov_1d 1.6e-12). Single
    fields of single particles can pass 1e-8 on the way (sedov_1d: a_hydro of one
    particle by 1.2e-8 at step 1497 of 5224, round-off grown through the blast).
    """
    state, params, info = cases.build_ics(case)
    rep = crosscheck.run(state, params, steps=None, lockstep=False, t_end=info.t_end,
                         progress=False)
    assert rep.passed, rep.summary()
    assert rep.final_l1_rho <= FREE_RUN_BINS_L1, rep.summary()
    assert all(r.diffs["time_bin"].max_rel == 0 for r in rep.steps), rep.summary()
    assert rep.steps[-1].t == info.t_end


def _random_ics(tmp_path, n=8, seed=3):
    """A perturbed 3D lattice with random velocities and energies: not a built-in case."""
    rng = np.random.default_rng(seed)
    g = (np.arange(n) + 0.5) / n
    x = np.stack(np.meshgrid(g, g, g, indexing="ij"), -1).reshape(-1, 3)
    x = (x + rng.uniform(-0.2, 0.2, x.shape) / n) % 1.0
    N = x.shape[0]
    v = rng.normal(0.0, 0.3, (N, 3))
    u = rng.uniform(0.5, 2.0, N)
    m = np.full(N, 1.0 / N) * rng.uniform(0.8, 1.2, N)
    h = np.full(N, 1.2348 / n)
    st = State.from_arrays(x, v, m, h, u, id=rng.permutation(N) + 100)
    path = tmp_path / "random_ics.hdf5"
    io.write_ics(path, st, box=(1.0, 1.0, 1.0), dim=3)
    return path


def _cli(args, env=None, cwd=None):
    return subprocess.run([sys.executable, "-m", "jaxsph.cli", *args], capture_output=True,
                          text=True, env=env, cwd=cwd, timeout=900)


def test_crosscheck_user_ics_file(tmp_path):
    path = _random_ics(tmp_path)
    report = tmp_path / "report.json"
    r = _cli(["crosscheck", "--ics", str(path), "--steps", "5", "--t-end", "0.05", "--quiet",
              "--report", str(report)])
    assert r.returncode == 0, r.stdout + r.stderr
    data = json.loads(report.read_text())
    # With time bins the start-up is compared first (step 0), then the 5 steps.
    assert data["passed"] and len(data["steps"]) == 6 and data["steps"][0]["step"] == 0
    assert set(data["steps"][0]["fields"]) >= {"x", "v", "u", "h", "rho", "pressure", "a_hydro",
                                               "u_dt", "h_dt", "v_sig", "dt"}


def test_free_run_to_end_sod_1d():
    state, params, info = cases.build_ics("sod_1d")
    params = params.replace(integrator="global")  # the global step's cross-check
    rep = crosscheck.run(state, params, steps=None, lockstep=False, t_end=info.t_end,
                         progress=False)
    assert rep.passed, rep.summary()
    assert abs(rep.steps[-1].t - info.t_end) <= 1e-12


def test_free_run_to_end_sedov_1d():
    state, params, info = cases.build_ics("sedov_1d")
    params = params.replace(integrator="global")  # the global step's cross-check
    rep = crosscheck.run(state, params, steps=None, lockstep=False, t_end=info.t_end,
                         progress=False)
    assert rep.passed, rep.summary()


# --------------------------------------------------------------------------- deliberate bugs
#: (name, file, original text, mutated text, expected phase, expected fields)
MUTATIONS = [
    ("viscosity_sign", "src/iact.h",
     "const double visc = 0.5 * Pi * (fij * Wi + fji * Wj) * rinv;",
     "const double visc = -0.5 * Pi * (fij * Wi + fji * Wj) * rinv;",
     "force", {"a_hydro", "u_dt"}),
    ("missing_self_contribution", "src/iact.h",
     "  di->rho += mi * w0;\n",
     "\n",
     "density", {"rho", "h", "rho_dh", "wcount", "pressure", "soundspeed", "f_gradh"}),
    ("wrong_kernel_constant", "src/kernel.h",
     "norm_cubic[3] = {8.0 / 3.0,",
     "norm_cubic[3] = {8.0 / 3.01,",
     "density", {"rho", "h", "rho_dh", "wcount", "wcount_dh", "pressure", "soundspeed",
                 "f_gradh"}),
    ("periodic_pair_skipped", "src/cell.h",
     "  if (d > half) return d - L;\n",
     "  if (d > half) return d;\n",
     "density", {"rho", "h", "rho_dh", "wcount", "wcount_dh", "div_v", "pressure",
                 "soundspeed", "f_gradh", "balsara"}),
]


#: Time-bin bugs, caught by the cross-check with bins (name, file, original, mutated,
#: phase, fields): the h of an inactive particle not drifted.
MUTATIONS_BINS = [
    ("inactive_not_drifted", "src/runner_timebins.c",
     "    p[i].h *= exp(w);\n",
     "    if (timeline_active(p[i].time_bin, ctx->e->tick)) p[i].h *= exp(w);\n",
     "drift", {"h"}),
]


def _build_mutant(tmp_path, name, relpath, old, new):
    src = tmp_path / "reference_c"
    shutil.copytree(REPO / "reference_c", src, ignore=shutil.ignore_patterns("build*"))
    target = src / relpath
    text = target.read_text()
    assert text.count(old) == 1, f"mutation {name}: the original text is not unique in {relpath}"
    target.write_text(text.replace(old, new))
    build = tmp_path / "build"
    # -O0: a mutant build takes about a second, and 3 steps of sod_1d need no speed.
    subprocess.run(["cmake", "-S", str(src), "-B", str(build), "-DREFSPH_BUILD_TESTS=OFF",
                    "-DCMAKE_BUILD_TYPE=Release", "-DREFSPH_OPT_FLAGS=-O0"],
                   check=True, capture_output=True)
    subprocess.run(["cmake", "--build", str(build), "-j2", "--target", "refsph_lib"],
                   check=True, capture_output=True)
    libs = list(build.rglob("librefsph.so"))
    assert libs, "mutant library not built"
    return libs[0]


@pytest.mark.xdist_group("mutants")   # one worker: the C builds do not compete
@pytest.mark.parametrize("name, relpath, old, new, phase, fields",
                         [pytest.param(*m, id=m[0]) for m in MUTATIONS])
def test_deliberate_bug_is_caught(tmp_path, name, relpath, old, new, phase, fields):
    lib = _build_mutant(tmp_path, name, relpath, old, new)
    # The mutant's own build id is the one to accept (the binding refuses any other).
    env = dict(os.environ, JAXSPH_REFSPH_LIB=str(lib),
               JAXSPH_REFSPH_BUILD_ID=engine_c.source_build_id(tmp_path / "reference_c"))
    report = tmp_path / "report.json"
    r = _cli(["crosscheck", "sod_1d", "--steps", "3", "--set", "integrator=global", "--quiet",
              "--report", str(report)], env=env)
    assert r.returncode == 1, f"{name} was not caught:\n{r.stdout}\n{r.stderr}"
    fail = json.loads(report.read_text())["failure"]
    assert fail["phase"] == phase, (name, fail)
    assert fail["phase_field"] in fields, (name, fail)
    assert "FAILED at step" in r.stdout and f"first differing phase: {phase}" in r.stdout
    assert fail["neighbours"], "the report names the particle's neighbours"


@pytest.mark.xdist_group("mutants")
@pytest.mark.parametrize("name, relpath, old, new, phase, fields",
                         [pytest.param(*m, id=m[0]) for m in MUTATIONS_BINS])
def test_deliberate_time_bin_bug_is_caught(tmp_path, name, relpath, old, new, phase, fields):
    lib = _build_mutant(tmp_path, name, relpath, old, new)
    env = dict(os.environ, JAXSPH_REFSPH_LIB=str(lib),
               JAXSPH_REFSPH_BUILD_ID=engine_c.source_build_id(tmp_path / "reference_c"))
    # The hot-spot state: random velocities and h rates, inactive particles from step 1.
    state, params = hot_state(2)
    ics = tmp_path / "hot.hdf5"
    io.write_ics(ics, state, box=params.box, dim=2)
    report = tmp_path / "report.json"
    r = _cli(["crosscheck", "--ics", str(ics), "--steps", "4", "--t-end",
              str(HOT_STATE_T_END), "--quiet", "--report", str(report)], env=env)
    assert r.returncode == 1, f"{name} was not caught:\n{r.stdout}\n{r.stderr}"
    fail = json.loads(report.read_text())["failure"]
    assert fail["phase"] == phase, (name, fail)
    assert fail["phase_field"] in fields, (name, fail)
    assert f"first differing phase: {phase}" in r.stdout
