"""Global planning end to end over MAVLink (issue 15): the daemon, its planner in a
worker thread, flies the obstacle missions that reactive avoidance alone does not
solve against the SITL harness, whose contact monitor (the truth) must see zero
contacts."""

from __future__ import annotations

import json

import numpy as np
import pytest
from helpers.paths import ROOT
from virtual_clock import run_virtual

from companion.cli.run import demo_engagement
from companion.mission.loader import load_mission
from obstacles.planner import PlanStatus

OBSTACLES = ROOT / "config" / "missions" / "obstacles"
# the obstacle missions reactive avoidance alone does not solve (issue 15)
PLANNED = ("narrow_gap", "u_trap", "window", "wall_gap16", "maze_two_floor", "urban_canyon",
           "forest_fast")


@pytest.mark.timeout(1200)
@pytest.mark.parametrize("name", PLANNED)
def test_planned_mission_over_mavlink(name, tmp_path):
    """Intercepted with zero contacts and no setpoint into an occupied cell (judged by
    the harness from the vehicle's true state); the planner's thread planned without
    an error and the step followed its path."""
    mission = load_mission(OBSTACLES / f"{name}.yaml")
    report, harness = run_virtual(demo_engagement(mission, log_dir=tmp_path),
                                  mission.max_time_s + 60.0)
    obstacles = harness["obstacles"]
    v = report.summary()["vehicles"][0]
    assert obstacles["contacts"] == 0, obstacles
    assert obstacles["setpoints_into_occupied"] == 0, obstacles
    assert v["collisions"] == 0, v
    assert report.outcome == "intercepted", (report.outcome, v)
    planner = v["planner"]
    assert planner is not None and planner["plans"] > 0 and planner["errors"] == 0, planner
    assert v["nav_modes"].get("path", 0) > 0, v["nav_modes"]  # the plan was flown


def test_the_flight_log_records_the_mode_and_every_plan(tmp_path):
    """The JSONL log: each guided step says its mode and its plan's status; each plan
    the step used is written once, with its waypoints; the summary counts the modes."""
    mission = load_mission(OBSTACLES / "narrow_gap.yaml")
    report, _ = run_virtual(demo_engagement(mission, log_dir=tmp_path),
                            mission.max_time_s + 60.0)
    lines = [json.loads(x) for x in (tmp_path / "flight.jsonl").read_text().splitlines()]
    steps = [x for x in lines if "nav_mode" in x]
    plans = [x["plan"] for x in lines if "plan" in x]
    assert steps and {x["nav_mode"] for x in steps} >= {"parallel", "path"}
    assert all(x["plan_status"] in (None, *(str(s) for s in PlanStatus)) for x in steps)
    assert plans and all(len(p["waypoints"]) >= 2 for p in plans if p["status"] == "ok")
    assert len(plans) <= report.summary()["vehicles"][0]["planner"]["plans"]
    # each plan's goal is on the target's predicted track (constant acceleration for a
    # while, companion/navigation/planning.py): within |v| t + |a| t^2 / 2 of where the
    # estimate was then, t the plan's time to go (and a little for the turn it may make)
    for p in plans:
        if p["status"] != "ok":
            continue
        step = min(steps, key=lambda x: abs(x["t"] - p["t_s"]))
        t = p["t_go_s"]
        reach = (float(np.linalg.norm(step["target_v"])) * t
                 + 0.5 * float(np.linalg.norm(step["target_a"])) * t * t + 3.0)
        off = float(np.linalg.norm(np.subtract(p["goal"], step["target_est"])))
        assert off <= reach, (p["t_s"], p["goal"], step["target_est"], reach)
    modes = lines[-1]["summary"]["vehicles"][0]["nav_modes"]
    assert sum(modes.values()) == len(steps) == report.guidance_steps
