"""Goal photos from files, episodes for any simulator, and the simulator author's helpers."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from anyimagenav.actions import DiscreteAction, MoveBy
from anyimagenav.errors import ConfigError, ShapeError
from anyimagenav.sim import (
    DEFAULT_GOAL_HFOV_DEG,
    MeshSimulator,
    SceneRef,
    SensorConfig,
    SimConfig,
    camera_world_from_cam,
    check_action,
    goal_photo_intrinsics,
    load_episodes,
    load_goal_photo,
    make_episode,
    resolve_move_by,
    save_episodes,
)
from anyimagenav.sim.fixtures import box_room
from anyimagenav.types import CameraIntrinsics

cv2 = pytest.importorskip("cv2")

CFG = SimConfig(sensor=SensorConfig(width=32, height=32))


def _photo(w: int = 40, h: int = 30) -> np.ndarray:
    """A picture no simulator made: a colour gradient with a distinct top-left corner."""
    img = np.zeros((h, w, 3), np.uint8)
    img[..., 0] = np.linspace(0, 255, w, dtype=np.uint8)[None, :]
    img[..., 1] = np.linspace(0, 255, h, dtype=np.uint8)[:, None]
    img[..., 2] = 77
    img[:3, :3] = (255, 0, 0)
    return img


def _save(path, rgb):
    assert cv2.imwrite(str(path), np.ascontiguousarray(rgb[..., ::-1]))
    return path


def _episode(photo=None, intr=None, **kw):
    return make_episode(
        [-1.5, 0.0, 0.0],
        0.0,
        camera_world_from_cam([1.5, 0.5, 0.88], 0.3),
        intr if intr is not None else CameraIntrinsics.from_hfov(40, 30, 70),
        goal_image_path=photo,
        **kw,
    )


def test_load_goal_photo_reads_rgb_in_order(tmp_path):
    rgb = _photo()
    got = load_goal_photo(_save(tmp_path / "g.png", rgb), CameraIntrinsics.from_hfov(40, 30, 70))
    assert got.dtype == np.uint8 and got.shape == (30, 40, 3)
    np.testing.assert_array_equal(got, rgb)
    grey = tmp_path / "grey.png"
    assert cv2.imwrite(str(grey), rgb[..., 1])
    g = load_goal_photo(grey)
    assert g.shape == (30, 40, 3) and (g[..., 0] == rgb[..., 1]).all()


def test_load_goal_photo_errors_name_the_field_and_file(tmp_path):
    with pytest.raises(ConfigError, match=r"goal_image_path: no such image file .*missing\.png"):
        load_goal_photo(tmp_path / "missing.png")
    bad = tmp_path / "notes.png"
    bad.write_text("not an image")
    with pytest.raises(ConfigError, match=r"--goal: .*notes\.png.* not an image"):
        load_goal_photo(bad, field="--goal")
    good = _save(tmp_path / "g.png", _photo())
    with pytest.raises(ShapeError, match=r"g\.png.*40x30, got 64x48"):
        load_goal_photo(good, CameraIntrinsics.from_hfov(64, 48, 70))


def test_goal_photo_intrinsics_from_k_hfov_or_the_default():
    k = goal_photo_intrinsics(40, 30, K=[[50.0, 0, 20.5], [0, 51.0, 15.0], [0, 0, 1]])
    assert (k.fx, k.fy, k.cx, k.cy, k.width, k.height) == (50.0, 51.0, 20.5, 15.0, 40, 30)
    d = goal_photo_intrinsics(40, 30)
    assert d.hfov_deg == pytest.approx(DEFAULT_GOAL_HFOV_DEG)
    assert goal_photo_intrinsics(40, 30, hfov_deg=60).fx == pytest.approx(
        20 / math.tan(math.pi / 6)
    )
    with pytest.raises(ShapeError, match=r"goal_intrinsics: expected a \(3, 3\) K"):
        goal_photo_intrinsics(40, 30, K=np.eye(3)[:2])
    with pytest.raises(ShapeError, match="last row"):
        goal_photo_intrinsics(40, 30, K=[[50, 0, 20], [0, 50, 15], [0, 1, 1]])
    with pytest.raises(ConfigError, match="not both"):
        goal_photo_intrinsics(40, 30, K=np.eye(3), hfov_deg=60)
    with pytest.raises(ConfigError, match=r"\(0, 180\)"):
        goal_photo_intrinsics(40, 30, hfov_deg=180)


def test_mesh_simulator_uses_the_episodes_photo_and_renders_no_goal(tmp_path, monkeypatch):
    pytest.importorskip("open3d")
    rgb = _photo()
    ep = _episode(_save(tmp_path / "goal.png", rgb))
    sim = MeshSimulator(box_room(), CFG)
    calls = []
    real = sim.renderer.render
    monkeypatch.setattr(sim.renderer, "render", lambda *a, **k: calls.append(a[1]) or real(*a, **k))
    sim.reset(ep)
    goal = sim.goal_image()
    np.testing.assert_array_equal(goal.rgb, rgb)
    assert goal.intrinsics == ep.goal_intrinsics
    np.testing.assert_array_equal(goal.world_from_cam_gt, ep.goal_world_from_cam)
    # Only the agent's own 32x32 view was rendered: no goal, of any size.
    assert [(k.width, k.height) for k in calls] == [(32, 32)]


def test_a_rendered_goal_is_rendered_on_first_use_only(monkeypatch):
    pytest.importorskip("open3d")
    sim = MeshSimulator(box_room(), CFG)
    ep = _episode(intr=CameraIntrinsics.from_hfov(64, 48, 70))
    calls = []
    real = sim.renderer.render
    monkeypatch.setattr(sim.renderer, "render", lambda *a, **k: calls.append(a[1]) or real(*a, **k))
    sim.reset(ep)
    assert [(k.width, k.height) for k in calls] == [(32, 32)]
    sim.step(DiscreteAction.TURN_LEFT)
    goal = sim.goal_image()
    assert sim.goal_image() is goal
    assert [(k.width, k.height) for k in calls] == [(32, 32), (32, 32), (64, 48)]
    want, _, _ = real(ep.goal_world_from_cam, ep.goal_intrinsics)
    np.testing.assert_array_equal(goal.rgb, want)


def test_reset_reports_a_bad_goal_photo(tmp_path):
    pytest.importorskip("open3d")
    sim = MeshSimulator(box_room(), CFG)
    with pytest.raises(ConfigError, match=r"episode 'episode-0': goal_image_path: no such"):
        sim.reset(_episode(tmp_path / "gone.png"))
    photo = _save(tmp_path / "g.png", _photo())
    with pytest.raises(ShapeError, match=r"goal_image_path .*g\.png.*40x30, got 64x48"):
        sim.reset(_episode(photo, CameraIntrinsics.from_hfov(64, 48, 70)))


def test_goal_photo_round_trips_through_the_episode_file(tmp_path):
    data = tmp_path / "set"
    data.mkdir()
    _save(data / "goal.png", _photo())
    rel = _episode("goal.png")  # relative: to the episode file's folder
    plain = _episode(None)
    path = save_episodes([rel, plain], data / "eps.json")
    doc = json.loads(path.read_text())
    assert doc["episodes"][0]["goal_image_path"] == "goal.png"
    assert "goal_image_path" not in doc["episodes"][1]  # old files stay as they were
    back = load_episodes(path)
    assert back[0].goal_image_path == str(data / "goal.png")
    assert back[1].goal_image_path is None
    doc["episodes"][0]["goal_image_path"] = 3
    path.write_text(json.dumps(doc))
    with pytest.raises(ConfigError, match="episode 0: goal_image_path must be a non-empty string"):
        load_episodes(path)


def test_make_episode_needs_no_scene_reference():
    ep = _episode()
    assert ep.scene == SceneRef("memory")
    assert ep.geodesic_distance_m == math.inf and ep.difficulty == "extra"
    assert ep.settings.success_distance_m == 1.0 and ep.settings.max_steps == 500
    with pytest.raises(ConfigError, match="goal_image_path must be a file path"):
        _episode("")


def test_resolve_move_by_turns_then_moves_clipped():
    cfg = SimConfig(max_turn_deg=30.0, max_forward_m=0.5)
    yaw, fwd = resolve_move_by(MoveBy(forward_m=2.0, turn_rad=1.0), 0.25, cfg)
    assert yaw == pytest.approx(0.25 + math.radians(30.0)) and fwd == 0.5
    yaw, fwd = resolve_move_by(MoveBy(forward_m=-0.2, turn_rad=-0.1), 3.0, cfg)
    assert yaw == pytest.approx(2.9) and fwd == pytest.approx(-0.2)


def test_mesh_simulator_moves_along_the_new_heading():
    pytest.importorskip("open3d")
    cfg = SimConfig(sensor=SensorConfig(width=16, height=16), max_turn_deg=45.0)
    sim = MeshSimulator(box_room(), cfg)
    sim.reset_to([0.0, 0.0, 0.0], 0.0)
    sim.step(MoveBy(forward_m=0.4, turn_rad=math.pi / 2))  # turn clipped to 45 deg
    st = sim.state
    assert st.yaw_rad == pytest.approx(math.pi / 4)
    np.testing.assert_allclose(
        st.position_xyz[:2], [0.4 / math.sqrt(2), 0.4 / math.sqrt(2)], atol=1e-6
    )


def test_check_action_is_public_and_rejects_other_values():
    assert check_action(DiscreteAction.STOP) is DiscreteAction.STOP
    with pytest.raises(ConfigError, match="expected a DiscreteAction or MoveBy"):
        check_action(1)
