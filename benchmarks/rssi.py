"""RSSI benchmark: BP, ELM, FPG, EP-FPG, kNN and random forest. One JSON object a line.

On the UCI Wireless Indoor Localization file (``$LOCMAP_DATASETS/wifi_localization.txt``,
default ``../shared/datasets`` beside the repository; skipped with a note when absent):
stratified 10-fold accuracy, training time on 1800 rows, and the convergence comparison.
On a synthetic BLE iBeacon set (written to a temporary file and read back, so the BLE reader
is exercised): classification, and regression in grid cells (10-fold and the EP-FPG
authors' 50/50 split within each location cell). Convergence PNGs go to
``results/bench_rssi`` (or ``$LOCMAP_BENCH_OUT``). The last line checks the targets.

Run: .venv/bin/python -m benchmarks.rssi [--quick]   (or .venv/bin/python benchmarks/rssi.py)
"""

from __future__ import annotations

import json
import os
import sys
import tempfile
from pathlib import Path

# This script is named like the package it benchmarks, and Python puts the script's folder
# first on sys.path: drop it, so that `import rssi` finds the package, not this file.
_HERE = Path(__file__).resolve().parent
sys.path[:] = [p for p in sys.path if Path(p or ".").resolve() != _HERE]

from rssi.benchmark import BenchConfig, run_benchmark  # noqa: E402
from rssi.datasets import read_ble_ibeacon, synthetic_ble, write_ble_ibeacon  # noqa: E402

ROOT = _HERE.parent


def _datasets_dir() -> Path:
    env = os.environ.get("LOCMAP_DATASETS")
    return Path(env) if env else ROOT / ".." / "shared" / "datasets"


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


def main(argv: list[str]) -> None:
    quick = "--quick" in argv
    cfg = BenchConfig()
    if quick:
        cfg = BenchConfig(
            folds=3, n_particles=50, max_iter=100, epfpg_iter=100, bp_epochs=50, rf_trees=50
        )
    out_dir = Path(os.environ.get("LOCMAP_BENCH_OUT", ROOT / "results" / "bench_rssi"))
    rows: list[dict] = []
    uci = _datasets_dir() / "wifi_localization.txt"
    if uci.is_file():
        res = run_benchmark(uci, "uci-wifi", config=cfg, out_dir=out_dir)
        rows += res["rows"]
    else:
        rows.append({"bench": "rssi_dataset", "skipped": f"{uci} not found"})
    for r in rows:
        print(json.dumps(r), flush=True)
    with tempfile.TemporaryDirectory() as tmp:
        ds = synthetic_ble(seed=0)
        path = write_ble_ibeacon(Path(tmp) / "synthetic_ble.csv", ds.X, ds.labels, ds.dates)
        res = run_benchmark(read_ble_ibeacon(path), config=cfg, out_dir=out_dir)
    for r in res["rows"]:
        print(json.dumps(r), flush=True)
    rows += res["rows"]
    print(json.dumps(_targets(rows)), flush=True)


if __name__ == "__main__":
    main(sys.argv[1:])
