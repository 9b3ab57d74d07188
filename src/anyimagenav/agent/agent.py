"""The reference agent: the paper's semantic-to-geometric cascade as a state machine.

``EXPLORE -> VERIFY -> LOCALIZE -> APPROACH -> ALIGN_HEADING -> STOP``, with
fallbacks to ``EXPLORE`` when verification rejects, localization fails or the
estimate becomes unreachable (DESIGN.md section 1). Every component is used
through its public API; the agent only composes them:

* each step: :class:`~anyimagenav.mapping.OccupancyMap` update, dense features
  of the frame, the relevance map (Eq. 1-4) and its ``S_rel(t)``, the gate;
* when the gate opens: :class:`~anyimagenav.localization.GeometryVerifier`
  on the short window (Eq. 7-8); on acceptance
  :class:`~anyimagenav.localization.LastMeterLocalizer` on the long window
  (Eq. 9); the :class:`~anyimagenav.localization.PoseRefiner` keeps the
  best-confidence estimate and asks for re-localization (Eq. 10);
* otherwise frontier exploration (Eq. 5) with the safe FMM planner (Eq. 6).

The agent never raises on a backend fault: an exception, a time-out or a
non-finite output is recorded in :attr:`AnyImageNavAgent.trace` and the agent
keeps exploring.
"""

from __future__ import annotations

import logging
import math
import time
from collections import deque
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any, TypeVar

import numpy as np
from numpy.typing import NDArray

from anyimagenav.actions import AgentAction, DiscreteAction, MoveBy
from anyimagenav.agent.config import AgentConfig
from anyimagenav.agent.trace import NavState, StepRecord, action_to_str
from anyimagenav.backends.base import FeatureBackend, FeatureMap, GeometryBackend, GeometryView
from anyimagenav.errors import ConfigError, DegenerateInputError, ShapeError
from anyimagenav.geometry.transforms import camera_yaw_pitch, wrap_angle
from anyimagenav.localization.keyframes import KeyframeMemory
from anyimagenav.localization.localizer import LastMeterLocalizer, LocalizationResult
from anyimagenav.localization.refiner import PoseRefiner
from anyimagenav.localization.verifier import GeometryVerifier
from anyimagenav.mapping.grid import GridSpec
from anyimagenav.mapping.occupancy import OccupancyMap
from anyimagenav.mapping.relevance import RelevanceMap
from anyimagenav.planning.fmm import FMMPlanner, FMMPlannerConfig
from anyimagenav.planning.result import PlanResult
from anyimagenav.planning.safe_fmm import SafeFMMPlanner
from anyimagenav.types import CameraIntrinsics, Observation

__all__ = ["AnyImageNavAgent", "GoalEstimate"]

_LOG = logging.getLogger(__name__)
T = TypeVar("T")


@dataclass(frozen=True, slots=True, eq=False)
class GoalEstimate:
    """The goal pose the agent is driving to."""

    world_from_cam: NDArray[np.float64]
    """(4, 4) estimated goal camera pose ``T_g*``."""
    target_xy: NDArray[np.float64]
    """(2,) where the agent drives: the estimate's position, or the nearest reachable cell."""
    yaw_rad: float
    """Estimated goal heading."""
    s_conf: float
    """S_conf of the verification that led to it."""
    step: int
    """Step at which it was obtained."""
    snapped_m: float
    """How far ``target_xy`` was moved out of an obstacle (0 if not)."""
    result: LocalizationResult
    """The localizer's full result (quality report included)."""


def _yaw(pose: NDArray[np.float64]) -> float:
    try:
        return camera_yaw_pitch(pose)[0]
    except DegenerateInputError:  # a vertical optical axis: use the camera's x axis instead
        # Image right (camera +x) is the heading turned by -90 deg, so heading = right + 90 deg.
        x = pose[:3, 0]
        return math.atan2(float(x[1]), float(x[0])) + math.pi / 2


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
        self.config = config if config is not None else AgentConfig()
        if not isinstance(self.config, AgentConfig):
            raise ConfigError(f"config must be an AgentConfig, got {type(self.config).__name__}")
        cfg = self.config
        if feature_backend is None or geometry_backend is None:
            from anyimagenav.backends import registry

            if feature_backend is None:
                feature_backend = registry.create_feature_backend(
                    cfg.backends.feature, **cfg.backends.feature_options
                )
            if geometry_backend is None:
                geometry_backend = registry.create_geometry_backend(
                    cfg.backends.geometry, **cfg.backends.geometry_options
                )
        self.feature_backend: FeatureBackend = feature_backend
        self.geometry_backend: GeometryBackend = geometry_backend
        self.verifier = GeometryVerifier(geometry_backend, cfg.verifier)
        self.localizer = LastMeterLocalizer(geometry_backend, config=cfg.localizer)
        self.planner = SafeFMMPlanner(cfg.planner)
        # The local policy (Eq. 6, or SemExp's plain planner for the ablation); the safe
        # planner's distance field still scores the frontiers in both cases.
        self.local_planner: SafeFMMPlanner | FMMPlanner = (
            self.planner
            if cfg.local_planner == "safe"
            else FMMPlanner(FMMPlannerConfig(turn_angle_deg=cfg.actions.turn_deg))
        )
        self.memory = KeyframeMemory(cfg.keyframes)
        self.occupancy = OccupancyMap(cfg.occupancy)
        self.refiner: PoseRefiner[GoalEstimate] = PoseRefiner(cfg.refiner)
        self._explorer = _make_explorer(cfg)
        self.trace: list[StepRecord] = []
        """One :class:`StepRecord` per :meth:`act` call of the current episode."""
        self.geometry_calls = 0
        """Geometry-backend calls in the current episode."""
        self.faults = 0
        """Backend faults survived in the current episode."""
        self._goal: GeometryView | None = None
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
        self._goal = GeometryView(rgb=np.ascontiguousarray(goal_image), intrinsics=goal_intrinsics)
        self.memory.reset()
        self.occupancy.reset()
        self.refiner.reset()
        self._explorer.reset()
        self.trace = []
        self.geometry_calls = 0
        self.faults = 0
        self._reset_state()

    def _reset_state(self) -> None:
        cfg = self.config
        self.state = NavState.LOOK_AROUND if cfg.explore.look_around else NavState.EXPLORE
        self._t = -1
        self._goal_features: FeatureMap | None = None
        self._look_turns_left = cfg.explore.look_around_turns if cfg.explore.look_around else 0
        self._cooldown_until = -1
        self._fault_until = -1
        self._last_scan_verify = -(10**9)
        self._scans: list[tuple[float, float]] = []
        self._revisit: NDArray[np.float64] | None = None
        self._revisits = 0
        self._confirmations = 0
        self._rejected_xy: list[tuple[float, float]] = []
        self._last_failure_step = -(10**9)
        self._last_refine_step = -(10**9)
        self._estimate: GoalEstimate | None = None
        self._approach_steps = 0
        self._align_steps = 0
        self._plan_failures = 0
        self._recovery: deque[AgentAction] = deque()
        self._recoveries = 0
        self._forward_hist: deque[tuple[float, float, bool]] = deque(
            maxlen=max(cfg.stuck.window_steps, cfg.stuck.collisions_in_row)
        )
        self._prev_xy: NDArray[np.float64] | None = None
        self._last_action: AgentAction | None = None
        self._blocked_xy: list[tuple[float, float]] = []
        self._no_frontier_turns = 0
        self._stopped = False
        self.stop_reason = ""
        """Why the agent stopped: "aligned", "step budget", "stuck", "nothing to explore"."""
        self.was_stuck = False
        """Whether recovery was ever triggered in this episode."""

    @property
    def estimate(self) -> GoalEstimate | None:
        """The goal estimate being pursued (None before localization)."""
        return self._estimate

    @property
    def relevance(self) -> RelevanceMap:
        """The fused relevance map (Eq. 1-4) of the current episode (read it, do not update it)."""
        relevance: RelevanceMap = self._explorer.relevance
        return relevance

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
        if self._goal is None:
            raise ConfigError("AnyImageNavAgent.act: call reset(goal_image) first")
        obs = _as_observation(observation, self._t + 1)
        self._t += 1
        xy = obs.world_from_cam[:2, 3].copy()
        yaw = _yaw(obs.world_from_cam)
        rec = StepRecord(
            step=self._t, state=self.state, agent_xy=(float(xy[0]), float(xy[1])), agent_yaw_rad=yaw
        )
        calls_before = self.geometry_calls
        if self._stopped:
            rec.states.append(NavState.STOP)
            rec.state = NavState.STOP
            rec.action = "STOP"
            self.trace.append(rec)
            return DiscreteAction.STOP
        self._perceive(obs, rec)
        self._track_motion(obs, xy, yaw, rec)
        action = self._decide(obs, xy, yaw, rec)
        if self._estimate is not None:
            rec.estimate_xy = (
                float(self._estimate.target_xy[0]),
                float(self._estimate.target_xy[1]),
            )
            rec.estimate_yaw_rad = self._estimate.yaw_rad
        rec.action = action_to_str(action)
        rec.geometry_calls = self.geometry_calls - calls_before
        if action is DiscreteAction.STOP:
            self._stopped = True
            self.state = NavState.STOP
            if rec.states[-1:] != [NavState.STOP]:
                rec.states.append(NavState.STOP)
        rec.state = rec.states[-1] if rec.states else self.state
        self._last_action = action
        self.trace.append(rec)
        return action

    # ------------------------------------------------------------------ perception
    def _perceive(self, obs: Observation, rec: StepRecord) -> None:
        self.memory.add(obs)
        self.occupancy.update(obs)
        try:
            if self._goal_features is None:
                assert self._goal is not None
                self._goal_features = self.feature_backend.extract(self._goal.rgb)
            feats = self.feature_backend.extract(obs.rgb)
            s_rel, gate_open = self._explorer.observe(
                obs, feats, self._goal_features, self.occupancy
            )
        except Exception as exc:  # a feature backend fault must not end the episode
            self.faults += 1
            rec.events.append(f"feature fault: {exc!r}")
            _LOG.warning("feature backend fault at step %d: %r", self._t, exc)
            return
        rec.s_rel = s_rel
        rec.gate_score = float(self._explorer.relevance.last_gate_score)
        rec.gate_open = bool(gate_open) or self.config.cascade.gate_always_open

    def _track_motion(
        self, obs: Observation, xy: NDArray[np.float64], yaw: float, rec: StepRecord
    ) -> None:
        """Stuck detection input and blocked-cell marking after collisions."""
        last = self._last_action
        moved_forward = (last is DiscreteAction.MOVE_FORWARD) or (
            isinstance(last, MoveBy) and abs(last.forward_m) > 1e-3
        )
        if self._prev_xy is not None and moved_forward:
            disp = float(np.hypot(*(xy - self._prev_xy)))
            self._forward_hist.append(
                (
                    disp,
                    float(abs(last.forward_m))
                    if isinstance(last, MoveBy)
                    else self.config.actions.forward_step_m,
                    bool(obs.collided),
                )
            )
            if obs.collided:
                sign = -1.0 if isinstance(last, MoveBy) and last.forward_m < 0 else 1.0
                ahead = xy + sign * (
                    self.config.occupancy.agent_radius_m + self.config.stuck.blocked_radius_m
                ) * np.array([math.cos(yaw), math.sin(yaw)])
                self._blocked_xy.append((float(ahead[0]), float(ahead[1])))
                rec.events.append(f"collision: blocked ({ahead[0]:.2f}, {ahead[1]:.2f})")
        self._prev_xy = xy

    def _is_stuck(self) -> bool:
        st = self.config.stuck
        hist = list(self._forward_hist)
        if len(hist) >= st.collisions_in_row and all(
            c for _, _, c in hist[-st.collisions_in_row :]
        ):
            return True
        if len(hist) >= st.window_steps:
            recent = hist[-st.window_steps :]
            return sum(d for d, _, _ in recent) < st.min_displacement_m
        return False

    # ------------------------------------------------------------------ decision
    def _decide(
        self, obs: Observation, xy: NDArray[np.float64], yaw: float, rec: StepRecord
    ) -> AgentAction:
        cfg = self.config
        if self._t >= cfg.max_steps - 1:
            rec.events.append("step budget reached")
            self.stop_reason = "step budget"
            rec.states.append(self.state)
            return DiscreteAction.STOP
        # The cascade runs whatever the motion state (it costs calls, not actions).
        self._cascade(obs, xy, rec)
        if self._recovery:
            rec.states.append(NavState.RECOVER)
            return self._recovery.popleft()
        if self.state not in (NavState.LOOK_AROUND, NavState.ALIGN_HEADING) and self._is_stuck():
            if self._recoveries >= cfg.stuck.max_recoveries:
                rec.events.append("stuck: recoveries exhausted")
                self.stop_reason = "stuck"
                rec.states.append(NavState.RECOVER)
                return DiscreteAction.STOP
            self._start_recovery(rec)
            rec.states.append(NavState.RECOVER)
            return self._recovery.popleft()
        if self.state is NavState.LOOK_AROUND:
            if not self._scans or math.dist(self._scans[-1], (xy[0], xy[1])) > 0.3:
                self._scans.append((float(xy[0]), float(xy[1])))
            if self._look_turns_left > 0:
                self._look_turns_left -= 1
                rec.states.append(NavState.LOOK_AROUND)
                return self._turn(math.radians(cfg.actions.turn_deg))
            self.state = NavState.EXPLORE
        if self.state in (NavState.APPROACH, NavState.ALIGN_HEADING) and self._estimate is not None:
            action = self._approach(xy, yaw, rec)
            if action is not None:
                return action
        if self._estimate is None and self.state in (NavState.APPROACH, NavState.ALIGN_HEADING):
            self.state = NavState.EXPLORE
        rec.states.append(NavState.EXPLORE)
        self.state = NavState.EXPLORE
        return self._explore(xy, yaw, rec)

    # ------------------------------------------------------------------ cascade
    def _cascade(self, obs: Observation, xy: NDArray[np.float64], rec: StepRecord) -> None:
        cfg = self.config.cascade
        if self._t < self._fault_until or len(self.memory) < self.config.keyframes.short_m:
            return
        scanning = self.state is NavState.LOOK_AROUND
        if self._estimate is None:
            if scanning:
                # While scanning, verify every few steps whatever the gate says: the
                # scan exists because this place looked relevant.
                if self._t - self._last_scan_verify < self.config.explore.scan_verify_every_steps:
                    return
                self._last_scan_verify = self._t
            else:
                if not rec.gate_open or self._t < self._cooldown_until:
                    return
        else:
            if not self.config.refiner.enabled:
                return
            if self._t - self._last_refine_step < cfg.refine_every_steps:
                return
            self._last_refine_step = self._t
        if self.geometry_calls >= cfg.max_geometry_calls:
            if "geometry budget exhausted" not in rec.events:
                rec.events.append("geometry budget exhausted")
            return
        rec.states.append(NavState.VERIFY)
        goal = self._goal
        assert goal is not None
        window = self.memory.short()
        ver = self._call_geometry(rec, "verify", lambda: self.verifier.verify(window.frames, goal))
        if ver is None:
            return
        rec.s_conf = ver.s_conf
        rec.verified = ver.accepted
        if not ver.accepted:
            rec.events.append(f"verification rejected: {ver.reason}")
            if self._estimate is None:
                self._cooldown_until = self._t + cfg.verify_cooldown_steps + 1
                if self.state is NavState.EXPLORE:
                    self._maybe_scan(xy, rec, "the gate opened here")
            return
        if self._t - self._last_failure_step >= cfg.retry_after_steps:
            self.refiner.clear_failures()
        if not self.refiner.offer(ver.s_conf):
            return
        if self.geometry_calls >= cfg.max_geometry_calls:
            rec.events.append("geometry budget exhausted")
            return
        rec.states.append(NavState.LOCALIZE)
        long_win = self.memory.long()
        loc = self._call_geometry(
            rec, "localize", lambda: self.localizer.localize(long_win.frames, goal)
        )
        if loc is None:
            self._record_failure(ver.s_conf)
            return
        if not loc.accepted and cfg.short_window_fallback and ver.prediction is not None:
            # The long window can fail where the short one registered (e.g. far
            # keyframes add outliers); the verification's own registration is a
            # second opinion that costs no backend call.
            try:
                short_loc = self.localizer.localize_prediction(window.frames, ver.prediction)
            except Exception as exc:  # a malformed prediction: keep the first answer
                rec.events.append(f"short-window localization failed: {exc!r}")
            else:
                if short_loc.accepted:
                    rec.events.append(
                        f"long window rejected ({loc.reason}); using the short window's registration"
                    )
                    loc = short_loc
        rec.localized = loc.accepted
        if not loc.accepted or loc.goal_world_from_cam is None:
            rec.events.append(f"localization rejected: {loc.reason}")
            self._record_failure(ver.s_conf)
            if self._estimate is None:
                self._cooldown_until = self._t + cfg.verify_cooldown_steps + 1
            return
        est = self._make_estimate(loc, ver.s_conf, rec)
        if est is None:
            self._record_failure(ver.s_conf)
            return
        if self.refiner.update(ver.s_conf, est):
            replaced = self._estimate is not None
            self._estimate = est
            self._plan_failures = 0
            if not replaced:
                self._approach_steps = 0
            rec.events.append(
                f"{'refined' if replaced else 'new'} estimate at ({est.target_xy[0]:.3f}, {est.target_xy[1]:.3f}), "
                f"yaw {math.degrees(est.yaw_rad):.1f} deg, S_conf {ver.s_conf:.3f}"
            )
            if self.state not in (NavState.APPROACH, NavState.ALIGN_HEADING) or replaced:
                self.state = NavState.APPROACH
                self._align_steps = 0
            self._recovery.clear()

    def _maybe_scan(
        self, xy: NDArray[np.float64], rec: StepRecord, why: str, *, revisit: bool = False
    ) -> bool:
        """Start a 360 degree scan here unless one was done nearby (bounded per episode)."""
        ex = self.config.explore
        if not revisit and (not ex.scan_on_gate or len(self._scans) > ex.max_scans):
            return False
        spacing = ex.revisit_spacing_m if revisit else ex.scan_spacing_m
        if any(math.dist(p, (xy[0], xy[1])) < spacing for p in self._scans):
            return False
        self._scans.append((float(xy[0]), float(xy[1])))
        self.state = NavState.LOOK_AROUND
        self._look_turns_left = ex.look_around_turns
        self._last_scan_verify = self._t
        rec.events.append(f"scan started: {why}")
        return True

    def _photometric_match(self) -> float | None:
        """NCC of the current view and the goal photo on a 32 x 32 grey grid.

        Only when the two images come from the same camera (same size and focal
        length within 2 %) and the agent drives continuously (it then stands within
        centimetres of the estimate): measured in the built-in scenes, views 2 cm /
        0.5 deg off the goal score >= 0.96, 10 cm / 2 deg >= 0.6, unrelated views a
        median of 0.19. None when not applicable.
        """
        goal = self._goal
        frames = self.memory.frames
        if goal is None or not frames or self.config.actions.mode != "continuous":
            return None
        cur = frames[-1]
        gi = goal.intrinsics
        if gi is None or goal.rgb.shape != cur.rgb.shape:
            return None
        if abs(gi.fx - cur.intrinsics.fx) > 0.02 * cur.intrinsics.fx:
            return None
        a, b = _grey_grid(cur.rgb), _grey_grid(goal.rgb)
        if a is None or b is None:
            return None
        return float((a * b).sum())

    def _record_failure(self, s_conf: float) -> None:
        self.refiner.record_failure(s_conf)
        self._last_failure_step = self._t

    def _call_geometry(self, rec: StepRecord, what: str, fn: Callable[[], T]) -> T | None:
        """One backend call with fault isolation: exceptions, time-outs, bad output."""
        cfg = self.config.cascade
        self.geometry_calls += 1
        t0 = time.perf_counter()
        try:
            out = fn()
        except Exception as exc:  # any backend fault is survived (logged, cooled down)
            self._fault(rec, f"{what} fault: {exc!r}")
            return None
        elapsed = time.perf_counter() - t0
        if cfg.geometry_timeout_s is not None and elapsed > cfg.geometry_timeout_s:
            self._fault(
                rec,
                f"{what} timed out ({elapsed:.1f} s > {cfg.geometry_timeout_s} s); result discarded",
            )
            return None
        return out

    def _fault(self, rec: StepRecord, msg: str) -> None:
        self.faults += 1
        rec.events.append(msg)
        _LOG.warning("step %d: %s", self._t, msg)
        self._fault_until = self._t + self.config.cascade.fault_cooldown_steps + 1

    def _make_estimate(
        self, loc: LocalizationResult, s_conf: float, rec: StepRecord
    ) -> GoalEstimate | None:
        pose = loc.goal_world_from_cam
        assert pose is not None
        if not np.all(np.isfinite(pose)):
            rec.events.append("estimate rejected: non-finite pose")
            return None
        goal_xy = pose[:2, 3].copy()
        near = self.config.approach.confirm_tolerance_m
        if any(math.dist(p, (goal_xy[0], goal_xy[1])) < near for p in self._rejected_xy):
            rec.events.append("estimate rejected: failed the arrival check before")
            return None
        self.occupancy.ensure_contains(goal_xy, 1.0)
        spec = self.occupancy.spec
        free = self._free_grid()
        rc = spec.world_to_cell(goal_xy)
        snapped = 0.0
        if not (spec.contains(rc[None])[0] and free[rc[0], rc[1]]):
            # Snap onto a seen cell with a margin of two cells beyond the body radius,
            # so the body fits there despite the grid's discretisation.
            from scipy import ndimage

            margin = ndimage.binary_erosion(free, structure=np.ones((3, 3), bool), iterations=2)
            # Only seen free space: unknown cells behind a wall are "free" to the planner.
            margin &= self.occupancy.explored
            found = _nearest_true(margin, spec, goal_xy, self.config.cascade.snap_radius_m)
            if found is None:
                rec.events.append(
                    f"estimate rejected: inside an obstacle, no reachable cell within "
                    f"{self.config.cascade.snap_radius_m} m"
                )
                return None
            snapped = float(np.hypot(*(found - goal_xy)))
            rec.events.append(f"estimate snapped {snapped:.2f} m out of an obstacle")
            goal_xy = found
        return GoalEstimate(
            world_from_cam=pose,
            target_xy=goal_xy,
            yaw_rad=_yaw(pose),
            s_conf=float(s_conf),
            step=self._t,
            snapped_m=snapped,
            result=loc,
        )

    def _drop_estimate(self, rec: StepRecord, why: str) -> None:
        rec.events.append(f"estimate dropped: {why}")
        if self._estimate is not None:
            self.refiner.reset()
            self.refiner.record_failure(self._estimate.s_conf)
        self._estimate = None
        self.state = NavState.EXPLORE

    # ------------------------------------------------------------------ motion
    def _turn(self, angle_rad: float) -> AgentAction:
        if self.config.actions.mode == "continuous":
            lim = math.radians(self.config.actions.max_turn_deg)
            return MoveBy(0.0, float(np.clip(angle_rad, -lim, lim)))
        return DiscreteAction.TURN_LEFT if angle_rad >= 0 else DiscreteAction.TURN_RIGHT

    def _start_recovery(self, rec: StepRecord) -> None:
        cfg = self.config
        self._recoveries += 1
        self.was_stuck = True
        self._forward_hist.clear()
        side = 1.0 if self._recoveries % 2 else -1.0
        turn = math.radians(cfg.stuck.turn_deg) * side
        rec.events.append(f"stuck: recovery {self._recoveries}/{cfg.stuck.max_recoveries}")
        self._explorer.abandon_target()
        if cfg.actions.mode == "continuous":
            if cfg.stuck.back_away_m > 0:
                self._recovery.append(MoveBy(-cfg.stuck.back_away_m, 0.0))
            self._recovery.append(MoveBy(0.0, turn))
            self._recovery.append(MoveBy(cfg.actions.cruise_forward_m, 0.0))
        else:
            n = max(1, round(cfg.stuck.turn_deg / cfg.actions.turn_deg))
            turn_action = DiscreteAction.TURN_LEFT if side > 0 else DiscreteAction.TURN_RIGHT
            self._recovery.extend([turn_action] * n)
            self._recovery.append(DiscreteAction.MOVE_FORWARD)

    def _free_grid(self) -> NDArray[np.bool_]:
        """Traversable cells (obstacles dilated by the agent radius), minus blocked cells."""
        free: NDArray[np.bool_] = np.array(self.occupancy.traversable, dtype=bool)
        blocked = self._blocked_mask(
            self.config.occupancy.agent_radius_m + self.config.stuck.blocked_radius_m
        )
        if blocked is not None:
            free &= ~blocked
        return free

    def _obstacle_grid(self) -> NDArray[np.bool_]:
        """Obstacles for the planner: the map's plus disks where the body collided."""
        obst: NDArray[np.bool_] = np.array(self.occupancy.obstacles, dtype=bool)
        blocked = self._blocked_mask(self.config.stuck.blocked_radius_m)
        if blocked is not None:
            obst |= blocked
        return obst

    def _blocked_mask(self, radius_m: float) -> NDArray[np.bool_] | None:
        if self._prev_xy is not None:
            # A blocked disk the body now stands in was wrong (it slid there): forget it.
            px, py = float(self._prev_xy[0]), float(self._prev_xy[1])
            keep = self.config.stuck.blocked_radius_m + self.config.occupancy.cell_m
            self._blocked_xy = [
                b for b in self._blocked_xy if math.hypot(b[0] - px, b[1] - py) > keep
            ]
        if not self._blocked_xy:
            return None
        spec = self.occupancy.spec
        mask = np.zeros(spec.shape, bool)
        r = math.ceil(radius_m / spec.cell_m)
        for bx, by in self._blocked_xy:
            rc = spec.world_to_cell(np.array([bx, by]))
            r0, r1 = max(rc[0] - r, 0), min(rc[0] + r + 1, spec.rows)
            c0, c1 = max(rc[1] - r, 0), min(rc[1] + r + 1, spec.cols)
            if r0 >= r1 or c0 >= c1:
                continue
            rr, cc = np.mgrid[r0:r1, c0:c1]
            cx = spec.origin_xy_m[0] + (cc + 0.5) * spec.cell_m
            cy = spec.origin_xy_m[1] + (rr + 0.5) * spec.cell_m
            mask[r0:r1, c0:c1] |= (cx - bx) ** 2 + (cy - by) ** 2 <= radius_m**2
        return mask

    def _plan(
        self, xy: NDArray[np.float64], yaw: float, target: NDArray[np.float64], rec: StepRecord
    ) -> PlanResult | None:
        self.occupancy.ensure_contains(np.stack([xy, target]), 1.0)
        try:
            res = self.local_planner.plan(
                self._obstacle_grid(), self.occupancy.spec, xy, yaw, target
            )
        except Exception as exc:  # out-of-map or malformed target: treat as no path
            rec.events.append(f"planner error: {exc!r}")
            return None
        rec.plan_status = res.status.value
        return res

    def _follow(self, plan: PlanResult, xy: NDArray[np.float64], yaw: float) -> AgentAction:
        """Turn a plan into an action of the configured space."""
        if self.config.actions.mode == "discrete":
            return (
                plan.action if plan.action is not DiscreteAction.STOP else DiscreteAction.TURN_LEFT
            )
        delta = plan.waypoint_xy - xy
        dist = float(np.hypot(*delta))
        if dist < 1e-6:
            return MoveBy(0.0, math.radians(self.config.actions.turn_deg))
        err = float(wrap_angle(math.atan2(float(delta[1]), float(delta[0])) - yaw))
        if abs(err) > math.radians(45.0):
            return MoveBy(0.0, err)
        return MoveBy(min(dist, self.config.actions.cruise_forward_m), err)

    def _line_free(self, a: NDArray[np.float64], b: NDArray[np.float64]) -> bool:
        """Whether the straight segment a-b stays on traversable cells."""
        spec = self.occupancy.spec
        free = self._free_grid()
        n = max(2, math.ceil(float(np.hypot(*(b - a))) / (0.5 * spec.cell_m)) + 1)
        pts = a[None, :] + np.linspace(0.0, 1.0, n)[:, None] * (b - a)[None, :]
        cells = spec.world_to_cell(pts)
        inside = spec.contains(cells)
        if not inside.all():
            return False
        ok = free[cells[:, 0], cells[:, 1]]
        # The start cell may lie in the inflated zone when the agent hugs a wall.
        return bool(ok[1:].all()) if n > 2 else bool(ok.all())

    def _approach(self, xy: NDArray[np.float64], yaw: float, rec: StepRecord) -> AgentAction | None:
        cfg = self.config
        est = self._estimate
        assert est is not None
        delta = est.target_xy - xy
        dist = float(np.hypot(*delta))
        if self.state is NavState.APPROACH:
            self._approach_steps += 1
            if self._approach_steps > cfg.approach.max_approach_steps:
                self._drop_estimate(rec, f"not reached in {cfg.approach.max_approach_steps} steps")
                return None
            arrived = self._arrived(dist, xy, yaw, est)
            if not arrived:
                rec.states.append(NavState.APPROACH)
                bearing_err = float(wrap_angle(math.atan2(float(delta[1]), float(delta[0])) - yaw))
                if dist <= cfg.approach.direct_drive_m and self._line_free(xy, est.target_xy):
                    return self._drive_direct(dist, bearing_err)
                plan = self._plan(xy, yaw, est.target_xy, rec)
                if plan is None or not plan.ok:
                    self._plan_failures += 1
                    if self._plan_failures >= cfg.cascade.max_plan_failures:
                        self._drop_estimate(rec, "unreachable (planner failed repeatedly)")
                        return None
                    return self._turn(math.radians(cfg.actions.turn_deg))
                self._plan_failures = 0
                if plan.reached:
                    # The planner's goal region is coarse; drive straight when we can.
                    return self._drive_direct(dist, bearing_err)
                return self._follow(plan, xy, yaw)
            self.state = NavState.ALIGN_HEADING
            self._align_steps = 0
        # ALIGN_HEADING
        rec.states.append(NavState.ALIGN_HEADING)
        err = float(wrap_angle(est.yaw_rad - yaw))
        self._align_steps += 1
        if cfg.actions.mode == "continuous":
            if (
                abs(err) <= math.radians(cfg.approach.heading_tolerance_deg)
                or self._align_steps > cfg.approach.max_align_steps
            ):
                return self._finish(xy, rec)
            return MoveBy(0.0, err)
        half = math.radians(cfg.actions.turn_deg) / 2.0
        if abs(err) <= half + 1e-9 or self._align_steps > cfg.approach.max_align_steps:
            return self._finish(xy, rec)
        return DiscreteAction.TURN_LEFT if err > 0 else DiscreteAction.TURN_RIGHT

    def _finish(self, xy: NDArray[np.float64], rec: StepRecord) -> AgentAction | None:
        """STOP at the estimate, after checking that the goal registers where we stand.

        The check re-runs verification on the short window (whose newest frame
        now looks along the estimated goal heading) and localizes the goal from
        that prediction. If the goal registers within ``confirm_tolerance_m`` of
        the agent, or the check cannot run (budget, fault), the agent stops;
        otherwise the estimate was wrong (a repeated texture, a premature
        acceptance): it is dropped, its place is remembered, and exploration
        resumes (returns None).
        """
        ap = self.config.approach
        est = self._estimate
        if (
            est is None
            or not ap.confirm_on_arrival
            or self._confirmations >= ap.max_confirmations
            or self.geometry_calls >= self.config.cascade.max_geometry_calls
        ):
            self.stop_reason = "aligned"
            return DiscreteAction.STOP
        self._confirmations += 1
        goal = self._goal
        assert goal is not None
        ncc = self._photometric_match()
        if ncc is not None and ncc < ap.photometric_min_ncc:
            self._rejected_xy.append((float(est.target_xy[0]), float(est.target_xy[1])))
            self._drop_estimate(
                rec,
                f"arrival check failed (the view here matches the goal photo with NCC {ncc:.2f} "
                f"< {ap.photometric_min_ncc})",
            )
            return None
        if ncc is not None:
            rec.events.append(f"arrival view matches the goal photo (NCC {ncc:.2f})")
        window = self.memory.short()
        rec.states.append(NavState.VERIFY)
        ver = self._call_geometry(rec, "confirm", lambda: self.verifier.verify(window.frames, goal))
        if ver is None:
            self.stop_reason = "aligned (unconfirmed: backend fault)"
            return DiscreteAction.STOP
        rec.s_conf, rec.verified = ver.s_conf, ver.accepted
        offset = math.inf
        if ver.accepted and ver.prediction is not None:
            try:
                loc = self.localizer.localize_prediction(window.frames, ver.prediction)
            except Exception as exc:  # a malformed prediction: treat as unconfirmed
                rec.events.append(f"arrival check failed: {exc!r}")
            else:
                if loc.goal_world_from_cam is not None:
                    offset = float(np.hypot(*(loc.goal_world_from_cam[:2, 3] - xy)))
        if offset <= ap.confirm_tolerance_m:
            rec.events.append(f"arrival confirmed: the goal registers {offset:.2f} m away")
            self.stop_reason = "aligned"
            return DiscreteAction.STOP
        why = ver.reason or f"the goal registers {offset:.2f} m away"
        self._rejected_xy.append((float(est.target_xy[0]), float(est.target_xy[1])))
        self._drop_estimate(rec, f"arrival check failed ({why})")
        return None

    def _arrived(self, dist: float, xy: NDArray[np.float64], yaw: float, est: GoalEstimate) -> bool:
        cfg = self.config
        if cfg.actions.mode == "continuous":
            return dist <= cfg.approach.arrive_tolerance_m
        step = cfg.actions.forward_step_m
        ahead = xy + step * np.array([math.cos(yaw), math.sin(yaw)])
        forward_helps = float(np.hypot(*(est.target_xy - ahead))) < dist - 1e-6
        # Within half a step nothing discrete gets closer; within discrete_stop_m,
        # stop unless a forward step along the current heading still helps.
        if dist <= step / 2.0:
            return True
        return dist <= cfg.approach.discrete_stop_m and not forward_helps

    def _drive_direct(self, dist: float, bearing_err: float) -> AgentAction:
        cfg = self.config
        if cfg.actions.mode == "continuous":
            return MoveBy(min(dist, cfg.actions.max_forward_m), bearing_err)
        half = math.radians(cfg.actions.turn_deg) / 2.0
        if abs(bearing_err) <= half:
            return DiscreteAction.MOVE_FORWARD
        return DiscreteAction.TURN_LEFT if bearing_err > 0 else DiscreteAction.TURN_RIGHT

    # ------------------------------------------------------------------ exploration
    def _explore(self, xy: NDArray[np.float64], yaw: float, rec: StepRecord) -> AgentAction:
        cfg = self.config
        for _ in range(3):
            target = self._explorer.choose_target(
                self.occupancy, self.planner, xy, yaw, self._obstacle_grid(), self._t
            )
            if target is None:
                break
            rec.frontier_xy = (float(target[0]), float(target[1]))
            if float(np.hypot(*(target - xy))) <= cfg.explore.frontier_reached_m:
                self._explorer.mark_reached()
                continue
            plan = self._plan(xy, yaw, target, rec)
            if plan is None or not plan.ok or plan.reached:
                self._explorer.report_failure(
                    cfg.explore.max_frontier_plan_failures,
                    reached=plan is not None and plan.reached,
                )
                continue
            self._no_frontier_turns = 0
            return self._follow(plan, xy, yaw)
        self._no_frontier_turns += 1
        rec.events.append("no reachable frontier")
        if self._blocked_xy:
            # nav2's "clear costmap" recovery: the cells marked after collisions may be
            # what cuts the agent off; forget them and re-plan next step.
            self._blocked_xy = []
            rec.events.append("cleared blocked cells")
        revisit = self._revisit_action(xy, yaw, rec)
        if revisit is not None:
            return revisit
        if self._no_frontier_turns > cfg.explore.no_frontier_turns:
            self.stop_reason = "stuck" if self.was_stuck else "nothing to explore"
            return DiscreteAction.STOP
        return self._turn(math.radians(cfg.actions.turn_deg))

    def _revisit_action(
        self, xy: NDArray[np.float64], yaw: float, rec: StepRecord
    ) -> AgentAction | None:
        """Everything is explored: go back to the most goal-like unscanned place and scan."""
        ex = self.config.explore
        for _ in range(3):
            if self._revisit is None:
                if self._revisits >= ex.max_revisits:
                    return None
                self._revisit = self._best_unscanned_place()
                if self._revisit is None:
                    return None
                self._revisits += 1
                rec.events.append(
                    f"revisit {self._revisits}/{ex.max_revisits}: "
                    f"({self._revisit[0]:.2f}, {self._revisit[1]:.2f})"
                )
            target = self._revisit
            if float(np.hypot(*(target - xy))) <= ex.frontier_reached_m:
                self._revisit = None
                if self._maybe_scan(xy, rec, "revisiting a goal-like place", revisit=True):
                    self._look_turns_left -= 1
                    rec.states.append(NavState.LOOK_AROUND)
                    return self._turn(math.radians(self.config.actions.turn_deg))
                continue
            plan = self._plan(xy, yaw, target, rec)
            if plan is not None and plan.ok and plan.reached:
                self._revisit = None
                if self._maybe_scan(xy, rec, "revisiting a goal-like place", revisit=True):
                    self._look_turns_left -= 1
                    rec.states.append(NavState.LOOK_AROUND)
                    return self._turn(math.radians(self.config.actions.turn_deg))
                continue
            if plan is None or not plan.ok:
                self._scans.append((float(target[0]), float(target[1])))  # give it up
                self._revisit = None
                continue
            self._no_frontier_turns = 0
            rec.frontier_xy = (float(target[0]), float(target[1]))
            return self._follow(plan, xy, yaw)
        return None

    def _best_unscanned_place(self) -> NDArray[np.float64] | None:
        spacing = self.config.explore.revisit_spacing_m
        best: tuple[float, tuple[float, float]] | None = None
        for r in self.trace:
            if r.gate_score is None:
                continue
            if any(math.dist(p, r.agent_xy) < spacing for p in self._scans):
                continue
            if best is None or r.gate_score > best[0]:
                best = (r.gate_score, r.agent_xy)
        return None if best is None else np.array(best[1], dtype=np.float64)


def _grey_grid(rgb: NDArray[np.uint8], n: int = 32) -> NDArray[np.float64] | None:
    """Zero-mean, unit-norm n x n block average of the grey image (None if flat or too small)."""
    h, w = rgb.shape[:2]
    if h < n or w < n:
        return None
    g = rgb.astype(np.float64).mean(axis=2)
    g = g[: h // n * n, : w // n * n].reshape(n, h // n, n, w // n).mean(axis=(1, 3))
    g -= g.mean()
    norm = float(np.linalg.norm(g))
    return g / norm if norm > 1e-9 else None


def _nearest_true(
    mask: NDArray[np.bool_], spec: GridSpec, xy: NDArray[np.float64], radius_m: float
) -> NDArray[np.float64] | None:
    """World centre of the True cell of ``mask`` nearest to ``xy`` within ``radius_m`` (None if none)."""
    r = math.ceil(radius_m / spec.cell_m)
    rc = spec.world_to_cell(xy)
    r0, r1 = max(rc[0] - r, 0), min(rc[0] + r + 1, spec.rows)
    c0, c1 = max(rc[1] - r, 0), min(rc[1] + r + 1, spec.cols)
    if r0 >= r1 or c0 >= c1:
        return None
    rr, cc = np.mgrid[r0:r1, c0:c1]
    cx = spec.origin_xy_m[0] + (cc + 0.5) * spec.cell_m
    cy = spec.origin_xy_m[1] + (rr + 0.5) * spec.cell_m
    d2 = (cx - xy[0]) ** 2 + (cy - xy[1]) ** 2
    ok = mask[r0:r1, c0:c1] & (d2 <= radius_m**2)
    if not ok.any():
        return None
    i = int(np.argmin(np.where(ok, d2, np.inf)))
    return np.array([cx.flat[i], cy.flat[i]], dtype=np.float64)


def _as_observation(obs: Observation | Mapping[str, Any], step: int) -> Observation:
    if isinstance(obs, Observation):
        return obs
    if isinstance(obs, Mapping):
        try:
            depth = obs["depth_m"] if "depth_m" in obs else obs["depth"]
            depth = np.asarray(depth, dtype=np.float32)
            if depth.ndim == 3 and depth.shape[2] == 1:
                depth = depth[..., 0]
            return Observation(
                rgb=np.asarray(obs["rgb"]),
                depth_m=depth,
                world_from_cam=np.asarray(obs["world_from_cam"], dtype=np.float64),
                intrinsics=obs["intrinsics"],
                step=int(obs.get("step", step)),
                collided=bool(obs.get("collided", False)),
            )
        except KeyError as exc:
            raise ShapeError(
                "observation",
                "a mapping with rgb, depth, world_from_cam, intrinsics",
                f"missing {exc}",
            ) from exc
    raise ShapeError("observation", "an Observation or a mapping", type(obs).__name__)


def _make_explorer(cfg: AgentConfig) -> Any:
    from anyimagenav.agent.explorer import Explorer

    return Explorer(cfg)
