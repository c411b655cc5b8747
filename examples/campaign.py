"""A small Monte Carlo campaign: the noisy demo mission flown with 40 measurement seeds.

Run ``i`` re-draws the target measurement noise with seed ``seed + i``; the obstacle-free
runs are flown in lockstep (docs/campaigns.md). The summary is the ``--json`` object of
``parnav campaign`` (docs/spec/cli.md).

    python examples/campaign.py [MISSION] [RUNS]
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

from companion import plan_from_file, run_campaign

NOISY = Path(__file__).resolve().parents[1] / "config" / "missions" / "noisy" / "demo_noisy.yaml"


def main(path: Path, runs: int) -> int:
    plan = plan_from_file(path, runs)
    result = run_campaign(plan, backend="local", workers=1)
    summary = result.summary()
    print(json.dumps({k: summary[k] for k in ("mission", "runs", "intercept_rate", "time_s",
                                              "time_over_oracle", "miss_distance_m")},
                     indent=2))
    return 0


if __name__ == "__main__":
    args = sys.argv[1:]
    raise SystemExit(main(Path(args[0]) if args else NOISY, int(args[1]) if len(args) > 1 else 40))
