"""Routes of an exploration run: coverage lanes, waypoint files, the fingerprint survey.

:func:`resolve_route` gives what :func:`~locmap.sim.exploration.explore` drives: a given array, the
config's ``route_csv`` or a boustrophedon coverage route with lanes spaced for the camera's
ground swath, checked against the world and against the memory its depth frames need.
"""

from __future__ import annotations

import csv
import math
import os
from pathlib import Path

import numpy as np

from locmap.errors import ConfigError, DatasetFormatError
from locmap.sim.depth_camera import camera_footprint_width
from locmap.sim.explore_config import ExploreConfig, SurveyConfig
from locmap.sim.rover import RoverParams
from locmap.sim.terrain import Terrain

__all__ = [
    "coverage_route",
    "read_route_csv",
    "resolve_route",
    "survey_points",
    "validate_route",
]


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
