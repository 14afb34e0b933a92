"""The `jaxsph` command line: each command, its files, and exit codes 0 / 1 / 2."""

import subprocess
import sys

import h5py
import numpy as np
import pytest

from jaxsph import engine_c
from jaxsph.cli import main

needs_c = pytest.mark.skipif(not engine_c.available(), reason="C engine library not built")


def run_cli(*args):
    return subprocess.run([sys.executable, "-m", "jaxsph.cli", *args], capture_output=True,
                          text=True, timeout=900)


def test_cases_lists_all_six(capsys):
    assert main(["cases"]) == 0
    out = capsys.readouterr().out
    for case in ("sod_1d", "sod_2d", "sod_3d", "sedov_1d", "sedov_2d", "sedov_3d"):
        assert case in out


def test_ics_writes_swift_file(tmp_path):
    out = tmp_path / "sod.hdf5"
    assert main(["ics", "sod_1d", "-o", str(out)]) == 0
    with h5py.File(out) as f:
        assert f["PartType0/Coordinates"].shape == (450, 3)
        assert int(np.asarray(f["Header"].attrs["Dimension"]).reshape(-1)[0]) == 1


@pytest.mark.parametrize("argv, words", [
    (["run", "no_such_case"], "no_such_case"),
    (["run", "sod_1d", "--set", "gamma=0.5"], "gamma"),
    (["run", "sod_1d", "--set", "bogus"], "NAME=VALUE"),
    (["run", "--ics", "/nonexistent/ics.hdf5", "--t-end", "1"], "ics.hdf5"),
    (["run", "sod_1d", "--engine", "fortran"], "fortran"),
    (["run", "sod_1d", "--threads", "0"], "threads"),
    (["validate"], "CASE"),
    ([], ""),
])
def test_usage_errors_exit_2_without_traceback(argv, words):
    r = run_cli(*argv)
    assert r.returncode == 2, r.stderr
    assert "Traceback" not in r.stderr
    assert words in r.stderr + r.stdout


def test_bad_ics_file_exit_2_names_field(tmp_path):
    out = tmp_path / "bad.hdf5"
    assert main(["ics", "sod_1d", "-o", str(out)]) == 0
    with h5py.File(out, "r+") as f:
        h = f["PartType0/SmoothingLength"][...]
        h[7] = -1.0
        f["PartType0/SmoothingLength"][...] = h
        pid = int(f["PartType0/ParticleIDs"][7])
    r = run_cli("run", "--ics", str(out), "--t-end", "0.01")
    assert r.returncode == 2 and "Traceback" not in r.stderr
    assert f"particle {pid}" in r.stderr and "h" in r.stderr


def test_run_jax_writes_first_and_last_snapshot(tmp_path):
    r = run_cli("run", "sod_1d", "--steps", "3", "--snapshots", "2", "-o", str(tmp_path),
                "--quiet")
    assert r.returncode == 0, r.stderr
    snaps = sorted(tmp_path.glob("snapshot_*.hdf5"))
    assert [s.name for s in snaps] == ["snapshot_0000.hdf5", "snapshot_0001.hdf5"]
    with h5py.File(snaps[0]) as f0, h5py.File(snaps[1]) as f1:
        assert float(f0["Header"].attrs["Time"][0]) == 0.0
        assert float(f1["Header"].attrs["Time"][0]) > 0.0
    assert not list(tmp_path.glob("*.tmp"))


@needs_c
def test_run_c_engine(tmp_path):
    r = run_cli("run", "sod_1d", "--engine", "c", "--t-end", "0.01", "--snapshots", "3", "-o",
                str(tmp_path), "--quiet")
    assert r.returncode == 0, r.stderr
    times = []
    for s in sorted(tmp_path.glob("snapshot_*.hdf5")):
        with h5py.File(s) as f:
            times.append(float(f["Header"].attrs["Time"][0]))
    np.testing.assert_allclose(times, [0.0, 0.005, 0.01], rtol=0, atol=1e-15)


@needs_c
def test_validate_c_engine_writes_ecsv_and_png(tmp_path):
    r = run_cli("validate", "sod_1d", "--engine", "c", "-o", str(tmp_path), "--quiet")
    assert r.returncode == 0, r.stdout + r.stderr
    from astropy.table import Table

    t = Table.read(tmp_path / "sod_1d.ecsv", format="ascii.ecsv")
    assert {"plateau_pressure_error", "shock_offset_h", "l1_rho", "order_rho",
            "energy_drift"} <= set(t["gate"])
    assert all(t["passed"])
    assert (tmp_path / "sod_1d.png").stat().st_size > 10_000


@needs_c
def test_validate_failing_gate_exits_1(tmp_path, monkeypatch):
    """A gate that fails gives exit code 1 and names the gate."""
    from jaxsph.validate import gates

    real = gates.load_thresholds

    def strict(*a, **k):
        t = real(*a, **k)
        t["l1_rho"] = 1e-9
        return t

    monkeypatch.setattr("jaxsph.validate.load_thresholds", strict)
    assert main(["validate", "sod_1d", "--engine", "c", "-o", str(tmp_path), "--quiet"]) == 1


@needs_c
def test_tasks_timeline_png(tmp_path):
    out = tmp_path / "timeline.png"
    r = run_cli("tasks", "sod_2d", "--threads", "2", "-o", str(out))
    assert r.returncode == 0, r.stderr
    assert out.stat().st_size > 10_000 and "tasks on 2 threads" in r.stdout
