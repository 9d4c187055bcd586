"""Planar motion and range-bearing observation models with Jacobians, shared by the SLAM filters.

State conventions: a robot pose is ``x, y, yaw`` (world frame, yaw wrapped to [-pi, pi)); a
landmark is a point ``x, y``. Odometry is the increment ``u = (dx, dy, dyaw)`` in the previous
base frame, so the motion model is the SE(2) composition ``x' = x o u`` (thesis Eq. 4.4). A
range-bearing observation of landmark ``l`` from pose ``x`` is
``z = (|l - p|, atan2(l_y - y, l_x - x) - yaw)`` (Eq. 4.5).

Every function broadcasts over leading dimensions, so the particle filters call the same code
on ``(M, 3)`` poses as the EKF on one ``(3,)`` pose.
"""

from __future__ import annotations

import math

import numpy as np

from locmap.errors import ConfigError, InputError
from locmap.geometry import wrap_angle
from locmap.localization import LogStep
from locmap.sensorlog import SensorNoise

__all__ = [
    "check_step",
    "inverse_observation",
    "measurement_cov",
    "motion_model",
    "observation_model",
]


def motion_model(pose, u):
    """Odometry motion model ``x' = x o u`` and its Jacobians.

    Parameters
    ----------
    pose : (..., 3) array_like
        ``x, y, yaw``.
    u : (..., 3) array_like
        Odometry increment ``dx, dy, dyaw`` in the frame of ``pose``.

    Returns
    -------
    new_pose : (..., 3) ndarray
        Yaw wrapped.
    F : (..., 3, 3) ndarray
        ``d new_pose / d pose``.
    G : (..., 3, 3) ndarray
        ``d new_pose / d u``; the process covariance in state space is ``G Q G^T``.
    """
    pose = np.asarray(pose, dtype=float)
    u = np.asarray(u, dtype=float)
    c, s = np.cos(pose[..., 2]), np.sin(pose[..., 2])
    dx, dy = u[..., 0], u[..., 1]
    new = np.stack(
        np.broadcast_arrays(
            pose[..., 0] + c * dx - s * dy,
            pose[..., 1] + s * dx + c * dy,
            wrap_angle(pose[..., 2] + u[..., 2]),
        ),
        axis=-1,
    )
    batch = new.shape[:-1]
    F = np.zeros((*batch, 3, 3))
    F[..., 0, 0] = 1.0
    F[..., 1, 1] = 1.0
    F[..., 2, 2] = 1.0
    F[..., 0, 2] = -s * dx - c * dy
    F[..., 1, 2] = c * dx - s * dy
    G = np.zeros((*batch, 3, 3))
    G[..., 0, 0] = c
    G[..., 0, 1] = -s
    G[..., 1, 0] = s
    G[..., 1, 1] = c
    G[..., 2, 2] = 1.0
    return new, F, G


def observation_model(pose, landmark):
    """Predicted range and bearing of ``landmark`` from ``pose``, with the Jacobians.

    Parameters
    ----------
    pose : (..., 3) array_like
    landmark : (..., 2) array_like
        Broadcast against ``pose``.

    Returns
    -------
    z : (..., 2) ndarray
        ``range, bearing`` (bearing in the base frame, wrapped).
    H_x : (..., 2, 3) ndarray
        ``dz / d pose``.
    H_l : (..., 2, 2) ndarray
        ``dz / d landmark``.
    """
    pose = np.asarray(pose, dtype=float)
    landmark = np.asarray(landmark, dtype=float)
    dx = landmark[..., 0] - pose[..., 0]
    dy = landmark[..., 1] - pose[..., 1]
    q = dx * dx + dy * dy
    r = np.sqrt(q)
    z = np.stack(np.broadcast_arrays(r, wrap_angle(np.arctan2(dy, dx) - pose[..., 2])), axis=-1)
    batch = z.shape[:-1]
    dx, dy, r, q = (np.broadcast_to(v, batch) for v in (dx, dy, r, q))
    H_l = np.empty((*batch, 2, 2))
    H_l[..., 0, 0] = dx / r
    H_l[..., 0, 1] = dy / r
    H_l[..., 1, 0] = -dy / q
    H_l[..., 1, 1] = dx / q
    H_x = np.zeros((*batch, 2, 3))
    H_x[..., :, :2] = -H_l
    H_x[..., 1, 2] = -1.0
    return z, H_x, H_l


def inverse_observation(pose, z):
    """Landmark position from a pose and a range-bearing observation, with the Jacobians.

    Parameters
    ----------
    pose : (..., 3) array_like
    z : (..., 2) array_like
        ``range, bearing``.

    Returns
    -------
    landmark : (..., 2) ndarray
    G_x : (..., 2, 3) ndarray
        ``d landmark / d pose``; the new landmark's cross-covariance with the state is
        ``G_x P[robot, :]``.
    G_z : (..., 2, 2) ndarray
        ``d landmark / d z``.
    """
    pose = np.asarray(pose, dtype=float)
    z = np.asarray(z, dtype=float)
    r = z[..., 0]
    th = pose[..., 2] + z[..., 1]
    c, s = np.cos(th), np.sin(th)
    lm = np.stack(np.broadcast_arrays(pose[..., 0] + r * c, pose[..., 1] + r * s), axis=-1)
    batch = lm.shape[:-1]
    r, c, s = (np.broadcast_to(v, batch) for v in (r, c, s))
    G_x = np.zeros((*batch, 2, 3))
    G_x[..., 0, 0] = 1.0
    G_x[..., 1, 1] = 1.0
    G_x[..., 0, 2] = -r * s
    G_x[..., 1, 2] = r * c
    G_z = np.empty((*batch, 2, 2))
    G_z[..., 0, 0] = c
    G_z[..., 0, 1] = -r * s
    G_z[..., 1, 0] = s
    G_z[..., 1, 1] = r * c
    return lm, G_x, G_z


def measurement_cov(noise: SensorNoise) -> np.ndarray:
    """Covariance (2, 2) of one ``range, bearing`` observation.

    Raises
    ------
    ConfigError
        If either standard deviation is zero: the filters divide by it.
    """
    if noise.landmark_range_m <= 0 or noise.landmark_bearing_rad <= 0:
        raise ConfigError(
            "noise: landmark_range_m and landmark_bearing_rad must be > 0 for SLAM "
            f"(got {noise.landmark_range_m}, {noise.landmark_bearing_rad})"
        )
    return np.diag([noise.landmark_range_m**2, noise.landmark_bearing_rad**2])


def check_step(step: LogStep, who: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Validated observations of one step: ``range (K,), bearing (K,), id (K,)``.

    Observations at range 0 carry no bearing and are dropped.

    Raises
    ------
    InputError
        Non-finite odometry, or a NaN / infinite / negative range or bearing; the message
        names the step and the observation.
    """
    odom = np.asarray(step.odom, dtype=float)
    rng = np.asarray(step.landmark_range_m, dtype=float).reshape(-1)
    brg = np.asarray(step.landmark_bearing_rad, dtype=float).reshape(-1)
    ids = np.asarray(step.landmark_id).reshape(-1).astype(np.int64)
    if _plainly_valid(odom, rng, brg, ids):
        return rng, wrap_angle(brg) if brg.size else brg, ids

    if odom.shape != (3,) or not np.all(np.isfinite(odom)):
        raise InputError(f"{who}: step {step.index}: odometry must be 3 finite numbers, got {odom}")
    if not rng.shape == brg.shape == ids.shape:
        raise InputError(
            f"{who}: step {step.index}: landmark_range_m, landmark_bearing_rad and landmark_id "
            f"differ in length ({rng.size}, {brg.size}, {ids.size})"
        )
    bad = ~np.isfinite(rng) | (rng < 0)
    if bad.any():
        k = int(np.flatnonzero(bad)[0])
        raise InputError(
            f"{who}: step {step.index}: landmark_range_m[{k}] = {rng[k]}: ranges must be "
            "finite and >= 0"
        )
    bad = ~np.isfinite(brg)
    if bad.any():
        k = int(np.flatnonzero(bad)[0])
        raise InputError(
            f"{who}: step {step.index}: landmark_bearing_rad[{k}] = {brg[k]}: bearings must "
            "be finite"
        )
    if np.any(ids < -1):
        k = int(np.flatnonzero(ids < -1)[0])
        raise InputError(
            f"{who}: step {step.index}: landmark_id[{k}] = {ids[k]}: ids are >= 0, or -1 "
            "for unknown"
        )
    keep = rng > 0
    if not keep.all():
        rng, brg, ids = rng[keep], brg[keep], ids[keep]
    return rng, wrap_angle(brg) if brg.size else brg, ids


def _plainly_valid(odom, rng, brg, ids) -> bool:
    """Whether a step is :func:`check_step`'s common case, tested on Python floats.

    Every number finite, every range > 0 (nothing to drop), every id >= -1. Each numpy
    reduction costs a few microseconds, and every SLAM filter checks every step; anything
    else takes the detailed checks, which name the offending value.
    """
    if odom.shape != (3,) or not rng.shape == brg.shape == ids.shape:
        return False
    r = rng.tolist()
    return (
        all(map(math.isfinite, odom.tolist()))
        and all(map(math.isfinite, brg.tolist()))
        and all(map(math.isfinite, r))
        and (not r or min(r) > 0)
        and (not r or min(ids.tolist()) >= -1)
    )
