"""Frontier extraction: segments, filtering, waypoints, E, S and D on synthetic grids."""

from __future__ import annotations

import math

import numpy as np
import pytest

from anyimagenav.errors import ShapeError
from anyimagenav.mapping import (
    FrontierConfig,
    GridSpec,
    extract_frontiers,
    frontier_cells,
    heading_deviation_deg,
)
from anyimagenav.mapping.occupancy import traversable_from_obstacles

SPEC = GridSpec((0.0, 0.0), 0.05, (80, 80))


def room_open_to_the_right() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Explored box rows/cols 20..59, walls below, above and left, open on the right."""
    explored = np.zeros(SPEC.shape, bool)
    explored[20:60, 20:60] = True
    obst = np.zeros(SPEC.shape, bool)
    obst[19, 19:61] = obst[60, 19:61] = True
    obst[19:61, 19] = True
    explored |= obst
    trav = traversable_from_obstacles(obst, 0.18 / 0.05)
    return explored, trav, obst


def test_one_segment_on_the_open_side() -> None:
    explored, trav, _ = room_open_to_the_right()
    fr = extract_frontiers(explored, trav, SPEC)
    assert len(fr) == 1
    f = fr[0]
    assert set(f.cells_rc[:, 1].tolist()) == {59}  # the right edge only
    rows = f.cells_rc[:, 0]
    assert rows.min() == 24 and rows.max() == 55  # within 0.18 m of a wall cell edge: blocked
    assert f.waypoint_rc[1] == 59 and abs(f.waypoint_rc[0] - 39.5) <= 0.5
    assert trav[f.waypoint_rc] and explored[f.waypoint_rc]  # on the traversable, explored side
    np.testing.assert_allclose(f.waypoint_xy, SPEC.cell_to_world(f.waypoint_rc))
    # E by brute force: unexplored cells among those whose centres are within 1 m.
    cx, cy = f.waypoint_xy
    n_in = n_un = 0
    for r in range(80):
        for c in range(80):
            x, y = SPEC.cell_to_world([r, c])
            if (x - cx) ** 2 + (y - cy) ** 2 <= 1.0:
                n_in += 1
                n_un += not explored[r, c]
    assert f.info_gain == pytest.approx(n_un / n_in)
    assert 0.4 < f.info_gain < 0.6
    assert f.relevance == 0.0 and math.isnan(f.distance_m) and f.reachable


def test_relevance_and_distance_are_read_at_the_waypoint() -> None:
    explored, trav, _ = room_open_to_the_right()
    g = np.zeros(SPEC.shape)
    g[40, 57] = 0.8  # 2 cells from the waypoint: inside the 0.25 m disk
    g[40, 30] = 5.0  # far away: ignored
    dist = np.full(SPEC.shape, np.inf)
    dist[30:35, 59] = 3.0  # only rows 30-34 of the segment are reachable
    fr = extract_frontiers(explored, trav, SPEC, relevance=g, distance_field=dist)
    assert len(fr) == 1
    assert fr[0].waypoint_rc == (34, 59)  # the reachable cell nearest the centroid
    assert fr[0].distance_m == 3.0
    g2 = np.zeros(SPEC.shape)
    g2[fr[0].waypoint_rc[0], 57] = 0.8
    fr2 = extract_frontiers(explored, trav, SPEC, relevance=g2, distance_field=dist)
    assert fr2[0].relevance == pytest.approx(0.8)
    mean = extract_frontiers(
        explored,
        trav,
        SPEC,
        relevance=g2,
        distance_field=dist,
        config=FrontierConfig(relevance_stat="mean"),
    )
    assert 0 < mean[0].relevance < 0.8
    unreachable = extract_frontiers(
        explored, trav, SPEC, distance_field=np.full(SPEC.shape, np.inf)
    )
    assert not unreachable[0].reachable


def test_small_segments_are_filtered_and_empty_maps_give_no_frontier() -> None:
    explored = np.ones(SPEC.shape, bool)
    trav = np.ones(SPEC.shape, bool)
    assert extract_frontiers(explored, trav, SPEC) == []  # everything explored
    assert extract_frontiers(~explored, trav, SPEC) == []  # nothing explored
    explored[40, 40] = False  # a one-cell hole: 8 frontier cells < 10
    assert frontier_cells(explored, trav).sum() == 8
    assert extract_frontiers(explored, trav, SPEC) == []
    explored[10:13, 10:13] = False  # a 3x3 hole: 16 cells, kept
    fr = extract_frontiers(explored, trav, SPEC)
    assert len(fr) == 1 and fr[0].size_cells == 16
    # Unexplored but blocked space is not a frontier.
    trav[10:13, 10:13] = False
    assert extract_frontiers(explored, trav, SPEC) == []


def test_two_segments_in_label_order() -> None:
    explored = np.zeros(SPEC.shape, bool)
    explored[30:50, 10:70] = True
    obst = np.zeros(SPEC.shape, bool)
    obst[29, :] = obst[50, :] = True  # a corridor, open at both ends
    trav = ~obst
    fr = extract_frontiers(explored | obst, trav, SPEC)
    assert len(fr) == 2
    assert [f.waypoint_rc[1] for f in fr] == [10, 69]


def test_heading_deviation() -> None:
    a = heading_deviation_deg(
        [0.0, 0.0], 0.0, [[1.0, 0.0], [0.0, 1.0], [-1.0, 0.0], [0.0, -1.0], [1.0, 1.0], [0.0, 0.0]]
    )
    np.testing.assert_allclose(a, [0.0, 90.0, 180.0, 90.0, 45.0, 0.0])
    b = heading_deviation_deg([1.0, 1.0], math.pi / 2, np.array([[1.0, 3.0], [2.0, 1.0]]))
    np.testing.assert_allclose(b, [0.0, 90.0])
    assert heading_deviation_deg([0.0, 0.0], 0.0, []).shape == (0,)


def test_bad_inputs() -> None:
    explored, trav, _ = room_open_to_the_right()
    with pytest.raises(ShapeError, match="explored"):
        extract_frontiers(explored[:-1], trav, SPEC)
    with pytest.raises(ShapeError, match="traversable"):
        extract_frontiers(explored, trav.astype(int), SPEC)  # type: ignore[arg-type]
    with pytest.raises(ShapeError, match="relevance"):
        extract_frontiers(explored, trav, SPEC, relevance=np.zeros((3, 3)))
    with pytest.raises(ShapeError, match="distance_field"):
        extract_frontiers(explored, trav, SPEC, distance_field=np.full(SPEC.shape, np.nan))
