"""Data association for range-bearing SLAM, shared by EKF-SLAM, FastSLAM and iSAM2.

Each filter computes, for the observations of one step and the landmarks of its map, the
squared Mahalanobis distances ``d2[i, j]`` of innovation ``i <-> j`` under its innovation
covariance; these functions turn them into an assignment: a landmark index, :data:`NEW`
(start a new landmark) or :data:`DISCARD` (ambiguous: too far for a match, too close for a
new landmark). Two thresholds:

* ``gate``: a pairing is individually compatible when ``d2 <= gate`` (chi-square 95 % for
  2 dof = 5.99 by default);
* ``new_threshold``: an unmatched observation starts a landmark only when its ``d2`` to every
  landmark exceeds this (the chi-square 1 - 1e-6 quantile, 27.6, by default). It is set far
  out in the tail on purpose: a consistent filter sees thousands of observations per run, and
  at the 99.9 % quantile (13.8) one in a thousand re-observations of a known landmark would
  start a duplicate (measured on the PythonRobotics scenario: about one spurious landmark per
  run for four true ones).

:func:`nearest_neighbor` assigns greedily by increasing distance, one observation per
landmark. :func:`jcbb` is Joint Compatibility Branch and Bound (Neira and Tardos 2001): the
largest set of pairings whose stacked innovation passes a chi-square gate jointly, which
rejects pairings that are individually plausible but inconsistent with each other.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from scipy.stats import chi2

from locmap.errors import ConfigError
from locmap.geometry import wrap_angle
from slam.models import inverse_observation, observation_model

__all__ = [
    "ASSOCIATIONS",
    "DEFAULT_GATE",
    "DEFAULT_NEW_THRESHOLD",
    "DISCARD",
    "NEW",
    "check_association",
    "check_probability",
    "chi2_gate",
    "distinct_new",
    "gaussian_innovations",
    "gaussian_joint_nis",
    "jcbb",
    "mahalanobis_sq",
    "nearest_neighbor",
    "symmetric_from_lower",
    "unmatched_decision",
]

#: Assignment code: the observation starts a new landmark.
NEW = -1
#: Assignment code: the observation is dropped.
DISCARD = -2

#: Association modes every SLAM localizer accepts ("auto": known when ids are given, else nn).
ASSOCIATIONS = ("auto", "known", "nn", "jcbb")

#: chi-square 95 % quantile for 2 dof.
DEFAULT_GATE = float(chi2.ppf(0.95, 2))
#: chi-square 1 - 1e-6 quantile for 2 dof (27.6).
DEFAULT_NEW_THRESHOLD = float(chi2.ppf(1.0 - 1e-6, 2))


def chi2_gate(prob: float, dof: int = 2) -> float:
    """The ``prob`` quantile of chi-square with ``dof`` degrees of freedom."""
    if not 0 < prob < 1:
        raise ConfigError(f"gate probability must lie in (0, 1), got {prob!r}")
    return float(chi2.ppf(prob, dof))


def check_association(association: str, gate, new_threshold) -> tuple[str, float, float]:
    """Validate the association parameters every SLAM localizer takes.

    Returns
    -------
    association : str
    gate, new_threshold : float

    Raises
    ------
    ConfigError
        Unknown mode, non-positive gate, or a new-landmark threshold below the gate.
    """
    if association not in ASSOCIATIONS:
        raise ConfigError(
            f"association: expected one of {', '.join(ASSOCIATIONS)}, got {association!r}"
        )
    try:
        g = float(gate)
        t = float(new_threshold)
    except (TypeError, ValueError):
        raise ConfigError(
            f"gate and new_threshold must be numbers, got {gate!r}, {new_threshold!r}"
        ) from None
    if not (np.isfinite(g) and g > 0):
        raise ConfigError(f"gate: must be a finite number > 0, got {gate!r}")
    if not (np.isfinite(t) and t >= g):
        raise ConfigError(f"new_threshold: must be finite and >= gate ({g}), got {new_threshold!r}")
    return association, g, t


def check_probability(name: str, value) -> float:
    """``value`` as a float in (0, 1), or a ConfigError naming the parameter."""
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ConfigError(f"{name}: expected a number in (0, 1), got {value!r}") from None
    if not 0 < v < 1:
        raise ConfigError(f"{name}: must lie in (0, 1), got {value!r}")
    return v


def check_common_params(p: dict) -> None:
    """The parameters every SLAM filter here shares (bound by ``bind_params``).

    ``noise``, ``association``, ``gate``, ``new_threshold``, ``jcbb_prob`` and
    ``z_std_per_m``; a ConfigError names the bad one.
    """
    from locmap.localizers import check_noise, check_number

    check_noise(p["noise"])
    check_association(
        p["association"],
        check_number("gate", p["gate"]),
        check_number("new_threshold", p["new_threshold"]),
    )
    check_probability("jcbb_prob", check_number("jcbb_prob", p["jcbb_prob"]))
    check_number("z_std_per_m", p["z_std_per_m"], low=0.0)


def mahalanobis_sq(nu, S) -> np.ndarray:
    """Squared Mahalanobis distances ``nu^T S^-1 nu`` of 2-vectors, in closed form.

    Parameters
    ----------
    nu : (..., 2) array_like
        Innovations (bearing already wrapped).
    S : (..., 2, 2) array_like
        Innovation covariances, symmetric positive definite.

    Returns
    -------
    (...) ndarray
    """
    nu = np.asarray(nu, dtype=float)
    S = np.asarray(S, dtype=float)
    a, b, d = S[..., 0, 0], S[..., 0, 1], S[..., 1, 1]
    det = a * d - b * b
    x, y = nu[..., 0], nu[..., 1]
    return (d * x * x - 2.0 * b * x * y + a * y * y) / det


def unmatched_decision(d2: np.ndarray, new_threshold: float) -> np.ndarray:
    """:data:`NEW` or :data:`DISCARD` for observations with no pairing.

    Parameters
    ----------
    d2 : (..., m, K) ndarray
        Distances to every landmark (``inf`` where a landmark does not exist).

    Returns
    -------
    (..., m) int64
    """
    if d2.shape[-1] == 0:
        return np.full(d2.shape[:-1], NEW, dtype=np.int64)
    far = np.min(d2, axis=-1) > new_threshold
    return np.where(far, NEW, DISCARD).astype(np.int64)


def nearest_neighbor(d2, *, gate: float = DEFAULT_GATE, new_threshold=DEFAULT_NEW_THRESHOLD):
    """Greedy nearest-neighbour association under a Mahalanobis gate.

    Pairs are taken in order of increasing ``d2``; each landmark takes at most one observation
    of the step. Batched over leading dimensions (one association per particle).

    Parameters
    ----------
    d2 : (..., m, K) array_like
        Squared Mahalanobis distances; ``inf`` or NaN for pairs that cannot match.
    gate, new_threshold : float

    Returns
    -------
    (..., m) int64
        Landmark index, :data:`NEW` or :data:`DISCARD`.
    """
    d2 = np.array(d2, dtype=float)
    d2[np.isnan(d2)] = np.inf
    batch, (m, k) = d2.shape[:-2], d2.shape[-2:]
    out = unmatched_decision(d2, new_threshold)
    if m == 0 or k == 0:
        return out
    work = np.where(d2 <= gate, d2, np.inf).reshape(-1, m, k)
    flat_out = out.reshape(-1, m)
    rows = np.arange(work.shape[0])
    for _ in range(min(m, k)):
        flat = work.reshape(work.shape[0], -1)
        best = np.argmin(flat, axis=1)
        ok = np.isfinite(flat[rows, best])
        if not ok.any():
            break
        r = rows[ok]
        i, j = np.divmod(best[ok], k)
        flat_out[r, i] = j
        work[r, i, :] = np.inf
        work[r, :, j] = np.inf
    return flat_out.reshape(*batch, m)


def jcbb(
    d2,
    joint_nis: Callable[[np.ndarray, np.ndarray], float],
    *,
    gate: float = DEFAULT_GATE,
    new_threshold: float = DEFAULT_NEW_THRESHOLD,
    prob: float = 0.95,
    dof: int = 2,
    max_nodes: int = 20000,
) -> np.ndarray:
    """Joint Compatibility Branch and Bound (Neira and Tardos 2001).

    Finds the hypothesis with the most pairings whose joint NIS lies below the chi-square
    ``prob`` quantile for ``dof * n_pairings`` degrees of freedom (ties: the lower joint NIS).
    Only individually compatible pairs (``d2 <= gate``) are candidates.

    Parameters
    ----------
    d2 : (m, K) array_like
        Individual squared Mahalanobis distances.
    joint_nis : callable
        ``joint_nis(obs_idx (n,), lm_idx (n,)) -> float``: the NIS of the stacked innovation
        of these pairings under their joint innovation covariance (with the cross terms the
        shared pose brings).
    gate, new_threshold : float
    prob : float
        Confidence of the joint gate.
    dof : int
        Dimension of one observation.
    max_nodes : int
        Search budget: past it, the best hypothesis found so far is returned (the search is
        exponential in the worst case).

    Returns
    -------
    (m,) int64
        Landmark index, :data:`NEW` or :data:`DISCARD`.
    """
    d2 = np.array(d2, dtype=float)
    d2[np.isnan(d2)] = np.inf
    m, k = d2.shape
    out = unmatched_decision(d2, new_threshold)
    if m == 0 or k == 0:
        return out
    limits = chi2.ppf(prob, dof * np.arange(1, m + 1))
    cands = [
        [int(j) for j in np.argsort(d2[i]) if d2[i, j] <= gate] for i in range(m)
    ]  # nearest first, so good hypotheses are found early and prune the rest
    best: dict = {"pairs": [], "nis": np.inf}
    nodes = 0

    def recurse(i: int, pairs: list[tuple[int, int]], nis: float, used: set[int]) -> None:
        nonlocal nodes
        nodes += 1
        if i == m:
            n = len(pairs)
            if n > len(best["pairs"]) or (n == len(best["pairs"]) and n and nis < best["nis"]):
                best["pairs"], best["nis"] = list(pairs), nis
            return
        if nodes > max_nodes:
            return
        for j in cands[i]:
            if j in used:
                continue
            trial = [*pairs, (i, j)]
            obs, lms = np.array(trial).T
            value = float(joint_nis(obs, lms))
            if value <= limits[len(trial) - 1]:
                used.add(j)
                recurse(i + 1, trial, value, used)
                used.discard(j)
        # the null branch (observation i unpaired) can only win if it can still beat the best
        if len(pairs) + (m - i - 1) > len(best["pairs"]):
            recurse(i + 1, pairs, nis, used)

    recurse(0, [], 0.0, set())
    for i, j in best["pairs"]:
        out[i] = j
    return out


# ---------------------------------------------------------------------------------------
# Gaussian states (EKF-SLAM, iSAM2's marginals): state [x, y, yaw, l1x, l1y, ...]


def symmetric_from_lower(B) -> np.ndarray:
    """The symmetric matrix whose lower triangle (diagonal included) the square ``B`` holds."""
    return np.tril(B) + np.tril(B, -1).T


def gaussian_innovations(mean, cov, z, R):
    """Innovations and their covariances for every observation-landmark pair of a Gaussian state.

    Parameters
    ----------
    mean : (3 + 2K,) array_like
        Pose then landmarks.
    cov : (3 + 2K, 3 + 2K) array_like
        Joint covariance, symmetric; only its lower triangle is read (so a filter that
        stores just that triangle passes its storage), and of it only the pose block, the
        pose-landmark blocks and the landmarks' own 2x2 blocks: O(K).
    z : (m, 2) array_like
        Observations ``range, bearing``.
    R : (2, 2) array_like
        Measurement covariance.

    Returns
    -------
    nu : (m, K, 2) ndarray
        ``z_i - h(x, l_j)``, bearing wrapped.
    S : (K, 2, 2) ndarray
        ``H_j P H_j^T + R`` with the pose-landmark cross terms.
    d2 : (m, K) ndarray
        Squared Mahalanobis distances.
    """
    x = np.asarray(mean, dtype=float)
    P = np.asarray(cov)
    z = np.asarray(z, dtype=float).reshape(-1, 2)
    k = (x.size - 3) // 2
    lms = x[3:].reshape(k, 2)
    zhat, Hx, Hl = observation_model(x[:3], lms)
    a = 3 + 2 * np.arange(k)
    Prl = P[3:, :3].T.reshape(3, k, 2).transpose(1, 0, 2)  # (K, 3, 2)
    Pll = np.empty((k, 2, 2))
    Pll[:, 0, 0] = P[a, a]
    Pll[:, 0, 1] = P[a + 1, a]
    Pll[:, 1, 0] = P[a + 1, a]
    Pll[:, 1, 1] = P[a + 1, a + 1]
    cross = Hx @ Prl @ np.swapaxes(Hl, -1, -2)
    Prr = symmetric_from_lower(P[:3, :3])
    S = (
        Hx @ Prr @ np.swapaxes(Hx, -1, -2)
        + cross
        + np.swapaxes(cross, -1, -2)
        + Hl @ Pll @ np.swapaxes(Hl, -1, -2)
        + R
    )
    S = 0.5 * (S + np.swapaxes(S, -1, -2))
    nu = z[:, None, :] - zhat[None, :, :]
    nu[..., 1] = wrap_angle(nu[..., 1])
    return nu, S, mahalanobis_sq(nu, S[None])


def gaussian_joint_nis(mean, cov, R, nu, *, model=None, pose_dim: int = 3, lm_dim: int = 2):
    """The ``joint_nis`` callback of :func:`jcbb` for a Gaussian state.

    Parameters
    ----------
    mean, cov, R
        As for :func:`gaussian_innovations` (only the lower triangle of ``cov`` is read).
    nu : (m, K, d) ndarray
        Its innovations (``d = lm_dim``: one measurement component per landmark coordinate).
    model : callable, optional
        ``model(pose, landmarks) -> (z, H_pose, H_lm)``; :func:`slam.models.observation_model`
        by default (the 3-D filters pass :func:`slam.models3d.observation_model3`).
    pose_dim, lm_dim : int
        The pose block at the front of the state and the size of each landmark after it.
    """
    model = observation_model if model is None else model
    x = np.asarray(mean, dtype=float)
    P = np.asarray(cov)
    R = np.asarray(R, dtype=float)
    p, d = pose_dim, lm_dim

    def joint_nis(obs: np.ndarray, lms: np.ndarray) -> float:
        cols = list(range(p))
        where = {}
        for j in np.unique(lms).tolist():
            where[j] = len(cols)
            cols += [p + d * j + k for k in range(d)]
        cols = np.array(cols)
        n = obs.size
        H = np.zeros((d * n, cols.size))
        v = np.empty(d * n)
        _, Hx, Hl = model(x[:p], x[p:].reshape(-1, d)[lms])
        for r, (i, j) in enumerate(zip(obs.tolist(), lms.tolist())):
            H[d * r : d * r + d, :p] = Hx[r]
            H[d * r : d * r + d, where[j] : where[j] + d] = Hl[r]
            v[d * r : d * r + d] = nu[i, j]
        B = symmetric_from_lower(P[np.ix_(cols, cols)])  # cols ascend: its lower triangle is P's
        S = H @ B @ H.T + np.kron(np.eye(n), R)
        return float(v @ np.linalg.solve(S, v))

    return joint_nis


def distinct_new(pose, z, R, threshold: float) -> np.ndarray:
    """Indices of the new-landmark observations ``z (q, 2)`` of one step that are distinct.

    Two observations of one step that start a landmark at (statistically) the same place are
    one landmark seen twice: the later is dropped. The test is the Mahalanobis distance of the
    two initial positions under their measurement-noise covariances.

    Returns
    -------
    (q',) int64
        Rows of ``z`` to keep, in order.
    """
    z = np.asarray(z, dtype=float).reshape(-1, 2)
    lm, _, Gz = inverse_observation(pose, z)
    C = Gz @ R @ np.swapaxes(Gz, -1, -2)
    keep: list[int] = []
    for b in range(z.shape[0]):
        if not any(mahalanobis_sq(lm[b] - lm[a], C[a] + C[b]) <= threshold for a in keep):
            keep.append(b)
    return np.array(keep, dtype=np.int64)
