"""Extreme Learning Machine (Huang et al. 2006): random hidden layer, one-step output layer.

The hidden weights and biases are drawn uniformly from ``[-weight_scale, weight_scale]``
and never trained; the output layer is the least-squares solution of ``H beta = T``
(thesis Eq. 4.14, ``beta = H^+ T`` with the Moore-Penrose pseudo-inverse), optionally
ridge-regularised: ``beta = (H^T H + alpha I)^-1 H^T T``. The output bias is the
unregularised intercept (the columns of ``H`` and ``T`` are centred first), so that an ELM
is exactly a one-hidden-layer network of :mod:`rssi.network` and can seed EP-FPG's swarm.
"""

from __future__ import annotations

import numpy as np
import scipy.linalg
from sklearn.base import ClassifierMixin, RegressorMixin

from rssi.network import (
    ACTIVATIONS,
    Layout,
    NetworkEstimator,
    ProbaMixin,
    _check_choice,
    _check_float,
    _check_int,
)

__all__ = ["ELMClassifier", "ELMRegressor", "elm_hidden", "elm_output_layer"]


def elm_hidden(n_features: int, n_hidden: int, weight_scale: float, rng: np.random.Generator):
    """Random hidden layer ``W (F, h)``, ``b (h,)``, uniform in ``[-scale, scale]``."""
    W = rng.uniform(-weight_scale, weight_scale, size=(n_features, n_hidden))
    b = rng.uniform(-weight_scale, weight_scale, size=n_hidden)
    return W, b


def elm_output_layer(H: np.ndarray, T: np.ndarray, alpha: float):
    """Least-squares output layer ``beta (h, K)``, ``bias (K,)`` with ``H beta + bias ~= T``.

    Parameters
    ----------
    H : (N, h) float64
        Hidden-layer activations.
    T : (N, K) float64
        Targets.
    alpha : float
        Ridge penalty on ``beta``; 0 gives the minimum-norm least-squares solution
        (the pseudo-inverse of Eq. 4.14).
    """
    h_mean = H.mean(axis=0)
    t_mean = T.mean(axis=0)
    Hc = H - h_mean
    Tc = T - t_mean
    if alpha > 0:
        A = Hc.T @ Hc
        A[np.diag_indices_from(A)] += alpha
        beta = scipy.linalg.solve(A, Hc.T @ Tc, assume_a="pos")
    else:
        # lstsq (SVD) is the pseudo-inverse solution, without forming H^+ explicitly
        beta = scipy.linalg.lstsq(Hc, Tc, lapack_driver="gelsd")[0]
    return beta, t_mean - h_mean @ beta


class _ELMBase(NetworkEstimator):
    def __init__(
        self,
        n_hidden: int = 100,
        activation: str = "logistic",
        alpha: float = 1e-6,
        weight_scale: float = 1.0,
        random_state=None,
    ):
        self.n_hidden = n_hidden
        self.activation = activation
        self.alpha = alpha
        self.weight_scale = weight_scale
        self.random_state = random_state

    def _validate_hyperparameters(self) -> None:
        _check_int(self, "n_hidden", 1)
        _check_choice(self, "activation", ACTIVATIONS)
        _check_float(self, "alpha", 0.0)
        _check_float(self, "weight_scale", 0.0, strict=True)

    def _train(self, Xs, T, rng, monitor):
        W, b = elm_hidden(Xs.shape[1], self.n_hidden, float(self.weight_scale), rng)
        H = ACTIVATIONS[self.activation](Xs @ W + b)
        beta, bias = elm_output_layer(H, T, float(self.alpha))
        layout = Layout((Xs.shape[1], self.n_hidden, T.shape[1]))
        theta = layout.pack([(W, b), (beta, bias)])
        resid = H @ beta + bias - T
        monitor(layout, theta)
        return layout, theta, {"loss": [float(np.mean(resid**2))], "n_evals": [1]}


class ELMClassifier(ProbaMixin, ClassifierMixin, _ELMBase):
    """ELM classifier: one-hot targets fitted by least squares, class = arg-max output.

    Parameters
    ----------
    n_hidden : int
        Hidden neurons (random, fixed).
    activation : {"logistic", "tanh", "relu", "identity"}
    alpha : float
        Ridge penalty on the output weights (0: pseudo-inverse).
    weight_scale : float
        Hidden weights and biases are uniform in ``[-weight_scale, weight_scale]`` (the
        inputs are standardised).
    random_state : int, RandomState or None

    Attributes
    ----------
    See :class:`~rssi.network.NetworkEstimator`; ``loss_curve_`` has one entry, the training
    MSE against the one-hot targets.
    """


class ELMRegressor(RegressorMixin, _ELMBase):
    """ELM regressor (standardised targets fitted by least squares); parameters as ELMClassifier."""
