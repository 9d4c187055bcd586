"""The study's intervals, gaps and budgets against closed forms (locmap.study.intervals)."""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest
from sklearn.metrics import roc_auc_score

from locmap.study.intervals import (
    ATE_FLOOR_M,
    auc_matrix,
    auc_resampled,
    fit_budget,
    fit_slopes,
    study_intervals,
)
from locmap.study.stages import load_predictions, save_predictions


def test_auc_matrix_equals_sklearn_with_ties_and_masks():
    rng = np.random.default_rng(3)
    y = rng.random((20, 60)) < 0.7
    s = np.round(rng.normal(size=(20, 60)) + y, 1)  # rounded: many ties
    got = auc_matrix(y, s)
    want = [roc_auc_score(y[i], s[i]) for i in range(20)]
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-12)
    # NaN scores are left out of their row
    s2 = s.copy()
    s2[:, :15] = np.nan
    want2 = [roc_auc_score(y[i, 15:], s[i, 15:]) for i in range(20)]
    np.testing.assert_allclose(auc_matrix(y, s2), want2, rtol=0, atol=1e-12)
    # one class only: NaN
    assert np.isnan(auc_matrix(np.ones((1, 5), bool), np.arange(5.0)[None]))[0]


@pytest.mark.parametrize("masked", [False, True])
def test_auc_resampled_is_auc_matrix_of_the_resamples_bit_for_bit(masked):
    rng = np.random.default_rng(4)
    for _ in range(50):
        n, b = int(rng.integers(1, 50)), int(rng.integers(1, 30))
        y = rng.random(n) < rng.random()
        s = np.round(rng.normal(size=n) + y, int(rng.integers(0, 3)))  # ties
        s[rng.random(n) < 0.1] = np.nan  # strips the map did not score
        valid = rng.random(n) < 0.7 if masked else None
        idx = rng.integers(0, n, size=(b, n))
        m = np.ones((b, n), bool) if valid is None else valid[idx]
        want = auc_matrix(y[idx], np.where(m, s[idx], np.nan))
        np.testing.assert_array_equal(auc_resampled(y, s, idx, valid), want)
    # the identity draw is the plain AUC; one class or nothing valid: NaN
    y = rng.random(40) < 0.5
    s = rng.normal(size=40)
    assert auc_resampled(y, s, np.arange(40)[None])[0] == pytest.approx(roc_auc_score(y, s))
    assert np.isnan(auc_resampled(np.ones(5, bool), np.arange(5.0), np.arange(5)[None]))[0]
    assert np.isnan(auc_resampled(y, np.full(40, np.nan), np.arange(40)[None]))[0]


def test_fit_budget_closed_form():
    ate = np.array([0.0, 0.1, 1.0, 10.0])
    # score = 0.9 - 0.1 * log10(ATE), the 0 m point at the floor (0.01 m: 1.1)
    x = np.log10(np.maximum(ate, ATE_FLOOR_M))
    y = 0.9 - 0.1 * x
    a, b, budget = fit_budget(ate, y, 0.8)
    assert a == pytest.approx(0.9, abs=1e-12) and b == pytest.approx(-0.1, abs=1e-12)
    assert budget == pytest.approx(10.0, rel=1e-9)  # 0.9 - 0.1 * 1 = 0.8
    # not worsening: never
    assert fit_budget(ate, 0.9 + 0.0 * x, 0.8)[2] == math.inf
    # already below the level at the floor
    assert fit_budget(ate, y, 1.5)[2] == ATE_FLOOR_M
    # lower is better (a time RMSE): rising towards the level
    assert fit_budget(ate, 0.5 + 0.1 * x, 0.6, higher_is_better=False)[2] == pytest.approx(10.0)
    # fewer than two distinct ATEs: no fit
    assert math.isnan(fit_budget([0.0, 0.001], [0.9, 0.8], 0.5)[2])


def _outcomes(tmp_path, maps: dict, y, t, *, seeds=(0,), coverage=None, errors=None):
    """Fake chain outcomes.

    ``maps``: label -> (ate, {seed: {(method, fit): (pred, score, time)}}); ``errors``:
    label -> further ``timings`` (``map_rmse_m``, ``strip_rmse_m``).
    """
    test = SimpleNamespace(trial_id=np.arange(len(y)) * 3, success=y, time_s=t)
    outs = []
    for label, (ate, per_seed) in maps.items():
        for seed in seeds:
            folder = tmp_path / f"{label}-{seed}"
            folder.mkdir()
            kept = {}
            for (method, fit), (pred, score, time) in per_seed[seed].items():
                kept[f"{method}|{fit}|classification"] = {"score": score, "pred": pred}
                kept[f"{method}|{fit}|regression"] = {"time_s": time}
            save_predictions(folder / "predictions.npz", test, kept)
            cov = np.ones(len(y)) if coverage is None else coverage[label]
            np.savez(folder / "coverage.npz", trial_id=test.trial_id, measured_fraction=cov)
            outs.append(
                {
                    "key": {"world": "w", "seed": seed, "localizer": label, "family": label},
                    "timings": {"ate_rmse_m": ate, **(errors or {}).get(label, {})},
                    "predictions": [str(folder / "predictions.npz")],
                    "coverage": str(folder / "coverage.npz"),
                }
            )
    return outs


def test_predictions_round_trip(tmp_path):
    y = np.array([True, False, True])
    test = SimpleNamespace(trial_id=np.array([4, 7, 9]), success=y, time_s=np.array([5, np.nan, 6]))
    save_predictions(
        tmp_path / "p.npz", test, {"m|trained|classification": {"score": [0.1, 0.2, 0.9]}}
    )
    labels, out = load_predictions(tmp_path / "p.npz")
    assert labels["trial_id"].tolist() == [4, 7, 9] and labels["success"].tolist() == y.tolist()
    np.testing.assert_array_equal(out[("m", "trained", "classification")]["score"], [0.1, 0.2, 0.9])


def test_accuracy_interval_is_the_binomial_one(tmp_path):
    """One seed, n strips, k right: the bootstrap interval of the accuracy is the binomial
    proportion's (normal approximation, which is the bootstrap's limit)."""
    n, k = 400, 320
    y = np.ones(n, bool)
    pred = np.r_[np.ones(k), np.zeros(n - k)]
    t = np.full(n, 5.0)
    per = {0: {("cnn", "trained"): (pred, pred, t)}}
    outs = _outcomes(tmp_path, {"true-map": (0.0, per)}, y, t)
    res = study_intervals(outs, n_boot=4000, seed=1)
    row = res["rows"][0]
    p = k / n
    half = 1.959964 * math.sqrt(p * (1 - p) / n)
    assert row["accuracy"] == pytest.approx(p, abs=1e-12)
    assert row["accuracy_low"] == pytest.approx(p - half, abs=0.006)
    assert row["accuracy_high"] == pytest.approx(p + half, abs=0.006)


def test_gap_is_paired_and_equals_the_discordant_share(tmp_path):
    rng = np.random.default_rng(0)
    n = 300
    y = rng.random(n) < 0.7
    t = np.where(y, 5.0 + rng.random(n), np.nan)
    base_pred = y.astype(float)
    base_pred[:60] = 1 - base_pred[:60]  # the baseline is wrong on the first 60 strips
    cnn_pred = base_pred.copy()
    cnn_pred[:30] = y[:30]  # the CNN is right on 30 of them
    score = rng.random(n)
    tp = np.where(y, 5.5, 0.0) + rng.random(n)  # the same predicted times for both
    per = {
        0: {
            ("cnn", "trained"): (cnn_pred, score, tp),
            ("bl", "ordinary"): (base_pred, score, tp),
            ("bl", "optimal"): (y.astype(float), score, t),
        }
    }
    outs = _outcomes(tmp_path, {"true-map": (0.0, per)}, y, t)
    res = study_intervals(outs, n_boot=500)
    g = next(g for g in res["gaps"] if g["metric"] == "accuracy")
    # the optimal fit (fitted on the test part) is not a competitor
    assert g["best_baseline"] == "bl"
    assert g["gap"] == pytest.approx(30 / n, abs=1e-12)
    # paired: every replicate's gap is >= 0 (the CNN is never worse on a strip)
    assert g["gap_low"] > 0
    # identical scores: the AUC gap is exactly 0 in every replicate
    a = next(g for g in res["gaps"] if g["metric"] == "auc")
    assert a["gap"] == a["gap_low"] == a["gap_high"] == 0.0
    # equal times: ratio 1
    r = next(g for g in res["gaps"] if g["metric"] == "time_rmse_s")
    assert r["ratio"] == pytest.approx(1.0) and r["ratio_low"] == pytest.approx(1.0)


def test_seeds_average_and_budget_and_covered_strips(tmp_path):
    rng = np.random.default_rng(5)
    n = 200
    y = rng.random(n) < 0.6
    t = np.where(y, 5.0, np.nan)
    maps = {}
    # accuracy falls with the ATE: wrong on a share 0.05 + 0.1 * log10(ATE / 0.01)
    for label, ate in (("true-map", 0.0), ("ground-truth", 0.1), ("b", 1.0)):
        wrong = round(n * (0.05 + 0.1 * math.log10(max(ate, ATE_FLOOR_M) / ATE_FLOOR_M)))
        per = {}
        for seed in (0, 1, 2):
            pred = y.astype(float)
            flip = rng.permutation(n)[:wrong]
            pred[flip] = 1 - pred[flip]
            per[seed] = {("cnn", "trained"): (pred, pred + 0.01 * rng.random(n), t),
                         ("bl", "ordinary"): (np.ones(n), rng.random(n), t)}  # fmt: skip
        maps[label] = (ate, per)
    cov = {k: np.r_[np.ones(n // 2), np.zeros(n - n // 2)] for k in maps}
    outs = _outcomes(tmp_path, maps, y, t, seeds=(0, 1, 2), coverage=cov)
    res = study_intervals(outs, n_boot=300)
    rows = {(r["localizer"], r["method"]): r for r in res["rows"]}
    for label, (_ate, per) in maps.items():
        r = rows[(label, "cnn")]
        want = np.mean([np.mean((per[s][("cnn", "trained")][0] > 0.5) == y) for s in (0, 1, 2)])
        assert r["accuracy"] == pytest.approx(want, abs=1e-12)
        assert r["accuracy_low"] <= r["accuracy"] <= r["accuracy_high"]
        assert r["n_seeds"] == 3 and r["n_covered"] == n // 2
        want_cov = np.mean([np.mean(((per[s][("cnn", "trained")][0] > 0.5) == y)[: n // 2])
                            for s in (0, 1, 2)])  # fmt: skip
        assert r["accuracy_covered"] == pytest.approx(want_cov, abs=1e-12)
    # the always-positive baseline scores the positive rate: the CNN falls to it where the
    # fit 0.95 - 0.1 * log10(ATE / 0.01) reaches y.mean()
    b = next(b for b in res["budgets"] if b["metric"] == "accuracy" and b["method"] == "cnn"
             and b["target"] == "best_baseline_true_map")  # fmt: skip
    assert b["level"] == pytest.approx(y.mean())
    expect = ATE_FLOOR_M * 10 ** ((0.95 - y.mean()) / 0.1)
    assert b["budget_m"] == pytest.approx(expect, rel=0.1)
    assert b["budget_low_m"] <= b["budget_m"] <= b["budget_high_m"]
    # beside the true map, the level of the same exploration without localization error
    g = next(g for g in res["budgets"] if g["metric"] == "accuracy" and g["method"] == "cnn"
             and g["target"] == "best_baseline_ground_truth_map")  # fmt: skip
    assert g["level"] == pytest.approx(y.mean()) and g["budget_m"] == pytest.approx(b["budget_m"])
    w = res["worlds"]["w"]
    assert w["spearman_cnn_accuracy_vs_ate"] == pytest.approx(-1.0)
    assert "on the true map" in w["headline"] and "(b)" in w["headline"]


def test_fit_slopes_equal_polyfit_and_refuse_one_x():
    rng = np.random.default_rng(2)
    x, y = rng.normal(size=(30, 5)), rng.normal(size=(30, 5))
    want = [np.polyfit(x[i], y[i], 1)[0] for i in range(30)]
    np.testing.assert_allclose(fit_slopes(x, y), want, rtol=1e-10, atol=1e-12)
    assert np.isnan(fit_slopes([2.0, 2.0, 2.0], [1.0, 2.0, 3.0]))
    assert np.isnan(fit_slopes([0.0, 1.0, np.nan], [1.0, 2.0, 3.0]))


def test_curves_against_strip_and_map_rmse_closed_form(tmp_path):
    # accuracy = 0.95 - 0.01 per cm of strip RMSE exactly, the true map at 0 cm included;
    # the map RMSE is twice the strip RMSE, so its slope is half
    rng = np.random.default_rng(8)
    n = 200
    y = rng.random(n) < 0.6
    t = np.where(y, 5.0, np.nan)
    strip_cm = {"true-map": 0.0, "ground-truth": 2.0, "b": 5.0, "c": 10.0}
    ate = {"true-map": 0.0, "ground-truth": 0.0, "b": 1.0, "c": 10.0}
    maps, errors = {}, {}
    for label, x in strip_cm.items():
        pred = y.astype(float)
        flip = rng.permutation(n)[: round(n * (0.05 + 0.01 * x))]
        pred[flip] = 1 - pred[flip]
        bl = (np.ones(n), rng.random(n), t)
        per = {s: {("cnn", "trained"): (pred, pred, t), ("bl", "ordinary"): bl} for s in (0, 1)}
        maps[label] = (ate[label], per)
        errors[label] = {"strip_rmse_m": x / 100, "map_rmse_m": 2 * x / 100}
    outs = _outcomes(tmp_path, maps, y, t, seeds=(0, 1), errors=errors)
    res = study_intervals(outs, n_boot=300)
    cur = {(c["method"], c["metric"], c["axis"]): c for c in res["curves"]}
    strip = cur[("cnn", "accuracy", "strip_rmse_cm")]
    assert strip["n_maps"] == 4 and strip["x_min"] == 0.0 and strip["x_max"] == 10.0
    assert strip["slope"] == pytest.approx(-0.01, abs=1e-12)
    assert strip["intercept"] == pytest.approx(0.95, abs=1e-12)
    assert strip["slope_low"] <= -0.01 <= strip["slope_high"] < 0
    assert strip["spearman"] == pytest.approx(-1.0)
    assert cur[("cnn", "accuracy", "map_rmse_cm")]["slope"] == pytest.approx(-0.005, abs=1e-12)
    # the ATE line leaves the true map out, as the budget does
    assert cur[("cnn", "accuracy", "log10_ate_m")]["n_maps"] == 3
    # the best baseline of the true map gets its lines too
    assert ("bl", "accuracy", "strip_rmse_cm") in cur


def test_maps_with_other_test_strips_are_refused(tmp_path):
    y = np.array([True, False, True, True])
    t = np.array([5.0, np.nan, 5.0, 5.0])
    per = {0: {("cnn", "trained"): (y * 1.0, y * 1.0, t)}}
    outs = _outcomes(tmp_path, {"true-map": (0.0, per), "x": (0.5, per)}, y, t)
    other = SimpleNamespace(trial_id=np.arange(4) + 100, success=y, time_s=t)
    kept = {"cnn|trained|classification": {"score": y * 1.0, "pred": y * 1.0}}
    save_predictions(outs[1]["predictions"][0], other, kept)
    with pytest.raises(Exception, match="test strips"):
        study_intervals(outs, n_boot=100)
