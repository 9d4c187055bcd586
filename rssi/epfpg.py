"""EP-FPG: PSO-GSA whose initial swarm holds Extreme Learning Machine solutions.

The thesis' method (section 4.2): ``n_elm`` particles of the initial swarm are replaced by
networks solved in one step by an ELM (random hidden layer, least-squares output layer,
Eq. 4.14); their initial velocities are damped so that the swarm does not throw the good
solutions away in its first moves. The rest of the swarm and the PSO-GSA update are those
of :mod:`rssi.psogsa`. Because PSO-GSA keeps its global best, the trained network is never
worse (in training MSE) than the best ELM seed.

Particle ``k < n_elm`` is the network of
``ELM*(n_hidden, activation, alpha=elm_alpha, weight_scale=init_range,
random_state=elm_random_states_[k])`` fitted on the same data, bit for bit.
"""

from __future__ import annotations

import numpy as np
from sklearn.base import ClassifierMixin, RegressorMixin

from locmap.errors import ConfigError
from rssi.elm import elm_hidden, elm_output_layer
from rssi.network import ACTIVATIONS, Layout, ProbaMixin, _check_float, _check_int
from rssi.psogsa import _PARAMS_DOC, _PSOGSABase

__all__ = ["EPFPGClassifier", "EPFPGRegressor"]


class _EPFPGBase(_PSOGSABase):
    def __init__(
        self,
        n_hidden: int = 20,
        activation: str = "logistic",
        n_particles: int = 200,
        max_iter: int = 500,
        g0: float = 1.0,
        alpha: float = 20.0,
        c1: float = 1.0,
        c2: float = 1.0,
        w_start: float = 0.9,
        w_end: float = 0.4,
        init_range: float = 1.0,
        velocity_init: float = 0.1,
        v_max: float | None = None,
        swarm_dtype: str = "float32",
        n_elm: int = 10,
        elm_alpha: float = 1e-6,
        elm_velocity_damping: float = 0.1,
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
            random_state=random_state,
        )
        self.n_elm = n_elm
        self.elm_alpha = elm_alpha
        self.elm_velocity_damping = elm_velocity_damping

    def _validate_hyperparameters(self) -> None:
        super()._validate_hyperparameters()
        _check_int(self, "n_elm", 0)
        if self.n_elm > self.n_particles:
            raise _config_error(self, "n_elm", f"must be <= n_particles ({self.n_particles})")
        _check_float(self, "elm_alpha", 0.0)
        _check_float(self, "elm_velocity_damping", 0.0, 1.0)

    def _initial_swarm(self, layout: Layout, Xs, T, rng):
        # ELM seeds first (their generators drawn from rng before anything else), so that
        # the k-th seed is reproducible with the public ELM estimator and its random_state.
        seeds = [int(s) for s in rng.integers(0, 2**31 - 1, size=self.n_elm)]
        X0, V0 = super()._initial_swarm(layout, Xs, T, rng)
        act = ACTIVATIONS[self.activation]
        elm_loss = []
        for k, seed in enumerate(seeds):
            W, b = elm_hidden(
                Xs.shape[1], self.n_hidden, float(self.init_range), np.random.default_rng(seed)
            )
            H = act(Xs @ W + b)
            beta, bias = elm_output_layer(H, T, float(self.elm_alpha))
            X0[k] = layout.pack([(W, b), (beta, bias)])
            V0[k] *= self.elm_velocity_damping
            elm_loss.append(float(np.mean((H @ beta + bias - T) ** 2)))
        self.elm_random_states_ = seeds
        self.elm_loss_ = np.asarray(elm_loss)
        return X0, V0


def _config_error(est, name: str, msg: str) -> ConfigError:
    return ConfigError(f"{type(est).__name__}.{name}: {msg}, got {getattr(est, name)!r}")


_EP_DOC = (
    _PARAMS_DOC.split("    random_state")[0]
    + """    n_elm : int
        Particles of the initial swarm replaced by ELM solutions (0 gives plain FPG).
    elm_alpha : float
        Ridge penalty of the ELM output layers (0: pseudo-inverse).
    elm_velocity_damping : float
        Factor in [0, 1] on the initial velocities of the ELM particles.
    random_state : int, RandomState or None

    Attributes
    ----------
    See :class:`~rssi.psogsa.PSOGSAClassifier`; also ``elm_random_states_`` (n_elm,) the
    seeds of the ELM particles and ``elm_loss_`` (n_elm,) their training MSE.
"""
)


class EPFPGClassifier(ProbaMixin, ClassifierMixin, _EPFPGBase):
    __doc__ = "EP-FPG network classifier: PSO-GSA seeded with ELM solutions.\n" + _EP_DOC


class EPFPGRegressor(RegressorMixin, _EPFPGBase):
    __doc__ = "EP-FPG network regressor: PSO-GSA seeded with ELM solutions.\n" + _EP_DOC
