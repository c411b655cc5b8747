"""Navigation: one vehicle's step from estimate to setpoint, and the engagement around it.

:func:`~companion.navigation.step.nav_step` is the pure step (guidance, eq (3) limits,
the collision guard, the geofence); a :class:`~companion.navigation.navigator.Navigator`
holds what persists between steps. :mod:`~companion.navigation.scenario` sets the
engagement up from the mission, :mod:`~companion.navigation.world` gives its obstacles,
:mod:`~companion.navigation.path_mode` chooses between parallel navigation and path
following, :mod:`~companion.navigation.planning` re-plans the global path,
:mod:`~companion.navigation.scoring` scores it (intercept, time, miss, path, contacts)
and :mod:`~companion.navigation.outcomes` names how it ends. The offline simulator, the
lockstep campaign engine and the daemon all fly through this package; it imports only
``companion.mission`` of the other sub-packages.
"""

from companion.navigation.navigator import ESTIMATORS, Navigator, make_estimator
from companion.navigation.outcomes import (
    FAILSAFE_OUTCOMES,
    Failsafe,
    Outcome,
    geofence_failsafe,
)
from companion.navigation.path_mode import ModeChoice, NavMode, PlanningRule, choose_mode
from companion.navigation.planning import (
    FreeSpaceCache,
    Replanner,
    planning_rule,
    replanner_for,
    replanner_from_spec,
)
from companion.navigation.scenario import (
    MissionInputError,
    UnsupportedFeature,
    check_supported,
    initial_state,
    target_path,
    target_trajectory,
)
from companion.navigation.scoring import EngagementScore, EngagementScoreBatch, ScoredStep
from companion.navigation.step import (
    NavParams,
    NavStep,
    arrival_entry,
    build_law,
    engagement,
    leaves_fence,
    nav_params,
    nav_step,
)
from companion.navigation.world import (
    body_contact,
    brake_model,
    guard_for,
    map_spec,
    occupancy_for,
)

__all__ = [
    "ESTIMATORS",
    "FAILSAFE_OUTCOMES",
    "EngagementScore",
    "EngagementScoreBatch",
    "Failsafe",
    "FreeSpaceCache",
    "MissionInputError",
    "ModeChoice",
    "NavMode",
    "NavParams",
    "NavStep",
    "Navigator",
    "Outcome",
    "PlanningRule",
    "Replanner",
    "ScoredStep",
    "UnsupportedFeature",
    "arrival_entry",
    "body_contact",
    "brake_model",
    "build_law",
    "check_supported",
    "choose_mode",
    "engagement",
    "geofence_failsafe",
    "guard_for",
    "initial_state",
    "leaves_fence",
    "make_estimator",
    "map_spec",
    "nav_params",
    "nav_step",
    "occupancy_for",
    "planning_rule",
    "replanner_for",
    "replanner_from_spec",
    "target_path",
    "target_trajectory",
]
