"""The 3-D (height-observing) mode of :class:`slam.isam.ISAM2Slam`: Pose3 states, Point3 landmarks.

Entered when the log's steps carry landmark elevations (SensorLog format 2). The graph:

* ``X(k)``: ``gtsam.Pose3`` (``T_world_base``), ``L(j)``: ``gtsam.Point3``;
* a prior on ``X(0)``: ``x, y, z, yaw`` from the initial estimate, roll and pitch left to
  the attitude factor;
* per step a ``BetweenFactorPose3`` built from the wheel odometry ``(dx, dy, dyaw)`` (the
  horizontal SE(2) increment in the previous heading frame) and the IMU's roll and pitch:
  the relative rotation ``R_rp(k-1)^T Rz(dyaw) R_rp(k)`` and the relative translation
  ``R_rp(k-1)^T (dx, dy, dz)`` with ``dz = -sin(pitch) dx + cos(pitch) sin(roll) dy`` along
  the mean attitude of the step (as :func:`slam.models3d.motion_model3`). Its noise: the
  odometry's (:meth:`SensorNoise.odom_std`), a height process noise of ``z_std_per_m`` per
  metre driven, and a loose relative tilt: roll and pitch come from the attitude factors,
  so the odometry factor must not count the IMU a second time (for the same reason the
  IMU's share of the EKF's height noise, :func:`slam.ekf3d.height_process_var`, is not
  added: the uncertain tilt of ``X(k-1)`` already carries it into the height);
* per pose an ``AttitudeFactorPose3`` from the IMU's roll and pitch (the body's up axis
  ``R_rp^T e_z`` must map to the world's), sigma ``imu_rp_rad``;
* per observation a ``BearingRangeFactor3D``: the levelled-frame measurement (horizontal
  range ``r``, bearing ``b``, elevation ``e``) is the point ``p_level = (r cos b, r sin b,
  r tan e)``, turned into the base frame with the IMU's roll and pitch, ``p_base = R_rp^T
  p_level``, and observed as ``Unit3(p_base), |p_base|``; its Gaussian noise is the
  SensorNoise of ``(r, b, e)`` carried through that map to Unit3's local coordinates and the
  range.

GTSAM's Pose3 tangent is ``(omega, v)`` in the body frame (it perturbs on the right);
:func:`xyz_yaw_cov` turns a marginal into the world ``x, y, z, yaw`` covariance that
:class:`~locmap.localization.PoseEstimate` carries. Each step's estimate and marginal come
from the root clique (:func:`root_marginal`); a step without observations waits for the next
observing one (``fold_blind_steps``), its estimate an EKF step of the previous one through
the odometry and the attitude factor. With ``keyframes`` (the default) such a step is no
variable at all: the poses are the observing steps, and each between factor composes the
odometry since the keyframe before (its blind steps' relative tilt at the IMU's accuracy,
their attitude factors being gone). Spatial keyframes (``keyframe_spacing_m > 0``, off by
default) thin the observing steps too: one is a keyframe only after that much path, or at a
landmark's first sighting or revisit; the others' observations are left out and they are
blind steps (:meth:`Pose3Steps._is_keyframe`). With ``update_every = n > 1`` iSAM2 gets the
observing steps' factors n at a time (the graph and its optimum stay the same; the estimates
in between are blind steps').
"""

from __future__ import annotations

import math

import numpy as np
from scipy.linalg.lapack import dtrtri

from locmap.errors import ConfigError, InputError
from locmap.localization import LogStep, PoseEstimate
from locmap.trajectory import Trajectory
from slam.association import DISCARD, NEW, jcbb, nearest_neighbor
from slam.ekf3d import (
    distinct_new3,
    gate_3dof,
    innovations3,
    joint_nis3,
    step_elevations,
)
from slam.factors3d import (
    _E_Z,
    _FLOOR,
    TILT_STD_RAD,
    _landmark_rows,
    _rot_z,
    landmark_measurement3,
    odometry_between3,
    prior_cov6,
    rot_roll_pitch,
    unit3_basis,
    xyz_yaw_cov,
    xyz_yaw_jacobian,
)
from slam.keyframes import blind_step_cov, compose_odometry, keyframe_trajectory
from slam.models import check_step
from slam.models3d import inverse_observation3, measurement_cov3

# the factor helpers live in slam.factors3d; re-exported, as they were defined here before
__all__ = [
    "TILT_STD_RAD",
    "landmark_measurement3",
    "odometry_between3",
    "prior_cov6",
    "root_marginal",
    "rot_roll_pitch",
    "unit3_basis",
    "xyz_yaw_cov",
    "xyz_yaw_jacobian",
]

#: Spatial keyframes (``ISAM2Slam(keyframe_spacing_m=, keyframe_revisit_m=)``), in m of path.
KEYFRAME_SPACING_M = 0.0
KEYFRAME_REVISIT_M = 5.0
#: Standard deviation (m) of the prior on the start height when the initial estimate has none.
Z_UNKNOWN_STD_M = 10.0
_PRIOR_FLOOR = 1e-6
#: The ``x, y, yaw`` block of an ``x, y, z, yaw`` matrix.
_XY_YAW = np.ix_([0, 1, 3], [0, 1, 3])


def root_marginal(isam, key) -> tuple[np.ndarray, np.ndarray]:
    """The Gauss-Newton step and the marginal covariance of ``key``, from its marginal factor.

    Exact for any key (the mean of a Gaussian marginal is that part of the joint optimum);
    for a variable of the Bayes tree's root clique (the newest pose: iSAM2 orders the keys
    of the new factors last) it comes from the root alone, so it costs the same at every
    step, whereas ``calculateEstimate`` first brings the whole ``delta`` up to date
    (wildfire back-substitution, which grows with the tree).

    Returns
    -------
    delta : (d,) ndarray
        ``key``'s part of the solution, to retract its linearization point by.
    cov : (d, d) ndarray
        Its marginal covariance, in the tangent space (as ``marginalCovariance``).
    """
    f = isam.marginalFactor(key)
    R_inv, info = dtrtri(f.R())  # R is upper triangular: 1/8 of np.linalg.inv's time
    if info:
        raise RuntimeError(f"root_marginal: singular marginal factor of key {key} (dtrtri {info})")
    cov = R_inv @ R_inv.T
    return R_inv @ f.d(), 0.5 * (cov + cov.T)


#: Tangent basis of the world's up axis (the attitude factors' reference direction).
_B_UP = unit3_basis(_E_Z)[0]


class Pose3Steps:
    """The 3-D mode of :class:`slam.isam.ISAM2Slam` (a mixin: it reads the smoother's state).

    It uses ``self._g`` (gtsam), ``self._isam``, ``self.noise``, ``self.z_std_per_m``, the
    association settings and the bookkeeping lists ``_t``, ``_ids``, ``_slot``, ``_lm``.
    """

    @property
    def pose_cov4(self) -> np.ndarray | None:
        """The ``x, y, z, yaw`` marginal covariance (4, 4) of the last step (3-D mode), or None.

        :class:`~locmap.localization.PoseEstimate` carries its ``x, y, yaw`` block and the
        ``z`` variance, not the cross terms of ``z``; the 4-DoF NEES needs them.
        """
        return None if self._cov4 is None else self._cov4.copy()

    def _enter_3d(self) -> None:
        if self.noise.landmark_elevation_rad <= 0:
            raise ConfigError(
                f"{self.name}: noise: landmark_elevation_rad must be > 0 for 3-D SLAM "
                f"(got {self.noise.landmark_elevation_rad})"
            )
        g = self._g
        if self.update_every > 1:  # relinearisation checks scaled to the batches (_new_isam)
            self._isam = self._new_isam()
        self._att_noise = g.noiseModel.Isotropic.Sigma(2, max(self.noise.imu_rp_rad, _FLOOR))
        self._up = g.Unit3(_E_Z)
        # the 2-dof gates as 3-dof quantiles of the same probabilities (slam.ekf3d)
        self._gates3 = (gate_3dof(self.gate), gate_3dof(self.new_threshold))
        self._pose3 = None  # gtsam.Pose3 estimate of X(k)
        self._cov4 = None  # its x, y, z, yaw marginal covariance
        self._rp_prev = None
        self._R_rp_prev = None  # rot_roll_pitch(*self._rp_prev)
        self._cov_rbe = measurement_cov3(self.noise)
        self._cov6 = None  # its tangent marginal
        # steps without observations wait for the next observing step (fold_blind_steps)
        self._pending_graph, self._pending_values = g.NonlinearFactorGraph(), g.Values()
        # every factor handed to iSAM2, for the QR rebuild of a failed Cholesky update
        self._graph3 = g.NonlinearFactorGraph()
        # keyframes (fold_blind_steps and keyframes): the odometry composed since the last
        # keyframe (Pose3, 6x6 tangent covariance at its end), and per step its keyframe
        # (the last entry: the current one) and its pose relative to it (None for a keyframe)
        self._acc = None
        self._step_kf: list[int] = []
        self._step_rel: list = []
        self._kf_meas: dict[int, object] = {}  # keyframe step -> its between measurement
        # spatial keyframes (keyframe_spacing_m): the path driven (m), at the last step whose
        # observations entered the smoother, and at each landmark's last factor
        self._path_m = 0.0
        self._kf_path_m = 0.0
        self._lm_path: dict[int, float] = {}
        self._n_observing = 0  # observing steps so far (update_every)

    def _update3(self, graph, values) -> None:
        """``self._isam.update(graph, values)``; a failed automatic Cholesky goes on with QR.

        With ``factorization=None`` the 3-D mode eliminates with Cholesky (1.6-1.75x faster than
        QR on the demo's 14k-step coverage log, the same trajectory to 1e-10 m). Where that
        fails ("Indeterminate linear system": near-singular normal equations, as at the
        standing end of the mars-v2 coverage log) the smoother is rebuilt once with QR from
        every factor so far, linearised at iSAM2's last linearisation point, and goes on with
        QR (:attr:`qr_fallback_step` records the step). An explicit ``factorization``
        never falls back.
        """
        self._graph3.push_back(graph)
        try:
            self._isam.update(graph, values)
        except RuntimeError as exc:
            if not self._may_fall_back(exc):
                raise
            self._rebuild_with_qr(values)

    def _may_fall_back(self, exc: RuntimeError) -> bool:
        """Whether ``exc`` is a failed automatic Cholesky that QR may redo (once)."""
        automatic = self.factorization is None and self.qr_fallback_step is None
        return automatic and "Indeterminate linear system" in str(exc)

    def _rebuild_with_qr(self, values) -> None:
        g = self._g
        init = g.Values(self._isam.getLinearizationPoint())
        for key in values.keys():  # variables the failed update had not added yet
            if not init.exists(key):
                if chr(g.Symbol(key).chr()) == "x":
                    init.insert(key, values.atPose3(key))
                else:
                    init.insert(key, values.atPoint3(key))
        self._isam = self._new_isam(factorization="qr")
        self._isam.update(self._graph3, init)
        self.qr_fallback_step = self._k

    def _step3(self, step: LogStep) -> PoseEstimate:
        g = self._g
        X, L = g.symbol_shorthand.X, g.symbol_shorthand.L
        rng, brg, ids = check_step(step, self.name)
        elev = step_elevations(step, self.name)
        z = np.column_stack([rng, brg, elev])
        rp = np.asarray(step.imu, dtype=float)[:2]
        R_rp = rot_roll_pitch(*rp)
        graph, values = g.NonlinearFactorGraph(), g.Values()
        k = self._k + 1
        assign = None
        if k == 0:
            init = self._initial
            z0 = 0.0 if init.z is None else init.z
            var_z0 = Z_UNKNOWN_STD_M**2 if init.z is None else init.z_var
            pose = g.Pose3(g.Rot3(_rot_z(init.yaw) @ R_rp), np.array([init.x, init.y, z0]))
            idx = np.array([0, 1, 3])
            P4 = np.zeros((4, 4))
            P4[np.ix_(idx, idx)] = init.cov
            P4[2, 2] = var_z0
            # floors: a start anchored at the truth has a singular covariance (slam.isam)
            cov6 = prior_cov6(pose.rotation().matrix(), P4) + _PRIOR_FLOOR**2 * np.eye(6)
            graph.add(g.PriorFactorPose3(X(0), pose, g.noiseModel.Gaussian.Covariance(cov6)))
        else:
            u = np.asarray(step.odom, dtype=float)
            Rm, tm, cov6 = odometry_between3(
                u,
                self._rp_prev,
                rp,
                self.noise,
                self.z_std_per_m,
                R_prev=self._R_rp_prev,
                R_cur=R_rp,
            )
            meas = g.Pose3(g.Rot3(Rm), tm)
            self._odom = (meas, cov6)
            pose = self._pose3.compose(meas)
            self._path_m += math.hypot(u[0], u[1])
            if z.shape[0] and self.keyframe_spacing_m > 0:
                # spatial keyframes: associate first, then keep the observations only at a
                # keyframe (slam.isam's keyframe_spacing_m); the others' step is a blind one
                if self._keyframes_on():
                    self._from = (self._step_kf[-1], *compose_odometry(self._acc, meas, cov6))
                else:
                    self._from = (k - 1, meas, cov6)
                assign = self._observe(z, ids, pose, k, step)
                if not self._is_keyframe(assign):
                    z, assign = z[:0], None
                    self.spaced_out_steps += 1
            if self._keyframes_on():
                # the odometry since the last keyframe, composed: one between factor per
                # keyframe (a blind step's tilt at the IMU's accuracy, slam.keyframes)
                Q = cov6
                if z.shape[0] == 0:  # a blind step (keyframes imply fold_blind_steps)
                    Q = blind_step_cov(cov6, self.noise.imu_rp_rad, TILT_STD_RAD, _FLOOR)
                self._acc = compose_odometry(self._acc, meas, Q)
                self._from = (self._step_kf[-1], *self._acc)
            else:
                self._from = (k - 1, meas, cov6)
        b_up = R_rp[2].copy()  # R_rp^T e_z: the world's up axis in the base frame
        if k > 0 and z.shape[0] == 0 and self.fold_blind_steps:
            # no observation: X(k)'s marginal is X(k-1)'s carried through the odometry and
            # conditioned on the attitude measurement (a small EKF step); with keyframes the
            # step is no variable, else its factors wait for the next update
            est, cov6 = self._blind_update(pose, b_up)
            if self._keyframes_on():
                self._step_kf.append(self._step_kf[-1])
                self._step_rel.append(self._acc[0])
            else:
                self._add_pose_factors(graph, k, b_up)
                self._pending_graph.push_back(graph)
                self._pending_values.insert(X(k), est)
            return self._estimate(k, step, rp, R_rp, est, cov6)
        self._add_pose_factors(graph, k, b_up)
        if self._keyframes_on():
            if k > 0:
                self._kf_meas[k] = self._from[1]
                self._acc = None
            self._step_kf.append(k)
            self._step_rel.append(None)
        values.insert(X(k), pose)
        if z.shape[0]:
            if assign is None:
                assign = self._observe(z, ids, pose, k, step)
            self._kf_path_m = self._path_m
            p_base, covs, ranges = _landmark_rows(z, R_rp, self._cov_rbe)
            x_k, covariance = X(k), g.noiseModel.Gaussian.Covariance
            for i, j in enumerate(assign.tolist()):
                if j == NEW:
                    j = len(self._ids)
                    self._ids.append(-1)
                    self._lm.append(np.full(3, np.nan))
                elif j < 0:
                    continue
                self._lm_path[j] = self._path_m
                if math.isnan(self._lm[j][0]):  # first sighting: initial value from this step
                    self._lm[j] = np.asarray(pose.transformFrom(p_base[i]), dtype=float)
                    values.insert(L(j), self._lm[j])
                graph.add(
                    g.BearingRangeFactor3D(
                        x_k, L(j), g.Unit3(p_base[i]), ranges[i], covariance(covs[i])
                    )
                )
        self._n_observing += 1
        if k > 0 and self._n_observing % self.update_every and not self._unknown(ids):
            # update_every: the step's factors wait for the next handover; its estimate is
            # the blind step's (the odometry and the attitude, not the observations)
            self._pending_graph.push_back(graph)
            self._pending_values.insert(values)
            est, cov6 = self._blind_update(pose, b_up)
            return self._estimate(k, step, rp, R_rp, est, cov6)
        if self._pending_values.size():
            self._pending_graph.push_back(graph)
            self._pending_values.insert(values)
            graph, values = self._pending_graph, self._pending_values
            self._pending_graph, self._pending_values = g.NonlinearFactorGraph(), g.Values()
        self._update3(graph, values)
        try:
            est, cov6 = self._newest_marginal(k, pose)
        except RuntimeError as exc:  # marginals eliminate too (with the same factorization)
            if not self._may_fall_back(exc):
                raise
            self._rebuild_with_qr(g.Values())
            est, cov6 = self._newest_marginal(k, pose)
        return self._estimate(k, step, rp, R_rp, est, cov6)

    def _newest_marginal(self, k: int, pose):
        X = self._g.symbol_shorthand.X
        if self.root_marginal is not False:
            delta, cov6 = root_marginal(self._isam, X(k))
            return pose.retract(delta), cov6
        return self._isam.calculateEstimatePose3(X(k)), self._isam.marginalCovariance(X(k))

    def _blind_update(self, pose, b_up):
        """EKF step of a pose without observations: ``(estimate, tangent covariance)``.

        Prediction: ``P = Ad(m^-1) P Ad(m^-1)^T + Q`` for the step's odometry ``m`` (right
        perturbations). Update with the attitude factor ``e = B^T R b`` (GTSAM's Unit3
        error of the world's up axis against the measured ``b`` turned into the world),
        ``de / d omega = -B^T R [b]x``.
        """
        meas, Q = self._odom
        Ad = meas.inverse().AdjointMap()
        P = Ad @ self._cov6 @ Ad.T + Q
        R = pose.rotation().matrix()
        B = _B_UP
        e = B.T @ (R @ b_up)
        H = np.zeros((2, 6))
        H[:, :3] = -B.T @ R @ _skew(b_up)
        S = H @ P @ H.T + self._att_noise.sigma() ** 2 * np.eye(2)
        K = np.linalg.solve(S, H @ P).T
        I_KH = np.eye(6) - K @ H
        P = I_KH @ P @ I_KH.T + self._att_noise.sigma() ** 2 * K @ K.T  # Joseph form
        return pose.retract(-K @ e), 0.5 * (P + P.T)

    def _flush(self) -> None:
        """Hand iSAM2 the steps that are waiting (``finalize``, unknown association)."""
        if self._pending_values.size():
            self._update3(self._pending_graph, self._pending_values)
            g = self._g
            self._pending_graph, self._pending_values = g.NonlinearFactorGraph(), g.Values()

    def _estimate(self, k: int, step: LogStep, rp, R_rp, est, cov6) -> PoseEstimate:
        self._final = None
        T = est.matrix()
        R = T[:3, :3]
        P4 = xyz_yaw_cov(R, cov6)
        self._pose3, self._cov6, self._cov4 = est, cov6, P4
        self._rp_prev, self._R_rp_prev = rp, R_rp
        self._k = k
        self._t.append(float(step.t))
        self._causal.append(T)
        return PoseEstimate(
            float(T[0, 3]),
            float(T[1, 3]),
            math.atan2(R[1, 0], R[0, 0]),
            P4[_XY_YAW],
            T_world_base=T,
            z=float(T[2, 3]),
            z_var=max(float(P4[2, 2]), 0.0),
        )

    def _observe(self, z, ids, pose, k: int, step: LogStep) -> np.ndarray:
        """The step's association (:meth:`_assign3`).

        An unknown association needs the joint marginal with ``X(k-1)``: the waiting steps are
        handed to iSAM2 first.
        """
        if self._unknown(ids):
            self._flush()
        return self._assign3(z, ids, pose, k, step)

    def _unknown(self, ids: np.ndarray) -> bool:
        """Whether the step's observations are associated by their innovations (no ids)."""
        return self.association in ("nn", "jcbb") or (
            self.association == "auto" and bool(np.any(ids < 0))
        )

    def _is_keyframe(self, assign: np.ndarray) -> bool:
        """Whether an observing step's observations enter the smoother (spatial keyframes).

        Yes once ``keyframe_spacing_m`` of path has passed since the last keyframe, or when it
        sees a new landmark or one without a factor for ``keyframe_revisit_m`` of path (a
        first sighting or a revisit: the loop closures stay).
        """
        s = self._path_m
        if s - self._kf_path_m >= self.keyframe_spacing_m:
            return True
        for j in assign.tolist():
            if j == NEW:
                return True
            if j >= 0 and s - self._lm_path.get(j, -math.inf) >= self.keyframe_revisit_m:
                return True
        return False

    def _assign3(self, z, ids, pose, k: int, step: LogStep) -> np.ndarray:
        """Map slots (or NEW / DISCARD) of the step's observations ``z (m, 3)``."""
        mode = self.association
        if mode == "auto":
            mode = "known" if np.all(ids >= 0) else "nn"
        if mode != "known":
            return self._associate3(z, pose, k, mode)
        return self._known_slots(step, ids, dim=3)

    def _known_slots(self, step: LogStep, ids: np.ndarray, dim: int) -> np.ndarray:
        """Landmark slots of known ids (a new id gets a new slot with a NaN position ``(dim,)``)."""
        if np.any(ids < 0):
            i = int(np.flatnonzero(ids < 0)[0])
            raise InputError(
                f"{self.name}: step {step.index}: landmark_id[{i}] = -1 but "
                "association='known' needs ids (use 'nn' or 'jcbb')"
            )
        slots = []
        for lid in ids.tolist():
            if lid not in self._slot:
                self._slot[lid] = len(self._ids)
                self._ids.append(lid)
                self._lm.append(np.full(dim, np.nan))
            slots.append(self._slot[lid])
        return np.array(slots, dtype=np.int64)

    def _associate3(self, z, pose, k: int, mode: str) -> np.ndarray:
        """Unknown association on the full range-bearing-elevation innovation (3 dof).

        As the planar ``_associate``: the landmarks near the step's observed points are the
        candidates; their joint marginal with ``X(k-1)`` (iSAM2's, with the cross terms) is
        carried to step ``k`` through the step's odometry (in Pose3's tangent space, as the
        between factor composes), turned into ``x, y, z, yaw``, and gated with the 3-dof
        gates of :mod:`slam.ekf3d`.
        """
        g = self._g
        X, L = g.symbol_shorthand.X, g.symbol_shorthand.L
        R3 = measurement_cov3(self.noise)
        R = pose.rotation().matrix()
        t = pose.translation()
        mean4 = np.array([t[0], t[1], t[2], np.arctan2(R[1, 0], R[0, 0])])
        gate, new = self._gates3
        assign = np.full(z.shape[0], NEW, dtype=np.int64)
        if self._ids and k > 0:
            for j in range(len(self._ids)):
                self._lm[j] = np.asarray(self._isam.calculateEstimatePoint3(L(j)), dtype=float)
            lms = np.array(self._lm)
            pts = inverse_observation3(mean4, z)[0]
            dist = np.linalg.norm(lms[None, :, :] - pts[:, None, :], axis=2)
            cand = np.flatnonzero((dist <= self.candidate_radius_m).any(axis=0))
            if cand.size:
                j0, M, S = self._from  # X(k-1), or the last keyframe, and the odometry since
                keys = [X(j0)] + [L(int(j)) for j in cand]
                joint = self._isam.jointMarginalCovariance(keys).fullMatrix()
                # X(j0)'s tangent -> X(k)'s (xi_k = Ad(m^-1) xi_j0 + xi_m, the between
                # factor's), then x, y, z, yaw of the predicted pose; landmarks are world points
                A = np.eye(joint.shape[0])
                A[:6, :6] = M.inverse().AdjointMap()
                P = A @ joint @ A.T
                P[:6, :6] += S
                J = np.zeros((4 + 3 * cand.size, joint.shape[0]))
                J[:4, :6] = xyz_yaw_jacobian(R)
                J[4:, 6:] = np.eye(3 * cand.size)
                P = J @ P @ J.T
                P = 0.5 * (P + P.T)
                mean = np.concatenate([mean4, lms[cand].reshape(-1)])
                nu, _, d2 = innovations3(mean, P, z, R3)
                if mode == "jcbb":
                    local = jcbb(
                        d2,
                        joint_nis3(mean, P, R3, nu),
                        gate=gate,
                        new_threshold=new,
                        prob=self.jcbb_prob,
                        dof=3,
                    )
                else:
                    local = nearest_neighbor(d2, gate=gate, new_threshold=new)
                assign = np.where(local >= 0, cand[np.clip(local, 0, None)], local)
        fresh = np.flatnonzero(assign == NEW)
        if fresh.size > 1:
            keep = fresh[distinct_new3(mean4, z[fresh], R3, new)]
            assign[np.setdiff1d(fresh, keep)] = DISCARD
        return assign

    def _finalize3(self) -> Trajectory:
        """The smoothed full 3-D trajectory (see :meth:`slam.isam.ISAM2Slam.finalize`)."""
        g = self._g
        X = g.symbol_shorthand.X
        self._flush()
        values = self._isam.calculateEstimate()
        if self.final_batch:
            values = g.LevenbergMarquardtOptimizer(self._isam.getFactorsUnsafe(), values).optimize()
        self._final = values
        if not self._keyframes_on():
            T = np.array([values.atPose3(X(i)).matrix() for i in range(self._k + 1)])
        else:
            T = keyframe_trajectory(self._g, values, self._step_kf, self._step_rel, self._kf_meas)
        return Trajectory.from_matrices(np.array(self._t), T)

    def _add_pose_factors(self, graph, k: int, b_up) -> None:
        """``X(k)``'s between factor from ``self._from`` (none at step 0) and attitude factor."""
        g = self._g
        X = g.symbol_shorthand.X
        if k > 0:
            j, M, S = self._from
            graph.add(g.BetweenFactorPose3(X(j), X(k), M, g.noiseModel.Gaussian.Covariance(S)))
        graph.add(g.AttitudeFactorPose3(X(k), self._up, self._att_noise, g.Unit3(b_up)))

    def _keyframes_on(self) -> bool:
        return self.fold_blind_steps and self.keyframes


def _skew(v) -> np.ndarray:
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])
