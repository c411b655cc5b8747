"""Physical bounds of a mission's numbers: no absurd speed, rate, radius or coordinate.

The schema only says "positive"; these bounds (``docs/spec/mission-format.md``,
"Bounds") keep every number in a range where the guidance arithmetic stays finite and
the mission stays physical, so that a ``speed: 1e308`` is refused at load (exit 2,
naming the key) instead of flying into ``NaN`` and ``Infinity`` in the JSON summary.
Each bound is far above any real vehicle, target or sensor (a rifle bullet is about
1000 m/s; the world is at most 1000 km across), so no honest mission meets one.
Infinity stays allowed where the format gives it a meaning ("unlimited": ``M1``,
``M2``, ``max_accel``, ``detection_range``); NaN is refused by the validation before.
"""

from __future__ import annotations

import math
import re
from typing import Any

from companion.mission.problems import Reporter, format_key_path, walk_raw

__all__ = ["MAX_WORLD_M", "PHYSICAL_BOUNDS", "check_physical_bounds"]

MAX_WORLD_M = 1.0e6  # |coordinate|, size, obstacle radius: 1000 km

_V = r"vehicles\[\d+\]\."
_WORLD = "m (the world is at most 1000 km across)"

# (key path regex, bound on |value|, unit and reason)
PHYSICAL_BOUNDS: tuple[tuple[str, float, str], ...] = (
    (_V + r"speed", 1000.0, "m/s"),
    (_V + r"limits\.v_(?:min|max)", 1000.0, "m/s"),
    (_V + r"limits\.M[12]", 100.0, "rad/s"),
    (_V + r"dynamics\.max_accel", 1000.0, "m/s^2 (100 g)"),
    (_V + r"dynamics\.time_constant", 60.0, "s"),
    (_V + r"radius", 100.0, "m"),
    (_V + r"guidance\.N", 100.0, "(navigation constants are 2 to 6)"),
    (_V + r"position\[\d\]", MAX_WORLD_M, _WORLD),
    (r"target\.speed", 1000.0, "m/s"),
    (r"target\.position\[\d\]", MAX_WORLD_M, _WORLD),
    (r"target\.waypoints\[\d+\]\[\d\]", MAX_WORLD_M, _WORLD),
    (r"target\.measurement\.rate_hz", 1000.0, "Hz"),
    (r"target\.measurement\.position_sigma", 10000.0, "m"),
    (r"target\.measurement\.velocity_sigma", 1000.0, "m/s"),
    (r"target\.measurement\.dropouts\[\d+\]\[\d\]", 1.0e7, "s"),
    (r"capture_radius", 1000.0, "m"),
    (r"max_time", 1.0e7, "s"),
    (r"sample_time", 60.0, "s"),
    (r"obstacles\[\d+\]\.\w+\.(?:center|size)\[\d\]", MAX_WORLD_M, _WORLD),
    (r"obstacles\[\d+\]\.\w+\.(?:radius|height)", MAX_WORLD_M, _WORLD),
    (r"map\.resolution", 100.0, "m"),
    (r"map\.bounds\[\d\]\[\d\]", MAX_WORLD_M, _WORLD),
    (r"map\.safety_margin", 100.0, "m"),
    (r"map\.detection_range", 10000.0, "m"),
    (r"map\.planner\.replan_hz", 100.0, "Hz"),
    (r"map\.planner\.lookahead_s", 60.0, "s"),
    (r"map\.planner\.min_cell", 100.0, "m"),
    (r"map\.planner\.horizon", 3600.0, "s"),
    (r"geofence\.bounds\[\d\]\[\d\]", MAX_WORLD_M, _WORLD),
    (r"link\.origin\[2\]", 100000.0, "m"),
    (r"link\.setpoint_rate_hz", 1000.0, "Hz"),
    (r"link\.target_timeout", 3600.0, "s"),
    (r"link\.target_lost_grace", 3600.0, "s"),
)
# one alternation, one match per number: capturing group i + 1 is entry i of the table
# (the table's own groups are non-capturing)
_ANY = re.compile("|".join(f"({p})" for p, _, _ in PHYSICAL_BOUNDS))


def _number(x: Any) -> bool:
    return isinstance(x, int | float) and not isinstance(x, bool)


def check_physical_bounds(raw: dict[str, Any], report: Reporter) -> None:
    """Report every number of ``raw`` whose magnitude is past its :data:`PHYSICAL_BOUNDS`
    entry (infinity is left to the finiteness check, which knows where it is allowed)."""
    for parts, value in walk_raw(raw, []):
        if not _number(value) or (isinstance(value, float) and not math.isfinite(value)):
            continue
        match = _ANY.fullmatch(format_key_path(parts))
        if match is None or match.lastindex is None:
            continue
        _, bound, unit = PHYSICAL_BOUNDS[match.lastindex - 1]
        if abs(value) > bound:
            huge = isinstance(value, int) and abs(value) > 10**300  # no float for it
            shown = "a huge number" if huge else f"{float(value):.3g}"
            report(parts, f"must be at most {bound:g} {unit} in magnitude (got {shown})")
