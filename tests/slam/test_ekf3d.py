"""EKF-SLAM in 3-D mode: dense references, noiseless convergence, 4-DoF NEES, association."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from filterpy.kalman import ExtendedKalmanFilter
from scipy.stats import chi2

from locmap.errors import ConfigError, InputError
from locmap.geometry import rpy_from_quat, wrap_angle
from locmap.localization import (
    LogStep,
    PoseEstimate,
    initial_estimate,
    iter_steps,
    make_localizer,
    run_localizer,
    run_localizer_full,
)
from locmap.metrics import chi2_bounds, nees
from locmap.sensorlog import SensorNoise
from locmap.testing import check_localizer
from slam.ekf import EKFSlam
from slam.ekf3d import gate_3dof, height_process_var
from slam.evaluate import landmark_errors
from slam.models3d import (
    DEFAULT_Z_STD_PER_M,
    inverse_observation3,
    motion_model3,
    observation_model3,
)
from slam.scenarios3d import terrain_loop_log


def _state3(k=6, seed=0):
    """A 3-D EKF with k landmarks and a fully correlated covariance."""
    rng = np.random.default_rng(seed)
    ekf = EKFSlam(noise=SensorNoise(), association="known")
    initial = PoseEstimate(1.0, -2.0, 0.4, np.diag([0.04, 0.03, 0.01]), z=0.5, z_var=0.02)
    ekf.reset(initial, three_d=True)
    r = rng.uniform(2, 10, k)
    b = rng.uniform(-3, 3, k)
    e = rng.uniform(-0.3, 0.3, k)
    ekf.add_landmarks(np.column_stack([r, b, e]), np.arange(k))
    ekf.predict([0.5, 0.05, 0.1], [0.05, -0.1])
    return ekf


def _step3(index, meas, ids, odom=(0.0, 0.0, 0.0), imu=(0.0, 0.0, 0.0)):
    meas = np.asarray(meas, float).reshape(-1, 3)
    return LogStep(
        index=index,
        t=0.1 * index,
        odom=np.asarray(odom, float),
        imu=np.asarray(imu, float),
        landmark_range_m=meas[:, 0],
        landmark_bearing_rad=meas[:, 1],
        landmark_id=np.asarray(ids, np.int64),
        landmark_elevation_rad=meas[:, 2],
    )


def _pose_run(log, ekf):
    """Run ``ekf`` over ``log``: the filter's pose (N, 4) and its full (N, 4, 4) covariance."""
    ekf.reset(initial_estimate(log))
    est = np.zeros((log.n_steps, 4))
    cov = np.zeros((log.n_steps, 4, 4))
    for i, st in enumerate(iter_steps(log)):
        ekf.step(st)
        est[i], cov[i] = ekf.mean[:4], ekf.pose_cov()
    return est, cov


def _truth4(log):
    return np.column_stack([log.truth_xyz, rpy_from_quat(log.truth_quat_xyzw)[:, 2]])


# -- the filter's algebra against dense references ------------------------------------------


def test_update_equals_filterpy_dense_ekf():
    ekf = _state3()
    x0, P0 = ekf.mean, ekf.cov
    j = 3
    s = slice(4 + 3 * j, 7 + 3 * j)
    z = observation_model3(x0[:4], x0[s])[0] + [0.07, -0.02, 0.01]
    ekf.update(j, z)

    n = x0.size
    ref = ExtendedKalmanFilter(dim_x=n, dim_z=3)
    ref.x, ref.P = x0.copy(), P0.copy()

    def H(x):
        _, Hx, Hl = observation_model3(x[:4], x[s])
        out = np.zeros((3, n))
        out[:, :4], out[:, s] = Hx, Hl
        return out

    ref.update(z, H, lambda x: observation_model3(x[:4], x[s])[0], R=ekf._R3)
    np.testing.assert_allclose(ekf.mean, ref.x, atol=1e-12)
    np.testing.assert_allclose(ekf.cov, ref.P, atol=1e-12)


def test_prediction_equals_dense_propagation():
    ekf = _state3()
    x0, P0 = ekf.mean, ekf.cov
    u, rp = np.array([0.3, -0.02, 0.05]), np.array([0.03, -0.08])
    ekf.predict(u, rp)
    new, F, G = motion_model3(x0[:4], u, rp)
    Ff = np.eye(x0.size)
    Ff[:4, :4] = F
    Gf = np.zeros((x0.size, 3))
    Gf[:4] = G
    ref = Ff @ P0 @ Ff.T + Gf @ SensorNoise().odom_cov(u) @ Gf.T
    ref[2, 2] += height_process_var(u, SensorNoise(), DEFAULT_Z_STD_PER_M)
    np.testing.assert_allclose(ekf.cov, ref, atol=1e-14)
    np.testing.assert_allclose(ekf.mean[:4], new, atol=1e-15)
    # the height's process noise: z_std_per_m per metre driven plus the IMU's share
    d2 = 0.3**2 + 0.02**2
    assert height_process_var(u, SensorNoise(), 0.02) == pytest.approx(
        (0.02**2 + SensorNoise().imu_rp_rad ** 2) * d2, rel=1e-12
    )


def test_new_landmark_gets_the_full_cross_covariance():
    ekf = _state3(k=3)
    x0, P0 = ekf.mean, ekf.cov
    z = np.array([[4.0, 0.3, 0.1], [6.0, -1.0, -0.2]])
    ekf.add_landmarks(z, [10, 11])
    n = x0.size
    _, Gx, Gz = inverse_observation3(x0[:4], z)
    J = np.zeros((n + 6, n + 6))
    J[:n, :n] = np.eye(n)
    big = np.zeros((n + 6, n + 6))
    big[:n, :n] = P0
    for b in range(2):
        s = slice(n + 3 * b, n + 3 * b + 3)
        J[s, :4] = Gx[b]
        J[s, s] = Gz[b]
        big[s, s] = ekf._R3
    np.testing.assert_allclose(ekf.cov, J @ big @ J.T, atol=1e-14)
    lms, ids = ekf.landmark_map()
    assert lms.shape == (5, 3) and ids.tolist() == [0, 1, 2, 10, 11]


def test_gates_keep_their_probability_at_3_dof():
    for p in (0.95, 1 - 1e-6):
        assert gate_3dof(chi2.ppf(p, 2)) == pytest.approx(chi2.ppf(p, 3), rel=1e-9)


# -- runs ---------------------------------------------------------------------------------


def test_noiseless_flat_run_is_exact():
    """On flat ground the height model is exact: the estimate is the truth to rounding."""
    log = terrain_loop_log(4, n_steps=300, relief_m=0.0, noiseless=True)
    ekf = EKFSlam(noise=log.noise)
    est, _ = _pose_run(log, ekf)
    err = est - _truth4(log)
    err[:, 3] = wrap_angle(err[:, 3])
    assert ekf.three_d and np.abs(err).max() < 1e-9
    lms, ids = ekf.landmark_map()
    np.testing.assert_allclose(lms, log.world_landmarks[ids], atol=1e-9)
    assert np.ptp(log.world_landmarks[:, 2]) > 1.0  # the landmarks' heights are estimated


@pytest.mark.parametrize("association", ["known", "nn", "jcbb"])
def test_noiseless_run_over_relief_converges_to_truth(association):
    """Over 1 m of relief the height model misses ~1e-4 m per step (sin vs tan of the slope):
    the estimate stays within a few mm of the truth, far inside the filter's own 1-2 cm."""
    log = terrain_loop_log(4, n_steps=400, noiseless=True, known_association=association == "known")
    ekf = EKFSlam(noise=log.noise, association=association)
    est, cov = _pose_run(log, ekf)
    err = est - _truth4(log)
    assert np.abs(err[:, :2]).max() < 1e-3
    assert np.abs(wrap_angle(err[:, 3])).max() < 2e-4
    assert np.abs(err[:, 2]).max() < 5e-3
    assert np.all(np.abs(err[1:, 2]) < 0.5 * np.sqrt(cov[1:, 2, 2]))
    lms, _ = ekf.landmark_map()
    d = np.linalg.norm(lms[:, None, :] - log.world_landmarks[None], axis=2)
    assert d.min(axis=1).max() < 5e-3  # every mapped landmark is at a true one
    observed = np.unique(terrain_loop_log(4, n_steps=400, noiseless=True).landmarks.id)
    assert np.all(d[:, observed].min(axis=0) < 5e-3)  # and every observed one is mapped
    assert ekf.n_landmarks == observed.size


def _nees_runs(runs: int, n_steps: int, first_seed: int) -> np.ndarray:
    out = np.zeros((runs, n_steps - 1))
    for r in range(runs):
        log = terrain_loop_log(first_seed + r, n_steps=n_steps)
        est, cov = _pose_run(log, EKFSlam(noise=log.noise))
        out[r] = nees((est - _truth4(log))[1:], cov[1:], angle_indices=(3,))
    return out


def _check_nees(per_run: np.ndarray, inside: float) -> None:
    """The run-averaged NEES: its mean over the steps inside the chi-square(4) bounds of the
    mean of ``runs`` variables, and at least ``inside`` of the steps. The steps of one run are
    strongly correlated, so the fraction is a weak check (over seeds, 0.72-0.99 of the steps
    of 50 runs of 150 steps lie inside, while the mean ranged 3.5-4.2 in [3.25, 4.82])."""
    runs = per_run.shape[0]
    lo, hi = chi2_bounds(4, runs)
    per_step = per_run.mean(axis=0)
    assert lo <= per_step.mean() <= hi, (per_step.mean(), lo, hi)
    assert np.mean((per_step >= lo) & (per_step <= hi)) >= inside


def test_pose_nees_over_10_runs_lies_in_chi2_bounds():
    """4-DoF (x, y, z, yaw) NEES with the filter's full pose covariance: 10 runs, 100 steps."""
    _check_nees(_nees_runs(10, 100, 300), 0.7)


@pytest.mark.slow
def test_pose_nees_over_50_runs_lies_in_chi2_bounds():
    """As the 10-run test, 50 runs of 150 steps (the issue's Monte-Carlo check)."""
    _check_nees(_nees_runs(50, 150, 100), 0.6)


def test_noisy_run_gives_height_and_its_variance():
    log = terrain_loop_log(11, n_steps=300)
    traj, covs, z_var = run_localizer_full(log, EKFSlam(noise=log.noise))
    assert z_var is not None and z_var.shape == (log.n_steps,) and np.all(z_var[1:] > 0)
    dz = traj.xyz[:, 2] - log.truth_xyz[:, 2]
    assert np.sqrt(np.mean(dz**2)) < 0.03
    np.testing.assert_allclose(
        rpy_from_quat(traj.quat_xyzw)[:, :2], log.imu_rpy[:, :2], atol=1e-9
    )  # roll and pitch are the IMU's
    assert covs.shape == (log.n_steps, 3, 3)


def test_check_localizer_on_a_3d_log():
    log = terrain_loop_log(1, n_steps=80)
    assert check_localizer("ekf-slam", log)["ate_m"] < 0.1
    unknown = terrain_loop_log(1, n_steps=80, known_association=False)
    res = check_localizer(
        lambda: make_localizer("ekf-slam", log=unknown, association="jcbb"), unknown
    )
    assert res["ate_m"] < 0.1


@pytest.mark.parametrize("association", ["nn", "jcbb"])
def test_unknown_association_in_3d(association):
    log = terrain_loop_log(7, n_steps=400, known_association=False)
    ekf = EKFSlam(noise=log.noise, association=association)
    traj, _ = run_localizer(log, ekf)
    observed = np.unique(terrain_loop_log(7, n_steps=400).landmarks.id)
    lms = ekf.landmark_map()[0]
    m = landmark_errors(lms[:, :2], log.world_landmarks[observed, :2], match_radius_m=0.5)
    assert m.n_matched == observed.size
    assert m.spurious_fraction <= 0.1
    d = np.linalg.norm(lms[:, None, :] - log.world_landmarks[None, observed], axis=2)
    assert np.median(d.min(axis=1)) < 0.2  # in 3-D too
    assert np.sqrt(np.mean((traj.xyz[:, 2] - log.truth_xyz[:, 2]) ** 2)) < 0.05


def test_elevation_separates_landmarks_stacked_at_one_place():
    """Two landmarks 1 m apart in height at one x, y: planar gating would merge them."""
    ekf = EKFSlam(association="nn")
    ekf.reset(PoseEstimate(0, 0, 0, np.diag([1e-4, 1e-4, 1e-6]), z=0.0, z_var=1e-4))
    meas = np.array([[5.0, 0.3, np.arctan2(0.2, 5.0)], [5.0, 0.3, np.arctan2(1.2, 5.0)]])
    ekf.step(_step3(0, meas, [-1, -1]))
    assert ekf.n_landmarks == 2
    ekf.step(_step3(1, meas[::-1], [-1, -1], odom=(0.1, 0.0, 0.0)))
    assert ekf.n_landmarks == 2
    np.testing.assert_allclose(np.sort(ekf.landmark_map()[0][:, 2]), [0.2, 1.2], atol=0.05)


# -- the planar mode and bad input -----------------------------------------------------------


def test_planar_log_stays_planar_and_mixing_modes_is_an_input_error():
    log3 = terrain_loop_log(2, n_steps=60)
    flat = dataclasses.replace(log3.landmarks, elevation_rad=None)
    log2 = dataclasses.replace(log3, landmarks=flat)
    ekf = EKFSlam(noise=log2.noise)
    traj, _, z_var = run_localizer_full(log2, ekf)
    assert ekf.three_d is False and z_var is None and ekf.mean.size == 3 + 2 * ekf.n_landmarks
    np.testing.assert_array_equal(traj.xyz[:, 2], 0.0)
    steps = list(iter_steps(log3))
    with pytest.raises(InputError, match="planar run"):
        ekf.step(steps[5])
    ekf3 = EKFSlam(noise=log3.noise)
    ekf3.reset(initial_estimate(log3))
    ekf3.step(steps[0])
    with pytest.raises(InputError, match="3-D mode"):
        ekf3.step(dataclasses.replace(steps[1], landmark_elevation_rad=None))


@pytest.mark.parametrize(
    ("elev", "match"),
    [
        ([np.nan, 0.1], r"landmark_elevation_rad\[0\]"),
        ([0.1], "landmark_elevation_rad has 1 values for 2"),
    ],
)
def test_bad_elevations_are_rejected(elev, match):
    ekf = EKFSlam()
    ekf.reset(PoseEstimate(0, 0, 0, np.zeros((3, 3)), z=0.0, z_var=0.0))
    st = _step3(3, [[3.0, 0.1, 0.0], [4.0, 0.2, 0.0]], [0, 1])
    with pytest.raises(InputError, match="step 3: " + match):
        ekf.step(dataclasses.replace(st, landmark_elevation_rad=np.array(elev)))


def test_range_zero_rows_drop_their_elevation_too():
    ekf = EKFSlam()
    ekf.reset(PoseEstimate(0, 0, 0, np.diag([0.01, 0.01, 0.001]), z=1.0, z_var=0.0))
    ekf.step(_step3(0, [[0.0, 0.1, 0.5], [4.0, 0.0, np.arctan2(1.0, 4.0)]], [0, 1]))
    lms, ids = ekf.landmark_map()
    assert ids.tolist() == [1]
    np.testing.assert_allclose(lms[0], [4.0, 0.0, 2.0], atol=1e-12)


@pytest.mark.parametrize(
    "params", [{"z_std_per_m": -0.1}, {"z_std_per_m": np.nan}, {"z_std_per_m": "x"}]
)
def test_bad_height_noise_is_a_config_error(params):
    with pytest.raises(ConfigError, match="z_std_per_m"):
        make_localizer("ekf-slam", **params)


def test_zero_elevation_noise_is_a_config_error_in_3d_mode():
    ekf = EKFSlam(noise={"landmark_elevation_rad": 0.0})
    with pytest.raises(ConfigError, match="landmark_elevation_rad"):
        ekf.reset(PoseEstimate(0, 0, 0, np.zeros((3, 3))), three_d=True)
