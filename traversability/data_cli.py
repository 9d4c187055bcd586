"""CLI provider of ``locmap collect`` (physics trials) and ``locmap strips`` (strip datasets).

Cheap to import: pybullet, h5py and scipy load inside the handlers.
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

from locmap.errors import DatasetFormatError, InputError

__all__ = ["configure_collect", "configure_strips"]


def configure_collect(parser: argparse.ArgumentParser):
    """run the physics trials of a world (resumable, parallel)"""
    parser.description = (
        "Run every planned traversability trial of a world (4 m cells x 8 headings, 4 on "
        "mars) in pybullet, in shards that survive a kill. Example: locmap collect --world "
        "lunar-v0 --out trials/ --workers 2; continue a stopped run with --resume."
    )
    parser.add_argument("--world", required=True, help="registered world id or .toml file")
    parser.add_argument("--out", required=True, help="collection directory (trials.h5 inside)")
    parser.add_argument("--workers", type=int, default=1, help="local processes (1)")
    parser.add_argument("--scheduler", help="Dask scheduler address (host:port) or 'local-cluster'")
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
    parser.add_argument(
        "--progress",
        action=argparse.BooleanOptionalAction,
        default=None,
        help="progress bar on stderr (default: when stderr is a terminal)",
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
    from traversability.collect import TrialParams, collect_world

    spec = world_spec(args.world)  # unknown world: one-line error before anything is written
    for name in ("workers", "max_trials", "shard_size"):
        v = getattr(args, name)
        if v is not None and v < 1:
            raise InputError(f"--{name.replace('_', '-')}: must be >= 1, got {v}")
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
    """cut the strip dataset of a trial collection from a height map"""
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
    from traversability.trialset import MANIFEST_NAME, MERGED_NAME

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
    from traversability.collect import strips_from_trials
    from traversability.trialset import read_trialset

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
