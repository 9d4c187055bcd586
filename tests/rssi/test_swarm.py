"""PSO-GSA (Eq. 4.19) against a plain loop, its convergence, and EP-FPG's ELM-seeded swarm."""

from __future__ import annotations

import numpy as np
import pytest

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
    X, y = wifi_data.X, wifi_data.labels
    est = EPFPGClassifier(
        n_hidden=12, n_particles=40, max_iter=30, n_elm=6, swarm_dtype="float64", random_state=0
    ).fit(X, y)
    assert len(est.elm_random_states_) == 6
    T = np.eye(4)[np.searchsorted(est.classes_, y)]
    elm_mse = []
    for k, seed in enumerate(est.elm_random_states_):
        # the public ELM estimator with the recorded seed gives particle k, bit for bit
        elm = ELMClassifier(n_hidden=12, alpha=est.elm_alpha, random_state=seed).fit(X, y)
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


def test_epfpg_first_fitness_in_float32_and_regression(ble_xy):
    X, xy = ble_xy
    est = EPFPGRegressor(n_hidden=10, n_particles=30, max_iter=10, n_elm=4, random_state=1)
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
    ep = EPFPGClassifier(n_elm=0, **kw).fit(X, y)
    fpg = PSOGSAClassifier(**kw).fit(X, y)
    assert np.array_equal(ep.params_vector(), fpg.params_vector())
    assert np.array_equal(ep.loss_curve_, fpg.loss_curve_)


def test_epfpg_starts_far_ahead_of_fpg(wifi_data):
    X, y = wifi_data.X, wifi_data.labels
    kw = {"n_hidden": 10, "n_particles": 40, "max_iter": 40, "random_state": 2}
    ep = EPFPGClassifier(**kw).fit(X, y)
    fpg = PSOGSAClassifier(**kw).fit(X, y)
    assert ep.loss_curve_[0] < 0.5 * fpg.loss_curve_[0]
    assert ep.loss_curve_[-1] < fpg.loss_curve_[-1]
    assert ep.train_curve_[0] > fpg.train_curve_[0] + 0.2
