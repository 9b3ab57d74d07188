"""Drop the agent into habitat-lab's ``habitat.Benchmark`` (no habitat import here).

habitat-lab's benchmark calls ``agent.reset()`` at each episode start and
``agent.act(observations)`` with a dict of sensor arrays. Its ImageNav task
gives the goal as the ``imagegoal`` sensor and the pose only relative to the
episode start, through ``gps`` (forward, right in metres... as habitat-lab's
``EpisodicGPSSensor`` returns ``[-z, x]`` of the start frame) and ``compass``
(heading, radians, counter-clockwise). :class:`HabitatAgentAdapter` turns
that into our :class:`~anyimagenav.types.Observation` in a world frame anchored
at the start (x forward, y left, z up) and returns habitat's action names.

Untested against habitat-lab itself (habitat-sim cannot be installed here); the
conversions are pure functions with tests.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from anyimagenav.actions import AgentAction, DiscreteAction, MoveBy
from anyimagenav.agent.agent import AnyImageNavAgent
from anyimagenav.errors import ConfigError, ShapeError
from anyimagenav.types import CameraIntrinsics, Observation

__all__ = ["HabitatAdapterConfig", "HabitatAgentAdapter", "habitat_action", "pose_from_gps_compass"]

# Camera axes for yaw = 0: optical axis along world +X, image right along -Y, image down along -Z.
_CAM_AXES = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])


@dataclass(frozen=True, slots=True)
class HabitatAdapterConfig:
    """How habitat-lab's sensors map onto an Observation."""

    hfov_deg: float = 90.0
    """The RGB-D sensor's horizontal field of view (habitat-lab ImageNav: 90)."""
    camera_height_m: float = 0.88
    """Sensor height above the floor (z of the camera in the start-anchored world)."""
    depth_normalized: bool = True
    """habitat-lab's depth sensor returns depth scaled to [0, 1] by default."""
    min_depth_m: float = 0.0
    """The depth sensor's min_depth (to undo the normalisation)."""
    max_depth_m: float = 10.0
    """The depth sensor's max_depth (to undo the normalisation)."""
    rgb_key: str = "rgb"
    """Observation key of the RGB sensor."""
    depth_key: str = "depth"
    """Observation key of the depth sensor."""
    goal_key: str = "imagegoal"
    """Observation key of the goal image."""
    goal_hfov_deg: float | None = 90.0
    """The goal camera's field of view, or None if unknown (the backend then searches)."""

    def __post_init__(self) -> None:
        if not 0 < self.hfov_deg < 180:
            raise ConfigError("HabitatAdapterConfig.hfov_deg must be in (0, 180)")
        if not self.max_depth_m > self.min_depth_m >= 0:
            raise ConfigError("HabitatAdapterConfig: need max_depth_m > min_depth_m >= 0")


def pose_from_gps_compass(gps: Any, compass: Any, camera_height_m: float) -> NDArray[np.float64]:
    """``world_from_cam`` in the start-anchored world from habitat's GPS and compass.

    habitat-lab's ``EpisodicGPSSensor`` (2-D) gives ``[-z, x]`` of the agent in
    the start's frame (Habitat: x right, y up, -z forward), i.e. (forward,
    right); ``EpisodicCompassSensor`` gives the heading, counter-clockwise.
    Ours: x forward, y left (= -right), z up, yaw = compass.

    Raises:
        ShapeError: ``gps`` is not 2 numbers or ``compass`` not 1.
    """
    g = np.asarray(gps, dtype=np.float64).reshape(-1)
    c = np.asarray(compass, dtype=np.float64).reshape(-1)
    if g.shape != (2,) or c.shape != (1,) or not (np.all(np.isfinite(g)) and np.isfinite(c[0])):
        raise ShapeError("gps/compass", "finite (2,) and (1,)", (g.shape, c.shape))
    yaw = float(c[0])
    cy, sy = math.cos(yaw), math.sin(yaw)
    rz = np.array([[cy, -sy, 0.0], [sy, cy, 0.0], [0.0, 0.0, 1.0]])
    pose = np.eye(4)
    pose[:3, :3] = rz @ _CAM_AXES
    pose[:3, 3] = [g[0], -g[1], camera_height_m]
    return pose


def habitat_action(action: AgentAction) -> dict[str, Any]:
    """habitat-lab's action dict for one of our actions.

    Discrete actions map to their lower-case names (``"move_forward"``...);
    :class:`MoveBy` maps to habitat-lab's velocity-control style
    ``{"action": "velocity_control", "action_args": {...}}`` (one second of
    motion: linear velocity = forward_m, angular velocity = turn_rad).
    """
    if isinstance(action, DiscreteAction):
        return {"action": action.name.lower()}
    if isinstance(action, MoveBy):
        return {
            "action": "velocity_control",
            "action_args": {
                "linear_velocity": float(action.forward_m),
                "angular_velocity": float(action.turn_rad),
            },
        }
    raise ConfigError(f"not an agent action: {action!r}")


class HabitatAgentAdapter:
    """``habitat.Agent``-shaped wrapper: ``reset()`` and ``act(observations_dict)``.

    The goal image arrives with the first observations of an episode, so the
    wrapped agent is reset lazily on the first :meth:`act` after :meth:`reset`.

    Args:
        agent: The agent to drive.
        config: Sensor conventions.
    """

    def __init__(self, agent: AnyImageNavAgent, config: HabitatAdapterConfig | None = None) -> None:
        self.agent = agent
        self.config = config or HabitatAdapterConfig()
        self._needs_reset = True
        self._step = 0

    def reset(self) -> None:
        """New episode: the goal is read from the next observations."""
        self._needs_reset = True
        self._step = 0

    def observation(self, observations: Mapping[str, Any]) -> Observation:
        """Convert habitat-lab's observation dict to an :class:`Observation`."""
        cfg = self.config
        try:
            rgb = np.asarray(observations[cfg.rgb_key])[..., :3].astype(np.uint8)
            depth = np.asarray(observations[cfg.depth_key], dtype=np.float32)
            pose = pose_from_gps_compass(
                observations["gps"], observations["compass"], cfg.camera_height_m
            )
        except KeyError as exc:
            raise ShapeError(
                "observations", "rgb, depth, gps and compass entries", f"missing {exc}"
            ) from exc
        if depth.ndim == 3:
            depth = depth[..., 0]
        if cfg.depth_normalized:
            depth = np.where(
                depth > 0, cfg.min_depth_m + depth * (cfg.max_depth_m - cfg.min_depth_m), 0.0
            ).astype(np.float32)
        h, w = rgb.shape[:2]
        return Observation(
            rgb=rgb,
            depth_m=depth,
            world_from_cam=pose,
            intrinsics=CameraIntrinsics.from_hfov(w, h, cfg.hfov_deg),
            step=self._step,
        )

    def act(self, observations: Mapping[str, Any]) -> dict[str, Any]:
        """One habitat-lab step: returns ``{"action": name, ...}``."""
        cfg = self.config
        if self._needs_reset:
            goal = np.asarray(observations[cfg.goal_key])[..., :3].astype(np.uint8)
            intr = None
            if cfg.goal_hfov_deg is not None:
                intr = CameraIntrinsics.from_hfov(goal.shape[1], goal.shape[0], cfg.goal_hfov_deg)
            self.agent.reset(goal, intr)
            self._needs_reset = False
        obs = self.observation(observations)
        self._step += 1
        return habitat_action(self.agent.act(obs))
