"""The ``parnav`` command line (contract: ``docs/spec/cli.md``).

Exit status: 0 done, 2 bad input (invalid mission, bad flag, unreadable file; one
line per problem on stderr, no traceback), 1 runtime failure. With ``--json`` exactly
one JSON object goes to stdout and the human-readable text to stderr.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from importlib import metadata
from pathlib import Path
from typing import TextIO

from companion.cli.args import (
    interval,
    link_delay_ms,
    link_url,
    output_file,
    probability,
    seed,
)
from companion.cli.campaign import add_campaign_parser
from companion.cli.campaign import cmd_campaign as campaign
from companion.cli.common import (
    EXIT_BAD_INPUT,
    EXIT_OK,
    EXIT_RUNTIME,
    BadInput,
    Parser,
    json_text,
    load_checked,
)
from companion.cli.run import add_run_parsers, check_signing_state_flag
from companion.cli.run import cmd_demo as demo
from companion.cli.run import cmd_run as run
from companion.mission.budget import FlightBudget, flight_budget
from companion.mission.model import LAWS, Mission
from companion.navigation.scenario import MissionInputError, initial_state, target_trajectory
from companion.navigation.world import occupancy_for
from companion.sim.csv_log import write_csv_log
from companion.sim.offline import SimulationResult, simulate
from companion.sim.plot import plot_results
from obstacles.occupancy import OccupancyMap
from sitl_harness.faults import FaultConfig
from sitl_harness.server import SitlOptions, sitl_command
from sitl_harness.udp import EndpointError, parse_url

__all__ = ["COMMANDS", "build_parser", "main", "version_text"]


def _law_list(text: str) -> list[str]:
    laws = [s.strip() for s in text.split(",") if s.strip()]
    bad = [s for s in laws if s not in LAWS]
    if bad or not laws:
        raise argparse.ArgumentTypeError(
            f"unknown law(s) {', '.join(bad) or '(none)'}; choose from {', '.join(LAWS)}")
    return laws


def version_text() -> str:
    """What ``parnav --version`` prints: ``parnav <version>`` of the installed distribution."""
    try:
        return f"parnav {metadata.version('parnav')}"
    except metadata.PackageNotFoundError:  # imported from a source tree, not installed
        return "parnav (not installed: unknown version)"


def build_parser() -> argparse.ArgumentParser:
    p = Parser(prog="parnav", description="3-D parallel-navigation interception for drones.")
    p.add_argument("--version", action="version", version=version_text(),
                   help="print parnav and its version, and exit")
    sub = p.add_subparsers(dest="command", required=True, parser_class=Parser)

    v = sub.add_parser("validate", help="check a mission file")
    v.add_argument("mission", type=Path)
    v.add_argument("--json", action="store_true",
                   help="print {\"ok\": true, \"budget\": {...}} on success")
    v.add_argument("--strict", action="store_true", help="refuse a mission with warnings")

    s = sub.add_parser("simulate", help="run the offline engagement (no MAVLink)")
    s.add_argument("mission", type=Path)
    s.add_argument("--law", choices=LAWS, help="override every vehicle's guidance.law")
    s.add_argument("--json", action="store_true", help="print one JSON object on stdout")
    s.add_argument("--strict", action="store_true", help="refuse a mission with warnings")
    s.add_argument("--plot", type=output_file, metavar="PNG",
                   help="write a 3-D figure of the paths")
    s.add_argument("--plot-cells", action="store_true",
                   help="with --plot: also draw the occupied cells of the map")
    s.add_argument("--log", type=output_file, metavar="FILE",
                   help="write a CSV row per step and vehicle")

    c = sub.add_parser("compare", help="run the mission once per law")
    c.add_argument("mission", type=Path)
    c.add_argument("--laws", type=_law_list, default=list(LAWS),
                   help="comma-separated laws (default: all four)")
    c.add_argument("--json", action="store_true", help="print one JSON object on stdout")
    c.add_argument("--strict", action="store_true", help="refuse a mission with warnings")
    c.add_argument("--plot", type=output_file, metavar="PNG",
                   help="write a 3-D figure of all laws")

    t = sub.add_parser("sitl", help="run the SITL harness: a simulated MAVLink vehicle "
                       "and target on loopback UDP")
    t.add_argument("mission", type=Path)
    t.add_argument("--autopilot", choices=("px4", "ardupilot"), default="px4")
    t.add_argument("--strict", action="store_true", help="refuse a mission with warnings")
    t.add_argument("--vehicle-url", type=_url, default="udpout://127.0.0.1:14540",
                   metavar="URL", help="udpout://HOST:PORT (default) or udpin://HOST:PORT")
    t.add_argument("--target-url", type=_url, default="udpout://127.0.0.1:14560",
                   metavar="URL", help="where the target telemetry goes")
    t.add_argument("--start", choices=("air", "ground"), default="air",
                   help="air: hovering, armed, in hold; ground: landed and disarmed")
    t.add_argument("--target-start", choices=("offboard", "now"), default="offboard",
                   help="offboard: the target waits until the vehicle enters OFFBOARD/GUIDED")
    t.add_argument("--loss", type=probability, default=0.0, metavar="P",
                   help="drop probability per packet")
    t.add_argument("--latency-ms", type=link_delay_ms, default=0.0, metavar="MS",
                   help="added delay per packet, at most 10000")
    t.add_argument("--jitter-ms", type=link_delay_ms, default=0.0, metavar="MS",
                   help="+- uniform around --latency-ms, at most 10000")
    t.add_argument("--duplicate", type=probability, default=0.0, metavar="P")
    t.add_argument("--corrupt", type=probability, default=0.0, metavar="P",
                   help="probability per packet of flipped bytes")
    t.add_argument("--target-dropout", type=interval, action="append", default=[],
                   metavar="START:END", help="no target data in [START, END] s of the "
                   "engagement (repeatable)")
    t.add_argument("--seed", type=seed, default=0, metavar="N",
                   help="seed of the link faults")
    t.add_argument("--signing-state", type=Path, metavar="FILE",
                   default=Path("~/.local/state/parnav/sitl_signing_ts"),
                   help="where the harness's outgoing signing timestamps persist "
                        "(link.signing_key set)")

    add_run_parsers(sub)
    add_campaign_parser(sub)
    return p


def _url(text: str) -> str:
    """A harness URL: the link URL forms (:func:`companion.cli.args.link_url`), on loopback
    only (:func:`sitl_harness.udp.parse_url`)."""
    link_url(text)
    try:
        parse_url(text)
    except EndpointError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None
    return text


def _load(args: argparse.Namespace) -> Mission:
    """The mission of ``args.mission`` (:func:`load_checked`, ``--strict`` applied)."""
    return load_checked(args.mission, strict=args.strict)


def _run(mission: Mission, law: str | None,
         occupancy: OccupancyMap | None = None) -> SimulationResult:
    try:
        # oracle_obstacles: t*_obs beside t* (docs/spec/cli.md); a field per map and start
        return simulate(mission, law=law, occupancy=occupancy, oracle_obstacles=True)
    except MissionInputError as exc:
        raise BadInput([f"{mission.source or mission.name}: {exc}"]) from None


def _occupancy(mission: Mission) -> OccupancyMap | None:
    """The mission's occupied-cell map, built once per command (None without one)."""
    try:
        return occupancy_for(mission)
    except (OSError, ValueError) as exc:
        key = "map.file" if mission.map is not None and mission.map.file else "obstacles"
        raise BadInput([f"{mission.source or mission.name}: {key}: {exc}"]) from None


def _fmt(x: float | None, spec: str = ".2f") -> str:
    return "-" if x is None else format(x, spec)


def _table(rows: list[tuple[str, SimulationResult]], out: TextIO) -> None:
    header = f"{'law':<13} {'vehicle':<10} {'intercepted':<11} {'time_s':>9} " \
             f"{'miss_m':>8} {'oracle_s':>9} {'t/oracle':>8} {'t/t*obs':>8}"
    print(header, file=out)
    print("-" * len(header), file=out)
    for label, res in rows:
        for v in res.vehicles:
            ratio = v.time_over_oracle
            t_obs = v.oracle_obstacles_time_s  # obstacles.geodesic; None without obstacles
            ratio_obs = (None if v.time_s is None or not t_obs else v.time_s / t_obs)
            print(f"{label:<13} {v.name:<10} {'yes' if v.intercepted else 'no':<11} "
                  f"{_fmt(v.time_s):>9} {v.miss_distance_m:>8.3f} {_fmt(v.oracle_time_s):>9} "
                  f"{_fmt(ratio, '.3f'):>8} {_fmt(ratio_obs, '.3f'):>8}", file=out)


def _write_plot(results: dict[str, SimulationResult], path: Path, title: str,
                cells: bool = False) -> None:
    try:
        plot_results(results, path, title, cells=cells)
    except OSError as exc:
        raise BadInput([f"{path}: cannot write plot: {exc.strerror}"]) from None


def _budget(mission: Mission) -> FlightBudget:
    try:
        return flight_budget(mission)
    except (OSError, ValueError) as exc:  # map.file: the loader read it, but not twice
        raise BadInput([f"{mission.source or mission.name}: map.file: {exc}"]) from None


def _budget_lines(b: FlightBudget) -> list[str]:
    """The budget as text, each count against its bound (docs/spec/cli.md)."""
    lim = b.as_dict()["limits"]
    mib = 1024**2
    return [f"budget: {b.steps:,} steps (at most {lim['steps']:,}), {b.vehicles} vehicle(s)",
            f"  target measurements: {b.measurements:,} at {b.measurement_rate_hz:g} Hz "
            f"(at most {lim['measurements']:,}, {lim['measurement_rate_hz']:g} Hz)",
            f"  map cells: at most {b.map_cells:,} (bound {lim['map_cells_max']:,}); "
            f"map.file voxels: {b.map_file_voxels:,}",
            f"  memory: about {b.memory_bytes / mib:,.0f} MiB (at most "
            f"{lim['memory_bytes'] / mib:,.0f}); log: about {b.log_bytes / mib:,.0f} MiB "
            f"(at most {lim['log_bytes'] / mib:,.0f})"]


def cmd_validate(args: argparse.Namespace) -> int:
    budget = _budget(_load(args))
    if args.json:
        print(json_text({"ok": True, "budget": budget.as_dict()}))
    else:
        print("ok")
        print("\n".join(_budget_lines(budget)))
    return EXIT_OK


def cmd_simulate(args: argparse.Namespace) -> int:
    mission = _load(args)
    result = _run(mission, args.law, _occupancy(mission))
    human = sys.stderr if args.json else sys.stdout
    _table([(result.law, result)], human)
    if args.log:
        try:
            write_csv_log(result, args.log)
        except OSError as exc:
            raise BadInput([f"{args.log}: cannot write log: {exc.strerror}"]) from None
    if args.plot:
        _write_plot({result.law: result}, args.plot, f"{mission.name}: {result.law}",
                    cells=args.plot_cells)
    if args.json:
        print(json_text(result.summary()))
    return EXIT_OK


def cmd_compare(args: argparse.Namespace) -> int:
    mission = _load(args)
    occ = _occupancy(mission)
    results = {law: _run(mission, law, occ) for law in args.laws}
    human = sys.stderr if args.json else sys.stdout
    _table(list(results.items()), human)
    if args.plot:
        _write_plot(results, args.plot, f"{mission.name}: {', '.join(results)}")
    if args.json:
        print(json_text({"mission": mission.name,
                          "laws": {k: r.summary() for k, r in results.items()}}))
    return EXIT_OK


def cmd_sitl(args: argparse.Namespace) -> int:
    mission = _load(args)
    check_signing_state_flag(mission, args.signing_state, "--signing-state")
    trajectory = target_trajectory(mission)
    try:
        p_G0 = trajectory.p_at(0)
    except ValueError as exc:
        raise BadInput([f"{mission.source or mission.name}: target: {exc}"]) from None
    state = initial_state(mission.vehicles[0], p_G0)
    faults = FaultConfig(loss=args.loss, latency_ms=args.latency_ms, jitter_ms=args.jitter_ms,
                         duplicate=args.duplicate, corrupt=args.corrupt,
                         target_dropouts=tuple(args.target_dropout), seed=args.seed)
    options = SitlOptions(autopilot=args.autopilot, vehicle_url=args.vehicle_url,
                          target_url=args.target_url, start=args.start,
                          target_start=args.target_start, faults=faults,
                          signing_state=str(args.signing_state))
    return sitl_command(mission, trajectory, state, options)


def cmd_run(args: argparse.Namespace) -> int:
    return run(args, _load(args))


def cmd_demo(args: argparse.Namespace) -> int:
    return demo(args, _load(args))


def cmd_campaign(args: argparse.Namespace) -> int:
    return campaign(args)


COMMANDS = {"validate": cmd_validate, "simulate": cmd_simulate, "compare": cmd_compare,
            "sitl": cmd_sitl, "run": cmd_run, "demo": cmd_demo, "campaign": cmd_campaign}


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return COMMANDS[args.command](args)
    except BadInput as exc:
        for line in exc.lines:
            print(line, file=sys.stderr)
        return EXIT_BAD_INPUT
    except KeyboardInterrupt:
        return EXIT_RUNTIME
    except Exception as exc:  # a runtime failure: say what, not a traceback
        print(f"parnav: runtime failure: {type(exc).__name__}: {exc}", file=sys.stderr)
        return EXIT_RUNTIME


if __name__ == "__main__":
    raise SystemExit(main())
