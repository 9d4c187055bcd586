"""A 3-D SLAM scenario: a rover driving a loop over smooth synthetic relief.

:func:`terrain_loop_log` is the height-observing counterpart of
:func:`locmap.testing.make_synthetic_log` (and :mod:`slam.scenarios`): a format-2
:class:`~locmap.sensorlog.SensorLog` whose landmark observations carry elevation, for the
Monte-Carlo tests of the 3-D filters (EKF-SLAM, FastSLAM, iSAM2 on Pose3).

* Ground: ``z = f(x, y)`` (:func:`terrain_height`), a sum of three sinusoids with amplitudes
  adding up to ``relief_m`` (so ``|z| <= relief_m``); at the default 1 m the slopes reach
  about 13 deg.
* Truth: the planar path of :func:`~locmap.testing.make_synthetic_log` (a loop with a
  wobbling turn rate), the base origin on the ground (``z = f(x, y)``), roll and pitch from
  the surface normal at that point (:func:`surface_roll_pitch`, REP-103: pitch positive
  nose-down) plus a chassis wobble: independent ``N(0, chassis_wobble_rad^2)`` roll and
  pitch per step, the suspension over small bumps that the smooth relief does not show.
* Odometry: the true *horizontal* SE(2) increment ``dx, dy, dyaw`` in the previous base
  frame, plus :meth:`SensorNoise.odom_std` noise, so the planar motion model of the filters
  is exact and a planar filter reads this log as it reads the planar one. The height is not
  in the odometry: the 3-D filters follow it along the IMU attitude
  (:func:`slam.models3d.motion_model3`). Over the smooth relief alone that misses at most
  about 1e-4 m per 0.1 m step (sin vs tan of the slope, the mean of two attitude readings
  against the chord); the wobble makes the miss a random walk of ``chassis_wobble_rad * d``
  per step of length ``d`` (in the long run, with the mean of two readings), which is the
  height process noise of the 3-D filters with ``z_std_per_m = chassis_wobble_rad``. The
  default wobble is :data:`slam.models3d.DEFAULT_Z_STD_PER_M`, so the log is drawn from the
  filters' default model, as the planar scenarios are drawn from ``SensorNoise``.
* IMU: roll and pitch with ``imu_rp_rad`` noise; yaw integrated from the gyro
  (``gyro_rad_s`` noise), as :func:`~locmap.testing.make_synthetic_log`.
* Landmarks ``(L, 3)``: uniform over a square around the loop, ``0..landmark_height_m`` above
  the ground. Observations in the levelled base frame
  (:class:`~locmap.sensorlog.LandmarkObservations`): horizontal range, heading-relative
  bearing and elevation ``atan2(dz, range)``, with ``landmark_range_m``,
  ``landmark_bearing_rad`` and ``landmark_elevation_rad`` noise; ids known (or -1).

Same seed, same log, bit for bit; ``noiseless=True`` draws no noise at all.
"""

from __future__ import annotations

import numpy as np

from locmap.geometry import quat_from_rpy, wrap_angle
from locmap.sensorlog import LandmarkObservations, SensorLog, SensorNoise
from locmap.testing import synthetic_loop_motion, synthetic_proprioception
from slam.models3d import DEFAULT_Z_STD_PER_M

__all__ = [
    "surface_roll_pitch",
    "terrain_gradient",
    "terrain_height",
    "terrain_loop_log",
]

# (amplitude share, kx, ky, phase) of the relief's sinusoids: long swells plus shorter
# cross-ripples, so the path climbs and descends and tilts sideways on every lap
_WAVES = (
    (0.6, 1.0 / 7.0, 0.0, 0.0),
    (0.3, 1.0 / 4.3, 0.5 / 4.3, 1.0),
    (0.1, 1.0 / 2.9, -1.0 / 2.9, 2.0),
)
# ...the first one multiplied by cos(y / 9) (a checkerboard of hills rather than ridges)
_Y_SWELL = 1.0 / 9.0


def terrain_height(x, y, relief_m: float = 1.0) -> np.ndarray:
    """Ground height ``f(x, y)`` of the scenario, shape of the broadcast inputs.

    Parameters
    ----------
    x, y : array_like
        World coordinates in metres.
    relief_m : float
        Sum of the sinusoids' amplitudes: ``|f| <= relief_m``; 0 gives flat ground.
    """
    x, y = np.asarray(x, dtype=float), np.asarray(y, dtype=float)
    (a0, k0, _, p0), *rest = _WAVES
    z = a0 * np.sin(k0 * x + p0) * np.cos(_Y_SWELL * y)
    for a, kx, ky, p in rest:
        z = z + a * np.sin(kx * x + ky * y + p)
    return relief_m * z


def terrain_gradient(x, y, relief_m: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    """``(df/dx, df/dy)`` of :func:`terrain_height`, each the broadcast shape of the inputs."""
    x, y = np.asarray(x, dtype=float), np.asarray(y, dtype=float)
    (a0, k0, _, p0), *rest = _WAVES
    gx = a0 * k0 * np.cos(k0 * x + p0) * np.cos(_Y_SWELL * y)
    gy = -a0 * _Y_SWELL * np.sin(k0 * x + p0) * np.sin(_Y_SWELL * y)
    for a, kx, ky, p in rest:
        c = a * np.cos(kx * x + ky * y + p)
        gx = gx + kx * c
        gy = gy + ky * c
    return relief_m * gx, relief_m * gy


def surface_roll_pitch(x, y, yaw, relief_m: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    """Roll and pitch of a base with heading ``yaw`` whose z axis is the surface normal.

    With ``R = Rz(yaw) Ry(pitch) Rx(roll)`` (:func:`~locmap.geometry.quat_from_rpy`), the base
    z axis ``R e_z`` equals the unit normal ``(-fx, -fy, 1) / |.|``: pitch is negative (nose
    up) driving uphill, roll positive when the ground falls away to the right.

    Returns
    -------
    roll, pitch : ndarray
        Radians, the broadcast shape of the inputs.
    """
    gx, gy = terrain_gradient(x, y, relief_m)
    c, s = np.cos(yaw), np.sin(yaw)
    norm = np.sqrt(1.0 + gx * gx + gy * gy)
    n_fwd = -(gx * c + gy * s) / norm
    n_left = -(-gx * s + gy * c) / norm
    n_up = 1.0 / norm
    # R e_z = Rz(yaw) (sin p cos r, -sin r, cos p cos r)
    roll = -np.arcsin(np.clip(n_left, -1.0, 1.0))
    pitch = np.arctan2(n_fwd, n_up)
    return roll, pitch


def terrain_loop_log(
    seed: int | None = 0,
    *,
    n_steps: int = 300,
    dt: float = 0.1,
    speed_m_s: float = 1.0,
    radius_m: float = 8.0,
    n_landmarks: int = 40,
    max_range_m: float = 8.0,
    min_range_m: float = 0.5,
    fov_rad: float = np.pi,
    relief_m: float = 1.0,
    landmark_height_m: float = 2.0,
    chassis_wobble_rad: float | None = None,
    known_association: bool = True,
    observe_at_start: bool = True,
    noise: SensorNoise | None = None,
    noiseless: bool = False,
) -> SensorLog:
    """A format-2 SensorLog of a rover driving a loop over :func:`terrain_height`.

    Parameters
    ----------
    seed : int or None
        Fixes the landmarks and all noise (the relief is fixed). Same seed, same log.
    n_steps : int
        Number of steps (the first has zero odometry); 503 close one lap at the defaults.
    dt : float
        Seconds per step.
    speed_m_s, radius_m : float
        Forward (horizontal) speed and loop radius; the loop starts at ``(0, -radius_m)``
        heading east, its turn rate wobbling by +-50 % as in
        :func:`~locmap.testing.make_synthetic_log`.
    n_landmarks : int
        Point landmarks ``L``, uniform over a square of half-width
        ``radius_m + max_range_m / 2`` around the loop.
    max_range_m, min_range_m, fov_rad : float
        The sensor sees landmarks at horizontal range in ``[min_range_m, max_range_m]`` and
        ``|bearing| <= fov_rad / 2``.
    relief_m : float
        Amplitude of the relief (:func:`terrain_height`); 0 gives flat ground.
    landmark_height_m : float
        Landmarks stand ``uniform(0, landmark_height_m)`` above the ground.
    chassis_wobble_rad : float, optional
        Standard deviation of the chassis' roll and pitch about the surface attitude, drawn
        independently per step (part of the truth, not sensor noise). None:
        :data:`~slam.models3d.DEFAULT_Z_STD_PER_M`, or 0 with ``noiseless``.
    known_association : bool
        Give each observation its landmark id, or -1 (unknown).
    observe_at_start : bool
        Observe landmarks at step 0 (from the exactly known start); False starts the
        observations after the first move, as the PythonRobotics scenarios.
    noise : SensorNoise, optional
        Default ``SensorNoise()``; every measurement is drawn from it.
    noiseless : bool
        Draw no noise at all (measurements equal the truth) and, unless
        ``chassis_wobble_rad`` is given, no wobble: for convergence tests.

    Returns
    -------
    SensorLog
        ``world_id`` ``"terrain-loop"``, ``world_landmarks (L, 3)``, landmark elevations.
    """
    if n_steps < 2:
        raise ValueError("n_steps must be >= 2")
    rng = np.random.default_rng(seed)
    noise = noise or SensorNoise()
    gain = 0.0 if noiseless else 1.0
    if chassis_wobble_rad is None:
        chassis_wobble_rad = 0.0 if noiseless else DEFAULT_Z_STD_PER_M
    t = np.arange(n_steps) * dt

    # true planar motion (as make_synthetic_log), on the ground
    omega, u_true, poses = synthetic_loop_motion(n_steps, dt, speed_m_s, radius_m)
    x, y, yaw = poses.T
    z = terrain_height(x, y, relief_m)
    roll, pitch = surface_roll_pitch(x, y, yaw, relief_m)
    wobble = chassis_wobble_rad * rng.standard_normal((2, n_steps))
    wobble[:, 0] = 0.0  # the start attitude is the surface's
    roll, pitch = roll + wobble[0], pitch + wobble[1]
    quat = quat_from_rpy(roll, pitch, yaw)

    # odometry: the horizontal increment; IMU: attitude and integrated gyro yaw
    odom, gyro, imu_rpy = synthetic_proprioception(
        u_true, omega, roll, pitch, yaw, noise, gain, rng, dt
    )

    # landmarks on / above the ground, seen in the levelled base frame
    half = radius_m + max_range_m * 0.5
    lm_xy = rng.uniform(-half, half, size=(n_landmarks, 2))
    lm_up = rng.uniform(0.0, landmark_height_m, size=n_landmarks)
    world_lm = np.column_stack([lm_xy, terrain_height(lm_xy[:, 0], lm_xy[:, 1], relief_m) + lm_up])
    d = world_lm[None, :, :] - np.column_stack([x, y, z])[:, None, :]
    r_true = np.hypot(d[..., 0], d[..., 1])
    b_true = wrap_angle(np.arctan2(d[..., 1], d[..., 0]) - yaw[:, None])
    e_true = np.arctan2(d[..., 2], r_true)
    visible = (r_true >= min_range_m) & (r_true <= max_range_m) & (np.abs(b_true) <= fov_rad / 2)
    if not observe_at_start:
        visible[0] = False
    si, li = np.nonzero(visible)  # row-major: sorted by step
    m = si.size
    ranges = np.abs(r_true[si, li] + gain * noise.landmark_range_m * rng.standard_normal(m))
    bearings = wrap_angle(
        b_true[si, li] + gain * noise.landmark_bearing_rad * rng.standard_normal(m)
    )
    elevations = e_true[si, li] + gain * noise.landmark_elevation_rad * rng.standard_normal(m)
    ids = li if known_association else np.full(m, -1)

    return SensorLog(
        t=t,
        truth_xyz=np.column_stack([x, y, z]),
        truth_quat_xyzw=quat,
        odom_delta=odom,
        imu_rpy=imu_rpy,
        imu_gyro=gyro,
        landmarks=LandmarkObservations(si, ranges, bearings, np.asarray(ids), elevations),
        world_landmarks=world_lm,
        world_id="terrain-loop",
        seed=seed,
        config={
            "generator": "slam.scenarios3d.terrain_loop_log",
            "n_steps": n_steps,
            "dt": dt,
            "speed_m_s": speed_m_s,
            "radius_m": radius_m,
            "n_landmarks": n_landmarks,
            "max_range_m": max_range_m,
            "min_range_m": min_range_m,
            "fov_rad": fov_rad,
            "relief_m": relief_m,
            "landmark_height_m": landmark_height_m,
            "chassis_wobble_rad": chassis_wobble_rad,
            "known_association": known_association,
            "observe_at_start": observe_at_start,
            "noiseless": noiseless,
        },
        noise=noise,
    )
