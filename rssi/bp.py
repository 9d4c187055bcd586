"""Feed-forward networks trained by back-propagation (BP): scikit-learn's MLP, epoch by epoch.

The reference method of the thesis' comparison. scikit-learn's
:class:`~sklearn.neural_network.MLPClassifier` / :class:`~sklearn.neural_network.MLPRegressor`
do the back-propagation (Adam or SGD with momentum, mini-batches, L2 penalty ``alpha``);
this wrapper runs them one epoch at a time (``partial_fit``) so that it can record the
per-epoch history and the ``eval_set`` curve like the other estimators, and copies the
weights into the shared :mod:`rssi.network` structure.

Classifiers minimise the softmax cross-entropy by default; ``loss="mse"`` fits the one-hot
targets with the squared error, as ELM and PSO-GSA do. A binary MLPClassifier has a single
logistic output ``z``; it is stored as the two logits ``(0, z)``, whose softmax is the same
probability, so every classifier here has one output per class.

(A torch version was measured first: on this shared 2-core machine its first fit cost
10 s of lazy initialisation and its OpenMP threads slowed these tiny networks 30-fold under
load; scikit-learn's numpy MLP has neither problem.)
"""

from __future__ import annotations

import numbers
import warnings

import numpy as np
from sklearn.base import ClassifierMixin, RegressorMixin

from locmap.errors import ConfigError
from rssi.network import (
    Layout,
    NetworkEstimator,
    ProbaMixin,
    _check_choice,
    _check_float,
    _check_int,
)

__all__ = ["BPClassifier", "BPRegressor"]

_ACTIVATIONS = ("logistic", "tanh", "relu", "identity")


class _BPBase(NetworkEstimator):
    _default_loss = "mse"

    def __init__(
        self,
        hidden_layer_sizes=(20,),
        activation: str = "tanh",
        solver: str = "adam",
        learning_rate_init: float = 0.01,
        max_iter: int = 300,
        batch_size: int | None = 64,
        alpha: float = 1e-4,
        momentum: float = 0.9,
        loss: str = "auto",
        random_state=None,
    ):
        self.hidden_layer_sizes = hidden_layer_sizes
        self.activation = activation
        self.solver = solver
        self.learning_rate_init = learning_rate_init
        self.max_iter = max_iter
        self.batch_size = batch_size
        self.alpha = alpha
        self.momentum = momentum
        self.loss = loss
        self.random_state = random_state

    def _validate_hyperparameters(self) -> None:
        hs = self.hidden_layer_sizes
        if isinstance(hs, numbers.Integral) and not isinstance(hs, bool):
            hs = (hs,)
        try:
            hs = tuple(hs)
        except TypeError:
            hs = None
        if (
            not hs
            or any(isinstance(h, bool) or not isinstance(h, numbers.Integral) for h in hs)
            or any(h < 1 for h in hs)
        ):
            raise ConfigError(
                f"{type(self).__name__}.hidden_layer_sizes: expected a non-empty sequence of "
                f"integers >= 1, got {self.hidden_layer_sizes!r}"
            )
        self._hidden = tuple(int(h) for h in hs)
        _check_choice(self, "activation", _ACTIVATIONS)
        _check_choice(self, "solver", {"adam", "sgd"})
        _check_float(self, "learning_rate_init", 0.0, strict=True)
        _check_int(self, "max_iter", 1)
        _check_int(self, "batch_size", 1, none_ok=True)
        _check_float(self, "alpha", 0.0)
        _check_float(self, "momentum", 0.0, 1.0)
        losses = {"auto", "mse", "cross_entropy"} if self._is_classifier() else {"auto", "mse"}
        _check_choice(self, "loss", losses)

    def _loss_name(self) -> str:
        return self._default_loss if self.loss == "auto" else self.loss

    def _train(self, Xs, T, rng, monitor):
        from sklearn.exceptions import ConvergenceWarning
        from sklearn.neural_network import MLPClassifier, MLPRegressor

        cross_entropy = self._loss_name() == "cross_entropy"
        n = Xs.shape[0]
        common = {
            "hidden_layer_sizes": self._hidden,
            "activation": self.activation,
            "solver": self.solver,
            "alpha": float(self.alpha),
            "batch_size": n if self.batch_size is None else min(int(self.batch_size), n),
            "learning_rate_init": float(self.learning_rate_init),
            "momentum": float(self.momentum),
            "shuffle": True,
            "random_state": int(rng.integers(0, 2**31 - 1)),
        }
        if cross_entropy:
            mlp = MLPClassifier(**common)
            target = np.argmax(T, axis=1)
            classes = np.arange(T.shape[1])
        else:
            mlp = MLPRegressor(**common)
            target = T if T.shape[1] > 1 else T[:, 0]
            classes = None
        layout = Layout((Xs.shape[1], *self._hidden, T.shape[1]))
        loss, evals = [], []
        with warnings.catch_warnings():
            # one epoch per partial_fit call never "converges"
            warnings.simplefilter("ignore", ConvergenceWarning)
            for epoch in range(int(self.max_iter)):
                if classes is not None:
                    mlp.partial_fit(Xs, target, classes=classes)
                else:
                    mlp.partial_fit(Xs, target)
                loss.append(float(mlp.loss_))
                evals.append(epoch + 1)
                monitor(layout, self._theta(layout, mlp))
        return layout, self._theta(layout, mlp), {"loss": loss, "n_evals": evals}

    @staticmethod
    def _theta(layout: Layout, mlp) -> np.ndarray:
        coefs = list(mlp.coefs_)
        icpts = [np.asarray(b).reshape(-1) for b in mlp.intercepts_]
        if coefs[-1].shape[1] == 1 and layout.sizes[-1] == 2:
            # binary MLPClassifier: logistic output z -> logits (0, z), same probabilities
            coefs[-1] = np.column_stack([np.zeros(coefs[-1].shape[0]), coefs[-1][:, 0]])
            icpts[-1] = np.array([0.0, icpts[-1][0]])
        return layout.pack(list(zip(coefs, icpts)))


_BP_DOC = """
    Parameters
    ----------
    hidden_layer_sizes : tuple of int
        Neurons of each hidden layer.
    activation : {"tanh", "logistic", "relu", "identity"}
    solver : {"adam", "sgd"}
        scikit-learn's Adam, or SGD with momentum.
    learning_rate_init : float
    max_iter : int
        Epochs (passes over the training set).
    batch_size : int or None
        Mini-batch size; None for full batches.
    alpha : float
        L2 penalty (scikit-learn's MLP convention).
    momentum : float
        SGD momentum.
    loss : {"auto", "cross_entropy", "mse"}
        Classifiers: "auto" is the cross-entropy; regressors always use "mse".
    random_state : int, RandomState or None

    Attributes
    ----------
    See :class:`~rssi.network.NetworkEstimator`. ``loss_curve_`` is scikit-learn's MLP loss
    after each epoch (log-loss, or half the squared error, plus the L2 penalty);
    ``n_evals_curve_`` counts epochs (one forward and backward pass over the data each).
"""


class BPClassifier(ProbaMixin, ClassifierMixin, _BPBase):  # noqa: D101 (__doc__ is assembled below)
    __doc__ = "Network classifier trained by back-propagation (scikit-learn MLP).\n" + _BP_DOC
    _default_loss = "cross_entropy"


class BPRegressor(RegressorMixin, _BPBase):  # noqa: D101 (__doc__ is assembled below)
    __doc__ = "Network regressor trained by back-propagation (scikit-learn MLP).\n" + _BP_DOC
