"""Small drawing helpers shared by the plots, the BEV renderer and the videos."""

from __future__ import annotations

import os
from pathlib import Path
from types import ModuleType

import numpy as np
from numpy.typing import NDArray

from anyimagenav._optional import require
from anyimagenav._validate import check_image
from anyimagenav.errors import BackendError

__all__ = ["cv2_module", "fit_width", "put_text", "save_png", "stack_panels"]

RGB = NDArray[np.uint8]


def cv2_module() -> ModuleType:
    """Import OpenCV through the library's optional-import door."""
    return require("cv2", extra="core", purpose="drawing pictures")


def put_text(
    img: RGB,
    text: str,
    org: tuple[int, int],
    *,
    scale: float = 0.45,
    color: tuple[int, int, int] = (20, 20, 20),
    thickness: int = 1,
) -> None:
    """Draw ``text`` on ``img`` in place with its baseline-left corner at ``org`` (x, y)."""
    cv2 = cv2_module()
    cv2.putText(img, text, org, cv2.FONT_HERSHEY_SIMPLEX, scale, color, thickness, cv2.LINE_AA)


def fit_width(img: RGB, width: int) -> RGB:
    """Resize ``img`` to ``width`` pixels wide, keeping its aspect ratio (nearest)."""
    h, w = img.shape[:2]
    if w == width:
        return img
    cv2 = cv2_module()
    height = max(1, round(h * width / w))
    out: RGB = cv2.resize(img, (width, height), interpolation=cv2.INTER_NEAREST)
    return out


def stack_panels(panels: list[RGB], *, height: int, background: int = 255) -> RGB:
    """Scale every panel to ``height`` pixels and place them side by side."""
    cv2 = cv2_module()
    scaled = []
    for p in panels:
        h, w = p.shape[:2]
        width = max(1, round(w * height / h))
        scaled.append(cv2.resize(p, (width, height), interpolation=cv2.INTER_NEAREST))
    gap = np.full((height, 4, 3), background, dtype=np.uint8)
    parts: list[RGB] = []
    for i, s in enumerate(scaled):
        if i:
            parts.append(gap)
        parts.append(s)
    return np.ascontiguousarray(np.concatenate(parts, axis=1))


def save_png(path: str | os.PathLike[str], rgb: RGB) -> Path:
    """Write an ``(H, W, 3)`` uint8 RGB (or ``(H, W)`` grey) image as PNG.

    Raises:
        ShapeError: Not an image.
        BackendError: OpenCV could not write the file.
    """
    img = check_image("rgb", rgb, channels=3 if np.ndim(rgb) == 3 else None, dtype=np.uint8)
    cv2 = cv2_module()
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    bgr = img if img.ndim == 2 else cv2.cvtColor(np.ascontiguousarray(img), cv2.COLOR_RGB2BGR)
    if not cv2.imwrite(str(p), bgr):
        raise BackendError(f"could not write PNG {str(p)!r}")
    return p
