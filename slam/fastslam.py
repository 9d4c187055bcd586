"""FastSLAM 1.0 and 2.0: a particle filter over poses, a 2x2 EKF per landmark per particle.

Thesis Eqs. 4.10-4.12 (Montemerlo et al. 2002, 2003). Each particle holds a pose and its own
map; given the pose the landmarks are independent, so each is a small EKF.

* FastSLAM 1.0 samples the pose from the motion model and weighs each particle by the
  measurement likelihood ``N(z; h(x, l), H_l Sigma_l H_l^T + R)``.
* FastSLAM 2.0 samples the pose from the proposal that includes the step's measurements:
  starting every step from the motion prediction ``x o u`` with the motion noise
  ``G Q G^T`` (the proposal covariance is re-inflated each step; it is not the shrinking
  covariance of the previous step), each observation refines the Gaussian
  ``Sigma_x <- (H_x^T Q_j^-1 H_x + Sigma_x^-1)^-1`` (computed in the equivalent, stable
  Kalman form), and the pose is drawn from it. The weight is the predictive likelihood
  ``N(z; h(mu_x, l), H_x Sigma_x H_x^T + H_l Sigma_l H_l^T + R)``.

Everything is vectorised over particles: maps are arrays ``(M, K, 2)`` and ``(M, K, 2, 2)``.
Resampling (systematic, when the effective sample size falls below a threshold) indexes
those arrays, which copies them: particle maps are independent after resampling.
"""

from __future__ import annotations

import numpy as np

from locmap.errors import ConfigError, InputError
from locmap.geometry import wrap_angle
from locmap.localization import LogStep, PoseEstimate, register
from locmap.sensorlog import SensorNoise, as_noise
from slam.association import (
    DEFAULT_GATE,
    DEFAULT_NEW_THRESHOLD,
    NEW,
    check_association,
    check_probability,
    jcbb,
    mahalanobis_sq,
    nearest_neighbor,
)
from slam.models import (
    check_step,
    inverse_observation,
    measurement_cov,
    motion_model,
    observation_model,
)

__all__ = ["FastSLAM1", "FastSLAM2", "effective_sample_size", "systematic_resample"]

_LOG_2PI = float(np.log(2.0 * np.pi))


def systematic_resample(weights, rng: np.random.Generator) -> np.ndarray:
    """Indices ``(M,)`` drawn by systematic resampling of normalised ``weights (M,)``.

    filterpy's ``systematic_resample`` draws from numpy's global RNG, which breaks
    "same seed, same result" across a program; this is the same few lines with an explicit
    Generator.
    """
    w = np.asarray(weights, dtype=float)
    total = w.sum()
    if w.ndim != 1 or w.size == 0 or not np.isfinite(total) or total <= 0 or np.any(w < 0):
        raise InputError("systematic_resample: weights must be a non-empty, non-negative vector")
    m = w.size
    cum = np.cumsum(w / total)
    cum[-1] = 1.0  # round-off must not leave the last position past the end
    positions = (rng.random() + np.arange(m)) / m
    return np.searchsorted(cum, positions, side="right").astype(np.int64)


def effective_sample_size(weights) -> float:
    """``1 / sum(w_i^2)`` of normalised weights: M for uniform weights, 1 for a degenerate set."""
    w = np.asarray(weights, dtype=float)
    w = w / w.sum()
    return float(1.0 / np.sum(w * w))


def _inv2(S: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Inverses and determinants of symmetric (..., 2, 2) matrices in closed form."""
    a, b, d = S[..., 0, 0], S[..., 0, 1], S[..., 1, 1]
    det = a * d - b * b
    inv = np.empty_like(S)
    inv[..., 0, 0] = d / det
    inv[..., 1, 1] = a / det
    inv[..., 0, 1] = -b / det
    inv[..., 1, 0] = -b / det
    return inv, det


def _wrap(a: np.ndarray) -> np.ndarray:
    """Angles to [-pi, pi): one np.mod, for the hot loops.

    geometry.wrap_angle also folds the rounding case that lands exactly on +pi; an
    innovation there is gated out anyway.
    """
    return np.mod(a + np.pi, 2.0 * np.pi) - np.pi


def _hsh(H: np.ndarray, S: np.ndarray) -> np.ndarray:
    """``H S H^T`` for stacks of small matrices, (..., 2, n) and (..., n, n), exactly symmetric.

    Written out element by element: numpy's stacked matmul is slow for 2x2 and 3x3 blocks.
    """
    n = H.shape[-1]
    HS = [[sum(H[..., a, t] * S[..., t, c] for t in range(n)) for c in range(n)] for a in (0, 1)]
    out = np.empty((*H.shape[:-2], 2, 2))
    for a in (0, 1):
        for b in range(a, 2):
            out[..., a, b] = sum(HS[a][c] * H[..., b, c] for c in range(n))
    out[..., 1, 0] = out[..., 0, 1]
    return out


def _mm2(A: np.ndarray, B: np.ndarray) -> np.ndarray:
    """Products of stacks of 2x2 matrices, element by element (faster than stacked matmul)."""
    out = np.empty(np.broadcast_shapes(A.shape, B.shape))
    for a in (0, 1):
        for b in (0, 1):
            out[..., a, b] = A[..., a, 0] * B[..., 0, b] + A[..., a, 1] * B[..., 1, b]
    return out


def _sym(A: np.ndarray) -> np.ndarray:
    return 0.5 * (A + np.swapaxes(A, -1, -2))


def _psd_sqrt(P: np.ndarray) -> np.ndarray:
    """A square root ``L L^T = P`` of symmetric PSD matrices (..., n, n) (zero allowed)."""
    w, V = np.linalg.eigh(_sym(P))
    return V * np.sqrt(np.clip(w, 0.0, None))[..., None, :]


class _FastSLAM:
    """Shared machinery of FastSLAM 1.0 and 2.0 (see the subclasses for the parameters)."""

    name = "fastslam"
    uses_truth = False
    _version = 1

    def __init__(
        self,
        noise: SensorNoise | dict | None = None,
        n_particles: int = 100,
        association: str = "auto",
        gate: float = DEFAULT_GATE,
        new_threshold: float = DEFAULT_NEW_THRESHOLD,
        resample_threshold: float = 0.5,
        jcbb_prob: float = 0.95,
    ) -> None:
        self.noise = as_noise(noise)
        self._R = measurement_cov(self.noise)
        if isinstance(n_particles, bool) or not isinstance(n_particles, (int, np.integer)):
            raise ConfigError(f"n_particles: expected an integer, got {n_particles!r}")
        if n_particles < 1:
            raise ConfigError(f"n_particles: must be >= 1, got {n_particles}")
        self.n_particles = int(n_particles)
        self.association, self.gate, self.new_threshold = check_association(
            association, gate, new_threshold
        )
        try:
            self.resample_threshold = float(resample_threshold)
        except (TypeError, ValueError):
            raise ConfigError(
                f"resample_threshold: expected a number, got {resample_threshold!r}"
            ) from None
        if not 0 <= self.resample_threshold <= 1:
            raise ConfigError(
                f"resample_threshold: a fraction in [0, 1], got {resample_threshold!r}"
            )
        self.jcbb_prob = check_probability("jcbb_prob", jcbb_prob)
        # likelihood of "this is a new landmark": the density at the new-landmark threshold of
        # an innovation whose covariance is that of a freshly initialised landmark (2 R)
        self._log_p_new = float(
            -0.5 * self.new_threshold - _LOG_2PI - 0.5 * np.log(np.linalg.det(2.0 * self._R))
        )
        self.n_resamples = 0
        self.reset(PoseEstimate(0.0, 0.0, 0.0, np.zeros((3, 3))))

    # -- protocol -------------------------------------------------------------------------

    def reset(self, initial: PoseEstimate, *, seed: int | None = None) -> None:
        """Start all particles at ``initial`` (drawn from its covariance) with empty maps."""
        m = self.n_particles
        self._rng = np.random.default_rng(seed)
        L = _psd_sqrt(initial.cov)
        self._poses = initial.se2 + self._rng.standard_normal((m, 3)) @ L.T
        self._poses[:, 2] = wrap_angle(self._poses[:, 2])
        self._logw = np.zeros(m)
        cap = 16
        self._mu = np.zeros((m, cap, 2))
        self._cov = np.zeros((m, cap, 2, 2))
        self._lid = np.full((m, cap), -1, dtype=np.int64)
        self._n = np.zeros(m, dtype=np.int64)
        self._slot: dict[int, int] = {}  # known association: the same slots in every particle
        self._first = True
        self.n_resamples = 0

    def step(self, step: LogStep) -> PoseEstimate:
        """Sample the poses, update the maps and weights, resample when the ESS is low."""
        rng, brg, ids = check_step(step, self.name)
        z = np.column_stack([rng, brg])
        mode = self.association
        if mode == "auto":
            mode = "known" if np.all(ids >= 0) else "nn"
        if mode == "known" and np.any(ids < 0):
            k = int(np.flatnonzero(ids < 0)[0])
            raise InputError(
                f"{self.name}: step {step.index}: landmark_id[{k}] = -1 but "
                "association='known' needs ids (use 'nn' or 'jcbb')"
            )
        u = None if self._first else np.asarray(step.odom, dtype=float)
        self._first = False
        self._step(u, z, ids, mode)
        w = self.weights
        if effective_sample_size(w) < self.resample_threshold * self.n_particles:
            self.resample(systematic_resample(w, self._rng))
        return self._estimate()

    def finalize(self):
        """Filters do not refine the past: None."""
        return None

    # -- state ----------------------------------------------------------------------------

    @property
    def poses(self) -> np.ndarray:
        """Copy of the particle poses ``(M, 3)``."""
        return self._poses.copy()

    @property
    def weights(self) -> np.ndarray:
        """Normalised particle weights ``(M,)``."""
        lw = self._logw - self._logw.max()
        w = np.exp(lw)
        return w / w.sum()

    def particle_map(self, p: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Copies of particle ``p``'s landmark means ``(K, 2)``, covariances and ids ``(K,)``."""
        k = int(self._n[p])
        return self._mu[p, :k].copy(), self._cov[p, :k].copy(), self._lid[p, :k].copy()

    def landmark_map(self) -> tuple[np.ndarray, np.ndarray]:
        """The map of the most likely particle: positions ``(K, 2)`` and ids ``(K,)``."""
        mu, _, ids = self.particle_map(int(np.argmax(self._logw)))
        return mu, ids

    def resample(self, indices) -> None:
        """Replace the particle set by ``indices (M,)`` of it; maps are copied, weights reset."""
        idx = np.asarray(indices, dtype=np.int64)
        if idx.shape != (self.n_particles,) or idx.min() < 0 or idx.max() >= self.n_particles:
            raise InputError(f"resample: expected {self.n_particles} indices in range")
        # fancy indexing copies: two children of one parent get separate maps
        self._poses = self._poses[idx]
        self._mu = self._mu[idx]
        self._cov = self._cov[idx]
        self._lid = self._lid[idx]
        self._n = self._n[idx]
        self._logw = np.zeros(self.n_particles)
        self.n_resamples += 1

    def _estimate(self) -> PoseEstimate:
        w = self.weights
        p = self._poses
        yaw = np.arctan2(w @ np.sin(p[:, 2]), w @ np.cos(p[:, 2]))
        mean = np.array([w @ p[:, 0], w @ p[:, 1], yaw])
        d = p - mean
        d[:, 2] = wrap_angle(d[:, 2])
        cov = (d * w[:, None]).T @ d
        return PoseEstimate.from_se2(mean, _sym(cov))

    # -- maps -----------------------------------------------------------------------------

    def _grow(self, need: int) -> None:
        cap = self._mu.shape[1]
        if need <= cap:
            return
        new = max(need, 2 * cap)
        m = self.n_particles
        mu = np.zeros((m, new, 2))
        cov = np.zeros((m, new, 2, 2))
        lid = np.full((m, new), -1, dtype=np.int64)
        mu[:, :cap], cov[:, :cap], lid[:, :cap] = self._mu, self._cov, self._lid
        self._mu, self._cov, self._lid = mu, cov, lid

    def _add(self, p: np.ndarray, z: np.ndarray, ids: np.ndarray) -> None:
        """New landmarks from the observations ``z (q, 2)`` in particles ``p (q,)``.

        A particle may appear several times (several new landmarks in one step).
        """
        if p.size == 0:
            return
        order = np.argsort(p, kind="stable")
        p, z, ids = p[order], z[order], ids[order]
        first = np.r_[True, p[1:] != p[:-1]]
        start = np.flatnonzero(first)
        rank = np.arange(p.size) - np.repeat(start, np.diff(np.r_[start, p.size]))
        slots = self._n[p] + rank
        self._grow(int(slots.max()) + 1)
        lm, _, Gz = inverse_observation(self._poses[p], z)
        self._mu[p, slots] = lm
        self._cov[p, slots] = _sym(Gz @ self._R @ np.swapaxes(Gz, -1, -2))
        self._lid[p, slots] = ids
        np.add.at(self._n, p, 1)

    def _ekf_update(self, p: np.ndarray, j: np.ndarray, z: np.ndarray) -> np.ndarray:
        """2x2 EKF updates of landmarks ``j`` of particles ``p``; their log-likelihoods."""
        mu, S = self._mu[p, j], self._cov[p, j]
        zhat, _, Hl = observation_model(self._poses[p], mu)
        Q = _hsh(Hl, S) + self._R
        Qinv, det = _inv2(Q)
        nu = z - zhat
        nu[:, 1] = _wrap(nu[:, 1])
        K = _mm2(_mm2(S, np.swapaxes(Hl, -1, -2)), Qinv)
        self._mu[p, j] = mu + np.einsum("qij,qj->qi", K, nu)
        IKH = np.eye(2) - _mm2(K, Hl)
        self._cov[p, j] = _hsh(IKH, S) + _hsh(K, np.broadcast_to(self._R, S.shape))  # Joseph
        quad = mahalanobis_sq(nu, Q)
        return -0.5 * quad - _LOG_2PI - 0.5 * np.log(det)

    def _update_known_maps(self, z: np.ndarray, ids: np.ndarray, weigh: bool) -> None:
        """Update / initialise landmarks of known identity in every particle."""
        m = self.n_particles
        seen: dict[int, int] = {}
        rounds: list[list[int]] = []
        for i, lid in enumerate(ids.tolist()):  # repeated ids of one step: in later rounds
            r = seen.get(lid, 0)
            seen[lid] = r + 1
            while len(rounds) <= r:
                rounds.append([])
            rounds[r].append(i)
        all_p = np.arange(m)
        for rows in rounds:
            rows = np.array(rows)
            old = np.array([ids[i] in self._slot for i in rows], dtype=bool)
            if old.any():
                r_old = rows[old]
                slots = np.array([self._slot[int(ids[i])] for i in r_old])
                p = np.repeat(all_p, r_old.size)
                j = np.tile(slots, m)
                ll = self._ekf_update(p, j, np.tile(z[r_old], (m, 1)))
                if weigh:
                    self._logw += ll.reshape(m, r_old.size).sum(axis=1)
            r_new = rows[~old]
            if r_new.size:
                n0 = int(self._n[0])
                for b, i in enumerate(r_new.tolist()):
                    self._slot[int(ids[i])] = n0 + b
                q = r_new.size
                # _add keeps the order within a particle, so landmark b lands in slot n0 + b
                self._add(np.repeat(all_p, q), np.tile(z[r_new], (m, 1)), np.tile(ids[r_new], m))

    def _map_distances(self, z: np.ndarray, Sx: np.ndarray | None, full_nu: bool = False):
        """Per-particle squared Mahalanobis distances ``(M, m, K)`` of observations to landmarks.

        Pairs are screened by range first: ``d2 >= dr^2 / C_rr`` (a 2-D Mahalanobis distance
        is at least that of one component), so a pair whose range alone puts it past the
        new-landmark threshold cannot change any decision and gets ``inf``; the full distance
        is computed only for the pairs left (a few per observation instead of M K).

        Returns
        -------
        nu : (M, m, K, 2) ndarray or None
            Innovations (zero where screened out), only with ``full_nu``.
        C : (M, K, 2, 2) ndarray
            Innovation covariances (the pose term of ``Sx`` included).
        Hx : (M, K, 2, 3) ndarray
        d2 : (M, m, K) ndarray
        """
        k = int(self._n.max())
        mu, S = self._mu[:, :k], self._cov[:, :k]
        with np.errstate(divide="ignore", invalid="ignore"):  # empty slots: masked below
            zhat, Hx, Hl = observation_model(self._poses[:, None, :], mu)
        C = _hsh(Hl, S) + self._R
        if Sx is not None:
            C = C + _hsh(Hx, np.broadcast_to(Sx[:, None], (*Hx.shape[:2], 3, 3)))
        valid = np.arange(k)[None, :] < self._n[:, None]
        dr = z[None, :, None, 0] - zhat[:, None, :, 0]
        keep = (dr * dr <= self.new_threshold * C[:, None, :, 0, 0]) & valid[:, None, :]
        p, i, j = np.nonzero(keep)
        nu_k = np.empty((p.size, 2))
        nu_k[:, 0] = dr[p, i, j]
        nu_k[:, 1] = _wrap(z[i, 1] - zhat[p, j, 1])
        d2 = np.full(keep.shape, np.inf)
        d2[p, i, j] = mahalanobis_sq(nu_k, C[p, j])
        nu = None
        if full_nu:
            nu = np.zeros((*keep.shape, 2))
            nu[p, i, j] = nu_k
        return nu, C, Hx, d2

    def _associate(self, z: np.ndarray, Sx: np.ndarray | None, mode: str) -> np.ndarray:
        """Per-particle assignment ``(M, m)``: slot, NEW or DISCARD."""
        m_obs = z.shape[0]
        if int(self._n.max()) == 0:
            return np.full((self.n_particles, m_obs), NEW, dtype=np.int64)
        nu, C, Hx, d2 = self._map_distances(z, Sx, full_nu=mode == "jcbb")
        if mode == "nn":
            return nearest_neighbor(d2, gate=self.gate, new_threshold=self.new_threshold)
        out = np.empty((self.n_particles, m_obs), dtype=np.int64)
        for p in range(self.n_particles):
            out[p] = jcbb(
                d2[p],
                self._joint_nis(nu[p], C[p], Hx[p], None if Sx is None else Sx[p]),
                gate=self.gate,
                new_threshold=self.new_threshold,
                prob=self.jcbb_prob,
            )
        return out

    @staticmethod
    def _joint_nis(nu, C, Hx, Sx):
        """Joint NIS of pairings of one particle: independent given the pose, coupled by Sx."""

        def joint_nis(obs: np.ndarray, lms: np.ndarray) -> float:
            n = obs.size
            S = np.zeros((2 * n, 2 * n))
            v = np.empty(2 * n)
            for r, (i, j) in enumerate(zip(obs.tolist(), lms.tolist())):
                S[2 * r : 2 * r + 2, 2 * r : 2 * r + 2] = C[j]
                v[2 * r : 2 * r + 2] = nu[i, j]
            if Sx is not None:
                Hs = Hx[lms].reshape(2 * n, 3)
                # C already holds each block's own pose term; add the cross terms only
                full = Hs @ Sx @ Hs.T
                for r in range(n):
                    full[2 * r : 2 * r + 2, 2 * r : 2 * r + 2] = 0.0
                S = S + full
            return float(v @ np.linalg.solve(S, v))

        return joint_nis

    def _update_unknown_maps(self, z: np.ndarray, assign: np.ndarray, weigh_matches: bool) -> None:
        """Apply a per-particle assignment ``(M, m)``: updates, then new landmarks.

        New landmarks always weigh their particle by the new-landmark likelihood; matches
        only when ``weigh_matches`` (FastSLAM 2.0 has weighed them in the proposal).
        """
        pp, ii = np.nonzero(assign >= 0)
        if pp.size:
            ll = self._ekf_update(pp, assign[pp, ii], z[ii])
            if weigh_matches:
                np.add.at(self._logw, pp, ll)
        pn, inew = np.nonzero(assign == NEW)
        if pn.size:
            self._add(pn, z[inew], np.full(pn.size, -1))
            np.add.at(self._logw, pn, self._log_p_new)

    def _sample_motion(self, u: np.ndarray) -> None:
        std = self.noise.odom_std(u)
        noisy = u + std * self._rng.standard_normal((self.n_particles, 3))
        self._poses = motion_model(self._poses, noisy)[0]

    def _step(self, u, z, ids, mode) -> None:  # pragma: no cover - abstract
        raise NotImplementedError


class FastSLAM1(_FastSLAM):
    """FastSLAM 1.0: poses sampled from the motion model, per-landmark 2x2 EKFs, resampling.

    Parameters
    ----------
    noise : SensorNoise or dict, optional
        Odometry and landmark noise model; the log's own through ``make_localizer``.
    n_particles : int
        Number of particles M.
    association : {"auto", "known", "nn", "jcbb"}
        ``known`` uses the observation ids; ``nn`` and ``jcbb`` associate per particle
        (Montemerlo's per-particle data association); ``auto``: known when ids are given.
    gate, new_threshold : float
        Mahalanobis gate of a match (5.99) and the distance past which an unmatched
        observation starts a landmark (27.6); in between it is discarded.
    resample_threshold : float
        Resample when the effective sample size falls below this fraction of M.
    jcbb_prob : float
        Confidence of JCBB's joint gate.
    """

    name = "fastslam1"
    _version = 1

    def _step(self, u, z, ids, mode) -> None:
        if u is not None:
            self._sample_motion(u)
        if z.shape[0] == 0:
            return
        if mode == "known":
            self._update_known_maps(z, ids, weigh=True)
        else:
            self._update_unknown_maps(z, self._associate(z, None, mode), weigh_matches=True)


class FastSLAM2(_FastSLAM):
    """FastSLAM 2.0: poses sampled from the proposal that includes the step's measurements.

    Same parameters as :class:`FastSLAM1`. Each step the proposal starts from the motion
    prediction with covariance ``G Q G^T`` (re-inflated by the motion noise) and is refined by
    every matched observation before the pose is drawn from it.
    """

    name = "fastslam2"
    _version = 2

    def _step(self, u, z, ids, mode) -> None:
        m = self.n_particles
        if u is not None:
            mu_x, _, G = motion_model(self._poses, u)
            Sx = G @ self.noise.odom_cov(u) @ np.swapaxes(G, -1, -2)
        else:
            mu_x, Sx = self._poses.copy(), np.zeros((m, 3, 3))
        self._poses = mu_x  # association and the proposal linearise at the prediction
        if z.shape[0] == 0:
            self._draw(mu_x, Sx)
            return
        if mode == "known":
            assign = np.full((m, z.shape[0]), NEW, dtype=np.int64)
            for i, lid in enumerate(ids.tolist()):
                if lid in self._slot:
                    assign[:, i] = self._slot[lid]
            unknown = None
        else:
            assign = self._associate(z, Sx, mode)
            unknown = assign
        mu_x, Sx = self._proposal(mu_x, Sx, z, assign)
        self._draw(mu_x, Sx)
        # the maps are updated with the drawn pose; their likelihood is already in the weight
        if unknown is None:
            self._update_known_maps(z, ids, weigh=False)
        else:
            self._update_unknown_maps(z, unknown, weigh_matches=False)

    def _proposal(self, mu_x, Sx, z, assign, information: bool | None = None):
        """Refine ``N(mu_x (M, 3), Sx (M, 3, 3))`` by the matched observations; weigh particles.

        All matched observations of the step enter at once, stacked and linearised at the
        motion prediction: ``L = H Sx H^T + Q_b`` with ``Q_b = blockdiag(H_l Sigma_l H_l^T + R)``
        is the joint predictive covariance of the stacked innovation, ``log N(nu; 0, L)`` the
        particle's weight, and the proposal is the Kalman update of ``N(mu_x, Sx)``.

        Two equal forms: the information form (``information=True``, used whenever ``Sx`` is
        invertible, i.e. every odometry std is > 0) works on 3x3 and 2x2 blocks only,
        ``Sigma = (Sx^-1 + H^T Q_b^-1 H)^-1`` with Woodbury and the determinant lemma for the
        weight; the covariance form (a standstill under a noise model without floors makes
        ``Sx`` singular) solves with the stacked ``L`` and keeps ``Sx`` in Joseph form.
        Unmatched observations get ``H = 0``, an identity block and a zero innovation, which
        leaves both untouched.
        """
        m, n_obs = assign.shape
        matched = assign >= 0
        if not matched.any():
            return mu_x, Sx
        j = np.where(matched, assign, 0)
        p = np.arange(m)[:, None]
        with np.errstate(divide="ignore", invalid="ignore"):  # unmatched: overwritten below
            zhat, Hx, Hl = observation_model(mu_x[:, None, :], self._mu[p, j])
            Qj = _hsh(Hl, self._cov[p, j]) + self._R
        nu = z[None] - zhat
        nu[..., 1] = wrap_angle(nu[..., 1])
        off = ~matched
        Hx[off] = 0.0
        Qj[off] = np.eye(2)
        nu[off] = 0.0
        if information is None:
            information = bool(np.all(np.linalg.det(Sx) > 1e-300))
        if information:
            Qinv, det_q = _inv2(Qj)  # (M, m, 2, 2)
            QiH = Qinv @ Hx  # (M, m, 2, 3)
            A = np.einsum("pmai,pmaj->pij", Hx, QiH)  # H^T Q_b^-1 H
            b = np.einsum("pmai,pma->pi", QiH, nu)  # H^T Q_b^-1 nu
            Sx_inv = np.linalg.inv(Sx)
            post = _sym(np.linalg.inv(Sx_inv + A))
            quad = np.einsum("pma,pmab,pmb->p", nu, Qinv, nu) - np.einsum(
                "pi,pij,pj->p", b, post, b
            )
            logdet = (
                np.log(det_q).sum(axis=1) + np.linalg.slogdet(Sx)[1] - np.linalg.slogdet(post)[1]
            )
            mu_x = mu_x + np.einsum("pij,pj->pi", post, b)
        else:
            H = Hx.reshape(m, 2 * n_obs, 3)
            HT = np.swapaxes(H, -1, -2)
            Qb = np.zeros((m, 2 * n_obs, 2 * n_obs))
            d = np.arange(n_obs)
            Qb.reshape(m, n_obs, 2, n_obs, 2)[:, d, :, d, :] = np.swapaxes(Qj, 0, 1)
            L = _sym(H @ Sx @ HT + Qb)
            C = np.linalg.cholesky(L)
            v = nu.reshape(m, 2 * n_obs)
            y = np.linalg.solve(C, v[..., None])[..., 0]
            quad = np.einsum("pi,pi->p", y, y)
            logdet = 2.0 * np.log(np.diagonal(C, axis1=-2, axis2=-1)).sum(axis=-1)
            Kx = np.swapaxes(np.linalg.solve(L, H @ Sx), -1, -2)  # Sx H^T L^-1
            mu_x = mu_x + np.einsum("pij,pj->pi", Kx, v)
            IKH = np.eye(3) - Kx @ H
            post = _sym(IKH @ Sx @ np.swapaxes(IKH, -1, -2) + Kx @ Qb @ np.swapaxes(Kx, -1, -2))
        self._logw += -0.5 * quad - 0.5 * logdet - _LOG_2PI * matched.sum(axis=1)
        mu_x[:, 2] = wrap_angle(mu_x[:, 2])
        return mu_x, post

    def _draw(self, mu_x: np.ndarray, Sx: np.ndarray) -> None:
        eps = self._rng.standard_normal((self.n_particles, 3))
        try:
            root = np.linalg.cholesky(Sx)
        except np.linalg.LinAlgError:  # singular (no motion noise at all): any PSD root
            root = _psd_sqrt(Sx)
        poses = mu_x + np.einsum("pij,pj->pi", root, eps)
        poses[:, 2] = wrap_angle(poses[:, 2])
        self._poses = poses


register(FastSLAM1.name, FastSLAM1, family="slam")
register(FastSLAM2.name, FastSLAM2, family="slam")
