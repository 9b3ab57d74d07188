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

from anyimagenav.backends.base import FeatureMap
from anyimagenav.mapping.occupancy import OccupancyMap
from anyimagenav.mapping.relevance import RelevanceGate, RelevanceMap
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
        self._scorer = _make_scorer(config)
        self.reset()

    def reset(self) -> None:
        """New episode."""
        self.relevance.reset()
        self.gate.reset()
        self._target: NDArray[np.float64] | None = None
        self._target_failures = 0
        self._blacklist: list[tuple[float, float]] = []
        if self._scorer is not None and hasattr(self._scorer, "reset"):
            self._scorer.reset()

    def observe(
        self, obs: Observation, feats: FeatureMap, goal_feats: FeatureMap, occupancy: OccupancyMap
    ) -> tuple[float, bool]:
        """Fuse the step's relevance; return ``(S_rel, gate_open)``."""
        self.relevance.update(obs, current=feats, goal=goal_feats, occupancy=occupancy)
        score = self.relevance.last_gate_score
        return float(self.relevance.s_rel), bool(self.gate.update(score))

    # ------------------------------------------------------------------ targets
    def abandon_target(self) -> None:
        """Blacklist the current target (stuck on the way)."""
        if self._target is not None:
            self._blacklist.append((float(self._target[0]), float(self._target[1])))
        self._target = None
        self._target_failures = 0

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
    ) -> NDArray[np.float64] | None:
        """The frontier waypoint to pursue, or None when no frontier is left."""
        cands = self._candidates(occupancy, planner, xy, yaw, obstacles)
        if not cands:
            self._target = None
            return None
        if self._target is not None:
            # Keep the current target while it is still a frontier (hysteresis).
            for c in cands:
                if math.hypot(c[0] - self._target[0], c[1] - self._target[1]) < 0.5:
                    self._target = c
                    return c
        self._target = cands[0]
        self._target_failures = 0
        return self._target

    def _candidates(
        self,
        occupancy: OccupancyMap,
        planner: SafeFMMPlanner,
        xy: NDArray[np.float64],
        yaw: float,
        obstacles: NDArray[np.bool_],
    ) -> list[NDArray[np.float64]]:
        """Frontier waypoints, best first (Eq. 5 order), blacklist removed."""
        from scipy import ndimage

        spec = occupancy.spec
        explored = occupancy.explored
        free = occupancy.traversable & ~obstacles
        frontier = explored & free & ndimage.binary_dilation(~explored)
        frontier &= ~obstacles
        labels, n = ndimage.label(frontier, structure=np.ones((3, 3), bool))
        if n == 0:
            return []
        sizes = ndimage.sum(np.ones_like(labels), labels, index=np.arange(1, n + 1))
        dist = planner.distance_from(obstacles, spec, xy)
        out: list[tuple[float, NDArray[np.float64]]] = []
        g = self.relevance.values_on(spec) if self.relevance.has_grid else np.zeros(spec.shape)
        for lab in range(1, n + 1):
            if sizes[lab - 1] < self.config.explore.frontier_min_size_cells:
                continue
            rr, cc = np.nonzero(labels == lab)
            d = dist[rr, cc]
            if not np.isfinite(d).any():
                continue
            k = int(np.nanargmin(np.where(np.isfinite(d), d, np.inf)))
            p = spec.cell_to_world(np.array([rr[k], cc[k]]))
            p = np.asarray(p, dtype=np.float64).reshape(2)
            if self._blacklisted(p, 0.5):
                continue
            rel = float(g[rr, cc].max())
            score = rel * 2.0 - float(d[k]) * 0.1 + 0.01 * float(sizes[lab - 1])
            out.append((score, p))
        out.sort(key=lambda t: -t[0])
        return [p for _, p in out]


def _make_scorer(config: AgentConfig) -> object | None:
    return None
