"""Weight-free dense patch descriptor: gradient-orientation histograms plus colour.

Each ``stride_px`` x ``stride_px`` patch is described by

* a HOG-like block: unsigned gradient-orientation histograms (``orientation_bins``
  bins, soft-assigned, magnitude-weighted) in a 2 x 2 grid of sub-cells,
  L2-normalised, clipped at ``hog_clip`` and renormalised (Dalal-Triggs L2-Hys);
* a chromaticity histogram (``r = R / (R+G+B)``, ``g = G / (R+G+B)``,
  ``chroma_bins`` x ``chroma_bins`` bins), invariant to a global exposure change;
* a lightness histogram of ``I / mean(I)`` (``lightness_bins`` bins), so a
  global gain changes nothing.

The three blocks are weighted and the whole vector L2-normalised. Measured on
synthetic textured apartments (DESIGN.md section 3), a HOG + colour
descriptor reached ROC AUC ~0.82 for "near the goal" with the view-level
mutual-nearest-neighbour score, at ~3 ms per 256 x 256 image.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from anyimagenav._optional import require
from anyimagenav._validate import check_image
from anyimagenav.backends.base import FeatureMap
from anyimagenav.errors import ConfigError, ShapeError

__all__ = ["HandcraftedFeatures", "HandcraftedFeaturesConfig"]


@dataclass(frozen=True, slots=True)
class HandcraftedFeaturesConfig:
    """Options of :class:`HandcraftedFeatures`."""

    stride_px: int = 16
    """Patch size and stride in input pixels (even, >= 4)."""
    orientation_bins: int = 9
    """Unsigned gradient-orientation bins over [0, 180) degrees."""
    hog_clip: float = 0.2
    """L2-Hys clipping of the normalised orientation block."""
    chroma_bins: int = 4
    """Bins per chromaticity axis (r, g); the histogram has chroma_bins**2 cells."""
    lightness_bins: int = 4
    """Bins of the relative lightness ``I / mean(I)`` over [0, 2]."""
    gradient_weight: float = 1.0
    """Weight of the orientation block in the concatenated descriptor."""
    colour_weight: float = 0.6
    """Weight of the chromaticity block."""
    lightness_weight: float = 0.3
    """Weight of the lightness block."""
    blur_sigma_px: float = 1.0
    """Gaussian pre-blur of the grey image before gradients (0 disables); tames noise."""

    def __post_init__(self) -> None:
        if not isinstance(self.stride_px, int) or self.stride_px < 4 or self.stride_px % 2:
            raise ConfigError(f"stride_px must be an even int >= 4, got {self.stride_px!r}")
        if self.orientation_bins < 2:
            raise ConfigError(f"orientation_bins must be >= 2, got {self.orientation_bins}")
        if self.chroma_bins < 1 or self.lightness_bins < 1:
            raise ConfigError("chroma_bins and lightness_bins must be >= 1")
        if not 0.0 < self.hog_clip <= 1.0:
            raise ConfigError(f"hog_clip must be in (0, 1], got {self.hog_clip}")
        weights = (self.gradient_weight, self.colour_weight, self.lightness_weight)
        if min(weights) < 0 or sum(weights) <= 0:
            raise ConfigError(f"block weights must be >= 0 and not all 0, got {weights}")
        if self.blur_sigma_px < 0:
            raise ConfigError(f"blur_sigma_px must be >= 0, got {self.blur_sigma_px}")

    @property
    def dim(self) -> int:
        """Descriptor length d."""
        return 4 * self.orientation_bins + self.chroma_bins**2 + self.lightness_bins


def _l2_normalise(x: NDArray[np.float32], axis: int = -1) -> NDArray[np.float32]:
    norm = np.sqrt(np.sum(x * x, axis=axis, keepdims=True))
    out: NDArray[np.float32] = (x / np.maximum(norm, np.float32(1e-6))).astype(np.float32)
    return out


def _cell_index(height: int, width: int, cell: int) -> NDArray[np.intp]:
    """(height, width) row-major index of the cell x cell block each pixel falls in."""
    r = np.arange(height) // cell
    c = np.arange(width) // cell
    out: NDArray[np.intp] = r[:, None] * (width // cell) + c[None, :]
    return out


def _patch_histogram(
    idx: NDArray[np.intp], n_bins: int, rows: int, cols: int, cell: int
) -> NDArray[np.float32]:
    """L2-normalised per-patch histogram of integer bin indices (H, W) -> (rows, cols, n_bins)."""
    patch = _cell_index(rows * cell, cols * cell, cell)
    hist = np.bincount((patch * n_bins + idx).ravel(), minlength=rows * cols * n_bins)
    return _l2_normalise(hist.astype(np.float32).reshape(rows, cols, n_bins))


class HandcraftedFeatures:
    """Dense hand-crafted patch descriptors (no weights, numpy + OpenCV).

    Args:
        config: Options; defaults to :class:`HandcraftedFeaturesConfig`.
        **options: Field overrides applied on top of ``config``
            (``HandcraftedFeatures(stride_px=8)``), so the registry can pass them.

    The output grid is ``(H // stride_px, W // stride_px)``; pixels beyond the
    last whole patch are ignored. Deterministic.
    """

    name = "handcrafted"

    def __init__(self, config: HandcraftedFeaturesConfig | None = None, **options: Any) -> None:
        base = config if config is not None else HandcraftedFeaturesConfig()
        try:
            self.config = dataclasses.replace(base, **options) if options else base
        except TypeError as exc:
            raise ConfigError(f"HandcraftedFeatures: unknown option ({exc})") from exc
        self._cv2 = require("cv2", extra="core", purpose="the hand-crafted feature backend")

    def extract(self, rgb: NDArray[np.uint8]) -> FeatureMap:
        """Describe every ``stride_px`` patch of an (H, W, 3) uint8 image.

        Returns:
            A :class:`FeatureMap` with (H // s, W // s, d) unit-norm float32 features.

        Raises:
            ShapeError: Not an (H, W, 3) uint8 array, or smaller than one patch.
        """
        img = check_image("rgb", rgb, channels=3, dtype=np.uint8)
        cfg = self.config
        s = cfg.stride_px
        height, width = img.shape[:2]
        rows, cols = height // s, width // s
        if rows == 0 or cols == 0:
            raise ShapeError("rgb", f"an image of at least {s}x{s} pixels", img.shape)
        cv2 = self._cv2
        crop = np.ascontiguousarray(img[: rows * s, : cols * s])
        rgbf = crop.astype(np.float32)
        # Explicit weighted sum: an (N, 3) @ (3,) product would go through BLAS.
        grey = 0.299 * rgbf[..., 0] + 0.587 * rgbf[..., 1] + 0.114 * rgbf[..., 2]

        blocks = []
        if cfg.gradient_weight > 0:
            blocks.append(cfg.gradient_weight * self._orientation_block(cv2, grey, rows, cols))
        if cfg.colour_weight > 0:
            blocks.append(cfg.colour_weight * self._chroma_block(rgbf, rows, cols))
        if cfg.lightness_weight > 0:
            blocks.append(cfg.lightness_weight * self._lightness_block(grey, rows, cols))
        feats = _l2_normalise(np.concatenate(blocks, axis=-1).astype(np.float32))
        return FeatureMap(features=feats, stride_px=float(s), image_size=(width, height))

    # -- blocks ------------------------------------------------------------------------

    def _orientation_block(
        self, cv2: Any, grey: NDArray[np.float32], rows: int, cols: int
    ) -> NDArray[np.float32]:
        cfg = self.config
        if cfg.blur_sigma_px > 0:
            grey = cv2.GaussianBlur(grey, (0, 0), cfg.blur_sigma_px)
        gx = cv2.Sobel(grey, cv2.CV_32F, 1, 0, ksize=3)
        gy = cv2.Sobel(grey, cv2.CV_32F, 0, 1, ksize=3)
        mag, angle = cv2.cartToPolar(gx, gy)  # angle in [0, 2 pi)
        # Unsigned orientation in [0, nbins): soft-assign to the two nearest bins.
        nb = cfg.orientation_bins
        pos = np.fmod(angle, np.float32(np.pi)) * np.float32(nb / np.pi) - np.float32(0.5)
        lo = np.floor(pos)
        frac = pos - lo
        lo_i = lo.astype(np.intp) % nb
        hi_i = (lo_i + 1) % nb
        h, w = grey.shape
        half = cfg.stride_px // 2
        cell_id = _cell_index(h, w, half)
        n_cells = (h // half) * (w // half)
        # Histogram per sub-cell in one bincount over (cell, bin) pairs.
        flat_cell = cell_id.ravel() * nb
        cells = np.bincount(
            np.concatenate([flat_cell + lo_i.ravel(), flat_cell + hi_i.ravel()]),
            weights=np.concatenate([(mag - mag * frac).ravel(), (mag * frac).ravel()]),
            minlength=n_cells * nb,
        ).astype(np.float32)
        cells = cells.reshape(2 * rows, 2 * cols, nb)
        # 2 x 2 sub-cells of each patch -> one block (L2-Hys, Dalal & Triggs).
        block = cells.reshape(rows, 2, cols, 2, nb).transpose(0, 2, 1, 3, 4)
        block = block.reshape(rows, cols, 4 * nb)
        block = np.minimum(_l2_normalise(block), np.float32(cfg.hog_clip))
        return _l2_normalise(block)

    def _chroma_block(self, rgbf: NDArray[np.float32], rows: int, cols: int) -> NDArray[np.float32]:
        cfg = self.config
        nb = cfg.chroma_bins
        total = rgbf.sum(axis=-1) + np.float32(3.0)
        # r + g <= 1; scale by 1.5 so the usual range (~[0, 0.67]) spreads over the bins.
        r = np.clip((rgbf[..., 0] + 1.0) / total * 1.5, 0.0, 0.999)
        g = np.clip((rgbf[..., 1] + 1.0) / total * 1.5, 0.0, 0.999)
        idx = (r * nb).astype(np.intp) * nb + (g * nb).astype(np.intp)
        return _patch_histogram(idx, nb * nb, rows, cols, cfg.stride_px)

    def _lightness_block(
        self, grey: NDArray[np.float32], rows: int, cols: int
    ) -> NDArray[np.float32]:
        cfg = self.config
        nb = cfg.lightness_bins
        # Relative to the image mean: a global exposure gain leaves this block unchanged.
        rel = grey / max(float(grey.mean()), 1.0)
        idx = np.clip(rel * (nb / 2.0), 0, nb - 1e-3).astype(np.intp)
        return _patch_histogram(idx, nb, rows, cols, cfg.stride_px)
