"""Depth images to point clouds: back-projection, the camera-to-world transform, Open3D filters.

A depth image of the rover's camera holds, per pixel, the distance along the optical axis
(camera optical frame: z forward, x right, y down). With pinhole intrinsics ``K`` a pixel
``(u, v)`` with depth ``d`` is the camera-frame point ``d * K^-1 (u, v, 1)``; the thesis's
Eq. 4.20 takes it to the world with the camera pose, ``p_world = R_world_cam p_cam +
t_world_cam``. Both steps are vectorised over the whole image; the unit-depth ray of every
pixel is computed once per ``(K, image shape)`` and cached.

Open3D is used for what it does well (voxel down-sampling, statistical outlier removal,
normals, PLY files). It is handed float64 arrays: ``Vector3dVector`` converts float64 about
15x faster than float32.
"""

from __future__ import annotations

import functools
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from locmap._io import atomic_path
from locmap.errors import InputError

__all__ = [
    "MM_TO_M",
    "FramePoints",
    "camera_to_world",
    "check_depth",
    "check_intrinsics",
    "check_transform",
    "depth_to_camera_points",
    "depth_to_world",
    "filter_points",
    "frame_points",
    "pixel_rays",
    "read_ply",
    "surface_slopes",
    "to_point_cloud",
    "write_ply",
]

#: Millimetres to metres, the unit of ``SensorLog`` depth frames (uint16, 0 = no return).
MM_TO_M = 1e-3


# ----------------------------------------------------------------------------- validation


def check_intrinsics(K, *, name: str = "K") -> np.ndarray:
    """Return ``K`` as a (3, 3) float64 pinhole matrix, or raise InputError naming ``name``.

    The focal lengths must be finite and positive and the last row ``(0, 0, 1)``.
    """
    try:
        K = np.asarray(K, dtype=np.float64)
    except (TypeError, ValueError):
        raise InputError(f"{name}: expected a (3, 3) array of numbers") from None
    if K.shape != (3, 3) or not np.all(np.isfinite(K)):
        raise InputError(f"{name}: expected a finite (3, 3) matrix, got shape {K.shape}")
    if not (K[0, 0] > 0 and K[1, 1] > 0) or not np.allclose(K[2], (0.0, 0.0, 1.0)):
        raise InputError(f"{name}: not a pinhole matrix (fx, fy > 0, last row 0 0 1): {K.tolist()}")
    return K


def check_transform(T, *, name: str = "T_world_cam") -> np.ndarray:
    """Return ``T`` as a finite rigid (4, 4) float64 transform, or raise InputError."""
    try:
        T = np.asarray(T, dtype=np.float64)
    except (TypeError, ValueError):
        raise InputError(f"{name}: expected a (4, 4) array of numbers") from None
    if T.shape != (4, 4):
        raise InputError(f"{name}: expected shape (4, 4), got {T.shape}")
    if not np.all(np.isfinite(T)):
        raise InputError(f"{name}: contains NaN or infinite values (a lost pose?)")
    R = T[:3, :3]
    if not np.allclose(R @ R.T, np.eye(3), atol=1e-6) or not np.allclose(T[3], (0, 0, 0, 1)):
        raise InputError(f"{name}: not a rigid transform (rotation not orthonormal)")
    return T


def check_depth(depth, *, name: str = "depth", shape: tuple[int, int] | None = None) -> np.ndarray:
    """Return a (H, W) depth image, or raise InputError naming ``name``.

    Integer images are millimetres (0 = no return); float images are metres (NaN or <= 0 =
    no return).
    """
    depth = np.asarray(depth)
    if depth.ndim != 2 or depth.size == 0:
        raise InputError(f"{name}: expected a non-empty (H, W) image, got shape {depth.shape}")
    if depth.dtype.kind not in "uif":
        raise InputError(f"{name}: expected integer millimetres or float metres, got {depth.dtype}")
    if shape is not None and depth.shape != tuple(shape):
        raise InputError(f"{name}: shape {depth.shape} differs from the expected {tuple(shape)}")
    return depth


# ----------------------------------------------------------------------------- back-projection


@functools.lru_cache(maxsize=16)
def _rays_cached(k_bytes: bytes, height: int, width: int, stride: int) -> np.ndarray:
    K = np.frombuffer(k_bytes, dtype=np.float64).reshape(3, 3)
    v, u = np.mgrid[0:height:stride, 0:width:stride].astype(np.float64)
    # K^-1 (u, v, 1) without a general inverse, skew included
    fx, s, cx = K[0]
    fy, cy = K[1, 1], K[1, 2]
    y = (v - cy) / fy
    x = (u - cx - s * y) / fx
    rays = np.stack([x, y, np.ones_like(x)], axis=-1)
    rays.setflags(write=False)
    return rays


def pixel_rays(K, shape: tuple[int, int], stride: int = 1) -> np.ndarray:
    """Unit-depth rays of every pixel (cached).

    Parameters
    ----------
    K : (3, 3) array_like
        Pinhole intrinsics.
    shape : (int, int)
        (H, W) of the full image.
    stride : int
        Take every ``stride``-th pixel along both axes.

    Returns
    -------
    (H', W', 3) float64, read-only
        ``K^-1 (u, v, 1)`` at the pixel centres used, so that depth ``d`` gives ``d * ray``.
    """
    K = check_intrinsics(K)
    h, w = (int(s) for s in shape)
    return _rays_cached(np.ascontiguousarray(K).tobytes(), h, w, int(stride))


def _depth_metres(depth: np.ndarray, stride: int) -> np.ndarray:
    d = depth[::stride, ::stride] if stride > 1 else depth
    # np.copyto with a mask: a boolean-indexed assignment costs ~10x more per pixel
    if d.dtype.kind in "ui":
        out = np.multiply(d, MM_TO_M, dtype=np.float64)
        np.copyto(out, np.nan, where=d == 0)
        return out
    out = d.astype(np.float64, copy=True)
    np.copyto(out, np.nan, where=~(out > 0))  # NaN, <= 0 and -inf: no return
    return out


def _valid_depth(d: np.ndarray, min_depth: float, max_depth: float) -> np.ndarray:
    # comparisons with NaN are False: no-return pixels drop out here
    return (d >= min_depth) & (d <= max_depth)


def depth_to_camera_points(
    depth,
    K,
    *,
    min_depth: float = 0.0,
    max_depth: float = np.inf,
    stride: int = 1,
) -> np.ndarray:
    """Back-project a depth image to camera-frame points.

    Parameters
    ----------
    depth : (H, W) uint16 millimetres (0 = no return) or float metres (NaN = no return)
    K : (3, 3) array_like
    min_depth, max_depth : float
        Pixels whose depth (along the optical axis, metres) is outside this range are dropped.
    stride : int
        Use every ``stride``-th pixel along both axes.

    Returns
    -------
    (N, 3) float64
        Points in the camera optical frame, in row-major pixel order.
    """
    depth = check_depth(depth)
    rays = pixel_rays(K, depth.shape, stride).reshape(-1, 3)
    d = _depth_metres(depth, stride).ravel()
    sel = np.flatnonzero(_valid_depth(d, min_depth, max_depth))
    return rays.take(sel, axis=0) * d.take(sel)[:, None]


def camera_to_world(points_cam, T_world_cam) -> np.ndarray:
    """Eq. 4.20: ``p_world = R_world_cam p_cam + t_world_cam``.

    Parameters
    ----------
    points_cam : (N, 3) array_like
    T_world_cam : (4, 4) array_like

    Returns
    -------
    (N, 3) float64
    """
    T = check_transform(T_world_cam)
    pts = np.asarray(points_cam, dtype=np.float64)
    if pts.ndim != 2 or pts.shape[1] != 3:
        raise InputError(f"points_cam: expected shape (N, 3), got {pts.shape}")
    # a contiguous R^T: numpy's matmul with the strided view is ~500x slower
    return pts @ np.ascontiguousarray(T[:3, :3].T) + T[:3, 3]


@dataclass(eq=False)
class FramePoints:
    """World points of one depth frame and what the variance model needs about them.

    Attributes
    ----------
    points : (N, 3) float64
        World points of the valid pixels, row-major pixel order (a column-major array:
        each coordinate is contiguous).
    depth_m : (N,) float64
        Their depth along the optical axis.
    dirs : (N, 3) float64
        World-frame unit-depth rays (``points = origin + dirs * depth_m``).
    origin : (3,) float64
        Camera centre in the world.
    valid : (H', W') bool
        Which pixels (of the strided image) gave the points.
    image : (3, H', W') float64 or None
        World x, y, z of each pixel as three images, NaN at invalid pixels (kept for slope
        estimates); read-only (it may share memory with ``points``).
    n_pixels : int
        Pixels looked at; ``n_pixels - len(points)`` had no usable return.
    """

    points: np.ndarray
    depth_m: np.ndarray
    dirs: np.ndarray
    origin: np.ndarray
    valid: np.ndarray
    image: np.ndarray | None
    n_pixels: int

    def __len__(self) -> int:
        return int(self.points.shape[0])


def frame_points(
    depth,
    K,
    T_world_cam,
    *,
    min_depth: float = 0.0,
    max_depth: float = np.inf,
    stride: int = 1,
    keep_image: bool = False,
) -> FramePoints:
    """Back-project a depth frame straight into the world (the fused fast path).

    Rotating the cached unit rays once per frame and scaling them by depth costs the same
    as transforming camera points, without the intermediate camera-frame array.

    Parameters
    ----------
    depth : (H, W) uint16 millimetres or float metres
    K : (3, 3) array_like
    T_world_cam : (4, 4) array_like
    min_depth, max_depth : float
        Depth range kept, metres.
    stride : int
        Pixel stride.
    keep_image : bool
        Also return the (3, H', W') world-point images (for surface slopes).

    Returns
    -------
    FramePoints
    """
    depth = check_depth(depth)
    T = check_transform(T_world_cam)
    rays = pixel_rays(K, depth.shape, stride)
    d = _depth_metres(depth, stride)
    valid = _valid_depth(d, min_depth, max_depth)
    R, t = T[:3, :3], T[:3, 3]
    # Column arrays throughout: the points and rays live in (3, N) buffers and are handed out
    # as their (N, 3) transposes, so every per-axis pass (here, in the grid's cell lookup and
    # in the variance model) runs over contiguous memory, and the world-point image for the
    # slopes is a view of the same buffer when every pixel is valid. Selecting rows of an
    # (N, 3) array with a mask, or a matmul with a strided 3x3 view, each cost more than the
    # whole transform.
    flat_valid = valid.ravel()
    sel = None if flat_valid.all() else np.flatnonzero(flat_valid)
    rx = rays[..., 0].ravel()
    ry = rays[..., 1].ravel()
    dm = d.ravel()
    if sel is not None:
        rx, ry, dm = rx.take(sel), ry.take(sel), dm.take(sel)
    n = len(dm)
    dirs_t = np.empty((3, n))
    points_t = np.empty((3, n))
    for i in range(3):
        # world ray = R @ (x, y, 1)
        col = dirs_t[i]
        np.multiply(rx, R[i, 0], out=col)
        col += ry * R[i, 1]
        col += R[i, 2]
        np.multiply(col, dm, out=points_t[i])
        points_t[i] += t[i]
    image = None
    if keep_image:
        if sel is None:
            image = points_t.reshape(3, *valid.shape)
            image.flags.writeable = False  # a view of the points: not to be written through
        else:
            image = np.full((3, flat_valid.size), np.nan)
            image[:, sel] = points_t
            image = image.reshape(3, *valid.shape)
            image.flags.writeable = False
    points, dirs = points_t.T, dirs_t.T
    return FramePoints(
        points=points,
        depth_m=dm,
        dirs=dirs,
        origin=t.copy(),
        valid=valid,
        image=image,
        n_pixels=int(d.size),
    )


def depth_to_world(
    depth,
    K,
    T_world_cam,
    *,
    min_depth: float = 0.0,
    max_depth: float = np.inf,
    stride: int = 1,
) -> np.ndarray:
    """World points ``(N, 3)`` float64 of a depth frame; see :func:`frame_points`."""
    return frame_points(
        depth, K, T_world_cam, min_depth=min_depth, max_depth=max_depth, stride=stride
    ).points


def surface_slopes(
    image: np.ndarray, valid: np.ndarray, max_slope: float = 1.0, *, dtype=np.float64
) -> np.ndarray:
    """Terrain gradient ``(dz/dx, dz/dy)`` at each valid pixel, from the world-point images.

    The surface normal is the cross product of the image-space differences of the world
    points (forward differences, backward at the border or next to a missing pixel). At
    depth discontinuities (a rock's silhouette) the difference spans two surfaces and the
    slope is meaningless, so its magnitude is clipped to ``max_slope``.

    Parameters
    ----------
    image : (3, H, W) float64
        World x, y, z images with NaN at invalid pixels (:attr:`FramePoints.image`).
    valid : (H, W) bool
    max_slope : float
        Largest gradient magnitude returned.
    dtype : numpy dtype
        Precision of the normals and the result (float32 for the variance model's fast
        path); the differences of the world coordinates are always taken in float64.

    Returns
    -------
    (N, 2) dtype
        For the valid pixels in row-major order; 0 where no neighbour was valid.
    """
    image = np.asarray(image, dtype=np.float64)
    valid = np.asarray(valid, dtype=bool)
    if image.ndim != 3 or image.shape[0] != 3 or image.shape[1:] != valid.shape:
        raise InputError(
            f"image, valid: expected (3, H, W) and (H, W), got {image.shape} and {valid.shape}"
        )
    all_valid = bool(valid.all())
    _, h, w = image.shape
    flat = image.reshape(3, -1)

    def diff(step: int, n: int, along_u: bool) -> np.ndarray:
        # Forward differences of the three images at once, backward at the far border. Along
        # u they are taken on the flattened images (a shift by one element: 4x faster than
        # the strided column slices; the wrapped last column is then overwritten).
        d = np.empty(flat.shape, dtype)
        if n < 2:
            d.fill(np.nan)
            return d
        np.subtract(flat[:, step:], flat[:, :-step], out=d[:, :-step], casting="same_kind")
        d3 = d.reshape(3, h, w)
        if along_u:
            d3[:, :, -1] = d3[:, :, -2]
        else:
            d3[:, -1, :] = d3[:, -2, :]
        if not all_valid and n > 2:
            # a valid pixel (not on the border) whose forward neighbour is missing (NaN)
            # takes the backward difference (NaN too when that one is missing as well: the
            # slope becomes 0 below); few pixels, so by index
            if along_u:
                need = valid[:, 1:-1] & ~valid[:, 2:]
                r, c = np.nonzero(need)
                idx = r * w + (c + 1)
            else:
                need = valid[1:-1, :] & ~valid[2:, :]
                r, c = np.nonzero(need)
                idx = (r + 1) * w + c
            if len(idx):
                d[:, idx] = flat[:, idx] - flat[:, idx - step]
        return d

    du = diff(1, w, True).reshape(3, h, w)
    dv = diff(w, h, False).reshape(3, h, w)
    # the normal du x dv, one component at a time into a reused buffer
    shape = valid.shape
    flat_sel = None if all_valid else np.flatnonzero(valid.ravel())
    n_out = valid.size if all_valid else len(flat_sel)
    normal = np.empty((3, n_out), dtype)
    tmp = np.empty(shape, dtype)
    full = np.empty(shape, dtype)
    for k, (a, b) in enumerate(((1, 2), (2, 0), (0, 1))):
        np.multiply(du[a], dv[b], out=full)
        np.multiply(du[b], dv[a], out=tmp)
        full -= tmp
        if flat_sel is None:
            normal[k] = full.ravel()
        else:
            full.ravel().take(flat_sel, out=normal[k])
    nx, ny, nz = normal
    # g = -(nx, ny) / nz, written straight into the (2, N) buffer handed out as (N, 2); the
    # clip to max_slope as whole-array passes (on noisy depth most pixels can need it)
    g = np.empty((2, n_out), dtype)
    mx = float(max_slope)
    with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
        np.divide(-1.0, nz, out=nz)
        np.multiply(nx, nz, out=g[0])
        np.multiply(ny, nz, out=g[1])
        m2 = nx  # reuse: |g|^2
        np.multiply(g[0], g[0], out=m2)
        np.multiply(g[1], g[1], out=ny)
        m2 += ny
        if bool(np.all(m2 <= mx * mx)):  # every slope finite and within max_slope
            return g.T
        odd = np.flatnonzero(~np.isfinite(m2))  # no valid neighbour, a degenerate normal
        g_odd = g[:, odd]
        scale = np.sqrt(m2, out=m2)
        np.divide(mx, scale, out=scale)
        np.minimum(scale, 1.0, out=scale)  # 0 / 0 -> inf -> 1: a flat pixel stays flat
        g *= scale
    if len(odd):
        # as written: non-finite components become 0, then the magnitude is clipped
        g_odd[~np.isfinite(g_odd)] = 0.0
        mag = np.hypot(g_odd[0], g_odd[1])
        big = mag > mx
        g_odd[:, big] *= mx / mag[big]
        g[:, odd] = g_odd
    return g.T


# ----------------------------------------------------------------------------- Open3D


def to_point_cloud(points, colors=None):
    """An ``open3d.geometry.PointCloud`` from (N, 3) points (and colours in [0, 1]).

    Arrays are handed over as contiguous float64 (the fast conversion path).
    """
    from mapping._open3d import o3d

    pts = np.ascontiguousarray(points, dtype=np.float64)
    if pts.ndim != 2 or pts.shape[1] != 3:
        raise InputError(f"points: expected shape (N, 3), got {pts.shape}")
    pc = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(pts))
    if colors is not None:
        col = np.ascontiguousarray(colors, dtype=np.float64)
        if col.shape != pts.shape:
            raise InputError(f"colors: expected shape {pts.shape}, got {col.shape}")
        pc.colors = o3d.utility.Vector3dVector(col)
    return pc


def filter_points(
    points,
    *,
    voxel_size: float | None = None,
    nb_neighbors: int | None = None,
    std_ratio: float = 2.0,
) -> np.ndarray:
    """Open3D's per-frame filters: voxel down-sampling, then statistical outlier removal.

    Parameters
    ----------
    points : (N, 3) array_like
    voxel_size : float, optional
        ``voxel_down_sample`` cell size in metres (points of a voxel become their centroid).
    nb_neighbors : int, optional
        ``remove_statistical_outlier`` neighbourhood; None skips outlier removal.
    std_ratio : float
        Points whose mean neighbour distance exceeds the global mean by ``std_ratio``
        standard deviations are removed.

    Returns
    -------
    (M, 3) float64
    """
    pts = np.asarray(points, dtype=np.float64)
    if pts.ndim != 2 or pts.shape[1] != 3:
        raise InputError(f"points: expected shape (N, 3), got {pts.shape}")
    if len(pts) == 0 or (voxel_size is None and nb_neighbors is None):
        return pts
    pc = to_point_cloud(pts)
    if voxel_size is not None:
        if not voxel_size > 0:
            raise InputError(f"voxel_size: must be > 0, got {voxel_size}")
        pc = pc.voxel_down_sample(float(voxel_size))
    if nb_neighbors is not None and len(pc.points) > nb_neighbors:
        pc, _ = pc.remove_statistical_outlier(int(nb_neighbors), float(std_ratio))
    return np.asarray(pc.points)


def write_ply(path: str | os.PathLike, points, colors=None, *, ascii: bool = False) -> Path:
    """Write points (and colours) as a PLY file through Open3D, atomically.

    Parameters
    ----------
    path : str or os.PathLike
    points : (N, 3) array_like
    colors : (N, 3) array_like in [0, 1], optional
    ascii : bool
        Text PLY instead of binary.

    Returns
    -------
    pathlib.Path
    """
    from mapping._open3d import o3d

    pc = to_point_cloud(points, colors)
    with atomic_path(path, suffix=".ply") as tmp:
        if not o3d.io.write_point_cloud(str(tmp), pc, write_ascii=ascii):
            raise InputError(f"{path}: Open3D could not write the PLY file")
    return Path(path)


def read_ply(path: str | os.PathLike) -> np.ndarray:
    """Points (N, 3) float64 of a PLY file (Open3D)."""
    from locmap.errors import DatasetFormatError
    from mapping._open3d import o3d

    if not Path(path).is_file():
        raise DatasetFormatError("no such file", path=path)
    pc = o3d.io.read_point_cloud(str(path), format="ply")
    return np.asarray(pc.points, dtype=np.float64)
