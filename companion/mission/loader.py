"""Load, validate and convert a mission file (``docs/spec/mission-format.md``).

The entry points of the mission format, over the stages of the ``mission`` sub-package:

1. :mod:`companion.mission.yaml_safety` reads the YAML safely (size and depth caps,
   no aliases or merge keys) into a raw mapping and the line of every key path;
2. :mod:`companion.mission.validation` checks it against the JSON Schema and the
   rules the schema cannot express;
3. :mod:`companion.mission.building` turns it into the typed :class:`Mission` of
   :mod:`companion.mission.model`;
4. :mod:`companion.mission.feasibility` proves the built mission can be flown: the
   map file parsed, the :mod:`companion.mission.budget` within its bounds, every
   angle expression finite over the flight, no start inside an obstacle; and fills
   in :attr:`Mission.warnings` (a signing key in a file others can read).

Errors are collected, not raised one at a time: everything wrong with a file is
reported at once as a :class:`MissionError` holding one :class:`Problem` per issue
(file, key path such as ``vehicles[0].limits.M1``, YAML line, short message;
:mod:`companion.mission.problems`).

Later code may change the raw dictionary before it is validated (CLI overrides):
``raw, lines = load_raw(path)``, edit ``raw``, then ``mission_from_raw(raw, lines, ...)``.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

from companion.mission.building import build_mission
from companion.mission.feasibility import check_flight
from companion.mission.model import Mission
from companion.mission.problems import (
    KeyParts,
    LineMap,
    MissionError,
    Problem,
    RawMission,
    Reporter,
    format_key_path,
)
from companion.mission.validation import MAX_STEPS, mission_schema, validate_raw
from companion.mission.yaml_safety import MAX_DEPTH, MAX_FILE_BYTES, load_raw, parse_raw_text

__all__ = [
    "MAX_DEPTH",
    "MAX_FILE_BYTES",
    "MAX_STEPS",
    "KeyParts",
    "LineMap",
    "MissionError",
    "Problem",
    "RawMission",
    "format_key_path",
    "load_mission",
    "load_raw",
    "mission_from_raw",
    "mission_schema",
    "parse_mission_text",
    "parse_raw_text",
]


def mission_from_raw(
    raw: dict[str, Any],
    lines: LineMap,
    file: str,
    base_dir: Path | None,
    *,
    source: Path | None = None,
) -> Mission:
    """Validate a raw mission dict (from :func:`load_raw`, maybe overridden) and build it.

    ``lines`` maps key paths to 1-based YAML lines (missing entries are fine: the line
    of the nearest parent is used, or none). Raises :class:`MissionError`.
    """
    report = Reporter(file, lines)
    if not isinstance(raw, dict):
        report([], "the top level must be a mapping of keys (name:, vehicles:, target:...)")
        raise MissionError(report.sorted())
    validate_raw(raw, report, base_dir)
    if report.problems:
        raise MissionError(report.sorted())
    mission = build_mission(raw, base_dir, source)
    warnings = check_flight(mission, report)
    if report.problems:
        raise MissionError(report.sorted())
    return dataclasses.replace(mission, warnings=warnings) if warnings else mission


def parse_mission_text(text: str, file: str = "<string>", base_dir: Path | None = None) -> Mission:
    """Parse and validate a mission given as YAML text (``map.file`` is relative to base_dir)."""
    raw, lines = parse_raw_text(text, file)
    return mission_from_raw(raw, lines, file, base_dir)


def load_mission(path: str | Path) -> Mission:
    """Read, validate and convert a mission file; raises :class:`MissionError`."""
    p = Path(path)
    raw, lines = load_raw(p)
    return mission_from_raw(raw, lines, str(path), p.absolute().parent, source=p)
