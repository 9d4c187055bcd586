"""The cached stages of a study.

Trials, truth, exploration, localization, map, strips, models and baselines: each a
:class:`~locmap.study.cache.StageCache` folder keyed by its inputs.
"""

from __future__ import annotations

import json
import math
import time
from pathlib import Path

import numpy as np

from locmap.errors import ConfigError
from locmap.study.cache import StageCache
from locmap.study.config import LocalizerSpec, StudyConfig, _Resolved


def _jsonable(obj):
    from traversability.learn.report import jsonable

    return jsonable(obj)


def _cfg_dict(obj) -> dict:
    from locmap.config import to_dict

    return to_dict(obj)


#: MapConfig options added after maps were cached, with the value that leaves the map as it
#: was: at that value they stay out of the map stage's key, so the cached maps stay valid
_MAP_KEY_UNCHANGED_AT = {"terrain_anchor_m": math.inf}


def _map_key(map_cfg) -> dict:
    """The map stage's key: the MapConfig, less the new options at their "as before" value."""
    out = _cfg_dict(map_cfg)
    for name, value in _MAP_KEY_UNCHANGED_AT.items():
        if out.get(name) == value:
            del out[name]
    return out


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

    if cfg.trials.file or _use_shipped(world, cfg.trials.shipped):
        return _stage_shipped_trials(cache, world, res, inputs)

    def compute(folder: Path):
        import shutil

        from traversability.data.collection import collect_world
        from traversability.data.trialset_io import write_trialset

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


def _use_shipped(world: str, shipped: str) -> bool:
    from locmap.sim.registry import world_spec
    from traversability.data.shipped import SHIPPED_DIR

    if shipped == "never":
        return False
    return shipped == "always" or (SHIPPED_DIR / f"{world_spec(world).id}.trials.h5").is_file()


def _stage_shipped_trials(cache: StageCache, world: str, res: _Resolved, inputs: dict) -> Path:
    """The world's shipped (or given) trials, after re-simulating a sample of them."""
    import hashlib

    from locmap.sim.registry import world_spec
    from traversability.data.shipped import shipped_trials_path

    cfg = res.config
    path = Path(cfg.trials.file) if cfg.trials.file else shipped_trials_path(world_spec(world).id)
    digest = hashlib.sha256(path.read_bytes()).hexdigest()[:20]
    inputs = {**inputs, "shipped": digest, "verify": cfg.trials.verify}

    def compute(folder: Path):
        from traversability.data.shipped import verify_trials
        from traversability.data.trialset_io import read_trialset, write_trialset

        ts = read_trialset(path)
        if ts.world_id != world_spec(world).id:
            raise ConfigError(f"{path}: trials of world {ts.world_id!r}, not {world!r}")
        recorded = (ts.config or {}).get("trial")
        want = json.loads(json.dumps(res.trial_params.to_dict()))  # tuples as the file's lists
        if recorded is not None and json.loads(json.dumps(recorded)) != want:
            raise ConfigError(
                f"{path}: collected with other trial parameters than trials.params; "
                "collect the trials instead (trials.shipped = 'never')"
            )
        if cfg.trials.max_trials is not None:
            ts = ts.subset(np.arange(min(cfg.trials.max_trials, len(ts))))
        t0 = time.perf_counter()
        check = verify_trials(ts, world, n=cfg.trials.verify, params=res.trial_params, source=path)
        write_trialset(folder / "trials.h5", ts)
        return {
            "n_trials": len(ts),
            "success_rate": float(np.mean(ts.success)) if len(ts) else math.nan,
            "shipped": str(path.name),
            "verified": check["checked"],
            "verify_max_time_diff_s": check["max_time_diff_s"],
            "verify_seconds": time.perf_counter() - t0,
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
        from locmap.sim.exploration import explore

        result = explore(world, seed, res.explore, progress=progress)
        write_sensorlog(folder / "log.h5", result.log)
        np.save(folder / "route.npy", np.asarray(result.route, np.float64), allow_pickle=False)
        return _jsonable(result.stats)

    return cache.run("explore", inputs, compute)


#: The localize stage's per-step height variances ``(N,)`` (m^2), for a localizer that
#: estimates z; absent for the others.
Z_VARIANCES_FILE = "z_variances.npy"


def _stage_localize(cache: StageCache, explore_dir: Path, spec: LocalizerSpec, seed: int) -> Path:
    inputs = {"explore": explore_dir.name, "name": spec.name, "params": spec.params, "seed": seed}
    # outputs 2: also z_variances.npy (a localizer that estimates z); folders of the earlier
    # layout lack it, so they are not reused
    inputs["outputs"] = 2
    # a localizer whose outputs changed for the same parameters says so (README, plug-ins);
    # version 1 adds nothing, so that the keys of the others stay those cached
    from locmap.localization import localizer_algorithm_version

    version = localizer_algorithm_version(spec.name)
    if version != 1:
        inputs["algorithm_version"] = version

    def compute(folder: Path):
        from locmap.localization import make_localizer, run_localizer_full
        from locmap.metrics import ate, rpe
        from locmap.sensorlog import read_sensorlog
        from locmap.trajectory import write_tum

        log = read_sensorlog(explore_dir / "log.h5", frames=False)
        loc = make_localizer(spec.name, log=log, **spec.params)
        t0 = time.perf_counter()
        traj, covs, z_var = run_localizer_full(log, loc, seed=seed, progress=False)
        seconds = time.perf_counter() - t0
        write_tum(
            folder / "trajectory.tum",
            traj,
            header=f"{spec.name} {json.dumps(spec.params, sort_keys=True)} seed={seed}",
        )
        np.save(folder / "covariances.npy", np.asarray(covs, np.float64), allow_pickle=False)
        if z_var is not None:  # the map's variance layer takes them as the poses' z variance
            np.save(folder / Z_VARIANCES_FILE, np.asarray(z_var, np.float64), allow_pickle=False)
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
                # a particle filter's spread is not its error (FastSLAM's path degeneracy):
                # the map's variance layer must not be weighted by it
                "covariance_is_uncertainty": bool(getattr(loc, "covariance_is_uncertainty", True)),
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
        "map": _map_key(res.map),
    }

    def compute(folder: Path):
        from locmap.heightmap import HeightMap
        from locmap.metrics import ate
        from locmap.sensorlog import read_sensorlog
        from locmap.trajectory import read_tum
        from mapping.build import build_map
        from mapping.metrics import map_error

        log = read_sensorlog(explore_dir / "log.h5")
        traj = read_tum(loc_dir / "trajectory.tum")
        covs = np.load(loc_dir / "covariances.npy", allow_pickle=False)
        z_file = loc_dir / Z_VARIANCES_FILE
        z_var = np.load(z_file, allow_pickle=False) if z_file.is_file() else None
        if not cache.record(loc_dir)["result"].get("covariance_is_uncertainty", True):
            covs = z_var = None  # the variance layer then carries the measurement noise only
        t0 = time.perf_counter()
        built = build_map(
            log, traj, res.map, covariances=covs, height_variances=z_var, progress=False
        )
        seconds = time.perf_counter() - t0
        built.height_map.save(folder / "map.npz")
        # the height of the poses the frames were placed with (planar localizers: lifted and
        # registered to the map so far, mapping's terrain_height), against the truth
        z_true = np.interp(built.trajectory.t, log.t, log.truth_xyz[:, 2])
        z_rmse = float(np.sqrt(np.mean((built.trajectory.xyz[:, 2] - z_true) ** 2)))
        # the 3-D ATE of the same poses (planar ATE + height): what the map is built with
        ate_3d = ate(built.trajectory, log.truth_trajectory(), planar=False).translation.rmse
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
                "ate_3d_rmse_m": ate_3d,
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
        "keep_settle_failed": res.config.trials.keep_settle_failed,
        # the map's variance as a second channel, when a model of the study reads it
        "variance": uses_variance(res),
        "outputs": {"coverage": 1},
    }

    def compute(folder: Path):
        from locmap.heightmap import HeightMap
        from traversability.data.collection import strip_measured_fraction, strips_from_trials
        from traversability.data.dataset_io import write_strip_dataset
        from traversability.data.geometry import count_unknown
        from traversability.data.trialset_io import read_trialset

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
            keep_settle_failed=res.config.trials.keep_settle_failed,
            variance=uses_variance(res),
        )
        seconds = time.perf_counter() - t0
        write_strip_dataset(folder / "strips.h5", ds)
        measured = strip_measured_fraction(hm, ds.start_pose)
        unknown = count_unknown(ds.strips) if len(ds) else np.zeros(0, np.int64)
        with open(folder / COVERAGE_FILE, "wb") as fh:
            np.savez(
                fh,
                trial_id=np.asarray(ds.trial_id, np.int64),
                measured_fraction=measured,
                unknown_cells=np.asarray(unknown, np.int64),
            )
        out = {
            "n": len(ds),
            "seconds": seconds,
            "unknown_fraction": float(np.mean(unknown) / (170 * 80)) if len(ds) else math.nan,
            "measured_fraction": float(np.mean(measured)) if len(ds) else math.nan,
        }
        if truth_strips_dir is not None:
            from traversability.data.dataset_io import read_strip_dataset

            out.update(strip_errors(ds.strips, read_strip_dataset(truth_strips_dir / "strips.h5")))
        return out

    return cache.run("strips", inputs, compute)


#: Per strip: ``trial_id``, ``measured_fraction`` (the fraction of its cells the map
#: measured, not hole-filled) and ``unknown_cells`` (its NaN cells; absent from the stages
#: cached before it was added, which the readers then count from the strips).
COVERAGE_FILE = "coverage.npz"


def uses_variance(res: _Resolved) -> bool:
    """Whether a model of the study reads the map's variance channel."""
    return any(getattr(cfg, "use_variance", False) for cfg in res.train.values())


def strip_errors(strips: np.ndarray, truth, *, min_known: float = 0.5) -> dict:
    """How the strips of a map differ from the same strips of the true map.

    A model sees a strip relative to its start height
    (:func:`traversability.data.normalize.normalize_strips`), so a height offset common to the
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
    from traversability.data.dataset import region_split, stratified_split

    if cfg.split == "region":
        return region_split(ds, cfg.test_fraction, block_m=cfg.region_block_m, seed=cfg.split_seed)
    return stratified_split(ds, cfg.test_fraction, seed=cfg.split_seed)


def _stage_model(
    cache: StageCache, strips_dir: Path, train_cfg, seed: int, res: _Resolved, label: str
) -> Path:
    from locmap.config import replace

    cfg = replace(train_cfg, seed=seed)
    inputs = {
        "strips": strips_dir.name,
        # the training and the backbone's resolved parameters: a changed default is a
        # different model
        **model_inputs(train_cfg, seed),
        "split": _split_inputs(res.config),
        # test strips are scored averaged with their mirror images (traversability.train.
        # predict); part of the key, so that rows cached before that change are not reused
        "scoring": {"mirror_average": True},
        # predictions.npz holds the per-test-strip outputs (for the study's intervals)
        "outputs": {"predictions": 1},
    }

    def compute(folder: Path):
        from traversability.data.dataset_io import read_strip_dataset

        ds = read_strip_dataset(strips_dir / "strips.h5")
        train_idx, test_idx = _split(ds, res.config)
        row, kept = train_and_predict(ds, cfg, folder, train_idx, test_idx, label)
        save_predictions(folder / PREDICTIONS_FILE, ds.subset(test_idx), kept)
        return row

    return cache.run("model", inputs, compute)


def model_inputs(train_cfg, seed: int) -> dict:
    """The parts of a model stage's cache key that say which net is trained how."""
    from locmap.config import replace
    from traversability.learn.models import model_build_kwargs
    from traversability.learn.train import without_unchanged_options

    cfg = replace(train_cfg, seed=seed)
    return {
        "train": without_unchanged_options(_cfg_dict(cfg)),
        "architecture": _jsonable(model_build_kwargs(cfg.model, **cfg.model_kwargs)),
    }


def train_and_predict(ds, cfg, folder: Path, train_idx, test_idx, label: str):
    """Train one net on ``train_idx`` and score it on ``test_idx`` (mirror-averaged).

    Returns the metrics row (JSON-ready, with ``model`` and ``training``) and the outputs to
    keep, ``{"<label>|trained|<task>": {"score", "pred"} or {"time_s"}}``.
    """
    from traversability.learn.scoring import evaluate, predict
    from traversability.learn.train import train_model

    result = train_model(ds, cfg, folder, train_idx=train_idx, progress=False)
    out = predict(result.model, ds, test_idx, mirror_average=True)
    row = evaluate(result.model, ds, test_idx, mirror_average=True, outputs=out)
    key = "score" if cfg.task == "classification" else "time_s"
    kept = {key: out}
    if cfg.task == "classification":
        kept["pred"] = (out > 0.5).astype(np.float64)  # evaluate's hard decision
    row["model"] = label
    row["training"] = result.summary()
    return _jsonable(row), {_pred_key(label, "trained", cfg.task): kept}


def baselines_predict(
    ds, train_idx, test_idx, res: _Resolved, seed: int, tasks=("classification", "regression")
):
    """Every baseline of the study fitted on ``train_idx``, scored on ``test_idx`` (``tasks``).

    Returns the rows (JSON-ready) and the outputs to keep, by ``<method>|<fit>|<task>``.
    """
    from traversability.learn.baselines import run_baselines

    rows = run_baselines(
        ds.subset(train_idx),
        ds.subset(test_idx),
        methods=tuple(res.config.baselines),
        tasks=tuple(tasks),
        random_state=seed,
        progress=False,
        keep_predictions=True,
    )
    kept = {_pred_key(r["model"], r["fit"], r["task"]): r.pop("predictions") for r in rows}
    return _jsonable(rows), kept


def _stage_baselines(cache: StageCache, strips_dir: Path, seed: int, res: _Resolved) -> Path:
    inputs = {
        "strips": strips_dir.name,
        "methods": list(res.config.baselines),
        "split": _split_inputs(res.config),
        "seed": seed,
        "outputs": {"predictions": 1},
    }

    def compute(folder: Path):
        from traversability.data.dataset_io import read_strip_dataset

        ds = read_strip_dataset(strips_dir / "strips.h5")
        train_idx, test_idx = _split(ds, res.config)
        rows, kept = baselines_predict(ds, train_idx, test_idx, res, seed)
        save_predictions(folder / PREDICTIONS_FILE, ds.subset(test_idx), kept)
        return rows

    return cache.run("baselines", inputs, compute)


# ------------------------------------------------------------------------- the predictions

#: The per-test-strip outputs of a model or baseline stage.
PREDICTIONS_FILE = "predictions.npz"


def _pred_key(method: str, fit: str, task: str) -> str:
    return f"{method}|{fit}|{task}"


def save_predictions(path: Path, test, kept: dict[str, dict]) -> None:
    """Write the per-test-strip outputs of a stage beside the test part's labels.

    Arrays: ``trial_id``, ``success`` and ``time_s`` of the test strips, and
    ``<method>|<fit>|<task>|<output>`` for every output of ``kept``.
    """
    arrays = {
        "trial_id": np.asarray(test.trial_id, np.int64),
        "success": np.asarray(test.success, bool),
        "time_s": np.asarray(test.time_s, np.float64),
    }
    for key, outputs in kept.items():
        for name, values in outputs.items():
            v = np.asarray(values, np.float64)
            if v.shape != arrays["trial_id"].shape:
                raise ConfigError(f"{path}: {key}|{name} has {v.shape} values for "
                                  f"{arrays['trial_id'].shape} test strips")  # fmt: skip
            arrays[f"{key}|{name}"] = v
    with open(path, "wb") as fh:
        np.savez(fh, **arrays)


_LABELS = ("trial_id", "success", "time_s")


def load_predictions(path: Path) -> tuple[dict, dict[tuple[str, str, str], dict]]:
    """The inverse of :func:`save_predictions` (no pickles).

    Returns the labels and the outputs by ``(method, fit, task)``.
    """
    out: dict[tuple[str, str, str], dict] = {}
    with np.load(path, allow_pickle=False) as z:
        labels = {k: z[k] for k in _LABELS}
        for name in z.files:
            if name in _LABELS:
                continue
            method, fit, task, output = name.rsplit("|", 3)
            out.setdefault((method, fit, task), {})[output] = z[name]
    return labels, out


# ------------------------------------------------------------------------------ the chains
