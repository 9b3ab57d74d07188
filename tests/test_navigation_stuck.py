"""StuckMonitor: stuck detection on plain positions, bounded and alternating recoveries."""

from __future__ import annotations

import math

import numpy as np
import pytest

from anyimagenav.actions import DiscreteAction, MoveBy
from anyimagenav.errors import ConfigError
from anyimagenav.navigation import ActionConfig, EventKind, MotionAdapter, StuckConfig, StuckMonitor

CONT = MotionAdapter(ActionConfig(mode="continuous"))


def drive(mon: StuckMonitor, steps: list[float], *, collided: bool = False) -> None:
    """Forward commands of 0.25 m that moved the agent by ``steps`` metres each."""
    x = 0.0
    mon.observe(np.array([x, 0.0]), None, collided=False)
    for d in steps:
        x += d
        mon.observe(np.array([x, 0.0]), 0.25, collided=collided)


def test_collisions_in_a_row() -> None:
    mon = StuckMonitor(StuckConfig(collisions_in_row=3), CONT)
    drive(mon, [0.0, 0.0], collided=True)
    assert not mon.is_stuck()  # two collisions
    mon.observe(np.array([0.0, 0.0]), 0.25, collided=False)
    mon.observe(np.array([0.0, 0.0]), 0.25, collided=True)
    mon.observe(np.array([0.0, 0.0]), 0.25, collided=True)
    assert not mon.is_stuck()  # the run was broken
    mon.observe(np.array([0.0, 0.0]), 0.25, collided=True)
    assert mon.is_stuck()


def test_displacement_window() -> None:
    mon = StuckMonitor(StuckConfig(window_steps=6, min_displacement_m=0.15), CONT)
    drive(mon, [0.02] * 6)  # 0.12 m in 6 forward commands
    assert mon.is_stuck()
    mon = StuckMonitor(StuckConfig(window_steps=6, min_displacement_m=0.15), CONT)
    drive(mon, [0.03] * 6)  # 0.18 m
    assert not mon.is_stuck()
    # Turns are not forward commands: they do not count.
    mon = StuckMonitor(StuckConfig(window_steps=6), CONT)
    for _ in range(10):
        assert mon.observe(np.zeros(2), None, collided=False) is None
    assert not mon.is_stuck()


def test_forward_sample() -> None:
    mon = StuckMonitor()
    assert mon.observe(np.array([0.0, 0.0]), 0.25, collided=False) is None  # no previous pose
    s = mon.observe(np.array([0.3, 0.4]), -0.25, collided=True)
    assert s is not None and s.displacement_m == pytest.approx(0.5)
    assert s.commanded_m == -0.25 and s.collided


def test_recoveries_alternate_and_are_bounded() -> None:
    mon = StuckMonitor(StuckConfig(collisions_in_row=1, max_recoveries=2), CONT)
    notes: list = []
    assert mon.step(notes).action is None and not notes  # not stuck yet
    mon.observe(np.zeros(2), None, collided=False)
    mon.observe(np.zeros(2), 0.25, collided=True)
    first = mon.step(notes, may_start=False)
    assert first.action is None and not first.started  # not while turning on purpose
    first = mon.step(notes)
    assert first.started and first.action == MoveBy(-0.25, 0.0)
    assert [mon.step(notes).action for _ in range(2)] == [
        MoveBy(0.0, math.pi / 2),
        MoveBy(0.25, 0.0),
    ]
    assert mon.was_stuck and mon.recoveries == 1
    mon.observe(np.zeros(2), 0.25, collided=True)
    second = mon.step(notes)
    assert second.started and mon.step(notes).action == MoveBy(0.0, -math.pi / 2)  # other side
    mon.cancel()
    assert mon.next_action() is None
    mon.observe(np.zeros(2), 0.25, collided=True)
    assert mon.step(notes).give_up and mon.exhausted
    assert [e.kind for e in notes] == [
        EventKind.RECOVERY,
        EventKind.RECOVERY,
        EventKind.RECOVERIES_EXHAUSTED,
    ]
    mon.reset()
    assert not mon.was_stuck and mon.recoveries == 0


def test_discrete_recovery_rounds_the_turn() -> None:
    mon = StuckMonitor(StuckConfig(collisions_in_row=1, turn_deg=60.0), MotionAdapter())
    mon.observe(np.zeros(2), None, collided=False)
    mon.observe(np.zeros(2), 0.25, collided=True)
    got = [mon.step([]).action for _ in range(3)]
    assert got == [DiscreteAction.TURN_LEFT, DiscreteAction.TURN_LEFT, DiscreteAction.MOVE_FORWARD]


def test_config_validation() -> None:
    with pytest.raises(ConfigError):
        StuckConfig(window_steps=1)
    with pytest.raises(ConfigError, match="blocked_radius_m"):
        StuckConfig(blocked_radius_m=0.0)
