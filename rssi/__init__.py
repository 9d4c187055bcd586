"""RSSI fingerprint localization: BP, ELM, PSO-GSA (FPG) and EP-FPG networks, and references.

Modules: :mod:`rssi.datasets` (UCI Wi-Fi and BLE iBeacon files, synthetic fingerprints),
:mod:`rssi.network` (the shared feed-forward network, scikit-learn base, model files),
:mod:`rssi.bp`, :mod:`rssi.elm`, :mod:`rssi.psogsa`, :mod:`rssi.epfpg` (the estimators),
:mod:`rssi.conventional` (multilateration, kNN), :mod:`rssi.methods` (the registry of
RSSI methods every other module looks methods up in), :mod:`rssi.fixes` (fix models),
:mod:`rssi.cache` (trained models, cached), :mod:`rssi.model_files` (fix model files),
:mod:`rssi.localizer` (the ``rssi-*`` localizers), :mod:`rssi.benchmark` and
:mod:`rssi.cli` (``locmap bench rssi``).

The public names below are imported lazily (on first use), so that importing the package,
as the ``locmap`` command does to find its subcommands, stays cheap.
"""

from __future__ import annotations

from locmap._lazy import lazy_exports

__getattr__, __dir__, __all__ = lazy_exports(
    __name__,
    {
        "BLE_NOT_HEARD_DBM": "datasets",
        "RSSIDataset": "datasets",
        "fingerprints_from_log": "datasets",
        "location_code": "datasets",
        "log_distance_rssi": "datasets",
        "parse_location": "datasets",
        "read_ble_ibeacon": "datasets",
        "read_dataset": "datasets",
        "read_uci_wifi": "datasets",
        "synthetic_ble": "datasets",
        "synthetic_fingerprints": "datasets",
        "synthetic_uci_wifi": "datasets",
        "write_ble_ibeacon": "datasets",
        "write_uci_wifi": "datasets",
        "Layout": "network",
        "NetworkEstimator": "network",
        "forward": "network",
        "load_estimator": "network",
        "save_estimator": "network",
        "BPClassifier": "bp",
        "BPRegressor": "bp",
        "ELMClassifier": "elm",
        "ELMRegressor": "elm",
        "PSOGSAClassifier": "psogsa",
        "PSOGSARegressor": "psogsa",
        "psogsa_minimize": "psogsa",
        "swarm_fitness": "psogsa",
        "EPFPGClassifier": "epfpg",
        "EPFPGRegressor": "epfpg",
        "MultilaterationRegressor": "conventional",
        "knn_fingerprinting": "conventional",
        "multilaterate": "conventional",
        "FixModel": "fixes",
        "RSSILocalizer": "localizer",
        "load_fix_model": "model_files",
        "save_fix_model": "model_files",
        "train_fix_model": "fixes",
        "BenchConfig": "benchmark",
        "run_benchmark": "benchmark",
        "RSSI_METHODS": "methods",
        "register_method": "methods",
    },
)
