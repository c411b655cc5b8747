"""The companion flown against the built-in SITL harness from Python, over loopback UDP.

Starts the simulated autopilot (PX4 dialect) and its target publisher on two free loopback
ports, then runs the companion daemon against them in the same event loop: it waits for
the heartbeat, streams setpoints, enters OFFBOARD, flies the engagement and commands HOLD
at the end (docs/safety.md). This is what ``parnav demo`` does, written with the public
pieces.

    python examples/fly_the_harness.py [MISSION]
"""

from __future__ import annotations

import asyncio
import json
import socket
import sys
from pathlib import Path

from companion import RunConfig, initial_state, load_mission, run_companion, target_trajectory
from sitl_harness.server import SitlOptions, run_sitl

DEMO = Path(__file__).resolve().parents[1] / "config" / "missions" / "demo.yaml"


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


async def fly(path: Path) -> dict:
    mission = load_mission(path)
    vehicle_port, target_port = free_udp_port(), free_udp_port()
    trajectory = target_trajectory(mission)
    start = initial_state(mission.vehicles[0], trajectory.p_at(0))
    ready, stop_harness = asyncio.Event(), asyncio.Event()
    options = SitlOptions(autopilot="px4", vehicle_url=f"udpout://127.0.0.1:{vehicle_port}",
                          target_url=f"udpout://127.0.0.1:{target_port}",
                          target_start="offboard")
    harness = asyncio.create_task(run_sitl(mission, trajectory, start, options=options,
                                           ready=lambda _h: ready.set(), stop=stop_harness))
    try:
        await asyncio.wait_for(ready.wait(), 10.0)
        config = RunConfig(mission=mission, vehicle_url=f"udpin://127.0.0.1:{vehicle_port}",
                           target_url=f"udpin://127.0.0.1:{target_port}",
                           rate_hz=mission.link.setpoint_rate_hz, signing_state_path=None)
        report = await asyncio.wait_for(run_companion(config), mission.max_time_s + 60.0)
    finally:
        stop_harness.set()
        await asyncio.wait_for(harness, 10.0)
    return report.summary()


def main(path: Path) -> int:
    summary = asyncio.run(fly(path))
    vehicle = summary["vehicles"][0]
    print(json.dumps({"outcome": summary["outcome"], "time_s": vehicle["time_s"],
                      "miss_distance_m": vehicle["miss_distance_m"],
                      "setpoints_sent": summary["link"]["setpoints_sent"]}, indent=2))
    return 0 if summary["outcome"] == "intercepted" else 1


if __name__ == "__main__":
    raise SystemExit(main(Path(sys.argv[1]) if len(sys.argv) > 1 else DEMO))
