"""What the agent decided at each step, so an episode can be explained afterwards."""

from __future__ import annotations

import enum
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

from anyimagenav.actions import AgentAction, DiscreteAction, MoveBy
from anyimagenav.mapping.scan_match import ScanMatchStatus
from anyimagenav.navigation.events import Event

if TYPE_CHECKING:
    from anyimagenav.localization.localizer import LocalizationResult
    from anyimagenav.localization.verifier import VerificationResult
    from anyimagenav.navigation.target import GoalEstimate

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
    """Agent (camera) position from the observation's pose (after the odometry correction)."""
    agent_yaw_rad: float = 0.0
    """Agent (camera) yaw (after the odometry correction)."""
    scan_match: ScanMatchStatus | None = None
    """What matching this frame to the map did to the odometry correction (None: not run)."""
    denoise_frames: int = 0
    """Previous frames averaged into this step's keyframe (0: the raw frame was kept)."""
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
    events: list[Event] = field(default_factory=list)
    """Diagnostic notes (faults, rejections with their reasons, recoveries, snapping,
    budget), each with an :class:`~anyimagenav.navigation.EventKind`. Diagnostics
    only: the agent never decides from them."""

    def note_verification(self, called: bool, result: VerificationResult | None) -> None:
        """Record a verifier call (VERIFY visited) and its decision, if it did not fault."""
        if called:
            self.states.append(NavState.VERIFY)
        if result is not None:
            self.s_conf, self.verified = result.s_conf, result.accepted

    def note_localization(self, called: bool, result: LocalizationResult | None) -> None:
        """Record a localizer call (LOCALIZE visited) and its decision, if it did not fault."""
        if called:
            self.states.append(NavState.LOCALIZE)
        if result is not None:
            self.localized = result.accepted

    def close(
        self,
        action: AgentAction,
        estimate: GoalEstimate | None,
        geometry_calls: int,
        plan_status: str | None,
        state: NavState,
    ) -> None:
        """Fill in the step's outcome: the action, the estimate, the calls, the final state."""
        if estimate is not None:
            self.estimate_xy = (float(estimate.target_xy[0]), float(estimate.target_xy[1]))
            self.estimate_yaw_rad = estimate.yaw_rad
        self.action = action_to_str(action)
        self.geometry_calls = geometry_calls
        self.plan_status = plan_status
        if action is DiscreteAction.STOP and self.states[-1:] != [NavState.STOP]:
            self.states.append(NavState.STOP)
        self.state = self.states[-1] if self.states else state
