"""A simulated engagement, and the four guidance laws compared on it.

The offline simulator flies the SITL harness's vehicle and target models through the same
navigation step as the daemon (docs/architecture.md). Each law's intercept time is shown
against the time-optimal oracle's t* (docs/spec/guidance-math.md §7).

    python examples/simulate.py [MISSION]
"""

from __future__ import annotations

import sys
from pathlib import Path

from companion import load_mission, simulate

DEMO = Path(__file__).resolve().parents[1] / "config" / "missions" / "demo.yaml"
LAWS = ("parallel", "ppn", "apn", "pure_pursuit")


def main(path: Path) -> int:
    mission = load_mission(path)
    print(f"{'law':<14}{'intercepted':>12}{'time s':>10}{'t/t*':>8}{'miss m':>9}{'path m':>9}")
    for law in LAWS:
        result = simulate(mission, law=law, record=False)
        for run in result.vehicles:
            time_s = "-" if run.time_s is None else f"{run.time_s:.2f}"
            ratio = "-" if run.time_over_oracle is None else f"{run.time_over_oracle:.3f}"
            print(f"{law:<14}{run.intercepted!s:>12}{time_s:>10}{ratio:>8}"
                  f"{run.miss_distance_m:>9.3f}{run.path_length_m:>9.1f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main(Path(sys.argv[1]) if len(sys.argv) > 1 else DEMO))
