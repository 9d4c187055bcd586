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


def seed(text: str) -> int:
    """An integer seed in [0, 2**32 - 1] (what numpy, scikit-learn and torch all accept)."""
    value = _integer(text)
    if not 0 <= value <= 2**32 - 1:
        raise argparse.ArgumentTypeError(f"expected a seed in [0, 2**32 - 1], got {value}")
    return value


def positive_int(text: str) -> int:
    """An integer >= 1."""
    value = _integer(text)
    if value < 1:
        raise argparse.ArgumentTypeError(f"expected an integer >= 1, got {value}")
    return value


def bounded_int(low: int, high: int):
    """An argparse type: an integer in [low, high]."""

    def parse(text: str) -> int:
        value = _integer(text)
        if not low <= value <= high:
            raise argparse.ArgumentTypeError(f"expected an integer in [{low}, {high}], got {value}")
        return value

    parse.__name__ = "bounded integer"
    return parse


def at_least_two(text: str) -> int:
    """An integer >= 2 (folds, a swarm, a sample that must split in two)."""
    value = _integer(text)
    if value < 2:
        raise argparse.ArgumentTypeError(f"expected an integer >= 2, got {value}")
    return value


def open_fraction(text: str) -> float:
    """A number strictly between 0 and 1 (a part that must leave some on either side)."""
    value = _number(text)
    if not 0 < value < 1:
        raise argparse.ArgumentTypeError(f"expected a number in (0, 1), got {text}")
    return value


def nonnegative_int(text: str) -> int:
    """An integer >= 0."""
    value = _integer(text)
    if value < 0:
        raise argparse.ArgumentTypeError(f"expected an integer >= 0, got {value}")
    return value


def finite_float(text: str) -> float:
    """Any finite number (no nan or inf)."""
    return _number(text)


def positive_float(text: str) -> float:
    """A finite number > 0."""
    value = _number(text)
    if value <= 0:
        raise argparse.ArgumentTypeError(f"expected a number > 0, got {text}")
    return value


def nonnegative_float(text: str) -> float:
    """A finite number >= 0."""
    value = _number(text)
    if value < 0:
        raise argparse.ArgumentTypeError(f"expected a number >= 0, got {text}")
    return value


def fraction(text: str) -> float:
    """A number in [0, 1]."""
    value = _number(text)
    if not 0 <= value <= 1:
        raise argparse.ArgumentTypeError(f"expected a number in [0, 1], got {text}")
    return value


def bounded_float(low: float | None = None, high: float | None = None):
    """An argparse type: a finite number in [low, high] (either bound optional)."""

    def parse(text: str) -> float:
        value = _number(text)
        if (low is not None and value < low) or (high is not None and value > high):
            lo = "-inf" if low is None else f"{low:g}"
            hi = "inf" if high is None else f"{high:g}"
            raise argparse.ArgumentTypeError(f"expected a number in [{lo}, {hi}], got {text}")
        return value

    parse.__name__ = "bounded number"
    return parse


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
