"""SWIFT-format HDF5 I/O: round trips, SWIFT and swiftsimio compatibility, bad files."""

import jax

jax.config.update("jax_enable_x64", True)

import os  # noqa: E402
import subprocess  # noqa: E402

import h5py  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402
from conftest import distinct_state, find_refsph  # noqa: E402

from jaxsph import cases, io, units  # noqa: E402
from jaxsph.hdf5 import writers  # noqa: E402
from jaxsph.hdf5.layout import CONVERSION_ATTR  # noqa: E402
from jaxsph.oracle.state import PARTICLE_FIELDS  # noqa: E402

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
#: swiftsimio rounds each unit to 5 significant figures (metadata/unit/unit_types.py).
RTOL_SWIFTSIMIO_UNITS = 1e-5


def assert_fields_equal(a, b, names):
    for name in names:
        aa, bb = np.asarray(getattr(a, name)), np.asarray(getattr(b, name))
        assert aa.dtype == bb.dtype, name
        np.testing.assert_array_equal(aa, bb, err_msg=name)


# --------------------------------------------------------------------------- table


def test_table_covers_every_particle_field_once():
    fields = [r.field for r in io.HDF5_FIELDS]
    assert len(fields) == len(set(fields))
    assert set(fields) == set(PARTICLE_FIELDS) | {"entropy", "v_snapshot"}
    datasets = [r.dataset for r in io.HDF5_FIELDS]
    assert len(datasets) == len(set(datasets))
    ic = {r.field: r.ic_dataset for r in io.HDF5_FIELDS if r.ic_dataset}
    assert ic == {"x": "Coordinates", "v": "Velocities", "m": "Masses", "h": "SmoothingLength",
                  "u": "InternalEnergy", "id": "ParticleIDs"}


def test_table_formats_md_names():
    names = {r.field: r.dataset for r in io.HDF5_FIELDS}
    assert names["h"] == "SmoothingLengths" and names["u"] == "InternalEnergies"
    assert names["rho"] == "Densities" and names["pressure"] == "Pressures"
    assert names["entropy"] == "Entropies" and names["a_hydro"] == "Accelerations"
    assert names["u_dt"] == "InternalEnergyRates" and names["h_dt"] == "SmoothingLengthRates"
    assert names["v_sig"] == "SignalVelocities"
    # The restart datasets (formats.md §2): v is the predicted velocity; Velocities holds
    # the velocity at the snapshot time (timebins.md §7 with bins).
    assert names["v"] == "PredictedVelocities" and names["v_snapshot"] == "Velocities"
    assert names["v_full"] == "FullVelocities" and names["u_full"] == "FullInternalEnergies"
    assert names["time_bin"] == "TimeBins"
    dtypes = {r.field: r.dtype for r in io.HDF5_FIELDS}
    assert dtypes["time_bin"] == "i1" and dtypes["id"] == "u8"
    assert {d for f, d in dtypes.items() if f not in ("time_bin", "id")} == {"f8"}


def test_entropy_exponents_follow_gamma():
    row = next(r for r in io.HDF5_FIELDS if r.field == "entropy")
    assert row.unit_exponents(5 / 3) == pytest.approx((-2 / 3, 4.0, -2.0, 0.0, 0.0))
    assert row.unit_exponents(1.4) == pytest.approx((-0.4, 3.2, -2.0, 0.0, 0.0))


def test_table_matches_c_engine():
    exe = find_refsph()
    if exe is None:
        pytest.skip("refsph not built: set JAXSPH_REFSPH_BIN or install the package "
                    "with HDF5 to compare the C engine's HDF5 table")
    proc = subprocess.run([exe, "--list-fields"], capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0, f"{exe} --list-fields failed: {proc.stderr.strip()}"
    c_rows = {}
    for line in proc.stdout.splitlines():
        parts = line.split()
        if not parts or parts[0].startswith("#"):
            continue
        assert len(parts) == 7, f"bad line from refsph --list-fields: {line!r}"
        c_rows[parts[1]] = (parts[0], tuple(float(p) for p in parts[2:]))
    py_rows = {r.dataset: (r.field, r.unit_exponents(5 / 3)) for r in io.HDF5_FIELDS}
    assert sorted(c_rows) == sorted(py_rows), "datasets differ between C and Python tables"
    for ds, (field, exps) in py_rows.items():
        assert c_rows[ds][0] == field, f"{ds}: field {c_rows[ds][0]!r} in C, {field!r} in Python"
        np.testing.assert_allclose(c_rows[ds][1], exps, atol=1e-6, err_msg=ds)


@pytest.mark.parametrize("integrator", ["bins", "global"])
def test_refsph_snapshot_reads_as_restart_state(tmp_path, integrator):
    """A refsph snapshot off the step ticks reads back as the whole state, and the two
    languages' Velocities functions (timebins.md §7) agree bit for bit on it."""
    exe = find_refsph()
    if exe is None:
        pytest.skip("refsph not built: set JAXSPH_REFSPH_BIN or install the package with HDF5")
    state, params, _ = cases.build_ics("sod_1d")
    io.write_ics(tmp_path / "ics.hdf5", state, params.box, params.dim)
    proc = subprocess.run([exe, "--ics", str(tmp_path / "ics.hdf5"), "--t-end", "0.03",
                           "--snapshots", "4", "--out", str(tmp_path / "o"), "--quiet", "--set",
                           f"integrator={integrator}"], capture_output=True, text=True,
                          timeout=300)
    assert proc.returncode == 0, proc.stderr
    path = tmp_path / "o" / "snapshot_0001.hdf5"
    assert io.is_restart_file(path)
    back, meta = io.read_snapshot(path)
    assert meta["restart"] and meta["integrator"] == integrator and meta["absent"] == ()
    with h5py.File(path) as f:
        gas = f["PartType0"]
        np.testing.assert_array_equal(np.asarray(back.v), gas["PredictedVelocities"][()])
        np.testing.assert_array_equal(np.asarray(back.time_bin), gas["TimeBins"][()])
        assert int(back.tick) == int(f["Header"].attrs["IntegerTime"][0])
        assert float(back.time_begin) == 0.0 and float(back.time_end) == 0.03
        arrs = {k: np.asarray(getattr(back, k)) for k in
                ("v", "v_full", "a_hydro", "time_bin", "tick", "time_begin", "time_end")}
        np.testing.assert_array_equal(io.snapshot_velocities(arrs, integrator),
                                      gas["Velocities"][()])
    if integrator == "bins":
        assert int(back.tick) % 2**20 != 0 and np.all(np.asarray(back.time_bin) > 0)
        assert not np.array_equal(np.asarray(back.v_full), np.asarray(back.v))


def test_list_fields_lines():
    lines = io.list_fields()
    assert len(lines) == len(io.HDF5_FIELDS)
    assert lines[0] == "x Coordinates 0 1 0 0 0"


def test_snapshot_path():
    assert io.snapshot_path("out", 7) == os.path.join("out", "snapshot_0007.hdf5")
    assert io.snapshot_path("out", 12345, base="sod") == os.path.join("out", "sod_12345.hdf5")
    with pytest.raises(ValueError, match="snapshot index"):
        io.snapshot_path("out", -1)


# --------------------------------------------------------------------------- round trips


@pytest.mark.parametrize("name", ["sod_1d", "sod_2d", "sedov_3d"])
def test_ics_round_trip(tmp_path, name):
    state, params, info = cases.build_ics(name)
    path = tmp_path / "ics.hdf5"
    io.write_ics(path, state, params.box, params.dim)
    back, meta = io.read_ics(path)
    assert_fields_equal(state, back, ["x", "v", "m", "h", "u", "id"])
    np.testing.assert_array_equal(meta["box"], params.box)
    assert meta["dim"] == params.dim
    assert meta["units"] == units.CGS
    assert meta["time"] == 0.0
    with h5py.File(path) as f:  # SWIFT's singular IC names
        assert {"SmoothingLength", "InternalEnergy"} <= set(f["PartType0"])
        assert f["PartType0/ParticleIDs"].dtype == np.uint64
        assert f["Header"].attrs["Flag_Entropy_ICs"][0] == 0


def test_ics_round_trip_units(tmp_path):
    state, params, info = cases.build_ics("sedov_3d", units="ism")
    io.write_ics(tmp_path / "ics.hdf5", state, params.box, params.dim, units=info.units)
    _, meta = io.read_ics(tmp_path / "ics.hdf5")
    assert meta["units"] == units.ism()


@pytest.mark.parametrize("dim", [1, 2, 3], ids=lambda d: f"dim={d}")
def test_snapshot_round_trip_every_field(tmp_path, dim):
    state, params = distinct_state(dim=dim)
    path = tmp_path / "snapshot_0003.hdf5"
    io.write_snapshot(path, state, params, parameters={"case": "test", "t_end": 0.5, "steps": 7})
    back, meta = io.read_snapshot(path)
    assert_fields_equal(state, back, list(PARTICLE_FIELDS) + ["t", "dt", "error"])
    assert meta["absent"] == ()
    assert meta["params"] == params
    assert meta["parameters"]["case"] == "test" and meta["parameters"]["steps"] == 7
    assert meta["time"] == 0.125 and meta["code"] == "jaxsph" and meta["dim"] == dim


def restart_state(dim=2, n=40, seed=3):
    """A mid-run time-bin state: bins 1..50, v_full != v, a tick between steps."""
    state, params = distinct_state(n=n, dim=dim, seed=seed)
    rng = np.random.default_rng(seed)
    v_full = np.asarray(state.v) + rng.normal(size=(n, 3)) * 1e-3
    v_full[:, dim:] = 0.0
    a = rng.normal(size=(n, 3))
    a[:, dim:] = 0.0
    state = state.replace(v_full=jnp.asarray(v_full), a_hydro=jnp.asarray(a),
                          u_full=state.u * 1.01,
                          time_bin=jnp.asarray(rng.integers(1, 51, n), dtype=jnp.int32),
                          tick=jnp.asarray(2**56 + 3 * 2**20 + 12345, dtype=jnp.int64),
                          time_begin=jnp.asarray(0.125), time_end=jnp.asarray(0.625))
    return state, params.replace(integrator="bins")


def spec_output_velocity(v_full, a, bins, n_o, tau):
    """timebins.md §7 written out in numpy: v_full + a (n_o - c) tau, c the step's middle."""
    d = 2 ** (bins.astype(np.int64) + 1)
    beg = d * ((n_o - 1) // d)
    end = np.where(n_o % d == 0, n_o, d * (n_o // d) + d)
    c = (beg + end) // 2
    return v_full + a * ((n_o - c).astype(np.float64) * tau)[:, None]


@pytest.mark.parametrize("integrator", ["bins", "global"])
def test_snapshot_is_a_restart_file(tmp_path, integrator):
    """Every field and scalar of a time-bin state comes back exactly (formats.md §2)."""
    state, params = restart_state()
    params = params.replace(integrator=integrator)
    path = tmp_path / "snapshot_0001.hdf5"
    io.write_snapshot(path, state, params)
    assert io.is_restart_file(path)
    back, meta = io.read_snapshot(path)
    assert_fields_equal(state, back, list(PARTICLE_FIELDS) + ["t", "dt", "error", "tick",
                                                              "time_begin", "time_end"])
    assert meta["restart"] and meta["integrator"] == integrator and meta["absent"] == ()
    assert meta["params"] == params
    with h5py.File(path) as f:
        hdr, gas = f["Header"].attrs, f["PartType0"]
        assert hdr["Integrator"] == integrator.encode()
        assert hdr["IntegerTime"].dtype == np.int64 and hdr["IntegerTime"].shape == (1,)
        assert hdr["IntegerTime"][0] == int(state.tick)
        assert hdr["TimeLineBegin"][0] == 0.125 and hdr["TimeLineEnd"][0] == 0.625
        assert gas["TimeBins"].dtype == np.int8
        np.testing.assert_array_equal(gas["PredictedVelocities"][()], np.asarray(state.v))
        np.testing.assert_array_equal(gas["FullVelocities"][()], np.asarray(state.v_full))
        np.testing.assert_array_equal(gas["FullInternalEnergies"][()], np.asarray(state.u_full))
        vel = gas["Velocities"][()]
    if integrator == "global":
        np.testing.assert_array_equal(vel, np.asarray(state.v))
    else:
        tau = (0.625 - 0.125) / 2**57
        want = spec_output_velocity(np.asarray(state.v_full), np.asarray(state.a_hydro),
                                    np.asarray(state.time_bin), int(state.tick), tau)
        np.testing.assert_array_equal(vel, want)
        assert not np.array_equal(vel, np.asarray(state.v))
    # As initial conditions the file starts a run from its Velocities.
    ics, _ = io.read_ics(path)
    np.testing.assert_array_equal(np.asarray(ics.v), vel)


def test_output_velocity_at_step_ticks(tmp_path):
    """A particle that starts a step at the output tick gets v + a dt(b) (timebins.md §7).

    Its step [4D, 5D] has just ended (beg names it), c = 4.5 D: the output is
    v_full + a (D/2) tau, which after kick1 (v_full = v + a (D/2) tau) is v + a D tau.
    """
    state, params = restart_state(dim=1, n=8)
    d = 2**21  # bin 20
    state = state.replace(time_bin=jnp.full(8, 20, dtype=jnp.int32), tick=jnp.asarray(5 * d))
    io.write_snapshot(tmp_path / "s.hdf5", state, params)
    tau = 0.5 / 2**57
    with h5py.File(tmp_path / "s.hdf5") as f:
        vel = f["PartType0/Velocities"][()]
    np.testing.assert_array_equal(vel, np.asarray(state.v_full) + np.asarray(state.a_hydro)
                                  * (float(d // 2) * tau))


def test_restart_file_predicate(tmp_path):
    state, params = restart_state()
    io.write_ics(tmp_path / "ics.hdf5", state, params.box, params.dim)
    assert not io.is_restart_file(tmp_path / "ics.hdf5")
    assert not io.is_restart_file(tmp_path / "missing.hdf5")
    (tmp_path / "text.hdf5").write_text("not hdf5")
    assert not io.is_restart_file(tmp_path / "text.hdf5")
    for drop in ("PartType0/TimeBins", "PartType0/FullVelocities", "Header:IntegerTime",
                 "Header:Integrator"):
        path = tmp_path / f"s_{drop.replace('/', '_').replace(':', '_')}.hdf5"
        io.write_snapshot(path, state, params)
        assert io.is_restart_file(path)
        with h5py.File(path, "a") as f:
            if ":" in drop:
                del f["Header"].attrs[drop.split(":")[1]]
            else:
                del f[drop]
        assert not io.is_restart_file(path), drop
        back, meta = io.read_snapshot(path)  # still a snapshot
        assert not meta["restart"]


def test_float32_snapshot(tmp_path):
    """precision="float32" (SWIFT's storage): the float datasets but Coordinates are the
    float64 ones rounded to float32; ids, bins, attributes unchanged; no restart file."""
    state, params = restart_state()
    double, single = tmp_path / "d.hdf5", tmp_path / "f.hdf5"
    io.write_snapshot(double, state, params)
    io.write_snapshot(single, state, params, precision="float32")
    with h5py.File(double, "r") as fd, h5py.File(single, "r") as fs:
        assert fd["Header"].attrs["OutputPrecision"] == b"float64"
        assert fs["Header"].attrs["OutputPrecision"] == b"float32"
        assert sorted(fd["Header"].attrs) == sorted(fs["Header"].attrs)
        for name in fd["PartType0"]:
            a, b = fd["PartType0"][name][()], fs["PartType0"][name][()]
            want = a.astype(np.float32) if a.dtype == np.float64 and name != "Coordinates" else a
            assert b.dtype == want.dtype, name
            np.testing.assert_array_equal(b, want, err_msg=name)
    assert io.is_restart_file(double) and not io.is_restart_file(single)
    back, meta = io.read_snapshot(single)
    assert not meta["restart"]
    np.testing.assert_array_equal(np.asarray(back.x), np.asarray(state.x))
    rho = np.asarray(back.rho)
    assert rho.dtype == np.float64
    np.testing.assert_array_equal(rho, np.asarray(state.rho).astype(np.float32))
    with pytest.raises(writers.InputError, match="precision"):
        io.write_snapshot(tmp_path / "x.hdf5", state, params, precision="float16")
    assert not (tmp_path / "x.hdf5").exists()


def test_jaxsph_run_output_precision(tmp_path, capsys):
    """jaxsph run --output-precision float32; its snapshot is --ics for a fresh run."""
    from jaxsph.cli import main

    swiftsimio = pytest.importorskip("swiftsimio")
    common = ["--engine", "c", "--steps", "2", "--set", "integrator=global", "--quiet"]
    assert main(["run", "sod_1d", *common, "-o", str(tmp_path / "a"),
                 "--output-precision", "float32"]) == 0
    snap = tmp_path / "a" / "snapshot_0001.hdf5"
    with h5py.File(snap, "r") as f:
        assert f["Header"].attrs["OutputPrecision"] == b"float32"
        assert f["PartType0/Densities"].dtype == np.float32
        assert f["PartType0/Coordinates"].dtype == np.float64
    assert swiftsimio.load(str(snap)).gas.densities.dtype == np.float32
    assert not io.is_restart_file(snap)
    assert main(["run", "--ics", str(snap), *common, "-o", str(tmp_path / "b")]) == 0
    with h5py.File(tmp_path / "b" / "snapshot_0000.hdf5", "r") as f:
        assert f["Header"].attrs["OutputPrecision"] == b"float64"
        assert f["PartType0/Densities"].dtype == np.float64
    capsys.readouterr()
    assert main(["run", "sod_1d", *common, "-o", str(tmp_path / "c"),
                 "--output-precision", "half"]) == 2
    err = capsys.readouterr().err.strip().splitlines()[-1]
    assert err.startswith("jaxsph: error:") and "--output-precision" in err
    assert not (tmp_path / "c").exists()


@pytest.mark.parametrize("mutate, words", [
    (lambda f: f["PartType0/PredictedVelocities"].__setitem__((3, 0), np.nan),
     ["/PartType0/PredictedVelocities", "particle"]),
    (lambda f: f["Header"].attrs.__setitem__("Integrator", np.bytes_(b"leapfrog")),
     ["Integrator", "leapfrog"]),
    (lambda f: f["Header"].attrs.__setitem__("IntegerTime", np.array([-1], dtype=np.int64)),
     ["IntegerTime"]),
    (lambda f: f["Header"].attrs.__setitem__("TimeLineEnd", np.array([0.0])),
     ["TimeLineEnd"]),
])
def test_bad_restart_attributes(tmp_path, mutate, words):
    state, params = restart_state()
    path = tmp_path / "s.hdf5"
    io.write_snapshot(path, state, params)
    with h5py.File(path, "a") as f:
        mutate(f)
    with pytest.raises(io.ICError) as err:
        io.read_snapshot(path)
    msg = str(err.value)
    assert "\n" not in msg and all(w in msg for w in words), msg


def test_snapshot_entropies(tmp_path):
    state, params = distinct_state()
    params = params.replace(gamma=1.4)
    io.write_snapshot(tmp_path / "s.hdf5", state, params, time=2.0)
    with h5py.File(tmp_path / "s.hdf5") as f:
        ent = f["PartType0/Entropies"][()]
        assert f["Header"].attrs["Time"][0] == 2.0
        assert f["PartType0/Entropies"].attrs["U_M exponent"][0] == pytest.approx(-0.4)
    rho, u = np.asarray(state.rho), np.asarray(state.u)
    np.testing.assert_allclose(ent, 0.4 * u * rho**-0.4, rtol=1e-14)
    np.testing.assert_allclose(ent, (0.4 * rho * u) / rho**1.4, rtol=1e-14)  # P / rho^gamma


def test_snapshot_of_uninitialised_state_has_zero_entropies(tmp_path):
    state, params, _ = cases.build_ics("sod_1d")
    io.write_snapshot(tmp_path / "s.hdf5", state, params)
    with h5py.File(tmp_path / "s.hdf5") as f:
        assert np.all(f["PartType0/Entropies"][()] == 0)


def test_snapshot_layout(tmp_path):
    state, params = distinct_state()
    io.write_snapshot(tmp_path / "s.hdf5", state, params, units=units.ism(), code="refsph")
    with h5py.File(tmp_path / "s.hdf5") as f:
        hdr = f["Header"].attrs
        for key, size in (("BoxSize", 3), ("Time", 1), ("Dimension", 1), ("NumPart_ThisFile", 7),
                          ("NumPart_Total", 7), ("NumPart_Total_HighWord", 7), ("MassTable", 7),
                          ("Flag_Entropy_ICs", 7), ("NumFilesPerSnapshot", 1), ("Redshift", 1),
                          ("Scale-factor", 1)):
            assert np.asarray(hdr[key]).shape == (size,), key
            assert hdr["Code"] == b"refsph" and hdr["OutputType"] == b"FullVolume"
        assert hdr["Redshift"][0] == 0 and hdr["Scale-factor"][0] == 1
        for group in ("Units", "InternalCodeUnits"):
            assert sorted(f[group].attrs) == sorted(units.HDF5_UNIT_NAMES)
            assert f[group].attrs["Unit length in cgs (U_L)"][0] == units.ism().length
        assert f["Cosmology"].attrs["Cosmological run"][0] == 0
        for key in ("Adiabatic index", "Dimension", "Kernel function", "Kernel eta",
                    "Kernel gamma", "CFL parameter", "Alpha viscosity", "Beta viscosity", "Scheme"):
            assert key in f["HydroScheme"].attrs, key
        assert f["HydroScheme"].attrs["Alpha viscosity"][0] == 0.5
        for row in io.HDF5_FIELDS:
            ds = f["PartType0"][row.dataset]
            for key in ("U_M exponent", "U_L exponent", "U_t exponent", "U_I exponent",
                        "U_T exponent", "a-scale exponent", "h-scale exponent", CONVERSION_ATTR):
                assert ds.attrs[key].shape == (1,), (row.dataset, key)
            assert ds.attrs["Description"] == row.description.encode()
        conv = f["PartType0/Densities"].attrs[CONVERSION_ATTR][0]
        ism = units.ism()
        assert conv == pytest.approx(ism.mass / ism.length**3, rel=1e-15)


def test_swift_style_ics_load(tmp_path):
    """An IC written by hand the way SWIFT's makeIC.py scripts do."""
    n = 16
    x = np.zeros((n, 3), dtype=np.float32)
    x[:, 0] = (np.arange(n) + 0.5) / n * 2.0
    path = tmp_path / "swift_ics.hdf5"
    with h5py.File(path, "w") as f:
        hdr = f.create_group("Header")
        hdr.attrs["BoxSize"] = 2.0  # scalar
        hdr.attrs["NumPart_Total"] = [n, 0, 0, 0, 0, 0]
        hdr.attrs["NumPart_Total_HighWord"] = [0, 0, 0, 0, 0, 0]
        hdr.attrs["NumPart_ThisFile"] = [n, 0, 0, 0, 0, 0]
        hdr.attrs["Time"] = 0.0
        hdr.attrs["NumFilesPerSnapshot"] = 1
        hdr.attrs["MassTable"] = [0.0] * 6
        hdr.attrs["Flag_Entropy_ICs"] = 0
        hdr.attrs["Dimension"] = 1
        u = f.create_group("Units")  # scalar attributes, as makeIC.py writes them
        for name in units.HDF5_UNIT_NAMES:
            u.attrs[name] = 1.0
        g = f.create_group("PartType0")
        g.create_dataset("Coordinates", data=x)
        g.create_dataset("Velocities", data=np.zeros((n, 3), dtype=np.float32))
        g.create_dataset("Masses", data=np.full(n, 0.125, dtype=np.float32))
        g.create_dataset("SmoothingLength", data=np.full(n, 1.2348 * 2 / n))
        g.create_dataset("InternalEnergy", data=np.full(n, 1.5, dtype=np.float32))
        g.create_dataset("ParticleIDs", data=np.arange(1, n + 1, dtype=np.uint64))
    state, meta = io.read_ics(path)
    np.testing.assert_array_equal(meta["box"], [2.0, 2.0, 2.0])
    assert meta["dim"] == 1 and meta["units"] == units.CGS
    assert state.x.dtype == jnp.float64 and state.id.dtype == jnp.int64
    np.testing.assert_array_equal(np.asarray(state.x), x.astype(np.float64))
    np.testing.assert_array_equal(np.asarray(state.id), np.arange(1, n + 1))
    np.testing.assert_array_equal(np.asarray(state.u), 1.5)


def test_missing_dimension_defaults_to_3(tmp_path):
    state, params = distinct_state(derived=False)
    path = tmp_path / "ics.hdf5"
    io.write_ics(path, state, params.box, 3)
    with h5py.File(path, "a") as f:
        del f["Header"].attrs["Dimension"]
        f["Header"].attrs["NumPart_Total"] = [state.n, 0, 0, 0, 0, 0]
        f["Header"].attrs["NumPart_Total_HighWord"] = [0] * 6
    _, meta = io.read_ics(path)
    assert meta["dim"] == 3


def test_snapshot_restarts_as_ics(tmp_path):
    state, params = distinct_state()
    io.write_snapshot(tmp_path / "s.hdf5", state, params)
    back, meta = io.read_ics(tmp_path / "s.hdf5")  # plural names accepted
    assert_fields_equal(state, back, ["x", "v", "m", "h", "u", "id", "t"])
    assert np.all(np.asarray(back.rho) == 0)


# --------------------------------------------------------------------------- swiftsimio


@pytest.mark.parametrize("system", ["cgs", "ism"])
def test_swiftsimio_loads_snapshot(tmp_path, system):
    swiftsimio = pytest.importorskip("swiftsimio")
    import unyt

    state, params = distinct_state()
    us = units.unit_system(system)
    path = tmp_path / "snapshot_0000.hdf5"
    io.write_snapshot(path, state, params, units=us)
    data = swiftsimio.load(str(path))
    rtol = 0.0 if system == "cgs" else RTOL_SWIFTSIMIO_UNITS
    checks = (("densities", "rho", "g/cm**3", (1, -3, 0, 0, 0)),
              ("coordinates", "x", "cm", (0, 1, 0, 0, 0)),
              ("smoothing_lengths", "h", "cm", (0, 1, 0, 0, 0)),
              ("internal_energies", "u", "cm**2/s**2", (0, 2, -2, 0, 0)),
              ("velocities", "v", "cm/s", (0, 1, -1, 0, 0)),
              ("masses", "m", "g", (1, 0, 0, 0, 0)))
    for attr, field, cgs_unit, exps in checks:
        arr = getattr(data.gas, attr)
        got = np.asarray(arr.to(cgs_unit).value)
        want = np.asarray(getattr(state, field)) * us.factor(exps)
        np.testing.assert_allclose(got, want, rtol=rtol, atol=0, err_msg=attr)
    np.testing.assert_array_equal(np.asarray(data.gas.particle_ids), np.asarray(state.id))
    assert data.metadata.boxsize.to("cm").value == pytest.approx(
        np.asarray(params.box) * us.length, rel=max(rtol, 1e-15))
    assert float(data.metadata.time.to("s").value) == pytest.approx(0.125 * us.time,
                                                                     rel=max(rtol, 1e-15))
    assert np.asarray(data.metadata.gas_gamma).reshape(-1)[0] == pytest.approx(5 / 3)
    assert data.gas.entropies.units.dimensions == (unyt.g**(-2 / 3) * unyt.cm**4
                                                   / unyt.s**2).units.dimensions
    # The restart datasets load with their units; TimeBins is dimensionless.
    for attr, field, cgs_unit, exps in (
            ("predicted_velocities", "v", "cm/s", (0, 1, -1, 0, 0)),
            ("full_velocities", "v_full", "cm/s", (0, 1, -1, 0, 0)),
            ("full_internal_energies", "u_full", "cm**2/s**2", (0, 2, -2, 0, 0))):
        got = np.asarray(getattr(data.gas, attr).to(cgs_unit).value)
        want = np.asarray(getattr(state, field)) * us.factor(exps)
        np.testing.assert_allclose(got, want, rtol=rtol, atol=0, err_msg=attr)
    assert data.gas.time_bins.units == unyt.dimensionless
    np.testing.assert_array_equal(np.asarray(data.gas.time_bins.value), np.asarray(state.time_bin))


def test_swiftsimio_loads_ics(tmp_path):
    swiftsimio = pytest.importorskip("swiftsimio")
    state, params, _ = cases.build_ics("sod_1d")
    io.write_ics(tmp_path / "ics.hdf5", state, params.box, params.dim)
    data = swiftsimio.load(str(tmp_path / "ics.hdf5"))
    np.testing.assert_array_equal(np.asarray(data.gas.smoothing_length), np.asarray(state.h))


def test_swiftsimio_reads_hydro_metadata(tmp_path):
    """String attributes are fixed-length bytes, as SWIFT writes them (swiftsimio decodes)."""
    swiftsimio = pytest.importorskip("swiftsimio")
    state, params, _ = cases.build_ics("sod_1d")
    path = tmp_path / "snap_0000.hdf5"
    io.write_snapshot(path, state, params)
    data = swiftsimio.load(str(path))
    info = data.metadata.hydro_info
    assert "Cubic spline" in info and "Minimal" in info
    assert data.metadata.header["Code"] in ("jaxsph", b"jaxsph")


# --------------------------------------------------------------------------- atomic writes


class Boom(RuntimeError):
    pass


def _fail_after(monkeypatch, k):
    real = writers.write_dataset
    calls = []

    def flaky(*args, **kwargs):
        calls.append(1)
        if len(calls) > k:
            raise Boom("disk full")
        return real(*args, **kwargs)

    monkeypatch.setattr(writers, "write_dataset", flaky)


@pytest.mark.parametrize("writer", ["write_snapshot", "write_ics"])
def test_failed_write_leaves_nothing(tmp_path, monkeypatch, writer):
    state, params = distinct_state()
    path = tmp_path / "snapshot_0001.hdf5"
    _fail_after(monkeypatch, 3)
    with pytest.raises(Boom):
        if writer == "write_snapshot":
            io.write_snapshot(path, state, params)
        else:
            io.write_ics(path, state, params.box, params.dim)
    assert os.listdir(tmp_path) == []


def test_failed_write_keeps_existing_snapshot(tmp_path, monkeypatch):
    state, params = distinct_state()
    path = tmp_path / "snapshot_0001.hdf5"
    io.write_snapshot(path, state, params)
    before = path.read_bytes()
    _fail_after(monkeypatch, 5)
    other, _ = distinct_state(seed=9)
    with pytest.raises(Boom):
        io.write_snapshot(path, other, params)
    assert os.listdir(tmp_path) == ["snapshot_0001.hdf5"]
    assert path.read_bytes() == before
    back, _ = io.read_snapshot(path)
    assert_fields_equal(state, back, ["x", "rho"])


def test_write_into_missing_directory(tmp_path):
    state, params = distinct_state()
    with pytest.raises(FileNotFoundError, match="does not exist"):
        io.write_snapshot(tmp_path / "nope" / "s.hdf5", state, params)


def test_write_replaces_existing(tmp_path):
    state, params = distinct_state()
    path = tmp_path / "s.hdf5"
    io.write_snapshot(path, state, params)
    other, _ = distinct_state(seed=5)
    io.write_snapshot(path, other, params)
    back, _ = io.read_snapshot(path)
    assert_fields_equal(other, back, ["x", "rho"])
    assert os.listdir(tmp_path) == ["s.hdf5"]


@pytest.fixture
def umask_022():
    old = os.umask(0o022)
    yield
    os.umask(old)


def test_written_files_get_the_ordinary_mode(tmp_path, umask_022):
    """Files get 0666 & ~umask, as open() gives them (and refsph's), not mkstemp's 0600."""
    from jaxsph.cli import main

    state, params = distinct_state()
    io.write_snapshot(tmp_path / "s.hdf5", state, params)
    assert main(["ics", "sod_1d", "-o", str(tmp_path / "f.hdf5")]) == 0
    for name in ("s.hdf5", "f.hdf5"):
        assert (tmp_path / name).stat().st_mode & 0o777 == 0o644, name
    assert sorted(os.listdir(tmp_path)) == ["f.hdf5", "s.hdf5"]


def test_atomic_path_removes_the_temporary_file_on_failure(tmp_path, umask_022):
    from jaxsph.files import atomic_path, write_text

    target = write_text(tmp_path / "t.txt", "old")
    assert target.stat().st_mode & 0o777 == 0o644
    with pytest.raises(Boom), atomic_path(target) as tmp:
        assert tmp.parent == tmp_path and tmp.exists()
        tmp.write_text("new")
        raise Boom("disk full")
    assert os.listdir(tmp_path) == ["t.txt"] and target.read_text() == "old"
