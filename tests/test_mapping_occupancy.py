"""OccupancyMap on synthetic ray-cast depth: obstacles, explored sweep with
shadowing, traversable dilation, invalid depth, growth."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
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


def _hits_at(occ: OccupancyMap, x: float, y0: float, y1: float) -> NDArray[np.int32]:
    """Hit counts of the cells on the line x = const, y in [y0, y1]."""
    ys = np.arange(y0, y1, 0.05) + 0.025
    cells = occ.spec.world_to_cell(np.stack([np.full_like(ys, x), ys], 1))
    return np.asarray(occ.obstacle_hits[cells[:, 0], cells[:, 1]])


def test_a_phantom_wall_fades_when_the_robot_looks_through_it() -> None:
    # A wall mapped 1.5 m ahead (as a drifting odometry leaves one) while the real
    # wall stands 2.5 m ahead: every frame that sees the real wall through the
    # phantom halves its hit counts, so it is gone after log2(hits) frames, and
    # the real wall and the dilation stay exact.
    from anyimagenav.mapping.occupancy import traversable_from_obstacles

    phantom: list[Box] = [(1.51, 1.6, -0.5, 0.5, 0.0, 2.0)]
    real: list[Box] = [(2.51, 2.6, -0.5, 0.5, 0.0, 2.0)]
    pose = level_pose(0.0, 0.0, 0.0)
    occ = OccupancyMap(spec=SPEC)
    occ.update(make_obs(pose, render_depth(pose, K, phantom), K))
    r, c = cell(occ.spec, 1.525, 0.0)
    n0 = int(occ.obstacle_hits[r, c])
    assert occ.obstacles[r, c] and n0 >= 2
    frames = 0
    while occ.obstacles[r, c]:
        occ.update(make_obs(pose, render_depth(pose, K, real), K))
        frames += 1
        assert frames < 20
    assert frames == n0.bit_length()  # halved until below one hit
    assert not _hits_at(occ, 1.525, -0.3, 0.3).any()
    assert occ.obstacles[cell(occ.spec, 2.525, 0.0)]
    full = traversable_from_obstacles(occ.obstacles, 0.18 / 0.05)
    np.testing.assert_array_equal(occ.traversable, full)

    keep = OccupancyMap(OccupancyMapConfig(clear_free_space=False), spec=SPEC)
    keep.update(make_obs(pose, render_depth(pose, K, phantom), K))
    for _ in range(frames):
        keep.update(make_obs(pose, render_depth(pose, K, real), K))
    assert keep.obstacles[r, c]


def test_clearing_keeps_an_overhang_the_band_cannot_see_under() -> None:
    # A table top (0.6-0.9 m, no legs) 1.5-2.0 m ahead, first mapped from above
    # (its whole top is hit), then seen level: rays pass under it to the wall
    # behind, but each column's nearest band point is the table's front, so the
    # cells under the top are not cleared, however often the robot looks.
    table: list[Box] = [(1.51, 2.0, -0.4, 0.4, 0.6, 0.9), (3.01, 3.1, -2.0, 2.0, 0.0, 2.0)]
    k = CameraIntrinsics.from_hfov(128, 96, 90.0)  # fine enough to hit every top cell
    occ = OccupancyMap(spec=SPEC)
    above = look_at(np.array([0.0, 0.0, 1.6]), np.array([1.75, 0.0, 0.9]))
    occ.update(make_obs(above, render_depth(above, k, table), k))
    r0, c0 = cell(occ.spec, 1.625, -0.35)
    r1, c1 = cell(occ.spec, 1.975, 0.35)
    under = np.zeros(occ.spec.shape, dtype=bool)
    under[r0 : r1 + 1, c0 : c1 + 1] = True  # the top behind its front cells
    deep = under & occ.obstacles
    assert deep.sum() >= 30
    for x in (0.0, -0.3, -0.5, -0.3, 0.0):
        pose = level_pose(x, 0.0, 0.0)
        occ.update(make_obs(pose, render_depth(pose, k, table), k))
    np.testing.assert_array_equal(occ.obstacles[deep], True)
    assert occ.obstacles[cell(occ.spec, 3.025, 0.0)]


def test_the_footprint_is_cleared_and_cells_hit_this_frame_are_kept() -> None:
    occ = OccupancyMap(spec=SPEC)
    wall: list[Box] = [(1.01, 1.1, -1.0, 1.0, 0.0, 2.0)]
    pose = level_pose(0.0, 0.0, 0.0)
    occ.update(make_obs(pose, render_depth(pose, K, wall), K))
    assert occ.obstacles[cell(occ.spec, 1.025, 0.0)]
    # the robot now stands on the mapped wall (the odometry says so): the cells
    # within footprint_clear_m (default agent radius + one cell) are emptied
    there = level_pose(1.05, 0.0, math.pi)
    occ.update(make_obs(there, render_depth(there, K, []), K))
    assert not occ.obstacles[cell(occ.spec, 1.025, 0.0)]
    assert not occ.obstacles[cell(occ.spec, 1.025, 0.2)]  # 0.2 m <= 0.18 + 0.05 m
    assert occ.obstacles[cell(occ.spec, 1.025, 0.3)]  # outside the footprint, behind the camera
    # only where the body stands now counts: a wall seen again from elsewhere where
    # the body stood before is mapped again (the present view is trusted)
    back = level_pose(0.0, 0.0, 0.0)
    occ.update(make_obs(back, render_depth(back, K, wall), K))
    assert occ.obstacles[cell(occ.spec, 1.025, 0.0)]
    off = OccupancyMap(OccupancyMapConfig(footprint_clear_m=0.0), spec=SPEC)
    off.update(make_obs(pose, render_depth(pose, K, wall), K))
    off.update(make_obs(there, render_depth(there, K, []), K))
    assert off.obstacles[cell(off.spec, 1.025, 0.0)]
    # a wall the same frame hits is never cleared by the frame's own rays
    same = OccupancyMap(spec=SPEC)
    for _ in range(5):
        same.update(make_obs(pose, render_depth(pose, K, wall), K))
    assert same.obstacles[cell(same.spec, 1.025, 0.0)]


def test_clearing_config_is_checked() -> None:
    with pytest.raises(ConfigError, match="clear_margin_m"):
        OccupancyMapConfig(clear_margin_m=-0.1)
    with pytest.raises(ConfigError, match="footprint_clear_m"):
        OccupancyMapConfig(footprint_clear_m=float("nan"))


@settings(max_examples=25, deadline=None)
@given(
    st.lists(
        st.tuples(st.floats(-1.0, 1.0), st.floats(-1.0, 1.0), st.floats(-math.pi, math.pi)),
        min_size=2,
        max_size=5,
    ),
    st.integers(0, 2**31 - 1),
)
def test_clearing_keeps_the_map_consistent(
    poses: list[tuple[float, float, float]], seed: int
) -> None:
    # Whatever is seen from wherever (here a room whose boxes move between frames,
    # the worst a drifting odometry can do), the incrementally kept traversable grid
    # equals the full dilation of the obstacles.
    from anyimagenav.mapping.occupancy import traversable_from_obstacles

    rng = np.random.default_rng(seed)
    occ = OccupancyMap(spec=SPEC)
    cfg = occ.config
    for x, y, yaw in poses:
        boxes: list[Box] = []
        for _ in range(3):
            cx, cy = rng.uniform(-2.5, 2.5, 2)
            boxes.append((cx, cx + 0.3, cy, cy + 0.3, 0.0, float(rng.uniform(0.2, 1.5))))
        pose = level_pose(x, y, yaw)
        occ.update(make_obs(pose, render_depth(pose, K, boxes), K))
    full = traversable_from_obstacles(occ.obstacles, cfg.agent_radius_m / cfg.cell_m)
    np.testing.assert_array_equal(occ.traversable, full)


def test_forget_outside_keeps_a_disk_and_leaves_the_rest_unknown() -> None:
    from anyimagenav.mapping.occupancy import traversable_from_obstacles

    near: Box = (0.6, 0.7, -0.1, 0.1, 0.0, 2.0)  # 0.6 m ahead: inside a 1 m disk
    far: Box = (2.0, 2.2, -3.0, 3.0, 0.0, 2.0)
    occ = OccupancyMap(spec=SPEC)
    pose = level_pose(0.0, 0.0, 0.0)
    for p in (pose, level_pose(0.0, 0.0, 0.7)):
        occ.update(make_obs(p, render_depth(p, K, [near, far]), K))
    assert occ.obstacles[cell(occ.spec, 2.02, 1.5)] and occ.explored[cell(occ.spec, 1.5, 1.2)]
    before, spec = occ.traversable.copy(), occ.spec
    # A disk holding the whole map changes nothing, the dilation included.
    occ.forget_outside(np.zeros(2), 100.0)
    np.testing.assert_array_equal(occ.traversable, before)
    occ.forget_outside(np.zeros(2), 1.0)
    assert occ.obstacles[cell(occ.spec, 0.62, 0.0)] and occ.explored[cell(occ.spec, 0.3, 0.0)]
    assert (
        not occ.obstacles[cell(occ.spec, 2.02, 0.0)] and not occ.explored[cell(occ.spec, 1.5, 0.3)]
    )
    assert occ.obstacle_hits[cell(occ.spec, 2.02, 1.5)] == 0
    assert occ.traversable[cell(occ.spec, 1.9, 0.0)]  # the far wall's margin is free again
    np.testing.assert_array_equal(
        occ.traversable, traversable_from_obstacles(occ.obstacles, 0.18 / 0.05)
    )
    assert occ.spec == spec  # the grid keeps its extent
    with pytest.raises(ConfigError, match="radius_m"):
        occ.forget_outside(np.zeros(2), -1.0)
    # The map keeps working incrementally after it.
    occ.update(make_obs(pose, render_depth(pose, K, [near, far]), K))
    np.testing.assert_array_equal(
        occ.traversable, traversable_from_obstacles(occ.obstacles, 0.18 / 0.05)
    )
