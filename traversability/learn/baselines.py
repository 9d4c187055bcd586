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
so that several fits share one feature pass. The features themselves are
:mod:`traversability.learn.features`.

The methods are registered in :data:`BASELINE_REGISTRY` (a :class:`~locmap.registry.Registry`
of :class:`BaselineSpec`, with metadata ``family`` and ``summary``); :func:`register_baseline`
adds one, :func:`available_baselines` lists them (:data:`BASELINES`, the thesis' four, first).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import asdict, dataclass

import numpy as np
from sklearn.base import BaseEstimator, ClassifierMixin, RegressorMixin

from locmap.errors import ConfigError, InputError
from locmap.registry import Registry
from traversability.data.dataset import StripDataset
from traversability.learn.features import (
    RoughnessParams,
    height_feature,
    roughness_indicator,
    upd_features,
)

__all__ = [
    "BASELINES",
    "BASELINE_REGISTRY",
    "BaselineSpec",
    "LinearCalibration",
    "ThresholdClassifier",
    "UPDClassifier",
    "UPDRegressor",
    "available_baselines",
    "baseline_features",
    "fit_linear_calibration",
    "make_baseline",
    "register_baseline",
    "run_baselines",
]

#: The thesis' baselines, in the order :func:`run_baselines` fits them by default.
BASELINES = ("max-height", "mean-height", "upd", "roughness")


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
        """Learn the threshold and direction from strips or features ``X`` and labels ``y``."""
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
        """(N,) bool: traversable where the decision function is >= 0."""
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
        """Fit ``a`` and ``b`` to strips or features ``X`` and times ``t`` (s)."""
        if self.feature not in ("max-height", "mean-height", "roughness"):
            raise ConfigError(f"feature: expected a scalar baseline feature, got {self.feature!r}")
        f = _features(X, self.feature, self.roughness_params)[:, 0]
        self.a_, self.b_ = fit_linear_calibration(f, t)
        return self

    def predict(self, X) -> np.ndarray:
        """(N,) float64: the time in seconds, ``a * feature + b``."""
        f = _features(X, self.feature, self.roughness_params)[:, 0]
        return self.a_ * f + self.b_


def _early_stopping_note(y, *, classifier: bool) -> str | None:
    """Why early stopping cannot run on a fit set with labels or targets ``y`` (None: it can).

    scikit-learn holds out ``ceil(0.1 n)`` samples (its ``validation_fraction``; 2 at
    least; a classifier's stratified: 2 members of each class, 2 samples per part). Rather
    than its "least populated class" error the MLP then trains on all samples for
    ``max_iter`` epochs.
    """
    n = len(y)
    n_val = -(-n // 10)
    if classifier:
        failed = int((~np.asarray(y, bool)).sum())
        if min(failed, n - failed) >= 2 and n_val >= 2 and n - n_val >= 2:
            return None
        what = f"{n} strips, {failed} failed: its 10 % validation part needs 2 of each class"
    elif n_val >= 2:
        return None
    else:
        what = f"{n} successful strips: its 10 % validation part needs 2 or more"
    return f"early stopping off ({what}); trained for max_iter epochs"


def _is_count(v) -> bool:
    return isinstance(v, (int, np.integer)) and not isinstance(v, bool) and v >= 1


class _UPDBase(BaseEstimator):
    """The parameters and the fit checks shared by :class:`UPDClassifier` and the regressor."""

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

    def _prepare(self, X, target, *, classifier: bool):
        """Checked features (N, 3), target (N,) and the MLP's keyword arguments."""
        sizes = self.hidden_layer_sizes
        if not (isinstance(sizes, (tuple, list)) and sizes and all(map(_is_count, sizes))):
            raise ConfigError(f"hidden_layer_sizes: expected positive integers, got {sizes!r}")
        if not _is_count(self.max_iter):
            raise ConfigError(f"max_iter: expected an integer >= 1, got {self.max_iter!r}")
        alpha = self.alpha
        if not (isinstance(alpha, (int, float)) and np.isfinite(alpha) and alpha >= 0):
            raise ConfigError(f"alpha: expected a finite number >= 0, got {self.alpha!r}")
        f = _features(X, "upd", k=3)
        target = np.asarray(target, bool if classifier else np.float64)
        if target.shape != (len(f),) or len(f) == 0:
            raise InputError(f"expected {len(f)} labels or times (1 or more), got {target.shape}")
        self.note_ = None
        if self.early_stopping:
            self.note_ = _early_stopping_note(target, classifier=classifier)
        self.early_stopping_ = bool(self.early_stopping) and self.note_ is None
        kw = {
            "hidden_layer_sizes": tuple(sizes),
            "alpha": self.alpha,
            "max_iter": self.max_iter,
            "early_stopping": self.early_stopping_,
            "random_state": self.random_state,
        }
        return f, target, kw


def _mlp_input(f: np.ndarray) -> np.ndarray:
    """The UPD MLP's input in float32, so that scikit-learn's MLP trains in float32.

    As Keras does by default; about 30 % faster than float64 with the (1000, 1000) layers,
    and the outputs agree to about 1e-4 (predicted times: 1e-4 s; of the demo's 424 test
    decisions per map, one moved on one of its eight maps).
    """
    return np.asarray(f, np.float32)


def _fit_quietly(model, f, target):
    import warnings

    from sklearn.exceptions import ConvergenceWarning

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConvergenceWarning)
        return model.fit(f, target)


class UPDClassifier(ClassifierMixin, _UPDBase):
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
    model_ : sklearn Pipeline (StandardScaler, MLPClassifier), or None
        None when the fit set held one class only: every strip then gets that class.
    classes_ : array([False, True]), or the one class seen
    early_stopping_ : bool
        Whether early stopping ran: off on fit sets too small for its stratified
        validation part (fewer than 11 strips, or fewer than 2 of a class).
    note_ : str or None
        The small-data fallback taken, if any.
    """

    def fit(self, X, y):
        """Fit the scaler and the MLP to strips or features ``X`` and labels ``y``."""
        from sklearn.neural_network import MLPClassifier
        from sklearn.pipeline import make_pipeline
        from sklearn.preprocessing import StandardScaler

        f, y, kw = self._prepare(X, y, classifier=True)
        if len(np.unique(y)) == 1:  # nothing to learn: predict the one class seen
            self.model_, self.classes_, self.early_stopping_ = None, np.unique(y), False
            self.note_ = f"one class in the fit set: all {'traversable' if y[0] else 'failed'}"
            return self
        self.model_ = make_pipeline(StandardScaler(), MLPClassifier(**kw))
        _fit_quietly(self.model_, _mlp_input(f), y)
        self.classes_ = self.model_.classes_
        return self

    def predict_proba(self, X) -> np.ndarray:
        """(N, k) class probabilities (columns in the order of ``classes_``)."""
        f = _features(X, "upd", k=3)
        if self.model_ is None:
            return np.ones((len(f), 1))
        return self.model_.predict_proba(_mlp_input(f)).astype(np.float64)

    def decision_function(self, X) -> np.ndarray:
        """(N,) probability of the traversable class minus 0.5."""
        proba = self.predict_proba(X)
        pos = list(self.classes_).index(True) if True in self.classes_ else None
        return (proba[:, pos] if pos is not None else np.zeros(len(proba))) - 0.5

    def predict(self, X) -> np.ndarray:
        """(N,) bool: the MLP's class."""
        f = _features(X, "upd", k=3)
        if self.model_ is None:
            return np.full(len(f), bool(self.classes_[0]))
        return self.model_.predict(_mlp_input(f))


class UPDRegressor(RegressorMixin, _UPDBase):
    """UPD-like time regressor: roll, pitch and PCA roughness into an MLP (1000, 1000).

    The target is standardised for the fit and mapped back (seconds out).
    Parameters as :class:`UPDClassifier`; so are the attributes ``early_stopping_`` and
    ``note_`` (early stopping is off on fewer than 11 successful strips).
    """

    def fit(self, X, t):
        """Fit the scalers and the MLP to strips or features ``X`` and times ``t`` (s)."""
        from sklearn.compose import TransformedTargetRegressor
        from sklearn.neural_network import MLPRegressor
        from sklearn.pipeline import make_pipeline
        from sklearn.preprocessing import StandardScaler

        f, t, kw = self._prepare(X, t, classifier=False)
        self.model_ = TransformedTargetRegressor(
            regressor=make_pipeline(StandardScaler(), MLPRegressor(**kw)),
            transformer=StandardScaler(),
        )
        _fit_quietly(self.model_, _mlp_input(f), t.astype(np.float32))
        return self

    def predict(self, X) -> np.ndarray:
        """(N,) float64: the time in seconds."""
        return self.model_.predict(_mlp_input(_features(X, "upd", k=3))).astype(np.float64)


# ----------------------------------------------------------------------------------------
# The registry
# ----------------------------------------------------------------------------------------


@dataclass(frozen=True)
class BaselineSpec:
    """One baseline method: the features it works on and its two estimators.

    Parameters
    ----------
    features : callable
        ``features(strips (N, 170, 80), params: RoughnessParams | None) -> (N, k) float64``.
    classifier, regressor : callable
        ``factory(method, *, random_state, **kw) -> estimator`` (scikit-learn contract) for
        the task "classification" (traversable or not) and "regression" (time in s).
    """

    features: Callable[[np.ndarray, RoughnessParams | None], np.ndarray]
    classifier: Callable[..., BaseEstimator]
    regressor: Callable[..., BaseEstimator]


def _check_spec(name: str, spec) -> None:
    if not isinstance(spec, BaselineSpec):
        raise ConfigError(f"baseline {name!r}: expected a BaselineSpec, got {spec!r}")


#: The baseline methods by name, with metadata ``family`` and ``summary``.
BASELINE_REGISTRY: Registry[BaselineSpec] = Registry("baseline", check=_check_spec)


def register_baseline(
    name: str,
    spec: BaselineSpec,
    *,
    family: str = "",
    summary: str = "",
    overwrite: bool = False,
) -> None:
    """Register a baseline method under ``name`` in :data:`BASELINE_REGISTRY`.

    Parameters
    ----------
    name : str
    spec : BaselineSpec
    family : str
        Methods that share a feature and its estimators (default: the name).
    summary : str
    overwrite : bool
        Replace an existing entry quietly; otherwise replacing one warns
        (:class:`~locmap.registry.RegistryWarning`).
    """
    BASELINE_REGISTRY.register(
        name, spec, overwrite=overwrite, family=family or name, summary=summary
    )


def available_baselines() -> list[str]:
    """Registered baseline names: :data:`BASELINES` in their order, then any others, sorted."""
    names = BASELINE_REGISTRY.names()
    return [n for n in BASELINES if n in names] + sorted(set(names) - set(BASELINES))


def _spec(method: str) -> BaselineSpec:
    if method not in BASELINE_REGISTRY:
        raise ConfigError(
            f"unknown baseline {method!r}; available: {', '.join(available_baselines())}"
        )
    return BASELINE_REGISTRY.get(method)


def _scalar_classifier(method: str, *, random_state=None, **kw) -> ThresholdClassifier:
    return ThresholdClassifier(feature=method, **kw)


def _scalar_regressor(method: str, *, random_state=None, **kw) -> LinearCalibration:
    return LinearCalibration(feature=method, **kw)


def _upd_classifier(method: str, *, random_state=None, **kw) -> UPDClassifier:
    return UPDClassifier(random_state=random_state, **kw)


def _upd_regressor(method: str, *, random_state=None, **kw) -> UPDRegressor:
    return UPDRegressor(random_state=random_state, **kw)


def _max_height(strips, params) -> np.ndarray:
    return height_feature(strips, "max")[:, None]


def _mean_height(strips, params) -> np.ndarray:
    return height_feature(strips, "mean")[:, None]


def _upd(strips, params) -> np.ndarray:
    return upd_features(strips)


def _roughness(strips, params) -> np.ndarray:
    return roughness_indicator(strips, params)[:, None]


_SCALAR = {"classifier": _scalar_classifier, "regressor": _scalar_regressor}
register_baseline(
    "max-height",
    BaselineSpec(_max_height, **_SCALAR),
    family="height",
    summary="maximum known height over the swept area; threshold, a * h + b",
)
register_baseline(
    "mean-height",
    BaselineSpec(_mean_height, **_SCALAR),
    family="height",
    summary="mean known height over the swept area; threshold, a * h + b",
)
register_baseline(
    "upd",
    BaselineSpec(_upd, _upd_classifier, _upd_regressor),
    family="upd",
    summary="UPD-like: roll, pitch and PCA roughness into an MLP (1000, 1000)",
)
register_baseline(
    "roughness",
    BaselineSpec(_roughness, **_SCALAR),
    family="roughness",
    summary="roughness indicator (Krüsi et al. 2017); threshold, a * y + b",
)


def baseline_features(strips, method: str, *, params: RoughnessParams | None = None) -> np.ndarray:
    """The feature matrix (N, k) a baseline ``method`` works on (see :data:`BASELINES`)."""
    return _spec(method).features(strips, params)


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
# Fitting and scoring
# ----------------------------------------------------------------------------------------


def make_baseline(method: str, task: str, *, random_state: int | None = 0, **kw):
    """A fresh estimator for baseline ``method`` and ``task`` ("classification"/"regression")."""
    from traversability.data.normalize import _check_task

    task = _check_task(task)
    spec = _spec(method)
    factory = spec.classifier if task == "classification" else spec.regressor
    return factory(method, random_state=random_state, **kw)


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
    keep_predictions: bool = False,
) -> list[dict]:
    """Fit every baseline the thesis' two ways and score it on ``test``.

    ``ordinary``: fit on ``train``, predict ``test``. ``optimal``: fit on ``test`` itself and
    predict it (the method's upper bound). Regression uses the successful trials only.

    Small data never fails inside scikit-learn: a fit set with one class gets a
    constant UPD classifier, the MLPs train without early stopping where their stratified
    validation part cannot be drawn, and a regression without a successful strip to fit
    or to score keeps NaN scores; each such row says so in ``notes``.

    Returns
    -------
    list of dict
        One row per (method, fit, task) with the metrics of
        :func:`traversability.learn.report.classification_metrics` or
        ``regression_metrics``, the fit time ``fit_s``, the prediction rate
        ``strips_per_s`` (features included) and, where a fallback was taken, ``notes``
        (list of str). With ``keep_predictions`` each row also holds ``predictions``, the
        per-test-strip outputs in ``test``'s order (float64 arrays): ``score`` (the decision
        value) and ``pred`` (the hard decision, 0/1) for classification, ``time_s`` (the
        predicted time of every test strip, failures included) for regression; NaN where a
        regression had nothing to fit. For intervals over the test strips
        (:mod:`locmap.study.intervals`).

    Raises
    ------
    ConfigError
        An unknown method or a bad ``upd_max_iter`` (before any work).
    InputError
        An empty training or test part.
    """
    import time

    from tqdm.auto import tqdm

    from traversability.learn.report import classification_metrics, regression_metrics

    if not _is_count(upd_max_iter):
        raise ConfigError(f"upd_max_iter: expected an integer >= 1, got {upd_max_iter!r}")
    for method in methods:
        _spec(method)  # an unknown name fails before any work
    if len(train) == 0 or len(test) == 0:
        raise InputError(
            f"baselines need at least 1 training and 1 test strip, got {len(train)} and {len(test)}"
        )
    rows = []
    # disable=None: tqdm shows the bar only when stderr is a terminal
    bar = tqdm(
        total=len(methods), desc="baselines", disable=None if progress is None else not progress
    )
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
                part = "training" if fit == "ordinary" else "test"
                notes = []
                t1 = time.perf_counter()
                if task == "regression" and not (src.success.any() and test.success.any()):
                    # no time to fit or none to score: the row says so, its scores are NaN
                    lacking = "test" if not test.success.any() else part
                    notes.append(f"no successful strip in the {lacking} part: no time regression")
                    metrics = regression_metrics(np.zeros(0), np.zeros(0))
                    fit_s, pred_s = 0.0, 0.0
                    kept = {"time_s": np.full(len(test), np.nan)}
                elif task == "classification":
                    est.fit(src_f, src.success)
                    fit_s = time.perf_counter() - t1
                    t2 = time.perf_counter()
                    score = est.decision_function(f_test)
                    pred = est.predict(f_test)
                    pred_s = (time.perf_counter() - t2) / max(len(test), 1)
                    metrics = classification_metrics(test.success, score, pred=pred)
                    kept = {"score": np.asarray(score, np.float64),
                            "pred": np.asarray(pred, bool).astype(np.float64)}  # fmt: skip
                else:
                    ok_src, ok_test = src.success, test.success
                    est.fit(src_f[ok_src], src.time_s[ok_src])
                    fit_s = time.perf_counter() - t1
                    t2 = time.perf_counter()
                    pred = est.predict(f_test[ok_test])
                    pred_s = (time.perf_counter() - t2) / max(int(ok_test.sum()), 1)
                    metrics = regression_metrics(test.time_s[ok_test], pred)
                    # every test strip, failures too (a predicted time exists for each)
                    kept = (
                        {"time_s": np.asarray(est.predict(f_test), np.float64)}
                        if keep_predictions
                        else {}
                    )
                if getattr(est, "note_", None):
                    notes.append(est.note_)
                row = {
                    "model": method,
                    "kind": "baseline",
                    "fit": fit,
                    "task": task,
                    **metrics,
                    "fit_s": fit_s,
                    "strips_per_s": 1.0 / max(feat_s + pred_s, 1e-12),
                    "params": _params_of(est),
                }
                if notes:
                    row["notes"] = notes
                if keep_predictions:
                    row["predictions"] = kept
                rows.append(row)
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
