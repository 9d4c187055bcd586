"""The case type of the output-discipline tests; one ``cases_<family>.py`` per command family.

A :class:`Case` is one writing command. ``build(tmp)`` makes its (small, valid) inputs in
``tmp`` and returns a :class:`Setup`: ``argv(out)`` is a command line that would succeed
and write ``out``; ``inputs`` are input paths the output must never overwrite; ``late``
are command lines that pass every up-front check, do work, and then fail (exit 2): the
existing output must stay byte-identical through them.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path


@dataclass
class Setup:
    """Inputs of one case, made in a test's tmp folder."""

    argv: Callable[[str], list[str]]
    inputs: list[Path] = field(default_factory=list)
    late: dict[str, Callable[[str], list[str]]] = field(default_factory=dict)


@dataclass
class Case:
    """One writing command and the kind of output it writes."""

    name: str
    kind: str  # "file" or "dir"
    build: Callable[[Path], Setup]
    suffix: str = ""  # of a file output (the writers pick the format by it)
    option: str = "--out"
    late: tuple[str, ...] = ()  # the labels of Setup.late (known without building)
    # a dir output: the option that continues an existing run (None: it has none)
    resume_flag: str | None = None
    slow: bool = False
