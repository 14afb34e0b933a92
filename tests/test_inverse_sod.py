"""The worked inverse problem: validation/inverse_sod.py converges (~1 min: slow)."""

import importlib.util
import json
from pathlib import Path

import pytest

SCRIPT = Path(__file__).resolve().parents[1] / "validation" / "inverse_sod.py"


@pytest.mark.slow
@pytest.mark.xdist_group("inverse_sod")
def test_inverse_sod_recovers_left_pressure_within_one_percent(tmp_path):
    spec = importlib.util.spec_from_file_location("inverse_sod", SCRIPT)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    assert mod.main(["--out", str(tmp_path), "--max-iter", "25"]) == 0
    report = json.loads((tmp_path / "inverse_sod.json").read_text())
    history = report["history"]
    assert history[0]["P_L"] == pytest.approx(0.8)
    assert abs(history[-1]["P_L"] - 1.0) <= 0.01
    assert report["result"]["converged_within_1_percent"]
    assert history[-1]["loss"] < 1e-4 * history[0]["loss"]
    # Gradient descent: the loss never increases.
    assert all(b["loss"] <= a["loss"] for a, b in zip(history, history[1:]))
    assert (tmp_path / "inverse_sod.png").stat().st_size > 10_000
