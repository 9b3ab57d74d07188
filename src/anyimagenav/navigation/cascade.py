"""The semantic-to-geometric cascade controller (paper Fig. 2, DESIGN.md section 1).

Each step :meth:`CascadeController.step` decides whether the geometry backend
runs (the relevance gate, cool-downs after rejections and faults, the scan
clock, the refinement period, the per-episode budget), runs the
:class:`~anyimagenav.localization.GeometryVerifier` on the short window
(Eq. 7-8) and, on acceptance, the
:class:`~anyimagenav.localization.LastMeterLocalizer` on the long window
(Eq. 9), with the short-window registration as an optional fallback. It
returns a :class:`CascadeOutcome`; the caller places the goal target and
offers it to the :class:`~anyimagenav.localization.PoseRefiner` (Eq. 10)
through :meth:`CascadeController.offer`.

:class:`GeometryGuard` is the fault isolation every backend call goes through:
exceptions, time-outs and malformed output become a ``None`` result, a counted
fault and a cool-down, never an exception.
"""

from __future__ import annotations

import enum
import logging
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import Generic, TypeVar

from anyimagenav.backends.base import GeometryView
from anyimagenav.errors import ConfigError
from anyimagenav.localization.keyframes import KeyframeMemory
from anyimagenav.localization.localizer import LastMeterLocalizer, LocalizationResult
from anyimagenav.localization.refiner import PoseRefiner
from anyimagenav.localization.verifier import GeometryVerifier, VerificationResult
from anyimagenav.navigation._checks import check_count, check_positive
from anyimagenav.navigation.events import Event, EventKind, has_kind

__all__ = [
    "CascadeConfig",
    "CascadeController",
    "CascadeOutcome",
    "CascadeStatus",
    "GeometryGuard",
]

_LOG = logging.getLogger(__name__)

COOLDOWN_CHEAP_STEPS = 1
"""``verify_cooldown_steps`` decided for a backend with cheap calls (verify every second step)."""
COOLDOWN_GATED_STEPS = 2
"""``verify_cooldown_steps`` decided for any other backend (and while undecided)."""
DEFAULT_CALL_BUDGET = 150
"""The call budget of a config not yet decided for a step budget, and the least one
decided: an episode of fewer than 375 steps keeps 150 calls."""
T = TypeVar("T")
E = TypeVar("E")


@dataclass(frozen=True, slots=True)
class CascadeConfig:
    """When the geometry backend is called (the gate exists to keep calls rare)."""

    verify_cooldown_steps: int | None = None
    """After a rejected verification, wait this many steps before verifying again.
    None: by the backend's cost (:meth:`CascadeConfig.for_backend`): 1 for a cheap
    backend, else 2."""
    fault_cooldown_steps: int = 5
    """After a backend fault (exception, timeout, non-finite output), wait this many steps."""
    refine_every_steps: int = 1
    """During the approach, re-evaluate S_conf every this many steps (paper: every step)."""
    max_geometry_calls: int | None = None
    """Hard budget of geometry-backend calls per episode (verification + localization,
    arrival checks included). None: ``geometry_calls_per_step`` times the agent's step
    budget, and at least ``DEFAULT_CALL_BUDGET`` (150) (:meth:`CascadeConfig.for_steps`):
    200 for ImageNav's 500 steps, 400 for Instance ImageNav's 1000, 150 for an episode
    of fewer than 375 steps and while undecided."""
    geometry_calls_per_step: float = 0.4
    """The budget per step of the episode when ``max_geometry_calls`` is None (above the
    150-call floor). A fixed 150 let a 1,000-step Instance ImageNav episode spend its
    calls by step 300 and drive the rest blind: development episodes came within 0.4 m
    of the goal, its photo in full view, after the last call. 0.4 instead of 0.3
    (session 14): +4 / -0 of the 240 noisy development episodes (continuous and
    discrete), no clean one reached the budget (docs/results.md)."""
    geometry_timeout_s: float | None = 10.0
    """A call that takes longer is treated as a fault and its result discarded
    (Python cannot pre-empt a running call; a robot should also bound it inside the backend)."""
    retry_after_steps: int = 8
    """A failed localization blocks retries at the same or lower S_conf; after this many
    steps (the window has changed) any confidence may retry."""
    short_window_fallback: bool = False
    """When the long window is rejected, try the verification's own registration.
    Off by default: measured with the weight-free backend, the long window's
    rejections were mostly right (the short window had registered a repeated
    texture 3 m away with high confidence)."""
    gate_always_open: bool | None = None
    """Ignore S_rel and verify whenever the cooldown allows. None: by the backend's
    cost (:meth:`CascadeConfig.for_backend`): open for a backend whose calls are
    cheap (``cheap_calls = True``, the weight-free one at ~20 ms), gated otherwise
    (a foundation model on a small GPU). False is the paper's gate."""

    seen_view_radius_m: float = 0.25
    """While searching, no verification when the newest frame was taken within this
    distance (and ``seen_view_yaw_deg``) of the newest frame of an earlier rejected
    verification: the view adds nothing, the call would be spent again (revisits and
    viewpoint coverage drive over places already looked from). 0 disables it."""
    seen_view_yaw_deg: float = 20.0
    """Heading tolerance of ``seen_view_radius_m``."""

    def __post_init__(self) -> None:
        if self.seen_view_radius_m < 0 or not 0 <= self.seen_view_yaw_deg <= 180:
            raise ConfigError(
                "CascadeConfig: seen_view_radius_m must be >= 0, seen_view_yaw_deg in [0, 180]"
            )
        for name in ("verify_cooldown_steps", "fault_cooldown_steps", "retry_after_steps"):
            value = getattr(self, name)
            if value is not None and value < 0:
                raise ConfigError(f"CascadeConfig.{name} must be >= 0")
        if self.refine_every_steps < 1:
            raise ConfigError("CascadeConfig.refine_every_steps must be >= 1")
        check_count(
            "CascadeConfig", "max_geometry_calls", self.max_geometry_calls, none_ok=True, minimum=0
        )
        check_positive("CascadeConfig", "geometry_calls_per_step", self.geometry_calls_per_step)
        if self.geometry_timeout_s is not None:
            check_positive("CascadeConfig", "geometry_timeout_s", self.geometry_timeout_s)

    def for_backend(self, backend: object) -> CascadeConfig:
        """This config with its backend-dependent settings (None) decided for ``backend``.

        A backend declares cheap calls with a class attribute ``cheap_calls = True``;
        then verifying every second step costs little and the relevance gate, a weak
        near/far signal with hand-crafted features, is not needed (measured in
        docs/results.md). Without the attribute the paper's gate is used.
        """
        cheap = bool(getattr(backend, "cheap_calls", False))
        return replace(
            self,
            gate_always_open=cheap if self.gate_always_open is None else self.gate_always_open,
            verify_cooldown_steps=(COOLDOWN_CHEAP_STEPS if cheap else COOLDOWN_GATED_STEPS)
            if self.verify_cooldown_steps is None
            else self.verify_cooldown_steps,
        )

    def for_steps(self, max_steps: int) -> CascadeConfig:
        """This config with ``max_geometry_calls`` decided for an episode of ``max_steps``
        (``geometry_calls_per_step`` times it, at least ``DEFAULT_CALL_BUDGET``; unchanged
        when set)."""
        if self.max_geometry_calls is not None:
            return self
        scaled = round(self.geometry_calls_per_step * max_steps)
        return replace(self, max_geometry_calls=max(DEFAULT_CALL_BUDGET, scaled))

    @property
    def call_budget(self) -> int:
        """``max_geometry_calls`` (``DEFAULT_CALL_BUDGET`` while undecided)."""
        if self.max_geometry_calls is None:
            return DEFAULT_CALL_BUDGET
        return self.max_geometry_calls

    @property
    def cooldown_steps(self) -> int:
        """``verify_cooldown_steps`` (``COOLDOWN_GATED_STEPS`` while undecided)."""
        if self.verify_cooldown_steps is None:
            return COOLDOWN_GATED_STEPS
        return self.verify_cooldown_steps


class GeometryGuard:
    """Fault isolation and the call budget for geometry-backend calls.

    Args:
        config: Budget, time-out and fault cool-down.
    """

    def __init__(self, config: CascadeConfig | None = None) -> None:
        self.config = config if config is not None else CascadeConfig()
        self.reset()

    def reset(self) -> None:
        """New episode."""
        self.calls = 0
        """Calls made (faulted ones included)."""
        self.faults = 0
        """Faults survived."""
        self.fault_until = -1
        """No call before this step (the fault cool-down)."""

    @property
    def exhausted(self) -> bool:
        """Whether the call budget (:attr:`CascadeConfig.call_budget`) was spent."""
        return self.calls >= self.config.call_budget

    def cooling_down(self, step: int) -> bool:
        """Whether ``step`` is inside a fault cool-down."""
        return step < self.fault_until

    def call(self, what: str, fn: Callable[[], T], step: int, notes: list[Event]) -> T | None:
        """Run ``fn`` once; None (and a noted, cooled-down fault) on an exception or a time-out."""
        timeout = self.config.geometry_timeout_s
        self.calls += 1
        t0 = time.perf_counter()
        try:
            out = fn()
        except Exception as exc:  # any backend fault is survived (logged, cooled down)
            self._fault(step, notes, Event(EventKind.GEOMETRY_FAULT, f"{what} fault: {exc!r}"))
            return None
        elapsed = time.perf_counter() - t0
        if timeout is not None and elapsed > timeout:
            msg = f"{what} timed out ({elapsed:.1f} s > {timeout} s); result discarded"
            self._fault(step, notes, Event(EventKind.GEOMETRY_TIMEOUT, msg))
            return None
        return out

    def _fault(self, step: int, notes: list[Event], event: Event) -> None:
        self.faults += 1
        notes.append(event)
        _LOG.warning("step %d: %s", step, event.detail)
        self.fault_until = step + self.config.fault_cooldown_steps + 1


class CascadeStatus(enum.Enum):
    """What one cascade step came to."""

    IDLE = "idle"
    """Nothing ran (gate closed, cool-down, short window not full, refinement not due)."""
    BUDGET_EXHAUSTED = "budget_exhausted"
    """The per-episode call budget is spent."""
    FAULT = "fault"
    """The verification call faulted (cooled down)."""
    REJECTED = "rejected"
    """Verification rejected the goal (Eq. 8: S_conf <= tau, or no pose)."""
    NOT_BETTER = "not_better"
    """Accepted, but the refiner wants no localization at this confidence (Eq. 10)."""
    LOCALIZATION_FAILED = "localization_failed"
    """The localizer rejected, or its call faulted."""
    LOCALIZED = "localized"
    """A goal pose (no ``place`` given): place its target and :meth:`CascadeController.offer` it."""
    REFUSED = "refused"
    """A goal pose that ``place`` refused (e.g. inside an obstacle); counted as a failure."""
    NOT_KEPT = "not_kept"
    """A placed estimate the refiner did not keep (not more confident than the best)."""
    NEW_ESTIMATE = "new_estimate"
    """A placed estimate to pursue (``estimate``), kept by the refiner (Eq. 10)."""


@dataclass(frozen=True, slots=True, eq=False)
class CascadeOutcome(Generic[E]):
    """The result of one cascade step."""

    status: CascadeStatus
    """What happened."""
    verification: VerificationResult | None = None
    """The verifier's result, when it ran and did not fault."""
    localization: LocalizationResult | None = None
    """The localizer's result (after the fallback), when it ran and did not fault."""
    verify_called: bool = False
    """Whether the verifier was called (faulted or not)."""
    localize_called: bool = False
    """Whether the localizer was called (faulted or not)."""
    estimate: E | None = None
    """The placed estimate to pursue, for ``NEW_ESTIMATE``."""

    @property
    def s_conf(self) -> float | None:
        """S_conf of the verification (None without one)."""
        return None if self.verification is None else self.verification.s_conf


class CascadeController(Generic[E]):
    """Gate -> verify (short window) -> localize (long window), with cool-downs and a budget.

    Args:
        config: Cool-downs, budget, fallback.
        verifier: Eq. 7-8 on the short window.
        localizer: Eq. 9 on the long window.
        refiner: Eq. 10; keeps the best-confidence estimate (of the caller's type ``E``).
        guard: Fault isolation shared with other callers of the backend.
        scan_verify_every_steps: While scanning, verify every this many steps regardless of the gate.
    """

    def __init__(
        self,
        config: CascadeConfig,
        verifier: GeometryVerifier,
        localizer: LastMeterLocalizer,
        refiner: PoseRefiner[E],
        guard: GeometryGuard,
        *,
        scan_verify_every_steps: int = 2,
    ) -> None:
        self.config = config
        self.verifier = verifier
        self.localizer = localizer
        self.refiner = refiner
        self.guard = guard
        self.scan_verify_every_steps = int(scan_verify_every_steps)
        self.reset()

    def reset(self) -> None:
        """New episode (the refiner and guard are reset by their owner)."""
        self._cooldown_until = -1
        self._last_scan_verify = -(10**9)
        self._last_failure_step = -(10**9)
        self._last_refine_step = -(10**9)
        self._rejected_views: list[tuple[float, float, float]] = []

    @staticmethod
    def _newest_view(memory: KeyframeMemory) -> tuple[float, float, float] | None:
        if len(memory) == 0:
            return None
        pose = memory.frames[-1].world_from_cam
        return float(pose[0, 3]), float(pose[1, 3]), math.atan2(pose[1, 2], pose[0, 2])

    def _remember_rejected(self, memory: KeyframeMemory) -> None:
        view = self._newest_view(memory)
        if view is not None and self.config.seen_view_radius_m > 0:
            self._rejected_views.append(view)

    def _seen_before(self, memory: KeyframeMemory) -> bool:
        """Whether the newest frame repeats the newest frame of a rejected verification."""
        cfg = self.config
        view = self._newest_view(memory)
        if view is None or cfg.seen_view_radius_m <= 0:
            return False
        x, y, yaw = view
        tol = math.radians(cfg.seen_view_yaw_deg)
        for vx, vy, vyaw in self._rejected_views:
            dyaw = abs((yaw - vyaw + math.pi) % (2 * math.pi) - math.pi)
            if math.hypot(x - vx, y - vy) <= cfg.seen_view_radius_m and dyaw <= tol:
                return True
        return False

    def restart_scan_clock(self, step: int) -> None:
        """A scan started at ``step``: its first verification is due ``scan_verify_every_steps`` later."""
        self._last_scan_verify = step

    def record_failure(self, s_conf: float, step: int) -> None:
        """A localization at ``s_conf`` failed (blocks retries at or below it for a while)."""
        self.refiner.record_failure(s_conf)
        self._last_failure_step = step

    def drop(self, s_conf: float) -> None:
        """The pursued estimate (of confidence ``s_conf``) was dropped."""
        self.refiner.reset()
        self.refiner.record_failure(s_conf)

    def offer(self, s_conf: float, estimate: E) -> bool:
        """Offer a placed estimate to the refiner; True when it becomes the one to pursue."""
        return self.refiner.update(s_conf, estimate)

    def step(
        self,
        step: int,
        memory: KeyframeMemory,
        goal: GeometryView,
        notes: list[Event],
        *,
        gate_open: bool,
        scanning: bool,
        has_estimate: bool,
        place: Callable[[LocalizationResult, float], E | None] | None = None,
        fresh_view: bool = False,
    ) -> CascadeOutcome[E]:
        """One cascade step.

        Args:
            step: The step index.
            memory: Keyframes (the short and long windows).
            goal: The goal view.
            notes: Diagnostic events are appended here.
            gate_open: Whether the relevance gate opened this step.
            scanning: Whether a scan (look-around) is running: verify on the scan clock.
            has_estimate: Whether an estimate is pursued: refine on the refinement clock.
            place: Turns an accepted localization and its S_conf into the caller's
                estimate (None: refused); with it, a localization ends as
                ``NEW_ESTIMATE``, ``REFUSED`` or ``NOT_KEPT`` instead of ``LOCALIZED``.
            fresh_view: The newest frame is a new image of a view verified before (the
                average of frames taken standing still): without an estimate, verify
                now, whatever the gate, the cadence and the seen-view rule say.
        """
        cfg = self.config
        idle: CascadeOutcome[E] = CascadeOutcome(CascadeStatus.IDLE)
        if self.guard.cooling_down(step) or len(memory) < memory.config.short_m:
            return idle
        if not has_estimate and not fresh_view:
            if scanning:
                # While scanning, verify every few steps whatever the gate says: the
                # scan exists because this place looked relevant.
                if step - self._last_scan_verify < self.scan_verify_every_steps:
                    return idle
                self._last_scan_verify = step
            elif not gate_open or step < self._cooldown_until:
                return idle
        elif has_estimate:
            if not self.refiner.config.enabled:
                return idle
            if step - self._last_refine_step < cfg.refine_every_steps:
                return idle
            self._last_refine_step = step
        if not has_estimate and not fresh_view and self._seen_before(memory):
            return idle
        if self.guard.exhausted:
            if not has_kind(notes, EventKind.BUDGET_EXHAUSTED):
                notes.append(Event(EventKind.BUDGET_EXHAUSTED, "geometry budget exhausted"))
            return CascadeOutcome(CascadeStatus.BUDGET_EXHAUSTED)
        window = memory.short()
        ver = self.guard.call(
            "verify", lambda: self.verifier.verify(window.frames, goal), step, notes
        )
        if ver is None:
            return CascadeOutcome(CascadeStatus.FAULT, verify_called=True)
        if not ver.accepted:
            notes.append(
                Event(EventKind.VERIFICATION_REJECTED, f"verification rejected: {ver.reason}")
            )
            if not has_estimate:
                self._cooldown_until = step + cfg.cooldown_steps + 1
                self._remember_rejected(memory)
            return CascadeOutcome(CascadeStatus.REJECTED, ver, verify_called=True)
        if step - self._last_failure_step >= cfg.retry_after_steps:
            self.refiner.clear_failures()
        if not self.refiner.offer(ver.s_conf):
            return CascadeOutcome(CascadeStatus.NOT_BETTER, ver, verify_called=True)
        if self.guard.exhausted:
            notes.append(Event(EventKind.BUDGET_EXHAUSTED, "geometry budget exhausted"))
            return CascadeOutcome(CascadeStatus.BUDGET_EXHAUSTED, ver, verify_called=True)
        long_win = memory.long()
        loc = self.guard.call(
            "localize", lambda: self.localizer.localize(long_win.frames, goal), step, notes
        )
        if loc is None:
            self.record_failure(ver.s_conf, step)
            return CascadeOutcome(
                CascadeStatus.LOCALIZATION_FAILED, ver, verify_called=True, localize_called=True
            )
        if not loc.accepted and cfg.short_window_fallback and ver.prediction is not None:
            # The long window can fail where the short one registered (e.g. far
            # keyframes add outliers); the verification's own registration is a
            # second opinion that costs no backend call.
            try:
                short_loc = self.localizer.localize_prediction(window.frames, ver.prediction)
            except Exception as exc:  # a malformed prediction: keep the first answer
                notes.append(
                    Event(
                        EventKind.SHORT_WINDOW_FAILED, f"short-window localization failed: {exc!r}"
                    )
                )
            else:
                if short_loc.accepted:
                    notes.append(
                        Event(
                            EventKind.SHORT_WINDOW_USED,
                            f"long window rejected ({loc.reason}); using the short window's registration",
                        )
                    )
                    loc = short_loc
        if not loc.accepted or loc.goal_world_from_cam is None:
            notes.append(
                Event(EventKind.LOCALIZATION_REJECTED, f"localization rejected: {loc.reason}")
            )
            self.record_failure(ver.s_conf, step)
            if not has_estimate:
                self._cooldown_until = step + cfg.cooldown_steps + 1
            return CascadeOutcome(
                CascadeStatus.LOCALIZATION_FAILED,
                ver,
                loc,
                verify_called=True,
                localize_called=True,
            )
        status, estimate = CascadeStatus.LOCALIZED, None
        if place is not None:
            estimate = place(loc, ver.s_conf)
            if estimate is None:
                self.record_failure(ver.s_conf, step)
                status = CascadeStatus.REFUSED
            elif not self.offer(ver.s_conf, estimate):
                status, estimate = CascadeStatus.NOT_KEPT, None
            else:
                status = CascadeStatus.NEW_ESTIMATE
        return CascadeOutcome(
            status, ver, loc, verify_called=True, localize_called=True, estimate=estimate
        )
