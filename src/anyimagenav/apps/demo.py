"""``anyimagenav demo``: one episode, start to finish, as a video, a map and metrics.

Generates a procedural apartment and one ImageNav episode in it, runs the
reference agent with the weight-free default backends, and writes:

- ``DIR/episode.mp4`` (``.gif`` without a video codec): per step the camera, the
  goal photo, the BEV map (explored area, obstacles, relevance, frontiers, the
  path, the goal estimate against the ground truth) and the agent's state,
- ``DIR/bev.png``: the final map,
- ``DIR/metrics.json``: the episode's metrics, failure label and counts.
"""

from __future__ import annotations

import math
import os
import time
from pathlib import Path
from typing import Any

import numpy as np

from anyimagenav.agent import AnyImageNavAgent, action_to_str
from anyimagenav.apps.agent_runner import build_configs
from anyimagenav.errors import ConfigError
from anyimagenav.eval.episode import run_episode
from anyimagenav.eval.harness import write_json_atomic
from anyimagenav.eval.presets import resolve_config
from anyimagenav.geometry import yaw_of
from anyimagenav.sim import MeshSimulator, ProceduralScene, TaskSettings, generate_episodes
from anyimagenav.sim.render import save_png as save_sim_png
from anyimagenav.sim.render import topdown_image
from anyimagenav.types import Observation
from anyimagenav.viz.bev import render_bev
from anyimagenav.viz.canvas import save_png
from anyimagenav.viz.frames import agent_bev_layers, compose_frame, state_lines
from anyimagenav.viz.recorder import RecordingSimulator
from anyimagenav.viz.video import VideoSink

__all__ = ["run_demo"]


def _finite(v: Any) -> Any:
    # JSON has no NaN: an unknown value is null.
    return None if isinstance(v, float) and not math.isfinite(v) else v


def run_demo(
    out_dir: str | os.PathLike[str] = "demo",
    *,
    seed: int = 3,
    difficulty: str = "easy",
    action_space: str = "continuous",
    resolution: tuple[int, int] = (256, 256),
    max_steps: int = 300,
    config: str | None = "weightfree",
    video: bool = True,
    fps: int = 8,
    panel_px: int = 240,
) -> dict[str, Any]:
    """Run the demo episode and write its pictures.

    Args:
        out_dir: Output directory (created; existing demo files are replaced).
        seed: Scene and episode seed.
        difficulty: ``"easy"``, ``"medium"`` or ``"hard"``.
        action_space: ``"continuous"`` or ``"discrete"``.
        resolution: Camera ``(width, height)``.
        max_steps: Step budget.
        config: A run-configuration preset name or JSON file (see
            :func:`anyimagenav.eval.presets.resolve_config`); ``"weightfree"`` is what
            docs/results.md measures with the default backends.
        video: Write the video (the slowest part).
        fps: Video frame rate.
        panel_px: Height of each picture panel in the video.

    Returns:
        ``{"metrics": {...}, "paths": {...}, "paragraph": str}``.

    Raises:
        ConfigError: Bad arguments.
    """
    if difficulty not in ("easy", "medium", "hard"):
        raise ConfigError(f"difficulty must be easy, medium or hard, got {difficulty!r}")
    t0 = time.perf_counter()
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    settings = {
        "task": "imagenav",
        "action_space": action_space,
        "sensor": {"width": int(resolution[0]), "height": int(resolution[1])},
        "max_steps": int(max_steps),
    }
    run_config = resolve_config(config)
    agent_cfg, sim_cfg, task = build_configs({**run_config, "task": settings})
    scene = ProceduralScene(seed)
    ts = TaskSettings(task="imagenav", success_distance_m=1.0, max_steps=int(max_steps))
    (episode,) = generate_episodes(
        scene, "imagenav", 1, seed=seed, difficulties=[difficulty], sim_config=sim_cfg, settings=ts
    )
    sim = MeshSimulator(scene, sim_cfg)
    agent = AnyImageNavAgent(agent_cfg)
    sink = VideoSink(out / "episode", fps=fps) if video else None

    def frame(obs: Observation, action_text: str) -> None:
        if sink is None:
            return
        goal = sim.goal_image()
        layers = agent_bev_layers(
            agent,
            agent_world_from_cam=obs.world_from_cam,
            goal_world_from_cam=goal.world_from_cam_gt,
            path_xy=recording.trajectory_xy,
        )
        lines = state_lines(agent, action_text, goal.world_from_cam_gt)
        sink.add(compose_frame(obs, goal.rgb, layers, lines, panel_px=panel_px))

    recording = RecordingSimulator(sim, lambda obs, action: frame(obs, action_to_str(action)))
    result = run_episode(
        recording, episode, agent, success_distance_m=float(task["success_distance_m"]),
        max_steps=int(max_steps),
    )  # fmt: skip
    goal = sim.goal_image()
    last = recording.last_observation
    if last is not None:
        frame(last, "STOP" if result.stopped else "(budget)")
    video_path = sink.close() if sink is not None else None
    layers = agent_bev_layers(
        agent,
        agent_world_from_cam=sim.agent_world_from_cam(),
        goal_world_from_cam=goal.world_from_cam_gt,
        path_xy=recording.trajectory_xy,
    )
    bev_path = out / "bev.png"
    if layers is not None:
        save_png(
            bev_path, render_bev(layers, size_px=480, title=f"final map, {result.steps} steps")
        )
    # Ground truth (the simulator's navigable area, the driven path, start and goal
    # camera) beside the agent's own map in bev.png.
    final = sim.agent_world_from_cam()
    topdown_path = out / "scene_topdown.png"
    save_sim_png(
        topdown_path,
        topdown_image(
            sim.navigability,
            path_xy=np.asarray(recording.trajectory_xy, dtype=float).reshape(-1, 2),
            start_xy=np.asarray(episode.start_xyz, dtype=float)[:2],
            goal_xy=goal.world_from_cam_gt[:2, 3],
            goal_yaw_rad=yaw_of(goal.world_from_cam_gt),
            agent_xy=final[:2, 3],
            agent_yaw_rad=yaw_of(final),
        ),
    )
    rec = result.to_record()
    metrics = {
        "episode_id": result.episode_id,
        "difficulty": result.difficulty,
        "action_space": action_space,
        **{k: _finite(v) for k, v in rec["metrics"].items()},
        "geodesic_distance_m": _finite(result.geodesic_distance_m),
        "failure": result.failure,
        "geometry_calls": result.geometry_calls,
        "steps": result.steps,
        "stop_reason": rec["stop_reason"],
        "wall_time_s": round(time.perf_counter() - t0, 3),
    }
    write_json_atomic(out / "metrics.json", metrics)
    paths = {
        "video": None if video_path is None else str(video_path),
        "bev": str(bev_path) if layers is not None else None,
        "metrics": str(out / "metrics.json"),
        "scene_topdown": str(topdown_path),
    }
    outcome = (
        f"success: it stopped {result.eps_pos_m:.2f} m and {result.eps_head_deg:.1f} deg from the "
        f"goal camera (SPL {result.spl:.2f})"
        if result.success
        else f"no success ({result.failure or 'unknown'}): it ended {result.eps_pos_m:.2f} m and "
        f"{result.eps_head_deg:.1f} deg from the goal camera"
    )
    est = (
        f"its goal estimate was {result.estimate_error_m:.2f} m from the truth; "
        if result.estimate_error_m is not None
        else "it never localized the goal; "
    )
    paragraph = (
        f"AnyImageNav demo: {'an' if difficulty == 'easy' else 'a'} {difficulty} ImageNav episode in procedural apartment {seed} "
        f"({result.geodesic_distance_m:.1f} m geodesic from start to goal), "
        f"{resolution[0]}x{resolution[1]} RGB-D, {action_space} actions, weight-free "
        f"backends. The agent took {result.steps} steps and called the geometry backend "
        f"{result.geometry_calls} times; {est}{outcome}. "
        f"Wrote {paths['video'] or '(no video)'}, {paths['bev']}, {paths['scene_topdown']} "
        f"and {paths['metrics']} "
        f"in {time.perf_counter() - t0:.0f} s."
    )
    return {"metrics": metrics, "paths": paths, "paragraph": paragraph}
