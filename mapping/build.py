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
from mapping.grid import R200_DEPTH_SIGMA, check_bounds
from mapping.poses import auto_bounds, frame_poses, lift_trajectory
from mapping.terrain import TerrainHeight, apply_height_corrections

__all__ = ["MapBuild", "MapConfig", "build_height_map", "build_map"]


@dataclass(frozen=True)
class MapConfig:
    """How a map is built (TOML-friendly; see :func:`locmap.config.from_dict`).

    Parameters
    ----------
    resolution : float
        Cell size of the height map, metres.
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

    def __post_init__(self) -> None:
        if not (isinstance(self.resolution, (int, float)) and self.resolution > 0):
            raise ConfigError(f"resolution: must be > 0, got {self.resolution!r}")
        check_backend(self.backend, ConfigError)
        if self.bounds is not None:
            try:
                check_bounds(self.bounds)
            except InputError as exc:
                raise ConfigError(str(exc)) from None
        if not 0 <= self.min_depth < self.max_depth:
            raise ConfigError(
                f"min_depth, max_depth: need 0 <= min < max, got {self.min_depth}, {self.max_depth}"
            )
        for name in ("pixel_stride", "frame_stride"):
            if getattr(self, name) < 1:
                raise ConfigError(f"{name}: must be >= 1, got {getattr(self, name)}")
        if self.margin < 0 or self.max_dt < 0:
            raise ConfigError("margin and max_dt must be >= 0")
        if self.terrain_height not in ("auto", "always", "never"):
            raise ConfigError(
                f"terrain_height: expected 'auto', 'always' or 'never', got {self.terrain_height!r}"
            )
        if not (isinstance(self.terrain_radius_m, (int, float)) and self.terrain_radius_m > 0):
            raise ConfigError(f"terrain_radius_m: must be > 0, got {self.terrain_radius_m!r}")
        if self.terrain_fit not in ("plane", "offset"):
            raise ConfigError(
                f"terrain_fit: expected 'plane' or 'offset', got {self.terrain_fit!r}"
            )
        for name in ("terrain_min_points", "terrain_pixel_stride"):
            if getattr(self, name) < 1:
                raise ConfigError(f"{name}: must be >= 1, got {getattr(self, name)}")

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
    traj, cov6 = lift_trajectory(log, trajectory, covariances, mode=config.lift)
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
        )
    t_terrain = 0.0
    disable = None if progress is None else not progress
    for f in tqdm(frames, desc=f"map ({config.backend})", disable=disable, leave=False):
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
    progress: bool | None = None,
) -> HeightMap:
    """:func:`build_map`'s height map (warns when points fell outside the bounds).

    Use :func:`build_map` for the statistics (points in and out of bounds, coverage).
    """
    result = build_map(log, trajectory, config, covariances=covariances, progress=progress)
    out = result.stats["points_out_of_bounds"]
    if out:
        total = out + result.stats["points_in"]
        warnings.warn(
            f"{out} of {total} points ({100.0 * out / total:.2f} %) fell outside the map bounds "
            f"{result.stats['bounds']} or z_range and were not mapped",
            stacklevel=2,
        )
    return result.height_map
