"""The campaign histogram figure (``parnav campaign --plot PNG``).

Three panels over every run and vehicle: intercept time, time over the oracle (both
over intercepted runs) and miss distance (closest approach, all runs). With a sweep,
one step histogram per grid point (the first ten; the rest pooled as "other").
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from companion.campaign.result import CampaignResult
from companion.sim.plot import pyplot

MAX_SERIES = 10


def _series(result: CampaignResult) -> list[tuple[str, list]]:
    plan = result.plan
    out = []
    for p, point in enumerate(plan.points):
        label = ", ".join(f"{k}={v}" for k, v in point.overrides) or plan.mission_name
        out.append((label, [o for run in result.runs[p] for o in run]))
    if len(out) > MAX_SERIES:
        rest = [o for _, outcomes in out[MAX_SERIES - 1:] for o in outcomes]
        out = [*out[: MAX_SERIES - 1], ("other points", rest)]
    return out


def plot_campaign(result: CampaignResult, path: Path) -> None:
    series = _series(result)
    plt = pyplot()
    fig, axes = plt.subplots(1, 3, figsize=(15, 4.5))
    panels = [
        ("intercept time (s)", lambda o: o.time_s if o.intercepted else None),
        ("time / oracle", lambda o: o.time_over_oracle if o.intercepted else None),
        ("miss distance (m)", lambda o: o.miss_distance_m),
    ]
    for ax, (title, value) in zip(axes, panels, strict=True):
        data = [(label, np.array([v for o in outcomes if (v := value(o)) is not None],
                                 dtype=float)) for label, outcomes in series]
        finite = [d[np.isfinite(d)] for _, d in data]
        everything = np.concatenate(finite) if finite else np.array([])
        if everything.size == 0:
            ax.text(0.5, 0.5, "no data (no intercepts)", ha="center", va="center",
                    transform=ax.transAxes)
        else:
            lo, hi = float(everything.min()), float(everything.max())
            bins = np.linspace(lo, hi if hi > lo else lo + 1e-6, 31)
            for (label, _), d in zip(data, finite, strict=True):
                if d.size:
                    ax.hist(d, bins=bins, histtype="step", lw=1.4, label=label)
        ax.set_xlabel(title)
        ax.set_ylabel("runs")
        ax.grid(alpha=0.3)
    if len(series) > 1:
        axes[0].legend(fontsize=7)
    plan = result.plan
    fig.suptitle(f"{plan.mission_name}: {plan.runs} runs per point, seeds "
                 f"{plan.seed}..{plan.seed + plan.runs - 1} ({result.backend})")
    fig.tight_layout()
    try:
        fig.savefig(path, dpi=110)
    finally:
        plt.close(fig)
