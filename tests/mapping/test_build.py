"""The pipeline: lifting, end-to-end accuracy of both backends, yaw errors, bad input."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from locmap.errors import ConfigError, InputError
from locmap.geometry import se3_from_xyz_rpy
from locmap.localization import make_localizer, run_localizer
from locmap.sensorlog import DepthFrames
from locmap.trajectory import Trajectory
from mapping.build import MapConfig, build_height_map, build_map
from mapping.builder import HeightMapBuilder
from mapping.metrics import map_error
from mapping.poses import lift_trajectory
from mapping.synthetic import AnalyticTerrain, default_camera, render_depth, to_depth_mm


def _planar(log):
    """What a planar localizer returns for the true motion: z = 0, IMU roll and pitch."""
    truth = log.truth_trajectory()
    return Trajectory.from_se2(
        log.t, truth.se2, z=0.0, roll_rad=log.imu_rpy[:, 0], pitch_rad=log.imu_rpy[:, 1]
    )


def test_lifting_recovers_the_height_from_odometry_along_the_imu_attitude(framed_log):
    log = framed_log
    lifted, cov6 = lift_trajectory(log, _planar(log), np.zeros((log.n_steps, 3, 3)))
    truth = log.truth_trajectory()
    assert np.ptp(truth.xyz[:, 2]) > 0.05  # the drive climbs: there is something to recover
    np.testing.assert_allclose(lifted.xyz[:, 2], truth.xyz[:, 2], atol=2e-3)
    np.testing.assert_allclose(lifted.rpy[:, :2], log.imu_rpy[:, :2], atol=1e-9)
    np.testing.assert_allclose(lifted.yaw, truth.yaw, atol=1e-9)
    assert cov6.shape == (log.n_steps, 6, 6)
    assert np.all(np.diff(cov6[:, 2, 2]) >= 0) and cov6[-1, 2, 2] > 0
    # a full 3-D trajectory is left alone in "auto" mode, lifted in "always"
    same, _ = lift_trajectory(log, truth)
    assert same is truth
    forced, _ = lift_trajectory(log, truth, mode="always")
    np.testing.assert_allclose(forced.xyz[:, 2], truth.xyz[:, 2], atol=2e-3)
    with pytest.raises(InputError, match="covariances"):
        lift_trajectory(log, truth, np.full((log.n_steps, 3, 3), np.nan))


def test_lifted_height_of_a_noisy_log_stays_within_its_predicted_spread(noisy_framed_log):
    log = noisy_framed_log
    lifted, cov6 = lift_trajectory(log, _planar(log), np.zeros((log.n_steps, 3, 3)))
    err = lifted.xyz[:, 2] - log.truth_xyz[:, 2]
    sigma = np.sqrt(cov6[:, 2, 2])
    assert np.all(np.abs(err[1:]) < 5 * sigma[1:] + 1e-3)


def test_both_backends_map_the_surface_within_1cm_and_agree(framed_log, terrain):
    log = framed_log
    traj = log.truth_trajectory()
    grid = build_map(log, traj, MapConfig(resolution=0.05, fill=False))
    truth = terrain.height_map(grid.stats["bounds"], 0.05)
    eg = map_error(grid.height_map, truth)
    assert eg.n_cells > 2000 and eg.rmse < 0.01
    assert eg.rmse < 1e-3  # noiseless input: only the 1 mm depth quantisation is left
    cfg = MapConfig(
        resolution=0.02,
        backend="octree",
        voxel_size=0.01,
        fill=False,
        frame_stride=2,
        bounds=grid.stats["bounds"],
        engine="numpy",  # Algorithm 2 on the voxels; the Open3D traversal is checked below
    )
    octo = build_map(log, traj, cfg)
    truth2 = terrain.height_map(octo.stats["bounds"], 0.02)
    eo = map_error(octo.height_map, truth2)
    assert eo.n_cells > 5000 and eo.rmse < 0.01
    # Algorithm 2 takes voxel top faces: biased up by at most one voxel
    assert 0.0 < eo.bias < 0.01
    # the two maps agree where both measured (octree resampled to the grid's cells)
    both = map_error(octo.height_map.resample(0.05, method="mean"), grid.height_map)
    assert both.n_cells > 1000 and both.rmse < 0.01
    # thesis-faithful Open3D traversal, on a few frames: the same map as the numpy engine
    few = dataclasses.replace(cfg, frame_stride=10, voxel_size=0.02, resolution=0.04)
    a = build_map(log, traj, dataclasses.replace(few, engine="numpy")).height_map
    b = build_map(log, traj, dataclasses.replace(few, engine="open3d")).height_map
    assert a.equals(b) and a.coverage > 0


def _bump_scene(backend, yaw_error, **options):
    bump = (2.3, 0.0, 0.2, 0.12)
    terrain = AnalyticTerrain(base=lambda x, y: np.zeros(np.broadcast(x, y).shape), bumps=(bump,))
    K, T_bc = default_camera(160, 120)
    T_true = se3_from_xyz_rpy([0.0, 0.0, 0.0], 0.0, 0.0, 0.0)
    depth = to_depth_mm(render_depth(terrain, K, T_true @ T_bc, (120, 160)))
    T_est = se3_from_xyz_rpy([0.0, 0.0, 0.0], 0.0, 0.0, yaw_error)
    b = HeightMapBuilder((0.5, 4.0, -1.5, 1.5), 0.02, backend, **options)
    b.integrate_frame(depth, K, T_est @ T_bc)
    hm = b.height_map()
    X, Y = hm.cell_centers()
    w = np.where(hm.known_mask & (hm.z > 0.05), hm.z, 0.0)
    return np.array([(w * X).sum() / w.sum(), (w * Y).sum() / w.sum()]), w.sum()


@pytest.mark.parametrize(
    "backend, options",
    [("grid", {}), ("octree", {"voxel_size": 0.02, "engine": "numpy", "z_range": (-1, 2)})],
)
def test_a_known_yaw_error_displaces_a_feature_by_the_predicted_amount(backend, options):
    delta = 0.05
    c0, mass = _bump_scene(backend, 0.0, **options)
    c1, _ = _bump_scene(backend, delta, **options)
    assert mass > 1.0 and abs(c0[0] - 2.3) < 0.1  # the bump is seen where it is
    R = np.array([[np.cos(delta), -np.sin(delta)], [np.sin(delta), np.cos(delta)]])
    predicted = R @ c0 - c0  # a rotation about the base, which sits at the origin
    assert np.linalg.norm(predicted) > 0.1  # several cells
    np.testing.assert_allclose(c1 - c0, predicted, atol=0.01)


def test_a_worse_localizer_makes_a_map_that_says_it_is_unsure(noisy_framed_log):
    log = noisy_framed_log
    cfg = MapConfig(resolution=0.1, fill=False)
    noiseless_sensor = dataclasses.replace(cfg, depth_sigma=None, min_variance=1e-12)
    means, pose_part = [], []
    for drift in (0.0, 0.01, 0.1):
        loc = make_localizer(
            "perturbed-truth",
            drift_xy_per_m=drift,
            drift_yaw_per_m=drift / 10,
            drift_yaw_per_rad=drift,
        )
        traj, covs = run_localizer(log, loc, seed=0, progress=False)
        hm = build_map(log, traj, cfg, covariances=covs).height_map
        means.append(float(np.nanmean(hm.layers["variance"])))
        hm = build_map(log, traj, noiseless_sensor, covariances=covs).height_map
        pose_part.append(float(np.nanmean(hm.layers["variance"])))
    assert means[0] < means[1] < means[2]
    # the pose part alone grows with the square of the drift (10x drift: ~100x variance)
    assert pose_part[0] < 1e-10
    assert 30 < pose_part[2] / pose_part[1] < 300
    # dead reckoning: the planar estimate is lifted (the IMU's roll and pitch noise, about
    # 5 mm at the camera's 2-3 m lever, is there from the start); its map is least sure
    # where the rover came last (its covariance grows along the drive)
    dr, covs = run_localizer(log, make_localizer("dead-reckoning", log=log), progress=False)
    res = build_map(log, dr, noiseless_sensor, covariances=covs)
    assert res.stats["lifted"]
    var = res.height_map.layers["variance"]
    X, Y = res.height_map.cell_centers()
    start, end = log.truth_xyz[0, :2], log.truth_xyz[-1, :2]
    near_start = np.hypot(X - start[0], Y - start[1]) < 2.0
    near_end = np.hypot(X - end[0], Y - end[1]) < 2.0
    assert np.nanmean(var[near_end]) > 2 * np.nanmean(var[near_start])
    assert np.nanmean(var[near_start]) > 1e3 * pose_part[0]


def test_a_localizers_height_variance_is_the_pose_part_of_the_variance_layer(framed_log):
    # a 3-D trajectory (not lifted) with exact x, y, yaw and a height standard deviation of
    # 1 cm: every point's pose part is the height error itself (its coefficient is 1 whatever
    # the slope), fully correlated within a cell, so with a noiseless sensor each measured
    # cell's variance is exactly (1 cm)^2
    log = framed_log
    traj = log.truth_trajectory()
    n = len(traj)
    cfg = MapConfig(resolution=0.1, fill=False, depth_sigma=None, min_variance=1e-12)
    covs = np.zeros((n, 3, 3))
    z_var = np.full(n, 0.01**2)
    res = build_map(log, traj, cfg, covariances=covs, height_variances=z_var)
    assert not res.stats["lifted"]
    var = res.height_map.layers["variance"]
    known = np.isfinite(var)
    assert known.sum() > 100
    np.testing.assert_allclose(var[known], 0.01**2, rtol=1e-5)
    without = build_map(log, traj, cfg, covariances=covs).height_map.layers["variance"]
    assert np.nanmax(without) < 1e-10  # before: an unlifted pose's height counted as exact
    # a varying variance: cells see a weighted mix, between the smallest and the largest
    z_var = np.linspace(0.005, 0.02, n) ** 2
    var = build_map(log, traj, cfg, covariances=covs, height_variances=z_var).height_map
    v = var.layers["variance"][known]
    assert v.min() >= 0.005**2 * (1 - 1e-5) and v.max() <= 0.02**2 * (1 + 1e-5)
    # a lifted (planar) trajectory keeps the lift's own height variance
    planar = _planar(log)
    lifted = build_map(log, planar, cfg, covariances=covs).height_map.layers["variance"]
    given = build_map(log, planar, cfg, covariances=covs, height_variances=z_var)
    assert given.stats["lifted"]
    np.testing.assert_array_equal(given.height_map.layers["variance"], lifted)
    with pytest.raises(InputError, match="height_variances"):
        build_map(log, traj, cfg, covariances=covs, height_variances=np.zeros(n - 1))
    with pytest.raises(InputError, match="height_variances"):
        lift_trajectory(log, traj, covs, height_variances=np.full(n, -1.0))


def test_bad_input_is_an_error_before_any_work_or_a_reported_count(framed_log):
    log = framed_log
    traj = log.truth_trajectory()
    with pytest.raises(InputError, match="no depth frames"):
        build_map(dataclasses.replace(log, frames=None), traj)
    shifted = Trajectory(traj.t + 1000.0, traj.xyz, traj.quat_xyzw)
    with pytest.raises(InputError, match="has a pose"):
        build_map(log, shifted)
    with pytest.raises(InputError, match="covariances"):
        build_map(log, traj, covariances=np.zeros((3, 3, 3)))
    bad_k = dataclasses.replace(
        log, frames=dataclasses.replace(log.frames, K=np.diag([0.0, 1.0, 1.0]))
    )
    with pytest.raises(InputError, match="frames.K"):
        build_map(bad_k, traj)
    with pytest.raises(ConfigError, match="backend"):
        MapConfig(backend="voxels")

    # half the poses missing, some frames empty, tight bounds: counted, and a map comes out
    depth = log.frames.depth_mm.copy()
    depth[3] = 0
    depth[7] = 0
    holed = dataclasses.replace(
        log,
        frames=DepthFrames(log.frames.step, depth, log.frames.K, log.frames.T_base_cam),
    )
    half = traj[: len(traj) // 2]
    cfg = MapConfig(bounds=(-3.0, 3.0, -10.0, -6.0), fill=False)
    res = build_map(holed, half, cfg)
    st = res.stats
    assert st["frames_without_pose"] == 15 and st["frames"] == 15
    assert st["frames_empty"] == 2
    assert st["points_out_of_bounds"] > 0 and st["points_in"] > 0
    assert res.height_map.coverage > 0
    with pytest.warns(UserWarning, match="outside the map bounds"):
        build_height_map(holed, half, cfg)


def test_hole_filling_in_the_pipeline_keeps_the_measured_cells(framed_log, terrain):
    log = framed_log
    traj = log.truth_trajectory()
    res = build_map(log, traj, MapConfig(resolution=0.1, fill=True, fill_max_iterations=2))
    raw, hm = res.raw, res.height_map
    filled = hm.layers["filled"]
    assert filled.any() and not (filled & raw.known_mask).any()
    np.testing.assert_array_equal(hm.z[raw.known_mask], raw.z[raw.known_mask])
    truth = terrain.height_map(res.stats["bounds"], 0.1)
    assert map_error(hm, truth).rmse < 0.01  # smooth terrain: filling is nearly exact
    assert map_error(hm, truth).coverage == map_error(raw, truth).coverage


def test_per_frame_open3d_filters_in_the_builder(framed_log):
    log = framed_log
    fr = log.frames
    T_wb = log.truth_trajectory()[int(fr.step[5])].matrices()[0]
    depth = fr.depth_mm[5].copy()
    depth[10, 10] = 600  # a spurious near return: an outlier in the world cloud
    plain = HeightMapBuilder((-8, 8, -14, 2), 0.05)
    plain.integrate_frame(depth, fr.K, T_wb @ fr.T_base_cam)
    b = HeightMapBuilder((-8, 8, -14, 2), 0.05, voxel_down=0.05, outlier_neighbors=10)
    info = b.integrate_frame(depth, fr.K, T_wb @ fr.T_base_cam, np.diag([1e-4, 1e-4, 1e-5]))
    assert 0 < info["points"] < plain.stats["points_in"]
    assert b.stats["points_filtered_out"] == plain.stats["points_in"] - info["points"]
    hm = b.height_map()
    assert np.all(np.isfinite(hm.layers["variance"][hm.known_mask]))
    ref = plain.height_map()
    both = hm.known_mask & ref.known_mask
    # down-sampled centroids stay on the surface; the outlier is gone (it raised one cell)
    diff = np.abs(hm.z[both] - ref.z[both])
    assert np.count_nonzero(diff > 0.02) <= 1
    assert np.nanmax(hm.layers["max_z"]) < np.nanmax(ref.layers["max_z"]) - 0.1
