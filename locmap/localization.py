"""The plug-in point: the Localizer protocol, its inputs and outputs, and its registry.

A localizer turns a :class:`~locmap.sensorlog.SensorLog`, one :class:`LogStep` at a time,
into :class:`PoseEstimate` objects: planar poses ``x, y, yaw`` with a 3x3 covariance.
:func:`run_localizer` drives one over a whole log and returns a
:class:`~locmap.trajectory.Trajectory` and the covariances.

Localizers are found by name in a registry. Packages register through the entry-point
group ``locmap.localizers`` in their ``pyproject.toml`` (``name = "module:factory"``), so a
third party adds one without touching this tree; entry points are loaded lazily, on the
first lookup that needs them.
"""

from __future__ import annotations

import inspect
import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np

from locmap.errors import ConfigError, InputError
from locmap.geometry import quat_from_rpy, se3_to_xyz_quat
from locmap.registry import Registry
from locmap.sensorlog import SensorLog
from locmap.trajectory import Trajectory

__all__ = [
    "ENTRY_POINT_GROUP",
    "LOCALIZERS",
    "Localizer",
    "LogStep",
    "PoseEstimate",
    "available_localizers",
    "check_localizer_params",
    "initial_estimate",
    "iter_steps",
    "localizer_algorithm_version",
    "localizer_family",
    "localizer_info",
    "make_localizer",
    "register",
    "run_localizer",
    "run_localizer_full",
    "unregister",
]

ENTRY_POINT_GROUP = "locmap.localizers"

#: Relative tolerance of the symmetry and positive semi-definiteness checks.
_COV_RTOL = 1e-9
_TWO_PI = 2.0 * math.pi


@dataclass(frozen=True, eq=False)
class LogStep:
    """What a localizer may see at one step.

    Attributes
    ----------
    index : int
        Step number in the log.
    t : float
        Time in seconds.
    odom : (3,) float64
        Odometry increment ``dx, dy, dyaw`` since the previous step, in the previous base
        frame (zero at step 0).
    imu : (3,) float64
        ``roll, pitch`` (rad) and ``yaw_rate`` (rad/s).
    landmark_range_m, landmark_bearing_rad : (K,) float64
        Observations at this step, bearing in the base frame.
    landmark_id : (K,) int64
        Identity, -1 when unknown.
    landmark_elevation_rad : (K,) float64 or None
        Elevation of each observation above the horizontal (format-2 logs); None in a
        planar log. Ranges are horizontal and bearings heading-relative in the levelled
        base frame (:class:`~locmap.sensorlog.LandmarkObservations`).
    rssi_dbm : (A,) float64 or None
        Signal strength of each anchor, NaN = not heard.
    truth_xyz : (3,) float64 or None
    truth_quat_xyzw : (4,) float64 or None
        The true pose, given only to localizers whose ``uses_truth`` is True.
    """

    index: int
    t: float
    odom: np.ndarray
    imu: np.ndarray
    landmark_range_m: np.ndarray
    landmark_bearing_rad: np.ndarray
    landmark_id: np.ndarray
    rssi_dbm: np.ndarray | None = None
    truth_xyz: np.ndarray | None = None
    truth_quat_xyzw: np.ndarray | None = None
    landmark_elevation_rad: np.ndarray | None = None

    @property
    def truth_se2(self) -> np.ndarray | None:
        """The true planar pose ``(3,)`` or None."""
        if self.truth_xyz is None or self.truth_quat_xyzw is None:
            return None
        from locmap.geometry import yaw_from_quat

        return np.array([self.truth_xyz[0], self.truth_xyz[1], yaw_from_quat(self.truth_quat_xyzw)])


def _check_cov(cov, name: str = "cov") -> np.ndarray:
    P = np.array(cov, dtype=np.float64)
    if P.shape != (3, 3):
        raise InputError(f"{name}: expected shape (3, 3), got {P.shape}")
    # Checked on Python floats: numpy's reductions cost ~5 us each on a 3x3, and every
    # localizer makes one PoseEstimate per step (97k steps per log at thesis scale).
    a, b, c, d, e, f, g, h, i = P.ravel().tolist()
    if not all(map(math.isfinite, (a, b, c, d, e, f, g, h, i))):
        raise InputError(f"{name}: non-finite entries")
    scale = max(abs(a), abs(b), abs(c), abs(d), abs(e), abs(f), abs(g), abs(h), abs(i), 1e-300)
    if max(abs(b - d), abs(c - g), abs(f - h)) > _COV_RTOL * scale + 1e-15:
        raise InputError(f"{name}: not symmetric")
    if not _clearly_positive_definite(a, b, c, e, f, i, scale):
        if np.linalg.eigvalsh(P).min() < -1e-9 * scale - 1e-15:
            raise InputError(f"{name}: not positive semi-definite")
    return P


def _clearly_positive_definite(a, b, c, e, f, i, scale: float) -> bool:
    """Whether ``[[a, b, c], [b, e, f], [c, f, i]]`` is clearly positive definite.

    Sylvester's leading minors, each above a margin that no rounding can fake.

    The margins (1e-12 of ``scale`` to the minor's power) are about 1000 times the
    rounding error of the minors, so True implies what ``eigvalsh`` would say; a matrix
    near singular (False) goes to ``eigvalsh`` (the semi-definite check with its tolerance).
    """
    d2 = a * e - b * b
    d3 = a * (e * i - f * f) - b * (b * i - f * c) + c * (b * f - e * c)
    return a > 1e-12 * scale and d2 > 1e-12 * scale**2 and d3 > 1e-12 * scale**3


def _wrap_scalar(angle_rad: float) -> float:
    """:func:`~locmap.geometry.wrap_angle` of one float, without numpy.

    The same value: Python's float ``%`` is numpy's ``mod``, the floor modulo with the
    divisor's sign.
    """
    wrapped = (angle_rad + math.pi) % _TWO_PI - math.pi
    return wrapped - _TWO_PI if wrapped >= math.pi else wrapped


@dataclass(frozen=True, eq=False)
class PoseEstimate:
    """A planar pose estimate with its covariance.

    Parameters
    ----------
    x, y : float
        Metres, world frame.
    yaw : float
        Radians, wrapped to [-pi, pi).
    cov : (3, 3) float64
        Covariance of ``x, y, yaw``; checked symmetric positive semi-definite.
    T_world_base : (4, 4) float64, optional
        The full pose, when the localizer knows it (ground truth).
    z : float, optional
        Height of the base in metres (world frame), when the localizer observes it (SLAM
        with range-bearing-elevation landmarks). Roll and pitch come from the IMU.
    z_var : float, optional
        Variance of ``z`` in m^2 (required with ``z``).

    Notes
    -----
    Without ``T_world_base`` and ``z`` the estimate is planar, and mapping lifts it (IMU
    attitude, odometry-integrated or terrain-relative height).
    """

    x: float
    y: float
    yaw: float
    cov: np.ndarray
    T_world_base: np.ndarray | None = None
    z: float | None = None
    z_var: float | None = None

    def __post_init__(self) -> None:
        for name in ("x", "y", "yaw"):
            v = float(getattr(self, name))
            if not math.isfinite(v):
                raise InputError(f"PoseEstimate.{name}: not finite ({v})")
            object.__setattr__(self, name, v)
        object.__setattr__(self, "yaw", _wrap_scalar(self.yaw))
        object.__setattr__(self, "cov", _check_cov(self.cov, "PoseEstimate.cov"))
        if self.T_world_base is not None:
            T = np.array(self.T_world_base, dtype=np.float64)
            if T.shape != (4, 4) or not all(map(math.isfinite, T.ravel().tolist())):
                raise InputError("PoseEstimate.T_world_base: expected a finite (4, 4) array")
            object.__setattr__(self, "T_world_base", T)
        if (self.z is None) != (self.z_var is None):
            raise InputError("PoseEstimate: z and z_var go together")
        if self.z is not None:
            z, z_var = float(self.z), float(self.z_var)
            if not math.isfinite(z):
                raise InputError(f"PoseEstimate.z: not finite ({z})")
            if not (math.isfinite(z_var) and z_var >= 0):
                raise InputError(f"PoseEstimate.z_var: must be finite and >= 0, got {z_var}")
            object.__setattr__(self, "z", z)
            object.__setattr__(self, "z_var", z_var)

    @property
    def se2(self) -> np.ndarray:
        """``(3,)`` array ``x, y, yaw``."""
        return np.array([self.x, self.y, self.yaw])

    @classmethod
    def from_se2(cls, pose, cov, T_world_base=None) -> PoseEstimate:
        """An estimate from ``pose (3,)`` = ``x, y, yaw`` and its covariance ``(3, 3)``."""
        return cls(float(pose[0]), float(pose[1]), float(pose[2]), cov, T_world_base)

    @classmethod
    def from_xyz_yaw(cls, state, cov4) -> PoseEstimate:
        """An estimate from ``state (4,)`` = ``x, y, z, yaw`` and its covariance ``(4, 4)``.

        ``cov`` gets the ``x, y, yaw`` block, ``z_var`` the ``z`` diagonal entry.
        """
        P = np.asarray(cov4, dtype=np.float64)
        idx = np.array([0, 1, 3])
        return cls(
            float(state[0]),
            float(state[1]),
            float(state[3]),
            P[np.ix_(idx, idx)],
            z=float(state[2]),
            z_var=float(P[2, 2]),
        )


@runtime_checkable
class Localizer(Protocol):
    """What every localizer provides (see DESIGN.md, 'The plug-in point')."""

    name: str
    uses_truth: bool

    def reset(self, initial: PoseEstimate, *, seed: int | None = None) -> None:
        """Start a run at ``initial``; the seed fixes every random draw of the run."""

    def step(self, step: LogStep) -> PoseEstimate:
        """Take one step's measurements and return the current estimate."""

    def finalize(self) -> Trajectory | None:
        """End the run: smoothers return the refined trajectory, filters None."""


# ---------------------------------------------------------------------------------------
# registry


def _check_factory(name: str, factory) -> None:
    if not callable(factory):
        raise ConfigError(f"localizer {name!r}: factory {factory!r} is not callable")


#: The localizers: the core's register on import of :mod:`locmap.localizers`, packages
#: through the entry-point group ``locmap.localizers`` (loaded on first use).
LOCALIZERS: Registry[Callable[..., Localizer]] = Registry(
    "localizer",
    entry_point_group=ENTRY_POINT_GROUP,
    preload=("locmap.localizers",),
    check=_check_factory,
)


def register(
    name: str, factory: Callable[..., Localizer], *, overwrite: bool = False, **metadata
) -> None:
    """Make ``factory(**params)`` available as ``make_localizer(name, **params)``.

    Parameters
    ----------
    name : str
    factory : callable
        Returns an object that keeps the :class:`Localizer` protocol.
    overwrite : bool
        Replace an existing entry quietly; otherwise replacing one warns
        (:class:`~locmap.registry.RegistryWarning`).
    **metadata
        E.g. ``family="slam"``: the line of the study's accuracy-vs-ATE plots
        (default: the name itself).

    Raises
    ------
    ConfigError
        An empty name or a factory that is not callable.
    """
    LOCALIZERS.register(name, factory, overwrite=overwrite, **metadata)


def unregister(name: str) -> None:
    """Remove ``name`` from the registry (for tests and plug-in development)."""
    LOCALIZERS.unregister(name)


def available_localizers() -> list[str]:
    """Sorted names of every registered localizer whose plug-in loads (a broken one warns)."""
    return LOCALIZERS.loadable()


def localizer_family(name: str) -> str:
    """The family of a registered localizer (``slam``, ``rssi``, ...; default its name).

    From the registration's ``family`` metadata, else the factory's ``family`` attribute.
    """
    factory = LOCALIZERS.get(name)  # first: resolving a plug-in may register its metadata
    family = LOCALIZERS.metadata(name).get("family") or getattr(factory, "family", None)
    return str(family) if family else name


def localizer_algorithm_version(name: str) -> int:
    """The ``algorithm_version`` of a registered localizer's factory (default 1).

    A localizer raises it when the same parameters give other outputs than before, so that
    cached runs of the earlier version are not reused (:mod:`locmap.study`).
    """
    version = getattr(_factory(name), "algorithm_version", 1)
    if isinstance(version, bool) or not isinstance(version, int) or version < 1:
        raise ConfigError(
            f"localizer {name!r}: algorithm_version must be an integer >= 1, got {version!r}"
        )
    return version


def check_localizer_params(name: str, params: dict) -> None:
    """Check a registered localizer's parameters without building it.

    A factory may carry ``check_params(**params)``: it raises ConfigError for a value it
    would refuse, so that a bad value fails before any file is read or any work is done.
    Factories without one are not checked here (``make_localizer`` still is).
    """
    check = getattr(_factory(name), "check_params", None)
    if check is not None:
        check(**params)


def _factory(name: str) -> Callable[..., Localizer]:
    return LOCALIZERS.get(name)


def make_localizer(name: str, *, log: SensorLog | None = None, **params) -> Localizer:
    """Build the localizer registered as ``name`` with its parameters.

    Parameters
    ----------
    name : str
    log : SensorLog, optional
        The log the localizer will run on. By convention, unless ``params`` sets them, a
        factory parameter named ``noise`` receives the log's
        :class:`~locmap.sensorlog.SensorNoise` (so that filters use the noise model the log
        was made with), ``anchors`` the radio anchors ``(A, 3)`` and ``survey`` the
        fingerprint survey as a tuple ``(xy (S, 2), rssi_dbm (S, A))`` (None when absent).
    **params
        The localizer's own parameters.

    Raises
    ------
    UnknownNameError
        No such localizer (the message lists close matches).
    ConfigError
        A parameter the localizer does not take, or a value it rejects.
    """
    factory = _factory(name)
    try:
        sig = inspect.signature(factory)
    except ValueError:  # no signature available (some builtins): let the call decide
        sig = None
    if sig is not None:
        if log is not None:
            from_log = {
                "noise": log.noise,
                "anchors": log.rssi_anchors,
                "survey": None if log.survey_xy is None else (log.survey_xy, log.survey_rssi_dbm),
            }
            for key, value in from_log.items():
                if key in sig.parameters and key not in params:
                    params[key] = value
        try:
            sig.bind(**params)
        except TypeError as exc:
            raise ConfigError(f"localizer {name!r}: {exc}") from None
    return factory(**params)


def localizer_info(name: str) -> dict:
    """Name, one-line description and parameters (with defaults) of a localizer."""
    factory = _factory(name)
    doc = inspect.getdoc(factory) or ""
    params = {}
    try:
        for p in inspect.signature(factory).parameters.values():
            if p.kind in (p.VAR_KEYWORD, p.VAR_POSITIONAL):
                continue
            params[p.name] = None if p.default is inspect.Parameter.empty else p.default
    except ValueError:
        pass
    return {"name": name, "summary": doc.split("\n", 1)[0], "params": params}


# ---------------------------------------------------------------------------------------
# running


def iter_steps(log: SensorLog, *, with_truth: bool = False):
    """Yield the :class:`LogStep` of every step of ``log``.

    Truth is attached only when ``with_truth`` is True.
    """
    off = log.landmark_slices()
    lm = log.landmarks
    imu = np.column_stack([log.imu_rpy[:, 0], log.imu_rpy[:, 1], log.imu_gyro[:, 2]])
    for i in range(log.n_steps):
        a, b = off[i], off[i + 1]
        yield LogStep(
            index=i,
            t=float(log.t[i]),
            odom=log.odom_delta[i].copy(),
            imu=imu[i].copy(),
            landmark_range_m=lm.range_m[a:b].copy(),
            landmark_bearing_rad=lm.bearing_rad[a:b].copy(),
            landmark_id=lm.id[a:b].copy(),
            landmark_elevation_rad=None
            if lm.elevation_rad is None
            else lm.elevation_rad[a:b].copy(),
            rssi_dbm=None if log.rssi_dbm is None else log.rssi_dbm[i].copy(),
            truth_xyz=log.truth_xyz[i].copy() if with_truth else None,
            truth_quat_xyzw=log.truth_quat_xyzw[i].copy() if with_truth else None,
        )


def initial_estimate(log: SensorLog, cov=None) -> PoseEstimate:
    """The known start pose of a run (step 0 of the truth), as every localizer is given it.

    Parameters
    ----------
    log : SensorLog
    cov : (3, 3) array_like, optional
        Uncertainty of the start; zero by default (the map frame is anchored there).
    """
    from locmap.geometry import yaw_from_quat

    yaw = yaw_from_quat(log.truth_quat_xyzw[0])
    P = np.zeros((3, 3)) if cov is None else cov
    x, y, z = (float(v) for v in log.truth_xyz[0])
    if log.landmarks.has_elevation:  # a 3-D log: the start height is known as well
        return PoseEstimate(x, y, yaw, P, z=z, z_var=0.0)
    return PoseEstimate(x, y, yaw, P)


def run_localizer(
    log: SensorLog,
    localizer: Localizer,
    *,
    seed: int | None = None,
    initial: PoseEstimate | None = None,
    progress: bool | None = None,
) -> tuple[Trajectory, np.ndarray]:
    """Drive ``localizer`` over every step of ``log``.

    Parameters
    ----------
    log : SensorLog
    localizer : Localizer
    seed : int, optional
        Passed to ``reset``; the same seed gives the same result.
    initial : PoseEstimate, optional
        Start pose; :func:`initial_estimate` of the log by default.
    progress : bool, optional
        Show a tqdm bar; by default only when stderr is a terminal.

    Returns
    -------
    trajectory : Trajectory
        One pose per step at the log's timestamps. Planar estimates get z = 0 and the
        IMU's roll and pitch (mapping lifts them); estimates with ``z`` keep it, with the
        IMU's roll and pitch; estimates with ``T_world_base`` keep their full pose. A
        smoother's ``finalize`` result replaces the per-step poses.
    covariances : (N, 3, 3) float64
        The per-step covariances of ``x, y, yaw``. (The height variances of estimates with
        ``z`` are in :func:`run_localizer_full`.)
    """
    traj, covs, _ = run_localizer_full(
        log, localizer, seed=seed, initial=initial, progress=progress
    )
    return traj, covs


def run_localizer_full(
    log: SensorLog,
    localizer: Localizer,
    *,
    seed: int | None = None,
    initial: PoseEstimate | None = None,
    progress: bool | None = None,
) -> tuple[Trajectory, np.ndarray, np.ndarray | None]:
    """:func:`run_localizer`, also returning the per-step height variances ``(N,)``.

    The third value is None when the localizer gave no ``z`` (a planar localizer).
    """
    if not isinstance(localizer, Localizer):
        raise InputError(f"{localizer!r} does not implement the Localizer protocol")
    n = log.n_steps
    localizer.reset(initial if initial is not None else initial_estimate(log), seed=seed)
    xyz = np.zeros((n, 3))
    quat = np.zeros((n, 4))
    covs = np.zeros((n, 3, 3))
    z_var = np.full(n, np.nan)
    from tqdm import tqdm

    steps = iter_steps(log, with_truth=bool(getattr(localizer, "uses_truth", False)))
    name = getattr(localizer, "name", type(localizer).__name__)
    # disable=None: tqdm shows the bar only when stderr is a terminal
    disable = None if progress is None else not progress
    for step in tqdm(steps, total=n, desc=f"localize {name}", disable=disable, leave=False):
        est = localizer.step(step)
        if not isinstance(est, PoseEstimate):
            raise InputError(
                f"localizer {name!r} returned {type(est).__name__}, not a PoseEstimate"
            )
        i = step.index
        covs[i] = est.cov
        if est.T_world_base is not None:
            xyz[i], quat[i] = se3_to_xyz_quat(est.T_world_base)
        else:
            xyz[i] = (est.x, est.y, 0.0 if est.z is None else est.z)
            quat[i] = quat_from_rpy(step.imu[0], step.imu[1], est.yaw)
        if est.z_var is not None:
            z_var[i] = est.z_var
    traj = Trajectory(log.t, xyz, quat)
    refined = localizer.finalize()
    if refined is not None:
        if not isinstance(refined, Trajectory) or len(refined) != n:
            raise InputError(
                f"localizer {name!r}: finalize() must return a Trajectory of {n} poses"
            )
        traj = refined
    return traj, covs, (None if np.all(np.isnan(z_var)) else z_var)
