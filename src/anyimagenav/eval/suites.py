"""The generalization suite: seeded procedural scenes and episodes, split by scene.

The one definition of the suite that ``benchmarks/bench_generalization.py`` runs
(``docs/results.md``, "How the generalization suite is made"). Twelve scenes per
split, five episodes per scene (three ImageNav: easy, medium, hard; two Instance
ImageNav, their difficulties rotating from scene to scene), so each split holds
60 episodes (36 ImageNav, 12 per difficulty; 24 Instance ImageNav, 8 per
difficulty), and the seven splits (six for development, one for testing) 420
over 84 scenes.

Every scene varies in appearance and camera, drawn from its seed alone
(:func:`scene_variant`): its own texture palette
(``ProceduralSceneConfig.palette_seed``), the wall and floor texture periods
(0.5-2.0 m and 0.8-2.5 m per tile), the furniture density (0-1, 1-3, 2-4 or
3-5 pieces per room, cycling with the scene's index) and the agent camera's height (0.6-1.5 m; ImageNav goal photos
come from that camera). Instance ImageNav goal photos (640 x 480) have their own
camera: hfov 60-120 deg and height 0.8-1.5 m per episode. With
``goal_appearance=True`` every goal photo also comes through another camera's colour
pipeline (:func:`goal_appearance_of`: exposure, white balance, tone curve, JPEG),
and with ``person_photos=True`` ImageNav goal photos are a person's, taken with a
phone at eye height where the goal is (:func:`person_photo_of`).

The development split (scene seeds :data:`DEV_SCENE_SEEDS`) is the one to look
at while improving the agent; the test split (:data:`TEST_SCENE_SEEDS`) is only
ever evaluated, for reporting. Changing anything here changes the suite: bump
:data:`SUITE_VERSION`.
"""

from __future__ import annotations

import hashlib
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from anyimagenav.errors import ConfigError
from anyimagenav.eval.episode_set import EpisodeSet
from anyimagenav.eval.sim_episodes import DEFAULT_SETTINGS, episode_record
from anyimagenav.geometry.transforms import rot_z, yaw_of
from anyimagenav.types import CameraIntrinsics

__all__ = [
    "DEV2_SCENE_SEEDS",
    "DEV3_SCENE_SEEDS",
    "DEV4_SCENE_SEEDS",
    "DEV5_SCENE_SEEDS",
    "DEV6_SCENE_SEEDS",
    "DEV_SCENE_SEEDS",
    "SPLITS",
    "SUITE_VERSION",
    "TEST_SCENE_SEEDS",
    "SceneVariant",
    "generalization_suite",
    "goal_appearance_of",
    "person_photo_of",
    "scene_variant",
]

SUITE_VERSION = 1
"""Bumped whenever the scenes, episodes or settings of the suite change."""

DEV_SCENE_SEEDS: tuple[int, ...] = tuple(range(1000, 1012))
"""Scene seeds of the development split (tune on these)."""
TEST_SCENE_SEEDS: tuple[int, ...] = tuple(range(2000, 2012))
"""Scene seeds of the test split (evaluate only, never tune)."""
DEV2_SCENE_SEEDS: tuple[int, ...] = tuple(range(3000, 3012))
"""Scene seeds of a second development split (tune on these too; added in session 11
when the first one's clean episodes had saturated: 59 of 60 succeed there, so it no
longer shows what fails)."""
DEV3_SCENE_SEEDS: tuple[int, ...] = tuple(range(4000, 4012))
"""Scene seeds of a third development split (added in session 15: with the clean
continuous agent ``dev`` and ``dev2`` both succeed on 60 of 60 episodes, so neither
shows a clean failure left to study)."""
DEV4_SCENE_SEEDS: tuple[int, ...] = tuple(range(5000, 5012))
"""Scene seeds of a fourth development split (added with ``dev3``, for the same reason)."""
DEV5_SCENE_SEEDS: tuple[int, ...] = tuple(range(6000, 6012))
"""Scene seeds of a fifth development split (added in session 16: over ``dev`` to ``dev4``
238 of 240 clean continuous episodes succeed, too few failures to design a precision
change on)."""
DEV6_SCENE_SEEDS: tuple[int, ...] = tuple(range(7000, 7012))
"""Scene seeds of a sixth development split (added with ``dev5``, for the same reason)."""
SPLITS: dict[str, tuple[int, ...]] = {
    "dev": DEV_SCENE_SEEDS,
    "dev2": DEV2_SCENE_SEEDS,
    "dev3": DEV3_SCENE_SEEDS,
    "dev4": DEV4_SCENE_SEEDS,
    "dev5": DEV5_SCENE_SEEDS,
    "dev6": DEV6_SCENE_SEEDS,
    "test": TEST_SCENE_SEEDS,
}
"""Split name -> scene seeds. ``dev`` and ``dev2`` to ``dev6`` are for development,
``test`` for reporting only."""

_DIFFICULTIES = ("easy", "medium", "hard")
_DENSITIES: tuple[tuple[int, int], ...] = ((0, 1), (1, 3), (2, 4), (3, 5))
_INSTANCE_GOAL_SIZE = (640, 480)
_SENSOR = {"width": 256, "height": 256, "hfov_deg": 90.0}


@dataclass(frozen=True, slots=True)
class SceneVariant:
    """One scene of the suite and what varies in it (all drawn from ``seed``)."""

    seed: int
    """Scene seed (layout, posters; episode sampling uses it too)."""
    palette_seed: int
    """``ProceduralSceneConfig.palette_seed``: the scene's textures."""
    wall_tile_m: float
    """Metres of wall per texture tile."""
    floor_tile_m: float
    """Metres of floor per texture tile."""
    furniture_per_room: tuple[int, int]
    """Furniture pieces per room (inclusive range)."""
    camera_height_m: float
    """Agent camera height above the floor (ImageNav goal photos share it)."""
    instance_difficulties: tuple[str, str]
    """Difficulties of the scene's two Instance ImageNav episodes."""

    def scene_params(self) -> dict[str, Any]:
        """The :class:`~anyimagenav.sim.ProceduralSceneConfig` fields it sets."""
        return {
            "palette_seed": self.palette_seed,
            "wall_tile_m": self.wall_tile_m,
            "floor_tile_m": self.floor_tile_m,
            "furniture_per_room": self.furniture_per_room,
        }


def scene_variant(seed: int, index: int) -> SceneVariant:
    """The variant of the ``index``-th scene of a split, whose seed is ``seed``.

    The palette, tile sizes and camera height are drawn from ``seed``; the furniture
    density and the Instance ImageNav difficulties cycle with ``index``, so every
    split holds each of them equally often.

    Raises:
        ConfigError: A negative seed or index.
    """
    if seed < 0 or index < 0:
        raise ConfigError(f"scene_variant: seed and index must be >= 0, got {seed}, {index}")
    rng = np.random.default_rng([int(seed), 0x6E7])
    k = index % 3
    return SceneVariant(
        seed=int(seed),
        palette_seed=int(rng.integers(1, 1_000_000)),
        wall_tile_m=round(float(rng.uniform(0.5, 2.0)), 2),
        floor_tile_m=round(float(rng.uniform(0.8, 2.5)), 2),
        furniture_per_room=_DENSITIES[index % len(_DENSITIES)],
        camera_height_m=round(float(rng.uniform(0.6, 1.5)), 2),
        instance_difficulties=(_DIFFICULTIES[k], _DIFFICULTIES[(k + 1) % 3]),
    )


def _episode_rng(scene_seed: int, episode_id: str, stream: int) -> np.random.Generator:
    """A generator of one episode's variation, from the scene seed and the episode id."""
    tag = int.from_bytes(hashlib.blake2b(episode_id.encode(), digest_size=8).digest(), "little")
    return np.random.default_rng([int(scene_seed), tag, stream])


GOAL_EXPOSURE_EV = (-1.0, 1.0)
"""Range of the goal photo's exposure change with ``goal_appearance`` (stops, uniform)."""
GOAL_WHITE_BALANCE_LOG_STD = 0.1
"""Standard deviation of the red and blue log-gains of the goal photo (green is 1)."""
GOAL_GAMMA = (0.8, 1.25)
"""Range of the goal photo's tone exponent (log-uniform)."""
GOAL_JPEG_QUALITY = (50, 95)
"""Range of the goal photo's JPEG quality (uniform integers, both included)."""


def goal_appearance_of(scene_seed: int, episode_id: str) -> dict[str, Any]:
    """The goal camera's photometric settings of one episode with ``goal_appearance``.

    Drawn from the scene seed and the episode id (deterministic), as keys of the
    episode file's ``goal_camera`` object: ``exposure_ev``, ``white_balance_rgb``,
    ``gamma``, ``jpeg_quality`` (ranges: :data:`GOAL_EXPOSURE_EV`,
    :data:`GOAL_WHITE_BALANCE_LOG_STD`, :data:`GOAL_GAMMA`, :data:`GOAL_JPEG_QUALITY`).
    """
    rng = _episode_rng(scene_seed, episode_id, 17)
    red, blue = np.exp(rng.normal(0.0, GOAL_WHITE_BALANCE_LOG_STD, size=2))
    lo, hi = GOAL_GAMMA
    return {
        "exposure_ev": round(float(rng.uniform(*GOAL_EXPOSURE_EV)), 3),
        "white_balance_rgb": [round(float(red), 3), 1.0, round(float(blue), 3)],
        "gamma": round(float(np.exp(rng.uniform(np.log(lo), np.log(hi)))), 3),
        "jpeg_quality": int(rng.integers(GOAL_JPEG_QUALITY[0], GOAL_JPEG_QUALITY[1] + 1)),
    }


PERSON_EYE_HEIGHT_M = (1.4, 1.7)
"""Range of a person's photo's camera height above the floor (uniform)."""
PERSON_PITCH_DEG = (-12.0, 3.0)
"""Range of its pitch (degrees, positive up; uniform): held a little downward."""
PERSON_ROLL_DEG = 3.0
"""Largest roll about the optical axis (degrees; uniform in +-)."""
PERSON_HFOV_DEG = (60.0, 75.0)
"""Range of the phone camera's horizontal field of view (uniform)."""
PERSON_PHOTO_SIZE = (640, 480)
"""(width, height) of a person's photo."""


def person_photo_of(
    scene_seed: int,
    episode_id: str,
    goal_world_from_cam: NDArray[np.float64],
    camera_height_m: float,
) -> tuple[NDArray[np.float64], CameraIntrinsics]:
    """The goal camera of an ImageNav episode as a person would have taken the photo.

    Same place (x, y) and heading as the episode's goal camera; the camera at eye
    height (:data:`PERSON_EYE_HEIGHT_M` above the floor under it), pitched
    (:data:`PERSON_PITCH_DEG`) and rolled (:data:`PERSON_ROLL_DEG`), with a phone's
    4:3 field of view (:data:`PERSON_HFOV_DEG`, :data:`PERSON_PHOTO_SIZE`). Drawn
    from the scene seed and the episode id (deterministic).

    Args:
        scene_seed: The scene's seed.
        episode_id: The episode's id.
        goal_world_from_cam: (4, 4) the episode's goal camera (an upright camera at the
            robot's height).
        camera_height_m: The robot camera's height above the floor, where the episode's
            goal camera stands.

    Returns:
        ``(world_from_cam (4, 4), intrinsics)`` of the person's photo.
    """
    from anyimagenav.sim.base import camera_world_from_cam

    rng = _episode_rng(scene_seed, episode_id, 29)
    height = float(rng.uniform(*PERSON_EYE_HEIGHT_M))
    pitch = math.radians(float(rng.uniform(*PERSON_PITCH_DEG)))
    roll = math.radians(float(rng.uniform(-PERSON_ROLL_DEG, PERSON_ROLL_DEG)))
    hfov = float(rng.uniform(*PERSON_HFOV_DEG))
    g = np.asarray(goal_world_from_cam, dtype=np.float64)
    floor_z = float(g[2, 3]) - float(camera_height_m)
    pose = camera_world_from_cam([g[0, 3], g[1, 3], floor_z + height], yaw_of(g), pitch)
    pose[:3, :3] = pose[:3, :3] @ rot_z(roll)  # about the optical axis (camera +z)
    return pose, CameraIntrinsics.from_hfov(*PERSON_PHOTO_SIZE, hfov)


def _settings(task: str, camera_height_m: float) -> dict[str, Any]:
    return {
        "task": task,
        "sensor": {**_SENSOR, "height_m": camera_height_m},
        "success_distance_m": 1.0,
        "max_steps": 1000 if task == "instance_imagenav" else 500,
    }


def _agent_camera(camera: tuple[int, int, float] | None) -> dict[str, Any]:
    """The robot camera override as sensor settings (empty: the suite's camera)."""
    if camera is None:
        return {}
    try:
        width, height, hfov = camera
    except (TypeError, ValueError):
        raise ConfigError(
            f"agent_camera must be (width, height, hfov_deg), got {camera!r}"
        ) from None
    ok = (
        isinstance(width, int)
        and isinstance(height, int)
        and not isinstance(width, bool)
        and not isinstance(height, bool)
        and width >= 32
        and height >= 32
        and isinstance(hfov, (int, float))
        and 20.0 <= float(hfov) <= 150.0
    )
    if not ok:
        raise ConfigError(
            "agent_camera must be (width >= 32, height >= 32, hfov_deg in [20, 150]) "
            f"as (int, int, float), got {camera!r}"
        )
    return {"width": width, "height": height, "hfov_deg": float(hfov)}


def _seeds_of(split: str, scene_seeds: Sequence[int] | None) -> tuple[int, ...]:
    """The scene seeds of a named split, or validated ``scene_seeds`` labelled ``split``."""
    if scene_seeds is None:
        if split not in SPLITS:
            raise ConfigError(f"split must be one of {sorted(SPLITS)}, got {split!r}")
        return SPLITS[split]
    if not isinstance(split, str) or not split or split in SPLITS:
        raise ConfigError(
            "with scene_seeds, split is the label of the new set and must not be one of "
            f"{sorted(SPLITS)}, got {split!r}"
        )
    seeds: list[int] = []
    for v in scene_seeds:
        if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 0:
            raise ConfigError(f"scene_seeds must be non-negative integers, got {v!r}")
        seeds.append(int(v))
    if not seeds or len(set(seeds)) != len(seeds):
        raise ConfigError(f"scene_seeds must be non-empty and unique, got {seeds}")
    used = {s: name for name, ss in SPLITS.items() for s in ss}
    taken = sorted(s for s in seeds if s in used)
    if taken:
        raise ConfigError(
            f"scene_seeds {taken[:5]} belong to the {used[taken[0]]!r} split; "
            "a fresh set must not reuse the named splits' scenes"
        )
    return tuple(seeds)


def generalization_suite(
    split: str,
    *,
    scenes: int | None = None,
    agent_camera: tuple[int, int, float] | None = None,
    imagenav_goal_follows: bool = True,
    goal_appearance: bool = False,
    person_photos: bool = False,
    scene_seeds: Sequence[int] | None = None,
) -> EpisodeSet:
    """Generate the episodes of one split (deterministic; takes a few seconds per scene).

    Each record carries its own task settings under ``"settings"`` (task, sensor
    with the scene's camera height, success radius, step budget), which the
    default episode runner applies on top of the run's ``task`` settings.

    Args:
        split: ``"dev"``, ``"dev2"`` ... ``"dev6"`` (development) or ``"test"``
            (reporting only).
        scenes: Only the first ``scenes`` scenes of the split (a documented subset).
        agent_camera: ``(width, height, hfov_deg)`` of the robot's RGB-D camera
            instead of the suite's 256 x 256 at 90 deg (each scene keeps its camera
            height). The episodes (starts, goal poses) are the same; ImageNav goal
            photos are taken with the robot's camera, so they follow it, and Instance
            ImageNav photos keep their own cameras.
        imagenav_goal_follows: With ``agent_camera``, whether ImageNav goal photos are
            taken with it (True) or keep the suite's camera (False: the photo comes
            from another camera than the robot's).
        goal_appearance: Render every goal photo (both tasks) as another camera would
            deliver it: exposure, white balance, tone curve and JPEG compression drawn
            per episode (:func:`goal_appearance_of`); the episodes are otherwise the same.
        person_photos: ImageNav goal photos taken by a person standing where the goal
            is, facing the same way: a phone camera at eye height, a little pitched and
            rolled (:func:`person_photo_of`), instead of the robot's camera. The goal's
            place and heading (what success is measured to) are unchanged; Instance
            ImageNav photos keep theirs. Overrides ``agent_camera``'s ImageNav photo.
        scene_seeds: Scenes never used before instead of a named split's: the same
            recipe on these seeds (in this order), for an unbiased check of a change
            that was decided on the development splits. ``split`` then only labels the
            set and must not be a named split; no seed may belong to one.

    Returns:
        The episode set; its ``settings`` are the run-level defaults (the action
        space is the caller's to set).

    Raises:
        ConfigError: Unknown split, bad ``scenes``, ``agent_camera`` or
            ``scene_seeds``.
        DegenerateInputError: A scene cannot host its episodes (the suite is broken).
    """
    from anyimagenav.sim import (
        ProceduralScene,
        ProceduralSceneConfig,
        SensorConfig,
        SimConfig,
        TaskSettings,
        generate_episodes,
    )
    from anyimagenav.sim.episode_file import goal_camera_to_dict

    seeds = _seeds_of(split, scene_seeds)
    camera = _agent_camera(agent_camera)
    # ImageNav's goal photo is taken with the robot's own camera.
    imagenav_goal = (
        goal_camera_to_dict(
            CameraIntrinsics.from_hfov(camera["width"], camera["height"], camera["hfov_deg"])
        )
        if camera and imagenav_goal_follows
        else None
    )
    if scenes is not None:
        if not (isinstance(scenes, int) and 1 <= scenes <= len(seeds)):
            raise ConfigError(f"scenes must be in [1, {len(seeds)}], got {scenes!r}")
        seeds = seeds[:scenes]
    records: list[dict[str, Any]] = []
    for index, seed in enumerate(seeds):
        var = scene_variant(seed, index)
        scene = ProceduralScene(seed, ProceduralSceneConfig.from_params(var.scene_params()))
        sensor = SensorConfig(**_SENSOR, height_m=var.camera_height_m)  # type: ignore[arg-type]
        sim_cfg = SimConfig(sensor=sensor)
        for task, diffs in (
            ("imagenav", _DIFFICULTIES),
            ("instance_imagenav", var.instance_difficulties),
        ):
            s = _settings(task, var.camera_height_m)
            eps = generate_episodes(
                scene, task, len(diffs), seed=seed, difficulties=diffs, sim_config=sim_cfg,
                instance_goal_size=_INSTANCE_GOAL_SIZE,
                settings=TaskSettings(task=task, success_distance_m=1.0, max_steps=s["max_steps"]),
            )  # fmt: skip
            for ep in eps:
                rec = episode_record(ep)
                rec["settings"] = {**s, "sensor": {**s["sensor"], **camera}}
                if imagenav_goal is not None and task == "imagenav":
                    rec["episode"]["goal_camera"] = dict(imagenav_goal)
                if person_photos and task == "imagenav":
                    pose, intr = person_photo_of(
                        seed,
                        str(rec["episode_id"]),
                        np.asarray(rec["episode"]["goal_world_from_cam"], dtype=np.float64),
                        var.camera_height_m,
                    )
                    rec["episode"]["goal_world_from_cam"] = pose.tolist()
                    rec["episode"]["goal_camera"] = goal_camera_to_dict(intr)
                if goal_appearance:
                    gc = rec["episode"]["settings"].get("goal_camera") or {}
                    look = goal_appearance_of(seed, str(rec["episode_id"]))
                    rec["episode"]["settings"]["goal_camera"] = {**gc, **look}
                rec["suite"] = {"split": split, "version": SUITE_VERSION, "scene_index": index}
                records.append(rec)
    settings = {**DEFAULT_SETTINGS, "sensor": {**_SENSOR, "height_m": 0.88, **camera}}
    return EpisodeSet(records, settings, f"generalization-{split}-v{SUITE_VERSION}")
