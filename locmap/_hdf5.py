"""HDF5 file I/O shared by every locmap file format (SensorLog, TrialSet, StripDataset).

One place for the three things each reader and writer needs, so that they cannot drift:

* :func:`open_h5` opens a file for reading and turns every failure (missing, not HDF5,
  truncated) into :class:`~locmap.errors.DatasetFormatError` naming the file;
* :func:`read_dataset` / :func:`read_attr` read one member and name the field on failure
  (h5py raises ``OSError``, ``KeyError``, ``ValueError`` or ``RuntimeError`` for damaged
  members, depending on where the damage is);
* :func:`create_dataset` and :func:`write_h5` write without timestamps
  (``track_times=False``), so that the same inputs give the same bytes.

h5py is imported by the functions, not at module import, so that the core stays cheap.
"""

from __future__ import annotations

import contextlib
import os
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from locmap._io import atomic_path
from locmap.errors import DatasetFormatError

__all__ = ["H5_READ_ERRORS", "create_dataset", "open_h5", "read_attr", "read_dataset", "write_h5"]

#: What h5py raises for a damaged file or member.
H5_READ_ERRORS = (OSError, KeyError, ValueError, RuntimeError, TypeError)


@contextlib.contextmanager
def open_h5(path: str | os.PathLike) -> Iterator[Any]:
    """Open ``path`` read-only; a missing or unreadable file is a one-line DatasetFormatError."""
    import h5py

    path = Path(path)
    if not path.exists():
        raise DatasetFormatError("no such file", path=path)
    if path.is_dir():
        raise DatasetFormatError("is a folder, expected an HDF5 file", path=path)
    try:
        h5 = h5py.File(path, "r")
    except H5_READ_ERRORS as exc:
        reason = " ".join(str(exc).split())
        raise DatasetFormatError(
            f"not a readable HDF5 file (truncated or corrupt?): {reason}", path=path
        ) from None
    with h5:
        yield h5


def read_dataset(h5, key: str, path: str | os.PathLike) -> Any:
    """The whole dataset ``key`` of an open file (a missing or damaged one names the field)."""
    import h5py

    try:
        present = key in h5
    except H5_READ_ERRORS:
        present = False
    if not present:
        raise DatasetFormatError("missing dataset", path=path, field=f"/{key.lstrip('/')}")
    obj = h5[key]
    if not isinstance(obj, h5py.Dataset):
        raise DatasetFormatError(
            "expected a dataset, found a group", path=path, field=f"/{key.lstrip('/')}"
        )
    try:
        return obj[()]
    except H5_READ_ERRORS as exc:
        reason = " ".join(str(exc).split())
        raise DatasetFormatError(
            f"unreadable ({reason})", path=path, field=f"/{key.lstrip('/')}"
        ) from None


def read_attr(obj, key: str, path: str | os.PathLike, default: Any = None) -> Any:
    """Attribute ``key`` of an open group or file, ``default`` when absent."""
    try:
        return obj.attrs.get(key, default)
    except H5_READ_ERRORS as exc:
        reason = " ".join(str(exc).split())
        name = getattr(obj, "name", "/") or "/"
        raise DatasetFormatError(
            f"unreadable attribute ({reason})", path=path, field=f"{name.rstrip('/')}/@{key}"
        ) from None


def create_dataset(group, name: str, data, **kwargs) -> Any:
    """``group.create_dataset`` without timestamps (byte-reproducible files)."""
    kwargs.setdefault("track_times", False)
    return group.create_dataset(name, data=data, **kwargs)


@contextlib.contextmanager
def write_h5(path: str | os.PathLike, suffix: str = ".h5") -> Iterator[Any]:
    """An HDF5 file opened for writing at a temporary path that replaces ``path`` on success.

    Groups created through the yielded file carry no timestamps either
    (``track_order`` stays off; ``create_dataset`` above sets ``track_times=False``).
    """
    import h5py

    with atomic_path(path, suffix=suffix) as tmp, h5py.File(tmp, "w", track_order=False) as h5:
        yield h5
