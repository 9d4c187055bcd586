"""K-fold cross-validation on a world's true map: every strip scored once, out of fold.

The study scores every map on one shared trial split, so its intervals are those of the
test part (424 strips in the demo). Where the question is whether the CNN beats the best
baseline on the true map at all, that part is too small: on lunar-demo-v2 the CNN leads
roughness by about 2 points of accuracy, inside a +-3.3-point interval. With
``crossval_folds = k`` the study also scores the true map k-fold:

* **Folds.** Fold 0 is the shared split's test part, so its nets and baselines are those of
  the true-map chain, reused; the training part is cut into ``k - 1`` stratified folds
  (``StratifiedKFold`` seeded with ``split_seed``). With a 20 % test part and ``k = 5`` all
  folds have the same size.
* **Fold stages.** For each further fold and seed, the study's classification nets (every
  model, the same training settings and seed) and every baseline's classifier are fitted on
  the other folds and score the fold's strips (:func:`_stage_fold`, one task on a worker
  each). The time regression stays on the shared split (:data:`CROSSVAL_TASKS`).
* **Out-of-fold scores.** The folds' outputs, put together, give each strip of the world
  one prediction of each method from a fit that did not see it
  (:func:`crossval_outcomes`). They are scored like a map of the study
  (:func:`locmap.study.intervals.study_intervals`: bootstrap over all strips and the seeds,
  the best baseline chosen by its point estimate, which favours it), into
  ``crossval.csv`` (scores) and ``crossval_gaps.csv`` (CNN minus best baseline).

The folds' fits are not independent (their training parts overlap), so the interval is that
of the strips and seeds, not of the training: as for the shared split with one seed.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from types import SimpleNamespace

import numpy as np

from locmap.errors import ConfigError
from locmap.study.cache import StageCache
from locmap.study.config import TRUE_MAP, _Resolved
from locmap.study.stages import (
    COVERAGE_FILE,
    PREDICTIONS_FILE,
    _split,
    _split_inputs,
    baselines_predict,
    load_predictions,
    model_inputs,
    save_predictions,
    train_and_predict,
)

#: What the folds fit and score: the classification, where the shared test part is too small
#: to separate the CNN from roughness; the time regression is left to the shared split (on the
#: demo its gap is outside the interval there), which halves the folds' cost.
CROSSVAL_TASKS: tuple[str, ...] = ("classification",)

__all__ = [
    "CROSSVAL_TASKS",
    "FoldTask",
    "applies",
    "crossval_markdown",
    "crossval_outcomes",
    "fold_indices",
    "headline",
    "plan_folds",
    "run_fold",
    "score_crossval",
]


def fold_indices(ds, res: _Resolved) -> list[np.ndarray]:
    """The ``crossval_folds`` folds of a strip dataset (sorted indices), fold 0 the test part.

    Raises ConfigError where the training part has fewer strips of a class than folds to
    cut it into.
    """
    from sklearn.model_selection import StratifiedKFold

    cfg = res.config
    k = cfg.crossval_folds
    labels = np.asarray(ds.success, bool)
    train_idx, test_idx = _split(labels, cfg)  # the stratified split needs the labels only
    y = labels[train_idx]
    fewest = int(min(y.sum(), (~y).sum()))
    if fewest < k - 1:
        raise ConfigError(
            f"crossval_folds: {k} folds need at least {k - 1} traversable and {k - 1} "
            f"non-traversable training strips; the true map's training part has {fewest} of "
            "its rarer class"
        )
    skf = StratifiedKFold(n_splits=k - 1, shuffle=True, random_state=cfg.split_seed)
    folds = [np.sort(np.asarray(test_idx, np.int64))]
    for _, part in skf.split(np.zeros((len(y), 1)), y):
        folds.append(np.sort(np.asarray(train_idx, np.int64)[part]))
    return folds


def _stage_fold(cache: StageCache, strips_dir: Path, seed: int, res: _Resolved, fold: int):
    """Fold ``fold`` (>= 1): every net and baseline fitted on the other folds, scoring it."""
    inputs = {
        "strips": strips_dir.name,
        "fold": fold,
        "folds": res.config.crossval_folds,
        "split": _split_inputs(res.config),
        "models": {
            f"{label}|{task}": model_inputs(cfg, seed)
            for (label, task), cfg in res.train.items()
            if task in CROSSVAL_TASKS
        },
        "baselines": list(res.config.baselines),
        "tasks": list(CROSSVAL_TASKS),
        "seed": seed,
        "scoring": {"mirror_average": True},
    }

    def compute(folder: Path):
        from locmap.config import replace
        from traversability.data.dataset_io import read_strip_dataset

        ds = read_strip_dataset(strips_dir / "strips.h5")
        folds = fold_indices(ds, res)
        test_idx = folds[fold]
        train_idx = np.sort(np.concatenate([f for j, f in enumerate(folds) if j != fold]))
        kept: dict[str, dict] = {}
        rows = []
        for (label, task), train_cfg in res.train.items():
            if task not in CROSSVAL_TASKS:
                continue
            net_dir = folder / f"{label}-{task}"
            net_dir.mkdir()
            row, out = train_and_predict(
                ds, replace(train_cfg, seed=seed), net_dir, train_idx, test_idx, label
            )
            rows.append(row)
            kept.update(out)
        if res.config.baselines:
            bl_rows, out = baselines_predict(ds, train_idx, test_idx, res, seed, CROSSVAL_TASKS)
            rows.extend(bl_rows)
            kept.update(out)
        save_predictions(folder / PREDICTIONS_FILE, ds.subset(test_idx), kept)
        return {"fold": fold, "n_test": len(test_idx), "rows": rows}

    return cache.run("fold", inputs, compute)


@dataclass(frozen=True)
class FoldTask:
    """One further fold of one (world, seed): a task of the study's second round."""

    world: str
    seed: int
    fold: int
    truth_strips_dir: str
    cache_root: str
    resolved: _Resolved
    torch_threads: int | None


def run_fold(task: FoldTask) -> dict:
    """Run :func:`_stage_fold` on a worker; returns its folder and the cache counters."""
    if task.torch_threads:
        import torch

        torch.set_num_threads(task.torch_threads)
    cache = StageCache(task.cache_root)
    fold_dir = _stage_fold(cache, Path(task.truth_strips_dir), task.seed, task.resolved, task.fold)
    return {
        "fold_dir": str(fold_dir),
        "hits": dict(cache.hits),
        "misses": dict(cache.misses),
        "seconds": dict(cache.seconds),
    }


def _merged(paths: list[Path]) -> dict[str, np.ndarray]:
    """The arrays of several prediction files of the same strips, side by side."""
    arrays: dict[str, np.ndarray] = {}
    for path in paths:
        labels, outs = load_predictions(path)
        if not arrays:
            arrays.update(labels)
        elif not np.array_equal(arrays["trial_id"], labels["trial_id"]):
            raise ConfigError(f"{path}: not the strips of {paths[0]}")
        for (method, fit, task), values in outs.items():
            for name, v in values.items():
                arrays[f"{method}|{fit}|{task}|{name}"] = v
    return arrays


def crossval_outcomes(
    cache: StageCache, true_map_outcomes: list[dict], fold_dirs: dict[tuple, list[str]]
) -> list[dict]:
    """Out-of-fold predictions per (world, seed), shaped as chain outcomes.

    ``true_map_outcomes``: the true-map chains' outcomes (fold 0); ``fold_dirs``: by
    ``(world, seed)`` the further folds' stage folders in fold order. Each result holds
    ``key``, ``timings``, ``predictions`` (one file over every strip of the world, sorted by
    trial) and ``coverage`` (every strip measured), for
    :func:`locmap.study.intervals.study_intervals`.
    """
    out = []
    for o in true_map_outcomes:
        world, seed = o["key"]["world"], o["key"]["seed"]
        sources = [str(p) for p in o["predictions"]] + [
            str(Path(d) / PREDICTIONS_FILE) for d in fold_dirs[(world, seed)]
        ]
        inputs = {"sources": [str(Path(p).parent.name) for p in sources]}

        def compute(folder: Path, o=o, sources=sources):
            n0 = len(o["predictions"])
            parts = [_merged([Path(p) for p in o["predictions"]])]
            parts += [_merged([Path(p)]) for p in sources[n0:]]
            names = set(parts[1]) if len(parts) > 1 else set(parts[0])
            if not names <= set(parts[0]):
                raise ConfigError(f"{sources[0]}: the true-map chain lacks methods of the folds")
            for p, part in zip(sources[n0:], parts[1:], strict=True):
                if set(part) != names:
                    raise ConfigError(f"{p}: its methods are not those of the other folds")
            # fold 0 (the true-map chain) also has the tasks the folds leave out
            parts[0] = {k: v for k, v in parts[0].items() if k in names}
            cat = {k: np.concatenate([part[k] for part in parts]) for k in parts[0]}
            order = np.argsort(cat["trial_id"], kind="stable")
            ids = cat["trial_id"][order]
            if np.any(np.diff(ids) == 0):
                raise ConfigError(f"{folder}: the folds overlap (a strip scored twice)")
            with open(folder / PREDICTIONS_FILE, "wb") as fh:
                np.savez(fh, **{k: v[order] for k, v in cat.items()})
            with open(folder / COVERAGE_FILE, "wb") as fh:
                np.savez(fh, trial_id=ids, measured_fraction=np.ones(len(ids)))
            return {"n": len(ids)}

        folder = cache.run("crossval", inputs, compute)
        out.append({
            "key": {"world": world, "seed": seed, "localizer": TRUE_MAP, "family": TRUE_MAP},
            "timings": o["timings"],
            "predictions": [str(folder / PREDICTIONS_FILE)],
            "coverage": str(folder / COVERAGE_FILE),
        })  # fmt: skip
    return out


def applies(config) -> bool:
    """Whether a study cross-validates its true maps (folds set, a true map, stratified)."""
    return bool(config.crossval_folds and config.true_map and config.split == "stratified")


def plan_folds(config, res: _Resolved, truth_strips: dict, cache_root: str, threads):
    """The fold tasks of a study, and a note per world where its strips are too few.

    ``truth_strips``: the true-map strips stage folder by world.
    """
    from traversability.data.dataset_io import read_strip_labels

    tasks: list[FoldTask] = []
    notes: dict[str, str] = {}
    if not applies(config) or not (res.train or config.baselines):
        return tasks, notes
    for world, strips_dir in truth_strips.items():
        try:
            labels = read_strip_labels(Path(strips_dir) / "strips.h5")
            fold_indices(SimpleNamespace(success=labels), res)  # the classes are all it reads
        except ConfigError as exc:
            notes[world] = f"not cross-validated: {exc}"
            continue
        for seed in config.seeds:
            for fold in range(1, config.crossval_folds):
                tasks.append(FoldTask(world, seed, fold, str(strips_dir), cache_root, res, threads))
    return tasks, notes


def score_crossval(cache: StageCache, outcomes: list[dict], tasks, done: list[dict], config):
    """The out-of-fold intervals and gaps of the true maps (None where nothing was folded).

    ``outcomes``: every chain's outcome; ``tasks`` and ``done``: the fold tasks and their
    results, in the same order.
    """
    from locmap.study.intervals import study_intervals

    if not tasks:
        return None
    fold_dirs: dict[tuple, list[str]] = {}
    for t, o in sorted(zip(tasks, done, strict=True), key=lambda p: p[0].fold):
        fold_dirs.setdefault((t.world, t.seed), []).append(o["fold_dir"])
    true_maps = [
        o for o in outcomes
        if o["key"]["localizer"] == TRUE_MAP and (o["key"]["world"], o["key"]["seed"]) in fold_dirs
    ]  # fmt: skip
    cv = study_intervals(
        crossval_outcomes(cache, true_maps, fold_dirs),
        n_boot=config.n_boot,
        coverage_threshold=config.coverage_threshold,
    )
    cv["folds"] = config.crossval_folds
    return cv


def headline(cv: dict, world: str) -> str:
    """The CNN's out-of-fold lead over the best baseline on accuracy and AUC, one clause."""
    parts = []
    for metric, scale, digits, unit in (("accuracy", 100, 1, " points"), ("auc", 1, 3, " AUC")):
        g = next((g for g in cv["gaps"] if g["world"] == world and g["metric"] == metric), None)
        if g is None:
            continue
        parts.append(
            f"{scale * g['gap']:+.{digits}f} [{scale * g['gap_low']:+.{digits}f}, "
            f"{scale * g['gap_high']:+.{digits}f}]{unit} over {g['best_baseline']}"
        )
    if not parts:
        return ""
    n = cv["worlds"][world]["n_test"]
    return f"; {cv['folds']}-fold on the true map ({n} strips): " + ", ".join(parts)


def crossval_markdown(cv: dict | None, notes: dict[str, str]) -> str:
    """The summary's cross-validation section: scores and gaps with their intervals."""
    from locmap.study.report import _ci as ci

    if cv is None and not notes:
        return ""
    lines = ["### The true map, cross-validated", ""]
    for world, note in notes.items():
        lines.append(f"{world}: {note}")
        lines.append("")
    if cv is None:
        return "\n".join(lines)
    lines += [
        f"{cv['folds']}-fold: every strip classified once by fits that did not see it (fold 0 "
        "is the shared test part; the time stays on that part); 95 % intervals from the "
        "bootstrap over all strips and the seeds.",
        "",
        "| world | method | fit | accuracy [%] | AUC |",
        "|---|---|---|---|---|",
    ]

    for r in cv["rows"]:
        if r["fit"] == "optimal":
            continue  # fitted on the fold it scores: an upper bound, not a prediction
        lines.append(
            f"| {r['world']} | {r['method']} | {r['fit']} | {ci(r, 'accuracy', 100, 1)} | "
            f"{ci(r, 'auc', 1, 3)} |"
        )
    lines.append("")
    for world, info in cv["worlds"].items():
        lines.append(
            f"{world}: {info['n_test']} strips, always traversable "
            f"{100 * info['always_positive']:.1f} % (AUC 0.5){headline(cv, world)}."
        )
    return "\n".join(lines)
