"""Stuck detection and bounded recovery (in the spirit of nav2's recoveries).

:class:`StuckMonitor` watches the forward commands and the displacement they
produced; when the last ones collided in a row or barely moved the agent it
is stuck, and :meth:`StuckMonitor.start_recovery` queues a manoeuvre (back
away, turn, step) built by the :class:`~anyimagenav.navigation.MotionAdapter`.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from anyimagenav.actions import AgentAction
from anyimagenav.errors import ConfigError
from anyimagenav.navigation._checks import check_positive
from anyimagenav.navigation.events import Event, EventKind
from anyimagenav.navigation.motion import MotionAdapter

__all__ = ["ForwardSample", "RecoveryStep", "StuckConfig", "StuckMonitor"]


@dataclass(frozen=True, slots=True)
class StuckConfig:
    """Stuck detection and bounded recovery (in the spirit of nav2's recoveries)."""

    window_steps: int = 6
    """Look at the last this many forward-moving commands."""
    min_displacement_m: float = 0.15
    """Stuck when they moved the agent less than this in total."""
    collisions_in_row: int = 3
    """Or when this many forward commands in a row collided."""
    blocked_radius_m: float = 0.1
    """Radius of the blocked disk marked in front of the agent after a collision."""
    max_recoveries: int = 8
    """Recoveries per episode before giving up (STOP, labelled stuck)."""
    turn_deg: float = 90.0
    """Recovery turn (rounded to whole discrete turns in discrete mode)."""
    back_away_m: float = 0.25
    """Continuous mode: back away this far before the turn (discrete mode cannot)."""

    def __post_init__(self) -> None:
        if self.window_steps < 2 or self.collisions_in_row < 1 or self.max_recoveries < 0:
            raise ConfigError(
                "StuckConfig: window_steps >= 2, collisions_in_row >= 1, max_recoveries >= 0"
            )
        for name in ("min_displacement_m", "blocked_radius_m", "turn_deg"):
            check_positive("StuckConfig", name, getattr(self, name))
        check_positive("StuckConfig", "back_away_m", self.back_away_m, zero_ok=True)


@dataclass(frozen=True, slots=True)
class ForwardSample:
    """What one forward command did."""

    displacement_m: float
    """How far the agent actually moved (2-D)."""
    commanded_m: float
    """Signed forward distance asked for (negative: backing away)."""
    collided: bool
    """Whether the move collided."""


@dataclass(frozen=True, slots=True)
class RecoveryStep:
    """What :meth:`StuckMonitor.step` decided."""

    action: AgentAction | None = None
    """The recovery action to execute (None: no recovery running)."""
    started: bool = False
    """A new recovery started this step (drop the exploration target that led here)."""
    give_up: bool = False
    """Stuck with every recovery used up: STOP."""


class StuckMonitor:
    """Counts forward progress and runs bounded recoveries.

    Args:
        config: Thresholds and the recovery manoeuvre.
        motion: Builds the manoeuvre in the configured action space.

    Example:
        >>> mon = StuckMonitor(StuckConfig(collisions_in_row=2), MotionAdapter())
        >>> for x in (0.0, 0.0, 0.0):
        ...     _ = mon.observe(np.array([x, 0.0]), 0.25, collided=True)
        >>> mon.is_stuck()
        True
    """

    def __init__(
        self, config: StuckConfig | None = None, motion: MotionAdapter | None = None
    ) -> None:
        self.config = config if config is not None else StuckConfig()
        self.motion = motion if motion is not None else MotionAdapter()
        self.reset()

    def reset(self) -> None:
        """New episode."""
        cfg = self.config
        self._history: deque[ForwardSample] = deque(
            maxlen=max(cfg.window_steps, cfg.collisions_in_row)
        )
        self._prev_xy: NDArray[np.float64] | None = None
        self._queue: deque[AgentAction] = deque()
        self.recoveries = 0
        """Recoveries started in this episode."""
        self.was_stuck = False
        """Whether a recovery was ever started in this episode."""

    def observe(
        self, xy: NDArray[np.float64], commanded_m: float | None, *, collided: bool
    ) -> ForwardSample | None:
        """Record the pose after the last command.

        Args:
            xy: (2,) position now.
            commanded_m: Signed forward distance the last command asked for, None when
                it did not drive (see :meth:`MotionAdapter.forward_command`).
            collided: Whether the last command collided.

        Returns:
            The forward sample recorded, or None (not a forward command, or the first pose).
        """
        sample = None
        if self._prev_xy is not None and commanded_m is not None:
            sample = ForwardSample(
                displacement_m=float(np.hypot(*(xy - self._prev_xy))),
                commanded_m=float(commanded_m),
                collided=bool(collided),
            )
            self._history.append(sample)
        self._prev_xy = np.array(xy, dtype=np.float64)
        return sample

    def is_stuck(self) -> bool:
        """The last ``collisions_in_row`` forward commands collided, or the last
        ``window_steps`` moved the agent less than ``min_displacement_m`` in total."""
        st = self.config
        hist = list(self._history)
        if len(hist) >= st.collisions_in_row and all(
            s.collided for s in hist[-st.collisions_in_row :]
        ):
            return True
        if len(hist) >= st.window_steps:
            recent = hist[-st.window_steps :]
            return sum(s.displacement_m for s in recent) < st.min_displacement_m
        return False

    @property
    def exhausted(self) -> bool:
        """Whether ``max_recoveries`` recoveries were used up."""
        return self.recoveries >= self.config.max_recoveries

    def start_recovery(self) -> int:
        """Queue the next recovery (turning left and right alternately); returns its number."""
        self.recoveries += 1
        self.was_stuck = True
        self._history.clear()
        left = self.recoveries % 2 == 1
        self._queue.extend(
            self.motion.recovery(
                self.config.turn_deg, left=left, back_away_m=self.config.back_away_m
            )
        )
        return self.recoveries

    def step(self, notes: list[Event], *, may_start: bool = True) -> RecoveryStep:
        """Continue a running recovery, or start one when stuck (and ``may_start``).

        Args:
            notes: Diagnostic events are appended here.
            may_start: Whether a new recovery may start now (not while turning in place
                on purpose: a scan or the final heading alignment).
        """
        action = self.next_action()
        if action is not None:
            return RecoveryStep(action)
        if not (may_start and self.is_stuck()):
            return RecoveryStep()
        if self.exhausted:
            notes.append(Event(EventKind.RECOVERIES_EXHAUSTED, "stuck: recoveries exhausted"))
            return RecoveryStep(give_up=True)
        n = self.start_recovery()
        notes.append(Event(EventKind.RECOVERY, f"stuck: recovery {n}/{self.config.max_recoveries}"))
        return RecoveryStep(self.next_action(), started=True)

    def next_action(self) -> AgentAction | None:
        """The next queued recovery action, or None when no recovery is running."""
        return self._queue.popleft() if self._queue else None

    def cancel(self) -> None:
        """Drop the rest of a running recovery (e.g. a goal estimate arrived)."""
        self._queue.clear()
