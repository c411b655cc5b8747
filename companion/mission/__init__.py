"""The mission format (``docs/spec/mission-format.md``): from a YAML file to a :class:`Mission`.

:func:`load_mission` (and :func:`parse_mission_text` for text) reads a file safely
(:mod:`companion.mission.yaml_safety`), validates it (:mod:`companion.mission.validation`)
and builds the typed, frozen :class:`Mission` of :mod:`companion.mission.model`
(:mod:`companion.mission.building`); everything wrong with a file is raised at once,
one :class:`Problem` (``file:line: key: message``) per issue of a :class:`MissionError`.
Angles may be safe expressions of ``k`` and ``t`` (:mod:`companion.mission.expressions`).
This is the bottom sub-package of ``companion``: it imports none of the others.
"""

from companion.mission.expressions import (
    Expression,
    ExpressionError,
    compile_expression,
    constant,
)
from companion.mission.loader import (
    LineMap,
    RawMission,
    load_mission,
    load_raw,
    mission_from_raw,
    mission_schema,
    parse_mission_text,
    parse_raw_text,
)
from companion.mission.model import (
    LAWS,
    BoxSpec,
    CylinderSpec,
    Dynamics,
    GeofenceSpec,
    GuidanceSpec,
    Limits,
    LinkSpec,
    MapSpec,
    MeasurementSpec,
    Mission,
    ObstacleSpec,
    PlannerSpec,
    SphereSpec,
    TargetSpec,
    VehicleSpec,
)
from companion.mission.problems import MissionError, Problem, format_key_path

__all__ = [
    "LAWS",
    "BoxSpec",
    "CylinderSpec",
    "Dynamics",
    "Expression",
    "ExpressionError",
    "GeofenceSpec",
    "GuidanceSpec",
    "Limits",
    "LineMap",
    "LinkSpec",
    "MapSpec",
    "MeasurementSpec",
    "Mission",
    "MissionError",
    "ObstacleSpec",
    "PlannerSpec",
    "Problem",
    "RawMission",
    "SphereSpec",
    "TargetSpec",
    "VehicleSpec",
    "compile_expression",
    "constant",
    "format_key_path",
    "load_mission",
    "load_raw",
    "mission_from_raw",
    "mission_schema",
    "parse_mission_text",
    "parse_raw_text",
]
