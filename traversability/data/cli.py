"""CLI provider of ``locmap collect``, ``locmap strips`` and ``locmap repeat``.

``collect`` runs the physics trials, ``strips`` cuts strip datasets, ``repeat`` measures how
repeatable the trial labels are.

Cheap to import: pybullet, h5py and scipy load inside the handlers.
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

from locmap.errors import DatasetFormatError, InputError

__all__ = ["configure_collect", "configure_repeat", "configure_strips"]


def _add_run_args(parser: argparse.ArgumentParser) -> None:
    """--workers, --scheduler and --progress of the commands that run trials."""
    parser.add_argument("--workers", type=int, default=1, help="local processes (1)")
    parser.add_argument("--scheduler", help="Dask scheduler address (host:port) or 'local-cluster'")
    parser.add_argument(
        "--progress",
        action=argparse.BooleanOptionalAction,
        default=None,
        help="progress bar on stderr (default: when stderr is a terminal)",
    )


def _check_at_least_one(args: argparse.Namespace, names) -> None:
    for name in names:
        v = getattr(args, name)
        if v is not None and v < 1:
            raise InputError(f"--{name.replace('_', '-')}: must be >= 1, got {v}")


def configure_collect(parser: argparse.ArgumentParser):
    """run the physics trials of a world (resumable, parallel)"""  # noqa: D400, D403
    parser.description = (
        "Run every planned traversability trial of a world (4 m cells x 8 headings, 4 on "
        "mars) in pybullet, in shards that survive a kill. Example: locmap collect --world "
        "lunar-v0 --out trials/ --workers 2; continue a stopped run with --resume."
    )
    parser.add_argument("--world", required=True, help="registered world id or .toml file")
    parser.add_argument("--out", required=True, help="collection directory (trials.h5 inside)")
    _add_run_args(parser)
    parser.add_argument("--resume", action="store_true", help="continue the collection in --out")
    parser.add_argument("--max-trials", type=int, help="only the first N trials of the plan")
    parser.add_argument("--seed", type=int, help="world seed (default: the world's)")
    parser.add_argument(
        "--shard-size", type=int, default=64, help="trials per shard: what a kill can cost (64)"
    )
    parser.add_argument(
        "--collision-resolution",
        type=float,
        help="heightfield cell size of the trials' local worlds in m (0.05)",
    )
    return _cmd_collect


def _summary_line(trials, out: Path, seconds: float) -> str:
    s = trials.summary()
    fails = ", ".join(
        f"{name} {count}" for name, count in s["fail_types"].items() if count and name != "none"
    )
    rate = 100.0 * s["traversable_fraction"] if s["n"] else float("nan")
    t = s["time_s"]
    return (
        f"{s['n']} trials of {s['world_id']} in {out}: {rate:.1f} % traversable "
        f"(fail types: {fails or 'none'}); successful times median {t['median']:.2f} s "
        f"(p5 {t['p5']:.2f}, p95 {t['p95']:.2f}); {seconds:.1f} s"
    )


def _cmd_collect(args: argparse.Namespace) -> int:
    import time

    from locmap.sim.registry import world_spec
    from traversability.data.collection import collect_world
    from traversability.data.trials import TrialParams

    spec = world_spec(args.world)  # unknown world: one-line error before anything is written
    _check_at_least_one(args, ("workers", "max_trials", "shard_size"))
    if args.seed is not None and args.seed < 0:
        raise InputError(f"--seed: must be >= 0, got {args.seed}")
    kw = {}
    if args.collision_resolution is not None:
        kw["collision_resolution_m"] = args.collision_resolution
    params = TrialParams(**kw)
    t0 = time.perf_counter()
    trials = collect_world(
        spec,
        args.out,
        seed=args.seed,
        workers=args.workers,
        scheduler=args.scheduler,
        resume=args.resume,
        max_trials=args.max_trials,
        progress=args.progress,
        params=params,
        shard_size=args.shard_size,
    )
    print(_summary_line(trials, Path(args.out), time.perf_counter() - t0))
    return 0


def configure_strips(parser: argparse.ArgumentParser):
    """cut the strip dataset of a trial collection from a height map"""  # noqa: D400, D403
    parser.description = (
        "Cut the 8.5 m x 4 m strip of every trial from a height map (the world's truth or "
        "one built by 'locmap map') and write a StripDataset. Example: locmap strips "
        "--trials trials/ --map map.npz --out strips.h5"
    )
    parser.add_argument("--trials", required=True, help="collection directory or TrialSet .h5")
    src = parser.add_mutually_exclusive_group(required=True)
    src.add_argument("--map", help="HeightMap .npz (locmap map, or a saved truth)")
    src.add_argument("--truth", action="store_true", help="use the world's own truth map")
    parser.add_argument("--out", required=True, help="StripDataset .h5 to write")
    parser.add_argument("--method", choices=("clough-tocher", "bilinear"), default="clough-tocher")
    parser.add_argument("--workers", type=int, default=1, help="processes (Clough-Tocher)")
    parser.add_argument("--localizer", help="localizer the map was built with (provenance)")
    parser.add_argument("--map-id", help="map id stored in the dataset (default: file name)")
    return _cmd_strips


def _trials_path(arg: str) -> Path:
    from traversability.data.shards import MANIFEST_NAME, MERGED_NAME

    p = Path(arg)
    if p.is_dir():
        merged = p / MERGED_NAME
        if not merged.is_file():
            what = (
                "the collection is not finished (run 'locmap collect --resume')"
                if (p / MANIFEST_NAME).is_file()
                else "not a trial collection"
            )
            raise DatasetFormatError(f"no {MERGED_NAME}: {what}", path=p)
        return merged
    if not p.exists():
        raise DatasetFormatError("no such trials folder or file", path=p)
    return p


def _cmd_strips(args: argparse.Namespace) -> int:
    from locmap.heightmap import HeightMap
    from traversability.data.collection import strips_from_trials
    from traversability.data.trialset_io import read_trialset

    if args.workers < 1:
        raise InputError(f"--workers: must be >= 1, got {args.workers}")
    trials = read_trialset(_trials_path(args.trials))
    if args.truth:
        from locmap.sim.terrain import get_terrain

        if not trials.world_id:
            raise DatasetFormatError("the TrialSet names no world; give --map", path=args.trials)
        hm = get_terrain(trials.world_id).truth()
        map_id = args.map_id or f"truth:{trials.world_id}"
        localizer = args.localizer or "truth"
    else:
        hm = HeightMap.load(args.map)
        map_id = args.map_id or os.path.basename(args.map)
        localizer = args.localizer or ""
    ds = strips_from_trials(
        trials, hm, method=args.method, map_id=map_id, localizer=localizer, workers=args.workers
    )
    ds.save(args.out)
    s = ds.summary()
    print(
        f"{s['n']} strips ({args.method}) from {map_id} -> {args.out}: "
        f"{100.0 * s['positive_rate']:.1f} % traversable, "
        f"{100.0 * s['unknown_fraction']:.2f} % unknown cells",
        file=sys.stdout,
    )
    return 0


def configure_repeat(parser: argparse.ArgumentParser):
    """re-run trials from imperceptibly moved starts: label noise and accuracy ceiling"""  # noqa: D400
    parser.description = (
        "Run trials of a collection again, --repeats times, each from a start moved by at "
        "most --xy-m along x and y and --yaw-deg in heading (less than a 5 cm map can tell "
        "apart), and report how often the outcome stays the same: the pairwise agreement, "
        "bounds on the best accuracy any strip-based classifier can reach, how often each "
        "failure type reproduces and the time noise under any regressor's RMSE "
        "(traversability.data.repeat). With --dataset, the trials of its stratified test "
        "part (what 'locmap study' and 'locmap bench models' score). Each repeat is a resumable "
        "collection in OUT/repeat-K/; the report goes to OUT/repeatability.json. Example: "
        "locmap repeat --trials trials/ --dataset strips.h5 --out repeats/ --workers 2"
    )
    parser.add_argument("--trials", required=True, help="collection directory or TrialSet .h5")
    parser.add_argument("--out", required=True, help="folder for the repeats and the report")
    parser.add_argument("--dataset", help="StripDataset: repeat only the trials of its test part")
    parser.add_argument(
        "--test-fraction", type=float, default=0.2, help="of the --dataset split (0.2)"
    )
    parser.add_argument("--split-seed", type=int, default=0, help="of the --dataset split (0)")
    parser.add_argument("--max-trials", type=int, help="a seeded random sample of the trials")
    parser.add_argument("--seed", type=int, default=0, help="of the --max-trials sample (0)")
    parser.add_argument("--repeats", type=int, default=2, help="runs per trial (2)")
    parser.add_argument("--xy-m", type=float, default=0.025, help="largest x, y offset, m (0.025)")
    parser.add_argument("--yaw-deg", type=float, default=0.3, help="largest heading offset (0.3)")
    _add_run_args(parser)
    return _cmd_repeat


def _repeat_selection(trials, args: argparse.Namespace):
    """Row indices of ``trials`` to repeat (the --dataset test part, a --max-trials sample)."""
    import numpy as np

    idx = np.arange(len(trials))
    if args.dataset:
        from traversability.data.dataset import stratified_split
        from traversability.data.dataset_io import read_strip_dataset

        ds = read_strip_dataset(args.dataset)
        _, te = stratified_split(ds, args.test_fraction, seed=args.split_seed)
        wanted = ds.trial_id[te]
        unknown = np.setdiff1d(wanted, trials.trial_id)
        if unknown.size:
            raise DatasetFormatError(
                f"{unknown.size} test trial ids are not in --trials (first {int(unknown[0])}): "
                "a dataset of another collection?",
                path=args.dataset,
            )
        idx = np.flatnonzero(np.isin(trials.trial_id, wanted))
    if args.max_trials is not None and args.max_trials < len(idx):
        rng = np.random.default_rng(args.seed)
        idx = np.sort(rng.choice(idx, size=args.max_trials, replace=False))
    return idx


def _cmd_repeat(args: argparse.Namespace) -> int:
    import json
    import time

    from traversability.data.repeat import repeat_trials, repeatability_of
    from traversability.data.trialset_io import read_trialset
    from traversability.learn.report import jsonable

    _check_at_least_one(args, ("repeats", "workers", "max_trials"))
    t0 = time.perf_counter()
    trials = read_trialset(_trials_path(args.trials))
    original = trials.subset(_repeat_selection(trials, args))
    out = Path(args.out)
    repeats = repeat_trials(
        original,
        out,
        repeats=args.repeats,
        xy_m=args.xy_m,
        yaw_deg=args.yaw_deg,
        workers=args.workers,
        scheduler=args.scheduler,
        progress=args.progress,
    )
    report = {
        "world": original.world_id,
        "trials": str(args.trials),
        "dataset": args.dataset,
        "xy_m": args.xy_m,
        "yaw_deg": args.yaw_deg,
        **repeatability_of(original, repeats),
        "seconds": time.perf_counter() - t0,
    }
    (out / "repeatability.json").write_text(json.dumps(jsonable(report), indent=2) + "\n")
    r = report
    print(
        f"{r['n_trials']} trials x {r['n_outcomes']} outcomes ({original.world_id}, jitter "
        f"{args.xy_m} m / {args.yaw_deg} deg): pairwise agreement "
        f"{100 * r['pairwise_agreement']:.2f} %, best strip-based accuracy between "
        f"{100 * r['bayes_accuracy_lower']:.1f} and {100 * r['bayes_accuracy_upper']:.1f} % "
        f"(always traversable {100 * r['always_positive_accuracy']:.1f} %); failures "
        f"reproduced {100 * r['failure_reproduced']:.0f} %, successes "
        f"{100 * r['success_reproduced']:.1f} %; time noise {r['time_noise_rmse_s']:.3f} s; "
        f"{r['seconds']:.0f} s -> {out / 'repeatability.json'}"
    )
    return 0
