"""Settings of an exploration run: :class:`ExploreConfig` and its survey and stuck tables.

The package ships named presets of these settings (``locmap/sim/presets/*.toml``), read
with :func:`explore_preset`: ``"quick"`` is the shorter demo run (lanes twice the camera
swath apart, a depth keyframe every metre, the RSSI survey on).
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

from locmap.errors import ConfigError, UnknownNameError
from locmap.sim.registry import _non_negative, _positive
from locmap.sim.sensors import SensorsConfig

__all__ = [
    "EXECUTION_ONLY",
    "ExploreConfig",
    "StuckConfig",
    "SurveyConfig",
    "available_explore_presets",
    "explore_preset",
    "explore_preset_path",
]

_PRESETS = Path(__file__).resolve().parent / "presets"

#: ExploreConfig fields that say how a run executes, not what it records (the frames are
#: the same for any number of workers; the memory limit only refuses a run): a SensorLog
#: does not store them, so that its bytes do not depend on them.
EXECUTION_ONLY = ("workers", "max_frame_memory_gb")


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
        if isinstance(self.workers, bool) or not isinstance(self.workers, int) or self.workers < 1:
            raise ConfigError(f"workers: must be an int >= 1, got {self.workers!r}")
        _positive("explore", max_frame_memory_gb=self.max_frame_memory_gb)


def available_explore_presets() -> list[str]:
    """Names of the exploration presets shipped with the package, sorted."""
    return sorted(
        p.name.removeprefix("explore-").removesuffix(".toml")
        for p in _PRESETS.glob("explore-*.toml")
    )


def explore_preset_path(name: str) -> Path:
    """The TOML file of a shipped exploration preset (``"quick"``).

    The file can be given to ``locmap simulate --config``.

    Raises
    ------
    UnknownNameError
        No such preset (the message lists the shipped ones).
    """
    path = _PRESETS / f"explore-{name}.toml"
    if not path.is_file():
        raise UnknownNameError(
            f"unknown exploration preset {name!r} "
            f"(available: {', '.join(available_explore_presets()) or 'none'})"
        )
    return path


def explore_preset(name: str, **overrides) -> ExploreConfig:
    """A shipped exploration preset as an :class:`ExploreConfig` (``"quick"``).

    Parameters
    ----------
    name : str
    **overrides
        Dotted fields replaced after reading (``max_lanes=4``, ``**{"survey.enabled": False}``).

    Raises
    ------
    UnknownNameError
        No such preset.
    """
    from locmap.config import load_config, replace

    cfg = load_config(os.fspath(explore_preset_path(name)), ExploreConfig)
    return replace(cfg, **overrides) if overrides else cfg
