"""Terrain-relative height: a z drift removed on a two-pass log, off where heights are given."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from locmap.config import from_dict, load_config
from locmap.errors import ConfigError, InputError
from locmap.geometry import quat_from_rpy, se3_from_xyz_rpy, wrap_angle
from locmap.sensorlog import DepthFrames, SensorLog
from locmap.trajectory import Trajectory
from mapping.build import MapConfig, build_map
from mapping.metrics import map_error
from mapping.poses import lift_trajectory
from mapping.synthetic import (
    AnalyticTerrain,
    attach_frames,
    loop_terrain,
    render_depth,
    to_depth_mm,
)
from mapping.terrain import TerrainHeight, apply_height_corrections, frame_jumps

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

    for fit, z_std in (("plane", None), ("offset", None), ("plane", 0.05)):
        reg = build_map(
            log,
            drifted,
            dataclasses.replace(
                cfg, terrain_height="always", terrain_fit=fit, terrain_z_std_per_m=z_std
            ),
        )
        st = reg.stats
        assert st["terrain_height"] and st["terrain_frames_registered"] >= st["frames"] - 2
        # no jump against the odometry (the xy are the truth's): the registrations count
        # (nearly) in full when weighed against the prior too
        assert st["terrain_mean_weight"] > (0.95 if z_std else 1.0 - 1e-12)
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
    assert cfg.terrain_z_std_per_m == 0.002  # the default
    path.write_text(path.read_text() + "terrain_z_std_per_m = inf\n")
    assert load_config(path, MapConfig).terrain_z_std_per_m == math.inf
    assert from_dict(MapConfig, {"terrain_z_std_per_m": 0.01}).terrain_z_std_per_m == 0.01
    assert MapConfig(terrain_z_std_per_m=None).terrain_z_std_per_m == math.inf  # writable
    assert (
        cfg.terrain_anchor_m == math.inf
        and MapConfig(terrain_anchor_m=None).terrain_anchor_m == math.inf
    )
    path.write_text(path.read_text() + "terrain_anchor_m = 30.0\n")
    assert load_config(path, MapConfig).terrain_anchor_m == 30.0
    assert (cfg.terrain_min_points, cfg.terrain_pixel_stride) == (50, 2)
    assert not any(k.startswith("terrain") for k in cfg.builder_options())
    for bad in (
        {"terrain_height": "on"},
        {"terrain_fit": "icp"},
        {"terrain_radius_m": "far"},
        {"terrain_radius_m": 0.0},
        {"terrain_min_points": 0},
        {"terrain_z_std_per_m": -1.0},
        {"terrain_z_std_per_m": "big"},
        {"terrain_anchor_m": -5.0},
        {"terrain_anchor_m": "far"},
    ):
        with pytest.raises(ConfigError, match="terrain"):
            from_dict(MapConfig, bad)


def test_frame_jumps_are_zero_for_odometry_and_see_a_jumped_fix(two_pass):
    log = two_pass
    planar = _planar(log)  # exact odometry: the truth is its dead reckoning
    idx = log.frames.step  # the trajectory's poses are the log's steps
    dist, jump = frame_jumps(log, planar, idx)
    assert dist[0] == 0.0 and jump[0] == 0.0
    # 1 m/s, a frame every 10 steps of 0.1 s: a metre between frames (chords of the circle)
    np.testing.assert_allclose(dist[1:], 1.0, rtol=1e-4)
    np.testing.assert_allclose(jump, 0.0, atol=1e-9)
    # one fix 2 m off (across the heading): that frame jumps 2 m, and the next one back
    se2 = planar.se2.copy()
    k = 7
    step = idx[k]
    se2[step, 0] += 2.0 * -np.sin(se2[step, 2])
    se2[step, 1] += 2.0 * np.cos(se2[step, 2])
    jumped = Trajectory.from_se2(log.t, se2, z=0.0)
    _, jump = frame_jumps(log, jumped, idx)
    np.testing.assert_allclose(jump[[k, k + 1]], 2.0, rtol=0.05)
    jump[[k, k + 1]] = 0.0
    np.testing.assert_allclose(jump, 0.0, atol=1e-9)


def _jumpy_fixes(log: SensorLog) -> Trajectory:
    """The truth's x, y with 1 m of fresh noise per step (RSSI-like fixes), z 0, the IMU's tilt."""
    truth = log.truth_trajectory()
    se2 = truth.se2.copy()
    se2[:, :2] += np.random.default_rng(3).normal(scale=1.0, size=(len(se2), 2))
    return Trajectory.from_se2(
        log.t, se2, z=0.0, roll_rad=log.imu_rpy[:, 0], pitch_rad=log.imu_rpy[:, 1]
    )


def _z_rmse(res, truth: Trajectory) -> float:
    return float(np.sqrt(np.mean((res.trajectory.xyz[:, 2] - truth.xyz[:, 2]) ** 2)))


def test_weighted_registration_keeps_the_lift_where_jumping_fixes_meet_a_slope(two_pass):
    """Fixes that jump by a metre (as RSSI's) against exact odometry: weighed, the height
    stays near the (here exact) lift; in full, each registration adds slope x jump."""
    log = two_pass
    truth = log.truth_trajectory()
    jumpy = _jumpy_fixes(log)
    cfg = MapConfig(resolution=0.1, fill=False, terrain_pixel_stride=1, terrain_z_std_per_m=None)
    full = build_map(log, jumpy, cfg)
    weighed = build_map(log, jumpy, dataclasses.replace(cfg, terrain_z_std_per_m=0.01))
    default = build_map(log, jumpy, MapConfig(resolution=0.1, fill=False, terrain_pixel_stride=1))
    lift_only = build_map(log, jumpy, dataclasses.replace(cfg, terrain_height="never"))

    e_full, e_weighed, e_lift = (
        _z_rmse(full, truth),
        _z_rmse(weighed, truth),
        _z_rmse(lift_only, truth),
    )
    # None is stored as inf (what TOML, without null, can say): every offset in full
    assert cfg.terrain_z_std_per_m == math.inf
    assert full.stats["terrain_mean_weight"] == 1.0
    assert full.stats["terrain_frames_registered"] > 0.5 * full.stats["frames"]
    assert weighed.stats["terrain_frames_registered"] == full.stats["terrain_frames_registered"]
    assert weighed.stats["terrain_mean_weight"] < 0.3 < full.stats["terrain_mean_weight"]
    assert e_lift < 0.02 < e_full  # exact odometry: the lift is right, the chain wanders
    assert e_weighed < 0.5 * e_full
    assert _z_rmse(default, truth) < 0.5 * e_full  # the default weighs too (less than 0.01 does)
    assert default.stats["terrain_mean_weight"] < weighed.stats["terrain_mean_weight"]
    # the weighted registration is the default
    assert MapConfig().terrain_z_std_per_m == 0.002


def test_weight_follows_the_kalman_gain_of_the_increment(small_camera):
    """One frame on a 20 % slope, 0.1 m too high against a reference: the share of the
    offset applied is ``q / (q + R)``, ``q`` from the distance, ``R`` the registration's
    variance plus slope^2 x jump^2; without a distance, the offset in full."""
    K, T_bc, shape = small_camera
    slope = 0.2
    ground = AnalyticTerrain(base=lambda x, y: slope * np.asarray(x) + 0.0 * np.asarray(y))
    T_wb = se3_from_xyz_rpy([0.0, 0.0, 0.0], 0.0, -math.atan(slope), 0.0)
    depth = to_depth_mm(render_depth(ground, K, T_wb @ T_bc, shape))
    ref_xy = np.stack(np.meshgrid(np.arange(-1, 6, 0.05), np.arange(-4, 4, 0.05)), -1)
    ref_xy = ref_xy.reshape(-1, 2)
    reference = np.column_stack([ref_xy, slope * ref_xy[:, 0]])
    high = T_wb.copy()
    high[2, 3] += 0.1
    kw = dict(min_points=10, pixel_stride=1, fit="offset")
    results = {}
    for name, z_std, dist, jump in (
        ("full", None, None, 0.0),
        ("no-distance", 0.05, None, 1.0),
        ("still", 0.05, 1.0, 0.0),
        ("jumped", 0.05, 1.0, 1.0),
    ):
        th = TerrainHeight((-2.0, 8.0, -5.0, 5.0), 0.05, z_std_per_m=z_std, **kw)
        th.add(reference)
        T, _ = th.register(depth, K, high, T_bc, t=0.0, distance_m=dist, jump_m=jump)
        results[name] = (T[2, 3], th.frame_weight[-1])
    assert abs(results["full"][0]) < 5e-3 and results["full"][1] == 1.0
    assert results["no-distance"] == results["full"]
    # no jump: R is the registration's own variance v (spread and tilt lever arm) only
    q = (0.05 * 1.0) ** 2
    w_still = results["still"][1]
    assert 0.95 < w_still < 1.0
    v = q * (1.0 - w_still) / w_still
    # a 1 m jump on a 20 % slope adds slope^2 x 1 m^2 = 0.04 m^2 to R: the gain ~ 0.06
    w = results["jumped"][1]
    assert abs(w - q / (q + v + slope**2 * 1.0**2)) < 1e-3
    assert abs(results["jumped"][0] - (0.1 - w * 0.1)) < 5e-3


def test_the_anchor_decays_the_correction_to_the_prior_in_closed_form(small_camera):
    """Frames that cannot be registered (an empty reference): the correction shrinks by
    exp(-d / anchor_m) per frame and the variance goes back to the prior's."""
    K, T_bc, shape = small_camera
    ground = AnalyticTerrain()
    T_wb = se3_from_xyz_rpy([0.0, 0.0, float(loop_terrain(0.0, 0.0))], 0.0, 0.0, 0.0)
    depth = to_depth_mm(render_depth(ground, K, T_wb @ T_bc, shape))
    th = TerrainHeight((-2.0, 8.0, -5.0, 5.0), 0.05, min_points=10**9, anchor_m=4.0)
    assert th.anchored and not TerrainHeight((0.0, 1.0, 0.0, 1.0), 0.05).anchored
    T, var = th.register(depth, K, T_wb, T_bc, t=0.0, prior_var_m2=0.01, distance_m=0.0)
    assert var == 0.01 and T[2, 3] == T_wb[2, 3]
    th.correction_m, th._var = 0.5, 0.09  # as after registrations that moved the height
    for k, (d, prior_var) in enumerate([(1.0, 0.012), (2.0, 0.02), (0.5, 0.021)]):
        c0, v0, p0 = th.correction_m, th._var, th._prior_var_last
        T, var = th.register(depth, K, T_wb, T_bc, t=1.0 + k, prior_var_m2=prior_var, distance_m=d)
        a = math.exp(-d / 4.0)
        assert th.correction_m == pytest.approx(a * c0, rel=1e-12)
        assert T[2, 3] == pytest.approx(T_wb[2, 3] + a * c0, rel=1e-12)
        # the prior's increment, then the blend toward the prior's variance
        assert var == pytest.approx(a * a * (v0 + prior_var - p0) + (1 - a * a) * prior_var)
    with pytest.raises(InputError, match="anchor_m"):
        TerrainHeight((0.0, 1.0, 0.0, 1.0), 0.05, anchor_m=0.0)


def test_the_anchor_holds_a_wandering_chain_at_the_lifts_height(two_pass):
    """Jumping fixes over exact odometry (the lift exact): the weighted registrations' chain
    wanders; anchored over 3 m, the height stays near the lift's; a very long anchor changes
    nothing. (Against the full registration the anchor barely acts: each frame's offset,
    applied in full, undoes its decay.)"""
    log = two_pass
    truth = log.truth_trajectory()
    jumpy = _jumpy_fixes(log)
    cfg = MapConfig(resolution=0.1, fill=False, terrain_pixel_stride=1, terrain_z_std_per_m=0.01)
    assert cfg.terrain_anchor_m == math.inf  # the default: no anchor
    weighed = build_map(log, jumpy, cfg)
    anchored = build_map(log, jumpy, dataclasses.replace(cfg, terrain_anchor_m=3.0))
    long = build_map(log, jumpy, dataclasses.replace(cfg, terrain_anchor_m=1e12))
    lift_only = build_map(log, jumpy, dataclasses.replace(cfg, terrain_height="never"))

    assert anchored.stats["terrain_frames_registered"] == weighed.stats["terrain_frames_registered"]
    assert _z_rmse(lift_only, truth) < 2.5e-3 < _z_rmse(weighed, truth)
    assert _z_rmse(anchored, truth) < 0.6 * _z_rmse(weighed, truth)
    assert _z_rmse(anchored, truth) < _z_rmse(lift_only, truth) + 1.5e-3
    np.testing.assert_allclose(long.trajectory.xyz, weighed.trajectory.xyz, atol=1e-9)
