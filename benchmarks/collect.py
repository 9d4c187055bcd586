"""Trial collection: trials/s per process and with 2 workers, strip cutting, class balance.

One JSON object a line:

- ``collect_rate``: a sample of the world's plan (whole sample cells, all their headings,
  drawn with a fixed seed) run serially by one :class:`TrialRunner` and, separately, through
  :func:`collect_trials` with ``--workers`` processes; the full plan's time is
  *extrapolated* from the sample's rate (``extrapolated_full_plan_min``).
- ``strip_rate``: both strip paths on a crop of the world's true terrain at the sample's
  start poses: strips/s and the RMS difference between them.
- ``class_balance``: traversable fraction, fail types and the time distribution of the
  (serial) sample; with ``--balance N`` of N more trials per world (lunar-v0, mars-v0).

- ``collect_full_plan`` (``--full-plan``): the whole plan collected as ``locmap collect``
  does, timed end to end, followed by its ``class_balance``.

Run: .venv/bin/python -m benchmarks.collect [--world lunar-v0] [--trials 32] [--workers 2]
     [--balance 0] [--resolution 0.05] [--full-plan [--out DIR]]
"""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import os
import tempfile
import time

import numpy as np

from locmap.sim.terrain import get_terrain
from traversability.collect import TrialParams, TrialRunner, plan_world
from traversability.strips import cut_strips
from traversability.trialset import TrialSet, collect_trials


def sample_cells(specs, n_trials: int, seed: int):
    """Whole sample cells (every heading) drawn at random until ``n_trials`` are reached."""
    cells = sorted({s.cell for s in specs})
    order = np.random.default_rng(seed).permutation(len(cells))
    chosen, n = set(), 0
    by_cell = {}
    for s in specs:
        by_cell.setdefault(s.cell, []).append(s)
    for k in order:
        if n >= n_trials:
            break
        chosen.add(cells[k])
        n += len(by_cell[cells[k]])
    return [s for s in specs if s.cell in chosen]


def bench_rate(world: str, n_trials: int, workers: int, seed: int, params: TrialParams):
    terrain = get_terrain(world)
    specs = plan_world(world)
    sample = sample_cells(specs, n_trials, seed)
    runner = TrialRunner(world, params)
    runner(sample[0])  # warm: terrain caches, pybullet import
    runner.close()
    t0, c0 = time.perf_counter(), time.process_time()
    results = [runner(s) for s in sample]
    serial_s = time.perf_counter() - t0
    serial_cpu_s = time.process_time() - c0
    runner.close()
    ts = TrialSet.from_results(results, world_id=world, world_seed=terrain.spec.seed)
    row = {
        "bench": "collect_rate",
        "world": world,
        "collision_resolution_m": params.collision_resolution_m,
        "plan_trials": len(specs),
        "sample_trials": len(sample),
        "per_process_trials_per_s": len(sample) / serial_s,
        "per_process_s_per_trial": serial_s / len(sample),
        # CPU seconds are what a free core would take; wall rates suffer on a shared machine
        "per_process_cpu_s_per_trial": serial_cpu_s / len(sample),
        "extrapolated_full_plan_min_2_free_cores": len(specs) * serial_cpu_s / len(sample) / 120,
        "load_average_1min": os.getloadavg()[0],
        "sim_s_per_trial_driving": float(np.nanmean(ts.time_s)),
    }
    if workers > 1:
        with tempfile.TemporaryDirectory() as tmp:
            t0 = time.perf_counter()
            par = collect_trials(
                TrialRunner(world, params),
                sample,
                tmp,
                world_id=world,
                world_seed=terrain.spec.seed,
                shard_size=len(sample),
                workers=workers,
                progress=False,
            )
            par_s = time.perf_counter() - t0
        row[f"workers_{workers}_trials_per_s"] = len(sample) / par_s
        row["workers_same_results"] = bool(
            np.array_equal(par.time_s, ts.time_s, equal_nan=True)
            and np.array_equal(par.fail_type, ts.fail_type)
        )
        rate = len(sample) / par_s
    else:
        rate = len(sample) / serial_s
    row["extrapolated_full_plan_min"] = len(specs) / rate / 60.0
    row["extrapolated_from"] = f"{len(sample)} trials, {max(workers, 1)} process(es)"
    row["target_full_plan_min"] = 30.0
    return row, ts


def bench_full_plan(world: str, workers: int, params: TrialParams, out: str | None):
    """The whole plan through :func:`collect_trials` as ``locmap collect`` runs it: measured,
    not extrapolated (64-trial shards, ``workers`` processes, process start-up included)."""
    terrain = get_terrain(world)
    specs = plan_world(world)
    with contextlib.nullcontext(out) if out else tempfile.TemporaryDirectory() as folder:
        t0 = time.perf_counter()
        ts = collect_trials(
            TrialRunner(world, params),
            specs,
            folder,
            world_id=world,
            world_seed=terrain.spec.seed,
            workers=workers,
            progress=None,
        )
        wall_s = time.perf_counter() - t0
    row = {
        "bench": "collect_full_plan",
        "world": world,
        "workers": workers,
        "trials": len(ts),
        "wall_s": wall_s,
        "wall_min": wall_s / 60.0,
        "trials_per_s": len(ts) / wall_s,
        "load_average_1min_at_end": os.getloadavg()[0],
        "target_full_plan_min": 30.0,
        "target_met": wall_s <= 1800.0,
    }
    return row, ts


def bench_strips(world: str, trials: TrialSet) -> dict:
    terrain = get_terrain(world)
    poses = trials.start_pose
    margin = 7.0
    region = (
        poses[:, 0].min() - margin,
        poses[:, 0].max() + margin,
        poses[:, 1].min() - margin,
        poses[:, 1].max() + margin,
    )
    hm = terrain.grid(region=region)  # equals the truth's crop bit for bit
    out = {"bench": "strip_rate", "world": world, "source_resolution_m": hm.resolution}
    strips = {}
    for method in ("bilinear", "clough-tocher"):
        cut_strips(hm, poses[:1], method)  # warm (templates, imports)
        t0 = time.perf_counter()
        strips[method] = cut_strips(hm, poses, method)
        dt = time.perf_counter() - t0
        out[f"{method}_strips_per_s"] = len(poses) / dt
    d = strips["bilinear"] - strips["clough-tocher"]
    out["n_strips"] = len(poses)
    out["rms_difference_mm"] = float(np.sqrt(np.nanmean(d * d)) * 1000.0)
    out["max_abs_difference_mm"] = float(np.nanmax(np.abs(d)) * 1000.0)
    return out


def balance_row(ts: TrialSet, world: str, note: str) -> dict:
    s = ts.summary()
    t = ts.time_s[ts.success]
    return {
        "bench": "class_balance",
        "world": world,
        "sample": note,
        "n": s["n"],
        "traversable_fraction": s["traversable_fraction"],
        "fail_types": {k: v for k, v in s["fail_types"].items() if v},
        "time_s": s["time_s"],
        "time_s_fraction_3_to_10": float(((t >= 3) & (t <= 10)).mean()) if len(t) else math.nan,
        "time_s_histogram_1s_bins": s["time_s_histogram"],
        "drop_height_m_counts": {
            str(h): int(c) for h, c in zip(*np.unique(ts.drop_height_m, return_counts=True))
        },
        "thesis_traversable_fraction": {"lunar-v0": 0.909, "mars-v0": 0.989}.get(world),
    }


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--world", default="lunar-v0")
    parser.add_argument("--trials", type=int, default=32)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--balance", type=int, default=0, help="extra trials per world")
    parser.add_argument("--resolution", type=float, default=0.05, help="collision cell (m)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--rate-only", action="store_true", help="skip strips and balance")
    parser.add_argument(
        "--full-plan",
        action="store_true",
        help="also time the world's whole plan with --workers (lunar-v0: 21 min on 2 cores)",
    )
    parser.add_argument("--out", help="with --full-plan: keep the collection in this folder")
    args = parser.parse_args(argv)
    params = TrialParams(collision_resolution_m=args.resolution)
    if args.full_plan:
        row, full = bench_full_plan(args.world, args.workers, params, args.out)
        print(json.dumps(row), flush=True)
        print(json.dumps(balance_row(full, args.world, "the whole plan")), flush=True)
    row, ts = bench_rate(args.world, args.trials, args.workers, args.seed, params)
    print(json.dumps(row), flush=True)
    if args.rate_only:
        return
    print(json.dumps(bench_strips(args.world, ts)), flush=True)
    print(json.dumps(balance_row(ts, args.world, f"rate sample, seed {args.seed}")), flush=True)
    if args.balance:
        for world in ("lunar-v0", "mars-v0"):
            sample = sample_cells(plan_world(world), args.balance, args.seed + 1)
            with tempfile.TemporaryDirectory() as tmp:
                bal = collect_trials(
                    TrialRunner(world, params),
                    sample,
                    tmp,
                    world_id=world,
                    shard_size=max(8, len(sample) // 4),
                    workers=args.workers,
                    progress=False,
                )
            note = f"{len(sample)} trials of whole random cells, seed {args.seed + 1}"
            print(json.dumps(balance_row(bal, world, note)), flush=True)


if __name__ == "__main__":
    main()
