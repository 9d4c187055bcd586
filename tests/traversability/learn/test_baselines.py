"""Baselines: roughness indicator on analytic surfaces, closed-form calibration, thresholds."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from sklearn.base import clone

from locmap.errors import ConfigError, InputError
from traversability.data.dataset import RESOLUTION, stratified_split
from traversability.learn.baselines import (
    LinearCalibration,
    ThresholdClassifier,
    _best_threshold,
    fit_linear_calibration,
    make_baseline,
    run_baselines,
)
from traversability.learn.features import (
    RoughnessParams,
    height_feature,
    local_terrain,
    roughness_indicator,
    upd_features,
)

from .._data import small_strips

X = (np.arange(80) + 0.5) * RESOLUTION
Y = (np.arange(170) + 0.5) * RESOLUTION


def _plane(a, b, c=3.0):
    return (a * X[None, :] + b * Y[:, None] + c).astype(np.float32)


@pytest.mark.parametrize(("a", "b"), [(0.0, 0.0), (0.2, -0.35), (-0.5, 0.8)])
def test_roughness_of_a_plane_is_zero_with_its_roll_and_pitch(a, b):
    z = _plane(a, b)[None]
    t = local_terrain(z)
    assert t["rows"].tolist() == list(range(20, 151, 10)) and t["cols"].tolist() == [
        20,
        30,
        40,
        50,
        60,
    ]
    assert np.nanmax(np.abs(t["roughness_m"])) < 1e-4
    np.testing.assert_allclose(t["roll_deg"], np.degrees(np.arctan(a)), atol=1e-3)
    np.testing.assert_allclose(t["pitch_deg"], np.degrees(np.arctan(b)), atol=1e-3)
    assert roughness_indicator(z)[0] < 1e-4


def test_roughness_with_unknown_cells_and_a_step():
    z = _plane(0.1, 0.2)
    z[60:70, 30:50] = np.nan
    assert roughness_indicator(z[None])[0] < 1e-4
    step = _plane(0.0, 0.0)
    step[100:, :] += 0.4  # a 0.4 m ledge across the strip
    t = local_terrain(step[None])
    # the sample on the ledge's edge sees a plane through both levels: residual near 0.2 m
    assert 0.1 < t["roughness_m"][0, 8, 2] < 0.4  # row 100
    assert t["roughness_m"][0, 2, 2] < 1e-4  # row 40: flat around
    unsafe = RoughnessParams(roughness_max_m=0.05)
    assert roughness_indicator(step[None], unsafe)[0] == 0.05
    with pytest.raises(ConfigError):
        RoughnessParams(sample_step=0).validate()


def test_upd_features_of_a_plane():
    f = upd_features(_plane(0.3, -0.2)[None])
    np.testing.assert_allclose(
        f[0], [np.degrees(np.arctan(0.3)), np.degrees(np.arctan(-0.2)), 0], atol=1e-3
    )


def test_height_feature_is_relative_to_the_start():
    z = _plane(0.0, 0.0, c=12.0)
    z[100, 40] += 0.7  # inside the swept area
    z[5, 40] += 5.0  # behind the rover: ignored
    assert height_feature(z[None], "max")[0] == pytest.approx(0.7, abs=1e-5)
    assert 0 < height_feature(z[None], "mean")[0] < 0.01


def test_linear_calibration_equals_numpy_least_squares():
    rng = np.random.default_rng(0)
    y = rng.normal(size=200)
    t = 3.0 * y + 1.0 + rng.normal(scale=0.3, size=200)
    a, b = fit_linear_calibration(y, t)
    (a_np, b_np), *_ = np.linalg.lstsq(np.c_[y, np.ones_like(y)], t, rcond=None)
    assert a == pytest.approx(a_np, rel=1e-10) and b == pytest.approx(b_np, rel=1e-10)
    assert fit_linear_calibration(np.ones(5), np.arange(5.0)) == (0.0, 2.0)
    est = LinearCalibration(feature="roughness").fit(y, t)
    np.testing.assert_allclose(est.predict(y), a * y + b)


def test_threshold_search_matches_brute_force():
    rng = np.random.default_rng(1)
    for _ in range(20):
        f = np.round(rng.normal(size=40), 1)  # ties included
        y = rng.random(40) < 0.6
        _, _, acc = _best_threshold(f, y)
        cands = np.concatenate([f - 1e-9, f + 1e-9, [f.min() - 1, f.max() + 1]])
        brute = max(
            ((s * f <= s * c) == y).mean() if s == 1 else ((f >= c) == y).mean()
            for s, c in itertools.product((1, -1), cands)
        )
        assert acc == pytest.approx(brute)
        est = ThresholdClassifier(feature="max-height").fit(f, y)
        assert (est.predict(f) == y).mean() == pytest.approx(acc)


def test_threshold_classifier_direction():
    f = np.array([0.1, 0.2, 0.3, 0.7, 0.8])
    low_ok = ThresholdClassifier(feature="roughness").fit(f, f < 0.5)
    assert low_ok.sign_ == 1 and 0.3 < low_ok.threshold_ < 0.7
    high_ok = ThresholdClassifier(feature="roughness").fit(f, f > 0.5)
    assert high_ok.sign_ == -1 and list(high_ok.predict(f)) == [False, False, False, True, True]
    assert clone(low_ok).get_params() == {"feature": "roughness", "roughness_params": None}
    with pytest.raises(InputError):
        low_ok.predict(np.zeros((3, 2)))


def test_run_baselines_optimal_bounds_ordinary():
    ds = small_strips()
    tr, te = stratified_split(ds, 0.25, seed=0)
    rows = run_baselines(
        ds.subset(tr), ds.subset(te), methods=("max-height", "roughness", "upd"), upd_max_iter=5
    )
    assert len(rows) == 3 * 2 * 2
    by = {(r["model"], r["fit"], r["task"]): r for r in rows}
    for m in ("max-height", "roughness"):
        # fitted on the test set itself, a threshold / least-squares line cannot do worse there
        assert (
            by[m, "optimal", "classification"]["accuracy"]
            >= by[m, "ordinary", "classification"]["accuracy"]
        )
        assert (
            by[m, "optimal", "regression"]["rmse_s"]
            <= by[m, "ordinary", "regression"]["rmse_s"] + 1e-12
        )
        assert (
            by[m, "optimal", "classification"]["accuracy"]
            >= by[m, "optimal", "classification"]["positive_rate"]
        )
    r = by["upd", "ordinary", "classification"]
    assert 0 <= r["accuracy"] <= 1 and r["strips_per_s"] > 0 and np.isfinite(r["auc"])
    assert make_baseline("upd", "regress").__class__.__name__ == "UPDRegressor"
    with pytest.raises(ConfigError):
        make_baseline("nope", "classification")
