"""PSO-GSA (Eq. 4.19) against a plain loop, its convergence, and EP-FPG's ELM-seeded swarm."""

from __future__ import annotations

import numpy as np
import pytest

from locmap.errors import ConfigError
from rssi.elm import ELMClassifier, ELMRegressor
from rssi.epfpg import EPFPGClassifier, EPFPGRegressor
from rssi.psogsa import PSOGSAClassifier, psogsa_minimize


def _naive_psogsa_step(X, V, fit, gbest, t, T, rng, g0, alpha, c1, c2, w_start, w_end):
    """One PSO-GSA update written as in the papers, particle by particle and pair by pair."""
    P, D = X.shape
    best, worst = fit.min(), fit.max()
    m = (fit - worst) / (best - worst)
    M = m / m.sum()
    G = g0 * np.exp(-alpha * t / T)
    r = rng.random((P, P))  # rand_ij, same draw order as the vectorised version
    acc = np.zeros((P, D))
    for i in range(P):
        force = np.zeros(D)
        for j in range(P):
            if j == i:
                continue
            R = np.linalg.norm(X[i] - X[j])
            F_ij = G * M[i] * M[j] * (X[j] - X[i]) / (R + np.finfo(float).eps)
            force += r[i, j] * F_ij
        acc[i] = force / M[i] if M[i] > 0 else 0.0
        if M[i] == 0:  # the worst particle: a = G sum_j r_ij M_j (x_j - x_i) / R_ij
            for j in range(P):
                if j != i:
                    R = np.linalg.norm(X[i] - X[j])
                    acc[i] += r[i, j] * G * M[j] * (X[j] - X[i]) / (R + np.finfo(float).eps)
    w = w_start - (w_start - w_end) * t / (T - 1)
    r1, r2 = rng.random((P, D)), rng.random((P, D))
    V = w * V + c1 * r1 * acc + c2 * r2 * (gbest - X)
    return X + V, V


def test_update_matches_the_equations_step_by_step():
    P, D, T = 6, 4, 5
    rng0 = np.random.default_rng(3)
    X0, V0 = rng0.normal(size=(P, D)), 0.1 * rng0.normal(size=(P, D))

    def sphere(X):
        return np.sum((X - 0.5) ** 2, axis=1)

    params = {"g0": 1.0, "alpha": 20.0, "c1": 1.0, "c2": 1.0, "w_start": 0.9, "w_end": 0.4}
    seen = []
    psogsa_minimize(
        sphere, X0, V0, max_iter=T, rng=np.random.default_rng(9),
        callback=lambda t, x, f: seen.append((x.copy(), f)), **params,
    )  # fmt: skip
    # replay with the naive loop and the same random stream
    rng = np.random.default_rng(9)
    X, V = X0.copy(), V0.copy()
    gbest, gfit = None, np.inf
    for t in range(T):
        fit = sphere(X)
        if fit.min() < gfit:
            gfit, gbest = fit.min(), X[np.argmin(fit)].copy()
        assert np.allclose(seen[t][0], gbest, rtol=1e-12, atol=1e-12)
        assert seen[t][1] == pytest.approx(gfit, rel=1e-12)
        if t < T - 1:
            X, V = _naive_psogsa_step(X, V, fit, gbest, t, T, rng, **params)


def test_converges_on_a_sphere_and_keeps_its_best():
    rng = np.random.default_rng(0)
    P, D = 40, 5
    target = np.linspace(-1, 1, D)
    res = psogsa_minimize(
        lambda X: np.sum((X - target) ** 2, axis=1),
        rng.uniform(-5, 5, (P, D)),
        np.zeros((P, D)),
        max_iter=300,
        rng=rng,
    )
    loss = np.asarray(res["loss"])
    assert np.all(np.diff(loss) <= 0)  # the global best never gets worse
    assert res["fun"] < 1e-6 and np.allclose(res["x"], target, atol=1e-3)
    assert res["n_evals"] == [P * (t + 1) for t in range(300)]
    assert res["fun"] == loss[-1] == pytest.approx(np.sum((res["x"] - target) ** 2))


def test_diverged_particles_are_never_the_best():
    def fitness(X):
        f = np.sum(X**2, axis=1)
        f[0] = np.nan  # particle 0 always produces garbage
        return f

    rng = np.random.default_rng(1)
    res = psogsa_minimize(fitness, rng.normal(size=(8, 3)), np.zeros((8, 3)), max_iter=20, rng=rng)
    assert np.isfinite(res["fun"]) and np.all(np.isfinite(res["loss"]))


def test_epfpg_initial_swarm_holds_the_elm_solutions(wifi_data):
    # the thesis' fitness: MSE on one-hot targets, no weight decay
    X, y = wifi_data.X, wifi_data.labels
    est = EPFPGClassifier(
        n_hidden=12, n_particles=40, max_iter=30, n_elm=6, swarm_dtype="float64",
        activation="logistic", fitness="mse", l2=0.0, random_state=0,
    ).fit(X, y)  # fmt: skip
    assert len(est.elm_random_states_) == 6
    T = np.eye(4)[np.searchsorted(est.classes_, y)]
    elm_mse = []
    for k, seed in enumerate(est.elm_random_states_):
        # the public ELM estimator with the recorded seed gives particle k, bit for bit
        elm = ELMClassifier(
            n_hidden=12, activation="logistic", alpha=est.elm_alpha, random_state=seed
        ).fit(X, y)
        assert np.array_equal(est.initial_swarm_[k], elm.params_vector())
        elm_mse.append(np.mean((elm.predict_raw(X) - T) ** 2))
    elm_mse = np.asarray(elm_mse)
    assert np.allclose(est.initial_fitness_[:6], elm_mse, rtol=1e-10)
    assert np.allclose(est.elm_loss_, elm_mse, rtol=1e-10)
    # the first iteration's best fitness is the best ELM's, far below any random particle
    assert est.loss_curve_[0] == pytest.approx(elm_mse.min(), rel=1e-10)
    assert est.initial_fitness_[6:].min() > 2 * elm_mse.min()
    # and training can only improve on it
    assert est.loss_curve_[-1] <= elm_mse.min()
    assert np.all(np.diff(est.loss_curve_) <= 0)


def _cross_entropy(logits, y_idx):
    """Mean softmax cross-entropy, written independently of rssi.psogsa (scipy)."""
    from scipy.special import log_softmax

    return -np.mean(log_softmax(logits, axis=1)[np.arange(len(y_idx)), y_idx])


def _ce_fitness(logits, y_idx, coefs, l2):
    return _cross_entropy(logits, y_idx) + 0.5 * l2 * sum(np.sum(W**2) for W in coefs) / len(y_idx)


@pytest.mark.parametrize("rescale", [True, False])
def test_epfpg_default_fitness_is_cross_entropy_and_starts_at_the_best_elm(wifi_data, rescale):
    # the default classifier: softmax cross-entropy + 0.5 l2 |W|^2 / N, tanh hidden layer
    X, y = wifi_data.X, wifi_data.labels
    est = EPFPGClassifier(
        n_hidden=12, n_particles=40, max_iter=30, n_elm=6, swarm_dtype="float64",
        elm_rescale=rescale, random_state=0,
    ).fit(X, y)  # fmt: skip
    assert est.fitness == "auto" and est.activation == "tanh" and est.l2 > 0
    y_idx = np.searchsorted(est.classes_, y)
    fit, fit_unscaled = [], []
    for k, seed in enumerate(est.elm_random_states_):
        elm = ELMClassifier(
            n_hidden=12, activation="tanh", alpha=est.elm_alpha, random_state=seed
        ).fit(X, y)
        # particle k: the public ELM's hidden layer, bit for bit, and its output layer
        # times one factor (1 without rescaling)
        s = est.elm_output_scale_[k]
        assert np.array_equal(est.initial_swarm_[k, : 12 * 7 + 12], elm.params_vector()[:96])
        assert np.allclose(est.initial_swarm_[k, 96:], s * elm.params_vector()[96:], rtol=1e-12)
        logits = elm.predict_raw(X)
        W_out = [elm.coefs_[0], s * elm.coefs_[1]]
        fit.append(_ce_fitness(s * logits, y_idx, W_out, est.l2))
        fit_unscaled.append(_ce_fitness(logits, y_idx, elm.coefs_, est.l2))
        if rescale:
            # s minimises the seed's fitness: nudging it either way does worse
            for d in (0.98, 1.02):
                W_d = [elm.coefs_[0], d * s * elm.coefs_[1]]
                assert _ce_fitness(d * s * logits, y_idx, W_d, est.l2) > fit[-1]
            assert s > 1.5  # least-squares outputs are too flat a softmax
        else:
            assert s == 1.0
    fit = np.asarray(fit)
    assert np.allclose(est.elm_loss_, fit, rtol=1e-10)
    assert np.allclose(est.initial_fitness_[:6], fit, rtol=1e-10)
    if rescale:
        assert np.all(fit < np.asarray(fit_unscaled))
        # the first iteration's best fitness is the best ELM's, below every random particle
        assert est.loss_curve_[0] == pytest.approx(fit.min(), rel=1e-10)
        assert est.initial_fitness_[6:].min() > fit.min()
    assert np.all(np.diff(est.loss_curve_) <= 0) and est.loss_curve_[-1] < fit.min()
    # the returned network is the global best: its fitness, recomputed, is the curve's end
    final = _ce_fitness(est.predict_raw(X), y_idx, est.coefs_, est.l2)
    assert final == pytest.approx(est.loss_curve_[-1], rel=1e-10)


def test_cross_entropy_fitness_in_float32_matches_float64(wifi_data):
    X, y = wifi_data.X[::4], wifi_data.labels[::4]
    kw = {"n_hidden": 6, "n_particles": 15, "max_iter": 1, "random_state": 3}
    f64 = EPFPGClassifier(swarm_dtype="float64", **kw).fit(X, y).initial_fitness_
    f32 = EPFPGClassifier(swarm_dtype="float32", **kw).fit(X, y).initial_fitness_
    assert np.allclose(f32, f64, rtol=1e-5)


def test_cross_entropy_fitness_is_for_classifiers_only(ble_xy):
    X, xy = ble_xy
    with pytest.raises(ConfigError, match="fitness"):
        EPFPGRegressor(fitness="cross_entropy", max_iter=2).fit(X, xy)
    with pytest.raises(ConfigError, match="fitness"):
        PSOGSAClassifier(fitness="hinge", max_iter=2).fit(X, np.arange(len(X)) % 2)
    with pytest.raises(ConfigError, match="l2"):
        PSOGSAClassifier(l2=-1.0, max_iter=2).fit(X, np.arange(len(X)) % 2)
    # EP-FPG regressors resolve "auto" to the MSE
    est = EPFPGRegressor(n_hidden=4, n_particles=6, max_iter=2, n_elm=2, random_state=0)
    assert est.fit(X, xy)._fitness_name() == "mse"


def test_epfpg_first_fitness_in_float32_and_regression(ble_xy):
    X, xy = ble_xy
    est = EPFPGRegressor(
        n_hidden=10, n_particles=30, max_iter=10, n_elm=4, activation="logistic", l2=0.0,
        random_state=1,
    )  # fmt: skip
    est.fit(X, xy)
    best = min(
        np.mean(
            (
                (
                    ELMRegressor(n_hidden=10, alpha=est.elm_alpha, random_state=s).fit(X, xy)
                ).predict_raw(X)
                - (xy - est.y_mean_) / est.y_scale_
            )
            ** 2
        )
        for s in est.elm_random_states_
    )
    assert est.loss_curve_[0] == pytest.approx(best, rel=1e-5)  # float32 swarm fitness


def test_epfpg_without_elm_is_plain_fpg(wifi_data):
    X, y = wifi_data.X[::3], wifi_data.labels[::3]
    kw = {"n_hidden": 8, "n_particles": 20, "max_iter": 15, "random_state": 4}
    fpg_fitness = {"activation": "logistic", "fitness": "mse", "l2": 0.0, "alpha": 20.0}
    ep = EPFPGClassifier(n_elm=0, **fpg_fitness, **kw).fit(X, y)
    fpg = PSOGSAClassifier(**kw).fit(X, y)
    assert np.array_equal(ep.params_vector(), fpg.params_vector())
    assert np.array_equal(ep.loss_curve_, fpg.loss_curve_)


@pytest.mark.parametrize("fitness", ["fpg", "default"])
def test_epfpg_starts_far_ahead_of_fpg(wifi_data, fitness):
    # like against like: the same network and fitness, with and without the ELM seeds
    X, y = wifi_data.X, wifi_data.labels
    kw = {"n_hidden": 10, "n_particles": 40, "max_iter": 40, "random_state": 2}
    if fitness == "fpg":
        fpg_like = {"activation": "logistic", "fitness": "mse", "l2": 0.0, "alpha": 20.0}
        ep = EPFPGClassifier(**fpg_like, **kw).fit(X, y)
        fpg = PSOGSAClassifier(**kw).fit(X, y)
    else:
        ep = EPFPGClassifier(**kw).fit(X, y)
        fpg = EPFPGClassifier(n_elm=0, **kw).fit(X, y)
    assert ep.loss_curve_[0] < 0.5 * fpg.loss_curve_[0]
    assert ep.loss_curve_[-1] < fpg.loss_curve_[-1]
    assert ep.train_curve_[0] > fpg.train_curve_[0] + 0.2


@pytest.mark.parametrize("fitness", ["mse", "cross_entropy"])
@pytest.mark.parametrize("l2", [0.0, 0.7])
def test_swarm_fitness_matches_a_per_network_loop(fitness, l2):
    from rssi.network import Layout, forward
    from rssi.psogsa import swarm_fitness

    rng = np.random.default_rng(5)
    layout = Layout((3, 5, 4))
    theta = rng.normal(scale=2.0, size=(7, layout.n_params))
    Xs = rng.normal(size=(30, 3))
    y_idx = rng.integers(0, 4, size=30)
    T = np.eye(4)[y_idx]
    got = swarm_fitness(layout, theta, Xs, T, "tanh", fitness, l2, np.float64)
    for p in range(7):
        (W1, b1), (W2, b2) = layout.unpack(theta[p])
        out = np.tanh(Xs @ W1 + b1) @ W2 + b2  # written out, not rssi.network.forward
        assert np.allclose(out, forward(layout.unpack(theta[p]), Xs, "tanh"))
        data = _cross_entropy(out, y_idx) if fitness == "cross_entropy" else np.mean((out - T) ** 2)
        want = data + 0.5 * l2 * (np.sum(W1**2) + np.sum(W2**2)) / 30
        assert got[p] == pytest.approx(want, rel=1e-10)
    with pytest.raises(ValueError, match="fitness"):
        swarm_fitness(layout, theta, Xs, T, "tanh", "hinge")


def test_epfpg_rejects_a_non_bool_rescale(wifi_data):
    with pytest.raises(ConfigError, match="elm_rescale"):
        EPFPGClassifier(elm_rescale="yes", max_iter=2).fit(wifi_data.X, wifi_data.labels)


def test_epfpg_default_gravity_decay_searches_deeper_than_the_authors(wifi_data):
    # EP-FPG's alpha = 2 (module docstring of rssi.epfpg): the gravitational exploration
    # lasts longer than with the authors' alpha = 20, and the same budget ends at a lower
    # fitness, seed after seed
    X, y = wifi_data.X, wifi_data.labels
    kw = {"n_particles": 40, "max_iter": 300}
    assert EPFPGClassifier().alpha == 2.0
    for seed in range(3):
        slow = EPFPGClassifier(random_state=seed, **kw).fit(X, y).loss_curve_[-1]
        fast = EPFPGClassifier(alpha=20.0, random_state=seed, **kw).fit(X, y).loss_curve_[-1]
        assert slow < 0.95 * fast, (seed, slow, fast)
