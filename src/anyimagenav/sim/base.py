"""The simulator seam: the :class:`Simulator` protocol and the configs every simulator shares.

Any class with these methods is a simulator: the built-in
:class:`~anyimagenav.sim.mesh_sim.MeshSimulator`, the optional
:class:`~anyimagenav.sim.habitat.HabitatSimulator`, or a user's robot bridge.
Frames and units follow ``docs/conventions.md``: world Z-up in metres, OpenCV
camera axes, ``world_from_cam`` (4, 4) float64 poses, z-depth in metres with 0
marking invalid pixels.

The ground-truth accessors (:meth:`Simulator.agent_world_from_cam`,
:meth:`Simulator.geodesic_distance_m`, :meth:`Simulator.is_navigable`) exist
for evaluation only; an agent must not call them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Protocol, runtime_checkable

import numpy as np
from numpy.typing import ArrayLike, NDArray

from anyimagenav._validate import as_pose, check_image
from anyimagenav.actions import AgentAction, DiscreteAction, MoveBy
from anyimagenav.errors import ConfigError, ShapeError
from anyimagenav.sim.noise import NoiseConfig
from anyimagenav.types import CameraIntrinsics, Observation

if TYPE_CHECKING:
    from anyimagenav.sim.episode import Episode

__all__ = [
    "AgentBodyConfig",
    "AgentState",
    "DiscreteAction",
    "GoalImage",
    "MoveBy",
    "SensorConfig",
    "SimConfig",
    "Simulator",
    "camera_world_from_cam",
    "check_action",
    "resolve_move_by",
]


def _check_range(owner: str, name: str, value: float, lo: float, hi: float) -> None:
    if not (math.isfinite(value) and lo <= value <= hi):
        raise ConfigError(f"{owner}.{name} must be in [{lo}, {hi}], got {value}")


@dataclass(frozen=True, slots=True)
class SensorConfig:
    """The agent's RGB-D camera (one pinhole camera; RGB and depth share pixels)."""

    width: int = 256
    """Image width in pixels."""
    height: int = 256
    """Image height in pixels."""
    hfov_deg: float = 90.0
    """Horizontal field of view in degrees (Instance ImageNav v1 uses 79 at 640x480)."""
    height_m: float = 0.88
    """Camera height above the agent's floor point in metres (Instance ImageNav v1: 0.88)."""
    pitch_deg: float = 0.0
    """Initial camera pitch in degrees after ``reset``, positive looking up."""
    depth_min_m: float = 0.0
    """Depth below this is reported as 0 (invalid)."""
    depth_max_m: float = 10.0
    """Depth beyond this is reported as 0 (invalid); ``math.inf`` keeps every hit.
    (Habitat clips to its ``max_depth`` instead; a robot's sensor drops far returns.)"""
    depth_noise_std: float = 0.0
    """Multiplicative Gaussian depth noise: ``z * (1 + N(0, std))``. 0 disables it."""
    mipmap: bool = True
    """Pick a texture mip level from each pixel's footprint so distant textures do not alias."""
    supersample: int = 1
    """Render ``supersample**2`` rays per pixel and box-filter RGB (1 = off). Depth is
    taken from the centre-most sub-ray so it stays exact at the pixel centre only when
    ``supersample`` is odd."""

    def __post_init__(self) -> None:
        if not (isinstance(self.width, int) and isinstance(self.height, int)):
            raise ConfigError("SensorConfig.width and height must be integers")
        if not (1 <= self.width <= 8192 and 1 <= self.height <= 8192):
            raise ConfigError(
                f"SensorConfig: width and height must be in [1, 8192], got {self.width}x{self.height}"
            )
        _check_range("SensorConfig", "hfov_deg", self.hfov_deg, 1.0, 170.0)
        _check_range("SensorConfig", "height_m", self.height_m, 0.0, 10.0)
        _check_range("SensorConfig", "pitch_deg", self.pitch_deg, -89.0, 89.0)
        if not (math.isfinite(self.depth_min_m) and self.depth_min_m >= 0):
            raise ConfigError(f"SensorConfig.depth_min_m must be >= 0, got {self.depth_min_m}")
        if not (self.depth_max_m > self.depth_min_m):
            raise ConfigError(
                f"SensorConfig.depth_max_m must exceed depth_min_m, got {self.depth_max_m}"
            )
        _check_range("SensorConfig", "depth_noise_std", self.depth_noise_std, 0.0, 1.0)
        if not (isinstance(self.supersample, int) and 1 <= self.supersample <= 4):
            raise ConfigError(f"SensorConfig.supersample must be 1..4, got {self.supersample}")

    @property
    def intrinsics(self) -> CameraIntrinsics:
        """Pinhole intrinsics from ``width``, ``height`` and ``hfov_deg``."""
        return CameraIntrinsics.from_hfov(self.width, self.height, self.hfov_deg)


@dataclass(frozen=True, slots=True)
class AgentBodyConfig:
    """The agent's body: a vertical cylinder standing on the floor."""

    radius_m: float = 0.18
    """Cylinder radius; the agent never ends a step closer than this to an obstacle."""
    height_m: float = 1.0
    """Cylinder height; geometry above it (a high shelf) does not block the body."""
    max_climb_m: float = 0.1
    """Geometry lower than this above the floor (a rug, a threshold) does not block,
    and floor height may change by at most this much between cells."""

    def __post_init__(self) -> None:
        _check_range("AgentBodyConfig", "radius_m", self.radius_m, 0.01, 2.0)
        _check_range("AgentBodyConfig", "height_m", self.height_m, 0.05, 5.0)
        _check_range("AgentBodyConfig", "max_climb_m", self.max_climb_m, 0.0, 1.0)
        if self.max_climb_m >= self.height_m:
            raise ConfigError("AgentBodyConfig: max_climb_m must be below height_m")


@dataclass(frozen=True, slots=True)
class SimConfig:
    """Simulator settings: sensor, body, action step sizes and the random seed.

    Defaults follow habitat-lab's ImageNav/Instance ImageNav papers' settings
    (0.25 m forward, 30 degree turns and looks), pinned explicitly because
    habitat-lab's current ImageNav config silently uses 10 degree turns.
    """

    sensor: SensorConfig = field(default_factory=SensorConfig)
    """The agent's RGB-D camera."""
    body: AgentBodyConfig = field(default_factory=AgentBodyConfig)
    """The agent's collision cylinder."""
    forward_step_m: float = 0.25
    """Distance of ``MOVE_FORWARD``."""
    turn_deg: float = 30.0
    """Yaw change of ``TURN_LEFT`` / ``TURN_RIGHT``."""
    look_deg: float = 30.0
    """Pitch change of ``LOOK_UP`` / ``LOOK_DOWN``."""
    max_pitch_deg: float = 60.0
    """Camera pitch is clipped to [-max_pitch_deg, max_pitch_deg]."""
    max_forward_m: float = 0.5
    """:class:`MoveBy` forward distance is clipped to [-max_forward_m, max_forward_m]."""
    max_turn_deg: float = 180.0
    """:class:`MoveBy` turn is clipped to [-max_turn_deg, max_turn_deg]."""
    allow_sliding: bool = True
    """Slide along obstacles (Habitat's default); otherwise a blocked step stops at contact."""
    step_time_s: float = 0.1
    """Simulated time per step, for :attr:`Observation.timestamp_s`."""
    seed: int = 0
    """Seed of every noise model (combined with the episode id at ``reset``)."""
    noise: NoiseConfig = field(default_factory=NoiseConfig)
    """Sensor and motion noise models (:mod:`anyimagenav.sim.noise`); all off by default.
    ``NoiseConfig.preset("standard")`` gives habitat-like noise."""

    def __post_init__(self) -> None:
        if not isinstance(self.sensor, SensorConfig):
            raise ConfigError("SimConfig.sensor must be a SensorConfig")
        if not isinstance(self.body, AgentBodyConfig):
            raise ConfigError("SimConfig.body must be an AgentBodyConfig")
        if not isinstance(self.noise, NoiseConfig):
            raise ConfigError(
                "SimConfig.noise must be a NoiseConfig (NoiseConfig.preset('standard'), ...)"
            )
        _check_range("SimConfig", "forward_step_m", self.forward_step_m, 1e-3, 5.0)
        _check_range("SimConfig", "turn_deg", self.turn_deg, 0.01, 180.0)
        _check_range("SimConfig", "look_deg", self.look_deg, 0.01, 90.0)
        _check_range("SimConfig", "max_pitch_deg", self.max_pitch_deg, 0.0, 89.0)
        _check_range("SimConfig", "max_forward_m", self.max_forward_m, 1e-3, 5.0)
        _check_range("SimConfig", "max_turn_deg", self.max_turn_deg, 0.01, 180.0)
        _check_range("SimConfig", "step_time_s", self.step_time_s, 0.0, 3600.0)
        if not isinstance(self.seed, int) or self.seed < 0:
            raise ConfigError(f"SimConfig.seed must be a non-negative integer, got {self.seed}")
        if abs(self.sensor.pitch_deg) > self.max_pitch_deg:
            raise ConfigError("SimConfig: sensor.pitch_deg exceeds max_pitch_deg")


@dataclass(frozen=True, slots=True, eq=False)
class GoalImage:
    """The goal photo an episode gives the agent, with its ground truth for evaluation."""

    rgb: NDArray[np.uint8]
    """(H, W, 3) uint8 goal image."""
    intrinsics: CameraIntrinsics
    """Intrinsics of the goal camera (Instance ImageNav goals have their own hfov)."""
    world_from_cam_gt: NDArray[np.float64]
    """(4, 4) ground-truth goal camera pose; for evaluation only, never for the agent."""

    def __post_init__(self) -> None:
        rgb = check_image("rgb", self.rgb, channels=3, dtype=np.uint8)
        if (self.intrinsics.width, self.intrinsics.height) != (rgb.shape[1], rgb.shape[0]):
            raise ShapeError(
                "intrinsics",
                f"an image size of {rgb.shape[1]}x{rgb.shape[0]}",
                f"{self.intrinsics.width}x{self.intrinsics.height}",
            )
        object.__setattr__(
            self, "world_from_cam_gt", as_pose("world_from_cam_gt", self.world_from_cam_gt)
        )


@dataclass(frozen=True, slots=True)
class AgentState:
    """Where the agent stands: floor point, heading and camera pitch."""

    position_xyz: tuple[float, float, float]
    """Floor point under the body axis (world, metres)."""
    yaw_rad: float
    """Heading, counter-clockwise about +Z from +X."""
    pitch_rad: float = 0.0
    """Camera pitch, positive looking up."""


# Camera axes for yaw = 0, pitch = 0: optical axis (z) along world +X, image
# right (x) along world -Y, image down (y) along world -Z.
_CAM_AXES_AT_ZERO = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])


def camera_world_from_cam(
    position_xyz: ArrayLike, yaw_rad: float, pitch_rad: float = 0.0
) -> NDArray[np.float64]:
    """``world_from_cam`` of an upright OpenCV camera at ``position_xyz``.

    The optical axis points along heading ``yaw_rad`` (CCW from +X) raised by
    ``pitch_rad`` (positive up); the image x axis stays horizontal.

    Args:
        position_xyz: (3,) camera centre in world metres.
        yaw_rad: Heading in radians.
        pitch_rad: Elevation of the optical axis in radians.

    Returns:
        (4, 4) float64 pose.
    """
    p = np.asarray(position_xyz, dtype=np.float64).reshape(3)
    cy, sy = math.cos(yaw_rad), math.sin(yaw_rad)
    cp, sp = math.cos(pitch_rad), math.sin(pitch_rad)
    rz = np.array([[cy, -sy, 0.0], [sy, cy, 0.0], [0.0, 0.0, 1.0]])
    rx = np.array([[1.0, 0.0, 0.0], [0.0, cp, -sp], [0.0, sp, cp]])
    pose = np.eye(4)
    # Plain products of 3x3 matrices; no BLAS dispatch worth worrying about.
    pose[:3, :3] = rz @ _CAM_AXES_AT_ZERO @ rx
    pose[:3, 3] = p
    return pose


@runtime_checkable
class Simulator(Protocol):
    """What every simulator provides to the agent runner and the evaluator."""

    def reset(self, episode: Episode) -> Observation:
        """Place the agent at the episode's start and return the first observation.

        Raises:
            DegenerateInputError: The start or goal is not navigable, or the goal
                is unreachable from the start.
        """
        ...

    def step(self, action: AgentAction) -> Observation:
        """Apply one action and return the new observation.

        ``Observation.collided`` is True when the body did not move the full
        commanded displacement (Habitat's rule).

        Raises:
            ConfigError: Unknown action.
        """
        ...

    def goal_image(self) -> GoalImage:
        """The current episode's goal image with its ground-truth pose."""
        ...

    def agent_world_from_cam(self) -> NDArray[np.float64]:
        """Ground truth (evaluation only): the (4, 4) pose of the agent's camera."""
        ...

    def geodesic_distance_m(self, a_xy: ArrayLike, b_xy: ArrayLike) -> float:
        """Ground truth (evaluation only): shortest navigable path length, ``inf`` if none."""
        ...

    def is_navigable(self, xy: ArrayLike) -> bool:
        """Ground truth (evaluation only): whether the body fits standing at ``xy``."""
        ...


def check_action(action: object) -> AgentAction:
    """Return ``action`` if it is a :class:`DiscreteAction` or :class:`MoveBy`.

    Every simulator's ``step`` starts with it, so an int, a string or another
    enum fails the same way everywhere (a simulator author's first line of
    ``step``).

    Raises:
        ConfigError: Anything else (an int, a string, another enum).
    """
    if isinstance(action, (DiscreteAction, MoveBy)):
        return action
    raise ConfigError(
        f"action: expected a DiscreteAction or MoveBy, got {action!r} "
        f"(known discrete actions: {', '.join(a.name for a in DiscreteAction)})"
    )


def resolve_move_by(action: MoveBy, yaw_rad: float, config: SimConfig) -> tuple[float, float]:
    """What a :class:`MoveBy` does from heading ``yaw_rad``: turn first, then move.

    The turn is clipped to ``[-max_turn_deg, max_turn_deg]`` and added to the
    heading; the forward distance is clipped to ``[-max_forward_m, max_forward_m]``
    and driven along the *new* heading (negative backs away). The built-in and
    the Habitat simulators both step this way; a simulator of your own should too,
    so that agents behave the same in it.

    Args:
        action: The continuous action.
        yaw_rad: The agent's heading before the action (CCW from +X).
        config: The simulator's limits (``max_turn_deg``, ``max_forward_m``).

    Returns:
        ``(new_yaw_rad, forward_m)``: the displacement is
        ``forward_m * (cos(new_yaw), sin(new_yaw))`` in the world XY plane (the body
        then slides or stops at obstacles as the simulator's motion model says).
        ``new_yaw_rad`` is not wrapped; wrap it to [-pi, pi) once, when storing it.
    """
    lim = math.radians(config.max_turn_deg)
    yaw = yaw_rad + max(-lim, min(lim, action.turn_rad))
    forward = max(-config.max_forward_m, min(config.max_forward_m, action.forward_m))
    return yaw, forward
