"""One navigation step from Python: the pure core, no simulator, no MAVLink.

Loads the demo mission, builds the step's parameters for its vehicle, and asks for one
velocity setpoint with the target where the mission puts it at t = 0. The step runs
estimate -> guidance -> limits -> collision guard -> setpoint (docs/architecture.md) and
returns every intermediate quantity in one frozen record.

    python examples/nav_step.py [MISSION]
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

from companion import load_mission, nav_params, nav_step, target_trajectory
from estimation.target_estimate import TargetEstimate
from guidance.frames import enu_to_ned
from guidance.limits import FlightState

DEMO = Path(__file__).resolve().parents[1] / "config" / "missions" / "demo.yaml"


def main(path: Path) -> int:
    mission = load_mission(path)
    vehicle = mission.vehicles[0]
    params = nav_params(vehicle, mission.sample_time_s)
    # the target as the mission starts it: its position and velocity at k = 0 (ENU)
    trajectory = target_trajectory(mission)
    p_G, v_G = trajectory.p_at(0), trajectory.v_at(0)
    estimate = TargetEstimate(t_s=0.0, p_m=p_G, v_m_s=v_G, a_m_s2=np.zeros(3))
    # the vehicle flying at its mission speed straight at the target
    flight = FlightState.from_velocity(vehicle.physical_speed_m_s * (p_G - vehicle.position_m)
                                       / np.linalg.norm(p_G - vehicle.position_m))
    step = nav_step(0, 0.0, vehicle.position_m, flight, estimate, params)
    print(f"mission {mission.name}: law {step.law} ({step.law_mode}), feasible {step.feasible}")
    print(f"range {step.rho:.2f} m, LOS pitch {step.xi_L:.4f} rad, "
          f"LOS yaw {step.vartheta_L:.4f} rad")
    print("setpoint ENU m/s:", np.round(step.v_setpoint, 4))
    print("setpoint NED m/s:", np.round(enu_to_ned(step.v_setpoint), 4))
    return 0


if __name__ == "__main__":
    raise SystemExit(main(Path(sys.argv[1]) if len(sys.argv) > 1 else DEMO))
