"""ApproachController on a free grid: direct drive, planning failures, alignment."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest

from anyimagenav.actions import DiscreteAction, MoveBy
from anyimagenav.errors import ConfigError
from anyimagenav.mapping import GridSpec, OccupancyMap, OccupancyMapConfig
from anyimagenav.navigation import (
    ActionConfig,
    ApproachConfig,
    ApproachController,
    ApproachPhase,
    ApproachStatus,
    BlockedCells,
    Costmap,
    MotionAdapter,
)
from anyimagenav.planning import SafeFMMPlanner
from anyimagenav.planning.result import PlanResult, PlanStatus

SPEC = GridSpec(origin_xy_m=(0.0, 0.0), cell_m=0.1, shape=(40, 40))
CONT = MotionAdapter(ActionConfig(mode="continuous"))


def costmap(local: Any = None) -> Costmap:
    occ = OccupancyMap(OccupancyMapConfig(cell_m=0.1), spec=SPEC)
    cm = Costmap(occ, BlockedCells(0.1, body_radius_m=0.18, cell_m=0.1), SafeFMMPlanner(), local)
    cm.begin_step(np.array([1.0, 1.0]))
    return cm


class NoPath:
    def plan(self, *args: object) -> PlanResult:
        z = np.zeros(2)
        return PlanResult(
            PlanStatus.NO_VALID_PATH, z, z[None], math.inf, DiscreteAction.STOP, False
        )


def test_direct_drive_then_align_then_arrive() -> None:
    ctl = ApproachController(ApproachConfig(), CONT)
    xy, cm = np.array([1.0, 1.0]), costmap()
    out = ctl.step(xy, 0.0, np.array([1.4, 1.0]), 0.2, cm, [], aligning=False)
    assert (out.status, out.phase) == (ApproachStatus.MOVING, ApproachPhase.DRIVE)
    assert isinstance(out.action, MoveBy) and out.action.turn_rad == 0.0
    assert out.action.forward_m == pytest.approx(0.4)  # straight at it, line free
    # At the target (within 2 cm): the drive phase ends and the heading is aligned.
    out = ctl.step(np.array([1.39, 1.0]), 0.0, np.array([1.4, 1.0]), 0.2, cm, [], aligning=False)
    assert out.phase is ApproachPhase.ALIGN and isinstance(out.action, MoveBy)
    assert (out.action.forward_m, out.action.turn_rad) == (0.0, pytest.approx(0.2))
    out = ctl.step(np.array([1.39, 1.0]), 0.199, np.array([1.4, 1.0]), 0.2, cm, [], aligning=True)
    assert out.status is ApproachStatus.ARRIVED  # 0.06 deg < 0.5 deg
    assert ctl.approach_steps == 2 and ctl.align_steps == 2


def test_far_target_follows_the_planner() -> None:
    ctl = ApproachController(ApproachConfig(), CONT)
    cm = costmap()
    out = ctl.step(np.array([1.0, 1.0]), 0.0, np.array([3.0, 1.0]), 0.0, cm, [], aligning=False)
    # Beyond direct_drive_m: the planner's waypoint, at the cruise distance.
    assert out.status is ApproachStatus.MOVING and isinstance(out.action, MoveBy)
    assert out.action.forward_m == 0.25 and abs(out.action.turn_rad) < math.pi / 4
    assert cm.last_plan_status == "ok"


def test_gives_up_after_planning_failures_or_too_many_steps() -> None:
    ctl = ApproachController(ApproachConfig(max_plan_failures=3), MotionAdapter())
    cm, far = costmap(NoPath()), np.array([3.0, 1.0])
    got = [ctl.step(np.array([1.0, 1.0]), 0.0, far, 0.0, cm, [], aligning=False) for _ in range(3)]
    assert [o.action for o in got[:2]] == [DiscreteAction.TURN_LEFT] * 2
    assert got[2].status is ApproachStatus.GIVE_UP and "unreachable" in got[2].reason
    ctl = ApproachController(ApproachConfig(max_approach_steps=2), CONT)
    statuses = [
        ctl.step(np.array([1.0, 1.0]), 0.0, far, 0.0, costmap(), [], aligning=False).status
        for _ in range(3)
    ]
    assert statuses == [ApproachStatus.MOVING, ApproachStatus.MOVING, ApproachStatus.GIVE_UP]
    ctl.new_estimate(replaced=False, restart_alignment=True)
    assert (ctl.approach_steps, ctl.align_steps, ctl.plan_failures) == (0, 0, 0)


def test_gives_up_after_recoveries_on_the_way_to_one_estimate() -> None:
    ctl = ApproachController(ApproachConfig(max_recoveries=2), CONT)
    xy, target = np.array([1.0, 1.0]), np.array([1.4, 1.0])

    def status() -> ApproachStatus:
        return ctl.step(xy, 0.0, target, 0.0, costmap(), [], aligning=False).status

    ctl.note_recovery()
    assert status() is ApproachStatus.MOVING  # one recovery: still pursued
    ctl.new_estimate(replaced=True, restart_alignment=False)  # refined: the count stays
    ctl.note_recovery()
    out = ctl.step(xy, 0.0, target, 0.0, costmap(), [], aligning=False)
    assert out.status is ApproachStatus.GIVE_UP and "stuck 2 times" in out.reason
    ctl.new_estimate(replaced=False, restart_alignment=True)  # a new estimate: counted anew
    assert ctl.recoveries == 0 and status() is ApproachStatus.MOVING
    never = ApproachController(ApproachConfig(max_recoveries=None), CONT)
    for _ in range(20):
        never.note_recovery()
    assert never.step(xy, 0.0, target, 0.0, costmap(), [], aligning=False).status is (
        ApproachStatus.MOVING
    )


def test_alignment_is_bounded() -> None:
    ctl = ApproachController(ApproachConfig(max_align_steps=2), MotionAdapter())
    got = [ctl.align(0.0, math.pi / 2).status for _ in range(3)]
    assert got == [ApproachStatus.MOVING, ApproachStatus.MOVING, ApproachStatus.ARRIVED]


def test_config_validation() -> None:
    with pytest.raises(ConfigError, match="max_plan_failures"):
        ApproachConfig(max_plan_failures=0)
    with pytest.raises(ConfigError, match="photometric_min_ncc"):
        ApproachConfig(photometric_min_ncc=2.0)
    for bad in (0, 1.5, True):
        with pytest.raises(ConfigError, match="max_recoveries"):
            ApproachConfig(max_recoveries=bad)  # type: ignore[arg-type]


def test_heading_correction_after_a_confirmed_arrival() -> None:
    ctl = ApproachController(ApproachConfig(), CONT)
    # Within the 0.5 deg tolerance, or beyond the 10 deg of drift: no correction.
    assert not ctl.heading_correction(0.0, math.radians(0.4))
    assert not ctl.heading_correction(0.0, math.radians(10.5))
    assert not ctl.heading_corrected
    ctl.align_steps = 5
    assert ctl.heading_correction(0.0, math.radians(2.0))
    assert ctl.heading_corrected and ctl.align_steps == 0
    # Once per estimate; a new or refined estimate gives it back.
    assert not ctl.heading_correction(0.0, math.radians(2.0))
    ctl.new_estimate(replaced=True, restart_alignment=False)
    assert not ctl.heading_corrected
    assert ctl.heading_correction(0.0, math.radians(-9.5))
    # Wrapped: 359 deg away is 1 deg away.
    ctl.reset()
    assert ctl.heading_correction(math.radians(179.5), math.radians(-179.5))


def test_heading_correction_respects_the_mode_and_the_setting() -> None:
    # Discrete turns are 30 deg: a residual within half a turn cannot be turned away.
    disc = ApproachController(ApproachConfig(heading_correction_max_deg=30.0), MotionAdapter())
    assert not disc.heading_correction(0.0, math.radians(10.0))
    assert disc.heading_correction(0.0, math.radians(20.0))
    off = ApproachController(ApproachConfig(heading_correction_max_deg=0.0), CONT)
    assert not off.heading_correction(0.0, math.radians(5.0))
    with pytest.raises(ConfigError, match="heading_correction_max_deg"):
        ApproachConfig(heading_correction_max_deg=-1.0)
