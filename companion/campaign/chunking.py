"""A campaign plan cut into tasks (chunks of consecutive seeds), generated lazily.

:func:`iter_chunks` yields the tasks one at a time, computed from the plan's counts:
a plan of a billion runs costs no more memory than one of ten (the backends keep only
the chunks in flight). :func:`chunks` is the same as a list, for small plans and tests.
The tasks are the same whichever way they are produced: which engine flies a run
depends on the plan, never on the workers or the chunking.
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from dataclasses import dataclass

from companion.campaign.plan import CampaignPlan, PointSpec

__all__ = ["CHUNK_LIMIT", "CHUNK_MAX", "LOCKSTEP_CHUNK_MAX", "LOCKSTEP_MIN_RUNS", "Chunk",
           "Part", "chunks", "iter_chunks", "task_count_at_least"]

CHUNK_MAX = 16
LOCKSTEP_CHUNK_MAX = 256
# the largest --chunk: a lockstep batch holds a few kB per run (the IMM's states and
# covariances of every run), so 4096 runs stay within tens of MB per worker
CHUNK_LIMIT = 4096
# a lockstep group with fewer runs is flown one by one: the engine's fixed cost per
# step (a few hundred numpy calls) exceeds what one to three engagements cost alone
LOCKSTEP_MIN_RUNS = 4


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


def iter_chunks(plan: CampaignPlan, chunk: int | None, workers: int,
                lockstep: bool = True, single_chunk: int | None = None) -> Iterator[Chunk]:
    """The plan's tasks, one at a time, unless ``chunk`` says otherwise:

    * a point flown one by one: consecutive seeds, about four chunks per worker (at
      most ``CHUNK_MAX`` runs each, so the progress bar moves; ``single_chunk``
      replaces this default); a noise-free point is one engagement standing for all;
    * points the lockstep engine flies: grouped by ``lockstep_group`` (the same
      mission but for the target's motion), every group's runs (a noise-free point's
      one engagement) cut into an even share per worker, at most
      ``LOCKSTEP_CHUNK_MAX`` (the engine's cost per run falls with the batch); a group
      of fewer than ``LOCKSTEP_MIN_RUNS`` runs is flown one by one instead.

    The points flown one by one come first, then the lockstep groups in plan order.
    A task costs about a millisecond to hand over; a run, hundreds of them."""
    def locked(p: PointSpec) -> bool:
        return lockstep and p.lockstep_reason is None

    noisy = sum(not p.noise_free and not locked(p) for p in plan.points)
    step = chunk or single_chunk or max(
        1, min(CHUNK_MAX, math.ceil(noisy * plan.runs / max(4 * workers, 1))))
    groups: dict[str, list[int]] = {}  # lockstep group -> its points, in plan order
    for p, point in enumerate(plan.points):
        if locked(point):
            groups.setdefault(point.lockstep_group or "", []).append(p)
        elif point.noise_free:
            yield Chunk((Part(p, 0, 1, plan.runs),))
        else:
            for start in range(0, plan.runs, step):
                stop = min(start + step, plan.runs)
                yield Chunk((Part(p, start, stop, stop - start),))
    for members in groups.values():
        yield from _group_chunks(plan, members, chunk, workers)


def _group_chunks(plan: CampaignPlan, members: list[int], chunk: int | None,
                  workers: int) -> Iterator[Chunk]:
    """One lockstep group's tasks: its rows (a run of a noisy point, the one engagement
    of a noise-free point) in plan order, cut into batches; consecutive runs of one
    point form one part."""
    lengths = [1 if plan.points[p].noise_free else plan.runs for p in members]
    total = sum(lengths)

    def part(m: int, begin: int, end: int) -> Part:
        p = members[m]
        return (Part(p, 0, 1, plan.runs) if plan.points[p].noise_free
                else Part(p, begin, end, end - begin))

    if total < LOCKSTEP_MIN_RUNS:
        for m, length in enumerate(lengths):
            yield Chunk((part(m, 0, length),))
        return
    size = chunk or max(1, min(LOCKSTEP_CHUNK_MAX, math.ceil(total / max(workers, 1))))
    m, offset = 0, 0  # the member and the row within it where the next batch starts
    for begin in range(0, total, size):
        need = min(size, total - begin)
        parts: list[Part] = []
        while need:
            take = min(need, lengths[m] - offset)
            parts.append(part(m, offset, offset + take))
            need -= take
            offset += take
            if offset == lengths[m]:
                m, offset = m + 1, 0
        yield Chunk(tuple(parts), lockstep=True)


def chunks(plan: CampaignPlan, chunk: int | None, workers: int,
           lockstep: bool = True, single_chunk: int | None = None) -> list[Chunk]:
    """:func:`iter_chunks` as a list (a small plan's)."""
    return list(iter_chunks(plan, chunk, workers, lockstep, single_chunk))


def task_count_at_least(plan: CampaignPlan, n: int, chunk: int | None, workers: int,
                        lockstep: bool = True) -> int:
    """``min(n, number of tasks)``, without generating more than ``n`` of them."""
    count = 0
    for _ in iter_chunks(plan, chunk, workers, lockstep):
        count += 1
        if count >= n:
            break
    return count
