"""``locmap train`` and ``locmap baselines`` (providers for :mod:`locmap.cli`).

Cheap to import: everything heavy is imported inside the handlers. ``--dataset`` takes a
StripDataset HDF5 file, or ``synthetic:N[:SEED]`` for N synthetic strips
(:func:`traversability.data.synthetic.make_synthetic_strips`).
"""

from __future__ import annotations

import argparse
import json

__all__ = ["configure_baselines", "configure_train"]

#: :data:`traversability.learn.models.DEFAULT_MODEL`, spelled out so that building the parser does
#: not import torch (a test keeps the two equal).
_DEFAULT_MODEL = "compact"


def _add_data_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--dataset", required=True, help="StripDataset HDF5 file, or synthetic:N[:SEED]")
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument("--seed", type=int, default=0, help="seed of the split and the training")
    p.add_argument("--test-fraction", type=float, default=0.2, help="test part (0.2)")
    p.add_argument(
        "--split",
        choices=("stratified", "region"),
        default="stratified",
        help="stratified 80/20 (thesis) or blocked by region (generalisation)",
    )
    p.add_argument("--block", type=float, default=20.0, help="region block edge in m (20)")


def _load_dataset(spec: str):
    from locmap.errors import ConfigError
    from traversability.data.dataset_io import read_strip_dataset

    if spec.startswith("synthetic:"):
        from traversability.data.synthetic import make_synthetic_strips

        parts = spec.split(":")[1:]
        try:
            n = int(parts[0])
            seed = int(parts[1]) if len(parts) > 1 else 0
        except (ValueError, IndexError):
            raise ConfigError(f"--dataset {spec!r}: expected synthetic:N[:SEED]") from None
        return make_synthetic_strips(n, seed=seed)
    return read_strip_dataset(spec)


def _split(ds, args):
    from traversability.data.dataset import region_split, stratified_split

    if args.split == "region":
        return region_split(ds, args.test_fraction, block_m=args.block, seed=args.seed)
    return stratified_split(ds, args.test_fraction, seed=args.seed)


def _meta(ds, args, train_idx, test_idx) -> dict:
    return {
        "dataset": args.dataset,
        "summary": ds.summary(),
        "split": args.split,
        "seed": args.seed,
        "n_train": len(train_idx),
        "n_test": len(test_idx),
        "test_positive_rate": float(ds.success[test_idx].mean()),
    }


def _time_histogram(ds, out) -> None:
    from pathlib import Path

    from traversability.data.dataset import plot_time_histogram

    plot_time_histogram(ds, Path(out) / "time_hist.png")


def _json_object(text: str) -> dict:
    try:
        value = json.loads(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(f"not JSON ({exc})") from None
    if not isinstance(value, dict):
        raise argparse.ArgumentTypeError(f"expected a JSON object, got {text!r}")
    return value


def configure_train(parser: argparse.ArgumentParser):
    """train a traversability CNN (classification or time regression) on a StripDataset"""  # noqa: D400, D403
    parser.description = (
        "Train a traversability model on a StripDataset, score it on the test part and write "
        "last.pt/best.pt, report.json, report.md and figures into --out. Example: locmap "
        "train --dataset strips.h5 --model compact --task classification --out runs/x/"
    )
    _add_data_args(parser)
    parser.add_argument("--model", default=_DEFAULT_MODEL, help=f"model name ({_DEFAULT_MODEL})")
    parser.add_argument(
        "--task",
        default="classification",
        choices=("classification", "regression", "classify", "regress"),
    )
    parser.add_argument("--head", help="thesis, linear (modern) or mlp (default: the model's)")
    parser.add_argument(
        "--model-kwargs",
        type=_json_object,
        default={},
        help="backbone parameters as a JSON object, e.g. "
        '\'{"widths": [32, 64, 128], "depths": [1, 2, 2]}\' (the wider compact net)',
    )
    parser.add_argument("--epochs", type=int, default=30)
    parser.add_argument("--batch-size", type=int, default=64)
    parser.add_argument("--lr", type=float, default=3e-4)
    parser.add_argument("--patience", type=int, default=8)
    parser.add_argument("--class-weight", choices=("balanced", "none"), default="balanced")
    parser.add_argument("--use-variance", action="store_true", help="variance as 2nd channel")
    parser.add_argument("--max-time", type=float, help="training time budget in s")
    parser.add_argument("--max-train-samples", type=int, help="train on at most this many")
    parser.add_argument("--weights", help="local weights file to start from")
    parser.add_argument("--device", default="cpu", help="cpu or cuda[:N]")
    parser.add_argument("--threads", type=int, help="torch CPU threads (default: torch's)")
    parser.add_argument("--resume", action="store_true", help="continue from --out/last.pt")
    parser.add_argument(
        "--no-mirror-average",
        dest="mirror_average",
        action="store_false",
        help="score each test strip alone, not averaged with its left-right mirror image",
    )
    parser.add_argument("--json", action="store_true", help="print the result row as JSON")
    return _cmd_train


def _cmd_train(args: argparse.Namespace) -> int:
    import torch

    from traversability.learn.report import time_inference, write_report
    from traversability.learn.scoring import evaluate
    from traversability.learn.train import TrainConfig, train_model

    if args.threads:
        torch.set_num_threads(args.threads)
    cfg = TrainConfig(
        model=args.model,
        task=args.task,
        head=args.head,
        use_variance=args.use_variance,
        epochs=args.epochs,
        batch_size=args.batch_size,
        lr=args.lr,
        patience=args.patience,
        class_weight=args.class_weight,
        seed=args.seed,
        device=args.device,
        max_time_s=args.max_time,
        max_train_samples=args.max_train_samples,
        weights=args.weights,
        model_kwargs=args.model_kwargs,
    )
    cfg.validate()  # fail on bad parameters before reading a large dataset
    ds = _load_dataset(args.dataset)
    train_idx, test_idx = _split(ds, args)
    result = train_model(ds, cfg, args.out, train_idx=train_idx, resume=args.resume)
    mirror = args.mirror_average
    row = evaluate(result.model, ds, test_idx, device=args.device, mirror_average=mirror)
    row.update(
        time_inference(
            result.model, min_time_s=1.0, repeats=2, device=args.device, mirror_average=mirror
        )
    )
    row["training"] = result.summary()
    write_report([row], args.out, meta=_meta(ds, args, train_idx, test_idx))
    _time_histogram(ds, args.out)
    if args.json:
        print(json.dumps(row, default=str))
    elif row["task"] == "classification":
        print(
            f"{row['model']}: accuracy {100 * row['accuracy']:.2f} % (balanced "
            f"{100 * row['balanced_accuracy']:.2f} %, AUC {row['auc']:.4f}; always positive "
            f"{100 * row['positive_rate']:.2f} %), {row['strips_per_s']:.0f} strips/s -> {args.out}"
        )
    else:
        print(
            f"{row['model']}: time RMSE {row['rmse_s']:.3f} s, MAE {row['mae_s']:.3f} s "
            f"(predict-the-mean {row['rmse_mean_s']:.3f} s) -> {args.out}"
        )
    return 0


def configure_baselines(parser: argparse.ArgumentParser):
    """fit the thesis baselines (max/mean height, UPD-like MLP, roughness) ordinary and optimal"""  # noqa: D400, D403
    from traversability.learn.baselines import available_baselines

    parser.description = (
        "Fit every baseline on the training part ('ordinary') and on the test part itself "
        "('optimal', the upper bound), score both on the test part, and write report.json, "
        "report.md and figures into --out. Example: locmap baselines --dataset strips.h5 "
        "--out runs/baselines/"
    )
    _add_data_args(parser)
    parser.add_argument(
        "--method",
        action="append",
        choices=available_baselines(),
        help="baseline (repeatable; default all)",
    )
    parser.add_argument("--upd-max-iter", type=int, default=200, help="MLP epochs (200)")
    return _cmd_baselines


def _cmd_baselines(args: argparse.Namespace) -> int:
    from traversability.learn.baselines import BASELINES, run_baselines
    from traversability.learn.report import format_markdown, write_report

    ds = _load_dataset(args.dataset)
    train_idx, test_idx = _split(ds, args)
    rows = run_baselines(
        ds.subset(train_idx),
        ds.subset(test_idx),
        methods=tuple(args.method or BASELINES),
        random_state=args.seed,
        upd_max_iter=args.upd_max_iter,
    )
    write_report(rows, args.out, meta=_meta(ds, args, train_idx, test_idx))
    _time_histogram(ds, args.out)
    print(format_markdown(rows), end="")
    return 0
