"""Loading scenes: scanned meshes (``.glb`` / ``.gltf`` / ``.obj`` / ``.ply``) and
:func:`scene_from_ref`, which rebuilds the scene an episode names.

Loading uses ``open3d.io.read_triangle_model`` for glTF and OBJ (the legacy
``read_triangle_mesh`` flips glTF textures and adds a dummy one) and
``read_triangle_mesh`` for PLY scans with vertex colours (Replica). HM3D,
Gibson and MP3D ``.glb`` files are Z-up as stored (``up_axis="z"``, the
default); pass ``up_axis="y"`` for Y-up files (glTF's own convention,
Habitat-converted assets). HM3D's default ``*.basis.glb`` textures are
Basis-compressed and unreadable: use the raw ``.glb`` files.

Loaded scenes are cached as ``.npz`` in a per-user cache directory, never next
to the mesh (see :func:`scene_cache_dir`): ``cache_dir`` if given, else
``$ANYIMAGENAV_CACHE_DIR/scenes``, else the platform's user cache directory
(``~/.cache/anyimagenav/scenes`` on Linux, via ``platformdirs``). An entry is
keyed by the file's resolved path, size and modification time and by the load
parameters (up axis, floor height, texture size), so an edited or replaced mesh
is loaded afresh.

Scenes are exported with :func:`anyimagenav.sim.glb_export.export_glb`.
"""

from __future__ import annotations

import hashlib
import json
import logging
import os
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from anyimagenav._optional import require
from anyimagenav.errors import ConfigError, DegenerateInputError
from anyimagenav.sim.navigability import detect_floor_z
from anyimagenav.sim.procedural import ProceduralScene, ProceduralSceneConfig
from anyimagenav.sim.scene import Scene, SceneRef
from anyimagenav.sim.textures import to_square_pow2

__all__ = ["CACHE_DIR_ENV", "SUPPORTED_SUFFIXES", "load_scene", "scene_cache_dir", "scene_from_ref"]

logger = logging.getLogger(__name__)

SUPPORTED_SUFFIXES = (".glb", ".gltf", ".obj", ".ply")
"""Mesh file types :func:`load_scene` reads."""

_CACHE_VERSION = 1

CACHE_DIR_ENV = "ANYIMAGENAV_CACHE_DIR"
"""Environment variable naming the root of anyimagenav's caches (scenes go to ``scenes/`` in it)."""


def scene_cache_dir(cache_dir: str | os.PathLike[str] | None = None) -> Path:
    """Where :func:`load_scene` keeps its ``.npz`` scene caches.

    Args:
        cache_dir: An explicit directory, used as it is.

    Returns:
        ``cache_dir`` if given; else ``$ANYIMAGENAV_CACHE_DIR/scenes`` when that
        variable is set and not empty; else ``<user cache dir>/scenes``, the
        platform's convention from ``platformdirs`` (``~/.cache/anyimagenav`` or
        ``$XDG_CACHE_HOME/anyimagenav`` on Linux, ``~/Library/Caches/anyimagenav``
        on macOS, ``%LOCALAPPDATA%\\anyimagenav\\Cache`` on Windows). Nothing is
        created here.
    """
    if cache_dir is not None:
        return Path(cache_dir)
    env = os.environ.get(CACHE_DIR_ENV, "").strip()
    if env:
        return Path(env).expanduser() / "scenes"
    platformdirs = require("platformdirs", extra="core", purpose="the per-user scene cache")
    return Path(platformdirs.user_cache_dir("anyimagenav", appauthor=False)) / "scenes"


def _pow2_at_most(n: int, cap: int) -> int:
    s = 1
    while s * 2 <= min(n, cap):
        s *= 2
    return max(s, 8)


def load_scene(
    path: str | os.PathLike[str],
    *,
    up_axis: str = "z",
    floor_z: float | None = None,
    cache_dir: str | os.PathLike[str] | None = None,
    use_cache: bool = True,
    max_texture_size: int = 2048,
) -> Scene:
    """Load a triangle mesh file as a :class:`Scene` in our Z-up frame.

    Args:
        path: ``.glb``, ``.gltf``, ``.obj`` or ``.ply`` file.
        up_axis: ``"z"`` (HM3D / Gibson / MP3D glb as stored, Replica) or ``"y"``.
        floor_z: Floor height; detected (largest horizontal area) when None.
        cache_dir: Where to keep the ``.npz`` cache (default: :func:`scene_cache_dir`,
            the per-user cache directory; nothing is ever written next to ``path``).
        use_cache: Read and write the cache (a cache that cannot be written is
            skipped with a log message, never an error).
        max_texture_size: Textures are resized to a power-of-two square at most this big.

    Raises:
        FileNotFoundError: No such file.
        ConfigError: Unsupported file type or ``up_axis``.
        DegenerateInputError: No triangles, or no floor.
    """
    p = Path(path)
    suffix = p.suffix.lower()
    if suffix not in SUPPORTED_SUFFIXES:
        raise ConfigError(
            f"load_scene: unsupported file type {suffix or '(none)'!r} for {p}; "
            f"supported: {', '.join(SUPPORTED_SUFFIXES)}"
        )
    if up_axis not in ("z", "y"):
        raise ConfigError(f"up_axis must be 'z' or 'y', got {up_axis!r}")
    if not p.is_file():
        raise FileNotFoundError(f"load_scene: no such file {p}")
    st = p.stat()
    params = {
        "v": _CACHE_VERSION,
        "up": up_axis,
        "floor_z": floor_z,
        "tex": max_texture_size,
        "size": st.st_size,
        "mtime": st.st_mtime_ns,
    }
    key = hashlib.sha1(json.dumps([str(p.resolve()), params]).encode()).hexdigest()[:16]
    cache_path = scene_cache_dir(cache_dir) / f"{p.stem}-{key}.npz" if use_cache else None
    ref = SceneRef("file", path=str(p))
    if cache_path is not None and cache_path.is_file():
        try:
            return _read_cache(cache_path, ref, p.stem)
        except (OSError, ValueError, KeyError) as exc:
            logger.warning("ignoring unreadable scene cache %s (%s)", cache_path, exc)
    scene = _load_uncached(p, suffix, up_axis, floor_z, max_texture_size, ref)
    if cache_path is not None:
        try:
            cache_path.parent.mkdir(parents=True, exist_ok=True)
            _write_cache(cache_path, scene)
        except OSError as exc:
            logger.info("scene cache not written to %s (%s)", cache_path, exc)
    return scene


def _load_uncached(
    p: Path, suffix: str, up_axis: str, floor_z: float | None, max_tex: int, ref: SceneRef
) -> Scene:
    o3d = require("open3d", extra="core", purpose="loading mesh files")
    verts: list[NDArray[np.float64]] = []
    tris: list[NDArray[np.int64]] = []
    uvs: list[NDArray[np.float32]] = []
    tex_ids: list[NDArray[np.int32]] = []
    colors: list[NDArray[np.uint8]] = []
    vcols: list[NDArray[np.uint8]] = []
    textures: list[NDArray[np.uint8]] = []
    any_vcol = False
    offset = 0
    if suffix == ".ply":
        mesh = o3d.io.read_triangle_mesh(str(p))
        meshes: list[tuple[Any, Any, int]] = [(mesh, None, -1)]
    else:
        model = o3d.io.read_triangle_model(str(p))
        meshes = [
            (
                mi.mesh,
                model.materials[mi.material_idx] if model.materials else None,
                int(mi.material_idx),
            )
            for mi in model.meshes
        ]
    # Meshes sharing a material share its texture (keyed by material index).
    tex_cache: dict[int, int] = {}
    for mesh, mat, mat_idx in meshes:
        v = np.asarray(mesh.vertices, dtype=np.float64)
        f = np.asarray(mesh.triangles, dtype=np.int64)
        if f.shape[0] == 0:
            continue
        if f.min() < 0 or f.max() >= v.shape[0]:
            bad = int(f.max()) if f.max() >= v.shape[0] else int(f.min())
            raise DegenerateInputError(
                f"load_scene: {p} has a face that indexes vertex {bad}, but the mesh has "
                f"{v.shape[0]} vertices (a corrupt or truncated file)"
            )
        if not np.isfinite(v).all():
            rows = np.flatnonzero(~np.isfinite(v).all(axis=1))
            raise DegenerateInputError(
                f"load_scene: {p} has {rows.size} vertices with NaN or infinite coordinates "
                f"(the first is vertex {int(rows[0])}); repair or re-export the mesh"
            )
        n = f.shape[0]
        tuv = np.array(mesh.triangle_uvs, dtype=np.float32)
        if suffix != ".ply" and tuv.size:
            # Assimp (behind read_triangle_model) hands out OpenGL-style v (origin at the
            # image's bottom-left); ours follow glTF (top-left). Checked by the
            # four-quadrant round-trip test.
            tuv[:, 1] = 1.0 - tuv[:, 1]
        tid = -1
        base = np.array([200, 200, 200], dtype=np.uint8)
        if mat is not None:
            bc = np.asarray(mat.base_color, dtype=np.float64)[:3]
            base = np.clip(bc * 255 + 0.5, 0, 255).astype(np.uint8)
            img = getattr(mat, "albedo_img", None)
            arr = np.asarray(img) if img is not None else None
            if arr is not None and arr.ndim >= 2 and arr.size > 0 and tuv.shape[0] == 3 * n:
                if mat_idx not in tex_cache:
                    size = _pow2_at_most(max(arr.shape[:2]), max_tex)
                    textures.append(to_square_pow2(arr, size))
                    tex_cache[mat_idx] = len(textures) - 1
                tid = tex_cache[mat_idx]
        if tuv.shape[0] != 3 * n:
            tuv = np.zeros((3 * n, 2), dtype=np.float32)
        verts.append(v)
        tris.append(f + offset)
        uvs.append(tuv.reshape(n, 3, 2))
        tex_ids.append(np.full(n, tid, dtype=np.int32))
        colors.append(np.repeat(base[None, :], n, axis=0))
        if mesh.has_vertex_colors():
            any_vcol = True
            vcols.append(
                np.clip(np.asarray(mesh.vertex_colors) * 255 + 0.5, 0, 255).astype(np.uint8)
            )
        else:
            vcols.append(np.repeat(base[None, :], v.shape[0], axis=0))
        offset += v.shape[0]
    if not tris:
        raise DegenerateInputError(f"load_scene: {p} contains no triangles")
    vertices = np.concatenate(verts, axis=0)
    if up_axis == "y":
        # Y-up (x, y, z) -> ours (x, -z, y).
        vertices = np.stack([vertices[:, 0], -vertices[:, 2], vertices[:, 1]], axis=1)
    triangles = np.concatenate(tris, axis=0)
    fz = detect_floor_z(vertices, triangles) if floor_z is None else float(floor_z)
    n_tri = triangles.shape[0]
    return Scene(
        vertices=vertices.astype(np.float32),
        triangles=triangles.astype(np.int32),
        tri_uv=np.concatenate(uvs, axis=0),
        tri_texture=np.concatenate(tex_ids),
        textures=tuple(textures),
        tri_color=np.concatenate(colors, axis=0),
        tri_object=np.full(n_tri, -1, dtype=np.int32),
        vertex_colors=np.concatenate(vcols, axis=0) if any_vcol else None,
        floor_z=fz,
        ref=ref,
        name=p.stem,
        info={"source": str(p), "up_axis": up_axis},
    )


def _write_cache(path: Path, scene: Scene) -> None:
    arrays: dict[str, Any] = {
        "vertices": scene.vertices,
        "triangles": scene.triangles,
        "tri_uv": scene.tri_uv,
        "tri_texture": scene.tri_texture,
        "tri_color": scene.tri_color,
        "tri_object": scene.tri_object,
        "floor_z": np.array(scene.floor_z),
        "n_textures": np.array(len(scene.textures)),
        "info": np.array(json.dumps(scene.info)),
    }
    if scene.vertex_colors is not None:
        arrays["vertex_colors"] = scene.vertex_colors
    for k, tex in enumerate(scene.textures):
        arrays[f"texture_{k}"] = tex
    tmp = path.with_name(path.name + ".tmp.npz")
    np.savez(tmp, **arrays)
    os.replace(tmp, path)


def _read_cache(path: Path, ref: SceneRef, name: str) -> Scene:
    with np.load(path, allow_pickle=False) as z:
        n_tex = int(z["n_textures"])
        return Scene(
            vertices=z["vertices"],
            triangles=z["triangles"],
            tri_uv=z["tri_uv"],
            tri_texture=z["tri_texture"],
            textures=tuple(z[f"texture_{k}"] for k in range(n_tex)),
            tri_color=z["tri_color"],
            tri_object=z["tri_object"],
            vertex_colors=z["vertex_colors"] if "vertex_colors" in z.files else None,
            floor_z=float(z["floor_z"]),
            ref=ref,
            name=name,
            info=json.loads(str(z["info"])),
        )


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
        assert r.path is not None
        scene: Scene = load_scene(r.path, cache_dir=cache_dir)
        return scene
    raise ConfigError("scene_from_ref: an in-memory scene cannot be rebuilt; pass the Scene itself")
