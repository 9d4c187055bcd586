"""GTSAM iSAM2 in 3-D: Pose3 factors against independent models, convergence, 4-DoF NEES."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import gtsam
import numpy as np
import pytest

from locmap.errors import ConfigError, InputError
from locmap.localization import (
    LogStep,
    initial_estimate,
    iter_steps,
    make_localizer,
    run_localizer,
    run_localizer_full,
)
from locmap.metrics import ate
from locmap.sensorlog import SensorNoise, read_sensorlog
from locmap.testing import check_localizer
from slam.evaluate import landmark_errors
from slam.isam import ISAM2Slam
from slam.isam3d import (
    TILT_STD_RAD,
    landmark_measurement3,
    odometry_between3,
    prior_cov6,
    rot_roll_pitch,
    unit3_basis,
    xyz_yaw_cov,
    xyz_yaw_jacobian,
)
from slam.models3d import measurement_cov3, motion_model3, observation_model3
from slam.scenarios3d import terrain_loop_log

from ._isam_nees import assert_in_chi2_bounds, causal_pose_nees, every_4th_step_observes

X, L = gtsam.symbol_shorthand.X, gtsam.symbol_shorthand.L


def _pose3(state4, roll_pitch) -> gtsam.Pose3:
    """``x, y, z, yaw`` and roll, pitch as a Pose3, built with gtsam's own Euler angles."""
    x, y, z, yaw = state4
    return gtsam.Pose3(gtsam.Rot3.Ypr(yaw, roll_pitch[1], roll_pitch[0]), np.array([x, y, z]))


def test_rot_roll_pitch_is_gtsams_ypr_at_zero_yaw():
    np.testing.assert_allclose(
        rot_roll_pitch(0.2, -0.3), gtsam.Rot3.Ypr(0.0, -0.3, 0.2).matrix(), atol=1e-15
    )


def test_odometry_factor_is_motion_model3_and_its_noise_the_odometrys():
    """The between measurement is T_{k-1}^-1 T_k of two poses placed by motion_model3, and its
    covariance is that model's noise carried into GTSAM's between error (finite differences)."""
    noise = SensorNoise()
    z_std = 1.0  # large, so that the 0.1 mm floor on the height std is below the tolerance
    u = np.array([0.3, 0.04, 0.12])
    rp0, rp1 = np.array([0.05, -0.12]), np.array([-0.03, 0.08])
    state0 = np.array([1.0, -2.0, 0.3, 0.7])

    def relative(du):  # du = (dyaw, dx, dy, dz) added to the odometry and the height
        uu = u + np.array([du[1], du[2], du[0]])
        new, _, _ = motion_model3(state0, uu, 0.5 * (rp0 + rp1))
        new[2] += du[3]
        return _pose3(state0, rp0).between(_pose3(new, rp1))

    R, t, cov = odometry_between3(u, rp0, rp1, noise, z_std)
    meas = gtsam.Pose3(gtsam.Rot3(R), t)
    assert meas.equals(relative(np.zeros(4)), 1e-12)
    h = 1e-6
    J = np.column_stack(
        [
            (meas.localCoordinates(relative(h * e)) - meas.localCoordinates(relative(-h * e)))
            / (2 * h)
            for e in np.eye(4)
        ]
    )
    s = noise.odom_std(u)
    Sn = np.diag([s[2] ** 2, s[0] ** 2, s[1] ** 2, (z_std * np.hypot(u[0], u[1])) ** 2])
    expected = J @ Sn @ J.T
    expected[:2, :2] += TILT_STD_RAD**2 * np.eye(2)  # the loose tilt about body x and y
    np.testing.assert_allclose(cov, expected, rtol=1e-6, atol=1e-12)


def test_landmark_factor_noise_is_the_sensors_through_gtsams_error():
    """At the true pose and landmark the factor's error is zero, and the covariance handed to
    it is SensorNoise's (range, bearing, elevation) carried through its error function."""
    noise = SensorNoise(landmark_range_m=0.05, landmark_bearing_rad=0.01)
    noise = replace(noise, landmark_elevation_rad=0.03)  # anisotropic: the basis matters
    rp = np.array([0.1, -0.15])
    state = np.array([1.0, 2.0, 0.5, 0.7])
    lm = np.array([4.0, 3.0, 1.7])
    z0 = observation_model3(state, lm)[0]
    pose = _pose3(state, rp)

    def error(meas):
        p, _ = landmark_measurement3(meas[None], rp, noise)
        f = gtsam.BearingRangeFactor3D(
            X(0),
            L(0),
            gtsam.Unit3(p[0]),
            float(np.linalg.norm(p[0])),
            gtsam.noiseModel.Unit.Create(3),
        )
        v = gtsam.Values()
        v.insert(X(0), pose)
        v.insert(L(0), lm)
        return f.unwhitenedError(v)

    np.testing.assert_allclose(error(z0), 0.0, atol=1e-12)
    h = 1e-6
    J = np.column_stack([(error(z0 + h * e) - error(z0 - h * e)) / (2 * h) for e in np.eye(3)])
    Sm = np.diag([0.05**2, 0.01**2, 0.03**2])
    _, cov = landmark_measurement3(z0[None], rp, noise)
    np.testing.assert_allclose(cov[0], J @ Sm @ J.T, rtol=1e-6, atol=1e-12)


def test_precomputed_rotations_and_noise_give_the_same_bits():
    """iSAM2's step hands the helpers the rotations and the covariance it has already made."""
    noise = replace(SensorNoise(), landmark_elevation_rad=0.02)
    rng = np.random.default_rng(5)
    rp0, rp1 = rng.normal(scale=0.1, size=2), rng.normal(scale=0.1, size=2)
    u = np.array([0.3, 0.04, 0.12])
    plain = odometry_between3(u, rp0, rp1, noise, 0.05)
    given = odometry_between3(
        u, rp0, rp1, noise, 0.05, R_prev=rot_roll_pitch(*rp0), R_cur=rot_roll_pitch(*rp1)
    )
    for a, b in zip(plain, given, strict=True):
        np.testing.assert_array_equal(a, b)
    meas = np.column_stack(
        [rng.uniform(0.5, 20.0, 9), rng.uniform(-3.0, 3.0, 9), rng.uniform(-0.5, 0.5, 9)]
    )
    plain = landmark_measurement3(meas, rp1, noise)
    given = landmark_measurement3(
        meas, rp1, noise, R_rp=rot_roll_pitch(*rp1), cov_rbe=measurement_cov3(noise)
    )
    for a, b in zip(plain, given, strict=True):
        np.testing.assert_array_equal(a, b)
    empty = landmark_measurement3(np.zeros((0, 3)), rp1, noise)
    assert empty[0].shape == (0, 3) and empty[1].shape == (0, 3, 3)


def test_unit3_basis_is_gtsams():
    rng = np.random.default_rng(3)
    u = rng.standard_normal((200, 3))
    u[:3] = [[1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.3, 0.3, 0.9]]  # ties and an axis
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    ours = unit3_basis(u)
    for i in range(len(u)):
        np.testing.assert_allclose(ours[i], gtsam.Unit3(u[i]).basis(), atol=1e-15)


def test_xyz_yaw_jacobian_matches_finite_differences_of_the_retraction():
    pose = _pose3([1.0, 2.0, 0.5, 2.9], [0.2, -0.3])

    def xyz_yaw(p):
        R = p.rotation().matrix()
        return np.r_[p.translation(), np.arctan2(R[1, 0], R[0, 0])]

    h = 1e-6
    J = np.column_stack(
        [
            (xyz_yaw(pose.retract(h * e)) - xyz_yaw(pose.retract(-h * e))) / (2 * h)
            for e in np.eye(6)
        ]
    )
    np.testing.assert_allclose(xyz_yaw_jacobian(pose.rotation().matrix()), J, atol=1e-8)


def test_prior_cov6_gives_its_xyz_yaw_block_back():
    rng = np.random.default_rng(0)
    A = rng.standard_normal((4, 4))
    P4 = A @ A.T * 0.01
    R = _pose3([0, 0, 0, -1.2], [0.1, 0.25]).rotation().matrix()
    P6 = prior_cov6(R, P4)
    np.testing.assert_allclose(xyz_yaw_cov(R, P6), P4, atol=1e-14)
    assert np.linalg.eigvalsh(P6).min() > 0


@pytest.mark.parametrize("sparse", [False, True])
def test_check_localizer_on_a_3d_log(sparse):
    log = terrain_loop_log(1, n_steps=120)
    if sparse:  # steps without observations: folded into the next observing one
        log = every_4th_step_observes(log)
    assert check_localizer("isam2", log)["ate_m"] < 0.05


def test_noiseless_flat_run_is_exact():
    log = terrain_loop_log(4, n_steps=150, noiseless=True, relief_m=0.0)
    traj, _ = run_localizer(log, ISAM2Slam(noise=log.noise))
    truth = log.truth_trajectory()
    assert ate(traj, truth).rmse < 1e-9
    np.testing.assert_allclose(traj.xyz[:, 2], truth.xyz[:, 2], atol=1e-9)


@pytest.mark.parametrize("association", ["known", "nn"])
def test_noiseless_run_over_relief_converges_to_truth(association):
    """Over relief the odometry's height model misses up to ~1e-4 m per step (sin vs tan of
    the slope); the landmarks' elevations hold the height to a few mm of the truth."""
    log = terrain_loop_log(4, n_steps=200, noiseless=True, known_association=association == "known")
    loc = ISAM2Slam(noise=log.noise, association=association)
    traj, _, z_var = run_localizer_full(log, loc)
    truth = log.truth_trajectory()
    assert ate(traj, truth).rmse < 1e-3
    assert np.abs(traj.xyz[:, 2] - truth.xyz[:, 2]).max() < 5e-3
    assert np.abs(traj.rpy - truth.rpy).max() < 1e-3  # the smoothed full pose
    assert z_var is not None and np.all(z_var >= 0)
    lm, ids = loc.landmark_map()
    assert lm.shape[1] == 3
    m = landmark_errors(lm[:, :2], log.world_landmarks[:, :2], match_radius_m=0.01)
    assert m.n_spurious == 0 and m.n_matched == m.n_estimated
    if association == "known":
        np.testing.assert_allclose(lm, log.world_landmarks[ids], atol=5e-3)


def test_pose_nees_over_10_runs_lies_in_chi2_bounds():
    assert_in_chi2_bounds(causal_pose_nees(range(100, 110), 300), 0.85)


@pytest.mark.slow
def test_pose_nees_over_50_runs_lies_in_chi2_bounds():
    # the NEES of one run is correlated over its steps, so the fraction inside spreads more
    # than a binomial one would: 0.71 for seeds 100-149, 0.96 for seeds 1000-1049
    assert_in_chi2_bounds(causal_pose_nees(range(100, 150), 300), 0.6)


def test_estimates_carry_the_full_pose_height_and_its_variance():
    log = terrain_loop_log(2, n_steps=60)
    loc = ISAM2Slam(noise=log.noise)
    loc.reset(initial_estimate(log))
    for st in iter_steps(log):
        est = loc.step(st)
    assert loc.height_mode
    assert est.T_world_base is not None and est.z == pytest.approx(est.T_world_base[2, 3])
    P4 = loc.pose_cov4
    assert est.z_var == pytest.approx(P4[2, 2])
    np.testing.assert_allclose(est.cov, P4[np.ix_([0, 1, 3], [0, 1, 3])])
    assert abs(est.z - log.truth_xyz[-1, 2]) < 4 * np.sqrt(est.z_var)


@pytest.mark.parametrize("association", ["nn", "jcbb"])
def test_unknown_association_in_3d(association):
    log = terrain_loop_log(7, n_steps=300, known_association=False)
    loc = ISAM2Slam(noise=log.noise, association=association)
    traj, _ = run_localizer(log, loc)
    m = landmark_errors(loc.landmark_map()[0][:, :2], log.world_landmarks[:, :2])
    assert m.spurious_fraction <= 0.1
    assert ate(traj, log.truth_trajectory()).rmse < 0.1


def _step(index, elevation):
    return LogStep(
        index=index,
        t=0.1 * index,
        odom=np.zeros(3),
        imu=np.zeros(3),
        landmark_range_m=np.array([3.0]),
        landmark_bearing_rad=np.array([0.1]),
        landmark_id=np.array([0]),
        landmark_elevation_rad=elevation,
    )


def test_a_change_of_mode_is_an_input_error():
    loc = ISAM2Slam()
    loc.step(_step(0, np.array([0.1])))
    with pytest.raises(InputError, match="step 1: landmark_elevation_rad is None"):
        loc.step(_step(1, None))
    loc.reset(initial_estimate(terrain_loop_log(0, n_steps=5)))
    loc.step(_step(0, None))
    with pytest.raises(InputError, match="planar mode"):
        loc.step(_step(1, np.array([0.1])))


def test_bad_elevations_are_rejected():
    loc = ISAM2Slam()
    with pytest.raises(InputError, match=r"step 0: landmark_elevation_rad\[0\] = nan"):
        loc.step(_step(0, np.array([np.nan])))


@pytest.mark.parametrize("params", [{"z_std_per_m": -0.1}, {"z_std_per_m": "bumpy"}])
def test_bad_height_noise_is_a_config_error(params):
    with pytest.raises(ConfigError):
        make_localizer("isam2", **params)


def test_zero_elevation_noise_is_a_config_error():
    loc = ISAM2Slam(noise=SensorNoise(landmark_elevation_rad=0.0))
    with pytest.raises(ConfigError, match="landmark_elevation_rad must be > 0"):
        loc.step(_step(0, np.array([0.1])))


@pytest.mark.parametrize("mode", ["planar", "3d"])
def test_root_marginal_is_calculate_estimate_and_marginal_covariance(mode):
    """The constant-cost per-step estimate (the root clique's marginal factor) equals iSAM2's
    ``calculateEstimate`` and ``marginalCovariance`` of the same state, also when variables
    are relinearized at every step."""
    from slam.isam import body_to_world_cov

    if mode == "planar":
        from locmap.testing import make_synthetic_log

        log = make_synthetic_log(5, n_steps=150, n_anchors=0)
    else:
        log = terrain_loop_log(5, n_steps=150)
    loc = ISAM2Slam(
        noise=log.noise, relinearize_threshold=0.001, relinearize_skip=1, root_marginal=True
    )
    loc.reset(initial_estimate(log))
    for st in iter_steps(log):
        e = loc.step(st)
        key = X(st.index)
        if mode == "planar":
            ref = loc._isam.calculateEstimatePose2(key)
            np.testing.assert_allclose(e.se2, [ref.x(), ref.y(), ref.theta()], atol=1e-12)
            P = body_to_world_cov(ref.theta(), loc._isam.marginalCovariance(key))
            np.testing.assert_allclose(e.cov, P, atol=1e-12 * np.abs(P).max())
        else:
            ref = loc._isam.calculateEstimatePose3(key)
            np.testing.assert_allclose(e.T_world_base, ref.matrix(), atol=1e-12)
            P = xyz_yaw_cov(ref.rotation().matrix(), loc._isam.marginalCovariance(key))
            np.testing.assert_allclose(loc.pose_cov4, P, atol=1e-12 * np.abs(P).max())


def test_bad_root_marginal_is_a_config_error():
    with pytest.raises(ConfigError, match="root_marginal"):
        make_localizer("isam2", root_marginal="sometimes")


def test_attitude_factor_jacobian_of_the_blind_step_update():
    """The EKF step of a blind pose linearizes the attitude factor as e = B^T R b with
    de/domega = -B^T R [b]x: checked against GTSAM's own factor by finite differences."""
    from slam.isam3d import _E_Z, _skew

    pose = _pose3([1.0, 2.0, 0.3, 0.8], [0.05, -0.1])
    b = rot_roll_pitch(0.06, -0.09).T @ _E_Z
    f = gtsam.AttitudeFactorPose3(
        X(0), gtsam.Unit3(_E_Z), gtsam.noiseModel.Unit.Create(2), gtsam.Unit3(b)
    )
    R = pose.rotation().matrix()
    B = unit3_basis(_E_Z)[0]
    np.testing.assert_allclose(f.evaluateError(pose), B.T @ R @ b, atol=1e-12)
    h = 1e-6
    J = np.column_stack(
        [
            (f.evaluateError(pose.retract(h * e)) - f.evaluateError(pose.retract(-h * e))) / h / 2
            for e in np.eye(6)
        ]
    )
    H = np.zeros((2, 6))
    H[:, :3] = -B.T @ R @ _skew(b)
    np.testing.assert_allclose(H, J, atol=1e-8)


def _against_every_step(log, cov_share: float, **params):
    """Run ``ISAM2Slam(**params)`` beside iSAM2 updated at every step, checking each step's
    estimate (5 mm) and 4-DoF covariance (``cov_share`` of its largest entry); returns the
    folded smoother and both smoothed trajectories."""
    a = ISAM2Slam(noise=log.noise, **params)
    b = ISAM2Slam(noise=log.noise, fold_blind_steps=False)
    for loc in (a, b):
        loc.reset(initial_estimate(log))
    for st in iter_steps(log):
        ea, eb = a.step(st), b.step(st)
        np.testing.assert_allclose(ea.T_world_base, eb.T_world_base, atol=5e-3)
        P = b.pose_cov4
        np.testing.assert_allclose(a.pose_cov4, P, rtol=0, atol=cov_share * np.abs(P).max())
    return a, b, a.finalize(), b.finalize()


def test_folded_blind_steps_give_the_same_estimates():
    """Without keyframes, steps without observations wait for the next observing step; their
    estimates (an EKF step from the previous one) and the observing steps' agree with iSAM2
    updated at every step to iSAM2's own linearization tolerance, and the smoothed
    trajectories are the same."""
    log = every_4th_step_observes(terrain_loop_log(3, n_steps=300))
    a, b, ta, tb = _against_every_step(log, 0.02, keyframes=False)
    np.testing.assert_allclose(ta.xyz, tb.xyz, atol=1e-5)
    # every step is in the graph that finalize solved
    assert a._isam.getFactorsUnsafe().size() == b._isam.getFactorsUnsafe().size()


@pytest.mark.parametrize("seed", [3, 4])
def test_keyframes_leave_blind_steps_out_of_the_graph(seed):
    """With keyframes (the default) only the observing steps are poses of the graph; the
    estimates stay within a few mm of iSAM2 updated at every step (the blind steps'
    attitudes enter through their IMU tilt in the composed odometry, not as factors), and
    finalize puts each keyframe where the smoother has it and the blind steps between."""
    log = every_4th_step_observes(terrain_loop_log(seed, n_steps=300))
    # covariances: measured 9-10 % of the largest entry (the composed odometry is looser)
    a, _, ta, tb = _against_every_step(log, 0.15)
    np.testing.assert_allclose(ta.xyz, tb.xyz, atol=5e-3)  # measured 0.9-3.0 mm
    observing = np.unique(np.append(log.landmarks.step, 0))
    X = gtsam.symbol_shorthand.X
    values = a._isam.calculateEstimate()
    poses = [k for k in values.keys() if chr(gtsam.Symbol(k).chr()) == "x"]
    assert sorted(gtsam.Symbol(k).index() for k in poses) == observing.tolist()
    assert len(values.keys()) - len(poses) == len(a.landmark_map()[1])
    smoothed = a._final  # the batch-polished values finalize placed the keyframes with
    for k in observing[::7].tolist():
        np.testing.assert_array_equal(ta.xyz[k], smoothed.atPose3(X(k)).translation())
    # a blind step lies near the chord of its two keyframes (steps of about 5 cm)
    mid = observing[10] + 2
    chord = 0.5 * (ta.xyz[observing[10]] + ta.xyz[observing[11]])
    assert np.linalg.norm(ta.xyz[mid] - chord) < 0.02


def test_keyframe_pose_nees_over_10_runs_lies_in_chi2_bounds():
    """The causal estimates with keyframes on logs observing at every 4th step: consistent
    (measured: mean 3.45, 90 % of the steps inside; 3.49 and 93 % without keyframes)."""
    assert_in_chi2_bounds(causal_pose_nees(range(100, 110), 300, thin=True), 0.8)


def test_folded_run_with_unknown_association_and_no_final_batch():
    """Unknown association hands iSAM2 the waiting steps before it asks for the joint
    marginal of ``X(k-1)``: the same map and trajectory as without folding."""
    out = []
    for fold in (True, False):
        log = every_4th_step_observes(terrain_loop_log(9, n_steps=300, known_association=False))
        loc = ISAM2Slam(noise=log.noise, association="nn", final_batch=False, fold_blind_steps=fold)
        traj, _ = run_localizer(log, loc)
        m = landmark_errors(loc.landmark_map()[0][:, :2], log.world_landmarks[:, :2])
        out.append((ate(traj, log.truth_trajectory()).rmse, m.n_estimated, m.n_spurious))
    assert out[0][0] < 0.1 and abs(out[0][0] - out[1][0]) < 5e-3
    assert out[0][1:] == out[1][1:] and out[0][2] == 0


@pytest.mark.parametrize("mode", ["planar", "3d"])
def test_causal_trajectory_is_what_step_returned(mode):
    from locmap.testing import make_synthetic_log

    log = make_synthetic_log(2, n_steps=80) if mode == "planar" else terrain_loop_log(2, n_steps=80)
    loc = ISAM2Slam(noise=log.noise)
    assert loc.causal_trajectory() is None
    loc.reset(initial_estimate(log))
    est = [loc.step(st) for st in iter_steps(log)]
    smoothed = loc.finalize()
    causal = loc.causal_trajectory()
    np.testing.assert_array_equal(causal.t, log.t)
    np.testing.assert_allclose(causal.se2, [e.se2 for e in est], atol=1e-12)
    if mode == "3d":
        np.testing.assert_allclose(causal.xyz[:, 2], [e.z for e in est], atol=1e-12)
    assert not np.allclose(causal.xyz, smoothed.xyz)  # the smoother moved the past poses
    assert ate(causal, log.truth_trajectory()).rmse < 0.1


_MARS_TAIL = Path(__file__).parents[2] / "data" / "logs" / "mars-v2-seed0-tail.h5"


def test_qr_elimination_survives_the_mars_tail_where_cholesky_fails():
    """The last 1404 steps of the mars-v2 coverage log (data/logs/README.md), with every
    step a variable (``keyframes=False``): its 815 standing blind poses break Cholesky."""
    log = read_sensorlog(_MARS_TAIL)
    every = {"keyframes": False}
    with pytest.raises(RuntimeError, match="Indeterminate linear system"):
        loc = make_localizer("isam2", log=log, factorization="cholesky", **every)
        run_localizer(log, loc, seed=0)
    qr = make_localizer("isam2", log=log, factorization="qr", **every)
    traj_qr, _ = run_localizer(log, qr, seed=0)
    assert qr.qr_fallback_step is None
    # 1404 steps, 815 of them blind at the end: the smoothed path stays near the truth
    assert ate(traj_qr, log.truth_trajectory()).translation.rmse < 0.5
    # no factorization given: Cholesky, which fails at the last (flushed) update and goes on
    # with QR
    loc = make_localizer("isam2", log=log, **every)
    traj, _ = run_localizer(log, loc, seed=0)
    assert loc.qr_fallback_step == log.n_steps - 1
    assert loc._isam.params().getFactorization() == "QR"
    np.testing.assert_allclose(traj.xyz, traj_qr.xyz, atol=1e-6)
    # the default, keyframes: the standing steps are no variables and Cholesky holds, with
    # QR's trajectory (measured 1e-13 m) and within 3 mm of every step's
    kf = make_localizer("isam2", log=log)
    traj_kf, _ = run_localizer(log, kf, seed=0)
    assert kf.qr_fallback_step is None
    assert kf._isam.params().getFactorization() == "CHOLESKY"
    kf_qr = make_localizer("isam2", log=log, factorization="qr")
    np.testing.assert_allclose(traj_kf.xyz, run_localizer(log, kf_qr, seed=0)[0].xyz, atol=1e-9)
    np.testing.assert_allclose(traj_kf.xyz, traj_qr.xyz, atol=5e-3)


def test_a_failed_cholesky_marginal_also_goes_on_with_qr(monkeypatch):
    """Marginals eliminate too: one that fails at step 60 rebuilds the smoother with QR."""
    import slam.isam3d

    log = terrain_loop_log(0, n_steps=120)
    ref, _ = run_localizer(log, make_localizer("isam2", log=log, factorization="qr"), seed=0)
    real = slam.isam3d.root_marginal
    calls = []

    def failing_once(isam, key):
        calls.append(key)
        if len(calls) == 60:
            raise RuntimeError("\nIndeterminate linear system detected while working near ...")
        return real(isam, key)

    monkeypatch.setattr(slam.isam3d, "root_marginal", failing_once)
    loc = make_localizer("isam2", log=log)
    traj, _ = run_localizer(log, loc, seed=0)
    assert loc.qr_fallback_step is not None and loc.qr_fallback_step > 0
    assert loc._isam.params().getFactorization() == "QR"
    np.testing.assert_allclose(traj.xyz, ref.xyz, atol=1e-6)
    # an explicit factorization does not fall back
    calls.clear()
    with pytest.raises(RuntimeError, match="Indeterminate"):
        run_localizer(log, make_localizer("isam2", log=log, factorization="cholesky"), seed=0)


def test_default_3d_elimination_is_cholesky_where_it_holds():
    log = terrain_loop_log(0, n_steps=120)
    loc = make_localizer("isam2", log=log)
    run_localizer(log, loc, seed=0)
    assert loc.qr_fallback_step is None
    assert loc._isam.params().getFactorization() == "CHOLESKY"


@pytest.mark.parametrize("factorization", ["lu", 3, ""])
def test_bad_factorization_is_a_config_error(factorization):
    with pytest.raises(ConfigError, match="factorization"):
        make_localizer("isam2", factorization=factorization)


def test_factorizations_agree_on_a_well_posed_log():
    log = terrain_loop_log(0, n_steps=200)
    trajs = [
        run_localizer(log, make_localizer("isam2", log=log, factorization=f), seed=0)[0]
        for f in ("qr", "cholesky")
    ]
    np.testing.assert_allclose(trajs[0].xyz, trajs[1].xyz, atol=1e-6)
