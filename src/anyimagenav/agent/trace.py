"""What the agent decided at each step, so an episode can be explained afterwards."""

from __future__ import annotations

import enum
from dataclasses import dataclass, field

from anyimagenav.actions import AgentAction, DiscreteAction, MoveBy

__all__ = ["NavState", "StepRecord", "action_to_str"]


class NavState(enum.Enum):
    """States of the reference agent's cascade (DESIGN.md section 1).

    ``LOOK_AROUND`` (the initial 360 degree turn) and ``RECOVER`` (stuck
    recovery) are sub-modes of exploration; ``VERIFY`` and ``LOCALIZE`` happen
    within a step (they cost backend calls, not actions) and show up in
    :attr:`StepRecord.states`.
    """

    LOOK_AROUND = "look_around"
    EXPLORE = "explore"
    VERIFY = "verify"
    LOCALIZE = "localize"
    APPROACH = "approach"
    ALIGN_HEADING = "align_heading"
    RECOVER = "recover"
    STOP = "stop"


def action_to_str(action: AgentAction) -> str:
    """``"MOVE_FORWARD"`` or ``"MoveBy(0.250 m, +12.0 deg)"``."""
    if isinstance(action, DiscreteAction):
        return action.name
    if isinstance(action, MoveBy):
        import math

        return f"MoveBy({action.forward_m:.3f} m, {math.degrees(action.turn_rad):+.1f} deg)"
    return repr(action)


@dataclass(slots=True)
class StepRecord:
    """One step of :attr:`AnyImageNavAgent.trace`."""

    step: int
    """Step index (0 = the first observation after ``reset``)."""
    state: NavState
    """The state that chose the action."""
    states: list[NavState] = field(default_factory=list)
    """Every state visited within the step, in order (e.g. EXPLORE, VERIFY, LOCALIZE, APPROACH)."""
    agent_xy: tuple[float, float] = (0.0, 0.0)
    """Agent (camera) position from the observation's pose."""
    agent_yaw_rad: float = 0.0
    """Agent (camera) yaw."""
    s_rel: float | None = None
    """Semantic proximity score S_rel(t) (None if the relevance step failed)."""
    gate_score: float | None = None
    """The view score the gate compared (the mutual-NN fraction by default)."""
    gate_open: bool = False
    """Whether S_rel passed the gate this step."""
    s_conf: float | None = None
    """Eq. 8 confidence when the verifier ran this step."""
    verified: bool | None = None
    """Verification decision this step (None: not run)."""
    localized: bool | None = None
    """Localization decision this step (None: not run)."""
    estimate_xy: tuple[float, float] | None = None
    """Current goal estimate's target position (after snapping), if any."""
    estimate_yaw_rad: float | None = None
    """Current goal estimate's yaw, if any."""
    frontier_xy: tuple[float, float] | None = None
    """Frontier pursued this step, if exploring."""
    plan_status: str | None = None
    """Planner status this step, if it ran."""
    action: str = ""
    """The action returned (see :func:`action_to_str`)."""
    geometry_calls: int = 0
    """Geometry-backend calls made during this step."""
    events: list[str] = field(default_factory=list)
    """Notes: faults, rejections with their reasons, recoveries, snapping, budget."""
