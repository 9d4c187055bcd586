"""EP-FPG: PSO-GSA whose initial swarm holds Extreme Learning Machine solutions.

The thesis' method (section 4.2): ``n_elm`` particles of the initial swarm are replaced by
networks solved in one step by an ELM (random hidden layer, least-squares output layer,
Eq. 4.14); their initial velocities are damped so that the swarm does not throw the good
solutions away in its first moves. The rest of the swarm and the PSO-GSA update are those
of :mod:`rssi.psogsa`. Because PSO-GSA keeps its global best, the trained network is never
worse (in training fitness) than the best ELM seed.

Defaults. The swarm settings (200 particles, ``G0 = 1``, ``c1 = c2 = 1``, inertia 0.9 -> 0.4,
10 ELM seeds with velocities damped by 0.1) are the authors' and the issue's. The decay of
the gravitational constant is slower than the authors' (``alpha = 2``, not 20; see below).
The network and the fitness differ from plain FPG's (20 logistic units, MSE):
classifiers minimise the softmax cross-entropy plus a weight decay ``l2 = 1`` (on
scikit-learn's MLP ``alpha`` scale) of a 10-unit tanh network. These were chosen on
training data only, by inner cross-validation within the outer training folds of the
UCI Wi-Fi benchmark (stratified 10-fold, seed 0):

- loss, activation and ``l2``: a 5-fold inner CV on each of the 10 outer training folds
  over {logistic, tanh} x {MSE, cross-entropy} x alpha in {0.1, 1, 3}, with a fully trained
  L-BFGS network of the same shape (scikit-learn's MLP) as a cheap stand-in for the swarm:
  tanh + cross-entropy won in 6 of the 10 outer folds, with alpha = 1 the most frequent;
- ``l2`` in {0.3, 1, 3} and ``elm_rescale`` on/off with EP-FPG itself, 3-fold inner CV on
  the training rows of outer folds 0 and 1 (inner accuracy 97.81 / 98.06 / 98.00 %;
  rescaled seeds 98.06 % against 97.83 %);
- ``max_iter = 3000``: the inner CV preferred it to 2000 (98.19 % against 98.06 %), and
  2000 iterations took 18-20 s on 1800 rows, so 3000 stay well under the 60 s budget;
  ``n_hidden = 10`` for time: 15 units (98.14 %) were within the inner CV's noise of 10
  at 1.5x the cost per iteration.
- ``alpha = 2``: with the authors' ``alpha = 20``, ``G = G0 exp(-alpha t / T)`` falls
  below 1 % of ``G0`` a quarter of the way through, the rest of the run is a gbest-only PSO,
  and the swarm stalls: on the outer training folds 0-3 its final fitness was 0.0535-0.0571,
  above that of a fully converged L-BFGS network of the same shape and objective
  (scikit-learn's MLP, 0.0489 on fold 0). With ``alpha`` in {2, 3, 5} the search keeps its
  gravitational exploration longer and reaches 0.0471-0.0492 (12-15 % lower on every fold
  checked) at the same cost. The choice rests on that training-fitness criterion, the
  search's own objective: the 3-fold inner CV on the training rows of outer folds 0-3 could
  not separate the settings (alpha 2: 98.28 %, 3: 98.25 %, 5: 98.24 %, 10: 98.17 %, 20:
  98.31 %; 0.1 point is 7 of its 7200 predictions). ``alpha = 2`` had the lowest fitness.
  Plain FPG (:mod:`rssi.psogsa`) keeps the authors' 20.

The ELM seeds are ridge-regularised (``elm_alpha = 1``), differ by their random hidden
layers, and solve the least-squares problem of Eq. 4.14 on the one-hot targets whatever the
fitness; with the cross-entropy, each seed's output layer is then scaled by the one factor
that minimises its fitness (``elm_rescale``). No output-layer refit follows the swarm: in
exploratory runs a least-squares (ELM-style) refit of the output layer on the best
particle's hidden layer lowered accuracy under the cross-entropy fitness.

Particle ``k < n_elm`` is the network of
``ELM*(n_hidden, activation, alpha=elm_alpha, weight_scale=init_range,
random_state=elm_random_states_[k])`` fitted on the same data, bit for bit, with its output
layer multiplied by ``elm_output_scale_[k]`` (1 for the MSE fitness; for the cross-entropy
the softmax temperature that minimises the seed's fitness, see ``elm_rescale``).
"""

from __future__ import annotations

import numpy as np
from sklearn.base import ClassifierMixin, RegressorMixin

from locmap.errors import ConfigError
from rssi.elm import elm_hidden, elm_output_layer
from rssi.network import ACTIVATIONS, Layout, ProbaMixin, _check_float, _check_int
from rssi.psogsa import _PARAMS_DOC, _PSOGSABase, swarm_fitness

__all__ = ["EPFPGClassifier", "EPFPGRegressor"]


class _EPFPGBase(_PSOGSABase):
    def __init__(
        self,
        n_hidden: int = 10,
        activation: str = "tanh",
        n_particles: int = 200,
        max_iter: int = 3000,
        g0: float = 1.0,
        alpha: float = 2.0,
        c1: float = 1.0,
        c2: float = 1.0,
        w_start: float = 0.9,
        w_end: float = 0.4,
        init_range: float = 1.0,
        velocity_init: float = 0.1,
        v_max: float | None = None,
        swarm_dtype: str = "float32",
        fitness: str = "auto",
        l2: float = 1.0,
        n_elm: int = 10,
        elm_alpha: float = 1.0,
        elm_velocity_damping: float = 0.1,
        elm_rescale: bool = True,
        random_state=None,
    ):
        super().__init__(
            n_hidden=n_hidden,
            activation=activation,
            n_particles=n_particles,
            max_iter=max_iter,
            g0=g0,
            alpha=alpha,
            c1=c1,
            c2=c2,
            w_start=w_start,
            w_end=w_end,
            init_range=init_range,
            velocity_init=velocity_init,
            v_max=v_max,
            swarm_dtype=swarm_dtype,
            fitness=fitness,
            l2=l2,
            random_state=random_state,
        )
        self.n_elm = n_elm
        self.elm_alpha = elm_alpha
        self.elm_velocity_damping = elm_velocity_damping
        self.elm_rescale = elm_rescale

    def _validate_hyperparameters(self) -> None:
        super()._validate_hyperparameters()
        _check_int(self, "n_elm", 0)
        if self.n_elm > self.n_particles:
            raise _config_error(self, "n_elm", f"must be <= n_particles ({self.n_particles})")
        _check_float(self, "elm_alpha", 0.0)
        _check_float(self, "elm_velocity_damping", 0.0, 1.0)
        if not isinstance(self.elm_rescale, bool | np.bool_):
            raise _config_error(self, "elm_rescale", "must be True or False")

    def _initial_swarm(self, layout: Layout, Xs, T, rng):
        # ELM seeds first (their generators drawn from rng before anything else), so that
        # the k-th seed is reproducible with the public ELM estimator and its random_state.
        seeds = [int(s) for s in rng.integers(0, 2**31 - 1, size=self.n_elm)]
        X0, V0 = super()._initial_swarm(layout, Xs, T, rng)
        act = ACTIVATIONS[self.activation]
        rescale = self._fitness_name() == "cross_entropy" and bool(self.elm_rescale)
        elm_loss, scales = [], []
        for k, seed in enumerate(seeds):
            W, b = elm_hidden(
                Xs.shape[1], self.n_hidden, float(self.init_range), np.random.default_rng(seed)
            )
            H = act(Xs @ W + b)
            beta, bias = elm_output_layer(H, T, float(self.elm_alpha))
            if rescale:
                s = _fit_logit_scale(H @ beta + bias, T, beta, float(self.l2))
                beta, bias = s * beta, s * bias
                scales.append(s)
            X0[k] = layout.pack([(W, b), (beta, bias)])
            V0[k] *= self.elm_velocity_damping
            elm_loss.append(float(np.mean((H @ beta + bias - T) ** 2)))
        self.elm_random_states_ = seeds
        self.elm_output_scale_ = np.asarray(scales) if rescale else np.ones(len(seeds))
        if self._fitness_name() == "mse" and float(self.l2) == 0.0:
            # float64, independent of swarm_dtype: the seeds' least-squares residual
            self.elm_loss_ = np.asarray(elm_loss)
        else:
            self.elm_loss_ = swarm_fitness(
                layout, X0[: self.n_elm], Xs, T, self.activation,
                self._fitness_name(), float(self.l2), np.float64,
            )  # fmt: skip
        return X0, V0


def _fit_logit_scale(Z: np.ndarray, T: np.ndarray, beta: np.ndarray, l2: float) -> float:
    """The factor ``s > 0`` on an ELM's output layer that minimises the EP-FPG fitness.

    An ELM fits the one-hot targets by least squares, so its outputs ``Z (N, K)`` lie near
    0 and 1: as logits of a softmax they are far too flat, and its cross-entropy is no
    better than a random network's. ``s`` (a softmax temperature) is the minimiser of
    ``CE(s Z) + 0.5 l2 s^2 |beta|^2 / N``, a convex function of ``s``; the arg-max of the
    outputs, and with it every prediction of the ELM, is unchanged.
    """
    from scipy.optimize import minimize_scalar
    from scipy.special import logsumexp

    y = np.argmax(T, axis=1)
    z_true = Z[np.arange(len(y)), y]
    pen = 0.5 * l2 * float(np.sum(beta**2)) / len(y)

    def f(s):
        return float(np.mean(logsumexp(s * Z, axis=1) - s * z_true)) + pen * s * s

    res = minimize_scalar(f, bounds=(1e-3, 1e3), method="bounded", options={"xatol": 1e-6})
    return float(res.x) if f(res.x) < f(1.0) else 1.0


def _config_error(est, name: str, msg: str) -> ConfigError:
    return ConfigError(f"{type(est).__name__}.{name}: {msg}, got {getattr(est, name)!r}")


_EP_DOC = (
    _PARAMS_DOC.split("    random_state")[0]
    + """    n_elm : int
        Particles of the initial swarm replaced by ELM solutions (0 gives plain FPG with
        the same network and fitness).
    elm_alpha : float
        Ridge penalty of the ELM output layers (0: pseudo-inverse).
    elm_velocity_damping : float
        Factor in [0, 1] on the initial velocities of the ELM particles.
    elm_rescale : bool
        With the cross-entropy fitness, multiply each ELM seed's output layer by the factor
        that minimises its fitness (a softmax temperature, fitted in one dimension; the
        seed's predictions are unchanged). Without it the least-squares outputs, near 0
        and 1, are too flat a softmax to beat random particles in cross-entropy.
    random_state : int, RandomState or None

    Attributes
    ----------
    See :class:`~rssi.psogsa.PSOGSAClassifier`; also ``elm_random_states_`` (n_elm,) the
    seeds of the ELM particles, ``elm_output_scale_`` (n_elm,) the factors on their output
    layers (ones unless ``elm_rescale`` applies) and ``elm_loss_`` (n_elm,) their fitness
    (float64; the training MSE for ``fitness="mse"``, ``l2=0``).

    Notes
    -----
    EP-FPG's defaults differ from :class:`~rssi.psogsa.PSOGSAClassifier`'s: a 10-unit tanh
    network, ``max_iter=3000``, ``alpha=2``, ``fitness="auto"`` (softmax cross-entropy for
    classifiers, MSE for regressors), ``l2=1``, ``elm_alpha=1``; the module docstring says
    how they were chosen. ``n_elm=0, n_hidden=20, activation="logistic", max_iter=500,
    alpha=20, fitness="mse", l2=0`` is plain FPG.
"""
)


class EPFPGClassifier(ProbaMixin, ClassifierMixin, _EPFPGBase):  # noqa: D101 (__doc__ is assembled below)
    __doc__ = "EP-FPG network classifier: PSO-GSA seeded with ELM solutions.\n" + _EP_DOC


class EPFPGRegressor(RegressorMixin, _EPFPGBase):  # noqa: D101 (__doc__ is assembled below)
    __doc__ = "EP-FPG network regressor: PSO-GSA seeded with ELM solutions.\n" + _EP_DOC
