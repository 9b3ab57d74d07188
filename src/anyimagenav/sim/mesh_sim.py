"""The built-in CPU simulator: ray-cast RGB-D rendering of a textured mesh
(:class:`~anyimagenav.sim.raycast.RaycastRenderer`) and Habitat-like cylinder
motion with sliding.

Motion: the body is a vertical cylinder. A displacement is applied in
sub-steps shorter than half the radius; a sub-step that ends closer than the
radius to the body-band obstacles is pushed back out along the contact
normal, which projects the blocked part of the displacement on the obstacle's
tangent (sliding along a wall of any angle). The agent never ends a step
closer to an obstacle than its radius. ``collided`` follows habitat-sim: the
squared distance moved (+1e-5) is less than the squared distance commanded.

Limitations: the agent walks on one storey per episode (the floor found under
the start point); an episode whose goal lies on another storey (a few
multi-storey Gibson episodes cross stairs) is rejected at ``reset``. Texture
lookup is nearest-texel within the chosen mip level (no bilinear or
anisotropic filtering); there are no shadows, lights or reflections.

Noise (``SimConfig.noise``, off by default; :mod:`anyimagenav.sim.noise`): the agent's
observations get the depth and RGB models, its motions the actuation model, and its
``Observation.world_from_cam`` the drifting odometry; the ground-truth accessors
(``agent_world_from_cam``, ``state``) and :meth:`MeshSimulator.render` stay exact. The
goal photo gets only the episode's goal-camera exposure and white balance
(``TaskSettings.goal_camera``).
"""

from __future__ import annotations

import math
import os
import zlib

import numpy as np
from numpy.typing import ArrayLike, NDArray

from anyimagenav._validate import as_array, as_pose
from anyimagenav.actions import AgentAction, DiscreteAction, MoveBy
from anyimagenav.errors import ConfigError, DegenerateInputError
from anyimagenav.sim.base import (
    AgentState,
    GoalImage,
    SimConfig,
    camera_world_from_cam,
    check_action,
    resolve_move_by,
)
from anyimagenav.sim.episode import Episode, GoalCameraConfig
from anyimagenav.sim.goal_photo import load_goal_photo
from anyimagenav.sim.motion_noise import (
    BodyMotion,
    Odometry,
    sample_discrete_motion,
    sample_move_by,
)
from anyimagenav.sim.navigability import Navigability, navigability_for
from anyimagenav.sim.noise import (
    STREAM_ACTUATION,
    STREAM_DEPTH,
    STREAM_ODOMETRY,
    STREAM_RGB,
    ActuationNoiseConfig,
    noise_rng,
)
from anyimagenav.sim.raycast import RaycastRenderer
from anyimagenav.sim.scene import Scene, SceneRef
from anyimagenav.sim.sensor_noise import (
    RgbNoise,
    apply_depth_noise,
    apply_exposure_white_balance,
    apply_tone_gamma,
    jpeg_round_trip,
)
from anyimagenav.types import CameraIntrinsics, Observation

__all__ = ["MeshSimulator", "move_body"]

# How far outside the radius a pushed-out body is placed (metres).
_CONTACT_MARGIN = 1e-4
# habitat-sim's collision tolerance on squared distances.
_HABITAT_COLLISION_EPS = 1e-5


def move_body(
    nav: Navigability,
    start_xy: NDArray[np.float64],
    delta_xy: NDArray[np.float64],
    *,
    allow_sliding: bool = True,
) -> tuple[NDArray[np.float64], bool]:
    """Move the body cylinder by ``delta_xy`` from ``start_xy`` with collisions.

    Args:
        nav: Navigability of the scene for the body (clearance and floor queries).
        start_xy: (2,) start position.
        delta_xy: (2,) commanded displacement.
        allow_sliding: Slide along obstacles; otherwise stop at the first contact.

    Returns:
        ``(end_xy, collided)``; the end is never closer than the radius to an
        obstacle and always has floor under it.
    """
    radius = nav.body.radius_m
    start = np.asarray(start_xy, dtype=np.float64)
    delta = np.asarray(delta_xy, dtype=np.float64)
    total = float(np.hypot(delta[0], delta[1]))
    if total < 1e-12:
        return start.copy(), False
    n_sub = max(1, math.ceil(total / (0.5 * radius)))
    step = delta / n_sub
    pos = start.copy()
    z_prev = nav.floor_at(pos[None, :])[0]
    for _ in range(n_sub):
        nxt = _resolve(nav, pos, pos + step, radius, allow_sliding)
        if nxt is None:
            break
        z = nav.floor_at(nxt[None, :])[0]
        if not math.isfinite(z) or (
            math.isfinite(z_prev) and abs(z - z_prev) > nav.body.max_climb_m
        ):
            break
        pos, z_prev = nxt, z
    moved2 = float(np.sum((pos - start) ** 2))
    collided = moved2 + _HABITAT_COLLISION_EPS < total * total
    return pos, collided


def _resolve(
    nav: Navigability,
    pos: NDArray[np.float64],
    target: NDArray[np.float64],
    radius: float,
    allow_sliding: bool,
) -> NDArray[np.float64] | None:
    q: NDArray[np.float64] = np.array(target, dtype=np.float64)
    for _ in range(6):
        dist, cp = nav.clearance(q[None, :])
        d = float(dist[0])
        if d >= radius:
            # Both ends clear by the radius and closer than 2 radii: the segment
            # between them cannot cross an obstacle.
            if float(np.linalg.norm(q - pos)) >= 1.98 * radius:
                return None
            return q
        if not allow_sliding:
            return _last_clear(nav, pos, target, radius)
        if d < 1e-9:
            return None  # on the obstacle: no contact normal to slide along
        q = np.asarray(cp[0] + (q - cp[0]) / d * (radius + _CONTACT_MARGIN), dtype=np.float64)
    dist, _ = nav.clearance(q[None, :])
    if float(dist[0]) >= radius and float(np.linalg.norm(q - pos)) < 1.98 * radius:
        return q
    return None


def _last_clear(
    nav: Navigability, pos: NDArray[np.float64], target: NDArray[np.float64], radius: float
) -> NDArray[np.float64] | None:
    lo, hi = 0.0, 1.0
    for _ in range(20):
        mid = 0.5 * (lo + hi)
        if float(nav.clearance((pos + (target - pos) * mid)[None, :])[0][0]) >= radius:
            lo = mid
        else:
            hi = mid
    if lo <= 0.0:
        return None
    out: NDArray[np.float64] = pos + (target - pos) * lo
    return out


def _same_scene(a: SceneRef, b: SceneRef) -> bool:
    """Whether two references can name the same scene (in-memory scenes match anything;
    file scenes match by file name, since datasets store relative paths)."""
    if a.kind == "memory" or b.kind == "memory":
        return True
    if a.kind != b.kind:
        return False
    if a.kind == "procedural":
        return (a.seed, a.params) == (b.seed, b.params)
    return os.path.basename(str(a.path)) == os.path.basename(str(b.path))


class MeshSimulator:
    """The built-in simulator over any triangle mesh (see the module docstring).

    Example:
        >>> from anyimagenav.sim import MeshSimulator, ProceduralScene, generate_episodes
        >>> scene = ProceduralScene(seed=0)                     # doctest: +SKIP
        >>> sim = MeshSimulator(scene)                          # doctest: +SKIP
        >>> ep = generate_episodes(scene, "imagenav", 1, seed=0)[0]  # doctest: +SKIP
        >>> obs = sim.reset(ep)                                 # doctest: +SKIP

    Args:
        scene: The scene to simulate.
        config: Sensor, body and action settings.
        nthreads: Ray-cast threads (0 = all cores).
    """

    def __init__(self, scene: Scene, config: SimConfig | None = None, *, nthreads: int = 0) -> None:
        if not isinstance(scene, Scene):
            raise ConfigError(f"scene must be a Scene, got {type(scene).__name__}")
        self.config = config if config is not None else SimConfig()
        if not isinstance(self.config, SimConfig):
            raise ConfigError("config must be a SimConfig")
        self.scene = scene
        self.renderer = RaycastRenderer(scene, nthreads=nthreads)
        self.intrinsics = self.config.sensor.intrinsics
        self._nav: Navigability | None = None
        self._state: AgentState | None = None
        self._episode: Episode | None = None
        self._goal: GoalImage | None = None
        self._goal_spec: tuple[NDArray[np.float64], CameraIntrinsics] | None = None
        self._step = 0
        self._stopped = False
        self._rng = np.random.default_rng(self.config.seed)
        noise = self.config.noise
        self._rgb_noise = RgbNoise(noise.rgb) if noise.rgb is not None else None
        self._odometry = Odometry(noise.odometry) if noise.odometry is not None else None
        self._depth_rng = noise_rng(self.config.seed, "", STREAM_DEPTH)
        self._act_rng = noise_rng(self.config.seed, "", STREAM_ACTUATION)
        self._goal_camera = GoalCameraConfig()

    # ------------------------------------------------------------------ ground truth
    @property
    def navigability(self) -> Navigability:
        """Navigability for the body on the current floor (built on first use)."""
        if self._nav is None:
            self._nav = navigability_for(self.scene, self.config.body)
        return self._nav

    @property
    def state(self) -> AgentState:
        """Current agent state (ground truth)."""
        if self._state is None:
            raise ConfigError("the simulator has not been reset yet")
        return self._state

    def agent_world_from_cam(self) -> NDArray[np.float64]:
        """Ground truth (evaluation only): the agent camera's (4, 4) pose."""
        st = self.state
        p = np.array(st.position_xyz) + np.array([0.0, 0.0, self.config.sensor.height_m])
        return camera_world_from_cam(p, st.yaw_rad, st.pitch_rad)

    def geodesic_distance_m(self, a_xy: ArrayLike, b_xy: ArrayLike) -> float:
        """Ground truth (evaluation only): navigable path length, ``inf`` if none."""
        return self.navigability.geodesic_distance_m(a_xy, b_xy)

    def is_navigable(self, xy: ArrayLike) -> bool:
        """Ground truth (evaluation only): whether the body fits standing at ``xy``."""
        return self.navigability.is_navigable(xy)

    # ------------------------------------------------------------------ rendering
    def render(
        self, world_from_cam: ArrayLike, intrinsics: CameraIntrinsics | None = None
    ) -> tuple[NDArray[np.uint8], NDArray[np.float32]]:
        """RGB and z-depth (0 = invalid) from any camera pose, with the sensor's
        depth range and noise applied.

        Raises:
            ShapeError / ConventionError / DegenerateInputError: Bad pose.
        """
        intr = intrinsics if intrinsics is not None else self.intrinsics
        sc = self.config.sensor
        rgb, depth, _ = self.renderer.render(
            world_from_cam, intr, mipmap=sc.mipmap, supersample=sc.supersample
        )
        depth = self._postprocess_depth(depth)
        return rgb, depth

    def _postprocess_depth(self, depth: NDArray[np.float32]) -> NDArray[np.float32]:
        sc = self.config.sensor
        if sc.depth_noise_std > 0:
            noise = self._rng.standard_normal(depth.shape).astype(np.float32)
            depth = depth * (1.0 + np.float32(sc.depth_noise_std) * noise)
        bad = ~np.isfinite(depth) | (depth < sc.depth_min_m) | (depth > sc.depth_max_m)
        depth = np.where(bad, np.float32(0.0), depth).astype(np.float32)
        if sc.depth_min_m <= 0:
            depth[depth < 0] = 0.0
        return depth

    def _start_noise(self, episode_id: str) -> None:
        # One generator per model, from (seed, episode id): the same episode gets the same
        # noise in any worker, and one model's draws do not depend on another being on.
        seed = self.config.seed
        self._depth_rng = noise_rng(seed, episode_id, STREAM_DEPTH)
        self._act_rng = noise_rng(seed, episode_id, STREAM_ACTUATION)
        if self._rgb_noise is not None:
            self._rgb_noise.reset(noise_rng(seed, episode_id, STREAM_RGB))
        if self._odometry is not None:
            st = self.state
            self._odometry.reset(
                st.position_xyz[:2], st.yaw_rad, noise_rng(seed, episode_id, STREAM_ODOMETRY)
            )

    def _observe(
        self, collided: bool, motion: tuple[float, float, float] = (0.0, 0.0, 0.0)
    ) -> Observation:
        """The agent's observation; ``motion`` is the step's true (dyaw, dpitch, distance)."""
        true_pose = self.agent_world_from_cam()
        noise = self.config.noise
        if noise.depth is None:
            rgb, depth = self.render(true_pose)
        else:
            sc = self.config.sensor
            rgb, depth, _ = self.renderer.render(
                true_pose, self.intrinsics, mipmap=sc.mipmap, supersample=sc.supersample
            )
            depth = self._postprocess_depth(apply_depth_noise(depth, noise.depth, self._depth_rng))
        if self._rgb_noise is not None:
            rgb = self._rgb_noise.apply(
                rgb,
                self.intrinsics,
                dyaw_rad=motion[0],
                dpitch_rad=motion[1],
                forward_m=motion[2],
            )
        pose = true_pose
        if self._odometry is not None:
            # The pose sensor's estimate; the ground truth stays in agent_world_from_cam.
            st = self.state
            odo = self._odometry
            z = st.position_xyz[2] + self.config.sensor.height_m
            pose = camera_world_from_cam([odo.xy[0], odo.xy[1], z], odo.yaw_rad, st.pitch_rad)
        return Observation(
            rgb=rgb,
            depth_m=depth,
            world_from_cam=pose,
            intrinsics=self.intrinsics,
            step=self._step,
            timestamp_s=self._step * self.config.step_time_s,
            collided=collided,
            info={"stopped": self._stopped},
        )

    # ------------------------------------------------------------------ episodes
    def _floor_for(self, xyz: NDArray[np.float64]) -> float | None:
        """Floor height to build navigability on for a point given with its height.

        Habitat's navmesh points float up to ~0.2 m above the mesh floor, so the
        floor is found by a downward ray from ``z + max_climb_m`` (up to 0.5 m
        further down); ``None`` (the scene's main floor) when that is within
        ``max_climb_m`` of ``scene.floor_z``.

        Raises:
            DegenerateInputError: No surface below the point.
        """
        climb = self.config.body.max_climb_m
        top = float(xyz[2]) + climb
        ray = np.array([[xyz[0], xyz[1], top, 0.0, 0.0, -1.0]], dtype=np.float32)
        hit = self.renderer._rs.cast_rays(self.renderer._o3d.core.Tensor(ray))
        t = float(hit["t_hit"].numpy()[0])
        if not math.isfinite(t) or t > climb + 0.5:
            raise DegenerateInputError(
                f"no floor under {np.asarray(xyz).tolist()} (nothing within {climb + 0.5:.2f} m below)"
            )
        z = top - t
        return None if abs(z - self.scene.floor_z) <= climb else z

    def reset(self, episode: Episode) -> Observation:
        """Start ``episode``: place the agent and set the goal image.

        The goal image is the episode's ``goal_image_path`` photo when it names one
        (read here), else rendered from ``goal_world_from_cam`` with
        ``goal_intrinsics`` on the first :meth:`goal_image` call.

        Raises:
            ConfigError: The episode belongs to another scene, or its goal photo is
                missing or unreadable.
            ShapeError: ``goal_intrinsics`` are for another size than the goal photo.
            DegenerateInputError: Start or goal not navigable, goal unreachable,
                non-finite poses.
        """
        ref = getattr(episode, "scene", None)
        mine = self.scene.ref
        if ref is not None and not _same_scene(ref, mine):
            raise ConfigError(
                f"episode {episode.episode_id!r} belongs to scene {ref.to_dict()}, "
                f"the simulator holds {mine.to_dict()}"
            )
        start = as_array("episode.start_xyz", episode.start_xyz, (3,))
        yaw = float(as_array("episode.start_yaw_rad", episode.start_yaw_rad, ()))
        goal_pose = as_pose("episode.goal_world_from_cam", episode.goal_world_from_cam)
        self._nav = navigability_for(self.scene, self.config.body, self._floor_for(start))
        nav = self._nav
        if not nav.is_navigable(start[:2]):
            raise DegenerateInputError(
                f"episode {episode.episode_id!r}: start {start.tolist()} is not navigable "
                f"for a body of radius {self.config.body.radius_m} m"
            )
        goal_xy = goal_pose[:2, 3]
        if nav.navigable_cell_near(goal_xy) is None:
            raise DegenerateInputError(
                f"episode {episode.episode_id!r}: goal {goal_xy.tolist()} is not navigable"
            )
        if not math.isfinite(nav.geodesic_distance_m(start[:2], goal_xy)):
            raise DegenerateInputError(
                f"episode {episode.episode_id!r}: the goal is unreachable from the start"
            )
        self._episode = episode
        z = nav.floor_at(start[None, :2])[0]
        self._state = AgentState(
            (float(start[0]), float(start[1]), float(z)),
            yaw,
            math.radians(self.config.sensor.pitch_deg),
        )
        self._step = 0
        self._stopped = False
        self._rng = np.random.default_rng(
            [self.config.seed, zlib.crc32(str(episode.episode_id).encode())]
        )
        self._start_noise(str(episode.episode_id))
        settings = getattr(episode, "settings", None)
        goal_camera = getattr(settings, "goal_camera", None)
        self._goal_camera = (
            goal_camera if isinstance(goal_camera, GoalCameraConfig) else GoalCameraConfig()
        )
        photo = getattr(episode, "goal_image_path", None)
        if photo is not None:
            # The user's own photo: read it now, so a bad file fails at reset.
            rgb = load_goal_photo(
                photo,
                episode.goal_intrinsics,
                field=f"episode {episode.episode_id!r}: goal_image_path",
            )
            self._goal = GoalImage(rgb, episode.goal_intrinsics, goal_pose)
        else:
            # Rendered on first use: a caller that never asks pays nothing.
            self._goal = None
            self._goal_spec = (goal_pose, episode.goal_intrinsics)
        return self._observe(False)

    def reset_to(
        self, position_xyz: ArrayLike, yaw_rad: float, pitch_rad: float | None = None
    ) -> Observation:
        """Place the agent without an episode (demos, tests). No goal image is set.

        Raises:
            DegenerateInputError: The position is not navigable or not finite.
        """
        p = as_array("position_xyz", position_xyz, (3,))
        yaw = float(as_array("yaw_rad", yaw_rad, ()))
        pitch = (
            math.radians(self.config.sensor.pitch_deg) if pitch_rad is None else float(pitch_rad)
        )
        if not math.isfinite(pitch):
            raise DegenerateInputError("pitch_rad must be finite")
        self._nav = navigability_for(self.scene, self.config.body, self._floor_for(p))
        if not self._nav.is_navigable(p[:2]):
            raise DegenerateInputError(f"position {p.tolist()} is not navigable")
        z = self._nav.floor_at(p[None, :2])[0]
        self._state = AgentState((float(p[0]), float(p[1]), float(z)), yaw, pitch)
        self._episode, self._goal, self._goal_spec = None, None, None
        self._step, self._stopped = 0, False
        self._rng = np.random.default_rng(self.config.seed)
        self._start_noise("")
        self._goal_camera = GoalCameraConfig()
        return self._observe(False)

    def goal_image(self) -> GoalImage:
        """The current episode's goal image.

        Raises:
            ConfigError: No episode has been reset.
        """
        if self._goal is None:
            if self._goal_spec is None:
                raise ConfigError("goal_image: no episode is active (call reset(episode) first)")
            pose, intr = self._goal_spec
            sc = self.config.sensor
            rgb, _, _ = self.renderer.render(
                pose, intr, mipmap=sc.mipmap, supersample=sc.supersample
            )
            gc = self._goal_camera
            # The goal camera's own exposure, white balance, tone curve and JPEG
            # compression (task settings).
            rgb = apply_exposure_white_balance(rgb, gc.exposure_ev, gc.white_balance_rgb)
            rgb = apply_tone_gamma(rgb, gc.gamma)
            if gc.jpeg_quality is not None:
                rgb = jpeg_round_trip(rgb, gc.jpeg_quality)
            self._goal = GoalImage(rgb, intr, pose)
        return self._goal

    def step(self, action: AgentAction) -> Observation:
        """Apply one action (see :class:`~anyimagenav.actions.DiscreteAction`, :class:`MoveBy`).

        Raises:
            ConfigError: Unknown action, or the simulator was never reset.
        """
        act = check_action(action)
        if self.config.noise.actuation is not None:
            return self._noisy_step(act, self.config.noise.actuation)
        st = self.state
        cfg = self.config
        collided = False
        yaw, pitch = st.yaw_rad, st.pitch_rad
        forward = 0.0
        if isinstance(act, MoveBy):
            yaw, forward = resolve_move_by(act, yaw, cfg)
        elif act is DiscreteAction.STOP:
            self._stopped = True
        elif act is DiscreteAction.MOVE_FORWARD:
            forward = cfg.forward_step_m
        elif act is DiscreteAction.TURN_LEFT:
            yaw += math.radians(cfg.turn_deg)
        elif act is DiscreteAction.TURN_RIGHT:
            yaw -= math.radians(cfg.turn_deg)
        elif act is DiscreteAction.LOOK_UP:
            pitch = min(math.radians(cfg.max_pitch_deg), pitch + math.radians(cfg.look_deg))
        elif act is DiscreteAction.LOOK_DOWN:
            pitch = max(-math.radians(cfg.max_pitch_deg), pitch - math.radians(cfg.look_deg))
        yaw = (yaw + math.pi) % (2 * math.pi) - math.pi
        pos = np.array(st.position_xyz)
        if forward != 0.0:
            delta = forward * np.array([math.cos(yaw), math.sin(yaw)])
            new_xy, collided = move_body(
                self.navigability, pos[:2], delta, allow_sliding=cfg.allow_sliding
            )
            z = float(self.navigability.floor_at(new_xy[None, :])[0])
            pos = np.array([new_xy[0], new_xy[1], z if math.isfinite(z) else pos[2]])
        self._state = AgentState(
            (float(pos[0]), float(pos[1]), float(pos[2])), float(yaw), float(pitch)
        )
        self._step += 1
        return self._observe(collided, self._after_motion(st))

    def _after_motion(self, before: AgentState) -> tuple[float, float, float]:
        """The step's true motion, fed to the odometry: ``(dyaw, dpitch, distance)``."""
        now = self.state
        d = np.array(now.position_xyz[:2]) - np.array(before.position_xyz[:2])
        c, s = math.cos(before.yaw_rad), math.sin(before.yaw_rad)
        fwd, left = float(c * d[0] + s * d[1]), float(-s * d[0] + c * d[1])
        dyaw = (now.yaw_rad - before.yaw_rad + math.pi) % (2 * math.pi) - math.pi
        if self._odometry is not None:
            self._odometry.update(fwd, left, dyaw)
        return dyaw, now.pitch_rad - before.pitch_rad, math.hypot(fwd, left)

    def _noisy_step(self, act: AgentAction, noise: ActuationNoiseConfig) -> Observation:
        """:meth:`step` with actuation noise (:mod:`anyimagenav.sim.motion_noise`)."""
        st = self.state
        cfg = self.config
        rng = self._act_rng
        pitch = st.pitch_rad
        motion = BodyMotion()
        if isinstance(act, MoveBy):
            new_yaw, forward = resolve_move_by(act, st.yaw_rad, cfg)
            motion = sample_move_by(rng, noise, forward, new_yaw - st.yaw_rad)
        elif act is DiscreteAction.STOP:
            self._stopped = True
        elif act is DiscreteAction.MOVE_FORWARD:
            motion = sample_discrete_motion(rng, noise, forward_m=cfg.forward_step_m)
        elif act is DiscreteAction.TURN_LEFT:
            motion = sample_discrete_motion(rng, noise, turn_rad=math.radians(cfg.turn_deg))
        elif act is DiscreteAction.TURN_RIGHT:
            motion = sample_discrete_motion(rng, noise, turn_rad=-math.radians(cfg.turn_deg))
        elif act is DiscreteAction.LOOK_UP:
            pitch = min(math.radians(cfg.max_pitch_deg), pitch + math.radians(cfg.look_deg))
        elif act is DiscreteAction.LOOK_DOWN:
            pitch = max(-math.radians(cfg.max_pitch_deg), pitch - math.radians(cfg.look_deg))
        yaw = st.yaw_rad + motion.turn_first_rad
        pos = np.array(st.position_xyz)
        collided = False
        if motion.along_m != 0.0 or motion.left_m != 0.0:
            c, s = math.cos(yaw), math.sin(yaw)
            delta = np.array(
                [motion.along_m * c - motion.left_m * s, motion.along_m * s + motion.left_m * c]
            )
            new_xy, collided = move_body(
                self.navigability, pos[:2], delta, allow_sliding=cfg.allow_sliding
            )
            z = float(self.navigability.floor_at(new_xy[None, :])[0])
            pos = np.array([new_xy[0], new_xy[1], z if math.isfinite(z) else pos[2]])
        yaw = (yaw + motion.turn_rad + math.pi) % (2 * math.pi) - math.pi
        self._state = AgentState(
            (float(pos[0]), float(pos[1]), float(pos[2])), float(yaw), float(pitch)
        )
        self._step += 1
        return self._observe(collided, self._after_motion(st))

    def close(self) -> None:
        """Release nothing (present for protocol symmetry with Habitat)."""
