"""The 3-D terrain-loop scenario: truth geometry, the sensor model, noise, determinism."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from locmap.geometry import rpy_from_quat, se2_relative, wrap_angle
from locmap.sensorlog import SensorNoise, read_sensorlog, write_sensorlog
from slam.models3d import motion_model3, observation_model3
from slam.scenarios3d import (
    surface_roll_pitch,
    terrain_gradient,
    terrain_height,
    terrain_loop_log,
)


@pytest.fixture(scope="module")
def noiseless():
    return terrain_loop_log(3, n_steps=200, noiseless=True)


def _truth_pose4(log):
    yaw = rpy_from_quat(log.truth_quat_xyzw)[:, 2]
    return np.column_stack([log.truth_xyz, yaw])


def test_gradient_matches_finite_differences():
    rng = np.random.default_rng(0)
    x, y = rng.uniform(-20, 20, (2, 50))
    h = 1e-6
    gx, gy = terrain_gradient(x, y, 1.3)
    fx = (terrain_height(x + h, y, 1.3) - terrain_height(x - h, y, 1.3)) / (2 * h)
    fy = (terrain_height(x, y + h, 1.3) - terrain_height(x, y - h, 1.3)) / (2 * h)
    np.testing.assert_allclose(gx, fx, rtol=1e-6, atol=1e-9)
    np.testing.assert_allclose(gy, fy, rtol=1e-6, atol=1e-9)
    assert np.all(np.abs(terrain_height(x, y, 1.3)) <= 1.3)


def test_attitude_puts_the_base_z_axis_on_the_surface_normal():
    rng = np.random.default_rng(1)
    x, y, yaw = rng.uniform(-20, 20, 40), rng.uniform(-20, 20, 40), rng.uniform(-3, 3, 40)
    roll, pitch = surface_roll_pitch(x, y, yaw, 2.0)
    R = Rotation.from_euler("xyz", np.column_stack([roll, pitch, yaw])).as_matrix()
    gx, gy = terrain_gradient(x, y, 2.0)
    n = np.column_stack([-gx, -gy, np.ones_like(gx)])
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    np.testing.assert_allclose(R[:, :, 2], n, atol=1e-12)
    # nose-up (negative pitch, REP-103) when the heading points uphill
    up = gx * np.cos(yaw) + gy * np.sin(yaw) > 0.05
    assert up.any() and np.all(pitch[up] < 0)


def test_noiseless_log_follows_the_models(noiseless):
    log = noiseless
    assert log.landmarks.has_elevation and log.world_landmarks.shape == (40, 3)
    pose4 = _truth_pose4(log)
    np.testing.assert_allclose(
        log.truth_xyz[:, 2], terrain_height(log.truth_xyz[:, 0], log.truth_xyz[:, 1]), atol=1e-12
    )
    # odometry = the true horizontal SE(2) increment
    rel = se2_relative(pose4[:-1, [0, 1, 3]], pose4[1:, [0, 1, 3]])
    np.testing.assert_allclose(log.odom_delta[1:], rel, atol=1e-12)
    # observations = observation_model3 of the truth, in the levelled base frame
    lm = log.landmarks
    zhat = observation_model3(pose4[lm.step], log.world_landmarks[lm.id])[0]
    np.testing.assert_allclose(lm.range_m, zhat[:, 0], atol=1e-12)
    np.testing.assert_allclose(wrap_angle(lm.bearing_rad - zhat[:, 1]), 0.0, atol=1e-12)
    np.testing.assert_allclose(lm.elevation_rad, zhat[:, 2], atol=1e-12)
    assert lm.range_m.min() >= 0.5 and lm.range_m.max() <= 8.0
    assert np.all(np.abs(lm.bearing_rad) <= np.pi / 2 + 1e-12)
    # IMU attitude = the truth's
    np.testing.assert_allclose(log.imu_rpy[:, :2], rpy_from_quat(log.truth_quat_xyzw)[:, :2])


def test_height_along_the_imu_attitude_misses_little(noiseless):
    """Without wobble, motion_model3 along the true attitude misses < 3e-4 m per step."""
    log = noiseless
    pose4 = _truth_pose4(log)
    rp = log.imu_rpy[:, :2]
    mid = 0.5 * (rp[1:] + rp[:-1])
    new = motion_model3(pose4[:-1], log.odom_delta[1:], mid)[0]
    miss = new[:, 2] - pose4[1:, 2]
    assert np.abs(miss).max() < 3e-4
    assert np.abs(log.truth_xyz[:, 2]).max() > 0.3  # and the relief is real


def test_noise_is_the_model_and_seeded():
    noise = SensorNoise(landmark_elevation_rad=0.02)
    a = terrain_loop_log(5, n_steps=300, noise=noise)
    b = terrain_loop_log(5, n_steps=300, noise=noise)
    # noiseless with the same wobble: the same truth, measurements without noise
    ref = terrain_loop_log(5, n_steps=300, noise=noise, noiseless=True, chassis_wobble_rad=0.02)
    np.testing.assert_array_equal(a.truth_quat_xyzw, ref.truth_quat_xyzw)
    np.testing.assert_array_equal(a.landmarks.elevation_rad, b.landmarks.elevation_rad)
    np.testing.assert_array_equal(a.odom_delta, b.odom_delta)
    de = a.landmarks.elevation_rad - ref.landmarks.elevation_rad
    assert 0.017 < de.std() < 0.023 and abs(de.mean()) < 0.003
    dr = (a.imu_rpy - ref.imu_rpy)[:, :2]
    assert 0.0017 < dr.std() < 0.0023
    assert not np.array_equal(a.odom_delta, terrain_loop_log(6, n_steps=300).odom_delta)


def test_chassis_wobble_is_truth_about_the_surface_attitude():
    log = terrain_loop_log(7, n_steps=400, chassis_wobble_rad=0.03)
    x, y, _ = log.truth_xyz.T
    yaw = rpy_from_quat(log.truth_quat_xyzw)[:, 2]
    surface = np.column_stack(surface_roll_pitch(x, y, yaw))
    w = rpy_from_quat(log.truth_quat_xyzw)[:, :2] - surface
    np.testing.assert_allclose(w[0], 0.0, atol=1e-12)  # the start sits on the surface
    assert 0.027 < w[1:].std() < 0.033
    # the default is the filters' default height process noise; noiseless means no wobble
    from slam.models3d import DEFAULT_Z_STD_PER_M

    assert terrain_loop_log(7, n_steps=5).config["chassis_wobble_rad"] == DEFAULT_Z_STD_PER_M
    assert terrain_loop_log(7, n_steps=5, noiseless=True).config["chassis_wobble_rad"] == 0.0


def test_options_start_association_and_flat_ground():
    log = terrain_loop_log(0, n_steps=50, observe_at_start=False, known_association=False)
    assert log.landmarks.step.min() >= 1 and np.all(log.landmarks.id == -1)
    flat = terrain_loop_log(0, n_steps=50, relief_m=0.0, noiseless=True)
    np.testing.assert_array_equal(flat.truth_xyz[:, 2], 0.0)
    np.testing.assert_allclose(flat.imu_rpy[:, :2], 0.0, atol=1e-15)


def test_round_trip_through_a_format_2_file(tmp_path):
    log = terrain_loop_log(2, n_steps=40)
    back = read_sensorlog(write_sensorlog(tmp_path / "t.h5", log))
    np.testing.assert_array_equal(back.landmarks.elevation_rad, log.landmarks.elevation_rad)
    np.testing.assert_array_equal(back.world_landmarks, log.world_landmarks)
