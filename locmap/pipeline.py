"""The study: worlds x localizers x seeds -> maps -> traversability, every stage cached.

For each world the trials (labels) are collected once on the true terrain; for each world
and seed one exploration log is simulated and shared by the localizers. Then, for every
(world, seed, localizer)::

    log --localize--> trajectory --map--> HeightMap --cut at the trial starts--> StripDataset
        --train / fit on the same trial split--> models and baselines --> metrics

and the row of metrics: ATE / RPE, map RMSE / bias / coverage against the world's truth,
accuracy / balanced accuracy / AUC and the traversal-time RMSE of every model and baseline.
With ``true_map = true`` the world's own truth map is scored as well (the thesis setting).

Every stage is a folder of :class:`~locmap.cache.StageCache` keyed by the hash of its inputs
(its resolved configuration and the keys of the stages it reads), so a re-run recomputes
only what changed and a crashed study resumes; each folder's ``_stage.json`` carries the
inputs that made it. The (world, seed, localizer) chains run through
:func:`locmap.parallel.map_tasks`: serial, local processes, or a Dask cluster (the cache
folder must then be on a file system the workers share).

This module and :mod:`locmap.cli` are the only places that know every domain package
(DESIGN.md); the domain imports happen inside the functions, so importing it stays cheap.
"""

from __future__ import annotations

import json
import math
import os
import time
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np

from locmap.cache import StageCache
from locmap.errors import ConfigError

__all__ = [
    "DEMO_LOCALIZERS",
    "TABLE_COLUMNS",
    "TRUE_MAP",
    "LocalizerSpec",
    "ModelSpec",
    "StudyConfig",
    "StudyResult",
    "TrialsConfig",
    "bench_localize",
    "format_table",
    "localizer_family",
    "resolve_study",
    "run_study",
    "strip_errors",
]

#: Label (and family) of the world's own truth map when a study scores it.
TRUE_MAP = "true-map"


@dataclass(frozen=True)
class LocalizerSpec:
    """One localizer of a study.

    Parameters
    ----------
    label : str
        Name in tables and plots (unique within a study).
    name : str
        Registered localizer name (``locmap localizers``).
    params : dict
        Its parameters.
    family : str
        Line of the accuracy-vs-ATE plots; empty = derived from ``name``
        (:func:`localizer_family`).
    """

    label: str
    name: str
    params: dict[str, float | int | str | bool] = field(default_factory=dict)
    family: str = ""

    def family_name(self) -> str:
        return self.family or localizer_family(self.name)


def localizer_family(name: str) -> str:
    """The plot family of a registered localizer name: slam, rssi, or the name itself."""
    if name in ("ekf-slam", "fastslam1", "fastslam2", "isam2"):
        return "slam"
    if name.startswith("rssi-"):
        return "rssi"
    return name


@dataclass(frozen=True)
class ModelSpec:
    """A CNN of a study, trained per map for each of its tasks.

    Parameters
    ----------
    label : str
        Name in tables (default: the model name).
    model : str
        Registered network (``traversability.models.available_models``).
    tasks : tuple of {"classification", "regression"}
    train : dict
        Fields of :class:`traversability.train.TrainConfig` (epochs, lr, batch_size,
        max_time_s, ...); ``model``, ``task`` and ``seed`` are set by the study.
    """

    model: str = "compact"
    label: str = ""
    tasks: tuple[str, ...] = ("classification", "regression")
    train: dict[str, Any] = field(default_factory=dict)

    def name(self) -> str:
        return self.label or self.model


@dataclass(frozen=True)
class TrialsConfig:
    """The physics trials of each world (collected once, shared by every map).

    Parameters
    ----------
    max_trials : int or None
        The first trials of the world's plan only; None = the whole plan.
    params : dict
        Fields of :class:`traversability.collect.TrialParams`.
    shard_size : int
        Trials per resumable shard.
    """

    max_trials: int | None = None
    params: dict[str, Any] = field(default_factory=dict)
    shard_size: int = 64


#: The localizers of the demo study (study-demo.toml spells the same out).
DEMO_LOCALIZERS: tuple[LocalizerSpec, ...] = (
    LocalizerSpec("ground-truth", "ground-truth"),
    LocalizerSpec("dead-reckoning", "dead-reckoning"),
    LocalizerSpec(
        "perturbed(0.01)", "perturbed-truth", {"drift_xy_per_m": 0.01, "drift_yaw_per_m": 0.001}
    ),
    LocalizerSpec(
        "perturbed(0.03)", "perturbed-truth", {"drift_xy_per_m": 0.03, "drift_yaw_per_m": 0.003}
    ),
    LocalizerSpec(
        "perturbed(0.10)", "perturbed-truth", {"drift_xy_per_m": 0.10, "drift_yaw_per_m": 0.01}
    ),
    LocalizerSpec("ekf-slam", "ekf-slam"),
    LocalizerSpec("fastslam2", "fastslam2"),
    LocalizerSpec("isam2", "isam2"),
    LocalizerSpec("rssi-epfpg", "rssi-epfpg"),
)


def _demo_explore() -> dict[str, Any]:
    # data/worlds/explore-quick.toml: lanes twice the swath apart, a keyframe per metre, the
    # RSSI survey on (rssi-* localizers train on it)
    return {
        "mode": "kinematic",
        "speed_m_s": 1.2,
        "lane_spacing_m": 3.0,
        "keyframe_distance_m": 1.0,
        "keyframe_angle_rad": 0.35,
        "sensors": {"landmarks": {"rate_hz": 5.0}},
        "survey": {"enabled": True, "lane_spacing_m": 4.0},
    }


def _demo_models() -> tuple[ModelSpec, ...]:
    # ~430 training strips with ~8 % failures: early stopping on a 43-strip validation part
    # is noise, so the demo trains its full 25 epochs (the best validation loss is still kept)
    return (ModelSpec("compact", train={"epochs": 25, "patience": 25, "lr": 1e-3}),)


@dataclass(frozen=True)
class StudyConfig:
    """A study (TOML: see ``data/configs/study-*.toml``; the defaults are study-demo).

    Parameters
    ----------
    name : str
        Results go to ``<results>/<name>/``.
    worlds : tuple of str
        World ids (``locmap worlds``) or world TOML files.
    seeds : tuple of int
        One exploration log per (world, seed); the seed also drives the localizers and the
        training.
    localizers : tuple of LocalizerSpec
    true_map : bool
        Also score the world's true height map (ATE and map error 0).
    explore : dict
        Fields of :class:`locmap.sim.explore.ExploreConfig`.
    map : dict
        Fields of :class:`mapping.build.MapConfig`.
    trials : TrialsConfig
    strip_method : {"bilinear", "clough-tocher"}
        How strips are resampled from a map. Bilinear by default: the maps are already
        on a 5 cm grid (the strips' own), where both agree to a fraction of the cell's
        height noise, and Clough-Tocher costs ~0.13 s per strip.
    models : tuple of ModelSpec
    baselines : tuple of str
        Names of ``traversability.baselines.BASELINES`` (each fitted ordinary and optimal).
    split : {"stratified", "region"}
        The trial split shared by every map.
    test_fraction, split_seed, region_block_m
        Its parameters.
    workers : int
        Processes for the chains and the trials (2: the 2-core machine the demo is sized
        for).
    scheduler : str or None
        Dask scheduler address (``tcp://host:8786``) or "local-cluster" (a LocalCluster).
    """

    name: str = "study-demo"
    worlds: tuple[str, ...] = ("lunar-small-v0",)
    seeds: tuple[int, ...] = (0,)
    localizers: tuple[LocalizerSpec, ...] = DEMO_LOCALIZERS
    true_map: bool = False
    explore: dict[str, Any] = field(default_factory=_demo_explore)
    map: dict[str, Any] = field(default_factory=lambda: {"resolution": 0.05, "fill": True})
    trials: TrialsConfig = field(default_factory=TrialsConfig)
    strip_method: Literal["bilinear", "clough-tocher"] = "bilinear"
    models: tuple[ModelSpec, ...] = field(default_factory=_demo_models)
    baselines: tuple[str, ...] = ("max-height", "mean-height", "upd", "roughness")
    split: Literal["stratified", "region"] = "stratified"
    test_fraction: float = 0.2
    split_seed: int = 0
    region_block_m: float = 20.0
    workers: int = 2
    scheduler: str | None = None


#: Columns of ``table.csv`` (one row per world, seed, localizer, method and fit).
TABLE_COLUMNS: tuple[str, ...] = (
    "world",
    "seed",
    "localizer",
    "family",
    "method",
    "kind",
    "fit",
    "ate_rmse_m",
    "ate_max_m",
    "yaw_rmse_rad",
    "rpe_5m_m",
    "map_rmse_m",
    "map_bias_m",
    "map_p95_m",
    "coverage",
    "z_rmse_m",
    "strip_rmse_m",
    "strip_offset_m",
    "strip_coverage",
    "accuracy",
    "balanced_accuracy",
    "auc",
    "positive_rate",
    "n_test",
    "time_rmse_s",
    "time_mae_s",
    "time_rmse_mean_s",
)


@dataclass
class _Resolved:
    """A study's configuration turned into the domain packages' typed configs."""

    config: StudyConfig
    explore: Any  # ExploreConfig
    map: Any  # MapConfig
    trial_params: Any  # TrialParams
    train: dict  # (model label, task) -> TrainConfig without the seed


def resolve_study(config: StudyConfig) -> _Resolved:
    """Check every name and parameter of a study before anything runs.

    Raises
    ------
    ConfigError, UnknownNameError
        Naming the field (``localizers[2].name``, ``models[0].train.epochs``, ...).
    """
    from locmap.config import from_dict, to_dict
    from locmap.errors import UnknownNameError
    from locmap.localization import available_localizers, localizer_info

    if not isinstance(config, StudyConfig):
        raise ConfigError(f"expected a StudyConfig, got {type(config).__name__}")
    if not config.name or "/" in config.name or config.name.startswith("."):
        raise ConfigError(f"name: {config.name!r} is not a folder name")
    if not config.worlds:
        raise ConfigError("worlds: a study needs at least one world")
    if not config.seeds:
        raise ConfigError("seeds: a study needs at least one seed")
    if not config.localizers and not config.true_map:
        raise ConfigError("localizers: none given and true_map is false: nothing to score")
    if config.workers < 1:
        raise ConfigError(f"workers: expected >= 1, got {config.workers}")
    from locmap.parallel import check_scheduler

    check_scheduler(config.scheduler)  # a bad address fails now, not after the trials
    if not 0.0 < config.test_fraction < 1.0:
        raise ConfigError(f"test_fraction: expected in (0, 1), got {config.test_fraction}")
    from locmap.sim.registry import world_spec

    for i, w in enumerate(config.worlds):
        try:
            world_spec(w)
        except UnknownNameError as exc:
            raise UnknownNameError(f"worlds[{i}]: {exc}") from None
    labels = [s.label for s in config.localizers]
    dup = sorted({x for x in labels if labels.count(x) > 1})
    if dup:
        raise ConfigError(f"localizers: labels must be unique, repeated: {dup}")
    if TRUE_MAP in labels:
        raise ConfigError(f"localizers: the label {TRUE_MAP!r} is reserved for true_map")
    names = available_localizers()
    for i, spec in enumerate(config.localizers):
        if spec.name not in names:
            import difflib

            near = difflib.get_close_matches(spec.name, names, n=1)
            hint = f"; did you mean {near[0]!r}?" if near else ""
            raise UnknownNameError(
                f"localizers[{i}].name: unknown localizer {spec.name!r}{hint} "
                f"(known: {', '.join(names)})"
            )
        known = localizer_info(spec.name)["params"]
        extra = sorted(set(spec.params) - set(known))
        if extra:
            raise ConfigError(
                f"localizers[{i}].params: {spec.name} has no parameter(s) {extra} "
                f"(known: {sorted(known)})"
            )
    from locmap.sim.explore import ExploreConfig
    from mapping.build import MapConfig
    from traversability.baselines import BASELINES
    from traversability.collect import TrialParams
    from traversability.models import available_models
    from traversability.train import TrainConfig

    explore = from_dict(ExploreConfig, config.explore, source="explore")
    map_cfg = from_dict(MapConfig, config.map, source="map")
    trial_params = from_dict(TrialParams, config.trials.params, source="trials.params")
    if config.trials.max_trials is not None and config.trials.max_trials < 1:
        raise ConfigError(f"trials.max_trials: expected >= 1, got {config.trials.max_trials}")
    for i, b in enumerate(config.baselines):
        if b not in BASELINES:
            raise UnknownNameError(
                f"baselines[{i}]: unknown baseline {b!r} (known: {', '.join(BASELINES)})"
            )
    train: dict = {}
    models = available_models()
    seen = set()
    for i, m in enumerate(config.models):
        if m.model not in models:
            raise UnknownNameError(
                f"models[{i}].model: unknown model {m.model!r} (known: {', '.join(models)})"
            )
        if m.name() in seen:
            raise ConfigError(f"models[{i}]: label {m.name()!r} repeated")
        seen.add(m.name())
        if not m.tasks:
            raise ConfigError(f"models[{i}].tasks: at least one task")
        for task in m.tasks:
            if task not in ("classification", "regression"):
                raise ConfigError(
                    f"models[{i}].tasks: expected classification or regression, got {task!r}"
                )
            for key in ("model", "task", "seed"):
                if key in m.train:
                    raise ConfigError(f"models[{i}].train.{key}: set by the study, remove it")
            cfg = from_dict(
                TrainConfig,
                {**m.train, "model": m.model, "task": task},
                source=f"models[{i}].train",
            )
            cfg.validate()
            train[(m.name(), task)] = cfg
    # the resolved configs are hashed into the cache keys: make sure they serialise
    to_dict(explore), to_dict(map_cfg), to_dict(trial_params)
    return _Resolved(config, explore, map_cfg, trial_params, train)


@dataclass
class StudyResult:
    """What :func:`run_study` returns.

    Attributes
    ----------
    rows : list of dict
        The rows of ``table.csv`` (:data:`TABLE_COLUMNS`).
    out_dir : Path
    files : dict of str to Path
        ``table``, ``summary``, ``timings``, ``config`` and each plot.
    summary : str
        The Markdown summary table.
    cache_hits, cache_misses : dict of str to int
        Per stage, over the whole run (all workers).
    seconds : float
    """

    rows: list
    out_dir: Path
    files: dict
    summary: str
    cache_hits: dict
    cache_misses: dict
    seconds: float


# ----------------------------------------------------------------------------- the stages


def _jsonable(obj):
    from traversability.report import jsonable

    return jsonable(obj)


def _cfg_dict(obj) -> dict:
    from locmap.config import to_dict

    return to_dict(obj)


def _progress_on(progress: bool | None) -> bool:
    import sys

    return sys.stderr.isatty() if progress is None else bool(progress)


def _stage_trials(cache: StageCache, world: str, res: _Resolved, progress: bool) -> Path:
    """Collect (or resume) the world's trials; the shards live outside the stage folder."""
    cfg = res.config
    inputs = {
        "world": world,
        "max_trials": cfg.trials.max_trials,
        "params": _cfg_dict(res.trial_params),
    }

    def compute(folder: Path):
        import shutil

        from traversability.collect import collect_world
        from traversability.trialset import write_trialset

        # a crash mid-collection keeps its finished shards here and resumes from them
        work = cache.root / "trials-work" / StageCache.key("trials", inputs)
        ts = collect_world(
            world,
            work,
            workers=cfg.workers,
            scheduler=cfg.scheduler,
            resume=True,
            max_trials=cfg.trials.max_trials,
            progress=progress,
            params=res.trial_params,
            shard_size=cfg.trials.shard_size,
        )
        write_trialset(folder / "trials.h5", ts)
        shutil.rmtree(work, ignore_errors=True)
        return {
            "n_trials": len(ts),
            "success_rate": float(np.mean(ts.success)) if len(ts) else math.nan,
        }

    return cache.run("trials", inputs, compute)


def _stage_truth(cache: StageCache, world: str) -> Path:
    def compute(folder: Path):
        from locmap.sim.terrain import get_terrain

        hm = get_terrain(world).truth()
        hm.save(folder / "truth.npz")
        return {"shape": list(hm.shape), "resolution": hm.resolution}

    return cache.run("truth", {"world": world}, compute)


def _stage_explore(cache: StageCache, world: str, seed: int, res: _Resolved, progress) -> Path:
    inputs = {"world": world, "seed": seed, "explore": _cfg_dict(res.explore)}

    def compute(folder: Path):
        from locmap.sensorlog import write_sensorlog
        from locmap.sim.explore import explore

        result = explore(world, seed, res.explore, progress=progress)
        write_sensorlog(folder / "log.h5", result.log)
        np.save(folder / "route.npy", np.asarray(result.route, np.float64), allow_pickle=False)
        return _jsonable(result.stats)

    return cache.run("explore", inputs, compute)


def _stage_localize(cache: StageCache, explore_dir: Path, spec: LocalizerSpec, seed: int) -> Path:
    inputs = {"explore": explore_dir.name, "name": spec.name, "params": spec.params, "seed": seed}

    def compute(folder: Path):
        from locmap.localization import make_localizer, run_localizer
        from locmap.metrics import ate, rpe
        from locmap.sensorlog import read_sensorlog
        from locmap.trajectory import write_tum

        log = read_sensorlog(explore_dir / "log.h5", frames=False)
        loc = make_localizer(spec.name, log=log, **spec.params)
        t0 = time.perf_counter()
        traj, covs = run_localizer(log, loc, seed=seed, progress=False)
        seconds = time.perf_counter() - t0
        write_tum(
            folder / "trajectory.tum",
            traj,
            header=f"{spec.name} {json.dumps(spec.params, sort_keys=True)} seed={seed}",
        )
        np.save(folder / "covariances.npy", np.asarray(covs, np.float64), allow_pickle=False)
        truth = log.truth_trajectory()
        a = ate(traj, truth)
        rpe_5m = (
            rpe(traj, truth, delta=5.0, delta_unit="m").translation.rmse
            if truth.path_length() > 5.0
            else math.nan
        )
        return _jsonable(
            {
                "ate_rmse_m": a.translation.rmse,
                "ate_max_m": a.translation.max,
                "yaw_rmse_rad": a.yaw.rmse,
                "rpe_5m_m": rpe_5m,
                "seconds": seconds,
                "ms_per_step": 1e3 * seconds / max(log.n_steps, 1),
            }
        )

    return cache.run("localize", inputs, compute)


def _stage_map(
    cache: StageCache, explore_dir: Path, loc_dir: Path, truth_dir: Path, res: _Resolved
) -> Path:
    inputs = {
        "explore": explore_dir.name,
        "localize": loc_dir.name,
        "truth": truth_dir.name,
        "map": _cfg_dict(res.map),
    }

    def compute(folder: Path):
        from locmap.heightmap import HeightMap
        from locmap.sensorlog import read_sensorlog
        from locmap.trajectory import read_tum
        from mapping.build import build_map
        from mapping.metrics import map_error

        log = read_sensorlog(explore_dir / "log.h5")
        traj = read_tum(loc_dir / "trajectory.tum")
        covs = np.load(loc_dir / "covariances.npy", allow_pickle=False)
        t0 = time.perf_counter()
        built = build_map(log, traj, res.map, covariances=covs, progress=False)
        seconds = time.perf_counter() - t0
        built.height_map.save(folder / "map.npz")
        # the height of the poses the frames were placed with (planar localizers: lifted from
        # odometry and the IMU), against the truth: what a planar ATE does not see
        z_true = np.interp(built.trajectory.t, log.t, log.truth_xyz[:, 2])
        z_rmse = float(np.sqrt(np.mean((built.trajectory.xyz[:, 2] - z_true) ** 2)))
        truth = HeightMap.load(truth_dir / "truth.npz")
        err = map_error(built.height_map, truth, include_filled=False)
        var = built.height_map.layers.get("variance")
        sigma = (
            float(np.sqrt(np.nanmean(var)))
            if var is not None and np.isfinite(var).any()
            else math.nan
        )
        return _jsonable(
            {
                "map_rmse_m": err.rmse,
                "map_bias_m": err.bias,
                "map_p95_m": err.p95_abs,
                "coverage": err.coverage,
                "map_sigma_m": sigma,
                "z_rmse_m": z_rmse,
                "seconds": seconds,
            }
        )

    return cache.run("map", inputs, compute)


def _stage_strips(
    cache: StageCache,
    map_dir: Path,
    map_file: str,
    trials_dir: Path,
    label: str,
    res: _Resolved,
    truth_strips_dir: Path | None = None,
    workers: int = 1,
) -> Path:
    inputs = {
        "map": map_dir.name,
        "map_file": map_file,
        "trials": trials_dir.name,
        "method": res.config.strip_method,
        "truth_strips": truth_strips_dir.name if truth_strips_dir is not None else None,
    }

    def compute(folder: Path):
        from locmap.heightmap import HeightMap
        from traversability.collect import strips_from_trials
        from traversability.dataset import write_strip_dataset
        from traversability.strips import count_unknown
        from traversability.trialset import read_trialset

        ts = read_trialset(trials_dir / "trials.h5")
        hm = HeightMap.load(map_dir / map_file)
        t0 = time.perf_counter()
        ds = strips_from_trials(
            ts,
            hm,
            method=res.config.strip_method,
            map_id=map_dir.name,
            localizer=label,
            workers=workers,
        )
        seconds = time.perf_counter() - t0
        write_strip_dataset(folder / "strips.h5", ds)
        unknown = count_unknown(ds.strips) if len(ds) else np.zeros(0)
        out = {
            "n": len(ds),
            "seconds": seconds,
            "unknown_fraction": float(np.mean(unknown) / (170 * 80)) if len(ds) else math.nan,
        }
        if truth_strips_dir is not None:
            from traversability.dataset import read_strip_dataset

            out.update(strip_errors(ds.strips, read_strip_dataset(truth_strips_dir / "strips.h5")))
        return out

    return cache.run("strips", inputs, compute)


def strip_errors(strips: np.ndarray, truth, *, min_known: float = 0.5) -> dict:
    """How the strips of a map differ from the same strips of the true map.

    A model sees a strip relative to its start height
    (:func:`traversability.dataset.normalize_strips`), so a height offset common to the
    whole strip does not change what it sees. ``strip_rmse_m`` is therefore the RMSE after
    removing each strip's mean difference (averaged over the strips with at least
    ``min_known`` of their cells known in both), ``strip_offset_m`` the RMS of those means,
    ``strip_coverage`` the mean known fraction.

    Parameters
    ----------
    strips : (N, 170, 80) float32
    truth : StripDataset
        Strips of the same trials cut from the world's truth.
    """
    t = truth.strips
    if strips.shape != t.shape:
        raise ConfigError(f"strip_errors: {strips.shape} strips against {t.shape} truth strips")
    n = len(strips)
    if n == 0:
        return {"strip_rmse_m": math.nan, "strip_offset_m": math.nan, "strip_coverage": math.nan}
    d = (strips.astype(np.float64) - t).reshape(n, -1)
    known = np.isfinite(d)
    frac = known.mean(axis=1)
    use = frac >= min_known
    if not np.any(use):
        return {"strip_rmse_m": math.nan, "strip_offset_m": math.nan,
                "strip_coverage": float(frac.mean())}  # fmt: skip
    du = np.where(known[use], d[use], np.nan)
    mean = np.nanmean(du, axis=1)
    rmse = np.sqrt(np.nanmean((du - mean[:, None]) ** 2, axis=1))
    return {
        "strip_rmse_m": float(rmse.mean()),
        "strip_offset_m": float(np.sqrt(np.mean(mean**2))),
        "strip_coverage": float(frac.mean()),
    }


def _split_inputs(cfg: StudyConfig) -> dict:
    return {
        "kind": cfg.split,
        "test_fraction": cfg.test_fraction,
        "seed": cfg.split_seed,
        "block_m": cfg.region_block_m,
    }


def _split(ds, cfg: StudyConfig):
    from traversability.dataset import region_split, stratified_split

    if cfg.split == "region":
        return region_split(ds, cfg.test_fraction, block_m=cfg.region_block_m, seed=cfg.split_seed)
    return stratified_split(ds, cfg.test_fraction, seed=cfg.split_seed)


def _stage_model(
    cache: StageCache, strips_dir: Path, train_cfg, seed: int, res: _Resolved, label: str
) -> Path:
    from locmap.config import replace
    from traversability.models import model_build_kwargs

    cfg = replace(train_cfg, seed=seed)
    inputs = {
        "strips": strips_dir.name,
        "train": _cfg_dict(cfg),
        # the backbone's resolved parameters: a changed default is a different model
        "architecture": _jsonable(model_build_kwargs(cfg.model, **cfg.model_kwargs)),
        "split": _split_inputs(res.config),
        # test strips are scored averaged with their mirror images (traversability.train.
        # predict); part of the key, so that rows cached before that change are not reused
        "scoring": {"mirror_average": True},
    }

    def compute(folder: Path):
        from traversability.dataset import read_strip_dataset
        from traversability.train import evaluate, train_model

        ds = read_strip_dataset(strips_dir / "strips.h5")
        train_idx, test_idx = _split(ds, res.config)
        result = train_model(ds, cfg, folder, train_idx=train_idx, progress=False)
        row = evaluate(result.model, ds, test_idx, mirror_average=True)
        row["model"] = label
        row["training"] = result.summary()
        return _jsonable(row)

    return cache.run("model", inputs, compute)


def _stage_baselines(cache: StageCache, strips_dir: Path, seed: int, res: _Resolved) -> Path:
    inputs = {
        "strips": strips_dir.name,
        "methods": list(res.config.baselines),
        "split": _split_inputs(res.config),
        "seed": seed,
    }

    def compute(folder: Path):
        from traversability.baselines import run_baselines
        from traversability.dataset import read_strip_dataset

        ds = read_strip_dataset(strips_dir / "strips.h5")
        train_idx, test_idx = _split(ds, res.config)
        rows = run_baselines(
            ds.subset(train_idx),
            ds.subset(test_idx),
            methods=tuple(res.config.baselines),
            random_state=seed,
            progress=False,
        )
        return _jsonable(rows)

    return cache.run("baselines", inputs, compute)


# ------------------------------------------------------------------------------ the chains


@dataclass(frozen=True)
class _Chain:
    """One (world, seed, localizer) of a study: everything a worker needs."""

    world: str
    seed: int
    spec: LocalizerSpec | None  # None: the world's true map
    explore_dir: str | None
    trials_dir: str
    truth_dir: str
    truth_strips_dir: str
    cache_root: str
    resolved: _Resolved
    torch_threads: int | None


def _run_chain(chain: _Chain) -> dict:
    """Localize, map, cut strips, train and score; returns rows and cache counters."""
    if chain.torch_threads:
        import torch

        torch.set_num_threads(chain.torch_threads)
    cache = StageCache(chain.cache_root)
    res = chain.resolved
    trials_dir, truth_dir = Path(chain.trials_dir), Path(chain.truth_dir)
    truth_strips_dir = Path(chain.truth_strips_dir)
    base: dict[str, Any] = {"world": chain.world, "seed": chain.seed}
    timings: dict[str, float] = {}
    if chain.spec is None:
        label = TRUE_MAP
        base.update(localizer=label, family=TRUE_MAP)
        base.update(
            ate_rmse_m=0.0, ate_max_m=0.0, yaw_rmse_rad=0.0, rpe_5m_m=0.0, map_rmse_m=0.0,
            map_bias_m=0.0, map_p95_m=0.0, coverage=1.0, z_rmse_m=0.0, strip_rmse_m=0.0,
            strip_offset_m=0.0, strip_coverage=1.0,
        )  # fmt: skip
        map_dir, map_file = truth_dir, "truth.npz"
        trajectory = None
    else:
        spec = chain.spec
        label = spec.label
        base.update(localizer=label, family=spec.family_name())
        explore_dir = Path(chain.explore_dir)
        loc_dir = _stage_localize(cache, explore_dir, spec, chain.seed)
        loc = cache.record(loc_dir)["result"]
        map_dir = _stage_map(cache, explore_dir, loc_dir, truth_dir, res)
        mp = cache.record(map_dir)["result"]
        map_file = "map.npz"
        trajectory = str(loc_dir / "trajectory.tum")
        for k in ("ate_rmse_m", "ate_max_m", "yaw_rmse_rad", "rpe_5m_m"):
            base[k] = loc[k]
        for k in ("map_rmse_m", "map_bias_m", "map_p95_m", "coverage", "z_rmse_m"):
            base[k] = mp[k]
        timings.update(localize_s=loc["seconds"], map_s=mp["seconds"])
    if chain.spec is None:
        strips_dir = truth_strips_dir
    else:
        strips_dir = _stage_strips(
            cache, map_dir, map_file, trials_dir, label, res, truth_strips_dir
        )
        st = cache.record(strips_dir)["result"]
        for k in ("strip_rmse_m", "strip_offset_m", "strip_coverage"):
            base[k] = st.get(k)
        timings["strips_s"] = st["seconds"]
    method_rows: list[dict] = []
    for (model_label, _task), train_cfg in res.train.items():
        model_dir = _stage_model(cache, strips_dir, train_cfg, chain.seed, res, model_label)
        row = cache.record(model_dir)["result"]
        method_rows.append(row)
        timings[f"train_{model_label}_{_task}_s"] = row["training"]["train_seconds"]
    if res.config.baselines:
        bl_dir = _stage_baselines(cache, strips_dir, chain.seed, res)
        method_rows.extend(cache.record(bl_dir)["result"])
    rows = [{**base, **r} for r in _merge_tasks(method_rows)]
    return {
        "rows": rows,
        "timings": {**base, **timings},
        "map": str(map_dir / map_file),
        "strips": str(strips_dir / "strips.h5"),
        "trajectory": trajectory,
        "hits": dict(cache.hits),
        "misses": dict(cache.misses),
    }


def _merge_tasks(method_rows: list[dict]) -> list[dict]:
    """One row per (method, fit) with the classification and regression scores side by side."""
    merged: dict[tuple, dict] = {}
    for r in method_rows:
        key = (r["model"], r.get("fit", "trained"))
        m = merged.setdefault(
            key,
            {"method": r["model"], "kind": r.get("kind", "cnn"), "fit": r.get("fit", "trained")},
        )
        if r["task"] == "classification":
            for k in ("accuracy", "balanced_accuracy", "auc", "positive_rate"):
                m[k] = r.get(k)
            m["n_test"] = r.get("n")
        else:
            m["time_rmse_s"] = r.get("rmse_s")
            m["time_mae_s"] = r.get("mae_s")
            m["time_rmse_mean_s"] = r.get("rmse_mean_s")
    return list(merged.values())


# ------------------------------------------------------------------------------- the study


def run_study(
    config: StudyConfig | None = None,
    results_dir: str | os.PathLike = "results",
    *,
    cache_dir: str | os.PathLike | None = None,
    progress: bool | None = None,
) -> StudyResult:
    """Run a study (or resume it), write its table, summary and plots.

    Parameters
    ----------
    config : StudyConfig, optional
        Default: the demo study.
    results_dir : path
        Outputs go to ``results_dir/<config.name>/``.
    cache_dir : path, optional
        Stage cache (default ``results_dir/cache``, shared by the studies there).
    progress : bool, optional
        Progress bars; default: when stderr is a terminal.

    Returns
    -------
    StudyResult
    """
    from locmap.config import save_resolved_config
    from locmap.parallel import map_tasks

    t_start = time.perf_counter()
    config = config or StudyConfig()
    res = resolve_study(config)  # every name and parameter is checked before any work
    show = _progress_on(progress)
    out = Path(results_dir) / config.name
    out.mkdir(parents=True, exist_ok=True)
    cache = StageCache(cache_dir if cache_dir is not None else Path(results_dir) / "cache")
    cache.clean_partial()
    save_resolved_config(config, out)
    hits, misses = Counter(), Counter()
    serial = config.workers == 1 and config.scheduler is None
    chains: list[_Chain] = []
    worlds_info: dict[str, dict] = {}
    n_cpu = os.cpu_count() or 1
    threads = None if serial else max(1, n_cpu // config.workers)
    for world in config.worlds:
        _say(show, f"[{config.name}] {world}: trials")
        trials_dir = _stage_trials(cache, world, res, show)
        truth_dir = _stage_truth(cache, world)
        # in this process, so the Clough-Tocher path may use the workers
        truth_strips_dir = _stage_strips(
            cache, truth_dir, "truth.npz", trials_dir, TRUE_MAP, res, None, config.workers
        )
        worlds_info[world] = {
            "trials": trials_dir,
            "truth": truth_dir,
            "truth_strips": truth_strips_dir,
            "explore": {},
        }
        for seed in config.seeds:
            explore_dir = None
            if config.localizers:
                _say(show, f"[{config.name}] {world}: exploration, seed {seed}")
                explore_dir = _stage_explore(cache, world, seed, res, show)
                worlds_info[world]["explore"][seed] = explore_dir
            specs: list[LocalizerSpec | None] = [None] if config.true_map else []
            specs += list(config.localizers)
            for spec in specs:
                chains.append(
                    _Chain(
                        world=world,
                        seed=seed,
                        spec=spec,
                        explore_dir=str(explore_dir) if explore_dir else None,
                        trials_dir=str(trials_dir),
                        truth_dir=str(truth_dir),
                        truth_strips_dir=str(truth_strips_dir),
                        cache_root=str(cache.root),
                        resolved=res,
                        torch_threads=threads,
                    )
                )
    hits.update(cache.hits)
    misses.update(cache.misses)
    outcomes = map_tasks(
        _run_chain,
        chains,
        workers=config.workers,
        scheduler=config.scheduler,
        progress=show,
        desc=f"{config.name}: localize, map, train",
    )
    rows, timings = [], []
    for o in outcomes:
        rows.extend(o["rows"])
        timings.append(o["timings"])
        hits.update(o["hits"])
        misses.update(o["misses"])
    rows = [{c: r.get(c) for c in TABLE_COLUMNS} for r in rows]
    from locmap import study_report

    files = {"config": out / "config.resolved.toml"}
    files["table"] = study_report.write_csv(out / "table.csv", rows, TABLE_COLUMNS)
    files["timings"] = study_report.write_csv(out / "timings.csv", timings)
    summary = study_report.summary_markdown(rows, config)
    files["plots"] = study_report.write_plots(out, rows, outcomes, worlds_info, config)
    seconds = time.perf_counter() - t_start
    cache_line = (
        f"cache: {sum(hits.values())} stages reused, {sum(misses.values())} computed "
        f"({json.dumps(dict(sorted(misses.items())))} computed)"
    )
    from locmap._io import atomic_write_text

    atomic_write_text(
        out / "summary.md",
        f"# Study {config.name}\n\n{summary}\n\n{cache_line}; {seconds:.0f} s.\n\n"
        + "".join(f"![{k}]({Path(v).name})\n" for k, v in files["plots"].items()),
    )
    files["summary"] = out / "summary.md"
    return StudyResult(
        rows=rows,
        out_dir=out,
        files=files,
        summary=summary,
        cache_hits=dict(hits),
        cache_misses=dict(misses),
        seconds=seconds,
    )


def _say(show: bool, text: str) -> None:
    if show:
        from tqdm import tqdm

        tqdm.write(text)


def format_table(rows: list[dict]) -> str:
    """A Markdown table of result rows (floats with 4 significant digits)."""
    if not rows:
        return "(no results)"
    cols = list(rows[0])

    def fmt(v):
        return f"{v:.4g}" if isinstance(v, float) else str(v)

    lines = ["| " + " | ".join(cols) + " |", "|" + "|".join("---" for _ in cols) + "|"]
    lines += ["| " + " | ".join(fmt(r[c]) for c in cols) + " |" for r in rows]
    return "\n".join(lines)


def bench_localize(
    log,
    names: list[str] | None = None,
    *,
    repeats: int = 3,
    seed: int = 0,
) -> list[dict]:
    """Time each localizer over a log: best-of-``repeats`` milliseconds per step and ATE.

    Parameters
    ----------
    log : path, SensorLog or None
        None uses the synthetic loop log (600 steps).
    names : list of str, optional
        Registered names; all by default.
    """
    from locmap.localization import available_localizers, make_localizer, run_localizer
    from locmap.metrics import ate
    from locmap.sensorlog import SensorLog, read_sensorlog

    if log is None:
        from locmap.testing import make_synthetic_log

        log = make_synthetic_log(seed=seed, n_steps=600)
    elif not isinstance(log, SensorLog):
        log = read_sensorlog(log, frames=False)
    truth = log.truth_trajectory()
    rows = []
    for name in names or available_localizers():
        loc = make_localizer(name, log=log)
        times = []
        for _ in range(max(1, repeats)):
            t0 = time.perf_counter()
            traj, _ = run_localizer(log, loc, seed=seed, progress=False)
            times.append(time.perf_counter() - t0)
        rows.append(
            {
                "bench": "localize",
                "localizer": name,
                "steps": log.n_steps,
                "ms_per_step": 1e3 * float(np.min(times)) / log.n_steps,
                "ate_rmse_m": ate(traj, truth).translation.rmse,
            }
        )
    return rows
