"""Compose your own agent from the components, with a different frontier rule.

The reference ``AnyImageNavAgent`` is only one composition. This script builds a smaller
one, ``MyAgent``, from the same public parts: the occupancy map, the relevance map and its
gate, keyframe memory, and the navigation components (``anyimagenav.navigation``): the
cascade controller (verification Eq. 7-8, localization Eq. 9, refinement Eq. 10), goal
target placement, the approach controller (on the safe FMM planner, Eq. 6) and the
motion adapter. Only the exploration rule is its own, and you can swap it: ``nearest``
(classic frontier exploration: the geodesically nearest frontier) or ``paper`` (the gated
Eq. 5 score of ``FrontierScorer``). Write your own as a function ``(frontiers, xy, yaw) ->
Frontier | None``. The script runs each rule on the same episodes of a built-in scene with
a plain simulator loop, scores them with ``anyimagenav.eval.metrics`` and prints a table.

Run:  python examples/04_custom_agent.py [--rules nearest,paper] [--episodes N] [--max-steps N] [--quick]
Writes DIR/metrics.json (default DIR = out/04_custom_agent).
"""

from __future__ import annotations

import argparse
import json
import math
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from anyimagenav.actions import AgentAction, DiscreteAction
from anyimagenav.backends import create_feature_backend, create_geometry_backend
from anyimagenav.backends.base import GeometryView
from anyimagenav.eval import metrics
from anyimagenav.exploration import FrontierScorer
from anyimagenav.geometry import yaw_of
from anyimagenav.localization import (
    GeometryVerifier,
    KeyframeMemory,
    LastMeterLocalizer,
    PoseRefiner,
)
from anyimagenav.mapping import (
    Frontier,
    OccupancyMap,
    RelevanceGate,
    RelevanceMap,
    extract_frontiers,
    heading_deviation_deg,
)
from anyimagenav.navigation import (
    ApproachController,
    ApproachStatus,
    BlockedCells,
    CascadeConfig,
    CascadeController,
    Costmap,
    GeometryGuard,
    GoalEstimate,
    MotionAdapter,
    goal_estimate,
)
from anyimagenav.planning import SafeFMMPlanner
from anyimagenav.sim import ImageNavEpisode, Simulator
from anyimagenav.types import CameraIntrinsics, Observation

FrontierRule = Callable[[Sequence[Frontier], np.ndarray, float], "Frontier | None"]


def nearest_frontier(frontiers: Sequence[Frontier], xy: np.ndarray, yaw: float) -> Frontier | None:
    """Classic frontier exploration: go to the geodesically nearest frontier."""
    return min(frontiers, key=lambda f: f.distance_m, default=None)


def paper_rule() -> FrontierRule:
    """The paper's Eq. 5 gated score with hysteresis (a scorer keeps state, hence a closure)."""
    scorer = FrontierScorer()

    def rule(frontiers: Sequence[Frontier], xy: np.ndarray, yaw: float) -> Frontier | None:
        if not frontiers:
            return None
        dev = heading_deviation_deg(xy, yaw, frontiers)
        return scorer.select(frontiers, xy, heading_deviation_deg=dev).frontier

    return rule


class MyAgent:
    """Explore with ``rule``; the cascade finds the goal; the approach controller drives there."""

    def __init__(
        self, rule: FrontierRule, *, features: str = "handcrafted", geometry: str = "weightfree"
    ):
        self.rule, self.features = rule, create_feature_backend(features)
        backend = create_geometry_backend(geometry)
        self.verifier, self.localizer = GeometryVerifier(backend), LastMeterLocalizer(backend)
        self.motion = MotionAdapter()  # discrete actions: 0.25 m steps, 30 degree turns
        self.approach = ApproachController(motion=self.motion)

    def reset(self, goal_rgb: np.ndarray, goal_intrinsics: CameraIntrinsics | None) -> None:
        self.goal = GeometryView(rgb=goal_rgb, intrinsics=goal_intrinsics)
        self.goal_features = self.features.extract(goal_rgb)
        self.occupancy, self.relevance, self.gate = OccupancyMap(), RelevanceMap(), RelevanceGate()
        self.memory, self.guard = KeyframeMemory(), GeometryGuard()
        self.cascade: CascadeController[GoalEstimate] = CascadeController(
            CascadeConfig(), self.verifier, self.localizer, PoseRefiner(), self.guard
        )
        blocked = BlockedCells(0.1, body_radius_m=0.18, cell_m=0.05)
        self.costmap = Costmap(self.occupancy, blocked, SafeFMMPlanner())
        self.approach.reset()
        self.look_around, self.t = 12, -1  # a full turn first, as the reference agent does
        self.estimate: GoalEstimate | None = None

    def act(self, obs: Observation) -> AgentAction:
        self.t += 1
        self.occupancy.update(obs)
        self.memory.add(obs)
        feats = self.features.extract(obs.rgb)
        self.relevance.update(obs, current=feats, goal=self.goal_features, occupancy=self.occupancy)
        gate_open = self.gate.update(self.relevance.last_gate_score)
        xy, yaw = obs.world_from_cam[:2, 3].copy(), yaw_of(obs.world_from_cam)
        self.costmap.begin_step(xy)
        out = self.cascade.step(  # gate -> verify -> localize -> placed target, kept if S_conf is best
            self.t, self.memory, self.goal, [], gate_open=gate_open, scanning=False,
            has_estimate=self.estimate is not None,
            place=lambda loc, s_conf: goal_estimate(loc, s_conf, self.t, self.costmap, []),
        )  # fmt: skip
        self.estimate = out.estimate or self.estimate
        if self.look_around > 0:
            self.look_around -= 1
            return self.motion.turn_step()
        if self.estimate is not None:
            e = self.estimate
            step = self.approach.step(
                xy, yaw, e.target_xy, e.yaw_rad, self.costmap, [], aligning=False
            )
            if step.status is ApproachStatus.ARRIVED:
                return DiscreteAction.STOP  # (the reference agent also re-checks here)
            if step.status is ApproachStatus.MOVING and step.action is not None:
                return step.action
            self.estimate = None  # gave up: explore on
        return self._explore(xy, yaw)

    def _explore(self, xy: np.ndarray, yaw: float) -> AgentAction:
        occ = self.occupancy
        distance = self.costmap.planner.distance_from(
            occ.obstacles, occ.spec, xy, region=occ.explored
        )
        frontiers = extract_frontiers(
            occ.explored, occ.traversable, occ.spec, relevance=self.relevance.value, distance_field=distance
        )  # fmt: skip
        # Only frontiers we can reach and have not already reached.
        frontiers = [f for f in frontiers if math.isfinite(f.distance_m) and f.distance_m > 0.5]
        target = self.rule(frontiers, xy, yaw)
        plan = None if target is None else self.costmap.plan(xy, yaw, target.waypoint_xy, [])
        if plan is None or not plan.ok or plan.reached:
            return self.motion.turn_step()
        return self.motion.follow(plan, xy, yaw)


def run(agent: MyAgent, sim: Simulator, episode: ImageNavEpisode, max_steps: int) -> dict[str, Any]:
    """A plain loop over the simulator, scored with the paper's metrics (Sec. 3.1)."""
    obs = sim.reset(episode)
    goal = sim.goal_image()
    agent.reset(goal.rgb, goal.intrinsics)
    pose, path_m, stopped, steps = sim.agent_world_from_cam(), 0.0, False, 0
    while steps < max_steps:
        action = agent.act(obs)
        steps += 1
        if action is DiscreteAction.STOP:
            stopped = True
            break
        obs = sim.step(action)
        new = sim.agent_world_from_cam()  # ground truth: for scoring only, never for the agent
        path_m += float(np.hypot(*(new[:2, 3] - pose[:2, 3])))
        pose = new
    gt = goal.world_from_cam_gt
    eps_pos = metrics.position_error_m(pose[:2, 3], gt[:2, 3])
    ok = metrics.success(stopped, eps_pos, success_distance_m=1.0)
    est = agent.estimate
    return {
        "episode_id": episode.episode_id,
        "success": ok,
        "spl": metrics.spl(ok, episode.geodesic_distance_m, path_m),
        "eps_pos_m": eps_pos,
        "eps_head_deg": metrics.heading_error_deg(yaw_of(pose), yaw_of(gt)),
        "steps": steps,
        "geometry_calls": agent.guard.calls,
        "estimate_error_m": None
        if est is None
        else metrics.position_error_m(est.world_from_cam[:2, 3], gt[:2, 3]),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("out/04_custom_agent"))
    parser.add_argument("--rules", default="nearest,paper", help="comma list: nearest, paper")
    parser.add_argument("--episodes", type=int, default=2)
    parser.add_argument("--max-steps", type=int, default=150)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--quick", action="store_true", help="one short episode (for CI)")
    args = parser.parse_args()
    if args.quick:
        args.episodes, args.max_steps = 1, 30

    from anyimagenav.sim import (
        MeshSimulator,
        ProceduralScene,
        SensorConfig,
        SimConfig,
        generate_episodes,
    )

    scene = ProceduralScene(seed=args.seed)
    sim_config = SimConfig(sensor=SensorConfig(width=128, height=128))
    episodes = generate_episodes(
        scene,
        count=args.episodes,
        seed=args.seed,
        difficulties=("easy", "medium"),
        sim_config=sim_config,
    )
    sim = MeshSimulator(scene, sim_config)
    rules = {"nearest": lambda: nearest_frontier, "paper": paper_rule}
    results: dict[str, list[dict[str, Any]]] = {}
    for name in args.rules.split(","):
        if name not in rules:
            raise SystemExit(f"unknown rule {name!r}; choose from {sorted(rules)}")
        results[name] = []
        for ep in episodes:
            # A fresh rule per episode: the paper's scorer keeps its current target.
            r = run(MyAgent(rules[name]()), sim, ep, args.max_steps)
            results[name].append(r)
            print(
                f"{name:8s} {ep.episode_id}: success={r['success']} eps_pos={r['eps_pos_m']:.2f} m "
                f"steps={r['steps']} geometry calls={r['geometry_calls']}"
            )
    sim.close()
    print("\n| rule | SR | SPL | mean eps_pos (m) | mean steps |\n|---|---|---|---|---|")
    for name, rows in results.items():
        n = len(rows)
        print(
            f"| {name} | {sum(bool(r['success']) for r in rows) / n:.2f} "
            f"| {sum(float(r['spl']) for r in rows) / n:.2f} "
            f"| {sum(float(r['eps_pos_m']) for r in rows) / n:.2f} "
            f"| {sum(int(r['steps']) for r in rows) / n:.0f} |"
        )
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "metrics.json").write_text(json.dumps(results, indent=2))
    print(f"\nper-episode metrics: {args.out / 'metrics.json'}")


if __name__ == "__main__":
    main()
