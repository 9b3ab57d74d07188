"""One video frame of an episode: camera, goal photo, BEV map and the agent's state.

The BEV layers come from the reference agent's public state (its occupancy map,
relevance map, trace and goal estimate); :func:`agent_bev_layers` reads them
defensively, so a user's agent with fewer attributes still gets a picture.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray

from anyimagenav.geometry.transforms import yaw_of
from anyimagenav.types import Observation
from anyimagenav.viz.bev import BevLayers, Pose2D, legend, render_bev
from anyimagenav.viz.canvas import cv2_module, put_text

__all__ = ["agent_bev_layers", "compose_frame", "state_lines"]


def _pose2d(world_from_cam: NDArray[np.float64]) -> Pose2D:
    return (float(world_from_cam[0, 3]), float(world_from_cam[1, 3]), float(yaw_of(world_from_cam)))


def agent_bev_layers(
    agent: Any,
    *,
    agent_world_from_cam: NDArray[np.float64] | None = None,
    goal_world_from_cam: NDArray[np.float64] | None = None,
    path_xy: Sequence[tuple[float, float]] | None = None,
    success_radius_m: float | None = 1.0,
) -> BevLayers | None:
    """BEV layers from an :class:`~anyimagenav.agent.AnyImageNavAgent`'s state.

    Returns:
        The layers, or None before the agent has a map.
    """
    occ = getattr(agent, "occupancy", None)
    if occ is None or not getattr(occ, "has_grid", False):
        return None
    spec = occ.spec
    explored = np.asarray(occ.explored, dtype=bool)
    obstacles = np.asarray(occ.obstacles, dtype=bool)
    relevance = None
    rel_map = getattr(agent, "relevance", None)
    if rel_map is not None and getattr(rel_map, "has_grid", False):
        try:
            relevance = np.asarray(rel_map.values_on(spec), dtype=np.float64)
        except Exception:  # a map on another grid: draw without relevance
            relevance = None
    frontiers = None
    try:
        from anyimagenav.mapping.frontiers import frontier_cells

        mask = frontier_cells(explored, np.asarray(occ.traversable, dtype=bool))
        rc = np.argwhere(mask)
        if len(rc):
            rc = rc[:: max(1, len(rc) // 400)]  # enough dots to see, few enough to draw
            frontiers = np.stack(
                [
                    spec.origin_xy_m[0] + (rc[:, 1] + 0.5) * spec.cell_m,
                    spec.origin_xy_m[1] + (rc[:, 0] + 0.5) * spec.cell_m,
                ],
                axis=1,
            )
    except Exception:  # frontiers are decoration here
        frontiers = None
    est = getattr(agent, "estimate", None)
    estimate = None
    if est is not None and getattr(est, "world_from_cam", None) is not None:
        estimate = _pose2d(np.asarray(est.world_from_cam))
    return BevLayers(
        spec=spec,
        explored=explored,
        obstacles=obstacles,
        relevance=relevance,
        frontiers_xy=frontiers,
        path_xy=np.asarray(path_xy, dtype=np.float64) if path_xy else None,
        start=(float(path_xy[0][0]), float(path_xy[0][1]), 0.0) if path_xy else None,
        agent=_pose2d(agent_world_from_cam) if agent_world_from_cam is not None else None,
        estimate=estimate,
        goal=_pose2d(goal_world_from_cam) if goal_world_from_cam is not None else None,
        success_radius_m=success_radius_m,
    )


def state_lines(
    agent: Any, action: str, goal_world_from_cam: NDArray[np.float64] | None
) -> list[str]:
    """Two short text lines describing the agent's latest step."""
    trace = getattr(agent, "trace", None) or []
    rec = trace[-1] if trace else None

    def num(v: Any, fmt: str) -> str:
        return "-" if v is None else format(v, fmt)

    state = getattr(getattr(rec, "state", None), "name", str(getattr(agent, "state", "?")))
    line1 = (
        f"step {getattr(rec, 'step', '?')}  {state}  S_rel {num(getattr(rec, 's_rel', None), '.3f')}"
        f"{' (gate open)' if getattr(rec, 'gate_open', False) else ''}  "
        f"S_conf {num(getattr(rec, 's_conf', None), '.3f')}  action {action}"
    )
    est = getattr(agent, "estimate", None)
    est_txt = "no estimate"
    if est is not None and goal_world_from_cam is not None:
        err = float(np.hypot(*(np.asarray(est.world_from_cam)[:2, 3] - goal_world_from_cam[:2, 3])))
        est_txt = f"estimate off by {err:.2f} m"
    line2 = f"{est_txt}  geometry calls {getattr(agent, 'geometry_calls', 0)}"
    return [line1, line2]


def compose_frame(
    obs: Observation,
    goal_rgb: NDArray[np.uint8],
    layers: BevLayers | None,
    lines: Sequence[str],
    *,
    panel_px: int = 240,
) -> NDArray[np.uint8]:
    """``[camera | goal photo | BEV map]`` above a legend and the state text.

    The size depends only on the image sizes and ``panel_px``, so every frame of an
    episode has the same size (a video needs that).

    Returns:
        ``(H, W, 3)`` uint8 RGB.
    """
    cv2 = cv2_module()

    def fit(img: NDArray[np.uint8]) -> NDArray[np.uint8]:
        h, w = img.shape[:2]
        out: NDArray[np.uint8] = cv2.resize(
            img, (max(1, round(w * panel_px / h)), panel_px), interpolation=cv2.INTER_AREA
        )
        return out

    cam = fit(obs.rgb)
    goal = fit(goal_rgb)
    put_text(cam, "camera", (6, 16), color=(255, 255, 255))
    put_text(goal, "goal photo", (6, 16), color=(255, 255, 255))
    bev_sq = np.full((panel_px, panel_px, 3), 228, dtype=np.uint8)
    if layers is not None:
        bev = render_bev(layers, size_px=panel_px)
        h, w = bev.shape[:2]
        y0, x0 = (panel_px - h) // 2, (panel_px - w) // 2
        bev_sq[y0 : y0 + h, x0 : x0 + w] = bev
    gap = np.full((panel_px, 4, 3), 255, dtype=np.uint8)
    top = np.concatenate([cam, gap, goal, gap, bev_sq], axis=1)
    width = top.shape[1]
    text = np.full((18 * len(lines) + 8, width, 3), 255, dtype=np.uint8)
    for i, line in enumerate(lines):
        put_text(text, line, (6, 18 + 18 * i), scale=0.42)
    return np.ascontiguousarray(np.concatenate([top, legend(width), text], axis=0))
