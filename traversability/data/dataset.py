"""Strip datasets: the strips that traversability models consume, their labels and splits.

A *strip* is an 8.5 m x 4.0 m height map at 5 cm (170 x 80 cells) aligned with the driving
direction of one trial. Row 0 is its back edge: the rover starts with its back edge 1.0 m
(20 rows) ahead of row 0, drives from the bottom (row 0) towards the top (row 169) for
4.614 m, and the strip ends 0.6 m ahead of its front edge at the destination
(1.0 + 2.286 + 4.614 + 0.6 = 8.5 m). Columns run from left to right across the 4 m width.
Heights are in metres in the world frame; NaN marks a cell the source map does not know.

Files: :mod:`traversability.data.dataset_io` (HDF5). What a model sees of a strip (heights
relative to the start cell, the variance channel, the torch view) is
:mod:`traversability.data.normalize`.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, field, fields
from pathlib import Path

import numpy as np

from locmap.errors import ConfigError, InputError
from traversability.data.geometry import (
    BACK_MARGIN_M,
    DRIVE_DISTANCE_M,
    FRONT_MARGIN_M,
    ROBOT_LENGTH_M,
    ROBOT_WIDTH_M,
    STRIP_RESOLUTION,
    STRIP_SHAPE,
)

__all__ = [
    "BACK_MARGIN_M",
    "DRIVE_DISTANCE_M",
    "FAIL_TYPES",
    "FORMAT_VERSION",
    "FRONT_MARGIN_M",
    "RESOLUTION",
    "ROVER_LENGTH_M",
    "ROVER_WIDTH_M",
    "STRIP_SHAPE",
    "TRACK_WIDTH_M",
    "StripDataset",
    "plot_time_histogram",
    "region_split",
    "stratified_split",
]

#: Version of the HDF5 layout written by :func:`write_strip_dataset`; readers refuse others.
FORMAT_VERSION = 1

# The strip geometry (thesis section 5.4) has one definition, in traversability.data.geometry:
# STRIP_SHAPE (rows, columns: 8.5 m along the driving direction, 4.0 m across), the free
# space behind the rover's back edge at the start, the straight driving distance and the
# margin ahead at the end. The dataset re-exports it under its own names.
#: Cell size of a strip in metres.
RESOLUTION = STRIP_RESOLUTION
#: Rover length and width (NASA SRC scout).
ROVER_LENGTH_M = ROBOT_LENGTH_M
ROVER_WIDTH_M = ROBOT_WIDTH_M
#: Rover track (wheel centre to wheel centre).
TRACK_WIDTH_M = 1.87325

#: Trial outcomes; ``fail_type`` stores the index into this tuple.
FAIL_TYPES = ("none", "timeout", "overturn", "heading", "left", "right", "back", "settle_failed")
_FAIL_CODE = {name: i for i, name in enumerate(FAIL_TYPES)}


def _as_fail_codes(values, n: int) -> np.ndarray:
    arr = np.asarray(values)
    if arr.shape != (n,):
        raise InputError(f"fail_type: expected shape ({n},), got {arr.shape}")
    if arr.dtype.kind in "USO":
        codes = np.empty(n, np.int8)
        for i, v in enumerate(arr.tolist()):
            if v not in _FAIL_CODE:
                raise InputError(f"fail_type[{i}]: unknown fail type {v!r}; known: {FAIL_TYPES}")
            codes[i] = _FAIL_CODE[v]
        return codes
    if arr.dtype.kind not in "iu":
        raise InputError(f"fail_type: expected strings or small ints, got dtype {arr.dtype}")
    if n and (arr.min() < 0 or arr.max() >= len(FAIL_TYPES)):
        raise InputError(f"fail_type: codes must lie in [0, {len(FAIL_TYPES)})")
    return arr.astype(np.int8)


@dataclass
class StripDataset:
    """Strips cut from one height map, with the outcome of the trial each belongs to.

    Parameters
    ----------
    strips : (N, 170, 80) float32
        Heights in metres; NaN = unknown cell of the source map. Row 0 is the back edge.
    success : (N,) bool
        The rover reached the end of the strip.
    time_s : (N,) float32
        Time the traversal took; NaN for failures.
    fail_type : (N,) int8 or str
        Outcome, a name of :data:`FAIL_TYPES` or its index ("none" for successes).
    start_pose : (N, 3) float64
        World x, y, yaw at the start.
    trial_id : (N,) int64
    cell : (N, 2) int64
        Sample cell (row, column) of the trial plan.
    heading_index : (N,) int64
    variance : (N, 170, 80) float32, optional
        Height variance of the source map in m^2 (NaN = unknown).
    world_id, map_id, localizer : str
        Where the trials and the map came from (``localizer`` = "truth" for the true map).
    resolution : float
        Cell size in metres (0.05).

    Raises
    ------
    InputError
        On wrong shapes, dtypes or inconsistent labels.
    """

    strips: np.ndarray
    success: np.ndarray
    time_s: np.ndarray
    fail_type: np.ndarray
    start_pose: np.ndarray
    trial_id: np.ndarray
    cell: np.ndarray
    heading_index: np.ndarray
    variance: np.ndarray | None = None
    world_id: str = ""
    map_id: str = ""
    localizer: str = ""
    resolution: float = RESOLUTION
    extra: dict = field(default_factory=dict, repr=False)

    def __post_init__(self) -> None:
        strips = np.asarray(self.strips)
        if strips.ndim != 3 or strips.shape[1:] != STRIP_SHAPE:
            raise InputError(f"strips: expected shape (N, 170, 80), got {strips.shape}")
        if strips.dtype.kind != "f":
            raise InputError(f"strips: expected floats, got dtype {strips.dtype}")
        self.strips = np.asarray(strips, np.float32)
        n = len(self.strips)
        if np.isinf(self.strips).any():
            raise InputError("strips: contains +-inf (use NaN for unknown cells)")
        if self.variance is not None:
            var = np.asarray(self.variance, np.float32)
            if var.shape != self.strips.shape:
                raise InputError(f"variance: expected shape {self.strips.shape}, got {var.shape}")
            if (var < 0).any():
                raise InputError("variance: negative values")
            self.variance = var

        def vec(name, dtype, shape):
            a = np.asarray(getattr(self, name))
            if a.shape != shape:
                raise InputError(f"{name}: expected shape {shape}, got {a.shape}")
            if np.dtype(dtype).kind in "iu" and a.dtype.kind not in "iub":
                raise InputError(f"{name}: expected integers, got dtype {a.dtype}")
            setattr(self, name, a.astype(dtype, copy=False))

        vec("success", np.bool_, (n,))
        vec("time_s", np.float32, (n,))
        vec("start_pose", np.float64, (n, 3))
        vec("trial_id", np.int64, (n,))
        vec("cell", np.int64, (n, 2))
        vec("heading_index", np.int64, (n,))
        self.fail_type = _as_fail_codes(self.fail_type, n)
        if not np.array_equal(self.success, self.fail_type == 0):
            bad = int(np.flatnonzero(self.success != (self.fail_type == 0))[0])
            raise InputError(
                f"fail_type[{bad}]: success must have fail type 'none' and failures another "
                f"(success={bool(self.success[bad])}, fail_type={FAIL_TYPES[self.fail_type[bad]]})"
            )
        t_ok = self.time_s[self.success]
        if not (np.isfinite(t_ok).all() and (t_ok > 0).all()):
            raise InputError("time_s: successful trials need a finite, positive time")
        if not np.isnan(self.time_s[~self.success]).all():
            raise InputError("time_s: failed trials must have time NaN")
        if not np.isfinite(self.start_pose).all():
            raise InputError("start_pose: must be finite")
        if len(np.unique(self.trial_id)) != n:
            raise InputError("trial_id: ids must be unique")
        if not (np.isfinite(self.resolution) and self.resolution > 0):
            raise InputError(f"resolution: must be > 0, got {self.resolution!r}")
        for name in ("world_id", "map_id", "localizer"):
            setattr(self, name, str(getattr(self, name)))

    def __len__(self) -> int:
        return len(self.strips)

    @property
    def fail_type_names(self) -> np.ndarray:
        """(N,) str: :data:`FAIL_TYPES` names of ``fail_type``."""
        return np.asarray(FAIL_TYPES)[self.fail_type]

    @property
    def positive_rate(self) -> float:
        """Fraction of traversable (successful) strips: the always-positive accuracy."""
        return float(self.success.mean()) if len(self) else float("nan")

    @property
    def unknown_fraction(self) -> float:
        """Fraction of NaN cells over all strips."""
        return float(np.isnan(self.strips).mean()) if len(self) else 0.0

    def subset(self, index) -> StripDataset:
        """The rows ``index`` (integer array or boolean mask) as a new dataset (copies)."""
        idx = np.asarray(index)
        if idx.dtype == bool:
            idx = np.flatnonzero(idx)
        kw = {}
        for f in fields(self):
            v = getattr(self, f.name)
            if isinstance(v, np.ndarray):
                kw[f.name] = v[idx]
            else:
                kw[f.name] = v
        return StripDataset(**kw)

    def save(self, path: str | os.PathLike) -> Path:
        """Write to HDF5 atomically; see :func:`.dataset_io.write_strip_dataset`."""
        from traversability.data.dataset_io import write_strip_dataset

        return write_strip_dataset(path, self)

    @classmethod
    def load(cls, path: str | os.PathLike) -> StripDataset:
        """Read an HDF5 file written by :meth:`save`; see :func:`.dataset_io.read_strip_dataset`."""
        from traversability.data.dataset_io import read_strip_dataset

        return read_strip_dataset(path)

    def summary(self) -> dict:
        """Size, class balance, fail types and time statistics (JSON-friendly)."""
        t = self.time_s[self.success]
        counts = np.bincount(self.fail_type, minlength=len(FAIL_TYPES))
        return {
            "n": len(self),
            "world_id": self.world_id,
            "map_id": self.map_id,
            "localizer": self.localizer,
            "positive_rate": self.positive_rate,
            "fail_types": {n: int(c) for n, c in zip(FAIL_TYPES, counts) if c},
            "time_s_mean": float(t.mean()) if len(t) else float("nan"),
            "time_s_median": float(np.median(t)) if len(t) else float("nan"),
            "time_s_p5_p95": [float(v) for v in np.percentile(t, [5, 95])] if len(t) else [],
            "unknown_fraction": self.unknown_fraction,
            "has_variance": self.variance is not None,
        }


# ----------------------------------------------------------------------------------------
# Splits
# ----------------------------------------------------------------------------------------


def stratified_split(
    ds_or_labels, test_fraction: float = 0.2, *, seed: int | None = 0
) -> tuple[np.ndarray, np.ndarray]:
    """Seeded train/test split that keeps the class balance in both parts (thesis: 80/20).

    Parameters
    ----------
    ds_or_labels : StripDataset or (N,) bool
        The dataset, or its success labels.
    test_fraction : float
        Fraction of samples in the test part, in (0, 1).
    seed : int or None

    Returns
    -------
    train_idx, test_idx : (N_train,), (N_test,) int64
        Sorted indices.
    """
    from sklearn.model_selection import train_test_split

    y = ds_or_labels.success if isinstance(ds_or_labels, StripDataset) else ds_or_labels
    y = np.asarray(y, bool)
    if not 0 < test_fraction < 1:
        raise ConfigError(f"test_fraction: must lie in (0, 1), got {test_fraction!r}")
    idx = np.arange(len(y))
    counts = np.bincount(y.astype(int), minlength=2)
    if len(y) < 2:
        raise InputError(f"need at least 2 samples to split, got {len(y)}")
    n_test = min(max(math.ceil(test_fraction * len(y)), 1), len(y) - 1)
    # stratifying needs 2 members of each class and room for both classes in each part;
    # otherwise (tiny or one-class sets) the split is a plain seeded one
    can = counts.min() >= 2 and min(n_test, len(y) - n_test) >= 2
    stratify = y if can else None
    tr, te = train_test_split(idx, test_size=n_test, random_state=seed, stratify=stratify)
    return np.sort(tr).astype(np.int64), np.sort(te).astype(np.int64)


def region_split(
    ds: StripDataset,
    test_fraction: float = 0.2,
    *,
    block_m: float = 20.0,
    gap_m: float | None = None,
    seed: int | None = 0,
) -> tuple[np.ndarray, np.ndarray]:
    """Train/test split by square regions of the world, to measure generalisation to new terrain.

    The world is cut into ``block_m`` x ``block_m`` blocks (by start position); whole blocks
    are drawn at random (seeded) into the test part until it holds about ``test_fraction`` of
    the samples. Training strips that start within ``gap_m`` of a test start are dropped,
    because a strip reaches 8.5 m from its start and would otherwise share terrain with test
    strips.

    Parameters
    ----------
    ds : StripDataset
    test_fraction : float
    block_m : float
        Block edge in metres.
    gap_m : float, optional
        Minimum start-to-start distance between a training and a test strip; default the
        strip length (8.5 m). 0 keeps every training strip.
    seed : int or None

    Returns
    -------
    train_idx, test_idx : int64 arrays (sorted)
    """
    from scipy.spatial import cKDTree

    if not 0 < test_fraction < 1:
        raise ConfigError(f"test_fraction: must lie in (0, 1), got {test_fraction!r}")
    if not block_m > 0:
        raise ConfigError(f"block_m: must be > 0, got {block_m!r}")
    gap = STRIP_SHAPE[0] * RESOLUTION if gap_m is None else float(gap_m)
    xy = ds.start_pose[:, :2]
    blocks = np.floor(xy / block_m).astype(np.int64)
    _, block_of = np.unique(blocks, axis=0, return_inverse=True)
    block_of = block_of.ravel()
    n_blocks = int(block_of.max()) + 1 if len(ds) else 0
    if n_blocks < 2:
        raise InputError(
            f"region_split: all {len(ds)} starts fall into {n_blocks} block(s) of {block_m} m; "
            "use a smaller block_m"
        )
    rng = np.random.default_rng(seed)
    sizes = np.bincount(block_of, minlength=n_blocks)
    target = test_fraction * len(ds)
    chosen, total = [], 0
    for b in rng.permutation(n_blocks):
        if total >= target or len(chosen) == n_blocks - 1:
            break
        chosen.append(b)
        total += sizes[b]
    is_test = np.isin(block_of, chosen)
    test_idx = np.flatnonzero(is_test)
    train_idx = np.flatnonzero(~is_test)
    if gap > 0 and len(train_idx):
        d, _ = cKDTree(xy[test_idx]).query(xy[train_idx], k=1)
        train_idx = train_idx[d >= gap]
    return train_idx.astype(np.int64), test_idx.astype(np.int64)


# ----------------------------------------------------------------------------------------
# Plot
# ----------------------------------------------------------------------------------------


def plot_time_histogram(
    ds: StripDataset, path: str | os.PathLike, *, bins: int = 40, title: str | None = None
) -> Path:
    """Histogram of the time cost of the successful trials (thesis Figs. 6.3 and 6.4) as PNG.

    The legend gives the class balance; the dashed line marks the time a straight drive at
    1.5 m/s would take without acceleration (4.614 m / 1.5 m/s).
    """
    from locmap.plots import new_figure, save_figure

    t = ds.time_s[ds.success]
    fig = new_figure((7.0, 4.5))
    ax = fig.add_subplot(1, 1, 1)
    if len(t):
        ax.hist(t, bins=bins, color="tab:blue", alpha=0.8, label=f"{len(t)} traversable")
    ax.axvline(DRIVE_DISTANCE_M / 1.5, color="k", ls="--", lw=1, label="4.614 m at 1.5 m/s")
    ax.set_xlabel("time cost [s]")
    ax.set_ylabel("trials")
    n_fail = int((~ds.success).sum())
    ax.set_title(
        title
        or f"{ds.world_id or 'strips'}: {100 * ds.positive_rate:.1f} % traversable "
        f"({n_fail} failures)"
    )
    ax.grid(True, alpha=0.3)
    ax.legend(loc="best", fontsize=8)
    return save_figure(fig, path)
