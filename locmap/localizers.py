"""The core localizers: ground truth, dead reckoning and perturbed truth (dial-a-error).

They register themselves under ``ground-truth``, ``dead-reckoning`` and
``perturbed-truth`` when this module is imported (the registry imports it on first use).

Every built-in factory carries ``check_params(**params)``: it checks a parameter set
without building anything (a study calls it before any work) and raises a one-line
:class:`~locmap.errors.ConfigError` naming the parameter; the factory calls the same check.
:func:`bind_params`, :func:`check_number`, :func:`check_count`, :func:`check_flag` and
:func:`check_noise` are the pieces such a check is made of (the SLAM factories use them too).
"""

from __future__ import annotations

import inspect
import math
import numbers
from collections.abc import Callable, Mapping

import numpy as np

from locmap.errors import ConfigError, LocmapError
from locmap.geometry import se2_compose, se2_compose_jacobians, se2_relative, se3_from_xyz_quat
from locmap.localization import LogStep, PoseEstimate, register
from locmap.sensorlog import SensorNoise, as_noise

__all__ = [
    "DeadReckoning",
    "GroundTruth",
    "PerturbedTruth",
    "bind_params",
    "check_count",
    "check_flag",
    "check_noise",
    "check_number",
]


# ---------------------------------------------------------------------- parameter checks


def bind_params(factory: Callable, params: Mapping, *, name: str | None = None) -> dict:
    """``params`` bound to ``factory``'s signature, with its defaults filled in.

    Parameters
    ----------
    factory : callable
        A localizer factory (a class: its ``__init__`` without ``self``).
    params : mapping
        The parameters given.
    name : str, optional
        The localizer's name for the message (default: ``factory.name``).

    Raises
    ------
    ConfigError
        A parameter the factory does not take (the message lists those it takes).
    """
    label = name or getattr(factory, "name", None) or getattr(factory, "__name__", "localizer")
    sig = inspect.signature(factory)
    try:
        bound = sig.bind(**params)
    except TypeError as exc:
        unknown = sorted(str(k) for k in params if k not in sig.parameters)
        takes = ", ".join(sig.parameters) or "no parameters"
        if unknown:
            what = "parameter" if len(unknown) == 1 else "parameters"
            raise ConfigError(
                f"{label}: unknown {what} {', '.join(map(repr, unknown))} (it takes {takes})"
            ) from None
        raise ConfigError(f"{label}: {exc}") from None
    bound.apply_defaults()
    return dict(bound.arguments)


def _is_number(value) -> bool:
    return isinstance(value, numbers.Real) and not isinstance(value, bool | np.bool_)


def check_number(
    name: str,
    value,
    *,
    low: float | None = None,
    high: float | None = None,
    low_open: bool = False,
    high_open: bool = False,
) -> float:
    """``value`` as a finite float in the given range, or a ConfigError naming ``name``.

    Booleans, strings, NaN and infinities are refused. ``low`` / ``high`` bound the range
    (closed unless ``low_open`` / ``high_open``).
    """
    if low is not None and high is not None:
        what = f"a number in {'(' if low_open else '['}{low:g}, {high:g}{')' if high_open else ']'}"
    elif low is not None:
        what = f"a finite number {'>' if low_open else '>='} {low:g}"
    elif high is not None:
        what = f"a finite number {'<' if high_open else '<='} {high:g}"
    else:
        what = "a finite number"
    if not _is_number(value) or not math.isfinite(float(value)):
        raise ConfigError(f"{name}: expected {what}, got {value!r}")
    v = float(value)
    too_low = low is not None and (v <= low if low_open else v < low)
    too_high = high is not None and (v >= high if high_open else v > high)
    if too_low or too_high:
        raise ConfigError(f"{name}: expected {what}, got {value!r}")
    return v


def check_count(name: str, value, *, low: int = 1, high: int | None = None) -> int:
    """``value`` as an int in [low, high] (no bools, no floats), or a ConfigError."""
    what = f"an integer >= {low}" if high is None else f"an integer in [{low}, {high}]"
    if not isinstance(value, numbers.Integral) or isinstance(value, bool | np.bool_):
        raise ConfigError(f"{name}: expected {what}, got {value!r}")
    if value < low or (high is not None and value > high):
        raise ConfigError(f"{name}: expected {what}, got {int(value)}")
    return int(value)


def check_flag(name: str, value, *, allow_none: bool = False) -> bool | None:
    """``value`` if it is True or False (or None with ``allow_none``), else a ConfigError."""
    if isinstance(value, bool) or (allow_none and value is None):
        return value
    what = "true, false or none" if allow_none else "true or false"
    raise ConfigError(f"{name}: expected {what}, got {value!r}")


def check_noise(noise, *, name: str = "noise") -> SensorNoise:
    """The :class:`SensorNoise` of a ``noise`` parameter: None, a SensorNoise or a table.

    A table may hold only SensorNoise's fields, each a finite number >= 0
    (``odom_lateral_per_m`` may also be None).

    Raises
    ------
    ConfigError
        Another type, an unknown field or a bad value (named as ``noise.FIELD``).
    """
    import dataclasses

    if noise is None or isinstance(noise, SensorNoise):
        return as_noise(noise)
    if not isinstance(noise, Mapping):
        raise ConfigError(
            f"{name}: expected a table of SensorNoise fields (or none), got {noise!r}"
        )
    fields = [f.name for f in dataclasses.fields(SensorNoise)]
    unknown = sorted(str(k) for k in noise if k not in fields)
    if unknown:
        raise ConfigError(
            f"{name}: unknown field(s) {', '.join(map(repr, unknown))} "
            f"(SensorNoise has {', '.join(fields)})"
        )
    values = {}
    for key, value in noise.items():
        if key == "odom_lateral_per_m" and value is None:
            values[key] = None
            continue
        values[key] = check_number(f"{name}.{key}", value, low=0.0)
    try:
        return SensorNoise(**values)
    except (LocmapError, TypeError, ValueError) as exc:  # a rule of SensorNoise's own
        raise ConfigError(f"{name}: {exc}") from None


def _propagate(pose: np.ndarray, P: np.ndarray, u: np.ndarray, Q: np.ndarray):
    J_x, J_u = se2_compose_jacobians(pose, u)
    P = J_x @ P @ J_x.T + J_u @ Q @ J_u.T
    return se2_compose(pose, u), 0.5 * (P + P.T)


class GroundTruth:
    """The true pose of every step, with zero covariance (the reference every study has)."""

    name = "ground-truth"
    uses_truth = True

    @classmethod
    def check_params(cls, **params) -> None:
        """Ground truth takes no parameters: any one given is refused (ConfigError)."""
        bind_params(cls, params)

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

    @classmethod
    def check_params(cls, **params) -> None:
        """Check the parameters without building anything (ConfigError naming the bad one)."""
        check_noise(bind_params(cls, params)["noise"])

    def __init__(self, noise: SensorNoise | dict | None = None) -> None:
        self.noise = check_noise(noise)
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

    @classmethod
    def check_params(cls, **params) -> None:
        """Check the parameters without building anything (ConfigError naming the bad one).

        Every drift and white-noise standard deviation must be a finite number >= 0.
        """
        for key, value in bind_params(cls, params).items():
            check_number(key, value, low=0.0)

    def __init__(
        self,
        drift_xy_per_m: float = 0.02,
        drift_yaw_per_m: float = 0.002,
        drift_yaw_per_rad: float = 0.01,
        white_xy_m: float = 0.0,
        white_yaw_rad: float = 0.0,
    ) -> None:
        self.drift_xy_per_m = check_number("drift_xy_per_m", drift_xy_per_m, low=0.0)
        self.drift_yaw_per_m = check_number("drift_yaw_per_m", drift_yaw_per_m, low=0.0)
        self.drift_yaw_per_rad = check_number("drift_yaw_per_rad", drift_yaw_per_rad, low=0.0)
        self.white_xy_m = check_number("white_xy_m", white_xy_m, low=0.0)
        self.white_yaw_rad = check_number("white_yaw_rad", white_yaw_rad, low=0.0)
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
