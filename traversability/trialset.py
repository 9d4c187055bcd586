"""Trial outcomes, their HDF5 files, and resumable sharded collection of many trials.

A :class:`TrialResult` is what one physics trial (``traversability.collect``) records; a
:class:`TrialSet` holds many as columns. :func:`collect_trials` runs a trial function over a
plan (:mod:`traversability.plan`) in shards, through :func:`locmap.parallel.map_tasks`, so
that a run killed at any moment continues where it stopped.

HDF5 layout of a TrialSet (format version :data:`FORMAT_VERSION`)
-----------------------------------------------------------------
::

    /                attrs: kind = "locmap.TrialSet", format_version, world_id, world_seed
                            (-1 and has_world_seed = False when unknown), config (JSON),
                            fail_types (JSON list: code -> name), odometry_columns (JSON)
    /trial_id        (N,) int64
    /cell            (N, 2) int64        sample cell (row, col) of the plan
    /heading_index   (N,) int64
    /start_pose      (N, 3) float64      x, y, yaw when the drive began (the plan's pose
                                         when the settle failed)
    /success         (N,) bool
    /fail_type       (N,) int8           index into FAIL_TYPES
    /time_s          (N,) float64        driving time until the trial stopped (NaN when the
                                         settle failed)
    /end_pose        (N, 3) float64      x, y, yaw when it stopped (NaN when the settle failed)
    /drop_height_m   (N,) float64        drop height of the settle that succeeded (NaN if none)
    /odom_offsets    (N + 1,) int64      trial i's odometry is rows offsets[i]:offsets[i+1]
    /odometry        (M, 4) float64      t, x, y, yaw of the 20 Hz odometry, all trials

Writing the same TrialSet gives the same bytes (no time stamps are stored).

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
import dataclasses
import hashlib
import json
import logging
import math
import numbers
import os
import sys
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import h5py
import numpy as np

from locmap._io import atomic_path, atomic_write_text
from locmap.config import to_dict
from locmap.errors import ConfigError, DatasetFormatError, InputError
from traversability.dataset import FAIL_TYPES
from traversability.plan import TrialSpec

__all__ = [
    "FAIL_TYPES",
    "FORMAT_VERSION",
    "MANIFEST_NAME",
    "MERGED_NAME",
    "ODOMETRY_COLUMNS",
    "CollectionStatus",
    "TrialResult",
    "TrialSet",
    "collect_trials",
    "inspect_collection",
    "read_trialset",
    "write_trialset",
]

logger = logging.getLogger(__name__)

#: Version of the TrialSet HDF5 layout and of the collection manifest.
FORMAT_VERSION = 1
_KIND = "locmap.TrialSet"
_MANIFEST_KIND = "locmap.TrialCollection"

# FAIL_TYPES (trial outcomes; files store the index into this tuple) is the StripDataset's,
# so that a strip's fail_type code means the same in both files.
_FAIL_CODE = {name: i for i, name in enumerate(FAIL_TYPES)}
#: Columns of a trial's odometry trace.
ODOMETRY_COLUMNS = ("t", "x", "y", "yaw")

#: File names inside a collection directory.
MANIFEST_NAME = "manifest.json"
MERGED_NAME = "trials.h5"
_SHARD_DIR = "shards"
_LOCK_NAME = ".lock"


def _shard_name(index: int) -> str:
    return f"shard-{index:06d}.h5"


# ----------------------------------------------------------------------------------------
# One trial
# ----------------------------------------------------------------------------------------


def _int(value: Any, name: str) -> int:
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, numbers.Integral):
        raise InputError(f"{name}: expected an integer, got {value!r}")
    return int(value)


def _vec(value: Any, name: str, n: int) -> np.ndarray:
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise InputError(f"{name}: expected {n} numbers, got {value!r}") from exc
    if arr.shape != (n,):
        raise InputError(f"{name}: expected shape ({n},), got {arr.shape}")
    return arr


@dataclass(eq=False)
class TrialResult:
    """The outcome of one trial.

    Parameters
    ----------
    trial_id : int
        The plan's id of the trial.
    cell : (int, int)
        Sample cell (row, col).
    heading_index : int
        Heading ``k`` of the plan.
    start_pose : (3,) float64
        x, y, yaw when the drive began; the planned pose when the settle failed. Finite.
    success : bool
        The rover reached the destination.
    fail_type : str
        One of :data:`FAIL_TYPES`; ``"none"`` exactly when ``success``.
    time_s : float
        Driving time until the trial stopped (arrival, or the failure), >= 0; NaN when the
        settle failed.
    end_pose : (3,) float64
        x, y, yaw when it stopped; NaN when the settle failed.
    drop_height_m : float
        Drop height of the settle that succeeded (finite unless the settle failed).
    odometry : (K, 4) float64
        The odometry trace, columns :data:`ODOMETRY_COLUMNS`; K may be 0.

    Raises
    ------
    InputError
        On wrong types or shapes, or an inconsistent outcome.
    """

    trial_id: int
    cell: tuple[int, int]
    heading_index: int
    start_pose: np.ndarray
    success: bool
    fail_type: str
    time_s: float
    end_pose: np.ndarray
    drop_height_m: float
    odometry: np.ndarray = field(default_factory=lambda: np.zeros((0, len(ODOMETRY_COLUMNS))))

    def __post_init__(self) -> None:
        self.trial_id = _int(self.trial_id, "trial_id")
        try:
            row, col = self.cell
        except (TypeError, ValueError) as exc:
            raise InputError(f"cell: expected (row, col), got {self.cell!r}") from exc
        self.cell = (_int(row, "cell[0]"), _int(col, "cell[1]"))
        self.heading_index = _int(self.heading_index, "heading_index")
        self.start_pose = _vec(self.start_pose, "start_pose", 3)
        self.end_pose = _vec(self.end_pose, "end_pose", 3)
        if not isinstance(self.success, (bool, np.bool_)):
            raise InputError(f"success: expected a bool, got {self.success!r}")
        self.success = bool(self.success)
        if self.fail_type not in _FAIL_CODE:
            raise InputError(f"fail_type: expected one of {FAIL_TYPES}, got {self.fail_type!r}")
        if self.success != (self.fail_type == "none"):
            raise InputError(
                f"trial {self.trial_id}: success={self.success} with fail_type "
                f"{self.fail_type!r} (a success has fail type 'none', a failure another)"
            )
        self.time_s = float(self.time_s)
        self.drop_height_m = float(self.drop_height_m)
        odo = np.asarray(self.odometry, dtype=np.float64)
        if odo.ndim != 2 or odo.shape[1] != len(ODOMETRY_COLUMNS):
            raise InputError(
                f"odometry: expected shape (K, {len(ODOMETRY_COLUMNS)}) of "
                f"{ODOMETRY_COLUMNS}, got {odo.shape}"
            )
        self.odometry = odo
        if not np.isfinite(self.start_pose).all():
            raise InputError(f"start_pose: must be finite, got {self.start_pose.tolist()}")
        if self.fail_type != "settle_failed":
            if not (math.isfinite(self.time_s) and self.time_s >= 0):
                raise InputError(f"time_s: must be finite and >= 0, got {self.time_s}")
            if not np.isfinite(self.end_pose).all():
                raise InputError(f"end_pose: must be finite, got {self.end_pose.tolist()}")
            if not math.isfinite(self.drop_height_m):
                raise InputError(
                    f"drop_height_m: a trial that ran needs its finite drop height, got "
                    f"{self.drop_height_m}"
                )

    @classmethod
    def settle_failed(cls, spec: TrialSpec) -> TrialResult:
        """The record of a start whose every settle attempt failed.

        Parameters
        ----------
        spec : TrialSpec

        Returns
        -------
        TrialResult
            At the planned pose, no time, end pose or drop height, empty odometry.
        """
        nan3 = np.full(3, np.nan)
        return cls(
            trial_id=spec.trial_id,
            cell=spec.cell,
            heading_index=spec.heading_index,
            start_pose=spec.pose,
            success=False,
            fail_type="settle_failed",
            time_s=math.nan,
            end_pose=nan3,
            drop_height_m=math.nan,
        )

    def equals(self, other: Any) -> bool:
        """True if ``other`` is the same record exactly (NaN equal to NaN)."""
        if not isinstance(other, TrialResult):
            return False
        scalars = ("trial_id", "cell", "heading_index", "success", "fail_type")
        if any(getattr(self, k) != getattr(other, k) for k in scalars):
            return False
        return all(
            np.array_equal(np.asarray(getattr(self, k)), np.asarray(getattr(other, k)), True)
            for k in ("start_pose", "end_pose", "time_s", "drop_height_m", "odometry")
        )


# ----------------------------------------------------------------------------------------
# Many trials
# ----------------------------------------------------------------------------------------

# name: (dtype, trailing shape); every per-trial column of a TrialSet.
_COLUMNS: dict[str, tuple[np.dtype, tuple[int, ...]]] = {
    "trial_id": (np.dtype(np.int64), ()),
    "cell": (np.dtype(np.int64), (2,)),
    "heading_index": (np.dtype(np.int64), ()),
    "start_pose": (np.dtype(np.float64), (3,)),
    "success": (np.dtype(np.bool_), ()),
    "fail_type": (np.dtype(np.int8), ()),
    "time_s": (np.dtype(np.float64), ()),
    "end_pose": (np.dtype(np.float64), (3,)),
    "drop_height_m": (np.dtype(np.float64), ()),
}


def _config_dict(config: Any) -> dict:
    if config is None:
        return {}
    if not (isinstance(config, Mapping) or dataclasses.is_dataclass(config)):
        raise InputError(f"config: expected a mapping or a config dataclass, got {config!r}")
    try:
        plain = to_dict(config)
        # A round trip through JSON gives the canonical form the files store.
        return json.loads(json.dumps(plain, sort_keys=True))
    except (TypeError, ValueError, ConfigError) as exc:
        raise InputError(f"config: not JSON-serialisable ({exc})") from exc


def _seed(value: Any) -> int | None:
    if value is None:
        return None
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, numbers.Integral) or value < 0:
        raise InputError(f"world_seed: expected an integer >= 0 or None, got {value!r}")
    return int(value)


@dataclass(eq=False)
class TrialSet:
    """Many trial outcomes as columns, with where they came from.

    Parameters
    ----------
    trial_id : (N,) int64
        Unique.
    cell : (N, 2) int64
    heading_index : (N,) int64
    start_pose : (N, 3) float64
    success : (N,) bool
    fail_type : (N,) int8
        Index into :data:`FAIL_TYPES`; 0 ("none") exactly where ``success``.
    time_s : (N,) float64
    end_pose : (N, 3) float64
    drop_height_m : (N,) float64
    odom_offsets : (N + 1,) int64
        Trial ``i``'s odometry is ``odometry[odom_offsets[i]:odom_offsets[i + 1]]``.
    odometry : (M, 4) float64
        Columns :data:`ODOMETRY_COLUMNS`.
    world_id : str
    world_seed : int or None
    config : dict
        JSON-serialisable configuration that produced the trials.

    Notes
    -----
    Build one from records with :meth:`from_results`; see :class:`TrialResult` for the
    meaning of each column.
    """

    trial_id: np.ndarray
    cell: np.ndarray
    heading_index: np.ndarray
    start_pose: np.ndarray
    success: np.ndarray
    fail_type: np.ndarray
    time_s: np.ndarray
    end_pose: np.ndarray
    drop_height_m: np.ndarray
    odom_offsets: np.ndarray
    odometry: np.ndarray
    world_id: str = ""
    world_seed: int | None = None
    config: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        n = None
        for name, (dtype, tail) in _COLUMNS.items():
            a = np.asarray(getattr(self, name))
            if n is None:
                n = a.shape[0] if a.ndim else -1
            if a.shape != (n, *tail):
                raise InputError(f"{name}: expected shape {(n, *tail)}, got {a.shape}")
            if dtype.kind in "iu" and a.dtype.kind not in "iu" and a.size:
                raise InputError(f"{name}: expected integers, got dtype {a.dtype}")
            if dtype.kind == "b" and a.dtype.kind != "b" and a.size:
                raise InputError(f"{name}: expected booleans, got dtype {a.dtype}")
            setattr(self, name, np.ascontiguousarray(a, dtype=dtype))
        offsets = np.ascontiguousarray(self.odom_offsets, dtype=np.int64)
        odo = np.ascontiguousarray(self.odometry, dtype=np.float64)
        if odo.ndim != 2 or odo.shape[1] != len(ODOMETRY_COLUMNS):
            raise InputError(f"odometry: expected shape (M, 4), got {odo.shape}")
        if (
            offsets.shape != (n + 1,)
            or offsets[0] != 0
            or offsets[-1] != len(odo)
            or (np.diff(offsets) < 0).any()
        ):
            raise InputError(
                f"odom_offsets: expected {n + 1} non-decreasing offsets from 0 to "
                f"{len(odo)}, got shape {offsets.shape}"
            )
        self.odom_offsets, self.odometry = offsets, odo
        if n and (self.fail_type.min() < 0 or self.fail_type.max() >= len(FAIL_TYPES)):
            raise InputError(f"fail_type: codes must lie in [0, {len(FAIL_TYPES)})")
        bad = np.flatnonzero(self.success != (self.fail_type == 0))
        if bad.size:
            i = int(bad[0])
            raise InputError(
                f"fail_type[{i}]: success={bool(self.success[i])} with fail type "
                f"{FAIL_TYPES[self.fail_type[i]]!r}"
            )
        if len(np.unique(self.trial_id)) != n:
            raise InputError("trial_id: ids must be unique")
        self.world_id = str(self.world_id)
        self.world_seed = _seed(self.world_seed)
        self.config = _config_dict(self.config)

    # ------------------------------------------------------------------ building, viewing

    @classmethod
    def from_results(
        cls,
        results: Sequence[TrialResult],
        *,
        world_id: str = "",
        world_seed: int | None = None,
        config: Any = None,
    ) -> TrialSet:
        """Columns from a sequence of records (kept in their order).

        Parameters
        ----------
        results : sequence of TrialResult
        world_id : str
        world_seed : int, optional
        config : mapping or config dataclass, optional

        Returns
        -------
        TrialSet
        """
        results = list(results)
        for i, r in enumerate(results):
            if not isinstance(r, TrialResult):
                raise InputError(f"results[{i}]: expected a TrialResult, got {type(r).__name__}")
        n = len(results)
        lengths = np.fromiter((len(r.odometry) for r in results), np.int64, n)
        offsets = np.zeros(n + 1, np.int64)
        np.cumsum(lengths, out=offsets[1:])
        odo = (
            np.concatenate([r.odometry for r in results])
            if n
            else np.zeros((0, len(ODOMETRY_COLUMNS)))
        )
        return cls(
            trial_id=np.fromiter((r.trial_id for r in results), np.int64, n),
            cell=np.array([r.cell for r in results], np.int64).reshape(n, 2),
            heading_index=np.fromiter((r.heading_index for r in results), np.int64, n),
            start_pose=np.array([r.start_pose for r in results]).reshape(n, 3),
            success=np.fromiter((r.success for r in results), bool, n),
            fail_type=np.fromiter((_FAIL_CODE[r.fail_type] for r in results), np.int8, n),
            time_s=np.fromiter((r.time_s for r in results), np.float64, n),
            end_pose=np.array([r.end_pose for r in results]).reshape(n, 3),
            drop_height_m=np.fromiter((r.drop_height_m for r in results), np.float64, n),
            odom_offsets=offsets,
            odometry=odo,
            world_id=world_id,
            world_seed=world_seed,
            config=config,
        )

    @classmethod
    def concat(cls, sets: Sequence[TrialSet]) -> TrialSet:
        """Join TrialSets of one world, in order.

        Raises
        ------
        InputError
            If the sets differ in world id, world seed or config, or share a trial id.
        """
        sets = list(sets)
        if not sets:
            raise InputError("concat: needs at least one TrialSet")
        first = sets[0]
        for k, s in enumerate(sets[1:], start=1):
            for attr in ("world_id", "world_seed", "config"):
                if getattr(s, attr) != getattr(first, attr):
                    raise InputError(
                        f"concat: sets[{k}].{attr} = {getattr(s, attr)!r} differs from "
                        f"sets[0].{attr} = {getattr(first, attr)!r}"
                    )
        cols = {name: np.concatenate([getattr(s, name) for s in sets]) for name in _COLUMNS}
        lengths = np.concatenate([np.diff(s.odom_offsets) for s in sets])
        offsets = np.zeros(len(lengths) + 1, np.int64)
        np.cumsum(lengths, out=offsets[1:])
        return cls(
            **cols,
            odom_offsets=offsets,
            odometry=np.concatenate([s.odometry for s in sets]),
            world_id=first.world_id,
            world_seed=first.world_seed,
            config=first.config,
        )

    def __len__(self) -> int:
        return int(self.trial_id.shape[0])

    def odometry_of(self, i: int) -> np.ndarray:
        """(K, 4) float64: the odometry trace of row ``i`` (a view)."""
        return self.odometry[self.odom_offsets[i] : self.odom_offsets[i + 1]]

    def __getitem__(self, i: int) -> TrialResult:
        """Row ``i`` as a :class:`TrialResult`."""
        i = _int(i, "index")
        n = len(self)
        if not -n <= i < n:
            raise IndexError(f"trial index {i} out of range for {n} trials")
        i %= n
        return TrialResult(
            trial_id=int(self.trial_id[i]),
            cell=(int(self.cell[i, 0]), int(self.cell[i, 1])),
            heading_index=int(self.heading_index[i]),
            start_pose=self.start_pose[i].copy(),
            success=bool(self.success[i]),
            fail_type=FAIL_TYPES[self.fail_type[i]],
            time_s=float(self.time_s[i]),
            end_pose=self.end_pose[i].copy(),
            drop_height_m=float(self.drop_height_m[i]),
            odometry=self.odometry_of(i).copy(),
        )

    def results(self) -> list[TrialResult]:
        """Every row as a :class:`TrialResult`."""
        return [self[i] for i in range(len(self))]

    @property
    def fail_type_names(self) -> np.ndarray:
        """(N,) str: the :data:`FAIL_TYPES` name of each row."""
        return np.asarray(FAIL_TYPES)[self.fail_type]

    def subset(self, index: Any) -> TrialSet:
        """Rows ``index`` (integer array or boolean mask) as a new TrialSet (copies)."""
        idx = np.asarray(index)
        if idx.dtype == bool:
            idx = np.flatnonzero(idx)
        idx = idx.astype(np.intp).reshape(-1)
        return TrialSet.from_results(
            [self[int(i)] for i in idx],
            world_id=self.world_id,
            world_seed=self.world_seed,
            config=self.config,
        )

    def equals(self, other: Any) -> bool:
        """True if ``other`` holds the same trials and provenance exactly (NaN equal NaN)."""
        if not isinstance(other, TrialSet):
            return False
        if (self.world_id, self.world_seed, self.config) != (
            other.world_id,
            other.world_seed,
            other.config,
        ):
            return False
        return all(
            np.array_equal(getattr(self, k), getattr(other, k), equal_nan=k not in _INT_FIELDS)
            for k in (*_COLUMNS, "odom_offsets", "odometry")
        )

    def summary(self) -> dict:
        """Class balance, fail types and time statistics (JSON-friendly).

        Returns
        -------
        dict
            ``n``, ``world_id``, ``traversable_fraction`` (successes / trials),
            ``fail_types`` (counts by name), ``time_s`` (mean, median, 5th and 95th
            percentile of the successful trials) and ``time_s_histogram`` (counts of the
            successful times in 1 s bins from 0 to 15 s).
        """
        t = self.time_s[self.success]
        counts = np.bincount(self.fail_type, minlength=len(FAIL_TYPES))
        hist = np.histogram(t, bins=np.arange(16.0))[0] if len(t) else np.zeros(15, int)
        return {
            "n": len(self),
            "world_id": self.world_id,
            "traversable_fraction": float(self.success.mean()) if len(self) else math.nan,
            "fail_types": {name: int(c) for name, c in zip(FAIL_TYPES, counts)},
            "time_s": {
                "mean": float(t.mean()) if len(t) else math.nan,
                "median": float(np.median(t)) if len(t) else math.nan,
                "p5": float(np.percentile(t, 5)) if len(t) else math.nan,
                "p95": float(np.percentile(t, 95)) if len(t) else math.nan,
            },
            "time_s_histogram": [int(c) for c in hist],
        }

    def save(self, path: str | os.PathLike) -> Path:
        """Write to HDF5 atomically; see :func:`write_trialset`."""
        return write_trialset(path, self)

    @classmethod
    def load(cls, path: str | os.PathLike) -> TrialSet:
        """Read an HDF5 file; see :func:`read_trialset`."""
        return read_trialset(path)


_INT_FIELDS = ("trial_id", "cell", "heading_index", "success", "fail_type", "odom_offsets")


# ----------------------------------------------------------------------------------------
# HDF5
# ----------------------------------------------------------------------------------------

_COMPRESS = {"compression": "gzip", "compression_opts": 4, "shuffle": True}


def _put(h5: h5py.File, name: str, data: np.ndarray) -> None:
    # track_times=False: the same data must give the same bytes (resumed == uninterrupted).
    if data.size == 0:
        h5.create_dataset(name, data=data, track_times=False)
    else:
        h5.create_dataset(name, data=data, chunks=True, track_times=False, **_COMPRESS)


def write_trialset(path: str | os.PathLike, trials: TrialSet) -> Path:
    """Write a TrialSet to an HDF5 file, atomically.

    Parameters
    ----------
    path : str or os.PathLike
    trials : TrialSet

    Returns
    -------
    pathlib.Path
        ``path``. An existing file is replaced only when the write succeeded.
    """
    if not isinstance(trials, TrialSet):
        raise InputError(f"trials: expected a TrialSet, got {type(trials).__name__}")
    with atomic_path(path, suffix=".h5") as tmp, h5py.File(tmp, "w") as h5:
        h5.attrs["kind"] = _KIND
        h5.attrs["format_version"] = FORMAT_VERSION
        h5.attrs["world_id"] = trials.world_id
        h5.attrs["world_seed"] = -1 if trials.world_seed is None else trials.world_seed
        h5.attrs["has_world_seed"] = trials.world_seed is not None
        h5.attrs["config"] = json.dumps(trials.config, sort_keys=True)
        h5.attrs["fail_types"] = json.dumps(list(FAIL_TYPES))
        h5.attrs["odometry_columns"] = json.dumps(list(ODOMETRY_COLUMNS))
        for name in (*_COLUMNS, "odom_offsets", "odometry"):
            _put(h5, name, getattr(trials, name))
    return Path(path)


def _read_dataset(h5: h5py.File, name: str, path: str) -> np.ndarray:
    if name not in h5:
        raise DatasetFormatError("missing dataset", path=path, field=f"/{name}")
    obj = h5[name]
    if not isinstance(obj, h5py.Dataset):
        raise DatasetFormatError("expected a dataset, found a group", path=path, field=f"/{name}")
    try:
        return obj[()]
    except (OSError, ValueError, KeyError, RuntimeError) as exc:
        raise DatasetFormatError(
            f"unreadable (corrupt?): {exc}", path=path, field=f"/{name}"
        ) from None


def _json_attr(h5: h5py.File, key: str, path: str) -> Any:
    if key not in h5.attrs:
        raise DatasetFormatError("missing attribute", path=path, field=f"/@{key}")
    try:
        return json.loads(h5.attrs[key])
    except (TypeError, ValueError):
        raise DatasetFormatError("not valid JSON", path=path, field=f"/@{key}") from None


def read_trialset(path: str | os.PathLike) -> TrialSet:
    """Read a TrialSet written by :func:`write_trialset`.

    Parameters
    ----------
    path : str or os.PathLike
        The file, or a collection folder (:func:`collect_trials`) holding ``trials.h5``.

    Returns
    -------
    TrialSet

    Raises
    ------
    DatasetFormatError
        A missing, truncated or non-HDF5 file, another kind of file, an unsupported format
        version, a missing or malformed dataset or attribute, or inconsistent columns; the
        message names the file and the field.
    """
    path = os.fspath(path)
    if os.path.isdir(path):
        inner = os.path.join(path, "trials.h5")
        if not os.path.isfile(inner):
            raise DatasetFormatError(
                "a folder without trials.h5 (an unfinished collection? resume it)", path=path
            )
        path = inner
    if not os.path.exists(path):
        raise DatasetFormatError("no such file", path=path)
    try:
        h5 = h5py.File(path, "r")
    except OSError as exc:
        raise DatasetFormatError(
            f"not a readable HDF5 file (truncated or corrupt?): {exc}", path=path
        ) from None
    with h5:
        try:
            kind = h5.attrs.get("kind")
            version = h5.attrs.get("format_version")
        except (OSError, RuntimeError) as exc:
            raise DatasetFormatError(f"unreadable attributes: {exc}", path=path) from None
        if kind != _KIND:
            raise DatasetFormatError(
                f"not a TrialSet file (kind {kind!r}, expected {_KIND!r})",
                path=path,
                field="/@kind",
            )
        if version is None or int(version) != FORMAT_VERSION:
            raise DatasetFormatError(
                f"format version {version!r} is not supported (this reader knows {FORMAT_VERSION})",
                path=path,
                field="/@format_version",
            )
        if _json_attr(h5, "fail_types", path) != list(FAIL_TYPES):
            raise DatasetFormatError(
                f"fail type names differ from {list(FAIL_TYPES)}", path=path, field="/@fail_types"
            )
        if _json_attr(h5, "odometry_columns", path) != list(ODOMETRY_COLUMNS):
            raise DatasetFormatError(
                f"odometry columns differ from {list(ODOMETRY_COLUMNS)}",
                path=path,
                field="/@odometry_columns",
            )
        config = _json_attr(h5, "config", path)
        if not isinstance(config, dict):
            raise DatasetFormatError("expected a JSON object", path=path, field="/@config")
        data = {}
        n = None
        for name, (dtype, tail) in _COLUMNS.items():
            a = _read_dataset(h5, name, path)
            if a.dtype.kind != dtype.kind or a.shape[1:] != tail or a.ndim != 1 + len(tail):
                raise DatasetFormatError(
                    f"expected {dtype} with shape {('N', *tail)}, got {a.dtype} {a.shape}",
                    path=path,
                    field=f"/{name}",
                )
            if n is None:
                n = a.shape[0]
            elif a.shape[0] != n:
                raise DatasetFormatError(
                    f"has {a.shape[0]} rows, /trial_id has {n}", path=path, field=f"/{name}"
                )
            data[name] = a
        for name, kind in (("odom_offsets", "i"), ("odometry", "f")):
            a = _read_dataset(h5, name, path)
            if a.dtype.kind != kind:
                raise DatasetFormatError(f"wrong dtype {a.dtype}", path=path, field=f"/{name}")
            data[name] = a
        world_id = h5.attrs.get("world_id", "")
        seed = int(h5.attrs.get("world_seed", -1)) if h5.attrs.get("has_world_seed") else None
    try:
        return TrialSet(**data, world_id=str(world_id), world_seed=seed, config=config)
    except InputError as exc:
        field_name = str(exc).split(":", 1)[0].split("[", 1)[0]
        raise DatasetFormatError(str(exc), path=path, field=f"/{field_name}") from None


# ----------------------------------------------------------------------------------------
# Resumable sharded collection
# ----------------------------------------------------------------------------------------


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


@contextlib.contextmanager
def _scheduler_for(scheduler: str | None, workers: int) -> Iterator[str | None]:
    """Start one LocalCluster for the whole collection instead of one per shard."""
    from locmap.parallel import LOCAL_CLUSTER

    if scheduler != LOCAL_CLUSTER:
        yield scheduler
        return
    from distributed import LocalCluster

    cluster = LocalCluster(
        n_workers=workers, threads_per_worker=1, processes=True, dashboard_address=None
    )
    try:
        yield cluster.scheduler_address
    finally:
        cluster.close()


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


def _want_progress(progress: bool | None) -> bool:
    if progress is not None:
        return bool(progress)
    try:
        return bool(sys.stderr.isatty())
    except (AttributeError, ValueError):
        return False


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
        The plan (:func:`traversability.plan.plan_trials`); shard ``k`` holds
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

    from locmap.parallel import map_tasks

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
                disable=not _want_progress(progress),
                file=sys.stderr,
                smoothing=0.05,
            ) as bar,
            _scheduler_for(scheduler if todo else None, workers) as address,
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
