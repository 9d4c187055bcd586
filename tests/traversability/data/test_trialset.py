"""Tests of traversability.data.trialset (records), .trialset_io (HDF5) and .shards (collection).

The trial function is a cheap deterministic fake defined at module level, so that joblib
and Dask worker processes (and the subprocess killed with SIGKILL) can import it. Every
collection is compared byte for byte with an uninterrupted serial one, and that one with a
plain loop over the plan.
"""

from __future__ import annotations

import json
import logging
import math
import os
import signal
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import h5py
import numpy as np
import pytest

from locmap.errors import ConfigError, DatasetFormatError, InputError
from traversability.data.plan import TrialSpec, plan_trials, trial_seed
from traversability.data.shards import (
    MANIFEST_NAME,
    MERGED_NAME,
    collect_trials,
    inspect_collection,
)
from traversability.data.trialset import FAIL_TYPES, TrialResult, TrialSet
from traversability.data.trialset_io import read_trialset, write_trialset

ROOT = Path(__file__).resolve().parents[3]
WORLD_SEED = 7
SHARD = 6
N_TRIALS = 40  # 7 shards, the last one short


class TrialCrashed(RuntimeError):
    """Raised by the fake trial on purpose."""


@dataclass(frozen=True)
class FakeTrial:
    """A deterministic stand-in for a physics trial: outcome drawn from the trial's seed."""

    world_seed: int = WORLD_SEED
    sleep_s: float = 0.0
    crash_on: int | None = None

    def __call__(self, spec: TrialSpec) -> TrialResult:
        if spec.trial_id == self.crash_on:
            raise TrialCrashed(f"trial {spec.trial_id} crashed")
        if self.sleep_s:
            time.sleep(self.sleep_s)
        rng = np.random.default_rng(trial_seed(self.world_seed, spec.trial_id))
        fail = FAIL_TYPES[0] if rng.random() < 0.7 else FAIL_TYPES[rng.integers(1, 7)]
        if spec.trial_id % 11 == 3:
            return TrialResult.settle_failed(spec)
        k = int(rng.integers(0, 60))
        t = np.arange(k) / 20.0
        odo = np.column_stack([t, spec.x + 1.5 * t, spec.y + rng.normal(0, 0.01, k), t * 0])
        return TrialResult(
            trial_id=spec.trial_id,
            cell=spec.cell,
            heading_index=spec.heading_index,
            start_pose=spec.pose + rng.normal(0, 0.05, 3),
            success=fail == "none",
            fail_type=fail,
            time_s=float(rng.uniform(3.0, 15.0)),
            end_pose=spec.pose + rng.normal(0, 1.0, 3),
            drop_height_m=float(rng.choice([6.5, 4.0, 3.0, 2.0, 1.0, 0.0, -1.0])),
            odometry=odo,
        )


CALLS: list[int] = []


@dataclass(frozen=True)
class CountingTrial(FakeTrial):
    """FakeTrial that records the ids it ran (in-process runs only)."""

    def __call__(self, spec: TrialSpec) -> TrialResult:
        CALLS.append(spec.trial_id)
        return super().__call__(spec)


def _specs() -> list[TrialSpec]:
    return plan_trials((-20.0, 20.0, -20.0, 20.0))[:N_TRIALS]


CONFIG = {"rover": {"speed": 1.5}, "hz": 20}


def _collect(out, fn=None, specs=None, **kw):
    kw = {"shard_size": SHARD, "world_id": "fake-v0", "world_seed": WORLD_SEED, **kw}
    kw.setdefault("config", CONFIG)
    return collect_trials(fn or FakeTrial(), _specs() if specs is None else specs, out, **kw)


def _collect_main(out: str, sleep_s: str) -> None:
    """Entry point of the subprocess that the kill test kills."""
    _collect(out, FakeTrial(sleep_s=float(sleep_s)), resume=True)


def _bytes(path) -> bytes:
    return Path(path).read_bytes()


def _manifest(out) -> dict:
    return json.loads((Path(out) / MANIFEST_NAME).read_text())


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    """Uninterrupted serial collection: (TrialSet, bytes of trials.h5)."""
    out = tmp_path_factory.mktemp("reference")
    trials = _collect(out)
    return trials, _bytes(out / MERGED_NAME)


# ----------------------------------------------------------------------------------------
# Records and TrialSet
# ----------------------------------------------------------------------------------------


def test_fail_types_are_the_strip_datasets():
    dataset = pytest.importorskip("traversability.data.dataset")
    assert dataset.FAIL_TYPES is FAIL_TYPES  # one definition: codes mean the same in both files


def test_trial_result_checks_its_outcome():
    spec = _specs()[0]
    ok = FakeTrial()(spec)
    kw = {k: getattr(ok, k) for k in ok.__dataclass_fields__}
    with pytest.raises(InputError, match="success"):
        TrialResult(**{**kw, "success": True, "fail_type": "overturn"})
    with pytest.raises(InputError, match="fail_type"):
        TrialResult(**{**kw, "success": False, "fail_type": "exploded"})
    with pytest.raises(InputError, match="odometry"):
        TrialResult(**{**kw, "odometry": np.zeros((3, 3))})
    with pytest.raises(InputError, match="time_s"):
        TrialResult(**{**kw, "time_s": math.nan})
    with pytest.raises(InputError, match="start_pose"):
        TrialResult(**{**kw, "start_pose": [0.0, 1.0]})
    failed = TrialResult.settle_failed(spec)
    assert failed.fail_type == "settle_failed" and not failed.success
    np.testing.assert_array_equal(failed.start_pose, spec.pose)
    assert math.isnan(failed.time_s) and np.isnan(failed.end_pose).all()
    assert failed.odometry.shape == (0, 4)


def test_trialset_round_trip_is_exact_and_byte_stable(tmp_path):
    results = [FakeTrial()(s) for s in _specs()]
    ts = TrialSet.from_results(results, world_id="fake-v0", world_seed=3, config={"a": [1, 2]})
    assert len(ts) == N_TRIALS
    assert {"settle_failed", "none"} <= set(ts.fail_type_names)  # the fake covers both
    for i, r in enumerate(results):
        assert ts[i].equals(r)
        np.testing.assert_array_equal(ts.odometry_of(i), r.odometry)
    write_trialset(tmp_path / "a.h5", ts)
    back = read_trialset(tmp_path / "a.h5")
    assert back.equals(ts) and back.world_seed == 3 and back.config == {"a": [1, 2]}
    time.sleep(1.1)  # HDF5 object time stamps would change the bytes now
    ts.save(tmp_path / "b.h5")
    assert _bytes(tmp_path / "a.h5") == _bytes(tmp_path / "b.h5")
    # Views.
    parts = TrialSet.concat([ts.subset(np.arange(10)), ts.subset(np.arange(10, N_TRIALS))])
    assert parts.equals(ts)
    mask = ts.success
    assert ts.subset(mask).success.all() and len(ts.subset(mask)) == mask.sum()
    s = ts.summary()
    assert s["n"] == N_TRIALS
    assert s["traversable_fraction"] == pytest.approx(np.mean([r.success for r in results]))
    assert sum(s["fail_types"].values()) == N_TRIALS
    assert s["fail_types"]["none"] == sum(r.success for r in results)
    # Empty sets are fine too.
    empty = TrialSet.from_results([], world_id="x")
    empty.save(tmp_path / "e.h5")
    assert read_trialset(tmp_path / "e.h5").equals(empty) and len(empty) == 0


def test_trialset_refuses_inconsistent_columns():
    ts = TrialSet.from_results([FakeTrial()(s) for s in _specs()[:5]])
    cols = {k: getattr(ts, k) for k in ts.__dataclass_fields__}
    with pytest.raises(InputError, match="trial_id"):
        TrialSet(**{**cols, "trial_id": np.zeros(5, np.int64)})
    with pytest.raises(InputError, match="odom_offsets"):
        TrialSet(**{**cols, "odom_offsets": cols["odom_offsets"][::-1]})
    with pytest.raises(InputError, match="fail_type"):
        TrialSet(**{**cols, "fail_type": np.full(5, 9, np.int8)})
    with pytest.raises(InputError, match="end_pose"):
        TrialSet(**{**cols, "end_pose": np.zeros((4, 3))})
    other = TrialSet.from_results([FakeTrial()(s) for s in _specs()[5:7]], world_id="other")
    with pytest.raises(InputError, match="world_id"):
        TrialSet.concat([ts, other])


def _damage(path, how):
    if how == "garbage":
        Path(path).write_bytes(b"not an hdf5 file at all" * 10)
        return None
    if how == "truncated":
        data = _bytes(path)
        Path(path).write_bytes(data[: len(data) // 2])
        return None
    with h5py.File(path, "r+") as h5:
        if how == "missing":
            del h5["end_pose"]
            return "/end_pose"
        if how == "dtype":
            del h5["success"]
            h5["success"] = np.zeros(len(h5["trial_id"]), np.float64)
            return "/success"
        if how == "rows":
            del h5["time_s"]
            h5["time_s"] = np.zeros(3)
            return "/time_s"
        if how == "offsets":
            del h5["odom_offsets"]
            h5["odom_offsets"] = np.zeros(len(h5["trial_id"]) + 1, np.int64)
            return "/odom_offsets"
        if how == "version":
            h5.attrs["format_version"] = 99
            return "/@format_version"
        if how == "kind":
            h5.attrs["kind"] = "something else"
            return "/@kind"
    raise AssertionError(how)


@pytest.mark.parametrize(
    "how", ["garbage", "truncated", "missing", "dtype", "rows", "offsets", "version", "kind"]
)
def test_bad_trialset_files_name_the_file_and_field(tmp_path, how):
    path = tmp_path / "t.h5"
    TrialSet.from_results([FakeTrial()(s) for s in _specs()[:8]]).save(path)
    field = _damage(path, how)
    with pytest.raises(DatasetFormatError) as info:
        read_trialset(path)
    assert info.value.path == str(path)
    if field is not None:
        assert info.value.field == field
    with pytest.raises(DatasetFormatError, match="no such file"):
        read_trialset(tmp_path / "missing.h5")


# ----------------------------------------------------------------------------------------
# Collection
# ----------------------------------------------------------------------------------------


def test_collection_equals_a_plain_loop(reference, tmp_path):
    trials, data = reference
    direct = TrialSet.from_results(
        [FakeTrial()(s) for s in _specs()],
        world_id="fake-v0",
        world_seed=WORLD_SEED,
        config={"hz": 20, "rover": {"speed": 1.5}},  # CONFIG, keys in another order
    )
    assert trials.equals(direct)
    assert trials.trial_id.tolist() == [s.trial_id for s in _specs()]
    direct.save(tmp_path / "direct.h5")
    assert _bytes(tmp_path / "direct.h5") == data


def test_interrupted_run_resumes_without_losing_or_repeating_trials(reference, tmp_path):
    specs = _specs()
    out = tmp_path / "run"
    with pytest.raises(TrialCrashed):
        _collect(out, FakeTrial(crash_on=specs[20].trial_id))  # in shard 3
    assert sorted(_manifest(out)["shards"]) == ["0", "1", "2"]
    assert not (out / MERGED_NAME).exists()
    with pytest.raises(ConfigError, match="resume"):
        _collect(out)  # an existing collection is never overwritten silently
    CALLS.clear()
    trials = _collect(out, CountingTrial(), resume=True)
    assert CALLS == [s.trial_id for s in specs[18:]]  # exactly the trials not yet on disk
    assert _bytes(out / MERGED_NAME) == reference[1]
    assert trials.equals(reference[0])
    # Resuming a finished collection reruns nothing and gives the same file.
    CALLS.clear()
    _collect(out, CountingTrial(), resume=True)
    assert CALLS == [] and _bytes(out / MERGED_NAME) == reference[1]


def test_resume_refuses_another_plan(reference, tmp_path):
    out = tmp_path / "run"
    _collect(out)
    with pytest.raises(ConfigError, match="world_seed"):
        _collect(out, world_seed=8, resume=True)
    with pytest.raises(ConfigError, match="config"):
        _collect(out, config={"hz": 10}, resume=True)
    other = plan_trials((-20.0, 20.0, -20.0, 20.0))[1 : N_TRIALS + 1]  # as many trials
    with pytest.raises(ConfigError, match="plan"):
        _collect(out, specs=other, resume=True)
    with pytest.raises(ConfigError, match="shard_size"):
        _collect(out, shard_size=5, resume=True)


def test_damaged_shards_are_reported_and_redone(reference, tmp_path, caplog):
    specs = _specs()
    out = tmp_path / "run"
    _collect(out)
    shards = out / "shards"
    flipped = bytearray(_bytes(shards / "shard-000001.h5"))
    flipped[len(flipped) // 2] ^= 0xFF
    (shards / "shard-000001.h5").write_bytes(bytes(flipped))  # bit rot
    data = _bytes(shards / "shard-000002.h5")
    (shards / "shard-000002.h5").write_bytes(data[: len(data) // 3])  # truncated
    (shards / "shard-000003.h5").unlink()  # lost
    manifest = _manifest(out)
    del manifest["shards"]["5"]  # killed between writing shard 5 and recording it
    (out / MANIFEST_NAME).write_text(json.dumps(manifest))
    (shards / ".shard-000006.h5.abc123.h5").write_bytes(b"half a shard")  # killed mid-write

    status = inspect_collection(out, specs)
    assert status.done == [0, 4, 6]
    assert sorted(status.bad) == [1, 2, 3] and status.unrecorded == [5]
    assert "checksum" in status.bad[1] and "missing" in status.bad[3]
    assert len(status.stale_temp_files) == 1 and not status.complete

    CALLS.clear()
    with caplog.at_level(logging.WARNING, logger="traversability.data.shards"):
        _collect(out, CountingTrial(), resume=True)
    redone = [s.trial_id for k in (1, 2, 3, 5) for s in specs[k * SHARD : (k + 1) * SHARD]]
    assert sorted(CALLS) == sorted(redone)
    text = caplog.text
    for name in ("shard-000001.h5", "shard-000002.h5", "shard-000003.h5", "shard-000005.h5"):
        assert name in text
    assert "temporary file" in text
    assert not list(shards.glob(".shard-*"))
    assert _bytes(out / MERGED_NAME) == reference[1]
    assert inspect_collection(out, specs).complete


@pytest.mark.slow
def test_kill_9_at_any_moment_then_resume(reference, tmp_path):
    out = tmp_path / "run"
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    code = "import sys; from tests.traversability.data.test_trialset import _collect_main as m; "
    code += "m(sys.argv[1], sys.argv[2])"
    # Two runs killed with SIGKILL: one once a shard is recorded, one later on.
    for wait_shards in (1, 3):
        proc = subprocess.Popen(
            [sys.executable, "-c", code, str(out), "0.05"],
            cwd=ROOT,
            env=env,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.PIPE,
        )
        try:
            deadline = time.monotonic() + 60
            while time.monotonic() < deadline and proc.poll() is None:
                try:
                    if len(_manifest(out)["shards"]) >= wait_shards:
                        break
                except (OSError, ValueError):
                    pass
                time.sleep(0.01)
            assert proc.poll() is None, proc.stderr.read().decode()
            time.sleep(0.05)  # somewhere inside the next shard
            os.kill(proc.pid, signal.SIGKILL)
        finally:
            proc.kill()
            proc.wait()
            proc.stderr.close()
        assert proc.returncode == -signal.SIGKILL
    assert not (out / MERGED_NAME).exists()
    assert 0 < len(_manifest(out)["shards"]) < 7
    trials = _collect(out, resume=True)
    assert trials.equals(reference[0])
    assert _bytes(out / MERGED_NAME) == reference[1]


def test_a_running_collection_locks_its_directory(tmp_path):
    from traversability.data.shards import _locked

    out = tmp_path / "run"
    with _locked(out), pytest.raises(ConfigError, match="another collection"):
        _collect(out)


def test_progress_bar_counts_trials(tmp_path, capsys):
    _collect(tmp_path / "run", progress=True)
    err = capsys.readouterr().err
    assert f"{N_TRIALS}/{N_TRIALS}" in err and "trial/s" in err


def test_bad_collection_inputs(tmp_path):
    with pytest.raises(InputError, match="shard_size"):
        _collect(tmp_path / "a", shard_size=0)
    with pytest.raises(ConfigError, match="scheduler"):
        _collect(tmp_path / "b", scheduler="nowhere")
    assert not (tmp_path / "b").exists()  # nothing written for a bad scheduler
    with pytest.raises(InputError, match="unique"):
        collect_trials(FakeTrial(), _specs()[:3] * 2, tmp_path / "c")
    with pytest.raises(InputError, match="TrialResult"):
        collect_trials(lambda s: None, _specs()[:3], tmp_path / "d")
    wrong = _specs()[5]
    with pytest.raises(InputError, match="for trial"):
        collect_trials(lambda s: FakeTrial()(wrong), _specs()[:3], tmp_path / "e")


def test_joblib_workers_give_the_same_bytes(reference, tmp_path):
    out = tmp_path / "run"
    _collect(out, workers=2)
    assert _bytes(out / MERGED_NAME) == reference[1]


@pytest.mark.slow
def test_dask_local_cluster_gives_the_same_bytes(reference, tmp_path):
    out = tmp_path / "run"
    specs = _specs()
    # Shards 0-4 come from the cluster (its run crashes in shard 5), the rest from a local
    # resume: the merged file must still equal the serial reference.
    with pytest.raises(TrialCrashed):
        _collect(out, FakeTrial(crash_on=specs[30].trial_id), workers=2, scheduler="local-cluster")
    assert sorted(_manifest(out)["shards"]) == ["0", "1", "2", "3", "4"]
    _collect(out, resume=True)
    assert _bytes(out / MERGED_NAME) == reference[1]


def test_read_trialset_accepts_a_finished_collection_folder(reference, tmp_path):
    trials, _ = reference
    out = tmp_path / "c"
    _collect(out)
    assert read_trialset(out).equals(trials)
    empty = tmp_path / "unfinished"
    empty.mkdir()
    with pytest.raises(DatasetFormatError, match="without trials.h5") as exc:
        read_trialset(empty)
    assert str(empty) in str(exc.value)
