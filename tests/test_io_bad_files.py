"""SWIFT-format HDF5 I/O on bad files: each defect named by its field and particle.

Missing, truncated, reshaped or non-HDF5 files, bad values in a dataset, a header
that disagrees with the data: every one raises `io`'s error naming what is wrong
(never a traceback from h5py). Split from ``test_io.py`` (round trips, layout, SWIFT
and swiftsimio compatibility, atomic writes).
"""

import jax

jax.config.update("jax_enable_x64", True)

import os  # noqa: E402

import h5py  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402
from conftest import distinct_state  # noqa: E402

from jaxsph import io  # noqa: E402

# --------------------------------------------------------------------------- bad files


def _good_ics(path, dim=3):
    state, params = distinct_state(dim=dim, derived=False)
    io.write_ics(path, state, params.box, dim)
    return state


def _set(dataset, index, value, comp=None):
    def mutate(f, state):
        data = f["PartType0"][dataset][()]
        if comp is None:
            data[index] = value
        else:
            data[index, comp] = value
        f["PartType0"][dataset][...] = data
    return mutate


def _id_at(index):
    return lambda state: int(np.asarray(state.id)[index])


def _delete(dataset):
    def mutate(f, state):
        del f["PartType0"][dataset]
    return mutate


def _reshape(dataset, data):
    def mutate(f, state):
        attrs = dict(f["PartType0"][dataset].attrs)
        del f["PartType0"][dataset]
        ds = f["PartType0"].create_dataset(dataset, data=data(state))
        ds.attrs.update(attrs)
    return mutate


def _header(key, value):
    def mutate(f, state):
        if value is None:
            del f["Header"].attrs[key]
        else:
            f["Header"].attrs[key] = value
    return mutate


def _zero_particles(f, state):
    for name in list(f["PartType0"]):
        shape = f["PartType0"][name].shape
        dtype = f["PartType0"][name].dtype
        del f["PartType0"][name]
        f["PartType0"].create_dataset(name, shape=(0,) + shape[1:], dtype=dtype)
    f["Header"].attrs["NumPart_Total"] = np.zeros(7, np.uint32)


def _dimension_1(f, state):
    f["Header"].attrs["Dimension"] = [1]


def _units_missing(f, state):
    del f["Units"].attrs["Unit time in cgs (U_t)"]


# (id, mutation, substrings; a callable substring gets the state, for particle ids)
BAD_FILES = [
    ("x_nan", _set("Coordinates", 4, np.nan, comp=0),
     ["/PartType0/Coordinates", "x[0] of particle", "is nan", _id_at(4)]),
    ("m_zero", _set("Masses", 5, 0.0), ["/PartType0/Masses", "m of particle", "must be > 0",
                                        _id_at(5)]),
    ("m_negative", _set("Masses", 5, -1.0), ["/PartType0/Masses", "is -1", _id_at(5)]),
    ("h_negative", _set("SmoothingLength", 6, -0.1),
     ["/PartType0/SmoothingLength", "h of particle", "is -0.1, must be > 0", _id_at(6)]),
    ("u_negative", _set("InternalEnergy", 2, -1.0), ["/PartType0/InternalEnergy", _id_at(2)]),
    ("v_inf", _set("Velocities", 3, np.inf, comp=1), ["/PartType0/Velocities", "v[1]", _id_at(3)]),
    ("outside_box", _set("Coordinates", 8, 0.5, comp=1),
     ["/PartType0/Coordinates", "x[1] of particle", "must be in [0, 0.5)", _id_at(8)]),
    ("duplicate_ids", _set("ParticleIDs", 9, None),
     ["/PartType0/ParticleIDs", "is used by 2 particles"]),
    ("missing_dataset", _delete("Masses"), ["dataset /PartType0/Masses", "missing"]),
    ("missing_h", _delete("SmoothingLength"),
     ["/PartType0/SmoothingLength or /PartType0/SmoothingLengths is missing"]),
    ("misshaped_coordinates", _reshape("Coordinates", lambda s: np.asarray(s.x)[:, :2]),
     ["/PartType0/Coordinates has shape (30, 2), must be (N, 3)"]),
    ("length_disagrees", _reshape("Masses", lambda s: np.asarray(s.m)[:-1]),
     ["/PartType0/Masses has shape (29,), must be (N,) = (30,)"]),
    ("integer_masses", _reshape("Masses", lambda s: np.ones(s.n, dtype=np.int32)),
     ["/PartType0/Masses has dtype int32, must be floating point"]),
    ("dimension_contradicts_data", _dimension_1,
     ["/PartType0/Coordinates", "Dimension", "Dimension is 1 but particle", _id_at(0)]),
    ("dimension_invalid", _header("Dimension", [4]), ["/Header attribute Dimension is [4]"]),
    ("zero_particles", _zero_particles, ["no particles", "NumPart_Total[0] = 0"]),
    ("entropy_flag", _header("Flag_Entropy_ICs", [1, 0, 0, 0, 0, 0, 0]),
     ["/Header attribute Flag_Entropy_ICs is [1, 0, 0, 0, 0, 0, 0], must be 0"]),
    ("missing_boxsize", _header("BoxSize", None), ["/Header attribute BoxSize is missing"]),
    ("bad_boxsize", _header("BoxSize", [1.0, 2.0]), ["/Header attribute BoxSize is [1.0, 2.0]"]),
    ("missing_numpart", _header("NumPart_Total", None),
     ["/Header attribute NumPart_Total is missing"]),
    ("numpart_5", _header("NumPart_Total", [30, 0, 0, 0, 0]), ["has 5 entries, must be 6 or 7"]),
    ("other_types", _header("NumPart_Total", [30, 4, 0, 0, 0, 0, 0]),
     ["NumPart_Total[1] is 4", "PartType1"]),
    ("numpart_disagrees", _header("NumPart_Total", [31, 0, 0, 0, 0, 0, 0]),
     ["/PartType0/Coordinates has shape (30, 3), must be (N, 3) = (31, 3)"]),
    ("multi_file", _header("NumFilesPerSnapshot", [2]), ["NumFilesPerSnapshot is [2], must be 1"]),
    ("units_missing_attribute", _units_missing,
     ["/Units: attribute 'Unit time in cgs (U_t)' is missing"]),
]


@pytest.mark.parametrize("case_id,mutate,expect", BAD_FILES, ids=[c[0] for c in BAD_FILES])
def test_bad_file_raises(tmp_path, case_id, mutate, expect):
    path = tmp_path / "ics.hdf5"
    state = _good_ics(path)
    if case_id == "duplicate_ids":
        mutate = _set("ParticleIDs", 9, np.uint64(np.asarray(state.id)[2]))
    with h5py.File(path, "a") as f:
        mutate(f, state)
    with pytest.raises(ValueError) as excinfo:
        io.read_ics(path)
    msg = str(excinfo.value)
    assert isinstance(excinfo.value, io.ICError)
    assert "\n" not in msg and msg.startswith(str(path))
    for text in expect:
        text = f"particle {text(state)} " if callable(text) else text
        assert text in msg, f"{text!r} not in {msg!r}"


def test_bad_snapshot_raises(tmp_path):
    state, params = distinct_state()
    path = tmp_path / "s.hdf5"
    io.write_snapshot(path, state, params)
    with h5py.File(path, "a") as f:
        data = f["PartType0/SmoothingLengths"][()]
        data[3] = -0.5
        f["PartType0/SmoothingLengths"][...] = data
    with pytest.raises(ValueError, match=rf"SmoothingLengths: h of particle {int(state.id[3])} "
                                         r"is -0.5, must be > 0"):
        io.read_snapshot(path)


def test_truncated_file(tmp_path):
    path = tmp_path / "ics.hdf5"
    _good_ics(path)
    size = path.stat().st_size
    with open(path, "r+b") as fh:
        fh.truncate(size // 2)
    with pytest.raises(io.ICError, match="ics.hdf5: "):
        io.read_ics(path)


def test_truncated_to_header_only(tmp_path):
    path = tmp_path / "ics.hdf5"
    _good_ics(path)
    with open(path, "r+b") as fh:
        fh.truncate(1000)
    with pytest.raises(ValueError, match="truncated"):
        io.read_ics(path)


def test_not_hdf5(tmp_path):
    path = tmp_path / "ics.hdf5"
    path.write_text("# this is a text file\n1 2 3\n")
    with pytest.raises(io.ICError, match="not a readable HDF5 file"):
        io.read_ics(path)


def test_missing_file(tmp_path):
    with pytest.raises(io.ICError, match="nope.hdf5: no such file"):
        io.read_ics(tmp_path / "nope.hdf5")


def test_missing_group(tmp_path):
    path = tmp_path / "ics.hdf5"
    with h5py.File(path, "w") as f:
        f.create_group("Header")
    with pytest.raises(io.ICError, match="attribute BoxSize is missing"):
        io.read_ics(path)
    with h5py.File(path, "w") as f:
        f.create_group("Units")
    with pytest.raises(io.ICError, match="group /Header is missing"):
        io.read_ics(path)


def test_huge_uint64_id(tmp_path):
    path = tmp_path / "ics.hdf5"
    _good_ics(path)
    with h5py.File(path, "a") as f:
        ids = f["PartType0/ParticleIDs"][()]
        ids[0] = np.uint64(2**63 + 5)
        f["PartType0/ParticleIDs"][...] = ids
    with pytest.raises(io.ICError, match="larger than 2"):
        io.read_ics(path)


def test_search_radius_checked_on_read(tmp_path):
    path = tmp_path / "ics.hdf5"
    state = _good_ics(path)
    with h5py.File(path, "a") as f:
        h = f["PartType0/SmoothingLength"][()]
        h[1] = 0.2  # gamma_K h = 0.37 >= 0.25
        f["PartType0/SmoothingLength"][...] = h
    with pytest.raises(ValueError, match=f"particle {int(state.id[1])} is 0.2, must be < "):
        io.read_ics(path)


def test_write_rejects_bad_state(tmp_path):
    state, params = distinct_state()
    bad = state.replace(h=state.h.at[2].set(-1.0))
    with pytest.raises(ValueError, match=f"h of particle {int(state.id[2])} is -1, must be > 0"):
        io.write_ics(tmp_path / "ics.hdf5", bad, params.box, params.dim)
    assert os.listdir(tmp_path) == []
