"""``locmap bench rssi``: the RSSI benchmark from the command line (cheap to import)."""

from __future__ import annotations

import argparse

__all__ = ["configure_bench_rssi"]


def configure_bench_rssi(parser: argparse.ArgumentParser):
    """score BP, ELM, FPG, EP-FPG, kNN and random forest on an RSSI data set (JSON lines)"""
    parser.description = (
        "Score BP, ELM, FPG (PSO-GSA), EP-FPG, kNN and random forest on an RSSI fingerprint "
        "file: stratified k-fold accuracy, regression error in grid cells (BLE: k-fold and a "
        "50/50 split within each location cell), training times, and convergence curves "
        "(PNG). Prints one JSON object per line, then a table. Example: locmap bench rssi "
        "--data ../shared/datasets/wifi_localization.txt --format uci-wifi --out results/rssi"
    )
    parser.add_argument("--data", required=True, help="data file")
    parser.add_argument("--format", required=True, choices=("uci-wifi", "ble"), help="file format")
    parser.add_argument("--out", help="folder for the PNGs, the JSON lines and the table")
    parser.add_argument("--folds", type=int, default=10, help="k of the k-fold CV (10)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument(
        "--methods",
        default="bp,elm,fpg,epfpg,knn,rf",
        help="comma-separated subset of bp,elm,fpg,epfpg,knn,rf (default: all)",
    )
    parser.add_argument("--particles", type=int, default=200, help="FPG/EP-FPG swarm size")
    parser.add_argument(
        "--iterations",
        type=int,
        help="FPG and EP-FPG iterations (default: FPG 500, EP-FPG its own default, 3000)",
    )
    parser.add_argument(
        "--hidden",
        type=int,
        help="hidden neurons of BP, FPG and EP-FPG (default: BP and FPG 20, EP-FPG 10)",
    )
    parser.add_argument("--elm-hidden", type=int, default=100, help="hidden neurons of the ELM")
    parser.add_argument("--epochs", type=int, default=300, help="BP epochs")
    parser.add_argument("--trees", type=int, default=200, help="random forest trees")
    parser.add_argument("--fill-dbm", type=float, default=-100.0, help="value for 'not heard'")
    parser.add_argument("--no-regression", action="store_true", help="classification only")
    parser.add_argument("--no-table", action="store_true", help="JSON lines only")
    return _run


def _run(args: argparse.Namespace) -> int:
    import json

    from rssi.benchmark import BenchConfig, format_table, run_benchmark

    defaults = BenchConfig()
    cfg = BenchConfig(
        folds=args.folds,
        seed=args.seed,
        methods=tuple(m.strip() for m in args.methods.split(",") if m.strip()),
        fill_dbm=args.fill_dbm,
        n_particles=args.particles,
        max_iter=defaults.max_iter if args.iterations is None else args.iterations,
        n_hidden=defaults.n_hidden if args.hidden is None else args.hidden,
        epfpg_iter=args.iterations,
        epfpg_hidden=args.hidden,
        elm_hidden=args.elm_hidden,
        bp_epochs=args.epochs,
        rf_trees=args.trees,
        regression=not args.no_regression,
    )
    result = run_benchmark(args.data, args.format, config=cfg, out_dir=args.out)
    for row in result["rows"]:
        print(json.dumps(row), flush=True)
    if not args.no_table:
        print()
        print(format_table(result["rows"]))
        if result["figures"]:
            print("\nfigures: " + ", ".join(result["figures"]))
    return 0
