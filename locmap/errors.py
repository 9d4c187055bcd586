"""Errors raised by locmap.

Every error a user can cause (bad files, bad configs, unknown names, bad arrays) is a
:class:`LocmapError`. The CLI prints such an error as one line on stderr and exits with
code 2; anything else is a bug and keeps its traceback.
"""

from __future__ import annotations

import os

__all__ = [
    "ConfigError",
    "DatasetFormatError",
    "InputError",
    "LocmapError",
    "NotAvailableError",
    "OutputPathError",
    "UnknownNameError",
]


class LocmapError(Exception):
    """Base class of every error caused by user input rather than by a bug."""


def printable_path(path: str) -> str:
    """``path`` for a one-line message: control characters (a newline in a name) escaped."""
    if any(ord(ch) < 32 or ord(ch) == 127 for ch in path):
        return path.encode("unicode_escape", "backslashreplace").decode("ascii")
    return path


class DatasetFormatError(LocmapError, ValueError):
    """A data file (TUM, HDF5, npz, CSV, ...) is malformed.

    Parameters
    ----------
    message : str
        What is wrong.
    path : str or os.PathLike, optional
        The file.
    line : int, optional
        1-based line number in a text file.
    field : str, optional
        Column, HDF5 dataset or array key at fault.
    """

    def __init__(
        self,
        message: str,
        *,
        path: str | os.PathLike | None = None,
        line: int | None = None,
        field: str | None = None,
    ) -> None:
        self.message = message
        self.path = None if path is None else os.fspath(path)
        self.line = line
        self.field = field
        super().__init__(self._format())

    def _format(self) -> str:
        where = ""
        if self.path is not None:
            where = printable_path(self.path)
            if self.line is not None:
                where += f":{self.line}"
            where += ": "
        elif self.line is not None:
            where = f"line {self.line}: "
        if self.field is not None:
            where += f"{self.field}: "
        return where + self.message

    def __reduce__(self):  # keep keyword-only args picklable (multiprocessing, dask)
        return (_rebuild_dataset_error, (self.message, self.path, self.line, self.field))


def _rebuild_dataset_error(message, path, line, field):
    return DatasetFormatError(message, path=path, line=line, field=field)


class ConfigError(LocmapError, ValueError):
    """A configuration (TOML file or keyword parameters) is invalid."""


class UnknownNameError(LocmapError, KeyError):
    """A registry lookup (localizer, world, model, ...) found no such name."""

    def __str__(self) -> str:  # KeyError would quote the message
        return str(self.args[0]) if self.args else ""


class InputError(LocmapError, ValueError):
    """An array or value passed to a function has the wrong shape, type or content."""


class NotAvailableError(LocmapError, RuntimeError):
    """A feature exists in the interface but its package is not built or installed."""


class OutputPathError(LocmapError, ValueError):
    """An output path cannot be written: a folder, a special file, an input, read-only, ...

    Parameters
    ----------
    message : str
        What is wrong with it.
    path : str or os.PathLike
        The path as the user gave it.
    option : str, optional
        The option or field that named it (``--out``).
    """

    def __init__(self, message: str, *, path: str | os.PathLike, option: str | None = None):
        self.message = message
        self.path = os.fspath(path)
        self.option = option
        path = printable_path(self.path)
        where = f"{option} {path}" if option else path
        super().__init__(f"{where}: {message}")

    def __reduce__(self):
        return (_rebuild_output_error, (self.message, self.path, self.option))


def _rebuild_output_error(message, path, option):
    return OutputPathError(message, path=path, option=option)
