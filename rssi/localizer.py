"""RSSI localizers: position fixes from a fingerprint regressor, fused with odometry in an EKF.

The fixes come from a :class:`~rssi.fixes.FixModel`, trained on the world's fingerprint
survey (``SensorLog.survey_xy`` / ``survey_rssi_dbm``; see :func:`~rssi.fixes.train_fix_model`,
cached by :mod:`rssi.cache`) or loaded from a saved model (:mod:`rssi.model_files`). At run
time an extended Kalman filter over ``x, y, yaw`` (filterpy's
:class:`~filterpy.kalman.ExtendedKalmanFilter`) predicts with the odometry (covariance from
the log's :class:`~locmap.sensorlog.SensorNoise`) and updates with every fix that passes a
chi-square gate on its innovation. The fix carries no heading, but the motion model
correlates position and yaw, so the updates correct the yaw too: the localizer gives a full
planar pose.

Registered names (entry points ``locmap.localizers``): ``rssi-bp``, ``rssi-elm``,
``rssi-psogsa``, ``rssi-epfpg``, ``rssi-knn``, ``rssi-multilateration``: one factory per
method of :data:`~rssi.methods.RSSI_METHODS` that has a localizer, built by
:func:`localizer_factory` from the method's registered parameters. Training is
deterministic given ``random_state``.
"""

from __future__ import annotations

import inspect
import numbers
import os
from collections.abc import Callable
from pathlib import Path

import numpy as np

from locmap.errors import ConfigError
from locmap.geometry import se2_compose, se2_compose_jacobians, wrap_angle
from locmap.localization import LogStep, PoseEstimate
from locmap.outputs import check_seed
from locmap.sensorlog import as_noise
from rssi.cache import cached_fix_model
from rssi.methods import RSSI_METHODS, check_method_params, method_names
from rssi.model_files import load_fix_model, save_fix_model

__all__ = [
    "RSSILocalizer",
    "localizer_factory",
    "rssi_bp",
    "rssi_elm",
    "rssi_epfpg",
    "rssi_knn",
    "rssi_multilateration",
    "rssi_psogsa",
]


class RSSILocalizer:
    """RSSI position fixes fused with wheel odometry in an EKF over ``x, y, yaw``.

    Parameters
    ----------
    method : str
        A method of :data:`~rssi.methods.RSSI_METHODS` with a localizer.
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
        See :func:`~rssi.fixes.train_fix_model`.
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

        methods = method_names("localizer")
        if method not in methods:
            raise ConfigError(f"unknown RSSI method {method!r}; expected one of {methods}")
        self.name = f"rssi-{method}"
        self.method = method
        self.noise = as_noise(noise)
        # every setting and (when it will train) the estimator's parameters fail here,
        # before the survey is even looked at
        random_state = _check_settings(
            method,
            dict(params or {}),
            fill_dbm=fill_dbm,
            holdout_fraction=holdout_fraction,
            random_state=random_state,
            gate_probability=gate_probability,
            train=model_path is None,
        )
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
            self.model = cached_fix_model(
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
        """Write the trained fix model (see :func:`~rssi.model_files.save_fix_model`)."""
        return save_fix_model(self.model, path)

    def reset(self, initial: PoseEstimate, *, seed: int | None = None) -> None:
        """Restart the filter at ``initial`` (the fix model is kept)."""
        # the filter is deterministic; the seed fixed the training (random_state) already
        self._init_filter(initial.se2, initial.cov)

    def step(self, step: LogStep) -> PoseEstimate:
        """Predict with the step's odometry, then update with its RSSI fix (if it passes)."""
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
        """None: a filter has no refined trajectory."""
        return None

    def get_params(self) -> dict:
        """The method, the estimator's parameters and the filter's settings."""
        return {
            "method": self.method,
            "params": self.model.params,
            "fill_dbm": self.model.fill_dbm,
            "gate_probability": self.gate_probability,
            "reacquire_after": self.reacquire_after,
        }


def _check_settings(
    method: str,
    params: dict,
    *,
    fill_dbm,
    holdout_fraction,
    random_state,
    gate_probability,
    train: bool = True,
) -> int:
    """Check a localizer's settings (and its estimator's parameters when it will train).

    Returns the seed as an int; raises ConfigError naming the bad value, without training.
    """
    name = f"rssi-{method}"
    g = gate_probability
    if isinstance(g, bool) or not isinstance(g, numbers.Real) or not 0.0 < float(g) <= 1.0:
        raise ConfigError(f"{name} gate_probability: must be in (0, 1], got {g!r}")
    seed = check_seed(random_state, name=f"{name} random_state")
    for field, value in (("fill_dbm", fill_dbm), ("holdout_fraction", holdout_fraction)):
        if isinstance(value, bool) or not isinstance(value, numbers.Real) or not np.isfinite(value):
            raise ConfigError(f"{name} {field}: expected a finite number, got {value!r}")
    if not 0.0 < float(holdout_fraction) < 1.0:
        raise ConfigError(f"{name} holdout_fraction: must be in (0, 1), got {holdout_fraction!r}")
    if train:
        try:
            check_method_params(method, params, random_state=seed)
        except ConfigError as exc:
            raise ConfigError(f"{name}: {exc}") from None
    return seed


# ---------------------------------------------------------------------------------------
# registered factories (keyword parameters only, TOML-friendly values)

_HEAD = (("survey", None), ("anchors", None), ("noise", None), ("model_path", None))
_TAIL = (("holdout_fraction", 0.2), ("random_state", 0), ("gate_probability", 0.999))
_FILL = ("fill_dbm", -100.0)

_FACTORY_DOC = """

Parameters
----------
survey, anchors, noise, model_path, fill_dbm, holdout_fraction, random_state, gate_probability
    See :class:`RSSILocalizer` (``fill_dbm`` only where the method fills "not heard").
{names}
    The estimator's parameters (the signature holds their defaults).

Returns
-------
RSSILocalizer
"""


def localizer_factory(method: str) -> Callable[..., RSSILocalizer]:
    """The ``rssi-<method>`` factory: keyword parameters from the method's registry entry.

    The factory's signature (what :func:`locmap.localization.make_localizer` checks and
    fills from the log) is the common localizer parameters around the estimator parameters
    that :func:`~rssi.methods.register_method` gave as ``localizer``; its docstring's first
    line is the registered ``localizer_summary``.

    Raises
    ------
    ConfigError
        The method has no localizer.
    """
    meta = RSSI_METHODS.metadata(method)
    estimator_defaults = meta.get("localizer")
    if estimator_defaults is None:
        raise ConfigError(f"RSSI method {method!r} has no localizer")
    fill = meta["fill"]
    hook = meta.get("localizer_hook")
    fields = (*_HEAD, *estimator_defaults.items(), *((_FILL,) if fill else ()), *_TAIL)
    signature = inspect.Signature(
        [inspect.Parameter(n, inspect.Parameter.KEYWORD_ONLY, default=d) for n, d in fields]
    )

    def arguments(kwargs: dict) -> tuple[dict, dict]:
        try:
            bound = signature.bind(**kwargs)
        except TypeError as exc:
            raise ConfigError(f"rssi-{method}: {exc}") from None
        bound.apply_defaults()
        a = bound.arguments
        params = {name: a[name] for name in estimator_defaults}
        return a, (hook(params) if hook is not None else params)

    def check_params(**kwargs) -> None:
        """Check the parameters without training (ConfigError naming the bad one)."""
        a, params = arguments(kwargs)
        _check_settings(
            method,
            params,
            fill_dbm=a["fill_dbm"] if fill else _FILL[1],
            holdout_fraction=a["holdout_fraction"],
            random_state=a["random_state"],
            gate_probability=a["gate_probability"],
            train=a["model_path"] is None,
        )

    def factory(**kwargs) -> RSSILocalizer:
        a, params = arguments(kwargs)
        return RSSILocalizer(
            method,
            params=params,
            survey=a["survey"],
            anchors=a["anchors"],
            noise=a["noise"],
            model_path=a["model_path"],
            fill_dbm=a["fill_dbm"] if fill else _FILL[1],
            holdout_fraction=a["holdout_fraction"],
            random_state=a["random_state"],
            gate_probability=a["gate_probability"],
        )

    factory.__signature__ = signature
    factory.__name__ = factory.__qualname__ = f"rssi_{method}"
    factory.__module__ = __name__
    factory.family = "rssi"  # the line of a study's plots (locmap.localization.localizer_family)
    factory.check_params = check_params  # what a study checks before any work
    factory.__doc__ = (meta.get("localizer_summary") or f"RSSI fixes by {method}.") + (
        _FACTORY_DOC.format(names=", ".join(estimator_defaults))
    )
    return factory


rssi_bp = localizer_factory("bp")
rssi_elm = localizer_factory("elm")
rssi_psogsa = localizer_factory("psogsa")
rssi_epfpg = localizer_factory("epfpg")
rssi_knn = localizer_factory("knn")
rssi_multilateration = localizer_factory("multilateration")
