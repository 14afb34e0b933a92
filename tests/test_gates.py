"""Gate tightness: every gate of every case bites just past its threshold.

``validation/thresholds.toml`` records, beside each case's thresholds, the value every
gate was calibrated from (``[case.measured]``: the CI-size run of
``validation/RESULTS.md``) and the margin the threshold may lie from it
(``[case.margin]``). Here, with no simulation run:

- each gate function (`jaxsph.validate.sod.gates`, `jaxsph.validate.sedov.gates`,
  the conservation gates) is fed the case's own measured values, which all pass; then
  one gate at a time is moved to 1.02 x its threshold in the failing direction, and
  exactly that gate fails, and to 1/1.02 inside it, and every gate passes;
- every threshold is within its documented margin of its measured value, so loosening
  any threshold (10x, say) fails `test_thresholds_within_documented_margin`.
"""

import math

import pytest

from jaxsph import validate
from jaxsph.oracle.state import INTEGRATORS
from jaxsph.validate import sedov as sedov_gates
from jaxsph.validate import sod as sod_gates
from jaxsph.validate.gates import load_calibration, load_thresholds, within_margin

CASES = ("sod_1d", "sod_2d", "sod_3d", "sedov_1d", "sedov_2d", "sedov_3d")
ENGINES = ("jax", "c")
SIZES = ("ci", "full")
#: How far past (or inside) its threshold a gate's value is moved.
STEP = 1.02
#: Gates whose value is not the measurement of the same name.
SOURCE = {"peak_rho_min": "peak_rho", "peak_rho_max": "peak_rho"}
CONSERVATION = ("mass_change", "momentum_change", "energy_drift")


def evaluate(case: str, values: dict, thresholds: dict) -> list:
    """Every gate row of ``case`` for gate values ``values`` (gate name -> value)."""
    m = {SOURCE.get(k, k): v for k, v in values.items() if k not in CONSERVATION}
    if case.startswith("sod"):
        rows = sod_gates.gates(m, thresholds)
    else:
        rows = sedov_gates.gates(m, thresholds)
    cons = {k: values[k] for k in CONSERVATION}
    return rows + validate.conservation_gates(cons, thresholds)


def ops(case: str, thresholds: dict) -> dict:
    """Gate name -> operator, read from the gate functions themselves."""
    return {g.name: g.op for g in evaluate(case, dict.fromkeys(thresholds, 1.0), thresholds)}


def past(threshold: float, op: str) -> float:
    """A value just past ``threshold`` in the failing direction."""
    if threshold == 0.0:
        return math.nextafter(0.0, -1.0) if op == ">=" else math.nextafter(0.0, 1.0)
    return threshold * STEP if op == "<=" else threshold / STEP


def inside(threshold: float, op: str) -> float:
    """A value just inside ``threshold``."""
    return threshold / STEP if op == "<=" else threshold * STEP


def base_values(case: str, size: str, thresholds: dict, op: dict, integrator: str) -> dict:
    """The case's measured gate values (inside values where none is recorded)."""
    cal = load_calibration(case, size, integrator)
    out = {name: inside(t, op[name]) for name, t in thresholds.items()}
    out.update({name: mv for name, (mv, _) in cal.items() if name in out})
    if "peak_rho_min" in out:  # one measurement behind two gates
        out["peak_rho_max"] = out["peak_rho_min"]
    return out


def failing(rows) -> set:
    return {g.name for g in rows if not g.passed}


@pytest.mark.parametrize("integrator", INTEGRATORS)
@pytest.mark.parametrize("size", SIZES)
@pytest.mark.parametrize("engine", ENGINES)
@pytest.mark.parametrize("case", CASES)
def test_every_gate_bites_just_past_its_threshold(case, engine, size, integrator):
    thresholds = load_thresholds(case, engine=engine, size=size, integrator=integrator)
    op = ops(case, thresholds)
    assert set(op) == set(thresholds), "every threshold has a gate and every gate a threshold"
    values = base_values(case, size, thresholds, op, integrator)
    assert failing(evaluate(case, values, thresholds)) == set(), "the measured values pass"
    for name in thresholds:
        for value, expect in ((past(thresholds[name], op[name]), {name}),
                              (inside(thresholds[name], op[name]), set())):
            moved = dict(values)
            # peak_rho_min and peak_rho_max read one measurement: move both.
            moved.update({k: value for k in SOURCE if name in SOURCE and k in moved})
            moved[name] = value
            got = failing(evaluate(case, moved, thresholds))
            assert got == expect, f"{case} ({engine}, {size}) {name} at {value:.6g}: {got}"


@pytest.mark.parametrize("integrator", INTEGRATORS)
@pytest.mark.parametrize("case", CASES)
def test_every_gate_has_a_calibration(case, integrator):
    thresholds = load_thresholds(case, size="ci", integrator=integrator)
    cal = load_calibration(case, "ci", integrator)
    assert set(cal) == set(thresholds), f"{case}: [measured] and thresholds differ"
    assert all(margin >= 1.0 for _, margin in cal.values())


@pytest.mark.parametrize("integrator", INTEGRATORS)
@pytest.mark.parametrize("size", SIZES)
@pytest.mark.parametrize("engine", ENGINES)
@pytest.mark.parametrize("case", CASES)
def test_thresholds_within_documented_margin(case, engine, size, integrator):
    thresholds = load_thresholds(case, engine=engine, size=size, integrator=integrator)
    op = ops(case, thresholds)
    loose = []
    for name, (measured, margin) in load_calibration(case, size, integrator).items():
        if not within_margin(thresholds[name], measured, margin, op[name]):
            loose.append(f"{name}: threshold {thresholds[name]:.4g} {op[name]} measured "
                         f"{measured:.4g}, margin {margin:.3g}")
    assert not loose, f"{case} ({engine}, {size}): " + "; ".join(loose)


@pytest.mark.parametrize("integrator", INTEGRATORS)
@pytest.mark.parametrize("case", CASES)
def test_ten_fold_loosening_is_caught(case, integrator):
    """The margin check itself: every threshold loosened 10x falls outside its margin."""
    thresholds = load_thresholds(case, size="ci", integrator=integrator)
    op = ops(case, thresholds)
    for name, (measured, margin) in load_calibration(case, "ci", integrator).items():
        t = thresholds[name]
        loose = (t * 10 if t else 1e-300) if op[name] == "<=" else t / 10
        assert within_margin(t, measured, margin, op[name]), name
        assert not within_margin(loose, measured, margin, op[name]), name
