"""Where a campaign's runs are flown: this machine (``local``) or a Ray cluster (``ray``).

Both cut the plan into chunks of consecutive seeds of one grid point and hand each
chunk to :func:`run_chunk`, which rebuilds the point's mission from its raw mapping
(cached per worker process), flies the seeds with the lockstep engine or one by one
with :func:`companion.campaign.fly` and returns the outcomes in seed order. A run's
result depends only on (mission, overrides, seed), never on which worker, in which
chunk or in which order it ran, so both backends give identical per-run results for
the same seeds (tested).

A grid point without measurement noise (``position_sigma`` and ``velocity_sigma`` 0)
flies the same engagement for every seed: it is flown once and counted ``runs``
times (``CampaignResult.flown`` says how many engagements were simulated). A noisy,
obstacle-free point is flown by the lockstep engine (:mod:`companion.campaign_batch`:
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

from companion.campaign import (
    CampaignInputError,
    CampaignPlan,
    CampaignResult,
    PointSpec,
    RunOutcomes,
    fly,
)
from companion.mission_model import Mission

BACKENDS = ("local", "ray")
CHUNK_MAX = 16
LOCKSTEP_CHUNK_MAX = 256
Progress = Callable[[int], None]  # called with the number of runs just finished

_CACHE: dict[str, tuple[Mission, object]] = {}
_CACHE_MAX = 16


def default_workers() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not Linux
        return os.cpu_count() or 1


def _built(point: PointSpec) -> tuple[Mission, object]:
    """The point's mission and occupancy map, built once per worker process."""
    hit = _CACHE.get(point.fingerprint)
    if hit is not None:
        return hit
    from companion.world import occupancy_for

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


def run_chunk(point: PointSpec, seeds: range, lockstep: bool = True,
              ) -> tuple[list[RunOutcomes], dict[str, int]]:
    """Fly ``seeds`` (in order) at one grid point: with the lockstep engine where the
    point allows it (``lockstep`` and ``point.lockstep_reason`` None), each diverted run
    and every other point one by one. Returns the outcomes in seed order and the count
    of runs per engine (``CampaignResult.engine``); bad input as CampaignInputError."""
    from companion.offline import MissionInputError

    mission, occupancy = _built(point)
    try:
        if lockstep and point.lockstep_reason is None:
            from companion.campaign_batch import fly_batch

            batch = fly_batch(mission, seeds)
            diverted = [n for n, o in enumerate(batch) if o is None]
            for n in diverted:
                batch[n] = fly(mission, seeds[n], occupancy)
            out: list[RunOutcomes] = batch  # type: ignore[assignment]
            return out, {"lockstep": len(seeds) - len(diverted), "single": len(diverted),
                         "diverted": len(diverted)}
        return ([fly(mission, seed, occupancy) for seed in seeds],
                {"lockstep": 0, "single": len(seeds), "diverted": 0})
    except MissionInputError as exc:
        note = ", ".join(f"--sweep {k}={v}" for k, v in point.overrides)
        raise CampaignInputError(
            [f"{point.file}: {exc}" + (f" (with {note})" if note else "")]) from None


@dataclass(frozen=True)
class Chunk:
    point: int  # index into plan.points
    start: int  # run index of the first seed
    stop: int
    counts: int  # runs this chunk stands for (runs for a noise-free point flown once)


def chunks(plan: CampaignPlan, chunk: int | None, workers: int,
           lockstep: bool = True, single_chunk: int | None = None) -> list[Chunk]:
    """Consecutive seeds per grid point, unless ``chunk`` says otherwise: about four
    chunks per worker (at most ``CHUNK_MAX`` runs each, so the progress bar moves);
    for a point the lockstep engine flies, an even share of its runs per worker, at
    most ``LOCKSTEP_CHUNK_MAX`` (the engine's cost per run falls with the chunk).
    A task costs about a millisecond to hand over; a run, hundreds of them.
    ``single_chunk`` replaces the default for the points flown one by one."""
    def locked(p: PointSpec) -> bool:
        return lockstep and p.lockstep_reason is None

    noisy = sum(not p.noise_free and not locked(p) for p in plan.points)
    step = chunk or single_chunk or max(
        1, min(CHUNK_MAX, math.ceil(noisy * plan.runs / max(4 * workers, 1))))
    lock_size = chunk or max(1, min(LOCKSTEP_CHUNK_MAX, math.ceil(plan.runs / max(workers, 1))))
    out = []
    for p, point in enumerate(plan.points):
        if point.noise_free:
            out.append(Chunk(p, 0, 1, plan.runs))
            continue
        size = lock_size if locked(point) else step
        for start in range(0, plan.runs, size):
            stop = min(start + size, plan.runs)
            out.append(Chunk(p, start, stop, stop - start))
    return out


def _seeds(plan: CampaignPlan, c: Chunk) -> range:
    return range(plan.seed + c.start, plan.seed + c.stop)


class _Collector:
    """Puts chunk results in seed order; replicates noise-free points."""

    def __init__(self, plan: CampaignPlan) -> None:
        self.plan = plan
        self.runs: list[list[RunOutcomes | None]] = [[None] * plan.runs for _ in plan.points]
        self.flown = 0
        self.engine = {"lockstep": 0, "single": 0, "diverted": 0}

    def add(self, c: Chunk, flown: tuple[list[RunOutcomes], dict[str, int]]) -> None:
        outcomes, engine = flown
        self.flown += len(outcomes)
        for key, n in engine.items():
            self.engine[key] += n
        if c.counts != c.stop - c.start:  # noise-free: one engagement stands for all
            self.runs[c.point] = [outcomes[0]] * self.plan.runs
        else:
            self.runs[c.point][c.start:c.stop] = outcomes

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
            collect.add(c, run_chunk(plan.points[c.point], _seeds(plan, c), lockstep))
            progress(c.counts)
        return collect.result("local", time.perf_counter() - t0)
    import multiprocessing as mp

    ctx = mp.get_context("fork" if sys.platform.startswith("linux") else "spawn")
    pool = ProcessPoolExecutor(max_workers=workers, mp_context=ctx)
    try:
        pending = {pool.submit(run_chunk, plan.points[c.point], _seeds(plan, c), lockstep): c
                   for c in todo}
        while pending:
            done, _ = wait(pending, return_when=FIRST_COMPLETED)
            for fut in done:
                c = pending.pop(fut)
                collect.add(c, fut.result())
                progress(c.counts)
    finally:
        pool.shutdown(wait=True, cancel_futures=True)
    return collect.result("local", time.perf_counter() - t0)


def _ray_results(plan: CampaignPlan, todo: list[Chunk], ray, lockstep: bool,
                 ) -> Iterator[tuple[Chunk, tuple]]:
    remote = ray.remote(num_cpus=1, max_retries=1)(run_chunk)
    point_refs = [ray.put(p) for p in plan.points]
    pending = {remote.remote(point_refs[c.point], _seeds(plan, c), lockstep): c
               for c in todo}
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
        for c, outcomes in _ray_results(plan, todo, ray, lockstep):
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
