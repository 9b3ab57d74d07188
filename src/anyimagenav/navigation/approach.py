"""The approach controller: drive onto a goal estimate, then turn to its heading.

Each step :meth:`ApproachController.step` returns an :class:`ApproachOutcome`:
an action while driving or aligning, ``ARRIVED`` when position and heading are
as good as the action space allows (the caller then runs the arrival check),
or ``GIVE_UP`` (too many steps, or the planner keeps failing) so the caller
drops the estimate.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from anyimagenav.actions import AgentAction
from anyimagenav.errors import ConfigError
from anyimagenav.geometry.transforms import wrap_angle
from anyimagenav.navigation._checks import check_count, check_positive
from anyimagenav.navigation.costmap import Costmap
from anyimagenav.navigation.events import Event
from anyimagenav.navigation.motion import MotionAdapter

__all__ = [
    "ApproachConfig",
    "ApproachController",
    "ApproachOutcome",
    "ApproachPhase",
    "ApproachStatus",
]


@dataclass(frozen=True, slots=True)
class ApproachConfig:
    """Driving onto the estimate, aligning the heading, and the arrival check before STOP."""

    direct_drive_m: float = 1.0
    """Within this distance and with a free straight line, drive straight at the estimate."""
    arrive_tolerance_m: float = 0.02
    """Continuous mode: close enough to the estimated position to turn to its yaw."""
    heading_tolerance_deg: float = 0.5
    """Continuous mode: close enough to the estimated yaw to STOP."""
    discrete_stop_m: float = 0.2
    """Discrete mode: stop approaching once no forward step gets closer and within this."""
    confirm_on_arrival: bool = True
    """Before STOP, check that the goal registers where the agent stands (one more call);
    if not, drop the estimate and explore on (see :class:`~anyimagenav.navigation.ArrivalCheck`)."""
    confirm_tolerance_m: float = 0.5
    """The arrival check passes when the goal registers within this of the agent."""
    refuse_radius_m: float = 0.25
    """A later estimate within this of a target that failed an arrival check is refused.
    Small on purpose: an estimate a few decimetres off fails the check, and a better
    one of the same place must not be refused with it; a repeat of a tiled texture or
    a look-alike place lies a tile or more away."""
    refuse_after_failures: int = 2
    """Arrival checks that must fail within ``refuse_radius_m`` of a place before later
    estimates there are refused. One failure is not proof: under sensor noise a right
    arrival fails the photometric check now and then (its 1st percentile at the goal is
    the threshold itself), and refusing the place after it turned every later, right
    estimate away (development and test episodes that came within 1-4 cm of the goal,
    failed one check and never stopped there). A wrong place fails again, at the cost
    of one more approach. 1: refused after the first failure."""
    photometric_min_ncc: float = 0.65
    """Before the geometric arrival check, the current RGB-D frame re-rendered from
    the estimated goal camera must match the goal photo with at least this NCC
    (:func:`~anyimagenav.geometry.view_agreement`; any goal camera, either action
    space); -1 disables it. Measured on the development split's scenes (band-passed
    grey, 349 views at the goal, 240 from other places): at the goal a 1st
    percentile of 0.86 clean and 0.65 with the standard sensor noise; elsewhere at
    most 0.34 clean and 0.37 with noise. Wrong registrations are not random views:
    one that matched a look-alike room corner scored 0.56, hence 0.65."""
    photometric_min_cell_ncc: float = 0.2
    """And no structured part of the goal photo may disagree: the re-rendered frame's
    :attr:`~anyimagenav.geometry.ViewAgreement.worst_cell_ncc` (4 x 4 cells where the
    photo has at least half its most structured cell's band-passed energy) must reach
    this. A wall of a repeated texture agrees overall with a photo of the same wall
    elsewhere; the photo's picture, shelf or doorway then disagrees in its cell.
    -1 disables it."""
    photometric_max_chroma: float | None = None
    """When set, the colours must agree too: the re-rendered frame's
    :attr:`~anyimagenav.geometry.ViewAgreement.chroma_distance` (log-chromaticity,
    exposure, white balance and a gamma / saturation gain factored out) must not
    exceed this. Off by default: on the development scenes' look-alike
    registrations that pass the NCC checks it catches 1 of 14 more at 0.15, and a
    goal photo whose gamma differs by 2.2 (a linear-light renderer) already scores
    up to 0.13 at the right place. Worth it (about 0.1) when the goal photos come
    from the robot's own camera."""
    photometric_min_chroma_corr: float | None = 0.85
    """And the colours must be arranged alike: the re-rendered frame's
    :attr:`~anyimagenav.geometry.ViewAgreement.chroma_correlation` (per-cell
    log-chromaticity; exposure, white balance, gamma and saturation drop out) must
    reach this (None: off; beyond the paper). Measured on every arrival check of the
    ``dev3`` split with a person's goal photos: 57 checks at the true place that pass
    the other tests score 0.96-1.00; the three wrong places (2.4-6.9 m off) that pass
    them in grey score 0.75-0.79, and ``dev4``'s look-alike accepted 4.6 m off (a plain
    purple wall where the photo has a pink striped one) 0.33. Photos whose colours
    barely vary are not judged (1.0)."""
    photometric_search_m: float = 0.1
    """When the estimated goal camera does not reach ``photometric_min_ncc``, the
    check also tries it moved by this much right / left / forward / back (with
    ``photometric_search_deg``; 26 neighbours) and keeps the best: an estimate a few
    centimetres off (sensor noise, drifting odometry) re-renders a shifted view, a
    wrong place stays unrelated. 0 with ``photometric_search_deg`` 0: no search."""
    photometric_search_deg: float = 3.0
    """Yaw step of that search, degrees."""
    photometric_free_space: bool = True
    """The photometric check leaves out the photo pixels whose ray crosses space the
    current frame saw hidden behind something nearer (a photo taken higher than the
    robot's camera sees table tops the frame saw edge-on, which the re-rendering would
    fill with the floor behind; :func:`~anyimagenav.geometry.view_agreement`'s
    ``free_space``). False saves most of the check's time (its cost is measured in
    docs/performance.md, session 17) and re-renders every pixel the warp reaches."""
    photometric_min_coverage: float = 0.25
    """The photometric check judges only when the re-rendered frame covers at least
    this fraction of the goal photo (a much wider goal camera, or depth out of range)."""
    photometric_min_structure: float = 0.25
    """When it judges, the re-rendered frame must also cover at least this share of the
    goal photo's structure that its camera can see from there
    (:attr:`~anyimagenav.geometry.ViewAgreement.structure_coverage_in_view`: the
    photo's band-passed energy on the covered pixels, over that inside the robot
    camera's field of view turned to the estimate), or the arrival fails: the robot
    stands where the estimate says the photo was taken, so at the right place its view
    holds what the photo shows, as far as its camera reaches. Measured on the
    development splits (185 arrival checks of the reference agent): at the goal at
    least 0.40 of the whole photo's structure (wide Instance goal cameras; 5th
    percentile 0.66 clean, 0.68 with the standard noise); the wrong arrival that passed
    the NCC checks with a third of the photo's area covered, all of it bare floor,
    covered 0.09 of it. Counting only what the robot's camera can see matters when it
    is narrower than the photo's (session 15: a 69 deg 4:3 robot camera at the right
    place covers 0.17 of a 90 deg square photo's structure, 0.4 of what it can see).
    0 disables it."""
    max_confirmations: int = 3
    """Geometric arrival checks (backend calls) per episode; after that only the
    photometric check (no backend call) guards STOP."""
    max_align_steps: int = 12
    """Heading-alignment steps before STOP regardless."""
    heading_correction_max_deg: float = 10.0
    """After a confirmed arrival, when the confirming registration (made from the goal
    position, facing the goal) puts the goal heading outside the heading tolerance but
    at most this far from the current heading, the agent turns to that heading once and
    stops there (the arrival was confirmed; no second check). The turn that aligned the
    heading drifts the odometry (wheel odometry errs by a few per cent of the angle
    turned); a larger disagreement is not drift, and is left alone. 0 switches it off;
    with discrete actions (half a turn of tolerance) it never applies."""
    max_approach_steps: int = 150
    """Approach steps toward one estimate before it is dropped (back to EXPLORE)."""
    max_plan_failures: int = 8
    """Consecutive planning failures toward the estimate before it is dropped (back to EXPLORE)."""
    max_recoveries: int | None = 3
    """Stuck recoveries (:class:`~anyimagenav.navigation.StuckMonitor`) started on the
    way to one estimate before it is dropped (back to EXPLORE): the robot keeps hitting
    something the map does not hold on the way to it or at it. A photo is taken where
    a camera stood, so a target the robot cannot reach after this many tries is more
    likely a wrong registration than a goal; without the limit the episode's
    recoveries run out there and it stops, labelled stuck. None: never dropped for it."""

    def __post_init__(self) -> None:
        for name in (
            "direct_drive_m",
            "arrive_tolerance_m",
            "heading_tolerance_deg",
            "discrete_stop_m",
        ):
            check_positive("ApproachConfig", name, getattr(self, name))
        check_positive("ApproachConfig", "confirm_tolerance_m", self.confirm_tolerance_m)
        check_positive("ApproachConfig", "refuse_radius_m", self.refuse_radius_m, zero_ok=True)
        check_count("ApproachConfig", "refuse_after_failures", self.refuse_after_failures)
        if not -1.0 <= self.photometric_min_ncc <= 1.0:
            raise ConfigError("ApproachConfig.photometric_min_ncc must be in [-1, 1]")
        if self.photometric_min_chroma_corr is not None and not (
            -1.0 <= self.photometric_min_chroma_corr <= 1.0
        ):
            raise ConfigError(
                "ApproachConfig.photometric_min_chroma_corr must be in [-1, 1] or None"
            )
        if self.photometric_max_chroma is not None and not self.photometric_max_chroma >= 0.0:
            raise ConfigError("ApproachConfig.photometric_max_chroma must be >= 0 or None")
        if not -1.0 <= self.photometric_min_cell_ncc <= 1.0:
            raise ConfigError("ApproachConfig.photometric_min_cell_ncc must be in [-1, 1]")
        for name in ("photometric_search_m", "photometric_search_deg"):
            check_positive("ApproachConfig", name, getattr(self, name), zero_ok=True)
        if not 0.0 <= self.photometric_min_coverage <= 1.0:
            raise ConfigError("ApproachConfig.photometric_min_coverage must be in [0, 1]")
        if not 0.0 <= self.photometric_min_structure <= 1.0:
            raise ConfigError("ApproachConfig.photometric_min_structure must be in [0, 1]")
        if self.max_confirmations < 0:
            raise ConfigError("ApproachConfig.max_confirmations must be >= 0")
        check_positive(
            "ApproachConfig", "heading_correction_max_deg", self.heading_correction_max_deg,
            zero_ok=True,
        )  # fmt: skip
        if self.max_align_steps < 1 or self.max_approach_steps < 1 or self.max_plan_failures < 1:
            raise ConfigError(
                "ApproachConfig: max_align_steps, max_approach_steps and max_plan_failures must be >= 1"
            )
        check_count("ApproachConfig", "max_recoveries", self.max_recoveries, none_ok=True)


class ApproachPhase(enum.Enum):
    """Which half of the approach a step ran."""

    DRIVE = "drive"
    """Driving onto the estimated position."""
    ALIGN = "align"
    """Turning to the estimated heading."""


class ApproachStatus(enum.Enum):
    """What the caller should do."""

    MOVING = "moving"
    """Execute ``action``."""
    ARRIVED = "arrived"
    """Position and heading reached: run the arrival check, then STOP."""
    GIVE_UP = "give_up"
    """Drop the estimate (``reason`` says why) and explore on."""


@dataclass(frozen=True, slots=True)
class ApproachOutcome:
    """One approach step."""

    status: ApproachStatus
    """What to do."""
    phase: ApproachPhase | None = None
    """The phase this step ran in (None: gave up before driving)."""
    action: AgentAction | None = None
    """The action for ``MOVING``."""
    reason: str = ""
    """Why, for ``GIVE_UP``."""


class ApproachController:
    """Drive onto an estimate (direct within ``direct_drive_m``, else the planner), then align.

    Args:
        config: Tolerances and limits.
        motion: Turns geometric requests into actions.

    Example:
        >>> from anyimagenav.navigation import MotionAdapter
        >>> ctl = ApproachController(ApproachConfig(), MotionAdapter())
        >>> ctl.align(0.0, 0.0).status
        <ApproachStatus.ARRIVED: 'arrived'>
    """

    def __init__(
        self, config: ApproachConfig | None = None, motion: MotionAdapter | None = None
    ) -> None:
        self.config = config if config is not None else ApproachConfig()
        self.motion = motion if motion is not None else MotionAdapter()
        self.reset()

    def reset(self) -> None:
        """New episode."""
        self.approach_steps = 0
        """Drive steps toward the current estimate."""
        self.align_steps = 0
        """Alignment steps so far."""
        self.plan_failures = 0
        """Consecutive planning failures toward the estimate."""
        self.recoveries = 0
        """Stuck recoveries started on the way to the current estimate."""
        self.heading_corrected = False
        """Whether the current estimate's confirmed heading was corrected (then the next
        arrival stops without another check)."""

    def new_estimate(self, *, replaced: bool, restart_alignment: bool) -> None:
        """A new (``replaced=False``) or refined estimate is pursued."""
        self.plan_failures = 0
        self.heading_corrected = False
        if not replaced:
            self.approach_steps = 0
            self.recoveries = 0
        if restart_alignment:
            self.align_steps = 0

    def note_recovery(self) -> None:
        """A stuck recovery started while this estimate was pursued (counted against
        ``max_recoveries``; the next :meth:`step` gives up when they are used up)."""
        self.recoveries += 1

    def step(
        self,
        xy: NDArray[np.float64],
        yaw_rad: float,
        target_xy: NDArray[np.float64],
        goal_yaw_rad: float,
        costmap: Costmap,
        notes: list[Event],
        *,
        aligning: bool,
    ) -> ApproachOutcome:
        """One step toward ``target_xy`` (driving) or ``goal_yaw_rad`` (``aligning``).

        Args:
            xy: (2,) agent position; yaw_rad: its heading.
            target_xy: (2,) where to stand; goal_yaw_rad: the heading to end with.
            costmap: Free space and the local planner.
            notes: Diagnostic events are appended here.
            aligning: Whether the drive phase is over.
        """
        if not aligning:
            drive = self._drive(xy, yaw_rad, target_xy, costmap, notes)
            if drive is not None:
                return drive
            self.align_steps = 0
        return self.align(yaw_rad, goal_yaw_rad)

    def _drive(
        self,
        xy: NDArray[np.float64],
        yaw: float,
        target: NDArray[np.float64],
        costmap: Costmap,
        notes: list[Event],
    ) -> ApproachOutcome | None:
        cfg, motion = self.config, self.motion
        if cfg.max_recoveries is not None and self.recoveries >= cfg.max_recoveries:
            return ApproachOutcome(
                ApproachStatus.GIVE_UP,
                reason=f"stuck {self.recoveries} times on the way (not traversable)",
            )
        delta = target - xy
        dist = float(np.hypot(*delta))
        self.approach_steps += 1
        if self.approach_steps > cfg.max_approach_steps:
            return ApproachOutcome(
                ApproachStatus.GIVE_UP, reason=f"not reached in {cfg.max_approach_steps} steps"
            )
        if motion.reached(
            dist,
            xy,
            yaw,
            target,
            tolerance_m=cfg.arrive_tolerance_m,
            discrete_stop_m=cfg.discrete_stop_m,
        ):
            return None
        bearing_err = float(wrap_angle(math.atan2(float(delta[1]), float(delta[0])) - yaw))
        drive = ApproachPhase.DRIVE
        if dist <= cfg.direct_drive_m and costmap.line_free(xy, target):
            return ApproachOutcome(
                ApproachStatus.MOVING, drive, motion.drive_direct(dist, bearing_err)
            )
        plan = costmap.plan(xy, yaw, target, notes)
        if plan is None or not plan.ok:
            self.plan_failures += 1
            if self.plan_failures >= cfg.max_plan_failures:
                return ApproachOutcome(
                    ApproachStatus.GIVE_UP, drive, reason="unreachable (planner failed repeatedly)"
                )
            return ApproachOutcome(ApproachStatus.MOVING, drive, motion.turn_step())
        self.plan_failures = 0
        if plan.reached:
            # The planner's goal region is coarse; drive straight when we can.
            return ApproachOutcome(
                ApproachStatus.MOVING, drive, motion.drive_direct(dist, bearing_err)
            )
        return ApproachOutcome(ApproachStatus.MOVING, drive, motion.follow(plan, xy, yaw))

    def heading_correction(self, yaw_rad: float, confirmed_yaw_rad: float) -> bool:
        """Whether to turn once more after a confirmed arrival (``heading_correction_max_deg``).

        Args:
            yaw_rad: The agent's heading now.
            confirmed_yaw_rad: The goal heading the confirming registration found.

        Returns:
            True when the heading is off by more than the mode's tolerance and at most
            ``heading_correction_max_deg``, and this estimate was not corrected yet;
            the alignment then starts over and :attr:`heading_corrected` is set.
        """
        err = float(wrap_angle(confirmed_yaw_rad - yaw_rad))
        if self.heading_corrected or abs(err) > math.radians(
            self.config.heading_correction_max_deg
        ):
            return False
        if self.motion.heading_aligned(err, self.config.heading_tolerance_deg):
            return False
        self.heading_corrected = True
        self.align_steps = 0
        return True

    def align(self, yaw_rad: float, goal_yaw_rad: float) -> ApproachOutcome:
        """One heading-alignment step (``ARRIVED`` once aligned or out of steps)."""
        err = float(wrap_angle(goal_yaw_rad - yaw_rad))
        self.align_steps += 1
        if (
            self.motion.heading_aligned(err, self.config.heading_tolerance_deg)
            or self.align_steps > self.config.max_align_steps
        ):
            return ApproachOutcome(ApproachStatus.ARRIVED, ApproachPhase.ALIGN)
        return ApproachOutcome(
            ApproachStatus.MOVING, ApproachPhase.ALIGN, self.motion.turn_toward(err)
        )
