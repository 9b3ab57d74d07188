"""Typed diagnostic events: what the navigation components note for the trace.

An :class:`Event` is diagnostics only: a kind to filter on and a human-readable
detail. No decision is ever taken by reading events back; components return
typed outcomes for that.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass

__all__ = ["Event", "EventKind"]


class EventKind(enum.Enum):
    """What happened (the detail says the numbers)."""

    FEATURE_FAULT = "feature_fault"
    GEOMETRY_FAULT = "geometry_fault"
    GEOMETRY_TIMEOUT = "geometry_timeout"
    BUDGET_EXHAUSTED = "budget_exhausted"
    VERIFICATION_REJECTED = "verification_rejected"
    LOCALIZATION_REJECTED = "localization_rejected"
    SHORT_WINDOW_USED = "short_window_used"
    SHORT_WINDOW_FAILED = "short_window_failed"
    ESTIMATE_NEW = "estimate_new"
    ESTIMATE_REFINED = "estimate_refined"
    ESTIMATE_REJECTED = "estimate_rejected"
    ESTIMATE_SNAPPED = "estimate_snapped"
    ESTIMATE_DROPPED = "estimate_dropped"
    ARRIVAL_VIEW_MATCHED = "arrival_view_matched"
    ARRIVAL_CONFIRMED = "arrival_confirmed"
    ARRIVAL_CHECK_ERROR = "arrival_check_error"
    ARRIVAL_REJECTED = "arrival_rejected"
    HEADING_CORRECTED = "heading_corrected"
    SCAN_STARTED = "scan_started"
    HOLD_STARTED = "hold_started"
    BEST_ESTIMATE = "best_estimate"
    REVISIT = "revisit"
    COLLISION = "collision"
    RECOVERY = "recovery"
    RECOVERIES_EXHAUSTED = "recoveries_exhausted"
    NO_FRONTIER = "no_frontier"
    BLOCKED_CLEARED = "blocked_cleared"
    MAP_RESET = "map_reset"
    PLANNER_ERROR = "planner_error"
    STEP_BUDGET = "step_budget"


@dataclass(frozen=True, slots=True)
class Event:
    """One diagnostic note of a step."""

    kind: EventKind
    """What happened."""
    detail: str
    """A sentence for people (wording may change; never parse it)."""

    def __str__(self) -> str:
        return self.detail


def has_kind(events: list[Event], kind: EventKind) -> bool:
    """Whether ``events`` holds an event of ``kind``."""
    return any(e.kind is kind for e in events)
