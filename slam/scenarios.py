"""SensorLogs of the SLAM benchmark scenarios.

* :func:`pythonrobotics_log`: the scenario of PythonRobotics' EKF-SLAM and FastSLAM examples
  (landmarks at (10, -2), (15, 10), (3, 15), (-5, 20); v = 1 m/s, yaw rate 0.1 rad/s,
  dt = 0.1 s, 50 s, max range 20 m, observation noise 0.2 m and 1 deg, input noise 1 m/s and
  10 deg/s). One difference: the noise follows locmap's :class:`SensorNoise` odometry model,
  which draws the same standard deviation for the lateral as for the forward displacement
  (PythonRobotics has no lateral noise), so that the filters, which all use that model, are
  consistent with the log.
* :func:`large_loop_log`: :func:`locmap.testing.make_synthetic_log` scaled up to hundreds of
  landmarks, for the scaling benchmark.
"""

from __future__ import annotations

import numpy as np

from locmap.geometry import quat_from_rpy, se2_compose, wrap_angle
from locmap.sensorlog import LandmarkObservations, SensorLog, SensorNoise
from locmap.testing import make_synthetic_log

__all__ = [
    "PYTHONROBOTICS_LANDMARKS",
    "large_loop_log",
    "pythonrobotics_log",
    "pythonrobotics_noise",
]

#: Landmark positions (4, 2) of the PythonRobotics SLAM examples.
PYTHONROBOTICS_LANDMARKS = np.array([[10.0, -2.0], [15.0, 10.0], [3.0, 15.0], [-5.0, 20.0]])


def pythonrobotics_noise(dt: float = 0.1) -> SensorNoise:
    """The PythonRobotics noise as a :class:`SensorNoise` for steps of ``dt`` seconds.

    PythonRobotics perturbs the commanded speed by 1 m/s and the yaw rate by 10 deg/s (std),
    whatever the motion: a constant per-step noise of ``1 m/s * dt`` and ``10 deg/s * dt``,
    which is SensorNoise's per-step floor (its motion-proportional terms are zero, so that a
    filter that sees only the noisy odometry still computes the right covariance).
    """
    return SensorNoise(
        odom_xy_per_m=0.0,
        odom_yaw_per_rad=0.0,
        odom_yaw_per_m=0.0,
        odom_floor_m=1.0 * dt,
        odom_floor_rad=float(np.deg2rad(10.0)) * dt,
        landmark_range_m=0.2,
        landmark_bearing_rad=float(np.deg2rad(1.0)),
    )


def pythonrobotics_log(
    seed: int | None = 0,
    *,
    duration_s: float = 50.0,
    dt: float = 0.1,
    speed_m_s: float = 1.0,
    yaw_rate_rad_s: float = 0.1,
    max_range_m: float = 20.0,
    landmarks=None,
    known_association: bool = True,
    noise: SensorNoise | None = None,
    noiseless: bool = False,
) -> SensorLog:
    """The PythonRobotics-like SLAM scenario as a SensorLog (start at the origin, heading east).

    Parameters
    ----------
    seed : int or None
        Fixes all noise.
    duration_s, dt, speed_m_s, yaw_rate_rad_s, max_range_m : float
    landmarks : (L, 2) array_like, optional
        Default :data:`PYTHONROBOTICS_LANDMARKS`.
    known_association : bool
        Give the landmark ids, or -1.
    noise : SensorNoise, optional
        Default :func:`pythonrobotics_noise`.
    noiseless : bool
        Measurements equal to the truth.

    Returns
    -------
    SensorLog
        ``world_id`` ``"pythonrobotics-slam"``.
    """
    rng = np.random.default_rng(seed)
    noise = noise or pythonrobotics_noise(dt)
    gain = 0.0 if noiseless else 1.0
    lms = PYTHONROBOTICS_LANDMARKS if landmarks is None else np.asarray(landmarks, float)
    n = round(duration_s / dt) + 1
    t = np.arange(n) * dt
    u_true = np.tile([speed_m_s * dt, 0.0, yaw_rate_rad_s * dt], (n, 1))
    u_true[0] = 0.0
    poses = np.zeros((n, 3))
    for i in range(1, n):
        poses[i] = se2_compose(poses[i - 1], u_true[i])
    odom = u_true + gain * noise.odom_std(u_true) * rng.standard_normal(u_true.shape)
    odom[0] = 0.0
    yaw_rate = np.r_[0.0, np.full(n - 1, yaw_rate_rad_s)]
    gyro = np.column_stack([np.zeros(n), np.zeros(n), yaw_rate])
    gyro = gyro + gain * noise.gyro_rad_s * rng.standard_normal(gyro.shape)
    imu_rpy = np.column_stack(
        [
            gain * noise.imu_rp_rad * rng.standard_normal(n),
            gain * noise.imu_rp_rad * rng.standard_normal(n),
            wrap_angle(np.cumsum(gyro[:, 2] * dt) - gyro[0, 2] * dt),
        ]
    )
    dxy = lms[None, :, :] - poses[:, None, :2]
    r_true = np.linalg.norm(dxy, axis=2)
    b_true = wrap_angle(np.arctan2(dxy[..., 1], dxy[..., 0]) - poses[:, None, 2])
    si, li = np.nonzero(r_true <= max_range_m)
    ranges = np.abs(r_true[si, li] + gain * noise.landmark_range_m * rng.standard_normal(si.size))
    bearings = wrap_angle(
        b_true[si, li] + gain * noise.landmark_bearing_rad * rng.standard_normal(si.size)
    )
    ids = li if known_association else np.full(si.size, -1)
    return SensorLog(
        t=t,
        truth_xyz=np.column_stack([poses[:, :2], np.zeros(n)]),
        truth_quat_xyzw=quat_from_rpy(np.zeros(n), np.zeros(n), poses[:, 2]),
        odom_delta=odom,
        imu_rpy=imu_rpy,
        imu_gyro=gyro,
        landmarks=LandmarkObservations(si, ranges, bearings, ids),
        world_landmarks=lms,
        world_id="pythonrobotics-slam",
        seed=seed,
        config={
            "generator": "slam.scenarios.pythonrobotics_log",
            "duration_s": duration_s,
            "dt": dt,
            "speed_m_s": speed_m_s,
            "yaw_rate_rad_s": yaw_rate_rad_s,
            "max_range_m": max_range_m,
            "known_association": known_association,
            "noiseless": noiseless,
        },
        noise=noise,
    )


def large_loop_log(
    seed: int | None = 0,
    *,
    n_landmarks: int = 500,
    n_steps: int | None = None,
    known_association: bool = True,
) -> SensorLog:
    """A loop of radius 25 m through ``n_landmarks`` landmarks (range 10 m, 360 deg), one lap.

    The landmark square is 60 m wide, so that most landmarks lie within 10 m of the loop and
    enter the map during the lap.
    """
    radius = 25.0
    steps = n_steps if n_steps is not None else int(2 * np.pi * radius / 0.1) + 1
    return make_synthetic_log(
        seed,
        n_steps=steps,
        radius_m=radius,
        n_landmarks=n_landmarks,
        n_anchors=0,
        max_range_m=10.0,
        fov_rad=2 * np.pi,
        known_association=known_association,
    )
