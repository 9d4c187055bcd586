"""The poses of the depth frames: planar estimates lifted to SE(3), frames paired with poses.

:func:`lift_trajectory` gives a planar localizer's output heights and attitude,
:func:`frame_poses` picks each depth frame's pose, and :func:`auto_bounds` derives the map
area those cameras can see.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

from locmap.errors import InputError
from locmap.geometry import quat_from_rpy, se3_from_xyz_quat
from locmap.sensorlog import SensorLog
from locmap.trajectory import Trajectory

if TYPE_CHECKING:
    from mapping.build import MapConfig

__all__ = ["auto_bounds", "frame_poses", "lift_trajectory", "nearest_steps"]


def _is_planar(traj: Trajectory) -> bool:
    return bool(np.all(traj.xyz[:, 2] == 0.0))


def lift_trajectory(
    log: SensorLog,
    trajectory: Trajectory,
    covariances=None,
    *,
    mode: str = "auto",
    height_variances=None,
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
    height_variances : (N,) array_like, optional
        The localizer's own height variances (m^2; what :func:`run_localizer_full` returns
        for a localizer that estimates z). They become the ``z`` variance of a trajectory
        that is not lifted; a lifted one gets the lift's own. Without them an unlifted
        pose's height is taken as exact. Used only with ``covariances``.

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
    z_var = None
    if height_variances is not None:
        z_var = np.asarray(height_variances, dtype=np.float64)
        if z_var.shape != (n,) or not np.all(np.isfinite(z_var)) or np.any(z_var < 0):
            raise InputError(
                f"height_variances: expected finite, non-negative ({n},) for {n} poses, got "
                f"shape {z_var.shape}"
            )
    lift = mode == "always" or (mode == "auto" and _is_planar(trajectory))
    cov6 = None
    if covs is not None:
        cov6 = np.zeros((n, 6, 6))
        for a, i in enumerate((0, 1, 5)):
            for b, j in enumerate((0, 1, 5)):
                cov6[:, i, j] = covs[:, a, b]
    if not lift:
        if cov6 is not None and z_var is not None:
            cov6[:, 2, 2] = z_var
        return trajectory, cov6

    z, var_z = _integrate_height(log)
    # the log's height and attitude at each pose's time (poses need not be the log's steps)
    t = trajectory.t
    z_at = np.interp(t, log.t, z)
    step = nearest_steps(log, t)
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


def nearest_steps(log: SensorLog, t) -> np.ndarray:
    """The log step nearest in time to each of ``t (M,)`` (the later one on a tie)."""
    t = np.asarray(t, dtype=np.float64)
    step = np.clip(np.searchsorted(log.t, t), 0, log.n_steps - 1)
    prev = np.clip(step - 1, 0, log.n_steps - 1)
    nearer = np.abs(log.t[prev] - t) < np.abs(log.t[step] - t)
    return np.where(nearer, prev, step)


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
