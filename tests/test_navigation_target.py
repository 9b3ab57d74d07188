"""Goal target placement on plain masks, and goal estimates from a localization."""

from __future__ import annotations

import math

import numpy as np
import pytest

from anyimagenav.errors import ConfigError
from anyimagenav.geometry import look_at
from anyimagenav.localization import LocalizationResult
from anyimagenav.mapping import GridSpec, OccupancyMap, OccupancyMapConfig
from anyimagenav.navigation import (
    BlockedCells,
    Costmap,
    EventKind,
    PlacementStatus,
    TargetPlacementConfig,
    distance_from_explored_m,
    goal_estimate,
    heading_of,
    place_target,
)
from anyimagenav.planning import SafeFMMPlanner

SPEC = GridSpec(origin_xy_m=(0.0, 0.0), cell_m=0.1, shape=(20, 20))


def wall_free() -> np.ndarray:
    free = np.ones(SPEC.shape, bool)
    free[:, 10:12] = False  # a wall at x in [1.0, 1.2)
    return free


def test_free_goal_is_kept() -> None:
    out = place_target(np.array([0.55, 0.55]), wall_free(), np.ones(SPEC.shape, bool), SPEC)
    assert out.status is PlacementStatus.FREE and out.snapped_m == 0.0
    np.testing.assert_array_equal(out.target_xy, [0.55, 0.55])


def test_goal_in_a_wall_snaps_with_a_margin() -> None:
    explored = np.ones(SPEC.shape, bool)
    goal = np.array([1.05, 1.05])
    out = place_target(goal, wall_free(), explored, SPEC)
    # Two cells of margin: the nearest kept cell is column 7 (x = 0.75), 0.3 m away
    # (the right side keeps columns 14.. at x >= 1.45, 0.4 m away).
    assert out.status is PlacementStatus.SNAPPED
    np.testing.assert_allclose(out.target_xy, [0.75, 1.05])
    assert out.snapped_m == pytest.approx(0.3)
    no_margin = place_target(
        goal, wall_free(), explored, SPEC, TargetPlacementConfig(margin_cells=0)
    )
    np.testing.assert_allclose(no_margin.target_xy, [0.95, 1.05])
    near = place_target(
        goal, wall_free(), explored, SPEC, TargetPlacementConfig(snap_radius_m=0.25)
    )
    assert near.status is PlacementStatus.NO_FREE_CELL and near.target_xy is None
    # Unseen cells are not a place to snap to.
    unseen = place_target(goal, wall_free(), np.zeros(SPEC.shape, bool), SPEC)
    assert unseen.status is PlacementStatus.NO_FREE_CELL


def test_goal_estimate_from_a_localization() -> None:
    occ = OccupancyMap(OccupancyMapConfig(cell_m=0.1), spec=SPEC)
    cm = Costmap(occ, BlockedCells(0.1, body_radius_m=0.18, cell_m=0.1), SafeFMMPlanner())
    pose = look_at([0.55, 0.55, 0.88], [0.55, 1.55, 0.88])  # facing +Y
    loc = LocalizationResult(accepted=True, reason="", goal_world_from_cam=pose)
    notes: list = []
    est = goal_estimate(loc, 0.4, 7, cm, notes)
    assert est is not None and not notes
    assert (est.s_conf, est.step, est.snapped_m) == (0.4, 7, 0.0)
    assert est.yaw_rad == pytest.approx(math.pi / 2)
    assert est.event(replaced=False).kind is EventKind.ESTIMATE_NEW
    assert est.event(replaced=True).kind is EventKind.ESTIMATE_REFINED
    assert goal_estimate(loc, 0.4, 7, cm, notes, refused=lambda xy: True) is None
    bad = pose.copy()
    bad[0, 3] = np.nan
    nan_loc = LocalizationResult(accepted=True, reason="", goal_world_from_cam=bad)
    assert goal_estimate(nan_loc, 0.4, 7, cm, notes) is None
    assert [e.kind for e in notes] == [EventKind.ESTIMATE_REJECTED] * 2


def test_a_refused_place_is_asked_of_the_snapped_target(monkeypatch: pytest.MonkeyPatch) -> None:
    """Arrival checks remember the target they stood on; a pose inside a wall snaps
    0.3 m out, beyond the 0.25 m refusal radius from the pose itself, so the refusal
    is asked of the snapped target (a wrong place in dev3 was re-accepted three times)."""
    occ = OccupancyMap(OccupancyMapConfig(cell_m=0.1), spec=SPEC)
    occ.explored[...] = True
    cm = Costmap(occ, BlockedCells(0.1, body_radius_m=0.18, cell_m=0.1), SafeFMMPlanner())

    def free_grid() -> np.ndarray:  # the wall at x in [1.0, 1.2) on whatever grid the map has
        free = np.ones(occ.spec.shape, bool)
        x0 = occ.spec.origin_xy_m[0]
        free[:, round((1.0 - x0) / 0.1) : round((1.2 - x0) / 0.1)] = False
        return free

    monkeypatch.setattr(cm, "free_grid", free_grid)
    pose = look_at([1.05, 1.05, 0.88], [1.05, 2.05, 0.88])  # inside the wall
    loc = LocalizationResult(accepted=True, reason="", goal_world_from_cam=pose)
    target = np.array([0.75, 1.05])  # where it snaps (test_goal_in_a_wall_snaps_with_a_margin)
    asked: list[np.ndarray] = []

    def refused(xy: np.ndarray) -> bool:
        asked.append(np.array(xy))
        return math.dist(xy, target) < 0.25

    notes: list = []
    assert goal_estimate(loc, 0.9, 5, cm, notes, refused=refused) is None
    np.testing.assert_allclose(asked[0], target)
    assert [e.kind for e in notes] == [EventKind.ESTIMATE_REJECTED]
    assert "failed the arrival check before" in notes[0].detail
    kept = goal_estimate(loc, 0.9, 5, cm, [], refused=lambda xy: math.dist(xy, (1.05, 1.05)) < 0.25)
    assert kept is not None and kept.snapped_m == pytest.approx(0.3)
    np.testing.assert_allclose(kept.target_xy, target)


def test_heading_of_a_vertical_camera() -> None:
    # Looking straight down with image right = world -Y: the heading is +X (yaw 0).
    pose = np.eye(4)
    pose[:3, 0] = [0.0, -1.0, 0.0]
    pose[:3, 2] = [0.0, 0.0, -1.0]
    pose[:3, 1] = np.cross(pose[:3, 2], pose[:3, 0])
    assert abs(heading_of(pose)) < 1e-12
    assert heading_of(look_at([0, 0, 1], [-1, 0, 1])) == pytest.approx(math.pi)


def test_config_validation() -> None:
    with pytest.raises(ConfigError, match="snap_radius_m"):
        TargetPlacementConfig(snap_radius_m=-1.0)
    with pytest.raises(ConfigError, match="margin_cells"):
        TargetPlacementConfig(margin_cells=-1)


def test_distance_from_explored_box() -> None:
    explored = np.zeros(SPEC.shape, bool)
    assert distance_from_explored_m(np.array([50.0, 50.0]), explored, SPEC) == 0.0  # no evidence
    explored[2:5, 3:6] = True  # x in [0.3, 0.6), y in [0.2, 0.5)
    assert distance_from_explored_m(np.array([0.4, 0.3]), explored, SPEC) == 0.0
    assert distance_from_explored_m(np.array([0.6, 0.9]), explored, SPEC) == pytest.approx(0.4)
    assert distance_from_explored_m(np.array([1.0, 0.8]), explored, SPEC) == pytest.approx(0.5)


@pytest.mark.parametrize("far_xy", [(1e4, 1e4), (1e30, 0.0), (0.5, 25.0)])
def test_a_confident_far_away_estimate_is_refused_not_a_crash(far_xy: tuple[float, float]) -> None:
    # Issue 14: a prediction placing the goal 10 km away (or at 1e30) used to grow the map
    # until MemoryError / ValueError, outside the fault isolation.
    occ = OccupancyMap(OccupancyMapConfig(cell_m=0.1), spec=SPEC)
    occ.explored[...] = False
    occ.explored[5:15, 5:15] = True
    cm = Costmap(occ, BlockedCells(0.1, body_radius_m=0.18, cell_m=0.1), SafeFMMPlanner())
    pose = look_at([far_xy[0], far_xy[1], 0.88], [far_xy[0], far_xy[1] + 1.0, 0.88])
    loc = LocalizationResult(accepted=True, reason="", goal_world_from_cam=pose)
    notes: list = []
    assert goal_estimate(loc, 0.99, 3, cm, notes) is None
    assert [e.kind for e in notes] == [EventKind.ESTIMATE_REJECTED]
    assert "from the explored area" in notes[0].detail
    assert occ.spec == SPEC  # the map did not grow
    # Within the allowed distance the estimate is kept (the map grows to hold it).
    near = look_at([2.5, 2.5, 0.88], [2.5, 3.5, 0.88])
    ok = goal_estimate(
        LocalizationResult(accepted=True, reason="", goal_world_from_cam=near), 0.9, 3, cm, []
    )
    assert ok is not None
    with pytest.raises(ConfigError, match="max_distance_from_explored_m"):
        TargetPlacementConfig(max_distance_from_explored_m=0.0)
