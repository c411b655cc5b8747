"""CSV engagement log of the offline simulator (``--log FILE``, docs/spec/cli.md).

One row per step and vehicle, true states in the mission's frame, with at least the
contract's columns ``t,vehicle,x,y,z,vx,vy,vz,target_x,target_y,target_z``, then what
the step computed (range, LOS angles, command before and after the limits), and the
mode of the step (``nav_mode``: parallel, path or brake) with the plan it was given
(status and goal, empty without one; docs/spec/guidance-math.md §14).
"""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np

from companion.sim.offline import SimulationResult
from guidance.frames import enu_to_ned

COLUMNS = [
    "t", "vehicle", "x", "y", "z", "vx", "vy", "vz", "target_x", "target_y", "target_z",
    "target_vx", "target_vy", "target_vz", "law", "law_mode", "feasible", "rho_m",
    "xi_L_rad", "vartheta_L_rad", "cmd_vx", "cmd_vy", "cmd_vz",
    "limited_speed", "limited_M1", "limited_M2",
    "target_est_x", "target_est_y", "target_est_z", "target_sigma_x", "target_sigma_y",
    "target_sigma_z", "sigma_xi_L_rad", "sigma_vartheta_L_rad",
    "nav_mode", "plan_status", "plan_goal_x", "plan_goal_y", "plan_goal_z",
]


def write_csv_log(result: SimulationResult, path: Path) -> int:
    """Write the log; return the number of rows."""
    to_frame = enu_to_ned if result.mission.frame == "ned" else np.asarray
    rows = 0
    with Path(path).open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(COLUMNS)
        for run in result.vehicles:
            for step in run.steps:
                p = to_frame(step.p_V)
                v = to_frame(step.v_setpoint)
                pg = to_frame(result.target.p_at(step.k))
                vg = to_frame(result.target.v_at(step.k))
                c = to_frame(step.v_cmd)
                est = to_frame(step.target.p_m)
                if step.target.P is not None:
                    sig = np.sqrt(np.abs(np.diag(step.target.P)[:3]))
                    sig = sig[[1, 0, 2]] if result.mission.frame == "ned" else sig
                    assert step.C_LOS is not None  # a recorded step with P has its C_LOS
                    s_los = np.sqrt(np.abs(np.diag(step.C_LOS)))
                    unc = [*(f"{x:.6f}" for x in sig), *(f"{x:.9f}" for x in s_los)]
                else:
                    unc = ["", "", "", "", ""]
                plan = step.plan
                goal = ["", "", ""] if plan is None else [
                    f"{x:.6f}" for x in to_frame(plan.goal_m)]
                w.writerow([
                    f"{step.t_s:.6f}", run.name, *(f"{x:.6f}" for x in p),
                    *(f"{x:.6f}" for x in v), *(f"{x:.6f}" for x in pg),
                    *(f"{x:.6f}" for x in vg), step.law, step.law_mode, int(step.feasible),
                    f"{step.rho:.6f}", f"{step.xi_L:.9f}", f"{step.vartheta_L:.9f}",
                    *(f"{x:.6f}" for x in c), int(step.limited.speed), int(step.limited.M1),
                    int(step.limited.M2), *(f"{x:.6f}" for x in est), *unc,
                    str(step.nav_mode), step.plan_status or "", *goal,
                ])
                rows += 1
    return rows
