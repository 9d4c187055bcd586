"""The output discipline of every command: check the paths first, write all or nothing.

A command that fails must leave every existing output byte-identical. Two tools:

- :func:`check_output_file` / :func:`check_output_dir` run before any work starts and
  refuse, in one line naming the path, an output that cannot work: a folder where a file is
  wanted (or the reverse), a device or pipe, one of the command's own inputs, a read-only
  place, or an existing run folder without ``--resume`` / ``--force``.
- :class:`StagedOutputs` hands out temporary paths beside each target and moves them all
  into place only when the whole command succeeded; on any error it removes them (and any
  folder it created), so the old outputs stay as they were.

Example
-------
>>> with StagedOutputs() as outputs:                      # doctest: +SKIP
...     write_tum(outputs.file(args.out), trajectory)
...     if args.cov_out:
...         np.save(outputs.file(args.cov_out, suffix=".npy"), covs)
...     score = ate(trajectory, reference)               # raises -> nothing was replaced
"""

from __future__ import annotations

import contextlib
import os
import shutil
import stat
import tempfile
from collections.abc import Iterable, Mapping
from pathlib import Path

from locmap.errors import OutputPathError

__all__ = ["StagedOutputs", "check_output_dir", "check_output_file", "check_seed"]

# inputs may be given as {option: path} (better messages) or as a plain list of paths
Inputs = Mapping[str, "str | os.PathLike | None"] | Iterable["str | os.PathLike | None"]


def _items(inputs: Inputs) -> list[tuple[str | None, Path]]:
    pairs = inputs.items() if isinstance(inputs, Mapping) else ((None, p) for p in inputs)
    return [(name, Path(p)) for name, p in pairs if p is not None and os.fspath(p) != ""]


def _same_file(a: Path, b: Path) -> bool:
    try:
        return os.path.samefile(a, b)
    except OSError:
        return os.path.realpath(a) == os.path.realpath(b)


def _inside(child: Path, folder: Path) -> bool:
    child_real, folder_real = os.path.realpath(child), os.path.realpath(folder)
    return child_real == folder_real or child_real.startswith(folder_real.rstrip(os.sep) + os.sep)


def _nearest_existing(path: Path) -> Path:
    """``path`` or its closest ancestor that exists (``.`` for a bare relative name)."""
    current = Path(os.path.abspath(path))
    while not os.path.lexists(current):
        current = current.parent
    return current


def _probe_writable(folder: Path, path: Path, option: str | None) -> None:
    """Create and remove a file in ``folder``: the one test that also holds for root."""
    try:
        fd, name = tempfile.mkstemp(prefix=".locmap-probe-", dir=folder)
    except OSError as exc:
        reason = exc.strerror or type(exc).__name__
        raise OutputPathError(
            f"cannot write in folder {folder} ({reason.lower()})", path=path, option=option
        ) from None
    os.close(fd)
    os.unlink(name)


def _check_parent(path: Path, option: str | None) -> None:
    """The folder that will hold ``path`` exists or can be made, and is writable."""
    ancestor = _nearest_existing(path.parent if path.name else path)
    if not ancestor.is_dir():
        raise OutputPathError(
            f"{ancestor} is a file, not a folder, so nothing can be written under it",
            path=path,
            option=option,
        )
    _probe_writable(ancestor, path, option)


def check_output_file(
    path: str | os.PathLike, *, option: str | None = "--out", inputs: Inputs = ()
) -> Path:
    """Check before any work that ``path`` can take a new file; return it as a Path.

    Parameters
    ----------
    path : str or os.PathLike
        The output file. It may exist (a regular file: it will be replaced) or not.
    option : str, optional
        The option that named it, for the message.
    inputs : mapping or iterable of paths, optional
        The command's input files and folders (``{"--log": args.log}``); the output may
        be none of them and may not lie inside an input folder.

    Raises
    ------
    OutputPathError
        One line naming the path: a folder, a special file, an input, or not writable.
    """
    out = Path(path)
    if os.fspath(path) == "":
        raise OutputPathError("empty path", path=path, option=option)
    if os.path.lexists(out):
        mode = os.stat(out).st_mode if out.exists() else os.lstat(out).st_mode
        if stat.S_ISDIR(mode):
            raise OutputPathError("is a folder; give a file name", path=out, option=option)
        if not stat.S_ISREG(mode):
            raise OutputPathError(
                "is not a regular file (a device, pipe or socket); give a file name",
                path=out,
                option=option,
            )
    for name, inp in _items(inputs):
        if (inp.is_dir() and _inside(out, inp)) or (os.path.lexists(inp) and _same_file(out, inp)):
            what = f"the input {name}" if name else "an input"
            raise OutputPathError(
                f"is {what}; write the output somewhere else", path=out, option=option
            )
    _check_parent(out, option)
    return out


def check_output_dir(
    path: str | os.PathLike,
    *,
    option: str | None = "--out",
    inputs: Inputs = (),
    resume: bool = False,
    force: bool = False,
    resume_flag: str | None = "--resume",
) -> Path:
    """Check before any work that ``path`` can hold a command's output folder.

    Parameters
    ----------
    path : str or os.PathLike
        The output folder; it may exist.
    option : str, optional
        The option that named it, for the message.
    inputs : mapping or iterable of paths, optional
        Input files and folders the folder must not be, contain, or lie inside.
    resume, force : bool
        Whether the user asked to continue (``--resume``) or replace (``--force``) an
        existing run. Without either, a non-empty existing folder is refused.
    resume_flag : str or None
        The command's continue option for the message; None when it has none.

    Raises
    ------
    OutputPathError
        One line naming the path.
    """
    out = Path(path)
    if os.fspath(path) == "":
        raise OutputPathError("empty path", path=path, option=option)
    if os.path.lexists(out):
        if not out.is_dir():
            raise OutputPathError("is a file, not a folder", path=out, option=option)
        if not (resume or force) and any(out.iterdir()):
            hint = f"{resume_flag} to continue it or --force" if resume_flag else "--force"
            raise OutputPathError(
                f"already holds files (an earlier run?); pass {hint} to replace it, "
                "or choose another folder",
                path=out,
                option=option,
            )
    for name, inp in _items(inputs):
        if _inside(inp, out) or (inp.is_dir() and _inside(out, inp)):
            what = f"the input {name}" if name else "an input"
            raise OutputPathError(
                f"holds or lies inside {what}; write the output somewhere else",
                path=out,
                option=option,
            )
    if out.is_dir():
        _probe_writable(out, out, option)
    else:
        _check_parent(out, option)
    return out


def check_seed(seed, *, name: str = "seed") -> int:
    """A seed every library here accepts: an integer in [0, 2**32 - 1].

    numpy's ``SeedSequence`` takes any non-negative integer, but scikit-learn's
    ``random_state`` and ``torch.manual_seed`` are limited to 32 / 64 bits, so the common
    range is the 32-bit one.

    Raises
    ------
    ConfigError
        ``name`` is not such an integer (booleans and floats are refused).
    """
    import numbers

    from locmap.errors import ConfigError

    if isinstance(seed, bool) or not isinstance(seed, numbers.Integral):
        raise ConfigError(f"{name}: expected an integer seed in [0, 2**32 - 1], got {seed!r}")
    if not 0 <= int(seed) <= 2**32 - 1:
        raise ConfigError(f"{name}: expected a seed in [0, 2**32 - 1], got {int(seed)}")
    return int(seed)


class StagedOutputs:
    """Temporary outputs that replace their targets together, only on success.

    Use it as a context manager: every :meth:`file` / :meth:`dir` returns a temporary path
    in the target's folder (same file system, so the final move is a rename). When the
    block ends without an exception the temporaries replace their targets in the order
    they were staged; when it raises they are removed, with every folder the staging
    created, and the targets are untouched. Call :meth:`commit` inside the block to move
    them earlier (for example before printing a summary).
    """

    def __init__(self) -> None:
        self._staged: list[tuple[Path, Path, bool]] = []  # (temporary, target, is_dir)
        self._made_dirs: list[Path] = []
        self._done = False

    def _make_parent(self, target: Path) -> None:
        missing = []
        parent = target.parent
        while not os.path.lexists(parent):
            missing.append(parent)
            parent = parent.parent
        for folder in reversed(missing):
            folder.mkdir()
            self._made_dirs.append(folder)

    def file(self, path: str | os.PathLike, suffix: str | None = None) -> Path:
        """A temporary file path (not created) that becomes ``path`` on success."""
        target = Path(path)
        self._make_parent(target)
        fd, name = tempfile.mkstemp(
            prefix=f".{target.name}.",
            suffix=target.suffix if suffix is None else suffix,
            dir=target.parent,
        )
        os.close(fd)
        os.unlink(name)
        self._staged.append((Path(name), target, False))
        return Path(name)

    def dir(self, path: str | os.PathLike) -> Path:
        """A new empty temporary folder that replaces folder ``path`` on success."""
        target = Path(path)
        self._make_parent(target)
        tmp = Path(tempfile.mkdtemp(prefix=f".{target.name}.", dir=target.parent))
        # mkdtemp makes it private (0700); it gets the mode of the folder it replaces, or
        # the one a new folder would get
        try:
            mode = stat.S_IMODE(os.stat(target).st_mode)
        except FileNotFoundError:
            umask = os.umask(0)
            os.umask(umask)
            mode = 0o777 & ~umask
        os.chmod(tmp, mode)
        self._staged.append((tmp, target, True))
        return tmp

    def commit(self) -> None:
        """Move every staged output into place (existing files keep their permissions)."""
        if self._done:
            return
        from locmap._io import _final_mode, _move_into_place

        for tmp, target, is_dir in self._staged:
            if is_dir:
                if os.path.lexists(target):
                    old = Path(tempfile.mkdtemp(prefix=f".{target.name}.old.", dir=target.parent))
                    os.replace(target, old / "x")
                    os.replace(tmp, target)
                    shutil.rmtree(old, ignore_errors=True)
                else:
                    os.replace(tmp, target)
                continue
            if not os.path.lexists(tmp):
                continue  # staged but never written: nothing to move
            _move_into_place(tmp, target, _final_mode(target))
        self._done = True

    def abort(self) -> None:
        """Remove every staged temporary and every folder the staging made."""
        if self._done:
            return
        for tmp, _, is_dir in self._staged:
            if is_dir:
                shutil.rmtree(tmp, ignore_errors=True)
            else:
                with contextlib.suppress(FileNotFoundError):
                    tmp.unlink()
        for folder in reversed(self._made_dirs):
            with contextlib.suppress(OSError):
                folder.rmdir()
        self._done = True

    def __enter__(self) -> StagedOutputs:
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is None:
            try:
                self.commit()
            except BaseException:
                self.abort()
                raise
        else:
            self.abort()
