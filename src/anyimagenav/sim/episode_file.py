"""The versioned JSON episode file: :func:`save_episodes`, :func:`load_episodes` and
:data:`EPISODE_SCHEMA`."""

from __future__ import annotations

import dataclasses
import gzip
import json
import os
import zlib
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from anyimagenav.errors import ConfigError
from anyimagenav.sim.episode import (
    GoalCameraConfig,
    ImageNavEpisode,
    InstanceImageNavEpisode,
    TaskSettings,
    difficulty_of,
)
from anyimagenav.sim.scene import SceneRef
from anyimagenav.types import CameraIntrinsics

__all__ = [
    "EPISODE_FORMAT",
    "EPISODE_FORMAT_VERSION",
    "EPISODE_SCHEMA",
    "episode_from_dict",
    "episode_to_dict",
    "goal_camera_to_dict",
    "load_episodes",
    "save_episodes",
]

EPISODE_FORMAT = "anyimagenav.episodes"
EPISODE_FORMAT_VERSION = 1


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
                            "goal_camera": {
                                "type": "object",
                                "properties": {
                                    "hfov_deg": {"type": ["number", "null"]},
                                    "height_m": {"type": ["number", "null"]},
                                    "exposure_ev": {"type": "number"},
                                    "white_balance_rgb": {
                                        "type": "array",
                                        "items": {"type": "number"},
                                        "minItems": 3,
                                        "maxItems": 3,
                                    },
                                    "gamma": {"type": "number"},
                                    "jpeg_quality": {"type": ["integer", "null"]},
                                },
                            },
                        },
                    },
                    "object_id": {"type": "string"},
                    "object_category": {"type": "string"},
                    "object_center_xyz": {"type": ["array", "null"]},
                    "info": {"type": "object"},
                    "goal_image_path": {"type": "string", "minLength": 1},
                },
            },
        },
    },
}
"""JSON Schema of the episode file (checked by :func:`load_episodes` without a dependency)."""


def goal_camera_to_dict(k: CameraIntrinsics) -> dict[str, Any]:
    """An episode's ``goal_camera`` object (the goal photo's intrinsics)."""
    return {"width": k.width, "height": k.height, "fx": k.fx, "fy": k.fy, "cx": k.cx, "cy": k.cy}


def episode_to_dict(ep: ImageNavEpisode) -> dict[str, Any]:
    """One episode as the file's JSON object (see :data:`EPISODE_SCHEMA`)."""
    out: dict[str, Any] = {
        "episode_id": ep.episode_id,
        "task": ep.task,
        "scene": ep.scene.to_dict(),
        "start_xyz": [float(v) for v in ep.start_xyz],
        "start_yaw_rad": float(ep.start_yaw_rad),
        "goal_world_from_cam": [[float(v) for v in row] for row in ep.goal_world_from_cam],
        "goal_camera": goal_camera_to_dict(ep.goal_intrinsics),
        "geodesic_distance_m": float(ep.geodesic_distance_m),
        "difficulty": ep.difficulty,
        "settings": {
            "success_distance_m": ep.settings.success_distance_m,
            "max_steps": ep.settings.max_steps,
        },
        "info": dict(ep.info),
    }
    gc = ep.settings.goal_camera
    if not gc.is_default:
        out["settings"]["goal_camera"] = {
            "hfov_deg": gc.hfov_deg,
            "height_m": gc.height_m,
            "exposure_ev": gc.exposure_ev,
            "white_balance_rgb": list(gc.white_balance_rgb),
            "gamma": gc.gamma,
            "jpeg_quality": gc.jpeg_quality,
        }
    if ep.goal_image_path is not None:
        out["goal_image_path"] = ep.goal_image_path
    if isinstance(ep, InstanceImageNavEpisode):
        out["object_id"] = ep.object_id
        out["object_category"] = ep.object_category
        out["object_center_xyz"] = (
            None if ep.object_center_xyz is None else list(ep.object_center_xyz)
        )
    return out


_MISSING = object()


def _field(
    d: dict[str, Any],
    key: str,
    convert: Any,
    where: str,
    prefix: str = "",
    default: Any = _MISSING,
) -> Any:
    """``convert(d[key])``, with a :class:`ConfigError` naming the field on bad values."""
    if key not in d or (d[key] is None and default is not _MISSING):
        if default is _MISSING:
            raise ConfigError(f"{where}: missing field '{prefix}{key}'")
        return default
    value = d[key]
    try:
        return convert(value)
    except (TypeError, ValueError, KeyError, AttributeError, IndexError) as exc:
        raise ConfigError(
            f"{where}: field '{prefix}{key}' is malformed ({exc}); got {value!r}"
        ) from exc


def _number(value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise TypeError(f"expected a number, not {type(value).__name__}")
    return float(value)


def _count(value: Any) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or value < 1:
        raise ValueError("expected a whole number >= 1")
    return int(value)


def _vector(n: int) -> Any:
    def convert(value: Any) -> NDArray[np.float64]:
        if not isinstance(value, list) or len(value) != n:
            raise ValueError(f"expected a list of {n} numbers")
        return np.array([_number(v) for v in value], dtype=np.float64)

    return convert


def _matrix(rows: int, cols: int) -> Any:
    row = _vector(cols)

    def convert(value: Any) -> NDArray[np.float64]:
        if not isinstance(value, list) or len(value) != rows:
            raise ValueError(f"expected {rows} rows of {cols} numbers")
        return np.stack([row(r) for r in value])

    return convert


def read_json_document(path: str | os.PathLike[str], *, what: str = "episode file") -> Any:
    """Read a ``.json`` or gzip-compressed ``.json.gz`` file (detected by its magic bytes).

    Raises:
        FileNotFoundError: No such file.
        ConfigError: Truncated or corrupt gzip, bytes that are not UTF-8, or malformed
            JSON; the message names the file (and the line for JSON errors).
    """
    p = Path(path)
    if not p.is_file():
        raise FileNotFoundError(f"{what} {str(p)!r} does not exist")
    raw = p.read_bytes()
    try:
        if raw[:2] == b"\x1f\x8b":
            raw = gzip.decompress(raw)
        text = raw.decode("utf-8")
    except (OSError, EOFError, zlib.error, UnicodeDecodeError) as exc:
        raise ConfigError(f"{what} {str(p)!r} is not readable gzip/UTF-8 JSON ({exc})") from exc
    try:
        return json.loads(text)
    except json.JSONDecodeError as exc:
        raise ConfigError(
            f"malformed {what} {str(p)!r}: {exc.msg} at line {exc.lineno} column {exc.colno}"
        ) from exc


def episode_from_dict(d: Any, where: str = "episode") -> ImageNavEpisode:
    """The episode of one JSON object of the file (the inverse of :func:`episode_to_dict`).

    A relative ``goal_image_path`` is kept as it is (:func:`load_episodes` resolves it
    against the file's folder).

    Raises:
        ConfigError: A missing or malformed field (the message starts with ``where``).
    """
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
    if not isinstance(s, dict):
        raise ConfigError(f"{where}: field 'settings' must be a JSON object, got {s!r}")
    info = d.get("info") or {}
    if not isinstance(info, dict):
        raise ConfigError(f"{where}: field 'info' must be a JSON object, got {info!r}")
    settings = TaskSettings(
        task=task,
        success_distance_m=_field(s, "success_distance_m", _number, where, "settings.", 1.0),
        max_steps=_field(
            s, "max_steps", _count, where, "settings.", 1000 if task == "instance_imagenav" else 500
        ),
        goal_camera=goal_camera_from_dict(s.get("goal_camera"), f"{where}: settings.goal_camera"),
    )
    geodesic = _field(d, "geodesic_distance_m", _number, where)
    common: dict[str, Any] = {
        "episode_id": str(d["episode_id"]),
        "scene": _field(d, "scene", SceneRef.from_dict, where),
        "start_xyz": _field(d, "start_xyz", _vector(3), where),
        "start_yaw_rad": _field(d, "start_yaw_rad", _number, where),
        "goal_world_from_cam": _field(d, "goal_world_from_cam", _matrix(4, 4), where),
        "goal_intrinsics": intr,
        "geodesic_distance_m": geodesic,
        "difficulty": str(d.get("difficulty", difficulty_of(geodesic))),
        "settings": settings,
        "info": dict(info),
    }
    photo = d.get("goal_image_path")
    if photo is not None:
        if not isinstance(photo, str) or not photo:
            raise ConfigError(f"{where}: goal_image_path must be a non-empty string, got {photo!r}")
        common["goal_image_path"] = photo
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


def goal_camera_from_dict(d: Any, where: str = "goal_camera") -> GoalCameraConfig:
    """A :class:`~anyimagenav.sim.episode.GoalCameraConfig` from its JSON object (None: default).

    Raises:
        ConfigError: Not an object, unknown keys or invalid values (the message starts
            with ``where``).
    """
    if d is None:
        return GoalCameraConfig()
    if not isinstance(d, dict):
        raise ConfigError(f"{where}: expected a JSON object, got {d!r}")
    valid = {"hfov_deg", "height_m", "exposure_ev", "white_balance_rgb", "gamma", "jpeg_quality"}
    unknown = sorted(set(d) - valid)
    if unknown:
        raise ConfigError(
            f"{where}: unknown keys {unknown}; valid keys: {', '.join(sorted(valid))}"
        )
    kw = dict(d)
    if "white_balance_rgb" in kw and isinstance(kw["white_balance_rgb"], list):
        kw["white_balance_rgb"] = tuple(kw["white_balance_rgb"])
    try:
        return GoalCameraConfig(**kw)
    except ConfigError as exc:
        raise ConfigError(f"{where}: {exc}") from exc


def open_text(path: Path, mode: str) -> Any:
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
        "episodes": [episode_to_dict(ep) for ep in episodes],
    }
    p.parent.mkdir(parents=True, exist_ok=True)
    with open_text(p, "w") as fh:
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
    doc = read_json_document(p)
    if not isinstance(doc, dict) or doc.get("format") != EPISODE_FORMAT:
        raise ConfigError(
            f"{p}: not an anyimagenav episode file (for habitat-lab files use read_habitat_episodes)"
        )
    if doc.get("version") != EPISODE_FORMAT_VERSION:
        raise ConfigError(f"{p}: unsupported episode format version {doc.get('version')!r}")
    eps = doc.get("episodes")
    if not isinstance(eps, list):
        raise ConfigError(f"{p}: 'episodes' must be a list")
    out = [episode_from_dict(d, f"{p} episode {k}") for k, d in enumerate(eps)]
    # A relative goal photo path is relative to the episode file's folder.
    return [
        dataclasses.replace(ep, goal_image_path=str(p.parent / ep.goal_image_path))
        if ep.goal_image_path is not None and not Path(ep.goal_image_path).is_absolute()
        else ep
        for ep in out
    ]
