"""Scans and revisits: where to turn a full circle, and what to do when no frontier is left.

:class:`ScanScheduler` runs the initial look-around, starts a scan (a full turn,
verifying as it turns) where the gate opened but verification rejected, and,
once no frontier is reachable, revisits the most goal-like places seen and
scans there, then covers viewpoints: known-free places the camera has not
looked around from (``coverage_spacing_m`` apart, most relevant first), until
``max_coverage_places`` or the step budget, before giving up. It keeps its own record of the gate score at
each place (:meth:`ScanScheduler.note_view`), never the agent's trace.
"""

from __future__ import annotations

import enum
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from anyimagenav.errors import ConfigError
from anyimagenav.navigation._checks import check_positive
from anyimagenav.navigation.costmap import Costmap
from anyimagenav.navigation.events import Event, EventKind
from anyimagenav.planning.result import PlanResult

__all__ = ["ExploreConfig", "FallbackOutcome", "FallbackStatus", "ScanScheduler"]

# The look-around records its place again only after moving this far.
_SAME_PLACE_M = 0.3
# A closer look moves a remembered place at most this far toward what its view saw.
_MAX_CLOSER_M = 5.0


def _centre_depth(depth_m: NDArray[np.floating]) -> float:
    """Median valid depth of the central ninth of a depth image (0 when none is valid)."""
    d = np.asarray(depth_m)
    if d.ndim != 2 or d.shape[0] < 3 or d.shape[1] < 3:
        return 0.0
    h, w = d.shape
    c = d[h // 3 : h - h // 3, w // 3 : w - w // 3]
    c = c[np.isfinite(c) & (c > 0)]
    return float(np.median(c)) if c.size else 0.0


@dataclass(frozen=True, slots=True)
class ExploreConfig:
    """Look-around, scans, revisits and frontier handling."""

    look_around: bool = True
    """Turn a full circle before anything else, so the map and the relevance start 360 deg wide."""
    look_around_turns: int = 12
    """Turns of the initial look-around (12 x 30 deg = 360 deg)."""
    frontier_min_size_m: float = 0.5
    """Frontier segments shorter than this are ignored (sensor speckle)."""
    frontier_every_steps: int = 5
    """Re-extract and re-score frontiers every this many steps (sooner when the target is dropped)."""
    max_frontier_distance_m: float | None = 30.0
    """Geodesic distances to frontiers are marched this far at most (cost bound)."""
    frontier_reached_m: float = 0.5
    """A frontier (or a revisited place) counts as reached within this distance."""
    max_frontier_plan_failures: int = 3
    """Consecutive planning failures toward one frontier before it is blacklisted."""
    scan_on_gate: bool = True
    """When the gate opens but verification rejects, turn a full circle there (verifying
    as it turns): the goal may be beside or behind the agent."""
    scan_spacing_m: float = 1.5
    """No new scan within this distance of an earlier one."""
    scan_verify_every_steps: int = 2
    """While scanning, verify every this many steps regardless of the gate."""
    max_scans: int = 10
    """Scans per episode (the initial look-around included)."""
    max_revisits: int = 10
    """With no frontier left, revisit this many of the most goal-like places seen and scan there."""
    revisit_spacing_m: float = 0.75
    """Revisited places are at least this far from every earlier scan."""
    max_coverage_places: int = 40
    """With no frontier and no goal-like place left, go to this many known-free places
    no scan has looked around from (most relevant first) and scan there: a goal that
    was passed but not registered is looked at again from other places and headings.
    0 gives up as soon as the revisits are used."""
    coverage_spacing_m: float = 1.0
    """Spacing of the candidate places of the viewpoint coverage."""
    closer_look_m: float | None = 1.5
    """A goal-like place is revisited closer to what its view looked at: on the view's
    centre ray, this far from the surface there (the median depth of the view's
    central ninth), when that is nearer than where the agent stood. Registration of
    a noisy frame needs the camera closer to the goal camera than exploration
    passes: under the standard sensor noise, median inliers 42 at 0.3-0.8 m, 26 at
    0.8-1.3 m and 16 at 1.3-2 m (12 are needed). None revisits where the agent stood."""
    no_frontier_turns: int = 12
    """With no frontier left, turn in place this many steps before giving up (STOP)."""

    def __post_init__(self) -> None:
        if (
            min(
                self.look_around_turns,
                self.no_frontier_turns,
                self.max_scans,
                self.max_revisits,
                self.max_coverage_places,
            )
            < 0
        ):
            raise ConfigError("ExploreConfig: turn, scan and revisit counts must be >= 0")
        if self.scan_verify_every_steps < 1:
            raise ConfigError("ExploreConfig.scan_verify_every_steps must be >= 1")
        check_positive("ExploreConfig", "scan_spacing_m", self.scan_spacing_m, zero_ok=True)
        check_positive("ExploreConfig", "revisit_spacing_m", self.revisit_spacing_m, zero_ok=True)
        check_positive("ExploreConfig", "coverage_spacing_m", self.coverage_spacing_m)
        if self.closer_look_m is not None:
            check_positive("ExploreConfig", "closer_look_m", self.closer_look_m, zero_ok=True)
        if self.max_frontier_plan_failures < 1 or self.frontier_every_steps < 1:
            raise ConfigError(
                "ExploreConfig: max_frontier_plan_failures and frontier_every_steps must be >= 1"
            )
        check_positive(
            "ExploreConfig", "frontier_min_size_m", self.frontier_min_size_m, zero_ok=True
        )
        if self.max_frontier_distance_m is not None:
            check_positive("ExploreConfig", "max_frontier_distance_m", self.max_frontier_distance_m)
        check_positive("ExploreConfig", "frontier_reached_m", self.frontier_reached_m)


class FallbackStatus(enum.Enum):
    """What to do when no frontier is reachable (:meth:`ScanScheduler.no_frontier`)."""

    FOLLOW = "follow"
    """Follow ``plan`` to a revisited place."""
    SCAN = "scan"
    """A scan started at a revisited place: turn (one scan increment)."""
    TURN = "turn"
    """Turn in place and look again."""
    GIVE_UP = "give_up"
    """Nothing left to explore: STOP."""


@dataclass(frozen=True, slots=True, eq=False)
class FallbackOutcome:
    """The scheduler's answer when no frontier is reachable."""

    status: FallbackStatus
    """What to do."""
    plan: PlanResult | None = None
    """The plan for ``FOLLOW``."""
    target_xy: NDArray[np.float64] | None = None
    """The revisited place for ``FOLLOW``."""


class ScanScheduler:
    """Look-around turns, scans where the gate opened, revisits of goal-like places.

    Args:
        config: Scan and revisit settings.

    Example:
        >>> sched = ScanScheduler(ExploreConfig(look_around_turns=2))
        >>> [sched.look_around(np.zeros(2)) for _ in range(3)]
        [True, True, False]
    """

    def __init__(self, config: ExploreConfig | None = None) -> None:
        self.config = config if config is not None else ExploreConfig()
        self.reset()

    def reset(self) -> None:
        """New episode: the initial look-around (if configured) is pending."""
        ex = self.config
        self.turns_left = ex.look_around_turns if ex.look_around else 0
        """Turns left of the running scan."""
        self.scans: list[tuple[float, float]] = []
        """Places scanned (or given up as revisit targets)."""
        self.revisits = 0
        """Revisits started (goal-like places seen before)."""
        self.coverage_visits = 0
        """Viewpoint-coverage places started."""
        self._revisit: NDArray[np.float64] | None = None
        self._views: list[tuple[float, tuple[float, float]]] = []
        self._no_frontier_turns = 0

    @property
    def frontiers_exhausted(self) -> bool:
        """Whether the frontiers ran out at least once in this episode (a revisit or a
        viewpoint of the coverage was started)."""
        return self.revisits + self.coverage_visits > 0

    # ------------------------------------------------------------------ scans
    def note_view(
        self,
        xy: NDArray[np.float64],
        gate_score: float | None,
        yaw_rad: float | None = None,
        depth_m: NDArray[np.floating] | None = None,
    ) -> None:
        """Remember the gate score of the view at ``xy`` (revisits go to the best ones).

        Args:
            xy: (2,) where the agent stands.
            gate_score: The view's gate score (None: not scored, not remembered).
            yaw_rad: The camera's heading; with ``depth_m``, the place remembered is
                moved toward what the view looked at (``closer_look_m``).
            depth_m: (H, W) the view's depth in metres (0 or non-finite: invalid).
        """
        if gate_score is None:
            return
        place = (float(xy[0]), float(xy[1]))
        standoff = self.config.closer_look_m
        if standoff is not None and yaw_rad is not None and depth_m is not None:
            ahead = _centre_depth(depth_m) - standoff
            if ahead > 0.0:
                ahead = min(ahead, _MAX_CLOSER_M)
                place = (
                    place[0] + ahead * math.cos(yaw_rad),
                    place[1] + ahead * math.sin(yaw_rad),
                )
        self._views.append((float(gate_score), place))

    def look_around(self, xy: NDArray[np.float64]) -> bool:
        """One step of a running scan: True to turn once more, False when the scan is over."""
        if not self.scans or math.dist(self.scans[-1], (xy[0], xy[1])) > _SAME_PLACE_M:
            self.scans.append((float(xy[0]), float(xy[1])))
        if self.turns_left > 0:
            self.turns_left -= 1
            return True
        return False

    def start_scan(
        self, xy: NDArray[np.float64], why: str, notes: list[Event], *, revisit: bool = False
    ) -> bool:
        """Start a 360 degree scan here unless one was done nearby (bounded per episode)."""
        ex = self.config
        if not revisit and (not ex.scan_on_gate or len(self.scans) > ex.max_scans):
            return False
        spacing = ex.revisit_spacing_m if revisit else ex.scan_spacing_m
        if any(math.dist(p, (xy[0], xy[1])) < spacing for p in self.scans):
            return False
        self.scans.append((float(xy[0]), float(xy[1])))
        self.turns_left = ex.look_around_turns
        notes.append(Event(EventKind.SCAN_STARTED, f"scan started: {why}"))
        return True

    # ------------------------------------------------------------------ no frontier
    def frontier_found(self) -> None:
        """A frontier (or revisit) is being followed: the give-up count restarts."""
        self._no_frontier_turns = 0

    def no_frontier(
        self,
        xy: NDArray[np.float64],
        yaw_rad: float,
        costmap: Costmap,
        notes: list[Event],
        places: Callable[[], Sequence[tuple[float, tuple[float, float]]]] | None = None,
    ) -> FallbackOutcome:
        """No frontier is reachable: clear the blocked cells, revisit, cover, turn, or give up.

        Args:
            xy: (2,) where the agent stands.
            yaw_rad: Its heading.
            costmap: Plans to the revisited places.
            notes: Diagnostic events are appended here.
            places: Candidate viewpoints ``(relevance, (x, y))`` for the coverage,
                asked for only once the goal-like places are used up.
        """
        self._no_frontier_turns += 1
        notes.append(Event(EventKind.NO_FRONTIER, "no reachable frontier"))
        if costmap.blocked.clear():
            # nav2's "clear costmap" recovery: the cells marked after collisions may be
            # what cuts the agent off; forget them and re-plan next step.
            notes.append(Event(EventKind.BLOCKED_CLEARED, "cleared blocked cells"))
        revisit = self._revisit_step(xy, yaw_rad, costmap, notes, places)
        if revisit is not None:
            return revisit
        if self._no_frontier_turns > self.config.no_frontier_turns:
            return FallbackOutcome(FallbackStatus.GIVE_UP)
        return FallbackOutcome(FallbackStatus.TURN)

    def _next_place(
        self,
        xy: NDArray[np.float64],
        notes: list[Event],
        places: Callable[[], Sequence[tuple[float, tuple[float, float]]]] | None,
    ) -> NDArray[np.float64] | None:
        """The next revisit: a goal-like place seen before, else a coverage viewpoint."""
        ex = self.config
        if self.revisits < ex.max_revisits:
            place = self.best_unscanned_place()
            if place is not None:
                self.revisits += 1
                notes.append(
                    Event(
                        EventKind.REVISIT,
                        f"revisit {self.revisits}/{ex.max_revisits}: ({place[0]:.2f}, {place[1]:.2f})",
                    )
                )
                return place
        if places is None or self.coverage_visits >= ex.max_coverage_places:
            return None
        place = self.best_coverage_place(places(), xy)
        if place is None:
            return None
        self.coverage_visits += 1
        notes.append(
            Event(
                EventKind.REVISIT,
                f"viewpoint {self.coverage_visits}/{ex.max_coverage_places}: "
                f"({place[0]:.2f}, {place[1]:.2f})",
            )
        )
        return place

    def _revisit_step(
        self,
        xy: NDArray[np.float64],
        yaw: float,
        costmap: Costmap,
        notes: list[Event],
        places: Callable[[], Sequence[tuple[float, tuple[float, float]]]] | None = None,
    ) -> FallbackOutcome | None:
        """Go to the most goal-like unscanned place (or viewpoint) and scan there."""
        ex = self.config
        for _ in range(3):
            if self._revisit is None:
                self._revisit = self._next_place(xy, notes, places)
                if self._revisit is None:
                    return None
            target = self._revisit
            if float(np.hypot(*(target - xy))) <= ex.frontier_reached_m:
                self._revisit = None
                if self._scan_here(xy, notes):
                    return FallbackOutcome(FallbackStatus.SCAN)
                self._used_up(target)
                continue
            plan = costmap.plan(xy, yaw, target, notes)
            if plan is not None and plan.ok and plan.reached:
                self._revisit = None
                if self._scan_here(xy, notes):
                    return FallbackOutcome(FallbackStatus.SCAN)
                self._used_up(target)
                continue
            if plan is None or not plan.ok:
                self._used_up(target)  # give it up
                self._revisit = None
                continue
            self._no_frontier_turns = 0
            return FallbackOutcome(FallbackStatus.FOLLOW, plan, target)
        return None

    def _used_up(self, target: NDArray[np.float64]) -> None:
        # Reached without a scan (one was made near the agent already) or unreachable:
        # the place must not be chosen again, or every revisit goes to it.
        self.scans.append((float(target[0]), float(target[1])))

    def _scan_here(self, xy: NDArray[np.float64], notes: list[Event]) -> bool:
        if not self.start_scan(xy, "revisiting a goal-like place", notes, revisit=True):
            return False
        self.turns_left -= 1  # this step makes the scan's first turn
        return True

    def best_coverage_place(
        self, places: Sequence[tuple[float, tuple[float, float]]], xy: NDArray[np.float64]
    ) -> NDArray[np.float64] | None:
        """The most relevant candidate at least ``revisit_spacing_m`` from every scan
        (relevance rounded to 0.01; ties go to the nearest)."""
        spacing = self.config.revisit_spacing_m
        best: tuple[float, float, tuple[float, float]] | None = None
        for score, p in places:
            if any(math.dist(q, p) < spacing for q in self.scans):
                continue
            key = (round(float(score), 2), -math.dist(p, (xy[0], xy[1])))
            if best is None or key > best[:2]:
                best = (key[0], key[1], (float(p[0]), float(p[1])))
        return None if best is None else np.array(best[2], dtype=np.float64)

    def best_unscanned_place(self) -> NDArray[np.float64] | None:
        """The place of the highest gate score at least ``revisit_spacing_m`` from every scan."""
        spacing = self.config.revisit_spacing_m
        best: tuple[float, tuple[float, float]] | None = None
        for score, xy in self._views:
            if any(math.dist(p, xy) < spacing for p in self.scans):
                continue
            if best is None or score > best[0]:
                best = (score, xy)
        return None if best is None else np.array(best[1], dtype=np.float64)
