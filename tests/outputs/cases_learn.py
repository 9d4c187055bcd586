"""Output cases of the learn commands: ``train``, ``baselines`` and ``compare`` (see cases.py).

Inputs are tiny StripDatasets (synthetic strips written with ``write_strip_dataset``); the
late failures pass the output checks, read and split the data, and fail inside the run:
garbage strips (all NaN), a weights file that is not one, a regression without a single
successful strip to learn from, a dataset too small to split. With ``--force`` the run
works in a staging folder, so the old run folder must come through byte-identical.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from traversability.data.dataset_io import write_strip_dataset
from traversability.data.synthetic import make_synthetic_strips

from .cases import Case, Setup

_TINY = '{"widths": [4, 8, 8], "depths": [0, 1, 1]}'


def _datasets(tmp: Path) -> dict[str, Path]:
    ds = make_synthetic_strips(40, seed=0)
    garbage = ds.subset(np.arange(12))
    garbage.strips[:] = np.nan
    return {
        "good": write_strip_dataset(tmp / "strips.h5", ds.subset(np.arange(24))),
        "nan": write_strip_dataset(tmp / "nan.h5", garbage),
        "failures": write_strip_dataset(tmp / "failed.h5", ds.subset(np.flatnonzero(~ds.success))),
        "one": write_strip_dataset(tmp / "one.h5", ds.subset([0])),
    }


def _train(tmp: Path) -> Setup:
    data = _datasets(tmp)
    junk = tmp / "junk.pt"
    junk.write_bytes(b"not a weights file")
    base = ["train", "--epochs", "1", "--batch-size", "16", "--model-kwargs", _TINY]

    def argv(out, dataset="good", *extra):
        return [*base, "--dataset", str(data[dataset]), "--out", out, *extra]

    return Setup(
        argv=lambda out: argv(out),
        inputs=[data["good"], junk],
        late={
            "all-nan-strips": lambda out: argv(out, "nan", "--force"),
            "weights-not-a-checkpoint": lambda out: argv(
                out, "good", "--force", "--weights", str(junk)
            ),
            "regression-without-successes": lambda out: argv(
                out, "failures", "--force", "--task", "regression"
            ),
        },
    )


def _baselines(tmp: Path) -> Setup:
    data = _datasets(tmp)
    base = ["baselines", "--method", "max-height", "--upd-max-iter", "3"]

    def argv(out, dataset="good", *extra):
        return [*base, "--dataset", str(data[dataset]), "--out", out, *extra]

    return Setup(
        argv=lambda out: argv(out),
        inputs=[data["good"]],
        late={
            "all-nan-strips": lambda out: argv(out, "nan", "--force"),
            "too-few-strips": lambda out: argv(out, "one", "--force"),
        },
    )


def _compare(tmp: Path) -> Setup:
    data = _datasets(tmp)
    base = ["compare", "--seeds", "0", "--epochs", "1", "--n-boot", "5", "--method", "max-height"]

    def argv(out, dataset="good"):
        return [*base, "--dataset", str(data[dataset]), "--out", out]

    return Setup(
        argv=lambda out: argv(out),
        inputs=[data["good"]],
        late={
            "all-nan-strips": lambda out: argv(out, "nan"),
            "test-part-without-successes": lambda out: argv(out, "failures"),
        },
    )


CASES = [
    Case(
        "train",
        "dir",
        _train,
        late=("all-nan-strips", "weights-not-a-checkpoint", "regression-without-successes"),
        resume_flag="--resume",
    ),
    Case("baselines", "dir", _baselines, late=("all-nan-strips", "too-few-strips")),
    Case(
        "compare",
        "file",
        _compare,
        suffix=".json",
        late=("all-nan-strips", "test-part-without-successes"),
    ),
]
