"""The 3-D SLAM models against finite differences and closed forms."""

import numpy as np
import pytest

from locmap.geometry import wrap_angle
from locmap.sensorlog import SensorNoise
from slam.models3d import (
    inverse_observation3,
    measurement_cov3,
    motion_model3,
    observation_model3,
)

ATOL, RTOL = 1e-6, 1e-5


def _fd(f, x, eps=1e-6, wrap=()):
    x = np.asarray(x, float)
    y0 = f(x)
    J = np.zeros((y0.size, x.size))
    for i in range(x.size):
        dx = np.zeros_like(x)
        dx[i] = eps
        d = f(x + dx) - f(x - dx)
        for w in wrap:
            d[w] = wrap_angle(d[w])
        J[:, i] = d / (2 * eps)
    return J


@pytest.mark.parametrize("seed", range(5))
def test_observation_jacobians_match_finite_differences(seed):
    rng = np.random.default_rng(seed)
    pose = np.array([*rng.uniform(-5, 5, 3), rng.uniform(-np.pi, np.pi)])
    lm = pose[:3] + np.array([*rng.uniform(2, 8, 2) * rng.choice([-1, 1], 2), rng.uniform(-2, 2)])
    _, H_pose, H_lm = observation_model3(pose, lm)
    np.testing.assert_allclose(
        H_pose, _fd(lambda p: observation_model3(p, lm)[0], pose, wrap=(1,)), atol=ATOL, rtol=RTOL
    )
    np.testing.assert_allclose(
        H_lm, _fd(lambda l_: observation_model3(pose, l_)[0], lm, wrap=(1,)), atol=ATOL, rtol=RTOL
    )


@pytest.mark.parametrize("seed", range(5))
def test_inverse_observation_round_trip_and_jacobians(seed):
    rng = np.random.default_rng(10 + seed)
    pose = np.array([*rng.uniform(-5, 5, 3), rng.uniform(-np.pi, np.pi)])
    meas = np.array([rng.uniform(1, 10), rng.uniform(-np.pi, np.pi), rng.uniform(-0.5, 0.5)])
    lm, G_pose, G_meas = inverse_observation3(pose, meas)
    back, _, _ = observation_model3(pose, lm)
    np.testing.assert_allclose(back[0], meas[0], atol=1e-12)
    np.testing.assert_allclose(wrap_angle(back[1] - meas[1]), 0.0, atol=1e-12)
    np.testing.assert_allclose(back[2], meas[2], atol=1e-12)
    np.testing.assert_allclose(
        G_pose, _fd(lambda p: inverse_observation3(p, meas)[0], pose), atol=ATOL, rtol=RTOL
    )
    np.testing.assert_allclose(
        G_meas, _fd(lambda m: inverse_observation3(pose, m)[0], meas), atol=ATOL, rtol=RTOL
    )


@pytest.mark.parametrize("seed", range(5))
def test_motion_jacobians_and_the_height_along_the_slope(seed):
    rng = np.random.default_rng(20 + seed)
    pose = np.array([*rng.uniform(-5, 5, 3), rng.uniform(-np.pi, np.pi)])
    u = np.array([rng.uniform(0, 0.3), rng.uniform(-0.02, 0.02), rng.uniform(-0.1, 0.1)])
    rp = rng.uniform(-0.3, 0.3, 2)
    _, F, G = motion_model3(pose, u, rp)
    np.testing.assert_allclose(
        F, _fd(lambda p: motion_model3(p, u, rp)[0], pose, wrap=(3,)), atol=ATOL, rtol=RTOL
    )
    np.testing.assert_allclose(
        G, _fd(lambda v: motion_model3(pose, v, rp)[0], u, wrap=(3,)), atol=ATOL, rtol=RTOL
    )
    # closed form: driving dx up a slope of pitch p (nose down positive: z falls) on level roll
    up, _, _ = motion_model3(np.zeros(4), [1.0, 0.0, 0.0], [0.0, -0.1])
    np.testing.assert_allclose(up, [1.0, 0.0, np.sin(0.1), 0.0], atol=1e-12)


def test_vectorised_over_leading_axes():
    rng = np.random.default_rng(3)
    poses = np.column_stack([rng.normal(size=(7, 3)), rng.uniform(-3, 3, 7)])
    lms = poses[:, :3] + rng.uniform(2, 5, (7, 3))
    z, Hp, Hl = observation_model3(poses, lms)
    assert z.shape == (7, 3) and Hp.shape == (7, 3, 4) and Hl.shape == (7, 3, 3)
    for i in range(7):
        zi, Hpi, _ = observation_model3(poses[i], lms[i])
        np.testing.assert_allclose(z[i], zi)
        np.testing.assert_allclose(Hp[i], Hpi)


def test_measurement_covariance():
    n = SensorNoise(landmark_range_m=0.1, landmark_bearing_rad=0.02, landmark_elevation_rad=0.03)
    np.testing.assert_allclose(np.diag(measurement_cov3(n)), [0.01, 0.0004, 0.0009])
