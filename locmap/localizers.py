"""The core localizers: ground truth, dead reckoning and perturbed truth (dial-a-error).

They register themselves under ``ground-truth``, ``dead-reckoning`` and
``perturbed-truth`` when this module is imported (the registry imports it on first use).
"""

from __future__ import annotations

import numpy as np

from locmap.errors import ConfigError
from locmap.geometry import se2_compose, se2_compose_jacobians, se2_relative, se3_from_xyz_quat
from locmap.localization import LogStep, PoseEstimate, register
from locmap.sensorlog import SensorNoise, as_noise

__all__ = ["DeadReckoning", "GroundTruth", "PerturbedTruth"]


def _nonneg(name: str, value) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ConfigError(f"{name}: expected a number, got {value!r}") from None
    if not np.isfinite(v) or v < 0:
        raise ConfigError(f"{name}: must be finite and >= 0, got {value!r}")
    return v


def _propagate(pose: np.ndarray, P: np.ndarray, u: np.ndarray, Q: np.ndarray):
    J_x, J_u = se2_compose_jacobians(pose, u)
    P = J_x @ P @ J_x.T + J_u @ Q @ J_u.T
    return se2_compose(pose, u), 0.5 * (P + P.T)


class GroundTruth:
    """The true pose of every step, with zero covariance (the reference every study has)."""

    name = "ground-truth"
    uses_truth = True

    def reset(self, initial: PoseEstimate, *, seed: int | None = None) -> None:
        """Nothing to reset: every step is the truth."""

    def step(self, step: LogStep) -> PoseEstimate:
        """The step's true pose, with zero covariance."""
        T = se3_from_xyz_quat(step.truth_xyz, step.truth_quat_xyzw)
        return PoseEstimate.from_se2(step.truth_se2, np.zeros((3, 3)), T_world_base=T)

    def finalize(self):
        """None: the per-step poses stand."""
        return None


class DeadReckoning:
    """Integrates wheel odometry from the start pose; the covariance grows with the noise model.

    Parameters
    ----------
    noise : SensorNoise or dict, optional
        Odometry noise model used to grow the covariance; the log's own when built through
        ``make_localizer(name, log=log)``.
    """

    name = "dead-reckoning"
    uses_truth = False

    def __init__(self, noise: SensorNoise | dict | None = None) -> None:
        self.noise = as_noise(noise)
        self._pose = np.zeros(3)
        self._P = np.zeros((3, 3))

    def reset(self, initial: PoseEstimate, *, seed: int | None = None) -> None:
        """Start at ``initial`` with its covariance (the seed is unused: nothing is random)."""
        self._pose = initial.se2
        self._P = initial.cov.copy()

    def step(self, step: LogStep) -> PoseEstimate:
        """Compose the step's odometry onto the pose and grow the covariance."""
        u = step.odom
        if step.index > 0:
            self._pose, self._P = _propagate(self._pose, self._P, u, self.noise.odom_cov(u))
        return PoseEstimate.from_se2(self._pose, self._P)

    def finalize(self):
        """None: the per-step poses stand."""
        return None


class PerturbedTruth:
    """The true pose plus a controlled error: the dial with which a study sweeps localization error.

    The error is a random walk, as odometry drift: the true motion of each step is
    corrupted with zero-mean Gaussian noise whose standard deviation grows with the distance
    travelled and the angle turned in that step, and integrated from the start pose.
    White noise (not integrated) is added on top. Height, roll and pitch stay true, so that
    with every parameter at zero this is exactly ground truth.

    Parameters
    ----------
    drift_xy_per_m : float
        Std of the position error added per metre travelled (m/m).
    drift_yaw_per_m : float
        Std of the heading error added per metre travelled (rad/m).
    drift_yaw_per_rad : float
        Std of the heading error added per radian turned (rad/rad).
    white_xy_m : float
        Std of white position noise (m).
    white_yaw_rad : float
        Std of white heading noise (rad).
    """

    name = "perturbed-truth"
    uses_truth = True

    def __init__(
        self,
        drift_xy_per_m: float = 0.02,
        drift_yaw_per_m: float = 0.002,
        drift_yaw_per_rad: float = 0.01,
        white_xy_m: float = 0.0,
        white_yaw_rad: float = 0.0,
    ) -> None:
        self.drift_xy_per_m = _nonneg("drift_xy_per_m", drift_xy_per_m)
        self.drift_yaw_per_m = _nonneg("drift_yaw_per_m", drift_yaw_per_m)
        self.drift_yaw_per_rad = _nonneg("drift_yaw_per_rad", drift_yaw_per_rad)
        self.white_xy_m = _nonneg("white_xy_m", white_xy_m)
        self.white_yaw_rad = _nonneg("white_yaw_rad", white_yaw_rad)
        self._rng = np.random.default_rng(0)
        self._est = np.zeros(3)
        self._prev_truth: np.ndarray | None = None
        self._P = np.zeros((3, 3))

    def reset(self, initial: PoseEstimate, *, seed: int | None = None) -> None:
        """Start at ``initial``; ``seed`` seeds the error's random stream."""
        self._rng = np.random.default_rng(seed)
        self._est = initial.se2
        self._P = initial.cov.copy()
        self._prev_truth = None

    def step(self, step: LogStep) -> PoseEstimate:
        """The true pose with the drift integrated so far and white noise added."""
        truth = step.truth_se2
        if self._prev_truth is not None:
            u = se2_relative(self._prev_truth, truth)
            d = float(np.hypot(u[0], u[1]))
            std = np.array(
                [
                    self.drift_xy_per_m * d,
                    self.drift_xy_per_m * d,
                    self.drift_yaw_per_m * d + self.drift_yaw_per_rad * abs(float(u[2])),
                ]
            )
            noisy_u = u + std * self._rng.standard_normal(3)
            self._est, self._P = _propagate(self._est, self._P, noisy_u, np.diag(std**2))
        self._prev_truth = truth
        white = np.array([self.white_xy_m, self.white_xy_m, self.white_yaw_rad])
        pose = self._est + white * self._rng.standard_normal(3)
        P = self._P + np.diag(white**2)
        T = se3_from_xyz_quat(step.truth_xyz, step.truth_quat_xyzw)
        T_pert = _replace_planar(T, pose)
        return PoseEstimate.from_se2(pose, P, T_world_base=T_pert)

    def finalize(self):
        """None: the per-step poses stand."""
        return None

    def get_params(self) -> dict:
        """The error parameters, by name (as the constructor takes them)."""
        return {
            k: getattr(self, k)
            for k in (
                "drift_xy_per_m",
                "drift_yaw_per_m",
                "drift_yaw_per_rad",
                "white_xy_m",
                "white_yaw_rad",
            )
        }


def _replace_planar(T_world_base: np.ndarray, pose: np.ndarray) -> np.ndarray:
    """``T_world_base`` with its x, y and yaw replaced by ``pose``; z, roll and pitch kept.

    With R = Rz(yaw) Ry(pitch) Rx(roll), pre-multiplying by Rz(d) changes the yaw alone.
    """
    R = T_world_base[:3, :3]
    d = pose[2] - np.arctan2(R[1, 0], R[0, 0])
    c, s = np.cos(d), np.sin(d)
    out = T_world_base.copy()
    out[:3, :3] = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]) @ R
    out[0, 3], out[1, 3] = pose[0], pose[1]
    return out


register(GroundTruth.name, GroundTruth)
register(DeadReckoning.name, DeadReckoning)
register(PerturbedTruth.name, PerturbedTruth)
