"""Checked argparse types and the one-line argument parser of the ``locmap`` command.

Every number a user types is checked where it enters (here for the CLI; configs and
factories check their own fields with the same rules) so that no library ever sees a
negative seed, a zero worker count or a NaN margin. A bad value is one line on stderr,
exit code 2, before any work starts.
"""

from __future__ import annotations

import argparse
import math
import sys

__all__ = [
    "OneLineArgumentParser",
    "at_least_two",
    "bounded_float",
    "bounded_int",
    "finite_float",
    "fraction",
    "nonnegative_float",
    "nonnegative_int",
    "open_fraction",
    "positive_float",
    "positive_int",
    "seed",
]


class OneLineArgumentParser(argparse.ArgumentParser):
    """An ``ArgumentParser`` whose errors are one line: ``locmap CMD: error: ...``.

    argparse prints the usage block before the error; a user error of ``locmap`` is one
    line naming the option (``--help`` still shows the usage). Subparsers inherit the
    class through ``add_subparsers``.
    """

    def error(self, message: str):  # noqa: D102 - argparse's hook
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def _integer(text: str) -> int:
    try:
        return int(text, 10)
    except (TypeError, ValueError):
        raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from None


def _number(text: str) -> float:
    try:
        value = float(text)
    except (TypeError, ValueError):
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"expected a finite number, got {text!r}")
    return value


def _rule(base, ok, expected: str, name: str, doc: str):
    """An argparse type: ``base(text)`` (an integer or a finite number) that ``ok`` accepts."""

    def parse(text: str):
        value = base(text)
        if not ok(value):
            raise argparse.ArgumentTypeError(f"expected {expected}, got {text}")
        return value

    parse.__name__, parse.__doc__ = name, doc
    return parse


seed = _rule(
    _integer,
    lambda v: 0 <= v <= 2**32 - 1,
    "a seed in [0, 2**32 - 1]",
    "seed",
    "An integer seed in [0, 2**32 - 1] (what numpy, scikit-learn and torch all accept).",
)
positive_int = _rule(
    _integer, lambda v: v >= 1, "an integer >= 1", "positive_int", "An integer >= 1."
)
at_least_two = _rule(
    _integer,
    lambda v: v >= 2,
    "an integer >= 2",
    "at_least_two",
    "An integer >= 2 (folds, a swarm, a sample that must split in two).",
)
nonnegative_int = _rule(
    _integer, lambda v: v >= 0, "an integer >= 0", "nonnegative_int", "An integer >= 0."
)
finite_float = _rule(
    _number, lambda v: True, "a finite number", "finite_float", "Any finite number (no nan or inf)."
)
positive_float = _rule(
    _number, lambda v: v > 0, "a number > 0", "positive_float", "A finite number > 0."
)
nonnegative_float = _rule(
    _number, lambda v: v >= 0, "a number >= 0", "nonnegative_float", "A finite number >= 0."
)
fraction = _rule(
    _number, lambda v: 0 <= v <= 1, "a number in [0, 1]", "fraction", "A number in [0, 1]."
)
open_fraction = _rule(
    _number,
    lambda v: 0 < v < 1,
    "a number in (0, 1)",
    "open_fraction",
    "A number strictly between 0 and 1 (a part that must leave some on either side).",
)


def bounded_int(low: int, high: int):
    """An argparse type: an integer in [low, high]."""
    return _rule(
        _integer,
        lambda v: low <= v <= high,
        f"an integer in [{low}, {high}]",
        "bounded integer",
        f"An integer in [{low}, {high}].",
    )


def bounded_float(low: float | None = None, high: float | None = None):
    """An argparse type: a finite number in [low, high] (either bound optional)."""
    lo = "-inf" if low is None else f"{low:g}"
    hi = "inf" if high is None else f"{high:g}"
    return _rule(
        _number,
        lambda v: (low is None or v >= low) and (high is None or v <= high),
        f"a number in [{lo}, {hi}]",
        "bounded number",
        f"A finite number in [{lo}, {hi}].",
    )


def install_sigterm_handler() -> None:
    """Turn SIGTERM into ``SystemExit(143)`` so that staged outputs are cleaned up."""
    import signal

    def handler(signum, frame):
        raise SystemExit(143)

    if sys.platform != "win32":
        try:
            signal.signal(signal.SIGTERM, handler)
        except ValueError:  # not the main thread (an embedding application)
            pass
