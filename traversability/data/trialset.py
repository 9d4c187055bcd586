"""Trial outcomes: the record of one trial and many of them as columns.

A :class:`TrialResult` is what one physics trial (:mod:`traversability.data.trials`) records;
a :class:`TrialSet` holds many as columns, with the world and configuration they came from.
Their HDF5 files are :mod:`traversability.data.trialset_io`; collecting many trials in
resumable shards is :mod:`traversability.data.shards`.
"""

from __future__ import annotations

import dataclasses
import json
import math
import numbers
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from locmap.config import to_dict
from locmap.errors import ConfigError, InputError
from traversability.data.dataset import FAIL_TYPES
from traversability.data.plan import TrialSpec

__all__ = [
    "FAIL_TYPES",
    "FORMAT_VERSION",
    "ODOMETRY_COLUMNS",
    "TrialResult",
    "TrialSet",
]

#: Version of the TrialSet HDF5 layout and of the collection manifest.
FORMAT_VERSION = 1

# FAIL_TYPES (trial outcomes; files store the index into this tuple) is the StripDataset's,
# so that a strip's fail_type code means the same in both files.
_FAIL_CODE = {name: i for i, name in enumerate(FAIL_TYPES)}
#: Columns of a trial's odometry trace.
ODOMETRY_COLUMNS = ("t", "x", "y", "yaw")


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
        """Write to HDF5 atomically; see :func:`~traversability.data.trialset_io.write_trialset`."""
        from traversability.data.trialset_io import write_trialset

        return write_trialset(path, self)

    @classmethod
    def load(cls, path: str | os.PathLike) -> TrialSet:
        """Read an HDF5 file; see :func:`~traversability.data.trialset_io.read_trialset`."""
        from traversability.data.trialset_io import read_trialset

        return read_trialset(path)


_INT_FIELDS = ("trial_id", "cell", "heading_index", "success", "fail_type", "odom_offsets")
