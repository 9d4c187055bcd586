"""``locmap train`` and ``locmap baselines`` (providers for :mod:`locmap.cli`).

Cheap to import: everything heavy is imported inside the handlers. ``--dataset`` takes a
StripDataset HDF5 file, or ``synthetic:N[:SEED]`` for N synthetic strips
(:func:`traversability.data.synthetic.make_synthetic_strips`).

Outputs (:mod:`locmap.outputs`): ``--out`` is checked before any work; an existing non-empty
folder is refused unless ``--resume`` (train: continue in place from ``last.pt``) or
``--force`` (replace it: the new run is written into a staging folder beside it and swapped
in only once it finished, and only a folder holding nothing but a run's files is replaced).
A new train run writes its checkpoints in place as it goes (an interrupted one can be
resumed); every report file is written all-or-nothing.

Input: every number is checked by its argparse type and :meth:`TrainConfig.validate
<traversability.learn.train.TrainConfig.validate>`; a dataset whose strips are all NaN is
refused (:class:`~locmap.errors.DatasetFormatError`); small data falls back to an
unstratified split (:func:`traversability.learn.scoring._split_indices`) and every fallback
and undefined score ("n/a", never "nan") is a ``note:`` line and ``meta.notes`` in
``report.json``.
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

from locmap.arguments import (
    at_least_two,
    bounded_int,
    open_fraction,
    positive_float,
    positive_int,
    seed,
)

__all__ = ["configure_baselines", "configure_compare", "configure_train"]

#: :data:`traversability.learn.models.DEFAULT_MODEL`, spelled out so that building the parser does
#: not import torch (a test keeps the two equal).
_DEFAULT_MODEL = "compact"
#: ``synthetic:N`` at most (54 GB of strips at N = 1e6 would exhaust a laptop first)
_MAX_SYNTHETIC = 100_000
#: What a summary line shows for an undefined score (:data:`traversability.learn.report.UNDEFINED`).
_NA = "n/a"


def _add_data_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--dataset", required=True, help="StripDataset HDF5 file, or synthetic:N[:SEED]")
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument("--seed", type=seed, default=0, help="seed of the split and the training")
    p.add_argument("--test-fraction", type=open_fraction, default=0.2, help="test part (0.2)")
    p.add_argument(
        "--split",
        choices=("stratified", "region"),
        default="stratified",
        help="stratified 80/20 (thesis; plain where a class has fewer than 2 strips, and "
        "the report says so) or blocked by region (generalisation)",
    )
    p.add_argument("--block", type=positive_float, default=20.0, help="region block edge in m")
    p.add_argument(
        "--force",
        action="store_true",
        help="replace an existing --out folder (the new one is swapped in once it is complete)",
    )


def _dataset_file(spec: str) -> str | None:
    return None if spec.startswith("synthetic:") else spec


def _load_dataset(spec: str):
    """The StripDataset of ``--dataset``; garbage (no known height at all) is refused."""
    import numpy as np

    from locmap.errors import ConfigError, DatasetFormatError
    from locmap.outputs import check_seed
    from traversability.data.dataset_io import read_strip_dataset

    if spec.startswith("synthetic:"):
        from traversability.data.synthetic import make_synthetic_strips

        parts = spec.split(":")[1:]
        try:
            n = int(parts[0])
            data_seed = int(parts[1]) if len(parts) > 1 else 0
        except (ValueError, IndexError):
            raise ConfigError(f"--dataset {spec!r}: expected synthetic:N[:SEED]") from None
        if len(parts) > 2 or not 1 <= n <= _MAX_SYNTHETIC:
            raise ConfigError(
                f"--dataset {spec!r}: expected synthetic:N[:SEED] with N in 1..{_MAX_SYNTHETIC}"
            )
        return make_synthetic_strips(n, seed=check_seed(data_seed, name=f"--dataset {spec!r}"))
    ds = read_strip_dataset(spec)
    if len(ds) and np.isnan(ds.strips).all():
        raise DatasetFormatError(
            f"all {len(ds)} strips are entirely NaN (no known height): nothing to learn from "
            "or to score",
            path=spec,
            field="/strips",
        )
    return ds


def _data_notes(ds) -> list[str]:
    import numpy as np

    blank = int(np.isnan(ds.strips).all(axis=(1, 2)).sum()) if len(ds) else 0
    if not blank:
        return []
    return [f"{blank} of {len(ds)} strips are entirely unknown (NaN): models see them as flat"]


def _split(ds, args) -> tuple:
    """Train and test rows and the notes on the split (fallbacks, a one-class test part)."""
    import numpy as np

    from locmap.errors import InputError
    from traversability.data.dataset import region_split
    from traversability.learn.scoring import _split_indices

    notes = _data_notes(ds)
    if args.split == "region":
        train_idx, test_idx = region_split(
            ds, args.test_fraction, block_m=args.block, seed=args.seed
        )
        if not len(train_idx):
            raise InputError(
                "--split region: no training strip is left (those within 8.5 m of a test "
                "strip are dropped); it needs at least 1: use more strips or a larger --block"
            )
    else:
        train_idx, test_idx, note = _split_indices(
            ds.success, args.test_fraction, seed=args.seed, what="train/test split"
        )
        notes += [note] if note else []
    test = ds.success[test_idx]
    regression = getattr(args, "task", None) in ("regression", "regress")
    if len(np.unique(test)) == 1 and not regression:
        only = "traversable" if test[0] else "failed"
        notes.append(
            f"one class in the test part (all {len(test)} {only}): balanced accuracy and AUC "
            f"are {_NA}"
        )
    return train_idx, test_idx, notes


def _meta(ds, args, train_idx, test_idx, notes) -> dict:
    return {
        "dataset": args.dataset,
        "summary": ds.summary(),
        "split": args.split,
        "seed": args.seed,
        "n_train": len(train_idx),
        "n_test": len(test_idx),
        "test_positive_rate": float(ds.success[test_idx].mean()),
        "notes": list(notes),
    }


def _time_histogram(ds, out, outputs=None) -> None:
    from traversability.data.dataset import plot_time_histogram

    path = Path(out) / "time_hist.png"
    plot_time_histogram(ds, path if outputs is None else outputs.file(path))


def _holds_files(folder: Path) -> bool:
    return folder.is_dir() and any(folder.iterdir())


#: What ``write_report`` and the time histogram write into a run folder.
_REPORT_FILES = {"report.json", "report.md", "time_hist.png"}
_REPORT_FILES |= {"accuracy.png", "confusion.png", "rmse.png"}  # the figures
#: ... and what training adds (see :mod:`traversability.learn.train`).
_TRAIN_FILES = _REPORT_FILES | {"best.pt", "last.pt", "timing.json"}


def _check_replaceable(out: Path, known: set[str], command: str) -> None:
    """``--force`` replaces a whole folder: only one that holds nothing but a run's files."""
    from locmap.errors import OutputPathError

    if not _holds_files(out):
        return
    foreign = sorted(p.name for p in out.iterdir() if p.name not in known or not p.is_file())
    if foreign:
        raise OutputPathError(
            f"--force replaces the whole folder, and it holds {foreign[0]!r}, which no "
            f"{command} run writes ({len(foreign)} such entries); choose another folder",
            path=out,
            option="--out",
        )


def _fmt(value, spec: str, unit: str = "") -> str:
    """A score for a summary line; an undefined one (NaN) is 'n/a', never 'nan'."""
    if value is None or not math.isfinite(value):
        return _NA
    return f"{value:{spec}}{unit}"


def _print_notes(notes) -> None:
    for note in dict.fromkeys(notes):  # once each, in order
        print(f"note: {note}")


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
        "last.pt/best.pt, report.json, report.md and figures into --out. An existing run "
        "folder is continued with --resume (in place) or replaced with --force (the new run "
        "is swapped in once it finished). Example: locmap train --dataset strips.h5 --model "
        "compact --task classification --out runs/x/"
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
    parser.add_argument("--epochs", type=positive_int, default=30)
    parser.add_argument("--batch-size", type=positive_int, default=64)
    parser.add_argument("--lr", type=positive_float, default=3e-4)
    parser.add_argument("--patience", type=positive_int, default=8)
    parser.add_argument("--class-weight", choices=("balanced", "none"), default="balanced")
    parser.add_argument("--use-variance", action="store_true", help="variance as 2nd channel")
    parser.add_argument("--max-time", type=positive_float, help="training time budget in s")
    parser.add_argument("--max-train-samples", type=at_least_two, help="train on at most this many")
    parser.add_argument("--weights", help="local weights file to start from")
    parser.add_argument("--device", default="cpu", help="cpu or cuda[:N]")
    parser.add_argument(
        "--threads", type=bounded_int(1, 1024), help="torch CPU threads, 1-1024 (default: torch's)"
    )
    parser.add_argument("--resume", action="store_true", help="continue from --out/last.pt")
    parser.add_argument(
        "--no-mirror-average",
        dest="mirror_average",
        action="store_false",
        help="score each test strip alone, not averaged with its left-right mirror image",
    )
    parser.add_argument("--json", action="store_true", help="print the result row as JSON")
    return _cmd_train


def _check_train_out(args) -> Path:
    from locmap.errors import ConfigError, OutputPathError
    from locmap.outputs import check_output_dir

    if args.resume and args.force:
        raise ConfigError("--resume and --force: pass one (continue the run, or replace it)")
    inputs = {"--dataset": _dataset_file(args.dataset), "--weights": args.weights}
    out = check_output_dir(
        args.out, option="--out", inputs=inputs, resume=args.resume, force=args.force
    )
    if args.force:
        _check_replaceable(out, _TRAIN_FILES, "train")
    if args.weights is not None and not Path(args.weights).is_file():
        from locmap.errors import DatasetFormatError

        raise DatasetFormatError("no such weights file", path=args.weights, field="--weights")
    if args.resume and _holds_files(out) and not (out / "last.pt").is_file():
        raise OutputPathError(
            "holds no last.pt to continue (not a train run?); pass --force to replace it",
            path=out,
            option="--out",
        )
    return out


def _cmd_train(args: argparse.Namespace) -> int:
    """Check, load, split; train (in place, or in a staged folder with --force); report.

    A new run writes its checkpoints into ``--out`` as it goes, so that an interrupted run
    can be continued with ``--resume``; ``--force`` on an existing run trains in a staging
    folder beside it that replaces it only when everything (report included) is written.
    The report files are written all-or-nothing in every case.
    """
    from locmap.outputs import StagedOutputs
    from traversability.learn.report import write_report
    from traversability.learn.scoring import _resolve_device
    from traversability.learn.train import TrainConfig

    out = _check_train_out(args)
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
    _resolve_device(cfg.device)  # no CUDA: one line now, not after reading the data
    import torch

    if args.threads:
        torch.set_num_threads(args.threads)
    ds = _load_dataset(args.dataset)
    train_idx, test_idx, notes = _split(ds, args)
    staged = args.force and _holds_files(out)
    with StagedOutputs() as outputs:
        run_dir = outputs.dir(out) if staged else out
        row = _train_and_score(ds, cfg, args, run_dir, train_idx, test_idx, notes)
        files = None if staged else outputs  # a staged folder is swapped in whole
        meta = _meta(ds, args, train_idx, test_idx, notes)
        write_report([row], run_dir, meta=meta, outputs=files)
        _time_histogram(ds, run_dir, files)
    _print_train(row, args, notes)
    return 0


def _train_and_score(ds, cfg, args, run_dir, train_idx, test_idx, notes) -> dict:
    from traversability.learn import report, scoring
    from traversability.learn.train import train_model

    result = train_model(ds, cfg, run_dir, train_idx=train_idx, resume=args.resume)
    notes += result.notes
    mirror = args.mirror_average
    row = scoring.evaluate(result.model, ds, test_idx, device=args.device, mirror_average=mirror)
    if row["task"] == "regression" and not row["n"]:
        notes.append(f"no successful strip in the test part: the time RMSE is {_NA}")
    row.update(
        report.time_inference(
            result.model, min_time_s=1.0, repeats=2, device=args.device, mirror_average=mirror
        )
    )
    row["training"] = result.summary()
    return row


def _print_train(row: dict, args, notes) -> None:
    from traversability.learn.report import jsonable

    if args.json:
        print(json.dumps(jsonable(row), default=str))
        return
    if row["task"] == "classification":
        print(
            f"{row['model']}: accuracy {_fmt(100 * row['accuracy'], '.2f', ' %')} (balanced "
            f"{_fmt(100 * row['balanced_accuracy'], '.2f', ' %')}, AUC {_fmt(row['auc'], '.4f')}"
            f"; always positive {_fmt(100 * row['positive_rate'], '.2f', ' %')}), "
            f"{row['strips_per_s']:.0f} strips/s -> {args.out}"
        )
    else:
        print(
            f"{row['model']}: time RMSE {_fmt(row['rmse_s'], '.3f', ' s')}, MAE "
            f"{_fmt(row['mae_s'], '.3f', ' s')} (predict-the-mean "
            f"{_fmt(row['rmse_mean_s'], '.3f', ' s')}) -> {args.out}"
        )
    _print_notes(notes)


def configure_baselines(parser: argparse.ArgumentParser):
    """fit the thesis baselines (max/mean height, UPD-like MLP, roughness) ordinary and optimal"""  # noqa: D400, D403
    from traversability.learn.baselines import available_baselines

    parser.description = (
        "Fit every baseline on the training part ('ordinary') and on the test part itself "
        "('optimal', the upper bound), score both on the test part, and write report.json, "
        "report.md and figures into --out (all at once, when everything is done; an existing "
        "folder only with --force). Example: locmap baselines --dataset strips.h5 "
        "--out runs/baselines/"
    )
    _add_data_args(parser)
    parser.add_argument(
        "--method",
        action="append",
        choices=available_baselines(),
        help="baseline (repeatable; default all)",
    )
    parser.add_argument("--upd-max-iter", type=positive_int, default=200, help="MLP epochs (200)")
    return _cmd_baselines


def _cmd_baselines(args: argparse.Namespace) -> int:
    from locmap.outputs import StagedOutputs, check_output_dir
    from traversability.learn.baselines import BASELINES, run_baselines
    from traversability.learn.report import format_markdown, write_report

    out = check_output_dir(
        args.out,
        option="--out",
        inputs={"--dataset": _dataset_file(args.dataset)},
        force=args.force,
        resume_flag=None,
    )
    if args.force:
        _check_replaceable(out, _REPORT_FILES, "baselines")
    ds = _load_dataset(args.dataset)
    train_idx, test_idx, notes = _split(ds, args)
    rows = run_baselines(
        ds.subset(train_idx),
        ds.subset(test_idx),
        methods=tuple(args.method or BASELINES),
        random_state=args.seed,
        upd_max_iter=args.upd_max_iter,
    )
    for r in rows:
        notes += [f"{r['model']} ({r['fit']}, {r['task']}): {n}" for n in r.get("notes", ())]
    table = format_markdown(rows)
    with StagedOutputs() as outputs:
        run_dir = outputs.dir(out)
        write_report(rows, run_dir, meta=_meta(ds, args, train_idx, test_idx, notes))
        _time_histogram(ds, run_dir)
    print(table, end="")
    _print_notes(notes)
    return 0


def configure_compare(parser: argparse.ArgumentParser):
    """the compact CNN against every baseline over seeds, with McNemar and bootstrap tests"""  # noqa: D400, D403
    from traversability.learn.baselines import available_baselines

    parser.description = (
        "Split a StripDataset once, train the compact CNN (classification and time) for each "
        "seed, fit every baseline ordinary and optimal, score all on the same test strips and "
        "write the scores, the exact McNemar tests, paired bootstrap intervals and the mean "
        "with its 95 %% interval over seeds to --out (.json) and a table beside it (.md). "
        "--transfer scores the same models on all strips of another world. Example: locmap "
        "compare --dataset strips.h5 --out compare.json --threads 2"
    )
    parser.add_argument(
        "--dataset", required=True, help="StripDataset HDF5 file, or synthetic:N[:SEED]"
    )
    parser.add_argument("--out", required=True, help="result .json (a .md table beside it)")
    parser.add_argument(
        "--seeds", type=seed, nargs="+", default=[0, 1, 2], help="training seeds (0 1 2)"
    )
    parser.add_argument("--split", choices=("stratified", "region"), default="stratified")
    parser.add_argument("--test-fraction", type=open_fraction, default=0.2, help="test part (0.2)")
    parser.add_argument("--split-seed", type=seed, default=0, help="seed of the split (0)")
    parser.add_argument("--block", type=positive_float, default=20.0, help="region block edge in m")
    parser.add_argument("--epochs", type=positive_int, default=30, help="CNN epochs (30)")
    parser.add_argument("--patience", type=positive_int, default=8, help="early stopping (8)")
    parser.add_argument(
        "--train",
        action="append",
        metavar="KEY=VALUE",
        help="another training option of the CNN (a TrainConfig field, TOML value), e.g. "
        "ema_decay=0.99 or shift_cells=0 (repeatable)",
    )
    parser.add_argument(
        "--members",
        type=bounded_int(1, 20),
        default=1,
        help="CNNs per task and seed, their outputs averaged (an ensemble; default 1)",
    )
    parser.add_argument(
        "--threads", type=bounded_int(1, 1024), default=None, help="torch CPU threads"
    )
    parser.add_argument("--n-boot", type=positive_int, default=2000, help="bootstrap resamples")
    parser.add_argument("--transfer", help="another world's StripDataset, scored whole")
    parser.add_argument(
        "--method",
        action="append",
        choices=available_baselines(),
        help="baseline (repeatable; default all)",
    )
    return _cmd_compare


def _train_options(args: argparse.Namespace) -> dict:
    """``--train key=value`` items as TrainConfig fields (the task and seed are compare's)."""
    from locmap.config import parse_override
    from locmap.errors import ConfigError

    options: dict = {}
    for item in args.train or ():
        key, value = parse_override(item)
        if key in ("task", "seed", "epochs", "patience"):
            raise ConfigError(f"--train {item!r}: {key} is set by compare (or its own option)")
        options[key] = value
    return options


def _cmd_compare(args: argparse.Namespace) -> int:
    """Check the outputs, compare, then write the JSON and the table together."""
    from locmap.config import replace
    from locmap.outputs import StagedOutputs, check_output_file
    from traversability.learn.compare import compare_models, format_markdown
    from traversability.learn.report import jsonable
    from traversability.learn.train import TrainConfig

    inputs = {"--dataset": _dataset_file(args.dataset)}
    if args.transfer:
        inputs["--transfer"] = args.transfer
    out = Path(args.out)
    check_output_file(out, option="--out", inputs=inputs)
    md = out.with_suffix(".md")
    check_output_file(md, option="--out (its .md table)", inputs=inputs)
    cfg = replace(TrainConfig(), epochs=args.epochs, patience=args.patience, **_train_options(args))
    cfg.validate()
    ds = _load_dataset(args.dataset)
    other = _load_dataset(args.transfer) if args.transfer else None
    if args.threads:
        import torch

        torch.set_num_threads(args.threads)
    result = compare_models(
        ds,
        seeds=args.seeds,
        split=args.split,
        test_fraction=args.test_fraction,
        split_seed=args.split_seed,
        block_m=args.block,
        train=cfg,
        transfer=other,
        methods=args.method,
        n_boot=args.n_boot,
        members=args.members,
    )
    result["dataset"] = str(args.dataset)
    if other is not None:
        result["transfer"]["dataset"] = str(args.transfer)
    text = format_markdown(result)
    with StagedOutputs() as staged:
        staged.file(out).write_text(json.dumps(jsonable(result), indent=1) + "\n")
        staged.file(md).write_text(text)
    print(text, end="")
    return 0
