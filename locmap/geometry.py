"""SE(2) and SE(3) helpers on numpy and :class:`scipy.spatial.transform.Rotation`.

Conventions (DESIGN.md): angles in radians wrapped to [-pi, pi) by :func:`wrap_angle`;
quaternions stored x, y, z, w; transforms named by the frames they map,
``T_world_cam @ p_cam = p_world``, as (4, 4) float64 arrays. SE(2) poses are arrays
``(..., 3)`` of ``x, y, yaw``.
"""

from __future__ import annotations

import numpy as np

from locmap.errors import InputError

__all__ = [
    "apply_transform",
    "quat_from_rpy",
    "rpy_from_matrix",
    "rpy_from_quat",
    "se2_compose",
    "se2_compose_jacobians",
    "se2_from_matrix",
    "se2_inverse",
    "se2_relative",
    "se2_to_matrix",
    "se3_from_se2",
    "se3_from_xyz_quat",
    "se3_from_xyz_rpy",
    "se3_inverse",
    "se3_to_xyz_quat",
    "wrap_angle",
    "yaw_from_quat",
]

_TWO_PI = 2.0 * np.pi


def wrap_angle(angle_rad):
    """Wrap angles to [-pi, pi).

    Parameters
    ----------
    angle_rad : float or ndarray
        Angles in radians, any shape.

    Returns
    -------
    float or ndarray
        Same shape, each value in [-pi, pi).
    """
    wrapped = np.mod(np.asarray(angle_rad, dtype=float) + np.pi, _TWO_PI) - np.pi
    # np.mod can return exactly 2*pi for tiny negative inputs through rounding, which maps
    # to +pi: fold it back so the half-open interval holds.
    wrapped = np.where(wrapped >= np.pi, wrapped - _TWO_PI, wrapped)
    if np.ndim(wrapped) == 0:
        return float(wrapped)
    return wrapped


def _as_se2(pose, name: str) -> np.ndarray:
    arr = np.asarray(pose, dtype=float)
    if arr.shape[-1:] != (3,):
        raise InputError(f"{name}: expected SE(2) pose(s) of shape (..., 3), got {arr.shape}")
    return arr


def se2_compose(a, b) -> np.ndarray:
    """Compose SE(2) poses, ``a o b`` (b expressed in a's frame).

    Parameters
    ----------
    a, b : (..., 3) array_like
        ``x, y, yaw``; broadcast against each other.

    Returns
    -------
    (..., 3) ndarray
    """
    a = _as_se2(a, "a")
    b = _as_se2(b, "b")
    c, s = np.cos(a[..., 2]), np.sin(a[..., 2])
    x = a[..., 0] + c * b[..., 0] - s * b[..., 1]
    y = a[..., 1] + s * b[..., 0] + c * b[..., 1]
    yaw = wrap_angle(a[..., 2] + b[..., 2])
    return np.stack(np.broadcast_arrays(x, y, yaw), axis=-1)


def se2_inverse(a) -> np.ndarray:
    """Inverse of SE(2) poses: ``se2_compose(se2_inverse(a), a) == identity``.

    Parameters
    ----------
    a : (..., 3) array_like

    Returns
    -------
    (..., 3) ndarray
    """
    a = _as_se2(a, "a")
    c, s = np.cos(a[..., 2]), np.sin(a[..., 2])
    x = -c * a[..., 0] - s * a[..., 1]
    y = s * a[..., 0] - c * a[..., 1]
    return np.stack([x, y, wrap_angle(-a[..., 2]) * np.ones_like(x)], axis=-1)


def se2_relative(a, b) -> np.ndarray:
    """Pose of ``b`` in the frame of ``a``: ``a^-1 o b``.

    ``se2_compose(a, se2_relative(a, b)) == b``. This is how an odometry increment
    (in the previous base frame) is computed from two consecutive world poses.

    Parameters
    ----------
    a, b : (..., 3) array_like

    Returns
    -------
    (..., 3) ndarray
    """
    return se2_compose(se2_inverse(a), b)


def se2_compose_jacobians(a, b) -> tuple[np.ndarray, np.ndarray]:
    """Jacobians of ``se2_compose(a, b)`` with respect to ``a`` and ``b``.

    Parameters
    ----------
    a, b : (3,) array_like

    Returns
    -------
    J_a, J_b : (3, 3) ndarray
        Used to propagate covariances through odometry: ``P' = J_a P J_a^T + J_b Q J_b^T``.
    """
    a = _as_se2(a, "a")
    b = _as_se2(b, "b")
    c, s = np.cos(a[2]), np.sin(a[2])
    J_a = np.array(
        [
            [1.0, 0.0, -s * b[0] - c * b[1]],
            [0.0, 1.0, c * b[0] - s * b[1]],
            [0.0, 0.0, 1.0],
        ]
    )
    J_b = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    return J_a, J_b


def se2_to_matrix(pose) -> np.ndarray:
    """SE(2) pose(s) to homogeneous (..., 3, 3) matrices."""
    pose = _as_se2(pose, "pose")
    c, s = np.cos(pose[..., 2]), np.sin(pose[..., 2])
    out = np.zeros((*pose.shape[:-1], 3, 3))
    out[..., 0, 0] = c
    out[..., 0, 1] = -s
    out[..., 1, 0] = s
    out[..., 1, 1] = c
    out[..., 0, 2] = pose[..., 0]
    out[..., 1, 2] = pose[..., 1]
    out[..., 2, 2] = 1.0
    return out


def se2_from_matrix(T) -> np.ndarray:
    """Homogeneous (..., 3, 3) matrices to SE(2) poses (..., 3)."""
    T = np.asarray(T, dtype=float)
    if T.shape[-2:] != (3, 3):
        raise InputError(f"T: expected (..., 3, 3) matrices, got {T.shape}")
    yaw = wrap_angle(np.arctan2(T[..., 1, 0], T[..., 0, 0]))
    return np.stack(np.broadcast_arrays(T[..., 0, 2], T[..., 1, 2], yaw), axis=-1)


def _check_quat(quat_xyzw) -> np.ndarray:
    q = np.asarray(quat_xyzw, dtype=float)
    if q.shape[-1:] != (4,):
        raise InputError(f"quat_xyzw: expected shape (..., 4), got {q.shape}")
    norm = np.linalg.norm(q, axis=-1)
    if not np.all(np.isfinite(q)) or np.any(norm < 1e-12):
        raise InputError("quat_xyzw: quaternions must be finite and non-zero")
    return q


def se3_from_xyz_quat(xyz, quat_xyzw) -> np.ndarray:
    """Build (..., 4, 4) transforms from translations and x, y, z, w quaternions.

    Parameters
    ----------
    xyz : (..., 3) array_like
    quat_xyzw : (..., 4) array_like
        Normalised internally.

    Returns
    -------
    (..., 4, 4) float64 ndarray
    """
    from scipy.spatial.transform import Rotation

    xyz = np.asarray(xyz, dtype=float)
    q = _check_quat(quat_xyzw)
    if xyz.shape[-1:] != (3,):
        raise InputError(f"xyz: expected shape (..., 3), got {xyz.shape}")
    batch = np.broadcast_shapes(xyz.shape[:-1], q.shape[:-1])
    R = Rotation.from_quat(np.broadcast_to(q, (*batch, 4)).reshape(-1, 4)).as_matrix()
    T = np.zeros((*batch, 4, 4))
    T[..., :3, :3] = R.reshape((*batch, 3, 3))
    T[..., :3, 3] = np.broadcast_to(xyz, (*batch, 3))
    T[..., 3, 3] = 1.0
    return T


def se3_to_xyz_quat(T) -> tuple[np.ndarray, np.ndarray]:
    """Split (..., 4, 4) transforms into ``xyz (..., 3)`` and ``quat_xyzw (..., 4)``.

    The quaternion's sign is chosen with w >= 0 so that the result is unique.
    """
    from scipy.spatial.transform import Rotation

    T = np.asarray(T, dtype=float)
    if T.shape[-2:] != (4, 4):
        raise InputError(f"T: expected (..., 4, 4) matrices, got {T.shape}")
    batch = T.shape[:-2]
    q = Rotation.from_matrix(T[..., :3, :3].reshape(-1, 3, 3)).as_quat().reshape((*batch, 4))
    q = np.where(q[..., 3:4] < 0.0, -q, q)
    return T[..., :3, 3].copy(), q


def quat_from_rpy(roll_rad, pitch_rad, yaw_rad) -> np.ndarray:
    """x, y, z, w quaternions from roll, pitch, yaw (intrinsic z-y'-x'', as ROS)."""
    from scipy.spatial.transform import Rotation

    rpy = np.stack(
        np.broadcast_arrays(*(np.asarray(v, float) for v in (roll_rad, pitch_rad, yaw_rad))), -1
    )
    batch = rpy.shape[:-1]
    # scipy's extrinsic "xyz" equals the intrinsic "ZYX" yaw-pitch-roll of REP-103.
    q = Rotation.from_euler("xyz", rpy.reshape(-1, 3)).as_quat().reshape((*batch, 4))
    return q


def rpy_from_quat(quat_xyzw) -> np.ndarray:
    """Roll, pitch, yaw (..., 3) of x, y, z, w quaternions; yaw wrapped to [-pi, pi)."""
    from scipy.spatial.transform import Rotation

    q = _check_quat(quat_xyzw)
    batch = q.shape[:-1]
    rpy = Rotation.from_quat(q.reshape(-1, 4)).as_euler("xyz").reshape((*batch, 3))
    return np.asarray(wrap_angle(rpy))


def yaw_from_quat(quat_xyzw):
    """Yaw (heading about world z) of x, y, z, w quaternions, shape (...)."""
    q = _check_quat(quat_xyzw)
    x, y, z, w = np.moveaxis(q / np.linalg.norm(q, axis=-1, keepdims=True), -1, 0)
    return wrap_angle(np.arctan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z)))


def rpy_from_matrix(T) -> np.ndarray:
    """Roll, pitch, yaw (..., 3) of (..., 3, 3) rotations or (..., 4, 4) transforms."""
    from scipy.spatial.transform import Rotation

    T = np.asarray(T, dtype=float)
    if T.shape[-2:] not in ((3, 3), (4, 4)):
        raise InputError(f"T: expected (..., 3, 3) or (..., 4, 4), got {T.shape}")
    R = T[..., :3, :3]
    batch = R.shape[:-2]
    rpy = Rotation.from_matrix(R.reshape(-1, 3, 3)).as_euler("xyz").reshape((*batch, 3))
    return np.asarray(wrap_angle(rpy))


def se3_from_xyz_rpy(xyz, roll_rad, pitch_rad, yaw_rad) -> np.ndarray:
    """(..., 4, 4) transforms from translations and roll, pitch, yaw."""
    return se3_from_xyz_quat(xyz, quat_from_rpy(roll_rad, pitch_rad, yaw_rad))


def se3_from_se2(pose, z=0.0, roll_rad=0.0, pitch_rad=0.0) -> np.ndarray:
    """Lift SE(2) poses (..., 3) to (..., 4, 4) with the given height and attitude.

    This is how mapping lifts a planar :class:`~locmap.localization.PoseEstimate`:
    roll and pitch from the IMU, z from odometry integrated along the attitude.
    """
    pose = _as_se2(pose, "pose")
    z, roll_rad, pitch_rad = (np.asarray(v, float) for v in (z, roll_rad, pitch_rad))
    xyz = np.stack(np.broadcast_arrays(pose[..., 0], pose[..., 1], z), axis=-1)
    return se3_from_xyz_rpy(xyz, roll_rad, pitch_rad, pose[..., 2])


def se3_inverse(T) -> np.ndarray:
    """Inverse of rigid (..., 4, 4) transforms without a general matrix inverse."""
    T = np.asarray(T, dtype=float)
    if T.shape[-2:] != (4, 4):
        raise InputError(f"T: expected (..., 4, 4) matrices, got {T.shape}")
    R_t = np.swapaxes(T[..., :3, :3], -1, -2)
    out = np.zeros_like(T)
    out[..., :3, :3] = R_t
    out[..., :3, 3] = -np.einsum("...ij,...j->...i", R_t, T[..., :3, 3])
    out[..., 3, 3] = 1.0
    return out


def apply_transform(T, points) -> np.ndarray:
    """Apply a (4, 4) transform to points (N, 3) (or a (3, 3) SE(2) matrix to (N, 2)).

    Parameters
    ----------
    T : (4, 4) or (3, 3) array_like
    points : (N, 3) or (N, 2) array_like

    Returns
    -------
    (N, 3) or (N, 2) float64 ndarray
    """
    T = np.asarray(T, dtype=float)
    pts = np.asarray(points, dtype=float)
    d = T.shape[0] - 1
    if T.shape not in ((4, 4), (3, 3)) or pts.ndim != 2 or pts.shape[1] != d:
        raise InputError(f"apply_transform: T {T.shape} does not fit points {pts.shape}")
    return pts @ T[:d, :d].T + T[:d, d]
