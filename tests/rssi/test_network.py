"""The shared network: layout, batched forward pass, swarm fitness, model files."""

from __future__ import annotations

import json

import numpy as np
import pytest

from locmap.errors import DatasetFormatError
from rssi.bp import BPClassifier, BPRegressor
from rssi.elm import ELMClassifier, ELMRegressor
from rssi.epfpg import EPFPGClassifier, EPFPGRegressor
from rssi.network import Layout, forward, load_estimator, save_estimator, softmax
from rssi.psogsa import PSOGSAClassifier, PSOGSARegressor, swarm_mse


def test_layout_pack_unpack_round_trip():
    layout = Layout((3, 5, 4, 2))
    assert layout.n_params == 3 * 5 + 5 + 5 * 4 + 4 + 4 * 2 + 2
    rng = np.random.default_rng(0)
    layers = [(rng.normal(size=(i, o)), rng.normal(size=o)) for i, o in ((3, 5), (5, 4), (4, 2))]
    theta = layout.pack(layers)
    for (W, b), (W2, b2) in zip(layers, layout.unpack(theta)):
        assert np.array_equal(W, W2) and np.array_equal(b, b2.reshape(-1))
    with pytest.raises(ValueError):
        layout.unpack(theta[:-1])


@pytest.mark.parametrize("activation", ["logistic", "tanh", "relu", "identity"])
def test_batched_forward_equals_one_network_at_a_time(activation):
    layout = Layout((4, 6, 3))
    rng = np.random.default_rng(1)
    swarm = rng.normal(size=(5, layout.n_params))
    X = rng.normal(size=(7, 4))
    batched = forward(layout.unpack(swarm), X, activation)
    assert batched.shape == (5, 7, 3)
    ref = {
        "logistic": lambda a: 1.0 / (1.0 + np.exp(-a)),
        "tanh": np.tanh,
        "relu": lambda a: np.maximum(a, 0),
        "identity": lambda a: a,
    }[activation]
    for p in range(5):
        (W1, b1), (W2, b2) = layout.unpack(swarm[p])
        expect = ref(X @ W1 + b1.reshape(-1)) @ W2 + b2.reshape(-1)
        assert np.allclose(batched[p], expect, rtol=1e-12, atol=1e-12)
        assert np.allclose(forward(layout.unpack(swarm[p]), X, activation), expect, atol=1e-12)


def test_swarm_mse_matches_direct_computation_and_chunks(monkeypatch):
    import rssi.psogsa as psogsa

    layout = Layout((3, 4, 2))
    rng = np.random.default_rng(2)
    swarm = rng.normal(size=(9, layout.n_params))
    X, T = rng.normal(size=(11, 3)), rng.normal(size=(11, 2))
    direct = [np.mean((forward(layout.unpack(th), X, "tanh") - T) ** 2) for th in swarm]
    assert np.allclose(swarm_mse(layout, swarm, X, T, "tanh"), direct, rtol=1e-12)
    monkeypatch.setattr(psogsa, "_CHUNK_ELEMENTS", 50)  # forces chunks of 1 particle
    assert np.allclose(swarm_mse(layout, swarm, X, T, "tanh"), direct, rtol=1e-12)
    f32 = swarm_mse(layout, swarm, X, T, "tanh", np.float32)
    assert np.allclose(f32, direct, rtol=1e-5)


def test_softmax_rows():
    z = np.array([[1.0, 2.0, 3.0], [1000.0, 1000.0, -1000.0]])
    p = softmax(z.copy())
    assert np.allclose(p.sum(axis=1), 1.0) and np.all(np.isfinite(p))
    assert np.allclose(p[0], np.exp(z[0]) / np.exp(z[0]).sum())


_SMALL = {
    BPClassifier: {"max_iter": 15},
    BPRegressor: {"max_iter": 15},
    ELMClassifier: {"n_hidden": 15},
    ELMRegressor: {"n_hidden": 15},
    PSOGSAClassifier: {"n_particles": 10, "max_iter": 5},
    PSOGSARegressor: {"n_particles": 10, "max_iter": 5},
    EPFPGClassifier: {"n_particles": 10, "max_iter": 5, "n_elm": 3},
    EPFPGRegressor: {"n_particles": 10, "max_iter": 5, "n_elm": 3},
}


@pytest.mark.parametrize("cls", list(_SMALL), ids=lambda c: c.__name__)
def test_model_file_round_trip(tmp_path, cls, ble_xy, ble_data):
    X, xy = ble_xy
    is_clf = "Classifier" in cls.__name__
    y = ble_data.labels if is_clf else xy
    est = cls(random_state=0, **_SMALL[cls]).fit(X, y)
    path = save_estimator(est, tmp_path / "model.npz")
    # the file holds plain arrays: it opens without pickle support
    with np.load(path, allow_pickle=False) as data:
        assert json.loads(str(data["header"]))["class"] == cls.__name__
    back = load_estimator(path)
    assert type(back) is cls and back.get_params() == est.get_params()
    assert np.array_equal(back.predict(X), est.predict(X))
    assert np.array_equal(back.predict_raw(X), est.predict_raw(X))
    if is_clf:
        assert np.array_equal(back.classes_, est.classes_)
        assert np.array_equal(back.predict_proba(X), est.predict_proba(X))


def test_model_file_errors(tmp_path, wifi_data):
    with pytest.raises(DatasetFormatError, match="no such model file"):
        load_estimator(tmp_path / "missing.npz")
    junk = tmp_path / "junk.npz"
    junk.write_bytes(b"not a zip file")
    with pytest.raises(DatasetFormatError, match="not a readable"):
        load_estimator(junk)
    no_header = tmp_path / "noheader.npz"
    np.savez(no_header, theta=np.zeros(3))
    with pytest.raises(DatasetFormatError, match="header"):
        load_estimator(no_header)
    est = ELMClassifier(n_hidden=5, random_state=0).fit(wifi_data.X, wifi_data.labels)
    path = save_estimator(est, tmp_path / "m.npz")
    with np.load(path) as data:
        arrays = {k: data[k] for k in data.files}
    header = json.loads(str(arrays["header"]))
    header["format_version"] = 99
    arrays["header"] = np.asarray(json.dumps(header))
    np.savez(tmp_path / "v99.npz", **arrays)
    with pytest.raises(DatasetFormatError, match="format version 99"):
        load_estimator(tmp_path / "v99.npz")
    header["format_version"] = 1
    arrays["header"] = np.asarray(json.dumps(header))
    arrays["theta"] = arrays["theta"][:-1]
    np.savez(tmp_path / "short.npz", **arrays)
    with pytest.raises(DatasetFormatError, match="malformed"):
        load_estimator(tmp_path / "short.npz")


@pytest.mark.parametrize("cls", [ELMClassifier, ELMRegressor], ids=lambda c: c.__name__)
def test_unchecked_prediction_equals_predict(cls, ble_xy, ble_data):
    X, xy = ble_xy
    y = ble_data.labels if cls is ELMClassifier else xy[:, 0]
    est = cls(n_hidden=20, random_state=0).fit(X, y)
    assert np.array_equal(est._predict_unchecked(X), est.predict(X))
