"""Explorer.choose_target: frontier distances marched on the explored area only."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from anyimagenav.agent import AgentConfig
from anyimagenav.agent.explorer import Explorer
from anyimagenav.mapping import GridSpec, OccupancyMap, OccupancyMapConfig
from anyimagenav.mapping.frontiers import extract_frontiers
from anyimagenav.planning import SafeFMMPlanner

SPEC = GridSpec(origin_xy_m=(0.0, 0.0), cell_m=0.05, shape=(240, 240))  # 12 m x 12 m


class SpyPlanner(SafeFMMPlanner):
    """Records the keyword arguments of each ``distance_from`` call."""

    def __init__(self) -> None:
        super().__init__()
        self.calls: list[dict[str, Any]] = []

    def distance_from(self, *args: Any, **kwargs: Any) -> Any:
        self.calls.append(kwargs)
        return super().distance_from(*args, **kwargs)


def _room() -> tuple[OccupancyMap, np.ndarray]:
    """A 12 m map whose explored part is a 1.5 m disk around (3, 3) with a wall beside it."""
    occ = OccupancyMap(OccupancyMapConfig(cell_m=SPEC.cell_m), spec=SPEC)
    occ.mark_explored_disk(np.array([3.0, 3.0]), 1.5)
    obstacles = np.zeros(SPEC.shape, bool)
    obstacles[40:80, 75:77] = True  # a 2 m wall at x = 3.75-3.85 m, y = 2-4 m
    return occ, obstacles


def test_frontier_distances_equal_the_full_map_geodesics() -> None:
    occ, obstacles = _room()
    planner = SpyPlanner()
    explorer = Explorer(AgentConfig())
    xy = np.array([3.0, 3.0])
    target = explorer.choose_target(occ, planner, xy, 0.0, obstacles)

    assert target is not None and explorer.last_frontiers
    # The march was limited to the explored area's box, not the 12 m map.
    (kwargs,) = planner.calls
    assert kwargs["region"] is occ.explored
    # ... and every frontier's distance is what the whole map's field gives.
    full = SafeFMMPlanner().distance_from(
        obstacles, SPEC, xy, max_distance_m=AgentConfig().explore.max_frontier_distance_m
    )
    rel = explorer.relevance.values_on(SPEC) if explorer.relevance.has_grid else None
    expected = {
        tuple(np.round(f.waypoint_xy, 6)): f.distance_m
        for f in extract_frontiers(
            occ.explored,
            occ.traversable & ~obstacles,
            SPEC,
            relevance=rel,
            distance_field=full,
        )
        if math.isfinite(f.distance_m)
    }
    got = {tuple(np.round(f.waypoint_xy, 6)): f.distance_m for f in explorer.last_frontiers}
    assert got.keys() == expected.keys()
    for key, dist in got.items():
        assert dist == expected[key]
