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


@pytest.mark.parametrize("argv", [["tiny-v1", "--cells", "10000"], ["no-such-v0"]])
def test_bad_arguments_are_one_line(argv, capsys):
    assert main(argv) == 2
    assert len(capsys.readouterr().err.strip().splitlines()) == 1
