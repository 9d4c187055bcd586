"""Fuzz the command line: garbage option values and garbage input files give exit 2, one line.

For each command that reads input files (localize, map, strips, train, baselines,
bench rssi, truth when it exists), hypothesis draws a command line from the command's own
argparse options: every input path is a garbage file (random bytes, empty, text, a folder,
a missing file), numbers are garbage (NaN, inf, negative, huge, words) and so are names and
choices. Nothing can succeed, so ``main(argv)`` must return (or exit with) 2, print exactly one
line on stderr and no warning, raise nothing else, and leave every file it was given as it was.
The input files are garbage, so each command fails before any heavy work.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import os
import re
import warnings
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from locmap.cli import build_parser, main

from .mutations import FUZZ

#: (command words, options that are always given): the commands fuzzed here
COMMANDS = {
    "localize": (("localize",), ("--log", "--localizer", "--out")),
    "map": (("map",), ("--log", "--out")),
    "strips": (("strips",), ("--trials", "--out")),
    "train": (("train",), ("--dataset", "--out")),
    "baselines": (("baselines",), ("--dataset", "--out")),
    "bench-rssi": (("bench", "rssi"), ("--data", "--format", "--quick")),
    "truth": (("truth",), ("--out",)),
}

# option destinations that name a file or folder (inputs and outputs alike)
_PATH_DESTS = {
    "log",
    "out",
    "traj",
    "cov",
    "config",
    "png",
    "truth",
    "trials",
    "map",
    "dataset",
    "data",
    "reference",
    "cov_out",
    "weights",
    "world",
    "results",
}

GARBAGE_VALUES = (
    "nan",
    "-nan",
    "inf",
    "-inf",
    "1e999",
    "-1",
    "-3",
    "0",
    "-0",
    "1e-300",
    "1e6",
    "99999999999999999999999",
    "-4294967296",
    "4294967296",
    "abc",
    "",
    " ",
    "0x10",
    "1,5",
    "{}",
    "[]",
    '{"widths": "abc"}',
    "=",
    "a=b",
    "voxel_size=-1",
    "outlier_neighbors=-3",
    "margin=nan",
    "resolution=1e-6",
    "cuda:99",
    "\u0661",
    "\U0001f4a5",
)

# no NUL (argv cannot hold one) and no line breaks (a path with a newline cannot be named on
# one line; see the report)
_TEXT = st.text(st.characters(blacklist_characters="\x00\n\r", codec="utf-8"), max_size=12)


def _subparser(words: tuple[str, ...]) -> argparse.ArgumentParser | None:
    parser = build_parser()
    for word in words:
        sub = next((a for a in parser._actions if isinstance(a, argparse._SubParsersAction)), None)
        if sub is None or word not in sub.choices:
            return None
        parser = sub.choices[word]
    return parser


def _options(parser: argparse.ArgumentParser) -> list[argparse.Action]:
    return [
        a
        for a in parser._actions
        if a.option_strings and not isinstance(a, (argparse._HelpAction, argparse._VersionAction))
    ]


@pytest.fixture(scope="module")
def garbage(tmp_path_factory) -> Path:
    """A folder of garbage inputs: bytes, empty, text, a folder; 'missing' is absent."""
    root = tmp_path_factory.mktemp("garbage")
    (root / "bytes.h5").write_bytes(bytes(range(256)) * 3)
    (root / "empty.npz").write_bytes(b"")
    (root / "text.tum").write_text("hello\nworld 1 2\n")
    (root / "PK.npz").write_bytes(b"PK\x03\x04" + b"\x00" * 60)
    (root / "HDF.h5").write_bytes(b"\x89HDF\r\n\x1a\n" + b"\x00" * 60)
    (root / "folder").mkdir()
    return root


def _snapshot(root: Path) -> dict[str, bytes | None]:
    return {
        str(p.relative_to(root)): (p.read_bytes() if p.is_file() else None)
        for p in sorted(root.rglob("*"))
    }


_GARBAGE_FILES = ("bytes.h5", "empty.npz", "text.tum", "PK.npz", "HDF.h5", "folder", "missing")


def _path_value(root: Path, draw) -> str:
    how = draw(st.integers(0, 5))
    if how <= 2:
        return str(root / draw(st.sampled_from(_GARBAGE_FILES)))
    if how == 3:
        return str(root / "bytes.h5" / "under-a-file")
    if how == 4:
        return str(root / "new" / (draw(_TEXT) or "x"))
    return draw(st.sampled_from(("/proc/version/x", "/dev/null")))


def _value(action: argparse.Action, root: Path, draw) -> str:
    if action.dest in _PATH_DESTS:
        return _path_value(root, draw)
    if action.choices and draw(st.booleans()):
        return str(draw(st.sampled_from(sorted(map(str, action.choices)))))
    if draw(st.integers(0, 3)) == 0:
        return draw(_TEXT)
    return draw(st.sampled_from(GARBAGE_VALUES))


def _flag(action: argparse.Action) -> str:
    longs = [o for o in action.option_strings if o.startswith("--")]
    return (longs or action.option_strings)[0]


def _plain_value(action: argparse.Action, draw) -> str | None:
    """A value argparse accepts for a non-path option (None: none is known)."""
    if action.choices:
        return str(draw(st.sampled_from(sorted(map(str, action.choices)))))
    if action.dest == "localizer":
        return draw(st.sampled_from(("ground-truth", "dead-reckoning", "perturbed-truth")))
    if action.default not in (None, False, True) and not isinstance(action.default, list):
        return str(action.default)
    return None


@st.composite
def command_lines(draw, words: tuple[str, ...], always: tuple[str, ...], root: Path):
    """A command line of ``words``: garbage input files, and 0-2 options with garbage values.

    Required options and ``always`` are always given; one option of each required
    mutually exclusive group, at most one of any other group. The options that do not get
    a garbage value get a plain one (a choice, their default), so that most command lines
    pass argparse and reach the handler with their garbage files.
    """
    parser = _subparser(words)
    options = _options(parser)
    exclusive = {}
    for group in parser._mutually_exclusive_groups:
        members = [a for a in group._group_actions if a in options]
        keep = draw(st.sampled_from(members))
        drop_all = not group.required and draw(st.booleans())
        for a in members:
            exclusive[a.dest] = a is keep and not drop_all
    chosen = []
    for action in options:
        forced = action.required or _flag(action) in always or exclusive.get(action.dest)
        if action.dest in exclusive and not exclusive[action.dest]:
            continue
        if forced or draw(st.integers(0, 3)) == 0:
            chosen.append(action)
    n_bad = draw(st.integers(0, 2))
    bad = set(draw(st.permutations(range(len(chosen))))[:n_bad]) if chosen else set()
    argv = list(words)
    for i, action in enumerate(chosen):
        flag = _flag(action)
        if action.nargs == 0:
            argv.append(flag)
            continue
        count = action.nargs if isinstance(action.nargs, int) else 1
        if action.dest in _PATH_DESTS:
            values = [_path_value(root, draw) for _ in range(count)]
        else:
            plain = None if i in bad else _plain_value(action, draw)
            if plain is None and i not in bad and not action.required:
                continue  # no plain value known: leave the option out
            values = [plain if plain is not None else _value(action, root, draw)]
            values += [_value(action, root, draw) for _ in range(count - 1)]
        if count == 1 and draw(st.booleans()):
            argv.append(f"{flag}={values[0]}")  # a value that starts with '-' needs this form
        else:
            argv += [flag, *values]
    return argv


def _run(argv: list[str]) -> tuple[object, str, list[warnings.WarningMessage]]:
    out, err = io.StringIO(), io.StringIO()
    with (
        warnings.catch_warnings(record=True) as caught,
        contextlib.redirect_stdout(out),
        contextlib.redirect_stderr(err),
    ):
        warnings.simplefilter("always")
        try:
            rc = main(argv)
        except SystemExit as exc:  # argparse
            rc = exc.code
    shown = [w for w in caught if not issubclass(w.category, (DeprecationWarning, FutureWarning))]
    return rc, err.getvalue(), shown


def _check(argv: list[str], root: Path) -> None:
    before = _snapshot(root)
    rc, err, shown = _run(argv)
    assert rc == 2, f"exit {rc!r} for {argv}; stderr {err!r}"
    assert err.endswith("\n") and err.count("\n") == 1 and err.strip(), f"stderr {err!r}"
    assert not shown, f"warnings {[str(w.message) for w in shown]}"
    after = _snapshot(root)
    changed = sorted(k for k in before if after.get(k, b"<gone>") != before[k])
    assert not changed, f"changed or removed: {changed}"
    written = sorted(k for k, v in after.items() if k not in before and v is not None)
    assert not written, f"files written by a failing command: {written}"


def _params():
    out = []
    for name, (words, always) in COMMANDS.items():
        marks = []
        if _subparser(words) is None:
            marks.append(pytest.mark.skip(reason=f"no 'locmap {' '.join(words)}' command yet"))
        out.append(pytest.param(words, always, id=name, marks=marks))
    return out


@pytest.mark.parametrize(("words", "always"), _params())
@settings(FUZZ)
@given(data=st.data())
def test_garbage_command_lines_exit_2_with_one_line(words, always, data, garbage):
    argv = data.draw(command_lines(words, always, garbage), label="argv")
    _check(argv, garbage)
    if os.path.isdir(garbage / "new"):  # a folder made while refusing: leave none behind
        for p in sorted((garbage / "new").rglob("*"), reverse=True):
            p.rmdir() if p.is_dir() else p.unlink()


# Command lines the fuzzer found (or the issue named), kept as plain examples.
KNOWN = [
    pytest.param(
        ["localize", "--log", "<bytes.h5>", "--localizer", "ground-truth", "--out", "<o>"]
    ),
    pytest.param(["localize", "--log", "<HDF.h5>", "--localizer", "ekf-slam", "--out", "<o>"]),
    pytest.param(
        ["localize", "--log", "<folder>", "--localizer", "x", "--out", "<o>", "--seed=-1"]
    ),
    pytest.param(["map", "--log", "<HDF.h5>", "--traj", "<text.tum>", "--out", "<o>.npz"]),
    pytest.param(
        ["map", "--log", "<bytes.h5>", "--traj", "<bytes.h5>", "--out", "<o>", "--cov", "<PK.npz>"]
    ),
    pytest.param(
        [
            "map",
            "--log",
            "<bytes.h5>",
            "--localizer",
            "ground-truth",
            "--truth",
            "<PK.npz>",
            "--out",
            "<o>",
        ]
    ),
    pytest.param(["strips", "--trials", "<PK.npz>", "--map", "<empty.npz>", "--out", "<o>"]),
    pytest.param(["strips", "--trials", "<folder>", "--truth", "--out", "<o>"]),
    pytest.param(["train", "--dataset", "<folder>", "--out", "<o>"]),
    pytest.param(
        ["train", "--dataset", "<HDF.h5>", "--out", "<o>", "--model-kwargs", '{"widths": "abc"}']
    ),
    pytest.param(["train", "--dataset", "<bytes.h5>", "--out", "<o>", "--threads=4294967296"]),
    pytest.param(["baselines", "--dataset", "<text.tum>", "--out", "<o>", "--upd-max-iter", "0"]),
    pytest.param(["bench", "rssi", "--data", "<bytes.h5>", "--format", "ble", "--quick"]),
    pytest.param(["bench", "rssi", "--data", "<folder>", "--format", "uci-wifi", "--folds", "1"]),
    pytest.param(["bench", "rssi", "--data", "<text.tum>", "--format", "uci-wifi", "--seed=-1"]),
    pytest.param(["truth", "--world", "<bytes.h5>", "--out", "<o>.npz"]),
]


def _known_id(i: int, template: list[str]) -> str:
    words = template[:2] if template[0] == "bench" else template[:1]
    return f"{'-'.join(words)}-{i}"


@pytest.mark.parametrize(
    "template", KNOWN, ids=[_known_id(i, p.values[0]) for i, p in enumerate(KNOWN)]
)
def test_known_command_lines_exit_2_with_one_line(template, garbage):
    words = tuple(template[:2]) if template[0] == "bench" else tuple(template[:1])
    if _subparser(words) is None:
        pytest.skip(f"no 'locmap {' '.join(words)}' command yet")
    # <name>: the garbage file name; <o>: an output path that does not exist
    argv = [
        re.sub(r"<([^<>]+)>", lambda m: str(garbage / _KNOWN_PATHS.get(m[1], m[1])), t)
        for t in template
    ]
    _check(argv, garbage)


_KNOWN_PATHS = {"o": "new/out"}
