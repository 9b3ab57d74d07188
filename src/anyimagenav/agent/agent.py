"""The reference agent: the paper's semantic-to-geometric cascade (Fig. 2), composed.

Each :meth:`AnyImageNavAgent.act` perceives (occupancy map, features, relevance map
Eq. 1-4, gate), runs the :class:`~anyimagenav.navigation.CascadeController` (Eq. 7-10)
and hands the step to the component of its mode::

    LOOK_AROUND    ScanScheduler.look_around          (then EXPLORE)
    EXPLORE        frontiers (Eq. 5) + ScanScheduler  (revisits, give up)
    APPROACH       ApproachController (Eq. 6 planner, direct drive)
    ALIGN_HEADING  ApproachController.align, then ArrivalCheck -> STOP
    (any moving)   StuckMonitor recoveries

Components return typed outcomes; the agent only switches modes. Backend faults are
counted, noted in :attr:`AnyImageNavAgent.trace` (diagnostics only) and survived.
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Mapping
from typing import Any

import numpy as np
from numpy.typing import NDArray

from anyimagenav.actions import AgentAction, DiscreteAction
from anyimagenav.agent.components import build_parts, resolve_backends
from anyimagenav.agent.config import AgentConfig
from anyimagenav.agent.outcomes import GoalEstimate, StopReason, as_observation, heading_of
from anyimagenav.agent.trace import NavState, StepRecord
from anyimagenav.backends.base import FeatureBackend, GeometryBackend, GeometryView
from anyimagenav.errors import ConfigError
from anyimagenav.localization.localizer import LocalizationResult
from anyimagenav.mapping.relevance import RelevanceMap
from anyimagenav.navigation import (
    ApproachPhase,
    ApproachStatus,
    ArrivalVerdict,
    CascadeStatus,
    Event,
    EventKind,
    FallbackStatus,
    goal_estimate,
)
from anyimagenav.types import CameraIntrinsics, Observation

__all__ = ["AnyImageNavAgent", "GoalEstimate"]

_LOG = logging.getLogger(__name__)
Vec = NDArray[np.float64]
_Mode = Callable[[Vec, float, StepRecord], AgentAction | None]
_NO_GOAL = GeometryView(rgb=np.zeros((1, 1, 3), np.uint8))
_PHASE_STATE = {ApproachPhase.DRIVE: NavState.APPROACH, ApproachPhase.ALIGN: NavState.ALIGN_HEADING}
_STOP_FOR = {
    ArrivalVerdict.CONFIRMED: StopReason.ALIGNED,
    ArrivalVerdict.NOT_CHECKED: StopReason.ALIGNED,
    ArrivalVerdict.UNCONFIRMED: StopReason.ALIGNED_UNCONFIRMED,
}


class AnyImageNavAgent:
    """Image-goal navigation agent with habitat-lab's ``reset()`` / ``act(obs)`` shape.

    Args:
        config: The whole configuration (paper defaults).
        feature_backend: A feature backend instance; built from
            ``config.backends.feature`` by registry key when None.
        geometry_backend: A geometry backend instance; built from
            ``config.backends.geometry`` when None.

    Example:
        >>> agent = AnyImageNavAgent(AgentConfig())               # doctest: +SKIP
        >>> agent.reset(goal_rgb, goal_intrinsics)               # doctest: +SKIP
        >>> action = agent.act(observation)                      # doctest: +SKIP
    """

    def __init__(
        self,
        config: AgentConfig | None = None,
        *,
        feature_backend: FeatureBackend | None = None,
        geometry_backend: GeometryBackend | None = None,
    ) -> None:
        self.config = cfg = config if config is not None else AgentConfig()
        if not isinstance(cfg, AgentConfig):
            raise ConfigError(f"config must be an AgentConfig, got {type(cfg).__name__}")
        self.feature_backend, self.geometry_backend = resolve_backends(
            cfg, feature_backend, geometry_backend
        )
        p = build_parts(cfg, self.geometry_backend)
        self.verifier, self.localizer, self.refiner = p.verifier, p.localizer, p.refiner
        self.planner, self.local_planner, self.memory = p.planner, p.local_planner, p.memory
        self.occupancy, self.explorer, self.motion = p.occupancy, p.explorer, p.motion
        self.guard, self.cascade, self.costmap = p.guard, p.cascade, p.costmap
        self.approach, self.arrival, self.stuck = p.approach, p.arrival, p.stuck
        self.scans, self.denoiser, self.holds = p.scans, p.denoiser, p.holds
        self.evidence = p.evidence
        self.scan_matcher = p.scan_matcher
        self.map_reset = p.map_reset
        self._modes: dict[NavState, _Mode] = {
            NavState.LOOK_AROUND: self._look_around,
            NavState.EXPLORE: lambda xy, yaw, rec: None,
            NavState.APPROACH: self._approach,
            NavState.ALIGN_HEADING: self._approach,
        }  # fmt: skip
        self.goal = _NO_GOAL
        """The episode's goal view (set by :meth:`reset`)."""
        self._reset_state()

    # ------------------------------------------------------------------ episode
    def reset(
        self, goal_image: NDArray[np.uint8], goal_intrinsics: CameraIntrinsics | None = None
    ) -> None:
        """Start an episode toward ``goal_image``.

        Args:
            goal_image: (H, W, 3) uint8 goal photo.
            goal_intrinsics: Its intrinsics if known (else the backend guesses).

        Raises:
            ShapeError: ``goal_image`` is not an (H, W, 3) uint8 array.
        """
        self.goal = GeometryView(rgb=np.ascontiguousarray(goal_image), intrinsics=goal_intrinsics)
        self._reset_state()

    def _reset_state(self) -> None:
        for part in (self.memory, self.denoiser, self.occupancy, self.refiner, self.explorer, self.guard, self.scan_matcher):  # fmt: skip
            part.reset()
        for step in (self.cascade, self.costmap, self.approach, self.arrival, self.stuck, self.holds):  # fmt: skip
            step.reset()
        self.scans.reset()
        self.evidence.reset()
        self.map_reset.reset()
        self.trace: list[StepRecord] = []
        """One :class:`StepRecord` per :meth:`act` call of the current episode (diagnostics)."""
        self.state = NavState.LOOK_AROUND if self.config.explore.look_around else NavState.EXPLORE
        """The current mode."""
        self.stop_reason: StopReason | None = None
        """Why the agent stopped (None until it does)."""
        self._t = -1
        self._feature_faults = 0
        self._estimate: GoalEstimate | None = None
        self._last_action: AgentAction | None = None
        self._noisy = False
        self._last_resort: bool | None = None  # None: not tried; True: driving to it

    @property
    def estimate(self) -> GoalEstimate | None:
        """The goal estimate being pursued (None before localization)."""
        return self._estimate

    @property
    def relevance(self) -> RelevanceMap:
        """The fused relevance map (Eq. 1-4) of the current episode (read it, do not update it)."""
        relevance: RelevanceMap = self.explorer.relevance
        return relevance

    @property
    def geometry_calls(self) -> int:
        """Geometry-backend calls in the current episode."""
        return self.guard.calls

    @property
    def faults(self) -> int:
        """Backend faults (feature and geometry) survived in the current episode."""
        return self._feature_faults + self.guard.faults

    @property
    def was_stuck(self) -> bool:
        """Whether a stuck recovery was ever started in this episode."""
        return self.stuck.was_stuck

    # ------------------------------------------------------------------ act
    def act(self, observation: Observation | Mapping[str, Any]) -> AgentAction:
        """Choose the next action for ``observation``.

        Args:
            observation: An :class:`~anyimagenav.types.Observation`, or a mapping
                with ``rgb``, ``depth`` (or ``depth_m``), ``world_from_cam`` and
                ``intrinsics`` (a robot's own loop).

        Returns:
            A :class:`~anyimagenav.actions.DiscreteAction` (discrete mode) or a
            :class:`~anyimagenav.actions.MoveBy` (continuous mode; STOP is
            always ``DiscreteAction.STOP``).

        Raises:
            ConfigError: :meth:`reset` was not called.
            ShapeError: A malformed observation.
        """
        if self.goal is _NO_GOAL:
            raise ConfigError("AnyImageNavAgent.act: call reset(goal_image) first")
        obs = as_observation(observation, self._t + 1)
        self._t += 1
        # Odometry drift: the frame is matched to the map and used at the corrected pose.
        match = self.scan_matcher.correct(obs, self.occupancy)
        obs = match.observation
        xy, yaw = obs.world_from_cam[:2, 3].copy(), heading_of(obs.world_from_cam)
        rec = StepRecord(step=self._t, state=self.state, agent_xy=(float(xy[0]), float(xy[1])))
        rec.agent_yaw_rad = yaw
        rec.scan_match = match.status
        if self.state is NavState.STOP:  # stays stopped
            rec.close(DiscreteAction.STOP, None, 0, None, NavState.STOP)
            self.trace.append(rec)
            return DiscreteAction.STOP
        calls_before = self.guard.calls
        self._perceive(obs, rec)
        moved = self.stuck.observe(xy, self.motion.forward_command(self._last_action), collided=obs.collided)  # fmt: skip
        self.costmap.begin_step(xy, yaw, moved, rec.events)
        self.map_reset.note_position(xy)
        action = self._decide(xy, yaw, rec)
        if action is DiscreteAction.STOP:
            self.state = NavState.STOP
        rec.close(action, self._estimate, self.guard.calls - calls_before, self.costmap.last_plan_status, self.state)  # fmt: skip
        self._last_action = action
        self.trace.append(rec)
        self.scans.note_view(xy, rec.gate_score, yaw, obs.depth_m)
        return action

    def _perceive(self, obs: Observation, rec: StepRecord) -> None:
        # The keyframes (registration, arrival checks) get the multi-frame denoised
        # frame; the maps the raw one.
        denoised = self.denoiser.process(obs)
        rec.denoise_frames = denoised.frames_used
        self._noisy = denoised.noise_grey > self.denoiser.config.noise_threshold_grey
        self.memory.add(denoised.observation)
        self.occupancy.update(obs)
        try:
            rec.s_rel, rec.gate_score, gate_open = self.explorer.perceive(
                obs, self.feature_backend, self.goal.rgb, self.occupancy
            )
        except Exception as exc:  # a feature backend fault must not end the episode
            self._feature_faults += 1
            rec.events.append(Event(EventKind.FEATURE_FAULT, f"feature fault: {exc!r}"))
            _LOG.warning("feature backend fault at step %d: %r", self._t, exc)
            return
        rec.gate_open = gate_open or bool(self.cascade.config.gate_always_open)

    # ------------------------------------------------------------------ the mode table
    def _decide(self, xy: Vec, yaw: float, rec: StepRecord) -> AgentAction:
        if self._t >= self.config.max_steps - 1:
            rec.events.append(Event(EventKind.STEP_BUDGET, "step budget reached"))
            rec.states.append(self.state)
            return self._stop(StopReason.STEP_BUDGET)
        self._run_cascade(xy, rec)  # whatever the mode: it costs calls, not actions
        if self._estimate is None and self.holds.hold():
            rec.states.append(self.state)
            return self.motion.hold_still()
        movable = self.state not in (NavState.LOOK_AROUND, NavState.ALIGN_HEADING)
        recovery = self.stuck.step(rec.events, may_start=movable)
        if recovery.started:
            self.explorer.abandon_target()
            if self._estimate is not None and self.state is NavState.APPROACH:
                self.approach.note_recovery()
        if recovery.give_up or recovery.action is not None:
            rec.states.append(NavState.RECOVER)
            return recovery.action if recovery.action is not None else self._stop(StopReason.STUCK)
        action = self._modes[self.state](xy, yaw, rec)
        if action is not None:
            return action
        rec.states.append(NavState.EXPLORE)
        self.state = NavState.EXPLORE
        return self._explore(xy, yaw, rec)

    def _look_around(self, xy: Vec, yaw: float, rec: StepRecord) -> AgentAction | None:
        if self.scans.look_around(xy):
            rec.states.append(NavState.LOOK_AROUND)
            return self.motion.turn_step()
        return None

    def _explore(self, xy: Vec, yaw: float, rec: StepRecord) -> AgentAction:
        plan, frontier = self.explorer.pursue(self.costmap, xy, yaw, self._t, rec.events)
        if frontier is not None:
            rec.frontier_xy = (float(frontier[0]), float(frontier[1]))
        if plan is not None:
            self.scans.frontier_found()
            return self.motion.follow(plan, xy, yaw)

        def places() -> list[tuple[float, tuple[float, float]]]:
            return self.explorer.viewpoint_places(self.occupancy, self.costmap.free_grid())

        out = self.scans.no_frontier(xy, yaw, self.costmap, rec.events, places)
        if out.status is FallbackStatus.FOLLOW:
            assert out.plan is not None and out.target_xy is not None
            rec.frontier_xy = (float(out.target_xy[0]), float(out.target_xy[1]))
            return self.motion.follow(out.plan, xy, yaw)
        if out.status is FallbackStatus.SCAN:
            self._enter_scan()
            rec.states.append(NavState.LOOK_AROUND)
        elif out.status is FallbackStatus.GIVE_UP:
            if self.map_reset.maybe_reset(self.costmap, xy, rec.events):
                # The map cut the robot off from its own path: explore the rebuilt one.
                self.explorer.forget_targets()
                self.scans.frontier_found()
                return self.motion.turn_step()
            if self._last_resort is None and self._pursue_best_estimate(rec):
                action = self._approach(xy, yaw, rec)
                if action is not None:
                    return action
            return self._stop(StopReason.STUCK if self.was_stuck else StopReason.NOTHING_TO_EXPLORE)
        return self.motion.turn_step()

    def _approach(self, xy: Vec, yaw: float, rec: StepRecord) -> AgentAction | None:
        est = self._estimate
        if est is None:
            return None
        aligning = self.state is NavState.ALIGN_HEADING
        out = self.approach.step(
            xy, yaw, est.target_xy, est.yaw_rad, self.costmap, rec.events, aligning=aligning
        )
        if out.phase is not None:
            rec.states.append(_PHASE_STATE[out.phase])
        if out.phase is ApproachPhase.ALIGN:
            self.state = NavState.ALIGN_HEADING
        if out.status is ApproachStatus.MOVING:
            return out.action
        if out.status is ApproachStatus.GIVE_UP:
            self._drop_estimate(rec, out.reason)
            return None
        if self._last_resort:  # nothing left to explore: stop on the best guess, unchecked
            return self._stop(StopReason.BEST_ESTIMATE)
        if self.approach.heading_corrected:  # confirmed before the correcting turn
            return self._stop(_STOP_FOR[ArrivalVerdict.CONFIRMED])
        check = self.arrival.check(
            est.target_xy, xy, self.memory, self.goal, self._t, rec.events, est.world_from_cam
        )
        rec.note_verification(check.verify_called, check.verification)
        if check.verdict is ArrivalVerdict.REJECTED:
            rec.events.append(Event(EventKind.ARRIVAL_REJECTED, check.reason))
            self._drop_estimate(rec, check.reason)
            return None
        if check.goal_world_from_cam is not None:
            # Registered from the goal position: its heading beats the odometry's after the turn.
            corrected = est.with_heading_of(check.goal_world_from_cam)
            if self.approach.heading_correction(yaw, corrected.yaw_rad):
                self._estimate = corrected
                rec.events.append(Event(EventKind.HEADING_CORRECTED, f"heading corrected to {np.degrees(corrected.yaw_rad):.1f} deg by the confirming registration"))  # fmt: skip
                return self.approach.align(yaw, corrected.yaw_rad).action  # still ALIGN_HEADING
        return self._stop(_STOP_FOR[check.verdict])

    # ------------------------------------------------------------------ the cascade
    def _run_cascade(self, xy: Vec, rec: StepRecord) -> None:
        def place(loc: LocalizationResult, s_conf: float) -> GoalEstimate | None:
            self.evidence.note(loc, s_conf, self._t)
            refused = self.arrival.was_rejected_near
            return goal_estimate(loc, s_conf, self._t, self.costmap, rec.events, self.config.target, refused=refused)  # fmt: skip

        out = self.cascade.step(
            self._t, self.memory, self.goal, rec.events, gate_open=rec.gate_open, place=place,
            scanning=self.state is NavState.LOOK_AROUND, has_estimate=self._estimate is not None,
            fresh_view=self.holds.verify_due(),
        )  # fmt: skip
        rec.note_verification(out.verify_called, out.verification)
        rec.note_localization(out.localize_called, out.localization)
        rejected = out.status is CascadeStatus.REJECTED and self._estimate is None
        if rejected:  # a noisy view: stand still and average a few frames? (off by default)
            exploring = not self.scans.frontiers_exhausted
            self.holds.consider(
                xy, rec.agent_yaw_rad, out.verification, noisy=self._noisy, notes=rec.events,
                frontiers_left=exploring,
            )  # fmt: skip
        if rejected and self.state is NavState.EXPLORE:
            if self.scans.start_scan(xy, "the gate opened here", rec.events):
                self._enter_scan()
        if out.estimate is not None:  # a new estimate to pursue (kept by the refiner, Eq. 10)
            replaced, self._estimate = self._estimate is not None, out.estimate
            restart = self.state not in (NavState.APPROACH, NavState.ALIGN_HEADING) or replaced
            self.approach.new_estimate(replaced=replaced, restart_alignment=restart)
            rec.events.append(out.estimate.event(replaced=replaced))
            if restart:
                self.state = NavState.APPROACH
            self.stuck.cancel()
            self.holds.cancel()
            if self._last_resort:  # a new estimate: its arrival is checked again
                self._last_resort = False

    # ------------------------------------------------------------------ transitions
    def _pursue_best_estimate(self, rec: StepRecord) -> bool:
        """Nothing left to explore: pursue the best-supported registration (once)."""
        self._last_resort = False
        best = self.evidence.best()
        if best is None:
            return False
        est = goal_estimate(best.localization, best.s_conf, self._t, self.costmap, rec.events, self.config.target)  # fmt: skip
        if est is None:
            return False
        self._estimate, self._last_resort = est, True
        self.approach.new_estimate(replaced=False, restart_alignment=True)
        rec.events.append(Event(EventKind.BEST_ESTIMATE, f"nothing left to explore: driving to the best-supported registration ({best.support} within {self.evidence.config.cluster_radius_m:g} m, S_conf {best.s_conf:.3f}, step {best.step})"))  # fmt: skip
        self.state = NavState.APPROACH
        return True

    def _enter_scan(self) -> None:
        self.state = NavState.LOOK_AROUND
        self.cascade.restart_scan_clock(self._t)

    def _drop_estimate(self, rec: StepRecord, why: str) -> None:
        rec.events.append(Event(EventKind.ESTIMATE_DROPPED, f"estimate dropped: {why}"))
        if self._estimate is not None:
            self.cascade.drop(self._estimate.s_conf)
        self._estimate = None
        if self._last_resort:
            self._last_resort = False
        self.state = NavState.EXPLORE

    def _stop(self, reason: StopReason) -> AgentAction:
        self.stop_reason = reason
        return DiscreteAction.STOP
