"""Collecting a world's trials and cutting their strips: the data stage's orchestration.

:func:`plan_world` plans a world's trials (:mod:`traversability.data.plan`),
:func:`collect_world` runs them (:class:`~traversability.data.trials.TrialRunner`) into a
resumable collection directory (:mod:`traversability.data.shards`), and
:func:`strips_from_trials` cuts every trial's strip from any height map, with the trial's
label, into a :class:`~traversability.data.dataset.StripDataset`.

A collection of a world that is not registered (a ``.toml`` world file, or a file that
reuses a registered id with other fields) records the whole world spec in its config
(``config["world"]``), so that :func:`trials_world` can rebuild the world later
(``locmap strips --truth``, ``locmap repeat``) without the file.
"""

from __future__ import annotations

import json
import os
from collections.abc import Sequence
from typing import Any

import numpy as np

from locmap.errors import ConfigError, InputError, UnknownNameError
from traversability.data.plan import TrialSpec
from traversability.data.trials import TrialParams, TrialRunner
from traversability.data.trialset import TrialSet

__all__ = ["collect_world", "plan_world", "strips_from_trials", "trials_world", "world_record"]

#: The config key of a collection that holds its world spec (see :func:`world_record`).
WORLD_KEY = "world"


def world_record(world: Any) -> dict | None:
    """The spec of ``world`` as a plain dict, or None when its id alone rebuilds it.

    A registered world (any seed: the seed is stored beside it) needs no record; any other
    spec (a world file, or a file that reuses a registered id with other fields) does.

    Parameters
    ----------
    world : str, os.PathLike or WorldSpec

    Returns
    -------
    dict or None
        JSON-friendly (:func:`locmap.config.to_dict`), what :func:`trials_world` reads back.
    """
    import dataclasses

    from locmap.config import to_dict
    from locmap.errors import LocmapError
    from locmap.sim.registry import world_spec

    spec = world_spec(world)
    try:
        registered = world_spec(spec.id)
    except LocmapError:
        registered = None
    if registered is not None and dataclasses.replace(spec, seed=registered.seed) == registered:
        return None
    return json.loads(json.dumps(to_dict(spec), sort_keys=True))  # the form files store


def trials_world(trialset: TrialSet, world: Any = None):
    """The world a TrialSet was collected in, with its seed.

    Parameters
    ----------
    trialset : TrialSet
        Its ``world_id`` and ``world_seed``, and the world spec its config records for a
        world that is not registered (:func:`world_record`).
    world : str, os.PathLike or WorldSpec, optional
        The world to use instead (``--world``: a file the trials were collected from before
        collections recorded their world); its id must be the TrialSet's.

    Returns
    -------
    WorldSpec

    Raises
    ------
    UnknownNameError
        The TrialSet's world is not registered and recorded nowhere (pass ``world``).
    InputError
        ``world`` is another world than the trials'.
    ConfigError
        The recorded world spec is malformed.
    """
    import dataclasses

    from locmap.config import from_dict
    from locmap.sim.registry import WorldSpec, spec_replace, world_spec

    if not isinstance(trialset, TrialSet):
        raise InputError(f"trialset: expected a TrialSet, got {type(trialset).__name__}")
    wid = trialset.world_id
    if not wid:
        raise InputError("the TrialSet names no world")
    recorded = (trialset.config or {}).get(WORLD_KEY)
    if recorded is not None:
        if not isinstance(recorded, dict):
            raise ConfigError(f"the trials' config.{WORLD_KEY}: expected a world table")
        recorded = from_dict(WorldSpec, recorded, source=f"the trials' config.{WORLD_KEY}")
        if recorded.id != wid:
            raise ConfigError(
                f"the trials' config.{WORLD_KEY}.id {recorded.id!r} is not their world {wid!r}"
            )
    if world is not None:
        spec = world_spec(world)
        if spec.id != wid:
            raise InputError(f"world {spec.id!r} is not the trials' world {wid!r}")
        if recorded is not None and dataclasses.replace(spec, seed=recorded.seed) != recorded:
            raise InputError(
                f"world {spec.id!r} differs from the world the trials recorded; "
                "leave the world out to use the recorded one"
            )
    elif recorded is not None:
        spec = recorded
    else:
        try:
            spec = world_spec(wid)
        except UnknownNameError:
            raise UnknownNameError(
                f"unknown world {wid!r}: it is not registered and the trials do not record "
                "it (collected from a world file before collections recorded their world?); "
                f"give the world file they were collected with (--world FILE.toml, id {wid!r})"
            ) from None
    if trialset.world_seed is not None and trialset.world_seed != spec.seed:
        spec = spec_replace(spec, seed=trialset.world_seed)  # a `collect --seed` collection
    return spec


def plan_world(world: Any, *, max_trials: int | None = None) -> list[TrialSpec]:
    """The world's trial plan (``plan_cell_m`` cells, 4 m; 8 headings, 4 on mars).

    Optionally only its first trials.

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
    specs = plan_trials(
        terrain.extent,
        n_headings=headings_for_world(terrain.spec.id),
        cell_size=terrain.spec.plan_cell_m,
    )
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
        Its config holds ``"trial"`` (the parameters) and, for a world that is not
        registered, ``"world"`` (its spec, :func:`world_record`).

    Raises
    ------
    InputError
        A bad seed or ``max_trials``, or a world whose plan holds no trial (too small).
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
        if not specs:
            from locmap.sim.terrain import get_terrain

            x0, x1, y0, y1 = get_terrain(wspec).extent
            raise InputError(
                f"world {wspec.id!r} ({x1 - x0:g} m x {y1 - y0:g} m) has no trial: no start's "
                "8.5 m x 4 m strip fits inside it (a world needs about 12 m x 12 m, as tiny-v0)"
            )
    config = {"trial": params.to_dict()}
    record = world_record(wspec)
    if record is not None:
        config[WORLD_KEY] = record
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
    keep_settle_failed: bool = False,
    variance: bool = False,
):
    """Cut the strip of every driven trial from a height map, with the trial's label.

    Strips are cut at the trial's recorded start pose (the settled pose). Starts that never
    settled are left out by default, as the thesis abandons them (the rover never drove
    there, so no strip shows why it "failed"); they stay in the TrialSet with their type.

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
    keep_settle_failed : bool
        Keep the starts that never settled, as negatives (cut at the planned pose).
    variance : bool
        Also cut the map's ``variance`` layer (bilinear, m^2) into ``StripDataset.variance``,
        the CNN's optional second channel; a map without one (the world's truth) is known
        exactly, variance 0.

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
    if not keep_settle_failed:
        trialset = trialset.subset(np.flatnonzero(trialset.fail_type_names != "settle_failed"))
    n = len(trialset)
    if n:
        strips = cut_strips(height_map, trialset.start_pose, method, workers=workers)
    else:
        strips = np.zeros((0, 170, 80), np.float32)
    var = None
    if variance:
        layer = height_map.layers.get("variance")
        if layer is None:
            var = np.zeros(strips.shape, np.float32)
        elif n:
            var_map = HeightMap(layer, height_map.origin_xy, height_map.resolution)
            var = np.maximum(cut_strips(var_map, trialset.start_pose, "bilinear"), 0.0)
        else:
            var = np.zeros(strips.shape, np.float32)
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
        variance=var,
        extra={"method": method},
    )


def strip_measured_fraction(height_map: Any, start_pose: np.ndarray) -> np.ndarray:
    """Per strip, the fraction of its cells the map measured (not hole-filled, not unknown).

    A built map fills the cells no frame saw (``filled`` layer); a model sees those as
    smooth facets, so the fraction is the confounder the study controls for (strips above a
    coverage threshold are scored apart). Bilinear: a strip cell counts as measured when
    the four map cells around it are.

    Parameters
    ----------
    height_map : HeightMap
    start_pose : (N, 3) float
        The strips' start poses (``StripDataset.start_pose``).

    Returns
    -------
    (N,) float64 in [0, 1]
    """
    from locmap.heightmap import HeightMap
    from traversability.data.strips import cut_strips

    pose = np.asarray(start_pose, np.float64).reshape(-1, 3)
    if len(pose) == 0:
        return np.zeros(0)
    filled = height_map.layers.get("filled")
    z = height_map.z if filled is None else np.where(filled, np.nan, height_map.z)
    measured = HeightMap(np.asarray(z, np.float32), height_map.origin_xy, height_map.resolution)
    strips, unknown = cut_strips(measured, pose, "bilinear", return_counts=True)
    return 1.0 - np.asarray(unknown, np.float64) / (strips.shape[1] * strips.shape[2])
