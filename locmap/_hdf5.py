"""HDF5 file I/O shared by every locmap file format (SensorLog, TrialSet, StripDataset).

One place for the three things each reader and writer needs, so that they cannot drift:

* :func:`open_h5` opens a file for reading and turns every failure (missing, not HDF5,
  truncated) into :class:`~locmap.errors.DatasetFormatError` naming the file;
* :func:`read_dataset` / :func:`read_attr` (and the typed ``read_*_attr``) read one member
  and name the field on failure (h5py raises ``OSError``, ``KeyError``, ``ValueError``,
  ``RuntimeError`` ... for damaged members, depending on where the damage is); a dataset of
  strings, objects or compound values where numbers belong, or an attribute of the wrong
  type, is refused there too. Every message is one line (HDF5's own messages hold
  newlines; they are collapsed);
* :func:`create_dataset` and :func:`write_h5` write without timestamps
  (``track_times=False``), so that the same inputs give the same bytes.

h5py is imported by the functions, not at module import, so that the core stays cheap.
"""

from __future__ import annotations

import contextlib
import json
import os
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np

from locmap._io import atomic_path, short_repr, single_line
from locmap.errors import DatasetFormatError

__all__ = [
    "H5_READ_ERRORS",
    "NUMERIC",
    "create_dataset",
    "get_member",
    "has_member",
    "open_h5",
    "read_attr",
    "read_bool_attr",
    "read_dataset",
    "read_float_attr",
    "read_int_attr",
    "read_json_attr",
    "read_str_attr",
    "write_h5",
]

#: What h5py raises for a damaged file or member (HDF5's own errors arrive as one of these,
#: depending on where the damage is).
H5_READ_ERRORS = (OSError, KeyError, ValueError, RuntimeError, TypeError, IndexError)

#: Dtype kinds of the numeric datasets every locmap file holds: bool, integers, floats.
NUMERIC = "biuf"


def _dataset_field(key: str) -> str:
    return f"/{key.lstrip('/')}"


def _attr_field(obj, key: str) -> str:
    name = getattr(obj, "name", "/") or "/"
    return f"{name.rstrip('/')}/@{key}"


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
        raise DatasetFormatError(
            f"not a readable HDF5 file (truncated or corrupt?): {single_line(exc)}", path=path
        ) from None
    with h5:
        yield h5


def has_member(h5, key: str, path: str | os.PathLike) -> bool:
    """Whether group or dataset ``key`` exists; a damaged link names the field."""
    try:
        return key in h5
    except H5_READ_ERRORS as exc:
        raise DatasetFormatError(
            f"unreadable ({single_line(exc)})", path=path, field=_dataset_field(key)
        ) from None


def get_member(h5, key: str, path: str | os.PathLike, *, group: bool = False) -> Any:
    """Group (``group=True``) or dataset ``key``; missing, damaged or the other kind names it."""
    import h5py

    field = _dataset_field(key)
    if not has_member(h5, key, path):
        raise DatasetFormatError(
            "missing group" if group else "missing dataset", path=path, field=field
        )
    try:
        obj = h5[key]
    except H5_READ_ERRORS as exc:
        raise DatasetFormatError(
            f"unreadable ({single_line(exc)})", path=path, field=field
        ) from None
    want, other = (h5py.Group, "a dataset") if group else (h5py.Dataset, "a group")
    if not isinstance(obj, want):
        kind = "group" if group else "dataset"
        raise DatasetFormatError(f"expected a {kind}, found {other}", path=path, field=field)
    return obj


def read_dataset(h5, key: str, path: str | os.PathLike, kinds: str | None = NUMERIC) -> Any:
    """The whole dataset ``key`` of an open file as an ndarray; a bad one names the field.

    Parameters
    ----------
    h5 : h5py.File or h5py.Group
    key : str
    path : str or os.PathLike
        The file, for the message.
    kinds : str or None
        Accepted dtype kinds (default bool, integers, floats: strings, objects, compound
        and complex values are refused); None accepts any.
    """
    obj = get_member(h5, key, path)
    field = _dataset_field(key)
    try:
        value = obj[()]
    except (*H5_READ_ERRORS, MemoryError) as exc:  # a damaged or absurdly large member
        raise DatasetFormatError(
            f"unreadable ({single_line(exc)})", path=path, field=field
        ) from None
    if not isinstance(value, (np.ndarray, np.generic)):  # h5py.Empty, bytes, str
        raise DatasetFormatError(
            f"expected an array, got {type(value).__name__}", path=path, field=field
        )
    value = np.asarray(value)
    if kinds is not None and value.dtype.kind not in kinds:
        raise DatasetFormatError(
            f"expected numbers, got dtype {value.dtype}", path=path, field=field
        )
    return value


def read_attr(obj, key: str, path: str | os.PathLike, default: Any = None) -> Any:
    """Attribute ``key`` of an open group or file, ``default`` when absent."""
    try:
        return obj.attrs.get(key, default)
    except H5_READ_ERRORS as exc:
        raise DatasetFormatError(
            f"unreadable attribute ({single_line(exc)})", path=path, field=_attr_field(obj, key)
        ) from None


def _scalar_attr(obj, key: str, path: str | os.PathLike) -> Any:
    """Attribute ``key`` with a 0-d array unwrapped to its scalar; None when absent."""
    value = read_attr(obj, key, path, None)
    if isinstance(value, np.ndarray) and value.shape == ():
        value = value[()]
    return value


def _typed_attr(obj, key, path, default, field, convert, expected: str) -> Any:
    """``convert(value)`` of attribute ``key``, or a one-line error saying what was expected.

    ``convert`` returns the value or None when it is not of the type.
    """
    value = _scalar_attr(obj, key, path)
    if value is None:
        return default
    out = convert(value)
    if out is None:
        raise DatasetFormatError(
            f"expected {expected}, got {short_repr(value)}",
            path=path,
            field=field or _attr_field(obj, key),
        )
    return out


def _is_bool(v) -> bool:
    return isinstance(v, (bool, np.bool_))


def read_int_attr(
    obj, key: str, path: str | os.PathLike, default: Any = None, *, field: str | None = None
) -> Any:
    """Integer attribute ``key`` (``default`` when absent); anything else names the field."""

    def convert(v):
        return int(v) if isinstance(v, (int, np.integer)) and not _is_bool(v) else None

    return _typed_attr(obj, key, path, default, field, convert, "an integer")


def read_bool_attr(
    obj, key: str, path: str | os.PathLike, default: Any = None, *, field: str | None = None
) -> Any:
    """Boolean attribute ``key`` (``default`` when absent; 0 and 1 are accepted)."""

    def convert(v):
        ok = _is_bool(v) or (isinstance(v, (int, np.integer)) and v in (0, 1))
        return bool(v) if ok else None

    return _typed_attr(obj, key, path, default, field, convert, "true or false")


def read_float_attr(
    obj, key: str, path: str | os.PathLike, default: Any = None, *, field: str | None = None
) -> Any:
    """Real-number attribute ``key`` (``default`` when absent)."""

    def convert(v):
        real = isinstance(v, (int, float, np.integer, np.floating)) and not _is_bool(v)
        return float(v) if real else None

    return _typed_attr(obj, key, path, default, field, convert, "a number")


def read_str_attr(
    obj, key: str, path: str | os.PathLike, default: Any = None, *, field: str | None = None
) -> Any:
    """Text attribute ``key`` (``default`` when absent); bytes must be UTF-8."""
    value = _scalar_attr(obj, key, path)
    if value is None:
        return default
    if isinstance(value, (bytes, np.bytes_)):
        try:
            value = bytes(value).decode("utf-8")
        except UnicodeDecodeError:
            value = None
    try:  # h5py hands out undecodable bytes as lone surrogates, which cannot be printed
        if isinstance(value, str):
            value.encode("utf-8")
    except UnicodeEncodeError:
        value = None
    if not isinstance(value, str):
        raise DatasetFormatError(
            "expected UTF-8 text", path=path, field=field or _attr_field(obj, key)
        )
    return str(value)


def read_json_attr(
    obj, key: str, path: str | os.PathLike, default: Any = None, *, field: str | None = None
) -> Any:
    """JSON text attribute ``key``, parsed (``default`` when absent)."""
    text = read_str_attr(obj, key, path, None, field=field)
    if text is None:
        return default
    try:
        value = json.loads(text)
        # "\udcff" escapes decode to lone surrogates, which cannot be printed or written
        json.dumps(value, ensure_ascii=False).encode("utf-8")
    except (ValueError, RecursionError):  # UnicodeEncodeError is a ValueError
        raise DatasetFormatError(
            "not valid JSON", path=path, field=field or _attr_field(obj, key)
        ) from None
    return value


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
