"""Particle-filter machinery shared by FastSLAM's planar and 3-D modes.

Resampling (systematic, with an explicit Generator), the effective sample size, and the
small-matrix algebra of the per-particle landmark EKFs: stacks of 2x2 and 3x3 blocks are
written out element by element, which is several times faster than numpy's stacked matmul
and inverse for blocks this small.
"""

from __future__ import annotations

import numpy as np

from locmap.errors import InputError

__all__ = [
    "LOG_2PI",
    "effective_sample_size",
    "hsh",
    "inv2",
    "inv3",
    "mahalanobis3",
    "mm",
    "psd_sqrt",
    "stacked_proposal",
    "sym",
    "systematic_resample",
    "wrap",
]

LOG_2PI = float(np.log(2.0 * np.pi))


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


def inv2(S: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Inverses and determinants of symmetric (..., 2, 2) matrices in closed form."""
    a, b, d = S[..., 0, 0], S[..., 0, 1], S[..., 1, 1]
    det = a * d - b * b
    inv = np.empty_like(S)
    inv[..., 0, 0] = d / det
    inv[..., 1, 1] = a / det
    inv[..., 0, 1] = -b / det
    inv[..., 1, 0] = -b / det
    return inv, det


def inv3(S: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Inverses and determinants of symmetric (..., 3, 3) matrices (adjugate over determinant)."""
    a, b, c = S[..., 0, 0], S[..., 0, 1], S[..., 0, 2]
    d, e, f = S[..., 1, 1], S[..., 1, 2], S[..., 2, 2]
    A = d * f - e * e
    B = c * e - b * f
    C = b * e - c * d
    det = a * A + b * B + c * C
    inv = np.empty_like(S)
    inv[..., 0, 0] = A / det
    inv[..., 0, 1] = inv[..., 1, 0] = B / det
    inv[..., 0, 2] = inv[..., 2, 0] = C / det
    inv[..., 1, 1] = (a * f - c * c) / det
    inv[..., 1, 2] = inv[..., 2, 1] = (b * c - a * e) / det
    inv[..., 2, 2] = (a * d - b * b) / det
    return inv, det


def mahalanobis3(nu, S) -> np.ndarray:
    """Squared Mahalanobis distances ``nu^T S^-1 nu``: ``nu (..., 3)``, ``S (..., 3, 3)``."""
    Sinv, _ = inv3(np.asarray(S, dtype=float))
    nu = np.asarray(nu, dtype=float)
    return np.einsum("...i,...ij,...j->...", nu, Sinv, nu)


def wrap(a: np.ndarray) -> np.ndarray:
    """Angles to [-pi, pi): one np.mod, for the hot loops.

    geometry.wrap_angle also folds the rounding case that lands exactly on +pi; an
    innovation there is gated out anyway.
    """
    return np.mod(a + np.pi, 2.0 * np.pi) - np.pi


def hsh(H: np.ndarray, S: np.ndarray) -> np.ndarray:
    """``H S H^T`` for stacks of small matrices, (..., r, n) and (..., n, n), exactly symmetric.

    Written out element by element: numpy's stacked matmul is slow for 2x2 and 3x3 blocks.
    """
    r, n = H.shape[-2:]
    rows = range(r)
    HS = [[sum(H[..., a, t] * S[..., t, c] for t in range(n)) for c in range(n)] for a in rows]
    out = np.empty((*H.shape[:-2], r, r))
    for a in rows:
        for b in range(a, r):
            out[..., a, b] = sum(HS[a][c] * H[..., b, c] for c in range(n))
    for a in rows:
        for b in range(a):
            out[..., a, b] = out[..., b, a]
    return out


def mm(A: np.ndarray, B: np.ndarray) -> np.ndarray:
    """Products of stacks of small matrices (..., r, n) @ (..., n, c), element by element."""
    r, n = A.shape[-2:]
    c = B.shape[-1]
    out = np.empty((*np.broadcast_shapes(A.shape[:-2], B.shape[:-2]), r, c))
    for a in range(r):
        for b in range(c):
            acc = A[..., a, 0] * B[..., 0, b]
            for t in range(1, n):
                acc = acc + A[..., a, t] * B[..., t, b]
            out[..., a, b] = acc
    return out


def sym(A: np.ndarray) -> np.ndarray:
    """``(A + A^T) / 2`` over the last two axes."""
    return 0.5 * (A + np.swapaxes(A, -1, -2))


def psd_sqrt(P: np.ndarray) -> np.ndarray:
    """A square root ``L L^T = P`` of symmetric PSD matrices (..., n, n) (zero allowed)."""
    w, V = np.linalg.eigh(sym(P))
    return V * np.sqrt(np.clip(w, 0.0, None))[..., None, :]


def stacked_proposal(mu_x, Sx, nu, Hx, Qj, inv, information: bool | None = None):
    """Kalman update of ``N(mu_x (M, D), Sx (M, D, D))`` by stacked observations, per particle.

    The observations ``m`` of a particle are independent given the pose: the stacked
    innovation ``nu (M, m, dz)`` has the Jacobian ``Hx (M, m, dz, D)`` and the block-diagonal
    covariance ``Q_b = blockdiag(Qj (M, m, dz, dz))`` besides the pose term, so its predictive
    covariance is ``L = H Sx H^T + Q_b``. Two equal forms: the information form (whenever
    ``Sx`` is invertible) works on D x D and dz x dz blocks only,
    ``Sigma = (Sx^-1 + H^T Q_b^-1 H)^-1`` with Woodbury and the determinant lemma for
    ``nu^T L^-1 nu`` and ``log det L``; the covariance form (``Sx`` singular) solves with the
    stacked ``L`` and keeps ``Sigma`` in Joseph form. ``inv`` inverts dz x dz blocks
    (:func:`inv2`, :func:`inv3`), returning inverses and determinants.

    Returns
    -------
    mu : (M, D) ndarray
        Posterior means (angles not wrapped).
    post : (M, D, D) ndarray
        Posterior covariances.
    quad, logdet : (M,) ndarray
        ``nu^T L^-1 nu`` and ``log det L``.
    """
    m, n_obs, dz, dx = Hx.shape
    if information is None:
        information = bool(np.all(np.linalg.det(Sx) > 1e-300))
    if information:
        Qinv, det_q = inv(Qj)  # (M, m, dz, dz)
        QiH = Qinv @ Hx  # (M, m, dz, D)
        A = np.einsum("pmai,pmaj->pij", Hx, QiH)  # H^T Q_b^-1 H
        b = np.einsum("pmai,pma->pi", QiH, nu)  # H^T Q_b^-1 nu
        Sx_inv = np.linalg.inv(Sx)
        post = sym(np.linalg.inv(Sx_inv + A))
        quad = np.einsum("pma,pmab,pmb->p", nu, Qinv, nu) - np.einsum("pi,pij,pj->p", b, post, b)
        logdet = np.log(det_q).sum(axis=1) + np.linalg.slogdet(Sx)[1] - np.linalg.slogdet(post)[1]
        mu_x = mu_x + np.einsum("pij,pj->pi", post, b)
    else:
        H = Hx.reshape(m, dz * n_obs, dx)
        HT = np.swapaxes(H, -1, -2)
        Qb = np.zeros((m, dz * n_obs, dz * n_obs))
        d = np.arange(n_obs)
        Qb.reshape(m, n_obs, dz, n_obs, dz)[:, d, :, d, :] = np.swapaxes(Qj, 0, 1)
        L = sym(H @ Sx @ HT + Qb)
        C = np.linalg.cholesky(L)
        v = nu.reshape(m, dz * n_obs)
        y = np.linalg.solve(C, v[..., None])[..., 0]
        quad = np.einsum("pi,pi->p", y, y)
        logdet = 2.0 * np.log(np.diagonal(C, axis1=-2, axis2=-1)).sum(axis=-1)
        Kx = np.swapaxes(np.linalg.solve(L, H @ Sx), -1, -2)  # Sx H^T L^-1
        mu_x = mu_x + np.einsum("pij,pj->pi", Kx, v)
        IKH = np.eye(dx) - Kx @ H
        post = sym(IKH @ Sx @ np.swapaxes(IKH, -1, -2) + Kx @ Qb @ np.swapaxes(Kx, -1, -2))
    return mu_x, post, quad, logdet
