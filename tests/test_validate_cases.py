"""CI validation gates: built-in cases run to their end time on both engines (issue 4).

``sod_1d`` and ``sedov_1d`` run in CI on both engines, ``sedov_2d`` on the C engine;
the rest is marked slow (``jaxsph validate --all`` runs every case on both). Every gate of
``validation/thresholds.toml`` must pass: the Sod plateau, shock and contact, the
L1 norms and the convergence order, the Sedov peak radius and height, and mass,
momentum and energy conservation.
"""

import pytest

from jaxsph import engine_c
from jaxsph.validate import validate_case

needs_c = pytest.mark.skipif(not engine_c.available(), reason="C engine library not built")

slow = pytest.mark.slow
#: (case, engine): CI runs sod_1d and sedov_1d on both engines and sedov_2d on the C
#: engine; sedov_2d on the oracle (4096 particles, 178 steps, several recompiles:
#: minutes) and the heavier cases run under `pytest -m slow` and `jaxsph validate --all`.
RUNS = [
    pytest.param("sod_1d", "jax", id="sod_1d-jax"),
    pytest.param("sod_1d", "c", id="sod_1d-c", marks=needs_c),
    pytest.param("sedov_1d", "jax", id="sedov_1d-jax"),
    pytest.param("sedov_1d", "c", id="sedov_1d-c", marks=needs_c),
    pytest.param("sedov_2d", "jax", id="sedov_2d-jax", marks=slow),
    pytest.param("sedov_2d", "c", id="sedov_2d-c", marks=needs_c),
] + [pytest.param(case, engine, id=f"{case}-{engine}",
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
