"""Monte Carlo campaigns (``parnav campaign``): key paths, sweeps and the plan.

A campaign flies a mission ``runs`` times with the target measurement noise re-drawn
per run: run ``i`` uses ``target.measurement.seed = seed + i`` (``seed`` defaults to
the mission's own). Optionally over a grid of overrides: every ``--sweep KEY=V1,V2``
adds one axis, and every grid point flies the same ``runs`` seeds (common random
numbers, so grid points differ only by their overrides).

Overrides are applied to the raw YAML mapping and re-validated by the mission loader
(:func:`companion.mission.loader.mission_from_raw`), so an override is checked exactly like
a mission file. Key paths are those of ``docs/spec/mission-format.md``: ``target.speed``,
``vehicles[0].guidance.N``, ``target.position[2]``, ``vehicles[*].limits.M1``;
a path starting with a vehicle key (``guidance.N``, ``limits.v_max``, ``speed``)
is shorthand for ``vehicles[*]...``: every vehicle. Only scalar values are set.

The result of a run depends only on (mission text, overrides, seed): the backends
(``companion.campaign.backends``) fly it wherever they like, with
:func:`companion.campaign.outcome.fly` or the lockstep engine
(:mod:`companion.campaign.lockstep`, the same numbers to round-off, and bit for bit
whatever the chunk). This module has no I/O beyond building missions.
"""

from __future__ import annotations

import copy
import difflib
import hashlib
import itertools
import json
import math
import re
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from companion.campaign.lockstep import batch_reason
from companion.mission.loader import (
    LineMap,
    MissionError,
    RawMission,
    format_key_path,
    load_raw,
    mission_from_raw,
    mission_schema,
    parse_raw_text,
)
from companion.mission.model import Mission

__all__ = ["POINTS_MAX", "RUNS_MAX", "SEED_MAX", "TARGET_MOTION_KEYS", "VEHICLE_KEYS",
           "CampaignInputError", "CampaignPlan", "KeyPart", "PointSpec", "Sweep",
           "expand_key_path", "parse_key_path", "parse_sweep", "plan_campaign",
           "plan_from_file", "set_key_path"]

SEED_MAX = 4_294_967_295  # the mission schema's bound on target.measurement.seed
# the most runs a campaign flies in all (runs x grid points): the plan, the chunks and
# the summary take constant memory whatever the count (docs/campaigns.md), but a
# billion runs is already days of CPU; past it is surely a typo
RUNS_MAX = 1_000_000_000
# the most grid points: every point is built and validated before the first run (a
# fraction of a millisecond to tens of them each) and holds its YAML mapping
POINTS_MAX = 10_000
VEHICLE_KEYS = ("name", "position", "speed", "heading", "flight_path_angle", "radius",
                "dynamics", "limits", "guidance")

KeyPart = str | int  # a mapping key, a list index; "*" only as vehicles[*]


class CampaignInputError(ValueError):
    """Bad campaign input (flag, override, mission): one line per problem, exit 2."""

    def __init__(self, lines: Sequence[str]) -> None:
        super().__init__("\n".join(lines))
        self.lines = list(lines)

    def __reduce__(self) -> tuple[type[CampaignInputError], tuple[list[str]]]:
        return (type(self), (self.lines,))  # crosses process pools and Ray intact


# ----------------------------------------------------------------------- key paths

_PART = re.compile(r"([A-Za-z_][A-Za-z0-9_]*)((?:\[(?:\d+|\*)\])*)")
_INDEX = re.compile(r"\[(\d+|\*)\]")


def parse_key_path(text: str) -> list[KeyPart]:
    """``"vehicles[0].guidance.N"`` -> ``["vehicles", 0, "guidance", "N"]``;
    ``[*]`` stays ``"*"``. Raises ``ValueError`` on a malformed path."""
    if not text:
        raise ValueError("empty key path")
    parts: list[KeyPart] = []
    for piece in text.split("."):
        m = _PART.fullmatch(piece)
        if m is None:
            raise ValueError(f"malformed key path {text!r}")
        parts.append(m.group(1))
        for idx in _INDEX.findall(m.group(2)):
            parts.append("*" if idx == "*" else int(idx))
    return parts


def _resolve(schema: dict[str, Any], node: dict[str, Any]) -> dict[str, Any]:
    while "$ref" in node:
        ref = node["$ref"]
        assert ref.startswith("#/$defs/"), ref
        node = schema["$defs"][ref.removeprefix("#/$defs/")]
    return node


def _schema_leaf(parts: Sequence[KeyPart]) -> str | None:
    """Walk the mission schema along ``parts``: None if the path names a scalar of the
    format, else why not (unknown key, index into a mapping, a mapping or a list)."""
    schema = mission_schema()
    node = schema
    for n, part in enumerate(parts):
        node = _resolve(schema, node)
        here = format_key_path([("[*]" if p == "*" else p) for p in parts[:n]]) \
            if n else "(root)"
        if isinstance(part, str) and part != "*":
            props = node.get("properties")
            if node.get("type") != "object" or props is None:
                return f"{here} has no key {part!r}"
            if part not in props:
                close = difflib.get_close_matches(part, list(props), n=1)
                hint = f" (did you mean {close[0]!r}?)" if close else ""
                return f"unknown key {part!r}{hint}"
            node = props[part]
        else:
            if node.get("type") != "array":
                return f"{here} is not a list"
            prefix = node.get("prefixItems")
            if prefix is not None and isinstance(part, int) and part < len(prefix):
                node = prefix[part]
            elif "items" in node:
                node = node["items"]
            else:
                return f"{here} has no item {part}"
    node = _resolve(schema, node)
    types = node.get("type")
    types = [types] if isinstance(types, str) else list(types or [])
    if "object" in types:
        return "is a mapping; overrides set scalar values (name a key inside it)"
    if "array" in types:
        return "is a list; overrides set scalar values (name an item, e.g. [0])"
    return None


def expand_key_path(text: str) -> list[KeyPart]:
    """The canonical key path of an override (shorthand expanded); ``ValueError`` with
    the reason when it is not a scalar key of the mission format."""
    parts = parse_key_path(text)
    if (isinstance(parts[0], str) and parts[0] in VEHICLE_KEYS
            and parts[0] not in mission_schema()["properties"]):
        parts = ["vehicles", "*", *parts]
    if "*" in parts and parts[:2] != ["vehicles", "*"]:
        raise ValueError("[*] is only allowed as vehicles[*]")
    why = _schema_leaf(parts)
    if why is not None:
        raise ValueError(why)
    return parts


def set_key_path(raw: RawMission, parts: Sequence[KeyPart], value: Any) -> list[str]:
    """Set ``value`` at ``parts`` in ``raw`` (in place), creating missing mappings;
    ``vehicles[*]`` sets it on every vehicle. Returns the concrete paths set.
    Raises ``ValueError`` when a list index does not exist or a parent is no mapping."""
    if list(parts[:2]) == ["vehicles", "*"]:
        vehicles = raw.get("vehicles")
        if not isinstance(vehicles, list) or not vehicles:
            raise ValueError("the mission has no vehicles list")
        out: list[str] = []
        for i in range(len(vehicles)):
            out += set_key_path(raw, ["vehicles", i, *parts[2:]], value)
        return out
    node: Any = raw
    for n, part in enumerate(parts[:-1]):
        nxt = parts[n + 1]
        where = format_key_path(list(parts[: n + 1]))
        if isinstance(part, int):
            if not isinstance(node, list) or part >= len(node):
                size = len(node) if isinstance(node, list) else 0
                raise ValueError(f"{where}: no such item (the list has {size})")
            child = node[part]
        else:
            if not isinstance(node, dict):
                raise ValueError(f"{where}: the parent is not a mapping")
            if part not in node or node[part] is None:
                if isinstance(nxt, int):
                    raise ValueError(f"{where}: not in the mission (cannot index it)")
                node[part] = {}
            child = node[part]
        node = child
    last = parts[-1]
    where = format_key_path(list(parts))
    if isinstance(last, int):
        if not isinstance(node, list) or last >= len(node):
            size = len(node) if isinstance(node, list) else 0
            raise ValueError(f"{where}: no such item (the list has {size})")
        node[last] = value
    else:
        if not isinstance(node, dict):
            raise ValueError(f"{where}: the parent is not a mapping")
        node[last] = value
    return [where]


# ------------------------------------------------------------------------- sweeps


@dataclass(frozen=True)
class Sweep:
    """One grid axis: ``key`` (as written) at each of ``values`` (YAML scalars)."""

    key: str
    parts: tuple[KeyPart, ...]
    values: tuple[Any, ...]


def _split_values(text: str) -> list[str]:
    """Split on commas outside parentheses (``min(a, b)`` stays one expression)."""
    out: list[str] = []
    cur: list[str] = []
    depth = 0
    for ch in text:
        if ch == "," and depth == 0:
            out.append("".join(cur))
            cur = []
            continue
        depth += (ch == "(") - (ch == ")")
        cur.append(ch)
    out.append("".join(cur))
    return [s.strip() for s in out]


def _scalar(text: str, key: str) -> Any:
    """A value as YAML would read it in a mission file (``10`` int, ``1e-3`` float,
    ``pi/3`` a string, ``true`` a bool)."""
    if not text or "\n" in text or "\r" in text:
        raise ValueError("empty value" if not text else "a value must be on one line")
    try:
        raw, _ = parse_raw_text(f"v: {text}\n", file=f"--sweep {key}")
    except MissionError as exc:
        raise ValueError(f"value {text!r} cannot be read: {exc.problems[0].message}") from None
    if list(raw) != ["v"] or isinstance(raw["v"], dict | list):
        raise ValueError(f"value {text!r} is not a scalar")
    return raw["v"]


def parse_sweep(text: str) -> Sweep:
    """``"guidance.N=2,3,4"`` -> :class:`Sweep`; ``CampaignInputError`` naming the key."""
    key, sep, values = text.partition("=")
    key = key.strip()
    if not sep:
        raise CampaignInputError([f"--sweep {text}: expected KEY=VALUE[,VALUE...]"])
    try:
        parts = expand_key_path(key)
    except ValueError as exc:
        raise CampaignInputError([f"--sweep {key}: {exc}"]) from None
    parsed = []
    for v in _split_values(values):
        try:
            parsed.append(_scalar(v, key))
        except ValueError as exc:
            raise CampaignInputError([f"--sweep {key}: {exc}"]) from None
    if len(set(map(repr, parsed))) != len(parsed):
        raise CampaignInputError([f"--sweep {key}: a value is repeated"])
    return Sweep(key, tuple(parts), tuple(parsed))


# ----------------------------------------------------------------------- the plan


@dataclass(frozen=True)
class PointSpec:
    """One grid point: everything a worker needs to rebuild its mission (picklable;
    a built :class:`Mission` holds compiled expressions and is not)."""

    index: int
    overrides: tuple[tuple[str, Any], ...]  # (key as written, value), in sweep order
    raw: RawMission
    file: str
    base_dir: Path | None
    noise_free: bool  # no measurement noise: every seed flies the same engagement
    fingerprint: str  # of (raw, base_dir): workers cache the built mission under it
    # why the lockstep engine (companion.campaign.lockstep) cannot fly this point; None: it can
    lockstep_reason: str | None
    # points with the same group (all but the target's motion and the seed are equal)
    # fly in one lockstep batch; None where the engine cannot fly the point
    lockstep_group: str | None = None

    def mission(self) -> Mission:
        return mission_from_raw(copy.deepcopy(self.raw), {}, self.file, self.base_dir)


@dataclass(frozen=True)
class CampaignPlan:
    mission_name: str
    runs: int
    seed: int  # run i flies seed + i
    points: tuple[PointSpec, ...]
    vehicles: tuple[str, ...]
    swept: bool = False

    @property
    def total_runs(self) -> int:
        return self.runs * len(self.points)


def _point_problems(exc: MissionError, file: str,
                    overrides: Sequence[tuple[str, Any]]) -> list[str]:
    note = ", ".join(f"--sweep {k}={v}" for k, v in overrides)
    return [f"{file}: {p.key_path}: {p.message} (with {note})" for p in exc.problems]


def plan_campaign(raw: RawMission, lines: LineMap, file: str, base_dir: Path | None,
                  runs: int, seed: int | None = None,
                  sweeps: Sequence[Sweep] = ()) -> CampaignPlan:
    """Validate the mission and every grid point; ``CampaignInputError`` lists every
    problem (the mission's own as ``file:line: key: message``)."""
    try:
        base = mission_from_raw(copy.deepcopy(raw), lines, file, base_dir)
    except MissionError as exc:
        raise CampaignInputError([str(p) for p in exc.problems]) from None
    if runs < 1:
        raise CampaignInputError(["--runs: must be at least 1"])
    grid_size = math.prod(len(s.values) for s in sweeps)
    if grid_size > POINTS_MAX:
        raise CampaignInputError([f"--sweep: {grid_size} grid points; at most {POINTS_MAX}"])
    if runs * grid_size > RUNS_MAX:
        raise CampaignInputError([
            f"--runs: {runs} runs x {grid_size} grid points = {runs * grid_size} runs; "
            f"at most {RUNS_MAX} in all"])
    seeded = [s.key for s in sweeps if list(s.parts) == ["target", "measurement", "seed"]]
    if seeded:
        raise CampaignInputError([f"--sweep {seeded[0]}: runs draw seeds seed + i; "
                                  "use --seed to choose the first"])
    seen = [s.parts for s in sweeps]
    dupes = [s.key for n, s in enumerate(sweeps) if s.parts in seen[:n]]
    if dupes:
        raise CampaignInputError([f"--sweep {k}: the same key is swept twice" for k in dupes])
    base_seed = base.target.measurement.seed if seed is None else seed
    if base_seed < 0 or base_seed + runs - 1 > SEED_MAX:
        raise CampaignInputError([
            f"{file}: target.measurement.seed: seed + runs - 1 = {base_seed + runs - 1} "
            f"is outside [0, {SEED_MAX}]"])
    problems: list[str] = []
    points: list[PointSpec] = []
    grid = itertools.product(*(s.values for s in sweeps)) if sweeps else [()]
    for index, values in enumerate(grid):
        point_raw = copy.deepcopy(raw)
        overrides = tuple((s.key, v) for s, v in zip(sweeps, values, strict=True))
        bad = False
        for s, v in zip(sweeps, values, strict=True):
            try:
                set_key_path(point_raw, s.parts, v)
            except ValueError as exc:
                problems.append(f"--sweep {s.key}: {exc}")
                bad = True
        if bad:
            continue
        try:
            mission = mission_from_raw(copy.deepcopy(point_raw), {}, file, base_dir)
        except MissionError as exc:
            problems += _point_problems(exc, file, overrides)
            continue
        meas = mission.target.measurement
        noise_free = meas.position_sigma_m == 0.0 and meas.velocity_sigma_m_s == 0.0
        why = batch_reason(mission)
        points.append(PointSpec(index, overrides, point_raw, file, base_dir, noise_free,
                                _fingerprint(point_raw, base_dir), why,
                                None if why else _lockstep_group(point_raw, base_dir)))
    if problems:
        raise CampaignInputError(list(dict.fromkeys(problems)))
    return CampaignPlan(base.name, runs, base_seed, tuple(points),
                        tuple(v.name for v in base.vehicles), swept=bool(sweeps))


TARGET_MOTION_KEYS = ("position", "speed", "flight_path_angle", "heading", "waypoints")


def _lockstep_group(raw: RawMission, base_dir: Path | None) -> str:
    """The fingerprint of everything but the target's motion and the measurement seed:
    grid points with the same one can fly in one lockstep batch (``fly_batch`` takes
    each run's target)."""
    rest = copy.deepcopy(raw)
    target = rest.get("target")
    if isinstance(target, dict):
        for key in TARGET_MOTION_KEYS:
            target.pop(key, None)
        if isinstance(target.get("measurement"), dict):
            target["measurement"].pop("seed", None)
    return _fingerprint(rest, base_dir)


def _fingerprint(raw: RawMission, base_dir: Path | None) -> str:
    text = json.dumps([raw, str(base_dir)], sort_keys=True, default=repr)
    return hashlib.sha256(text.encode()).hexdigest()


def plan_from_file(path: Path, runs: int, seed: int | None = None,
                   sweeps: Sequence[Sweep] = ()) -> CampaignPlan:
    try:
        raw, lines = load_raw(path)
    except MissionError as exc:
        raise CampaignInputError([str(p) for p in exc.problems]) from None
    return plan_campaign(raw, lines, str(path), Path(path).absolute().parent, runs, seed,
                         sweeps)
