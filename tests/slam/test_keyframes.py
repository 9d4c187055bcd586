"""slam.keyframes: the composed odometry against GTSAM's own marginal, the blind step's tilt."""

from __future__ import annotations

import gtsam
import numpy as np

from slam.keyframes import blind_step_cov, compose_odometry


def _random_cov(rng, n=6):
    A = rng.normal(size=(n, n)) * 0.05
    return A @ A.T + 1e-4 * np.eye(n)


def test_composed_odometry_is_the_marginal_of_the_chain():
    """X0 held to 1e-9 and three between factors: iSAM's marginal of X3 (tangent at X3) is
    the composition of the three measurements and their covariances."""
    rng = np.random.default_rng(0)
    X = gtsam.symbol_shorthand.X
    meas = [
        gtsam.Pose3(gtsam.Rot3.RzRyRx(*rng.normal(0, 0.2, 3)), rng.normal(0, 0.5, 3))
        for _ in range(3)
    ]
    covs = [_random_cov(rng) for _ in range(3)]
    graph, values = gtsam.NonlinearFactorGraph(), gtsam.Values()
    graph.add(
        gtsam.PriorFactorPose3(X(0), gtsam.Pose3(), gtsam.noiseModel.Isotropic.Sigma(6, 1e-9))
    )
    values.insert(X(0), gtsam.Pose3())
    pose, acc = gtsam.Pose3(), None
    for k, (m, Q) in enumerate(zip(meas, covs, strict=True), start=1):
        graph.add(
            gtsam.BetweenFactorPose3(X(k - 1), X(k), m, gtsam.noiseModel.Gaussian.Covariance(Q))
        )
        pose = pose.compose(m)
        values.insert(X(k), pose)
        acc = compose_odometry(acc, m, Q)
    M, S = acc
    np.testing.assert_allclose(M.matrix(), pose.matrix(), atol=1e-12)
    marginal = gtsam.Marginals(graph, values).marginalCovariance(X(3))
    np.testing.assert_allclose(S, marginal, rtol=1e-6, atol=1e-12)
    np.testing.assert_array_equal(S, S.T)


def test_a_blind_step_gets_the_imus_tilt_on_its_two_tilt_axes_only():
    rng = np.random.default_rng(1)
    cov = _random_cov(rng)
    cov[0, 0] += 0.1**2
    cov[1, 1] += 0.1**2
    Q = blind_step_cov(cov, 0.002, 0.1, 1e-4)
    d = Q - cov
    np.testing.assert_allclose(np.diag(d)[:2], 2 * 0.002**2 - 0.1**2, rtol=1e-9)
    d[0, 0] = d[1, 1] = 0.0
    assert not d.any()
    assert np.all(np.linalg.eigvalsh(Q) > 0)
    # the floor holds for an IMU without noise
    np.testing.assert_allclose(
        np.diag(blind_step_cov(cov, 0.0, 0.1, 1e-4) - cov)[:2], 2e-8 - 0.01, rtol=1e-9
    )
    assert blind_step_cov(cov, 0.002, 0.1, 1e-4) is not cov
