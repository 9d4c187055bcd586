"""The study's configuration: what a study sweeps, and its resolution into stage configs.

A :class:`StudyConfig` names worlds, localizers (:class:`LocalizerSpec`), seeds, models
(:class:`ModelSpec`) and the trials (:class:`TrialsConfig`); :func:`resolve_study` checks
every name and parameter against the domain packages before any work starts.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Literal

from locmap.errors import ConfigError

__all__ = [
    "DEMO_LOCALIZERS",
    "TABLE_COLUMNS",
    "TRUE_MAP",
    "LocalizerSpec",
    "ModelSpec",
    "StudyConfig",
    "TrialsConfig",
    "localizer_family",
    "resolve_study",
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
        Its parameters, as the TOML gives them (an integer stays an integer: a localizer may
        ask for one, as iSAM2's ``update_every`` does).
    family : str
        Line of the accuracy-vs-ATE plots; empty = derived from ``name``
        (:func:`localizer_family`).
    """

    label: str
    name: str
    # int before float: the union takes the first type that fits, and float would turn 50
    # into 50.0 (which check_count refuses)
    params: dict[str, int | float | str | bool] = field(default_factory=dict)
    family: str = ""

    def family_name(self) -> str:
        """The line this localizer draws in the accuracy-vs-ATE plots."""
        return self.family or localizer_family(self.name)


def localizer_family(name: str) -> str:
    """The plot family of a registered localizer: its ``family`` (slam, rssi) or its name."""
    from locmap.localization import localizer_family as family

    return family(name)


@dataclass(frozen=True)
class ModelSpec:
    """A CNN of a study, trained per map for each of its tasks.

    Parameters
    ----------
    label : str
        Name in tables (default: the model name).
    model : str
        Registered network (``traversability.learn.models.available_models``).
    tasks : tuple of {"classification", "regression"}
    train : dict
        Fields of :class:`traversability.learn.train.TrainConfig` (epochs, lr, batch_size,
        max_time_s, ...); ``model``, ``task`` and ``seed`` are set by the study.
    """

    model: str = "compact"
    label: str = ""
    tasks: tuple[str, ...] = ("classification", "regression")
    train: dict[str, Any] = field(default_factory=dict)

    def name(self) -> str:
        """The model's name in tables: its label, else the model name."""
        return self.label or self.model


@dataclass(frozen=True)
class TrialsConfig:
    """The physics trials of each world (collected once, shared by every map).

    Parameters
    ----------
    max_trials : int or None
        The first trials of the world's plan only; None = the whole plan.
    params : dict
        Fields of :class:`traversability.data.trials.TrialParams`.
    shard_size : int
        Trials per resumable shard.
    keep_settle_failed : bool
        Keep the starts that never settled in the strip datasets, as negatives; by default
        they are left out, as the thesis abandons them (they stay in the TrialSet).
    shipped : {"auto", "always", "never"}
        Use the package's shipped trial set of a world (:mod:`traversability.data.shipped`)
        instead of collecting it: where one exists (``auto``), for every world (``always``;
        a world without one is refused before any work), or never. ``verify`` of its trials
        are re-simulated first; a mismatch stops the study.
    file : str
        A collected TrialSet (``locmap collect``'s ``trials.h5``) to use instead of
        collecting, checked like a shipped set; one world per study then. Empty: collect.
    verify : int
        Shipped (or ``file``) trials re-simulated before use (0: none).
    """

    max_trials: int | None = None
    params: dict[str, Any] = field(default_factory=dict)
    shard_size: int = 64
    keep_settle_failed: bool = False
    shipped: Literal["auto", "always", "never"] = "auto"
    file: str = ""
    verify: int = 12


#: The localizers of the demo study (study-demo.toml spells the same out). Seven, not the
#: nine of before the true map's cross-validation: FastSLAM 2.0 (0.46 m ATE) and
#: perturbed(0.03) (0.58 m) sat beside EKF-SLAM, iSAM2 and perturbed(0.01) (0.38-0.42 m) and
#: cost as much as the four further folds (about 85 s of compute each); the demo stays within
#: its 10 minutes. study-full.toml has every localizer.
DEMO_LOCALIZERS: tuple[LocalizerSpec, ...] = (
    LocalizerSpec("ground-truth", "ground-truth"),
    LocalizerSpec("dead-reckoning", "dead-reckoning"),
    LocalizerSpec(
        "perturbed(0.01)", "perturbed-truth", {"drift_xy_per_m": 0.01, "drift_yaw_per_m": 0.001}
    ),
    LocalizerSpec(
        "perturbed(0.10)", "perturbed-truth", {"drift_xy_per_m": 0.10, "drift_yaw_per_m": 0.01}
    ),
    # z_std_per_m 0.32, not the filters' 0.02: the demo's exploration is kinematic, its base
    # height the mean of the wheel contacts, which over uneven ground departs from the
    # odometry-along-attitude height model by centimetres within a metre (docs/experiments.md,
    # "Height made observable"); chosen on seeds 1-2 of lunar-demo-v2's exploration (validation),
    # as the value where the filters' z sd meets their z error (EKF 0.029 m sd, 0.030 m RMSE)
    LocalizerSpec("ekf-slam", "ekf-slam", {"z_std_per_m": 0.32}),
    LocalizerSpec("isam2", "isam2", {"z_std_per_m": 0.32}),
    LocalizerSpec("rssi-epfpg", "rssi-epfpg"),
)


def _demo_explore() -> dict[str, Any]:
    # locmap/sim/presets/explore-quick.toml (a keyframe per metre, the RSSI survey on: rssi-*
    # localizers train on it) with lanes 1.5 m apart, not 3 m: exploration coverage confounds
    # the localization effect. On lunar-demo-v2 with 3 m lanes 4 of the 424 test strips had 80 %
    # of their cells measured, and the ground-truth localizer's map lost 0.22 AUC against the
    # true map (0.70 against 0.93); with 1.5 m lanes 374 strips, and 0.06 (0.87). 3.5x the frames.
    return {
        "mode": "kinematic",
        "speed_m_s": 1.2,
        "lane_spacing_m": 1.5,
        "keyframe_distance_m": 1.0,
        "keyframe_angle_rad": 0.35,
        "sensors": {"landmarks": {"rate_hz": 5.0}},
        "survey": {"enabled": True, "lane_spacing_m": 4.0},
    }


def _demo_models() -> tuple[ModelSpec, ...]:
    # ~1700 training strips with ~26 % failures (lunar-demo-v2): 8 epochs, the time the demo
    # has beside the true map's 4 further folds (the best validation loss is kept; no early
    # stop within them). 10 before the folds; 8 epochs classify 0.2
    # points worse (90.0 % against 90.2 %, AUC 0.943 against 0.945): the same lead over
    # roughness, a fifth less training time (a 5-fold check on the true map, before the study
    # had folds).
    return (ModelSpec("compact", train={"epochs": 8, "patience": 8, "lr": 1e-3}),)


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
        Fields of :class:`locmap.sim.ExploreConfig`.
    map : dict
        Fields of :class:`mapping.build.MapConfig`.
    trials : TrialsConfig
    strip_method : {"bilinear", "clough-tocher"}
        How strips are resampled from a map. Bilinear by default: the maps are already
        on a 5 cm grid (the strips' own), where both agree to a fraction of the cell's
        height noise, and Clough-Tocher costs ~0.13 s per strip.
    models : tuple of ModelSpec
    baselines : tuple of str
        Names of ``traversability.learn.baselines.BASELINES`` (each fitted ordinary and optimal).
    split : {"stratified", "region"}
        The trial split shared by every map.
    test_fraction, split_seed, region_block_m
        Its parameters.
    workers : int
        Processes for the chains and the trials (2: the 2-core machine the demo is sized
        for).
    scheduler : str or None
        Dask scheduler address (``tcp://host:8786``) or "local-cluster" (a LocalCluster).
    n_boot : int
        Bootstrap replicates of the intervals (:mod:`locmap.study.intervals`): test strips
        and seeds resampled, the same draws for every map of a world.
    coverage_threshold : float
        Strips whose measured (not hole-filled) fraction is at least this are also scored
        apart (the ``*_covered`` scores), to control for exploration coverage.
    crossval_folds : int
        0: off. k >= 2: the true map is also scored k-fold, every strip out of fold
        (:mod:`locmap.study.crossval`; fold 0 is the shared test part), into
        ``crossval.csv`` and ``crossval_gaps.csv``. Only with ``true_map`` and the
        stratified split (else off); a world whose training part has fewer strips of a
        class than ``k - 1`` is not cross-validated, and ``summary.md`` says so.
    """

    name: str = "study-demo"
    worlds: tuple[str, ...] = ("lunar-demo-v3",)
    seeds: tuple[int, ...] = (0,)
    localizers: tuple[LocalizerSpec, ...] = DEMO_LOCALIZERS
    true_map: bool = True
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
    n_boot: int = 1000
    coverage_threshold: float = 0.8
    crossval_folds: int = 5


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
    "ate_3d_rmse_m",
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
    from locmap.localization import (
        available_localizers,
        localizer_algorithm_version,
        localizer_info,
    )

    if not isinstance(config, StudyConfig):
        raise ConfigError(f"expected a StudyConfig, got {type(config).__name__}")
    if not config.name or "/" in config.name or config.name.startswith("."):
        raise ConfigError(f"name: {config.name!r} is not a folder name")
    if not config.worlds:
        raise ConfigError("worlds: a study needs at least one world")
    if not config.seeds:
        raise ConfigError("seeds: a study needs at least one seed")
    _check_numbers(config)
    if not config.localizers and not config.true_map:
        raise ConfigError("localizers: none given and true_map is false: nothing to score")
    from locmap.parallel import check_scheduler

    check_scheduler(config.scheduler)  # a bad address fails now, not after the trials
    from locmap.sim.registry import world_spec

    for i, w in enumerate(config.worlds):
        try:
            wspec = world_spec(w)
        except UnknownNameError as exc:
            raise UnknownNameError(f"worlds[{i}]: {exc}") from None
        if config.trials.shipped == "always":
            from traversability.data.shipped import shipped_trials_path

            shipped_trials_path(wspec.id)  # a world without a shipped set fails now
    if config.trials.file:
        import os

        if config.trials.shipped == "always":
            raise ConfigError("trials.file: give a file or trials.shipped = 'always', not both")
        if len(config.worlds) != 1:
            raise ConfigError("trials.file: one TrialSet is one world's; the study has "
                              f"{len(config.worlds)} worlds")  # fmt: skip
        if not os.path.isfile(config.trials.file):
            raise ConfigError(f"trials.file: {config.trials.file}: no such file")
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
        _check_localizer_params(i, spec)
        try:  # it joins the localize stage's cache key: a bad one must fail here, not there
            localizer_algorithm_version(spec.name)
        except ConfigError as exc:
            raise ConfigError(f"localizers[{i}].name: {exc}") from None
    from locmap.sim.explore_config import ExploreConfig
    from mapping.build import MapConfig
    from traversability.data.trials import TrialParams
    from traversability.learn.baselines import BASELINES
    from traversability.learn.models import available_models
    from traversability.learn.train import TrainConfig

    explore = from_dict(ExploreConfig, config.explore, source="explore")
    map_cfg = from_dict(MapConfig, config.map, source="map")
    trial_params = from_dict(TrialParams, config.trials.params, source="trials.params")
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


def _check_int(name: str, value, low: int, none_ok: bool = False) -> None:
    if value is None and none_ok:
        return
    if isinstance(value, bool) or not isinstance(value, int) or value < low:
        extra = " or None" if none_ok else ""
        raise ConfigError(f"{name}: expected an integer >= {low}{extra}, got {value!r}")


def _check_numbers(config: StudyConfig) -> None:
    """Every seed and number of the study, with its field's name and its range."""
    import math

    from locmap.outputs import check_seed

    if config.name == "cache":
        raise ConfigError(
            "name: 'cache' is the stage cache's folder in the results folder; choose another name"
        )
    seen: set[int] = set()
    for i, s in enumerate(config.seeds):
        s = check_seed(s, name=f"seeds[{i}]")
        if s in seen:
            raise ConfigError(f"seeds: {s} is repeated (each seed is one exploration log)")
        seen.add(s)
    check_seed(config.split_seed, name="split_seed")
    _check_int("workers", config.workers, 1)
    _check_int("n_boot", config.n_boot, 100)
    _check_int("trials.max_trials", config.trials.max_trials, 1, none_ok=True)
    _check_int("trials.shard_size", config.trials.shard_size, 1)
    _check_int("trials.verify", config.trials.verify, 0)
    if config.trials.shipped not in ("auto", "always", "never"):
        raise ConfigError(
            f"trials.shipped: expected 'auto', 'always' or 'never', got {config.trials.shipped!r}"
        )
    if not isinstance(config.true_map, bool):
        raise ConfigError(f"true_map: expected True or False, got {config.true_map!r}")
    if not isinstance(config.trials.keep_settle_failed, bool):
        raise ConfigError(
            "trials.keep_settle_failed: expected True or False, "
            f"got {config.trials.keep_settle_failed!r}"
        )
    ct = config.coverage_threshold
    if not (isinstance(ct, int | float) and not isinstance(ct, bool) and 0.0 <= ct <= 1.0):
        raise ConfigError(f"coverage_threshold: expected a number in [0, 1], got {ct!r}")
    for name, low, high in (("test_fraction", 0.0, 1.0), ("region_block_m", 0.0, None)):
        v = getattr(config, name)
        ok = isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)
        if not ok or not low < v or (high is not None and not v < high):
            what = "a number in (0, 1)" if high is not None else "a finite number > 0"
            raise ConfigError(f"{name}: expected {what}, got {v!r}")
    if config.strip_method not in ("bilinear", "clough-tocher"):
        raise ConfigError(
            f"strip_method: expected 'bilinear' or 'clough-tocher', got {config.strip_method!r}"
        )
    if config.split not in ("stratified", "region"):
        raise ConfigError(f"split: expected 'stratified' or 'region', got {config.split!r}")
    k = config.crossval_folds
    if isinstance(k, bool) or not isinstance(k, int) or k == 1 or not 0 <= k <= 20:
        raise ConfigError(f"crossval_folds: expected 0 (off) or an integer in [2, 20], got {k!r}")


def _check_localizer_params(i: int, spec: LocalizerSpec) -> None:
    """The values of a localizer's parameters, where its factory can check them up front.

    :func:`locmap.localization.check_localizer_params`, so that a bad value fails now and
    not after the trials and the exploration.
    """
    from locmap.localization import check_localizer_params

    try:
        check_localizer_params(spec.name, spec.params)
    except ConfigError as exc:
        raise ConfigError(f"localizers[{i}].params: {exc}") from None
