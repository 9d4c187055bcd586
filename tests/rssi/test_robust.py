"""Issue 20 for the RSSI methods: parameters checked where they enter, small data refused.

Every RSSI method parameter is checked when its estimator or localizer is built (one
ConfigError naming the parameter and what it may be), before any training; ``locmap bench
rssi`` refuses folds, seeds and data sets it cannot use in one line before any work, and its
``--out`` folder follows the output discipline.
"""

from __future__ import annotations

import math
import re

import numpy as np
import pytest

from locmap.cli import main
from locmap.errors import ConfigError, InputError
from locmap.testing import make_synthetic_log
from rssi import localizer as rssi_localizer
from rssi.benchmark import BenchConfig, run_benchmark
from rssi.conventional import knn_fingerprinting
from rssi.datasets import synthetic_uci_wifi, write_uci_wifi
from rssi.fixes import train_fix_model

_FAST = ["--particles", "6", "--iterations", "3", "--epochs", "3", "--trees", "3"]
_FAST += ["--hidden", "4", "--elm-hidden", "8"]


def _one_line_error(capsys) -> str:
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1, err
    return err[0]


def _wifi_file(path, rooms: dict[int, int], seed: int = 2):
    """A UCI Wi-Fi file with ``rooms[r]`` rows of room ``r``."""
    ds = synthetic_uci_wifi(seed=seed, n_per_room=max(rooms.values()))
    keep = np.concatenate([np.flatnonzero(ds.labels == r)[:n] for r, n in rooms.items()])
    return write_uci_wifi(path, ds.X[keep], ds.labels[keep])


# ------------------------------------------------------------------ estimators, factories


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"n_neighbors": 0}, r"n_neighbors: expected an integer >= 1, got 0"),
        ({"n_neighbors": -3}, r"n_neighbors: .* got -3"),
        ({"n_neighbors": 2.5}, r"n_neighbors: .* got 2\.5"),
        ({"n_neighbors": True}, r"n_neighbors: .* got True"),
        ({"weights": "foo"}, r"weights: expected 'uniform', 'distance' or a callable, got 'foo'"),
        ({"classifier": "yes"}, r"classifier: expected True or False"),
    ],
)
def test_knn_parameters_are_checked_when_it_is_built(kwargs, match):
    with pytest.raises(ConfigError, match=match):
        knn_fingerprinting(**kwargs)


def test_knn_with_more_neighbours_than_fingerprints_is_a_clear_error(wifi_data):
    X, y = wifi_data.filled(-100.0), wifi_data.labels
    est = knn_fingerprinting(n_neighbors=100000, classifier=True)
    with pytest.raises(InputError, match=r"n_neighbors=100000 .* 400 training fingerprints"):
        est.fit(X, y)
    fitted = knn_fingerprinting(n_neighbors=400, classifier=True).fit(X, y)
    assert fitted.predict(X[:2]).shape == (2,)


@pytest.mark.parametrize(
    ("method", "params", "match"),
    [
        ("knn", {"n_neighbors": 0}, "n_neighbors"),
        ("knn", {"n_neighbors": 100000.5}, "n_neighbors"),
        ("knn", {"weights": "foo"}, "weights"),
        ("bp", {"hidden_layer_sizes": (0,)}, "hidden_layer_sizes"),
        ("bp", {"hidden_layer_sizes": "abc"}, "hidden_layer_sizes"),
        ("bp", {"max_iter": 0}, "max_iter"),
        ("bp", {"batch_size": 0}, "batch_size"),
        ("bp", {"learning_rate_init": -1.0}, "learning_rate_init"),
        ("bp", {"activation": "softplus"}, "activation"),
        ("elm", {"n_hidden": 0}, "n_hidden"),
        ("elm", {"alpha": math.nan}, "alpha"),
        ("psogsa", {"n_particles": 1}, "n_particles"),
        ("psogsa", {"max_iter": 0}, "max_iter"),
        ("psogsa", {"n_hidden": -2}, "n_hidden"),
        ("epfpg", {"n_elm": 500}, "n_elm"),
        ("epfpg", {"n_particles": 0}, "n_particles"),
        ("multilateration", {"exponent": 0.0}, "exponent"),
        ("multilateration", {"min_anchors": 2}, "min_anchors"),
        ("multilateration", {"p0_dbm": math.nan}, "p0_dbm"),
        ("multilateration", {"fit_path_loss": "yes"}, "fit_path_loss"),
        ("elm", {"random_state": -1}, "random_state"),
        ("elm", {"random_state": 2**32}, "random_state"),
        ("elm", {"holdout_fraction": math.nan}, "holdout_fraction"),
        ("elm", {"holdout_fraction": 1.0}, "holdout_fraction"),
        ("elm", {"fill_dbm": math.nan}, "fill_dbm"),
        ("elm", {"gate_probability": 0.0}, "gate_probability"),
    ],
)
def test_localizer_parameters_fail_when_the_localizer_is_built(method, params, match):
    factory = getattr(rssi_localizer, f"rssi_{method}")
    # no survey: a correct localizer would fail on the missing survey; a bad parameter
    # must be found first, before any training could start
    with pytest.raises(ConfigError, match=match):
        factory(**params)


def test_localizer_knn_with_too_many_neighbours_names_the_survey_size():
    log = make_synthetic_log(seed=1, n_steps=40)
    survey = (log.survey_xy, log.survey_rssi_dbm)
    with pytest.raises(InputError, match=r"n_neighbors=100000 .* training fingerprints"):
        rssi_localizer.rssi_knn(survey=survey, n_neighbors=100000, anchors=log.rssi_anchors)
    model = train_fix_model("knn", survey, params={"n_neighbors": 3})
    assert model.holdout_rmse_m >= 0


# ------------------------------------------------------------------------- the benchmark


@pytest.mark.parametrize(
    ("change", "match"),
    [
        ({"folds": 1}, r"folds: expected an integer >= 2, got 1"),
        ({"folds": True}, r"folds: expected an integer >= 2, got True"),
        ({"seed": -1}, r"seed: expected a seed in \[0, 2\*\*32 - 1\], got -1"),
        ({"seed": 2**32}, r"seed: "),
        ({"fill_dbm": math.nan}, r"fill_dbm: expected a finite number"),
        ({"n_particles": 1}, r"n_particles: expected an integer >= 2, got 1"),
        ({"max_iter": 0}, r"max_iter: expected an integer >= 1, got 0"),
        ({"rf_trees": 0}, r"rf_trees: expected an integer >= 1, got 0"),
        ({"epfpg_hidden": 0}, r"epfpg_hidden: expected an integer >= 1 or None"),
        ({"regression": "no"}, r"regression: expected True or False"),
        # EP-FPG's 10 ELM seeds do not fit in a swarm of 5: found before any method trains
        ({"n_particles": 5, "methods": ("elm", "epfpg")}, r"epfpg: .*n_elm"),
    ],
)
def test_bench_config_is_checked_before_any_work(change, match, wifi_data):
    cfg = BenchConfig(**change)
    with pytest.raises(ConfigError, match=match):
        cfg.validate()
    with pytest.raises(ConfigError, match=match):
        run_benchmark(wifi_data, config=cfg, progress=False)


@pytest.mark.parametrize(
    ("argv", "match"),
    [
        (["--folds", "1"], r"--folds: expected an integer >= 2, got 1"),
        (["--folds", "0"], r"--folds: expected an integer >= 2, got 0"),
        (["--seed", "-1"], r"--seed: expected a seed in \[0, 2\*\*32 - 1\], got -1"),
        (["--particles", "1"], r"--particles: expected an integer >= 2, got 1"),
        (["--iterations", "0"], r"--iterations: expected an integer >= 1"),
        (["--fill-dbm", "nan"], r"--fill-dbm: expected a finite number"),
        (["--trees", "-1"], r"--trees: expected an integer >= 1"),
    ],
)
def test_bench_rssi_options_are_one_line_errors(argv, match, tmp_path, capsys):
    data = _wifi_file(tmp_path / "w.txt", {1: 5, 2: 5})
    with pytest.raises(SystemExit) as exc:
        main(["bench", "rssi", "--data", str(data), "--format", "uci-wifi", *argv])
    assert exc.value.code == 2
    line = _one_line_error(capsys)
    assert re.search(match, line), line


@pytest.mark.parametrize(
    ("rooms", "extra", "match"),
    [
        # 3 rows: one room with a single sample cannot be in a training and a test fold
        ({1: 2, 2: 1}, [], r"class 2 has 1 sample.*at least 2 samples"),
        # 4 rows, 2 per room: 10 folds need 10 samples of every class
        ({1: 2, 2: 2}, [], r"--folds 10 .* at least 10 samples .* class 1 has 2: use --folds 2"),
        # 200 rows, 50 per room: 10000 folds are refused, not run as 50 and labelled 10000
        ({1: 50, 2: 50, 3: 50, 4: 50}, ["--folds", "10000"], r"--folds 10000 .* has 50"),
        # kNN's 5 neighbours do not fit in a 2-sample training fold
        ({1: 2, 2: 2}, ["--folds", "2"], r"knn: n_neighbors=5 .* training fold has 2 samples"),
        ({1: 6}, [], r"at least 2 classes"),
    ],
)
def test_bench_rssi_on_too_little_data_names_the_minimum(rooms, extra, match, tmp_path, capsys):
    data = _wifi_file(tmp_path / "w.txt", rooms)
    argv = ["bench", "rssi", "--data", str(data), "--format", "uci-wifi", *_FAST, *extra]
    assert main([*argv, "--methods", "elm,knn"]) == 2
    line = _one_line_error(capsys)
    assert re.search(match, line), line


def test_bench_rssi_on_four_rows_runs_when_the_methods_fit(tmp_path, capsys):
    data = _wifi_file(tmp_path / "w.txt", {1: 2, 2: 2})
    argv = ["bench", "rssi", "--data", str(data), "--format", "uci-wifi", *_FAST]
    assert main([*argv, "--folds", "2", "--methods", "elm,rf", "--no-table"]) == 0
    out = capsys.readouterr().out
    assert '"protocol": "stratified-2-fold"' in out


def test_bench_rssi_out_refuses_an_earlier_run_without_force(tmp_path, capsys):
    data = _wifi_file(tmp_path / "w.txt", {1: 6, 2: 6})
    out = tmp_path / "out"
    argv = ["bench", "rssi", "--data", str(data), "--format", "uci-wifi", *_FAST]
    argv += ["--folds", "2", "--methods", "elm", "--no-table", "--out", str(out)]
    assert main(argv) == 0
    first = sorted(p.name for p in out.iterdir())
    assert "w_rssi_bench.jsonl" in first
    capsys.readouterr()
    assert main(argv) == 2
    line = _one_line_error(capsys)
    assert str(out) in line and "--force" in line
    (out / "stale.txt").write_text("from an older run\n")
    assert main([*argv, "--force"]) == 0
    assert sorted(p.name for p in out.iterdir()) == first  # replaced as a whole
    assert not list(tmp_path.glob(".*")), "a temporary was left behind"


def test_bench_rssi_out_is_written_only_when_everything_succeeded(tmp_path, capsys):
    bad = tmp_path / "bad.txt"
    bad.write_text("-60 -61 x -63 -64 -65 -66 1\n")
    out = tmp_path / "out"
    out.mkdir()
    (out / "keep.jsonl").write_text("good\n")
    argv = ["bench", "rssi", "--data", str(bad), "--format", "uci-wifi", "--out", str(out)]
    assert main([*argv, "--force"]) == 2
    assert [p.name for p in out.iterdir()] == ["keep.jsonl"]
    assert not list(tmp_path.glob(".*"))
