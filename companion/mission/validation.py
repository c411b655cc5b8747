"""Validation of a raw mission mapping: the JSON Schema, then the checks it cannot express.

:func:`validate_raw` reports every problem of a raw mission (from
:mod:`companion.mission.yaml_safety`, maybe changed by CLI overrides) to a
:class:`~companion.mission.problems.Reporter`, as short messages that never echo a
value that may be a secret. The schema is ``companion/schemas/mission.schema.json``
(``docs/spec/mission-format.md``); the checks beyond it are finiteness, physical
bounds (:mod:`companion.mission.bounds`), the step budget (:data:`MAX_STEPS`, from
:mod:`companion.mission.budget`), speed limits, angle expressions, unique vehicle names,
waypoints against a heading, dropout intervals, bounds, ``map.file`` and the signing
key.
"""

from __future__ import annotations

import difflib
import json
import math
import re
from functools import lru_cache
from importlib import resources
from pathlib import Path
from typing import Any, TypeGuard

import jsonschema

from companion.mission.bounds import check_physical_bounds
from companion.mission.budget import MAX_STEPS
from companion.mission.expressions import Expression, ExpressionError, compile_expression, constant
from companion.mission.problems import Reporter, format_key_path, walk_raw

__all__ = [
    "DEFAULT_V_MIN",
    "HEX_KEY",
    "MAX_STEPS",
    "is_number",
    "mission_schema",
    "resolve_file",
    "validate_raw",
]

DEFAULT_V_MIN = 0.1
HEX_KEY = re.compile(r"[0-9a-fA-F]{64}")
_MAX_INT = 10**300  # larger integers cannot become floats

# Keys where +inf is a meaningful value ("unlimited"); NaN is never accepted.
_INF_OK = ("limits.M1", "limits.M2", "dynamics.max_accel", "map.detection_range")

_TYPE_NAMES = {
    "object": "a mapping",
    "array": "a list",
    "string": "a string",
    "number": "a number",
    "integer": "an integer",
    "boolean": "true or false",
    "null": "null",
}


@lru_cache(maxsize=1)
def mission_schema() -> dict[str, Any]:
    """The JSON Schema of the mission format (``companion/schemas/mission.schema.json``)."""
    text = resources.files("companion").joinpath("schemas/mission.schema.json").read_text("utf-8")
    schema: dict[str, Any] = json.loads(text)
    return schema


@lru_cache(maxsize=1)
def _validator() -> jsonschema.Draft202012Validator:
    return jsonschema.Draft202012Validator(mission_schema())


# --------------------------------------------------------------------- value helpers


def _kind(value: Any) -> str:
    if value is None:
        return "null (empty)"
    if isinstance(value, bool):
        return "true/false"
    if isinstance(value, int):
        return "an integer"
    if isinstance(value, float):
        return "a number"
    if isinstance(value, str):
        return "a string"
    if isinstance(value, list):
        return "a list"
    if isinstance(value, dict):
        return "a mapping"
    return type(value).__name__


def is_number(x: Any) -> TypeGuard[int | float]:
    """An int or a float, not a bool."""
    return isinstance(x, int | float) and not isinstance(x, bool)


def _finite(x: Any) -> TypeGuard[int | float]:
    """A number that converts to a finite float."""
    if isinstance(x, float):
        return math.isfinite(x)
    return is_number(x) and abs(x) <= _MAX_INT


def _g(x: Any) -> str:
    """A number for a message (short; never fails on huge integers)."""
    try:
        return f"{x:g}"
    except (OverflowError, TypeError, ValueError):
        return "a huge number" if isinstance(x, int) else "?"


def _as_dict(value: Any) -> dict[str, Any]:
    return value if isinstance(value, dict) else {}


def resolve_file(file: str, base_dir: Path | None) -> Path:
    """A file named in the mission, relative to ``base_dir`` (default: the working directory)."""
    return (Path(base_dir) if base_dir is not None else Path.cwd()) / file


# ------------------------------------------------------------------------ the schema


def _schema_problems(raw: Any, report: Reporter) -> None:
    """Translate every JSON Schema error into a short problem."""
    for err in _validator().iter_errors(raw):
        parts: list[str | int] = list(err.absolute_path)
        schema = err.schema if isinstance(err.schema, dict) else {}
        custom = schema.get("x-error")
        kind, inst, val = err.validator, err.instance, err.validator_value
        if kind == "additionalProperties" and isinstance(inst, dict):
            allowed = list(schema.get("properties", {}))
            for key in inst:
                if key in allowed:
                    continue
                close = difflib.get_close_matches(str(key), allowed, n=1)
                hint = f" (did you mean {close[0]!r}?)" if close else ""
                report([*parts, key], f"unknown key {key!r}{hint}")
        elif kind == "required" and isinstance(inst, dict):
            for key in val:
                if key not in inst:
                    report([*parts, key], "required key missing")
        elif kind == "type":
            if custom:
                report(parts, f"{custom} (got {_kind(inst)})")
            else:
                types = [val] if isinstance(val, str) else list(val)
                wanted = " or ".join(_TYPE_NAMES.get(t, t) for t in types)
                report(parts, f"must be {wanted} (got {_kind(inst)})")
        elif kind in ("minItems", "maxItems", "minProperties", "maxProperties"):
            if kind == "maxProperties" and isinstance(inst, dict):
                got = ", ".join(str(k) for k in inst)
                report(parts, f"{custom or 'too many keys'} (got {got})")
            elif custom:
                got = f"{len(inst)} items" if isinstance(inst, list | dict) else _kind(inst)
                report(parts, f"{custom} (got {got})")
            else:
                word = "at least" if kind.startswith("min") else "at most"
                report(parts, f"must have {word} {val} items")
        elif kind == "exclusiveMinimum":
            report(parts, f"must be > {_g(val)} (got {_g(inst)})")
        elif kind == "minimum":
            report(parts, f"must be >= {_g(val)} (got {_g(inst)})")
        elif kind == "maximum":
            report(parts, f"must be <= {_g(val)} (got {_g(inst)})")
        elif kind == "exclusiveMaximum":
            report(parts, f"must be < {_g(val)} (got {_g(inst)})")
        elif kind == "enum":
            choices = ", ".join(dict.fromkeys(str(v) for v in val))
            report(parts, f"must be one of: {choices}")
        elif kind == "minLength":
            report(parts, "must not be empty")
        elif kind == "pattern" and parts and parts[-1] == "signing_key":
            report(parts, "must be 64 hexadecimal characters (32 bytes)")
        else:  # never echo the value: it may be a secret
            report(parts, f"invalid value ({kind})")


# ------------------------------------------------------------- beyond the schema


def _compile_angle(
    value: Any, parts: list[str | int], report: Reporter, *, constant_only: bool = False
) -> Expression | None:
    """Compile a number-or-string angle; report and return None if it is not allowed."""
    if is_number(value):
        return constant(value)
    if not isinstance(value, str):
        return None  # wrong type: reported by the schema
    try:
        expr = compile_expression(value)
    except ExpressionError as exc:
        report(parts, f"invalid expression: {exc}")
        return None
    if constant_only and not expr.is_constant:
        report(parts, "must be a constant (an initial angle cannot depend on k or t)")
        return None
    if expr.is_constant and not math.isfinite(expr.constant_value()):
        report(parts, "expression does not evaluate to a finite number")
        return None
    return expr


def _case_number(value: Any) -> int | None:
    if isinstance(value, bool):
        return None
    if value in (1, 2, 3, 4):
        return int(value)
    if isinstance(value, str) and value in ("1", "2", "3", "4"):
        return int(value)
    return None


def _check_vehicle(v: dict[str, Any], base: list[str | int], report: Reporter) -> None:
    limits = _as_dict(v.get("limits"))
    guidance = _as_dict(v.get("guidance"))
    for key in ("heading", "flight_path_angle"):
        if key in v:
            _compile_angle(v[key], [*base, key], report, constant_only=True)
    for key in ("los_pitch", "los_yaw"):
        if key in guidance:
            _compile_angle(guidance[key], [*base, "guidance", key], report)

    speed = v.get("speed")
    if not _finite(speed):
        return
    if speed < 0 and _case_number(guidance.get("case")) not in (3, 4):
        report([*base, "speed"], "a negative speed needs guidance.case 3 or 4")
    v_min_given, v_max_given = "v_min" in limits, "v_max" in limits
    v_min = limits.get("v_min", DEFAULT_V_MIN)
    v_max = limits.get("v_max", abs(speed))
    if not _finite(v_min) or not _finite(v_max):
        return
    if v_min >= v_max:
        where: str | None
        if v_min_given:
            where = "v_min"
        elif v_max_given:
            where = "v_max"
        else:
            where = None
        note = "" if v_max_given else " (v_max defaults to |speed|)"
        msg = f"v_min >= v_max: v_min ({_g(v_min)}) must be below v_max ({_g(v_max)}){note}"
        report([*base, "limits", where] if where else [*base, "speed"], msg)
    elif abs(speed) > v_max:
        report([*base, "speed"], f"speed above v_max (|speed| = {_g(abs(speed))} > {_g(v_max)})")
    elif abs(speed) < v_min:
        report([*base, "speed"], f"speed below v_min (|speed| = {_g(abs(speed))} < {_g(v_min)})")


def _check_vehicles(vehicles: Any, report: Reporter) -> None:
    """Each vehicle's own checks, and that no two vehicles share a name."""
    if not isinstance(vehicles, list):
        return
    seen: dict[str, int] = {}
    for i, v in enumerate(vehicles):
        if not isinstance(v, dict):
            continue
        _check_vehicle(v, ["vehicles", i], report)
        name = v.get("name")
        if isinstance(name, str):
            if name in seen:
                report(
                    ["vehicles", i, "name"],
                    f"duplicate vehicle name {name!r} (also vehicles[{seen[name]}])",
                )
            else:
                seen[name] = i


def _check_target(target: dict[str, Any], report: Reporter) -> None:
    """The target's angle expressions, waypoints against angles, dropout intervals."""
    for key in ("flight_path_angle", "heading"):
        if key in target:
            _compile_angle(target[key], ["target", key], report)
    waypoints = target.get("waypoints")
    if (
        isinstance(waypoints, list)
        and waypoints
        and ("flight_path_angle" in target or "heading" in target)
    ):
        report(["target", "waypoints"], "waypoints is an alternative to flight_path_angle/heading")
    dropouts = _as_dict(target.get("measurement")).get("dropouts")
    if isinstance(dropouts, list):
        for j, item in enumerate(dropouts):
            if isinstance(item, list) and len(item) == 2 and all(is_number(x) for x in item):
                start, end = item
                if start > end:
                    report(
                        ["target", "measurement", "dropouts", j],
                        f"dropout start ({_g(start)}) is after its end ({_g(end)})",
                    )


def _check_bounds(value: Any, parts: list[str | int], report: Reporter) -> None:
    if not (isinstance(value, list) and len(value) == 2):
        return
    lo, hi = value
    if not (isinstance(lo, list) and isinstance(hi, list) and len(lo) == len(hi) == 3):
        return
    for axis, a, b in zip("xyz", lo, hi, strict=True):
        if is_number(a) and is_number(b) and a >= b:
            report(parts, f"min must be below max on every axis ({axis}: {_g(a)} >= {_g(b)})")


MIN_CELL_DIVISOR = 64  # map.planner.min_cell >= map.resolution / 64 (free-space cell count)


def _check_planner(map_raw: dict[str, Any], report: Reporter) -> None:
    """``map.planner.min_cell`` between ``map.resolution / 64`` and ``map.resolution``:
    finer than the map's own cells is what it is for (the inflated obstacles' rounded
    edges), but each halving can multiply the free-space octree's boundary cells by
    four (its build time and memory), so the ratio is bounded."""
    planner = _as_dict(map_raw.get("planner"))
    min_cell, resolution = planner.get("min_cell"), map_raw.get("resolution", 1.0)
    if not (is_number(min_cell) and is_number(resolution) and _finite(min_cell)
            and _finite(resolution) and min_cell > 0 and resolution > 0):
        return
    if min_cell > resolution:
        report(["map", "planner", "min_cell"],
               f"must be at most map.resolution ({_g(resolution)}), got {_g(min_cell)}")
    elif min_cell < resolution / MIN_CELL_DIVISOR:
        report(["map", "planner", "min_cell"],
               f"must be at least map.resolution / {MIN_CELL_DIVISOR} "
               f"({_g(resolution / MIN_CELL_DIVISOR)}), got {_g(min_cell)}")


def _check_numbers(raw: dict[str, Any], report: Reporter) -> None:
    """No NaN, no infinity but where it means "unlimited", no integer too large for a
    float, nothing past its physical bound (:mod:`companion.mission.bounds`); at most
    :data:`MAX_STEPS` steps of ``sample_time`` in ``max_time``."""
    for parts, value in walk_raw(raw, []):
        if isinstance(value, float) and not math.isfinite(value):
            path = format_key_path(parts)
            if math.isnan(value) or not (value > 0 and path.endswith(_INF_OK)):
                report(parts, "must be a finite number")
        elif is_number(value) and not _finite(value):
            report(parts, "number is too large")
    check_physical_bounds(raw, report)

    sample_time, max_time = raw.get("sample_time", 0.05), raw.get("max_time", 300.0)
    if _finite(sample_time) and _finite(max_time) and sample_time > 0 and max_time > 0:
        steps = max_time / sample_time
        if math.isfinite(steps) and steps > MAX_STEPS:
            report(
                ["sample_time"],
                f"max_time / sample_time is {steps:.3g} steps; at most {MAX_STEPS:,} are allowed",
            )


def _semantic_problems(raw: dict[str, Any], report: Reporter, base_dir: Path | None) -> None:
    """Checks the schema cannot express."""
    _check_numbers(raw, report)
    _check_vehicles(raw.get("vehicles"), report)
    _check_target(_as_dict(raw.get("target")), report)

    for section in ("map", "geofence"):
        if "bounds" in _as_dict(raw.get(section)):
            _check_bounds(raw[section]["bounds"], [section, "bounds"], report)

    _check_planner(_as_dict(raw.get("map")), report)

    map_file = _as_dict(raw.get("map")).get("file")
    if isinstance(map_file, str) and map_file:
        resolved = resolve_file(map_file, base_dir)
        if not resolved.is_file():
            report(["map", "file"], f"file not found: {map_file}")

    signing_key = _as_dict(raw.get("link")).get("signing_key")
    if isinstance(signing_key, str) and not HEX_KEY.fullmatch(signing_key):
        report(["link", "signing_key"], "must be 64 hexadecimal characters (32 bytes)")


def validate_raw(raw: dict[str, Any], report: Reporter, base_dir: Path | None) -> None:
    """Report every problem of ``raw``: the schema's first, then the semantic checks
    (``map.file`` is looked up relative to ``base_dir``)."""
    _schema_problems(raw, report)
    _semantic_problems(raw, report, base_dir)
