"""ScanScheduler: look-around, scan spacing and budget, revisits from its own view record."""

from __future__ import annotations

import math

import numpy as np

from anyimagenav.mapping import GridSpec, OccupancyMap, OccupancyMapConfig
from anyimagenav.navigation import (
    BlockedCells,
    Costmap,
    EventKind,
    ExploreConfig,
    FallbackStatus,
    ScanScheduler,
)
from anyimagenav.planning import SafeFMMPlanner

SPEC = GridSpec(origin_xy_m=(0.0, 0.0), cell_m=0.1, shape=(40, 40))


def costmap() -> Costmap:
    occ = OccupancyMap(OccupancyMapConfig(cell_m=0.1), spec=SPEC)
    return Costmap(occ, BlockedCells(0.1, body_radius_m=0.18, cell_m=0.1), SafeFMMPlanner())


def test_look_around_counts_turns_and_records_places() -> None:
    sched = ScanScheduler(ExploreConfig(look_around_turns=2))
    assert [sched.look_around(np.zeros(2)) for _ in range(3)] == [True, True, False]
    assert sched.scans == [(0.0, 0.0)]
    sched.look_around(np.array([0.4, 0.0]))  # moved more than 0.3 m: a new place
    assert sched.scans == [(0.0, 0.0), (0.4, 0.0)]
    assert ScanScheduler(ExploreConfig(look_around=False)).turns_left == 0


def test_scan_spacing_and_switch() -> None:
    sched = ScanScheduler(ExploreConfig(look_around_turns=12))
    notes: list = []
    assert sched.start_scan(np.zeros(2), "test", notes)
    assert sched.turns_left == 12 and [e.kind for e in notes] == [EventKind.SCAN_STARTED]
    assert not sched.start_scan(np.array([1.4, 0.0]), "test", notes)  # within 1.5 m
    assert sched.start_scan(np.array([1.6, 0.0]), "test", notes)
    off = ScanScheduler(ExploreConfig(scan_on_gate=False))
    assert not off.start_scan(np.zeros(2), "test", [])
    # A revisit scan ignores the switch and uses the revisit spacing (0.75 m).
    assert off.start_scan(np.zeros(2), "test", [], revisit=True)
    assert off.start_scan(np.array([0.8, 0.0]), "test", [], revisit=True)
    capped = ScanScheduler(ExploreConfig(max_scans=0))
    capped.scans.append((9.0, 9.0))
    assert not capped.start_scan(np.zeros(2), "test", [])


def test_best_unscanned_place_uses_the_noted_views() -> None:
    sched = ScanScheduler(ExploreConfig(revisit_spacing_m=0.75))
    sched.note_view(np.array([0.0, 0.0]), 0.9)  # will be scanned: excluded
    sched.note_view(np.array([2.0, 0.0]), 0.5)
    sched.note_view(np.array([3.0, 0.0]), 0.7)
    sched.note_view(np.array([4.0, 0.0]), 0.7)  # a tie keeps the first
    sched.note_view(np.array([5.0, 0.0]), None)  # no score (feature fault): ignored
    sched.scans.append((0.1, 0.0))
    np.testing.assert_array_equal(sched.best_unscanned_place(), [3.0, 0.0])
    sched.scans.append((3.2, 0.0))
    np.testing.assert_array_equal(sched.best_unscanned_place(), [4.0, 0.0])


def test_no_frontier_turns_then_gives_up() -> None:
    cm = costmap()
    sched = ScanScheduler(ExploreConfig(no_frontier_turns=2, max_revisits=0))
    cm.blocked.add_collision(np.array([1.0, 1.0]), 0.0)
    notes: list = []
    got = [sched.no_frontier(np.array([1.0, 1.0]), 0.0, cm, notes).status for _ in range(3)]
    assert got == [FallbackStatus.TURN, FallbackStatus.TURN, FallbackStatus.GIVE_UP]
    assert [e.kind for e in notes].count(EventKind.BLOCKED_CLEARED) == 1 and len(cm.blocked) == 0
    sched.frontier_found()
    assert sched.no_frontier(np.array([1.0, 1.0]), 0.0, cm, []).status is FallbackStatus.TURN


def test_revisit_scans_a_goal_like_place_or_drives_there() -> None:
    cm = costmap()
    sched = ScanScheduler(ExploreConfig(look_around_turns=12))
    sched.scans.append((0.5, 0.5))
    sched.note_view(np.array([1.5, 0.5]), 0.8)
    sched.note_view(np.array([3.0, 3.0]), 0.6)
    notes: list = []
    here = np.array([1.6, 0.5])  # within frontier_reached_m of the best place
    out = sched.no_frontier(here, 0.0, cm, notes)
    assert out.status is FallbackStatus.SCAN and sched.turns_left == 11
    assert [e.kind for e in notes][-2:] == [EventKind.REVISIT, EventKind.SCAN_STARTED]
    cm.begin_step(here)
    out = sched.no_frontier(here, 0.0, cm, notes)  # the next best place is far: drive there
    assert out.status is FallbackStatus.FOLLOW and out.plan is not None and out.plan.ok
    np.testing.assert_array_equal(out.target_xy, [3.0, 3.0])
    assert sched.revisits == 2


def test_best_coverage_place_ranks_relevance_then_distance() -> None:
    sched = ScanScheduler(ExploreConfig(revisit_spacing_m=0.75))
    sched.scans.append((0.0, 0.0))
    places = [
        (0.9, (0.2, 0.0)),  # scanned already: excluded
        (0.5, (3.0, 0.0)),
        (0.5, (1.5, 0.0)),  # same relevance, nearer
        (0.2, (1.0, 1.0)),
    ]
    here = np.array([0.0, 0.0])
    np.testing.assert_array_equal(sched.best_coverage_place(places, here), [1.5, 0.0])
    sched.scans.append((1.5, 0.0))
    np.testing.assert_array_equal(sched.best_coverage_place(places, here), [3.0, 0.0])
    assert sched.best_coverage_place([], here) is None


def test_coverage_follows_the_goal_like_places_before_giving_up() -> None:
    cm = costmap()
    sched = ScanScheduler(
        ExploreConfig(
            look_around_turns=12, max_revisits=0, max_coverage_places=1, no_frontier_turns=0
        )
    )
    here = np.array([1.0, 1.0])
    cm.begin_step(here)
    sched.scans.append((1.0, 1.0))
    asked: list[int] = []

    def places() -> list[tuple[float, tuple[float, float]]]:
        asked.append(1)
        return [(0.1, (1.2, 1.0)), (0.3, (3.0, 3.0))]

    notes: list = []
    out = sched.no_frontier(here, 0.0, cm, notes, places)
    assert out.status is FallbackStatus.FOLLOW and out.target_xy is not None
    np.testing.assert_array_equal(out.target_xy, [3.0, 3.0])
    assert sched.coverage_visits == 1 and EventKind.REVISIT in [e.kind for e in notes]
    # Arrived: the place is scanned; with the coverage budget used, the next call gives up.
    there = np.array([3.0, 3.0])
    assert sched.no_frontier(there, 0.0, cm, notes, places).status is FallbackStatus.SCAN
    assert sched.no_frontier(there, 0.0, cm, notes, places).status is FallbackStatus.GIVE_UP
    assert len(asked) == 1


def test_goal_like_places_are_revisited_closer_to_what_they_saw() -> None:
    sched = ScanScheduler(ExploreConfig(look_around=False))
    wall = np.full((30, 30), 4.0, np.float32)  # the view's centre sees a surface 4 m ahead
    wall[:10] = 0.0  # invalid depth outside the central ninth does not matter
    sched.note_view(np.array([1.0, 2.0]), 0.9, math.pi / 2, wall)
    np.testing.assert_allclose(sched.best_unscanned_place(), [1.0, 4.5], atol=1e-9)  # 1.5 m off
    # Nearer than the standoff, no depth, no heading, or switched off: where it stood.
    sched = ScanScheduler(ExploreConfig(look_around=False))
    sched.note_view(np.array([0.0, 0.0]), 0.9, 0.0, np.full((30, 30), 1.2, np.float32))
    np.testing.assert_array_equal(sched.best_unscanned_place(), [0.0, 0.0])
    for yaw, depth, cfg in (
        (0.0, np.zeros((30, 30), np.float32), ExploreConfig()),
        (None, wall, ExploreConfig()),
        (0.0, wall, ExploreConfig(closer_look_m=None)),
    ):
        sched = ScanScheduler(cfg)
        sched.note_view(np.array([0.0, 0.0]), 0.9, yaw, depth)
        np.testing.assert_array_equal(sched.best_unscanned_place(), [0.0, 0.0])
    # Far surfaces: at most 5 m closer.
    sched = ScanScheduler(ExploreConfig(look_around=False))
    sched.note_view(np.array([0.0, 0.0]), 0.9, 0.0, np.full((30, 30), 12.0, np.float32))
    np.testing.assert_allclose(sched.best_unscanned_place(), [5.0, 0.0], atol=1e-9)


def test_frontiers_exhausted_once_a_revisit_or_viewpoint_starts() -> None:
    sched = ScanScheduler(ExploreConfig(look_around=False))
    assert not sched.frontiers_exhausted
    sched.revisits = 1
    assert sched.frontiers_exhausted
    sched.reset()
    assert not sched.frontiers_exhausted
    sched.coverage_visits = 2
    assert sched.frontiers_exhausted


def test_a_place_reached_without_a_scan_is_not_revisited_again() -> None:
    """Reached, but a scan was made near the agent already: the place is used up (it
    used to be chosen again and again, spending every revisit on it in a few steps)."""
    cm = costmap()
    sched = ScanScheduler(ExploreConfig(look_around_turns=12, revisit_spacing_m=0.75))
    sched.scans.append((1.0, 0.5))  # an earlier scan beside the agent
    sched.note_view(np.array([1.9, 0.5]), 0.9)  # 0.9 m from that scan
    sched.note_view(np.array([3.0, 3.0]), 0.6)
    here = np.array([1.5, 0.5])  # within frontier_reached_m of the place, 0.5 m from the scan
    cm.begin_step(here)
    notes: list = []
    out = sched.no_frontier(here, 0.0, cm, notes)
    assert out.status is FallbackStatus.FOLLOW and out.target_xy is not None
    np.testing.assert_array_equal(out.target_xy, [3.0, 3.0])  # the next place, not the same
    assert sched.revisits == 2
    assert sched.best_unscanned_place() is not None  # (3, 3) still pending
    assert (1.9, 0.5) in sched.scans
