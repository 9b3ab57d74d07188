"""``anyimagenav navigate`` end to end on a scan and a photo the library did not make."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from anyimagenav.cli import main
from anyimagenav.sim import (
    ProceduralScene,
    ProceduralSceneConfig,
    RaycastRenderer,
    SensorConfig,
    SimConfig,
    camera_world_from_cam,
    export_glb,
    generate_episodes,
)
from anyimagenav.types import CameraIntrinsics

pytest.importorskip("open3d")
cv2 = pytest.importorskip("cv2")


@pytest.fixture(scope="module")
def user_data(tmp_path_factory):
    """A scan on disk, a goal photo from another camera (PNG), a start, the photo's pose."""
    scene = ProceduralScene(2, ProceduralSceneConfig(texture_size=32, photo_size=64))
    cfg = SimConfig(sensor=SensorConfig(width=32, height=32))
    (ep,) = generate_episodes(scene, "imagenav", 1, seed=1, difficulties=("easy",), sim_config=cfg)
    data = tmp_path_factory.mktemp("data")
    scan = export_glb(scene, data / "scan.glb")
    # The photo: a 96x72 camera with a 70 deg field of view, 1.2 m high, looking a
    # little down; the agent's camera is 64x64, 90 deg, 0.88 m.
    g = ep.goal_world_from_cam
    yaw = ep.goal_yaw_rad
    pose = camera_world_from_cam([g[0, 3], g[1, 3], 1.2], yaw, math.radians(-5))
    rgb, _, _ = RaycastRenderer(scene).render(pose, CameraIntrinsics.from_hfov(96, 72, 70))
    photo = data / "photo.png"
    assert cv2.imwrite(str(photo), rgb[..., ::-1])
    return {
        "data": data,
        "scan": scan,
        "photo": photo,
        "start": f"{ep.start_xyz[0]:.4f},{ep.start_xyz[1]:.4f},{math.degrees(ep.start_yaw_rad):.3f}",
        "goal_pose": f"{g[0, 3]:.4f},{g[1, 3]:.4f},1.2,{math.degrees(yaw):.3f}",
    }


def test_navigate_scores_a_users_scan_and_photo(user_data, tmp_path, monkeypatch, capsys):
    cache = tmp_path / "cache"
    monkeypatch.setenv("ANYIMAGENAV_CACHE_DIR", str(cache))
    out = tmp_path / "run"
    code = main(
        [
            "navigate", "--scene", str(user_data["scan"]), "--goal", str(user_data["photo"]),
            "--goal-hfov", "70", f"--goal-pose={user_data['goal_pose']}",
            f"--start={user_data['start']}", "--out", str(out),
            "--resolution", "64x64", "--max-steps", "25", "--fps", "4",
        ]
    )  # fmt: skip
    assert code == 0
    printed = capsys.readouterr().out
    assert "anyimagenav navigate" in printed and "Against the given goal pose" in printed
    m = json.loads((out / "metrics.json").read_text())
    assert m["scored"] is True and m["goal_intrinsics"] == "hfov"
    assert m["goal_hfov_deg"] == pytest.approx(70.0)
    for key in ("eps_pos_m", "eps_head_deg", "spl", "path_length_m", "geodesic_distance_m"):
        assert isinstance(m[key], float) and math.isfinite(m[key]), key
    assert 1.5 <= m["geodesic_distance_m"] < 3.0  # the easy episode's start and goal
    assert 1 <= m["steps"] <= 25 and 0.0 <= m["eps_head_deg"] <= 180.0
    assert m["success"] in (0.0, 1.0)
    assert (out / "bev.png").is_file() and (out / "scene_topdown.png").is_file()
    assert any((out / f"episode.{ext}").is_file() for ext in ("mp4", "gif"))
    # Nothing next to the scan; its cache went to the user cache directory.
    assert sorted(p.name for p in user_data["data"].iterdir()) == ["photo.png", "scan.glb"]
    assert len(list((cache / "scenes").glob("scan-*.npz"))) == 1


def test_navigate_without_a_pose_or_intrinsics_drives_unscored(user_data, tmp_path):
    from anyimagenav.apps.navigate import navigate_cli

    res = navigate_cli(
        scene=str(user_data["scan"]),
        goal=str(user_data["photo"]),
        start=user_data["start"],
        out=str(tmp_path / "run"),
        resolution=(48, 48),
        max_steps=6,
        video=False,
    )
    m = res["metrics"]
    assert m["scored"] is False and m["goal_intrinsics"] == "unknown"
    assert m["goal_hfov_deg"] is None and "success" not in m
    assert 1 <= m["steps"] <= 6 and math.isfinite(m["path_length_m"])
    assert res["paths"]["video"] is None and (tmp_path / "run" / "metrics.json").is_file()
    start = [float(v) for v in user_data["start"].split(",")]
    if m["steps"] == 6 and not m["stopped"]:
        assert m["stop_reason"] == "simulator step limit"
    assert (
        m["path_length_m"]
        >= float(np.hypot(m["final_xy_yaw_deg"][0] - start[0], m["final_xy_yaw_deg"][1] - start[1]))
        - 1e-6
    )


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        (["--goal", "{data}/nope.png"], "goal photo: no such image file"),
        (["--goal", "{data}/scan.glb"], "is not an image OpenCV can read"),
        (["--goal-intrinsics", "100,100,48"], "--goal-intrinsics: expected FX,FY,CX,CY"),
        (["--goal-intrinsics", "100,100,48,36", "--start", "1,2"], "--start: expected X,Y,YAW_DEG"),
        (["--start", "50,50,0"], "start: no floor under [50.0, 50.0"),
    ],
)
def test_navigate_errors_name_what_is_wrong(user_data, tmp_path, capsys, extra, message):
    args = {
        "--scene": str(user_data["scan"]),
        "--goal": str(user_data["photo"]),
        "--start": user_data["start"],
        "--out": str(tmp_path / "run"),
    }
    it = iter(extra)
    for k in it:
        args[k] = next(it).format(data=user_data["data"])
    argv = ["navigate", "--resolution", "32x32", "--max-steps", "2", "--no-video"]
    argv += [f"{k}={v}" for k, v in args.items()]
    assert main(argv) == 1
    err = capsys.readouterr().err
    assert err.startswith("anyimagenav navigate: error:") and message in err, err


def test_eval_runs_an_episode_file_that_names_its_goal_photo(user_data, tmp_path, monkeypatch):
    import anyimagenav.sim.mesh_sim as mesh_sim
    from anyimagenav.sim import goal_photo_intrinsics, load_scene, make_episode, save_episodes

    scan = load_scene(user_data["scan"])
    s = [float(v) for v in user_data["start"].split(",")]
    g = [float(v) for v in user_data["goal_pose"].split(",")]
    ep = make_episode(
        [s[0], s[1], scan.floor_z],
        math.radians(s[2]),
        camera_world_from_cam(g[:3], math.radians(g[3])),
        goal_photo_intrinsics(96, 72, hfov_deg=70),
        goal_image_path="photo.png",  # relative to the episode file
        geodesic_distance_m=2.0,
        scene=scan.ref,
    )
    set_dir = user_data["data"].parent / "set"
    set_dir.mkdir(exist_ok=True)
    (set_dir / "photo.png").write_bytes(user_data["photo"].read_bytes())
    path = save_episodes([ep], set_dir / "eps.json")
    doc = json.loads(path.read_text())
    doc["settings"] = {
        "task": "imagenav", "action_space": "continuous", "max_steps": 4,
        "sensor": {"width": 32, "height": 32, "hfov_deg": 90.0, "height_m": 0.88},
    }  # fmt: skip
    path.write_text(json.dumps(doc))
    read = []
    real = mesh_sim.load_goal_photo
    monkeypatch.setattr(
        mesh_sim, "load_goal_photo", lambda p, *a, **k: read.append(str(p)) or real(p, *a, **k)
    )
    out = tmp_path / "run"
    assert main(["eval", "--episodes", str(path), "--out", str(out), "--no-progress"]) == 0
    (line,) = (out / "results.jsonl").read_text().splitlines()
    rec = json.loads(line)
    assert rec["status"] == "ok", rec
    assert read == [str(set_dir / "photo.png")]
    assert math.isfinite(rec["metrics"]["eps_pos_m"])
