"""Episodes: generation, the JSON format, habitat-lab readers (real Gibson split), reset checks."""

from __future__ import annotations

import gzip
import json
import math
from pathlib import Path

import numpy as np
import pytest

from anyimagenav.errors import ConfigError, DegenerateInputError
from anyimagenav.geometry import camera_yaw_pitch
from anyimagenav.sim import (
    DIFFICULTY_RANGES_M,
    ImageNavEpisode,
    InstanceImageNavEpisode,
    MeshSimulator,
    ProceduralScene,
    ProceduralSceneConfig,
    SceneRef,
    SensorConfig,
    SimConfig,
    camera_world_from_cam,
    generate_episodes,
    habitat_imagenav_goal_yaw,
    load_episodes,
    read_habitat_episodes,
    save_episodes,
)
from anyimagenav.sim.fixtures import two_rooms
from anyimagenav.types import CameraIntrinsics

pytest.importorskip("open3d")

GIBSON = Path("/work/shared/data/gibson-imagenav-val")
CFG = SimConfig(sensor=SensorConfig(width=32, height=32))


@pytest.fixture(scope="module")
def scene():
    return ProceduralScene(2, ProceduralSceneConfig(texture_size=32, photo_size=64))


@pytest.fixture(scope="module")
def imagenav(scene):
    return generate_episodes(scene, "imagenav", 6, seed=4, sim_config=CFG)


@pytest.fixture(scope="module")
def instance(scene):
    return generate_episodes(
        scene, "instance_imagenav", 3, seed=4, sim_config=CFG, instance_goal_size=(64, 48)
    )


def test_generated_imagenav_episodes_respect_their_difficulty(imagenav, scene):
    sim = MeshSimulator(scene, CFG)
    for k, ep in enumerate(imagenav):
        assert ep.difficulty == ("easy", "medium", "hard")[k % 3]
        lo, hi = DIFFICULTY_RANGES_M[ep.difficulty]
        assert lo <= ep.geodesic_distance_m < hi
        assert ep.euclidean_distance_m <= ep.geodesic_distance_m + 1e-9
        assert sim.is_navigable(ep.start_xyz[:2]) and sim.is_navigable(ep.goal_xyz[:2])
        assert ep.goal_camera_height_m == pytest.approx(CFG.sensor.height_m)
        assert ep.goal_pitch_rad == pytest.approx(0.0, abs=1e-12)
        assert ep.goal_intrinsics == CFG.sensor.intrinsics
        assert ep.settings.success_distance_m == 1.0 and ep.settings.max_steps == 500


def test_generation_is_deterministic(imagenav, scene):
    again = generate_episodes(scene, "imagenav", 6, seed=4, sim_config=CFG)
    for a, b in zip(imagenav, again):
        assert a.episode_id == b.episode_id
        assert a.start_xyz.tobytes() == b.start_xyz.tobytes()
        assert a.goal_world_from_cam.tobytes() == b.goal_world_from_cam.tobytes()


def test_instance_goals_follow_the_dataset_recipe(instance, scene):
    for ep in instance:
        assert isinstance(ep, InstanceImageNavEpisode)
        obj = scene.object_by_id(ep.object_id)
        assert ep.object_category == obj.category
        assert 60.0 <= ep.goal_intrinsics.hfov_deg <= 120.0
        assert (ep.goal_intrinsics.width, ep.goal_intrinsics.height) == (64, 48)
        assert 0.8 <= ep.goal_camera_height_m <= 1.5
        assert abs(math.degrees(ep.goal_pitch_rad)) <= 20.0 + 1e-9
        d = float(np.hypot(*(np.asarray(obj.center_xyz[:2]) - ep.goal_xyz[:2])))
        assert 1.0 - 1e-9 <= d <= 2.5 + 1e-9
        assert ep.settings.max_steps == 1000


def test_reset_renders_the_goal_image_at_the_goal_pose(instance, scene):
    sim = MeshSimulator(scene, CFG)
    ep = instance[0]
    obs = sim.reset(ep)
    goal = sim.goal_image()
    assert goal.rgb.shape == (48, 64, 3)
    assert goal.world_from_cam_gt.tobytes() == ep.goal_world_from_cam.tobytes()
    rgb, _ = sim.render(ep.goal_world_from_cam, ep.goal_intrinsics)
    assert rgb.tobytes() == goal.rgb.tobytes()
    np.testing.assert_allclose(obs.world_from_cam[:2, 3], ep.start_xyz[:2])
    yaw, _ = camera_yaw_pitch(obs.world_from_cam)
    assert yaw == pytest.approx(ep.start_yaw_rad)
    assert sim.geodesic_distance_m(ep.start_xyz[:2], ep.goal_xyz[:2]) == pytest.approx(
        ep.geodesic_distance_m
    )


def test_save_and_load_round_trip(imagenav, instance, tmp_path):
    for name in ("eps.json", "eps.json.gz"):
        path = save_episodes(imagenav + instance, tmp_path / name)
        back = load_episodes(path)
        assert [type(e) for e in back] == [type(e) for e in imagenav + instance]
        for a, b in zip(imagenav + instance, back):
            assert a.episode_id == b.episode_id and a.scene == b.scene
            np.testing.assert_array_equal(a.start_xyz, b.start_xyz)
            np.testing.assert_array_equal(a.goal_world_from_cam, b.goal_world_from_cam)
            assert a.goal_intrinsics == b.goal_intrinsics
            assert a.geodesic_distance_m == b.geodesic_distance_m
            assert a.difficulty == b.difficulty and a.settings == b.settings
    doc = json.loads((tmp_path / "eps.json").read_text())
    assert doc["format"] == "anyimagenav.episodes" and doc["version"] == 1
    assert doc["episodes"][-1]["object_id"] == instance[-1].object_id


def test_load_episodes_rejects_bad_files(tmp_path):
    bad = tmp_path / "bad.json"
    bad.write_text("{nope")
    with pytest.raises(ConfigError):
        load_episodes(bad)
    bad.write_text(json.dumps({"episodes": []}))
    with pytest.raises(ConfigError, match="read_habitat_episodes"):
        load_episodes(bad)
    bad.write_text(json.dumps({"format": "anyimagenav.episodes", "version": 99, "episodes": []}))
    with pytest.raises(ConfigError, match="version"):
        load_episodes(bad)
    bad.write_text(
        json.dumps(
            {"format": "anyimagenav.episodes", "version": 1, "episodes": [{"episode_id": "x"}]}
        )
    )
    with pytest.raises(ConfigError, match="episode 0"):
        load_episodes(bad)


def _episode(scene_ref, start, goal_xy, geo=2.0):
    pose = camera_world_from_cam([goal_xy[0], goal_xy[1], 0.88], 0.0)
    return ImageNavEpisode(
        episode_id="e",
        scene=scene_ref,
        start_xyz=np.array(start, dtype=float),
        start_yaw_rad=0.0,
        goal_world_from_cam=pose,
        goal_intrinsics=CameraIntrinsics.from_hfov(16, 16, 90),
        geodesic_distance_m=geo,
    )


def test_reset_rejects_bad_episodes():
    scene = two_rooms()
    sim = MeshSimulator(scene, CFG)
    ref = scene.ref
    with pytest.raises(DegenerateInputError, match="start"):
        sim.reset(_episode(ref, [-1.95, 0.0, 0.0], [-1.0, 0.0]))  # against a wall
    with pytest.raises(DegenerateInputError, match="not navigable"):
        sim.reset(_episode(ref, [-1.0, 0.0, 0.0], [5.0, 0.0]))
    with pytest.raises(DegenerateInputError, match="unreachable"):
        sim.reset(_episode(ref, [-1.0, 0.0, 0.0], [1.5, 0.0]))
    with pytest.raises(DegenerateInputError):
        _episode(ref, [np.nan, 0.0, 0.0], [1.5, 0.0])
    with pytest.raises(DegenerateInputError):
        _episode(ref, [0.0, 0.0, 0.0], [math.inf, 0.0])
    other = _episode(SceneRef("procedural", seed=99), [-1.0, 0.0, 0.0], [-0.5, 0.0])
    ok = MeshSimulator(
        ProceduralScene(2, ProceduralSceneConfig(texture_size=16, photo_size=16, use_photos=False)),
        CFG,
    )
    with pytest.raises(ConfigError, match="belongs to scene"):
        ok.reset(other)
    sim.reset(_episode(ref, [-1.0, 0.0, 0.0], [-0.5, 0.0]))  # a good one works


def test_generate_episodes_rejects_bad_arguments(scene):
    with pytest.raises(ConfigError):
        generate_episodes(scene, "pointnav", 1)
    with pytest.raises(ConfigError):
        generate_episodes(scene, "imagenav", 1, difficulties=("impossible",))
    with pytest.raises(DegenerateInputError):
        generate_episodes(two_rooms(), "instance_imagenav", 1)  # no objects
    with pytest.raises(DegenerateInputError):
        # Rooms 2 m wide cannot host a 5-10 m episode.
        generate_episodes(two_rooms(), "imagenav", 1, difficulties=("hard",), max_tries=5)


# ------------------------------------------------------------------ habitat-lab files


def test_goal_yaw_matches_habitat_lab_derivation():
    # habitat-lab: a = RandomState(abs(hash(id)) % 2**32).uniform(0, 2 pi), rotation
    # [0, sin(a/2), 0, cos(a/2)]; the agent's -Z then points along our yaw a + pi/2.
    for eid in (0, 7, 1234):
        a = np.random.RandomState(eid).uniform(0, 2 * np.pi)
        want = (a + math.pi / 2 + math.pi) % (2 * math.pi) - math.pi
        assert habitat_imagenav_goal_yaw(eid) == pytest.approx(want)
    # String ids depend on PYTHONHASHSEED; with a fixed seed the result is reproducible.
    y0 = habitat_imagenav_goal_yaw("17", python_hash_seed=0)
    assert y0 == habitat_imagenav_goal_yaw("17", python_hash_seed=0)
    assert y0 != habitat_imagenav_goal_yaw("17", python_hash_seed=1)


@pytest.mark.skipif(not GIBSON.is_dir(), reason="the Gibson ImageNav split is not available")
def test_real_gibson_split_reads_consistently():
    files = sorted(GIBSON.glob("*.json.gz"))
    assert len(files) == 14
    total = 0
    counts: dict[str, int] = {}
    for f in files:
        eps = read_habitat_episodes(f)
        raw = json.load(gzip.open(f))
        total += len(eps)
        z_start = np.array([e.start_xyz[2] for e in eps])
        for e, r in zip(eps, raw):
            counts[e.difficulty] = counts.get(e.difficulty, 0) + 1
            goal_floor = np.asarray(e.info["goal_position_xyz"])
            # Straight line never longer than the geodesic (3-D, floor points).
            assert float(np.linalg.norm(goal_floor - e.start_xyz)) <= e.geodesic_distance_m + 1e-5
            # Habitat (x, y, z) -> ours (x, -z, y).
            hx, hy, hz = r["start_position"]
            np.testing.assert_allclose(e.start_xyz, [hx, -hz, hy])
            # The goal camera sits 1.25 m above the goal floor point, level, with the
            # yaw habitat-lab derives from the (int) episode id.
            np.testing.assert_allclose(e.goal_xyz, goal_floor + [0.0, 0.0, 1.25], atol=1e-6)
            yaw, pitch = camera_yaw_pitch(e.goal_world_from_cam)
            assert pitch == pytest.approx(0.0, abs=1e-9)
            assert yaw == pytest.approx(habitat_imagenav_goal_yaw(r["episode_id"]), abs=1e-9)
            if e.difficulty != "extra":
                lo, hi = DIFFICULTY_RANGES_M[e.difficulty]
                assert lo <= e.geodesic_distance_m <= hi + 1e-6
        # One floor per scene for the single-storey scenes: every start and goal
        # height within 0.25 m of each other. (Mosquito, Sands, Scioto and Sisters
        # hold episodes on several storeys, a few of them across stairs.)
        heights = np.concatenate([z_start, [e.info["goal_position_xyz"][2] for e in eps]])
        if np.ptp(z_start) < 0.3:
            assert np.ptp(heights) < 0.25, f.name
        else:
            assert f.name.split(".")[0] in {"Mosquito", "Sands", "Scioto", "Sisters"}
    assert total == 4901
    assert counts == {"easy": 1400, "medium": 1400, "hard": 1400, "extra": 701}


def test_start_yaw_from_habitat_quaternion(tmp_path):
    # Rotation about Habitat +Y by a: the agent looks along our yaw a + pi/2.
    a = 0.7
    ep = {
        "episode_id": 3,
        "scene_id": "data/scene_datasets/gibson/X.glb",
        "start_position": [1.0, 0.2, -2.0],
        "start_rotation": [0.0, math.sin(a / 2), 0.0, math.cos(a / 2)],
        "info": {"geodesic_distance": 3.5, "difficulty": "medium"},
        "goals": [{"position": [2.0, 0.2, -4.0], "radius": None}],
    }
    path = tmp_path / "w.json.gz"
    with gzip.open(path, "wt") as fh:
        json.dump({"episodes": [ep]}, fh)
    (e,) = read_habitat_episodes(
        path, goal_camera_height_m=0.88, goal_size=(64, 48), goal_hfov_deg=79
    )
    assert e.start_yaw_rad == pytest.approx(a + math.pi / 2)
    np.testing.assert_allclose(e.start_xyz, [1.0, 2.0, 0.2])
    np.testing.assert_allclose(e.goal_xyz, [2.0, 4.0, 1.08])
    assert e.goal_intrinsics == CameraIntrinsics.from_hfov(64, 48, 79)
    assert e.scene.path == "data/scene_datasets/gibson/X.glb"


def test_instance_imagenav_v1_reader(tmp_path):
    # A goal camera 1.2 m up looking along Habitat -X (our -X), pitched down 10 deg.
    yaw_h = math.pi / 2  # rotation about +Y by 90 deg turns -Z into -X
    pitch = math.radians(-10)
    qy = np.array([0.0, math.sin(yaw_h / 2), 0.0, math.cos(yaw_h / 2)])
    qx = np.array([math.sin(pitch / 2), 0.0, 0.0, math.cos(pitch / 2)])

    def qmul(p, q):  # xyzw Hamilton product
        x1, y1, z1, w1 = p
        x2, y2, z2, w2 = q
        return [
            w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
            w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2,
            w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2,
            w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2,
        ]

    doc = {
        "goals": {
            "abc_17": {
                "object_id": 17,
                "object_category": "chair",
                "position": [0.0, 0.5, 1.0],
                "image_goals": [
                    {
                        "position": [5, 1, 5],
                        "rotation": [0, 0, 0, 1],
                        "hfov": 90,
                        "image_dimensions": [512, 512],
                    },
                    {
                        "position": [1.5, 1.2, 1.0],
                        "rotation": qmul(qy, qx),
                        "hfov": 100.0,
                        "image_dimensions": [480, 640],
                        "frame_coverage": 0.2,
                    },
                ],
                "view_points": [],
            }
        },
        "episodes": [
            {
                "episode_id": "0",
                "scene_id": "hm3d/val/00800-abc/abc.basis.glb",
                "start_position": [3.0, 0.0, 3.0],
                "start_rotation": [0, 0, 0, 1],
                "info": {"geodesic_distance": 4.0},
                "goals": [],
                "goal_object_id": "17",
                "goal_image_id": 1,
                "object_category": "chair",
            }
        ],
    }
    path = tmp_path / "inst.json.gz"
    with gzip.open(path, "wt") as fh:
        json.dump(doc, fh)
    (e,) = read_habitat_episodes(path)
    assert isinstance(e, InstanceImageNavEpisode)
    assert e.object_id == "17" and e.object_category == "chair"
    np.testing.assert_allclose(e.goal_xyz, [1.5, -1.0, 1.2])
    yaw, pit = camera_yaw_pitch(e.goal_world_from_cam)
    assert yaw == pytest.approx(math.pi) or yaw == pytest.approx(-math.pi)
    assert pit == pytest.approx(pitch)
    assert (e.goal_intrinsics.width, e.goal_intrinsics.height) == (640, 480)
    assert e.goal_intrinsics.hfov_deg == pytest.approx(100.0)
    np.testing.assert_allclose(e.object_center_xyz, [0.0, -1.0, 0.5])
    assert e.start_yaw_rad == pytest.approx(math.pi / 2)
    assert e.difficulty == "medium"


def test_habitat_reader_rejects_bad_files(tmp_path):
    bad = tmp_path / "b.json"
    bad.write_text(json.dumps({"nothing": 1}))
    with pytest.raises(ConfigError):
        read_habitat_episodes(bad)
    bad.write_text(json.dumps([{"episode_id": 0, "scene_id": "x"}]))
    with pytest.raises(ConfigError, match="missing field"):
        read_habitat_episodes(bad)
    bad.write_text(
        json.dumps(
            [
                {
                    "episode_id": 0,
                    "scene_id": "x",
                    "start_position": [float("nan"), 0, 0],
                    "start_rotation": [0, 0, 0, 1],
                    "info": {"geodesic_distance": 1},
                    "goals": [{"position": [0, 0, 0]}],
                }
            ]
        )
    )
    with pytest.raises(DegenerateInputError):
        read_habitat_episodes(bad)


def test_saved_files_validate_against_the_published_schema(imagenav, instance, tmp_path):
    jsonschema = pytest.importorskip("jsonschema")
    from anyimagenav.sim import EPISODE_SCHEMA

    path = save_episodes(imagenav + instance, tmp_path / "eps.json")
    jsonschema.validate(json.loads(path.read_text()), EPISODE_SCHEMA)
    broken = json.loads(path.read_text())
    del broken["episodes"][0]["goal_camera"]
    with pytest.raises(jsonschema.ValidationError):
        jsonschema.validate(broken, EPISODE_SCHEMA)


def test_loaded_mesh_runs_episodes_and_matches_file_refs_by_name(scene, tmp_path):
    from anyimagenav.sim import export_glb, load_scene

    path = export_glb(scene, tmp_path / "apt.glb")
    loaded = load_scene(path, use_cache=False)
    (ep,) = generate_episodes(loaded, "imagenav", 1, seed=0, sim_config=CFG)
    assert ep.scene.kind == "file" and ep.scene.path == str(path)
    sim = MeshSimulator(loaded, CFG)
    sim.reset(ep)
    # Dataset files store relative scene paths; the same file name matches.
    moved = ImageNavEpisode(
        episode_id=ep.episode_id,
        scene=SceneRef("file", path="data/scene_datasets/apt.glb"),
        start_xyz=ep.start_xyz,
        start_yaw_rad=ep.start_yaw_rad,
        goal_world_from_cam=ep.goal_world_from_cam,
        goal_intrinsics=ep.goal_intrinsics,
        geodesic_distance_m=ep.geodesic_distance_m,
    )
    sim.reset(moved)
    other = ImageNavEpisode(
        episode_id="x",
        scene=SceneRef("file", path="elsewhere/other.glb"),
        start_xyz=ep.start_xyz,
        start_yaw_rad=0.0,
        goal_world_from_cam=ep.goal_world_from_cam,
        goal_intrinsics=ep.goal_intrinsics,
        geodesic_distance_m=1.0,
    )
    with pytest.raises(ConfigError, match="belongs to scene"):
        sim.reset(other)


def test_habitat_reader_names_the_episode_on_malformed_values(tmp_path):
    bad = tmp_path / "b.json"
    ep = {
        "episode_id": 0,
        "scene_id": "x",
        "start_position": [0.0, 0.0],  # two numbers
        "start_rotation": [0, 0, 0, 1],
        "info": {"geodesic_distance": 1},
        "goals": [{"position": [0, 0, 0]}],
    }
    bad.write_text(json.dumps([ep]))
    with pytest.raises(ConfigError, match="episode 0"):
        read_habitat_episodes(bad)
