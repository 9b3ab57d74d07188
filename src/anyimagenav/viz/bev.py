"""Bird's-eye-view picture of the agent's map: explored area, obstacles, relevance,
frontiers, the path, the goal estimate and the ground-truth goal.

Drawn with the library's one top-down convention (:mod:`anyimagenav.mapping.topdown`):
world +X right, +Y up, the same colours as the ground-truth
:func:`anyimagenav.sim.render.topdown_image` (start green, goal red, agent blue),
with axes and a scale bar.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from anyimagenav._validate import as_array
from anyimagenav.errors import ShapeError
from anyimagenav.mapping.grid import GridSpec
from anyimagenav.mapping.topdown import PALETTE, TopDownView, draw_axes
from anyimagenav.viz.canvas import cv2_module, put_text

__all__ = ["BevLayers", "Pose2D", "legend", "render_bev"]

Pose2D = tuple[float, float, float]
"""``(x_m, y_m, yaw_rad)`` on the ground plane."""

_UNKNOWN = PALETTE["unknown"]
_FREE = PALETTE["free"]
_OBSTACLE = PALETTE["obstacle"]
_PATH = PALETTE["path"]
_FRONTIER = PALETTE["frontier"]
_START = PALETTE["start"]
_AGENT = PALETTE["agent"]
_ESTIMATE = PALETTE["estimate"]
_GOAL = PALETTE["goal"]
_RELEVANCE = PALETTE["relevance"]


@dataclass(frozen=True, slots=True, eq=False)
class BevLayers:
    """What :func:`render_bev` draws; every layer but ``spec`` is optional."""

    spec: GridSpec
    """The grid the arrays live on."""
    explored: NDArray[np.bool_] | None = None
    """(rows, cols) cells seen free or occupied."""
    obstacles: NDArray[np.bool_] | None = None
    """(rows, cols) obstacle cells."""
    relevance: NDArray[np.floating] | None = None
    """(rows, cols) goal relevance (any scale; min-max normalised over explored cells),
    drawn as a magenta tint: the stronger, the more relevant."""
    frontiers_xy: NDArray[np.float64] | None = None
    """(N, 2) frontier points in world metres."""
    path_xy: NDArray[np.float64] | None = None
    """(N, 2) the agent's trajectory so far."""
    start: Pose2D | None = None
    """Where the episode started (drawn as a dot; the heading is ignored)."""
    agent: Pose2D | None = None
    """The agent's pose."""
    estimate: Pose2D | None = None
    """The agent's goal estimate."""
    goal: Pose2D | None = None
    """Ground-truth goal camera pose (evaluation only)."""
    success_radius_m: float | None = 1.0
    """Circle drawn around the true goal (None: none)."""


def _check_grid(
    name: str, arr: ArrayLike | None, shape: tuple[int, int]
) -> NDArray[np.generic] | None:
    if arr is None:
        return None
    a = np.asarray(arr)
    if a.shape != shape:
        raise ShapeError(name, f"shape {shape} (the GridSpec's)", a.shape)
    return a


def render_bev(
    layers: BevLayers,
    *,
    size_px: int = 360,
    crop_margin_m: float = 1.0,
    crop: bool = True,
    title: str | None = None,
) -> NDArray[np.uint8]:
    """Draw the map layers as an RGB image, north (+Y) up.

    Args:
        layers: The map and the poses to draw.
        size_px: Length of the picture's longer side in pixels.
        crop_margin_m: Margin kept around the explored area and the poses when cropping.
        crop: Crop to what is known (the whole grid otherwise).
        title: Optional text in the top-left corner.

    Returns:
        ``(H, W, 3)`` uint8 RGB, ``max(H, W) == size_px``.

    Raises:
        ShapeError: A grid layer does not match ``layers.spec.shape``.
    """
    cv2 = cv2_module()
    spec = layers.spec
    shape = (spec.rows, spec.cols)
    explored = _check_grid("explored", layers.explored, shape)
    obstacles = _check_grid("obstacles", layers.obstacles, shape)
    relevance = _check_grid("relevance", layers.relevance, shape)
    img = np.empty((*shape, 3), dtype=np.uint8)
    img[:] = _UNKNOWN
    known = np.zeros(shape, dtype=bool)
    if explored is not None:
        known |= explored.astype(bool)
        img[explored.astype(bool)] = _FREE
    if relevance is not None and explored is not None:
        rel = np.asarray(relevance, dtype=np.float64)
        mask = explored.astype(bool) & np.isfinite(rel)
        if mask.any():
            lo, hi = float(rel[mask].min()), float(rel[mask].max())
            norm = np.zeros(shape) if hi <= lo else np.clip((rel - lo) / (hi - lo), 0.0, 1.0)
            # Relevance as a magenta tint whose strength follows the value: low
            # relevance stays white (free space), walls and the path stay readable.
            alpha = (0.75 * norm)[..., None]
            tint = np.asarray(_RELEVANCE, dtype=np.float64)
            blend = ((1.0 - alpha) * img + alpha * tint).round().astype(np.uint8)
            img[mask] = blend[mask]
    if obstacles is not None:
        known |= obstacles.astype(bool)
        img[obstacles.astype(bool)] = _OBSTACLE

    # Region to show: known cells plus every pose, with a margin.
    pts = [
        p[:2] for p in (layers.start, layers.agent, layers.estimate, layers.goal) if p is not None
    ]
    rows_cols = []
    if pts:
        rows_cols.append(spec.world_to_cell(np.asarray(pts, dtype=np.float64)))
    if known.any():
        rr, cc = np.nonzero(known)
        rows_cols.append(np.array([[rr.min(), cc.min()], [rr.max(), cc.max()]]))
    if crop and rows_cols:
        allrc = np.concatenate(rows_cols, axis=0)
        m = math.ceil(crop_margin_m / spec.cell_m)
        r0, c0 = np.maximum(allrc.min(axis=0) - m, 0)
        r1, c1 = np.minimum(allrc.max(axis=0) + m + 1, shape)
        r0, r1 = int(min(r0, shape[0] - 1)), int(max(r1, r0 + 1))
        c0, c1 = int(min(c0, shape[1] - 1)), int(max(c1, c0 + 1))
    else:
        r0, c0, r1, c1 = 0, 0, shape[0], shape[1]
    h, w = r1 - r0, c1 - c0
    scale = size_px / max(h, w)
    out_w, out_h = max(1, round(w * scale)), max(1, round(h * scale))
    view = TopDownView(spec, out_h / h, r0=r0, c0=c0, rows=h, cols=w)
    cells = TopDownView(spec, 1, r0=r0, c0=c0, rows=h, cols=w).image_from_grid(img)
    canvas = np.ascontiguousarray(
        cv2.resize(cells, (out_w, out_h), interpolation=cv2.INTER_NEAREST)
    )

    def to_px(xy: ArrayLike) -> NDArray[np.int32]:
        p = as_array("xy", xy, (None, 2))
        out: NDArray[np.int32] = np.floor(view.world_to_px(p)).astype(np.int32)
        return out

    if layers.path_xy is not None and len(layers.path_xy) >= 2:
        cv2.polylines(canvas, [to_px(layers.path_xy)], False, _PATH, 2, cv2.LINE_AA)
    if layers.frontiers_xy is not None and len(layers.frontiers_xy):
        for x, y in to_px(layers.frontiers_xy):
            cv2.circle(canvas, (int(x), int(y)), 3, _FRONTIER, -1, cv2.LINE_AA)
    arrow = max(8, int(0.4 / spec.cell_m * scale))

    def pose(p: Pose2D, color: tuple[int, int, int], radius: int) -> None:
        (x, y), yaw = to_px([p[:2]])[0], p[2]
        tip = (int(x + arrow * math.cos(yaw)), int(y - arrow * math.sin(yaw)))  # screen y is down
        cv2.circle(canvas, (int(x), int(y)), radius, color, -1, cv2.LINE_AA)
        cv2.arrowedLine(canvas, (int(x), int(y)), tip, color, 2, cv2.LINE_AA, tipLength=0.35)

    if layers.start is not None:
        (sx, sy) = to_px([layers.start[:2]])[0]
        cv2.circle(canvas, (int(sx), int(sy)), 5, _START, -1, cv2.LINE_AA)
    if layers.goal is not None:
        if layers.success_radius_m:
            (gx, gy) = to_px([layers.goal[:2]])[0]
            r = int(layers.success_radius_m / spec.cell_m * scale)
            cv2.circle(canvas, (int(gx), int(gy)), r, _GOAL, 1, cv2.LINE_AA)
        pose(layers.goal, _GOAL, 5)
    if layers.estimate is not None:
        pose(layers.estimate, _ESTIMATE, 4)
    if layers.agent is not None:
        pose(layers.agent, _AGENT, 4)
    draw_axes(canvas, view.px_per_m)
    if title:
        put_text(canvas, title, (6, 16), scale=0.45)
    return canvas


def legend(width: int) -> NDArray[np.uint8]:
    """A one-line colour legend strip for :func:`render_bev` pictures."""
    img = np.full((22, width, 3), 255, dtype=np.uint8)
    items = [("start", _START), ("agent", _AGENT), ("estimate", _ESTIMATE), ("goal (GT)", _GOAL),
             ("frontier", _FRONTIER), ("path", _PATH), ("obstacle", _OBSTACLE),
             ("relevance", _RELEVANCE)]  # fmt: skip
    cv2 = cv2_module()
    x = 6
    for label, color in items:
        cv2.circle(img, (x + 5, 11), 5, color, -1, cv2.LINE_AA)
        put_text(img, label, (x + 14, 15), scale=0.38)
        x += 14 + 8 * len(label) + 10
        if x > width - 40:
            break
    return img
