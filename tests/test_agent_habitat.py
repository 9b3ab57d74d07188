"""The habitat-lab adapter (pure conversions; habitat itself is not installed) and run_episode."""

from __future__ import annotations

import math
import sys
from collections.abc import Sequence

import numpy as np
import pytest

sys.path.insert(0, str(__import__("pathlib").Path(__file__).parent))
from anyimagenav.actions import AgentAction, DiscreteAction, MoveBy
from anyimagenav.agent import (
    ActionConfig,
    AgentConfig,
    AnyImageNavAgent,
    HabitatAdapterConfig,
    HabitatAgentAdapter,
    habitat_action,
    pose_from_gps_compass,
    run_episode,
)
from anyimagenav.errors import ConfigError, ShapeError
from anyimagenav.geometry import yaw_of
from anyimagenav.sim.base import GoalImage
from anyimagenav.types import Observation
from test_agent import (
    GOAL,
    FakeFeatures,
    FakeGeometry,
    FakeWorld,
    H,
    K,
    W,
    cam_pose,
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


class FakeSim:
    """A Simulator over FakeWorld, with ground truth for run_episode."""

    def __init__(self) -> None:
        self.world = FakeWorld((0.0, 0.0, math.pi), GOAL)

    def reset(self, episode: object) -> Observation:
        self.world = FakeWorld((0.0, 0.0, math.pi), GOAL)
        return self.world.observe()

    def step(self, action: AgentAction) -> Observation:
        return self.world.step(action)

    def goal_image(self) -> GoalImage:
        return GoalImage(goal_rgb(), K, cam_pose(*GOAL))

    def agent_world_from_cam(self) -> np.ndarray:
        return self.world.pose()

    def geodesic_distance_m(self, a: Sequence[float], b: Sequence[float]) -> float:
        return float(math.dist(a[:2], b[:2]))

    def is_navigable(self, xy: Sequence[float]) -> bool:
        return True


class Ep:
    episode_id = "fake-0"
    difficulty = "easy"
    start_xyz = (0.0, 0.0, 0.0)


def test_run_episode_scores_with_explicit_threshold() -> None:
    agent = AnyImageNavAgent(
        AgentConfig(actions=ActionConfig(mode="continuous")),
        feature_backend=FakeFeatures(),
        geometry_backend=FakeGeometry(cam_pose(*GOAL)),
    )
    res = run_episode(FakeSim(), Ep(), agent, success_distance_m=1.0)  # type: ignore[arg-type]
    assert res.success and res.stopped and res.failure is None
    assert res.eps_pos_m < 0.03 and res.eps_head_deg < 1.0
    assert res.geodesic_distance_m == pytest.approx(math.dist((0, 0), GOAL[:2]))
    assert 0.0 < res.spl <= 1.0
    assert res.geometry_calls == agent.geometry_calls > 0
    assert res.estimate_error_m is not None and res.estimate_error_m < 1e-6
    rec = res.to_record()
    assert set(rec["metrics"]) >= {"success", "spl", "eps_pos_m", "eps_head_deg"}
    assert rec["failure"] is None and rec["steps"] == res.steps
    with pytest.raises(ConfigError):
        run_episode(FakeSim(), Ep(), agent, success_distance_m=0.0)  # type: ignore[arg-type]


def test_failure_label_from_trace() -> None:
    # The backend places the goal 4 m away; the arrival checks are off, so the agent
    # stops on the wrong pose, accepted right at the start (2 m from the goal).
    from anyimagenav.agent import ApproachConfig

    cfg = AgentConfig(
        actions=ActionConfig(mode="continuous"),
        approach=ApproachConfig(confirm_on_arrival=False),
    )
    wrong = AnyImageNavAgent(
        cfg,
        feature_backend=FakeFeatures(),
        geometry_backend=FakeGeometry(cam_pose(-2.0, -1.0, 0.3)),
    )
    res = run_episode(FakeSim(), Ep(), wrong, success_distance_m=1.0)  # type: ignore[arg-type]
    assert not res.success and res.failure == "wrong_pose"
    # Never finding the goal: the goal image is never seen.
    lost = AnyImageNavAgent(
        AgentConfig(actions=ActionConfig(mode="continuous"), max_steps=30),
        feature_backend=FakeFeatures(),
        geometry_backend=FakeGeometry(cam_pose(*GOAL), mode="raise"),
    )
    res2 = run_episode(FakeSim(), Ep(), lost, success_distance_m=1.0)  # type: ignore[arg-type]
    assert res2.failure in ("goal_not_found", "correct_region_rejected")
    assert res2.faults >= 1


def test_spl_falls_back_to_the_reset_pose_when_the_episode_has_no_start() -> None:
    class NoStart:
        episode_id = "fake-nostart"
        difficulty = "easy"

    agent = AnyImageNavAgent(
        AgentConfig(actions=ActionConfig(mode="continuous")),
        feature_backend=FakeFeatures(),
        geometry_backend=FakeGeometry(cam_pose(*GOAL)),
    )
    res = run_episode(FakeSim(), NoStart(), agent, success_distance_m=1.0)  # type: ignore[arg-type]
    assert res.success
    # l is start-to-goal (the reset pose at the origin), not final-pose-to-goal (~0).
    assert res.geodesic_distance_m == pytest.approx(math.dist((0, 0), GOAL[:2]))
    assert 0.0 < res.spl <= 1.0
