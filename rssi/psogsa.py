"""Feed-forward networks trained by hybrid PSO-GSA ("FPG"; Mirjalili & Hashim 2012).

Every particle is one network: all its weights and biases in one flat vector (the
:class:`~rssi.network.Layout` order), its fitness the mean squared error on the training
set (FPG, as the thesis and the authors' code), or optionally, for classifiers, the softmax
cross-entropy; either with an optional L2 weight decay (:func:`swarm_fitness`; EP-FPG's
defaults use both). One iteration evaluates the whole swarm in one batched forward pass,
then moves it with the PSO-GSA update of the thesis' Eq. 4.19:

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

from locmap.errors import ConfigError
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

__all__ = [
    "FITNESSES",
    "PSOGSAClassifier",
    "PSOGSARegressor",
    "psogsa_minimize",
    "swarm_fitness",
    "swarm_mse",
]

#: Fitness functions of the swarm methods: ``mse`` against one-hot / standardised targets (the
#: thesis), ``cross_entropy`` of the softmax of the outputs (classifiers only); ``auto`` (EP-FPG)
#: is cross-entropy for classifiers and MSE for regressors.
FITNESSES = ("mse", "cross_entropy")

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


def _swarm_cross_entropy(layout: Layout, theta, Xs_t, T_t, activation, dtype) -> np.ndarray:
    """Mean softmax cross-entropy of every one-hidden-layer network of a swarm.

    Works in a transposed layout, ``(P, units, N)``: the reductions over the K outputs are
    then elementwise operations on contiguous rows, about 5x faster than numpy's reductions
    over a short last axis ``(P, N, K)`` (measured 8 ms against 42 ms per 200-particle swarm,
    1800 rows, 10 hidden units).
    """
    act = ACTIVATIONS[activation]
    N = Xs_t.shape[1]
    width = max(layout.sizes[1:])
    chunk = max(1, _CHUNK_ELEMENTS // max(1, N * width))
    out = np.empty(theta.shape[0])
    for s in range(0, theta.shape[0], chunk):
        (W1, b1), (W2, b2) = layout.unpack(theta[s : s + chunk].astype(dtype))
        A = np.matmul(W1.transpose(0, 2, 1), Xs_t)
        A += b1.transpose(0, 2, 1)
        A = act(A)
        O = np.matmul(W2.transpose(0, 2, 1), A)
        O += b2.transpose(0, 2, 1)
        O -= O.max(axis=1, keepdims=True)  # log-sum-exp shift: no overflow in exp
        # sum_n O[p, y_n, n] as one matrix-vector product (einsum: 5x slower here)
        true_logit = O.reshape(O.shape[0], -1) @ T_t.reshape(-1)
        np.exp(O, out=O)
        lse = O.sum(axis=1)
        np.log(lse, out=lse)
        out[s : s + chunk] = (lse.sum(axis=1, dtype=np.float64) - true_logit) / N
    return out


def swarm_fitness(
    layout: Layout,
    theta: np.ndarray,
    Xs: np.ndarray,
    T: np.ndarray,
    activation: str,
    fitness: str = "mse",
    l2: float = 0.0,
    dtype=np.float64,
) -> np.ndarray:
    """Fitness of every network of a swarm: data loss plus an optional L2 penalty.

    Parameters
    ----------
    layout, theta, Xs, T, activation, dtype
        As :func:`swarm_mse`.
    fitness : {"mse", "cross_entropy"}
        ``mse``: :func:`swarm_mse`. ``cross_entropy``: ``mean_n(logsumexp(o_n) - o_n . T_n)``,
        the softmax cross-entropy against one-hot targets ``T`` (one hidden layer only).
    l2 : float
        Weight decay, as scikit-learn's MLP ``alpha``: ``0.5 * l2 * sum(W**2) / N`` over the
        weights of every layer (not the biases) is added.

    Returns
    -------
    (P,) float64
    """
    dtype = np.dtype(dtype)
    if fitness == "mse":
        out = swarm_mse(layout, theta, Xs, T, activation, dtype)
    elif fitness == "cross_entropy":
        if len(layout.sizes) != 3:
            raise ValueError("cross_entropy fitness is implemented for one hidden layer")
        Xs_t = np.ascontiguousarray(np.asarray(Xs, dtype=dtype).T)
        T_t = np.ascontiguousarray(np.asarray(T, dtype=dtype).T)
        out = _swarm_cross_entropy(layout, theta, Xs_t, T_t, activation, dtype)
    else:
        raise ValueError(f"unknown fitness {fitness!r}; choose from {', '.join(FITNESSES)}")
    return out + _l2_penalty(layout, theta, float(l2), Xs.shape[0])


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


def _l2_penalty(layout: Layout, theta: np.ndarray, l2: float, n: int):
    """``0.5 * l2 * sum(W**2) / n`` per particle (weights only), or 0."""
    if l2 <= 0:
        return 0.0
    sq = np.zeros(theta.shape[0])
    for W, _ in layout.unpack(theta):
        sq += np.einsum("pij,pij->p", W, W)
    return 0.5 * l2 * sq / n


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
        fitness: str = "mse",
        l2: float = 0.0,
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
        self.fitness = fitness
        self.l2 = l2
        self.random_state = random_state

    def _fitness_name(self) -> str:
        """The fitness actually used (resolves EP-FPG's ``auto``)."""
        if self.fitness == "auto":
            return "cross_entropy" if self._is_classifier() else "mse"
        return self.fitness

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
        _check_choice(self, "fitness", set(FITNESSES) | {"auto"})
        if self._fitness_name() == "cross_entropy" and not self._is_classifier():
            raise ConfigError(
                f"{type(self).__name__}.fitness: 'cross_entropy' needs class labels; "
                "regressors use 'mse'"
            )
        _check_float(self, "l2", 0.0)

    def _swarm_fitness_fn(self, layout: Layout, Xs, T):
        """``theta (P, D) -> (P,)``: the fitness PSO-GSA minimises, in ``swarm_dtype``."""
        dtype = np.dtype(self.swarm_dtype)
        Xd, Td = Xs.astype(dtype), T.astype(dtype)
        act, name, l2 = self.activation, self._fitness_name(), float(self.l2)
        if name == "cross_entropy":
            # transposed once here, not once per iteration
            Xt, Tt = np.ascontiguousarray(Xd.T), np.ascontiguousarray(Td.T)

            def fn(theta):
                out = _swarm_cross_entropy(layout, theta, Xt, Tt, act, dtype)
                return out + _l2_penalty(layout, theta, l2, Xs.shape[0])

            return fn
        return lambda theta: (
            swarm_mse(layout, theta, Xd, Td, act, dtype)
            + _l2_penalty(layout, theta, l2, Xs.shape[0])
        )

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
        res = psogsa_minimize(
            self._swarm_fitness_fn(layout, Xs, T),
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
    fitness : {"mse", "cross_entropy"}
        What the swarm minimises (:func:`swarm_fitness`): the MSE against one-hot (or
        standardised) targets, as the thesis and the authors' code; or, classifiers only,
        the softmax cross-entropy.
    l2 : float
        Weight decay added to the fitness, scaled as scikit-learn's MLP ``alpha``:
        ``0.5 * l2 * sum(W**2) / N`` over the weights (not the biases); 0 by default.
    random_state : int, RandomState or None

    Attributes
    ----------
    See :class:`~rssi.network.NetworkEstimator`. ``loss_curve_`` is the global best's MSE
    after each iteration, ``swarm_loss_curve_`` the swarm's mean MSE, ``n_evals_curve_``
    ``n_particles * (t + 1)``; ``initial_swarm_ (P, D)`` and ``initial_fitness_ (P,)`` hold
    the swarm before the first update.
"""


class PSOGSAClassifier(ProbaMixin, ClassifierMixin, _PSOGSABase):  # noqa: D101 (__doc__ is assembled below)
    __doc__ = (
        "Network classifier trained by PSO-GSA (FPG) on the MSE against one-hot targets.\n"
        + _PARAMS_DOC
    )


class PSOGSARegressor(RegressorMixin, _PSOGSABase):  # noqa: D101 (__doc__ is assembled below)
    __doc__ = (
        "Network regressor trained by PSO-GSA (FPG) on the MSE of standardised targets.\n"
        + _PARAMS_DOC
    )
