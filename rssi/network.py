"""The feed-forward network shared by every RSSI estimator, and their scikit-learn base.

A network is a list of layers ``(W (n_in, n_out), b (n_out,))`` with one hidden activation
and a linear output layer. BP, ELM, PSO-GSA and EP-FPG all produce this one structure, so
predictions, model files and the flat parameter vector that PSO-GSA moves around are the
same for all of them:

- :class:`Layout` packs the layers into a flat vector ``theta (D,)`` (and unpacks a whole
  swarm ``(P, D)`` at once);
- :func:`forward` evaluates one network or a batch of ``P`` networks in one pass;
- :class:`NetworkEstimator` holds the scikit-learn side: input validation, standardisation
  of the inputs (and of regression targets) from the training data only, class labels,
  ``predict`` / ``predict_proba``, the training history and ``eval_set`` monitoring;
- :func:`save_estimator` / :func:`load_estimator` write and read fitted estimators as ``.npz``
  (arrays) with a JSON header, never as a pickle.

Classifiers have one output per class. BP trains them with a softmax cross-entropy (or MSE)
loss; ELM and PSO-GSA fit the one-hot targets with the mean squared error, as in the
thesis. ``predict_proba`` is the softmax of the outputs in both cases: a monotone map whose
arg-max is ``predict``, calibrated only for the cross-entropy loss.
"""

from __future__ import annotations

import json
import numbers
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from sklearn.base import BaseEstimator, ClassifierMixin
from sklearn.preprocessing import StandardScaler
from sklearn.utils.multiclass import check_classification_targets
from sklearn.utils.validation import check_is_fitted, validate_data

from locmap._io import atomic_path, load_numpy
from locmap.errors import ConfigError, DatasetFormatError
from rssi.methods import network_class

__all__ = [
    "ACTIVATIONS",
    "Layout",
    "NetworkEstimator",
    "forward",
    "load_estimator",
    "save_estimator",
    "softmax",
]

#: Format version of the ``.npz`` model files.
MODEL_FORMAT_VERSION = 1


def _logistic(a: np.ndarray) -> np.ndarray:
    # 1 / (1 + exp(-a)) through tanh: numpy's tanh is about 3x faster than exp + divide (or
    # scipy's expit) on the (P, N, h) swarm activations, the cost of one PSO-GSA iteration.
    np.multiply(a, 0.5, out=a)
    np.tanh(a, out=a)
    a += 1.0
    a *= 0.5
    return a


def _tanh(a: np.ndarray) -> np.ndarray:
    return np.tanh(a, out=a)


def _relu(a: np.ndarray) -> np.ndarray:
    return np.maximum(a, 0.0, out=a)


def _identity(a: np.ndarray) -> np.ndarray:
    return a


#: Hidden activations by name; each works in place on a float array and returns it.
ACTIVATIONS = {"logistic": _logistic, "tanh": _tanh, "relu": _relu, "identity": _identity}


def softmax(z: np.ndarray) -> np.ndarray:
    """Row-wise softmax of ``z (N, C)``."""
    z = z - z.max(axis=1, keepdims=True)
    np.exp(z, out=z)
    z /= z.sum(axis=1, keepdims=True)
    return z


@dataclass(frozen=True)
class Layout:
    """Sizes of a feed-forward network and the order of its parameters in a flat vector.

    The vector holds, layer by layer, the weights ``W (n_in, n_out)`` in row-major order and
    then the biases ``b (n_out,)``.

    Parameters
    ----------
    sizes : tuple of int
        ``(n_inputs, hidden_1, ..., n_outputs)``, at least two entries.
    """

    sizes: tuple[int, ...]

    def __post_init__(self) -> None:
        if len(self.sizes) < 2 or any(int(s) < 1 for s in self.sizes):
            raise ConfigError(f"network sizes must be >= 2 positive integers, got {self.sizes}")
        object.__setattr__(self, "sizes", tuple(int(s) for s in self.sizes))

    @property
    def n_params(self) -> int:
        """Length ``D`` of the flat parameter vector."""
        return sum(i * o + o for i, o in zip(self.sizes[:-1], self.sizes[1:]))

    def unpack(self, theta: np.ndarray) -> list[tuple[np.ndarray, np.ndarray]]:
        """Views ``[(W (..., n_in, n_out), b (..., 1, n_out)), ...]`` of ``theta (..., D)``.

        The leading dimensions (a swarm ``P``) are kept; biases get a singleton sample axis so
        that they broadcast over the samples of :func:`forward`.
        """
        theta = np.asarray(theta)
        if theta.shape[-1] != self.n_params:
            raise ValueError(f"expected {self.n_params} parameters, got {theta.shape[-1]}")
        lead = theta.shape[:-1]
        layers, k = [], 0
        for i, o in zip(self.sizes[:-1], self.sizes[1:]):
            W = theta[..., k : k + i * o].reshape(*lead, i, o)
            k += i * o
            b = theta[..., k : k + o].reshape(*lead, 1, o)
            k += o
            layers.append((W, b))
        return layers

    def pack(self, layers) -> np.ndarray:
        """Flat vector ``(D,)`` of layers ``[(W (n_in, n_out), b (n_out,)), ...]``."""
        parts = []
        for (W, b), i, o in zip(layers, self.sizes[:-1], self.sizes[1:]):
            W = np.asarray(W, dtype=np.float64)
            b = np.asarray(b, dtype=np.float64).reshape(-1)
            if W.shape != (i, o) or b.shape != (o,):
                raise ValueError(f"layer shapes {W.shape}, {b.shape} do not fit ({i}, {o})")
            parts += [W.ravel(), b]
        if len(parts) != 2 * (len(self.sizes) - 1):
            raise ValueError(f"expected {len(self.sizes) - 1} layers, got {len(layers)}")
        return np.concatenate(parts)


def forward(layers, X: np.ndarray, activation: str) -> np.ndarray:
    """Outputs of one network or a batch of networks.

    Parameters
    ----------
    layers : list of (W, b)
        As :meth:`Layout.unpack` returns them: ``W (n_in, n_out)`` or ``(P, n_in, n_out)``,
        ``b`` broadcastable to ``(..., 1, n_out)``.
    X : (N, n_in) float64
        Standardised inputs.
    activation : str
        Hidden activation, a key of :data:`ACTIVATIONS`; the output layer is linear.

    Returns
    -------
    (N, n_out) or (P, N, n_out) float64
    """
    act = ACTIVATIONS[activation]
    a = X
    for k, (W, b) in enumerate(layers):
        a = np.matmul(a, W)
        a += b if np.ndim(b) > 1 else np.reshape(b, (1, -1))
        if k < len(layers) - 1:
            a = act(a)
    return a


# ---------------------------------------------------------------------------------------
# parameter checks shared by the estimators (scikit-learn: validate in fit, not __init__)


def _check_int(est, name: str, low: int, *, none_ok: bool = False):
    v = getattr(est, name)
    if v is None and none_ok:
        return None
    if isinstance(v, bool) or not isinstance(v, numbers.Integral) or v < low:
        raise ConfigError(f"{type(est).__name__}.{name}: expected an integer >= {low}, got {v!r}")
    return int(v)


def _check_float(
    est, name: str, low: float | None = None, high: float | None = None, *, strict=False
):
    v = getattr(est, name)
    if isinstance(v, bool) or not isinstance(v, numbers.Real) or not np.isfinite(v):
        raise ConfigError(f"{type(est).__name__}.{name}: expected a finite number, got {v!r}")
    v = float(v)
    bad_low = low is not None and (v <= low if strict else v < low)
    if bad_low or (high is not None and v > high):
        rng = f"{'>' if strict else '>='} {low}" if low is not None else ""
        if high is not None:
            rng += f"{' and ' if rng else ''}<= {high}"
        raise ConfigError(f"{type(est).__name__}.{name}: must be {rng}, got {v!r}")
    return v


def _check_choice(est, name: str, choices):
    v = getattr(est, name)
    if v not in choices:
        raise ConfigError(
            f"{type(est).__name__}.{name}: expected one of {sorted(choices)}, got {v!r}"
        )
    return v


def _generator(random_state) -> np.random.Generator:
    """A numpy Generator from scikit-learn's ``random_state`` (None, int or RandomState)."""
    if random_state is None:
        return np.random.default_rng()
    if isinstance(random_state, np.random.Generator):
        return random_state
    if isinstance(random_state, np.random.RandomState):
        return np.random.default_rng(random_state.randint(0, 2**31 - 1))
    if isinstance(random_state, numbers.Integral) and not isinstance(random_state, bool):
        if random_state < 0:
            raise ConfigError(f"random_state: must be >= 0, got {random_state}")
        return np.random.default_rng(int(random_state))
    raise ConfigError(f"random_state: expected None, an int or a RandomState, got {random_state!r}")


# ---------------------------------------------------------------------------------------
# the scikit-learn base


class NetworkEstimator(BaseEstimator):
    """Base of the network estimators: validation, scaling, labels, prediction, history.

    Subclasses derive from ClassifierMixin or RegressorMixin too, implement
    :meth:`_train` and list their parameters in ``__init__`` (which only stores them).

    Fitted attributes (besides those of the subclass):

    ``coefs_``, ``intercepts_`` : lists of ``(n_in, n_out)`` and ``(n_out,)`` arrays per layer;
    ``layout_`` : :class:`Layout`;
    ``scaler_`` : the StandardScaler of the inputs (fitted on the training data);
    ``n_features_in_``, ``n_outputs_``, ``n_iter_``;
    ``loss_curve_`` : fitness (the training loss) of the current best network per iteration;
    ``n_evals_curve_`` : cumulative fitness evaluations (full forward passes over the training
    set; for BP one epoch counts as one) at each iteration;
    ``train_curve_`` : training metric per iteration (accuracy, or the mean squared Euclidean
    error of regressors in target units), ``train_metric_`` its name;
    ``validation_curve_`` : the same metric on ``eval_set`` when given, else None;
    classifiers: ``classes_``; regressors: ``y_mean_``, ``y_scale_``.
    """

    def _validate_hyperparameters(self) -> None:
        """Check the subclass' parameters; raise ConfigError naming the bad one."""

    def _train(self, Xs: np.ndarray, T: np.ndarray, rng: np.random.Generator, monitor):
        """Fit the network on standardised inputs ``Xs (N, F)`` and targets ``T (N, K)``.

        Returns ``(layout, theta, history)`` with ``history`` a dict of per-iteration lists
        ``loss`` and ``n_evals`` (and anything else the subclass records, set as attributes
        ``<key>_curve_``). ``monitor(layout, theta)`` must be called once per iteration with
        the current best parameters; it records the training and validation metrics.
        """
        raise NotImplementedError

    # -- targets ---------------------------------------------------------------------------

    def _is_classifier(self) -> bool:
        # not sklearn.base.is_classifier: it reads the tags, which call this method
        return isinstance(self, ClassifierMixin)

    def _encode_targets(self, y) -> np.ndarray:
        if self._is_classifier():
            check_classification_targets(y)
            self.classes_, idx = np.unique(y, return_inverse=True)
            if self.classes_.size < 2:
                raise ValueError(
                    f"{type(self).__name__} needs at least 2 classes in the training data; "
                    f"got only one class ({self.classes_[0]!r})"
                )
            return np.eye(self.classes_.size)[idx]
        y = np.asarray(y, dtype=np.float64)
        self._y_ndim = y.ndim
        Y = y.reshape(len(y), -1)
        self.y_mean_ = Y.mean(axis=0)
        scale = Y.std(axis=0)
        self.y_scale_ = np.where(scale > 1e-12 * np.maximum(np.abs(self.y_mean_), 1.0), scale, 1.0)
        return (Y - self.y_mean_) / self.y_scale_

    def _metric(self, out: np.ndarray, target) -> float:
        """Accuracy (classifiers) or mean squared Euclidean error (regressors, target units)."""
        if self._is_classifier():
            return float(np.mean(np.argmax(out, axis=1) == target))
        pred = out * self.y_scale_ + self.y_mean_
        return float(np.mean(np.sum((pred - target) ** 2, axis=1)))

    # -- fit / predict ---------------------------------------------------------------------

    def fit(self, X, y, *, eval_set=None):
        """Fit the network.

        Parameters
        ----------
        X : (N, F) array_like
            Inputs (RSSI in dBm); standardised inside with the training data's mean and
            standard deviation.
        y : (N,) array_like, or (N, K) for regressors
            Class labels, or regression targets (standardised inside as well).
        eval_set : tuple (X_val, y_val), optional
            Held-out data whose metric is recorded after every iteration in
            ``validation_curve_`` (it is not used for training).

        Returns
        -------
        self
        """
        self._validate_hyperparameters()
        rng = _generator(self.random_state)
        clf = self._is_classifier()
        X, y = validate_data(self, X, y, dtype=np.float64, multi_output=not clf, y_numeric=not clf)
        T = self._encode_targets(y)
        self.scaler_ = StandardScaler().fit(X)
        Xs = self.scaler_.transform(X)
        train_target = (
            np.searchsorted(self.classes_, y) if clf else y.reshape(len(y), -1).astype(float)
        )
        val = None
        if eval_set is not None:
            Xv, yv = eval_set
            Xv = validate_data(self, Xv, dtype=np.float64, reset=False)
            yv = np.asarray(yv)
            if clf:
                known = np.isin(yv, self.classes_)
                tv = np.where(known, np.searchsorted(self.classes_, yv).clip(0), -1)
            else:
                tv = yv.astype(float).reshape(len(yv), -1)
            if len(tv) != len(Xv):
                raise ValueError("eval_set: X_val and y_val have different lengths")
            val = (self.scaler_.transform(Xv), tv)
        train_hist: list[float] = []
        val_hist: list[float] = []
        activation = self._activation_name()

        def monitor(layout: Layout, theta: np.ndarray) -> None:
            layers = layout.unpack(theta)
            train_hist.append(self._metric(forward(layers, Xs, activation), train_target))
            if val is not None:
                val_hist.append(self._metric(forward(layers, val[0], activation), val[1]))

        from threadpoolctl import threadpool_limits

        # The products here are small ((N, 7) @ (7, 20) per particle): BLAS threads only add
        # synchronisation, and on a loaded 2-core machine OpenBLAS' spinning threads made a
        # PSO-GSA fit 7-10x slower (measured: 6.7-9.9 s with 2 threads, 0.9-1.0 s with 1).
        # The limit is scoped to this fit and restored afterwards.
        with threadpool_limits(limits=1, user_api="blas"):
            layout, theta, history = self._train(Xs, T, rng, monitor)
        self._set_network(layout, theta)
        self.n_outputs_ = T.shape[1]
        self.loss_curve_ = np.asarray(history.pop("loss"), dtype=np.float64)
        self.n_evals_curve_ = np.asarray(history.pop("n_evals"), dtype=np.int64)
        for key, values in history.items():
            setattr(self, f"{key}_curve_", np.asarray(values))
        self.n_iter_ = int(self.loss_curve_.size)
        self.train_curve_ = np.asarray(train_hist)
        self.train_metric_ = "accuracy" if clf else "mean_squared_euclidean_error"
        self.validation_curve_ = np.asarray(val_hist) if val is not None else None
        return self

    def _activation_name(self) -> str:
        return self.activation

    def _set_network(self, layout: Layout, theta: np.ndarray) -> None:
        self.layout_ = layout
        layers = layout.unpack(np.asarray(theta, dtype=np.float64).copy())
        self.coefs_ = [np.ascontiguousarray(W) for W, _ in layers]
        self.intercepts_ = [b.reshape(-1).copy() for _, b in layers]

    def _layers(self):
        return [(W, b.reshape(1, -1)) for W, b in zip(self.coefs_, self.intercepts_)]

    def predict_raw(self, X) -> np.ndarray:
        """Outputs of the network's linear last layer ``(N, n_outputs)``, before softmax/scaling.

        For classifiers these are what the loss compared with the one-hot targets (or the
        logits of a cross-entropy BP network); for regressors the standardised targets.
        """
        check_is_fitted(self, "coefs_")
        X = validate_data(self, X, dtype=np.float64, reset=False)
        return forward(self._layers(), self.scaler_.transform(X), self._activation_name())

    def _predict_unchecked(self, X: np.ndarray) -> np.ndarray:
        """``predict`` for a finite float64 ``(N, n_features_in_)`` array, without validation.

        For callers that prepared the array themselves and call once per step (the RSSI
        localizer): scikit-learn's input validation costs more than the network itself.
        """
        Xs = (X - self.scaler_.mean_) / self.scaler_.scale_  # StandardScaler.transform
        out = forward(self._layers(), Xs, self._activation_name())
        if self._is_classifier():
            return self.classes_[np.argmax(out, axis=1)]
        pred = out * self.y_scale_ + self.y_mean_
        return pred[:, 0] if self._y_ndim == 1 else pred

    def params_vector(self) -> np.ndarray:
        """The fitted network as one flat vector ``(D,)`` in :attr:`layout_` order."""
        check_is_fitted(self, "coefs_")
        return self.layout_.pack(list(zip(self.coefs_, self.intercepts_)))

    def predict(self, X) -> np.ndarray:
        """Class labels ``(N,)``, or regression targets ``(N,)`` / ``(N, K)``."""
        out = self.predict_raw(X)
        if self._is_classifier():
            return self.classes_[np.argmax(out, axis=1)]
        pred = out * self.y_scale_ + self.y_mean_
        return pred[:, 0] if self._y_ndim == 1 else pred

    def __sklearn_tags__(self):
        tags = super().__sklearn_tags__()
        if not self._is_classifier():
            tags.target_tags.multi_output = True
            tags.target_tags.single_output = True
        return tags


class ProbaMixin:
    """``predict_proba`` for network classifiers: the softmax of the outputs."""

    def predict_proba(self, X) -> np.ndarray:
        """Class probabilities ``(N, n_classes)`` in the order of ``classes_``."""
        return softmax(self.predict_raw(X))


# ---------------------------------------------------------------------------------------
# model files: .npz of arrays plus a JSON header; loading never unpickles


def _json_param(value):
    if isinstance(value, (np.integer, np.floating)):
        return value.item()
    if isinstance(value, tuple):
        return list(value)
    if isinstance(value, np.random.RandomState | np.random.Generator):
        return None
    return value


def estimator_arrays(est: NetworkEstimator) -> tuple[dict, dict[str, np.ndarray]]:
    """The JSON-able header and the arrays that describe a fitted network estimator."""
    check_is_fitted(est, "coefs_")
    header = {
        "class": type(est).__name__,
        "params": {k: _json_param(v) for k, v in est.get_params(deep=False).items()},
        "sizes": list(est.layout_.sizes),
        "activation": est._activation_name(),
        "n_iter": est.n_iter_,
    }
    arrays = {
        "theta": est.params_vector(),
        "x_mean": est.scaler_.mean_,
        "x_scale": est.scaler_.scale_,
        "x_var": est.scaler_.var_,
        "loss_curve": est.loss_curve_,
        "n_evals_curve": est.n_evals_curve_,
    }
    if est._is_classifier():
        arrays["classes"] = np.asarray(est.classes_)
        if arrays["classes"].dtype == object:
            arrays["classes"] = arrays["classes"].astype(str)
    else:
        arrays["y_mean"] = est.y_mean_
        arrays["y_scale"] = est.y_scale_
        header["y_ndim"] = est._y_ndim
    return header, arrays


def save_estimator(est: NetworkEstimator, path: str | os.PathLike, **extra) -> Path:
    """Write a fitted network estimator as ``.npz`` (arrays + a JSON header), atomically.

    Parameters
    ----------
    est : NetworkEstimator
        Fitted BP, ELM, PSO-GSA or EP-FPG estimator.
    path : str or os.PathLike
    **extra : array_like
        More arrays to store beside the model (e.g. a localizer's fix covariance).
    """
    header, arrays = estimator_arrays(est)
    header["format_version"] = MODEL_FORMAT_VERSION
    header["kind"] = "network"
    with atomic_path(path, suffix=".npz") as tmp:
        np.savez(tmp, header=np.asarray(json.dumps(header)), **arrays, **extra)
    return Path(path)


def estimator_from_arrays(header: dict, arrays, path=None) -> NetworkEstimator:
    """Rebuild a fitted estimator from :func:`estimator_arrays`' output.

    The class is looked up among the network methods of :data:`~rssi.methods.RSSI_METHODS`.
    """
    name = header.get("class")
    cls = network_class(name)
    if cls is None:
        raise DatasetFormatError(f"unknown estimator class {name!r}", path=path, field="header")
    params = dict(header.get("params", {}))
    for k in ("hidden_layer_sizes",):
        if isinstance(params.get(k), list):
            params[k] = tuple(params[k])
    try:
        est = cls(**params)
        layout = Layout(tuple(header["sizes"]))
        theta = np.asarray(arrays["theta"], dtype=np.float64)
        est._set_network(layout, theta)
        sc = StandardScaler()
        sc.mean_ = np.asarray(arrays["x_mean"], dtype=np.float64)
        sc.scale_ = np.asarray(arrays["x_scale"], dtype=np.float64)
        sc.var_ = np.asarray(arrays["x_var"], dtype=np.float64)
        sc.n_features_in_ = sc.mean_.size
        sc.n_samples_seen_ = 0
        est.scaler_ = sc
        est.n_features_in_ = sc.mean_.size
        est.loss_curve_ = np.asarray(arrays["loss_curve"])
        est.n_evals_curve_ = np.asarray(arrays["n_evals_curve"])
        est.n_iter_ = int(header.get("n_iter", est.loss_curve_.size))
        est.n_outputs_ = layout.sizes[-1]
        if est._is_classifier():
            est.classes_ = np.asarray(arrays["classes"])
        else:
            est.y_mean_ = np.asarray(arrays["y_mean"], dtype=np.float64)
            est.y_scale_ = np.asarray(arrays["y_scale"], dtype=np.float64)
            est._y_ndim = int(header.get("y_ndim", 2))
    except (KeyError, TypeError, ValueError) as exc:
        raise DatasetFormatError(f"malformed network model: {exc}", path=path) from None
    if layout.sizes[0] != est.n_features_in_:
        raise DatasetFormatError(
            f"network has {layout.sizes[0]} inputs but the scaler {est.n_features_in_}", path=path
        )
    return est


def read_model_header(path: str | os.PathLike):
    """Open a model ``.npz`` without unpickling; return ``(header dict, NpzFile)``."""
    path = Path(path)
    data = load_numpy(path, what=".npz model", missing="no such model file")
    if "header" not in data.files:
        raise DatasetFormatError("no 'header' entry: not a locmap RSSI model", path=path)
    try:
        header = json.loads(str(data["header"]))
    except json.JSONDecodeError as exc:
        raise DatasetFormatError(f"header is not JSON ({exc})", path=path, field="header") from None
    if header.get("format_version") != MODEL_FORMAT_VERSION:
        raise DatasetFormatError(
            f"model format version {header.get('format_version')!r}, "
            f"this reader knows {MODEL_FORMAT_VERSION}",
            path=path,
            field="header",
        )
    return header, data


def load_estimator(path: str | os.PathLike) -> NetworkEstimator:
    """Read a network estimator written by :func:`save_estimator` (no pickle is executed)."""
    header, data = read_model_header(path)
    if header.get("kind") != "network":
        raise DatasetFormatError(
            f"holds a {header.get('kind')!r} model, not a network", path=path, field="header"
        )
    with data:
        return estimator_from_arrays(header, data, path=path)
