"""Navigation: the steps of the cascade as components a robot stack can call.

Between the Eq. 1-10 components (mapping, planning, localization) and the
reference agent, each module here owns one behaviour and returns a typed
outcome (DESIGN.md section 7):

* :class:`CascadeController` (gate, cool-downs, budget, fault isolation via
  :class:`GeometryGuard`, the short-window fallback -> :class:`CascadeOutcome`);
* :class:`ArrivalCheck` (photometric and geometric confirmation -> :class:`ArrivalResult`);
* :func:`place_target` and :func:`goal_estimate` (snap a goal estimate out of
  obstacles -> :class:`TargetPlacement`, :class:`GoalEstimate`);
* :class:`ApproachController` (drive onto the estimate, align -> :class:`ApproachOutcome`);
* :class:`StuckMonitor` (stuck detection and bounded recoveries);
* :class:`ScanScheduler` (look-around, scans, revisits -> :class:`FallbackOutcome`);
* :class:`GoalEvidence` (every registration; the best-supported one when nothing is left);
* :class:`HoldScheduler` (stand still and average frames where a noisy view almost registered);
* :class:`MotionAdapter` (the only place that knows discrete from continuous actions);
* :class:`BlockedCells` and :class:`Costmap` (the blocked-cell layer and planning on it).

Diagnostics are :class:`Event` values (a kind and a sentence), never parsed.
"""

from anyimagenav.navigation.approach import (
    ApproachConfig,
    ApproachController,
    ApproachOutcome,
    ApproachPhase,
    ApproachStatus,
)
from anyimagenav.navigation.arrival import (
    ArrivalCheck,
    ArrivalResult,
    ArrivalVerdict,
    grey_grid,
    photometric_match,
)
from anyimagenav.navigation.cascade import (
    CascadeConfig,
    CascadeController,
    CascadeOutcome,
    CascadeStatus,
    GeometryGuard,
)
from anyimagenav.navigation.costmap import BlockedCells, Costmap, disk_mask
from anyimagenav.navigation.events import Event, EventKind
from anyimagenav.navigation.evidence import EvidenceConfig, GoalEvidence, GoalSighting
from anyimagenav.navigation.hold import HoldConfig, HoldScheduler
from anyimagenav.navigation.map_reset import MapReset, MapResetConfig
from anyimagenav.navigation.motion import ActionConfig, ActionMode, MotionAdapter
from anyimagenav.navigation.scan import (
    ExploreConfig,
    FallbackOutcome,
    FallbackStatus,
    ScanScheduler,
)
from anyimagenav.navigation.stuck import ForwardSample, StuckConfig, StuckMonitor
from anyimagenav.navigation.target import (
    GoalEstimate,
    PlacementStatus,
    TargetPlacement,
    TargetPlacementConfig,
    distance_from_explored_m,
    goal_estimate,
    heading_of,
    nearest_true,
    place_target,
)

__all__ = [
    "ActionConfig",
    "ActionMode",
    "ApproachConfig",
    "ApproachController",
    "ApproachOutcome",
    "ApproachPhase",
    "ApproachStatus",
    "ArrivalCheck",
    "ArrivalResult",
    "ArrivalVerdict",
    "BlockedCells",
    "CascadeConfig",
    "CascadeController",
    "CascadeOutcome",
    "CascadeStatus",
    "Costmap",
    "Event",
    "EventKind",
    "EvidenceConfig",
    "ExploreConfig",
    "FallbackOutcome",
    "FallbackStatus",
    "ForwardSample",
    "GeometryGuard",
    "GoalEstimate",
    "GoalEvidence",
    "GoalSighting",
    "HoldConfig",
    "HoldScheduler",
    "MapReset",
    "MapResetConfig",
    "MotionAdapter",
    "PlacementStatus",
    "ScanScheduler",
    "StuckConfig",
    "StuckMonitor",
    "TargetPlacement",
    "TargetPlacementConfig",
    "disk_mask",
    "distance_from_explored_m",
    "goal_estimate",
    "grey_grid",
    "heading_of",
    "nearest_true",
    "photometric_match",
    "place_target",
]
