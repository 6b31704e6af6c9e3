"""`odv-ilc sensitivity`: the JSON shape, coverage of every estimate, the baseline row against the
reproduction, the outputs; and the calibration script's machinery."""

from __future__ import annotations

import importlib.util
import json
import sys
from pathlib import Path

import numpy as np
import pytest

from baselines import cli, reproduce, sensitivity
from odv_env.params import estimated_fields

_CALIBRATE = Path(__file__).resolve().parents[2] / "scripts" / "calibrate.py"
_spec = importlib.util.spec_from_file_location("calibrate", _CALIBRATE)
calibrate = importlib.util.module_from_spec(_spec)
sys.modules["calibrate"] = calibrate  # dataclasses look their module up while the script loads
_spec.loader.exec_module(calibrate)


@pytest.fixture(scope="module")
def document(tmp_path_factory):
    out = tmp_path_factory.mktemp("sensitivity")
    import contextlib
    import io

    stdout, stderr = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(stdout), contextlib.redirect_stderr(stderr):
        assert cli.main(["sensitivity", "--json", "--iterations", "1", "--out", str(out)]) == 0
    return {"json": json.loads(stdout.getvalue()), "stderr": stderr.getvalue(), "out": out}


def test_sensitivity_json_has_the_fixed_shape(document):
    rows = document["json"]["rows"]
    for row in rows:
        assert {"parameter", "factor", "sigma0", "ratio5"} <= set(row)
        assert set(row["sigma0"]) == set(row["ratio5"]) == {"x", "y", "theta_deg"}
        assert all(np.isfinite(v) and v > 0 for part in ("sigma0", "ratio5") for v in row[part].values())
    assert "it/s" not in document["stderr"] and "pass/s" not in document["stderr"]  # no progress bar with --json
    for name in ("sensitivity.json", "sensitivity.md", "tornado_x.png", "tornado_y.png", "tornado_theta.png"):
        assert (document["out"] / name).stat().st_size > 0


def test_sensitivity_covers_every_estimate_down_and_up_and_the_noise_models(document):
    rows = document["json"]["rows"]
    varied = {}
    for row in rows:
        varied.setdefault(row["parameter"], set()).add(row["factor"])
    for path in estimated_fields():
        expected = set(sensitivity.DISCRETE_FACTORS.get(path, sensitivity.FACTORS))
        assert varied[path] == expected, path
    assert varied["sensor.model"] == {1.0} and varied["baseline"] == {1.0}
    markov = [r for r in rows if r["parameter"].startswith("sensor.markov")]
    assert markov and all(r["model"] == "gauss-markov" for r in markov)


def test_the_baseline_row_is_the_reproduction(document):
    result = reproduce.run_ilc(reproduce.odv_env.zpath(), reproduce.ilc.PaperRule(), 1, 0)[0]
    sigma = np.array(result.sigma)
    base = next(r for r in document["json"]["rows"] if r["parameter"] == "baseline")
    np.testing.assert_allclose([base["sigma0"][k] for k in ("x", "y")], sigma[0, :2], rtol=1e-12)
    assert base["ratio5"]["x"] == pytest.approx(sigma[1, 0] / sigma[0, 0], rel=1e-12)


def test_the_ranked_table_orders_by_effect(document):
    entries = sensitivity.ranked(document["json"])
    scores = [e["score"] for e in entries]
    assert scores == sorted(scores, reverse=True)
    assert "| 1 |" in sensitivity.markdown(document["json"])


def test_calibration_goal_check_and_residuals():
    table = calibrate.TABLE_1
    assert calibrate.goal(table)["met"] and calibrate.weighted_cost(table) == 0.0
    worse = table.copy()
    worse[0, 0] *= 1.2  # iteration 0 of x 20 % high, and its ratio lower
    g = calibrate.goal(worse)
    assert not g["met"] and not g["iteration0_ok"]["x"] and g["iteration0_ok"]["y"]
    values = np.array([f.value(calibrate.SimConfig()) for f in calibrate.FREE])
    assert calibrate.configure(values) == calibrate.SimConfig()  # the defaults are a point of the fit's space
    for f, v in zip(calibrate.FREE, values):
        assert f.low <= v <= f.high, f.name  # and inside the plausible ranges


def test_calibration_script_runs_and_writes_its_report(tmp_path):
    doc = calibrate.main(["--seeds", "0", "--samples", "2", "--max-nfev", "1", "--out", str(tmp_path),
                          "--no-progress"])
    assert len(doc["parameters"]) == len(calibrate.FREE) and np.shape(doc["residual"]) == (6, 3)
    assert json.loads((tmp_path / "calibration.json").read_text())["cost"] == pytest.approx(doc["cost"])
    assert "Goal" in (tmp_path / "calibration.md").read_text()
