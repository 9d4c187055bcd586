"""Exploration runs: routes, pure pursuit, kinematic and physics logs, determinism, survey."""

from __future__ import annotations

import math
from pathlib import Path

import h5py
import numpy as np
import pytest

from locmap.errors import ConfigError, DatasetFormatError
from locmap.geometry import se2_compose, yaw_from_quat
from locmap.sensorlog import read_sensorlog, write_sensorlog
from locmap.sim.depth_camera import CameraConfig
from locmap.sim.drive import _kinematic_pose
from locmap.sim.exploration import explore
from locmap.sim.explore_config import ExploreConfig, StuckConfig, SurveyConfig
from locmap.sim.pursuit import PurePursuit
from locmap.sim.registry import DemSpec, WorldSpec
from locmap.sim.routes import coverage_route, read_route_csv, resolve_route, validate_route
from locmap.sim.rover import RoverParams
from locmap.sim.sensors import SensorsConfig
from locmap.sim.terrain import Terrain, get_terrain

ROUTE = Path(__file__).resolve().parents[2] / "data" / "worlds" / "tiny-route.csv"
NO_CAMERA = SensorsConfig(camera=CameraConfig(enabled=False))


def test_coverage_route_lanes():
    t = get_terrain("lunar-small-v0")
    r = coverage_route(t, 4.0, margin_m=3.0, min_turn_radius_m=1.0)
    assert np.all(t.contains(r[:, 0], r[:, 1], margin=3.0 - 1e-9))
    ys = np.unique(r[:, 1])
    assert np.allclose(np.diff(ys), 4.0)
    assert np.all(r[::2, 1] == r[1::2, 1])  # each lane: start and end at one y
    # narrow lanes: skip-row order, every turn spans two spacings
    narrow = coverage_route(t, 1.5, margin_m=3.0, min_turn_radius_m=1.25)
    lanes = narrow[::2, 1]
    jumps = np.abs(np.diff(lanes))
    assert np.sum(np.isclose(jumps, 3.0)) >= len(jumps) - 1
    assert len(np.unique(lanes)) == len(lanes)


def test_route_csv_and_validation(tmp_path):
    r = read_route_csv(ROUTE)
    assert r.shape == (4, 2) and r[0].tolist() == [-4.0, -2.0]
    (tmp_path / "bad.csv").write_text("x,y\n1,2\n3,abc\n")
    with pytest.raises(DatasetFormatError, match=r"bad.csv:3"):
        read_route_csv(tmp_path / "bad.csv")
    (tmp_path / "one.csv").write_text("1,2\n")
    with pytest.raises(DatasetFormatError, match="at least 2"):
        read_route_csv(tmp_path / "one.csv")
    (tmp_path / "out.csv").write_text("# comment\n0,0\n1,0\n20,0\n")
    pts = read_route_csv(tmp_path / "out.csv")
    cfg = ExploreConfig(route_csv=str(tmp_path / "out.csv"))
    with pytest.raises(DatasetFormatError, match=r"out.csv:4.*outside world 'tiny-v0'"):
        resolve_route(get_terrain("tiny-v0"), cfg)
    with pytest.raises(ConfigError, match="outside"):
        validate_route(pts, get_terrain("tiny-v0"))


def test_pure_pursuit_converges_onto_the_line():
    pp = PurePursuit([[0.0, 0.0], [10.0, 0.0]], lookahead_m=1.0, speed_m_s=1.0, max_yaw_rate=1.0)
    pose = np.array([0.0, 1.0, 0.0])  # 1 m off the line
    for _ in range(400):
        v, w = pp.command(*pose)
        if pp.done:
            break
        pose = se2_compose(pose, [v * 0.05, 0.0, w * 0.05])
    assert pp.done and abs(pose[1]) < 0.05 and pose[0] == pytest.approx(10.0, abs=0.4)


def test_kinematic_pose_on_flat_ground_and_on_a_plane(tmp_path):
    p = RoverParams()
    flat = get_terrain("flat-v0").truth()
    xyz, roll, pitch = _kinematic_pose(flat, p, 1.0, 2.0, 0.4)
    assert xyz[2] == pytest.approx(p.base_height_m) and roll == 0 and pitch == 0
    res, n = 0.05, 200
    c = (np.arange(n) + 0.5) * res - n * res / 2
    X, _Y = np.meshgrid(c, c)
    np.save(tmp_path / "p.npy", 0.2 * X)  # rising to the east
    t = Terrain(
        WorldSpec(id="p", kind="dem", dem=DemSpec(path=str(tmp_path / "p.npy"), resolution_m=res))
    )
    _, roll, pitch = _kinematic_pose(t.truth(), p, 0.0, 0.0, 0.0)
    assert pitch == pytest.approx(-math.atan(0.2), abs=1e-3) and abs(roll) < 1e-9
    _, roll, pitch = _kinematic_pose(t.truth(), p, 0.0, 0.0, math.pi / 2)  # facing north
    assert roll == pytest.approx(-math.atan(0.2), abs=2e-3) and abs(pitch) < 1e-3


@pytest.fixture(scope="module")
def kinematic_run():
    cfg = ExploreConfig(route_csv=str(ROUTE), survey=SurveyConfig(enabled=True, lane_spacing_m=3.0))
    return explore("tiny-v0", seed=3, config=cfg)


def test_kinematic_log_content(kinematic_run, tmp_path):
    res = kinematic_run
    log = res.log
    assert res.stats["ended"] == "route complete"
    assert res.stats["progress_m"] >= res.stats["route_length_m"] - 0.3
    assert np.allclose(np.diff(log.t), 0.05)
    t = get_terrain("tiny-v0")
    assert np.all(t.contains(log.truth_xyz[:, 0], log.truth_xyz[:, 1], margin=1.0))
    # the rover stays on the ground: base height over the truth under it
    z_ground = t.truth().height_at(log.truth_xyz[:, 0], log.truth_xyz[:, 1], method="bilinear")
    assert np.all(np.abs(log.truth_xyz[:, 2] - z_ground - RoverParams().base_height_m) < 0.25)
    # RSSI at 2 Hz: every 10th row read, the others all NaN
    heard_rows = ~np.isnan(log.rssi_dbm).all(axis=1)
    assert np.array_equal(np.flatnonzero(heard_rows), np.arange(0, log.n_steps, 10))
    assert log.rssi_anchors.shape == (6, 3)
    # keyframes every 0.5 m or 0.25 rad
    f = log.frames
    assert f.depth_mm.dtype == np.uint16 and f.depth_mm.shape[1:] == (240, 320)
    xy = log.truth_xyz[f.step, :2]
    yaw = yaw_from_quat(log.truth_quat_xyzw[f.step])
    step = np.hypot(*np.diff(xy, axis=0).T)
    turn = np.abs(np.angle(np.exp(1j * np.diff(yaw))))
    assert np.all((step >= 0.5 - 1e-9) | (turn >= 0.25 - 1e-9))
    assert np.mean(f.depth_mm > 0) > 0.8
    # landmarks: rocks of the landmark size, within range
    assert len(log.landmarks) > 0 and log.landmarks.range_m.max() <= 10.0 + 0.3
    assert log.world_landmarks.shape == t.landmarks.shape == (t.landmarks.shape[0], 3)
    assert log.landmarks.has_elevation and len(log.landmarks.elevation_rad) == len(log.landmarks)
    assert log.noise.landmark_elevation_rad == 0.01
    # survey
    assert log.survey_xy.shape[1] == 2 and log.survey_rssi_dbm.shape == (len(log.survey_xy), 6)
    assert np.all(t.contains(log.survey_xy[:, 0], log.survey_xy[:, 1], margin=0.99))
    # config and noise
    assert log.config["world"]["id"] == "tiny-v0" and log.config["explore"]["mode"] == "kinematic"
    assert log.noise.rssi_db == 2.0
    # the file reads back
    path = write_sensorlog(tmp_path / "run.h5", log)
    back = read_sensorlog(path)
    for name in (
        "t",
        "truth_xyz",
        "truth_quat_xyzw",
        "odom_delta",
        "imu_rpy",
        "imu_gyro",
        "rssi_dbm",
        "survey_xy",
    ):
        assert np.array_equal(getattr(back, name), getattr(log, name), equal_nan=True), name
    assert np.array_equal(back.frames.depth_mm, f.depth_mm)
    assert back.config == log.config and back.world_id == "tiny-v0" and back.seed == 3
    # format 2: the elevation and the 3-D world landmarks come back
    with h5py.File(path) as h5:
        assert h5["meta"].attrs["format_version"] == 2 and "landmarks/elevation" in h5
    for name in ("step", "range_m", "bearing_rad", "id", "elevation_rad"):
        assert np.array_equal(getattr(back.landmarks, name), getattr(log.landmarks, name)), name
    assert np.array_equal(back.world_landmarks, log.world_landmarks)
    assert back.noise == log.noise


def test_noiseless_odometry_matches_the_truth():
    cfg = ExploreConfig(
        route_csv=str(ROUTE),
        max_time_s=6.0,
        sensors=SensorsConfig(noise=False, camera=CameraConfig(enabled=False)),
    )
    log = explore("tiny-v0", seed=0, config=cfg).log
    yaw = yaw_from_quat(log.truth_quat_xyzw)
    pose = np.array([log.truth_xyz[0, 0], log.truth_xyz[0, 1], yaw[0]])
    for i in range(1, log.n_steps):
        pose = se2_compose(pose, log.odom_delta[i])
    assert np.allclose(pose[:2], log.truth_xyz[-1, :2], atol=1e-9)
    assert log.noise.odom_xy_per_m == 0.0


def test_noiseless_elevation_is_the_true_geometry():
    cfg = ExploreConfig(
        route_csv=str(ROUTE),
        max_time_s=20.0,
        sensors=SensorsConfig(noise=False, camera=CameraConfig(enabled=False)),
    )
    log = explore("tiny-v0", seed=0, config=cfg).log
    lm = log.landmarks
    assert len(lm) > 20 and log.noise.landmark_elevation_rad == 0.0
    w = log.world_landmarks[lm.id]
    base = log.truth_xyz[lm.step]
    horizontal = np.hypot(w[:, 0] - base[:, 0], w[:, 1] - base[:, 1])
    expect = np.arctan2(w[:, 2] - base[:, 2], horizontal)
    np.testing.assert_allclose(lm.elevation_rad, expect, rtol=0, atol=1e-9)
    np.testing.assert_allclose(lm.range_m, horizontal, rtol=0, atol=1e-9)


def test_elevation_leaves_every_other_array_of_the_log_alone(monkeypatch):
    """The format-2 log is the planar one plus elevation: no other draw moves."""
    t = get_terrain("tiny-v0")
    cfg = ExploreConfig(
        route_csv=str(ROUTE),
        max_time_s=20.0,
        sensors=NO_CAMERA,
        survey=SurveyConfig(enabled=True, lane_spacing_m=3.0),
    )
    full = explore(t, seed=5, config=cfg).log
    monkeypatch.setattr(t, "landmarks", t.landmarks[:, :2].copy())
    planar = explore(t, seed=5, config=cfg).log
    assert planar.landmarks.elevation_rad is None and full.landmarks.has_elevation
    for name in (
        "t",
        "truth_xyz",
        "truth_quat_xyzw",
        "odom_delta",
        "imu_rpy",
        "imu_gyro",
        "rssi_dbm",
        "survey_xy",
        "survey_rssi_dbm",
    ):
        assert np.array_equal(getattr(full, name), getattr(planar, name), equal_nan=True), name
    assert len(full.landmarks) > 20
    for name in ("step", "range_m", "bearing_rad", "id"):
        assert np.array_equal(getattr(full.landmarks, name), getattr(planar.landmarks, name))
    assert np.array_equal(full.world_landmarks[:, :2], planar.world_landmarks)


def test_kinematic_runs_are_identical_files(kinematic_run, tmp_path):
    cfg = ExploreConfig(route_csv=str(ROUTE), survey=SurveyConfig(enabled=True, lane_spacing_m=3.0))
    again = explore("tiny-v0", seed=3, config=cfg)
    a = write_sensorlog(tmp_path / "a.h5", kinematic_run.log)
    b = write_sensorlog(tmp_path / "b.h5", again.log)
    assert a.read_bytes() == b.read_bytes()
    other = explore(
        "tiny-v0",
        seed=4,
        config=ExploreConfig(route_csv=str(ROUTE), max_time_s=3.0, sensors=NO_CAMERA),
    )
    assert not np.array_equal(other.log.odom_delta[1:20], kinematic_run.log.odom_delta[1:20])


def test_physics_runs_follow_the_route_and_repeat_bit_for_bit(tmp_path):
    route = [[-4.0, -2.0], [1.0, -2.0], [3.0, 0.0]]
    cfg = ExploreConfig(
        mode="physics",
        sensors=SensorsConfig(camera=CameraConfig(enabled=True, width=64, height=48)),
    )
    a = explore("tiny-v0", seed=1, config=cfg, route=route)
    b = explore("tiny-v0", seed=1, config=cfg, route=route)
    assert a.stats["ended"] == "route complete" and not a.events
    fa = write_sensorlog(tmp_path / "a.h5", a.log)
    fb = write_sensorlog(tmp_path / "b.h5", b.log)
    assert fa.read_bytes() == fb.read_bytes()
    # pure pursuit in physics: close to the first leg (y = -2) once on it
    xy = a.log.truth_xyz[:, :2]
    leg = (xy[:, 0] > -3.0) & (xy[:, 0] < 0.0)
    assert np.abs(xy[leg, 1] + 2.0).max() < 0.3


@pytest.mark.slow
def test_physics_stuck_recovers_then_skips(tmp_path):
    # a 1 m high ridge across the route: the rover cannot climb it
    res = 0.05
    c = np.arange(0.5, 240) * res - 6.0
    X, _Y = np.meshgrid(c, (np.arange(0.5, 120) * res - 3.0))
    np.save(tmp_path / "ridge.npy", np.where(np.abs(X) < 0.3, 1.0, 0.0))
    spec = WorldSpec(
        id="ridge",
        kind="dem",
        collision_resolution_m=0.05,
        dem=DemSpec(path=str(tmp_path / "ridge.npy"), resolution_m=res),
    )
    cfg = ExploreConfig(
        mode="physics",
        sensors=NO_CAMERA,
        stuck=StuckConfig(window_s=3.0, reverse_s=1.5, max_recoveries=2, skip_m=3.0),
    )
    res_ = explore(Terrain(spec), seed=0, config=cfg, route=[[-4.0, 0.0], [4.0, 0.0]])
    kinds = [e["kind"] for e in res_.events]
    assert kinds[:3] == ["stuck", "stuck", "skip"]
    assert res_.log.truth_xyz[:, 0].max() < 0.0  # never crossed
    assert res_.stats["ended"] == "route complete"


@pytest.mark.slow
def test_depth_frames_do_not_depend_on_the_number_of_workers():
    from locmap.sim.exploration import render_depth_frames

    t = get_terrain("tiny-v0")
    res = explore(
        "tiny-v0",
        seed=0,
        config=ExploreConfig(route_csv=str(ROUTE), max_time_s=4.0, sensors=NO_CAMERA),
    )
    from locmap.geometry import se3_from_xyz_quat

    poses = se3_from_xyz_quat(res.log.truth_xyz[::10], res.log.truth_quat_xyzw[::10])
    cam = CameraConfig(width=64, height=48)
    seeds = np.random.SeedSequence(7).spawn(len(poses))
    one = render_depth_frames(t, poses, cam, seeds=seeds, workers=1)
    two = render_depth_frames(t, poses, cam, seeds=seeds, workers=2)
    assert one.shape == (len(poses), 48, 64) and np.mean(one > 0) > 0.8
    assert np.array_equal(one, two)
