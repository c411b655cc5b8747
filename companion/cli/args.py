"""argparse value types shared by the subcommands (``type=`` callables).

Each raises :class:`argparse.ArgumentTypeError` with the offending text, which
argparse reports as a usage error (exit status 2, as ``docs/spec/cli.md`` asks for bad input).
"""

from __future__ import annotations

import argparse
import math


def number(text: str) -> float:
    try:
        x = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not math.isfinite(x):
        raise argparse.ArgumentTypeError(f"{text!r} is not a finite number")
    return x


def probability(text: str) -> float:
    x = number(text)
    if not 0.0 <= x <= 1.0:
        raise argparse.ArgumentTypeError(f"{text!r} is not a probability in [0, 1]")
    return x


def non_negative(text: str) -> float:
    x = number(text)
    if x < 0.0:
        raise argparse.ArgumentTypeError(f"{text!r} is negative")
    return x


def _integer(text: str) -> int:
    try:
        return int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None


def non_negative_int(text: str) -> int:
    n = _integer(text)
    if n < 0:
        raise argparse.ArgumentTypeError(f"{text!r} is negative")
    return n


def positive_int(text: str) -> int:
    n = _integer(text)
    if n < 1:
        raise argparse.ArgumentTypeError(f"{text!r} must be at least 1")
    return n


def interval(text: str) -> tuple[float, float]:
    parts = text.split(":")
    if len(parts) != 2:
        raise argparse.ArgumentTypeError(f"{text!r}: expected START:END in seconds")
    start, end = non_negative(parts[0]), non_negative(parts[1])
    if start > end:
        raise argparse.ArgumentTypeError(f"{text!r}: START is after END")
    return start, end
