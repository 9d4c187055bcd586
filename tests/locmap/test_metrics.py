import numpy as np
import pytest
from scipy.stats import chi2

from locmap.errors import InputError
from locmap.geometry import se2_compose, se3_from_xyz_rpy
from locmap.metrics import ate, chi2_bounds, nees, pose_nees, rpe, umeyama
from locmap.trajectory import Trajectory


def _loop(n=100, seed=0):
    rng = np.random.default_rng(seed)
    t = np.arange(n) * 0.1
    poses = np.zeros((n, 3))
    for i in range(1, n):
        poses[i] = se2_compose(poses[i - 1], [0.3, 0.0, 0.08 + 0.05 * rng.standard_normal()])
    return Trajectory.from_se2(t, poses, z=np.sin(t))


def _transformed(traj, T, scale=1.0):
    M = traj.matrices()
    M[:, :3, 3] *= scale
    return Trajectory.from_matrices(traj.t, T @ M)


def test_rigid_offset_zero_after_alignment_norm_without():
    ref = _loop()
    T = se3_from_xyz_rpy([2.0, -1.0, 0.5], 0.0, 0.0, 0.7)
    est = _transformed(ref, T)
    # aligned: zero, for every alignment that contains the offset
    for align in ("se2", "se3", "sim3"):
        assert ate(est, ref, align=align, planar=False).rmse == pytest.approx(0.0, abs=1e-9)
    # a pure translation, unaligned: every pose is off by exactly its norm
    offset = np.array([0.3, -0.4, 1.2])
    shifted = Trajectory(ref.t, ref.xyz + offset, ref.quat_xyzw)
    r3 = ate(shifted, ref, planar=False)
    assert r3.rmse == pytest.approx(np.linalg.norm(offset), rel=1e-12)
    assert r3.translation.max == pytest.approx(np.linalg.norm(offset), rel=1e-12)
    assert ate(shifted, ref, planar=True).rmse == pytest.approx(0.5, rel=1e-12)
    assert ate(shifted, ref).yaw.max == pytest.approx(0.0, abs=1e-12)


def test_umeyama_recovers_similarity():
    rng = np.random.default_rng(1)
    src = rng.normal(size=(30, 3))
    R_true = se3_from_xyz_rpy([0, 0, 0], 0.3, -0.2, 1.1)[:3, :3]
    dst = 2.5 * src @ R_true.T + [1.0, 2.0, 3.0]
    R, t, s = umeyama(src, dst, with_scale=True)
    np.testing.assert_allclose(R, R_true, atol=1e-10)
    np.testing.assert_allclose(t, [1, 2, 3], atol=1e-10)
    assert s == pytest.approx(2.5)
    # a reflection is never returned
    R2, _, _ = umeyama(src, src * [1, 1, -1])
    assert np.linalg.det(R2) == pytest.approx(1.0)
    with pytest.raises(InputError):
        umeyama(src[:1], dst[:1])


def test_sim3_recovers_scale():
    ref = _loop()
    est = _transformed(ref, se3_from_xyz_rpy([1, 1, 0], 0, 0, 0.2), scale=0.5)
    res = ate(est, ref, align="sim3", planar=False)
    assert res.rmse == pytest.approx(0.0, abs=1e-9)
    assert res.scale == pytest.approx(2.0)


def test_rpe_constant_bias_closed_form():
    ref = _loop()
    # an estimate that over-reads each step's translation by 10 %: per-frame RPE = 0.1 * 0.3 m
    inc = ref.se2_increments()
    poses = [ref.se2[0]]
    for u in inc:
        poses.append(se2_compose(poses[-1], [1.1 * u[0], 1.1 * u[1], u[2]]))
    est = Trajectory.from_se2(ref.t, np.array(poses))
    res = rpe(est, ref, delta=1)
    np.testing.assert_allclose(res.trans_errors_m, 0.03, rtol=1e-9)
    np.testing.assert_allclose(res.rot_errors_rad, 0.0, atol=1e-12)
    res_m = rpe(est, ref, delta=3.0, delta_unit="m")
    assert res_m.translation.n > 0
    # pairs by distance travelled, found by a plain loop; the error is 10 % of each chord
    d = ref.distances()
    chords = []
    for i in range(len(ref)):
        j = next((j for j in range(i, len(ref)) if d[j] >= d[i] + 3.0), None)
        if j is not None:
            chords.append(np.linalg.norm(ref.xyz[j, :2] - ref.xyz[i, :2]))
    np.testing.assert_allclose(res_m.trans_errors_m, 0.1 * np.array(chords), rtol=1e-9)
    assert rpe(ref, ref, delta=2, planar=False).translation.max == pytest.approx(0, abs=1e-12)
    with pytest.raises(InputError):
        rpe(est, ref, delta=0)
    with pytest.raises(InputError):
        rpe(est, ref, delta=1e6, delta_unit="m")


def test_rpe_3d_rotation_error():
    ref = _loop(20)
    M = ref.matrices()
    tilt = se3_from_xyz_rpy([0, 0, 0], 0.01, 0.0, 0.0)
    # every step's motion followed by a 0.01 rad roll: the per-frame error is exactly that roll
    est_m = [M[0]]
    for i in range(1, len(M)):
        est_m.append(est_m[-1] @ np.linalg.inv(M[i - 1]) @ M[i] @ tilt)
    est = Trajectory.from_matrices(ref.t, np.array(est_m))
    res = rpe(est, ref, delta=1, planar=False)
    np.testing.assert_allclose(res.rot_errors_rad, 0.01, atol=1e-9)


def test_nees_closed_form_and_chi2_statistics():
    P = np.diag([4.0, 1.0, 0.25])
    e = np.array([[2.0, 1.0, 0.5]])
    assert nees(e, P[None])[0] == pytest.approx(3.0)
    # angle wrapping: a yaw error of 2 pi - 0.5 is an error of -0.5
    assert pose_nees([[2.0, 1.0, 2 * np.pi - 0.5]], P[None], [[0, 0, 0]])[0] == pytest.approx(3.0)
    rng = np.random.default_rng(0)
    A = rng.normal(size=(3, 3))
    cov = A @ A.T + np.eye(3)
    samples = rng.multivariate_normal(np.zeros(3), cov, size=20000)
    eps = nees(samples, np.broadcast_to(cov, (20000, 3, 3)))
    assert eps.mean() == pytest.approx(3.0, rel=0.03)
    with pytest.raises(InputError, match="positive definite"):
        nees(e, -P[None])
    with pytest.raises(InputError):
        nees(e, np.eye(2)[None])


def test_chi2_bounds():
    lo, hi = chi2_bounds(3, n_runs=1)
    assert (lo, hi) == pytest.approx((chi2.ppf(0.025, 3), chi2.ppf(0.975, 3)))
    lo50, hi50 = chi2_bounds(3, n_runs=50)
    assert lo50 < 3.0 < hi50 and hi50 - lo50 < hi - lo
    assert lo50 == pytest.approx(chi2.ppf(0.025, 150) / 50)
    with pytest.raises(InputError):
        chi2_bounds(0)


def test_unmatched_timestamps_are_an_error():
    ref = _loop(10)
    est = Trajectory(ref.t + 100.0, ref.xyz, ref.quat_xyzw)
    with pytest.raises(InputError, match="within"):
        ate(est, ref)
    with pytest.raises(InputError, match="unknown alignment"):
        ate(ref, ref, align="bogus")
