"""Helpers of the CLI robustness tests: run ``locmap`` in-process, check one-line errors."""

from __future__ import annotations

from pathlib import Path

from locmap.cli import main


def run_cli_full(argv, capsys) -> tuple[int, str, str]:
    """``locmap.cli.main(argv)``: (exit code, stdout, stderr); an argparse exit is its code."""
    capsys.readouterr()
    try:
        rc = main([str(a) for a in argv])
    except SystemExit as exc:  # argparse
        rc = exc.code
    out, err = capsys.readouterr()
    return rc, out, err


def run_cli(argv, capsys) -> tuple[int, str]:
    """``locmap.cli.main(argv)``: (exit code, stderr); an argparse exit counts as its code."""
    rc, _, err = run_cli_full(argv, capsys)
    return rc, err


def one_line(err: str, *words: str) -> str:
    """The single stderr line, which must contain every one of ``words``."""
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    for w in words:
        assert w in lines[0], lines[0]
    return lines[0]


def no_temporaries(folder: Path) -> None:
    """No hidden temporary file (a staged output) is left anywhere under ``folder``."""
    assert not [p for p in Path(folder).rglob(".*") if p.is_file()], "a temporary was left"
