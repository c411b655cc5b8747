"""Several simulated vehicles against one target: one harness per vehicle.

Each mission vehicle ``i`` gets its own :class:`~sitl_harness.server.SitlHarness`:
its own autopilot with MAVLink system id ``mission.vehicle_system_ids()[i]`` on its
own vehicle endpoint, and its own target endpoint, so one companion per vehicle
connects exactly as to a single-vehicle harness. What they share:

* **the target**: every harness publishes the same trajectory, and it starts moving
  for all at once, when the first vehicle engages (``target_start: offboard``);
* **the peers**: each vehicle's GLOBAL_POSITION_INT is forwarded, under its own system
  id, on every *other* harness's target wire, with that link's faults and signing, as
  a MAVLink router (or a ground station relaying a swarm) would. A companion flying
  ``arrival: synchronous`` plans with them (:mod:`companion.daemon.run`).

One loop ticks all harnesses at ``tick_hz``.
"""

from __future__ import annotations

import asyncio
import contextlib
from dataclasses import replace
from typing import Any

from sitl_harness.models.target import TargetTrajectory
from sitl_harness.models.vehicle import VehicleState
from sitl_harness.server import SitlHarness, SitlOptions, tick_loop

PEER_MESSAGE = "GLOBAL_POSITION_INT"


class SitlFleet:
    """``harnesses[i]`` simulates ``mission.vehicles[i]``."""

    def __init__(self, mission: Any, trajectory: TargetTrajectory,
                 initial_states: list[VehicleState], options: list[SitlOptions]) -> None:
        if not len(initial_states) == len(options) == len(mission.vehicles):
            raise ValueError("one initial state and one SitlOptions per mission vehicle")
        ids = mission.vehicle_system_ids()
        self.harnesses = [
            SitlHarness(mission, trajectory, state,
                        replace(opt, vehicle_index=i, system_id=ids[i]))
            for i, (state, opt) in enumerate(zip(initial_states, options, strict=True))]
        for h in self.harnesses:
            h.on_vehicle_message = self._forward
        self.forwarded = 0

    def _forward(self, source: SitlHarness, msg: Any, wall_s: float) -> None:
        if msg.get_type() != PEER_MESSAGE:
            return
        for h in self.harnesses:
            if h is not source:
                h.send_peer(msg, source.options.system_id, wall_s)
                self.forwarded += 1

    async def open(self) -> None:
        opened: list[SitlHarness] = []
        try:
            for h in self.harnesses:
                await h.open()
                opened.append(h)
        except BaseException:
            for h in opened:
                h.close()
            raise

    def close(self) -> None:
        for h in self.harnesses:
            h.close()

    def tick(self, wall_s: float) -> None:
        # the shared target starts with the first vehicle to engage (each harness
        # keeps its own simulation clock: convert through the wall clock)
        engaged = [h.wall_of(h.autopilot.engaged_at_s) for h in self.harnesses
                   if h.autopilot.engaged_at_s is not None]
        if engaged:
            t0_wall = min(engaged)
            for h in self.harnesses:
                if (h.options.target_start == "offboard"
                        and h.publisher.engaged_at_s is None):
                    h.publisher.engage(h.sim_time(t0_wall))
        for h in self.harnesses:
            h.tick(wall_s)

    async def run(self, stop: asyncio.Event | None = None) -> None:
        """Tick all until ``stop`` is set or the task is cancelled (then close)."""
        try:
            await tick_loop(self.tick, self.harnesses[0].options.tick_hz, stop,
                            self.harnesses)
        finally:
            self.close()

    def summary(self) -> dict[str, Any]:
        return {"vehicles": [h.summary() for h in self.harnesses],
                "peer_messages_forwarded": self.forwarded}


async def run_fleet(mission: Any, trajectory: TargetTrajectory,
                    initial_states: list[VehicleState], options: list[SitlOptions], *,
                    ready=None, stop: asyncio.Event | None = None) -> dict[str, Any]:
    """Run the fleet until ``stop``; its summary. ``ready(fleet)`` once all are open."""
    fleet = SitlFleet(mission, trajectory, initial_states, options)
    await fleet.open()
    if ready is not None:
        with contextlib.suppress(Exception):
            ready(fleet)
    await fleet.run(stop)
    return fleet.summary()


__all__ = ["PEER_MESSAGE", "SitlFleet", "run_fleet"]
