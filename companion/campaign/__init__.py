"""Monte Carlo campaigns (``parnav campaign``, ``docs/spec/cli.md``): many runs of a mission.

A campaign flies a mission once per measurement seed, optionally over a grid of
``--sweep`` overrides of its keys (``docs/spec/mission-format.md``):
:mod:`companion.campaign.plan` validates the sweeps and every grid point into a
:class:`CampaignPlan`; :mod:`companion.campaign.backends` flies the plan on this machine
or a Ray cluster, each run with :func:`fly` (:mod:`companion.campaign.outcome`, the
offline simulator) or a chunk of seeds at once with :func:`fly_batch` (the lockstep
engine, :mod:`companion.campaign.lockstep`, which :func:`batch_reason` says it can fly);
:class:`CampaignResult` (:mod:`companion.campaign.result`) holds the outcomes and their
``--json`` summary, and :func:`plot_campaign` (:mod:`companion.campaign.plot`) draws
their histograms. A campaign runs in bounded memory (:mod:`companion.campaign.chunking`
generates its tasks lazily, :mod:`companion.campaign.tally` folds the outcomes in as
they arrive) and stops early on a :class:`StopFlag` (:mod:`companion.campaign.stop`,
set by SIGINT / SIGTERM in ``parnav campaign``) with a partial result.
"""

from companion.campaign.backends import (
    BACKENDS,
    default_workers,
    run_campaign,
    run_chunk,
    run_local,
    run_ray,
)
from companion.campaign.lockstep import batch_reason, fly_batch
from companion.campaign.outcome import RunOutcomes, VehicleOutcome, fly, summarize, with_seed
from companion.campaign.plan import (
    POINTS_MAX,
    RUNS_MAX,
    CampaignInputError,
    CampaignPlan,
    PointSpec,
    Sweep,
    expand_key_path,
    parse_key_path,
    parse_sweep,
    plan_campaign,
    plan_from_file,
    set_key_path,
)
from companion.campaign.plot import plot_campaign
from companion.campaign.result import PER_RUN_MAX, CampaignResult
from companion.campaign.stop import CampaignStopped, StopFlag, stop_on_signals
from companion.campaign.tally import VALUES_MAX, Tally

__all__ = [
    "BACKENDS",
    "PER_RUN_MAX",
    "POINTS_MAX",
    "RUNS_MAX",
    "VALUES_MAX",
    "CampaignInputError",
    "CampaignPlan",
    "CampaignResult",
    "CampaignStopped",
    "PointSpec",
    "RunOutcomes",
    "StopFlag",
    "Sweep",
    "Tally",
    "VehicleOutcome",
    "batch_reason",
    "default_workers",
    "expand_key_path",
    "fly",
    "fly_batch",
    "parse_key_path",
    "parse_sweep",
    "plan_campaign",
    "plan_from_file",
    "plot_campaign",
    "run_campaign",
    "run_chunk",
    "run_local",
    "run_ray",
    "set_key_path",
    "stop_on_signals",
    "summarize",
    "with_seed",
]
