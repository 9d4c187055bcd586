"""Synthetic depth frames: ray-cast an analytic terrain through a pinhole camera.

For tests and benchmarks that must not depend on the simulator: :class:`AnalyticTerrain`
is a height function ``z = f(x, y)`` (the synthetic loop world's undulating ground plus
optional Gaussian bumps), :func:`render_depth` ray-casts it exactly (coarse march to the
first crossing, then bisection) and :func:`attach_frames` gives a
:func:`locmap.testing.make_synthetic_log` log the depth frames its rover would have seen.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np

from locmap.camera import forward_mount, image_shape, intrinsics
from locmap.errors import InputError
from locmap.geometry import se3_from_xyz_quat
from locmap.heightmap import HeightMap
from locmap.sensorlog import DepthFrames, SensorLog

__all__ = [
    "AnalyticTerrain",
    "attach_frames",
    "default_camera",
    "loop_terrain",
    "random_bumps",
    "render_depth",
    "to_depth_mm",
]


def loop_terrain(x, y):
    """The ground of :func:`locmap.testing.make_synthetic_log`: ``0.3 sin(x/6) cos(y/9)``."""
    return 0.3 * np.sin(np.asarray(x) / 6.0) * np.cos(np.asarray(y) / 9.0)


@dataclass(frozen=True)
class AnalyticTerrain:
    """A height function: a base surface plus Gaussian bumps.

    Parameters
    ----------
    base : callable
        ``base(x, y) -> z`` on arrays; default :func:`loop_terrain`.
    bumps : sequence of (x, y, height, sigma)
        Gaussian bumps ``height * exp(-r^2 / (2 sigma^2))`` added to the base.
    """

    base: Callable = loop_terrain
    bumps: tuple[tuple[float, float, float, float], ...] = field(default_factory=tuple)

    def __call__(self, x, y):
        """Heights at the points ``(x, y)`` (broadcast together), float64."""
        x = np.asarray(x, dtype=np.float64)
        y = np.asarray(y, dtype=np.float64)
        z = np.asarray(self.base(x, y), dtype=np.float64) + np.zeros(np.broadcast(x, y).shape)
        if not self.bumps:
            return z
        xb, yb = np.broadcast_arrays(x, y)
        flat_x, flat_y, flat_z = xb.ravel(), yb.ravel(), z.reshape(-1)
        for bx, by, h, s in self.bumps:
            # a bump is evaluated only within 6 sigma of its centre (beyond, it adds less
            # than 1.6e-8 of its height): ray casting calls this on millions of points
            near = np.flatnonzero((np.abs(flat_x - bx) < 6.0 * s) & (np.abs(flat_y - by) < 6.0 * s))
            if near.size:
                d2 = (flat_x[near] - bx) ** 2 + (flat_y[near] - by) ** 2
                flat_z[near] += h * np.exp(-d2 / (2.0 * s * s))
        return flat_z.reshape(z.shape)

    def height_map(self, bounds, resolution: float) -> HeightMap:
        """The truth map: heights at the cell centres of the grid over ``bounds``."""
        from mapping.grid import grid_shape

        rows, cols = grid_shape(bounds, resolution)
        return HeightMap.from_function(
            lambda X, Y: self(X, Y), (bounds[0], bounds[2]), (rows, cols), resolution
        )


def random_bumps(
    rng: np.random.Generator,
    n: int,
    area: tuple[float, float, float, float],
    *,
    height: tuple[float, float] = (0.15, 0.4),
    sigma: tuple[float, float] = (0.2, 0.5),
    avoid: np.ndarray | None = None,
    clearance: float = 1.5,
) -> tuple[tuple[float, float, float, float], ...]:
    """``n`` random bumps inside ``area``, at least ``clearance`` from the points ``avoid``.

    Keeps bumps off the rover's path, whose truth heights come from the base surface only.
    """
    out: list[tuple[float, float, float, float]] = []
    tries = 0
    while len(out) < n and tries < 100 * max(n, 1):
        tries += 1
        x = rng.uniform(area[0], area[1])
        y = rng.uniform(area[2], area[3])
        if avoid is not None and len(avoid):
            if np.min(np.hypot(avoid[:, 0] - x, avoid[:, 1] - y)) < clearance:
                continue
        out.append((x, y, rng.uniform(*height), rng.uniform(*sigma)))
    return tuple(out)


def default_camera(
    width: int = 160,
    height: int = 120,
    *,
    hfov_deg: float = 56.0,
    tilt_deg: float = 45.0,
    mount_xyz: Sequence[float] = (1.0, 0.0, 1.0),
) -> tuple[np.ndarray, np.ndarray]:
    """An R200-like camera on the chassis front, looking forward and ``tilt_deg`` down.

    The simulator's camera model (:mod:`locmap.camera`): square pixels, principal point
    ``((W - 1) / 2, (H - 1) / 2)``.

    Returns
    -------
    K : (3, 3) float64
    T_base_cam : (4, 4) float64
        Optical frame (z forward, x right, y down) in the base frame (x forward, z up).
    """
    return intrinsics(width, height, hfov_deg=hfov_deg), forward_mount(mount_xyz, tilt_deg)


def render_depth(
    surface: Callable,
    K,
    T_world_cam,
    shape: tuple[int, int],
    *,
    min_depth: float = 0.05,
    max_depth: float = 10.0,
    n_coarse: int = 96,
    n_bisect: int = 40,
) -> np.ndarray:
    """Ray-cast a height function: depth along the optical axis of each pixel.

    Parameters
    ----------
    surface : callable
        ``surface(x, y) -> z`` on arrays.
    K : (3, 3) array_like
    T_world_cam : (4, 4) array_like
    shape : (H, W)
    min_depth, max_depth : float
        Depth range searched (metres).
    n_coarse : int
        March steps over the range: features thinner than a step may be missed.
    n_bisect : int
        Bisection steps after the first crossing (each halves the depth error).

    Returns
    -------
    (H, W) float64
        Depth in metres; NaN where the ray does not meet the surface within the range (or
        starts below it).
    """
    from mapping.cloud import check_transform, pixel_rays

    T = check_transform(T_world_cam)
    rays = pixel_rays(K, shape).reshape(-1, 3) @ T[:3, :3].T  # unit depth, world frame
    o = T[:3, 3]

    s_grid = np.linspace(min_depth, max_depth, n_coarse)
    p = o + rays[:, None, :] * s_grid[None, :, None]  # (M, n_coarse, 3)
    below = p[..., 2] - surface(p[..., 0], p[..., 1]) <= 0
    del p
    hit = below.any(axis=1) & ~below[:, 0]
    k = np.argmax(below, axis=1)
    lo = s_grid[np.maximum(k - 1, 0)]
    hi = s_grid[k]
    lo, hi = lo[hit], hi[hit]
    sub = rays[hit]
    for _ in range(n_bisect):
        mid = 0.5 * (lo + hi)
        p = o + sub * mid[:, None]
        above = p[:, 2] - surface(p[:, 0], p[:, 1]) > 0
        lo = np.where(above, mid, lo)
        hi = np.where(above, hi, mid)
    depth = np.full(len(rays), np.nan)
    depth[hit] = 0.5 * (lo + hi)
    return depth.reshape(shape)


def to_depth_mm(depth_m: np.ndarray) -> np.ndarray:
    """Metres (NaN = no return) to the log's uint16 millimetres (0 = no return)."""
    mm = np.rint(np.nan_to_num(depth_m, nan=0.0) * 1000.0)
    mm[(mm < 1) | (mm > 65535)] = 0
    return mm.astype(np.uint16)


def attach_frames(
    log: SensorLog,
    surface: Callable | None = None,
    *,
    every: int = 5,
    K=None,
    T_base_cam=None,
    shape: tuple[int, int] | None = None,
    max_depth: float = 5.0,
    min_depth: float = 0.3,
) -> SensorLog:
    """A copy of ``log`` with depth frames rendered from its true poses.

    Parameters
    ----------
    log : SensorLog
    surface : callable, optional
        The terrain; default the synthetic loop world's ground.
    every : int
        A frame every ``every`` steps (from step 0).
    K, T_base_cam : array_like, optional
        Camera; default :func:`default_camera`.
    shape : (H, W), optional
        Image size; default from ``K``'s principal point (``(2 cy + 1) x (2 cx + 1)``,
        :func:`locmap.camera.image_shape`).
    max_depth, min_depth : float
        The camera's range (returns beyond are 0 = no return).

    Returns
    -------
    SensorLog
    """
    if every < 1:
        raise InputError(f"every: must be >= 1, got {every}")
    surface = surface if surface is not None else AnalyticTerrain()
    if K is None or T_base_cam is None:
        K0, T0 = default_camera()
        K = K0 if K is None else K
        T_base_cam = T0 if T_base_cam is None else T_base_cam
    K = np.asarray(K, dtype=np.float64)
    T_base_cam = np.asarray(T_base_cam, dtype=np.float64)
    if shape is None:
        shape = image_shape(K)
    steps = np.arange(0, log.n_steps, every)
    T_wb = se3_from_xyz_quat(log.truth_xyz[steps], log.truth_quat_xyzw[steps])
    frames = np.zeros((len(steps), *shape), np.uint16)
    for i, T in enumerate(T_wb):
        d = render_depth(
            surface, K, T @ T_base_cam, shape, min_depth=min_depth, max_depth=max_depth
        )
        frames[i] = to_depth_mm(d)
    return dataclasses.replace(
        log, frames=DepthFrames(step=steps, depth_mm=frames, K=K, T_base_cam=T_base_cam)
    )
