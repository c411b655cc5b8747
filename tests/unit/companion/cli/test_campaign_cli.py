"""``parnav campaign`` (docs/spec/cli.md, schemas/campaign.schema.json): seeds, sweeps, backends.

Every figure is checked against an independent computation: the mission text with
``seed:`` written into it, flown by ``companion.sim.offline.simulate`` one run at a time,
and numpy percentiles over those runs.
"""

from __future__ import annotations

import dataclasses
import json
import subprocess
import sys
from pathlib import Path

import jsonschema
import numpy as np
import pytest
from helpers.paths import SCHEMAS

from companion.campaign.backends import default_workers, run_local, run_ray
from companion.campaign.plan import (
    CampaignInputError,
    expand_key_path,
    parse_sweep,
    plan_campaign,
    set_key_path,
)
from companion.campaign.stop import StopFlag
from companion.cli.main import main
from companion.mission.loader import parse_mission_text, parse_raw_text
from companion.sim.offline import simulate

SCHEMA = json.loads((SCHEMAS / "campaign.schema.json").read_text())
PARNAV = Path(sys.executable).with_name("parnav")

# about 5 s of engagement (100 steps) on the IMM tracker: noise changes the outcome
NOISY = """\
name: short_noisy
sample_time: 0.05
max_time: 20
vehicles:
  - name: chaser
    position: [0, 0, 30]
    speed: 14
    limits: {{v_min: 0.5, v_max: 14, M1: 1.0, M2: 1.2}}
    guidance: {{law: {law}}}
{extra_vehicle}target:
  position: [40, 30, 35]
  speed: {target_speed}
  heading: "-0.6 + 0.8*sin(0.25*t)"
  measurement:
    rate_hz: 20
    position_sigma: 3.0
    velocity_sigma: 1.0
    seed: {seed}
"""
SECOND = """\
  - name: wing
    position: [10, -20, 25]
    speed: 12
    limits: {{v_min: 0.5, v_max: 12, M2: {m2}}}
"""


def mission_text(seed: int = 11, target_speed: float = 6, law: str = "parallel",
                 two: bool = False, m2: float = 1.0) -> str:
    return NOISY.format(seed=seed, target_speed=target_speed, law=law,
                        extra_vehicle=SECOND.format(m2=m2) if two else "")


def write(tmp_path: Path, text: str, name: str = "m.yaml") -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


def run(*args: str, rc: int = 0) -> subprocess.CompletedProcess:
    proc = subprocess.run([str(PARNAV), "campaign", *args], capture_output=True, text=True,
                          timeout=300)
    assert proc.returncode == rc, proc.stderr
    return proc


def independent_runs(runs: int, **kw) -> list[list]:
    """Each run flown on its own from the mission text with ``seed: seed + i``."""
    base = kw.pop("seed", 11)
    return [simulate(parse_mission_text(mission_text(seed=base + i, **kw)), record=False).vehicles
            for i in range(runs)]


def q(values, p):
    return None if not values else round(float(np.percentile(values, p)), 6)


def expected_figures(vehicle_runs: list) -> dict:
    times = [v.time_s for v in vehicle_runs if v.intercepted]
    ratios = [v.time_s / v.oracle_time_s for v in vehicle_runs if v.intercepted]
    misses = [v.miss_distance_m for v in vehicle_runs]
    return {
        "intercept_rate": round(sum(v.intercepted for v in vehicle_runs) / len(vehicle_runs), 6),
        "time_s": {"p50": q(times, 50), "p90": q(times, 90),
                   "max": round(max(times), 6) if times else None},
        "time_over_oracle": {"p50": q(ratios, 50), "p90": q(ratios, 90)},
        "miss_distance_m": {"p50": q(misses, 50), "p90": q(misses, 90)},
        "collisions": sum(v.collisions for v in vehicle_runs),
    }


def figures(summary: dict) -> dict:
    return {k: summary[k] for k in ("intercept_rate", "time_s", "time_over_oracle",
                                    "miss_distance_m", "collisions")}


# ------------------------------------------------------------------------ the CLI


def test_json_matches_schema_and_independent_runs(tmp_path):
    path = write(tmp_path, mission_text())
    proc = run(str(path), "--runs", "8", "--json", "--workers", "2", "--per-run")
    out = json.loads(proc.stdout)  # exactly one JSON object on stdout
    jsonschema.Draft202012Validator(SCHEMA).validate(out)
    assert out["mission"] == "short_noisy" and out["runs"] == 8 and out["backend"] == "local"
    assert out["seed"] == 11 and "vehicles" not in out and "sweep" not in out
    runs = independent_runs(8)
    flat = [r[0] for r in runs]
    assert figures(out) == expected_figures(flat)
    assert [r["seed"] for r in out["per_run"]] == list(range(11, 19))
    for got, want in zip(out["per_run"], flat, strict=True):
        v = got["vehicles"][0]
        assert v["intercepted"] == want.intercepted
        assert v["time_s"] == (None if want.time_s is None else round(want.time_s, 6))
        assert v["miss_distance_m"] == round(want.miss_distance_m, 6)
    # the noise really is re-drawn per run: the runs differ
    assert len({r.miss_distance_m for r in flat}) == 8
    assert "t/t*p50" in proc.stderr and "100%" in proc.stderr  # table + progress bar


def test_seed_flag_and_table_on_stdout_without_json(tmp_path):
    path = write(tmp_path, mission_text())
    proc = run(str(path), "--runs", "3", "--seed", "40", "--workers", "1")
    assert "short_noisy" in proc.stdout and "t/t*p50" in proc.stdout
    assert "seeds 40..42" in proc.stdout
    out = json.loads(run(str(path), "--runs", "3", "--seed", "40", "--json", "--workers",
                         "1", "--no-progress").stdout)
    assert figures(out) == expected_figures([r[0] for r in independent_runs(3, seed=40)])


def test_several_vehicles_pooled_and_per_vehicle(tmp_path):
    path = write(tmp_path, mission_text(two=True))
    out = json.loads(run(str(path), "--runs", "4", "--json", "--workers", "1").stdout)
    jsonschema.Draft202012Validator(SCHEMA).validate(out)
    runs = independent_runs(4, two=True)
    assert figures(out) == expected_figures([v for r in runs for v in r])
    assert set(out["vehicles"]) == {"chaser", "wing"}
    for i, name in enumerate(("chaser", "wing")):
        assert out["vehicles"][name] == expected_figures([r[i] for r in runs])


def test_sweep_gives_one_summary_per_grid_point(tmp_path):
    path = write(tmp_path, mission_text(two=True))
    out = json.loads(run(str(path), "--runs", "3", "--json", "--workers", "2",
                         "--sweep", "target.speed=4,7",
                         "--sweep", "vehicles[1].limits.M2=0.6,1.4").stdout)
    jsonschema.Draft202012Validator(SCHEMA).validate(out)  # pooled over the grid
    assert out["runs"] == 12 and len(out["sweep"]) == 4
    every = []
    for point, (speed, m2) in zip(out["sweep"], [(4, 0.6), (4, 1.4), (7, 0.6), (7, 1.4)],
                                  strict=True):
        jsonschema.Draft202012Validator(SCHEMA).validate(point)
        assert point["overrides"] == {"target.speed": speed, "vehicles[1].limits.M2": m2}
        assert point["runs"] == 3
        runs = independent_runs(3, two=True, target_speed=speed, m2=m2)
        assert figures(point) == expected_figures([v for r in runs for v in r])
        every += [v for r in runs for v in r]
    assert figures(out) == expected_figures(every)
    # the grid points differ: the overrides reached the engagements
    assert len({json.dumps(figures(p)) for p in out["sweep"]}) == 4


def test_shorthand_key_applies_to_every_vehicle(tmp_path):
    path = write(tmp_path, mission_text(two=True, law="ppn"))
    out = json.loads(run(str(path), "--runs", "2", "--json", "--workers", "1",
                         "--sweep", "guidance.N=2,4").stdout)
    for point, N in zip(out["sweep"], (2, 4), strict=True):
        text = mission_text(two=True, law="ppn")
        raw, lines = parse_raw_text(text)
        for v in raw["vehicles"]:
            v.setdefault("guidance", {})["N"] = N
        want = []
        for i in range(2):
            raw["target"]["measurement"]["seed"] = 11 + i
            from companion.mission.loader import mission_from_raw

            want += simulate(mission_from_raw(raw, lines, "x", None), record=False).vehicles
        assert figures(point) == expected_figures(want)


@pytest.mark.parametrize(("sweep", "named"), [
    ("guidance.Nx=2,3", "guidance.Nx"),
    ("target.sped=10", "target.sped"),
    ("target=10", "target"),
    ("vehicles[5].speed=3", "vehicles[5]"),
    ("target.speed=-4", "target.speed"),
    ("guidance.law=magic", "guidance.law"),
    ("limits.v_max=3", "limits.v_max"),  # v_max below the vehicles' speed
    ("target.measurement.seed=1,2", "target.measurement.seed"),
    ("target.heading=__import__('os')", "target.heading"),
    ("guidance.N", "guidance.N"),
])
def test_bad_sweep_exits_2_naming_the_key(tmp_path, capsys, sweep, named):
    path = write(tmp_path, mission_text(two=True))
    assert main(["campaign", str(path), "--runs", "2", "--json", "--sweep", sweep]) == 2
    out, err = capsys.readouterr()
    assert out == "" and "Traceback" not in err
    assert named in err, err


def test_bad_mission_and_flags_exit_2(tmp_path):
    bad = write(tmp_path, mission_text().replace("speed: 14", "speed: 14\n    colour: red"))
    proc = run(str(bad), "--runs", "2", "--json", rc=2)
    assert proc.stdout == "" and f"{bad}:8: vehicles[0].colour" in proc.stderr
    good = write(tmp_path, mission_text(), "good.yaml")
    assert "--runs" in run(str(good), "--runs", "0", rc=2).stderr
    assert "--address" in run(str(good), "--runs", "1", "--address", "auto", rc=2).stderr
    proc = run(str(good), "--runs", "2", "--seed", "4294967295", rc=2)
    assert "target.measurement.seed" in proc.stderr


def test_workers_above_the_cpus_are_capped_with_a_warning(tmp_path, capsys):
    path = write(tmp_path, mission_text())
    args = ["campaign", str(path), "--runs", "2", "--json", "--no-progress", "--workers"]
    assert main([*args, "40"]) == 0
    out, err = capsys.readouterr()
    assert f"--workers 40 capped to {default_workers()}" in err and "--force" in err
    assert json.loads(out)["runs"] == 2
    assert main([*args, "40", "--force"]) == 0  # as given (a pool no larger than its tasks)
    assert "capped" not in capsys.readouterr().err
    with pytest.raises(SystemExit) as refused:  # past WORKERS_LIMIT, forced or not
        main([*args, "300", "--force"])
    assert refused.value.code == 2
    assert "argument --workers: '300' is more than 256" in capsys.readouterr().err


def test_histogram_png_written(tmp_path):
    path = write(tmp_path, mission_text())
    png = tmp_path / "hist.png"
    run(str(path), "--runs", "4", "--workers", "1", "--plot", str(png), "--no-progress",
        "--sweep", "target.speed=4,7")
    data = png.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 20_000


# -------------------------------------------------------------- plans and backends


def plan(runs: int, *sweeps: str, text: str | None = None):
    raw, lines = parse_raw_text(text or mission_text(), "m.yaml")
    return plan_campaign(raw, lines, "m.yaml", None, runs, None,
                         [parse_sweep(s) for s in sweeps])


def test_process_pool_equals_one_process():
    p = plan(6, "target.speed=5,7")
    one = run_local(p, workers=1)
    pool = run_local(p, workers=2, chunk=2)
    assert one.runs == pool.runs and pool.flown == 12


def test_noise_free_point_is_flown_once_and_is_seed_free():
    text = mission_text().replace("position_sigma: 3.0", "position_sigma: 0.0").replace(
        "velocity_sigma: 1.0", "velocity_sigma: 0.0")
    # the premise: without noise the seed changes nothing (dropouts and rate still apply)
    a = simulate(parse_mission_text(text), record=False).vehicles[0]
    b = simulate(parse_mission_text(text.replace("seed: 11", "seed: 999")),
                 record=False).vehicles[0]
    assert (a.time_s, a.miss_distance_m) == (b.time_s, b.miss_distance_m)
    res = run_local(plan(5, "target.measurement.position_sigma=0,3", text=text), workers=1)
    assert res.flown == 1 + 5
    assert len({r[0] for r in res.runs[0]}) == 1 and len({r[0] for r in res.runs[1]}) == 5
    assert res.runs[0][0][0].time_s == a.time_s  # one engagement: flown one by one


def test_key_paths():
    assert expand_key_path("guidance.N") == ["vehicles", "*", "guidance", "N"]
    assert expand_key_path("vehicles[0].limits.M1") == ["vehicles", 0, "limits", "M1"]
    assert expand_key_path("target.position[2]") == ["target", "position", 2]
    assert expand_key_path("link.origin[0]") == ["link", "origin", 0]
    assert expand_key_path("obstacles[0].sphere.radius") == [
        "obstacles", 0, "sphere", "radius"]
    for bad in ("target.position", "guidance", "target.speed[0]", "name.x", "target..speed",
                "obstacles[*].sphere.radius", "vehicles[0].guidance.n"):
        with pytest.raises(ValueError):
            expand_key_path(bad)
    raw = {"vehicles": [{"name": "a"}, {"name": "b", "guidance": {"law": "ppn"}}]}
    assert set_key_path(raw, ["vehicles", "*", "guidance", "N"], 2.5) == [
        "vehicles[0].guidance.N", "vehicles[1].guidance.N"]
    assert raw["vehicles"][0]["guidance"] == {"N": 2.5}
    assert raw["vehicles"][1]["guidance"] == {"law": "ppn", "N": 2.5}


def test_sweep_values_are_yaml_scalars_and_expressions_keep_their_commas():
    s = parse_sweep("target.heading=0.5, min(0.2, t), pi/3")
    assert s.values == (0.5, "min(0.2, t)", "pi/3")
    assert parse_sweep("guidance.predictive=true,false").values == (True, False)
    assert parse_sweep("target.speed=1e1,20").values == (10.0, 20)
    assert parse_sweep("dynamics.max_accel=null,4").values == (None, 4)  # null: unlimited
    for bad in ("target.speed=1,1", "target.speed=", "target.speed=[1, 2]",
                "target.speed={a: 1}", "target.speed=1\nname: x"):
        with pytest.raises(CampaignInputError):
            parse_sweep(bad)
    with pytest.raises(CampaignInputError, match="swept twice"):
        plan(2, "guidance.N=2", "vehicles[*].guidance.N=3")
    p = plan(1, "dynamics.max_accel=null,4")
    assert [pt.mission().vehicles[0].dynamics.max_accel_m_s2 for pt in p.points] == [None, 4.0]


# ------------------------------------------------------------------------ Ray


# every Ray test on one xdist worker (make test runs --dist loadgroup): one instance of
# the module's fixture, not one per worker, each starting Ray on the same two cores
RAY_GROUP = pytest.mark.xdist_group("ray")


@pytest.fixture(scope="module")
def local_ray():
    ray = pytest.importorskip("ray", reason="ray is not installed (pip install 'parnav[ray]')")
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    yield ray
    ray.shutdown()


@pytest.mark.timeout(600)  # Ray starts worker processes: slow on a loaded machine
@RAY_GROUP
def test_ray_gives_the_local_results_for_the_same_seeds(local_ray):
    p = plan(3, "target.speed=5,7")  # 3 chunks of 2 over 2 points
    local = run_local(p, workers=1)
    ray_res = run_ray(p, chunk=2)
    assert ray_res.backend == "ray" and ray_res.flown == 6
    assert ray_res.runs == local.runs  # every run, every vehicle, bit for bit
    s = ray_res.summary()
    jsonschema.Draft202012Validator(SCHEMA).validate(s)
    assert s["backend"] == "ray"
    assert {k: v for k, v in s.items() if k not in ("backend", "wall_s", "sweep")} == {
        k: v for k, v in local.summary().items() if k not in ("backend", "wall_s", "sweep")}


@pytest.mark.timeout(600)  # Ray starts worker processes: slow on a loaded machine
@RAY_GROUP
def test_console_script_joins_a_running_cluster_with_address(local_ray, tmp_path):
    address = local_ray.get_runtime_context().gcs_address  # the fixture's instance
    path = write(tmp_path, mission_text())
    args = (str(path), "--runs", "3", "--json", "--per-run", "--no-progress")
    proc = run(*args, "--backend", "ray", "--address", address)
    assert "Connecting to existing Ray cluster" in proc.stderr
    joined = json.loads(proc.stdout)
    assert joined["backend"] == "ray"
    assert joined["per_run"] == json.loads(run(*args, "--workers", "1").stdout)["per_run"]


@pytest.mark.timeout(600)  # Ray starts worker processes: slow on a loaded machine
@RAY_GROUP
def test_a_stopped_ray_campaign_returns_its_finished_runs(local_ray):
    """The stop flag (SIGINT / SIGTERM in the CLI) ends a Ray campaign after the chunks
    already back; the pending ones are cancelled; the result says it is partial."""
    p = plan(40)
    flag = StopFlag()
    res = run_ray(p, chunk=2, progress=lambda _: flag.set(), stop=flag)
    assert res.partial and res.backend == "ray"
    done = res.runs_done[0]
    assert 2 <= done < 40 and done % 2 == 0
    s = res.summary(per_run=True)
    assert s["partial"] is True and s["runs_done"] == done and len(s["per_run"]) == done
    local = run_local(p, workers=1)
    assert all(run == local.runs[0][i] for i, run in enumerate(res.runs[0]) if run is not None)


@pytest.mark.timeout(600)  # Ray starts worker processes: slow on a loaded machine
@RAY_GROUP
def test_bad_input_found_by_a_worker_is_reported_by_every_backend(local_ray):
    # a worker rebuilds the point's mission from its YAML mapping, and may refuse what
    # the planner accepted (a Ray node of another build): here a heading that is not
    # finite after k = 40, which the worker's loader (or its simulator) refuses
    text = mission_text().replace('"-0.6 + 0.8*sin(0.25*t)"', '"sqrt(40 - k)"')
    good = plan(4)
    bad_raw, _ = parse_raw_text(text, "m.yaml")
    p = dataclasses.replace(good, points=(dataclasses.replace(
        good.points[0], raw=bad_raw, fingerprint="sqrt(40 - k)"),))
    with pytest.raises(CampaignInputError) as one:
        run_local(p, workers=1)
    assert one.value.lines[0].startswith("m.yaml: target")
    with pytest.raises(CampaignInputError) as pool:
        run_local(p, workers=2, chunk=1)
    with pytest.raises(CampaignInputError) as on_ray:
        run_ray(p)
    assert one.value.lines == pool.value.lines == on_ray.value.lines


@pytest.mark.timeout(900)  # two console scripts, each up to 300 s; Ray starts slowly under load
@RAY_GROUP
def test_console_script_ray_backend_starts_its_own_instance(tmp_path):
    pytest.importorskip("ray", reason="ray is not installed (pip install 'parnav[ray]')")
    path = write(tmp_path, mission_text())
    args = (str(path), "--runs", "4", "--json", "--per-run", "--no-progress")
    on_ray = json.loads(run(*args, "--backend", "ray", "--workers", "2").stdout)
    local = json.loads(run(*args, "--workers", "1").stdout)
    jsonschema.Draft202012Validator(SCHEMA).validate(on_ray)
    assert on_ray["backend"] == "ray" and local["backend"] == "local"
    assert on_ray["per_run"] == local["per_run"]
    assert figures(on_ray) == figures(local)
