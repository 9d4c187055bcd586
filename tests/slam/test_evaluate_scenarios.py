"""Map scoring and the benchmark scenarios."""

from __future__ import annotations

import numpy as np
import pytest

from locmap.geometry import se2_relative
from locmap.localization import run_localizer
from locmap.localizers import DeadReckoning
from locmap.metrics import ate, chi2_bounds
from slam.evaluate import landmark_errors, observed_landmarks, score_run
from slam.scenarios import (
    FASTSLAM_LANDMARKS,
    PYTHONROBOTICS_LANDMARKS,
    fastslam_log,
    fastslam_noise,
    large_loop_log,
    pythonrobotics_log,
    pythonrobotics_noise,
)


def test_landmark_errors_counts_duplicates_and_clutter():
    true = np.array([[0.0, 0.0], [10.0, 0.0], [0.0, 10.0]])
    est = np.array([[0.1, 0.0], [0.0, 0.2], [10.0, 0.3], [50.0, 50.0]])  # a duplicate, clutter
    m = landmark_errors(est, true, match_radius_m=1.0)
    assert (m.n_estimated, m.n_matched, m.n_spurious, m.n_true) == (4, 2, 2, 3)
    assert m.rmse_m == pytest.approx(np.sqrt((0.1**2 + 0.3**2) / 2))
    assert m.spurious_fraction == pytest.approx(2 / 3)


def test_landmark_errors_scores_a_3d_map_on_x_y():
    true = np.array([[0.0, 0.0, 1.0], [10.0, 0.0, -1.0]])
    est = np.array([[0.1, 0.0, 5.0], [10.0, 0.2, 0.0]])
    m = landmark_errors(est, true)
    assert (m.n_matched, m.n_spurious) == (2, 0)
    assert m.rmse_m == pytest.approx(np.sqrt((0.1**2 + 0.2**2) / 2))
    assert landmark_errors(est, true[:, :2]) == m


def test_landmark_errors_empty_map():
    m = landmark_errors(np.zeros((0, 2)), np.ones((3, 2)))
    assert m.n_matched == 0 and np.isnan(m.rmse_m)


def test_pythonrobotics_noiseless_log_is_exact():
    log = pythonrobotics_log(0, noiseless=True)
    assert log.n_steps == 501
    truth = log.truth_trajectory().se2
    np.testing.assert_allclose(log.odom_delta[1:], se2_relative(truth[:-1], truth[1:]), atol=1e-12)
    np.testing.assert_allclose(log.odom_delta[1], [0.1, 0.0, 0.01], atol=1e-12)
    s, i = log.landmarks.step, log.landmarks.id
    d = np.linalg.norm(PYTHONROBOTICS_LANDMARKS[i] - truth[s, :2], axis=1)
    np.testing.assert_allclose(log.landmarks.range_m, d, atol=1e-12)
    assert np.all(d <= 20.0)


def _odom_residuals(logs):
    """Odometry minus the true increments, over the logs' steps 1.. ``(M, 3)``, and the stds."""
    res, std = [], []
    for log in logs:
        truth = log.truth_trajectory().se2
        u = se2_relative(truth[:-1], truth[1:])
        res.append(log.odom_delta[1:] - u)
        std.append(log.noise.odom_std(u))
    return np.concatenate(res), np.concatenate(std)


def test_pythonrobotics_noise_follows_its_model():
    """No lateral odometry noise (as PythonRobotics); forward and yaw are standard normal."""
    logs = [pythonrobotics_log(s) for s in range(4)]
    assert all(np.all(log.odom_delta[:, 1] == 0) for log in logs)
    e, std = _odom_residuals(logs)
    assert np.all(std[:, 1] == 0)
    z = e[:, [0, 2]] / std[:, [0, 2]]
    lo, hi = chi2_bounds(2, z.shape[0])
    assert lo <= np.mean(np.sum(z**2, axis=1)) <= hi
    np.testing.assert_allclose(std[0], [0.1, 0.0, np.deg2rad(1.0)])


def test_lateral_noise_option_draws_it_with_the_forward_std():
    e, std = _odom_residuals([pythonrobotics_log(s, lateral_noise=True) for s in range(4)])
    np.testing.assert_array_equal(std[:, 1], std[:, 0])
    z = e / std
    lo, hi = chi2_bounds(3, z.shape[0])
    assert lo <= np.mean(np.sum(z**2, axis=1)) <= hi
    assert pythonrobotics_noise(lateral=True).odom_lateral_per_m is None


def test_first_observation_comes_after_the_first_move_unless_asked():
    log = pythonrobotics_log(0)
    assert log.landmarks.step.min() == 1
    assert log.config["observe_at_start"] is False
    at0 = pythonrobotics_log(0, observe_at_start=True)
    k0 = int(np.sum(np.linalg.norm(PYTHONROBOTICS_LANDMARKS, axis=1) <= 20.0))
    assert k0 == 3 and np.sum(at0.landmarks.step == 0) == k0
    # the same observations from step 1 on (their noise is drawn after step 0's)
    np.testing.assert_array_equal(at0.landmarks.step[k0:], log.landmarks.step)
    np.testing.assert_array_equal(at0.odom_delta, log.odom_delta)
    assert fastslam_log(0).landmarks.step.min() == 1
    assert fastslam_log(0, observe_at_start=True).landmarks.step.min() == 0


def test_both_options_give_the_earlier_log_bit_for_bit():
    """``observe_at_start`` + ``lateral_noise``: the scenario before issue 19 (values of then)."""
    log = pythonrobotics_log(0, observe_at_start=True, lateral_noise=True)
    assert log.odom_delta[1].tolist() == [
        0.11049001171530398,
        -0.0535669373161111,
        0.016311024267100196,
    ]
    assert log.odom_delta[250].tolist() == [
        0.14681489094895137,
        0.05267557651664272,
        0.03400604936977657,
    ]
    assert len(log.landmarks) == 1473
    assert log.landmarks.range_m[:3].tolist() == [
        10.530444761274746,
        18.10766503648125,
        15.344266898344898,
    ]
    assert float(log.landmarks.bearing_rad[-1]) == 2.5228570381232114


def test_fastslam_noiseless_log_is_exact():
    log = fastslam_log(0, noiseless=True)
    assert log.n_steps == 501 and log.world_id == "pythonrobotics-fastslam"
    np.testing.assert_array_equal(log.world_landmarks, FASTSLAM_LANDMARKS)
    assert FASTSLAM_LANDMARKS.shape == (8, 2)
    truth = log.truth_trajectory().se2
    np.testing.assert_allclose(log.odom_delta[1:], se2_relative(truth[:-1], truth[1:]), atol=1e-12)
    # 29 steps standing still (PythonRobotics' accumulated time passes 3.0 s at its 30th)
    assert np.all(log.odom_delta[:30] == 0)
    np.testing.assert_allclose(log.odom_delta[30], [0.1, 0.0, 0.01], atol=1e-12)
    s, i = log.landmarks.step, log.landmarks.id
    d = np.linalg.norm(FASTSLAM_LANDMARKS[i] - truth[s, :2], axis=1)
    np.testing.assert_allclose(log.landmarks.range_m, d, atol=1e-12)
    assert np.all(d <= 20.0) and set(np.unique(i)) == set(range(8))


def test_fastslam_noise_and_yaw_rate_bias():
    """Input noise 0.5 m/s and 10 deg/s per 0.1 s step, no lateral term, + 0.01 rad/s bias."""
    noise = fastslam_noise()
    assert (noise.landmark_range_m, noise.landmark_bearing_rad) == (0.3, np.deg2rad(2.0))
    logs = [fastslam_log(s) for s in range(8)]
    assert all(np.all(log.odom_delta[:, 1] == 0) for log in logs)
    e, std = _odom_residuals(logs)
    np.testing.assert_allclose(std[0], [0.05, 0.0, np.deg2rad(1.0)])
    bias = 0.01 * 0.1
    e[:, 2] -= bias
    z = e[:, [0, 2]] / std[:, [0, 2]]
    lo, hi = chi2_bounds(2, z.shape[0])
    assert lo <= np.mean(np.sum(z**2, axis=1)) <= hi
    # the bias itself: the yaw residual's mean, within 4 standard errors
    mean = np.mean(e[:, 2] + bias)
    assert abs(mean - bias) < 4 * std[0, 2] / np.sqrt(e.shape[0])
    assert mean > 0
    no_bias, _ = _odom_residuals([fastslam_log(0, yaw_rate_bias_rad_s=0.0)])
    e0, _ = _odom_residuals([fastslam_log(0)])
    np.testing.assert_allclose(e0[:, 2] - no_bias[:, 2], bias, atol=1e-15)


def test_scenario_logs_are_reproducible():
    a, b = fastslam_log(5), fastslam_log(5)
    np.testing.assert_array_equal(a.odom_delta, b.odom_delta)
    np.testing.assert_array_equal(a.landmarks.range_m, b.landmarks.range_m)
    assert not np.array_equal(a.odom_delta, fastslam_log(6).odom_delta)


def test_score_run_on_dead_reckoning():
    # the log with lateral odometry noise: without it the speed noise (100 % of the step)
    # makes the linearised covariance too thin sideways for a single run's NEES to be tight
    log = pythonrobotics_log(1, lateral_noise=True, observe_at_start=True)
    traj, covs = run_localizer(log, DeadReckoning(noise=log.noise))
    row = score_run(log, traj, covs)
    assert row["ate_m"] == pytest.approx(ate(traj, log.truth_trajectory()).rmse)
    assert row["ate_se2_m"] <= row["ate_m"]
    assert 0 < row["nees"] < 20
    assert "ate_causal_m" not in row
    # a filter's per-step estimates are its trajectory: the causal ATE is the same
    row = score_run(log, traj, covs, filtered_se2=traj.se2)
    assert row["ate_causal_m"] == pytest.approx(row["ate_m"], rel=1e-12)
    assert row["ate_se2_causal_m"] == pytest.approx(row["ate_se2_m"], rel=1e-9)


def test_score_run_scores_a_smoother_twice():
    """The smoothed trajectory and the per-step estimates are scored apart."""
    log = pythonrobotics_log(2, duration_s=10.0)
    truth = log.truth_trajectory()
    causal = truth.se2 + np.array([0.3, 0.0, 0.0])  # 0.3 m off at every step
    covs = np.tile(np.eye(3), (log.n_steps, 1, 1))
    row = score_run(log, truth, covs, filtered_se2=causal)
    assert row["ate_m"] == 0.0
    assert row["ate_causal_m"] == pytest.approx(0.3)
    assert row["ate_se2_causal_m"] == pytest.approx(0.0, abs=1e-9)  # a pure shift


def test_observed_landmarks_uses_the_reference_ids():
    log = pythonrobotics_log(0, known_association=False, max_range_m=12.0)
    ref = pythonrobotics_log(0, known_association=True, max_range_m=12.0)
    seen = observed_landmarks(log, ref)
    assert 0 < len(seen) <= 4
    assert len(observed_landmarks(log)) == 4  # no ids: every world landmark


def test_large_loop_log_sees_most_landmarks():
    log = large_loop_log(0, n_landmarks=200, n_steps=400)
    assert len(log.world_landmarks) == 200
    assert len(np.unique(log.landmarks.id)) > 30
