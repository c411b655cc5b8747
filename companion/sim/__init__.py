"""The offline simulator (``parnav simulate`` / ``compare``) and its outputs.

:func:`~companion.sim.offline.simulate` flies a mission with the SITL harness's vehicle
and target models through the same navigation step as the daemon and scores it with
the same scorer (:mod:`companion.navigation.scoring`); :func:`~companion.sim.csv_log.write_csv_log`
writes its per-step CSV (docs/spec/cli.md) and :func:`~companion.sim.plot.plot_results`
its figure (matplotlib, imported only when a figure is drawn).
"""

from companion.sim.csv_log import write_csv_log
from companion.sim.offline import SimulationResult, VehicleRun, simulate, synchronous_speeds
from companion.sim.plot import draw_obstacles, draw_plans, plot_results

__all__ = [
    "SimulationResult",
    "VehicleRun",
    "draw_obstacles",
    "draw_plans",
    "plot_results",
    "simulate",
    "synchronous_speeds",
    "write_csv_log",
]
