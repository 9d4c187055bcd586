"""The ``rssi`` benchmark (``locmap bench rssi``): every RSSI method on two data sets.

On the UCI Wireless Indoor Localization file (``$LOCMAP_DATASETS/wifi_localization.txt``,
default ``../shared/datasets`` from the working directory, i.e. beside a source checkout;
a ``rssi_dataset`` row with ``skipped`` when absent): stratified 10-fold accuracy, training
time on 1800 rows, and the convergence comparison. On a synthetic BLE iBeacon set (written
to a temporary file and read back, so that the BLE reader is exercised): classification, and
regression in grid cells (10-fold and the EP-FPG authors' 50/50 split within each location
cell). Convergence PNGs go to ``results/bench_rssi`` (or ``$LOCMAP_BENCH_OUT``). The last row,
``rssi_targets``, checks the targets on the UCI data.

The scoring itself is :func:`rssi.benchmark.run_benchmark`.
"""

from __future__ import annotations

import dataclasses
import os
import tempfile
from pathlib import Path

__all__ = ["QUICK", "bench_rssi", "datasets_dir", "default_out_dir", "quick_config"]

#: The smoke sizes of ``quick`` (fields of :class:`rssi.benchmark.BenchConfig`).
QUICK = {
    "folds": 3,
    "n_particles": 50,
    "max_iter": 100,
    "epfpg_iter": 100,
    "bp_epochs": 50,
    "rf_trees": 50,
}


def datasets_dir() -> Path:
    """The shared data sets folder: ``$LOCMAP_DATASETS``, else ``../shared/datasets``."""
    env = os.environ.get("LOCMAP_DATASETS")
    return Path(env) if env else Path("..") / "shared" / "datasets"


def default_out_dir() -> Path:
    """The standard benchmark's folder: ``$LOCMAP_BENCH_OUT``, else ``results/bench_rssi``."""
    return Path(os.environ.get("LOCMAP_BENCH_OUT") or Path("results") / "bench_rssi")


def _targets(rows: list[dict]) -> dict:
    """The issue's targets on the UCI data, measured."""
    by = {
        (r["dataset"], r["task"], r["method"]): r
        for r in rows
        if r["bench"] == "rssi" and r["dataset"] == "wifi_localization"
    }
    ep = by.get(("wifi_localization", "classification", "epfpg"))
    knn = by.get(("wifi_localization", "classification", "knn"))
    conv = [
        r
        for r in rows
        if r["bench"] == "rssi_convergence"
        and r["dataset"] == "wifi_localization"
        and r["task"] == "classification"
    ]
    out = {"bench": "rssi_targets"}
    if ep:
        out["epfpg_accuracy"] = ep["mean"]
        out["epfpg_accuracy_ge_0.985"] = ep["mean"] >= 0.985
        out["epfpg_fit_s_max_1800_rows"] = ep["fit_s_max"]
        out["epfpg_fit_under_60_s"] = ep["fit_s_max"] < 60.0
    if knn:
        out["knn_accuracy"] = knn["mean"]
    for r in conv:
        if r.get("target") not in ("bp_final", "bp_final_train"):
            continue
        sfx = "" if r["target"] == "bp_final" else "_train_fold"
        out[f"epfpg_reaches_bp{sfx}_in_fewer_evals_than_fpg"] = r.get("epfpg_faster_than_fpg")
        out[f"epfpg_evals_to_bp{sfx}"] = r.get("epfpg_evals_to_target")
        out[f"fpg_evals_to_bp{sfx}"] = r.get("fpg_evals_to_target")
    return out


def bench_rssi(
    *,
    quick: bool = False,
    config=None,
    out_dir: str | os.PathLike | None = None,
    datasets: str | os.PathLike | None = None,
) -> list[dict]:
    """Score every method on the UCI Wi-Fi file (if present) and a synthetic BLE set.

    Parameters
    ----------
    quick : bool
        The smoke sizes of :data:`QUICK` (3 folds, small swarms and forests).
    config : rssi.benchmark.BenchConfig, optional
        The settings (default: the full benchmark, or :data:`QUICK` with ``quick``).
    out_dir : path, optional
        Folder for the convergence PNGs and the tables (``$LOCMAP_BENCH_OUT``, else
        ``results/bench_rssi``); replaced as a whole, and only when every data set was
        scored.
    datasets : path, optional
        Folder holding ``wifi_localization.txt`` (default: :func:`datasets_dir`).

    Returns
    -------
    list of dict
        The UCI rows (or a ``rssi_dataset`` row saying it was skipped), the BLE rows, and a
        last ``rssi_targets`` row.
    """
    from locmap.outputs import StagedOutputs
    from rssi.benchmark import BenchConfig, check_benchmark_data, run_benchmark
    from rssi.datasets import read_ble_ibeacon, read_dataset, synthetic_ble, write_ble_ibeacon

    cfg = config if config is not None else BenchConfig(**(QUICK if quick else {}))
    cfg.validate()
    out_dir = default_out_dir() if out_dir is None else Path(out_dir)
    rows: list[dict] = []
    uci = Path(datasets if datasets is not None else datasets_dir()) / "wifi_localization.txt"
    # both data sets are read and checked before either is scored, and the folder is
    # replaced only when both succeeded (a failure keeps the earlier results)
    with tempfile.TemporaryDirectory() as tmp, StagedOutputs() as staged:
        sets = []
        if uci.is_file():
            sets.append(read_dataset(uci, "uci-wifi"))
        ds = synthetic_ble(seed=0)
        path = write_ble_ibeacon(Path(tmp) / "synthetic_ble.csv", ds.X, ds.labels, ds.dates)
        sets.append(read_ble_ibeacon(path))
        for data in sets:
            check_benchmark_data(data, cfg)
        folder = staged.dir(out_dir)
        if not uci.is_file():
            rows.append({"bench": "rssi_dataset", "skipped": f"{uci} not found"})
        for data in sets:
            rows += run_benchmark(data, config=cfg, out_dir=folder)["rows"]
    rows.append(_targets(rows))
    return rows


def quick_config(config):
    """``config`` with the :data:`QUICK` sizes wherever it keeps the full benchmark's value."""
    from rssi.benchmark import BenchConfig

    full = BenchConfig()
    return dataclasses.replace(
        config, **{k: v for k, v in QUICK.items() if getattr(config, k) == getattr(full, k)}
    )
