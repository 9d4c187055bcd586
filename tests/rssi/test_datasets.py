"""Readers, writers and the synthetic generator of rssi.datasets."""

from __future__ import annotations

import numpy as np
import pytest

from locmap.errors import DatasetFormatError, InputError
from rssi.datasets import (
    location_code,
    log_distance_rssi,
    parse_location,
    read_ble_ibeacon,
    read_dataset,
    read_uci_wifi,
    synthetic_ble,
    synthetic_fingerprints,
    synthetic_uci_wifi,
    write_ble_ibeacon,
    write_uci_wifi,
)

from .conftest import UCI_WIFI, needs_uci


def test_uci_round_trip(tmp_path, wifi_data):
    path = write_uci_wifi(tmp_path / "wifi.txt", wifi_data.X, wifi_data.labels)
    back = read_uci_wifi(path)
    assert np.array_equal(back.X, wifi_data.X)
    assert np.array_equal(back.labels, wifi_data.labels)
    assert back.format == "uci-wifi" and back.xy is None
    assert back.X.shape == (400, 7)
    # sorted by room, as the public file
    assert np.all(np.diff(back.labels) >= 0)
    assert read_dataset(path, "uci-wifi").X.shape == (400, 7)


def test_ble_round_trip(tmp_path, ble_data):
    path = write_ble_ibeacon(tmp_path / "ble.csv", ble_data.X, ble_data.labels, ble_data.dates)
    head = path.read_text().splitlines()[0]
    assert head == "location,date," + ",".join(f"b{3001 + i}" for i in range(13))
    assert "-200" in path.read_text()  # not heard is written as -200
    back = read_ble_ibeacon(path)
    assert np.array_equal(np.isnan(back.X), np.isnan(ble_data.X))
    assert np.array_equal(back.X[~np.isnan(back.X)], ble_data.X[~np.isnan(ble_data.X)])
    assert np.array_equal(back.labels, ble_data.labels)
    assert np.array_equal(back.xy, ble_data.xy)
    assert np.array_equal(back.dates, ble_data.dates)
    filled = read_ble_ibeacon(path, fill=-110.0)
    assert np.all(filled.X[np.isnan(back.X)] == -110.0)


def test_location_codes():
    assert parse_location("O02") == (15.0, 2.0)
    assert parse_location("A10") == (1.0, 10.0)
    assert location_code(15, 2) == "O02"
    for x in range(1, 27):
        for y in (1, 9, 18):
            assert parse_location(location_code(x, y)) == (x, y)
    for bad in ("", "O", "02", "o02", "OO2", "O-2", "?"):
        with pytest.raises(ValueError):
            parse_location(bad)


def test_synthetic_fingerprints_follow_the_model():
    anchors = np.array([[0.0, 0.0, 0.0], [10.0, 0.0, 0.0]])
    pos = np.array([[1.0, 0.0], [5.0, 0.0], [9.0, 0.0]])
    X, xy = synthetic_fingerprints(anchors, pos, noise_db=0.0, sensitivity_dbm=-np.inf)
    d = np.abs(pos[:, :1] - anchors[:, 0][None])
    assert np.allclose(X, -40.0 - 25.0 * np.log10(d))
    assert np.array_equal(xy, pos)
    # shadowing noise has the requested standard deviation; weak readings are not heard
    Xn, _ = synthetic_fingerprints(anchors, pos, samples_per_position=4000, noise_db=3.0, seed=1)
    resid = Xn - np.repeat(X, 4000, axis=0)
    assert abs(np.nanstd(resid) - 3.0) < 0.1
    far, _ = synthetic_fingerprints(anchors, [[500.0, 0.0]], sensitivity_dbm=-95.0)
    assert np.all(np.isnan(far))
    assert log_distance_rssi(1.0) == -40.0


def test_synthetic_sets_are_seeded():
    a, b = synthetic_ble(seed=5), synthetic_ble(seed=5)
    assert np.array_equal(a.X, b.X, equal_nan=True) and np.array_equal(a.labels, b.labels)
    assert not np.array_equal(a.X, synthetic_ble(seed=6).X, equal_nan=True)
    w = synthetic_uci_wifi(seed=5, n_per_room=20)
    assert sorted(np.unique(w.labels, return_counts=True)[1]) == [20] * 4
    assert np.all(np.isfinite(w.X)) and np.all(w.X == np.rint(w.X))


@pytest.mark.parametrize(
    "text, line, field, words",
    [
        ("", None, None, "empty"),
        ("\n\n", None, None, "empty"),
        ("-64 -56 -61 -66 -71 -82 -81 1\n-64 -56 -61 -66 -71 -82 1\n", 2, None, "8 fields"),
        ("-64 -56 -61 -66 -71 -82 -81 1\n-64 -56 x -66 -71 -82 -81 1\n", 2, "rssi3", "'x'"),
        ("-64 -56 -61 -66 -71 -82 -81 one\n", 1, "room", "room label"),
        ("-64 -56 -61 -66 -71 -82 -81 0\n", 1, "room", ">= 1"),
        ("-64 -56 -61 -66 -71 -82 -81.5 1\n", 1, "rssi7", "integer"),
        ("-64 56 -61 -66 -71 -82 -81 1\n", 1, "rssi", "<= 0"),
    ],
)
def test_uci_malformed(tmp_path, text, line, field, words):
    path = tmp_path / "bad.txt"
    path.write_text(text)
    with pytest.raises(DatasetFormatError) as info:
        read_uci_wifi(path)
    err = info.value
    assert err.path == str(path) and err.line == line and err.field == field
    assert words in str(err) and str(path) in str(err)


_BLE_HEAD = "location,date,b3001,b3002,b3003\n"


@pytest.mark.parametrize(
    "text, line, field, words",
    [
        ("", None, None, "empty"),
        (_BLE_HEAD, None, None, "no samples"),
        ("loc,date,b3001\nO02,10-18-2016 11:15:21,-70\n", 1, None, "header"),
        (_BLE_HEAD + "O02,10-18-2016 11:15:21,-200,-70\n", 2, None, "5 columns"),
        (_BLE_HEAD + "O02,d,-200,-70,-80\nO03,d,-200,abc,-80\n", 3, "b3002", "'abc'"),
        (_BLE_HEAD + "O02,d,-200,-70,-80\n?,d,-200,-70,-80\n", 3, "location", "location code"),
        (_BLE_HEAD + "O2X,d,-200,-70,-80\n", 2, "location", "location code"),
        (_BLE_HEAD + "O02,,-200,-70,-80\n", 2, "date", "empty date"),
        (_BLE_HEAD + "O02,d,-200,70,-80\n", 2, "b3002", "<= 0"),
    ],
)
def test_ble_malformed(tmp_path, text, line, field, words):
    path = tmp_path / "bad.csv"
    path.write_text(text)
    with pytest.raises(DatasetFormatError) as info:
        read_ble_ibeacon(path)
    err = info.value
    assert err.path == str(path) and err.line == line and err.field == field
    assert words in str(err)


def test_missing_file_and_unknown_format(tmp_path):
    with pytest.raises(DatasetFormatError, match="no such file"):
        read_uci_wifi(tmp_path / "nope.txt")
    with pytest.raises(InputError, match="unknown RSSI dataset format"):
        read_dataset(tmp_path / "x", "csv")
    with pytest.raises(InputError, match="no 'not heard'"):
        write_uci_wifi(tmp_path / "w.txt", np.full((2, 7), np.nan), [1, 2])


@needs_uci
def test_real_uci_file():
    ds = read_uci_wifi(UCI_WIFI)
    assert ds.X.shape == (2000, 7)
    rooms, counts = np.unique(ds.labels, return_counts=True)
    assert rooms.tolist() == [1, 2, 3, 4] and counts.tolist() == [500] * 4
    assert np.all(np.diff(ds.labels) >= 0)  # sorted by room: splits must be stratified
    assert -100 <= ds.X.min() and ds.X.max() < 0


@needs_uci
def test_real_uci_file_is_learnable_with_a_stratified_split():
    from sklearn.model_selection import train_test_split

    from rssi.elm import ELMClassifier

    ds = read_uci_wifi(UCI_WIFI)
    Xtr, Xte, ytr, yte = train_test_split(
        ds.X, ds.labels, test_size=0.2, stratify=ds.labels, random_state=0
    )
    assert np.array_equal(np.unique(yte, return_counts=True)[1], [100] * 4)
    est = ELMClassifier(n_hidden=100, alpha=1e-3, random_state=0).fit(Xtr, ytr)
    assert est.score(Xte, yte) > 0.95
