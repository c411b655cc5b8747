"""Where a campaign's runs are flown: this machine (``local``) or a Ray cluster (``ray``).

Both cut the plan into chunks of consecutive seeds of one grid point and hand each
chunk to :func:`run_chunk`, which rebuilds the point's mission from its raw mapping
(cached per worker process), flies the seeds with the lockstep engine or one by one
with :func:`companion.campaign.outcome.fly` and returns the outcomes in seed order. A
run's result depends only on (mission, overrides, seed), never on which worker, in which
chunk or in which order it ran, so both backends give identical per-run results for
the same seeds (tested).

A grid point without measurement noise (``position_sigma`` and ``velocity_sigma`` 0)
flies the same engagement for every seed: it is flown once and counted ``runs``
times (``CampaignResult.flown`` says how many engagements were simulated). A noisy,
obstacle-free point is flown by the lockstep engine (:mod:`companion.campaign.lockstep`:
a whole chunk of seeds per numpy call), every other point one run at a time with the
offline simulator; ``CampaignResult.engine`` counts both.

``local``: one worker runs in this process; more use a process pool (fork on Linux).
``ray``: ``ray.init(address=...)`` connects to a running cluster (``"auto"``: the one
``ray start`` started on this machine or ``RAY_ADDRESS``), or starts a local
instance; every node needs the same parnav installed (``pip install 'parnav[ray]'``).
"""

from __future__ import annotations

import contextlib
import math
import os
import sys
import time
from collections.abc import Callable, Iterator
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from dataclasses import dataclass
from types import ModuleType

from companion.campaign.lockstep import fly_batch
from companion.campaign.outcome import RunOutcomes, fly
from companion.campaign.plan import CampaignInputError, CampaignPlan, PointSpec
from companion.campaign.result import CampaignResult
from companion.mission.model import Mission
from companion.navigation.scenario import MissionInputError, target_path
from companion.navigation.world import occupancy_for
from obstacles.occupancy import OccupancyMap

BACKENDS = ("local", "ray")
CHUNK_MAX = 16
LOCKSTEP_CHUNK_MAX = 256
# a lockstep group with fewer runs is flown one by one: the engine's fixed cost per
# step (a few hundred numpy calls) exceeds what one to three engagements cost alone
LOCKSTEP_MIN_RUNS = 4
Progress = Callable[[int], None]  # called with the number of runs just finished

_CACHE: dict[str, tuple[Mission, OccupancyMap | None]] = {}
_CACHE_MAX = 16


def default_workers() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not Linux
        return os.cpu_count() or 1


def _built(point: PointSpec) -> tuple[Mission, OccupancyMap | None]:
    """The point's mission and occupancy map, built once per worker process."""
    hit = _CACHE.get(point.fingerprint)
    if hit is not None:
        return hit
    mission = point.mission()
    try:
        occupancy = occupancy_for(mission)
    except (OSError, ValueError) as exc:
        key = "map.file" if mission.map is not None and mission.map.file else "obstacles"
        raise CampaignInputError([f"{point.file}: {key}: {exc}"]) from None
    if len(_CACHE) >= _CACHE_MAX:
        _CACHE.clear()
    _CACHE[point.fingerprint] = (mission, occupancy)
    return mission, occupancy


@dataclass(frozen=True)
class Part:
    """Consecutive seeds of one grid point inside a chunk."""

    point: int  # index into plan.points
    start: int  # run index of the first seed
    stop: int
    counts: int  # runs this part stands for (runs for a noise-free point flown once)


@dataclass(frozen=True)
class Chunk:
    """One task: parts of one point, or, for the lockstep engine, parts of grid points
    that differ only in the target's motion (one batch)."""

    parts: tuple[Part, ...]
    lockstep: bool = False  # flown by the lockstep engine (else one by one)

    @property
    def counts(self) -> int:
        return sum(part.counts for part in self.parts)


def run_chunk(points: tuple[PointSpec, ...], seeds: tuple[range, ...], lockstep: bool = True,
              ) -> tuple[list[list[RunOutcomes]], dict[str, int]]:
    """Fly each part's ``seeds`` (in order) at its grid point ``points[i]``: in one
    lockstep batch where the points allow it (``lockstep`` and every
    ``lockstep_reason`` None), each diverted run and every other point one by one.
    Returns the outcomes per part in seed order and the count of engagements per engine
    (``CampaignResult.engine``); bad input as CampaignInputError."""
    built = [_built(point) for point in points]
    if lockstep and all(point.lockstep_reason is None for point in points):
        rows = [(i, seed) for i, part in enumerate(seeds) for seed in part]
        try:
            batch = fly_batch(built[0][0], [seed for _, seed in rows],
                              [built[i][0].target for i, _ in rows])
        except MissionInputError:  # a target that cannot be flown: name its point
            for point, (mission, _) in zip(points, built, strict=True):
                with _named(point, MissionInputError):
                    target_path(mission)
            raise
        diverted = [n for n, o in enumerate(batch) if o is None]
        for n in diverted:
            i, seed = rows[n]
            with _named(points[i], MissionInputError):
                batch[n] = fly(built[i][0], seed, built[i][1])
        out: list[list[RunOutcomes]] = [[] for _ in points]
        for (i, _), outcome in zip(rows, batch, strict=True):
            out[i].append(outcome)  # type: ignore[arg-type]
        return out, {"lockstep": len(rows) - len(diverted), "single": len(diverted),
                     "diverted": len(diverted)}
    out = []
    for point, (mission, occupancy), part in zip(points, built, seeds, strict=True):
        with _named(point, MissionInputError):
            out.append([fly(mission, seed, occupancy) for seed in part])
    flown = sum(len(part) for part in seeds)
    return out, {"lockstep": 0, "single": flown, "diverted": 0}


@contextlib.contextmanager
def _named(point: PointSpec, error: type[Exception]) -> Iterator[None]:
    """A mission error of ``point`` as CampaignInputError naming the file and sweep."""
    try:
        yield
    except error as exc:
        note = ", ".join(f"--sweep {k}={v}" for k, v in point.overrides)
        raise CampaignInputError(
            [f"{point.file}: {exc}" + (f" (with {note})" if note else "")]) from None


def chunks(plan: CampaignPlan, chunk: int | None, workers: int,
           lockstep: bool = True, single_chunk: int | None = None) -> list[Chunk]:
    """The plan's tasks, unless ``chunk`` says otherwise:

    * a point flown one by one: consecutive seeds, about four chunks per worker (at
      most ``CHUNK_MAX`` runs each, so the progress bar moves; ``single_chunk``
      replaces this default); a noise-free point is one engagement standing for all;
    * points the lockstep engine flies: grouped by ``lockstep_group`` (the same
      mission but for the target's motion), every group's runs (a noise-free point's
      one engagement) cut into an even share per worker, at most
      ``LOCKSTEP_CHUNK_MAX`` (the engine's cost per run falls with the batch); a group
      of fewer than ``LOCKSTEP_MIN_RUNS`` runs is flown one by one instead. Which
      engine flies a run depends on the plan, never on the workers or the chunking.

    A task costs about a millisecond to hand over; a run, hundreds of them."""
    def locked(p: PointSpec) -> bool:
        return lockstep and p.lockstep_reason is None

    noisy = sum(not p.noise_free and not locked(p) for p in plan.points)
    step = chunk or single_chunk or max(
        1, min(CHUNK_MAX, math.ceil(noisy * plan.runs / max(4 * workers, 1))))
    out = []
    groups: dict[str, list[Part]] = {}  # lockstep group -> one-run parts, in plan order
    for p, point in enumerate(plan.points):
        if locked(point):
            rows = groups.setdefault(point.lockstep_group or "", [])
            rows += ([Part(p, 0, 1, plan.runs)] if point.noise_free else
                     [Part(p, i, i + 1, 1) for i in range(plan.runs)])
        elif point.noise_free:
            out.append(Chunk((Part(p, 0, 1, plan.runs),)))
        else:
            for start in range(0, plan.runs, step):
                stop = min(start + step, plan.runs)
                out.append(Chunk((Part(p, start, stop, stop - start),)))
    for rows in groups.values():
        if len(rows) < LOCKSTEP_MIN_RUNS:
            out += [Chunk((part,)) for part in _merged(rows)]
            continue
        size = chunk or max(1, min(LOCKSTEP_CHUNK_MAX, math.ceil(len(rows) / max(workers, 1))))
        for begin in range(0, len(rows), size):
            out.append(Chunk(_merged(rows[begin:begin + size]), lockstep=True))
    return out


def _merged(rows: list[Part]) -> tuple[Part, ...]:
    """Consecutive one-run parts of the same point as one part."""
    parts: list[Part] = []
    for row in rows:
        last = parts[-1] if parts else None
        if (last is not None and last.point == row.point and last.stop == row.start
                and last.counts == last.stop - last.start and row.counts == 1):
            parts[-1] = Part(last.point, last.start, row.stop, last.counts + 1)
        else:
            parts.append(row)
    return tuple(parts)


def _task(plan: CampaignPlan, c: Chunk) -> tuple[tuple[PointSpec, ...], tuple[range, ...]]:
    """``run_chunk``'s points and seed ranges for chunk ``c``."""
    return (tuple(plan.points[part.point] for part in c.parts),
            tuple(range(plan.seed + part.start, plan.seed + part.stop) for part in c.parts))


class _Collector:
    """Puts chunk results in seed order; replicates noise-free points."""

    def __init__(self, plan: CampaignPlan) -> None:
        self.plan = plan
        self.runs: list[list[RunOutcomes | None]] = [[None] * plan.runs for _ in plan.points]
        self.flown = 0
        self.engine = {"lockstep": 0, "single": 0, "diverted": 0}

    def add(self, c: Chunk, flown: tuple[list[list[RunOutcomes]], dict[str, int]]) -> None:
        per_part, engine = flown
        for key, n in engine.items():
            self.engine[key] += n
        for part, outcomes in zip(c.parts, per_part, strict=True):
            self.flown += len(outcomes)
            if part.counts != part.stop - part.start:  # noise-free: one stands for all
                self.runs[part.point] = [outcomes[0]] * self.plan.runs
            else:
                self.runs[part.point][part.start:part.stop] = outcomes

    def result(self, backend: str, wall_s: float) -> CampaignResult:
        assert all(r is not None for point in self.runs for r in point)
        return CampaignResult(self.plan, backend, wall_s, self.runs, self.flown,  # type: ignore[arg-type]
                              dict(self.engine))


def _no_progress(_: int) -> None:
    return None


def run_local(plan: CampaignPlan, workers: int | None = None, chunk: int | None = None,
              progress: Progress | None = None, lockstep: bool = True) -> CampaignResult:
    """Fly the plan on this machine: in this process (``workers=1``) or a process pool;
    ``lockstep`` False flies every run with the one-engagement simulator."""
    progress = progress or _no_progress
    workers = default_workers() if workers is None else workers
    todo = chunks(plan, chunk, workers, lockstep)
    workers = max(1, min(workers, len(todo)))
    collect = _Collector(plan)
    t0 = time.perf_counter()
    if workers == 1:
        if chunk is None:  # in this process a chunk costs nothing: report every run
            todo = chunks(plan, None, 1, lockstep, single_chunk=1)
        for c in todo:
            collect.add(c, run_chunk(*_task(plan, c), c.lockstep))
            progress(c.counts)
        return collect.result("local", time.perf_counter() - t0)
    import multiprocessing as mp

    ctx = mp.get_context("fork" if sys.platform.startswith("linux") else "spawn")
    pool = ProcessPoolExecutor(max_workers=workers, mp_context=ctx)
    try:
        pending = {pool.submit(run_chunk, *_task(plan, c), c.lockstep): c for c in todo}
        while pending:
            done, _ = wait(pending, return_when=FIRST_COMPLETED)
            for fut in done:
                c = pending.pop(fut)
                collect.add(c, fut.result())
                progress(c.counts)
    finally:
        pool.shutdown(wait=True, cancel_futures=True)
    return collect.result("local", time.perf_counter() - t0)


def _ray_results(plan: CampaignPlan, todo: list[Chunk], ray: ModuleType,
                 ) -> Iterator[tuple[Chunk, tuple]]:
    remote = ray.remote(num_cpus=1, max_retries=1)(run_chunk)
    pending = {remote.remote(*_task(plan, c), c.lockstep): c for c in todo}
    try:
        while pending:
            done, _ = ray.wait(list(pending), num_returns=1)
            for ref in done:
                c = pending.pop(ref)
                try:
                    yield c, ray.get(ref)
                except ray.exceptions.RayTaskError as exc:
                    cause = getattr(exc, "cause", None)
                    if isinstance(cause, CampaignInputError):
                        raise CampaignInputError(cause.lines) from None
                    raise
    finally:
        for ref in pending:
            with contextlib.suppress(Exception):  # best effort (Ray Client may refuse)
                ray.cancel(ref, force=True)


def run_ray(plan: CampaignPlan, address: str | None = None, workers: int | None = None,
            chunk: int | None = None, progress: Progress | None = None,
            lockstep: bool = True) -> CampaignResult:
    """Fly the plan on Ray: the running instance if this process has one, else
    ``ray.init(address)`` (None: a new local instance with ``workers`` CPUs)."""
    try:
        import ray
    except ImportError:
        raise CampaignInputError(
            ["--backend ray: ray is not installed (pip install 'parnav[ray]')"]) from None
    progress = progress or _no_progress
    address = address or os.environ.get("RAY_ADDRESS") or None
    started = False
    if not ray.is_initialized():
        # log_to_driver off: worker output must not reach stdout (--json)
        if address is None:  # a new local instance, even if `ray start` left one running
            ray.init(address="local", num_cpus=workers or default_workers(),
                     include_dashboard=False, log_to_driver=False)
        else:  # an existing cluster: it has its own resources and dashboard
            ray.init(address=address, log_to_driver=False)
        started = True
    try:
        cpus = int(ray.cluster_resources().get("CPU", 1))
        todo = chunks(plan, chunk, cpus, lockstep)
        collect = _Collector(plan)
        t0 = time.perf_counter()
        for c, outcomes in _ray_results(plan, todo, ray):
            collect.add(c, outcomes)
            progress(c.counts)
        return collect.result("ray", time.perf_counter() - t0)
    finally:
        if started:
            ray.shutdown()


def run_campaign(plan: CampaignPlan, backend: str = "local", workers: int | None = None,
                 chunk: int | None = None, address: str | None = None,
                 progress: Progress | None = None, lockstep: bool = True) -> CampaignResult:
    if backend == "local":
        return run_local(plan, workers, chunk, progress, lockstep)
    if backend == "ray":
        return run_ray(plan, address, workers, chunk, progress, lockstep)
    raise CampaignInputError([f"--backend: must be one of {', '.join(BACKENDS)}"])
