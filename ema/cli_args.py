"""What every ``ema`` subcommand shares: the usage error and the argument types."""

from __future__ import annotations

import argparse
import math
from collections.abc import Callable

__all__ = ["UsageError", "finite", "positive"]


class UsageError(Exception):
    """A bad option value; the message says what to write instead."""


def positive(kind: type[float] | type[int]) -> Callable[[str], float | int]:
    """An argparse type: a finite number of ``kind`` above 0, or a one-line error.

    >>> positive(float)("2.5")
    2.5
    >>> positive(int)("0")
    Traceback (most recent call last):
        ...
    argparse.ArgumentTypeError: must be positive, got 0
    """

    def check(text: str) -> float | int:
        try:
            value = kind(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
        if value == float("inf"):
            raise argparse.ArgumentTypeError(f"must be a finite number above 0, got {text}")
        if not value > 0:
            raise argparse.ArgumentTypeError(f"must be positive, got {text}")
        return value

    return check


def finite(kind: type[float]) -> Callable[[str], float]:
    """An argparse type: a finite number of ``kind`` (no nan, no infinity), or a one-line error.

    >>> finite(float)("-1.5")
    -1.5
    >>> finite(float)("nan")
    Traceback (most recent call last):
        ...
    argparse.ArgumentTypeError: must be a finite number, got nan
    """

    def check(text: str) -> float:
        try:
            value = kind(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
        if not math.isfinite(value):
            raise argparse.ArgumentTypeError(f"must be a finite number, got {text}")
        return value

    return check
