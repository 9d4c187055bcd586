"""EKF-SLAM: against filterpy's dense EKF and dense Jacobian propagation, NEES, association."""

from __future__ import annotations

import numpy as np
import pytest
from filterpy.kalman import ExtendedKalmanFilter

from locmap.errors import ConfigError, InputError
from locmap.localization import LogStep, PoseEstimate, make_localizer, run_localizer
from locmap.metrics import ate, chi2_bounds, pose_nees
from locmap.sensorlog import SensorNoise
from locmap.testing import check_localizer, make_synthetic_log
from slam.ekf import EKFSlam
from slam.evaluate import landmark_errors
from slam.models import inverse_observation, motion_model, observation_model
from slam.scenarios import pythonrobotics_log


def _state(k=6, seed=0):
    """An EKF with k landmarks and a fully correlated covariance."""
    rng = np.random.default_rng(seed)
    ekf = EKFSlam(noise=SensorNoise(), association="known")
    ekf.reset(PoseEstimate(1.0, -2.0, 0.4, np.diag([0.04, 0.03, 0.01])))
    r = rng.uniform(2, 10, k)
    b = rng.uniform(-np.pi, np.pi, k)
    ekf.add_landmarks(np.column_stack([r, b]), np.arange(k))
    ekf.predict([0.5, 0.05, 0.1])
    return ekf


def _step(index, rng_m, brg, ids, odom=(0.0, 0.0, 0.0)):
    return LogStep(
        index=index,
        t=0.1 * index,
        odom=np.asarray(odom, float),
        imu=np.zeros(3),
        landmark_range_m=np.asarray(rng_m, float),
        landmark_bearing_rad=np.asarray(brg, float),
        landmark_id=np.asarray(ids, np.int64),
    )


def test_update_equals_filterpy_dense_ekf():
    ekf = _state()
    x0, P0 = ekf.mean, ekf.cov
    j = 3
    z = observation_model(x0[:3], x0[3 + 2 * j : 5 + 2 * j])[0] + [0.07, -0.02]
    ekf.update(j, z)

    n = x0.size
    ref = ExtendedKalmanFilter(dim_x=n, dim_z=2)
    ref.x, ref.P = x0.copy(), P0.copy()

    def H(x):
        _, Hx, Hl = observation_model(x[:3], x[3 + 2 * j : 5 + 2 * j])
        out = np.zeros((2, n))
        out[:, :3], out[:, 3 + 2 * j : 5 + 2 * j] = Hx, Hl
        return out

    ref.update(z, H, lambda x: observation_model(x[:3], x[3 + 2 * j : 5 + 2 * j])[0], R=ekf._R)
    np.testing.assert_allclose(ekf.mean, ref.x, atol=1e-12)
    np.testing.assert_allclose(ekf.cov, ref.P, atol=1e-12)


def test_prediction_equals_dense_propagation():
    ekf = _state()
    x0, P0 = ekf.mean, ekf.cov
    u = np.array([0.3, -0.02, 0.05])
    ekf.predict(u)
    _, F, G = motion_model(x0[:3], u)
    Ff = np.eye(x0.size)
    Ff[:3, :3] = F
    Gf = np.zeros((x0.size, 3))
    Gf[:3] = G
    ref = Ff @ P0 @ Ff.T + Gf @ SensorNoise().odom_cov(u) @ Gf.T
    np.testing.assert_allclose(ekf.cov, ref, atol=1e-14)


def test_new_landmark_gets_the_full_cross_covariance():
    ekf = _state(k=3)
    x0, P0 = ekf.mean, ekf.cov
    z = np.array([[4.0, 0.3], [6.0, -1.0]])
    ekf.add_landmarks(z, [10, 11])
    # dense: the augmented state is g(x, z); its covariance J [P 0; 0 R] J^T
    n = x0.size
    _, Gx, Gz = inverse_observation(x0[:3], z)
    J = np.zeros((n + 4, n + 4))
    J[:n, :n] = np.eye(n)
    for b in range(2):
        J[n + 2 * b : n + 2 * b + 2, :3] = Gx[b]
        J[n + 2 * b : n + 2 * b + 2, n + 2 * b : n + 2 * b + 2] = Gz[b]
    big = np.zeros((n + 4, n + 4))
    big[:n, :n] = P0
    big[n : n + 2, n : n + 2] = ekf._R
    big[n + 2 :, n + 2 :] = ekf._R
    np.testing.assert_allclose(ekf.cov, J @ big @ J.T, atol=1e-14)
    assert ekf.landmark_map()[1].tolist() == [0, 1, 2, 10, 11]


def test_covariance_stays_symmetric_positive_definite(synthetic_log):
    ekf = EKFSlam(noise=synthetic_log.noise)
    run_localizer(synthetic_log, ekf)
    P = ekf.cov
    assert np.abs(P - P.T).max() < 1e-12 * np.abs(P).max()
    assert np.linalg.eigvalsh(P).min() > 0


class _UpperPoisoned(EKFSlam):
    """An EKF whose covariance's strict upper triangle is NaN at the start of every step."""

    def step(self, step):
        P = self._P
        P[np.triu_indices(P.shape[0], 1)] = np.nan
        return super().step(step)


@pytest.mark.parametrize("three_d", [False, True])
@pytest.mark.parametrize("association", ["known", "nn", "jcbb"])
def test_only_the_lower_triangle_of_the_covariance_is_read(three_d, association):
    """The filter stores P's lower triangle: NaN above the diagonal changes nothing.

    Covers prediction, updates, new landmarks and the gating of unknown association.
    """
    from slam.scenarios3d import terrain_loop_log

    log = (
        terrain_loop_log(3, n_steps=120)
        if three_d
        else make_synthetic_log(seed=1, n_steps=120, n_anchors=0)
    )
    runs = []
    for cls in (EKFSlam, _UpperPoisoned):
        ekf = cls(noise=log.noise, association=association)
        traj, covs = run_localizer(log, ekf)
        runs.append((traj.xyz, traj.quat_xyzw, covs, ekf.cov, ekf.landmark_map()[0]))
    assert runs[0][3].shape[0] > 3 + 2 * 5  # landmarks were mapped
    for plain, poisoned in zip(*runs):
        np.testing.assert_array_equal(poisoned, plain)


def test_covariance_stays_positive_definite_over_a_long_3d_run():
    """1500 steps of 3-D updates on the lower triangle: P stays positive definite."""
    from slam.scenarios3d import terrain_loop_log

    log = terrain_loop_log(4, n_steps=1500)
    ekf = EKFSlam(noise=log.noise)
    run_localizer(log, ekf)
    P = ekf.cov
    np.testing.assert_array_equal(P, P.T)
    eig = np.linalg.eigvalsh(P)
    assert eig.min() > 1e-9 * eig.max()


def test_check_localizer_known_and_unknown(short_log):
    assert check_localizer("ekf-slam", short_log)["ate_m"] < 0.05
    unknown = make_synthetic_log(seed=1, n_steps=120, known_association=False)
    res = check_localizer(
        lambda: make_localizer("ekf-slam", log=unknown, association="nn"), unknown
    )
    assert res["ate_m"] < 0.05


@pytest.mark.parametrize("fej", [False, True])
@pytest.mark.parametrize("association", ["known", "nn", "jcbb"])
def test_noiseless_run_converges_to_truth(association, fej):
    log = make_synthetic_log(
        seed=4, n_steps=200, noiseless=True, known_association=association == "known"
    )
    traj, _ = run_localizer(log, EKFSlam(noise=log.noise, association=association, fej=fej))
    assert ate(traj, log.truth_trajectory()).rmse < 1e-3


def test_first_estimates_jacobians_against_a_dense_ekf():
    """fej: two updates in one step linearise at the step's prediction and the landmarks'
    first estimates (filterpy's dense EKF with those Jacobians), and the next prediction's
    yaw column is the displacement between the two predictions."""
    base = _state()
    ekf = EKFSlam(noise=SensorNoise(), association="known", fej=True)
    ekf.set_state(base.mean, base.cov)  # the first estimates: this state's landmarks
    first = base.mean.copy()
    ekf.predict([0.4, 0.02, -0.08])  # a prediction from an un-updated state: standard
    x_pred = ekf.mean[:3].copy()
    n = first.size
    ref = ExtendedKalmanFilter(dim_x=n, dim_z=2)
    ref.x, ref.P = ekf.mean.copy(), ekf.cov.copy()
    for j, noise in ((3, [0.09, -0.03]), (1, [-0.05, 0.02])):
        s = slice(3 + 2 * j, 5 + 2 * j)
        z = observation_model(ekf.mean[:3], ekf.mean[s])[0] + noise
        _, Hx, Hl = observation_model(x_pred, first[s])
        H = np.zeros((2, n))
        H[:, :3], H[:, s] = Hx, Hl

        def hx(x, s=s):
            return observation_model(x[:3], x[s])[0]

        ref.update(z, lambda x, H=H: H, hx, R=ekf._R)
        ekf.update(j, z)
        np.testing.assert_allclose(ekf.mean, ref.x, atol=1e-12)
        np.testing.assert_allclose(ekf.cov, ref.P, atol=1e-12)
    assert not np.allclose(ekf.mean[:3], x_pred)  # the updates moved the pose
    u = np.array([0.3, -0.02, 0.05])
    x1, P1 = ekf.mean.copy(), ekf.cov.copy()
    ekf.predict(u)
    new, F, G = motion_model(x1[:3], u)
    F[0, 2], F[1, 2] = -(new[1] - x_pred[1]), new[0] - x_pred[0]
    Ff, Gf = np.eye(n), np.zeros((n, 3))
    Ff[:3, :3], Gf[:3] = F, G
    want = Ff @ P1 @ Ff.T + Gf @ SensorNoise().odom_cov(u) @ Gf.T
    np.testing.assert_allclose(ekf.mean[:3], new, atol=1e-14)
    np.testing.assert_allclose(ekf.cov, want, atol=1e-14)


def test_first_estimates_jacobians_make_the_pythonrobotics_run_consistent():
    """With fej the run-averaged pose NEES of 20 runs of the PythonRobotics scenario lies in
    the chi-square bounds (the standard EKF's, 4.54 over these 20 runs and 4.99 over 50,
    lies above them: docs/experiments.md; its Jacobians at moving estimates make the global
    position and yaw look observable)."""
    from slam.bench_mc import run_steps, scenario_log
    from slam.evaluate import score_run

    runs = 20
    nees = []
    for seed in range(runs):
        log = scenario_log("pythonrobotics", seed)
        ekf = EKFSlam(noise=log.noise, association="known", fej=True)
        traj, est, covs, _, _ = run_steps(log, ekf, seed)
        nees.append(score_run(log, traj, covs, None, filtered_se2=est)["nees"])
    lo, hi = chi2_bounds(3, runs)
    assert lo <= np.mean(nees) <= hi, np.mean(nees)


def test_mean_nees_over_50_runs_lies_in_chi2_bounds():
    """Known association, 50 seeded runs of 60 steps: the run-averaged pose NEES (3 dof)."""
    runs, n = 50, 60
    nees = np.zeros((runs, n - 1))
    for s in range(runs):
        log = make_synthetic_log(seed=100 + s, n_steps=n, n_anchors=0)
        traj, covs = run_localizer(log, EKFSlam(noise=log.noise))
        nees[s] = pose_nees(traj.se2[1:], covs[1:], log.truth_trajectory().se2[1:])
    lo, hi = chi2_bounds(3, runs)
    per_step = nees.mean(axis=0)
    assert lo <= per_step.mean() <= hi
    # about 95 % of the steps should be inside; a biased or overconfident filter fails this
    assert np.mean((per_step >= lo) & (per_step <= hi)) >= 0.85


@pytest.mark.parametrize("association", ["nn", "jcbb"])
def test_unknown_association_spurious_landmarks_at_most_10_percent(association):
    log = pythonrobotics_log(7, known_association=False)
    ekf = EKFSlam(noise=log.noise, association=association)
    traj, _ = run_localizer(log, ekf)
    m = landmark_errors(ekf.landmark_map()[0], log.world_landmarks)
    assert m.n_matched == 4
    assert m.spurious_fraction <= 0.1
    assert ate(traj, log.truth_trajectory()).rmse < 1.0


def test_auto_association_switches_on_ids(short_log):
    unknown = make_synthetic_log(seed=1, n_steps=120, known_association=False)
    a, _ = run_localizer(short_log, EKFSlam(noise=short_log.noise))
    b, _ = run_localizer(unknown, EKFSlam(noise=unknown.noise))
    assert ate(a, short_log.truth_trajectory()).rmse < 0.05
    assert ate(b, unknown.truth_trajectory()).rmse < 0.05


@pytest.mark.parametrize(
    ("ranges", "bearings", "field"),
    [
        ([np.nan], [0.1], "landmark_range_m[0]"),
        ([3.0, -1.0], [0.1, 0.2], "landmark_range_m[1]"),
        ([3.0], [np.inf], "landmark_bearing_rad[0]"),
    ],
)
def test_bad_observations_are_rejected(ranges, bearings, field):
    import re

    ekf = EKFSlam()
    ekf.reset(PoseEstimate(0, 0, 0, np.zeros((3, 3))))
    with pytest.raises(InputError, match="step 5: " + re.escape(field)):
        ekf.step(_step(5, ranges, bearings, range(len(ranges))))


def test_check_steps_common_case_is_its_detailed_path():
    """A plain step (the fast path) and the same step with a range-0 observation added
    (which only the detailed checks drop) give the same observations."""
    from slam.models import check_step

    rng = np.random.default_rng(0)
    for _ in range(50):
        k = int(rng.integers(0, 6))
        r, b = rng.uniform(0.5, 9, k), rng.uniform(-7, 7, k)
        ids = rng.integers(-1, 20, k)
        plain = check_step(_step(3, r, b, ids), "ekf-slam")
        detailed = check_step(
            _step(3, np.append(r, 0.0), np.append(b, 0.3), np.append(ids, 4)), "ekf-slam"
        )
        for a, d in zip(plain, detailed):
            assert a.dtype == d.dtype and np.array_equal(a, d)
    with pytest.raises(InputError, match=r"landmark_id\[0\] = -2"):
        check_step(_step(3, [2.0], [0.1], [-2]), "ekf-slam")


def test_known_association_without_ids_is_an_input_error():
    ekf = EKFSlam(association="known")
    ekf.reset(PoseEstimate(0, 0, 0, np.zeros((3, 3))))
    with pytest.raises(InputError, match="association='known'"):
        ekf.step(_step(0, [3.0], [0.1], [-1]))


def test_same_new_landmark_twice_in_one_step():
    ekf = EKFSlam()
    ekf.reset(PoseEstimate(0, 0, 0, np.diag([0.01, 0.01, 0.001])))
    ekf.step(_step(0, [3.0, 3.01], [0.2, 0.201], [7, 7]))
    assert ekf.n_landmarks == 1
    assert np.linalg.eigvalsh(ekf.cov).min() > 0


@pytest.mark.parametrize(
    "params",
    [
        {"association": "guess"},
        {"gate": 0},
        {"noise": {"landmark_range_m": 0.0}},
        {"noise": {"bogus": 1}},
        {"jcbb_prob": 1.5},
        {"jcbb_prob": "high"},
        {"fej": "yes"},
    ],
)
def test_bad_parameters_are_config_errors(params):
    with pytest.raises(ConfigError):
        make_localizer("ekf-slam", **params)
