"""Local planning on BEV grids: geodesic fields (FMM), the paper's clearance-aware
SafeFMMPlanner (Eq. 6) and SemExp's plain FMMPlanner as the ablation baseline.

scikit-fmm and scipy are imported only when a plan is computed.
"""

from anyimagenav.planning.fmm import (
    FMMPlanner,
    FMMPlannerConfig,
    GridKind,
    action_toward,
    geodesic_distance_field,
    ring_offsets,
)
from anyimagenav.planning.result import PlanResult, PlanStatus
from anyimagenav.planning.safe_fmm import (
    SafeFMMPlanner,
    SafeFMMPlannerConfig,
    clearance_adjusted_cost,
    clearance_m,
)

__all__ = [
    "FMMPlanner",
    "FMMPlannerConfig",
    "GridKind",
    "PlanResult",
    "PlanStatus",
    "SafeFMMPlanner",
    "SafeFMMPlannerConfig",
    "action_toward",
    "clearance_adjusted_cost",
    "clearance_m",
    "geodesic_distance_field",
    "ring_offsets",
]
