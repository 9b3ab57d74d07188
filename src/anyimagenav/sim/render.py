"""Pictures of scenes and frames, saved as PNG with OpenCV (no matplotlib).

- :func:`topdown_image`: the navigable area (light), obstacles in the body band
  (dark), off-floor space (black), with an optional path, start and goal
  (heading arrow). North (world +Y) is up and east (+X) right.
- :func:`depth_to_color`: a z-depth image as a colour map (invalid pixels black).
- :func:`save_png`, :func:`save_observation`: write images (RGB in, PNG out).
"""

from __future__ import annotations

import math
import os
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike, NDArray

from anyimagenav._optional import require
from anyimagenav._validate import as_array, check_image
from anyimagenav.errors import ConfigError
from anyimagenav.mapping.topdown import PALETTE, TopDownView, draw_axes
from anyimagenav.sim.base import AgentBodyConfig
from anyimagenav.sim.navigability import Navigability, navigability_for
from anyimagenav.sim.scene import Scene
from anyimagenav.types import Observation

__all__ = [
    "depth_to_color",
    "save_observation",
    "save_png",
    "save_scene_pictures",
    "topdown_image",
]

_FREE = PALETTE["free"]
_BLOCKED = PALETTE["obstacle"]
_OUTSIDE = PALETTE["outside"]


def topdown_image(
    scene_or_nav: Scene | Navigability,
    *,
    path_xy: ArrayLike | None = None,
    start_xy: ArrayLike | None = None,
    goal_xy: ArrayLike | None = None,
    goal_yaw_rad: float | None = None,
    agent_xy: ArrayLike | None = None,
    agent_yaw_rad: float | None = None,
    px_per_cell: int = 2,
) -> NDArray[np.uint8]:
    """A top-down RGB picture of the navigable area with optional overlays.

    Args:
        scene_or_nav: A scene (its default-body navigability is used) or a navigability grid.
        path_xy: (N, 2) world points drawn as a polyline.
        start_xy: (2,) start point (green).
        goal_xy: (2,) goal point (red), with a heading arrow if ``goal_yaw_rad`` is given.
        goal_yaw_rad: Goal heading.
        agent_xy: (2,) current agent position (blue), with ``agent_yaw_rad``.
        agent_yaw_rad: Agent heading.
        px_per_cell: Pixels per grid cell (2 = 2.5 cm per pixel at 5 cm cells).

    Returns:
        (H, W, 3) uint8 RGB drawn north up (x right, y up; row 0 = the grid's maximum
        y), with axes and a scale bar; colours from
        :data:`anyimagenav.mapping.topdown.PALETTE` (start green, goal red, agent blue).
    """
    cv2 = require("cv2", extra="core", purpose="top-down pictures")
    if not isinstance(px_per_cell, int) or not 1 <= px_per_cell <= 16:
        raise ConfigError(f"px_per_cell must be an integer in [1, 16], got {px_per_cell!r}")
    nav = (
        scene_or_nav
        if isinstance(scene_or_nav, Navigability)
        else navigability_for(scene_or_nav, AgentBodyConfig())
    )
    rows, cols = nav.spec.shape
    img = np.empty((rows, cols, 3), dtype=np.uint8)
    img[:] = _OUTSIDE
    img[np.isfinite(nav.floor_height)] = _BLOCKED
    img[nav.navigable] = _FREE
    view = TopDownView(nav.spec, px_per_cell)
    img = view.image_from_grid(img)
    s = px_per_cell
    radius = max(2, round(0.15 * view.px_per_m))
    if path_xy is not None:
        pts = as_array("path_xy", path_xy, (None, 2))
        if pts.shape[0] >= 2:
            poly = np.floor(view.world_to_px(pts)).astype(np.int32)
            cv2.polylines(img, [poly], False, PALETTE["path"], max(1, s), cv2.LINE_AA)
    for name, xy, yaw, color in (
        ("start_xy", start_xy, None, PALETTE["start"]),
        ("goal_xy", goal_xy, goal_yaw_rad, PALETTE["goal"]),
        ("agent_xy", agent_xy, agent_yaw_rad, PALETTE["agent"]),
    ):
        if xy is None:
            continue
        p = as_array(name, xy, (2,))
        centre = view.world_to_pixel(p)
        cv2.circle(img, centre, radius, color, -1, cv2.LINE_AA)
        if yaw is not None and math.isfinite(yaw):
            tip = view.world_to_pixel(p + 0.5 * np.array([math.cos(yaw), math.sin(yaw)]))
            cv2.arrowedLine(img, centre, tip, color, max(1, s), cv2.LINE_AA, tipLength=0.3)
    draw_axes(img, view.px_per_m)
    out: NDArray[np.uint8] = img
    return out


def depth_to_color(depth_m: NDArray[np.floating], max_m: float | None = None) -> NDArray[np.uint8]:
    """(H, W) z-depth -> (H, W, 3) RGB colour map (near = bright); 0 / invalid -> black."""
    cv2 = require("cv2", extra="core", purpose="depth pictures")
    d = np.asarray(check_image("depth_m", depth_m, channels=None), dtype=np.float32)
    valid = np.isfinite(d) & (d > 0)
    top = float(max_m) if max_m is not None else (float(d[valid].max()) if valid.any() else 1.0)
    if not top > 0:
        raise ConfigError(f"max_m must be > 0, got {max_m}")
    scaled = np.zeros(d.shape, dtype=np.uint8)
    scaled[valid] = np.clip(255.0 * (1.0 - d[valid] / top), 0, 255).astype(np.uint8)
    color = cv2.applyColorMap(scaled, cv2.COLORMAP_INFERNO)[..., ::-1]
    color[~valid] = 0
    return np.ascontiguousarray(color)


def save_png(path: str | os.PathLike[str], image: NDArray[np.generic]) -> Path:
    """Write an (H, W, 3) RGB uint8 image, an (H, W) uint8 or uint16 image, as PNG.

    Raises:
        ConfigError: Not a PNG path or the image could not be written.
    """
    cv2 = require("cv2", extra="core", purpose="writing PNG files")
    p = Path(path)
    if p.suffix.lower() != ".png":
        raise ConfigError(f"save_png: path must end in .png, got {p}")
    img = np.asarray(image)
    if img.ndim == 3:
        check_image("image", img, channels=3, dtype=np.uint8)
        img = img[..., ::-1]
    elif img.ndim != 2 or img.dtype not in (np.uint8, np.uint16):
        raise ConfigError(
            f"save_png: expected (H, W, 3) uint8 or (H, W) uint8/uint16, got {img.shape} {img.dtype}"
        )
    p.parent.mkdir(parents=True, exist_ok=True)
    if not cv2.imwrite(str(p), np.ascontiguousarray(img)):
        raise ConfigError(f"save_png: OpenCV could not write {p}")
    return p


def save_observation(
    prefix: str | os.PathLike[str], obs: Observation, max_depth_m: float | None = None
) -> list[Path]:
    """Write ``<prefix>_rgb.png``, ``<prefix>_depth.png`` (colour map) and
    ``<prefix>_depth_mm.png`` (16-bit millimetres, 0 = invalid)."""
    base = str(prefix)
    mm = np.clip(np.round(obs.depth_m * 1000.0), 0, 65535).astype(np.uint16)
    return [
        save_png(base + "_rgb.png", obs.rgb),
        save_png(base + "_depth.png", depth_to_color(obs.depth_m, max_depth_m)),
        save_png(base + "_depth_mm.png", mm),
    ]


def save_scene_pictures(
    out_dir: str | os.PathLike[str],
    seed: int = 0,
    *,
    width: int = 256,
    height: int = 256,
    task: str = "imagenav",
) -> dict[str, Path]:
    """Generate a procedural scene and one episode, and save its pictures.

    Writes ``goal.png``, ``frame_rgb.png``, ``frame_depth.png``,
    ``frame_depth_mm.png`` and ``topdown.png`` (navigable area, the shortest
    path, start and goal with its heading) into ``out_dir``.

    Returns:
        Name -> path of every file written.
    """
    from anyimagenav.sim.base import SensorConfig, SimConfig
    from anyimagenav.sim.episode_gen import generate_episodes
    from anyimagenav.sim.mesh_sim import MeshSimulator
    from anyimagenav.sim.procedural import ProceduralScene

    out = Path(out_dir)
    scene = ProceduralScene(seed)
    cfg = SimConfig(sensor=SensorConfig(width=width, height=height))
    (ep,) = generate_episodes(scene, task, 1, seed=seed, sim_config=cfg, difficulties=("medium",))
    sim = MeshSimulator(scene, cfg)
    obs = sim.reset(ep)
    nav = sim.navigability
    path = nav.shortest_path(ep.start_xyz[:2], ep.goal_xyz[:2])
    files = {"goal": save_png(out / "goal.png", sim.goal_image().rgb)}
    rgb, depth, mm = save_observation(out / "frame", obs, max_depth_m=cfg.sensor.depth_max_m)
    files.update(frame_rgb=rgb, frame_depth=depth, frame_depth_mm=mm)
    top = topdown_image(
        nav,
        path_xy=path,
        start_xy=ep.start_xyz[:2],
        goal_xy=ep.goal_xyz[:2],
        goal_yaw_rad=ep.goal_yaw_rad,
        agent_xy=ep.start_xyz[:2],
        agent_yaw_rad=ep.start_yaw_rad,
    )
    files["topdown"] = save_png(out / "topdown.png", top)
    return files
