"""Simulation: procedural lunar and martian worlds, the scout rover, its sensors, exploration logs.

Modules
-------
registry
    :class:`WorldSpec` and the versioned world ids (``lunar-v0``, ``mars-v0``,
    ``lunar-small-v0``, ``tiny-v0``, ``flat-v0``).
terrain
    :class:`Terrain`: the height function of a world (fractal base, craters, rocks, mars
    delta, imported DEMs), its truth :class:`~locmap.heightmap.HeightMap` and features.
world
    :class:`World`: the pybullet scene (heightfield, rocks, walls, rover); teleport, step,
    reset, :meth:`World.rover_state`.
rover
    :class:`RoverParams`, :func:`rover_urdf`, :func:`four_wheel_steering`, :class:`Rover`.
sensors
    Depth camera, odometry, IMU, landmark sensor and radio, each with noise and an off switch.
explore
    :func:`explore`: coverage routes, pure pursuit, physics and kinematic modes, SensorLogs.

Names are imported lazily (``import locmap.sim`` does not load pybullet or scipy).
"""

from __future__ import annotations

import importlib

_EXPORTS = {
    "registry": [
        "CraterSpec",
        "DemSpec",
        "FractalSpec",
        "LandmarkSpec",
        "MarsSpec",
        "RadioSpec",
        "RockSpec",
        "WorldSpec",
        "available_worlds",
        "load_world_spec",
        "register_world",
        "spec_replace",
        "world_spec",
        "world_summary",
    ],
    "terrain": [
        "Craters",
        "Rocks",
        "Terrain",
        "crater_profile",
        "get_terrain",
        "load_dem",
        "read_stl",
    ],
    "world": ["RoverState", "World"],
    "rover": [
        "WHEEL_NAMES",
        "Rover",
        "RoverParams",
        "WheelCommand",
        "four_wheel_steering",
        "rover_urdf",
    ],
    "sensors": [
        "CameraConfig",
        "DepthCamera",
        "ImuConfig",
        "LandmarkConfig",
        "OdometryConfig",
        "RadioConfig",
        "RadioModel",
        "SensorsConfig",
        "backproject",
        "camera_extrinsics",
        "camera_footprint_width",
        "camera_intrinsics",
        "depth_to_mm",
        "imu_readings",
        "landmark_observations",
        "odometry_increments",
        "sensor_noise",
    ],
    "explore": [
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
    ],
}
_WHERE = {name: mod for mod, names in _EXPORTS.items() for name in names}

__all__ = sorted(_WHERE)


def __getattr__(name: str):
    mod = _WHERE.get(name)
    if mod is None:
        raise AttributeError(f"module 'locmap.sim' has no attribute {name!r}")
    value = getattr(importlib.import_module(f"locmap.sim.{mod}"), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))
