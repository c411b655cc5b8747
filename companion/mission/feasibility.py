"""Can the built mission be flown? The loader's last stage, on the typed :class:`Mission`.

The validation (:mod:`companion.mission.validation`) judges each value; this stage
judges the mission as a whole, so that every subcommand that loads a mission refuses
one that would fail or exhaust the machine later (``docs/spec/mission-format.md``,
"What the loader proves"):

- ``map.file`` is read and parsed now (at most :data:`MAX_MAP_FILE_BYTES`; its voxels
  must be finite and inside the world), not at the first guidance step;
- the :class:`~companion.mission.budget.FlightBudget` is within its bounds (step count,
  measurement rate and count, map cells, memory, log size), estimated without
  building anything;
- every angle expression is finite at every sample of the flight, evaluated in chunks
  of :data:`CHUNK` samples (bounded memory; at most ``2 * MAX_STEPS`` samples, a
  fraction of a second);
- no vehicle starts with its sphere (``radius``) meeting an obstacle or an occupied
  voxel of ``map.file``, and the target does not start inside one.

It also returns the mission's warnings: a signing key in a file that other users can
read.
"""

from __future__ import annotations

import math
import os
import stat
from pathlib import Path

import numpy as np

from companion.mission.budget import FlightBudget, flight_budget
from companion.mission.expressions import Expression
from companion.mission.model import Mission
from companion.mission.problems import Reporter
from obstacles.brute_force import point_box_distance_sq
from obstacles.octomap_read import read_bt_occupied
from obstacles.primitives import primitives_from_specs

__all__ = ["CHUNK", "MAX_MAP_FILE_BYTES", "check_flight", "signing_key_warnings"]

MAX_MAP_FILE_BYTES = 64 * 1024 * 1024  # a .bt of about 10 million nodes
CHUNK = 65536  # samples per evaluation of an expression (0.5 MB per array)
_MIN_FILE_RESOLUTION_M = 1e-3
_WORLD_M = 1.0e6


def check_flight(mission: Mission, report: Reporter) -> tuple[str, ...]:
    """Report (to ``report``) everything that keeps ``mission`` from being flown; return
    its warnings."""
    vox, file_ok = _read_map_file(mission, report)
    if not file_ok:
        return signing_key_warnings(mission)
    try:
        budget = flight_budget(mission, vox)
    except ValueError as exc:  # bounds outside OctoMap's key range, or no bounds at all
        report(["map", "bounds" if mission.map and mission.map.bounds_m is not None
                else "resolution"], str(exc))
        return signing_key_warnings(mission)
    over = budget.problems()
    for parts, message in over:
        report(list(parts), message)
    if not over:  # the sample count is bounded: the expressions can be evaluated
        _check_expressions(mission, budget, report)
    _check_starts(mission, vox, report)
    return signing_key_warnings(mission)


def _read_map_file(mission: Mission, report: Reporter) -> tuple[np.ndarray | None, bool]:
    """The occupied voxels of ``map.file`` (None without one), and whether they are fine."""
    if mission.map is None or mission.map.file is None:
        return None, True
    path = mission.map.file
    name = path.name
    try:
        size = path.stat().st_size
    except OSError as exc:
        report(["map", "file"], f"cannot read {name}: {exc.strerror or exc}")
        return None, False
    if size > MAX_MAP_FILE_BYTES:
        report(["map", "file"], f"{name} is {size:,} bytes; at most {MAX_MAP_FILE_BYTES:,} "
               "are read")
        return None, False
    try:
        with np.errstate(all="ignore"):  # a damaged resolution overflows: judged below
            bt = read_bt_occupied(path)
    except (OSError, ValueError, RuntimeError, MemoryError) as exc:
        report(["map", "file"], f"not a readable OctoMap .bt file ({name}): "
               f"{str(exc).splitlines()[0] if str(exc) else type(exc).__name__}")
        return None, False
    boxes = bt.boxes_m
    if not (math.isfinite(bt.resolution_m) and bt.resolution_m >= _MIN_FILE_RESOLUTION_M):
        report(["map", "file"], f"{name}: resolution {bt.resolution_m:g} m is below "
               f"{_MIN_FILE_RESOLUTION_M:g} m")
        return None, False
    if len(boxes) and not (np.all(np.isfinite(boxes)) and np.max(np.abs(boxes)) <= _WORLD_M):
        report(["map", "file"], f"{name}: voxels outside the world (|coordinate| > "
               f"{_WORLD_M:g} m)")
        return None, False
    return boxes, True


def _first_non_finite(expr: Expression, n_samples: int, Ts: float) -> int | None:
    """The first step ``k`` in ``0..n_samples-1`` where ``expr(k, k Ts)`` is not finite
    (``n_samples`` is at most ``2 MAX_STEPS + 2``: the budget is checked first)."""
    if expr.is_constant:
        return None if math.isfinite(expr.constant_value()) else 0
    for start in range(0, n_samples, CHUNK):
        k = np.arange(start, min(start + CHUNK, n_samples), dtype=float)
        value = np.broadcast_to(np.asarray(expr(k, k * Ts), dtype=float), k.shape)
        bad = ~np.isfinite(value)
        if np.any(bad):
            return start + int(np.argmax(bad))
    return None


def _check_expressions(mission: Mission, budget: FlightBudget, report: Reporter) -> None:
    """Every angle expression finite over the flight. The target model
    (``sitl_harness.models.target``) computes its trajectory ahead, up to twice the
    steps asked for, so the target's angles are checked to ``max(2 (steps + 1), 64)``.
    The vehicles' LOS angles are evaluated by the simulator at ``(k, k sample_time)``
    and by the daemon, which steps at ``link.setpoint_rate_hz``, at ``(k, k / rate)``:
    both grids are checked."""
    Ts, steps = mission.sample_time_s, budget.steps
    checks: list[tuple[list[str | int], Expression, int, float]] = []
    target = mission.target
    if not target.waypoints_m:
        ahead = max(2 * (steps + 1), 64)
        checks += [(["target", "flight_path_angle"], target.flight_path_angle, ahead, Ts),
                   (["target", "heading"], target.heading, ahead, Ts)]
    link_Ts = 1.0 / mission.link.setpoint_rate_hz
    for i, v in enumerate(mission.vehicles):
        for key in ("los_pitch", "los_yaw"):
            expr = getattr(v.guidance, key)
            if expr is not None:
                checks += [(["vehicles", i, "guidance", key], expr, steps + 1, Ts),
                           (["vehicles", i, "guidance", key], expr, budget.link_steps + 1,
                            link_Ts)]
    refused: set[tuple[str | int, ...]] = set()
    for parts, expr, n, dt in checks:
        k = None if tuple(parts) in refused else _first_non_finite(expr, n, dt)
        if k is not None:
            refused.add(tuple(parts))
            report(parts, f"not finite at t = {k * dt:g} s (k = {k}): an angle must be finite "
                   f"over the whole flight (checked up to t = {(n - 1) * dt:g} s)")


def _check_starts(mission: Mission, vox: np.ndarray | None, report: Reporter) -> None:
    """No vehicle's sphere meets an obstacle at its start; the target starts outside."""
    shapes = primitives_from_specs(mission.obstacles)
    boxes = np.zeros((0, 2, 3)) if vox is None else vox
    starts: list[tuple[list[str | int], np.ndarray, float, str]] = [
        (["vehicles", i, "position"], v.position_m, v.radius_m, f"vehicle {v.name!r}")
        for i, v in enumerate(mission.vehicles)
    ]
    starts.append((["target", "position"], mission.target.position_m, 0.0, "the target"))
    for parts, p, radius, who in starts:
        reach = f" (its sphere of radius {radius:g} m)" if radius > 0 else ""
        for j, shape in enumerate(shapes):
            if shape.distance_to_point(p) <= radius:
                report(parts, f"{who} starts inside obstacles[{j}]{reach}")
                break
        else:
            if len(boxes) and float(np.min(point_box_distance_sq(p, boxes))) <= radius**2:
                report(parts, f"{who} starts inside an occupied voxel of map.file{reach}")


def signing_key_warnings(mission: Mission) -> tuple[str, ...]:
    """``link.signing_key`` in a mission file that group or others may read."""
    source = mission.source
    if mission.link.signing_key is None or source is None:
        return ()
    try:
        mode = os.stat(source).st_mode
    except OSError:
        return ()
    if mode & (stat.S_IRGRP | stat.S_IROTH):
        return (f"link.signing_key: {Path(source)} is readable by other users (chmod 600)",)
    return ()
