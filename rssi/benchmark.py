"""The RSSI benchmark: accuracy, regression error, training time and convergence of every method.

One run scores, on one data set, BP, ELM, FPG (PSO-GSA), EP-FPG and scikit-learn's kNN
(standardised inputs) and random forest:

- classification accuracy, stratified k-fold (rooms for UCI Wi-Fi, location cells for BLE);
- regression error where the data has positions (BLE, synthetic): the mean squared
  Euclidean error in grid cells, k-fold and under the EP-FPG authors' protocol (a 50/50
  split within each location cell);
- training time per fold;
- convergence (thesis Figs. 4.7 and 4.8): every network is fitted with the test fold as
  ``eval_set``, so its test accuracy after each iteration is recorded without touching
  training; the curves averaged over the folds are plotted against iterations and against
  fitness evaluations, and the evaluations EP-FPG and FPG need to reach BP's final accuracy
  are reported.

:func:`run_benchmark` returns the rows (one dict per result, JSON-ready) and writes the PNGs;
``locmap bench rssi`` prints them.
"""

from __future__ import annotations

import os
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from locmap.errors import ConfigError, InputError
from rssi.datasets import RSSIDataset, read_dataset
from rssi.methods import RSSI_METHODS, method_names

__all__ = [
    "BenchConfig",
    "bench_methods",
    "cell_split",
    "check_benchmark_data",
    "format_table",
    "run_benchmark",
]


def _bench_table() -> dict[str, str]:
    """Benchmark name -> registered method, in the registry's order."""
    return {RSSI_METHODS.metadata(m)["bench"]: m for m in method_names("bench")}


def bench_methods() -> tuple[str, ...]:
    """Names of the benchmarked methods (:data:`~rssi.methods.RSSI_METHODS`), in order."""
    return tuple(_bench_table())


def _meta(method: str) -> dict:
    """Registry metadata of the benchmark's method ``method``."""
    table = _bench_table()
    if method not in table:
        raise ConfigError(f"unknown method {method!r}")
    return RSSI_METHODS.metadata(table[method])


def _is_network(method: str) -> bool:
    return _meta(method)["family"] == "network"


def _networks() -> tuple[str, ...]:
    return tuple(m for m in bench_methods() if _is_network(m))


@dataclass
class BenchConfig:
    """Settings of a benchmark run (the defaults are the full benchmark).

    Attributes
    ----------
    folds : int
        k of the (stratified) k-fold cross-validation, >= 2; every class needs at least k
        samples (:func:`check_benchmark_data`: no silent fallback to fewer folds).
    seed : int
        Fixes the folds and every estimator's random_state.
    methods : tuple of str
        Subset of :func:`bench_methods` (``bp, elm, fpg, epfpg, knn, rf``); default all.
    fill_dbm : float
        Replaces "not heard" before training.
    n_particles : int
        FPG / EP-FPG swarm size.
    max_iter : int
        FPG / EP-FPG iterations.
    n_hidden : int
        Hidden neurons of the BP and FPG networks (FPG's default, the authors' 20).
    epfpg_hidden, epfpg_iter : int or None
        EP-FPG's hidden neurons and iterations; None: EP-FPG's own defaults (10 tanh units,
        3000 iterations; see :mod:`rssi.epfpg`), which differ from FPG's.
    elm_hidden : int
        Hidden neurons of the stand-alone ELM.
    bp_epochs : int
    rf_trees : int
    regression : bool
        Also run the regression benchmark when the data has positions.
    """

    folds: int = 10
    seed: int = 0
    methods: tuple[str, ...] = field(default_factory=bench_methods)
    fill_dbm: float = -100.0
    n_particles: int = 200
    max_iter: int = 500
    n_hidden: int = 20
    epfpg_hidden: int | None = None
    epfpg_iter: int | None = None
    elm_hidden: int = 100
    bp_epochs: int = 300
    rf_trees: int = 200
    regression: bool = True

    def validate(self) -> None:
        """Check the settings and every method's estimator; raise ConfigError naming the bad one.

        The estimators are built (not fitted) with the benchmark's parameters and their
        parameter checks run, so that a bad combination (EP-FPG's ELM seeds in a too small
        swarm) fails before the first method trains.
        """
        from locmap.outputs import check_seed
        from rssi.methods import validate_estimator

        known = bench_methods()
        methods = () if isinstance(self.methods, str) else tuple(self.methods)
        bad = [m for m in methods if m not in known]
        if bad or not methods:
            raise ConfigError(f"methods: unknown {bad}; choose from {', '.join(known)}")
        for name, low in _INT_FIELDS:
            _check_int_field(name, getattr(self, name), low)
        for name in ("epfpg_hidden", "epfpg_iter"):
            v = getattr(self, name)
            if v is not None:
                _check_int_field(name, v, 1, " or None")
        check_seed(self.seed, name="seed")
        v = self.fill_dbm
        if (
            isinstance(v, bool)
            or not isinstance(v, int | float | np.floating)
            or not np.isfinite(v)
        ):
            raise ConfigError(f"fill_dbm: expected a finite number (dBm), got {v!r}")
        if not isinstance(self.regression, bool | np.bool_):
            raise ConfigError(f"regression: expected True or False, got {self.regression!r}")
        for method in methods:
            for task in ("classification", "regression"):
                if _meta(method)["classifier" if task == "classification" else "regressor"]:
                    try:
                        validate_estimator(_make(method, task, self, int(self.seed)))
                    except ConfigError as exc:
                        raise ConfigError(f"{method}: {exc}") from None


#: Integer settings of :class:`BenchConfig` and their smallest values.
_INT_FIELDS = (
    ("folds", 2),
    ("n_particles", 2),
    ("max_iter", 1),
    ("n_hidden", 1),
    ("elm_hidden", 1),
    ("bp_epochs", 1),
    ("rf_trees", 1),
)


def _check_int_field(name: str, v, low: int, extra: str = "") -> None:
    if isinstance(v, bool) or not isinstance(v, int | np.integer) or v < low:
        raise ConfigError(f"{name}: expected an integer >= {low}{extra}, got {v!r}")


def _make(method: str, task: str, cfg: BenchConfig, seed: int):
    """The unfitted estimator of ``method`` for ``task``, as its registry entry builds it."""
    from locmap.registry import resolve_reference

    meta = _meta(method)
    clf = task == "classification"
    ref = meta["classifier" if clf else "regressor"]
    if ref is None:
        raise ConfigError(f"method {method!r} has no {task} estimator")
    return resolve_reference(ref)(**meta["bench_params"](cfg, seed, clf))


def cell_split(labels, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """The EP-FPG authors' protocol: half of each location cell's samples for training.

    Cells with an odd count give the extra sample to training (a single-sample cell goes
    to training only).

    Returns
    -------
    train, test : (M,) int64 index arrays
    """
    rng = np.random.default_rng(seed)
    labels = np.asarray(labels)
    train, test = [], []
    for cell in np.unique(labels):
        idx = rng.permutation(np.flatnonzero(labels == cell))
        k = (len(idx) + 1) // 2
        train.append(idx[:k])
        test.append(idx[k:])
    return np.sort(np.concatenate(train)), np.sort(np.concatenate(test))


def _sq_euclid(pred: np.ndarray, true: np.ndarray) -> float:
    return float(np.mean(np.sum((np.asarray(pred).reshape(true.shape) - true) ** 2, axis=1)))


def _fit_score(est, method, task, X, y, tr, te):
    network = _is_network(method)
    t0 = time.perf_counter()
    if network:
        est.fit(X[tr], y[tr], eval_set=(X[te], y[te]))
    else:
        est.fit(X[tr], y[tr])
    fit_s = time.perf_counter() - t0
    pred = est.predict(X[te])
    if task == "classification":
        score = float(np.mean(pred == y[te]))
    else:
        score = _sq_euclid(pred, y[te])
    curves = None
    if network:
        curves = {
            "validation": np.asarray(est.validation_curve_, dtype=float),
            "train": np.asarray(est.train_curve_, dtype=float),
            "n_evals": np.asarray(est.n_evals_curve_, dtype=float),
            "loss": np.asarray(est.loss_curve_, dtype=float),
        }
    return score, fit_s, curves


def _splits(task: str, y, folds: int, seed: int):
    """Stratified k-fold (classification) or k-fold splits; see :func:`check_benchmark_data`."""
    from sklearn.model_selection import KFold, StratifiedKFold

    if task == "classification":
        split = StratifiedKFold(folds, shuffle=True, random_state=seed)
        return list(split.split(np.zeros(len(y)), y))
    return list(KFold(folds, shuffle=True, random_state=seed).split(np.zeros(len(y))))


def check_benchmark_data(ds: RSSIDataset, cfg: BenchConfig, name: str | None = None) -> None:
    """Refuse a data set the benchmark cannot score with ``cfg``, naming the minimum.

    Stratified k-fold puts every class in every fold: it needs at least 2 classes and at
    least ``folds`` samples of each (no fallback to fewer folds, so that the rows' protocol
    ``stratified-<k>-fold`` is what ran). kNN needs at least ``n_neighbors`` samples in
    every training fold.

    Raises
    ------
    InputError
        One line: what the data has and what it needs.
    """
    name = name or _dataset_name(ds)
    labels, counts = np.unique(ds.labels, return_counts=True)
    if labels.size == 0:
        raise InputError(f"{name}: the data set has no rows")
    if labels.size < 2:
        raise InputError(
            f"{name}: classification needs at least 2 classes; all {len(ds)} rows are "
            f"class {labels[0]}"
        )
    i = int(np.argmin(counts))
    smallest, cls = int(counts[i]), labels[i]
    if smallest < 2:
        raise InputError(
            f"{name}: class {cls} has 1 sample; stratified k-fold needs at least 2 samples "
            "of every class (one for training, one for testing)"
        )
    if cfg.folds > smallest:
        raise InputError(
            f"{name}: --folds {cfg.folds} (stratified) needs at least {cfg.folds} samples "
            f"of every class, and class {cls} has {smallest}: use --folds {smallest} or fewer"
        )
    knn = [m for m in cfg.methods if _meta(m)["family"] == "knn"]
    if knn:
        # the smallest training fold: (stratified) k-fold test folds differ in size by at
        # most one sample, so the largest has ceil(n / k); cell-50/50 trains on
        # ceil(c / 2) samples of each cell
        n = len(ds)
        n_train = n - -(-n // cfg.folds)
        if cfg.regression and ds.xy is not None:
            n_train = min(n_train, int(sum((c + 1) // 2 for c in counts)))
        for m in knn:
            k = _meta(m)["bench_params"](cfg, 0, True).get("n_neighbors", 1)
            if k > n_train:
                raise InputError(
                    f"{name}: {m}: n_neighbors={k} needs at least {k} samples in every "
                    f"training fold, and the smallest training fold has {n_train} samples "
                    f"({len(ds)} rows, {cfg.folds} folds): use more data or leave {m} out "
                    "(--methods)"
                )


def _dataset_name(ds: RSSIDataset) -> str:
    if ds.source and not ds.source.startswith("synthetic"):
        return Path(ds.source).stem
    return (ds.source or "").split("(")[0] or "data"


def _evaluate(
    ds_name, task, protocol, X, y, splits, cfg: BenchConfig, disable, curves_out
) -> list[dict]:
    from tqdm import tqdm

    from locmap.parallel import spawn_seeds

    rows = []
    seeds = spawn_seeds(cfg.seed, len(splits))
    bar = tqdm(
        total=len(cfg.methods) * len(splits),
        desc=f"rssi {task} {protocol}",
        disable=disable,
        leave=False,
    )
    for method in cfg.methods:
        scores, times, curves = [], [], []
        for (tr, te), s in zip(splits, seeds):
            est = _make(method, task, cfg, s)
            score, fit_s, c = _fit_score(est, method, task, X, y, tr, te)
            scores.append(score)
            times.append(fit_s)
            if c is not None:
                curves.append(c)
            bar.update(1)
        metric = "accuracy" if task == "classification" else "mean_sq_euclid_error_cells"
        rows.append(
            {
                "bench": "rssi",
                "dataset": ds_name,
                "task": task,
                "protocol": protocol,
                "method": method,
                "metric": metric,
                "mean": float(np.mean(scores)),
                "std": float(np.std(scores)),
                "folds": [round(v, 6) for v in scores],
                "n_train_mean": float(np.mean([len(tr) for tr, _ in splits])),
                "fit_s_mean": float(np.mean(times)),
                "fit_s_max": float(np.max(times)),
            }
        )
        if curves:
            curves_out[(task, protocol, method)] = curves
    bar.close()
    return rows


def _mean_curve(curves: list[dict], key: str) -> np.ndarray:
    n = min(len(c[key]) for c in curves)
    return np.mean([c[key][:n] for c in curves], axis=0)


def _evals_to_reach(curve: np.ndarray, evals: np.ndarray, target: float, higher: bool):
    hit = np.flatnonzero(curve >= target - 1e-12 if higher else curve <= target + 1e-12)
    return None if hit.size == 0 else int(evals[hit[0]])


def _reach_bp_row(ds_name, task, protocol, have, curve_key, higher, target_name) -> dict:
    """Fitness evaluations FPG and EP-FPG need to reach BP's final accuracy (or error).

    ``curve_key`` is ``validation`` (held-out fold) or ``train`` (the training fold). The
    target is BP's final metric averaged over the folds; the swarm methods are scored on
    their fold-averaged curve (``*_evals_to_target``) and fold by fold
    (``*_evals_to_target_folds``, None where a fold never reaches it).
    """
    mean = {m: _mean_curve(c, curve_key) for m, c in have.items()}
    evals = {m: _mean_curve(c, "n_evals") for m, c in have.items()}
    target = float(mean["bp"][-1])
    row = {
        "bench": "rssi_convergence",
        "dataset": ds_name,
        "task": task,
        "protocol": protocol,
        "target": target_name,
        "curve": "held-out fold" if curve_key == "validation" else "training fold",
        "target_value": target,
    }
    for m in ("fpg", "epfpg"):
        if m in mean:
            row[f"{m}_evals_to_target"] = _evals_to_reach(mean[m], evals[m], target, higher)
            row[f"{m}_final"] = float(mean[m][-1])
            row[f"{m}_total_evals"] = int(evals[m][-1])
            per_fold = [
                _evals_to_reach(c[curve_key], c["n_evals"], target, higher) for c in have[m]
            ]
            row[f"{m}_evals_to_target_folds"] = per_fold
            row[f"{m}_folds_reaching"] = sum(v is not None for v in per_fold)
    if "epfpg" in mean and "fpg" in mean:
        a, b = row["epfpg_evals_to_target"], row["fpg_evals_to_target"]
        row["epfpg_faster_than_fpg"] = a is not None and (b is None or a < b)
    return row


def _convergence(ds_name, task, protocol, curves_out, out_dir: Path | None) -> tuple[list, list]:
    """Rows on reaching BP's final accuracy, and the convergence PNGs."""
    key = {m: curves_out.get((task, protocol, m)) for m in _networks()}
    have = {m: c for m, c in key.items() if c}
    rows, figures = [], []
    if not have:
        return rows, figures
    higher = task == "classification"
    mean = {m: _mean_curve(c, "validation") for m, c in have.items()}
    evals = {m: _mean_curve(c, "n_evals") for m, c in have.items()}
    for target_name, curve_key in (("bp_final", "validation"), ("bp_final_train", "train")):
        if "bp" not in have:
            break
        rows.append(_reach_bp_row(ds_name, task, protocol, have, curve_key, higher, target_name))
    if "epfpg" in mean and "fpg" in mean:
        ep, fp = mean["epfpg"], mean["fpg"]
        row = {
            "bench": "rssi_convergence",
            "dataset": ds_name,
            "task": task,
            "protocol": protocol,
            "target": "epfpg_vs_fpg",
            # the swarm methods against each other: how long FPG needs for EP-FPG's start,
            # and EP-FPG for FPG's end
            "epfpg_first": float(ep[0]),
            "fpg_evals_to_epfpg_first": _evals_to_reach(fp, evals["fpg"], ep[0], higher),
            "fpg_final": float(fp[-1]),
            "epfpg_evals_to_fpg_final": _evals_to_reach(ep, evals["epfpg"], fp[-1], higher),
        }
        for frac in (0.01, 0.1, 0.5, 1.0):
            k = max(1, round(frac * min(ep.size, fp.size))) - 1
            row[f"at_{frac:g}_budget"] = {
                "evals": int(evals["epfpg"][k]),
                "epfpg": float(ep[k]),
                "fpg": float(fp[k]),
            }
        rows.append(row)
    if out_dir is not None:
        figures = _plot_convergence(ds_name, task, protocol, have, mean, evals, out_dir)
    return rows, figures


def _plot_convergence(ds_name, task, protocol, have, mean, evals, out_dir: Path) -> list[str]:
    from locmap.plots import new_figure, save_figure

    labels = {m: _meta(m)["label"] for m in have}
    ylabel = "test accuracy" if task == "classification" else "test mean sq. Euclidean error"
    stem = f"{ds_name}_{task}_{protocol}".replace("/", "_")
    paths = []
    fig = new_figure((12.0, 4.5))
    ax1, ax2 = fig.add_subplot(1, 2, 1), fig.add_subplot(1, 2, 2)
    for m, curve in mean.items():
        it = np.arange(1, curve.size + 1)
        style = {"marker": "o"} if curve.size == 1 else {}
        ax1.plot(it, curve, label=labels[m], **style)
        ax2.plot(evals[m], curve, label=labels[m], **style)
    if "bp" in mean:
        for ax in (ax1, ax2):
            ax.axhline(mean["bp"][-1], color="0.5", ls=":", lw=1, label="BP final")
    ax1.set_xlabel("iteration (BP: epoch)")
    ax2.set_xlabel("fitness evaluations (BP: epochs)")
    ax2.set_xscale("log")
    for ax in (ax1, ax2):
        ax.set_ylabel(ylabel)
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=8)
    fig.suptitle(f"{ds_name}: {task} ({protocol}), mean over folds")
    paths.append(str(save_figure(fig, out_dir / f"{stem}_convergence.png")))

    swarm = {m: c for m, c in have.items() if m in ("fpg", "epfpg")}
    if swarm:
        fig = new_figure((7.0, 4.5))
        ax = fig.add_subplot(1, 1, 1)
        for m, c in swarm.items():
            ax.plot(_mean_curve(c, "n_evals"), _mean_curve(c, "loss"), label=labels[m])
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel("fitness evaluations")
        ax.set_ylabel("training MSE of the global best (fitness)")
        ax.grid(True, alpha=0.3, which="both")
        ax.legend(fontsize=8)
        ax.set_title(f"{ds_name}: {task} ({protocol}) fitness")
        paths.append(str(save_figure(fig, out_dir / f"{stem}_fitness.png")))
    return paths


def run_benchmark(
    data: str | os.PathLike | RSSIDataset,
    format: str | None = None,
    *,
    config: BenchConfig | None = None,
    out_dir: str | os.PathLike | None = None,
    progress: bool | None = None,
) -> dict:
    """Run the whole benchmark on one data set.

    Parameters
    ----------
    data : path or RSSIDataset
        A UCI Wi-Fi or BLE file (``format`` says which) or a data set in memory.
    format : {"uci-wifi", "ble"}, optional
        Needed with a path.
    config : BenchConfig, optional
    out_dir : path, optional
        Where the convergence PNGs go (none written without it).
    progress : bool, optional
        tqdm bars; by default only when stderr is a terminal (tqdm's ``disable=None``).

    Returns
    -------
    dict
        ``rows`` (list of JSON-ready dicts), ``figures`` (PNG paths), ``dataset`` (name).
    """
    cfg = config or BenchConfig()
    cfg.validate()
    disable = None if progress is None else not progress
    ds = data if isinstance(data, RSSIDataset) else read_dataset(data, format or "")
    name = _dataset_name(ds)
    check_benchmark_data(ds, cfg, name)
    X = ds.filled(cfg.fill_dbm)
    out = Path(out_dir) if out_dir is not None else None
    rows: list[dict] = [
        {
            "bench": "rssi_dataset",
            "dataset": name,
            "format": ds.format,
            "source": ds.source,
            "samples": len(ds),
            "anchors": int(X.shape[1]),
            "classes": int(np.unique(ds.labels).size),
            "not_heard_fraction": float(np.mean(np.isnan(ds.X))),
            "fill_dbm": cfg.fill_dbm,
        }
    ]
    figures: list[str] = []
    curves: dict = {}
    y = ds.labels
    rows += _evaluate(
        name, "classification", f"stratified-{cfg.folds}-fold", X, y,
        _splits("classification", y, cfg.folds, cfg.seed), cfg, disable, curves,
    )  # fmt: skip
    r, f = _convergence(name, "classification", f"stratified-{cfg.folds}-fold", curves, out)
    rows += r
    figures += f
    if cfg.regression and ds.xy is not None:
        for protocol, splits in (
            (f"{cfg.folds}-fold", _splits("regression", ds.xy, cfg.folds, cfg.seed)),
            ("cell-50/50", [cell_split(ds.labels, cfg.seed)]),
        ):
            rows += _evaluate(name, "regression", protocol, X, ds.xy, splits, cfg, disable, curves)
            r, f = _convergence(name, "regression", protocol, curves, out)
            rows += r
            figures += f
    if out is not None:
        import json

        from locmap._io import atomic_write_text

        atomic_write_text(
            out / f"{name}_rssi_bench.jsonl", "".join(json.dumps(r) + "\n" for r in rows)
        )
        atomic_write_text(out / f"{name}_rssi_bench.md", format_table(rows) + "\n")
    return {"rows": rows, "figures": figures, "dataset": name}


def format_table(rows: list[dict]) -> str:
    """A Markdown table of the score rows."""
    lines = [
        "| dataset | task | protocol | method | metric | mean | std | fit s (mean) |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        if r.get("bench") != "rssi":
            continue
        lines.append(
            f"| {r['dataset']} | {r['task']} | {r['protocol']} | {r['method']} | {r['metric']} "
            f"| {r['mean']:.4f} | {r['std']:.4f} | {r['fit_s_mean']:.2f} |"
        )
    for r in rows:
        if r.get("bench") == "rssi_convergence" and r.get("target", "").startswith("bp_final"):
            lines.append("")
            lines.append(
                f"{r['dataset']} {r['task']} ({r['protocol']}, {r['curve']}): "
                f"BP final {r['target_value']:.4f}; "
                f"evaluations to reach it: EP-FPG {r.get('epfpg_evals_to_target')}, "
                f"FPG {r.get('fpg_evals_to_target')} (None = not reached)"
            )
        elif r.get("bench") == "rssi_convergence":
            lines.append(
                f"{r['dataset']} {r['task']} ({r['protocol']}): EP-FPG starts at "
                f"{r['epfpg_first']:.4f} (FPG needs {r['fpg_evals_to_epfpg_first']} evaluations "
                f"for it); FPG ends at {r['fpg_final']:.4f} (EP-FPG needs "
                f"{r['epfpg_evals_to_fpg_final']})"
            )
    return "\n".join(lines)
