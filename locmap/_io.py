"""Atomic file writing shared by every writer in locmap.

A writer that fails half-way must never leave a truncated file where a good one was:
write to a temporary file in the destination's directory (same file system, so the
rename is atomic), flush it to disk, then ``os.replace`` it over the target.
"""

from __future__ import annotations

import contextlib
import os
import stat
import struct
import tempfile
import zipfile
import zlib
from collections.abc import Iterator
from pathlib import Path
from typing import IO

__all__ = [
    "NUMPY_READ_ERRORS",
    "NpzArrays",
    "atomic_open",
    "atomic_path",
    "atomic_write_text",
    "load_numpy",
    "one_line",
    "short_repr",
    "single_line",
]


def _final_mode(target: Path) -> int:
    try:
        return stat.S_IMODE(os.stat(target).st_mode)
    except FileNotFoundError:
        # mkstemp creates 0600 files; outputs should be as readable as any other file
        umask = os.umask(0)
        os.umask(umask)
        return 0o666 & ~umask


def _move_into_place(tmp: Path, target: Path, mode: int) -> None:
    """Flush ``tmp`` to disk, give it ``mode`` and rename it over ``target`` (atomic)."""
    fd = os.open(tmp, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)
    os.chmod(tmp, mode)
    os.replace(tmp, target)


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike, suffix: str | None = None) -> Iterator[Path]:
    """Yield a temporary path next to ``path``; on success it replaces ``path``.

    Parameters
    ----------
    path : str or os.PathLike
        Final destination. Its parent directory is created if missing. An existing file
        keeps its permissions.
    suffix : str, optional
        Suffix of the temporary file (some writers infer the format from it);
        defaults to the destination's suffix.

    Yields
    ------
    pathlib.Path
        Where the caller writes (and closes) the data. Removed if the block raises.
    """
    target = Path(path)
    target.parent.mkdir(parents=True, exist_ok=True)
    mode = _final_mode(target)
    fd, tmp_name = tempfile.mkstemp(
        prefix=f".{target.name}.",
        suffix=target.suffix if suffix is None else suffix,
        dir=target.parent,
    )
    os.close(fd)
    tmp = Path(tmp_name)
    try:
        yield tmp
        _move_into_place(tmp, target, mode)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            tmp.unlink()
        raise


@contextlib.contextmanager
def atomic_open(path: str | os.PathLike, mode: str = "wb", **kwargs) -> Iterator[IO]:
    """Open a temporary file for writing that replaces ``path`` when the block succeeds."""
    with atomic_path(path) as tmp, open(tmp, mode, **kwargs) as fh:
        yield fh


def atomic_write_text(path: str | os.PathLike, text: str, encoding: str = "utf-8") -> Path:
    """Write ``text`` to ``path`` atomically and return the path."""
    with atomic_open(path, "w", encoding=encoding, newline="\n") as fh:
        fh.write(text)
    return Path(path)


#: What numpy and zipfile raise for a damaged ``.npy`` / ``.npz`` (a flipped byte can give a
#: bad zip structure, an unsupported compression method, an "encrypted" member, a bad CRC, a
#: header numpy cannot parse or a shape too big to allocate).
NUMPY_READ_ERRORS = (
    ValueError,
    OSError,
    EOFError,
    KeyError,
    IndexError,
    TypeError,
    OverflowError,
    MemoryError,
    NotImplementedError,
    RuntimeError,
    zipfile.BadZipFile,
    zlib.error,
    struct.error,
)


def single_line(text: str) -> str:
    """``text`` with every run of whitespace (newlines included) one space."""
    return " ".join(str(text).split())


def short_repr(value, limit: int = 60) -> str:
    """``repr(value)`` on one line, cut to ``limit`` characters (for messages about garbage)."""
    text = single_line(repr(value))
    return text if len(text) <= limit else text[: limit - 3] + "..."


def one_line(exc: BaseException) -> str:
    """``exc`` as one line: its type and its message with every run of whitespace one space."""
    text = single_line(str(exc))
    return f"{type(exc).__name__}: {text}" if text else type(exc).__name__


class NpzArrays(dict):
    """Every member of an ``.npz`` archive, read and checked: member name -> ndarray.

    What :func:`load_numpy` returns for an archive. It reads like numpy's ``NpzFile``
    (``files``, ``data[name]``, ``with data:``), but holds no open file.
    """

    @property
    def files(self) -> list[str]:
        """The member names (without ``.npy``), in the archive's order."""
        return list(self)

    def close(self) -> None:
        """Nothing to close (kept for code written against ``NpzFile``)."""

    def __enter__(self) -> NpzArrays:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def load_numpy(path: str | os.PathLike, what: str = ".npz file", missing: str = "no such file"):
    """``np.load(path, allow_pickle=False)``, checked: a bad file is a one-line error.

    Parameters
    ----------
    path : str or os.PathLike
    what : str
        What the file should be, for the message (``"not a readable <what> (...)"``).
    missing : str
        The message for a file that does not exist.

    Returns
    -------
    numpy.ndarray or NpzArrays
        The array of an ``.npy`` file; every member of an ``.npz`` archive, already read
        (the file is closed when this returns).

    Raises
    ------
    DatasetFormatError
        The file is missing, a folder, or not a readable ``.npy`` / ``.npz``; an archive
        member is damaged, pickled or not an ``.npy`` at all (the message names it). No
        pickle is ever run; the message is one line.
    """
    import numpy as np

    from locmap.errors import DatasetFormatError

    try:
        fh = open(path, "rb")  # closed by the with below
    except FileNotFoundError:
        raise DatasetFormatError(missing, path=path) from None
    except IsADirectoryError:
        raise DatasetFormatError(f"is a folder, expected a {what}", path=path) from None
    except OSError as exc:
        raise DatasetFormatError(
            f"cannot open ({exc.strerror or one_line(exc)})", path=path
        ) from None
    with fh:
        try:
            loaded = np.load(fh, allow_pickle=False)
        except NUMPY_READ_ERRORS as exc:
            raise DatasetFormatError(
                f"not a readable {what} ({one_line(exc)})", path=path
            ) from None
        if not isinstance(loaded, np.lib.npyio.NpzFile):
            return loaded
        with loaded:
            return _read_members(loaded, path)


def _read_members(archive, path) -> NpzArrays:
    import numpy as np

    from locmap.errors import DatasetFormatError

    try:
        names = list(archive.files)
    except NUMPY_READ_ERRORS as exc:  # pragma: no cover - the listing was read by np.load
        raise DatasetFormatError(f"unreadable member list ({one_line(exc)})", path=path) from None
    arrays = NpzArrays()
    for name in names:
        try:
            value = archive[name]
        except NUMPY_READ_ERRORS as exc:
            raise DatasetFormatError(
                f"cannot read array ({one_line(exc)})", path=path, field=name
            ) from None
        if not isinstance(value, np.ndarray):  # numpy hands out a non-.npy member as bytes
            raise DatasetFormatError("not an .npy array member", path=path, field=name)
        arrays[name] = value
    return arrays
