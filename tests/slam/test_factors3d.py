"""iSAM2's 3-D factor helpers (slam.factors3d) against the generic matrix products they unroll.

The row-by-row Python-float forms use the structure of each map; here each is checked against
the plain Jacobian product, written out with numpy from the definitions, on random inputs
that reach every branch of GTSAM's Unit3 basis rule. (GTSAM's own error functions and finite
differences check the same functions in tests/slam/test_isam3d.py.)
"""

from __future__ import annotations

from dataclasses import replace

import gtsam
import numpy as np
import pytest

from locmap.sensorlog import SensorNoise
from slam.factors3d import (
    TILT_STD_RAD,
    _landmark_rows,
    landmark_measurement3,
    odometry_between3,
    rot_roll_pitch,
)
from slam.models3d import measurement_cov3


def _generic_landmark_cov(meas, R_rp, cov_rbe):
    """``H cov_rbe H^T`` with ``H = d (Unit3 local, range) / d (r, b, e)`` as three products."""
    out = []
    for r, b, e in meas:
        J = np.array(  # d p_level / d (r, b, e)
            [
                [np.cos(b), -r * np.sin(b), 0.0],
                [np.sin(b), r * np.cos(b), 0.0],
                [np.tan(e), 0.0, r / np.cos(e) ** 2],
            ]
        )
        p = R_rp.T @ np.array([r * np.cos(b), r * np.sin(b), r * np.tan(e)])
        n = np.linalg.norm(p)
        B = gtsam.Unit3(p).basis()  # GTSAM's own tangent basis (3, 2)
        D = np.vstack([B.T / n, p / n])  # d local / d p_base (Unit3), d |p| / d p_base
        H = D @ R_rp.T @ J
        out.append(H @ cov_rbe @ H.T)
    return np.array(out)


def _random_measurements(rng, k):
    return np.column_stack(
        [rng.uniform(0.3, 25.0, k), rng.uniform(-np.pi, np.pi, k), rng.uniform(-1.2, 1.2, k)]
    )


@pytest.mark.parametrize("seed", range(5))
def test_landmark_rows_are_the_generic_jacobian_product(seed):
    rng = np.random.default_rng(seed)
    noise = replace(
        SensorNoise(landmark_range_m=0.07, landmark_bearing_rad=0.012),
        landmark_elevation_rad=0.03,
    )
    R_rp = rot_roll_pitch(*rng.normal(scale=0.4, size=2))
    meas = _random_measurements(rng, 40)
    cov_rbe = measurement_cov3(noise)
    p_base, cov, ranges = _landmark_rows(meas, R_rp, cov_rbe)
    # every branch of the basis rule (smallest |u_i| = x, y, z) is reached
    smallest = np.argmin(np.abs(p_base), axis=1)
    assert set(smallest.tolist()) == {0, 1, 2}
    want = _generic_landmark_cov(meas, R_rp, cov_rbe)
    scale = np.abs(want).max(axis=(1, 2), keepdims=True)
    np.testing.assert_allclose(cov / scale, want / scale, rtol=0, atol=1e-12)
    np.testing.assert_array_equal(cov, np.swapaxes(cov, 1, 2))  # exactly symmetric
    np.testing.assert_allclose(ranges, np.linalg.norm(p_base, axis=1), rtol=1e-15)
    level = np.column_stack(
        [
            meas[:, 0] * np.cos(meas[:, 1]),
            meas[:, 0] * np.sin(meas[:, 1]),
            meas[:, 0] * np.tan(meas[:, 2]),
        ]
    )
    np.testing.assert_allclose(p_base, level @ R_rp, rtol=1e-14, atol=1e-14)
    # the public form returns the same arrays
    p2, cov2 = landmark_measurement3(meas, None, noise, R_rp=R_rp)
    np.testing.assert_array_equal(p2, p_base)
    np.testing.assert_array_equal(cov2, cov)


def test_a_correlated_measurement_noise_is_rejected():
    cov = measurement_cov3(replace(SensorNoise(), landmark_elevation_rad=0.02))
    cov[0, 1] = cov[1, 0] = 1e-6
    with pytest.raises(ValueError, match="cov_rbe must be diagonal"):
        landmark_measurement3(np.array([[3.0, 0.2, 0.1]]), np.zeros(2), None, cov_rbe=cov)


@pytest.mark.parametrize("lateral", [None, 0.01])
def test_odometry_covariance_is_the_generic_product(lateral):
    """The block form against ``A S A^T`` with the full 6x6 noise map ``A``."""
    noise = replace(SensorNoise(), odom_lateral_per_m=lateral)
    rng = np.random.default_rng(11)
    for _ in range(50):
        u = rng.normal(0.0, [0.2, 0.05, 0.1])
        rp0, rp1 = rng.normal(scale=0.3, size=2), rng.normal(scale=0.3, size=2)
        z_std = float(rng.uniform(0.0, 0.5))
        R, t, cov = odometry_between3(u, rp0, rp1, noise, z_std)
        roll, pitch = 0.5 * (rp0 + rp1)
        kx, ky = -np.sin(pitch), np.cos(pitch) * np.sin(roll)
        Rp, Rc = rot_roll_pitch(*rp0), rot_roll_pitch(*rp1)
        c, s = np.cos(u[2]), np.sin(u[2])
        Rz = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
        np.testing.assert_allclose(R, Rp.T @ Rz @ Rc, atol=1e-15)
        np.testing.assert_allclose(
            t, Rp.T @ np.array([u[0], u[1], kx * u[0] + ky * u[1]]), atol=1e-15
        )
        A = np.zeros((6, 6))
        A[0, 0] = A[1, 1] = 1.0
        A[:3, 2] = Rc[2]
        A[3:, 3:] = Rc.T @ Rz.T @ np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [kx, ky, 1.0]])
        s_x, s_y, s_yaw = np.maximum(noise.odom_std(u), 1e-4)
        var_z = (z_std * np.hypot(u[0], u[1])) ** 2 + 1e-8
        S = np.diag([TILT_STD_RAD**2, TILT_STD_RAD**2, s_yaw**2, s_x**2, s_y**2, var_z])
        want = A @ S @ A.T
        np.testing.assert_allclose(cov, want, rtol=1e-12, atol=1e-14 * np.abs(want).max())
        np.testing.assert_array_equal(cov, cov.T)  # GTSAM's Gaussian model takes it as is
