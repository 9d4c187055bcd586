"""Test helpers that other packages reuse: a synthetic SensorLog and conformance checkers.

:func:`make_synthetic_log` drives a loop through a field of point landmarks and radio
anchors with known noise (no depth frames), fast enough for unit tests;
:func:`check_localizer` checks the Localizer contract of DESIGN.md on any localizer.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from locmap.geometry import quat_from_rpy, se2_compose, wrap_angle
from locmap.localization import Localizer, make_localizer, run_localizer
from locmap.sensorlog import LandmarkObservations, SensorLog, SensorNoise
from locmap.trajectory import Trajectory

__all__ = [
    "LocalizerCheck",
    "check_localizer",
    "make_synthetic_log",
    "synthetic_loop_motion",
    "synthetic_proprioception",
]


def _terrain_z(x, y):
    return 0.3 * np.sin(x / 6.0) * np.cos(y / 9.0)


def synthetic_loop_motion(
    n_steps: int, dt: float, speed_m_s: float, radius_m: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The synthetic logs' true planar motion: forward steps with a wobbling turn rate.

    Returns
    -------
    omega : (N,) float64
        Turn rate, rad/s.
    u_true : (N, 3) float64
        True increments ``dx, dy, dyaw`` in the previous base frame (row 0 zero).
    poses : (N, 3) float64
        ``x, y, yaw``, starting at ``(0, -radius_m, 0)``.
    """
    t = np.arange(n_steps) * dt
    omega = speed_m_s / radius_m * (1.0 + 0.5 * np.sin(2 * np.pi * t / (n_steps * dt / 3)))
    u_true = np.column_stack([np.full(n_steps, speed_m_s * dt), np.zeros(n_steps), omega * dt])
    u_true[0] = 0.0
    poses = np.zeros((n_steps, 3))
    poses[0] = (0.0, -radius_m, 0.0)
    for i in range(1, n_steps):
        poses[i] = se2_compose(poses[i - 1], u_true[i])
    return omega, u_true, poses


def synthetic_proprioception(u_true, omega, roll, pitch, yaw, noise, gain: float, rng, dt: float):
    """Noisy odometry, gyro and IMU readings of a synthetic log, drawn in a fixed order.

    Parameters
    ----------
    u_true : (N, 3) float64
        True odometry increments.
    omega : (N,) float64
        True turn rate, rad/s.
    roll, pitch, yaw : (N,) float64
        True attitude.
    noise : SensorNoise
    gain : float
        1 for noisy readings, 0 for noiseless ones (the draws are made either way).
    rng : np.random.Generator
    dt : float

    Returns
    -------
    odom : (N, 3) float64
    gyro : (N, 3) float64
    imu_rpy : (N, 3) float64
    """
    odom = u_true + gain * noise.odom_std(u_true) * rng.standard_normal(u_true.shape)
    odom[0] = 0.0
    yaw_rate = np.concatenate([[0.0], omega[1:]])
    gyro = np.column_stack([np.zeros(len(omega)), np.zeros(len(omega)), yaw_rate])
    gyro = gyro + gain * noise.gyro_rad_s * rng.standard_normal(gyro.shape)
    n = len(omega)
    imu_rpy = np.column_stack(
        [
            roll + gain * noise.imu_rp_rad * rng.standard_normal(n),
            pitch + gain * noise.imu_rp_rad * rng.standard_normal(n),
            wrap_angle(yaw[0] + np.cumsum(gyro[:, 2] * dt) - gyro[0, 2] * dt),
        ]
    )
    return odom, gyro, imu_rpy


def make_synthetic_log(
    seed: int | None = 0,
    *,
    n_steps: int = 300,
    dt: float = 0.1,
    speed_m_s: float = 1.0,
    radius_m: float = 8.0,
    n_landmarks: int = 40,
    n_anchors: int = 6,
    max_range_m: float = 8.0,
    fov_rad: float = np.pi,
    known_association: bool = True,
    noise: SensorNoise | None = None,
    noiseless: bool = False,
) -> SensorLog:
    """A loop drive with landmarks, odometry noise and RSSI anchors, for tests.

    The rover drives at ``speed_m_s`` on a loop of radius about ``radius_m`` (the turn rate
    wobbles so that the path is not a perfect circle), over gently undulating ground.
    Every measurement is drawn from the model in ``noise`` (a :class:`SensorNoise`), so a
    consistent filter's NEES is chi-square distributed on this log.

    Parameters
    ----------
    seed : int or None
        Fixes the landmarks, anchors and all noise. Same seed, same log, bit for bit.
    n_steps : int
        Number of steps (the first has zero odometry).
    dt : float
        Seconds per step.
    speed_m_s, radius_m : float
        Forward speed and loop radius.
    n_landmarks : int
        Point landmarks scattered over a square around the loop.
    n_anchors : int
        Radio anchors at 2 m height on a ring around the loop; 0 for no RSSI. With anchors
        the log also holds a fingerprint survey on a 1 m grid (``survey_xy``,
        ``survey_rssi_dbm``), drawn from the same log-distance model.
    max_range_m, fov_rad : float
        The landmark sensor sees landmarks within this range and field of view.
    known_association : bool
        Give each observation its landmark id, or -1 (unknown).
    noise : SensorNoise, optional
    noiseless : bool
        Draw no noise at all (measurements equal the truth): for convergence tests.

    Returns
    -------
    SensorLog
    """
    if n_steps < 2:
        raise ValueError("n_steps must be >= 2")
    rng = np.random.default_rng(seed)
    noise = noise or SensorNoise()
    gain = 0.0 if noiseless else 1.0
    t = np.arange(n_steps) * dt

    # true motion: forward steps with a wobbling turn rate
    omega, u_true, poses = synthetic_loop_motion(n_steps, dt, speed_m_s, radius_m)
    x, y, yaw = poses.T
    z = _terrain_z(x, y)
    # attitude from the terrain slope, roll about the heading, pitch nose-up positive down-slope
    gx = 0.3 / 6.0 * np.cos(x / 6.0) * np.cos(y / 9.0)
    gy = -0.3 / 9.0 * np.sin(x / 6.0) * np.sin(y / 9.0)
    pitch = -np.arctan(gx * np.cos(yaw) + gy * np.sin(yaw))
    roll = np.arctan(-gx * np.sin(yaw) + gy * np.cos(yaw))
    quat = quat_from_rpy(roll, pitch, yaw)

    # odometry from the noise model, gyro and IMU
    odom, gyro, imu_rpy = synthetic_proprioception(
        u_true, omega, roll, pitch, yaw, noise, gain, rng, dt
    )

    # landmarks
    half = radius_m + max_range_m * 0.5
    world_lm = rng.uniform(-half, half, size=(n_landmarks, 2))
    steps, ranges, bearings, ids = [], [], [], []
    if n_landmarks:
        dxy = world_lm[None, :, :] - poses[:, None, :2]
        rng_true = np.linalg.norm(dxy, axis=2)
        brg_true = wrap_angle(np.arctan2(dxy[..., 1], dxy[..., 0]) - yaw[:, None])
        visible = (rng_true <= max_range_m) & (np.abs(brg_true) <= fov_rad / 2)
        si, li = np.nonzero(visible)  # row-major: sorted by step
        steps = si
        ranges = rng_true[si, li] + gain * noise.landmark_range_m * rng.standard_normal(si.size)
        ranges = np.abs(ranges)
        bearings = wrap_angle(
            brg_true[si, li] + gain * noise.landmark_bearing_rad * rng.standard_normal(si.size)
        )
        ids = li if known_association else np.full(si.size, -1)
    landmarks = LandmarkObservations(np.asarray(steps), ranges, bearings, np.asarray(ids))

    rssi = anchors = survey_xy = survey_rssi = None
    if n_anchors:
        ang = np.linspace(0, 2 * np.pi, n_anchors, endpoint=False) + 0.3
        anchors = np.column_stack(
            [1.3 * radius_m * np.cos(ang), 1.3 * radius_m * np.sin(ang), np.full(n_anchors, 2.0)]
        )
        pos = np.column_stack([x, y, z])
        d = np.linalg.norm(pos[:, None, :] - anchors[None], axis=2)
        rssi = _log_distance_dbm(d) + gain * noise.rssi_db * rng.standard_normal(d.shape)
        rssi[rssi < -95.0] = np.nan  # receiver sensitivity: not heard
        # fingerprint survey: a 1 m grid over the loop's square, ground height
        g = np.arange(-half, half + 1e-9, 1.0)
        gx, gy = np.meshgrid(g, g)
        survey_xy = np.column_stack([gx.ravel(), gy.ravel()])
        spos = np.column_stack([survey_xy, _terrain_z(survey_xy[:, 0], survey_xy[:, 1])])
        sd = np.linalg.norm(spos[:, None, :] - anchors[None], axis=2)
        survey_rssi = _log_distance_dbm(sd) + gain * noise.rssi_db * rng.standard_normal(sd.shape)
        survey_rssi[survey_rssi < -95.0] = np.nan

    return SensorLog(
        t=t,
        truth_xyz=np.column_stack([x, y, z]),
        truth_quat_xyzw=quat,
        odom_delta=odom,
        imu_rpy=imu_rpy,
        imu_gyro=gyro,
        landmarks=landmarks,
        world_landmarks=world_lm,
        rssi_dbm=rssi,
        rssi_anchors=anchors,
        survey_xy=survey_xy,
        survey_rssi_dbm=survey_rssi,
        world_id="synthetic-loop",
        seed=seed,
        config={
            "generator": "locmap.testing.make_synthetic_log",
            "n_steps": n_steps,
            "dt": dt,
            "speed_m_s": speed_m_s,
            "radius_m": radius_m,
            "n_landmarks": n_landmarks,
            "n_anchors": n_anchors,
            "max_range_m": max_range_m,
            "fov_rad": fov_rad,
            "known_association": known_association,
            "noiseless": noiseless,
        },
        noise=noise,
    )


def _log_distance_dbm(d_m, p0_dbm: float = -40.0, exponent: float = 2.5) -> np.ndarray:
    """Log-distance path loss: ``p0 - 10 n log10(d / 1 m)``, distances clipped at 0.1 m."""
    return p0_dbm - 10.0 * exponent * np.log10(np.maximum(d_m, 0.1))


class LocalizerCheck(dict):
    """Result of :func:`check_localizer` (a dict: name, n_steps, ate_m, uses_truth)."""


def _scramble_truth(log: SensorLog, seed: int) -> SensorLog:
    """A copy of ``log`` whose truth after step 0 is replaced by random poses."""
    rng = np.random.default_rng(seed)
    n = log.n_steps
    xyz = log.truth_xyz.copy()
    xyz[1:] = rng.uniform(-100, 100, size=(n - 1, 3))
    q = rng.standard_normal((n, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    q[0] = log.truth_quat_xyzw[0]
    return SensorLog(
        t=log.t,
        truth_xyz=xyz,
        truth_quat_xyzw=q,
        odom_delta=log.odom_delta,
        imu_rpy=log.imu_rpy,
        imu_gyro=log.imu_gyro,
        landmarks=log.landmarks,
        world_landmarks=rng.uniform(-100, 100, size=log.world_landmarks.shape),
        rssi_dbm=log.rssi_dbm,
        rssi_anchors=log.rssi_anchors,
        survey_xy=log.survey_xy,
        survey_rssi_dbm=log.survey_rssi_dbm,
        frames=log.frames,
        world_id=log.world_id,
        seed=log.seed,
        config=log.config,
        noise=log.noise,
    )


def check_localizer(
    localizer: str | Localizer | Callable[[], Localizer],
    log: SensorLog | None = None,
    *,
    seed: int = 0,
) -> LocalizerCheck:
    """Check that a localizer keeps the contract of DESIGN.md; raise AssertionError if not.

    Checked: the protocol's attributes and methods; one pose per step at the log's
    timestamps; finite poses; symmetric positive semi-definite covariances; the same seed
    gives the same result (twice on one instance through ``reset``, and on a fresh
    instance when a name or factory is given); a localizer with ``uses_truth = False``
    gives the same result when the log's truth is scrambled (it reads no truth).

    Parameters
    ----------
    localizer : str, Localizer or callable
        A registered name, an instance, or a zero-argument factory.
    log : SensorLog, optional
        Defaults to a short :func:`make_synthetic_log`.
    seed : int

    Returns
    -------
    LocalizerCheck
    """
    log = log if log is not None else make_synthetic_log(seed=1, n_steps=120)
    if isinstance(localizer, str):
        name = localizer

        def factory():
            return make_localizer(name, log=log)
    elif isinstance(localizer, type) or (
        callable(localizer) and not isinstance(localizer, Localizer)
    ):
        factory = localizer  # a class or factory: a runtime Protocol check would accept a class
    elif isinstance(localizer, Localizer):
        factory = None
    else:
        raise AssertionError(f"check_localizer: {localizer!r} is not a name, localizer or factory")
    inst = factory() if factory is not None else localizer
    label = getattr(inst, "name", repr(inst))

    def fail(msg: str):
        raise AssertionError(f"check_localizer({label!r}): {msg}")

    if not isinstance(inst, Localizer):
        fail("does not implement reset/step/finalize with name and uses_truth")
    if not isinstance(inst.name, str) or not inst.name:
        fail("name must be a non-empty string")
    if not isinstance(inst.uses_truth, bool):
        fail("uses_truth must be a bool")

    traj, covs = run_localizer(log, inst, seed=seed, progress=False)
    n = log.n_steps
    if not isinstance(traj, Trajectory) or len(traj) != n:
        fail(f"expected a trajectory of {n} poses")
    if not np.array_equal(traj.t, log.t):
        fail("trajectory timestamps differ from the log's")
    if covs.shape != (n, 3, 3) or not np.all(np.isfinite(covs)):
        fail(f"covariances must be finite (N, 3, 3), got {covs.shape}")
    if not np.allclose(covs, np.swapaxes(covs, 1, 2), rtol=1e-9, atol=1e-12):
        fail("covariances are not symmetric")
    scale = np.maximum(np.abs(covs).max(axis=(1, 2)), 1e-300)
    if np.any(np.linalg.eigvalsh(covs).min(axis=1) < -1e-9 * scale - 1e-15):
        fail("covariances are not positive semi-definite")

    again, covs_again = run_localizer(log, inst, seed=seed, progress=False)
    if not (again.equals(traj) and np.array_equal(covs, covs_again)):
        fail("a second run with the same seed after reset() gave a different result")
    if factory is not None:
        fresh, covs_fresh = run_localizer(log, factory(), seed=seed, progress=False)
        if not (fresh.equals(traj) and np.array_equal(covs, covs_fresh)):
            fail("a fresh instance with the same seed gave a different result")
    if not inst.uses_truth:
        blind, covs_blind = run_localizer(
            _scramble_truth(log, seed + 1), inst, seed=seed, progress=False
        )
        if not (blind.equals(traj) and np.array_equal(covs, covs_blind)):
            fail("uses_truth is False but the result changes when the log's truth changes")

    from locmap.metrics import ate

    return LocalizerCheck(
        name=inst.name,
        n_steps=n,
        uses_truth=inst.uses_truth,
        ate_m=ate(traj, log.truth_trajectory()).rmse,
    )
