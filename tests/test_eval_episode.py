"""run_episode: any Agent through one episode, scored against ground truth."""

from __future__ import annotations

import math
import sys
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import pytest

sys.path.insert(0, str(__import__("pathlib").Path(__file__).parent))
from anyimagenav.actions import AgentAction, DiscreteAction
from anyimagenav.agent import ActionConfig, AgentConfig, AnyImageNavAgent
from anyimagenav.errors import ConfigError
from anyimagenav.eval import ExplainedAgent, run_episode
from anyimagenav.sim.base import GoalImage
from anyimagenav.types import Agent, CameraIntrinsics, Observation
from test_agent import GOAL, FakeFeatures, FakeGeometry, FakeWorld, K, cam_pose, goal_rgb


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


@dataclass(frozen=True)
class Settings:
    max_steps: int = 500


class Ep:
    episode_id = "fake-0"
    difficulty = "easy"
    start_xyz = (0.0, 0.0, 0.0)
    settings = Settings()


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
        settings = Settings()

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


class TurnLeft:
    """A plain Agent (reset/act only): turn left ``turns`` times, then STOP (never if None)."""

    def __init__(self, turns: int | None) -> None:
        self.turns = turns
        self.goals: list[tuple[int, CameraIntrinsics | None]] = []

    def reset(
        self, goal_image: np.ndarray, goal_intrinsics: CameraIntrinsics | None = None
    ) -> None:
        self.t = 0
        self.goals.append((int(goal_image.shape[0]), goal_intrinsics))

    def act(self, observation: Observation) -> AgentAction:
        self.t += 1
        if self.turns is not None and self.t > self.turns:
            return DiscreteAction.STOP
        return DiscreteAction.TURN_LEFT


def _reference_agent() -> AnyImageNavAgent:
    return AnyImageNavAgent(
        AgentConfig(actions=ActionConfig(mode="continuous")),
        feature_backend=FakeFeatures(),
        geometry_backend=FakeGeometry(cam_pose(*GOAL)),
    )


def test_the_reference_agent_is_an_explained_agent_and_a_plain_one_is_not() -> None:
    ref = _reference_agent()
    plain = TurnLeft(3)
    assert isinstance(ref, Agent) and isinstance(ref, ExplainedAgent)
    assert isinstance(plain, Agent) and not isinstance(plain, ExplainedAgent)
    assert not isinstance(object(), Agent)


def test_a_plain_agent_is_scored_on_the_metrics_alone() -> None:
    agent = TurnLeft(3)
    res = run_episode(FakeSim(), Ep(), agent, success_distance_m=1.0)  # type: ignore[arg-type]
    # Three 30 degree turns in place from (0, 0, yaw pi), then STOP.
    assert res.steps == 4 and res.stopped and res.stop_reason == "STOP"
    assert res.path_length_m == 0.0
    assert res.eps_pos_m == pytest.approx(math.hypot(2.0, 0.5))
    final_yaw = math.pi + 3 * math.radians(30.0)
    want_head = abs((final_yaw - GOAL[2] + math.pi) % (2 * math.pi) - math.pi)
    assert res.eps_head_deg == pytest.approx(math.degrees(want_head))  # 107.19 deg
    assert not res.success and res.spl == 0.0
    # No trace to read: the failure is "other", nothing is counted, no estimate.
    assert res.failure == "other"
    assert res.geometry_calls == 0 and res.faults == 0 and res.estimate_error_m is None
    assert agent.goals == [(K.height, K)]  # reset with the goal image and its intrinsics
    run_episode(FakeSim(), Ep(), agent, success_distance_m=1.0, give_goal_intrinsics=False)  # type: ignore[arg-type]
    assert agent.goals[-1] == (K.height, None)


def test_the_step_limit_comes_from_max_steps_or_the_episode_settings() -> None:
    class Short(Ep):
        settings = Settings(max_steps=7)

    class NoSettings:
        episode_id = "fake-nosettings"

    never = TurnLeft(None)
    res = run_episode(FakeSim(), Short(), never, success_distance_m=1.0)  # type: ignore[arg-type]
    assert res.steps == 7 and not res.stopped and res.stop_reason == "simulator step limit"
    assert not res.success and res.failure == "other"
    res = run_episode(FakeSim(), Short(), never, success_distance_m=1.0, max_steps=3)  # type: ignore[arg-type]
    assert res.steps == 3
    with pytest.raises(ConfigError, match="max_steps"):
        run_episode(FakeSim(), NoSettings(), never, success_distance_m=1.0)  # type: ignore[arg-type]
    with pytest.raises(ConfigError, match="max_steps"):
        run_episode(FakeSim(), Short(), never, success_distance_m=1.0, max_steps=0)  # type: ignore[arg-type]
    assert (
        run_episode(FakeSim(), NoSettings(), never, success_distance_m=1.0, max_steps=2).steps == 2
    )  # type: ignore[arg-type]
