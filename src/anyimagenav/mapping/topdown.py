"""The one convention for every top-down picture the library draws.

World +X points to the right of the picture and world +Y up (north up), as
``docs/conventions.md`` fixes for the world frame; grid row 0 (minimum y) is
the bottom row. :func:`anyimagenav.mapping.draw_map`,
:func:`anyimagenav.viz.bev.render_bev` and
:func:`anyimagenav.sim.render.topdown_image` all map points with
:class:`TopDownView`, colour with :data:`PALETTE` and mark the axes with
:func:`draw_axes`, so the agent's map and the ground-truth picture of the same
episode agree pixel for pixel in orientation and colour.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from anyimagenav._optional import require
from anyimagenav._validate import as_array
from anyimagenav.errors import ConfigError, ShapeError
from anyimagenav.mapping.grid import GridSpec

__all__ = ["PALETTE", "TopDownView", "draw_axes"]

PALETTE: dict[str, tuple[int, int, int]] = {
    "start": (30, 170, 60),
    "goal": (220, 40, 40),
    "agent": (40, 90, 220),
    "estimate": (250, 140, 0),
    "path": (110, 60, 200),
    "frontier": (0, 190, 210),
    "chosen": (230, 0, 230),
    "obstacle": (70, 70, 70),
    "free": (255, 255, 255),
    "unknown": (228, 228, 228),
    "outside": (25, 25, 30),
    "relevance": (200, 40, 160),
    "axes": (0, 0, 0),
}
"""RGB colours shared by every top-down picture: start green, goal (ground truth)
red, agent blue, estimate orange, driven path violet."""


@dataclass(frozen=True, slots=True)
class TopDownView:
    """A window of a grid drawn north up at ``px_per_cell`` pixels per cell.

    The picture has ``rows * px_per_cell`` pixel rows; pixel ``(u, v)`` (u right,
    v down, pixel centres at +0.5) shows world ``x = ox + (c0 + u / s) * cell_m``,
    ``y = oy + (r0 + rows - v / s) * cell_m`` with ``s = px_per_cell``.
    """

    spec: GridSpec
    """The grid whose cells are drawn."""
    px_per_cell: float
    """Pixels per cell edge (> 0; may be fractional after a resize)."""
    r0: int = 0
    """First grid row of the window (bottom of the picture)."""
    c0: int = 0
    """First grid column of the window (left of the picture)."""
    rows: int | None = None
    """Rows in the window (default: to the grid's end)."""
    cols: int | None = None
    """Columns in the window (default: to the grid's end)."""

    def __post_init__(self) -> None:
        if not (math.isfinite(self.px_per_cell) and self.px_per_cell > 0):
            raise ConfigError(f"px_per_cell must be finite and > 0, got {self.px_per_cell}")
        if self.rows is None:
            object.__setattr__(self, "rows", self.spec.rows - self.r0)
        if self.cols is None:
            object.__setattr__(self, "cols", self.spec.cols - self.c0)

    @property
    def n_rows(self) -> int:
        """Grid rows shown."""
        return int(self.rows)  # type: ignore[arg-type]

    @property
    def n_cols(self) -> int:
        """Grid columns shown."""
        return int(self.cols)  # type: ignore[arg-type]

    @property
    def px_per_m(self) -> float:
        """Pixels per metre."""
        return self.px_per_cell / self.spec.cell_m

    def image_from_grid(self, grid_rgb: NDArray[np.uint8]) -> NDArray[np.uint8]:
        """Crop a per-cell (rows, cols, 3) image to the window and flip it north up.

        Only integer ``px_per_cell`` is repeated here; callers that resize to a
        fractional scale resize the returned one-pixel-per-cell picture themselves.
        """
        if grid_rgb.ndim != 3 or grid_rgb.shape[:2] != self.spec.shape:
            raise ShapeError("grid_rgb", f"({self.spec.rows}, {self.spec.cols}, 3)", grid_rgb.shape)
        view = grid_rgb[self.r0 : self.r0 + self.n_rows, self.c0 : self.c0 + self.n_cols][::-1]
        s = self.px_per_cell
        if float(s).is_integer() and s > 1:
            k = int(s)
            view = np.repeat(np.repeat(view, k, axis=0), k, axis=1)
        return np.ascontiguousarray(view)

    def world_to_px(self, xy_m: ArrayLike) -> NDArray[np.float64]:
        """World points to picture coordinates.

        Args:
            xy_m: (N, 2) or (2,) world ``(x, y)`` in metres.

        Returns:
            (N, 2) or (2,) float ``(u, v)``: u to the right, v down, in pixels.
        """
        p = np.asarray(xy_m, dtype=np.float64)
        single = p.ndim == 1
        pts = as_array("xy_m", p[None, :] if single else p, (None, 2))
        ox, oy = self.spec.origin_xy_m
        s = self.px_per_cell
        u = ((pts[:, 0] - ox) / self.spec.cell_m - self.c0) * s
        v = (self.n_rows - ((pts[:, 1] - oy) / self.spec.cell_m - self.r0)) * s
        out = np.stack([u, v], axis=1)
        return out[0] if single else out

    def world_to_pixel(self, xy_m: ArrayLike) -> tuple[int, int]:
        """One world point to the integer pixel ``(u, v)`` it falls in (for drawing)."""
        u, v = self.world_to_px(as_array("xy_m", xy_m, (2,)))
        return math.floor(u), math.floor(v)


def draw_axes(img: NDArray[np.uint8], px_per_m: float, *, margin_px: int = 8) -> None:
    """Draw, in place, the +x / +y axis arrows and a scale bar in the bottom-left corner.

    The arrows are 0.5 m long (14 px at least, a fifth of the height at most) and
    labelled ``x`` and ``y``; the bar is the longest of 5, 2, 1, 0.5 or 0.25 m that
    fits a quarter of the width. Pictures under 100 x 100 px are left unmarked.

    Args:
        img: (H, W, 3) uint8 RGB picture drawn north up.
        px_per_m: Pixels per metre of the picture.
        margin_px: Distance of the axes' origin from the picture's corner.
    """
    cv2 = require("cv2", extra="core", purpose="drawing top-down axes")
    if img.ndim != 3 or img.shape[2] != 3 or img.dtype != np.uint8:
        raise ShapeError("img", "(H, W, 3) uint8", img.shape)
    if not (math.isfinite(px_per_m) and px_per_m > 0):
        raise ConfigError(f"px_per_m must be finite and > 0, got {px_per_m}")
    h, w = img.shape[:2]
    if h < 100 or w < 100:
        return  # too small to carry a legend
    length = int(max(14, min(0.5 * px_per_m, h / 5)))
    o = (margin_px + 4, h - margin_px - 14)
    bar_m = next((m for m in (5.0, 2.0, 1.0, 0.5) if m * px_per_m <= w / 4), 0.25)
    bar = round(bar_m * px_per_m)
    y = h - margin_px
    font = cv2.FONT_HERSHEY_SIMPLEX
    # Each stroke twice, a white halo under the black line, so the marks read on any
    # background (the ground-truth picture's dark border included).
    for color, extra in (((255, 255, 255), 2), (PALETTE["axes"], 0)):
        cv2.arrowedLine(img, o, (o[0] + length, o[1]), color, 1 + extra, cv2.LINE_8, tipLength=0.25)
        cv2.arrowedLine(img, o, (o[0], o[1] - length), color, 1 + extra, cv2.LINE_8, tipLength=0.25)
        cv2.putText(
            img, "x", (o[0] + length + 3, o[1] + 4), font, 0.4, color, 1 + extra, cv2.LINE_8
        )
        cv2.putText(
            img, "y", (o[0] - 4, o[1] - length - 4), font, 0.4, color, 1 + extra, cv2.LINE_8
        )
        cv2.line(img, (o[0], y), (o[0] + bar, y), color, 2 + extra, cv2.LINE_8)
        cv2.putText(
            img, f"{bar_m:g} m", (o[0] + bar + 4, y + 4), font, 0.35, color, 1 + extra, cv2.LINE_8
        )
