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

Bounded: the chunks are generated lazily (:mod:`companion.campaign.chunking`), at most
``IN_FLIGHT_PER_WORKER`` per worker are submitted ahead of the results, and the outcomes
are folded into the result's tallies as they arrive (:class:`~companion.campaign.result.Collector`),
so memory does not grow with the number of runs. A :class:`~companion.campaign.stop.StopFlag`
stops either backend between chunks (the local pool is polled every ``POLL_S``; its
workers are terminated, not waited for) with a partial result.

``local``: one worker runs in this process; more use a process pool (fork on Linux).
``ray``: ``ray.init(address=...)`` connects to a running cluster (``"auto"``: the one
``ray start`` started on this machine or ``RAY_ADDRESS``), or starts a local
instance; every node needs the same parnav installed (``pip install 'parnav[ray]'``).
"""

from __future__ import annotations

import contextlib
import os
import signal
import sys
import time
from collections.abc import Callable, Iterator
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from types import ModuleType

from companion.campaign.chunking import (
    CHUNK_LIMIT,
    CHUNK_MAX,
    LOCKSTEP_CHUNK_MAX,
    LOCKSTEP_MIN_RUNS,
    Chunk,
    Part,
    chunks,
    iter_chunks,
    task_count_at_least,
)
from companion.campaign.lockstep import fly_batch
from companion.campaign.outcome import RunOutcomes, fly
from companion.campaign.plan import CampaignInputError, CampaignPlan, PointSpec
from companion.campaign.result import CampaignResult, Collector, keep_per_run
from companion.campaign.stop import POLL_S, CampaignStopped, StopFlag
from companion.mission.loader import MissionError
from companion.mission.model import Mission
from companion.navigation.scenario import MissionInputError, target_path
from companion.navigation.world import occupancy_for
from obstacles.occupancy import OccupancyMap

__all__ = ["BACKENDS", "CHUNK_LIMIT", "CHUNK_MAX", "IN_FLIGHT_PER_WORKER",
           "LOCKSTEP_CHUNK_MAX", "LOCKSTEP_MIN_RUNS", "Chunk", "Part", "chunks",
           "default_workers", "run_campaign", "run_chunk", "run_local", "run_ray"]

BACKENDS = ("local", "ray")
# tasks handed to the pool (or Ray) ahead of the results: enough to keep every worker
# busy, few enough that a huge plan never sits in a queue (and a stop has little to cancel)
IN_FLIGHT_PER_WORKER = 2
# how long stopped pool workers get to exit on SIGTERM before they are killed
TERMINATE_S = 1.0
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
    try:  # valid when planned; a worker of another build may still refuse it
        mission = point.mission()
    except MissionError as exc:
        note = ", ".join(f"--sweep {k}={v}" for k, v in point.overrides)
        raise CampaignInputError([str(p) + (f" (with {note})" if note else "")
                                  for p in exc.problems]) from None
    try:
        occupancy = occupancy_for(mission)
    except (OSError, ValueError) as exc:
        key = "map.file" if mission.map is not None and mission.map.file else "obstacles"
        raise CampaignInputError([f"{point.file}: {key}: {exc}"]) from None
    if len(_CACHE) >= _CACHE_MAX:
        _CACHE.clear()
    _CACHE[point.fingerprint] = (mission, occupancy)
    return mission, occupancy


def run_chunk(points: tuple[PointSpec, ...], seeds: tuple[range, ...], lockstep: bool = True,
              stop: Callable[[], bool] | None = None,
              ) -> tuple[list[list[RunOutcomes]], dict[str, int]]:
    """Fly each part's ``seeds`` (in order) at its grid point ``points[i]``: in one
    lockstep batch where the points allow it (``lockstep`` and every
    ``lockstep_reason`` None), each diverted run and every other point one by one.
    Returns the outcomes per part in seed order and the count of engagements per engine
    (``CampaignResult.engine``); bad input as CampaignInputError. ``stop`` (in this
    process only) is checked by the lockstep engine between steps: CampaignStopped."""
    built = [_built(point) for point in points]
    if lockstep and all(point.lockstep_reason is None for point in points):
        rows = [(i, seed) for i, part in enumerate(seeds) for seed in part]
        try:
            batch = fly_batch(built[0][0], [seed for _, seed in rows],
                              [built[i][0].target for i, _ in rows], stop=stop)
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


def _task(plan: CampaignPlan, c: Chunk) -> tuple[tuple[PointSpec, ...], tuple[range, ...]]:
    """``run_chunk``'s points and seed ranges for chunk ``c``."""
    return (tuple(plan.points[part.point] for part in c.parts),
            tuple(range(plan.seed + part.start, plan.seed + part.stop) for part in c.parts))


def _no_progress(_: int) -> None:
    return None


def _worker_init() -> None:
    """In each pool worker: Ctrl-C (SIGINT to the terminal's process group) is the
    parent's to handle, and SIGTERM kills (the parent's handler is not inherited)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)


def _fly_here(plan: CampaignPlan, todo: Iterator[Chunk], collect: Collector,
              progress: Progress, stop: StopFlag) -> None:
    """Every chunk in this process, until done or stopped (the chunk under way is
    abandoned: its runs are not counted)."""
    for c in todo:
        if stop():
            return
        try:
            with stop.raising():
                flown = run_chunk(*_task(plan, c), c.lockstep, stop=stop)
        except CampaignStopped:
            return
        collect.add(c.parts, flown)
        progress(c.counts)


def _terminate(pool: ProcessPoolExecutor) -> None:
    """Stop the pool now: queued tasks cancelled, every worker sent SIGTERM and, after
    ``TERMINATE_S``, SIGKILL; joined (bounded)."""
    procs = list((getattr(pool, "_processes", None) or {}).values())  # before shutdown
    pool.shutdown(wait=False, cancel_futures=True)
    for proc in procs:
        with contextlib.suppress(Exception):
            proc.terminate()
    deadline = time.monotonic() + TERMINATE_S
    for proc in procs:
        proc.join(timeout=max(0.0, deadline - time.monotonic()))
    for proc in procs:
        if proc.is_alive():
            with contextlib.suppress(Exception):
                proc.kill()
            proc.join(timeout=TERMINATE_S)


def _fly_pool(plan: CampaignPlan, todo: Iterator[Chunk], collect: Collector,
              progress: Progress, stop: StopFlag, workers: int) -> None:
    """Every chunk in a pool of ``workers`` processes, at most
    ``IN_FLIGHT_PER_WORKER * workers`` submitted ahead; on a stop or an error the
    workers are terminated at once (not waited for)."""
    import multiprocessing as mp

    ctx = mp.get_context("fork" if sys.platform.startswith("linux") else "spawn")
    pool = ProcessPoolExecutor(max_workers=workers, mp_context=ctx, initializer=_worker_init)
    pending: dict[Future, Chunk] = {}
    clean = False
    try:
        for c in todo:
            while len(pending) >= IN_FLIGHT_PER_WORKER * workers and not stop():
                _collect_done(pending, collect, progress)
            if stop():
                return
            pending[pool.submit(run_chunk, *_task(plan, c), c.lockstep)] = c
        while pending and not stop():
            _collect_done(pending, collect, progress)
        clean = not stop()
    finally:
        if clean:
            pool.shutdown(wait=True)
        else:
            _terminate(pool)


def _collect_done(pending: dict[Future, Chunk], collect: Collector,
                  progress: Progress) -> None:
    """Wait up to ``POLL_S`` for tasks to finish and fold in those that did."""
    done, _ = wait(pending, timeout=POLL_S, return_when=FIRST_COMPLETED)
    for fut in done:
        c = pending.pop(fut)
        collect.add(c.parts, fut.result())
        progress(c.counts)


def run_local(plan: CampaignPlan, workers: int | None = None, chunk: int | None = None,
              progress: Progress | None = None, lockstep: bool = True,
              per_run: bool | None = None, stop: StopFlag | None = None) -> CampaignResult:
    """Fly the plan on this machine: in this process (``workers=1``) or a process pool;
    ``lockstep`` False flies every run with the one-engagement simulator. ``per_run``
    keeps every run's outcomes (None: when the plan is small enough,
    :func:`companion.campaign.result.keep_per_run`). When ``stop`` is set the flying
    stops (a pool's workers are terminated) and the result is partial."""
    progress = progress or _no_progress
    stop = stop or StopFlag()
    workers = default_workers() if workers is None else workers
    collect = Collector(plan, keep_per_run(plan, per_run))
    workers = max(1, task_count_at_least(plan, workers, chunk, workers, lockstep))
    t0 = time.perf_counter()
    if workers == 1:
        # in this process a chunk costs nothing: report every run
        _fly_here(plan, iter_chunks(plan, chunk, 1, lockstep,
                                    single_chunk=1 if chunk is None else None),
                  collect, progress, stop)
    else:
        _fly_pool(plan, iter_chunks(plan, chunk, workers, lockstep), collect, progress, stop,
                  workers)
    return collect.result("local", time.perf_counter() - t0, stop.signum)


def _ray_results(plan: CampaignPlan, todo: Iterator[Chunk], ray: ModuleType, in_flight: int,
                 stop: StopFlag) -> Iterator[tuple[Chunk, tuple]]:
    """Chunk results as they finish, at most ``in_flight`` tasks submitted ahead; what
    is still pending when this ends (done, stopped, an error) is cancelled."""
    remote = ray.remote(num_cpus=1, max_retries=1)(run_chunk)
    pending: dict = {}
    todo = iter(todo)
    exhausted = False
    try:
        while not stop():
            while not exhausted and len(pending) < in_flight:
                c = next(todo, None)
                if c is None:
                    exhausted = True
                else:
                    pending[remote.remote(*_task(plan, c), c.lockstep)] = c
            if not pending:
                return
            done, _ = ray.wait(list(pending), num_returns=1, timeout=POLL_S)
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
            lockstep: bool = True, per_run: bool | None = None,
            stop: StopFlag | None = None) -> CampaignResult:
    """Fly the plan on Ray: the running instance if this process has one, else
    ``ray.init(address)`` (None: a new local instance with ``workers`` CPUs). When
    ``stop`` is set the pending tasks are cancelled (and an instance started here is
    shut down) and the result is partial."""
    try:
        import ray
    except ImportError:
        raise CampaignInputError(
            ["--backend ray: ray is not installed (pip install 'parnav[ray]')"]) from None
    progress = progress or _no_progress
    stop = stop or StopFlag()
    collect = Collector(plan, keep_per_run(plan, per_run))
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
        todo = iter_chunks(plan, chunk, cpus, lockstep)
        t0 = time.perf_counter()
        for c, outcomes in _ray_results(plan, todo, ray, IN_FLIGHT_PER_WORKER * cpus, stop):
            collect.add(c.parts, outcomes)
            progress(c.counts)
        return collect.result("ray", time.perf_counter() - t0, stop.signum)
    finally:
        if started:
            ray.shutdown()


def run_campaign(plan: CampaignPlan, backend: str = "local", workers: int | None = None,
                 chunk: int | None = None, address: str | None = None,
                 progress: Progress | None = None, lockstep: bool = True,
                 per_run: bool | None = None, stop: StopFlag | None = None,
                 ) -> CampaignResult:
    """Fly ``plan`` on ``backend`` (:func:`run_local`, :func:`run_ray`)."""
    if backend == "local":
        return run_local(plan, workers, chunk, progress, lockstep, per_run, stop)
    if backend == "ray":
        return run_ray(plan, address, workers, chunk, progress, lockstep, per_run, stop)
    raise CampaignInputError([f"--backend: must be one of {', '.join(BACKENDS)}"])
