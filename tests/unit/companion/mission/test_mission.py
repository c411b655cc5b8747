"""Mission loader: values, defaults, NED conversion, and every class of error."""

from __future__ import annotations

import math
import pickle
import re
import time
from pathlib import Path
from typing import Any

import jsonschema
import numpy as np
import pytest

from companion.mission.loader import (
    MAX_FILE_BYTES,
    MissionError,
    Problem,
    load_mission,
    load_raw,
    mission_from_raw,
    mission_schema,
    parse_mission_text,
)
from companion.mission.model import BoxSpec, CylinderSpec, SphereSpec
from obstacles.decomposition import decompose
from obstacles.octomap_file import write_bt
from obstacles.primitives import Box

KEY = "0123456789abcdef" * 4  # a valid 32-byte signing key, hex

FULL = f"""\
name: full
frame: enu
sample_time: 0.1
max_time: 120
capture_radius: 2.0
arrival: synchronous
vehicles:
  - name: v1
    position: [30, 10, 40]
    speed: 40
    heading: 0.25
    flight_path_angle: "pi/6"
    radius: 0.75
    dynamics:
      time_constant: 0.2
      max_accel: 9.5
    limits:
      v_min: 1.0
      v_max: 45.0
      M1: 1.5
      M2: 1.25
    guidance:
      law: parallel
      case: 2
      los_pitch: "pi/3"
      los_yaw: "pi/10 + 0*k"
      N: 4.0
  - name: v2
    position: [0, 0, -20]
    speed: -20
    guidance: {{law: ppn, case: "4"}}
target:
  position: [210, -10, 490]
  speed: 29
  flight_path_angle: "-25*k*pi/3"
  heading: "50*k*pi/3"
  waypoints: []
  measurement:
    rate_hz: 20
    position_sigma: 0.5
    velocity_sigma: 0.25
    dropouts: [[12.0, 15.0], [20, 21]]
    seed: 7
obstacles:
  - sphere: {{center: [1, 2, 3], radius: 4}}
  - box: {{center: [5, 6, 7], size: [1, 2, 3]}}
  - cylinder: {{center: [8, 9, 10], radius: 1.5, height: 12}}
map:
  resolution: 0.5
  bounds: [[-100, -100, 0], [300, 300, 600]]
  file: maps/city.bt
  safety_margin: 2.0
  detection_range: 40.0
link:
  backend: mavsdk
  origin: [47.0, 8.5, 400.0]
  vehicle: udpin://0.0.0.0:14541
  target: udpin://0.0.0.0:14561
  autopilot: ardupilot
  target_system_id: 3
  setpoint_rate_hz: 25
  target_timeout: 2.0
  target_lost_action: rtl
  target_lost_grace: 5.0
  signing_key: "{KEY}"
geofence:
  bounds: [[-500, -500, 0], [500, 500, 800]]
  action: land
"""

MINIMAL = """\
name: t
vehicles:
  - name: v1
    position: [0, 0, 0]
    speed: 40
    limits:
      v_min: 1.0
      v_max: 40.0
      M1: 1.5
target:
  position: [100, 0, 0]
  speed: 20
  heading: "k*pi/60"
  measurement:
    dropouts: [[1.0, 2.0]]
obstacles:
  - sphere: {center: [50, 0, 0], radius: 2.0}
"""


def edit(text: str, line: int, new: str) -> str:
    """``text`` with its 1-based ``line`` replaced by ``new`` (which may span lines)."""
    lines = text.splitlines()
    lines[line - 1] = new
    return "\n".join(lines) + "\n"


def problems_of(text: str, **kw: Any) -> list[Problem]:
    with pytest.raises(MissionError) as info:
        parse_mission_text(text, file="m.yaml", **kw)
    return info.value.problems


def only_problem(text: str) -> Problem:
    problems = problems_of(text)
    assert len(problems) == 1, "\n".join(map(str, problems))
    return problems[0]


def write_map(path: Path) -> Path:
    """A real (small) OctoMap file: one 2 m box at (100, 100, 100), 0.5 m cells."""
    path.parent.mkdir(parents=True, exist_ok=True)
    box = Box(np.array([100.0, 100.0, 100.0]), np.array([2.0, 2.0, 2.0]))
    return write_bt(decompose([box], 0.5, bounds_m=[[90, 90, 90], [110, 110, 110]]), path)


@pytest.fixture
def full_file(tmp_path: Path) -> Path:
    write_map(tmp_path / "maps" / "city.bt")
    path = tmp_path / "full.yaml"
    path.write_text(FULL)
    return path


# ------------------------------------------------------------------------ values


def test_full_mission_loads_every_key(full_file: Path) -> None:
    m = load_mission(full_file)
    assert m.source == full_file
    assert (m.name, m.frame, m.arrival) == ("full", "enu", "synchronous")
    assert (m.sample_time_s, m.max_time_s, m.capture_radius_m) == (0.1, 120.0, 2.0)

    v1, v2 = m.vehicles
    assert v1.name == "v1"
    np.testing.assert_array_equal(v1.position_m, [30, 10, 40])
    assert v1.speed_m_s == 40.0
    assert v1.heading_rad == 0.25
    assert v1.flight_path_angle_rad == pytest.approx(math.pi / 6)
    assert v1.radius_m == 0.75
    assert (v1.dynamics.time_constant_s, v1.dynamics.max_accel_m_s2) == (0.2, 9.5)
    assert v1.limits is not None
    assert (v1.limits.v_min_m_s, v1.limits.v_max_m_s) == (1.0, 45.0)
    assert (v1.limits.M1_rad_s, v1.limits.M2_rad_s) == (1.5, 1.25)
    g = v1.guidance
    assert (g.law, g.case, g.N) == ("parallel", 2, 4.0)
    assert g.los_pitch is not None and g.los_yaw is not None
    assert g.los_pitch.constant_value() == pytest.approx(math.pi / 3)
    assert g.los_yaw(10, 1.0) == pytest.approx(math.pi / 10)

    assert (v2.speed_m_s, v2.physical_speed_m_s) == (-20.0, 20.0)
    assert (v2.guidance.law, v2.guidance.case) == ("ppn", 4)
    assert v2.limits is not None and v2.limits.v_max_m_s == 20.0  # default |speed|
    assert v2.heading_rad is None and v2.flight_path_angle_rad is None

    tg = m.target
    np.testing.assert_array_equal(tg.position_m, [210, -10, 490])
    assert tg.speed_m_s == 29.0
    assert tg.flight_path_angle(3, 0.3) == pytest.approx(-25 * 3 * math.pi / 3)
    assert tg.heading(2, 0.2) == pytest.approx(50 * 2 * math.pi / 3)
    assert tg.waypoints_m == ()
    ms = tg.measurement
    assert (ms.rate_hz, ms.position_sigma_m, ms.velocity_sigma_m_s, ms.seed) == (20, 0.5, 0.25, 7)
    assert ms.dropouts_s == ((12.0, 15.0), (20.0, 21.0))
    assert not ms.is_perfect

    sphere, box, cyl = m.obstacles
    assert isinstance(sphere, SphereSpec) and sphere.radius_m == 4.0
    np.testing.assert_array_equal(sphere.center_m, [1, 2, 3])
    assert isinstance(box, BoxSpec)
    np.testing.assert_array_equal(box.size_m, [1, 2, 3])
    assert isinstance(cyl, CylinderSpec) and (cyl.radius_m, cyl.height_m) == (1.5, 12.0)

    assert m.map is not None
    assert m.map.resolution_m == 0.5
    np.testing.assert_array_equal(m.map.bounds_m, [[-100, -100, 0], [300, 300, 600]])
    assert m.map.file == full_file.parent / "maps" / "city.bt"
    assert (m.map.safety_margin_m, m.map.detection_range_m) == (2.0, 40.0)

    ln = m.link
    assert (ln.backend, ln.autopilot, ln.target_system_id) == ("mavsdk", "ardupilot", 3)
    assert ln.origin == (47.0, 8.5, 400.0)
    assert (ln.vehicle_url, ln.target_url) == ("udpin://0.0.0.0:14541", "udpin://0.0.0.0:14561")
    assert (ln.setpoint_rate_hz, ln.target_timeout_s, ln.target_lost_grace_s) == (25, 2, 5)
    assert ln.target_lost_action == "rtl"
    assert ln.signing_key == bytes.fromhex(KEY)
    assert KEY not in repr(m)

    assert m.geofence is not None and m.geofence.action == "land"
    np.testing.assert_array_equal(m.geofence.bounds_m, [[-500, -500, 0], [500, 500, 800]])

    for key in ("obstacles", "target.measurement", "vehicles[0].limits.M1", "link.signing_key"):
        assert key in m.given_keys
    assert "vehicles[1].limits" not in m.given_keys


def test_minimal_mission_gets_the_documented_defaults() -> None:
    m = parse_mission_text(
        "name: d\nvehicles: [{name: a, position: [1, 2, 3], speed: 12}]\n"
        "target: {position: [0, 0, 0], speed: 5}\n"
    )
    assert (m.frame, m.sample_time_s, m.max_time_s, m.capture_radius_m) == ("enu", 0.05, 300, 1)
    assert m.arrival == "independent" and m.obstacles == () and m.geofence is None
    assert m.map is None and m.source is None
    v = m.vehicles[0]
    assert v.radius_m == 0.5 and v.heading_rad is None and v.flight_path_angle_rad is None
    assert (v.dynamics.time_constant_s, v.dynamics.max_accel_m_s2) == (0.0, None)
    assert v.limits is not None
    assert (v.limits.v_min_m_s, v.limits.v_max_m_s) == (0.1, 12.0)
    assert math.isinf(v.limits.M1_rad_s) and math.isinf(v.limits.M2_rad_s)
    assert (v.guidance.law, v.guidance.case, v.guidance.N) == ("parallel", None, 3.0)
    assert v.guidance.los_pitch is None and v.guidance.los_yaw is None
    tg = m.target
    assert tg.flight_path_angle.constant_value() == 0.0 and tg.heading.constant_value() == 0.0
    assert tg.measurement.is_perfect and tg.measurement.seed == 0
    ln = m.link
    assert (ln.backend, ln.autopilot, ln.target_system_id) == ("pymavlink", "px4", 2)
    assert ln.origin == (47.397742, 8.545594, 488.0)
    assert (ln.vehicle_url, ln.target_url) == ("udpin://0.0.0.0:14540", "udpin://0.0.0.0:14560")
    assert (ln.setpoint_rate_hz, ln.target_timeout_s, ln.target_lost_grace_s) == (50, 1, 10)
    assert ln.target_lost_action == "hold" and ln.signing_key is None
    assert m.given_keys == frozenset(
        {"name", "vehicles", "vehicles[0].name", "vehicles[0].position", "vehicles[0].speed",
         "target", "target.position", "target.speed"}
    )


def test_map_defaults_and_geofence_default_action() -> None:
    m = parse_mission_text(
        MINIMAL + "map: {resolution: 2.0}\ngeofence:\n  bounds: [[0, 0, 0], [1, 1, 1]]\n"
    )
    assert m.map is not None
    assert (m.map.resolution_m, m.map.bounds_m, m.map.file) == (2.0, None, None)
    assert (m.map.safety_margin_m, m.map.detection_range_m) == (1.0, 30.0)
    assert m.geofence is not None and m.geofence.action == "hold"


@pytest.mark.parametrize(("written", "case"), [("auto", None), ('"3"', 3), ("4", 4)])
def test_case_forms(written: str, case: int | None) -> None:
    text = edit(MINIMAL, 5, f"    speed: -40\n    guidance: {{case: {written}}}")
    if case is None:
        assert only_problem(text).key_path == "vehicles[0].speed"
    else:
        assert parse_mission_text(text).vehicles[0].guidance.case == case


def test_scientific_notation_is_a_number() -> None:
    m = parse_mission_text(MINIMAL + "sample_time: 5e-2\nmax_time: 1.2E2\n")
    assert (m.sample_time_s, m.max_time_s) == (0.05, 120.0)


def test_huge_integers_do_not_crash() -> None:
    big = "1" + "0" * 400
    problems = problems_of(edit(MINIMAL, 5, f"    speed: {big}\n    radius: -{big}"))
    assert {(p.key_path, p.line) for p in problems} == {
        ("vehicles[0].speed", 5),
        ("vehicles[0].radius", 6),
    }
    assert all(big not in str(p) for p in problems)


def test_positions_are_read_only() -> None:
    m = parse_mission_text(MINIMAL)
    with pytest.raises(ValueError, match="read-only"):
        m.vehicles[0].position_m[0] = 1.0


def test_ned_is_converted_to_enu_but_angles_are_not() -> None:
    text = """\
name: n
frame: ned
vehicles:
  - name: v
    position: [1, 2, -13]
    speed: 10
    heading: 0.5
target:
  position: [10, 20, -30]
  speed: 5
  waypoints: [[4, 5, -6], [7, 8, -9]]
obstacles:
  - sphere: {center: [1, 2, 3], radius: 1}
  - box: {center: [1, 2, 3], size: [1, 2, 3]}
  - cylinder: {center: [1, 2, -3], radius: 1, height: 2}
map:
  bounds: [[0, 0, -10], [10, 20, 0]]
geofence:
  bounds: [[-1, -2, -3], [1, 2, 3]]
"""
    m = parse_mission_text(text)
    assert m.frame == "ned"
    np.testing.assert_array_equal(m.vehicles[0].position_m, [2, 1, 13])
    assert m.vehicles[0].heading_rad == 0.5
    np.testing.assert_array_equal(m.target.position_m, [20, 10, 30])
    np.testing.assert_array_equal(np.stack(m.target.waypoints_m), [[5, 4, 6], [8, 7, 9]])
    sphere, box, cyl = m.obstacles
    np.testing.assert_array_equal(sphere.center_m, [2, 1, -3])
    assert isinstance(box, BoxSpec)
    np.testing.assert_array_equal(box.size_m, [2, 1, 3])
    np.testing.assert_array_equal(cyl.center_m, [2, 1, 3])
    assert m.map is not None
    np.testing.assert_array_equal(m.map.bounds_m, [[0, 0, 0], [20, 10, 10]])
    assert m.geofence is not None
    np.testing.assert_array_equal(m.geofence.bounds_m, [[-2, -1, -3], [2, 1, 3]])


def test_spec_example_loads(tmp_path: Path) -> None:
    """The block of docs/spec/mission-format.md, placeholders filled in, is a valid mission."""
    text = FULL.replace("frame: enu", "frame: ned").replace("case: 2", "case: auto")
    write_map(tmp_path / "maps" / "city.bt")
    m = parse_mission_text(text, base_dir=tmp_path)
    assert m.map is not None and m.map.file == tmp_path / "maps" / "city.bt"
    assert m.vehicles[0].guidance.case is None


# ------------------------------------------------------------------------ errors

ERROR_CASES = [
    # (description, line to replace, new text, key path, line, message regex)
    ("missing required key", 5, "    radius: 0.5", "vehicles[0].speed", 3, "required key missing"),
    ("unknown key", 9, "      M3: 1.5", "vehicles[0].limits.M3", 9, "unknown key 'M3'"),
    ("unknown key hint", 4, "    postion: [0, 0, 0]", "vehicles[0].postion", 4, "'position'"),
    ("wrong type", 12, "  speed: fast", "target.speed", 12, "must be a number"),
    ("wrong vector", 4, "    position: [0, 0]", "vehicles[0].position", 4, "3 numbers"),
    ("wrong item", 4, "    position: [0, a, 0]", "vehicles[0].position[1]", 4, "a number"),
    ("negative radius", 17, "  - sphere: {center: [50, 0, 0], radius: -2.0}",
     "obstacles[0].sphere.radius", 17, "must be > 0"),
    ("vehicle radius", 9, "    radius: -0.5", "vehicles[0].radius", 9, "must be > 0"),
    ("v_min >= v_max", 7, "      v_min: 50", "vehicles[0].limits.v_min", 7, "v_min >= v_max"),
    ("speed above v_max", 5, "    speed: 45", "vehicles[0].speed", 5, "speed above v_max"),
    ("speed below v_min", 5, "    speed: 0.5", "vehicles[0].speed", 5, "speed below v_min"),
    ("negative speed", 5, "    speed: -40", "vehicles[0].speed", 5, "case 3 or 4"),
    ("bad expression", 13, '  heading: "k*pi/"', "target.heading", 13, "invalid expression"),
    ("unsafe expression", 13, "  heading: \"__import__('os')\"", "target.heading", 13,
     "not allowed"),
    ("non-constant initial", 9, '    heading: "k*pi"', "vehicles[0].heading", 9,
     "must be a constant"),
    ("string where no angle", 12, '  speed: "20"', "target.speed", 12, "must be a number"),
    ("two shapes", 17,
     "  - sphere: {center: [50, 0, 0], radius: 2.0}\n    box: {center: [0, 0, 0], size: [1, 1, 1]}",
     "obstacles[0]", 17, "exactly one key.*got sphere, box"),
    ("unknown shape", 17, "  - cone: {center: [0, 0, 0]}", "obstacles[0].cone", 17,
     "unknown key 'cone'"),
    ("dropout start > end", 15, "    dropouts: [[1.0, 2.0], [5.0, 3.0]]",
     "target.measurement.dropouts[1]", 15, r"start \(5\) is after its end \(3\)"),
    ("waypoints and angles", 12, "  speed: 20\n  waypoints: [[1, 2, 3]]", "target.waypoints", 13,
     "waypoints is an alternative to flight_path_angle/heading"),
    ("duplicate name", 9, "      M1: 1.5\n  - name: v1\n    position: [1, 1, 1]\n    speed: 10",
     "vehicles[1].name", 10, "duplicate vehicle name 'v1'"),
    ("bad case", 9, "    guidance: {case: 5}", "vehicles[0].guidance.case", 9, "one of: auto, 1"),
    ("bad law", 9, "    guidance: {law: magic}", "vehicles[0].guidance.law", 9, "pure_pursuit"),
    ("nan", 12, "  speed: .nan", "target.speed", 12, "finite"),
    ("inf position", 4, "    position: [0, .inf, 0]", "vehicles[0].position[1]", 4, "finite"),
    ("empty vehicles", 2, "vehicles: []\nx:", "vehicles", 2, "one or more vehicles"),
    ("null section", 9, "    guidance:", "vehicles[0].guidance", 9, "mapping.*null"),
]


@pytest.mark.parametrize(
    ("line", "new", "key_path", "at", "message"),
    [case[1:] for case in ERROR_CASES],
    ids=[case[0] for case in ERROR_CASES],
)
def test_each_error_names_key_path_and_line(
    line: int, new: str, key_path: str, at: int, message: str
) -> None:
    text = edit(MINIMAL, line, new)
    if key_path == "vehicles":  # the replacement also broke the rest of the list
        text = "name: t\nvehicles: []\ntarget: {position: [0, 0, 0], speed: 1}\n"
    problems = problems_of(text)
    matching = [p for p in problems if p.key_path == key_path]
    assert matching, "\n".join(map(str, problems))
    assert matching[0].line == at
    assert matching[0].file == "m.yaml"
    assert re.search(message, matching[0].message), str(matching[0])


@pytest.mark.parametrize(
    ("extra", "key_path", "at", "message"),
    [
        ("frame: xyz", "frame", 18, "one of: enu, ned"),
        ("sample_tme: 0.1", "sample_tme", 18, "did you mean 'sample_time'"),
        ("sample_time: 0", "sample_time", 18, "must be > 0"),
        ("sample_time: 0.00000001", "sample_time", 18, "steps"),
        ("geofence:\n  bounds: [[0, 0, 0], [10, -10, 10]]", "geofence.bounds", 19,
         r"min must be below max.*y: 0 >= -10"),
        ("geofence:\n  action: hold", "geofence.bounds", 18, "required key missing"),
        ("map:\n  bounds: [[0, 0, 0], [10, 10]]", "map.bounds[1]", 19, "3 numbers"),
        ("map:\n  file: maps/none.bt", "map.file", 19, "file not found"),
        ("link:\n  signing_key: abc", "link.signing_key", 19, "64 hexadecimal characters"),
        ("link:\n  backend: grpc", "link.backend", 19, "pymavlink, mavsdk"),
        ("link:\n  origin: [95, 0, 0]", "link.origin[0]", 19, "must be <= 90"),
        ("link:\n  target_system_id: 0", "link.target_system_id", 19, ">= 1"),
        ("arrival: sometimes", "arrival", 18, "independent, synchronous"),
    ],
)
def test_top_level_errors(extra: str, key_path: str, at: int, message: str) -> None:
    problems = problems_of(MINIMAL + extra + "\n")
    assert [(p.key_path, p.line) for p in problems] == [(key_path, at)]
    with pytest.raises(MissionError, match=message):
        parse_mission_text(MINIMAL + extra + "\n")


def test_several_problems_are_reported_at_once() -> None:
    text = edit(MINIMAL, 5, "    speed: 45")
    text = edit(text, 9, "      M3: 1.5")
    text = edit(text, 13, '  heading: "k*/"')
    text = edit(text, 15, "    dropouts: [[3, 1]]")
    problems = problems_of(text)
    assert [(p.key_path, p.line) for p in problems] == [
        ("vehicles[0].speed", 5),
        ("vehicles[0].limits.M3", 9),
        ("target.heading", 13),
        ("target.measurement.dropouts[0]", 15),
    ]
    with pytest.raises(MissionError) as info:
        parse_mission_text(text, file="m.yaml")
    assert str(info.value).splitlines() == [str(p) for p in problems]
    assert str(info.value).splitlines()[0].startswith("m.yaml:5: vehicles[0].speed: speed above")


def test_problem_format() -> None:
    assert str(Problem("a.yaml", "target.heading", 7, "bad")) == "a.yaml:7: target.heading: bad"
    assert str(Problem("a.yaml", "(file)", None, "gone")) == "a.yaml: (file): gone"
    err = MissionError([Problem("f", "x", 1, "a"), Problem("f", "y", None, "b")])
    assert str(err) == "f:1: x: a\nf: y: b"
    again = pickle.loads(pickle.dumps(err))
    assert again.problems == err.problems


# ---------------------------------------------------------------- YAML hardening


def test_alias_is_rejected() -> None:
    text = MINIMAL.replace("  position: [100, 0, 0]", "  position: *p").replace(
        "    position: [0, 0, 0]", "    position: &p [0, 0, 0]"
    )
    p = only_problem(text)
    assert (p.key_path, p.line) == ("target.position", 11)
    assert "aliases are not allowed" in p.message


def test_merge_key_is_rejected() -> None:
    text = "name: t\nbase: &b {speed: 1}\nvehicles:\n  - <<: *b\n    name: v\n"
    with pytest.raises(MissionError, match="merge keys") as info:
        parse_mission_text(text)
    assert ("vehicles[0].<<", 4) in [(p.key_path, p.line) for p in info.value.problems]


def test_billion_laughs_is_rejected_quickly() -> None:
    rows = ['a: &a ["lol", "lol", "lol", "lol", "lol", "lol", "lol", "lol", "lol"]']
    for i in range(1, 10):
        prev, cur = chr(ord("a") + i - 1), chr(ord("a") + i)
        rows.append(f"{cur}: &{cur} [" + ", ".join([f"*{prev}"] * 9) + "]")
    text = "\n".join(rows) + "\n"
    start = time.perf_counter()
    with pytest.raises(MissionError, match="aliases are not allowed") as info:
        parse_mission_text(text)
    assert time.perf_counter() - start < 10.0  # a hang catcher (expanding would take hours)
    assert len(info.value.problems) == 1
    assert info.value.problems[0].line == 2


def test_duplicate_key() -> None:
    p = only_problem(edit(MINIMAL, 5, "    speed: 40\n    speed: 30"))
    assert (p.key_path, p.line) == ("vehicles[0].speed", 6)
    assert p.message == "duplicate key 'speed' (first on line 5)"


def test_huge_file_is_rejected(tmp_path: Path) -> None:
    big = MINIMAL + "#" * MAX_FILE_BYTES + "\n"
    with pytest.raises(MissionError, match="larger than 1 MiB"):
        parse_mission_text(big)
    path = tmp_path / "big.yaml"
    path.write_text(big)
    with pytest.raises(MissionError, match=r"big.yaml: \(file\): file is larger than 1 MiB"):
        load_mission(path)


@pytest.mark.parametrize("levels", [33, 100_000])
def test_deep_nesting_is_rejected(levels: int) -> None:
    with pytest.raises(MissionError, match="nesting deeper than 32 levels") as info:
        parse_mission_text("name: " + "[" * levels + "]" * levels + "\n")
    assert info.value.problems[0].line == 1


def test_nesting_within_the_limit_is_fine_for_yaml() -> None:
    p = only_problem(MINIMAL + "extra: " + "[" * 31 + "]" * 31 + "\n")
    assert (p.key_path, p.line) == ("extra", 18)


def test_yaml_syntax_error_has_a_line() -> None:
    p = only_problem(edit(MINIMAL, 11, "  position: [100, 0, 0"))
    assert p.key_path == "(yaml)"
    assert p.line is not None and p.line >= 11
    assert p.message.startswith("YAML syntax error")


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("", "empty"),
        ("- a\n- b\n", "top level must be a mapping"),
        ("name: !!python/object/apply:os.system ['true']\n", "unsupported YAML tag"),
        ("name: a\n---\nname: b\n", "single document"),
        ("name: a\x07\n", "character"),
    ],
)
def test_structural_yaml_errors(text: str, message: str) -> None:
    with pytest.raises(MissionError, match=message):
        parse_mission_text(text)


@pytest.mark.parametrize(
    "text",
    [
        MINIMAL + "link:\n  signing_key: " + KEY[:-1] + "\n",  # 63 characters
        MINIMAL + "link:\n  signing_key: " + KEY + "zz\n",
        MINIMAL + "link:\n  signing_key: '" + KEY + "\n  x: [\n",  # YAML error on its line
        MINIMAL + "link:\n  signing_key: " + KEY + "\n  signing_key: " + KEY + "\n",
        MINIMAL + "link:\n  signing_key: [" + KEY + "]\n",
        MINIMAL + "link:\n  signing_key: 1" + "0" * 63 + "\n",
        edit(MINIMAL, 12, "  speed: -1") + "link:\n  signing_key: " + KEY + "\n",
    ],
)
def test_signing_key_never_appears_in_errors(text: str) -> None:
    with pytest.raises(MissionError) as info:
        parse_mission_text(text)
    shown = str(info.value) + repr(info.value.problems)
    assert KEY[:16] not in shown and "0" * 32 not in shown


# ---------------------------------------------------------------- files and raw


def test_missing_and_unreadable_files(tmp_path: Path) -> None:
    with pytest.raises(MissionError, match=r"nope.yaml: \(file\): cannot read the file"):
        load_mission(tmp_path / "nope.yaml")
    with pytest.raises(MissionError, match=r"\(file\): cannot read the file"):
        load_mission(tmp_path)
    bad = tmp_path / "latin1.yaml"
    bad.write_bytes("name: caf\xe9\n".encode("latin-1"))
    with pytest.raises(MissionError, match=r"\(file\): file is not UTF-8"):
        load_mission(bad)


def test_errors_name_the_file(tmp_path: Path) -> None:
    path = tmp_path / "bad.yaml"
    path.write_text(edit(MINIMAL, 7, "      v_min: 50"))
    with pytest.raises(MissionError, match=r"bad\.yaml:7: vehicles\[0\]\.limits\.v_min: v_min >="):
        load_mission(str(path))


def test_raw_overrides_before_validation(full_file: Path) -> None:
    raw, lines = load_raw(full_file)
    assert lines["vehicles[0].limits.M1"] == 20
    assert lines["target.measurement.dropouts[1]"] == 42
    for v in raw["vehicles"]:
        v.setdefault("guidance", {})["law"] = "apn"
    m = mission_from_raw(raw, lines, str(full_file), full_file.parent)
    assert [v.guidance.law for v in m.vehicles] == ["apn", "apn"]

    raw["vehicles"][0]["limits"]["M1"] = -1.0
    raw["vehicles"][0]["guidance"]["N"] = "three"
    with pytest.raises(MissionError) as info:
        mission_from_raw(raw, lines, "full.yaml", full_file.parent)
    assert [(p.key_path, p.line) for p in info.value.problems] == [
        ("vehicles[0].limits.M1", 20),
        ("vehicles[0].guidance.N", 27),
    ]


def test_schema_is_valid_and_closed() -> None:
    schema = mission_schema()
    jsonschema.Draft202012Validator.check_schema(schema)

    def objects(node: Any) -> list[dict[str, Any]]:
        found = []
        if isinstance(node, dict):
            if node.get("type") == "object":
                found.append(node)
            for value in node.values():
                found += objects(value)
        elif isinstance(node, list):
            for value in node:
                found += objects(value)
        return found

    closed = objects(schema)
    assert len(closed) == 15  # root, 4 in a vehicle, 2 in target, 4 obstacle, 4 more
    assert all(o.get("additionalProperties") is False for o in closed)
