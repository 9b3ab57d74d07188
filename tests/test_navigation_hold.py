"""HoldScheduler: when the agent stands still to average frames."""

from __future__ import annotations

import math
from dataclasses import replace
from typing import Any

import numpy as np
import pytest

from anyimagenav.actions import AgentAction
from anyimagenav.agent.trace import StepRecord
from anyimagenav.backends.base import MultiViewPrediction
from anyimagenav.errors import ConfigError
from anyimagenav.localization import VerificationResult
from anyimagenav.localization.denoise import FrameDenoiserConfig
from anyimagenav.navigation import Event, EventKind
from anyimagenav.navigation.hold import HoldConfig, HoldScheduler, reported_inliers
from anyimagenav.types import CameraIntrinsics

K = CameraIntrinsics.from_hfov(8, 8, 90.0)


def rejected(inliers: object | None) -> VerificationResult:
    extras = {} if inliers is None else {"inliers": inliers}
    pred = MultiViewPrediction(
        world_from_cam=np.tile(np.eye(4), (2, 1, 1)), intrinsics=(K, K), frame="world",
        pose_valid=np.array([True, False]), extras=extras,
    )  # fmt: skip
    return VerificationResult(False, 0.0, "backend could not pose the goal view", prediction=pred)


XY = np.array([1.0, 2.0])


def test_a_hold_takes_its_frames_then_asks_for_one_verification() -> None:
    h = HoldScheduler(HoldConfig(frames=3))
    notes: list[Event] = []
    assert h.consider(XY, 0.0, rejected(9), noisy=True, notes=notes)
    assert [e.kind for e in notes] == [EventKind.HOLD_STARTED] and "9 inliers" in notes[0].detail
    assert not h.consider(XY + 5, 0.0, rejected(9), noisy=True, notes=[])  # one at a time
    assert h.verify_due() is False
    assert [h.hold() for _ in range(4)] == [True, True, True, False]
    assert h.verify_due() is True and h.verify_due() is False  # once
    assert h.holds == [(1.0, 2.0, 0.0)]


def test_no_hold_on_clean_frames_far_misses_or_when_it_cannot() -> None:
    assert not HoldScheduler().consider(XY, 0.0, rejected(9), noisy=False, notes=[])
    assert not HoldScheduler().consider(XY, 0.0, rejected(6), noisy=True, notes=[])  # chance level
    assert HoldScheduler().consider(XY, 0.0, rejected(7), noisy=True, notes=[])
    # Backends that report no inliers: treated as a near miss.
    assert HoldScheduler().consider(XY, 0.0, rejected(None), noisy=True, notes=[])
    assert HoldScheduler().consider(XY, 0.0, None, noisy=True, notes=[])
    assert not HoldScheduler(can_hold=False).consider(XY, 0.0, rejected(9), noisy=True, notes=[])
    assert not HoldScheduler(HoldConfig(enabled=False)).consider(
        XY, 0.0, rejected(9), noisy=True, notes=[]
    )
    any_miss = HoldScheduler(HoldConfig(near_miss_inliers=None))
    assert any_miss.consider(XY, 0.0, rejected(0), noisy=True, notes=[])


def test_no_hold_while_frontiers_are_left_unless_asked() -> None:
    h = HoldScheduler(HoldConfig(near_miss_inliers=None))
    assert not h.consider(XY, 0.0, None, noisy=True, notes=[], frontiers_left=True)
    assert h.consider(XY, 0.0, None, noisy=True, notes=[], frontiers_left=False)
    anytime = HoldScheduler(HoldConfig(near_miss_inliers=None, after_frontiers=False))
    assert anytime.consider(XY, 0.0, None, noisy=True, notes=[], frontiers_left=True)


def test_the_agent_holds_only_after_the_frontiers_ran_out_by_default() -> None:
    hold = HoldConfig(frames=3, near_miss_inliers=None)
    steps = _run_noisy("continuous", "standard", hold)
    assert not any(e.kind is EventKind.HOLD_STARTED for r, _ in steps for e in r.events)


def test_holds_are_spaced_and_bounded() -> None:
    h = HoldScheduler(HoldConfig(frames=1, spacing_m=0.25, spacing_deg=20.0, max_holds=3))

    def start(xy: np.ndarray, yaw_deg: float) -> bool:
        ok = h.consider(xy, math.radians(yaw_deg), rejected(9), noisy=True, notes=[])
        while h.hold():
            pass
        return ok

    assert start(XY, 0.0)
    assert not start(XY + [0.2, 0.0], 10.0)  # same place and heading
    assert start(XY + [0.2, 0.0], 25.0)  # turned
    assert start(XY + [0.3, 0.0], 0.0)  # moved
    assert not start(XY + [3.0, 0.0], 0.0)  # max_holds
    h.reset()
    assert h.holds == [] and start(XY, 0.0)


def test_cancel_ends_a_hold_without_a_verification() -> None:
    h = HoldScheduler(HoldConfig(frames=2))
    h.consider(XY, 0.0, rejected(9), noisy=True, notes=[])
    assert h.hold() and h.holding
    h.cancel()
    assert not h.holding and not h.hold() and not h.verify_due()


def test_reported_inliers_reads_only_integers() -> None:
    assert reported_inliers(rejected(np.int64(8))) == 8
    assert reported_inliers(rejected("8")) is None
    assert reported_inliers(rejected(True)) is None
    assert reported_inliers(VerificationResult(False, 0.0, "no")) is None


@pytest.mark.parametrize(
    "bad",
    [{"frames": 0}, {"max_holds": -1}, {"near_miss_inliers": -1}, {"spacing_m": -0.1},
     {"spacing_deg": float("nan")}],
)  # fmt: skip
def test_config_is_checked(bad: dict[str, Any]) -> None:
    with pytest.raises(ConfigError):
        HoldConfig(**bad)


def _run_noisy(
    mode: str, noise: str | None, hold: HoldConfig, steps: int = 14
) -> list[tuple[StepRecord, AgentAction]]:
    from anyimagenav.agent import AgentConfig, AnyImageNavAgent
    from anyimagenav.navigation import ActionConfig
    from anyimagenav.sim import NoiseConfig, ProceduralScene, SimConfig, generate_episodes
    from anyimagenav.sim.mesh_sim import MeshSimulator

    scene = ProceduralScene(1)
    episode = generate_episodes(scene, "imagenav", 1, seed=1)[0]
    sim_cfg = SimConfig() if noise is None else SimConfig(noise=NoiseConfig.preset(noise))
    sim = MeshSimulator(scene, sim_cfg)
    cfg = replace(
        AgentConfig.from_preset("weightfree"),
        actions=ActionConfig(mode=mode),  # type: ignore[arg-type]
        hold=hold,
        denoise=FrameDenoiserConfig(max_motion_m=0.05, max_motion_deg=2.0),
    )
    agent = AnyImageNavAgent(cfg)
    obs = sim.reset(episode)
    agent.reset(sim.goal_image().rgb, sim.goal_image().intrinsics)
    actions = []
    for _ in range(steps):
        act = agent.act(obs)
        actions.append(act)
        obs = sim.step(act)
    return list(zip(agent.trace, actions, strict=True))


def test_the_agent_holds_still_after_a_noisy_rejection_and_verifies_the_average() -> None:
    from anyimagenav.actions import MoveBy

    hold = HoldConfig(frames=3, near_miss_inliers=None, after_frontiers=False)
    steps = _run_noisy("continuous", "standard", hold)
    started = [i for i, (r, _) in enumerate(steps) if any(e.kind is EventKind.HOLD_STARTED for e in r.events)]  # fmt: skip
    assert started, "no hold started"
    i = started[0]
    assert steps[i][0].verified is False  # the rejection that started it
    assert [a for _, a in steps[i : i + 3]] == [MoveBy(0.0, 0.0)] * 3
    after = steps[i + 3][0]
    assert after.denoise_frames == 3 and after.verified is not None


@pytest.mark.parametrize(("mode", "noise"), [("continuous", None), ("discrete", "standard")])
def test_no_hold_on_clean_frames_or_with_discrete_actions(mode: str, noise: str | None) -> None:
    hold = HoldConfig(frames=3, near_miss_inliers=None, after_frontiers=False)
    steps = _run_noisy(mode, noise, hold, steps=10)
    assert not any(e.kind is EventKind.HOLD_STARTED for r, _ in steps for e in r.events)
    assert all(r.denoise_frames == 0 for r, _ in steps)


def test_the_agent_config_needs_enough_previous_frames_for_a_hold() -> None:
    from anyimagenav.agent import AgentConfig

    with pytest.raises(ConfigError, match="previous_frames"):
        AgentConfig(hold=HoldConfig(frames=5), denoise=FrameDenoiserConfig(previous_frames=3))
    AgentConfig(hold=HoldConfig(frames=5), denoise=FrameDenoiserConfig(enabled=False))
