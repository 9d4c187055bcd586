"""Report: metrics against hand-computed values, tables and figures."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from traversability.learn.report import (
    classification_metrics,
    format_markdown,
    regression_metrics,
    write_report,
)


def test_classification_metrics_by_hand():
    y = np.array([1, 1, 1, 1, 1, 1, 0, 0, 0, 0], bool)
    score = np.array([0.9, 0.8, 0.7, 0.6, 0.4, 0.95, 0.3, 0.65, 0.2, 0.1])
    m = classification_metrics(y, score)
    # predictions (> 0.5): TP = 5, FN = 1, FP = 1, TN = 3
    assert m["confusion"] == [[3, 1], [1, 5]]
    assert m["accuracy"] == pytest.approx(0.8)
    assert m["balanced_accuracy"] == pytest.approx(0.5 * (5 / 6 + 3 / 4))
    # AUC: fraction of (positive, negative) pairs ranked correctly
    pairs = [(p, n) for p in score[y] for n in score[~y]]
    assert m["auc"] == pytest.approx(np.mean([p > n for p, n in pairs]))
    assert m["positive_rate"] == pytest.approx(0.6) and m["n"] == 10
    one = classification_metrics(np.ones(4, bool), np.array([0.2, 0.9, 0.8, 0.7]))
    assert math.isnan(one["auc"]) and one["accuracy"] == 0.75
    # decision values (not probabilities) are cut at 0
    assert classification_metrics(y, score - 0.5)["confusion"] == m["confusion"]


def test_regression_metrics_by_hand():
    m = regression_metrics([4.0, 5.0, 6.0], [4.5, 5.0, 4.0])
    assert m["rmse_s"] == pytest.approx(np.sqrt((0.25 + 0 + 4) / 3))
    assert m["mae_s"] == pytest.approx(2.5 / 3)
    assert m["rmse_mean_s"] == pytest.approx(np.std([4.0, 5.0, 6.0]))


def test_write_report(tmp_path):
    rows = [
        {
            "model": "compact",
            "kind": "cnn",
            "fit": "trained",
            "task": "classification",
            **classification_metrics([1, 0, 1], [0.9, 0.2, 0.4]),
            "flops": 2e7,
            "params": 1000,
            "strips_per_s": 3000.0,
        },
        {
            "model": "compact",
            "kind": "cnn",
            "fit": "trained",
            "task": "regression",
            **regression_metrics([4.0, 5.0], [4.2, 5.1]),
        },
        {
            "model": "roughness",
            "kind": "baseline",
            "fit": "optimal",
            "task": "classification",
            **classification_metrics([1, 0, 1], [1.0, 0.0, 1.0]),
        },
    ]
    paths = write_report(rows, tmp_path, meta={"dataset": "x"})
    assert {"json", "markdown", "accuracy_png", "rmse_png", "confusion_png"} <= set(paths)
    for key in ("accuracy_png", "rmse_png", "confusion_png"):
        assert paths[key].read_bytes()[:4] == b"\x89PNG"
    data = json.loads(paths["json"].read_text())
    assert data["meta"] == {"dataset": "x"} and len(data["rows"]) == 3
    md = format_markdown(rows)
    lines = md.strip().splitlines()
    assert len(lines) == 2 + 2  # header, separator, one line per (model, fit)
    assert "| compact | trained | 66.67 |" in md and "| 0.158 |" in md and "| 3000 |" in md
