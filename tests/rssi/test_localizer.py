"""The rssi-* localizers: the Localizer contract, fusion with odometry, model files."""

from __future__ import annotations

import numpy as np
import pytest

from locmap import SensorNoise, ate, make_localizer, run_localizer
from locmap.errors import ConfigError, DatasetFormatError, InputError
from locmap.localization import initial_estimate
from locmap.testing import check_localizer, make_synthetic_log
from rssi.conventional import MultilaterationRegressor, multilaterate
from rssi.datasets import synthetic_fingerprints
from rssi.fixes import train_fix_model
from rssi.localizer import RSSILocalizer
from rssi.model_files import load_fix_model, save_fix_model

from .conftest import FACTORIES


@pytest.fixture(scope="module")
def drifting_log():
    """600 steps inside the surveyed square, with odometry noisy enough to drift ~2 m."""
    noise = SensorNoise(odom_xy_per_m=0.05, odom_yaw_per_m=0.05, odom_yaw_per_rad=0.1)
    return make_synthetic_log(seed=2, n_steps=600, noise=noise)


@pytest.mark.parametrize("name", sorted(FACTORIES))
def test_check_localizer(name, rssi_registered):
    result = check_localizer(name)
    assert result["name"] == name and not result["uses_truth"]
    assert np.isfinite(result["ate_m"])


@pytest.mark.parametrize("name", sorted(FACTORIES))
def test_rssi_fixes_reduce_the_dead_reckoning_error(name, rssi_registered, drifting_log):
    log = drifting_log
    truth = log.truth_trajectory()
    dr, _ = run_localizer(log, make_localizer("dead-reckoning", log=log), seed=0)
    loc = make_localizer(name, log=log)
    traj, covs = run_localizer(log, loc, seed=0)
    dr_ate, rssi_ate = ate(dr, truth).rmse, ate(traj, truth).rmse
    assert dr_ate > 1.5  # the odometry alone drifts
    assert rssi_ate < 0.7 * dr_ate, f"{name}: ATE {rssi_ate:.2f} m vs dead reckoning {dr_ate:.2f}"
    assert loc.n_fixes > 0.9 * log.n_steps
    # bounded uncertainty instead of dead reckoning's growing one
    assert np.trace(covs[-1][:2, :2]) < 4.0 * np.trace(loc.model.cov)


def test_fix_covariance_comes_from_held_out_error():
    log = make_synthetic_log(seed=1, n_steps=120)
    model = train_fix_model("elm", (log.survey_xy, log.survey_rssi_dbm), params={"n_hidden": 60})
    assert np.all(np.linalg.eigvalsh(model.cov) > 0)
    assert np.trace(model.cov) == pytest.approx(model.holdout_rmse_m**2, rel=1e-3)
    # the held-out error is larger than the training error (it is not the training fit)
    xy, ok = model.fixes(log.survey_rssi_dbm)
    train_like = np.sqrt(np.mean(np.sum((xy[ok] - log.survey_xy[ok]) ** 2, axis=1)))
    assert model.holdout_rmse_m > train_like


@pytest.mark.parametrize("method", ["elm", "epfpg", "bp", "knn", "multilateration"])
def test_saved_model_gives_the_same_run(tmp_path, rssi_registered, method):
    log = make_synthetic_log(seed=1, n_steps=120)
    name = f"rssi-{method}"
    params = {"n_particles": 20, "max_iter": 10} if method == "epfpg" else {}
    if method == "bp":
        params = {"max_iter": 10}
    trained = make_localizer(name, log=log, **params)
    path = trained.save_model(tmp_path / f"{method}.npz")
    with np.load(path, allow_pickle=False) as data:  # plain arrays, no pickle
        assert "header" in data.files
    loaded = make_localizer(name, model_path=str(path), noise=log.noise)
    assert np.array_equal(loaded.model.cov, trained.model.cov)
    a, ca = run_localizer(log, trained, seed=0)
    b, cb = run_localizer(log, loaded, seed=0)
    assert a.equals(b) and np.array_equal(ca, cb)


def test_loading_errors(tmp_path):
    log = make_synthetic_log(seed=1, n_steps=30)
    with pytest.raises(DatasetFormatError, match="no such model file"):
        load_fix_model(tmp_path / "none.npz")
    model = train_fix_model("knn", (log.survey_xy, log.survey_rssi_dbm))
    path = save_fix_model(model, tmp_path / "knn.npz")
    with pytest.raises(ConfigError, match="holds a 'knn' model"):
        RSSILocalizer("elm", model_path=path)
    np.savez(tmp_path / "other.npz", header=np.asarray('{"kind": "something"}'))
    with pytest.raises(DatasetFormatError, match="not an RSSI fix model"):
        load_fix_model(tmp_path / "other.npz")


def test_configuration_errors():
    log = make_synthetic_log(seed=1, n_steps=30)
    with pytest.raises(ConfigError, match="needs a fingerprint survey"):
        RSSILocalizer("elm")
    with pytest.raises(ConfigError, match="unknown RSSI method"):
        RSSILocalizer("svm", survey=(log.survey_xy, log.survey_rssi_dbm))
    with pytest.raises(ConfigError, match="anchor positions"):
        RSSILocalizer("multilateration", survey=(log.survey_xy, log.survey_rssi_dbm))
    with pytest.raises(InputError, match="anchors"):
        RSSILocalizer("elm", survey=(log.survey_xy, log.survey_rssi_dbm), anchors=np.zeros((3, 3)))
    with pytest.raises(ConfigError, match="n_hidden"):
        RSSILocalizer("elm", survey=(log.survey_xy, log.survey_rssi_dbm), params={"n_hidden": 0})


def test_steps_without_readings_only_predict(rssi_registered):
    log = make_synthetic_log(seed=1, n_steps=120)
    loc = make_localizer("rssi-elm", log=log)
    # an uncertain start, so that the fixes (a few metres each) matter within 120 steps
    start = initial_estimate(log, cov=np.diag([4.0, 4.0, 0.01]))
    _, covs_all = run_localizer(log, loc, seed=0, initial=start)
    log.rssi_dbm[40:80] = np.nan  # nothing heard for 4 s
    _, covs_gap = run_localizer(log, loc, seed=0, initial=start)
    assert loc.n_fixes + loc.n_rejected == 80
    area_all = covs_all[:, 0, 0] + covs_all[:, 1, 1]
    area_gap = covs_gap[:, 0, 0] + covs_gap[:, 1, 1]
    assert np.array_equal(area_gap[:40], area_all[:40])
    assert np.all(np.diff(area_gap[40:80]) > 0)  # pure prediction: grows every step
    excess = area_gap - area_all
    assert excess[79] > 0.1 * area_all[79]
    assert excess[119] < 0.5 * excess[79]  # the fixes pull it back once they return
    assert area_all[119] < 0.2 * area_all[0]  # and they shrink the start's uncertainty


def test_multilateration_is_exact_without_noise():
    anchors = np.array([[0.0, 0.0, 3.0], [20.0, 0.0, 3.0], [0.0, 15.0, 3.0], [20.0, 15.0, 2.0]])
    rng = np.random.default_rng(0)
    pos = rng.uniform([1, 1], [19, 14], size=(50, 2))
    X, _ = synthetic_fingerprints(anchors, pos, noise_db=0.0, sensitivity_dbm=-np.inf)
    est = MultilaterationRegressor(anchors=anchors, p0_dbm=-30.0, exponent=2.0).fit(X, pos)
    # the path-loss model is recovered from the readings at known positions ...
    assert est.p0_dbm_ == pytest.approx(-40.0, abs=1e-9)
    assert est.exponent_ == pytest.approx(2.5, abs=1e-9)
    # ... and the positions by least squares
    assert np.allclose(est.predict(X), pos, atol=1e-6)
    X[:5, 1:] = np.nan  # only one anchor heard: no fix
    ok = est.positions_ok(X)
    assert not ok[:5].any() and ok[5:].all()
    assert np.allclose(est.predict(X)[:5], pos.mean(axis=0))


def test_multilaterate_needs_three_non_collinear_anchors():
    anchors = np.array([[0.0, 0.0], [1.0, 0.0], [2.0, 0.0]])
    r = np.linalg.norm(np.array([[1.0, 2.0]])[:, None] - anchors[None], axis=2)
    assert np.all(np.isnan(multilaterate(r, anchors)))  # collinear: mirror ambiguity
    anchors[2] = (0.0, 3.0)
    r = np.linalg.norm(np.array([[1.0, 2.0]])[:, None] - anchors[None], axis=2)
    assert np.allclose(multilaterate(r, anchors), [[1.0, 2.0]])


def test_a_lost_filter_reacquires_after_rejected_fixes(rssi_registered):
    from locmap.localization import PoseEstimate
    from rssi.localizer import rssi_elm

    log = make_synthetic_log(seed=1, n_steps=120)
    survey = (log.survey_xy, log.survey_rssi_dbm)
    true0 = initial_estimate(log)
    wrong = PoseEstimate(true0.x + 8.0, true0.y, true0.yaw, np.diag([1e-4, 1e-4, 1e-6]))
    final_err = {}
    for after in (20, 10_000):
        loc = rssi_elm(survey=survey, noise=log.noise)
        loc.reacquire_after = after
        traj, _ = run_localizer(log, loc, seed=0, initial=wrong)
        final_err[after] = np.linalg.norm(traj.xyz[-1, :2] - log.truth_xyz[-1, :2])
        assert loc.n_rejected >= 20
        assert loc.n_reacquired == (after == 20)
    assert final_err[10_000] > 7.0  # never accepts a fix: stays 8 m off
    assert final_err[20] < 3.0  # accepts one after 20 rejections and recovers
