"""Exploration runs: drive a coverage route, record a :class:`~locmap.sensorlog.SensorLog`.

:func:`explore` plans a boustrophedon coverage route (lanes spaced for the camera's ground
swath) or takes a route from a CSV of waypoints, follows it with pure pursuit, and records
truth, odometry and IMU at 20 Hz, landmark observations, RSSI at 2 Hz and depth keyframes
every 0.5 m or 0.25 rad, in the DESIGN.md format. Two modes:

- ``physics``: the rover really drives in a pybullet :class:`~locmap.sim.world.World`
  (wheel velocity and steering position control); a rover that makes no progress is
  stuck: it backs up and tries again, and after ``stuck.max_recoveries`` attempts it skips
  ahead along the route;
- ``kinematic``: the planar pose follows the commands exactly (acceleration and turn-rate
  limited), and height, roll and pitch follow the terrain under the four wheels (the
  highest truth point under each tyre, a plane through the four contacts); no physics,
  much faster.

The sensors are simulated from the recorded truth after the drive (vectorised), each from
its own random stream of the run seed, so the trajectory of a mode does not depend on which
sensors are on. A survey mode adds RSSI fingerprints (true x, y and readings) on a separate
lane pattern for training RSSI networks.
"""

from __future__ import annotations

import csv
import itertools
import math
import os
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

import numpy as np

from locmap.errors import ConfigError, DatasetFormatError
from locmap.geometry import quat_from_rpy, se3_from_xyz_quat, wrap_angle, yaw_from_quat
from locmap.sensorlog import DepthFrames, SensorLog
from locmap.sim.registry import WorldSpec, _non_negative, _positive
from locmap.sim.rover import RoverParams
from locmap.sim.sensors import (
    DepthCamera,
    RadioModel,
    SensorsConfig,
    camera_footprint_width,
    depth_to_mm,
    imu_readings,
    landmark_observations,
    odometry_increments,
    sensor_noise,
)
from locmap.sim.terrain import Terrain, get_terrain

__all__ = [
    "ExplorationResult",
    "ExploreConfig",
    "PurePursuit",
    "StuckConfig",
    "SurveyConfig",
    "coverage_route",
    "explore",
    "plot_preview",
    "read_route_csv",
    "render_depth_frames",
    "resolve_route",
    "simulate_sensors",
    "survey_points",
    "validate_route",
]


@dataclass(frozen=True)
class SurveyConfig:
    """The RSSI fingerprint survey: readings at points along its own lanes.

    Lanes run along ``direction`` (across the exploration's lanes by default),
    ``lane_spacing_m`` apart, ``margin_m`` inside the world; a reading every ``spacing_m``.
    """

    enabled: bool = False
    spacing_m: float = 1.0
    lane_spacing_m: float = 4.0
    direction: Literal["x", "y"] = "y"
    margin_m: float = 1.0

    def __post_init__(self) -> None:
        _positive("survey", spacing_m=self.spacing_m, lane_spacing_m=self.lane_spacing_m)
        _non_negative("survey", margin_m=self.margin_m)
        if self.direction not in ("x", "y"):
            raise ConfigError(f"survey.direction: expected 'x' or 'y', got {self.direction!r}")


@dataclass(frozen=True)
class StuckConfig:
    """Stuck detection of the physics mode.

    Stuck: less than ``min_progress_m`` of progress along the route in ``window_s``. The
    rover then reverses at ``reverse_speed_m_s`` for ``reverse_s`` and tries again; after
    ``max_recoveries`` tries at one place it skips ``skip_m`` ahead along the route.
    """

    window_s: float = 5.0
    min_progress_m: float = 0.3
    reverse_s: float = 2.0
    reverse_speed_m_s: float = 0.5
    max_recoveries: int = 2
    skip_m: float = 4.0

    def __post_init__(self) -> None:
        _positive(
            "stuck",
            window_s=self.window_s,
            min_progress_m=self.min_progress_m,
            reverse_s=self.reverse_s,
            reverse_speed_m_s=self.reverse_speed_m_s,
            skip_m=self.skip_m,
        )
        if not isinstance(self.max_recoveries, int) or self.max_recoveries < 0:
            raise ConfigError(
                f"stuck.max_recoveries: must be an int >= 0, got {self.max_recoveries!r}"
            )


@dataclass(frozen=True)
class ExploreConfig:
    """An exploration run.

    Parameters
    ----------
    mode : {"kinematic", "physics"}
    rate_hz : float
        Log rate (truth, odometry, IMU).
    speed_m_s : float
        Cruise speed.
    max_accel_m_s2 : float
        Speed ramp of the commands.
    max_yaw_rate_rad_s : float
    lookahead_m : float
        Pure-pursuit look-ahead distance.
    lane_spacing_m : float or None
        Distance between coverage lanes; None = the camera's swath width times
        ``1 - lane_overlap``.
    lane_overlap : float
    lane_direction : {"x", "y"}
        Lanes run east-west (x) or north-south (y).
    margin_m : float
        Distance of the lanes from the world's boundary.
    max_lanes : int or None
        Only the first lanes of the pattern (short runs).
    route_csv : str or None
        Waypoints file (``x,y`` per line) replacing the coverage route.
    max_time_s, max_distance_m : float or None
        Stop earlier.
    keyframe_distance_m, keyframe_angle_rad : float
        A depth frame whenever the rover moved or turned this much since the last one.
    physics_hz, collision_resolution_m : float or None
        Override the world's (physics mode).
    workers : int
        Processes rendering the depth frames (the bulk of a kinematic run's time); the
        frames are the same for any number.
    max_frame_memory_gb : float
        A run whose depth frames would need more memory than this (estimated from the
        route's length before it starts; a SensorLog holds its frames in memory) is refused.
    sensors : SensorsConfig
    survey : SurveyConfig
    stuck : StuckConfig
    """

    mode: Literal["kinematic", "physics"] = "kinematic"
    rate_hz: float = 20.0
    speed_m_s: float = 1.0
    max_accel_m_s2: float = 0.5
    max_yaw_rate_rad_s: float = 0.8
    lookahead_m: float = 1.5
    lane_spacing_m: float | None = None
    lane_overlap: float = 0.2
    lane_direction: Literal["x", "y"] = "x"
    margin_m: float = 3.0
    max_lanes: int | None = None
    route_csv: str | None = None
    max_time_s: float | None = None
    max_distance_m: float | None = None
    keyframe_distance_m: float = 0.5
    keyframe_angle_rad: float = 0.25
    physics_hz: float | None = None
    collision_resolution_m: float | None = None
    workers: int = 1
    max_frame_memory_gb: float = 4.0
    sensors: SensorsConfig = field(default_factory=SensorsConfig)
    survey: SurveyConfig = field(default_factory=SurveyConfig)
    stuck: StuckConfig = field(default_factory=StuckConfig)

    def __post_init__(self) -> None:
        if self.mode not in ("kinematic", "physics"):
            raise ConfigError(f"mode: expected 'kinematic' or 'physics', got {self.mode!r}")
        _positive(
            "explore",
            rate_hz=self.rate_hz,
            speed_m_s=self.speed_m_s,
            max_accel_m_s2=self.max_accel_m_s2,
            max_yaw_rate_rad_s=self.max_yaw_rate_rad_s,
            lookahead_m=self.lookahead_m,
            keyframe_distance_m=self.keyframe_distance_m,
            keyframe_angle_rad=self.keyframe_angle_rad,
        )
        _non_negative("explore", margin_m=self.margin_m)
        if not 0 <= self.lane_overlap < 1:
            raise ConfigError(f"lane_overlap: must be in [0, 1), got {self.lane_overlap!r}")
        if self.lane_direction not in ("x", "y"):
            raise ConfigError(f"lane_direction: expected 'x' or 'y', got {self.lane_direction!r}")
        for name in (
            "lane_spacing_m",
            "max_time_s",
            "max_distance_m",
            "physics_hz",
            "collision_resolution_m",
        ):
            v = getattr(self, name)
            if v is not None:
                _positive("explore", **{name: v})
        if self.max_lanes is not None and (
            not isinstance(self.max_lanes, int) or self.max_lanes < 1
        ):
            raise ConfigError(f"max_lanes: must be an int >= 1, got {self.max_lanes!r}")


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


# --------------------------------------------------------------------------------- routes


def read_route_csv(path: str | os.PathLike) -> np.ndarray:
    """Waypoints (K, 2) from a CSV file of ``x,y`` rows (metres, world frame).

    A header line (any non-numeric first row) and ``#`` comment lines are skipped; extra
    columns are ignored.

    Raises
    ------
    DatasetFormatError
        Missing file, a row without two numbers (with its line), or fewer than 2 waypoints.
    """
    return _read_route_rows(path)[0]


def _read_route_rows(path: str | os.PathLike) -> tuple[np.ndarray, np.ndarray]:
    """Waypoints (K, 2) and the 1-based line number of each."""
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise DatasetFormatError("route file not found", path=p) from None
    except (OSError, UnicodeDecodeError) as exc:
        raise DatasetFormatError(f"cannot read route file ({exc})", path=p) from None
    pts = []
    first = True
    for lineno, row in enumerate(csv.reader(text.splitlines()), start=1):
        if not row or not "".join(row).strip() or row[0].lstrip().startswith("#"):
            continue
        if len(row) < 2:
            raise DatasetFormatError(f"expected 'x,y', got {','.join(row)!r}", path=p, line=lineno)
        try:
            x, y = float(row[0]), float(row[1])
        except ValueError:
            if first:
                first = False
                continue  # header
            raise DatasetFormatError(
                f"expected two numbers, got {row[0].strip()!r}, {row[1].strip()!r}",
                path=p,
                line=lineno,
            ) from None
        first = False
        if not (math.isfinite(x) and math.isfinite(y)):
            raise DatasetFormatError("non-finite coordinate", path=p, line=lineno)
        pts.append((x, y, lineno))
    if len(pts) < 2:
        raise DatasetFormatError(f"a route needs at least 2 waypoints, found {len(pts)}", path=p)
    arr = np.array(pts, dtype=float)
    return arr[:, :2], arr[:, 2].astype(int)


def validate_route(
    route,
    terrain: Terrain,
    *,
    margin_m: float = 1.2,
    source: str | None = None,
    lines=None,
) -> np.ndarray:
    """Check that waypoints lie inside the world (``margin_m`` from the boundary).

    Parameters
    ----------
    route : (K, 2) array_like
    terrain : Terrain
    margin_m : float
    source : str, optional
        The route's file, for the error message.
    lines : (K,) array_like of int, optional
        Line numbers of the waypoints in ``source``.

    Raises
    ------
    DatasetFormatError
        With ``source``: naming the file (and line) of the first bad waypoint.
    ConfigError
        Without a source.
    """
    r = np.asarray(route, dtype=float)
    if r.ndim != 2 or r.shape[1] != 2 or r.shape[0] < 2:
        raise ConfigError(f"route: expected (K >= 2, 2) waypoints, got shape {r.shape}")
    inside = terrain.contains(r[:, 0], r[:, 1], margin=margin_m)
    if not inside.all():
        k = int(np.flatnonzero(~inside)[0])
        x0, x1, y0, y1 = terrain.extent
        msg = (
            f"waypoint ({r[k, 0]:g}, {r[k, 1]:g}) is outside world {terrain.spec.id!r} "
            f"(x {x0:g}..{x1:g}, y {y0:g}..{y1:g}, keep {margin_m:g} m from the edge)"
        )
        if source is not None:
            line = int(lines[k]) if lines is not None and k < len(lines) else None
            raise DatasetFormatError(msg, path=source, line=line)
        raise ConfigError(f"route: {msg}")
    return r


def coverage_route(
    terrain: Terrain,
    lane_spacing_m: float,
    *,
    margin_m: float = 3.0,
    direction: str = "x",
    min_turn_radius_m: float = 1.5,
    max_lanes: int | None = None,
) -> np.ndarray:
    """A boustrophedon route over the world: lanes and their end points as waypoints.

    When the lanes are closer than two turn radii the lanes are visited in skip-row order
    (every other lane out, the rest back), so that every turn spans two lane spacings.

    Returns
    -------
    (K, 2) float64
    """
    x0, x1, y0, y1 = terrain.extent
    if direction == "y":
        a0, a1, b0, b1 = y0, y1, x0, x1
    else:
        a0, a1, b0, b1 = x0, x1, y0, y1
    a0, a1, b0, b1 = a0 + margin_m, a1 - margin_m, b0 + margin_m, b1 - margin_m
    if a1 <= a0 or b1 < b0:
        raise ConfigError(
            f"margin_m: {margin_m} m leaves no room for lanes in world {terrain.spec.id!r} "
            f"of {terrain.size_m[0]:g} x {terrain.size_m[1]:g} m"
        )
    n = max(1, math.floor((b1 - b0) / lane_spacing_m + 1e-9) + 1)
    pos = b0 + np.arange(n) * lane_spacing_m
    pos += 0.5 * ((b1 - b0) - (pos[-1] - pos[0]))  # centre the pattern
    order = list(range(n))
    if lane_spacing_m < 2.0 * min_turn_radius_m and n > 2:
        order = list(range(0, n, 2)) + list(range(n - 1 if n % 2 == 0 else n - 2, 0, -2))
    if max_lanes is not None:
        order = order[:max_lanes]
    pts = []
    for k, lane in enumerate(order):
        ends = (a0, a1) if k % 2 == 0 else (a1, a0)
        for a in ends:
            pts.append((a, pos[lane]) if direction != "y" else (pos[lane], a))
    return np.array(pts, dtype=float)


def survey_points(terrain: Terrain, cfg: SurveyConfig) -> np.ndarray:
    """Points (S, 2) of the fingerprint survey: ``spacing_m`` apart along its lanes."""
    route = coverage_route(
        terrain,
        cfg.lane_spacing_m,
        margin_m=cfg.margin_m,
        direction=cfg.direction,
        min_turn_radius_m=0.0,
    )
    seg = np.diff(route, axis=0)
    length = np.hypot(seg[:, 0], seg[:, 1])
    s = np.concatenate([[0.0], np.cumsum(length)])
    q = np.arange(0.0, s[-1] + 1e-9, cfg.spacing_m)
    return np.column_stack([np.interp(q, s, route[:, 0]), np.interp(q, s, route[:, 1])])


class PurePursuit:
    """Pure-pursuit steering along a polyline with monotone progress.

    The rover's position is projected onto the route within a window just ahead of the
    progress made so far (so that a neighbouring lane is never taken for the current one);
    the target is ``lookahead_m`` further along; the curvature ``2 sin(alpha) / l`` gives the
    turn rate, limited to ``max_yaw_rate`` and to the rover's minimum turn radius.

    Parameters
    ----------
    waypoints : (K, 2) array_like
    lookahead_m, speed_m_s, max_yaw_rate : float
    min_turn_radius_m : float
    goal_tolerance_m : float
    """

    def __init__(
        self,
        waypoints,
        lookahead_m: float = 1.5,
        speed_m_s: float = 1.0,
        max_yaw_rate: float = 0.6,
        min_turn_radius_m: float = 1.0,
        goal_tolerance_m: float = 0.3,
    ):
        w = np.asarray(waypoints, dtype=float)
        keep = np.ones(len(w), bool)
        keep[1:] = np.any(np.diff(w, axis=0) != 0, axis=1)
        self.waypoints = w[keep]
        seg = np.diff(self.waypoints, axis=0)
        self._seg = seg
        self._len = np.hypot(seg[:, 0], seg[:, 1])
        self._s = np.concatenate([[0.0], np.cumsum(self._len)])
        self.length = float(self._s[-1])
        self.lookahead = float(lookahead_m)
        self.speed = float(speed_m_s)
        self.max_yaw_rate = float(max_yaw_rate)
        self.max_curvature = 1.0 / float(min_turn_radius_m)
        self.tolerance = float(goal_tolerance_m)
        self.progress = 0.0

    def point_at(self, s: float) -> np.ndarray:
        s = min(max(s, 0.0), self.length)
        k = int(np.clip(np.searchsorted(self._s, s, side="right") - 1, 0, len(self._len) - 1))
        f = (s - self._s[k]) / self._len[k] if self._len[k] > 0 else 0.0
        return self.waypoints[k] + f * self._seg[k]

    def project(self, x: float, y: float) -> float:
        """Arc length of the closest route point in ``[progress - 0.5, progress + l + 1]``."""
        lo = max(0.0, self.progress - 0.5)
        hi = min(self.length, self.progress + self.lookahead + 1.0)
        k0 = int(np.clip(np.searchsorted(self._s, lo, side="right") - 1, 0, len(self._len) - 1))
        k1 = int(np.clip(np.searchsorted(self._s, hi, side="right") - 1, 0, len(self._len) - 1))
        best_s, best_d = self.progress, math.inf
        p = np.array([x, y])
        for k in range(k0, k1 + 1):
            L = self._len[k]
            if L <= 0:
                continue
            f = float(np.clip(np.dot(p - self.waypoints[k], self._seg[k]) / (L * L), 0.0, 1.0))
            s = self._s[k] + f * L
            s = min(max(s, lo), hi)
            q = self.point_at(s)
            d = float(np.hypot(*(p - q)))
            if d < best_d:
                best_d, best_s = d, s
        return best_s

    def skip(self, distance_m: float) -> None:
        """Advance the progress (give up on a stretch)."""
        self.progress = min(self.length, self.progress + float(distance_m))

    @property
    def done(self) -> bool:
        return self.length - self.progress <= self.tolerance

    def command(self, x: float, y: float, yaw: float) -> tuple[float, float]:
        """(speed, yaw rate) towards the look-ahead point; (0, 0) at the end."""
        self.progress = max(self.progress, self.project(x, y))
        if self.done:
            return 0.0, 0.0
        target = self.point_at(self.progress + self.lookahead)
        dx, dy = target[0] - x, target[1] - y
        dist = math.hypot(dx, dy)
        if dist < 1e-9:
            return 0.0, 0.0
        alpha = wrap_angle(math.atan2(dy, dx) - yaw)
        v = self.speed
        remaining = self.length - self.progress
        v = min(v, max(0.2, math.sqrt(2.0 * 0.5 * remaining)))
        if abs(alpha) > math.pi / 2:
            v = min(v, 0.3)  # facing away: turn on the spot-ish at walking pace
        kappa = 2.0 * math.sin(alpha) / max(dist, 1e-6)
        kappa = float(np.clip(kappa, -self.max_curvature, self.max_curvature))
        w = float(np.clip(v * kappa, -self.max_yaw_rate, self.max_yaw_rate))
        return v, w


# ---------------------------------------------------------------------------------- drive


def _kinematic_pose(truth, params: RoverParams, x: float, y: float, yaw: float):
    """Height, roll and pitch of the rover on the terrain at a planar pose.

    Each wheel rests on the highest truth point under its tyre (five points along and
    across the contact patch); the chassis takes the least-squares plane through the four
    wheel centres.
    """
    c, s = math.cos(yaw), math.sin(yaw)
    wheels = params.wheel_centers_base()[:, :2]
    r = params.wheel_radius_m
    hw = 0.5 * params.tyre_width_m
    offs = np.array([[0.0, 0.0], [0.6 * r, 0.0], [-0.6 * r, 0.0], [0.0, hw], [0.0, -hw]])
    local = wheels[:, None, :] + offs[None]
    wx = x + c * local[..., 0] - s * local[..., 1]
    wy = y + s * local[..., 0] + c * local[..., 1]
    h = truth.height_at(wx, wy, method="bilinear")  # NaN off the map
    with np.errstate(all="ignore"):
        contact = np.nanmax(np.where(np.isfinite(h), h, -np.inf), axis=1)
    if not np.all(np.isfinite(contact)):  # a wheel off the map: level with the others
        known = contact[np.isfinite(contact)]
        contact = np.where(np.isfinite(contact), contact, known.mean() if known.size else 0.0)
    zc = contact + r
    L = params.wheelbase_m
    T = params.steering_track_m
    # FL, FR, RL, RR: slope along the heading and across it
    a = ((zc[0] + zc[1]) - (zc[2] + zc[3])) / (2.0 * L)
    b = ((zc[0] + zc[2]) - (zc[1] + zc[3])) / (2.0 * T)
    pitch = -math.atan(a)
    roll = math.atan(b * math.cos(pitch))
    axle_mid = float(zc.mean())
    # base = axle centre plus the axle-to-base offset along the tilted body z axis
    off = params.base_height_m - r
    R_up = np.array(
        [
            math.cos(yaw) * math.sin(pitch) * math.cos(roll) + math.sin(yaw) * math.sin(roll),
            math.sin(yaw) * math.sin(pitch) * math.cos(roll) - math.cos(yaw) * math.sin(roll),
            math.cos(pitch) * math.cos(roll),
        ]
    )
    return np.array([x, y, axle_mid]) + off * R_up, roll, pitch


def _drive_kinematic(terrain, pp: PurePursuit, cfg: ExploreConfig, params, bar, limits):
    truth = terrain.truth()
    dt = 1.0 / cfg.rate_hz
    x, y = (float(v) for v in pp.waypoints[0])
    d0 = pp.waypoints[min(1, len(pp.waypoints) - 1)] - pp.waypoints[0]
    yaw = math.atan2(d0[1], d0[0])
    v = 0.0
    xyz, quat = [], []
    i = 0
    t = 0.0
    dist = 0.0
    ended = "route complete"
    while True:
        p, roll, pitch = _kinematic_pose(truth, params, x, y, yaw)
        xyz.append(p)
        quat.append(quat_from_rpy(roll, pitch, yaw))
        if pp.done and v < 1e-3:
            break
        if limits(t, dist):
            ended = limits.reason
            break
        v_cmd, w = pp.command(x, y, yaw)
        dv = np.clip(v_cmd - v, -cfg.max_accel_m_s2 * dt, cfg.max_accel_m_s2 * dt)
        v = float(v + dv)
        if pp.done:
            v = 0.0
            w = 0.0
        w = float(np.clip(w, -cfg.max_yaw_rate_rad_s, cfg.max_yaw_rate_rad_s))
        if abs(w) > 1e-9:
            x += v / w * (math.sin(yaw + w * dt) - math.sin(yaw))
            y -= v / w * (math.cos(yaw + w * dt) - math.cos(yaw))
        else:
            x += v * dt * math.cos(yaw)
            y += v * dt * math.sin(yaw)
        yaw = float(wrap_angle(yaw + w * dt))
        dist += abs(v) * dt
        i += 1
        t = i * dt
        bar.update_to(pp.progress)
    return np.array(xyz), np.array(quat), [], ended


def _drive_physics(terrain, pp: PurePursuit, cfg: ExploreConfig, params, bar, limits):
    from locmap.sim.world import World

    dt = 1.0 / cfg.rate_hz
    x, y = (float(v) for v in pp.waypoints[0])
    d0 = pp.waypoints[min(1, len(pp.waypoints) - 1)] - pp.waypoints[0]
    yaw0 = math.atan2(d0[1], d0[0])
    world = World(
        terrain,
        collision_resolution_m=cfg.collision_resolution_m,
        physics_hz=cfg.physics_hz,
        rover=params,
        start=(x, y, yaw0),
    )
    events = []
    try:
        sub = max(1, round(dt / world.dt))
        world.settle(1.0)
        world.time_s = 0.0
        xyz, quat = [], []
        i = 0
        t = 0.0
        dist = 0.0
        v = 0.0
        hist: list[tuple[float, float]] = []
        reverse_until = -1.0
        recoveries = 0
        last_xy = None
        ended = "route complete"
        st = cfg.stuck
        while True:
            s = world.rover_state()
            xyz.append(s.xyz)
            quat.append(s.quat_xyzw)
            if last_xy is not None:
                dist += float(np.hypot(*(s.xyz[:2] - last_xy)))
            last_xy = s.xyz[:2].copy()
            if abs(s.rpy[0]) > math.radians(60) or abs(s.rpy[1]) > math.radians(60):
                events.append({"t": t, "kind": "overturned", "s": float(pp.progress)})
                ended = "overturned"
                break
            if pp.done and abs(s.lin_vel_base[0]) < 0.05:
                break
            if limits(t, dist):
                ended = limits.reason
                break
            x, y, yaw = s.se2
            if t < reverse_until:
                v_cmd, w = -st.reverse_speed_m_s, 0.0
            else:
                v_cmd, w = pp.command(x, y, yaw)
                hist.append((t, pp.progress))
                # keep the newest entry at least a window old as the reference
                while len(hist) > 1 and hist[1][0] <= t - st.window_s + 1e-9:
                    hist.pop(0)
                if t - hist[0][0] >= st.window_s - 1e-9 and not pp.done:
                    if pp.progress - hist[0][1] < st.min_progress_m:
                        if recoveries < st.max_recoveries:
                            recoveries += 1
                            reverse_until = t + st.reverse_s
                            events.append({"t": t, "kind": "stuck", "s": float(pp.progress)})
                        else:
                            pp.skip(st.skip_m)
                            recoveries = 0
                            events.append({"t": t, "kind": "skip", "s": float(pp.progress)})
                        hist.clear()
                    elif pp.progress - hist[0][1] > 2 * st.min_progress_m:
                        recoveries = 0
            dv = np.clip(v_cmd - v, -cfg.max_accel_m_s2 * dt, cfg.max_accel_m_s2 * dt)
            v = float(v + dv)
            world.rover.drive(v, float(np.clip(w, -cfg.max_yaw_rate_rad_s, cfg.max_yaw_rate_rad_s)))
            world.step(sub)
            i += 1
            t = i * dt
            bar.update_to(pp.progress)
        return np.array(xyz), np.array(quat), events, ended
    finally:
        world.close()


class _Limits:
    def __init__(self, cfg: ExploreConfig, hard_s: float):
        self.max_time = cfg.max_time_s if cfg.max_time_s is not None else hard_s
        self.max_dist = cfg.max_distance_m
        self.reason = ""

    def __call__(self, t: float, dist: float) -> bool:
        if t >= self.max_time - 1e-9:
            self.reason = "max_time_s"
            return True
        if self.max_dist is not None and dist >= self.max_dist:
            self.reason = "max_distance_m"
            return True
        return False


class _Bar:
    def __init__(self, total: float, show: bool, desc: str):
        self._bar = None
        if show:
            from tqdm import tqdm

            self._bar = tqdm(total=round(total, 1), desc=desc, unit="m", leave=False)
        self._n = 0.0

    def update_to(self, value: float) -> None:
        if self._bar is not None and value - self._n >= 0.5:
            self._bar.update(round(value - self._n, 1))
            self._n = value

    def close(self) -> None:
        if self._bar is not None:
            self._bar.close()


# -------------------------------------------------------------------------------- explore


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


def resolve_route(
    terrain: Terrain, cfg: ExploreConfig, route=None, params: RoverParams | None = None
) -> np.ndarray:
    """The waypoints a run drives, checked; what :func:`explore` does before driving.

    Raises
    ------
    DatasetFormatError
        An unreadable route file, or a waypoint outside the world (file and line).
    ConfigError
        A route given as an array outside the world, or a run whose depth frames would
        exceed ``cfg.max_frame_memory_gb``.
    """
    params = params or RoverParams()
    if route is not None:
        waypoints = validate_route(route, terrain)
    elif cfg.route_csv is not None:
        pts, lines = _read_route_rows(cfg.route_csv)
        waypoints = validate_route(pts, terrain, source=str(Path(cfg.route_csv)), lines=lines)
    else:
        spacing = cfg.lane_spacing_m
        if spacing is None:
            width = camera_footprint_width(cfg.sensors.camera, params)
            spacing = max(0.5, width * (1.0 - cfg.lane_overlap))
        waypoints = coverage_route(
            terrain,
            spacing,
            margin_m=cfg.margin_m,
            direction=cfg.lane_direction,
            min_turn_radius_m=cfg.speed_m_s / cfg.max_yaw_rate_rad_s,
            max_lanes=cfg.max_lanes,
        )
    _check_frame_memory(cfg, float(np.hypot(*np.diff(waypoints, axis=0).T).sum()))
    return waypoints


def _check_frame_memory(cfg: ExploreConfig, length_m: float) -> None:
    cam = cfg.sensors.camera
    if not cam.enabled:
        return
    dist = length_m
    if cfg.max_distance_m is not None:
        dist = min(dist, cfg.max_distance_m)
    if cfg.max_time_s is not None:
        dist = min(dist, cfg.max_time_s * cfg.speed_m_s)
    frames = dist / cfg.keyframe_distance_m + 1
    gb = frames * cam.width * cam.height * 2 / 1e9
    if gb > cfg.max_frame_memory_gb:
        raise ConfigError(
            f"the route ({length_m:.0f} m) would give ~{frames:.0f} depth frames "
            f"({gb:.1f} GB, more than max_frame_memory_gb = {cfg.max_frame_memory_gb:g}): "
            "raise keyframe_distance_m or lane_spacing_m, or drive fewer lanes (max_lanes)"
        )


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
        tqdm bar over the route's length; default only when stderr is a terminal.

    Returns
    -------
    ExplorationResult
    """
    import time

    wall0 = time.perf_counter()
    cfg = config or ExploreConfig()
    terrain = world if isinstance(world, Terrain) else get_terrain(world)
    spec = terrain.spec
    params = rover or RoverParams()
    waypoints = resolve_route(terrain, cfg, route, params)
    pp = PurePursuit(
        waypoints,
        lookahead_m=cfg.lookahead_m,
        speed_m_s=cfg.speed_m_s,
        max_yaw_rate=cfg.max_yaw_rate_rad_s,
        min_turn_radius_m=max(1.0, 1.1 * params.min_turn_radius_m),
    )
    show = sys.stderr.isatty() if progress is None else bool(progress)
    bar = _Bar(pp.length, show, f"explore {spec.id} ({cfg.mode})")
    # a run that cannot finish (stuck for good) still ends: 3x the time the route needs
    limits = _Limits(cfg, hard_s=3.0 * pp.length / cfg.speed_m_s + 60.0)
    try:
        drive = _drive_physics if cfg.mode == "physics" else _drive_kinematic
        xyz, quat, events, ended = drive(terrain, pp, cfg, params, bar, limits)
    finally:
        bar.close()
    log = simulate_sensors(terrain, xyz, quat, cfg, seed, params, progress=show)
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
    progress: bool = False,
) -> np.ndarray:
    """Depth frames (F, H, W) uint16 millimetres at base poses (F, 4, 4).

    Each frame draws its noise from its own seed (``seeds[k]``, e.g. ``SeedSequence.spawn``;
    None = no noise), so the frames do not depend on how they are split: with
    ``workers > 1`` contiguous chunks render in parallel processes
    (:func:`locmap.parallel.map_tasks`), each with its own render client.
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
            frames = range(n)
            if progress:
                from tqdm import tqdm

                frames = tqdm(frames, desc="depth frames", leave=False)
            for k in frames:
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
    progress: bool = False,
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
    streams = np.random.SeedSequence(seed).spawn(6)
    rngs = [np.random.default_rng(s) for s in streams]
    on = sc.noise
    yaw = np.asarray(yaw_from_quat(quat), dtype=float).reshape(n)
    se2 = np.column_stack([xyz[:, :2], yaw])
    odom = odometry_increments(se2, dt, sc.odometry, rngs[0] if on else None)
    imu_rpy, gyro = imu_readings(quat, dt, sc.imu, rngs[1] if on else None)

    every = max(1, round(cfg.rate_hz / sc.landmarks.rate_hz))
    lm_steps = np.arange(0, n, every)
    landmarks = landmark_observations(
        se2, terrain.landmarks, lm_steps, sc.landmarks, rngs[2] if on else None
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
        from locmap.sim.sensors import camera_extrinsics, camera_intrinsics

        frames = DepthFrames(
            step=keys,
            depth_mm=depth,
            K=camera_intrinsics(sc.camera),
            T_base_cam=camera_extrinsics(sc.camera, params),
        )

    config = {
        "generator": "locmap.sim.explore",
        "world": to_dict(terrain.spec),
        "explore": to_dict(cfg),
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


# -------------------------------------------------------------------------------- preview


def plot_preview(
    path: str | os.PathLike,
    terrain: Terrain,
    route=None,
    trajectory=None,
    *,
    title: str | None = None,
) -> Path:
    """A top view of the terrain with the route, the driven path, landmarks and anchors (PNG).

    Parameters
    ----------
    path : str or os.PathLike
    terrain : Terrain
    route : (K, 2) array_like, optional
        Planned waypoints (dashed).
    trajectory : (N, 2+) array_like, optional
        Driven positions (solid).
    title : str, optional
    """
    from locmap.plots import new_figure, save_figure

    res = max(terrain.spec.truth_resolution_m, max(terrain.size_m) / 800.0)
    hm = terrain.grid(res)
    z = hm.z.astype(float)
    gy, gx = np.gradient(z, res)
    shade = (-gx + gy) / np.sqrt(2.0 * (1.0 + gx * gx + gy * gy))
    w, h = terrain.size_m
    fig = new_figure(figsize=(8.0, max(3.0, min(12.0, 7.0 * h / w + 1.0))))
    ax = fig.add_subplot(1, 1, 1)
    im = ax.imshow(z, origin="lower", extent=hm.extent, cmap="gist_earth", interpolation="nearest")
    ax.imshow(
        shade, origin="lower", extent=hm.extent, cmap="gray", alpha=0.35, interpolation="nearest"
    )
    fig.colorbar(im, ax=ax, label="height [m]", shrink=0.8)
    if route is not None:
        r = np.asarray(route)
        ax.plot(r[:, 0], r[:, 1], "--", color="white", lw=0.8, label="route")
    if trajectory is not None:
        tr = np.asarray(trajectory)
        ax.plot(tr[:, 0], tr[:, 1], "-", color="red", lw=1.2, label="driven")
        ax.plot(tr[0, 0], tr[0, 1], "o", color="red", ms=5)
    lm = terrain.landmarks
    if lm.shape[0]:
        ax.scatter(
            lm[:, 0],
            lm[:, 1],
            marker="^",
            s=14,
            c="orange",
            edgecolors="k",
            linewidths=0.3,
            label=f"landmarks ({terrain.landmark_kind})",
        )
    an = terrain.anchors
    if an.shape[0]:
        ax.scatter(
            an[:, 0],
            an[:, 1],
            marker="*",
            s=80,
            c="magenta",
            edgecolors="k",
            linewidths=0.4,
            label="radio anchors",
        )
    ax.set_xlim(hm.extent[0], hm.extent[1])
    ax.set_ylim(hm.extent[2], hm.extent[3])
    ax.set_xlabel("x (east) [m]")
    ax.set_ylabel("y (north) [m]")
    ax.set_aspect("equal")
    ax.legend(loc="upper right", fontsize=7, framealpha=0.8)
    ax.set_title(title or terrain.spec.id)
    return save_figure(fig, path)
