"""One navigation step: estimate -> guidance -> limits -> collision guard -> setpoint.

:func:`nav_step` is pure and synchronous. The offline simulator and the asyncio daemon
both call it; only what feeds it differs. It returns a frozen :class:`NavStep` with the
setpoint and every intermediate quantity of the glossary, so logs, tests and the CLI
read one record.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from companion.mission.model import GuidanceSpec, VehicleSpec
from companion.navigation.path_mode import NavMode, PlanningRule, choose_mode, path_speed_scale
from estimation.los_covariance import los_covariance_from_parts
from estimation.target_estimate import TargetEstimate
from guidance.arrival import ArrivalEntry
from guidance.baselines import APN, PPN, PurePursuit
from guidance.frames import M_IL, los_angles
from guidance.law import Engagement, GuidanceLaw
from guidance.limits import FlightState, LimitFlags, RateLimits, apply_limits
from guidance.parallel import ParallelNavigation
from obstacles.avoidance import Guard, GuardAction
from obstacles.planner import Plan

_ZERO3 = np.zeros((3, 3))


@dataclass(frozen=True)
class NavParams:
    """What the step needs to know about one vehicle."""

    law: GuidanceLaw
    limits: RateLimits
    speed_m_s: float  # physical commanded speed |v_V|
    Ts: float  # s
    guard: Guard | None = None  # the collision guard (obstacles / map), None: no map
    fence_m: np.ndarray | None = None  # geofence bounds, ENU [[min xyz], [max xyz]]
    # compute the LOS-angle covariance (eqs 39-48 corrected) for the record; guidance
    # does not read it, so runs that keep no record (campaigns) skip it (~17 % of a step)
    los_covariance: bool = True
    # the two modes (docs/spec/guidance-math.md §14) with a global plan; None (no map,
    # ``map.planner.enabled: false``): the law's command through the guard alone
    planning: PlanningRule | None = None


@dataclass(frozen=True)
class NavStep:
    k: int
    t_s: float
    p_V: np.ndarray  # vehicle position the step used, ENU m
    v_V: np.ndarray  # vehicle velocity as flown, ENU m/s
    target: TargetEstimate
    rho: float  # range, m
    xi_L: float  # LOS pitch, rad
    vartheta_L: float  # LOS yaw, rad
    law: str
    law_mode: str
    feasible: bool
    v_cmd: np.ndarray  # the mode's command before limits: the law's, the path's or zero
    v_setpoint: np.ndarray  # what is sent: after eq (3) (and the guard)
    flight: FlightState  # polar form of v_setpoint, with the limiter's turn memory
    limited: LimitFlags
    rho_dot: float  # predicted over the step with v_setpoint, m/s
    xi_L_dot: float  # rad/s
    vartheta_L_dot: float  # rad/s
    C_LOS: np.ndarray | None = None  # 2x2 covariance of (xi_L, vartheta_L), eqs 39-48 corrected
    guard_action: GuardAction = GuardAction.NONE  # what the guard did; NONE without a map
    geofence: bool = False  # the step would have left the geofence: braked instead
    nav_mode: NavMode = NavMode.PARALLEL  # parallel navigation, path following or brake
    plan_status: str | None = None  # the status of the plan given to the step (None: none)
    plan: Plan | None = None  # the plan given to the step (followed when nav_mode is PATH)


def build_law(spec: GuidanceSpec, negative_speed: bool = False) -> GuidanceLaw:
    """The law object a vehicle's ``guidance`` block asks for."""
    if spec.law == "parallel":
        return ParallelNavigation(
            case=spec.case,
            los_pitch=spec.los_pitch,
            los_yaw=spec.los_yaw,
            negative_speed=negative_speed,
            predictive=spec.predictive,
        )
    if spec.law == "ppn":
        return PPN(N=spec.N)
    if spec.law == "apn":
        return APN(N=spec.N)
    if spec.law == "pure_pursuit":
        return PurePursuit()
    raise ValueError(f"unknown guidance law {spec.law!r}")


def nav_params(vehicle: VehicleSpec, Ts: float, law: str | None = None,
               guard: Guard | None = None, fence_m: np.ndarray | None = None,
               los_covariance: bool = True,
               planning: PlanningRule | None = None) -> NavParams:
    """Parameters of the step for a mission vehicle; ``law`` overrides its own;
    ``planning``: the two modes with a global plan (needs a ``guard``)."""
    spec = vehicle.guidance if law is None else GuidanceSpec(
        law=law,
        case=vehicle.guidance.case if law == "parallel" else None,
        los_pitch=vehicle.guidance.los_pitch if law == "parallel" else None,
        los_yaw=vehicle.guidance.los_yaw if law == "parallel" else None,
        N=vehicle.guidance.N,
        predictive=vehicle.guidance.predictive and law == "parallel",
    )
    assert vehicle.limits is not None
    return NavParams(
        law=build_law(spec, vehicle.speed_m_s < 0),
        limits=vehicle.limits,
        speed_m_s=vehicle.physical_speed_m_s,
        Ts=Ts,
        guard=guard,
        fence_m=None if fence_m is None else np.asarray(fence_m, dtype=float),
        los_covariance=los_covariance,
        planning=planning if guard is not None else None,
    )


def engagement(k: int, t_s: float, p_V: np.ndarray, flight: FlightState,
               target: TargetEstimate, params: NavParams,
               speed_m_s: float | None = None) -> Engagement:
    """The law's inputs for this step (also what the arrival planner evaluates)."""
    return Engagement(
        p_V=p_V, v_V=flight.velocity, p_G=target.p_m, v_G=target.v_m_s, a_G=target.a_m_s2,
        speed_m_s=params.speed_m_s if speed_m_s is None else speed_m_s, Ts=params.Ts,
        k=k, t_s=t_s,
    )


def arrival_entry(k: int, t_s: float, p_V: np.ndarray, flight: FlightState,
                  target: TargetEstimate, params: NavParams) -> ArrivalEntry:
    """One vehicle's entry for :func:`guidance.arrival.plan_synchronous`: its law, this
    step's engagement and its speed bounds (``v_max``, or the mission speed where the
    bound is open)."""
    v_max = params.limits.v_max_m_s
    v_max = v_max if np.isfinite(v_max) else params.speed_m_s
    return ArrivalEntry(params.law, engagement(k, t_s, p_V, flight, target, params),
                        min(params.limits.v_min_m_s, v_max), v_max)


def _mode_command(params: NavParams, p_V: np.ndarray, target: TargetEstimate,
                  plan: Plan | None, prev_mode: NavMode, t_s: float, speed_m_s: float,
                  extra_stop_s: float, law_cmd: np.ndarray,
                  ) -> tuple[np.ndarray, np.ndarray, NavMode]:
    """(command, point the guard ranks toward, mode) of this step: the law's command
    toward the target without a planning rule, else
    :func:`~companion.navigation.path_mode.choose_mode`'s, slowed (PATH and PARALLEL)
    by :func:`~companion.navigation.path_mode.path_speed_scale` over the guard's reach:
    the guard would otherwise refuse it for an obstacle beyond the plan's next turn or
    beyond the target, and its candidates climb over the map (blank above its bounds)."""
    g = params.guard
    if params.planning is None or g is None:
        return law_cmd, target.p_m, NavMode.PARALLEL
    choice = choose_mode(params.planning, g.map, g.config.radius_m, p_V, target.p_m, plan,
                         prev_mode, t_s, speed_m_s)
    v_cmd = law_cmd if choice.v_cmd is None else choice.v_cmd
    toward = target.p_m if choice.toward_m is None else choice.toward_m
    if choice.mode != NavMode.BRAKE and float(np.linalg.norm(v_cmd)) > 0.0:
        goal = float(np.linalg.norm(np.asarray(toward, dtype=float) - p_V))

        def reach_s(speed: float) -> float:
            return (params.Ts + g.stop_time_s(speed, extra_stop_s)
                    + g.ahead_s(params.limits, speed, extra_stop_s, params.Ts, goal))

        v_cmd = v_cmd * path_speed_scale(g.map, g.config.radius_m, p_V, v_cmd, reach_s,
                                         g.config.detection_range_m)
    return v_cmd, toward, choice.mode


def nav_step(
    k: int,
    t_s: float,
    p_V: np.ndarray,
    flight: FlightState,
    target: TargetEstimate,
    params: NavParams,
    v_flown: np.ndarray | None = None,
    speed_m_s: float | None = None,
    extra_stop_s: float = 0.0,
    plan: Plan | None = None,
    prev_mode: NavMode = NavMode.PARALLEL,
) -> NavStep:
    """Compute the next velocity setpoint for one vehicle.

    ``flight`` is the last setpoint's flight state (the limiter's reference);
    ``v_flown`` the vehicle's actual velocity where it lags the setpoint (the guard's
    lag fan), default ``flight.velocity``; ``speed_m_s`` replaces the commanded speed
    for this step (the synchronous-arrival plan, :mod:`guidance.arrival`);
    ``extra_stop_s`` the stop time the link adds this step (measured by the daemon,
    :meth:`obstacles.avoidance.Guard.stop_time_s`; 0 offline); ``plan``
    the latest global plan and ``prev_mode`` the previous step's mode (both inputs: the
    step plans nothing and remembers nothing), read only when ``params.planning`` is set:
    then the step flies parallel navigation, path following or the brake
    (:func:`companion.navigation.path_mode.choose_mode`, docs/spec/guidance-math.md §14),
    every command through the same limits. The collision guard, when the mission has a
    map, is the last stage: no setpoint whose swept step touches an occupied cell leaves
    this function (docs/spec/guidance-math.md §13)."""
    v_V = flight.velocity
    eng = engagement(k, t_s, p_V, flight, target, params, speed_m_s)
    cmd = params.law.command(eng)
    v_cmd, toward, mode = _mode_command(params, p_V, target, plan, prev_mode, t_s,
                                        eng.speed_m_s, extra_stop_s, cmd.v_cmd)
    new_flight, flags = apply_limits(flight, v_cmd, params.limits, params.Ts)
    guard_action = GuardAction.NONE
    if params.guard is not None:
        # in PATH the guard ranks its candidates toward the look-ahead point, not the target
        decision = params.guard.step(p_V, v_V if v_flown is None else v_flown, flight,
                                     new_flight, params.limits, params.Ts, toward,
                                     extra_stop_s)
        new_flight, guard_action = decision.flight, decision.action
    fenced = False
    if params.fence_m is not None and leaves_fence(p_V, new_flight.velocity, params.Ts,
                                                   params.fence_m):
        # the setpoint would leave the geofence: brake; the caller takes the fence action
        new_flight, _ = apply_limits(flight, np.zeros(3), params.limits, params.Ts)
        fenced = True
    v_sp = new_flight.velocity

    r = target.p_m - p_V
    rho = float(np.linalg.norm(r))
    xi_L, vartheta_L = (float(a) for a in los_angles(r))
    e1, e2, e3 = M_IL(xi_L, vartheta_L)
    v_rel = target.v_m_s - v_sp
    if rho > 0.0:
        rho_dot = float(e1 @ v_rel)
        xi_dot = float(e3 @ v_rel) / rho
        cos_xi = float(np.cos(xi_L))
        th_dot = float(e2 @ v_rel) / (rho * cos_xi) if abs(cos_xi) > 1e-12 else float("nan")
    else:
        rho_dot = xi_dot = th_dot = 0.0
    C_LOS = None
    if target.P is not None and params.los_covariance:
        # the vehicle's own position is taken as known (autopilot EKF, metre level)
        C_LOS = los_covariance_from_parts(target.p_m, p_V, target.P[:3, :3], _ZERO3)
    return NavStep(
        k=k, t_s=t_s, p_V=np.asarray(p_V, dtype=float), v_V=v_V, target=target,
        rho=rho, xi_L=xi_L, vartheta_L=vartheta_L,
        law=params.law.name, law_mode=cmd.mode, feasible=cmd.feasible,
        v_cmd=v_cmd, v_setpoint=v_sp, flight=new_flight, limited=flags,
        rho_dot=rho_dot, xi_L_dot=xi_dot, vartheta_L_dot=th_dot, C_LOS=C_LOS,
        guard_action=guard_action, geofence=fenced, nav_mode=mode,
        plan_status=None if plan is None or params.planning is None else str(plan.status),
        plan=plan if params.planning is not None else None,
    )


def leaves_fence(p_V: np.ndarray, v: np.ndarray, Ts: float, fence_m: np.ndarray,
                 ) -> bool | np.ndarray:
    """The geofence rule of the step: inside the box ``fence_m`` now and outside it after
    flying ``v`` for ``Ts`` (a vehicle already outside is not braked by it). Over a
    leading batch axis (the lockstep campaign engine) an array of bools."""
    def inside(p: np.ndarray) -> np.ndarray:
        return np.all(p >= fence_m[0], axis=-1) & np.all(p <= fence_m[1], axis=-1)

    out = inside(p_V) & ~inside(p_V + Ts * v)
    return bool(out) if out.ndim == 0 else out
