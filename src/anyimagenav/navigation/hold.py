"""Holding still to average frames where a noisy view almost registered.

Under camera noise a goal view often fails to register although the camera looks at
the goal: the noise hides the low-contrast texture the weight-free registration
matches, and the PnP gate sees a few inliers short. Frames taken from the same place
carry independent noise over the same image, so a robot that stops and takes a few
more frames can average them (with :class:`~anyimagenav.localization.FrameDenoiser`
limited to frames taken from where the newest was, ``max_motion_m`` /
``max_motion_deg``) and divide the noise by ``sqrt(frames + 1)`` with nothing
misaligned, which a moving robot's frames never are. This is what burst
photography does; it costs steps, not geometry calls.

:class:`HoldScheduler` decides when: after a verification without an estimate was
rejected, from a place and heading where no hold was made yet, when the frame is
noisy, and, if the backend reports how many inliers its best rejected pose had
(``MultiViewPrediction.extras["inliers"]``, as the weight-free backend does), when
that was at least ``near_miss_inliers``. The last held frame is verified whatever
the cadence and the seen-view rule say (:meth:`HoldScheduler.verify_due`).

Only continuous actions can hold still (``MoveBy(0, 0)``); Habitat's discrete
action set has no no-op, so the scheduler never starts a hold there.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from anyimagenav.errors import ConfigError
from anyimagenav.geometry.transforms import wrap_angle
from anyimagenav.localization.verifier import VerificationResult
from anyimagenav.navigation._checks import check_positive
from anyimagenav.navigation.events import Event, EventKind

__all__ = ["HoldConfig", "HoldScheduler"]


@dataclass(frozen=True, slots=True)
class HoldConfig:
    """When and how long to hold still (:class:`HoldScheduler`)."""

    enabled: bool = True
    """Off: never hold."""
    frames: int = 3
    """Frames taken standing still after the one that almost registered (the average
    of ``frames + 1`` frames is verified; the denoiser must keep at least ``frames``
    previous frames)."""
    near_miss_inliers: int | None = 7
    """Hold only when the rejected registration's best pose had at least this many
    inliers, for backends that report them (``extras["inliers"]``); chance matches of
    an unrelated view reach about 6. None: hold after any rejection (backends that do
    not report inliers are treated so)."""
    after_frontiers: bool = True
    """Hold only once the frontiers have run out (the agent revisits goal-like places
    and covers viewpoints, :class:`~anyimagenav.navigation.scan.ScanScheduler`): while
    exploring, a hold costs steps at views that mostly do not show the goal and changes
    the path of episodes that would have succeeded; the episodes that explore
    everything without registering the goal are the ones that need it."""
    max_holds: int = 40
    """Holds per episode."""
    spacing_m: float = 0.25
    """No second hold within this distance ..."""
    spacing_deg: float = 20.0
    """... and this heading difference of an earlier one."""

    def __post_init__(self) -> None:
        if self.frames < 1 or self.max_holds < 0:
            raise ConfigError("HoldConfig: frames must be >= 1 and max_holds >= 0")
        if self.near_miss_inliers is not None and self.near_miss_inliers < 0:
            raise ConfigError("HoldConfig.near_miss_inliers must be >= 0 or None")
        check_positive("HoldConfig", "spacing_m", self.spacing_m, zero_ok=True)
        check_positive("HoldConfig", "spacing_deg", self.spacing_deg, zero_ok=True)


def reported_inliers(verification: VerificationResult | None) -> int | None:
    """The inlier count the backend reported for its goal registration, if any."""
    pred = None if verification is None else verification.prediction
    value = None if pred is None else pred.extras.get("inliers")
    if isinstance(value, (int, np.integer)) and not isinstance(value, bool):
        return int(value)
    return None


class HoldScheduler:
    """Starts and counts holds (see the module docstring).

    Args:
        config: When and how long.
        can_hold: Whether the action space can hold still (continuous actions).

    Example:
        >>> h = HoldScheduler(HoldConfig(frames=2, near_miss_inliers=None))
        >>> h.consider(np.zeros(2), 0.0, None, noisy=True, notes=[])
        True
        >>> [h.hold() for _ in range(3)], h.verify_due()
        ([True, True, False], True)
    """

    def __init__(self, config: HoldConfig | None = None, *, can_hold: bool = True) -> None:
        self.config = config if config is not None else HoldConfig()
        self.can_hold = bool(can_hold)
        self.reset()

    def reset(self) -> None:
        """New episode."""
        self.holds: list[tuple[float, float, float]] = []
        """Where holds were made: ``(x, y, yaw_rad)``."""
        self._left = 0
        self._due = False

    @property
    def holding(self) -> bool:
        """Whether a hold is running (frames still to take)."""
        return self._left > 0

    def consider(
        self,
        xy: NDArray[np.float64],
        yaw_rad: float,
        verification: VerificationResult | None,
        *,
        noisy: bool,
        notes: list[Event],
        frontiers_left: bool = False,
    ) -> bool:
        """After a rejected verification: start a hold here? (True: started).

        Args:
            xy: (2,) where the agent stands.
            yaw_rad: Its heading.
            verification: The rejected verification (its backend diagnostics).
            noisy: Whether the frame is noisy enough for averaging to help.
            notes: A ``HOLD_STARTED`` event is appended when a hold starts.
            frontiers_left: Whether the agent is still exploring frontiers (no hold
                then, with ``after_frontiers``).
        """
        cfg = self.config
        if not (cfg.enabled and self.can_hold and noisy) or self.holding:
            return False
        if cfg.after_frontiers and frontiers_left:
            return False
        if len(self.holds) >= cfg.max_holds:
            return False
        inliers = reported_inliers(verification)
        if cfg.near_miss_inliers is not None and inliers is not None:
            if inliers < cfg.near_miss_inliers:
                return False
        tol = math.radians(cfg.spacing_deg)
        for hx, hy, hyaw in self.holds:
            dyaw = abs(float(wrap_angle(yaw_rad - hyaw)))
            if math.hypot(xy[0] - hx, xy[1] - hy) < cfg.spacing_m and dyaw < tol:
                return False
        self.holds.append((float(xy[0]), float(xy[1]), float(yaw_rad)))
        self._left = cfg.frames
        seen = "" if inliers is None else f" ({inliers} inliers)"
        notes.append(
            Event(
                EventKind.HOLD_STARTED,
                f"holding still for {cfg.frames} frames: the view almost registered{seen}",
            )
        )
        return True

    def hold(self) -> bool:
        """One step of a running hold: True to stay still this step."""
        if self._left <= 0:
            return False
        self._left -= 1
        if self._left == 0:
            self._due = True
        return True

    def verify_due(self) -> bool:
        """Whether the hold just ended and its averaged frame must be verified (once)."""
        due, self._due = self._due, False
        return due

    def cancel(self) -> None:
        """Stop a running hold (e.g. an estimate arrived)."""
        self._left = 0
        self._due = False
