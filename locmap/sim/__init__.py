"""Simulation: procedural lunar and martian worlds, the scout rover, its sensors, exploration logs.

Modules
-------
registry
    :class:`WorldSpec` and the versioned world ids (``lunar-v0``, ``mars-v0``,
    ``lunar-small-v0``, ``tiny-v0``, ``flat-v0``) in a :class:`~locmap.registry.Registry`.
relief, terrain, dem
    The pieces of a height function (seeded streams, B-spline lattices, craters, rocks, the
    mars delta); :class:`Terrain`, the height function of a world and its truth
    :class:`~locmap.heightmap.HeightMap`; imported DEMs (``.npy``, ``.png``, ``.stl``).
world
    :class:`World`: the pybullet scene (heightfield, rocks, walls, rover); teleport, step,
    reset, :meth:`World.rover_state`.
rover
    :class:`RoverParams`, :func:`rover_urdf`, :func:`four_wheel_steering`, :class:`Rover`.
depth_camera, sensors, radio
    Depth camera, odometry, IMU, landmark sensor and radio, each with noise and an off
    switch (the pinhole model is :mod:`locmap.camera`'s).
explore_config, routes, pursuit, drive, exploration, preview
    :func:`explore`: its settings (and shipped presets), coverage routes, pure pursuit, the
    physics and kinematic drive loops, the SensorLog, a preview plot.

Names are imported lazily (``import locmap.sim`` does not load pybullet or scipy).
"""

from __future__ import annotations

from locmap._lazy import lazy_exports

_EXPORTS = {
    "registry": [
        "CraterSpec",
        "DemSpec",
        "FractalSpec",
        "LandmarkSpec",
        "MarsSpec",
        "RadioSpec",
        "RockSpec",
        "WORLDS",
        "WorldSpec",
        "available_worlds",
        "load_world_spec",
        "register_world",
        "spec_replace",
        "world_spec",
        "world_summary",
    ],
    "relief": ["Craters", "Rocks", "crater_profile"],
    "terrain": ["Terrain", "get_terrain"],
    "dem": ["load_dem", "read_stl"],
    "world": ["RoverState", "World"],
    "rover": [
        "WHEEL_NAMES",
        "Rover",
        "RoverParams",
        "WheelCommand",
        "four_wheel_steering",
        "rover_urdf",
    ],
    "depth_camera": [
        "CameraConfig",
        "DepthCamera",
        "backproject",
        "camera_extrinsics",
        "camera_footprint_width",
        "camera_intrinsics",
        "depth_to_mm",
    ],
    "sensors": [
        "ImuConfig",
        "LandmarkConfig",
        "OdometryConfig",
        "SensorsConfig",
        "imu_readings",
        "landmark_observations",
        "odometry_increments",
        "sensor_noise",
    ],
    "radio": ["RadioConfig", "RadioModel"],
    "explore_config": [
        "ExploreConfig",
        "StuckConfig",
        "SurveyConfig",
        "available_explore_presets",
        "explore_preset",
        "explore_preset_path",
    ],
    "routes": [
        "coverage_route",
        "read_route_csv",
        "resolve_route",
        "survey_points",
        "validate_route",
    ],
    "pursuit": ["PurePursuit"],
    "exploration": ["ExplorationResult", "explore", "render_depth_frames", "simulate_sensors"],
    "preview": ["plot_preview"],
}

__getattr__, __dir__, __all__ = lazy_exports(
    __name__, {name: module for module, names in _EXPORTS.items() for name in names}
)
