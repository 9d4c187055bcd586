"""GTSAM iSAM2: incremental graph, marginals, smoothing, association."""

from __future__ import annotations

import gtsam
import numpy as np
import pytest

from locmap.errors import ConfigError, InputError
from locmap.localization import LogStep, PoseEstimate, make_localizer, run_localizer
from locmap.localizers import DeadReckoning
from locmap.metrics import ate
from locmap.testing import check_localizer, make_synthetic_log
from locmap.trajectory import Trajectory
from slam.evaluate import landmark_errors
from slam.isam import ISAM2Slam, body_to_world_cov
from slam.scenarios import pythonrobotics_log


def test_check_localizer(short_log):
    assert check_localizer("isam2", short_log)["ate_m"] < 0.05


def test_each_step_adds_only_its_own_factors():
    log = make_synthetic_log(seed=0, n_steps=80)
    loc = ISAM2Slam(noise=log.noise)
    run_localizer(log, loc)
    # one prior, one odometry factor per step after the first, one factor per observation
    assert loc._isam.getFactorsUnsafe().size() == 1 + (log.n_steps - 1) + len(log.landmarks)


def test_odometry_only_marginals_equal_dead_reckoning_covariances():
    log = make_synthetic_log(seed=0, n_steps=100, n_landmarks=0, n_anchors=0)
    a, ca = run_localizer(log, ISAM2Slam(noise=log.noise))
    b, cb = run_localizer(log, DeadReckoning(noise=log.noise))
    np.testing.assert_allclose(a.se2, b.se2, atol=1e-9)
    scale = np.abs(cb[1:]).max(axis=(1, 2))[:, None, None]
    assert np.max(np.abs(ca[1:] - cb[1:]) / scale) < 1e-4


def test_finalize_is_the_batch_optimum():
    """The smoothed trajectory is the optimum of the whole graph, which a batch solve from an
    independent start (dead reckoning, landmarks from their first sighting) also finds."""
    log = make_synthetic_log(seed=2, n_steps=150)
    loc = ISAM2Slam(noise=log.noise)
    traj, _ = run_localizer(log, loc)
    X, L = gtsam.symbol_shorthand.X, gtsam.symbol_shorthand.L
    dr, _ = run_localizer(log, DeadReckoning(noise=log.noise))
    start = gtsam.Values()
    for i, p in enumerate(dr.se2):
        start.insert(X(i), gtsam.Pose2(*p))
    lm_pos, _ = loc.landmark_map()
    rng = np.random.default_rng(0)
    for j, xy in enumerate(lm_pos):
        start.insert(L(j), gtsam.Point2(*(xy + rng.normal(0, 0.3, 2))))
    graph = loc._isam.getFactorsUnsafe()
    batch = gtsam.LevenbergMarquardtOptimizer(graph, start).optimize()
    poses = np.array(
        [
            [batch.atPose2(X(i)).x(), batch.atPose2(X(i)).y(), batch.atPose2(X(i)).theta()]
            for i in range(log.n_steps)
        ]
    )
    assert ate(traj, Trajectory.from_se2(log.t, poses)).rmse < 1e-4
    assert ate(traj, log.truth_trajectory()).rmse < 0.05


def test_without_final_batch_the_estimate_is_isam2s_own():
    log = make_synthetic_log(seed=2, n_steps=150)
    a, _ = run_localizer(log, ISAM2Slam(noise=log.noise, final_batch=False))
    b, _ = run_localizer(log, ISAM2Slam(noise=log.noise))
    assert 0 < ate(a, b).rmse < 0.02


def test_body_to_world_cov_rotates_the_translation_block():
    P = np.diag([4.0, 1.0, 0.1])
    W = body_to_world_cov(np.pi / 2, P)
    np.testing.assert_allclose(W, np.diag([1.0, 4.0, 0.1]), atol=1e-12)


@pytest.mark.parametrize("association", ["known", "nn"])
def test_noiseless_run_converges_to_truth(association):
    log = make_synthetic_log(
        seed=4, n_steps=150, noiseless=True, known_association=association == "known"
    )
    traj, _ = run_localizer(log, ISAM2Slam(noise=log.noise, association=association))
    assert ate(traj, log.truth_trajectory()).rmse < 1e-3


@pytest.mark.parametrize("association", ["nn", "jcbb"])
def test_unknown_association_spurious_landmarks_at_most_10_percent(association):
    log = pythonrobotics_log(7, known_association=False, duration_s=30.0)
    loc = ISAM2Slam(noise=log.noise, association=association)
    traj, _ = run_localizer(log, loc)
    m = landmark_errors(loc.landmark_map()[0], log.world_landmarks)
    assert m.n_matched == 4
    assert m.spurious_fraction <= 0.1
    assert ate(traj, log.truth_trajectory()).rmse < 1.0


def test_bad_observations_are_rejected():
    loc = ISAM2Slam()
    loc.reset(PoseEstimate(0, 0, 0, np.zeros((3, 3))))
    st = LogStep(
        index=3,
        t=0.3,
        odom=np.zeros(3),
        imu=np.zeros(3),
        landmark_range_m=np.array([np.nan]),
        landmark_bearing_rad=np.array([0.0]),
        landmark_id=np.array([0]),
    )
    with pytest.raises(InputError, match=r"step 3: landmark_range_m\[0\] = nan"):
        loc.step(st)


@pytest.mark.parametrize(
    "params",
    [
        {"relinearize_skip": 0},
        {"relinearize_threshold": -1},
        {"candidate_radius_m": 0},
        {"candidate_radius_m": "far"},
        {"final_batch": "yes"},
        {"association": "psychic"},
    ],
)
def test_bad_parameters_are_config_errors(params):
    with pytest.raises(ConfigError):
        make_localizer("isam2", **params)
