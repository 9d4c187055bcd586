"""The network estimators: scikit-learn's estimator checks, accuracy, determinism, closed forms.

scikit-learn's ``check_estimator`` suite runs on each of the eight estimators (small
settings). Two checks report themselves skipped in this environment, not by our choice:
``check_classifier_data_not_an_array`` (pandas is not installed) and ``check_array_api_input``
(SCIPY_ARRAY_API is not set; the estimators do not claim array-API support). No check is
marked as an expected failure.
"""

from __future__ import annotations

import numpy as np
import pytest
from sklearn.utils.estimator_checks import parametrize_with_checks

from locmap.errors import ConfigError
from rssi.bp import BPClassifier, BPRegressor
from rssi.elm import ELMClassifier, ELMRegressor
from rssi.epfpg import EPFPGClassifier, EPFPGRegressor
from rssi.psogsa import PSOGSAClassifier, PSOGSARegressor

from .conftest import shuffled_split

_CHECKED = [
    BPClassifier(max_iter=10),
    BPRegressor(max_iter=10),
    ELMClassifier(n_hidden=30),
    ELMRegressor(n_hidden=30),
    # 30 particles x 60 iterations is what check_classifiers_train's accuracy > 0.83 on
    # its blobs needs; 20 x 20 is not enough for plain PSO-GSA
    PSOGSAClassifier(n_particles=30, max_iter=60),
    PSOGSARegressor(n_particles=20, max_iter=20),
    EPFPGClassifier(n_particles=20, max_iter=20, n_elm=5),
    EPFPGRegressor(n_particles=20, max_iter=20, n_elm=5),
]


@parametrize_with_checks(_CHECKED)
def test_sklearn_contract(estimator, check):
    check(estimator)


# settings for the accuracy tests: small enough for the test budget
_CLASSIFIERS = {
    "bp": lambda s: BPClassifier(max_iter=100, random_state=s),
    "elm": lambda s: ELMClassifier(n_hidden=60, alpha=1e-3, random_state=s),
    "fpg": lambda s: PSOGSAClassifier(n_hidden=10, n_particles=60, max_iter=150, random_state=s),
    "epfpg": lambda s: EPFPGClassifier(n_hidden=10, n_particles=60, max_iter=150, random_state=s),
}
_REGRESSORS = {
    "bp": lambda s: BPRegressor(max_iter=100, random_state=s),
    "elm": lambda s: ELMRegressor(n_hidden=60, alpha=1e-3, random_state=s),
    "fpg": lambda s: PSOGSARegressor(n_hidden=10, n_particles=60, max_iter=150, random_state=s),
    "epfpg": lambda s: EPFPGRegressor(n_hidden=10, n_particles=60, max_iter=150, random_state=s),
}


@pytest.mark.parametrize("method", list(_CLASSIFIERS))
def test_classifiers_beat_chance_widely(method, wifi_data):
    tr, te = shuffled_split(len(wifi_data), seed=0)
    X, y = wifi_data.X, wifi_data.labels
    est = _CLASSIFIERS[method](0).fit(X[tr], y[tr], eval_set=(X[te], y[te]))
    acc = float(np.mean(est.predict(X[te]) == y[te]))
    assert acc > 0.8, f"{method}: held-out accuracy {acc:.3f} (chance 0.25)"
    # the recorded curve ends at the same held-out accuracy, and eval_set did not train
    assert est.validation_curve_[-1] == pytest.approx(acc)
    assert est.validation_curve_.shape == est.loss_curve_.shape == est.n_evals_curve_.shape
    proba = est.predict_proba(X[te])
    assert np.allclose(proba.sum(axis=1), 1.0)
    assert np.array_equal(est.classes_[np.argmax(proba, axis=1)], est.predict(X[te]))


@pytest.mark.parametrize("method", list(_REGRESSORS))
def test_regressors_beat_the_mean_widely(method, ble_xy):
    X, xy = ble_xy
    tr, te = shuffled_split(len(X), seed=1)
    est = _REGRESSORS[method](0).fit(X[tr], xy[tr])
    err = np.mean(np.sum((est.predict(X[te]) - xy[te]) ** 2, axis=1))
    baseline = np.mean(np.sum((xy[tr].mean(axis=0) - xy[te]) ** 2, axis=1))
    assert err < 0.3 * baseline, f"{method}: {err:.2f} cells^2 vs mean-predictor {baseline:.2f}"


@pytest.mark.parametrize("make", [*_CLASSIFIERS.values()], ids=list(_CLASSIFIERS))
def test_random_state_fixes_the_result(make, wifi_data):
    X, y = wifi_data.X[::4], wifi_data.labels[::4]
    a, b, c = make(7).fit(X, y), make(7).fit(X, y), make(8).fit(X, y)
    assert np.array_equal(a.params_vector(), b.params_vector())
    assert np.array_equal(a.loss_curve_, b.loss_curve_)
    assert not np.array_equal(a.params_vector(), c.params_vector())


def test_elm_output_layer_is_the_least_squares_solution(wifi_data):
    X, y = wifi_data.X, wifi_data.labels
    est = ELMClassifier(n_hidden=40, alpha=0.0, random_state=0).fit(X, y)
    (W, b), (beta, bias) = est.layout_.unpack(est.params_vector())
    Xs = est.scaler_.transform(X)
    H = 1.0 / (1.0 + np.exp(-(Xs @ W + b.reshape(-1))))
    H1 = np.column_stack([H, np.ones(len(H))])
    T = np.eye(4)[np.searchsorted(est.classes_, y)]
    resid = H1 @ np.vstack([beta, bias]) - T
    # normal equations: the residual is orthogonal to every column of [H, 1]
    assert np.abs(H1.T @ resid).max() < 1e-8 * len(X)
    ref = np.linalg.lstsq(H1, T, rcond=None)[0]
    assert np.allclose(H1 @ np.vstack([beta, bias]), H1 @ ref, atol=1e-8)
    assert est.loss_curve_[0] == pytest.approx(np.mean(resid**2), rel=1e-12)


def test_elm_with_as_many_neurons_as_samples_interpolates():
    rng = np.random.default_rng(0)
    X, y = rng.normal(size=(30, 3)), rng.normal(size=30)
    est = ELMRegressor(n_hidden=40, alpha=0.0, random_state=0).fit(X, y)
    assert np.allclose(est.predict(X), y, atol=1e-6)
    ridge = ELMRegressor(n_hidden=40, alpha=10.0, random_state=0).fit(X, y)
    assert np.abs(ridge.predict(X) - y).max() > 1e-3  # the penalty shrinks the fit


def test_bp_training_loss_falls_and_regressor_fits_a_smooth_function():
    rng = np.random.default_rng(0)
    X = rng.uniform(-2, 2, size=(300, 2))
    y = np.column_stack([np.sin(X[:, 0]), X[:, 0] * X[:, 1]])
    est = BPRegressor(hidden_layer_sizes=(32,), max_iter=200, random_state=0).fit(X, y)
    assert est.loss_curve_[-1] < 0.05 * est.loss_curve_[0]
    assert np.sqrt(np.mean((est.predict(X) - y) ** 2)) < 0.1
    assert est.n_evals_curve_.tolist() == list(range(1, 201))


def test_bp_binary_classifier_has_two_logits(wifi_data):
    keep = wifi_data.labels <= 2
    X, y = wifi_data.X[keep], wifi_data.labels[keep]
    est = BPClassifier(max_iter=40, random_state=0).fit(X, y)
    assert est.predict_raw(X).shape == (len(X), 2)
    assert np.mean(est.predict(X) == y) > 0.9


@pytest.mark.parametrize(
    "est, match",
    [
        (ELMClassifier(n_hidden=0), "n_hidden"),
        (ELMClassifier(activation="softsign"), "activation"),
        (ELMRegressor(alpha=-1.0), "alpha"),
        (PSOGSAClassifier(n_particles=1), "n_particles"),
        (PSOGSARegressor(w_start=float("nan")), "w_start"),
        (PSOGSARegressor(swarm_dtype="float16"), "swarm_dtype"),
        (EPFPGClassifier(n_particles=5, n_elm=6), "n_elm"),
        (EPFPGClassifier(elm_velocity_damping=2.0), "elm_velocity_damping"),
        (BPClassifier(hidden_layer_sizes=()), "hidden_layer_sizes"),
        (BPClassifier(solver="lbfgs"), "solver"),
        (BPRegressor(loss="cross_entropy"), "loss"),
        (ELMClassifier(random_state=-3), "random_state"),
    ],
)
def test_bad_parameters_raise_config_errors_in_fit(est, match, wifi_data):
    with pytest.raises(ConfigError, match=match):
        est.fit(wifi_data.X[:40], wifi_data.labels[:40])
