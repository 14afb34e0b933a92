"""SWIFT parameter files (`jaxsph.swift_params`, ``jaxsph params --format swift``).

The YAML written is read back with a small reader of the subset it uses (sections of
``name: scalar``, comments on their own lines), and with PyYAML where it is installed;
the values must be the case's (end time, eta, CFL, alpha, units, periodic box) under
SWIFT's parameter names, and what SWIFT cannot run must be refused in one line.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from jaxsph import cases, cli, swift_params
from jaxsph import units as units_mod


def read_swift_yaml(text: str) -> dict:
    """Parse the YAML subset SWIFT's parser reads: ``Section:`` then ``  name: value``."""
    out: dict = {}
    section = None
    for raw in text.splitlines():
        assert len(raw) <= swift_params.MAX_LINE, raw
        line = raw.split("#", 1)[0].rstrip()
        if not line.strip():
            continue
        indented = line.startswith("  ")
        key, sep, value = line.strip().partition(":")
        assert sep, f"not a YAML mapping line: {raw!r}"
        if not indented:
            assert value.strip() == "", raw
            section = key
            assert section not in out, f"duplicate section {section}"
            out[section] = {}
            continue
        assert section is not None, raw
        assert key not in out[section], f"duplicate {section}:{key}"
        value = value.strip()
        for cast in (int, float):
            try:
                out[section][key] = cast(value)
                break
            except ValueError:
                continue
        else:
            out[section][key] = value
    return out


def _case(name="sod_3d", size="ci", **kw):
    _, params, info = cases.build_ics(name, size=size, **kw)
    return params, info


def test_case_values_under_swift_names(tmp_path):
    params, info = _case("sod_3d")
    path, mapping = swift_params.write_case_yaml(tmp_path / "sod.yml", params, info,
                                                 ics="sod.hdf5", snapshot_basename="sod")
    text = path.read_text()
    got = read_swift_yaml(text)
    assert list(got) == list(swift_params.SECTIONS)
    assert got == mapping or all(got[s] == pytest.approx(mapping[s]) for s in mapping
                                 if all(isinstance(v, float) for v in mapping[s].values()))
    ti, sph, ics = got["TimeIntegration"], got["SPH"], got["InitialConditions"]
    assert ti["time_begin"] == 0.0 and ti["time_end"] == info.t_end == 0.2
    assert ti["dt_max"] == 0.2            # jaxsph dt_max = inf: the whole run
    assert 0 < ti["dt_min"] <= 0.2 / 2 ** 40
    assert sph["resolution_eta"] == params.eta == 1.2348
    assert sph["CFL_condition"] == params.cfl == 0.1
    assert sph["viscosity_alpha"] == params.alpha == 0.8
    assert sph["h_tolerance"] == params.h_tolerance
    assert sph["max_volume_change"] == 1.4 and sph["max_ghost_iterations"] == 50
    assert "h_max" not in sph              # inf: SWIFT's default FLT_MAX
    assert ics == {"file_name": "sod.hdf5", "periodic": 1}
    assert got["Snapshots"]["basename"] == "sod" and "subdir" not in got["Snapshots"]
    assert got["Snapshots"]["time_first"] == 0.0
    assert got["Snapshots"]["delta_time"] > ti["time_end"]   # only _0000 and the final one
    assert got["InternalUnitSystem"] == {"UnitMass_in_cgs": 1.0, "UnitLength_in_cgs": 1.0,
                                         "UnitVelocity_in_cgs": 1.0,
                                         "UnitCurrent_in_cgs": 1.0, "UnitTemp_in_cgs": 1.0}
    # What SWIFT fixes at configure time, and the run flags, are said in the file.
    assert "--with-hydro=minimal" in text and "--with-kernel=cubic-spline" in text
    assert "--with-hydro-dimension=3" in text and "--with-adiabatic-index=5/3" in text
    assert "swift --hydro --limiter --drift-all --threads 2 sod.yml" in text
    assert "SWIFT's default is 0.0001" in text
    yaml = pytest.importorskip("yaml")
    assert yaml.safe_load(text) == got


def test_units_dimension_and_overrides():
    params, info = _case("sedov_3d", units="ism")
    m = swift_params.swift_parameters(params, info)
    system = units_mod.ism()
    u = m["InternalUnitSystem"]
    assert u["UnitMass_in_cgs"] == system.mass and u["UnitLength_in_cgs"] == system.length
    assert u["UnitVelocity_in_cgs"] == pytest.approx(system.length / system.time, rel=1e-15)
    assert m["TimeIntegration"]["time_end"] == pytest.approx(info.t_end)   # 1e4 yr = 10 kyr
    params, info = _case("sod_1d", h_tolerance=1e-4, limiter=0, dt_max=1e-2, h_max=0.5)
    m = swift_params.swift_parameters(params, info, output_dir="out/run", snapshots=5)
    assert m["SPH"]["h_tolerance"] == 1e-4 and m["SPH"]["h_max"] == 0.5
    assert m["TimeIntegration"]["dt_max"] == 1e-2
    assert m["Snapshots"]["subdir"] == "out/run"
    assert 0.05 < m["Snapshots"]["delta_time"] < 0.05 * (1 + 1e-8)   # 4 intervals of 0.2
    b = swift_params.swift_build(params)
    assert "--with-hydro-dimension=1" in b["configure"] and "--limiter" not in b["flags"]
    params, _ = _case("sedov_2d", kernel="wendland_c2")
    assert "--with-kernel=wendland-C2" in swift_params.swift_build(params)["configure"]


def test_fixed_step_for_one_step_checks():
    params, info = _case("sod_1d", integrator="global")
    dt = swift_params.swift_fixed_step(3e-4)
    assert dt == 2.0 ** -12 and swift_params.check_fixed_step(0.0, dt, dt) == 1
    m = swift_params.swift_parameters(params, info, t_end=dt, dt_min=dt, dt_max=dt,
                                      ics="/tmp/x/ics.hdf5", output_dir="/tmp/x/out")
    ti = m["TimeIntegration"]
    assert ti == {"time_begin": 0.0, "time_end": dt, "dt_min": dt, "dt_max": dt}
    assert swift_params.check_fixed_step(0.0, 0.2, 0.2 / 8) == 8
    with pytest.raises(ValueError, match="rounded down; use dt = 0.05"):
        swift_params.check_fixed_step(0.0, 0.2, 0.2 / 3)
    with pytest.raises(ValueError, match="float32"):
        swift_params.check_fixed_step(0.0, 1e-4, 1e-4)       # float32(1e-4) < 1e-4
    with pytest.raises(ValueError, match="no global time step"):
        swift_params.swift_parameters(params, info)          # global without a fixed step


@pytest.mark.parametrize("over, words", [
    ({"gamma": 1.4001}, "adiabatic index"),
    ({"h_min": 1e-3}, "no absolute minimal smoothing"),
    ({"max_h_iterations": 8}, "max_ghost_iterations > 10"),
])
def test_what_swift_cannot_run_is_refused(over, words):
    params, info = _case("sod_1d", **over)
    with pytest.raises(ValueError, match=words):
        swift_params.swift_parameters(params, info)


def test_emitter_refuses_what_swift_cannot_read(tmp_path):
    params, info = _case("sod_1d")
    with pytest.raises(ValueError, match="without spaces"):
        swift_params.swift_parameters(params, info, ics="my ics.hdf5")
    with pytest.raises(ValueError, match="finite"):
        swift_params.swift_yaml_text({"SPH": {"h_max": math.inf}})
    assert swift_params.swift_yaml_text({"A": {"b": np.int64(3), "c": True}}) == \
        "\nA:\n  b: 3\n  c: 1\n"
    target = tmp_path / "p.yml"
    target.write_text("old\n")
    with pytest.raises(ValueError):
        swift_params.write_swift_yaml(target, {"A": {"x": math.nan}})
    assert target.read_text() == "old\n"          # atomic: the old file is left
    assert [p.name for p in tmp_path.iterdir()] == ["p.yml"]


def test_command_writes_the_file(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    rc = cli.main(["params", "sedov_1d", "--format", "swift", "-o", "sedov.yml",
                   "--set", "h_tolerance=1e-4", "--snapshots", "3"])
    assert rc == 0
    out = capsys.readouterr()
    assert "wrote sedov.yml" in out.out and "swift --hydro --limiter --drift-all" in out.out
    assert out.err == ""
    got = read_swift_yaml((tmp_path / "sedov.yml").read_text())
    assert got["InitialConditions"]["file_name"] == "sedov.hdf5"
    assert got["Snapshots"]["basename"] == "sedov"
    assert got["TimeIntegration"]["time_end"] == 0.05
    assert got["SPH"]["h_tolerance"] == 1e-4
    assert cli.main(["params", "sedov_1d", "--format", "swift"]) == 0
    assert (tmp_path / "sedov_1d_ci.yml").exists()
    text = (tmp_path / "sedov_1d_ci.yml").read_text()
    assert "file_name: sedov_1d_ci.hdf5" in text


@pytest.mark.parametrize("argv", [
    ["params", "nope", "--format", "swift"],
    ["params", "sod_1d", "--format", "swift", "--set", "integrator=global"],
    ["params", "sod_1d", "--format", "swift", "--set", "eta=-1"],
    ["params", "sod_1d", "--format", "swift", "--snapshots", "1"],
    ["params", "sod_1d", "--format", "swift", "-o", "no/such/dir/p.yml"],
])
def test_bad_input_exits_2_with_one_line(argv, tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert cli.main(argv) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and err.startswith("jaxsph: error:"), err
    assert list(tmp_path.iterdir()) == []
