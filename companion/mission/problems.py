"""What is wrong with a mission file, and where: problems, key paths, line lookup.

Every stage of the loader (``docs/spec/mission-format.md``: YAML reading in
:mod:`companion.mission.yaml_safety`, validation in :mod:`companion.mission.validation`)
collects its findings in a :class:`Reporter` rather than raising at the first one, so
that a :class:`MissionError` lists everything wrong with a file at once, one
``file:line: key.path: message`` per :class:`Problem`.

Key paths are written as in the mission format: ``vehicles[0].limits.M1``; the
:data:`LineMap` of a parsed file maps each such path to its 1-based YAML line.
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from typing import Any

__all__ = [
    "KeyParts",
    "LineMap",
    "MissionError",
    "Problem",
    "RawMission",
    "Reporter",
    "format_key_path",
    "walk_raw",
]

KeyParts = Sequence[str | int]
RawMission = dict[str, Any]
LineMap = dict[str, int]


@dataclass(frozen=True)
class Problem:
    """One thing wrong with a mission file."""

    file: str
    key_path: str  # e.g. ``vehicles[0].limits.M1``; ``(root)``, ``(file)`` or ``(yaml)``
    line: int | None  # 1-based YAML line, when known
    message: str

    def __str__(self) -> str:
        where = self.file if self.line is None else f"{self.file}:{self.line}"
        return f"{where}: {self.key_path}: {self.message}"


class MissionError(Exception):
    """An invalid mission; ``problems`` lists every issue found."""

    def __init__(self, problems: Sequence[Problem]) -> None:
        self.problems: list[Problem] = list(problems)
        super().__init__(str(self))

    def __str__(self) -> str:
        return "\n".join(str(p) for p in self.problems)

    def __reduce__(self) -> tuple[type[MissionError], tuple[list[Problem]]]:
        return (type(self), (self.problems,))


def format_key_path(parts: KeyParts) -> str:
    """``["vehicles", 0, "limits", "M1"]`` -> ``"vehicles[0].limits.M1"``."""
    out = ""
    for part in parts:
        if isinstance(part, int):
            out += f"[{part}]"
        else:
            out += f".{part}" if out else str(part)
    return out or "(root)"


def walk_raw(value: Any, parts: list[str | int]) -> Iterator[tuple[list[str | int], Any]]:
    """Every value of a raw mission with its key path, parents before children."""
    yield parts, value
    if isinstance(value, dict):
        for k, v in value.items():
            yield from walk_raw(v, [*parts, k])
    elif isinstance(value, list):
        for i, v in enumerate(value):
            yield from walk_raw(v, [*parts, i])


class Reporter:
    """Collects problems and finds the line of a key path (or of its nearest parent)."""

    def __init__(self, file: str, lines: LineMap) -> None:
        self.file = file
        self.lines = lines
        self.problems: list[Problem] = []
        self._seen: set[Problem] = set()

    def line_of(self, parts: KeyParts) -> int | None:
        for n in range(len(parts), -1, -1):
            line = self.lines.get(format_key_path(parts[:n]))
            if line is not None:
                return line
        return None

    def __call__(self, parts: KeyParts, message: str, line: int | None = None) -> None:
        where = self.line_of(parts) if line is None else line
        problem = Problem(self.file, format_key_path(parts), where, message)
        if problem not in self._seen:
            self._seen.add(problem)
            self.problems.append(problem)

    def sorted(self) -> list[Problem]:
        """Problems in file order (stable); those without a line last."""
        return sorted(self.problems, key=lambda p: (p.line is None, p.line or 0))
