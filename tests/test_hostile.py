"""Hostile input and shared output directories (issue 19): every reproducer is a test.

Each bad file or flag must give exit 2 and one line on stderr naming the file, the
field (or the flag) and the particle where there is one, never a traceback; both
engines (``jaxsph run``, ``refsph``). Output directories: a manifest beside the
snapshots, a refusal (exit 2) for a directory holding another run's series unless
``--overwrite``, a lock file against a second writer. Also a short run of the fuzz
harness (``tests/fuzz_ics.py``) over both Python readers.
"""

import os
import shutil
import socket
import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import fuzz_ics
import h5py
import numpy as np
import pytest
from conftest import find_refsph

from jaxsph import cases, io
from jaxsph.oracle.state import State

REPO = Path(__file__).resolve().parents[1]


REFSPH = find_refsph()
needs_refsph = pytest.mark.skipif(REFSPH is None, reason="refsph not built")


def jaxsph_cli(*args, cwd=None):
    return subprocess.run([sys.executable, "-m", "jaxsph.cli", *map(str, args)],
                          capture_output=True, text=True, timeout=600, cwd=cwd)


def refsph_cli(*args, cwd=None):
    return subprocess.run([REFSPH, *map(str, args)], capture_output=True, text=True,
                          timeout=300, cwd=cwd)


def assert_bad_input(proc, *words):
    """Exit 2, exactly one line on stderr, no traceback, every word in it."""
    err = proc.stderr.strip()
    assert proc.returncode == 2, (proc.returncode, proc.stdout[-2000:], proc.stderr[-4000:])
    assert "Traceback" not in proc.stderr, proc.stderr
    assert len(err.splitlines()) == 1, err
    for w in words:
        assert w in err, (w, err)


# ------------------------------------------------------------------ the files


def _copy(base, out, mutate):
    shutil.copy(base, out)
    with h5py.File(out, "a") as f:
        mutate(f)
    return out


def _flip(base, out):
    data = bytearray(Path(base).read_bytes())
    data[2646] ^= 1 << 6
    Path(out).write_bytes(bytes(data))
    return out


def _attr(group, name, value):
    return lambda f: fuzz_ics.replace_attr(f, group, name, value)


def _ds(name, how, data=None):
    return lambda f: fuzz_ics.replace_dataset(f, name, how, data)


def _top_dataset(f):
    del f["PartType0"]
    f["PartType0"] = np.zeros(3)


def _self_link(f):
    del f["PartType0"]
    f["PartType0"] = h5py.SoftLink("/PartType0")


def _set_all(name, value):
    def mutate(f):
        f[f"PartType0/{name}"][...] = value
    return mutate


def _box(value):
    def mutate(f):
        f["Header"].attrs["BoxSize"] = np.asarray(value, dtype=np.float64)
    return mutate


def _high_word(value):
    def mutate(f):
        hw = np.zeros(6, np.int64)
        hw[0] = value
        f["Header"].attrs["NumPart_Total_HighWord"] = hw
    return mutate


#: name -> (how to make it from the base file, words the one-line message must hold).
#: Every reproducer of issue 19 (items 1-5 and 7's masses); the file name is always
#: checked too.
FILES = {
    "bitflip_2646": (_flip, ()),
    "self_link": (lambda b, o: _copy(b, o, _self_link), ("/PartType0",)),
    "masses_group": (lambda b, o: _copy(b, o, _ds("Masses", "group")),
                     ("/PartType0/Masses", "group")),
    "masses_datatype": (lambda b, o: _copy(b, o, _ds("Masses", "datatype")),
                        ("/PartType0/Masses", "datatype")),
    "parttype0_dataset": (lambda b, o: _copy(b, o, _top_dataset),
                          ("/PartType0", "dataset")),
    "time_abc": (lambda b, o: _copy(b, o, _attr("Header", "Time", "abc")), ("Time",)),
    "time_empty": (lambda b, o: _copy(b, o, _attr("Header", "Time", h5py.Empty("f8"))),
                   ("Time",)),
    "time_compound": (lambda b, o: _copy(b, o, _attr("Header", "Time", np.array(
        [(1.0, 2)], dtype=[("a", "f8"), ("b", "i4")])[0])), ("Time",)),
    "time_true": (lambda b, o: _copy(b, o, _attr("Header", "Time", True)), ("Time",)),
    "time_complex": (lambda b, o: _copy(b, o, _attr("Header", "Time", 1 + 2j)), ("Time",)),
    "time_quad": (lambda b, o: _copy(b, o, _attr("Header", "Time", "<quad>")), ("Time",)),
    "masses_quad": (lambda b, o: _copy(b, o, _ds("Masses", "quad")), ("Masses",)),
    "units_complex": (lambda b, o: _copy(b, o, _attr("Units", "Unit mass in cgs (U_M)",
                                                     1 + 1j)), ("Unit mass",)),
    "huge_n": (lambda b, o: fuzz_ics.huge_n(o, 2**33), ("NumPart_Total", "8589934592")),
    "huge_n_unwritten": (lambda b, o: fuzz_ics.huge_n(o, 2**20), ("1048576",)),
    "high_word_wraps": (lambda b, o: _copy(b, o, _high_word(2**32)), ("HighWord",)),
    "numpart_complex": (lambda b, o: fuzz_ics.huge_n(
        o, 450, total=np.array([450 + 1j, 0, 0, 0, 0, 0])), ("NumPart_Total",)),
    "masses_subnormal": (lambda b, o: _copy(b, o, _set_all("Masses", 5e-324)),
                         ("m of particle 0", "5e-324")),
}

#: Files the C reader refuses in its own words (the Python words may differ);
#: the C reader's words for these are checked loosely: file named, one line.
C_WORDS = {"self_link": ("PartType0",), "masses_group": ("Masses",),
           "masses_datatype": ("Masses",), "parttype0_dataset": ("PartType0",),
           "huge_n": ("NumPart_Total",),
           "high_word_wraps": ("NumPart_Total",), "numpart_complex": ("NumPart_Total",),
           "masses_quad": ("Masses",), "masses_subnormal": ("m of particle 0",),
           "units_complex": ("Unit mass",)}
#: The C reader reads these as valid (an unwritten binary128 attribute converts to 0).
C_ACCEPTS = {"time_quad"}


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    d = tmp_path_factory.mktemp("hostile")
    base = d / "base.hdf5"
    assert jaxsph_cli("ics", "sod_1d", "-o", base).returncode == 0
    out = {"base": base}
    for name, (make, _) in FILES.items():
        out[name] = Path(make(base, d / f"{name}.hdf5"))
    box = d / "box_1e308.hdf5"
    out["box_1e308"] = Path(_copy(base, box, _box([1e308, 1, 1])))
    return out


# The reader reproducers run as one batch of parallel subprocesses (each imports JAX).
@pytest.fixture(scope="module")
def jaxsph_results(files, tmp_path_factory):
    d = tmp_path_factory.mktemp("hostile_runs")
    names = list(FILES)

    def one(name):
        return name, jaxsph_cli("run", "--ics", files[name], "--steps", 1, "--quiet", "-o",
                                d / name, "--set", "integrator=global")

    with ThreadPoolExecutor(max_workers=3) as pool:
        return dict(pool.map(one, names))


@pytest.mark.parametrize("name", list(FILES))
def test_jaxsph_refuses_hostile_file(name, files, jaxsph_results):
    proc = jaxsph_results[name]
    assert_bad_input(proc, files[name].name, *FILES[name][1])
    assert not (files[name].parent / name).exists() or not list(
        (files[name].parent / name).glob("snapshot_*")), "bad input still wrote snapshots"


@pytest.mark.parametrize("name", list(FILES))
def test_python_reader_raises_icerror(name, files):
    for reader in (io.read_ics, io.read_snapshot):
        with pytest.raises(io.ICError) as exc:
            reader(files[name])
        msg = str(exc.value)
        assert msg.startswith(str(files[name])) and "\n" not in msg
        for w in FILES[name][1]:
            assert w in msg


@needs_refsph
@pytest.mark.parametrize("name", list(FILES))
def test_refsph_refuses_hostile_file(name, files, tmp_path):
    # --steps alone is a global-step run (a time-bin run needs --t-end for its time line).
    proc = refsph_cli("--ics", files[name], "--steps", 1, "--quiet", "--out", tmp_path / "o",
                      "--set", "integrator=global")
    if name in C_ACCEPTS:
        assert proc.returncode == 0, proc.stderr
        return
    assert_bad_input(proc, files[name].name, *C_WORDS.get(name, FILES[name][1]))


@pytest.fixture(scope="module")
def small_huge_box(files, tmp_path_factory):
    """The first 40 particles of the sod_1d ICs in a box of sides [1e308, 1, 1]."""
    from jaxsph import io

    state, meta = io.read_ics(files["base"])
    small = {k: np.asarray(getattr(state, k))[:40] for k in ("x", "v", "m", "h", "u", "id")}
    path = tmp_path_factory.mktemp("huge_box") / "box_1e308_small.hdf5"
    io.write_ics(path, State.from_arrays(**small), np.array([1e308, 1.0, 1.0]), 1)
    return path


def test_box_1e308_runs_on_the_oracle(small_huge_box, tmp_path):
    proc = jaxsph_cli("run", "--ics", small_huge_box, "--steps", 1, "--quiet", "-o",
                      tmp_path / "o", "--set", "integrator=global")
    assert proc.returncode == 0, proc.stderr
    assert "Traceback" not in proc.stderr


@needs_refsph
def test_box_1e308_runs_on_the_c_engine(files, tmp_path):
    proc = refsph_cli("--ics", files["box_1e308"], "--steps", 1, "--quiet", "--out",
                      tmp_path / "o", "--set", "integrator=global")
    assert proc.returncode == 0, proc.stderr


# ------------------------------------------------------------------ flags

FLAGS = {
    "case_eta_abc": (("run", "sod_1d", "--set", "eta=abc"), ("eta", "abc")),
    "case_gamma_1": (("run", "sod_1d", "--set", "gamma=1"), ("gamma", "must be > 1")),
    "case_max_h_iterations_1.5": (("run", "sod_1d", "--set", "max_h_iterations=1.5"),
                                  ("max_h_iterations", "integer")),
    "t_end_inf": (("run", "sod_1d", "--t-end", "inf"), ("t_end", "finite")),
    "t_end_nan": (("run", "sod_1d", "--t-end", "nan"), ("t_end", "finite")),
    "cfl_inf": (("run", "sod_1d", "--set", "cfl=inf"), ("cfl", "finite")),
    "eta_nan": (("run", "sod_1d", "--set", "eta=nan"), ("eta", "finite")),
    "dt_inf": (("run", "sod_1d", "--dt", "inf"), ("dt", "finite")),
    "dt_zero": (("run", "sod_1d", "--dt", "0"), ("dt", "> 0")),
    "snapshots_negative": (("run", "sod_1d", "--snapshots", "-1"), ("snapshots",)),
    "report_proc": (("crosscheck", "sod_1d", "--report", "/proc/x.json"), ("/proc/x.json",)),
}


@pytest.fixture(scope="module")
def flag_results(files, tmp_path_factory):
    d = tmp_path_factory.mktemp("hostile_flags")
    jobs = dict(FLAGS)
    jobs["ics_eta_abc"] = (("run", "--ics", files["base"], "--t-end", "0.01", "--set",
                            "eta=abc"), ("eta", "abc"))
    jobs["ics_gamma_1"] = (("run", "--ics", files["base"], "--t-end", "0.01", "--set",
                            "gamma=1"), ("gamma",))

    def one(item):
        name, (argv, _) = item
        extra = ("-o", d / name) if argv[0] == "run" else ()
        return name, jaxsph_cli(*argv, *extra, "--quiet")

    with ThreadPoolExecutor(max_workers=3) as pool:
        return jobs, dict(pool.map(one, jobs.items()))


@pytest.mark.parametrize("name", list(FLAGS) + ["ics_eta_abc", "ics_gamma_1"])
def test_bad_flag_exits_2_naming_it(name, flag_results):
    jobs, results = flag_results
    proc = results[name]
    assert_bad_input(proc, *jobs[name][1])
    if name == "report_proc":
        assert "steps" not in proc.stdout, "the comparison ran before the path was checked"


@needs_refsph
@pytest.mark.parametrize("argv, words", [
    (("--set", "eta=abc"), ("eta", "abc")),
    (("--set", "gamma=1"), ("gamma", "1.0")),
    (("--set", "max_h_iterations=1.5"), ("max_h_iterations",)),
    (("--set", "cfl=inf"), ("cfl", "finite")),
    (("--set", "eta=inf"), ("eta", "finite")),
    (("--t-end", "inf"), ("--t-end",)),
    (("--t-end", "nan"), ("--t-end",)),
    (("--dt", "inf"), ("--dt",)),
])
def test_refsph_bad_flag_exits_2(argv, words, files, tmp_path):
    base = ("--ics", files["base"], "--out", tmp_path / "o", "--quiet")
    if "--t-end" not in argv:
        base += ("--steps", 1, "--set", "integrator=global")
    assert_bad_input(refsph_cli(*base, *argv), *words)


def test_params_rules_table():
    from jaxsph.checks import InputError, check_params

    with pytest.raises(InputError, match="gamma is 1.0, must be > 1.0"):
        check_params({"gamma": 1})
    with pytest.raises(InputError, match="max_h_iterations is 1.5, must be an integer"):
        check_params({"max_h_iterations": 1.5})
    with pytest.raises(InputError, match="eta is True, must be a real number"):
        check_params({"eta": True})
    with pytest.raises(InputError, match="dt_max is nan, must be finite"):
        check_params({"dt_max": float("nan")})
    assert check_params({"h_max": float("inf"), "max_h_iterations": 3.0}) == {
        "h_max": float("inf"), "max_h_iterations": 3}


def test_case_overrides_checked_before_the_set_up():
    from jaxsph.checks import InputError

    with pytest.raises(InputError, match="gamma"):  # was a ZeroDivisionError
        cases.build_ics("sod_1d", gamma=1.0)
    with pytest.raises(InputError, match="eta"):  # was a UFuncNoLoopError
        cases.build_ics("sedov_1d", eta="abc")


# ------------------------------------------------------------------ output directories


def _run(out, *extra, steps=2, snapshots=2):
    return jaxsph_cli("run", "sod_1d", "--steps", steps, "--snapshots", snapshots, "-o", out,
                      "--quiet", *extra)


def test_output_directory_manifest_refusal_overwrite(tmp_path):
    out = tmp_path / "o"
    first = _run(out, steps=4, snapshots=5)
    assert first.returncode == 0, first.stderr
    names = sorted(p.name for p in out.iterdir())
    assert names == ["manifest.hdf5"] + [f"snapshot_{k:04d}.hdf5" for k in range(5)]
    with h5py.File(out / "manifest.hdf5") as f:
        assert f.attrs["Engine"] == "jaxsph" and f.attrs["Status"] == "complete"
        assert "--snapshots 5" in f.attrs["Command"]
        assert f.attrs["NumFiles"] == 5 and f.attrs["NumSteps"] == 4
        assert float(f.attrs["TimeStart"]) == 0.0 and float(f.attrs["TimeFinal"]) > 0
        assert "Version" in f.attrs and float(f["Parameters"].attrs["gamma"]) > 1

    # Another run into it (different parameters, shorter) refuses and changes nothing.
    second = _run(out, "--set", "cfl=0.05", steps=1)
    assert_bad_input(second, str(out), "another run's series", "--overwrite")
    assert len(list(out.glob("snapshot_*.hdf5"))) == 5

    # --overwrite removes the old series and a stale temporary file first.
    stale = out / ".snapshot_0005.hdf5.abc123.tmp"
    stale.write_bytes(b"x")
    third = _run(out, "--overwrite", "--set", "cfl=0.05", steps=1)
    assert third.returncode == 0, third.stderr
    assert sorted(p.name for p in out.iterdir()) == [
        "manifest.hdf5", "snapshot_0000.hdf5", "snapshot_0001.hdf5"]
    times = []
    for p in sorted(out.glob("snapshot_*.hdf5")):
        with h5py.File(p) as f:
            times.append(float(f["Header"].attrs["Time"][0]))
            assert float(f["Parameters"].attrs["cfl"]) == 0.05
    assert times == sorted(times)


def test_stale_temporary_removed_without_a_series(tmp_path):
    out = tmp_path / "o"
    out.mkdir()
    (out / ".snapshot_0005.hdf5.XXXX.tmp").write_bytes(b"half")
    proc = _run(out, steps=1)
    assert proc.returncode == 0, proc.stderr
    assert not list(out.glob("*.tmp")) and not (out / ".jaxsph.lock").exists()


def test_second_writer_refuses_while_a_lock_is_held(tmp_path):
    out = tmp_path / "o"
    out.mkdir()
    (out / ".jaxsph.lock").write_text(f"{os.getpid()} {socket.gethostname()}\n")
    proc = _run(out, steps=1)
    assert_bad_input(proc, str(out), "another run", f"pid {os.getpid()}")
    assert not list(out.glob("snapshot_*"))
    # A lock whose process is gone is stale and taken over.
    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"],
                          capture_output=True, text=True).stdout.strip()
    (out / ".jaxsph.lock").write_text(f"{dead} {socket.gethostname()}\n")
    proc = _run(out, steps=1)
    assert proc.returncode == 0, proc.stderr
    assert not (out / ".jaxsph.lock").exists()


def test_two_concurrent_runs_second_refuses(tmp_path):
    out = tmp_path / "o"
    first = subprocess.Popen([sys.executable, "-m", "jaxsph.cli", "run", "sod_1d", "--steps",
                              "200", "--snapshots", "3", "-o", str(out), "--quiet"],
                             stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        import time

        t0 = time.time()
        while not (out / ".jaxsph.lock").exists():
            assert first.poll() is None, first.communicate()
            assert time.time() - t0 < 300
            time.sleep(0.05)
        second = _run(out, "--overwrite", steps=1)
        assert_bad_input(second, "another run", f"pid {first.pid}")
    finally:
        _, err = first.communicate(timeout=600)
    assert first.returncode == 0, err
    assert len(list(out.glob("snapshot_*.hdf5"))) == 3


@needs_refsph
def test_refsph_output_directory(files, tmp_path):
    out = tmp_path / "o"
    args = ("--ics", files["base"], "--quiet", "--out", out, "--set", "integrator=global")
    proc = refsph_cli(*args, "--steps", 3, "--snapshots", 4)
    assert proc.returncode == 0, proc.stderr
    with h5py.File(out / "manifest.hdf5") as f:
        assert f.attrs["Engine"] == b"refsph" and f.attrs["Status"] == b"complete"
        assert f.attrs["NumSteps"] == 3 and f.attrs["NumFiles"] == 4
        assert b"--snapshots 4" in f.attrs["Command"]
        assert float(f["Parameters"].attrs["gamma"]) > 1
    assert_bad_input(refsph_cli(*args, "--steps", 1), "another run's series", "--overwrite")
    (out / "snapshot_0007.hdf5.tmp").write_bytes(b"half")
    proc = refsph_cli(*args, "--steps", 1, "--overwrite")
    assert proc.returncode == 0, proc.stderr
    assert sorted(p.name for p in out.iterdir()) == [
        "manifest.hdf5", "snapshot_0000.hdf5", "snapshot_0001.hdf5"]
    # The engines share the rules: jaxsph refuses refsph's series, and the lock.
    assert_bad_input(_run(out, steps=1), "another run's series", "refsph")
    (out / ".jaxsph.lock").write_text(f"{os.getpid()} {socket.gethostname()}\n")
    assert_bad_input(refsph_cli(*args, "--steps", 1, "--overwrite"), "another run",
                     f"pid {os.getpid()}")


# ------------------------------------------------------------------ the fuzz harness


def test_fuzz_short_campaign():
    results = fuzz_ics.campaign(per_class=8, seed=0)
    assert set(results) == set(fuzz_ics.CLASSES)
    escapes = [(cls, e) for cls, r in results.items() for e in r["escapes"]]
    assert not escapes, escapes
    assert all(r["inputs"] >= 6 for r in results.values()), fuzz_ics.table(results)


@needs_refsph
@pytest.mark.parametrize("setting", ["gamma=1", "eta=-1", "cfl=inf", "h_min=-1",
                                     "max_h_iterations=0", "max_volume_change=1",
                                     "alpha=-0.5", "dt_max=0", "h_tolerance=0", "h_max=0",
                                     "eta=inf", "gamma=inf"])
def test_parameter_rules_same_words_both_sides(setting, files, tmp_path):
    from jaxsph.checks import InputError
    from jaxsph.oracle.state import Params

    name, _, value = setting.partition("=")
    with pytest.raises(InputError) as exc:
        Params(**{name: float(value) if name != "max_h_iterations" else int(value)}).check()
    proc = refsph_cli("--ics", files["base"], "--steps", 1, "--quiet", "--out", tmp_path / "o",
                      "--set", "integrator=global", "--set", setting)
    assert_bad_input(proc)
    assert proc.stderr.strip() == f"refsph: {exc.value}"


@needs_refsph
def test_refsph_survives_libhdf5_heap_corruption(tmp_path):
    """A corrupted attribute datatype on which libhdf5 1.10.8 corrupts its own heap.

    The file is input 329 of `fuzz_io`'s flip class (seed 20240611). Read in-process
    it aborted refsph at a later allocation (SIGABRT, exit 134); refsph reads its
    initial conditions in a child process, so it exits 2 with one line.
    """
    src = Path(__file__).resolve().parent / "data" / "libhdf5_heap_corruption.hdf5"
    proc = refsph_cli("--ics", src, "--steps", 1, "--quiet", "--out", tmp_path / "o",
                      "--set", "integrator=global")
    assert_bad_input(proc, "refsph:")
