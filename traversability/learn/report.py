"""Scores, inference timing, the thesis figures and tables for traversability models.

- :func:`classification_metrics`: accuracy, balanced accuracy, ROC AUC, confusion matrix and
  the always-positive accuracy (the class balance; thesis Fig. 6.2's reference line).
- :func:`regression_metrics`: RMSE and MAE in seconds.
- :func:`time_inference`: strips per second of a torch model.
- :func:`write_report`: ``report.json``, ``report.md`` (a Markdown table) and the PNG figures
  (accuracy bars with the always-positive line as thesis Fig. 6.2; RMSE bars as Fig. 6.5;
  confusion matrices).
"""

from __future__ import annotations

import json
import math
import os
import time
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from locmap._io import atomic_write_text
from locmap.errors import InputError

__all__ = [
    "classification_metrics",
    "format_markdown",
    "jsonable",
    "merge_rows",
    "plot_accuracy_bars",
    "plot_confusion",
    "plot_rmse_bars",
    "regression_metrics",
    "time_inference",
    "write_report",
]


def classification_metrics(y_true, score, *, pred=None) -> dict:
    """Scores of a traversability classifier.

    Parameters
    ----------
    y_true : (N,) bool
        True = traversable.
    score : (N,) float
        Higher = more traversable (a probability, a logit difference or a decision value);
        used for the AUC.
    pred : (N,) bool, optional
        Hard predictions; default ``score > 0.5`` if all scores lie in [0, 1], else
        ``score > 0``.

    Returns
    -------
    dict
        ``accuracy``, ``balanced_accuracy``, ``auc`` (NaN when only one class is present),
        ``confusion`` [[TN, FP], [FN, TP]] (rows: true not/traversable), ``positive_rate``
        (the always-positive accuracy), ``n``.
    """
    from sklearn.metrics import balanced_accuracy_score, confusion_matrix, roc_auc_score

    y = np.asarray(y_true, bool).ravel()
    s = np.asarray(score, np.float64).ravel()
    if s.shape != y.shape:
        raise InputError(f"score: expected shape {y.shape}, got {s.shape}")
    if pred is None:
        pred = s > (0.5 if (s.min(initial=0) >= 0 and s.max(initial=0) <= 1) else 0.0)
    pred = np.asarray(pred, bool).ravel()
    if pred.shape != y.shape:
        raise InputError(f"pred: expected shape {y.shape}, got {pred.shape}")
    both = len(np.unique(y)) == 2
    cm = confusion_matrix(y, pred, labels=[False, True])
    return {
        "accuracy": float((pred == y).mean()) if len(y) else math.nan,
        "balanced_accuracy": float(balanced_accuracy_score(y, pred)) if both else math.nan,
        "auc": float(roc_auc_score(y, s)) if both else math.nan,
        "confusion": cm.astype(int).tolist(),
        "positive_rate": float(y.mean()) if len(y) else math.nan,
        "n": len(y),
    }


def regression_metrics(t_true, t_pred) -> dict:
    """RMSE and MAE (seconds) of predicted traversal times.

    Returns
    -------
    dict: ``rmse_s``, ``mae_s``, ``n`` and ``rmse_mean_s`` (the RMSE of always predicting
    the mean of ``t_true``, i.e. its standard deviation: a reference a model must beat).
    """
    t = np.asarray(t_true, np.float64).ravel()
    p = np.asarray(t_pred, np.float64).ravel()
    if t.shape != p.shape:
        raise InputError(f"t_pred: expected shape {t.shape}, got {p.shape}")
    if len(t) == 0:
        return {"rmse_s": math.nan, "mae_s": math.nan, "n": 0, "rmse_mean_s": math.nan}
    err = p - t
    return {
        "rmse_s": float(np.sqrt(np.mean(err**2))),
        "mae_s": float(np.mean(np.abs(err))),
        "n": len(t),
        "rmse_mean_s": float(np.std(t)),
    }


def time_inference(
    net,
    *,
    batch_size: int = 512,
    min_time_s: float = 2.0,
    repeats: int = 3,
    device: str = "cpu",
    optimize: bool = True,
    mirror_average: bool = False,
) -> dict:
    """Inference rate of a torch model on random strips (eval mode, ``torch.inference_mode``).

    Parameters
    ----------
    net : TraversabilityNet
    batch_size : int
    min_time_s : float
        Each repeat runs batches for at least this long; the best repeat is reported.
    repeats : int
    device : str
    optimize : bool
        Time :func:`traversability.learn.models.optimize_for_inference`'s copy (Conv-BN fused,
        channels-last) rather than the plain eval-mode net.
    mirror_average : bool
        Time what :func:`traversability.learn.scoring.predict` does with ``mirror_average``: each
        strip and its mirror image, two forward passes per strip.

    Returns
    -------
    dict: ``strips_per_s``, ``ms_per_strip``, ``batch_size``, ``threads``, ``optimized``,
    ``mirror_average``.
    """
    import torch

    from traversability.learn.models import optimize_for_inference

    model = optimize_for_inference(net) if optimize else net.eval()
    model = model.to(device)
    x = torch.randn(batch_size, getattr(net, "in_chans", 1), 170, 80, device=device)
    if optimize:
        x = x.contiguous(memory_format=torch.channels_last)
    xm = None  # the mirror images, made only when timed
    if mirror_average:
        xm = x.flip(-1).contiguous(memory_format=torch.channels_last) if optimize else x.flip(-1)
    best = 0.0

    def run():
        model(x)
        if mirror_average:
            model(xm)

    def sync():
        if device.startswith("cuda"):
            torch.cuda.synchronize()

    with torch.inference_mode():
        run()  # warm-up (allocations, kernel selection)
        sync()
        for _ in range(max(1, repeats)):
            n, t0 = 0, time.perf_counter()
            while True:
                run()
                sync()
                n += batch_size
                dt = time.perf_counter() - t0
                if dt >= min_time_s:
                    break
            best = max(best, n / dt)
    return {
        "strips_per_s": best,
        "ms_per_strip": 1000.0 / best,
        "batch_size": batch_size,
        "threads": torch.get_num_threads(),
        "optimized": bool(optimize),
        "mirror_average": bool(mirror_average),
    }


# ----------------------------------------------------------------------------------------
# Figures
# ----------------------------------------------------------------------------------------


def _label(row: dict) -> str:
    fit = row.get("fit")
    label = row["model"] + (f" ({fit})" if fit and fit != "trained" else "")
    if row.get("test_subset"):
        label += f" [n={row.get('n')}]"  # scored on a smaller test subset
    return label


def plot_accuracy_bars(rows: Sequence[dict], path, *, title: str | None = None) -> Path:
    """Accuracy per model with the always-positive line (thesis Fig. 6.2)."""
    from locmap.plots import new_figure, save_figure

    rows = [r for r in rows if r.get("task") == "classification"]
    fig = new_figure((max(6.0, 0.6 * len(rows) + 2), 4.5))
    ax = fig.add_subplot(1, 1, 1)
    acc = [100 * r["accuracy"] for r in rows]
    colors = ["tab:blue" if r.get("kind") == "cnn" else "tab:gray" for r in rows]
    ax.bar(range(len(rows)), acc, color=colors)
    if rows:
        pos = 100 * rows[0]["positive_rate"]
        ax.axhline(pos, color="tab:red", ls="--", lw=1.2, label=f"always positive ({pos:.2f} %)")
        ax.set_ylim(max(0.0, min([*acc, pos]) - 5), 100)
        ax.legend(loc="lower right", fontsize=8)
    for i, a in enumerate(acc):
        ax.text(i, a + 0.2, f"{a:.2f}", ha="center", va="bottom", fontsize=7)
    ax.set_xticks(range(len(rows)))
    ax.set_xticklabels([_label(r) for r in rows], rotation=40, ha="right", fontsize=8)
    ax.set_ylabel("test accuracy [%]")
    ax.set_title(title or "classification accuracy")
    ax.grid(True, axis="y", alpha=0.3)
    return save_figure(fig, path)


def plot_rmse_bars(rows: Sequence[dict], path, *, title: str | None = None) -> Path:
    """Time RMSE per model (thesis Fig. 6.5), with the predict-the-mean reference."""
    from locmap.plots import new_figure, save_figure

    rows = [r for r in rows if r.get("task") == "regression"]
    fig = new_figure((max(6.0, 0.6 * len(rows) + 2), 4.5))
    ax = fig.add_subplot(1, 1, 1)
    rmse = [r.get("rmse_s", math.nan) for r in rows]
    colors = ["tab:blue" if r.get("kind") == "cnn" else "tab:gray" for r in rows]
    ax.bar(range(len(rows)), rmse, color=colors)
    if rows and np.isfinite(rows[0].get("rmse_mean_s", np.nan)):
        ref = rows[0]["rmse_mean_s"]
        ax.axhline(ref, color="tab:red", ls="--", lw=1.2, label=f"predict the mean ({ref:.3f} s)")
        ax.legend(loc="best", fontsize=8)
    for i, v in enumerate(rmse):
        finite = v is not None and np.isfinite(v)
        label = f"{v:.3f}" if finite else UNDEFINED  # no successful test strip
        ax.text(i, v if finite else 0.0, label, ha="center", va="bottom", fontsize=7)
    ax.set_xticks(range(len(rows)))
    ax.set_xticklabels([_label(r) for r in rows], rotation=40, ha="right", fontsize=8)
    ax.set_ylabel("test RMSE [s]")
    ax.set_title(title or "time regression RMSE")
    ax.grid(True, axis="y", alpha=0.3)
    return save_figure(fig, path)


def plot_confusion(rows: Sequence[dict], path) -> Path:
    """Confusion matrices of the classifiers, one panel each."""
    from locmap.plots import new_figure, save_figure

    rows = [r for r in rows if r.get("task") == "classification" and "confusion" in r]
    cols = min(4, max(1, len(rows)))
    nrows = max(1, -(-len(rows) // cols))
    fig = new_figure((3.0 * cols, 2.8 * nrows))
    for i, r in enumerate(rows):
        ax = fig.add_subplot(nrows, cols, i + 1)
        cm = np.asarray(r["confusion"])
        ax.imshow(cm, cmap="Blues")
        for (a, b), v in np.ndenumerate(cm):
            ax.text(b, a, str(v), ha="center", va="center", fontsize=9)
        ax.set_xticks([0, 1], ["pred. no", "pred. yes"], fontsize=7)
        ax.set_yticks([0, 1], ["true no", "true yes"], fontsize=7)
        ax.set_title(_label(r), fontsize=8)
    fig.tight_layout()
    return save_figure(fig, path)


# ----------------------------------------------------------------------------------------
# Tables
# ----------------------------------------------------------------------------------------

_COLUMNS = [
    ("model", "model"),
    ("fit", "fit"),
    ("accuracy", "accuracy %"),
    ("balanced_accuracy", "bal. acc. %"),
    ("auc", "AUC"),
    ("rmse_s", "RMSE s"),
    ("mae_s", "MAE s"),
    ("flops", "MFLOPs"),
    ("params", "params"),
    ("strips_per_s", "strips/s"),
    ("n", "test n"),
]


#: What a table or a summary line shows for a score that is undefined (NaN): an AUC with one
#: class in the test part, an RMSE without a successful test strip. Never "nan".
UNDEFINED = "n/a"


def _fmt(key: str, v) -> str:
    if v is None:
        return ""  # not measured for this row (a classifier has no RMSE)
    if isinstance(v, (float, np.floating)) and not np.isfinite(v):
        return UNDEFINED
    if key in ("accuracy", "balanced_accuracy"):
        return f"{100 * v:.2f}"
    if key == "auc":
        return f"{v:.4f}"
    if key in ("rmse_s", "mae_s"):
        return f"{v:.3f}"
    if key == "flops":
        return f"{v / 1e6:.1f}"
    if key == "params":
        return f"{int(v):,}" if isinstance(v, (int, np.integer)) else ""
    if key == "strips_per_s":
        return f"{v:.0f}"
    if key == "n":
        return str(int(v))
    return str(v)


def merge_rows(rows: Sequence[dict]) -> list[dict]:
    """One row per (model, fit): classification and regression results side by side."""
    merged: dict[tuple, dict] = {}
    for r in rows:
        key = (r["model"], r.get("fit", "trained"))
        m = merged.setdefault(key, {"model": r["model"], "fit": r.get("fit", "trained")})
        for k, v in r.items():
            if k in ("task", "model", "fit"):
                continue
            if r.get("task") == "regression" and k in ("n", "strips_per_s", "params"):
                if k == "params" and not isinstance(v, (int, np.integer)):
                    continue
                m.setdefault(k, v)
                continue
            m[k] = v
    return list(merged.values())


def format_markdown(rows: Sequence[dict]) -> str:
    """A Markdown table of :func:`merge_rows`'s rows."""
    merged = merge_rows(rows)
    head = "| " + " | ".join(t for _, t in _COLUMNS) + " |"
    sep = "|" + "|".join("---" for _ in _COLUMNS) + "|"
    lines = [head, sep]
    for m in merged:
        lines.append("| " + " | ".join(_fmt(k, m.get(k)) for k, _ in _COLUMNS) + " |")
    return "\n".join(lines) + "\n"


def jsonable(obj):
    """``obj`` with numpy scalars as Python numbers and non-finite floats as None (for JSON)."""
    if isinstance(obj, dict):
        return {k: jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [jsonable(v) for v in obj]
    if isinstance(obj, np.generic):
        obj = obj.item()
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    return obj


def write_report(
    rows: Sequence[dict],
    out_dir: str | os.PathLike,
    *,
    meta: dict | None = None,
    outputs=None,
) -> dict[str, Path]:
    """Write ``report.json``, ``report.md`` and the figures into ``out_dir``.

    Parameters
    ----------
    rows : sequence of dict
        One per (model, fit, task), as :func:`traversability.learn.baselines.run_baselines` and
        :func:`traversability.learn.scoring.evaluate` make them.
    out_dir : path
    meta : dict, optional
        Stored under ``"meta"`` in the JSON (dataset, split, budgets).
    outputs : locmap.outputs.StagedOutputs, optional
        Write every file to a temporary of this staging (moved into place when its block
        succeeds) rather than straight into ``out_dir``.

    Returns
    -------
    dict of name -> path
        The final paths.
    """
    out = Path(out_dir)
    if outputs is None:
        out.mkdir(parents=True, exist_ok=True)

    def dest(name: str) -> Path:
        return out / name if outputs is None else outputs.file(out / name)

    text = json.dumps(jsonable({"meta": meta or {}, "rows": list(rows)}), indent=2) + "\n"
    atomic_write_text(dest("report.json"), text)
    atomic_write_text(dest("report.md"), format_markdown(rows))
    paths = {"json": out / "report.json", "markdown": out / "report.md"}
    figures = []
    if any(r.get("task") == "classification" for r in rows):
        figures += [("accuracy", plot_accuracy_bars), ("confusion", plot_confusion)]
    if any(r.get("task") == "regression" for r in rows):
        figures.append(("rmse", plot_rmse_bars))
    for name, plot in figures:
        plot(rows, dest(f"{name}.png"))
        paths[f"{name}_png"] = out / f"{name}.png"
    return paths
