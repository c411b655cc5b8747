"""Companion loop benchmark: setpoint rate, latency, jitter and CPU, per backend.

The SITL harness runs as a separate process (``parnav sitl``), the companion in this
one, so the CPU figure is the companion's own (with its planner process, joined when
the run ends). For each backend (pymavlink, mavsdk)
and setpoint rate (50, 100 Hz) it flies a short engagement and reports:

* achieved guidance setpoint rate while engaged (Hz);
* telemetry-to-setpoint latency p50 / p99 / max (ms): from the arrival of the
  LOCAL_POSITION_NED sample a setpoint was computed from to the moment it was sent;
* jitter: standard deviation and p99 of |interval - 1/rate| between setpoints (ms);
* CPU use of this process (user + system time / wall time while engaged, %).

Two scenarios: ``open`` (no obstacles: the step alone) and ``planning`` (a wall across
the line of sight with its gap far to one side, so the line of sight stays blocked and
the daemon's planner process re-plans at ``map.planner.replan_hz`` = 2 Hz throughout,
companion/daemon/plan_process.py); the planning rows also give the plans made, their
cost p50 / p99 and the steps per mode.

Writes ``benchmarks/results/companion_loop.json`` and ``.md``.
Goals: (issue 3) 100 Hz sustained with p99 latency <= 2 ms for the pymavlink backend;
(issue 15) rate and latency p99 while re-planning unchanged from the open figures
within noise.
"""

from __future__ import annotations

import argparse
import asyncio
import datetime as dt
import json
import os
import platform
import resource
import signal
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from companion.daemon.run import RunConfig, run_companion
from companion.mission.loader import parse_mission_text

RESULTS = Path(__file__).resolve().parent / "results"
MISSION = """
name: loop_bench
sample_time: 0.05
max_time: {max_time}
capture_radius: 0.5
vehicles:
  - name: v1
    position: [0, 0, 30]
    speed: 10
target:
  position: [400, 300, 40]
  speed: 9.5
  heading: "0.6435 + 0.2*sin(0.2*t)"
"""
# the wall x = 150..152, y = -150..250, z = 0..120 across the line of sight (which meets
# it near y = 112); the way round is y > 250, more than a run's flight away
PLANNING = MISSION + """
obstacles:
  - box: {{center: [151, 50, 60], size: [2, 400, 120]}}
map:
  resolution: 2.0
  bounds: [[-20, -160, 0], [420, 320, 130]]
"""
SCENARIOS = {"open": MISSION, "planning": PLANNING}


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _cpu_s() -> float:
    """This process's CPU time plus its waited-for children's: the planner process is
    joined when the run ends, before the harness (a child too) is waited for."""
    r = resource.getrusage(resource.RUSAGE_SELF)
    c = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime + c.ru_utime + c.ru_stime


async def _fly(mission_path: Path, backend: str, rate_hz: float, seconds: float) -> dict:
    vport, tport = _free_port(), _free_port()
    parnav = Path(sys.executable).with_name("parnav")
    sitl = subprocess.Popen(
        [str(parnav), "sitl", str(mission_path), "--vehicle-url",
         f"udpout://127.0.0.1:{vport}", "--target-url", f"udpout://127.0.0.1:{tport}"],
        stderr=subprocess.PIPE, text=True)
    try:
        t0 = time.monotonic()
        line = ""
        while "ready" not in line and time.monotonic() - t0 < 30:
            line = sitl.stderr.readline()
        mission = parse_mission_text(mission_path.read_text(), str(mission_path))
        cfg = RunConfig(mission=mission, vehicle_url=f"udpin://127.0.0.1:{vport}",
                        target_url=f"udpin://127.0.0.1:{tport}", backend=backend,
                        rate_hz=rate_hz)
        stop = asyncio.Event()
        loop = asyncio.get_running_loop()
        loop.call_later(seconds + 8.0, stop.set)  # ~8 s to connect, prime and engage
        cpu0, wall0 = _cpu_s(), time.monotonic()
        report = await run_companion(cfg, stop)
        cpu1, wall1 = _cpu_s(), time.monotonic()
    finally:
        sitl.send_signal(signal.SIGINT)
        try:
            sitl.wait(10)
        except subprocess.TimeoutExpired:
            sitl.kill()
    lat = np.array(list(report.latencies_ms))
    sends = np.array(list(report.guidance_send_times_s))
    intervals = np.diff(sends) if len(sends) > 2 else np.array([np.nan])
    dev = np.abs(intervals - 1.0 / rate_hz) * 1e3
    vehicle = report.summary()["vehicles"][0]
    return {
        "scenario": "planning" if vehicle["planner"] else "open",
        "backend": backend,
        "rate_target_hz": rate_hz,
        "outcome": report.outcome,
        "rate_hz": round(report.guidance_steps / report.engaged_s, 2) if report.engaged_s else 0,
        "setpoints": report.guidance_steps,
        "latency_ms": {k: round(float(f(lat)), 3) for k, f in
                       (("p50", lambda a: np.percentile(a, 50)),
                        ("p99", lambda a: np.percentile(a, 99)), ("max", np.max))},
        "jitter_ms": {"std": round(float(np.std(intervals) * 1e3), 3),
                      "p99_abs_dev": round(float(np.percentile(dev, 99)), 3)},
        "cpu_percent": round(100.0 * (cpu1 - cpu0) / (wall1 - wall0), 1),
        "engaged_s": round(report.engaged_s, 2),
        "planner": vehicle["planner"],
        "nav_modes": vehicle["nav_modes"],
    }


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=20.0, help="engaged time per run")
    ap.add_argument("--backends", default="pymavlink,mavsdk")
    ap.add_argument("--rates", default="50,100")
    ap.add_argument("--scenarios", default="open,planning",
                    help="open (no obstacles), planning (re-planning at 2 Hz throughout)")
    args = ap.parse_args()
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for scenario in args.scenarios.split(","):
            path = Path(tmp) / f"loop_bench_{scenario}.yaml"
            path.write_text(SCENARIOS[scenario].format(max_time=args.seconds + 30))
            for backend in args.backends.split(","):
                for rate in (float(r) for r in args.rates.split(",")):
                    row = asyncio.run(_fly(path, backend, rate, args.seconds))
                    rows.append(row)
                    print(json.dumps(row), file=sys.stderr)
    head = ("| scenario | backend | target Hz | achieved Hz | latency p50 / p99 / max (ms) "
            "| jitter std / p99 (ms) | CPU % | plans (cost p50 / p99 ms) |")
    lines = [head, "|---|---|---|---|---|---|---|---|"]
    for r in rows:
        lat, jit, pl = r["latency_ms"], r["jitter_ms"], r["planner"]
        plans = "-" if not pl else (f"{pl['plans']} ({pl['time_ms']['p50']} / "
                                    f"{pl['time_ms']['p99']})")
        lines.append(f"| {r['scenario']} | {r['backend']} | {r['rate_target_hz']:.0f} | "
                     f"{r['rate_hz']} | {lat['p50']} / {lat['p99']} / {lat['max']} | "
                     f"{jit['std']} / {jit['p99_abs_dev']} | {r['cpu_percent']} | {plans} |")
    table = "\n".join(lines)
    machine = {"platform": platform.platform(), "python": platform.python_version(),
               "cpus": os.cpu_count(), "date": dt.datetime.now(dt.UTC).isoformat()}
    RESULTS.mkdir(exist_ok=True)
    (RESULTS / "companion_loop.json").write_text(
        json.dumps({"machine": machine, "runs": rows}, indent=1))
    (RESULTS / "companion_loop.md").write_text(
        f"# Companion loop\n\nMachine: {machine}\n\n{table}\n")
    print(table)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
