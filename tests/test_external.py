"""External engines under the suite's checks: ``crosscheck --engine-cmd``, ``validate
--snapshot``, the precision model and the reader of other codes' snapshots.

The external engines are `refsph` (a correct code: it reads SWIFT ICs and writes SWIFT
snapshots), at full and at reduced (float32) output precision and with SWIFT's h
tolerance 1e-4, and ``tests/engines/wrong_engine.py`` (the oracle with one planted bug:
a kernel normalisation 1 % off in the density loop, or no viscosity in the force loop),
which the checks must catch and name. Bad engines (a failing command, a time-out, no
snapshot, wrong ids, box or dimension, NaNs) must give exit 2 with a message that names
what is wrong, and the engine's stderr.
"""

import json
import shlex
import sys
from pathlib import Path

import h5py
import numpy as np
import pytest
from conftest import find_refsph

from jaxsph.cli import main
from jaxsph.external.precision import EPS, PrecisionModel

pytestmark = pytest.mark.xdist_group("external")   # one worker: the oracle compiles once

HERE = Path(__file__).resolve().parent
WRONG = f"{shlex.quote(sys.executable)} {HERE / 'engines' / 'wrong_engine.py'}"
#: The one step of the tests (sod_1d's smallest CFL step is 4.1e-4).
DT = 2.0e-4


@pytest.fixture(scope="module")
def refsph():
    exe = find_refsph()
    if exe is None:
        pytest.skip("refsph was not built (no HDF5 C library)")
    return exe


def refsph_cmd(exe, precision="float64", h_tol=None, extra=""):
    h = f" --set h_tolerance={h_tol!r}" if h_tol is not None else ""
    return (f"{exe} --ics {{ics}} --t-end {{t_end}} --out {{out}} --quiet "
            f"--output-precision {precision}{h} {extra}")


def one_step(capsys, cmd, *extra, case="sod_1d"):
    """Run ``crosscheck CASE --engine-cmd CMD`` one step; return (exit code, report, text)."""
    report = Path(capsys_tmp(capsys)) / "report.json"
    code = main(["crosscheck", case, "--engine-cmd", cmd, "--dt", repr(DT), "--quiet",
                 "--report", str(report), *extra])
    out = capsys.readouterr()
    data = json.loads(report.read_text()) if report.exists() else None
    return code, data, out.out + out.err


_TMP = {}


def capsys_tmp(capsys):
    import tempfile

    return _TMP.setdefault("dir", tempfile.mkdtemp(prefix="jaxsph-test-external-"))


def rows(data, check="one_step"):
    return {r["field"]: r for r in data["rows"] if r["check"] == check}


# ----------------------------------------------------------------------------- one step

def test_one_step_refsph_float64_agrees_to_round_off(capsys, refsph):
    code, data, text = one_step(capsys, refsph_cmd(refsph, extra="--set dt_max={dt}"),
                                "--precision", "float64", "--h-tolerance", "1e-12")
    assert code == 0, text
    assert data["passed"] and data["dt"] == DT
    worst = max(r["value"] for r in data["rows"])
    assert worst <= 1e-12, text          # the lockstep's agreement, through files
    assert {"x", "h", "rho", "a_hydro", "u_dt", "v", "u", "pressure"} <= set(rows(data))
    assert {"density loop", "h solve", "force loop"} <= {r["check"] for r in data["rows"]}


def test_one_step_refsph_float32_h_tolerance_passes_its_model_only(capsys, refsph):
    cmd = refsph_cmd(refsph, "float32", 1e-4, "--set dt_max={dt}")
    code, data, text = one_step(capsys, cmd)                 # float32, h tolerance 1e-4
    assert code == 0, text
    h = rows(data)["h"]
    assert 1e-6 < h["value"] < 1e-4 < h["tolerance"]         # the loose h solve shows
    # The same run judged as a double-precision code with a tight h solve fails: the
    # tolerances come from the model, not from slack.
    code, data, text = one_step(capsys, cmd, "--precision", "float64", "--h-tolerance",
                                "1e-12")
    assert code == 1 and not data["passed"]
    assert data["rows"][0]["field"] == "x" and data["rows"][0]["passed"] is False or \
        any(not r["passed"] for r in data["rows"])


def test_one_step_wrong_kernel_norm_is_named_and_localised(capsys):
    code, data, text = one_step(capsys, f"{WRONG} --bug kernel-norm --ics {{ics}} --t-end "
                                        "{t_end} --dt-max {dt} --out {out}")
    assert code == 1, text
    first = next(r for r in data["rows"] if not r["passed"])
    assert (first["check"], first["field"]) == ("one_step", "rho")      # not x: drift is fine
    assert rows(data)["x"]["passed"] and rows(data)["h"]["passed"]
    loops = rows(data, "density loop")["rho"]
    assert not loops["passed"] and loops["value"] == pytest.approx(0.01 / 1.01, rel=1e-3)
    assert rows(data, "h solve")["h"]["passed"]
    assert "differs first" in text and "localised to the density loop" in text
    assert f"particle {first['particle_id']}" in text


def test_one_step_missing_viscosity_is_localised_to_the_force_loop(capsys):
    code, data, text = one_step(capsys, f"{WRONG} --bug no-viscosity --ics {{ics}} --t-end "
                                        "{t_end} --dt-max {dt} --out {out}")
    assert code == 1, text
    assert rows(data, "density loop")["rho"]["passed"]
    assert not rows(data, "force loop")["a_hydro"]["passed"]
    first = next(r for r in data["rows"] if not r["passed"])
    assert first["phase"] in ("force", "kick")
    assert "localised to the force loop" in text


# ----------------------------------------------------------------------------- free run

def test_free_run_refsph_float32_passes_and_writes_snapshot_that_validates(capsys, refsph,
                                                                           tmp_path):
    work = tmp_path / "work"
    code = main(["crosscheck", "sod_1d", "--free", "--quiet", "--workdir", str(work),
                 "--engine-cmd", refsph_cmd(refsph, "float32", 1e-4)])
    text = capsys.readouterr().out
    assert code == 0, text
    assert "free          end      rho" in text and "gate l1_rho" in text
    snap = sorted((work / "out").glob("snapshot_*.hdf5"))[-1]
    with h5py.File(snap) as f:
        assert f["PartType0/Densities"].dtype == np.float32
    # validate --snapshot recognises the case from the file and passes it.
    code = main(["validate", "--snapshot", str(snap), "-o", str(tmp_path / "val")])
    text = capsys.readouterr().out
    assert code == 0, text
    assert "sod_1d (external (refsph, float32)" in text
    assert (tmp_path / "val" / "sod_1d.ecsv").is_file()
    assert (tmp_path / "val" / "sod_1d.png").is_file()


def test_free_run_without_viscosity_fails(capsys):
    code = main(["crosscheck", "sod_1d", "--free", "--quiet", "--engine-cmd",
                 f"{WRONG} --bug no-viscosity --ics {{ics}} --t-end {{t_end}} --out {{out}}"])
    text = capsys.readouterr().out
    assert code == 1, text
    assert "FAILED: the end state differs from the oracle's run" in text


# ----------------------------------------------------------------------------- bad input

@pytest.fixture(scope="module")
def good_step(refsph, tmp_path_factory):
    """A correct one-step snapshot of sod_1d (dt = DT), to be mangled."""
    import subprocess

    from jaxsph import cases, io

    d = tmp_path_factory.mktemp("good")
    state, params, info = cases.build_ics("sod_1d")
    io.write_ics(d / "ics.hdf5", state, box=params.box, dim=1)
    subprocess.run([refsph, "--ics", str(d / "ics.hdf5"), "--t-end", repr(DT), "--set",
                    f"dt_max={DT!r}", "--out", str(d / "out"), "--quiet"], check=True)
    return d / "out" / "snapshot_0001.hdf5"


def _copy_engine(src):
    return f"cp {shlex.quote(str(src))} {{out}}/snapshot_0001.hdf5 # {{ics}}"


def _mangled(src, tmp_path, how):
    import shutil

    dst = tmp_path / "mangled.hdf5"
    shutil.copy(src, dst)
    with h5py.File(dst, "r+") as f:
        how(f)
    return dst


def _drop_last_particle(f):
    for name in list(f["PartType0"]):
        data = f[f"PartType0/{name}"][()][:-1]
        del f[f"PartType0/{name}"]
        f[f"PartType0/{name}"] = data
    for attr in ("NumPart_Total", "NumPart_ThisFile"):
        counts = np.array(f["Header"].attrs[attr])
        counts[0] -= 1
        f["Header"].attrs[attr] = counts


@pytest.mark.parametrize("how, words", [
    (_drop_last_particle, ["has 449 particles", "450"]),
    (lambda f: f["PartType0/Densities"].__setitem__(7, np.nan),
     ["Densities", "rho of particle 7", "finite"]),
    (lambda f: f["PartType0/ParticleIDs"].__setitem__(3, 10**6),
     ["particle 3", "missing", "ParticleIDs"]),
    (lambda f: f["Header"].attrs.__setitem__("BoxSize", np.array([3.0, 1.0, 1.0])),
     ["BoxSize"]),
    (lambda f: f["Header"].attrs.__setitem__("Dimension", np.array([2])), ["2D", "1D"]),
    (lambda f: f["Header"].attrs.__setitem__("Time", np.array([0.5])),
     ["no snapshot at t = 0.0002", "0.5"]),
    (lambda f: f["PartType0"].__delitem__("Coordinates"), ["Coordinates", "missing"]),
])
def test_bad_engine_output_is_exit_2_naming_it(capsys, good_step, tmp_path, how, words):
    bad = _mangled(good_step, tmp_path, how)
    code = main(["crosscheck", "sod_1d", "--quiet", "--dt", repr(DT), "--engine-cmd",
                 _copy_engine(bad)])
    err = capsys.readouterr().err
    assert code == 2, err
    assert err.count("\n") <= 2 and "Traceback" not in err
    for w in words:
        assert w in err, err


@pytest.mark.parametrize("cmd, words", [
    ("echo boom-on-stderr >&2; exit 3 # {ics} {out}", ["exited with status 3",
                                                        "| boom-on-stderr"]),
    ("no-such-program-xyz {ics} {out}", ["status 127"]),
    ("true {ics} {out}", ["wrote no snapshot"]),
    ("sleep 30 # {ics} {out}", ["timed out after 1 s"]),
    ("run {ics} {out} {bogus}", ["unknown placeholder", "{bogus}"]),
    ("run {out}", ["{ics} or {params}"]),
])
def test_failing_engine_is_exit_2_with_its_stderr(capsys, cmd, words):
    code = main(["crosscheck", "sod_1d", "--quiet", "--dt", repr(DT), "--timeout", "1",
                 "--engine-cmd", cmd])
    err = capsys.readouterr().err
    assert code == 2, err
    assert "Traceback" not in err
    for w in words:
        assert w in err, err


@pytest.mark.parametrize("argv, words", [
    (["crosscheck", "sod_1d", "--precision", "float32"], ["--precision needs --engine-cmd"]),
    (["crosscheck", "sod_1d", "--engine-cmd", "x {ics} {out}", "--steps", "3"], ["--steps"]),
    (["crosscheck", "sod_1d", "--engine-cmd", "x {ics} {out}", "--free", "--dt", "1e-4"],
     ["--dt"]),
    (["crosscheck", "sod_1d", "--engine-cmd", "x {ics} {out}", "--dt",
      "0.00023449999999999998"], ["not one step", "bin 55", "power of two"]),
    (["crosscheck", "sod_1d", "--engine-cmd", "x {ics} {out}", "--dt", "0.01"],
     ["larger than the CFL step of particle"]),
    (["validate", "--snapshot", "/nonexistent.hdf5"], ["no such file"]),
    (["validate", "sod_1d", "--case", "sod_2d"], ["--case"]),
])
def test_usage_errors(capsys, argv, words):
    assert main(argv) == 2
    err = capsys.readouterr().err
    for w in words:
        assert w in err, err


# ----------------------------------------------------------------------------- validate

def test_validate_snapshot_names_missing_fields(capsys, good_step, tmp_path):
    def strip(f):
        for name in ("Densities", "Pressures", "Entropies"):
            del f[f"PartType0/{name}"]

    assert main(["validate", "--snapshot", str(_mangled(good_step, tmp_path, strip))]) == 2
    err = capsys.readouterr().err
    assert "lacks rho (/PartType0/Densities)" in err and "Traceback" not in err


def test_validate_snapshot_refuses_wrong_case_and_time(capsys, good_step):
    assert main(["validate", "--snapshot", str(good_step), "--case", "sod_2d"]) == 2
    assert "is not the case sod_2d: it is 1D, sod_2d is 2D" in capsys.readouterr().err
    assert main(["validate", "--snapshot", str(good_step)]) == 2     # t = DT, not t_end
    assert "gates of sod_1d are for its end time t = 0.2" in capsys.readouterr().err


def test_read_external_converts_units_and_float32(good_step, tmp_path):
    """A file in km and float32 reads back in cm, rounded as float32."""
    from jaxsph.hdf5.external import read_external

    ref = read_external(good_step)
    km = 1e5

    def to_km(f):
        f["Units"].attrs["Unit length in cgs (U_L)"] = np.array([km])
        f["Header"].attrs["BoxSize"] = np.asarray(f["Header"].attrs["BoxSize"]) / km
        for name, power in (("Coordinates", 1), ("Densities", -3), ("SmoothingLengths", 1)):
            data = f[f"PartType0/{name}"][()] / km ** power
            del f[f"PartType0/{name}"]
            f[f"PartType0/{name}"] = data.astype(np.float32 if name != "Coordinates"
                                                 else np.float64)

    snap = read_external(_mangled(good_step, tmp_path, to_km), units=ref.units)
    assert snap.precision == "float32"
    np.testing.assert_allclose(snap.fields["x"], ref.fields["x"], rtol=1e-15)
    np.testing.assert_allclose(snap.fields["rho"], ref.fields["rho"], rtol=EPS["float32"])
    np.testing.assert_allclose(snap.box, ref.box, rtol=1e-15)


def test_precision_model_formula():
    from jaxsph.external.precision import load_table

    t = load_table()["one_step"]
    m32, m64 = PrecisionModel("float32", 1e-4), PrecisionModel("float64", 0.0)
    a = max(t["eps"]["rho"], t["eps_floor"])
    want = t["margin"] * (a * 2.0 ** -24 + t["h_tolerance"]["rho"] * 1e-4)
    assert m32.tolerance("one_step", "rho") == pytest.approx(want, rel=1e-15)
    assert m64.h_tol == 1e-12                     # never below the oracle's own h tolerance
    assert m64.tolerance("one_step", "rho") < 1e-9 < m32.tolerance("one_step", "rho")
    with pytest.raises(ValueError, match="precision"):
        PrecisionModel("float16")


def test_one_step_through_a_swift_parameter_file(capsys, refsph, monkeypatch, tmp_path):
    """{params}: a SWIFT-like engine reads the suite's parameter file (ICs, time line,
    dt_min = dt_max = dt, h tolerance, snapshots into {out}) and passes."""
    monkeypatch.setenv("JAXSPH_REFSPH_BIN", refsph)
    swift = f"{shlex.quote(sys.executable)} {HERE / 'engines' / 'swift_like.py'}"
    code = main(["crosscheck", "sod_1d", "--quiet", "--workdir", str(tmp_path),
                 "--report", str(tmp_path / "r.json"),
                 "--engine-cmd", f"cd {{out}} && {swift} {{params}}"])
    text = capsys.readouterr().out
    assert code == 0, text
    yml = (tmp_path / "params.yml").read_text()
    assert "h_tolerance:          0.0001" in yml           # --h-tolerance's default
    dt = json.loads((tmp_path / "r.json").read_text())["dt"]
    assert dt == 2.0 ** round(np.log2(dt))                  # a step SWIFT takes exactly
    assert f"dt_max:     {dt!r}" in yml and f"time_end:   {dt!r}" in yml


def test_one_step_from_an_ic_file(capsys, refsph, tmp_path):
    """--ics FILE: the engine reads the user's file itself; no case, so --free needs --t-end."""
    ics = tmp_path / "mine.hdf5"
    assert main(["ics", "sod_1d", "-o", str(ics)]) == 0
    capsys.readouterr()
    cmd = refsph_cmd(refsph, "float32", 1e-4, "--set dt_max={dt}")
    assert main(["crosscheck", "--ics", str(ics), "--quiet", "--dt", repr(DT),
                 "--engine-cmd", cmd]) == 0
    out = capsys.readouterr().out
    assert str(ics) in out and "PASSED" in out
    assert main(["crosscheck", "--ics", str(ics), "--free", "--quiet", "--engine-cmd",
                 cmd]) == 2
    assert "needs --t-end" in capsys.readouterr().err


@pytest.mark.parametrize("size", ["ci", "full"])
@pytest.mark.parametrize("case", ["sod_1d", "sod_2d", "sod_3d", "sedov_1d", "sedov_2d",
                                  "sedov_3d"])
def test_external_gates_follow_their_calibration(case, size):
    """Each external gate holds the worst correct run within the stated margin (x 1.25,
    rounded up to two digits: at most x 1.375; never tighter than the global step's own
    gate), and every run of the spread passes the gates that cases.md fixes."""
    from jaxsph.validate.gates import _load_table, load_thresholds
    from jaxsph.validate.snapshot import external_thresholds

    entry = _load_table()[case]
    key = "measured_external" if size == "ci" else "measured_full_external"
    if key not in entry:
        assert size == "full", f"{case} has no [{case}.measured_external]"
        return                         # the CI-size calibration applies (the docs say so)
    measured = entry[key]
    ext = external_thresholds(case, size)
    base = load_thresholds(case, engine="jax", size=size, integrator="global")
    own = entry["external" if size == "ci" else "full_external"]
    for gate, worst in measured.items():
        if gate == "mass_change":
            continue
        if gate == "peak_rho_min":
            assert min(base[gate], worst / 1.375) <= ext[gate] <= worst, gate
        elif gate in own:
            assert worst <= ext[gate] <= max(base[gate], worst * 1.375), gate
        else:                          # a gate of cases.md: as in the base table
            assert ext[gate] == base[gate] and worst <= ext[gate], gate
