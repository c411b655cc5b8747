"""parnav's companion application: the mission file, the navigation step and its callers.

The public API, for use from Python (``examples/`` shows each in a short script):

* load a mission: :func:`load_mission` (``docs/spec/mission-format.md``);
* run the step: :func:`nav_params` and :func:`nav_step`, or a stateful :class:`Navigator`;
* simulate an engagement offline: :func:`simulate`;
* run a Monte Carlo campaign: :func:`plan_from_file` and :func:`run_campaign`;
* run the companion against an autopilot (or the SITL harness): :class:`RunConfig` and
  :func:`run_companion` (asyncio);
* the command line: :func:`main` (``parnav``, ``docs/spec/cli.md``).

The sub-packages, bottom to top (``docs/architecture.md``; the layering is enforced by
``tests/test_architecture.py``): ``mission``, ``mavlink`` (sans-I/O), ``navigation``,
``link`` (asyncio shells), ``sim``, ``campaign``, ``daemon``, ``cli``.
"""

from __future__ import annotations

from importlib import metadata

from companion.campaign import CampaignResult, plan_from_file, run_campaign
from companion.cli import main
from companion.daemon import RunConfig, RunReport, run_companion
from companion.mission import Mission, MissionError, load_mission, parse_mission_text
from companion.navigation import (
    Navigator,
    NavParams,
    NavStep,
    initial_state,
    nav_params,
    nav_step,
    occupancy_for,
    target_trajectory,
)
from companion.sim import SimulationResult, simulate

try:
    __version__ = metadata.version("parnav")
except metadata.PackageNotFoundError:  # run from a source tree that was never installed
    __version__ = "0+unknown"

__all__ = [
    "CampaignResult",
    "Mission",
    "MissionError",
    "NavParams",
    "NavStep",
    "Navigator",
    "RunConfig",
    "RunReport",
    "SimulationResult",
    "__version__",
    "initial_state",
    "load_mission",
    "main",
    "nav_params",
    "nav_step",
    "occupancy_for",
    "parse_mission_text",
    "plan_from_file",
    "run_campaign",
    "run_companion",
    "simulate",
    "target_trajectory",
]
