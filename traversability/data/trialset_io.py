"""TrialSet files: one :class:`~traversability.data.trialset.TrialSet` in one HDF5 file.

HDF5 layout (format version :data:`~traversability.data.trialset.FORMAT_VERSION`)
-------------------------------------------------------------------------------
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
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

import numpy as np

from locmap._hdf5 import (
    create_dataset,
    open_h5,
    read_attr,
    read_bool_attr,
    read_dataset,
    read_int_attr,
    read_json_attr,
    read_str_attr,
    write_h5,
)
from locmap._io import short_repr, single_line
from locmap.errors import DatasetFormatError, InputError
from traversability.data.trialset import (
    _COLUMNS,
    FAIL_TYPES,
    FORMAT_VERSION,
    ODOMETRY_COLUMNS,
    TrialSet,
)

__all__ = ["read_trialset", "write_trialset"]

_KIND = "locmap.TrialSet"
_COMPRESS = {"compression": "gzip", "compression_opts": 4, "shuffle": True}


def _put(h5, name: str, data: np.ndarray) -> None:
    # create_dataset writes no time stamps: the same data must give the same bytes (resumed
    # == uninterrupted).
    if data.size == 0:
        create_dataset(h5, name, data)
    else:
        create_dataset(h5, name, data, chunks=True, **_COMPRESS)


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
    with write_h5(path, suffix=".h5") as h5:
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


_MISSING = object()


def _json_attr(h5, key: str, path: str) -> Any:
    value = read_json_attr(h5, key, path, _MISSING, field=f"/@{key}")
    if value is _MISSING:
        raise DatasetFormatError("missing attribute", path=path, field=f"/@{key}")
    return value


def _read_column(h5, name: str, dtype: np.dtype, tail: tuple, path: str) -> np.ndarray:
    a = read_dataset(h5, name, path)
    if a.dtype.kind != dtype.kind or a.ndim != 1 + len(tail) or a.shape[1:] != tail:
        raise DatasetFormatError(
            f"expected {dtype} with shape {('N', *tail)}, got {a.dtype} {a.shape}",
            path=path,
            field=f"/{name}",
        )
    if dtype.kind == "i" and a.size:
        info = np.iinfo(dtype)  # a wider integer would wrap around when converted
        if a.min() < info.min or a.max() > info.max:
            raise DatasetFormatError(f"values do not fit into {dtype}", path=path, field=f"/{name}")
    return a


def read_trialset(path: str | os.PathLike) -> TrialSet:
    """Read a TrialSet written by :func:`write_trialset`.

    Parameters
    ----------
    path : str or os.PathLike
        The file, or a collection folder (:func:`~traversability.data.shards.collect_trials`)
        holding ``trials.h5``.

    Returns
    -------
    TrialSet

    Raises
    ------
    DatasetFormatError
        A missing, truncated or non-HDF5 file, another kind of file, an unsupported format
        version, a missing, damaged or malformed dataset or attribute, or inconsistent
        columns; the message names the file and the field, on one line.
    """
    path = os.fspath(path)
    if os.path.isdir(path):
        inner = os.path.join(path, "trials.h5")
        if not os.path.isfile(inner):
            raise DatasetFormatError(
                "a folder without trials.h5 (an unfinished collection? resume it)", path=path
            )
        path = inner
    with open_h5(path) as h5:
        kind = read_attr(h5, "kind", path)
        if not isinstance(kind, str) or kind != _KIND:
            raise DatasetFormatError(
                f"not a TrialSet file (kind {short_repr(kind)}, expected {_KIND!r})",
                path=path,
                field="/@kind",
            )
        version = read_int_attr(h5, "format_version", path, field="/@format_version")
        if version != FORMAT_VERSION:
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
            a = _read_column(h5, name, dtype, tail, path)
            if n is None:
                n = a.shape[0]
            elif a.shape[0] != n:
                raise DatasetFormatError(
                    f"has {a.shape[0]} rows, /trial_id has {n}", path=path, field=f"/{name}"
                )
            data[name] = a
        for name, kind in (("odom_offsets", "i"), ("odometry", "f")):
            a = read_dataset(h5, name, path)
            if a.dtype.kind != kind:
                raise DatasetFormatError(f"wrong dtype {a.dtype}", path=path, field=f"/{name}")
            data[name] = a
        world_id = read_str_attr(h5, "world_id", path, "", field="/@world_id")
        has_seed = read_bool_attr(h5, "has_world_seed", path, False, field="/@has_world_seed")
        seed = None
        if has_seed:
            seed = read_int_attr(h5, "world_seed", path, -1, field="/@world_seed")
    try:
        with np.errstate(all="ignore"):  # float16 -> float64 and the like: no warnings
            return TrialSet(**data, world_id=world_id, world_seed=seed, config=config)
    except InputError as exc:
        field_name = str(exc).split(":", 1)[0].split("[", 1)[0]
        raise DatasetFormatError(single_line(exc), path=path, field=f"/{field_name}") from None
