"""The benchmark convention: the registry, the shared helpers, every benchmark's quick mode and
``locmap bench all``."""

from __future__ import annotations

import inspect
import json
import math
import os
import subprocess
import sys

import numpy as np
import pytest

from locmap.bench import (
    BENCHMARKS,
    best_of,
    json_line,
    peak_rss_mb,
    reset_peak_rss,
    run_benchmarks,
)
from locmap.cli import main

BUILTIN = (
    "collect",
    "io",
    "localize",
    "mapping",
    "metrics",
    "models",
    "rssi",
    "sim",
    "slam",
    "strips",
)
#: quick runs that take more than ~20 s on the shared 2-core machine
SLOW = {"mapping", "models"}


def test_best_of_takes_the_fastest_call():
    calls = []
    seconds = best_of(lambda: calls.append(1), 4)
    assert len(calls) == 4 and 0 <= seconds < 0.1
    wall, cpu = best_of(lambda: sum(range(10_000)), 3, cpu=True)
    assert wall > 0 and cpu >= 0
    assert best_of(lambda: None, 3, statistic="median") >= 0
    with pytest.raises(ValueError, match="repeats"):
        best_of(lambda: None, 0)


def test_peak_memory_is_measured():
    assert isinstance(reset_peak_rss(), bool)
    assert peak_rss_mb() > 1.0


def test_json_line_is_strict_json():
    row = {"bench": "x", "a": math.nan, "b": [np.float32(1.5), np.inf], "c": np.int64(3)}
    assert json.loads(json_line(row)) == {"bench": "x", "a": None, "b": [1.5, None], "c": 3}


def test_every_builtin_benchmark_is_registered_with_the_one_shape():
    assert set(BUILTIN) <= set(BENCHMARKS.names())
    for name in BUILTIN:
        assert BENCHMARKS.metadata(name)["summary"]
        fn = BENCHMARKS.get(name)
        assert fn.__name__ == f"bench_{name}"
        params = inspect.signature(fn).parameters
        assert params["quick"].kind is inspect.Parameter.KEYWORD_ONLY
        assert params["quick"].default is False
        # every option has a default: `locmap bench all` calls it with quick only
        assert all(p.default is not inspect.Parameter.empty for p in params.values())


@pytest.fixture
def bench_cwd(tmp_path, monkeypatch):
    """Reports go under a temporary folder; the UCI file is not found (a fast rssi run)."""
    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv("LOCMAP_DATASETS", str(tmp_path / "no-datasets"))
    monkeypatch.delenv("LOCMAP_BENCH_OUT", raising=False)
    return tmp_path


@pytest.mark.parametrize(
    "name", [pytest.param(n, marks=pytest.mark.slow) if n in SLOW else n for n in BUILTIN]
)
def test_every_benchmark_runs_quick(name, bench_cwd):
    rows = BENCHMARKS.get(name)(quick=True)
    assert rows and all(isinstance(r, dict) and r.get("bench") for r in rows)
    for row in rows:
        json.loads(json_line(row))


def test_run_benchmarks_prints_only_json_lines(monkeypatch, capfd):
    def bench_noisy(*, quick: bool = False) -> list[dict]:
        print("a line a benchmark printed itself")
        os.write(1, b"and one C code wrote\n")
        return [{"bench": "noisy", "quick": quick, "value": math.nan}]

    BENCHMARKS.register("noisy-test", bench_noisy, summary="prints noise")
    try:
        assert run_benchmarks(["noisy-test"], quick=True) == 1
    finally:
        BENCHMARKS.unregister("noisy-test")
    out, err = capfd.readouterr()
    assert out.splitlines() == ['{"bench": "noisy", "quick": true, "value": null}']
    assert "# noisy-test" in err and "a line a benchmark printed itself" in err


def test_an_unknown_benchmark_is_a_one_line_error(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["bench", "no-such-bench"])
    assert exc.value.code == 2
    captured = capsys.readouterr()
    err = captured.err.strip().splitlines()
    assert len(err) == 1 and "no-such-bench" in err[0] and err[0].startswith("locmap bench")
    assert captured.out == ""


def test_every_benchmark_has_a_subcommand(capsys):
    for name in ("all", *BUILTIN):
        with pytest.raises(SystemExit) as exc:
            main(["bench", name, "--help"])
        assert exc.value.code == 0
        assert f"usage: locmap bench {name}" in capsys.readouterr().out


def test_a_benchmark_without_options_runs_from_the_command_line(capsys):
    assert main(["bench", "metrics", "--quick"]) == 0
    row = json.loads(capsys.readouterr().out)
    assert row["bench"] == "metrics" and row["poses"] == 2000 and row["ate_se3_ms"] > 0


#: benchmarks `bench all` skips in its test: each takes 8-30 s quick, and
#: test_every_benchmark_runs_quick runs every one of them already (the whole `bench all
#: --quick` took 80-160 s of the suite)
ALL_SKIPS = ("collect", "localize", "mapping", "models", "rssi", "slam", "strips")


@pytest.mark.slow
def test_bench_all_quick_prints_only_json_lines(bench_cwd):
    skip = [a for name in ALL_SKIPS for a in ("--skip", name)]
    proc = subprocess.run(
        [sys.executable, "-m", "locmap", "bench", "all", "--quick", *skip],
        capture_output=True,
        text=True,
        timeout=900,
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    lines = proc.stdout.splitlines()
    assert lines
    rows = [json.loads(line) for line in lines]  # every line parses
    assert all(isinstance(r, dict) and r.get("bench") for r in rows)
    ran = [name for name in BENCHMARKS.names() if name not in ALL_SKIPS]
    assert ran  # the rest of the registry runs, in one process
    for name in ran:
        assert f"# {name}" in proc.stderr
    for name in ALL_SKIPS:
        assert f"# {name}" not in proc.stderr


# -- the slam benchmark ------------------------------------------------------------------


def test_slam_accuracy_scores_isam2_smoothed_and_causal():
    from slam.bench import bench_accuracy

    rows = bench_accuracy(
        1,
        associations=("known",),
        localizers=("dead-reckoning", "isam2"),
        scenarios=("pythonrobotics", "fastslam"),
    )
    assert [(r["scenario"], r["localizer"]) for r in rows] == [
        ("pythonrobotics", "dead-reckoning"),
        ("pythonrobotics", "isam2"),
        ("fastslam", "dead-reckoning"),
        ("fastslam", "isam2"),
    ]
    for r in rows:
        json.loads(json_line(r))
        assert r["smoothed"] == (r["localizer"] == "isam2")
        assert r["ate_causal_m"] > 0 and r["ate_se2_causal_m"] > 0
        if r["localizer"] == "dead-reckoning":  # a filter: one trajectory, one ATE
            assert r["ate_causal_m"] == r["ate_m"]
        else:  # the smoother is scored on both, and both beat dead reckoning
            assert r["ate_causal_m"] != r["ate_m"]
            assert r["ate_vs_dr"] > 2
    assert {r["lm_true"] for r in rows} == {4.0, 8.0}


def test_slam_accuracy_runs_the_ekf_with_first_estimates_jacobians():
    from slam.bench import ACCURACY_LOCALIZERS, bench_accuracy

    assert "ekf-slam-fej" in ACCURACY_LOCALIZERS
    rows = bench_accuracy(
        1,
        associations=("known",),
        localizers=("ekf-slam", "ekf-slam-fej"),
        scenarios=("pythonrobotics",),
    )
    std, fej = rows
    assert (std["localizer"], fej["localizer"]) == ("ekf-slam", "ekf-slam-fej")
    assert fej["ate_m"] != std["ate_m"] and fej["nees"] != std["nees"]  # another filter


def test_slam_accuracy_rejects_an_unknown_scenario():
    from locmap.errors import ConfigError
    from slam.bench import bench_accuracy

    with pytest.raises(ConfigError, match="no-such-scenario"):
        bench_accuracy(1, scenarios=("no-such-scenario",))


def test_ekf3d_step_row_times_both_modes_on_the_same_steps():
    from slam.bench import bench_ekf3d_step

    (row,) = bench_ekf3d_step((20,), obs_per_step=5)
    assert row["bench"] == "ekf3d_step" and row["landmarks"] == 20
    assert row["three_d"] is True, "slam/ekf.py has no 3-D mode: the row has no timing"
    assert row["state_dim"] == 4 + 3 * 20
    assert row["step_ms"] > 0 and row["planar_step_ms"] > 0
    assert row["update_ms"] > 0 and row["planar_update_ms"] > 0
