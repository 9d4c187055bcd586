"""The shipped trial sets: each is its world's, and a tampered copy is refused."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from locmap.errors import ConfigError, InputError
from traversability.data.collection import plan_world
from traversability.data.shipped import (
    shipped_trials_path,
    strip_for_shipping,
    verify_trials,
)
from traversability.data.trialset_io import read_trialset, write_trialset

DEMO = "lunar-demo-v3"  # the world `locmap demo` runs on


@pytest.fixture(scope="module")
def shipped():
    return read_trialset(shipped_trials_path(DEMO))


def test_the_shipped_set_is_the_whole_plan_of_the_demo_world(shipped):
    planned = plan_world(DEMO)
    assert shipped.world_id == DEMO
    assert shipped.trial_id.tolist() == [s.trial_id for s in planned]
    assert len(shipped.odometry) == 0  # shipped without traces
    # a failure-rich demo world (DEMO_ROCKS): between 15 % and 40 % of the driven trials fail
    driven = shipped.fail_type_names != "settle_failed"
    fail = 1 - shipped.success[driven].mean()
    assert 0.15 < fail < 0.40


def test_verify_reproduces_a_sample(shipped):
    check = verify_trials(shipped, DEMO, n=3, seed=1)
    assert len(check["checked"]) == 3
    assert check["max_time_diff_s"] <= 0.05


def _tampered(ts, row: int):
    success = ts.success.copy()
    fail = ts.fail_type.copy()
    time_s = ts.time_s.copy()
    if success[row]:
        success[row], fail[row], time_s[row] = False, 1, time_s[row]  # "timeout"
    else:
        success[row], fail[row] = True, 0
        time_s[row] = 5.0
    return dataclasses.replace(ts, success=success, fail_type=fail, time_s=time_s)


def test_a_tampered_label_is_refused(shipped, tmp_path):
    rng = np.random.default_rng(2)
    row = int(np.sort(rng.choice(len(shipped), size=2, replace=False))[0])
    bad = _tampered(shipped, row)
    path = tmp_path / "bad.trials.h5"
    write_trialset(path, bad)
    with pytest.raises(InputError, match=rf"bad\.trials\.h5: trial {bad.trial_id[row]} "):
        verify_trials(read_trialset(path), DEMO, n=2, seed=2, source=path)


def test_a_shifted_time_is_refused(shipped):
    rng = np.random.default_rng(4)
    row = int(np.sort(rng.choice(len(shipped), size=1, replace=False))[0])
    time_s = shipped.time_s.copy()
    if not shipped.success[row]:
        pytest.skip("the sampled trial failed (no time to shift)")
    time_s[row] += 0.5
    bad = dataclasses.replace(shipped, time_s=time_s)
    with pytest.raises(InputError, match="took"):
        verify_trials(bad, DEMO, n=1, seed=4)


def test_another_world_and_no_shipped_set(shipped):
    with pytest.raises(InputError, match="not 'tiny-v2'"):
        verify_trials(shipped, "tiny-v2", n=1)
    with pytest.raises(ConfigError, match="no shipped trial set for world 'tiny-v2'"):
        shipped_trials_path("tiny-v2")


def test_strip_for_shipping_keeps_the_labels(shipped):
    again = strip_for_shipping(shipped)
    assert np.array_equal(again.success, shipped.success)
    assert np.array_equal(again.start_pose, shipped.start_pose)
    assert len(again.odometry) == 0 and len(again.odom_offsets) == len(shipped) + 1


@pytest.mark.parametrize(
    "world, n_trials, fail_low, fail_high",
    # issue 18's collections: lunar-v2 11.3 % of the driven trials fail, lunar-v3 11.0 %,
    # lunar-v5 13.8 %, mars-v2 0.5 %; the demo world before v3's settle (the demo runs on
    # lunar-demo-v3, above) 26.2 %
    [
        ("lunar-v2", 8132, 0.08, 0.15),
        ("lunar-v3", 8132, 0.08, 0.15),
        ("lunar-v5", 8132, 0.08, 0.15),
        ("mars-v2", 9188, 0.0, 0.02),
        ("lunar-demo-v2", 2176, 0.15, 0.40),
    ],
)
def test_the_thesis_worlds_ship_their_whole_plan(world, n_trials, fail_low, fail_high):
    ts = read_trialset(shipped_trials_path(world))
    assert ts.world_id == world and len(ts) == n_trials and len(ts.odometry) == 0
    assert ts.trial_id.tolist() == [s.trial_id for s in plan_world(world)]
    driven = ts.fail_type_names != "settle_failed"
    assert fail_low <= 1 - ts.success[driven].mean() <= fail_high
    check = verify_trials(ts, world, n=2, seed=3)
    assert len(check["checked"]) == 2 and check["max_time_diff_s"] <= 0.05
