"""Small hand-built scenes with known geometry, for tests (ours and other components').

Everything here is exact: flat-coloured zero-thickness walls at known places.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from anyimagenav.sim.mesh_builder import MeshBuilder
from anyimagenav.sim.scene import Scene

__all__ = ["box_room", "quadrant_texture", "two_rooms"]

ROOM_HALF = 3.0
CEILING = 2.5
# Colours of the four walls of box_room(): the wall at x = +3 (seen when looking
# along +x) is red, y = +3 (on the left) green, x = -3 blue, y = -3 yellow.
WALL_COLORS = {"+x": (220, 30, 30), "+y": (30, 220, 30), "-x": (30, 30, 220), "-y": (220, 220, 30)}
FLOOR_COLOR = (120, 120, 120)
CEILING_COLOR = (250, 250, 250)


def box_room(extra: list[tuple[tuple[float, float], tuple[float, float]]] | None = None) -> Scene:
    """A 6 x 6 m room with flat-coloured zero-thickness walls, floor at 0, ceiling 2.5.

    ``extra`` adds full-height wall segments ``((x0, y0), (x1, y1))`` (grey).
    """
    mb = MeshBuilder()
    h, c = ROOM_HALF, CEILING
    walls = {
        "+x": ((h, h), (h, -h)),
        "+y": ((-h, h), (h, h)),
        "-x": ((-h, -h), (-h, h)),
        "-y": ((h, -h), (-h, -h)),
    }
    for name, (a, b) in walls.items():
        mb.add_wall_quad(a, b, 0.0, c, -1, 1.0, WALL_COLORS[name])
    for a, b in extra or []:
        mb.add_wall_quad(a, b, 0.0, c, -1, 1.0, (128, 128, 128))
    mb.add_polygon([[-h, -h], [h, -h], [h, h], [-h, h]], 0.0, -1, 1.0, FLOOR_COLOR)
    mb.add_polygon([[-h, -h], [-h, h], [h, h], [h, -h]], c, -1, 1.0, CEILING_COLOR)
    return mb.build(name="box_room")


def two_rooms() -> Scene:
    """Two 2 x 2 m rooms with no door between them (x in [-2, 0] and [0.5, 2.5])."""
    mb = MeshBuilder()
    for x0 in (-2.0, 0.5):
        x1 = x0 + 2.0
        pts = [(x0, -1.0), (x1, -1.0), (x1, 1.0), (x0, 1.0)]
        for k in range(4):
            mb.add_wall_quad(pts[k], pts[(k + 1) % 4], 0.0, 2.5, -1, 1.0)
        mb.add_polygon(pts, 0.0, -1, 1.0)
    return mb.build(name="two_rooms")


def quadrant_texture(size: int = 64) -> NDArray[np.uint8]:
    """Red top-left, green top-right, blue bottom-left, yellow bottom-right."""
    tex = np.zeros((size, size, 3), np.uint8)
    s = size // 2
    tex[:s, :s] = (255, 0, 0)
    tex[:s, s:] = (0, 255, 0)
    tex[s:, :s] = (0, 0, 255)
    tex[s:, s:] = (255, 255, 0)
    return tex
