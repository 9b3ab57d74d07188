"""AnyImageNavAgent on scripted observations and fake backends: transitions, faults, budgets.

The fake world is a floor (z = 0) with an optional wall plane, ray-cast
analytically; the fake feature backend makes the goal image stand out; the fake
geometry backend "registers" the goal only when it is in the short window,
returning a prescribed world-frame goal pose (as the weight-free backend does).
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence
from dataclasses import replace

import numpy as np
import pytest

from anyimagenav.actions import AgentAction, DiscreteAction, MoveBy
from anyimagenav.agent import (
    ActionConfig,
    AgentConfig,
    AnyImageNavAgent,
    CascadeConfig,
    ExploreConfig,
    NavState,
    StopReason,
    StuckConfig,
    TargetPlacementConfig,
)
from anyimagenav.backends.base import FeatureMap, GeometryView, MultiViewPrediction
from anyimagenav.errors import ConfigError, ShapeError
from anyimagenav.geometry import look_at, yaw_of
from anyimagenav.localization.denoise import FrameDenoiserConfig
from anyimagenav.mapping import OccupancyMapConfig
from anyimagenav.navigation import ApproachConfig, EventKind
from anyimagenav.types import CameraIntrinsics, Observation

W = H = 32
K = CameraIntrinsics.from_hfov(W, H, 90.0)
CAM_Z = 0.88


def cam_pose(x: float, y: float, yaw: float) -> np.ndarray:
    return look_at([x, y, CAM_Z], [x + math.cos(yaw), y + math.sin(yaw), CAM_Z])


def goal_rgb() -> np.ndarray:
    return np.random.default_rng(123).integers(0, 255, (H, W, 3), dtype=np.uint8)


class FakeWorld:
    """Floor plus an optional wall ``x = wall_x``; the goal image is shown near the goal."""

    def __init__(
        self,
        start: tuple[float, float, float],
        goal: tuple[float, float, float],
        *,
        wall_x: float | None = None,
        see_goal_m: float = 2.5,
        see_goal_deg: float = 50.0,
        blocked: bool = False,
    ) -> None:
        self.see_goal_deg = see_goal_deg
        self.x, self.y, self.yaw = start
        self.goal = goal
        self.wall_x = wall_x
        self.see_goal_m = see_goal_m
        self.blocked = blocked
        self.step_i = 0
        self.rng = np.random.default_rng(0)
        j = np.arange(W) + 0.5
        i = np.arange(H) + 0.5
        uu, vv = np.meshgrid(j, i)
        self.rays_cam = np.stack([(uu - K.cx) / K.fx, (vv - K.cy) / K.fy, np.ones_like(uu)], -1)

    def pose(self) -> np.ndarray:
        return cam_pose(self.x, self.y, self.yaw)

    def sees_goal(self) -> bool:
        gx, gy, gyaw = self.goal
        d = math.hypot(self.x - gx, self.y - gy)
        dyaw = abs((self.yaw - gyaw + math.pi) % (2 * math.pi) - math.pi)
        return d <= self.see_goal_m and dyaw <= math.radians(self.see_goal_deg)

    def observe(self, collided: bool = False) -> Observation:
        pose = self.pose()
        rays = self.rays_cam @ pose[:3, :3].T  # world directions with cam z = 1
        depth = np.zeros((H, W))
        with np.errstate(divide="ignore", invalid="ignore"):
            t_floor = np.where(rays[..., 2] < -1e-6, -CAM_Z / rays[..., 2], np.inf)
            t = t_floor
            if self.wall_x is not None:
                t_wall = np.where(
                    (self.wall_x - self.x) * rays[..., 0] > 1e-9,
                    (self.wall_x - self.x) / rays[..., 0],
                    np.inf,
                )
                t = np.minimum(t, t_wall)
        depth = np.where(np.isfinite(t) & (t < 8.0), t, 0.0).astype(np.float32)
        rgb = goal_rgb() if self.sees_goal() else self.rng.integers(0, 255, (H, W, 3), np.uint8)
        obs = Observation(
            rgb=rgb,
            depth_m=depth,
            world_from_cam=pose,
            intrinsics=K,
            step=self.step_i,
            collided=collided,
        )
        return obs

    def step(self, action: AgentAction) -> Observation:
        self.step_i += 1
        fwd = 0.0
        if isinstance(action, MoveBy):
            self.yaw += action.turn_rad
            fwd = float(np.clip(action.forward_m, -0.5, 0.5))
        elif action is DiscreteAction.TURN_LEFT:
            self.yaw += math.radians(30)
        elif action is DiscreteAction.TURN_RIGHT:
            self.yaw -= math.radians(30)
        elif action is DiscreteAction.MOVE_FORWARD:
            fwd = 0.25
        self.yaw = (self.yaw + math.pi) % (2 * math.pi) - math.pi
        collided = False
        if fwd != 0.0:
            if self.blocked:
                collided = True
            else:
                nx = self.x + fwd * math.cos(self.yaw)
                if self.wall_x is not None and abs(nx - self.wall_x) < 0.18:
                    collided = True
                    nx = self.x
                self.x, self.y = nx, self.y + fwd * math.sin(self.yaw)
        return self.observe(collided)


class FakeFeatures:
    """Per-pixel random descriptors seeded by the image bytes: equal images match exactly."""

    name = "fake-features"

    def extract(self, rgb: np.ndarray) -> FeatureMap:
        if np.array_equal(rgb, goal_rgb()):
            f = np.random.default_rng(7).normal(size=(4, 4, 8)).astype(np.float32)
        else:  # every patch alike: no mutual nearest neighbours with the goal's
            f = np.ones((4, 4, 8), np.float32)
        return FeatureMap(features=f, stride_px=8.0, image_size=(W, H))


class FakeGeometry:
    """World-frame backend: poses the goal only when the goal image is among the keyframes."""

    name = "fake-geometry"

    def __init__(self, goal_pose: np.ndarray, mode: str = "ok") -> None:
        self.goal_pose = goal_pose
        self.mode = mode
        self.calls = 0

    def infer(self, views: Sequence[GeometryView]) -> MultiViewPrediction:
        self.calls += 1
        if self.mode == "raise":
            raise RuntimeError("simulated backend crash")
        if self.mode == "timeout":
            raise TimeoutError("simulated time-out")
        n = len(views)
        g = goal_rgb()
        seen = [bool(np.array_equal(v.rgb, g)) for v in views[:-1]]
        poses = np.stack(
            [v.world_from_cam if v.world_from_cam is not None else np.eye(4) for v in views]
        )
        att = np.array([1.0 / n] * (n - 1) + [0.0])
        valid = np.ones(n, bool)
        if any(seen) and self.mode in ("ok", "nan"):
            poses[-1] = self.goal_pose
            att[-1] = 0.9
        else:
            valid[-1] = False
        if self.mode == "nan":
            poses[-1, 0, 3] = np.nan  # MultiViewPrediction raises BackendError
        return MultiViewPrediction(
            world_from_cam=poses,
            intrinsics=tuple(K for _ in views),
            frame="world",
            pose_valid=valid,
            attention_scores=att,
        )


def make_agent(geom: FakeGeometry, mode: str = "continuous", **over: object) -> AnyImageNavAgent:
    cfg = AgentConfig(
        actions=ActionConfig(mode=mode),  # type: ignore[arg-type]
        explore=over.pop("explore", ExploreConfig(look_around_turns=12)),  # type: ignore[arg-type]
        cascade=over.pop("cascade", CascadeConfig()),  # type: ignore[arg-type]
        stuck=over.pop("stuck", StuckConfig()),  # type: ignore[arg-type]
        max_steps=int(over.pop("max_steps", 200)),  # type: ignore[call-overload]
        occupancy=OccupancyMapConfig(initial_size_m=8.0, grow_chunk_m=2.0),
        target=over.pop("target", TargetPlacementConfig()),  # type: ignore[arg-type]
        approach=over.pop("approach", ApproachConfig()),  # type: ignore[arg-type]
        # The fake world's images are tokens the fakes compare exactly, not camera images.
        denoise=FrameDenoiserConfig(enabled=False),
    )
    agent = AnyImageNavAgent(cfg, feature_backend=FakeFeatures(), geometry_backend=geom)
    agent.reset(goal_rgb(), K)
    return agent


def kinds(agent: AnyImageNavAgent) -> list[EventKind]:
    return [e.kind for r in agent.trace for e in r.events]


def run(world: FakeWorld, agent: AnyImageNavAgent, limit: int = 300) -> list[AgentAction]:
    obs = world.observe()
    actions = []
    for _ in range(limit):
        a = agent.act(obs)
        actions.append(a)
        if a is DiscreteAction.STOP:
            break
        obs = world.step(a)
    return actions


GOAL = (2.0, 0.5, 0.3)


def test_full_cascade_continuous_reaches_goal_pose() -> None:
    world = FakeWorld((0.0, 0.0, math.pi), GOAL)
    geom = FakeGeometry(cam_pose(*GOAL))
    agent = make_agent(geom)
    actions = run(world, agent)
    assert actions[-1] is DiscreteAction.STOP
    # Initial look-around: turns of 30 deg in place until the goal is localized.
    first_loc = next(i for i, r in enumerate(agent.trace) if r.localized)
    assert first_loc >= 3  # the short window needs m = 4 frames
    assert all(a == MoveBy(0.0, math.radians(30.0)) for a in actions[:first_loc])
    assert all(r.state is NavState.LOOK_AROUND for r in agent.trace[:first_loc])
    visited = [s for r in agent.trace for s in r.states]
    order = [
        NavState.VERIFY,
        NavState.LOCALIZE,
        NavState.APPROACH,
        NavState.ALIGN_HEADING,
        NavState.STOP,
    ]
    idx = [visited.index(s) for s in order]
    assert idx == sorted(idx)
    assert math.hypot(world.x - GOAL[0], world.y - GOAL[1]) < 0.03
    assert abs(math.degrees((world.yaw - GOAL[2] + math.pi) % (2 * math.pi) - math.pi)) < 1.0
    assert agent.stop_reason is StopReason.ALIGNED
    assert agent.estimate is not None
    np.testing.assert_allclose(agent.estimate.target_xy, GOAL[:2], atol=1e-9)
    # The trace explains the episode.
    loc = next(r for r in agent.trace if r.localized)
    assert loc.verified and loc.s_conf is not None and loc.s_conf > 0.1
    assert [e.kind for e in loc.events].count(EventKind.ESTIMATE_NEW) == 1
    assert agent.geometry_calls == geom.calls


class GoalSeenCloserGeometry(FakeGeometry):
    """Registers the goal yaw ``offset_deg`` off once the newest keyframe stands at the goal
    (a registration from the goal's own viewpoint that disagrees with the first estimate)."""

    def __init__(self, goal_pose: np.ndarray, offset_deg: float) -> None:
        super().__init__(goal_pose)
        self.offset = math.radians(offset_deg)

    def infer(self, views: Sequence[GeometryView]) -> MultiViewPrediction:
        pred = super().infer(views)
        newest = views[-2].world_from_cam
        assert newest is not None
        if not pred.pose_valid[-1] or np.hypot(*(newest[:2, 3] - self.goal_pose[:2, 3])) > 0.05:
            return pred
        poses = pred.world_from_cam.copy()
        poses[-1] = cam_pose(GOAL[0], GOAL[1], GOAL[2] + self.offset)
        return MultiViewPrediction(
            world_from_cam=poses, intrinsics=pred.intrinsics, frame="world",
            pose_valid=pred.pose_valid, attention_scores=pred.attention_scores,
        )  # fmt: skip


def test_confirming_registration_corrects_the_final_heading() -> None:
    def final_yaw_error_deg(max_deg: float) -> tuple[float, AnyImageNavAgent]:
        world = FakeWorld((0.0, 0.0, math.pi), GOAL)
        agent = make_agent(
            GoalSeenCloserGeometry(cam_pose(*GOAL), 3.0),
            approach=ApproachConfig(heading_correction_max_deg=max_deg),
        )
        actions = run(world, agent)
        assert actions[-1] is DiscreteAction.STOP
        err = (world.yaw - GOAL[2] + math.pi) % (2 * math.pi) - math.pi
        return math.degrees(err), agent

    corrected, agent = final_yaw_error_deg(10.0)
    assert corrected == pytest.approx(3.0, abs=0.5)
    assert kinds(agent).count(EventKind.HEADING_CORRECTED) == 1
    # One confirmation: the arrival after the correcting turn is not checked again.
    assert kinds(agent).count(EventKind.ARRIVAL_CONFIRMED) == 1
    assert agent.stop_reason is StopReason.ALIGNED
    for max_deg in (0.0, 2.0):  # off, or a disagreement larger than drift
        plain, agent = final_yaw_error_deg(max_deg)
        assert abs(plain) < 0.5
        assert EventKind.HEADING_CORRECTED not in kinds(agent)


def test_discrete_mode_stops_within_half_a_turn() -> None:
    world = FakeWorld((0.0, 0.0, math.pi), GOAL)
    # The fake world shows the goal photo whatever the exact pose: re-rendered from
    # the estimate 15 deg off it would not match, so the photometric check is off here.
    agent = make_agent(
        FakeGeometry(cam_pose(*GOAL)),
        mode="discrete",
        approach=ApproachConfig(photometric_min_ncc=-1.0),
    )
    actions = run(world, agent)
    assert all(isinstance(a, DiscreteAction) for a in actions)
    assert actions[-1] is DiscreteAction.STOP and agent.stop_reason is StopReason.ALIGNED
    err = abs(math.degrees((world.yaw - GOAL[2] + math.pi) % (2 * math.pi) - math.pi))
    assert err <= 15.0 + 1e-6
    assert math.hypot(world.x - GOAL[0], world.y - GOAL[1]) <= 0.2 + 1e-6


def test_rejected_verification_returns_to_explore_and_bounds_calls() -> None:
    # The goal is never seen: every verification rejects; the gate is forced open.
    world = FakeWorld((0.0, 0.0, 0.0), (50.0, 50.0, 0.0))
    geom = FakeGeometry(cam_pose(50.0, 50.0, 0.0))
    cascade = CascadeConfig(gate_always_open=True, verify_cooldown_steps=4, max_geometry_calls=10)
    explore = ExploreConfig(look_around=False, scan_on_gate=False, max_revisits=0)
    agent = make_agent(geom, cascade=cascade, explore=explore, max_steps=80)
    run(world, agent, limit=80)
    assert agent.estimate is None
    assert all(
        r.state in (NavState.LOOK_AROUND, NavState.EXPLORE, NavState.RECOVER, NavState.STOP)
        for r in agent.trace
    )
    rejected = [r for r in agent.trace if r.verified is False]
    assert rejected and all(
        EventKind.VERIFICATION_REJECTED in [e.kind for e in r.events] for r in rejected
    )
    # Cooldown: at most one call every 5 steps, and never more than the budget.
    steps = [r.step for r in agent.trace if r.geometry_calls]
    assert all(b - a >= 5 for a, b in itertools.pairwise(steps))
    assert agent.geometry_calls <= 10 and geom.calls == agent.geometry_calls


def test_scans_verify_regardless_of_gate_but_stay_bounded() -> None:
    world = FakeWorld((0.0, 0.0, 0.0), (50.0, 50.0, 0.0))
    geom = FakeGeometry(cam_pose(50.0, 50.0, 0.0))
    agent = make_agent(geom, cascade=CascadeConfig(max_geometry_calls=4), max_steps=40)
    run(world, agent, limit=40)
    # The initial look-around verifies every 2nd step once the short window is full...
    look = [r for r in agent.trace if r.state is NavState.LOOK_AROUND and r.geometry_calls]
    assert [r.step for r in look][:3] == [3, 5, 7]
    # ...and the per-episode budget caps the calls.
    assert agent.geometry_calls == 4
    assert EventKind.BUDGET_EXHAUSTED in kinds(agent)


def test_gate_keeps_calls_low_without_goal() -> None:
    world = FakeWorld((0.0, 0.0, 0.0), (50.0, 50.0, 0.0))
    geom = FakeGeometry(cam_pose(50.0, 50.0, 0.0))
    agent = make_agent(geom, max_steps=60)
    run(world, agent, limit=60)
    # Random views never pass the relevance gate: the only calls are the initial
    # look-around's (every 2nd step once the short window is full).
    called = [r for r in agent.trace if r.geometry_calls]
    assert agent.geometry_calls == len(called) == 5
    assert all(r.state is NavState.LOOK_AROUND for r in called)


@pytest.mark.parametrize("mode", ["raise", "timeout", "nan"])
def test_backend_faults_are_survived(mode: str) -> None:
    world = FakeWorld((0.0, 0.0, math.pi), GOAL)
    geom = FakeGeometry(cam_pose(*GOAL), mode=mode)
    agent = make_agent(geom, cascade=CascadeConfig(fault_cooldown_steps=3), max_steps=60)
    actions = run(world, agent, limit=60)  # must not raise
    assert agent.faults >= 1
    assert agent.estimate is None
    faulty = (EventKind.GEOMETRY_FAULT, EventKind.GEOMETRY_TIMEOUT)
    faults = [r for r in agent.trace if any(e.kind in faulty for e in r.events)]
    assert faults
    # After a fault the agent keeps exploring and the cooldown spaces the retries.
    steps = [r.step for r in faults]
    assert all(b - a >= 4 for a, b in itertools.pairwise(steps))
    assert len(actions) == 60 or actions[-1] is DiscreteAction.STOP


def test_soft_timeout_discards_slow_results(monkeypatch: pytest.MonkeyPatch) -> None:
    import anyimagenav.navigation.cascade as cascade_mod

    world = FakeWorld((0.0, 0.0, math.pi), GOAL)
    agent = make_agent(
        FakeGeometry(cam_pose(*GOAL)), cascade=CascadeConfig(geometry_timeout_s=0.5), max_steps=40
    )
    clock = iter(np.arange(0.0, 1e6, 1.0))  # every perf_counter call advances 1 s
    monkeypatch.setattr(cascade_mod.time, "perf_counter", lambda: float(next(clock)))
    run(world, agent, limit=40)
    assert agent.estimate is None
    assert EventKind.GEOMETRY_TIMEOUT in kinds(agent)


def test_degenerate_alignment_rejected_then_retried() -> None:
    """A view0 backend whose keyframes all sit at one point: the alignment is degenerate."""

    class Coincident(FakeGeometry):
        def infer(self, views: Sequence[GeometryView]) -> MultiViewPrediction:
            pred = super().infer(views)
            n = len(views)
            poses = np.repeat(np.eye(4)[None], n, axis=0)
            return MultiViewPrediction(
                world_from_cam=poses,
                intrinsics=pred.intrinsics,
                frame="view0",
                pose_valid=pred.pose_valid,
                attention_scores=pred.attention_scores,
            )

    world = FakeWorld((0.0, 0.0, math.pi), GOAL, see_goal_m=20.0, see_goal_deg=180.0)
    geom = Coincident(cam_pose(*GOAL))
    agent = make_agent(geom, max_steps=80)
    run(world, agent, limit=80)
    assert agent.estimate is None
    rej = [r for r in agent.trace if r.localized is False]
    assert len(rej) >= 2
    assert all(EventKind.LOCALIZATION_REJECTED in [e.kind for e in r.events] for r in rej)


def test_estimate_inside_obstacle_is_snapped_or_rejected() -> None:
    # Goal pose estimated right on a wall at x = 2.5 (the wall is mapped as obstacle).
    goal = (2.0, 0.0, 0.0)
    wall_goal = cam_pose(2.5, 0.0, 0.0)
    for snap, expect_snap in ((0.5, True), (0.05, False)):
        world = FakeWorld((0.0, 0.0, math.pi), goal, wall_x=2.5, see_goal_m=2.5)
        agent = make_agent(
            FakeGeometry(wall_goal), target=TargetPlacementConfig(snap_radius_m=snap), max_steps=40
        )
        run(world, agent, limit=40)
        events = kinds(agent)
        if expect_snap:
            assert EventKind.ESTIMATE_SNAPPED in events, events
            assert agent.estimate is not None and agent.estimate.snapped_m > 0.1
            assert agent.estimate.target_xy[0] < 2.5 - 0.18
        else:
            assert EventKind.ESTIMATE_REJECTED in events, events
            assert agent.estimate is None


def test_stuck_detection_recovers_then_gives_up() -> None:
    world = FakeWorld((0.0, 0.0, 0.0), (50.0, 50.0, 0.0), blocked=True)
    stuck = StuckConfig(max_recoveries=2, window_steps=4)
    agent = make_agent(
        FakeGeometry(np.eye(4)),
        stuck=stuck,
        explore=ExploreConfig(look_around=False),
        max_steps=200,
    )
    actions = run(world, agent, limit=200)
    assert actions[-1] is DiscreteAction.STOP
    assert agent.stop_reason is StopReason.STUCK and agent.was_stuck
    recov = [r for r in agent.trace if r.state is NavState.RECOVER]
    assert recov
    # Recovery backs away in continuous mode.
    assert any(isinstance(a, MoveBy) and a.forward_m < 0 for a in actions)
    assert EventKind.COLLISION in kinds(agent)
    assert EventKind.RECOVERIES_EXHAUSTED in kinds(agent)
    assert kinds(agent).count(EventKind.RECOVERY) == 2


def test_an_estimate_it_keeps_getting_stuck_on_the_way_to_is_dropped() -> None:
    # Every forward move collides (something the map does not hold) on the way to a
    # registered goal 1.5 m ahead: after approach.max_recoveries recoveries the estimate
    # is dropped and the agent explores on, instead of spending the episode's
    # recoveries there and stopping, labelled stuck.
    goal = (1.5, 0.0, 0.0)
    stuck = StuckConfig(max_recoveries=6, window_steps=4)
    ends = {}
    for limit in (2, None):
        world = FakeWorld((0.0, 0.0, 0.0), goal, blocked=True)
        agent = make_agent(
            FakeGeometry(cam_pose(*goal)),
            stuck=stuck,
            approach=ApproachConfig(max_recoveries=limit),
            explore=ExploreConfig(look_around=False),
            max_steps=120,
        )
        run(world, agent, limit=120)
        drops = [
            (r.step, e.detail)
            for r in agent.trace
            for e in r.events
            if e.kind is EventKind.ESTIMATE_DROPPED
        ]
        found = min(r.step for r in agent.trace for e in r.events if e.kind is EventKind.ESTIMATE_NEW)  # fmt: skip
        recoveries = [r.step for r in agent.trace for e in r.events if e.kind is EventKind.RECOVERY]
        ends[limit] = (drops, recoveries, agent.stop_reason, found)
    drops, recoveries, _, found = ends[2]
    assert drops and "stuck 2 times on the way" in drops[0][1], drops
    pursuing = [s for s in recoveries if s >= found]  # the recoveries since the estimate
    assert pursuing[1] < drops[0][0] < pursuing[2]  # dropped after the second of them
    drops, recoveries, reason, _ = ends[None]
    assert not any("stuck" in d for _, d in drops) and len(recoveries) == 6
    assert reason is StopReason.STUCK


def test_step_budget_stops() -> None:
    world = FakeWorld((0.0, 0.0, 0.0), (50.0, 50.0, 0.0))
    agent = make_agent(FakeGeometry(np.eye(4)), max_steps=15)
    actions = run(world, agent, limit=100)
    assert len(actions) == 15 and actions[-1] is DiscreteAction.STOP
    assert agent.stop_reason is StopReason.STEP_BUDGET
    assert agent.stop_reason == "step budget"  # the value records and JSON hold
    assert agent.act(world.observe()) is DiscreteAction.STOP  # stays stopped


def test_refinement_replaces_only_on_higher_confidence() -> None:
    class Rising(FakeGeometry):
        """Confidence rises with each call; the pose estimate moves toward the truth."""

        def infer(self, views: Sequence[GeometryView]) -> MultiViewPrediction:
            pred = super().infer(views)
            if not bool(pred.pose_valid[-1]):  # type: ignore[index]
                return pred
            poses = pred.world_from_cam.copy()
            off = 0.3 / self.calls
            poses[-1] = cam_pose(GOAL[0] + off, GOAL[1], GOAL[2])
            att = pred.attention_scores.copy()  # type: ignore[union-attr]
            att[0] = 1.0  # the reference scores highest, so the goal's Eq. 7 value varies
            att[-1] = min(0.99, 0.3 + 0.1 * self.calls)
            return MultiViewPrediction(
                poses, pred.intrinsics, "world", pred.pose_valid, attention_scores=att
            )

    world = FakeWorld((0.0, 0.0, math.pi), GOAL)
    agent = make_agent(Rising(cam_pose(*GOAL)))
    run(world, agent)
    assert EventKind.ESTIMATE_REFINED in kinds(agent)
    assert agent.estimate is not None
    assert agent.estimate.target_xy[0] - GOAL[0] < 0.3 / 2


def test_refinement_off_keeps_first_estimate() -> None:
    from anyimagenav.localization import PoseRefinerConfig

    world = FakeWorld((0.0, 0.0, math.pi), GOAL)
    geom = FakeGeometry(cam_pose(*GOAL))
    cfg = AgentConfig(
        actions=ActionConfig(mode="continuous"), refiner=PoseRefinerConfig(enabled=False)
    )
    agent = AnyImageNavAgent(cfg, feature_backend=FakeFeatures(), geometry_backend=geom)
    agent.reset(goal_rgb(), K)
    run(world, agent)
    # After the first estimate: no per-step re-evaluation, only the arrival check.
    first = next(i for i, r in enumerate(agent.trace) if r.localized)
    later = [r for r in agent.trace[first + 1 :] if r.geometry_calls]
    assert len(later) == 1 and later[0] is agent.trace[-1]
    assert agent.trace[first].geometry_calls == 2  # verification + localization
    assert EventKind.ESTIMATE_REFINED not in kinds(agent)


def test_arrival_check_drops_a_wrong_estimate() -> None:
    # The backend registers the goal 4 m from where it is: at the estimate the goal
    # does not register, so the estimate is dropped and its place is remembered.
    world = FakeWorld((0.0, 0.0, math.pi), GOAL)
    agent = make_agent(FakeGeometry(cam_pose(-1.5, -1.5, 0.3)), max_steps=60)
    actions = run(world, agent, limit=60)
    assert EventKind.ESTIMATE_DROPPED in kinds(agent)
    assert agent.arrival.rejected_xy, "the failed place is remembered"
    assert agent.estimate is None or math.dist(agent.estimate.target_xy, (-1.5, -1.5)) > 0.5
    assert actions[-1] is not DiscreteAction.STOP or agent.stop_reason is not StopReason.ALIGNED


def test_arrival_check_confirms_the_right_estimate() -> None:
    world = FakeWorld((0.0, 0.0, math.pi), GOAL)
    agent = make_agent(FakeGeometry(cam_pose(*GOAL)))
    run(world, agent)
    last = agent.trace[-1]
    assert EventKind.ARRIVAL_CONFIRMED in [e.kind for e in last.events]
    assert agent.stop_reason is StopReason.ALIGNED
    assert NavState.VERIFY in last.states and last.states[-1] is NavState.STOP


def test_dict_observations_and_errors() -> None:
    world = FakeWorld((0.0, 0.0, 0.0), GOAL)
    agent = AnyImageNavAgent(
        AgentConfig(actions=ActionConfig(mode="continuous")),
        feature_backend=FakeFeatures(),
        geometry_backend=FakeGeometry(np.eye(4)),
    )
    obs = world.observe()
    with pytest.raises(ConfigError):
        agent.act(obs)  # no reset yet
    agent.reset(goal_rgb())
    a = agent.act(
        {
            "rgb": obs.rgb,
            "depth": obs.depth_m[..., None],
            "world_from_cam": obs.world_from_cam,
            "intrinsics": K,
        }
    )
    assert isinstance(a, MoveBy)
    with pytest.raises(ShapeError):
        agent.act({"rgb": obs.rgb})
    with pytest.raises(ShapeError):
        agent.reset(np.zeros((4, 4), np.uint8))
    assert yaw_of(obs.world_from_cam) == pytest.approx(0.0)


def test_config_validation() -> None:
    with pytest.raises(ConfigError):
        ActionConfig(mode="teleport")  # type: ignore[arg-type]
    with pytest.raises(ConfigError):
        ActionConfig(cruise_forward_m=1.0, max_forward_m=0.5)
    with pytest.raises(ConfigError):
        AgentConfig(max_steps=0)
    with pytest.raises(ConfigError):
        ApproachConfig(max_plan_failures=0)
    with pytest.raises(ConfigError):
        StuckConfig(window_steps=1)


def test_plain_local_planner_switch_for_the_ablation() -> None:
    from anyimagenav.agent import AgentConfig, AnyImageNavAgent
    from anyimagenav.errors import ConfigError
    from anyimagenav.planning import FMMPlanner, SafeFMMPlanner

    safe = AnyImageNavAgent(AgentConfig())
    assert isinstance(safe.local_planner, SafeFMMPlanner)
    plain = AnyImageNavAgent(AgentConfig(local_planner="plain"))
    assert isinstance(plain.local_planner, FMMPlanner)
    assert isinstance(plain.planner, SafeFMMPlanner)  # frontier distances stay on Eq. 6's field
    with pytest.raises(ConfigError, match="local_planner"):
        AgentConfig(local_planner="fast")  # type: ignore[arg-type]


def test_yaw_fallback_for_a_vertical_optical_axis() -> None:
    from anyimagenav.navigation import heading_of

    # Looking straight down with image right = world -Y: the heading is +X (yaw 0).
    pose = np.eye(4)
    pose[:3, 0] = [0.0, -1.0, 0.0]  # camera x (image right)
    pose[:3, 2] = [0.0, 0.0, -1.0]  # camera z (optical axis) straight down
    pose[:3, 1] = np.cross(pose[:3, 2], pose[:3, 0])  # camera y (image down) = z x x
    assert abs(heading_of(pose)) < 1e-12


@pytest.mark.parametrize("fallback", [True, False])
def test_nothing_left_to_explore_stops_at_the_best_registration(fallback: bool) -> None:
    # The backend registers the goal at (-1.5, -1.5); the arrival check there fails and
    # (refuse_after_failures=1) later registrations of that place are refused. The robot is then carried to
    # (1, 1) (its pose says so); with no frontier left (every frontier is "too small")
    # it drives back to the registered place and stops there, unconfirmed, instead of
    # where it stands (with the fallback off).
    from anyimagenav.navigation import EvidenceConfig

    world = FakeWorld((0.0, 0.0, math.pi), GOAL)
    explore = ExploreConfig(
        look_around_turns=12, frontier_min_size_m=1e3, max_revisits=0, max_coverage_places=0,
        no_frontier_turns=2,
    )  # fmt: skip
    agent = make_agent(FakeGeometry(cam_pose(-1.5, -1.5, 0.3)), explore=explore, max_steps=150)
    agent = AnyImageNavAgent(
        replace(
            agent.config, evidence=EvidenceConfig(enabled=fallback),
            approach=ApproachConfig(refuse_after_failures=1),  # refused after one failure
        ),
        feature_backend=FakeFeatures(), geometry_backend=FakeGeometry(cam_pose(-1.5, -1.5, 0.3)),
    )  # fmt: skip
    agent.reset(goal_rgb(), K)
    obs, carried = world.observe(), False
    for _ in range(150):
        action = agent.act(obs)
        if action is DiscreteAction.STOP:
            break
        obs = world.step(action)
        if not carried and agent.arrival.rejected_xy:
            world.x, world.y, carried = 1.0, 1.0, True
            obs = world.observe()
    assert action is DiscreteAction.STOP and carried
    near_wrong = math.hypot(world.x + 1.5, world.y + 1.5)
    if fallback:
        assert agent.stop_reason is StopReason.BEST_ESTIMATE
        assert EventKind.BEST_ESTIMATE in kinds(agent)
        assert near_wrong < 0.1
        best = agent.evidence.best()
        assert best is not None and math.dist(best.xy, (-1.5, -1.5)) < 1e-9
    else:
        assert agent.stop_reason is StopReason.NOTHING_TO_EXPLORE
        assert EventKind.BEST_ESTIMATE not in kinds(agent)
        assert math.hypot(world.x - 1.0, world.y - 1.0) < 0.1


def _cut_off_episode(
    max_resets: int, monkeypatch: pytest.MonkeyPatch
) -> tuple[AnyImageNavAgent, list[int]]:
    from anyimagenav.navigation import MapResetConfig

    world = FakeWorld((0.0, 0.0, math.pi), (50.0, 50.0, 0.0))
    explore = ExploreConfig(
        look_around_turns=12, frontier_min_size_m=1e3, max_revisits=0, max_coverage_places=0,
        no_frontier_turns=2,
    )  # fmt: skip
    cfg = replace(
        make_agent(FakeGeometry(np.eye(4)), explore=explore, max_steps=150).config,
        map_reset=MapResetConfig(max_resets=max_resets),
    )
    agent = AnyImageNavAgent(
        cfg, feature_backend=FakeFeatures(), geometry_backend=FakeGeometry(cam_pose(50, 50, 0))
    )
    agent.reset(goal_rgb(), K)
    monkeypatch.setattr(agent.map_reset, "cut_off_share", lambda free, occ, xy: 1.0)
    explored: list[int] = []
    obs = world.observe()
    for _ in range(150):
        action = agent.act(obs)
        if any(e.kind is EventKind.MAP_RESET for e in agent.trace[-1].events):
            explored.append(int(agent.occupancy.explored.sum()))
        if action is DiscreteAction.STOP:
            break
        obs = world.step(action)
    assert action is DiscreteAction.STOP
    return agent, explored


def test_a_map_that_cuts_the_robot_off_is_reset_before_giving_up(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    # No frontier is ever big enough, so the agent soon has nothing to explore. When
    # the map cuts it off from the path it drove (here the share is scripted; the
    # computation has its own tests), it forgets the map beyond 1 m and explores on,
    # at most max_resets times, before it stops.
    plain, _ = _cut_off_episode(0, monkeypatch)
    agent, explored = _cut_off_episode(2, monkeypatch)
    for a, n in ((plain, 0), (agent, 2)):
        assert a.stop_reason is StopReason.NOTHING_TO_EXPLORE
        assert kinds(a).count(EventKind.MAP_RESET) == n == a.map_reset.resets
    # Each reset left only the disk around the robot explored (radius 1 m: < pi m^2),
    # where the look-around had swept far more.
    assert float(plain.occupancy.explored.sum()) * 0.05**2 > 3 * math.pi
    assert len(explored) == 2 and all(n * 0.05**2 <= math.pi * 1.05**2 for n in explored)
    assert agent.trace[-1].step > plain.trace[-1].step  # it went on after the resets
