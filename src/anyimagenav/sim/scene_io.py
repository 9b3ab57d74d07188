"""Loading scanned meshes (``.glb`` / ``.gltf`` / ``.obj`` / ``.ply``) and exporting scenes to ``.glb``.

Loading uses ``open3d.io.read_triangle_model`` for glTF and OBJ (the legacy
``read_triangle_mesh`` flips glTF textures and adds a dummy one) and
``read_triangle_mesh`` for PLY scans with vertex colours (Replica). HM3D,
Gibson and MP3D ``.glb`` files are Z-up as stored (``up_axis="z"``, the
default); pass ``up_axis="y"`` for Y-up files (glTF's own convention,
Habitat-converted assets). HM3D's default ``*.basis.glb`` textures are
Basis-compressed and unreadable: use the raw ``.glb`` files.

Loaded scenes are cached as ``.npz`` (next to the file, or in ``cache_dir``),
keyed by the file's size, modification time and the load parameters.

:func:`export_glb` writes a binary glTF 2.0 file: one primitive per texture
(PNG, repeat wrapping), flat-coloured triangles as a vertex-colour primitive.
Positions stay in our Z-up frame unless ``y_up=True``. Texture coordinates
follow glTF (``(0, 0)`` = top-left of the image), the same as
:class:`~anyimagenav.sim.scenes.Scene`.
"""

from __future__ import annotations

import hashlib
import json
import logging
import os
import struct
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from anyimagenav._optional import require
from anyimagenav.errors import ConfigError, DegenerateInputError
from anyimagenav.sim.navigability import detect_floor_z
from anyimagenav.sim.scenes import Scene, SceneRef
from anyimagenav.sim.textures import to_square_pow2

__all__ = ["SUPPORTED_SUFFIXES", "export_glb", "load_scene"]

logger = logging.getLogger(__name__)

SUPPORTED_SUFFIXES = (".glb", ".gltf", ".obj", ".ply")
"""Mesh file types :func:`load_scene` reads."""

_CACHE_VERSION = 1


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
        cache_dir: Where to keep the ``.npz`` cache (default: next to the file,
            skipped if that folder is read-only).
        use_cache: Read and write the cache.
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
    cache_path = (
        Path(cache_dir) / f"{p.stem}-{key}.npz"
        if cache_dir is not None
        else p.with_name(f"{p.name}.{key}.anyimagenav.npz")
    )
    ref = SceneRef("file", path=str(p))
    if use_cache and cache_path.is_file():
        try:
            return _read_cache(cache_path, ref, p.stem)
        except (OSError, ValueError, KeyError) as exc:
            logger.warning("ignoring unreadable scene cache %s (%s)", cache_path, exc)
    scene = _load_uncached(p, suffix, up_axis, floor_z, max_texture_size, ref)
    if use_cache:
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


# ------------------------------------------------------------------ export

_FLOAT, _UINT32 = 5126, 5125
_ARRAY_BUFFER, _ELEMENT_ARRAY_BUFFER = 34962, 34963
_REPEAT, _LINEAR, _LINEAR_MIPMAP_LINEAR = 10497, 9729, 9987


def export_glb(scene: Scene, path: str | os.PathLike[str], *, y_up: bool = False) -> Path:
    """Write ``scene`` as a binary glTF 2.0 file.

    Args:
        scene: The scene.
        path: Output ``.glb`` path.
        y_up: Rotate into glTF's Y-up convention (``(x, y, z) -> (x, z, -y)``);
            the default keeps our Z-up frame, as HM3D / Gibson files do.

    Returns:
        The path written.

    Raises:
        ConfigError: ``path`` does not end in ``.glb``.
    """
    cv2 = require("cv2", extra="core", purpose="PNG encoding for glTF export")
    out = Path(path)
    if out.suffix.lower() != ".glb":
        raise ConfigError(f"export_glb: the path must end in .glb, got {out}")
    bin_parts: list[bytes] = []
    views: list[dict[str, Any]] = []
    accessors: list[dict[str, Any]] = []
    length = 0

    def add_view(data: bytes, target: int | None) -> int:
        nonlocal length
        pad = (-length) % 4
        if pad:
            bin_parts.append(b"\x00" * pad)
            length += pad
        view: dict[str, Any] = {"buffer": 0, "byteOffset": length, "byteLength": len(data)}
        if target is not None:
            view["target"] = target
        views.append(view)
        bin_parts.append(data)
        length += len(data)
        return len(views) - 1

    def add_accessor(
        arr: NDArray[Any], kind: str, comp: int, target: int, minmax: bool = False
    ) -> int:
        view = add_view(np.ascontiguousarray(arr).tobytes(), target)
        acc: dict[str, Any] = {
            "bufferView": view,
            "componentType": comp,
            "count": int(arr.shape[0]),
            "type": kind,
        }
        if minmax:
            acc["min"] = [float(v) for v in arr.min(axis=0)]
            acc["max"] = [float(v) for v in arr.max(axis=0)]
        accessors.append(acc)
        return len(accessors) - 1

    verts = scene.vertices.astype(np.float32)
    if y_up:
        verts = np.stack([verts[:, 0], verts[:, 2], -verts[:, 1]], axis=1).astype(np.float32)
    images: list[dict[str, Any]] = []
    materials: list[dict[str, Any]] = []
    textures: list[dict[str, Any]] = []
    primitives: list[dict[str, Any]] = []
    used = sorted({int(t) for t in np.unique(scene.tri_texture)})
    for tid in used:
        sel = np.nonzero(scene.tri_texture == tid)[0]
        corners = scene.triangles[sel]  # (n, 3)
        pos = verts[corners.reshape(-1)]
        attrs: dict[str, int] = {
            "POSITION": add_accessor(pos, "VEC3", _FLOAT, _ARRAY_BUFFER, minmax=True)
        }
        if tid >= 0:
            uv = scene.tri_uv[sel].reshape(-1, 2).astype(np.float32)
            attrs["TEXCOORD_0"] = add_accessor(uv, "VEC2", _FLOAT, _ARRAY_BUFFER)
            ok, png = cv2.imencode(".png", np.ascontiguousarray(scene.textures[tid][..., ::-1]))
            if not ok:
                raise DegenerateInputError(f"export_glb: could not encode texture {tid}")
            images.append({"bufferView": add_view(png.tobytes(), None), "mimeType": "image/png"})
            textures.append({"sampler": 0, "source": len(images) - 1})
            materials.append(
                {
                    "pbrMetallicRoughness": {
                        "baseColorTexture": {"index": len(textures) - 1},
                        "metallicFactor": 0.0,
                        "roughnessFactor": 1.0,
                    },
                    "doubleSided": True,
                }
            )
        else:
            if scene.vertex_colors is not None:
                col = scene.vertex_colors[corners.reshape(-1)].astype(np.float32) / 255.0
            else:
                col = np.repeat(scene.tri_color[sel].astype(np.float32) / 255.0, 3, axis=0)
            attrs["COLOR_0"] = add_accessor(col, "VEC3", _FLOAT, _ARRAY_BUFFER)
            materials.append(
                {
                    "pbrMetallicRoughness": {
                        "baseColorFactor": [1.0, 1.0, 1.0, 1.0],
                        "metallicFactor": 0.0,
                        "roughnessFactor": 1.0,
                    },
                    "doubleSided": True,
                }
            )
        idx = np.arange(pos.shape[0], dtype=np.uint32)
        primitives.append(
            {
                "attributes": attrs,
                "indices": add_accessor(idx, "SCALAR", _UINT32, _ELEMENT_ARRAY_BUFFER),
                "material": len(materials) - 1,
                "mode": 4,
            }
        )
    doc: dict[str, Any] = {
        "asset": {"version": "2.0", "generator": "anyimagenav"},
        "scene": 0,
        "scenes": [{"nodes": [0]}],
        "nodes": [{"mesh": 0, "name": scene.name}],
        "meshes": [{"primitives": primitives, "name": scene.name}],
        "materials": materials,
        "accessors": accessors,
        "bufferViews": views,
        "buffers": [{"byteLength": length}],
        "extras": {"up_axis": "y" if y_up else "z", "floor_z": scene.floor_z},
    }
    if images:
        doc["images"] = images
        doc["textures"] = textures
        doc["samplers"] = [
            {
                "magFilter": _LINEAR,
                "minFilter": _LINEAR_MIPMAP_LINEAR,
                "wrapS": _REPEAT,
                "wrapT": _REPEAT,
            }
        ]
    json_bytes = json.dumps(doc, separators=(",", ":")).encode()
    json_bytes += b" " * ((-len(json_bytes)) % 4)
    binary = b"".join(bin_parts)
    binary += b"\x00" * ((-len(binary)) % 4)
    total = 12 + 8 + len(json_bytes) + 8 + len(binary)
    out.parent.mkdir(parents=True, exist_ok=True)
    with open(out, "wb") as fh:
        fh.write(struct.pack("<4sII", b"glTF", 2, total))
        fh.write(struct.pack("<I4s", len(json_bytes), b"JSON"))
        fh.write(json_bytes)
        fh.write(struct.pack("<I4s", len(binary), b"BIN\x00"))
        fh.write(binary)
    return out
