"""Resumable sharded collection of many trials.

:func:`collect_trials` runs a trial function over a plan (:mod:`traversability.data.plan`)
in shards, through :func:`locmap.parallel.map_tasks`, so that a run killed at any moment
continues where it stopped; the shards are :class:`~traversability.data.trialset.TrialSet`
files (:mod:`traversability.data.trialset_io`), merged when every shard is done.

Collection directory
--------------------
::

    out_dir/manifest.json         the plan's identity and one record per finished shard
                                  (file name, SHA-256 of its bytes, trial ids)
    out_dir/shards/shard-NNNNNN.h5  one TrialSet per shard of ``shard_size`` trials
    out_dir/trials.h5             the merged TrialSet, written when every shard is done
    out_dir/.lock                 held (flock) while a collection runs

A shard file is written atomically (temporary file, fsync, rename) and only then recorded in
the manifest, itself replaced atomically. A kill at any moment therefore leaves every shard
either recorded with its checksum, or unrecorded (and redone on resume): no trial is lost or
counted twice. On resume a recorded shard is trusted only if its bytes still hash to the
recorded SHA-256 and it reads back with exactly the planned trial ids; otherwise it is
reported (``logging`` warning) and redone. Temporary files of a killed write are removed.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import logging
import math
import os
import sys
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from locmap._io import atomic_write_text
from locmap.errors import ConfigError, DatasetFormatError, InputError
from traversability.data.plan import TrialSpec
from traversability.data.trialset import (
    FORMAT_VERSION,
    TrialResult,
    TrialSet,
    _config_dict,
    _int,
    _seed,
)
from traversability.data.trialset_io import read_trialset, write_trialset

__all__ = [
    "MANIFEST_NAME",
    "MERGED_NAME",
    "CollectionStatus",
    "collect_trials",
    "inspect_collection",
]

logger = logging.getLogger(__name__)

_MANIFEST_KIND = "locmap.TrialCollection"

#: File names inside a collection directory.
MANIFEST_NAME = "manifest.json"
MERGED_NAME = "trials.h5"
_SHARD_DIR = "shards"
_LOCK_NAME = ".lock"


def _shard_name(index: int) -> str:
    return f"shard-{index:06d}.h5"


@dataclass
class CollectionStatus:
    """What a collection directory holds.

    Attributes
    ----------
    n_trials, n_shards : int
        Size of the plan.
    done : list of int
        Shards recorded in the manifest whose files verify.
    bad : dict of int to str
        Shards recorded but not trustworthy (missing, checksum mismatch, unreadable, wrong
        trials), with the reason.
    unrecorded : list of int
        Shard files present but not in the manifest (a run was killed between writing the
        shard and recording it).
    stale_temp_files : list of str
        Temporary files of interrupted writes.
    merged : bool
        The merged ``trials.h5`` exists.
    """

    n_trials: int
    n_shards: int
    done: list[int]
    bad: dict[int, str]
    unrecorded: list[int]
    stale_temp_files: list[str]
    merged: bool

    @property
    def complete(self) -> bool:
        """Every shard is done."""
        return len(self.done) == self.n_shards


def _sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def _plan_digest(specs: Sequence[TrialSpec]) -> str:
    h = hashlib.sha256()
    for s in specs:
        h.update(
            f"{s.trial_id},{s.cell[0]},{s.cell[1]},{s.heading_index},"
            f"{s.x!r},{s.y!r},{s.yaw!r};".encode()
        )
    return h.hexdigest()


def _check_specs(specs: Any) -> list[TrialSpec]:
    specs = list(specs)
    for i, s in enumerate(specs):
        if not isinstance(s, TrialSpec):
            raise InputError(f"specs[{i}]: expected a TrialSpec, got {type(s).__name__}")
    ids = [s.trial_id for s in specs]
    if len(set(ids)) != len(ids):
        raise InputError("specs: trial ids must be unique")
    return specs


def _new_manifest(specs, shard_size, world_id, world_seed, config) -> dict:
    return {
        "kind": _MANIFEST_KIND,
        "format_version": FORMAT_VERSION,
        "world_id": world_id,
        "world_seed": world_seed,
        "config": config,
        "shard_size": shard_size,
        "n_trials": len(specs),
        "n_shards": math.ceil(len(specs) / shard_size),
        "plan_sha256": _plan_digest(specs),
        "shards": {},
    }


def _write_manifest(out: Path, manifest: dict) -> None:
    atomic_write_text(out / MANIFEST_NAME, json.dumps(manifest, indent=1, sort_keys=True) + "\n")


def _read_manifest(out: Path) -> dict:
    path = out / MANIFEST_NAME
    try:
        manifest = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, ValueError) as exc:
        raise DatasetFormatError(f"unreadable collection manifest ({exc})", path=path) from None
    if not isinstance(manifest, dict) or manifest.get("kind") != _MANIFEST_KIND:
        raise DatasetFormatError("not a trial collection manifest", path=path, field="kind")
    if manifest.get("format_version") != FORMAT_VERSION:
        raise DatasetFormatError(
            f"format version {manifest.get('format_version')!r} is not supported (this "
            f"reader knows {FORMAT_VERSION})",
            path=path,
            field="format_version",
        )
    for key, kind in (("shards", dict), ("shard_size", int), ("n_shards", int)):
        if not isinstance(manifest.get(key), kind):
            raise DatasetFormatError(f"expected {kind.__name__}", path=path, field=key)
    return manifest


def _check_same_plan(manifest: dict, expected: dict, out: Path) -> None:
    for key in ("world_id", "world_seed", "config", "shard_size", "n_trials", "plan_sha256"):
        if manifest.get(key) != expected[key]:
            what = "the trial plan" if key == "plan_sha256" else key
            raise ConfigError(
                f"{out / MANIFEST_NAME}: {key}: the collection in this directory was started "
                f"with a different {what} ({manifest.get(key)!r}, now {expected[key]!r}); "
                "resume it with the same settings or collect into another directory"
            )


def _verify_shard(
    out: Path, index: int, record: Any, specs: Sequence[TrialSpec], manifest: dict
) -> str | None:
    """None if the recorded shard can be trusted, else why not."""
    if not isinstance(record, dict) or not isinstance(record.get("sha256"), str):
        return "malformed manifest record"
    path = out / _SHARD_DIR / _shard_name(index)
    if not path.is_file():
        return "file missing"
    if _sha256(path) != record["sha256"]:
        return "checksum mismatch (file changed or corrupted after it was written)"
    try:
        shard = read_trialset(path)
    except DatasetFormatError as exc:
        return f"unreadable: {exc}"
    expected = [s.trial_id for s in specs]
    if shard.trial_id.tolist() != expected:
        return "holds other trials than the plan's"
    if (shard.world_id, shard.world_seed, shard.config) != (
        manifest["world_id"],
        manifest["world_seed"],
        manifest["config"],
    ):
        return "written for another world or config"
    return None


def _shard_specs(specs: Sequence[TrialSpec], index: int, size: int) -> Sequence[TrialSpec]:
    return specs[index * size : (index + 1) * size]


def _stale_temp_files(out: Path) -> list[Path]:
    """Leftovers of :func:`locmap._io.atomic_path` writes killed before their rename."""
    found = sorted(out.glob(f".{MANIFEST_NAME}.*")) + sorted(out.glob(f".{MERGED_NAME}.*"))
    if (out / _SHARD_DIR).is_dir():
        found += sorted((out / _SHARD_DIR).glob(".shard-*.h5.*"))
    return found


def _scan(out: Path, specs, manifest: dict) -> CollectionStatus:
    size = manifest["shard_size"]
    done, bad = [], {}
    for key, record in sorted(manifest["shards"].items(), key=lambda kv: str(kv[0])):
        try:
            index = int(key)
        except ValueError:
            continue
        if not 0 <= index < manifest["n_shards"]:
            continue
        reason = _verify_shard(out, index, record, _shard_specs(specs, index, size), manifest)
        if reason is None:
            done.append(index)
        else:
            bad[index] = reason
    recorded = set(done) | set(bad)
    unrecorded = []
    if (out / _SHARD_DIR).is_dir():
        for index in range(manifest["n_shards"]):
            if index not in recorded and (out / _SHARD_DIR / _shard_name(index)).exists():
                unrecorded.append(index)
    return CollectionStatus(
        n_trials=manifest["n_trials"],
        n_shards=manifest["n_shards"],
        done=sorted(done),
        bad=bad,
        unrecorded=unrecorded,
        stale_temp_files=[str(p) for p in _stale_temp_files(out)],
        merged=(out / MERGED_NAME).is_file(),
    )


def inspect_collection(out_dir: str | os.PathLike, specs: Sequence[TrialSpec]) -> CollectionStatus:
    """Check a collection directory without changing it.

    Parameters
    ----------
    out_dir : str or os.PathLike
    specs : sequence of TrialSpec
        The plan the collection was started with.

    Returns
    -------
    CollectionStatus

    Raises
    ------
    DatasetFormatError
        If there is no readable manifest.
    ConfigError
        If the manifest belongs to another plan.
    """
    out = Path(out_dir)
    specs = _check_specs(specs)
    manifest = _read_manifest(out)
    if manifest.get("plan_sha256") != _plan_digest(specs):
        raise ConfigError(f"{out / MANIFEST_NAME}: plan_sha256: the collection has another plan")
    return _scan(out, specs, manifest)


@contextlib.contextmanager
def _locked(out: Path) -> Iterator[None]:
    """Hold an exclusive lock on the directory; released by the OS even on kill -9."""
    import fcntl

    out.mkdir(parents=True, exist_ok=True)
    fd = os.open(out / _LOCK_NAME, os.O_RDWR | os.O_CREAT, 0o644)
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            raise ConfigError(f"{out}: another collection is running in this directory") from None
        yield
    finally:
        os.close(fd)


def _check_result(result: Any, spec: TrialSpec) -> TrialResult:
    if not isinstance(result, TrialResult):
        raise InputError(
            f"trial_fn returned {type(result).__name__} for trial {spec.trial_id}, "
            "expected a TrialResult"
        )
    if (result.trial_id, result.cell, result.heading_index) != (
        spec.trial_id,
        spec.cell,
        spec.heading_index,
    ):
        raise InputError(
            f"trial_fn returned trial {result.trial_id} cell {result.cell} heading "
            f"{result.heading_index} for trial {spec.trial_id} cell {spec.cell} heading "
            f"{spec.heading_index}"
        )
    return result


def collect_trials(
    trial_fn: Callable[[TrialSpec], TrialResult],
    specs: Sequence[TrialSpec],
    out_dir: str | os.PathLike,
    *,
    world_id: str = "",
    world_seed: int | None = None,
    config: Any = None,
    shard_size: int = 64,
    workers: int = 1,
    scheduler: str | None = None,
    resume: bool = False,
    progress: bool | None = None,
) -> TrialSet:
    """Run every planned trial, in shards that survive a kill, and merge them.

    Parameters
    ----------
    trial_fn : callable
        ``trial_fn(spec) -> TrialResult``. Must be deterministic given the spec (draw any
        randomness from ``trial_seed(world_seed, spec.trial_id)``) for the output not to
        depend on the backend, and picklable for process backends; it is sent with every
        task, so keep it small (e.g. a world id and config that build the world lazily, once
        per process).
    specs : sequence of TrialSpec
        The plan (:func:`traversability.data.plan.plan_trials`); shard ``k`` holds
        ``specs[k * shard_size:(k + 1) * shard_size]``.
    out_dir : str or os.PathLike
        Collection directory (see the module docstring); created if missing.
    world_id, world_seed, config
        Provenance stored with every shard and in the merged TrialSet.
    shard_size : int
        Trials per shard: what a kill can cost at most. With several workers each shard
        ends with a barrier, so keep it well above ``workers``.
    workers : int
        Local processes (1 = in this process).
    scheduler : str, optional
        ``None``, ``"local-cluster"`` (started once for the whole collection) or a Dask
        scheduler address; see :func:`locmap.parallel.map_tasks`.
    resume : bool
        Continue the collection in ``out_dir``: verified shards are kept, missing, corrupt
        or unrecorded ones are (re)run. Without it, a directory that already holds a
        collection is refused (nothing is deleted).
    progress : bool, optional
        tqdm bar (trials, trials/s, ETA) on stderr; default: only when stderr is a terminal.

    Returns
    -------
    TrialSet
        Every trial in plan order; also written to ``out_dir/trials.h5``. Identical (same
        bytes on disk) for any backend, worker count or interruption when ``trial_fn`` is
        deterministic.

    Raises
    ------
    ConfigError
        ``out_dir`` holds a collection and ``resume`` is False, the collection there was
        started with another plan or provenance, or another process is collecting into it.
    InputError
        Bad specs or parameters, or ``trial_fn`` returned something other than the
        TrialResult of the spec it was given.
    Exception
        Whatever ``trial_fn`` raises; the shards finished before it are kept.
    """
    from tqdm import tqdm

    from locmap.parallel import map_tasks, shared_scheduler

    specs = _check_specs(specs)
    shard_size = _int(shard_size, "shard_size")
    if shard_size < 1:
        raise InputError(f"shard_size: expected an integer >= 1, got {shard_size}")
    workers = _int(workers, "workers")
    if workers < 1:
        raise InputError(f"workers: expected an integer >= 1, got {workers}")
    # An empty task list runs nothing but checks the scheduler before anything is written.
    map_tasks(len, [], workers=workers, scheduler=scheduler)
    world_seed = _seed(world_seed)
    config = _config_dict(config)
    out = Path(out_dir)
    expected = _new_manifest(specs, shard_size, str(world_id), world_seed, config)

    with _locked(out):
        manifest_path = out / MANIFEST_NAME
        if manifest_path.exists() or (out / _SHARD_DIR).exists():
            if not resume:
                raise ConfigError(
                    f"{out}: already holds a trial collection; pass resume=True (--resume) to "
                    "continue it, or choose another directory"
                )
            if not manifest_path.exists():
                raise DatasetFormatError(
                    "shards without a manifest: not a collection this code can resume",
                    path=manifest_path,
                )
            manifest = _read_manifest(out)
            _check_same_plan(manifest, expected, out)
        else:
            manifest = expected
            _write_manifest(out, manifest)
        (out / _SHARD_DIR).mkdir(exist_ok=True)

        status = _scan(out, specs, manifest)
        for p in status.stale_temp_files:
            logger.warning("%s: temporary file of an interrupted write, removed", p)
            Path(p).unlink(missing_ok=True)
        for index, reason in sorted(status.bad.items()):
            logger.warning(
                "%s: %s; the shard is redone", out / _SHARD_DIR / _shard_name(index), reason
            )
            manifest["shards"].pop(str(index), None)
        for index in status.unrecorded:
            logger.warning(
                "%s: not recorded in the manifest (the run stopped before it was); redone",
                out / _SHARD_DIR / _shard_name(index),
            )
        if status.bad:
            _write_manifest(out, manifest)

        done = set(status.done)
        todo = [k for k in range(manifest["n_shards"]) if k not in done]
        n_done = sum(len(_shard_specs(specs, k, shard_size)) for k in done)
        serial = workers == 1 and scheduler is None
        with (
            tqdm(
                total=len(specs),
                initial=n_done,
                unit="trial",
                desc="trials",
                disable=None if progress is None else not progress,  # None: tqdm asks isatty
                file=sys.stderr,
                smoothing=0.05,
            ) as bar,
            shared_scheduler(scheduler if todo else None, workers) as address,
        ):
            fn: Callable[[TrialSpec], TrialResult] = trial_fn
            if serial:

                def fn(spec: TrialSpec) -> TrialResult:
                    result = trial_fn(spec)
                    bar.update(1)
                    return result

            for index in todo:
                chunk = _shard_specs(specs, index, shard_size)
                results = map_tasks(fn, chunk, workers=workers, scheduler=address, progress=False)
                results = [_check_result(r, s) for r, s in zip(results, chunk)]
                shard = TrialSet.from_results(
                    results, world_id=str(world_id), world_seed=world_seed, config=config
                )
                path = out / _SHARD_DIR / _shard_name(index)
                write_trialset(path, shard)
                manifest["shards"][str(index)] = {
                    "file": f"{_SHARD_DIR}/{_shard_name(index)}",
                    "sha256": _sha256(path),
                    "n_trials": len(shard),
                    "first_trial_id": int(shard.trial_id[0]),
                    "last_trial_id": int(shard.trial_id[-1]),
                }
                _write_manifest(out, manifest)
                if not serial:
                    bar.update(len(chunk))

        merged = _merge(out, specs, manifest)
        write_trialset(out / MERGED_NAME, merged)
    return merged


def _merge(out: Path, specs: Sequence[TrialSpec], manifest: dict) -> TrialSet:
    size = manifest["shard_size"]
    parts = []
    for index in range(manifest["n_shards"]):
        path = out / _SHARD_DIR / _shard_name(index)
        reason = _verify_shard(
            out,
            index,
            manifest["shards"].get(str(index)),
            _shard_specs(specs, index, size),
            manifest,
        )
        if reason is not None:  # changed under our feet while we held the lock
            raise DatasetFormatError(f"shard cannot be merged: {reason}", path=path)
        parts.append(read_trialset(path))
    if not parts:
        return TrialSet.from_results(
            [],
            world_id=manifest["world_id"],
            world_seed=manifest["world_seed"],
            config=manifest["config"],
        )
    return TrialSet.concat(parts)
