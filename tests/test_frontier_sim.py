"""The exploration components on the built-in simulator's procedural apartments
(open3d ray casting): coverage, collisions and obstacle precision against the
scene's ground-truth navigability."""

from __future__ import annotations

import numpy as np
import pytest

from anyimagenav.actions import DiscreteAction
from anyimagenav.exploration import FrontierScorer
from anyimagenav.geometry import yaw_of
from anyimagenav.mapping import (
    OccupancyMap,
    RelevanceMap,
    extract_frontiers,
    heading_deviation_deg,
)
from anyimagenav.planning import SafeFMMPlanner

pytest.importorskip("open3d")


@pytest.mark.slow
def test_explores_a_procedural_apartment_without_collisions() -> None:
    from anyimagenav.sim import MeshSimulator, ProceduralScene, SimConfig

    scene = ProceduralScene(seed=0)
    sim = MeshSimulator(scene, SimConfig())
    nav = sim.navigability
    comp = nav.largest_component()
    rng = np.random.default_rng(0)
    cells = np.argwhere(comp)
    start = nav.spec.cell_to_world(cells[rng.integers(len(cells))])
    obs = sim.reset_to([start[0], start[1], scene.floor_z], 0.0)
    occ, rel, scorer, planner = OccupancyMap(), RelevanceMap(), FrontierScorer(), SafeFMMPlanner()
    collisions = 0
    for _ in range(150):
        occ.update(obs)
        rel.update(obs, rng.random((16, 16)), occupancy=occ)
        xy, yaw = obs.world_from_cam[:2, 3].copy(), yaw_of(obs.world_from_cam)
        dist = planner.distance_from(occ.obstacles, occ.spec, xy, region=occ.explored, downsample=2)
        fr = extract_frontiers(
            occ.explored, occ.traversable, occ.spec, relevance=rel.value, distance_field=dist
        )
        choice = scorer.select(fr, xy, None, heading_deviation_deg(xy, yaw, fr))
        act = DiscreteAction.TURN_LEFT
        if choice.frontier is not None:
            res = planner.plan(occ.obstacles, occ.spec, xy, yaw, choice.frontier.waypoint_xy)
            if res.ok and res.action is not DiscreteAction.STOP:
                act = res.action
        obs = sim.step(act)
        collisions += obs.collided
    # Compare with the ground truth on the simulator's grid (not aligned with ours).
    rr, cc = np.mgrid[0 : nav.spec.rows, 0 : nav.spec.cols]
    world = nav.spec.cell_to_world(np.stack([rr.ravel(), cc.ravel()], axis=1))
    oc = occ.spec.world_to_cell(world)
    inside = occ.spec.contains(oc)
    oc = np.clip(oc, 0, np.array(occ.spec.shape) - 1)
    explored = (occ.explored[oc[:, 0], oc[:, 1]] & inside).reshape(nav.spec.shape)
    obstacles = (occ.obstacles[oc[:, 0], oc[:, 1]] & inside).reshape(nav.spec.shape)
    assert collisions == 0
    assert explored[comp].mean() > 0.9  # measured: 99.8 % in 150 steps
    assert obstacles.sum() > 500
    assert (obstacles & nav.navigable).sum() == 0  # the body band sees only real obstacles
