"""``locmap bench slam``: the SLAM benchmarks as JSON lines and a table (cheap to import)."""

from __future__ import annotations

import argparse

__all__ = ["configure_bench_slam"]

_GROUPS = ("accuracy", "ekf", "fastslam", "isam2")


def configure_bench_slam(parser: argparse.ArgumentParser):
    """SLAM benchmarks: accuracy (Monte Carlo), EKF / FastSLAM scaling, iSAM2 step cost."""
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
    parser.add_argument("--runs", type=int, default=50, help="Monte Carlo runs (default 50)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--workers", type=int, default=1, help="processes for the Monte Carlo runs")
    parser.add_argument("--log", help="also score every SLAM localizer on this SensorLog (HDF5)")
    parser.add_argument(
        "--quick", action="store_true", help="small sizes (a smoke test, not the reported figures)"
    )
    parser.add_argument("--no-table", action="store_true", help="JSON lines only")
    return _run


def _run(args: argparse.Namespace) -> int:
    import json

    from locmap.errors import ConfigError
    from locmap.pipeline import format_table
    from slam import bench

    if args.runs < 1:
        raise ConfigError(f"--runs must be >= 1, got {args.runs}")
    if args.workers < 1:
        raise ConfigError(f"--workers must be >= 1, got {args.workers}")
    what = tuple(args.what or _GROUPS)
    log = None
    if args.log:
        from locmap.sensorlog import read_sensorlog

        log = read_sensorlog(args.log, frames=False)
    groups: list[list[dict]] = []
    if log is not None:
        groups.append(bench.bench_log(log, seed=args.seed))
    if args.quick:
        runs = min(args.runs, 2)
        if "isam2" in what:
            groups.append(bench.bench_isam2(seed=args.seed, n_steps=60, n_landmarks=20))
        if "ekf" in what:
            groups.append(bench.bench_ekf_scaling((10, 50), seed=args.seed))
        if "fastslam" in what:
            groups.append(bench.bench_fastslam_scaling((20,), (20,), seed=args.seed, n_steps=3))
        if "accuracy" in what:
            groups.append(
                bench.bench_accuracy(
                    runs,
                    seed=args.seed,
                    associations=("known",),
                    localizers=("dead-reckoning", "ekf-slam"),
                )
            )
    else:
        if "isam2" in what:
            groups.append(bench.bench_isam2(seed=args.seed))
        if "ekf" in what:
            groups.append(bench.bench_ekf_scaling(seed=args.seed))
            groups.append(bench.bench_ekf_large_log(seed=args.seed))
        if "fastslam" in what:
            groups.append(bench.bench_fastslam_scaling(seed=args.seed))
        if "accuracy" in what:
            groups.append(bench.bench_accuracy(args.runs, seed=args.seed, workers=args.workers))
    for rows in groups:
        for row in rows:
            print(json.dumps(_json_safe(row)), flush=True)
    if not args.no_table:
        for rows in groups:
            if rows:
                print()
                print(format_table([{k: v for k, v in r.items() if k != "bench"} for r in rows]))
    return 0


def _json_safe(row: dict) -> dict:
    """NaN (no value, e.g. no landmark map for dead reckoning) as null: strict JSON."""
    return {k: (None if isinstance(v, float) and v != v else v) for k, v in row.items()}
