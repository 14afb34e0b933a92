"""CI validation gates: built-in cases run to their end time on both engines.

``sod_1d``, ``sedov_1d`` and ``sedov_2d`` run in CI on the C engine; the rest is marked
slow (``jaxsph validate --all`` runs every case on both engines). Every gate of
``validation/thresholds.toml`` must pass: the Sod plateau, shock and contact, the
L1 norms and the convergence order, the Sedov peak radius and height, and mass,
momentum and energy conservation.
"""

import pytest

from jaxsph import engine_c
from jaxsph.validate import validate_case

needs_c = pytest.mark.skipif(not engine_c.available(), reason="C engine library not built")

slow = pytest.mark.slow
#: (case, engine): CI runs sod_1d, sedov_1d and sedov_2d on the C engine. On the oracle
#: each costs minutes of XLA compilation on a 2-core machine (sod_1d alone runs at two
#: resolutions and recompiles as its capacities grow), so they are marked slow; in CI
#: the oracle's trajectories of sod_1d and sedov_1d are instead pinned to the C
#: engine's to 1e-8 over the whole run by the free-run cross-check
#: (tests/test_crosscheck.py), and `jaxsph validate --all` runs every case on both.
RUNS = [pytest.param(case, "c", id=f"{case}-c", marks=needs_c)
        for case in ("sod_1d", "sedov_1d", "sedov_2d")]
RUNS += [pytest.param(case, "jax", id=f"{case}-jax", marks=slow)
         for case in ("sod_1d", "sedov_1d", "sedov_2d")]
RUNS += [pytest.param(case, engine, id=f"{case}-{engine}",
                      marks=[slow] + ([needs_c] if engine == "c" else []))
         for case in ("sod_2d", "sod_3d", "sedov_3d") for engine in ("jax", "c")]


@pytest.mark.parametrize("case, engine", RUNS)
def test_case_passes_its_gates(case, engine, tmp_path):
    report = validate_case(case, engine=engine, outdir=tmp_path, progress=False)
    assert report.passed, report.summary()
    names = {g.name for g in report.gates}
    assert {"mass_change", "momentum_change", "energy_drift"} <= names
    if case.startswith("sod"):
        assert {"plateau_pressure_error", "shock_offset_h", "l1_rho"} <= names
    else:
        assert {"peak_offset_h", "peak_offset_rel", "l1_rho"} <= names
    assert (tmp_path / f"{case}.ecsv").is_file() and (tmp_path / f"{case}.png").is_file()
