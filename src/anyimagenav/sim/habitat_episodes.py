"""Readers for habitat-lab's episode files, converted to our frame.

:func:`read_habitat_episodes` converts habitat-lab's PointNav-v1 / ImageNav
files (``{"episodes": [...]}`` or a bare list, as Mezghani et al.'s Gibson
split) and InstanceImageNav-v1 files (a ``goals`` dict keyed
``<scene>_<object_id>``).
"""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from anyimagenav.errors import ConfigError, DegenerateInputError, ShapeError
from anyimagenav.geometry.frames import (
    OURS_FROM_HABITAT,
    habitat_pose_to_ours,
    habitat_to_ours_points,
    matrix_from_quat_xyzw,
)
from anyimagenav.sim.episode import (
    ImageNavEpisode,
    InstanceImageNavEpisode,
    TaskSettings,
    difficulty_of,
)
from anyimagenav.sim.episode_file import read_json_document
from anyimagenav.sim.scene import SceneRef
from anyimagenav.types import CameraIntrinsics

__all__ = ["habitat_imagenav_goal_yaw", "read_habitat_episodes"]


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
    doc = read_json_document(p, what="habitat episode file")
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
        except (ConfigError, ShapeError, TypeError, ValueError, IndexError, AttributeError) as exc:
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
