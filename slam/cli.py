"""``locmap bench slam``: the SLAM benchmarks as JSON lines and a table (cheap to import)."""

from __future__ import annotations

import argparse

from locmap.arguments import positive_int, seed

__all__ = ["configure_bench_slam"]

# the groups of slam.bench.GROUPS (not imported: this module must stay cheap to import)
_GROUPS = ("accuracy", "ekf", "fastslam", "isam2")


def configure_bench_slam(parser: argparse.ArgumentParser):
    """Add the options of ``locmap bench slam``; return its handler."""
    parser.description = (
        "SLAM benchmarks, one JSON object per line, then a table per benchmark. "
        "accuracy: ATE / RPE / landmark error / spurious landmarks / NEES over Monte Carlo runs "
        "of the PythonRobotics-like scenario; ekf: update cost for K landmarks against "
        "filterpy's dense update; fastslam: ms per step for M particles; isam2: ms per step. "
        "Example: locmap bench slam --what ekf --what isam2"
    )
    parser.add_argument(
        "--what",
        action="append",
        choices=_GROUPS,
        help="benchmark to run (repeatable; default: all)",
    )
    parser.add_argument(
        "--runs", type=positive_int, default=50, help="Monte Carlo runs (default 50)"
    )
    parser.add_argument("--seed", type=seed, default=0, help="in [0, 2**32 - 1] (default 0)")
    parser.add_argument(
        "--workers", type=positive_int, default=1, help="processes for the Monte Carlo runs"
    )
    parser.add_argument("--log", help="also score every SLAM localizer on this SensorLog (HDF5)")
    parser.add_argument(
        "--quick", action="store_true", help="small sizes (a smoke test, not the reported figures)"
    )
    parser.add_argument("--no-table", action="store_true", help="JSON lines only")
    return _run


def _run(args: argparse.Namespace) -> int:
    import os
    from itertools import groupby

    from locmap.bench import format_table, json_line
    from locmap.errors import InputError
    from slam.bench import bench_slam

    if args.log is not None and not os.path.isfile(args.log):
        # before any benchmark runs: a missing log or a folder is one line naming it
        what = "is a folder, not a SensorLog file" if os.path.isdir(args.log) else "not found"
        raise InputError(f"--log {args.log}: {what}")
    rows = bench_slam(
        quick=args.quick,
        what=args.what,
        runs=args.runs,
        seed=args.seed,
        workers=args.workers,
        log=args.log,
    )
    for row in rows:
        print(json_line(row), flush=True)
    if not args.no_table:
        # one table per benchmark: each group's rows share their "bench"
        for _, group in groupby(rows, key=lambda r: r["bench"]):
            print()
            print(format_table([{k: v for k, v in r.items() if k != "bench"} for r in group]))
    return 0
