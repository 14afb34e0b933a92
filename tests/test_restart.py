"""`jaxsph run --ics` on a restart file continues bit for bit (docs/formats.md "Restart files").

Both integrators, both engines through `jaxsph run` (the C engine here through
`jaxsph.simulate`'s stepper; `refsph` itself: tests/test_refsph.py). The first run
writes 4 snapshots; the restart from the second (an output between the step ticks:
with bins the output drift is a real drift) must write the remaining outputs of the
same series, under the same names, with every dataset equal to the bit.
"""

import subprocess
import sys

import h5py
import numpy as np
import pytest

from jaxsph import engine_c, io

#: A short sod_1d: 4 outputs over t in [0, T_END].
T_END = 0.04


def _run(*args):
    r = subprocess.run([sys.executable, "-m", "jaxsph.cli", "run", *map(str, args)],
                       capture_output=True, text=True, timeout=900)
    assert r.returncode == 0, r.stdout + r.stderr
    return r


def _same_snapshot(a, b):
    with h5py.File(a, "r") as fa, h5py.File(b, "r") as fb:
        assert sorted(fa["PartType0"]) == sorted(fb["PartType0"])
        for name in fa["PartType0"]:
            np.testing.assert_array_equal(fa["PartType0"][name][()], fb["PartType0"][name][()],
                                          err_msg=f"{a.name}: {name}")
        for key in ("Time", "IntegerTime", "TimeLineBegin", "TimeLineEnd", "TimeStep"):
            np.testing.assert_array_equal(fa["Header"].attrs[key], fb["Header"].attrs[key],
                                          err_msg=key)


@pytest.mark.parametrize("engine", ["jax", "c"])
@pytest.mark.parametrize("integrator", ["bins", "global"])
def test_restart_continues_bit_for_bit(tmp_path, integrator, engine):
    if engine == "c" and not engine_c.available():
        pytest.skip("C engine library not built")
    common = ["--engine", engine, "--t-end", T_END, "--snapshots", 4, "--quiet"]
    _run("sod_1d", *common, "--set", f"integrator={integrator}", "-o", tmp_path / "a",
         "--log", tmp_path / "a.log")
    middle = tmp_path / "a" / "snapshot_0001.hdf5"
    assert io.is_restart_file(middle)
    _run("--ics", middle, *common, "-o", tmp_path / "b", "--log", tmp_path / "b.log")
    names = sorted(p.name for p in (tmp_path / "b").glob("snapshot_*.hdf5"))
    assert names == ["snapshot_0001.hdf5", "snapshot_0002.hdf5", "snapshot_0003.hdf5"]
    for name in names[1:]:
        _same_snapshot(tmp_path / "a" / name, tmp_path / "b" / name)
    # The restart's step log is the first run's after the snapshot (renumbered).
    with h5py.File(middle, "r") as f:
        t_mid = float(f["Header"].attrs["Time"][0])
    first = [line.split()[1:] for line in (tmp_path / "a.log").read_text().splitlines()[1:]]
    again = [line.split()[1:] for line in (tmp_path / "b.log").read_text().splitlines()[1:]]
    assert again and again == [r for r in first if float(r[0]) > t_mid]
