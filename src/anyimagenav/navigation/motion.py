"""The motion adapter: the one place that knows discrete from continuous actions.

Every navigation component asks for motion in geometric terms (turn by an
angle, drive at a bearing, follow a plan, back away); :class:`MotionAdapter`
turns that into habitat-lab's :class:`~anyimagenav.actions.DiscreteAction` or
a :class:`~anyimagenav.actions.MoveBy`, per :class:`ActionConfig`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import NDArray

from anyimagenav.actions import AgentAction, DiscreteAction, MoveBy
from anyimagenav.errors import ConfigError
from anyimagenav.geometry.transforms import wrap_angle
from anyimagenav.navigation._checks import check_positive
from anyimagenav.planning.result import PlanResult

__all__ = ["ActionConfig", "ActionMode", "MotionAdapter"]

ActionMode = Literal["discrete", "continuous"]

# A MoveBy asking for less than this is a turn in place, not a forward move.
_FORWARD_EPS_M = 1e-3
# While following a plan continuously, turn in place first when the waypoint is this far off.
_TURN_FIRST_RAD = math.radians(45.0)


@dataclass(frozen=True, slots=True)
class ActionConfig:
    """The action space the agent emits."""

    mode: ActionMode = "discrete"
    """"discrete" (habitat-lab's actions, the paper's setting) or "continuous"
    (:class:`~anyimagenav.actions.MoveBy` everywhere; the last meter drives onto the
    estimated pose and turns to its yaw)."""
    forward_step_m: float = 0.25
    """MOVE_FORWARD distance of the simulator or robot (discrete mode)."""
    turn_deg: float = 30.0
    """TURN_LEFT / TURN_RIGHT angle (discrete mode). The final heading error is up to half
    of it. The planners' turn thresholds are taken from it."""
    max_forward_m: float = 0.5
    """Largest forward distance one MoveBy may ask for (continuous mode; the simulator clips to its own)."""
    max_turn_deg: float = 180.0
    """Largest turn one MoveBy may ask for (continuous mode)."""
    cruise_forward_m: float = 0.25
    """Forward distance per MoveBy while following the planner (continuous mode)."""

    def __post_init__(self) -> None:
        if self.mode not in ("discrete", "continuous"):
            raise ConfigError(
                f"ActionConfig.mode must be 'discrete' or 'continuous', got {self.mode!r}"
            )
        for name in (
            "forward_step_m",
            "turn_deg",
            "max_forward_m",
            "max_turn_deg",
            "cruise_forward_m",
        ):
            check_positive("ActionConfig", name, getattr(self, name))
        if self.turn_deg >= 180 or self.max_turn_deg > 180:
            raise ConfigError("ActionConfig: turn_deg must be < 180 and max_turn_deg <= 180")
        if self.cruise_forward_m > self.max_forward_m:
            raise ConfigError("ActionConfig: cruise_forward_m must not exceed max_forward_m")


class MotionAdapter:
    """Geometric motion requests -> actions of the configured space.

    Args:
        config: The action space.

    Example:
        >>> MotionAdapter(ActionConfig()).turn(0.3)
        <DiscreteAction.TURN_LEFT: 2>
    """

    def __init__(self, config: ActionConfig | None = None) -> None:
        self.config = config if config is not None else ActionConfig()
        if not isinstance(self.config, ActionConfig):
            raise ConfigError(f"config must be an ActionConfig, got {type(self.config).__name__}")

    @property
    def continuous(self) -> bool:
        """Whether actions are :class:`~anyimagenav.actions.MoveBy` (the agent can then
        stand within centimetres of a pose)."""
        return self.config.mode == "continuous"

    @property
    def turn_step_rad(self) -> float:
        """One discrete turn (also the continuous scan increment), radians."""
        return math.radians(self.config.turn_deg)

    # ------------------------------------------------------------------ turning
    def turn(self, angle_rad: float) -> AgentAction:
        """Turn in place by ``angle_rad`` (counter-clockwise positive); discrete: one step its way."""
        if self.continuous:
            lim = math.radians(self.config.max_turn_deg)
            return MoveBy(0.0, float(np.clip(angle_rad, -lim, lim)))
        return DiscreteAction.TURN_LEFT if angle_rad >= 0 else DiscreteAction.TURN_RIGHT

    def hold_still(self) -> AgentAction:
        """Stay where the robot is for one frame (continuous only: ``MoveBy(0, 0)``).

        Raises:
            ConfigError: Discrete actions have no such action.
        """
        if not self.continuous:
            raise ConfigError("MotionAdapter.hold_still: discrete actions cannot hold still")
        return MoveBy(0.0, 0.0)

    def turn_step(self) -> AgentAction:
        """One scan increment to the left (a look-around turn)."""
        return self.turn(self.turn_step_rad)

    def heading_aligned(self, error_rad: float, tolerance_deg: float) -> bool:
        """Whether a heading error is as small as this action space can make it.

        Continuous: within ``tolerance_deg``; discrete: within half a turn step.
        """
        if self.continuous:
            return abs(error_rad) <= math.radians(tolerance_deg)
        return abs(error_rad) <= self.turn_step_rad / 2.0 + 1e-9

    def turn_toward(self, error_rad: float) -> AgentAction:
        """Reduce a heading error: the exact turn (continuous) or one step its way (discrete)."""
        if self.continuous:
            return MoveBy(0.0, error_rad)
        return DiscreteAction.TURN_LEFT if error_rad > 0 else DiscreteAction.TURN_RIGHT

    # ------------------------------------------------------------------ driving
    def drive_direct(self, distance_m: float, bearing_error_rad: float) -> AgentAction:
        """Drive straight at a point ``distance_m`` away at ``bearing_error_rad`` off the heading."""
        if self.continuous:
            return MoveBy(min(distance_m, self.config.max_forward_m), bearing_error_rad)
        if abs(bearing_error_rad) <= self.turn_step_rad / 2.0:
            return DiscreteAction.MOVE_FORWARD
        return DiscreteAction.TURN_LEFT if bearing_error_rad > 0 else DiscreteAction.TURN_RIGHT

    def follow(self, plan: PlanResult, xy: NDArray[np.float64], yaw_rad: float) -> AgentAction:
        """The action that follows ``plan`` from pose ``(xy, yaw_rad)``.

        Discrete: the planner's own action (a turn instead of its STOP);
        continuous: turn toward the waypoint, and drive ``cruise_forward_m`` when it
        is within 45 degrees of the heading.
        """
        if not self.continuous:
            return (
                plan.action if plan.action is not DiscreteAction.STOP else DiscreteAction.TURN_LEFT
            )
        delta = plan.waypoint_xy - xy
        dist = float(np.hypot(*delta))
        if dist < 1e-6:
            return MoveBy(0.0, self.turn_step_rad)
        err = float(wrap_angle(math.atan2(float(delta[1]), float(delta[0])) - yaw_rad))
        if abs(err) > _TURN_FIRST_RAD:
            return MoveBy(0.0, err)
        return MoveBy(min(dist, self.config.cruise_forward_m), err)

    def reached(
        self,
        distance_m: float,
        xy: NDArray[np.float64],
        yaw_rad: float,
        target_xy: NDArray[np.float64],
        *,
        tolerance_m: float,
        discrete_stop_m: float,
    ) -> bool:
        """Whether the agent is as close to ``target_xy`` as this action space gets it.

        Continuous: within ``tolerance_m``. Discrete: within half a forward step,
        or within ``discrete_stop_m`` when a forward step along the heading would
        not get closer.
        """
        if self.continuous:
            return distance_m <= tolerance_m
        step = self.config.forward_step_m
        ahead = xy + step * np.array([math.cos(yaw_rad), math.sin(yaw_rad)])
        forward_helps = float(np.hypot(*(target_xy - ahead))) < distance_m - 1e-6
        if distance_m <= step / 2.0:
            return True
        return distance_m <= discrete_stop_m and not forward_helps

    # ------------------------------------------------------------------ odometry
    def forward_command(self, action: AgentAction | None) -> float | None:
        """Signed forward distance ``action`` asked for, or None when it did not drive."""
        if action is DiscreteAction.MOVE_FORWARD:
            return self.config.forward_step_m
        if isinstance(action, MoveBy) and abs(action.forward_m) > _FORWARD_EPS_M:
            return float(action.forward_m)
        return None

    def recovery(self, turn_deg: float, *, left: bool, back_away_m: float) -> list[AgentAction]:
        """A recovery manoeuvre: back away (continuous only), turn ``turn_deg`` to one side, step forward.

        Discrete mode rounds the turn to whole turn steps (at least one).
        """
        if self.continuous:
            seq: list[AgentAction] = []
            if back_away_m > 0:
                seq.append(MoveBy(-back_away_m, 0.0))
            seq.append(MoveBy(0.0, math.radians(turn_deg) * (1.0 if left else -1.0)))
            seq.append(MoveBy(self.config.cruise_forward_m, 0.0))
            return seq
        n = max(1, round(turn_deg / self.config.turn_deg))
        turn = DiscreteAction.TURN_LEFT if left else DiscreteAction.TURN_RIGHT
        return [*([turn] * n), DiscreteAction.MOVE_FORWARD]
