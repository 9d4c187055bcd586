"""Robustness of ``locmap collect``, ``strips`` and ``repeat`` (issue 20).

Every bad number is one line before any work; an earlier run is refused without
``--resume`` / ``--force`` and survives a failed ``--force``; a world file's collection is
cut from its own truth; small data sets name the minimum. The bad output paths themselves
are in tests/outputs/cases_data.py (the output-discipline harness).

Only the tests marked slow run physics trials (tiny-v0, two trials, cached per module).
"""

from __future__ import annotations

import functools
import json
import shutil
import tempfile
from pathlib import Path

import numpy as np
import pytest

from locmap.cli import main
from locmap.errors import InputError, UnknownNameError
from tests.outputs.cases_data import fake_trials, strips_of, world_file
from traversability.data.shards import MANIFEST_NAME, MERGED_NAME


def _fails(capsys, argv) -> str:
    """Run ``argv``: exit 2 and one line on stderr, which is returned."""
    capsys.readouterr()
    try:
        rc = main(argv)
    except SystemExit as exc:  # argparse
        rc = exc.code
    err = capsys.readouterr().err.strip()
    assert rc == 2, err
    assert len(err.splitlines()) == 1, err
    return err


def _snapshot(folder: Path) -> dict[str, bytes]:
    return {str(p.relative_to(folder)): p.read_bytes() for p in folder.rglob("*") if p.is_file()}


# ---------------------------------------------------------------------------------------
# numbers and seeds


_BAD_NUMBERS = {
    "collect": [
        ("--seed", "-1"),
        ("--seed", str(2**32)),
        ("--workers", "0"),
        ("--workers", "-3"),
        ("--max-trials", "0"),
        ("--shard-size", "0"),
        ("--shard-size", "x"),
        ("--collision-resolution", "0"),
        ("--collision-resolution", "1e-6"),
        ("--collision-resolution", "nan"),
    ],
    "strips": [("--workers", "-1"), ("--workers", "0")],
    "repeat": [
        ("--seed", "-1"),
        ("--split-seed", "-5"),
        ("--yaw-deg", "1e9"),
        ("--yaw-deg", "-1"),
        ("--yaw-deg", "inf"),
        ("--xy-m", "100"),
        ("--xy-m", "nan"),
        ("--test-fraction", "0"),
        ("--test-fraction", "1"),
        ("--test-fraction", "2"),
        ("--repeats", "0"),
        ("--max-trials", "0"),
        ("--workers", "0"),
    ],
}


def _argv(command: str, tmp: Path) -> list[str]:
    trials = tmp / "trials.h5"
    if command == "collect":
        return ["collect", "--world", "tiny-v0", "--out", str(tmp / "out"), "--no-progress"]
    if command == "strips":
        return ["strips", "--trials", str(trials), "--truth", "--out", str(tmp / "out.h5")]
    return ["repeat", "--trials", str(trials), "--out", str(tmp / "out"), "--no-progress"]


@pytest.mark.parametrize(
    ("command", "option", "value"),
    [(c, o, v) for c, items in _BAD_NUMBERS.items() for o, v in items],
)
def test_a_bad_number_is_one_line_before_any_work(command, option, value, tmp_path, capsys):
    fake_trials(tmp_path / "trials.h5")
    err = _fails(capsys, [*_argv(command, tmp_path), f"{option}={value}"])
    assert option in err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["trials.h5"]


def test_jitter_limits_are_bounded_in_the_library():
    from traversability.data.plan import (
        MAX_JITTER_XY_M,
        MAX_JITTER_YAW_DEG,
        jitter_specs,
        plan_trials,
    )

    specs = plan_trials((-6.0, 6.0, -6.0, 6.0))[:2]
    assert jitter_specs(specs, xy_m=MAX_JITTER_XY_M, yaw_deg=MAX_JITTER_YAW_DEG, seed=1)
    with pytest.raises(InputError, match=r"yaw_deg: expected a number in \[0, 180\]"):
        jitter_specs(specs, xy_m=0.0, yaw_deg=1e9, seed=1)
    with pytest.raises(InputError, match=r"xy_m: expected a number in \[0, 2\]"):
        jitter_specs(specs, xy_m=2.5, yaw_deg=0.0, seed=1)


# ---------------------------------------------------------------------------------------
# earlier runs: --resume, --force


@pytest.mark.parametrize("command", ["collect", "repeat"])
def test_resume_and_force_exclude_each_other(command, tmp_path, capsys):
    fake_trials(tmp_path / "trials.h5")
    err = _fails(capsys, [*_argv(command, tmp_path), "--resume", "--force"])
    assert "--force" in err and "--resume" in err


@pytest.mark.parametrize("command", ["collect", "repeat"])
def test_an_earlier_run_is_refused_without_resume_or_force(command, tmp_path, capsys):
    fake_trials(tmp_path / "trials.h5")
    out = tmp_path / "out"
    out.mkdir()
    name = MANIFEST_NAME if command == "collect" else "repeatability.json"
    (out / name).write_text("{}")
    err = _fails(capsys, _argv(command, tmp_path))
    assert str(out) in err and "--resume" in err and "--force" in err
    assert _snapshot(out) == {name: b"{}"}


@pytest.mark.parametrize("command", ["collect", "repeat"])
def test_resume_refuses_a_folder_of_other_files(command, tmp_path, capsys):
    fake_trials(tmp_path / "trials.h5")
    out = tmp_path / "out"
    out.mkdir()
    (out / "notes.txt").write_text("mine")
    err = _fails(capsys, [*_argv(command, tmp_path), "--resume"])
    assert str(out) in err and "--force" in err
    assert _snapshot(out) == {"notes.txt": b"mine"}


# ---------------------------------------------------------------------------------------
# small data


def test_strips_of_no_trials_names_the_minimum(tmp_path, capsys):
    empty = fake_trials(tmp_path / "empty.h5", 0)
    out = tmp_path / "s.h5"
    err = _fails(capsys, ["strips", "--trials", str(empty), "--truth", "--out", str(out)])
    assert "empty.h5" in err and "at least 1" in err and not out.exists()


def test_strips_of_one_trial_works(tmp_path, capsys):
    from traversability.data.dataset_io import read_strip_dataset

    one = fake_trials(tmp_path / "one.h5", 1)
    out = tmp_path / "s.h5"
    argv = ["strips", "--trials", str(one), "--truth", "--method", "bilinear", "--out", str(out)]
    assert main(argv) == 0
    assert len(read_strip_dataset(out)) == 1


@pytest.mark.parametrize(
    ("n", "fraction", "minimum"),
    [(0, "0.2", "2 strips"), (1, "0.2", "2 strips"), (4, "0.2", "4 strips"), (8, "0.01", "4")],
)
def test_repeat_of_a_too_small_test_part_names_the_minimum(n, fraction, minimum, tmp_path, capsys):
    trials = fake_trials(tmp_path / "trials.h5", 8)
    ds = strips_of(tmp_path / "ds.h5", trials, n)
    out = tmp_path / "out"
    argv = ["repeat", "--trials", str(trials), "--dataset", str(ds), "--out", str(out)]
    err = _fails(capsys, [*argv, "--test-fraction", fraction])
    assert "ds.h5" in err and "--test-fraction" in err and minimum in err
    assert not out.exists()


def test_collect_of_a_world_without_trials_names_the_minimum(tmp_path, capsys):
    small = tmp_path / "small.toml"
    small.write_text('base = "tiny-v0"\nid = "small-v0"\nsize_m = [5.0, 5.0]\n')
    out = tmp_path / "out"
    err = _fails(capsys, ["collect", "--world", str(small), "--out", str(out)])
    assert "small-v0" in err and "12 m x 12 m" in err and not out.exists()


# ---------------------------------------------------------------------------------------
# the world of a collection


def _tiny_truth_strips(trials_path: Path, seed: int = 1) -> np.ndarray:
    from locmap.sim.registry import spec_replace, world_spec
    from locmap.sim.terrain import get_terrain
    from traversability.data.strips import cut_strips
    from traversability.data.trialset_io import read_trialset

    spec = spec_replace(world_spec("tiny-v0"), seed=seed) if seed != 1 else "tiny-v0"
    truth = get_terrain(spec).truth()
    return cut_strips(truth, read_trialset(trials_path).start_pose, "bilinear")


def _strips_argv(trials: Path, out: Path, *more: str) -> list[str]:
    base = ["strips", "--trials", str(trials), "--truth", "--method", "bilinear"]
    return [*base, *more, "--out", str(out)]


def test_strips_truth_of_an_unrecorded_world_file_asks_for_it(tmp_path, capsys):
    from traversability.data.dataset_io import read_strip_dataset

    world = world_file(tmp_path)
    trials = fake_trials(tmp_path / "trials.h5", world_id="my-world-v0")
    out = tmp_path / "s.h5"
    err = _fails(capsys, _strips_argv(trials, out))
    assert "'my-world-v0'" in err and "--world" in err and not out.exists()

    assert main(_strips_argv(trials, out, "--world", str(world))) == 0
    ds = read_strip_dataset(out)
    assert ds.world_id == "my-world-v0" and ds.map_id == "truth:my-world-v0"
    assert np.array_equal(ds.strips, _tiny_truth_strips(trials), equal_nan=True)

    other = world_file(tmp_path, "other.toml", "other-v0")
    err = _fails(capsys, _strips_argv(trials, tmp_path / "o.h5", "--world", str(other)))
    assert "'other-v0'" in err and "'my-world-v0'" in err


def test_strips_truth_uses_the_recorded_world_and_the_trials_seed(tmp_path, capsys):
    from traversability.data.collection import world_record
    from traversability.data.dataset_io import read_strip_dataset

    world = world_file(tmp_path)
    record = world_record(world)
    assert record is not None and record["id"] == "my-world-v0"
    assert world_record("tiny-v0") is None
    trials = fake_trials(
        tmp_path / "trials.h5", world_id="my-world-v0", world_seed=2, config={"world": record}
    )
    world.unlink()  # the collection carries its world
    out = tmp_path / "s.h5"
    assert main(_strips_argv(trials, out)) == 0
    strips = read_strip_dataset(out).strips
    assert np.array_equal(strips, _tiny_truth_strips(trials, seed=2), equal_nan=True)
    assert not np.array_equal(strips, _tiny_truth_strips(trials, seed=1), equal_nan=True)


def test_strips_truth_of_a_collect_seed_collection_is_cut_from_that_seed(tmp_path, capsys):
    from traversability.data.dataset_io import read_strip_dataset

    trials = fake_trials(tmp_path / "trials.h5", world_seed=3)
    out = tmp_path / "s.h5"
    assert main(_strips_argv(trials, out)) == 0
    expected = _tiny_truth_strips(trials, seed=3)
    assert np.array_equal(read_strip_dataset(out).strips, expected, equal_nan=True)


def test_trials_world_refuses_a_world_file_that_differs_from_the_record(tmp_path):
    from traversability.data.collection import trials_world, world_record
    from traversability.data.trialset_io import read_trialset

    record = world_record(world_file(tmp_path))
    trials = read_trialset(
        fake_trials(tmp_path / "t.h5", world_id="my-world-v0", config={"world": record})
    )
    changed = tmp_path / "changed.toml"
    changed.write_text('base = "tiny-v0"\nid = "my-world-v0"\nfriction = 0.5\n')
    with pytest.raises(InputError, match="differs from the world the trials recorded"):
        trials_world(trials, changed)
    assert trials_world(trials).friction == 1.0
    stranger = read_trialset(fake_trials(tmp_path / "s.h5", world_id="w"))
    with pytest.raises(UnknownNameError, match="unknown world 'w'"):
        trials_world(stranger)


# ---------------------------------------------------------------------------------------
# real collections (slow)

COLLECT = ["collect", "--max-trials", "2", "--shard-size", "1", "--no-progress"]


@functools.cache
def _world_file_collection() -> Path:
    """A 2-trial collection of a world file (tiny-v0 renamed), made once per module."""
    root = Path(tempfile.mkdtemp(prefix="locmap-test-world-file-"))
    world = world_file(root)
    assert main([*COLLECT, "--world", str(world), "--out", str(root / "trials")]) == 0
    world.unlink()  # from now on only the collection knows its world
    return root / "trials"


@pytest.fixture(scope="module", autouse=True)
def _remove_cached_collection():
    yield
    if _world_file_collection.cache_info().currsize:
        shutil.rmtree(_world_file_collection().parent, ignore_errors=True)


@pytest.mark.slow
def test_a_world_file_collection_is_cut_from_its_truth_and_repeated(tmp_path, capsys):
    from traversability.data.dataset_io import read_strip_dataset
    from traversability.data.trialset_io import read_trialset

    trials = _world_file_collection()
    manifest = json.loads((trials / MANIFEST_NAME).read_text())
    assert manifest["config"]["world"]["id"] == "my-world-v0"
    out = tmp_path / "s.h5"
    assert main(_strips_argv(trials, out)) == 0
    ds = read_strip_dataset(out)
    assert len(ds) == 2 and ds.map_id == "truth:my-world-v0"
    assert np.array_equal(ds.strips, _tiny_truth_strips(trials / MERGED_NAME), equal_nan=True)

    rep = tmp_path / "rep"
    argv = ["repeat", "--trials", str(trials), "--out", str(rep), "--repeats", "1"]
    argv += ["--xy-m", "0", "--yaw-deg", "0", "--no-progress"]
    assert main(argv) == 0
    report = json.loads((rep / "repeatability.json").read_text())
    assert report["world"] == "my-world-v0" and report["pairwise_agreement"] == 1.0
    again = read_trialset(rep / "repeat-1" / MERGED_NAME)
    assert again.config["world"]["id"] == "my-world-v0"
    # a second run: refused without --resume, reads the finished repeat back with it
    assert "--resume" in _fails(capsys, argv)
    assert main([*argv, "--resume"]) == 0
    second = json.loads((rep / "repeatability.json").read_text())
    assert {k: v for k, v in second.items() if k != "seconds"} == {
        k: v for k, v in report.items() if k != "seconds"
    }


@pytest.mark.slow
def test_force_replaces_an_earlier_collection_only_when_the_new_one_is_done(tmp_path, capsys):
    old = tmp_path / "trials"
    shutil.copytree(_world_file_collection(), old)
    (old / "notes.txt").write_text("from the earlier run")
    before = _snapshot(old)
    dem = tmp_path / "dem.toml"
    dem.write_text('id = "dem-v0"\nkind = "dem"\n[dem]\npath = "missing.tif"\n')
    _fails(capsys, [*COLLECT, "--world", str(dem), "--out", str(old), "--force"])
    assert _snapshot(old) == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["dem.toml", "trials"]

    world = world_file(tmp_path)
    assert main([*COLLECT, "--world", str(world), "--out", str(old), "--force"]) == 0
    assert not (old / "notes.txt").exists()
    merged = (old / MERGED_NAME).read_bytes()
    assert merged == (_world_file_collection() / MERGED_NAME).read_bytes()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["dem.toml", "my-world.toml", "trials"]
