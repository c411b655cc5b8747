"""The lockstep campaign engine (``companion.campaign.lockstep``) against the offline
simulator flown one seed at a time: the same outcomes run by run, whatever other seeds
share the chunk, and the runs it cannot finish re-flown by the campaign."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from helpers.paths import ROOT

from companion.campaign.backends import run_local
from companion.campaign.lockstep import batch_reason, fly_batch
from companion.campaign.outcome import fly
from companion.campaign.plan import plan_campaign
from companion.cli.main import main
from companion.mission.loader import parse_mission_text, parse_raw_text

# 12 s at 20 Hz on the IMM tracker; noise changes the outcome (some runs miss)
WEAVE = """\
name: lockstep_weave
sample_time: 0.05
max_time: 12
vehicles:
  - name: chaser
    position: [0, 0, 30]
    speed: 14
    limits: {v_min: 0.5, v_max: 14, M1: 1.0, M2: 1.2}
target:
  position: [60, 45, 40]
  speed: 9
  flight_path_angle: "0.1*sin(0.3*t)"
  heading: "-0.6 + 0.8*sin(0.4*t)"
  measurement:
    rate_hz: 20
    position_sigma: 3.0
    velocity_sigma: 1.0
"""

# every batch branch: four laws (shaping, prediction), lagged and acceleration-bounded
# vehicles, a geofence, a slower sensor with a dropout (estimates ahead of the filter),
# a vehicle at standstill limits and one that starts inside the capture radius
FLEET = """\
name: lockstep_fleet
sample_time: 0.05
max_time: 16
capture_radius: 1.5
geofence:
  bounds: [[-200, -200, 0], [120, 200, 150]]
  action: hold
vehicles:
  - name: shaped
    position: [0, 0, 30]
    speed: 13
    limits: {v_min: 0.5, v_max: 13, M1: 0.8, M2: 1.0}
    dynamics: {time_constant: 0.4}
    guidance: {law: parallel, los_pitch: "0.2", los_yaw: "0.5 + 0.02*t"}
  - name: predictor
    position: [-30, 10, 25]
    speed: 15
    limits: {v_min: 0.5, v_max: 15, M1: 1.2, M2: 1.2}
    dynamics: {max_accel: 6.0}
    guidance: {law: parallel, predictive: true}
  - name: ppn
    position: [10, -40, 30]
    speed: 14
    limits: {v_min: 0.5, v_max: 14, M1: 1.0, M2: 1.0}
    guidance: {law: ppn, N: 3}
  - name: apn
    position: [-10, 40, 35]
    speed: 14
    limits: {v_min: 0.5, v_max: 14}
    dynamics: {time_constant: 0.3, max_accel: 8.0}
    guidance: {law: apn, N: 4}
  - name: pursuer
    position: [45, 30, 34]
    speed: 8
    guidance: {law: pure_pursuit}
target:
  position: [45, 30, 35]
  speed: 8
  flight_path_angle: "0.1*sin(0.3*t)"
  heading: "-0.6 + 0.8*sin(0.4*t)"
  measurement:
    rate_hz: 8
    position_sigma: 2.0
    velocity_sigma: 0.8
    dropouts: [[4.0, 5.5]]
"""


def _mission(text: str):
    return parse_mission_text(text, "lockstep.yaml")


def _same(batch, single, where: str) -> None:
    assert len(batch) == len(single), where
    for b, s in zip(batch, single, strict=True):
        assert b.name == s.name, where
        assert b.intercepted == s.intercepted, (where, b, s)
        if s.time_s is None:
            assert b.time_s is None, where
        else:
            assert b.time_s == pytest.approx(s.time_s, abs=1e-6), where
        assert b.miss_distance_m == pytest.approx(s.miss_distance_m, rel=1e-6, abs=1e-6), where
        assert b.oracle_time_s == s.oracle_time_s, where
        assert b.collisions == s.collisions == 0, where


# the paper's literal Table 1 branch with the algebra's negative speed (cases 3 / 4)
TABLE1 = WEAVE.replace("    speed: 14\n",
                       "    speed: -14\n    guidance: {law: parallel, case: 4}\n")


@pytest.mark.parametrize("text", [WEAVE, FLEET, TABLE1], ids=["weave", "fleet", "table1"])
def test_lockstep_equals_single_runs(text: str) -> None:
    mission = _mission(text)
    assert batch_reason(mission) is None
    seeds = list(range(100, 112))
    batch = fly_batch(mission, seeds)
    finished = 0
    for seed, outcome in zip(seeds, batch, strict=True):
        if outcome is None:  # diverted: the campaign re-flies it one by one
            continue
        finished += 1
        _same(outcome, fly(mission, seed), f"seed {seed}")
    assert finished >= len(seeds) // 2
    hits = [o.intercepted for run in batch if run is not None for o in run]
    assert any(hits)
    if text is WEAVE:  # noise changes the outcome: not one engagement twelve times
        times = {round(run[0].time_s, 3) for run in batch if run and run[0].time_s}
        assert len(times) > 3


def test_fleet_branches_were_exercised() -> None:
    mission = _mission(FLEET)
    runs = [r for r in fly_batch(mission, range(6)) if r is not None]
    by_name = {o.name: o for o in runs[0]}
    assert by_name["pursuer"].intercepted and by_name["pursuer"].time_s == 0.0
    assert any(o.intercepted for r in runs for o in r if o.name != "pursuer")


def test_a_run_does_not_depend_on_its_chunk() -> None:
    mission = _mission(WEAVE)
    whole = fly_batch(mission, range(20, 30))
    part = fly_batch(mission, range(23, 26))
    assert part == whole[3:6]
    assert fly_batch(mission, [27]) == [whole[7]]


def test_what_it_does_not_fly() -> None:
    walled = WEAVE + "obstacles:\n  - box: {center: [25, 25, 10], size: [10, 10, 20]}\n"
    assert "obstacles" in batch_reason(_mission(walled))
    sync = WEAVE.replace("max_time: 12\n", "max_time: 12\narrival: synchronous\n")
    assert "synchronous" in batch_reason(_mission(sync))
    with pytest.raises(ValueError, match="lockstep engine"):
        fly_batch(_mission(walled), [1])


def test_campaign_lockstep_equals_one_by_one() -> None:
    """The campaign's figures and every run agree between the engines; the counts of
    runs per engine add up (diverted runs are flown one by one)."""
    raw, lines = parse_raw_text(WEAVE, "lockstep.yaml")
    plan = plan_campaign(raw, lines, "lockstep.yaml", None, 24, 7)
    assert plan.points[0].lockstep_reason is None
    fast = run_local(plan, workers=1)
    slow = run_local(plan, workers=1, lockstep=False)
    assert fast.engine["lockstep"] + fast.engine["single"] == 24
    assert fast.engine["single"] == fast.engine["diverted"]
    assert slow.engine == {"lockstep": 0, "single": 24, "diverted": 0}
    for a, b in zip(fast.runs[0], slow.runs[0], strict=True):
        _same(a, b, "campaign")
    fs, ss = fast.summary(), slow.summary()
    assert fs["intercept_rate"] == ss["intercept_rate"]
    for key in ("time_s", "miss_distance_m"):
        for q, value in ss[key].items():
            assert fs[key][q] == pytest.approx(value, abs=1e-5), (key, q)
    assert fs["engine"] == fast.engine


def test_pool_and_chunks_give_the_same_runs() -> None:
    raw, lines = parse_raw_text(WEAVE, "lockstep.yaml")
    plan = plan_campaign(raw, lines, "lockstep.yaml", None, 10, 3)
    one = run_local(plan, workers=1)
    pool = run_local(plan, workers=2, chunk=3)
    assert one.runs == pool.runs
    assert pool.engine["lockstep"] + pool.engine["single"] == 10


def test_cli_no_lockstep(tmp_path, capsys) -> None:
    path = tmp_path / "weave.yaml"
    path.write_text(WEAVE)
    out = {}
    for flag in ([], ["--no-lockstep"]):
        code = main(["campaign", str(path), "--runs", "6", "--workers", "1", "--json",
                     "--no-progress", *flag])
        assert code == 0
        out[bool(flag)] = json.loads(capsys.readouterr().out)
    assert out[True]["engine"] == {"lockstep": 0, "single": 6, "diverted": 0}
    assert out[False]["engine"]["lockstep"] + out[False]["engine"]["single"] == 6
    assert out[False]["intercept_rate"] == out[True]["intercept_rate"]
    p50 = out[True]["miss_distance_m"]["p50"]
    assert math.isclose(out[False]["miss_distance_m"]["p50"], p50, abs_tol=1e-5)
    assert np.isfinite(p50)


def test_paper_example1_noisy_fades_and_matches() -> None:
    """Example 1's target (flight-path angle quadratic in k) makes the tracker fuse
    measurements with fading factors; the lockstep engine follows them (no run handed
    back) and gives the one-engagement outcome, Table 1 case 1 and LOS shaping
    included."""
    from companion.mission.loader import load_mission

    root = ROOT
    mission = load_mission(root / "config" / "missions" / "noisy" /
                           "example1_case1_noisy.yaml")
    seeds = [3, 4, 5]
    batch = fly_batch(mission, seeds)
    assert all(run is not None for run in batch)
    for seed, run in zip(seeds, batch, strict=True):
        _same(run, fly(mission, seed), f"example 1, seed {seed}")


def test_an_underflowing_sigma_takes_the_trackers_floor() -> None:
    """A position sigma whose square is 0 in floating point is an exact sensor to the
    one-engagement navigator (the tracker's floor applies); the same here."""
    tiny = WEAVE.replace("position_sigma: 3.0", "position_sigma: 1.0e-170")
    mission = _mission(tiny)
    for seed, run in zip([0, 1], fly_batch(mission, [0, 1]), strict=True):
        _same(run, fly(mission, seed), f"seed {seed}")


def _target_sweep(text: str) -> list:
    """The mission with five target motions: speed, start, heading, a waypoint path."""
    variants = [
        text,
        text.replace("  speed: 9\n", "  speed: 7.5\n"),
        text.replace("position: [60, 45, 40]", "position: [80, 20, 45]"),
        text.replace('heading: "-0.6 + 0.8*sin(0.4*t)"', "heading: 0.3"),
        text.replace('  flight_path_angle: "0.1*sin(0.3*t)"\n  heading: '
                     '"-0.6 + 0.8*sin(0.4*t)"\n',
                     "  waypoints: [[90, 60, 40], [100, 20, 35]]\n"),
    ]
    return [_mission(v) for v in variants]


@pytest.mark.parametrize("noisy", [False, True], ids=["perfect", "noisy"])
def test_target_motions_fly_in_one_batch(noisy: bool) -> None:
    """Grid points that differ only in the target's motion share a batch: each row
    flies its own target (path, oracle, the vehicle's initial heading toward it) and
    gives the one-engagement outcome; the default perfect measurement included."""
    text = WEAVE if noisy else WEAVE.split("  measurement:")[0]
    missions = _target_sweep(text)
    rows = [(m, seed) for m in missions for seed in ((5, 6) if noisy else (0,))]
    batch = fly_batch(missions[0], [seed for _, seed in rows], [m.target for m, _ in rows])
    assert len({run[0].oracle_time_s for run in batch}) == len(missions)
    for (m, seed), run in zip(rows, batch, strict=True):
        assert run is not None
        _same(run, fly(m, seed), f"{m.target.speed_m_s} {seed}")
    assert any(run[0].intercepted for run in batch)
    assert not all(run[0].intercepted for run in batch)


@pytest.mark.parametrize("noisy", [False, True], ids=["perfect", "noisy"])
def test_a_target_sweep_is_one_batch(noisy: bool) -> None:
    """A sweep over the target's motion puts every grid point's runs into one lockstep
    batch (per worker); each run is the one-by-one run, in its own point's place."""
    from companion.campaign.backends import chunks
    from companion.campaign.plan import parse_sweep

    text = WEAVE if noisy else WEAVE.split("  measurement:")[0]
    raw, lines = parse_raw_text(text, "lockstep.yaml")
    sweeps = [parse_sweep("target.speed=7,9,11"), parse_sweep('target.heading=0.3,"0.1*t"')]
    runs = 3 if noisy else 1
    plan = plan_campaign(raw, lines, "lockstep.yaml", None, runs, 40, sweeps)
    assert len({p.lockstep_group for p in plan.points}) == 1
    todo = chunks(plan, None, 1)
    assert len(todo) == 1 and len(todo[0].parts) == 6 and todo[0].counts == 6 * runs
    fast = run_local(plan, workers=1)
    slow = run_local(plan, workers=1, lockstep=False)
    assert fast.engine["lockstep"] + fast.engine["single"] == fast.flown == 6 * runs
    assert slow.engine["single"] == 6 * runs
    for point_fast, point_slow in zip(fast.runs, slow.runs, strict=True):
        for a, b in zip(point_fast, point_slow, strict=True):
            _same(a, b, "sweep")
    pool = run_local(plan, workers=2)  # two batches, the same runs bit for bit
    assert pool.runs == fast.runs
    # a sweep of something else than the target's motion: one batch per point, and a
    # point of fewer than LOCKSTEP_MIN_RUNS runs is flown one by one
    other = plan_campaign(raw, lines, "lockstep.yaml", None, runs, 40,
                          [parse_sweep("limits.M2=0.8,1.2")])
    assert len({p.lockstep_group for p in other.points}) == 2
    assert not any(c.lockstep for c in chunks(other, None, 1))
    assert run_local(other, workers=1).engine["lockstep"] == 0
