"""The scene type: a textured triangle mesh with objects, and how to rebuild it.

A :class:`Scene` is a triangle soup in our Z-up world (metres) with, per
triangle, a texture index and per-corner texture coordinates (glTF
convention, see :mod:`anyimagenav.sim.textures`) or a flat colour, optional
per-vertex colours (PLY scans), and the object instance each triangle belongs
to (for Instance ImageNav goals). A :class:`SceneRef` says how to rebuild one
(:func:`anyimagenav.sim.scene_io.scene_from_ref`): a procedural seed, a mesh
file, or nothing (built in code).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from anyimagenav._validate import as_array
from anyimagenav.errors import ConfigError, DegenerateInputError, ShapeError

__all__ = ["Scene", "SceneObject", "SceneRef"]


@dataclass(frozen=True, slots=True)
class SceneRef:
    """How to rebuild a scene: a procedural seed and parameters, or a mesh file."""

    kind: str
    """``"procedural"``, ``"file"`` or ``"memory"`` (built in code; cannot be rebuilt)."""
    seed: int | None = None
    """Procedural seed (``kind == "procedural"``)."""
    params: dict[str, Any] = field(default_factory=dict)
    """Procedural parameters (non-default :class:`ProceduralSceneConfig` fields)."""
    path: str | None = None
    """Mesh file path (``kind == "file"``)."""

    def __post_init__(self) -> None:
        if self.kind not in ("procedural", "file", "memory"):
            raise ConfigError(
                f"SceneRef.kind must be procedural, file or memory, got {self.kind!r}"
            )
        if self.kind == "procedural" and self.seed is None:
            raise ConfigError("SceneRef: a procedural scene needs a seed")
        if self.kind == "file" and not self.path:
            raise ConfigError("SceneRef: a file scene needs a path")

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready dictionary."""
        out: dict[str, Any] = {"kind": self.kind}
        if self.seed is not None:
            out["seed"] = int(self.seed)
        if self.params:
            out["params"] = dict(self.params)
        if self.path is not None:
            out["path"] = self.path
        return out

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> SceneRef:
        """Inverse of :meth:`to_dict`."""
        if not isinstance(data, dict) or "kind" not in data:
            raise ConfigError(f"scene reference must be a dict with 'kind', got {data!r}")
        return cls(
            kind=str(data["kind"]),
            seed=None if data.get("seed") is None else int(data["seed"]),
            params=dict(data.get("params") or {}),
            path=data.get("path"),
        )


@dataclass(frozen=True, slots=True, eq=False)
class SceneObject:
    """One object instance (Instance ImageNav goal candidate)."""

    object_id: str
    """Unique id within the scene."""
    category: str
    """Category name (``"table"``, ``"poster"``, ...)."""
    center_xyz: tuple[float, float, float]
    """Centre of its bounding box (world metres)."""
    size_xyz: tuple[float, float, float]
    """Box size along its own axes (length, depth, height)."""
    yaw_rad: float
    """Heading of the box's length axis, CCW from +X."""
    front_xy: tuple[float, float] | None = None
    """Unit direction the object faces (posters and furniture against a wall); None = any."""
    source: str = ""
    """Where its look comes from (a poster's photograph name)."""


@dataclass(eq=False)
class Scene:
    """A textured triangle mesh in our Z-up world.

    The arrays are validated at construction. Scenes are treated as immutable;
    simulators and navigability grids cache derived data on ``cache``.
    """

    vertices: NDArray[np.float32]
    """(V, 3) float32 vertex positions in metres."""
    triangles: NDArray[np.int32]
    """(T, 3) int32 vertex indices."""
    tri_uv: NDArray[np.float32]
    """(T, 3, 2) float32 texture coordinates of each corner (repeat wrapping)."""
    tri_texture: NDArray[np.int32]
    """(T,) int32 index into ``textures``; -1 uses ``tri_color`` (or vertex colours)."""
    textures: tuple[NDArray[np.uint8], ...]
    """Square power-of-two (S, S, 3) uint8 textures."""
    tri_color: NDArray[np.uint8]
    """(T, 3) uint8 flat colour of untextured triangles."""
    tri_object: NDArray[np.int32]
    """(T,) int32 index into ``objects``; -1 for structure (walls, floor)."""
    objects: tuple[SceneObject, ...] = ()
    """Object instances."""
    vertex_colors: NDArray[np.uint8] | None = None
    """(V, 3) uint8 per-vertex colours, interpolated on untextured triangles when given."""
    floor_z: float = 0.0
    """Height of the main floor in metres."""
    ref: SceneRef = field(default_factory=lambda: SceneRef("memory"))
    """How to rebuild this scene (episodes store it)."""
    name: str = "scene"
    """Human-readable name."""
    info: dict[str, Any] = field(default_factory=dict)
    """Notes about how the scene was made (e.g. which photos it uses)."""
    cache: dict[Any, Any] = field(default_factory=dict, repr=False)
    """Derived data (navigability grids, atlases) keyed by their parameters."""

    def __post_init__(self) -> None:
        v = np.ascontiguousarray(as_array("vertices", self.vertices, (None, 3)), dtype=np.float32)
        t = np.asarray(self.triangles)
        if t.ndim != 2 or t.shape[1] != 3 or not np.issubdtype(t.dtype, np.integer):
            raise ShapeError("triangles", "(T, 3) integers", getattr(t, "shape", t))
        if t.shape[0] == 0:
            raise DegenerateInputError("triangles: the scene has no triangles")
        if t.min() < 0 or t.max() >= v.shape[0]:
            raise ShapeError("triangles", f"indices in [0, {v.shape[0]})", (t.min(), t.max()))
        n = t.shape[0]
        uv = np.ascontiguousarray(self.tri_uv, dtype=np.float32)
        if uv.shape != (n, 3, 2):
            raise ShapeError("tri_uv", f"({n}, 3, 2)", uv.shape)
        tex = np.ascontiguousarray(self.tri_texture, dtype=np.int32)
        if tex.shape != (n,):
            raise ShapeError("tri_texture", f"({n},)", tex.shape)
        if tex.size and (tex.max() >= len(self.textures) or tex.min() < -1):
            raise ShapeError("tri_texture", f"values in [-1, {len(self.textures)})", tex.max())
        col = np.ascontiguousarray(self.tri_color, dtype=np.uint8)
        if col.shape != (n, 3):
            raise ShapeError("tri_color", f"({n}, 3)", col.shape)
        obj = np.ascontiguousarray(self.tri_object, dtype=np.int32)
        if obj.shape != (n,):
            raise ShapeError("tri_object", f"({n},)", obj.shape)
        if self.vertex_colors is not None:
            vc = np.ascontiguousarray(self.vertex_colors, dtype=np.uint8)
            if vc.shape != v.shape:
                raise ShapeError("vertex_colors", f"{v.shape}", vc.shape)
            self.vertex_colors = vc
        if not math.isfinite(self.floor_z):
            raise DegenerateInputError("floor_z must be finite")
        self.vertices = v
        self.triangles = np.ascontiguousarray(t, dtype=np.int32)
        self.tri_uv, self.tri_texture, self.tri_color, self.tri_object = uv, tex, col, obj
        self.textures = tuple(self.textures)

    def __getstate__(self) -> dict[str, Any]:
        # Cached grids and atlases hold open3d objects: rebuild them after unpickling
        # (scenes travel to worker processes).
        state = dict(self.__dict__)
        state["cache"] = {}
        return state

    @property
    def num_triangles(self) -> int:
        """Number of triangles."""
        return int(self.triangles.shape[0])

    @property
    def bounds(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """``(min_xyz, max_xyz)`` of the vertices."""
        return (
            self.vertices.min(axis=0).astype(np.float64),
            self.vertices.max(axis=0).astype(np.float64),
        )

    def object_by_id(self, object_id: str) -> SceneObject:
        """Look an object up by id.

        Raises:
            ConfigError: No such object.
        """
        for obj in self.objects:
            if obj.object_id == object_id:
                return obj
        raise ConfigError(f"object_id {object_id!r} is not in scene {self.name!r}")
