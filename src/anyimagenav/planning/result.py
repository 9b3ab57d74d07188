"""What a planner returns: a status (nav2 style) and a typed result, never ``None``."""

from __future__ import annotations

import enum
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from anyimagenav.actions import DiscreteAction
from anyimagenav.mapping.grid import GridSpec

__all__ = ["PlanResult", "PlanStatus"]


class PlanStatus(enum.Enum):
    """Outcome of one planning call."""

    OK = "ok"
    """A waypoint making progress toward the target was found (or it is reached)."""
    START_OCCUPIED = "start_occupied"
    """The start cell is an obstacle, or lies in the exclusion zone with no way out."""
    GOAL_OCCUPIED = "goal_occupied"
    """No traversable cell lies within the goal region around the target."""
    NO_VALID_PATH = "no_valid_path"
    """The target region is not connected to any candidate waypoint."""
    TIMEOUT = "timeout"
    """Planning took longer than the configured time budget (the result is still filled in)."""


@dataclass(frozen=True, slots=True, eq=False)
class PlanResult:
    """A planner's answer for one step.

    On failure statuses ``waypoint_xy`` is the start, ``path_xy`` holds only the
    start, ``cost_m`` is ``inf`` and ``action`` is a turn (so an agent that
    blindly executes it looks around instead of walking into a wall).
    """

    status: PlanStatus
    """Outcome; see :class:`PlanStatus`."""
    waypoint_xy: NDArray[np.float64]
    """(2,) world (x, y) of the short-term waypoint (cell centre)."""
    path_xy: NDArray[np.float64]
    """(N, 2) world (x, y) of the rolled-out path from the start, N >= 1."""
    cost_m: float
    """Geodesic distance from the start to the goal region in metres (inf when none)."""
    action: DiscreteAction
    """Discrete action toward the waypoint (STOP when ``reached``)."""
    reached: bool
    """Whether the start is within the stop distance of the goal region."""
    distance_field: NDArray[np.float64] | None = None
    """(rows, cols) geodesic metres to the goal region on ``spec`` (inf = unreachable);
    None when planning stopped before computing it."""
    spec: GridSpec | None = None
    """Grid of ``distance_field``."""
    message: str = ""
    """Human-readable detail on the status."""
    diagnostics: dict[str, float] = field(default_factory=dict)
    """Timings and counts (e.g. ``fmm_ms``, ``candidates``)."""

    @property
    def ok(self) -> bool:
        """Whether the status is OK (a usable waypoint)."""
        return self.status is PlanStatus.OK
