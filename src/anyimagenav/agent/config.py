"""The reference agent's configuration: one tree of frozen dataclasses.

Defaults are the paper's (Habitat ImageNav: 0.25 m forward steps, 30 degree
turns, m = 4, tau = 0.1, the Eq. 5 weights); backends are named by registry
key so a config stays plain data (``"handcrafted"`` features and the
``"weightfree"`` geometry backend need no model weights).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Literal

from anyimagenav.errors import ConfigError
from anyimagenav.exploration.scorer import FrontierScorerConfig
from anyimagenav.localization.keyframes import KeyframeMemoryConfig
from anyimagenav.localization.localizer import LastMeterLocalizerConfig
from anyimagenav.localization.refiner import PoseRefinerConfig
from anyimagenav.localization.verifier import GeometryVerifierConfig
from anyimagenav.mapping.occupancy import OccupancyMapConfig
from anyimagenav.mapping.relevance import RelevanceGateConfig, RelevanceMapConfig
from anyimagenav.planning.safe_fmm import SafeFMMPlannerConfig

__all__ = [
    "ActionConfig",
    "AgentConfig",
    "ApproachConfig",
    "BackendsConfig",
    "CascadeConfig",
    "ExploreConfig",
    "StuckConfig",
]

ActionMode = Literal["discrete", "continuous"]


def _positive(owner: str, name: str, value: float, *, zero_ok: bool = False) -> None:
    ok = math.isfinite(value) and (value >= 0 if zero_ok else value > 0)
    if not ok:
        raise ConfigError(
            f"{owner}.{name} must be finite and {'>=' if zero_ok else '>'} 0, got {value}"
        )


@dataclass(frozen=True, slots=True)
class BackendsConfig:
    """Which backends the agent builds, by registry key (see :mod:`anyimagenav.backends.registry`)."""

    feature: str = "handcrafted"
    """Dense feature backend for the relevance map (weight-free default)."""
    geometry: str = "weightfree"
    """Multi-view geometry backend for verification and localization (weight-free default)."""
    feature_options: dict[str, Any] = field(default_factory=dict)
    """Keyword arguments for the feature backend's constructor."""
    geometry_options: dict[str, Any] = field(default_factory=dict)
    """Keyword arguments for the geometry backend's constructor."""

    def __post_init__(self) -> None:
        if not (isinstance(self.feature, str) and self.feature):
            raise ConfigError("BackendsConfig.feature must be a registry key")
        if not (isinstance(self.geometry, str) and self.geometry):
            raise ConfigError("BackendsConfig.geometry must be a registry key")


@dataclass(frozen=True, slots=True)
class ActionConfig:
    """The action space the agent emits."""

    mode: ActionMode = "discrete"
    """"discrete" (habitat-lab's actions, the paper's setting) or "continuous"
    (:class:`~anyimagenav.actions.MoveBy` everywhere; the last meter drives onto the
    estimated pose and turns to its yaw)."""
    forward_step_m: float = 0.25
    """MOVE_FORWARD distance of the simulator or robot (discrete mode)."""
    turn_deg: float = 30.0
    """TURN_LEFT / TURN_RIGHT angle (discrete mode). The final heading error is up to half of it."""
    max_forward_m: float = 0.5
    """Largest forward distance one MoveBy may ask for (continuous mode; the simulator clips to its own)."""
    max_turn_deg: float = 180.0
    """Largest turn one MoveBy may ask for (continuous mode)."""
    cruise_forward_m: float = 0.25
    """Forward distance per MoveBy while following the planner (continuous mode)."""

    def __post_init__(self) -> None:
        if self.mode not in ("discrete", "continuous"):
            raise ConfigError(
                f"ActionConfig.mode must be 'discrete' or 'continuous', got {self.mode!r}"
            )
        for name in (
            "forward_step_m",
            "turn_deg",
            "max_forward_m",
            "max_turn_deg",
            "cruise_forward_m",
        ):
            _positive("ActionConfig", name, getattr(self, name))
        if self.turn_deg >= 180 or self.max_turn_deg > 180:
            raise ConfigError("ActionConfig: turn_deg must be < 180 and max_turn_deg <= 180")
        if self.cruise_forward_m > self.max_forward_m:
            raise ConfigError("ActionConfig: cruise_forward_m must not exceed max_forward_m")


@dataclass(frozen=True, slots=True)
class ExploreConfig:
    """Look-around and frontier exploration."""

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
    """A frontier counts as reached (and is dropped) within this distance."""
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
    no_frontier_turns: int = 12
    """With no frontier left, turn in place this many steps before giving up (STOP)."""

    def __post_init__(self) -> None:
        if (
            min(self.look_around_turns, self.no_frontier_turns, self.max_scans, self.max_revisits)
            < 0
        ):
            raise ConfigError("ExploreConfig: turn, scan and revisit counts must be >= 0")
        if self.scan_verify_every_steps < 1:
            raise ConfigError("ExploreConfig.scan_verify_every_steps must be >= 1")
        _positive("ExploreConfig", "scan_spacing_m", self.scan_spacing_m, zero_ok=True)
        _positive("ExploreConfig", "revisit_spacing_m", self.revisit_spacing_m, zero_ok=True)
        if self.max_frontier_plan_failures < 1 or self.frontier_every_steps < 1:
            raise ConfigError(
                "ExploreConfig: max_frontier_plan_failures and frontier_every_steps must be >= 1"
            )
        _positive("ExploreConfig", "frontier_min_size_m", self.frontier_min_size_m, zero_ok=True)
        if self.max_frontier_distance_m is not None:
            _positive("ExploreConfig", "max_frontier_distance_m", self.max_frontier_distance_m)
        _positive("ExploreConfig", "frontier_reached_m", self.frontier_reached_m)


@dataclass(frozen=True, slots=True)
class CascadeConfig:
    """When the geometry backend is called (the gate exists to keep calls rare)."""

    verify_cooldown_steps: int = 2
    """After a rejected verification, wait this many steps before verifying again."""
    fault_cooldown_steps: int = 5
    """After a backend fault (exception, timeout, non-finite output), wait this many steps."""
    refine_every_steps: int = 1
    """During the approach, re-evaluate S_conf every this many steps (paper: every step)."""
    max_geometry_calls: int = 150
    """Hard budget of geometry-backend calls per episode (verification + localization)."""
    geometry_timeout_s: float | None = 10.0
    """A call that takes longer is treated as a fault and its result discarded
    (Python cannot pre-empt a running call; a robot should also bound it inside the backend)."""
    retry_after_steps: int = 8
    """A failed localization blocks retries at the same or lower S_conf; after this many
    steps (the window has changed) any confidence may retry."""
    snap_radius_m: float = 0.5
    """An estimate inside an obstacle is moved to the nearest traversable cell within this, or rejected."""
    max_plan_failures: int = 8
    """Consecutive planning failures toward the estimate before it is dropped (back to EXPLORE)."""
    short_window_fallback: bool = False
    """When the long window is rejected, try the verification's own registration.
    Off by default: measured with the weight-free backend, the long window's
    rejections were mostly right (the short window had registered a repeated
    texture 3 m away with high confidence)."""
    gate_always_open: bool = False
    """Ignore S_rel and verify whenever the cooldown allows (an ablation; costs many calls)."""

    def __post_init__(self) -> None:
        for name in ("verify_cooldown_steps", "fault_cooldown_steps", "retry_after_steps"):
            if getattr(self, name) < 0:
                raise ConfigError(f"CascadeConfig.{name} must be >= 0")
        if self.refine_every_steps < 1 or self.max_geometry_calls < 0 or self.max_plan_failures < 1:
            raise ConfigError(
                "CascadeConfig: refine_every_steps >= 1, max_geometry_calls >= 0, max_plan_failures >= 1"
            )
        if self.geometry_timeout_s is not None:
            _positive("CascadeConfig", "geometry_timeout_s", self.geometry_timeout_s)
        _positive("CascadeConfig", "snap_radius_m", self.snap_radius_m, zero_ok=True)


@dataclass(frozen=True, slots=True)
class ApproachConfig:
    """Driving onto the estimate and aligning the heading."""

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
    if not, drop the estimate and explore on."""
    confirm_tolerance_m: float = 0.5
    """The arrival check passes when the goal registers within this of the agent."""
    photometric_min_ncc: float = 0.9
    """Continuous mode, same camera for goal and agent: before the geometric arrival
    check, the current view must match the goal photo with at least this normalised
    cross-correlation (32 x 32 grey grid); -1 disables it."""
    max_confirmations: int = 3
    """Arrival checks per episode; after that the agent stops without checking."""
    max_align_steps: int = 12
    """Heading-alignment steps before STOP regardless."""
    max_approach_steps: int = 150
    """Approach steps toward one estimate before it is dropped (back to EXPLORE)."""

    def __post_init__(self) -> None:
        for name in (
            "direct_drive_m",
            "arrive_tolerance_m",
            "heading_tolerance_deg",
            "discrete_stop_m",
        ):
            _positive("ApproachConfig", name, getattr(self, name))
        _positive("ApproachConfig", "confirm_tolerance_m", self.confirm_tolerance_m)
        if not -1.0 <= self.photometric_min_ncc <= 1.0:
            raise ConfigError("ApproachConfig.photometric_min_ncc must be in [-1, 1]")
        if self.max_confirmations < 0:
            raise ConfigError("ApproachConfig.max_confirmations must be >= 0")
        if self.max_align_steps < 1 or self.max_approach_steps < 1:
            raise ConfigError("ApproachConfig: max_align_steps and max_approach_steps must be >= 1")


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
    """Continuous mode: back away this far after the turn... before it (discrete mode cannot)."""

    def __post_init__(self) -> None:
        if self.window_steps < 2 or self.collisions_in_row < 1 or self.max_recoveries < 0:
            raise ConfigError(
                "StuckConfig: window_steps >= 2, collisions_in_row >= 1, max_recoveries >= 0"
            )
        for name in ("min_displacement_m", "blocked_radius_m", "turn_deg"):
            _positive("StuckConfig", name, getattr(self, name))
        _positive("StuckConfig", "back_away_m", self.back_away_m, zero_ok=True)


@dataclass(frozen=True, slots=True)
class AgentConfig:
    """Everything the reference agent needs, as data. Defaults are the paper's."""

    backends: BackendsConfig = field(default_factory=BackendsConfig)
    """Feature and geometry backends by registry key."""
    actions: ActionConfig = field(default_factory=ActionConfig)
    """Action space (discrete by default, as the paper's Habitat setting)."""
    keyframes: KeyframeMemoryConfig = field(default_factory=KeyframeMemoryConfig)
    """Short (m = 4) and long windows."""
    verifier: GeometryVerifierConfig = field(default_factory=GeometryVerifierConfig)
    """Eq. 7-8 weights and tau."""
    localizer: LastMeterLocalizerConfig = field(default_factory=LastMeterLocalizerConfig)
    """Localization gates."""
    refiner: PoseRefinerConfig = field(default_factory=PoseRefinerConfig)
    """Eq. 10 refinement (off for the ablation)."""
    occupancy: OccupancyMapConfig = field(default_factory=OccupancyMapConfig)
    """Obstacle / explored grids."""
    planner: SafeFMMPlannerConfig = field(
        default_factory=lambda: SafeFMMPlannerConfig(window_margin_m=2.0)
    )
    """Eq. 6 local planner (a 2 m planning window margin keeps each step cheap)."""
    local_planner: Literal["safe", "plain"] = "safe"
    """``"safe"``: the paper's SafeFMMPlanner (Eq. 6) drives; ``"plain"``: SemExp's
    FMMPlanner does (the ablation row "w/o safe FMMPlanner")."""
    relevance: RelevanceMapConfig = field(default_factory=RelevanceMapConfig)
    """Eq. 1-4 relevance map and the gate score it computes."""
    gate: RelevanceGateConfig = field(default_factory=RelevanceGateConfig)
    """When S_rel (or the view score) opens verification."""
    scorer: FrontierScorerConfig = field(default_factory=FrontierScorerConfig)
    """Eq. 5 weights (paper defaults) and hysteresis."""
    explore: ExploreConfig = field(default_factory=ExploreConfig)
    """Look-around and frontier handling."""
    cascade: CascadeConfig = field(default_factory=CascadeConfig)
    """When and how often the geometry backend runs."""
    approach: ApproachConfig = field(default_factory=ApproachConfig)
    """Last-meter driving and heading alignment."""
    stuck: StuckConfig = field(default_factory=StuckConfig)
    """Stuck detection and recovery."""
    max_steps: int = 500
    """Step budget: STOP is returned at this step at the latest (habitat-lab ImageNav: 500)."""

    def __post_init__(self) -> None:
        if self.max_steps < 1:
            raise ConfigError(f"AgentConfig.max_steps must be >= 1, got {self.max_steps}")
        if self.local_planner not in ("safe", "plain"):
            raise ConfigError(
                f"AgentConfig.local_planner must be 'safe' or 'plain', got {self.local_planner!r}"
            )
        if self.verifier.m != self.keyframes.short_m:
            raise ConfigError(
                f"AgentConfig: verifier.m ({self.verifier.m}) != keyframes.short_m "
                f"({self.keyframes.short_m})"
            )
