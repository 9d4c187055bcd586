"""Running a study: worlds x localizers x seeds -> maps -> traversability, every stage cached.

For each world the trials (labels) are collected once on the true terrain; for each world
and seed one exploration log is simulated and shared by the localizers. Then, for every
(world, seed, localizer)::

    log --localize--> trajectory --map--> HeightMap --cut at the trial starts--> StripDataset
        --train / fit on the same trial split--> models and baselines --> metrics

and the row of metrics: ATE / RPE, map RMSE / bias / coverage against the world's truth,
accuracy / balanced accuracy / AUC and the traversal-time RMSE of every model and baseline.
With ``true_map = true`` the world's own truth map is scored as well (the thesis setting).

Every stage is a folder of :class:`~locmap.study.cache.StageCache` keyed by the hash of its inputs
(its resolved configuration and the keys of the stages it reads), so a re-run recomputes
only what changed and a crashed study resumes; each folder's ``_stage.json`` carries the
inputs that made it. The (world, seed, localizer) chains run through
:func:`locmap.parallel.map_tasks`: serial, local processes, or a Dask cluster (the cache
folder must then be on a file system the workers share).

This module and :mod:`locmap.cli` are the only places that know every domain package
(DESIGN.md); the domain imports happen inside the functions, so importing it stays cheap.
"""

from __future__ import annotations

import dataclasses
import json
import os
import time
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from locmap.study.cache import StageCache
from locmap.study.crossval import FoldTask, crossval_markdown, plan_folds, run_fold, score_crossval
from locmap.study.crossval import headline as crossval_headline
from locmap.study.intervals import study_intervals

__all__ = ["StudyResult", "check_results_dir", "run_study"]

from locmap.study.config import (
    TABLE_COLUMNS,
    TRUE_MAP,
    LocalizerSpec,
    StudyConfig,
    _Resolved,
    resolve_study,
)
from locmap.study.stages import (
    COVERAGE_FILE,
    PREDICTIONS_FILE,
    _progress_on,
    _stage_baselines,
    _stage_explore,
    _stage_localize,
    _stage_map,
    _stage_model,
    _stage_strips,
    _stage_trials,
    _stage_truth,
)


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
    intervals : dict
        :func:`locmap.study.intervals.study_intervals`: scores with 95 % intervals, the
        CNN's gap to the best baseline, the localization budgets; ``headlines`` one line
        per world.
    stage_seconds : dict of str to float
        Compute time per stage summed over the workers (0 for a stage found in the cache),
        and ``intervals``: where the study's time went.
    """

    rows: list
    out_dir: Path
    files: dict
    summary: str
    cache_hits: dict
    cache_misses: dict
    seconds: float
    intervals: dict = field(default_factory=dict)
    stage_seconds: dict = field(default_factory=dict)

    @property
    def headlines(self) -> list[str]:
        """One line per world: the CNN on the reference map and on the worst map."""
        return [w["headline"] for w in self.intervals.get("worlds", {}).values()]


# ----------------------------------------------------------------------------- the stages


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


@dataclass(frozen=True)
class _ExploreTask:
    """The exploration log of one (world, seed), run on a worker."""

    world: str
    seed: int
    cache_root: str
    resolved: _Resolved
    progress: bool


def _run_task(task: _Chain | _ExploreTask | FoldTask) -> dict:
    """One task of :func:`run_study`'s rounds: an exploration, a chain or a fold."""
    if isinstance(task, _Chain):
        return _run_chain(task)
    if isinstance(task, FoldTask):
        return run_fold(task)
    cache = StageCache(task.cache_root)
    explore_dir = _stage_explore(cache, task.world, task.seed, task.resolved, task.progress)
    return {
        "explore_dir": str(explore_dir),
        "hits": dict(cache.hits),
        "misses": dict(cache.misses),
        "seconds": dict(cache.seconds),
    }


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
            map_bias_m=0.0, map_p95_m=0.0, coverage=1.0, z_rmse_m=0.0, ate_3d_rmse_m=0.0,
            strip_rmse_m=0.0,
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
        for k in ("map_rmse_m", "map_bias_m", "map_p95_m", "coverage", "z_rmse_m", "ate_3d_rmse_m"):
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
    predictions: list[str] = []
    for (model_label, _task), train_cfg in res.train.items():
        model_dir = _stage_model(cache, strips_dir, train_cfg, chain.seed, res, model_label)
        row = cache.record(model_dir)["result"]
        method_rows.append(row)
        predictions.append(str(model_dir / PREDICTIONS_FILE))
        timings[f"train_{model_label}_{_task}_s"] = row["training"]["train_seconds"]
    if res.config.baselines:
        bl_dir = _stage_baselines(cache, strips_dir, chain.seed, res)
        method_rows.extend(cache.record(bl_dir)["result"])
        predictions.append(str(bl_dir / PREDICTIONS_FILE))
    rows = [{**base, **r} for r in _merge_tasks(method_rows)]
    return {
        "rows": rows,
        "timings": {**base, **timings},
        "map": str(map_dir / map_file),
        "strips": str(strips_dir / "strips.h5"),
        "coverage": str(strips_dir / COVERAGE_FILE),
        "predictions": predictions,
        "key": {
            "world": chain.world,
            "seed": chain.seed,
            "localizer": label,
            "family": base["family"],
        },
        "trajectory": trajectory,
        "hits": dict(cache.hits),
        "misses": dict(cache.misses),
        "seconds": dict(cache.seconds),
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


# ------------------------------------------------------------------------- the results folder

#: The stage cache's folder inside a results folder (unless ``cache_dir`` says otherwise).
CACHE_FOLDER = "cache"


def _loose_files(folder: Path) -> list[str]:
    """Names of the entries of ``folder`` that are not folders (hidden names left out)."""
    return sorted(p.name for p in folder.iterdir() if not p.name.startswith(".") and not p.is_dir())


def _listed(names: list[str]) -> str:
    return ", ".join(names[:3]) + (f" and {len(names) - 3} more" if len(names) > 3 else "")


def check_results_dir(
    results_dir: str | os.PathLike,
    name: str,
    *,
    cache_dir: str | os.PathLike | None = None,
    force: bool = False,
    inputs=(),
) -> Path:
    """Check before any work that a study can write its folder and its cache.

    A results folder is a container: the study writes only its own folder
    ``<results>/<name>/`` and the stage cache (``<results>/cache/`` unless ``cache_dir``)
    in it, and leaves everything else there alone (other studies, benchmark folders, the
    user's configs). A study continues in place in its own folder and cache (that is how
    it resumes). Refused, in one line naming the path: a study folder or cache that is a
    file, lies under a file, is not writable, holds an input or lies inside one; and,
    without ``force``, a study folder that holds files but no ``config.resolved.toml``
    (not a study's results) or a cache folder that holds files (a stage cache holds one
    folder per stage).

    Parameters
    ----------
    results_dir : path
    name : str
        The study's name (its folder ``results_dir/name``).
    cache_dir : path, optional
        The stage cache (default ``results_dir/cache``).
    force : bool
        Write into such folders anyway (the study replaces only its own files).
    inputs : mapping or iterable of paths
        The study's input files (its config, world files).

    Returns
    -------
    Path
        ``results_dir / name``, where the study's files go.

    Raises
    ------
    OutputPathError
    """
    from locmap.config import RESOLVED_CONFIG_NAME
    from locmap.errors import OutputPathError
    from locmap.outputs import check_output_dir

    def check(path: Path, option: str) -> Path:
        return check_output_dir(path, option=option, inputs=inputs, resume=True, resume_flag=None)

    results = Path(results_dir)
    out = check(results / name, "--results")
    if cache_dir is not None:
        cache, cache_option = check(Path(cache_dir), "--cache"), "--cache"
    else:
        cache, cache_option = check(results / CACHE_FOLDER, "--results"), "--results"
    if not force and out.is_dir() and any(out.iterdir()):
        if not (out / RESOLVED_CONFIG_NAME).is_file():
            raise OutputPathError(
                f"holds files but no {RESOLVED_CONFIG_NAME}, so it is not this study's "
                "results; choose another --results folder or study name, or pass --force "
                "to write the study's files into it",
                path=out,
                option="--results",
            )
    loose = [] if force or not cache.is_dir() else _loose_files(cache)
    if loose:
        raise OutputPathError(
            f"holds files ({_listed(loose)}), so it is not a stage cache (one folder per "
            "stage); choose another folder, or pass --force",
            path=cache,
            option=cache_option,
        )
    return out


# ------------------------------------------------------------------------------- the study


def run_study(
    config: StudyConfig | None = None,
    results_dir: str | os.PathLike = "results",
    *,
    cache_dir: str | os.PathLike | None = None,
    progress: bool | None = None,
    force: bool = False,
) -> StudyResult:
    """Run a study (or resume it), write its table, summary and plots.

    The folders are checked (:func:`check_results_dir`) and the configuration resolved
    before any work. The study's files (``config.resolved.toml``, ``table.csv``,
    ``timings.csv``, ``summary.md`` and the plots) replace the earlier ones together, only
    when all of them were made: a failure leaves the earlier results as they were.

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
    force : bool
        See :func:`check_results_dir`.

    Returns
    -------
    StudyResult
    """
    from locmap.parallel import map_tasks

    t_start = time.perf_counter()
    config = config or StudyConfig()
    res = resolve_study(config)  # every name and parameter is checked before any work
    out = check_results_dir(results_dir, config.name, cache_dir=cache_dir, force=force)
    show = _progress_on(progress)
    cache = StageCache(cache_dir if cache_dir is not None else Path(results_dir) / CACHE_FOLDER)
    cache.clean_partial()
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
            specs: list[LocalizerSpec | None] = [None] if config.true_map else []
            specs += list(config.localizers)
            for spec in specs:
                chains.append(
                    _Chain(
                        world=world,
                        seed=seed,
                        spec=spec,
                        explore_dir=None,  # filled in once the exploration ran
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
    stage_s: Counter = Counter(cache.seconds)
    # Two rounds through the workers. First every (world, seed) exploration, beside the
    # true-map chains (they need none): the explorations then run side by side instead of
    # one after the other in this process, with the workers left idle (on lunar-v2 with 3
    # seeds: 3 x 385 s on one core of two). Then the localizer chains, which read them.
    explores = [
        _ExploreTask(world, seed, str(cache.root), res, show and serial)
        for world in config.worlds
        for seed in config.seeds
        if config.localizers
    ]
    first = [i for i, c in enumerate(chains) if c.spec is None]
    second = [i for i, c in enumerate(chains) if c.spec is not None]
    # the true maps' further folds need only the truth strips; they go last in the second
    # round, short tasks that fill the workers while its last chains finish (in the first
    # round they left the chains' tail to one worker: on the demo 7 chains for 2 workers)
    folds, cv_notes = plan_folds(
        config, res, {w: i["truth_strips"] for w, i in worlds_info.items()}, str(cache.root),
        threads,
    )  # fmt: skip
    if explores:
        _say(show, f"[{config.name}] exploration ({len(explores)} logs) and the true maps")
    done = map_tasks(
        _run_task,
        explores + [chains[i] for i in first],
        workers=config.workers,
        scheduler=config.scheduler,
        progress=show,
        desc=f"{config.name}: explore, true map",
    )
    explore_dirs = {}
    for task, o in zip(explores, done):
        explore_dirs[(task.world, task.seed)] = o["explore_dir"]
        worlds_info[task.world]["explore"][task.seed] = Path(o["explore_dir"])
    outcomes: list = [None] * len(chains)
    for i, o in zip(first, done[len(explores) :]):
        outcomes[i] = o
    for i in second:
        chains[i] = dataclasses.replace(
            chains[i], explore_dir=explore_dirs[(chains[i].world, chains[i].seed)]
        )
    done2 = map_tasks(
        _run_task,
        [chains[i] for i in second] + folds,
        workers=config.workers,
        scheduler=config.scheduler,
        progress=show,
        desc=f"{config.name}: localize, map, train",
    )
    for i, o in zip(second, done2):
        outcomes[i] = o
    fold_done = done2[len(second) :]
    for o in done[: len(explores)] + fold_done + outcomes:
        hits.update(o["hits"])
        misses.update(o["misses"])
        stage_s.update(o["seconds"])
    rows, timings = [], []
    for o in outcomes:
        rows.extend(o["rows"])
        timings.append(o["timings"])
    rows = [{c: r.get(c) for c in TABLE_COLUMNS} for r in rows]
    _say(show, f"[{config.name}] intervals ({config.n_boot} bootstrap replicates)")
    t_iv = time.perf_counter()
    intervals = study_intervals(
        outcomes, n_boot=config.n_boot, coverage_threshold=config.coverage_threshold
    )
    cv = score_crossval(cache, outcomes, folds, fold_done, config)
    if cv is not None:
        for world, info in intervals["worlds"].items():
            info["headline"] += crossval_headline(cv, world) if world in cv["worlds"] else ""
    intervals["crossval"], intervals["crossval_notes"] = cv, cv_notes
    intervals["seconds"] = time.perf_counter() - t_iv
    stage_s["intervals"] += intervals["seconds"]
    files = _write_outputs(
        out, config, rows, timings, outcomes, worlds_info, hits, misses, t_start, intervals,
        stage_s,
    )  # fmt: skip
    seconds = time.perf_counter() - t_start
    summary = files.pop("summary_text")
    return StudyResult(
        rows=rows,
        out_dir=out,
        files=files,
        summary=summary,
        cache_hits=dict(hits),
        cache_misses=dict(misses),
        seconds=seconds,
        intervals=intervals,
        stage_seconds=dict(stage_s),
    )


def _write_outputs(
    out: Path, config, rows, timings, outcomes, worlds_info, hits, misses, t_start, intervals,
    stage_s,
):  # fmt: skip
    """Write the study's files all or nothing; returns their final paths (and the summary).

    Everything is made first in temporaries beside the targets (the plots in a scratch
    folder), and moved into place together only when all of them succeeded.
    """
    import shutil
    import tempfile

    from locmap._io import atomic_write_text
    from locmap.config import RESOLVED_CONFIG_NAME, save_resolved_config
    from locmap.outputs import StagedOutputs
    from locmap.study import report as study_report
    from locmap.study.interval_plots import write_interval_plots

    out.parent.mkdir(parents=True, exist_ok=True)
    scratch = Path(tempfile.mkdtemp(prefix=f".{config.name}.plots-", dir=out.parent))
    try:
        with StagedOutputs() as staged:
            files: dict[str, Any] = {}
            for key, name in (("config", RESOLVED_CONFIG_NAME), ("table", "table.csv")):
                files[key] = out / name
            save_resolved_config(config, staged.file(files["config"]))
            study_report.write_csv(staged.file(files["table"]), rows, TABLE_COLUMNS)
            files["timings"] = out / "timings.csv"
            study_report.write_csv(staged.file(files["timings"]), timings)
            for key, name in (("intervals", "rows"), ("gaps", "gaps"), ("budgets", "budgets"),
                              ("curves", "curves"), ("model_gaps", "model_gaps")):  # fmt: skip
                if key in ("model_gaps", "curves") and not intervals.get(name):
                    continue
                files[key] = out / f"{key}.csv"
                study_report.write_csv(staged.file(files[key]), intervals[name])
            cv = intervals.get("crossval")
            for key, name in (("crossval", "rows"), ("crossval_gaps", "gaps")):
                if cv is not None:
                    files[key] = out / f"{key}.csv"
                    study_report.write_csv(staged.file(files[key]), cv[name])
            files["headline"] = out / "headline.txt"
            atomic_write_text(
                staged.file(files["headline"]),
                "".join(w["headline"] + "\n" for w in intervals["worlds"].values()),
            )
            summary = study_report.summary_markdown(rows, config)
            summary += "\n\n" + study_report.intervals_markdown(intervals, config)
            cv_text = crossval_markdown(cv, intervals.get("crossval_notes", {}))
            summary += "\n\n" + cv_text if cv_text else ""
            plots = study_report.write_plots(scratch, rows, outcomes, worlds_info, config)
            plots.update(write_interval_plots(scratch, intervals))
            files["plots"] = {}
            for key, path in plots.items():
                final = out / Path(path).name
                os.replace(path, staged.file(final))
                files["plots"][key] = final
            seconds = time.perf_counter() - t_start
            cache_line = (
                f"cache: {sum(hits.values())} stages reused, {sum(misses.values())} computed "
                f"({json.dumps(dict(sorted(misses.items())))} computed); compute time by "
                "stage, summed over the workers: "
                + ", ".join(
                    f"{k} {v:.0f} s" for k, v in sorted(stage_s.items(), key=lambda kv: -kv[1])
                )
            )
            files["summary"] = out / "summary.md"
            atomic_write_text(
                staged.file(files["summary"]),
                f"# Study {config.name}\n\n{summary}\n\n{cache_line}; {seconds:.0f} s.\n\n"
                + "".join(f"![{k}]({Path(v).name})\n" for k, v in files["plots"].items()),
            )
    finally:
        shutil.rmtree(scratch, ignore_errors=True)
    files["summary_text"] = summary
    return files


def _say(show: bool, text: str) -> None:
    if show:
        from tqdm import tqdm

        tqdm.write(text)
