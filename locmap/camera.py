"""The one pinhole camera model: intrinsics, pixel rays, back-projection, a chassis mount.

Conventions (DESIGN.md): the optical frame has z forward, x right, y down; pixel
``(u, v)`` is the (column, row) index and the centre of pixel (0, 0) lies at (0, 0), so a
centred camera of ``W x H`` pixels has its principal point at ``((W - 1) / 2, (H - 1) / 2)``
(as pybullet's renderer draws). The simulator's depth camera and the mapping package's
synthetic camera both build their ``K`` and ``T_base_cam`` here.

numpy only, cheap to import.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from locmap.errors import InputError

__all__ = ["backproject", "forward_mount", "image_shape", "intrinsics", "pixel_rays"]


def intrinsics(
    width: int, height: int, *, vfov_deg: float | None = None, hfov_deg: float | None = None
) -> np.ndarray:
    """Pinhole ``K`` (3, 3): square pixels, principal point at the image centre.

    Parameters
    ----------
    width, height : int
        Image size in pixels.
    vfov_deg, hfov_deg : float
        The vertical or the horizontal field of view (exactly one); the other follows
        from the aspect ratio.

    Returns
    -------
    (3, 3) float64
        ``[[f, 0, (W - 1) / 2], [0, f, (H - 1) / 2], [0, 0, 1]]``.

    Raises
    ------
    InputError
        Not exactly one field of view, one outside (0, 180) degrees, or a size below 1.
    """
    if (vfov_deg is None) == (hfov_deg is None):
        raise InputError("intrinsics: give exactly one of vfov_deg and hfov_deg")
    if int(width) < 1 or int(height) < 1:
        raise InputError(f"intrinsics: image size must be >= 1, got {width} x {height}")
    fov = vfov_deg if vfov_deg is not None else hfov_deg
    if not 0.0 < float(fov) < 180.0:
        raise InputError(f"intrinsics: field of view must be in (0, 180) deg, got {fov!r}")
    side = height if vfov_deg is not None else width
    f = 0.5 * side / math.tan(math.radians(fov) / 2.0)
    return np.array([[f, 0.0, 0.5 * (width - 1)], [0.0, f, 0.5 * (height - 1)], [0.0, 0.0, 1.0]])


def image_shape(K) -> tuple[int, int]:
    """``(H, W)`` of the centred camera whose principal point ``K`` holds.

    Parameters
    ----------
    K : (3, 3) array_like
    """
    K = np.asarray(K, dtype=np.float64)
    return round(float(2.0 * K[1, 2])) + 1, round(float(2.0 * K[0, 2])) + 1


def pixel_rays(K, u, v) -> np.ndarray:
    """Unit-depth rays ``K^-1 (u, v, 1)`` of pixel coordinates (skew included).

    Parameters
    ----------
    K : (3, 3) array_like
    u, v : array_like
        Column and row coordinates (broadcast together).

    Returns
    -------
    (..., 3) float64
        ``(x, y, 1)`` in the optical frame: depth ``d`` along the axis gives ``d * ray``.
    """
    K = np.asarray(K, dtype=np.float64)
    u = np.asarray(u, dtype=np.float64)
    v = np.asarray(v, dtype=np.float64)
    y = (v - K[1, 2]) / K[1, 1]
    x = (u - K[0, 2]) / K[0, 0] if K[0, 1] == 0 else (u - K[0, 2] - K[0, 1] * y) / K[0, 0]
    x, y = np.broadcast_arrays(x, y)
    return np.stack([x, y, np.ones_like(x)], axis=-1)


def backproject(depth_m: np.ndarray, K) -> np.ndarray:
    """Camera-frame points of the valid pixels of a depth image.

    Parameters
    ----------
    depth_m : (H, W) array_like
        Depth along the optical axis in metres; NaN or <= 0 = no return.
    K : (3, 3) array_like

    Returns
    -------
    (P, 3) float64
        One point per finite, positive pixel, in row-major pixel order.
    """
    depth_m = np.asarray(depth_m)
    v, u = np.nonzero(np.isfinite(depth_m) & (depth_m > 0))
    z = depth_m[v, u].astype(np.float64)
    rays = pixel_rays(K, u, v)
    return np.column_stack([rays[:, 0] * z, rays[:, 1] * z, z])


def forward_mount(mount_xyz: Sequence[float], pitch_down_deg: float) -> np.ndarray:
    """``T_base_cam`` (4, 4) of a camera looking along the base's x axis, tilted down.

    Parameters
    ----------
    mount_xyz : (3,) sequence of float
        The optical centre in the base frame (x forward, y left, z up).
    pitch_down_deg : float
        Tilt of the optical axis below the base's x axis.

    Returns
    -------
    (4, 4) float64
        The optical frame (z forward, x right, y down) in the base frame.
    """
    a = math.radians(pitch_down_deg)
    z_cam = np.array([math.cos(a), 0.0, -math.sin(a)])
    x_cam = np.array([0.0, -1.0, 0.0])
    y_cam = np.cross(z_cam, x_cam)
    T = np.eye(4)
    T[:3, 0] = x_cam
    T[:3, 1] = y_cam
    T[:3, 2] = z_cam
    T[:3, 3] = mount_xyz
    return T
