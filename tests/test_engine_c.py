"""The C engine: its CTest suite, and the ctypes binding (`jaxsph.engine_c`).

The module builds ``reference_c`` into ``build/pytest-c`` (CMake and a C compiler
are required, as in CI), runs the C tests there with ``ctest``, and drives the
freshly built ``librefsph.so`` through the binding: a state round-trips through
set/get, each class of bad input raises `ValueError` with the C message, and the
statistics and task dump describe the step that ran.
"""

import os
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

from jaxsph import engine_c, refsph_lib
from jaxsph.oracle.state import Params, State

REPO = Path(__file__).resolve().parent.parent
BUILD = REPO / "build" / "pytest-c"
#: Wall-clock limits of the build and of the C test suite, s.
BUILD_TIMEOUT = 900
CTEST_TIMEOUT = 900


# One worker runs the whole module: two workers' fixtures configuring the same build
# directory at once made CMake fail.
pytestmark = pytest.mark.xdist_group("engine_c")


def _run_build(cmd):
    out = subprocess.run(cmd, capture_output=True, text=True, timeout=BUILD_TIMEOUT)
    if out.returncode != 0:
        pytest.fail(f"{' '.join(cmd)} exited {out.returncode}:\n{out.stdout[-2000:]}"
                    f"\n{out.stderr[-3000:]}")


@pytest.fixture(scope="module")
def built():
    """Configure and build reference_c; point the binding at the new library."""
    import fcntl

    cmake = shutil.which("cmake")
    assert cmake is not None, "cmake is required to build the C engine (apt-get install cmake)"
    BUILD.parent.mkdir(parents=True, exist_ok=True)
    with open(BUILD.parent / "pytest-c.lock", "w") as lock:  # the lock of conftest.py
        fcntl.flock(lock, fcntl.LOCK_EX)
        _run_build([cmake, "-S", str(REPO / "reference_c"), "-B", str(BUILD),
                    "-DCMAKE_BUILD_TYPE=Release"])
        _run_build([cmake, "--build", str(BUILD), "-j2"])
    lib = BUILD / "librefsph.so"
    assert lib.is_file()
    old = os.environ.get("JAXSPH_REFSPH_LIB")
    os.environ["JAXSPH_REFSPH_LIB"] = str(lib)
    refsph_lib._LIB = None  # reload from the new build
    yield BUILD
    refsph_lib._LIB = None
    if old is None:
        os.environ.pop("JAXSPH_REFSPH_LIB", None)
    else:
        os.environ["JAXSPH_REFSPH_LIB"] = old


def small_state(n=6, dim=3, seed=0):
    """A perturbed 3D lattice with random velocities: (State, Params of the global step)."""
    rng = np.random.default_rng(seed)
    axes = [(np.arange(n) + 0.5) / n for _ in range(dim)]
    grid = np.meshgrid(*axes, indexing="ij")
    x = np.zeros((n**dim, 3))
    for k in range(dim):
        x[:, k] = grid[k].reshape(-1) + rng.uniform(-0.05, 0.05, n**dim) / n
    x[:, :dim] %= 1.0
    v = np.zeros_like(x)
    v[:, :dim] = rng.normal(scale=0.1, size=(n**dim, dim))
    m = np.full(n**dim, 1.0 / n**dim)
    state = State.from_arrays(x=x, v=v, m=m, h=np.full(n**dim, 1.2348 / n),
                              u=rng.uniform(1.0, 2.0, n**dim), id=np.arange(n**dim) * 3 + 1)
    return state, Params(dim=dim, integrator="global")


def test_ctest_suite(built):
    ctest = shutil.which("ctest")
    assert ctest is not None
    res = subprocess.run([ctest, "--test-dir", str(built), "--output-on-failure", "-j2"],
                         capture_output=True, text=True, timeout=CTEST_TIMEOUT)
    assert res.returncode == 0, res.stdout[-4000:] + res.stderr[-2000:]
    assert "tests passed" in res.stdout


def test_library_found(built):
    assert engine_c.available()
    assert engine_c.find_library() == built / "librefsph.so"
    names = engine_c.task_type_names()
    assert None not in names and {"self", "pair", "ghost", "gather"} <= set(names)


def test_library_is_the_one_built_from_this_tree(built):
    """The binding reports the exact file it loaded, built from this checkout's sources."""
    assert engine_c.library_path() == (built / "librefsph.so").resolve()
    want = engine_c.source_build_id(REPO / "reference_c")
    assert engine_c.build_id() == want == engine_c.expected_build_id()
    assert engine_c.library_build_id(built / "librefsph.so") == want
    assert (built / "refsph_build_id.txt").read_text().strip() == want


def test_mismatching_library_is_refused(built, monkeypatch):
    monkeypatch.setenv("JAXSPH_REFSPH_BUILD_ID", "0" * 64)
    monkeypatch.setattr(refsph_lib, "_LIB", None)
    with pytest.raises(engine_c.LibraryMismatch, match="built from other sources"):
        refsph_lib.load()
    # Without an exact path, a stale build is not picked: the search names what it found.
    monkeypatch.delenv("JAXSPH_REFSPH_LIB")
    monkeypatch.setattr(refsph_lib, "_candidates", lambda: [built / "librefsph.so"])
    with pytest.raises(engine_c.LibraryMismatch, match="no librefsph.so built from this"):
        engine_c.find_library()


def test_source_build_id_tracks_every_source(built, tmp_path):
    src = tmp_path / "reference_c"
    shutil.copytree(REPO / "reference_c" / "src", src / "src")
    shutil.copytree(REPO / "reference_c" / "include", src / "include")
    before = engine_c.source_build_id(src)
    assert before == engine_c.source_build_id(REPO / "reference_c")
    with open(src / "src" / "iact.h", "a") as f:
        f.write("\n")
    assert engine_c.source_build_id(src) != before


def test_missing_library_is_explained(built, monkeypatch):
    monkeypatch.setenv("JAXSPH_REFSPH_LIB", str(built / "no_such_lib.so"))
    with pytest.raises(FileNotFoundError, match="JAXSPH_REFSPH_LIB"):
        engine_c.find_library()


def test_round_trip(built):
    state, params = small_state()
    rng = np.random.default_rng(1)
    with engine_c.Engine.from_state(state, params) as eng:
        for name in engine_c.FIELDS:
            got = eng.get(name)
            want = np.asarray(getattr(state, name))
            np.testing.assert_array_equal(got, want, err_msg=name)
        # Every field can be overwritten and read back bit for bit.
        for name in engine_c.FIELDS[6:]:
            shape = eng.get(name).shape
            vals = rng.uniform(0.5, 2.0, shape)
            if name == "time_bin":  # an integer bin 0 .. 56
                vals = rng.integers(0, 57, shape).astype(np.int32)
            eng.set(name, vals)
            np.testing.assert_array_equal(eng.get(name), vals, err_msg=name)
        eng.set_time(0.25)
        eng.set_dt(1e-3)
        back = eng.state()
        assert float(back.t) == 0.25 and float(back.dt) == 1e-3
        np.testing.assert_array_equal(np.asarray(back.x), np.asarray(state.x))


def test_step_and_state(built):
    state, params = small_state()
    with engine_c.Engine.from_state(state, params, threads=2) as eng:
        eng.initialise()
        dt = eng.dt
        assert 0 < dt < np.inf
        eng.step()
        assert eng.time == pytest.approx(dt, rel=1e-15)
        st = eng.state()
        assert isinstance(st, State)
        m, a = np.asarray(st.m), np.asarray(st.a_hydro)
        # Pairwise forces: total momentum change vanishes to round-off.
        assert np.abs((m[:, None] * a).sum(0)).max() < 1e-13 * np.abs(m[:, None] * a).sum()
        # Lockstep use: a second engine given the first's state takes the same step.
        with engine_c.Engine.from_state(st, params, threads=1,
                                        mode="deterministic") as other:
            eng.step(1e-3)
            other.step(1e-3)
            for name in ("x", "rho", "a_hydro", "h"):
                np.testing.assert_allclose(other.get(name), eng.get(name), rtol=1e-12,
                                           atol=1e-14, err_msg=name)


@pytest.mark.parametrize("field,index,value,message", [
    ("h", 4, -0.1, "h of particle 13 is -0.1, must be > 0"),
    ("m", 0, 0.0, "m of particle 1 is 0, must be > 0"),
    ("u", 2, -1.0, "u of particle 7 is -1, must be >= 0"),
    ("x", (3, 1), 1.5, "y of particle 10 is 1.5, must be in [0, 1)"),
    ("x", (5, 0), np.nan, "x of particle 16 is nan, must be finite"),
    ("v", (1, 2), np.inf, "v_z of particle 4 is inf, must be finite"),
    ("h", 0, 0.3, "h of particle 1 is 0.3, must be < 0.273861"),
], ids=["h<=0", "m<=0", "u<0", "outside", "nan-x", "inf-v", "H>=L/2"])
def test_bad_input_raises_c_message(built, field, index, value, message):
    state, params = small_state()
    arr = np.array(getattr(state, field))
    arr[index] = value
    with pytest.raises(ValueError) as err:
        engine_c.Engine(state.replace(**{field: arr}), params)
    assert str(err.value).startswith(message)
    # The same check guards set().
    with engine_c.Engine(state, params) as eng:
        with pytest.raises(ValueError) as err2:
            eng.set(field, arr)
        assert str(err2.value).startswith(message)


def test_bad_parameters(built):
    state, params = small_state()
    with pytest.raises(ValueError, match="threads is 0, must be >= 1"):
        engine_c.Engine(state, params, threads=0)
    with pytest.raises(ValueError, match="mode is 'fast'"):
        engine_c.Engine(state, params, mode="fast")
    with pytest.raises(ValueError, match="kernel is 'gauss'"):
        engine_c.Engine(state, params.replace(kernel="gauss"))
    ids = np.array(state.id)
    ids[5] = ids[2]
    with pytest.raises(ValueError, match=r"id 7 is used by 2 particles \(at indices 2, 5\)"):
        engine_c.Engine(state.replace(id=ids), params)
    with pytest.raises(ValueError, match="no particles"):
        engine_c.Engine({"x": np.zeros((0, 3)), "v": np.zeros((0, 3)), "m": [], "h": [],
                         "u": []}, params)
    with pytest.raises(ValueError, match="Dimension is 2 but particle"):
        engine_c.Engine(state, params.replace(dim=2))
    with engine_c.Engine(state, params) as eng:
        with pytest.raises(ValueError, match="no usable time step"):
            eng.step()
        with pytest.raises(ValueError, match="unknown field"):
            eng.get("pressure2")


def test_no_convergence_is_runtime_error(built):
    state, params = small_state()
    with engine_c.Engine(state.replace(h=np.asarray(state.h) * 0.7),
                         params.replace(max_h_iterations=1)) as eng:
        with pytest.raises(RuntimeError, match="smoothing length did not converge"):
            eng.initialise()


@pytest.mark.parametrize("mode", ["symmetric", "deterministic"])
def test_stats_and_task_dump(built, mode):
    state, params = small_state(n=10)
    with engine_c.Engine.from_state(state, params, threads=2, mode=mode, task_dump=True,
                                    max_parts_per_cell=32) as eng:
        eng.initialise()
        eng.step()
        st = eng.stats()
        dump = eng.task_dump()
        graph = eng.task_graph()
    assert st["threads"] == 2 and len(st["busy"]) == 2
    assert 0 < st["tasked"] <= st["wall"] and st["untasked"] >= 0
    assert st["ntasks"] == len(dump) == sum(st["ntasks_by_type"].values())
    assert st["sched_overhead"] >= 0 and st["h_iterations"] >= 0
    assert set(dump["thread"]) <= {0, 1}
    assert np.all(dump["toc"] >= dump["tic"]) and np.all(dump["tic"] >= 0)
    assert np.all(dump["toc"] <= st["wall"])
    want = {"ghost", "self", "pair"} if mode == "symmetric" else {"ghost", "gather"}
    assert set(dump["type_name"]) == want
    assert set(dump["subtype_name"]) == {"none", "density", "force"}
    # No task starts before the tasks it depends on have ended.
    tic = dict(zip(dump["task_id"], dump["tic"], strict=True))
    toc = dict(zip(dump["task_id"], dump["toc"], strict=True))
    assert graph.shape[1] == 2 and np.all(graph[:, 0] < graph[:, 1])
    for a, b in graph:
        if a in toc and b in tic:
            assert tic[b] >= toc[a]
