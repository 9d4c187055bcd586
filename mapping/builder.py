"""The height-map builder: points and depth frames in, a height map out, over any backend.

:class:`HeightMapBuilder` is the one interface over the registered map backends
(:data:`~mapping.backends.MAP_BACKENDS`: ``grid``, fast and uncertainty-aware; ``octree``,
the thesis's OctoMap pipeline). It back-projects frames (:mod:`mapping.cloud`), filters
them, models each point's height variance for the backends that keep one
(:mod:`mapping.grid`) and reads the map out; :func:`mapping.build.build_map` runs a whole
log through it.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

from locmap.errors import ConfigError, InputError
from locmap.heightmap import HeightMap
from mapping.backends import MAP_BACKENDS, backend_names
from mapping.cloud import (
    check_depth,
    check_intrinsics,
    check_transform,
    filter_points,
    frame_points,
    surface_slopes,
)
from mapping.grid import (
    R200_DEPTH_SIGMA,
    check_bounds,
    point_height_variances,
    pose_cov_to_world,
)

if TYPE_CHECKING:
    from mapping.build import MapConfig

__all__ = ["HeightMapBuilder", "check_backend"]


def check_backend(backend, error: type[ConfigError] | type[InputError] = ConfigError) -> None:
    """Raise ``error`` unless ``backend`` names a registered map backend."""
    names = backend_names()
    if not isinstance(backend, str) or backend not in names:
        raise error(f"backend: expected one of {names}, got {backend!r}")


class HeightMapBuilder:
    """Points and depth frames in, a :class:`~locmap.heightmap.HeightMap` out.

    Parameters
    ----------
    bounds : (x_min, x_max, y_min, y_max)
        World area of the map; the grid starts at its lower-left corner.
    resolution : float
        Cell size, metres.
    backend : str
        A registered map backend (:data:`~mapping.backends.MAP_BACKENDS`: ``"grid"``,
        ``"octree"``).
    z_range, min_depth, max_depth, pixel_stride, voxel_down, outlier_neighbors, outlier_std
        See :class:`~mapping.build.MapConfig`.
    height, depth_sigma, min_variance, max_slope
        Grid backend options (see :class:`~mapping.build.MapConfig`).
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
        check_backend(backend, InputError)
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
        # the backend's API: per-point variances (grid) or the sensor origin (octree)
        self._point_variances = bool(MAP_BACKENDS.metadata(backend)["point_variances"])
        self._acc = MAP_BACKENDS.get(backend)(
            self.bounds,
            self.resolution,
            z_range=z_range,
            min_variance=min_variance,
            voxel_size=voxel_size,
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
        """A builder over ``bounds`` with the options of a :class:`~mapping.build.MapConfig`."""
        return cls(bounds, config.resolution, config.backend, **config.builder_options())

    @property
    def shape(self) -> tuple[int, int]:
        """``(rows, cols)`` of the map."""
        return (self._acc.rows, self._acc.cols)

    @property
    def accumulator(self):
        """The backend's state (a GridAccumulator, an OctreeAccumulator, ...)."""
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
        if self._point_variances:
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
        grid = self._point_variances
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
        if self._point_variances:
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
