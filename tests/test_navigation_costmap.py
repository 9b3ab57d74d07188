"""The blocked-cell layer and the costmap, on a small free grid."""

from __future__ import annotations

import math

import numpy as np
import pytest

from anyimagenav.mapping import GridSpec, OccupancyMap, OccupancyMapConfig
from anyimagenav.navigation import BlockedCells, Costmap, EventKind, ForwardSample, disk_mask
from anyimagenav.planning import SafeFMMPlanner

SPEC = GridSpec(origin_xy_m=(0.0, 0.0), cell_m=0.1, shape=(20, 20))


def costmap(local_planner: object | None = None) -> Costmap:
    occ = OccupancyMap(OccupancyMapConfig(cell_m=0.1), spec=SPEC)
    blocked = BlockedCells(0.1, body_radius_m=0.18, cell_m=0.1)
    return Costmap(occ, blocked, SafeFMMPlanner(), local_planner)  # type: ignore[arg-type]


def test_disk_mask_counts_cell_centres() -> None:
    # Centre on a cell corner: the four cells around it have centres 0.0707 m away.
    assert int(disk_mask(SPEC, [(0.5, 0.5)], 0.1).sum()) == 4
    # Centre on a cell centre, radius just over one cell: the cross of five cells.
    assert int(disk_mask(SPEC, [(0.55, 0.55)], 0.1001).sum()) == 5
    assert int(disk_mask(SPEC, [(50.0, 50.0)], 0.1).sum()) == 0  # off the grid


def test_collision_marks_the_disk_ahead_or_behind() -> None:
    cells = BlockedCells(0.1, body_radius_m=0.18, cell_m=0.05)
    assert cells.add_collision(np.zeros(2), 0.0) == pytest.approx((0.28, 0.0))
    assert cells.add_collision(np.zeros(2), 0.0, backwards=True) == pytest.approx((-0.28, 0.0))
    assert cells.add_collision(np.array([1.0, 1.0]), math.pi / 2) == pytest.approx((1.0, 1.28))
    assert len(cells) == 3 and cells.clear() and not cells.clear()


def test_grids_and_forgetting() -> None:
    cm = costmap()
    here = np.array([0.55, 1.05])
    notes: list = []
    cm.begin_step(here, 0.0, ForwardSample(0.0, 0.25, collided=True), notes)
    assert [e.kind for e in notes] == [EventKind.COLLISION]
    (bx, by) = cm.blocked.centres[0]
    assert (bx, by) == pytest.approx((0.83, 1.05))
    obst = cm.obstacle_grid()
    rc = SPEC.world_to_cell(np.array([0.85, 1.05]))
    # Radius 0.1 m around x = 0.83: the cells centred at x = 0.75 and 0.85 (y = 1.05).
    assert obst[rc[0], rc[1]] and obst[rc[0], rc[1] - 1] and int(obst.sum()) == 2
    free = cm.free_grid()  # the body (0.18 m) plus the blocked radius is excluded
    assert int((~free).sum()) == int(disk_mask(SPEC, [(bx, by)], 0.28).sum())
    assert not cm.line_free(here, np.array([1.25, 1.05]))
    assert cm.line_free(here, np.array([0.55, 1.75]))
    # Standing on the mark (the body slid there): it was wrong and is forgotten.
    cm.begin_step(np.array([0.83, 1.05]))
    assert cm.obstacle_grid().sum() == 0 and len(cm.blocked) == 0
    # A non-collided move marks nothing.
    cm.begin_step(here, 0.0, ForwardSample(0.2, 0.25, collided=False), notes)
    assert len(cm.blocked) == 0


def test_plan_status_and_planner_errors() -> None:
    cm = costmap()
    cm.begin_step(np.array([0.5, 0.5]))
    res = cm.plan(np.array([0.5, 0.5]), 0.0, np.array([1.5, 0.5]), [])
    assert res is not None and res.ok and cm.last_plan_status == "ok"

    class Broken:
        def plan(self, *args: object) -> None:
            raise RuntimeError("planner crashed")

    cm = costmap(Broken())
    notes: list = []
    cm.begin_step(np.array([0.5, 0.5]))
    assert cm.plan(np.array([0.5, 0.5]), 0.0, np.array([1.5, 0.5]), notes) is None
    assert [e.kind for e in notes] == [EventKind.PLANNER_ERROR] and cm.last_plan_status is None
