"""The thesis headline on one StripDataset: the compact CNN against every baseline, with tests.

``locmap compare --dataset STRIPS.h5 --out compare.json`` (:func:`compare_models`) splits the
strips once (``--split stratified``: 80/20 keeping the class balance, or ``region``: whole
blocks of the world; ``--split-seed``), then for each training seed (``--seeds 0 1 2``)
trains the CNN twice (classification and time regression) and fits every baseline both ways
(``ordinary`` on the training part, ``optimal`` on the test part itself: the method's upper
bound), and scores all of them on the same test strips. Per seed it reports:

- accuracy, AUC (classification) and time RMSE over the successful test strips (regression)
  of every model, beside the always-traversable accuracy and the predict-the-mean RMSE (the
  mean of the training part's successful times);
- the best baseline by each score, optimal fits included;
- the exact McNemar test of the CNN's hard decisions against each baseline's on the test
  strips (:func:`locmap.stats.mcnemar_exact`), and paired bootstrap intervals over the test
  strips of the AUC gap to the best-AUC baseline and of the best baseline's RMSE over the
  CNN's (:func:`locmap.stats.paired_bootstrap`).

``--members N`` trains N nets per task and seed (seeds :func:`member_seeds`) and averages
their probabilities and times: an ensemble, scored as one model.

Over the seeds: the mean of each score with its Student-t 95 % interval
(:func:`locmap.stats.mean_interval`) and the largest McNemar p-value. ``--transfer
OTHER.h5`` also scores every seed's models (and the ordinary baselines) on all strips of
another dataset (a world never used in training or tuning): the generalisation check.
Nothing is chosen on the test part: the CNN's settings are the training defaults (or the
options given), its early stopping uses a validation part of the training strips.
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence

import numpy as np

__all__ = ["compare_models", "format_markdown"]

_CLASSIFY, _REGRESS = "classification", "regression"


def _auc(y, s) -> float:
    from sklearn.metrics import roc_auc_score

    y = np.asarray(y, bool)
    return float(roc_auc_score(y, s)) if 0 < y.sum() < y.size else math.nan


def _rmse(t, p) -> float:
    t, p = np.asarray(t, float), np.asarray(p, float)
    return float(np.sqrt(np.mean((t - p) ** 2))) if t.size else math.nan


def _split(ds, split: str, test_fraction: float, split_seed: int, block_m: float):
    from traversability.data.dataset import region_split, stratified_split

    if split == "region":
        return region_split(ds, test_fraction, block_m=block_m, seed=split_seed)
    return stratified_split(ds, test_fraction, seed=split_seed)


def _baseline_predictions(train, tests: dict, methods, seed: int) -> dict:
    """{name/fit: {test name: {"score", "pred", "time"}}} for every baseline.

    ``optimal`` fits exist for the first test part only (the in-world test strips).
    """
    from traversability.learn.baselines import baseline_features, make_baseline

    first = next(iter(tests))
    out: dict = {}
    for method in methods:
        f_train = baseline_features(train.strips, method)
        f_tests = {k: baseline_features(v.strips, method) for k, v in tests.items()}
        kw = {"max_iter": 200} if method == "upd" else {}
        for fit in ("ordinary", "optimal"):
            src, f_src = (train, f_train) if fit == "ordinary" else (tests[first], f_tests[first])
            clf = make_baseline(method, _CLASSIFY, random_state=seed, **kw).fit(f_src, src.success)
            ok = src.success
            reg = make_baseline(method, _REGRESS, random_state=seed, **kw)
            reg.fit(f_src[ok], src.time_s[ok])
            targets = tests if fit == "ordinary" else {first: tests[first]}
            out[f"{method}/{fit}"] = {
                k: {
                    "score": np.asarray(clf.decision_function(f_tests[k]), float),
                    "pred": np.asarray(clf.predict(f_tests[k]), bool),
                    "time": np.asarray(reg.predict(f_tests[k]), float),
                }
                for k in targets
            }
    return out


def member_seeds(seed: int, members: int) -> list[int]:
    """Training seeds of an ensemble's members: ``seed`` alone, or ``seed * members + m``.

    Distinct for every (seed, member) at a given ``members``, so the seeds' ensembles share
    no net.
    """
    return [seed] if members == 1 else [seed * members + m for m in range(members)]


def _cnn_predictions(ds, train_idx, tests: dict, cfg, progress, members: int = 1) -> dict:
    """{test name: {"score", "pred", "time"}} of the CNN trained on ``train_idx``.

    With ``members`` > 1, that many nets per task (seeds :func:`member_seeds`), their
    probabilities and times averaged.
    """
    from locmap.config import replace
    from traversability.learn.scoring import predict
    from traversability.learn.train import train_model

    nets: dict = {_CLASSIFY: [], _REGRESS: []}
    for member_seed in member_seeds(cfg.seed, members):
        for task in nets:
            c = replace(cfg, task=task, seed=member_seed)
            nets[task].append(
                train_model(ds, c, None, train_idx=train_idx, progress=progress).model
            )
    out = {}
    for name, part in tests.items():
        prob = np.mean([predict(net, part) for net in nets[_CLASSIFY]], axis=0)
        time_s = np.mean([predict(net, part) for net in nets[_REGRESS]], axis=0)
        out[name] = {"score": prob, "pred": prob > 0.5, "time": time_s}
    return out


def _scores(part, p: dict) -> dict:
    y, ok = part.success, part.success
    return {
        "accuracy": float(np.mean(p["pred"] == y)),
        "auc": _auc(y, p["score"]),
        "time_rmse_s": _rmse(part.time_s[ok], p["time"][ok]),
    }


def _seed_row(test, cnn: dict, baselines: dict, *, n_boot: int, seed: int) -> dict:
    """The scores and paired tests of one seed on the in-world test part."""
    from locmap.stats import mcnemar_exact, paired_bootstrap

    y, ok = test.success, test.success
    rows = {"cnn": _scores(test, cnn)}
    for name, preds in baselines.items():
        rows[name] = _scores(test, preds["test"])
    base = [n for n in rows if n != "cnn"]
    best = {
        "accuracy": max(base, key=lambda n: rows[n]["accuracy"]),
        "auc": max(base, key=lambda n: np.nan_to_num(rows[n]["auc"], nan=-1.0)),
        "time_rmse_s": min(base, key=lambda n: np.nan_to_num(rows[n]["time_rmse_s"], nan=np.inf)),
    }
    right = cnn["pred"] == y
    mcnemar = {n: mcnemar_exact(right, baselines[n]["test"]["pred"] == y) for n in base}
    b_auc = baselines[best["auc"]]["test"]["score"]
    auc_gap = paired_bootstrap(
        lambda yy, a, b: _auc(yy, a) - _auc(yy, b), y, cnn["score"], b_auc, n_boot=n_boot, rng=seed
    )
    b_time = baselines[best["time_rmse_s"]]["test"]["time"][ok]
    ratio = paired_bootstrap(
        lambda t, a, b: _rmse(t, b) / _rmse(t, a),
        test.time_s[ok],
        cnn["time"][ok],
        b_time,
        n_boot=n_boot,
        rng=seed,
    )
    return {
        "seed": seed,
        "scores": rows,
        "best_baseline": best,
        "mcnemar": mcnemar,
        "auc_gap_bootstrap": auc_gap,
        "rmse_ratio_bootstrap": ratio,
    }


def compare_models(
    ds,
    *,
    seeds: Sequence[int] = (0, 1, 2),
    split: str = "stratified",
    test_fraction: float = 0.2,
    split_seed: int = 0,
    block_m: float = 20.0,
    train=None,
    methods: Sequence[str] | None = None,
    transfer=None,
    n_boot: int = 2000,
    members: int = 1,
    progress: bool | None = None,
) -> dict:
    """The CNN against every baseline on one dataset (see the module docstring).

    Parameters
    ----------
    ds : StripDataset
    seeds : sequence of int
        Training seeds (the split is the same for all: ``split_seed``).
    split : {"stratified", "region"}
    test_fraction, split_seed, block_m
        The split.
    train : TrainConfig, optional
        The CNN's training (its ``task`` and ``seed`` are set here); default the compact net
        with the training defaults.
    methods : sequence of str, optional
        Baselines (default all).
    transfer : StripDataset, optional
        Another world's strips, scored whole (the generalisation check).
    n_boot : int
        Bootstrap resamples of the paired intervals.
    members : int
        Nets per task and seed, averaged (an ensemble; 1: one net, as before).
    progress : bool, optional
        Training progress bars.

    Returns
    -------
    dict
        ``test`` (sizes and the reference scores), ``train`` (the CNN's training options),
        ``per_seed`` (:func:`_seed_row`),
        ``summary`` (mean and 95 % interval over seeds of each score, the gaps, the largest
        McNemar p-value against the best-accuracy baseline of each seed) and, with
        ``transfer``, ``transfer``; ``wall_s``.
    """
    from locmap.errors import ConfigError, InputError
    from locmap.outputs import check_seed
    from locmap.stats import mean_interval
    from traversability.learn.baselines import BASELINES, available_baselines
    from traversability.learn.train import TrainConfig

    if split not in ("stratified", "region"):
        raise ConfigError(f"split: expected 'stratified' or 'region', got {split!r}")
    seeds = [check_seed(s, name="seed") for s in seeds]
    if len(seeds) < 1:
        raise ConfigError("seeds: expected at least one seed")
    if not (isinstance(members, int) and not isinstance(members, bool) and 1 <= members <= 20):
        raise ConfigError(f"members: expected an integer in 1..20, got {members!r}")
    methods = tuple(methods or BASELINES)
    for m in methods:
        if m not in available_baselines():
            raise ConfigError(f"methods: unknown baseline {m!r}")
    cfg = train or TrainConfig()
    t0 = time.perf_counter()
    train_idx, test_idx = _split(ds, split, test_fraction, split_seed, block_m)
    train_part, test = ds.subset(train_idx), ds.subset(test_idx)
    if test.success.all() or not test.success.any():
        raise InputError(
            f"the test part holds {int((~test.success).sum())} failures of {len(test)} strips: "
            "accuracy and AUC need both classes"
        )
    tests = {"test": test}
    if transfer is not None:
        tests["transfer"] = transfer
    mean_time = float(train_part.time_s[train_part.success].mean())
    ok = test.success
    info = {
        "n_train": len(train_part),
        "n_test": len(test),
        "test_failures": int((~test.success).sum()),
        "always_traversable_accuracy": float(test.success.mean()),
        "predict_mean_time_rmse_s": _rmse(test.time_s[ok], np.full(int(ok.sum()), mean_time)),
        "split": split,
        "split_seed": split_seed,
        "test_fraction": test_fraction,
        "block_m": block_m if split == "region" else None,
    }
    per_seed, transfer_rows = [], []
    for seed in seeds:
        from locmap.config import replace

        cnn = _cnn_predictions(ds, train_idx, tests, replace(cfg, seed=seed), progress, members)
        base = _baseline_predictions(train_part, tests, methods, seed)
        row = _seed_row(test, cnn["test"], base, n_boot=n_boot, seed=seed)
        per_seed.append(row)
        if transfer is not None:
            t_rows = {"cnn": _scores(transfer, cnn["transfer"])}
            for name, preds in base.items():
                if "transfer" in preds:
                    t_rows[name] = _scores(transfer, preds["transfer"])
            transfer_rows.append({"seed": seed, "scores": t_rows})

    def over_seeds(fn) -> dict:
        return mean_interval([fn(r) for r in per_seed])

    summary = {
        "cnn": {k: over_seeds(lambda r, k=k: r["scores"]["cnn"][k]) for k in _SCORES},
        "best_baseline": {
            k: over_seeds(lambda r, k=k: r["scores"][r["best_baseline"][k]][k]) for k in _SCORES
        },
        "accuracy_gap": over_seeds(
            lambda r: (
                r["scores"]["cnn"]["accuracy"]
                - r["scores"][r["best_baseline"]["accuracy"]]["accuracy"]
            )
        ),
        "auc_gap": over_seeds(
            lambda r: r["scores"]["cnn"]["auc"] - r["scores"][r["best_baseline"]["auc"]]["auc"]
        ),
        "rmse_ratio": over_seeds(
            lambda r: (
                r["scores"][r["best_baseline"]["time_rmse_s"]]["time_rmse_s"]
                / r["scores"]["cnn"]["time_rmse_s"]
            )
        ),
        "mcnemar_p_max": max(
            r["mcnemar"][r["best_baseline"]["accuracy"]]["p_value"] for r in per_seed
        ),
    }
    for name in per_seed[0]["scores"]:
        summary.setdefault("models", {})[name] = {
            k: over_seeds(lambda r, k=k, n=name: r["scores"][n][k]) for k in _SCORES
        }
    from dataclasses import asdict

    train_cfg = {k: v for k, v in asdict(cfg).items() if k not in ("task", "seed")}
    train_cfg["members"] = members
    out = {"test": info, "train": train_cfg, "per_seed": per_seed, "summary": summary}
    if transfer is not None:
        t_ok = transfer.success
        t_info = {
            "n": len(transfer),
            "failures": int((~t_ok).sum()),
            "always_traversable_accuracy": float(t_ok.mean()),
            "predict_mean_time_rmse_s": _rmse(
                transfer.time_s[t_ok], np.full(int(t_ok.sum()), mean_time)
            ),
        }
        models = {}
        for name in transfer_rows[0]["scores"]:
            models[name] = {
                k: mean_interval([r["scores"][name][k] for r in transfer_rows]) for k in _SCORES
            }
        gap = mean_interval(
            [
                t["scores"]["cnn"]["accuracy"] - r["scores"]["cnn"]["accuracy"]
                for t, r in zip(transfer_rows, per_seed, strict=True)
            ]
        )
        out["transfer"] = {
            **t_info,
            "per_seed": transfer_rows,
            "models": models,
            "cnn_accuracy_change": gap,
        }
    out["wall_s"] = round(time.perf_counter() - t0, 1)
    return out


_SCORES = ("accuracy", "auc", "time_rmse_s")


def _fmt(r: dict, k: str) -> str:
    if k == "accuracy":
        scale, unit, digits = 100.0, " %", 2
    elif k == "auc":
        scale, unit, digits = 1.0, "", 3
    else:
        scale, unit, digits = 1.0, "", 3
    if not math.isfinite(r["mean"]):
        return "n/a"
    text = f"{r['mean'] * scale:.{digits}f}"
    if math.isfinite(r["low"]):
        text += f" [{r['low'] * scale:.{digits}f}, {r['high'] * scale:.{digits}f}]"
    return text + unit


def format_markdown(result: dict) -> str:
    """The summary as a markdown table (mean and 95 % interval over seeds)."""
    info, s = result["test"], result["summary"]
    n = s["cnn"]["accuracy"]["n"]
    lines = [
        f"{info['split']} split: {info['n_test']} test strips, {info['test_failures']} failures; "
        f"mean [95 % interval] over {n} seeds",
        "",
        "| model | accuracy | AUC | time RMSE [s] |",
        "|---|---|---|---|",
    ]
    members = result.get("train", {}).get("members", 1)
    cnn_label = "compact CNN" if members == 1 else f"compact CNN ({members} nets averaged)"
    for name, r in s["models"].items():
        label = cnn_label if name == "cnn" else name
        lines.append(
            f"| {label} | {_fmt(r['accuracy'], 'accuracy')} | {_fmt(r['auc'], 'auc')} | "
            f"{_fmt(r['time_rmse_s'], 'rmse')} |"
        )
    always = 100 * info["always_traversable_accuracy"]
    lines.append(
        f"| always traversable / predict the mean | {always:.2f} % | 0.500 | "
        f"{info['predict_mean_time_rmse_s']:.3f} |"
    )
    lines += [
        "",
        f"CNN minus best baseline: accuracy {_fmt(s['accuracy_gap'], 'accuracy')}, "
        f"AUC {_fmt(s['auc_gap'], 'auc')}; best baseline RMSE / CNN RMSE "
        f"{_fmt(s['rmse_ratio'], 'rmse')}; largest McNemar p against the best-accuracy "
        f"baseline {s['mcnemar_p_max']:.3g}.",
    ]
    if "transfer" in result:
        t = result["transfer"]
        lines += [
            "",
            f"Transfer ({t['n']} strips, {t['failures']} failures, always traversable "
            f"{100 * t['always_traversable_accuracy']:.2f} %): CNN accuracy "
            f"{_fmt(t['models']['cnn']['accuracy'], 'accuracy')}, AUC "
            f"{_fmt(t['models']['cnn']['auc'], 'auc')}; change against the in-world test "
            f"{_fmt(t['cnn_accuracy_change'], 'accuracy')}.",
        ]
    return "\n".join(lines) + "\n"
