"""``locmap train`` / ``baselines`` on hostile input (issue 20): nothing lost, nothing crashes.

Output folders are refused or replaced all-or-nothing, checkpoints are byte-identical for the
same seed, every number is checked before any work, small data sets fall back (and say so)
or name their minimum, and garbage (all-NaN strips) is refused rather than scored "nan".
"""

from __future__ import annotations

import io
import json
import zipfile

import numpy as np
import pytest

from locmap.cli import main
from locmap.errors import ConfigError
from traversability.data.dataset_io import write_strip_dataset
from traversability.data.synthetic import make_synthetic_strips

TINY = '{"widths": [4, 8, 8], "depths": [0, 1, 1]}'


@pytest.fixture(autouse=True)
def _fast_timing(monkeypatch):
    """The inference timing runs >= 2 s per call; these tests do not look at its numbers."""
    import traversability.learn.report as report

    def fake(net, **kw):
        return {"strips_per_s": 1000.0, "ms_per_strip": 1.0, "batch_size": 1, "threads": 1}

    monkeypatch.setattr(report, "time_inference", fake)


def _strips(n=40, seed=0):
    return make_synthetic_strips(n, seed=seed)


def _write(tmp_path, ds, name="strips.h5"):
    return write_strip_dataset(tmp_path / name, ds)


def _small_one_failure(tmp_path, n_ok=11):
    """``n_ok`` traversable strips and one failure: too few to stratify."""
    ds = _strips(60)
    ok, bad = np.flatnonzero(ds.success)[:n_ok], np.flatnonzero(~ds.success)[:1]
    return _write(tmp_path, ds.subset(np.sort(np.concatenate([ok, bad]))), "small.h5")


def _all_nan(tmp_path):
    ds = _strips(20)
    ds.strips[:] = np.nan
    return _write(tmp_path, ds, "nan.h5")


def _run(argv, capsys):
    capsys.readouterr()
    try:
        rc = main(argv)
    except SystemExit as exc:
        rc = exc.code
    out = capsys.readouterr()
    return rc, out.out, out.err


def _train(data, out, *extra):
    return [
        "train",
        "--dataset",
        str(data),
        "--out",
        str(out),
        "--epochs",
        "1",
        "--batch-size",
        "16",
        "--model-kwargs",
        TINY,
        *extra,
    ]


def _baselines(data, out, *extra):
    base = ["baselines", "--dataset", str(data), "--out", str(out), "--upd-max-iter", "3"]
    return [*base, *extra]


def _snapshot(folder):
    return {str(p.relative_to(folder)): p.read_bytes() for p in folder.rglob("*") if p.is_file()}


def _no_temporaries(tmp_path):
    return not [p for p in tmp_path.rglob(".*")]


# ---------------------------------------------------------------------------- item 1


def test_train_refuses_a_finished_run_without_resume_or_force(tmp_path, capsys):
    data = _write(tmp_path, _strips())
    out = tmp_path / "run"
    assert _run(_train(data, out), capsys)[0] == 0
    before = _snapshot(out)
    assert {"best.pt", "last.pt", "report.json"} <= set(before)
    rc, _, err = _run(_train(data, out, "--seed", "5"), capsys)
    assert rc == 2 and len(err.strip().splitlines()) == 1, err
    assert str(out) in err and "--resume" in err and "--force" in err
    assert _snapshot(out) == before


def test_train_force_swaps_the_new_run_in_only_when_it_finished(tmp_path, capsys):
    data = _write(tmp_path, _strips())
    out = tmp_path / "run"
    assert _run(_train(data, out), capsys)[0] == 0
    before = _snapshot(out)
    junk = tmp_path / "junk.pt"
    junk.write_text("not a weights file")
    # fails inside the run (its staging folder exists by then): the old run stays as it was
    rc, _, err = _run(_train(data, out, "--force", "--weights", str(junk)), capsys)
    assert rc == 2 and len(err.strip().splitlines()) == 1 and "junk.pt" in err, err
    assert _snapshot(out) == before and _no_temporaries(tmp_path)
    # an interruption (Ctrl-C) during the run leaves it too
    import traversability.learn.scoring as scoring

    real = scoring.evaluate

    def interrupted(*a, **k):
        raise KeyboardInterrupt

    scoring.evaluate = interrupted
    try:
        assert _run(_train(data, out, "--force", "--seed", "3"), capsys)[0] == 130
    finally:
        scoring.evaluate = real
    assert _snapshot(out) == before and _no_temporaries(tmp_path)
    # --force replaces a whole folder: one that holds files no run writes is refused
    (out / "notes.txt").write_text("mine")
    before = _snapshot(out)
    rc, _, err = _run(_train(data, out, "--force"), capsys)
    assert rc == 2 and "notes.txt" in err and len(err.strip().splitlines()) == 1, err
    assert _snapshot(out) == before
    (out / "notes.txt").unlink()
    # a finished --force run replaces the whole folder
    (out / "rmse.png").write_bytes(b"from an older regression run")
    rc, _, err = _run(_train(data, out, "--force", "--seed", "3"), capsys)
    assert rc == 0, err
    after = _snapshot(out)
    assert "rmse.png" not in after and {"best.pt", "last.pt", "report.json"} <= set(after)
    assert json.loads(after["report.json"])["meta"]["seed"] == 3
    assert _no_temporaries(tmp_path)


def test_train_resume_and_force_together_and_resume_of_a_foreign_folder(tmp_path, capsys):
    data = _write(tmp_path, _strips())
    rc, _, err = _run(_train(data, tmp_path / "run", "--resume", "--force"), capsys)
    assert rc == 2 and "--resume" in err and "--force" in err and len(err.splitlines()) == 1
    other = tmp_path / "other"
    other.mkdir()
    (other / "report.json").write_text("{}")
    rc, _, err = _run(_train(data, other, "--resume"), capsys)
    assert rc == 2 and "last.pt" in err and str(other) in err, err
    assert _snapshot(other) == {"report.json": b"{}"}


def test_baselines_output_discipline(tmp_path, capsys):
    data = _write(tmp_path, _strips())
    out = tmp_path / "b"
    assert _run(_baselines(data, out, "--method", "max-height"), capsys)[0] == 0
    before = _snapshot(out)
    assert "report.json" in before
    rc, _, err = _run(_baselines(data, out, "--method", "roughness"), capsys)
    assert rc == 2 and str(out) in err and "--force" in err and "--resume" not in err, err
    assert _snapshot(out) == before
    # a late failure with --force (garbage data) leaves the old report
    rc, _, err = _run(_baselines(_all_nan(tmp_path), out, "--force"), capsys)
    assert rc == 2 and len(err.strip().splitlines()) == 1, err
    assert _snapshot(out) == before and _no_temporaries(tmp_path)
    rc, _, _ = _run(_baselines(data, out, "--method", "roughness", "--force"), capsys)
    assert rc == 0
    rows = json.loads((out / "report.json").read_text())["rows"]
    assert {r["model"] for r in rows} == {"roughness"} and _no_temporaries(tmp_path)


@pytest.mark.parametrize("command", ["train", "baselines"])
def test_an_unusable_output_is_one_line_before_any_work(tmp_path, capsys, command):
    data = _write(tmp_path, _strips(12))
    blocker = tmp_path / "a-file"
    blocker.write_text("x")
    argv = (_train if command == "train" else _baselines)(data, blocker)
    rc, _, err = _run(argv, capsys)
    assert rc == 2 and len(err.strip().splitlines()) == 1 and str(blocker) in err, err
    argv = (_train if command == "train" else _baselines)(data, tmp_path)
    rc, _, err = _run([*argv, "--force"], capsys)
    assert rc == 2 and "--dataset" in err, err  # the output folder holds the input


# ---------------------------------------------------------------------------- item 2


def test_checkpoints_are_byte_identical_for_the_same_seed(tmp_path):
    from traversability.data.dataset import stratified_split
    from traversability.learn.checkpoints import load_checkpoint, load_trained_model
    from traversability.learn.train import TrainConfig, train_model

    ds = _strips(48, seed=2)
    tr, _ = stratified_split(ds, 0.25, seed=0)
    cfg = TrainConfig(epochs=2, batch_size=16, model_kwargs={"widths": (4, 8, 8)}, seed=7)
    for name in ("a", "b"):
        train_model(ds, cfg, tmp_path / name, train_idx=tr, progress=False)
    for ckpt in ("best.pt", "last.pt"):
        a = (tmp_path / "a" / ckpt).read_bytes()
        assert a == (tmp_path / "b" / ckpt).read_bytes(), ckpt
        names = zipfile.ZipFile(io.BytesIO(a)).namelist()
        assert all(n.startswith("archive/") for n in names), names  # no temp file's name
    load_trained_model(tmp_path / "a" / "best.pt")  # torch.load(weights_only=True)
    assert "optimizer_state" in load_checkpoint(tmp_path / "a" / "last.pt")
    # interrupted after the first epoch and resumed: the same bytes as the run in one go
    train_model(ds, cfg, tmp_path / "c", train_idx=tr, progress=False, callback=lambda r: True)
    res = train_model(ds, cfg, tmp_path / "c", train_idx=tr, resume=True, progress=False)
    assert (tmp_path / "c" / "last.pt").read_bytes() == (tmp_path / "a" / "last.pt").read_bytes()
    assert len(res.history) == 2 and res.train_seconds > 0
    assert all(h["seconds"] >= 0 for h in res.history)  # wall times live beside, in timing.json


# ---------------------------------------------------------------------------- item 3


@pytest.mark.parametrize(
    ("extra", "needle"),
    [
        (["--seed", "-1"], "--seed"),
        (["--seed", "4294967296"], "--seed"),
        (["--epochs", "0"], "--epochs"),
        (["--batch-size", "-2"], "--batch-size"),
        (["--lr", "-1e-3"], "--lr"),
        (["--lr", "nan"], "--lr"),
        (["--patience", "0"], "--patience"),
        (["--test-fraction", "0"], "--test-fraction"),
        (["--test-fraction", "1"], "--test-fraction"),
        (["--test-fraction", "inf"], "--test-fraction"),
        (["--block", "0"], "--block"),
        (["--max-time", "-5"], "--max-time"),
        (["--max-train-samples", "1"], "--max-train-samples"),
        (["--threads", "0"], "--threads"),
        (["--model-kwargs", '{"widths": "abc"}'], "widths"),
        (["--model-kwargs", '{"widths": [8, "x", 8]}'], "widths"),
        (["--model-kwargs", '{"widths": [8, 0, 8]}'], "widths"),
        (["--model-kwargs", '{"nope": 1}'], "nope"),
        (["--model-kwargs", '{"row_bands": 99}'], "row_bands"),
        (["--model-kwargs", '{"gradients": "yes"}'], "gradients"),
        (["--model-kwargs", '{"in_chans": 3}'], "in_chans"),
        (["--model-kwargs", '{"widths": [100000, 100000, 100000]}'], "parameters"),
        (["--weights", "/no/such/weights.pt"], "--weights"),
        (["--device", "tpu"], "device"),
    ],
)
def test_train_numbers_are_checked_before_any_work(tmp_path, capsys, extra, needle):
    out = tmp_path / "run"
    argv = [*_train("synthetic:30", out), *extra]
    rc, _, err = _run(argv, capsys)
    assert rc == 2, err
    assert len(err.strip().splitlines()) == 1 and needle in err, err
    assert "Traceback" not in err and not out.exists()


@pytest.mark.parametrize(
    ("extra", "needle"),
    [
        (["--upd-max-iter", "0"], "--upd-max-iter"),
        (["--seed", "-3"], "--seed"),
        (["--test-fraction", "-0.2"], "--test-fraction"),
    ],
)
def test_baselines_numbers_are_checked_before_any_work(tmp_path, capsys, extra, needle):
    out = tmp_path / "b"
    rc, _, err = _run([*_baselines("synthetic:30", out), *extra], capsys)
    assert rc == 2 and len(err.strip().splitlines()) == 1 and needle in err, err
    assert not out.exists()


@pytest.mark.parametrize("spec", ["synthetic:10:-1", "synthetic:0", "synthetic:x", "synthetic:1e9"])
def test_a_bad_synthetic_spec_is_one_line(tmp_path, capsys, spec):
    rc, _, err = _run(_baselines(spec, tmp_path / "b"), capsys)
    assert rc == 2 and len(err.strip().splitlines()) == 1 and "--dataset" in err, err


def test_train_config_checks_seed_and_model_kwargs():
    from traversability.learn.train import TrainConfig

    for bad in (-1, 2**32, 1.5, True):
        with pytest.raises(ConfigError, match="seed"):
            TrainConfig(seed=bad).validate()
    with pytest.raises(ConfigError, match="widths"):
        TrainConfig(model_kwargs={"widths": "abc"}).validate()
    with pytest.raises(ConfigError, match="depths"):
        TrainConfig(model_kwargs={"depths": [1, 1]}).validate()
    with pytest.raises(ConfigError, match="drop_path_rate"):
        TrainConfig(model="resnet50", model_kwargs={"drop_path_rate": "x"}).validate()
    with pytest.raises(ConfigError, match="dropout"):
        TrainConfig(dropout=1.5).validate()
    TrainConfig(model_kwargs={"widths": [8, 16, 16], "gradients": True}).validate()


# ---------------------------------------------------------------------------- item 4


def test_baselines_on_twelve_strips_with_one_failure(tmp_path, capsys):
    data = _small_one_failure(tmp_path)
    out = tmp_path / "b"
    rc, text, err = _run(_baselines(data, out), capsys)
    assert rc == 0, err
    assert "nan" not in text.lower() and "not stratified" in text, text
    meta = json.loads((out / "report.json").read_text())["meta"]
    assert any("not stratified" in n for n in meta["notes"]), meta
    assert any("early stopping" in n for n in meta["notes"]), meta


def test_train_on_twelve_strips_with_one_failure(tmp_path, capsys):
    data = _small_one_failure(tmp_path)
    rc, text, err = _run(_train(data, tmp_path / "run"), capsys)
    assert rc == 0, err
    assert "nan" not in text.lower(), text
    assert "not stratified" in text and "n/a" in text, text
    meta = json.loads((tmp_path / "run" / "report.json").read_text())["meta"]
    assert any("test part" in n for n in meta["notes"]), meta


def test_too_small_data_names_the_minimum(tmp_path, capsys):
    one = _write(tmp_path, _strips(8).subset([0]), "one.h5")
    for argv in (_baselines(one, tmp_path / "b"), _train(one, tmp_path / "t")):
        rc, _, err = _run(argv, capsys)
        assert rc == 2 and len(err.strip().splitlines()) == 1 and "at least" in err, err
    ok = np.flatnonzero(_strips(60).success)[:3]
    three = _write(tmp_path, _strips(60).subset(ok), "three.h5")
    rc, _, err = _run([*_train(three, tmp_path / "r"), "--task", "regression"], capsys)
    assert rc == 2 and "at least" in err and len(err.strip().splitlines()) == 1, err


def test_baselines_on_tiny_sets_never_crash(tmp_path, capsys):
    ds = _strips(60)
    ok, bad = np.flatnonzero(ds.success), np.flatnonzero(~ds.success)
    for rows in ([ok[0], bad[0]], [ok[0], ok[1], ok[2]], [bad[0], bad[1], bad[2], ok[0]]):
        data = _write(tmp_path, ds.subset(np.sort(rows)), "tiny.h5")
        out = tmp_path / "b"
        rc, text, err = _run(_baselines(data, out, "--force"), capsys)
        assert rc == 0, err
        assert "nan" not in text.lower(), text


def test_split_fallback_is_stratified_when_it_can_be():
    from traversability.data.dataset import stratified_split
    from traversability.learn.scoring import _split_indices

    y = np.array([True] * 30 + [False] * 10)
    tr, te, note = _split_indices(y, 0.2, seed=4)
    ref = stratified_split(y, 0.2, seed=4)
    assert note is None and np.array_equal(tr, ref[0]) and np.array_equal(te, ref[1])
    for y in (np.array([True] * 11 + [False]), np.array([True, False, False, True, True])):
        tr, te, note = _split_indices(y, 0.2, seed=0)
        assert "not stratified" in note and len(tr) and len(te)
        assert sorted([*tr, *te]) == list(range(len(y)))
    tr, te, note = _split_indices(np.array([True, False]), 0.9, seed=0)
    assert len(tr) == len(te) == 1


# ---------------------------------------------------------------------------- item 5


@pytest.mark.parametrize("command", ["train", "baselines"])
def test_all_nan_strips_are_refused(tmp_path, capsys, command):
    data = _all_nan(tmp_path)
    out = tmp_path / "o"
    rc, text, err = _run((_train if command == "train" else _baselines)(data, out), capsys)
    assert rc == 2 and len(err.strip().splitlines()) == 1, err
    assert "nan.h5" in err and "/strips" in err and "NaN" in err, err
    assert "nan %" not in text and not out.exists()


def test_one_class_in_the_test_part_prints_no_nan(tmp_path, capsys):
    ds = _strips(60)
    data = _write(tmp_path, ds.subset(np.flatnonzero(ds.success)[:30]), "ok.h5")
    rc, text, err = _run(_train(data, tmp_path / "run"), capsys)
    assert rc == 0, err
    assert "nan" not in text.lower() and "n/a" in text and "one class" in text, text
    rc, text, err = _run(_baselines(data, tmp_path / "b", "--method", "max-height"), capsys)
    assert rc == 0 and "nan" not in text.lower() and "n/a" in text, text


def test_markdown_says_n_a_for_an_undefined_score():
    from traversability.learn.report import classification_metrics, format_markdown

    row = {"model": "m", "fit": "trained", "task": "classification"}
    row.update(classification_metrics(np.ones(3, bool), np.array([0.9, 0.8, 0.2])))
    md = format_markdown([row])
    assert "nan" not in md.lower() and "n/a" in md


def test_a_regression_without_successful_test_strips_scores_n_a(tmp_path, capsys):
    import argparse

    from traversability.learn import cli
    from traversability.learn.scoring import evaluate, predict
    from traversability.learn.train import TrainConfig, train_model

    ds = _strips(40)
    cfg = TrainConfig(
        task="regression", epochs=1, batch_size=16, model_kwargs={"widths": (4, 8, 8)}
    )
    net = train_model(ds, cfg, progress=False).model
    failed = np.flatnonzero(~ds.success)
    assert predict(net, ds, failed[:0]).shape == (0,)
    row = evaluate(net, ds, failed)
    assert row["n"] == 0 and np.isnan(row["rmse_s"])
    cli._print_train(row, argparse.Namespace(json=False, out="x"), ["no successful strip"])
    text = capsys.readouterr().out
    assert "time RMSE n/a" in text and "nan" not in text.lower() and "note:" in text
