"""The true map's k-fold cross-validation (locmap.study.crossval)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from locmap.config import replace
from locmap.errors import ConfigError
from locmap.study import run_study
from locmap.study.config import ModelSpec, StudyConfig, resolve_study
from locmap.study.crossval import fold_indices
from locmap.study.report import read_csv
from locmap.study.stages import _split, load_predictions


def _labels(n_pos: int, n_neg: int):
    class _DS:  # what fold_indices reads of a StripDataset
        success = np.r_[np.ones(n_pos, bool), np.zeros(n_neg, bool)]

        def __len__(self):
            return len(self.success)

    return _DS()


def _demo_cv(**kw) -> StudyConfig:
    """lunar-demo-v2's first 200 shipped trials, the true map, 3 folds, one-epoch nets."""
    cfg = StudyConfig(
        name="cv",
        localizers=(),
        true_map=True,
        baselines=("mean-height", "roughness"),
        models=(ModelSpec("compact", train={"epochs": 1, "batch_size": 16}),),
        workers=1,
        crossval_folds=3,
        n_boot=200,
    )
    return replace(cfg, **{"trials.max_trials": 200, "trials.verify": 0, **kw})


def test_folds_partition_the_strips_around_the_shared_test_part():
    res = resolve_study(replace(StudyConfig(), crossval_folds=5))
    ds = _labels(300, 100)
    folds = fold_indices(ds, res)
    assert len(folds) == 5
    everything = np.sort(np.concatenate(folds))
    np.testing.assert_array_equal(everything, np.arange(len(ds)))  # disjoint and complete
    _, test_idx = _split(ds.success, res.config)
    np.testing.assert_array_equal(folds[0], np.sort(test_idx))  # fold 0: the shared test part
    for f in folds:  # 20 % each, stratified: 60 traversable and 20 not, to one strip
        assert len(f) == 80
        assert abs(int(ds.success[f].sum()) - 60) <= 1
    again = fold_indices(ds, res)
    assert all(np.array_equal(a, b) for a, b in zip(folds, again, strict=True))


def test_too_few_strips_of_a_class_is_said_in_one_line():
    res = resolve_study(replace(StudyConfig(), crossval_folds=5))
    with pytest.raises(ConfigError, match=r"crossval_folds: 5 folds need at least 4 .* has 2"):
        fold_indices(_labels(50, 3), res)


@pytest.mark.parametrize("bad", [1, -1, 21, 2.5, True, "5"])
def test_the_number_of_folds_is_checked_before_any_work(bad):
    with pytest.raises(ConfigError, match=r"crossval_folds: expected 0 \(off\) or an integer"):
        resolve_study(StudyConfig(crossval_folds=bad))
    with pytest.raises(ConfigError, match=r"crossval_folds: expected"):  # and as an override
        resolve_study(replace(StudyConfig(), crossval_folds=bad))


@pytest.fixture(scope="module")
def cv_study(tmp_path_factory):
    root = tmp_path_factory.mktemp("cv")
    return root, run_study(_demo_cv(), root, progress=False)


def test_every_strip_is_scored_once_out_of_fold(cv_study):
    root, result = cv_study
    out = result.out_dir
    rows = result.intervals["crossval"]["rows"]
    gaps = result.intervals["crossval"]["gaps"]
    on_file = read_csv(out / "crossval.csv")  # the same, to the CSV's 6 digits
    assert [r["method"] for r in on_file] == [r["method"] for r in rows]
    for a, b in zip(on_file, rows, strict=True):
        assert a["accuracy"] == pytest.approx(b["accuracy"], rel=1e-5)
    assert len(read_csv(out / "crossval_gaps.csv")) == len(gaps)
    assert {(r["method"], r["fit"]) for r in rows} >= {
        ("compact", "trained"), ("roughness", "ordinary"), ("mean-height", "ordinary"),
    }  # fmt: skip
    (merged,) = list((root / "cache" / "crossval").glob("*/predictions.npz"))
    labels, outs = load_predictions(merged)
    n = len(labels["trial_id"])
    assert all(r["n_test"] == n for r in rows)
    assert np.all(np.diff(labels["trial_id"]) > 0)  # each trial once, sorted
    # the shared split's test part comes from the true-map chain's own stage: the same values
    (chain_bl,) = [p for p in (root / "cache" / "baselines").glob("*/predictions.npz")]
    test_lab, test_outs = load_predictions(chain_bl)
    pos = np.searchsorted(labels["trial_id"], test_lab["trial_id"])
    key = ("roughness", "ordinary", "classification")
    np.testing.assert_array_equal(outs[key]["score"][pos], test_outs[key]["score"])
    assert len(test_lab["trial_id"]) < n  # and the folds add the rest
    # the point estimates are the plain scores of the merged outputs (independent recount)
    y = labels["success"].astype(bool)
    for method, fit in (("compact", "trained"), ("roughness", "ordinary")):
        row = next(r for r in rows if r["method"] == method and r["fit"] == fit)
        pred = outs[(method, fit, "classification")]["pred"] > 0.5
        assert row["accuracy"] == pytest.approx(np.mean(pred == y), abs=1e-12)
        assert row["accuracy_low"] <= row["accuracy"] <= row["accuracy_high"]
        assert math.isnan(row["time_rmse_s"])  # the time stays on the shared split
    assert {task for (_m, _f, task) in outs} == {"classification"}
    # the gap against the best baseline, with its interval, and in the headline
    acc = next(g for g in gaps if g["metric"] == "accuracy")
    best = max((r for r in rows if r["fit"] == "ordinary"), key=lambda r: r["accuracy"])
    assert acc["best_baseline"] == best["method"]
    cnn = next(r for r in rows if r["method"] == "compact")
    assert acc["gap"] == pytest.approx(cnn["accuracy"] - best["accuracy"], abs=1e-12)
    assert acc["gap_low"] <= acc["gap"] <= acc["gap_high"]
    (line,) = (out / "headline.txt").read_text().splitlines()
    assert f"3-fold on the true map ({n} strips)" in line
    assert "### The true map, cross-validated" in (out / "summary.md").read_text()


def test_a_rerun_reuses_the_folds(cv_study):
    root, first = cv_study
    again = run_study(_demo_cv(), root, progress=False)
    assert first.cache_misses.get("fold") == 2  # folds 1 and 2; fold 0 is the chain's
    assert again.cache_misses == {}
    assert (again.out_dir / "crossval.csv").read_bytes() == (
        first.out_dir / "crossval.csv"
    ).read_bytes()


def test_a_world_too_small_to_fold_is_said_in_the_summary(tmp_path):
    cfg = StudyConfig(
        name="t", worlds=("tiny-v0",), localizers=(), true_map=True, baselines=("mean-height",),
        models=(), workers=1, crossval_folds=3,
    )  # fmt: skip
    result = run_study(cfg, tmp_path, progress=False)
    assert not (result.out_dir / "crossval.csv").exists()
    assert (
        "tiny-v0: not cross-validated: crossval_folds: 3 folds need at least 2"
        in (result.out_dir / "summary.md").read_text()
    )
