"""The two state geometries of FastSLAM: planar (``x, y, yaw``) and with height (``x, y, z, yaw``).

:class:`~slam.fastslam.FastSLAM1` and :class:`~slam.fastslam.FastSLAM2` run the same particle
machinery on either; a *mode* object holds what differs: the state and measurement sizes,
the models and their Jacobians, the measurement noise, the motion prediction and its
process noise, and the association gates in the measurement's degrees of freedom.

* :class:`PlanarMode`: poses ``(M, 3)``, landmarks ``x, y`` with 2x2 EKFs, range-bearing
  observations (:mod:`slam.models`). Format-1 logs and the planar benchmark scenarios.
* :class:`HeightMode`: poses ``(M, 4)`` = ``x, y, z, yaw``, landmarks ``x, y, z`` with 3x3
  EKFs, range-bearing-elevation observations in the levelled base frame
  (:mod:`slam.models3d`). Roll and pitch are the IMU's, known inputs (the mean of the two
  readings that bracket the step, as :mod:`mapping.poses` integrates the height); the height
  follows the odometry along that attitude with the height process variance of EKF-SLAM
  (:func:`slam.ekf3d.height_process_var`: ``(z_std_per_m^2 + imu_rp_rad^2) d^2`` over a step
  of horizontal length ``d``), added to the odometry's own contribution ``G Q G^T``.

The gates the user gives are chi-square quantiles for 2 dof (``slam.association``); the
3-D mode keeps their probabilities and takes the 3-dof quantiles
(:func:`slam.ekf3d.gate_3dof`), as EKF-SLAM does.
"""

from __future__ import annotations

import numpy as np

from locmap.errors import ConfigError
from locmap.geometry import wrap_angle
from locmap.sensorlog import SensorNoise
from slam._particles import LOG_2PI, inv2, inv3, mahalanobis3, sym
from slam.association import mahalanobis_sq
from slam.ekf3d import gate_3dof, height_process_var
from slam.models import inverse_observation, measurement_cov, motion_model, observation_model
from slam.models3d import (
    inverse_observation3,
    measurement_cov3,
    motion_model3,
    observation_model3,
)

__all__ = ["HeightMode", "PlanarMode", "weighted_pose_stats"]


class PlanarMode:
    """Planar FastSLAM: pose ``x, y, yaw``, landmark ``x, y``, observation ``range, bearing``.

    Parameters
    ----------
    noise : SensorNoise
    gate, new_threshold : float
        Chi-square thresholds for 2 dof, used as they are.
    """

    dim_x = 3
    dim_z = 2
    yaw = 2  # index of yaw in the pose
    observe = staticmethod(observation_model)
    place = staticmethod(inverse_observation)
    inv = staticmethod(inv2)
    maha = staticmethod(mahalanobis_sq)

    def __init__(self, noise: SensorNoise, gate: float, new_threshold: float) -> None:
        self.noise = noise
        self.R = measurement_cov(noise)
        self.gate = gate
        self.new_threshold = new_threshold
        self.log_norm = LOG_2PI  # (dim_z / 2) log(2 pi)
        # likelihood of "this is a new landmark": the density at the new-landmark threshold of
        # an innovation whose covariance is that of a freshly initialised landmark (2 R)
        self.log_p_new = float(
            -0.5 * new_threshold - LOG_2PI - 0.5 * np.log(np.linalg.det(2.0 * self.R))
        )

    def predict(self, poses: np.ndarray, u: np.ndarray, roll_pitch):
        """Motion prediction ``(M, 3)`` of the poses by ``u (3,)`` and its process covariance."""
        mu_x, _, G = motion_model(poses, u)
        return mu_x, G @ self.noise.odom_cov(u) @ np.swapaxes(G, -1, -2)

    def sample(self, poses: np.ndarray, u: np.ndarray, roll_pitch, rng) -> np.ndarray:
        """Poses ``(M, 3)`` moved by ``u`` with noise drawn from the odometry model."""
        std = self.noise.odom_std(u)
        noisy = u + std * rng.standard_normal((poses.shape[0], 3))
        return motion_model(poses, noisy)[0]


class HeightMode(PlanarMode):
    """FastSLAM with height: pose ``x, y, z, yaw``, landmark ``x, y, z``, and elevation.

    Parameters
    ----------
    noise : SensorNoise
        ``landmark_elevation_rad`` must be > 0.
    gate, new_threshold : float
        Chi-square thresholds for 2 dof; converted to 3 dof at the same probability.
    z_std_per_m : float
        Height process noise per metre driven (m / m).
    """

    dim_x = 4
    dim_z = 3
    yaw = 3
    observe = staticmethod(observation_model3)
    place = staticmethod(inverse_observation3)
    inv = staticmethod(inv3)
    maha = staticmethod(mahalanobis3)

    def __init__(
        self, noise: SensorNoise, gate: float, new_threshold: float, z_std_per_m: float
    ) -> None:
        if noise.landmark_elevation_rad <= 0:
            raise ConfigError(
                "noise: landmark_elevation_rad must be > 0 for 3-D SLAM "
                f"(got {noise.landmark_elevation_rad})"
            )
        measurement_cov(noise)  # checks the range and bearing noise
        self.noise = noise
        self.R = measurement_cov3(noise)
        self.gate = gate_3dof(gate)
        self.new_threshold = gate_3dof(new_threshold)
        self.z_std_per_m = z_std_per_m
        self.log_norm = 1.5 * LOG_2PI
        self.log_p_new = float(
            -0.5 * self.new_threshold - self.log_norm - 0.5 * np.log(np.linalg.det(2.0 * self.R))
        )

    def _z_var(self, u: np.ndarray) -> float:
        return height_process_var(u, self.noise, self.z_std_per_m)

    def predict(self, poses, u, roll_pitch):
        """Motion prediction ``(M, 4)`` along the IMU attitude and its process covariance."""
        mu_x, _, G = motion_model3(poses, u, roll_pitch)
        Sx = G @ self.noise.odom_cov(u) @ np.swapaxes(G, -1, -2)
        Sx[..., 2, 2] += self._z_var(u)
        return mu_x, Sx

    def sample(self, poses, u, roll_pitch, rng):
        """Poses ``(M, 4)`` moved by ``u`` with odometry and height noise."""
        eps = rng.standard_normal((poses.shape[0], 4))
        noisy = u + self.noise.odom_std(u) * eps[:, :3]
        new = motion_model3(poses, noisy, roll_pitch)[0]
        new[:, 2] += np.sqrt(self._z_var(u)) * eps[:, 3]
        return new

    @staticmethod
    def lift(poses: np.ndarray, z: float, z_var: float, rng) -> np.ndarray:
        """Planar particles ``(M, 3)`` with a height column drawn from ``N(z, z_var)``."""
        heights = z + np.sqrt(z_var) * rng.standard_normal(poses.shape[0])
        return np.column_stack([poses[:, :2], heights, poses[:, 2]])


def weighted_pose_stats(poses: np.ndarray, w: np.ndarray, yaw: int):
    """Weighted mean ``(D,)`` (circular in ``yaw``) and covariance ``(D, D)`` of ``poses (M, D)``.

    Weights ``w (M,)`` normalised; ``yaw`` is the index of the angle column.
    """
    mean = np.array([w @ poses[:, k] for k in range(poses.shape[1])])
    mean[yaw] = np.arctan2(w @ np.sin(poses[:, yaw]), w @ np.cos(poses[:, yaw]))
    d = poses - mean
    d[:, yaw] = wrap_angle(d[:, yaw])
    return mean, sym((d * w[:, None]).T @ d)
