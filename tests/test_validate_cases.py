"""CI validation gates: built-in cases run to their end time on both engines (issue 4).

``sod_1d``, ``sedov_1d`` and ``sedov_2d`` run in CI on both engines; the 3D cases and
``sod_2d`` are marked slow (``jaxsph validate --all`` runs them). Every gate of
``validation/thresholds.toml`` must pass: the Sod plateau, shock and contact, the
L1 norms and the convergence order, the Sedov peak radius and height, and mass,
momentum and energy conservation.
"""

import pytest

from jaxsph import engine_c
from jaxsph.validate import validate_case

needs_c = pytest.mark.skipif(not engine_c.available(), reason="C engine library not built")

ENGINE = [pytest.param("jax", id="jax"), pytest.param("c", id="c", marks=needs_c)]
CASES = ["sod_1d", "sedov_1d", "sedov_2d",
         pytest.param("sod_2d", marks=pytest.mark.slow),
         pytest.param("sod_3d", marks=pytest.mark.slow),
         pytest.param("sedov_3d", marks=pytest.mark.slow)]


@pytest.mark.parametrize("engine", ENGINE)
@pytest.mark.parametrize("case", CASES)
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
