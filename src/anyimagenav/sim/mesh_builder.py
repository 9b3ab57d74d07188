"""Building scenes in code: :class:`MeshBuilder` accumulates textured quads, polygons
and boxes (with their object instances) into a :class:`~anyimagenav.sim.scene.Scene`."""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from anyimagenav.errors import DegenerateInputError
from anyimagenav.sim.scene import Scene, SceneObject

__all__ = ["MeshBuilder"]


class MeshBuilder:
    """Accumulates textured quads and boxes into a :class:`Scene`."""

    def __init__(self) -> None:
        self._verts: list[NDArray[np.float64]] = []
        self._uvs: list[NDArray[np.float64]] = []
        self._tex: list[int] = []
        self._col: list[tuple[int, int, int]] = []
        self._obj: list[int] = []
        self.textures: list[NDArray[np.uint8]] = []
        self.objects: list[SceneObject] = []

    def add_texture(self, image: NDArray[np.uint8]) -> int:
        """Register a square power-of-two (S, S, 3) uint8 texture; returns its index."""
        self.textures.append(image)
        return len(self.textures) - 1

    def add_object(self, obj: SceneObject) -> int:
        """Register an object; returns its index for ``obj=`` arguments."""
        self.objects.append(obj)
        return len(self.objects) - 1

    def add_triangle(
        self,
        corners: ArrayLike,
        uv: ArrayLike,
        texture: int = -1,
        color: Sequence[int] = (200, 200, 200),
        obj: int = -1,
    ) -> None:
        """Add one triangle: (3, 3) corners, (3, 2) texture coordinates."""
        self._verts.append(np.asarray(corners, dtype=np.float64).reshape(3, 3))
        self._uvs.append(np.asarray(uv, dtype=np.float64).reshape(3, 2))
        self._tex.append(int(texture))
        self._col.append((int(color[0]), int(color[1]), int(color[2])))
        self._obj.append(int(obj))

    def add_quad(
        self,
        corners: ArrayLike,
        texture: int = -1,
        uv_size: tuple[float, float] = (1.0, 1.0),
        uv_offset: tuple[float, float] = (0.0, 0.0),
        color: Sequence[int] = (200, 200, 200),
        obj: int = -1,
    ) -> None:
        """Add a planar quad given as (4, 3) corners top-left, top-right, bottom-right,
        bottom-left (as seen from its front); the texture's top-left lands on corner 0
        and spans ``uv_size`` repeats."""
        c = np.asarray(corners, dtype=np.float64).reshape(4, 3)
        u0, v0 = uv_offset
        uw, vh = uv_size
        uv = np.array([[u0, v0], [u0 + uw, v0], [u0 + uw, v0 + vh], [u0, v0 + vh]])
        self.add_triangle(c[[0, 1, 2]], uv[[0, 1, 2]], texture, color, obj)
        self.add_triangle(c[[0, 2, 3]], uv[[0, 2, 3]], texture, color, obj)

    def add_wall_quad(
        self,
        a_xy: ArrayLike,
        b_xy: ArrayLike,
        z0: float,
        z1: float,
        texture: int,
        tile_m: float,
        color: Sequence[int] = (200, 200, 200),
        obj: int = -1,
    ) -> None:
        """A vertical quad from ``a`` to ``b`` (seen from its front, ``a`` on the left),
        with world-anchored texture repeats every ``tile_m`` metres."""
        a = np.asarray(a_xy, dtype=np.float64)
        b = np.asarray(b_xy, dtype=np.float64)
        length = float(np.linalg.norm(b - a))
        if length < 1e-6 or z1 <= z0:
            return
        corners = [[a[0], a[1], z1], [b[0], b[1], z1], [b[0], b[1], z0], [a[0], a[1], z0]]
        self.add_quad(
            corners, texture, (length / tile_m, (z1 - z0) / tile_m), (0.0, 0.0), color, obj
        )

    def add_polygon(
        self,
        polygon_xy: ArrayLike,
        z: float,
        texture: int,
        tile_m: float,
        color: Sequence[int] = (200, 200, 200),
        obj: int = -1,
    ) -> None:
        """A horizontal convex polygon at height ``z`` (fan triangulation), texture
        anchored to world x, y."""
        poly = np.asarray(polygon_xy, dtype=np.float64)
        for k in range(1, len(poly) - 1):
            tri = poly[[0, k, k + 1]]
            corners = np.column_stack([tri, np.full(3, z)])
            uv = np.column_stack([tri[:, 0] / tile_m, -tri[:, 1] / tile_m])
            self.add_triangle(corners, uv, texture, color, obj)

    def add_box(
        self,
        center_xy: ArrayLike,
        size_lw: tuple[float, float],
        yaw_rad: float,
        z0: float,
        z1: float,
        texture: int,
        tile_m: float,
        color: Sequence[int] = (200, 200, 200),
        obj: int = -1,
        side_textures: Sequence[int] | None = None,
    ) -> None:
        """An oriented box: footprint ``size_lw`` (length along ``yaw_rad``, width across)
        from height ``z0`` to ``z1``. ``side_textures`` gives the four sides' textures
        (front = -width side, right, back, left); top and bottom use ``texture``."""
        c = np.asarray(center_xy, dtype=np.float64)
        ax = np.array([math.cos(yaw_rad), math.sin(yaw_rad)])
        ay = np.array([-ax[1], ax[0]])
        hl, hw = size_lw[0] / 2.0, size_lw[1] / 2.0
        # Footprint corners counter-clockwise.
        p = [
            c - ax * hl - ay * hw,
            c + ax * hl - ay * hw,
            c + ax * hl + ay * hw,
            c - ax * hl + ay * hw,
        ]
        sides = list(side_textures) if side_textures is not None else [texture] * 4
        for k in range(4):
            a, b = p[k], p[(k + 1) % 4]
            # Seen from outside a CCW footprint edge, a is on the left.
            self.add_wall_quad(a, b, z0, z1, sides[k], tile_m, color, obj)
        self.add_polygon(p, z1, texture, tile_m, color, obj)
        self.add_polygon(p[::-1], z0, texture, tile_m, color, obj)

    def build(self, **kwargs: Any) -> Scene:
        """Finish: one :class:`Scene` (vertices unshared, three per triangle)."""
        if not self._verts:
            raise DegenerateInputError("MeshBuilder: no triangles were added")
        verts = np.concatenate(self._verts, axis=0).astype(np.float32)
        n = len(self._verts)
        return Scene(
            vertices=verts,
            triangles=np.arange(3 * n, dtype=np.int32).reshape(n, 3),
            tri_uv=np.stack(self._uvs).astype(np.float32),
            tri_texture=np.asarray(self._tex, dtype=np.int32),
            textures=tuple(self.textures),
            tri_color=np.asarray(self._col, dtype=np.uint8),
            tri_object=np.asarray(self._obj, dtype=np.int32),
            objects=tuple(self.objects),
            **kwargs,
        )
