"""Strip datasets: the strips that traversability models consume, their labels and splits.

A *strip* is an 8.5 m x 4.0 m height map at 5 cm (170 x 80 cells) aligned with the driving
direction of one trial. Row 0 is its back edge: the rover starts with its back edge 1.0 m
(20 rows) ahead of row 0, drives from the bottom (row 0) towards the top (row 169) for
4.614 m, and the strip ends 0.6 m ahead of its front edge at the destination
(1.0 + 2.286 + 4.614 + 0.6 = 8.5 m). Columns run from left to right across the 4 m width.
Heights are in metres in the world frame; NaN marks a cell the source map does not know.

HDF5 layout (:func:`write_strip_dataset`, format version :data:`FORMAT_VERSION`)::

    /            attrs: format_version, kind = "locmap.StripDataset", world_id, map_id,
                        localizer, resolution, fail_types (JSON list: code -> name)
    /strips         (N, 170, 80) float32  metres, NaN = unknown
    /variance       (N, 170, 80) float32  m^2                                  [optional]
    /success        (N,) bool
    /time_s         (N,) float32          NaN for failures
    /fail_type      (N,) int8             index into FAIL_TYPES
    /start_pose     (N, 3) float64        x, y, yaw of the start in the world
    /trial_id       (N,) int64
    /cell           (N, 2) int64          sample cell (row, column) of the trial plan
    /heading_index  (N,) int64            k of the start heading k * 2 pi / n_headings

The torch view (:class:`StripTorchDataset`) feeds models heights *relative to the start
cell* (see :func:`normalize_strips`).
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field, fields
from pathlib import Path

import h5py
import numpy as np

from locmap._io import atomic_path
from locmap.errors import ConfigError, DatasetFormatError, InputError
from traversability.strips import (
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
    "START_WINDOW",
    "STRIP_SHAPE",
    "TRACK_WIDTH_M",
    "StripDataset",
    "StripTorchDataset",
    "normalize_strips",
    "normalize_variance",
    "plot_time_histogram",
    "read_strip_dataset",
    "region_split",
    "start_heights",
    "stratified_split",
    "write_strip_dataset",
]

#: Version of the HDF5 layout written by :func:`write_strip_dataset`; readers refuse others.
FORMAT_VERSION = 1
_KIND = "locmap.StripDataset"

# The strip geometry (thesis section 5.4) has one definition, in traversability.strips:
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

#: Cells whose mean height is the reference "start cell" height: a 0.5 m x 0.5 m window
#: (rows 38-47, columns 35-44) centred under the rover's centre at the start, which lies
#: 1.0 + 2.286 / 2 = 2.143 m from the back edge and 2.0 m from the left edge. A window rather
#: than one cell so that a single unknown or noisy cell does not move the whole strip.
START_WINDOW = (slice(38, 48), slice(35, 45))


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
        """Write to HDF5 atomically (see :func:`write_strip_dataset`)."""
        return write_strip_dataset(path, self)

    @classmethod
    def load(cls, path: str | os.PathLike) -> StripDataset:
        """Read an HDF5 file written by :meth:`save`."""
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
# HDF5
# ----------------------------------------------------------------------------------------

_FIELDS = {
    # name: (dtype kind(s) accepted, trailing shape)
    "success": ("b", ()),
    "time_s": ("f", ()),
    "fail_type": ("iu", ()),
    "start_pose": ("f", (3,)),
    "trial_id": ("iu", ()),
    "cell": ("iu", (2,)),
    "heading_index": ("iu", ()),
}


def write_strip_dataset(path: str | os.PathLike, ds: StripDataset) -> Path:
    """Write ``ds`` to an HDF5 file atomically (a crash never leaves a half-written file).

    Parameters
    ----------
    path : str or os.PathLike
    ds : StripDataset

    Returns
    -------
    pathlib.Path
    """
    n = len(ds)
    chunk = (max(1, min(n, 64)), *STRIP_SHAPE)
    with atomic_path(path, suffix=".h5") as tmp, h5py.File(tmp, "w") as h5:
        h5.attrs["format_version"] = FORMAT_VERSION
        h5.attrs["kind"] = _KIND
        h5.attrs["world_id"] = ds.world_id
        h5.attrs["map_id"] = ds.map_id
        h5.attrs["localizer"] = ds.localizer
        h5.attrs["resolution"] = float(ds.resolution)
        h5.attrs["fail_types"] = json.dumps(list(FAIL_TYPES))
        h5.attrs["extra"] = json.dumps(ds.extra, default=str)
        big = {"chunks": chunk, "compression": "gzip", "compression_opts": 1, "shuffle": True}
        if n == 0:
            big = {}
        h5.create_dataset("strips", data=ds.strips, **big)
        if ds.variance is not None:
            h5.create_dataset("variance", data=ds.variance, **big)
        h5.create_dataset("success", data=ds.success)
        h5.create_dataset("time_s", data=ds.time_s)
        h5.create_dataset("fail_type", data=ds.fail_type)
        h5.create_dataset("start_pose", data=ds.start_pose)
        h5.create_dataset("trial_id", data=ds.trial_id)
        h5.create_dataset("cell", data=ds.cell)
        h5.create_dataset("heading_index", data=ds.heading_index)
    return Path(path)


def _read(h5: h5py.File, key: str, path: Path) -> np.ndarray:
    if key not in h5:
        raise DatasetFormatError("missing dataset", path=path, field=f"/{key}")
    obj = h5[key]
    if not isinstance(obj, h5py.Dataset):
        raise DatasetFormatError("expected a dataset, found a group", path=path, field=f"/{key}")
    try:
        return obj[()]
    except (OSError, ValueError, KeyError) as exc:
        raise DatasetFormatError(f"unreadable ({exc})", path=path, field=f"/{key}") from None


def read_strip_dataset(path: str | os.PathLike) -> StripDataset:
    """Read a StripDataset written by :func:`write_strip_dataset`.

    Raises
    ------
    DatasetFormatError
        A missing, truncated or non-HDF5 file, another kind of file, a wrong format version,
        a missing dataset, a wrong shape or dtype, or inconsistent labels; the message names
        the file and the field.
    """
    path = Path(path)
    if not path.exists():
        raise DatasetFormatError("no such file", path=path)
    try:
        h5 = h5py.File(path, "r")
    except OSError as exc:
        raise DatasetFormatError(
            f"not a readable HDF5 file (truncated or corrupt?): {exc}", path=path
        ) from None
    with h5:
        kind = h5.attrs.get("kind")
        if kind != _KIND:
            raise DatasetFormatError(
                f"not a StripDataset (kind {kind!r}, expected {_KIND!r})", path=path, field="@kind"
            )
        version = h5.attrs.get("format_version")
        if version is None or int(version) != FORMAT_VERSION:
            raise DatasetFormatError(
                f"format version {version!r} is not supported (this locmap reads "
                f"version {FORMAT_VERSION})",
                path=path,
                field="@format_version",
            )
        try:
            names = json.loads(h5.attrs.get("fail_types", "null"))
        except (TypeError, ValueError):
            names = None
        if names != list(FAIL_TYPES):
            raise DatasetFormatError(
                f"fail type table {names!r} differs from {list(FAIL_TYPES)}",
                path=path,
                field="@fail_types",
            )
        strips = _read(h5, "strips", path)
        if strips.ndim != 3 or strips.shape[1:] != STRIP_SHAPE or strips.dtype.kind != "f":
            raise DatasetFormatError(
                f"expected float (N, 170, 80), got {strips.dtype} {strips.shape}",
                path=path,
                field="/strips",
            )
        n = len(strips)
        variance = None
        if "variance" in h5:
            variance = _read(h5, "variance", path)
            if variance.shape != strips.shape or variance.dtype.kind != "f":
                raise DatasetFormatError(
                    f"expected float {strips.shape}, got {variance.dtype} {variance.shape}",
                    path=path,
                    field="/variance",
                )
        kw = {}
        for name, (kinds, trailing) in _FIELDS.items():
            a = _read(h5, name, path)
            if a.shape != (n, *trailing) or a.dtype.kind not in kinds:
                raise DatasetFormatError(
                    f"expected shape {(n, *trailing)} of kind {kinds!r}, got {a.dtype} {a.shape}",
                    path=path,
                    field=f"/{name}",
                )
            kw[name] = a
        try:
            extra = json.loads(h5.attrs.get("extra", "{}"))
        except (TypeError, ValueError):
            raise DatasetFormatError("not valid JSON", path=path, field="@extra") from None
        try:
            return StripDataset(
                strips=strips,
                variance=variance,
                world_id=str(h5.attrs.get("world_id", "")),
                map_id=str(h5.attrs.get("map_id", "")),
                localizer=str(h5.attrs.get("localizer", "")),
                resolution=float(h5.attrs.get("resolution", RESOLUTION)),
                extra=extra if isinstance(extra, dict) else {},
                **kw,
            )
        except InputError as exc:
            fld = str(exc).split(":", 1)[0].split("[", 1)[0]
            raise DatasetFormatError(str(exc), path=path, field=f"/{fld}") from None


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
    stratify = y if counts.min() >= 2 else None  # one-class or single-sample sets cannot stratify
    if len(y) < 2:
        raise InputError(f"need at least 2 samples to split, got {len(y)}")
    tr, te = train_test_split(idx, test_size=test_fraction, random_state=seed, stratify=stratify)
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
# Normalisation and the torch view
# ----------------------------------------------------------------------------------------


def start_heights(strips: np.ndarray) -> np.ndarray:
    """Reference height of each strip: the mean known height in :data:`START_WINDOW`.

    Falls back to the median of all known cells when the window is unknown, and to 0 when
    the whole strip is unknown.

    Parameters
    ----------
    strips : (N, 170, 80) float

    Returns
    -------
    (N,) float32
    """
    strips = np.asarray(strips, np.float32)
    win = strips[:, START_WINDOW[0], START_WINDOW[1]].reshape(len(strips), -1)
    known = np.isfinite(win)
    cnt = known.sum(1)
    ref = np.where(known, win, 0).sum(1) / np.maximum(cnt, 1)
    missing = cnt == 0
    if missing.any():
        flat = strips[missing].reshape(int(missing.sum()), -1)
        with np.errstate(all="ignore"):
            med = np.array([np.nanmedian(r) if np.isfinite(r).any() else 0.0 for r in flat])
        ref[missing] = med
    return ref.astype(np.float32)


def normalize_strips(strips: np.ndarray, *, fill: float = 0.0) -> np.ndarray:
    """The model input: heights relative to the start cell, NaN replaced.

    Heights become ``z - z_start`` (:func:`start_heights`), so that a model sees the terrain's
    shape and not its altitude in the world. Unknown cells (NaN) become ``fill`` (default 0:
    "level with the start"); a model that must tell unknown from flat gets the map's variance
    as a second channel, where unknown cells are flagged (:func:`normalize_variance`).

    Parameters
    ----------
    strips : (N, 170, 80) float
    fill : float

    Returns
    -------
    (N, 170, 80) float32
    """
    strips = np.asarray(strips, np.float32)
    out = strips - start_heights(strips)[:, None, None]
    np.nan_to_num(out, copy=False, nan=fill)
    return out


def normalize_variance(variance: np.ndarray, *, unknown: float = 1.0) -> np.ndarray:
    """The variance channel: the height standard deviation in metres, unknown cells = ``unknown``.

    A standard deviation has the unit of the height channel, which keeps both channels on one
    scale. ``unknown`` (1 m by default) marks cells the map knows nothing about as very
    uncertain.

    Parameters
    ----------
    variance : (N, 170, 80) float, m^2

    Returns
    -------
    (N, 170, 80) float32
    """
    std = np.sqrt(np.maximum(np.asarray(variance, np.float32), 0))
    np.nan_to_num(std, copy=False, nan=unknown)
    return std


class StripTorchDataset:
    """A map-style torch dataset view of a StripDataset, normalised for the models.

    It has ``__len__`` and ``__getitem__``, which is all :class:`torch.utils.data.DataLoader`
    needs; it does not subclass :class:`torch.utils.data.Dataset` so that importing this
    module does not import torch.

    Items are ``(x, y)``: ``x`` (C, 170, 80) float32 with channel 0 the heights relative to the
    start cell (:func:`normalize_strips`) and, with ``use_variance``, channel 1 the height
    standard deviation (:func:`normalize_variance`); ``y`` is the class (int64, 1 = traversable)
    for ``task="classification"`` and the time in seconds (float32) for
    ``task="regression"``, whose view keeps only successful trials (failures have no time).

    The whole selection is normalised once into tensors ``x`` (N, C, 170, 80) and ``y`` (N,),
    which training slices directly.

    Parameters
    ----------
    ds : StripDataset
    indices : (M,) int, optional
        Rows of ``ds`` to use (default all).
    task : {"classification", "regression"}
    use_variance : bool
    """

    def __init__(
        self,
        ds: StripDataset,
        indices=None,
        *,
        task: str = "classification",
        use_variance: bool = False,
    ) -> None:
        import torch

        task = _check_task(task)
        idx = np.arange(len(ds)) if indices is None else np.asarray(indices, np.int64)
        if task == "regression":
            idx = idx[ds.success[idx]]
        if use_variance and ds.variance is None:
            raise InputError("use_variance: the dataset has no variance layer")
        chans = [normalize_strips(ds.strips[idx])]
        if use_variance:
            chans.append(normalize_variance(ds.variance[idx]))
        self.indices = idx
        self.task = task
        self.x = torch.from_numpy(np.stack(chans, axis=1))
        if task == "classification":
            self.y = torch.from_numpy(ds.success[idx].astype(np.int64))
        else:
            self.y = torch.from_numpy(ds.time_s[idx].astype(np.float32))

    def __len__(self) -> int:
        return len(self.indices)

    def __getitem__(self, i):
        return self.x[i], self.y[i]


def _check_task(task: str) -> str:
    aliases = {"classification": "classification", "classify": "classification"}
    aliases.update({"regression": "regression", "regress": "regression"})
    if task not in aliases:
        raise ConfigError(f"task: expected 'classification' or 'regression', got {task!r}")
    return aliases[task]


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
