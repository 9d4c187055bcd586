"""A study's scores with 95 % intervals, the CNN's gap to the best baseline, the budget.

The budget is the localization error a method can take (see below).

Every model and baseline stage keeps its outputs on each test strip
(``predictions.npz``); the strips stage keeps how much of each strip the map measured
(``coverage.npz``). From those, for each world:

* **Intervals.** A two-level percentile bootstrap: each replicate draws the test strips with
  replacement and the seeds with replacement, and a score is the mean over the drawn seeds
  of that seed's score on the drawn strips. The *same* draws serve every map and method of a
  world (they share the trial split), so differences between them are paired. Point
  estimates are the plain means over the seeds of the full-test-set scores, i.e. the
  numbers of ``table.csv``.
* **Covered strips.** The same scores over the test strips whose measured fraction is at
  least ``coverage_threshold`` (per map and seed), the exploration-coverage control.
* **Gap.** For each map, the CNN minus the best ordinary-fit baseline on that map (best by
  its point estimate on the test part, which favours the baseline: the gap is
  conservative), with the paired interval. Time RMSE: baseline minus CNN (> 0: the CNN is
  better) and the ratio.
* **Localization budget.** Over the maps a world's localizers built (the true map is the
  reference level, not a point of the curve), each score is fitted linearly in
  ``log10(max(ATE, ATE_FLOOR_M))``; a method's budget to a level is the ATE at which its
  fitted score reaches that level: the CNN's to the best baseline's score on the reference
  map (the true map, else the ground-truth localizer's map) and, beside the true map, on the
  ground-truth localizer's map (the same exploration without localization error), and each
  method's to the trivial reference (always traversable, AUC 0.5, predicting the mean
  time). Its interval refits in every replicate; ``inf`` means the fit never gets there
  (not decreasing), a budget above the largest ATE of the study is flagged as extrapolated.
* **Curves.** Each score of the CNNs and of the reference map's best baseline as a line
  against each error axis (:data:`CURVE_AXES`): ``log10(max(ATE, ATE_FLOOR_M))`` over the
  localizers' maps as for the budget, and the height-map RMSE and the strip RMSE (offset
  removed, :func:`locmap.study.stages.strip_errors`) in cm over every map, the true map at 0
  included (those two measure what the exploration's holes cost as well). Per line: the
  slope with its interval (refitted on every replicate, the errors averaged over the drawn
  seeds) and the Spearman correlation of the points.

Numpy and scipy only; this is the study layer, so it may know the stage files.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from locmap.errors import InputError
from locmap.study.config import TRUE_MAP as TRUE_MAP_LABEL

#: The ground-truth localizer's label: its map is the exploration without localization error.
GROUND_TRUTH = "ground-truth"

__all__ = [
    "ATE_FLOOR_M",
    "CURVE_AXES",
    "METRICS",
    "auc_matrix",
    "auc_resampled",
    "fit_budget",
    "fit_slopes",
    "headline",
    "study_intervals",
]

#: ATEs below this count as this in the budget fit (the true map's and ground truth's 0).
ATE_FLOOR_M = 0.01

#: The error axes of the fitted curves: the name in ``curves.csv`` and the table column
#: (with the factor to the axis' unit) it is read from.
CURVE_AXES: dict[str, tuple[str, float]] = {
    "log10_ate_m": ("ate_rmse_m", 1.0),
    "map_rmse_cm": ("map_rmse_m", 100.0),
    "strip_rmse_cm": ("strip_rmse_m", 100.0),
}

#: Scores with intervals; ``True`` where higher is better.
METRICS: dict[str, bool] = {"accuracy": True, "auc": True, "time_rmse_s": False}


# ---------------------------------------------------------------------------- the scores


def auc_matrix(y: np.ndarray, scores: np.ndarray) -> np.ndarray:
    """ROC AUC of each row of ``scores`` (B, n) against labels ``y`` (B, n) (ties half).

    NaN scores are left out of their row (a strip not scored there); a row with one class
    only gives NaN. The Mann-Whitney form: the mean rank of the positives.
    """
    from scipy.stats import rankdata

    s = np.asarray(scores, np.float64)
    yb = np.asarray(y, bool)
    if s.shape != yb.shape or s.ndim != 2:
        raise InputError(f"auc_matrix: scores {s.shape} and labels {yb.shape} must be (B, n)")
    r = rankdata(s, axis=1, nan_policy="omit")
    valid = np.isfinite(s)
    pos = yb & valid
    n1 = pos.sum(axis=1).astype(np.float64)
    n0 = (valid & ~yb).sum(axis=1).astype(np.float64)
    rank_sum = np.where(pos, r, 0.0).sum(axis=1)
    with np.errstate(invalid="ignore", divide="ignore"):
        auc = (rank_sum - n1 * (n1 + 1) / 2) / (n1 * n0)
    return np.where((n1 > 0) & (n0 > 0), auc, np.nan)


def auc_resampled(
    y: np.ndarray, scores: np.ndarray, idx: np.ndarray, valid: np.ndarray | None = None
) -> np.ndarray:
    """ROC AUC of each resample ``idx`` (B, n) of the strips ``y``, ``scores`` (n,) (ties half).

    The same numbers as ``auc_matrix(y[idx], scores[idx])`` (NaN scores and strips outside
    ``valid`` left out), bit for bit, without a sort per resample: the strips are sorted once
    by score, and a resample is the strips' draw counts. Its Mann-Whitney statistic is then,
    over the groups of tied scores in ascending order, the sum of each group's drawn positives
    times the drawn negatives below it plus half of those tied with it: integer and
    half-integer sums, exact in float64 as the rank sums are.
    """
    y = np.asarray(y, bool)
    s = np.asarray(scores, np.float64)
    idx = np.asarray(idx)
    b, n = idx.shape
    ok = np.isfinite(s) if valid is None else np.isfinite(s) & np.asarray(valid, bool)
    base = np.flatnonzero(ok)
    if base.size == 0:
        return np.full(b, np.nan)
    order = base[np.argsort(s[base], kind="stable")]
    counts = np.bincount((np.arange(b)[:, None] * n + idx).ravel(), minlength=b * n)
    counts = counts.reshape(b, n)[:, order].astype(np.float64)
    ss = s[order]
    starts = np.r_[0, np.flatnonzero(ss[1:] != ss[:-1]) + 1]
    yo = y[order]
    pos = np.add.reduceat(np.where(yo, counts, 0.0), starts, axis=1)
    neg = np.add.reduceat(np.where(yo, 0.0, counts), starts, axis=1)
    below = np.cumsum(neg, axis=1) - neg
    u = (pos * (below + 0.5 * neg)).sum(axis=1)
    n1, n0 = pos.sum(axis=1), neg.sum(axis=1)
    with np.errstate(invalid="ignore", divide="ignore"):
        auc = u / (n1 * n0)
    return np.where((n1 > 0) & (n0 > 0), auc, np.nan)


@dataclass
class _Seeded:
    """One (map, method, fit): its outputs per seed on the world's test strips."""

    localizer: str
    family: str
    method: str
    kind: str
    fit: str
    ate: dict  # seed -> ATE [m]
    score: dict  # seed -> (n,) decision values (classification)
    pred: dict  # seed -> (n,) 0/1
    time: dict  # seed -> (n,) predicted times
    covered: dict  # seed -> (n,) bool
    errors: dict  # seed -> {CURVE_AXES name: the map's error on that axis}


def _scores(g: _Seeded, seed, idx: np.ndarray, y: np.ndarray, t: np.ndarray, mask):
    """Accuracy, AUC and time RMSE of one seed on the strips ``idx`` (B, n), masked or not."""
    yb = y[idx]
    m = np.ones(idx.shape, bool) if mask is None else mask[idx]
    out = {}
    with np.errstate(invalid="ignore", divide="ignore"):
        if seed in g.pred:
            correct = (g.pred[seed][idx] > 0.5) == yb
            out["accuracy"] = np.where(m, correct, 0).sum(1) / m.sum(1)
            out["auc"] = auc_resampled(y, g.score[seed], idx, mask)
        if seed in g.time:
            ok = m & yb & np.isfinite(t[idx])
            err2 = np.where(ok, (g.time[seed][idx] - np.where(ok, t[idx], 0.0)) ** 2, 0.0)
            out["time_rmse_s"] = np.sqrt(err2.sum(1) / ok.sum(1))
    return out


def _over_seeds(per_seed: dict, weights: np.ndarray, seeds: list) -> np.ndarray:
    """Per replicate, the mean over the drawn seeds (``weights`` (B, S): draw counts)."""
    vals = np.stack([per_seed[s] for s in seeds], axis=1)  # (B, S)
    finite = np.isfinite(vals)
    w = np.where(finite, weights, 0.0)
    with np.errstate(invalid="ignore", divide="ignore"):
        return (np.where(finite, vals, 0.0) * w).sum(1) / w.sum(1)


def _percentiles(v: np.ndarray, confidence: float) -> tuple[float, float]:
    v = np.asarray(v, np.float64)
    v = v[~np.isnan(v)]
    if v.size == 0:
        return math.nan, math.nan
    a = 100 * (1 - confidence) / 2
    # an infinite budget (a fit that never worsens) must not be interpolated with
    method = "linear" if np.isfinite(v).all() else "inverted_cdf"
    lo, hi = np.percentile(v, [a, 100 - a], method=method)
    return float(lo), float(hi)


# ---------------------------------------------------------------------------- the budget


def fit_budget(ate_m, scores, level: float, *, higher_is_better: bool = True) -> tuple:
    """Fit ``score = a + b * log10(max(ATE, ATE_FLOOR_M))``; the ATE at which it hits ``level``.

    Parameters
    ----------
    ate_m, scores : (M,) float
        One point per map (NaN points are left out).
    level : float
    higher_is_better : bool
        The score falls with worse maps (accuracy, AUC) or rises (time RMSE).

    Returns
    -------
    (a, b, budget_m)
        ``budget_m``: ``inf`` when the fit does not worsen with the ATE, ``ATE_FLOOR_M``
        when it is already at or past ``level`` at the floor, NaN with fewer than two
        distinct ATEs.
    """
    x = np.log10(np.maximum(np.asarray(ate_m, np.float64), ATE_FLOOR_M))
    y = np.asarray(scores, np.float64)
    ok = np.isfinite(x) & np.isfinite(y)
    x, y = x[ok], y[ok]
    if not math.isfinite(level) or len(np.unique(x)) < 2:
        return math.nan, math.nan, math.nan
    b, a = np.polyfit(x, y, 1)
    sign = 1.0 if higher_is_better else -1.0
    worsening = sign * b < 0
    if not worsening:
        return float(a), float(b), math.inf
    x0 = math.log10(ATE_FLOOR_M)
    if sign * (a + b * x0 - level) <= 0:
        return float(a), float(b), ATE_FLOOR_M
    x_level = (level - a) / b
    # beyond 10^6 m no study is: call it never
    return float(a), float(b), float(10**x_level) if x_level < 6 else math.inf


# ------------------------------------------------------------------------------ the study


def _map_errors(timings: dict) -> dict[str, float]:
    """A chain's errors on the :data:`CURVE_AXES` (NaN where it has none)."""
    out = {}
    for axis, (column, factor) in CURVE_AXES.items():
        v = timings.get(column)
        v = math.nan if v is None else float(v)
        out[axis] = math.log10(max(v, ATE_FLOOR_M)) if axis == "log10_ate_m" else factor * v
    return out


def fit_slopes(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Least-squares slopes of ``y`` on ``x`` row by row (``(..., M)`` each).

    NaN where a row has a NaN or fewer than two distinct ``x``.
    """
    x = np.asarray(x, np.float64)
    y = np.asarray(y, np.float64)
    xm = x - x.mean(axis=-1, keepdims=True)
    ym = y - y.mean(axis=-1, keepdims=True)
    sxx = (xm**2).sum(axis=-1)
    with np.errstate(invalid="ignore", divide="ignore"):
        b = (xm * ym).sum(axis=-1) / sxx
    return np.where(sxx > 1e-12 * np.maximum(1.0, (x**2).sum(axis=-1)), b, np.nan)


def _load_world(outcomes: list[dict], threshold: float):
    """The world's test labels and every (map, method, fit) with its outputs per seed."""
    from locmap.study.stages import load_predictions

    labels = None
    groups: dict[tuple, _Seeded] = {}
    for o in outcomes:
        key = o["key"]
        seed = key["seed"]
        with np.load(o["coverage"], allow_pickle=False) as z:
            cov_id, cov = z["trial_id"], z["measured_fraction"]
        for path in o["predictions"]:
            lab, outs = load_predictions(Path(path))
            if labels is None:
                labels = lab
            elif not np.array_equal(lab["trial_id"], labels["trial_id"]):
                raise InputError(
                    f"{path}: its test strips are not those of the other maps (one trial "
                    "split is shared by every map of a world)"
                )
            pos = np.searchsorted(cov_id, lab["trial_id"])
            if np.any(pos >= len(cov_id)) or np.any(cov_id[np.minimum(pos, len(cov_id) - 1)]
                                                   != lab["trial_id"]):  # fmt: skip
                raise InputError(f"{o['coverage']}: lacks test strips of {path}")
            covered = cov[pos] >= threshold
            for (method, fit, task), arrays in outs.items():
                gk = (key["localizer"], method, fit)
                g = groups.get(gk)
                if g is None:
                    g = groups[gk] = _Seeded(
                        localizer=key["localizer"], family=key["family"], method=method,
                        kind="cnn" if fit == "trained" else "baseline", fit=fit,
                        ate={}, score={}, pred={}, time={}, covered={}, errors={},
                    )  # fmt: skip
                g.ate[seed] = float(o["timings"].get("ate_rmse_m", math.nan))
                g.errors[seed] = _map_errors(o["timings"])
                g.covered[seed] = covered
                if task == "classification":
                    g.score[seed] = arrays["score"]
                    g.pred[seed] = arrays["pred"]
                else:
                    g.time[seed] = arrays["time_s"]
    return labels, groups


def study_intervals(
    outcomes: list[dict],
    *,
    n_boot: int = 1000,
    coverage_threshold: float = 0.8,
    confidence: float = 0.95,
    seed: int = 0,
    reference: str = TRUE_MAP_LABEL,
) -> dict:
    """Intervals, gaps and budgets of a study's chains (see the module docstring).

    Parameters
    ----------
    outcomes : list of dict
        :func:`locmap.study.run._run_chain`'s results: ``key``, ``timings``,
        ``predictions`` and ``coverage``.
    n_boot, coverage_threshold, confidence, seed
        Replicates, the covered-strip threshold, the interval's level, the draws' seed.
    reference : str
        The reference map's label (falls back to ``ground-truth``, then the lowest ATE).

    Returns
    -------
    dict
        ``rows`` (one per world, map, method and fit), ``gaps`` (per world, map and
        metric), ``model_gaps`` (every further CNN minus the first, per map and metric, with
        its paired interval; better = positive), ``budgets`` (per world, metric and method)
        and ``worlds`` (per world: the number of test strips, the references, the Spearman
        correlations of the CNN's scores with the ATE, the headline).
    """
    from scipy.stats import spearmanr

    rng = np.random.default_rng(seed)
    by_world: dict[str, list[dict]] = {}
    for o in outcomes:
        if o.get("predictions"):
            by_world.setdefault(o["key"]["world"], []).append(o)
    rows, gaps, budgets, worlds, model_gaps, curves = [], [], [], {}, [], []
    for world, outs in by_world.items():
        labels, groups = _load_world(outs, coverage_threshold)
        y = labels["success"].astype(bool)
        t = labels["time_s"].astype(np.float64)
        n = len(y)
        seeds = sorted({o["key"]["seed"] for o in outs})
        idx = rng.integers(0, n, size=(n_boot, n))
        drawn = rng.integers(0, len(seeds), size=(n_boot, len(seeds)))
        weights = np.stack([(drawn == i).sum(1) for i in range(len(seeds))], 1).astype(float)
        full = np.arange(n)[None, :]
        reps: dict[tuple, dict] = {}
        for gk, g in groups.items():
            have = [s for s in seeds if s in g.pred or s in g.time]
            w_have = weights[:, [seeds.index(s) for s in have]]  # draw counts of its seeds
            point, boot, cpoint, cboot = {}, {}, {}, {}
            for mask_name, p_out, b_out in (("all", point, boot), ("covered", cpoint, cboot)):
                p_seed, b_seed = {}, {}
                for s in have:
                    mask = None if mask_name == "all" else g.covered[s]
                    p_seed[s] = _scores(g, s, full, y, t, mask)
                    b_seed[s] = _scores(g, s, idx, y, t, mask)
                for metric in METRICS:
                    if not all(metric in p_seed[s] for s in have) or not have:
                        continue
                    p_out[metric] = float(
                        _over_seeds(
                            {s: p_seed[s][metric] for s in have}, np.ones((1, len(have))), have
                        )[0]
                    )
                    b_out[metric] = _over_seeds({s: b_seed[s][metric] for s in have}, w_have, have)
            ate = float(np.mean([g.ate[s] for s in have])) if have else math.nan
            ate_b = (w_have @ np.array([g.ate[s] for s in have])) / w_have.sum(1)
            err = {
                axis: np.array([g.errors[s][axis] for s in have], np.float64) for axis in CURVE_AXES
            }
            reps[gk] = {
                "point": point, "boot": boot, "ate": ate, "ate_b": ate_b,
                "err": {a: float(np.mean(v)) if have else math.nan for a, v in err.items()},
                "err_b": {a: (w_have @ v) / w_have.sum(1) for a, v in err.items()},
            }  # fmt: skip
            row = {
                "world": world, "localizer": g.localizer, "family": g.family,
                "method": g.method, "kind": g.kind, "fit": g.fit, "n_seeds": len(have),
                "ate_rmse_m": ate, "map_rmse_cm": reps[gk]["err"]["map_rmse_cm"],
                "strip_rmse_cm": reps[gk]["err"]["strip_rmse_cm"], "n_test": n,
                "n_covered": float(np.mean([g.covered[s].sum() for s in have])) if have else 0,
            }  # fmt: skip
            for metric in METRICS:
                for suffix, p_out, b_out in (("", point, boot), ("_covered", cpoint, cboot)):
                    v = p_out.get(metric, math.nan)
                    lo, hi = _percentiles(b_out[metric], confidence) if metric in b_out else (
                        math.nan, math.nan)  # fmt: skip
                    row[f"{metric}{suffix}"] = v
                    row[f"{metric}{suffix}_low"] = lo
                    row[f"{metric}{suffix}_high"] = hi
            rows.append(row)
        maps = list(dict.fromkeys(g.localizer for g in groups.values()))
        cnns = list(dict.fromkeys(g.method for g in groups.values() if g.kind == "cnn"))
        ref = _reference(maps, reps, reference)
        always = float(y.mean()) if n else math.nan
        mean_t = float(np.nanstd(t[y])) if y.any() else math.nan
        trivial = {"accuracy": always, "auc": 0.5, "time_rmse_s": mean_t}
        best: dict[tuple, str | None] = {}
        for loc in maps:
            for metric, higher in METRICS.items():
                cands = [
                    (reps[gk]["point"][metric], gk[1])
                    for gk in reps
                    if gk[0] == loc and gk[2] == "ordinary" and metric in reps[gk]["point"]
                    and math.isfinite(reps[gk]["point"][metric])
                ]  # fmt: skip
                pick = (max if higher else min)(cands, default=None)
                best[(loc, metric)] = pick[1] if pick else None
                for cnn in cnns:
                    ck = (loc, cnn, "trained")
                    if pick is None or ck not in reps or metric not in reps[ck]["point"]:
                        continue
                    bk = (loc, pick[1], "ordinary")
                    c, b = reps[ck], reps[bk]
                    sign = 1.0 if higher else -1.0
                    gap = sign * (c["point"][metric] - b["point"][metric])
                    gap_b = sign * (c["boot"][metric] - b["boot"][metric])
                    lo, hi = _percentiles(gap_b, confidence)
                    entry = {
                        "world": world, "localizer": loc, "ate_rmse_m": c["ate"], "metric": metric,
                        "model": cnn, "model_score": c["point"][metric],
                        "best_baseline": pick[1], "baseline_score": b["point"][metric],
                        "gap": gap, "gap_low": lo, "gap_high": hi,
                    }  # fmt: skip
                    if not higher:
                        with np.errstate(invalid="ignore", divide="ignore"):
                            ratio_b = b["boot"][metric] / c["boot"][metric]
                        cp = c["point"][metric]
                        entry["ratio"] = b["point"][metric] / cp if cp > 0 else math.nan
                        entry["ratio_low"], entry["ratio_high"] = _percentiles(ratio_b, confidence)
                    gaps.append(entry)
        # every further CNN against the first (e.g. with the variance channel against the
        # height-only one), paired on the same draws, for the tasks both have
        for loc in maps:
            first = (loc, cnns[0], "trained") if cnns else None
            for cnn in cnns[1:]:
                ck = (loc, cnn, "trained")
                if first not in reps or ck not in reps:
                    continue
                for metric, higher in METRICS.items():
                    a, b = reps[ck], reps[first]
                    if metric not in a["point"] or metric not in b["point"]:
                        continue
                    sign = 1.0 if higher else -1.0
                    lo, hi = _percentiles(
                        sign * (a["boot"][metric] - b["boot"][metric]), confidence
                    )
                    model_gaps.append({
                        "world": world, "localizer": loc, "ate_rmse_m": a["ate"], "metric": metric,
                        "model": cnn, "against": cnns[0],
                        "gap": sign * (a["point"][metric] - b["point"][metric]),
                        "gap_low": lo, "gap_high": hi,
                    })  # fmt: skip
        info = {"n_test": n, "always_positive": always, "predict_mean_time_rmse_s": mean_t,
                "reference": ref, "seeds": seeds}  # fmt: skip
        max_ate = max((reps[gk]["ate"] for gk in reps), default=math.nan)
        for metric, higher in METRICS.items():
            bl = best.get((ref, metric)) if ref else None
            level_bl = reps[(ref, bl, "ordinary")]["point"][metric] if bl else math.nan
            level_bl_b = reps[(ref, bl, "ordinary")]["boot"][metric] if bl else None
            methods = [(c, "trained") for c in cnns] + ([(bl, "ordinary")] if bl else [])
            for method, fit in methods:
                # the curve is that of the maps built from the exploration; the true map (no
                # exploration, every cell known) gives the level, not a point of the curve
                keys = [(loc, method, fit) for loc in maps if (loc, method, fit) in reps
                        and loc != TRUE_MAP_LABEL]  # fmt: skip
                keys = [k for k in keys if metric in reps[k]["point"]]
                if len(keys) < 2:
                    continue
                ates = np.array([reps[k]["ate"] for k in keys])
                vals = np.array([reps[k]["point"][metric] for k in keys])
                targets = [("trivial", trivial[metric], None)]
                if fit == "trained" and bl:
                    targets.insert(0, ("best_baseline_true_map", level_bl, level_bl_b))
                    # the same exploration without localization error: what the localizer
                    # alone may cost before the CNN is no better than the baseline there
                    gt_bl = best.get((GROUND_TRUTH, metric))
                    if (
                        ref == TRUE_MAP_LABEL
                        and gt_bl
                        and (GROUND_TRUTH, gt_bl, "ordinary") in reps
                    ):
                        g = reps[(GROUND_TRUTH, gt_bl, "ordinary")]
                        targets.insert(1, ("best_baseline_ground_truth_map", g["point"][metric],
                                           g["boot"][metric]))  # fmt: skip
                for target, level, level_b in targets:
                    a, b, budget = fit_budget(ates, vals, level, higher_is_better=higher)
                    ab = np.stack([reps[k]["ate_b"] for k in keys], 1)
                    vb = np.stack([reps[k]["boot"][metric] for k in keys], 1)
                    lb = level_b if level_b is not None else np.full(n_boot, level)
                    boot = np.array([
                        fit_budget(ab[i], vb[i], lb[i], higher_is_better=higher)[2]
                        for i in range(n_boot)
                    ])  # fmt: skip
                    lo, hi = _percentiles(boot, confidence)
                    budgets.append({
                        "world": world, "metric": metric, "method": method, "fit": fit,
                        "target": target, "level": level, "intercept": a, "slope": b,
                        "budget_m": budget, "budget_low_m": lo, "budget_high_m": hi,
                        "extrapolated": bool(math.isfinite(budget) and budget > max_ate),
                        "max_ate_m": max_ate,
                    })  # fmt: skip
        curves.extend(_curves(world, maps, cnns, best, ref, reps, confidence))
        for cnn in cnns:
            keys = [(loc, cnn, "trained") for loc in maps if (loc, cnn, "trained") in reps]
            ates = [reps[k]["ate"] for k in keys]
            for metric in ("accuracy", "auc"):
                vals = [reps[k]["point"].get(metric, math.nan) for k in keys]
                ok = [i for i, v in enumerate(vals) if math.isfinite(v)]
                xs, ys = [ates[i] for i in ok], [vals[i] for i in ok]
                varied = len(set(xs)) > 1 and len(set(ys)) > 1
                rho = float(spearmanr(xs, ys).statistic) if len(ok) >= 3 and varied else math.nan
                info[f"spearman_{cnn}_{metric}_vs_ate"] = rho
        info["headline"] = headline(world, rows, gaps, ref)
        worlds[world] = info
    return {
        "rows": rows, "gaps": gaps, "budgets": budgets, "worlds": worlds,
        "model_gaps": model_gaps, "curves": curves,
    }  # fmt: skip


def _curves(world, maps, cnns, best, ref, reps, confidence) -> list[dict]:
    """The lines of every CNN's and the reference map's best baseline's scores (see above)."""
    from scipy.stats import spearmanr

    out = []
    for metric in METRICS:
        bl = best.get((ref, metric)) if ref else None
        methods = [(c, "trained") for c in cnns] + ([(bl, "ordinary")] if bl else [])
        for method, fit in methods:
            for axis in CURVE_AXES:
                keys = [
                    k for k in ((loc, method, fit) for loc in maps)
                    if k in reps and metric in reps[k]["point"]
                    and (axis != "log10_ate_m" or k[0] != TRUE_MAP_LABEL)
                    and math.isfinite(reps[k]["err"][axis])
                    and math.isfinite(reps[k]["point"][metric])
                ]  # fmt: skip
                if len(keys) < 2:
                    continue
                x = np.array([reps[k]["err"][axis] for k in keys])
                y = np.array([reps[k]["point"][metric] for k in keys])
                slope = float(fit_slopes(x, y))
                xb = np.stack([reps[k]["err_b"][axis] for k in keys], 1)
                yb = np.stack([reps[k]["boot"][metric] for k in keys], 1)
                lo, hi = _percentiles(fit_slopes(xb, yb), confidence)
                varied = len(set(x.tolist())) > 1 and len(set(y.tolist())) > 1
                rho = float(spearmanr(x, y).statistic) if len(keys) >= 3 and varied else math.nan
                out.append({
                    "world": world, "metric": metric, "method": method, "fit": fit, "axis": axis,
                    "n_maps": len(keys), "x_min": float(x.min()), "x_max": float(x.max()),
                    "intercept": float(y.mean() - slope * x.mean()) if math.isfinite(slope)
                    else math.nan,
                    "slope": slope, "slope_low": lo, "slope_high": hi, "spearman": rho,
                })  # fmt: skip
    return out


def _reference(maps: list[str], reps: dict, reference: str) -> str | None:
    for name in (reference, "ground-truth"):
        if name in maps:
            return name
    ates = {k[0]: v["ate"] for k, v in reps.items() if math.isfinite(v["ate"])}
    return min(ates, key=ates.get) if ates else None


def headline(world: str, rows: list[dict], gaps: list[dict], reference: str | None) -> str:
    """One line: the CNN's AUC (else accuracy) on the reference map and on the worst map."""
    cnn = [r for r in rows if r["world"] == world and r["kind"] == "cnn"]
    cnn = [r for r in cnn if r["method"] == cnn[0]["method"]] if cnn else cnn
    if not cnn or reference is None:
        return f"{world}: no CNN scores"
    metric = "auc" if any(math.isfinite(r.get("auc", math.nan)) for r in cnn) else "accuracy"
    ref = next((r for r in cnn if r["localizer"] == reference), None)
    worst = max(cnn, key=lambda r: r["ate_rmse_m"] if math.isfinite(r["ate_rmse_m"]) else -1)
    if ref is None:
        return f"{world}: no CNN score on {reference}"

    def fmt(r):
        return f"{r[metric]:.3f} [{r[f'{metric}_low']:.3f}, {r[f'{metric}_high']:.3f}]"

    name = "AUC" if metric == "auc" else "accuracy"
    where = "the true map" if reference == TRUE_MAP_LABEL else f"the {reference} map"
    line = (
        f"{world}: {ref['method']} CNN {name} {fmt(ref)} on {where} -> {fmt(worst)} "
        f"at ATE {worst['ate_rmse_m']:.2f} m ({worst['localizer']})"
    )
    gap = next(
        (g for g in gaps if g["world"] == world and g["localizer"] == reference
         and g["metric"] == metric and g["model"] == ref["method"]),
        None,
    )  # fmt: skip
    if gap is not None:
        line += (
            f"; on {where} {gap['gap']:+.3f} [{gap['gap_low']:+.3f}, {gap['gap_high']:+.3f}] "
            f"over the best baseline ({gap['best_baseline']})"
        )
    return line
