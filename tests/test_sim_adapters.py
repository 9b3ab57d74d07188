"""Habitat frame conversions, the Gymnasium wrapper, pictures, and the Simulator protocol."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from anyimagenav.errors import ConfigError, DegenerateInputError, MissingDependencyError
from anyimagenav.geometry import camera_yaw_pitch
from anyimagenav.sim import (
    MeshSimulator,
    ProceduralScene,
    ProceduralSceneConfig,
    SensorConfig,
    SimConfig,
    Simulator,
    camera_world_from_cam,
    generate_episodes,
    habitat_imagenav_goal_yaw,
)
from anyimagenav.sim.fixtures import box_room
from anyimagenav.sim.habitat import (
    HabitatSimulator,
    habitat_depth_to_ours,
    habitat_quat_xyzw_from_yaw,
    habitat_sensor_state_from_pose,
    pose_from_habitat_sensor_state,
    yaw_from_habitat_quat_xyzw,
)
from anyimagenav.sim.render import depth_to_color, save_observation, save_png, topdown_image

pytest.importorskip("open3d")

angles = st.floats(-math.pi + 1e-3, math.pi - 1e-3)


@given(angles)
def test_habitat_yaw_round_trip(yaw):
    q = habitat_quat_xyzw_from_yaw(yaw)
    assert yaw_from_habitat_quat_xyzw(q) == pytest.approx(yaw, abs=1e-9)


def test_habitat_yaw_agrees_with_the_imagenav_goal_rule():
    # habitat-lab's goal rotation [0, sin(a/2), 0, cos(a/2)] is our yaw a + pi/2.
    a = np.random.RandomState(5).uniform(0, 2 * np.pi)
    q = [0.0, math.sin(a / 2), 0.0, math.cos(a / 2)]
    assert yaw_from_habitat_quat_xyzw(q) == pytest.approx(habitat_imagenav_goal_yaw(5))
    # Identity: the agent looks along Habitat -Z = our +Y.
    assert yaw_from_habitat_quat_xyzw([0, 0, 0, 1]) == pytest.approx(math.pi / 2)


@settings(max_examples=50)
@given(angles, st.floats(-1.2, 1.2), st.floats(-5, 5), st.floats(-5, 5), st.floats(0, 2))
def test_habitat_sensor_pose_round_trip(yaw, pitch, x, y, z):
    pose = camera_world_from_cam([x, y, z], yaw, pitch)
    pos, q = habitat_sensor_state_from_pose(pose)
    np.testing.assert_allclose(pos, [x, z, -y], atol=1e-12)  # ours (x, y, z) -> habitat (x, z, -y)
    back = pose_from_habitat_sensor_state(pos, q)
    np.testing.assert_allclose(back, pose, atol=1e-9)


def test_habitat_sensor_with_agent_rotation_looks_where_we_expect():
    # A level Habitat camera with the agent rotation for our yaw 0.3 looks along yaw 0.3.
    pose = pose_from_habitat_sensor_state([0.0, 0.88, 0.0], habitat_quat_xyzw_from_yaw(0.3))
    yaw, pitch = camera_yaw_pitch(pose)
    assert yaw == pytest.approx(0.3) and pitch == pytest.approx(0.0, abs=1e-12)
    np.testing.assert_allclose(pose[:3, 3], [0.0, 0.0, 0.88])
    # Image x (right) is horizontal, image y (down) points down.
    assert pose[2, 0] == pytest.approx(0.0, abs=1e-12) and pose[2, 1] == pytest.approx(-1.0)


def test_habitat_depth_conversion():
    d = np.array([[[0.0], [1.5]], [[10.0], [np.nan]]], dtype=np.float32)
    out = habitat_depth_to_ours(d, max_depth_m=10.0)
    np.testing.assert_array_equal(out, [[0.0, 1.5], [0.0, 0.0]])
    assert out.dtype == np.float32
    with pytest.raises(ConfigError):
        habitat_depth_to_ours(np.zeros((2, 2, 2)))
    with pytest.raises(DegenerateInputError):
        habitat_quat_xyzw_from_yaw(math.nan)


def test_habitat_simulator_needs_habitat_sim():
    # habitat-sim cannot be installed here: constructing the adapter must say how to get it.
    try:
        import habitat_sim  # noqa: F401
    except ImportError:
        with pytest.raises(MissingDependencyError, match="habitat"):
            HabitatSimulator("scene.glb")
    else:  # pragma: no cover - only where habitat-sim exists
        pytest.skip("habitat-sim is installed; the adapter is exercised elsewhere")


@pytest.fixture(scope="module")
def apartment():
    return ProceduralScene(1, ProceduralSceneConfig(texture_size=32, photo_size=32))


def test_mesh_simulator_satisfies_the_protocol(apartment):
    assert isinstance(MeshSimulator(box_room()), Simulator)


def test_gym_wrapper_follows_the_gymnasium_api(apartment):
    gym = pytest.importorskip("gymnasium")
    from anyimagenav.sim.gym import make_gym_env

    cfg = SimConfig(sensor=SensorConfig(width=24, height=24))
    eps = generate_episodes(apartment, "imagenav", 2, seed=0, sim_config=cfg)
    env = make_gym_env(MeshSimulator(apartment, cfg), eps)
    assert isinstance(env, gym.Env)
    obs, info = env.reset(seed=3, options={"episode_index": 1})
    assert info["episode_id"] == eps[1].episode_id
    assert obs["rgb"].shape == (24, 24, 3) and obs["goal"].shape == (24, 24, 3)
    assert env.observation_space.contains(obs)
    obs, reward, terminated, truncated, info = env.step(1)  # MOVE_FORWARD
    assert isinstance(reward, float) and not terminated and not truncated
    obs, reward, terminated, truncated, info = env.step(0)  # STOP
    assert terminated and info["success"] == (info["eps_pos_m"] <= 1.0)
    with pytest.raises(ConfigError):
        env.step(17)
    from gymnasium.utils.env_checker import check_env

    check_env(env, skip_render_check=True)
    cont = make_gym_env(MeshSimulator(apartment, cfg), eps, continuous=True)
    cont.reset(seed=0)
    _, _, term, _, _ = cont.step(np.array([0.2, 0.1, 0.0], np.float32))
    assert not term
    _, _, term, _, _ = cont.step(np.array([0.0, 0.0, 1.0], np.float32))
    assert term
    with pytest.raises(ConfigError):
        make_gym_env(MeshSimulator(apartment, cfg), [])


def test_pictures_are_written(apartment, tmp_path):
    cfg = SimConfig(sensor=SensorConfig(width=32, height=24))
    sim = MeshSimulator(apartment, cfg)
    (ep,) = generate_episodes(apartment, "imagenav", 1, seed=1, sim_config=cfg)
    obs = sim.reset(ep)
    paths = save_observation(tmp_path / "frame", obs)
    assert all(p.is_file() for p in paths)
    img = topdown_image(
        apartment,
        path_xy=np.stack([ep.start_xyz[:2], ep.goal_xyz[:2]]),
        start_xy=ep.start_xyz[:2],
        goal_xy=ep.goal_xyz[:2],
        goal_yaw_rad=ep.goal_yaw_rad,
    )
    nav = sim.navigability
    assert img.shape == (2 * nav.spec.rows, 2 * nav.spec.cols, 3)
    # North up: the goal's marker (red) appears at the row of its +Y position.
    oy = nav.spec.origin_xy_m[1]
    row = round(img.shape[0] - (ep.goal_xyz[1] - oy) / nav.spec.cell_m * 2)
    col = round((ep.goal_xyz[0] - nav.spec.origin_xy_m[0]) / nav.spec.cell_m * 2)
    px = img[min(row, img.shape[0] - 1), min(col, img.shape[1] - 1)]
    assert px[0] > 180 and px[1] < 80
    save_png(tmp_path / "top.png", img)
    colored = depth_to_color(obs.depth_m)
    assert colored.shape == (24, 32, 3)
    with pytest.raises(ConfigError):
        save_png(tmp_path / "x.jpg", img)


def test_save_scene_pictures_writes_every_picture(tmp_path):
    from anyimagenav.sim.render import save_scene_pictures

    files = save_scene_pictures(tmp_path, seed=2, width=48, height=32)
    assert set(files) == {"goal", "frame_rgb", "frame_depth", "frame_depth_mm", "topdown"}
    assert all(p.is_file() and p.stat().st_size > 0 for p in files.values())


def test_blas_thread_limit_is_scoped():
    from anyimagenav.sim import blas_threads, limited_blas_threads, set_blas_threads

    before = blas_threads()
    if before is None:
        pytest.skip("no OpenBLAS library found in this process")
    with limited_blas_threads(1):
        assert blas_threads() == 1
    assert blas_threads() == before
    with pytest.raises(ConfigError):
        set_blas_threads(0)


def test_conformance_check_accepts_ours_and_catches_a_mirrored_turn(apartment):
    from anyimagenav.actions import DiscreteAction
    from anyimagenav.sim.conformance import check_simulator
    from anyimagenav.testing import ConformanceError

    cfg = SimConfig(sensor=SensorConfig(width=16, height=16))
    (ep,) = generate_episodes(apartment, "imagenav", 1, seed=2, sim_config=cfg)
    check_simulator(MeshSimulator(apartment, cfg), ep)

    class Mirrored(MeshSimulator):
        def step(self, action):
            swap = {DiscreteAction.TURN_LEFT: DiscreteAction.TURN_RIGHT}
            return super().step(swap.get(action, action))

    with pytest.raises(ConformanceError, match="TURN_LEFT"):
        check_simulator(Mirrored(apartment, cfg), ep)
