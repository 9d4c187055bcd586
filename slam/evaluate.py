"""Scores of a SLAM run: trajectory errors, landmark map errors and NEES."""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np
from scipy.optimize import linear_sum_assignment

from locmap.errors import InputError
from locmap.metrics import ate, pose_nees, rpe
from locmap.sensorlog import SensorLog
from locmap.trajectory import Trajectory

__all__ = ["MapErrors", "landmark_errors", "observed_landmarks", "score_run"]


@dataclass(frozen=True)
class MapErrors:
    """Landmark map against the true landmarks.

    Attributes
    ----------
    n_estimated : int
        Landmarks in the estimated map.
    n_matched : int
        Estimated landmarks paired one-to-one with a true landmark within the match radius.
    n_spurious : int
        Estimated landmarks left unpaired (duplicates and clutter).
    n_true : int
        True landmarks that could have been mapped (observed at least once).
    rmse_m, max_m : float
        Position error of the matched landmarks (NaN when none matched).
    """

    n_estimated: int
    n_matched: int
    n_spurious: int
    n_true: int
    rmse_m: float
    max_m: float

    @property
    def spurious_fraction(self) -> float:
        """``n_spurious / n_true``: spurious landmarks per true landmark."""
        return self.n_spurious / max(self.n_true, 1)


def landmark_errors(est_xy, true_xy, *, match_radius_m: float = 1.0, n_true=None) -> MapErrors:
    """Pair estimated and true landmarks one-to-one (Hungarian) and measure the map.

    Parameters
    ----------
    est_xy : (K, 2) or (K, 3) array_like
        Estimated landmark positions (a 3-D map is scored on x, y).
    true_xy : (L, 2) or (L, 3) array_like
        True positions (only the landmarks that were observed, for a fair ``n_true``).
    match_radius_m : float
        Pairs farther apart than this do not count as a match.
    n_true : int, optional
        Number of true landmarks that could be mapped; ``L`` by default.
    """
    est, tru = _planar_points(est_xy), _planar_points(true_xy)
    if not (np.all(np.isfinite(est)) and np.all(np.isfinite(tru))):
        raise InputError("landmark_errors: positions must be finite")
    err = np.zeros(0)
    if est.size and tru.size:
        d = np.linalg.norm(est[:, None, :] - tru[None, :, :], axis=2)
        # pairs beyond the radius cost more than any within it, so they are taken only when
        # nothing else is left, and then discarded
        cost = np.where(d <= match_radius_m, d, 1e6 + d)
        r, c = linear_sum_assignment(cost)
        ok = d[r, c] <= match_radius_m
        err = d[r[ok], c[ok]]
    n_match = int(err.size)
    return MapErrors(
        n_estimated=int(est.shape[0]),
        n_matched=n_match,
        n_spurious=int(est.shape[0] - n_match),
        n_true=int(tru.shape[0] if n_true is None else n_true),
        rmse_m=float(np.sqrt(np.mean(err**2))) if n_match else float("nan"),
        max_m=float(err.max()) if n_match else float("nan"),
    )


def _planar_points(points) -> np.ndarray:
    """``(K, 2)`` x, y of ``(K, 2)`` or ``(K, 3)`` points (a flat pair list is K pairs)."""
    p = np.asarray(points, dtype=float)
    if p.ndim == 2 and p.shape[1] == 3:
        return p[:, :2]
    return p.reshape(-1, 2)


def observed_landmarks(log: SensorLog, reference: SensorLog | None = None) -> np.ndarray:
    """True positions ``(L', 2)`` of the landmarks observed in ``log``.

    With unknown association the ids are -1; pass the same log made with known ids as
    ``reference`` (same seed: same observations), or all world landmarks are returned.
    """
    src = reference if reference is not None else log
    ids = np.unique(src.landmarks.id)
    ids = ids[ids >= 0]
    if ids.size == 0:
        return log.world_landmarks[:, :2].copy()
    return log.world_landmarks[ids, :2].copy()


def score_run(
    log: SensorLog,
    traj: Trajectory,
    covs: np.ndarray,
    landmarks_xy=None,
    *,
    true_landmarks=None,
    match_radius_m: float = 1.0,
    filtered_se2=None,
) -> dict:
    """Trajectory and map scores of one run, as a flat dict (JSON-friendly).

    Keys: ``ate_m`` (no alignment), ``ate_se2_m`` (aligned), ``rpe_m`` (1-frame
    translation RMSE), ``nees`` (mean pose NEES over the ``nees_steps`` steps with a
    positive definite covariance; of ``filtered_se2 (N, 3)`` when given: a smoother's
    per-step estimates, to which its per-step covariances belong), and with a map
    ``lm_rmse_m``, ``lm_matched``, ``lm_spurious``, ``lm_estimated``, ``lm_true``.

    With ``filtered_se2`` also ``ate_causal_m`` and ``ate_se2_causal_m``: the ATE of the
    per-step estimates, each made from the steps up to its own (the same as ``ate_m`` for a
    filter; for a smoother what it knew at each step, against ``ate_m`` of its smoothed
    trajectory).
    """
    truth = log.truth_trajectory()
    out = {
        "ate_m": ate(traj, truth).rmse,
        "ate_se2_m": ate(traj, truth, align="se2").rmse,
        "rpe_m": rpe(traj, truth, delta=1).translation.rmse,
    }
    if filtered_se2 is not None:
        causal = Trajectory.from_se2(
            log.t,
            np.asarray(filtered_se2, dtype=float),
            roll_rad=log.imu_rpy[:, 0],
            pitch_rad=log.imu_rpy[:, 1],
        )
        out["ate_causal_m"] = ate(causal, truth).rmse
        out["ate_se2_causal_m"] = ate(causal, truth, align="se2").rmse
    # steps with a (numerically) singular covariance have no NEES: the first step of a run
    # anchored at the truth, or a particle filter whose particles all coincide
    eig = np.linalg.eigvalsh(covs)
    ok = eig.min(axis=1) > 1e-9 * np.maximum(eig.max(axis=1), 1e-300)
    ok &= eig.max(axis=1) > 0
    out["nees_steps"] = int(ok.sum())
    out["nees"] = float("nan")
    if ok.any():
        est = traj.se2 if filtered_se2 is None else np.asarray(filtered_se2, dtype=float)
        try:
            out["nees"] = float(np.mean(pose_nees(est[ok], covs[ok], truth.se2[ok])))
        except InputError:  # a Cholesky failure the eigenvalue test let through
            pass
    if landmarks_xy is not None:
        tru = log.world_landmarks[:, :2] if true_landmarks is None else true_landmarks
        m = landmark_errors(landmarks_xy, tru, match_radius_m=match_radius_m)
        out.update({f"lm_{k}": v for k, v in _rename(asdict(m)).items()})
    return out


def _rename(d: dict) -> dict:
    return {
        "rmse_m": d["rmse_m"],
        "matched": d["n_matched"],
        "spurious": d["n_spurious"],
        "estimated": d["n_estimated"],
        "true": d["n_true"],
    }
