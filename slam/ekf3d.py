"""The 3-D (height-observing) mode of EKF-SLAM: process noise, step checks, association.

State layout in 3-D mode: ``[x, y, z, yaw, l1x, l1y, l1z, ..., lKx, lKy, lKz]``; the models
are :mod:`slam.models3d`. This module holds what the planar helpers of :mod:`slam.models` and
:mod:`slam.association` do for the planar layout:

* :func:`height_process_var`: the height's process variance over one step,
  ``(z_std_per_m d)^2 + imu_rp_rad^2 d^2`` with ``d`` the horizontal distance driven (the
  first term covers what the odometry-along-attitude model misses, the second the IMU's
  attitude noise, taken at its long-run rate: consecutive steps share a reading).
* :func:`step_elevations`: the validated elevations of a step, filtered like
  :func:`slam.models.check_step` filters ranges.
* Data association on the full 3-D innovation (range, bearing, elevation): the elevation
  separates landmarks that stand at one place at different heights. The gates the filter
  takes are chi-square quantiles for 2 dof (the planar defaults); :func:`gate_3dof` turns each
  into the quantile of the same probability for 3 dof, so ``gate`` and ``new_threshold`` keep
  their meaning in both modes.
"""

from __future__ import annotations

import numpy as np

from locmap.errors import InputError
from locmap.geometry import wrap_angle
from locmap.localization import LogStep
from locmap.sensorlog import SensorNoise
from slam.association import gaussian_joint_nis, symmetric_from_lower
from slam.models3d import inverse_observation3, observation_model3

__all__ = [
    "distinct_new3",
    "gate_3dof",
    "height_process_var",
    "innovations3",
    "joint_nis3",
    "step_elevations",
]


def gate_3dof(value_2dof: float) -> float:
    """The 3-dof chi-square quantile of the probability that ``value_2dof`` has at 2 dof."""
    from scipy.stats import chi2

    return float(chi2.isf(chi2.sf(value_2dof, 2), 3))


def height_process_var(u, noise: SensorNoise, z_std_per_m: float) -> float:
    """Process variance (m^2) of the height over a step of odometry ``u = (dx, dy, dyaw)``."""
    d2 = float(u[0]) ** 2 + float(u[1]) ** 2
    return (z_std_per_m**2 + noise.imu_rp_rad**2) * d2


def step_elevations(step: LogStep, who: str) -> np.ndarray:
    """The elevations ``(K',)`` of a step's observations with range > 0.

    The rows match those :func:`slam.models.check_step` keeps (it drops range-0 rows);
    call it after ``check_step`` has validated the ranges.

    Raises
    ------
    InputError
        Elevations missing, of the wrong length or not finite; the message names the step.
    """
    elev = step.landmark_elevation_rad
    rng = np.asarray(step.landmark_range_m, dtype=float).reshape(-1)
    if elev is None:
        raise InputError(
            f"{who}: step {step.index}: landmark_elevation_rad is None but the filter is in "
            "3-D mode (the log's earlier steps carried elevations)"
        )
    elev = np.asarray(elev, dtype=float).reshape(-1)
    if elev.shape != rng.shape:
        raise InputError(
            f"{who}: step {step.index}: landmark_elevation_rad has {elev.size} values for "
            f"{rng.size} observations"
        )
    bad = ~np.isfinite(elev)
    if bad.any():
        k = int(np.flatnonzero(bad)[0])
        raise InputError(
            f"{who}: step {step.index}: landmark_elevation_rad[{k}] = {elev[k]}: elevations "
            "must be finite"
        )
    keep = rng > 0
    return elev if keep.all() else elev[keep]


def _landmark_blocks(P, k: int) -> np.ndarray:
    """The landmarks' own (K, 3, 3) covariance blocks of a 3-D state covariance.

    Only the lower triangle of ``P`` is read.
    """
    a = 4 + 3 * np.arange(k)
    r = np.arange(3)
    rows = np.maximum(r[:, None], r[None, :])
    cols = np.minimum(r[:, None], r[None, :])
    return P[a[:, None, None] + rows[None], a[:, None, None] + cols[None]]


def innovations3(mean, cov, z, R):
    """Innovations and covariances of every observation-landmark pair of a 3-D state; O(K).

    Parameters
    ----------
    mean : (4 + 3K,) array_like
    cov : (4 + 3K, 4 + 3K) array_like
        Symmetric; only its lower triangle is read, and of it only the pose block, the
        pose-landmark blocks and the landmarks' own blocks.
    z : (m, 3) array_like
        ``range, bearing, elevation``.
    R : (3, 3) array_like

    Returns
    -------
    nu : (m, K, 3) ndarray
        ``z_i - h(x, l_j)``, bearing wrapped.
    S : (K, 3, 3) ndarray
    d2 : (m, K) ndarray
        Squared Mahalanobis distances (3 dof).
    """
    x = np.asarray(mean, dtype=float)
    P = np.asarray(cov)
    z = np.asarray(z, dtype=float).reshape(-1, 3)
    k = (x.size - 4) // 3
    zhat, Hx, Hl = observation_model3(x[:4], x[4:].reshape(k, 3))
    Prl = P[4:, :4].T.reshape(4, k, 3).transpose(1, 0, 2)  # (K, 4, 3)
    HlT = np.swapaxes(Hl, -1, -2)
    cross = Hx @ Prl @ HlT
    Prr = symmetric_from_lower(P[:4, :4])
    S = (
        Hx @ Prr @ np.swapaxes(Hx, -1, -2)
        + cross
        + np.swapaxes(cross, -1, -2)
        + Hl @ _landmark_blocks(P, k) @ HlT
        + R
    )
    S = 0.5 * (S + np.swapaxes(S, -1, -2))
    nu = z[:, None, :] - zhat[None, :, :]
    nu[..., 1] = wrap_angle(nu[..., 1])
    d2 = np.einsum("mki,kij,mkj->mk", nu, np.linalg.inv(S), nu)
    return nu, S, d2


def joint_nis3(mean, cov, R, nu):
    """The ``joint_nis`` callback of :func:`slam.association.jcbb` for a 3-D state.

    :func:`slam.association.gaussian_joint_nis` with the 3-D observation model, a pose
    ``x, y, z, yaw`` and landmarks ``x, y, z``.

    Parameters
    ----------
    mean, cov, R
        As for :func:`innovations3`.
    nu : (m, K, 3) ndarray
        Its innovations.
    """
    return gaussian_joint_nis(mean, cov, R, nu, model=observation_model3, pose_dim=4, lm_dim=3)


def distinct_new3(pose, z, R, threshold: float) -> np.ndarray:
    """Rows of the new-landmark observations ``z (q, 3)`` of one step that are distinct.

    As :func:`slam.association.distinct_new`, in 3-D: the later of two observations whose
    initial positions are within ``threshold`` (squared Mahalanobis, 3 dof, under their
    measurement-noise covariances) is dropped.

    Returns
    -------
    (q',) int64
    """
    z = np.asarray(z, dtype=float).reshape(-1, 3)
    lm, _, Gz = inverse_observation3(pose, z)
    C = Gz @ R @ np.swapaxes(Gz, -1, -2)
    keep: list[int] = []
    for b in range(z.shape[0]):
        close = False
        for a in keep:
            d = lm[b] - lm[a]
            if float(d @ np.linalg.solve(C[a] + C[b], d)) <= threshold:
                close = True
                break
        if not close:
            keep.append(b)
    return np.array(keep, dtype=np.int64)
