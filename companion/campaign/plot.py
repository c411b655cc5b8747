"""The campaign histogram figure (``parnav campaign --plot PNG``).

Three panels over every run and vehicle: intercept time, time over the oracle (both
over intercepted runs) and miss distance (closest approach, all runs). With a sweep,
one step histogram per grid point (the first ten; the rest pooled as "other"). The
values are those the result's tallies keep (:mod:`companion.campaign.tally`): every
run's, or past its bound every k-th run's.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from companion.campaign.result import CampaignResult
from companion.campaign.tally import Tally
from companion.sim.plot import pyplot

__all__ = ["MAX_SERIES", "plot_campaign"]

MAX_SERIES = 10
PANELS = (("intercept time (s)", "times"), ("time / oracle", "ratios"),
          ("miss distance (m)", "misses"))


def _series(result: CampaignResult) -> list[tuple[str, list[Tally]]]:
    plan = result.plan
    out = []
    for p, point in enumerate(plan.points):
        label = ", ".join(f"{k}={v}" for k, v in point.overrides) or plan.mission_name
        out.append((label, list(result.tallies[p])))
    if len(out) > MAX_SERIES:
        rest = [t for _, tallies in out[MAX_SERIES - 1:] for t in tallies]
        out = [*out[: MAX_SERIES - 1], ("other points", rest)]
    return out


def _values(tallies: list[Tally], name: str) -> np.ndarray:
    parts = [np.frombuffer(getattr(t, name), dtype=float) for t in tallies]
    return np.concatenate(parts) if parts else np.zeros(0)


def plot_campaign(result: CampaignResult, path: Path) -> None:
    series = _series(result)
    plt = pyplot()
    fig, axes = plt.subplots(1, 3, figsize=(15, 4.5))
    for ax, (title, name) in zip(axes, PANELS, strict=True):
        data = [(label, _values(tallies, name)) for label, tallies in series]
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
