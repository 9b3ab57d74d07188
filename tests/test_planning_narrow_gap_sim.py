"""The safe planner drives through a gap the body fits with a few centimetres to spare.

A room split by a wall with one gap (``box_room`` plus two wall segments), clean depth,
the occupancy map built from the simulator's frames and the planner's discrete actions
executed by the simulator, which stops the body 0.18 m from any wall. On the map a
0.45 m gap (0.225 m clearance at its centre) is one cell too narrow for
``agent_radius_m`` = 0.18: the ``squeeze_m`` fallback is what gets the robot through.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from anyimagenav.geometry import yaw_of
from anyimagenav.mapping import OccupancyMap, OccupancyMapConfig
from anyimagenav.planning import PlanStatus, SafeFMMPlanner, SafeFMMPlannerConfig
from anyimagenav.sim import MeshSimulator
from anyimagenav.sim.fixtures import box_room

TARGET = np.array([1.5, -0.3])


def drive(gap_m: float, start: tuple[float, float], squeeze_m: float) -> tuple[float, list[str]]:
    half = gap_m / 2
    scene = box_room(extra=[((0.0, -3.0), (0.0, -half)), ((0.0, half), (0.0, 3.0))])
    sim = MeshSimulator(scene, nthreads=1)
    obs = sim.reset_to([start[0], start[1], 0.0], 0.0)
    occ = OccupancyMap(OccupancyMapConfig())
    planner = SafeFMMPlanner(SafeFMMPlannerConfig(squeeze_m=squeeze_m))
    statuses = []
    for _ in range(100):
        occ.update(obs)
        pose = obs.world_from_cam
        res = planner.plan(occ.obstacles, occ.spec, pose[:2, 3], yaw_of(pose), TARGET)
        statuses.append(res.status.value)
        if res.reached:
            break
        obs = sim.step(res.action)
    return math.dist(sim.state.position_xyz[:2], TARGET), statuses


@pytest.mark.parametrize("start", [(-1.5, 0.3), (-1.0, -1.2)])
def test_a_gap_the_body_fits_through_is_passed(start: tuple[float, float]) -> None:
    dist, statuses = drive(0.45, start, squeeze_m=0.05)
    assert dist < 0.8  # the goal region (0.5 m) plus the stop distance, with a margin
    assert PlanStatus.NO_VALID_PATH.value not in statuses


def test_without_the_squeeze_the_same_gap_is_closed() -> None:
    dist, statuses = drive(0.45, (-1.5, 0.3), squeeze_m=0.0)
    assert dist > 2.5  # never left its side of the wall
    assert statuses[-1] == PlanStatus.NO_VALID_PATH.value


def test_a_gap_narrower_than_the_body_stays_closed() -> None:
    # 0.34 m < 2 x 0.18 m: no squeeze may open it.
    dist, statuses = drive(0.34, (-1.5, 0.3), squeeze_m=0.05)
    assert dist > 2.5 and statuses[-1] == PlanStatus.NO_VALID_PATH.value
