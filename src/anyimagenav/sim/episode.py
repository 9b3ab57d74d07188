"""ImageNav and Instance ImageNav episodes: generation, a versioned JSON format, and
habitat-lab readers.

An episode holds the start (floor point and heading), the ground-truth goal
camera (``goal_world_from_cam`` and its intrinsics), the geodesic start-goal
distance and a difficulty bin (easy 1.5-3 m, medium 3-5 m, hard 5-10 m), all
in our Z-up frame (``docs/conventions.md``).

ImageNav goals are photos taken by the agent's own camera at a navigable
point with a random heading. Instance ImageNav goals are photos of one object
instance taken by a different camera: hfov in [60, 120] degrees, height
0.8-1.5 m, small pitch, 1-2.5 m away (as the HM3D Instance ImageNav dataset).

:func:`read_habitat_episodes` converts habitat-lab's PointNav-v1 / ImageNav
files (``{"episodes": [...]}`` or a bare list, as Mezghani et al.'s Gibson
split) and InstanceImageNav-v1 files (a ``goals`` dict keyed
``<scene>_<object_id>``).
"""

from __future__ import annotations

import gzip
import json
import math
import os
import subprocess
import sys
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from anyimagenav._validate import as_array, as_pose
from anyimagenav.errors import ConfigError, DegenerateInputError, ShapeError
from anyimagenav.geometry.frames import (
    OURS_FROM_HABITAT,
    habitat_pose_to_ours,
    habitat_to_ours_points,
    matrix_from_quat_xyzw,
)
from anyimagenav.sim.base import SimConfig, camera_world_from_cam
from anyimagenav.sim.navigability import navigability_for
from anyimagenav.sim.scenes import Scene, SceneRef
from anyimagenav.types import CameraIntrinsics

__all__ = [
    "DIFFICULTY_RANGES_M",
    "EPISODE_FORMAT",
    "EPISODE_FORMAT_VERSION",
    "EPISODE_SCHEMA",
    "Episode",
    "ImageNavEpisode",
    "InstanceImageNavEpisode",
    "TaskSettings",
    "difficulty_of",
    "generate_episodes",
    "habitat_imagenav_goal_yaw",
    "load_episodes",
    "read_habitat_episodes",
    "save_episodes",
]

DIFFICULTY_RANGES_M: dict[str, tuple[float, float]] = {
    "easy": (1.5, 3.0),
    "medium": (3.0, 5.0),
    "hard": (5.0, 10.0),
}
"""Geodesic start-goal distance bins (Mezghani et al.'s ImageNav split)."""

EPISODE_FORMAT = "anyimagenav.episodes"
EPISODE_FORMAT_VERSION = 1


def difficulty_of(geodesic_m: float) -> str:
    """``"easy"``, ``"medium"``, ``"hard"`` or ``"extra"`` (beyond 10 m or below 1.5 m)."""
    for name, (lo, hi) in DIFFICULTY_RANGES_M.items():
        if lo <= geodesic_m < hi:
            return name
    return "extra"


@dataclass(frozen=True, slots=True)
class TaskSettings:
    """Task settings pinned with every episode (habitat-lab's defaults drift)."""

    task: str = "imagenav"
    """``"imagenav"`` or ``"instance_imagenav"``."""
    success_distance_m: float = 1.0
    """STOP within this 2-D distance of the goal camera counts as success."""
    max_steps: int = 500
    """Step budget (Instance ImageNav v1 uses 1000)."""

    def __post_init__(self) -> None:
        if self.task not in ("imagenav", "instance_imagenav"):
            raise ConfigError(
                f"TaskSettings.task must be imagenav or instance_imagenav, got {self.task!r}"
            )
        if not (math.isfinite(self.success_distance_m) and self.success_distance_m > 0):
            raise ConfigError("TaskSettings.success_distance_m must be > 0")
        if not (isinstance(self.max_steps, int) and self.max_steps > 0):
            raise ConfigError("TaskSettings.max_steps must be a positive integer")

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


# ------------------------------------------------------------------ generation


@dataclass(frozen=True, slots=True)
class _InstanceCamera:
    hfov_range_deg: tuple[float, float] = (60.0, 120.0)
    height_range_m: tuple[float, float] = (0.8, 1.5)
    distance_range_m: tuple[float, float] = (1.0, 2.5)
    max_pitch_deg: float = 20.0
    min_coverage: float = 0.04


def generate_episodes(
    scene: Scene,
    task: str = "imagenav",
    count: int = 10,
    seed: int = 0,
    difficulties: Sequence[str] = ("easy", "medium", "hard"),
    *,
    sim_config: SimConfig | None = None,
    instance_goal_size: tuple[int, int] = (512, 512),
    settings: TaskSettings | None = None,
    max_tries: int = 400,
) -> list[ImageNavEpisode]:
    """Sample episodes in ``scene``, cycling through ``difficulties``.

    ImageNav goals use the agent's camera (``sim_config.sensor``) at a
    navigable point with a random heading, kept only if the view is open
    (75 % of pixels see farther than 0.8 m) and informative (an object covers
    3 % of it, or the median depth exceeds 2.5 m). Instance ImageNav goals look at an
    object from a navigable view point 1-2.5 m away with their own hfov in
    [60, 120] deg, height 0.8-1.5 m and pitch within 20 deg, kept only if the
    object covers at least 4 % of the photo.

    Args:
        scene: The scene.
        task: ``"imagenav"`` or ``"instance_imagenav"``.
        count: Number of episodes.
        seed: Sampling seed (the same seed gives the same episodes).
        difficulties: Difficulty bins to cycle through (keys of ``DIFFICULTY_RANGES_M``).
        sim_config: Body and sensor (defaults to ``SimConfig()``).
        instance_goal_size: (width, height) of Instance ImageNav goal photos.
        settings: Task settings stored with each episode (default: the paper's for ``task``).
        max_tries: Goal samples tried per episode before giving up.

    Returns:
        ``count`` episodes.

    Raises:
        ConfigError: Unknown task or difficulty, bad count.
        DegenerateInputError: The scene cannot host such an episode (too small,
            no objects for Instance ImageNav).
    """
    from anyimagenav.sim.mesh_sim import RaycastRenderer

    if task not in ("imagenav", "instance_imagenav"):
        raise ConfigError(f"task must be 'imagenav' or 'instance_imagenav', got {task!r}")
    if not isinstance(count, int) or count < 0:
        raise ConfigError(f"count must be a non-negative integer, got {count!r}")
    diffs = list(difficulties)
    if not diffs or any(d not in DIFFICULTY_RANGES_M for d in diffs):
        raise ConfigError(f"difficulties must be among {sorted(DIFFICULTY_RANGES_M)}, got {diffs}")
    cfg = sim_config if sim_config is not None else SimConfig()
    task_settings = settings if settings is not None else TaskSettings.for_task(task)
    if task == "instance_imagenav" and not scene.objects:
        raise DegenerateInputError(
            f"scene {scene.name!r} has no objects for Instance ImageNav goals"
        )
    nav = navigability_for(scene, cfg.body)
    comp = nav.largest_component()
    if comp.sum() < 4:
        raise DegenerateInputError(f"scene {scene.name!r} has almost no navigable area")
    renderer = RaycastRenderer(scene)
    rng = np.random.default_rng([int(seed), 0x1A9E])
    out: list[ImageNavEpisode] = []
    inst = _InstanceCamera()
    for k in range(count):
        diff = diffs[k % len(diffs)]
        lo, hi = DIFFICULTY_RANGES_M[diff]
        made: ImageNavEpisode | None = None
        for _ in range(max_tries):
            if task == "imagenav":
                goal = _imagenav_goal(rng, nav, comp, renderer, cfg)
            else:
                goal = _instance_goal(rng, nav, comp, renderer, scene, inst, instance_goal_size)
            if goal is None:
                continue
            pose, intr, obj_idx = goal
            field_m = nav.geodesic_field(pose[:2, 3])
            cand = comp & (field_m >= lo) & (field_m < hi)
            rows, cols = np.nonzero(cand)
            if rows.size == 0:
                continue
            j = int(rng.integers(rows.size))
            start_xy = nav.spec.cell_to_world(np.array([rows[j], cols[j]]))
            geo = nav.geodesic_distance_m(start_xy, pose[:2, 3])
            if not (lo <= geo < hi) or not nav.is_navigable(start_xy):
                continue
            z = float(nav.floor_at(start_xy[None, :])[0])
            common: dict[str, Any] = {
                "episode_id": f"{scene.name}-{task}-s{seed}-{k:05d}",
                "scene": scene.ref,
                "start_xyz": np.array([start_xy[0], start_xy[1], z]),
                "start_yaw_rad": float(rng.uniform(-math.pi, math.pi)),
                "goal_world_from_cam": pose,
                "goal_intrinsics": intr,
                "geodesic_distance_m": geo,
                "difficulty": diff,
                "settings": task_settings,
            }
            if task == "imagenav":
                made = ImageNavEpisode(**common)
            else:
                obj = scene.objects[obj_idx]
                made = InstanceImageNavEpisode(
                    **common,
                    object_id=obj.object_id,
                    object_category=obj.category,
                    object_center_xyz=obj.center_xyz,
                )
            break
        if made is None:
            raise DegenerateInputError(
                f"generate_episodes: no {diff} {task} episode found in scene {scene.name!r} "
                f"after {max_tries} tries (geodesic {lo}-{hi} m)"
            )
        out.append(made)
    return out


def _imagenav_goal(
    rng: np.random.Generator,
    nav: Any,
    comp: NDArray[np.bool_],
    renderer: Any,
    cfg: SimConfig,
) -> tuple[NDArray[np.float64], CameraIntrinsics, int] | None:
    xy = nav.sample_cells(rng, comp, 1)[0]
    z = float(nav.floor_at(xy[None, :])[0])
    yaw = float(rng.uniform(-math.pi, math.pi))
    pose = camera_world_from_cam([xy[0], xy[1], z + cfg.sensor.height_m], yaw, 0.0)
    # Reject uninformative goal photos: most of a low-resolution depth must be open
    # (not a nearby wall), and the view must show an object or reach far.
    probe = CameraIntrinsics.from_hfov(32, 32, cfg.sensor.hfov_deg)
    _, depth, prim = renderer.render(pose, probe, mipmap=False)
    if float(np.mean(np.isfinite(depth) & (depth > 0.8))) < 0.75:
        return None
    hit = prim >= 0
    objects = np.zeros(prim.shape, dtype=bool)
    objects[hit] = renderer.scene.tri_object[prim[hit]] >= 0
    if float(objects.mean()) < 0.03 and float(np.median(depth[hit])) < 2.5:
        return None
    return pose, cfg.sensor.intrinsics, -1


def _instance_goal(
    rng: np.random.Generator,
    nav: Any,
    comp: NDArray[np.bool_],
    renderer: Any,
    scene: Scene,
    inst: _InstanceCamera,
    size: tuple[int, int],
) -> tuple[NDArray[np.float64], CameraIntrinsics, int] | None:
    obj_idx = int(rng.integers(len(scene.objects)))
    obj = scene.objects[obj_idx]
    centre = np.asarray(obj.center_xyz, dtype=np.float64)
    dist = float(rng.uniform(*inst.distance_range_m))
    if obj.front_xy is not None:
        base = math.atan2(obj.front_xy[1], obj.front_xy[0])
        ang = base + float(rng.uniform(-math.radians(60), math.radians(60)))
    else:
        ang = float(rng.uniform(-math.pi, math.pi))
    xy = centre[:2] + dist * np.array([math.cos(ang), math.sin(ang)])
    cell = nav.cell_of(xy)
    if cell is None or not comp[cell] or not nav.is_navigable(xy):
        return None
    floor = float(nav.floor_at(xy[None, :])[0])
    cam_z = floor + float(rng.uniform(*inst.height_range_m))
    to_obj = centre - np.array([xy[0], xy[1], cam_z])
    yaw = math.atan2(to_obj[1], to_obj[0]) + float(rng.normal(0.0, math.radians(5)))
    pitch = math.atan2(to_obj[2], math.hypot(to_obj[0], to_obj[1]))
    lim = math.radians(inst.max_pitch_deg)
    pitch = max(-lim, min(lim, pitch))
    hfov = float(rng.uniform(*inst.hfov_range_deg))
    pose = camera_world_from_cam([xy[0], xy[1], cam_z], yaw, pitch)
    probe = CameraIntrinsics.from_hfov(48, max(1, round(48 * size[1] / size[0])), hfov)
    _, _, prim = renderer.render(pose, probe, mipmap=False)
    hit = prim >= 0
    objs = np.full(prim.shape, -1, dtype=np.int64)
    objs[hit] = scene.tri_object[prim[hit]]
    if float(np.mean(objs == obj_idx)) < inst.min_coverage:
        return None
    return pose, CameraIntrinsics.from_hfov(size[0], size[1], hfov), obj_idx


# ------------------------------------------------------------------ JSON format

EPISODE_SCHEMA: dict[str, Any] = {
    "$schema": "https://json-schema.org/draft/2020-12/schema",
    "title": "anyimagenav episodes",
    "type": "object",
    "required": ["format", "version", "episodes"],
    "properties": {
        "format": {"const": EPISODE_FORMAT},
        "version": {"const": EPISODE_FORMAT_VERSION},
        "episodes": {
            "type": "array",
            "items": {
                "type": "object",
                "required": [
                    "episode_id",
                    "task",
                    "scene",
                    "start_xyz",
                    "start_yaw_rad",
                    "goal_world_from_cam",
                    "goal_camera",
                    "geodesic_distance_m",
                ],
                "properties": {
                    "episode_id": {"type": "string"},
                    "task": {"enum": ["imagenav", "instance_imagenav"]},
                    "scene": {
                        "type": "object",
                        "required": ["kind"],
                        "properties": {
                            "kind": {"enum": ["procedural", "file", "memory"]},
                            "seed": {"type": "integer"},
                            "params": {"type": "object"},
                            "path": {"type": "string"},
                        },
                    },
                    "start_xyz": {
                        "type": "array",
                        "items": {"type": "number"},
                        "minItems": 3,
                        "maxItems": 3,
                    },
                    "start_yaw_rad": {"type": "number"},
                    "goal_world_from_cam": {
                        "type": "array",
                        "minItems": 4,
                        "maxItems": 4,
                        "items": {
                            "type": "array",
                            "items": {"type": "number"},
                            "minItems": 4,
                            "maxItems": 4,
                        },
                    },
                    "goal_camera": {
                        "type": "object",
                        "required": ["width", "height", "fx", "fy", "cx", "cy"],
                        "properties": {
                            "width": {"type": "integer", "minimum": 1},
                            "height": {"type": "integer", "minimum": 1},
                            "fx": {"type": "number"},
                            "fy": {"type": "number"},
                            "cx": {"type": "number"},
                            "cy": {"type": "number"},
                        },
                    },
                    "geodesic_distance_m": {"type": "number", "minimum": 0},
                    "difficulty": {"enum": ["easy", "medium", "hard", "extra"]},
                    "settings": {
                        "type": "object",
                        "properties": {
                            "success_distance_m": {"type": "number"},
                            "max_steps": {"type": "integer"},
                        },
                    },
                    "object_id": {"type": "string"},
                    "object_category": {"type": "string"},
                    "object_center_xyz": {"type": ["array", "null"]},
                    "info": {"type": "object"},
                },
            },
        },
    },
}
"""JSON Schema of the episode file (checked by :func:`load_episodes` without a dependency)."""


def _episode_to_dict(ep: ImageNavEpisode) -> dict[str, Any]:
    k = ep.goal_intrinsics
    out: dict[str, Any] = {
        "episode_id": ep.episode_id,
        "task": ep.task,
        "scene": ep.scene.to_dict(),
        "start_xyz": [float(v) for v in ep.start_xyz],
        "start_yaw_rad": float(ep.start_yaw_rad),
        "goal_world_from_cam": [[float(v) for v in row] for row in ep.goal_world_from_cam],
        "goal_camera": {
            "width": k.width,
            "height": k.height,
            "fx": k.fx,
            "fy": k.fy,
            "cx": k.cx,
            "cy": k.cy,
        },
        "geodesic_distance_m": float(ep.geodesic_distance_m),
        "difficulty": ep.difficulty,
        "settings": {
            "success_distance_m": ep.settings.success_distance_m,
            "max_steps": ep.settings.max_steps,
        },
        "info": dict(ep.info),
    }
    if isinstance(ep, InstanceImageNavEpisode):
        out["object_id"] = ep.object_id
        out["object_category"] = ep.object_category
        out["object_center_xyz"] = (
            None if ep.object_center_xyz is None else list(ep.object_center_xyz)
        )
    return out


def _episode_from_dict(d: Any, where: str) -> ImageNavEpisode:
    if not isinstance(d, dict):
        raise ConfigError(f"{where}: an episode must be a JSON object")
    required = EPISODE_SCHEMA["properties"]["episodes"]["items"]["required"]
    missing = [k for k in required if k not in d]
    if missing:
        raise ConfigError(f"{where}: missing fields {missing}")
    task = d["task"]
    if task not in ("imagenav", "instance_imagenav"):
        raise ConfigError(f"{where}: unknown task {task!r}")
    cam = d["goal_camera"]
    try:
        intr = CameraIntrinsics(
            fx=float(cam["fx"]),
            fy=float(cam["fy"]),
            cx=float(cam["cx"]),
            cy=float(cam["cy"]),
            width=int(cam["width"]),
            height=int(cam["height"]),
        )
    except (KeyError, TypeError, ValueError) as exc:
        raise ConfigError(f"{where}: bad goal_camera {cam!r}") from exc
    s = d.get("settings") or {}
    settings = TaskSettings(
        task=task,
        success_distance_m=float(s.get("success_distance_m", 1.0)),
        max_steps=int(s.get("max_steps", 1000 if task == "instance_imagenav" else 500)),
    )
    common: dict[str, Any] = {
        "episode_id": str(d["episode_id"]),
        "scene": SceneRef.from_dict(d["scene"]),
        "start_xyz": np.asarray(d["start_xyz"], dtype=np.float64),
        "start_yaw_rad": d["start_yaw_rad"],
        "goal_world_from_cam": np.asarray(d["goal_world_from_cam"], dtype=np.float64),
        "goal_intrinsics": intr,
        "geodesic_distance_m": float(d["geodesic_distance_m"]),
        "difficulty": str(d.get("difficulty", difficulty_of(float(d["geodesic_distance_m"])))),
        "settings": settings,
        "info": dict(d.get("info") or {}),
    }
    try:
        if task == "imagenav":
            return ImageNavEpisode(**common)
        c = d.get("object_center_xyz")
        return InstanceImageNavEpisode(
            **common,
            object_id=str(d.get("object_id", "")),
            object_category=str(d.get("object_category", "")),
            object_center_xyz=None if c is None else (float(c[0]), float(c[1]), float(c[2])),
        )
    except (ValueError, TypeError) as exc:
        raise ConfigError(f"{where}: {exc}") from exc


def _open_text(path: Path, mode: str) -> Any:
    if path.suffix == ".gz":
        return gzip.open(path, mode + "t", encoding="utf-8")
    return open(path, mode, encoding="utf-8")


def save_episodes(episodes: Sequence[ImageNavEpisode], path: str | os.PathLike[str]) -> Path:
    """Write episodes as versioned JSON (gzip-compressed when ``path`` ends in ``.gz``).

    Returns:
        The path written.
    """
    p = Path(path)
    for k, ep in enumerate(episodes):
        if not isinstance(ep, ImageNavEpisode):
            raise ConfigError(f"episodes[{k}] is not an episode: {type(ep).__name__}")
    doc = {
        "format": EPISODE_FORMAT,
        "version": EPISODE_FORMAT_VERSION,
        "episodes": [_episode_to_dict(ep) for ep in episodes],
    }
    p.parent.mkdir(parents=True, exist_ok=True)
    with _open_text(p, "w") as fh:
        json.dump(doc, fh, indent=None, separators=(",", ":"))
    return p


def load_episodes(path: str | os.PathLike[str]) -> list[ImageNavEpisode]:
    """Read a file written by :func:`save_episodes`.

    Raises:
        ConfigError: Not an anyimagenav episode file, an unsupported version, or a
            malformed episode (the message names its index).
        FileNotFoundError: No such file.
    """
    p = Path(path)
    with _open_text(p, "r") as fh:
        try:
            doc = json.load(fh)
        except json.JSONDecodeError as exc:
            raise ConfigError(f"{p}: not valid JSON ({exc})") from exc
    if not isinstance(doc, dict) or doc.get("format") != EPISODE_FORMAT:
        raise ConfigError(
            f"{p}: not an anyimagenav episode file (for habitat-lab files use read_habitat_episodes)"
        )
    if doc.get("version") != EPISODE_FORMAT_VERSION:
        raise ConfigError(f"{p}: unsupported episode format version {doc.get('version')!r}")
    eps = doc.get("episodes")
    if not isinstance(eps, list):
        raise ConfigError(f"{p}: 'episodes' must be a list")
    return [_episode_from_dict(d, f"{p} episode {k}") for k, d in enumerate(eps)]


# ------------------------------------------------------------------ habitat-lab readers


def _python_str_hashes(ids: Sequence[str], hash_seed: int) -> dict[str, int]:
    """``hash(s)`` of strings under ``PYTHONHASHSEED=hash_seed`` (one subprocess)."""
    env = dict(os.environ, PYTHONHASHSEED=str(hash_seed))
    code = "import json,sys; ids=json.load(sys.stdin); print(json.dumps([hash(s) for s in ids]))"
    res = subprocess.run(
        [sys.executable, "-c", code],
        input=json.dumps(list(ids)),
        capture_output=True,
        text=True,
        env=env,
        check=True,
        timeout=120,
    )
    return dict(zip(ids, json.loads(res.stdout)))


def habitat_imagenav_goal_yaw(episode_id: int | str, *, python_hash_seed: int | None = 0) -> float:
    """Our goal heading (radians) for a habitat-lab ImageNav episode.

    habitat-lab's ``ImageGoalSensor`` renders the goal at the goal position with
    the rotation ``[0, sin(a/2), 0, cos(a/2)]`` (xyzw, about Habitat's +Y), where
    ``a = RandomState(abs(hash(episode_id)) % 2**32).uniform(0, 2 pi)``. The
    agent looks along Habitat's -Z, which is our heading ``a + pi/2``.

    ``hash`` of an int is the int itself (exact); ``hash`` of a str depends on
    ``PYTHONHASHSEED``: give the seed the evaluation ran with (``None`` uses this
    process's own hash, which differs between runs unless PYTHONHASHSEED is set).

    Args:
        episode_id: The episode id exactly as stored in the file (int or str).
        python_hash_seed: PYTHONHASHSEED for string ids.

    Returns:
        Yaw in [-pi, pi).
    """
    if isinstance(episode_id, str) and python_hash_seed is not None:
        h = _python_str_hashes([episode_id], python_hash_seed)[episode_id]
    else:
        h = hash(episode_id)
    seed = abs(h) % (2**32)
    angle = float(np.random.RandomState(seed).uniform(0, 2 * np.pi))
    return (angle + math.pi / 2 + math.pi) % (2 * math.pi) - math.pi


def _habitat_yaw_from_quat_xyzw(q: Sequence[float]) -> float:
    rot = matrix_from_quat_xyzw(np.asarray(q, dtype=np.float64))
    fwd = OURS_FROM_HABITAT @ (rot @ np.array([0.0, 0.0, -1.0]))
    return math.atan2(fwd[1], fwd[0])


def _habitat_camera_pose(position: Any, quat_xyzw: Any) -> NDArray[np.float64]:
    """Our ``world_from_cam`` of a Habitat camera at ``position`` with ``quat_xyzw``."""
    pose = np.eye(4)
    pose[:3, :3] = matrix_from_quat_xyzw(np.asarray(quat_xyzw, dtype=np.float64))
    pose[:3, 3] = np.asarray(position, dtype=np.float64)
    return habitat_pose_to_ours(pose)


def _scene_key(scene_id: str) -> str:
    sid = os.path.basename(scene_id)
    for suffix in (".glb", ".basis"):
        if sid.endswith(suffix):
            sid = sid[: -len(suffix)]
    return sid


def read_habitat_episodes(
    path: str | os.PathLike[str],
    *,
    goal_camera_height_m: float = 1.25,
    goal_size: tuple[int, int] = (128, 128),
    goal_hfov_deg: float = 90.0,
    python_hash_seed: int | None = 0,
    scenes_dir: str | None = None,
) -> list[ImageNavEpisode]:
    """Read habitat-lab PointNav-v1 / ImageNav or InstanceImageNav-v1 episodes.

    Positions are converted from Habitat's Y-up world (``p_ours = (x, -z, y)``).
    ImageNav goals get the camera habitat-lab renders: at the goal position
    raised by ``goal_camera_height_m``, heading from the episode id (see
    :func:`habitat_imagenav_goal_yaw`), or from ``goals[0].rotation`` when the
    file stores one (NRNS). Instance ImageNav goals take the stored
    ``image_goals[goal_image_id]`` camera pose, hfov and image size (H, W).

    Args:
        path: ``.json`` or ``.json.gz`` file.
        goal_camera_height_m: ImageNav goal sensor height (habitat-lab's default 1.25 m).
        goal_size: ImageNav goal image (width, height).
        goal_hfov_deg: ImageNav goal hfov.
        python_hash_seed: PYTHONHASHSEED for string episode ids (int ids are exact).
        scenes_dir: Prefix for the scenes' file paths.

    Returns:
        Episodes in our frame; ``info`` keeps the habitat ids.

    Raises:
        ConfigError: Not a habitat episode file, or an episode lacks a field.
        DegenerateInputError: Non-finite positions or rotations.
    """
    p = Path(path)
    with _open_text(p, "r") as fh:
        try:
            doc = json.load(fh)
        except json.JSONDecodeError as exc:
            raise ConfigError(f"{p}: not valid JSON ({exc})") from exc
    goals: dict[str, Any] = {}
    if isinstance(doc, list):
        raw = doc
    elif isinstance(doc, dict) and isinstance(doc.get("episodes"), list):
        raw = doc["episodes"]
        goals = doc.get("goals") or {}
    else:
        raise ConfigError(f"{p}: expected a list of episodes or {{'episodes': [...]}}")
    str_ids = sorted(
        {
            e["episode_id"]
            for e in raw
            if isinstance(e, dict) and isinstance(e.get("episode_id"), str)
        }
    )
    hashes: dict[str, int] = {}
    if str_ids and python_hash_seed is not None and not goals:
        hashes = _python_str_hashes(str_ids, python_hash_seed)
    out: list[ImageNavEpisode] = []
    for k, e in enumerate(raw):
        where = f"{p} episode {k}"
        try:
            out.append(
                _convert_habitat_episode(
                    e,
                    goals,
                    hashes,
                    goal_camera_height_m,
                    goal_size,
                    goal_hfov_deg,
                    scenes_dir,
                    p,
                    python_hash_seed,
                )
            )
        except KeyError as exc:
            raise ConfigError(f"{where}: missing field {exc}") from exc
        except DegenerateInputError as exc:
            raise DegenerateInputError(f"{where}: {exc}") from exc
        except (ConfigError, ShapeError, TypeError, ValueError, IndexError) as exc:
            raise ConfigError(f"{where}: {exc}") from exc
    return out


def _convert_habitat_episode(
    e: dict[str, Any],
    goals: dict[str, Any],
    hashes: dict[str, int],
    cam_h: float,
    goal_size: tuple[int, int],
    hfov: float,
    scenes_dir: str | None,
    source: Path,
    hash_seed: int | None,
) -> ImageNavEpisode:
    scene_id = str(e["scene_id"])
    scene_path = os.path.join(scenes_dir, scene_id) if scenes_dir else scene_id
    start = habitat_to_ours_points(np.asarray([e["start_position"]], dtype=np.float64))[0]
    start_yaw = _habitat_yaw_from_quat_xyzw(e["start_rotation"])
    info_in = e.get("info") or {}
    geo = float(info_in.get("geodesic_distance", math.nan))
    info: dict[str, Any] = {
        "source": str(source),
        "habitat_episode_id": e["episode_id"],
        "scene_id": scene_id,
    }
    ref = SceneRef("file", path=scene_path)
    if goals or "goal_object_id" in e:
        key = f"{_scene_key(scene_id)}_{e['goal_object_id']}"
        if key not in goals:
            raise ConfigError(f"goal {key!r} is not in the file's goals")
        g = goals[key]
        img = g["image_goals"][int(e["goal_image_id"])]
        pose = _habitat_camera_pose(img["position"], img["rotation"])
        h_px, w_px = (int(v) for v in img["image_dimensions"])
        intr = CameraIntrinsics.from_hfov(w_px, h_px, float(img["hfov"]))
        centre = g.get("position")
        c = (
            None
            if centre is None
            else tuple(float(v) for v in habitat_to_ours_points(np.asarray([centre]))[0])
        )
        if math.isnan(geo):
            geo = float(np.linalg.norm(pose[:2, 3] - start[:2]))
            info["geodesic_distance_missing"] = True
        return InstanceImageNavEpisode(
            episode_id=str(e["episode_id"]),
            scene=ref,
            start_xyz=start,
            start_yaw_rad=start_yaw,
            goal_world_from_cam=pose,
            goal_intrinsics=intr,
            geodesic_distance_m=geo,
            difficulty=str(info_in.get("difficulty", difficulty_of(geo))),
            settings=TaskSettings.for_task("instance_imagenav"),
            info=dict(info, goal_key=key, goal_image_id=int(e["goal_image_id"])),
            object_id=str(e["goal_object_id"]),
            object_category=str(e.get("object_category") or g.get("object_category") or ""),
            object_center_xyz=c,  # type: ignore[arg-type]
        )
    goal0 = e["goals"][0]
    gpos = np.asarray(goal0["position"], dtype=np.float64)
    if goal0.get("rotation") is not None:
        yaw_src = "goals[0].rotation"
        quat = np.asarray(goal0["rotation"], dtype=np.float64)
    else:
        eid = e["episode_id"]
        if isinstance(eid, str):
            h = hashes.get(eid) if hash_seed is not None else hash(eid)
            yaw_src = (
                f"hash(episode_id) with PYTHONHASHSEED={hash_seed}"
                if hash_seed is not None
                else "hash(episode_id) in this process"
            )
        else:
            h = hash(eid)
            yaw_src = "hash(episode_id)"
        seed = abs(int(h if h is not None else hash(eid))) % (2**32)
        angle = float(np.random.RandomState(seed).uniform(0, 2 * np.pi))
        quat = np.array([0.0, math.sin(angle / 2), 0.0, math.cos(angle / 2)])
    cam_pos = gpos + np.array([0.0, cam_h, 0.0])
    pose = _habitat_camera_pose(cam_pos, quat)
    if math.isnan(geo):
        raise ConfigError("info.geodesic_distance is missing")
    return ImageNavEpisode(
        episode_id=str(e["episode_id"]),
        scene=ref,
        start_xyz=start,
        start_yaw_rad=start_yaw,
        goal_world_from_cam=pose,
        goal_intrinsics=CameraIntrinsics.from_hfov(goal_size[0], goal_size[1], hfov),
        geodesic_distance_m=geo,
        difficulty=str(info_in.get("difficulty", difficulty_of(geo))),
        settings=TaskSettings.for_task("imagenav"),
        info=dict(
            info,
            goal_yaw_source=yaw_src,
            goal_position_xyz=[float(v) for v in habitat_to_ours_points(gpos[None, :])[0]],
        ),
    )
