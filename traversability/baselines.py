"""Rule-based and shallow baselines on strips (thesis chapter 6), as scikit-learn estimators.

Three families, each with a classifier (traversable or not) and a regressor (time in s):

``max-height`` / ``mean-height``
    The maximum (mean) known height over the rover's swept area, relative to the start cell;
    classified by a threshold found on the data, the time by ``a * feature + b``.
``upd``
    UPD-like: the strip's overall roll, pitch and PCA roughness (one plane by principal
    component analysis over the whole strip) into a multilayer perceptron with two hidden
    layers of 1000 units (:class:`sklearn.neural_network.MLPClassifier` / ``MLPRegressor``).
``roughness``
    The roughness indicator after Krüsi et al. (2017) with the thesis' Table 6.1 parameters
    (:class:`RoughnessParams`): the worst local roughness over a grid of sample points,
    classified by a threshold, the time by ``a * y + b`` fitted in closed form.

:func:`run_baselines` fits each twice, as the thesis did: ``ordinary`` (fit on the training
set, scored on the test set) and ``optimal`` (fit on the test set itself: the best a method
with that feature and model could do on it, an upper bound).

Every estimator accepts either strips ``X (N, 170, 80)`` in metres (NaN = unknown) or the
precomputed features ``(N, k)`` of :func:`baseline_features` (``k`` = 1, or 3 for ``upd``),
so that several fits share one feature pass.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np
from sklearn.base import BaseEstimator, ClassifierMixin, RegressorMixin

from locmap.errors import ConfigError, InputError
from traversability.dataset import (
    BACK_MARGIN_M,
    DRIVE_DISTANCE_M,
    RESOLUTION,
    ROVER_LENGTH_M,
    ROVER_WIDTH_M,
    STRIP_SHAPE,
    StripDataset,
    start_heights,
)

__all__ = [
    "BASELINES",
    "LinearCalibration",
    "RoughnessParams",
    "ThresholdClassifier",
    "UPDClassifier",
    "UPDRegressor",
    "baseline_features",
    "fit_linear_calibration",
    "height_feature",
    "local_terrain",
    "make_baseline",
    "roughness_indicator",
    "run_baselines",
    "upd_features",
]

#: Baseline names of :func:`make_baseline` and :func:`run_baselines`.
BASELINES = ("max-height", "mean-height", "upd", "roughness")

_ROWS, _COLS = STRIP_SHAPE
# the area the rover's body sweeps: its back edge at the start to its front edge at the end
_PATH_ROWS = slice(
    round(BACK_MARGIN_M / RESOLUTION),
    round((BACK_MARGIN_M + ROVER_LENGTH_M + DRIVE_DISTANCE_M) / RESOLUTION),
)
_half_w = ROVER_WIDTH_M / 2 / RESOLUTION
_PATH_COLS = slice(int(np.floor(_COLS / 2 - _half_w)), int(np.ceil(_COLS / 2 + _half_w)))


# ----------------------------------------------------------------------------------------
# Features
# ----------------------------------------------------------------------------------------


def _check_strips(X) -> np.ndarray:
    X = np.asarray(X, np.float32)
    if X.ndim != 3 or X.shape[1:] != STRIP_SHAPE:
        raise InputError(f"X: expected strips (N, 170, 80), got shape {X.shape}")
    return X


def height_feature(strips, statistic: str = "max") -> np.ndarray:
    """Maximum or mean known height over the rover's swept area, relative to the start cell.

    Parameters
    ----------
    strips : (N, 170, 80) float, metres, NaN = unknown
    statistic : {"max", "mean"}

    Returns
    -------
    (N,) float64; 0 for a strip whose swept area is entirely unknown.
    """
    X = _check_strips(strips)
    rel = X[:, _PATH_ROWS, _PATH_COLS] - start_heights(X)[:, None, None]
    rel = rel.reshape(len(X), -1)
    known = np.isfinite(rel)
    if statistic == "max":
        out = np.where(known, rel, -np.inf).max(1)
    elif statistic == "mean":
        out = np.where(known, rel, 0).sum(1) / np.maximum(known.sum(1), 1)
    else:
        raise ConfigError(f"statistic: expected 'max' or 'mean', got {statistic!r}")
    return np.where(known.any(1), out, 0.0).astype(np.float64)


def _masked_plane(z: np.ndarray, ox: np.ndarray, oy: np.ndarray):
    """Total-least-squares (PCA) planes through point sets with fixed x, y and unknown z.

    The point sets share their horizontal offsets, so the covariance is assembled from
    moments that are matrix-vector products (BLAS) instead of a per-point outer product.

    Parameters
    ----------
    z : (..., P) float, NaN = unknown (the point is left out)
    ox, oy : (P,) float
        Horizontal coordinates of the points.

    Returns
    -------
    centroid : (..., 3)
    normal : (..., 3), unit, z >= 0
    eigvals : (..., 3) ascending (variances along the principal axes)
    count : (...,) number of known points
    """
    w = np.isfinite(z).astype(np.float64)
    zw = np.where(w > 0, z, 0.0).astype(np.float64)
    s0 = w.sum(-1)
    inv = 1.0 / np.maximum(s0, 1)
    mx, my, mz = (w @ ox) * inv, (w @ oy) * inv, zw.sum(-1) * inv
    cxx = (w @ (ox * ox)) * inv - mx * mx
    cxy = (w @ (ox * oy)) * inv - mx * my
    cyy = (w @ (oy * oy)) * inv - my * my
    cxz = (zw @ ox) * inv - mx * mz
    cyz = (zw @ oy) * inv - my * mz
    czz = (zw * zw).sum(-1) * inv - mz * mz
    cov = np.stack(
        [
            np.stack([cxx, cxy, cxz], -1),
            np.stack([cxy, cyy, cyz], -1),
            np.stack([cxz, cyz, czz], -1),
        ],
        -2,
    )
    vals, vecs = np.linalg.eigh(cov)
    n = vecs[..., :, 0]
    n = np.where(n[..., 2:3] < 0, -n, n)
    return np.stack([mx, my, mz], -1), n, vals, s0


def _roll_pitch(normal: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Roll and pitch (rad) of planes with these normals, in the strip frame.

    For the plane ``z = a x + b y`` (x across to the right, y forward) roll = atan(a) and
    pitch = atan(b): positive pitch climbs, positive roll rises to the right.
    """
    nz = np.maximum(normal[..., 2], 1e-12)
    return np.arctan(-normal[..., 0] / nz), np.arctan(-normal[..., 1] / nz)


def upd_features(strips, *, step: int = 2) -> np.ndarray:
    """Overall roll, pitch (degrees) and PCA roughness (m) of each strip.

    One plane per strip by PCA over its known cells (every ``step``-th row and column);
    the PCA roughness is the RMS distance of those cells to the plane (the square root of
    the smallest covariance eigenvalue).

    Returns
    -------
    (N, 3) float64: roll_deg, pitch_deg, roughness_m; NaN-free (unknown strips give 0).
    """
    X = _check_strips(strips)
    X = (X - start_heights(X)[:, None, None])[:, ::step, ::step]
    r, c = np.mgrid[0 : X.shape[1], 0 : X.shape[2]]
    y = ((r * step + 0.5) * RESOLUTION).ravel()
    x = ((c * step + 0.5) * RESOLUTION).ravel()
    out = np.zeros((len(X), 3))
    for lo in range(0, len(X), 512):
        z = X[lo : lo + 512].reshape(-1, x.size).astype(np.float64)
        _, n, vals, cnt = _masked_plane(z, x, y)
        roll, pitch = _roll_pitch(n)
        feats = np.stack(
            [np.degrees(roll), np.degrees(pitch), np.sqrt(np.maximum(vals[:, 0], 0))], 1
        )
        out[lo : lo + 512] = np.where((cnt >= 3)[:, None], feats, 0.0)
    return out


@dataclass(frozen=True)
class RoughnessParams:
    """Roughness indicator after Krüsi et al. (2017), thesis Table 6.1 (metres, degrees).

    At every ``sample_step``-th row and column (0.5 m), skipping ``border_m`` at the borders,
    a plane is fitted by PCA to the known cells within ``r_plane_m`` (every
    ``plane_step``-th cell); the local roughness is the largest distance to that plane of the
    cells within ``r_res_m`` of the sample point, plus ``f_eta`` times the plane's surface
    variation eta = lambda_min / (lambda_1 + lambda_2 + lambda_3). A sample whose plane rolls or
    pitches beyond ``max_roll_pitch_deg``, or whose roughness exceeds ``roughness_max_m``,
    counts as ``roughness_max_m`` (unsafe). The strip's indicator is the worst sample.

    The residual "sphere" of radius ``r_res_m`` is taken as a vertical cylinder (a disk of
    cells): a 2.5-D map has one height per cell, and measuring in 3-D would drop the tops of
    obstacles taller than ``r_res_m``, the very points roughness must catch.
    """

    sample_step: int = 10
    border_m: float = 1.0
    r_plane_m: float = 1.0
    plane_step: int = 2
    r_res_m: float = 0.3
    f_eta: float = 0.0
    max_roll_pitch_deg: float = 90.0
    roughness_max_m: float = 1.0

    def validate(self) -> None:
        if not (isinstance(self.sample_step, int) and self.sample_step >= 1):
            raise ConfigError(f"sample_step: must be an integer >= 1, got {self.sample_step!r}")
        if not (isinstance(self.plane_step, int) and self.plane_step >= 1):
            raise ConfigError(f"plane_step: must be an integer >= 1, got {self.plane_step!r}")
        for k in ("border_m", "r_plane_m", "r_res_m", "roughness_max_m", "max_roll_pitch_deg"):
            v = getattr(self, k)
            if not (np.isfinite(v) and v > 0) and not (k == "border_m" and v == 0):
                raise ConfigError(f"{k}: must be > 0, got {v!r}")
        if not (np.isfinite(self.f_eta) and self.f_eta >= 0):
            raise ConfigError(f"f_eta: must be >= 0, got {self.f_eta!r}")


def _disk(radius_cells: float, step: int) -> np.ndarray:
    r = int(np.floor(radius_cells))
    r -= r % step
    d = np.arange(-r, r + 1, step)
    dr, dc = np.meshgrid(d, d, indexing="ij")
    keep = dr**2 + dc**2 <= radius_cells**2 + 1e-9
    return np.stack([dr[keep], dc[keep]], 1)


def local_terrain(strips, params: RoughnessParams | None = None) -> dict[str, np.ndarray]:
    """Local planes and roughness at the sample points of the roughness indicator.

    Parameters
    ----------
    strips : (N, 170, 80) float, metres, NaN = unknown
    params : RoughnessParams, optional

    Returns
    -------
    dict with
        ``rows`` (R,), ``cols`` (C,) the sample cells;
        ``roll_deg``, ``pitch_deg``, ``roughness_m`` (N, R, C): NaN where fewer than 3 plane
        cells or no residual cell is known;
        ``cost_m`` (N, R, C): the roughness with the unsafe rule applied (NaN as above).
    """
    p = params or RoughnessParams()
    p.validate()
    X = _check_strips(strips)
    border = round(p.border_m / RESOLUTION)
    rows = np.arange(border, _ROWS - border + 1, p.sample_step)
    cols = np.arange(border, _COLS - border + 1, p.sample_step)
    rows = rows[rows < _ROWS]
    cols = cols[cols < _COLS]
    plane_off = _disk(p.r_plane_m / RESOLUTION, p.plane_step)
    res_off = _disk(p.r_res_m / RESOLUTION, 1)
    pad = int(max(np.abs(plane_off).max(), np.abs(res_off).max()))
    sr, sc = np.meshgrid(rows, cols, indexing="ij")
    sr, sc = sr.ravel(), sc.ravel()
    # heights relative to the start keep the moments' cancellation harmless at any altitude
    X = X - start_heights(X)[:, None, None]

    def gather(Z, off):
        ri = sr[:, None] + off[None, :, 0] + pad
        ci = sc[:, None] + off[None, :, 1] + pad
        return Z[:, ri, ci].astype(np.float64)  # (n, S, P)

    # offsets from the sample point: x across (columns), y forward (rows)
    px, py = plane_off[:, 1] * RESOLUTION, plane_off[:, 0] * RESOLUTION
    rx, ry = res_off[:, 1] * RESOLUTION, res_off[:, 0] * RESOLUTION
    shape = (len(X), len(rows), len(cols))
    out = {k: np.full(shape, np.nan) for k in ("roll_deg", "pitch_deg", "roughness_m", "cost_m")}
    for lo in range(0, len(X), 256):
        Z = np.pad(X[lo : lo + 256], ((0, 0), (pad, pad), (pad, pad)), constant_values=np.nan)
        m = len(Z)
        c, n, vals, cnt = _masked_plane(gather(Z, plane_off), px, py)
        roll, pitch = _roll_pitch(n)
        zr = gather(Z, res_off)
        dist = np.abs(
            (rx - c[..., 0:1]) * n[..., 0:1]
            + (ry - c[..., 1:2]) * n[..., 1:2]
            + (zr - c[..., 2:3]) * n[..., 2:3]
        )
        known_r = np.isfinite(zr)
        with np.errstate(invalid="ignore"):
            res = np.where(known_r.any(-1), np.where(known_r, dist, -np.inf).max(-1), np.nan)
            eta = vals[..., 0] / np.maximum(vals.sum(-1), 1e-300)
        rough = res + p.f_eta * eta
        valid = (cnt >= 3) & np.isfinite(rough)
        rough = np.where(valid, rough, np.nan)
        roll_d = np.where(valid, np.degrees(roll), np.nan)
        pitch_d = np.where(valid, np.degrees(pitch), np.nan)
        with np.errstate(invalid="ignore"):
            unsafe = (
                (np.abs(roll_d) > p.max_roll_pitch_deg)
                | (np.abs(pitch_d) > p.max_roll_pitch_deg)
                | (rough > p.roughness_max_m)
            )
        cost = np.where(unsafe, p.roughness_max_m, rough)
        sl = slice(lo, lo + m)
        out["roll_deg"][sl] = roll_d.reshape(m, *shape[1:])
        out["pitch_deg"][sl] = pitch_d.reshape(m, *shape[1:])
        out["roughness_m"][sl] = rough.reshape(m, *shape[1:])
        out["cost_m"][sl] = cost.reshape(m, *shape[1:])
    out["rows"], out["cols"] = rows, cols
    return out


def roughness_indicator(strips, params: RoughnessParams | None = None) -> np.ndarray:
    """The strip's roughness indicator: its worst sample's cost (:func:`local_terrain`).

    Returns
    -------
    (N,) float64; ``roughness_max_m`` for a strip with no valid sample (nothing known).
    """
    p = params or RoughnessParams()
    cost = local_terrain(strips, p)["cost_m"].reshape(len(strips), -1)
    known = np.isfinite(cost)
    worst = np.where(known, cost, -np.inf).max(1)
    return np.where(known.any(1), worst, p.roughness_max_m)


def baseline_features(strips, method: str, *, params: RoughnessParams | None = None) -> np.ndarray:
    """The feature matrix (N, k) a baseline ``method`` works on (see :data:`BASELINES`)."""
    if method == "max-height":
        return height_feature(strips, "max")[:, None]
    if method == "mean-height":
        return height_feature(strips, "mean")[:, None]
    if method == "upd":
        return upd_features(strips)
    if method == "roughness":
        return roughness_indicator(strips, params)[:, None]
    raise ConfigError(f"unknown baseline {method!r}; available: {', '.join(BASELINES)}")


def _features(X, method: str, params=None, k: int = 1) -> np.ndarray:
    X = np.asarray(X)
    if X.ndim == 3:
        return baseline_features(X, method, params=params)
    if X.ndim == 1 and k == 1:
        X = X[:, None]
    if X.ndim != 2 or X.shape[1] != k:
        raise InputError(f"X: expected strips (N, 170, 80) or features (N, {k}), got {X.shape}")
    return X.astype(np.float64)


# ----------------------------------------------------------------------------------------
# Estimators
# ----------------------------------------------------------------------------------------


def _best_threshold(f: np.ndarray, y: np.ndarray) -> tuple[float, int, float]:
    """Threshold and direction maximising the accuracy of ``traversable = s * f <= s * thr``.

    Every cut between two distinct sorted feature values (and below/above all) is scored in
    one pass with cumulative sums.

    Returns
    -------
    threshold, sign (+1: low feature = traversable; -1: high feature = traversable), accuracy
    """
    best = (np.inf, 1, -1.0)
    n = len(f)
    for sign in (1, -1):
        g = sign * f
        order = np.argsort(g, kind="stable")
        gs, ys = g[order], y[order]
        pos_below = np.concatenate([[0], np.cumsum(ys)])  # positives among the first i
        neg_above = (~ys).sum() - np.concatenate([[0], np.cumsum(~ys)])
        acc = (pos_below + neg_above) / n  # cut after the first i samples, i = 0..n
        cut_ok = np.concatenate([[True], gs[1:] > gs[:-1], [True]])
        acc = np.where(cut_ok, acc, -1)
        i = int(np.argmax(acc))
        if acc[i] > best[2]:
            if i == 0:
                thr = gs[0] - 1.0
            elif i == n:
                thr = gs[-1] + 1.0
            else:
                thr = 0.5 * (gs[i - 1] + gs[i])
            best = (float(sign * thr), sign, float(acc[i]))
    return best


class ThresholdClassifier(ClassifierMixin, BaseEstimator):
    """Traversable iff a scalar strip feature lies on the right side of a learned threshold.

    Parameters
    ----------
    feature : {"max-height", "mean-height", "roughness"}
    roughness_params : RoughnessParams, optional

    Attributes
    ----------
    threshold_ : float
    sign_ : int
        +1: traversable when the feature is <= threshold_; -1: when it is >= threshold_.
    train_accuracy_ : float
    classes_ : array([False, True])
    """

    def __init__(self, feature: str = "max-height", roughness_params=None) -> None:
        self.feature = feature
        self.roughness_params = roughness_params

    def fit(self, X, y):
        if self.feature not in ("max-height", "mean-height", "roughness"):
            raise ConfigError(f"feature: expected a scalar baseline feature, got {self.feature!r}")
        f = _features(X, self.feature, self.roughness_params)[:, 0]
        y = np.asarray(y, bool)
        if y.shape != f.shape:
            raise InputError(f"y: expected shape {f.shape}, got {y.shape}")
        self.threshold_, self.sign_, self.train_accuracy_ = _best_threshold(f, y)
        self.classes_ = np.array([False, True])
        return self

    def decision_function(self, X) -> np.ndarray:
        """(N,) score, higher = more traversable; > 0 means traversable."""
        f = _features(X, self.feature, self.roughness_params)[:, 0]
        return self.sign_ * (self.threshold_ - f)

    def predict(self, X) -> np.ndarray:
        return self.decision_function(X) >= 0


def fit_linear_calibration(y, t) -> tuple[float, float]:
    """Closed-form least squares ``t ~ a * y + b``.

    ``a = cov(y, t) / var(y)``, ``b = mean(t) - a mean(y)``; ``a = 0`` when ``y`` is constant.

    Parameters
    ----------
    y : (N,) feature
    t : (N,) target

    Returns
    -------
    a, b : float
    """
    y = np.asarray(y, np.float64).ravel()
    t = np.asarray(t, np.float64).ravel()
    if y.shape != t.shape or len(y) == 0:
        raise InputError(f"y, t: need equal, non-empty shapes, got {y.shape} and {t.shape}")
    ym, tm = y.mean(), t.mean()
    var = np.mean((y - ym) ** 2)
    a = float(np.mean((y - ym) * (t - tm)) / var) if var > 0 else 0.0
    return a, float(tm - a * ym)


class LinearCalibration(RegressorMixin, BaseEstimator):
    """Time as an affine function of a scalar strip feature, ``t = a * y + b`` (closed form).

    Parameters
    ----------
    feature : {"max-height", "mean-height", "roughness"}
    roughness_params : RoughnessParams, optional

    Attributes
    ----------
    a_, b_ : float
    """

    def __init__(self, feature: str = "roughness", roughness_params=None) -> None:
        self.feature = feature
        self.roughness_params = roughness_params

    def fit(self, X, t):
        if self.feature not in ("max-height", "mean-height", "roughness"):
            raise ConfigError(f"feature: expected a scalar baseline feature, got {self.feature!r}")
        f = _features(X, self.feature, self.roughness_params)[:, 0]
        self.a_, self.b_ = fit_linear_calibration(f, t)
        return self

    def predict(self, X) -> np.ndarray:
        f = _features(X, self.feature, self.roughness_params)[:, 0]
        return self.a_ * f + self.b_


def _mlp_kwargs(est) -> dict:
    return {
        "hidden_layer_sizes": tuple(est.hidden_layer_sizes),
        "alpha": est.alpha,
        "max_iter": est.max_iter,
        "early_stopping": est.early_stopping,
        "random_state": est.random_state,
    }


class UPDClassifier(ClassifierMixin, BaseEstimator):
    """UPD-like classifier: overall roll, pitch and PCA roughness into an MLP (1000, 1000).

    Parameters
    ----------
    hidden_layer_sizes : tuple of int
    alpha : float
        L2 penalty.
    max_iter : int
    early_stopping : bool
    random_state : int or None

    Attributes
    ----------
    model_ : sklearn Pipeline (StandardScaler, MLPClassifier)
    classes_ : array([False, True])
    """

    def __init__(
        self,
        hidden_layer_sizes=(1000, 1000),
        alpha: float = 1e-4,
        max_iter: int = 200,
        early_stopping: bool = True,
        random_state: int | None = 0,
    ) -> None:
        self.hidden_layer_sizes = hidden_layer_sizes
        self.alpha = alpha
        self.max_iter = max_iter
        self.early_stopping = early_stopping
        self.random_state = random_state

    def fit(self, X, y):
        import warnings

        from sklearn.exceptions import ConvergenceWarning
        from sklearn.neural_network import MLPClassifier
        from sklearn.pipeline import make_pipeline
        from sklearn.preprocessing import StandardScaler

        f = _features(X, "upd", k=3)
        y = np.asarray(y, bool)
        self.model_ = make_pipeline(StandardScaler(), MLPClassifier(**_mlp_kwargs(self)))
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", ConvergenceWarning)
            self.model_.fit(f, y)
        self.classes_ = self.model_.classes_
        return self

    def predict_proba(self, X) -> np.ndarray:
        return self.model_.predict_proba(_features(X, "upd", k=3))

    def decision_function(self, X) -> np.ndarray:
        """(N,) probability of the traversable class minus 0.5."""
        proba = self.predict_proba(X)
        pos = list(self.classes_).index(True) if True in self.classes_ else None
        return (proba[:, pos] if pos is not None else np.zeros(len(proba))) - 0.5

    def predict(self, X) -> np.ndarray:
        return self.model_.predict(_features(X, "upd", k=3))


class UPDRegressor(RegressorMixin, BaseEstimator):
    """UPD-like time regressor: roll, pitch and PCA roughness into an MLP (1000, 1000).

    The target is standardised for the fit and mapped back (seconds out).
    Parameters as :class:`UPDClassifier`.
    """

    def __init__(
        self,
        hidden_layer_sizes=(1000, 1000),
        alpha: float = 1e-4,
        max_iter: int = 200,
        early_stopping: bool = True,
        random_state: int | None = 0,
    ) -> None:
        self.hidden_layer_sizes = hidden_layer_sizes
        self.alpha = alpha
        self.max_iter = max_iter
        self.early_stopping = early_stopping
        self.random_state = random_state

    def fit(self, X, t):
        import warnings

        from sklearn.compose import TransformedTargetRegressor
        from sklearn.exceptions import ConvergenceWarning
        from sklearn.neural_network import MLPRegressor
        from sklearn.pipeline import make_pipeline
        from sklearn.preprocessing import StandardScaler

        f = _features(X, "upd", k=3)
        self.model_ = TransformedTargetRegressor(
            regressor=make_pipeline(StandardScaler(), MLPRegressor(**_mlp_kwargs(self))),
            transformer=StandardScaler(),
        )
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", ConvergenceWarning)
            self.model_.fit(f, np.asarray(t, np.float64))
        return self

    def predict(self, X) -> np.ndarray:
        return self.model_.predict(_features(X, "upd", k=3))


def make_baseline(method: str, task: str, *, random_state: int | None = 0, **kw):
    """A fresh estimator for baseline ``method`` and ``task`` ("classification"/"regression")."""
    from traversability.dataset import _check_task

    task = _check_task(task)
    if method not in BASELINES:
        raise ConfigError(f"unknown baseline {method!r}; available: {', '.join(BASELINES)}")
    if method == "upd":
        cls = UPDClassifier if task == "classification" else UPDRegressor
        return cls(random_state=random_state, **kw)
    cls = ThresholdClassifier if task == "classification" else LinearCalibration
    return cls(feature=method, **kw)


def run_baselines(
    train: StripDataset,
    test: StripDataset,
    *,
    methods=BASELINES,
    tasks=("classification", "regression"),
    random_state: int | None = 0,
    roughness_params: RoughnessParams | None = None,
    upd_max_iter: int = 200,
    progress: bool | None = None,
) -> list[dict]:
    """Fit every baseline the thesis' two ways and score it on ``test``.

    ``ordinary``: fit on ``train``, predict ``test``. ``optimal``: fit on ``test`` itself and
    predict it (the method's upper bound). Regression uses the successful trials only.

    Returns
    -------
    list of dict
        One row per (method, fit, task) with the metrics of
        :func:`traversability.report.classification_metrics` or ``regression_metrics``, the
        fit time ``fit_s`` and the prediction rate ``strips_per_s`` (features included).
    """
    import time

    from tqdm.auto import tqdm

    from traversability.report import classification_metrics, regression_metrics

    rows = []
    show = _want_progress(progress)
    bar = tqdm(total=len(methods), desc="baselines", disable=not show)
    for method in methods:
        t0 = time.perf_counter()
        f_test = baseline_features(test.strips, method, params=roughness_params)
        feat_s = (time.perf_counter() - t0) / max(len(test), 1)
        f_train = baseline_features(train.strips, method, params=roughness_params)
        kw = {"roughness_params": roughness_params} if method != "upd" else {}
        if method == "upd":
            kw["max_iter"] = upd_max_iter
        for task in tasks:
            for fit in ("ordinary", "optimal"):
                est = make_baseline(method, task, random_state=random_state, **kw)
                src_f, src = (f_train, train) if fit == "ordinary" else (f_test, test)
                t1 = time.perf_counter()
                if task == "classification":
                    est.fit(src_f, src.success)
                    fit_s = time.perf_counter() - t1
                    t2 = time.perf_counter()
                    score = est.decision_function(f_test)
                    pred = est.predict(f_test)
                    pred_s = (time.perf_counter() - t2) / max(len(test), 1)
                    metrics = classification_metrics(test.success, score, pred=pred)
                else:
                    ok_src, ok_test = src.success, test.success
                    est.fit(src_f[ok_src], src.time_s[ok_src])
                    fit_s = time.perf_counter() - t1
                    t2 = time.perf_counter()
                    pred = est.predict(f_test[ok_test])
                    pred_s = (time.perf_counter() - t2) / max(int(ok_test.sum()), 1)
                    metrics = regression_metrics(test.time_s[ok_test], pred)
                rows.append(
                    {
                        "model": method,
                        "kind": "baseline",
                        "fit": fit,
                        "task": task,
                        **metrics,
                        "fit_s": fit_s,
                        "strips_per_s": 1.0 / max(feat_s + pred_s, 1e-12),
                        "params": _params_of(est),
                    }
                )
        bar.update(1)
    bar.close()
    if roughness_params is not None:
        for r in rows:
            r["roughness_params"] = asdict(roughness_params)
    return rows


def _params_of(est) -> dict:
    out = {}
    for k in ("threshold_", "sign_", "a_", "b_"):
        if hasattr(est, k):
            out[k.rstrip("_")] = float(getattr(est, k))
    return out


def _want_progress(progress: bool | None) -> bool:
    import sys

    return sys.stderr.isatty() if progress is None else bool(progress)
