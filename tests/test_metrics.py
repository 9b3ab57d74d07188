"""Hand-worked tests for anyimagenav.eval.metrics."""

from __future__ import annotations

import math

import numpy as np
import pytest

from anyimagenav.errors import ConfigError, DegenerateInputError, ShapeError
from anyimagenav.eval.metrics import heading_error_deg, position_error_m, spl, success


def test_position_error_hand_worked() -> None:
    assert position_error_m([0.0, 0.0], [3.0, 4.0]) == 5.0
    assert position_error_m(np.array([1.0, 1.0]), (1.0, 1.0)) == 0.0
    # (3,) positions are projected on the ground plane: z is ignored.
    assert position_error_m([1.0, 2.0, 0.88], [4.0, 6.0, 5.0]) == 5.0
    assert position_error_m([1.0, 2.0, 0.0], [1.0, 2.0]) == 0.0


def test_position_error_bad_input() -> None:
    with pytest.raises(ShapeError, match="agent_xy"):
        position_error_m([1.0], [0.0, 0.0])
    with pytest.raises(ShapeError, match="goal_xy"):
        position_error_m([0.0, 0.0], np.zeros((2, 2)))
    with pytest.raises(DegenerateInputError, match="goal_xy"):
        position_error_m([0.0, 0.0], [np.nan, 0.0])
    with pytest.raises(ShapeError, match="agent_xy"):
        position_error_m("here", [0.0, 0.0])


@pytest.mark.parametrize(
    ("agent_deg", "goal_deg", "expected"),
    [
        (0.0, 0.0, 0.0),
        (10.0, 350.0, 20.0),
        (350.0, 10.0, 20.0),
        (0.0, 180.0, 180.0),
        (-90.0, 90.0, 180.0),
        (45.0, -45.0, 90.0),
        (720.0 + 30.0, 0.0, 30.0),
        (0.0, 190.0, 170.0),
        (-170.0, 170.0, 20.0),
    ],
)
def test_heading_error_hand_worked(agent_deg: float, goal_deg: float, expected: float) -> None:
    got = heading_error_deg(math.radians(agent_deg), math.radians(goal_deg))
    assert got == pytest.approx(expected, abs=1e-9)
    assert 0.0 <= got <= 180.0


def test_heading_error_bad_input() -> None:
    with pytest.raises(DegenerateInputError, match="agent_yaw_rad"):
        heading_error_deg(float("nan"), 0.0)
    with pytest.raises(DegenerateInputError, match="goal_yaw_rad"):
        heading_error_deg(0.0, float("inf"))
    with pytest.raises(ShapeError, match="agent_yaw_rad"):
        heading_error_deg([0.0, 1.0], 0.0)  # type: ignore[arg-type]


def test_success_hand_worked() -> None:
    assert success(True, 0.5, success_distance_m=1.0)
    assert not success(True, 1.0, success_distance_m=1.0)  # strictly within
    assert not success(True, 1.2, success_distance_m=1.0)
    assert not success(False, 0.1, success_distance_m=1.0)  # no STOP, no success
    assert success(True, 0.15, success_distance_m=0.2)
    assert success(np.bool_(True), 0.0, success_distance_m=1.0)


def test_success_bad_input() -> None:
    with pytest.raises(TypeError):
        success(True, 0.5)  # type: ignore[call-arg]  # no default threshold
    with pytest.raises(TypeError):
        success(True, 0.5, 1.0)  # type: ignore[misc]  # keyword-only
    for bad in (0.0, -1.0, float("nan"), float("inf")):
        with pytest.raises(ConfigError, match="success_distance_m"):
            success(True, 0.5, success_distance_m=bad)
    with pytest.raises(DegenerateInputError, match="position_error_m"):
        success(True, -0.1, success_distance_m=1.0)
    with pytest.raises(DegenerateInputError, match="position_error_m"):
        success(True, float("nan"), success_distance_m=1.0)
    with pytest.raises(ShapeError, match="stopped"):
        success(1, 0.5, success_distance_m=1.0)  # type: ignore[arg-type]


def test_spl_hand_worked() -> None:
    assert spl(True, 5.0, 10.0) == 0.5
    assert spl(True, 5.0, 5.0) == 1.0
    assert spl(True, 5.0, 4.0) == 1.0  # p < l (straight-line shortcut): capped at 1
    assert spl(False, 5.0, 5.0) == 0.0
    assert spl(True, 3.0, 4.0) == 0.75


def test_spl_zero_shortest_path() -> None:
    assert spl(True, 0.0, 0.0) == 1.0  # start at the goal, stayed: optimal
    assert spl(True, 0.0, 2.0) == 0.0  # start at the goal, wandered: l / p = 0
    assert spl(False, 0.0, 0.0) == 0.0


def test_spl_bad_input() -> None:
    with pytest.raises(DegenerateInputError, match="shortest_path_m"):
        spl(True, -1.0, 2.0)
    with pytest.raises(DegenerateInputError, match="path_length_m"):
        spl(True, 1.0, float("nan"))
    with pytest.raises(ShapeError, match="success"):
        spl(1.0, 1.0, 1.0)  # type: ignore[arg-type]
