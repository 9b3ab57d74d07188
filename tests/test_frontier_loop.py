"""The exploration loop end to end on a synthetic two-room flat: occupancy +
relevance + frontiers + Eq. 5 scoring + Eq. 6 planning, with simple kinematics."""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from anyimagenav.actions import DiscreteAction
from anyimagenav.exploration import FrontierScorer
from anyimagenav.geometry import look_at
from anyimagenav.mapping import (
    OccupancyMap,
    OccupancyMapConfig,
    RelevanceMap,
    draw_map,
    extract_frontiers,
    heading_deviation_deg,
)
from anyimagenav.planning import SafeFMMPlanner
from anyimagenav.types import CameraIntrinsics, Observation

Box = tuple[float, float, float, float, float, float]
WALLS: list[Box] = [
    (-3.0, 3.0, -2.0, -1.9, 0, 2.5),
    (-3.0, 3.0, 1.9, 2.0, 0, 2.5),
    (-3.0, -2.9, -2.0, 2.0, 0, 2.5),
    (2.9, 3.0, -2.0, 2.0, 0, 2.5),
    (-0.05, 0.05, -2.0, -0.5, 0, 2.5),  # inner wall with a 1 m door at y in [-0.5, 0.5]
    (-0.05, 0.05, 0.5, 2.0, 0, 2.5),
    (-2.0, -1.4, 0.8, 1.4, 0, 0.7),  # a table
]
K = CameraIntrinsics.from_hfov(64, 64, 90.0)


def render(pose: NDArray[np.float64]) -> NDArray[np.float32]:
    j, i = np.meshgrid(np.arange(K.width) + 0.5, np.arange(K.height) + 0.5)
    rays = np.stack([(j - K.cx) / K.fx, (i - K.cy) / K.fy, np.ones_like(j)], -1).reshape(-1, 3)
    d = rays @ pose[:3, :3].T
    o = pose[:3, 3]
    t = np.full(d.shape[0], np.inf)
    down = d[:, 2] < -1e-9
    t[down] = -o[2] / d[down, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        for b in WALLS:
            lo, hi = np.array(b[0::2]), np.array(b[1::2])
            t1, t2 = (lo - o) / d, (hi - o) / d
            tmin = np.nanmax(np.minimum(t1, t2), axis=1)
            tmax = np.nanmin(np.maximum(t1, t2), axis=1)
            hit = (tmax >= tmin) & (tmin > 0) & (tmin < t)
            t[hit] = tmin[hit]
    t[~np.isfinite(t)] = 0.0
    return t.reshape(K.height, K.width).astype(np.float32)


def blocked(xy: NDArray[np.float64]) -> bool:
    for b in WALLS:
        dx = max(b[0] - xy[0], 0.0, xy[0] - b[1])
        dy = max(b[2] - xy[1], 0.0, xy[1] - b[3])
        if math.hypot(dx, dy) < 0.18:
            return True
    return False


def test_exploration_loop_covers_both_rooms_without_collisions() -> None:
    occ = OccupancyMap(OccupancyMapConfig(initial_size_m=10.0))
    rel = RelevanceMap()
    scorer = FrontierScorer()
    planner = SafeFMMPlanner()
    xy, yaw = np.array([-2.0, -1.0]), 0.0
    rng = np.random.default_rng(0)
    collisions = switches = 0
    visited_east = False
    for _ in range(70):
        eye = np.array([xy[0], xy[1], 0.88])
        pose = look_at(eye, eye + np.array([math.cos(yaw), math.sin(yaw), 0.0]))
        obs = Observation(np.zeros((64, 64, 3), np.uint8), render(pose), pose, K)
        occ.update(obs)
        rel.update(obs, rng.random((8, 8)), occupancy=occ)
        dist = planner.distance_from(occ.obstacles, occ.spec, xy, region=occ.explored)
        fr = extract_frontiers(
            occ.explored, occ.traversable, occ.spec, relevance=rel.value, distance_field=dist
        )
        choice = scorer.select(fr, xy, None, heading_deviation_deg(xy, yaw, fr))
        if choice.frontier is None:
            yaw += math.radians(30)
            continue
        switches += choice.switched
        res = planner.plan(occ.obstacles, occ.spec, xy, yaw, choice.frontier.waypoint_xy)
        act = res.action if res.ok else DiscreteAction.TURN_LEFT
        if act is DiscreteAction.MOVE_FORWARD:
            nxt = xy + 0.25 * np.array([math.cos(yaw), math.sin(yaw)])
            if blocked(nxt):
                collisions += 1
            else:
                xy = nxt
        elif act is DiscreteAction.TURN_RIGHT:
            yaw -= math.radians(30)
        else:
            yaw += math.radians(30)
        visited_east |= bool(xy[0] > 0.3)
    assert collisions == 0
    assert visited_east  # went through the 1 m door into the second room
    # Both rooms are mostly explored (inside the walls: 2.8 m x 3.8 m each).
    spec = occ.spec
    xs = spec.cell_to_world(np.stack(np.nonzero(np.ones(spec.shape, bool)), axis=1))
    in_y = (np.abs(xs[:, 1]) < 1.8).reshape(spec.shape)
    west = in_y & ((xs[:, 0] > -2.8) & (xs[:, 0] < -0.2)).reshape(spec.shape)
    east = in_y & ((xs[:, 0] > 0.2) & (xs[:, 0] < 2.8)).reshape(spec.shape)
    assert occ.explored[west].mean() > 0.8
    assert occ.explored[east].mean() > 0.8
    # Nothing outside the flat is explored: walls shadow the sweep.
    outside = ((np.abs(xs[:, 0]) > 3.2) | (np.abs(xs[:, 1]) > 2.2)).reshape(spec.shape)
    assert occ.explored[outside].mean() < 0.01
    assert switches < 20  # hysteresis: no target flip-flopping every step
    img = draw_map(spec, obstacles=occ.obstacles, explored=occ.explored, agent_xy=xy)
    assert img.shape == (spec.rows * 2, spec.cols * 2, 3)
