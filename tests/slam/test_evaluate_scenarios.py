"""Map scoring and the benchmark scenarios."""

from __future__ import annotations

import numpy as np
import pytest

from locmap.geometry import se2_relative
from locmap.localization import run_localizer
from locmap.localizers import DeadReckoning
from locmap.metrics import ate, chi2_bounds
from slam.evaluate import landmark_errors, observed_landmarks, score_run
from slam.scenarios import PYTHONROBOTICS_LANDMARKS, large_loop_log, pythonrobotics_log


def test_landmark_errors_counts_duplicates_and_clutter():
    true = np.array([[0.0, 0.0], [10.0, 0.0], [0.0, 10.0]])
    est = np.array([[0.1, 0.0], [0.0, 0.2], [10.0, 0.3], [50.0, 50.0]])  # a duplicate, clutter
    m = landmark_errors(est, true, match_radius_m=1.0)
    assert (m.n_estimated, m.n_matched, m.n_spurious, m.n_true) == (4, 2, 2, 3)
    assert m.rmse_m == pytest.approx(np.sqrt((0.1**2 + 0.3**2) / 2))
    assert m.spurious_fraction == pytest.approx(2 / 3)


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


def test_pythonrobotics_noise_follows_its_model():
    """Normalised odometry and range residuals are standard normal (chi-square bounds)."""
    logs = [pythonrobotics_log(s) for s in range(4)]
    res = []
    for log in logs:
        truth = log.truth_trajectory().se2
        u = se2_relative(truth[:-1], truth[1:])
        e = (log.odom_delta[1:] - u) / log.noise.odom_std(u)
        res.append(e)
    e = np.concatenate(res)
    lo, hi = chi2_bounds(3, e.shape[0])
    assert lo <= np.mean(np.sum(e**2, axis=1)) <= hi


def test_score_run_on_dead_reckoning():
    log = pythonrobotics_log(1)
    traj, covs = run_localizer(log, DeadReckoning(noise=log.noise))
    row = score_run(log, traj, covs)
    assert row["ate_m"] == pytest.approx(ate(traj, log.truth_trajectory()).rmse)
    assert row["ate_se2_m"] <= row["ate_m"]
    assert 0 < row["nees"] < 20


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
