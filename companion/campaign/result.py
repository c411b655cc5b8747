"""A campaign's result: its figures per grid point and vehicle, and its ``--json``.

The outcomes are folded into :class:`~companion.campaign.tally.Tally` objects as the
chunks arrive (:class:`Collector`): bounded memory whatever the number of runs
(``docs/campaigns.md``). Every run's outcomes are kept as well only when asked
(``per_run``), and at most :data:`PER_RUN_MAX` runs in all (a few hundred bytes each).
A campaign stopped early (:mod:`companion.campaign.stop`) gives a partial result: the
figures of the runs finished so far, marked ``"partial": true`` with ``"runs_done"``.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

from companion.campaign.chunking import Part
from companion.campaign.outcome import RunOutcomes, outcome_json
from companion.campaign.plan import CampaignInputError, CampaignPlan
from companion.campaign.tally import (
    VALUES_MAX,
    Tally,
    sample_every,
    sampled_in,
    summarize_tallies,
)

__all__ = ["PER_RUN_MAX", "CampaignResult", "Collector", "keep_per_run"]

PER_RUN_MAX = 100_000  # runs (over the whole grid) whose every outcome may be kept


def keep_per_run(plan: CampaignPlan, per_run: bool | None) -> bool:
    """Whether every run's outcomes are kept: ``per_run`` (None: when the plan has at
    most ``PER_RUN_MAX`` runs); True past it is ``CampaignInputError`` naming --per-run."""
    if per_run is None:
        return plan.total_runs <= PER_RUN_MAX
    if per_run and plan.total_runs > PER_RUN_MAX:
        raise CampaignInputError([
            f"--per-run: at most {PER_RUN_MAX} runs in all ({plan.total_runs} asked); "
            "the summary alone has no bound"])
    return per_run


@dataclass
class CampaignResult:
    """The figures of every grid point: ``tallies[p][v]`` for point ``p`` and vehicle
    ``v`` (plan order). ``runs[p][i]`` (when kept) is the tuple of vehicle outcomes of
    run ``i`` (seed ``seed + i``) at point ``p``; None for a run a partial result did
    not finish."""

    plan: CampaignPlan
    backend: str
    wall_s: float
    tallies: list[list[Tally]]
    per_run: list[list[RunOutcomes | None]] | None = None
    flown: int = 0  # engagements actually simulated (noise-free points fly once)
    # engagements simulated by engine: "lockstep" (finished by companion.campaign.lockstep),
    # "single" (the one-engagement simulator; a noise-free point counts once) and, of
    # these, "diverted" (handed back by the lockstep engine)
    engine: dict[str, int] = field(default_factory=dict)
    runs_done: list[int] = field(default_factory=list)  # per point
    partial: bool = False  # stopped before every run was flown
    stopped_by: int | None = None  # the signal that stopped it (None: not one)
    sample_every: int = 1  # percentiles from every k-th run (1: exact, every run)

    @property
    def runs(self) -> list[list[RunOutcomes | None]]:
        if self.per_run is None:
            raise ValueError("the per-run outcomes were not kept (per_run, "
                             f"at most {PER_RUN_MAX} runs)")
        return self.per_run

    def point_summary(self, p: int, per_run: bool = False) -> dict[str, Any]:
        plan = self.plan
        point = plan.points[p]
        out = self._summary([p], plan.runs)
        if plan.swept:
            out = {"overrides": dict(point.overrides), **out}
        if per_run:
            out["per_run"] = [
                {"seed": plan.seed + i, "vehicles": [outcome_json(o) for o in run]}
                for i, run in enumerate(self.runs[p]) if run is not None]
        return out

    def _summary(self, points: Sequence[int], runs: int) -> dict[str, Any]:
        plan = self.plan
        out: dict[str, Any] = {"mission": plan.mission_name, "runs": runs}
        if self.partial:
            out.update(partial=True, runs_done=sum(self.runs_done[p] for p in points))
        out.update({"backend": self.backend, "wall_s": round(self.wall_s, 3),
                    "seed": plan.seed,
                    **summarize_tallies([t for p in points for t in self.tallies[p]])})
        if self.sample_every > 1:
            out["percentile_sample"] = {
                "every": self.sample_every,
                "runs": sum(self.tallies[p][0].sampled for p in points)}
        if len(plan.vehicles) > 1:
            out["vehicles"] = {
                name: summarize_tallies([self.tallies[p][v] for p in points])
                for v, name in enumerate(plan.vehicles)}
        return out

    def summary(self, per_run: bool = False) -> dict[str, Any]:
        """The ``--json`` object. Without a sweep: the campaign object of docs/spec/cli.md. With
        one: the same keys pooled over the whole grid (``runs`` = every run flown)
        plus ``"sweep"``: one campaign object per grid point, each with its
        ``"overrides"`` ({key as given: value}). ``"engine"`` counts the engagements
        simulated by each engine (:attr:`engine`); a partial result has ``"partial":
        true`` and ``"runs_done"`` (finished runs) next to ``"runs"`` (planned)."""
        if not self.plan.swept:
            out = self.point_summary(0, per_run)
        else:
            out = self._summary(range(len(self.plan.points)), self.plan.total_runs)
            out["sweep"] = [self.point_summary(p, per_run)
                            for p in range(len(self.plan.points))]
        if self.engine:
            out["engine"] = dict(self.engine)
        return out


class Collector:
    """Folds chunk results into the tallies as they arrive (in any order); keeps every
    run's outcomes in seed order when ``per_run``. A noise-free point's one engagement
    is counted for all its runs."""

    def __init__(self, plan: CampaignPlan, per_run: bool, values_max: int = VALUES_MAX,
                 ) -> None:
        self.plan = plan
        self.every = sample_every(plan.total_runs * len(plan.vehicles), values_max)
        self.tallies = [[Tally() for _ in plan.vehicles] for _ in plan.points]
        self.per_run: list[list[RunOutcomes | None]] | None = (
            [[None] * plan.runs for _ in plan.points] if per_run else None)
        self.runs_done = [0] * len(plan.points)
        self.flown = 0
        self.engine = {"lockstep": 0, "single": 0, "diverted": 0}

    def add(self, parts: Sequence[Part],
            flown: tuple[list[list[RunOutcomes]], dict[str, int]]) -> None:
        per_part, engine = flown
        for key, n in engine.items():
            self.engine[key] += n
        for part, outcomes in zip(parts, per_part, strict=True):
            self.flown += len(outcomes)
            self.runs_done[part.point] += part.counts
            tallies = self.tallies[part.point]
            if part.counts != part.stop - part.start:  # noise-free: one stands for all
                keep = sampled_in(0, part.counts, self.every)
                for tally, o in zip(tallies, outcomes[0], strict=True):
                    tally.add(o, part.counts, keep)
                if self.per_run is not None:
                    self.per_run[part.point] = [outcomes[0]] * self.plan.runs
                continue
            for i, run in zip(range(part.start, part.stop), outcomes, strict=True):
                keep = int(i % self.every == 0)
                for tally, o in zip(tallies, run, strict=True):
                    tally.add(o, 1, keep)
            if self.per_run is not None:
                self.per_run[part.point][part.start:part.stop] = outcomes

    @property
    def complete(self) -> bool:
        return all(done == self.plan.runs for done in self.runs_done)

    def result(self, backend: str, wall_s: float, stopped_by: int | None = None,
               ) -> CampaignResult:
        return CampaignResult(self.plan, backend, wall_s, self.tallies, self.per_run,
                              self.flown, dict(self.engine), list(self.runs_done),
                              partial=not self.complete, stopped_by=stopped_by,
                              sample_every=self.every)
