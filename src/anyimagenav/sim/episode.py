"""The episode types: ImageNav and Instance ImageNav episodes and their task settings.

An episode holds the start (floor point and heading), the ground-truth goal
camera (``goal_world_from_cam`` and its intrinsics), the geodesic start-goal
distance and a difficulty bin (easy 1.5-3 m, medium 3-5 m, hard 5-10 m), all
in our Z-up frame (``docs/conventions.md``).

Generation lives in :mod:`anyimagenav.sim.episode_gen`, the JSON file in
:mod:`anyimagenav.sim.episode_file` and habitat-lab's readers in
:mod:`anyimagenav.sim.habitat_episodes`; this module holds only the types, so
that every simulator (ours, Habitat, a user's) can import them alone.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from anyimagenav._validate import as_array, as_pose
from anyimagenav.errors import ConfigError, DegenerateInputError
from anyimagenav.sim.scene import SceneRef
from anyimagenav.types import CameraIntrinsics

__all__ = [
    "DIFFICULTY_RANGES_M",
    "Episode",
    "GoalCameraConfig",
    "ImageNavEpisode",
    "InstanceImageNavEpisode",
    "TaskSettings",
    "difficulty_of",
    "make_episode",
]

DIFFICULTY_RANGES_M: dict[str, tuple[float, float]] = {
    "easy": (1.5, 3.0),
    "medium": (3.0, 5.0),
    "hard": (5.0, 10.0),
}
"""Geodesic start-goal distance bins (Mezghani et al.'s ImageNav split)."""


def difficulty_of(geodesic_m: float) -> str:
    """``"easy"``, ``"medium"``, ``"hard"`` or ``"extra"`` (beyond 10 m or below 1.5 m)."""
    for name, (lo, hi) in DIFFICULTY_RANGES_M.items():
        if lo <= geodesic_m < hi:
            return name
    return "extra"


@dataclass(frozen=True, slots=True)
class GoalCameraConfig:
    """The camera that takes an ImageNav goal photo, when it is not the agent's own.

    habitat-lab's ImageNav renders the goal with the agent's camera; a goal photo from
    a person or another robot has its own field of view, height and colour rendering.
    ``hfov_deg`` and ``height_m`` shape ImageNav episodes at generation
    (:func:`~anyimagenav.sim.generate_episodes`: the goal pose and intrinsics are stored
    in the episode); Instance ImageNav goals draw their own hfov and height per episode
    and ignore them. ``exposure_ev``, ``white_balance_rgb``, ``gamma`` and
    ``jpeg_quality`` (a phone's photo, sent as a JPEG) are applied by the simulator, in
    that order, when it renders the goal photo of either task.
    """

    hfov_deg: float | None = None
    """Goal camera horizontal field of view in degrees; None: the agent's."""
    height_m: float | None = None
    """Goal camera height above the floor in metres; None: the agent's camera height."""
    exposure_ev: float = 0.0
    """Exposure of the goal photo relative to the rendering, in stops (+1 = twice as bright)."""
    white_balance_rgb: tuple[float, float, float] = (1.0, 1.0, 1.0)
    """Per-channel gains of the goal photo (red, green, blue)."""
    gamma: float = 1.0
    """Tone curve of the goal camera, applied after the exposure and white balance:
    ``out = 255 (in / 255) ** (1 / gamma)`` (1: the renderer's own)."""
    jpeg_quality: int | None = None
    """The goal photo as a JPEG file of this quality (1-100) would decode, applied
    last; None: no compression."""

    def __post_init__(self) -> None:
        if self.hfov_deg is not None and not (
            isinstance(self.hfov_deg, (int, float)) and 1.0 <= self.hfov_deg <= 170.0
        ):
            raise ConfigError(
                f"GoalCameraConfig.hfov_deg must be in [1, 170] or None, got {self.hfov_deg!r}"
            )
        if self.height_m is not None and not (
            isinstance(self.height_m, (int, float)) and 0.0 <= self.height_m <= 10.0
        ):
            raise ConfigError(
                f"GoalCameraConfig.height_m must be in [0, 10] or None, got {self.height_m!r}"
            )
        if not (isinstance(self.exposure_ev, (int, float)) and abs(self.exposure_ev) <= 10):
            raise ConfigError(
                f"GoalCameraConfig.exposure_ev must be in [-10, 10], got {self.exposure_ev!r}"
            )
        wb = self.white_balance_rgb
        try:
            gains = tuple(float(g) for g in wb)
        except (TypeError, ValueError) as exc:
            raise ConfigError(
                f"GoalCameraConfig.white_balance_rgb must be 3 numbers, got {wb!r}"
            ) from exc
        if len(gains) != 3 or not all(math.isfinite(g) and 0 < g <= 10 for g in gains):
            raise ConfigError(
                f"GoalCameraConfig.white_balance_rgb must be 3 gains in (0, 10], got {wb!r}"
            )
        object.__setattr__(self, "white_balance_rgb", gains)
        if not (
            isinstance(self.gamma, (int, float))
            and not isinstance(self.gamma, bool)
            and 0.2 <= self.gamma <= 5.0
        ):
            raise ConfigError(f"GoalCameraConfig.gamma must be in [0.2, 5], got {self.gamma!r}")
        q = self.jpeg_quality
        if q is not None and not (isinstance(q, int) and not isinstance(q, bool) and 1 <= q <= 100):
            raise ConfigError(
                f"GoalCameraConfig.jpeg_quality must be an integer in [1, 100] or None, got {q!r}"
            )

    @property
    def is_default(self) -> bool:
        """True for the agent's own camera with unchanged colours."""
        return self == GoalCameraConfig()


@dataclass(frozen=True, slots=True)
class TaskSettings:
    """Task settings pinned with every episode (habitat-lab's defaults drift)."""

    task: str = "imagenav"
    """``"imagenav"`` or ``"instance_imagenav"``."""
    success_distance_m: float = 1.0
    """STOP within this 2-D distance of the goal camera counts as success."""
    max_steps: int = 500
    """Step budget (Instance ImageNav v1 uses 1000)."""
    goal_camera: GoalCameraConfig = field(default_factory=GoalCameraConfig)
    """The camera of the goal photo (default: the agent's own, as habitat-lab's ImageNav)."""

    def __post_init__(self) -> None:
        if self.task not in ("imagenav", "instance_imagenav"):
            raise ConfigError(
                f"TaskSettings.task must be imagenav or instance_imagenav, got {self.task!r}"
            )
        if not (math.isfinite(self.success_distance_m) and self.success_distance_m > 0):
            raise ConfigError("TaskSettings.success_distance_m must be > 0")
        if not (isinstance(self.max_steps, int) and self.max_steps > 0):
            raise ConfigError("TaskSettings.max_steps must be a positive integer")
        if not isinstance(self.goal_camera, GoalCameraConfig):
            raise ConfigError("TaskSettings.goal_camera must be a GoalCameraConfig")

    @classmethod
    def for_task(cls, task: str) -> TaskSettings:
        """The papers' settings: 1.0 m success; 500 steps (ImageNav) or 1000 (Instance)."""
        return cls(task=task, max_steps=1000 if task == "instance_imagenav" else 500)


@dataclass(frozen=True, eq=False)
class ImageNavEpisode:
    """One ImageNav episode in our frame."""

    episode_id: str
    """Unique id (per-episode seeds derive from it)."""
    scene: SceneRef
    """The scene it runs in."""
    start_xyz: NDArray[np.float64]
    """(3,) floor point under the agent at the start (metres)."""
    start_yaw_rad: float
    """Start heading, CCW about +Z from +X."""
    goal_world_from_cam: NDArray[np.float64]
    """(4, 4) ground-truth goal camera pose (OpenCV axes)."""
    goal_intrinsics: CameraIntrinsics
    """Goal camera intrinsics (and resolution)."""
    geodesic_distance_m: float
    """Shortest navigable start-goal path length."""
    difficulty: str = "extra"
    """easy / medium / hard / extra, from the geodesic distance."""
    settings: TaskSettings = field(default_factory=TaskSettings)
    """Success radius and step budget."""
    info: dict[str, Any] = field(default_factory=dict)
    """Extras (source file, habitat ids, how the goal yaw was derived)."""
    goal_image_path: str | None = None
    """A goal photo file used instead of a rendered one (the user's own picture; see
    :mod:`anyimagenav.sim.goal_photo`). ``goal_intrinsics`` are then that photo's
    intrinsics (their size must be the photo's) and ``goal_world_from_cam`` is its
    pose, used only for scoring. None: the simulator renders the goal."""

    task = "imagenav"

    def __post_init__(self) -> None:
        object.__setattr__(self, "episode_id", str(self.episode_id))
        object.__setattr__(self, "start_xyz", as_array("start_xyz", self.start_xyz, (3,)).copy())
        yaw = float(as_array("start_yaw_rad", self.start_yaw_rad, ()))
        object.__setattr__(self, "start_yaw_rad", yaw)
        object.__setattr__(
            self,
            "goal_world_from_cam",
            as_pose("goal_world_from_cam", self.goal_world_from_cam).copy(),
        )
        if not isinstance(self.goal_intrinsics, CameraIntrinsics):
            raise ConfigError("goal_intrinsics must be a CameraIntrinsics")
        if not isinstance(self.scene, SceneRef):
            raise ConfigError("scene must be a SceneRef")
        g = float(self.geodesic_distance_m)
        if math.isnan(g) or g < 0:
            raise DegenerateInputError(
                f"episode {self.episode_id}: geodesic_distance_m must be >= 0, got {g}"
            )
        object.__setattr__(self, "geodesic_distance_m", g)
        if self.goal_image_path is not None:
            if not isinstance(self.goal_image_path, (str, os.PathLike)) or not str(
                self.goal_image_path
            ):
                raise ConfigError(
                    f"episode {self.episode_id}: goal_image_path must be a file path or None, "
                    f"got {self.goal_image_path!r}"
                )
            object.__setattr__(self, "goal_image_path", os.fspath(self.goal_image_path))

    @property
    def goal_xyz(self) -> NDArray[np.float64]:
        """(3,) goal camera position (the point success is measured to, in 2-D)."""
        out: NDArray[np.float64] = self.goal_world_from_cam[:3, 3].copy()
        return out

    @property
    def goal_yaw_rad(self) -> float:
        """Heading of the goal camera's optical axis."""
        fwd = self.goal_world_from_cam[:3, 2]
        return math.atan2(fwd[1], fwd[0])

    @property
    def goal_pitch_rad(self) -> float:
        """Elevation of the goal camera's optical axis (positive up)."""
        fwd = self.goal_world_from_cam[:3, 2]
        return math.atan2(fwd[2], math.hypot(fwd[0], fwd[1]))

    @property
    def goal_camera_height_m(self) -> float:
        """Goal camera height above the start floor."""
        return float(self.goal_world_from_cam[2, 3] - self.start_xyz[2])

    @property
    def euclidean_distance_m(self) -> float:
        """2-D straight-line start-goal distance."""
        return float(np.hypot(*(self.goal_xyz[:2] - self.start_xyz[:2])))


@dataclass(frozen=True, eq=False)
class InstanceImageNavEpisode(ImageNavEpisode):
    """An Instance ImageNav episode: the goal photo shows one object instance."""

    object_id: str = ""
    """The goal object's id in the scene."""
    object_category: str = ""
    """Its category."""
    object_center_xyz: tuple[float, float, float] | None = None
    """Its centre (world metres), when known."""

    task = "instance_imagenav"


Episode = ImageNavEpisode
"""Any episode (Instance ImageNav episodes are a subclass)."""


def make_episode(
    start_xyz: ArrayLike,
    start_yaw_rad: float,
    goal_world_from_cam: ArrayLike,
    goal_intrinsics: CameraIntrinsics,
    *,
    episode_id: str = "episode-0",
    goal_image_path: str | os.PathLike[str] | None = None,
    geodesic_distance_m: float = math.inf,
    settings: TaskSettings | None = None,
    scene: SceneRef | None = None,
) -> ImageNavEpisode:
    """An ImageNav episode for any simulator, with no scene to name.

    For a simulator of your own (a robot bridge, another engine) that holds its
    scene itself: ``scene`` defaults to ``SceneRef("memory")``, which says "the
    simulator's own scene" (the built-in simulator accepts it for any scene);
    an unknown geodesic distance is ``inf``, and ``run_episode`` then asks the
    simulator's ``geodesic_distance_m`` (SPL is 0 when that cannot tell either).

    Args:
        start_xyz: (3,) floor point under the agent at the start (world, metres).
        start_yaw_rad: Start heading, CCW about +Z from +X.
        goal_world_from_cam: (4, 4) goal camera pose (OpenCV axes), for scoring.
        goal_intrinsics: The goal photo's intrinsics.
        episode_id: Unique id.
        goal_image_path: The goal photo's file, if the simulator is not to render it.
        geodesic_distance_m: Shortest start-goal path length, ``inf`` when unknown.
        settings: Success radius and step budget (the paper's ImageNav settings by default).
        scene: The scene reference, if there is one.

    Returns:
        The episode.

    Raises:
        ShapeError / ConventionError: Bad start or pose.
        ConfigError: Bad intrinsics, settings or path.
    """
    return ImageNavEpisode(
        episode_id=episode_id,
        scene=scene if scene is not None else SceneRef("memory"),
        start_xyz=np.asarray(start_xyz, dtype=np.float64),
        start_yaw_rad=start_yaw_rad,
        goal_world_from_cam=np.asarray(goal_world_from_cam, dtype=np.float64),
        goal_intrinsics=goal_intrinsics,
        geodesic_distance_m=geodesic_distance_m,
        difficulty=difficulty_of(geodesic_distance_m),
        settings=settings if settings is not None else TaskSettings.for_task("imagenav"),
        goal_image_path=None if goal_image_path is None else os.fspath(goal_image_path),
    )
