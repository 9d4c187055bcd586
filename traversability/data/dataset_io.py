"""StripDataset files: one :class:`~traversability.data.dataset.StripDataset` in one HDF5 file.

HDF5 layout (:func:`write_strip_dataset`, format version
:data:`~traversability.data.dataset.FORMAT_VERSION`)::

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

Datasets are written without time stamps, so that the same strips give the same bytes.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np

from locmap._hdf5 import (
    H5_READ_ERRORS,
    create_dataset,
    get_member,
    has_member,
    open_h5,
    read_attr,
    read_dataset,
    read_float_attr,
    read_int_attr,
    read_json_attr,
    read_str_attr,
    write_h5,
)
from locmap._io import short_repr, single_line
from locmap.errors import DatasetFormatError, InputError
from traversability.data.dataset import (
    FAIL_TYPES,
    FORMAT_VERSION,
    RESOLUTION,
    STRIP_SHAPE,
    StripDataset,
)

__all__ = ["read_strip_dataset", "read_strip_labels", "read_strip_rows", "write_strip_dataset"]

_KIND = "locmap.StripDataset"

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
    with write_h5(path, suffix=".h5") as h5:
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
        create_dataset(h5, "strips", ds.strips, **big)
        if ds.variance is not None:
            create_dataset(h5, "variance", ds.variance, **big)
        for name in _FIELDS:  # success, time_s, ..., heading_index: the layout's order
            create_dataset(h5, name, getattr(ds, name))
    return Path(path)


def _check_header(h5, path: Path) -> None:
    """The kind, format version and fail type table of a StripDataset file."""
    kind = read_attr(h5, "kind", path)
    if not isinstance(kind, str) or kind != _KIND:
        raise DatasetFormatError(
            f"not a StripDataset (kind {short_repr(kind)}, expected {_KIND!r})",
            path=path,
            field="@kind",
        )
    version = read_int_attr(h5, "format_version", path, field="@format_version")
    if version != FORMAT_VERSION:
        raise DatasetFormatError(
            f"format version {version!r} is not supported (this locmap reads "
            f"version {FORMAT_VERSION})",
            path=path,
            field="@format_version",
        )
    names = read_json_attr(h5, "fail_types", path, None, field="@fail_types")
    if names != list(FAIL_TYPES):
        raise DatasetFormatError(
            f"fail type table {short_repr(names)} differs from {list(FAIL_TYPES)}",
            path=path,
            field="@fail_types",
        )


def read_strip_rows(path: str | os.PathLike, rows) -> np.ndarray:
    """The strips at positions ``rows`` of a StripDataset file, without reading the rest.

    For a look at a few strips of a large file (a study's strip views): the strips are stored
    gzip-compressed in chunks of 64, so this reads one chunk per strip instead of the whole
    file (about 4 s for 9000 strips).

    Returns
    -------
    (len(rows), 170, 80) float32

    Raises
    ------
    DatasetFormatError
        As :func:`read_strip_dataset` for the header and ``/strips``; a row out of range.
    """
    path = Path(path)
    rows = np.asarray(rows, np.int64).reshape(-1)
    with open_h5(path) as h5:
        _check_header(h5, path)
        d = get_member(h5, "strips", path)
        if len(d.shape) != 3 or tuple(d.shape[1:]) != STRIP_SHAPE or d.dtype.kind != "f":
            raise DatasetFormatError(
                f"expected float (N, 170, 80), got {d.dtype} {d.shape}", path=path, field="/strips"
            )
        bad = rows[(rows < 0) | (rows >= d.shape[0])]
        if bad.size:
            raise DatasetFormatError(
                f"row {int(bad[0])} out of range for {d.shape[0]} strips",
                path=path,
                field="/strips",
            )
        out = np.empty((len(rows), *STRIP_SHAPE), np.float32)
        for k, r in enumerate(rows.tolist()):
            try:
                out[k] = d[r]
            except H5_READ_ERRORS as exc:
                raise DatasetFormatError(
                    f"row {r} unreadable ({single_line(exc)})", path=path, field="/strips"
                ) from None
    return out


def read_strip_labels(path: str | os.PathLike) -> np.ndarray:
    """The ``success`` labels ``(N,)`` of a StripDataset file, without reading its strips.

    For what needs only the classes (a study's cross-validation plan): on lunar-v2's truth
    strips this reads about 8 kB instead of 440 MB.

    Raises
    ------
    DatasetFormatError
        As :func:`read_strip_dataset` for the header and ``/success`` (and a count that
        differs from ``/strips``'s).
    """
    path = Path(path)
    with open_h5(path) as h5:
        _check_header(h5, path)
        n = get_member(h5, "strips", path).shape[0]
        labels = read_dataset(h5, "success", path)
    kinds, _ = _FIELDS["success"]
    if labels.shape != (n,) or labels.dtype.kind not in kinds:
        raise DatasetFormatError(
            f"expected shape {(n,)} of kind {kinds!r}, got {labels.dtype} {labels.shape}",
            path=path,
            field="/success",
        )
    return labels


def read_strip_dataset(path: str | os.PathLike) -> StripDataset:
    """Read a StripDataset written by :func:`write_strip_dataset`.

    Raises
    ------
    DatasetFormatError
        A missing, truncated or non-HDF5 file, another kind of file, a wrong format version,
        a missing or damaged dataset or attribute, a wrong shape or dtype, infinite or
        negative variances, or inconsistent labels; the message names the file and the
        field, on one line.
    """
    path = Path(path)
    with open_h5(path) as h5:
        _check_header(h5, path)
        strips = read_dataset(h5, "strips", path)
        if strips.ndim != 3 or strips.shape[1:] != STRIP_SHAPE or strips.dtype.kind != "f":
            raise DatasetFormatError(
                f"expected float (N, 170, 80), got {strips.dtype} {strips.shape}",
                path=path,
                field="/strips",
            )
        n = len(strips)
        variance = None
        if has_member(h5, "variance", path):
            variance = read_dataset(h5, "variance", path)
            if variance.shape != strips.shape or variance.dtype.kind != "f":
                raise DatasetFormatError(
                    f"expected float {strips.shape}, got {variance.dtype} {variance.shape}",
                    path=path,
                    field="/variance",
                )
            if np.isinf(variance).any():
                raise DatasetFormatError(
                    "contains +-inf (use NaN for unknown cells)", path=path, field="/variance"
                )
        kw = {}
        for name, (kinds, trailing) in _FIELDS.items():
            a = read_dataset(h5, name, path)
            if a.shape != (n, *trailing) or a.dtype.kind not in kinds:
                raise DatasetFormatError(
                    f"expected shape {(n, *trailing)} of kind {kinds!r}, got {a.dtype} {a.shape}",
                    path=path,
                    field=f"/{name}",
                )
            if a.dtype.kind == "u" and a.size and a.max() > np.iinfo(np.int64).max:
                raise DatasetFormatError(
                    "values do not fit into int64", path=path, field=f"/{name}"
                )
            kw[name] = a
        extra = read_json_attr(h5, "extra", path, {}, field="@extra")
        meta = {
            name: read_str_attr(h5, name, path, "", field=f"@{name}")
            for name in ("world_id", "map_id", "localizer")
        }
        resolution = read_float_attr(h5, "resolution", path, RESOLUTION, field="@resolution")
    try:
        with np.errstate(all="ignore"):  # float64 -> float32 may overflow: the checks say so
            return StripDataset(
                strips=strips,
                variance=variance,
                resolution=resolution,
                extra=extra if isinstance(extra, dict) else {},
                **meta,
                **kw,
            )
    except InputError as exc:
        fld = str(exc).split(":", 1)[0].split("[", 1)[0]
        raise DatasetFormatError(single_line(exc), path=path, field=f"/{fld}") from None
