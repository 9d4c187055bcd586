"""EKF-SLAM: one Gaussian over the robot pose and every landmark (thesis Eqs. 4.4-4.9).

The state is ``[x, y, yaw, l1x, l1y, ..., lKx, lKy]`` with covariance ``P`` ((3 + 2K) square).

* Prediction (Eq. 4.6) changes only the robot block and its cross-covariances:
  ``P_rr <- F P_rr F^T + G Q G^T``, ``P_rl <- F P_rl``, O(K).
* A range-bearing update (Eqs. 4.7-4.9) touches the five columns of the robot and the observed
  landmark: ``M = P H^T`` is read from those columns, and ``P <- P - W W^T`` with
  ``W = K C`` (``S = C C^T``, Cholesky; ``K = M S^-1``) is one in-place BLAS rank-2
  symmetric product (``dsyrk``) over the lower triangle: O(K^2).
* **Storage**: ``P`` is kept as its lower triangle (diagonal included); the entries above
  the diagonal are stale and never read (:func:`_columns` and
  :func:`slam.association.symmetric_from_lower` rebuild what a computation needs;
  :attr:`EKFSlam.cov` returns the full matrix). The update writes half the matrix,
  which at K = 500 (an 18 MB covariance) is half the memory traffic of the step that
  dominates the filter. With the optimal gain the Joseph form
  ``(I - K H) P (I - K H)^T + K R K^T = P - K M^T - M K^T + K S K^T`` is algebraically
  ``P - M S^-1 M^T = P - W W^T``. The expanded Joseph form (what this filter used before)
  had no positive-definiteness guarantee either: that needs the factored product, O(n^3).
  The triangle product keeps ``P`` exactly symmetric; the filterpy Joseph reference, the
  NEES tests and a long-run check of ``P``'s eigenvalues in ``tests/slam/test_ekf.py``
  check the result.
* A new landmark ``l = g(x, z)`` is appended with its full cross-covariance ``G_x P_r.`` and
  ``G_x P_rr G_x^T + G_z R G_z^T``.

filterpy's ``ExtendedKalmanFilter`` is not used for the filter itself: its update is a dense
O(n^3) Joseph product over the whole state and its state cannot grow. It serves as the
reference that the tests and the benchmark compare this update with.

**3-D mode** (the log's steps carry landmark elevations, SensorLog format 2): the state is
``[x, y, z, yaw, l1x, l1y, l1z, ...]`` ((4 + 3K) square), with the models of
:mod:`slam.models3d`: the IMU's roll and pitch (the mean of the step's two readings) are
known inputs of the height's motion, whose process variance per step is
``(z_std_per_m d)^2`` plus the IMU's share (:func:`slam.ekf3d.height_process_var`); each
range-bearing-elevation update touches seven columns, the same symmetric product with
rank 3: O(K^2). Unknown association gates on the 3-D innovation (:mod:`slam.ekf3d`). The
planar mode (no elevations: format-1 logs, the PythonRobotics-like scenarios) computes
what it did before the 3-D mode existed (to rounding since the triangle update: 3e-14 m on a
14k-step log).
"""

from __future__ import annotations

import numpy as np
from scipy.linalg import blas

from locmap.errors import ConfigError, InputError
from locmap.geometry import wrap_angle
from locmap.localization import LogStep, PoseEstimate, register
from locmap.localizers import bind_params, check_flag
from locmap.sensorlog import SensorNoise, as_noise
from slam.association import (
    DEFAULT_GATE,
    DEFAULT_NEW_THRESHOLD,
    NEW,
    check_association,
    check_common_params,
    check_probability,
    distinct_new,
    gaussian_innovations,
    gaussian_joint_nis,
    jcbb,
    nearest_neighbor,
    symmetric_from_lower,
)
from slam.ekf3d import (
    distinct_new3,
    gate_3dof,
    height_process_var,
    innovations3,
    joint_nis3,
    step_elevations,
)
from slam.models import (
    check_step,
    inverse_observation,
    measurement_cov,
    motion_model,
    observation_model,
)
from slam.models3d import (
    DEFAULT_Z_STD_PER_M,
    inverse_observation3,
    measurement_cov3,
    motion_model3,
    observation_model3,
)

__all__ = ["EKFSlam"]

#: State size from which the update runs the BLAS product single-threaded (see _blas_limit).
_SINGLE_THREAD_FROM = 256
_blas_controller = None


def _blas_limit():
    """A context that runs scipy's / numpy's OpenBLAS on one thread.

    The rank-2 / rank-3 update is memory-bound, so a second thread gains little; but OpenBLAS's
    threads spin-wait on each other, and on a loaded 2-core machine one update measured
    25-30 ms with two threads against 0.4 ms with one. The limit is process-wide while it
    holds (threadpoolctl), and it costs about 50 us, so it is used only for large states.
    """
    global _blas_controller
    if _blas_controller is None:
        from threadpoolctl import ThreadpoolController

        _blas_controller = ThreadpoolController().select(user_api="blas")
    return _blas_controller.limit(limits=1)


def _columns(P: np.ndarray, idx: np.ndarray) -> np.ndarray:
    """Columns ``idx`` of the symmetric matrix whose lower triangle ``P`` holds: ``(n, len(idx))``.

    Column ``j``'s rows from ``j`` down are stored; the rows above come from row ``j``.
    """
    C = P[:, idx]
    for c, j in enumerate(idx.tolist()):
        C[:j, c] = P[j, :j]
    return C


class EKFSlam:
    """EKF-SLAM with range-bearing(-elevation) landmarks: O(K) prediction, O(K^2) update.

    Planar (``x, y, yaw``, landmarks ``x, y``) on logs without landmark elevations; 3-D
    (``x, y, z, yaw``, landmarks ``x, y, z``, roll and pitch from the IMU) when the steps
    carry them. The mode is fixed by the first step after :meth:`reset` (or by its
    ``three_d`` argument).

    Parameters
    ----------
    noise : SensorNoise or dict, optional
        Odometry noise (per-step std model), landmark range / bearing (3-D: and elevation)
        noise, IMU attitude noise (3-D); the log's own when built with
        ``make_localizer("ekf-slam", log=log)``.
    association : {"auto", "known", "nn", "jcbb"}
        ``known``: the observation ids; ``nn``: nearest neighbour under the Mahalanobis
        ``gate``; ``jcbb``: joint compatibility branch and bound; ``auto``: known when every
        observation of a step has an id, nn otherwise.
    gate : float
        Individual compatibility gate on the squared Mahalanobis distance (chi-square 95 %,
        2 dof = 5.99).
    new_threshold : float
        An unmatched observation starts a landmark only when it is farther than this from
        every landmark (chi-square 1 - 1e-6 quantile = 27.6); in between it is discarded.
    jcbb_prob : float
        Confidence of JCBB's joint gate.
    z_std_per_m : float
        3-D mode: height process noise, metres of standard deviation per metre driven
        (what the odometry-along-attitude height model misses).
    fej : bool
        First-estimates Jacobians (Huang, Mourikis and Roumeliotis 2008): the motion
        Jacobian takes the pose displacement between consecutive predictions, and each
        observation Jacobian the step's predicted pose and the landmark's first estimate,
        in place of the latest estimates. The standard EKF's Jacobians, evaluated at
        estimates that move, make the global position and yaw look observable, so its
        covariance shrinks below its error (NEES above the chi-square bounds on the
        PythonRobotics scenario, docs/experiments.md); FEJ keeps those directions
        unobservable. The innovations still use the latest estimates. Off by default (the
        published tables are the standard EKF's).

    Notes
    -----
    ``gate`` and ``new_threshold`` are chi-square quantiles for 2 dof (range, bearing); the
    3-D mode gates its 3-dof innovations at the quantiles of the same probabilities.
    """

    name = "ekf-slam"
    uses_truth = False

    @classmethod
    def check_params(cls, **params) -> None:
        """Check the parameters without building anything (ConfigError naming the bad one)."""
        p = bind_params(cls, params)
        check_common_params(p)
        check_flag("fej", p.get("fej", False))

    def __init__(
        self,
        noise: SensorNoise | dict | None = None,
        association: str = "auto",
        gate: float = DEFAULT_GATE,
        new_threshold: float = DEFAULT_NEW_THRESHOLD,
        jcbb_prob: float = 0.95,
        z_std_per_m: float = DEFAULT_Z_STD_PER_M,
        fej: bool = False,
    ) -> None:
        self.check_params(
            noise=noise,
            association=association,
            gate=gate,
            new_threshold=new_threshold,
            jcbb_prob=jcbb_prob,
            z_std_per_m=z_std_per_m,
            fej=fej,
        )
        self.fej = fej
        self.noise = as_noise(noise)
        self._R = measurement_cov(self.noise)
        self._R3 = measurement_cov3(self.noise)
        self.association, self.gate, self.new_threshold = check_association(
            association, gate, new_threshold
        )
        self.jcbb_prob = check_probability("jcbb_prob", jcbb_prob)
        try:
            z_std = float(z_std_per_m)
        except (TypeError, ValueError):
            z_std = float("nan")
        if not (np.isfinite(z_std) and z_std >= 0):
            raise ConfigError(f"z_std_per_m: must be a finite number >= 0, got {z_std_per_m!r}")
        self.z_std_per_m = z_std
        self.reset(PoseEstimate(0.0, 0.0, 0.0, np.zeros((3, 3))))

    # -- protocol -------------------------------------------------------------------------

    def reset(
        self, initial: PoseEstimate, *, seed: int | None = None, three_d: bool | None = None
    ) -> None:
        """Start at ``initial`` with an empty map (the filter draws no random numbers).

        Parameters
        ----------
        initial : PoseEstimate
            In 3-D mode its ``z`` and ``z_var`` start the height (0 and 0 when it has none:
            the map's height datum is then the start).
        seed : int, optional
            Unused.
        three_d : bool, optional
            Fix the mode now; None (default): the first step decides (3-D when it carries
            landmark elevations).
        """
        self._x = initial.se2.astype(float)
        # fej: the linearization points, laid out as the state: the pose predicted for the
        # current step, then each landmark's first estimate
        self._x_first = self._x.copy()
        # Fortran order: the in-place BLAS update needs it, and P's columns are what an
        # update reads; only the lower triangle is kept (module docstring)
        self._P = np.asfortranarray(initial.cov, dtype=float).copy(order="F")
        self._ids: list[int] = []
        self._slot: dict[int, int] = {}
        self._first = True
        self._z0 = (0.0, 0.0) if initial.z is None else (initial.z, initial.z_var)
        self._rp = None  # the previous step's IMU roll, pitch (3-D mode)
        self._3d: bool | None = None
        self._dp, self._dl = 3, 2  # pose and landmark dimensions of the state
        if three_d:
            self._to_3d()
        elif three_d is not None:
            self._3d = False

    def _to_3d(self) -> None:
        """Turn the (landmark-free) planar state into the 3-D one, ``x, y, z, yaw``."""
        if self.noise.landmark_elevation_rad <= 0:
            raise ConfigError(
                "noise: landmark_elevation_rad must be > 0 for 3-D SLAM "
                f"(got {self.noise.landmark_elevation_rad})"
            )
        x, P = self._x, self._P
        idx = np.array([0, 1, 3])
        x4 = np.array([x[0], x[1], self._z0[0], x[2]])
        P4 = np.zeros((4, 4), order="F")
        P4[np.ix_(idx, idx)] = symmetric_from_lower(P)
        P4[2, 2] = self._z0[1]
        self._x, self._P = x4, P4
        self._x_first = x4.copy()
        self._3d, self._dp, self._dl = True, 4, 3

    @property
    def three_d(self) -> bool | None:
        """True in 3-D mode, False planar, None before the first step decided."""
        return self._3d

    def step(self, step: LogStep) -> PoseEstimate:
        """Predict with the step's odometry, then update with its landmark observations."""
        rng, brg, ids = check_step(step, self.name)
        has_elev = step.landmark_elevation_rad is not None
        if self._3d is None:
            if has_elev:
                self._to_3d()
            else:
                self._3d = False
        elif has_elev and not self._3d:
            raise InputError(
                f"{self.name}: step {step.index}: landmark elevations in a planar run (the "
                "filter's mode is fixed by its first step after reset)"
            )
        if self._3d:
            rp = np.asarray(step.imu, dtype=float)[:2]
            if not np.all(np.isfinite(rp)):
                raise InputError(
                    f"{self.name}: step {step.index}: IMU roll and pitch must be finite, got {rp}"
                )
            if not self._first:
                prev = rp if self._rp is None else self._rp
                self.predict(step.odom, 0.5 * (prev + rp))
            self._rp = rp
            z = np.column_stack([rng, brg, step_elevations(step, self.name)])
        else:
            if not self._first:
                self.predict(step.odom)
            z = np.column_stack([rng, brg])
        self._first = False
        if z.shape[0]:
            mode = self.association
            if mode == "auto":
                mode = "known" if np.all(ids >= 0) else "nn"
            if mode == "known":
                if np.any(ids < 0):
                    k = int(np.flatnonzero(ids < 0)[0])
                    raise InputError(
                        f"{self.name}: step {step.index}: landmark_id[{k}] = -1 but "
                        "association='known' needs ids (use 'nn' or 'jcbb')"
                    )
                self._update_known(z, ids)
            else:
                self._update_unknown(z, mode)
        if self._3d:
            return PoseEstimate.from_xyz_yaw(self._x[:4], self.pose_cov())
        return PoseEstimate.from_se2(self._x[:3], self.pose_cov())

    def finalize(self):
        """Filters do not refine the past: None."""
        return None

    # -- state ----------------------------------------------------------------------------

    @property
    def n_landmarks(self) -> int:
        """Landmarks in the state."""
        return (self._x.size - self._dp) // self._dl

    @property
    def mean(self) -> np.ndarray:
        """Copy of the state mean ``(3 + 2K,)`` (3-D mode: ``(4 + 3K,)``)."""
        return self._x.copy()

    @property
    def cov(self) -> np.ndarray:
        """Copy of the state covariance ``(3 + 2K, 3 + 2K)`` (3-D: ``(4 + 3K, 4 + 3K)``).

        Exactly symmetric: the filter stores the lower triangle (module docstring).
        """
        return np.ascontiguousarray(symmetric_from_lower(self._P))

    def pose_cov(self) -> np.ndarray:
        """Covariance of the robot pose, exactly symmetric: (3, 3), in 3-D mode (4, 4)."""
        d = self._dp
        return symmetric_from_lower(self._P[:d, :d])

    def landmark_map(self) -> tuple[np.ndarray, np.ndarray]:
        """Landmark positions ``(K, 2)`` (3-D: ``(K, 3)``) and ids ``(K,)`` (-1: not known)."""
        lms = self._x[self._dp :].reshape(-1, self._dl).copy()
        return lms, np.array(self._ids, dtype=np.int64)

    def set_state(self, mean, cov, ids=None, *, three_d: bool = False) -> None:
        """Replace the state (for tests and benchmarks): mean ``(3 + 2K,)``, cov square.

        ``three_d=True``: a 3-D state, mean ``(4 + 3K,)`` (the next step's attitude input
        is then its own IMU reading).

        Raises
        ------
        InputError
            Inconsistent shapes.
        """
        mean = np.array(mean, dtype=float).reshape(-1)
        cov = np.asfortranarray(cov, dtype=float).copy(order="F")
        dp, dl = (4, 3) if three_d else (3, 2)
        if (mean.size - dp) % dl or mean.size < dp or cov.shape != (mean.size, mean.size):
            raise InputError(
                f"set_state: mean {mean.shape} and cov {cov.shape} do not form a "
                f"{'3-D' if three_d else 'planar'} SLAM state"
            )
        k = (mean.size - dp) // dl
        ids = list(range(k)) if ids is None else [int(i) for i in ids]
        if len(ids) != k:
            raise InputError(f"set_state: {len(ids)} ids for {k} landmarks")
        self._x, self._P = mean, cov
        self._x_first = mean.copy()
        self._ids = ids
        self._slot = {i: j for j, i in enumerate(ids) if i >= 0}
        self._first = False
        if not (three_d and self._3d):
            self._rp = None
        self._3d, self._dp, self._dl = bool(three_d), dp, dl

    # -- the filter -------------------------------------------------------------------------

    def predict(self, u, roll_pitch=None) -> None:
        """Propagate the pose by odometry ``u = (dx, dy, dyaw)`` (thesis Eq. 4.6); O(K).

        In 3-D mode ``roll_pitch (2,)`` is the IMU's attitude over the step (required).
        """
        u = np.asarray(u, dtype=float)
        if self._3d:
            if roll_pitch is None:
                raise InputError(f"{self.name}: predict in 3-D mode needs roll_pitch")
            self._predict3(u, np.asarray(roll_pitch, dtype=float))
            return
        new, F, G = motion_model(self._x[:3], u)
        if self.fej:
            self._first_estimates_motion(F, new, yaw=2)
        P = self._P
        Prr = F @ symmetric_from_lower(P[:3, :3]) @ F.T + G @ self.noise.odom_cov(u) @ G.T
        P[:3, :3] = 0.5 * (Prr + Prr.T)
        if self._x.size > 3:
            P[3:, :3] = P[3:, :3] @ F.T  # P_lr <- P_lr F^T (the lower triangle's P_rl^T)
        self._x[:3] = new

    def _predict3(self, u: np.ndarray, roll_pitch: np.ndarray) -> None:
        new, F, G = motion_model3(self._x[:4], u, roll_pitch)
        if self.fej:
            self._first_estimates_motion(F, new, yaw=3)
        P = self._P
        Prr = F @ symmetric_from_lower(P[:4, :4]) @ F.T + G @ self.noise.odom_cov(u) @ G.T
        Prr[2, 2] += height_process_var(u, self.noise, self.z_std_per_m)
        P[:4, :4] = 0.5 * (Prr + Prr.T)
        if self._x.size > 4:
            P[4:, :4] = P[4:, :4] @ F.T
        self._x[:4] = new

    def _first_estimates_motion(self, F: np.ndarray, new: np.ndarray, yaw: int) -> None:
        """FEJ: ``F``'s yaw column from the displacement between consecutive predictions.

        The standard column is ``J (p_{k+1|k} - p_{k|k})`` with ``J`` the 90-degree turn;
        FEJ puts the previous prediction ``p_{k|k-1}`` in place of the updated ``p_{k|k}``.
        """
        prev = self._x_first
        F[0, yaw] = -(new[1] - prev[1])
        F[1, yaw] = new[0] - prev[0]
        prev[: yaw + 1] = new

    def update(self, j: int, z) -> float:
        """Update with observation ``z = (range, bearing)`` of landmark slot ``j``; O(K^2).

        In 3-D mode ``z = (range, bearing, elevation)``.

        Returns
        -------
        float
            The normalised innovation squared of the observation.
        """
        x, P = self._x, self._P
        if self._3d:
            a = 4 + 3 * j
            idx = np.array([0, 1, 2, 3, a, a + 1, a + 2])
            zhat, Hx, Hl = observation_model3(x[:4], x[a : a + 3])
            if self.fej:
                f = self._x_first
                _, Hx, Hl = observation_model3(f[:4], f[a : a + 3])
            R, yaw = self._R3, 3
        else:
            a = 3 + 2 * j
            idx = np.array([0, 1, 2, a, a + 1])
            zhat, Hx, Hl = observation_model(x[:3], x[a : a + 2])
            if self.fej:
                f = self._x_first
                _, Hx, Hl = observation_model(f[:3], f[a : a + 2])
            R, yaw = self._R, 2
        H = np.hstack([Hx, Hl])  # (2, 5) / (3, 7): the only non-zero columns of the full H
        M = _columns(P, idx) @ H.T  # (n, 2) = P H^T
        S = H @ M[idx] + R
        S = 0.5 * (S + S.T)
        nu = np.asarray(z, dtype=float) - zhat
        nu[1] = wrap_angle(nu[1])
        K = np.linalg.solve(S, M.T).T  # (n, 2) = M S^-1
        x += K @ nu
        x[yaw] = wrap_angle(x[yaw])
        # W W^T = K S K^T = M S^-1 M^T: P - W W^T on the lower triangle, in place
        W = np.asfortranarray(K @ np.linalg.cholesky(S))
        if x.size >= _SINGLE_THREAD_FROM:
            with _blas_limit():
                self._P = blas.dsyrk(-1.0, W, beta=1.0, c=P, lower=1, overwrite_c=1)
        else:
            self._P = blas.dsyrk(-1.0, W, beta=1.0, c=P, lower=1, overwrite_c=1)
        return float(nu @ np.linalg.solve(S, nu))

    def add_landmarks(self, z, ids) -> None:
        """Append landmarks initialised from ``z (k, 2)``, with their full cross-covariance.

        In 3-D mode ``z (k, 3)`` (range, bearing, elevation), by :func:`inverse_observation3`.
        """
        dp, dl = self._dp, self._dl
        z = np.asarray(z, dtype=float).reshape(-1, dl)
        k = z.shape[0]
        if k == 0:
            return
        x, P = self._x, self._P
        n = x.size
        if self._3d:
            lm, Gx, Gz = inverse_observation3(x[:4], z)
            R = self._R3
        else:
            lm, Gx, Gz = inverse_observation(x[:3], z)
            R = self._R
        Gx = Gx.reshape(dl * k, dp)
        Pn = np.zeros((n + dl * k, n + dl * k), order="F")
        Pn[:n, :n] = P
        # (dl k, n): every new landmark depends on the same pose (the lower triangle only)
        Pn[n:, :n] = Gx @ _columns(P, np.arange(dp)).T
        Pll = Gx @ symmetric_from_lower(P[:dp, :dp]) @ Gx.T
        for b in range(k):
            s = slice(dl * b, dl * b + dl)
            Pll[s, s] += Gz[b] @ R @ Gz[b].T
        Pn[n:, n:] = 0.5 * (Pll + Pll.T)
        self._x = np.concatenate([x, lm.reshape(-1)])
        self._x_first = np.concatenate([self._x_first, lm.reshape(-1)])
        self._P = Pn
        for i in ids:
            i = int(i)
            if i >= 0:
                self._slot[i] = len(self._ids)
            self._ids.append(i)

    # -- association ----------------------------------------------------------------------

    def _update_known(self, z: np.ndarray, ids: np.ndarray) -> None:
        new_rows: list[int] = []
        later: list[int] = []
        pending: set[int] = set()
        for i, lid in enumerate(ids.tolist()):
            if lid in self._slot:
                self.update(self._slot[lid], z[i])
            elif lid in pending:  # the same new landmark twice in one step
                later.append(i)
            else:
                pending.add(lid)
                new_rows.append(i)
        self.add_landmarks(z[new_rows], ids[new_rows])
        for i in later:
            self.update(self._slot[int(ids[i])], z[i])

    def _update_unknown(self, z: np.ndarray, mode: str) -> None:
        if self._3d:
            self._update_unknown3(z, mode)
            return
        if self.n_landmarks == 0:
            assign = np.full(z.shape[0], NEW, dtype=np.int64)
        else:
            nu, _, d2 = gaussian_innovations(self._x, self._P, z, self._R)
            if mode == "jcbb":
                assign = jcbb(
                    d2,
                    gaussian_joint_nis(self._x, self._P, self._R, nu),
                    gate=self.gate,
                    new_threshold=self.new_threshold,
                    prob=self.jcbb_prob,
                )
            else:
                assign = nearest_neighbor(d2, gate=self.gate, new_threshold=self.new_threshold)
        for i in np.flatnonzero(assign >= 0):
            self.update(int(assign[i]), z[i])
        new = np.flatnonzero(assign == NEW)
        if new.size > 1:
            new = new[distinct_new(self._x[:3], z[new], self._R, self.new_threshold)]
        # observations assigned DISCARD are dropped: too far to match, too close to be new
        self.add_landmarks(z[new], np.full(new.size, -1))

    def _update_unknown3(self, z: np.ndarray, mode: str) -> None:
        """:meth:`_update_unknown` on the 3-D innovations, gates at 3 dof."""
        gate, new_threshold = gate_3dof(self.gate), gate_3dof(self.new_threshold)
        if self.n_landmarks == 0:
            assign = np.full(z.shape[0], NEW, dtype=np.int64)
        else:
            nu, _, d2 = innovations3(self._x, self._P, z, self._R3)
            if mode == "jcbb":
                assign = jcbb(
                    d2,
                    joint_nis3(self._x, self._P, self._R3, nu),
                    gate=gate,
                    new_threshold=new_threshold,
                    prob=self.jcbb_prob,
                    dof=3,
                )
            else:
                assign = nearest_neighbor(d2, gate=gate, new_threshold=new_threshold)
        for i in np.flatnonzero(assign >= 0):
            self.update(int(assign[i]), z[i])
        new = np.flatnonzero(assign == NEW)
        if new.size > 1:
            new = new[distinct_new3(self._x[:4], z[new], self._R3, new_threshold)]
        self.add_landmarks(z[new], np.full(new.size, -1))


register(EKFSlam.name, EKFSlam, family="slam")
