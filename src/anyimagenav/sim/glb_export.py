"""Exporting scenes as binary glTF 2.0 (``.glb``).

:func:`export_glb` writes one primitive per texture (PNG, repeat wrapping),
flat-coloured triangles as a vertex-colour primitive. Positions stay in our
Z-up frame unless ``y_up=True``. Texture coordinates follow glTF (``(0, 0)`` =
top-left of the image), the same as :class:`~anyimagenav.sim.scene.Scene`.
"""

from __future__ import annotations

import json
import os
import struct
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from anyimagenav._optional import require
from anyimagenav.errors import ConfigError, DegenerateInputError
from anyimagenav.sim.scene import Scene

__all__ = ["export_glb"]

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
