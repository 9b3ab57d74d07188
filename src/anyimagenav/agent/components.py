"""Build the reference agent's components from an :class:`AgentConfig` (internal).

One place wires each setting to the components that read it, so that no copy
of a setting can drift (the action space into the planners and the motion
adapter, the body radius into the blocked-cell layer, the call budget into the
guard shared by the cascade and the arrival check).
"""

from __future__ import annotations

from dataclasses import dataclass

from anyimagenav.agent.config import AgentConfig
from anyimagenav.agent.explorer import Explorer
from anyimagenav.backends.base import FeatureBackend, GeometryBackend
from anyimagenav.localization import GeometryVerifier, KeyframeMemory, LastMeterLocalizer
from anyimagenav.localization.denoise import FrameDenoiser
from anyimagenav.localization.refiner import PoseRefiner
from anyimagenav.mapping.occupancy import OccupancyMap
from anyimagenav.mapping.scan_match import ScanMatcher
from anyimagenav.navigation import (
    ApproachController,
    ArrivalCheck,
    BlockedCells,
    CascadeController,
    Costmap,
    GeometryGuard,
    GoalEstimate,
    MapReset,
    MotionAdapter,
    ScanScheduler,
    StuckMonitor,
)
from anyimagenav.navigation.evidence import GoalEvidence
from anyimagenav.navigation.hold import HoldScheduler
from anyimagenav.planning.fmm import FMMPlanner, FMMPlannerConfig
from anyimagenav.planning.safe_fmm import SafeFMMPlanner

__all__ = ["AgentParts", "build_parts", "resolve_backends"]


@dataclass(slots=True, eq=False)
class AgentParts:
    """Every component of the reference agent."""

    verifier: GeometryVerifier
    localizer: LastMeterLocalizer
    refiner: PoseRefiner[GoalEstimate]
    planner: SafeFMMPlanner
    local_planner: SafeFMMPlanner | FMMPlanner
    memory: KeyframeMemory
    denoiser: FrameDenoiser
    holds: HoldScheduler
    evidence: GoalEvidence
    occupancy: OccupancyMap
    scan_matcher: ScanMatcher
    explorer: Explorer
    motion: MotionAdapter
    guard: GeometryGuard
    cascade: CascadeController[GoalEstimate]
    costmap: Costmap
    approach: ApproachController
    arrival: ArrivalCheck
    stuck: StuckMonitor
    scans: ScanScheduler
    map_reset: MapReset


def resolve_backends(
    cfg: AgentConfig, feature: FeatureBackend | None, geometry: GeometryBackend | None
) -> tuple[FeatureBackend, GeometryBackend]:
    """The given backend instances, or those ``cfg.backends`` names (built by registry key)."""
    if feature is None or geometry is None:
        from anyimagenav.backends import registry

        if feature is None:
            feature = registry.create_feature_backend(
                cfg.backends.feature, **cfg.backends.feature_options
            )
        if geometry is None:
            geometry = registry.create_geometry_backend(
                cfg.backends.geometry, **cfg.backends.geometry_options
            )
    return feature, geometry


def build_parts(cfg: AgentConfig, geometry_backend: GeometryBackend) -> AgentParts:
    """The components for ``cfg``, sharing one geometry backend."""
    verifier = GeometryVerifier(geometry_backend, cfg.verifier)
    localizer = LastMeterLocalizer(geometry_backend, config=cfg.localizer)
    refiner: PoseRefiner[GoalEstimate] = PoseRefiner(cfg.refiner)
    planner = SafeFMMPlanner(cfg.planner_config())
    # The local policy (Eq. 6, or SemExp's plain planner for the ablation); the safe
    # planner's distance field still scores the frontiers in both cases.
    local_planner: SafeFMMPlanner | FMMPlanner = (
        planner
        if cfg.local_planner == "safe"
        else FMMPlanner(FMMPlannerConfig(turn_angle_deg=cfg.actions.turn_deg))
    )
    occupancy = OccupancyMap(cfg.occupancy_config())
    motion = MotionAdapter(cfg.actions)
    cascade_cfg = cfg.cascade.for_backend(geometry_backend).for_steps(cfg.max_steps)
    guard = GeometryGuard(cascade_cfg)
    blocked = BlockedCells(
        cfg.stuck.blocked_radius_m,
        body_radius_m=cfg.body_radius_m,
        cell_m=cfg.occupancy.cell_m,
    )
    return AgentParts(
        verifier=verifier,
        localizer=localizer,
        refiner=refiner,
        planner=planner,
        local_planner=local_planner,
        # The long window is judged by the thresholds of the aligner that will align it.
        memory=KeyframeMemory(cfg.keyframes, alignment=localizer.aligner.config),
        denoiser=FrameDenoiser(cfg.denoise),
        evidence=GoalEvidence(cfg.evidence),
        holds=HoldScheduler(cfg.hold, can_hold=motion.continuous and cfg.denoise.enabled),
        occupancy=occupancy,
        scan_matcher=ScanMatcher(cfg.scan_match),
        explorer=Explorer(cfg),
        motion=motion,
        guard=guard,
        cascade=CascadeController(
            cascade_cfg,
            verifier,
            localizer,
            refiner,
            guard,
            scan_verify_every_steps=cfg.explore.scan_verify_every_steps,
        ),
        costmap=Costmap(occupancy, blocked, planner, local_planner),
        approach=ApproachController(cfg.approach, motion),
        arrival=ArrivalCheck(cfg.approach, verifier, localizer, guard, photometric=True),
        stuck=StuckMonitor(cfg.stuck, motion),
        scans=ScanScheduler(cfg.explore),
        map_reset=MapReset(cfg.map_reset),
    )
