"""argparse value types shared by the subcommands (``type=`` callables) and their bounds.

Each raises :class:`argparse.ArgumentTypeError` with the offending text, which argparse
reports as ``argument --flag: ...`` with exit status 2, as ``docs/spec/cli.md`` asks for
bad input. Every value a subcommand takes is checked here, at parse time, before any
socket opens or anything reaches a vehicle; the bounds below are the ones
``docs/spec/cli.md`` ("Bounds of the command-line values") documents, each with its reason.
"""

from __future__ import annotations

import argparse
import math
import os
import tempfile
from collections.abc import Callable
from pathlib import Path

from companion.link.factory import LinkUrlError, parse_link_url

__all__ = [
    "MAX_CONNECT_TIMEOUT_S",
    "MAX_DROPOUT_S",
    "MAX_LINK_DELAY_MS",
    "MAX_RATE_HZ",
    "MAX_SEED",
    "MAX_TAKEOFF_ALT_M",
    "MIN_RATE_HZ",
    "MIN_TAKEOFF_ALT_M",
    "connect_timeout",
    "interval",
    "link_delay_ms",
    "link_url",
    "non_negative",
    "non_negative_int",
    "number",
    "output_dir",
    "output_file",
    "positive_int",
    "probability",
    "seed",
    "setpoint_rate",
    "takeoff_altitude",
]

# PX4 leaves (and refuses) OFFBOARD unless setpoints stream faster than 2 Hz
MIN_RATE_HZ = 2.0
# a 1 ms loop period is the floor of what one asyncio thread keeps (timer resolution,
# the guard's half-period search budget); beyond it the rate is not what is flown
MAX_RATE_HZ = 1000.0
# below 1 m the take-off tolerance (0.5 m, takeoff_tolerance_m) counts the ground as reached
MIN_TAKEOFF_ALT_M = 1.0
# a take-off climb beyond 500 m above home is not a take-off (most airspace rules stop
# at 120 m; the margin is for SITL missions that start high)
MAX_TAKEOFF_ALT_M = 500.0
# waiting longer than 10 minutes for a heartbeat is a hung command, not a slow boot
MAX_CONNECT_TIMEOUT_S = 600.0
# the harness holds every delayed packet in memory: 10 s is past every link timeout
MAX_LINK_DELAY_MS = 10_000.0
# a target dropout is in engagement seconds: one day is past any mission's max_time
MAX_DROPOUT_S = 86_400.0
# seeds fit a signed 64-bit integer (logs, JSON consumers)
MAX_SEED = 2**63 - 1


def number(text: str) -> float:
    try:
        x = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not math.isfinite(x):
        raise argparse.ArgumentTypeError(f"{text!r} is not a finite number")
    return x


def _bounded(lo: float, hi: float, unit: str, *, lo_open: bool = False,
             ) -> Callable[[str], float]:
    """A finite number in ``[lo, hi]`` (``(lo, hi]`` with ``lo_open``)."""

    def parse(text: str) -> float:
        x = number(text)
        if (x <= lo if lo_open else x < lo) or x > hi:
            left = "(" if lo_open else "["
            raise argparse.ArgumentTypeError(
                f"{text!r} is out of range: must be in {left}{lo:g}, {hi:g}] {unit}")
        return x

    return parse


def setpoint_rate(text: str) -> float:
    """``--rate HZ``: finite, above :data:`MIN_RATE_HZ`, at most :data:`MAX_RATE_HZ`."""
    return _bounded(MIN_RATE_HZ, MAX_RATE_HZ, "Hz", lo_open=True)(text)


def takeoff_altitude(text: str) -> float:
    """``--takeoff ALT``: finite, in [:data:`MIN_TAKEOFF_ALT_M`, :data:`MAX_TAKEOFF_ALT_M`]."""
    return _bounded(MIN_TAKEOFF_ALT_M, MAX_TAKEOFF_ALT_M, "m")(text)


def connect_timeout(text: str) -> float:
    """``--connect-timeout S``: finite, > 0, at most :data:`MAX_CONNECT_TIMEOUT_S`."""
    return _bounded(0.0, MAX_CONNECT_TIMEOUT_S, "s", lo_open=True)(text)


def link_delay_ms(text: str) -> float:
    """``--latency-ms`` / ``--jitter-ms``: finite, in [0, :data:`MAX_LINK_DELAY_MS`]."""
    return _bounded(0.0, MAX_LINK_DELAY_MS, "ms")(text)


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


def seed(text: str) -> int:
    """``--seed N``: an integer in [0, :data:`MAX_SEED`]."""
    n = non_negative_int(text)
    if n > MAX_SEED:
        raise argparse.ArgumentTypeError(f"{text!r} is out of range: at most 2**63 - 1")
    return n


def interval(text: str) -> tuple[float, float]:
    """``START:END`` in seconds, ``0 <= START <= END <=`` :data:`MAX_DROPOUT_S`."""
    parts = text.split(":")
    if len(parts) != 2:
        raise argparse.ArgumentTypeError(f"{text!r}: expected START:END in seconds")
    start, end = non_negative(parts[0]), non_negative(parts[1])
    if start > end:
        raise argparse.ArgumentTypeError(f"{text!r}: START is after END")
    if end > MAX_DROPOUT_S:
        raise argparse.ArgumentTypeError(f"{text!r}: END is past {MAX_DROPOUT_S:g} s")
    return start, end


def link_url(text: str) -> str:
    """A vehicle or target URL (:func:`companion.link.factory.parse_link_url`); the text
    is returned as given, for the backend to parse with the same rules."""
    try:
        parse_link_url(text)
    except LinkUrlError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None
    return text


def _probe(directory: Path, text: str) -> None:
    """Create ``directory`` (and its parents), then create and remove a probe file in it:
    proves the directory can be written, whoever runs (root ignores permission bits)."""
    try:
        directory.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise argparse.ArgumentTypeError(
            f"{text!r}: cannot create directory {str(directory)!r}: "
            f"{exc.strerror or exc}") from None
    try:
        fd, probe = tempfile.mkstemp(prefix=".parnav-probe-", dir=directory)
    except OSError as exc:
        raise argparse.ArgumentTypeError(
            f"{text!r}: directory {str(directory)!r} is not writable: "
            f"{exc.strerror or exc}") from None
    os.close(fd)
    os.unlink(probe)


def output_dir(text: str) -> Path:
    """A directory the command writes into (``--log DIR``, ``--out DIR``): not an existing
    non-directory, creatable and writable (:func:`_probe`). Creates it."""
    path = Path(text).expanduser()
    if not text:
        raise argparse.ArgumentTypeError("empty path")
    if path.exists() and not path.is_dir():
        raise argparse.ArgumentTypeError(f"{text!r} exists and is not a directory")
    _probe(path, text)
    return path


def output_file(text: str) -> Path:
    """A file the command writes (``--log FILE``, ``--plot PNG``): not a directory, its
    directory creatable and writable (:func:`_probe`), an existing file writable."""
    path = Path(text).expanduser()
    if not text:
        raise argparse.ArgumentTypeError("empty path")
    if path.is_dir():
        raise argparse.ArgumentTypeError(f"{text!r} is a directory")
    if path.exists() and not path.is_file():
        raise argparse.ArgumentTypeError(f"{text!r} exists and is not a regular file")
    _probe(path.parent, text)
    if path.exists() and not os.access(path, os.W_OK):
        raise argparse.ArgumentTypeError(f"{text!r} is not writable")
    return path
