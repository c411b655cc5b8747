"""The ``map.planner`` keys of docs/spec/mission-format.md (issue 15): defaults, every bad
value refused naming its key, and exit 2 through the CLI before anything flies."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest
import yaml
from helpers.paths import MISSIONS

from companion.mission.loader import MissionError, load_mission, parse_mission_text
from companion.mission.model import MapSpec, PlannerSpec

WALL = MISSIONS / "obstacles" / "wall_gap.yaml"


def _with_planner(planner: object, **map_keys: object) -> str:
    raw = yaml.safe_load(WALL.read_text())
    raw["map"]["planner"] = planner
    raw["map"].update(map_keys)
    return yaml.safe_dump(raw)


def test_the_defaults_are_the_documented_ones() -> None:
    """No ``planner`` key: enabled, 2 Hz, 1 s look-ahead, min cell resolution / 4, 60 s."""
    m = load_mission(WALL)
    assert m.map is not None
    p = m.map.planner
    assert p == PlannerSpec(enabled=True, replan_hz=2.0, lookahead_s=1.0, min_cell_m=None,
                            horizon_s=60.0)
    assert p.min_cell_for(m.map.resolution_m) == 0.25
    assert MapSpec().planner.enabled  # a mission with obstacles and no map key plans too


def test_given_keys_are_read() -> None:
    text = _with_planner({"enabled": False, "replan_hz": 5, "lookahead_s": 0.5,
                          "min_cell": 0.5, "horizon": 30}, resolution=2.0)
    m = parse_mission_text(text, "<planner>")
    assert m.map is not None
    assert m.map.planner == PlannerSpec(enabled=False, replan_hz=5.0, lookahead_s=0.5,
                                        min_cell_m=0.5, horizon_s=30.0)
    assert m.map.planner.min_cell_for(2.0) == 0.5


BAD = [
    ({"replan_hz": 0}, "map.planner.replan_hz", "must be > 0"),
    ({"replan_hz": 1000}, "map.planner.replan_hz", "at most 100 Hz"),
    ({"lookahead_s": -1}, "map.planner.lookahead_s", "must be > 0"),
    ({"lookahead_s": 61}, "map.planner.lookahead_s", "at most 60 s"),
    ({"horizon": 0}, "map.planner.horizon", "must be > 0"),
    ({"horizon": 1e5}, "map.planner.horizon", "at most 3600 s"),
    ({"min_cell": 2}, "map.planner.min_cell", "at most map.resolution"),
    ({"min_cell": 0.001}, "map.planner.min_cell", "at least map.resolution / 64"),
    ({"enabled": "yes"}, "map.planner.enabled", "true or false"),
    ({"replan_hz": float("nan")}, "map.planner.replan_hz", "finite"),
    ({"replan": 2}, "map.planner.replan", "unknown key"),
    ([1, 2], "map.planner", "a mapping"),
]


@pytest.mark.parametrize(("planner", "key", "message"), BAD)
def test_bad_values_name_the_key(planner: object, key: str, message: str) -> None:
    text = _with_planner(planner)
    with pytest.raises(MissionError) as err:
        parse_mission_text(text, "<planner>")
    problems = [p for p in err.value.problems if p.key_path == key]
    assert problems, str(err.value)
    assert message in problems[0].message, str(err.value)


def test_the_cli_refuses_a_bad_planner_key_with_exit_2(tmp_path: Path) -> None:
    bad = tmp_path / "bad.yaml"
    bad.write_text(_with_planner({"lookahead_s": 0}))
    parnav = Path(sys.executable).with_name("parnav")
    for command in ("validate", "simulate"):
        proc = subprocess.run([str(parnav), command, str(bad)], capture_output=True,
                              text=True, timeout=300)
        assert proc.returncode == 2, (command, proc.stderr)
        assert "map.planner.lookahead_s" in proc.stderr, proc.stderr
