"""`locmap bench slam`: every seed, count and input is checked before any benchmark runs."""

from __future__ import annotations

import json

import pytest

from .._cli import run_cli_full as _run


@pytest.mark.parametrize(
    ("argv", "option"),
    [
        (["--seed", "-1"], "--seed"),
        (["--seed", str(2**32)], "--seed"),
        (["--seed", "1.5"], "--seed"),
        (["--runs", "0"], "--runs"),
        (["--runs", "-3"], "--runs"),
        (["--runs", "many"], "--runs"),
        (["--workers", "0"], "--workers"),
        (["--workers", "-3"], "--workers"),
        (["--what", "nothing"], "--what"),
    ],
)
def test_a_bad_option_is_one_line_before_any_work(argv, option, capsys):
    rc, out, err = _run(["bench", "slam", "--what", "accuracy", *argv], capsys)
    assert rc == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1 and option in lines[0], err
    assert out == ""


@pytest.mark.parametrize("kind", ["missing", "folder", "not-hdf5"])
def test_a_bad_log_is_one_line_naming_it(kind, tmp_path, capsys):
    path = tmp_path / "run.h5"
    if kind == "folder":
        path.mkdir()
    elif kind == "not-hdf5":
        path.write_text("not a SensorLog\n")
    rc, out, err = _run(["bench", "slam", "--log", str(path), "--what", "accuracy"], capsys)
    assert rc == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1 and str(path) in lines[0], err
    assert out == ""


def test_the_largest_seed_is_accepted(capsys):
    rc, out, err = _run(
        ["bench", "slam", "--quick", "--what", "ekf", "--seed", str(2**32 - 1), "--no-table"],
        capsys,
    )
    assert rc == 0, err
    rows = [json.loads(line) for line in out.splitlines()]
    assert rows and {r["bench"] for r in rows} == {"ekf_scaling", "ekf3d_step"}
