"""MapReset: the share of the driven path the map cuts off, and the reset it triggers."""

from __future__ import annotations

import numpy as np
import pytest

from anyimagenav.errors import ConfigError
from anyimagenav.mapping import GridSpec, OccupancyMap
from anyimagenav.navigation import (
    BlockedCells,
    Costmap,
    EventKind,
    MapReset,
    MapResetConfig,
)
from anyimagenav.planning.safe_fmm import SafeFMMPlanner, SafeFMMPlannerConfig

SPEC = GridSpec((-3.0, -3.0), 0.05, (120, 120))  # 6 m x 6 m around the origin


def _pocket_free() -> np.ndarray:
    """Free everywhere but a closed ring (radius 1.0-1.2 m) around the origin."""
    rows, cols = np.mgrid[0 : SPEC.rows, 0 : SPEC.cols]
    x = SPEC.origin_xy_m[0] + (cols + 0.5) * SPEC.cell_m
    y = SPEC.origin_xy_m[1] + (rows + 0.5) * SPEC.cell_m
    r = np.hypot(x, y)
    return np.asarray(~((r >= 1.0) & (r <= 1.2)))


def _drive(reset: MapReset, points: list[tuple[float, float]]) -> None:
    for p in points:
        reset.note_position(np.array(p))


def test_path_places_are_spaced() -> None:
    reset = MapReset(MapResetConfig(path_spacing_m=0.25))
    _drive(reset, [(0.0, 0.0), (0.1, 0.0), (0.2, 0.0), (0.3, 0.0), (float("nan"), 0.0)])
    assert reset.path == [(0.0, 0.0), (0.3, 0.0)]


def test_cut_off_share_counts_the_far_places_outside_the_robots_region() -> None:
    occ = OccupancyMap(spec=SPEC)
    reset = MapReset(MapResetConfig(min_distance_m=1.0))
    # Driven in from outside the ring: (-2.5 .. -1.5) outside, then (0, 0) inside.
    _drive(reset, [(-2.5, 0.0), (-2.0, 0.0), (-1.5, 0.0), (-0.5, 0.0), (0.0, 0.0)])
    free = _pocket_free()
    # Three places lie beyond 1 m of the robot at the origin, all outside the ring.
    assert reset.cut_off_share(free, occ, np.zeros(2)) == pytest.approx(1.0)
    # An open map: nothing is cut off.
    assert reset.cut_off_share(np.ones(SPEC.shape, bool), occ, np.zeros(2)) == 0.0
    # A gap in the ring: reachable again.
    gap = free.copy()
    gap[55:65, :] = True
    assert reset.cut_off_share(gap, occ, np.zeros(2)) == 0.0
    # The robot on a non-free cell within snap_radius_m of its region: that region.
    hug = free.copy()
    hug[58:62, 58:62] = False
    assert reset.cut_off_share(hug, occ, np.zeros(2)) == pytest.approx(1.0)
    # No free cell near the robot at all: the map holds it nowhere, fully cut off.
    assert reset.cut_off_share(np.zeros(SPEC.shape, bool), occ, np.zeros(2)) == 1.0
    # Two of four far places cut off: two beyond 0.5 m inside the ring, two outside.
    reset2 = MapReset(MapResetConfig(min_distance_m=0.5))
    _drive(reset2, [(-2.5, 0.0), (-2.0, 0.0), (0.7, 0.0), (-0.7, 0.0), (0.0, 0.0)])
    assert reset2.cut_off_share(free, occ, np.zeros(2)) == pytest.approx(0.5)


def _costmap() -> Costmap:
    occ = OccupancyMap(spec=SPEC)
    planner = SafeFMMPlanner(SafeFMMPlannerConfig())
    return Costmap(occ, BlockedCells(0.1, body_radius_m=0.18, cell_m=0.05), planner)


def test_reset_only_when_cut_off_and_at_most_max_resets() -> None:
    costmap = _costmap()
    reset = MapReset(MapResetConfig(max_resets=1))
    _drive(reset, [(-2.5, 0.0), (-2.0, 0.0), (-1.5, 0.0), (0.0, 0.0)])
    notes: list = []
    # The (empty) map connects everything: no reset.
    assert not reset.maybe_reset(costmap, np.zeros(2), notes) and reset.resets == 0
    # Cut off (the free grid is the ring's): reset once, then never again.
    free = _pocket_free()
    costmap.free_grid = lambda: free  # type: ignore[method-assign]
    costmap.blocked.add_collision(np.zeros(2), 0.0)
    assert reset.maybe_reset(costmap, np.zeros(2), notes)
    assert reset.resets == 1 and [e.kind for e in notes] == [EventKind.MAP_RESET]
    assert len(costmap.blocked) == 0  # collision marks belong to the old map
    assert reset.path == [(0.0, 0.0)]  # the old path was driven on the old map
    _drive(reset, [(-2.5, 0.0), (-2.0, 0.0)])
    assert not reset.maybe_reset(costmap, np.zeros(2), notes) and reset.resets == 1
    reset.reset()
    assert reset.resets == 0 and reset.path == []
    off = MapReset(MapResetConfig(max_resets=0))
    _drive(off, [(-2.5, 0.0), (0.0, 0.0)])
    assert not off.maybe_reset(costmap, np.zeros(2), notes)


def test_config_is_checked() -> None:
    with pytest.raises(ConfigError, match="max_resets"):
        MapResetConfig(max_resets=-1)
    with pytest.raises(ConfigError, match="cut_off_share"):
        MapResetConfig(cut_off_share=0.0)
    with pytest.raises(ConfigError, match="keep_radius_m"):
        MapResetConfig(keep_radius_m=float("nan"))
    with pytest.raises(ConfigError, match="path_spacing_m"):
        MapResetConfig(path_spacing_m=0.0)
