"""Explorer.viewpoint_places: the candidate places of the viewpoint coverage."""

from __future__ import annotations

import numpy as np

from anyimagenav.agent import AgentConfig
from anyimagenav.agent.explorer import Explorer
from anyimagenav.mapping import GridSpec, OccupancyMap, OccupancyMapConfig
from anyimagenav.navigation import ExploreConfig

SPEC = GridSpec(origin_xy_m=(0.0, 0.0), cell_m=0.1, shape=(40, 40))


def test_places_lie_on_known_free_cells_at_the_spacing() -> None:
    explorer = Explorer(AgentConfig(explore=ExploreConfig(coverage_spacing_m=1.0)))
    occ = OccupancyMap(OccupancyMapConfig(cell_m=0.1), spec=SPEC)
    assert explorer.viewpoint_places(occ, np.ones(SPEC.shape, bool)) == []  # nothing explored
    occ.mark_explored_disk(np.array([2.0, 2.0]), 1.2)
    free = np.ones(SPEC.shape, bool)
    free[:, 25:] = False  # x >= 2.5 m is not traversable
    places = explorer.viewpoint_places(occ, free)
    xy = np.array([p for _, p in places])
    assert len(places) > 0 and all(score == 0.0 for score, _ in places)  # no relevance yet
    # Lattice of 10 cells (1 m) offset by half a stride: cell centres at 0.55, 1.55, ...
    np.testing.assert_allclose(np.sort(np.unique(xy[:, 0])), [1.55])
    np.testing.assert_allclose(np.sort(np.unique(xy[:, 1])), [1.55, 2.55])
    assert np.all(np.hypot(xy[:, 0] - 2.0, xy[:, 1] - 2.0) <= 1.2)
