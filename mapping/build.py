"""From depth frames and poses to a height map: the builder and the pipeline.

:class:`HeightMapBuilder` is the one interface over the two backends (``grid``, fast and
uncertainty-aware; ``octree``, the thesis's OctoMap pipeline). :func:`build_height_map` runs a
whole :class:`~locmap.sensorlog.SensorLog` with a trajectory through it: it lifts planar
estimates to SE(3) (:func:`lift_trajectory`), pairs each depth frame with its pose and
covariance, integrates the frames, and fills holes.
"""

from __future__ import annotations

import math
import sys
import time
import warnings
from dataclasses import asdict, dataclass, field
from typing import Literal

import numpy as np
from tqdm import tqdm

from locmap.errors import ConfigError, InputError
from locmap.geometry import quat_from_rpy, se3_from_xyz_quat
from locmap.heightmap import HeightMap
from locmap.sensorlog import SensorLog
from locmap.trajectory import Trajectory
from mapping.cloud import (
    check_depth,
    check_intrinsics,
    check_transform,
    filter_points,
    frame_points,
    surface_slopes,
)
from mapping.fill import fill_height_map
from mapping.grid import (
    R200_DEPTH_SIGMA,
    GridAccumulator,
    check_bounds,
    point_height_variances,
    pose_cov_to_world,
)
from mapping.octree import OctreeAccumulator

__all__ = [
    "BACKENDS",
    "HeightMapBuilder",
    "MapBuild",
    "MapConfig",
    "auto_bounds",
    "build_height_map",
    "build_map",
    "frame_poses",
    "lift_trajectory",
]

BACKENDS = ("grid", "octree")


@dataclass(frozen=True)
class MapConfig:
    """How a map is built (TOML-friendly; see :func:`locmap.config.from_dict`).

    Parameters
    ----------
    resolution : float
        Cell size of the height map, metres.
    backend : {"grid", "octree"}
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
    """

    resolution: float = 0.05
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

    def __post_init__(self) -> None:
        if not (isinstance(self.resolution, (int, float)) and self.resolution > 0):
            raise ConfigError(f"resolution: must be > 0, got {self.resolution!r}")
        if self.backend not in BACKENDS:
            raise ConfigError(f"backend: expected one of {BACKENDS}, got {self.backend!r}")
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

    def builder_options(self) -> dict:
        """The keyword arguments of :class:`HeightMapBuilder` this config sets."""
        skip = {"resolution", "backend", "bounds", "margin", "fill", "fill_max_iterations"}
        skip |= {"lift", "max_dt", "frame_stride"}
        return {k: v for k, v in asdict(self).items() if k not in skip}


class HeightMapBuilder:
    """Points and depth frames in, a :class:`~locmap.heightmap.HeightMap` out.

    Parameters
    ----------
    bounds : (x_min, x_max, y_min, y_max)
        World area of the map; the grid starts at its lower-left corner.
    resolution : float
        Cell size, metres.
    backend : {"grid", "octree"}
    z_range, min_depth, max_depth, pixel_stride, voxel_down, outlier_neighbors, outlier_std
        See :class:`MapConfig`.
    height, depth_sigma, min_variance, max_slope
        Grid backend options (see :class:`MapConfig`).
    voxel_size, free_band, free_ray_step, memory_budget_mb, surface, engine, prune_levels
        Octree backend options (see :class:`~mapping.octree.OctreeAccumulator`).
    variance_dtype : {"float32", "float64"}
        Grid backend: working precision of the per-point variance model (heights are summed
        in float64 either way; float32 changes the map by ~1e-7 relative and is faster).

    Notes
    -----
    Points outside the bounds are counted (:attr:`stats`), never silently dropped. Each call
    checks its input before it touches the map, so a bad frame raises and leaves what was
    integrated so far intact.
    """

    def __init__(
        self,
        bounds,
        resolution: float,
        backend: str = "grid",
        *,
        z_range: tuple[float, float] = (-50.0, 50.0),
        min_depth: float = 0.0,
        max_depth: float = math.inf,
        pixel_stride: int = 1,
        voxel_down: float | None = None,
        outlier_neighbors: int | None = None,
        outlier_std: float = 2.0,
        height: str = "weighted",
        depth_sigma: tuple[float, float, float] | None = R200_DEPTH_SIGMA,
        min_variance: float = 1e-6,
        max_slope: float = 1.0,
        voxel_size: float = 0.03,
        free_band: float | None = 0.3,
        free_ray_step: int = 4,
        memory_budget_mb: float = 1024.0,
        surface: str = "top",
        engine: str = "open3d",
        prune_levels: int = 3,
        variance_dtype: str = "float32",
    ) -> None:
        if backend not in BACKENDS:
            raise InputError(f"backend: expected one of {BACKENDS}, got {backend!r}")
        self.backend = backend
        self.bounds = check_bounds(bounds)
        self.resolution = float(resolution)
        self.min_depth = float(min_depth)
        self.max_depth = float(max_depth)
        self.pixel_stride = int(pixel_stride)
        self.voxel_down = voxel_down
        self.outlier_neighbors = outlier_neighbors
        self.outlier_std = float(outlier_std)
        self.height = height
        self.depth_sigma = None if depth_sigma is None else tuple(float(v) for v in depth_sigma)
        self.max_slope = float(max_slope)
        if height not in ("weighted", "max", "min"):
            raise InputError(f"height: expected 'weighted', 'max' or 'min', got {height!r}")
        if variance_dtype not in ("float32", "float64"):
            raise InputError(
                f"variance_dtype: expected 'float32' or 'float64', got {variance_dtype!r}"
            )
        self.variance_dtype = np.dtype(variance_dtype)
        if backend == "grid":
            self._acc: GridAccumulator | OctreeAccumulator = GridAccumulator(
                self.bounds, self.resolution, z_range=z_range, min_variance=min_variance
            )
        else:
            self._acc = OctreeAccumulator(
                self.bounds,
                self.resolution,
                voxel_size=voxel_size,
                z_range=z_range,
                free_band=free_band,
                free_ray_step=free_ray_step,
                memory_budget_mb=memory_budget_mb,
                surface=surface,
                engine=engine,
                prune_levels=prune_levels,
            )
        self.frames = 0
        self.frames_empty = 0
        self.pixels = 0
        self.pixels_no_return = 0
        self.points_filtered_out = 0

    @classmethod
    def from_config(cls, bounds, config: MapConfig) -> HeightMapBuilder:
        return cls(bounds, config.resolution, config.backend, **config.builder_options())

    @property
    def shape(self) -> tuple[int, int]:
        return (self._acc.rows, self._acc.cols)

    @property
    def accumulator(self) -> GridAccumulator | OctreeAccumulator:
        """The backend's state (a GridAccumulator or an OctreeAccumulator)."""
        return self._acc

    @property
    def stats(self) -> dict:
        """Counts so far: frames, pixels and points in, out of bounds and invalid."""
        a = self._acc
        return {
            "backend": self.backend,
            "frames": self.frames,
            "frames_empty": self.frames_empty,
            "pixels": self.pixels,
            "pixels_no_return": self.pixels_no_return,
            "points_filtered_out": self.points_filtered_out,
            "points_in": a.points_in,
            "points_out_of_bounds": a.points_out,
            "points_invalid": a.points_invalid,
        }

    def integrate(
        self,
        points_world,
        *,
        origin=None,
        var_sensor=None,
        sigma_pose=None,
    ) -> tuple[int, int]:
        """Add world points.

        Parameters
        ----------
        points_world : (N, 3) array_like
        origin : (3,) array_like, optional
            Sensor position (octree: free space is traced from it).
        var_sensor, sigma_pose : (N,) array_like, optional
            Grid: each point's sensor height variance and pose height standard deviation.

        Returns
        -------
        n_in, n_out : int
            Points integrated and points outside the bounds.
        """
        pts = np.asarray(points_world, dtype=np.float64)
        if pts.ndim != 2 or pts.shape[1] != 3:
            raise InputError(f"points_world: expected shape (N, 3), got {pts.shape}")
        if self.backend == "grid":
            return self._acc.add(pts, var_sensor, sigma_pose)
        return self._acc.add(pts, origin)

    def integrate_frame(
        self,
        depth,
        K,
        T_world_cam,
        pose_cov=None,
        *,
        T_world_base=None,
    ) -> dict:
        """Back-project one depth frame and add its points.

        Parameters
        ----------
        depth : (H, W) uint16 millimetres (0 = no return) or float metres (NaN = none)
        K : (3, 3) array_like
        T_world_cam : (4, 4) array_like
            Camera pose; NaN (a lost pose) raises InputError before anything is added.
        pose_cov : (3, 3) or (6, 6) array_like, optional
            Covariance of the base pose (``x, y, yaw`` or ``x, y, z, roll, pitch, yaw``);
            the grid backend's variance layer carries it. Ignored by the octree backend.
        T_world_base : (4, 4) array_like, optional
            The base pose the covariance belongs to (the rotation error pivots there);
            default the camera pose.

        Returns
        -------
        dict
            ``points`` (back-projected), ``in``, ``out`` (of the bounds), ``no_return``.
        """
        depth = check_depth(depth)
        K = check_intrinsics(K)
        T = check_transform(T_world_cam)
        T_base = T if T_world_base is None else check_transform(T_world_base, name="T_world_base")
        cov = None
        if pose_cov is not None:
            cov = np.asarray(pose_cov, dtype=np.float64)
            if cov.shape not in ((3, 3), (6, 6)) or not np.all(np.isfinite(cov)):
                raise InputError(f"pose_cov: expected a finite (3, 3) or (6, 6), got {cov.shape}")
            if not np.any(cov):
                cov = None  # an exact pose: no pose term
        grid = self.backend == "grid"
        filtering = self.voxel_down is not None or self.outlier_neighbors is not None
        fp = frame_points(
            depth,
            K,
            T,
            min_depth=self.min_depth,
            max_depth=self.max_depth,
            stride=self.pixel_stride,
            keep_image=grid and cov is not None and not filtering,
        )
        self.frames += 1
        self.pixels += fp.n_pixels
        self.pixels_no_return += fp.n_pixels - len(fp)
        if len(fp) == 0:
            self.frames_empty += 1
            return {"points": 0, "in": 0, "out": 0, "no_return": fp.n_pixels}
        pts, depth_m, dirs, slopes = fp.points, fp.depth_m, fp.dirs, None
        if filtering:
            pts = filter_points(
                pts,
                voxel_size=self.voxel_down,
                nb_neighbors=self.outlier_neighbors,
                std_ratio=self.outlier_std,
            )
            self.points_filtered_out += len(fp) - len(pts)
            rel = pts - fp.origin
            depth_m = rel @ T[:3, 2]  # along the optical axis
            dirs = rel / depth_m[:, None]
            if grid and cov is not None:
                slopes = _normal_slopes(pts, self.max_slope, self.voxel_down or self.resolution)
        elif grid and cov is not None:
            slopes = surface_slopes(fp.image, fp.valid, self.max_slope, dtype=self.variance_dtype)
        if grid:
            # one fused pass (mapping.grid.point_height_variances; the plain references are
            # sensor_height_variance and pose_height_sigma, which the tests compare it with)
            var_s, sig_p = point_height_variances(
                pts,
                T_base[:3, 3],
                None if cov is None else pose_cov_to_world(cov, T_base),
                slopes,
                depth_m=depth_m,
                dirs=dirs,
                depth_sigma=self.depth_sigma,
                dtype=self.variance_dtype,
            )
            n_in, n_out = self._acc.add(pts, var_s, sig_p)
        else:
            n_in, n_out = self._acc.add(pts, fp.origin)
        return {
            "points": len(pts),
            "in": n_in,
            "out": n_out,
            "no_return": fp.n_pixels - len(fp),
        }

    def height_map(self) -> HeightMap:
        """The map so far (no hole filling): z and the variance, count, min_z, max_z layers."""
        if self.backend == "grid":
            z, layers = self._acc.layers(self.height)
        else:
            z, layers = self._acc.layers()
        layers["filled"] = np.zeros(z.shape, bool)
        return HeightMap(z, (self.bounds[0], self.bounds[2]), self.resolution, layers)

    @property
    def backend_stats(self) -> dict:
        """Octree: tiles, leaves, merged nodes of the last :meth:`height_map`."""
        return dict(getattr(self._acc, "last_stats", {}))


def _normal_slopes(points: np.ndarray, max_slope: float, spacing: float) -> np.ndarray:
    """Terrain gradients from Open3D normals, for filtered clouds (no image grid left)."""
    from mapping._open3d import o3d
    from mapping.cloud import to_point_cloud

    pc = to_point_cloud(points)
    pc.estimate_normals(o3d.geometry.KDTreeSearchParamHybrid(radius=4.0 * spacing, max_nn=30))
    n = np.asarray(pc.normals)
    with np.errstate(invalid="ignore", divide="ignore"):
        g = -n[:, :2] / n[:, 2:3]
    g[~np.isfinite(g)] = 0.0
    mag = np.hypot(g[:, 0], g[:, 1])
    big = mag > max_slope
    g[big] *= (max_slope / mag[big])[:, None]
    return g


# ----------------------------------------------------------------------------- poses


def _is_planar(traj: Trajectory) -> bool:
    return bool(np.all(traj.xyz[:, 2] == 0.0))


def lift_trajectory(
    log: SensorLog,
    trajectory: Trajectory,
    covariances=None,
    *,
    mode: str = "auto",
) -> tuple[Trajectory, np.ndarray | None]:
    """Lift planar pose estimates to SE(3), as DESIGN.md says.

    Roll and pitch come from the IMU; the height is wheel odometry integrated along the IMU
    attitude from the known start height (``log.truth_xyz[0, 2]``, as the start x, y and yaw
    are known to every localizer): an increment ``(dx, dy)`` in the base frame of step
    ``i-1`` rises by ``-sin(pitch) dx + cos(pitch) sin(roll) dy``, with the attitude averaged
    over the two steps. Its variance grows with the IMU's roll/pitch noise times the
    distance and with the odometry noise times the slope.

    Parameters
    ----------
    log : SensorLog
    trajectory : Trajectory
        Poses at (or near) the log's timestamps.
    covariances : (N, 3, 3) array_like, optional
        ``x, y, yaw`` covariances of the trajectory's poses.
    mode : {"auto", "always", "never"}
        "auto" lifts only a trajectory whose heights are all exactly zero (a planar
        localizer's output); "never" returns it unchanged.

    Returns
    -------
    trajectory : Trajectory
        With heights and attitude filled in (unchanged when not lifted).
    covariances : (N, 6, 6) float64 or None
        ``x, y, z, roll, pitch, yaw``; None when none were given.
    """
    if mode not in ("auto", "always", "never"):
        raise InputError(f"lift: expected 'auto', 'always' or 'never', got {mode!r}")
    n = len(trajectory)
    covs = None
    if covariances is not None:
        covs = np.asarray(covariances, dtype=np.float64)
        if covs.shape != (n, 3, 3) or not np.all(np.isfinite(covs)):
            raise InputError(
                f"covariances: expected finite ({n}, 3, 3) for {n} poses, got {covs.shape}"
            )
    lift = mode == "always" or (mode == "auto" and _is_planar(trajectory))
    cov6 = None
    if covs is not None:
        cov6 = np.zeros((n, 6, 6))
        for a, i in enumerate((0, 1, 5)):
            for b, j in enumerate((0, 1, 5)):
                cov6[:, i, j] = covs[:, a, b]
    if not lift:
        return trajectory, cov6

    z, var_z = _integrate_height(log)
    # the log's height and attitude at each pose's time (poses need not be the log's steps)
    t = trajectory.t
    z_at = np.interp(t, log.t, z)
    step = np.clip(np.searchsorted(log.t, t), 0, log.n_steps - 1)
    prev = np.clip(step - 1, 0, log.n_steps - 1)
    nearer = np.abs(log.t[prev] - t) < np.abs(log.t[step] - t)
    step = np.where(nearer, prev, step)
    roll, pitch = log.imu_rpy[step, 0], log.imu_rpy[step, 1]
    quat = quat_from_rpy(roll, pitch, trajectory.yaw)
    xyz = np.column_stack([trajectory.xyz[:, 0], trajectory.xyz[:, 1], z_at])
    lifted = Trajectory(trajectory.t.copy(), xyz, quat.reshape(n, 4))
    if cov6 is not None:
        s_rp = log.noise.imu_rp_rad**2
        cov6[:, 2, 2] = np.interp(t, log.t, var_z)
        cov6[:, 3, 3] = s_rp
        cov6[:, 4, 4] = s_rp
    return lifted, cov6


def _integrate_height(log: SensorLog) -> tuple[np.ndarray, np.ndarray]:
    """Height (N,) of each step from odometry along the IMU attitude, and its variance."""
    d = log.odom_delta
    rp = log.imu_rpy[:, :2]
    mid = np.vstack([rp[:1], 0.5 * (rp[1:] + rp[:-1])])
    roll, pitch = mid[:, 0], mid[:, 1]
    dz = -np.sin(pitch) * d[:, 0] + np.cos(pitch) * np.sin(roll) * d[:, 1]
    dz[0] = 0.0
    z = log.truth_xyz[0, 2] + np.cumsum(dz)
    s_rp2 = 0.5 * log.noise.imu_rp_rad**2  # two readings averaged
    s_xy = log.noise.odom_std(d)[:, 0]
    dvar = (d[:, 0] ** 2 + d[:, 1] ** 2) * s_rp2 + (np.sin(pitch) * s_xy) ** 2
    dvar[0] = 0.0
    return z, np.cumsum(dvar)


def frame_poses(
    log: SensorLog, trajectory: Trajectory, *, max_dt: float = 0.01
) -> tuple[np.ndarray, np.ndarray]:
    """The trajectory pose of each depth frame of ``log``.

    Returns
    -------
    pose_index : (F,) int64
        Index into ``trajectory`` per frame, -1 where no pose lies within ``max_dt``.
    T_world_base : (F, 4, 4) float64
        The poses (NaN rows where none).
    """
    if log.frames is None:
        raise InputError("log has no depth frames (/frames): nothing to map")
    t_frames = log.t[log.frames.step]
    j = np.searchsorted(trajectory.t, t_frames)
    lo = np.clip(j - 1, 0, len(trajectory) - 1)
    hi = np.clip(j, 0, len(trajectory) - 1)
    pick = np.where(
        np.abs(trajectory.t[hi] - t_frames) < np.abs(trajectory.t[lo] - t_frames), hi, lo
    )
    ok = np.abs(trajectory.t[pick] - t_frames) <= max_dt
    idx = np.where(ok, pick, -1).astype(np.int64)
    T = np.full((len(t_frames), 4, 4), np.nan)
    if np.any(ok):
        T[ok] = se3_from_xyz_quat(trajectory.xyz[pick[ok]], trajectory.quat_xyzw[pick[ok]])
    return idx, T


def auto_bounds(
    log: SensorLog, T_world_base: np.ndarray, config: MapConfig
) -> tuple[float, float, float, float]:
    """Bounds covering every used camera's reach, snapped to the resolution.

    The reach is the camera's range along its widest ray (the image corners), so every
    point the camera can return within ``max_depth`` lies inside.
    """
    fr = log.frames
    ok = np.all(np.isfinite(T_world_base.reshape(len(T_world_base), -1)), axis=1)
    if not np.any(ok):
        raise InputError("no depth frame has a pose: cannot derive the map bounds")
    cams = (T_world_base[ok] @ fr.T_base_cam)[:, :3, 3]
    h, w = fr.depth_mm.shape[1:] if fr.depth_mm.ndim == 3 else (1, 1)
    K = fr.K
    corners = np.array([[0, 0], [w, 0], [0, h], [w, h]], float)
    rays = np.column_stack(
        [(corners[:, 0] - K[0, 2]) / K[0, 0], (corners[:, 1] - K[1, 2]) / K[1, 1], np.ones(4)]
    )
    max_depth = config.max_depth
    if not math.isfinite(max_depth):
        max_depth = float(fr.depth_mm.max()) * 1e-3 if fr.depth_mm.size else 0.0
    reach = max_depth * float(np.linalg.norm(rays, axis=1).max()) + config.margin
    res = config.resolution
    x0 = math.floor((cams[:, 0].min() - reach) / res) * res
    x1 = math.ceil((cams[:, 0].max() + reach) / res) * res
    y0 = math.floor((cams[:, 1].min() - reach) / res) * res
    y1 = math.ceil((cams[:, 1].max() + reach) / res) * res
    return (x0, x1, y0, y1)


# ----------------------------------------------------------------------------- pipeline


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
        The (lifted) trajectory the frames were placed with.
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
        tqdm bar over the frames; default only when stderr is a terminal.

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
    show = sys.stderr.isatty() if progress is None else progress
    frames = np.flatnonzero(use)
    for f in tqdm(frames, desc=f"map ({config.backend})", disable=not show, leave=False):
        T_base = T_wb[f]
        cov = None if cov6 is None else cov6[pose_idx[f]]
        builder.integrate_frame(
            fr.depth_mm[f], fr.K, T_base @ fr.T_base_cam, cov, T_world_base=T_base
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
            "lifted": traj is not trajectory,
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
