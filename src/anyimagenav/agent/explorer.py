"""The agent's exploration half: relevance map, gate and frontier choice (internal).

Composes :class:`~anyimagenav.mapping.RelevanceMap` (Eq. 1-4),
:class:`~anyimagenav.mapping.RelevanceGate`, frontier extraction and
:class:`~anyimagenav.exploration.FrontierScorer` (Eq. 5). It keeps the frontier
being pursued (hysteresis lives in the scorer) and a blacklist of frontiers
that could not be reached.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from anyimagenav.backends.base import FeatureBackend, FeatureMap
from anyimagenav.exploration.scorer import FrontierScorer
from anyimagenav.mapping.frontiers import (
    Frontier,
    FrontierConfig,
    extract_frontiers,
    heading_deviation_deg,
)
from anyimagenav.mapping.occupancy import OccupancyMap
from anyimagenav.mapping.relevance import RelevanceGate, RelevanceMap
from anyimagenav.navigation.costmap import Costmap
from anyimagenav.navigation.events import Event
from anyimagenav.planning.result import PlanResult
from anyimagenav.planning.safe_fmm import SafeFMMPlanner
from anyimagenav.types import Observation

if TYPE_CHECKING:
    from anyimagenav.agent.config import AgentConfig

__all__ = ["Explorer"]


class Explorer:
    """Relevance, gate and frontier target for :class:`~anyimagenav.agent.AnyImageNavAgent`."""

    def __init__(self, config: AgentConfig) -> None:
        self.config = config
        self.relevance = RelevanceMap(config.relevance)
        self.gate = RelevanceGate(config.gate)
        self._scorer = FrontierScorer(config.scorer)
        self._frontier_cfg = FrontierConfig(min_size_m=config.explore.frontier_min_size_m)
        self.last_frontiers: list[Frontier] = []
        """Frontiers considered at the last :meth:`choose_target`."""
        self.reset()

    def reset(self) -> None:
        """New episode."""
        self.relevance.reset()
        self.gate.reset()
        self._target: NDArray[np.float64] | None = None
        self._target_failures = 0
        self._last_extract = -(10**9)
        self._blacklist: list[tuple[float, float]] = []
        self._scorer.reset()
        self.last_frontiers = []
        self._goal_features: FeatureMap | None = None

    def perceive(
        self,
        obs: Observation,
        features: FeatureBackend,
        goal_rgb: NDArray[np.uint8],
        occupancy: OccupancyMap,
    ) -> tuple[float, float, bool]:
        """Extract the frame's features (and the goal's, once per episode) and fuse them.

        Returns:
            ``(S_rel, gate score, gate open)``.

        Raises:
            Exception: Whatever the feature backend raises (the agent survives it).
        """
        if self._goal_features is None:
            self._goal_features = features.extract(goal_rgb)
        feats = features.extract(obs.rgb)
        s_rel, gate_open = self.observe(obs, feats, self._goal_features, occupancy)
        return s_rel, float(self.relevance.last_gate_score), bool(gate_open)

    def observe(
        self, obs: Observation, feats: FeatureMap, goal_feats: FeatureMap, occupancy: OccupancyMap
    ) -> tuple[float, bool]:
        """Fuse the step's relevance; return ``(S_rel, gate_open)``."""
        self.relevance.update(obs, current=feats, goal=goal_feats, occupancy=occupancy)
        score = self.relevance.last_gate_score
        return float(self.relevance.s_rel), bool(self.gate.update(score))

    def viewpoint_places(
        self, occupancy: OccupancyMap, free: NDArray[np.bool_]
    ) -> list[tuple[float, tuple[float, float]]]:
        """Candidate viewpoints for the coverage: known-free cells on a lattice.

        The lattice spacing is ``explore.coverage_spacing_m``; each place is scored
        by the fused relevance ``G`` there (0 without a relevance grid).

        Args:
            occupancy: The map (its explored cells and grid).
            free: (rows, cols) traversable cells on the map's grid.
        """
        if not occupancy.has_grid:
            return []
        spec = occupancy.spec
        stride = max(1, round(self.config.explore.coverage_spacing_m / spec.cell_m))
        known = occupancy.explored & free
        off = stride // 2
        sub = known[off::stride, off::stride]
        rows, cols = np.nonzero(sub)
        if rows.size == 0:
            return []
        rc = np.stack([rows * stride + off, cols * stride + off], axis=1)
        rel = self.relevance.values_on(spec) if self.relevance.has_grid else None
        score = rel[rc[:, 0], rc[:, 1]] if rel is not None else np.zeros(rc.shape[0])
        xy = spec.cell_to_world(rc)
        return [(float(v), (float(p[0]), float(p[1]))) for v, p in zip(score, xy, strict=True)]

    # ------------------------------------------------------------------ targets
    def abandon_target(self) -> None:
        """Blacklist the current target (stuck on the way)."""
        if self._target is not None:
            self._blacklist.append((float(self._target[0]), float(self._target[1])))
        self._target = None
        self._target_failures = 0
        self._scorer.reset()

    def forget_targets(self) -> None:
        """The map was rebuilt: drop the current target and the unreachable ones."""
        self.abandon_target()
        self._blacklist = []

    def mark_reached(self) -> None:
        """The current target was reached: drop it (and never pick it again)."""
        self.abandon_target()

    def report_failure(self, max_failures: int, *, reached: bool = False) -> None:
        """Planning toward the current target failed (or the planner says it is reached)."""
        self._target_failures += 1
        if reached or self._target_failures >= max_failures:
            self.abandon_target()

    def _blacklisted(self, xy: NDArray[np.float64], radius_m: float) -> bool:
        return any(math.hypot(xy[0] - bx, xy[1] - by) < radius_m for bx, by in self._blacklist)

    def choose_target(
        self,
        occupancy: OccupancyMap,
        planner: SafeFMMPlanner,
        xy: NDArray[np.float64],
        yaw: float,
        obstacles: NDArray[np.bool_],
        step: int = 0,
    ) -> NDArray[np.float64] | None:
        """The frontier waypoint to pursue (Eq. 5 with hysteresis), or None when none is left.

        Frontiers are re-extracted and re-scored every ``explore.frontier_every_steps``
        steps (each extraction costs a geodesic field over the map), or at once
        when the current target was dropped.
        """
        every = self.config.explore.frontier_every_steps
        if self._target is not None and step - self._last_extract < every:
            return self._target
        self._last_extract = step
        spec = occupancy.spec
        traversable = occupancy.traversable & ~obstacles
        dist = planner.distance_from(
            obstacles,
            spec,
            xy,
            max_distance_m=self.config.explore.max_frontier_distance_m,
            region=occupancy.explored,
        )
        rel = self.relevance.values_on(spec) if self.relevance.has_grid else None
        fronts = extract_frontiers(
            occupancy.explored,
            traversable,
            spec,
            relevance=rel,
            distance_field=dist,
            config=self._frontier_cfg,
        )
        fronts = [
            f
            for f in fronts
            if math.isfinite(f.distance_m) and not self._blacklisted(f.waypoint_xy, 0.5)
        ]
        self.last_frontiers = fronts
        if not fronts:
            self._target = None
            self._scorer.reset()
            return None
        choice = self._scorer.select(
            fronts, xy, heading_deviation_deg=heading_deviation_deg(xy, yaw, fronts)
        )
        if choice.frontier is None:
            self._target = None
            return None
        target = np.asarray(choice.frontier.waypoint_xy, dtype=np.float64)
        if self._target is None or float(np.hypot(*(target - self._target))) > 0.5:
            self._target_failures = 0
        self._target = target
        return target

    def pursue(
        self,
        costmap: Costmap,
        xy: NDArray[np.float64],
        yaw: float,
        step: int,
        notes: list[Event],
    ) -> tuple[PlanResult | None, NDArray[np.float64] | None]:
        """A plan toward the frontier to pursue, trying up to three targets.

        Returns:
            ``(plan, frontier)``: the plan to follow (None when no frontier is
            reachable) and the last frontier considered (None when none was left).
        """
        ex = self.config.explore
        frontier: NDArray[np.float64] | None = None
        for _ in range(3):
            target = self.choose_target(
                costmap.occupancy, costmap.planner, xy, yaw, costmap.obstacle_grid(), step
            )
            if target is None:
                break
            frontier = target
            if float(np.hypot(*(target - xy))) <= ex.frontier_reached_m:
                self.mark_reached()
                continue
            plan = costmap.plan(xy, yaw, target, notes)
            if plan is None or not plan.ok or plan.reached:
                self.report_failure(
                    ex.max_frontier_plan_failures, reached=plan is not None and plan.reached
                )
                continue
            return plan, frontier
        return None, frontier
