"""Issue 20 for ``locmap study`` / ``demo``, ``bench localize`` and the process pool.

A study's whole configuration and its results folder are checked before any simulation
(a negative seed used to fail after 30-40 s of work); a results folder holding anything but
study results is refused without ``--force``; the pool of :func:`locmap.parallel.map_tasks`
does not print loky's worker-restart warning.
"""

from __future__ import annotations

import math
import os
import re
import time
import warnings
from pathlib import Path

import pytest

from locmap.cli import main
from locmap.config import replace
from locmap.errors import ConfigError, OutputPathError
from locmap.study import LocalizerSpec, StudyConfig, resolve_study
from locmap.study.run import check_results_dir

TINY_TOML = (
    'name = "cli"\nworlds = ["tiny-v0"]\ntrue_map = true\nlocalizers = []\n'
    'baselines = ["mean-height"]\nworkers = 1\n'
    '[[models]]\nmodel = "compact"\ntasks = ["classification"]\ntrain = { epochs = 1 }\n'
)


@pytest.fixture
def tiny_toml(tmp_path) -> Path:
    path = tmp_path / "tiny.toml"
    path.write_text(TINY_TOML)
    return path


def _run(argv, capsys) -> tuple[int, str]:
    capsys.readouterr()
    t0 = time.perf_counter()
    try:
        rc = main(argv)
    except SystemExit as exc:  # argparse
        rc = exc.code
    err = capsys.readouterr().err
    # refused before any work: no world built, no trial simulated
    assert time.perf_counter() - t0 < 20.0
    return rc, err


def _one_line(err: str) -> str:
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    return lines[0]


# ----------------------------------------------------------------------- config checks


@pytest.mark.parametrize(
    ("argv", "match"),
    [
        (["--seed", "-1"], r"--seed: expected a seed in \[0, 2\*\*32 - 1\], got -1"),
        (["--set", "seeds=[-1]"], r"seeds\[0\]: expected a seed in \[0, 2\*\*32 - 1\], got -1"),
        (["--set", "seeds=[0, 4294967296]"], r"seeds\[1\]: expected a seed"),
        (["--set", "seeds=[3, 3]"], r"seeds: 3 is repeated"),
        (["--set", "split_seed=-5"], r"split_seed: expected a seed .* got -5"),
        (["--workers", "0"], r"--workers: expected an integer >= 1, got 0"),
        (["--set", "test_fraction=nan"], r"test_fraction: expected a number in \(0, 1\)"),
        (["--set", "region_block_m=nan"], r"region_block_m: expected a finite number > 0"),
        (["--set", "region_block_m=0"], r"region_block_m: expected a finite number > 0"),
        (["--set", "trials.shard_size=0"], r"trials.shard_size: expected an integer >= 1"),
        (["--set", "trials.max_trials=0"], r"trials.max_trials: expected"),
        (["--set", "name=cache"], r"name: 'cache' is the stage cache's folder"),
    ],
)
def test_bad_study_values_are_one_line_before_any_work(argv, match, tiny_toml, tmp_path, capsys):
    results = tmp_path / "r"
    for cmd in (["study", "--config", str(tiny_toml)], ["demo"]):
        rc, err = _run([*cmd, "--results", str(results), *argv], capsys)
        assert rc == 2, err
        line = _one_line(err)
        assert re.search(match, line), line
        assert not results.exists(), "a refused study wrote something"


@pytest.mark.parametrize(
    ("params", "match"),
    [
        ({"n_neighbors": 0}, r"localizers\[0\]\.params: .*n_neighbors: expected an integer >= 1"),
        ({"weights": "foo"}, r"localizers\[0\]\.params: .*weights: expected 'uniform'"),
        ({"random_state": -1}, r"localizers\[0\]\.params: .*random_state"),
    ],
)
def test_localizer_parameters_are_checked_when_the_study_resolves(params, match):
    cfg = replace(StudyConfig(), localizers=(LocalizerSpec("knn", "rssi-knn", params),))
    with pytest.raises(ConfigError, match=match):
        resolve_study(cfg)


def test_integer_localizer_parameters_stay_integers_through_the_toml(tmp_path):
    """A study TOML's ``params`` keep their TOML types: an integer is not turned into a float
    that a localizer asking for an integer would refuse (as it did before stop 34)."""
    from locmap.config import load_config

    path = tmp_path / "ints.toml"
    path.write_text(
        TINY_TOML.replace("localizers = []\n", "")
        + '[[localizers]]\nlabel = "knn"\nname = "rssi-knn"\nparams = { n_neighbors = 3 }\n'
        + '[[localizers]]\nlabel = "isam2"\nname = "isam2"\n'
        + "params = { update_every = 50, z_std_per_m = 0.32, final_batch = true }\n"
    )
    cfg = load_config(path, StudyConfig)
    knn, isam = cfg.localizers
    assert knn.params == {"n_neighbors": 3} and type(knn.params["n_neighbors"]) is int
    assert type(isam.params["update_every"]) is int
    assert type(isam.params["z_std_per_m"]) is float and isam.params["final_batch"] is True
    resolve_study(cfg)  # both localizers accept their integers


def test_study_config_built_in_python_is_checked_too():
    for change, match in (
        ({"seeds": (True,)}, r"seeds\[0\]: expected an integer seed"),
        ({"workers": 2.5}, r"workers: expected an integer >= 1"),
        ({"true_map": 1}, r"true_map: expected True or False"),
        ({"test_fraction": math.inf}, r"test_fraction"),
    ):
        cfg = StudyConfig(**change)
        with pytest.raises(ConfigError, match=match):
            resolve_study(cfg)


# ---------------------------------------------------------------------- results folder


def test_results_that_cannot_work_are_refused_before_any_work(tiny_toml, tmp_path, capsys):
    base = ["study", "--config", str(tiny_toml)]
    a_file = tmp_path / "a-file"
    a_file.write_text("x\n")
    cases = {
        "a file": (["--results", str(a_file)], a_file),
        "under a file": (["--results", str(a_file / "r")], a_file / "r"),
        "cache is a file": (["--results", str(tmp_path / "r1"), "--cache", str(a_file)], a_file),
    }
    (tmp_path / "r2").mkdir()
    (tmp_path / "r2" / "cli").write_text("not a folder\n")
    cases["the study's folder is a file"] = (["--results", str(tmp_path / "r2")], "r2")
    (tmp_path / "r3" / "cli").mkdir(parents=True)
    (tmp_path / "r3" / "cli" / "notes.txt").write_text("mine\n")
    cases["the study's folder holds other files"] = (["--results", str(tmp_path / "r3")], "r3")
    (tmp_path / "r4").mkdir()
    (tmp_path / "r4" / "cache").write_text("x\n")
    cases["the cache is a file"] = (["--results", str(tmp_path / "r4")], "r4")
    (tmp_path / "r5" / "cache").mkdir(parents=True)
    (tmp_path / "r5" / "cache" / "notes.txt").write_text("x\n")
    cases["the cache holds files"] = (["--results", str(tmp_path / "r5")], "r5")
    cases["the study's folder holds the config"] = (
        ["--results", str(tmp_path.parent), "--set", f"name={tmp_path.name}"],
        tmp_path,
    )
    for label, (argv, named) in cases.items():
        before = sorted(str(p) for p in tmp_path.rglob("*"))
        rc, err = _run([*base, *argv], capsys)
        assert rc == 2, (label, err)
        assert str(named) in _one_line(err), (label, err)
        assert sorted(str(p) for p in tmp_path.rglob("*")) == before, label


def test_a_study_folder_of_other_files_needs_force(tiny_toml, tmp_path, capsys):
    results = tmp_path / "mine"
    (results / "cli").mkdir(parents=True)
    (results / "cli" / "thesis.pdf").write_bytes(b"%PDF")
    argv = ["study", "--config", str(tiny_toml), "--results", str(results)]
    rc, err = _run(argv, capsys)
    assert rc == 2
    line = _one_line(err)
    assert str(results / "cli") in line and "--force" in line and "config.resolved.toml" in line
    # with --force the folder is accepted: the next check (the seed) is what fails
    rc, err = _run([*argv, "--force", "--set", "seeds=[-1]"], capsys)
    assert rc == 2 and "seeds[0]" in _one_line(err)
    assert sorted(p.name for p in results.rglob("*")) == ["cli", "thesis.pdf"]


def test_a_results_folder_is_a_container(tiny_toml, tmp_path, capsys):
    """Other files beside the study's folder (its config, a paper) are left alone."""
    (tmp_path / "thesis.pdf").write_bytes(b"%PDF")
    argv = ["study", "--config", str(tiny_toml), "--results", str(tmp_path)]
    rc, err = _run([*argv, "--set", "seeds=[-1]"], capsys)  # past the folder checks
    assert rc == 2 and "seeds[0]" in _one_line(err)


def test_a_study_results_folder_resumes_in_place(tmp_path):
    results = tmp_path / "results"
    (results / "cache" / "trials" / "0123").mkdir(parents=True)
    (results / "study-demo").mkdir()
    (results / "study-demo" / "config.resolved.toml").write_text("name = 'study-demo'\n")
    (results / "study-demo" / "table.csv").write_text("world\n")
    (results / "other-study").mkdir()  # another study's folder, a benchmark's folder
    (results / "bench_rssi").mkdir()
    check_results_dir(results, "study-demo")  # accepted as it is
    check_results_dir(tmp_path / "new" / "results", "study-demo")  # made when it runs
    with pytest.raises(OutputPathError, match=r"--cache .*: holds files"):
        (tmp_path / "c").mkdir()
        (tmp_path / "c" / "x.txt").write_text("x")
        check_results_dir(results, "study-demo", cache_dir=tmp_path / "c")


@pytest.mark.slow
def test_the_study_writes_its_outputs_all_or_nothing(tmp_path, monkeypatch):
    """A failure while writing the report keeps the earlier table and config."""
    import locmap.study.report as report
    from locmap.study import run_study

    cfg = StudyConfig(
        name="t",
        worlds=("tiny-v0",),
        localizers=(),
        true_map=True,
        baselines=("mean-height",),
        models=(),
        workers=1,
    )
    first = run_study(cfg, tmp_path, progress=False)
    out = first.out_dir
    before = {p.name: p.read_bytes() for p in out.iterdir()}

    def boom(*a, **k):
        raise OutputPathError("simulated failure while plotting", path=out / "x.png")

    monkeypatch.setattr(report, "write_plots", boom)
    with pytest.raises(OutputPathError, match="simulated"):
        run_study(replace(cfg, seeds=(1,)), tmp_path, progress=False)
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before
    assert not [p for p in tmp_path.rglob(".*") if p.is_file()], "a temporary was left"


# ---------------------------------------------------------------------- bench localize


def test_bench_localize_repeats_must_be_positive(capsys):
    from locmap.bench import bench_localize

    rc, err = _run(["bench", "localize", "--repeats", "0", "--quick"], capsys)
    assert rc == 2 and "--repeats: expected an integer >= 1, got 0" in _one_line(err)
    with pytest.raises(ConfigError, match="repeats: expected an integer >= 1"):
        bench_localize(None, ["ground-truth"], repeats=0)
    with pytest.raises(ConfigError, match="seed"):
        bench_localize(None, ["ground-truth"], seed=-1)


# ---------------------------------------------------------------------- the process pool

_KEPT: list[bytes] = []


def _grow(i: int) -> int:
    """A task whose worker keeps 320 MB more after it (as caches and late imports do)."""
    _KEPT.append(b"\x01" * (320 * 2**20))
    time.sleep(1.05)  # loky checks a worker's memory at most once a second
    return i


@pytest.mark.slow
def test_map_tasks_prints_no_loky_worker_restart_warning():
    from locmap.parallel import map_tasks

    if os.cpu_count() is None:
        pytest.skip("no cpu count")
    with warnings.catch_warnings(record=True) as seen:
        warnings.simplefilter("always")
        assert map_tasks(_grow, range(6), workers=2) == list(range(6))
    restarts = [w for w in seen if "A worker stopped" in str(w.message)]
    assert not restarts, [str(w.message) for w in restarts]
