"""Output cases of the data commands (see cases.py): ``collect``, ``strips`` and ``repeat``.

No case runs a physics trial: the TrialSets are written by hand (:func:`fake_trials`, trial
ids of tiny-v0's plan), every bad path is refused before any work, and every late failure
comes before the first trial (a missing DEM file, a dataset of another collection, a world
nobody can rebuild, an empty TrialSet).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .cases import Case, Setup

#: tiny-v0's bounds and headings: the plan of the hand-made trials below.
TINY_EXTENT = (-6.0, 6.0, -6.0, 6.0)


def fake_trials(
    path: Path,
    n: int = 4,
    *,
    world_id: str = "tiny-v0",
    world_seed: int | None = 1,
    config: dict | None = None,
) -> Path:
    """Write a TrialSet of the first ``n`` trials of tiny-v0's plan, every other one failed."""
    from traversability.data.plan import plan_trials
    from traversability.data.trialset import TrialResult, TrialSet
    from traversability.data.trialset_io import write_trialset

    results = []
    for i, spec in enumerate(plan_trials(TINY_EXTENT)[:n]):
        ok = i % 2 == 0
        results.append(
            TrialResult(
                trial_id=spec.trial_id,
                cell=spec.cell,
                heading_index=spec.heading_index,
                start_pose=spec.pose,
                success=ok,
                fail_type="none" if ok else "left",
                time_s=3.0 + 0.1 * i,
                end_pose=spec.pose,
                drop_height_m=1.0,
                odometry=np.zeros((1, 4)),
            )
        )
    ts = TrialSet.from_results(results, world_id=world_id, world_seed=world_seed, config=config)
    return write_trialset(path, ts)


def world_file(tmp: Path, name: str = "my-world.toml", world_id: str = "my-world-v0") -> Path:
    """A world file: tiny-v0 under another id."""
    path = tmp / name
    path.write_text(f'base = "tiny-v0"\nid = "{world_id}"\n')
    return path


def missing_dem_world(tmp: Path) -> Path:
    """A world file that reads well but fails when its terrain is built (no DEM file)."""
    path = tmp / "dem-world.toml"
    path.write_text('id = "dem-missing-v0"\nkind = "dem"\n[dem]\npath = "no-such-dem.tif"\n')
    return path


def strips_of(path: Path, trials: Path, n: int | None = None, *, shift_ids: int = 0) -> Path:
    """A StripDataset of the first ``n`` trials (flat strips: only the labels matter).

    ``shift_ids`` moves the trial ids: a dataset of another collection.
    """
    from traversability.data.dataset import StripDataset
    from traversability.data.trialset_io import read_trialset

    ts = read_trialset(trials)
    ts = ts.subset(np.arange(len(ts) if n is None else n))
    ds = StripDataset(
        strips=np.zeros((len(ts), 170, 80), np.float32),
        success=ts.success.copy(),
        time_s=np.where(ts.success, ts.time_s, np.nan).astype(np.float32),
        fail_type=ts.fail_type.copy(),
        start_pose=ts.start_pose.copy(),
        trial_id=ts.trial_id + shift_ids,
        cell=ts.cell.copy(),
        heading_index=ts.heading_index.copy(),
        world_id=ts.world_id,
    )
    ds.save(path)
    return path


def _command(*base: str):
    """``argv(out)`` builders: ``run(*more)(out)`` is ``[*base, *more, "--out", out]``."""

    def run(*more: str):
        return lambda out: [*base, *more, "--out", out]

    return run


def _collect(tmp: Path) -> Setup:
    world, dem = world_file(tmp), missing_dem_world(tmp)
    run = _command("collect", "--max-trials", "1", "--no-progress")
    return Setup(
        argv=run("--world", str(world)),
        inputs=[world],
        # --force collects beside the old run; the terrain fails to build: nothing moves
        late={"dem-file-missing": run("--world", str(dem), "--force")},
    )


def _strips(tmp: Path) -> Setup:
    trials = fake_trials(tmp / "trials.h5")
    empty = fake_trials(tmp / "empty.h5", 0)
    stranger = fake_trials(tmp / "stranger.h5", world_id="nowhere-v0")
    bad_map = tmp / "bad.npz"
    bad_map.write_bytes(b"not a zip archive")
    run = _command("strips", "--method", "bilinear")
    return Setup(
        argv=run("--trials", str(trials), "--truth"),
        inputs=[trials],
        late={
            "map-unreadable": run("--trials", str(trials), "--map", str(bad_map)),
            "no-trials": run("--trials", str(empty), "--truth"),
            "world-unknown": run("--trials", str(stranger), "--truth"),
        },
    )


def _repeat(tmp: Path) -> Setup:
    trials = fake_trials(tmp / "trials.h5", 8)
    stranger = fake_trials(tmp / "stranger.h5", world_id="nowhere-v0")
    other_ds = strips_of(tmp / "other-strips.h5", trials, shift_ids=10_000)
    small_ds = strips_of(tmp / "small-strips.h5", trials, 4)  # 2 + 2: a 0.2 test part of 1
    run = _command("repeat", "--repeats", "1", "--max-trials", "1", "--no-progress")
    return Setup(
        argv=run("--trials", str(trials)),
        inputs=[trials],
        late={  # --force repeats beside the old run; each fails before the first trial
            "dataset-of-another-collection": run(
                "--trials", str(trials), "--dataset", str(other_ds), "--force"
            ),
            "test-part-too-small": run(
                "--trials", str(trials), "--dataset", str(small_ds), "--force"
            ),
            "world-unknown": run("--trials", str(stranger), "--force"),
        },
    )


CASES: list[Case] = [
    Case("collect", "dir", _collect, late=("dem-file-missing",), resume_flag="--resume"),
    Case(
        "strips",
        "file",
        _strips,
        suffix=".h5",
        late=("map-unreadable", "no-trials", "world-unknown"),
    ),
    Case(
        "repeat",
        "dir",
        _repeat,
        late=("dataset-of-another-collection", "test-part-too-small", "world-unknown"),
        resume_flag="--resume",
    ),
]
