"""A campaign's result: every grid point's outcomes in seed order, and its ``--json``."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from companion.campaign.outcome import VehicleOutcome, outcome_json, summarize
from companion.campaign.plan import CampaignPlan


@dataclass
class CampaignResult:
    """Per-run outcomes of every grid point, in seed order: ``runs[p][i]`` is the
    tuple of vehicle outcomes of run ``i`` (seed ``seed + i``) at point ``p``."""

    plan: CampaignPlan
    backend: str
    wall_s: float
    runs: list[list[tuple[VehicleOutcome, ...]]] = field(default_factory=list)
    flown: int = 0  # engagements actually simulated (noise-free points fly once)
    # engagements simulated by engine: "lockstep" (finished by companion.campaign.lockstep),
    # "single" (the one-engagement simulator; a noise-free point counts once) and, of
    # these, "diverted" (handed back by the lockstep engine)
    engine: dict[str, int] = field(default_factory=dict)

    def point_summary(self, p: int, per_run: bool = False) -> dict[str, Any]:
        plan = self.plan
        point = plan.points[p]
        out = self._summary([o for run in self.runs[p] for o in run], plan.runs)
        if plan.swept:
            out = {"overrides": dict(point.overrides), **out}
        if per_run:
            out["per_run"] = [
                {"seed": plan.seed + i,
                 "vehicles": [outcome_json(o) for o in run]}
                for i, run in enumerate(self.runs[p])]
        return out

    def _summary(self, outcomes: list[VehicleOutcome], runs: int) -> dict[str, Any]:
        plan = self.plan
        out: dict[str, Any] = {
            "mission": plan.mission_name, "runs": runs, "backend": self.backend,
            "wall_s": round(self.wall_s, 3), "seed": plan.seed, **summarize(outcomes)}
        if len(plan.vehicles) > 1:
            out["vehicles"] = {
                name: summarize(o for o in outcomes if o.name == name)
                for name in plan.vehicles}
        return out

    def summary(self, per_run: bool = False) -> dict[str, Any]:
        """The ``--json`` object. Without a sweep: the campaign object of docs/spec/cli.md. With
        one: the same keys pooled over the whole grid (``runs`` = every run flown)
        plus ``"sweep"``: one campaign object per grid point, each with its
        ``"overrides"`` ({key as given: value}). ``"engine"`` counts the engagements
        simulated by each engine (:attr:`engine`)."""
        if not self.plan.swept:
            out = self.point_summary(0, per_run)
        else:
            every = [o for point in self.runs for run in point for o in run]
            out = self._summary(every, self.plan.total_runs)
            out["sweep"] = [self.point_summary(p, per_run)
                            for p in range(len(self.plan.points))]
        if self.engine:
            out["engine"] = dict(self.engine)
        return out
