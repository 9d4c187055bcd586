"""From depth frames and poses to a height map: the map's config and the pipeline.

:func:`build_map` runs a whole :class:`~locmap.sensorlog.SensorLog` with a trajectory
through a :class:`~mapping.builder.HeightMapBuilder`: it lifts planar estimates to SE(3)
(:func:`~mapping.poses.lift_trajectory`), pairs each depth frame with its pose and
covariance (:func:`~mapping.poses.frame_poses`), registers the lifted heights to the
terrain mapped so far (:class:`~mapping.terrain.TerrainHeight`, when
:attr:`MapConfig.terrain_height` says so), integrates the frames, and fills holes.
:class:`MapConfig` says how (backend, resolution, filters, filling).
"""

from __future__ import annotations

import math
import time
import warnings
from dataclasses import asdict, dataclass, field, fields
from typing import Literal

import numpy as np
from tqdm import tqdm

from locmap.errors import ConfigError, InputError
from locmap.heightmap import HeightMap
from locmap.sensorlog import SensorLog
from locmap.trajectory import Trajectory
from mapping.builder import HeightMapBuilder, check_backend
from mapping.cloud import check_intrinsics, check_transform
from mapping.fill import fill_height_map
from mapping.grid import R200_DEPTH_SIGMA, check_bounds, grid_shape
from mapping.poses import auto_bounds, frame_poses, lift_trajectory
from mapping.terrain import TerrainHeight, apply_height_corrections, frame_jumps

__all__ = [
    "MAX_MAP_CELLS",
    "MIN_RESOLUTION",
    "MapBuild",
    "MapConfig",
    "build_height_map",
    "build_map",
    "check_map_size",
]


#: The finest map resolution, metres: below a millimetre no depth camera resolves anything.
MIN_RESOLUTION = 1e-3

#: The most cells a map may have (2**28: 1 GiB per float32 layer, several layers per map).
MAX_MAP_CELLS = 2**28

_CHOICES = {
    "height": ("weighted", "max", "min"),
    "surface": ("top", "center"),
    "engine": ("open3d", "numpy"),
    "lift": ("auto", "always", "never"),
    "terrain_height": ("auto", "always", "never"),
    "terrain_fit": ("plane", "offset"),
}


def _number(name: str, value, *, low: float | None = None, open_low: bool = False) -> float:
    """``value`` as a finite float (``>= low``, or ``> low`` with ``open_low``), or ConfigError."""
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise ConfigError(f"{name}: expected a number, got {value!r}")
    v = float(value)
    if not math.isfinite(v):
        raise ConfigError(f"{name}: expected a finite number, got {value!r}")
    if low is not None and (v <= low if open_low else v < low):
        raise ConfigError(f"{name}: must be {'>' if open_low else '>='} {low:g}, got {value!r}")
    return v


def _integer(name: str, value, *, low: int) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        raise ConfigError(f"{name}: expected an integer >= {low}, got {value!r}")
    if value < low:
        raise ConfigError(f"{name}: must be >= {low}, got {value!r}")
    return int(value)


def _pair(name: str, value) -> tuple[float, float]:
    if isinstance(value, (str, bytes)) or not hasattr(value, "__len__") or len(value) != 2:
        raise ConfigError(f"{name}: expected (min, max), got {value!r}")
    return _number(f"{name}[0]", value[0]), _number(f"{name}[1]", value[1])


def check_map_size(bounds, resolution: float, *, name: str = "resolution") -> tuple[int, int]:
    """(rows, cols) of the map over ``bounds`` at ``resolution``, if it is not too large.

    Parameters
    ----------
    bounds : (x_min, x_max, y_min, y_max)
    resolution : float
        Cell size in metres.
    name : str
        What the resolution is called in the message (``--resolution`` in the CLI).

    Raises
    ------
    ConfigError
        The map would have more than :data:`MAX_MAP_CELLS` cells; the message gives the
        count (checked before anything is allocated).
    """
    try:
        rows, cols = grid_shape(bounds, resolution)
    except InputError as exc:
        raise ConfigError(str(exc)) from None
    if rows * cols > MAX_MAP_CELLS:
        x0, x1, y0, y1 = (float(b) for b in bounds)
        raise ConfigError(
            f"{name}: {resolution:g} m over {x1 - x0:g} x {y1 - y0:g} m needs {rows * cols} "
            f"cells ({rows} x {cols}, at most {MAX_MAP_CELLS}); choose a coarser resolution "
            "or smaller bounds"
        )
    return rows, cols


@dataclass(frozen=True)
class MapConfig:
    """How a map is built (TOML-friendly; see :func:`locmap.config.from_dict`).

    Every field is checked when the config is made (a :class:`~locmap.errors.ConfigError`
    naming the field): numbers finite and in range, choices among their values.

    Parameters
    ----------
    resolution : float
        Cell size of the height map, metres (at least :data:`MIN_RESOLUTION`; with
        ``bounds``, at most :data:`MAX_MAP_CELLS` cells).
    backend : str
        A registered map backend (:data:`~mapping.backends.MAP_BACKENDS`: ``"grid"``,
        ``"octree"``).
    bounds : (x_min, x_max, y_min, y_max) or None
        Area of the map; None derives it from the camera positions and range
        (:func:`auto_bounds`).
    margin : float
        Extra border around automatic bounds, metres.
    z_range : (float, float)
        Heights kept; points outside are counted as out of bounds.
    min_depth, max_depth : float
        Depth range of the camera used, metres (the R200's 0.5-5 m by default).
    pixel_stride : int
        Use every n-th pixel along both image axes.
    frame_stride : int
        Use every n-th depth frame.
    voxel_down : float or None
        Open3D voxel down-sampling of each frame (metres); None = off.
    outlier_neighbors : int or None
        Open3D statistical outlier removal per frame (neighbours); None = off.
    outlier_std : float
        Its standard-deviation ratio.
    height : {"weighted", "max", "min"}
        Grid backend: what a cell's height is.
    depth_sigma : (a, b, c) or None
        Grid backend: depth noise ``a + b (d - c)^2`` metres; None = noiseless sensor.
    min_variance : float
        Grid backend: variance floor per point, m^2.
    max_slope : float
        Grid backend: largest terrain gradient used by the variance model.
    voxel_size, free_band, free_ray_step, memory_budget_mb, surface, engine, prune_levels
        Octree backend, see :class:`~mapping.octree.OctreeAccumulator`.
    fill : bool
        Fill holes (Algorithm 4).
    fill_max_iterations : int or None
        How far filling reaches, in cells; None = until no hole touches a known cell.
    lift : {"auto", "always", "never"}
        Lift planar poses to SE(3) (:func:`lift_trajectory`); "auto" lifts trajectories whose
        heights are all exactly zero (what planar localizers return).
    max_dt : float
        Largest time difference between a frame and the pose used for it, seconds.
    terrain_height : {"auto", "always", "never"}
        Terrain-relative height (:class:`~mapping.terrain.TerrainHeight`): register each
        frame's ground near the rover, in z, to the map built so far, and write the
        corrected heights into the trajectory. "auto" does it for lifted trajectories only
        (planar localizers: dead reckoning, RSSI), never for one whose heights were given
        (ground truth, localizers that observe z); "always" also corrects given heights;
        "never" keeps the lifted heights (the behaviour before this option).
    terrain_radius_m : float
        Only the frame's points within this horizontal distance of the base are registered.
    terrain_min_points : int
        Fewest such points on already measured cells for a frame to be registered (else
        the lifted height increment is kept).
    terrain_pixel_stride : int
        Pixels sampled for the registration: every n-th along both image axes.
    terrain_fit : {"plane", "offset"}
        "plane": the offset at the base of a plane fitted to the height differences (z,
        roll and pitch, the tilt regularised to the IMU's noise); "offset": their median.
    terrain_z_std_per_m : float or None
        The lifted height's error per metre driven between frames, against which each
        registration is weighed (:class:`~mapping.terrain.TerrainHeight`'s weighted
        registration, a Kalman update of each frame's height increment): the default
        0.002 applies a twentieth to a tenth of a typical frame's offset, so the height
        follows the lift over a few metres and the registrations over tens. Chosen on
        validation runs (lunar-demo-v2 seed 3, lunar-v2 seed 1; docs/experiments.md,
        "Weighted registration"). ``inf`` (None is stored as ``inf``: TOML has no null):
        every registration in full, the behaviour before, which on sparse coverage let the
        RSSI maps' heights wander.
    terrain_anchor_m : float
        Metres driven over which the registrations' correction decays back to the lifted
        height (:class:`~mapping.terrain.TerrainHeight`'s ``anchor_m``): the registered height
        keeps its frame-to-frame agreement and loses the chain's drift. It acts with the
        weighted registration (a full one, ``terrain_z_std_per_m = inf``, applies each
        frame's offset whole and so undoes the decay). ``inf`` (the default; None is stored
        as ``inf``): no anchor. On sparse coverage (lunar-v2, 3 m lanes) 30
        held the RSSI maps' height at the lift's accuracy, with strips still better than the
        lift's alone and worse than with no anchor (docs/experiments.md, "Anchored terrain
        height").
    """

    resolution: float = 0.05
    # the built-in backends: the TOML loader checks this Literal (and names the line);
    # __post_init__ accepts any registered backend
    backend: Literal["grid", "octree"] = "grid"
    bounds: tuple[float, float, float, float] | None = None
    margin: float = 0.0
    z_range: tuple[float, float] = (-50.0, 50.0)
    min_depth: float = 0.5
    max_depth: float = 5.0
    pixel_stride: int = 1
    frame_stride: int = 1
    voxel_down: float | None = None
    outlier_neighbors: int | None = None
    outlier_std: float = 2.0
    height: Literal["weighted", "max", "min"] = "weighted"
    depth_sigma: tuple[float, float, float] | None = R200_DEPTH_SIGMA
    min_variance: float = 1e-6
    max_slope: float = 1.0
    voxel_size: float = 0.03
    free_band: float | None = 0.3
    free_ray_step: int = 4
    memory_budget_mb: float = 1024.0
    surface: Literal["top", "center"] = "top"
    engine: Literal["open3d", "numpy"] = "open3d"
    prune_levels: int = 3
    fill: bool = True
    fill_max_iterations: int | None = None
    lift: Literal["auto", "always", "never"] = "auto"
    max_dt: float = 0.01
    terrain_height: Literal["auto", "always", "never"] = "auto"
    terrain_radius_m: float = 4.0
    terrain_min_points: int = 100
    terrain_pixel_stride: int = 4
    terrain_fit: Literal["plane", "offset"] = "plane"
    terrain_z_std_per_m: float | None = 0.002
    terrain_anchor_m: float | None = math.inf

    def __post_init__(self) -> None:
        # every field is checked here, with its name, so that no bad value reaches numpy or
        # Open3D (a negative neighbour count is an Open3D TypeError, a NaN margin a NaN map)
        res = _number("resolution", self.resolution, low=MIN_RESOLUTION)
        check_backend(self.backend, ConfigError)
        if self.bounds is not None:
            try:
                check_bounds(self.bounds)
            except InputError as exc:
                raise ConfigError(str(exc)) from None
            check_map_size(self.bounds, res)
        _number("margin", self.margin, low=0.0)
        z_lo, z_hi = _pair("z_range", self.z_range)
        if not z_lo < z_hi:
            raise ConfigError(f"z_range: need min < max, got {self.z_range!r}")
        lo = _number("min_depth", self.min_depth, low=0.0)
        hi = _number("max_depth", self.max_depth, low=0.0)
        if not lo < hi:
            raise ConfigError(
                f"min_depth, max_depth: need 0 <= min < max, got {self.min_depth}, {self.max_depth}"
            )
        for name in ("pixel_stride", "frame_stride", "free_ray_step"):
            _integer(name, getattr(self, name), low=1)
        for name in ("terrain_min_points", "terrain_pixel_stride"):
            _integer(name, getattr(self, name), low=1)
        _integer("prune_levels", self.prune_levels, low=0)
        if self.voxel_down is not None:
            _number("voxel_down", self.voxel_down, low=0.0, open_low=True)
        if self.outlier_neighbors is not None:
            _integer("outlier_neighbors", self.outlier_neighbors, low=1)
        _number("outlier_std", self.outlier_std, low=0.0, open_low=True)
        if self.depth_sigma is not None:
            sigma = self.depth_sigma
            if isinstance(sigma, (str, bytes)) or len(tuple(sigma)) != 3:
                raise ConfigError(f"depth_sigma: expected (a, b, c) or None, got {sigma!r}")
            for label, v in zip(("a", "b"), tuple(sigma)[:2], strict=True):
                _number(f"depth_sigma.{label}", v, low=0.0)
            _number("depth_sigma.c", tuple(sigma)[2])
        _number("min_variance", self.min_variance, low=0.0, open_low=True)
        _number("max_slope", self.max_slope, low=0.0)
        _number("voxel_size", self.voxel_size, low=0.0, open_low=True)
        if self.free_band is not None:
            _number("free_band", self.free_band, low=0.0, open_low=True)
        _number("memory_budget_mb", self.memory_budget_mb, low=0.0, open_low=True)
        if not isinstance(self.fill, bool):
            raise ConfigError(f"fill: expected true or false, got {self.fill!r}")
        if self.fill_max_iterations is not None:
            _integer("fill_max_iterations", self.fill_max_iterations, low=0)
        _number("max_dt", self.max_dt, low=0.0)
        _number("terrain_radius_m", self.terrain_radius_m, low=0.0, open_low=True)
        z_std = self.terrain_z_std_per_m
        if z_std is None:  # stored as inf, which TOML can write (it has no null)
            object.__setattr__(self, "terrain_z_std_per_m", math.inf)
        elif not (isinstance(z_std, (int, float)) and z_std == math.inf):
            _number("terrain_z_std_per_m", z_std, low=0.0)  # inf: the full registration
        anchor = self.terrain_anchor_m
        if anchor is None:  # stored as inf, as terrain_z_std_per_m
            object.__setattr__(self, "terrain_anchor_m", math.inf)
        elif not (isinstance(anchor, (int, float)) and anchor == math.inf):
            _number("terrain_anchor_m", anchor, low=0.0, open_low=True)  # inf: no anchor
        for name, choices in _CHOICES.items():
            if getattr(self, name) not in choices:
                allowed = ", ".join(repr(c) for c in choices)
                raise ConfigError(f"{name}: expected one of {allowed}, got {getattr(self, name)!r}")

    def builder_options(self) -> dict:
        """The keyword arguments of :class:`HeightMapBuilder` this config sets."""
        skip = {"resolution", "backend", "bounds", "margin", "fill", "fill_max_iterations"}
        skip |= {"lift", "max_dt", "frame_stride"}
        skip |= {f.name for f in fields(self) if f.name.startswith("terrain_")}
        return {k: v for k, v in asdict(self).items() if k not in skip}


@dataclass(eq=False)
class MapBuild:
    """What :func:`build_map` made.

    Attributes
    ----------
    height_map : HeightMap
        The final map (filled if the config says so).
    raw : HeightMap
        The map before hole filling.
    stats : dict
        Frames used and skipped, pixels without return, points in and out of bounds,
        coverage, cells filled, timings, backend statistics.
    trajectory : Trajectory
        The trajectory the frames were placed with: lifted, and with terrain-relative
        heights when :attr:`MapConfig.terrain_height` applied.
    config : MapConfig
    """

    height_map: HeightMap
    raw: HeightMap
    stats: dict
    trajectory: Trajectory
    config: MapConfig = field(default_factory=MapConfig)


def build_map(
    log: SensorLog,
    trajectory: Trajectory,
    config: MapConfig | None = None,
    *,
    covariances=None,
    height_variances=None,
    progress: bool | None = None,
) -> MapBuild:
    """Build a height map from a log's depth frames placed with ``trajectory``.

    Parameters
    ----------
    log : SensorLog
        Must hold depth frames.
    trajectory : Trajectory
        Base poses (a localizer's output, or the truth); planar ones are lifted.
    config : MapConfig, optional
    covariances : (N, 3, 3) array_like, optional
        Per-pose ``x, y, yaw`` covariances (the grid backend's variance layer).
    height_variances : (N,) array_like, optional
        Per-pose height variances of a localizer that estimates z
        (:func:`locmap.localization.run_localizer_full`): the pose's ``z`` variance in the
        variance layer, and so in the heights' weights (:func:`mapping.poses.lift_trajectory`).
        Used only with ``covariances``.
    progress : bool, optional
        tqdm bar over the frames; default only when stderr is a terminal (tqdm's
        ``disable=None``).

    Returns
    -------
    MapBuild

    Raises
    ------
    InputError
        No frames, a malformed trajectory or covariances, or no frame with a pose; all
        checked before any frame is integrated.
    """
    config = config or MapConfig()
    if not isinstance(log, SensorLog):
        raise InputError(f"log: expected a SensorLog, got {type(log).__name__}")
    if not isinstance(trajectory, Trajectory):
        raise InputError(f"trajectory: expected a Trajectory, got {type(trajectory).__name__}")
    fr = log.frames
    if fr is None or len(fr) == 0:
        raise InputError(
            "log has no depth frames (/frames): nothing to map (was it read with frames=False?)"
        )
    if len(trajectory) == 0:
        raise InputError("trajectory: no poses")
    check_intrinsics(fr.K, name="frames.K")
    check_transform(fr.T_base_cam, name="frames.T_base_cam")
    t0 = time.perf_counter()
    traj, cov6 = lift_trajectory(
        log, trajectory, covariances, mode=config.lift, height_variances=height_variances
    )
    pose_idx, T_wb = frame_poses(log, traj, max_dt=config.max_dt)
    use = np.zeros(len(fr), bool)
    use[:: config.frame_stride] = True
    no_pose = use & (pose_idx < 0)
    use &= pose_idx >= 0
    if not np.any(use):
        raise InputError(
            f"none of the {len(fr)} depth frames has a pose within {config.max_dt} s "
            "(does the trajectory belong to this log?)"
        )
    bounds = config.bounds if config.bounds is not None else auto_bounds(log, T_wb[use], config)
    check_map_size(bounds, config.resolution)  # before a (too) large grid is allocated
    builder = HeightMapBuilder.from_config(bounds, config)
    frames = np.flatnonzero(use)
    lifted = traj is not trajectory
    terrain = None
    if config.terrain_height == "always" or (config.terrain_height == "auto" and lifted):
        terrain = TerrainHeight(
            bounds,
            config.resolution,
            radius_m=config.terrain_radius_m,
            min_points=config.terrain_min_points,
            pixel_stride=config.terrain_pixel_stride,
            min_depth=config.min_depth,
            max_depth=config.max_depth,
            fit=config.terrain_fit,
            tilt_std_rad=math.sqrt(2.0) * max(log.noise.imu_rp_rad, 1e-4),
            z_std_per_m=config.terrain_z_std_per_m,
            anchor_m=config.terrain_anchor_m,
        )
    distance_m = jump_m = None
    # weighted (z_std_per_m inf: None) or anchored: both need the metres between frames
    if terrain is not None and (terrain.z_std_per_m is not None or terrain.anchored):
        distance_m, jump_m = frame_jumps(log, trajectory, pose_idx[frames])
    t_terrain = 0.0
    disable = None if progress is None else not progress
    for n_f, f in enumerate(
        tqdm(frames, desc=f"map ({config.backend})", disable=disable, leave=False)
    ):
        T_base = T_wb[f]
        cov = None if cov6 is None else cov6[pose_idx[f]]
        if terrain is not None:
            t1 = time.perf_counter()
            T_base, var_z = terrain.register(
                fr.depth_mm[f],
                fr.K,
                T_base,
                fr.T_base_cam,
                t=float(traj.t[pose_idx[f]]),
                prior_var_m2=None if cov is None else float(cov[2, 2]),
                distance_m=None if distance_m is None else float(distance_m[n_f]),
                jump_m=0.0 if jump_m is None else float(jump_m[n_f]),
            )
            if cov is not None:
                cov = cov.copy()
                cov[2, 2] = var_z
            t_terrain += time.perf_counter() - t1
        builder.integrate_frame(
            fr.depth_mm[f], fr.K, T_base @ fr.T_base_cam, cov, T_world_base=T_base
        )
    if terrain is not None:
        traj, cov6 = apply_height_corrections(
            traj, terrain.frame_t, terrain.frame_correction_m, cov6, terrain.frame_var_m2
        )
    t_integrate = time.perf_counter() - t0
    raw = builder.height_map()
    t_readout = time.perf_counter() - t0 - t_integrate
    hm = raw
    if config.fill:
        hm = fill_height_map(raw, max_iterations=config.fill_max_iterations)
    stats = builder.stats
    stats.update(
        {
            "frames_total": len(fr),
            "frames_without_pose": int(np.count_nonzero(no_pose)),
            "lifted": lifted,
            "terrain_height": terrain is not None,
            "terrain_frames_registered": 0 if terrain is None else terrain.frames_registered,
            "terrain_final_correction_m": 0.0 if terrain is None else terrain.correction_m,
            "terrain_mean_weight": None if terrain is None else terrain.mean_weight,
            "terrain_s": t_terrain,
            "bounds": tuple(float(b) for b in bounds),
            "shape": raw.shape,
            "coverage": raw.coverage,
            "cells_filled": int(np.count_nonzero(hm.layers["filled"])),
            "coverage_filled": hm.coverage,
            "integrate_s": t_integrate,
            "readout_s": t_readout,
            "total_s": time.perf_counter() - t0,
        }
    )
    stats.update({f"octree_{k}": v for k, v in builder.backend_stats.items()})
    return MapBuild(height_map=hm, raw=raw, stats=stats, trajectory=traj, config=config)


def build_height_map(
    log: SensorLog,
    trajectory: Trajectory,
    config: MapConfig | None = None,
    *,
    covariances=None,
    height_variances=None,
    progress: bool | None = None,
) -> HeightMap:
    """:func:`build_map`'s height map (warns when points fell outside the bounds).

    Use :func:`build_map` for the statistics (points in and out of bounds, coverage).
    """
    result = build_map(
        log,
        trajectory,
        config,
        covariances=covariances,
        height_variances=height_variances,
        progress=progress,
    )
    out = result.stats["points_out_of_bounds"]
    if out:
        total = out + result.stats["points_in"]
        warnings.warn(
            f"{out} of {total} points ({100.0 * out / total:.2f} %) fell outside the map bounds "
            f"{result.stats['bounds']} or z_range and were not mapped",
            stacklevel=2,
        )
    return result.height_map
