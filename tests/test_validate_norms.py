"""The comparison functions themselves, on inputs with known answers."""

import math

import numpy as np
import pytest

from jaxsph.validate.gates import Gate, load_thresholds
from jaxsph.validate.norms import binned_mean, convergence_order, crossing, l1_norm


def test_l1_norm_known_value():
    assert l1_norm([1.0, 2.0, 3.0], [1.5, 2.0, 2.0]) == pytest.approx(0.5, rel=1e-15)


def test_l1_norm_rejects_nan_and_shape():
    with pytest.raises(ValueError, match="non-finite"):
        l1_norm([np.nan], [1.0])
    with pytest.raises(ValueError, match="shapes"):
        l1_norm([1.0, 2.0], [1.0])
    with pytest.raises(ValueError, match="no particles"):
        l1_norm([], [])


def test_convergence_order_recovers_power_law():
    n = np.array([100, 200, 400, 800])
    assert convergence_order(n, 3.0 * n**-0.75) == pytest.approx(0.75, rel=1e-12)


def test_crossing_linear_interpolation():
    x = np.linspace(0.0, 1.0, 11)
    y = 1.0 - x  # falls through 0.25 at x = 0.75
    assert crossing(x, y, 0.25) == pytest.approx(0.75, abs=1e-14)
    assert math.isnan(crossing(x, y, 0.25, rising=True))


def test_binned_mean():
    centres, means = binned_mean([0.1, 0.2, 0.6], [1.0, 3.0, 5.0], [0.0, 0.5, 1.0, 1.5])
    np.testing.assert_allclose(centres, [0.25, 0.75, 1.25])
    assert means[0] == 2.0 and means[1] == 5.0 and np.isnan(means[2])


@pytest.mark.parametrize("op, measured, passed", [("<=", 1.0, True), ("<=", 2.1, False),
                                                  (">=", 2.1, True), ("<=", math.nan, False)])
def test_gate_pass_logic(op, measured, passed):
    assert Gate("g", measured, 2.0, op=op).passed is passed


def test_every_case_has_thresholds():
    for case in ("sod_1d", "sod_2d", "sod_3d", "sedov_1d", "sedov_2d", "sedov_3d"):
        for engine in ("jax", "c"):
            t = load_thresholds(case, engine=engine)
            assert t and all(math.isfinite(v) for v in t.values()), case


def test_calibration_tables_are_not_thresholds():
    """[case.measured] / [case.margin] never leak into the thresholds (load_thresholds)."""
    from jaxsph.validate.gates import CALIBRATION_TABLES, load_calibration

    for case in ("sod_1d", "sedov_3d"):
        for size in ("ci", "full"):
            t = load_thresholds(case, size=size)
            assert not set(CALIBRATION_TABLES) & set(t)
    assert load_calibration("sod_1d")["l1_rho"] == (3.7688e-3, 1.3)
    assert set(load_calibration("sod_1d", "full")) == {"l1_rho", "l1_pressure", "l1_v"}
