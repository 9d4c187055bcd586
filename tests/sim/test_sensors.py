"""Sensors against independent truth: geometry of depth frames, noise statistics, radio model."""

from __future__ import annotations

import math

import numpy as np
import pytest

from locmap.camera import backproject
from locmap.errors import ConfigError, InputError
from locmap.geometry import apply_transform, se2_compose, se3_from_xyz_rpy
from locmap.sim.depth_camera import CameraConfig, DepthCamera, camera_extrinsics, depth_to_mm
from locmap.sim.radio import RadioConfig, RadioModel
from locmap.sim.registry import DemSpec, WorldSpec
from locmap.sim.rover import RoverParams
from locmap.sim.sensors import (
    ImuConfig,
    LandmarkConfig,
    OdometryConfig,
    SensorsConfig,
    imu_readings,
    landmark_observations,
    odometry_increments,
    sensor_noise,
)
from locmap.sim.terrain import Terrain, get_terrain

H0 = RoverParams().base_height_m


def _world_points(cam, T_wb, depth):
    return apply_transform(T_wb @ cam.T_base_cam, backproject(depth, cam.K))


def test_extrinsics_look_forward_and_45_deg_down():
    T = camera_extrinsics(CameraConfig())
    R = T[:3, :3]
    assert np.allclose(R.T @ R, np.eye(3)) and np.linalg.det(R) == pytest.approx(1.0)
    assert np.allclose(R[:, 2], [math.sqrt(0.5), 0.0, -math.sqrt(0.5)])  # optical axis
    assert np.allclose(R[:, 0], [0.0, -1.0, 0.0])  # image x = rover's right
    assert T[0, 3] == pytest.approx(RoverParams().length_m / 2)


def test_flat_ground_depth_points_on_z0():
    cam = DepthCamera(get_terrain("flat-v0"), CameraConfig(noise=False))
    try:
        for yaw in (0.0, 2.2):
            T = se3_from_xyz_rpy([0.5, -1.0, H0], 0.0, 0.0, yaw)
            depth = depth_to_mm(cam.render(T)).astype(float) / 1000.0
            depth[depth == 0] = np.nan
            assert np.isfinite(depth).mean() > 0.99
            P = _world_points(cam, T, depth)
            assert np.abs(P[:, 2]).max() < 0.01
            # the optical axis meets the ground at camera height / sin(45 deg)
            cz = float(H0 + cam.T_base_cam[2, 3])
            assert np.nanmedian(depth[118:122, 158:162]) == pytest.approx(
                cz / math.sin(math.pi / 4), abs=0.01
            )
    finally:
        cam.close()


def test_tilted_plane_is_reconstructed(tmp_path):
    # a plane rising to the north-east: catches any flip of the image axes
    res, n = 0.05, 240
    c = (np.arange(n) + 0.5) * res - n * res / 2
    X, Y = np.meshgrid(c, c)
    np.save(tmp_path / "p.npy", 0.1 * X + 0.25 * Y)
    t = Terrain(
        WorldSpec(
            id="plane", kind="dem", dem=DemSpec(path=str(tmp_path / "p.npy"), resolution_m=res)
        )
    )
    with DepthCamera(t, CameraConfig(noise=False)) as cam:
        for yaw in (0.0, 1.0, -2.5):
            T = se3_from_xyz_rpy([0.3, 0.2, H0 + 0.08], 0.0, 0.0, yaw)
            P = _world_points(cam, T, cam.render(T))
            assert len(P) > 1000
            assert np.abs(P[:, 2] - (0.1 * P[:, 0] + 0.25 * P[:, 1])).max() < 0.01


def test_range_limits_and_axial_noise_statistics():
    cfg = CameraConfig(noise=True, lateral_per_m=0.0, min_range_m=0.9, max_range_m=1.6)
    cam = DepthCamera(get_terrain("flat-v0"), cfg)
    clean_cam = DepthCamera(
        get_terrain("flat-v0"), CameraConfig(noise=False, min_range_m=0.9, max_range_m=1.6)
    )
    try:
        T = se3_from_xyz_rpy([0.0, 0.0, H0], 0.0, 0.0, 0.0)
        rng = np.random.default_rng(3)
        noisy = np.stack([cam.render(T, rng) for _ in range(4)])
        clean = clean_cam.render(T)
        finite = np.isfinite(noisy)
        assert np.all(noisy[finite] >= 0.9) and np.all(noisy[finite] <= 1.6)
        ok = finite & np.isfinite(clean)[None]
        z = np.broadcast_to(clean, noisy.shape)[ok]
        r = (noisy - clean[None])[ok]
        sigma = cfg.axial_a_m + cfg.axial_b_per_m * (z - cfg.axial_z0_m) ** 2
        chi2 = float(np.mean((r / sigma) ** 2))
        n = r.size
        assert abs(chi2 - 1.0) < 5.0 * math.sqrt(2.0 / n) + 0.01
    finally:
        cam.close()
        clean_cam.close()


def _circle_poses(n=400, dt=0.05, v=1.0, w=0.25):
    poses = np.zeros((n, 3))
    for i in range(1, n):
        poses[i] = se2_compose(poses[i - 1], [v * dt, 0.0, w * dt])
    return poses


def test_noiseless_odometry_composes_back_to_truth():
    poses = _circle_poses()
    inc = odometry_increments(poses, 0.05, OdometryConfig(), rng=None)
    assert np.array_equal(inc[0], np.zeros(3))
    acc = poses[0].copy()
    for i in range(1, len(poses)):
        acc = se2_compose(acc, inc[i])
    assert np.allclose(acc, poses[-1], atol=1e-9)


def test_odometry_noise_matches_the_alpha_model():
    # straight motion: rot1 = rot2 = 0, so var(trans) = alpha3 d^2 and var(rot) = alpha2 d^2
    n = 20001
    poses = np.column_stack([np.arange(n) * 0.05, np.zeros(n), np.zeros(n)])
    cfg = OdometryConfig(alpha1=0.0, alpha2=1e-3, alpha3=4e-3, alpha4=0.0)
    inc = odometry_increments(poses, 0.05, cfg, np.random.default_rng(0))[1:]
    d = 0.05
    m = n - 1
    for value, var in ((inc[:, 0] - d, cfg.alpha3 * d * d), (inc[:, 2], 2 * cfg.alpha2 * d * d)):
        ratio = float(np.mean(value**2) / var)
        assert abs(ratio - 1.0) < 5.0 * math.sqrt(2.0 / m)


def test_yaw_rate_bias_drifts_the_heading():
    poses = _circle_poses(n=201, w=0.0)
    inc = odometry_increments(
        poses, 0.05, OdometryConfig(noise=False, yaw_rate_bias_rad_s=0.01), None
    )
    assert inc[1:, 2].sum() == pytest.approx(0.01 * 200 * 0.05)


def test_imu_planar_motion_integrates_to_the_true_yaw():
    from locmap.geometry import quat_from_rpy

    poses = _circle_poses()
    q = quat_from_rpy(0.0, 0.0, poses[:, 2])
    rpy, gyro = imu_readings(q, 0.05, ImuConfig(), rng=None)
    assert np.allclose(rpy[:, 2], poses[:, 2], atol=1e-9)
    assert np.allclose(gyro[1:, 2], 0.25, atol=1e-9)
    assert np.allclose(rpy[:, :2], 0.0)
    # with noise: roll and pitch scatter around the truth, drift-free
    rpy_n, _ = imu_readings(q, 0.05, ImuConfig(rp_std_rad=0.01), rng=np.random.default_rng(0))
    assert np.std(rpy_n[:, 0]) == pytest.approx(0.01, rel=0.15)
    assert abs(np.mean(rpy_n[:, 0])) < 0.002


def test_landmark_observations_geometry():
    poses = _circle_poses(n=100)
    lm = np.array([[2.0, 1.0], [-3.0, 0.5], [30.0, 0.0], [0.5, 3.5]])
    cfg = LandmarkConfig(max_range_m=8.0, fov_deg=120.0)
    obs = landmark_observations(poses, lm, np.arange(100), cfg, rng=None)
    assert len(obs) > 0 and 2 not in obs.id  # 30 m away: never seen
    p = poses[obs.step]
    rebuilt = p[:, :2] + obs.range_m[:, None] * np.column_stack(
        [np.cos(p[:, 2] + obs.bearing_rad), np.sin(p[:, 2] + obs.bearing_rad)]
    )
    assert np.allclose(rebuilt, lm[obs.id], atol=1e-9)
    assert np.all(np.abs(obs.bearing_rad) <= math.radians(60) + 1e-12)
    assert np.all(np.diff(obs.step) >= 0)
    hidden = landmark_observations(poses, lm, np.arange(100), LandmarkConfig(known_ids=False), None)
    assert np.all(hidden.id == -1)


def test_elevation_of_a_landmark_straight_ahead_on_flat_ground():
    # base origin H0 above flat ground at z = 2, heading 30 deg; a 1 m mast 6 m straight ahead
    yaw = math.radians(30.0)
    poses = np.array([[1.0, -2.0, yaw]])
    base_z = np.array([2.0 + H0])
    lm = np.array([[1.0 + 6.0 * math.cos(yaw), -2.0 + 6.0 * math.sin(yaw), 3.0]])
    obs = landmark_observations(poses, lm, [0], LandmarkConfig(), None, base_z=base_z)
    assert obs.has_elevation and len(obs) == 1
    assert obs.range_m[0] == pytest.approx(6.0, abs=1e-12)
    assert obs.bearing_rad[0] == pytest.approx(0.0, abs=1e-12)
    assert obs.elevation_rad[0] == pytest.approx(math.atan((1.0 - H0) / 6.0), abs=1e-12)
    # and one below the sensor, to the left: negative elevation, bearing +90 deg
    lm_low = np.array([[1.0 - 4.0 * math.sin(yaw), -2.0 + 4.0 * math.cos(yaw), 2.0 - 1.0]])
    low = landmark_observations(poses, lm_low, [0], LandmarkConfig(), None, base_z=base_z)
    assert low.bearing_rad[0] == pytest.approx(math.pi / 2, abs=1e-12)
    assert low.elevation_rad[0] == pytest.approx(-math.atan((1.0 + H0) / 4.0), abs=1e-12)


def _hilly_run(n=300, seed=0):
    rng = np.random.default_rng(seed)
    poses = _circle_poses(n=n)
    base_z = 0.8 * np.sin(0.05 * np.arange(n)) + H0
    lm = np.column_stack([rng.uniform(-6, 6, (25, 2)), rng.uniform(-1.5, 2.5, 25)])
    return poses, base_z, lm


def test_noise_free_elevation_is_the_true_geometry():
    poses, base_z, lm = _hilly_run()
    obs = landmark_observations(
        poses, lm, np.arange(len(poses)), LandmarkConfig(), None, base_z=base_z
    )
    assert len(obs) > 500
    p = poses[obs.step]
    heading = p[:, 2] + obs.bearing_rad
    # the observation rebuilds the landmark in 3-D: horizontal range, bearing, elevation
    rebuilt = np.column_stack(
        [
            p[:, 0] + obs.range_m * np.cos(heading),
            p[:, 1] + obs.range_m * np.sin(heading),
            base_z[obs.step] + obs.range_m * np.tan(obs.elevation_rad),
        ]
    )
    np.testing.assert_allclose(rebuilt, lm[obs.id], rtol=0, atol=1e-9)
    # the slant range follows: hypot(horizontal, dz) = range / cos(elevation)
    slant = np.linalg.norm(lm[obs.id] - np.column_stack([p[:, :2], base_z[obs.step]]), axis=1)
    np.testing.assert_allclose(obs.range_m / np.cos(obs.elevation_rad), slant, rtol=1e-12)


def test_elevation_moves_no_range_or_bearing_draw():
    poses, base_z, lm = _hilly_run()
    steps = np.arange(0, len(poses), 2)
    cfg = LandmarkConfig(elevation_std_rad=0.02)
    flat = landmark_observations(poses, lm[:, :2], steps, cfg, np.random.default_rng(7))
    assert flat.elevation_rad is None
    rng = np.random.default_rng(7)
    full = landmark_observations(
        poses, lm, steps, cfg, rng, base_z=base_z, elevation_rng=np.random.default_rng(99)
    )
    # which landmarks are seen, and their range and bearing: bit for bit the planar sensor's
    for name in ("step", "id", "range_m", "bearing_rad"):
        assert np.array_equal(getattr(full, name), getattr(flat, name)), name
    # ... and rng has drawn exactly what the planar sensor drew
    after_flat = np.random.default_rng(7)
    landmark_observations(poses, lm[:, :2], steps, cfg, after_flat)
    assert rng.random() == after_flat.random()
    # the elevation noise: zero-mean Gaussian of elevation_std_rad
    clean = landmark_observations(poses, lm, steps, cfg, None, base_z=base_z)
    res = full.elevation_rad - clean.elevation_rad
    assert res.size > 500
    assert np.std(res) == pytest.approx(0.02, rel=0.1)
    assert abs(np.mean(res)) < 4 * 0.02 / math.sqrt(res.size)
    # without its own stream: a child of rng, which still moves no draw of rng
    child = landmark_observations(poses, lm, steps, cfg, np.random.default_rng(7), base_z=base_z)
    assert np.array_equal(child.range_m, flat.range_m)
    assert np.array_equal(child.bearing_rad, flat.bearing_rad)
    assert not np.array_equal(child.elevation_rad, clean.elevation_rad)
    # noise off: the true elevation
    quiet = LandmarkConfig(noise=False)
    off = landmark_observations(poses, lm, steps, quiet, np.random.default_rng(7), base_z=base_z)
    assert np.array_equal(off.elevation_rad, clean.elevation_rad)


def test_landmark_observations_input_checks():
    poses, base_z, lm = _hilly_run(n=10)
    with pytest.raises(InputError, match="base_z"):
        landmark_observations(poses, lm, np.arange(10), LandmarkConfig(), None)
    with pytest.raises(InputError, match="base_z"):
        landmark_observations(poses, lm, np.arange(10), LandmarkConfig(), None, base_z=base_z[:5])
    with pytest.raises(ConfigError, match="elevation_std_rad"):
        LandmarkConfig(elevation_std_rad=-0.1)
    none = landmark_observations(
        poses, lm, np.arange(10), LandmarkConfig(enabled=False), None, base_z=base_z
    )
    assert len(none) == 0 and none.has_elevation


def test_rssi_decreases_with_distance_without_shadowing():
    anchors = np.array([[0.0, 0.0, 2.0]])
    radio = RadioModel(anchors, RadioConfig(shadowing=False, noise=False), seed=1)
    d = np.linspace(0.5, 80.0, 200)
    pts = np.column_stack([d, np.zeros_like(d), np.full_like(d, 2.0)])
    m = radio.read(pts, rng=np.random.default_rng(0))[:, 0]
    heard = np.isfinite(m)
    assert np.all(np.diff(m[heard]) < 0)
    assert np.allclose(m[heard], -40.0 - 25.0 * np.log10(d[heard]))
    # below -100 dBm: not heard (-40 - 25 log10 d < -100 for d > 251 m)
    far = radio.read(np.array([[300.0, 0.0, 2.0]]), None)
    assert np.isnan(far).all()


def test_shadowing_field_statistics():
    anchors = np.zeros((40, 3))
    radio = RadioModel(anchors, RadioConfig(), shadowing_db=4.0, decorrelation_m=8.0, seed=5)
    rng = np.random.default_rng(0)
    xy = rng.uniform(-500, 500, (400, 2))
    s = radio.shadowing(xy)
    assert np.std(s) == pytest.approx(4.0, rel=0.1)
    assert abs(np.mean(s)) < 0.4
    # correlation at the decorrelation distance: exp(-1)
    ang = rng.uniform(0, 2 * np.pi, len(xy))
    s8 = radio.shadowing(xy + 8.0 * np.column_stack([np.cos(ang), np.sin(ang)]))
    rho = float(np.mean(s * s8) / 16.0)
    assert rho == pytest.approx(math.exp(-1.0), abs=0.08)
    # fixed by the seed
    again = RadioModel(anchors, RadioConfig(), shadowing_db=4.0, decorrelation_m=8.0, seed=5)
    assert np.array_equal(again.shadowing(xy), s)


def test_sensor_noise_mapping():
    cfg = SensorsConfig()
    n = sensor_noise(cfg)
    od = cfg.odometry
    assert n.odom_xy_per_m == pytest.approx(math.sqrt(od.alpha3))
    assert n.odom_yaw_per_rad == pytest.approx(math.sqrt(od.alpha1 / 2))
    assert n.odom_yaw_per_m == pytest.approx(math.sqrt(2 * od.alpha2))
    assert n.rssi_db == 2.0 and n.landmark_range_m == 0.05
    assert n.landmark_elevation_rad == cfg.landmarks.elevation_std_rad == 0.01
    off = sensor_noise(SensorsConfig(noise=False))
    assert off.odom_xy_per_m == 0 and off.rssi_db == 0 and off.imu_rp_rad == 0
    assert off.landmark_elevation_rad == 0
