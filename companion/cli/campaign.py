"""``parnav campaign``: Monte Carlo over seeds and an optional grid of overrides.

    parnav campaign MISSION --runs N [--backend local|ray] [--workers K] [--json]
        [--sweep KEY=V1,V2,...]... [--seed S] [--plot PNG] [--address ADDR]
        [--chunk C] [--per-run] [--no-progress] [--no-lockstep]

Bad input (the mission, a sweep key that is not a scalar key of the mission format, a
value the format refuses) exits 2 with one line per problem naming the key. The
progress bar (tqdm) and the table go to stderr with ``--json``; the JSON object is
described in :meth:`companion.campaign.plan.CampaignResult.summary`.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any, TextIO

from companion.campaign.backends import BACKENDS, run_campaign
from companion.campaign.plan import CampaignInputError, parse_sweep, plan_from_file
from companion.campaign.plot import plot_campaign
from companion.campaign.result import CampaignResult
from companion.cli.args import non_negative_int, positive_int
from companion.cli.common import EXIT_OK, BadInput


def add_campaign_parser(sub: argparse._SubParsersAction) -> None:
    c = sub.add_parser(
        "campaign", help="Monte Carlo: N runs with the measurement noise re-drawn per run",
        description="N runs of the mission, run i with target.measurement.seed = seed + i; "
        "optionally over a grid of --sweep overrides (one summary per grid point).")
    c.add_argument("mission", type=Path)
    c.add_argument("--runs", type=positive_int, required=True, metavar="N",
                   help="runs per grid point")
    c.add_argument("--backend", choices=BACKENDS, default="local",
                   help="local (this machine, a process pool) or ray (a Ray cluster)")
    c.add_argument("--workers", type=positive_int, metavar="K",
                   help="local: processes (default: the CPUs); ray without --address: "
                        "CPUs of the local instance")
    c.add_argument("--json", action="store_true", help="print one JSON object on stdout")
    c.add_argument("--sweep", action="append", default=[], metavar="KEY=V1,V2,...",
                   help="a grid axis over a scalar key path of the mission format, e.g. "
                        "guidance.N=2,3,4 (every vehicle), vehicles[0].limits.M1=0.5,1, "
                        "target.speed=10,20 (repeatable: the grid is the product)")
    c.add_argument("--seed", type=non_negative_int, metavar="S",
                   help="seed of run 0 (default: the mission's target.measurement.seed)")
    c.add_argument("--plot", type=Path, metavar="PNG",
                   help="write histograms of intercept time, time / oracle, miss distance")
    c.add_argument("--address", metavar="ADDR",
                   help="ray: the cluster to join (auto, or ray://HOST:10001); "
                        "default: start a local instance")
    c.add_argument("--chunk", type=positive_int, metavar="C",
                   help="runs per task (default: about four tasks per worker, at most 16; "
                        "lockstep points: an even share per worker, at most 256)")
    c.add_argument("--per-run", action="store_true",
                   help="with --json: add every run's vehicle outcomes (\"per_run\")")
    c.add_argument("--no-progress", action="store_true", help="no progress bar")
    c.add_argument("--no-lockstep", action="store_true",
                   help="fly every run with the one-engagement simulator, not the lockstep "
                        "engine (which flies a chunk of seeds of an obstacle-free point at "
                        "once and gives the same results)")


def _fmt(x: float | None, spec: str = ".2f") -> str:
    return "-" if x is None else format(x, spec)


def _rows(summary: dict[str, Any]) -> list[tuple[str, dict[str, Any]]]:
    rows = [("all", summary)]
    if "vehicles" in summary:
        rows += list(summary["vehicles"].items())
    return rows


def print_table(result: CampaignResult, out: TextIO) -> None:
    plan = result.plan
    labels = [", ".join(f"{k}={v}" for k, v in point.overrides) or plan.mission_name
              for point in plan.points]
    w = max(5, min(max(len(label) for label in labels), 64))
    header = (f"{'point':<{w}} {'vehicle':<10} {'runs':>6} {'hit':>7} {'t_p50':>8} "
              f"{'t_p90':>8} {'t_max':>8} {'t/t*p50':>8} {'t/t*p90':>8} {'miss_p50':>9} "
              f"{'miss_p90':>9} {'coll':>5}")
    print(header, file=out)
    print("-" * len(header), file=out)
    for p, label in enumerate(labels):
        s = result.point_summary(p)
        for name, row in _rows(s):
            t, r, m = row["time_s"], row["time_over_oracle"], row["miss_distance_m"]
            print(f"{label[:w]:<{w}} {name[:10]:<10} {plan.runs:>6} "
                  f"{row['intercept_rate']:>7.1%} {_fmt(t['p50']):>8} {_fmt(t['p90']):>8} "
                  f"{_fmt(t['max']):>8} {_fmt(r['p50'], '.3f'):>8} {_fmt(r['p90'], '.3f'):>8} "
                  f"{_fmt(m['p50'], '.3f'):>9} {_fmt(m['p90'], '.3f'):>9} "
                  f"{row['collisions']:>5}", file=out)
    noise_free = sum(p.noise_free for p in plan.points)
    note = (f"; {noise_free} noise-free point(s) flown once" if noise_free else "")
    print(f"{result.backend} backend, {result.flown} engagement(s) simulated in "
          f"{result.wall_s:.1f} s{note}; runs use seeds {plan.seed}..{plan.seed + plan.runs - 1}",
          file=out)


class _Bar:
    """tqdm on stderr, updated per finished chunk."""

    def __init__(self, total: int, label: str, enabled: bool) -> None:
        self.bar = None
        if enabled:
            from tqdm import tqdm

            self.bar = tqdm(total=total, unit="run", desc=label, file=sys.stderr,
                            mininterval=0.25, dynamic_ncols=True)

    def __call__(self, n: int) -> None:
        if self.bar is not None:
            self.bar.update(n)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


def cmd_campaign(args: argparse.Namespace) -> int:
    try:
        if args.address is not None and args.backend != "ray":
            raise CampaignInputError(["--address: only with --backend ray"])
        sweeps = [parse_sweep(s) for s in args.sweep]
        plan = plan_from_file(args.mission, args.runs, args.seed, sweeps)
        bar = _Bar(plan.total_runs, plan.mission_name, not args.no_progress)
        try:
            result = run_campaign(plan, args.backend, args.workers, args.chunk,
                                  args.address, bar, lockstep=not args.no_lockstep)
        finally:
            bar.close()
    except CampaignInputError as exc:
        raise BadInput(exc.lines) from None
    human = sys.stderr if args.json else sys.stdout
    print_table(result, human)
    if args.plot:
        try:
            plot_campaign(result, args.plot)
        except OSError as exc:
            raise BadInput([f"{args.plot}: cannot write plot: {exc.strerror}"]) from None
    if args.json:
        print(json.dumps(result.summary(per_run=args.per_run)))
    return EXIT_OK
