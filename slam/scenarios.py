"""SensorLogs of the SLAM benchmark scenarios.

* :func:`pythonrobotics_log`: the scenario of PythonRobotics' EKF-SLAM example (landmarks at
  (10, -2), (15, 10), (3, 15), (-5, 20); v = 1 m/s, yaw rate 0.1 rad/s, dt = 0.1 s, 50 s,
  max range 20 m, observation noise 0.2 m and 1 deg, input noise 1 m/s and 10 deg/s).
* :func:`fastslam_log`: the scenario of PythonRobotics' FastSLAM 1.0 / 2.0 examples: the
  eight landmarks of :data:`FASTSLAM_LANDMARKS`, 3 s standing still and then the same drive,
  observation noise 0.3 m and 2 deg, input noise 0.5 m/s and 10 deg/s, and a yaw-rate bias
  of 0.01 rad/s on the odometry.
* :func:`large_loop_log`: :func:`locmap.testing.make_synthetic_log` scaled up to hundreds of
  landmarks, for the scaling benchmark.

How the PythonRobotics-like logs compare with PythonRobotics (by default they are the same
experiment; two options bring back what earlier versions of this module did):

* **Lateral odometry noise.** PythonRobotics perturbs the speed and the yaw rate only: the
  position moves along the previous heading, so the odometry increment ``(dx, dy, dyaw)`` in
  the previous base frame has ``dy = 0`` exactly, noise or not. The logs' noise says so
  (:attr:`SensorNoise.odom_lateral_per_m` = 0), and every filter, which reads ``log.noise``,
  models exactly the noise the log has. ``lateral_noise=True`` draws a lateral term with the
  forward one's standard deviation (this module's earlier model).
* **First observation.** PythonRobotics observes after each move: its first observation
  comes after the first step, from a pose that the first noisy input has already made
  uncertain. ``observe_at_start=True`` also observes at step 0, from the exactly known start
  (earlier versions did): the landmarks then enter the map nearly without the pose's error,
  which lowers every SLAM filter's ATE by roughly a third against PythonRobotics.
* **Filter noise.** Our filters get the simulation's noise. PythonRobotics' FastSLAM
  examples run their filters with inflated covariances (3 m and 10 deg for observations,
  1 m/s and 20 deg/s for inputs); its EKF-SLAM example uses the simulation's.
* **Yaw-rate bias** (:func:`fastslam_log`). The bias is systematic and no filter models it
  (``SensorNoise`` is zero-mean), as in PythonRobotics, whose filters ignore it too: it is
  part of the experiment, and it shows in the dead-reckoning drift and the NEES.

``observe_at_start=True, lateral_noise=True`` reproduces the earlier scenario bit for bit
(same seed, same log).
"""

from __future__ import annotations

import numpy as np

from locmap.geometry import quat_from_rpy, se2_compose, wrap_angle
from locmap.sensorlog import LandmarkObservations, SensorLog, SensorNoise
from locmap.testing import make_synthetic_log

__all__ = [
    "FASTSLAM_LANDMARKS",
    "PYTHONROBOTICS_LANDMARKS",
    "fastslam_log",
    "fastslam_noise",
    "large_loop_log",
    "pythonrobotics_log",
    "pythonrobotics_noise",
]

#: Landmark positions (4, 2) of the PythonRobotics EKF-SLAM example.
PYTHONROBOTICS_LANDMARKS = np.array([[10.0, -2.0], [15.0, 10.0], [3.0, 15.0], [-5.0, 20.0]])

#: Landmark positions (8, 2) of the PythonRobotics FastSLAM 1.0 and 2.0 examples.
FASTSLAM_LANDMARKS = np.array(
    [
        [10.0, -2.0],
        [15.0, 10.0],
        [15.0, 15.0],
        [10.0, 20.0],
        [3.0, 15.0],
        [-5.0, 20.0],
        [-5.0, 5.0],
        [-10.0, 15.0],
    ]
)


def _input_noise(
    dt: float,
    speed_std_m_s: float,
    yaw_rate_std_rad_s: float,
    range_std_m: float,
    bearing_std_rad: float,
    lateral: bool,
) -> SensorNoise:
    # PythonRobotics perturbs the commanded speed and yaw rate by a constant std, whatever
    # the motion: a per-step noise of ``std * dt``, which is SensorNoise's per-step floor
    # (its motion-proportional terms are zero, so that a filter that sees only the noisy
    # odometry still computes the right covariance)
    return SensorNoise(
        odom_xy_per_m=0.0,
        odom_yaw_per_rad=0.0,
        odom_yaw_per_m=0.0,
        odom_floor_m=speed_std_m_s * dt,
        odom_floor_rad=yaw_rate_std_rad_s * dt,
        landmark_range_m=range_std_m,
        landmark_bearing_rad=bearing_std_rad,
        odom_lateral_per_m=None if lateral else 0.0,
    )


def pythonrobotics_noise(dt: float = 0.1, *, lateral: bool = False) -> SensorNoise:
    """The EKF-SLAM example's noise as a :class:`SensorNoise` for steps of ``dt`` seconds.

    Speed 1 m/s and yaw rate 10 deg/s (std) per step of ``dt``, observations 0.2 m and 1 deg.

    Parameters
    ----------
    dt : float
        Step length in seconds.
    lateral : bool
        Also a lateral odometry noise with the forward one's std (PythonRobotics has none).
    """
    return _input_noise(dt, 1.0, float(np.deg2rad(10.0)), 0.2, float(np.deg2rad(1.0)), lateral)


def fastslam_noise(dt: float = 0.1, *, lateral: bool = False) -> SensorNoise:
    """The FastSLAM examples' simulation noise as a :class:`SensorNoise` (steps of ``dt`` s).

    Speed 0.5 m/s and yaw rate 10 deg/s (std) per step of ``dt``, observations 0.3 m and
    2 deg. The yaw-rate bias of :func:`fastslam_log` is not part of it (it is not noise).
    """
    return _input_noise(dt, 0.5, float(np.deg2rad(10.0)), 0.3, float(np.deg2rad(2.0)), lateral)


def _drive_log(
    rng: np.random.Generator,
    u_true: np.ndarray,
    yaw_rate: np.ndarray,
    dt: float,
    lms: np.ndarray,
    *,
    noise: SensorNoise,
    max_range_m: float,
    gain: float,
    yaw_rate_bias_rad_s: float,
    observe_at_start: bool,
    known_association: bool,
    world_id: str,
    seed: int | None,
    config: dict,
) -> SensorLog:
    """A SensorLog of the true increments ``u_true (N, 3)`` (row 0: the start, zero).

    ``yaw_rate (N,)`` is the true yaw rate the gyro measures.
    """
    n = u_true.shape[0]
    t = np.arange(n) * dt
    poses = np.zeros((n, 3))
    for i in range(1, n):
        poses[i] = se2_compose(poses[i - 1], u_true[i])
    # the draw order (odometry, gyro, roll, pitch, ranges, bearings) is kept as it was, so
    # that observe_at_start=True with lateral noise gives the earlier logs bit for bit
    odom = u_true + gain * noise.odom_std(u_true) * rng.standard_normal(u_true.shape)
    odom[:, 2] += gain * yaw_rate_bias_rad_s * dt
    odom[0] = 0.0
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
    visible = r_true <= max_range_m
    if not observe_at_start:
        visible[0] = False
    si, li = np.nonzero(visible)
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
        world_id=world_id,
        seed=seed,
        config=config,
        noise=noise,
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
    observe_at_start: bool = False,
    lateral_noise: bool = False,
) -> SensorLog:
    """The PythonRobotics EKF-SLAM scenario as a SensorLog (start at the origin, heading east).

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
        Default :func:`pythonrobotics_noise` (with ``lateral=lateral_noise``).
    noiseless : bool
        Measurements equal to the truth.
    observe_at_start : bool
        Also observe the landmarks at step 0, from the exactly known start (PythonRobotics
        first observes after the first move; see the module notes).
    lateral_noise : bool
        Draw lateral odometry noise (PythonRobotics has none); ignored when ``noise`` is
        given.

    Returns
    -------
    SensorLog
        ``world_id`` ``"pythonrobotics-slam"``; ``N = duration_s / dt + 1`` steps, step 0
        the start (no motion).
    """
    rng = np.random.default_rng(seed)
    noise = noise or pythonrobotics_noise(dt, lateral=lateral_noise)
    lms = PYTHONROBOTICS_LANDMARKS if landmarks is None else np.asarray(landmarks, float)
    n = round(duration_s / dt) + 1
    u_true = np.tile([speed_m_s * dt, 0.0, yaw_rate_rad_s * dt], (n, 1))
    u_true[0] = 0.0
    yaw_rate = np.r_[0.0, np.full(n - 1, yaw_rate_rad_s)]
    config = {
        "generator": "slam.scenarios.pythonrobotics_log",
        "duration_s": duration_s,
        "dt": dt,
        "speed_m_s": speed_m_s,
        "yaw_rate_rad_s": yaw_rate_rad_s,
        "max_range_m": max_range_m,
        "known_association": known_association,
        "noiseless": noiseless,
        "observe_at_start": observe_at_start,
        "lateral_noise": noise.odom_lateral_per_m != 0.0,
    }
    return _drive_log(
        rng,
        u_true,
        yaw_rate,
        dt,
        lms,
        noise=noise,
        max_range_m=max_range_m,
        gain=0.0 if noiseless else 1.0,
        yaw_rate_bias_rad_s=0.0,
        observe_at_start=observe_at_start,
        known_association=known_association,
        world_id="pythonrobotics-slam",
        seed=seed,
        config=config,
    )


def fastslam_log(
    seed: int | None = 0,
    *,
    duration_s: float = 50.0,
    dt: float = 0.1,
    wait_s: float = 3.0,
    speed_m_s: float = 1.0,
    yaw_rate_rad_s: float = 0.1,
    yaw_rate_bias_rad_s: float = 0.01,
    max_range_m: float = 20.0,
    known_association: bool = True,
    noise: SensorNoise | None = None,
    noiseless: bool = False,
    observe_at_start: bool = False,
) -> SensorLog:
    """The PythonRobotics FastSLAM 1.0 / 2.0 scenario as a SensorLog.

    The rover starts at the origin heading east, stands still for the steps that end before
    ``wait_s`` (29 of 0.1 s, as PythonRobotics' time accumulation gives: its 30th step ends
    at 3.0000000000000013 s and moves), then drives at ``speed_m_s`` and ``yaw_rate_rad_s``.
    The odometry carries the input noise on every step, the standstill included, plus the
    yaw-rate bias ``yaw_rate_bias_rad_s * dt`` per step (unmodelled; see the module notes).

    Parameters
    ----------
    seed : int or None
        Fixes all noise.
    duration_s, dt, wait_s, speed_m_s, yaw_rate_rad_s, max_range_m : float
    yaw_rate_bias_rad_s : float
        Added to the measured yaw rate (PythonRobotics' ``OFFSET_YAW_RATE_NOISE``).
    known_association : bool
        Give the landmark ids, or -1.
    noise : SensorNoise, optional
        Default :func:`fastslam_noise` (no lateral odometry noise).
    noiseless : bool
        Measurements equal to the truth (no noise and no bias).
    observe_at_start : bool
        Also observe at step 0 (PythonRobotics does not).

    Returns
    -------
    SensorLog
        ``world_id`` ``"pythonrobotics-fastslam"``, landmarks :data:`FASTSLAM_LANDMARKS`.
    """
    rng = np.random.default_rng(seed)
    noise = noise or fastslam_noise(dt)
    n = round(duration_s / dt) + 1
    u_true = np.tile([speed_m_s * dt, 0.0, yaw_rate_rad_s * dt], (n, 1))
    still = np.arange(n) * dt < wait_s - 1e-9  # the steps that end before wait_s
    still[0] = True  # the start
    u_true[still] = 0.0
    yaw_rate = np.where(still, 0.0, yaw_rate_rad_s)
    config = {
        "generator": "slam.scenarios.fastslam_log",
        "duration_s": duration_s,
        "dt": dt,
        "wait_s": wait_s,
        "speed_m_s": speed_m_s,
        "yaw_rate_rad_s": yaw_rate_rad_s,
        "yaw_rate_bias_rad_s": yaw_rate_bias_rad_s,
        "max_range_m": max_range_m,
        "known_association": known_association,
        "noiseless": noiseless,
        "observe_at_start": observe_at_start,
    }
    return _drive_log(
        rng,
        u_true,
        yaw_rate,
        dt,
        FASTSLAM_LANDMARKS.copy(),
        noise=noise,
        max_range_m=max_range_m,
        gain=0.0 if noiseless else 1.0,
        yaw_rate_bias_rad_s=yaw_rate_bias_rad_s,
        observe_at_start=observe_at_start,
        known_association=known_association,
        world_id="pythonrobotics-fastslam",
        seed=seed,
        config=config,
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
