"""Ray-cast RGB-D rendering of a textured :class:`~anyimagenav.sim.scene.Scene` on the CPU.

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
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from anyimagenav._optional import require
from anyimagenav._validate import as_pose
from anyimagenav.errors import ConfigError
from anyimagenav.sim.scene import Scene
from anyimagenav.sim.textures import TextureAtlas
from anyimagenav.types import CameraIntrinsics

__all__ = ["RaycastRenderer"]

# Light direction for the view-independent Lambert term.
_LIGHT = np.array([0.35, 0.55, 0.76]) / np.linalg.norm([0.35, 0.55, 0.76])
_AMBIENT = 0.62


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
