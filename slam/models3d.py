"""Models of the 3-D (height-observing) SLAM localizers: state ``x, y, z, yaw``.

Roll and pitch are not estimated: they are the IMU's, taken as known inputs (their noise,
0.002 rad, is far below what the landmarks resolve). The landmark sensor reports in the
levelled base frame (:class:`~locmap.sensorlog.LandmarkObservations`): horizontal range,
heading-relative bearing and elevation above the horizontal, so

    r = hypot(dx, dy),  b = atan2(dy, dx) - yaw,  e = atan2(dz, r)

with ``d = landmark - position``. The planar part of the motion is the planar filters'
(:func:`slam.models.motion_model`); the height follows the odometry along the IMU attitude,
``dz = -sin(pitch) dx + cos(pitch) sin(roll) dy`` (as :mod:`mapping.poses` integrates it), with
a process noise per metre driven that covers what that model misses (the chassis attitude is
not the path's slope over bumps and in turns): the landmarks' elevations correct it.

Every function is vectorised over leading axes and returns its analytic Jacobians; the
tests check them against finite differences.
"""

from __future__ import annotations

import numpy as np

from locmap.geometry import wrap_angle

__all__ = [
    "DEFAULT_Z_STD_PER_M",
    "inverse_observation3",
    "measurement_cov3",
    "motion_model3",
    "observation_model3",
]

#: Default height process noise (m per metre driven) of the 3-D filters: the height the
#: odometry-along-attitude model misses, about 0.25 m RMS over 869 m of the lunar-small
#: coverage run with perfect inputs, is a random walk of well under 0.05 m per sqrt(m);
#: 0.02 m per metre keeps the filters consistent on the demo world's bumps.
DEFAULT_Z_STD_PER_M = 0.02


def observation_model3(pose, landmark):
    """Range, bearing and elevation of ``landmark`` from ``pose``, and the Jacobians.

    Parameters
    ----------
    pose : (..., 4) array_like
        ``x, y, z, yaw``.
    landmark : (..., 3) array_like
        ``x, y, z`` in the world frame.

    Returns
    -------
    z : (..., 3) ndarray
        ``range_m`` (horizontal), ``bearing_rad`` (wrapped), ``elevation_rad``.
    H_pose : (..., 3, 4) ndarray
        ``d z / d pose``.
    H_lm : (..., 3, 3) ndarray
        ``d z / d landmark``.
    """
    pose = np.asarray(pose, dtype=float)
    landmark = np.asarray(landmark, dtype=float)
    dx = landmark[..., 0] - pose[..., 0]
    dy = landmark[..., 1] - pose[..., 1]
    dz = landmark[..., 2] - pose[..., 2]
    q = np.maximum(dx * dx + dy * dy, 1e-18)
    r = np.sqrt(q)
    s = q + dz * dz
    z = np.stack(
        np.broadcast_arrays(r, wrap_angle(np.arctan2(dy, dx) - pose[..., 3]), np.arctan2(dz, r)),
        axis=-1,
    )
    batch = z.shape[:-1]
    H_lm = np.zeros((*batch, 3, 3))
    H_lm[..., 0, 0] = dx / r
    H_lm[..., 0, 1] = dy / r
    H_lm[..., 1, 0] = -dy / q
    H_lm[..., 1, 1] = dx / q
    H_lm[..., 2, 0] = -dz * dx / (s * r)
    H_lm[..., 2, 1] = -dz * dy / (s * r)
    H_lm[..., 2, 2] = r / s
    H_pose = np.zeros((*batch, 3, 4))
    H_pose[..., :, :3] = -H_lm
    H_pose[..., 1, 3] = -1.0
    return z, H_pose, H_lm


def inverse_observation3(pose, meas):
    """The landmark position that ``meas`` places from ``pose``, and the Jacobians.

    Parameters
    ----------
    pose : (..., 4) array_like
        ``x, y, z, yaw``.
    meas : (..., 3) array_like
        ``range_m`` (horizontal), ``bearing_rad``, ``elevation_rad``.

    Returns
    -------
    landmark : (..., 3) ndarray
    G_pose : (..., 3, 4) ndarray
        ``d landmark / d pose``.
    G_meas : (..., 3, 3) ndarray
        ``d landmark / d meas``.
    """
    pose = np.asarray(pose, dtype=float)
    meas = np.asarray(meas, dtype=float)
    r, b, e = meas[..., 0], meas[..., 1], meas[..., 2]
    a = pose[..., 3] + b
    c, s = np.cos(a), np.sin(a)
    t = np.tan(e)
    lm = np.stack(
        np.broadcast_arrays(pose[..., 0] + r * c, pose[..., 1] + r * s, pose[..., 2] + r * t),
        axis=-1,
    )
    batch = lm.shape[:-1]
    G_pose = np.zeros((*batch, 3, 4))
    G_pose[..., 0, 0] = 1.0
    G_pose[..., 1, 1] = 1.0
    G_pose[..., 2, 2] = 1.0
    G_pose[..., 0, 3] = -r * s
    G_pose[..., 1, 3] = r * c
    G_meas = np.zeros((*batch, 3, 3))
    G_meas[..., 0, 0] = c
    G_meas[..., 0, 1] = -r * s
    G_meas[..., 1, 0] = s
    G_meas[..., 1, 1] = r * c
    G_meas[..., 2, 0] = t
    G_meas[..., 2, 2] = r / np.cos(e) ** 2
    return lm, G_pose, G_meas


def motion_model3(pose, u, roll_pitch):
    """Odometry motion with the IMU's attitude: ``x, y, yaw`` planar, ``z`` along the slope.

    Parameters
    ----------
    pose : (..., 4) array_like
        ``x, y, z, yaw``.
    u : (..., 3) array_like
        Odometry increment ``dx, dy, dyaw`` in the frame of ``pose``.
    roll_pitch : (..., 2) array_like
        The IMU's roll and pitch over the step (e.g. the mean of its two readings).

    Returns
    -------
    new_pose : (..., 4) ndarray
        Yaw wrapped.
    F : (..., 4, 4) ndarray
        ``d new_pose / d pose``.
    G : (..., 4, 3) ndarray
        ``d new_pose / d u``.
    """
    pose = np.asarray(pose, dtype=float)
    u = np.asarray(u, dtype=float)
    rp = np.asarray(roll_pitch, dtype=float)
    c, s = np.cos(pose[..., 3]), np.sin(pose[..., 3])
    dx, dy = u[..., 0], u[..., 1]
    kx = -np.sin(rp[..., 1])
    ky = np.cos(rp[..., 1]) * np.sin(rp[..., 0])
    new = np.stack(
        np.broadcast_arrays(
            pose[..., 0] + c * dx - s * dy,
            pose[..., 1] + s * dx + c * dy,
            pose[..., 2] + kx * dx + ky * dy,
            wrap_angle(pose[..., 3] + u[..., 2]),
        ),
        axis=-1,
    )
    batch = new.shape[:-1]
    F = np.broadcast_to(np.eye(4), (*batch, 4, 4)).copy()
    F[..., 0, 3] = -s * dx - c * dy
    F[..., 1, 3] = c * dx - s * dy
    G = np.zeros((*batch, 4, 3))
    G[..., 0, 0] = c
    G[..., 0, 1] = -s
    G[..., 1, 0] = s
    G[..., 1, 1] = c
    G[..., 2, 0] = kx
    G[..., 2, 1] = ky
    G[..., 3, 2] = 1.0
    return new, F, G


def measurement_cov3(noise) -> np.ndarray:
    """Covariance (3, 3) of one ``range, bearing, elevation`` observation."""
    return np.diag(
        [noise.landmark_range_m**2, noise.landmark_bearing_rad**2, noise.landmark_elevation_rad**2]
    )
