"""Conversion of a validated raw mission mapping into the typed :class:`Mission`.

Runs only after :func:`companion.mission.validation.validate_raw` found nothing wrong,
so every key it reads has the type and range ``docs/spec/mission-format.md`` gives it;
defaults the file leaves out are filled in here. A mission written with
``frame: ned`` is turned into the ENU frame the guidance works in (positions, box
sizes and bounds), and every array is frozen.
"""

from __future__ import annotations

import copy
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from companion.mission.expressions import Expression, compile_expression, constant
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
    PlannerSpec,
    SphereSpec,
    TargetSpec,
    VehicleSpec,
)
from companion.mission.problems import format_key_path, walk_raw
from companion.mission.validation import DEFAULT_V_MIN, is_number, resolve_file
from guidance.frames import ned_to_enu

__all__ = ["build_mission"]


def _frozen(a: np.ndarray) -> np.ndarray:
    a.setflags(write=False)
    return a


def _angle_value(value: Any) -> Expression:
    """A validated angle (number or expression text) as an :class:`Expression`."""
    return constant(value) if is_number(value) else compile_expression(value)


def _given_keys(raw: dict[str, Any]) -> frozenset[str]:
    """Dotted key paths present in ``raw`` (mapping keys only, through lists)."""
    out: set[str] = set()
    for parts, _ in walk_raw(raw, []):
        if parts and isinstance(parts[-1], str):
            out.add(format_key_path(parts))
    return frozenset(out)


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
            file=resolve_file(m["file"], self.base_dir) if "file" in m else None,
            safety_margin_m=float(m.get("safety_margin", 1.0)),
            detection_range_m=float(m.get("detection_range", 30.0)),
            planner=self.planner(m.get("planner", {})),
        )

    def planner(self, p: dict[str, Any]) -> PlannerSpec:
        d = PlannerSpec()
        return PlannerSpec(
            enabled=bool(p.get("enabled", d.enabled)),
            replan_hz=float(p.get("replan_hz", d.replan_hz)),
            lookahead_s=float(p.get("lookahead_s", d.lookahead_s)),
            min_cell_m=float(p["min_cell"]) if "min_cell" in p else None,
            horizon_s=float(p.get("horizon", d.horizon_s)),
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


def build_mission(raw: dict[str, Any], base_dir: Path | None, source: Path | None) -> Mission:
    """The :class:`Mission` of a validated ``raw`` mapping (which it does not change:
    the builder works on a deep copy); ``map.file`` is relative to ``base_dir``."""
    return _Builder(copy.deepcopy(raw), base_dir).mission(source)
