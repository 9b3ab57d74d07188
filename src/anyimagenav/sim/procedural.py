"""Scenes: a textured triangle mesh with objects, and the procedural apartment generator.

A :class:`Scene` is a triangle soup in our Z-up world (metres) with, per
triangle, a texture index and per-corner texture coordinates (glTF
convention, see :mod:`anyimagenav.sim.textures`) or a flat colour, optional
per-vertex colours (PLY scans), and the object instance each triangle belongs
to (for Instance ImageNav goals).

:class:`ProceduralScene` builds multi-room apartments: a convex outline with
chamfered (angled) corners, split by walls at arbitrary angles (binary space
partition) with a doorway in every interior wall, furniture (tables on legs,
cabinets, sofas, beds, shelves, a wall shelf above the body), and posters
textured with real photographs from ``skimage.data``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from anyimagenav._validate import as_array
from anyimagenav.errors import ConfigError, DegenerateInputError, ShapeError
from anyimagenav.sim import textures as tx

__all__ = [
    "MeshBuilder",
    "ProceduralScene",
    "ProceduralSceneConfig",
    "Scene",
    "SceneObject",
    "SceneRef",
    "scene_from_ref",
]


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


# ---------------------------------------------------------------- procedural apartments


@dataclass(frozen=True, slots=True)
class ProceduralSceneConfig:
    """Parameters of :class:`ProceduralScene` (the seed is separate)."""

    width_range_m: tuple[float, float] = (8.0, 12.0)
    """Outline extent along x before rotation."""
    depth_range_m: tuple[float, float] = (6.0, 9.0)
    """Outline extent along y before rotation."""
    min_rooms: int = 3
    """Fewest rooms (the partition stops early only if no valid cut exists)."""
    max_rooms: int = 6
    """Most rooms."""
    min_room_width_m: float = 2.4
    """Each room is at least this wide across every cut."""
    angled_wall_prob: float = 0.5
    """Probability that an interior wall is not axis-aligned (up to +-35 deg off)."""
    chamfer_prob: float = 0.6
    """Probability per outline corner (two corners at most) of an angled exterior wall."""
    wall_height_m: float = 2.6
    """Floor to ceiling."""
    wall_thickness_m: float = 0.1
    """Wall thickness."""
    door_width_m: float = 1.0
    """Doorway width."""
    door_height_m: float = 2.1
    """Doorway height (a lintel closes the wall above)."""
    furniture_per_room: tuple[int, int] = (1, 3)
    """Inclusive range of furniture pieces per room."""
    posters_per_room: tuple[int, int] = (1, 3)
    """Inclusive range of posters per room."""
    texture_size: int = 256
    """Side of procedural textures (power of two)."""
    photo_size: int = 512
    """Side of photo textures (power of two)."""
    use_photos: bool = True
    """Use ``skimage.data`` photographs on posters (falls back to procedural pictures)."""
    check_connectivity: bool = True
    """Require every room to be reachable (needs open3d); retries with derived seeds."""
    max_attempts: int = 20
    """Layouts tried before giving up."""

    def __post_init__(self) -> None:
        for name in ("width_range_m", "depth_range_m"):
            lo, hi = getattr(self, name)
            if not (2.0 <= lo <= hi <= 100.0):
                raise ConfigError(f"ProceduralSceneConfig.{name} must satisfy 2 <= lo <= hi <= 100")
        if not 1 <= self.min_rooms <= self.max_rooms <= 32:
            raise ConfigError("ProceduralSceneConfig: need 1 <= min_rooms <= max_rooms <= 32")
        if not 1.2 <= self.min_room_width_m <= 20:
            raise ConfigError("ProceduralSceneConfig.min_room_width_m must be in [1.2, 20]")
        if not 0 <= self.angled_wall_prob <= 1 or not 0 <= self.chamfer_prob <= 1:
            raise ConfigError("ProceduralSceneConfig: probabilities must be in [0, 1]")
        if not 0.02 <= self.wall_thickness_m <= 0.5:
            raise ConfigError("ProceduralSceneConfig.wall_thickness_m must be in [0.02, 0.5]")
        if not 0.5 <= self.door_width_m <= self.min_room_width_m - 0.4:
            raise ConfigError(
                "ProceduralSceneConfig.door_width_m must be in [0.5, min_room_width_m - 0.4]"
            )
        if not 1.2 <= self.door_height_m < self.wall_height_m <= 10:
            raise ConfigError(
                "ProceduralSceneConfig: need 1.2 <= door_height_m < wall_height_m <= 10"
            )
        for name in ("furniture_per_room", "posters_per_room"):
            lo, hi = getattr(self, name)
            if not 0 <= lo <= hi <= 10:
                raise ConfigError(f"ProceduralSceneConfig.{name} must satisfy 0 <= lo <= hi <= 10")
        for name in ("texture_size", "photo_size"):
            s = getattr(self, name)
            if not (isinstance(s, int) and 16 <= s <= 4096 and s & (s - 1) == 0):
                raise ConfigError(
                    f"ProceduralSceneConfig.{name} must be a power of two in [16, 4096]"
                )
        if not 1 <= self.max_attempts <= 1000:
            raise ConfigError("ProceduralSceneConfig.max_attempts must be in [1, 1000]")

    def non_defaults(self) -> dict[str, Any]:
        """Fields that differ from the defaults (what a :class:`SceneRef` stores)."""
        default = ProceduralSceneConfig()
        out: dict[str, Any] = {}
        for name in self.__dataclass_fields__:
            value = getattr(self, name)
            if value != getattr(default, name):
                out[name] = list(value) if isinstance(value, tuple) else value
        return out

    @classmethod
    def from_params(cls, params: dict[str, Any]) -> ProceduralSceneConfig:
        """Inverse of :meth:`non_defaults`.

        Raises:
            ConfigError: Unknown parameter names.
        """
        unknown = set(params) - set(cls.__dataclass_fields__)
        if unknown:
            raise ConfigError(f"unknown ProceduralSceneConfig parameters: {sorted(unknown)}")
        kwargs: dict[str, Any] = {
            k: tuple(v) if isinstance(v, list) else v for k, v in params.items()
        }
        return cls(**kwargs)


def _split_convex(
    poly: NDArray[np.float64], point: NDArray[np.float64], normal: NDArray[np.float64]
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]] | None:
    """Split a convex CCW polygon by the line through ``point`` with ``normal``.

    Returns ``(left, right, segment)`` with ``segment`` (2, 2) the cut, or None.
    """
    d = (poly - point) @ normal
    pos, neg, cut = [], [], []
    n = len(poly)
    for k in range(n):
        a, b = poly[k], poly[(k + 1) % n]
        da, db = d[k], d[(k + 1) % n]
        if da >= 0:
            pos.append(a)
        if da <= 0:
            neg.append(a)
        if (da > 0 > db) or (da < 0 < db):
            p = a + (b - a) * (da / (da - db))
            pos.append(p)
            neg.append(p)
            cut.append(p)
        elif da == 0:
            cut.append(a)
    if len(pos) < 3 or len(neg) < 3 or len(cut) != 2:
        return None
    return np.asarray(pos), np.asarray(neg), np.asarray(cut)


def _polygon_area(poly: NDArray[np.float64]) -> float:
    x, y = poly[:, 0], poly[:, 1]
    return 0.5 * float(np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y))


def _min_width(poly: NDArray[np.float64]) -> float:
    """Smallest width of a convex polygon (over its edge normals)."""
    best = math.inf
    n = len(poly)
    for k in range(n):
        e = poly[(k + 1) % n] - poly[k]
        ln = float(np.linalg.norm(e))
        if ln < 1e-9:
            continue
        nrm = np.array([-e[1], e[0]]) / ln
        proj = poly @ nrm
        best = min(best, float(proj.max() - proj.min()))
    return best


def _inside_convex(poly: NDArray[np.float64], pts: NDArray[np.float64], margin: float) -> bool:
    """Whether all ``pts`` lie inside the CCW convex polygon by at least ``margin``."""
    n = len(poly)
    for k in range(n):
        a, b = poly[k], poly[(k + 1) % n]
        e = b - a
        ln = float(np.linalg.norm(e))
        if ln < 1e-9:
            continue
        inward = np.array([-e[1], e[0]]) / ln
        if np.any((pts - a) @ inward < margin):
            return False
    return True


@dataclass
class _Wall:
    a: NDArray[np.float64]
    b: NDArray[np.float64]
    door_t: float | None  # door centre as a distance from a along the wall


class ProceduralScene(Scene):
    """A generated multi-room apartment (see the module docstring).

    Example:
        >>> scene = ProceduralScene(seed=3)              # doctest: +SKIP
        >>> len(scene.objects) > 0                       # doctest: +SKIP
        True

    Args:
        seed: Layout and texture seed; the same seed gives the same scene.
        config: Generation parameters.

    Raises:
        DegenerateInputError: No connected layout was found in ``max_attempts`` tries.
    """

    def __init__(self, seed: int, config: ProceduralSceneConfig | None = None) -> None:
        if not isinstance(seed, (int, np.integer)) or seed < 0:
            raise ConfigError(f"seed must be a non-negative integer, got {seed!r}")
        cfg = config if config is not None else ProceduralSceneConfig()
        if not isinstance(cfg, ProceduralSceneConfig):
            raise ConfigError("config must be a ProceduralSceneConfig")
        self.config = cfg
        self.seed = int(seed)
        photos = tx.PhotoSource(cfg.photo_size) if cfg.use_photos else None
        last_reason = ""
        for attempt in range(cfg.max_attempts):
            rng = np.random.default_rng([self.seed, attempt, 0xA11])
            built = _generate(rng, cfg, photos)
            super().__init__(
                vertices=built.vertices,
                triangles=built.triangles,
                tri_uv=built.tri_uv,
                tri_texture=built.tri_texture,
                textures=built.textures,
                tri_color=built.tri_color,
                tri_object=built.tri_object,
                objects=built.objects,
                floor_z=0.0,
                ref=SceneRef("procedural", seed=self.seed, params=cfg.non_defaults()),
                name=f"procedural-{self.seed}",
                info=dict(built.info, attempt=attempt),
            )
            if not cfg.check_connectivity:
                return
            ok, last_reason = _rooms_connected(self)
            if ok:
                return
            self.cache.clear()
        raise DegenerateInputError(
            f"ProceduralScene(seed={seed}): no connected layout in {cfg.max_attempts} attempts "
            f"({last_reason})"
        )


def _rooms_connected(scene: Scene) -> tuple[bool, str]:
    from anyimagenav.sim.base import AgentBodyConfig
    from anyimagenav.sim.navigability import navigability_for

    nav = navigability_for(scene, AgentBodyConfig())
    rooms = scene.info.get("rooms", [])
    comp = nav.largest_component()
    if not comp.any():
        return False, "no navigable cells"
    for k, poly in enumerate(rooms):
        mask = nav.cells_in_polygon(np.asarray(poly))
        if not (mask & comp).any():
            return False, f"room {k} is not reachable"
    return True, ""


def _generate(
    rng: np.random.Generator,
    cfg: ProceduralSceneConfig,
    photos: tx.PhotoSource | None,
) -> Scene:
    width = rng.uniform(*cfg.width_range_m)
    depth = rng.uniform(*cfg.depth_range_m)
    outline = np.array(
        [
            [-width / 2, -depth / 2],
            [width / 2, -depth / 2],
            [width / 2, depth / 2],
            [-width / 2, depth / 2],
        ]
    )
    # Chamfer up to two corners: angled exterior walls.
    for corner in rng.permutation(4)[:2]:
        if rng.random() >= cfg.chamfer_prob:
            continue
        c = np.array([[-1, -1], [1, -1], [1, 1], [-1, 1]])[corner] * np.array(
            [width / 2, depth / 2]
        )
        la, lb = rng.uniform(1.0, min(2.5, width / 4)), rng.uniform(1.0, min(2.5, depth / 4))
        dir_x = -np.sign(c[0])
        dir_y = -np.sign(c[1])
        cut = _split_convex(
            outline,
            c + np.array([dir_x * la, 0.0]),
            _unit(np.array([dir_x / la, dir_y / lb])),
        )
        if cut is not None:
            outline = cut[0]
    # Binary space partition with walls at arbitrary angles.
    target = int(rng.integers(cfg.min_rooms, cfg.max_rooms + 1))
    rooms = [outline]
    walls: list[_Wall] = []
    tries = 0
    while len(rooms) < target and tries < 200:
        tries += 1
        areas = [_polygon_area(r) for r in rooms]
        k = int(np.argmax(np.asarray(areas) * rng.uniform(0.7, 1.0, len(areas))))
        poly = rooms[k]
        ext = poly.max(axis=0) - poly.min(axis=0)
        base_angle = 0.0 if ext[0] > ext[1] else math.pi / 2  # normal along the long side
        if rng.random() < cfg.angled_wall_prob:
            base_angle += rng.uniform(-math.radians(35), math.radians(35))
        normal = np.array([math.cos(base_angle), math.sin(base_angle)])
        proj = poly @ normal
        lo, hi = proj.min(), proj.max()
        frac = rng.uniform(0.35, 0.65)
        point = poly.mean(axis=0) + normal * ((lo + (hi - lo) * frac) - poly.mean(axis=0) @ normal)
        split = _split_convex(poly, point, normal)
        if split is None:
            continue
        left, right, seg = split
        if min(_min_width(left), _min_width(right)) < cfg.min_room_width_m:
            continue
        seg_len = float(np.linalg.norm(seg[1] - seg[0]))
        margin = cfg.door_width_m / 2 + 0.35
        if seg_len < 2 * margin:
            continue
        # The new wall's ends must not fall into an existing doorway.
        if any(_end_in_door(w, p, cfg.door_width_m / 2 + 0.3) for w in walls for p in seg):
            continue
        door_t = float(rng.uniform(margin, seg_len - margin))
        walls.append(_Wall(seg[0].copy(), seg[1].copy(), door_t))
        rooms[k : k + 1] = [left, right]
    rooms = [r if _polygon_area(r) > 0 else r[::-1] for r in rooms]
    exterior = [
        _Wall(outline[k].copy(), outline[(k + 1) % len(outline)].copy(), None)
        for k in range(len(outline))
    ]

    mb = MeshBuilder()
    ts = cfg.texture_size
    trng = np.random.default_rng(rng.integers(0, 2**63))
    wall_tex = [
        mb.add_texture(tx.noise_texture(ts, trng, trng.uniform(0.55, 0.95, 3))),
        mb.add_texture(tx.brick_texture(ts, trng)),
        mb.add_texture(tx.wallpaper_texture(ts, trng, trng.uniform(0.5, 0.9, 3))),
        mb.add_texture(tx.noise_texture(ts, trng, trng.uniform(0.4, 0.8, 3), 0.5)),
        mb.add_texture(tx.wallpaper_texture(ts, trng, trng.uniform(0.4, 0.9, 3))),
    ]
    floor_tex = [
        mb.add_texture(tx.wood_texture(ts, trng)),
        mb.add_texture(tx.tile_texture(ts, trng)),
        mb.add_texture(tx.fabric_texture(ts, trng, trng.uniform(0.2, 0.7, 3))),
        mb.add_texture(tx.wood_texture(ts, trng, (0.7, 0.5, 0.3))),
    ]
    wood_tex = mb.add_texture(tx.wood_texture(ts, trng, (0.45, 0.28, 0.15)))
    furn_tex = [
        wood_tex,
        mb.add_texture(tx.fabric_texture(ts, trng, trng.uniform(0.2, 0.8, 3))),
        mb.add_texture(tx.fabric_texture(ts, trng, trng.uniform(0.2, 0.8, 3))),
        mb.add_texture(tx.noise_texture(ts, trng, trng.uniform(0.3, 0.9, 3), 0.4)),
    ]
    ceil_tex = mb.add_texture(tx.noise_texture(ts, trng, (0.92, 0.92, 0.9), 0.15))
    room_wall = [wall_tex[int(rng.integers(len(wall_tex)))] for _ in rooms]
    room_floor = [floor_tex[int(rng.integers(len(floor_tex)))] for _ in rooms]

    h, t = cfg.wall_height_m, cfg.wall_thickness_m

    def room_at(p: NDArray[np.float64]) -> int:
        for k, r in enumerate(rooms):
            if _inside_convex(r, p[None, :], 0.0):
                return k
        return -1

    def side_tex(a: NDArray[np.float64], b: NDArray[np.float64], side: float) -> int:
        e = _unit(b - a)
        nrm = np.array([-e[1], e[0]]) * side
        k = room_at((a + b) / 2 + nrm * (t / 2 + 0.2))
        return room_wall[k] if k >= 0 else wall_tex[0]

    for wall in exterior + walls:
        pieces: list[tuple[float, float, float, float]] = []  # (s0, s1, z0, z1)
        length = float(np.linalg.norm(wall.b - wall.a))
        if wall.door_t is None:
            pieces.append((-t / 2, length + t / 2, 0.0, h))
        else:
            d0, d1 = wall.door_t - cfg.door_width_m / 2, wall.door_t + cfg.door_width_m / 2
            pieces += [
                (-t / 2, d0, 0.0, h),
                (d1, length + t / 2, 0.0, h),
                (d0, d1, cfg.door_height_m, h),
            ]
        e = _unit(wall.b - wall.a)
        left_t, right_t = side_tex(wall.a, wall.b, 1.0), side_tex(wall.a, wall.b, -1.0)
        for s0, s1, z0, z1 in pieces:
            centre = wall.a + e * (s0 + s1) / 2
            # Side order of add_box: -width (right of e), +length end, +width (left), -length end.
            mb.add_box(
                centre,
                (s1 - s0, t),
                math.atan2(e[1], e[0]),
                z0,
                z1,
                right_t,
                1.0,
                side_textures=[right_t, right_t, left_t, left_t],
            )
    for k, r in enumerate(rooms):
        mb.add_polygon(r, 0.0, room_floor[k], 1.5)
    mb.add_polygon(outline[::-1], h, ceil_tex, 2.0)

    doors = [
        wall.a + _unit(wall.b - wall.a) * wall.door_t for wall in walls if wall.door_t is not None
    ]
    placed: list[tuple[NDArray[np.float64], float]] = []  # (centre, radius) of placed footprints
    names = photos.names if photos is not None else ()
    # Each photograph is used at most once per scene (repeats confuse matching).
    queue = [names[int(k)] for k in rng.permutation(len(names))]
    used_photos = 0
    for room in rooms:
        _furnish_room(mb, rng, cfg, room, doors, placed, furn_tex, wood_tex)
        n_posters = int(rng.integers(cfg.posters_per_room[0], cfg.posters_per_room[1] + 1))
        for _ in range(n_posters):
            img, label = None, "procedural"
            while queue and img is None and photos is not None:
                label = queue.pop(0)
                img = photos.get(label)
            if img is None:
                label = "procedural"
                img = tx.procedural_photo(
                    cfg.photo_size, np.random.default_rng(rng.integers(0, 2**63))
                )
            if _place_poster(mb, rng, cfg, room, doors, placed, img, label):
                used_photos += label != "procedural"
            elif label != "procedural":
                queue.insert(0, label)  # not placed: offer it to the next poster

    info = {
        "rooms": [r.tolist() for r in rooms],
        "outline": outline.tolist(),
        "doors": [d.tolist() for d in doors],
        "photos": "skimage.data"
        if photos is not None and photos.available
        else "procedural (scikit-image not installed or use_photos=False)",
        "n_photos": int(used_photos),
    }
    return mb.build(info=info)


def _unit(v: NDArray[np.float64]) -> NDArray[np.float64]:
    n = float(np.linalg.norm(v))
    if n < 1e-12:
        raise DegenerateInputError("zero-length direction")
    out: NDArray[np.float64] = v / n
    return out


def _end_in_door(wall: _Wall, p: NDArray[np.float64], half: float) -> bool:
    if wall.door_t is None:
        return False
    e = _unit(wall.b - wall.a)
    door = wall.a + e * wall.door_t
    return bool(np.linalg.norm(p - door) < half)


def _edge_frames(
    room: NDArray[np.float64],
) -> list[tuple[NDArray[np.float64], NDArray[np.float64], float]]:
    """(start, unit direction, length) of each CCW room edge; inward normal is left of it."""
    out = []
    for k in range(len(room)):
        a, b = room[k], room[(k + 1) % len(room)]
        ln = float(np.linalg.norm(b - a))
        if ln > 1e-6:
            out.append((a, (b - a) / ln, ln))
    return out


def _far_from_doors(
    pts: NDArray[np.float64], doors: list[NDArray[np.float64]], dist: float
) -> bool:
    return all(float(np.min(np.linalg.norm(pts - d, axis=1))) >= dist for d in doors)


def _free(
    centre: NDArray[np.float64], radius: float, placed: list[tuple[NDArray[np.float64], float]]
) -> bool:
    return all(float(np.linalg.norm(centre - c)) >= radius + r for c, r in placed)


_FURNITURE = (
    # category, length range, depth range, height range
    ("table", (0.9, 1.6), (0.6, 0.9), (0.7, 0.78)),
    ("cabinet", (0.6, 1.4), (0.4, 0.6), (0.6, 1.9)),
    ("sofa", (1.4, 2.0), (0.8, 0.95), (0.75, 0.9)),
    ("bed", (1.9, 2.1), (1.0, 1.6), (0.45, 0.6)),
    ("shelf", (0.8, 1.2), (0.3, 0.4), (1.6, 2.0)),
    ("wall_shelf", (0.8, 1.4), (0.25, 0.35), (1.35, 1.45)),
)


def _furnish_room(
    mb: MeshBuilder,
    rng: np.random.Generator,
    cfg: ProceduralSceneConfig,
    room: NDArray[np.float64],
    doors: list[NDArray[np.float64]],
    placed: list[tuple[NDArray[np.float64], float]],
    furn_tex: list[int],
    wood_tex: int,
) -> None:
    n = int(rng.integers(cfg.furniture_per_room[0], cfg.furniture_per_room[1] + 1))
    edges = _edge_frames(room)
    t = cfg.wall_thickness_m
    for _ in range(n):
        for _try in range(30):
            cat, lr, dr, hr = _FURNITURE[int(rng.integers(len(_FURNITURE)))]
            length, dep, hgt = rng.uniform(*lr), rng.uniform(*dr), rng.uniform(*hr)
            a, e, ln = edges[int(rng.integers(len(edges)))]
            inward = np.array([-e[1], e[0]])
            free_table = cat == "table" and rng.random() < 0.6
            if free_table:
                # A table in the open: anywhere inside the room, any heading.
                lo, hi = room.min(axis=0), room.max(axis=0)
                centre = rng.uniform(lo, hi)
                yaw = float(rng.uniform(0, math.pi))
            else:
                if ln < length + 0.4:
                    continue
                s = rng.uniform(length / 2 + 0.2, ln - length / 2 - 0.2)
                centre = a + e * s + inward * (t / 2 + dep / 2 + 0.03)
                yaw = math.atan2(e[1], e[0])
            ax = np.array([math.cos(yaw), math.sin(yaw)])
            ay = np.array([-ax[1], ax[0]])
            corners = np.array(
                [
                    centre + sx * ax * length / 2 + sy * ay * dep / 2
                    for sx in (-1, 1)
                    for sy in (-1, 1)
                ]
            )
            if not _inside_convex(room, corners, t / 2 + 0.01):
                continue
            radius = 0.5 * math.hypot(length, dep)
            if not _far_from_doors(corners, doors, cfg.door_width_m + 0.3):
                continue
            if not _far_from_doors(centre[None, :], doors, radius + cfg.door_width_m):
                continue
            if cat != "wall_shelf" and not _free(centre, radius, placed):
                continue
            obj_id = f"{cat}_{len(mb.objects)}"
            z0 = 0.0 if cat != "wall_shelf" else hgt - 0.05
            z1 = hgt
            obj = mb.add_object(
                SceneObject(
                    object_id=obj_id,
                    category=cat,
                    center_xyz=(float(centre[0]), float(centre[1]), (z0 + z1) / 2),
                    size_xyz=(float(length), float(dep), float(z1 - z0)),
                    yaw_rad=float(yaw),
                    front_xy=None if free_table else (float(inward[0]), float(inward[1])),
                )
            )
            tex = furn_tex[int(rng.integers(len(furn_tex)))]
            if cat == "table":
                # Top and four legs: blocks the body band, the floor stays visible under it.
                mb.add_box(centre, (length, dep), yaw, hgt - 0.05, hgt, wood_tex, 0.8, obj=obj)
                for sx in (-1, 1):
                    for sy in (-1, 1):
                        leg = centre + sx * ax * (length / 2 - 0.06) + sy * ay * (dep / 2 - 0.06)
                        mb.add_box(leg, (0.05, 0.05), yaw, 0.0, hgt - 0.05, wood_tex, 0.8, obj=obj)
            elif cat == "sofa":
                mb.add_box(centre, (length, dep), yaw, 0.0, 0.45, tex, 0.5, obj=obj)
                back = centre - ay * (dep / 2 - 0.1)
                mb.add_box(back, (length, 0.2), yaw, 0.45, hgt, tex, 0.5, obj=obj)
            elif cat == "shelf":
                mb.add_box(centre, (length, dep), yaw, 0.0, hgt, wood_tex, 0.8, obj=obj)
                # Books: coloured blocks on the front face make it distinctive.
                for _ in range(int(rng.integers(6, 14))):
                    bx = rng.uniform(-length / 2 + 0.05, length / 2 - 0.05)
                    bz = rng.uniform(0.2, hgt - 0.3)
                    col = tuple(int(c) for c in rng.integers(30, 255, 3))
                    p = centre + ax * bx + ay * (dep / 2 + 0.01)
                    mb.add_box(
                        p, (0.04 + 0.04 * rng.random(), 0.02), yaw, bz, bz + 0.25, -1, 1.0, col, obj
                    )
            else:
                mb.add_box(centre, (length, dep), yaw, z0, z1, tex, 0.6, obj=obj)
            if cat != "wall_shelf":
                placed.append((centre, radius))
            break


def _place_poster(
    mb: MeshBuilder,
    rng: np.random.Generator,
    cfg: ProceduralSceneConfig,
    room: NDArray[np.float64],
    doors: list[NDArray[np.float64]],
    placed: list[tuple[NDArray[np.float64], float]],
    image: NDArray[np.uint8],
    label: str,
) -> bool:
    edges = _edge_frames(room)
    t = cfg.wall_thickness_m
    for _try in range(30):
        a, e, ln = edges[int(rng.integers(len(edges)))]
        w = rng.uniform(0.6, 1.2)
        hgt = w * rng.uniform(0.6, 1.2)
        if ln < w + 0.6:
            continue
        s = rng.uniform(w / 2 + 0.3, ln - w / 2 - 0.3)
        inward = np.array([-e[1], e[0]])
        centre = a + e * s + inward * (t / 2 + 0.012)
        ends = np.array([centre - e * w / 2, centre + e * w / 2])
        if not _far_from_doors(ends, doors, cfg.door_width_m / 2 + 0.2) or not _far_from_doors(
            centre[None, :], doors, w / 2 + cfg.door_width_m / 2 + 0.2
        ):
            continue
        # Keep posters clear of tall furniture standing in front of them.
        if not _free(centre, w / 2, [(c, r) for c, r in placed]):
            continue
        zc = rng.uniform(1.25, 1.6)
        tex = mb.add_texture(image)
        obj = mb.add_object(
            SceneObject(
                object_id=f"poster_{len(mb.objects)}",
                category="poster",
                center_xyz=(float(centre[0]), float(centre[1]), float(zc)),
                size_xyz=(float(w), 0.01, float(hgt)),
                yaw_rad=float(math.atan2(e[1], e[0])),
                front_xy=(float(inward[0]), float(inward[1])),
                source=label,
            )
        )
        # Seen from inside the room the wall runs right-to-left along e, so the
        # poster's left edge is at +e.
        left, right = centre + e * w / 2, centre - e * w / 2
        corners = [
            [left[0], left[1], zc + hgt / 2],
            [right[0], right[1], zc + hgt / 2],
            [right[0], right[1], zc - hgt / 2],
            [left[0], left[1], zc - hgt / 2],
        ]
        mb.add_quad(corners, tex, (1.0, 1.0), obj=obj)
        return True
    return False


def scene_from_ref(ref: SceneRef | dict[str, Any], *, cache_dir: str | None = None) -> Scene:
    """Rebuild the scene an episode refers to.

    Raises:
        ConfigError: ``kind == "memory"`` (the scene was built in code and cannot be rebuilt).
    """
    r = SceneRef.from_dict(ref) if isinstance(ref, dict) else ref
    if r.kind == "procedural":
        assert r.seed is not None  # guaranteed by SceneRef.__post_init__
        return ProceduralScene(r.seed, ProceduralSceneConfig.from_params(r.params))
    if r.kind == "file":
        from anyimagenav.sim.scene_io import load_scene

        assert r.path is not None
        scene: Scene = load_scene(r.path, cache_dir=cache_dir)
        return scene
    raise ConfigError("scene_from_ref: an in-memory scene cannot be rebuilt; pass the Scene itself")
