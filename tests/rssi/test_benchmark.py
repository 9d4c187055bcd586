"""`locmap bench rssi` and rssi.benchmark on small synthetic files."""

from __future__ import annotations

import json

import numpy as np
import pytest

from locmap.cli import main
from locmap.errors import ConfigError
from rssi.benchmark import BenchConfig, cell_split, run_benchmark
from rssi.datasets import synthetic_ble, synthetic_uci_wifi, write_ble_ibeacon, write_uci_wifi

_TINY = ["--folds", "3", "--particles", "12", "--iterations", "8", "--epochs", "5"]
_TINY += ["--trees", "5", "--hidden", "6"]


def _json_rows(out: str) -> list[dict]:
    return [json.loads(line) for line in out.splitlines() if line.startswith("{")]


def test_bench_rssi_ble(tmp_path, capsys):
    ds = synthetic_ble(seed=1, n_columns=4, n_rows=3, samples_per_cell=8)
    data = write_ble_ibeacon(tmp_path / "ble.csv", ds.X, ds.labels, ds.dates)
    out_dir = tmp_path / "out"
    code = main(
        ["bench", "rssi", "--data", str(data), "--format", "ble", "--out", str(out_dir), *_TINY]
    )
    assert code == 0
    out = capsys.readouterr().out
    rows = _json_rows(out)
    scores = [r for r in rows if r["bench"] == "rssi"]
    seen = {(r["task"], r["protocol"], r["method"]) for r in scores}
    for m in ("bp", "elm", "fpg", "epfpg", "knn", "rf"):
        assert ("classification", "stratified-3-fold", m) in seen
        assert ("regression", "3-fold", m) in seen
        assert ("regression", "cell-50/50", m) in seen
    for r in scores:
        assert len(r["folds"]) == (1 if r["protocol"] == "cell-50/50" else 3)
        assert r["fit_s_mean"] > 0
        if r["metric"] == "accuracy":
            assert 0 <= r["mean"] <= 1
        else:
            assert r["mean"] >= 0
    conv = [r for r in rows if r["bench"] == "rssi_convergence"]
    to_bp = [r for r in conv if r["target"] == "bp_final"]
    assert len(to_bp) == 3 and all("epfpg_evals_to_target" in r for r in to_bp)
    vs = [r for r in conv if r["target"] == "epfpg_vs_fpg"]
    assert len(vs) == 3
    for r, b in zip(vs, to_bp):
        assert r["protocol"] == b["protocol"]
        assert r["at_1_budget"]["evals"] == 12 * 8 == b["epfpg_total_evals"]  # P x T
        assert r["at_1_budget"]["epfpg"] == pytest.approx(b["epfpg_final"])
        assert r["fpg_final"] == pytest.approx(b["fpg_final"])
    pngs = sorted(p.name for p in out_dir.glob("*.png"))
    assert "ble_classification_stratified-3-fold_convergence.png" in pngs
    assert len(pngs) == 6
    assert (out_dir / "ble_rssi_bench.jsonl").read_text().count("\n") == len(rows)
    assert "| method |" in out or "| dataset |" in out


def test_bench_rssi_uci_classification_only(tmp_path, capsys):
    ds = synthetic_uci_wifi(seed=2, n_per_room=15)
    data = write_uci_wifi(tmp_path / "wifi.txt", ds.X, ds.labels)
    args = ["bench", "rssi", "--data", str(data), "--format", "uci-wifi", "--no-table"]
    assert main(args + _TINY + ["--methods", "elm,knn,epfpg,fpg,bp"]) == 0
    rows = _json_rows(capsys.readouterr().out)
    tasks = {r.get("task") for r in rows if r["bench"] == "rssi"}
    assert tasks == {"classification"}  # the UCI file has no positions
    methods = {r["method"] for r in rows if r["bench"] == "rssi"}
    assert methods == {"elm", "knn", "epfpg", "fpg", "bp"}


def test_bench_rssi_user_errors(tmp_path, capsys):
    bad = tmp_path / "bad.txt"
    bad.write_text("-60 -61 x -63 -64 -65 -66 1\n")
    assert main(["bench", "rssi", "--data", str(bad), "--format", "uci-wifi"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and f"{bad}:1" in err[0] and "rssi3" in err[0]
    ds = synthetic_uci_wifi(seed=2, n_per_room=5)
    data = write_uci_wifi(tmp_path / "w.txt", ds.X, ds.labels)
    assert (
        main(["bench", "rssi", "--data", str(data), "--format", "uci-wifi", "--methods", "svm"])
        == 2
    )
    assert "svm" in capsys.readouterr().err


def test_cell_split_halves_every_cell():
    labels = np.array(["A01"] * 6 + ["B02"] * 5 + ["C03"] * 1)
    train, test = cell_split(labels, seed=0)
    assert np.intersect1d(train, test).size == 0
    assert np.union1d(train, test).tolist() == list(range(12))
    for cell, n_train in (("A01", 3), ("B02", 3), ("C03", 1)):
        assert np.sum(labels[train] == cell) == n_train
    assert np.array_equal(cell_split(labels, seed=0)[0], train)


def test_run_benchmark_in_memory_without_figures(wifi_data):
    cfg = BenchConfig(folds=2, methods=("elm", "knn"), elm_hidden=30)
    result = run_benchmark(wifi_data, config=cfg, progress=False)
    assert result["figures"] == []
    accs = {r["method"]: r["mean"] for r in result["rows"] if r["bench"] == "rssi"}
    assert accs["elm"] > 0.8 and accs["knn"] > 0.8
    with pytest.raises(ConfigError, match="folds"):
        run_benchmark(wifi_data, config=BenchConfig(folds=1))


def test_evals_to_bp_rows_on_held_out_and_training_folds(wifi_data):
    from rssi.benchmark import _make

    cfg = BenchConfig(
        folds=2, methods=("bp", "fpg", "epfpg"), n_particles=10, max_iter=6, epfpg_iter=9,
        epfpg_hidden=5, n_hidden=6, bp_epochs=20, regression=False,
    )  # fmt: skip
    rows = run_benchmark(wifi_data, config=cfg, progress=False)["rows"]
    reach = {r["target"]: r for r in rows if r["bench"] == "rssi_convergence"}
    assert set(reach) == {"bp_final", "bp_final_train", "epfpg_vs_fpg"}
    assert reach["bp_final"]["curve"] == "held-out fold"
    assert reach["bp_final_train"]["curve"] == "training fold"
    # EP-FPG's own hidden size and iterations, FPG's from n_hidden / max_iter
    assert reach["bp_final"]["epfpg_total_evals"] == 10 * 9
    assert reach["bp_final"]["fpg_total_evals"] == 10 * 6
    ep = _make("epfpg", "classification", cfg, 0)
    assert (ep.n_hidden, ep.max_iter) == (5, 9)
    ep = _make("epfpg", "classification", BenchConfig(), 0)
    assert (ep.n_hidden, ep.max_iter) == (10, 3000)  # EP-FPG's defaults
    for r in (reach["bp_final"], reach["bp_final_train"]):
        for m in ("fpg", "epfpg"):
            folds = r[f"{m}_evals_to_target_folds"]
            assert len(folds) == 2
            assert r[f"{m}_folds_reaching"] == sum(v is not None for v in folds)
            for v in folds:
                assert v is None or (v % 10 == 0 and 10 <= v <= r[f"{m}_total_evals"])
        a, b = r["epfpg_evals_to_target"], r["fpg_evals_to_target"]
        assert r["epfpg_faster_than_fpg"] == (a is not None and (b is None or a < b))
    with pytest.raises(ConfigError, match="epfpg_iter"):
        BenchConfig(epfpg_iter=0).validate()


def test_evals_to_reach_picks_the_first_crossing():
    from rssi.benchmark import _evals_to_reach

    curve = np.array([0.5, 0.7, 0.9, 0.8, 0.95])
    evals = np.array([10, 20, 30, 40, 50])
    assert _evals_to_reach(curve, evals, 0.9, higher=True) == 30
    assert _evals_to_reach(curve, evals, 0.96, higher=True) is None
    assert _evals_to_reach(-curve, evals, -0.7, higher=False) == 20
