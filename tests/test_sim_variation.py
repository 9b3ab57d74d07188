"""Appearance and camera options of the scene and episode generators; defaults unchanged.

The digests below were computed with the generators before these options existed
(commit f06f642): every default scene and episode must stay bit-identical.
"""

from __future__ import annotations

import hashlib
import json
import math

import numpy as np
import pytest

from anyimagenav.errors import ConfigError
from anyimagenav.sim import (
    ProceduralScene,
    ProceduralSceneConfig,
    SensorConfig,
    SimConfig,
    episode_to_dict,
    generate_episodes,
    scene_from_ref,
)

pytest.importorskip("open3d")

FAST = ProceduralSceneConfig(texture_size=32, photo_size=64)
CFG = SimConfig(sensor=SensorConfig(width=32, height=32))


def scene_digest(s) -> str:
    h = hashlib.sha256()
    for a in (s.vertices, s.triangles, s.tri_uv, s.tri_texture, s.tri_color, s.tri_object):
        a = np.ascontiguousarray(a)
        h.update(str(a.dtype).encode())
        h.update(str(a.shape).encode())
        h.update(a.tobytes())
    for t in s.textures:
        t = np.ascontiguousarray(t)
        h.update(str(t.shape).encode())
        h.update(t.tobytes())
    objs = [
        (o.object_id, o.category, o.center_xyz, o.size_xyz, o.yaw_rad, o.front_xy, o.source)
        for o in s.objects
    ]
    h.update(json.dumps(objs).encode())
    return h.hexdigest()[:16]


def episodes_digest(eps) -> str:
    data = json.dumps([episode_to_dict(e) for e in eps], sort_keys=True)
    return hashlib.sha256(data.encode()).hexdigest()[:16]


@pytest.fixture(scope="module")
def scene():
    return ProceduralScene(5, FAST)


def test_default_scenes_are_bit_identical_to_before(scene):
    assert scene_digest(scene) == "3c7c9aa55f21268d"
    assert scene_digest(ProceduralScene(1)) == "a88cc77b0f965913"
    assert ProceduralSceneConfig().non_defaults() == {}


def test_default_episodes_are_bit_identical_to_before(scene):
    eps = generate_episodes(scene, "imagenav", 3, seed=2, sim_config=CFG)
    assert episodes_digest(eps) == "921c414d866fb1c3"
    inst = generate_episodes(
        scene, "instance_imagenav", 3, seed=2, sim_config=CFG, instance_goal_size=(48, 48)
    )
    assert episodes_digest(inst) == "564840f62b46b431"


def test_palette_seed_changes_textures_not_layout(scene):
    a = ProceduralScene(5, ProceduralSceneConfig(texture_size=32, photo_size=64, palette_seed=7))
    b = ProceduralScene(5, ProceduralSceneConfig(texture_size=32, photo_size=64, palette_seed=8))
    for other in (a, b):
        assert other.vertices.tobytes() == scene.vertices.tobytes()
        assert other.triangles.tobytes() == scene.triangles.tobytes()
        assert [o.object_id for o in other.objects] == [o.object_id for o in scene.objects]
    # The first texture is a wall texture: different per palette, the same per seed.
    assert a.textures[0].tobytes() != scene.textures[0].tobytes()
    assert a.textures[0].tobytes() != b.textures[0].tobytes()
    again = ProceduralScene(
        5, ProceduralSceneConfig(texture_size=32, photo_size=64, palette_seed=7)
    )
    assert scene_digest(again) == scene_digest(a)


def test_tile_sizes_scale_wall_and_floor_uvs(scene):
    cfg = ProceduralSceneConfig(texture_size=32, photo_size=64, wall_tile_m=0.5, floor_tile_m=3.0)
    s = ProceduralScene(5, cfg)
    assert s.vertices.tobytes() == scene.vertices.tobytes()
    tri_z = s.vertices[s.triangles][:, :, 2]
    # Textures 5-8 are the floor textures (after the five wall textures); floor
    # polygons have uv = xy / tile, so 1.5 m -> 3.0 m halves them.
    floor = np.all(np.abs(tri_z) < 1e-9, axis=1) & np.isin(s.tri_texture, [5, 6, 7, 8])
    assert floor.sum() >= 3
    np.testing.assert_allclose(s.tri_uv[floor], scene.tri_uv[floor] * 0.5, atol=1e-9)
    walls = (np.ptp(tri_z, axis=1) > 1e-6) & (s.tri_object < 0)
    changed = ~np.all(np.isclose(s.tri_uv[walls], scene.tri_uv[walls]), axis=(1, 2))
    assert changed.mean() > 0.5


def test_new_options_round_trip_through_the_scene_ref():
    cfg = ProceduralSceneConfig(
        texture_size=32, photo_size=64, palette_seed=3, wall_tile_m=0.7, floor_tile_m=2.0,
        furniture_per_room=(3, 5),
    )  # fmt: skip
    s = ProceduralScene(2, cfg)
    params = s.ref.to_dict()["params"]
    assert params["palette_seed"] == 3 and params["wall_tile_m"] == 0.7
    again = scene_from_ref(s.ref.to_dict())
    assert scene_digest(again) == scene_digest(s)


@pytest.mark.parametrize(
    "kwargs",
    [
        {"palette_seed": -1},
        {"palette_seed": 1.5},
        {"palette_seed": True},
        {"wall_tile_m": 0.0},
        {"floor_tile_m": math.inf},
        {"wall_tile_m": 11.0},
    ],
)
def test_bad_options_are_rejected(kwargs):
    with pytest.raises(ConfigError, match=next(iter(kwargs))):
        ProceduralSceneConfig(**kwargs)


def test_instance_camera_ranges_are_options(scene):
    eps = generate_episodes(
        scene, "instance_imagenav", 4, seed=3, sim_config=CFG, instance_goal_size=(40, 30),
        instance_hfov_range_deg=(110.0, 110.0), instance_height_range_m=(1.3, 1.3),
    )  # fmt: skip
    for e in eps:
        k = e.goal_intrinsics
        assert (k.width, k.height) == (40, 30)
        assert math.degrees(2 * math.atan(k.width / 2 / k.fx)) == pytest.approx(110.0)
        floor = float(e.goal_world_from_cam[2, 3]) - 1.3
        assert abs(floor) < 0.05  # the procedural floor is z = 0


def test_agent_camera_height_sets_imagenav_goal_height(scene):
    cfg = SimConfig(sensor=SensorConfig(width=32, height=32, height_m=1.4))
    for e in generate_episodes(scene, "imagenav", 2, seed=4, sim_config=cfg):
        assert e.goal_camera_height_m == pytest.approx(1.4)


@pytest.mark.parametrize(
    "kwargs",
    [
        {"instance_hfov_range_deg": (120.0, 60.0)},
        {"instance_hfov_range_deg": (5.0, 60.0)},
        {"instance_height_range_m": (0.5,)},
        {"instance_height_range_m": "tall"},
    ],
)
def test_bad_instance_ranges_are_rejected(scene, kwargs):
    with pytest.raises(ConfigError, match=next(iter(kwargs))):
        generate_episodes(scene, "instance_imagenav", 1, sim_config=CFG, **kwargs)
