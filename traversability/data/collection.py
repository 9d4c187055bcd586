"""Collecting a world's trials and cutting their strips: the data stage's orchestration.

:func:`plan_world` plans a world's trials (:mod:`traversability.data.plan`),
:func:`collect_world` runs them (:class:`~traversability.data.trials.TrialRunner`) into a
resumable collection directory (:mod:`traversability.data.shards`), and
:func:`strips_from_trials` cuts every trial's strip from any height map, with the trial's
label, into a :class:`~traversability.data.dataset.StripDataset`.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from typing import Any

import numpy as np

from locmap.errors import InputError
from traversability.data.plan import TrialSpec
from traversability.data.trials import TrialParams, TrialRunner
from traversability.data.trialset import TrialSet

__all__ = ["collect_world", "plan_world", "strips_from_trials"]


def plan_world(world: Any, *, max_trials: int | None = None) -> list[TrialSpec]:
    """The world's trial plan (4 m cells, 8 headings, 4 on mars), optionally its first trials.

    Parameters
    ----------
    world : str, os.PathLike or WorldSpec
    max_trials : int, optional
        Keep only the first ``max_trials`` of the plan (in trial-id order).

    Returns
    -------
    list of TrialSpec
    """
    from locmap.sim.terrain import get_terrain
    from traversability.data.plan import headings_for_world, plan_trials

    terrain = get_terrain(world)
    specs = plan_trials(terrain.extent, n_headings=headings_for_world(terrain.spec.id))
    if max_trials is not None:
        if isinstance(max_trials, bool) or not isinstance(max_trials, int) or max_trials < 1:
            raise InputError(f"max_trials: expected an integer >= 1, got {max_trials!r}")
        specs = specs[:max_trials]
    return specs


def collect_world(
    world: Any,
    out_dir: str | os.PathLike,
    *,
    seed: int | None = None,
    workers: int = 1,
    scheduler: str | None = None,
    resume: bool = False,
    max_trials: int | None = None,
    progress: bool | None = None,
    params: TrialParams | None = None,
    shard_size: int = 64,
    specs: Sequence[TrialSpec] | None = None,
) -> TrialSet:
    """Plan and run every trial of a world into a resumable collection directory.

    Parameters
    ----------
    world : str, os.PathLike or WorldSpec
        Registered id (``lunar-v0``), TOML file or spec.
    out_dir : str or os.PathLike
        Collection directory (see :mod:`traversability.data.shards`).
    seed : int, optional
        World seed override (default: the spec's seed).
    workers, scheduler, resume, progress, shard_size
        See :func:`~traversability.data.shards.collect_trials`.
    max_trials : int, optional
        Only the first trials of the plan.
    params : TrialParams, optional
    specs : sequence of TrialSpec, optional
        Run these instead of the world's plan.

    Returns
    -------
    TrialSet
    """
    from locmap.sim.registry import spec_replace, world_spec
    from traversability.data.shards import collect_trials

    wspec = world_spec(world)
    if seed is not None:
        if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
            raise InputError(f"seed: expected an integer >= 0, got {seed!r}")
        if seed != wspec.seed:
            wspec = spec_replace(wspec, seed=seed)
    params = params or TrialParams()
    if specs is None:
        specs = plan_world(wspec, max_trials=max_trials)
    config = {"trial": params.to_dict()}
    return collect_trials(
        TrialRunner(wspec, params),
        specs,
        out_dir,
        world_id=wspec.id,
        world_seed=wspec.seed,
        config=config,
        shard_size=shard_size,
        workers=workers,
        scheduler=scheduler,
        resume=resume,
        progress=progress,
    )


def strips_from_trials(
    trialset: TrialSet,
    height_map: Any,
    *,
    method: str = "clough-tocher",
    map_id: str = "",
    localizer: str = "",
    workers: int = 1,
):
    """Cut every trial's strip from a height map, with the trial's label.

    Strips are cut at the trial's recorded start pose (the settled pose; the planned pose
    for a start that never settled).

    Parameters
    ----------
    trialset : TrialSet
    height_map : HeightMap
        The world's truth or a map built from any localizer's poses.
    method : {"clough-tocher", "bilinear"}
    map_id, localizer : str
        Provenance stored in the dataset.
    workers : int
        Processes for the Clough-Tocher path.

    Returns
    -------
    StripDataset
        ``time_s`` NaN for every failure.
    """
    from locmap.heightmap import HeightMap
    from traversability.data.dataset import StripDataset
    from traversability.data.strips import cut_strips

    if not isinstance(trialset, TrialSet):
        raise InputError(f"trialset: expected a TrialSet, got {type(trialset).__name__}")
    if not isinstance(height_map, HeightMap):
        raise InputError(f"height_map: expected a HeightMap, got {type(height_map).__name__}")
    n = len(trialset)
    if n:
        strips = cut_strips(height_map, trialset.start_pose, method, workers=workers)
    else:
        strips = np.zeros((0, 170, 80), np.float32)
    time_s = np.where(trialset.success, trialset.time_s, np.nan).astype(np.float32)
    return StripDataset(
        strips=strips,
        success=trialset.success.copy(),
        time_s=time_s,
        fail_type=trialset.fail_type.copy(),
        start_pose=trialset.start_pose.copy(),
        trial_id=trialset.trial_id.copy(),
        cell=trialset.cell.copy(),
        heading_index=trialset.heading_index.copy(),
        world_id=trialset.world_id,
        map_id=map_id,
        localizer=localizer,
        extra={"method": method},
    )
