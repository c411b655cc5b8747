"""What every ``parnav`` subcommand shares: exit codes, bad-input reporting, the parser.

Exit status (``docs/spec/cli.md``): 0 done, 2 bad input (one line per problem on stderr,
no traceback), 1 runtime failure.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any, NoReturn

import numpy as np

from companion.mission.loader import MissionError, load_mission
from companion.mission.model import Mission

__all__ = ["EXIT_BAD_INPUT", "EXIT_OK", "EXIT_RUNTIME", "BadInput", "Parser", "finite_or_null",
           "json_text", "load_checked"]

EXIT_OK, EXIT_RUNTIME, EXIT_BAD_INPUT = 0, 1, 2


class BadInput(Exception):
    """Reported as one line per problem on stderr, exit 2."""

    def __init__(self, lines: Sequence[str]) -> None:
        super().__init__("\n".join(lines))
        self.lines = list(lines)


class Parser(argparse.ArgumentParser):
    """argparse with exit 2 and a ``parnav: error:`` line for a bad flag."""

    def error(self, message: str) -> NoReturn:  # argparse's own exit code is 2 as well
        self.print_usage(sys.stderr)
        print(f"parnav: error: {message}", file=sys.stderr)
        raise SystemExit(EXIT_BAD_INPUT)


def finite_or_null(obj: object) -> object:
    """``obj`` with every non-finite float (NaN, +-inf) replaced by ``None``.

    Recurses through mappings, lists, tuples, numpy scalars and numpy arrays (arrays become
    lists); other objects are returned unchanged, so ``json.dumps`` still refuses what it
    cannot encode.
    """
    if isinstance(obj, bool) or obj is None or isinstance(obj, (str, int)):
        return obj
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, np.ndarray):
        return finite_or_null(obj.tolist())
    if isinstance(obj, np.generic):
        return finite_or_null(obj.item())
    if isinstance(obj, Mapping):
        return {key: finite_or_null(value) for key, value in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [finite_or_null(value) for value in obj]
    return obj


def json_text(obj: object, **kw: Any) -> str:
    """Strict JSON for every ``--json`` output: non-finite floats become ``null``.

    ``json.dumps`` would write ``NaN``/``Infinity``, which is not JSON (RFC 8259); the value is
    cleaned by :func:`finite_or_null` and dumped with ``allow_nan=False`` (so anything left is a
    ``ValueError``, never invalid output). ``kw`` goes to ``json.dumps``.
    """
    kw.pop("allow_nan", None)
    return json.dumps(finite_or_null(obj), allow_nan=False, **kw)


def load_checked(path: Path, *, strict: bool = False) -> Mission:
    """The mission at ``path``, or :class:`BadInput` with one line per problem.

    Each of the mission's warnings (:attr:`Mission.warnings`, e.g. a signing key in a file
    others can read) is printed on stderr as ``warning: ...``; with ``strict`` (``--strict``)
    a mission with warnings is bad input (exit 2)."""
    try:
        mission = load_mission(path)
    except MissionError as exc:
        raise BadInput([str(p) for p in exc.problems]) from None
    for warning in mission.warnings:
        print(f"warning: {warning}", file=sys.stderr)
    if strict and mission.warnings:
        n = len(mission.warnings)
        raise BadInput([f"{path}: --strict: refused for the {n} warning{'s' * (n > 1)} above"])
    return mission
