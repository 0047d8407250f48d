from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from services.dataio.synthetic import min_jerk
from services.evaluation.predict_eval import as_json, evaluate, load_trials

pytestmark = pytest.mark.unit


def reach_csv(path: Path) -> Path:
    t = np.arange(0, 4.0, 1 / 34)
    s, _ = min_jerk((t - 1.5) / 1.2)
    x = np.array([0.2, -0.3, 0.1]) + np.outer(s, [0.5, -0.4, 0.2])
    x += np.random.default_rng(3).normal(0, 0.001, x.shape)
    rows = ["t,hand_x,hand_y,hand_z"] + [
        f"{ti:.5f},{a:.6f},{b:.6f},{c:.6f}" for ti, (a, b, c) in zip(t, x, strict=True)
    ]
    path.write_text("\n".join(rows) + "\n")
    return path


def test_predict_eval_scores_models_against_the_recorded_future(tmp_path: Path) -> None:
    trials = load_trials([reach_csv(tmp_path / "reach.csv")])
    results = {r.model: r for r in evaluate(trials, ["cgp", "none"], 2.0, [0.15])}
    assert results["cgp"].rmse_m < 0.8 * results["none"].rmse_m
    assert results["none"].horizon_s == pytest.approx(0.3) and results["none"].n > 90
    doc = json.loads(json.dumps(as_json(list(results.values()), "cgp")))
    assert doc["default_model"] == "cgp"
    assert set(doc["results"][0]) >= {
        "model",
        "window_s",
        "horizon_frac",
        "horizon_s",
        "rmse_m",
        "mape_pct",
        "n",
    }


def test_hold_has_zero_error_on_a_still_hand(tmp_path: Path) -> None:
    path = tmp_path / "still.csv"
    path.write_text("t,hand_x,hand_y,hand_z\n" + "".join(f"{k / 34:.5f},0.3,0.2,0.1\n" for k in range(60)))
    [r] = evaluate(load_trials([path]), ["none"], 1.0, [0.1])
    assert r.rmse_m == 0.0 and r.mape_pct == 0.0
