"""Explorer.choose_target: frontier distances marched on the explored area only."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from anyimagenav.agent import AgentConfig
from anyimagenav.agent.explorer import Explorer
from anyimagenav.mapping import GridSpec, OccupancyMap, OccupancyMapConfig
from anyimagenav.mapping.frontiers import extract_frontiers
from anyimagenav.planning import SafeFMMPlanner, SafeFMMPlannerConfig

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


def _walled_in() -> tuple[OccupancyMap, np.ndarray]:
    """The explored 1.5 m disk around (3, 3), the agent boxed in by walls at x, y = 2 and
    4 m whose only opening is a 7-cell (0.35 m) gap at y = 3 m on the right: one cell too
    narrow for agent_radius_m = 0.18 on the grid, wide enough for 0.13."""
    occ = OccupancyMap(OccupancyMapConfig(cell_m=SPEC.cell_m), spec=SPEC)
    occ.mark_explored_disk(np.array([3.0, 3.0]), 1.5)
    obstacles = np.zeros(SPEC.shape, bool)
    obstacles[40, 40:81] = obstacles[80, 40:81] = True  # y = 2 m and 4 m
    obstacles[40:81, 40] = obstacles[40:81, 80] = True  # x = 2 m and 4 m
    obstacles[57:64, 80] = False  # the gap: rows 57-63, y = 2.85-3.2 m
    return occ, obstacles


def test_frontiers_behind_a_gap_one_cell_too_narrow_are_squeezed_to() -> None:
    occ, obstacles = _walled_in()
    xy = np.array([3.0, 3.0])
    planner = SpyPlanner()
    target = Explorer(AgentConfig()).choose_target(occ, planner, xy, 0.0, obstacles)
    # First with the full radius (nothing reachable), then squeezed.
    assert [c["squeeze"] for c in planner.calls] == [False, True]
    assert target is not None
    assert not (2.0 <= target[0] <= 4.0 and 2.0 <= target[1] <= 4.0)  # outside the box
    # Without the fallback, nothing is left to explore.
    strict = SafeFMMPlanner(SafeFMMPlannerConfig(squeeze_m=0.0))
    assert Explorer(AgentConfig()).choose_target(occ, strict, xy, 0.0, obstacles) is None


def test_squeezed_distances_open_only_the_narrow_gap() -> None:
    _, obstacles = _walled_in()
    planner = SafeFMMPlanner()
    full = planner.distance_from(obstacles, SPEC, [3.0, 3.0])
    tight = planner.distance_from(obstacles, SPEC, [3.0, 3.0], squeeze=True)
    outside = SPEC.world_to_cell([4.5, 3.0])
    inside = SPEC.world_to_cell([3.5, 3.0])
    assert math.isinf(full[outside[0], outside[1]])
    assert math.isfinite(tight[outside[0], outside[1]])
    assert full[inside[0], inside[1]] == tight[inside[0], inside[1]]
    assert abs(full[inside[0], inside[1]] - 0.5) < 1e-9
    # A 5-cell gap stays closed even squeezed.
    obstacles[57:59, 80] = obstacles[62:64, 80] = True
    obstacles[59:62, 80] = False
    five = planner.distance_from(obstacles, SPEC, [3.0, 3.0], squeeze=True)
    assert math.isinf(five[outside[0], outside[1]])
