"""Feed-forward networks trained by hybrid PSO-GSA ("FPG"; Mirjalili & Hashim 2012).

Every particle is one network: all its weights and biases in one flat vector (the
:class:`~rssi.network.Layout` order), its fitness the mean squared error on the training
set. One iteration evaluates the whole swarm in one batched forward pass, then moves it
with the PSO-GSA update of the thesis' Eq. 4.19:

``G(t) = G0 exp(-alpha t / T)``;
masses from fitness, ``m_i = (fit_i - worst) / (best - worst)``, ``M_i = m_i / sum_j m_j``;
gravitational acceleration ``a_i = G(t) sum_{j != i} rand_ij M_j (x_j - x_i) / (R_ij + eps)``
(``R_ij`` the Euclidean distance; the force ``F_ij = G M_i M_j (x_j - x_i) / (R_ij + eps)``
divided by the inertial mass ``M_i``);
``v_i <- w(t) v_i + c1 rand a_i + c2 rand (gbest - x_i)``, ``x_i <- x_i + v_i``;
the inertia ``w`` falls linearly from ``w_start`` to ``w_end`` over the ``T`` iterations.

No library implements PSO-GSA (pyswarms has PSO only, and its per-particle objective would
not batch the forward passes), so the update is written here, vectorised over the swarm.
The defaults are those of the original authors' code: 200 particles, ``G0 = 1``,
``alpha = 20``, ``c1 = c2 = 1``, ``w`` from 0.9 to 0.4.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from sklearn.base import ClassifierMixin, RegressorMixin

from rssi.network import (
    ACTIVATIONS,
    Layout,
    NetworkEstimator,
    ProbaMixin,
    _check_choice,
    _check_float,
    _check_int,
    forward,
)

__all__ = ["PSOGSAClassifier", "PSOGSARegressor", "psogsa_minimize", "swarm_mse"]

# Upper bound on the elements of one (chunk, N, width) activation array in swarm_mse: the
# swarm is evaluated in chunks of particles so that memory stays near 8 bytes x this.
_CHUNK_ELEMENTS = 8_000_000


def swarm_mse(
    layout: Layout,
    theta: np.ndarray,
    Xs: np.ndarray,
    T: np.ndarray,
    activation: str,
    dtype=np.float64,
) -> np.ndarray:
    """Mean squared error of every network of a swarm.

    Parameters
    ----------
    layout : Layout
    theta : (P, D) float64
        One network per row.
    Xs : (N, F) float64
        Standardised inputs.
    T : (N, K) float64
        Targets.
    activation : str
    dtype : numpy dtype
        Precision of the forward pass: float32 halves its cost (numpy's tanh and matmul)
        and changes the MSE by about 1e-7 relative, far below what PSO-GSA resolves.

    Returns
    -------
    (P,) float64
        ``mean((out - T)^2)`` over samples and outputs.
    """
    dtype = np.dtype(dtype)
    Xs = Xs.astype(dtype, copy=False)
    T = T.astype(dtype, copy=False)
    P = theta.shape[0]
    width = max(layout.sizes[1:])
    chunk = max(1, _CHUNK_ELEMENTS // max(1, Xs.shape[0] * width))
    out = np.empty(P)
    for s in range(0, P, chunk):
        o = forward(layout.unpack(theta[s : s + chunk].astype(dtype)), Xs, activation)
        o -= T
        out[s : s + chunk] = np.einsum("pnk,pnk->p", o, o) / T.size
    return out


def psogsa_minimize(
    fitness: Callable[[np.ndarray], np.ndarray],
    X0: np.ndarray,
    V0: np.ndarray,
    *,
    max_iter: int,
    rng: np.random.Generator,
    g0: float = 1.0,
    alpha: float = 20.0,
    c1: float = 1.0,
    c2: float = 1.0,
    w_start: float = 0.9,
    w_end: float = 0.4,
    v_max: float | None = None,
    callback: Callable[[int, np.ndarray, float], None] | None = None,
) -> dict:
    """Minimise ``fitness`` over a swarm with the PSO-GSA update (module docstring).

    Parameters
    ----------
    fitness : callable
        ``fitness(X (P, D)) -> (P,)``; called once per iteration on the whole swarm.
    X0, V0 : (P, D) float64
        Initial positions and velocities.
    max_iter : int
        Iterations ``T``; each evaluates the swarm once, so ``P * T`` fitness evaluations.
    rng : numpy.random.Generator
    g0, alpha, c1, c2, w_start, w_end : float
        See the module docstring.
    v_max : float, optional
        Clamp every velocity component to ``[-v_max, v_max]`` (none by default, as the
        original).
    callback : callable, optional
        ``callback(t, gbest (D,), gbest_fitness)`` after the evaluation of iteration ``t``.

    Returns
    -------
    dict
        ``x`` (D,) best position, ``fun`` its fitness, ``loss`` (T,) best fitness after each
        iteration, ``mean`` (T,) the swarm's mean fitness, ``n_evals`` (T,) cumulative
        evaluations, ``first_fitness`` (P,) the fitness of the initial swarm.
    """
    X = np.array(X0, dtype=np.float64)
    V = np.array(V0, dtype=np.float64)
    P, D = X.shape
    eps = np.finfo(np.float64).eps
    gbest = X[0].copy()
    gbest_fit = np.inf
    loss, mean, n_evals = [], [], []
    first = None
    for t in range(max_iter):
        fit = np.asarray(fitness(X), dtype=np.float64)
        # a diverged particle (inf/NaN outputs) is the worst, never the best
        fit = np.where(np.isfinite(fit), fit, np.inf)
        if first is None:
            first = fit.copy()
        i_best = int(np.argmin(fit))
        if fit[i_best] < gbest_fit:
            gbest_fit = float(fit[i_best])
            gbest = X[i_best].copy()
        loss.append(gbest_fit)
        finite = fit[np.isfinite(fit)]
        mean.append(float(finite.mean()) if finite.size else np.inf)
        n_evals.append(P * (t + 1))
        if callback is not None:
            callback(t, gbest, gbest_fit)
        if t == max_iter - 1:
            break  # the last positions would never be evaluated

        best, worst = float(finite.min()), float(finite.max())
        if worst > best:
            m = (np.minimum(fit, worst) - worst) / (best - worst)
        else:
            m = np.ones(P)
        M = m / m.sum()
        G = g0 * np.exp(-alpha * t / max_iter)
        sq = np.einsum("pd,pd->p", X, X)
        R = np.sqrt(np.maximum(sq[:, None] + sq[None, :] - 2.0 * (X @ X.T), 0.0))
        Wt = rng.random((P, P)) * M[None, :] / (R + eps)
        np.fill_diagonal(Wt, 0.0)
        acc = G * (Wt @ X - Wt.sum(axis=1)[:, None] * X)
        w = w_start - (w_start - w_end) * t / max(max_iter - 1, 1)
        V = w * V + c1 * rng.random((P, D)) * acc + c2 * rng.random((P, D)) * (gbest - X)
        if v_max is not None:
            np.clip(V, -v_max, v_max, out=V)
        X += V
    return {
        "x": gbest,
        "fun": gbest_fit,
        "loss": loss,
        "mean": mean,
        "n_evals": n_evals,
        "first_fitness": first,
    }


class _PSOGSABase(NetworkEstimator):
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
        random_state=None,
    ):
        self.n_hidden = n_hidden
        self.activation = activation
        self.n_particles = n_particles
        self.max_iter = max_iter
        self.g0 = g0
        self.alpha = alpha
        self.c1 = c1
        self.c2 = c2
        self.w_start = w_start
        self.w_end = w_end
        self.init_range = init_range
        self.velocity_init = velocity_init
        self.v_max = v_max
        self.swarm_dtype = swarm_dtype
        self.random_state = random_state

    def _validate_hyperparameters(self) -> None:
        _check_int(self, "n_hidden", 1)
        _check_choice(self, "activation", ACTIVATIONS)
        _check_int(self, "n_particles", 2)
        _check_int(self, "max_iter", 1)
        for name in ("g0", "alpha", "c1", "c2", "velocity_init"):
            _check_float(self, name, 0.0)
        _check_float(self, "w_start", 0.0)
        _check_float(self, "w_end", 0.0)
        _check_float(self, "init_range", 0.0, strict=True)
        if self.v_max is not None:
            _check_float(self, "v_max", 0.0, strict=True)
        _check_choice(self, "swarm_dtype", {"float32", "float64"})

    def _initial_swarm(self, layout: Layout, Xs, T, rng):
        """Positions and velocities ``(P, D)``: uniform in the init ranges (FPG)."""
        P, D = self.n_particles, layout.n_params
        X0 = rng.uniform(-self.init_range, self.init_range, size=(P, D))
        V0 = rng.uniform(-self.velocity_init, self.velocity_init, size=(P, D))
        return X0, V0

    def _train(self, Xs, T, rng, monitor):
        layout = Layout((Xs.shape[1], self.n_hidden, T.shape[1]))
        X0, V0 = self._initial_swarm(layout, Xs, T, rng)
        self.initial_swarm_ = X0.copy()
        act = self.activation
        dtype = np.dtype(self.swarm_dtype)
        Xd, Td = Xs.astype(dtype), T.astype(dtype)

        res = psogsa_minimize(
            lambda theta: swarm_mse(layout, theta, Xd, Td, act, dtype),
            X0,
            V0,
            max_iter=int(self.max_iter),
            rng=rng,
            g0=float(self.g0),
            alpha=float(self.alpha),
            c1=float(self.c1),
            c2=float(self.c2),
            w_start=float(self.w_start),
            w_end=float(self.w_end),
            v_max=None if self.v_max is None else float(self.v_max),
            callback=lambda t, x, f: monitor(layout, x),
        )
        self.initial_fitness_ = res["first_fitness"]
        return (
            layout,
            res["x"],
            {"loss": res["loss"], "n_evals": res["n_evals"], "swarm_loss": res["mean"]},
        )


_PARAMS_DOC = """
    Parameters
    ----------
    n_hidden : int
        Hidden neurons of the one-hidden-layer network.
    activation : {"logistic", "tanh", "relu", "identity"}
        Hidden activation (the output layer is linear).
    n_particles : int
        Swarm size ``P``.
    max_iter : int
        Iterations ``T`` (``P * T`` fitness evaluations).
    g0, alpha : float
        Gravitational constant ``G(t) = g0 exp(-alpha t / T)``.
    c1, c2 : float
        Weights of the gravitational acceleration and of the pull towards the global best.
    w_start, w_end : float
        Inertia weight, linear from ``w_start`` (first iteration) to ``w_end`` (last).
    init_range : float
        Initial positions are uniform in ``[-init_range, init_range]`` (inputs standardised).
    velocity_init : float
        Initial velocities are uniform in ``[-velocity_init, velocity_init]``.
    v_max : float, optional
        Velocity clamp (none by default).
    swarm_dtype : {"float32", "float64"}
        Precision of the swarm's batched forward pass (the fitness); float32 is about twice
        as fast. The returned network and its predictions are float64.
    random_state : int, RandomState or None

    Attributes
    ----------
    See :class:`~rssi.network.NetworkEstimator`. ``loss_curve_`` is the global best's MSE
    after each iteration, ``swarm_loss_curve_`` the swarm's mean MSE, ``n_evals_curve_``
    ``n_particles * (t + 1)``; ``initial_swarm_ (P, D)`` and ``initial_fitness_ (P,)`` hold
    the swarm before the first update.
"""


class PSOGSAClassifier(ProbaMixin, ClassifierMixin, _PSOGSABase):
    __doc__ = (
        "Network classifier trained by PSO-GSA (FPG) on the MSE against one-hot targets.\n"
        + _PARAMS_DOC
    )


class PSOGSARegressor(RegressorMixin, _PSOGSABase):
    __doc__ = (
        "Network regressor trained by PSO-GSA (FPG) on the MSE of standardised targets.\n"
        + _PARAMS_DOC
    )
