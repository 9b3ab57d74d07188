"""The procedural apartment generator.

:class:`ProceduralScene` builds multi-room apartments: a convex outline with
chamfered (angled) corners, split by walls at arbitrary angles (binary space
partition) with a doorway in every interior wall, furniture (tables on legs,
cabinets, sofas, beds, shelves, a wall shelf above the body; see
:mod:`anyimagenav.sim.furnishing`), and posters textured with real
photographs from ``skimage.data``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from anyimagenav.errors import ConfigError, DegenerateInputError
from anyimagenav.sim import textures as tx
from anyimagenav.sim.base import AgentBodyConfig
from anyimagenav.sim.furnishing import furnish_room, inside_convex, place_poster
from anyimagenav.sim.mesh_builder import MeshBuilder
from anyimagenav.sim.navigability import navigability_for
from anyimagenav.sim.scene import Scene, SceneRef

__all__ = ["ProceduralScene", "ProceduralSceneConfig"]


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
    palette_seed: int | None = None
    """Appearance variant: None draws the wall, floor, furniture and ceiling textures
    from the layout's random stream (the original scenes); an integer draws them from
    their own stream seeded with ``(seed, palette_seed)``, so the same layout gets
    other colours and patterns (the layout, furniture and posters are unchanged)."""
    wall_tile_m: float = 1.0
    """Metres of wall per texture tile (the period of a repeating wall pattern)."""
    floor_tile_m: float = 1.5
    """Metres of floor per texture tile."""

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
        if self.palette_seed is not None and not (
            isinstance(self.palette_seed, int)
            and not isinstance(self.palette_seed, bool)
            and self.palette_seed >= 0
        ):
            raise ConfigError(
                "ProceduralSceneConfig.palette_seed must be None or a non-negative integer, "
                f"got {self.palette_seed!r}"
            )
        for name in ("wall_tile_m", "floor_tile_m"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and 0.1 <= v <= 10.0):
                raise ConfigError(f"ProceduralSceneConfig.{name} must be in [0.1, 10] m, got {v!r}")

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
            built = _generate(rng, cfg, photos, (self.seed, attempt))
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
    seed_attempt: tuple[int, int] = (0, 0),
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
    texture_seed = rng.integers(0, 2**63)  # drawn always: the layout stream stays the same
    if cfg.palette_seed is None:
        trng = np.random.default_rng(texture_seed)
    else:
        trng = np.random.default_rng([seed_attempt[0], seed_attempt[1], cfg.palette_seed, 0x7E7])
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
            if inside_convex(r, p[None, :], 0.0):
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
                cfg.wall_tile_m,
                side_textures=[right_t, right_t, left_t, left_t],
            )
    for k, r in enumerate(rooms):
        mb.add_polygon(r, 0.0, room_floor[k], cfg.floor_tile_m)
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
        furnish_room(
            mb,
            rng,
            room,
            doors,
            placed,
            furn_tex,
            wood_tex,
            furniture_per_room=cfg.furniture_per_room,
            wall_thickness_m=cfg.wall_thickness_m,
            door_width_m=cfg.door_width_m,
        )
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
            if place_poster(
                mb,
                rng,
                room,
                doors,
                placed,
                img,
                label,
                wall_thickness_m=cfg.wall_thickness_m,
                door_width_m=cfg.door_width_m,
            ):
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
