"""OccupancyMap on synthetic ray-cast depth: obstacles, explored sweep with
shadowing, traversable dilation, invalid depth, growth."""

from __future__ import annotations

import math

import numpy as np
import pytest
from numpy.typing import NDArray

from anyimagenav.errors import ConfigError, ShapeError
from anyimagenav.geometry import look_at
from anyimagenav.mapping import GridSpec, OccupancyMap, OccupancyMapConfig
from anyimagenav.types import CameraIntrinsics, Observation

Box = tuple[float, float, float, float, float, float]  # xmin xmax ymin ymax zmin zmax


def level_pose(x: float, y: float, yaw: float, h: float = 0.88) -> NDArray[np.float64]:
    eye = np.array([x, y, h])
    return look_at(eye, eye + np.array([math.cos(yaw), math.sin(yaw), 0.0]))


def render_depth(
    pose: NDArray[np.float64], k: CameraIntrinsics, boxes: list[Box], max_m: float = 10.0
) -> NDArray[np.float32]:
    """z-depth of a floor at z = 0 plus axis-aligned boxes (0 where nothing is hit)."""
    j, i = np.meshgrid(np.arange(k.width) + 0.5, np.arange(k.height) + 0.5)
    rays = np.stack([(j - k.cx) / k.fx, (i - k.cy) / k.fy, np.ones_like(j)], -1).reshape(-1, 3)
    d = rays @ pose[:3, :3].T
    o = pose[:3, 3]
    t = np.full(d.shape[0], np.inf)
    down = d[:, 2] < -1e-9
    t[down] = -o[2] / d[down, 2]
    for b in boxes:
        lo, hi = np.array(b[0::2]), np.array(b[1::2])
        with np.errstate(divide="ignore", invalid="ignore"):
            t1, t2 = (lo - o) / d, (hi - o) / d
        tmin = np.nanmax(np.minimum(t1, t2), axis=1)
        tmax = np.nanmin(np.maximum(t1, t2), axis=1)
        hit = (tmax >= tmin) & (tmin > 0)
        t = np.where(hit & (tmin < t), tmin, t)
    t[t > max_m] = 0.0  # nothing within range: invalid, as many sensors report
    return t.reshape(k.height, k.width).astype(np.float32)


def make_obs(
    pose: NDArray[np.float64], depth: NDArray[np.float32], k: CameraIntrinsics
) -> Observation:
    rgb = np.zeros((k.height, k.width, 3), np.uint8)
    return Observation(rgb=rgb, depth_m=depth, world_from_cam=pose, intrinsics=k)


K = CameraIntrinsics.from_hfov(64, 48, 90.0)
SPEC = GridSpec((-3.0, -3.0), 0.05, (120, 120))  # 6 m x 6 m around the origin


def cell(spec: GridSpec, x: float, y: float) -> tuple[int, int]:
    r, c = spec.world_to_cell([x, y]).tolist()
    return int(r), int(c)


def test_wall_in_front_marks_obstacles_and_shadow() -> None:
    wall: Box = (2.0, 2.2, -3.0, 3.0, 0.0, 2.0)
    pose = level_pose(0.0, 0.0, 0.0)
    occ = OccupancyMap(spec=SPEC)
    occ.update(make_obs(pose, render_depth(pose, K, [wall]), K))
    obst = occ.obstacles
    assert obst[cell(occ.spec, 2.02, 0.0)]
    assert obst[cell(occ.spec, 2.02, 1.0)]  # 45 deg edge of the 90 deg FOV reaches y = 2
    assert not obst[cell(occ.spec, 1.0, 0.0)]
    ex = occ.explored
    assert ex[cell(occ.spec, 1.0, 0.0)] and ex[cell(occ.spec, 1.9, 0.5)]
    assert not ex[cell(occ.spec, 2.5, 0.0)]  # behind the wall: shadowed
    assert not ex[cell(occ.spec, -1.0, 0.0)]  # behind the camera
    assert not ex[cell(occ.spec, 1.0, 1.5)]  # outside the 90 deg cone
    # Traversable: 0.18 m clearance to the wall cells' edges; unknown counts as free.
    trav = occ.traversable
    assert not trav[cell(occ.spec, 1.88, 0.0)]
    assert trav[cell(occ.spec, 1.75, 0.0)]
    assert trav[cell(occ.spec, -2.0, -2.0)]  # never seen, optimistic


def test_yaw_rotates_the_cone() -> None:
    pose = level_pose(0.0, 0.0, math.pi / 2)  # looking along +Y
    occ = OccupancyMap(spec=SPEC)
    occ.update(make_obs(pose, render_depth(pose, K, []), K))
    ex = occ.explored
    assert ex[cell(occ.spec, 0.0, 1.5)]
    assert not ex[cell(occ.spec, 1.5, 0.0)]
    assert not ex[cell(occ.spec, 0.0, -1.5)]
    assert not occ.obstacles.any()  # floor is below the body band


def test_height_band_is_configurable() -> None:
    low_box: Box = (1.0, 1.5, -0.5, 0.5, 0.0, 0.3)
    pose = level_pose(0.0, 0.0, 0.0)
    obs = make_obs(pose, render_depth(pose, K, [low_box]), K)
    body = OccupancyMap(spec=SPEC)
    body.update(obs)
    assert body.obstacles[cell(body.spec, 1.02, 0.0)]
    vlfm = OccupancyMap(
        OccupancyMapConfig(obstacle_min_height_m=0.61, obstacle_max_height_m=0.88), spec=SPEC
    )
    vlfm.update(obs)
    assert not vlfm.obstacles.any()
    # camera_height_m makes the floor robot-centric: same result for a raised world.
    raised = level_pose(0.0, 0.0, 0.0, h=10.88)
    box_up: Box = (1.0, 1.5, -0.5, 0.5, 10.0, 10.3)
    obs_up = make_obs(raised, render_depth(raised, K, [box_up]), K)
    rc = OccupancyMap(OccupancyMapConfig(camera_height_m=0.88), spec=SPEC)
    rc.update(obs_up)
    np.testing.assert_array_equal(rc.obstacles, body.obstacles)


def test_invalid_depth_pixels_are_ignored() -> None:
    wall: Box = (2.0, 2.2, -3.0, 3.0, 0.0, 2.0)
    pose = level_pose(0.0, 0.0, 0.0)
    depth = render_depth(pose, K, [wall])
    bad = depth.copy()
    bad[:, :32] = np.nan  # left half NaN -> image right half... columns < 32 are +Y side
    bad[:5, 32:] = np.inf
    bad[5:10, 32:] = -1.0
    occ = OccupancyMap(spec=SPEC)
    occ.update(make_obs(pose, bad, K))
    # Left image half (camera -x = world +Y for yaw 0) contributes nothing.
    assert not occ.explored[cell(occ.spec, 1.0, 0.5)]
    assert not occ.obstacles[cell(occ.spec, 2.02, 1.0)]
    assert occ.explored[cell(occ.spec, 1.0, -0.5)]
    assert occ.obstacles[cell(occ.spec, 2.02, -1.0)]
    # All-invalid depth: only the agent's footprint becomes explored.
    empty = OccupancyMap(spec=SPEC)
    empty.update(make_obs(pose, np.zeros_like(depth), K))
    assert not empty.obstacles.any()
    assert 0 < empty.explored.sum() <= 49


def test_map_is_created_around_the_first_pose_and_grows() -> None:
    cfg = OccupancyMapConfig(initial_size_m=12.0, grow_chunk_m=2.0)
    occ = OccupancyMap(cfg)
    assert not occ.has_grid
    pose = level_pose(100.0, -40.0, 0.0)
    occ.update(make_obs(pose, render_depth(pose, K, []), K))
    assert occ.spec.shape == (240, 240)
    assert bool(occ.spec.contains_xy([100.0, -40.0]))
    explored_before = occ.explored.sum()
    pose2 = level_pose(104.0, -40.0, 0.0)  # 4 m east: the 5 m range leaves the map
    occ.update(make_obs(pose2, render_depth(pose2, K, []), K))
    assert occ.spec.shape[1] > 240
    assert bool(occ.spec.contains_xy([109.0, -40.0]))
    assert occ.explored.sum() > explored_before
    assert occ.explored[cell(occ.spec, 101.0, -40.0)]


def test_bad_config_and_input() -> None:
    with pytest.raises(ConfigError):
        OccupancyMapConfig(obstacle_min_height_m=1.0, obstacle_max_height_m=0.5)
    with pytest.raises(ConfigError):
        OccupancyMapConfig(max_range_m=-1.0)
    with pytest.raises(ConfigError):
        OccupancyMap(spec=GridSpec((0.0, 0.0), 0.1, (3, 3)))
    with pytest.raises(ShapeError, match="observation"):
        OccupancyMap().update("not an observation")  # type: ignore[arg-type]
    with pytest.raises(ConfigError, match="no grid"):
        _ = OccupancyMap().spec


def test_fixed_grid_without_growth_clips() -> None:
    occ = OccupancyMap(OccupancyMapConfig(grow=False), spec=SPEC)
    pose = level_pose(2.0, 0.0, 0.0)
    occ.update(make_obs(pose, render_depth(pose, K, []), K))
    assert occ.spec is SPEC
    assert occ.explored[cell(SPEC, 2.95, 0.0)]


def test_incremental_dilation_matches_full_dilation() -> None:
    from anyimagenav.mapping.occupancy import traversable_from_obstacles

    boxes: list[Box] = [(1.5, 1.7, -2.0, 2.0, 0.0, 2.0), (0.8, 1.0, 0.4, 0.6, 0.0, 0.5)]
    occ = OccupancyMap(spec=SPEC)
    for yaw in (0.0, 0.5, -0.5, 1.0):
        pose = level_pose(0.0, 0.0, yaw)
        occ.update(make_obs(pose, render_depth(pose, K, boxes), K))
    full = traversable_from_obstacles(occ.obstacles, 0.18 / 0.05)
    np.testing.assert_array_equal(occ.traversable, full)
    assert not occ.traversable.all()
