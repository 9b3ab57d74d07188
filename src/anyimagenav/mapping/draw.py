"""One picture of the BEV state: obstacles, explored area, relevance G,
frontiers (coloured by score), the chosen one, the path and the agent.

Pure numpy, except the axes and score labels (``label_scores=True``), which use
OpenCV's renderer. The image follows the library's one top-down convention
(:mod:`anyimagenav.mapping.topdown`): world +Y up, +X right, grid row 0 at the
bottom, the shared palette, axes and a scale bar in the bottom-left corner.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

from anyimagenav._optional import require
from anyimagenav._validate import as_array
from anyimagenav.errors import ConfigError, ShapeError
from anyimagenav.mapping.frontiers import Frontier
from anyimagenav.mapping.grid import GridSpec
from anyimagenav.mapping.topdown import PALETTE, TopDownView, draw_axes

__all__ = ["draw_map"]

_UNKNOWN = np.array(PALETTE["unknown"], np.uint8)
_FREE = np.array(PALETTE["free"], np.uint8)
_OBSTACLE = np.array(PALETTE["obstacle"], np.uint8)
_CHOSEN = np.array(PALETTE["chosen"], np.uint8)
_PATH = np.array(PALETTE["path"], np.uint8)
_AGENT = np.array(PALETTE["agent"], np.uint8)
_TARGET = np.array(PALETTE["estimate"], np.uint8)


def _check(name: str, arr: object, shape: tuple[int, int]) -> NDArray[np.generic]:
    if not isinstance(arr, np.ndarray) or arr.shape != shape:
        raise ShapeError(name, f"an array of shape {shape} (from spec)", getattr(arr, "shape", arr))
    return arr


def draw_map(
    spec: GridSpec,
    *,
    obstacles: NDArray[np.bool_] | None = None,
    explored: NDArray[np.bool_] | None = None,
    relevance: NDArray[np.floating] | None = None,
    frontiers: Sequence[Frontier] = (),
    scores: ArrayLike | None = None,
    chosen: int | None = None,
    path_xy: ArrayLike | None = None,
    agent_xy: ArrayLike | None = None,
    agent_yaw_rad: float | None = None,
    target_xy: ArrayLike | None = None,
    scale: int = 2,
    label_scores: bool = False,
) -> NDArray[np.uint8]:
    """Render the map state as an RGB image.

    Args:
        spec: Grid of every array argument.
        obstacles: (rows, cols) bool, drawn dark.
        explored: (rows, cols) bool, drawn white (unexplored light grey).
        relevance: (rows, cols) ``G``, blended in red where positive (scaled by its max).
        frontiers: Frontier segments; cells coloured blue (low score) to green (high).
        scores: (N,) one score per frontier (e.g. ``FrontierScores.score``).
        chosen: Index of the chosen frontier, outlined in magenta.
        path_xy: (K, 2) world path, drawn orange.
        agent_xy: (2,) agent position, a blue dot with a heading tick.
        agent_yaw_rad: Agent heading for the tick.
        target_xy: (2,) a target point, drawn red.
        scale: Pixels per cell.
        label_scores: Write each frontier's score next to it (needs OpenCV).

    Returns:
        (rows * scale, cols * scale, 3) uint8, north up.

    Raises:
        ShapeError: A layer does not match ``spec.shape``, or scores do not match frontiers.
        ConfigError: ``scale`` < 1 or ``chosen`` out of range.
        MissingDependencyError: ``label_scores`` without OpenCV.
    """
    if scale < 1:
        raise ConfigError(f"scale must be >= 1, got {scale}")
    shape = spec.shape
    img = np.empty(shape + (3,), np.uint8)
    img[:] = _UNKNOWN
    if explored is not None:
        img[_check("explored", explored, shape).astype(bool)] = _FREE
    if relevance is not None:
        g = np.asarray(_check("relevance", relevance, shape), dtype=np.float64)
        top = float(np.nanmax(g)) if g.size else 0.0
        if top > 0:
            a = np.clip(np.nan_to_num(g) / top, 0.0, 1.0)[..., None] * 0.8
            red = np.array([255.0, 60.0, 0.0])
            img[:] = (img * (1 - a) + red * a).astype(np.uint8)
    if obstacles is not None:
        img[_check("obstacles", obstacles, shape).astype(bool)] = _OBSTACLE

    n = len(frontiers)
    sc = None
    if scores is not None:
        sc = np.asarray(scores, dtype=np.float64).reshape(-1)
        if sc.shape != (n,):
            raise ShapeError("scores", f"({n},) one per frontier", sc.shape)
    if chosen is not None and not 0 <= chosen < n:
        raise ConfigError(f"chosen = {chosen} is not an index into {n} frontiers")
    if n:
        finite = sc[np.isfinite(sc)] if sc is not None else np.zeros(0)
        lo, hi = (float(finite.min()), float(finite.max())) if finite.size else (0.0, 1.0)
        for i, f in enumerate(frontiers):
            t = 0.5
            if sc is not None:
                t = 0.0 if not np.isfinite(sc[i]) else (sc[i] - lo) / (hi - lo) if hi > lo else 1.0
            color = np.array([0, 80 + 175 * t, 255 * (1 - t)], dtype=np.uint8)
            cells = f.cells_rc
            ok = (cells[:, 0] >= 0) & (cells[:, 0] < shape[0]) & (cells[:, 1] >= 0)
            ok &= cells[:, 1] < shape[1]
            img[cells[ok, 0], cells[ok, 1]] = _CHOSEN if i == chosen else color

    view = TopDownView(spec, scale)
    big = view.image_from_grid(img).copy()

    def to_px(xy: NDArray[np.float64]) -> NDArray[np.float64]:
        uv = view.world_to_px(xy)
        return np.stack([uv[:, 1], uv[:, 0]], axis=1)  # (row, col) for numpy indexing

    def dot(xy: NDArray[np.float64], radius_px: float, color: NDArray[np.uint8]) -> None:
        p = to_px(xy[None, :])[0]
        r = max(1, math.ceil(radius_px))
        rr, cc = np.mgrid[-r : r + 1, -r : r + 1]
        keep = rr**2 + cc**2 <= radius_px**2
        rows = np.round(p[0] + rr[keep]).astype(int)
        cols = np.round(p[1] + cc[keep]).astype(int)
        ok = (rows >= 0) & (rows < big.shape[0]) & (cols >= 0) & (cols < big.shape[1])
        big[rows[ok], cols[ok]] = color

    def polyline(xy: NDArray[np.float64], color: NDArray[np.uint8]) -> None:
        px = to_px(xy)
        for a, b in itertools.pairwise(px):
            k = max(2, int(np.ceil(np.abs(b - a).max())) + 1)
            seg = a[None, :] + (b - a)[None, :] * np.linspace(0, 1, k)[:, None]
            rows, cols = np.round(seg[:, 0]).astype(int), np.round(seg[:, 1]).astype(int)
            ok = (rows >= 0) & (rows < big.shape[0]) & (cols >= 0) & (cols < big.shape[1])
            big[rows[ok], cols[ok]] = color

    if path_xy is not None:
        path = as_array("path_xy", path_xy, (None, 2))
        if path.shape[0] >= 2:
            polyline(path, _PATH)
    if n:
        for i, f in enumerate(frontiers):
            dot(
                f.waypoint_xy,
                1.5 * scale if i == chosen else scale,
                _CHOSEN if i == chosen else _PATH,
            )
    if target_xy is not None:
        dot(as_array("target_xy", target_xy, (2,)), 2.0 * scale, _TARGET)
    if agent_xy is not None:
        a = as_array("agent_xy", agent_xy, (2,))
        dot(a, 2.5 * scale, _AGENT)
        if agent_yaw_rad is not None:
            if not math.isfinite(agent_yaw_rad):
                raise ShapeError("agent_yaw_rad", "a finite angle", agent_yaw_rad)
            tip = a + 0.4 * np.array([math.cos(agent_yaw_rad), math.sin(agent_yaw_rad)])
            polyline(np.stack([a, tip]), _AGENT)
    if label_scores and n and sc is not None:
        cv2 = require("cv2", extra="viz", purpose="Frontier score labels in draw_map")
        for f, s in zip(frontiers, sc):
            p = to_px(f.waypoint_xy[None, :])[0]
            text = "-inf" if not np.isfinite(s) else f"{s:.2f}"
            cv2.putText(
                big,
                text,
                (int(p[1]) + 3, int(p[0]) - 3),
                cv2.FONT_HERSHEY_SIMPLEX,
                0.3,
                (0, 0, 0),
                1,
                cv2.LINE_AA,
            )
    draw_axes(big, view.px_per_m)
    return np.asarray(big, dtype=np.uint8)
