"""draw_map: a north-up RGB picture of the map state."""

from __future__ import annotations

import numpy as np
import pytest

from anyimagenav.errors import ConfigError, ShapeError
from anyimagenav.mapping import Frontier, GridSpec, draw_map
from anyimagenav.mapping.topdown import PALETTE

SPEC = GridSpec((0.0, 0.0), 0.1, (20, 30))  # 3 m wide (x), 2 m tall (y)


def _frontier(r: int, c: int) -> Frontier:
    cells = np.array([[r, c], [r + 1, c], [r + 2, c]], np.int64)
    return Frontier(
        waypoint_xy=SPEC.cell_to_world([r + 1, c]),
        waypoint_rc=(r + 1, c),
        cells_rc=cells,
        centroid_xy=SPEC.cell_to_world([r + 1, c]),
        info_gain=0.5,
        relevance=0.0,
        distance_m=1.0,
    )


def test_layers_and_north_up() -> None:
    obst = np.zeros(SPEC.shape, bool)
    obst[19, 29] = True  # the cell at max x, max y: top-right of a north-up picture
    explored = np.zeros(SPEC.shape, bool)
    explored[:, :10] = True  # the western third
    img = draw_map(SPEC, obstacles=obst, explored=explored, scale=2)
    assert img.shape == (40, 60, 3) and img.dtype == np.uint8
    assert (img[0:2, 58:60] == PALETTE["obstacle"]).all()  # obstacle at the top right
    # Explored west is white (above the axes drawn in the bottom-left corner).
    assert (img[:10, :20] == 255).all()
    assert (img[:20, 30:40] == PALETTE["unknown"]).all()  # unexplored grey (above the axes)


def test_frontiers_path_agent_and_labels() -> None:
    fr = [_frontier(2, 5), _frontier(10, 20)]
    g = np.zeros(SPEC.shape)
    g[15, 25] = 1.0
    img = draw_map(
        SPEC,
        explored=np.ones(SPEC.shape, bool),
        relevance=g,
        frontiers=fr,
        scores=[0.2, 0.9],
        chosen=1,
        path_xy=[[0.5, 0.5], [2.0, 1.1]],
        agent_xy=[0.5, 0.5],
        agent_yaw_rad=0.0,
        target_xy=[2.5, 0.5],
        scale=3,
    )
    magenta = (img == PALETTE["chosen"]).all(axis=2)
    assert magenta.any()
    assert (img == PALETTE["agent"]).all(axis=2).any()  # agent
    assert (img == PALETTE["path"]).all(axis=2).any()  # path
    # The relevance cell (row 15 from the bottom, col 25) is tinted red.
    r = img.shape[0] - 1 - 15 * 3 - 1
    assert img[r, 25 * 3 + 1, 0] == 255 and img[r, 25 * 3 + 1, 2] < 100
    labelled = draw_map(SPEC, frontiers=fr, scores=[0.2, float("-inf")], label_scores=True, scale=4)
    plain = draw_map(SPEC, frontiers=fr, scores=[0.2, float("-inf")], scale=4)
    assert (labelled != plain).any()


def test_bad_inputs() -> None:
    with pytest.raises(ShapeError, match="obstacles"):
        draw_map(SPEC, obstacles=np.zeros((3, 3), bool))
    with pytest.raises(ShapeError, match="scores"):
        draw_map(SPEC, frontiers=[_frontier(2, 5)], scores=[0.1, 0.2])
    with pytest.raises(ConfigError):
        draw_map(SPEC, frontiers=[_frontier(2, 5)], chosen=3)
    with pytest.raises(ConfigError):
        draw_map(SPEC, scale=0)
