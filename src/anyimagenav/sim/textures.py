"""Textures for the built-in scenes and the mip-mapped atlas the renderer samples.

Procedural textures (noise, brick, wood planks, tiles, wallpaper, fabric) are
tileable (their period divides the image size) and carry enough fine
structure for SIFT-style matching; photographs come from ``skimage.data``,
which ships real photos inside the scikit-image wheel (extra ``scenes``). All
textures are square with a power-of-two side so that the atlas mip levels
halve every tile exactly.

Texture coordinates follow glTF: ``u`` runs along image columns, ``v`` along
image rows, ``(0, 0)`` is the top-left corner of the image; coordinates
outside [0, 1) wrap (repeat).
"""

from __future__ import annotations

import logging
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from anyimagenav._optional import is_available, require
from anyimagenav.errors import ConfigError, ShapeError

__all__ = [
    "PHOTO_NAMES",
    "PhotoSource",
    "TextureAtlas",
    "brick_texture",
    "fabric_texture",
    "load_photos",
    "noise_texture",
    "procedural_photo",
    "tile_texture",
    "to_square_pow2",
    "wallpaper_texture",
    "wood_texture",
]

logger = logging.getLogger(__name__)

ColorLike = Sequence[float] | NDArray[np.floating[Any]]
"""An RGB triple in [0, 1]."""

PHOTO_NAMES: tuple[str, ...] = (
    "astronaut",
    "coffee",
    "chelsea",
    "rocket",
    "hubble_deep_field",
    "immunohistochemistry",
    "retina",
    "colorwheel",
    "logo",
    "camera",
    "moon",
    "coins",
    "clock",
    "cell",
    "page",
    "text",
    "grass",
    "gravel",
)
"""``skimage.data`` images that ship inside the wheel (no download) used as posters."""


def _periodic_noise(size: int, rng: np.random.Generator, beta: float) -> NDArray[np.float64]:
    """Tileable 1/f^beta noise in [0, 1] (FFT filtering of white noise is periodic)."""
    white = rng.standard_normal((size, size))
    fy = np.fft.fftfreq(size)[:, None]
    fx = np.fft.rfftfreq(size)[None, :]
    f = np.sqrt(fx * fx + fy * fy)
    f[0, 0] = 1.0
    spec = np.fft.rfft2(white) / f**beta
    spec[0, 0] = 0.0
    out = np.fft.irfft2(spec, s=(size, size))
    out -= out.min()
    peak = out.max()
    return out / peak if peak > 0 else out


def _to_uint8(img: NDArray[np.float64]) -> NDArray[np.uint8]:
    return np.clip(img * 255.0 + 0.5, 0, 255).astype(np.uint8)


def _check_size(size: int) -> None:
    if not (isinstance(size, int) and size >= 8 and size & (size - 1) == 0):
        raise ConfigError(f"texture size must be a power of two >= 8, got {size}")


def noise_texture(
    size: int, rng: np.random.Generator, color: ColorLike, contrast: float = 0.35
) -> NDArray[np.uint8]:
    """Plaster-like tileable noise around ``color`` (RGB in [0, 1]).

    Returns:
        (size, size, 3) uint8.
    """
    _check_size(size)
    base = np.asarray(color, dtype=np.float64).reshape(1, 1, 3)
    n = 0.6 * _periodic_noise(size, rng, 1.2) + 0.4 * _periodic_noise(size, rng, 0.6)
    speck = rng.random((size, size)) < 0.01
    img = base * (1.0 - contrast + 2 * contrast * n[..., None])
    img[speck] *= 0.6
    return _to_uint8(img)


def brick_texture(
    size: int, rng: np.random.Generator, color: ColorLike = (0.62, 0.28, 0.2)
) -> NDArray[np.uint8]:
    """Running-bond brick wall, 8 courses and 4 bricks per course per tile."""
    _check_size(size)
    courses, per_row = 8, 4
    bh, bw = size // courses, size // per_row
    mortar = max(1, size // 96)
    base = np.asarray(color, dtype=np.float64)
    img = np.empty((size, size, 3))
    grain = _periodic_noise(size, rng, 0.9)
    for r in range(courses):
        shift = (bw // 2) * (r % 2)
        for b in range(per_row + 1):
            tint = base * rng.uniform(0.75, 1.2, 3)
            x0 = b * bw - shift
            cols = np.arange(x0, x0 + bw) % size
            img[r * bh : (r + 1) * bh][:, cols] = tint
    img *= (0.8 + 0.4 * grain)[..., None]
    mort = np.zeros((size, size), dtype=bool)
    for r in range(courses):
        mort[r * bh : r * bh + mortar] = True
        shift = (bw // 2) * (r % 2)
        for b in range(per_row + 1):
            x = (b * bw - shift) % size
            mort[r * bh : (r + 1) * bh, x : x + mortar] = True
    img[mort] = 0.8 * np.array([0.85, 0.83, 0.78]) * (0.9 + 0.2 * grain[mort])[:, None]
    return _to_uint8(img)


def wood_texture(
    size: int, rng: np.random.Generator, color: ColorLike = (0.55, 0.36, 0.2)
) -> NDArray[np.uint8]:
    """Wood planks along u: grain rings, per-plank tint and dark seams."""
    _check_size(size)
    planks = 4
    ph = size // planks
    y, x = np.mgrid[0:size, 0:size].astype(np.float64)
    warp = _periodic_noise(size, rng, 1.5)
    base = np.asarray(color, dtype=np.float64)
    img = np.empty((size, size, 3))
    for p in range(planks):
        rows = slice(p * ph, (p + 1) * ph)
        freq = rng.integers(3, 7)
        phase = rng.uniform(0, 2 * math.pi)
        rings = 0.5 + 0.5 * np.sin(
            2 * math.pi * freq * (y[rows] / ph + 0.8 * warp[rows]) + phase + 0 * x[rows]
        )
        tint = base * rng.uniform(0.8, 1.15, 3)
        img[rows] = tint * (0.75 + 0.35 * rings[..., None])
        img[p * ph : p * ph + max(1, size // 128)] *= 0.45
        # A butt joint somewhere along each plank.
        j = int(rng.integers(0, size))
        img[rows, j : j + max(1, size // 128)] *= 0.5
    fine = _periodic_noise(size, rng, 0.4)
    img *= (0.9 + 0.2 * fine)[..., None]
    return _to_uint8(img)


def tile_texture(
    size: int, rng: np.random.Generator, color: ColorLike = (0.8, 0.8, 0.76)
) -> NDArray[np.uint8]:
    """Square ceramic tiles (4 x 4 per texture) with grout lines and per-tile tint."""
    _check_size(size)
    n = 4
    t = size // n
    base = np.asarray(color, dtype=np.float64)
    img = np.empty((size, size, 3))
    for r in range(n):
        for c in range(n):
            img[r * t : (r + 1) * t, c * t : (c + 1) * t] = base * rng.uniform(0.8, 1.1, 3)
    marble = _periodic_noise(size, rng, 1.0)
    img *= (0.85 + 0.3 * marble)[..., None]
    g = max(1, size // 64)
    for k in range(n):
        img[k * t : k * t + g] = 0.35
        img[:, k * t : k * t + g] = 0.35
    return _to_uint8(img)


def wallpaper_texture(
    size: int, rng: np.random.Generator, color: ColorLike = (0.75, 0.7, 0.55)
) -> NDArray[np.uint8]:
    """Striped wallpaper with a repeated diamond motif."""
    _check_size(size)
    y, x = np.mgrid[0:size, 0:size].astype(np.float64) / size
    base = np.asarray(color, dtype=np.float64)
    other = base * rng.uniform(0.8, 0.95, 3)
    stripes = (np.floor(x * 8) % 2)[..., None]
    img = base * (1 - stripes) + other * stripes
    motif = (np.abs(((x * 4) % 1) - 0.5) + np.abs(((y * 4) % 1) - 0.5)) < 0.18
    img[motif] = base[::-1] * 0.9
    img *= (0.9 + 0.2 * _periodic_noise(size, rng, 0.8))[..., None]
    return _to_uint8(img)


def fabric_texture(
    size: int, rng: np.random.Generator, color: ColorLike = (0.3, 0.4, 0.6)
) -> NDArray[np.uint8]:
    """Woven fabric: fine crossing threads plus a large check pattern."""
    _check_size(size)
    y, x = np.mgrid[0:size, 0:size].astype(np.float64) / size
    base = np.asarray(color, dtype=np.float64)
    weave = 0.5 + 0.25 * np.sin(2 * math.pi * 64 * x) + 0.25 * np.sin(2 * math.pi * 64 * y)
    check = ((np.floor(x * 4) + np.floor(y * 4)) % 2)[..., None]
    img = base * (0.7 + 0.3 * weave[..., None]) * (0.8 + 0.3 * check)
    img *= (0.85 + 0.3 * _periodic_noise(size, rng, 1.0))[..., None]
    return _to_uint8(img)


def to_square_pow2(image: NDArray[np.generic], size: int) -> NDArray[np.uint8]:
    """Resize any (H, W), (H, W, 3) or (H, W, 4) image to (size, size, 3) uint8.

    Gray images are replicated to RGB; alpha is composited on white.
    """
    _check_size(size)
    cv2 = require("cv2", extra="core", purpose="texture resizing")
    img = np.asarray(image)
    if img.dtype != np.uint8:
        if np.issubdtype(img.dtype, np.floating):
            img = _to_uint8(np.clip(img.astype(np.float64), 0.0, 1.0))
        else:
            img = np.clip(img, 0, 255).astype(np.uint8)
    if img.ndim == 2:
        img = np.repeat(img[..., None], 3, axis=2)
    elif img.ndim == 3 and img.shape[2] == 4:
        alpha = img[..., 3:4].astype(np.float64) / 255.0
        img = (img[..., :3] * alpha + 255.0 * (1 - alpha)).astype(np.uint8)
    elif img.ndim != 3 or img.shape[2] != 3:
        raise ShapeError("image", "(H, W), (H, W, 3) or (H, W, 4)", img.shape)
    interp = cv2.INTER_AREA if min(img.shape[:2]) >= size else cv2.INTER_LINEAR
    out = cv2.resize(np.ascontiguousarray(img), (size, size), interpolation=interp)
    return np.ascontiguousarray(out, dtype=np.uint8)


def procedural_photo(size: int, rng: np.random.Generator) -> NDArray[np.uint8]:
    """A photo stand-in: overlapping coloured shapes on noise (used without scikit-image)."""
    _check_size(size)
    cv2 = require("cv2", extra="core", purpose="procedural poster textures")
    bg = noise_texture(size, rng, rng.uniform(0.2, 0.9, 3), contrast=0.5)
    img = np.ascontiguousarray(bg)
    for _ in range(int(rng.integers(12, 24))):
        color = tuple(int(c) for c in rng.integers(0, 256, 3))
        kind = int(rng.integers(0, 3))
        c = (int(rng.integers(0, size)), int(rng.integers(0, size)))
        s = int(rng.integers(size // 20, size // 4))
        if kind == 0:
            cv2.circle(img, c, s, color, -1)
        elif kind == 1:
            cv2.rectangle(img, c, (c[0] + s, c[1] + s // 2), color, -1)
        else:
            pts = rng.integers(0, size, (3, 2)).astype(np.int32)
            cv2.fillPoly(img, [pts], color)
    return img


def load_photos(size: int) -> tuple[list[NDArray[np.uint8]], list[str]]:
    """Real photographs from ``skimage.data`` as (size, size, 3) textures.

    Returns:
        ``(images, names)``; both empty when scikit-image is not installed (the
        caller falls back to :func:`procedural_photo`; a log line says so).
    """
    if not is_available("skimage.data"):
        logger.warning(
            "scikit-image is not installed: posters use procedural pictures instead of real "
            "photographs (install them with: pip install 'anyimagenav[scenes]')"
        )
        return [], []
    data = require("skimage.data", extra="scenes", purpose="photographs for scene posters")
    images: list[NDArray[np.uint8]] = []
    names: list[str] = []
    for name in PHOTO_NAMES:
        loader = getattr(data, name, None)
        if loader is None:
            continue
        try:
            img = loader()
        except (OSError, ImportError, ModuleNotFoundError, ValueError):
            continue  # a file this scikit-image version would have to download
        images.append(to_square_pow2(img, size))
        names.append(name)
    return images, names


class PhotoSource:
    """Loads ``skimage.data`` photographs on demand (each at most once) as textures.

    Args:
        size: Side of the square textures (a power of two).
    """

    def __init__(self, size: int) -> None:
        _check_size(size)
        self.size = size
        self._cache: dict[str, NDArray[np.uint8] | None] = {}
        self.available = is_available("skimage.data")
        if not self.available:
            logger.warning(
                "scikit-image is not installed: posters use procedural pictures instead of "
                "real photographs (install them with: pip install 'anyimagenav[scenes]')"
            )

    @property
    def names(self) -> tuple[str, ...]:
        """Names that may be loaded (empty without scikit-image)."""
        return PHOTO_NAMES if self.available else ()

    def get(self, name: str) -> NDArray[np.uint8] | None:
        """The photo as a (size, size, 3) texture, or None if it cannot be loaded here."""
        if name not in self._cache:
            img: NDArray[np.uint8] | None = None
            if self.available:
                data = require("skimage.data", extra="scenes", purpose="poster photographs")
                loader = getattr(data, name, None)
                if loader is not None:
                    try:
                        img = to_square_pow2(loader(), self.size)
                    except (OSError, ImportError, ValueError):
                        img = None  # a file this scikit-image version would download
            self._cache[name] = img
        return self._cache[name]


@dataclass(frozen=True, eq=False)
class TextureAtlas:
    """Square power-of-two textures packed into one image with a mip pyramid.

    Tiles sit at multiples of their own size, so each mip level (an exact 2x2
    box filter of the previous one) keeps every tile inside its own rectangle
    until the tile is one texel wide.
    """

    flat_rgb: NDArray[np.uint8]
    """(N, 3) texels of every level, level 0 first, each level row-major."""
    level_offsets: NDArray[np.int64]
    """(L,) index of each level's first texel in ``flat_rgb``."""
    level_widths: NDArray[np.int64]
    """(L,) width of each level in texels."""
    tile_x0: NDArray[np.int64]
    """(K,) column of each texture's top-left texel at level 0."""
    tile_y0: NDArray[np.int64]
    """(K,) row of each texture's top-left texel at level 0."""
    tile_size: NDArray[np.int64]
    """(K,) side of each texture at level 0 (a power of two)."""
    level0: NDArray[np.uint8]
    """(H, W, 3) level-0 atlas image (for export and inspection)."""

    @property
    def num_levels(self) -> int:
        """Number of mip levels, level 0 included."""
        return int(self.level_offsets.shape[0])

    @classmethod
    def build(cls, textures: Sequence[NDArray[np.uint8]]) -> TextureAtlas:
        """Pack square power-of-two (S, S, 3) uint8 textures (any number, S may differ).

        Raises:
            ShapeError: A texture is not square, not a power of two, or not uint8 RGB.
        """
        sizes = []
        for k, tex in enumerate(textures):
            if (
                not isinstance(tex, np.ndarray)
                or tex.ndim != 3
                or tex.shape[2] != 3
                or tex.dtype != np.uint8
            ):
                raise ShapeError(f"textures[{k}]", "(S, S, 3) uint8", getattr(tex, "shape", tex))
            s = tex.shape[0]
            if tex.shape[1] != s or s < 1 or s & (s - 1):
                raise ShapeError(f"textures[{k}]", "square with a power-of-two side", tex.shape)
            sizes.append(s)
        if not sizes:
            blank = np.full((1, 1, 3), 255, dtype=np.uint8)
            return cls(
                flat_rgb=blank.reshape(1, 3),
                level_offsets=np.zeros(1, dtype=np.int64),
                level_widths=np.ones(1, dtype=np.int64),
                tile_x0=np.zeros(0, dtype=np.int64),
                tile_y0=np.zeros(0, dtype=np.int64),
                tile_size=np.zeros(0, dtype=np.int64),
                level0=blank,
            )
        biggest = max(sizes)
        area = sum(s * s for s in sizes)
        width = biggest
        while width * width < area:
            width *= 2
        order = sorted(range(len(sizes)), key=lambda k: -sizes[k])
        x0 = np.zeros(len(sizes), dtype=np.int64)
        y0 = np.zeros(len(sizes), dtype=np.int64)
        # Shelf packing in decreasing size: every offset stays a multiple of the
        # tile's own (power-of-two) size.
        x = y = shelf_h = 0
        for k in order:
            s = sizes[k]
            if x + s > width:
                y += shelf_h
                x, shelf_h = 0, 0
            if shelf_h == 0:
                shelf_h = s
            x0[k], y0[k] = x, y
            x += s
        height = y + shelf_h
        height = -(-height // biggest) * biggest
        atlas = np.zeros((height, width, 3), dtype=np.uint8)
        for k, tex in enumerate(textures):
            s = sizes[k]
            atlas[y0[k] : y0[k] + s, x0[k] : x0[k] + s] = tex
        levels = [atlas]
        cur = atlas.astype(np.float32)
        while cur.shape[0] % 2 == 0 and cur.shape[1] % 2 == 0 and min(cur.shape[:2]) > 1:
            if 2 ** (len(levels)) > biggest:
                break
            cur = 0.25 * (cur[0::2, 0::2] + cur[1::2, 0::2] + cur[0::2, 1::2] + cur[1::2, 1::2])
            levels.append(np.clip(cur + 0.5, 0, 255).astype(np.uint8))
        offsets, widths, off = [], [], 0
        for lev in levels:
            offsets.append(off)
            widths.append(lev.shape[1])
            off += lev.shape[0] * lev.shape[1]
        flat = np.concatenate([lev.reshape(-1, 3) for lev in levels], axis=0)
        return cls(
            flat_rgb=flat,
            level_offsets=np.asarray(offsets, dtype=np.int64),
            level_widths=np.asarray(widths, dtype=np.int64),
            tile_x0=x0,
            tile_y0=y0,
            tile_size=np.asarray(sizes, dtype=np.int64),
            level0=atlas,
        )

    def sample(
        self,
        texture_id: NDArray[np.integer],
        u: NDArray[np.floating],
        v: NDArray[np.floating],
        level: NDArray[np.integer] | None = None,
    ) -> NDArray[np.uint8]:
        """Nearest-texel lookup with wrapping at a per-sample mip level.

        Args:
            texture_id: (N,) texture index per sample (must be valid).
            u: (N,) texture coordinate along columns (wraps).
            v: (N,) texture coordinate along rows (wraps).
            level: (N,) mip level per sample (clipped to the tile's own range); 0 if None.

        Returns:
            (N, 3) uint8 colours.
        """
        size0 = self.tile_size[texture_id]
        if level is None:
            lev = np.zeros(texture_id.shape, dtype=np.int64)
        else:
            max_lev = np.minimum(
                np.log2(np.maximum(size0, 1)).astype(np.int64), self.num_levels - 1
            )
            lev = np.clip(level.astype(np.int64), 0, max_lev)
        size = np.maximum(size0 >> lev, 1)
        fu = u - np.floor(u)
        fv = v - np.floor(v)
        col = np.minimum((fu * size).astype(np.int64), size - 1) + (self.tile_x0[texture_id] >> lev)
        row = np.minimum((fv * size).astype(np.int64), size - 1) + (self.tile_y0[texture_id] >> lev)
        idx = self.level_offsets[lev] + row * self.level_widths[lev] + col
        out: NDArray[np.uint8] = self.flat_rgb[idx]
        return out
