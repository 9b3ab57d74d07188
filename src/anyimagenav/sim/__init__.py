"""Simulators: the :class:`Simulator` protocol, the built-in CPU mesh simulator,
procedural scenes, navigability, episodes, and the optional Habitat and Gymnasium adapters.

Example (runs on any CPU; ~1 s to build the scene)::

    from anyimagenav.sim import (
        DiscreteAction, MeshSimulator, NoiseConfig, ProceduralScene, SimConfig,
        generate_episodes,
    )
    scene = ProceduralScene(seed=0)                # or load_scene("apartment.glb")
    episodes = generate_episodes(scene, "imagenav", count=3, seed=0)
    sim = MeshSimulator(scene, SimConfig())        # 256 x 256, hfov 90, camera at 0.88 m
    obs = sim.reset(episodes[0])                   # Observation(rgb, depth_m, world_from_cam, ...)
    goal = sim.goal_image()                        # GoalImage(rgb, intrinsics, world_from_cam_gt)
    obs = sim.step(DiscreteAction.MOVE_FORWARD)    # obs.collided per Habitat's rule
    noisy = SimConfig(noise=NoiseConfig.preset("standard"))  # habitat-like sensor/motion noise

Importing this package loads no heavy dependency (open3d, cv2, skfmm are
imported when a simulator, scene or grid is built). Processes that do
matrix-heavy numpy work between frames should call ``set_blas_threads(1)``
(see :mod:`anyimagenav.sim.threads`).
"""

from anyimagenav.actions import DiscreteAction, MoveBy
from anyimagenav.sim.base import (
    AgentBodyConfig,
    AgentState,
    GoalImage,
    SensorConfig,
    SimConfig,
    Simulator,
    camera_world_from_cam,
    check_action,
    resolve_move_by,
)
from anyimagenav.sim.episode import (
    DIFFICULTY_RANGES_M,
    Episode,
    GoalCameraConfig,
    ImageNavEpisode,
    InstanceImageNavEpisode,
    TaskSettings,
    difficulty_of,
    make_episode,
)
from anyimagenav.sim.episode_file import (
    EPISODE_SCHEMA,
    episode_from_dict,
    episode_to_dict,
    load_episodes,
    save_episodes,
)
from anyimagenav.sim.episode_gen import generate_episodes
from anyimagenav.sim.glb_export import export_glb
from anyimagenav.sim.goal_photo import (
    DEFAULT_GOAL_HFOV_DEG,
    goal_photo_intrinsics,
    load_goal_photo,
)
from anyimagenav.sim.habitat_episodes import habitat_imagenav_goal_yaw, read_habitat_episodes
from anyimagenav.sim.mesh_builder import MeshBuilder
from anyimagenav.sim.mesh_sim import MeshSimulator, move_body
from anyimagenav.sim.motion_noise import Odometry, sample_discrete_motion, sample_move_by
from anyimagenav.sim.navigability import Navigability, detect_floor_z, navigability_for
from anyimagenav.sim.noise import (
    LOCOBOT_NOISE_MODELS,
    NOISE_LEVELS,
    ActuationNoiseConfig,
    DepthNoiseConfig,
    NoiseConfig,
    OdometryNoiseConfig,
    RgbNoiseConfig,
    noise_config_from,
    noise_rng,
)
from anyimagenav.sim.procedural import ProceduralScene, ProceduralSceneConfig
from anyimagenav.sim.raycast import RaycastRenderer
from anyimagenav.sim.scene import Scene, SceneObject, SceneRef
from anyimagenav.sim.scene_io import (
    SUPPORTED_SUFFIXES,
    load_scene,
    scene_cache_dir,
    scene_from_ref,
)
from anyimagenav.sim.sensor_noise import (
    RgbNoise,
    apply_depth_noise,
    apply_exposure_white_balance,
    apply_tone_gamma,
    jpeg_round_trip,
    motion_blur,
)
from anyimagenav.sim.threads import blas_threads, limited_blas_threads, set_blas_threads

__all__ = [
    "DEFAULT_GOAL_HFOV_DEG",
    "DIFFICULTY_RANGES_M",
    "EPISODE_SCHEMA",
    "LOCOBOT_NOISE_MODELS",
    "NOISE_LEVELS",
    "SUPPORTED_SUFFIXES",
    "ActuationNoiseConfig",
    "AgentBodyConfig",
    "AgentState",
    "DepthNoiseConfig",
    "DiscreteAction",
    "Episode",
    "GoalCameraConfig",
    "GoalImage",
    "ImageNavEpisode",
    "InstanceImageNavEpisode",
    "MeshBuilder",
    "MeshSimulator",
    "MoveBy",
    "Navigability",
    "NoiseConfig",
    "Odometry",
    "OdometryNoiseConfig",
    "ProceduralScene",
    "ProceduralSceneConfig",
    "RaycastRenderer",
    "RgbNoise",
    "RgbNoiseConfig",
    "Scene",
    "SceneObject",
    "SceneRef",
    "SensorConfig",
    "SimConfig",
    "Simulator",
    "TaskSettings",
    "apply_depth_noise",
    "apply_exposure_white_balance",
    "apply_tone_gamma",
    "blas_threads",
    "camera_world_from_cam",
    "check_action",
    "detect_floor_z",
    "difficulty_of",
    "episode_from_dict",
    "episode_to_dict",
    "export_glb",
    "generate_episodes",
    "goal_photo_intrinsics",
    "habitat_imagenav_goal_yaw",
    "jpeg_round_trip",
    "limited_blas_threads",
    "load_episodes",
    "load_goal_photo",
    "load_scene",
    "make_episode",
    "motion_blur",
    "move_body",
    "navigability_for",
    "noise_config_from",
    "noise_rng",
    "read_habitat_episodes",
    "resolve_move_by",
    "sample_discrete_motion",
    "sample_move_by",
    "save_episodes",
    "scene_cache_dir",
    "scene_from_ref",
    "set_blas_threads",
]
