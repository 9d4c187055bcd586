"""RSSI localizers: position fixes from a fingerprint regressor, fused with odometry in an EKF.

A regressor (BP, ELM, PSO-GSA, EP-FPG, kNN or multilateration) is trained on the world's
fingerprint survey (``SensorLog.survey_xy`` / ``survey_rssi_dbm``) or loaded from a saved
model. Part of the survey (``holdout_fraction``) is held out; the second moment of the
regressor's errors there is the covariance of its position fixes. At run time an extended
Kalman filter over ``x, y, yaw`` (filterpy's :class:`~filterpy.kalman.ExtendedKalmanFilter`)
predicts with the odometry (covariance from the log's :class:`~locmap.sensorlog.SensorNoise`)
and updates with every fix that passes a chi-square gate on its innovation. The fix carries
no heading, but the motion model correlates position and yaw, so the updates correct the
yaw too: the localizer gives a full planar pose.

Registered names (entry points ``locmap.localizers``): ``rssi-bp``, ``rssi-elm``,
``rssi-psogsa``, ``rssi-epfpg``, ``rssi-knn``, ``rssi-multilateration``. Training is
deterministic given ``random_state`` and is cached per (method, parameters, survey), so that
building the same localizer again does not train again.

Model files are ``.npz`` with a JSON header (:func:`save_fix_model`, :func:`load_fix_model`);
loading never unpickles.
"""

from __future__ import annotations

import hashlib
import json
import os
import threading
from collections import OrderedDict
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from locmap._io import atomic_path
from locmap.errors import ConfigError, DatasetFormatError, InputError
from locmap.geometry import se2_compose, se2_compose_jacobians, wrap_angle
from locmap.localization import LogStep, PoseEstimate
from locmap.sensorlog import SensorNoise

__all__ = [
    "METHODS",
    "FixModel",
    "RSSILocalizer",
    "load_fix_model",
    "rssi_bp",
    "rssi_elm",
    "rssi_epfpg",
    "rssi_knn",
    "rssi_multilateration",
    "rssi_psogsa",
    "save_fix_model",
    "train_fix_model",
]

#: Methods of :func:`train_fix_model`.
METHODS = ("bp", "elm", "psogsa", "epfpg", "knn", "multilateration")

FIX_MODEL_FORMAT_VERSION = 1


@dataclass(eq=False)
class FixModel:
    """A trained RSSI-to-position regressor and the covariance of its fixes.

    Attributes
    ----------
    method : str
        One of :data:`METHODS`.
    estimator : object
        Fitted regressor with ``predict(X (N, A)) -> (N, 2)``.
    cov : (2, 2) float64
        Covariance of the fix error (second moment of the held-out errors).
    fill_dbm : float
        Value that replaces "not heard" (NaN) before a learned regressor sees the readings.
    n_anchors : int
    holdout_rmse_m : float
        RMS position error on the held-out survey points.
    params : dict
        The parameters the estimator was built with.
    train_data : tuple (X (M, A), xy (M, 2)) or None
        The training set of a kNN model (what its file stores; kNN keeps no weights).
    """

    method: str
    estimator: object
    cov: np.ndarray
    fill_dbm: float
    n_anchors: int
    holdout_rmse_m: float = float("nan")
    params: dict = field(default_factory=dict)
    train_data: tuple[np.ndarray, np.ndarray] | None = None

    def fixes(self, rssi_dbm) -> tuple[np.ndarray, np.ndarray]:
        """Position fixes of readings ``(N, A)`` (NaN = not heard).

        Returns
        -------
        xy : (N, 2) float64
            Positions (NaN rows where there is no fix).
        ok : (N,) bool
            Whether a sample gave a fix: at least one anchor heard (three for
            multilateration).
        """
        R = np.asarray(rssi_dbm, dtype=np.float64)
        if R.ndim == 1:
            R = R[None]
        if R.shape[1] != self.n_anchors:
            raise InputError(
                f"RSSI readings have {R.shape[1]} anchors, the {self.method} model {self.n_anchors}"
            )
        heard = np.isfinite(R)
        out = np.full((R.shape[0], 2), np.nan)
        if self.method == "multilateration":
            ok = self.estimator.positions_ok(R)
            if np.any(ok):
                out[ok] = self.estimator.predict(R[ok])
            return out, ok
        ok = heard.any(axis=1)
        if np.any(ok):
            X = np.where(heard[ok], R[ok], self.fill_dbm)
            predict = getattr(self.estimator, "_predict_unchecked", self.estimator.predict)
            out[ok] = np.asarray(predict(X), dtype=np.float64).reshape(-1, 2)
        return out, ok


# ---------------------------------------------------------------------------------------
# training


def _estimator(method: str, params: dict, anchors, random_state: int):
    from rssi.bp import BPRegressor
    from rssi.conventional import MultilaterationRegressor, knn_fingerprinting
    from rssi.elm import ELMRegressor
    from rssi.epfpg import EPFPGRegressor
    from rssi.psogsa import PSOGSARegressor

    p = dict(params)
    try:
        if method == "bp":
            return BPRegressor(random_state=random_state, **p)
        if method == "elm":
            return ELMRegressor(random_state=random_state, **p)
        if method == "psogsa":
            return PSOGSARegressor(random_state=random_state, **p)
        if method == "epfpg":
            return EPFPGRegressor(random_state=random_state, **p)
        if method == "knn":
            return knn_fingerprinting(**p)
        if method == "multilateration":
            if anchors is None:
                raise ConfigError("rssi-multilateration needs the anchor positions (anchors)")
            return MultilaterationRegressor(anchors=np.asarray(anchors, float), **p)
    except TypeError as exc:
        raise ConfigError(f"rssi-{method}: {exc}") from None
    raise ConfigError(f"unknown RSSI method {method!r}; expected one of {METHODS}")


def _check_survey(survey, anchors) -> tuple[np.ndarray, np.ndarray]:
    try:
        xy, rssi = survey
        xy = np.asarray(xy, dtype=np.float64)
        rssi = np.asarray(rssi, dtype=np.float64)
    except (TypeError, ValueError):
        raise InputError("survey: expected a tuple (xy (S, 2), rssi_dbm (S, A))") from None
    if xy.ndim != 2 or xy.shape[1] != 2 or rssi.ndim != 2 or rssi.shape[0] != xy.shape[0]:
        raise InputError(
            f"survey: expected xy (S, 2) and rssi (S, A), got {xy.shape}, {rssi.shape}"
        )
    if not np.all(np.isfinite(xy)):
        raise InputError("survey: xy must be finite")
    if anchors is not None and np.shape(anchors)[0] != rssi.shape[1]:
        raise InputError(f"survey: {rssi.shape[1]} RSSI columns but {np.shape(anchors)[0]} anchors")
    if xy.shape[0] < 10:
        raise InputError(f"survey: at least 10 points are needed, got {xy.shape[0]}")
    return xy, rssi


def train_fix_model(
    method: str,
    survey,
    *,
    anchors=None,
    params: dict | None = None,
    fill_dbm: float = -100.0,
    holdout_fraction: float = 0.2,
    random_state: int = 0,
) -> FixModel:
    """Train an RSSI-to-position regressor on a survey and estimate its fix covariance.

    Parameters
    ----------
    method : str
        One of :data:`METHODS`.
    survey : tuple (xy (S, 2), rssi_dbm (S, A))
        Positions and readings (NaN = not heard).
    anchors : (A, 3) array_like, optional
        Needed by multilateration.
    params : dict, optional
        Parameters of the estimator (e.g. ``n_hidden`` for ELM / PSO-GSA / EP-FPG).
    fill_dbm : float
        Replaces NaN for the learned regressors.
    holdout_fraction : float
        Share of the survey held out (at random, from ``random_state``) to estimate the
        fix covariance; the regressor is trained on the rest.
    random_state : int

    Returns
    -------
    FixModel
    """
    if method not in METHODS:
        raise ConfigError(f"unknown RSSI method {method!r}; expected one of {METHODS}")
    if not (0.0 < float(holdout_fraction) < 1.0):
        raise ConfigError(f"holdout_fraction: must be in (0, 1), got {holdout_fraction!r}")
    xy, rssi = _check_survey(survey, anchors)
    params = dict(params or {})
    rng = np.random.default_rng(random_state)
    order = rng.permutation(len(xy))
    n_hold = max(1, round(float(holdout_fraction) * len(xy)))
    hold, train = order[:n_hold], order[n_hold:]
    est = _estimator(method, params, anchors, int(random_state))
    X = rssi if method == "multilateration" else np.where(np.isnan(rssi), fill_dbm, rssi)
    est.fit(X[train], xy[train])
    model = FixModel(
        method=method,
        estimator=est,
        cov=np.eye(2),
        fill_dbm=float(fill_dbm),
        n_anchors=rssi.shape[1],
        params=params,
        train_data=(X[train], xy[train]) if method == "knn" else None,
    )
    pred, ok = model.fixes(rssi[hold])
    if ok.sum() < 2:
        raise InputError(f"rssi-{method}: fewer than 2 held-out survey points give a fix")
    err = pred[ok] - xy[hold][ok]
    cov = err.T @ err / len(err)
    # a floor keeps the EKF from trusting a (lucky) perfect hold-out set absolutely
    cov = 0.5 * (cov + cov.T) + np.eye(2) * 1e-6
    model.cov = cov
    model.holdout_rmse_m = float(np.sqrt(np.mean(np.sum(err**2, axis=1))))
    return model


# Trained models by (method, parameters, survey): building a localizer again (a fresh
# instance in check_localizer, a second run of a study) reuses the model. Deterministic:
# the key holds everything training depends on, including random_state.
_CACHE: OrderedDict[str, FixModel] = OrderedDict()
_CACHE_SIZE = 16
_CACHE_LOCK = threading.Lock()


def _cache_key(method, survey, anchors, params, fill_dbm, holdout_fraction, random_state):
    h = hashlib.sha256()
    h.update(
        json.dumps(
            [method, params, float(fill_dbm), float(holdout_fraction), int(random_state)],
            sort_keys=True,
            default=str,
        ).encode()
    )
    for a in (*survey, anchors):
        if a is not None:
            a = np.ascontiguousarray(a, dtype=np.float64)
            h.update(str(a.shape).encode())
            h.update(a.tobytes())
    return h.hexdigest()


def _cached_model(method, survey, anchors, params, fill_dbm, holdout_fraction, random_state):
    xy, rssi = _check_survey(survey, anchors)
    key = _cache_key(method, (xy, rssi), anchors, params, fill_dbm, holdout_fraction, random_state)
    with _CACHE_LOCK:
        if key in _CACHE:
            _CACHE.move_to_end(key)
            return _CACHE[key]
    model = train_fix_model(
        method,
        (xy, rssi),
        anchors=anchors,
        params=params,
        fill_dbm=fill_dbm,
        holdout_fraction=holdout_fraction,
        random_state=random_state,
    )
    with _CACHE_LOCK:
        _CACHE[key] = model
        while len(_CACHE) > _CACHE_SIZE:
            _CACHE.popitem(last=False)
    return model


# ---------------------------------------------------------------------------------------
# model files


def save_fix_model(model: FixModel, path: str | os.PathLike) -> Path:
    """Write a :class:`FixModel` as ``.npz`` (arrays and a JSON header), atomically."""
    from sklearn.pipeline import Pipeline

    from rssi.network import NetworkEstimator, estimator_arrays

    header = {
        "format_version": FIX_MODEL_FORMAT_VERSION,
        "kind": "rssi-fix-model",
        "method": model.method,
        "fill_dbm": model.fill_dbm,
        "n_anchors": model.n_anchors,
        "holdout_rmse_m": model.holdout_rmse_m,
        "params": model.params,
    }
    arrays = {"fix_cov": np.asarray(model.cov, dtype=np.float64)}
    est = model.estimator
    if isinstance(est, NetworkEstimator):
        net_header, net_arrays = estimator_arrays(est)
        header["network"] = net_header
        arrays.update({f"net_{k}": v for k, v in net_arrays.items()})
    elif isinstance(est, Pipeline):  # kNN keeps no weights: store its training set
        knn = est.steps[-1][1]
        header["knn"] = {"n_neighbors": int(knn.n_neighbors), "weights": knn.weights}
        arrays.update(knn_X=model.train_data[0], knn_y=model.train_data[1])
    else:  # multilateration
        header["multilateration"] = {
            "p0_dbm": est.p0_dbm_,
            "exponent": est.exponent_,
            "receiver_height_m": float(est.receiver_height_m),
            "min_anchors": int(est.min_anchors),
            "not_heard_dbm": float(est.not_heard_dbm),
        }
        arrays.update(anchors=np.asarray(est.anchors, dtype=np.float64), mean_xy=est.train_mean_xy_)
    with atomic_path(path, suffix=".npz") as tmp:
        np.savez(tmp, header=np.asarray(json.dumps(header)), **arrays)
    return Path(path)


def load_fix_model(path: str | os.PathLike) -> FixModel:
    """Read a model written by :func:`save_fix_model` (no pickle is executed)."""
    from rssi.conventional import MultilaterationRegressor, knn_fingerprinting
    from rssi.network import estimator_from_arrays

    path = Path(path)
    try:
        data = np.load(path, allow_pickle=False)
    except FileNotFoundError:
        raise DatasetFormatError("no such model file", path=path) from None
    except (OSError, ValueError) as exc:
        raise DatasetFormatError(f"not a readable .npz model ({exc})", path=path) from None
    with data:
        try:
            header = json.loads(str(data["header"]))
        except (KeyError, json.JSONDecodeError) as exc:
            raise DatasetFormatError(f"no JSON header ({exc})", path=path, field="header") from None
        if header.get("kind") != "rssi-fix-model":
            raise DatasetFormatError(
                f"not an RSSI fix model (kind {header.get('kind')!r})", path=path, field="header"
            )
        if header.get("format_version") != FIX_MODEL_FORMAT_VERSION:
            raise DatasetFormatError(
                f"format version {header.get('format_version')!r}, this reader knows "
                f"{FIX_MODEL_FORMAT_VERSION}",
                path=path,
                field="header",
            )
        method = header.get("method")
        train_data = None
        try:
            if method in ("bp", "elm", "psogsa", "epfpg"):
                net = {k[4:]: data[k] for k in data.files if k.startswith("net_")}
                est = estimator_from_arrays(header["network"], net, path=path)
            elif method == "knn":
                train_data = (np.asarray(data["knn_X"]), np.asarray(data["knn_y"]))
                # refitting a kNN (and its scaler) on the stored set rebuilds it exactly
                est = knn_fingerprinting(**header["knn"]).fit(*train_data)
            elif method == "multilateration":
                m = header["multilateration"]
                est = MultilaterationRegressor(
                    anchors=data["anchors"],
                    p0_dbm=m["p0_dbm"],
                    exponent=m["exponent"],
                    fit_path_loss=False,
                    receiver_height_m=m["receiver_height_m"],
                    min_anchors=m["min_anchors"],
                    not_heard_dbm=m["not_heard_dbm"],
                )
                est.p0_dbm_, est.exponent_ = float(m["p0_dbm"]), float(m["exponent"])
                est.train_mean_xy_ = np.asarray(data["mean_xy"], dtype=np.float64)
                est.n_features_in_ = len(est.anchors)
            else:
                raise DatasetFormatError(
                    f"unknown method {method!r}", path=path, field="header.method"
                )
            cov = np.asarray(data["fix_cov"], dtype=np.float64)
        except KeyError as exc:
            raise DatasetFormatError(f"missing entry {exc}", path=path) from None
    if cov.shape != (2, 2) or not np.all(np.isfinite(cov)):
        raise DatasetFormatError(
            "fix_cov must be a finite (2, 2) array", path=path, field="fix_cov"
        )
    return FixModel(
        method=method,
        estimator=est,
        cov=cov,
        fill_dbm=float(header["fill_dbm"]),
        n_anchors=int(header["n_anchors"]),
        holdout_rmse_m=float(header.get("holdout_rmse_m", float("nan"))),
        params=dict(header.get("params", {})),
        train_data=train_data,
    )


# ---------------------------------------------------------------------------------------
# the localizer


def _as_noise(noise) -> SensorNoise:
    if noise is None:
        return SensorNoise()
    if isinstance(noise, SensorNoise):
        return noise
    if isinstance(noise, dict):
        try:
            return SensorNoise(**noise)
        except TypeError as exc:
            raise ConfigError(f"noise: {exc}") from None
    raise ConfigError(f"noise: expected a SensorNoise or a table of its fields, got {noise!r}")


class RSSILocalizer:
    """RSSI position fixes fused with wheel odometry in an EKF over ``x, y, yaw``.

    Parameters
    ----------
    method : str
        One of :data:`METHODS`.
    survey : tuple (xy (S, 2), rssi_dbm (S, A)), optional
        The world's fingerprint survey (passed by ``make_localizer(name, log=log)``).
    anchors : (A, 3) array_like, optional
        Anchor positions (needed by multilateration).
    noise : SensorNoise or dict, optional
        Odometry noise model of the prediction step.
    model_path : str, optional
        Load the fix model from this ``.npz`` instead of training on the survey.
    params : dict, optional
        Parameters of the estimator.
    fill_dbm, holdout_fraction, random_state
        See :func:`train_fix_model`.
    gate_probability : float
        Fixes whose innovation's Mahalanobis distance exceeds this chi-square (2 dof)
        quantile are rejected; 1 disables the gate.
    reacquire_after : int
        After this many consecutive rejected fixes the next one restarts the position (at
        the fix, with the fix covariance; yaw kept): a filter that has drifted away with a
        small covariance would otherwise reject every correct fix from then on.
    """

    uses_truth = False

    def __init__(
        self,
        method: str,
        *,
        survey=None,
        anchors=None,
        noise=None,
        model_path: str | os.PathLike | None = None,
        params: dict | None = None,
        fill_dbm: float = -100.0,
        holdout_fraction: float = 0.2,
        random_state: int = 0,
        gate_probability: float = 0.999,
        reacquire_after: int = 20,
    ) -> None:
        from scipy.stats import chi2

        if method not in METHODS:
            raise ConfigError(f"unknown RSSI method {method!r}; expected one of {METHODS}")
        self.name = f"rssi-{method}"
        self.method = method
        self.noise = _as_noise(noise)
        if not (0.0 < float(gate_probability) <= 1.0):
            raise ConfigError(f"gate_probability: must be in (0, 1], got {gate_probability!r}")
        self.gate_probability = float(gate_probability)
        if isinstance(reacquire_after, bool) or not isinstance(reacquire_after, int):
            raise ConfigError(f"reacquire_after: expected an integer, got {reacquire_after!r}")
        self.reacquire_after = max(1, reacquire_after)
        self._gate = np.inf if gate_probability >= 1.0 else float(chi2.ppf(gate_probability, 2))
        if model_path is not None:
            self.model = load_fix_model(model_path)
            if self.model.method != method:
                raise ConfigError(f"{self.name}: {model_path} holds a {self.model.method!r} model")
        elif survey is None:
            raise ConfigError(
                f"{self.name}: needs a fingerprint survey (the log has none) or a model_path"
            )
        else:
            self.model = _cached_model(
                method,
                survey,
                None if anchors is None else np.asarray(anchors, dtype=np.float64),
                dict(params or {}),
                float(fill_dbm),
                float(holdout_fraction),
                int(random_state),
            )
        self._init_filter(np.zeros(3), np.zeros((3, 3)))

    def _init_filter(self, x: np.ndarray, P: np.ndarray) -> None:
        from filterpy.kalman import ExtendedKalmanFilter

        self._ekf = ExtendedKalmanFilter(dim_x=3, dim_z=2)
        self._ekf.x = np.asarray(x, dtype=np.float64).reshape(3, 1)
        self._ekf.P = np.array(P, dtype=np.float64)
        self._ekf.R = self.model.cov.copy()
        self.n_fixes = 0
        self.n_rejected = 0
        self.n_reacquired = 0
        self._rejected_in_a_row = 0

    def save_model(self, path: str | os.PathLike) -> Path:
        """Write the trained fix model (see :func:`save_fix_model`)."""
        return save_fix_model(self.model, path)

    def reset(self, initial: PoseEstimate, *, seed: int | None = None) -> None:
        # the filter is deterministic; the seed fixed the training (random_state) already
        self._init_filter(initial.se2, initial.cov)

    def step(self, step: LogStep) -> PoseEstimate:
        ekf = self._ekf
        u = np.asarray(step.odom, dtype=np.float64)
        if np.any(u != 0.0):
            x = ekf.x[:, 0]
            J_x, J_u = se2_compose_jacobians(x, u)
            Q = self.noise.odom_cov(u)
            ekf.x = se2_compose(x, u).reshape(3, 1)
            P = J_x @ ekf.P @ J_x.T + J_u @ Q @ J_u.T
            ekf.P = 0.5 * (P + P.T)
        if step.rssi_dbm is not None:
            xy, ok = self.model.fixes(step.rssi_dbm)
            if ok[0]:
                self._update(xy[0])
        x = ekf.x[:, 0]
        return PoseEstimate.from_se2(x, 0.5 * (ekf.P + ekf.P.T))

    def _update(self, z: np.ndarray) -> None:
        ekf = self._ekf
        H = np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
        innov = z - ekf.x[:2, 0]
        S = H @ ekf.P @ H.T + ekf.R
        gated = float(innov @ np.linalg.solve(S, innov)) > self._gate
        if gated and self._rejected_in_a_row < self.reacquire_after:
            self.n_rejected += 1
            self._rejected_in_a_row += 1
            return
        self._rejected_in_a_row = 0
        if gated:
            # lost: restart the position at the fix with the fix's covariance (an update
            # would hardly move a filter whose small covariance caused the rejections)
            ekf.x[:2, 0] = z
            P = ekf.P.copy()
            P[:2, :] = 0.0
            P[:, :2] = 0.0
            P[:2, :2] = ekf.R
            ekf.P = P
            self.n_fixes += 1
            self.n_reacquired += 1
            return
        ekf.update(z.reshape(2, 1), HJacobian=lambda x: H, Hx=lambda x: H @ x, R=ekf.R)
        ekf.x[2, 0] = wrap_angle(ekf.x[2, 0])
        ekf.P = 0.5 * (ekf.P + ekf.P.T)
        self.n_fixes += 1

    def finalize(self):
        return None

    def get_params(self) -> dict:
        return {
            "method": self.method,
            "params": self.model.params,
            "fill_dbm": self.model.fill_dbm,
            "gate_probability": self.gate_probability,
            "reacquire_after": self.reacquire_after,
        }


# ---------------------------------------------------------------------------------------
# registered factories (keyword parameters only, TOML-friendly values)


def _common(survey, anchors, noise, model_path, fill_dbm, holdout_fraction, random_state, gate):
    return {
        "survey": survey,
        "anchors": anchors,
        "noise": noise,
        "model_path": model_path,
        "fill_dbm": fill_dbm,
        "holdout_fraction": holdout_fraction,
        "random_state": random_state,
        "gate_probability": gate,
    }


def rssi_bp(
    *,
    survey=None,
    anchors=None,
    noise=None,
    model_path: str | None = None,
    hidden_layer_sizes=(32,),
    activation: str = "tanh",
    max_iter: int = 100,
    batch_size: int = 64,
    learning_rate_init: float = 0.01,
    alpha: float = 1e-4,
    fill_dbm: float = -100.0,
    holdout_fraction: float = 0.2,
    random_state: int = 0,
    gate_probability: float = 0.999,
) -> RSSILocalizer:
    """RSSI fixes from a back-propagation network, fused with odometry (EKF)."""
    params = {
        "hidden_layer_sizes": tuple(int(h) for h in np.atleast_1d(hidden_layer_sizes)),
        "activation": activation,
        "max_iter": max_iter,
        "batch_size": batch_size,
        "learning_rate_init": learning_rate_init,
        "alpha": alpha,
    }
    common = _common(
        survey,
        anchors,
        noise,
        model_path,
        fill_dbm,
        holdout_fraction,
        random_state,
        gate_probability,
    )
    return RSSILocalizer("bp", params=params, **common)


def rssi_elm(
    *,
    survey=None,
    anchors=None,
    noise=None,
    model_path: str | None = None,
    n_hidden: int = 100,
    activation: str = "logistic",
    alpha: float = 1e-3,
    fill_dbm: float = -100.0,
    holdout_fraction: float = 0.2,
    random_state: int = 0,
    gate_probability: float = 0.999,
) -> RSSILocalizer:
    """RSSI fixes from an Extreme Learning Machine, fused with odometry (EKF)."""
    params = {"n_hidden": n_hidden, "activation": activation, "alpha": alpha}
    common = _common(
        survey,
        anchors,
        noise,
        model_path,
        fill_dbm,
        holdout_fraction,
        random_state,
        gate_probability,
    )
    return RSSILocalizer("elm", params=params, **common)


def rssi_psogsa(
    *,
    survey=None,
    anchors=None,
    noise=None,
    model_path: str | None = None,
    n_hidden: int = 20,
    activation: str = "logistic",
    n_particles: int = 100,
    max_iter: int = 200,
    fill_dbm: float = -100.0,
    holdout_fraction: float = 0.2,
    random_state: int = 0,
    gate_probability: float = 0.999,
) -> RSSILocalizer:
    """RSSI fixes from a PSO-GSA (FPG) trained network, fused with odometry (EKF)."""
    params = {
        "n_hidden": n_hidden,
        "activation": activation,
        "n_particles": n_particles,
        "max_iter": max_iter,
    }
    common = _common(
        survey,
        anchors,
        noise,
        model_path,
        fill_dbm,
        holdout_fraction,
        random_state,
        gate_probability,
    )
    return RSSILocalizer("psogsa", params=params, **common)


def rssi_epfpg(
    *,
    survey=None,
    anchors=None,
    noise=None,
    model_path: str | None = None,
    n_hidden: int = 20,
    activation: str = "logistic",
    n_particles: int = 100,
    max_iter: int = 200,
    n_elm: int = 10,
    elm_alpha: float = 1e-6,
    l2: float = 0.0,
    alpha: float = 20.0,
    fill_dbm: float = -100.0,
    holdout_fraction: float = 0.2,
    random_state: int = 0,
    gate_probability: float = 0.999,
) -> RSSILocalizer:
    """RSSI fixes from an EP-FPG (ELM-seeded PSO-GSA) network, fused with odometry (EKF)."""
    params = {
        "n_hidden": n_hidden,
        "activation": activation,
        "n_particles": n_particles,
        "max_iter": max_iter,
        "n_elm": n_elm,
        "elm_alpha": elm_alpha,
        # the localizer's fix model keeps the thesis' plain MSE fitness and the authors'
        # gravity decay (EPFPGRegressor's default weight decay and alpha, chosen for the
        # UCI classification benchmark, are not used)
        "l2": l2,
        "alpha": alpha,
    }
    common = _common(
        survey,
        anchors,
        noise,
        model_path,
        fill_dbm,
        holdout_fraction,
        random_state,
        gate_probability,
    )
    return RSSILocalizer("epfpg", params=params, **common)


def rssi_knn(
    *,
    survey=None,
    anchors=None,
    noise=None,
    model_path: str | None = None,
    n_neighbors: int = 5,
    weights: str = "distance",
    fill_dbm: float = -100.0,
    holdout_fraction: float = 0.2,
    random_state: int = 0,
    gate_probability: float = 0.999,
) -> RSSILocalizer:
    """RSSI fixes by k-nearest-neighbour fingerprinting, fused with odometry (EKF)."""
    params = {"n_neighbors": n_neighbors, "weights": weights}
    common = _common(
        survey,
        anchors,
        noise,
        model_path,
        fill_dbm,
        holdout_fraction,
        random_state,
        gate_probability,
    )
    return RSSILocalizer("knn", params=params, **common)


def rssi_multilateration(
    *,
    survey=None,
    anchors=None,
    noise=None,
    model_path: str | None = None,
    p0_dbm: float = -40.0,
    exponent: float = 2.5,
    fit_path_loss: bool = True,
    min_anchors: int = 3,
    holdout_fraction: float = 0.2,
    random_state: int = 0,
    gate_probability: float = 0.999,
) -> RSSILocalizer:
    """RSSI fixes by path-loss multilateration (least squares), fused with odometry (EKF)."""
    params = {
        "p0_dbm": p0_dbm,
        "exponent": exponent,
        "fit_path_loss": fit_path_loss,
        "min_anchors": min_anchors,
    }
    common = _common(
        survey,
        anchors,
        noise,
        model_path,
        -100.0,
        holdout_fraction,
        random_state,
        gate_probability,
    )
    return RSSILocalizer("multilateration", params=params, **common)
