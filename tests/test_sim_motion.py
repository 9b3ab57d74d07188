"""Agent motion: actions, collisions, sliding along walls of any angle, determinism."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from anyimagenav.actions import DiscreteAction as A
from anyimagenav.actions import MoveBy
from anyimagenav.errors import ConfigError, DegenerateInputError
from anyimagenav.geometry import camera_yaw_pitch
from anyimagenav.sim import (
    AgentBodyConfig,
    MeshSimulator,
    ProceduralScene,
    ProceduralSceneConfig,
    SensorConfig,
    SimConfig,
    camera_world_from_cam,
    move_body,
    navigability_for,
)
from anyimagenav.sim.fixtures import box_room

pytest.importorskip("open3d")

SMALL = SimConfig(sensor=SensorConfig(width=16, height=16))
R = SMALL.body.radius_m


@pytest.fixture(scope="module")
def room():
    return box_room()


@pytest.fixture()
def sim(room):
    return MeshSimulator(room, SMALL)


def test_discrete_actions_move_and_turn_by_the_configured_steps(sim):
    sim.reset_to([0.0, 0.0, 0.0], 0.0)
    obs = sim.step(A.MOVE_FORWARD)
    assert not obs.collided
    np.testing.assert_allclose(sim.state.position_xyz, [0.25, 0.0, 0.0], atol=1e-6)
    sim.step(A.TURN_LEFT)
    assert sim.state.yaw_rad == pytest.approx(math.radians(30))
    sim.step(A.TURN_RIGHT)
    sim.step(A.TURN_RIGHT)
    assert sim.state.yaw_rad == pytest.approx(-math.radians(30))
    sim.step(A.LOOK_UP)
    assert sim.state.pitch_rad == pytest.approx(math.radians(30))
    for _ in range(5):
        sim.step(A.LOOK_DOWN)
    assert sim.state.pitch_rad == pytest.approx(-math.radians(60))  # clipped at max_pitch_deg
    obs = sim.step(A.STOP)
    assert obs.info["stopped"] is True and obs.step == 11


def test_camera_pose_follows_the_agent(sim):
    sim.reset_to([1.0, -0.5, 0.0], 0.5)
    pose = sim.agent_world_from_cam()
    np.testing.assert_allclose(pose[:3, 3], [1.0, -0.5, SMALL.sensor.height_m])
    np.testing.assert_allclose(pose[:3, 2], [math.cos(0.5), math.sin(0.5), 0.0], atol=1e-12)
    obs = sim.step(A.TURN_LEFT)
    np.testing.assert_allclose(obs.world_from_cam, sim.agent_world_from_cam())


def test_move_by_turns_then_moves_and_clips(sim):
    sim.reset_to([0.0, 0.0, 0.0], 0.0)
    sim.step(MoveBy(forward_m=0.1, turn_rad=math.pi / 2))
    np.testing.assert_allclose(sim.state.position_xyz[:2], [0.0, 0.1], atol=1e-12)
    sim.step(MoveBy(forward_m=5.0))  # clipped to max_forward_m = 0.5
    np.testing.assert_allclose(sim.state.position_xyz[:2], [0.0, 0.6], atol=1e-12)
    sim.step(MoveBy(forward_m=-0.2))
    np.testing.assert_allclose(sim.state.position_xyz[:2], [0.0, 0.4], atol=1e-12)


@pytest.mark.parametrize("bad", [1, "MOVE_FORWARD", None, 0.25])
def test_unknown_actions_raise(sim, bad):
    sim.reset_to([0.0, 0.0, 0.0], 0.0)
    with pytest.raises(ConfigError):
        sim.step(bad)


def test_step_before_reset_raises(room):
    with pytest.raises(ConfigError):
        MeshSimulator(room, SMALL).step(A.MOVE_FORWARD)


def test_walking_straight_into_a_wall_stops_at_the_radius(sim):
    sim.reset_to([2.5, 0.0, 0.0], 0.0)
    assert not sim.step(A.MOVE_FORWARD).collided  # 2.75 is still clear
    obs = sim.step(A.MOVE_FORWARD)
    assert obs.collided
    x = sim.state.position_xyz[0]
    assert 3.0 - x >= R
    assert 3.0 - x < R + 1e-3
    obs = sim.step(A.MOVE_FORWARD)
    assert obs.collided
    assert 3.0 - sim.state.position_xyz[0] >= R


def test_walking_into_a_wall_at_45_degrees_slides_along_it(sim):
    sim.reset_to([2.7, 0.0, 0.0], math.radians(45))
    obs = sim.step(A.MOVE_FORWARD)
    assert obs.collided
    x, y, _ = sim.state.position_xyz
    assert 3.0 - x >= R and 3.0 - x < R + 1e-3
    # The blocked normal part is removed; the tangential part (0.25 sin 45) is kept.
    assert y == pytest.approx(0.25 * math.sin(math.radians(45)), abs=0.01)


@pytest.mark.parametrize("wall_deg", [0.0, 17.0, 30.0, 61.0, 135.0])
def test_sliding_along_a_wall_at_any_angle(wall_deg):
    # A long wall through the origin with direction wall_deg; the agent walks into it at 45 deg.
    th = math.radians(wall_deg)
    e = np.array([math.cos(th), math.sin(th)])
    n = np.array([-e[1], e[0]])
    scene = box_room(extra=[(tuple(-2.5 * e), tuple(2.5 * e))])
    nav = navigability_for(scene, AgentBodyConfig())
    start = -n * (R + 0.05)
    heading = e * math.cos(math.radians(45)) + n * math.sin(math.radians(45))
    end, collided = move_body(nav, start, 0.25 * heading)
    assert collided
    dist_to_line = abs(float(end @ n))
    assert dist_to_line >= R and dist_to_line < R + 1e-3
    # Moved along the tangent by the tangential part of the command (plus the normal
    # approach converted into sliding is zero: only projection).
    assert float(end @ e) == pytest.approx(0.25 * math.cos(math.radians(45)), abs=0.01)
    assert nav.clearance(end[None])[0][0] >= R


def test_no_slide_mode_stops_at_contact(room):
    cfg = SimConfig(sensor=SensorConfig(width=8, height=8), allow_sliding=False)
    sim = MeshSimulator(room, cfg)
    sim.reset_to([2.7, 0.0, 0.0], math.radians(45))
    assert sim.step(A.MOVE_FORWARD).collided
    x, y, _ = sim.state.position_xyz
    assert 3.0 - x >= R
    assert y == pytest.approx(x - 2.7, abs=1e-6)  # stayed on the commanded line


@pytest.fixture(scope="module")
def apartment():
    return ProceduralScene(
        3, ProceduralSceneConfig(texture_size=32, photo_size=32, use_photos=False)
    )


def test_random_walk_never_ends_closer_than_the_radius(apartment):
    sim = MeshSimulator(apartment, SimConfig(sensor=SensorConfig(width=8, height=8)))
    nav = sim.navigability
    rng = np.random.default_rng(0)
    start = nav.sample_cells(rng, nav.largest_component(), 1)[0]
    sim.reset_to([start[0], start[1], 0.0], 0.0)
    collisions = 0
    actions = [A.MOVE_FORWARD] * 6 + [A.TURN_LEFT, A.TURN_RIGHT]
    for k in range(150):
        if k % 10 == 9:
            act = MoveBy(
                forward_m=float(rng.uniform(-0.3, 0.5)), turn_rad=float(rng.uniform(-1, 1))
            )
        else:
            act = actions[int(rng.integers(len(actions)))]
        obs = sim.step(act)
        collisions += obs.collided
        xy = np.array(sim.state.position_xyz[:2])
        assert nav.clearance(xy[None])[0][0] >= R
        assert np.isfinite(nav.floor_at(xy[None])[0])
    assert collisions > 0  # the walk did meet walls


def test_same_seed_same_observations_bitwise(apartment):
    cfg = SimConfig(sensor=SensorConfig(width=24, height=24, depth_noise_std=0.02), seed=7)
    runs = []
    for _ in range(2):
        sim = MeshSimulator(apartment, cfg)
        nav = sim.navigability
        p = nav.sample_cells(np.random.default_rng(1), nav.largest_component(), 1)[0]
        frames = [sim.reset_to([p[0], p[1], 0.0], 0.3)]
        for act in [A.MOVE_FORWARD, A.TURN_LEFT, A.MOVE_FORWARD, A.LOOK_DOWN, MoveBy(0.1, 0.2)]:
            frames.append(sim.step(act))
        runs.append(frames)
    for a, b in zip(*runs):
        assert a.rgb.tobytes() == b.rgb.tobytes()
        assert a.depth_m.tobytes() == b.depth_m.tobytes()
        assert a.world_from_cam.tobytes() == b.world_from_cam.tobytes()
        assert a.collided == b.collided


def test_reset_to_rejects_non_navigable_or_non_finite(sim):
    with pytest.raises(DegenerateInputError):
        sim.reset_to([2.95, 0.0, 0.0], 0.0)  # inside the radius of the wall
    with pytest.raises(DegenerateInputError):
        sim.reset_to([10.0, 0.0, 0.0], 0.0)  # outside the room: no floor
    with pytest.raises(DegenerateInputError):
        sim.reset_to([np.nan, 0.0, 0.0], 0.0)
    with pytest.raises(DegenerateInputError):
        sim.reset_to([0.0, 0.0, 0.0], math.inf)


def test_config_validation():
    with pytest.raises(ConfigError):
        SimConfig(forward_step_m=0.0)
    with pytest.raises(ConfigError):
        SensorConfig(hfov_deg=180.0)
    with pytest.raises(ConfigError):
        SensorConfig(width=0)
    with pytest.raises(ConfigError):
        AgentBodyConfig(radius_m=-0.1)
    with pytest.raises(ConfigError):
        AgentBodyConfig(max_climb_m=2.0, height_m=1.0)
    with pytest.raises(ConfigError):
        SimConfig(sensor=SensorConfig(pitch_deg=70.0), max_pitch_deg=60.0)
    with pytest.raises(ConfigError):
        MoveBy(forward_m=math.nan)


@given(
    st.floats(-math.pi, math.pi),
    st.floats(-1.5, 1.5),
    st.tuples(st.floats(-10, 10), st.floats(-10, 10), st.floats(0, 3)),
)
def test_camera_pose_is_rigid_and_has_the_requested_yaw_and_pitch(yaw, pitch, pos):
    pose = camera_world_from_cam(pos, yaw, pitch)
    r = pose[:3, :3]
    np.testing.assert_allclose(r.T @ r, np.eye(3), atol=1e-12)
    assert np.linalg.det(r) == pytest.approx(1.0)
    y, p = camera_yaw_pitch(pose)
    assert math.cos(y - yaw) == pytest.approx(1.0, abs=1e-9)
    assert p == pytest.approx(pitch, abs=1e-9)
    assert r[2, 0] == pytest.approx(0.0, abs=1e-12)  # image x stays horizontal
    assert r[2, 1] <= 1e-12  # image y points down (or horizontal at +-90 deg pitch)


def test_start_height_above_the_floor_snaps_to_the_floor(sim):
    # Habitat navmesh points float ~0.15 m above the mesh floor.
    sim.reset_to([0.0, 0.0, 0.15], 0.0)
    assert sim.state.position_xyz[2] == pytest.approx(0.0, abs=1e-5)
    with pytest.raises(DegenerateInputError, match="no floor"):
        sim.reset_to([0.0, 0.0, 1.5], 0.0)  # 1.5 m up: no floor within reach


def test_second_storey_gets_its_own_navigability():
    from anyimagenav.sim import MeshBuilder

    mb = MeshBuilder()
    for z in (0.0, 3.0):
        mb.add_polygon([[-3, -3], [3, -3], [3, 3], [-3, 3]], z, -1, 1.0)
    mb.add_box((0.0, 0.0), (1.0, 1.0), 0.0, 3.0, 3.9, -1, 1.0)  # a block on the upper floor
    scene = mb.build()
    sim = MeshSimulator(scene, SMALL)
    sim.reset_to([1.5, 0.0, 3.1], 0.0)
    assert sim.state.position_xyz[2] == pytest.approx(3.0, abs=1e-5)
    assert not sim.is_navigable([0.0, 0.0])  # the block stands on this storey
    sim.reset_to([1.5, 0.0, 0.05], 0.0)
    assert sim.is_navigable([0.0, 0.0])  # the ground floor under it is free
