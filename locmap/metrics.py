"""Trajectory error metrics: ATE (with Umeyama alignment), RPE and NEES.

Numpy-only, as evo's core. Estimates and references are :class:`~locmap.trajectory.Trajectory`
objects matched by timestamp. locmap's localizers estimate ``x, y, yaw``, so errors are planar
by default (``planar=True``); pass ``planar=False`` for full 3-D errors.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from locmap.errors import InputError
from locmap.geometry import se2_relative, se3_inverse, wrap_angle
from locmap.trajectory import Trajectory

__all__ = [
    "ATEResult",
    "ErrorStats",
    "RPEResult",
    "ate",
    "chi2_bounds",
    "nees",
    "pose_nees",
    "rpe",
    "umeyama",
]

Alignment = Literal["none", "se2", "se3", "sim3"]


@dataclass(frozen=True)
class ErrorStats:
    """Summary of a vector of non-negative errors."""

    rmse: float
    mean: float
    median: float
    std: float
    max: float
    n: int

    @classmethod
    def of(cls, errors: np.ndarray) -> ErrorStats:
        """Summary of a (N,) array of errors (N >= 1)."""
        e = np.asarray(errors, dtype=float)
        if e.size == 0:
            raise InputError("no errors to summarise (no matched poses)")
        return cls(
            rmse=float(np.sqrt(np.mean(e * e))),
            mean=float(e.mean()),
            median=float(np.median(e)),
            std=float(e.std()),
            max=float(e.max()),
            n=int(e.size),
        )


@dataclass(frozen=True)
class ATEResult:
    """Absolute trajectory error.

    Attributes
    ----------
    translation : ErrorStats
        Position error in metres (xy when planar).
    yaw : ErrorStats
        Absolute heading error in radians, after alignment.
    errors_m : (M,) ndarray
        Per-pose position error.
    T_ref_est : (4, 4) ndarray
        Alignment applied to the estimate (identity for ``align="none"``).
    scale : float
        Scale of a ``sim3`` alignment (1 otherwise).
    """

    translation: ErrorStats
    yaw: ErrorStats
    errors_m: np.ndarray = field(repr=False)
    T_ref_est: np.ndarray = field(repr=False)
    scale: float = 1.0

    @property
    def rmse(self) -> float:
        """RMSE of the translation errors in metres (the ATE)."""
        return self.translation.rmse


@dataclass(frozen=True)
class RPEResult:
    """Relative pose error over a fixed frame or distance delta."""

    translation: ErrorStats
    rotation: ErrorStats
    trans_errors_m: np.ndarray = field(repr=False)
    rot_errors_rad: np.ndarray = field(repr=False)
    delta: float
    delta_unit: str


def umeyama(src, dst, *, with_scale: bool = False) -> tuple[np.ndarray, np.ndarray, float]:
    """Least-squares similarity transform mapping ``src`` onto ``dst`` (Umeyama 1991).

    Minimises ``sum ||dst_i - (s R src_i + t)||^2``.

    Parameters
    ----------
    src, dst : (N, d) array_like
        Corresponding points, d = 2 or 3, N >= 2 (N >= d for a unique rotation).
    with_scale : bool
        Estimate ``s``; otherwise ``s = 1`` (a rigid transform).

    Returns
    -------
    R : (d, d) ndarray
    t : (d,) ndarray
    s : float
    """
    src = np.asarray(src, dtype=float)
    dst = np.asarray(dst, dtype=float)
    if src.shape != dst.shape or src.ndim != 2 or src.shape[0] < 2:
        raise InputError(
            f"umeyama: need two (N, d) arrays with N >= 2, got {src.shape}, {dst.shape}"
        )
    mu_s, mu_d = src.mean(0), dst.mean(0)
    xs, xd = src - mu_s, dst - mu_d
    cov = xd.T @ xs / src.shape[0]
    U, D, Vt = np.linalg.svd(cov)
    S = np.eye(src.shape[1])
    if np.linalg.det(U) * np.linalg.det(Vt) < 0:
        S[-1, -1] = -1.0
    R = U @ S @ Vt
    if with_scale:
        var_s = (xs * xs).sum() / src.shape[0]
        s = float(np.trace(np.diag(D) @ S) / var_s) if var_s > 0 else 1.0
    else:
        s = 1.0
    t = mu_d - s * R @ mu_s
    return R, t, s


def _matched(est: Trajectory, ref: Trajectory, max_dt: float) -> tuple[Trajectory, Trajectory]:
    i_est, i_ref = est.associate(ref, max_dt=max_dt)
    if i_est.size == 0:
        raise InputError(
            f"no poses of the estimate lie within {max_dt} s of a reference pose "
            "(check the timestamps)"
        )
    return est[i_est], ref[i_ref]


def _alignment(est: Trajectory, ref: Trajectory, align: Alignment) -> tuple[np.ndarray, float]:
    T = np.eye(4)
    if align == "none":
        return T, 1.0
    if len(est) < 2:
        raise InputError(f"align={align!r} needs at least 2 matched poses")
    if align == "se2":
        # 4-DoF alignment: rotation about z (the only one odometry cannot observe with an
        # IMU's gravity reference) and a translation in x, y, z
        R2, t2, s = umeyama(est.xyz[:, :2], ref.xyz[:, :2])
        T[:2, :2] = R2
        T[:2, 3] = t2
        T[2, 3] = float(np.mean(ref.xyz[:, 2] - est.xyz[:, 2]))
        return T, s
    if align in ("se3", "sim3"):
        R, t, s = umeyama(est.xyz, ref.xyz, with_scale=align == "sim3")
        T[:3, :3] = R
        T[:3, 3] = t
        return T, s
    raise InputError(f"align: unknown alignment {align!r}; choose none, se2, se3 or sim3")


def ate(
    est: Trajectory,
    ref: Trajectory,
    *,
    align: Alignment = "none",
    planar: bool = True,
    max_dt: float = 0.01,
) -> ATEResult:
    """Absolute trajectory error of ``est`` against ``ref``.

    Parameters
    ----------
    est, ref : Trajectory
        Matched by timestamp within ``max_dt`` seconds.
    align : {"none", "se2", "se3", "sim3"}
        Align the estimate to the reference first (Umeyama). ``se2`` is the 4-DoF
        alignment: a rotation about z and a translation in x, y, z.
    planar : bool
        Measure position error in x, y only (locmap's localizers estimate a planar pose).
    max_dt : float

    Returns
    -------
    ATEResult
    """
    est_m, ref_m = _matched(est, ref, max_dt)
    T, s = _alignment(est_m, ref_m, align)
    xyz = s * est_m.xyz @ T[:3, :3].T + T[:3, 3]
    diff = xyz - ref_m.xyz
    if planar:
        diff = diff[:, :2]
    err = np.linalg.norm(diff, axis=1)
    yaw_align = np.arctan2(T[1, 0], T[0, 0])
    yaw_err = np.abs(wrap_angle(est_m.yaw + yaw_align - ref_m.yaw))
    return ATEResult(
        translation=ErrorStats.of(err),
        yaw=ErrorStats.of(yaw_err),
        errors_m=err,
        T_ref_est=T,
        scale=s,
    )


def _pairs(ref: Trajectory, delta: float, unit: str) -> tuple[np.ndarray, np.ndarray]:
    n = len(ref)
    if unit == "frames":
        k = int(delta)
        if k < 1 or k != delta:
            raise InputError(f"rpe: a frame delta must be a positive integer, got {delta}")
        i = np.arange(max(n - k, 0))
        return i, i + k
    if unit == "m":
        if not delta > 0:
            raise InputError(f"rpe: a distance delta must be > 0, got {delta}")
        d = ref.distances()
        j = np.searchsorted(d, d + delta, side="left")
        ok = j < n
        return np.flatnonzero(ok), j[ok]
    raise InputError(f"rpe: unknown delta unit {unit!r}; use 'frames' or 'm'")


def rpe(
    est: Trajectory,
    ref: Trajectory,
    *,
    delta: float = 1,
    delta_unit: Literal["frames", "m"] = "frames",
    planar: bool = True,
    max_dt: float = 0.01,
) -> RPEResult:
    """Relative pose error: drift of the motion between poses ``delta`` apart.

    For each pair (i, j) with j the first pose ``delta`` frames (or metres travelled on the
    reference) after i, the error is ``(ref_i^-1 ref_j)^-1 (est_i^-1 est_j)``; its
    translation norm and rotation angle are summarised.
    """
    est_m, ref_m = _matched(est, ref, max_dt)
    i, j = _pairs(ref_m, delta, delta_unit)
    if i.size == 0:
        raise InputError(f"rpe: the trajectory is shorter than the delta {delta} {delta_unit}")
    if planar:
        pe, pr = est_m.se2, ref_m.se2
        d_est = se2_relative(pe[i], pe[j])
        d_ref = se2_relative(pr[i], pr[j])
        e = se2_relative(d_ref, d_est)
        trans = np.linalg.norm(e[:, :2], axis=1)
        rot = np.abs(e[:, 2])
    else:
        from scipy.spatial.transform import Rotation

        Te, Tr = est_m.matrices(), ref_m.matrices()
        d_est = se3_inverse(Te[i]) @ Te[j]
        d_ref = se3_inverse(Tr[i]) @ Tr[j]
        E = se3_inverse(d_ref) @ d_est
        trans = np.linalg.norm(E[:, :3, 3], axis=1)
        rot = np.linalg.norm(Rotation.from_matrix(E[:, :3, :3]).as_rotvec(), axis=1)
    return RPEResult(
        translation=ErrorStats.of(trans),
        rotation=ErrorStats.of(rot),
        trans_errors_m=trans,
        rot_errors_rad=rot,
        delta=float(delta),
        delta_unit=delta_unit,
    )


def nees(errors, covariances, *, angle_indices=()) -> np.ndarray:
    """Normalised estimation error squared, ``e_i^T P_i^-1 e_i``.

    Parameters
    ----------
    errors : (N, d) array_like
        Estimate minus truth.
    covariances : (N, d, d) array_like
        Symmetric positive definite.
    angle_indices : sequence of int
        Components holding angles; they are wrapped to [-pi, pi) first.

    Returns
    -------
    (N,) ndarray
        Chi-square distributed with d degrees of freedom for a consistent estimator.
    """
    e = np.array(errors, dtype=float, ndmin=2)
    P = np.asarray(covariances, dtype=float)
    if P.ndim == 2:
        P = P[None]
    if P.shape != (*e.shape, e.shape[1]):
        raise InputError(f"nees: errors {e.shape} do not fit covariances {P.shape}")
    for k in angle_indices:
        e[:, k] = wrap_angle(e[:, k])
    try:
        L = np.linalg.cholesky(P)
    except np.linalg.LinAlgError:
        raise InputError("nees: a covariance is not positive definite") from None
    # solve L y = e instead of inverting P: better conditioned
    y = np.linalg.solve(L, e[..., None])[..., 0]
    return np.einsum("ni,ni->n", y, y)


def pose_nees(est_se2, cov, ref_se2) -> np.ndarray:
    """NEES of planar poses ``(N, 3)`` with covariances ``(N, 3, 3)``, yaw wrapped."""
    diff = np.asarray(est_se2, dtype=float) - np.asarray(ref_se2, dtype=float)
    return nees(diff, cov, angle_indices=(2,))


def chi2_bounds(dof: int, n_runs: int = 1, confidence: float = 0.95) -> tuple[float, float]:
    """Two-sided bounds of the mean of ``n_runs`` chi-square(``dof``) variables.

    The average NEES over ``n_runs`` Monte-Carlo runs of a consistent filter lies in
    ``[lo, hi]`` with probability ``confidence`` (Bar-Shalom et al. 2001, sec. 5.4).
    """
    if dof < 1 or n_runs < 1 or not 0 < confidence < 1:
        raise InputError("chi2_bounds: need dof >= 1, n_runs >= 1 and 0 < confidence < 1")
    from scipy.stats import chi2

    a = (1.0 - confidence) / 2.0
    k = dof * n_runs
    return float(chi2.ppf(a, k) / n_runs), float(chi2.ppf(1.0 - a, k) / n_runs)
