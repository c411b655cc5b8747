"""The asyncio shell of the SITL harness (``parnav sitl``, ``docs/spec/cli.md``).

It owns the two links (vehicle and target: :class:`~sitl_harness.wire.Wire`, a UDP
socket of :mod:`sitl_harness.udp` with its parser, packer, signing and faults), feeds
what they parse to the sans-I/O cores
(:class:`~sitl_harness.autopilot.SimulatedAutopilot`,
:class:`~sitl_harness.target_publisher.TargetPublisher`), packs their output with its
own ``MAVLink`` instance per system (MAVLink 2) and passes every datagram, both ways,
through a :class:`~sitl_harness.faults.FaultInjector`. Delayed datagrams wait in a heap
and go out from the tick. The cores run on a fixed tick (200 Hz by default) with
bounded work per tick; their clock is ``loop.time()`` (monotonic) times ``time_scale``.

The mission is taken as an argument and read duck-typed
(``companion.mission.model.Mission``): this package must not import ``companion``
(``tests/test_architecture.py``); the CLI builds the mission, target trajectory and
initial vehicle state and passes them in, with :class:`~sitl_harness.options.SitlOptions`.

Programmatic use::

    harness = SitlHarness(mission, trajectory, initial_state, SitlOptions(...))
    await harness.open()            # sockets bound: harness.vehicle_address ...
    await harness.run(stop_event)   # until stop_event is set or the task is cancelled
    harness.close(); harness.summary()

or ``await run_sitl(mission, trajectory, initial_state, ..., ready=cb, stop=event)``.
"""

from __future__ import annotations

import asyncio
import contextlib
import heapq
import json
import signal
import sys
from collections.abc import Callable
from dataclasses import asdict
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from guidance.geodesy import GeodeticOrigin
from sitl_harness.autopilot import AutopilotConfig, SimulatedAutopilot
from sitl_harness.contact import ContactMonitor, occupancy_of
from sitl_harness.faults import FaultConfig
from sitl_harness.models.measurement import MeasurementModel
from sitl_harness.models.target import TargetTrajectory
from sitl_harness.models.vehicle import VehicleState
from sitl_harness.options import (
    DEFAULT_MAX_ACCEL_M_S2,
    DEFAULT_TIME_CONSTANT_S,
    SitlOptions,
    vehicle_dynamics,
)
from sitl_harness.signing_clock import SigningClock
from sitl_harness.target_publisher import TargetPublisher, TargetPublisherConfig
from sitl_harness.udp import Address, EndpointError, UdpLink, parse_url
from sitl_harness.wire import MAX_BEHIND_S, Wire

__all__ = [
    "DEFAULT_MAX_ACCEL_M_S2",
    "DEFAULT_TIME_CONSTANT_S",
    "MAX_BEHIND_S",
    "MAX_PENDING",
    "Ready",
    "SitlHarness",
    "SitlOptions",
    "run_sitl",
    "sitl_command",
    "tick_loop",
]

MAX_PENDING = 20_000  # delayed datagrams in flight (latency faults)

Ready = asyncio.Event | Callable[["SitlHarness"], None] | None


class SitlHarness:
    """The simulated vehicle and target on two loopback UDP endpoints."""

    def __init__(self, mission: Any, trajectory: TargetTrajectory,
                 initial_state: VehicleState, options: SitlOptions | None = None) -> None:
        self.options = o = options or SitlOptions()
        self.mission = mission
        link = mission.link
        origin = GeodeticOrigin(*link.origin)
        tau, acc = vehicle_dynamics(mission, o)
        occupancy = occupancy_of(mission)
        self.contact: ContactMonitor | None = None
        if occupancy is not None:
            self.contact = ContactMonitor(occupancy, mission.vehicles[o.vehicle_index].radius_m)
        self.autopilot = SimulatedAutopilot(
            initial_state,
            AutopilotConfig(dialect=o.autopilot, system_id=o.system_id, origin=origin,
                            limits=mission.vehicles[o.vehicle_index].limits,
                            time_constant_s=tau,
                            max_accel_m_s2=acc),
            start=o.start, on_step=None if self.contact is None else self.contact.on_step,
            on_setpoint=None if self.contact is None else self.contact.on_setpoint)
        if self.contact is not None:
            self.contact.announce = self.autopilot.announce
        target_id = o.target_system_id or link.target_system_id
        self.publisher = TargetPublisher(
            trajectory, MeasurementModel(mission.target.measurement, trajectory),
            TargetPublisherConfig(system_id=target_id, message=o.target_message,
                                  target_start=o.target_start, origin=origin,
                                  dropouts_s=o.faults.target_dropouts))
        key = o.key_for(mission)
        self.signed = key is not None
        self.signing_clock = SigningClock(o.signing_state if self.signed else None)
        self._vehicle = Wire("vehicle", parse_url(o.vehicle_url), o.system_id, 1, o.faults, 0,
                              key, self.signing_clock)
        self._target = Wire("target", parse_url(o.target_url), target_id, 1, o.faults, 2, key,
                             self.signing_clock)
        self._pending: list[tuple[float, int, str, Wire, bytes]] = []
        self._seq = 0
        self._dropped_pending = 0
        self._loop: asyncio.AbstractEventLoop | None = None
        self._t0 = 0.0
        self.ticks = 0
        self.late_ticks = 0
        # called with (harness, message, wall_s) for every message the vehicle sends
        self.on_vehicle_message: Callable[[SitlHarness, Any, float], None] | None = None

    # ------------------------------------------------------------------ lifecycle
    async def open(self) -> None:
        """Bind both sockets; raises OSError (e.g. port in use)."""
        self._loop = asyncio.get_running_loop()
        self._t0 = self._loop.time()
        try:
            self._vehicle.udp = await UdpLink.open(
                self._vehicle.endpoint, lambda d, a: self._on_datagram(self._vehicle, d, a))
            self._target.udp = await UdpLink.open(
                self._target.endpoint, lambda d, a: self._on_datagram(self._target, d, a))
        except BaseException:
            self.close()
            raise
        self.publisher.start(self.sim_time())

    def close(self) -> None:
        for w in (self._vehicle, self._target):
            if w.udp is not None:
                w.udp.close()
        self.signing_clock.close()

    async def run(self, stop: asyncio.Event | None = None) -> None:
        """Tick until ``stop`` is set or the task is cancelled (then the sockets close)."""
        assert self._loop is not None, "open() first"
        try:
            await tick_loop(self.tick, self.options.tick_hz, stop, [self])
        finally:
            self.close()

    @property
    def vehicle_address(self) -> Address:
        assert self._vehicle.udp is not None
        return self._vehicle.udp.local_address

    @property
    def target_address(self) -> Address:
        assert self._target.udp is not None
        return self._target.udp.local_address

    def wall_of(self, sim_s: float) -> float:
        """The loop time of a simulation time (the inverse of :meth:`sim_time`)."""
        return self._t0 + sim_s / self.options.time_scale

    def sim_time(self, wall_s: float | None = None) -> float:
        assert self._loop is not None
        wall = self._loop.time() if wall_s is None else wall_s
        return (wall - self._t0) * self.options.time_scale

    # ------------------------------------------------------------------ the loop
    def tick(self, wall_s: float) -> None:
        self.ticks += 1
        self._flush_pending(wall_s)
        sim = self.sim_time(wall_s)
        ap = self.autopilot
        if (self.options.target_start == "offboard" and self.publisher.engaged_at_s is None
                and ap.engaged_at_s is not None):
            self.publisher.engage(ap.engaged_at_s)
        for msg in ap.tick(sim):
            self._send(self._vehicle, msg, wall_s)
            if self.on_vehicle_message is not None:
                self.on_vehicle_message(self, msg, wall_s)
        for msg in self.publisher.tick(sim):
            self._send(self._target, msg, wall_s)

    def _on_datagram(self, wire: Wire, data: bytes, addr: Address) -> None:
        assert self._loop is not None
        now = self._loop.time()
        for at, d in wire.fault_in.process(data, now):
            if at <= now:
                self._feed(wire, d, now)
            else:
                self._push(at, "in", wire, d)
        if wire is self._vehicle:  # answer at once (acks, parameter echoes)
            for msg in self.autopilot.take_outgoing():
                self._send(wire, msg, now)

    def _feed(self, wire: Wire, data: bytes, wall_s: float) -> None:
        sim = self.sim_time(wall_s)
        core = self.autopilot if wire is self._vehicle else self.publisher
        for msg in wire.parse(data):
            core.receive(msg, sim)

    def send_peer(self, msg: mavlink.MAVLink_message, system_id: int, wall_s: float) -> None:
        """Forward another vehicle's message (as system ``system_id``) on the target
        wire, with this link's faults and signing: the fleet's router."""
        self._send(self._target, msg, wall_s, system_id)

    def _send(self, wire: Wire, msg: mavlink.MAVLink_message, wall_s: float,
              as_system: int | None = None) -> None:
        for at, d in wire.fault_out.process(wire.pack(msg, as_system), wall_s):
            if at <= wall_s:
                assert wire.udp is not None
                wire.udp.send(d)
            else:
                self._push(at, "out", wire, d)

    def _push(self, at: float, direction: str, wire: Wire, data: bytes) -> None:
        if len(self._pending) >= MAX_PENDING:
            self._dropped_pending += 1
            return
        self._seq += 1
        heapq.heappush(self._pending, (at, self._seq, direction, wire, data))

    def _flush_pending(self, wall_s: float) -> None:
        while self._pending and self._pending[0][0] <= wall_s:
            _, _, direction, wire, data = heapq.heappop(self._pending)
            if direction == "out":
                assert wire.udp is not None
                wire.udp.send(data)
            else:
                self._feed(wire, data, wall_s)  # replies leave with this tick

    # ------------------------------------------------------------------ report
    def summary(self) -> dict[str, Any]:
        """Counters for the run summary (JSON-serialisable)."""
        ap = self.autopilot
        links = {}
        for w in (self._vehicle, self._target):
            links[w.name] = {
                "url": w.endpoint.url,
                "socket": asdict(w.udp.counters) if w.udp is not None else None,
                "datagrams_parsed": w.datagrams_in, "truncated": w.truncated,
                "signed": self.signed, "auth_rejected": w.auth_rejected,
                "auth_rejected_by": dict(w.auth_rejected_by),
                "faults_out": asdict(w.fault_out.counters),
                "faults_in": asdict(w.fault_in.counters),
            }
        return {
            "autopilot": ap.dialect,
            "mode": ap.mode,
            "armed": ap.armed,
            "landed_state": ap.landed_state,
            "position_enu_m": [round(float(x), 4) for x in ap.position_enu],
            "engaged_at_s": ap.engaged_at_s,
            "vehicle": ap.counters,
            "target": self.publisher.counters,
            "links": links,
            "ticks": self.ticks,
            "late_ticks": self.late_ticks,
            "delayed_dropped": self._dropped_pending,
            "obstacles": None if self.contact is None else self.contact.summary(),
        }


async def tick_loop(tick: Callable[[float], None], tick_hz: float,
                    stop: asyncio.Event | None, harnesses: list[SitlHarness]) -> None:
    """Call ``tick(loop_time)`` at ``tick_hz`` on a fixed grid until ``stop`` is set; a
    tick that overruns the grid restarts it and counts as late in every harness."""
    loop = asyncio.get_running_loop()
    period = 1.0 / tick_hz
    next_t = loop.time()
    while stop is None or not stop.is_set():
        tick(loop.time())
        next_t += period
        delay = next_t - loop.time()
        if delay < 0.0:
            for h in harnesses:
                h.late_ticks += 1
            next_t = loop.time()
            delay = 0.0
        await asyncio.sleep(delay)


async def run_sitl(mission: Any, trajectory: TargetTrajectory, initial_state: VehicleState,
                   *, autopilot: str = "px4",
                   vehicle_url: str = "udpout://127.0.0.1:14540",
                   target_url: str = "udpout://127.0.0.1:14560",
                   start: str = "air", target_start: str = "offboard",
                   faults: FaultConfig | None = None,
                   time_constant_s: float | None = None, max_accel_m_s2: float | None = None,
                   ready: Ready = None, stop: asyncio.Event | None = None,
                   time_scale: float = 1.0, options: SitlOptions | None = None,
                   ) -> dict[str, Any]:
    """Run the harness until ``stop`` is set (or the task is cancelled); its summary.

    ``ready`` is set (an ``asyncio.Event``) or called with the :class:`SitlHarness`
    (a callable) once both sockets are open. ``options``, when given, replaces the
    keyword settings.
    """
    opts = options or SitlOptions(
        autopilot=autopilot, vehicle_url=vehicle_url, target_url=target_url, start=start,
        target_start=target_start, faults=faults or FaultConfig(),
        time_constant_s=time_constant_s, max_accel_m_s2=max_accel_m_s2,
        time_scale=time_scale)
    harness = SitlHarness(mission, trajectory, initial_state, opts)
    await harness.open()
    if isinstance(ready, asyncio.Event):
        ready.set()
    elif ready is not None:
        ready(harness)
    await harness.run(stop)
    return harness.summary()


def sitl_command(mission: Any, trajectory: TargetTrajectory, initial_state: VehicleState,
                 options: SitlOptions) -> int:
    """``parnav sitl``: run until SIGINT / SIGTERM; ``ready`` on stderr once listening.

    Exit status: 0 after a signal, 2 for a bad URL, 1 when a socket cannot be opened.
    On exit one line ``sitl summary: {json}`` goes to stderr.
    """
    try:
        parse_url(options.vehicle_url)
        parse_url(options.target_url)
    except EndpointError as exc:
        print(f"parnav sitl: {exc}", file=sys.stderr)
        return 2

    summary: dict[str, Any] = {}

    async def main() -> None:
        loop = asyncio.get_running_loop()
        stop = asyncio.Event()
        for sig in (signal.SIGINT, signal.SIGTERM):
            loop.add_signal_handler(sig, stop.set)
        try:
            summary.update(await run_sitl(
                mission, trajectory, initial_state, options=options,
                ready=lambda _h: print("ready", file=sys.stderr, flush=True), stop=stop))
        finally:
            for sig in (signal.SIGINT, signal.SIGTERM):
                with contextlib.suppress(Exception):
                    loop.remove_signal_handler(sig)

    try:
        asyncio.run(main())
    except OSError as exc:
        print(f"parnav sitl: cannot open a socket: {exc}", file=sys.stderr)
        return 1
    print(f"sitl summary: {json.dumps(summary, default=str)}", file=sys.stderr, flush=True)
    return 0
