"""Episode sets for the built-in simulator: generate, save with task settings, load.

An episode set written by ``anyimagenav episodes`` is the simulator's versioned
episode file (:func:`anyimagenav.sim.save_episodes`) with one more
top-level key, ``"settings"``, pinning everything a run needs::

    {"task": "imagenav", "action_space": "discrete",
     "sensor": {"width": 128, "height": 128, "hfov_deg": 90.0, "height_m": 0.88},
     "forward_step_m": 0.25, "turn_deg": 30.0, "look_deg": 30.0,
     "success_distance_m": 1.0, "max_steps": 500}

Optional keys: ``"noise"``, the simulator's noise level (``"clean"``, ``"standard"``,
``"2x"``) or an object (see :func:`anyimagenav.sim.noise_config_from`); absent means
clean. A goal camera other than the agent's is a per-episode task setting
(``settings.goal_camera`` of each episode, see :class:`anyimagenav.sim.GoalCameraConfig`).
The simulator's own reader ignores the extra key, so the file stays a valid
episode file. Each harness record carries the episode as the simulator's JSON
dict under ``"episode"``; workers rebuild the episode and its scene themselves.
"""

from __future__ import annotations

import gzip
import json
import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from anyimagenav.errors import ConfigError
from anyimagenav.eval.episode_set import EpisodeSet, read_json_file

__all__ = [
    "DEFAULT_SETTINGS",
    "check_scene_files",
    "episode_from_record",
    "episode_record",
    "generate_episode_set",
    "habitat_settings",
    "load_anyimagenav_set",
    "load_habitat_set",
    "resolve_scene_path",
]

DEFAULT_SETTINGS: dict[str, Any] = {
    "task": "imagenav",
    "action_space": "discrete",
    "sensor": {"width": 256, "height": 256, "hfov_deg": 90.0, "height_m": 0.88},
    "forward_step_m": 0.25,
    "turn_deg": 30.0,
    "look_deg": 30.0,
    "success_distance_m": 1.0,
    "max_steps": 500,
}
"""The papers' task settings (habitat-lab ImageNav as evaluated: 1.0 m, 30 deg turns)."""


def _episodes_module() -> Any:
    import anyimagenav.sim as episodes

    return episodes


def episode_record(ep: Any) -> dict[str, Any]:
    """The harness record of a simulator episode (JSON-able)."""
    data = _episodes_module().episode_to_dict(ep)
    scene = data.get("scene") or {}
    scene_id = scene.get("path") or (
        f"procedural-{scene.get('seed')}" if scene.get("kind") == "procedural" else None
    )
    if isinstance(ep.info, Mapping) and ep.info.get("scene_id"):
        scene_id = str(ep.info["scene_id"])
    return {
        "episode_id": str(ep.episode_id),
        "task": str(ep.task),
        "difficulty": str(ep.difficulty),
        "scene_id": scene_id,
        "geodesic_distance_m": float(ep.geodesic_distance_m),
        "episode": data,
    }


def episode_from_record(record: Mapping[str, Any]) -> Any:
    """Rebuild the simulator episode from :func:`episode_record`'s output.

    Raises:
        ConfigError: The record has no ``"episode"`` dict or it is malformed.
    """
    data = record.get("episode")
    if not isinstance(data, Mapping):
        raise ConfigError(
            f"episode {record.get('episode_id')!r}: the record has no 'episode' dict "
            "(not an anyimagenav episode set; use a custom --runner for plain records)"
        )
    return _episodes_module().episode_from_dict(dict(data), f"episode {record.get('episode_id')!r}")


def _settings_from_episodes(eps: Sequence[Any]) -> dict[str, Any]:
    s = dict(DEFAULT_SETTINGS)
    if eps:
        first = eps[0]
        s["task"] = str(first.task)
        s["success_distance_m"] = float(first.settings.success_distance_m)
        s["max_steps"] = int(first.settings.max_steps)
    return s


def load_anyimagenav_set(path: str | os.PathLike[str]) -> EpisodeSet:
    """Read an anyimagenav episode file (with or without a ``settings`` key)."""
    eps = _episodes_module().load_episodes(path)
    if not eps:
        raise ConfigError(f"episode file {str(path)!r} holds no episodes")
    doc = read_json_file(path)
    settings = _settings_from_episodes(eps)
    if isinstance(doc.get("settings"), Mapping):
        settings.update(doc["settings"])
    return EpisodeSet([episode_record(e) for e in eps], settings, "anyimagenav")


def habitat_settings(task: str) -> dict[str, Any]:
    """Task settings of the published habitat-lab benchmarks.

    ImageNav (Gibson): 128x128 RGB-D, hfov 90, camera 1.25 m (the goal sensor's
    height), 0.25 m / 30 deg, 1.0 m success, 500 steps. Instance ImageNav v1
    (HM3D): 640x480, hfov 79, camera 0.88 m, 0.25 m / 30 deg, 1.0 m, 1000 steps.
    """
    if task == "instance_imagenav":
        sensor = {"width": 640, "height": 480, "hfov_deg": 79.0, "height_m": 0.88}
        steps = 1000
    else:
        sensor = {"width": 128, "height": 128, "hfov_deg": 90.0, "height_m": 1.25}
        steps = 500
    return {**DEFAULT_SETTINGS, "task": task, "sensor": sensor, "max_steps": steps}


def load_habitat_set(
    path: str | os.PathLike[str], *, scene_dir: str | os.PathLike[str] | None = None
) -> EpisodeSet:
    """Read a habitat-lab episode file; ``scene_dir`` maps its ``scene_id``s to meshes.

    Raises:
        ConfigError: Malformed file, or ``scene_dir`` given but missing.
    """
    if scene_dir is not None and not Path(scene_dir).is_dir():
        raise ConfigError(f"--scene-dir {str(scene_dir)!r} is not a directory")
    eps = _episodes_module().read_habitat_episodes(
        path, scenes_dir=None if scene_dir is None else str(scene_dir)
    )
    if not eps:
        raise ConfigError(f"episode file {str(path)!r} holds no episodes")
    records = [episode_record(e) for e in eps]
    if scene_dir is not None:
        resolved: dict[str, str] = {}
        for rec in records:
            scene = rec["episode"]["scene"]
            sid = str(rec["episode"].get("info", {}).get("scene_id") or scene.get("path"))
            if sid not in resolved:
                resolved[sid] = resolve_scene_path(scene_dir, sid) or str(scene["path"])
            scene["path"] = resolved[sid]
    return EpisodeSet(records, habitat_settings(str(eps[0].task)), "habitat")


def resolve_scene_path(scene_dir: str | os.PathLike[str], scene_id: str) -> str | None:
    """Find a habitat-lab ``scene_id`` under ``scene_dir``.

    Tries ``scene_dir/scene_id`` and then the id with its leading folders dropped one
    by one, so ``data/scene_datasets/gibson/Cantwell.glb`` is found as
    ``DIR/data/scene_datasets/gibson/Cantwell.glb``, ``DIR/gibson/Cantwell.glb`` or
    ``DIR/Cantwell.glb``; HM3D's ``*.basis.glb`` ids also match the raw ``*.glb``.

    Returns:
        The first existing path, or None.
    """
    parts = Path(scene_id).parts
    names = [parts]
    if parts and parts[-1].endswith(".basis.glb"):
        names.append((*parts[:-1], parts[-1].replace(".basis.glb", ".glb")))
    for variant in names:
        for k in range(len(variant)):
            cand = Path(scene_dir).joinpath(*variant[k:])
            if cand.is_file():
                return str(cand)
    return None


def check_scene_files(records: Sequence[Mapping[str, Any]]) -> None:
    """Check that every mesh file the records' scenes name exists, before a run starts.

    Raises:
        ConfigError: Some are missing (the message counts them and names the first).
    """
    paths = sorted(
        {
            str(r["episode"]["scene"]["path"])
            for r in records
            if isinstance(r.get("episode"), Mapping)
            and r["episode"].get("scene", {}).get("kind") == "file"
        }
    )
    missing = [p for p in paths if not Path(p).is_file()]
    if missing:
        raise ConfigError(
            f"{len(missing)} of {len(paths)} scene mesh files are missing, e.g. {missing[0]!r}; "
            "pass --scene-dir DIR where the habitat-lab scene_ids (e.g. gibson/Cantwell.glb) "
            "are found"
        )


def generate_episode_set(
    out: str | os.PathLike[str],
    *,
    task: str = "imagenav",
    count: int = 10,
    seed: int = 0,
    difficulties: Sequence[str] = ("easy", "medium", "hard"),
    action_space: str = "discrete",
    scenes: Sequence[str] | None = None,
    n_scenes: int | None = None,
    resolution: tuple[int, int] | None = None,
    max_steps: int | None = None,
    success_distance_m: float = 1.0,
    noise: str | Mapping[str, Any] | None = None,
    goal_camera: Mapping[str, Any] | None = None,
) -> str:
    """Generate episodes on procedural scenes (or mesh files) and save them with settings.

    Episodes are spread evenly over the scenes; scene ``k`` of a procedural set has
    seed ``seed + k``.

    Args:
        out: Output file (``.json`` or ``.json.gz``).
        task: ``"imagenav"`` or ``"instance_imagenav"``.
        count: Number of episodes.
        seed: Generator seed.
        difficulties: Difficulty bins cycled over the episodes.
        action_space: ``"discrete"`` or ``"continuous"``, recorded in the settings.
        scenes: Mesh files; default procedural scenes.
        n_scenes: Number of procedural scenes (default ``ceil(count / 5)``).
        resolution: Agent camera ``(width, height)``.
        max_steps: Step budget (default 500, or 1000 for Instance ImageNav).
        success_distance_m: Success radius.
        noise: The simulator's noise level or object, recorded in the settings (None:
            clean, and no ``"noise"`` key is written).
        goal_camera: The ImageNav goal camera (``hfov_deg``, ``height_m``, ``exposure_ev``,
            ``white_balance_rgb``), stored in every episode's task settings.

    Returns:
        A one-line description of what was written.

    Raises:
        ConfigError: Bad settings; DegenerateInputError: a scene cannot host the episodes.
    """
    from anyimagenav.sim import (
        ProceduralScene,
        SensorConfig,
        SimConfig,
        TaskSettings,
        generate_episodes,
        noise_config_from,
        save_episodes,
    )
    from anyimagenav.sim.episode_file import goal_camera_from_dict

    if action_space not in ("discrete", "continuous"):
        raise ConfigError(f"action_space must be discrete or continuous, got {action_space!r}")
    settings = TaskSettings.for_task(task)
    noise_config_from(noise, "noise")  # fail before generating anything
    settings = TaskSettings(
        task=task,
        success_distance_m=float(success_distance_m),
        max_steps=int(max_steps) if max_steps is not None else settings.max_steps,
        goal_camera=goal_camera_from_dict(
            None if goal_camera is None else dict(goal_camera), "goal_camera"
        ),
    )
    sensor_kw: dict[str, Any] = {}
    if resolution is not None:
        sensor_kw = {"width": int(resolution[0]), "height": int(resolution[1])}
    sim_cfg = SimConfig(sensor=SensorConfig(**sensor_kw))
    scene_objs: list[Any]
    if scenes:
        from anyimagenav.sim import scene_from_ref

        scene_objs = [scene_from_ref({"kind": "file", "path": str(s)}) for s in scenes]
    else:
        k = n_scenes if n_scenes is not None else max(1, -(-count // 5))
        scene_objs = [ProceduralScene(seed + i) for i in range(k)]
    per = [
        count // len(scene_objs) + (1 if i < count % len(scene_objs) else 0)
        for i in range(len(scene_objs))
    ]
    episodes: list[Any] = []
    for sc, n in zip(scene_objs, per):
        if n:
            episodes += generate_episodes(
                sc, task, n, seed=seed, difficulties=difficulties, sim_config=sim_cfg,
                settings=settings,
            )  # fmt: skip
    path = Path(out)
    save_episodes(episodes, path)
    sensor = sim_cfg.sensor
    run_settings = {
        **DEFAULT_SETTINGS,
        "task": task,
        "action_space": action_space,
        "sensor": {
            "width": sensor.width,
            "height": sensor.height,
            "hfov_deg": sensor.hfov_deg,
            "height_m": sensor.height_m,
        },
        "forward_step_m": sim_cfg.forward_step_m,
        "turn_deg": sim_cfg.turn_deg,
        "look_deg": sim_cfg.look_deg,
        "success_distance_m": settings.success_distance_m,
        "max_steps": settings.max_steps,
    }
    if noise is not None:
        run_settings["noise"] = noise if isinstance(noise, str) else dict(noise)
    doc = read_json_file(path)
    doc["settings"] = run_settings
    text = json.dumps(doc, separators=(",", ":"))
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_bytes(gzip.compress(text.encode()) if path.suffix == ".gz" else text.encode())
    os.replace(tmp, path)
    diffs: dict[str, int] = {}
    for e in episodes:
        diffs[e.difficulty] = diffs.get(e.difficulty, 0) + 1
    mix = ", ".join(f"{v} {k}" for k, v in diffs.items())
    return (
        f"Wrote {len(episodes)} {task} episodes ({mix}) on {len(scene_objs)} scene(s) to {path}; "
        f"settings: {action_space} actions, {sensor.width}x{sensor.height} camera, "
        f"{settings.success_distance_m} m success, {settings.max_steps} steps."
    )
