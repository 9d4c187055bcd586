"""Atomic file writing shared by every writer in locmap.

A writer that fails half-way must never leave a truncated file where a good one was:
write to a temporary file in the destination's directory (same file system, so the
rename is atomic), flush it to disk, then ``os.replace`` it over the target.
"""

from __future__ import annotations

import contextlib
import os
import stat
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import IO

__all__ = ["atomic_open", "atomic_path", "atomic_write_text", "load_numpy"]


def _final_mode(target: Path) -> int:
    try:
        return stat.S_IMODE(os.stat(target).st_mode)
    except FileNotFoundError:
        # mkstemp creates 0600 files; outputs should be as readable as any other file
        umask = os.umask(0)
        os.umask(umask)
        return 0o666 & ~umask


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
        fd = os.open(tmp, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)
        os.chmod(tmp, mode)
        os.replace(tmp, target)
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


def load_numpy(path: str | os.PathLike, what: str = ".npz file", missing: str = "no such file"):
    """``np.load(path, allow_pickle=False)``: a missing or unreadable file is one line.

    Parameters
    ----------
    path : str or os.PathLike
    what : str
        What the file should be, for the message (``"not a readable <what> (...)"``).
    missing : str
        The message for a file that does not exist.

    Raises
    ------
    DatasetFormatError
        The file is missing or is not a readable ``.npy`` / ``.npz`` (no pickle is ever run).
    """
    import numpy as np

    from locmap.errors import DatasetFormatError

    try:
        return np.load(path, allow_pickle=False)
    except FileNotFoundError:
        raise DatasetFormatError(missing, path=path) from None
    except (OSError, ValueError) as exc:
        raise DatasetFormatError(f"not a readable {what} ({exc})", path=path) from None
