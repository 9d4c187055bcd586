"""FastSLAM 1.0 and 2.0: a particle filter over poses, a small EKF per landmark per particle.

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

Everything is vectorised over particles: maps are arrays ``(M, K, d)`` and ``(M, K, d, d)``.
Resampling (systematic, when the effective sample size falls below a threshold) indexes
those arrays, which copies them: particle maps are independent after resampling.

Two modes (:mod:`slam.fastslam3d`), set by the first step: planar (pose ``x, y, yaw``,
landmarks ``x, y``, range-bearing; format-1 logs, the benchmark scenarios), and with height
when the steps carry elevation (pose ``x, y, z, yaw`` with roll and pitch from the IMU,
landmarks ``x, y, z`` with 3x3 EKFs, range-bearing-elevation, the 2.0 proposal in 4-D); the
estimate then carries ``z`` and ``z_var``.

The covariance of the estimate is the weighted covariance of the particles, and it is *not*
the pose's uncertainty (``covariance_is_uncertainty = False``). Resampling leaves few
distinct particles, and their paths coalesce: tens of steps back all particles descend from
a handful of ancestors, a few hundred back from one. The particle spread holds only the
motion noise since that common ancestor, while the error against the truth holds the map's
error, which all particles share (Bailey, Nieto and Nebot 2006, "Consistency of the
FastSLAM algorithm"). Measured on the terrain loop (20 Monte-Carlo runs of 503 steps, 4-DoF,
95 % bounds of the mean 2.9-5.3): consistent over the first 20 steps (NEES 4.4-5.2), then
mean NEES 80-300 at 100 particles, about 36 at 400 (1.0 and 2.0 alike) and 9.5 for 2.0 at
1600 (5 runs, 28 ms per step): more particles and the 2.0 proposal narrow the gap, but not
at a price worth paying.
"""

from __future__ import annotations

import numpy as np

from locmap.errors import InputError
from locmap.geometry import wrap_angle
from locmap.localization import LogStep, PoseEstimate, register
from locmap.localizers import bind_params, check_count, check_number
from locmap.sensorlog import SensorNoise, as_noise
from slam._particles import (
    effective_sample_size,
    hsh,
    mm,
    psd_sqrt,
    stacked_proposal,
    sym,
    systematic_resample,
)
from slam._particles import wrap as _wrap
from slam.association import (
    DEFAULT_GATE,
    DEFAULT_NEW_THRESHOLD,
    NEW,
    check_association,
    check_common_params,
    jcbb,
    nearest_neighbor,
)
from slam.ekf3d import step_elevations
from slam.fastslam3d import HeightMode, PlanarMode, weighted_pose_stats
from slam.models import check_step

#: Height process noise (m per metre driven) of the particle filters. Larger than the EKF's
#: (:data:`slam.models3d.DEFAULT_Z_STD_PER_M`): the particles must spread in height over what
#: the odometry-along-attitude model misses between landmark sightings, or the resampled set
#: loses the true height for good (path degeneracy). Chosen on a validation log (lunar-small-v0,
#: kinematic coverage run, seed 1; filter seeds 0 and 1): z RMSE of FastSLAM 2.0 0.13 m at
#: 0.02, 0.07 at 0.035, 0.05 at 0.05, 0.06 at 0.1; FastSLAM 1.0 alike.
PARTICLE_Z_STD_PER_M = 0.05

__all__ = [
    "MAX_PARTICLES",
    "FastSLAM1",
    "FastSLAM2",
    "effective_sample_size",
    "systematic_resample",
]


#: The most particles a FastSLAM filter takes (each holds its own landmark map: a
#: million would need gigabytes before the first landmark).
MAX_PARTICLES = 100_000


class _FastSLAM:
    """Shared machinery of FastSLAM 1.0 and 2.0 (see the subclasses for the parameters)."""

    name = "fastslam"
    uses_truth = False
    #: The weighted particle covariance is not the pose's uncertainty (see the module notes):
    #: consumers must not weigh by it (the grid backend's variance layer).
    covariance_is_uncertainty = False
    _version = 1

    @classmethod
    def check_params(cls, **params) -> None:
        """Check the parameters without building anything (ConfigError naming the bad one).

        ``n_particles`` is an integer in [1, :data:`MAX_PARTICLES`].
        """
        p = bind_params(cls, params)
        check_common_params(p)
        check_count("n_particles", p["n_particles"], low=1, high=MAX_PARTICLES)
        check_number("resample_threshold", p["resample_threshold"], low=0.0, high=1.0)

    def __init__(
        self,
        noise: SensorNoise | dict | None = None,
        n_particles: int = 100,
        association: str = "auto",
        gate: float = DEFAULT_GATE,
        new_threshold: float = DEFAULT_NEW_THRESHOLD,
        resample_threshold: float = 0.5,
        jcbb_prob: float = 0.95,
        z_std_per_m: float = PARTICLE_Z_STD_PER_M,
    ) -> None:
        self.check_params(
            noise=noise,
            n_particles=n_particles,
            association=association,
            gate=gate,
            new_threshold=new_threshold,
            resample_threshold=resample_threshold,
            jcbb_prob=jcbb_prob,
            z_std_per_m=z_std_per_m,
        )
        self.noise = as_noise(noise)
        self.n_particles = int(n_particles)  # checked above, as every value here
        self.association, self.gate, self.new_threshold = check_association(
            association, gate, new_threshold
        )
        self.resample_threshold = float(resample_threshold)
        self.jcbb_prob = float(jcbb_prob)
        self.z_std_per_m = float(z_std_per_m)
        self._planar = PlanarMode(self.noise, self.gate, self.new_threshold)
        self._height: HeightMode | None = None  # built on the first step with elevation
        self.n_resamples = 0
        self.reset(PoseEstimate(0.0, 0.0, 0.0, np.zeros((3, 3))))

    # -- protocol -------------------------------------------------------------------------

    def reset(self, initial: PoseEstimate, *, seed: int | None = None) -> None:
        """Start all particles at ``initial`` (drawn from its covariance) with empty maps.

        The mode is set by the first step: planar, or with height when it carries elevation
        (the particles' heights are then drawn from ``initial.z, initial.z_var``, or 0).
        """
        m = self.n_particles
        self._rng = np.random.default_rng(seed)
        L = psd_sqrt(initial.cov)
        self._poses = initial.se2 + self._rng.standard_normal((m, 3)) @ L.T
        self._poses[:, 2] = wrap_angle(self._poses[:, 2])
        self._z0 = (0.0, 0.0) if initial.z is None else (initial.z, initial.z_var)
        self._mode = self._planar
        self._alloc_maps()
        self._logw = np.zeros(m)
        self._slot: dict[int, int] = {}  # known association: the same slots in every particle
        self._first = True
        self._rp = self._rp_prev = np.zeros(2)
        self.n_resamples = 0

    @property
    def has_height(self) -> bool:
        """Whether the filter runs with height (its first step carried elevation)."""
        return self._mode is not self._planar

    @property
    def _R(self) -> np.ndarray:
        """The measurement covariance of the current mode ``(dim_z, dim_z)``."""
        return self._mode.R

    def _alloc_maps(self, cap: int = 16) -> None:
        m, d = self.n_particles, self._mode.dim_z
        self._mu = np.zeros((m, cap, d))
        self._cov = np.zeros((m, cap, d, d))
        self._lid = np.full((m, cap), -1, dtype=np.int64)
        self._n = np.zeros(m, dtype=np.int64)

    def _enter_height(self) -> None:
        """Switch to the height mode (first step with elevation): poses ``(M, 4)``, 3-D maps."""
        if self._height is None:
            self._height = HeightMode(self.noise, self.gate, self.new_threshold, self.z_std_per_m)
        self._mode = self._height
        self._poses = HeightMode.lift(self._poses, *self._z0, self._rng)
        self._alloc_maps()

    def _height_inputs(self, step: LogStep) -> tuple[np.ndarray, np.ndarray]:
        """Validated elevations ``(K,)`` of the observations kept, and the IMU's roll, pitch."""
        if not self._first and not self.has_height:
            raise InputError(
                f"{self.name}: step {step.index}: landmark_elevation_rad is given but the "
                "filter is planar (the first step carried no elevation)"
            )
        elev = step_elevations(step, self.name)
        rp = np.asarray(step.imu, dtype=float).reshape(-1)[:2]
        if rp.shape != (2,) or not np.all(np.isfinite(rp)):
            raise InputError(
                f"{self.name}: step {step.index}: the IMU's roll and pitch must be finite, got {rp}"
            )
        return elev, rp

    def step(self, step: LogStep) -> PoseEstimate:
        """Sample the poses, update the maps and weights, resample when the ESS is low.

        A step with ``landmark_elevation_rad`` is a 3-D step; the first step sets the mode.
        """
        rng, brg, ids = check_step(step, self.name)
        z = np.column_stack([rng, brg])
        height = step.landmark_elevation_rad is not None or (not self._first and self.has_height)
        if height:  # step_elevations refuses a missing elevation in the height mode
            elev, rp = self._height_inputs(step)
            z = np.column_stack([z, elev])
        mode = self.association
        if mode == "auto":
            mode = "known" if np.all(ids >= 0) else "nn"
        if mode == "known" and np.any(ids < 0):
            k = int(np.flatnonzero(ids < 0)[0])
            raise InputError(
                f"{self.name}: step {step.index}: landmark_id[{k}] = -1 but "
                "association='known' needs ids (use 'nn' or 'jcbb')"
            )
        if height:
            if self._first:
                self._enter_height()
            # the attitude over the step: the mean of the readings at its two ends
            self._rp = rp if self._first else 0.5 * (self._rp_prev + rp)
            self._rp_prev = rp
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
        """Copy of the particle poses ``(M, 3)``, ``(M, 4)`` = ``x, y, z, yaw`` with height."""
        return self._poses.copy()

    @property
    def weights(self) -> np.ndarray:
        """Normalised particle weights ``(M,)``."""
        lw = self._logw - self._logw.max()
        w = np.exp(lw)
        return w / w.sum()

    def particle_map(self, p: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Copies of particle ``p``'s landmark means ``(K, d)``, covariances and ids ``(K,)``."""
        k = int(self._n[p])
        return self._mu[p, :k].copy(), self._cov[p, :k].copy(), self._lid[p, :k].copy()

    def landmark_map(self) -> tuple[np.ndarray, np.ndarray]:
        """The map of the most likely particle: positions ``(K, d)`` and ids ``(K,)``.

        ``d`` = 2, or 3 (``x, y, z``) with height.
        """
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
        mean, cov = weighted_pose_stats(self._poses, self.weights, self._mode.yaw)
        if self.has_height:
            return PoseEstimate.from_xyz_yaw(mean, cov)
        return PoseEstimate.from_se2(mean, cov)

    # -- maps -----------------------------------------------------------------------------

    def _grow(self, need: int) -> None:
        cap = self._mu.shape[1]
        if need <= cap:
            return
        new = max(need, 2 * cap)
        m, d = self.n_particles, self._mode.dim_z
        mu = np.zeros((m, new, d))
        cov = np.zeros((m, new, d, d))
        lid = np.full((m, new), -1, dtype=np.int64)
        mu[:, :cap], cov[:, :cap], lid[:, :cap] = self._mu, self._cov, self._lid
        self._mu, self._cov, self._lid = mu, cov, lid

    def _add(self, p: np.ndarray, z: np.ndarray, ids: np.ndarray) -> None:
        """New landmarks from the observations ``z (q, dim_z)`` in particles ``p (q,)``.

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
        lm, _, Gz = self._mode.place(self._poses[p], z)
        self._mu[p, slots] = lm
        self._cov[p, slots] = sym(Gz @ self._R @ np.swapaxes(Gz, -1, -2))
        self._lid[p, slots] = ids
        np.add.at(self._n, p, 1)

    def _ekf_update(self, p: np.ndarray, j: np.ndarray, z: np.ndarray) -> np.ndarray:
        """EKF updates of landmarks ``j`` of particles ``p`` (d x d); their log-likelihoods."""
        g = self._mode
        mu, S = self._mu[p, j], self._cov[p, j]
        zhat, _, Hl = g.observe(self._poses[p], mu)
        Q = hsh(Hl, S) + g.R
        Qinv, det = g.inv(Q)
        nu = z - zhat
        nu[:, 1] = _wrap(nu[:, 1])
        K = mm(mm(S, np.swapaxes(Hl, -1, -2)), Qinv)
        self._mu[p, j] = mu + np.einsum("qij,qj->qi", K, nu)
        IKH = np.eye(g.dim_z) - mm(K, Hl)
        self._cov[p, j] = hsh(IKH, S) + hsh(K, np.broadcast_to(g.R, S.shape))  # Joseph
        quad = g.maha(nu, Q)
        return -0.5 * quad - g.log_norm - 0.5 * np.log(det)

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
        nu : (M, m, K, dim_z) ndarray or None
            Innovations (zero where screened out), only with ``full_nu``.
        C : (M, K, dim_z, dim_z) ndarray
            Innovation covariances (the pose term of ``Sx`` included).
        Hx : (M, K, dim_z, dim_x) ndarray
        d2 : (M, m, K) ndarray
        """
        g = self._mode
        k = int(self._n.max())
        mu, S = self._mu[:, :k], self._cov[:, :k]
        with np.errstate(divide="ignore", invalid="ignore"):  # empty slots: masked below
            zhat, Hx, Hl = g.observe(self._poses[:, None, :], mu)
        C = hsh(Hl, S) + g.R
        if Sx is not None:
            C = C + hsh(Hx, np.broadcast_to(Sx[:, None], (*Hx.shape[:2], g.dim_x, g.dim_x)))
        valid = np.arange(k)[None, :] < self._n[:, None]
        dr = z[None, :, None, 0] - zhat[:, None, :, 0]
        keep = (dr * dr <= g.new_threshold * C[:, None, :, 0, 0]) & valid[:, None, :]
        p, i, j = np.nonzero(keep)
        nu_k = np.empty((p.size, g.dim_z))
        nu_k[:, 0] = dr[p, i, j]
        nu_k[:, 1] = _wrap(z[i, 1] - zhat[p, j, 1])
        if g.dim_z == 3:
            nu_k[:, 2] = z[i, 2] - zhat[p, j, 2]
        d2 = np.full(keep.shape, np.inf)
        d2[p, i, j] = g.maha(nu_k, C[p, j])
        nu = None
        if full_nu:
            nu = np.zeros((*keep.shape, g.dim_z))
            nu[p, i, j] = nu_k
        return nu, C, Hx, d2

    def _associate(self, z: np.ndarray, Sx: np.ndarray | None, mode: str) -> np.ndarray:
        """Per-particle assignment ``(M, m)``: slot, NEW or DISCARD."""
        m_obs = z.shape[0]
        if int(self._n.max()) == 0:
            return np.full((self.n_particles, m_obs), NEW, dtype=np.int64)
        g = self._mode
        nu, C, Hx, d2 = self._map_distances(z, Sx, full_nu=mode == "jcbb")
        if mode == "nn":
            return nearest_neighbor(d2, gate=g.gate, new_threshold=g.new_threshold)
        out = np.empty((self.n_particles, m_obs), dtype=np.int64)
        for p in range(self.n_particles):
            out[p] = jcbb(
                d2[p],
                self._joint_nis(nu[p], C[p], Hx[p], None if Sx is None else Sx[p]),
                gate=g.gate,
                new_threshold=g.new_threshold,
                prob=self.jcbb_prob,
                dof=g.dim_z,
            )
        return out

    @staticmethod
    def _joint_nis(nu, C, Hx, Sx):
        """Joint NIS of pairings of one particle: independent given the pose, coupled by Sx."""
        dz, dx = Hx.shape[-2:]

        def joint_nis(obs: np.ndarray, lms: np.ndarray) -> float:
            n = obs.size
            S = np.zeros((dz * n, dz * n))
            v = np.empty(dz * n)
            for r, (i, j) in enumerate(zip(obs.tolist(), lms.tolist())):
                S[dz * r : dz * r + dz, dz * r : dz * r + dz] = C[j]
                v[dz * r : dz * r + dz] = nu[i, j]
            if Sx is not None:
                Hs = Hx[lms].reshape(dz * n, dx)
                # C already holds each block's own pose term; add the cross terms only
                full = Hs @ Sx @ Hs.T
                for r in range(n):
                    full[dz * r : dz * r + dz, dz * r : dz * r + dz] = 0.0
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
            np.add.at(self._logw, pn, self._mode.log_p_new)

    def _sample_motion(self, u: np.ndarray) -> None:
        self._poses = self._mode.sample(self._poses, u, self._rp, self._rng)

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
        observation starts a landmark (27.6); in between it is discarded. Quantiles for
        2 dof; with height they become the 3-dof quantiles of the same probability.
    resample_threshold : float
        Resample when the effective sample size falls below this fraction of M.
    jcbb_prob : float
        Confidence of JCBB's joint gate.
    z_std_per_m : float
        Height process noise (m per metre driven) of the height mode: what the odometry
        along the IMU attitude misses (:func:`slam.ekf3d.height_process_var`); default
        :data:`PARTICLE_Z_STD_PER_M`.

    Notes
    -----
    ``covariance_is_uncertainty`` is False: the estimate's ``cov`` and ``z_var`` are the
    particles' spread, far below the actual error (module notes).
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
        m, dx = self.n_particles, self._mode.dim_x
        if u is not None:
            mu_x, Sx = self._mode.predict(self._poses, u, self._rp)
        else:
            mu_x, Sx = self._poses.copy(), np.zeros((m, dx, dx))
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
        """Refine ``N(mu_x (M, D), Sx (M, D, D))`` by the matched observations; weigh particles.

        All matched observations of the step enter at once, stacked and linearised at the
        motion prediction: ``L = H Sx H^T + Q_b`` with ``Q_b = blockdiag(H_l Sigma_l H_l^T + R)``
        is the joint predictive covariance of the stacked innovation, ``log N(nu; 0, L)`` the
        particle's weight, and the proposal is the Kalman update of ``N(mu_x, Sx)``.

        Two equal forms (:func:`slam._particles.stacked_proposal`): the information form
        (``information=True``, used whenever ``Sx`` is invertible, i.e. every odometry std is
        > 0) and the covariance form (a standstill under a noise model without floors makes
        ``Sx`` singular). Unmatched observations get ``H = 0``, an identity block and a zero
        innovation, which leaves both untouched.
        """
        g = self._mode
        m = assign.shape[0]
        matched = assign >= 0
        if not matched.any():
            return mu_x, Sx
        j = np.where(matched, assign, 0)
        p = np.arange(m)[:, None]
        with np.errstate(divide="ignore", invalid="ignore"):  # unmatched: overwritten below
            zhat, Hx, Hl = g.observe(mu_x[:, None, :], self._mu[p, j])
            Qj = hsh(Hl, self._cov[p, j]) + g.R
        nu = z[None] - zhat
        nu[..., 1] = wrap_angle(nu[..., 1])
        off = ~matched
        Hx[off] = 0.0
        Qj[off] = np.eye(g.dim_z)
        nu[off] = 0.0
        mu_x, post, quad, logdet = stacked_proposal(mu_x, Sx, nu, Hx, Qj, g.inv, information)
        self._logw += -0.5 * quad - 0.5 * logdet - g.log_norm * matched.sum(axis=1)
        mu_x[:, g.yaw] = wrap_angle(mu_x[:, g.yaw])
        return mu_x, post

    def _draw(self, mu_x: np.ndarray, Sx: np.ndarray) -> None:
        eps = self._rng.standard_normal((self.n_particles, self._mode.dim_x))
        try:
            root = np.linalg.cholesky(Sx)
        except np.linalg.LinAlgError:  # singular (no motion noise at all): any PSD root
            root = psd_sqrt(Sx)
        poses = mu_x + np.einsum("pij,pj->pi", root, eps)
        poses[:, self._mode.yaw] = wrap_angle(poses[:, self._mode.yaw])
        self._poses = poses


register(FastSLAM1.name, FastSLAM1, family="slam")
register(FastSLAM2.name, FastSLAM2, family="slam")
