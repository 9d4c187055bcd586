"""Fixtures of the RSSI tests: the rssi-* localizers, synthetic fingerprints, data files."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest

from locmap.localization import register
from rssi import localizer as rssi_localizer
from rssi.datasets import synthetic_ble, synthetic_uci_wifi

#: name -> factory, as the entry points in pyproject.toml will register them
FACTORIES = {
    "rssi-bp": rssi_localizer.rssi_bp,
    "rssi-elm": rssi_localizer.rssi_elm,
    "rssi-psogsa": rssi_localizer.rssi_psogsa,
    "rssi-epfpg": rssi_localizer.rssi_epfpg,
    "rssi-knn": rssi_localizer.rssi_knn,
    "rssi-multilateration": rssi_localizer.rssi_multilateration,
}


def datasets_dir() -> Path:
    """The shared data sets folder: $LOCMAP_DATASETS, else ../shared/datasets beside the repo."""
    env = os.environ.get("LOCMAP_DATASETS")
    if env:
        return Path(env)
    return Path(__file__).resolve().parents[2] / ".." / "shared" / "datasets"


UCI_WIFI = datasets_dir() / "wifi_localization.txt"
needs_uci = pytest.mark.skipif(
    not UCI_WIFI.is_file(), reason=f"UCI Wi-Fi data not found at {UCI_WIFI}"
)


@pytest.fixture(scope="session")
def rssi_registered():
    """Register the rssi-* localizers (until pyproject.toml's entry points list them)."""
    for name, factory in FACTORIES.items():
        register(name, factory, overwrite=True)
    return sorted(FACTORIES)


@pytest.fixture(scope="session")
def wifi_data():
    """A synthetic UCI-Wi-Fi-like set: 4 rooms x 100 samples, 7 access points."""
    return synthetic_uci_wifi(seed=3, n_per_room=100)


@pytest.fixture(scope="session")
def ble_data():
    """A synthetic BLE set: 8 x 6 cells of 3 m, 13 beacons, 12 samples per cell."""
    return synthetic_ble(seed=4)


@pytest.fixture(scope="session")
def ble_xy(ble_data):
    """BLE fingerprints with 'not heard' filled at -100 dBm, and their grid coordinates."""
    return ble_data.filled(-100.0), ble_data.xy


def shuffled_split(n: int, seed: int, test_fraction: float = 0.25):
    rng = np.random.default_rng(seed)
    order = rng.permutation(n)
    k = round(n * test_fraction)
    return order[k:], order[:k]
