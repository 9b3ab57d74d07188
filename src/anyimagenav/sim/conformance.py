"""Conformance check for any :class:`~anyimagenav.sim.base.Simulator` (a robot bridge, an
adapter, ours), like scikit-learn's ``check_estimator``::

    from anyimagenav.sim.conformance import check_simulator

    check_simulator(MyRobotBridge(), episode)

It raises :class:`anyimagenav.testing.ConformanceError` (an ``AssertionError``)
naming the first broken rule: observation shapes and dtypes, a rigid
``world_from_cam`` that matches ``agent_world_from_cam``, depth in metres with
0 for invalid pixels, the goal image and its ground truth, the effect of each
discrete action on the pose (turns about +Z by the configured angle, forward
moves along the heading, STOP does not move), a boolean ``collided``, sane
geodesics and the rejection of unknown actions.
"""

from __future__ import annotations

import math
from typing import Any, NoReturn

import numpy as np

from anyimagenav.actions import DiscreteAction
from anyimagenav.errors import AnyImageNavError
from anyimagenav.geometry.transforms import camera_yaw_pitch, wrap_angle
from anyimagenav.sim.base import GoalImage, Simulator
from anyimagenav.sim.episode import ImageNavEpisode
from anyimagenav.testing import ConformanceError
from anyimagenav.types import Observation

__all__ = ["check_simulator"]


def _fail(msg: str) -> NoReturn:
    raise ConformanceError(f"check_simulator: {msg}")


def _check_obs(obs: object, sim: Simulator, what: str) -> Observation:
    if not isinstance(obs, Observation):
        _fail(f"{what} returned {type(obs).__name__}, expected an Observation")
    if not np.all(np.isfinite(obs.depth_m)) or np.any(obs.depth_m < 0):
        _fail(f"{what}: depth must be finite and >= 0 (0 = invalid)")
    valid = obs.depth_m[obs.depth_m > 0]
    if valid.size and float(np.median(valid)) > 1000:
        _fail(
            f"{what}: depth looks like millimetres (median {float(np.median(valid)):.0f}); use metres"
        )
    gt = np.asarray(sim.agent_world_from_cam())
    if not np.allclose(gt, obs.world_from_cam, atol=1e-6):
        _fail(f"{what}: Observation.world_from_cam differs from agent_world_from_cam()")
    if not isinstance(obs.collided, (bool, np.bool_)):
        _fail(f"{what}: collided must be a bool, got {type(obs.collided).__name__}")
    return obs


def check_simulator(
    sim: Simulator,
    episode: ImageNavEpisode,
    *,
    turn_deg: float | None = 30.0,
    forward_m: float | None = 0.25,
    angle_tol_deg: float = 1.0,
) -> None:
    """Check that ``sim`` behaves as the protocol says, on ``episode``.

    Args:
        sim: The simulator.
        episode: An episode it can run (start and goal navigable).
        turn_deg: Expected ``TURN_LEFT`` / ``TURN_RIGHT`` angle (None skips the check).
        forward_m: Expected ``MOVE_FORWARD`` distance in free space (None skips;
            a blocked step may be shorter, and is then reported as collided).
        angle_tol_deg: Tolerance on angles.

    Raises:
        ConformanceError: The first rule that is broken.
    """
    obs = _check_obs(sim.reset(episode), sim, "reset")
    goal = sim.goal_image()
    if not isinstance(goal, GoalImage):
        _fail(f"goal_image returned {type(goal).__name__}, expected a GoalImage")
    if goal.rgb.shape[:2] != (episode.goal_intrinsics.height, episode.goal_intrinsics.width):
        _fail("the goal image size differs from episode.goal_intrinsics")
    if not np.allclose(goal.world_from_cam_gt, episode.goal_world_from_cam, atol=1e-6):
        _fail("GoalImage.world_from_cam_gt differs from episode.goal_world_from_cam")
    start_xy = np.asarray(episode.start_xyz[:2], dtype=np.float64)
    if not np.allclose(obs.world_from_cam[:2, 3], start_xy, atol=1e-3):
        _fail("after reset the camera is not above episode.start_xyz")
    if not sim.is_navigable(start_xy):
        _fail("is_navigable(start) is False right after a successful reset")
    geo = float(sim.geodesic_distance_m(start_xy, episode.goal_xyz[:2]))
    straight = float(np.linalg.norm(episode.goal_xyz[:2] - start_xy))
    if not (math.isfinite(geo) and geo >= straight - 1e-6):
        _fail(
            f"geodesic_distance_m(start, goal) = {geo} is not finite or is below the straight line {straight:.3f}"
        )

    def yaw() -> float:
        return camera_yaw_pitch(sim.agent_world_from_cam())[0]

    for act, sign in ((DiscreteAction.TURN_LEFT, 1.0), (DiscreteAction.TURN_RIGHT, -1.0)):
        before, xy0 = yaw(), sim.agent_world_from_cam()[:2, 3].copy()
        o = _check_obs(sim.step(act), sim, act.name)
        turned = math.degrees(float(wrap_angle(yaw() - before)))
        if turn_deg is not None and abs(turned - sign * turn_deg) > angle_tol_deg:
            _fail(
                f"{act.name} turned {turned:.2f} deg, expected {sign * turn_deg:+.2f} (CCW positive)"
            )
        if not np.allclose(o.world_from_cam[:2, 3], xy0, atol=1e-6):
            _fail(f"{act.name} moved the agent")
    before = sim.agent_world_from_cam().copy()
    o = _check_obs(sim.step(DiscreteAction.MOVE_FORWARD), sim, "MOVE_FORWARD")
    moved = o.world_from_cam[:2, 3] - before[:2, 3]
    dist = float(np.linalg.norm(moved))
    if dist > 1e-6:
        heading = math.atan2(moved[1], moved[0])
        if not o.collided and abs(math.degrees(float(wrap_angle(heading - yaw())))) > angle_tol_deg:
            _fail("MOVE_FORWARD did not move along the camera's heading")
    if forward_m is not None and not o.collided and abs(dist - forward_m) > 1e-3:
        _fail(f"MOVE_FORWARD moved {dist:.4f} m without a collision, expected {forward_m}")
    if forward_m is not None and o.collided and dist >= forward_m - 1e-3:
        _fail("MOVE_FORWARD reported a collision but moved the full distance")
    for act in (DiscreteAction.LOOK_UP, DiscreteAction.LOOK_DOWN):
        _check_obs(sim.step(act), sim, act.name)
    before = sim.agent_world_from_cam().copy()
    _check_obs(sim.step(DiscreteAction.STOP), sim, "STOP")
    if not np.allclose(sim.agent_world_from_cam(), before, atol=1e-9):
        _fail("STOP moved or turned the agent")
    bad: Any = 1
    try:
        sim.step(bad)
    except (AnyImageNavError, ValueError, TypeError):
        pass
    else:
        _fail("step(1) was accepted; unknown actions must raise")
