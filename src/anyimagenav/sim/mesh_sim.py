"""The built-in CPU simulator: ray-cast RGB-D rendering of a textured mesh and
Habitat-like cylinder motion with sliding.

Rendering casts one ray per pixel centre with open3d's ``RaycastingScene``
(Embree on the CPU). Rays have ``z = 1`` in the camera frame, so ``t_hit`` is
the z-depth itself: pixel ``(i, j)`` looks along
``((j + 0.5 - cx) / fx, (i + 0.5 - cy) / fy, 1)``, exactly the
:class:`~anyimagenav.types.CameraIntrinsics` convention. Colours come from the
hit triangle's texture (a mip level chosen from the pixel's footprint so that
distant textures do not alias) or its flat / per-vertex colour, times a fixed
Lambert term (a world-fixed light, so shading is the same from every view).

Per-frame maths is elementwise numpy on purpose: BLAS matrix products right
after an open3d ray cast were measured 20-70x slower on 2 cores (thread
oversubscription; ``docs/design`` section 5).

Motion: the body is a vertical cylinder. A displacement is applied in
sub-steps shorter than half the radius; a sub-step that ends closer than the
radius to the body-band obstacles is pushed back out along the contact
normal, which projects the blocked part of the displacement on the obstacle's
tangent (sliding along a wall of any angle). The agent never ends a step
closer to an obstacle than its radius. ``collided`` follows habitat-sim: the
squared distance moved (+1e-5) is less than the squared distance commanded.

Limitations: the agent walks on one storey per episode (the floor found under
the start point); an episode whose goal lies on another storey (a few
multi-storey Gibson episodes cross stairs) is rejected at ``reset``. Texture
lookup is nearest-texel within the chosen mip level (no bilinear or
anisotropic filtering); there are no shadows, lights or reflections.
"""

from __future__ import annotations

import math
import os
import zlib
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from anyimagenav._optional import require
from anyimagenav._validate import as_array, as_pose
from anyimagenav.actions import AgentAction, DiscreteAction, MoveBy
from anyimagenav.errors import ConfigError, DegenerateInputError
from anyimagenav.sim.base import (
    AgentState,
    GoalImage,
    SimConfig,
    camera_world_from_cam,
    check_action,
)
from anyimagenav.sim.navigability import Navigability, navigability_for
from anyimagenav.sim.scenes import Scene, SceneRef
from anyimagenav.sim.textures import TextureAtlas
from anyimagenav.types import CameraIntrinsics, Observation

if TYPE_CHECKING:
    from anyimagenav.sim.episodes import Episode

__all__ = ["MeshSimulator", "RaycastRenderer", "move_body"]

# Light direction for the view-independent Lambert term.
_LIGHT = np.array([0.35, 0.55, 0.76]) / np.linalg.norm([0.35, 0.55, 0.76])
_AMBIENT = 0.62
# How far outside the radius a pushed-out body is placed (metres).
_CONTACT_MARGIN = 1e-4
# habitat-sim's collision tolerance on squared distances.
_HABITAT_COLLISION_EPS = 1e-5


class RaycastRenderer:
    """Renders RGB (uint8) and z-depth (float32) images of a :class:`Scene`.

    Every triangle samples the mip-mapped texture atlas; untextured triangles
    point at one texel of a palette tile holding their flat colour, so the
    per-pixel path has no branches (meshes with per-vertex colours interpolate
    those instead).

    Args:
        scene: The scene (its texture atlas is built once and cached on it).
        nthreads: Threads for the ray cast (0 = open3d's default, all cores).
    """

    def __init__(self, scene: Scene, nthreads: int = 0) -> None:
        o3d = require("open3d", extra="core", purpose="the built-in mesh simulator")
        if not isinstance(nthreads, int) or nthreads < 0:
            raise ConfigError(f"nthreads must be a non-negative integer, got {nthreads!r}")
        self._o3d = o3d
        self.nthreads = nthreads
        self.scene = scene
        rs = o3d.t.geometry.RaycastingScene()
        rs.add_triangles(
            o3d.core.Tensor(scene.vertices), o3d.core.Tensor(scene.triangles.astype(np.uint32))
        )
        self._rs = rs
        v = scene.vertices.astype(np.float64)
        tri = v[scene.triangles]
        nrm = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
        area2 = np.linalg.norm(nrm, axis=1)
        unit = nrm / np.maximum(area2, 1e-30)[:, None]
        n_tri = scene.num_triangles
        tex = scene.tri_texture
        has_tex = tex >= 0
        self._use_vertex_colors = scene.vertex_colors is not None and not has_tex.all()
        key = ("atlas",)
        cached = scene.cache.get(key)
        if cached is None:
            palette, pal_index = _palette(scene.tri_color[~has_tex])
            atlas = TextureAtlas.build([*scene.textures, palette])
            cached = (atlas, pal_index)
            scene.cache[key] = cached
        self.atlas: TextureAtlas = cached[0]
        pal_idx: NDArray[np.int64] = cached[1]
        pal_id = len(scene.textures)
        pal_size = int(self.atlas.tile_size[pal_id])
        # Per-triangle integer data: tile x0, y0, side, highest usable mip level.
        ti = np.zeros((n_tri, 4), dtype=np.int64)
        t_ok = np.where(has_tex, tex, 0)
        ti[:, 0] = np.where(has_tex, self.atlas.tile_x0[t_ok], 0)
        ti[:, 1] = np.where(has_tex, self.atlas.tile_y0[t_ok], 0)
        ti[:, 2] = np.where(has_tex, self.atlas.tile_size[t_ok], 1)
        ti[:, 3] = np.where(
            has_tex,
            np.minimum(
                np.log2(np.maximum(ti[:, 2], 1)).astype(np.int64), self.atlas.num_levels - 1
            ),
            0,
        )
        flat_rows = np.nonzero(~has_tex)[0]
        ti[flat_rows, 0] = self.atlas.tile_x0[pal_id] + pal_idx % pal_size
        ti[flat_rows, 1] = self.atlas.tile_y0[pal_id] + pal_idx // pal_size
        # Column 4: Lambert shade in 1/256 units, for integer shading.
        self._tri_int = np.zeros((n_tri, 5), dtype=np.int32)
        self._tri_int[:, :4] = ti
        # Per-triangle float data: uv0, uv1 - uv0, uv2 - uv0, unit normal, plane offset,
        # texel density (texels per metre), Lambert shade.
        tf = np.zeros((n_tri, 12), dtype=np.float64)
        uv = scene.tri_uv.astype(np.float64)
        uv[~has_tex] = 0.0
        tf[:, 0:2] = uv[:, 0]
        tf[:, 2:4] = uv[:, 1] - uv[:, 0]
        tf[:, 4:6] = uv[:, 2] - uv[:, 0]
        tf[:, 6:9] = unit
        tf[:, 9] = np.einsum("ij,ij->i", unit, tri[:, 0])
        size = ti[:, 2].astype(np.float64)
        uv_area2 = np.abs(tf[:, 2] * tf[:, 5] - tf[:, 3] * tf[:, 4]) * size * size
        tf[:, 10] = np.where(has_tex, np.sqrt(uv_area2 / np.maximum(area2, 1e-30)), 0.0)
        tf[:, 11] = _AMBIENT + (1 - _AMBIENT) * np.abs(unit @ _LIGHT)
        self._tri_float = tf.astype(np.float32)
        self._tri_int[:, 4] = np.round(tf[:, 11] * 256.0).astype(np.int32)
        if self.atlas.flat_rgb.shape[0] >= 2**31:
            raise ConfigError(
                "the texture atlas is too large (>= 2^31 texels); lower max_texture_size"
            )
        self._level_offsets = self.atlas.level_offsets.astype(np.int32)
        self._level_widths = self.atlas.level_widths.astype(np.int32)
        self._corner_colors = (
            scene.vertex_colors[scene.triangles].astype(np.float32)
            if self._use_vertex_colors and scene.vertex_colors is not None
            else None
        )
        self._has_tex = has_tex
        self._ray_cache: dict[tuple[Any, ...], tuple[NDArray[np.float32], ...]] = {}

    def _camera_rays(self, intr: CameraIntrinsics) -> tuple[NDArray[np.float32], ...]:
        key = (intr.fx, intr.fy, intr.cx, intr.cy, intr.width, intr.height)
        cached = self._ray_cache.get(key)
        if cached is None:
            j = np.arange(intr.width, dtype=np.float64) + 0.5
            i = np.arange(intr.height, dtype=np.float64) + 0.5
            dx = np.broadcast_to(((j - intr.cx) / intr.fx)[None, :], (intr.height, intr.width))
            dy = np.broadcast_to(((i - intr.cy) / intr.fy)[:, None], (intr.height, intr.width))
            dx32 = np.ascontiguousarray(dx.ravel(), dtype=np.float32)
            dy32 = np.ascontiguousarray(dy.ravel(), dtype=np.float32)
            norm = np.sqrt(dx32 * dx32 + dy32 * dy32 + 1.0).astype(np.float32)
            cached = (dx32, dy32, norm)
            if len(self._ray_cache) > 8:
                self._ray_cache.clear()
            self._ray_cache[key] = cached
        return cached

    def cast(
        self, world_from_cam: ArrayLike, intrinsics: CameraIntrinsics
    ) -> dict[str, NDArray[Any]]:
        """Raw ray cast: ``t_hit`` (z-depth, inf on a miss), ``primitive_ids`` and
        ``primitive_uvs`` (barycentric), flattened row-major (H*W, ...)."""
        pose = as_pose("world_from_cam", world_from_cam)
        dx, dy, _ = self._camera_rays(intrinsics)
        r = pose[:3, :3].astype(np.float32)
        n = dx.shape[0]
        rays = np.empty((n, 6), dtype=np.float32)
        rays[:, 0:3] = pose[:3, 3].astype(np.float32)
        # d_world = R @ (dx, dy, 1), written out elementwise (no BLAS, see module doc).
        for k in range(3):
            rays[:, 3 + k] = dx * r[k, 0] + dy * r[k, 1] + r[k, 2]
        res = self._rs.cast_rays(self._o3d.core.Tensor.from_numpy(rays), nthreads=self.nthreads)
        return {k: res[k].numpy() for k in ("t_hit", "primitive_ids", "primitive_uvs")}

    def render(
        self,
        world_from_cam: ArrayLike,
        intrinsics: CameraIntrinsics,
        *,
        mipmap: bool = True,
        supersample: int = 1,
    ) -> tuple[NDArray[np.uint8], NDArray[np.float32], NDArray[np.int64]]:
        """Render one RGB-D frame.

        Args:
            world_from_cam: (4, 4) camera pose (OpenCV axes).
            intrinsics: Pinhole intrinsics.
            mipmap: Choose texture mip levels by pixel footprint.
            supersample: Rays per pixel per axis; RGB is box-filtered.

        Returns:
            ``(rgb (H, W, 3) uint8, depth (H, W) float32 z-depth with inf on a miss,
            primitive (H, W) int64 triangle index or -1)``.
        """
        s = int(supersample)
        intr = (
            intrinsics if s == 1 else intrinsics.scaled(intrinsics.width * s, intrinsics.height * s)
        )
        pose = np.asarray(world_from_cam, dtype=np.float64)
        res = self.cast(world_from_cam, intr)
        t = res["t_hit"]
        hit = np.isfinite(t)
        all_hit = bool(hit.all())
        idx: NDArray[np.intp] = np.zeros(0, dtype=np.intp) if all_hit else np.flatnonzero(hit)
        prim_raw = res["primitive_ids"]
        pid = prim_raw if all_hit else np.take(prim_raw, idx)
        buv = res["primitive_uvs"] if all_hit else np.take(res["primitive_uvs"], idx, axis=0)
        tz = t if all_hit else np.take(t, idx)
        n = pid.shape[0]
        rgb_hit = np.zeros((n, 3), dtype=np.uint8)
        if n:
            # Per-triangle data by row gathers: np.take is several times faster than
            # fancy indexing, and a row is one cache line even on million-triangle
            # meshes; the channels are then used as strided views.
            f = np.take(self._tri_float, pid, axis=0).T
            ti = np.take(self._tri_int, pid, axis=0).T
            b1, b2 = buv[:, 0], buv[:, 1]
            if self._corner_colors is None or self._has_tex.any():
                u = f[0] + b1 * f[2] + b2 * f[4]
                v = f[1] + b1 * f[3] + b2 * f[5]
                if mipmap:
                    _, _, norm = self._camera_rays(intr)
                    o = pose[:3, 3].astype(np.float32)
                    # A pixel covers r / (f cos) metres of surface at range r = t |d|
                    # and incidence cos = |n . d| / |d|; since t |n . d| = h, the
                    # camera's distance to the triangle's plane, that is r^2 / (f h)
                    # metres, i.e. density * r^2 / (f h) texels.
                    h = np.abs(f[6] * o[0] + f[7] * o[1] + f[8] * o[2] - f[9])
                    rng_m = tz * (norm if all_hit else np.take(norm, idx))
                    # Grazing angles: cap the anisotropy at 1 / 0.15.
                    np.maximum(h, np.float32(0.15) * rng_m, out=h)
                    texels = rng_m * rng_m * f[10] / (np.float32(intr.fx) * h)
                    # Level = round(log2(texels)) = exponent of texels * sqrt(2), minus 1.
                    _, level = np.frexp(texels * np.float32(math.sqrt(2.0)))
                    level -= 1
                    np.maximum(level, 0, out=level)
                    np.minimum(level, ti[3], out=level)
                else:
                    level = np.zeros(n, dtype=np.int32)
                size = ti[2] >> level
                col = ((u - np.floor(u)) * size).astype(np.int32)
                np.minimum(col, size - 1, out=col)
                col += ti[0] >> level
                row = ((v - np.floor(v)) * size).astype(np.int32)
                np.minimum(row, size - 1, out=row)
                row += ti[1] >> level
                row *= np.take(self._level_widths, level)
                row += col
                row += np.take(self._level_offsets, level)
                rgb_hit = np.take(self.atlas.flat_rgb, row, axis=0)
            if self._corner_colors is not None:
                flat = ~self._has_tex[pid]
                cc = self._corner_colors[pid[flat]]
                w1, w2 = b1[flat, None], b2[flat, None]
                mixed = cc[:, 0] + w1 * (cc[:, 1] - cc[:, 0]) + w2 * (cc[:, 2] - cc[:, 0])
                rgb_hit = np.array(rgb_hit)
                rgb_hit[flat] = np.clip(mixed + 0.5, 0, 255).astype(np.uint8)
            # Lambert shade as an integer multiply (shade in 1/256 units, <= 256).
            shaded = rgb_hit.astype(np.uint16)
            shaded *= ti[4][:, None].astype(np.uint16)
            shaded >>= 8
            rgb_hit = shaded.astype(np.uint8)
        h_img, w_img = intrinsics.height, intrinsics.width
        if all_hit:
            rgb = rgb_hit
            prim = pid.astype(np.int64)
        else:
            rgb = np.zeros((t.shape[0], 3), dtype=np.uint8)
            rgb[idx] = rgb_hit
            prim = np.full(t.shape[0], -1, dtype=np.int64)
            prim[idx] = pid
        depth = np.array(t, dtype=np.float32)
        if s > 1:
            rgb_img = rgb.reshape(h_img, s, w_img, s, 3).mean(axis=(1, 3)) + 0.5
            c = (s - 1) // 2
            depth_img = depth.reshape(h_img, s, w_img, s)[:, c, :, c]
            prim_img = prim.reshape(h_img, s, w_img, s)[:, c, :, c]
        else:
            rgb_img = rgb.reshape(h_img, w_img, 3)
            depth_img = depth.reshape(h_img, w_img)
            prim_img = prim.reshape(h_img, w_img)
        out_rgb = rgb_img.astype(np.uint8)
        return out_rgb, np.ascontiguousarray(depth_img), np.ascontiguousarray(prim_img)


def _palette(colors: NDArray[np.uint8]) -> tuple[NDArray[np.uint8], NDArray[np.int64]]:
    """A square power-of-two tile holding the distinct flat colours, and each colour's
    texel index in it."""
    if colors.shape[0] == 0:
        return np.full((1, 1, 3), 200, dtype=np.uint8), np.zeros(0, dtype=np.int64)
    uniq, inverse = np.unique(colors, axis=0, return_inverse=True)
    side = 1
    while side * side < uniq.shape[0]:
        side *= 2
    tile = np.zeros((side * side, 3), dtype=np.uint8)
    tile[: uniq.shape[0]] = uniq
    return tile.reshape(side, side, 3), inverse.reshape(-1).astype(np.int64)


def move_body(
    nav: Navigability,
    start_xy: NDArray[np.float64],
    delta_xy: NDArray[np.float64],
    *,
    allow_sliding: bool = True,
) -> tuple[NDArray[np.float64], bool]:
    """Move the body cylinder by ``delta_xy`` from ``start_xy`` with collisions.

    Args:
        nav: Navigability of the scene for the body (clearance and floor queries).
        start_xy: (2,) start position.
        delta_xy: (2,) commanded displacement.
        allow_sliding: Slide along obstacles; otherwise stop at the first contact.

    Returns:
        ``(end_xy, collided)``; the end is never closer than the radius to an
        obstacle and always has floor under it.
    """
    radius = nav.body.radius_m
    start = np.asarray(start_xy, dtype=np.float64)
    delta = np.asarray(delta_xy, dtype=np.float64)
    total = float(np.hypot(delta[0], delta[1]))
    if total < 1e-12:
        return start.copy(), False
    n_sub = max(1, math.ceil(total / (0.5 * radius)))
    step = delta / n_sub
    pos = start.copy()
    z_prev = nav.floor_at(pos[None, :])[0]
    for _ in range(n_sub):
        nxt = _resolve(nav, pos, pos + step, radius, allow_sliding)
        if nxt is None:
            break
        z = nav.floor_at(nxt[None, :])[0]
        if not math.isfinite(z) or (
            math.isfinite(z_prev) and abs(z - z_prev) > nav.body.max_climb_m
        ):
            break
        pos, z_prev = nxt, z
    moved2 = float(np.sum((pos - start) ** 2))
    collided = moved2 + _HABITAT_COLLISION_EPS < total * total
    return pos, collided


def _resolve(
    nav: Navigability,
    pos: NDArray[np.float64],
    target: NDArray[np.float64],
    radius: float,
    allow_sliding: bool,
) -> NDArray[np.float64] | None:
    q: NDArray[np.float64] = np.array(target, dtype=np.float64)
    for _ in range(6):
        dist, cp = nav.clearance(q[None, :])
        d = float(dist[0])
        if d >= radius:
            # Both ends clear by the radius and closer than 2 radii: the segment
            # between them cannot cross an obstacle.
            if float(np.linalg.norm(q - pos)) >= 1.98 * radius:
                return None
            return q
        if not allow_sliding:
            return _last_clear(nav, pos, target, radius)
        if d < 1e-9:
            return None  # on the obstacle: no contact normal to slide along
        q = np.asarray(cp[0] + (q - cp[0]) / d * (radius + _CONTACT_MARGIN), dtype=np.float64)
    dist, _ = nav.clearance(q[None, :])
    if float(dist[0]) >= radius and float(np.linalg.norm(q - pos)) < 1.98 * radius:
        return q
    return None


def _last_clear(
    nav: Navigability, pos: NDArray[np.float64], target: NDArray[np.float64], radius: float
) -> NDArray[np.float64] | None:
    lo, hi = 0.0, 1.0
    for _ in range(20):
        mid = 0.5 * (lo + hi)
        if float(nav.clearance((pos + (target - pos) * mid)[None, :])[0][0]) >= radius:
            lo = mid
        else:
            hi = mid
    if lo <= 0.0:
        return None
    out: NDArray[np.float64] = pos + (target - pos) * lo
    return out


def _same_scene(a: SceneRef, b: SceneRef) -> bool:
    """Whether two references can name the same scene (in-memory scenes match anything;
    file scenes match by file name, since datasets store relative paths)."""
    if a.kind == "memory" or b.kind == "memory":
        return True
    if a.kind != b.kind:
        return False
    if a.kind == "procedural":
        return (a.seed, a.params) == (b.seed, b.params)
    return os.path.basename(str(a.path)) == os.path.basename(str(b.path))


class MeshSimulator:
    """The built-in simulator over any triangle mesh (see the module docstring).

    Example:
        >>> from anyimagenav.sim import MeshSimulator, ProceduralScene, generate_episodes
        >>> scene = ProceduralScene(seed=0)                     # doctest: +SKIP
        >>> sim = MeshSimulator(scene)                          # doctest: +SKIP
        >>> ep = generate_episodes(scene, "imagenav", 1, seed=0)[0]  # doctest: +SKIP
        >>> obs = sim.reset(ep)                                 # doctest: +SKIP

    Args:
        scene: The scene to simulate.
        config: Sensor, body and action settings.
        nthreads: Ray-cast threads (0 = all cores).
    """

    def __init__(self, scene: Scene, config: SimConfig | None = None, *, nthreads: int = 0) -> None:
        if not isinstance(scene, Scene):
            raise ConfigError(f"scene must be a Scene, got {type(scene).__name__}")
        self.config = config if config is not None else SimConfig()
        if not isinstance(self.config, SimConfig):
            raise ConfigError("config must be a SimConfig")
        self.scene = scene
        self.renderer = RaycastRenderer(scene, nthreads=nthreads)
        self.intrinsics = self.config.sensor.intrinsics
        self._nav: Navigability | None = None
        self._state: AgentState | None = None
        self._episode: Episode | None = None
        self._goal: GoalImage | None = None
        self._step = 0
        self._stopped = False
        self._rng = np.random.default_rng(self.config.seed)

    # ------------------------------------------------------------------ ground truth
    @property
    def navigability(self) -> Navigability:
        """Navigability for the body on the current floor (built on first use)."""
        if self._nav is None:
            self._nav = navigability_for(self.scene, self.config.body)
        return self._nav

    @property
    def state(self) -> AgentState:
        """Current agent state (ground truth)."""
        if self._state is None:
            raise ConfigError("the simulator has not been reset yet")
        return self._state

    def agent_world_from_cam(self) -> NDArray[np.float64]:
        """Ground truth (evaluation only): the agent camera's (4, 4) pose."""
        st = self.state
        p = np.array(st.position_xyz) + np.array([0.0, 0.0, self.config.sensor.height_m])
        return camera_world_from_cam(p, st.yaw_rad, st.pitch_rad)

    def geodesic_distance_m(self, a_xy: ArrayLike, b_xy: ArrayLike) -> float:
        """Ground truth (evaluation only): navigable path length, ``inf`` if none."""
        return self.navigability.geodesic_distance_m(a_xy, b_xy)

    def is_navigable(self, xy: ArrayLike) -> bool:
        """Ground truth (evaluation only): whether the body fits standing at ``xy``."""
        return self.navigability.is_navigable(xy)

    # ------------------------------------------------------------------ rendering
    def render(
        self, world_from_cam: ArrayLike, intrinsics: CameraIntrinsics | None = None
    ) -> tuple[NDArray[np.uint8], NDArray[np.float32]]:
        """RGB and z-depth (0 = invalid) from any camera pose, with the sensor's
        depth range and noise applied.

        Raises:
            ShapeError / ConventionError / DegenerateInputError: Bad pose.
        """
        intr = intrinsics if intrinsics is not None else self.intrinsics
        sc = self.config.sensor
        rgb, depth, _ = self.renderer.render(
            world_from_cam, intr, mipmap=sc.mipmap, supersample=sc.supersample
        )
        depth = self._postprocess_depth(depth)
        return rgb, depth

    def _postprocess_depth(self, depth: NDArray[np.float32]) -> NDArray[np.float32]:
        sc = self.config.sensor
        if sc.depth_noise_std > 0:
            noise = self._rng.standard_normal(depth.shape).astype(np.float32)
            depth = depth * (1.0 + np.float32(sc.depth_noise_std) * noise)
        bad = ~np.isfinite(depth) | (depth < sc.depth_min_m) | (depth > sc.depth_max_m)
        depth = np.where(bad, np.float32(0.0), depth).astype(np.float32)
        if sc.depth_min_m <= 0:
            depth[depth < 0] = 0.0
        return depth

    def _observe(self, collided: bool) -> Observation:
        pose = self.agent_world_from_cam()
        rgb, depth = self.render(pose)
        return Observation(
            rgb=rgb,
            depth_m=depth,
            world_from_cam=pose,
            intrinsics=self.intrinsics,
            step=self._step,
            timestamp_s=self._step * self.config.step_time_s,
            collided=collided,
            info={"stopped": self._stopped},
        )

    # ------------------------------------------------------------------ episodes
    def _floor_for(self, xyz: NDArray[np.float64]) -> float | None:
        """Floor height to build navigability on for a point given with its height.

        Habitat's navmesh points float up to ~0.2 m above the mesh floor, so the
        floor is found by a downward ray from ``z + max_climb_m`` (up to 0.5 m
        further down); ``None`` (the scene's main floor) when that is within
        ``max_climb_m`` of ``scene.floor_z``.

        Raises:
            DegenerateInputError: No surface below the point.
        """
        climb = self.config.body.max_climb_m
        top = float(xyz[2]) + climb
        ray = np.array([[xyz[0], xyz[1], top, 0.0, 0.0, -1.0]], dtype=np.float32)
        hit = self.renderer._rs.cast_rays(self.renderer._o3d.core.Tensor(ray))
        t = float(hit["t_hit"].numpy()[0])
        if not math.isfinite(t) or t > climb + 0.5:
            raise DegenerateInputError(
                f"no floor under {np.asarray(xyz).tolist()} (nothing within {climb + 0.5:.2f} m below)"
            )
        z = top - t
        return None if abs(z - self.scene.floor_z) <= climb else z

    def reset(self, episode: Episode) -> Observation:
        """Start ``episode``: place the agent and render the goal image.

        Raises:
            ConfigError: The episode belongs to another scene.
            DegenerateInputError: Start or goal not navigable, goal unreachable,
                non-finite poses.
        """
        ref = getattr(episode, "scene", None)
        mine = self.scene.ref
        if ref is not None and not _same_scene(ref, mine):
            raise ConfigError(
                f"episode {episode.episode_id!r} belongs to scene {ref.to_dict()}, "
                f"the simulator holds {mine.to_dict()}"
            )
        start = as_array("episode.start_xyz", episode.start_xyz, (3,))
        yaw = float(as_array("episode.start_yaw_rad", episode.start_yaw_rad, ()))
        goal_pose = as_pose("episode.goal_world_from_cam", episode.goal_world_from_cam)
        self._nav = navigability_for(self.scene, self.config.body, self._floor_for(start))
        nav = self._nav
        if not nav.is_navigable(start[:2]):
            raise DegenerateInputError(
                f"episode {episode.episode_id!r}: start {start.tolist()} is not navigable "
                f"for a body of radius {self.config.body.radius_m} m"
            )
        goal_xy = goal_pose[:2, 3]
        if nav.navigable_cell_near(goal_xy) is None:
            raise DegenerateInputError(
                f"episode {episode.episode_id!r}: goal {goal_xy.tolist()} is not navigable"
            )
        if not math.isfinite(nav.geodesic_distance_m(start[:2], goal_xy)):
            raise DegenerateInputError(
                f"episode {episode.episode_id!r}: the goal is unreachable from the start"
            )
        self._episode = episode
        z = nav.floor_at(start[None, :2])[0]
        self._state = AgentState(
            (float(start[0]), float(start[1]), float(z)),
            yaw,
            math.radians(self.config.sensor.pitch_deg),
        )
        self._step = 0
        self._stopped = False
        self._rng = np.random.default_rng(
            [self.config.seed, zlib.crc32(str(episode.episode_id).encode())]
        )
        goal_rgb, _, _ = self.renderer.render(
            goal_pose,
            episode.goal_intrinsics,
            mipmap=self.config.sensor.mipmap,
            supersample=self.config.sensor.supersample,
        )
        self._goal = GoalImage(goal_rgb, episode.goal_intrinsics, goal_pose)
        return self._observe(False)

    def reset_to(
        self, position_xyz: ArrayLike, yaw_rad: float, pitch_rad: float | None = None
    ) -> Observation:
        """Place the agent without an episode (demos, tests). No goal image is set.

        Raises:
            DegenerateInputError: The position is not navigable or not finite.
        """
        p = as_array("position_xyz", position_xyz, (3,))
        yaw = float(as_array("yaw_rad", yaw_rad, ()))
        pitch = (
            math.radians(self.config.sensor.pitch_deg) if pitch_rad is None else float(pitch_rad)
        )
        if not math.isfinite(pitch):
            raise DegenerateInputError("pitch_rad must be finite")
        self._nav = navigability_for(self.scene, self.config.body, self._floor_for(p))
        if not self._nav.is_navigable(p[:2]):
            raise DegenerateInputError(f"position {p.tolist()} is not navigable")
        z = self._nav.floor_at(p[None, :2])[0]
        self._state = AgentState((float(p[0]), float(p[1]), float(z)), yaw, pitch)
        self._episode, self._goal = None, None
        self._step, self._stopped = 0, False
        self._rng = np.random.default_rng(self.config.seed)
        return self._observe(False)

    def goal_image(self) -> GoalImage:
        """The current episode's goal image.

        Raises:
            ConfigError: No episode has been reset.
        """
        if self._goal is None:
            raise ConfigError("goal_image: no episode is active (call reset(episode) first)")
        return self._goal

    def step(self, action: AgentAction) -> Observation:
        """Apply one action (see :class:`~anyimagenav.actions.DiscreteAction`, :class:`MoveBy`).

        Raises:
            ConfigError: Unknown action, or the simulator was never reset.
        """
        act = check_action(action)
        st = self.state
        cfg = self.config
        collided = False
        yaw, pitch = st.yaw_rad, st.pitch_rad
        forward = 0.0
        if isinstance(act, MoveBy):
            turn = max(
                -math.radians(cfg.max_turn_deg), min(math.radians(cfg.max_turn_deg), act.turn_rad)
            )
            yaw = yaw + turn
            forward = max(-cfg.max_forward_m, min(cfg.max_forward_m, act.forward_m))
        elif act is DiscreteAction.STOP:
            self._stopped = True
        elif act is DiscreteAction.MOVE_FORWARD:
            forward = cfg.forward_step_m
        elif act is DiscreteAction.TURN_LEFT:
            yaw += math.radians(cfg.turn_deg)
        elif act is DiscreteAction.TURN_RIGHT:
            yaw -= math.radians(cfg.turn_deg)
        elif act is DiscreteAction.LOOK_UP:
            pitch = min(math.radians(cfg.max_pitch_deg), pitch + math.radians(cfg.look_deg))
        elif act is DiscreteAction.LOOK_DOWN:
            pitch = max(-math.radians(cfg.max_pitch_deg), pitch - math.radians(cfg.look_deg))
        yaw = (yaw + math.pi) % (2 * math.pi) - math.pi
        pos = np.array(st.position_xyz)
        if forward != 0.0:
            delta = forward * np.array([math.cos(yaw), math.sin(yaw)])
            new_xy, collided = move_body(
                self.navigability, pos[:2], delta, allow_sliding=cfg.allow_sliding
            )
            z = float(self.navigability.floor_at(new_xy[None, :])[0])
            pos = np.array([new_xy[0], new_xy[1], z if math.isfinite(z) else pos[2]])
        self._state = AgentState(
            (float(pos[0]), float(pos[1]), float(pos[2])), float(yaw), float(pitch)
        )
        self._step += 1
        return self._observe(collided)

    def close(self) -> None:
        """Release nothing (present for protocol symmetry with Habitat)."""
