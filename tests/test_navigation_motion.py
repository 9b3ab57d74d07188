"""MotionAdapter: the one place that knows discrete from continuous actions."""

from __future__ import annotations

import math

import numpy as np
import pytest

from anyimagenav.actions import DiscreteAction, MoveBy
from anyimagenav.errors import ConfigError
from anyimagenav.navigation import ActionConfig, MotionAdapter
from anyimagenav.planning.result import PlanResult, PlanStatus

DISC = MotionAdapter(ActionConfig(mode="discrete"))
CONT = MotionAdapter(ActionConfig(mode="continuous"))


def plan(waypoint: tuple[float, float], action: DiscreteAction) -> PlanResult:
    wp = np.array(waypoint, dtype=np.float64)
    return PlanResult(PlanStatus.OK, wp, wp[None], 1.0, action, reached=False)


def test_turns() -> None:
    assert DISC.turn(0.1) is DiscreteAction.TURN_LEFT
    assert DISC.turn(0.0) is DiscreteAction.TURN_LEFT
    assert DISC.turn(-0.1) is DiscreteAction.TURN_RIGHT
    assert CONT.turn(4.0) == MoveBy(0.0, math.pi)  # clipped at max_turn_deg = 180
    assert CONT.turn(-0.3) == MoveBy(0.0, -0.3)
    assert CONT.turn_step() == MoveBy(0.0, math.radians(30.0))
    assert DISC.turn_step() is DiscreteAction.TURN_LEFT
    assert CONT.continuous and not DISC.continuous


def test_heading_alignment_tolerances() -> None:
    # Discrete: within half a 30 deg turn; continuous: within the given tolerance.
    assert DISC.heading_aligned(math.radians(15.0), 0.5)
    assert not DISC.heading_aligned(math.radians(15.1), 0.5)
    assert CONT.heading_aligned(math.radians(0.5), 0.5)
    assert not CONT.heading_aligned(math.radians(0.6), 0.5)
    assert DISC.turn_toward(0.2) is DiscreteAction.TURN_LEFT
    assert DISC.turn_toward(-0.2) is DiscreteAction.TURN_RIGHT
    assert CONT.turn_toward(-0.2) == MoveBy(0.0, -0.2)  # the exact turn, not clipped to a step


def test_drive_direct() -> None:
    assert DISC.drive_direct(2.0, 0.26) is DiscreteAction.MOVE_FORWARD  # < 15 deg = 0.2618 rad
    assert DISC.drive_direct(2.0, 0.27) is DiscreteAction.TURN_LEFT
    assert DISC.drive_direct(2.0, -0.27) is DiscreteAction.TURN_RIGHT
    assert CONT.drive_direct(2.0, 0.1) == MoveBy(0.5, 0.1)  # max_forward_m
    assert CONT.drive_direct(0.3, -0.1) == MoveBy(0.3, -0.1)


def test_follow_a_plan() -> None:
    xy = np.zeros(2)
    assert DISC.follow(plan((1.0, 0.0), DiscreteAction.MOVE_FORWARD), xy, 0.0) is (
        DiscreteAction.MOVE_FORWARD
    )
    assert DISC.follow(plan((1.0, 0.0), DiscreteAction.STOP), xy, 0.0) is DiscreteAction.TURN_LEFT
    assert CONT.follow(plan((1.0, 0.0), DiscreteAction.STOP), xy, 0.0) == MoveBy(0.25, 0.0)
    assert CONT.follow(plan((0.1, 0.0), DiscreteAction.STOP), xy, 0.0) == MoveBy(0.1, 0.0)
    # More than 45 deg off: turn in place first.
    assert CONT.follow(plan((0.0, 1.0), DiscreteAction.STOP), xy, 0.0) == MoveBy(0.0, math.pi / 2)
    out = CONT.follow(plan((1.0, 1.0), DiscreteAction.STOP), xy, 0.0)
    assert isinstance(out, MoveBy) and out.forward_m == 0.25
    assert out.turn_rad == pytest.approx(math.pi / 4)
    assert CONT.follow(plan((0.0, 0.0), DiscreteAction.STOP), xy, 0.0) == MoveBy(
        0.0, math.radians(30.0)
    )


def test_reached() -> None:
    xy, tol = np.zeros(2), {"tolerance_m": 0.02, "discrete_stop_m": 0.2}
    assert CONT.reached(0.02, xy, 0.0, np.array([0.02, 0.0]), **tol)
    assert not CONT.reached(0.03, xy, 0.0, np.array([0.03, 0.0]), **tol)
    assert DISC.reached(0.12, xy, 0.0, np.array([0.12, 0.0]), **tol)  # within half a step
    # 0.18 m ahead: a forward step gets to 0.07 m, so keep driving.
    assert not DISC.reached(0.18, xy, 0.0, np.array([0.18, 0.0]), **tol)
    # 0.18 m behind: nothing discrete gets closer.
    assert DISC.reached(0.18, xy, 0.0, np.array([-0.18, 0.0]), **tol)
    assert not DISC.reached(0.3, xy, 0.0, np.array([-0.3, 0.0]), **tol)


def test_forward_command() -> None:
    assert DISC.forward_command(DiscreteAction.MOVE_FORWARD) == 0.25
    assert DISC.forward_command(DiscreteAction.TURN_LEFT) is None
    assert DISC.forward_command(None) is None
    assert CONT.forward_command(MoveBy(-0.25, 0.0)) == -0.25
    assert CONT.forward_command(MoveBy(0.0005, 1.0)) is None


def test_recovery_manoeuvres() -> None:
    left = DiscreteAction.TURN_LEFT
    assert DISC.recovery(90.0, left=True, back_away_m=0.25) == [
        left,
        left,
        left,
        DiscreteAction.MOVE_FORWARD,
    ]
    assert DISC.recovery(10.0, left=False, back_away_m=0.25) == [
        DiscreteAction.TURN_RIGHT,
        DiscreteAction.MOVE_FORWARD,
    ]
    assert CONT.recovery(90.0, left=False, back_away_m=0.25) == [
        MoveBy(-0.25, 0.0),
        MoveBy(0.0, -math.pi / 2),
        MoveBy(0.25, 0.0),
    ]
    assert CONT.recovery(90.0, left=True, back_away_m=0.0) == [
        MoveBy(0.0, math.pi / 2),
        MoveBy(0.25, 0.0),
    ]


def test_config_validation() -> None:
    with pytest.raises(ConfigError, match="mode"):
        ActionConfig(mode="teleport")  # type: ignore[arg-type]
    with pytest.raises(ConfigError, match="cruise_forward_m"):
        ActionConfig(cruise_forward_m=1.0, max_forward_m=0.5)
    with pytest.raises(ConfigError, match="turn_deg"):
        ActionConfig(turn_deg=180.0)
    with pytest.raises(ConfigError):
        MotionAdapter("discrete")  # type: ignore[arg-type]
