"""Tests of ``locmap collect`` and ``locmap strips`` (traversability.data.cli) on tiny-v0.

A real collection is killed with SIGKILL in the middle and resumed; the result must be the
same file, byte for byte, as an uninterrupted run with two worker processes.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from locmap.cli import main
from traversability.data.shards import MANIFEST_NAME, MERGED_NAME
from traversability.data.trialset_io import read_trialset

ROOT = Path(__file__).resolve().parents[3]
N_TRIALS = 6
SHARD = 2
COLLECT = ["collect", "--world", "tiny-v0", "--max-trials", str(N_TRIALS)]
COLLECT += ["--shard-size", str(SHARD), "--no-progress"]


def _one_line_error(capsys, argv) -> str:
    try:
        rc = main(argv)
    except SystemExit as exc:  # argparse refuses a bad option value
        rc = exc.code
    assert rc == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "error" in err
    return err


@pytest.fixture(scope="module")
def uninterrupted(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("whole") / "trials"
    assert main([*COLLECT, "--out", str(out), "--workers", "2"]) == 0
    return out


def _recorded_shards(out: Path) -> int:
    try:
        return len(json.loads((out / MANIFEST_NAME).read_text())["shards"])
    except (OSError, ValueError, KeyError):
        return 0


@pytest.mark.slow
def test_killed_collection_resumes_to_the_uninterrupted_trialset(tmp_path, uninterrupted, capsys):
    out = tmp_path / "trials"
    code = (
        "import sys; from locmap.cli import main; "
        f"sys.exit(main({[*COLLECT, '--out', str(out)]!r}))"
    )
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    proc = subprocess.Popen([sys.executable, "-c", code], cwd=ROOT, env=env)
    try:
        deadline = time.monotonic() + 120
        while _recorded_shards(out) < 1 and proc.poll() is None and time.monotonic() < deadline:
            time.sleep(0.02)
        assert proc.poll() is None, "the collection ended before it could be killed"
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait()
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    done = _recorded_shards(out)
    assert 1 <= done < N_TRIALS // SHARD and not (out / MERGED_NAME).exists()

    # without --resume the directory is refused and left alone
    err = _one_line_error(capsys, [*COLLECT, "--out", str(out)])
    assert "--resume" in err and _recorded_shards(out) == done

    assert main([*COLLECT, "--out", str(out), "--resume"]) == 0
    line = capsys.readouterr().out.strip().splitlines()[-1]
    assert f"{N_TRIALS} trials of tiny-v0" in line and "% traversable" in line
    a = (out / MERGED_NAME).read_bytes()
    b = (uninterrupted / MERGED_NAME).read_bytes()
    assert a == b
    ts = read_trialset(out / MERGED_NAME)
    assert len(ts) == N_TRIALS and ts.world_id == "tiny-v0"
    assert ts.config["trial"]["speed_m_s"] == 1.5


@pytest.mark.slow
def test_dask_local_cluster_gives_the_local_trialset(tmp_path, uninterrupted):
    out = tmp_path / "trials"
    argv = [*COLLECT, "--out", str(out), "--scheduler", "local-cluster", "--workers", "2"]
    assert main(argv) == 0
    assert (out / MERGED_NAME).read_bytes() == (uninterrupted / MERGED_NAME).read_bytes()


def test_strips_from_map_file_equals_truth(tmp_path, uninterrupted, capsys):
    from locmap.sim.terrain import get_terrain

    # bilinear keeps this test fast; the Clough-Tocher path is tested in test_strips
    truth_out = tmp_path / "truth.h5"
    bil = ["--method", "bilinear"]
    argv = ["strips", "--trials", str(uninterrupted), "--truth", *bil, "--out", str(truth_out)]
    assert main(argv) == 0
    map_path = tmp_path / "map.npz"
    get_terrain("tiny-v0").truth().save(map_path)
    map_out = tmp_path / "map.h5"
    argv = ["strips", "--trials", str(uninterrupted / MERGED_NAME), "--map", str(map_path)]
    assert main([*argv, *bil, "--out", str(map_out), "--localizer", "ground-truth"]) == 0
    assert "strips (bilinear)" in capsys.readouterr().out

    from traversability.data.dataset_io import read_strip_dataset

    a, b = read_strip_dataset(truth_out), read_strip_dataset(map_out)
    ts = read_trialset(uninterrupted / MERGED_NAME)
    assert np.array_equal(a.strips, b.strips, equal_nan=True)
    assert a.localizer == "truth" and b.localizer == "ground-truth" and b.map_id == "map.npz"
    assert np.array_equal(a.trial_id, ts.trial_id) and np.array_equal(a.success, ts.success)
    assert np.isnan(a.time_s[~a.success]).all()
    assert np.allclose(a.time_s[a.success], ts.time_s[ts.success])
    assert a.strips.shape == (N_TRIALS, 170, 80) and not np.isnan(a.strips).any()


def test_cli_errors_are_one_line(tmp_path, capsys):
    err = _one_line_error(capsys, ["collect", "--world", "tiny-v9", "--out", str(tmp_path / "x")])
    assert "unknown world 'tiny-v9'" in err and "tiny-v0" in err
    assert not (tmp_path / "x").exists()

    err = _one_line_error(
        capsys, ["strips", "--trials", str(tmp_path / "none"), "--truth", "--out", "s.h5"]
    )
    assert "none" in err and "no such trials folder" in err

    (tmp_path / "unfinished").mkdir()
    (tmp_path / "unfinished" / MANIFEST_NAME).write_text("{}")
    err = _one_line_error(
        capsys, ["strips", "--trials", str(tmp_path / "unfinished"), "--truth", "--out", "s.h5"]
    )
    assert "--resume" in err

    bad = tmp_path / "bad.npz"
    bad.write_bytes(b"not a zip archive at all")
    trials = tmp_path / "t.h5"
    from traversability.data.trialset import TrialSet
    from traversability.data.trialset_io import write_trialset

    empty = TrialSet.from_results([], world_id="tiny-v0", world_seed=1)
    write_trialset(trials, empty)
    out = tmp_path / "s.h5"
    err = _one_line_error(
        capsys, ["strips", "--trials", str(trials), "--map", str(bad), "--out", str(out)]
    )
    assert "bad.npz" in err and not out.exists()

    err = _one_line_error(
        capsys, ["collect", "--world", "tiny-v0", "--out", str(tmp_path / "y"), "--workers", "0"]
    )
    assert "--workers" in err


def test_repeat_without_jitter_reproduces_every_trial(tmp_path, uninterrupted, capsys):
    out = tmp_path / "rep"
    argv = ["repeat", "--trials", str(uninterrupted), "--out", str(out), "--repeats", "1"]
    assert main([*argv, "--xy-m", "0", "--yaw-deg", "0", "--no-progress"]) == 0
    line = capsys.readouterr().out.strip().splitlines()[-1]
    assert f"{N_TRIALS} trials x 2 outcomes" in line and "pairwise agreement 100.00 %" in line
    report = json.loads((out / "repeatability.json").read_text())
    assert report["pairwise_agreement"] == 1.0 and report["time_noise_rmse_s"] == 0.0
    a, b = read_trialset(uninterrupted / MERGED_NAME), read_trialset(out / "repeat-1" / MERGED_NAME)
    assert np.array_equal(a.trial_id, b.trial_id) and np.array_equal(a.success, b.success)
    assert np.array_equal(a.time_s, b.time_s) and np.array_equal(a.start_pose, b.start_pose)
    assert b.config["jitter"] == {"xy_m": 0.0, "yaw_deg": 0.0, "seed": 1}


def test_repeat_jitters_the_starts_and_resumes(tmp_path, uninterrupted, capsys):
    out = tmp_path / "rep"
    argv = ["repeat", "--trials", str(uninterrupted), "--out", str(out), "--max-trials", "3"]
    argv += ["--repeats", "2", "--xy-m", "0.02", "--yaw-deg", "1", "--no-progress"]
    assert main(argv) == 0
    first = json.loads((out / "repeatability.json").read_text())
    assert first["n_trials"] == 3 and first["n_outcomes"] == 3
    orig = read_trialset(uninterrupted / MERGED_NAME)
    for k in (1, 2):
        rep = read_trialset(out / f"repeat-{k}" / MERGED_NAME)
        assert rep.config["jitter"]["seed"] == k and len(rep) == 3
        assert set(rep.trial_id) <= set(orig.trial_id)
        start = orig.start_pose[np.isin(orig.trial_id, rep.trial_id)]
        assert not np.array_equal(rep.start_pose, start)  # the moved starts settled elsewhere
    # a second run (--resume) reads the finished repeats back: same report
    assert main([*argv, "--resume"]) == 0
    again = json.loads((out / "repeatability.json").read_text())
    assert {k: v for k, v in again.items() if k != "seconds"} == {
        k: v for k, v in first.items() if k != "seconds"
    }
    capsys.readouterr()
    err = _one_line_error(capsys, [*argv[:5], "--repeats", "0"])
    assert "--repeats" in err


def test_repeat_refuses_a_dataset_of_another_collection(tmp_path, uninterrupted, capsys):
    from traversability.data.synthetic import make_synthetic_strips

    ds = make_synthetic_strips(40, seed=0)
    ds.trial_id[:] = np.arange(10_000, 10_040)
    ds.save(tmp_path / "other.h5")
    argv = ["repeat", "--trials", str(uninterrupted), "--out", str(tmp_path / "rep")]
    err = _one_line_error(capsys, [*argv, "--dataset", str(tmp_path / "other.h5")])
    assert "other.h5" in err and "not in --trials" in err
    assert not (tmp_path / "rep").exists()
