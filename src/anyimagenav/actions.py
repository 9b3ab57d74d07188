"""Agent actions shared by simulators, planners and agents.

Discrete actions follow habitat-lab's names; :class:`MoveBy` is the continuous
action (velocity-controlled Instance ImageNav v3 style) used for the last meter.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass

from anyimagenav.errors import ConfigError

__all__ = ["Action", "AgentAction", "DiscreteAction", "MoveBy"]


class DiscreteAction(enum.Enum):
    """Habitat-style discrete actions."""

    STOP = 0
    MOVE_FORWARD = 1
    TURN_LEFT = 2
    TURN_RIGHT = 3
    LOOK_UP = 4
    LOOK_DOWN = 5


Action = DiscreteAction
"""Alias: ``Action.MOVE_FORWARD`` reads as habitat-lab does."""


@dataclass(frozen=True, slots=True)
class MoveBy:
    """Continuous action: turn by ``turn_rad`` (counter-clockwise, about +Z), then
    move ``forward_m`` along the new heading.

    Simulators clip both to their configured maxima.
    """

    forward_m: float = 0.0
    """Signed forward distance in metres (negative backs away)."""
    turn_rad: float = 0.0
    """Yaw change in radians, counter-clockwise positive (a left turn)."""

    def __post_init__(self) -> None:
        if not (math.isfinite(self.forward_m) and math.isfinite(self.turn_rad)):
            raise ConfigError(f"MoveBy needs finite values, got {self.forward_m}, {self.turn_rad}")


AgentAction = DiscreteAction | MoveBy
"""What an agent's ``act`` returns."""
