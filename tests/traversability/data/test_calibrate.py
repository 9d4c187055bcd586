"""traversability.data.calibrate: label statistics of a random sample of a world's plan."""

from __future__ import annotations

import json

import pytest

from traversability.data.calibrate import calibrate_world, main


def test_a_sample_of_the_tiny_v1_plan(capsys):
    stats = calibrate_world("tiny-v1", cells=1, seed=0, repeats=1)
    # one cell: its headings whose strip lies inside the 12 m world
    n = stats["trials"]
    assert 1 <= n <= 8 and sum(stats["mix"].values()) == n
    assert stats["driven"] == n - stats["mix"].get("settle_failed", 0)
    assert 0.0 <= stats["driven_fail_rate"] <= 1.0 and 0.0 <= stats["agreement"] <= 1.0
    if stats["mix"].get("none"):
        assert 3.0 < stats["time_p5_s"] <= stats["time_mean_s"] <= stats["time_p95_s"] < 15.0
    # the same sample, the same statistics (the trials are deterministic)
    assert main(["tiny-v1", "--cells", "1", "--repeats", "0"]) == 0
    again = json.loads(capsys.readouterr().out)
    assert again["mix"] == stats["mix"] and again["agreement"] is None


def test_set_runs_the_sample_on_a_changed_world(capsys):
    from locmap.sim.registry import spec_replace, world_spec

    weak = {"rover.max_wheel_torque_nm": 0.5}  # 22 N*m in tiny-v1: the rover barely moves
    assert (
        main(
            ["tiny-v1", "--cells", "1", "--repeats", "0", "--set", "rover.max_wheel_torque_nm=0.5"]
        )
        == 0
    )
    got = json.loads(capsys.readouterr().out)
    assert got["set"] == weak
    spec = spec_replace(world_spec("tiny-v1"), id="tiny-v1-calibrate", **weak)
    expected = calibrate_world(spec, cells=1, seed=0, repeats=0)
    assert got["mix"] == expected["mix"] and got["time_mean_s"] == expected["time_mean_s"]
    plain = calibrate_world("tiny-v1", cells=1, seed=0, repeats=0)
    assert plain["driven_fail_rate"] == 0.0 < got["driven_fail_rate"]
    assert got["time_mean_s"] > plain["time_mean_s"] + 2.0


@pytest.mark.parametrize(
    "argv",
    [
        ["tiny-v1", "--cells", "10000"],
        ["no-such-v0"],
        ["tiny-v1", "--set", "rover.no_such_field=1"],
        ["tiny-v1", "--set", "rover.max_wheel_torque_nm=-1"],
    ],
)
def test_bad_arguments_are_one_line(argv, capsys):
    assert main(argv) == 2
    assert len(capsys.readouterr().err.strip().splitlines()) == 1


def test_the_cues_of_flat_ground_tell_nothing():
    # closed form: on flat ground every cue is the same for every strip, so each baseline's
    # AUC is 0.5 and its best threshold answers the majority class
    import numpy as np

    from traversability.data.calibrate import STRIP_CUES, _cues

    poses = np.array([[x, y, yaw] for x in (-1.0, 0.0, 1.0) for y in (-0.5, 0.5) for yaw in (0, 1)])
    success = np.arange(len(poses)) % 3 != 0  # 8 of 12 "traversable"
    cues = _cues("flat-v0", poses, success)
    assert cues["always_traversable"] == round(8 / 12, 4)
    for cue in STRIP_CUES:
        assert cues[cue] == {"accuracy": round(8 / 12, 4), "auc": 0.5}


def test_a_sample_with_strips_scores_every_scalar_baseline():
    stats = calibrate_world("tiny-v1", cells=2, seed=1, repeats=0, strips=True)
    cues = stats["cues"]
    assert set(cues) == {"always_traversable", "max-height", "mean-height", "roughness"}
    for cue in ("max-height", "mean-height", "roughness"):
        # a threshold below every strip is always-traversable: the best one is no worse
        assert cues["always_traversable"] <= cues[cue]["accuracy"] <= 1.0
        assert cues[cue]["auc"] is None or 0.0 <= cues[cue]["auc"] <= 1.0
