"""Line plots drawn with OpenCV: empirical CDFs of the error distributions."""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np
from numpy.typing import NDArray

from anyimagenav.errors import ConfigError
from anyimagenav.viz.canvas import cv2_module, put_text

__all__ = ["PALETTE", "cdf_plot", "error_cdf_image"]

PALETTE: tuple[tuple[int, int, int], ...] = (
    (31, 119, 180),
    (255, 127, 14),
    (44, 160, 44),
    (214, 39, 40),
    (148, 103, 189),
    (140, 86, 75),
    (227, 119, 194),
    (127, 127, 127),
)
"""Line colours (RGB), in the order series are drawn."""


def _nice_step(span: float) -> float:
    raw = span / 5.0
    mag = 10 ** np.floor(np.log10(raw))
    for m in (1.0, 2.0, 2.5, 5.0, 10.0):
        if raw <= m * mag:
            return float(m * mag)
    return float(10 * mag)


def cdf_plot(
    series: Mapping[str, Sequence[float]],
    *,
    title: str,
    xlabel: str,
    x_max: float | None = None,
    size: tuple[int, int] = (480, 360),
) -> NDArray[np.uint8]:
    """Empirical CDF of each named series, one line each, on one set of axes.

    Args:
        series: Name -> values (non-finite values are dropped; empty series are
            listed in the legend as ``(none)``).
        title: Plot title.
        xlabel: x-axis label, with units.
        x_max: Right end of the x-axis; default the largest value (or 1).
        size: ``(width, height)`` in pixels.

    Returns:
        ``(height, width, 3)`` uint8 RGB image.

    Raises:
        ConfigError: If ``size`` is too small to draw axes or ``x_max <= 0``.
    """
    cv2 = cv2_module()
    width, height = size
    if width < 200 or height < 150:
        raise ConfigError(f"cdf_plot: size must be at least 200x150, got {width}x{height}")
    clean = {
        k: np.sort(np.asarray([v for v in vals if np.isfinite(v)], dtype=np.float64))
        for k, vals in series.items()
    }
    if x_max is None:
        tops = [float(v[-1]) for v in clean.values() if v.size]
        x_max = max(tops) if tops and max(tops) > 0 else 1.0
    if not x_max > 0:
        raise ConfigError(f"cdf_plot: x_max must be > 0, got {x_max}")
    img = np.full((height, width, 3), 255, dtype=np.uint8)
    left, right, top, bottom = 52, 12, 28, 40
    x0, x1, y0, y1 = left, width - right, height - bottom, top

    def px(x: float) -> int:
        return round(x0 + (x1 - x0) * min(max(x / x_max, 0.0), 1.0))

    def py(y: float) -> int:
        return round(y0 + (y1 - y0) * y)

    grey = (200, 200, 200)
    step = _nice_step(x_max)
    tick = 0.0
    while tick <= x_max + 1e-9:
        cv2.line(img, (px(tick), y0), (px(tick), y1), grey, 1)
        put_text(img, f"{tick:g}", (px(tick) - 8, y0 + 16), scale=0.38)
        tick += step
    for frac in (0.0, 0.25, 0.5, 0.75, 1.0):
        cv2.line(img, (x0, py(frac)), (x1, py(frac)), grey, 1)
        put_text(img, f"{frac:.2f}", (6, py(frac) + 4), scale=0.38)
    cv2.rectangle(img, (x0, y1), (x1, y0), (60, 60, 60), 1)
    put_text(img, title, (x0, 18), scale=0.5)
    put_text(img, xlabel, ((x0 + x1) // 2 - 4 * len(xlabel), height - 8), scale=0.42)
    for i, (name, vals) in enumerate(clean.items()):
        color = PALETTE[i % len(PALETTE)]
        n = vals.size
        if n:
            # A step function: the CDF jumps by 1/n at each sorted value.
            pts = [(px(0.0), py(0.0))]
            for k, v in enumerate(vals):
                pts.append((px(float(v)), py(k / n)))
                pts.append((px(float(v)), py((k + 1) / n)))
            pts.append((x1, py(1.0)))
            cv2.polylines(img, [np.asarray(pts, dtype=np.int32)], False, color, 2, cv2.LINE_AA)
        label = f"{name} (n={n})" if n else f"{name} (none)"
        # Bottom right: a CDF is high at large x, so that corner stays empty.
        ly = y0 - 10 - 16 * (len(clean) - 1 - i)
        cv2.line(img, (x1 - 150, ly - 4), (x1 - 132, ly - 4), color, 2)
        put_text(img, label, (x1 - 128, ly), scale=0.4)
    return img


def error_cdf_image(
    distributions: Mapping[str, Mapping[str, Sequence[float]]],
    *,
    pos_max_m: float = 2.0,
    head_max_deg: float = 30.0,
) -> NDArray[np.uint8]:
    """Two CDF panels side by side: final position error (m) and heading error (deg).

    Args:
        distributions: ``{"eps_pos_m": {series: values}, "eps_head_deg": {series: values}}``,
            as :func:`anyimagenav.eval.report.error_distributions` returns.
        pos_max_m: End of the position axis (larger errors count, drawn at the edge).
        head_max_deg: End of the heading axis.

    Returns:
        ``(360, 960, 3)`` uint8 RGB image.

    Raises:
        ConfigError: A panel's key is missing.
    """
    missing = [k for k in ("eps_pos_m", "eps_head_deg") if k not in distributions]
    if missing:
        raise ConfigError(f"distributions: missing {missing} (keys eps_pos_m, eps_head_deg)")
    pos = cdf_plot(
        distributions["eps_pos_m"],
        title="final position error eps_pos (CDF)",
        xlabel="metres",
        x_max=pos_max_m,
    )
    head = cdf_plot(
        distributions["eps_head_deg"],
        title="final heading error eps_head (CDF)",
        xlabel="degrees",
        x_max=head_max_deg,
    )
    gap = np.full((pos.shape[0], 4, 3), 255, dtype=np.uint8)
    return np.ascontiguousarray(np.concatenate([pos, gap, head], axis=1)[:, :960])
