"""Exploration runs: drive a route through a world, record a :class:`~locmap.sensorlog.SensorLog`.

:func:`explore` resolves the route (:mod:`locmap.sim.routes`: a boustrophedon coverage
route with lanes spaced for the camera's ground swath, or waypoints from a CSV file),
follows it with pure pursuit (:mod:`locmap.sim.pursuit`) in one of two drive modes
(:mod:`locmap.sim.drive`: ``physics`` in a pybullet world, or ``kinematic`` on the truth
surface, much faster), and records truth, odometry and IMU at 20 Hz, landmark
observations (range, bearing and elevation: a format-2 log), RSSI at 2 Hz and depth
keyframes every 0.5 m or 0.25 rad, in the DESIGN.md format.

The sensors are simulated from the recorded truth after the drive (vectorised), each from
its own random stream of the run seed, so the trajectory of a mode does not depend on which
sensors are on. A survey mode adds RSSI fingerprints (true x, y and readings) on a separate
lane pattern for training RSSI networks.
"""

from __future__ import annotations

import itertools
import math
import os
from dataclasses import dataclass

import numpy as np

from locmap.geometry import se3_from_xyz_quat, wrap_angle, yaw_from_quat
from locmap.sensorlog import DepthFrames, SensorLog
from locmap.sim.depth_camera import (
    DepthCamera,
    camera_extrinsics,
    camera_intrinsics,
    depth_to_mm,
)
from locmap.sim.drive import drive_route
from locmap.sim.explore_config import EXECUTION_ONLY, ExploreConfig
from locmap.sim.pursuit import PurePursuit
from locmap.sim.radio import RadioModel
from locmap.sim.registry import WorldSpec
from locmap.sim.routes import resolve_route, survey_points
from locmap.sim.rover import RoverParams
from locmap.sim.sensors import (
    imu_readings,
    landmark_observations,
    odometry_increments,
    sensor_noise,
)
from locmap.sim.terrain import Terrain, get_terrain

__all__ = ["ExplorationResult", "explore", "render_depth_frames", "simulate_sensors"]


@dataclass
class ExplorationResult:
    """What :func:`explore` returns.

    Attributes
    ----------
    log : SensorLog
    route : (K, 2) float64
        The waypoints driven.
    events : list of dict
        Stuck, recovery and skip events (physics mode): ``{"t", "kind", "s"}``.
    stats : dict
        ``distance_m``, ``duration_s``, ``route_length_m``, ``progress_m`` (along the route),
        ``frames``, ``wall_s``, ``ended`` (why the run ended).
    """

    log: SensorLog
    route: np.ndarray
    events: list
    stats: dict


def _keyframes(xyz: np.ndarray, quat: np.ndarray, dist_m: float, angle_rad: float) -> np.ndarray:
    yaw = np.asarray(yaw_from_quat(quat), dtype=float).reshape(-1)
    keep = [0]
    for i in range(1, xyz.shape[0]):
        j = keep[-1]
        if (
            math.hypot(xyz[i, 0] - xyz[j, 0], xyz[i, 1] - xyz[j, 1]) >= dist_m
            or abs(wrap_angle(yaw[i] - yaw[j])) >= angle_rad
        ):
            keep.append(i)
    return np.array(keep, dtype=np.int64)


def explore(
    world: str | os.PathLike | WorldSpec | Terrain,
    seed: int | None = 0,
    config: ExploreConfig | None = None,
    *,
    route=None,
    rover: RoverParams | None = None,
    progress: bool | None = None,
) -> ExplorationResult:
    """Drive a route through a world and record everything the rover senses.

    Parameters
    ----------
    world : str, WorldSpec or Terrain
        Registered id, spec, TOML file or terrain.
    seed : int or None
        Fixes all sensor noise (the world's terrain, landmarks, anchors and shadowing are
        fixed by the world's own seed). Same world, config and seed: identical log.
    config : ExploreConfig, optional
    route : (K, 2) array_like, optional
        Waypoints; overrides ``config.route_csv`` and the coverage route.
    rover : RoverParams, optional
    progress : bool, optional
        tqdm bars over the route's length and the depth frames; None (the default) leaves
        it to tqdm: on when stderr is a terminal.

    Returns
    -------
    ExplorationResult
    """
    import time

    wall0 = time.perf_counter()
    cfg = config or ExploreConfig()
    terrain = world if isinstance(world, Terrain) else get_terrain(world)
    spec = terrain.spec
    params = rover or spec.rover  # the world version fixes the drive (v1: effort-limited)
    waypoints = resolve_route(terrain, cfg, route, params)
    pp = PurePursuit(
        waypoints,
        lookahead_m=cfg.lookahead_m,
        speed_m_s=cfg.speed_m_s,
        max_yaw_rate=cfg.max_yaw_rate_rad_s,
        min_turn_radius_m=max(1.0, 1.1 * params.min_turn_radius_m),
    )
    xyz, quat, events, ended = drive_route(
        terrain, pp, cfg, params, progress=progress, desc=f"explore {spec.id} ({cfg.mode})"
    )
    log = simulate_sensors(terrain, xyz, quat, cfg, seed, params, progress=progress)
    log.config.update(
        {
            "mode": cfg.mode,
            "route": {
                "waypoints": np.asarray(waypoints).round(6).tolist(),
                "length_m": round(pp.length, 6),
            },
        }
    )
    d = np.hypot(*np.diff(xyz[:, :2], axis=0).T).sum() if len(xyz) > 1 else 0.0
    stats = {
        "steps": log.n_steps,
        "duration_s": float(log.t[-1]),
        "distance_m": float(d),
        "route_length_m": pp.length,
        "progress_m": float(pp.progress),
        "frames": 0 if log.frames is None else len(log.frames),
        "landmark_observations": len(log.landmarks),
        "ended": ended,
        "events": len(events),
        "wall_s": time.perf_counter() - wall0,
    }
    return ExplorationResult(log=log, route=np.asarray(waypoints), events=events, stats=stats)


def _render_chunk(task) -> np.ndarray:
    spec, camera, params, poses, seeds = task
    terrain = get_terrain(spec)
    with DepthCamera(terrain, camera, params) as cam:
        out = np.zeros((len(poses), cam.height, cam.width), np.uint16)
        for k, T in enumerate(poses):
            rng = None if seeds is None else np.random.default_rng(seeds[k])
            out[k] = depth_to_mm(cam.render(T, rng))
    return out


def render_depth_frames(
    terrain: Terrain,
    poses: np.ndarray,
    camera,
    params: RoverParams | None = None,
    seeds=None,
    *,
    workers: int = 1,
    progress: bool | None = False,
) -> np.ndarray:
    """Depth frames (F, H, W) uint16 millimetres at base poses (F, 4, 4).

    Each frame draws its noise from its own seed (``seeds[k]``, e.g. ``SeedSequence.spawn``;
    None = no noise), so the frames do not depend on how they are split: with
    ``workers > 1`` contiguous chunks render in parallel processes
    (:func:`locmap.parallel.map_tasks`), each with its own render client. ``progress``: a
    tqdm bar over the frames (None: when stderr is a terminal).
    """
    from locmap.parallel import map_tasks

    params = params or RoverParams()
    poses = np.asarray(poses, dtype=float).reshape(-1, 4, 4)
    n = poses.shape[0]
    if n == 0:
        return np.zeros((0, camera.height, camera.width), np.uint16)
    n_chunks = 1 if workers == 1 else min(n, 4 * workers)
    bounds = np.linspace(0, n, n_chunks + 1).round().astype(int)
    # a Terrain built from a spec is rebuilt (cheaply, same bits) in each worker
    spec = terrain.spec
    tasks = [
        (spec, camera, params, poses[a:b], None if seeds is None else list(seeds[a:b]))
        for a, b in itertools.pairwise(bounds)
        if b > a
    ]
    if workers == 1:
        with DepthCamera(terrain, camera, params) as cam:
            out = np.zeros((n, cam.height, cam.width), np.uint16)
            from tqdm import tqdm

            disable = None if progress is None else not progress
            for k in tqdm(range(n), desc="depth frames", leave=False, disable=disable):
                rng = None if seeds is None else np.random.default_rng(seeds[k])
                out[k] = depth_to_mm(cam.render(poses[k], rng))
        return out
    parts = map_tasks(_render_chunk, tasks, workers=workers, progress=progress, desc="depth frames")
    return np.concatenate(parts, axis=0)


def simulate_sensors(
    terrain: Terrain,
    xyz: np.ndarray,
    quat: np.ndarray,
    cfg: ExploreConfig,
    seed: int | None,
    params: RoverParams | None = None,
    *,
    progress: bool | None = False,
) -> SensorLog:
    """The SensorLog of a recorded true trajectory: every sensor of ``cfg.sensors``.

    Parameters
    ----------
    terrain : Terrain
    xyz : (N, 3) array_like
        True base positions at ``cfg.rate_hz``.
    quat : (N, 4) array_like
        True orientations.
    cfg : ExploreConfig
    seed : int or None
    params : RoverParams, optional
    progress : bool, optional
        A tqdm bar over the depth frames (None: when stderr is a terminal).

    Returns
    -------
    SensorLog
    """
    from locmap.config import to_dict

    params = params or RoverParams()
    sc = cfg.sensors
    xyz = np.asarray(xyz, dtype=float)
    quat = np.asarray(quat, dtype=float)
    n = xyz.shape[0]
    dt = 1.0 / cfg.rate_hz
    t = np.arange(n) * dt
    # one stream per sensor; the landmark elevation (7th, format 2) was added after the
    # others, so that it moves none of their draws (spawn(7)[:6] == spawn(6))
    streams = np.random.SeedSequence(seed).spawn(7)
    rngs = [np.random.default_rng(s) for s in streams]
    on = sc.noise
    yaw = np.asarray(yaw_from_quat(quat), dtype=float).reshape(n)
    se2 = np.column_stack([xyz[:, :2], yaw])
    odom = odometry_increments(se2, dt, sc.odometry, rngs[0] if on else None)
    imu_rpy, gyro = imu_readings(quat, dt, sc.imu, rngs[1] if on else None)

    every = max(1, round(cfg.rate_hz / sc.landmarks.rate_hz))
    lm_steps = np.arange(0, n, every)
    landmarks = landmark_observations(
        se2,
        terrain.landmarks,
        lm_steps,
        sc.landmarks,
        rngs[2] if on else None,
        base_z=xyz[:, 2],
        elevation_rng=rngs[6] if on else None,
    )

    rssi = anchors = survey_xy = survey_rssi = None
    if sc.radio.enabled and terrain.anchors.shape[0]:
        radio = RadioModel.for_terrain(terrain, sc.radio)
        anchors = terrain.anchors
        rssi = np.full((n, anchors.shape[0]), np.nan)
        every = max(1, round(cfg.rate_hz / sc.radio.rate_hz))
        r_steps = np.arange(0, n, every)
        ant = xyz[r_steps] + np.array([0.0, 0.0, sc.radio.antenna_height_m])
        rssi[r_steps] = radio.read(ant, rngs[3] if on else None)
        if cfg.survey.enabled:
            survey_xy = survey_points(terrain, cfg.survey)
            z = terrain.height(survey_xy[:, 0], survey_xy[:, 1])
            ground_to_antenna = params.base_height_m + sc.radio.antenna_height_m
            spos = np.column_stack([survey_xy, z + ground_to_antenna])
            survey_rssi = radio.read(spos, rngs[4] if on else None)

    frames = None
    if sc.camera.enabled:
        keys = _keyframes(xyz, quat, cfg.keyframe_distance_m, cfg.keyframe_angle_rad)
        poses = se3_from_xyz_quat(xyz[keys], quat[keys])
        seeds = streams[5].spawn(keys.size) if on else None
        depth = render_depth_frames(
            terrain, poses, sc.camera, params, seeds, workers=cfg.workers, progress=progress
        )
        frames = DepthFrames(
            step=keys,
            depth_mm=depth,
            K=camera_intrinsics(sc.camera),
            T_base_cam=camera_extrinsics(sc.camera, params),
        )

    config = {
        "generator": "locmap.sim.explore",
        "world": to_dict(terrain.spec),
        # only what shapes the log: how many processes rendered it must not change its bytes
        "explore": {k: v for k, v in to_dict(cfg).items() if k not in EXECUTION_ONLY},
        "rover": params.to_dict(),
        "landmark_kind": terrain.landmark_kind,
    }
    return SensorLog(
        t=t,
        truth_xyz=xyz,
        truth_quat_xyzw=quat,
        odom_delta=odom,
        imu_rpy=imu_rpy,
        imu_gyro=gyro,
        landmarks=landmarks,
        world_landmarks=terrain.landmarks,
        rssi_dbm=rssi,
        rssi_anchors=anchors,
        frames=frames,
        survey_xy=survey_xy,
        survey_rssi_dbm=survey_rssi,
        world_id=terrain.spec.id,
        seed=seed,
        config=config,
        noise=sensor_noise(sc),
    )
