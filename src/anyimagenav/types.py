"""Shared vocabulary: camera intrinsics, the per-step observation, the agent seam.

Frames and units follow ``docs/conventions.md``: world is Z-up in metres,
cameras use OpenCV axes (x right, y down, z forward), poses are 4x4 float64
``world_from_cam`` (camera-to-world) matrices, depth is z-depth in metres with
0 marking invalid pixels.
"""

from __future__ import annotations

import math
import numbers
from dataclasses import dataclass, field
from typing import Protocol, runtime_checkable

import numpy as np
from numpy.typing import NDArray

from anyimagenav._validate import as_array, as_pose, check_image
from anyimagenav.actions import AgentAction
from anyimagenav.errors import ConfigError, ShapeError

__all__ = ["Agent", "CameraIntrinsics", "Observation"]


@dataclass(frozen=True, slots=True)
class CameraIntrinsics:
    """Pinhole intrinsics in pixels for an image of ``width`` x ``height``.

    Pixel ``(u, v)`` has its centre at ``(u + 0.5, v + 0.5)`` in the continuous
    image plane, so a ray through the centre of the image has ``u = cx = W/2``.
    """

    fx: float
    """Focal length along image x (pixels)."""
    fy: float
    """Focal length along image y (pixels)."""
    cx: float
    """Principal point x (pixels, continuous coordinates)."""
    cy: float
    """Principal point y (pixels, continuous coordinates)."""
    width: int
    """Image width W (pixels)."""
    height: int
    """Image height H (pixels)."""

    def __post_init__(self) -> None:
        for name in ("fx", "fy", "cx", "cy"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, numbers.Real):
                raise ConfigError(f"CameraIntrinsics.{name} must be a real number, got {value!r}")
            if not math.isfinite(value):
                raise ConfigError(f"CameraIntrinsics.{name} must be finite, got {value}")
        if self.fx <= 0 or self.fy <= 0:
            raise ConfigError(
                f"CameraIntrinsics: focal lengths must be > 0, got fx={self.fx}, fy={self.fy}"
            )
        for name in ("width", "height"):
            value = getattr(self, name)
            whole = isinstance(value, numbers.Integral) or (
                isinstance(value, numbers.Real)
                and math.isfinite(value)
                and float(value).is_integer()
            )
            if isinstance(value, bool) or not whole:
                raise ConfigError(
                    f"CameraIntrinsics.{name} must be a whole number of pixels, got {value!r}"
                )
            object.__setattr__(self, name, int(value))
        if self.width <= 0 or self.height <= 0:
            raise ConfigError(
                f"CameraIntrinsics: width and height must be > 0, got {self.width}x{self.height}"
            )

    @classmethod
    def from_hfov(cls, width: int, height: int, hfov_deg: float) -> CameraIntrinsics:
        """Square-pixel intrinsics from a horizontal field of view.

        ``fx = fy = (W/2) / tan(hfov/2)``, ``cx = W/2``, ``cy = H/2``, which
        reproduces Habitat's pinhole camera exactly.

        Args:
            width: Image width in pixels.
            height: Image height in pixels.
            hfov_deg: Horizontal field of view in degrees, in (0, 180).

        Raises:
            ConfigError: If ``hfov_deg`` is outside (0, 180) or a size is not positive.
        """
        if not 0.0 < hfov_deg < 180.0:
            raise ConfigError(f"hfov_deg must be in (0, 180), got {hfov_deg}")
        f = (width / 2.0) / math.tan(math.radians(hfov_deg) / 2.0)
        return cls(
            fx=f, fy=f, cx=width / 2.0, cy=height / 2.0, width=int(width), height=int(height)
        )

    @property
    def hfov_deg(self) -> float:
        """Horizontal field of view in degrees."""
        return math.degrees(2.0 * math.atan2(self.width / 2.0, self.fx))

    @property
    def vfov_deg(self) -> float:
        """Vertical field of view in degrees."""
        return math.degrees(2.0 * math.atan2(self.height / 2.0, self.fy))

    @property
    def K(self) -> NDArray[np.float64]:
        """The 3x3 calibration matrix ``[[fx, 0, cx], [0, fy, cy], [0, 0, 1]]``."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    def scaled(self, width: int, height: int) -> CameraIntrinsics:
        """Intrinsics of the same camera resampled to ``width`` x ``height`` pixels."""
        sx, sy = width / self.width, height / self.height
        return CameraIntrinsics(
            fx=self.fx * sx,
            fy=self.fy * sy,
            cx=self.cx * sx,
            cy=self.cy * sy,
            width=width,
            height=height,
        )


@dataclass(frozen=True, slots=True, eq=False)
class Observation:
    """One RGB-D frame with its pose: the agent's input at step ``t``.

    Arrays are validated at construction (shapes, dtypes, a rigid pose); depth
    values that are NaN, inf or negative are *invalid pixels* and are replaced
    by 0 in the stored copy, as Habitat marks missing depth.
    """

    rgb: NDArray[np.uint8]
    """(H, W, 3) uint8 colour image."""
    depth_m: NDArray[np.float32]
    """(H, W) float32 z-depth in metres; 0 = invalid."""
    world_from_cam: NDArray[np.float64]
    """(4, 4) camera-to-world pose, OpenCV camera axes, world Z-up."""
    intrinsics: CameraIntrinsics
    """Pinhole intrinsics matching ``rgb``'s size."""
    step: int = 0
    """Step index within the episode."""
    timestamp_s: float = 0.0
    """Acquisition time in seconds (simulated time for the built-in simulator)."""
    collided: bool = False
    """Whether the action that produced this frame was blocked by geometry."""
    info: dict[str, object] = field(default_factory=dict)
    """Free-form extras a simulator or robot bridge may attach."""

    def __post_init__(self) -> None:
        rgb = check_image("rgb", self.rgb, channels=3, dtype=np.uint8)
        depth = check_image("depth_m", self.depth_m, channels=None)
        if depth.shape != rgb.shape[:2]:
            raise ShapeError("depth_m", f"shape {rgb.shape[:2]} (same as rgb)", depth.shape)
        if not np.issubdtype(depth.dtype, np.floating):
            raise ShapeError("depth_m", "a floating-point array (metres)", depth.dtype)
        depth32 = np.asarray(depth, dtype=np.float32)
        bad = ~np.isfinite(depth32) | (depth32 < 0)
        if bad.any():
            depth32 = np.where(bad, np.float32(0.0), depth32).astype(np.float32)
        object.__setattr__(self, "depth_m", depth32)
        object.__setattr__(self, "world_from_cam", as_pose("world_from_cam", self.world_from_cam))
        if (self.intrinsics.width, self.intrinsics.height) != (rgb.shape[1], rgb.shape[0]):
            raise ShapeError(
                "intrinsics",
                f"an image size of {rgb.shape[1]}x{rgb.shape[0]} (from rgb)",
                f"{self.intrinsics.width}x{self.intrinsics.height}",
            )
        as_array("timestamp_s", self.timestamp_s, ())

    @property
    def height(self) -> int:
        """Image height H in pixels."""
        return int(self.rgb.shape[0])

    @property
    def width(self) -> int:
        """Image width W in pixels."""
        return int(self.rgb.shape[1])


@runtime_checkable
class Agent(Protocol):
    """What a navigating agent is to a simulator loop: habitat-lab's ``reset`` / ``act``.

    The reference :class:`~anyimagenav.agent.AnyImageNavAgent` is one; so is any class of
    yours with these two methods (no base class to inherit).
    :func:`anyimagenav.eval.episode.run_episode` runs and scores any ``Agent``.
    """

    def reset(
        self, goal_image: NDArray[np.uint8], goal_intrinsics: CameraIntrinsics | None = None
    ) -> None:
        """Start an episode toward ``goal_image`` ((H, W, 3) uint8, intrinsics if known)."""

    def act(self, observation: Observation) -> AgentAction:
        """The next action for ``observation`` (``DiscreteAction.STOP`` ends the episode)."""
