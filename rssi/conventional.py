"""The conventional RSSI methods of thesis section 4.2.1, as references: multilateration and kNN.

- :class:`MultilaterationRegressor` inverts the log-distance path-loss model
  ``rssi = p0 - 10 n log10(d)`` into a distance per heard anchor and solves for the
  position by linear least squares over the anchors (Eq. 4.13): with ``s = x^2 + y^2`` every
  anchor gives ``-2 x_a x - 2 y_a y + s = r_a^2 - x_a^2 - y_a^2``, linear in ``(x, y, s)``,
  so three or more heard anchors fix the position. ``fit`` estimates ``p0`` and ``n`` from a
  survey with known positions (a line fit of RSSI against ``log10 d``), or keeps given ones.
- :func:`knn_fingerprinting` is scikit-learn's k-nearest-neighbour estimator on
  standardised fingerprints (a pipeline), the fingerprinting reference.
"""

from __future__ import annotations

import numbers

import numpy as np
from sklearn.base import BaseEstimator, RegressorMixin
from sklearn.neighbors import KNeighborsClassifier, KNeighborsRegressor
from sklearn.pipeline import Pipeline
from sklearn.preprocessing import StandardScaler
from sklearn.utils.validation import check_is_fitted, validate_data

from locmap.errors import ConfigError, InputError
from rssi.network import _check_float, _check_int

__all__ = ["MultilaterationRegressor", "knn_fingerprinting", "multilaterate"]


def multilaterate(ranges_m: np.ndarray, anchors_xy: np.ndarray, min_anchors: int = 3):
    """Least-squares positions from ranges to anchors (Eq. 4.13), vectorised over samples.

    Parameters
    ----------
    ranges_m : (N, A) float64
        Horizontal ranges; NaN where an anchor was not heard (left out of that sample).
    anchors_xy : (A, 2) float64
    min_anchors : int
        Samples with fewer usable ranges get NaN.

    Returns
    -------
    (N, 2) float64
        Positions; NaN rows where fewer than ``min_anchors`` ranges (or a degenerate, e.g.
        collinear, anchor set) leave the system without a unique solution.
    """
    r = np.asarray(ranges_m, dtype=np.float64)
    a = np.asarray(anchors_xy, dtype=np.float64)
    ok = np.isfinite(r)
    w = ok.astype(np.float64)
    # rows [-2 x_a, -2 y_a, 1] . (x, y, s) = r_a^2 - |a|^2
    A = np.column_stack([-2.0 * a, np.ones(len(a))])  # (A, 3)
    b = np.where(ok, r, 0.0) ** 2 - np.sum(a * a, axis=1)[None, :]  # (N, A)
    AtA = np.einsum("na,ai,aj->nij", w, A, A)
    Atb = np.einsum("na,ai,na->ni", w, A, b)
    out = np.full((r.shape[0], 2), np.nan)
    enough = ok.sum(axis=1) >= max(3, min_anchors)
    if np.any(enough):
        M = AtA[enough]
        cond = np.linalg.cond(M)
        good = np.isfinite(cond) & (cond < 1e12)
        sol = np.full((M.shape[0], 3), np.nan)
        if np.any(good):
            sol[good] = np.linalg.solve(M[good], Atb[enough][good][..., None])[..., 0]
        out[enough] = sol[:, :2]
    return out


class MultilaterationRegressor(RegressorMixin, BaseEstimator):
    """Position from RSSI by the inverted path-loss model and least squares (Eq. 4.13).

    Parameters
    ----------
    anchors : (A, 2) or (A, 3) array_like
        Anchor positions (metres); column ``a`` of ``X`` is anchor ``a``.
    p0_dbm, exponent : float
        Path-loss model ``p0 - 10 n log10(d / 1 m)``; the starting values when
        ``fit_path_loss`` is True.
    fit_path_loss : bool
        Estimate ``p0`` and ``n`` in ``fit`` from readings at known positions.
    receiver_height_m : float
        Height of the receiver; 3-D ranges become horizontal ones with the anchor heights.
    min_anchors : int
        Heard anchors needed for a position (at least 3).
    not_heard_dbm : float
        Readings at or below it (and NaN) count as not heard.

    Attributes
    ----------
    p0_dbm_, exponent_ : float
        The path-loss model used by ``predict``.
    n_features_in_ : int

    Notes
    -----
    ``predict`` returns the mean training position for samples that hear fewer than
    ``min_anchors`` anchors (``positions_ok(X)`` tells which ones are real fixes).
    """

    def __init__(
        self,
        anchors=None,
        p0_dbm: float = -40.0,
        exponent: float = 2.5,
        fit_path_loss: bool = True,
        receiver_height_m: float = 0.0,
        min_anchors: int = 3,
        not_heard_dbm: float = -np.inf,
    ):
        self.anchors = anchors
        self.p0_dbm = p0_dbm
        self.exponent = exponent
        self.fit_path_loss = fit_path_loss
        self.receiver_height_m = receiver_height_m
        self.min_anchors = min_anchors
        self.not_heard_dbm = not_heard_dbm

    def _anchors3(self) -> np.ndarray:
        if self.anchors is None:
            raise ConfigError("MultilaterationRegressor.anchors: anchor positions are required")
        a = np.asarray(self.anchors, dtype=np.float64)
        if a.ndim != 2 or a.shape[1] not in (2, 3) or len(a) < 3 or not np.all(np.isfinite(a)):
            raise ConfigError(
                f"MultilaterationRegressor.anchors: expected finite (A >= 3, 2 or 3), got {a.shape}"
            )
        if a.shape[1] == 2:
            a = np.column_stack([a, np.full(len(a), float(self.receiver_height_m))])
        return a

    def _heard(self, X: np.ndarray) -> np.ndarray:
        return np.isfinite(X) & (X > self.not_heard_dbm)

    def _validate_hyperparameters(self) -> None:
        """Check every parameter but the anchors; raise ConfigError naming the bad one."""
        _check_float(self, "p0_dbm")
        _check_float(self, "exponent", 0.0, strict=True)
        _check_float(self, "receiver_height_m")
        _check_int(self, "min_anchors", 3)
        if not isinstance(self.fit_path_loss, bool | np.bool_):
            raise ConfigError(
                f"MultilaterationRegressor.fit_path_loss: expected True or False, "
                f"got {self.fit_path_loss!r}"
            )
        v = self.not_heard_dbm
        if isinstance(v, bool) or not isinstance(v, numbers.Real) or np.isnan(v) or v == np.inf:
            raise ConfigError(
                f"MultilaterationRegressor.not_heard_dbm: expected a number (or -inf), got {v!r}"
            )

    def fit(self, X, y):
        """Estimate the path-loss model from readings ``X (N, A)`` at positions ``y (N, 2)``."""
        a = self._anchors3()
        self._validate_hyperparameters()
        X, y = validate_data(
            self, X, y, dtype=np.float64, multi_output=True, ensure_all_finite="allow-nan"
        )
        if X.shape[1] != len(a):
            raise ValueError(f"X has {X.shape[1]} columns but there are {len(a)} anchors")
        y = np.asarray(y, dtype=np.float64).reshape(len(y), -1)
        if y.shape[1] != 2:
            raise ValueError(f"y must hold (N, 2) positions, got {y.shape}")
        self.p0_dbm_, self.exponent_ = float(self.p0_dbm), float(self.exponent)
        if self.fit_path_loss:
            pos = np.column_stack([y, np.full(len(y), float(self.receiver_height_m))])
            d = np.linalg.norm(pos[:, None, :] - a[None], axis=2)
            heard = self._heard(X) & (d > 0.1)
            if heard.sum() >= 2 and np.ptp(np.log10(d[heard])) > 0:
                slope, icpt = np.polyfit(np.log10(d[heard]), X[heard], 1)
                if slope < 0:
                    self.p0_dbm_, self.exponent_ = float(icpt), float(-slope / 10.0)
        self.train_mean_xy_ = y.mean(axis=0)
        return self

    def ranges(self, X) -> np.ndarray:
        """Horizontal ranges ``(N, A)`` in metres from the inverted model (NaN = not heard)."""
        check_is_fitted(self, "p0_dbm_")
        X = validate_data(self, X, dtype=np.float64, reset=False, ensure_all_finite="allow-nan")
        a = self._anchors3()
        d = 10.0 ** ((self.p0_dbm_ - X) / (10.0 * self.exponent_))
        dz = a[:, 2] - float(self.receiver_height_m)
        r = np.sqrt(np.maximum(d**2 - dz[None, :] ** 2, 0.0))
        return np.where(self._heard(X), r, np.nan)

    def _solve(self, X) -> np.ndarray:
        return multilaterate(self.ranges(X), self._anchors3()[:, :2], int(self.min_anchors))

    def positions_ok(self, X) -> np.ndarray:
        """``(N,)`` bool: which samples heard enough anchors for a real fix."""
        return np.all(np.isfinite(self._solve(X)), axis=1)

    def predict(self, X) -> np.ndarray:
        """Positions ``(N, 2)``; the mean training position where no fix is possible."""
        p = self._solve(X)
        bad = ~np.all(np.isfinite(p), axis=1)
        p[bad] = self.train_mean_xy_
        return p

    def __sklearn_tags__(self):
        tags = super().__sklearn_tags__()
        tags.input_tags.allow_nan = True
        tags.target_tags.multi_output = True
        tags.target_tags.single_output = False
        return tags


#: What scikit-learn's kNN takes as ``weights`` (besides a callable of the distances).
KNN_WEIGHTS = ("uniform", "distance")


class _Fingerprinting(Pipeline):
    """Standardised readings, then kNN: a Pipeline that refuses more neighbours than data.

    scikit-learn accepts any ``n_neighbors`` in ``fit`` and fails only in ``predict``, with
    a message about ``n_samples_fit``; here ``fit`` says it in the user's terms.
    """

    def fit(self, X, y=None, **params):
        k = self.steps[-1][1].n_neighbors
        n = len(X)
        if k > n:
            raise InputError(
                f"kNN: n_neighbors={k} is more than the {n} training fingerprints; "
                f"use n_neighbors <= {n} or more data"
            )
        return super().fit(X, y, **params)


def knn_fingerprinting(n_neighbors: int = 5, *, classifier: bool = False, weights="uniform"):
    """k-nearest-neighbour fingerprinting: standardised RSSI, then scikit-learn's kNN.

    Parameters
    ----------
    n_neighbors : int
        Neighbours averaged (>= 1, and at most the number of training fingerprints:
        ``fit`` refuses more with an InputError).
    classifier : bool
        A classifier (rooms, cells) instead of a position regressor.
    weights : {"uniform", "distance"} or callable
        scikit-learn's neighbour weights.

    Raises
    ------
    ConfigError
        A parameter out of range, named, with what it may be.
    """
    if isinstance(n_neighbors, bool) or not isinstance(n_neighbors, numbers.Integral):
        raise ConfigError(f"kNN n_neighbors: expected an integer >= 1, got {n_neighbors!r}")
    if n_neighbors < 1:
        raise ConfigError(f"kNN n_neighbors: expected an integer >= 1, got {n_neighbors!r}")
    if not (callable(weights) or (isinstance(weights, str) and weights in KNN_WEIGHTS)):
        raise ConfigError(
            f"kNN weights: expected 'uniform', 'distance' or a callable, got {weights!r}"
        )
    if not isinstance(classifier, bool | np.bool_):
        raise ConfigError(f"kNN classifier: expected True or False, got {classifier!r}")
    cls = KNeighborsClassifier if classifier else KNeighborsRegressor
    knn = cls(n_neighbors=int(n_neighbors), weights=weights)
    return _Fingerprinting([("standardscaler", StandardScaler()), (cls.__name__.lower(), knn)])
