"""Incremental smoothing and mapping with GTSAM's iSAM2.

Pose2 variables ``X(k)``, Point2 landmarks ``L(j)``; a prior on ``X(0)``, a
``BetweenFactorPose2`` per odometry increment and a ``BearingRangeFactor2D`` per landmark
observation. Each step hands iSAM2 only the step's new factors and values: re-adding the
accumulated graph every step (as one GTSAM example does) counts every old measurement again,
which makes the marginals overconfident. ``step`` returns the current estimate of ``X(k)`` and
its marginal covariance; ``finalize`` the smoothed trajectory.

GTSAM's Pose2 covariances live in the body frame (its retraction perturbs the pose on the
right); they are rotated into the world ``x, y, yaw`` frame that the rest of locmap uses.
gtsam is imported on first use (it takes about half a second).
"""

from __future__ import annotations

import numpy as np

from locmap.errors import ConfigError, InputError
from locmap.localization import LogStep, PoseEstimate, register
from locmap.sensorlog import SensorNoise, as_noise
from locmap.trajectory import Trajectory
from slam.association import (
    DEFAULT_GATE,
    DEFAULT_NEW_THRESHOLD,
    DISCARD,
    NEW,
    check_association,
    check_probability,
    distinct_new,
    gaussian_innovations,
    gaussian_joint_nis,
    jcbb,
    nearest_neighbor,
)
from slam.models import check_step, inverse_observation, measurement_cov, motion_model

__all__ = ["ISAM2Slam", "body_to_world_cov"]

#: Standard deviation floor (m, rad) of the prior on X(0): a zero prior covariance (a start
#: anchored at the truth) is singular.
_PRIOR_FLOOR = 1e-6
#: Standard deviation floor (m, rad) of an odometry factor. A standstill under a noise model
#: without floors has zero std; at 1e-6 GTSAM's elimination reported an indeterminate system
#: on a 17k-step lunar log, so odometry is taken as no better than 0.1 mm / 0.1 mrad per step.
_ODOM_FLOOR = 1e-4


def _positive(name: str, value) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ConfigError(f"{name}: expected a number > 0, got {value!r}") from None
    if not (np.isfinite(v) and v > 0):
        raise ConfigError(f"{name}: must be a finite number > 0, got {value!r}")
    return v


def body_to_world_cov(yaw: float, cov_body) -> np.ndarray:
    """Rotate a Pose2 tangent-space covariance (3, 3) into world ``x, y, yaw``, symmetric."""
    c, s = np.cos(yaw), np.sin(yaw)
    J = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    P = J @ np.asarray(cov_body, dtype=float) @ J.T
    return 0.5 * (P + P.T)


class ISAM2Slam:
    """GTSAM iSAM2 smoother over Pose2 odometry and bearing-range landmark factors.

    Parameters
    ----------
    noise : SensorNoise or dict, optional
        Odometry (per-step std model) and landmark range / bearing noise; the log's own when
        built with ``make_localizer("isam2", log=log)``.
    association : {"auto", "known", "nn", "jcbb"}
        As for ``ekf-slam``. For ``nn`` and ``jcbb`` the predicted pose and the candidate
        landmarks' joint marginal covariance come from iSAM2 (``jointMarginalCovariance``), so
        the gates see the same cross-correlations as the EKF's.
    gate, new_threshold, jcbb_prob : float
        As for ``ekf-slam``.
    candidate_radius_m : float
        Unknown association only: landmarks whose estimate lies farther than this from every
        observed point of the step are not candidates (keeps the joint marginal small).
    relinearize_threshold : float
        iSAM2's relinearisation threshold on the delta of a variable (GTSAM's default 0.1).
    relinearize_skip : int
        Check for relinearisation every this many updates (GTSAM's default 10). With
        0.01 and 1 the per-step estimates follow the optimum more closely, at about twice
        the cost per step.
    final_batch : bool
        ``finalize`` polishes iSAM2's estimate with a batch Levenberg-Marquardt solve of the
        whole graph, so that the smoothed trajectory is the optimum and not iSAM2's
        partially relinearised approximation of it (once per run; a few ms per 1000 steps).
    """

    name = "isam2"
    uses_truth = False

    def __init__(
        self,
        noise: SensorNoise | dict | None = None,
        association: str = "auto",
        gate: float = DEFAULT_GATE,
        new_threshold: float = DEFAULT_NEW_THRESHOLD,
        jcbb_prob: float = 0.95,
        candidate_radius_m: float = 5.0,
        relinearize_threshold: float = 0.1,
        relinearize_skip: int = 10,
        final_batch: bool = True,
    ) -> None:
        self.noise = as_noise(noise)
        self._R = measurement_cov(self.noise)
        self.association, self.gate, self.new_threshold = check_association(
            association, gate, new_threshold
        )
        self.jcbb_prob = check_probability("jcbb_prob", jcbb_prob)
        self.candidate_radius_m = _positive("candidate_radius_m", candidate_radius_m)
        self.relinearize_threshold = _positive("relinearize_threshold", relinearize_threshold)
        if isinstance(relinearize_skip, bool) or not isinstance(relinearize_skip, int):
            raise ConfigError(f"relinearize_skip: expected an integer, got {relinearize_skip!r}")
        if relinearize_skip < 1:
            raise ConfigError(f"relinearize_skip: must be >= 1, got {relinearize_skip}")
        self.relinearize_skip = relinearize_skip
        if not isinstance(final_batch, bool):
            raise ConfigError(f"final_batch: expected true or false, got {final_batch!r}")
        self.final_batch = final_batch
        self._isam = None
        self.reset(PoseEstimate(0.0, 0.0, 0.0, np.zeros((3, 3))))

    # -- protocol -------------------------------------------------------------------------

    def reset(self, initial: PoseEstimate, *, seed: int | None = None) -> None:
        """Start a new graph at ``initial`` (iSAM2 draws no random numbers)."""
        import gtsam

        self._g = gtsam
        params = gtsam.ISAM2Params()
        params.setRelinearizeThreshold(self.relinearize_threshold)
        params.relinearizeSkip = self.relinearize_skip
        self._isam = gtsam.ISAM2(params)
        self._initial = initial
        self._k = -1
        self._pose = initial.se2
        self._pose_cov = initial.cov.copy()
        self._final = None  # the polished estimate after finalize
        self._lm: list[np.ndarray] = []  # latest estimate of each landmark
        self._ids: list[int] = []
        self._slot: dict[int, int] = {}
        self._t: list[float] = []
        self._rp: list[tuple[float, float]] = []
        self._r_noise = gtsam.noiseModel.Diagonal.Sigmas(
            np.array([self.noise.landmark_bearing_rad, self.noise.landmark_range_m])
        )

    def step(self, step: LogStep) -> PoseEstimate:
        """Add the step's odometry and landmark factors, update iSAM2, return ``X(k)``."""
        g = self._g
        X, L = g.symbol_shorthand.X, g.symbol_shorthand.L
        rng, brg, ids = check_step(step, self.name)
        z = np.column_stack([rng, brg])
        graph = g.NonlinearFactorGraph()
        values = g.Values()
        k = self._k + 1
        if k == 0:
            pred = self._initial.se2
            P0 = self._initial.cov
            cov_body = body_to_world_cov(-pred[2], P0) + _PRIOR_FLOOR**2 * np.eye(3)
            graph.add(
                g.PriorFactorPose2(X(0), g.Pose2(*pred), g.noiseModel.Gaussian.Covariance(cov_body))
            )
            pred_cov = P0
            F = None
        else:
            u = np.asarray(step.odom, dtype=float)
            pred, F, G = motion_model(self._pose, u)
            Q = self.noise.odom_cov(u)
            # a standstill with a noise model without floors has zero std: GTSAM needs > 0
            sig = np.maximum(np.sqrt(np.diag(Q)), _ODOM_FLOOR)
            graph.add(
                g.BetweenFactorPose2(X(k - 1), X(k), g.Pose2(*u), g.noiseModel.Diagonal.Sigmas(sig))
            )
            pred_cov = (F, G @ Q @ G.T)
        values.insert(X(k), g.Pose2(*pred))

        if z.shape[0]:
            mode = self.association
            if mode == "auto":
                mode = "known" if np.all(ids >= 0) else "nn"
            if mode == "known":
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
                        self._lm.append(np.full(2, np.nan))
                    slots.append(self._slot[lid])
                assign = np.array(slots, dtype=np.int64)
            else:
                assign = self._associate(z, pred, pred_cov, k, mode)
            new_pos = None
            for i in range(z.shape[0]):
                j = int(assign[i])
                if j == NEW:
                    j = len(self._ids)
                    self._ids.append(-1)
                    self._lm.append(np.full(2, np.nan))
                elif j < 0:
                    continue
                if np.isnan(self._lm[j][0]):  # first sighting: initial value from this step
                    if new_pos is None:
                        new_pos = inverse_observation(pred, z)[0]
                    self._lm[j] = new_pos[i]
                    values.insert(L(j), g.Point2(*new_pos[i]))
                graph.add(
                    g.BearingRangeFactor2D(
                        X(k), L(j), g.Rot2.fromAngle(float(z[i, 1])), float(z[i, 0]), self._r_noise
                    )
                )
        self._isam.update(graph, values)
        self._final = None
        est = self._isam.calculateEstimatePose2(X(k))
        self._pose = np.array([est.x(), est.y(), est.theta()])
        self._pose_cov = body_to_world_cov(est.theta(), self._isam.marginalCovariance(X(k)))
        self._k = k
        self._t.append(float(step.t))
        self._rp.append((float(step.imu[0]), float(step.imu[1])))
        return PoseEstimate.from_se2(self._pose, self._pose_cov)

    def finalize(self) -> Trajectory | None:
        """The smoothed trajectory: every pose ``X(0..k)`` re-estimated with all factors."""
        if self._k < 0:
            return None
        g = self._g
        X = g.symbol_shorthand.X
        values = self._isam.calculateEstimate()
        if self.final_batch:
            values = g.LevenbergMarquardtOptimizer(self._isam.getFactorsUnsafe(), values).optimize()
        self._final = values
        poses = np.array(
            [[p.x(), p.y(), p.theta()] for p in (values.atPose2(X(i)) for i in range(self._k + 1))]
        )
        rp = np.array(self._rp)
        return Trajectory.from_se2(
            np.array(self._t), poses, z=0.0, roll_rad=rp[:, 0], pitch_rad=rp[:, 1]
        )

    # -- maps -----------------------------------------------------------------------------

    def landmark_map(self) -> tuple[np.ndarray, np.ndarray]:
        """Landmark positions ``(K, 2)`` and their ids ``(K,)`` (-1 where not known).

        After ``finalize``, the smoothed (polished) positions; before, iSAM2's current ones.
        """
        L = self._g.symbol_shorthand.L
        if not self._ids:
            return np.zeros((0, 2)), np.zeros(0, dtype=np.int64)
        values = self._final if self._final is not None else self._isam.calculateEstimate()
        pos = np.array([np.asarray(values.atPoint2(L(j))) for j in range(len(self._ids))])
        return pos, np.array(self._ids, dtype=np.int64)

    def _refresh_landmarks(self, slots: list[int]) -> None:
        L = self._g.symbol_shorthand.L
        for j in slots:
            self._lm[j] = np.asarray(self._isam.calculateEstimatePoint2(L(j)), dtype=float)

    def _associate(self, z: np.ndarray, pred, pred_cov, k: int, mode: str) -> np.ndarray:
        """Unknown association against the landmarks near this step's observed points."""
        g = self._g
        X, L = g.symbol_shorthand.X, g.symbol_shorthand.L
        if not self._ids or k == 0:
            assign = np.full(z.shape[0], NEW, dtype=np.int64)
        else:
            self._refresh_landmarks(list(range(len(self._ids))))
            lms = np.array(self._lm)
            pts = inverse_observation(pred, z)[0]
            dist = np.linalg.norm(lms[None, :, :] - pts[:, None, :], axis=2)
            cand = np.flatnonzero((dist <= self.candidate_radius_m).any(axis=0))
            if cand.size == 0:
                assign = np.full(z.shape[0], NEW, dtype=np.int64)
            else:
                keys = [X(k - 1)] + [L(int(j)) for j in cand]
                joint = self._isam.jointMarginalCovariance(keys).fullMatrix()
                # body-frame pose block to world, then the odometry prediction to step k
                J = np.eye(joint.shape[0])
                c, s = np.cos(self._pose[2]), np.sin(self._pose[2])
                J[:2, :2] = [[c, -s], [s, c]]
                P = J @ joint @ J.T
                F, GQG = pred_cov
                P[:3, :] = F @ P[:3, :]
                P[:, :3] = P[:, :3] @ F.T
                P[:3, :3] += GQG
                P = 0.5 * (P + P.T)
                mean = np.concatenate([pred, lms[cand].reshape(-1)])
                nu, _, d2 = gaussian_innovations(mean, P, z, self._R)
                if mode == "jcbb":
                    local = jcbb(
                        d2,
                        gaussian_joint_nis(mean, P, self._R, nu),
                        gate=self.gate,
                        new_threshold=self.new_threshold,
                        prob=self.jcbb_prob,
                    )
                else:
                    local = nearest_neighbor(d2, gate=self.gate, new_threshold=self.new_threshold)
                assign = np.where(local >= 0, cand[np.clip(local, 0, None)], local)
        new = np.flatnonzero(assign == NEW)
        if new.size > 1:
            drop = np.setdiff1d(new, new[distinct_new(pred, z[new], self._R, self.new_threshold)])
            assign[drop] = DISCARD
        return assign


register(ISAM2Slam.name, ISAM2Slam, family="slam")
