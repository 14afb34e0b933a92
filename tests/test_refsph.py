"""The `refsph` C program end to end: runs, snapshot naming and times, swiftsimio, exit codes.

Initial conditions are written here with h5py only (no JAX), in SWIFT's IC layout
(formats.md). The program is the one of the library under test (`conftest.find_refsph`:
``JAXSPH_REFSPH_BIN``, which the session sets, else ``jaxsph/bin/refsph`` beside the
package).
"""

import glob
import os
import subprocess

import h5py
import numpy as np
import pytest
from conftest import find_refsph

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
#: Wall-clock limit of one refsph run in these tests, s (the runs take well under 1 s).
RUN_TIMEOUT = 120
#: Output times are t_start + j (t_end - t_start)/(K - 1), computed in double.
RTOL_TIME = 1e-15
N_1D = 64  # particles of the 1D test ICs
BOX_1D = 1.0
ETA = 1.2348


@pytest.fixture(scope="module")
def refsph():
    exe = find_refsph()
    if exe is None:
        pytest.skip("refsph was not built: reference_c/cmake/refsph_io.cmake skips the program "
                    "when CMake finds no HDF5 C library (install libhdf5-dev, then "
                    "`cmake -S reference_c -B build/c && cmake --build build/c`), "
                    "or set JAXSPH_REFSPH_BIN")
    return exe


def run(exe, *args, cwd=None):
    return subprocess.run([exe, *map(str, args)], capture_output=True, text=True,
                          timeout=RUN_TIMEOUT, cwd=cwd)


def ic_arrays(n=N_1D, seed=0):
    """A 1D periodic lattice at rho = 1 with a small velocity wave (dict of arrays)."""
    x = np.zeros((n, 3))
    x[:, 0] = (np.arange(n) + 0.5) * BOX_1D / n
    v = np.zeros((n, 3))
    v[:, 0] = 0.01 * np.sin(2 * np.pi * x[:, 0] / BOX_1D)
    rng = np.random.default_rng(seed)
    ids = (rng.permutation(10 * n)[:n] + 1).astype(np.uint64)
    return dict(x=x, v=v, m=np.full(n, BOX_1D / n), h=np.full(n, ETA * BOX_1D / n),
                u=np.ones(n), id=ids)


def write_ics(path, a=None, dim=1, box=(BOX_1D, BOX_1D, BOX_1D), skip=(), header=None,
              rename=None):
    """Write SWIFT-style initial conditions; `skip`/`rename` drop or rename datasets."""
    a = ic_arrays() if a is None else a
    n = a["x"].shape[0]
    names = {"x": "Coordinates", "v": "Velocities", "m": "Masses", "h": "SmoothingLength",
             "u": "InternalEnergy", "id": "ParticleIDs"}
    with h5py.File(path, "w") as f:
        hdr = f.create_group("Header")
        attrs = {"BoxSize": np.asarray(box, dtype=float),
                 "NumPart_Total": np.array([n, 0, 0, 0, 0, 0], dtype=np.uint32),
                 "NumPart_Total_HighWord": np.zeros(6, dtype=np.uint32),
                 "NumPart_ThisFile": np.array([n, 0, 0, 0, 0, 0], dtype=np.int64),
                 "Flag_Entropy_ICs": np.zeros(6, dtype=np.uint32),
                 "NumFilesPerSnapshot": np.array([1], dtype=np.int32),
                 "Dimension": np.array([dim], dtype=np.int32)}
        attrs.update(header or {})
        for k, val in attrs.items():
            if val is not None:
                hdr.attrs[k] = val
        units = f.create_group("Units")
        for name in ("Unit mass in cgs (U_M)", "Unit length in cgs (U_L)",
                     "Unit time in cgs (U_t)", "Unit current in cgs (U_I)",
                     "Unit temperature in cgs (U_T)"):
            units.attrs[name] = np.array([1.0])
        gas = f.create_group("PartType0")
        for field, name in names.items():
            if field in skip:
                continue
            gas[(rename or {}).get(name, name)] = a[field]
    return path


def snapshot_times(out):
    files = sorted(glob.glob(os.path.join(out, "snapshot_*.hdf5")))
    times = []
    for fn in files:
        with h5py.File(fn, "r") as f:
            t = f["Header"].attrs["Time"]
            assert np.shape(t) == (1,), f"{fn}: Header Time must be a 1-element array"
            times.append(float(t[0]))
    return [os.path.basename(p) for p in files], times


def one_line_error(proc):
    err = proc.stderr.strip()
    assert err.startswith("refsph: "), f"stderr is not a refsph message: {proc.stderr!r}"
    assert "\n" not in err, f"message is not one line: {proc.stderr!r}"
    assert "Traceback" not in err and "HDF5-DIAG" not in err
    return err


# --------------------------------------------------------------------------- good runs


def test_help_and_list_fields(refsph):
    proc = run(refsph, "--help")
    assert proc.returncode == 0 and "--ics" in proc.stdout and "--t-end" in proc.stdout
    proc = run(refsph, "--list-fields")
    assert proc.returncode == 0
    rows = [line.split() for line in proc.stdout.splitlines()]
    assert rows and all(len(r) == 7 for r in rows)
    assert ["x", "Coordinates", "0", "1", "0", "0", "0"] in rows
    assert any(r[:2] == ["rho", "Densities"] for r in rows)


def test_run_writes_first_and_last_snapshot(refsph, tmp_path):
    ics = write_ics(tmp_path / "ics.hdf5")
    out = tmp_path / "out" / "nested"  # created if missing
    proc = run(refsph, "--ics", ics, "--t-end", 0.01, "--out", out, "--quiet")
    assert proc.returncode == 0, proc.stderr
    names, times = snapshot_times(out)
    assert names == ["snapshot_0000.hdf5", "snapshot_0001.hdf5"]
    assert times == [0.0, 0.01]
    assert not [p for p in os.listdir(out) if not p.endswith(".hdf5")], "temporary files left"
    assert "step " not in proc.stdout, "--quiet still printed progress lines"
    assert "steps" in proc.stdout and "particles" in proc.stdout, "no per-run timing line"


def test_snapshots_evenly_spaced_and_progress(refsph, tmp_path):
    ics = write_ics(tmp_path / "ics.hdf5")
    proc = run(refsph, "--ics", ics, "--t-end", 0.02, "--snapshots", 5, "--out", tmp_path / "o")
    assert proc.returncode == 0, proc.stderr
    names, times = snapshot_times(tmp_path / "o")
    assert names == [f"snapshot_{k:04d}.hdf5" for k in range(5)]
    np.testing.assert_allclose(times, np.linspace(0.0, 0.02, 5), rtol=RTOL_TIME, atol=0)
    steps = [line for line in proc.stdout.splitlines() if line.startswith("step ")]
    assert len(steps) >= 4, "expected a progress line per step"


def test_snapshot_contents_and_swiftsimio(refsph, tmp_path):
    swiftsimio = pytest.importorskip("swiftsimio")
    unyt = pytest.importorskip("unyt")
    a = ic_arrays()
    ics = write_ics(tmp_path / "ics.hdf5", a)
    proc = run(refsph, "--ics", ics, "--t-end", 0.01, "--out", tmp_path, "--quiet")
    assert proc.returncode == 0, proc.stderr
    path = tmp_path / "snapshot_0001.hdf5"
    data = swiftsimio.load(str(path))
    rho = data.gas.densities
    assert str(rho.units) == "g/cm**3"
    rho = np.asarray(rho.value)
    assert rho.shape == (N_1D,) and np.all(np.isfinite(rho)) and np.all(rho > 0)
    # Uniform 1D lattice: rho = 1 up to the small velocity wave.
    np.testing.assert_allclose(rho, 1.0, rtol=0.05)
    np.testing.assert_array_equal(np.asarray(data.gas.particle_ids), a["id"])
    assert float(data.metadata.time.value) == 0.01
    with h5py.File(path, "r") as f:
        assert f["Header"].attrs["Code"] == b"refsph"
        assert int(f["Header"].attrs["Dimension"][0]) == 1
        assert list(f["Header"].attrs["NumPart_ThisFile"])[:2] == [N_1D, 0]
        gas = f["PartType0"]
        for name in ("Coordinates", "Velocities", "Masses", "SmoothingLengths",
                     "InternalEnergies", "Densities", "Pressures", "Entropies", "ParticleIDs",
                     "Accelerations", "InternalEnergyRates", "SmoothingLengthRates",
                     "SignalVelocities", "PredictedVelocities", "FullVelocities",
                     "FullInternalEnergies", "TimeBins"):
            assert name in gas, f"snapshot lacks {name}"
            for attr in ("U_M exponent", "U_L exponent", "U_t exponent", "U_I exponent",
                         "U_T exponent", "a-scale exponent", "h-scale exponent",
                         "Conversion factor to CGS (not including cosmological corrections)"):
                assert np.shape(gas[name].attrs[attr]) == (1,), f"{name}: {attr}"
            assert "Description" in gas[name].attrs
        x = gas["Coordinates"][...]
        assert np.all(x[:, 1:] == 0) and np.all((x[:, 0] >= 0) & (x[:, 0] < BOX_1D))
        gamma = float(f["HydroScheme"].attrs["Adiabatic index"][0])
        np.testing.assert_allclose(gas["Pressures"][...], (gamma - 1) * rho
                                   * gas["InternalEnergies"][...], rtol=1e-12)
        assert f["Parameters"].attrs["kernel"] == b"cubic_spline"
        # The restart attributes and datasets (formats.md §2 "Restart files").
        hdr = f["Header"].attrs
        assert hdr["Integrator"] == b"bins" and f["Parameters"].attrs["integrator"] == b"bins"
        assert hdr["IntegerTime"].dtype == np.int64 and hdr["IntegerTime"][0] == 2**57
        assert hdr["TimeLineBegin"][0] == 0.0 and hdr["TimeLineEnd"][0] == 0.01
        assert gas["TimeBins"].dtype == np.int8 and gas["TimeBins"].shape == (N_1D,)
        assert np.all((gas["TimeBins"][...] >= 1) & (gas["TimeBins"][...] <= 56))
        for name in ("PredictedVelocities", "FullVelocities"):
            assert gas[name].shape == (N_1D, 3) and np.all(gas[name][:, 1:] == 0)
    # swiftsimio reads the new datasets too, with their units (TimeBins dimensionless).
    assert str(data.gas.predicted_velocities.units) == "cm/s"
    assert str(data.gas.full_velocities.units) == "cm/s"
    assert str(data.gas.full_internal_energies.units) == "cm**2/s**2"
    assert data.gas.time_bins.units == unyt.dimensionless
    np.testing.assert_array_equal(np.asarray(data.gas.time_bins.value),
                                  h5py.File(path, "r")["PartType0/TimeBins"][...])


def test_fixed_steps_and_restart_from_snapshot(refsph, tmp_path):
    ics = write_ics(tmp_path / "ics.hdf5")
    # A fixed dt is a global-step run (a time-bin run takes the steps of its bins).
    proc = run(refsph, "--ics", ics, "--steps", 3, "--dt", 1e-3, "--out", tmp_path / "a",
               "--quiet", "--set", "integrator=global")
    assert proc.returncode == 0, proc.stderr
    names, times = snapshot_times(tmp_path / "a")
    assert names == ["snapshot_0000.hdf5", "snapshot_0001.hdf5"]
    assert times[0] == 0.0 and times[1] == pytest.approx(3e-3, rel=1e-14)
    # A snapshot restarts a run at its time.
    last = tmp_path / "a" / "snapshot_0001.hdf5"
    proc = run(refsph, "--ics", last, "--t-end", 0.005, "--out", tmp_path / "b", "--quiet")
    assert proc.returncode == 0, proc.stderr
    _, times = snapshot_times(tmp_path / "b")
    assert times[0] == pytest.approx(3e-3, rel=1e-14) and times[-1] == 0.005
    # An end time before the snapshot's time is bad usage.
    proc = run(refsph, "--ics", last, "--t-end", 0.001, "--out", tmp_path / "c")
    assert proc.returncode == 2 and "start time" in one_line_error(proc)


@pytest.mark.parametrize("integrator", ["global", "bins"])
def test_deterministic_mode_thread_invariant(refsph, tmp_path, integrator):
    ics = write_ics(tmp_path / "ics.hdf5")
    outs = []
    # A time-bin run needs its time line (--t-end); both stop after 5 steps.
    end = ["--t-end", 0.05] if integrator == "bins" else []
    for threads in (1, 3):
        out = tmp_path / f"t{threads}"
        proc = run(refsph, "--ics", ics, "--steps", 5, *end, "--threads", threads, "--mode",
                   "deterministic", "--out", out, "--quiet", "--set", f"integrator={integrator}")
        assert proc.returncode == 0, proc.stderr
        with h5py.File(out / "snapshot_0001.hdf5", "r") as f:
            outs.append({k: f["PartType0"][k][...] for k in f["PartType0"]})
    for k in outs[0]:
        np.testing.assert_array_equal(outs[0][k], outs[1][k], err_msg=k)


# --------------------------------------------------------------------------- bad input


def _nan(field, i=5, comp=0):
    def mutate(a):
        if a[field].ndim == 2:
            a[field][i, comp] = np.nan
        else:
            a[field][i] = np.nan
    return mutate


def _set(field, i, value):
    def mutate(a):
        a[field][i] = value
    return mutate


BAD_ARRAYS = [
    pytest.param(_nan("x"), ("Coordinates", "particle"), id="nan-x"),
    pytest.param(_nan("v"), ("Velocities", "particle"), id="nan-v"),
    pytest.param(_nan("m"), ("Masses", "particle"), id="nan-m"),
    pytest.param(_nan("h"), ("SmoothingLength", "particle"), id="nan-h"),
    pytest.param(_nan("u"), ("InternalEnergy", "particle"), id="nan-u"),
    pytest.param(_set("m", 3, -1.0), ("m of particle", "must be > 0"), id="negative-m"),
    pytest.param(_set("h", 3, 0.0), ("h of particle", "must be > 0"), id="zero-h"),
    pytest.param(_set("u", 3, -1.0), ("u of particle", ">= 0"), id="negative-u"),
    pytest.param(lambda a: a["x"].__setitem__((2, 1), 0.5), ("Dimension", "particle"),
                 id="y-in-1d"),
    pytest.param(lambda a: a["id"].__setitem__(7, a["id"][2]), ("more than one particle",),
                 id="duplicate-id"),
    pytest.param(lambda a: a["x"].__setitem__((4, 0), 1.5), ("particle",), id="outside-box"),
]


@pytest.mark.parametrize("mutate, words", BAD_ARRAYS)
def test_bad_values_exit_2(refsph, tmp_path, mutate, words):
    a = ic_arrays()
    mutate(a)
    ics = write_ics(tmp_path / "bad.hdf5", a)
    proc = run(refsph, "--ics", ics, "--t-end", 0.01, "--out", tmp_path / "out")
    assert proc.returncode == 2, (proc.returncode, proc.stderr)
    err = one_line_error(proc)
    for w in words:
        assert w in err, f"{w!r} not in {err!r}"
    assert not (tmp_path / "out").exists() or not os.listdir(tmp_path / "out")


BAD_FILES = [
    pytest.param(dict(skip=("m",)), ("Masses",), id="missing-Masses"),
    pytest.param(dict(skip=("h",)), ("SmoothingLength",), id="missing-h"),
    pytest.param(dict(skip=("id",)), ("ParticleIDs",), id="missing-ids"),
    pytest.param(dict(rename={"Coordinates": "Coords"}), ("Coordinates",), id="renamed"),
    pytest.param(dict(header={"BoxSize": None}), ("BoxSize",), id="no-BoxSize"),
    pytest.param(dict(header={"NumPart_Total": np.zeros(6, dtype=np.uint32),
                              "NumPart_ThisFile": None}), ("NumPart_Total",), id="N=0"),
    pytest.param(dict(header={"Flag_Entropy_ICs": np.ones(6, dtype=np.uint32)}),
                 ("Flag_Entropy_ICs",), id="entropy-ics"),
    pytest.param(dict(header={"Dimension": np.array([4], dtype=np.int32)}), ("Dimension",),
                 id="dimension-4"),
]


@pytest.mark.parametrize("kw, words", BAD_FILES)
def test_bad_layout_exit_2(refsph, tmp_path, kw, words):
    ics = write_ics(tmp_path / "bad.hdf5", **kw)
    proc = run(refsph, "--ics", ics, "--t-end", 0.01, "--out", tmp_path / "out")
    assert proc.returncode == 2, (proc.returncode, proc.stderr)
    err = one_line_error(proc)
    for w in words:
        assert w in err, f"{w!r} not in {err!r}"


def test_wrong_shape_exit_2(refsph, tmp_path):
    path = write_ics(tmp_path / "bad.hdf5")
    with h5py.File(path, "a") as f:
        del f["PartType0/Coordinates"]
        f["PartType0/Coordinates"] = np.zeros((N_1D, 2))
    proc = run(refsph, "--ics", path, "--t-end", 0.01, "--out", tmp_path / "out")
    assert proc.returncode == 2 and "Coordinates" in one_line_error(proc)


def test_truncated_missing_and_foreign_files_exit_2(refsph, tmp_path):
    good = write_ics(tmp_path / "good.hdf5")
    blob = good.read_bytes()
    for cut in (0, 100, len(blob) // 2, len(blob) - 1):
        bad = tmp_path / f"cut{cut}.hdf5"
        bad.write_bytes(blob[:cut])
        proc = run(refsph, "--ics", bad, "--t-end", 0.01, "--out", tmp_path / "out")
        assert proc.returncode == 2, (cut, proc.stderr)
        assert bad.name in one_line_error(proc)
    text = tmp_path / "notes.txt"
    text.write_text("not HDF5\n")
    proc = run(refsph, "--ics", text, "--t-end", 0.01)
    assert proc.returncode == 2 and "not an HDF5 file" in one_line_error(proc)
    proc = run(refsph, "--ics", tmp_path / "nothing.hdf5", "--t-end", 0.01)
    assert proc.returncode == 2 and "No such file" in one_line_error(proc)


@pytest.mark.parametrize("args, words", [
    pytest.param([], "--ics", id="no-args"),
    pytest.param(["--ics", "{ics}"], "--t-end", id="no-end"),
    pytest.param(["--ics", "{ics}", "--t-end", "x"], "--t-end", id="bad-t-end"),
    pytest.param(["--ics", "{ics}", "--t-end", "nan"], "--t-end", id="nan-t-end"),
    pytest.param(["--ics", "{ics}", "--t-end", "0.1", "--bogus"], "--bogus", id="unknown"),
    pytest.param(["--ics", "{ics}", "--t-end", "0.1", "--threads", "0"], "--threads",
                 id="threads-0"),
    pytest.param(["--ics", "{ics}", "--t-end", "0.1", "--mode", "fast"], "--mode", id="mode"),
    pytest.param(["--ics", "{ics}", "--t-end", "0.1", "--snapshots", "-1"], "--snapshots",
                 id="snapshots"),
    pytest.param(["--ics", "{ics}", "--t-end", "0.1", "--dt", "0"], "--dt", id="dt-0"),
    pytest.param(["--ics", "{ics}", "--steps", "0"], "--steps", id="steps-0"),
    pytest.param(["--ics", "{ics}", "--t-end", "0.1", "--set", "bogus=1"], "bogus", id="set"),
    pytest.param(["--ics", "{ics}", "--t-end", "0.1", "--set", "eta=abc"], "eta",
                 id="set-value"),
    pytest.param(["--ics", "{ics}", "--t-end", "0.1", "--set", "kernel=gauss"], "kernel",
                 id="set-kernel"),
    pytest.param(["--ics", "{ics}", "--t-end", "0.1", "--set", "eta=-1"], "eta",
                 id="set-eta-negative"),
    pytest.param(["--ics", "{ics}", "--t-end", "0.1", "--out"], "--out", id="no-value"),
    pytest.param(["--ics", "{ics}", "--t-end", "0.1", "--set", "integrator=foo"],
                 "--set integrator: 'foo' must be bins or global", id="set-integrator"),
    pytest.param(["--ics", "{ics}", "--t-end", "0.1", "--set", "limiter=on"], "limiter",
                 id="set-limiter"),
    pytest.param(["--ics", "{ics}", "--t-end", "0.1", "--set", "dt_min=-1"], "dt_min",
                 id="set-dt-min"),
    pytest.param(["--ics", "{ics}", "--t-end", "0.1", "--dt", "1e-3"],
                 "a fixed dt needs integrator = global", id="dt-with-bins"),
    pytest.param(["--ics", "{ics}", "--steps", "3"], "--t-end", id="bins-without-t-end"),
    pytest.param(["--ics", "{ics}", "--t-end", "0.1", "--log", "{file}/log.txt"], "--log",
                 id="log-unwritable"),
    pytest.param(["--ics", "{ics}", "--t-end", "0.1", "--out", "{file}"], "not a directory",
                 id="out-is-file"),
    pytest.param(["--ics", "{ics}", "--t-end", "0.1", "--output-precision", "float16"],
                 "--output-precision is 'float16', must be float32 or float64",
                 id="output-precision"),
    pytest.param(["--ics", "{ics}", "--t-end", "0.1", "--output-precision"],
                 "--output-precision needs a value", id="output-precision-no-value"),
])
def test_bad_usage_exit_2(refsph, tmp_path, args, words):
    ics = write_ics(tmp_path / "ics.hdf5")
    afile = tmp_path / "afile"
    afile.write_text("x")
    args = [a.format(ics=ics, file=afile) for a in args]
    proc = run(refsph, *args, cwd=tmp_path)
    assert proc.returncode == 2, (args, proc.returncode, proc.stderr)
    assert words in one_line_error(proc)
    assert not glob.glob(str(tmp_path / "snapshot_*.hdf5"))


# --------------------------------------------------------------------------- time bins


def shock_arrays(n=128):
    """A 1D periodic lattice with a pressure jump (u = 1 | 0.1): bins spread over 3-4 levels."""
    a = ic_arrays(n)
    a["v"][:] = 0.0
    a["u"] = np.where(a["x"][:, 0] < 0.5 * BOX_1D, 1.0, 0.1)
    return a


def read_log(path):
    lines = path.read_text().splitlines()
    assert lines[0] == "# step time dt bin_min bin_max updates wakeups"
    rows = [line.split() for line in lines[1:]]
    assert rows and all(len(r) == 7 for r in rows), lines[:3]
    return [(int(r[0]), float(r[1]), float(r[2]), int(r[3]), int(r[4]), int(r[5]), int(r[6]))
            for r in rows]


def steps_of(proc):
    """The step count of refsph's closing line `refsph: N steps, ...`."""
    line = [x for x in proc.stdout.splitlines() if x.startswith("refsph: ") and " steps," in x]
    assert len(line) == 1, proc.stdout
    return int(line[0].split()[1])


@pytest.mark.parametrize("integrator, threads, mode", [
    ("global", 1, "symmetric"), ("bins", 1, "symmetric"), ("bins", 2, "deterministic"),
    ("global", 2, "deterministic")])
def test_restart_continues_bit_for_bit(refsph, tmp_path, integrator, threads, mode):
    """A run restarted from its middle snapshot ends bit for bit where the first one ends."""
    ics = write_ics(tmp_path / "ics.hdf5", shock_arrays())
    # Output times 0.1/3 and 0.2/3 lie between step ticks: the output drifts there.
    common = ["--t-end", 0.1, "--snapshots", 4, "--threads", threads, "--mode", mode, "--quiet"]
    proc = run(refsph, "--ics", ics, *common, "--out", tmp_path / "a", "--log",
               tmp_path / "a.log", "--set", f"integrator={integrator}")
    assert proc.returncode == 0, proc.stderr
    middle = tmp_path / "a" / "snapshot_0001.hdf5"
    with h5py.File(middle, "r") as f:
        assert f["Header"].attrs["Integrator"] == integrator.encode()
        t_mid = float(f["Header"].attrs["Time"][0])
        tick = int(f["Header"].attrs["IntegerTime"][0])
    if integrator == "global":
        assert t_mid == 0.1 / 3  # the step lands on it
    else:  # the time of its tick trunc((t_o - t_begin) / tau), off the steps (timebins.md §7)
        assert tick == int((0.1 / 3 - 0.0) / (0.1 / 2**57)) and tick % 2**20 != 0
        assert t_mid == pytest.approx(0.1 / 3, rel=1e-15)
    # The same command on the snapshot: the integrator and the time line come from it.
    proc = run(refsph, "--ics", middle, *common, "--out", tmp_path / "b", "--log",
               tmp_path / "b.log")
    assert proc.returncode == 0, proc.stderr
    names, times = snapshot_times(tmp_path / "b")
    _, times_a = snapshot_times(tmp_path / "a")
    assert names == ["snapshot_0001.hdf5", "snapshot_0002.hdf5", "snapshot_0003.hdf5"]
    assert times == times_a[1:]
    for k in (2, 3):
        assert_same_snapshot(tmp_path / "a" / f"snapshot_000{k}.hdf5",
                             tmp_path / "b" / f"snapshot_000{k}.hdf5")
    # The restarted run takes the steps the first one took after the snapshot.
    first, again = read_log(tmp_path / "a.log"), read_log(tmp_path / "b.log")
    after = [r[1:] for r in first if r[1] > t_mid]
    assert after == [r[1:] for r in again]
    if integrator == "bins":
        assert len({r[3] for r in first}) >= 2, "expected more than one active bin level"


def assert_same_snapshot(path_a, path_b):
    """Every dataset and the state's header attributes of two snapshots are bitwise equal."""
    with h5py.File(path_a, "r") as fa, h5py.File(path_b, "r") as fb:
        assert sorted(fa["PartType0"]) == sorted(fb["PartType0"])
        for name in fa["PartType0"]:
            a, b = fa["PartType0"][name][...], fb["PartType0"][name][...]
            assert a.dtype == b.dtype and np.array_equal(a, b), name
        for key in ("Time", "TimeStep", "IntegerTime", "TimeLineBegin", "TimeLineEnd",
                    "Integrator"):
            a, b = np.asarray(fa["Header"].attrs[key]), np.asarray(fb["Header"].attrs[key])
            assert np.array_equal(a, b, equal_nan=a.dtype.kind == "f"), key


def test_restart_keeps_its_integrator(refsph, tmp_path):
    ics = write_ics(tmp_path / "ics.hdf5")
    proc = run(refsph, "--ics", ics, "--t-end", 0.01, "--out", tmp_path / "a", "--quiet",
               "--set", "integrator=global")
    assert proc.returncode == 0, proc.stderr
    snap = tmp_path / "a" / "snapshot_0001.hdf5"
    proc = run(refsph, "--ics", snap, "--t-end", 0.02, "--out", tmp_path / "b",
               "--set", "integrator=bins")
    assert proc.returncode == 2 and "integrator = global" in one_line_error(proc)
    # A time-bin restart continues on its own time line: another end is refused.
    proc = run(refsph, "--ics", ics, "--t-end", 0.01, "--out", tmp_path / "c", "--quiet")
    assert proc.returncode == 0, proc.stderr
    proc = run(refsph, "--ics", tmp_path / "c" / "snapshot_0000.hdf5", "--t-end", 0.02,
               "--out", tmp_path / "d")
    assert proc.returncode == 2 and "time line" in one_line_error(proc)


@pytest.mark.parametrize("integrator", ["bins", "global"])
def test_log_one_line_per_step(refsph, tmp_path, integrator):
    ics = write_ics(tmp_path / "ics.hdf5", shock_arrays())
    log = tmp_path / "steps.log"
    proc = run(refsph, "--ics", ics, "--t-end", 0.05, "--out", tmp_path / "o", "--log", log,
               "--set", f"integrator={integrator}")
    assert proc.returncode == 0, proc.stderr
    rows = read_log(log)
    assert len(rows) == steps_of(proc)
    assert [r[0] for r in rows] == list(range(1, len(rows) + 1))
    times = np.array([r[1] for r in rows])
    assert np.all(np.diff(times) > 0) and times[-1] == 0.05
    np.testing.assert_allclose(np.sum([r[2] for r in rows]), 0.05, rtol=1e-12)
    progress = [x for x in proc.stdout.splitlines() if x.startswith("step ")]
    assert len(progress) == len(rows) and all(" active = " in x for x in progress)
    n = shock_arrays()["x"].shape[0]
    for _, _, dt, bmin, bmax, updates, woken in rows:
        assert dt > 0 and woken >= 0
        if integrator == "global":
            assert (bmin, bmax, updates, woken) == (0, 0, n, 0)
        else:
            assert 1 <= bmin <= bmax <= 56 and 1 <= updates <= n
    if integrator == "bins":
        assert rows[-1][4] == 56 and rows[-1][5] == n, "every particle is active at t_end"
        assert any(r[5] < n for r in rows), "no step had an inactive particle"


# --------------------------------------------------------------------------- output precision


def test_output_precision_float32(refsph, tmp_path):
    """--output-precision float32: SWIFT's storage (Coordinates double, the other floats
    single, each the float64 run's value rounded to nearest); not a restart file."""
    from jaxsph import io

    swiftsimio = pytest.importorskip("swiftsimio")
    ics = write_ics(tmp_path / "ics.hdf5", shock_arrays())
    common = ["--ics", ics, "--t-end", 0.05, "--snapshots", 3, "--quiet"]
    for name, extra in (("d", []), ("f", ["--output-precision", "float32"]),
                        ("e", ["--output-precision=float64"])):
        proc = run(refsph, *common, "--out", tmp_path / name, *extra)
        assert proc.returncode == 0, proc.stderr
    for k in range(3):
        snap = f"snapshot_{k:04d}.hdf5"
        double, single = tmp_path / "d" / snap, tmp_path / "f" / snap
        assert_same_snapshot(double, tmp_path / "e" / snap)  # float64: the default
        with h5py.File(double, "r") as fd, h5py.File(single, "r") as fs:
            assert fd["Header"].attrs["OutputPrecision"] == b"float64"
            assert fs["Header"].attrs["OutputPrecision"] == b"float32"
            assert sorted(fd["Header"].attrs) == sorted(fs["Header"].attrs)
            for key in fd["Header"].attrs:
                if key != "OutputPrecision":
                    a, b = np.asarray(fd["Header"].attrs[key]), np.asarray(fs["Header"].attrs[key])
                    assert a.dtype == b.dtype and np.array_equal(
                        a, b, equal_nan=a.dtype.kind == "f"), key
            assert sorted(fd["PartType0"]) == sorted(fs["PartType0"])
            for name in fd["PartType0"]:
                a, b = fd["PartType0"][name], fs["PartType0"][name]
                if a.dtype.kind != "f" or name == "Coordinates":
                    assert b.dtype == a.dtype and np.array_equal(a[...], b[...]), name
                else:
                    assert a.dtype == np.float64 and b.dtype == np.float32, name
                    np.testing.assert_array_equal(b[...], a[...].astype(np.float32), name)
                assert sorted(a.attrs) == sorted(b.attrs), name
        assert io.is_restart_file(double) and not io.is_restart_file(single)
    last = tmp_path / "f" / "snapshot_0002.hdf5"
    data = swiftsimio.load(str(last))
    assert data.gas.densities.dtype == np.float32 and data.gas.coordinates.dtype == np.float64
    with h5py.File(last, "r") as f:
        np.testing.assert_array_equal(np.asarray(data.gas.densities.value),
                                      f["PartType0/Densities"][...])
    # As --ics: ordinary initial conditions (initialised, its own time line), no restart.
    middle = tmp_path / "f" / "snapshot_0001.hdf5"
    proc = run(refsph, "--ics", middle, "--t-end", 0.06, "--out", tmp_path / "g")
    assert proc.returncode == 0, proc.stderr
    assert "initialised" in proc.stdout and "restarted" not in proc.stdout
    _, times = snapshot_times(tmp_path / "g")
    assert times == [0.025, 0.06]
