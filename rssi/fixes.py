"""RSSI position fixes: a trained fingerprint regressor and the covariance of its fixes.

A regressor (any method of :data:`~rssi.methods.RSSI_METHODS` with a localizer: BP, ELM,
PSO-GSA, EP-FPG, kNN or multilateration) is trained on a fingerprint survey. Part of the
survey (``holdout_fraction``) is held out; the second moment of the regressor's errors
there is the covariance of its position fixes (:class:`FixModel`), which the
:class:`~rssi.localizer.RSSILocalizer` fuses with odometry.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property

import numpy as np

from locmap.errors import ConfigError, InputError
from rssi.methods import RSSI_METHODS, method_names

__all__ = ["FixModel", "check_survey", "train_fix_model"]


@dataclass(eq=False)
class FixModel:
    """A trained RSSI-to-position regressor and the covariance of its fixes.

    Attributes
    ----------
    method : str
        A method of :data:`~rssi.methods.RSSI_METHODS` with a localizer.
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

    @cached_property
    def _raw_readings(self) -> bool:
        # the method takes the NaN readings itself and says which give a fix
        known = isinstance(self.method, str) and self.method in RSSI_METHODS
        return known and not RSSI_METHODS.metadata(self.method)["fill"]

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
        if self._raw_readings:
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


def _unknown_method(method) -> ConfigError:
    return ConfigError(
        f"unknown RSSI method {method!r}; expected one of {method_names('localizer')}"
    )


def _estimator(method: str, params: dict, anchors, random_state: int):
    """The unfitted regressor of ``method`` (as its registry entry says how to build it)."""
    if not (isinstance(method, str) and method in RSSI_METHODS):
        raise _unknown_method(method)
    meta = RSSI_METHODS.metadata(method)
    make = RSSI_METHODS.get(method)
    p = dict(params)
    try:
        if meta["needs_anchors"]:
            if anchors is None:
                raise ConfigError(f"rssi-{method} needs the anchor positions (anchors)")
            return make(anchors=np.asarray(anchors, float), **p)
        if meta["seeded"]:
            return make(random_state=random_state, **p)
        return make(**p)
    except TypeError as exc:
        raise ConfigError(f"rssi-{method}: {exc}") from None


def check_survey(survey, anchors) -> tuple[np.ndarray, np.ndarray]:
    """The survey as float64 ``xy (S, 2)`` and ``rssi (S, A)``, checked.

    Raises
    ------
    InputError
        Wrong shapes, non-finite positions, fewer than 10 points, or a number of RSSI
        columns that differs from the number of ``anchors``.
    """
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
        A method of :data:`~rssi.methods.RSSI_METHODS` with a localizer.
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
    if method not in method_names("localizer"):
        raise _unknown_method(method)
    if not (0.0 < float(holdout_fraction) < 1.0):
        raise ConfigError(f"holdout_fraction: must be in (0, 1), got {holdout_fraction!r}")
    xy, rssi = check_survey(survey, anchors)
    meta = RSSI_METHODS.metadata(method)
    params = dict(params or {})
    rng = np.random.default_rng(random_state)
    order = rng.permutation(len(xy))
    n_hold = max(1, round(float(holdout_fraction) * len(xy)))
    hold, train = order[:n_hold], order[n_hold:]
    est = _estimator(method, params, anchors, int(random_state))
    X = np.where(np.isnan(rssi), fill_dbm, rssi) if meta["fill"] else rssi
    est.fit(X[train], xy[train])
    model = FixModel(
        method=method,
        estimator=est,
        cov=np.eye(2),
        fill_dbm=float(fill_dbm),
        n_anchors=rssi.shape[1],
        params=params,
        train_data=(X[train], xy[train]) if meta["family"] == "knn" else None,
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
