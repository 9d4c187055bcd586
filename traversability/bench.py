"""Benchmarks of the traversability data stage (``collect``, ``strips``) and the bench options.

The command-line options of those two are here too, and those of ``models``
(:mod:`traversability.bench_models`) are imported from there.

``collect`` (``locmap bench collect``):

- ``collect_rate``: a sample of the world's plan (whole sample cells, all their headings,
  drawn with a fixed seed) run serially by one :class:`TrialRunner` and, separately, through
  :func:`collect_trials` with ``workers`` processes; the full plan's time is *extrapolated*
  from the sample's rate (``extrapolated_full_plan_min``).
- ``strip_rate``: both strip paths on a crop of the world's true terrain at the sample's
  start poses: strips/s and the RMS difference between them.
- ``class_balance``: traversable fraction, fail types and the time distribution of the
  (serial) sample; with ``balance=N`` of N more trials per world (lunar-v0, mars-v0).
- ``collect_full_plan`` (``full_plan=True``): the whole plan collected as ``locmap collect``
  does, timed end to end, followed by its ``class_balance``. With ``out`` the collection is
  kept there: checked before any work, written beside it and moved into place only when
  the whole benchmark succeeded (an existing folder that holds files needs ``force``).

``strips`` (``locmap bench strips``): the rate of both strip paths (strips/s) and their RMS
difference on a lunar-like synthetic HeightMap: fractal (power-law spectrum) terrain with
craters, at 5 cm and 3 cm cells. Starts are random, half on the plan's eight headings
(k * pi / 4) and half with the heading a settled rover really has (a few degrees off).

Cheap to import (the command line reads the options from here): numpy, pybullet and the
package's modules load inside the functions.
"""

from __future__ import annotations

import argparse
import math
import os
import time
from collections.abc import Sequence

from locmap.arguments import bounded_float, nonnegative_int, positive_int, seed
from traversability.bench_models import check_options, configure_bench_models

__all__ = [
    "bench_collect",
    "bench_strips",
    "configure_bench_collect",
    "configure_bench_models",
    "configure_bench_strips",
]


def _world_input(world: str | None) -> dict:
    """``{"--world": world}`` when the world is a file (a world id is no input path)."""
    return {"--world": world} if world is not None and os.path.isfile(world) else {}


# ---------------------------------------------------------------------- collect


def _sample_cells(specs, n_trials: int, seed: int):
    """Whole sample cells (every heading) drawn at random until ``n_trials`` are reached."""
    import numpy as np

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


def _collect_rate(world: str, n_trials: int, workers: int, seed: int, params):
    import os
    import tempfile

    import numpy as np

    from locmap.sim import get_terrain
    from traversability import TrialRunner, TrialSet, collect_trials, plan_world

    terrain = get_terrain(world)
    specs = plan_world(world)
    sample = _sample_cells(specs, n_trials, seed)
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


def _full_plan(world: str, workers: int, params, out: str | None):
    """The whole plan through :func:`collect_trials` as ``locmap collect`` runs it.

    Measured, not extrapolated (64-trial shards, ``workers`` processes, process start-up
    included).
    """
    import contextlib
    import os
    import tempfile

    from locmap.sim import get_terrain
    from traversability import TrialRunner, collect_trials, plan_world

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


def _strip_rate(world: str, trials) -> dict:
    import numpy as np

    from locmap.sim import get_terrain
    from traversability import cut_strips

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


def _balance_row(ts, world: str, note: str) -> dict:
    import numpy as np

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


def bench_collect(
    *,
    quick: bool = False,
    world: str | None = None,
    trials: int | None = None,
    workers: int | None = None,
    balance: int = 0,
    resolution: float = 0.05,
    seed: int = 0,
    rate_only: bool = False,
    full_plan: bool = False,
    out: str | None = None,
    force: bool = False,
) -> list[dict]:
    """Trial collection: trials/s per process and with workers, strip cutting, class balance.

    Parameters
    ----------
    quick : bool
        tiny-v0, 4 trials, one process.
    world : str, optional
        World id (lunar-v0).
    trials : int, optional
        Trials of the rate sample, rounded up to whole cells (32).
    workers : int, optional
        Processes of the parallel run (2); 1 runs no parallel run.
    balance : int
        Extra trials per world (lunar-v0 and mars-v0) for their class balance.
    resolution : float
        Collision cell (m) of the trials.
    seed : int
        Draws the sample cells (``seed + 1`` the balance cells).
    rate_only : bool
        Skip the strip rate and the class balance.
    full_plan : bool
        Also collect the world's whole plan with ``workers`` (lunar-v0: 21 min on 2 cores).
    out : str, optional
        With ``full_plan``: keep the collection in this folder (written beside it and moved
        into place only when the whole benchmark succeeded).
    force : bool
        Replace an ``out`` folder that already holds files.

    Returns
    -------
    list of dict
        ``collect_full_plan`` and its ``class_balance`` (with ``full_plan``), then
        ``collect_rate``, ``strip_rate``, ``class_balance`` and the balance rows.

    Raises
    ------
    ConfigError, OutputPathError
        Before any work: a bad count, seed or resolution; ``out`` without ``full_plan`` or
        unusable (:func:`locmap.outputs.check_output_dir`).
    """
    from locmap.errors import ConfigError
    from locmap.outputs import StagedOutputs, check_output_dir

    check_options(seed, counts={"trials": trials, "workers": workers}, nonneg={"balance": balance})
    if out is not None:
        if not full_plan:
            raise ConfigError("--out keeps the --full-plan collection: add --full-plan")
        check_output_dir(
            out, option="--out", inputs=_world_input(world), force=force, resume_flag=None
        )

    from traversability import TrialParams

    world = world or ("tiny-v0" if quick else "lunar-v0")
    trials = trials if trials is not None else (4 if quick else 32)
    workers = workers if workers is not None else (1 if quick else 2)
    params = TrialParams(collision_resolution_m=resolution)
    # the kept collection replaces ``out`` only when every row was measured
    with StagedOutputs() as staged:
        folder = staged.dir(out) if out is not None else None
        rows = _collect_rows(
            world, trials, workers, balance, seed, params, rate_only, full_plan, folder
        )
    return rows


def _collect_rows(world, trials, workers, balance, seed, params, rate_only, full_plan, folder):
    """The rows of :func:`bench_collect` (the full plan collected into ``folder``)."""
    import tempfile

    from traversability import TrialRunner, collect_trials, plan_world

    rows: list[dict] = []
    if full_plan:
        row, full = _full_plan(world, workers, params, folder)
        rows += [row, _balance_row(full, world, "the whole plan")]
    row, ts = _collect_rate(world, trials, workers, seed, params)
    rows.append(row)
    if rate_only:
        return rows
    rows.append(_strip_rate(world, ts))
    rows.append(_balance_row(ts, world, f"rate sample, seed {seed}"))
    if balance:
        for bal_world in ("lunar-v0", "mars-v0"):
            sample = _sample_cells(plan_world(bal_world), balance, seed + 1)
            with tempfile.TemporaryDirectory() as tmp:
                bal = collect_trials(
                    TrialRunner(bal_world, params),
                    sample,
                    tmp,
                    world_id=bal_world,
                    shard_size=max(8, len(sample) // 4),
                    workers=workers,
                    progress=False,
                )
            note = f"{len(sample)} trials of whole random cells, seed {seed + 1}"
            rows.append(_balance_row(bal, bal_world, note))
    return rows


# ---------------------------------------------------------------------- strips


def _lunar_like_map(resolution: float, size_m: float = 40.0, seed: int = 0):
    """Fractal terrain (Hurst 0.8, 0.15 m RMS) with 25 craters of 0.5-4 m radius."""
    import numpy as np

    from locmap.heightmap import HeightMap

    rng = np.random.default_rng(seed)
    n = round(size_m / resolution)
    k = np.hypot(*np.meshgrid(np.fft.fftfreq(n), np.fft.rfftfreq(n), indexing="ij"))
    k[0, 0] = np.inf
    spectrum = np.fft.rfft2(rng.normal(size=(n, n))) * k ** -(0.8 + 1.0)
    z = np.fft.irfft2(spectrum, s=(n, n))
    z *= 0.15 / z.std()
    xs = (np.arange(n) + 0.5) * resolution
    X, Y = np.meshgrid(xs, xs)
    for _ in range(25):
        cx, cy = rng.uniform(0, size_m, 2)
        radius = rng.uniform(0.5, 4.0)
        depth = 0.2 * radius
        r = np.hypot(X - cx, Y - cy) / radius
        bowl = np.where(r < 1.0, depth * (r**2 - 1.0), 0.0)
        rim = 0.25 * depth * np.exp(-(((r - 1.0) / 0.25) ** 2))
        z += bowl + rim
    return HeightMap(z.astype(np.float32), (0.0, 0.0), resolution)


def _random_poses(n: int, size_m: float, rng):
    """``(n, 3)`` starts: half on the plan's headings, half a few degrees off."""
    import numpy as np

    margin = 7.0  # a strip reaches 6.7 m from its start
    xy = rng.uniform(margin, size_m - margin, (n, 2))
    yaw = rng.integers(0, 8, n) * math.pi / 4
    settled = np.arange(n) % 2 == 1
    yaw[settled] += rng.uniform(-0.15, 0.15, settled.sum())
    return np.column_stack([xy, yaw])


def _timed(fn):
    """Result, wall seconds and this process' CPU seconds (robust on a busy machine)."""
    t0, c0 = time.perf_counter(), time.process_time()
    out = fn()
    return out, time.perf_counter() - t0, time.process_time() - c0


def bench_strips(
    *,
    quick: bool = False,
    ct_strips: int | None = None,
    bilinear_strips: int | None = None,
    workers: int | None = None,
    seed: int = 0,
    resolutions: Sequence[float] = (0.05, 0.03),
) -> list[dict]:
    """Strips/s of both strip paths and their difference on a lunar-like synthetic map.

    Parameters
    ----------
    quick : bool
        8 Clough-Tocher and 64 bilinear strips, one process.
    ct_strips : int, optional
        Strips cut by Clough-Tocher (48); the parallel run cuts twice as many.
    bilinear_strips : int, optional
        Strips cut bilinearly (2048).
    workers : int, optional
        Processes of the parallel Clough-Tocher run (2); 1 runs none.
    seed : int
        Terrain (``seed``) and starts (``seed + 1``).
    resolutions : sequence of float
        Source map cells (m).

    Returns
    -------
    list of dict
        Per resolution: ``strips_bilinear``, ``strips_clough_tocher`` (one process, and with
        ``workers``), ``strips_difference``.

    Raises
    ------
    ConfigError
        A count below 1, a bad seed, or a resolution that is not a number > 0.
    """
    counts = {"ct_strips": ct_strips, "bilinear_strips": bilinear_strips, "workers": workers}
    check_options(seed, counts=counts, positive={"resolutions": resolutions})
    import numpy as np

    from traversability import cut_strips

    ct_strips = ct_strips if ct_strips is not None else (8 if quick else 48)
    bilinear_strips = bilinear_strips if bilinear_strips is not None else (64 if quick else 2048)
    workers = workers if workers is not None else (1 if quick else 2)
    size_m = 40.0
    rows: list[dict] = []
    for resolution in resolutions:
        hm = _lunar_like_map(resolution, size_m, seed=seed)
        rng = np.random.default_rng(seed + 1)
        poses = _random_poses(bilinear_strips, size_m, rng)
        ct_poses = poses[:ct_strips]
        bl, t_bl, c_bl = _timed(lambda p=poses, h=hm: cut_strips(h, p, method="bilinear"))
        # The first pass also triangulates the window templates (once per window shape);
        # the second one is the steady state of a long run.
        _, t_cold, _ = _timed(lambda p=ct_poses, h=hm: cut_strips(h, p))
        ct, t_warm, c_warm = _timed(lambda p=ct_poses, h=hm: cut_strips(h, p))
        common = {"source_resolution_m": resolution, "source_cells": hm.z.size}
        rows.append(
            {
                "bench": "strips_bilinear",
                **common,
                "strips": len(poses),
                "strips_per_s": len(poses) / t_bl,
                "strips_per_cpu_s": len(poses) / c_bl,
            }
        )
        rows.append(
            {
                "bench": "strips_clough_tocher",
                **common,
                "workers": 1,
                "strips": len(ct_poses),
                "strips_per_s": len(ct_poses) / t_warm,
                "strips_per_cpu_s": len(ct_poses) / c_warm,
                "strips_per_s_incl_templates": len(ct_poses) / t_cold,
            }
        )
        if workers > 1:
            # The first run starts the worker processes and builds their window templates;
            # joblib keeps the workers (and their templates) for the second, timed one.
            par_poses = poses[: 2 * ct_strips]
            _, t_par_cold, _ = _timed(lambda p=par_poses, h=hm: cut_strips(h, p, workers=workers))
            par, t_par, _ = _timed(lambda p=par_poses, h=hm: cut_strips(h, p, workers=workers))
            assert np.array_equal(par[: len(ct)], ct, equal_nan=True)
            rows.append(
                {
                    "bench": "strips_clough_tocher",
                    **common,
                    "workers": workers,
                    "strips": len(par_poses),
                    "strips_per_s": len(par_poses) / t_par,
                    "strips_per_s_incl_start_and_templates": len(par_poses) / t_par_cold,
                }
            )
        diff = ct.astype(np.float64) - bl[: len(ct_poses)]
        rows.append(
            {
                "bench": "strips_difference",
                **common,
                "strips": len(ct_poses),
                "rms_m": float(np.sqrt(np.mean(diff**2))),
                "p99_abs_m": float(np.percentile(np.abs(diff), 99)),
                "max_abs_m": float(np.abs(diff).max()),
                "terrain_std_m": float(np.nanstd(hm.z)),
            }
        )
    return rows


# ---------------------------------------------------------------------- command line


def _printer(fn, options):
    """A handler that runs ``fn(**options(args))`` and prints its rows as JSON lines."""

    def run(args: argparse.Namespace) -> int:
        from locmap.bench import json_line

        for row in fn()(**options(args)):
            print(json_line(row), flush=True)
        return 0

    return run


def configure_bench_collect(parser: argparse.ArgumentParser):
    """Add the options of ``locmap bench collect``; return its handler."""
    parser.description = (
        "Trial collection, one JSON object per line: trials/s per process and with --workers "
        "(the full plan's time extrapolated from a sample), strip cutting on the sample's "
        "starts, class balance. Example: locmap bench collect --world lunar-v0 --trials 32"
    )
    parser.add_argument("--world", help="world id (lunar-v0; tiny-v0 with --quick)")
    from traversability.data.cli import COLLISION_RESOLUTION_RANGE_M

    lo, hi = COLLISION_RESOLUTION_RANGE_M
    parser.add_argument("--trials", type=positive_int, help="trials of the rate sample (32)")
    parser.add_argument("--workers", type=positive_int, help="processes of the parallel run (2)")
    parser.add_argument(
        "--balance", type=nonnegative_int, default=0, help="extra trials per world (0)"
    )
    parser.add_argument(
        "--resolution",
        type=bounded_float(lo, hi),
        default=0.05,
        help=f"collision cell in m, {lo:g}..{hi:g} (0.05)",
    )
    parser.add_argument("--seed", type=seed, default=0, help="in [0, 2**32 - 1] (0)")
    parser.add_argument("--rate-only", action="store_true", help="skip strips and balance")
    parser.add_argument(
        "--full-plan",
        action="store_true",
        help="also time the world's whole plan with --workers (lunar-v0: 21 min on 2 cores)",
    )
    parser.add_argument(
        "--out",
        help="with --full-plan: keep the collection in this folder (moved into place only "
        "when the whole benchmark succeeded)",
    )
    parser.add_argument(
        "--force", action="store_true", help="replace an --out folder that already holds files"
    )
    parser.add_argument("--quick", action="store_true", help="tiny-v0, 4 trials, one process")

    def options(args):
        keys = ("quick", "world", "trials", "workers", "balance", "resolution", "seed")
        return {k: getattr(args, k) for k in keys} | {
            "rate_only": args.rate_only,
            "full_plan": args.full_plan,
            "out": args.out,
            "force": args.force,
        }

    return _printer(lambda: bench_collect, options)


def configure_bench_strips(parser: argparse.ArgumentParser):
    """Add the options of ``locmap bench strips``; return its handler."""
    parser.description = (
        "Strip cutting, one JSON object per line: bilinear and Clough-Tocher strips/s (one "
        "process and --workers) and their difference, on lunar-like synthetic maps at 5 cm "
        "and 3 cm."
    )
    parser.add_argument("--ct-strips", type=positive_int, help="Clough-Tocher strips (48)")
    parser.add_argument("--bilinear-strips", type=positive_int, help="bilinear strips (2048)")
    parser.add_argument("--workers", type=positive_int, help="processes for the parallel run (2)")
    parser.add_argument("--seed", type=seed, default=0, help="in [0, 2**32 - 1] (0)")
    parser.add_argument("--quick", action="store_true", help="a few strips, one process")

    def options(args):
        keys = ("quick", "ct_strips", "bilinear_strips", "workers", "seed")
        return {k: getattr(args, k) for k in keys}

    return _printer(lambda: bench_strips, options)
