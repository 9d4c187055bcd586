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

from locmap.arguments import bounded_float, open_fraction, positive_int, seed
from locmap.errors import DatasetFormatError, InputError, OutputPathError

__all__ = ["configure_collect", "configure_repeat", "configure_strips"]

#: The report ``locmap repeat`` writes into its folder.
REPORT_NAME = "repeatability.json"
#: Bounds of ``collect --collision-resolution`` in metres: finer grids cost memory and time
#: quadratically (0.01 m is 25 times the cells of the 0.05 m default).
COLLISION_RESOLUTION_RANGE_M = (0.01, 1.0)


def _add_run_args(parser: argparse.ArgumentParser) -> None:
    """--workers, --scheduler and --progress of the commands that run trials."""
    parser.add_argument("--workers", type=positive_int, default=1, help="local processes (1)")
    parser.add_argument("--scheduler", help="Dask scheduler address (host:port) or 'local-cluster'")
    parser.add_argument(
        "--progress",
        action=argparse.BooleanOptionalAction,
        default=None,
        help="progress bar on stderr (default: when stderr is a terminal)",
    )


def _add_resume_force(parser: argparse.ArgumentParser, what: str) -> None:
    """--resume (continue the run in --out) and --force (replace it), one of them."""
    group = parser.add_mutually_exclusive_group()
    group.add_argument("--resume", action="store_true", help=f"continue the {what} in --out")
    group.add_argument(
        "--force",
        action="store_true",
        help=f"replace what --out holds with a new {what}; the old one stays until it succeeds",
    )


def _world_inputs(world: str, spec) -> dict:
    """The files a world reads: its .toml file and a DEM (inputs no output may replace)."""
    return {
        "--world": world if world.endswith(".toml") and os.path.isfile(world) else None,
        "dem.path": spec.dem.path if spec.kind == "dem" and spec.dem.path else None,
    }


def _holds_only(folder: Path, keep) -> bool:
    """Whether every entry of ``folder`` (if any) passes ``keep(name)``."""
    return all(keep(p.name) for p in folder.iterdir()) if folder.is_dir() else True


def _staged(out: Path, force: bool) -> bool:
    """Whether a run into ``out`` must be staged: --force over a folder that holds files."""
    return force and out.is_dir() and any(out.iterdir())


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
    _add_resume_force(parser, "collection")
    parser.add_argument(
        "--max-trials", type=positive_int, help="only the first N >= 1 trials of the plan"
    )
    parser.add_argument("--seed", type=seed, help="world seed in [0, 2**32 - 1] (the world's)")
    parser.add_argument(
        "--shard-size",
        type=positive_int,
        default=64,
        help="trials per shard (>= 1): what a kill can cost (64)",
    )
    lo, hi = COLLISION_RESOLUTION_RANGE_M
    parser.add_argument(
        "--collision-resolution",
        type=bounded_float(lo, hi),
        help=f"heightfield cell size of the trials' local worlds in m, {lo:g}..{hi:g} (0.05)",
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


def _check_collection_to_resume(out: Path) -> None:
    """--resume: ``out`` holds nothing yet, or a collection (its manifest or shards)."""
    from traversability.data.shards import MANIFEST_NAME

    def ours(name: str) -> bool:  # what a collection killed before its manifest leaves
        return name == ".lock" or name.startswith(f".{MANIFEST_NAME}.")

    if not _holds_only(out, ours) and not (
        (out / MANIFEST_NAME).exists() or (out / "shards").exists()
    ):
        raise OutputPathError(
            f"holds files but no trial collection ({MANIFEST_NAME}) to resume; "
            "choose another folder, or --force to replace it",
            path=out,
            option="--out",
        )


def _cmd_collect(args: argparse.Namespace) -> int:
    import time

    from locmap.outputs import StagedOutputs, check_output_dir
    from locmap.sim.registry import world_spec
    from traversability.data.collection import collect_world
    from traversability.data.trials import TrialParams

    spec = world_spec(args.world)  # unknown world: one-line error before anything is written
    out = check_output_dir(
        args.out,
        option="--out",
        inputs=_world_inputs(args.world, spec),
        resume=args.resume,
        force=args.force,
    )
    if args.resume:
        _check_collection_to_resume(out)
    kw = {}
    if args.collision_resolution is not None:
        kw["collision_resolution_m"] = args.collision_resolution
    params = TrialParams(**kw)
    t0 = time.perf_counter()
    # --force over an earlier run collects beside it and replaces it only when done;
    # otherwise the collection is written in place, so that a killed run can be resumed
    with StagedOutputs() as outputs:
        trials = collect_world(
            spec,
            outputs.dir(out) if _staged(out, args.force) else out,
            seed=args.seed,
            workers=args.workers,
            scheduler=args.scheduler,
            resume=args.resume,
            max_trials=args.max_trials,
            progress=args.progress,
            params=params,
            shard_size=args.shard_size,
        )
    print(_summary_line(trials, out, time.perf_counter() - t0))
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
    parser.add_argument(
        "--world",
        help="with --truth: the .toml world file of trials that do not record their world "
        "(collected before collections did)",
    )
    parser.add_argument("--out", required=True, help="StripDataset .h5 to write")
    parser.add_argument("--method", choices=("clough-tocher", "bilinear"), default="clough-tocher")
    parser.add_argument(
        "--workers", type=positive_int, default=1, help="processes (Clough-Tocher) (1)"
    )
    parser.add_argument(
        "--keep-settle-failed",
        action="store_true",
        help="keep the starts that never settled, as negatives (default: left out, as the thesis)",
    )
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


def _read_trials(arg: str, *, check_size: bool = True):
    """The TrialSet of --trials; refused when it holds no trial (unless not ``check_size``)."""
    from traversability.data.trialset_io import read_trialset

    trials = read_trialset(_trials_path(arg))
    if check_size:
        _check_not_empty(trials, arg)
    return trials


def _check_not_empty(trials, arg: str) -> None:
    if len(trials) == 0:
        raise DatasetFormatError("holds no trial (at least 1 is needed)", path=arg)


def _cmd_strips(args: argparse.Namespace) -> int:
    from locmap.heightmap import HeightMap
    from locmap.outputs import StagedOutputs, check_output_file
    from traversability.data.collection import strips_from_trials, trials_world

    inputs = {"--trials": args.trials, "--map": args.map, "--world": args.world}
    check_output_file(args.out, option="--out", inputs=inputs)
    if args.world is not None and not args.truth:
        raise InputError("--world: only with --truth (a --map brings its own heights)")
    trials = _read_trials(args.trials, check_size=False)
    if args.truth:
        from locmap.sim.terrain import get_terrain

        _check_not_empty(trials, args.trials)
        world = trials_world(trials, args.world)  # a world file's trials, the trials' seed
        hm = get_terrain(world).truth()
        map_id = args.map_id or f"truth:{trials.world_id}"
        localizer = args.localizer or "truth"
    else:
        hm = HeightMap.load(args.map)  # a bad --map is reported before an empty --trials
        _check_not_empty(trials, args.trials)
        map_id = args.map_id or os.path.basename(args.map)
        localizer = args.localizer or ""
    ds = strips_from_trials(
        trials,
        hm,
        method=args.method,
        map_id=map_id,
        localizer=localizer,
        workers=args.workers,
        keep_settle_failed=args.keep_settle_failed,
    )
    left_out = len(trials) - len(ds)
    with StagedOutputs() as outputs:
        ds.save(outputs.file(args.out))
    s = ds.summary()
    print(
        f"{s['n']} strips ({args.method}) from {map_id} -> {args.out}: "
        f"{100.0 * s['positive_rate']:.1f} % traversable, "
        f"{100.0 * s['unknown_fraction']:.2f} % unknown cells"
        + (f"; {left_out} starts that never settled left out" if left_out else ""),
        file=sys.stdout,
    )
    return 0


def configure_repeat(parser: argparse.ArgumentParser):
    """re-run trials from imperceptibly moved starts: label noise and accuracy ceiling"""  # noqa: D400
    from traversability.data.plan import MAX_JITTER_XY_M, MAX_JITTER_YAW_DEG

    parser.description = (
        "Run trials of a collection again, --repeats times, each from a start moved by at "
        "most --xy-m along x and y and --yaw-deg in heading (less than a 5 cm map can tell "
        "apart), and report how often the outcome stays the same: the pairwise agreement, "
        "bounds on the best accuracy any strip-based classifier can reach, how often each "
        "failure type reproduces and the time noise under any regressor's RMSE "
        "(traversability.data.repeat). With --dataset, the trials of its stratified test "
        "part (what 'locmap study' and 'locmap bench models' score). Each repeat is a resumable "
        f"collection in OUT/repeat-K/ (continue a stopped run with --resume); the report goes "
        f"to OUT/{REPORT_NAME}. Example: "
        "locmap repeat --trials trials/ --dataset strips.h5 --out repeats/ --workers 2"
    )
    parser.add_argument("--trials", required=True, help="collection directory or TrialSet .h5")
    parser.add_argument("--out", required=True, help="folder for the repeats and the report")
    _add_resume_force(parser, "repeat run")
    parser.add_argument("--dataset", help="StripDataset: repeat only the trials of its test part")
    parser.add_argument(
        "--test-fraction",
        type=open_fraction,
        default=0.2,
        help="of the --dataset split, in (0, 1) (0.2)",
    )
    parser.add_argument("--split-seed", type=seed, default=0, help="of the --dataset split (0)")
    parser.add_argument(
        "--max-trials", type=positive_int, help="a seeded random sample of N >= 1 trials"
    )
    parser.add_argument("--seed", type=seed, default=0, help="of the --max-trials sample (0)")
    parser.add_argument("--repeats", type=positive_int, default=2, help="runs per trial (2)")
    parser.add_argument(
        "--xy-m",
        type=bounded_float(0.0, MAX_JITTER_XY_M),
        default=0.025,
        help=f"largest x, y offset in m, 0..{MAX_JITTER_XY_M:g} (half a plan cell) (0.025)",
    )
    parser.add_argument(
        "--yaw-deg",
        type=bounded_float(0.0, MAX_JITTER_YAW_DEG),
        default=0.3,
        help=f"largest heading offset in degrees, 0..{MAX_JITTER_YAW_DEG:g} (0.3)",
    )
    parser.add_argument(
        "--world",
        help="the .toml world file of trials that do not record their world "
        "(collected before collections did)",
    )
    _add_run_args(parser)
    return _cmd_repeat


def _check_split_sizes(ds, test_fraction: float, path: str) -> None:
    """The --dataset split can be made: sizes as scikit-learn's ``train_test_split``."""
    import math

    import numpy as np

    n = len(ds)
    counts = np.bincount(np.asarray(ds.success, bool).astype(int), minlength=2)
    n_test = math.ceil(test_fraction * n)
    need = 2 if counts.min() >= 2 else 1  # a stratified split needs each class in both parts
    if n_test < need or n - n_test < need:
        what = "one strip of each class" if need == 2 else "one strip"
        raise DatasetFormatError(
            f"--test-fraction {test_fraction:g} of its {n} strips leaves {n_test} for the test "
            f"part and {n - n_test} for training; each part needs at least {what} "
            f"({2 * need} strips in all): change --test-fraction or use a larger dataset",
            path=path,
        )


def _repeat_selection(trials, args: argparse.Namespace):
    """Row indices of ``trials`` to repeat (the --dataset test part, a --max-trials sample)."""
    import numpy as np

    idx = np.arange(len(trials))
    if args.dataset:
        from traversability.data.dataset import stratified_split
        from traversability.data.dataset_io import read_strip_dataset

        ds = read_strip_dataset(args.dataset)
        _check_split_sizes(ds, args.test_fraction, args.dataset)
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


def _check_repeats_to_resume(out: Path) -> None:
    """--resume: ``out`` holds nothing yet, or an earlier repeat run."""

    def ours(name: str) -> bool:
        return name.startswith(("repeat-", f".{REPORT_NAME}.")) or name == REPORT_NAME

    if not _holds_only(out, ours):
        raise OutputPathError(
            f"holds other files than a repeat run (repeat-K/, {REPORT_NAME}); "
            "choose another folder, or --force to replace it",
            path=out,
            option="--out",
        )


def _pct(value: float, digits: int) -> str:
    """``value`` as a percentage, or "n/a" when it is undefined (NaN)."""
    import math

    return "n/a" if not math.isfinite(value) else f"{100 * value:.{digits}f} %"


def _cmd_repeat(args: argparse.Namespace) -> int:
    import json
    import math
    import time

    from locmap._io import atomic_write_text
    from locmap.outputs import StagedOutputs, check_output_dir
    from traversability.data.repeat import repeat_trials, repeatability_of
    from traversability.learn.report import jsonable

    inputs = {"--trials": args.trials, "--dataset": args.dataset, "--world": args.world}
    out = check_output_dir(
        args.out, option="--out", inputs=inputs, resume=args.resume, force=args.force
    )
    if args.resume:
        _check_repeats_to_resume(out)
    t0 = time.perf_counter()
    trials = _read_trials(args.trials)
    original = trials.subset(_repeat_selection(trials, args))
    # --force over an earlier run repeats beside it and replaces it only when done;
    # otherwise each repeat is a resumable collection in place
    with StagedOutputs() as outputs:
        folder = outputs.dir(out) if _staged(out, args.force) else out
        repeats = repeat_trials(
            original,
            folder,
            repeats=args.repeats,
            xy_m=args.xy_m,
            yaw_deg=args.yaw_deg,
            workers=args.workers,
            scheduler=args.scheduler,
            progress=args.progress,
            world=args.world,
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
        atomic_write_text(folder / REPORT_NAME, json.dumps(jsonable(report), indent=2) + "\n")
    r = report
    noise = r["time_noise_rmse_s"]
    print(
        f"{r['n_trials']} trials x {r['n_outcomes']} outcomes ({original.world_id}, jitter "
        f"{args.xy_m} m / {args.yaw_deg} deg): pairwise agreement "
        f"{_pct(r['pairwise_agreement'], 2)}, best strip-based accuracy between "
        f"{100 * r['bayes_accuracy_lower']:.1f} and {100 * r['bayes_accuracy_upper']:.1f} % "
        f"(always traversable {_pct(r['always_positive_accuracy'], 1)}); failures "
        f"reproduced {_pct(r['failure_reproduced'], 0)}, successes "
        f"{_pct(r['success_reproduced'], 1)}; time noise "
        f"{'n/a' if not math.isfinite(noise) else f'{noise:.3f} s'}; "
        f"{r['seconds']:.0f} s -> {out / REPORT_NAME}"
    )
    return 0
