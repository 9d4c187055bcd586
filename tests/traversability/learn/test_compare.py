"""traversability.learn.compare: the CNN-against-baselines headline with its paired tests.

Checked against what the result must satisfy whatever the models learn: the references are
recomputed from the split, each seed's accuracy gap equals the McNemar discordant counts over
the test size, the summary's means are the per-seed means, the same seeds give the same bytes.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from locmap.cli import main
from locmap.errors import InputError
from traversability.data.dataset import stratified_split
from traversability.data.dataset_io import write_strip_dataset
from traversability.data.synthetic import make_synthetic_strips
from traversability.learn.compare import compare_models, format_markdown
from traversability.learn.train import TrainConfig

FAST = TrainConfig(epochs=1, patience=1, batch_size=32)
METHODS = ("max-height", "roughness")


@pytest.fixture(scope="module")
def data():
    return make_synthetic_strips(160, seed=0), make_synthetic_strips(60, seed=1)


@pytest.fixture(scope="module")
def result(data):
    ds, other = data
    return compare_models(ds, seeds=(0, 1), train=FAST, methods=METHODS, transfer=other, n_boot=50)


def test_references_are_those_of_the_split(data, result):
    ds, _ = data
    train_idx, test_idx = stratified_split(ds, 0.2, seed=0)
    test, train = ds.subset(test_idx), ds.subset(train_idx)
    info = result["test"]
    assert info["n_test"] == len(test) and info["n_train"] == len(train)
    assert info["test_failures"] == int((~test.success).sum())
    assert info["always_traversable_accuracy"] == pytest.approx(test.success.mean())
    mean_t = train.time_s[train.success].mean()
    rmse = np.sqrt(np.mean((test.time_s[test.success] - mean_t) ** 2))
    assert info["predict_mean_time_rmse_s"] == pytest.approx(rmse)


def test_each_accuracy_gap_is_the_mcnemar_split_over_the_test_size(result):
    n = result["test"]["n_test"]
    for row in result["per_seed"]:
        cnn = row["scores"]["cnn"]["accuracy"]
        for name, m in row["mcnemar"].items():
            gap = cnn - row["scores"][name]["accuracy"]
            assert gap == pytest.approx((m["a_only"] - m["b_only"]) / n)
            assert 0.0 < m["p_value"] <= 1.0
        assert set(row["mcnemar"]) == {f"{m}/{f}" for m in METHODS for f in ("ordinary", "optimal")}


def test_the_summary_is_the_mean_over_seeds(result):
    rows, s = result["per_seed"], result["summary"]
    accs = [r["scores"]["cnn"]["accuracy"] for r in rows]
    assert s["cnn"]["accuracy"]["mean"] == pytest.approx(np.mean(accs))
    assert s["cnn"]["accuracy"]["n"] == 2
    best = [r["scores"][r["best_baseline"]["auc"]]["auc"] for r in rows]
    assert s["best_baseline"]["auc"]["mean"] == pytest.approx(np.mean(best))
    for r in rows:  # the best baseline is the best of all fits, optimal included
        aucs = [v["auc"] for k, v in r["scores"].items() if k != "cnn"]
        assert r["scores"][r["best_baseline"]["auc"]]["auc"] == max(aucs)
        lo, hi = r["auc_gap_bootstrap"]["low"], r["auc_gap_bootstrap"]["high"]
        assert lo <= r["auc_gap_bootstrap"]["estimate"] <= hi


def test_transfer_scores_the_whole_other_dataset(data, result):
    _, other = data
    t = result["transfer"]
    assert t["n"] == len(other) and t["failures"] == int((~other.success).sum())
    # optimal fits are fitted on the in-world test part: they have no transfer score
    assert set(t["models"]) == {"cnn"} | {f"{m}/ordinary" for m in METHODS}
    change = [
        tr["scores"]["cnn"]["accuracy"] - r["scores"]["cnn"]["accuracy"]
        for tr, r in zip(t["per_seed"], result["per_seed"], strict=True)
    ]
    assert t["cnn_accuracy_change"]["mean"] == pytest.approx(np.mean(change))
    assert "Transfer" in format_markdown(result)


def test_an_ensemble_is_the_mean_of_its_members_outputs(data):
    """members=2: the CNN's scores are those of the two nets' averaged outputs, recomputed."""
    from sklearn.metrics import roc_auc_score

    from locmap.config import replace
    from locmap.errors import ConfigError
    from traversability.learn.compare import member_seeds
    from traversability.learn.scoring import predict
    from traversability.learn.train import train_model

    ds, _ = data
    res = compare_models(ds, seeds=(1,), train=FAST, methods=METHODS, n_boot=20, members=2)
    assert res["train"]["members"] == 2 and member_seeds(1, 2) == [2, 3]
    tr, te = stratified_split(ds, 0.2, seed=0)
    test = ds.subset(te)
    prob, time_s = [], []
    for s in (2, 3):
        for task, out in (("classification", prob), ("regression", time_s)):
            net = train_model(ds, replace(FAST, task=task, seed=s), train_idx=tr).model
            out.append(predict(net, test))
    p, t = np.mean(prob, 0), np.mean(time_s, 0)
    cnn = res["per_seed"][0]["scores"]["cnn"]
    y = test.success
    assert cnn["accuracy"] == pytest.approx(np.mean((p > 0.5) == y), abs=1e-12)
    assert cnn["auc"] == pytest.approx(roc_auc_score(y, p), abs=1e-12)
    rmse = np.sqrt(np.mean((t[y] - test.time_s[y]) ** 2))
    assert cnn["time_rmse_s"] == pytest.approx(rmse, rel=1e-9)
    assert "(2 nets averaged)" in format_markdown(res)
    single = compare_models(ds, seeds=(1,), train=FAST, methods=METHODS, n_boot=20)
    assert single["per_seed"][0]["scores"]["cnn"] != cnn
    with pytest.raises(ConfigError, match="members"):
        compare_models(ds, seeds=(1,), train=FAST, methods=METHODS, members=0)


def test_a_test_part_without_failures_is_refused():
    ds = make_synthetic_strips(40, seed=0)
    ds = ds.subset(np.flatnonzero(ds.success))
    with pytest.raises(InputError, match="failures"):
        compare_models(ds, seeds=(0,), train=FAST, methods=METHODS)


def test_the_command_writes_json_and_markdown_and_is_deterministic(tmp_path, data, capsys):
    ds, _ = data
    path = tmp_path / "strips.h5"
    write_strip_dataset(path, ds.subset(np.arange(120)))
    args = ["compare", "--dataset", str(path), "--seeds", "0", "--epochs", "1", "--n-boot", "20"]
    args += [a for m in METHODS for a in ("--method", m)]
    assert main([*args, "--out", str(tmp_path / "a.json")]) == 0
    assert main([*args, "--out", str(tmp_path / "b.json")]) == 0
    a = json.loads((tmp_path / "a.json").read_text())
    b = json.loads((tmp_path / "b.json").read_text())
    a.pop("wall_s"), b.pop("wall_s")
    assert a == b
    assert "| compact CNN |" in (tmp_path / "a.md").read_text()
    # an output that is the input: one line, nothing written
    capsys.readouterr()
    assert main([*args, "--out", str(path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--out" in err[0]
    # --train: another training option, recorded in the result
    assert a["train"]["shift_cells"] == 1 and a["train"]["epochs"] == 1
    assert main([*args, "--train", "shift_cells=0", "--out", str(tmp_path / "c.json")]) == 0
    c = json.loads((tmp_path / "c.json").read_text())
    assert c["train"]["shift_cells"] == 0 and c["per_seed"] != a["per_seed"]
    for bad in ("no_such_option=1", "shift_cells=-1", "seed=3", "ema_decay"):
        capsys.readouterr()
        assert main([*args, "--train", bad, "--out", str(tmp_path / "d.json")]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and not (tmp_path / "d.json").exists(), (bad, err)
