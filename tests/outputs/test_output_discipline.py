"""Every writing command against every bad output path, and failures after work.

Parametrised over the command cases of ``cases_*.py``. A refused output must give exit
code 2, one line on stderr that names the path, and leave whatever was there
byte-identical; so must a command that fails after it did its work.
"""

from __future__ import annotations

import os
import stat
from pathlib import Path

import pytest

from locmap.cli import main

from . import (
    cases_bench,
    cases_core,
    cases_data,
    cases_learn,
    cases_mapping,
    cases_sim,
    cases_study,
)
from .cases import Case

CASES: list[Case] = [
    *cases_core.CASES,
    *cases_sim.CASES,
    *cases_mapping.CASES,
    *cases_data.CASES,
    *cases_learn.CASES,
    *cases_study.CASES,
    *cases_bench.CASES,
]

FILE_KINDS = ["folder", "under-file", "fifo", "input", "unwritable-system", "unwritable-mode"]
DIR_KINDS = ["a-file", "under-file", "input", "unwritable-system", "unwritable-mode", "existing"]

GOOD = b"an earlier, good output\n"


def _snapshot(path: Path) -> dict[str, bytes | str]:
    """Everything at ``path``: file bytes, folder contents, or what special thing it is."""
    if not os.path.lexists(path):
        return {}
    mode = os.lstat(path).st_mode
    if stat.S_ISDIR(mode):
        snap: dict[str, bytes | str] = {".": "dir"}
        for p in sorted(path.rglob("*")):
            snap[str(p.relative_to(path))] = p.read_bytes() if p.is_file() else "dir"
        return snap
    if stat.S_ISREG(mode):
        return {".": path.read_bytes()}
    return {".": f"mode {stat.S_IFMT(mode):o}"}


def _run(argv: list[str], capsys) -> tuple[int, str]:
    capsys.readouterr()
    try:
        rc = main(argv)
    except SystemExit as exc:  # argparse
        rc = exc.code
    return rc, capsys.readouterr().err


def _params(kinds_of):
    out = []
    for case in CASES:
        marks = [pytest.mark.slow] if case.slow else []
        for kind in kinds_of(case):
            out.append(pytest.param(case, kind, id=f"{case.name}-{kind}", marks=marks))
    return out


def _bad_path(case: Case, kind: str, tmp: Path, setup) -> tuple[Path, Path]:
    """(the path to give, the path whose contents must not change)."""
    name = "out" + case.suffix
    if kind in ("folder", "existing"):
        folder = tmp / "existing"
        folder.mkdir()
        (folder / ("keep" + case.suffix)).write_bytes(GOOD)
        return folder, folder
    if kind == "a-file":
        target = tmp / "a-file"
        target.write_bytes(GOOD)
        return target, target
    if kind == "under-file":
        blocker = tmp / "blocker"
        blocker.write_bytes(GOOD)
        return blocker / name, blocker
    if kind == "fifo":
        target = tmp / name
        os.mkfifo(target)
        return target, target
    if kind == "input":
        target = setup.inputs[0]
        if case.kind == "dir":
            return target.parent, target.parent
        return target, target
    if kind == "unwritable-system":
        if not Path("/proc/self").is_dir():
            pytest.skip("needs Linux /proc")
        return Path("/proc") / "locmap-test" / name, Path("/proc/locmap-test")
    if kind == "unwritable-mode":
        if os.geteuid() == 0:
            pytest.skip("root writes into read-only folders (the /proc case covers it)")
        folder = tmp / "read-only"
        folder.mkdir()
        (folder / ("keep" + case.suffix)).write_bytes(GOOD)
        folder.chmod(0o500)
        return folder / name, folder
    raise AssertionError(kind)


@pytest.mark.parametrize(
    ("case", "kind"), _params(lambda c: FILE_KINDS if c.kind == "file" else DIR_KINDS)
)
def test_a_bad_output_path_is_one_line_and_changes_nothing(case, kind, tmp_path, capsys):
    setup = case.build(tmp_path)
    path, watched = _bad_path(case, kind, tmp_path, setup)
    before = _snapshot(watched)
    try:
        rc, err = _run(setup.argv(str(path)), capsys)
    finally:
        if kind == "unwritable-mode":
            watched.chmod(0o700)
    lines = err.strip().splitlines()
    assert rc == 2, err
    assert len(lines) == 1, err
    assert str(path) in lines[0] or path.name in lines[0], lines[0]
    assert _snapshot(watched) == before
    assert not [p for p in tmp_path.rglob(".*") if p.is_file()], "a temporary was left behind"


@pytest.mark.parametrize(
    ("case", "label"),
    [
        pytest.param(c, label, id=f"{c.name}-{label}", marks=[pytest.mark.slow] if c.slow else [])
        for c in CASES
        for label in c.late
    ],
)
def test_a_failure_after_work_leaves_the_old_output(case, label, tmp_path, capsys):
    setup = case.build(tmp_path)
    assert set(setup.late) == set(case.late), "Case.late must name the late failures of build"
    target = tmp_path / ("old-output" + case.suffix)
    if case.kind == "dir":
        target.mkdir()
        (target / "report.json").write_bytes(GOOD)
    else:
        target.write_bytes(GOOD)
    before = _snapshot(target)
    rc, err = _run(setup.late[label](str(target)), capsys)
    assert rc == 2, err
    assert len(err.strip().splitlines()) == 1, err
    assert _snapshot(target) == before
    assert not [p for p in tmp_path.rglob(".*") if p.is_file()], "a temporary was left behind"
