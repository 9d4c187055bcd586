"""The rover's proprioceptive and landmark sensors, and the table of all its sensors.

- :func:`odometry_increments`: wheel odometry ``(dx, dy, dyaw)`` in the previous base frame
  from the true motion, with the ``alpha1..alpha4`` noise of the odometry motion model
  (Thrun et al. 2005, table 5.6) and an optional yaw-rate bias.
- :func:`imu_readings`: roll and pitch (noisy, drift-free), body angular rates, and the yaw
  the IMU integrates from them (drifts).
- :func:`landmark_observations`: range, bearing and elevation (levelled base frame) to
  landmarks within a range and field of view, Gaussian noise, ids known or hidden (-1).
- :class:`SensorsConfig`: every sensor's settings, the depth camera's
  (:mod:`locmap.sim.depth_camera`) and the radio's (:mod:`locmap.sim.radio`) included;
  :func:`sensor_noise` is the log's summary of the noise they draw.

Every stochastic function takes an ``np.random.Generator``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from locmap.errors import ConfigError, InputError
from locmap.geometry import rpy_from_quat, se2_relative, wrap_angle
from locmap.sensorlog import LandmarkObservations, SensorNoise
from locmap.sim.depth_camera import CameraConfig
from locmap.sim.radio import RadioConfig
from locmap.sim.registry import _non_negative, _positive

__all__ = [
    "ImuConfig",
    "LandmarkConfig",
    "OdometryConfig",
    "SensorsConfig",
    "imu_readings",
    "landmark_observations",
    "odometry_increments",
    "sensor_noise",
]


@dataclass(frozen=True)
class OdometryConfig:
    """Wheel odometry noise: the ``alpha1..alpha4`` of the odometry motion model.

    The increment of a step is split into a rotation ``rot1`` towards the direction of
    travel, a translation ``trans`` and a rotation ``rot2``; each gets zero-mean Gaussian
    noise with variance ``alpha1 rot^2 + alpha2 trans^2`` (rotations) and
    ``alpha3 trans^2 + alpha4 (rot1^2 + rot2^2)`` (translation). ``yaw_rate_bias_rad_s`` adds
    ``bias * dt`` to every yaw increment.
    """

    noise: bool = True
    alpha1: float = 8e-4
    alpha2: float = 1.25e-5
    alpha3: float = 4e-4
    alpha4: float = 1e-4
    yaw_rate_bias_rad_s: float = 0.0

    def __post_init__(self) -> None:
        _non_negative(
            "odometry",
            alpha1=self.alpha1,
            alpha2=self.alpha2,
            alpha3=self.alpha3,
            alpha4=self.alpha4,
        )
        if not math.isfinite(self.yaw_rate_bias_rad_s):
            raise ConfigError("odometry.yaw_rate_bias_rad_s: must be finite")


@dataclass(frozen=True)
class ImuConfig:
    """IMU noise: roll/pitch and gyro standard deviations, gyro bias (rad/s, base frame)."""

    noise: bool = True
    rp_std_rad: float = 0.002
    gyro_std_rad_s: float = 0.002
    gyro_bias_rad_s: tuple[float, float, float] = (0.0, 0.0, 0.0)

    def __post_init__(self) -> None:
        _non_negative("imu", rp_std_rad=self.rp_std_rad, gyro_std_rad_s=self.gyro_std_rad_s)


@dataclass(frozen=True)
class LandmarkConfig:
    """The range-bearing-elevation landmark sensor.

    It reads in the levelled base frame (the base frame turned back to the horizontal by
    its roll and pitch): horizontal range, bearing from the heading, and elevation above
    the horizontal plane through the base origin. Visibility is decided by the horizontal
    range (``max_range_m``) and the bearing (``fov_deg``, centred on the heading).
    """

    enabled: bool = True
    rate_hz: float = 10.0
    max_range_m: float = 10.0
    fov_deg: float = 180.0
    noise: bool = True
    range_std_m: float = 0.05
    bearing_std_rad: float = 0.01
    known_ids: bool = True
    elevation_std_rad: float = 0.01

    def __post_init__(self) -> None:
        _positive(
            "landmarks", rate_hz=self.rate_hz, max_range_m=self.max_range_m, fov_deg=self.fov_deg
        )
        _non_negative(
            "landmarks",
            range_std_m=self.range_std_m,
            bearing_std_rad=self.bearing_std_rad,
            elevation_std_rad=self.elevation_std_rad,
        )
        if self.fov_deg > 360:
            raise ConfigError(f"landmarks.fov_deg: at most 360, got {self.fov_deg!r}")


@dataclass(frozen=True)
class SensorsConfig:
    """All sensors; ``noise = False`` switches every noise source off at once."""

    noise: bool = True
    camera: CameraConfig = field(default_factory=CameraConfig)
    odometry: OdometryConfig = field(default_factory=OdometryConfig)
    imu: ImuConfig = field(default_factory=ImuConfig)
    landmarks: LandmarkConfig = field(default_factory=LandmarkConfig)
    radio: RadioConfig = field(default_factory=RadioConfig)


def sensor_noise(cfg: SensorsConfig) -> SensorNoise:
    """The :class:`~locmap.sensorlog.SensorNoise` closest to the noise a config draws.

    SensorNoise's odometry model is per step ``std_xy = odom_xy_per_m d + floor`` and
    ``std_yaw = odom_yaw_per_rad |dyaw| + odom_yaw_per_m d + floor``. With the small turns of a
    20 Hz step (``rot1 ~ rot2 ~ dyaw / 2``) the alpha model gives ``var(dyaw) = alpha1 dyaw^2 / 2
    + 2 alpha2 d^2`` and ``var(trans) = alpha3 d^2 + alpha4 dyaw^2 / 2``, so
    ``odom_yaw_per_rad = sqrt(alpha1 / 2)``, ``odom_yaw_per_m = sqrt(2 alpha2)``,
    ``odom_xy_per_m = sqrt(alpha3)``; the ``alpha4`` term (translation noise from turning) has
    no field and is left out; the floors are 0 (no noise without motion). The sum of
    standard deviations SensorNoise uses is an upper bound of the alpha model's root sum of
    squares. Radio shadowing is part of the world, not of the reading noise.
    """
    on = cfg.noise
    od = cfg.odometry
    odom_on = on and od.noise
    imu_on = on and cfg.imu.noise
    lm_on = on and cfg.landmarks.noise
    radio_on = on and cfg.radio.noise
    return SensorNoise(
        odom_xy_per_m=math.sqrt(od.alpha3) if odom_on else 0.0,
        odom_yaw_per_rad=math.sqrt(od.alpha1 / 2.0) if odom_on else 0.0,
        odom_yaw_per_m=math.sqrt(2.0 * od.alpha2) if odom_on else 0.0,
        odom_floor_m=0.0,
        odom_floor_rad=0.0,
        imu_rp_rad=cfg.imu.rp_std_rad if imu_on else 0.0,
        gyro_rad_s=cfg.imu.gyro_std_rad_s if imu_on else 0.0,
        landmark_range_m=cfg.landmarks.range_std_m if lm_on else 0.0,
        landmark_bearing_rad=cfg.landmarks.bearing_std_rad if lm_on else 0.0,
        landmark_elevation_rad=cfg.landmarks.elevation_std_rad if lm_on else 0.0,
        rssi_db=cfg.radio.noise_db if radio_on else 0.0,
    )


# ------------------------------------------------------------------ odometry, imu, landmarks


def odometry_increments(
    poses_se2: np.ndarray, dt: float, cfg: OdometryConfig, rng: np.random.Generator | None
) -> np.ndarray:
    """Wheel-odometry increments of a trajectory.

    Parameters
    ----------
    poses_se2 : (N, 3) array_like
        True ``x, y, yaw`` at every step.
    dt : float
        Step duration (for the yaw-rate bias).
    cfg : OdometryConfig
    rng : numpy.random.Generator or None
        None (or ``cfg.noise`` False) gives the true increments (plus the bias).

    Returns
    -------
    (N, 3) float64
        ``dx, dy, dyaw`` from step i-1 to i in the base frame of step i-1; row 0 is zero.
    """
    poses = np.asarray(poses_se2, dtype=float)
    n = poses.shape[0]
    out = np.zeros((n, 3))
    if n < 2:
        return out
    true = se2_relative(poses[:-1], poses[1:])
    if rng is None or not cfg.noise:
        out[1:] = true
    else:
        dx, dy, dth = true.T
        trans = np.hypot(dx, dy)
        rot1 = np.where(trans > 1e-9, np.arctan2(dy, dx), 0.0)
        # driving backwards: the direction of travel is behind the rover
        back = np.abs(rot1) > math.pi / 2
        rot1 = np.where(back, wrap_angle(rot1 - math.pi), rot1)
        trans = np.where(back, -trans, trans)
        rot2 = wrap_angle(dth - rot1)
        a1, a2, a3, a4 = cfg.alpha1, cfg.alpha2, cfg.alpha3, cfg.alpha4
        s_r1 = np.sqrt(a1 * rot1**2 + a2 * trans**2)
        s_t = np.sqrt(a3 * trans**2 + a4 * (rot1**2 + rot2**2))
        s_r2 = np.sqrt(a1 * rot2**2 + a2 * trans**2)
        e = rng.standard_normal((n - 1, 3))
        r1 = rot1 + s_r1 * e[:, 0]
        t = trans + s_t * e[:, 1]
        r2 = rot2 + s_r2 * e[:, 2]
        out[1:, 0] = t * np.cos(r1)
        out[1:, 1] = t * np.sin(r1)
        out[1:, 2] = wrap_angle(r1 + r2)
    if cfg.yaw_rate_bias_rad_s:
        out[1:, 2] = wrap_angle(out[1:, 2] + cfg.yaw_rate_bias_rad_s * dt)
    return out


def imu_readings(
    quat_xyzw: np.ndarray, dt: float, cfg: ImuConfig, rng: np.random.Generator | None
) -> tuple[np.ndarray, np.ndarray]:
    """IMU readings of a trajectory.

    Parameters
    ----------
    quat_xyzw : (N, 4) array_like
        True orientations at every step.
    dt : float
    cfg : ImuConfig
    rng : numpy.random.Generator or None
        None (or ``cfg.noise`` False): no noise, bias kept.

    Returns
    -------
    rpy : (N, 3) float64
        Measured roll and pitch; yaw integrated from the measured rates (the true yaw at
        step 0), so it drifts.
    gyro : (N, 3) float64
        Body-frame angular rates, the mean of each step's rotation (row 0 zero), plus noise
        and bias.
    """
    from scipy.spatial.transform import Rotation

    q = np.asarray(quat_xyzw, dtype=float)
    n = q.shape[0]
    rpy_true = np.asarray(rpy_from_quat(q), dtype=float).reshape(n, 3)
    rot = Rotation.from_quat(q)
    gyro = np.zeros((n, 3))
    if n > 1:
        gyro[1:] = (rot[:-1].inv() * rot[1:]).as_rotvec() / dt
    noisy = rng is not None and cfg.noise
    rp = rpy_true[:, :2].copy()
    if noisy:
        rp = rp + cfg.rp_std_rad * rng.standard_normal((n, 2))
        gyro = gyro + cfg.gyro_std_rad_s * rng.standard_normal((n, 3))
    gyro[1:] += np.asarray(cfg.gyro_bias_rad_s, dtype=float)
    # Euler yaw rate from body rates: what an attitude filter integrates
    roll, pitch = rp[:, 0], rp[:, 1]
    yaw_rate = (gyro[:, 1] * np.sin(roll) + gyro[:, 2] * np.cos(roll)) / np.cos(pitch)
    yaw = rpy_true[0, 2] + np.concatenate([[0.0], np.cumsum(yaw_rate[1:] * dt)])
    return np.column_stack([rp, wrap_angle(yaw)]), gyro


def landmark_observations(
    poses_se2: np.ndarray,
    landmarks: np.ndarray,
    steps: np.ndarray,
    cfg: LandmarkConfig,
    rng: np.random.Generator | None,
    *,
    base_z: np.ndarray | None = None,
    elevation_rng: np.random.Generator | None = None,
) -> LandmarkObservations:
    """Range-bearing(-elevation) observations of point landmarks at some steps of a trajectory.

    Parameters
    ----------
    poses_se2 : (N, 3) array_like
        True poses ``x, y, yaw``.
    landmarks : (L, 2) or (L, 3) array_like
        Landmark positions; the row index is the id. With a z column (and ``base_z``) the
        observations carry the elevation.
    steps : (S,) array_like of int
        Steps at which the sensor reads (sorted).
    cfg : LandmarkConfig
    rng : numpy.random.Generator or None
        Range and bearing noise; None (or ``cfg.noise`` False): no noise at all.
    base_z : (N,) array_like, optional
        True z of the base origin at every step; needed with (L, 3) landmarks.
    elevation_rng : numpy.random.Generator, optional
        The elevation noise's own stream, so that the range and bearing draws from ``rng``
        are those of a planar sensor, bit for bit. None: a child of ``rng``
        (``rng.spawn(1)``, which draws nothing from ``rng``).

    Returns
    -------
    LandmarkObservations
        Sorted by step, then by id. In the levelled base frame: horizontal range, bearing
        from the heading, and (3-D landmarks) ``elevation = atan2(z_lm - z_base, range)``
        from the true geometry, plus noise; ``elevation_rad`` is None for (L, 2) landmarks.
    """
    poses = np.asarray(poses_se2, dtype=float)
    lm = np.asarray(landmarks, dtype=float)
    lm = lm.reshape(-1, lm.shape[-1] if lm.ndim == 2 else 2)
    if lm.shape[1] not in (2, 3):
        raise InputError(f"landmarks: expected shape (L, 2) or (L, 3), got {lm.shape}")
    with_z = lm.shape[1] == 3
    if with_z:
        if base_z is None:
            raise InputError("base_z: needed for (L, 3) landmarks (the elevation)")
        zb = np.asarray(base_z, dtype=float).reshape(-1)
        if zb.shape[0] != poses.shape[0]:
            raise InputError(f"base_z: expected {poses.shape[0]} heights, got {zb.shape[0]}")
    steps = np.asarray(steps, dtype=np.int64)
    if not cfg.enabled or lm.shape[0] == 0 or steps.size == 0:
        return LandmarkObservations(elevation_rad=np.zeros(0) if with_z else None)
    half_fov = math.radians(cfg.fov_deg) / 2.0
    out_s, out_r, out_b, out_i, out_e = [], [], [], [], []
    chunk = max(1, 2_000_000 // lm.shape[0])
    for k0 in range(0, steps.size, chunk):
        st = steps[k0 : k0 + chunk]
        p = poses[st]
        d = lm[None, :, :2] - p[:, None, :2]
        r = np.hypot(d[..., 0], d[..., 1])
        b = wrap_angle(np.arctan2(d[..., 1], d[..., 0]) - p[:, None, 2])
        vis = (r <= cfg.max_range_m) & (np.abs(b) <= half_fov)
        si, li = np.nonzero(vis)
        out_s.append(st[si])
        out_r.append(r[si, li])
        out_b.append(b[si, li])
        out_i.append(li)
        if with_z:
            # the levelled frame turns about z only: horizontal range and dz are the world's
            out_e.append(np.arctan2(lm[li, 2] - zb[st[si]], r[si, li]))
    s = np.concatenate(out_s)
    r = np.concatenate(out_r)
    b = np.concatenate(out_b)
    ids = np.concatenate(out_i).astype(np.int64)
    e = np.concatenate(out_e) if with_z else None
    if rng is not None and cfg.noise and s.size:
        r = np.abs(r + cfg.range_std_m * rng.standard_normal(s.size))
        b = wrap_angle(b + cfg.bearing_std_rad * rng.standard_normal(s.size))
        if with_z:
            erng = rng.spawn(1)[0] if elevation_rng is None else elevation_rng
            e = e + cfg.elevation_std_rad * erng.standard_normal(s.size)
    if not cfg.known_ids:
        ids = np.full(s.size, -1, np.int64)
    return LandmarkObservations(step=s, range_m=r, bearing_rad=b, id=ids, elevation_rad=e)
