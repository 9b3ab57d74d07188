"""Optional adapter: the :class:`~anyimagenav.sim.base.Simulator` protocol over habitat-sim.

.. warning::
   :class:`HabitatSimulator` is **untested** in this project's CI: habitat-sim
   has no wheel on the package index, needs an NVIDIA EGL device, and is not
   maintained past 0.3.4. It follows habitat-sim 0.3's documented API. The
   frame conversions it relies on are pure functions below, and those are
   tested.

Habitat's world is Y-up (``p_ours = (x, -z, y)``), its agent looks along -Z
and its cameras use OpenGL axes (x right, y up, z backward); its depth sensor
already returns z-depth. habitat-sim is imported only when a
:class:`HabitatSimulator` is constructed.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from anyimagenav._optional import require
from anyimagenav._validate import as_array, as_pose
from anyimagenav.actions import AgentAction, DiscreteAction
from anyimagenav.errors import BackendError, ConfigError, DegenerateInputError
from anyimagenav.geometry.frames import (
    OURS_FROM_HABITAT,
    habitat_pose_to_ours,
    habitat_to_ours_points,
    matrix_from_quat_xyzw,
    ours_pose_to_habitat,
    ours_to_habitat_points,
    quat_xyzw_from_matrix,
)
from anyimagenav.sim.base import GoalImage, SimConfig, check_action, resolve_move_by
from anyimagenav.sim.goal_photo import load_goal_photo
from anyimagenav.types import CameraIntrinsics, Observation

if TYPE_CHECKING:
    from anyimagenav.sim.episode import Episode

__all__ = [
    "HabitatSimulator",
    "habitat_depth_to_ours",
    "habitat_quat_xyzw_from_yaw",
    "habitat_sensor_state_from_pose",
    "pose_from_habitat_sensor_state",
    "yaw_from_habitat_quat_xyzw",
]

_ACTION_NAMES = {
    DiscreteAction.STOP: "stop",
    DiscreteAction.MOVE_FORWARD: "move_forward",
    DiscreteAction.TURN_LEFT: "turn_left",
    DiscreteAction.TURN_RIGHT: "turn_right",
    DiscreteAction.LOOK_UP: "look_up",
    DiscreteAction.LOOK_DOWN: "look_down",
}


def habitat_quat_xyzw_from_yaw(yaw_rad: float) -> NDArray[np.float64]:
    """Habitat agent rotation (xyzw, about Habitat's +Y) for our heading ``yaw_rad``.

    The agent looks along Habitat's -Z, which is our heading ``pi/2``; a
    rotation by ``a`` about +Y turns it to our heading ``a + pi/2``.
    """
    if not math.isfinite(yaw_rad):
        raise DegenerateInputError("yaw_rad must be finite")
    a = yaw_rad - math.pi / 2
    return np.array([0.0, math.sin(a / 2), 0.0, math.cos(a / 2)])


def yaw_from_habitat_quat_xyzw(quat_xyzw: ArrayLike) -> float:
    """Our heading of a Habitat agent rotation (the direction of its -Z axis)."""
    rot = matrix_from_quat_xyzw(quat_xyzw)
    fwd = OURS_FROM_HABITAT @ (rot @ np.array([0.0, 0.0, -1.0]))
    if math.hypot(fwd[0], fwd[1]) < 1e-9:
        raise DegenerateInputError("the rotation points the agent vertically; yaw is undefined")
    return math.atan2(fwd[1], fwd[0])


def pose_from_habitat_sensor_state(
    position: ArrayLike, quat_xyzw: ArrayLike
) -> NDArray[np.float64]:
    """Our ``world_from_cam`` (OpenCV) of a Habitat sensor at ``position`` with ``quat_xyzw``
    (world frame, OpenGL camera axes)."""
    pos = as_array("position", position, (3,))
    pose = np.eye(4)
    pose[:3, :3] = matrix_from_quat_xyzw(quat_xyzw)
    pose[:3, 3] = pos
    return habitat_pose_to_ours(pose)


def habitat_sensor_state_from_pose(
    world_from_cam: ArrayLike,
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Inverse of :func:`pose_from_habitat_sensor_state`: ``(position, quat_xyzw)`` in Habitat."""
    pose = ours_pose_to_habitat(as_pose("world_from_cam", world_from_cam))
    return pose[:3, 3].copy(), quat_xyzw_from_matrix(pose[:3, :3])


def habitat_depth_to_ours(
    depth: ArrayLike, max_depth_m: float | None = None
) -> NDArray[np.float32]:
    """(H, W) or (H, W, 1) Habitat depth (z-depth, metres) -> our (H, W) float32 with 0 = invalid.

    Habitat clips far returns to ``max_depth``; pass it to mark those pixels invalid.
    """
    d = np.asarray(depth, dtype=np.float32)
    if d.ndim == 3 and d.shape[2] == 1:
        d = d[..., 0]
    if d.ndim != 2:
        raise ConfigError(f"depth: expected (H, W) or (H, W, 1), got {d.shape}")
    bad = ~np.isfinite(d) | (d <= 0)
    if max_depth_m is not None:
        bad |= d >= np.float32(max_depth_m) - 1e-4
    return np.where(bad, np.float32(0.0), d).astype(np.float32)


class HabitatSimulator:
    """:class:`~anyimagenav.sim.base.Simulator` over habitat-sim (untested here; see module docs).

    Args:
        scene_path: A scene file habitat-sim can load (``.glb`` with a ``.navmesh`` beside it).
        config: Sensor, body and step sizes (as for the built-in simulator).
        gpu_device_id: CUDA/EGL device for rendering.

    Raises:
        MissingDependencyError: habitat-sim is not installed.
    """

    def __init__(
        self, scene_path: str, config: SimConfig | None = None, *, gpu_device_id: int = 0
    ) -> None:
        if config is not None and not config.noise.is_clean:
            raise ConfigError(
                "HabitatSimulator does not apply SimConfig.noise (the built-in MeshSimulator "
                "does); use habitat-sim's own noise models (RedwoodDepthNoiseModel, "
                "PyRobotNoisyActuationSpec) or leave config.noise clean"
            )
        hs = require("habitat_sim", extra="habitat", purpose="HabitatSimulator")
        # numpy-quaternion ships with habitat-sim; its quaternion type is the agent rotation.
        self._quat = require("quaternion", extra="habitat", purpose="HabitatSimulator").quaternion
        self._hs = hs
        self.config = config if config is not None else SimConfig()
        cfg = self.config
        sc = cfg.sensor
        self.intrinsics = sc.intrinsics
        sim_cfg = hs.SimulatorConfiguration()
        sim_cfg.scene_id = str(scene_path)
        sim_cfg.gpu_device_id = gpu_device_id
        sim_cfg.allow_sliding = cfg.allow_sliding
        sensors = []
        for uuid, kind in (("rgb", hs.SensorType.COLOR), ("depth", hs.SensorType.DEPTH)):
            spec = hs.CameraSensorSpec()
            spec.uuid = uuid
            spec.sensor_type = kind
            spec.resolution = [sc.height, sc.width]
            spec.hfov = sc.hfov_deg
            spec.position = [0.0, sc.height_m, 0.0]
            spec.orientation = [math.radians(sc.pitch_deg), 0.0, 0.0]
            spec.sensor_subtype = hs.SensorSubType.PINHOLE
            sensors.append(spec)
        agent_cfg = hs.agent.AgentConfiguration()
        agent_cfg.height = cfg.body.height_m
        agent_cfg.radius = cfg.body.radius_m
        agent_cfg.sensor_specifications = sensors
        act = hs.agent.ActionSpec
        ctl = hs.agent.ActuationSpec
        agent_cfg.action_space = {
            "move_forward": act("move_forward", ctl(amount=cfg.forward_step_m)),
            "turn_left": act("turn_left", ctl(amount=cfg.turn_deg)),
            "turn_right": act("turn_right", ctl(amount=cfg.turn_deg)),
            "look_up": act("look_up", ctl(amount=cfg.look_deg)),
            "look_down": act("look_down", ctl(amount=cfg.look_deg)),
        }
        self._sim = hs.Simulator(hs.Configuration(sim_cfg, [agent_cfg]))
        self._agent = self._sim.initialize_agent(0)
        self._pitch = math.radians(sc.pitch_deg)
        self._step = 0
        self._stopped = False
        self._goal: GoalImage | None = None

    # ------------------------------------------------------------------ helpers
    def _observe(self, raw: dict[str, Any], collided: bool) -> Observation:
        rgb = np.ascontiguousarray(np.asarray(raw["rgb"])[..., :3], dtype=np.uint8)
        depth = habitat_depth_to_ours(raw["depth"], self.config.sensor.depth_max_m)
        return Observation(
            rgb=rgb,
            depth_m=depth,
            world_from_cam=self.agent_world_from_cam(),
            intrinsics=self.intrinsics,
            step=self._step,
            timestamp_s=self._step * self.config.step_time_s,
            collided=collided,
            info={"stopped": self._stopped},
        )

    def _set_agent(self, position_hab: NDArray[np.float64], quat_xyzw: NDArray[np.float64]) -> None:
        state = self._hs.agent.AgentState()
        state.position = position_hab.astype(np.float32)
        x, y, z, w = quat_xyzw
        state.rotation = self._quat(w, x, y, z)
        self._agent.set_state(state)

    # ------------------------------------------------------------------ protocol
    def reset(self, episode: Episode) -> Observation:
        """Place the agent at the episode start (see :class:`~anyimagenav.sim.base.Simulator`)."""
        start = as_array("episode.start_xyz", episode.start_xyz, (3,))
        p_hab = ours_to_habitat_points(start[None])[0]
        if not self._sim.pathfinder.is_navigable(p_hab):
            raise DegenerateInputError(f"episode {episode.episode_id!r}: start is not navigable")
        goal_pose = as_pose("episode.goal_world_from_cam", episode.goal_world_from_cam)
        self._set_agent(p_hab, habitat_quat_xyzw_from_yaw(float(episode.start_yaw_rad)))
        self._step, self._stopped = 0, False
        photo = getattr(episode, "goal_image_path", None)
        rgb = (
            self._render_goal(goal_pose, episode.goal_intrinsics)
            if photo is None
            else load_goal_photo(
                photo,
                episode.goal_intrinsics,
                field=f"episode {episode.episode_id!r}: goal_image_path",
            )
        )
        self._goal = GoalImage(rgb, episode.goal_intrinsics, goal_pose)
        return self._observe(self._sim.get_sensor_observations(), False)

    def _render_goal(self, pose: NDArray[np.float64], intr: CameraIntrinsics) -> NDArray[np.uint8]:
        hs = self._hs
        spec = hs.CameraSensorSpec()
        spec.uuid = "anyimagenav_goal"
        spec.sensor_type = hs.SensorType.COLOR
        spec.resolution = [intr.height, intr.width]
        spec.hfov = intr.hfov_deg
        spec.sensor_subtype = hs.SensorSubType.PINHOLE
        self._sim.add_sensor(spec)
        try:
            pos, q = habitat_sensor_state_from_pose(pose)
            state = self._agent.get_state()
            x, y, z, w = q
            state.sensor_states["anyimagenav_goal"] = hs.agent.SixDOFPose(
                position=pos.astype(np.float32),
                rotation=self._quat(w, x, y, z),
            )
            self._agent.set_state(state, infer_sensor_states=False)
            sensor = self._sim._sensors["anyimagenav_goal"]
            sensor.draw_observation()
            img = np.asarray(sensor.get_observation())[..., :3]
        finally:
            # Remove the temporary sensor the way habitat-lab's InstanceImageGoalSensor does.
            uuid = "anyimagenav_goal"
            self._sim._sensors.pop(uuid, None)
            hs.bindings.SensorFactory.delete_subtree_sensor(self._agent.scene_node, uuid)
            self._agent._sensors.pop(uuid, None)
            self._agent.agent_config.sensor_specifications = [
                sp for sp in self._agent.agent_config.sensor_specifications if sp.uuid != uuid
            ]
        return np.ascontiguousarray(img, dtype=np.uint8)

    def step(self, action: AgentAction) -> Observation:
        """Apply one action; ``collided`` is habitat-sim's ``previous_step_collided``
        for discrete moves and Habitat's displacement rule for :class:`~anyimagenav.actions.MoveBy`."""
        act = check_action(action)
        self._step += 1
        if act is DiscreteAction.STOP:
            self._stopped = True
            return self._observe(self._sim.get_sensor_observations(), False)
        if isinstance(act, DiscreteAction):
            raw = self._sim.step(_ACTION_NAMES[act])
            return self._observe(raw, bool(self._sim.previous_step_collided))
        cfg = self.config
        state = self._agent.get_state()
        pos = np.asarray(state.position, dtype=np.float64)
        r = state.rotation
        yaw = yaw_from_habitat_quat_xyzw([r.x, r.y, r.z, r.w])
        yaw, fwd = resolve_move_by(act, yaw, cfg)
        delta = ours_to_habitat_points(np.array([[fwd * math.cos(yaw), fwd * math.sin(yaw), 0.0]]))[
            0
        ]
        target = pos + delta
        end = np.asarray(self._sim.pathfinder.try_step(pos, target), dtype=np.float64)
        moved2 = float(np.sum((end - pos) ** 2))
        collided = moved2 + 1e-5 < float(np.sum(delta**2))
        self._set_agent(end, habitat_quat_xyzw_from_yaw(yaw))
        return self._observe(self._sim.get_sensor_observations(), collided)

    def goal_image(self) -> GoalImage:
        """The current episode's goal image."""
        if self._goal is None:
            raise ConfigError("goal_image: no episode is active (call reset(episode) first)")
        return self._goal

    def agent_world_from_cam(self) -> NDArray[np.float64]:
        """Ground truth: the RGB sensor's pose in our frame."""
        st = self._agent.get_state().sensor_states["rgb"]
        r = st.rotation
        return pose_from_habitat_sensor_state(np.asarray(st.position), [r.x, r.y, r.z, r.w])

    def _floor_point(self, xy: ArrayLike) -> NDArray[np.float64]:
        p = as_array("xy", xy, (2,))
        z = float(habitat_to_ours_points(np.asarray(self._agent.get_state().position)[None])[0][2])
        out: NDArray[np.float64] = ours_to_habitat_points(np.array([[p[0], p[1], z]]))[0]
        return out

    def geodesic_distance_m(self, a_xy: ArrayLike, b_xy: ArrayLike) -> float:
        """Ground truth: navmesh shortest path on the agent's floor (``inf`` if none)."""
        path = self._hs.ShortestPath()
        path.requested_start = self._floor_point(a_xy)
        path.requested_end = self._floor_point(b_xy)
        if not self._sim.pathfinder.find_path(path):
            return math.inf
        return float(path.geodesic_distance)

    def is_navigable(self, xy: ArrayLike) -> bool:
        """Ground truth: whether the navmesh holds ``xy`` on the agent's floor."""
        return bool(self._sim.pathfinder.is_navigable(self._floor_point(xy)))

    def close(self) -> None:
        """Shut habitat-sim down."""
        try:
            self._sim.close()
        except Exception as exc:  # habitat-sim raises assorted C++ errors on close
            raise BackendError(f"habitat-sim failed to close: {exc}") from exc
