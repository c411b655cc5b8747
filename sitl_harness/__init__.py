"""The SITL harness: a simulated PX4 / ArduPilot vehicle and a target tracker on UDP, for
the companion to fly against (``parnav sitl``, ``docs/spec/cli.md``; the MAVLink they
speak: ``docs/spec/mavlink-notes.md``).

Sans-I/O cores, driven with the time by their caller:

- :mod:`sitl_harness.autopilot`: :class:`SimulatedAutopilot` (modes, commands,
  parameters, setpoints, telemetry) over the vehicle model of :mod:`sitl_harness.models`;
- :mod:`sitl_harness.target_publisher`: :class:`TargetPublisher`, the mission's target
  as FOLLOW_TARGET or GLOBAL_POSITION_INT;
- :mod:`sitl_harness.faults`: :class:`FaultInjector`, seeded link faults;
- :mod:`sitl_harness.contact`: :class:`ContactMonitor`, swept-volume obstacle contact;
- :mod:`sitl_harness.worlds`: :func:`random_world` / :func:`world_family`, seeded
  obstacle missions (walls with gaps, U-traps, mazes, clutter) as plain mappings.

The asyncio shell: :mod:`sitl_harness.server` (:class:`SitlHarness`, :func:`run_sitl`,
:func:`sitl_command`) with its settings (:mod:`sitl_harness.options`), links
(:mod:`sitl_harness.wire`, :mod:`sitl_harness.udp`, :mod:`sitl_harness.signing_clock`)
and :mod:`sitl_harness.fleet` (one harness per mission vehicle). The package imports
``guidance``, ``estimation`` and ``obstacles``, never ``companion``.
"""

from sitl_harness.autopilot import AutopilotConfig, SimulatedAutopilot
from sitl_harness.contact import ContactMonitor, occupancy_of
from sitl_harness.faults import FaultConfig, FaultCounters, FaultInjector, mavlink_message_id
from sitl_harness.fleet import SitlFleet, run_fleet
from sitl_harness.options import SitlOptions
from sitl_harness.server import SitlHarness, run_sitl, sitl_command, tick_loop
from sitl_harness.signing_clock import SigningClock, signing_now
from sitl_harness.target_publisher import TargetPublisher, TargetPublisherConfig
from sitl_harness.udp import Address, Endpoint, EndpointError, LinkCounters, UdpLink, parse_url
from sitl_harness.wire import SigningParser, Wire
from sitl_harness.worlds import KINDS as WORLD_KINDS
from sitl_harness.worlds import random_world, world_family

__all__ = [
    "WORLD_KINDS",
    "Address",
    "AutopilotConfig",
    "ContactMonitor",
    "Endpoint",
    "EndpointError",
    "FaultConfig",
    "FaultCounters",
    "FaultInjector",
    "LinkCounters",
    "SigningClock",
    "SigningParser",
    "SimulatedAutopilot",
    "SitlFleet",
    "SitlHarness",
    "SitlOptions",
    "TargetPublisher",
    "TargetPublisherConfig",
    "UdpLink",
    "Wire",
    "mavlink_message_id",
    "occupancy_of",
    "parse_url",
    "random_world",
    "run_fleet",
    "run_sitl",
    "signing_now",
    "sitl_command",
    "tick_loop",
    "world_family",
]
