"""``parnav campaign``: Monte Carlo over seeds and an optional grid of overrides.

    parnav campaign MISSION --runs N [--backend local|ray] [--workers K [--force]]
        [--json] [--sweep KEY=V1,V2,...]... [--seed S] [--plot PNG] [--address ADDR]
        [--chunk C] [--per-run] [--no-progress] [--no-lockstep]

Bad input (the mission, a sweep key that is not a scalar key of the mission format, a
value the format refuses, a flag past its bound: ``--runs`` over ``RUNS_MAX`` in all,
``--chunk`` over ``CHUNK_LIMIT``, ``--workers`` over ``WORKERS_LIMIT``, ``--per-run``
over ``PER_RUN_MAX`` runs) exits 2 with one line per problem naming the key or flag.
``--workers`` above this machine's CPUs is capped to them (a warning on stderr)
unless ``--force``. The progress bar (tqdm) and the table go to stderr with
``--json``; the JSON object is described in
:meth:`companion.campaign.result.CampaignResult.summary`.

SIGINT and SIGTERM stop the campaign (its pool's workers terminated, docs/campaigns.md):
it prints the table and the JSON of the runs finished so far (``"partial": true``,
``"runs_done"``) and exits 128 + the signal's number (130, 143).
"""

from __future__ import annotations

import argparse
import signal
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any, TextIO

from companion.campaign.backends import BACKENDS, CHUNK_LIMIT, default_workers, run_campaign
from companion.campaign.plan import RUNS_MAX, CampaignInputError, parse_sweep, plan_from_file
from companion.campaign.plot import plot_campaign
from companion.campaign.result import CampaignResult
from companion.campaign.stop import CampaignStopped, StopFlag, stop_on_signals
from companion.cli.args import non_negative_int, positive_int
from companion.cli.common import EXIT_OK, BadInput, json_text

__all__ = ["WORKERS_LIMIT", "add_campaign_parser", "cmd_campaign", "print_table"]

# the most --workers even with --force: each is a process of about 100 MB
WORKERS_LIMIT = 256


def _bounded(flag: str, most: int) -> Callable[[str], int]:
    """An argparse type: a positive integer at most ``most``."""
    def check(text: str) -> int:
        n = positive_int(text)
        if n > most:
            raise argparse.ArgumentTypeError(f"{text!r} is more than {most}")
        return n

    check.__name__ = flag.lstrip("-")  # argparse names the type in some messages
    return check


def add_campaign_parser(sub: argparse._SubParsersAction) -> None:
    c = sub.add_parser(
        "campaign", help="Monte Carlo: N runs with the measurement noise re-drawn per run",
        description="N runs of the mission, run i with target.measurement.seed = seed + i; "
        "optionally over a grid of --sweep overrides (one summary per grid point).")
    c.add_argument("mission", type=Path)
    c.add_argument("--runs", type=_bounded("--runs", RUNS_MAX), required=True, metavar="N",
                   help=f"runs per grid point (at most {RUNS_MAX} in all)")
    c.add_argument("--backend", choices=BACKENDS, default="local",
                   help="local (this machine, a process pool) or ray (a Ray cluster)")
    c.add_argument("--workers", type=_bounded("--workers", WORKERS_LIMIT), metavar="K",
                   help="local: processes (default: the CPUs); ray without --address: "
                        "CPUs of the local instance; capped to this machine's CPUs "
                        "unless --force")
    c.add_argument("--force", action="store_true",
                   help=f"--workers above the CPUs as given (at most {WORKERS_LIMIT})")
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
    c.add_argument("--chunk", type=_bounded("--chunk", CHUNK_LIMIT), metavar="C",
                   help="runs per task (default: about four tasks per worker, at most 16; "
                        f"lockstep points: an even share per worker, at most 256; "
                        f"at most {CHUNK_LIMIT})")
    c.add_argument("--per-run", action="store_true",
                   help="with --json: add every run's vehicle outcomes (\"per_run\"; "
                        "at most 100000 runs in all)")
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
            print(f"{label[:w]:<{w}} {name[:10]:<10} {s.get('runs_done', plan.runs):>6} "
                  f"{row['intercept_rate']:>7.1%} {_fmt(t['p50']):>8} {_fmt(t['p90']):>8} "
                  f"{_fmt(t['max']):>8} {_fmt(r['p50'], '.3f'):>8} {_fmt(r['p90'], '.3f'):>8} "
                  f"{_fmt(m['p50'], '.3f'):>9} {_fmt(m['p90'], '.3f'):>9} "
                  f"{row['collisions']:>5}", file=out)
    noise_free = sum(p.noise_free for p in plan.points)
    note = (f"; {noise_free} noise-free point(s) flown once" if noise_free else "")
    if result.sample_every > 1:
        note += f"; percentiles over every {result.sample_every}th run"
    print(f"{result.backend} backend, {result.flown} engagement(s) simulated in "
          f"{result.wall_s:.1f} s{note}; runs use seeds {plan.seed}..{plan.seed + plan.runs - 1}",
          file=out)
    if result.partial:
        by = ("" if result.stopped_by is None
              else f" by {signal.Signals(result.stopped_by).name}")
        print(f"partial: stopped{by} after {sum(result.runs_done)} of {plan.total_runs} "
              "runs (the figures are those of the finished runs)", file=out)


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


def _workers(args: argparse.Namespace) -> int | None:
    """``--workers``, capped to the CPUs this process may use unless ``--force``."""
    cap = default_workers()
    if args.workers is None or args.workers <= cap or args.force:
        return args.workers
    print(f"parnav campaign: --workers {args.workers} capped to {cap}, the CPUs this "
          f"process may use (--force to start {args.workers})", file=sys.stderr)
    return cap


def _stopped(signum: int | None) -> int:
    """The exit status of a campaign stopped by ``signum``: 128 + its number."""
    return 128 + (signum or signal.SIGTERM)


def cmd_campaign(args: argparse.Namespace) -> int:
    stop = StopFlag()
    with stop_on_signals(stop):
        try:
            result = _fly(args, stop)
        except CampaignStopped as exc:  # while planning: nothing flown, nothing to print
            print(f"parnav campaign: {exc} before the first run", file=sys.stderr)
            return _stopped(exc.signum)
        human = sys.stderr if args.json else sys.stdout
        print_table(result, human)
        if args.plot:
            try:
                plot_campaign(result, args.plot)
            except OSError as exc:
                raise BadInput([f"{args.plot}: cannot write plot: {exc.strerror}"]) from None
        if args.json:
            print(json_text(result.summary(per_run=args.per_run)), flush=True)
    return _stopped(result.stopped_by) if result.partial else EXIT_OK


def _fly(args: argparse.Namespace, stop: StopFlag) -> CampaignResult:
    """Plan and fly the campaign (bad input as BadInput); a stopping signal while
    planning raises CampaignStopped, while flying gives the partial result."""
    try:
        if args.address is not None and args.backend != "ray":
            raise CampaignInputError(["--address: only with --backend ray"])
        workers = _workers(args)
        with stop.raising():
            sweeps = [parse_sweep(s) for s in args.sweep]
            plan = plan_from_file(args.mission, args.runs, args.seed, sweeps)
        bar = _Bar(plan.total_runs, plan.mission_name, not args.no_progress)
        try:
            return run_campaign(plan, args.backend, workers, args.chunk, args.address, bar,
                                lockstep=not args.no_lockstep, per_run=args.per_run,
                                stop=stop)
        finally:
            bar.close()
    except CampaignInputError as exc:
        raise BadInput(exc.lines) from None
