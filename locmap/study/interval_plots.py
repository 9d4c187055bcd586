"""The plots of a study's intervals: each world's scores against its errors.

Split from :mod:`locmap.study.report` (the tables and the other plots).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from locmap.plots import new_figure, save_figure
from locmap.study.report import _METRIC_NAMES, _num


def write_interval_plots(out: Path, intervals: dict) -> dict:
    """Each world's scores with intervals against its errors, two figures.

    ``scores_vs_ate_<world>.png``: accuracy, AUC and time RMSE against the ATE, per panel
    the CNN(s) and the best ordinary baseline of the reference map, with 95 % interval bars
    (the reference map a star at the ATE floor), their fitted budget lines, the best
    baseline's reference level and the trivial reference. ``scores_vs_strip_rmse_<world>.png``:
    the same scores against the strip RMSE (offset removed), every map a point (the true
    map at 0), with the fitted lines of ``curves.csv``.
    """
    files = {}
    for world, info in intervals.get("worlds", {}).items():
        for axis in ("ate", "strip_rmse"):
            fig = _scores_figure(world, info, intervals, axis)
            name = f"scores_vs_{axis}_{world}"
            files[name] = save_figure(fig, out / f"{name}.png")
    return files


def _scores_figure(world: str, info: dict, intervals: dict, axis: str):
    from locmap.study.intervals import ATE_FLOOR_M, METRICS

    wrows = [r for r in intervals.get("rows", []) if r["world"] == world]
    ref = info.get("reference")
    on_ate = axis == "ate"

    def xval(r) -> float:
        return max(r["ate_rmse_m"], ATE_FLOOR_M) if on_ate else _num(r.get("strip_rmse_cm"))

    fig = new_figure((13.5, 3.9))
    for k, metric in enumerate(METRICS):
        ax = fig.add_subplot(1, 3, k + 1)
        best = next(
            (g["best_baseline"] for g in intervals["gaps"]
             if g["world"] == world and g["localizer"] == ref and g["metric"] == metric),
            None,
        )  # fmt: skip
        series = [(r["method"], "trained") for r in wrows if r["kind"] == "cnn"]
        if best:
            series.append((best, "ordinary"))
        for i, (method, fit) in enumerate(dict.fromkeys(series)):
            mine = [r for r in wrows if r["method"] == method and r["fit"] == fit]
            pts = sorted(
                (xval(r), r[metric], r[f"{metric}_low"], r[f"{metric}_high"])
                for r in mine
                if math.isfinite(_num(r[metric])) and math.isfinite(xval(r))
            )  # fmt: skip
            if not pts:
                continue
            x, y, lo, hi = (np.array(v, float) for v in zip(*pts, strict=True))
            yerr = np.nan_to_num(np.vstack([np.maximum(y - lo, 0), np.maximum(hi - y, 0)]))
            name = method if fit == "trained" else f"{method} (best baseline)"
            color = f"C{i}"
            ax.errorbar(x, y, yerr=yerr, fmt="o", ms=4, capsize=3, color=color, label=name)
            for r in mine:  # the reference map (the true map) as a star
                if r["localizer"] == ref and math.isfinite(xval(r)):
                    ax.plot([xval(r)], [r[metric]], "*", ms=11, color=color, mec="k", mew=0.5)
            if on_ate:
                line = next(
                    (b for b in intervals["budgets"] if b["world"] == world
                     and b["metric"] == metric and b["method"] == method and b["fit"] == fit),
                    None,
                )  # fmt: skip
                xs = np.geomspace(ATE_FLOOR_M, max(x.max(), ATE_FLOOR_M * 10), 50)
                xf = np.log10(xs)
            else:
                line = next(
                    (c for c in intervals.get("curves", []) if c["world"] == world
                     and c["metric"] == metric and c["method"] == method and c["fit"] == fit
                     and c["axis"] == "strip_rmse_cm"),
                    None,
                )  # fmt: skip
                xs = xf = np.linspace(0.0, x.max(), 50)
            if line and math.isfinite(line["slope"]):
                ax.plot(xs, line["intercept"] + line["slope"] * xf, "-", lw=1, color=color)
        bl = next(
            (b for b in intervals["budgets"] if b["world"] == world and b["metric"] == metric
             and b["target"] == "best_baseline_true_map"),
            None,
        )  # fmt: skip
        if bl:
            ax.axhline(bl["level"], ls="--", lw=1, color="grey", label=f"best baseline, {ref}")
        trivial = {"accuracy": info["always_positive"], "auc": 0.5,
                   "time_rmse_s": info["predict_mean_time_rmse_s"]}[metric]  # fmt: skip
        ax.axhline(trivial, ls=":", lw=1, color="k", label="always traversable / mean time")
        if on_ate:
            ax.set_xscale("log")
            ax.set_xlabel(f"ATE RMSE [m] (below {ATE_FLOOR_M} m drawn at it)")
        else:
            ax.set_xlabel("strip RMSE, offset removed [cm]")
        ax.set_ylabel(_METRIC_NAMES[metric])
        ax.grid(True, alpha=0.3)
        if k == 0:
            ax.legend(fontsize=7, loc="lower left")
    what = "the localization error" if on_ate else "the strips' height error"
    fig.suptitle(f"{world}: scores with 95 % intervals against {what}", fontsize=10)
    fig.subplots_adjust(top=0.86, wspace=0.32, bottom=0.16)
    return fig
