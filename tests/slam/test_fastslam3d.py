"""FastSLAM 1.0 / 2.0 with height: the 4-D proposal, convergence, z accuracy, the mode switch."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.stats import chi2

from locmap.errors import ConfigError, InputError
from locmap.geometry import yaw_from_quat
from locmap.localization import LogStep, PoseEstimate, run_localizer_full
from locmap.metrics import ate
from locmap.sensorlog import SensorNoise
from locmap.testing import check_localizer
from slam.association import DEFAULT_GATE, DEFAULT_NEW_THRESHOLD
from slam.fastslam import FastSLAM1, FastSLAM2
from slam.fastslam3d import HeightMode
from slam.models3d import motion_model3, observation_model3
from slam.scenarios3d import terrain_loop_log

#: a tiny noise model for noiseless logs (the particles sample from it)
TINY = SensorNoise(
    odom_xy_per_m=1e-5,
    odom_yaw_per_rad=1e-5,
    odom_yaw_per_m=1e-5,
    odom_floor_m=1e-6,
    odom_floor_rad=1e-6,
    imu_rp_rad=1e-6,
    landmark_range_m=1e-4,
    landmark_bearing_rad=1e-5,
    # the scenario's height along the IMU attitude misses up to 3e-4 m per step (its model
    # error, not noise): elevations that resolve 1e-3 m at 5 m are what the data warrant
    landmark_elevation_rad=2e-4,
)


def _step(index, z, ids, odom=(0.0, 0.0, 0.0), rp=(0.0, 0.0)):
    z = np.asarray(z, float).reshape(-1, 3)
    return LogStep(
        index=index,
        t=0.1 * index,
        odom=np.asarray(odom, float),
        imu=np.array([rp[0], rp[1], 0.0]),
        landmark_range_m=z[:, 0],
        landmark_bearing_rad=z[:, 1],
        landmark_id=np.asarray(ids, np.int64),
        landmark_elevation_rad=z[:, 2],
    )


def _odometry_height(log) -> np.ndarray:
    """Height (N,) integrated from the odometry along the IMU attitude (no landmarks)."""
    rp = log.imu_rpy[:, :2]
    mid = np.vstack([rp[:1], 0.5 * (rp[1:] + rp[:-1])])
    d = log.odom_delta
    dz = -np.sin(mid[:, 1]) * d[:, 0] + np.cos(mid[:, 1]) * np.sin(mid[:, 0]) * d[:, 1]
    dz[0] = 0.0
    return log.truth_xyz[0, 2] + np.cumsum(dz)


def _z_rmse(z, log) -> float:
    return float(np.sqrt(np.mean((z - log.truth_xyz[:, 2]) ** 2)))


@pytest.fixture(scope="module")
def short3d():
    return terrain_loop_log(1, n_steps=100)


@pytest.mark.parametrize("cls", [FastSLAM1, FastSLAM2])
def test_check_localizer_in_3d(cls, short3d):
    assert check_localizer(lambda: cls(noise=short3d.noise, n_particles=20), short3d)["ate_m"] < 0.1


@pytest.mark.parametrize("cls", [FastSLAM1, FastSLAM2])
@pytest.mark.parametrize("association", ["known", "nn"])
def test_noiseless_3d_run_converges_to_truth(cls, association):
    log = terrain_loop_log(5, n_steps=150, noiseless=True, known_association=association == "known")
    # a height process noise of 1e-3 m per 0.1 m step covers the model's miss
    fs = cls(noise=TINY, n_particles=20, association=association, z_std_per_m=0.01)
    traj, _, z_var = run_localizer_full(log, fs, seed=0, progress=False)
    assert fs.has_height and fs.poses.shape == (20, 4)
    assert ate(traj, log.truth_trajectory()).rmse < 1e-3
    assert _z_rmse(traj.xyz[:, 2], log) < 1e-3
    assert z_var is not None and np.all(z_var >= 0) and np.all(np.isfinite(z_var))
    yaw = traj.yaw
    np.testing.assert_allclose(yaw, yaw_from_quat(log.truth_quat_xyzw), atol=1e-3)
    lms, _ = fs.landmark_map()
    # x, y, z of every landmark seen, once each
    seen = np.unique(terrain_loop_log(5, n_steps=150, noiseless=True).landmarks.id)
    d = np.linalg.norm(lms[:, None, :] - log.world_landmarks[None, seen], axis=2)
    assert lms.shape == (seen.size, 3) and d.min(axis=1).max() < 2e-3
    assert np.unique(d.argmin(axis=1)).size == seen.size


def test_noiseless_landmark_heights_converge():
    log = terrain_loop_log(3, n_steps=120, noiseless=True)
    fs = FastSLAM2(noise=TINY, n_particles=10, z_std_per_m=0.01)
    run_localizer_full(log, fs, seed=1, progress=False)
    mu, _, ids = fs.particle_map(0)
    np.testing.assert_allclose(mu, log.world_landmarks[ids], atol=2e-3)


@pytest.mark.parametrize("cls", [FastSLAM1, FastSLAM2])
def test_height_on_the_scenario(cls):
    log = terrain_loop_log(2, n_steps=300)
    traj, _, _ = run_localizer_full(log, cls(noise=log.noise, n_particles=50), seed=0)
    assert _z_rmse(traj.xyz[:, 2], log) < 0.03
    assert ate(traj, log.truth_trajectory()).rmse < 0.15


@pytest.mark.parametrize("cls", [FastSLAM1, FastSLAM2])
def test_landmarks_correct_the_odometry_height(cls):
    """The chassis attitude is not the path's slope (bumps, turns): a pitch error of
    0.01 +- 0.01 rad that the IMU cannot tell from slope makes the odometry-only height drift
    by 0.30 m RMS over the 50 m lap; the elevations (and the loop's closure) hold FastSLAM's
    height to well below that (0.10 m for 1.0, 0.08 m for 2.0; EKF-SLAM 0.08 m)."""
    log = terrain_loop_log(2, n_steps=503)
    t = np.arange(log.n_steps)
    log.imu_rpy[:, 1] += 0.01 + 0.01 * np.sin(2 * np.pi * t / 80)
    odo = _z_rmse(_odometry_height(log), log)
    assert odo > 0.25
    traj, _, _ = run_localizer_full(log, cls(noise=log.noise, n_particles=50), seed=0)
    assert _z_rmse(traj.xyz[:, 2], log) < 0.5 * odo


def test_estimate_is_the_weighted_particle_mean_and_covariance():
    fs = FastSLAM1(noise=SensorNoise(), n_particles=50)
    fs.reset(PoseEstimate(0, 0, 0, np.diag([0.1, 0.1, 0.01]), z=0.5, z_var=0.04), seed=0)
    lms = np.array([[4.0, 1.0, 1.0], [3.0, -2.0, 0.0], [6.0, 2.0, 2.0]])
    fs.step(_step(0, observation_model3(np.array([0, 0, 0.5, 0]), lms)[0], [0, 1, 2]))
    z = observation_model3(np.array([0.3, 0.0, 0.52, 0.05]), lms)[0]
    est = fs.step(_step(1, z, [0, 1, 2], odom=(0.3, 0.0, 0.05), rp=(0.02, -0.05)))
    p, w = fs.poses, fs.weights
    assert p.shape == (50, 4) and est.z is not None
    mean = w @ p
    assert est.x == pytest.approx(mean[0]) and est.z == pytest.approx(mean[2])
    d = p - mean
    assert est.z_var == pytest.approx(w @ d[:, 2] ** 2)
    assert est.cov[0, 1] == pytest.approx(w @ (d[:, 0] * d[:, 1]))
    # the initial height's spread was drawn from z_var
    fs.reset(PoseEstimate(0, 0, 0, np.zeros((3, 3)), z=0.5, z_var=0.04), seed=0)
    fs.step(_step(0, np.zeros((0, 3)), []))
    assert 0.15 < fs.poses[:, 2].std() < 0.25 and abs(fs.poses[:, 2].mean() - 0.5) < 0.1


def test_fastslam2_samples_from_the_4d_measurement_proposal():
    """All particles share one pose and map: the drawn poses must follow the analytic
    proposal, the Kalman update of the motion prediction N(motion_model3, G Q G^T + the
    height process noise) with the stacked range-bearing-elevation observations."""
    noise = SensorNoise(
        odom_xy_per_m=0.2,
        odom_yaw_per_rad=0.2,
        odom_yaw_per_m=0.05,
        landmark_range_m=0.05,
        landmark_bearing_rad=0.01,
        landmark_elevation_rad=0.01,
    )
    m, z_std = 4000, 0.3
    fs = FastSLAM2(
        noise=noise, n_particles=m, association="known", resample_threshold=0.0, z_std_per_m=z_std
    )
    fs.reset(PoseEstimate(0, 0, 0, np.zeros((3, 3)), z=0.0, z_var=0.0), seed=1)
    lms = np.array([[5.0, 1.0, 1.0], [3.0, -4.0, -0.5]])
    fs.step(_step(0, observation_model3(np.zeros(4), lms)[0], [0, 1]))
    mu_l, cov_l, _ = fs.particle_map(0)
    u, rp = np.array([0.5, 0.0, 0.1]), np.array([0.05, -0.1])
    z = observation_model3(np.array([0.52, 0.01, 0.1, 0.09]), lms)[0]
    fs.step(_step(1, z, [0, 1], odom=u, rp=rp))

    pred, _, G = motion_model3(np.zeros(4), u, 0.5 * rp)  # the attitude: mean of 0 and rp
    S = G @ noise.odom_cov(u) @ G.T
    S[2, 2] += (z_std**2 + noise.imu_rp_rad**2) * 0.25
    zhat, Hx, Hl = observation_model3(pred, mu_l)
    H = Hx.reshape(6, 4)
    Q = np.zeros((6, 6))
    for j in range(2):
        Q[3 * j : 3 * j + 3, 3 * j : 3 * j + 3] = Hl[j] @ cov_l[j] @ Hl[j].T + fs._R
    L = H @ S @ H.T + Q
    K = S @ H.T @ np.linalg.inv(L)
    mean = pred + K @ (z - zhat).ravel()
    cov = (np.eye(4) - K @ H) @ S

    poses = fs.poses
    sd = np.sqrt(np.diag(cov))
    assert np.all(np.abs(poses.mean(axis=0) - mean) < 5 * sd / np.sqrt(m))
    np.testing.assert_allclose(np.diag(np.cov(poses.T)), np.diag(cov), rtol=0.1)
    assert np.all(np.diag(cov) < 0.9 * np.diag(S))  # the measurement did narrow it
    assert cov[2, 2] < 0.5 * S[2, 2]  # the height most of all


def test_fastslam2_4d_information_and_covariance_forms_agree():
    rng = np.random.default_rng(0)
    fs = FastSLAM2(noise=SensorNoise(), n_particles=30, association="known")
    fs.reset(PoseEstimate(0, 0, 0, np.diag([0.05, 0.05, 0.01]), z=0.0, z_var=0.01), seed=2)
    lms = np.column_stack([rng.uniform(-8, 8, (6, 2)), rng.uniform(-1, 2, 6)])
    fs.step(_step(0, observation_model3(np.zeros(4), lms)[0], range(6)))
    u, rp = np.array([0.3, 0.02, 0.05]), np.array([0.03, -0.02])
    mu_x, Sx = fs._mode.predict(fs.poses, u, rp)
    assert mu_x.shape == (30, 4) and Sx.shape == (30, 4, 4)
    z = observation_model3(np.array([0.31, 0.0, 0.02, 0.04]), lms[:4])[0]
    assign = np.tile([0, 1, 2, 3], (30, 1))
    assign[::3, 1] = -2  # some particles without a match for one observation
    results = []
    for info in (True, False):
        fs._logw = np.zeros(30)
        mu, post = fs._proposal(mu_x.copy(), Sx.copy(), z, assign, information=info)
        results.append((mu, post, fs._logw.copy()))
    for a, b in zip(*results):
        np.testing.assert_allclose(a, b, rtol=1e-8, atol=1e-12)


def test_3d_gates_keep_their_probability():
    mode = HeightMode(SensorNoise(), DEFAULT_GATE, DEFAULT_NEW_THRESHOLD, 0.02)
    assert mode.gate == pytest.approx(chi2.ppf(0.95, 3))
    assert mode.new_threshold == pytest.approx(chi2.ppf(1 - 1e-6, 3), rel=1e-6)


def test_motion_sampling_follows_the_height_model():
    mode = HeightMode(SensorNoise(), DEFAULT_GATE, DEFAULT_NEW_THRESHOLD, 0.05)
    u, rp = np.array([1.0, 0.0, 0.0]), np.array([0.0, -0.2])
    poses = np.zeros((20000, 4))
    new = mode.sample(poses, u, rp, np.random.default_rng(0))
    mean, Sx = mode.predict(poses[:1], u, rp)
    np.testing.assert_allclose(new.mean(axis=0), mean[0], atol=4e-3)
    sd = np.sqrt(np.diag(Sx[0]))
    # sampling error of a covariance entry: about sd_i sd_j / sqrt(N)
    assert np.all(np.abs(np.cov(new.T) - Sx[0]) < 5 * np.outer(sd, sd) / np.sqrt(poses.shape[0]))
    assert mean[0, 2] == pytest.approx(np.sin(0.2))


def test_mode_is_set_by_the_first_step():
    fs = FastSLAM1(noise=SensorNoise(), n_particles=5)
    fs.reset(PoseEstimate(0, 0, 0, np.zeros((3, 3))), seed=0)
    planar = LogStep(
        0, 0.0, np.zeros(3), np.zeros(3), np.array([4.0]), np.array([0.2]), np.array([0])
    )
    fs.step(planar)
    assert not fs.has_height and fs.poses.shape == (5, 3)
    with pytest.raises(InputError, match="the filter is planar"):
        fs.step(_step(1, [[4.0, 0.2, 0.1]], [0]))
    fs.reset(PoseEstimate(0, 0, 0, np.zeros((3, 3))), seed=0)
    fs.step(_step(0, [[4.0, 0.2, 0.1]], [0]))
    assert fs.has_height and fs.poses.shape == (5, 4)
    assert np.all(fs.poses[:, 2] == 0.0)  # no initial height given: 0
    with pytest.raises(InputError, match="landmark_elevation_rad is None"):
        fs.step(planar)


@pytest.mark.parametrize(
    "elev, match",
    [([np.nan], r"landmark_elevation_rad\[0\] = nan"), ([0.1, 0.2], "2 values for 1")],
)
def test_bad_elevations_are_rejected(elev, match):
    fs = FastSLAM2(noise=SensorNoise(), n_particles=5)
    fs.reset(PoseEstimate(0, 0, 0, np.zeros((3, 3))), seed=0)
    step = LogStep(
        3,
        0.3,
        np.zeros(3),
        np.zeros(3),
        np.array([4.0]),
        np.array([0.2]),
        np.array([0]),
        landmark_elevation_rad=np.array(elev),
    )
    with pytest.raises(InputError, match=match):
        fs.step(step)
    assert not fs.has_height  # a refused first step leaves the filter as it was


def test_bad_height_parameters_are_config_errors():
    for bad in (-0.1, np.inf, "x"):
        with pytest.raises(ConfigError, match="z_std_per_m"):
            FastSLAM1(z_std_per_m=bad)
    fs = FastSLAM1(noise=SensorNoise(landmark_elevation_rad=0.0), n_particles=3)
    with pytest.raises(ConfigError, match="landmark_elevation_rad"):
        fs.step(_step(0, [[4.0, 0.2, 0.1]], [0]))


def test_covariance_is_flagged_as_not_an_uncertainty():
    """The particle covariance collapses with the particles' common ancestry (mean NEES
    80-300 on the terrain loop, see slam.fastslam's notes): the flag tells mapping not to
    trust it."""
    assert FastSLAM1.covariance_is_uncertainty is False
    assert FastSLAM2.covariance_is_uncertainty is False
