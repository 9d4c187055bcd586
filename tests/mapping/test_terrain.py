"""Terrain-relative height: a z drift removed on a two-pass log, off where heights are given."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from locmap.config import from_dict, load_config
from locmap.errors import ConfigError, InputError
from locmap.geometry import quat_from_rpy, wrap_angle
from locmap.sensorlog import DepthFrames, SensorLog
from locmap.trajectory import Trajectory
from mapping.build import MapConfig, build_map
from mapping.metrics import map_error
from mapping.poses import lift_trajectory
from mapping.synthetic import AnalyticTerrain, attach_frames, loop_terrain
from mapping.terrain import TerrainHeight, apply_height_corrections

RADIUS_M = 5.0


def _circle_log(n_laps: float = 2.0, radius_m: float = RADIUS_M, dt: float = 0.1) -> SensorLog:
    """A noiseless drive around the same circle ``n_laps`` times on the loop terrain.

    The base sits on the ground with the attitude of the terrain's slope (as in
    :func:`locmap.testing.make_synthetic_log`), at 1 m/s; odometry and IMU are exact.
    """
    speed = 1.0
    n = round(n_laps * 2 * math.pi * radius_m / (speed * dt)) + 1
    t = np.arange(n) * dt
    yaw = speed / radius_m * t
    x, y = radius_m * np.sin(yaw), -radius_m * np.cos(yaw)
    z = loop_terrain(x, y)
    gx = 0.3 / 6.0 * np.cos(x / 6.0) * np.cos(y / 9.0)
    gy = -0.3 / 9.0 * np.sin(x / 6.0) * np.sin(y / 9.0)
    pitch = -np.arctan(gx * np.cos(yaw) + gy * np.sin(yaw))
    roll = np.arctan(-gx * np.sin(yaw) + gy * np.cos(yaw))
    c, s = np.cos(yaw[:-1]), np.sin(yaw[:-1])
    ddx, ddy = np.diff(x), np.diff(y)
    odom = np.zeros((n, 3))
    odom[1:] = np.column_stack([c * ddx + s * ddy, -s * ddx + c * ddy, wrap_angle(np.diff(yaw))])
    gyro = np.zeros((n, 3))
    gyro[1:, 2] = speed / radius_m
    return SensorLog(
        t=t,
        truth_xyz=np.column_stack([x, y, z]),
        truth_quat_xyzw=quat_from_rpy(roll, pitch, yaw).reshape(n, 4),
        odom_delta=odom,
        imu_rpy=np.column_stack([roll, pitch, wrap_angle(yaw)]),
        imu_gyro=gyro,
        world_id="test-circle",
    )


@pytest.fixture(scope="module")
def two_pass(small_camera):
    """Two laps of a 5 m circle with a frame per metre (the laps' frames 0.4 m apart)."""
    K, T, shape = small_camera
    log = _circle_log()
    return attach_frames(log, AnalyticTerrain(), every=10, K=K, T_base_cam=T, shape=shape)


def _drift(t: np.ndarray) -> np.ndarray:
    """A synthetic height drift: 0.3 m over the run plus a 5 cm wobble, 0 at the start."""
    return 0.3 * t / t[-1] + 0.05 * np.sin(2 * np.pi * t / 15.0)


def _lap_maps(log: SensorLog, traj: Trajectory, bounds) -> tuple:
    """Maps of the first and of the second lap's frames alone, placed with ``traj``."""
    fr = log.frames
    half = log.t[fr.step] < 0.5 * log.t[-1]
    cfg = MapConfig(resolution=0.1, fill=False, bounds=bounds, terrain_height="never")
    out = []
    for sel in (half, ~half):
        part = DepthFrames(fr.step[sel], fr.depth_mm[sel], fr.K, fr.T_base_cam)
        out.append(build_map(dataclasses.replace(log, frames=part), traj, cfg).height_map)
    return tuple(out)


def test_terrain_relative_height_removes_a_z_drift_from_a_two_pass_log(two_pass):
    log = two_pass
    truth = log.truth_trajectory()
    terrain = AnalyticTerrain()
    xyz = truth.xyz.copy()
    xyz[:, 2] += _drift(truth.t)
    drifted = Trajectory(truth.t, xyz, truth.quat_xyzw)

    ref = build_map(log, truth, MapConfig(resolution=0.1, fill=False))
    bounds = ref.stats["bounds"]
    # the 80 x 60 test camera: every pixel takes part (the default samples a 320 x 240 one)
    cfg = MapConfig(resolution=0.1, fill=False, bounds=bounds, terrain_pixel_stride=1)
    true_map = terrain.height_map(bounds, 0.1)
    e_ref = map_error(ref.height_map, true_map)
    assert e_ref.n_cells > 1000 and e_ref.rmse < 2e-3  # noise-free: depth quantisation only

    # with the heights given ("auto"), the drift stays: that is what the option is for
    raw = build_map(log, drifted, cfg)
    assert not raw.stats["terrain_height"] and raw.trajectory is drifted
    e_raw = map_error(raw.height_map, true_map)
    assert e_raw.rmse > 0.05

    for fit in ("plane", "offset"):
        reg = build_map(
            log, drifted, dataclasses.replace(cfg, terrain_height="always", terrain_fit=fit)
        )
        st = reg.stats
        assert st["terrain_height"] and st["terrain_frames_registered"] >= st["frames"] - 2
        # the corrected heights are in the trajectory: within millimetres of the truth
        z_err = reg.trajectory.xyz[:, 2] - truth.xyz[:, 2]
        assert np.sqrt(np.mean(z_err**2)) < 5e-3, fit
        np.testing.assert_array_equal(reg.trajectory.xyz[:, :2], truth.xyz[:, :2])
        e_reg = map_error(reg.height_map, true_map)
        assert e_reg.rmse < e_ref.rmse + 3e-3, fit
        assert e_reg.rmse < 0.1 * e_raw.rmse

        # the two passes agree: drifted, they are the drift apart
        a_raw, b_raw = _lap_maps(log, drifted, bounds)
        a_reg, b_reg = _lap_maps(log, reg.trajectory, bounds)
        a_ref, b_ref = _lap_maps(log, truth, bounds)
        d_raw = map_error(a_raw, b_raw)
        d_reg = map_error(a_reg, b_reg)
        d_ref = map_error(a_ref, b_ref)
        assert d_ref.n_cells > 500 and d_ref.rmse < 2e-3  # the laps overlap
        assert d_raw.rmse > 0.1
        assert d_reg.rmse < d_ref.rmse + 3e-3, fit


def test_ground_truth_and_given_heights_are_left_alone(two_pass):
    log = two_pass
    truth = log.truth_trajectory()
    cfg = MapConfig(resolution=0.1, fill=False)
    auto = build_map(log, truth, cfg)
    never = build_map(log, truth, dataclasses.replace(cfg, terrain_height="never"))
    assert auto.trajectory is truth and not auto.stats["terrain_height"]
    assert auto.stats["terrain_frames_registered"] == 0
    assert auto.height_map.equals(never.height_map)
    assert auto.raw.equals(never.raw)


def _planar(log: SensorLog) -> Trajectory:
    truth = log.truth_trajectory()
    return Trajectory.from_se2(
        log.t, truth.se2, z=0.0, roll_rad=log.imu_rpy[:, 0], pitch_rad=log.imu_rpy[:, 1]
    )


def test_planar_trajectories_get_terrain_relative_height_by_default(two_pass):
    log = two_pass
    planar = _planar(log)
    assert MapConfig().terrain_height == "auto"
    cfg = MapConfig(resolution=0.1, fill=False, terrain_pixel_stride=1)
    covs = np.tile(np.diag([1e-4, 1e-4, 1e-6]), (log.n_steps, 1, 1))
    res = build_map(log, planar, cfg, covariances=covs)
    assert res.stats["lifted"] and res.stats["terrain_height"]
    z_err = res.trajectory.xyz[:, 2] - log.truth_xyz[:, 2]
    assert np.sqrt(np.mean(z_err**2)) < 5e-3
    var = res.height_map.layers["variance"]
    assert np.all(np.isfinite(var[res.height_map.known_mask]))

    # "never" is the lift alone, exactly as before the option: the lifted trajectory, and
    # the same map as placing the frames with it (its heights are given: nothing registered)
    off = dataclasses.replace(cfg, terrain_height="never")
    lifted_only = build_map(log, planar, off, covariances=covs)
    assert lifted_only.stats["lifted"] and not lifted_only.stats["terrain_height"]
    lifted, _ = lift_trajectory(log, planar, covs)
    np.testing.assert_array_equal(lifted_only.trajectory.xyz, lifted.xyz)
    np.testing.assert_array_equal(lifted_only.trajectory.quat_xyzw, lifted.quat_xyzw)
    placed = build_map(log, lifted, cfg)
    assert not placed.stats["lifted"] and not placed.stats["terrain_height"]
    assert build_map(log, planar, off).height_map.equals(placed.height_map)
    assert not lifted_only.height_map.equals(res.height_map)


def test_the_registration_follows_the_lift_where_frames_do_not_overlap(two_pass):
    log = two_pass
    planar = _planar(log)
    # frames too far apart to overlap (every 6th: 6 m), and a strict overlap: nothing is
    # registered, and the heights are the lifted ones
    fr = log.frames
    sparse = dataclasses.replace(
        log, frames=DepthFrames(fr.step[::6], fr.depth_mm[::6], fr.K, fr.T_base_cam)
    )
    res = build_map(sparse, planar, MapConfig(resolution=0.1, fill=False, terrain_min_points=10**6))
    assert res.stats["terrain_height"] and res.stats["terrain_frames_registered"] == 0
    lifted, _ = lift_trajectory(sparse, planar)
    np.testing.assert_allclose(res.trajectory.xyz, lifted.xyz, atol=1e-12)


def test_plane_fit_recovers_the_offset_at_the_base_despite_a_tilt():
    rng = np.random.default_rng(0)
    th = TerrainHeight((-5.0, 5.0, -5.0, 5.0), 0.05, min_points=50, fit="plane", tilt_std_rad=0.01)
    ground = lambda x, y: 0.1 * x + 0.05 * np.sin(y)  # noqa: E731
    gx, gy = np.meshgrid(np.arange(0.4, 3.1, 0.02), np.arange(-1.6, 1.6, 0.02))
    xy = np.column_stack([gx.ravel(), gy.ravel()])  # the reference: every cell known
    th.add(np.column_stack([xy, ground(xy[:, 0], xy[:, 1])]))
    # a frame seen 4 cm too high and pitched by 5 mrad about the base at the origin
    new = rng.uniform(0.5, 3.0, size=(3000, 2)) - [0.0, 1.5]
    z = ground(new[:, 0], new[:, 1]) + 0.04 - 0.005 * new[:, 0]
    off, var, n = th.offset(np.column_stack([new, z]), (0.0, 0.0))
    assert n == 3000
    assert abs(off - 0.04) < 2e-3 and 0 < var < 1e-3
    med = TerrainHeight((-5.0, 5.0, -5.0, 5.0), 0.05, min_points=50, fit="offset")
    med.add(np.column_stack([xy, ground(xy[:, 0], xy[:, 1])]))
    off_med, _, _ = med.offset(np.column_stack([new, z]), (0.0, 0.0))
    assert abs(off_med - (0.04 - 0.005 * 1.75)) < 2e-3  # the median: at the points' centre
    # too few points on known cells, or none near the base: no offset
    off, _, n = th.offset(np.column_stack([new[:10], z[:10]]), (0.0, 0.0))
    assert math.isnan(off) and n == 10
    th_far = TerrainHeight((-5.0, 5.0, -5.0, 5.0), 0.05, radius_m=0.2)
    th_far.add(np.column_stack([xy, ground(xy[:, 0], xy[:, 1])]))
    assert math.isnan(th_far.offset(np.column_stack([new, z]), (0.0, 0.0))[0])


def test_height_corrections_are_interpolated_between_frames():
    t = np.linspace(0.0, 10.0, 11)
    traj = Trajectory(t, np.zeros((11, 3)), np.tile([0.0, 0.0, 0.0, 1.0], (11, 1)))
    cov6 = np.tile(np.eye(6), (11, 1, 1))
    out, cov = apply_height_corrections(traj, [2.0, 6.0], [0.1, 0.5], cov6, [0.01, 0.05])
    np.testing.assert_allclose(out.xyz[:, 2], np.interp(t, [2.0, 6.0], [0.1, 0.5]))
    assert out.xyz[0, 2] == 0.1 and out.xyz[-1, 2] == 0.5
    np.testing.assert_allclose(cov[:, 2, 2], np.interp(t, [2.0, 6.0], [0.01, 0.05]))
    np.testing.assert_array_equal(cov[:, 0, 0], 1.0)
    assert traj.xyz[4, 2] == 0.0  # the input is not changed
    with pytest.raises(InputError, match="frame_t"):
        apply_height_corrections(traj, [], [])


def test_terrain_options_load_from_toml_and_are_checked(tmp_path):
    path = tmp_path / "map.toml"
    path.write_text(
        'resolution = 0.05\nterrain_height = "always"\nterrain_fit = "offset"\n'
        "terrain_radius_m = 3.0\nterrain_min_points = 50\nterrain_pixel_stride = 2\n"
    )
    cfg = load_config(path, MapConfig)
    assert (cfg.terrain_height, cfg.terrain_fit, cfg.terrain_radius_m) == ("always", "offset", 3.0)
    assert (cfg.terrain_min_points, cfg.terrain_pixel_stride) == (50, 2)
    assert not any(k.startswith("terrain") for k in cfg.builder_options())
    for bad in (
        {"terrain_height": "on"},
        {"terrain_fit": "icp"},
        {"terrain_radius_m": "far"},
        {"terrain_radius_m": 0.0},
        {"terrain_min_points": 0},
    ):
        with pytest.raises(ConfigError, match="terrain"):
            from_dict(MapConfig, bad)
