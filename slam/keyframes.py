"""Keyframes of the 3-D iSAM2 smoother: blind steps folded into one between factor, and back.

With ``ISAM2Slam(keyframes=True)`` (:mod:`slam.isam3d`) a step without landmark observations
is no variable of the smoother: the poses are the observing steps (keyframes). This module
holds the three pieces of that bookkeeping that need no smoother state: the composition of the
odometry since the last keyframe, the covariance a blind step adds to it, and the placing of
every step after ``finalize`` from the smoothed keyframes.

Conventions are GTSAM's: a Pose3 tangent ``(omega, v)`` in the body frame, right
perturbations ``T Exp(xi)``.
"""

from __future__ import annotations

import itertools

import numpy as np

__all__ = ["blind_step_cov", "compose_odometry", "keyframe_trajectory"]


def blind_step_cov(cov6, imu_rp_rad: float, loose_tilt_std: float, floor: float) -> np.ndarray:
    """A blind step's odometry covariance ``(6, 6)`` for the composition of a between factor.

    ``cov6`` is the step's own between-factor covariance, whose relative tilt (the first two
    tangent axes, which the tilt noise alone enters) has the loose ``loose_tilt_std``: in the
    graph of every step, the step's attitude factor pins it. Folded into a keyframe's factor
    the step has no attitude factor, and a loose tilt would turn into height through the
    lever arm of the steps after it (the keyframes' z variance came out 16x that of every
    step's graph on a 300-step test log that observes every 4th step). So its
    relative tilt gets the std of two IMU attitudes, ``sqrt(2) max(imu_rp_rad, floor)``.
    """
    Q = np.array(cov6, dtype=float, copy=True)
    shift = 2.0 * max(imu_rp_rad, floor) ** 2 - loose_tilt_std**2
    Q[0, 0] += shift
    Q[1, 1] += shift
    return Q


def compose_odometry(acc, meas, Q):
    """``(M meas, Ad(meas^-1) S Ad(meas^-1)^T + Q)``: the odometry since a keyframe, extended.

    ``acc`` is ``(M, S)``, the relative pose (``gtsam.Pose3``) since the keyframe and its
    tangent covariance at its end, or None at the first step after the keyframe; ``meas`` the
    step's relative pose, ``Q`` its covariance (as the blind step's EKF prediction carries a
    marginal).
    """
    if acc is None:
        return meas, Q
    M, S = acc
    Ad = meas.inverse().AdjointMap()
    S = Ad @ S @ Ad.T + Q
    return M.compose(meas), 0.5 * (S + S.T)


def keyframe_trajectory(gtsam, values, step_kf, step_rel, kf_meas) -> np.ndarray:
    """Every step's smoothed pose ``(N, 4, 4)`` from the smoothed keyframes.

    Parameters
    ----------
    gtsam : module
    values : gtsam.Values
        The smoother's solution; ``X(j)`` for step 0 and every keyframe ``j``.
    step_kf : sequence of int
        Per step, the keyframe it follows (itself for a keyframe).
    step_rel : sequence of gtsam.Pose3 or None
        Per step, its odometry from that keyframe (None for a keyframe).
    kf_meas : mapping of int to gtsam.Pose3
        Per keyframe but step 0, the measurement of its between factor (the odometry from the
        keyframe before it).

    A blind step ``i`` after keyframe ``j`` is ``T_j M_ji Exp(a xi)``: its odometry from ``j``,
    with the fraction ``a = (i - j) / (b - j)`` of the correction ``xi = Log((T_j M_jb)^-1
    T_b)`` that the smoother put between ``j`` and the next keyframe ``b`` (none after the
    last keyframe: odometry alone).
    """
    X = gtsam.symbol_shorthand.X
    kf_pose = {j: values.atPose3(X(j)) for j in kf_meas}
    kf_pose[0] = values.atPose3(X(0))
    nxt = {}  # keyframe -> (next keyframe, correction)
    for a, b in itertools.pairwise(sorted(kf_pose)):
        pred = kf_pose[a].compose(kf_meas[b])
        nxt[a] = (b, gtsam.Pose3.Logmap(pred.between(kf_pose[b])))
    T = np.empty((len(step_kf), 4, 4))
    for i, (j, rel) in enumerate(zip(step_kf, step_rel, strict=True)):
        if rel is None:
            T[i] = kf_pose[j].matrix()
            continue
        pose = kf_pose[j].compose(rel)
        if j in nxt:
            b, xi = nxt[j]
            pose = pose.compose(gtsam.Pose3.Expmap(((i - j) / (b - j)) * xi))
        T[i] = pose.matrix()
    return T
