"""The habitat-lab adapter (pure conversions; habitat itself is not installed)."""

from __future__ import annotations

import math
import sys

import numpy as np
import pytest

sys.path.insert(0, str(__import__("pathlib").Path(__file__).parent))
from anyimagenav.actions import DiscreteAction, MoveBy
from anyimagenav.agent import (
    ActionConfig,
    AgentConfig,
    AnyImageNavAgent,
    HabitatAdapterConfig,
    HabitatAgentAdapter,
    habitat_action,
    pose_from_gps_compass,
)
from anyimagenav.errors import ConfigError, ShapeError
from anyimagenav.geometry import yaw_of
from test_agent import (
    FakeFeatures,
    FakeGeometry,
    H,
    W,
    goal_rgb,
)


def test_pose_from_gps_compass_hand_worked() -> None:
    # habitat's GPS is (forward, right) of the start; ours is x forward, y left.
    pose = pose_from_gps_compass([2.0, 0.5], [math.pi / 2], 0.88)
    np.testing.assert_allclose(pose[:3, 3], [2.0, -0.5, 0.88])
    assert yaw_of(pose) == pytest.approx(math.pi / 2)
    # The optical axis is the heading; image y points down (world -Z).
    np.testing.assert_allclose(pose[:3, 2], [0.0, 1.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(pose[:3, 1], [0.0, 0.0, -1.0], atol=1e-12)
    with pytest.raises(ShapeError):
        pose_from_gps_compass([1.0], [0.0], 0.88)
    with pytest.raises(ShapeError):
        pose_from_gps_compass([1.0, np.nan], [0.0], 0.88)


def test_habitat_action_names() -> None:
    assert habitat_action(DiscreteAction.MOVE_FORWARD) == {"action": "move_forward"}
    assert habitat_action(DiscreteAction.STOP) == {"action": "stop"}
    vc = habitat_action(MoveBy(0.3, -0.2))
    assert vc["action"] == "velocity_control"
    assert vc["action_args"] == {"linear_velocity": 0.3, "angular_velocity": -0.2}
    with pytest.raises(ConfigError):
        habitat_action("forward")  # type: ignore[arg-type]


def test_adapter_resets_lazily_and_undoes_depth_normalisation() -> None:
    agent = AnyImageNavAgent(
        AgentConfig(actions=ActionConfig(mode="discrete")),
        feature_backend=FakeFeatures(),
        geometry_backend=FakeGeometry(np.eye(4)),
    )
    adapter = HabitatAgentAdapter(agent, HabitatAdapterConfig(hfov_deg=90.0, max_depth_m=10.0))
    adapter.reset()
    obs = {
        "rgb": np.zeros((H, W, 3), np.uint8),
        "depth": np.full((H, W, 1), 0.25, np.float32),
        "gps": np.array([0.0, 0.0]),
        "compass": np.array([0.0]),
        "imagegoal": goal_rgb(),
    }
    out = adapter.act(obs)
    assert out == {"action": "turn_left"}  # the look-around starts
    converted = adapter.observation(obs)
    np.testing.assert_allclose(converted.depth_m, 2.5)
    assert converted.intrinsics.width == W and converted.intrinsics.fx == pytest.approx(W / 2)
    assert len(agent.trace) == 1
    adapter.act(obs)
    assert len(agent.trace) == 2  # same episode: no reset
    adapter.reset()
    adapter.act(obs)
    assert len(agent.trace) == 1  # new episode: the agent was reset with the goal
    with pytest.raises(ShapeError):
        adapter.observation({"rgb": obs["rgb"]})
