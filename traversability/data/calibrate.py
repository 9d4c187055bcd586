"""Calibrating a world's labels on a random sample of its plan (before a full collection).

``python -m traversability.data.calibrate WORLD [--cells 40] [--seed 0] [--repeats 1] [--strips]``
runs every heading of ``--cells`` random sample cells of the world's plan, then the same
trials ``--repeats`` times from starts moved by less than a map can show (2.5 cm, 0.3 deg:
:func:`~traversability.data.plan.jitter_specs`), and prints one JSON line: the failure mix,
the failure rate of the driven trials (settle failures left out, as the strips do), the
distribution of the successful times, and how often the repeats agree with the original.
With ``--strips`` it also cuts the true strip of every driven trial (at its settled start pose)
and reports how well each scalar thesis baseline (max-height, mean-height, roughness) tells the
outcomes apart on the sample: its AUC and the accuracy of its best threshold on the sample
itself (an upper bound for the baseline), beside always-traversable. A world meant to give a
learned model a margin over the baselines needs failures these cues miss.
It is what the v1 worlds were tuned with (docs/experiments.md, "Labels a map can predict");
a full ``locmap collect`` then gives the numbers to publish. ``--set KEY=VALUE`` tries a
changed world without registering it (``lunar-v4 --set craters.depth_ratio_max=0.30`` is the
candidate lunar-v5's walls were weighed on). A sample is a sample: lunar-v4's 60-cell draw
said 11.7 % where its whole plan fails 16.2 %; draw 150 cells or more before registering a
world.
"""

from __future__ import annotations

import json
import sys
import time
from collections import Counter
from collections.abc import Sequence

import numpy as np

from locmap.arguments import nonnegative_int, positive_int, seed

__all__ = ["calibrate_world"]


def _run(world, specs, workers: int, params=None) -> list[tuple[str, float, tuple]]:
    from locmap.parallel import map_tasks

    # a cell's headings together in one chunk: the runner reuses the cell's local world
    cells: dict = {}
    for spec in specs:
        cells.setdefault(spec.cell, []).append(spec)
    groups = list(cells.values())
    chunks = [[s for g in groups[i::workers] for s in g] for i in range(workers)]
    chunks = [c for c in chunks if c]
    results = map_tasks(_chunk, [(world, params, c) for c in chunks], workers=workers)
    by_id = {tid: (fail, t, pose) for part in results for tid, fail, t, pose in part}
    return [by_id[s.trial_id] for s in specs]


def _chunk(item) -> list[tuple[int, str, float, tuple]]:
    from traversability.data.trials import TrialRunner

    world, params, specs = item
    runner = TrialRunner(world, params)
    try:
        return [
            (r.trial_id, r.fail_type, float(r.time_s), tuple(map(float, r.start_pose)))
            for r in map(runner, specs)
        ]
    finally:
        runner.close()


#: The scalar baselines scored by ``strips=True`` (UPD is an MLP on three features: not a cue
#: a threshold shows).
STRIP_CUES = ("max-height", "mean-height", "roughness")


def _cues(world, poses: np.ndarray, success: np.ndarray) -> dict:
    """AUC and best-threshold accuracy of each of :data:`STRIP_CUES` on the true strips."""
    from sklearn.metrics import roc_auc_score

    from locmap.sim.terrain import get_terrain
    from traversability.data.strips import cut_strips
    from traversability.learn.baselines import ThresholdClassifier

    strips = cut_strips(get_terrain(world).truth(), poses, "bilinear")
    both = 0 < success.sum() < len(success)
    out = {"always_traversable": round(float(success.mean()), 4)}
    for cue in STRIP_CUES:
        clf = ThresholdClassifier(cue).fit(strips, success)
        auc = roc_auc_score(success, clf.decision_function(strips)) if both else None
        out[cue] = {
            "accuracy": round(clf.train_accuracy_, 4),
            "auc": None if auc is None else round(float(auc), 3),
        }
    return out


def calibrate_world(
    world,
    *,
    cells: int = 40,
    seed: int = 0,
    repeats: int = 1,
    workers: int = 1,
    params=None,
    strips: bool = False,
) -> dict:
    """The label statistics of a random sample of a world's plan (see the module docstring).

    Parameters
    ----------
    world : str, os.PathLike or WorldSpec
        Registered id or world file.
    cells : int
        Sample cells drawn (every heading of each is run).
    seed : int
        Draws the cells and, with ``100 + k``, the jitter of repeat ``k``.
    repeats : int
        Jittered re-runs (0: none; then no agreement is reported).
    workers : int
        Processes.
    params : TrialParams, optional
        The trial procedure (default: the world's).
    strips : bool
        Also score the scalar baselines on the driven trials' true strips (``cues``).

    Returns
    -------
    dict
        ``trials``, ``mix`` (fail type -> count), ``driven``, ``driven_fail_rate``,
        ``time_mean_s`` / ``time_std_s`` / ``time_p5_s`` / ``time_p95_s`` of the successes,
        ``agreement`` (fraction of driven trials whose success every repeat reproduces),
        ``wall_s`` (the trials) and, with ``strips``, ``cues``: ``always_traversable`` and per
        baseline its ``auc`` (None with one class only) and best-threshold ``accuracy``.
    """
    from locmap.errors import InputError
    from traversability.data.collection import plan_world
    from traversability.data.plan import jitter_specs

    specs = plan_world(world)
    all_cells = sorted({s.cell for s in specs})
    if not 1 <= cells <= len(all_cells):
        raise InputError(f"cells: expected 1 to {len(all_cells)} (the plan's cells), got {cells}")
    rng = np.random.default_rng(seed)
    pick = {all_cells[i] for i in rng.choice(len(all_cells), cells, replace=False)}
    sample = [s for s in specs if s.cell in pick]
    t0 = time.perf_counter()
    runs = [_run(world, sample, workers, params)]
    for k in range(repeats):
        moved = jitter_specs(sample, xy_m=0.025, yaw_deg=0.3, seed=100 + k)
        runs.append(_run(world, moved, workers, params))
    fails = [f for f, _, _ in runs[0]]
    driven = np.array([f != "settle_failed" for f in fails])
    times = np.array([t for f, t, _ in runs[0] if f == "none"])
    success = np.array([[f == "none" for f, _, _ in run] for run in runs])
    stats = {
        "trials": len(sample),
        "mix": dict(sorted(Counter(fails).items())),
        "driven": int(driven.sum()),
        "driven_fail_rate": float(1.0 - success[0][driven].mean()) if driven.any() else None,
        "agreement": (
            float(np.all(success == success[0], axis=0)[driven].mean())
            if repeats and driven.any()
            else None
        ),
        "wall_s": round(time.perf_counter() - t0, 1),
    }
    for name, value in (
        ("time_mean_s", np.mean),
        ("time_std_s", np.std),
        ("time_p5_s", lambda v: np.percentile(v, 5)),
        ("time_p95_s", lambda v: np.percentile(v, 95)),
    ):
        stats[name] = round(float(value(times)), 3) if times.size else None
    if strips and driven.any():
        poses = np.array([pose for _, _, pose in runs[0]])[driven]
        stats["cues"] = _cues(world, poses, success[0][driven])
    return stats


def main(argv: Sequence[str] | None = None) -> int:
    """The command line; prints one JSON line, returns the exit code."""
    from locmap.arguments import OneLineArgumentParser
    from locmap.errors import LocmapError

    parser = OneLineArgumentParser(
        prog="python -m traversability.data.calibrate",
        description="Label statistics of a random sample of a world's trial plan.",
    )
    parser.add_argument("world", help="world id or world .toml")
    parser.add_argument("--cells", type=positive_int, default=40, help="sample cells (40)")
    parser.add_argument("--seed", type=seed, default=0, help="draws the cells (0)")
    parser.add_argument("--repeats", type=nonnegative_int, default=1, help="jittered re-runs")
    parser.add_argument("--workers", type=positive_int, default=1, help="processes (1)")
    parser.add_argument(
        "--strips",
        action="store_true",
        help="also score the scalar baselines on the driven trials' true strips",
    )
    parser.add_argument(
        "--param", action="append", metavar="KEY=VALUE", help="a TrialParams field (repeatable)"
    )
    parser.add_argument(
        "--set",
        action="append",
        metavar="KEY=VALUE",
        help="a world field to try, dotted for tables, e.g. craters.depth_ratio_max=0.28 "
        "(repeatable; the sample runs on the world so changed, id WORLD-calibrate)",
    )
    args = parser.parse_args(argv)
    try:
        from locmap.config import from_dict, parse_override, parse_params
        from locmap.sim.registry import spec_replace, world_spec
        from traversability.data.trials import TrialParams

        params = from_dict(TrialParams, parse_params(args.param), source="--param")
        world = args.world
        changed = dict(parse_override(item) for item in args.set or ())
        if changed:
            base = world_spec(world)
            world = spec_replace(base, id=f"{base.id}-calibrate", **changed)
        stats = calibrate_world(
            world,
            cells=args.cells,
            seed=args.seed,
            repeats=args.repeats,
            workers=args.workers,
            params=params,
            strips=args.strips,
        )
    except LocmapError as exc:
        print(f"{parser.prog}: error: {exc}", file=sys.stderr)
        return 2
    print(json.dumps({"world": str(args.world), "set": changed, **stats}))
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
