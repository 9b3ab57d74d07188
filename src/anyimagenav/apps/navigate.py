"""``anyimagenav navigate``: the reference agent on your own scan and goal photo.

A mesh file (``.glb``, ``.gltf``, ``.obj``, ``.ply``), a goal photo (any image
file; with its intrinsics, a field of view, or neither) and a start pose go in;
the episode comes out in ``DIR``, with the same pictures as ``anyimagenav demo``:

- ``DIR/episode.mp4`` (``.gif`` without a video codec): per step the camera, the
  goal photo, the agent's BEV map and its state,
- ``DIR/bev.png``: the agent's final map,
- ``DIR/scene_topdown.png``: the scan's navigable area with the driven path,
- ``DIR/metrics.json``: steps, path length, where the agent stopped, its goal
  estimate, and, when the goal photo's pose is given, the paper's metrics
  (success, SPL, position and heading error) exactly as ``anyimagenav eval``
  computes them.

Nothing is written next to the scan: the loaded mesh is cached in the per-user
cache directory (:func:`anyimagenav.sim.scene_cache_dir`).

Without intrinsics the agent is told none, and the weight-free geometry
backend searches the goal photo's field of view itself (its
``hfov_grid_deg``); give ``goal_hfov_deg`` to assume one instead (e.g.
:data:`~anyimagenav.sim.DEFAULT_GOAL_HFOV_DEG`, 79 deg).
"""

from __future__ import annotations

import math
import os
import time
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from anyimagenav.actions import DiscreteAction
from anyimagenav.errors import ConfigError, DegenerateInputError, ShapeError
from anyimagenav.types import CameraIntrinsics

__all__ = ["navigate", "navigate_cli"]


def _finite(v: Any) -> Any:
    # JSON has no NaN: an unknown value is null.
    return None if isinstance(v, float) and not math.isfinite(v) else v


def _goal_intrinsics(
    width: int,
    height: int,
    intrinsics: CameraIntrinsics | ArrayLike | None,
    hfov_deg: float | None,
) -> tuple[CameraIntrinsics, str]:
    """The photo's intrinsics and how they were found (``given``, ``hfov``, ``unknown``)."""
    from anyimagenav.sim import goal_photo_intrinsics

    if intrinsics is not None and hfov_deg is not None:
        raise ConfigError("goal_intrinsics and goal_hfov_deg: give one, not both")
    if isinstance(intrinsics, CameraIntrinsics):
        return intrinsics, "given"
    if intrinsics is not None:
        return goal_photo_intrinsics(width, height, K=intrinsics), "given"
    if hfov_deg is not None:
        return goal_photo_intrinsics(width, height, hfov_deg=hfov_deg, field="goal_hfov_deg"), (
            "hfov"
        )
    return goal_photo_intrinsics(width, height), "unknown"


class _Pictures:
    """The demo's pictures of one episode: video frames while it runs, maps at the end."""

    def __init__(
        self,
        out: Path,
        recording: Any,
        agent: Any,
        goal_rgb: NDArray[np.uint8],
        goal_world_from_cam: NDArray[np.float64] | None,
        *,
        video: bool,
        fps: int,
        panel_px: int,
    ) -> None:
        from anyimagenav.viz.video import VideoSink

        self.out, self.recording, self.agent, self.goal_rgb = out, recording, agent, goal_rgb
        self.goal_pose = goal_world_from_cam
        self.panel_px = panel_px
        self.sink = VideoSink(out / "episode", fps=fps) if video else None

    def frame(self, obs: Any, action_text: str) -> None:
        from anyimagenav.viz.frames import agent_bev_layers, compose_frame, state_lines

        if self.sink is None:
            return
        layers = agent_bev_layers(
            self.agent,
            agent_world_from_cam=obs.world_from_cam,
            goal_world_from_cam=self.goal_pose,
            path_xy=self.recording.trajectory_xy,
        )
        lines = state_lines(self.agent, action_text, self.goal_pose)
        self.sink.add(compose_frame(obs, self.goal_rgb, layers, lines, panel_px=self.panel_px))

    def finish(
        self, nav: Any, start_xy: NDArray[np.float64], final: NDArray[np.float64], steps: int
    ) -> dict[str, str | None]:
        from anyimagenav.geometry import yaw_of
        from anyimagenav.sim.render import save_png as save_sim_png
        from anyimagenav.sim.render import topdown_image
        from anyimagenav.viz.bev import render_bev
        from anyimagenav.viz.canvas import save_png
        from anyimagenav.viz.frames import agent_bev_layers

        video_path = self.sink.close() if self.sink is not None else None
        layers = agent_bev_layers(
            self.agent,
            agent_world_from_cam=final,
            goal_world_from_cam=self.goal_pose,
            path_xy=self.recording.trajectory_xy,
        )
        bev_path = self.out / "bev.png"
        if layers is not None:
            save_png(bev_path, render_bev(layers, size_px=480, title=f"final map, {steps} steps"))
        topdown_path = self.out / "scene_topdown.png"
        g = self.goal_pose
        save_sim_png(
            topdown_path,
            topdown_image(
                nav,
                path_xy=np.asarray(self.recording.trajectory_xy, dtype=float).reshape(-1, 2),
                start_xy=start_xy,
                goal_xy=None if g is None else g[:2, 3],
                goal_yaw_rad=None if g is None else yaw_of(g),
                agent_xy=final[:2, 3],
                agent_yaw_rad=yaw_of(final),
            ),
        )
        return {
            "video": None if video_path is None else str(video_path),
            "bev": str(bev_path) if layers is not None else None,
            "scene_topdown": str(topdown_path),
            "metrics": str(self.out / "metrics.json"),
        }


def navigate(
    scene: str | os.PathLike[str],
    goal: str | os.PathLike[str],
    start_xy: ArrayLike,
    start_yaw_rad: float,
    out_dir: str | os.PathLike[str],
    *,
    goal_intrinsics: CameraIntrinsics | ArrayLike | None = None,
    goal_hfov_deg: float | None = None,
    goal_world_from_cam: ArrayLike | None = None,
    up_axis: str = "z",
    floor_z: float | None = None,
    cache_dir: str | os.PathLike[str] | None = None,
    resolution: tuple[int, int] = (256, 256),
    hfov_deg: float = 90.0,
    camera_height_m: float = 0.88,
    action_space: str = "continuous",
    max_steps: int = 300,
    success_distance_m: float = 1.0,
    config: str | None = "weightfree",
    video: bool = True,
    fps: int = 8,
    panel_px: int = 240,
) -> dict[str, Any]:
    """Run the reference agent from ``start`` toward the photo ``goal`` in the mesh ``scene``.

    Args:
        scene: Mesh file (``.glb``, ``.gltf``, ``.obj``, ``.ply``), Z-up unless ``up_axis="y"``.
        goal: Goal photo file (PNG, JPEG, ...).
        start_xy: (2,) start floor point (world metres, ``docs/conventions.md``), or (3,)
            with its height on a multi-storey scan (default: the scan's floor).
        start_yaw_rad: Start heading, counter-clockwise from +X.
        out_dir: Output directory (created; earlier outputs there are replaced).
        goal_intrinsics: The photo's :class:`~anyimagenav.types.CameraIntrinsics` or its
            (3, 3) K matrix in pixels, when known.
        goal_hfov_deg: The photo's horizontal field of view instead of intrinsics.
            With neither, the agent is given no intrinsics (the backend estimates them).
        goal_world_from_cam: (4, 4) pose of the camera that took the photo, when known:
            the episode is then scored (success, SPL, errors); else only driven.
        up_axis: ``"z"`` (HM3D / Gibson / MP3D as stored) or ``"y"`` (glTF's own convention).
        floor_z: The scan's floor height (detected when None).
        cache_dir: Where to cache the loaded mesh (default: the per-user cache directory).
        resolution: The agent camera's ``(width, height)``.
        hfov_deg: The agent camera's horizontal field of view.
        camera_height_m: The agent camera's height above the floor.
        action_space: ``"continuous"`` (``MoveBy``) or ``"discrete"``.
        max_steps: Step budget.
        success_distance_m: Success radius (scored episodes only).
        config: A run-configuration preset name or JSON file
            (:func:`anyimagenav.eval.presets.resolve_config`).
        video: Write the video.
        fps: Video frame rate.
        panel_px: Height of each picture panel in the video.

    Returns:
        ``{"metrics": {...}, "paths": {...}, "paragraph": str}``.

    Raises:
        FileNotFoundError: No such scene file.
        ConfigError: Unreadable goal photo, inconsistent goal intrinsics, bad options.
        ShapeError: Intrinsics of another size than the photo, a K that is not (3, 3),
            a start or pose of the wrong shape.
        DegenerateInputError: The start (or the given goal) is not navigable in the scan,
            or the goal is unreachable from the start.
    """
    from anyimagenav.agent import AnyImageNavAgent, action_to_str
    from anyimagenav.apps.agent_runner import build_configs
    from anyimagenav.eval import run_episode
    from anyimagenav.eval.harness import write_json_atomic
    from anyimagenav.eval.presets import resolve_config
    from anyimagenav.geometry import yaw_of
    from anyimagenav.sim import (
        MeshSimulator,
        TaskSettings,
        difficulty_of,
        load_goal_photo,
        load_scene,
        make_episode,
    )
    from anyimagenav.viz.recorder import RecordingSimulator

    t0 = time.perf_counter()
    if action_space not in ("continuous", "discrete"):
        raise ConfigError(f"action_space must be continuous or discrete, got {action_space!r}")
    start = np.asarray(start_xy, dtype=np.float64).reshape(-1)
    if start.shape not in ((2,), (3,)) or not np.all(np.isfinite(start)):
        raise ConfigError(f"start_xy must be 2 or 3 finite numbers, got {start.tolist()}")
    if not math.isfinite(start_yaw_rad):
        raise ConfigError(f"start_yaw_rad must be finite, got {start_yaw_rad}")
    goal_path = Path(goal)
    rgb = load_goal_photo(goal_path, field="goal photo")
    intr, intr_source = _goal_intrinsics(rgb.shape[1], rgb.shape[0], goal_intrinsics, goal_hfov_deg)
    if (intr.width, intr.height) != (rgb.shape[1], rgb.shape[0]):
        raise ShapeError(
            f"goal_intrinsics of {str(goal_path)!r}",
            f"the photo's size {rgb.shape[1]}x{rgb.shape[0]}",
            f"{intr.width}x{intr.height}",
        )
    pose = None
    if goal_world_from_cam is not None:
        from anyimagenav._validate import as_pose

        pose = as_pose("goal_world_from_cam", goal_world_from_cam)

    settings = {
        "task": "imagenav",
        "action_space": action_space,
        "sensor": {
            "width": int(resolution[0]),
            "height": int(resolution[1]),
            "hfov_deg": float(hfov_deg),
            "height_m": float(camera_height_m),
        },
        "max_steps": int(max_steps),
        "success_distance_m": float(success_distance_m),
    }
    agent_cfg, sim_cfg, _ = build_configs({**resolve_config(config), "task": settings})
    mesh = load_scene(scene, up_axis=up_axis, floor_z=floor_z, cache_dir=cache_dir)
    start_xyz = np.array([start[0], start[1], start[2] if start.size == 3 else mesh.floor_z])
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    sim = MeshSimulator(mesh, sim_cfg)
    agent = AnyImageNavAgent(agent_cfg)
    recording = RecordingSimulator(
        sim, lambda obs, action: pictures.frame(obs, action_to_str(action))
    )
    pictures = _Pictures(
        out, recording, agent, rgb, pose, video=video, fps=int(fps), panel_px=int(panel_px)
    )
    known = intr_source != "unknown"
    metrics: dict[str, Any] = {
        "scene": str(scene),
        "goal_photo": str(goal_path),
        "goal_intrinsics": intr_source,
        "goal_hfov_deg": round(intr.hfov_deg, 3) if known else None,
        "action_space": action_space,
        "scored": pose is not None,
    }
    if pose is not None:
        episode = make_episode(
            start_xyz,
            float(start_yaw_rad),
            pose,
            intr,
            episode_id=goal_path.stem,
            goal_image_path=goal_path,
            settings=TaskSettings(
                task="imagenav",
                success_distance_m=float(success_distance_m),
                max_steps=int(max_steps),
            ),
            scene=mesh.ref,
        )
        result = run_episode(
            recording, episode, agent, success_distance_m=float(success_distance_m),
            max_steps=int(max_steps), give_goal_intrinsics=known,
        )  # fmt: skip
        steps, stopped, stop_reason = result.steps, result.stopped, result.stop_reason
        rec = result.to_record()
        metrics.update({k: _finite(v) for k, v in rec["metrics"].items()})
        metrics["geodesic_distance_m"] = _finite(result.geodesic_distance_m)
        metrics["difficulty"] = difficulty_of(result.geodesic_distance_m)
        metrics["failure"] = result.failure
    else:
        # Nothing to score against: place the agent and drive it until it stops.
        try:
            obs = sim.reset_to(start_xyz, float(start_yaw_rad))
        except DegenerateInputError as exc:
            raise DegenerateInputError(f"start: {exc}") from exc
        agent.reset(rgb, intr if known else None)
        recording.last_observation = obs
        recording.trajectory_xy.append(
            (float(obs.world_from_cam[0, 3]), float(obs.world_from_cam[1, 3]))
        )
        steps, stopped = 0, False
        while steps < int(max_steps):
            action = agent.act(obs)
            steps += 1
            if action is DiscreteAction.STOP:
                stopped = True
                break
            obs = recording.step(action)
        stop_reason = (
            str(agent.stop_reason)
            if stopped and agent.stop_reason is not None
            else "simulator step limit"
        )
        xy = np.asarray(recording.trajectory_xy, dtype=np.float64)
        metrics["path_length_m"] = float(np.sum(np.hypot(*np.diff(xy, axis=0).T)))
    final = sim.agent_world_from_cam()
    last = recording.last_observation
    if last is not None:
        pictures.frame(last, "STOP" if stopped else "(budget)")
    est = agent.estimate
    metrics.update(
        {
            "stopped": stopped,
            "steps": steps,
            "stop_reason": stop_reason,
            "geometry_calls": agent.geometry_calls,
            "final_xy_yaw_deg": [
                float(final[0, 3]),
                float(final[1, 3]),
                math.degrees(yaw_of(final)),
            ],
            "goal_estimate_xy_yaw_deg": None
            if est is None
            else [
                float(est.world_from_cam[0, 3]),
                float(est.world_from_cam[1, 3]),
                math.degrees(est.yaw_rad),
            ],
        }
    )
    paths = pictures.finish(sim.navigability, start_xyz[:2], final, steps)
    metrics["wall_time_s"] = round(time.perf_counter() - t0, 3)
    write_json_atomic(out / "metrics.json", metrics)
    return {"metrics": metrics, "paths": paths, "paragraph": _paragraph(metrics, paths)}


def _paragraph(m: dict[str, Any], paths: dict[str, str | None]) -> str:
    ended = m["final_xy_yaw_deg"]
    how = "stopped" if m["stopped"] else f"ran out of its {m['steps']}-step budget"
    est = m["goal_estimate_xy_yaw_deg"]
    est_txt = (
        "it never localized the goal"
        if est is None
        else f"it placed the goal camera at ({est[0]:.2f}, {est[1]:.2f}) m, {est[2]:.0f} deg"
    )
    score = ""
    if m["scored"]:
        score = (
            f" Against the given goal pose: {'success' if m['success'] else 'no success'}, "
            f"{m['eps_pos_m']:.2f} m and {m['eps_head_deg']:.1f} deg off, SPL {m['spl']:.2f}."
        )
    written = ", ".join(v for k, v in paths.items() if v is not None)
    return (
        f"anyimagenav navigate: in {m['scene']} toward {m['goal_photo']} "
        f"(goal intrinsics {m['goal_intrinsics']}), the agent {how} after {m['steps']} steps "
        f"at ({ended[0]:.2f}, {ended[1]:.2f}) m, {ended[2]:.0f} deg; {est_txt}; "
        f"{m['geometry_calls']} geometry calls.{score} Wrote {written} "
        f"in {m['wall_time_s']:.0f} s."
    )


def _numbers(text: str, counts: tuple[int, ...], *, name: str, form: str) -> list[float]:
    try:
        vals = [float(v) for v in text.split(",")]
    except ValueError:
        vals = []
    if len(vals) not in counts or not all(math.isfinite(v) for v in vals):
        raise ConfigError(f"{name}: expected {form}, got {text!r}")
    return vals


def navigate_cli(
    *,
    scene: str,
    goal: str,
    start: str,
    out: str,
    goal_pose: str | None = None,
    goal_hfov: float | None = None,
    goal_intrinsics: str | None = None,
    camera_height_m: float = 0.88,
    **options: Any,
) -> dict[str, Any]:
    """:func:`navigate` with the command line's text forms of the poses and intrinsics.

    Args:
        scene: Mesh file.
        goal: Goal photo file.
        start: ``"X,Y,YAW_DEG"`` or ``"X,Y,Z,YAW_DEG"`` (floor point, heading in degrees).
        out: Output directory.
        goal_pose: ``"X,Y,YAW_DEG"`` or ``"X,Y,Z,YAW_DEG"`` of the camera that took the
            photo (Z defaults to ``camera_height_m``; scoring is 2-D), or None.
        goal_hfov: The photo's horizontal field of view in degrees.
        goal_intrinsics: ``"FX,FY,CX,CY"`` in pixels (pixel centres at +0.5).
        camera_height_m: The agent camera's height.
        **options: The rest of :func:`navigate`'s keyword arguments.

    Returns:
        What :func:`navigate` returns.

    Raises:
        ConfigError: A malformed pose or intrinsics text (the message names the option).
    """
    from anyimagenav.sim import camera_world_from_cam

    form = "X,Y,YAW_DEG or X,Y,Z,YAW_DEG"
    s = _numbers(start, (3, 4), name="--start", form=form)
    pose = None
    if goal_pose is not None:
        g = _numbers(goal_pose, (3, 4), name="--goal-pose", form=form)
        z = g[2] if len(g) == 4 else camera_height_m
        pose = camera_world_from_cam([g[0], g[1], z], math.radians(g[-1]))
    k = None
    if goal_intrinsics is not None:
        fx, fy, cx, cy = _numbers(
            goal_intrinsics, (4,), name="--goal-intrinsics", form="FX,FY,CX,CY in pixels"
        )
        k = np.array([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]])
    return navigate(
        scene,
        goal,
        s[:-1],
        math.radians(s[-1]),
        out,
        goal_intrinsics=k,
        goal_hfov_deg=goal_hfov,
        goal_world_from_cam=pose,
        camera_height_m=camera_height_m,
        **options,
    )
