"""Sampling ImageNav and Instance ImageNav episodes in a scene.

ImageNav goals are photos taken by the agent's own camera at a navigable
point with a random heading (or by the camera of ``settings.goal_camera``: its
own hfov and height). Instance ImageNav goals are photos of one object
instance taken by a different camera: hfov in [60, 120] degrees, height
0.8-1.5 m, small pitch, 1-2.5 m away (as the HM3D Instance ImageNav dataset).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from anyimagenav.errors import ConfigError, DegenerateInputError
from anyimagenav.sim.base import SimConfig, camera_world_from_cam
from anyimagenav.sim.episode import (
    DIFFICULTY_RANGES_M,
    ImageNavEpisode,
    InstanceImageNavEpisode,
    TaskSettings,
)
from anyimagenav.sim.navigability import navigability_for
from anyimagenav.sim.raycast import RaycastRenderer
from anyimagenav.sim.scene import Scene
from anyimagenav.types import CameraIntrinsics

__all__ = ["generate_episodes"]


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
    instance_hfov_range_deg: tuple[float, float] = (60.0, 120.0),
    instance_height_range_m: tuple[float, float] = (0.8, 1.5),
) -> list[ImageNavEpisode]:
    """Sample episodes in ``scene``, cycling through ``difficulties``.

    ImageNav goals use the agent's camera (``sim_config.sensor``), or the hfov and
    height of ``settings.goal_camera`` where it sets them, at a navigable point with a random heading, kept only if the view is open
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
        instance_hfov_range_deg: Range the Instance ImageNav goal camera's horizontal
            field of view is drawn from (uniform, degrees; HM3D's 60-120 by default).
        instance_height_range_m: Range its height above the floor is drawn from
            (uniform, metres; 0.8-1.5 by default). ImageNav goal cameras are the
            agent's own (``sim_config.sensor``: vary its ``height_m`` / ``hfov_deg``).

    Returns:
        ``count`` episodes.

    Raises:
        ConfigError: Unknown task or difficulty, bad count, bad instance camera ranges.
        DegenerateInputError: The scene cannot host such an episode (too small,
            no objects for Instance ImageNav).
    """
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
    inst = _InstanceCamera(
        hfov_range_deg=_range("instance_hfov_range_deg", instance_hfov_range_deg, 10.0, 170.0),
        height_range_m=_range("instance_height_range_m", instance_height_range_m, 0.1, 3.0),
    )
    for k in range(count):
        diff = diffs[k % len(diffs)]
        lo, hi = DIFFICULTY_RANGES_M[diff]
        made: ImageNavEpisode | None = None
        for _ in range(max_tries):
            if task == "imagenav":
                goal = _imagenav_goal(rng, nav, comp, renderer, cfg, task_settings)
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


def _range(name: str, value: Any, lo: float, hi: float) -> tuple[float, float]:
    """``value`` as a float pair with ``lo <= a <= b <= hi``."""
    try:
        a, b = (float(v) for v in value)
    except (TypeError, ValueError) as exc:
        raise ConfigError(f"{name} must be a pair of numbers, got {value!r}") from exc
    if not (math.isfinite(a) and math.isfinite(b) and lo <= a <= b <= hi):
        raise ConfigError(f"{name} must satisfy {lo} <= low <= high <= {hi}, got {value!r}")
    return a, b


def _imagenav_goal(
    rng: np.random.Generator,
    nav: Any,
    comp: NDArray[np.bool_],
    renderer: Any,
    cfg: SimConfig,
    settings: TaskSettings,
) -> tuple[NDArray[np.float64], CameraIntrinsics, int] | None:
    gc = settings.goal_camera
    hfov = cfg.sensor.hfov_deg if gc.hfov_deg is None else float(gc.hfov_deg)
    height = cfg.sensor.height_m if gc.height_m is None else float(gc.height_m)
    xy = nav.sample_cells(rng, comp, 1)[0]
    z = float(nav.floor_at(xy[None, :])[0])
    yaw = float(rng.uniform(-math.pi, math.pi))
    pose = camera_world_from_cam([xy[0], xy[1], z + height], yaw, 0.0)
    # Reject uninformative goal photos: most of a low-resolution depth must be open
    # (not a nearby wall), and the view must show an object or reach far.
    probe = CameraIntrinsics.from_hfov(32, 32, hfov)
    _, depth, prim = renderer.render(pose, probe, mipmap=False)
    if float(np.mean(np.isfinite(depth) & (depth > 0.8))) < 0.75:
        return None
    hit = prim >= 0
    objects = np.zeros(prim.shape, dtype=bool)
    objects[hit] = renderer.scene.tri_object[prim[hit]] >= 0
    if float(objects.mean()) < 0.03 and float(np.median(depth[hit])) < 2.5:
        return None
    intr = CameraIntrinsics.from_hfov(cfg.sensor.width, cfg.sensor.height, hfov)
    return pose, intr, -1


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
