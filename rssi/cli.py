"""``locmap bench rssi``: the RSSI benchmark from the command line (cheap to import)."""

from __future__ import annotations

import argparse

from locmap.arguments import at_least_two, finite_float, positive_int, seed

__all__ = ["configure_bench_rssi"]


def configure_bench_rssi(parser: argparse.ArgumentParser):
    """Add the options of ``locmap bench rssi``; return its handler."""
    parser.description = (
        "Score BP, ELM, FPG (PSO-GSA), EP-FPG, kNN and random forest on an RSSI fingerprint "
        "file: stratified k-fold accuracy, regression error in grid cells (BLE: k-fold and a "
        "50/50 split within each location cell), training times, and convergence curves "
        "(PNG). Prints one JSON object per line, then a table. Without --data: the standard "
        "benchmark (the UCI Wi-Fi file from $LOCMAP_DATASETS or ../shared/datasets if "
        "present, a synthetic BLE set, and a line checking the targets). Example: locmap "
        "bench rssi --data ../shared/datasets/wifi_localization.txt --format uci-wifi "
        "--out results/rssi"
    )
    parser.add_argument("--data", help="data file (default: the standard benchmark)")
    parser.add_argument(
        "--format", choices=("uci-wifi", "ble"), help="file format (needed with --data)"
    )
    parser.add_argument(
        "--out",
        help="folder for the PNGs, the JSON lines and the table (default: none with --data; "
        "results/bench_rssi or $LOCMAP_BENCH_OUT for the standard benchmark); written only "
        "when the whole benchmark succeeded",
    )
    parser.add_argument(
        "--force",
        action="store_true",
        help="replace an --out folder that already holds files (as a whole)",
    )
    parser.add_argument(
        "--folds",
        type=at_least_two,
        default=10,
        help="k of the k-fold CV (10; every class needs at least k samples)",
    )
    parser.add_argument("--seed", type=seed, default=0)
    parser.add_argument(
        "--methods",
        help="comma-separated subset of bp,elm,fpg,epfpg,knn,rf (default: all)",
    )
    parser.add_argument("--particles", type=at_least_two, default=200, help="FPG/EP-FPG swarm size")
    parser.add_argument(
        "--iterations",
        type=positive_int,
        help="FPG and EP-FPG iterations (default: FPG 500, EP-FPG its own default, 3000)",
    )
    parser.add_argument(
        "--hidden",
        type=positive_int,
        help="hidden neurons of BP, FPG and EP-FPG (default: BP and FPG 20, EP-FPG 10)",
    )
    parser.add_argument(
        "--elm-hidden", type=positive_int, default=100, help="hidden neurons of the ELM"
    )
    parser.add_argument("--epochs", type=positive_int, default=300, help="BP epochs")
    parser.add_argument("--trees", type=positive_int, default=200, help="random forest trees")
    parser.add_argument(
        "--fill-dbm", type=finite_float, default=-100.0, help="value for 'not heard'"
    )
    parser.add_argument("--no-regression", action="store_true", help="classification only")
    parser.add_argument(
        "--quick",
        action="store_true",
        help="smoke sizes (3 folds, small swarms and forests) where no size is given",
    )
    parser.add_argument("--no-table", action="store_true", help="JSON lines only")
    return _run


def _run(args: argparse.Namespace) -> int:
    import json
    from pathlib import Path

    from locmap.errors import ConfigError
    from locmap.outputs import StagedOutputs, check_output_dir
    from rssi.bench import bench_rssi, default_out_dir, quick_config
    from rssi.benchmark import BenchConfig, format_table, run_benchmark

    # the output folder first, before any data is read (the standard benchmark writes its
    # own folder, which it may replace; an --out that holds files needs --force)
    out = args.out if args.out is not None or args.data is not None else default_out_dir()
    if out is not None:
        check_output_dir(
            out,
            option="--out",
            inputs={"--data": args.data},
            force=args.force or args.out is None,
            resume_flag=None,
        )
    if args.data is not None and args.format is None:
        raise ConfigError("--data needs --format (uci-wifi or ble)")
    defaults = BenchConfig()
    methods = defaults.methods
    if args.methods is not None:
        methods = tuple(m.strip() for m in args.methods.split(",") if m.strip())
    cfg = BenchConfig(
        folds=args.folds,
        seed=args.seed,
        methods=methods,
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
    if args.quick:
        cfg = quick_config(cfg)
    cfg.validate()
    figures: list[str] = []
    if args.data is None:
        rows = bench_rssi(config=cfg, out_dir=out)  # writes its folder all or nothing
    else:
        # every file goes to a temporary folder that replaces --out only on success
        with StagedOutputs() as staged:
            folder = staged.dir(out) if out is not None else None
            result = run_benchmark(args.data, args.format, config=cfg, out_dir=folder)
        rows = result["rows"]
        figures = [str(Path(out) / Path(f).name) for f in result["figures"]]
    for row in rows:
        print(json.dumps(row), flush=True)
    if not args.no_table:
        print()
        print(format_table(rows))
        if figures:
            print("\nfigures: " + ", ".join(figures))
    return 0
