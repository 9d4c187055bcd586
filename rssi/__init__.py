"""RSSI fingerprint localization: BP, ELM, PSO-GSA (FPG) and EP-FPG networks, and references.

Modules: :mod:`rssi.datasets` (UCI Wi-Fi and BLE iBeacon files, synthetic fingerprints),
:mod:`rssi.network` (the shared feed-forward network, scikit-learn base, model files),
:mod:`rssi.bp`, :mod:`rssi.elm`, :mod:`rssi.psogsa`, :mod:`rssi.epfpg` (the estimators),
:mod:`rssi.conventional` (multilateration, kNN), :mod:`rssi.localizer` (the ``rssi-*``
localizers), :mod:`rssi.benchmark` and :mod:`rssi.cli` (``locmap bench rssi``).

The public names below are imported lazily (on first use), so that importing the package,
as the ``locmap`` command does to find its subcommands, stays cheap.
"""

from __future__ import annotations

import importlib

_EXPORTS = {
    "BLE_NOT_HEARD_DBM": "rssi.datasets",
    "RSSIDataset": "rssi.datasets",
    "fingerprints_from_log": "rssi.datasets",
    "location_code": "rssi.datasets",
    "log_distance_rssi": "rssi.datasets",
    "parse_location": "rssi.datasets",
    "read_ble_ibeacon": "rssi.datasets",
    "read_dataset": "rssi.datasets",
    "read_uci_wifi": "rssi.datasets",
    "synthetic_ble": "rssi.datasets",
    "synthetic_fingerprints": "rssi.datasets",
    "synthetic_uci_wifi": "rssi.datasets",
    "write_ble_ibeacon": "rssi.datasets",
    "write_uci_wifi": "rssi.datasets",
    "Layout": "rssi.network",
    "NetworkEstimator": "rssi.network",
    "forward": "rssi.network",
    "load_estimator": "rssi.network",
    "save_estimator": "rssi.network",
    "BPClassifier": "rssi.bp",
    "BPRegressor": "rssi.bp",
    "ELMClassifier": "rssi.elm",
    "ELMRegressor": "rssi.elm",
    "PSOGSAClassifier": "rssi.psogsa",
    "PSOGSARegressor": "rssi.psogsa",
    "psogsa_minimize": "rssi.psogsa",
    "swarm_fitness": "rssi.psogsa",
    "EPFPGClassifier": "rssi.epfpg",
    "EPFPGRegressor": "rssi.epfpg",
    "MultilaterationRegressor": "rssi.conventional",
    "knn_fingerprinting": "rssi.conventional",
    "multilaterate": "rssi.conventional",
    "FixModel": "rssi.localizer",
    "RSSILocalizer": "rssi.localizer",
    "load_fix_model": "rssi.localizer",
    "save_fix_model": "rssi.localizer",
    "train_fix_model": "rssi.localizer",
    "BenchConfig": "rssi.benchmark",
    "run_benchmark": "rssi.benchmark",
}

__all__ = sorted(_EXPORTS)


def __getattr__(name: str):
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module 'rssi' has no attribute {name!r}")
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))
