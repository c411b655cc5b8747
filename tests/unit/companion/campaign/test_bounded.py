"""Campaigns in bounded memory, stopped early (docs/campaigns.md): lazy tasks, tallies
folded in as chunks arrive (exact, or every k-th run past the bound), partial results.

The figures are checked against :func:`companion.campaign.outcome.summarize` over every
outcome (bit for bit where the summary is exact) and against numpy over the sampled runs.
"""

from __future__ import annotations

import itertools
import math
import multiprocessing as mp
import time

import numpy as np
import pytest

from companion.campaign.backends import run_chunk, run_local
from companion.campaign.chunking import (
    CHUNK_MAX,
    LOCKSTEP_CHUNK_MAX,
    LOCKSTEP_MIN_RUNS,
    Chunk,
    Part,
    chunks,
    iter_chunks,
)
from companion.campaign.lockstep import fly_batch
from companion.campaign.outcome import summarize
from companion.campaign.plan import CampaignInputError, parse_sweep, plan_campaign
from companion.campaign.result import PER_RUN_MAX, Collector, keep_per_run
from companion.campaign.stop import CampaignStopped, StopFlag
from companion.campaign.tally import sampled_in
from companion.mission.loader import parse_mission_text, parse_raw_text

SHORT = """\
name: bounded
sample_time: 0.05
max_time: 8
vehicles:
  - name: chaser
    position: [0, 0, 30]
    speed: 14
    limits: {v_min: 0.5, v_max: 14, M1: 1.0, M2: 1.2}
  - name: wing
    position: [10, -20, 25]
    speed: 12
    limits: {v_min: 0.5, v_max: 12}
target:
  position: [40, 30, 35]
  speed: 6
  heading: "-0.6 + 0.8*sin(0.25*t)"
  measurement:
    rate_hz: 20
    position_sigma: 3.0
    velocity_sigma: 1.0
    seed: 5
"""


def _plan(runs: int, *sweeps: str, text: str = SHORT):
    raw, lines = parse_raw_text(text, "bounded.yaml")
    return plan_campaign(raw, lines, "bounded.yaml", None, runs, None,
                         [parse_sweep(s) for s in sweeps])


def test_a_billion_runs_are_planned_and_chunked_without_materialising_them():
    plan = _plan(1_000_000_000)
    t0 = time.process_time()
    first = list(itertools.islice(iter_chunks(plan, None, 2), 3))
    assert time.process_time() - t0 < 5.0  # one run per object would take minutes
    assert [c.counts for c in first] == [LOCKSTEP_CHUNK_MAX] * 3
    assert [c.parts[0].start for c in first] == [0, 256, 512] and first[0].lockstep
    with pytest.raises(CampaignInputError, match="--runs"):
        _plan(600_000_000, "target.speed=4,7")  # 1.2e9 runs in all: past RUNS_MAX
    with pytest.raises(CampaignInputError, match="--sweep"):
        _plan(1, "target.speed=" + ",".join(str(4 + i / 100) for i in range(101)),
              "guidance.N=" + ",".join(str(3 + i / 100) for i in range(101)))


def _reference_chunks(plan, chunk, workers, lockstep=True, single_chunk=None):
    """The chunking as it was before it was lazy (every run one object), for comparison."""
    def merged(rows):
        parts = []
        for row in rows:
            last = parts[-1] if parts else None
            if (last is not None and last.point == row.point and last.stop == row.start
                    and last.counts == last.stop - last.start and row.counts == 1):
                parts[-1] = Part(last.point, last.start, row.stop, last.counts + 1)
            else:
                parts.append(row)
        return tuple(parts)

    locked = [lockstep and p.lockstep_reason is None for p in plan.points]
    noisy = sum(not p.noise_free and not lk for p, lk in zip(plan.points, locked, strict=True))
    step = chunk or single_chunk or max(
        1, min(CHUNK_MAX, math.ceil(noisy * plan.runs / max(4 * workers, 1))))
    out, groups = [], {}
    for p, point in enumerate(plan.points):
        if locked[p]:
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
            out += [Chunk((part,)) for part in merged(rows)]
            continue
        size = chunk or max(1, min(LOCKSTEP_CHUNK_MAX, math.ceil(len(rows) / max(workers, 1))))
        for begin in range(0, len(rows), size):
            out.append(Chunk(merged(rows[begin:begin + size]), lockstep=True))
    return out


@pytest.mark.parametrize("sweeps", [
    (), ("target.speed=5,7,9",), ("limits.M2=0.8,1.2",),
    ("target.measurement.position_sigma=0,3", "target.speed=5,7"),
    ("target.measurement.position_sigma=0,3", "limits.M2=0.8,1.2"),
])
@pytest.mark.parametrize(("runs", "chunk", "workers"), [(1, None, 1), (3, None, 2),
                                                       (10, 3, 2), (700, None, 2)])
def test_the_lazy_tasks_are_the_tasks_of_before(sweeps, runs, chunk, workers):
    """Which engine flies a run and in which batch depends on the plan as before."""
    plan = _plan(runs, *sweeps)
    for lockstep, single in ((True, None), (False, None), (True, 1)):
        assert chunks(plan, chunk, workers, lockstep, single) == _reference_chunks(
            plan, chunk, workers, lockstep, single)


def _fold(plan, values_max):
    """The plan's chunks flown here, folded in the reverse order (arrival order is
    free), with every run's outcomes kept."""
    collect = Collector(plan, True, values_max)
    for c in reversed(chunks(plan, 3, 2)):
        flown = run_chunk(tuple(plan.points[p.point] for p in c.parts),
                          tuple(range(plan.seed + p.start, plan.seed + p.stop) for p in c.parts),
                          c.lockstep)
        collect.add(c.parts, flown)
    return collect.result("local", 0.0)


FIGURES = ("intercept_rate", "time_s", "time_over_oracle", "miss_distance_m", "collisions")


def test_exact_tallies_give_the_summary_of_every_outcome_bit_for_bit():
    plan = _plan(12, "target.measurement.position_sigma=0,3")
    res = _fold(plan, 10_000)
    assert res.sample_every == 1 and not res.partial
    out = res.summary()
    every = [o for point in res.runs for run in point for o in run]
    assert {k: out[k] for k in FIGURES} == summarize(every)
    for p, point in enumerate(out["sweep"]):
        outcomes = [o for run in res.runs[p] for o in run]
        assert {k: point[k] for k in FIGURES} == summarize(outcomes)
        for name in ("chaser", "wing"):
            assert point["vehicles"][name] == summarize(o for o in outcomes if o.name == name)
    assert "percentile_sample" not in out and "partial" not in out


def test_past_the_bound_percentiles_come_from_every_kth_run_and_counts_stay_exact():
    plan = _plan(12)  # 24 vehicle-runs, 8 values kept at most: every 3rd run
    res = _fold(plan, 8)
    assert res.sample_every == 3
    out = res.summary()
    every = [o for run in res.runs[0] for o in run]
    exact = summarize(every)
    assert out["intercept_rate"] == exact["intercept_rate"]
    assert out["time_s"]["max"] == exact["time_s"]["max"]
    assert out["collisions"] == exact["collisions"]
    sample = [o for i, run in enumerate(res.runs[0]) if i % 3 == 0 for o in run]
    want = summarize(sample)
    assert out["miss_distance_m"] == want["miss_distance_m"]
    assert out["time_s"]["p50"] == want["time_s"]["p50"]
    assert out["miss_distance_m"] != exact["miss_distance_m"]  # really a sample
    assert out["percentile_sample"] == {"every": 3, "runs": 4}
    assert [sampled_in(a, b, 3) for a, b in ((0, 12), (1, 3), (3, 4), (4, 6))] == [4, 0, 1, 0]


def test_per_run_outcomes_are_kept_only_when_asked_and_bounded():
    small, big = _plan(3), _plan(PER_RUN_MAX + 1)
    assert keep_per_run(small, None) and not keep_per_run(big, None)
    assert not keep_per_run(small, False)
    with pytest.raises(CampaignInputError, match="--per-run"):
        keep_per_run(big, True)
    res = run_local(small, workers=1, per_run=False)
    with pytest.raises(ValueError, match="per-run"):
        _ = res.runs
    assert res.summary()["runs"] == 3 and res.runs_done == [3]


def _stop_after_first(flag: StopFlag):
    def progress(_: int) -> None:
        flag.set()
    return progress


@pytest.mark.parametrize("workers", [1, 2])
def test_a_stopped_campaign_returns_the_partial_result_of_its_finished_chunks(workers):
    plan = _plan(40)
    flag = StopFlag()
    res = run_local(plan, workers=workers, chunk=4, progress=_stop_after_first(flag),
                    stop=flag)
    assert res.partial and res.stopped_by is None
    done = res.runs_done[0]
    assert 4 <= done < 40 and done % 4 == 0
    out = res.summary(per_run=True)
    assert out["partial"] is True and out["runs_done"] == done and out["runs"] == 40
    kept = [run for run in res.runs[0] if run is not None]
    assert len(out["per_run"]) == len(kept) == done
    assert {k: out[k] for k in FIGURES} == summarize(o for run in kept for o in run)
    assert not mp.active_children()  # the pool's workers are gone


def test_the_lockstep_engine_checks_the_stop_flag_between_steps():
    mission = parse_mission_text(SHORT)
    calls = []

    def stop() -> bool:
        calls.append(1)
        return len(calls) > 5

    with pytest.raises(CampaignStopped):
        fly_batch(mission, [1, 2, 3], stop=stop)
    assert len(calls) == 6  # five steps flown, stopped before the sixth
    assert fly_batch(mission, [1], stop=lambda: False) == fly_batch(mission, [1])


def test_the_collector_sizes_do_not_grow_with_the_runs():
    """Past the bound, what a tally keeps is bounded by values_max, not by the runs."""
    plan = _plan(1_000_000)
    collect = Collector(plan, False, 1000)
    assert collect.every == 2000 and collect.per_run is None
    flown = run_chunk((plan.points[0],), (range(plan.seed, plan.seed + 1),), False)
    run = flown[0][0][0]
    arrived = range(0, 1_000_000, 997)  # a run now and then, everywhere in the range
    for i in arrived:
        collect.add((Part(0, i, i + 1, 1),), ([[run]], {}))
    kept = [len(t.misses) for t in collect.tallies[0]]
    assert kept == [len([i for i in arrived if i % 2000 == 0])] * 2
    assert collect.runs_done == [len(arrived)] and collect.tallies[0][0].runs == len(arrived)
    assert np.all(np.frombuffer(collect.tallies[0][0].misses) == run[0].miss_distance_m)
