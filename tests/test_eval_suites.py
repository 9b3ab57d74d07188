"""The generalization suite's definition (eval/suites.py): split, variants, pinned episodes."""

from __future__ import annotations

import hashlib
import json
import math
from collections import Counter

import numpy as np
import pytest

from anyimagenav.errors import ConfigError
from anyimagenav.eval.sim_episodes import episode_from_record
from anyimagenav.eval.suites import (
    DEV2_SCENE_SEEDS,
    DEV3_SCENE_SEEDS,
    DEV4_SCENE_SEEDS,
    DEV5_SCENE_SEEDS,
    DEV6_SCENE_SEEDS,
    DEV_SCENE_SEEDS,
    SPLITS,
    SUITE_VERSION,
    TEST_SCENE_SEEDS,
    generalization_suite,
    goal_appearance_of,
    scene_variant,
)

pytest.importorskip("open3d")


def test_splits_are_disjoint_and_large_enough():
    assert set(SPLITS) == {"dev", "dev2", "dev3", "dev4", "dev5", "dev6", "test"}
    assert not set(DEV_SCENE_SEEDS) & set(TEST_SCENE_SEEDS)
    seen = set(TEST_SCENE_SEEDS) | set(DEV_SCENE_SEEDS)
    for dev in (
        DEV2_SCENE_SEEDS,
        DEV3_SCENE_SEEDS,
        DEV4_SCENE_SEEDS,
        DEV5_SCENE_SEEDS,
        DEV6_SCENE_SEEDS,
    ):
        assert len(dev) == 12 and not set(dev) & seen
        seen |= set(dev)
    assert len(DEV_SCENE_SEEDS) + len(TEST_SCENE_SEEDS) >= 20
    # Not the scenes the agent was developed on before the suite (seeds 0-4).
    assert min(DEV_SCENE_SEEDS + TEST_SCENE_SEEDS) > 4


def test_scene_variant_is_pinned_and_in_range():
    v = scene_variant(1000, 0)
    assert (v.palette_seed, v.wall_tile_m, v.floor_tile_m, v.camera_height_m) == (
        223048, 0.81, 2.46, 1.16,
    )  # fmt: skip
    assert v.furniture_per_room == (0, 1) and v.instance_difficulties == ("easy", "medium")
    for split in SPLITS.values():
        vs = [scene_variant(s, i) for i, s in enumerate(split)]
        assert all(0.5 <= x.wall_tile_m <= 2.0 and 0.8 <= x.floor_tile_m <= 2.5 for x in vs)
        assert all(0.6 <= x.camera_height_m <= 1.5 for x in vs)
        assert Counter(x.furniture_per_room for x in vs) == {
            (0, 1): 3, (1, 3): 3, (2, 4): 3, (3, 5): 3,
        }  # fmt: skip
        assert len({x.palette_seed for x in vs}) == len(vs)
    with pytest.raises(ConfigError):
        scene_variant(-1, 0)


def test_first_dev_scene_episodes_are_pinned():
    es = generalization_suite("dev", scenes=1)
    assert [r["episode_id"] for r in es.records] == [
        "procedural-1000-imagenav-s1000-00000",
        "procedural-1000-imagenav-s1000-00001",
        "procedural-1000-imagenav-s1000-00002",
        "procedural-1000-instance_imagenav-s1000-00000",
        "procedural-1000-instance_imagenav-s1000-00001",
    ]
    data = json.dumps([r["episode"] for r in es.records], sort_keys=True)
    assert hashlib.sha256(data.encode()).hexdigest()[:16] == "0e5f3f170eb804c9"
    assert SUITE_VERSION == 1  # bump it (and the digest) whenever the suite changes
    inst = es.records[3]
    assert inst["settings"] == {
        "task": "instance_imagenav",
        "sensor": {"width": 256, "height": 256, "hfov_deg": 90.0, "height_m": 1.16},
        "success_distance_m": 1.0,
        "max_steps": 1000,
    }
    assert es.records[0]["settings"]["max_steps"] == 500
    assert inst["episode"]["goal_camera"]["width"] == 640
    assert inst["episode"]["scene"]["params"]["palette_seed"] == 223048


def test_bad_arguments():
    with pytest.raises(ConfigError, match="split"):
        generalization_suite("train")
    with pytest.raises(ConfigError, match="scenes"):
        generalization_suite("dev", scenes=13)
    for camera in ((320, 240), (320.0, 240, 69.0), (16, 240, 69.0), (320, 240, 170.0), "320x240"):
        with pytest.raises(ConfigError, match="agent_camera"):
            generalization_suite("dev", scenes=1, agent_camera=camera)  # type: ignore[arg-type]


def test_fresh_scene_seeds_follow_the_same_recipe():
    # One fresh seed: the same five-episode recipe as a split's first scene, labelled.
    es = generalization_suite("fresh", scene_seeds=[9200])
    comp = Counter((r["task"], r["difficulty"]) for r in es.records)
    # Index 0 of the set: Instance ImageNav difficulties easy and medium, as dev's first.
    assert comp == {
        ("imagenav", "easy"): 1, ("imagenav", "medium"): 1, ("imagenav", "hard"): 1,
        ("instance_imagenav", "easy"): 1, ("instance_imagenav", "medium"): 1,
    }  # fmt: skip
    assert {r["scene_id"] for r in es.records} == {"procedural-9200"}
    assert {r["suite"]["split"] for r in es.records} == {"fresh"}
    var = scene_variant(9200, 0)
    params = es.records[0]["episode"]["scene"]["params"]
    assert params["palette_seed"] == var.palette_seed
    assert es.records[0]["settings"]["sensor"]["height_m"] == var.camera_height_m
    assert sorted(r["episode_id"] for r in es.records)[0] == "procedural-9200-imagenav-s9200-00000"


def test_fresh_scene_seeds_bad_arguments():
    for label in ("test", "dev", ""):
        with pytest.raises(ConfigError, match="label"):
            generalization_suite(label, scene_seeds=[9200])
    with pytest.raises(ConfigError, match="belong to the 'test' split"):
        generalization_suite("fresh", scene_seeds=[9200, SPLITS["test"][3]])
    for seeds in ([], [9200, 9200]):
        with pytest.raises(ConfigError, match="non-empty and unique"):
            generalization_suite("fresh", scene_seeds=seeds)
    for bad in (-1, 2.5, True, "9200"):
        with pytest.raises(ConfigError, match="non-negative integers"):
            generalization_suite("fresh", scene_seeds=[bad])  # type: ignore[list-item]
    with pytest.raises(ConfigError, match="scenes"):
        generalization_suite("fresh", scene_seeds=[9200], scenes=2)


def test_another_robot_camera_keeps_the_episodes():
    base = generalization_suite("dev", scenes=1)
    other = generalization_suite("dev", scenes=1, agent_camera=(320, 240, 69.0))
    assert other.settings["sensor"] == {
        "width": 320, "height": 240, "hfov_deg": 69.0, "height_m": 0.88,
    }  # fmt: skip
    for a, b in zip(base.records, other.records, strict=True):
        assert b["settings"]["sensor"] == {
            "width": 320, "height": 240, "hfov_deg": 69.0, "height_m": 1.16,
        }  # fmt: skip
        ea, eb = dict(a["episode"]), dict(b["episode"])
        ga, gb = ea.pop("goal_camera"), eb.pop("goal_camera")
        assert ea == eb  # same starts and goal poses
        if a["task"] == "imagenav":  # the goal photo is taken with the robot's camera
            assert (gb["width"], gb["height"], gb["cx"], gb["cy"]) == (320, 240, 160.0, 120.0)
            assert gb["fx"] == pytest.approx(160.0 / math.tan(math.radians(34.5)))
        else:  # an Instance ImageNav photo keeps its own camera
            assert gb == ga and ga["width"] == 640
    kept = generalization_suite(
        "dev", scenes=1, agent_camera=(320, 240, 69.0), imagenav_goal_follows=False
    )
    assert [r["episode"] for r in kept.records] == [r["episode"] for r in base.records]
    assert kept.records[0]["settings"]["sensor"]["width"] == 320


def test_goal_appearance_changes_only_the_goal_cameras_colours():
    base = generalization_suite("dev", scenes=2)
    looks = generalization_suite("dev", scenes=2, goal_appearance=True)
    again = generalization_suite("dev", scenes=2, goal_appearance=True)
    assert [r["episode"] for r in looks.records] == [r["episode"] for r in again.records]
    seen = set()
    for a, b in zip(base.records, looks.records, strict=True):
        ea, eb = dict(a["episode"]), dict(b["episode"])
        sa, sb = dict(ea.pop("settings")), dict(eb.pop("settings"))
        gc = sb.pop("goal_camera")
        assert ea == eb and sa == sb and "goal_camera" not in sa  # only the photo's colours
        assert set(gc) == {"exposure_ev", "white_balance_rgb", "gamma", "jpeg_quality"}
        assert -1.0 <= gc["exposure_ev"] <= 1.0 and gc["white_balance_rgb"][1] == 1.0
        assert 0.8 <= gc["gamma"] <= 1.25 and 50 <= gc["jpeg_quality"] <= 95
        assert gc == goal_appearance_of(int(a["scene_id"].split("-")[1]), a["episode_id"])
        seen.add(gc["jpeg_quality"])
        assert episode_from_record(b).settings.goal_camera.jpeg_quality == gc["jpeg_quality"]
    assert len(seen) > 3  # drawn per episode, not per suite


def test_person_photos_keep_the_goal_place_and_heading():
    base = generalization_suite("dev", scenes=2)
    person = generalization_suite("dev", scenes=2, person_photos=True)
    hfovs = set()
    for a, b in zip(base.records, person.records, strict=True):
        ea, eb = episode_from_record(a), episode_from_record(b)
        if a["task"] != "imagenav":  # Instance photos keep their own cameras
            assert a["episode"] == b["episode"]
            continue
        ga, gb = ea.goal_world_from_cam, eb.goal_world_from_cam
        np.testing.assert_allclose(gb[:2, 3], ga[:2, 3], atol=1e-12)  # same place
        assert eb.goal_yaw_rad == pytest.approx(ea.goal_yaw_rad, abs=1e-9)  # same heading
        np.testing.assert_allclose(gb[:3, :3].T @ gb[:3, :3], np.eye(3), atol=1e-12)
        floor = ga[2, 3] - a["settings"]["sensor"]["height_m"]
        assert 1.4 <= gb[2, 3] - floor <= 1.7
        assert -12.0 <= math.degrees(eb.goal_pitch_rad) <= 3.0
        # roll: the image x axis leaves the horizontal by at most 3 deg
        assert abs(math.degrees(math.asin(gb[2, 0]))) <= 3.0 + 1e-9
        k = eb.goal_intrinsics
        assert (k.width, k.height) == (640, 480)
        hfov = math.degrees(2 * math.atan(320.0 / k.fx))
        assert 60.0 <= hfov <= 75.0
        hfovs.add(round(hfov, 3))
        assert {x: y for x, y in a["episode"].items() if x not in ("goal_world_from_cam", "goal_camera")} == {
            x: y for x, y in b["episode"].items() if x not in ("goal_world_from_cam", "goal_camera")
        }  # fmt: skip
    assert len(hfovs) == 6  # drawn per episode


@pytest.mark.slow
def test_both_splits_generate_with_the_documented_composition():
    total = 0
    for split in SPLITS:
        es = generalization_suite(split)
        comp = Counter((r["task"], r["difficulty"]) for r in es.records)
        assert comp == {
            ("imagenav", "easy"): 12, ("imagenav", "medium"): 12, ("imagenav", "hard"): 12,
            ("instance_imagenav", "easy"): 8, ("instance_imagenav", "medium"): 8,
            ("instance_imagenav", "hard"): 8,
        }  # fmt: skip
        assert len({r["scene_id"] for r in es.records}) == 12
        assert len({r["episode_id"] for r in es.records}) == 60
        total += len(es.records)
    assert total >= 100


def test_benchmark_runs_fresh_scene_seeds():
    import subprocess
    import sys
    from pathlib import Path

    bench = Path(__file__).resolve().parents[1] / "benchmarks" / "bench_generalization.py"
    run = [sys.executable, str(bench), "--mode", "continuous", "--generate-only"]
    ok = subprocess.run([*run, "--scene-seeds", "9200"], capture_output=True, text=True)
    assert ok.returncode == 0, ok.stderr[-2000:]
    assert json.loads(ok.stdout.strip().splitlines()[-1]) == {
        "split": "fresh", "episodes": 5, "scenes": 1, "unique_ids": True,
    }  # fmt: skip
    for extra, why in (
        (["--split", "dev", "--scene-seeds", "9200"], "one of --split and --scene-seeds"),
        ([], "one of --split and --scene-seeds"),
        (["--scene-seeds", "9201-9200"], "must look like"),
        (["--scene-seeds", f"{TEST_SCENE_SEEDS[0]}"], "belong to the 'test' split"),
    ):
        bad = subprocess.run([*run, *extra], capture_output=True, text=True)
        assert bad.returncode == 2 and why in bad.stderr, (extra, bad.stderr[-500:])
