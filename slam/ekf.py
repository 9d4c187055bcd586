"""EKF-SLAM: one Gaussian over the robot pose and every landmark (thesis Eqs. 4.4-4.9).

The state is ``[x, y, yaw, l1x, l1y, ..., lKx, lKy]`` with covariance ``P`` ((3 + 2K) square).

* Prediction (Eq. 4.6) changes only the robot block and its cross-covariances:
  ``P_rr <- F P_rr F^T + G Q G^T``, ``P_rl <- F P_rl``, O(K).
* A range-bearing update (Eqs. 4.7-4.9) touches the five columns of the robot and the observed
  landmark: ``M = P H^T`` is read from those columns, and the Joseph form
  ``(I - K H) P (I - K H)^T + K R K^T`` is expanded with the sparse ``H`` into
  ``P - K M^T - M K^T + K S K^T``, which one in-place BLAS rank-6 product applies: O(K^2).
* A new landmark ``l = g(x, z)`` is appended with its full cross-covariance ``G_x P_r.`` and
  ``G_x P_rr G_x^T + G_z R G_z^T``.

filterpy's ``ExtendedKalmanFilter`` is not used for the filter itself: its update is a dense
O(n^3) Joseph product over the whole state and its state cannot grow. It serves as the
reference that the tests and the benchmark compare this update with.
"""

from __future__ import annotations

import numpy as np
from scipy.linalg import blas

from locmap.errors import InputError
from locmap.geometry import wrap_angle
from locmap.localization import LogStep, PoseEstimate, register
from locmap.sensorlog import SensorNoise, as_noise
from slam.association import (
    DEFAULT_GATE,
    DEFAULT_NEW_THRESHOLD,
    NEW,
    check_association,
    check_probability,
    distinct_new,
    gaussian_innovations,
    gaussian_joint_nis,
    jcbb,
    nearest_neighbor,
)
from slam.models import (
    check_step,
    inverse_observation,
    measurement_cov,
    motion_model,
    observation_model,
)

__all__ = ["EKFSlam"]

#: State size from which the update runs the BLAS product single-threaded (see _blas_limit).
_SINGLE_THREAD_FROM = 256
_blas_controller = None


def _blas_limit():
    """A context that runs scipy's / numpy's OpenBLAS on one thread.

    The rank-6 update is memory-bound, so a second thread gains little; but OpenBLAS's
    threads spin-wait on each other, and on a loaded 2-core machine one update measured
    25-30 ms with two threads against 0.4 ms with one. The limit is process-wide while it
    holds (threadpoolctl), and it costs about 50 us, so it is used only for large states.
    """
    global _blas_controller
    if _blas_controller is None:
        from threadpoolctl import ThreadpoolController

        _blas_controller = ThreadpoolController().select(user_api="blas")
    return _blas_controller.limit(limits=1)


class EKFSlam:
    """Planar EKF-SLAM with range-bearing landmarks: O(K) prediction, O(K^2) update.

    Parameters
    ----------
    noise : SensorNoise or dict, optional
        Odometry noise (per-step std model) and landmark range / bearing noise; the log's own
        when built with ``make_localizer("ekf-slam", log=log)``.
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
    """

    name = "ekf-slam"
    uses_truth = False

    def __init__(
        self,
        noise: SensorNoise | dict | None = None,
        association: str = "auto",
        gate: float = DEFAULT_GATE,
        new_threshold: float = DEFAULT_NEW_THRESHOLD,
        jcbb_prob: float = 0.95,
    ) -> None:
        self.noise = as_noise(noise)
        self._R = measurement_cov(self.noise)
        self.association, self.gate, self.new_threshold = check_association(
            association, gate, new_threshold
        )
        self.jcbb_prob = check_probability("jcbb_prob", jcbb_prob)
        self.reset(PoseEstimate(0.0, 0.0, 0.0, np.zeros((3, 3))))

    # -- protocol -------------------------------------------------------------------------

    def reset(self, initial: PoseEstimate, *, seed: int | None = None) -> None:
        """Start at ``initial`` with an empty map (the filter draws no random numbers)."""
        self._x = initial.se2.astype(float)
        # Fortran order: the in-place BLAS update needs it, and P's columns are what an
        # update reads
        self._P = np.asfortranarray(initial.cov, dtype=float).copy(order="F")
        self._ids: list[int] = []
        self._slot: dict[int, int] = {}
        self._first = True

    def step(self, step: LogStep) -> PoseEstimate:
        """Predict with the step's odometry, then update with its landmark observations."""
        rng, brg, ids = check_step(step, self.name)
        if not self._first:
            self.predict(step.odom)
        self._first = False
        z = np.column_stack([rng, brg])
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
        return PoseEstimate.from_se2(self._x[:3], self.pose_cov())

    def finalize(self):
        """Filters do not refine the past: None."""
        return None

    # -- state ----------------------------------------------------------------------------

    @property
    def n_landmarks(self) -> int:
        """Landmarks in the state."""
        return (self._x.size - 3) // 2

    @property
    def mean(self) -> np.ndarray:
        """Copy of the state mean ``(3 + 2K,)``."""
        return self._x.copy()

    @property
    def cov(self) -> np.ndarray:
        """Copy of the state covariance ``(3 + 2K, 3 + 2K)``."""
        return np.array(self._P, order="C")

    def pose_cov(self) -> np.ndarray:
        """Covariance (3, 3) of the robot pose, exactly symmetric."""
        Prr = self._P[:3, :3]
        return 0.5 * (Prr + Prr.T)

    def landmark_map(self) -> tuple[np.ndarray, np.ndarray]:
        """Landmark positions ``(K, 2)`` and their ids ``(K,)`` (-1 where not known)."""
        return self._x[3:].reshape(-1, 2).copy(), np.array(self._ids, dtype=np.int64)

    def set_state(self, mean, cov, ids=None) -> None:
        """Replace the state (for tests and benchmarks): mean ``(3 + 2K,)``, cov square.

        Raises
        ------
        InputError
            Inconsistent shapes.
        """
        mean = np.array(mean, dtype=float).reshape(-1)
        cov = np.asfortranarray(cov, dtype=float).copy(order="F")
        if (mean.size - 3) % 2 or mean.size < 3 or cov.shape != (mean.size, mean.size):
            raise InputError(
                f"set_state: mean {mean.shape} and cov {cov.shape} do not form a SLAM state"
            )
        k = (mean.size - 3) // 2
        ids = list(range(k)) if ids is None else [int(i) for i in ids]
        if len(ids) != k:
            raise InputError(f"set_state: {len(ids)} ids for {k} landmarks")
        self._x, self._P = mean, cov
        self._ids = ids
        self._slot = {i: j for j, i in enumerate(ids) if i >= 0}
        self._first = False

    # -- the filter -------------------------------------------------------------------------

    def predict(self, u) -> None:
        """Propagate the pose by odometry ``u = (dx, dy, dyaw)`` (thesis Eq. 4.6); O(K)."""
        u = np.asarray(u, dtype=float)
        new, F, G = motion_model(self._x[:3], u)
        P = self._P
        Prr = F @ P[:3, :3] @ F.T + G @ self.noise.odom_cov(u) @ G.T
        P[:3, :3] = 0.5 * (Prr + Prr.T)
        if self._x.size > 3:
            Prl = F @ P[:3, 3:]
            P[:3, 3:] = Prl
            P[3:, :3] = Prl.T
        self._x[:3] = new

    def update(self, j: int, z) -> float:
        """Update with observation ``z = (range, bearing)`` of landmark slot ``j``; O(K^2).

        Returns
        -------
        float
            The normalised innovation squared of the observation.
        """
        x, P = self._x, self._P
        a = 3 + 2 * j
        idx = np.array([0, 1, 2, a, a + 1])
        zhat, Hx, Hl = observation_model(x[:3], x[a : a + 2])
        H = np.hstack([Hx, Hl])  # (2, 5): the only non-zero columns of the full H
        M = P[:, idx] @ H.T  # (n, 2) = P H^T
        S = H @ M[idx] + self._R
        S = 0.5 * (S + S.T)
        nu = np.asarray(z, dtype=float) - zhat
        nu[1] = wrap_angle(nu[1])
        K = np.linalg.solve(S, M.T).T  # (n, 2) = M S^-1
        x += K @ nu
        x[2] = wrap_angle(x[2])
        W = K @ np.linalg.cholesky(S)
        # Joseph form with the sparse H: P - K M^T - M K^T + K S K^T, as P += A B^T in place
        A = np.column_stack([-K, -M, W])
        B = np.column_stack([M, K, W])
        if x.size >= _SINGLE_THREAD_FROM:
            with _blas_limit():
                self._P = blas.dgemm(1.0, A, B, beta=1.0, c=P, trans_b=1, overwrite_c=1)
        else:
            self._P = blas.dgemm(1.0, A, B, beta=1.0, c=P, trans_b=1, overwrite_c=1)
        return float(nu @ np.linalg.solve(S, nu))

    def add_landmarks(self, z, ids) -> None:
        """Append landmarks initialised from ``z (k, 2)``, with their full cross-covariance."""
        z = np.asarray(z, dtype=float).reshape(-1, 2)
        k = z.shape[0]
        if k == 0:
            return
        x, P = self._x, self._P
        n = x.size
        lm, Gx, Gz = inverse_observation(x[:3], z)
        Gx = Gx.reshape(2 * k, 3)
        Pn = np.zeros((n + 2 * k, n + 2 * k), order="F")
        Pn[:n, :n] = P
        cross = Gx @ P[:3, :]  # (2k, n): every new landmark depends on the same pose
        Pn[n:, :n] = cross
        Pn[:n, n:] = cross.T
        Pll = Gx @ P[:3, :3] @ Gx.T
        for b in range(k):
            s = slice(2 * b, 2 * b + 2)
            Pll[s, s] += Gz[b] @ self._R @ Gz[b].T
        Pn[n:, n:] = 0.5 * (Pll + Pll.T)
        self._x = np.concatenate([x, lm.reshape(-1)])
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


register(EKFSlam.name, EKFSlam, family="slam")
