"""The daemon's engagement loop against a fake vehicle and target link: the data path
runs one way (the telemetry event's sample is the step's input, converted to ENU once),
the link's delay enters the step as an input (the guard's configuration is never
changed), and a stop requested by a signal ends with a zero setpoint and a hold."""

from __future__ import annotations

import asyncio

import numpy as np
from helpers.paths import MISSIONS

from companion.daemon.engagement import EngagementLoop, EventSink, FenceWatch, VehicleSample
from companion.daemon.report import RunConfig, RunReport
from companion.daemon.safe_stop import SafeStop
from companion.link.interface import VehicleStatus
from companion.mavlink.events import TargetMeasurement, VehicleTelemetry
from companion.mission.loader import load_mission
from companion.navigation.navigator import Navigator, make_estimator
from companion.navigation.scoring import EngagementScore
from companion.navigation.step import nav_params
from companion.navigation.world import guard_for, occupancy_for
from guidance.frames import ned_to_enu

PERIOD_S = 0.02


class FakeVehicle:
    """Telemetry every period, modes granted at once; records what was commanded."""

    backend = "fake"

    def __init__(self) -> None:
        self.mode = "hold"
        self.sent: list[np.ndarray] = []
        self.commands: list[str] = []
        self.samples: list[VehicleTelemetry] = []
        self._latest: VehicleTelemetry | None = None
        self.rtt_s: float | None = None

    @property
    def status(self) -> VehicleStatus:
        return VehicleStatus(True, True, self.mode, False, "px4", 0.0, link_rtt_s=self.rtt_s,
                             link_loss=None if self.rtt_s is None else 0.0)

    def latest_telemetry(self) -> VehicleTelemetry | None:
        return self._latest

    async def wait_telemetry(self, timeout_s: float) -> VehicleTelemetry:
        await asyncio.sleep(min(PERIOD_S, timeout_s))
        loop = asyncio.get_running_loop()
        n = len(self.samples)
        self._latest = VehicleTelemetry(loop.time(), np.array([0.0, 0.1 * n, -30.0]),
                                        np.array([0.0, 5.0, 0.0]))
        self.samples.append(self._latest)
        return self._latest

    def send_velocity_ned(self, v_ned_m_s, yaw_rad=None) -> float:
        self.sent.append(np.asarray(v_ned_m_s, dtype=float))
        self.commands.append("setpoint")
        return asyncio.get_running_loop().time()

    async def start_offboard(self, timeout_s: float) -> None:
        self.mode = "offboard"
        self.commands.append("offboard")

    async def hold(self, timeout_s: float) -> None:
        self.mode = "hold"
        self.commands.append("hold")

    async def land(self, timeout_s: float) -> None:
        self.commands.append("land")

    async def rtl(self, timeout_s: float) -> None:
        self.commands.append("rtl")

    def statustext(self, text: str, severity: int = 6) -> None:
        pass


class FakeTarget:
    def latest_target(self) -> TargetMeasurement:
        now = asyncio.get_running_loop().time()
        return TargetMeasurement(now, 0, np.array([200.0, 150.0, 60.0]), np.zeros(3), None,
                                 None, "FOLLOW_TARGET")

    def peers(self) -> dict:
        return {}


def _fly(mission_file: str, stop_after_steps: int, rtt_s: float | None = None):
    mission = load_mission(MISSIONS / mission_file)
    spec = mission.vehicles[0]
    occ = occupancy_for(mission)
    guard = guard_for(mission, spec, occ, lagged=True, stop_time=1.0)
    nav = Navigator(nav_params(spec, PERIOD_S, guard=guard),
                    make_estimator(mission.target.measurement, exact=False))
    vehicle, target = FakeVehicle(), FakeTarget()
    vehicle.rtt_s = rtt_s
    report = RunReport(mission, nav.params.law.name, spec.name)
    inputs = []

    async def main() -> None:
        stop = asyncio.Event()
        events = EventSink(None, vehicle, asyncio.get_running_loop())
        loop = EngagementLoop(RunConfig(mission, "udpin://:0", "udpin://:0"), vehicle, target,
                              nav, report, None, events, stop, PERIOD_S, None,
                              EngagementScore(mission.capture_radius_m, occ, spec.radius_m),
                              SafeStop(vehicle, events))
        step_input = loop._step_input

        def recorded(*args):
            inp = step_input(*args)
            inputs.append(inp)
            if len(inputs) >= stop_after_steps:
                stop.set()
            return inp

        loop._step_input = recorded  # type: ignore[method-assign]
        await asyncio.wait_for(loop.run(), 20.0)

    asyncio.run(main())
    return vehicle, report, inputs, guard


def test_the_step_input_is_the_telemetry_events_sample_in_enu():
    vehicle, report, inputs, _ = _fly("demo.yaml", stop_after_steps=5)
    assert len(inputs) == 5 and report.guidance_steps == 5
    for inp in inputs:
        assert any(inp.sample.telemetry is s for s in vehicle.samples)
        np.testing.assert_array_equal(inp.sample.p_enu_m, ned_to_enu(inp.sample.telemetry.p_ned_m))
        np.testing.assert_array_equal(inp.sample.v_enu_m_s,
                                      ned_to_enu(inp.sample.telemetry.v_ned_m_s))
        np.testing.assert_array_equal(inp.p_enu_m, inp.sample.position_at(inp.now_s))
    assert [inp.k for inp in inputs] == list(range(5))
    assert report.miss_distance_m < np.inf and report.path_length_m > 0.0


def test_a_signal_ends_with_a_zero_setpoint_and_the_autopilots_hold():
    vehicle, report, _, _ = _fly("demo.yaml", stop_after_steps=3)
    assert report.outcome == "stopped_by_signal"
    last_setpoint = max(i for i, c in enumerate(vehicle.commands) if c == "setpoint")
    assert vehicle.commands[last_setpoint + 1:] == ["hold"]
    np.testing.assert_array_equal(vehicle.sent[-1], np.zeros(3))


def test_the_link_delay_is_an_input_and_the_guard_config_stays():
    _, report, inputs, guard = _fly("obstacles/wall_gap.yaml", stop_after_steps=3, rtt_s=0.3)
    assert [inp.extra_stop_s for inp in inputs] == [0.3, 0.3, 0.3]
    assert report.link_rtt_max_s == 0.3
    assert guard.config.stop_time_s == 1.0


def test_a_sample_is_converted_once():
    tel = VehicleTelemetry(1.0, np.array([1.0, 2.0, -3.0]), np.array([0.5, 0.0, -1.0]))
    sample = VehicleSample.of(tel)
    np.testing.assert_array_equal(sample.p_enu_m, [2.0, 1.0, 3.0])
    np.testing.assert_array_equal(sample.position_at(1.5), [2.0, 1.25, 3.5])


def test_the_fence_watch_fires_once_measured_outside_after_inside():
    """A late step can carry the vehicle past the fence between two setpoints (the
    core only checks one period's flight): the measured position triggers it."""
    watch = FenceWatch.of(np.array([[-10.0, -10.0, 0.0], [60.0, 60.0, 80.0]]))
    assert not watch.outside(np.array([-20.0, 0.0, 30.0]))  # starts outside: not yet
    assert not watch.outside(np.array([0.0, 0.0, 30.0]))
    assert not watch.outside(np.array([60.0, 60.0, 80.0]))  # on the boundary: inside
    assert watch.outside(np.array([75.0, 10.0, 30.0]))  # skipped past the fence
