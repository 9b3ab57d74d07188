"""The arrival check: is the goal really where the agent is about to STOP?

Two confirmations before STOP (both beyond the paper, see docs/components/agent.md):

* photometric (:func:`~anyimagenav.geometry.view_agreement`): the current RGB-D
  frame, re-rendered from the *estimated* goal camera (its pose, and the goal
  photo's intrinsics), must match the goal photo (NCC of 64-pixel-wide
  band-passed grey images over the pixels the frame covers). It holds for any
  goal camera and either action space, because the frame is re-rendered from
  where the estimate says the photo was taken, not from where the robot happens
  to stop. Measured on the development split's scenes (2 cm / 0.5 deg or 20 cm /
  15 deg off the goal, agent or Instance goal cameras, 349 views; 240 views from
  other places): at the goal a 1st percentile of 0.86 clean and 0.65 with the
  standard sensor noise, elsewhere at most 0.34 (0.37 with noise). Every
  structured cell of a 4 x 4 grid must agree as well (``worst_cell_ncc``): a
  repeated wall texture matches overall, the photo's picture or doorway does not.
  And the frame must hold at least ``photometric_min_structure`` of the photo's
  band-passed structure that its camera can see from there
  (``structure_coverage_in_view``): an NCC over bare floor says nothing about the
  furniture the photo shows, and a robot camera narrower than the photo's cannot
  show all of it.
  It costs no backend call and runs on every arrival;
* geometric (one backend call, ``max_confirmations`` per episode): the short
  window, whose newest frame now looks along the estimated goal heading, is
  verified again and the goal localized from that prediction; it must register
  within ``confirm_tolerance_m`` of the agent.

:meth:`ArrivalCheck.check` returns an :class:`ArrivalResult`; a rejected target
is remembered, and a place that failed ``refuse_after_failures`` (2) checks refuses
later estimates there.
"""

from __future__ import annotations

import enum
import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from anyimagenav.backends.base import GeometryView
from anyimagenav.geometry.view_agreement import ViewAgreement, best_view_agreement
from anyimagenav.localization.keyframes import KeyframeMemory
from anyimagenav.localization.localizer import LastMeterLocalizer
from anyimagenav.localization.verifier import GeometryVerifier, VerificationResult
from anyimagenav.navigation.approach import ApproachConfig
from anyimagenav.navigation.cascade import GeometryGuard
from anyimagenav.navigation.events import Event, EventKind
from anyimagenav.types import CameraIntrinsics, Observation

__all__ = ["ArrivalCheck", "ArrivalResult", "ArrivalVerdict", "grey_grid", "photometric_match"]

# Same camera: focal lengths within this fraction of each other.
_SAME_FOCAL_REL = 0.02


class ArrivalVerdict(enum.Enum):
    """The arrival check's decision."""

    CONFIRMED = "confirmed"
    """The goal registers where the agent stands: STOP."""
    NOT_CHECKED = "not_checked"
    """No check (disabled, the per-episode limit, or the call budget): STOP."""
    UNCONFIRMED = "unconfirmed"
    """The check's backend call faulted: STOP, unconfirmed."""
    REJECTED = "rejected"
    """The goal is not here: drop the estimate (``reason``) and explore on."""


@dataclass(frozen=True, slots=True, eq=False)
class ArrivalResult:
    """What the arrival check found."""

    verdict: ArrivalVerdict
    """The decision."""
    reason: str = ""
    """Why, for ``REJECTED``."""
    ncc: float | None = None
    """The photometric score (None: not applicable or not run)."""
    coverage: float | None = None
    """Fraction of the goal photo the re-rendered frame covered (None: not run)."""
    cell_ncc: float | None = None
    """The photometric score's worst structured part (None: not applicable or not run)."""
    structure_coverage: float | None = None
    """Share of the goal photo's structure the re-rendered frame covered (None: not run)."""
    offset_m: float = math.inf
    """Where the goal registers, metres from the agent (inf: it did not)."""
    verification: VerificationResult | None = None
    """The re-verification, when it ran."""
    verify_called: bool = False
    """Whether the verifier was called (faulted or not)."""
    goal_world_from_cam: NDArray[np.float64] | None = None
    """(4, 4) the goal pose the confirming registration found (``CONFIRMED`` only)."""


def grey_grid(rgb: NDArray[np.uint8], n: int = 32) -> NDArray[np.float64] | None:
    """Zero-mean, unit-norm n x n block average of the grey image (None if flat or too small)."""
    h, w = rgb.shape[:2]
    if h < n or w < n:
        return None
    g = rgb.astype(np.float64).mean(axis=2)
    g = g[: h // n * n, : w // n * n].reshape(n, h // n, n, w // n).mean(axis=(1, 3))
    g -= g.mean()
    norm = float(np.linalg.norm(g))
    return g / norm if norm > 1e-9 else None


def photometric_match(
    current_rgb: NDArray[np.uint8],
    current_intrinsics: CameraIntrinsics,
    goal_rgb: NDArray[np.uint8],
    goal_intrinsics: CameraIntrinsics | None,
) -> float | None:
    """NCC of the current view and the goal photo on a 32 x 32 grey grid.

    Only when the two images come from the same camera (same size and focal
    length within 2 %): measured in the built-in scenes, views 2 cm / 0.5 deg
    off the goal score >= 0.96, 10 cm / 2 deg >= 0.6, unrelated views a median
    of 0.19. None when not applicable.
    """
    if goal_intrinsics is None or goal_rgb.shape != current_rgb.shape:
        return None
    if abs(goal_intrinsics.fx - current_intrinsics.fx) > _SAME_FOCAL_REL * current_intrinsics.fx:
        return None
    a, b = grey_grid(current_rgb), grey_grid(goal_rgb)
    if a is None or b is None:
        return None
    return float((a * b).sum())


def _photometric_failure(a: ViewAgreement, ap: ApproachConfig) -> str | None:
    """Why the re-rendered frame does not match the goal photo (None: it does)."""
    if a.structure_coverage_in_view < ap.photometric_min_structure:
        return (
            f"covers {a.structure_coverage_in_view:.2f} of the goal photo's structure "
            f"its camera can see from there (< {ap.photometric_min_structure}; "
            f"{a.structure_coverage:.2f} of all of it, {a.coverage:.2f} of its area)"
        )
    if a.ncc < ap.photometric_min_ncc:
        return f"matches the goal photo with NCC {a.ncc:.2f} < {ap.photometric_min_ncc}"
    if a.worst_cell_ncc < ap.photometric_min_cell_ncc:
        return (
            f"matches the goal photo overall (NCC {a.ncc:.2f}) but not in one of its "
            f"structured parts (NCC {a.worst_cell_ncc:.2f} < {ap.photometric_min_cell_ncc})"
        )
    corr = ap.photometric_min_chroma_corr
    if corr is not None and a.chroma_correlation < corr:
        return (
            f"matches the goal photo in grey (NCC {a.ncc:.2f}) but its colours are "
            f"arranged otherwise (correlation {a.chroma_correlation:.2f} < {corr})"
        )
    limit = ap.photometric_max_chroma
    if limit is not None and a.chroma_distance > limit:
        return (
            f"matches the goal photo in grey (NCC {a.ncc:.2f}) but not in colour "
            f"(chromaticity distance {a.chroma_distance:.3f} > {limit})"
        )
    return None


class ArrivalCheck:
    """Photometric and geometric confirmation before STOP.

    Args:
        config: Tolerances and limits (the arrival fields of :class:`ApproachConfig`).
        verifier: Re-verifies the short window.
        localizer: Localizes the goal from that verification's prediction.
        guard: Fault isolation and budget shared with the cascade.
        photometric: Whether the photometric check runs.
    """

    def __init__(
        self,
        config: ApproachConfig,
        verifier: GeometryVerifier,
        localizer: LastMeterLocalizer,
        guard: GeometryGuard,
        *,
        photometric: bool,
    ) -> None:
        self.config = config
        self.verifier = verifier
        self.localizer = localizer
        self.guard = guard
        self.photometric = bool(photometric)
        self.reset()

    def reset(self) -> None:
        """New episode."""
        self.checks = 0
        """Geometric checks (backend calls) made in this episode."""
        self.rejected_xy: list[tuple[float, float]] = []
        """Targets that failed a check."""

    def was_rejected_near(self, xy: NDArray[np.float64]) -> bool:
        """Whether ``xy`` lies within ``refuse_radius_m`` of at least
        ``refuse_after_failures`` targets that failed a check (the place is refused)."""
        near, needed = self.config.refuse_radius_m, self.config.refuse_after_failures
        return sum(math.dist(p, (xy[0], xy[1])) < near for p in self.rejected_xy) >= needed

    def check(
        self,
        target_xy: NDArray[np.float64],
        agent_xy: NDArray[np.float64],
        memory: KeyframeMemory | Sequence[Observation],
        goal: GeometryView,
        step: int,
        notes: list[Event],
        goal_world_from_cam: NDArray[np.float64] | None = None,
    ) -> ArrivalResult:
        """Check the arrival at ``target_xy``.

        Args:
            target_xy: (2,) the estimate's target (remembered when rejected).
            agent_xy: (2,) where the agent stands.
            memory: The keyframes (the newest frame is the current view; the short
                window is re-verified), or the short window itself (reference first,
                newest frame last).
            goal: The goal view.
            step: The step index.
            notes: Diagnostic events are appended here.
            goal_world_from_cam: (4, 4) the estimated goal camera pose; the
                photometric check needs it and the goal's intrinsics (skipped
                without either).
        """
        ap = self.config
        if not ap.confirm_on_arrival:
            return ArrivalResult(ArrivalVerdict.NOT_CHECKED)
        if isinstance(memory, KeyframeMemory):
            current, frames = memory.frames[-1], memory.short().frames
        else:
            current, frames = memory[-1], tuple(memory)
        ncc = coverage = cell_ncc = structure = None
        if (
            self.photometric
            and ap.photometric_min_ncc > -1.0
            and goal_world_from_cam is not None
            and goal.intrinsics is not None
        ):
            agreement = best_view_agreement(
                current.rgb,
                current.depth_m,
                current.intrinsics,
                current.world_from_cam,
                goal.rgb,
                goal.intrinsics,
                goal_world_from_cam,
                search_m=ap.photometric_search_m,
                search_deg=ap.photometric_search_deg,
                min_coverage=ap.photometric_min_coverage,
                accept=lambda a: _photometric_failure(a, ap) is None,
                free_space=ap.photometric_free_space,
            ).agreement
            coverage, structure = agreement.coverage, agreement.structure_coverage
            if coverage >= ap.photometric_min_coverage:
                ncc, cell_ncc = agreement.ncc, agreement.worst_cell_ncc
                why = _photometric_failure(agreement, ap)
                if why is not None:
                    return self._reject(
                        target_xy,
                        f"the view here, re-rendered from the estimated goal camera, {why}",
                        ncc=ncc,
                        coverage=coverage,
                        cell_ncc=cell_ncc,
                        structure_coverage=structure,
                    )
                notes.append(
                    Event(
                        EventKind.ARRIVAL_VIEW_MATCHED,
                        f"arrival view matches the goal photo (NCC {ncc:.2f}, worst part "
                        f"{cell_ncc:.2f}, colour distance {agreement.chroma_distance:.3f}, colour "
                        f"correlation {agreement.chroma_correlation:.2f}, "
                        f"coverage {coverage:.2f}, structure {structure:.2f})",
                    )
                )
        # The photometric check costs no backend call and runs on every arrival; the
        # geometric one is limited to max_confirmations per episode and by the budget.
        if self.checks >= ap.max_confirmations or self.guard.exhausted:
            return ArrivalResult(
                ArrivalVerdict.NOT_CHECKED,
                ncc=ncc,
                coverage=coverage,
                cell_ncc=cell_ncc,
                structure_coverage=structure,
            )
        self.checks += 1
        ver = self.guard.call("confirm", lambda: self.verifier.verify(frames, goal), step, notes)
        if ver is None:
            return ArrivalResult(
                ArrivalVerdict.UNCONFIRMED,
                ncc=ncc,
                coverage=coverage,
                cell_ncc=cell_ncc,
                structure_coverage=structure,
                verify_called=True,
            )
        offset = math.inf
        confirmed_pose: NDArray[np.float64] | None = None
        if ver.accepted and ver.prediction is not None:
            try:
                loc = self.localizer.localize_prediction(frames, ver.prediction)
            except Exception as exc:  # a malformed prediction: treat as unconfirmed
                notes.append(Event(EventKind.ARRIVAL_CHECK_ERROR, f"arrival check failed: {exc!r}"))
            else:
                if loc.goal_world_from_cam is not None:
                    confirmed_pose = loc.goal_world_from_cam
                    offset = float(np.hypot(*(loc.goal_world_from_cam[:2, 3] - agent_xy)))
        if offset <= ap.confirm_tolerance_m:
            notes.append(
                Event(
                    EventKind.ARRIVAL_CONFIRMED,
                    f"arrival confirmed: the goal registers {offset:.2f} m away",
                )
            )
            return ArrivalResult(
                ArrivalVerdict.CONFIRMED,
                ncc=ncc,
                coverage=coverage,
                cell_ncc=cell_ncc,
                structure_coverage=structure,
                offset_m=offset,
                verification=ver,
                verify_called=True,
                goal_world_from_cam=confirmed_pose,
            )
        why = ver.reason or f"the goal registers {offset:.2f} m away"
        return self._reject(
            target_xy,
            why,
            ncc=ncc,
            coverage=coverage,
            cell_ncc=cell_ncc,
            structure_coverage=structure,
            offset_m=offset,
            verification=ver,
        )

    def _reject(
        self,
        target_xy: NDArray[np.float64],
        why: str,
        *,
        ncc: float | None,
        coverage: float | None = None,
        cell_ncc: float | None = None,
        structure_coverage: float | None = None,
        offset_m: float = math.inf,
        verification: VerificationResult | None = None,
    ) -> ArrivalResult:
        self.rejected_xy.append((float(target_xy[0]), float(target_xy[1])))
        return ArrivalResult(
            ArrivalVerdict.REJECTED,
            reason=f"arrival check failed ({why})",
            ncc=ncc,
            coverage=coverage,
            cell_ncc=cell_ncc,
            structure_coverage=structure_coverage,
            offset_m=offset_m,
            verification=verification,
            verify_called=verification is not None,
        )
