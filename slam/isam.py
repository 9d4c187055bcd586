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

**3-D mode** (the log's steps carry landmark elevations, SensorLog format 2): Pose3 states,
Point3 landmarks, odometry + IMU ``BetweenFactorPose3``, an attitude factor per pose from the
IMU's roll and pitch and ``BearingRangeFactor3D`` observations (:mod:`slam.isam3d`). ``step``
then returns the full pose (``T_world_base``) with ``z``, ``z_var`` and the ``x, y, yaw``
marginal; ``finalize`` the smoothed full 3-D trajectory. The mode is set by the first step;
planar mode (no elevations) is the Pose2 graph above, unchanged.

Cost per step. Three parts grow with the graph (measured with gtsam 4.3.0): (1)
``calculateEstimate`` first brings the whole solution ``delta`` up to date (wildfire
back-substitution): on a 17k-step 3-D loop log 15 ms of a 25 ms step at the end.
``root_marginal`` reads ``X(k)``'s estimate and covariance from its marginal factor in the
root clique instead (constant cost, the same numbers to ~1e-14; on by default in 3-D mode).
(2) gtsam 4.3.0's ``ISAM2::update`` walks the whole Bayes tree after every update (it counts
its nonzeros for ``ISAM2Result::treeNnz``; upstream made that opt-in after 4.3.0), whatever
the settings, and its relinearisation checks (every ``relinearize_skip`` updates) bring the
deferred ``delta`` up to date. (3) A re-eliminated landmark's factors are all scanned, so a
landmark seen m times costs O(m) each time it is seen again. So in 3-D mode steps without
observations do not update iSAM2 at all (``fold_blind_steps``): a coverage log with
landmarks at 5 Hz of 20 Hz steps updates it on a fifth of its steps. Marginalising old
poses (gtsam's fixed-lag smoother) would bound (2) and (3) but fills in the landmarks it
keeps: 10-15 ms per step on a 60-landmark loop, so it is not used. On the demo's coverage log
(14k steps, lanes 1.5 m apart) (3) is what is left: the update time follows the variables
re-eliminated (correlation 0.82), relinearisation settings and gtsam-develop 4.3.2.dev in place of
4.3.0 do not change it (docs/experiments.md, "Speed").
"""

from __future__ import annotations

import numpy as np

from locmap.errors import ConfigError, InputError
from locmap.localization import LogStep, PoseEstimate, register
from locmap.localizers import bind_params, check_count, check_flag, check_number
from locmap.sensorlog import SensorNoise, as_noise
from locmap.trajectory import Trajectory
from slam.association import (
    DEFAULT_GATE,
    DEFAULT_NEW_THRESHOLD,
    DISCARD,
    NEW,
    check_association,
    check_common_params,
    check_probability,
    distinct_new,
    gaussian_innovations,
    gaussian_joint_nis,
    jcbb,
    nearest_neighbor,
)
from slam.isam3d import KEYFRAME_REVISIT_M, KEYFRAME_SPACING_M, Pose3Steps, root_marginal
from slam.models import check_step, inverse_observation, measurement_cov, motion_model
from slam.models3d import DEFAULT_Z_STD_PER_M

__all__ = ["ISAM2Slam", "body_to_world_cov"]

#: The largest ``update_every``, the largest measured (40 s of observations waiting on
#: lunar-v2's coverage log, at 5 Hz): the same smoothed path within 5 mm.
MAX_UPDATE_EVERY = 200
#: iSAM2's elimination methods (``factorization``).
FACTORIZATIONS = ("qr", "cholesky")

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


class ISAM2Slam(Pose3Steps):
    """GTSAM iSAM2 smoother over odometry and bearing-range(-elevation) landmark factors.

    Pose2 / Point2 on planar logs; Pose3 / Point3 on logs whose steps carry elevations.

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
    z_std_per_m : float
        3-D mode: height process noise of the odometry factor, in m per metre driven (std
        of one step ``z_std_per_m * hypot(dx, dy)``), for what odometry along the IMU
        attitude misses.
    root_marginal : bool or None
        Take each step's estimate and covariance of ``X(k)`` from its marginal factor in the
        Bayes tree's root clique (:func:`slam.isam3d.root_marginal`, constant cost) instead
        of ``calculateEstimate`` + ``marginalCovariance`` (whose back-substitution of the
        whole ``delta`` grows with the graph: 20-40 % of a step on 6-7k-step logs). The same
        numbers to ~1e-14 per step; the smoothed trajectory moves by < 1e-6 m. None: on in 3-D
        mode, off in planar mode, whose numbers stay those of the Pose2 smoother bit for bit.
    fold_blind_steps : bool
        3-D mode: a step without landmark observations does not update iSAM2. Its estimate
        is the last one composed with the odometry since, with that marginal propagated and
        conditioned on the step's attitude measurement (what iSAM2 would give, to first
        order). On a coverage log whose landmarks come at 5 Hz of 20 Hz steps this hands
        iSAM2 a fifth of the updates. What becomes of the step's factors is ``keyframes``'
        choice.
    keyframes : bool
        3-D mode with ``fold_blind_steps``: a blind step is not a variable of the smoother.
        Its odometry joins the next observing step's between factor (composed, with the
        composed covariance), so the smoother's poses are the observing steps (keyframes),
        and ``finalize`` places each blind step by its odometry from the keyframe before it,
        with its share of the smoother's correction up to the next keyframe. Its attitude
        measurement enters its causal estimate, not the graph (its relative tilt enters the
        composition at the IMU's accuracy, :mod:`slam.keyframes`). iSAM2's cost per update
        grows with the number of its cliques (gtsam 4.3.0's destructor of the re-eliminated
        top visits every clique of the tree, docs/experiments.md "Keyframes"): on lunar-v2's
        97k-step coverage log this takes 319 s against 573. False: every step is a variable
        (its factors wait for the next update), as before.
    keyframe_spacing_m : float
        3-D mode: spatial keyframes. An observing step's observations enter the smoother only
        once this much path (m, horizontal) has passed since the last step whose observations
        did, or when one of them is a landmark's first sighting or a revisit
        (``keyframe_revisit_m``); the other observing steps are blind steps (the association
        still runs on them). Information is left out, none is counted twice, so the
        estimate stays consistent. Fewer poses and factors: at 0.25 m (revisit 2 m) 0.6-0.7x
        the time per step on the demo's coverage logs and 0.5-0.7x on lunar-v2's, for a
        12-20 % larger aligned ATE and a less well pinned absolute heading (which the plain
        ATE and the map see: docs/experiments.md, "Spatial keyframes"). 0 (default): every
        observing step is a keyframe.
    keyframe_revisit_m : float
        With ``keyframe_spacing_m``: a landmark without a factor for this much path makes a
        keyframe when seen again, so that every pass over a landmark ties in.
    update_every : int
        3-D mode: hand iSAM2 the observing steps' factors this many at a time (1 to
        :data:`MAX_UPDATE_EVERY`). The graph is the same, and so is the smoothed trajectory
        of ``finalize`` (its batch solve: within 5 mm of every step's update on the demo's
        and lunar-v2's coverage logs at 10, 50 and 200); what changes is the per-step (causal)
        estimate between two handovers, which is that of a blind step (odometry and
        attitude, the observations waiting), and so the height variances the map's variance
        layer gets. iSAM2's cost per update grows with the graph, and this many steps share
        one: at 50, 0.24-0.32x the time per step on those logs, and nearly flat in their
        length (docs/experiments.md, "Batched updates"). iSAM2's relinearisation check then
        comes every ``relinearize_skip // n`` updates (at least every one), about as often
        per step as without batches. Known ids only: a step associated by its innovations
        (``nn``, ``jcbb``, or ``auto`` without ids) updates at once, as its association
        needs the joint marginal and the pose of the steps before (``auto`` still scales
        the check). 1 (default): every observing step updates.
    factorization : {"qr", "cholesky"} or None
        How iSAM2 eliminates its cliques (GTSAM's ``ISAM2Params.factorization``). Cholesky
        works on the normal equations, whose condition number is the square of the
        Jacobian's; QR works on the Jacobian itself. A 3-D graph mixes stiff odometry steps
        (0.1 mm floors on a standing rover) with a 0.1 rad tilt freedom per step and hundreds
        of blind steps, and Cholesky can fail there ("Indeterminate linear system": the 208k-step
        mars-v2 coverage log of seed 0 does, at its last, standing step), where QR does not.
        QR costs about 15 % more per median step and 1.6-1.75x as much over the demo's 14k-step
        coverage log (the re-eliminations of landmarks seen from many lanes, where QR stacks
        every factor's rows). None (default): Cholesky, and in 3-D mode a failed Cholesky
        update or marginal rebuilds the smoother once with QR and goes on with it
        (:attr:`qr_fallback_step`); an explicit value never falls back.
    """

    name = "isam2"
    uses_truth = False
    #: the outputs of version 2 differ from 1: keyframes in 3-D mode (blind steps no variables);
    #: version 3's in rounding only (slam.factors3d's per-step helpers in Python floats, the
    #: root marginal inverted as a triangle: poses within 1e-13 m of version 2's)
    algorithm_version = 3

    @classmethod
    def check_params(cls, **params) -> None:
        """Check the parameters without building anything (ConfigError naming the bad one)."""
        p = bind_params(cls, params)
        check_common_params(p)
        check_number("candidate_radius_m", p["candidate_radius_m"], low=0.0, low_open=True)
        check_number("relinearize_threshold", p["relinearize_threshold"], low=0.0, low_open=True)
        check_count("relinearize_skip", p["relinearize_skip"], low=1)
        check_flag("final_batch", p["final_batch"])
        check_flag("root_marginal", p["root_marginal"], allow_none=True)
        check_flag("fold_blind_steps", p["fold_blind_steps"])
        check_flag("keyframes", p["keyframes"])
        check_number("keyframe_spacing_m", p["keyframe_spacing_m"], low=0.0)
        check_number("keyframe_revisit_m", p["keyframe_revisit_m"], low=0.0, low_open=True)
        check_count("update_every", p["update_every"], low=1, high=MAX_UPDATE_EVERY)
        f = p["factorization"]
        if f is not None and f not in FACTORIZATIONS:
            raise ConfigError(
                f"factorization: expected one of {', '.join(FACTORIZATIONS)} or None, got {f!r}"
            )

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
        z_std_per_m: float = DEFAULT_Z_STD_PER_M,
        root_marginal: bool | None = None,
        fold_blind_steps: bool = True,
        factorization: str | None = None,
        keyframes: bool = True,
        keyframe_spacing_m: float = KEYFRAME_SPACING_M,
        keyframe_revisit_m: float = KEYFRAME_REVISIT_M,
        update_every: int = 1,
    ) -> None:
        self.check_params(
            noise=noise,
            association=association,
            gate=gate,
            new_threshold=new_threshold,
            jcbb_prob=jcbb_prob,
            candidate_radius_m=candidate_radius_m,
            relinearize_threshold=relinearize_threshold,
            relinearize_skip=relinearize_skip,
            final_batch=final_batch,
            z_std_per_m=z_std_per_m,
            root_marginal=root_marginal,
            fold_blind_steps=fold_blind_steps,
            factorization=factorization,
            keyframes=keyframes,
            keyframe_spacing_m=keyframe_spacing_m,
            keyframe_revisit_m=keyframe_revisit_m,
            update_every=update_every,
        )
        self.update_every = int(update_every)
        self.keyframe_spacing_m = float(keyframe_spacing_m)
        self.keyframe_revisit_m = float(keyframe_revisit_m)
        self.factorization = factorization
        self.keyframes = keyframes
        if root_marginal is not None and not isinstance(root_marginal, bool):
            raise ConfigError(f"root_marginal: expected true, false or None, got {root_marginal!r}")
        self.root_marginal = root_marginal
        if not isinstance(fold_blind_steps, bool):
            raise ConfigError(f"fold_blind_steps: expected true or false, got {fold_blind_steps!r}")
        self.fold_blind_steps = fold_blind_steps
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
        try:
            self.z_std_per_m = float(z_std_per_m)
        except (TypeError, ValueError):
            raise ConfigError(f"z_std_per_m: expected a number >= 0, got {z_std_per_m!r}") from None
        if not (np.isfinite(self.z_std_per_m) and self.z_std_per_m >= 0):
            raise ConfigError(f"z_std_per_m: must be a finite number >= 0, got {z_std_per_m!r}")
        self._isam = None
        self.reset(PoseEstimate(0.0, 0.0, 0.0, np.zeros((3, 3))))

    # -- protocol -------------------------------------------------------------------------

    def reset(self, initial: PoseEstimate, *, seed: int | None = None) -> None:
        """Start a new graph at ``initial`` (iSAM2 draws no random numbers)."""
        import gtsam

        self._g = gtsam
        self._mode: str | None = None  # "planar" or "3d", set by the first step
        self._isam = self._new_isam()
        #: 3-D mode, ``factorization=None``: the step whose Cholesky update failed and from
        #: which the smoother went on with QR (None: it did not)
        self.qr_fallback_step: int | None = None
        self._initial = initial
        self._k = -1
        self._pose = initial.se2
        self._pose_cov = initial.cov.copy()
        self._final = None  # the polished estimate after finalize
        self._lm: list[np.ndarray] = []  # latest estimate of each landmark
        self._ids: list[int] = []
        self._slot: dict[int, int] = {}
        self._t: list[float] = []
        self._causal: list[np.ndarray] = []  # per step: x, y, yaw (planar) or T_world_base
        self._rp: list[tuple[float, float]] = []
        self._r_noise = gtsam.noiseModel.Diagonal.Sigmas(
            np.array([self.noise.landmark_bearing_rad, self.noise.landmark_range_m])
        )
        self._cov4 = None
        #: 3-D mode: observing steps whose observations were left out (keyframe_spacing_m)
        self.spaced_out_steps = 0

    def _new_isam(self, factorization: str | None = None):
        """An empty ``gtsam.ISAM2`` with this smoother's settings (or ``factorization``)."""
        gtsam = self._g
        params = gtsam.ISAM2Params()
        params.setRelinearizeThreshold(self.relinearize_threshold)
        skip = self.relinearize_skip
        batched = self.update_every > 1 and self.association not in ("nn", "jcbb")
        if batched and getattr(self, "_mode", None) == "3d":
            # relinearizeSkip counts updates; one update per update_every observing steps
            # would check rarely, and a smoother left on old linearisation points went astray
            # at 200 (lunar-v2's seed-1 log: ATE 81 m against 0.017 with a check per update)
            skip = max(1, self.relinearize_skip // self.update_every)
        params.relinearizeSkip = skip
        f = factorization or self.factorization or "cholesky"
        params.setFactorization(f.upper())
        return gtsam.ISAM2(params)

    @property
    def height_mode(self) -> bool:
        """Whether the smoother runs in 3-D (its first step carried elevations)."""
        return self._mode == "3d"

    def step(self, step: LogStep) -> PoseEstimate:
        """Add the step's odometry and landmark factors, update iSAM2, return ``X(k)``."""
        elev = step.landmark_elevation_rad is not None
        if self._mode is None:
            self._mode = "3d" if elev else "planar"
            if elev:
                self._enter_3d()
        if self._mode == "3d":
            return self._step3(step)
        if elev:
            raise InputError(
                f"{self.name}: step {step.index}: landmark_elevation_rad is given but the "
                "smoother is in planar mode (the log's first step carried no elevations)"
            )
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
        theta = g.Pose2(*pred)
        values.insert(X(k), theta)

        if z.shape[0]:
            mode = self.association
            if mode == "auto":
                mode = "known" if np.all(ids >= 0) else "nn"
            if mode == "known":
                assign = self._known_slots(step, ids, dim=2)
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
        if self.root_marginal:  # planar default (None): as before issue 19, bit for bit
            delta, cov_body = root_marginal(self._isam, X(k))
            est = theta.retract(delta)
        else:
            est = self._isam.calculateEstimatePose2(X(k))
            cov_body = self._isam.marginalCovariance(X(k))
        self._pose = np.array([est.x(), est.y(), est.theta()])
        self._pose_cov = body_to_world_cov(est.theta(), cov_body)
        self._k = k
        self._t.append(float(step.t))
        self._rp.append((float(step.imu[0]), float(step.imu[1])))
        self._causal.append(self._pose.copy())
        return PoseEstimate.from_se2(self._pose, self._pose_cov)

    def finalize(self) -> Trajectory | None:
        """The smoothed trajectory: every pose ``X(0..k)`` re-estimated with all factors."""
        if self._k < 0:
            return None
        if self._mode == "3d":
            return self._finalize3()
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

    def causal_trajectory(self) -> Trajectory | None:
        """The per-step (causal) estimates that ``step`` returned, beside ``finalize``'s.

        Each is made from the steps up to its own. The full poses in 3-D mode; planar ones
        with z = 0 and the IMU's roll and pitch, as :func:`~locmap.localization.run_localizer`
        places a planar estimate. None before the first step.
        """
        if not self._causal:
            return None
        t = np.array(self._t)
        if self._mode == "3d":
            return Trajectory.from_matrices(t, np.array(self._causal))
        rp = np.array(self._rp)
        return Trajectory.from_se2(
            t, np.array(self._causal), z=0.0, roll_rad=rp[:, 0], pitch_rad=rp[:, 1]
        )

    # -- maps -----------------------------------------------------------------------------

    def landmark_map(self) -> tuple[np.ndarray, np.ndarray]:
        """Landmark positions ``(K, 2)`` (``(K, 3)`` in 3-D mode) and their ids ``(K,)``.

        Ids are -1 where not known. After ``finalize``, the smoothed (polished) positions;
        before, iSAM2's current ones.
        """
        L = self._g.symbol_shorthand.L
        dim = 3 if self._mode == "3d" else 2
        if not self._ids:
            return np.zeros((0, dim)), np.zeros(0, dtype=np.int64)
        values = self._final if self._final is not None else self._isam.calculateEstimate()
        at = values.atPoint3 if dim == 3 else values.atPoint2
        pos = np.array([np.asarray(at(L(j))) for j in range(len(self._ids))])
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
