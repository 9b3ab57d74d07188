"""The reference agent's configuration: one tree of frozen dataclasses.

Defaults are the paper's (Habitat ImageNav: 0.25 m forward steps, 30 degree
turns, m = 4, tau = 0.1, the Eq. 5 weights); backends are named by registry
key so a config stays plain data (``"handcrafted"`` features and the
``"weightfree"`` geometry backend need no model weights).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Any, Literal

from anyimagenav.errors import ConfigError
from anyimagenav.exploration.scorer import FrontierScorerConfig
from anyimagenav.localization.denoise import FrameDenoiserConfig
from anyimagenav.localization.keyframes import KeyframeMemoryConfig
from anyimagenav.localization.localizer import LastMeterLocalizerConfig
from anyimagenav.localization.refiner import PoseRefinerConfig
from anyimagenav.localization.verifier import GeometryVerifierConfig
from anyimagenav.mapping.occupancy import OccupancyMapConfig
from anyimagenav.mapping.relevance import RelevanceGateConfig, RelevanceMapConfig
from anyimagenav.mapping.scan_match import ScanMatchConfig
from anyimagenav.navigation.approach import ApproachConfig
from anyimagenav.navigation.cascade import CascadeConfig
from anyimagenav.navigation.evidence import EvidenceConfig
from anyimagenav.navigation.hold import HoldConfig
from anyimagenav.navigation.map_reset import MapResetConfig
from anyimagenav.navigation.motion import ActionConfig, ActionMode
from anyimagenav.navigation.scan import ExploreConfig
from anyimagenav.navigation.stuck import StuckConfig
from anyimagenav.navigation.target import TargetPlacementConfig
from anyimagenav.planning.safe_fmm import SafeFMMPlannerConfig

__all__ = [
    "ActionConfig",
    "ActionMode",
    "AgentConfig",
    "ApproachConfig",
    "BackendsConfig",
    "CascadeConfig",
    "EvidenceConfig",
    "ExploreConfig",
    "HoldConfig",
    "StuckConfig",
    "TargetPlacementConfig",
]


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
class AgentConfig:
    """Everything the reference agent needs, as data. Defaults are the paper's."""

    backends: BackendsConfig = field(default_factory=BackendsConfig)
    """Feature and geometry backends by registry key."""
    actions: ActionConfig = field(default_factory=ActionConfig)
    """Action space (discrete by default, as the paper's Habitat setting)."""
    keyframes: KeyframeMemoryConfig = field(default_factory=KeyframeMemoryConfig)
    """Short (m = 4) and long windows."""
    denoise: FrameDenoiserConfig = field(default_factory=lambda: FrameDenoiserConfig(enabled=False))
    """Multi-frame denoising of the keyframes; off by default (``{"denoise": {"enabled":
    true}}`` turns it on): it raises the weight-free registration's recall under sensor
    noise, but not the agent's success on the development split (docs/results.md).
    ``max_motion_m`` / ``max_motion_deg`` limit it to frames taken standing still (a
    :attr:`hold`)."""
    hold: HoldConfig = field(default_factory=lambda: HoldConfig(enabled=False))
    """Stand still and average frames where a noisy view almost registered (continuous
    actions only; needs ``denoise``). Off by default."""
    verifier: GeometryVerifierConfig = field(default_factory=GeometryVerifierConfig)
    """Eq. 7-8 weights and tau."""
    localizer: LastMeterLocalizerConfig = field(default_factory=LastMeterLocalizerConfig)
    """Localization gates."""
    refiner: PoseRefinerConfig = field(default_factory=PoseRefinerConfig)
    """Eq. 10 refinement (off for the ablation)."""
    occupancy: OccupancyMapConfig = field(default_factory=OccupancyMapConfig)
    scan_match: ScanMatchConfig = field(default_factory=lambda: ScanMatchConfig(enabled=False))
    """Odometry drift correction: each frame is matched to the occupancy map before it
    is fused, and every pose the agent uses is the corrected one
    (:class:`~anyimagenav.mapping.scan_match.ScanMatcher`). Off by default; turn it on
    (``{"scan_match": {"enabled": true}}``) for a robot whose pose comes from drifting
    odometry. Measured on the development splits under the standard noise (odometry
    drift included): SR 0.900 -> 0.917 and 0.800 -> 0.850; with exact odometry it
    still moves frames now and then and lost 4 of 81 clean episodes measured
    (docs/results.md, session 11)."""
    """Obstacle / explored grids."""
    planner: SafeFMMPlannerConfig = field(
        default_factory=lambda: SafeFMMPlannerConfig(window_margin_m=2.0)
    )
    """Eq. 6 local planner (a 2 m planning window margin keeps each step cheap). Its
    ``agent_radius_m`` and ``turn_angle_deg`` come from ``body_radius_m`` and
    ``actions.turn_deg`` (see :meth:`planner_config`)."""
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
    target: TargetPlacementConfig = field(default_factory=TargetPlacementConfig)
    """Where to drive for an estimate inside an obstacle (snap to free space)."""
    approach: ApproachConfig = field(default_factory=ApproachConfig)
    """Last-meter driving and heading alignment."""
    stuck: StuckConfig = field(default_factory=StuckConfig)
    """Stuck detection and recovery."""
    map_reset: MapResetConfig = field(default_factory=MapResetConfig)
    """With no frontier left and the map cutting the robot off from the places it drove
    through (drifting odometry, depth noise), forget the map beyond a metre and explore
    again (:class:`~anyimagenav.navigation.MapReset`); ``max_resets`` 0 disables it."""
    evidence: EvidenceConfig = field(default_factory=EvidenceConfig)
    """With nothing left to explore, drive to the best-supported registration of the
    episode and stop there instead of where the agent stands."""
    max_steps: int = 500
    """Step budget: STOP is returned at this step at the latest (habitat-lab ImageNav: 500)."""
    body_radius_m: float = 0.18
    """Radius of the agent's body, the one setting for it: passed down to the occupancy
    map's obstacle inflation, the safe planner's exclusion radius and the blocked-cell
    layer (see :meth:`occupancy_config`, :meth:`planner_config`); a simulator's body
    should use the same value. ``occupancy.agent_radius_m`` and ``planner.agent_radius_m``
    may only repeat it."""

    @classmethod
    def from_preset(cls, name: str) -> AgentConfig:
        """The configuration of a named run preset, e.g. ``"weightfree"``.

        The names are those of ``anyimagenav eval --config`` (see
        :data:`anyimagenav.agent.presets.PRESETS`); only the preset's agent part applies.

        Raises:
            ConfigError: Unknown preset name (the message lists the names).

        Example:
            >>> AgentConfig.from_preset("weightfree").cascade.gate_always_open
            True
        """
        from anyimagenav.agent.presets import agent_overrides
        from anyimagenav.overrides import apply_overrides

        return apply_overrides(cls(), agent_overrides(name), prefix="agent")

    def occupancy_config(self) -> OccupancyMapConfig:
        """``occupancy`` with the body radius passed down."""
        return replace(self.occupancy, agent_radius_m=self.body_radius_m)

    def planner_config(self) -> SafeFMMPlannerConfig:
        """``planner`` with the body radius and the action space's turn angle passed down."""
        return replace(
            self.planner, agent_radius_m=self.body_radius_m, turn_angle_deg=self.actions.turn_deg
        )

    def __post_init__(self) -> None:
        if self.max_steps < 1:
            raise ConfigError(f"AgentConfig.max_steps must be >= 1, got {self.max_steps}")
        if self.local_planner not in ("safe", "plain"):
            raise ConfigError(
                f"AgentConfig.local_planner must be 'safe' or 'plain', got {self.local_planner!r}"
            )
        if not (math.isfinite(self.body_radius_m) and self.body_radius_m > 0):
            raise ConfigError(
                f"AgentConfig.body_radius_m must be finite and > 0, got {self.body_radius_m}"
            )
        # A copy of the body radius elsewhere may only repeat it (or keep its default).
        for name, value, default in (
            ("occupancy", self.occupancy.agent_radius_m, OccupancyMapConfig().agent_radius_m),
            ("planner", self.planner.agent_radius_m, SafeFMMPlannerConfig().agent_radius_m),
        ):
            if value not in (default, self.body_radius_m):
                raise ConfigError(
                    f"AgentConfig.{name}.agent_radius_m = {value} differs from body_radius_m = "
                    f"{self.body_radius_m}: set AgentConfig.body_radius_m (one setting for the body)"
                )
        turn = self.planner.turn_angle_deg
        if turn not in (SafeFMMPlannerConfig().turn_angle_deg, self.actions.turn_deg):
            raise ConfigError(
                f"AgentConfig.planner.turn_angle_deg = {turn} differs from actions.turn_deg = "
                f"{self.actions.turn_deg}: set ActionConfig.turn_deg (one setting for the turn)"
            )
        if (
            self.hold.enabled
            and self.denoise.enabled
            and self.denoise.previous_frames < self.hold.frames
        ):
            raise ConfigError(
                f"AgentConfig: hold.frames = {self.hold.frames} needs denoise.previous_frames >= "
                f"{self.hold.frames} (got {self.denoise.previous_frames}) to average the held frames"
            )
        self.planner_config()  # the planner's own checks (e.g. body radius < safe radius)
