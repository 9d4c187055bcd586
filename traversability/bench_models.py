"""The ``models`` benchmark: traversability models against the thesis baselines, in one run.

``locmap bench models`` prints its rows.

Every registered model (the compact CNN and the four thesis CNNs through timm) and every
baseline (max/mean height, UPD-like MLP, roughness indicator; 'ordinary' and 'optimal')
is fitted on the same stratified 80/20 split and scored on its test part: accuracy,
balanced accuracy, AUC, time RMSE and MAE, FLOPs, parameters and strips/s (2 CPU threads).
The last rows check the targets of the models issue.

Data: ``dataset="strips.h5"`` (a StripDataset, e.g. lunar-v0's truth-map strips) or, by
default, ``synthetic=N`` synthetic strips (:mod:`traversability.data.synthetic`).

CPU budget: the compact net trains for ``epochs`` epochs on the whole training part; each
large timm model trains for ``budget_s`` seconds per task on at most ``large_train``
strips (a fraction of one epoch on two cores: their full training is for a machine with a
GPU, ``device="cuda"``), and is scored on a stratified subset of ``large_test`` test strips
(inception_resnet_v2 alone needs ~20 ms a strip); the compact net is scored on that subset
too, and so are the baselines (their 'optimal' fit on that subset), so that every target
compares models on the same test rows (``test_*`` keys: the whole test part; ``subset_*``:
the subset, reported in ``OUT/subset/``). With the defaults (8000 strips, 15 epochs, 45 s) a run
took 19.3 min on the shared 2-core machine with other jobs running (load 2-3); an idle
machine needs less (the compact net trains at ~1300 strips/s there).
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Sequence
from pathlib import Path

from locmap.arguments import positive_float, positive_int, seed

__all__ = ["bench_models", "check_options", "configure_bench_models"]


def check_options(seed_value=0, *, counts=None, nonneg=None, positive=None) -> None:
    """The options of a benchmark, before any work (a one-line ConfigError naming one).

    Parameters
    ----------
    seed_value : int
        A seed in [0, 2**32 - 1].
    counts, nonneg : dict, optional
        Integers >= 1 and >= 0 by name (a None count keeps its default).
    positive : dict, optional
        Finite numbers > 0 by name (a value, or a sequence of them).
    """
    import math
    import numbers

    from locmap.errors import ConfigError
    from locmap.outputs import check_seed

    check_seed(seed_value, name="seed")
    for low, values in ((1, counts or {}), (0, nonneg or {})):
        for name, v in values.items():
            if v is not None and (
                isinstance(v, bool) or not isinstance(v, numbers.Integral) or v < low
            ):
                raise ConfigError(f"{name}: expected an integer >= {low}, got {v!r}")
    for name, value in (positive or {}).items():
        for v in value if isinstance(value, Sequence) else [value]:
            ok = isinstance(v, numbers.Real) and not isinstance(v, bool) and math.isfinite(v)
            if v is not None and not (ok and v > 0):
                raise ConfigError(f"{name}: expected a finite number > 0, got {v!r}")


def _check_models(models: Sequence[str]) -> None:
    """Every name a registered model (a one-line UnknownNameError naming the first other)."""
    from locmap.errors import UnknownNameError
    from traversability import available_models

    known = available_models()
    for name in models:
        if name not in known:
            raise UnknownNameError(
                f"--models: unknown model {name!r}; available: {', '.join(known)}"
            )


def _cnn_rows(emit, name, ds, tr, te, cfg_kw, device, timing_batch, subset=None):
    """Train ``name`` for both tasks; score on ``te`` (and on ``subset`` of it, if given)."""
    from traversability import TrainConfig, evaluate, time_inference, train_model

    rows, sub_rows = [], []
    speed = None
    for task in ("classification", "regression"):
        t0 = time.perf_counter()
        res = train_model(
            ds, TrainConfig(model=name, task=task, device=device, **cfg_kw), train_idx=tr
        )
        t1 = time.perf_counter()
        row = evaluate(res.model, ds, te, device=device)
        row["eval_s"] = time.perf_counter() - t1
        row["n_test_rows"] = len(te)
        if subset is not None:
            sub = evaluate(res.model, ds, subset, device=device)
            sub_rows.append({"bench": "models_test_subset", **sub})
            emit(sub_rows[-1])
        if speed is None:
            speed = time_inference(  # as evaluate scores: each strip and its mirror image
                res.model,
                batch_size=timing_batch,
                min_time_s=1.0,
                repeats=2,
                device=device,
                mirror_average=True,
            )
        row.update(speed)
        row["training"] = res.summary()
        row["wall_s"] = time.perf_counter() - t0
        row["bench"] = "models"
        emit(row)
        rows.append(row)
    return rows, sub_rows


def bench_models(
    *,
    quick: bool = False,
    dataset: str | None = None,
    synthetic: int | None = None,
    seed: int = 0,
    epochs: int | None = None,
    budget_s: float | None = None,
    large_train: int | None = None,
    large_test: int | None = None,
    models: Sequence[str] | None = None,
    baselines: bool = True,
    upd_max_iter: int | None = None,
    device: str = "cpu",
    threads: int = 2,
    out: str | None = None,
    force: bool = False,
) -> list[dict]:
    """Every model and baseline on one split, and the targets of the models issue.

    Parameters
    ----------
    quick : bool
        A smoke run: 300 synthetic strips, the compact net for one epoch, 5 UPD epochs,
        a 40-strip test subset, the report in ``results/bench_models_quick``.
    dataset : str, optional
        StripDataset HDF5 (default: synthetic strips).
    synthetic : int, optional
        Number of synthetic strips (8000).
    seed : int
    epochs : int, optional
        Compact net epochs (15).
    budget_s : float, optional
        Seconds of training per large model and task (45).
    large_train : int, optional
        Training strips of a large model (1500).
    large_test : int, optional
        Large models are scored on a stratified subset of this many test strips (400).
    models : sequence of str, optional
        Subset of the registered models (all; the compact net with ``quick``).
    baselines : bool
        Also fit and score the baselines.
    upd_max_iter : int, optional
        UPD MLP epochs (60).
    device : str
    threads : int
        torch CPU threads (restored afterwards).
    out : str, optional
        Report folder (``results/bench_models``, which a run replaces). It is checked
        before any work, written beside its place and moved there (as a whole) only when
        the whole benchmark succeeded.
    force : bool
        Replace an ``out`` folder that already holds files.

    Returns
    -------
    list of dict
        ``models_setup``, one ``models`` row per (model, fit, task) (``models_test_subset``
        rows on the subset), ``models_targets``, and ``models_report`` (and
        ``models_report_subset``) naming the report files.

    Raises
    ------
    ConfigError, OutputPathError
        Before any work: a bad count, seed, budget or model name; an unusable ``out``
        (:func:`locmap.outputs.check_output_dir`).
    """
    from locmap.outputs import StagedOutputs, check_output_dir

    counts = {
        "synthetic": synthetic,
        "epochs": epochs,
        "large_train": large_train,
        "large_test": large_test,
        "upd_max_iter": upd_max_iter,
        "threads": threads,
    }
    check_options(seed, counts=counts, positive={"budget_s": budget_s})
    default_out = out is None
    if default_out:
        out = "results/bench_models_quick" if quick else "results/bench_models"
    # the benchmark's own folder is replaced; another one that holds files needs force
    check_output_dir(
        out,
        option="--out",
        inputs={"--dataset": dataset},
        force=force or default_out,
        resume_flag=None,
    )
    if models is not None:
        _check_models(models)

    from traversability import jsonable

    synthetic = synthetic if synthetic is not None else (300 if quick else 8000)
    epochs = epochs if epochs is not None else (1 if quick else 15)
    budget_s = budget_s if budget_s is not None else (2.0 if quick else 45.0)
    large_train = large_train if large_train is not None else (64 if quick else 1500)
    large_test = large_test if large_test is not None else (40 if quick else 400)
    upd_max_iter = upd_max_iter if upd_max_iter is not None else (5 if quick else 60)
    if models is None and quick:
        models = ("compact",)
    rows_out: list[dict] = []

    def emit(row: dict) -> None:
        rows_out.append(jsonable(row))  # a copy: later changes to ``row`` are not reported

    import torch

    threads_before = torch.get_num_threads()
    try:
        # every report file goes to a temporary folder that replaces ``out`` on success
        with StagedOutputs() as staged:
            _run(
                emit,
                dataset=dataset,
                synthetic=synthetic,
                seed=seed,
                epochs=epochs,
                budget_s=budget_s,
                large_train=large_train,
                large_test=large_test,
                models=models,
                baselines=baselines,
                upd_max_iter=upd_max_iter,
                device=device,
                threads=threads,
                out=out,
                folder=staged.dir(out),
            )
    finally:
        torch.set_num_threads(threads_before)
    return rows_out


def _run(
    emit,
    *,
    dataset,
    synthetic,
    seed,
    epochs,
    budget_s,
    large_train,
    large_test,
    models,
    baselines,
    upd_max_iter,
    device,
    threads,
    out,
    folder,
) -> None:
    """The benchmark; every row goes through ``emit`` as soon as it is measured.

    The report files are written into ``folder``; the rows name them as they will be, in
    ``out``.
    """
    import torch

    from traversability import (
        available_models,
        count_flops,
        create_model,
        make_synthetic_strips,
        read_strip_dataset,
        run_baselines,
        stratified_split,
        write_report,
    )

    torch.set_num_threads(threads)
    t_all = time.perf_counter()
    if dataset:
        ds = read_strip_dataset(dataset)
        source = dataset
    else:
        ds = make_synthetic_strips(synthetic, seed=seed)
        source = f"synthetic:{synthetic}:{seed}"
    tr, te = stratified_split(ds, 0.2, seed=seed)
    te_sub = te
    if len(te) > large_test:
        keep, _ = stratified_split(ds.success[te], 1 - large_test / len(te), seed=seed)
        te_sub = te[keep]
    meta = {
        "bench": "models_setup",
        "dataset": source,
        "n": len(ds),
        "n_train": len(tr),
        "n_test": len(te),
        "positive_rate": ds.positive_rate,
        "test_positive_rate": float(ds.success[te].mean()),
        "threads": torch.get_num_threads(),
        "compact_epochs": epochs,
        "large_budget_s_per_task": budget_s,
        "large_train_max": large_train,
        "large_test_subset": len(te_sub),
        "device": device,
    }
    emit(meta)

    rows: list[dict] = []
    sub_rows: list[dict] = []
    if baselines:
        for r in run_baselines(
            ds.subset(tr), ds.subset(te), random_state=seed, upd_max_iter=upd_max_iter
        ):
            r["bench"] = "models"
            emit(r)
            rows.append(r)
        if len(te_sub) < len(te):
            # the large CNNs are scored on the subset: the baselines too, for like-for-like
            # targets ('optimal' is then fitted on the subset itself)
            for r in run_baselines(
                ds.subset(tr),
                ds.subset(te_sub),
                random_state=seed,
                upd_max_iter=upd_max_iter,
            ):
                r["bench"] = "models_test_subset"
                emit(r)
                sub_rows.append(r)
    names = models or available_models()
    for name in names:
        if name == "compact":
            cfg_kw = {"epochs": epochs, "seed": seed}
            r, s = _cnn_rows(emit, name, ds, tr, te, cfg_kw, device, 512, subset=te_sub)
        else:
            cfg_kw = {"epochs": 1, "seed": seed, "batch_size": 16}
            cfg_kw.update(max_time_s=budget_s, max_train_samples=large_train)
            r, s = _cnn_rows(emit, name, ds, tr, te_sub, cfg_kw, device, 16)
            for row in r:
                row["test_subset"] = True
        rows += r
        sub_rows += s

    # targets of the models issue. Every comparison is on the same test rows: the compact
    # net against the baselines on the whole test part; every CNN (the compact net included)
    # against the baselines on the subset the large ones were scored on.
    def by_task(rs, task, kind):
        return [r for r in rs if r["task"] == task and r["kind"] == kind]

    test_rows = [r for r in rows if not r.get("test_subset")]
    sub_all = (
        sub_rows + [r for r in rows if r.get("test_subset")] if len(te_sub) < len(te) else rows
    )
    test_cnn_c = {r["model"]: r for r in by_task(test_rows, "classification", "cnn")}
    test_cnn_r = {r["model"]: r for r in by_task(test_rows, "regression", "cnn")}
    sub_cnn_c = {r["model"]: r for r in by_task(sub_all, "classification", "cnn")}
    sub_cnn_r = {r["model"]: r for r in by_task(sub_all, "regression", "cnn")}
    checks: dict = {"bench": "models_targets", "test_rows": len(te), "subset_rows": len(te_sub)}
    if "compact" in test_cnn_c:
        c = test_cnn_c["compact"]
        flops_r50 = count_flops(create_model("resnet50"))
        checks["compact_flops"] = c["flops"]
        checks["resnet50_flops"] = flops_r50
        checks["compact_flops_le_resnet50_over_20"] = c["flops"] * 20 <= flops_r50
        checks["compact_strips_per_s"] = c["strips_per_s"]
        checks["compact_ge_2000_strips_per_s"] = c["strips_per_s"] >= 2000
    acc = {m: r["accuracy"] for m, r in sub_cnn_c.items()}
    if acc:
        if "compact" in acc and "resnet50" in acc:
            checks["compact_acc_ge_resnet50_on_subset"] = acc["compact"] >= acc["resnet50"]
        best = max(acc, key=acc.get)
        checks["best_cnn_on_subset"] = [best, acc[best]]
        if "compact" in acc:
            checks["compact_within_0.5_points_of_best_cnn"] = (
                100 * (acc[best] - acc["compact"]) <= 0.5
            )
    for where, base_rows, cnn_cls, cnn_reg in (
        ("test", test_rows, test_cnn_c, test_cnn_r),
        ("subset", sub_all, sub_cnn_c, sub_cnn_r),
    ):
        base_c = by_task(base_rows, "classification", "baseline")
        base_r = by_task(base_rows, "regression", "baseline")
        if base_c and cnn_cls:
            best_b = max(base_c, key=lambda r: r["accuracy"])
            checks[f"{where}_best_baseline_accuracy"] = [
                best_b["model"],
                best_b["fit"],
                best_b["accuracy"],
            ]
            checks[f"{where}_cnn_accuracy"] = {m: r["accuracy"] for m, r in cnn_cls.items()}
            checks[f"{where}_cnns_beating_every_baseline_accuracy"] = sorted(
                m for m, r in cnn_cls.items() if r["accuracy"] > best_b["accuracy"]
            )
        if base_r and cnn_reg:
            best_b = min(base_r, key=lambda r: r["rmse_s"])
            best_c = min(cnn_reg.values(), key=lambda r: r["rmse_s"])
            checks[f"{where}_best_baseline_rmse"] = [
                best_b["model"],
                best_b["fit"],
                best_b["rmse_s"],
            ]
            checks[f"{where}_predict_the_mean_rmse"] = best_b["rmse_mean_s"]
            checks[f"{where}_cnn_rmse"] = {m: r["rmse_s"] for m, r in cnn_reg.items()}
            checks[f"{where}_cnns_beating_every_baseline_rmse"] = sorted(
                m for m, r in cnn_reg.items() if r["rmse_s"] < best_b["rmse_s"]
            )
            checks[f"{where}_best_baseline_rmse_over_best_cnn"] = (
                best_b["rmse_s"] / best_c["rmse_s"]
            )
    checks["total_s"] = time.perf_counter() - t_all
    emit(checks)

    def final(paths: dict) -> dict:
        return {k: str(Path(out) / Path(v).relative_to(folder)) for k, v in paths.items()}

    paths = write_report(test_rows, folder, meta={**meta, "targets": checks})
    emit({"bench": "models_report", **final(paths)})
    if len(te_sub) < len(te):
        paths = write_report(sub_all, Path(folder) / "subset", meta={**meta, "targets": checks})
        emit({"bench": "models_report_subset", **final(paths)})


# ---------------------------------------------------------------------- command line


def configure_bench_models(parser: argparse.ArgumentParser):
    """Add the options of ``locmap bench models``; return its handler."""
    parser.description = (
        "Every traversability model (compact CNN, the thesis CNNs through timm) and every "
        "baseline fitted on one stratified 80/20 split and scored on its test part "
        "(accuracy, balanced accuracy, AUC, time RMSE / MAE, FLOPs, parameters, strips/s), "
        "one JSON object per line; the last lines check the targets and name the report. "
        "Data: --dataset strips.h5 or --synthetic N synthetic strips. The defaults take "
        "about 20 min on 2 cores."
    )
    parser.add_argument("--dataset", help="StripDataset HDF5 (default: synthetic strips)")
    parser.add_argument("--synthetic", type=positive_int, help="number of synthetic strips (8000)")
    parser.add_argument("--seed", type=seed, default=0, help="in [0, 2**32 - 1] (0)")
    parser.add_argument("--epochs", type=positive_int, help="compact net epochs (15)")
    parser.add_argument("--budget-s", type=positive_float, help="s per large model and task (45)")
    parser.add_argument(
        "--large-train", type=positive_int, help="training strips of a large model (1500)"
    )
    parser.add_argument(
        "--large-test",
        type=positive_int,
        help="large models are scored on a stratified subset of this many test strips (400)",
    )
    parser.add_argument("--models", nargs="*", help="subset of models (default: all)")
    parser.add_argument("--no-baselines", action="store_true")
    parser.add_argument("--upd-max-iter", type=positive_int, help="UPD MLP epochs (60)")
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--threads", type=positive_int, default=2, help="torch CPU threads (2)")
    parser.add_argument(
        "--out",
        help="report folder (results/bench_models); replaced as a whole, only when the "
        "whole benchmark succeeded",
    )
    parser.add_argument(
        "--force", action="store_true", help="replace an --out folder that already holds files"
    )
    parser.add_argument("--quick", action="store_true", help="a small data set, the compact net")

    def options(args):
        keys = (
            "quick", "dataset", "synthetic", "seed", "epochs", "budget_s", "large_train",
            "large_test", "models", "upd_max_iter", "device", "threads", "out", "force",
        )  # fmt: skip
        return {k: getattr(args, k) for k in keys} | {"baselines": not args.no_baselines}

    def run(args: argparse.Namespace) -> int:
        from locmap.bench import json_line

        # every option and --out are checked before any work; the rows are printed once
        # the report folder is in place
        for row in bench_models(**options(args)):
            print(json_line(row), flush=True)
        return 0

    return run
