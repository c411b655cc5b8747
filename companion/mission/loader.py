"""Load, validate and convert a mission file (``docs/spec/mission-format.md``).

Errors are collected, not raised one at a time: everything wrong with a file is
reported at once as a :class:`MissionError` holding one :class:`Problem` per issue
(file, key path such as ``vehicles[0].limits.M1``, YAML line, short message).

YAML is read with a hardened :class:`yaml.SafeLoader`: the node tree is composed
and turned into Python values here, so that every key path keeps its line number,
duplicate keys are caught, and aliases / merge keys (the "billion laughs" vector)
are refused before anything is expanded. File size and nesting depth are capped.

Later code may change the raw dictionary before it is validated (CLI overrides):
``raw, lines = load_raw(path)``, edit ``raw``, then ``mission_from_raw(raw, lines, ...)``.
"""

from __future__ import annotations

import copy
import difflib
import json
import math
import re
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from functools import lru_cache
from importlib import resources
from pathlib import Path
from typing import Any

import jsonschema
import numpy as np
import yaml

from companion.mission.expressions import Expression, ExpressionError, compile_expression, constant
from companion.mission.model import (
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
    SphereSpec,
    TargetSpec,
    VehicleSpec,
)
from guidance.frames import ned_to_enu

__all__ = [
    "MAX_DEPTH",
    "MAX_FILE_BYTES",
    "MAX_STEPS",
    "MissionError",
    "Problem",
    "format_key_path",
    "load_mission",
    "load_raw",
    "mission_from_raw",
    "mission_schema",
    "parse_mission_text",
    "parse_raw_text",
]

MAX_FILE_BYTES = 1024 * 1024  # 1 MiB
MAX_DEPTH = 32  # nesting levels of mappings / lists
MAX_STEPS = 10_000_000  # max_time / sample_time: guards against runaway engagements

DEFAULT_V_MIN = 0.1
_MAX_INT = 10**300  # larger integers cannot become floats
HEX_KEY = re.compile(r"[0-9a-fA-F]{64}")

# Keys where +inf is a meaningful value ("unlimited"); NaN is never accepted.
_INF_OK = ("limits.M1", "limits.M2", "dynamics.max_accel", "map.detection_range")

KeyParts = Sequence[str | int]
RawMission = dict[str, Any]
LineMap = dict[str, int]


# --------------------------------------------------------------------------- errors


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


class _Reporter:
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


# ----------------------------------------------------------------------------- YAML

_TAG = "tag:yaml.org,2002:"
_SCALAR_TAGS = {_TAG + t for t in ("str", "int", "float", "bool", "null")}


class _AliasNode(yaml.Node):
    """Stands in for ``*alias``: the alias is reported, never expanded."""

    id = "alias"


class _DepthError(Exception):
    def __init__(self, line: int) -> None:
        super().__init__(line)
        self.line = line


class _StrictLoader(yaml.SafeLoader):
    """SafeLoader whose composer refuses to expand aliases and caps nesting depth."""

    def __init__(self, stream: str) -> None:
        super().__init__(stream)
        self._depth = 0

    def compose_node(self, parent: yaml.Node | None, index: Any) -> yaml.Node | None:
        if self.check_event(yaml.AliasEvent):
            event = self.get_event()
            return _AliasNode("alias", event.anchor, event.start_mark, event.end_mark)
        if self._depth >= MAX_DEPTH and self.check_event(
            yaml.MappingStartEvent, yaml.SequenceStartEvent
        ):
            raise _DepthError(self.peek_event().start_mark.line + 1)
        self._depth += 1
        try:
            return super().compose_node(parent, index)
        finally:
            self._depth -= 1


# YAML 1.1 (PyYAML) reads ``1e-3`` and ``1.5e3`` as strings; YAML 1.2 and users read
# them as numbers. Resolve them as floats (on this loader class only).
_StrictLoader.add_implicit_resolver(
    _TAG + "float",
    re.compile(r"^[-+]?(?:[0-9]+(?:\.[0-9]*)?|\.[0-9]+)[eE][-+]?[0-9]+$"),
    list("-+0123456789."),
)


class _Converter:
    """Turns a composed node tree into plain values, recording each key path's line."""

    def __init__(self, loader: _StrictLoader, report: _Reporter) -> None:
        self.loader = loader
        self.report = report
        self.lines = report.lines
        self.aliases: list[tuple[list[str | int], yaml.Node]] = []

    def alias(self, parts: list[str | int], node: yaml.Node) -> None:
        """Remember an alias; only the first one is reported (with the total count)."""
        self.aliases.append((parts, node))

    def finish(self) -> None:
        """Report the aliases seen (once, however many there are)."""
        if self.aliases:
            parts, node = self.aliases[0]
            more = len(self.aliases) - 1
            extra = f"; {more} more in the file" if more else ""
            msg = f"aliases are not allowed (*{node.value}{extra})"
            self.report(parts, msg, line=node.start_mark.line + 1)

    def value(self, node: yaml.Node, parts: list[str | int]) -> Any:
        if isinstance(node, _AliasNode):
            self.alias(parts, node)
            return None
        if isinstance(node, yaml.MappingNode):
            if node.tag != _TAG + "map":
                self.report(parts, f"unsupported YAML tag {node.tag!r}")
                return None
            return self.mapping(node, parts)
        if isinstance(node, yaml.SequenceNode):
            if node.tag != _TAG + "seq":
                self.report(parts, f"unsupported YAML tag {node.tag!r}")
                return None
            out = []
            for i, item in enumerate(node.value):
                self.lines[format_key_path([*parts, i])] = item.start_mark.line + 1
                out.append(self.value(item, [*parts, i]))
            return out
        if node.tag == _TAG + "timestamp":
            return str(node.value)  # a date-like name stays the text it was written as
        if node.tag not in _SCALAR_TAGS:
            self.report(parts, f"unsupported YAML tag {node.tag!r}")
            return None
        try:
            return self.loader.construct_object(node)
        except (ValueError, OverflowError, yaml.YAMLError):
            self.report(parts, "value cannot be read (number too long?)")
            return None

    def mapping(self, node: yaml.MappingNode, parts: list[str | int]) -> dict[str, Any]:
        out: dict[str, Any] = {}
        first_line: dict[str, int] = {}
        for key_node, value_node in node.value:
            key_line = key_node.start_mark.line + 1
            if isinstance(key_node, _AliasNode):
                self.alias(parts, key_node)
                continue
            if key_node.tag == _TAG + "merge":
                self.lines[format_key_path([*parts, "<<"])] = key_line
                self.report([*parts, "<<"], "merge keys (<<) are not allowed")
                continue
            if not isinstance(key_node, yaml.ScalarNode):
                self.report(parts, "keys must be plain names", line=key_line)
                continue
            key = str(key_node.value)
            path = [*parts, key]
            if key in out:
                msg = f"duplicate key {key!r} (first on line {first_line[key]})"
                self.report(path, msg, line=key_line)
                continue
            first_line[key] = key_line
            self.lines[format_key_path(path)] = key_line
            out[key] = self.value(value_node, path)
        return out


def _yaml_problem(file: str, exc: yaml.YAMLError, text: str) -> Problem:
    """A YAML syntax error as one problem; the offending text is never quoted."""
    if isinstance(exc, yaml.MarkedYAMLError):
        mark = exc.problem_mark or exc.context_mark
        line = mark.line + 1 if mark is not None else None
        what = exc.problem or exc.context or "invalid YAML"
        if exc.context and exc.problem:
            what = f"{exc.problem} ({exc.context})"
        return Problem(file, "(yaml)", line, f"YAML syntax error: {what}")
    position = getattr(exc, "position", None)
    if isinstance(position, int):
        line = text.count("\n", 0, position) + 1
        return Problem(file, "(yaml)", line, "the file contains a character YAML does not allow")
    return Problem(file, "(yaml)", None, "YAML syntax error")


def parse_raw_text(text: str, file: str = "<string>") -> tuple[RawMission, LineMap]:
    """Parse YAML ``text`` into ``(raw dict, key path -> line)``; structural checks only."""
    if len(text.encode("utf-8", errors="surrogatepass")) > MAX_FILE_BYTES:
        raise MissionError([Problem(file, "(file)", None, "file is larger than 1 MiB")])
    lines: LineMap = {}
    report = _Reporter(file, lines)
    loader: _StrictLoader | None = None
    try:
        try:
            loader = _StrictLoader(text)
            node = loader.get_single_node()
        except _DepthError as exc:
            msg = f"nesting deeper than {MAX_DEPTH} levels is not allowed"
            raise MissionError([Problem(file, "(yaml)", exc.line, msg)]) from None
        except RecursionError:
            msg = f"nesting deeper than {MAX_DEPTH} levels is not allowed"
            raise MissionError([Problem(file, "(yaml)", None, msg)]) from None
        except yaml.YAMLError as exc:
            raise MissionError([_yaml_problem(file, exc, text)]) from None
        if node is None:
            raise MissionError([Problem(file, "(root)", None, "the mission is empty")])
        lines["(root)"] = node.start_mark.line + 1
        if not isinstance(node, yaml.MappingNode) or isinstance(node, _AliasNode):
            report([], "the top level must be a mapping of keys (name:, vehicles:, target:...)")
            raise MissionError(report.sorted())
        converter = _Converter(loader, report)
        raw = converter.value(node, [])
        converter.finish()
    finally:
        if loader is not None:
            loader.dispose()
    if report.problems:
        raise MissionError(report.sorted())
    return (raw if isinstance(raw, dict) else {}), lines


def _read_text(path: Path, file: str) -> str:
    """The file's text, at most 1 MiB of UTF-8; raises :class:`MissionError`."""
    try:
        with path.open("rb") as f:
            data = f.read(MAX_FILE_BYTES + 1)
    except OSError as exc:
        reason = exc.strerror or type(exc).__name__
        raise MissionError(
            [Problem(file, "(file)", None, f"cannot read the file: {reason}")]
        ) from None
    if len(data) > MAX_FILE_BYTES:
        raise MissionError([Problem(file, "(file)", None, "file is larger than 1 MiB")])
    try:
        return data.decode("utf-8-sig")
    except UnicodeDecodeError:
        raise MissionError([Problem(file, "(file)", None, "file is not UTF-8 text")]) from None


def load_raw(path: str | Path) -> tuple[RawMission, LineMap]:
    """Read and parse a mission file without validating it: ``(raw dict, lines)``."""
    return parse_raw_text(_read_text(Path(path), str(path)), file=str(path))


# ----------------------------------------------------------------------- validation


@lru_cache(maxsize=1)
def mission_schema() -> dict[str, Any]:
    """The JSON Schema of the mission format (``companion/schemas/mission.schema.json``)."""
    text = resources.files("companion").joinpath("schemas/mission.schema.json").read_text("utf-8")
    schema: dict[str, Any] = json.loads(text)
    return schema


@lru_cache(maxsize=1)
def _validator() -> jsonschema.Draft202012Validator:
    return jsonschema.Draft202012Validator(mission_schema())


_TYPE_NAMES = {
    "object": "a mapping",
    "array": "a list",
    "string": "a string",
    "number": "a number",
    "integer": "an integer",
    "boolean": "true or false",
    "null": "null",
}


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


def _is_num(x: Any) -> bool:
    return isinstance(x, int | float) and not isinstance(x, bool)


def _finite(x: Any) -> bool:
    """A number that converts to a finite float."""
    if isinstance(x, float):
        return math.isfinite(x)
    return _is_num(x) and abs(x) <= _MAX_INT


def _g(x: Any) -> str:
    """A number for a message (short; never fails on huge integers)."""
    try:
        return f"{x:g}"
    except (OverflowError, TypeError, ValueError):
        return "a huge number" if isinstance(x, int) else "?"


def _schema_problems(raw: Any, report: _Reporter) -> None:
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


def _walk(value: Any, parts: list[str | int]) -> Iterator[tuple[list[str | int], Any]]:
    yield parts, value
    if isinstance(value, dict):
        for k, v in value.items():
            yield from _walk(v, [*parts, k])
    elif isinstance(value, list):
        for i, v in enumerate(value):
            yield from _walk(v, [*parts, i])


def _compile_angle(
    value: Any, parts: list[str | int], report: _Reporter, *, constant_only: bool = False
) -> Expression | None:
    """Compile a number-or-string angle; report and return None if it is not allowed."""
    if _is_num(value):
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


def _as_dict(value: Any) -> dict[str, Any]:
    return value if isinstance(value, dict) else {}


def _case_number(value: Any) -> int | None:
    if isinstance(value, bool):
        return None
    if value in (1, 2, 3, 4):
        return int(value)
    if isinstance(value, str) and value in ("1", "2", "3", "4"):
        return int(value)
    return None


def _check_vehicle(v: dict[str, Any], base: list[str | int], report: _Reporter) -> None:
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
    if not (_finite(v_min) and _finite(v_max)):
        return
    if v_min >= v_max:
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


def _check_bounds(value: Any, parts: list[str | int], report: _Reporter) -> None:
    if not (isinstance(value, list) and len(value) == 2):
        return
    lo, hi = value
    if not (isinstance(lo, list) and isinstance(hi, list) and len(lo) == len(hi) == 3):
        return
    for axis, a, b in zip("xyz", lo, hi, strict=True):
        if _is_num(a) and _is_num(b) and a >= b:
            report(parts, f"min must be below max on every axis ({axis}: {_g(a)} >= {_g(b)})")


def _semantic_problems(raw: dict[str, Any], report: _Reporter, base_dir: Path | None) -> None:
    """Checks the schema cannot express."""
    for parts, value in _walk(raw, []):
        if isinstance(value, float) and not math.isfinite(value):
            path = format_key_path(parts)
            if math.isnan(value) or not (value > 0 and path.endswith(_INF_OK)):
                report(parts, "must be a finite number")
        elif _is_num(value) and not _finite(value):
            report(parts, "number is too large")

    sample_time, max_time = raw.get("sample_time", 0.05), raw.get("max_time", 300.0)
    if _finite(sample_time) and _finite(max_time) and sample_time > 0 and max_time > 0:
        steps = max_time / sample_time
        if math.isfinite(steps) and steps > MAX_STEPS:
            report(
                ["sample_time"],
                f"max_time / sample_time is {steps:.3g} steps; at most {MAX_STEPS:,} are allowed",
            )

    vehicles = raw.get("vehicles")
    if isinstance(vehicles, list):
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

    target = _as_dict(raw.get("target"))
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
            if isinstance(item, list) and len(item) == 2 and all(_is_num(x) for x in item):
                start, end = item
                if start > end:
                    report(
                        ["target", "measurement", "dropouts", j],
                        f"dropout start ({_g(start)}) is after its end ({_g(end)})",
                    )

    for section in ("map", "geofence"):
        if "bounds" in _as_dict(raw.get(section)):
            _check_bounds(raw[section]["bounds"], [section, "bounds"], report)

    map_file = _as_dict(raw.get("map")).get("file")
    if isinstance(map_file, str) and map_file:
        resolved = _resolve(map_file, base_dir)
        if not resolved.is_file():
            report(["map", "file"], f"file not found: {map_file}")

    key = _as_dict(raw.get("link")).get("signing_key")
    if isinstance(key, str) and not HEX_KEY.fullmatch(key):
        report(["link", "signing_key"], "must be 64 hexadecimal characters (32 bytes)")


def _resolve(file: str, base_dir: Path | None) -> Path:
    return (Path(base_dir) if base_dir is not None else Path.cwd()) / file


# ----------------------------------------------------------------------- conversion


def _frozen(a: np.ndarray) -> np.ndarray:
    a.setflags(write=False)
    return a


class _Builder:
    """Builds the dataclasses from an already validated raw mission."""

    def __init__(self, raw: dict[str, Any], base_dir: Path | None) -> None:
        self.raw = raw
        self.ned = raw.get("frame", "enu") == "ned"
        self.base_dir = base_dir

    def point(self, xyz: Sequence[float]) -> np.ndarray:
        a = np.asarray(xyz, dtype=float).reshape(3)
        if self.ned:
            a = np.asarray(ned_to_enu(a), dtype=float).reshape(3)
        return _frozen(a.copy())

    def size(self, sxyz: Sequence[float]) -> np.ndarray:
        a = np.asarray(sxyz, dtype=float).reshape(3)
        return _frozen(a[[1, 0, 2]].copy() if self.ned else a.copy())

    def bounds(self, b: Sequence[Sequence[float]]) -> np.ndarray:
        corners = np.stack([self.point(b[0]), self.point(b[1])])
        return _frozen(np.stack([corners.min(axis=0), corners.max(axis=0)]))

    def vehicle(self, v: dict[str, Any]) -> VehicleSpec:
        speed = float(v["speed"])
        dyn = v.get("dynamics", {})
        lim = v.get("limits", {})
        gd = v.get("guidance", {})
        max_accel = dyn.get("max_accel")
        case = gd.get("case", "auto")

        def angle(d: dict[str, Any], key: str) -> Expression | None:
            return _angle_value(d[key]) if key in d else None

        heading = angle(v, "heading")
        fpa = angle(v, "flight_path_angle")
        return VehicleSpec(
            name=v["name"],
            position_m=self.point(v["position"]),
            speed_m_s=speed,
            heading_rad=None if heading is None else heading.constant_value(),
            flight_path_angle_rad=None if fpa is None else fpa.constant_value(),
            radius_m=float(v.get("radius", 0.5)),
            dynamics=Dynamics(
                time_constant_s=float(dyn.get("time_constant", 0.0)),
                max_accel_m_s2=None if max_accel is None else float(max_accel),
            ),
            limits=Limits(
                v_min_m_s=float(lim.get("v_min", DEFAULT_V_MIN)),
                v_max_m_s=float(lim.get("v_max", abs(speed))),
                M1_rad_s=float(lim.get("M1", math.inf)),
                M2_rad_s=float(lim.get("M2", math.inf)),
            ),
            guidance=GuidanceSpec(
                law=gd.get("law", "parallel"),
                case=None if case == "auto" else int(case),
                los_pitch=angle(gd, "los_pitch"),
                los_yaw=angle(gd, "los_yaw"),
                N=float(gd.get("N", 3.0)),
                predictive=bool(gd.get("predictive", False)),
            ),
        )

    def target(self, t: dict[str, Any]) -> TargetSpec:
        m = t.get("measurement", {})
        rate = m.get("rate_hz")
        return TargetSpec(
            position_m=self.point(t["position"]),
            speed_m_s=float(t["speed"]),
            flight_path_angle=_angle_value(t.get("flight_path_angle", 0.0)),
            heading=_angle_value(t.get("heading", 0.0)),
            waypoints_m=tuple(self.point(w) for w in t.get("waypoints", [])),
            measurement=MeasurementSpec(
                rate_hz=None if rate is None else float(rate),
                position_sigma_m=float(m.get("position_sigma", 0.0)),
                velocity_sigma_m_s=float(m.get("velocity_sigma", 0.0)),
                dropouts_s=tuple((float(a), float(b)) for a, b in m.get("dropouts", [])),
                seed=int(m.get("seed", 0)),
            ),
        )

    def obstacle(self, o: dict[str, Any]) -> ObstacleSpec:
        [(shape, p)] = o.items()
        if shape == "sphere":
            return SphereSpec(center_m=self.point(p["center"]), radius_m=float(p["radius"]))
        if shape == "box":
            return BoxSpec(center_m=self.point(p["center"]), size_m=self.size(p["size"]))
        return CylinderSpec(
            center_m=self.point(p["center"]),
            radius_m=float(p["radius"]),
            height_m=float(p["height"]),
        )

    def map(self, m: dict[str, Any]) -> MapSpec:
        return MapSpec(
            resolution_m=float(m.get("resolution", 1.0)),
            bounds_m=self.bounds(m["bounds"]) if "bounds" in m else None,
            file=_resolve(m["file"], self.base_dir) if "file" in m else None,
            safety_margin_m=float(m.get("safety_margin", 1.0)),
            detection_range_m=float(m.get("detection_range", 30.0)),
        )

    def link(self, ln: dict[str, Any]) -> LinkSpec:
        d = LinkSpec()
        key = ln.get("signing_key")
        origin = ln.get("origin", d.origin)
        return LinkSpec(
            backend=ln.get("backend", d.backend),
            origin=(float(origin[0]), float(origin[1]), float(origin[2])),
            vehicle_url=ln.get("vehicle", d.vehicle_url),
            target_url=ln.get("target", d.target_url),
            autopilot=ln.get("autopilot", d.autopilot),
            target_system_id=int(ln.get("target_system_id", d.target_system_id)),
            setpoint_rate_hz=float(ln.get("setpoint_rate_hz", d.setpoint_rate_hz)),
            target_timeout_s=float(ln.get("target_timeout", d.target_timeout_s)),
            target_lost_action=ln.get("target_lost_action", d.target_lost_action),
            target_lost_grace_s=float(ln.get("target_lost_grace", d.target_lost_grace_s)),
            signing_key=None if key is None else bytes.fromhex(key),
        )

    def mission(self, source: Path | None) -> Mission:
        r = self.raw
        geofence = r.get("geofence")
        return Mission(
            name=r["name"],
            vehicles=tuple(self.vehicle(v) for v in r["vehicles"]),
            target=self.target(r["target"]),
            frame=r.get("frame", "enu"),
            sample_time_s=float(r.get("sample_time", 0.05)),
            max_time_s=float(r.get("max_time", 300.0)),
            capture_radius_m=float(r.get("capture_radius", 1.0)),
            arrival=r.get("arrival", "independent"),
            obstacles=tuple(self.obstacle(o) for o in r.get("obstacles", [])),
            map=self.map(r["map"]) if "map" in r else None,
            link=self.link(r.get("link", {})),
            geofence=None
            if geofence is None
            else GeofenceSpec(
                bounds_m=self.bounds(geofence["bounds"]), action=geofence.get("action", "hold")
            ),
            source=source,
            given_keys=_given_keys(r),
        )


def _angle_value(value: Any) -> Expression:
    """A validated angle (number or expression text) as an :class:`Expression`."""
    return constant(value) if _is_num(value) else compile_expression(value)


def _given_keys(raw: dict[str, Any]) -> frozenset[str]:
    """Dotted key paths present in ``raw`` (mapping keys only, through lists)."""
    out: set[str] = set()
    for parts, _ in _walk(raw, []):
        if parts and isinstance(parts[-1], str):
            out.add(format_key_path(parts))
    return frozenset(out)


# ----------------------------------------------------------------------- public API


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
    report = _Reporter(file, lines)
    if not isinstance(raw, dict):
        report([], "the top level must be a mapping of keys (name:, vehicles:, target:...)")
        raise MissionError(report.sorted())
    _schema_problems(raw, report)
    _semantic_problems(raw, report, base_dir)
    if report.problems:
        raise MissionError(report.sorted())
    return _Builder(copy.deepcopy(raw), base_dir).mission(source)


def parse_mission_text(text: str, file: str = "<string>", base_dir: Path | None = None) -> Mission:
    """Parse and validate a mission given as YAML text (``map.file`` is relative to base_dir)."""
    raw, lines = parse_raw_text(text, file)
    return mission_from_raw(raw, lines, file, base_dir)


def load_mission(path: str | Path) -> Mission:
    """Read, validate and convert a mission file; raises :class:`MissionError`."""
    p = Path(path)
    raw, lines = load_raw(p)
    return mission_from_raw(raw, lines, str(path), p.absolute().parent, source=p)
