"""A study's outputs: ``table.csv``, the summary table and the plots (:mod:`locmap.study.run`).

Plots (PNG, matplotlib Agg):

``accuracy_vs_ate.png`` / ``time_rmse_vs_ate.png``
    One panel per model and ordinary-fit baseline, one line per localizer family.
``map_error_vs_ate.png``
    Height-map RMSE, bias and strip RMSE against ATE.
``trajectories_<world>.png``
    Every localizer's trajectory (first seed) over the world's true terrain.
``strip_views_<world>.png``
    One test strip as seen through the true map and each localizer's map.
"""

from __future__ import annotations

import csv
import io
import math
import os
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from locmap._io import atomic_write_text
from locmap.plots import new_figure, save_figure

__all__ = ["mean_over_seeds", "read_csv", "summary_markdown", "write_csv", "write_plots"]


def write_csv(path: str | os.PathLike, rows: Sequence[dict], columns=None) -> Path:
    """Write rows as CSV atomically; floats with 6 significant digits, None/NaN as empty."""
    cols = list(columns) if columns is not None else _columns(rows)
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(cols)
    for r in rows:
        w.writerow([_cell(r.get(c)) for c in cols])
    atomic_write_text(path, buf.getvalue())
    return Path(path)


def read_csv(path: str | os.PathLike) -> list[dict]:
    """Rows of a table written by :func:`write_csv` (numbers as float, empty as NaN)."""
    with open(path, newline="") as fh:
        rows = list(csv.DictReader(fh))
    out = []
    for r in rows:
        out.append({k: _parse(v) for k, v in r.items()})
    return out


def _parse(v: str):
    if v == "":
        return math.nan
    try:
        return float(v)
    except ValueError:
        return v


def _columns(rows: Sequence[dict]) -> list[str]:
    cols: list[str] = []
    for r in rows:
        cols += [k for k in r if k not in cols]
    return cols


def _cell(v) -> str:
    if v is None:
        return ""
    if isinstance(v, (bool, np.bool_)):
        return str(bool(v))
    if isinstance(v, (float, np.floating)):
        return "" if not math.isfinite(float(v)) else f"{float(v):.6g}"
    return str(v)


def _num(v) -> float:
    try:
        f = float(v)
    except (TypeError, ValueError):
        return math.nan
    return f


def mean_over_seeds(rows: Sequence[dict], keys: Sequence[str]) -> list[dict]:
    """Average ``keys`` over the seeds of each (world, localizer, method, fit), keeping order.

    Adds ``n_seeds`` and, when there is more than one seed, ``<key>_std``.
    """
    groups: dict[tuple, list[dict]] = {}
    for r in rows:
        groups.setdefault((r["world"], r["localizer"], r["method"], r["fit"]), []).append(r)
    out = []
    for (world, loc, method, fit), rs in groups.items():
        m = {
            "world": world,
            "localizer": loc,
            "family": rs[0]["family"],
            "method": method,
            "kind": rs[0]["kind"],
            "fit": fit,
            "n_seeds": len(rs),
        }
        for k in keys:
            vals = np.array([_num(r.get(k)) for r in rs], float)
            ok = vals[np.isfinite(vals)]
            m[k] = float(ok.mean()) if ok.size else math.nan
            if len(rs) > 1:
                m[f"{k}_std"] = float(ok.std(ddof=1)) if ok.size > 1 else math.nan
        out.append(m)
    return out


_LOC_KEYS = (
    "ate_rmse_m",
    "ate_3d_rmse_m",
    "z_rmse_m",
    "map_rmse_m",
    "map_bias_m",
    "coverage",
    "strip_rmse_m",
)
_MODEL_KEYS = ("accuracy", "balanced_accuracy", "auc", "time_rmse_s")


def summary_markdown(rows: Sequence[dict], config) -> str:
    """The study's summary: one line per (world, localizer), means over the seeds.

    Columns: ATE (planar), the 3-D ATE and the height RMSE of the poses the map was built
    with, map RMSE / bias (cm), coverage, the strip
    RMSE against the true map's strips (each strip's mean offset removed), then accuracy /
    balanced accuracy / AUC / time RMSE of each CNN, and the best ordinary-fit baseline's
    accuracy and time RMSE (which one).
    """
    keys = (*_LOC_KEYS, *_MODEL_KEYS)
    mean = mean_over_seeds(rows, keys)
    cnns = [m.name() for m in config.models]
    head = ["world", "localizer", "ATE [m]", "3-D ATE [m]", "z RMSE [m]"]
    head += ["map RMSE [cm]", "map bias [cm]"]
    head += ["coverage", "strip RMSE [cm]"]
    for c in cnns:
        head += [f"{c} acc", f"{c} bal-acc", f"{c} AUC", f"{c} time RMSE [s]"]
    has_bl = any(m["kind"] == "baseline" for m in mean)
    if has_bl:
        head += ["best baseline acc", "best baseline time RMSE [s]"]
    lines = ["| " + " | ".join(head) + " |", "|" + "|".join("---" for _ in head) + "|"]
    order: list[tuple] = []
    for m in mean:
        if (m["world"], m["localizer"]) not in order:
            order.append((m["world"], m["localizer"]))
    n_seeds = max((m["n_seeds"] for m in mean), default=1)

    def pm(m, k, scale=1.0, digits=3):
        v = m.get(k, math.nan)
        if not math.isfinite(_num(v)):
            return "-"
        s = f"{scale * v:.{digits}f}"
        sd = m.get(f"{k}_std")
        if n_seeds > 1 and sd is not None and math.isfinite(sd):
            s += f" ± {scale * sd:.{digits}f}"
        return s

    for world, loc in order:
        ms = [m for m in mean if m["world"] == world and m["localizer"] == loc]
        first = ms[0]
        cells = [
            world,
            loc,
            pm(first, "ate_rmse_m"),
            pm(first, "ate_3d_rmse_m"),
            pm(first, "z_rmse_m"),
            pm(first, "map_rmse_m", 100, 1),
            pm(first, "map_bias_m", 100, 1),
            pm(first, "coverage", 1, 2),
            pm(first, "strip_rmse_m", 100, 1),
        ]
        for c in cnns:
            m = next((x for x in ms if x["method"] == c and x["kind"] == "cnn"), {})
            cells += [
                pm(m, "accuracy", 100, 1),
                pm(m, "balanced_accuracy", 100, 1),
                pm(m, "auc", 1, 3),
                pm(m, "time_rmse_s", 1, 3),
            ]
        if has_bl:
            bl = [x for x in ms if x["kind"] == "baseline" and x["fit"] == "ordinary"]
            acc = [x for x in bl if math.isfinite(_num(x.get("accuracy")))]
            best = max(acc, key=lambda x: x["accuracy"], default=None)
            cells.append(f"{pm(best, 'accuracy', 100, 1)} ({best['method']})" if best else "-")
            rm = [x for x in bl if math.isfinite(_num(x.get("time_rmse_s")))]
            best_t = min(rm, key=lambda x: x["time_rmse_s"], default=None)
            cells.append(
                f"{pm(best_t, 'time_rmse_s', 1, 3)} ({best_t['method']})" if best_t else "-"
            )
        lines.append("| " + " | ".join(cells) + " |")
    note = f"\n\nMeans over {n_seeds} seed(s)" + (" (± sample std)." if n_seeds > 1 else ".")
    for world in dict.fromkeys(w for w, _ in order):
        ref = [r for r in rows if r["world"] == world]
        pos = [_num(r.get("positive_rate")) for r in ref]
        n = [_num(r.get("n_test")) for r in ref]
        tm = [_num(r.get("time_rmse_mean_s")) for r in ref]
        pos, n, tm = (np.nanmean(v) if np.isfinite(v).any() else math.nan for v in (pos, n, tm))
        if math.isfinite(pos):
            note += (
                f" {world}: {n:.0f} test strips, {100 * pos:.1f} % traversable (the accuracy of "
                f"always answering 'traversable')"
                + (
                    f"; predicting the mean time gives {tm:.3f} s RMSE."
                    if math.isfinite(tm)
                    else "."
                )
            )
    return "\n".join(lines) + note


# ---------------------------------------------------------------------------------- plots


def _family_lines(ax, points: list[tuple[str, float, float]], colors: dict) -> None:
    """One line (sorted by x) per family of ``(family, x, y)`` points."""
    fams: dict[str, list[tuple[float, float]]] = {}
    for fam, x, y in points:
        if math.isfinite(x) and math.isfinite(y):
            fams.setdefault(fam, []).append((x, y))
    for fam, pts in fams.items():
        pts.sort()
        xs, ys = zip(*pts, strict=True)
        ax.plot(xs, ys, "o-", ms=5, lw=1.4, color=colors.get(fam), label=fam)


def _colors(families: Sequence[str]) -> dict:
    from matplotlib import colormaps

    cmap = colormaps["tab10"]
    return {f: cmap(i % 10) for i, f in enumerate(families)}


def _xscale(ax, xs) -> None:
    x = np.asarray([v for v in xs if math.isfinite(v) and v > 0])
    if x.size and x.max() / max(x.min(), 1e-9) > 30:
        ax.set_xscale("symlog", linthresh=max(float(x.min()), 1e-3))


def _methods(rows, config) -> list[tuple[str, str]]:
    out: list[tuple[str, str]] = []
    for r in rows:
        if r["kind"] == "cnn" or r["fit"] == "ordinary":
            key = (r["method"], r["fit"])
            if key not in out:
                out.append(key)
    return out


def plot_metric_vs_ate(path, rows: Sequence[dict], config, metric: str, ylabel: str) -> Path:
    """One panel per model (and ordinary baseline): ``metric`` against ATE, per family."""
    mean = mean_over_seeds(rows, ("ate_rmse_m", metric))
    methods = _methods(rows, config)
    worlds = list(dict.fromkeys(r["world"] for r in rows))
    families = list(dict.fromkeys(r["family"] for r in rows))
    colors = _colors(families)
    n = max(len(methods), 1)
    cols = min(3, n)
    nrows = (n + cols - 1) // cols
    fig = new_figure((4.4 * cols, 3.4 * nrows * len(worlds)))
    k = 0
    for world in worlds:
        for method, fit in methods:
            k += 1
            ax = fig.add_subplot(nrows * len(worlds), cols, k)
            pts = [
                (m["family"], m["ate_rmse_m"], _num(m.get(metric)))
                for m in mean
                if m["world"] == world and m["method"] == method and m["fit"] == fit
            ]
            _family_lines(ax, pts, colors)
            _xscale(ax, [p[1] for p in pts])
            title = method if fit == "trained" else f"{method} ({fit})"
            ax.set_title(f"{title} - {world}" if len(worlds) > 1 else title, fontsize=9)
            ax.set_xlabel("ATE RMSE [m]")
            ax.set_ylabel(ylabel)
            ax.grid(True, alpha=0.3)
        k += (cols - len(methods) % cols) % cols
    handles, labels = [], []
    for ax in fig.axes:
        for h, lab in zip(*ax.get_legend_handles_labels(), strict=True):
            if lab not in labels:
                handles.append(h)
                labels.append(lab)
    if handles:
        fig.legend(handles, labels, loc="upper center", ncol=min(6, len(labels)), fontsize=8)
    fig.subplots_adjust(top=0.9 if nrows * len(worlds) > 1 else 0.8, hspace=0.55, wspace=0.3)
    return save_figure(fig, path)


def plot_map_error_vs_ate(path, rows: Sequence[dict]) -> Path:
    """Map RMSE, map bias and strip RMSE (cm) against ATE, lines per localizer family.

    The strip RMSE (each strip's mean offset removed, :func:`locmap.study.stages.strip_errors`)
    is what a traversability model sees of the map error.
    """
    first = {}
    for r in rows:  # the localizer-level numbers repeat on every method row
        first.setdefault((r["world"], r["seed"], r["localizer"]), r)
    base = list(first.values())
    keys = ("ate_rmse_m", "map_rmse_m", "map_bias_m", "strip_rmse_m")
    mean = mean_over_seeds([{**r, "method": "-", "fit": "-", "kind": "-"} for r in base], keys)
    families = list(dict.fromkeys(m["family"] for m in mean))
    colors = _colors(families)
    panels = [
        ("map_rmse_m", "height-map RMSE [cm]"),
        ("map_bias_m", "height-map bias [cm]"),
        ("strip_rmse_m", "strip RMSE, offset removed [cm]"),
    ]
    fig = new_figure((15.0, 4.2))
    for i, (key, label) in enumerate(panels):
        ax = fig.add_subplot(1, len(panels), i + 1)
        pts = [(m["family"], m["ate_rmse_m"], 100 * _num(m.get(key))) for m in mean]
        _family_lines(ax, pts, colors)
        for m in mean:
            ax.annotate(
                m["localizer"],
                (m["ate_rmse_m"], 100 * _num(m.get(key))),
                fontsize=6,
                alpha=0.7,
                xytext=(3, 3),
                textcoords="offset points",
            )
        _xscale(ax, [p[1] for p in pts])
        ax.set_xlabel("ATE RMSE [m]")
        ax.set_ylabel(label)
        ax.grid(True, alpha=0.3)
        if i == 0:
            ax.legend(fontsize=7)
    fig.suptitle("localization error -> map error")
    return save_figure(fig, path)


def plot_study_trajectories(path, world: str, truth_map, trajectories: dict, truth) -> Path:
    """Trajectories over the true terrain (shaded heights)."""
    fig = new_figure((7.5, 7.0))
    ax = fig.add_subplot(1, 1, 1)
    hm = truth_map
    step = max(1, math.ceil(max(hm.shape) / 800))
    z = hm.z[::step, ::step]
    x0, x1, y0, y1 = hm.extent
    im = ax.imshow(z, origin="lower", extent=(x0, x1, y0, y1), cmap="gray", alpha=0.85)
    fig.colorbar(im, ax=ax, label="terrain height [m]", shrink=0.7)
    if truth is not None:
        ax.plot(truth.xyz[:, 0], truth.xyz[:, 1], "k-", lw=2.0, label="truth")
    from matplotlib import colormaps

    cmap = colormaps["tab10"]
    for i, (label, traj) in enumerate(trajectories.items()):
        ax.plot(traj.xyz[:, 0], traj.xyz[:, 1], "-", lw=1.0, color=cmap(i % 10), label=label)
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_aspect("equal")
    ax.set_title(f"{world}: trajectories over the true terrain", fontsize=10)
    ax.legend(fontsize=7, loc="upper right")
    return save_figure(fig, path)


def plot_strip_views(path, world: str, strips: dict, trial: dict) -> Path:
    """One strip (170 x 80 cells) as cut from each map; NaN = unknown."""
    n = len(strips)
    cols = min(n, 6)
    nrows = (n + cols - 1) // cols
    fig = new_figure((1.9 * cols + 1.0, 4.6 * nrows))
    vals = np.concatenate([s[np.isfinite(s)].ravel() for s in strips.values()] or [np.zeros(1)])
    vmin, vmax = (float(np.percentile(vals, 1)), float(np.percentile(vals, 99)))
    im = None
    for i, (label, s) in enumerate(strips.items()):
        ax = fig.add_subplot(nrows, cols, i + 1)
        im = ax.imshow(s, origin="lower", cmap="terrain", vmin=vmin, vmax=vmax, aspect="equal")
        ax.set_title(label, fontsize=7)
        ax.set_xticks([])
        ax.set_yticks([])
    if im is not None:
        fig.colorbar(im, ax=fig.axes, label="height [m]", shrink=0.6)
    outcome = "success" if trial.get("success") else f"failure ({trial.get('fail_type')})"
    fig.suptitle(
        f"{world}, trial {trial.get('trial_id')}: {outcome}; rows from the back edge",
        fontsize=9,
    )
    return save_figure(fig, path)


def write_plots(out: Path, rows: list[dict], outcomes: list[dict], worlds_info: dict, config):
    """Every plot of a study; returns name -> path."""
    from locmap.heightmap import HeightMap
    from locmap.sensorlog import read_sensorlog
    from locmap.trajectory import read_tum

    plots: dict[str, Path] = {}
    if not rows:
        return plots
    if any(math.isfinite(_num(r.get("accuracy"))) for r in rows):
        plots["accuracy_vs_ate"] = plot_metric_vs_ate(
            out / "accuracy_vs_ate.png", rows, config, "accuracy", "accuracy"
        )
    if any(math.isfinite(_num(r.get("time_rmse_s"))) for r in rows):
        plots["time_rmse_vs_ate"] = plot_metric_vs_ate(
            out / "time_rmse_vs_ate.png", rows, config, "time_rmse_s", "time RMSE [s]"
        )
    plots["map_error_vs_ate"] = plot_map_error_vs_ate(out / "map_error_vs_ate.png", rows)
    for world, info in worlds_info.items():
        tag = world.replace("/", "_").replace(".toml", "")
        truth_map = HeightMap.load(Path(info["truth"]) / "truth.npz")
        mine = [o for o in outcomes if o["rows"] and o["rows"][0]["world"] == world]
        seed0 = config.seeds[0]
        trajs = {}
        for o in mine:
            r = o["rows"][0]
            if o["trajectory"] and r["seed"] == seed0 and r["localizer"] != "ground-truth":
                trajs[r["localizer"]] = read_tum(o["trajectory"])
        explore_dir = info["explore"].get(seed0)
        truth_traj = None
        if explore_dir is not None:
            truth_traj = read_sensorlog(Path(explore_dir) / "log.h5", frames=False)
            truth_traj = truth_traj.truth_trajectory()
        if trajs or truth_traj is not None:
            plots[f"trajectories_{tag}"] = plot_study_trajectories(
                out / f"trajectories_{tag}.png", world, truth_map, trajs, truth_traj
            )
        views = _strip_views(mine, seed0, Path(info["truth_strips"]) / "strips.h5")
        if views is not None:
            strips, trial = views
            plots[f"strip_views_{tag}"] = plot_strip_views(
                out / f"strip_views_{tag}.png", world, strips, trial
            )
    return plots


def _strip_views(outcomes: list[dict], seed: int, truth_strips: Path):
    """The same strip from the true map and each map of one seed.

    The failed trial whose strip is most known in the maps (a failure shows the obstacle),
    else the first trial.
    """
    from locmap.study.config import TRUE_MAP
    from traversability.data.dataset_io import read_strip_dataset, read_strip_rows
    from traversability.data.geometry import count_unknown

    mine = [o for o in outcomes if o["rows"] and o["rows"][0]["seed"] == seed]
    truth = read_strip_dataset(truth_strips)
    if len(truth) == 0:
        return None
    # per map: its strips' trial ids and unknown-cell counts, from the strips stage's
    # coverage file (a map's strips are read only where an older stage did not keep them)
    maps = {TRUE_MAP: (truth_strips, truth.trial_id, count_unknown(truth.strips), truth)}
    for o in mine:
        label = o["rows"][0]["localizer"]
        if label != TRUE_MAP:
            maps[label] = _ids_and_unknown(Path(o["strips"]))
    unknown = np.zeros(len(truth))
    for _path, _ids, cells, _ds in maps.values():
        unknown += cells
    fails = np.flatnonzero(~truth.success)
    pool = fails if fails.size else np.arange(len(truth))
    i = int(pool[np.argmin(unknown[pool])])
    tid = int(truth.trial_id[i])
    strips = {}
    for label, (path, ids, _cells, ds) in maps.items():
        j = np.flatnonzero(ids == tid)
        if j.size:
            strips[label] = ds.strips[int(j[0])] if ds is not None else (
                read_strip_rows(path, [int(j[0])])[0])  # fmt: skip
    trial = {
        "trial_id": tid,
        "success": bool(truth.success[i]),
        "fail_type": _fail_name(truth.fail_type[i]),
    }
    return strips, trial


def _ids_and_unknown(strips_h5: Path) -> tuple:
    """``(path, trial ids, unknown cells per strip, the dataset or None)`` of a map's strips.

    From the strips stage's ``coverage.npz`` when it has ``unknown_cells`` (the dataset is
    then not read: None); else from the strips themselves.
    """
    from locmap.study.stages import COVERAGE_FILE
    from traversability.data.dataset_io import read_strip_dataset
    from traversability.data.geometry import count_unknown

    cov = strips_h5.parent / COVERAGE_FILE
    if cov.exists():
        with np.load(cov, allow_pickle=False) as z:
            if "unknown_cells" in z.files:
                return strips_h5, z["trial_id"], z["unknown_cells"], None
    ds = read_strip_dataset(strips_h5)
    return strips_h5, ds.trial_id, count_unknown(ds.strips), ds


def _fail_name(v) -> str:
    from traversability.data.dataset import FAIL_TYPES

    if isinstance(v, (int, np.integer)) and 0 <= int(v) < len(FAIL_TYPES):
        return FAIL_TYPES[int(v)]
    return str(v)


# ----------------------------------------------------------------------- the intervals

_METRIC_NAMES = {"accuracy": "accuracy", "auc": "AUC", "time_rmse_s": "time RMSE [s]"}


def _ci(r: dict, k: str, scale: float = 1.0, digits: int = 3) -> str:
    v, lo, hi = (_num(r.get(k + s)) for s in ("", "_low", "_high"))
    if not math.isfinite(v):
        return "-"
    if not (math.isfinite(lo) and math.isfinite(hi)):
        return f"{scale * v:.{digits}f}"
    return f"{scale * v:.{digits}f} [{scale * lo:.{digits}f}, {scale * hi:.{digits}f}]"


def _budget_text(b: dict) -> str:
    def m(v):
        return "never" if v == math.inf else ("-" if not math.isfinite(v) else f"{v:.2f}")

    s = f"{m(b['budget_m'])} m [{m(b['budget_low_m'])}, {m(b['budget_high_m'])}]"
    return s + (" (extrapolated)" if b.get("extrapolated") else "")


def intervals_markdown(intervals: dict, config) -> str:
    """The summary's second part: scores with 95 % intervals, gaps, budgets, headlines.

    One table per world: per map its ATE, the CNN's accuracy, AUC and time RMSE with their
    intervals (on all test strips and on the covered ones), the gap to the best ordinary
    baseline with its paired interval; then the budgets and the Spearman correlations.
    """
    rows, gaps = intervals.get("rows", []), intervals.get("gaps", [])
    out = []
    for world, info in intervals.get("worlds", {}).items():
        cnn_rows = [r for r in rows if r["world"] == world and r["kind"] == "cnn"]
        cnns = list(dict.fromkeys(r["method"] for r in cnn_rows))
        head = ["map", "ATE [m]"]
        for c in cnns:
            head += [f"{c} accuracy [%]", f"{c} AUC", f"{c} time RMSE [s]"]
            head += [f"{c} AUC (covered strips)", "gap acc [pts]", "gap AUC", "time RMSE ratio"]
        lines = [
            f"### {world}: 95 % intervals (bootstrap over test strips and seeds, "
            f"{config.n_boot} replicates)",
            "",
            "| " + " | ".join(head) + " |",
            "|" + "|".join("---" for _ in head) + "|",
        ]
        maps = list(dict.fromkeys(r["localizer"] for r in rows if r["world"] == world))
        for loc in maps:
            cells = [loc]
            first = next(r for r in rows if r["world"] == world and r["localizer"] == loc)
            cells.append(f"{first['ate_rmse_m']:.3f}")
            for c in cnns:
                r = next((x for x in cnn_rows if x["localizer"] == loc and x["method"] == c), {})
                cov = _ci(r, "auc_covered")
                if r:
                    cov += f" (n {r['n_covered']:.0f})"
                cells += [_ci(r, "accuracy", 100, 1), _ci(r, "auc"), _ci(r, "time_rmse_s"), cov]
                for metric, key, scale, digits in (
                    ("accuracy", "gap", 100, 1),
                    ("auc", "gap", 1, 3),
                    ("time_rmse_s", "ratio", 1, 2),
                ):
                    g = next(
                        (g for g in gaps if g["world"] == world and g["localizer"] == loc
                         and g["metric"] == metric and g["model"] == c),
                        None,
                    )  # fmt: skip
                    cells.append(
                        f"{_ci(g, key, scale, digits)} ({g['best_baseline']})" if g else "-"
                    )
            lines.append("| " + " | ".join(cells) + " |")
        lines.append("")
        lines.append(
            f"{info['n_test']} test strips, {100 * info['always_positive']:.1f} % traversable "
            f"(always traversable scores that accuracy, AUC 0.5); predicting the mean time: "
            f"{info['predict_mean_time_rmse_s']:.3f} s RMSE. Gap: CNN minus the best ordinary-fit "
            f"baseline of the same map (chosen on the test part, so the gap is conservative); "
            f"time RMSE ratio: baseline / CNN. Covered strips: at least "
            f"{100 * config.coverage_threshold:.0f} % of their cells measured, not hole-filled."
        )
        spear = {k: v for k, v in info.items() if k.startswith("spearman_")}
        if spear:
            lines.append(
                "Spearman correlation with the ATE over the maps: "
                + ", ".join(f"{k[9:].replace('_vs_ate', '')} {v:+.2f}" for k, v in spear.items())
                + "."
            )
        bud = [b for b in intervals.get("budgets", []) if b["world"] == world]
        if bud:
            lines += [
                "",
                "Localization budget (the ATE at which the fitted score reaches the level):",
                "",
            ]
            for b in bud:
                target = {
                    "best_baseline_true_map": f"the best baseline's {info['reference']} level",
                    "best_baseline_ground_truth_map": "the best baseline's ground-truth-map level",
                }.get(b["target"], "the trivial level") + f" {b['level']:.3f}"
                lines.append(
                    f"- {b['method']} ({b['fit']}), {_METRIC_NAMES[b['metric']]} to {target}: "
                    f"{_budget_text(b)}"
                )
        cur = [c for c in intervals.get("curves", []) if c["world"] == world]
        if cur:
            lines += [
                "",
                "Each score as a line against each error (slope per unit of the axis, with its "
                "interval; Spearman over the maps):",
                "",
                "| method | score | per log10 ATE [m] | per cm of map RMSE "
                "| per cm of strip RMSE |",
                "|---|---|---|---|---|",
            ]
            for method, fit, metric in dict.fromkeys((c["method"], c["fit"], c["metric"])
                                                     for c in cur):  # fmt: skip
                cells = [f"{method} ({fit})", _METRIC_NAMES[metric]]
                for axis in ("log10_ate_m", "map_rmse_cm", "strip_rmse_cm"):
                    c = next((c for c in cur if (c["method"], c["fit"], c["metric"], c["axis"])
                              == (method, fit, metric, axis)), None)  # fmt: skip
                    finite = c and math.isfinite(c["spearman"])
                    rho = f", rho {c['spearman']:+.2f}" if finite else ""
                    cells.append(_ci(c, "slope", 1, 4) + rho if c else "-")
                lines.append("| " + " | ".join(cells) + " |")
        mg = [g for g in intervals.get("model_gaps", []) if g["world"] == world]
        if mg:
            lines += [
                "",
                "Each further CNN minus the first on the same map (paired; > 0: better):",
                "",
            ]
            lines += ["| map | model | against | accuracy [pts] | AUC | time RMSE [s] |",
                      "|---|---|---|---|---|---|"]  # fmt: skip
            pairs = list(dict.fromkeys((g["localizer"], g["model"], g["against"]) for g in mg))
            for loc, model, against in pairs:
                cells = [loc, model, against]
                for metric, scale, digits in (("accuracy", 100, 1), ("auc", 1, 3),
                                              ("time_rmse_s", 1, 3)):  # fmt: skip
                    g = next((g for g in mg if (g["localizer"], g["model"], g["metric"])
                              == (loc, model, metric)), None)  # fmt: skip
                    cells.append(_ci(g, "gap", scale, digits) if g else "-")
                lines.append("| " + " | ".join(cells) + " |")
        lines += ["", f"**{info['headline']}**", ""]
        out.append("\n".join(lines))
    return "\n".join(out)
