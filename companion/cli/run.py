"""``parnav run`` and ``parnav demo``: the daemon from the command line.

``run`` connects to an autopilot (or the SITL harness) and a target source and flies
the mission's first vehicle. ``demo`` starts the SITL harness and the companion in one
process over loopback UDP on free ports, flies the demo mission, prints the result
table, writes the plot and the logs, and exits 0 only on intercept.

Exit status of ``run`` (:func:`run_exit_status`): 0 when the run ended in order
(intercept, ``max_time``, the pilot took over, SIGINT / SIGTERM, a target or geofence
failsafe) with the vehicle left in a commanded hold or with the pilot; 1 when the vehicle
link was lost, the autopilot refused OFFBOARD / GUIDED, the take-off failed or the daemon
ended on an exception (outcome ``error``: the hold was commanded first, the summary says
why in ``error``). Bad input is exit 2, before anything is sent (``companion.cli.args``).
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import signal
import socket
import sys
from collections.abc import Awaitable, Callable
from pathlib import Path
from typing import Any, TextIO, TypeVar

import numpy as np

from companion.cli.args import (
    MAX_CONNECT_TIMEOUT_S,
    MAX_RATE_HZ,
    MAX_TAKEOFF_ALT_M,
    MIN_RATE_HZ,
    MIN_TAKEOFF_ALT_M,
    connect_timeout,
    link_url,
    output_dir,
    setpoint_rate,
    takeoff_altitude,
)
from companion.cli.common import BadInput, json_text
from companion.daemon.run import RunConfig, RunReport, run_companion
from companion.link.factory import LinkUrlError, parse_link_url
from companion.mavlink.signing import DEFAULT_STATE_PATH, SigningStateError, check_signing_state
from companion.mission.model import Mission
from companion.navigation.outcomes import Outcome
from companion.navigation.scenario import initial_state, target_trajectory
from companion.sim.offline import SimulationResult, VehicleRun
from companion.sim.plot import plot_results
from sitl_harness.faults import FaultConfig
from sitl_harness.fleet import run_fleet
from sitl_harness.server import SitlOptions, run_sitl

__all__ = ["DEMO_MISSION", "LOG_FILES", "RUNTIME_FAILURES", "add_run_parsers",
           "check_signing_state_flag", "cmd_demo", "cmd_run", "demo_engagement",
           "demo_fleet_engagement", "fleet_summary", "run_exit_status"]

DEMO_MISSION = Path(__file__).resolve().parents[2] / "config" / "missions" / "demo.yaml"

_T = TypeVar("_T")

# the outcomes of `parnav run` that are runtime failures (exit 1, docs/spec/cli.md)
RUNTIME_FAILURES = (Outcome.VEHICLE_LINK_LOST, Outcome.OFFBOARD_REFUSED, Outcome.TAKEOFF_FAILED,
                    Outcome.ERROR)


# the files the daemon writes in `--log DIR` (companion/daemon/run.py)
LOG_FILES = ("flight.jsonl", "flight.tlog")


def run_exit_status(report: RunReport) -> int:
    """``parnav run``'s exit status for a finished run: 1 for :data:`RUNTIME_FAILURES`."""
    return 1 if report.outcome in RUNTIME_FAILURES else 0


def add_run_parsers(sub: argparse._SubParsersAction) -> None:
    r = sub.add_parser("run", help="the companion daemon: fly the mission over MAVLink")
    r.add_argument("mission", type=Path)
    r.add_argument("--vehicle", type=link_url, metavar="URL",
                   help="autopilot URL, udpin://HOST:PORT or udpout://HOST:PORT "
                        "(default: mission link)")
    r.add_argument("--target", type=link_url, metavar="URL",
                   help="target source URL (default: mission link)")
    r.add_argument("--rate", type=setpoint_rate, metavar="HZ",
                   help=f"setpoint rate, above {MIN_RATE_HZ:g} and at most {MAX_RATE_HZ:g} "
                        "(default: mission)")
    r.add_argument("--log", type=output_dir, metavar="DIR",
                   help="write flight.jsonl and flight.tlog (the directory is created)")
    r.add_argument("--json", action="store_true", help="print the run summary as JSON")
    r.add_argument("--backend", choices=("pymavlink", "mavsdk"), help="vehicle link backend")
    r.add_argument("--takeoff", type=takeoff_altitude, metavar="ALT",
                   help="arm and take off to ALT metres first if the vehicle is landed "
                        f"({MIN_TAKEOFF_ALT_M:g} to {MAX_TAKEOFF_ALT_M:g})")
    r.add_argument("--vehicle-name", metavar="NAME",
                   help="which mission vehicle this companion flies (default: the first); "
                        "a fleet runs one companion per vehicle")
    r.add_argument("--signing-state", type=Path, metavar="FILE",
                   help="where the outgoing signing timestamp persists (link.signing_key "
                        "set; default ~/.local/state/parnav/signing_ts)")
    r.add_argument("--connect-timeout", type=connect_timeout, default=30.0, metavar="S",
                   help="how long to wait for the vehicle's heartbeat (default 30 s, "
                        f"at most {MAX_CONNECT_TIMEOUT_S:g})")
    r.add_argument("--strict", action="store_true", help="refuse a mission with warnings")

    d = sub.add_parser("demo", help="SITL harness + companion in one process, no setup")
    d.add_argument("mission", type=Path, nargs="?", default=DEMO_MISSION)
    d.add_argument("--json", action="store_true")
    d.add_argument("--autopilot", choices=("px4", "ardupilot"), default="px4")
    d.add_argument("--backend", choices=("pymavlink", "mavsdk"), default="pymavlink")
    d.add_argument("--out", type=output_dir, default=None, metavar="DIR",
                   help="where the plot and logs go (default: out/)")
    d.add_argument("--strict", action="store_true", help="refuse a mission with warnings")


def _free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _print_report(report: RunReport, out: TextIO) -> None:
    s = report.summary()
    v = s["vehicles"][0]
    link = s["link"]
    t, t_star = v["time_s"], v["oracle_time_s"]

    def fmt(x: float | None, spec: str = ".2f") -> str:
        return "-" if x is None else format(x, spec)

    print(f"{'vehicle':<10} {'law':<10} {'intercepted':<11} {'time_s':>8} {'miss_m':>7} "
          f"{'oracle_s':>8} {'t/oracle':>8}", file=out)
    print(f"{v['name']:<10} {v['law']:<10} {'yes' if v['intercepted'] else 'no':<11} "
          f"{fmt(t):>8} {v['miss_distance_m']:>7.3f} {fmt(t_star):>8} "
          f"{fmt(t / t_star if t and t_star else None, '.3f'):>8}", file=out)
    print(f"outcome {report.outcome}; setpoints {link['setpoints_sent']} at "
          f"{link['rate_hz']} Hz; latency p50 {link['latency_ms']['p50']} ms, p99 "
          f"{link['latency_ms']['p99']} ms; failsafes {link['failsafes'] or 'none'}", file=out)
    if report.error:
        print(f"error: {report.error}", file=out)


async def _run_with_signals(coro_factory: Callable[[asyncio.Event], Awaitable[_T]]) -> _T:
    """Await ``coro_factory(stop)`` with SIGINT / SIGTERM setting ``stop``."""
    stop = asyncio.Event()
    loop = asyncio.get_running_loop()
    for sig in (signal.SIGINT, signal.SIGTERM):
        with contextlib.suppress(NotImplementedError, RuntimeError):
            loop.add_signal_handler(sig, stop.set)
    try:
        return await coro_factory(stop)
    finally:
        for sig in (signal.SIGINT, signal.SIGTERM):
            with contextlib.suppress(NotImplementedError, RuntimeError):
                loop.remove_signal_handler(sig)


def check_signing_state_flag(mission: Mission, path: Path | None, flag: str) -> None:
    """A signed mission's signing-state file (``path``, or the default) must be usable before
    any socket opens (:func:`companion.mavlink.signing.check_signing_state`): else exit 2."""
    if mission.link.signing_key is None:
        return
    try:
        check_signing_state(DEFAULT_STATE_PATH if path is None else path)
    except SigningStateError as exc:
        raise BadInput([f"{flag}: {exc}"]) from None


def _run_config(args: argparse.Namespace, mission: Mission) -> RunConfig:
    """The daemon's configuration from the flags and the mission, every value checked (the
    flags at parse time, the mission's link values here): :class:`BadInput` otherwise."""
    link = mission.link
    names = [v.name for v in mission.vehicles]
    if args.vehicle_name is not None and args.vehicle_name not in names:
        raise BadInput([f"parnav run: --vehicle-name {args.vehicle_name!r}: the mission's "
                        f"vehicles are {', '.join(names)}"])
    where = mission.source or mission.name
    for flag, key, url in (("--vehicle", "link.vehicle", args.vehicle or link.vehicle_url),
                           ("--target", "link.target", args.target or link.target_url)):
        try:
            parse_link_url(url)
        except LinkUrlError as exc:  # only the mission's value can be wrong here
            raise BadInput([f"{where}: {key}: {exc} (or pass {flag})"]) from None
    rate = args.rate or link.setpoint_rate_hz
    if not MIN_RATE_HZ < rate <= MAX_RATE_HZ:
        raise BadInput([f"{where}: link.setpoint_rate_hz: {rate!r} is out of range: must be "
                        f"in ({MIN_RATE_HZ:g}, {MAX_RATE_HZ:g}] Hz (or pass --rate)"])
    backend = args.backend or link.backend
    if backend != "pymavlink" and link.signing_key is not None:
        raise BadInput([f"--backend {backend}: MAVLink signing (link.signing_key) needs the "
                        "pymavlink backend"])
    if backend != "pymavlink" and len(mission.vehicles) > 1:
        raise BadInput([f"--backend {backend}: a mission with several vehicles needs the "
                        "pymavlink backend"])
    for name in LOG_FILES:  # what the daemon opens in --log DIR
        if args.log is not None and (args.log / name).exists() and \
                not (args.log / name).is_file():
            raise BadInput([f"--log: {args.log / name} exists and is not a regular file"])
    check_signing_state_flag(mission, args.signing_state, "--signing-state")
    cfg = RunConfig(
        mission=mission, vehicle_url=args.vehicle or link.vehicle_url,
        target_url=args.target or link.target_url, backend=backend,
        rate_hz=rate, log_dir=args.log, takeoff_alt_m=args.takeoff,
        connect_timeout_s=args.connect_timeout,
        vehicle_index=0 if args.vehicle_name is None else names.index(args.vehicle_name))
    if args.signing_state is not None:
        cfg.signing_state_path = args.signing_state
    return cfg


def cmd_run(args: argparse.Namespace, mission: Mission) -> int:
    cfg = _run_config(args, mission)
    report = asyncio.run(_run_with_signals(lambda stop: run_companion(cfg, stop)))
    _print_report(report, sys.stderr if args.json else sys.stdout)
    if args.json:
        print(json_text(report.summary()))
    return run_exit_status(report)


async def demo_engagement(mission: Mission, *, autopilot: str = "px4",
                          backend: str = "pymavlink", log_dir: Path | None = None,
                          faults: FaultConfig | None = None,
                          stop: asyncio.Event | None = None,
                          rate_hz: float | None = None,
                          on_harness: Callable[[Any], None] | None = None, start: str = "air",
                          takeoff_alt_m: float | None = None,
                          signing_state_path: Path | str | None = "default",
                          harness_signing_key: bytes | None = None,
                          harness_unsigned: bool = False,
                          connect_timeout_s: float = 30.0) -> tuple[RunReport, dict[str, Any]]:
    """Harness + companion on free loopback ports, in this event loop.

    ``on_harness(harness)`` is called once the harness's sockets are open (tests use it
    to watch the simulated vehicle or to take it over as a pilot would). Both sides
    sign with the mission's ``link.signing_key`` when it has one;
    ``harness_signing_key`` / ``harness_unsigned`` make the harness a peer with another
    key or none, and ``signing_state_path`` is the companion's timestamp file
    (``"default"``: ``companion.mavlink.signing.DEFAULT_STATE_PATH``)."""
    vport, tport = _free_udp_port(), _free_udp_port()
    traj = target_trajectory(mission)
    init = initial_state(mission.vehicles[0], traj.p_at(0))
    ready, sitl_stop = asyncio.Event(), asyncio.Event()

    def harness_ready(harness: Any) -> None:
        if on_harness is not None:
            on_harness(harness)
        ready.set()

    options = SitlOptions(
        autopilot=autopilot, vehicle_url=f"udpout://127.0.0.1:{vport}",
        target_url=f"udpout://127.0.0.1:{tport}", start=start, target_start="offboard",
        faults=faults or FaultConfig(), signing_key=harness_signing_key,
        unsigned=harness_unsigned)
    sitl = asyncio.create_task(run_sitl(mission, traj, init, options=options,
                                        ready=harness_ready, stop=sitl_stop))
    try:
        await asyncio.wait_for(ready.wait(), 10.0)
        cfg = RunConfig(mission=mission, vehicle_url=f"udpin://127.0.0.1:{vport}",
                        target_url=f"udpin://127.0.0.1:{tport}", backend=backend,
                        rate_hz=rate_hz or mission.link.setpoint_rate_hz, log_dir=log_dir,
                        takeoff_alt_m=takeoff_alt_m, connect_timeout_s=connect_timeout_s)
        if signing_state_path != "default":
            cfg.signing_state_path = None if signing_state_path is None else Path(
                signing_state_path)
        report = await run_companion(cfg, stop)
    finally:
        sitl_stop.set()
        harness_summary: dict[str, Any] | None
        try:
            harness_summary = await asyncio.wait_for(sitl, 10.0)
        except Exception:
            sitl.cancel()
            harness_summary = None
    return report, harness_summary if isinstance(harness_summary, dict) else {}


async def demo_fleet_engagement(mission: Mission, *, autopilot: str = "px4",
                                log_dir: Path | None = None, faults: FaultConfig | None = None,
                                stop: asyncio.Event | None = None,
                                rate_hz: float | None = None,
                                connect_timeout_s: float = 30.0,
                                ) -> tuple[list[RunReport], dict[str, Any]]:
    """A fleet harness (one simulated vehicle per mission vehicle, each its own system
    id and ports, :mod:`sitl_harness.fleet`) and one companion per vehicle, all in this
    event loop on loopback. With ``arrival: synchronous`` the companions plan a common
    arrival from the peers' positions the fleet forwards."""
    n = len(mission.vehicles)
    ports = [(_free_udp_port(), _free_udp_port()) for _ in range(n)]
    traj = target_trajectory(mission)
    states = [initial_state(v, traj.p_at(0)) for v in mission.vehicles]
    options = [SitlOptions(autopilot=autopilot, vehicle_url=f"udpout://127.0.0.1:{vp}",
                           target_url=f"udpout://127.0.0.1:{tp}", target_start="offboard",
                           faults=faults or FaultConfig())
               for vp, tp in ports]
    ready, fleet_stop = asyncio.Event(), asyncio.Event()
    fleet = asyncio.create_task(run_fleet(mission, traj, states, options,
                                          ready=lambda f: ready.set(), stop=fleet_stop))
    stop = stop or asyncio.Event()
    try:
        await asyncio.wait_for(ready.wait(), 10.0)
        cfgs = [RunConfig(mission=mission, vehicle_url=f"udpin://127.0.0.1:{vp}",
                          target_url=f"udpin://127.0.0.1:{tp}", vehicle_index=i,
                          rate_hz=rate_hz or mission.link.setpoint_rate_hz,
                          log_dir=None if log_dir is None else log_dir / mission.vehicles[i].name,
                          connect_timeout_s=connect_timeout_s)
                for i, (vp, tp) in enumerate(ports)]
        reports = list(await asyncio.gather(*(run_companion(c, stop) for c in cfgs)))
    finally:
        fleet_stop.set()
        try:
            summary = await asyncio.wait_for(fleet, 10.0)
        except Exception:
            fleet.cancel()
            summary = {}
    return reports, summary


def fleet_summary(reports: list[RunReport]) -> dict[str, Any]:
    """One run-schema object for a fleet: every vehicle, the links pooled (sums, the
    worst latency percentiles, all failsafes) and the arrival spread on the loop clock."""
    parts = [r.summary() for r in reports]
    out = dict(parts[0])
    out["vehicles"] = [p["vehicles"][0] for p in parts]
    links = [p["link"] for p in parts]
    rejected: dict[str, int] = {}
    for ln in links:
        for k, v in ln["rejected"].items():
            rejected[k] = rejected.get(k, 0) + int(v)

    def worst(key: str) -> float | None:
        xs = [ln["latency_ms"][key] for ln in links if ln["latency_ms"].get(key) is not None]
        return max(xs) if xs else None

    out["link"] = {
        "setpoints_sent": sum(ln["setpoints_sent"] for ln in links),
        "rate_hz": min(ln["rate_hz"] for ln in links),
        "latency_ms": {"p50": worst("p50"), "p99": worst("p99"), "max": worst("max")},
        "failsafes": [f for ln in links for f in ln["failsafes"]],
        "received": sum(ln["received"] for ln in links),
        "rejected": rejected,
    }
    at = [r.intercept_loop_s for r in reports if r.intercept_loop_s is not None]
    out["arrival_spread_s"] = (round(max(at) - min(at), 4)
                               if len(at) == len(reports) else None)
    return out


def cmd_demo(args: argparse.Namespace, mission: Mission) -> int:
    if args.out is None:
        try:
            args.out = output_dir("out")
        except argparse.ArgumentTypeError as exc:
            raise BadInput([f"--out: {exc}"]) from None
    out: Path = args.out
    check_signing_state_flag(mission, None, "signing state")
    if len(mission.vehicles) > 1:
        return _demo_fleet(args, mission, out)
    report, _ = asyncio.run(_run_with_signals(lambda stop: demo_engagement(
        mission, autopilot=args.autopilot, backend=args.backend, log_dir=out / "demo_log",
        stop=stop)))
    human = sys.stderr if args.json else sys.stdout
    _print_report(report, human)
    png = out / "demo.png"
    _plot_report(report, mission, png)
    print(f"plot: {png}  log: {report.log_path}", file=human)
    if args.json:
        print(json_text(report.summary()))
    return 0 if report.intercepted else 1


def _demo_fleet(args: argparse.Namespace, mission: Mission, out: Path) -> int:
    """``parnav demo`` of a mission with several vehicles: the fleet harness and one
    companion per vehicle (pymavlink backend)."""
    reports, _ = asyncio.run(_run_with_signals(lambda stop: demo_fleet_engagement(
        mission, autopilot=args.autopilot, log_dir=out / "demo_log", stop=stop)))
    human = sys.stderr if args.json else sys.stdout
    for r in reports:
        _print_report(r, human)
    summary = fleet_summary(reports)
    print(f"arrival ({mission.arrival}): spread {summary['arrival_spread_s']} s; "
          f"logs: {out / 'demo_log'}", file=human)
    if args.json:
        print(json_text(summary))
    return 0 if all(r.intercepted for r in reports) else 1


def _plot_report(report: RunReport, mission: Mission, png: Path) -> None:
    run = VehicleRun(name=report.vehicle_name, law=report.law,
                     intercepted=report.intercepted, time_s=report.time_s,
                     intercept_point_m=report.intercept_point_enu,
                     positions_m=[np.asarray(p) for p in report.positions_enu] or
                     [mission.vehicles[0].position_m])
    traj = target_trajectory(mission)
    n = max(1, round((report.time_s or report.engaged_s) / mission.sample_time_s))
    res = SimulationResult(mission, report.law, [run], traj, n)
    plot_results({f"{report.law} over MAVLink": res}, png, f"{mission.name}: SITL demo")
